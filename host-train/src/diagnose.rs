//! The critic against Monte-Carlo returns of the same states
//! (`aerocharge diagnose`, `docs/learning.md`).
//!
//! From a SAC run's checkpoint, `episodes` episodes are flown with the
//! exploring policy (`a ~ pi(.|s)`, the policy the critic evaluates) from
//! the fixed evaluation seeds. For every slot `t` the critic's estimate
//! `Q(s_t, a_t) = min_k Q_k` is set against the soft return the critic's
//! own target defines, accumulated from the rewards actually received:
//!
//! `G_t = sum_{k=0}^{T-1-t} gamma^k r'_{t+k} - alpha sum_{k=1}^{T-1-t} gamma^k log pi(a_{t+k}|s_{t+k})
//!        + gamma^{T-t} (Q(s_T, a_T) - alpha log pi(a_T|s_T))`,
//!
//! with `r' = reward_scale r - r_bar` (VRC's centring when on) and the tail
//! bootstrapped from the critic at the time limit, since training treats
//! the limit as non-terminal. `G_t` without the tail is reported too. A
//! critic that over-estimates has `Q - G > 0` on average.

use aerocharge_core::rng::Rng;
use aerocharge_core::{Env, Scenario, OBS_MAX};
use serde::Serialize;

use crate::algo::sac::Sac;

/// One slot range's averages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Bucket {
    /// First slot (0-based) of the range.
    pub from: u32,
    /// One past the last slot.
    pub to: u32,
    /// Mean `min_k Q_k(s_t, a_t)`.
    pub q: f64,
    /// Mean bootstrapped soft return `G_t`.
    pub mc: f64,
    /// Mean soft return without the tail at the time limit.
    pub mc_truncated: f64,
    /// Mean `Q - G`.
    pub bias: f64,
    /// Root mean square of `Q - G`.
    pub rmse: f64,
    /// Slots averaged.
    pub n: usize,
}

/// What [`q_against_mc`] found.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct QReport {
    /// Episodes flown.
    pub episodes: usize,
    /// Every slot together.
    pub all: Bucket,
    /// Slot ranges of `bucket` slots each.
    pub buckets: Vec<Bucket>,
}

/// Flies `episodes` episodes from seeds `seed..` with `sac`'s exploring
/// policy and sets its critic against the returns (see the module docs).
/// `bucket` is the width of the reported slot ranges.
#[allow(clippy::too_many_arguments)]
pub fn q_against_mc(
    sac: &mut Sac<f32>,
    scenario: &Scenario,
    episodes: usize,
    seed: u64,
    reward_scale: f64,
    bucket: u32,
    rng: &mut Rng,
) -> Result<QReport, aerocharge_core::ScenarioError> {
    let mut env = Env::new(scenario.clone())?;
    let n = scenario.observation_len();
    let gamma = sac.cfg.gamma;
    let alpha = sac.alpha() as f64;
    let r_bar = if sac.cfg.vrc { sac.st.r_bar } else { 0.0 };
    let slots = scenario.slots as usize;
    let bucket = bucket.max(1);
    let nb = slots.div_ceil(bucket as usize);
    let mut sums = vec![[0.0f64; 5]; nb]; // q, mc, mc_trunc, bias, bias^2
    let mut obs = [0.0f32; OBS_MAX];
    for e in 0..episodes {
        env.reset(seed.wrapping_add(e as u64));
        let (mut q, mut r, mut lp) = (Vec::new(), Vec::new(), Vec::new());
        while !env.is_done() {
            env.observe(&mut obs).expect("OBS_MAX fits every layout");
            let (a, l) = sac.act_with_log_prob(&obs[..n], rng);
            let qs = sac.q_values(&obs[..n], &a);
            q.push(qs[0].min(qs[1]));
            lp.push(l);
            let out = env
                .step([a[0], a[1], a[2]])
                .expect("tanh actions are finite");
            r.push(out.reward as f64 * reward_scale - r_bar);
        }
        env.observe(&mut obs).expect("OBS_MAX fits every layout");
        let (a, l) = sac.act_with_log_prob(&obs[..n], rng);
        let qs = sac.q_values(&obs[..n], &a);
        let tail_value = qs[0].min(qs[1]) - alpha * l;
        // backwards: g_t = r_t + gamma (g_{t+1} - alpha log pi_{t+1})
        let (mut g, mut g_trunc) = (tail_value, 0.0);
        let mut soft_next = 0.0; // -alpha log pi(a_{t+1}|s_{t+1}), 0 past T
        for t in (0..slots).rev() {
            if t + 1 < slots {
                g_trunc = r[t] + gamma * (g_trunc + soft_next);
                g = r[t] + gamma * (g + soft_next);
            } else {
                g_trunc = r[t];
                g = r[t] + gamma * g;
            }
            soft_next = -alpha * lp[t];
            let s = &mut sums[t / bucket as usize];
            let d = q[t] - g;
            s[0] += q[t];
            s[1] += g;
            s[2] += g_trunc;
            s[3] += d;
            s[4] += d * d;
        }
    }
    let make = |from: u32, to: u32, s: [f64; 5], n: usize| {
        let k = n.max(1) as f64;
        Bucket {
            from,
            to,
            q: s[0] / k,
            mc: s[1] / k,
            mc_truncated: s[2] / k,
            bias: s[3] / k,
            rmse: (s[4] / k).sqrt(),
            n,
        }
    };
    let mut total = [0.0; 5];
    let mut buckets = Vec::with_capacity(nb);
    for (i, s) in sums.iter().enumerate() {
        let from = i as u32 * bucket;
        let to = (from + bucket).min(scenario.slots);
        let count = (to - from) as usize * episodes;
        for k in 0..5 {
            total[k] += s[k];
        }
        buckets.push(make(from, to, *s, count));
    }
    Ok(QReport {
        episodes,
        all: make(0, scenario.slots, total, slots * episodes),
        buckets,
    })
}

impl QReport {
    /// A plain-text table, one line per slot range and one for all.
    pub fn table(&self) -> String {
        let mut out = format!(
            "critic against soft Monte-Carlo returns, {} episodes\n{:>9} {:>10} {:>10} {:>12} {:>10} {:>10}\n",
            self.episodes, "slots", "Q", "G", "G (no tail)", "Q - G", "rmse"
        );
        for b in self.buckets.iter().chain([&self.all]) {
            out += &format!(
                "{:>9} {:>10.3} {:>10.3} {:>12.3} {:>10.3} {:>10.3}\n",
                format!("{}-{}", b.from, b.to),
                b.q,
                b.mc,
                b.mc_truncated,
                b.bias,
                b.rmse
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::sac::SacConfig;
    use aerocharge_core::rng;

    /// A UAV that cannot reach its one BLS within the episode earns 0
    /// every slot; with alpha ~ 0 and a critic that outputs the constant
    /// `c` (all weights zero, the output bias `c`), `G_t = gamma^(T-t) c`
    /// exactly, so every figure of the report is known by hand.
    #[test]
    fn constant_critic_against_a_zero_reward_by_hand() {
        let mut sc = Scenario {
            slots: 6,
            n_sensors: 1,
            traffic: aerocharge_core::TrafficMode::FullBuffer,
            ..Scenario::default()
        };
        sc.sensors.push([390.0, 390.0]).unwrap();
        let cfg = SacConfig {
            hidden: vec![4],
            pfam: false,
            vrc: false,
            init_log_alpha: -40.0,
            ..SacConfig::default()
        };
        let mut r = rng::seeded(1);
        let mut sac = Sac::<f32>::new(cfg, sc.observation_len(), 3, &mut r);
        let c = 2.0f32;
        for q in &mut sac.st.q {
            q.params.iter_mut().for_each(|p| *p = 0.0);
            *q.params.last_mut().unwrap() = c;
        }
        let rep = q_against_mc(&mut sac, &sc, 2, 7, 1.0, 3, &mut r).unwrap();
        assert_eq!(rep.buckets.len(), 2);
        assert_eq!(rep.all.n, 12);
        let g = |t: i32| 0.99f64.powi(6 - t) * c as f64;
        let want = [(g(0) + g(1) + g(2)) / 3.0, (g(3) + g(4) + g(5)) / 3.0];
        for (b, w) in rep.buckets.iter().zip(want) {
            assert!((b.q - 2.0).abs() < 1e-12);
            assert!((b.mc - w).abs() < 1e-9, "{} vs {w}", b.mc);
            assert!(b.mc_truncated.abs() < 1e-9);
            assert!((b.bias - (2.0 - w)).abs() < 1e-9);
        }
        assert!((rep.all.bias - (4.0 - want[0] - want[1]) / 2.0).abs() < 1e-9);
        assert!(rep.all.rmse >= rep.all.bias.abs());
        assert_eq!(rep.table().lines().count(), 2 + 3);
    }
}
