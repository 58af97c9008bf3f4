//! PPO (Schulman et al. 2017) with GAE, CleanRL's continuous-action
//! defaults: 2048-step rollouts, 10 epochs of minibatches of 64, clip 0.2,
//! GAE(gamma 0.99, lambda 0.95), value coefficient 0.5, advantage
//! normalisation per minibatch, gradient-norm clip 0.5, no entropy bonus.
//!
//! Policy: the tanh-squashed Gaussian of SAC (state-dependent bounded
//! `log_std`), not CleanRL's clipped Gaussian: the squash keeps every action
//! inside `[-1, 1]` without a clip that the likelihood ignores, and the
//! exported actor flies through the same kernel head (`tanh(mean)`) as
//! SAC's. Log-probabilities are evaluated at the stored pre-squash sample
//! `u`, so no `atanh` of a saturated action is ever needed:
//! `log pi(a|s) = sum_j [log N(u_j; mean_j, std_j) - ln(1 - tanh(u_j)^2 + 1e-6)]`.
//!
//! Losses on a minibatch with advantages `A` (normalised), returns `R`:
//! `ratio = exp(log pi - log pi_old)`,
//! `L_clip = mean(max(-A ratio, -A clip(ratio, 1 - 0.2, 1 + 0.2)))`,
//! `L_V = 0.5 mean((V(s) - R)^2)`, `L = L_clip + 0.5 L_V`.

use aerocharge_core::rng::{self, Rng};
use serde::{Deserialize, Serialize};

use super::common::{check_common, require, to_t, ConfigError};
use crate::nn::adam::Adam;
use crate::nn::gaussian::{LOG_STD_MAX, LOG_STD_MIN};
use crate::nn::mlp::{Mlp, MlpCache};
use crate::nn::Real;

/// PPO's hyperparameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Hidden widths of policy and value networks. Default [64, 64] (CleanRL).
    pub hidden: Vec<usize>,
    /// Adam learning rate. Default 3e-4.
    pub lr: f64,
    /// Discount. Default 0.99.
    pub gamma: f64,
    /// GAE lambda. Default 0.95.
    pub gae_lambda: f64,
    /// Ratio clip. Default 0.2.
    pub clip: f64,
    /// Steps per rollout. Default 2048.
    pub rollout: usize,
    /// Epochs per rollout. Default 10.
    pub epochs: usize,
    /// Minibatch. Default 64.
    pub minibatch: usize,
    /// Value loss coefficient. Default 0.5.
    pub vf_coef: f64,
    /// Gradient-norm clip over all parameters. Default 0.5.
    pub max_grad_norm: f64,
}

impl PpoConfig {
    /// Checks every field; the error names it (`table.key`) and its range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_common(["ppo.lr", "ppo.gamma", ""], self.lr, self.gamma, None)?;
        let finite_pos = |x: f64| x > 0.0 && x.is_finite();
        require(
            (0.0..=1.0).contains(&self.gae_lambda),
            "ppo.gae_lambda",
            "[0, 1]",
        )?;
        require(finite_pos(self.clip), "ppo.clip", "finite and > 0")?;
        require(self.rollout >= 1, "ppo.rollout", ">= 1")?;
        require(self.epochs >= 1, "ppo.epochs", ">= 1")?;
        // chunks(minibatch) of the rollout: 0 would panic
        require(
            (1..=self.rollout).contains(&self.minibatch),
            "ppo.minibatch",
            "1..=rollout",
        )?;
        require(
            self.vf_coef >= 0.0 && self.vf_coef.is_finite(),
            "ppo.vf_coef",
            "finite and >= 0",
        )?;
        require(
            finite_pos(self.max_grad_norm),
            "ppo.max_grad_norm",
            "finite and > 0",
        )
    }
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            hidden: vec![64, 64],
            lr: 3e-4,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            rollout: 2048,
            epochs: 10,
            minibatch: 64,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
        }
    }
}

/// GAE (Schulman et al. 2016) over one rollout: `delta_t = r_t + gamma
/// V(s_{t+1}) - V(s_t)` (every episode end here is a time limit, so it
/// bootstraps) and `A_t = delta_t + gamma lambda (1 - end_t) A_{t+1}`;
/// returns `(A, A + V)`.
pub fn gae(
    rew: &[f64],
    v: &[f64],
    v_next: &[f64],
    end: &[bool],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = rew.len();
    let mut adv = vec![0.0; n];
    let mut next = 0.0;
    for t in (0..n).rev() {
        let delta = rew[t] + gamma * v_next[t] - v[t];
        let carry = if end[t] || t + 1 == n { 0.0 } else { next };
        adv[t] = delta + gamma * lambda * carry;
        next = adv[t];
    }
    let ret = adv.iter().zip(v).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// The clipped surrogate of one sample and its derivative in `log pi`:
/// `max(-A r, -A clip(r, 1 - eps, 1 + eps))`, `r = exp(log pi - log pi_old)`.
pub fn clipped_surrogate(log_prob: f64, log_prob_old: f64, adv: f64, eps: f64) -> (f64, f64) {
    let r = (log_prob - log_prob_old).exp();
    let unclipped = -adv * r;
    let clipped = -adv * r.clamp(1.0 - eps, 1.0 + eps);
    if unclipped >= clipped {
        (unclipped, -adv * r)
    } else {
        // the clipped branch: flat in r outside the band
        (clipped, 0.0)
    }
}

/// One rollout, stored as it is collected.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    /// Observations, `n x od`.
    pub obs: Vec<f32>,
    /// Next observations, `n x od`.
    pub next_obs: Vec<f32>,
    /// Pre-squash samples `u`, `n x 3`.
    pub u: Vec<f32>,
    /// `log pi_old(a|s)`.
    pub log_prob: Vec<f32>,
    /// Rewards.
    pub rew: Vec<f32>,
    /// An episode ended after this step.
    pub end: Vec<bool>,
}

impl Rollout {
    /// Steps stored.
    pub fn len(&self) -> usize {
        self.rew.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.rew.is_empty()
    }
}

/// PPO's learned state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoState<T> {
    /// Policy `s -> (mean, r)`.
    pub actor: Mlp<T>,
    /// Value `s -> V`.
    pub value: Mlp<T>,
    /// Policy optimiser.
    pub actor_opt: Adam<T>,
    /// Value optimiser.
    pub value_opt: Adam<T>,
    /// Rollouts learned from.
    pub rollouts: u64,
}

/// PPO.
#[derive(Clone, Debug)]
pub struct Ppo<T> {
    /// Hyperparameters.
    pub cfg: PpoConfig,
    /// Learned state.
    pub st: PpoState<T>,
    obs_dim: usize,
    act_dim: usize,
    actor_cache: MlpCache<T>,
    value_cache: MlpCache<T>,
}

const SQUASH_EPS: f64 = 1e-6;

impl<T: Real> Ppo<T> {
    /// Fresh networks.
    pub fn new(cfg: PpoConfig, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Self {
        let h = cfg.hidden.len();
        let mut a_sizes = vec![obs_dim];
        a_sizes.extend(&cfg.hidden);
        a_sizes.push(2 * act_dim);
        let mut v_sizes = vec![obs_dim];
        v_sizes.extend(&cfg.hidden);
        v_sizes.push(1);
        let actor = Mlp::new(&a_sizes, &vec![false; h], 0.0, rng);
        let value = Mlp::new(&v_sizes, &vec![false; h], 0.0, rng);
        let st = PpoState {
            actor_opt: Adam::new(actor.n_params(), cfg.lr),
            value_opt: Adam::new(value.n_params(), cfg.lr),
            actor,
            value,
            rollouts: 0,
        };
        Ppo::from_state(cfg, st, obs_dim, act_dim)
    }

    /// Resumes from a saved state.
    pub fn from_state(cfg: PpoConfig, st: PpoState<T>, obs_dim: usize, act_dim: usize) -> Self {
        Ppo {
            cfg,
            st,
            obs_dim,
            act_dim,
            actor_cache: MlpCache::default(),
            value_cache: MlpCache::default(),
        }
    }

    /// `(mean, std, log_std)` of row `i` of the actor output `y`, dim `j`.
    fn dist(y: &[T], ad: usize, i: usize, j: usize) -> (f64, f64, f64, f64) {
        let mean = y[i * 2 * ad + j].f64();
        let tr = y[i * 2 * ad + ad + j].f64().tanh();
        let log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (tr + 1.0);
        (mean, log_std.exp(), log_std, tr)
    }

    /// `log pi` of pre-squash sample `u` under actor output row `i`.
    fn log_prob(y: &[T], ad: usize, i: usize, u: &[f32]) -> f64 {
        let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        (0..ad)
            .map(|j| {
                let (mean, std, log_std, _) = Self::dist(y, ad, i, j);
                let uj = u[j] as f64;
                let z = (uj - mean) / std;
                let a = uj.tanh();
                -0.5 * z * z - log_std - half_ln_2pi - (1.0 - a * a + SQUASH_EPS).ln()
            })
            .sum()
    }

    /// A sampled action for one observation: `(a, u, log pi(a|s))`.
    pub fn act(&mut self, obs: &[f32], rng: &mut Rng) -> ([f32; 3], [f32; 3], f32) {
        let mut x = Vec::new();
        to_t(obs, &mut x);
        let y = self.st.actor.forward(&x, 1, &mut self.actor_cache).to_vec();
        let ad = self.act_dim;
        let mut u = [0.0f32; 3];
        for j in 0..ad.min(3) {
            let (mean, std, _, _) = Self::dist(&y, ad, 0, j);
            u[j] = (mean + std * rng::standard_normal(rng) as f64) as f32;
        }
        let lp = Self::log_prob(&y, ad, 0, &u) as f32;
        (u.map(|v| v.tanh()), u, lp)
    }

    /// The loss on minibatch `idx` of the rollout (advantages normalised
    /// over the minibatch); gradients into `ga` (actor) and `gv` (value).
    #[allow(clippy::too_many_arguments)]
    fn loss(
        &mut self,
        r: &Rollout,
        idx: &[usize],
        adv: &[f64],
        ret: &[f64],
        ga: &mut Vec<T>,
        gv: &mut Vec<T>,
    ) -> (f64, f64) {
        let (od, ad, b) = (self.obs_dim, self.act_dim, idx.len());
        let mut x = Vec::with_capacity(b * od);
        for &i in idx {
            x.extend(r.obs[i * od..(i + 1) * od].iter().map(|&v| T::c(v as f64)));
        }
        let a: Vec<f64> = idx.iter().map(|&i| adv[i]).collect();
        let mean = a.iter().sum::<f64>() / b as f64;
        let sd =
            (a.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (b as f64 - 1.0).max(1.0)).sqrt();
        let y = self.st.actor.forward(&x, b, &mut self.actor_cache).to_vec();
        let mut dy = vec![T::zero(); b * 2 * ad];
        let mut pg = 0.0;
        let half_span = 0.5 * (LOG_STD_MAX - LOG_STD_MIN);
        for (k, &i) in idx.iter().enumerate() {
            let u = &r.u[i * 3..i * 3 + ad];
            let lp = Self::log_prob(&y, ad, k, u);
            let an = (a[k] - mean) / (sd + 1e-8);
            let (l, dl) = clipped_surrogate(lp, r.log_prob[i] as f64, an, self.cfg.clip);
            pg += l / b as f64;
            let g = dl / b as f64;
            for j in 0..ad {
                let (mu, std, _, tr) = Self::dist(&y, ad, k, j);
                let z = (u[j] as f64 - mu) / std;
                // d log N / d mean = z / std; d log N / d log_std = z^2 - 1
                dy[k * 2 * ad + j] = T::c(g * z / std);
                dy[k * 2 * ad + ad + j] = T::c(g * (z * z - 1.0) * half_span * (1.0 - tr * tr));
            }
        }
        ga.resize(self.st.actor.n_params(), T::zero());
        self.st
            .actor
            .backward(&mut self.actor_cache, &dy, Some(ga), None);
        let v = self.st.value.forward(&x, b, &mut self.value_cache).to_vec();
        let mut dv = vec![T::zero(); b];
        let mut vl = 0.0;
        let c = self.cfg.vf_coef;
        for (k, &i) in idx.iter().enumerate() {
            let e = v[k].f64() - ret[i];
            vl += 0.5 * e * e / b as f64;
            dv[k] = T::c(c * e / b as f64);
        }
        gv.resize(self.st.value.n_params(), T::zero());
        self.st
            .value
            .backward(&mut self.value_cache, &dv, Some(gv), None);
        (pg, vl)
    }

    /// Learns from one rollout: GAE, then `epochs` passes of shuffled
    /// minibatches. Returns the mean `(L_clip, L_V)` of the last epoch.
    pub fn update(&mut self, r: &Rollout, rng: &mut Rng) -> (f64, f64) {
        let (od, n) = (self.obs_dim, r.len());
        let mut x: Vec<T> = Vec::new();
        to_t(&r.obs, &mut x);
        let v: Vec<f64> = self
            .st
            .value
            .forward(&x, n, &mut self.value_cache)
            .iter()
            .map(|v| v.f64())
            .collect();
        to_t(&r.next_obs, &mut x);
        let v_next: Vec<f64> = self
            .st
            .value
            .forward(&x, n, &mut self.value_cache)
            .iter()
            .map(|v| v.f64())
            .collect();
        let rew: Vec<f64> = r.rew.iter().map(|&v| v as f64).collect();
        let (adv, ret) = gae(
            &rew,
            &v,
            &v_next,
            &r.end,
            self.cfg.gamma,
            self.cfg.gae_lambda,
        );
        let _ = od;
        let mut order: Vec<usize> = (0..n).collect();
        let (mut ga, mut gv) = (Vec::new(), Vec::new());
        let mut last = (0.0, 0.0);
        for _ in 0..self.cfg.epochs {
            // Fisher-Yates with the run's RNG
            for i in (1..n).rev() {
                let j = ((rng::uniform(rng) as f64) * (i + 1) as f64) as usize;
                order.swap(i, j.min(i));
            }
            let (mut pg, mut vl, mut k) = (0.0, 0.0, 0);
            for idx in order.chunks(self.cfg.minibatch) {
                let (p, l) = self.loss(r, idx, &adv, &ret, &mut ga, &mut gv);
                // clip the global gradient norm
                let norm = ga
                    .iter()
                    .chain(&gv)
                    .map(|g| g.f64() * g.f64())
                    .sum::<f64>()
                    .sqrt();
                if norm > self.cfg.max_grad_norm {
                    let s = T::c(self.cfg.max_grad_norm / (norm + 1e-6));
                    ga.iter_mut().chain(gv.iter_mut()).for_each(|g| *g *= s);
                }
                self.st.actor_opt.step(&mut self.st.actor.params, &ga);
                self.st.value_opt.step(&mut self.st.value.params, &gv);
                pg += p;
                vl += l;
                k += 1;
            }
            last = (pg / k as f64, vl / k as f64);
        }
        self.st.rollouts += 1;
        last
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::toy::fd_param;
    use crate::nn::check::rel;

    #[test]
    fn gae_five_steps_by_hand() {
        // gamma 0.9, lambda 0.8; an episode ends after step 2
        let rew = [1.0, 0.0, 2.0, 1.0, -1.0];
        let v = [0.5, 0.4, 0.3, 0.2, 0.1];
        let vn = [0.4, 0.3, 0.6, 0.1, 0.0];
        let end = [false, false, true, false, false];
        let (a, r) = gae(&rew, &v, &vn, &end, 0.9, 0.8);
        // deltas: 1 + .36 - .5 = .86; 0 + .27 - .4 = -.13; 2 + .54 - .3 = 2.24;
        //         1 + .09 - .2 = .89; -1 + 0 - .1 = -1.1
        // A4 = -1.1; A3 = .89 + .72 (-1.1) = .098; A2 = 2.24 (episode end);
        // A1 = -.13 + .72 * 2.24 = 1.4828; A0 = .86 + .72 * 1.4828 = 1.927616
        let want = [1.927616, 1.4828, 2.24, 0.098, -1.1];
        for t in 0..5 {
            assert!(
                (a[t] - want[t]).abs() < 1e-12,
                "{t}: {} vs {}",
                a[t],
                want[t]
            );
            assert!((r[t] - (want[t] + v[t])).abs() < 1e-12);
        }
    }

    #[test]
    fn clipped_loss_derivative() {
        for &(lp_old, adv) in &[(0.0, 1.5), (0.0, -0.7), (0.3, 2.0), (-0.2, -1.0)] {
            for k in 0..40 {
                let lp = -0.6 + 0.03 * k as f64 + 0.0007;
                let (_, d) = clipped_surrogate(lp, lp_old, adv, 0.2);
                let mut x = [lp];
                let num = fd_param(&mut x, 0, |x| clipped_surrogate(x[0], lp_old, adv, 0.2).0);
                assert!((num - d).abs() < 1e-6, "lp {lp} adv {adv}: {num} vs {d}");
            }
        }
        // inside the band the gradient is -A r; far outside, on the clipped side, 0
        assert_eq!(clipped_surrogate(0.0, 0.0, 1.0, 0.2), (-1.0, -1.0));
        assert_eq!(clipped_surrogate(1.0, 0.0, 1.0, 0.2).1, 0.0);
    }

    #[test]
    fn policy_and_value_gradients() {
        let mut r = rng::seeded(4);
        let cfg = PpoConfig {
            hidden: vec![6, 5],
            ..PpoConfig::default()
        };
        let mut p = Ppo::<f64>::new(cfg, 3, 3, &mut r);
        let n = 6;
        let mut ro = Rollout::default();
        for i in 0..n {
            let o: Vec<f32> = (0..3).map(|k| ((i * 3 + k) as f32 * 0.7).sin()).collect();
            let (_, u, lp) = p.act(&o, &mut r);
            ro.obs.extend(&o);
            ro.next_obs.extend(&o);
            ro.u.extend(u);
            // a stale behaviour policy, so some ratios leave the band
            ro.log_prob.push(lp + if i % 2 == 0 { 0.4 } else { -0.4 });
            ro.rew.push(i as f32 * 0.1);
            ro.end.push(false);
        }
        let adv: Vec<f64> = (0..n).map(|i| (i as f64 * 1.1).sin()).collect();
        let ret: Vec<f64> = (0..n).map(|i| (i as f64 * 0.5).cos()).collect();
        let idx: Vec<usize> = (0..n).collect();
        let (mut ga, mut gv) = (Vec::new(), Vec::new());
        p.loss(&ro, &idx, &adv, &ret, &mut ga, &mut gv);
        let total = |p: &mut Ppo<f64>| {
            let (mut a, mut v) = (Vec::new(), Vec::new());
            let (pg, vl) = p.loss(&ro, &idx, &adv, &ret, &mut a, &mut v);
            pg + 0.5 * vl
        };
        let mut params = p.st.actor.params.clone();
        for i in 0..params.len() {
            let num = fd_param(&mut params, i, |x| {
                p.st.actor.params.copy_from_slice(x);
                total(&mut p)
            });
            assert!(
                rel(num, ga[i], 1e-7) < 1e-4,
                "actor p{i}: {num} vs {}",
                ga[i]
            );
        }
        p.st.actor.params.copy_from_slice(&params);
        let mut params = p.st.value.params.clone();
        for i in 0..params.len() {
            let num = fd_param(&mut params, i, |x| {
                p.st.value.params.copy_from_slice(x);
                total(&mut p)
            });
            assert!(
                rel(num, gv[i], 1e-7) < 1e-5,
                "value p{i}: {num} vs {}",
                gv[i]
            );
        }
    }

    #[test]
    fn solves_point_to_target() {
        use crate::algo::toy::Point;
        let cfg = PpoConfig {
            rollout: 1024,
            lr: 1e-3,
            ..PpoConfig::default()
        };
        let mut r = rng::seeded(2024);
        let mut p = Ppo::<f32>::new(cfg, 2, 2, &mut r);
        let mut env = Point::reset(&mut r);
        for _ in 0..40 {
            let mut ro = Rollout::default();
            while ro.len() < 1024 {
                let o = env.p;
                let (a, u, lp) = p.act(&o, &mut r);
                let (rew, end) = env.step(&a[..2]);
                ro.obs.extend(o);
                ro.next_obs.extend(env.p);
                ro.u.extend(u);
                ro.log_prob.push(lp);
                ro.rew.push(rew);
                ro.end.push(end);
                if end {
                    env = Point::reset(&mut r);
                }
            }
            p.update(&ro, &mut r);
        }
        let mut total = 0.0;
        let mut c = MlpCache::default();
        for _ in 0..20 {
            let mut e = Point::reset(&mut r);
            loop {
                let y = p.st.actor.forward(&e.p, 1, &mut c);
                let a = [y[0].tanh(), y[1].tanh()];
                let (rew, end) = e.step(&a);
                total += rew;
                if end {
                    break;
                }
            }
        }
        let mean = total / 20.0;
        assert!(
            mean > -5.0,
            "mean deterministic return {mean} (random is about -17)"
        );
    }
}
