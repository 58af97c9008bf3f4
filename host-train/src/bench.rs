//! Throughput benchmarks (reported by `aerocharge bench`, never asserted).

use std::hint::black_box;
use std::time::Instant;

use aerocharge_core::rng;
use aerocharge_core::{Env, Scenario, ScenarioError, OBS_MAX};

/// The result of [`env_steps`].
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct EnvBench {
    /// Steps timed.
    pub steps: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Steps per second.
    pub steps_per_s: f64,
    /// Nanoseconds per step.
    pub ns_per_step: f64,
}

/// Times `steps` environment steps (step + observation, the work a training
/// loop asks of the environment) on one thread, with uniform random actions
/// drawn beforehand (or the constant `action`, what `python/bench.py`
/// steps) and a reset at the end of each episode.
pub fn env_steps(
    scenario: &Scenario,
    steps: u64,
    action: Option<[f32; 3]>,
) -> Result<EnvBench, ScenarioError> {
    let mut env = Env::new(scenario.clone())?;
    let mut r = rng::seeded(42);
    let actions: Vec<[f32; 3]> = (0..4096)
        .map(|_| {
            action.unwrap_or_else(|| std::array::from_fn(|_| 2.0 * rng::uniform(&mut r) - 1.0))
        })
        .collect();
    let mut obs = [0.0f32; OBS_MAX];
    let mut episode = 0u64;
    let start = Instant::now();
    for i in 0..steps {
        let out = env
            .step(actions[(i as usize) & 4095])
            .expect("finite actions within the episode");
        env.observe(&mut obs).expect("OBS_MAX fits every layout");
        black_box(&obs);
        black_box(out.reward);
        if out.done {
            episode += 1;
            env.reset(episode);
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    Ok(EnvBench {
        steps,
        seconds,
        steps_per_s: steps as f64 / seconds,
        ns_per_step: seconds * 1e9 / steps as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_steps() {
        let b = env_steps(&Scenario::default(), 1000, None).unwrap();
        assert_eq!(b.steps, 1000);
        assert!(b.seconds > 0.0 && b.steps_per_s > 0.0);
    }
}

/// A minibatch of uniform random transitions (and IS weights) for timing.
fn random_batch(obs_dim: usize, batch: usize, r: &mut rng::Rng) -> crate::replay::Batch {
    let mut u = |k: usize| (0..k).map(|_| rng::uniform(r)).collect::<Vec<f32>>();
    crate::replay::Batch {
        size: batch,
        obs: u(batch * obs_dim),
        act: u(batch * 3),
        rew: u(batch),
        next_obs: u(batch * obs_dim),
        done: vec![0.0; batch],
        idx: (0..batch).collect(),
        weight: u(batch),
        demo: vec![0.0; batch],
    }
}

/// The result of [`sac_updates`].
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct UpdateBench {
    /// Updates timed.
    pub updates: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Updates per second.
    pub updates_per_s: f64,
    /// Matrix-product GFLOP/s reached.
    pub gflops: f64,
}

/// Times `n` SAC updates (batch `batch`, the given hidden widths) on random
/// transitions, after a few warm-up updates, with PER-style weights.
pub fn sac_updates(
    cfg: &crate::algo::sac::SacConfig,
    obs_dim: usize,
    batch: usize,
    n: u64,
    parallel_critics: bool,
) -> UpdateBench {
    use crate::algo::sac::Sac;
    let mut r = rng::seeded(7);
    let mut sac = Sac::<f32>::new(cfg.clone(), obs_dim, 3, &mut r);
    sac.set_parallel(parallel_critics);
    let b = random_batch(obs_dim, batch, &mut r);
    let mut r = rng::seeded(8);
    for _ in 0..5 {
        sac.update(&b, &mut r);
    }
    let start = Instant::now();
    for _ in 0..n {
        black_box(sac.update(&b, &mut r));
    }
    let seconds = start.elapsed().as_secs_f64();
    let updates_per_s = n as f64 / seconds;
    UpdateBench {
        updates: n,
        seconds,
        updates_per_s,
        gflops: sac.update_flops(batch) * updates_per_s / 1e9,
    }
}

/// End-to-end training throughput: environment steps per second of
/// [`crate::train::Trainer`] for `preset` (off-policy: an update every step
/// after a warm-up of one batch of random steps; PPO: its rollouts and
/// updates), over `episodes` episodes on the defaults. Writes its run directory
/// under the system's temporary directory and removes it.
pub fn train_steps(
    preset: &str,
    hidden: &[usize],
    episodes: usize,
    threads: usize,
) -> Result<EnvBench, crate::train::TrainError> {
    let mut cfg =
        crate::train::TrainConfig::preset(preset).ok_or(crate::train::TrainError::Config {
            field: "algo",
            allowed: "sac-ppv, sac, td3, tqc or ppo",
        })?;
    // two more than timed: the warm-up, and one never run, so the timed
    // episodes end before the final evaluation and checkpoint
    cfg.episodes = episodes + 2;
    cfg.set_hidden(hidden.to_vec());
    cfg.learning_starts = cfg.batch;
    cfg.threads = threads;
    cfg.eval_every = usize::MAX / 2;
    cfg.checkpoint_every = usize::MAX / 2;
    let dir = std::env::temp_dir().join(format!("aerocharge-bench-{}", std::process::id()));
    let mut t = crate::train::Trainer::new(cfg, Scenario::default(), &dir)?;
    t.episode()?; // warm-up: fills the buffer past one batch
    let steps0 = t.ck.steps;
    let start = Instant::now();
    for _ in 0..episodes {
        t.episode()?;
    }
    let seconds = start.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    let steps = t.ck.steps - steps0;
    Ok(EnvBench {
        steps,
        seconds,
        steps_per_s: steps as f64 / seconds,
        ns_per_step: seconds * 1e9 / steps as f64,
    })
}

/// The training benchmark of `aerocharge bench train`: for `preset`, updates
/// per second at each width of `widths` and each thread count of `threads`
/// (SAC with its GFLOP/s), then, for `sac-ppv` on the default grid, end-to-end
/// steps per second; PPO is timed end to end only. Each result is handed to
/// `line` as it comes, as one line of text.
pub fn train_suite(
    preset: &str,
    updates: u64,
    widths: &[Vec<usize>],
    threads: &[usize],
    end_to_end: bool,
    mut line: impl FnMut(String),
) -> Result<(), crate::train::TrainError> {
    let cfg =
        crate::train::TrainConfig::preset(preset).ok_or(crate::train::TrainError::Config {
            field: "algo",
            allowed: "sac-ppv, sac, td3, tqc or ppo",
        })?;
    use crate::algo::AlgoConfig;
    match &cfg.algo {
        AlgoConfig::Ppo(p) => {
            for &t in threads {
                let b = train_steps("ppo", &p.hidden, 20, t)?;
                line(format!(
                    "ppo {:?} end to end, {t} thread(s): {:.1} env steps/s ({} steps, a {}-step rollout of {} epochs x {} minibatches every {})",
                    p.hidden, b.steps_per_s, b.steps, p.rollout, p.epochs, p.rollout / p.minibatch.max(1), p.rollout
                ));
            }
        }
        AlgoConfig::Sac(sac) => {
            for &t in threads {
                for hidden in widths {
                    let c = crate::algo::sac::SacConfig {
                        hidden: hidden.clone(),
                        ..sac.clone()
                    };
                    let b = sac_updates(&c, 42, 256, updates, t == 2);
                    let par = if t == 2 { " (critics in parallel)" } else { "" };
                    line(format!(
                        "{preset} {hidden:?} batch 256, {t} thread(s){par}: {:.1} updates/s, {:.1} GFLOP/s",
                        b.updates_per_s, b.gflops
                    ));
                }
            }
            if end_to_end && preset == "sac-ppv" {
                for t in [1, 2] {
                    let b = train_steps("sac-ppv", &[256, 256], 2, t)?;
                    line(format!(
                        "training end to end, 256-256, {t} thread(s): {:.1} env steps/s ({} steps, one update each)",
                        b.steps_per_s, b.steps
                    ));
                }
            }
        }
        _ => {
            for &t in threads {
                for hidden in widths {
                    let mut c = crate::train::TrainConfig {
                        threads: t,
                        ..cfg.clone()
                    };
                    c.set_hidden(hidden.clone());
                    let b = learner_updates(&c, 42, updates);
                    line(format!(
                        "{preset} {hidden:?} batch 256, {t} thread(s): {:.1} updates/s",
                        b.updates_per_s
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Times `n` updates of the learner `cfg` describes (batch `cfg.batch`) on
/// random transitions with random IS weights, after five warm-up updates.
pub fn learner_updates(cfg: &crate::train::TrainConfig, obs_dim: usize, n: u64) -> UpdateBench {
    let mut r = rng::seeded(7);
    let state = cfg.fresh_learner(obs_dim, &mut r);
    let mut learner = cfg
        .learner(state, obs_dim)
        .expect("a fresh learner is of its config's algorithm");
    let batch = cfg.batch;
    let b = random_batch(obs_dim, batch, &mut r);
    let mut r = rng::seeded(8);
    for _ in 0..5 {
        learner.update(&b, &mut r);
    }
    let start = Instant::now();
    for _ in 0..n {
        black_box(learner.update(&b, &mut r));
    }
    let seconds = start.elapsed().as_secs_f64();
    UpdateBench {
        updates: n,
        seconds,
        updates_per_s: n as f64 / seconds,
        gflops: f64::NAN,
    }
}
