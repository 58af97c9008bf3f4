//! SAC with the SAC-PPV switches (PFAM, PER, VRC).
//!
//! Networks: an actor `s -> (mean, r)` (tanh-Gaussian head, [`crate::nn::gaussian`])
//! with SimAM after its first hidden layer when `pfam` is on, and twin
//! critics `(s, a) -> Q` with Polyak-averaged targets (`tau = 0.005`).
//!
//! One update on a minibatch `(s, a, r, s', d)` with IS weights `w` (all 1
//! without PER), in CleanRL's order:
//!
//! 1. Target (paper Eq. 26 with VRC, else the plain SAC target):
//!    `a' ~ pi(.|s')`,
//!    `y = (r - r_bar) + gamma (1 - d) (min_k Q'_k(s', a') - alpha log pi(a'|s'))`.
//! 2. Critics: `J_Q = sum_k (1 / B) sum_i w_i (Q_k(s_i, a_i) - y_i)^2 / 2`.
//!    The TD error `delta_i = y_i - (Q_1 + Q_2) / 2` (entropy term included)
//!    gives PER's new priorities `|delta_i| + 1e-6`.
//! 3. VRC (Naik et al. 2024, `docs/model.md`): `r_bar += eta lr mean_i(delta_i)`,
//!    no importance ratio.
//! 4. Actor: `a~ ~ pi(.|s)` by reparameterisation,
//!    `J_pi = mean_i(alpha log pi(a~|s) - min_k Q_k(s, a~))`.
//!    With `bc_weight = beta > 0`, a behaviour-cloning term on the
//!    demonstrations of the batch (`m_i = 1` where the warm-up's tour or
//!    planner chose `a_i`), on the deterministic action `a^_i = tanh(mean_i)`
//!    (what the kernel flies; on the sampled `a~` it would also shrink the
//!    spread, against the temperature's entropy target), scaled as in TD3+BC
//!    (Fujimoto and Gu 2021) by the batch's `|Q|` so that `beta` is free of
//!    the reward's units:
//!    `J_pi += beta * q_scale * (1 / D) sum_i m_i ||a^_i - a_i||^2`,
//!    `q_scale = mean_i |min_k Q_k(s_i, a~_i)|`, held constant in the
//!    gradient, `D = sum_i m_i` the batch's demonstrations (so the term keeps
//!    its weight as new transitions dilute the demonstrations in the
//!    buffer). TD3+BC's `alpha = 2.5` is `beta = 0.4` on an all-demonstration
//!    batch.
//! 5. Temperature: `J(alpha) = mean_i(-alpha (log pi(a~|s) + H_0))` over
//!    `log alpha`, `H_0 = -|A|`.
//! 6. Targets: `theta'_k <- tau theta_k + (1 - tau) theta'_k`.
//!
//! Everything is generic over [`Real`] so the loss gradients can be checked
//! in `f64`.

use aerocharge_core::rng::{self, Rng};
use serde::{Deserialize, Serialize};

use super::common::{
    both, check_common, concat_rows, explore_gaussian, load_batch, q_forward, require, to_t,
    ConfigError,
};
use crate::nn::adam::Adam;
use crate::nn::gaussian::{self, HeadCache};
use crate::nn::mlp::{Mlp, MlpCache};
use crate::nn::Real;
use crate::replay::Batch;

/// SAC's hyperparameters (`docs/model.md` "Learning defaults").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Hidden layer widths of actor and critics. Default [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate of every network and of `log alpha`. Default 3e-4.
    pub lr: f64,
    /// Discount `gamma`. Default 0.99.
    pub gamma: f64,
    /// Polyak coefficient `tau`. Default 0.005.
    pub tau: f64,
    /// PFAM (SimAM) after the actor's first hidden layer. Default true.
    pub pfam: bool,
    /// SimAM's `lambda`. Default 1e-4.
    pub pfam_lambda: f64,
    /// Value-based reward centering. Default true.
    pub vrc: bool,
    /// VRC's step factor `eta`. Default 0.01.
    pub vrc_eta: f64,
    /// The step size `lr` in VRC's `r_bar += eta lr mean(delta)`; unset, the
    /// critics' learning rate (`docs/model.md`, so `eta lr = 3e-6`, which leaves
    /// `r_bar` nearly inert: `docs/learning.md`). Default unset.
    #[serde(default)]
    pub vrc_lr: Option<f64>,
    /// Target entropy of the temperature loss, nats; unset, `-|A|` (SAC's
    /// rule, -3 here). Default unset.
    #[serde(default)]
    pub target_entropy: Option<f64>,
    /// Initial `log alpha`. Default 0 (alpha = 1).
    pub init_log_alpha: f64,
    /// Weight `beta` of the behaviour-cloning term on demonstrations
    /// (step 4); needs `warmup = "tour"` or `"planner"`. Default 0 (off:
    /// plain SAC).
    #[serde(default)]
    pub bc_weight: f64,
}

impl SacConfig {
    /// Checks every field; the error names it (`table.key`) and its range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_common(
            ["sac.lr", "sac.gamma", "sac.tau"],
            self.lr,
            self.gamma,
            Some(self.tau),
        )?;
        let finite_pos = |x: f64| x > 0.0 && x.is_finite();
        require(
            finite_pos(self.pfam_lambda),
            "sac.pfam_lambda",
            "finite and > 0",
        )?;
        require(
            self.vrc_eta >= 0.0 && self.vrc_eta.is_finite(),
            "sac.vrc_eta",
            "finite and >= 0",
        )?;
        require(
            self.vrc_lr.is_none_or(finite_pos),
            "sac.vrc_lr",
            "finite and > 0",
        )?;
        require(
            self.target_entropy.is_none_or(f64::is_finite),
            "sac.target_entropy",
            "a finite number",
        )?;
        require(
            self.init_log_alpha.is_finite(),
            "sac.init_log_alpha",
            "a finite number",
        )?;
        require(
            self.bc_weight >= 0.0 && self.bc_weight.is_finite(),
            "sac.bc_weight",
            "finite and >= 0",
        )
    }
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            pfam: true,
            pfam_lambda: 1e-4,
            vrc: true,
            vrc_eta: 0.01,
            vrc_lr: None,
            target_entropy: None,
            init_log_alpha: 0.0,
            bc_weight: 0.0,
        }
    }
}

/// Step 3, value-based reward centering (Naik et al. 2024, `docs/model.md`):
/// `r_bar <- r_bar + eta lr mean(delta_centered)`.
pub fn vrc_step(r_bar: f64, eta: f64, lr: f64, mean_delta: f64) -> f64 {
    r_bar + eta * lr * mean_delta
}

/// What one update reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// `J_Q` summed over both critics.
    pub critic_loss: f64,
    /// `J_pi`, the behaviour-cloning term included.
    pub actor_loss: f64,
    /// The behaviour-cloning term's `(1 / D) sum_i m_i ||a^_i - a_i||^2`
    /// over the batch's `D` demonstrations (0 without any).
    pub bc_mse: f64,
    /// `alpha` after the update.
    pub alpha: f64,
    /// Mean `log pi(a~|s)`.
    pub log_prob: f64,
    /// `r_bar` after the update.
    pub r_bar: f64,
}

/// Step 4's result.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ActorLoss {
    /// `J_pi`, the behaviour-cloning term included.
    loss: f64,
    /// Mean `log pi(a~|s)`.
    mean_log_prob: f64,
    /// `(1 / D) sum_i m_i ||a^_i - a_i||^2`, `D = sum_i m_i`,
    /// `a^ = tanh(mean)`.
    bc_mse: f64,
    /// `mean_i |min_k Q_k(s_i, a~_i)|` (0 with `bc_weight = 0`).
    q_scale: f64,
}

/// The learned state: what a checkpoint holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacState<T> {
    /// Actor.
    pub actor: Mlp<T>,
    /// Critics.
    pub q: [Mlp<T>; 2],
    /// Target critics.
    pub q_target: [Mlp<T>; 2],
    /// Actor optimiser.
    pub actor_opt: Adam<T>,
    /// Critic optimisers.
    pub q_opt: [Adam<T>; 2],
    /// `log alpha` (one value) and its optimiser.
    pub log_alpha: Vec<T>,
    /// Optimiser of `log alpha`.
    pub alpha_opt: Adam<T>,
    /// VRC's average-reward estimate `r_bar`.
    pub r_bar: f64,
    /// Updates done.
    pub updates: u64,
}

/// Per-update working memory (no allocation once sized).
#[derive(Clone, Debug, Default)]
struct Work<T> {
    obs: Vec<T>,
    act: Vec<T>,
    rew: Vec<T>,
    next_obs: Vec<T>,
    done: Vec<T>,
    weight: Vec<T>,
    demo: Vec<T>,
    eps: Vec<T>,
    eps_next: Vec<T>,
    qin: Vec<T>,
    y: Vec<T>,
    q: [Vec<T>; 2],
    dq: [Vec<T>; 2],
    dqin: [Vec<T>; 2],
    ga: Vec<T>,
    gl: Vec<T>,
    dy: Vec<T>,
    td: Vec<f32>,
    g_actor: Vec<T>,
    g_q: [Vec<T>; 2],
    g_alpha: Vec<T>,
    actor_cache: MlpCache<T>,
    next_cache: MlpCache<T>,
    head_next: HeadCache<T>,
    q_cache: [MlpCache<T>; 2],
    head: HeadCache<T>,
}

/// SAC / SAC-PPV.
#[derive(Clone, Debug)]
pub struct Sac<T> {
    /// Hyperparameters.
    pub cfg: SacConfig,
    /// The learned state.
    pub st: SacState<T>,
    obs_dim: usize,
    act_dim: usize,
    parallel: bool,
    w: Work<T>,
}

/// One critic's share of `J_Q`: forward, `(1 / B) sum_i w_i (Q - y)^2 / 2`,
/// and its parameter gradient into `grad`.
#[allow(clippy::too_many_arguments)]
fn q_loss_grad<T: Real>(
    net: &Mlp<T>,
    qin: &[T],
    batch: usize,
    cache: &mut MlpCache<T>,
    y: &[T],
    weight: &[T],
    q: &mut Vec<T>,
    dq: &mut Vec<T>,
    grad: &mut Vec<T>,
) -> f64 {
    q_forward(net, qin, batch, cache, q);
    let inv_b = T::one() / T::c(batch as f64);
    let mut loss = 0.0;
    dq.clear();
    for i in 0..batch {
        let e = q[i] - y[i];
        loss += (T::c(0.5) * weight[i] * e * e * inv_b).f64();
        dq.push(weight[i] * e * inv_b);
    }
    grad.resize(net.n_params(), T::zero());
    net.backward(cache, dq, Some(grad), None);
    loss
}

impl<T: Real> Sac<T> {
    /// Fresh networks from `rng`.
    pub fn new(cfg: SacConfig, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Self {
        let hidden = cfg.hidden.len();
        let mut actor_sizes = vec![obs_dim];
        actor_sizes.extend(&cfg.hidden);
        actor_sizes.push(2 * act_dim);
        let mut pfam = vec![false; hidden];
        if cfg.pfam && hidden > 0 {
            pfam[0] = true;
        }
        let actor = Mlp::new(&actor_sizes, &pfam, cfg.pfam_lambda, rng);
        let mut q_sizes = vec![obs_dim + act_dim];
        q_sizes.extend(&cfg.hidden);
        q_sizes.push(1);
        let no = vec![false; hidden];
        let q: [Mlp<T>; 2] = [
            Mlp::new(&q_sizes, &no, 0.0, rng),
            Mlp::new(&q_sizes, &no, 0.0, rng),
        ];
        let st = SacState {
            actor_opt: Adam::new(actor.n_params(), cfg.lr),
            q_opt: [
                Adam::new(q[0].n_params(), cfg.lr),
                Adam::new(q[1].n_params(), cfg.lr),
            ],
            q_target: q.clone(),
            q,
            actor,
            log_alpha: vec![T::c(cfg.init_log_alpha)],
            alpha_opt: Adam::new(1, cfg.lr),
            r_bar: 0.0,
            updates: 0,
        };
        Sac::from_state(cfg, st, obs_dim, act_dim)
    }

    /// Resumes from a saved state.
    pub fn from_state(cfg: SacConfig, st: SacState<T>, obs_dim: usize, act_dim: usize) -> Self {
        Sac {
            cfg,
            st,
            obs_dim,
            act_dim,
            parallel: false,
            w: Work::default(),
        }
    }

    /// Runs the two critics' work on two threads (rayon). The results are
    /// bit-identical either way: each critic is computed by one thread in
    /// the same order.
    pub fn set_parallel(&mut self, on: bool) {
        self.parallel = on;
    }

    /// `alpha = exp(log alpha)`.
    pub fn alpha(&self) -> T {
        self.st.log_alpha[0].exp()
    }

    /// Target entropy `H_0 = -|A|`.
    pub fn target_entropy(&self) -> f64 {
        self.cfg.target_entropy.unwrap_or(-(self.act_dim as f64))
    }

    /// The TD errors `delta_i` of the last update (PER's new priorities).
    pub fn td_errors(&self) -> &[f32] {
        &self.w.td
    }

    /// A stochastic action for one observation (exploration).
    pub fn act(&mut self, obs: &[f32], rng: &mut Rng) -> Vec<f32> {
        let w = &mut self.w;
        let bufs = (&mut w.obs, &mut w.eps, &mut w.actor_cache, &mut w.head);
        explore_gaussian(&self.st.actor, obs, self.act_dim, rng, bufs)
    }

    /// A stochastic action for one observation and its `log pi(a|s)`.
    pub fn act_with_log_prob(&mut self, obs: &[f32], rng: &mut Rng) -> (Vec<f32>, f64) {
        let a = self.act(obs, rng);
        (a, self.w.head.log_prob[0].f64())
    }

    /// Both critics' `Q_k(s, a)` for one observation and action.
    pub fn q_values(&mut self, obs: &[f32], act: &[f32]) -> [f64; 2] {
        let w = &mut self.w;
        w.qin.clear();
        w.qin.extend(obs.iter().chain(act).map(|&v| T::c(v as f64)));
        let [n0, n1] = &self.st.q;
        let [c0, c1] = &mut w.q_cache;
        [
            n0.forward(&w.qin, 1, c0)[0].f64(),
            n1.forward(&w.qin, 1, c1)[0].f64(),
        ]
    }

    /// Copies the minibatch into the working precision.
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
        to_t(&b.demo, &mut w.demo);
    }

    /// Draws the noise of the target actions `a'` and of the policy actions
    /// `a~`, `n` values each (in that order).
    fn draw_eps(&mut self, n: usize, rng: &mut Rng) {
        for e in [&mut self.w.eps_next, &mut self.w.eps] {
            e.clear();
            e.extend((0..n).map(|_| T::c(rng::standard_normal(rng) as f64)));
        }
    }

    /// `a' ~ pi(.|s')` and `a~ ~ pi(.|s)`: both depend on the actor alone,
    /// so they are sampled together (side by side when parallel) before the
    /// critics move.
    fn sample_actions(&mut self, batch: usize) {
        let ad = self.act_dim;
        let actor = &self.st.actor;
        let w = &mut self.w;
        let (next_obs, eps_next, next_cache, head_next) = (
            &w.next_obs,
            &w.eps_next,
            &mut w.next_cache,
            &mut w.head_next,
        );
        let (obs, eps, cache, head) = (&w.obs, &w.eps, &mut w.actor_cache, &mut w.head);
        both(
            self.parallel,
            || {
                let y = actor.forward(next_obs, batch, next_cache);
                gaussian::sample(y, eps_next, batch, ad, head_next);
            },
            || {
                let y = actor.forward(obs, batch, cache);
                gaussian::sample(y, eps, batch, ad, head);
            },
        );
    }

    /// Steps 1-2: the target and the critic loss; gradients into `g_q`,
    /// TD errors into `td`. Needs [`Sac::sample_actions`] first.
    /// Returns `(J_Q, mean delta)`.
    fn critic_loss(&mut self, batch: usize) -> (f64, f64) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let gamma = T::c(self.cfg.gamma);
        let alpha = self.alpha();
        let r_bar = T::c(if self.cfg.vrc { self.st.r_bar } else { 0.0 });
        let par = self.parallel;
        let w = &mut self.w;
        // 1. y = (r - r_bar) + gamma (1 - d) (min Q'(s', a') - alpha log pi(a'|s'))
        concat_rows(&w.next_obs, od, &w.head_next.action, ad, batch, &mut w.qin);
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
        w.y.resize(batch, T::zero());
        for i in 0..batch {
            let min_q = w.q[0][i].min(w.q[1][i]);
            let soft = min_q - alpha * w.head_next.log_prob[i];
            w.y[i] = (w.rew[i] - r_bar) + gamma * (T::one() - w.done[i]) * soft;
        }
        // 2. J_Q = sum_k mean_i w_i (Q_k - y)^2 / 2
        concat_rows(&w.obs, od, &w.act, ad, batch, &mut w.qin);
        let (l0, l1) = {
            let [n0, n1] = &self.st.q;
            let [c0, c1] = &mut w.q_cache;
            let [v0, v1] = &mut w.q;
            let [d0, d1] = &mut w.dq;
            let [g0, g1] = &mut w.g_q;
            let (qin, y, wt) = (&w.qin, &w.y, &w.weight);
            both(
                par,
                || q_loss_grad(n0, qin, batch, c0, y, wt, v0, d0, g0),
                || q_loss_grad(n1, qin, batch, c1, y, wt, v1, d1, g1),
            )
        };
        // delta_i = y_i - (Q_1 + Q_2) / 2
        w.td.clear();
        let mut mean = 0.0;
        for i in 0..batch {
            let d = w.y[i] - T::c(0.5) * (w.q[0][i] + w.q[1][i]);
            w.td.push(d.f64() as f32);
            mean += d.f64();
        }
        (l0 + l1, mean / batch as f64)
    }

    /// Step 4: the actor loss; gradient into `g_actor`. Needs
    /// [`Sac::sample_actions`] first.
    fn actor_loss(&mut self, batch: usize) -> ActorLoss {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let alpha = self.alpha();
        let beta = self.cfg.bc_weight;
        let par = self.parallel;
        let w = &mut self.w;
        concat_rows(&w.obs, od, &w.head.action, ad, batch, &mut w.qin);
        let inv_b = T::one() / T::c(batch as f64);
        {
            let [n0, n1] = &self.st.q;
            let [c0, c1] = &mut w.q_cache;
            let [v0, v1] = &mut w.q;
            let qin = &w.qin;
            both(
                par,
                || q_forward(n0, qin, batch, c0, v0),
                || q_forward(n1, qin, batch, c1, v1),
            );
            // dJ/dQ_k = -1/B on the smaller critic only
            let [d0, d1] = &mut w.dq;
            d0.clear();
            d1.clear();
            for i in 0..batch {
                let first = v0[i] <= v1[i];
                d0.push(if first { -inv_b } else { T::zero() });
                d1.push(if first { T::zero() } else { -inv_b });
            }
            // only the action columns of dJ/d(s, a) are needed
            let [x0, x1] = &mut w.dqin;
            x0.resize(batch * ad, T::zero());
            x1.resize(batch * ad, T::zero());
            both(
                par,
                || n0.backward(c0, d0, None, Some((x0, od))),
                || n1.backward(c1, d1, None, Some((x1, od))),
            );
        }
        let (mut loss, mut mean_lp) = (0.0, 0.0);
        w.ga.resize(batch * ad, T::zero());
        w.gl.resize(batch, T::zero());
        for i in 0..batch {
            let lp = w.head.log_prob[i];
            loss += ((alpha * lp - w.q[0][i].min(w.q[1][i])) * inv_b).f64();
            mean_lp += lp.f64();
            for j in 0..ad {
                w.ga[i * ad + j] = w.dqin[0][i * ad + j] + w.dqin[1][i * ad + j];
            }
            w.gl[i] = alpha * inv_b;
        }
        w.dy.resize(batch * 2 * ad, T::zero());
        gaussian::backward(&w.head, &w.ga, &w.gl, &mut w.dy);
        // behaviour cloning on a^ = tanh(mean), the mean read from the
        // actor's output on s (its last forward, in sample_actions):
        // beta q_scale (1/D) sum_i m_i ||a^_i - a_i||^2, q_scale = mean_i
        // |min_k Q_k| held constant, D = sum_i m_i; its gradient goes
        // straight to the mean outputs, d a^/d mean = 1 - a^2
        let (mut bc_mse, mut q_scale) = (0.0, 0.0);
        let demos: f64 = if beta > 0.0 {
            w.demo.iter().map(|m| m.f64()).sum()
        } else {
            0.0
        };
        if demos > 0.0 {
            let y = w.actor_cache.out();
            q_scale = (0..batch)
                .map(|i| w.q[0][i].min(w.q[1][i]).f64().abs())
                .sum::<f64>()
                / batch as f64;
            let inv_d = T::c(1.0 / demos);
            let k = T::c(2.0 * beta * q_scale) * inv_d;
            for i in 0..batch {
                let m = w.demo[i];
                if m == T::zero() {
                    continue;
                }
                for j in 0..ad {
                    let a_hat = y[i * 2 * ad + j].tanh();
                    let e = a_hat - w.act[i * ad + j];
                    bc_mse += (m * e * e * inv_d).f64();
                    w.dy[i * 2 * ad + j] += k * m * e * (T::one() - a_hat * a_hat);
                }
            }
            loss += beta * q_scale * bc_mse;
        }
        w.g_actor.resize(self.st.actor.n_params(), T::zero());
        self.st
            .actor
            .backward(&mut w.actor_cache, &w.dy, Some(&mut w.g_actor), None);
        ActorLoss {
            loss,
            mean_log_prob: mean_lp / batch as f64,
            bc_mse,
            q_scale,
        }
    }

    /// Step 5: `J(alpha) = -alpha (mean log pi + H_0)` and its gradient in
    /// `log alpha`, which equals `J(alpha)` itself.
    fn alpha_loss(&mut self, mean_log_prob: f64) -> f64 {
        let alpha = self.alpha().f64();
        let loss = -alpha * (mean_log_prob + self.target_entropy());
        self.w.g_alpha.clear();
        self.w.g_alpha.push(T::c(loss));
        loss
    }

    /// One full update (steps 1-6) on `b`.
    pub fn update(&mut self, b: &Batch, rng: &mut Rng) -> UpdateStats {
        let n = b.size;
        self.load(b);
        self.draw_eps(n * self.act_dim, rng);
        self.sample_actions(n);
        let (critic_loss, mean_td) = self.critic_loss(n);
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
        if self.cfg.vrc {
            let lr = self.cfg.vrc_lr.unwrap_or(self.cfg.lr);
            self.st.r_bar = vrc_step(self.st.r_bar, self.cfg.vrc_eta, lr, mean_td);
        }
        let ActorLoss {
            loss: actor_loss,
            mean_log_prob: log_prob,
            bc_mse,
            ..
        } = self.actor_loss(n);
        self.st
            .actor_opt
            .step(&mut self.st.actor.params, &self.w.g_actor);
        self.alpha_loss(log_prob);
        self.st
            .alpha_opt
            .step(&mut self.st.log_alpha, &self.w.g_alpha);
        let tau = T::c(self.cfg.tau);
        {
            let [q0, q1] = &self.st.q;
            let [t0, t1] = &mut self.st.q_target;
            both(
                self.parallel,
                || t0.polyak_from(q0, tau),
                || t1.polyak_from(q1, tau),
            );
        }
        self.st.updates += 1;
        UpdateStats {
            critic_loss,
            actor_loss,
            bc_mse,
            alpha: self.alpha().f64(),
            log_prob,
            r_bar: self.st.r_bar,
        }
    }

    /// Matrix-product FLOPs of one update at batch `b` (2 per multiply-add),
    /// counting what [`Sac::update`] computes: the target (actor forward on
    /// `s'`, twin target critics forward), the critics (forward, weight
    /// gradients, input gradients past the first layer), and the actor step
    /// (actor forward, twin critics forward and input gradients past the
    /// first layer plus the first layer's action columns, actor backward).
    pub fn update_flops(&self, b: usize) -> f64 {
        let (a, q) = (&self.st.actor, &self.st.q[0]);
        let (af, ax) = (a.macs() as f64, a.macs_after_first() as f64);
        let (qf, qx) = (q.macs() as f64, q.macs_after_first() as f64);
        let q_first_action = (self.act_dim * q.sizes[1]) as f64;
        let target = af + 2.0 * qf;
        let critics = 2.0 * (qf + qf + qx);
        let actor = af + 2.0 * (qf + qx + q_first_action) + af + ax;
        2.0 * (target + critics + actor) * b as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::check::rel;

    fn tiny(vrc: bool) -> (Sac<f64>, Batch) {
        let mut r = rng::seeded(4);
        let cfg = SacConfig {
            hidden: vec![6, 5],
            vrc,
            ..SacConfig::default()
        };
        let mut sac = Sac::<f64>::new(cfg, 3, 2, &mut r);
        sac.st.r_bar = 0.3;
        sac.st.log_alpha[0] = -0.7;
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
            weight: vec![1.0, 0.5, 0.8, 0.25],
            demo: vec![1.0, 0.0, 1.0, 0.0],
        };
        sac.load(&b);
        sac.draw_eps(n * 2, &mut r);
        sac.sample_actions(n);
        (sac, b)
    }

    /// dJ/dtheta by central differences over parameter `i` of network
    /// `which` (0 actor, 1 and 2 the critics).
    fn fd(sac: &mut Sac<f64>, which: usize, i: usize, loss: impl Fn(&mut Sac<f64>) -> f64) -> f64 {
        fn param(s: &mut Sac<f64>, which: usize, i: usize) -> &mut f64 {
            match which {
                0 => &mut s.st.actor.params[i],
                k => &mut s.st.q[k - 1].params[i],
            }
        }
        let h = 1e-6;
        let x0 = *param(sac, which, i);
        *param(sac, which, i) = x0 + h;
        let fp = loss(sac);
        *param(sac, which, i) = x0 - h;
        let fm = loss(sac);
        *param(sac, which, i) = x0;
        (fp - fm) / (2.0 * h)
    }

    #[test]
    fn critic_loss_gradient() {
        for vrc in [false, true] {
            let (mut sac, _) = tiny(vrc);
            sac.critic_loss(4);
            let g = sac.w.g_q.clone();
            for k in 0..2 {
                for i in (0..sac.st.q[k].n_params()).step_by(3) {
                    let num = fd(&mut sac, 1 + k, i, |s| s.critic_loss(4).0);
                    assert!(
                        rel(num, g[k][i], 1e-7) < 1e-5,
                        "vrc {vrc} q{k} p{i}: {num} vs {}",
                        g[k][i]
                    );
                }
            }
        }
    }

    #[test]
    fn td_errors_and_weighted_loss() {
        let (mut sac, _) = tiny(true);
        let (loss, mean_td) = sac.critic_loss(4);
        // J_Q = sum_k mean_i w_i (Q_k - y)^2 / 2, recomputed from the stored pieces
        let w = sac.w.weight.clone();
        let mut want = 0.0;
        for k in 0..2 {
            for i in 0..4 {
                want += 0.5 * w[i] * (sac.w.q[k][i] - sac.w.y[i]).powi(2) / 4.0;
            }
        }
        assert!((loss - want).abs() < 1e-12);
        let td: f64 = sac.td_errors().iter().map(|&d| d as f64).sum::<f64>() / 4.0;
        assert!((td - mean_td).abs() < 1e-6);
        // the terminal row's target has no bootstrap: y = r - r_bar
        assert!((sac.w.y[1] - (sac.w.rew[1] - 0.3)).abs() < 1e-12);
    }

    #[test]
    fn actor_loss_gradient() {
        let (mut sac, _) = tiny(false);
        sac.actor_loss(4);
        let g = sac.w.g_actor.clone();
        for i in 0..sac.st.actor.n_params() {
            let num = fd(&mut sac, 0, i, |s| {
                s.sample_actions(4);
                s.actor_loss(4).loss
            });
            assert!(rel(num, g[i], 1e-7) < 1e-5, "p{i}: {num} vs {}", g[i]);
        }
    }

    /// The behaviour-cloning term's gradient: with `beta` on, the actor's
    /// gradient moves by `beta q_scale d(bc_mse)/dtheta`, and `bc_mse` is the
    /// mean over the batch of the squared distance on the demonstration rows
    /// (rows 0 and 2 of `tiny`) alone, averaged over those two.
    #[test]
    fn behaviour_cloning_gradient() {
        let (mut plain, _) = tiny(false);
        let off = plain.actor_loss(4);
        assert_eq!((off.bc_mse, off.q_scale), (0.0, 0.0));
        let g0 = plain.w.g_actor.clone();
        let (mut sac, _) = tiny(false);
        sac.cfg.bc_weight = 0.4;
        let on = sac.actor_loss(4);
        let g1 = sac.w.g_actor.clone();
        // bc_mse by hand from the sampled and the stored actions
        // the actor's output rows are (mean_0, mean_1, r_0, r_1)
        let (y, d) = (sac.w.actor_cache.out(), &sac.w.act);
        let mut want = 0.0;
        for i in [0, 2] {
            for j in 0..2 {
                want += (y[i * 4 + j].tanh() - d[i * 2 + j]).powi(2) / 2.0;
            }
        }
        assert!(want > 1e-3 && (on.bc_mse - want).abs() < 1e-12);
        let q_scale = (0..4)
            .map(|i| sac.w.q[0][i].min(sac.w.q[1][i]).abs())
            .sum::<f64>()
            / 4.0;
        assert!((on.q_scale - q_scale).abs() < 1e-12 && q_scale > 1e-3);
        assert!((on.loss - off.loss - 0.4 * q_scale * want).abs() < 1e-12);
        for i in 0..sac.st.actor.n_params() {
            let num = fd(&mut sac, 0, i, |s| {
                s.sample_actions(4);
                s.actor_loss(4).bc_mse
            });
            let got = (g1[i] - g0[i]) / (0.4 * q_scale);
            assert!(rel(num, got, 1e-7) < 1e-5, "p{i}: {num} vs {got}");
        }
        // a batch without demonstrations: plain SAC's loss and gradient
        let (mut none, _) = tiny(false);
        none.cfg.bc_weight = 0.4;
        none.w.demo.iter_mut().for_each(|m| *m = 0.0);
        assert_eq!(none.actor_loss(4), off);
        assert_eq!(none.w.g_actor, g0);
    }

    /// With the Q term and the entropy switched off in effect (a tiny
    /// temperature, critics that never learn), the BC term alone pulls the
    /// deterministic action onto the demonstrations.
    #[test]
    fn behaviour_cloning_imitates_the_demonstrations() {
        let mut r = rng::seeded(8);
        let cfg = SacConfig {
            hidden: vec![16, 16],
            lr: 3e-3,
            bc_weight: 1e4,
            init_log_alpha: -12.0,
            target_entropy: Some(-1e-9),
            vrc: false,
            pfam: false,
            ..SacConfig::default()
        };
        let mut sac = Sac::<f64>::new(cfg, 2, 2, &mut r);
        let n = 32;
        let obs: Vec<f32> = (0..2 * n)
            .map(|_| 2.0 * rng::uniform(&mut r) - 1.0)
            .collect();
        // the demonstrator: a = (0.5 x, -0.5 y)
        let act: Vec<f32> = (0..n)
            .flat_map(|i| [0.5 * obs[2 * i], -0.5 * obs[2 * i + 1]])
            .collect();
        let b = Batch {
            size: n,
            obs: obs.clone(),
            act: act.clone(),
            rew: vec![1.0; n],
            next_obs: obs.clone(),
            done: vec![1.0; n],
            idx: (0..n).collect(),
            weight: vec![1.0; n],
            demo: vec![1.0; n],
        };
        let err = |s: &Sac<f64>| {
            let mut c = MlpCache::default();
            let o: Vec<f64> = obs.iter().map(|&v| v as f64).collect();
            let y = s.st.actor.forward(&o, n, &mut c);
            (0..n)
                .flat_map(|i| (0..2).map(move |j| (i, j)))
                .map(|(i, j)| (y[i * 4 + j].tanh() - act[i * 2 + j] as f64).powi(2))
                .sum::<f64>()
                / (2 * n) as f64
        };
        let before = err(&sac);
        let mut last = UpdateStats::default();
        for _ in 0..1500 {
            last = sac.update(&b, &mut r);
        }
        let after = err(&sac);
        assert!(last.bc_mse > 0.0);
        assert!(
            after < 0.01 * before && after < 2e-3,
            "deterministic MSE {before} -> {after}"
        );
    }

    #[test]
    fn temperature_loss_gradient() {
        let (mut sac, _) = tiny(false);
        let lp = -1.2;
        sac.alpha_loss(lp);
        let g = sac.w.g_alpha[0];
        let h = 1e-6;
        let x0 = sac.st.log_alpha[0];
        let j = |la: f64| -la.exp() * (lp + sac.target_entropy());
        let num = (j(x0 + h) - j(x0 - h)) / (2.0 * h);
        assert!(rel(num, g, 1e-9) < 1e-7);
    }

    #[test]
    fn vrc_moves_r_bar_by_eta_lr_mean_td() {
        let (mut sac, b) = tiny(true);
        let before = sac.st.r_bar;
        // the update draws the target noise first: replay that draw on a probe
        let mut probe = sac.clone();
        probe.draw_eps(8, &mut rng::seeded(99));
        probe.sample_actions(4);
        let (_, mean_td) = probe.critic_loss(4);
        sac.update(&b, &mut rng::seeded(99));
        let want = before + 0.01 * 3e-4 * mean_td;
        assert!(
            (sac.st.r_bar - want).abs() < 1e-15,
            "{} vs {want}",
            sac.st.r_bar
        );
        assert!(mean_td.abs() > 1e-3);
        // and without VRC it stays put
        let (mut plain, b) = tiny(false);
        plain.update(&b, &mut rng::seeded(99));
        assert_eq!(plain.st.r_bar, 0.3);
    }

    /// A continuing MDP with a known average reward: a ring of 40 states,
    /// the walk moves one step clockwise with probability 0.7 (else stays),
    /// reward 1 in state 0 and 0.1 elsewhere. The stationary distribution is
    /// uniform, so the average reward is `(1 + 39 * 0.1) / 40 = 0.1225`.
    /// Tabular TD(0) on centered rewards with `vrc_step` (docs/model.md's eta =
    /// 0.01, gamma = 0.99) drives `r_bar` to it, up to the known offset of
    /// value-based centering in the discounted tabular case:
    /// `r_bar* = r(pi) / (1 + (1 - gamma) / (eta S))` (here 1.025).
    #[test]
    fn vrc_converges_to_the_average_reward() {
        let (s_n, gamma, eta, lr) = (40usize, 0.99, 0.01, 0.1);
        let reward = |s: usize| if s == 0 { 1.0 } else { 0.1 };
        let avg = (1.0 + 39.0 * 0.1) / 40.0;
        let mut v = vec![0.0f64; s_n];
        let mut r_bar = 0.0;
        let mut r = rng::seeded(17);
        let mut s = 0usize;
        let steps = 3_000_000;
        let mut tail = 0.0;
        for t in 0..steps {
            let next = if rng::uniform(&mut r) < 0.7 {
                (s + 1) % s_n
            } else {
                s
            };
            let delta = reward(s) - r_bar + gamma * v[next] - v[s];
            v[s] += lr * delta;
            r_bar = vrc_step(r_bar, eta, lr, delta);
            s = next;
            if t >= steps - 100_000 {
                tail += r_bar / 100_000.0;
            }
        }
        let want = avg / (1.0 + (1.0 - gamma) / (eta * s_n as f64));
        assert!(
            (tail - want).abs() < 0.01 * want,
            "r_bar {tail} vs {want} (average reward {avg})"
        );
        assert!((tail - avg).abs() < 0.05 * avg);
    }

    impl crate::algo::toy::ToyAgent for Sac<f32> {
        fn explore(&mut self, o: &[f32], r: &mut Rng) -> Vec<f32> {
            self.act(o, r)
        }
        fn learn(&mut self, b: &Batch, r: &mut Rng) {
            self.update(b, r);
        }
        fn greedy(&mut self, o: &[f32]) -> Vec<f32> {
            let mut c = MlpCache::default();
            let y = self.st.actor.forward(o, 1, &mut c);
            (0..self.act_dim).map(|j| y[j].tanh()).collect()
        }
    }

    #[test]
    fn solves_point_to_target() {
        let cfg = SacConfig {
            hidden: vec![64, 64],
            lr: 1e-3,
            ..SacConfig::default()
        };
        let mut r = rng::seeded(2024);
        let mut sac = Sac::<f32>::new(cfg, 2, 2, &mut r);
        let mean = crate::algo::toy::point_task_return(&mut sac, &mut r, 6000, 500);
        assert!(
            mean > -5.0,
            "mean deterministic return {mean} (random is about -17)"
        );
    }

    #[test]
    fn parallel_critics_are_bit_identical() {
        let mut r = rng::seeded(12);
        let cfg = SacConfig {
            hidden: vec![32, 32],
            ..SacConfig::default()
        };
        let mut a = Sac::<f32>::new(cfg, 5, 3, &mut r);
        let mut b = a.clone();
        b.set_parallel(true);
        let n = 16;
        let mut u = |k: usize| (0..k).map(|_| rng::uniform(&mut r)).collect::<Vec<f32>>();
        let batch = Batch {
            size: n,
            obs: u(n * 5),
            act: u(n * 3),
            rew: u(n),
            next_obs: u(n * 5),
            done: vec![0.0; n],
            idx: (0..n).collect(),
            weight: u(n),
            demo: vec![0.0; n],
        };
        let (mut ra, mut rb) = (rng::seeded(1), rng::seeded(1));
        for _ in 0..3 {
            assert_eq!(a.update(&batch, &mut ra), b.update(&batch, &mut rb));
        }
        assert_eq!(a.st, b.st);
        assert_eq!(a.td_errors(), b.td_errors());
    }
}
