//! `planner`: what an operator would script instead of learning, the
//! strongest non-learned baseline of the project (`docs/baselines.md`,
//! "planner"). The planner itself is [`aerocharge_core::planner`] (`no_std`,
//! so that the bridge and the firmware loop fly the same code); here it
//! becomes a [`Policy`] and is tested on whole episodes.

pub use aerocharge_core::planner::{cycle_length, route, Planner, PlannerConfig};

use aerocharge_core::Env;

use crate::policy::Policy;

impl Policy for Planner {
    fn reset(&mut self, env: &Env, _seed: u64) {
        Planner::reset(self, env);
    }

    fn act(&mut self, env: &Env) -> [f32; 3] {
        Planner::act(self, env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerocharge_core::{MotionMode, Scenario};

    fn env_with(sensors: &[[f32; 2]], motion: MotionMode) -> Env {
        let mut s = Scenario {
            n_sensors: sensors.len(),
            motion,
            ..Scenario::default()
        };
        for &p in sensors {
            s.sensors.push(p).unwrap();
        }
        Env::new(s).unwrap()
    }

    #[test]
    fn serves_every_bls_with_backlog() {
        for motion in [MotionMode::Ideal, MotionMode::Copter] {
            let mut env = Env::new(Scenario {
                motion,
                ..Scenario::default()
            })
            .unwrap();
            let mut p = Planner::default();
            for seed in [11u64, 12, 13] {
                crate::evaluate::run_episode(&mut env, &mut p, seed).unwrap();
                let m = env.metrics();
                assert_eq!(
                    m.unserved_bls,
                    0,
                    "{motion:?} seed {seed}: {:?}",
                    env.delivered()
                );
                assert_eq!(m.border_slots, 0);
                // no BLS far behind the others (the copter's slow laps leave
                // a wider spread: its mean worst share is 0.23 on seeds 0..99)
                let floor = match motion {
                    MotionMode::Ideal => 0.3,
                    MotionMode::Copter => 0.1,
                };
                assert!(
                    m.worst_share > floor,
                    "{motion:?} seed {seed}: {}",
                    m.worst_share
                );
            }
        }
    }

    #[test]
    fn dwells_while_the_backlog_is_worth_a_slot() {
        // BLS 0 right below the start, 19 others far away on the top edge
        let mut sensors = vec![[100.0, 100.0]];
        sensors.extend((1..20).map(|i| [20.0 * i as f32, 390.0]));
        let mut env = env_with(&sensors, MotionMode::Ideal);
        let mut p = Planner::default();
        p.reset(&env);
        assert_eq!(p.route()[0], 0);
        let full = env.capacity_bits(0.0, env.scenario().p_u_max_w);
        // empty buffers: nothing worth a slot, it flies on
        let u = p.act(&env);
        assert!(u[0] != 0.0 || u[1] != 0.0, "{u:?}");
        // let BLS 0's buffer fill while the UAV is away, then one slot above it
        for _ in 0..150 {
            env.step_at([390.0, 10.0], 10.0).unwrap();
            if env.backlog()[0] > 4.0 * full {
                break;
            }
        }
        assert!(env.backlog()[0] > 4.0 * full);
        env.step_at([100.0, 100.0], 10.0).unwrap();
        // more than 1.5 slots' delivery left (leave_fraction): it stays
        assert!(env.backlog()[0] > 1.5 * full, "{}", env.backlog()[0]);
        let mut p = Planner::default();
        p.reset(&env);
        assert_eq!(p.route()[0], 0);
        assert_eq!(p.act(&env), [0.0, 0.0, 1.0]);
    }
}

#[cfg(test)]
mod bound_tests {
    use super::*;
    use crate::policy::baseline;
    use aerocharge_core::{ChannelMode, MotionMode, Scenario, TrafficMode};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// The upper bound of `aerocharge_core::bound` is at least the data
        /// every baseline collects, on random layouts, sizes, motions,
        /// traffic and starts.
        #[test]
        fn bound_is_at_least_every_policys_data(
            placement in any::<u64>(),
            seed in any::<u64>(),
            n in 1usize..24,
            copter in any::<bool>(),
            full_buffer in any::<bool>(),
            start in proptest::array::uniform2(0.0f32..400.0),
            slots in 5u32..120,
        ) {
            let s = Scenario {
                n_sensors: n,
                placement_seed: placement,
                motion: if copter { MotionMode::Copter } else { MotionMode::Ideal },
                traffic: if full_buffer { TrafficMode::FullBuffer } else { TrafficMode::Bernoulli },
                uav_start_m: start,
                slots,
                channel: ChannelMode::Expected,
                ..Scenario::default()
            };
            let mut env = Env::new(s).unwrap();
            for name in ["planner", "tour", "greedy", "random", "hover"] {
                let mut p = baseline(name).unwrap();
                let m = crate::evaluate::run_episode(&mut env, p.as_mut(), seed).unwrap();
                // Where generation binds, the bound is the generated data and
                // the total is what was delivered of it: the same bits summed
                // in another order in f32, a few ulps apart (the case in
                // proptest-regressions/planner.txt: 22 796.459 against
                // 22 796.46). Anything beyond rounding is a broken bound.
                let slack = 1e-5 * m.data_bound_bits.max(1.0);
                prop_assert!(
                    m.data_bound_bits + slack >= m.total_data_bits,
                    "{name}: bound {} < data {}", m.data_bound_bits, m.total_data_bits
                );
                prop_assert!(m.bound_fraction <= 1.0 + 1e-5);
            }
        }
    }

    #[test]
    fn capacity_falls_with_distance_and_power() {
        // what the bound's table relies on
        let env = Env::new(Scenario::default()).unwrap();
        let sc = env.scenario();
        let mut last = f32::INFINITY;
        for k in 0..=600 {
            let c = env.capacity_bits(k as f32 * 0.1, sc.p_u_max_w);
            assert!(c <= last, "c({}) = {c} > {last}", k as f32 * 0.1);
            last = c;
            assert!(env.capacity_bits(k as f32 * 0.1, 0.5 * sc.p_u_max_w) <= c);
        }
        assert_eq!(env.capacity_bits(0.0, f32::NAN), 0.0);
        // 3161.37 bit right below at 10 W (docs/model.md by hand, env.rs)
        assert!((env.capacity_bits(0.0, 10.0) - 3161.37).abs() < 0.5);
    }
}
