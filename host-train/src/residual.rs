//! `residual`: a learned correction on top of the planner (residual policy
//! learning: Silver et al. 2018, "Residual Policy Learning"; Johannink et
//! al. 2019, "Residual Reinforcement Learning for Robot Control"). An option
//! beyond the paper (issue 20, `docs/learning.md`, "Residual on the
//! planner").
//!
//! Each slot the planner ([`crate::planner`]) proposes its action `b_t`; the
//! actor reads the scenario's observation with `b_t` appended (`n + 3`
//! values) and outputs `u_t in [-1, 1]^3`; the UAV flies
//!
//! ```text
//! a_t = clip(b_t + rho u_t, -1, 1)      (per component)
//! ```
//!
//! An actor that outputs 0 flies the planner exactly, and the actor sees
//! what the planner's route pointer and dwell counter decided, which the
//! observation alone does not carry (the limit of behaviour cloning found in
//! `docs/learning.md`). The planner counts its target as reached within
//! `rho max_step sqrt 2` (the most one correction moves the steered
//! position) instead of 1 mm, so a corrected UAV still dwells and moves on.
//!
//! The planner is called exactly once per slot, at the state the slot's
//! action is chosen in ([`Residual::plan`]): it keeps a route pointer and a
//! dwell count, so a second call would move them on.

use aerocharge_core::{Env, EnvError, Scenario};

use crate::planner::{Planner, PlannerConfig};
use crate::policy::Policy;

/// The planner and the correction's scale; see the module docs.
#[derive(Clone, Debug)]
pub struct Residual {
    planner: Planner,
    rho: f32,
    base: [f32; 3],
}

impl Residual {
    /// A residual of scale `rho` (in `(0, 2]`; the caller validates) over
    /// the planner's tuned settings, its reach widened for `scenario`'s
    /// per-slot step.
    pub fn new(rho: f32, scenario: &Scenario) -> Self {
        let cfg = PlannerConfig {
            reach_m: rho * scenario.max_step_m * core::f32::consts::SQRT_2 + 1e-3,
            ..PlannerConfig::default()
        };
        Residual {
            planner: Planner::new(cfg),
            rho,
            base: [0.0; 3],
        }
    }

    /// The correction's scale `rho`.
    pub fn rho(&self) -> f32 {
        self.rho
    }

    /// After [`Env::reset`]: the planner plans its route for the episode.
    pub fn reset(&mut self, env: &Env, seed: u64) {
        self.planner.reset(env, seed);
    }

    /// The planner's action for the coming slot, `b_t` (call once per slot,
    /// before [`Residual::observe`] and [`Residual::action`]).
    pub fn plan(&mut self, env: &Env) {
        self.base = self.planner.act(env);
    }

    /// The planner's action of the slot, `b_t`.
    pub fn base(&self) -> [f32; 3] {
        self.base
    }

    /// The actor's input: `env`'s observation, then `b_t`; its length.
    pub fn observe(&self, env: &Env, out: &mut [f32]) -> Result<usize, EnvError> {
        let n = env.observe(out)?;
        let got = out.len();
        let tail = out
            .get_mut(n..n + 3)
            .ok_or(EnvError::ObservationBuffer { need: n + 3, got })?;
        tail.copy_from_slice(&self.base);
        Ok(n + 3)
    }

    /// The action flown: `clip(b_t + rho u, -1, 1)` per component.
    pub fn action(&self, u: [f32; 3]) -> [f32; 3] {
        core::array::from_fn(|k| (self.base[k] + self.rho * u[k]).clamp(-1.0, 1.0))
    }
}

/// The planner alone through the residual's wiring (the correction always
/// 0): it flies [`Planner`] exactly, which the tests check, so any gain of a
/// trained residual is the correction's.
#[derive(Clone, Debug)]
pub struct ZeroResidual(pub Residual);

impl Policy for ZeroResidual {
    fn reset(&mut self, env: &Env, seed: u64) {
        self.0.reset(env, seed);
    }

    fn act(&mut self, env: &Env) -> [f32; 3] {
        self.0.plan(env);
        self.0.action([0.0; 3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerocharge_core::{MotionMode, OBS_MAX};

    #[test]
    fn a_zero_correction_flies_the_planner() {
        // with the reach widened, the planner's decisions are unchanged as
        // long as nothing moves the UAV off its targets
        for motion in [MotionMode::Ideal, MotionMode::Copter] {
            let s = Scenario {
                motion,
                ..Scenario::default()
            };
            let mut env = Env::new(s.clone()).unwrap();
            let planner = crate::evaluate::run_episode(&mut env, &mut Planner::default(), 3)
                .unwrap()
                .total_data_bits;
            let mut zero = ZeroResidual(Residual::new(0.3, &s));
            let residual = crate::evaluate::run_episode(&mut env, &mut zero, 3)
                .unwrap()
                .total_data_bits;
            assert_eq!(planner, residual, "{motion:?}");
        }
    }

    #[test]
    fn the_action_is_the_clipped_sum() {
        let s = Scenario::default();
        let env = Env::new(s.clone()).unwrap();
        let mut r = Residual::new(0.5, &s);
        r.reset(&env, 0);
        r.base = [0.8, -0.2, 1.0];
        let a = r.action([1.0, -1.0, -1.0]);
        // 0.8 + 0.5 = 1.3 -> 1; -0.2 - 0.5 = -0.7; 1 - 0.5 = 0.5
        assert_eq!(a, [1.0, -0.7, 0.5]);
        assert_eq!(r.action([0.0; 3]), [0.8, -0.2, 1.0]);
        // the observation ends in the base action
        let mut buf = [0.0f32; OBS_MAX + 3];
        let n = r.observe(&env, &mut buf).unwrap();
        assert_eq!(n, s.observation_len() + 3);
        assert_eq!(&buf[n - 3..n], &[0.8, -0.2, 1.0]);
        // a buffer without room for the tail is refused, not overrun
        let mut short = vec![0.0f32; s.observation_len()];
        assert!(r.observe(&env, &mut short).is_err());
    }

    #[test]
    fn a_corrected_uav_still_moves_on() {
        // the planner's reach covers the correction: pushed off by the most
        // the correction can, every slot, it still serves every BLS
        let s = Scenario::default();
        let mut env = Env::new(s.clone()).unwrap();
        let mut r = Residual::new(0.2, &s);
        env.reset(5);
        r.reset(&env, 5);
        while !env.is_done() {
            r.plan(&env);
            env.step(r.action([1.0, 1.0, 0.0])).unwrap();
        }
        assert_eq!(env.metrics().unserved_bls, 0, "{:?}", env.delivered());
    }
}

#[cfg(test)]
mod kernel_tests {
    use super::*;
    use crate::export::{actor_blob, KernelPolicy};
    use crate::nn::mlp::Mlp;
    use aerocharge_core::weights::Head;
    use aerocharge_core::ObservationMode;

    #[test]
    fn a_refused_observation_flies_the_planners_own_action() {
        // weights so large that the network overflows: the kernel refuses
        // every slot, and the residual falls back on the planner exactly
        let s = Scenario {
            observation: ObservationMode::Operator,
            slots: 40,
            ..Scenario::default()
        };
        let od = s.observation_len() + 3;
        let mut r = aerocharge_core::rng::seeded(1);
        let mut net = Mlp::<f32>::new(&[od, 4, 3], &[false], 0.0, &mut r);
        for (i, p) in net.params.iter_mut().enumerate() {
            *p = if i % 2 == 0 { 3e38 } else { -3e38 };
        }
        let blob = actor_blob(&net, s.observation, Head::Deterministic).unwrap();
        let mut k = KernelPolicy::residual(&blob, &s, 0.3).unwrap();
        let mut env = Env::new(s.clone()).unwrap();
        let got = crate::evaluate::run_episode(&mut env, &mut k, 4).unwrap();
        assert_eq!(k.refused, u64::from(s.slots), "every slot refused");
        let want = crate::evaluate::run_episode(&mut env, &mut Planner::default(), 4).unwrap();
        assert_eq!(got.total_data_bits, want.total_data_bits);
        assert_eq!(got.f1_cumulative, want.f1_cumulative);
    }
}
