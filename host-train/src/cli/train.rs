//! `train`: a fresh run from a preset or a config file with overrides, or a
//! run resumed from its checkpoint.

use std::path::PathBuf;
use std::time::Instant;

use aerocharge_train::train::{self, TrainConfig, Trainer};
use aerocharge_train::{evaluate, policy};
use anyhow::{bail, Result};
use clap::{Args, ValueEnum};

use super::{emit, emitln, experiment::episode_bar, load_scenario};

/// `--algo`: the presets of [`TrainConfig::preset`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum AlgoName {
    /// SAC with PFAM, PER and VRC (the paper's method).
    SacPpv,
    /// Plain SAC (add the parts with --pfam, --per, --vrc).
    Sac,
    /// TD3.
    Td3,
    /// TQC.
    Tqc,
    /// PPO.
    Ppo,
}

impl AlgoName {
    /// The preset's name, as [`TrainConfig::preset`] takes it.
    pub fn preset(self) -> &'static str {
        match self {
            AlgoName::SacPpv => "sac-ppv",
            AlgoName::Sac => "sac",
            AlgoName::Td3 => "td3",
            AlgoName::Tqc => "tqc",
            AlgoName::Ppo => "ppo",
        }
    }

    /// The preset itself.
    pub fn config(self) -> TrainConfig {
        TrainConfig::preset(self.preset()).expect("every AlgoName is a preset")
    }
}

/// What a fresh run may change of its preset or config file. A resumed run
/// continues with its own config: these are refused with `--resume`.
#[derive(Args)]
pub struct Overrides {
    /// Add PFAM (SimAM) to the actor (SAC only).
    #[arg(long, conflicts_with = "resume")]
    pfam: bool,
    /// Add prioritized replay.
    #[arg(long, conflicts_with = "resume")]
    per: bool,
    /// Add value-based reward centering (SAC only).
    #[arg(long, conflicts_with = "resume")]
    vrc: bool,
    /// Run seed [0].
    #[arg(long, conflicts_with = "resume")]
    seed: Option<u64>,
    /// Hidden widths, e.g. 256,256.
    #[arg(long, value_delimiter = ',', conflicts_with = "resume")]
    hidden: Option<Vec<usize>>,
    /// Steps of the warm-up policy before learning starts.
    #[arg(long, conflicts_with = "resume")]
    learning_starts: Option<usize>,
    /// Evaluate (through the kernel) every N episodes.
    #[arg(long, conflicts_with = "resume")]
    eval_every: Option<usize>,
    /// Checkpoint every N episodes.
    #[arg(long, conflicts_with = "resume")]
    checkpoint_every: Option<usize>,
    /// Factor on every stored reward (default 1, the paper's reward).
    #[arg(long, conflicts_with = "resume")]
    reward_scale: Option<f64>,
    /// Gradient updates per environment step (default 1).
    #[arg(long, conflicts_with = "resume")]
    updates_per_step: Option<usize>,
    /// Learn a correction of this scale on the planner's action (default 0:
    /// off; docs/learning.md, "Residual on the planner").
    #[arg(long, conflicts_with = "resume")]
    residual: Option<f64>,
}

impl Overrides {
    /// Applies the flags given to `cfg`.
    fn apply(self, cfg: &mut TrainConfig) -> Result<()> {
        if self.pfam || self.vrc {
            let Some(sac) = cfg.algo.sac_mut() else {
                bail!("--pfam and --vrc apply to SAC only (--algo sac or sac-ppv)");
            };
            sac.pfam |= self.pfam;
            sac.vrc |= self.vrc;
        }
        cfg.per |= self.per;
        if let Some(h) = self.hidden {
            cfg.set_hidden(h);
        }
        let set = |dst: &mut usize, v: Option<usize>| {
            if let Some(v) = v {
                *dst = v;
            }
        };
        set(&mut cfg.learning_starts, self.learning_starts);
        set(&mut cfg.eval_every, self.eval_every);
        set(&mut cfg.checkpoint_every, self.checkpoint_every);
        set(&mut cfg.updates_per_step, self.updates_per_step);
        cfg.seed = self.seed.unwrap_or(cfg.seed);
        cfg.reward_scale = self.reward_scale.unwrap_or(cfg.reward_scale);
        cfg.residual = self.residual.unwrap_or(cfg.residual);
        Ok(())
    }
}

/// `train`.
#[derive(Args)]
pub struct TrainArgs {
    /// The preset to start from.
    #[arg(long, value_enum, default_value = "sac-ppv", conflicts_with = "resume")]
    algo: AlgoName,
    /// A training config TOML: its `[train]` table (any subset of the keys of a run's
    /// config.toml) replaces the --algo preset; the flags still override it.
    #[arg(long, conflicts_with_all = ["resume", "algo"])]
    config: Option<PathBuf>,
    /// Scenario TOML.
    #[arg(long, conflicts_with = "resume")]
    scenario: Option<PathBuf>,
    #[command(flatten)]
    overrides: Overrides,
    /// Training episodes (default 12000, the paper's); with --resume, the new total.
    #[arg(long)]
    episodes: Option<usize>,
    /// Threads (2: actor passes and twin critics side by side, bit-identical to 1);
    /// with --resume, the resumed run's.
    #[arg(long)]
    threads: Option<usize>,
    /// Episodes of the final comparison with the tour baseline.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..))]
    final_episodes: u64,
    /// Run directory.
    #[arg(long, required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Continue the run in DIR from its checkpoint.
    #[arg(long, conflicts_with = "out")]
    resume: Option<PathBuf>,
}

/// Trains, then compares the final policy with the tour.
pub fn train(a: TrainArgs) -> Result<()> {
    let (mut t, dir) = match (a.resume, a.out) {
        (Some(dir), _) => (Trainer::resume(&dir, a.episodes, a.threads)?, dir),
        (None, Some(dir)) => {
            let s = load_scenario(&a.scenario)?;
            let mut cfg = match &a.config {
                Some(path) => train::load_train_config(path)?,
                None => a.algo.config(),
            };
            a.overrides.apply(&mut cfg)?;
            cfg.episodes = a.episodes.unwrap_or(cfg.episodes);
            cfg.threads = a.threads.unwrap_or(cfg.threads);
            (Trainer::new(cfg, s, &dir)?, dir)
        }
        (None, None) => bail!("give --out DIR or --resume DIR"),
    };
    run_episodes(&mut t)?;
    emitln(&format!(
        "{}: {} episodes, {} steps, {:.0} s; run directory {}",
        t.ck.config.name(),
        t.ck.episodes_done,
        t.ck.steps,
        t.ck.wall_s,
        dir.display()
    ))?;
    if let Some(b) = t.ck.best {
        emitln(&format!(
            "best evaluation after episode {} ({} steps): f1 {:.1} +- {:.1}, f1/f2 {:.4}; kept as {}",
            b.episodes,
            b.steps,
            b.f1_mean,
            b.f1_ci95,
            b.f1_over_f2_mean,
            dir.join("policy-best.bin").display()
        ))?;
    }
    let n = a.final_episodes as usize;
    let learned = t.evaluate(n)?;
    let mut tour = policy::baseline("tour").expect("tour exists");
    let s = &t.ck.scenario;
    let base = evaluate::evaluate(s, "tour", tour.as_mut(), n, train::EVAL_SEED, || {})?;
    emit(&evaluate::compare(&[learned, base]))
}

/// The episodes left, behind a bar; off a terminal (a log, a batch job),
/// where the bar hides itself, a plain line every minute instead: episodes,
/// steps/s, the last evaluation and the time left.
fn run_episodes(t: &mut Trainer) -> Result<()> {
    let total = t.ck.config.episodes as u64;
    let bar = episode_bar(total);
    bar.set_position(t.ck.episodes_done as u64);
    let mut recent = std::collections::VecDeque::new();
    let (start, steps0, done0) = (Instant::now(), t.ck.steps, t.ck.episodes_done);
    let mut last_line = Instant::now();
    while !t.finished() {
        let log = t.episode()?;
        recent.push_back(log.episode_return);
        if recent.len() > 20 {
            recent.pop_front();
        }
        let mean = recent.iter().sum::<f64>() / recent.len() as f64;
        bar.set_message(format!("mean return (last 20) {mean:.2}"));
        bar.inc(1);
        if bar.is_hidden() && last_line.elapsed().as_secs() >= 60 {
            last_line = Instant::now();
            let secs = start.elapsed().as_secs_f64();
            let per_episode = secs / (t.ck.episodes_done - done0) as f64;
            let left = (t.ck.config.episodes - t.ck.episodes_done) as f64 * per_episode;
            let eval = t.last_eval().map_or("no evaluation yet".into(), |(k, f1)| {
                format!("last evaluation after episode {k}: f1 {f1:.1}")
            });
            eprintln!(
                "{}/{total} episodes, {:.0} steps/s, {eval}, {:.0} min left",
                t.ck.episodes_done,
                (t.ck.steps - steps0) as f64 / secs,
                left / 60.0
            );
        }
    }
    bar.finish_and_clear();
    Ok(())
}
