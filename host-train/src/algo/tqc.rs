//! TQC (Kuznetsov et al. 2020): truncated quantile critics with SAC's actor
//! and temperature, after SB3-contrib's implementation.
//!
//! `N = 5` critics each output `M = 25` quantiles of the return at
//! `tau_m = (2m + 1) / 2M`. One update on `(s, a, r, s', d)`:
//!
//! 1. `a' ~ pi(.|s')`; pool the `N M` target quantiles `Z'_n(s', a')`, sort
//!    them, drop the top `d N` (`d = 2` per critic: 10 of 125) and form the
//!    targets `y_j = r + gamma (1 - d) (z_(j) - alpha log pi(a'|s'))`,
//! 2. each critic minimises the quantile Huber loss (`kappa = 1`)
//!    `L_n = mean_{b, j} sum_m |tau_m - 1{u < 0}| huber(u)`, `u = y_bj - Z_n,m(s_b, a_b)`;
//!    the critics' loss is `mean_n L_n`,
//! 3. actor: `J_pi = mean_b(alpha log pi(a~|s) - mean_{n,m} Z_n,m(s, a~))`,
//! 4. temperature as in SAC (target `-|A|`), Polyak on the target critics.

use aerocharge_core::rng::{self, Rng};
use serde::{Deserialize, Serialize};

use super::common::concat_rows;
use super::common::{check_common, explore_gaussian, load_batch, q_forward, require, ConfigError};
use crate::nn::adam::Adam;
use crate::nn::gaussian::{self, HeadCache};
use crate::nn::mlp::{Mlp, MlpCache};
use crate::nn::Real;
use crate::replay::Batch;

/// TQC's hyperparameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TqcConfig {
    /// Hidden widths. Default [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate. Default 3e-4.
    pub lr: f64,
    /// Discount. Default 0.99.
    pub gamma: f64,
    /// Polyak coefficient. Default 0.005.
    pub tau: f64,
    /// Critics. Default 5.
    pub n_critics: usize,
    /// Quantiles per critic. Default 25.
    pub n_quantiles: usize,
    /// Top quantiles dropped per critic in the target. Default 2.
    pub drop_per_critic: usize,
    /// Initial `log alpha`. Default 0.
    pub init_log_alpha: f64,
}

impl TqcConfig {
    /// Checks every field; the error names it (`table.key`) and its range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_common(
            ["tqc.lr", "tqc.gamma", "tqc.tau"],
            self.lr,
            self.gamma,
            Some(self.tau),
        )?;
        require(self.n_critics >= 1, "tqc.n_critics", ">= 1")?;
        require(self.n_quantiles >= 1, "tqc.n_quantiles", ">= 1")?;
        require(
            self.drop_per_critic < self.n_quantiles,
            "tqc.drop_per_critic",
            "< n_quantiles",
        )?;
        require(
            self.init_log_alpha.is_finite(),
            "tqc.init_log_alpha",
            "a finite number",
        )
    }
}

impl Default for TqcConfig {
    fn default() -> Self {
        TqcConfig {
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            n_critics: 5,
            n_quantiles: 25,
            drop_per_critic: 2,
            init_log_alpha: 0.0,
        }
    }
}

/// TQC's learned state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TqcState<T> {
    /// Actor `s -> (mean, r)`.
    pub actor: Mlp<T>,
    /// Quantile critics.
    pub q: Vec<Mlp<T>>,
    /// Target critics.
    pub q_target: Vec<Mlp<T>>,
    /// Actor optimiser.
    pub actor_opt: Adam<T>,
    /// Critic optimisers.
    pub q_opt: Vec<Adam<T>>,
    /// `log alpha`.
    pub log_alpha: Vec<T>,
    /// Its optimiser.
    pub alpha_opt: Adam<T>,
    /// Updates done.
    pub updates: u64,
}

/// The quantile Huber loss of one critic (`kappa = 1`) and its gradient:
/// `z` is `batch x m` (the critic's quantiles), `y` is `batch x j` (the
/// targets); returns `mean_{b, j} sum_m |tau_m - 1{u < 0}| huber(u)` with
/// `u = y_bj - z_bm`, and writes `dL/dz` (scaled by `scale`) into `grad`.
pub fn quantile_huber<T: Real>(
    z: &[T],
    y: &[T],
    batch: usize,
    m: usize,
    scale: T,
    grad: &mut [T],
) -> f64 {
    // The inner sum over the `j` targets is the update's hot loop (batch
    // 256 x 25 quantiles x 115 targets x 5 critics = 3.7 M terms). It runs
    // branch-free over `LANES` independent accumulators, in a fixed order
    // (lane l takes targets l, l + LANES, ...; the lanes are summed 0..LANES),
    // so that the compiler can keep it in vector registers:
    //   huber(u) = c (|u| - c / 2) with c = min(|u|, 1),
    //   huber'(u) = clamp(u, -1, 1),
    //   |tau - 1{u < 0}| = tau, or 1 - tau where u < 0.
    const LANES: usize = 8;
    let j = y.len() / batch;
    let norm = T::one() / T::c((batch * j) as f64);
    let (one, half) = (T::one(), T::c(0.5));
    let mut loss = 0.0;
    for b in 0..batch {
        let row = &y[b * j..(b + 1) * j];
        let chunks = row.chunks_exact(LANES);
        let rest = chunks.remainder();
        for q in 0..m {
            let tau = T::c((2 * q + 1) as f64 / (2 * m) as f64);
            let zq = z[b * m + q];
            let mut lh = [T::zero(); LANES];
            let mut lg = [T::zero(); LANES];
            // one chunk of LANES targets, each step a pass over the lanes
            let block = |yt: &[T; LANES], lh: &mut [T; LANES], lg: &mut [T; LANES]| {
                let mut u = [T::zero(); LANES];
                for l in 0..LANES {
                    u[l] = yt[l] - zq;
                }
                for l in 0..LANES {
                    let w = if u[l] < T::zero() { one - tau } else { tau };
                    let a = u[l].abs();
                    let c = a.min(one);
                    lh[l] += w * (c * (a - half * c));
                    lg[l] += w * u[l].max(-one).min(one);
                }
            };
            for chunk in chunks.clone() {
                let yt: &[T; LANES] = chunk.try_into().expect("chunks of LANES");
                block(yt, &mut lh, &mut lg);
            }
            if !rest.is_empty() {
                // the tail in lanes 0..len; the other lanes get u = 0 (no loss, no gradient)
                let mut yt = [zq; LANES];
                yt[..rest.len()].copy_from_slice(rest);
                block(&yt, &mut lh, &mut lg);
            }
            let (mut h, mut g) = (T::zero(), T::zero());
            for l in 0..LANES {
                h += lh[l];
                g += lg[l];
            }
            loss += (h * norm).f64();
            // du/dz = -1
            grad[b * m + q] = -(g * norm) * scale;
        }
    }
    loss * scale.f64()
}

/// Sorts each row of `pooled` (`batch x k`) and keeps its lowest
/// `k - drop` values in `out`: the truncated target atoms.
pub fn truncate<T: Real>(pooled: &mut [T], batch: usize, drop: usize, out: &mut Vec<T>) {
    let k = pooled.len() / batch;
    out.clear();
    for row in pooled.chunks_exact_mut(k) {
        row.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        out.extend_from_slice(&row[..k - drop]);
    }
}

#[derive(Clone, Debug, Default)]
struct Work<T> {
    obs: Vec<T>,
    act: Vec<T>,
    rew: Vec<T>,
    next_obs: Vec<T>,
    done: Vec<T>,
    eps: Vec<T>,
    eps_next: Vec<T>,
    qin: Vec<T>,
    pooled: Vec<T>,
    y: Vec<T>,
    z: Vec<T>,
    dz: Vec<T>,
    dqin: Vec<T>,
    ga: Vec<T>,
    gl: Vec<T>,
    dy: Vec<T>,
    g_actor: Vec<T>,
    g_q: Vec<Vec<T>>,
    g_alpha: Vec<T>,
    actor_cache: MlpCache<T>,
    next_cache: MlpCache<T>,
    q_cache: MlpCache<T>,
    head: HeadCache<T>,
    head_next: HeadCache<T>,
}

/// TQC.
#[derive(Clone, Debug)]
pub struct Tqc<T> {
    /// Hyperparameters.
    pub cfg: TqcConfig,
    /// Learned state.
    pub st: TqcState<T>,
    obs_dim: usize,
    act_dim: usize,
    w: Work<T>,
}

impl<T: Real> Tqc<T> {
    /// Fresh networks.
    pub fn new(cfg: TqcConfig, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Self {
        let h = cfg.hidden.len();
        let mut a_sizes = vec![obs_dim];
        a_sizes.extend(&cfg.hidden);
        a_sizes.push(2 * act_dim);
        let actor = Mlp::new(&a_sizes, &vec![false; h], 0.0, rng);
        let mut q_sizes = vec![obs_dim + act_dim];
        q_sizes.extend(&cfg.hidden);
        q_sizes.push(cfg.n_quantiles);
        let q: Vec<Mlp<T>> = (0..cfg.n_critics)
            .map(|_| Mlp::new(&q_sizes, &vec![false; h], 0.0, rng))
            .collect();
        let st = TqcState {
            actor_opt: Adam::new(actor.n_params(), cfg.lr),
            q_opt: q.iter().map(|n| Adam::new(n.n_params(), cfg.lr)).collect(),
            q_target: q.clone(),
            q,
            actor,
            log_alpha: vec![T::c(cfg.init_log_alpha)],
            alpha_opt: Adam::new(1, cfg.lr),
            updates: 0,
        };
        Tqc::from_state(cfg, st, obs_dim, act_dim)
    }

    /// Resumes from a saved state.
    pub fn from_state(cfg: TqcConfig, st: TqcState<T>, obs_dim: usize, act_dim: usize) -> Self {
        Tqc {
            cfg,
            st,
            obs_dim,
            act_dim,
            w: Work::default(),
        }
    }

    /// `alpha = exp(log alpha)`.
    pub fn alpha(&self) -> T {
        self.st.log_alpha[0].exp()
    }

    /// A stochastic action (exploration).
    pub fn act(&mut self, obs: &[f32], rng: &mut Rng) -> Vec<f32> {
        let w = &mut self.w;
        let bufs = (&mut w.obs, &mut w.eps, &mut w.actor_cache, &mut w.head);
        explore_gaussian(&self.st.actor, obs, self.act_dim, rng, bufs)
    }

    fn load(&mut self, b: &Batch, rng: &mut Rng) {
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
        let n = b.size * self.act_dim;
        for e in [&mut w.eps_next, &mut w.eps] {
            e.clear();
            e.extend((0..n).map(|_| T::c(rng::standard_normal(rng) as f64)));
        }
    }

    /// `a'` and `a~` from the actor, before anything moves.
    fn sample_actions(&mut self, batch: usize) {
        let ad = self.act_dim;
        let w = &mut self.w;
        let y = self.st.actor.forward(&w.next_obs, batch, &mut w.next_cache);
        gaussian::sample(y, &w.eps_next, batch, ad, &mut w.head_next);
        let y = self.st.actor.forward(&w.obs, batch, &mut w.actor_cache);
        gaussian::sample(y, &w.eps, batch, ad, &mut w.head);
    }

    /// Steps 1-2; gradients into `g_q`; returns the critics' loss.
    fn critic_loss(&mut self, batch: usize) -> f64 {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let (n, m) = (self.cfg.n_critics, self.cfg.n_quantiles);
        let gamma = T::c(self.cfg.gamma);
        let alpha = self.alpha();
        let w = &mut self.w;
        concat_rows(&w.next_obs, od, &w.head_next.action, ad, batch, &mut w.qin);
        w.pooled.clear();
        w.pooled.resize(batch * n * m, T::zero());
        for k in 0..n {
            q_forward(
                &self.st.q_target[k],
                &w.qin,
                batch,
                &mut w.q_cache,
                &mut w.z,
            );
            for b in 0..batch {
                w.pooled[b * n * m + k * m..b * n * m + (k + 1) * m]
                    .copy_from_slice(&w.z[b * m..(b + 1) * m]);
            }
        }
        let mut atoms = Vec::new();
        truncate(
            &mut w.pooled,
            batch,
            self.cfg.drop_per_critic * n,
            &mut atoms,
        );
        let j = atoms.len() / batch;
        w.y.clear();
        for b in 0..batch {
            let cont = gamma * (T::one() - w.done[b]);
            for t in 0..j {
                let soft = atoms[b * j + t] - alpha * w.head_next.log_prob[b];
                w.y.push(w.rew[b] + cont * soft);
            }
        }
        concat_rows(&w.obs, od, &w.act, ad, batch, &mut w.qin);
        let scale = T::one() / T::c(n as f64);
        w.g_q.resize(n, Vec::new());
        let mut loss = 0.0;
        for k in 0..n {
            q_forward(&self.st.q[k], &w.qin, batch, &mut w.q_cache, &mut w.z);
            w.dz.resize(batch * m, T::zero());
            loss += quantile_huber(&w.z, &w.y, batch, m, scale, &mut w.dz);
            w.g_q[k].resize(self.st.q[k].n_params(), T::zero());
            self.st.q[k].backward(&mut w.q_cache, &w.dz, Some(&mut w.g_q[k]), None);
        }
        loss
    }

    /// Step 3; gradient into `g_actor`; returns `(J_pi, mean log pi)`.
    fn actor_loss(&mut self, batch: usize) -> (f64, f64) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let (n, m) = (self.cfg.n_critics, self.cfg.n_quantiles);
        let alpha = self.alpha();
        let w = &mut self.w;
        concat_rows(&w.obs, od, &w.head.action, ad, batch, &mut w.qin);
        let norm = T::one() / T::c((batch * n * m) as f64);
        let mut q_mean = vec![0.0f64; batch];
        w.ga.clear();
        w.ga.resize(batch * ad, T::zero());
        for k in 0..n {
            q_forward(&self.st.q[k], &w.qin, batch, &mut w.q_cache, &mut w.z);
            for b in 0..batch {
                q_mean[b] +=
                    w.z[b * m..(b + 1) * m].iter().map(|v| v.f64()).sum::<f64>() / (n * m) as f64;
            }
            w.dz.clear();
            w.dz.resize(batch * m, -norm);
            w.dqin.resize(batch * ad, T::zero());
            self.st.q[k].backward(&mut w.q_cache, &w.dz, None, Some((&mut w.dqin, od)));
            for (g, &d) in w.ga.iter_mut().zip(&w.dqin) {
                *g += d;
            }
        }
        let inv_b = T::one() / T::c(batch as f64);
        let (mut loss, mut mean_lp) = (0.0, 0.0);
        w.gl.clear();
        for b in 0..batch {
            let lp = w.head.log_prob[b];
            loss += (alpha.f64() * lp.f64() - q_mean[b]) / batch as f64;
            mean_lp += lp.f64() / batch as f64;
            w.gl.push(alpha * inv_b);
        }
        w.dy.resize(batch * 2 * ad, T::zero());
        gaussian::backward(&w.head, &w.ga, &w.gl, &mut w.dy);
        w.g_actor.resize(self.st.actor.n_params(), T::zero());
        self.st
            .actor
            .backward(&mut w.actor_cache, &w.dy, Some(&mut w.g_actor), None);
        (loss, mean_lp)
    }

    /// One update; returns `(critic loss, actor loss)`.
    pub fn update(&mut self, b: &Batch, rng: &mut Rng) -> (f64, f64) {
        let n = b.size;
        self.load(b, rng);
        self.sample_actions(n);
        let critic_loss = self.critic_loss(n);
        for k in 0..self.cfg.n_critics {
            self.st.q_opt[k].step(&mut self.st.q[k].params, &self.w.g_q[k]);
        }
        let (actor_loss, log_prob) = self.actor_loss(n);
        self.st
            .actor_opt
            .step(&mut self.st.actor.params, &self.w.g_actor);
        // J(alpha) = -alpha (mean log pi - |A|); d/dlog alpha = J(alpha)
        let g = -self.alpha().f64() * (log_prob - self.act_dim as f64);
        self.w.g_alpha.clear();
        self.w.g_alpha.push(T::c(g));
        self.st
            .alpha_opt
            .step(&mut self.st.log_alpha, &self.w.g_alpha);
        let tau = T::c(self.cfg.tau);
        for k in 0..self.cfg.n_critics {
            let (q, qt) = (&self.st.q[k], &mut self.st.q_target[k]);
            qt.polyak_from(q, tau);
        }
        self.st.updates += 1;
        (critic_loss, actor_loss)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::toy::{fd_param, point_task_return, ToyAgent};
    use crate::nn::check::rel;

    #[test]
    fn quantile_huber_by_hand() {
        // M = 2 (tau 0.25, 0.75), one target 2 above both quantiles:
        // u = 2 > 1: huber = 1.5, weights tau: (0.25 + 0.75) 1.5 = 1.5
        let mut g = [0.0f64; 2];
        let l = quantile_huber(&[0.0, 0.0], &[2.0], 1, 2, 1.0, &mut g);
        assert!((l - 1.5).abs() < 1e-12);
        assert_eq!(g, [-0.25, -0.75]);
        // target 0.5 below: u = -0.5: huber 0.125, weights 1 - tau: 0.75 + 0.25
        let l = quantile_huber(&[3.0, 3.0], &[2.5], 1, 2, 1.0, &mut g);
        assert!((l - 0.125).abs() < 1e-12);
        assert!((g[0] - 0.375).abs() < 1e-12 && (g[1] - 0.125).abs() < 1e-12);
    }

    /// The loss as written in the paper, one branch per term: the reference
    /// the lane-parallel [`quantile_huber`] must match.
    fn quantile_huber_reference(z: &[f64], y: &[f64], batch: usize, m: usize) -> (f64, Vec<f64>) {
        let j = y.len() / batch;
        let norm = 1.0 / (batch * j) as f64;
        let (mut loss, mut grad) = (0.0, vec![0.0; batch * m]);
        for b in 0..batch {
            for q in 0..m {
                let tau = (2 * q + 1) as f64 / (2 * m) as f64;
                for &yt in &y[b * j..(b + 1) * j] {
                    let u = yt - z[b * m + q];
                    let w = if u < 0.0 { 1.0 - tau } else { tau };
                    let (h, dh) = if u.abs() <= 1.0 {
                        (0.5 * u * u, u)
                    } else {
                        (u.abs() - 0.5, u.signum())
                    };
                    loss += w * h * norm;
                    grad[b * m + q] -= w * dh * norm;
                }
            }
        }
        (loss, grad)
    }

    #[test]
    fn quantile_huber_matches_the_reference() {
        // j = 13 and 115 (TQC's): a full chunk plus a tail, and 14 chunks plus 3
        for (batch, m, j) in [(3, 5, 13), (2, 25, 115), (1, 4, 3)] {
            let z: Vec<f64> = (0..batch * m)
                .map(|i| (i as f64 * 0.77).sin() * 3.0)
                .collect();
            let y: Vec<f64> = (0..batch * j)
                .map(|i| (i as f64 * 1.31).cos() * 3.5)
                .collect();
            let mut g = vec![0.0; batch * m];
            let l = quantile_huber(&z, &y, batch, m, 1.0, &mut g);
            let (lr, gr) = quantile_huber_reference(&z, &y, batch, m);
            assert!((l - lr).abs() < 1e-12 * lr.abs().max(1.0), "{l} vs {lr}");
            for (a, b) in g.iter().zip(&gr) {
                assert!((a - b).abs() < 1e-12, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn quantile_huber_gradient() {
        let (batch, m, j) = (3, 5, 7);
        let mut z: Vec<f64> = (0..batch * m)
            .map(|i| (i as f64 * 0.9).sin() * 2.0)
            .collect();
        let y: Vec<f64> = (0..batch * j)
            .map(|i| (i as f64 * 1.3).cos() * 2.5)
            .collect();
        let mut g = vec![0.0; batch * m];
        quantile_huber(&z, &y, batch, m, 0.2, &mut g);
        let mut scratch = vec![0.0; batch * m];
        for i in 0..z.len() {
            let num = fd_param(&mut z, i, |z| {
                quantile_huber(z, &y, batch, m, 0.2, &mut scratch)
            });
            assert!(rel(num, g[i], 1e-8) < 1e-5, "z{i}: {num} vs {}", g[i]);
        }
    }

    #[test]
    fn truncation_drops_exactly_the_top() {
        // two rows of 125 pooled atoms: a permutation of 0..125 and its negation
        let mut pooled: Vec<f64> = (0..125).map(|i| ((i * 47) % 125) as f64).collect();
        pooled.extend((0..125).map(|i| -(((i * 31) % 125) as f64)));
        let mut out = Vec::new();
        truncate(&mut pooled, 2, 10, &mut out);
        assert_eq!(out.len(), 2 * 115);
        let want: Vec<f64> = (0..115).map(|v| v as f64).collect();
        assert_eq!(&out[..115], &want[..]);
        let want: Vec<f64> = (10..125).rev().map(|v| -(v as f64)).collect();
        assert_eq!(&out[115..], &want[..]);
    }

    fn tiny() -> Tqc<f64> {
        let mut r = rng::seeded(5);
        let cfg = TqcConfig {
            hidden: vec![6, 5],
            n_critics: 3,
            n_quantiles: 4,
            drop_per_critic: 1,
            ..TqcConfig::default()
        };
        let mut t = Tqc::<f64>::new(cfg, 3, 2, &mut r);
        t.st.log_alpha[0] = -0.5;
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
        t.load(&b, &mut r);
        t.sample_actions(n);
        t
    }

    #[test]
    fn critic_and_actor_gradients() {
        let mut t = tiny();
        t.critic_loss(4);
        let g = t.w.g_q[1].clone();
        let mut p = t.st.q[1].params.clone();
        for i in (0..p.len()).step_by(3) {
            let num = fd_param(&mut p, i, |p| {
                t.st.q[1].params.copy_from_slice(p);
                t.critic_loss(4)
            });
            assert!(rel(num, g[i], 1e-7) < 1e-4, "q p{i}: {num} vs {}", g[i]);
        }
        t.st.q[1].params.copy_from_slice(&p);
        t.actor_loss(4);
        let g = t.w.g_actor.clone();
        let mut p = t.st.actor.params.clone();
        for i in 0..p.len() {
            let num = fd_param(&mut p, i, |p| {
                t.st.actor.params.copy_from_slice(p);
                t.sample_actions(4);
                t.actor_loss(4).0
            });
            assert!(rel(num, g[i], 1e-7) < 1e-5, "actor p{i}: {num} vs {}", g[i]);
        }
    }

    impl ToyAgent for Tqc<f32> {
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
        let cfg = TqcConfig {
            hidden: vec![64, 64],
            lr: 1e-3,
            ..TqcConfig::default()
        };
        let mut r = rng::seeded(2024);
        let mut agent = Tqc::<f32>::new(cfg, 2, 2, &mut r);
        let mean = point_task_return(&mut agent, &mut r, 6000, 500);
        assert!(
            mean > -5.0,
            "mean deterministic return {mean} (random is about -17)"
        );
    }
}
