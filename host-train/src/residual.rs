//! `residual`: a learned correction on top of the planner (residual policy
//! learning: Silver et al. 2018, "Residual Policy Learning"; Johannink et
//! al. 2019, "Residual Reinforcement Learning for Robot Control"). An option
//! beyond the paper (issue 20, `docs/learning.md`, "Residual on the
//! planner").
//!
//! The residual itself ([`Residual`]: `a_t = clip(b_t + rho u_t, -1, 1)`,
//! `b_t` the planner's action appended to the observation) and what flies a
//! residual blob ([`Pilot`]) live in [`aerocharge_core::residual`], so that
//! the bridge and the firmware loop fly it; a blob records its `rho` in its
//! header (weight format version 2). Here: [`ZeroResidual`], the planner
//! through the residual's wiring, and the host-side tests on whole episodes.

pub use aerocharge_core::residual::{Pilot, Residual};

use aerocharge_core::Env;

use crate::policy::Policy;

/// The planner alone through the residual's wiring (the correction always
/// 0): it flies [`Planner`] exactly, which the tests check, so any gain of a
/// trained residual is the correction's.
#[derive(Clone, Debug)]
pub struct ZeroResidual(pub Residual);

impl Policy for ZeroResidual {
    fn reset(&mut self, env: &Env, _seed: u64) {
        self.0.reset(env);
    }

    fn act(&mut self, env: &Env) -> [f32; 3] {
        self.0.plan(env);
        self.0.action(env, [0.0; 3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::Planner;
    use aerocharge_core::{MotionMode, Scenario};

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
            for r in [Residual::new(0.3, &s), Residual::with_dwell(0.3, &s)] {
                let mut zero = ZeroResidual(r);
                let residual = crate::evaluate::run_episode(&mut env, &mut zero, 3)
                    .unwrap()
                    .total_data_bits;
                assert_eq!(planner, residual, "{motion:?}");
            }
        }
    }

    #[test]
    fn a_corrected_uav_still_moves_on() {
        // the planner's reach covers the correction: pushed off by the most
        // the correction can, every slot, it still serves every BLS
        let s = Scenario::default();
        let mut env = Env::new(s.clone()).unwrap();
        let mut r = Residual::new(0.2, &s);
        env.reset(5);
        r.reset(&env);
        while !env.is_done() {
            r.plan(&env);
            let a = r.action(&env, [1.0, 1.0, 0.0]);
            env.step(a).unwrap();
        }
        assert_eq!(env.metrics().unserved_bls, 0, "{:?}", env.delivered());
    }
}

#[cfg(test)]
mod kernel_tests {
    use super::*;
    use crate::export::{actor_blob, KernelPolicy};
    use crate::nn::mlp::Mlp;
    use crate::planner::Planner;
    use aerocharge_core::weights::{ActionMode, Head};
    use aerocharge_core::{ObservationMode, Scenario};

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
        let rho = ActionMode::Residual { rho: 0.3 };
        let blob = actor_blob(&net, s.observation, Head::Deterministic, rho).unwrap();
        let mut k = KernelPolicy::new(&blob, &s).unwrap();
        let mut env = Env::new(s.clone()).unwrap();
        let got = crate::evaluate::run_episode(&mut env, &mut k, 4).unwrap();
        assert_eq!(k.refused, u64::from(s.slots), "every slot refused");
        let want = crate::evaluate::run_episode(&mut env, &mut Planner::default(), 4).unwrap();
        assert_eq!(got.total_data_bits, want.total_data_bits);
        assert_eq!(got.f1_cumulative, want.f1_cumulative);
    }
}
