//! TD3 (Fujimoto, van Hoof and Meger 2018): twin critics, target policy
//! smoothing and delayed actor updates, with CleanRL's defaults.
//!
//! Deterministic actor `mu(s) = tanh(y(s))` (exported with a deterministic
//! head, so the kernel's `tanh(y)` is the same action). One update on
//! `(s, a, r, s', d)`:
//!
//! 1. `a' = clip(mu'(s') + clip(N(0, 0.2), -0.5, 0.5), -1, 1)` (target
//!    policy smoothing),
//! 2. `y = r + gamma (1 - d) min_k Q'_k(s', a')`,
//! 3. `J_Q = sum_k (1/B) sum_i w_i (Q_k(s_i, a_i) - y_i)^2 / 2`,
//! 4. every `policy_delay = 2` updates: `J_mu = -mean_i Q_1(s_i, mu(s_i))`,
//!    then Polyak on the actor and critic targets (`tau = 0.005`).
//!
//! Exploration: `a = clip(mu(s) + N(0, 0.1), -1, 1)`.

use aerocharge_core::rng::{self, Rng};
use serde::{Deserialize, Serialize};

use super::common::concat_rows;
use super::common::{both, check_common, load_batch, q_forward, require, to_t, ConfigError};
use crate::nn::adam::Adam;
use crate::nn::mlp::{Mlp, MlpCache};
use crate::nn::Real;
use crate::replay::Batch;

/// TD3's hyperparameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Td3Config {
    /// Hidden widths. Default [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate. Default 3e-4.
    pub lr: f64,
    /// Discount. Default 0.99.
    pub gamma: f64,
    /// Polyak coefficient. Default 0.005.
    pub tau: f64,
    /// Target policy noise standard deviation. Default 0.2.
    pub policy_noise: f64,
    /// Target policy noise clip. Default 0.5.
    pub noise_clip: f64,
    /// Actor and target update every this many critic updates. Default 2.
    pub policy_delay: u64,
    /// Exploration noise standard deviation. Default 0.1.
    pub exploration_noise: f64,
}

impl Td3Config {
    /// Checks every field; the error names it (`table.key`) and its range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_common(
            ["td3.lr", "td3.gamma", "td3.tau"],
            self.lr,
            self.gamma,
            Some(self.tau),
        )?;
        let finite_nonneg = |x: f64| x >= 0.0 && x.is_finite();
        require(
            finite_nonneg(self.policy_noise),
            "td3.policy_noise",
            "finite and >= 0",
        )?;
        require(
            finite_nonneg(self.noise_clip),
            "td3.noise_clip",
            "finite and >= 0",
        )?;
        require(self.policy_delay >= 1, "td3.policy_delay", ">= 1")?;
        require(
            finite_nonneg(self.exploration_noise),
            "td3.exploration_noise",
            "finite and >= 0",
        )
    }
}

impl Default for Td3Config {
    fn default() -> Self {
        Td3Config {
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            exploration_noise: 0.1,
        }
    }
}

/// TD3's learned state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Td3State<T> {
    /// Actor (pre-tanh outputs).
    pub actor: Mlp<T>,
    /// Target actor.
    pub actor_target: Mlp<T>,
    /// Critics.
    pub q: [Mlp<T>; 2],
    /// Target critics.
    pub q_target: [Mlp<T>; 2],
    /// Actor optimiser.
    pub actor_opt: Adam<T>,
    /// Critic optimisers.
    pub q_opt: [Adam<T>; 2],
    /// Critic updates done.
    pub updates: u64,
}

#[derive(Clone, Debug, Default)]
struct Work<T> {
    obs: Vec<T>,
    act: Vec<T>,
    rew: Vec<T>,
    next_obs: Vec<T>,
    done: Vec<T>,
    weight: Vec<T>,
    a_next: Vec<T>,
    a_pi: Vec<T>,
    qin: Vec<T>,
    y: Vec<T>,
    q: [Vec<T>; 2],
    dq: [Vec<T>; 2],
    g_q: [Vec<T>; 2],
    dqin: Vec<T>,
    dy: Vec<T>,
    g_actor: Vec<T>,
    td: Vec<f32>,
    actor_cache: MlpCache<T>,
    q_cache: [MlpCache<T>; 2],
}

/// TD3.
#[derive(Clone, Debug)]
pub struct Td3<T> {
    /// Hyperparameters.
    pub cfg: Td3Config,
    /// Learned state.
    pub st: Td3State<T>,
    obs_dim: usize,
    act_dim: usize,
    parallel: bool,
    w: Work<T>,
}

impl<T: Real> Td3<T> {
    /// Fresh networks.
    pub fn new(cfg: Td3Config, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Self {
        let h = cfg.hidden.len();
        let mut a_sizes = vec![obs_dim];
        a_sizes.extend(&cfg.hidden);
        a_sizes.push(act_dim);
        let actor = Mlp::new(&a_sizes, &vec![false; h], 0.0, rng);
        let mut q_sizes = vec![obs_dim + act_dim];
        q_sizes.extend(&cfg.hidden);
        q_sizes.push(1);
        let q: [Mlp<T>; 2] = [
            Mlp::new(&q_sizes, &vec![false; h], 0.0, rng),
            Mlp::new(&q_sizes, &vec![false; h], 0.0, rng),
        ];
        let st = Td3State {
            actor_opt: Adam::new(actor.n_params(), cfg.lr),
            q_opt: [
                Adam::new(q[0].n_params(), cfg.lr),
                Adam::new(q[1].n_params(), cfg.lr),
            ],
            actor_target: actor.clone(),
            actor,
            q_target: q.clone(),
            q,
            updates: 0,
        };
        Td3::from_state(cfg, st, obs_dim, act_dim)
    }

    /// Resumes from a saved state.
    pub fn from_state(cfg: Td3Config, st: Td3State<T>, obs_dim: usize, act_dim: usize) -> Self {
        Td3 {
            cfg,
            st,
            obs_dim,
            act_dim,
            parallel: false,
            w: Work::default(),
        }
    }

    /// Runs the two critics side by side (bit-identical results).
    pub fn set_parallel(&mut self, on: bool) {
        self.parallel = on;
    }

    /// TD errors `y - (Q_1 + Q_2) / 2` of the last update.
    pub fn td_errors(&self) -> &[f32] {
        &self.w.td
    }

    /// The exploring action `clip(mu(s) + N(0, 0.1), -1, 1)`.
    pub fn act(&mut self, obs: &[f32], rng: &mut Rng) -> Vec<f32> {
        let w = &mut self.w;
        to_t(obs, &mut w.obs);
        let y = self.st.actor.forward(&w.obs, 1, &mut w.actor_cache);
        let sd = self.cfg.exploration_noise;
        y.iter()
            .map(|v| {
                (v.f64().tanh() + sd * rng::standard_normal(rng) as f64).clamp(-1.0, 1.0) as f32
            })
            .collect()
    }

    fn load(&mut self, b: &Batch) {
        let w = &mut self.w;
        load_batch(
            b,
            [
                &mut w.obs,
                &mut w.act,
                &mut w.rew,
                &mut w.next_obs,
                &mut w.done,
            ],
        );
        to_t(&b.weight, &mut w.weight);
    }

    /// Steps 1-3 with the smoothing noise `noise` (`batch x act_dim`, already
    /// clipped): gradients into `g_q`; returns `J_Q`.
    fn critic_loss(&mut self, batch: usize, noise: &[T]) -> f64 {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let gamma = T::c(self.cfg.gamma);
        let par = self.parallel;
        let w = &mut self.w;
        let y_next = self
            .st
            .actor_target
            .forward(&w.next_obs, batch, &mut w.actor_cache);
        w.a_next.clear();
        w.a_next.extend(
            y_next
                .iter()
                .zip(noise)
                .map(|(&v, &n)| (v.tanh() + n).max(-T::one()).min(T::one())),
        );
        concat_rows(&w.next_obs, od, &w.a_next, ad, batch, &mut w.qin);
        {
            let [t0, t1] = &self.st.q_target;
            let [c0, c1] = &mut w.q_cache;
            let [v0, v1] = &mut w.q;
            let qin = &w.qin;
            both(
                par,
                || q_forward(t0, qin, batch, c0, v0),
                || q_forward(t1, qin, batch, c1, v1),
            );
        }
        w.y.clear();
        for i in 0..batch {
            let min_q = w.q[0][i].min(w.q[1][i]);
            w.y.push(w.rew[i] + gamma * (T::one() - w.done[i]) * min_q);
        }
        concat_rows(&w.obs, od, &w.act, ad, batch, &mut w.qin);
        let inv_b = T::one() / T::c(batch as f64);
        let mut loss = 0.0;
        for k in 0..2 {
            q_forward(&self.st.q[k], &w.qin, batch, &mut w.q_cache[k], &mut w.q[k]);
            w.dq[k].clear();
            for i in 0..batch {
                let e = w.q[k][i] - w.y[i];
                loss += (T::c(0.5) * w.weight[i] * e * e * inv_b).f64();
                w.dq[k].push(w.weight[i] * e * inv_b);
            }
            w.g_q[k].resize(self.st.q[k].n_params(), T::zero());
            self.st.q[k].backward(&mut w.q_cache[k], &w.dq[k], Some(&mut w.g_q[k]), None);
        }
        w.td.clear();
        for i in 0..batch {
            w.td.push((w.y[i] - T::c(0.5) * (w.q[0][i] + w.q[1][i])).f64() as f32);
        }
        loss
    }

    /// Step 4's loss `J_mu = -mean Q_1(s, mu(s))`; gradient into `g_actor`.
    fn actor_loss(&mut self, batch: usize) -> f64 {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let w = &mut self.w;
        let y = self.st.actor.forward(&w.obs, batch, &mut w.actor_cache);
        w.a_pi.clear();
        w.a_pi.extend(y.iter().map(|v| v.tanh()));
        concat_rows(&w.obs, od, &w.a_pi, ad, batch, &mut w.qin);
        q_forward(&self.st.q[0], &w.qin, batch, &mut w.q_cache[0], &mut w.q[0]);
        let inv_b = T::one() / T::c(batch as f64);
        let loss = -w.q[0].iter().map(|q| q.f64()).sum::<f64>() / batch as f64;
        w.dq[0].clear();
        w.dq[0].resize(batch, -inv_b);
        w.dqin.resize(batch * ad, T::zero());
        self.st.q[0].backward(&mut w.q_cache[0], &w.dq[0], None, Some((&mut w.dqin, od)));
        // through a = tanh(y): da/dy = 1 - a^2
        w.dy.clear();
        w.dy.extend(
            w.dqin
                .iter()
                .zip(&w.a_pi)
                .map(|(&g, &a)| g * (T::one() - a * a)),
        );
        w.g_actor.resize(self.st.actor.n_params(), T::zero());
        self.st
            .actor
            .backward(&mut w.actor_cache, &w.dy, Some(&mut w.g_actor), None);
        loss
    }

    /// One update; returns `(J_Q, J_mu)` (`J_mu` 0 on non-actor steps).
    pub fn update(&mut self, b: &Batch, rng: &mut Rng) -> (f64, f64) {
        let n = b.size;
        self.load(b);
        let (sd, clip) = (self.cfg.policy_noise, self.cfg.noise_clip);
        let noise: Vec<T> = (0..n * self.act_dim)
            .map(|_| T::c((sd * rng::standard_normal(rng) as f64).clamp(-clip, clip)))
            .collect();
        let critic_loss = self.critic_loss(n, &noise);
        {
            let [q0, q1] = &mut self.st.q;
            let [o0, o1] = &mut self.st.q_opt;
            let [g0, g1] = &self.w.g_q;
            both(
                self.parallel,
                || o0.step(&mut q0.params, g0),
                || o1.step(&mut q1.params, g1),
            );
        }
        self.st.updates += 1;
        let mut actor_loss = 0.0;
        if self.st.updates % self.cfg.policy_delay == 0 {
            actor_loss = self.actor_loss(n);
            self.st
                .actor_opt
                .step(&mut self.st.actor.params, &self.w.g_actor);
            let tau = T::c(self.cfg.tau);
            self.st.actor_target.polyak_from(&self.st.actor, tau);
            for k in 0..2 {
                let (q, qt) = (&self.st.q[k], &mut self.st.q_target[k]);
                qt.polyak_from(q, tau);
            }
        }
        (critic_loss, actor_loss)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::toy::{fd_param, point_task_return, ToyAgent};
    use crate::nn::check::rel;

    fn tiny() -> (Td3<f64>, Vec<f64>) {
        let mut r = rng::seeded(8);
        let cfg = Td3Config {
            hidden: vec![6, 5],
            ..Td3Config::default()
        };
        let mut t = Td3::<f64>::new(cfg, 3, 2, &mut r);
        let n = 4;
        let f = |k: usize, s: f32| (0..k).map(|i| ((i as f32) * s).sin()).collect::<Vec<f32>>();
        let b = Batch {
            size: n,
            obs: f(n * 3, 0.7),
            act: f(n * 2, 1.3).iter().map(|v| v * 0.9).collect(),
            rew: f(n, 2.1),
            next_obs: f(n * 3, 0.4),
            done: vec![0.0, 1.0, 0.0, 0.0],
            idx: (0..n).collect(),
            weight: vec![1.0; n],
            demo: vec![0.0; n],
        };
        t.load(&b);
        let noise = vec![0.1, -0.2, 0.3, 0.0, -0.5, 0.5, 0.2, -0.1];
        (t, noise)
    }

    #[test]
    fn critic_and_actor_gradients() {
        let (mut t, noise) = tiny();
        t.critic_loss(4, &noise);
        let g = t.w.g_q[0].clone();
        let mut p = t.st.q[0].params.clone();
        for i in (0..p.len()).step_by(2) {
            let num = fd_param(&mut p, i, |p| {
                t.st.q[0].params.copy_from_slice(p);
                t.critic_loss(4, &noise)
            });
            assert!(rel(num, g[i], 1e-7) < 1e-5, "q p{i}: {num} vs {}", g[i]);
        }
        t.st.q[0].params.copy_from_slice(&p);
        t.actor_loss(4);
        let g = t.w.g_actor.clone();
        let mut p = t.st.actor.params.clone();
        for i in 0..p.len() {
            let num = fd_param(&mut p, i, |p| {
                t.st.actor.params.copy_from_slice(p);
                t.actor_loss(4)
            });
            assert!(rel(num, g[i], 1e-7) < 1e-5, "actor p{i}: {num} vs {}", g[i]);
        }
    }

    #[test]
    fn delayed_actor_and_terminal_target() {
        let (mut t, noise) = tiny();
        t.critic_loss(4, &noise);
        // the terminal row has no bootstrap
        assert!((t.w.y[1] - t.w.rew[1]).abs() < 1e-12);
        let b = Batch {
            size: 4,
            obs: vec![0.1; 12],
            act: vec![0.0; 8],
            rew: vec![1.0; 4],
            next_obs: vec![0.2; 12],
            done: vec![0.0; 4],
            idx: (0..4).collect(),
            weight: vec![1.0; 4],
            demo: vec![0.0; 4],
        };
        let before = t.st.actor.params.clone();
        let mut r = rng::seeded(1);
        t.update(&b, &mut r);
        assert_eq!(t.st.actor.params, before, "no actor step on update 1");
        t.update(&b, &mut r);
        assert_ne!(t.st.actor.params, before, "an actor step on update 2");
    }

    impl ToyAgent for Td3<f32> {
        fn explore(&mut self, o: &[f32], r: &mut Rng) -> Vec<f32> {
            self.act(o, r)
        }
        fn learn(&mut self, b: &Batch, r: &mut Rng) {
            self.update(b, r);
        }
        fn greedy(&mut self, o: &[f32]) -> Vec<f32> {
            let mut c = MlpCache::default();
            self.st
                .actor
                .forward(o, 1, &mut c)
                .iter()
                .map(|v| v.tanh())
                .collect()
        }
    }

    #[test]
    fn solves_point_to_target() {
        let cfg = Td3Config {
            hidden: vec![64, 64],
            lr: 1e-3,
            ..Td3Config::default()
        };
        let mut r = rng::seeded(2024);
        let mut agent = Td3::<f32>::new(cfg, 2, 2, &mut r);
        let mean = point_task_return(&mut agent, &mut r, 6000, 500);
        assert!(
            mean > -5.0,
            "mean deterministic return {mean} (random is about -17)"
        );
    }
}
