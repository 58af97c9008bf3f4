//! Policies: what chooses the action `u` in `[-1, 1]^3` each slot.
//!
//! The non-learned baselines here give every learned policy a bar to beat
//! (the paper has none):
//!
//! - [`Tour`]: a nearest-neighbour tour over the BLSs, flown at the speed
//!   that minimises propulsion energy per metre, hovering above each BLS while
//!   it has backlog (at most `T / N` slots, so a full buffer cannot hold the
//!   UAV forever), at full power.
//! - [`Greedy`]: heads at full speed for the BLS with the largest backlog
//!   (ties: the nearest), full power.
//! - [`RandomPolicy`]: uniform actions, seeded per episode.
//! - [`Hover`]: stays at the start at full power.
//! - [`crate::planner::Planner`] (`planner`): the strongest of them, a
//!   2-opt / Or-opt route with dwell and skip rules, what an operator would
//!   script instead of learning.

use aerocharge_core::rng::{self, Rng};
use aerocharge_core::Env;

/// Chooses actions from the environment's state.
pub trait Policy {
    /// Called after [`Env::reset`], before the first action of an episode.
    fn reset(&mut self, env: &Env, seed: u64);
    /// The action for the coming slot.
    fn act(&mut self, env: &Env) -> [f32; 3];
}

/// The baselines by their command-line names.
pub const BASELINES: [&str; 5] = ["planner", "tour", "greedy", "random", "hover"];

/// A baseline by name, or `None` if there is none of that name.
pub fn baseline(name: &str) -> Option<Box<dyn Policy>> {
    Some(match name {
        "planner" => Box::new(crate::planner::Planner::default()),
        "tour" => Box::new(Tour::default()),
        "greedy" => Box::new(Greedy),
        "random" => Box::new(RandomPolicy::default()),
        "hover" => Box::new(Hover),
        _ => return None,
    })
}

use aerocharge_core::planner::nearest_neighbour_order;
pub(crate) use aerocharge_core::planner::towards;

/// Full transmit power: `u_3 = 1` maps to `P_max^U`.
const FULL_POWER: f32 = 1.0;

fn dist2(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// Nearest-neighbour tour; see the module docs.
#[derive(Clone, Debug, Default)]
pub struct Tour {
    order: Vec<usize>,
    next: usize,
    hovered: u32,
    hover_cap: u32,
    speed_mps: f32,
}

impl Tour {
    /// The tour order: from the UAV's position, always the nearest BLS not
    /// yet in the tour.
    pub fn order(&self) -> &[usize] {
        &self.order
    }

    /// The cruise speed in force (m/s).
    pub fn speed_mps(&self) -> f32 {
        self.speed_mps
    }
}

impl Policy for Tour {
    fn reset(&mut self, env: &Env, _seed: u64) {
        let sc = env.scenario();
        let sensors = env.sensors();
        self.order = nearest_neighbour_order(sensors, env.steered_position())
            .iter()
            .map(|&j| usize::from(j))
            .collect();
        self.next = 0;
        self.hovered = 0;
        self.hover_cap = (sc.slots / sensors.len() as u32).max(1);
        // Diagonal flight reaches max_step * sqrt(2) per slot.
        let v_max = sc.max_step_m * std::f32::consts::SQRT_2 / sc.slot_s;
        self.speed_mps = env.propulsion().min_energy_per_metre_speed(v_max);
    }

    fn act(&mut self, env: &Env) -> [f32; 3] {
        let sensors = env.sensors();
        let mut target = self.order[self.next];
        if dist2(env.steered_position(), sensors[target]) < 1e-6 {
            if env.backlog()[target] > 0.0 && self.hovered < self.hover_cap {
                self.hovered += 1;
                return [0.0, 0.0, FULL_POWER];
            }
            self.next = (self.next + 1) % self.order.len();
            self.hovered = 0;
            target = self.order[self.next];
        }
        towards(env, sensors[target], self.speed_mps)
    }
}

/// Largest-backlog-first; see the module docs.
#[derive(Clone, Copy, Debug, Default)]
pub struct Greedy;

impl Policy for Greedy {
    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, env: &Env) -> [f32; 3] {
        let pos = env.steered_position();
        let sensors = env.sensors();
        let backlog = env.backlog();
        let target = (0..sensors.len())
            .max_by(|&a, &b| {
                backlog[a]
                    .total_cmp(&backlog[b])
                    .then(dist2(pos, sensors[b]).total_cmp(&dist2(pos, sensors[a])))
            })
            .expect("a scenario has at least one BLS");
        let sc = env.scenario();
        towards(env, sensors[target], 2.0 * sc.max_step_m / sc.slot_s)
    }
}

/// Uniform random actions; see the module docs.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    rng: Rng,
}

impl Default for RandomPolicy {
    fn default() -> Self {
        RandomPolicy {
            rng: rng::seeded(0),
        }
    }
}

impl Policy for RandomPolicy {
    fn reset(&mut self, _env: &Env, seed: u64) {
        // Its own stream, distinct from the environment's.
        self.rng = rng::seeded(seed ^ 0xA5A5_5A5A_0F0F_F0F0);
    }

    fn act(&mut self, _env: &Env) -> [f32; 3] {
        std::array::from_fn(|_| 2.0 * rng::uniform(&mut self.rng) - 1.0)
    }
}

/// Hover in place at full power; see the module docs.
#[derive(Clone, Copy, Debug, Default)]
pub struct Hover;

impl Policy for Hover {
    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, _env: &Env) -> [f32; 3] {
        [0.0, 0.0, FULL_POWER]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerocharge_core::Scenario;

    fn env_with(sensors: &[[f32; 2]]) -> Env {
        let mut s = Scenario {
            n_sensors: sensors.len(),
            ..Scenario::default()
        };
        for &p in sensors {
            s.sensors.push(p).unwrap();
        }
        Env::new(s).unwrap()
    }

    #[test]
    fn tour_is_nearest_neighbour() {
        // from (100, 100): (110, 100) first, then (300, 100), then (300, 300), then (0, 400)
        let env = env_with(&[[300.0, 300.0], [110.0, 100.0], [0.0, 400.0], [300.0, 100.0]]);
        let mut t = Tour::default();
        t.reset(&env, 0);
        assert_eq!(t.order(), &[1, 3, 0, 2]);
        // the max-range speed of the default UAV lies between the hover-optimal 0 and the cap
        assert!(
            t.speed_mps() > 10.0 && t.speed_mps() < 28.3,
            "{}",
            t.speed_mps()
        );
    }

    #[test]
    fn towards_keeps_direction_under_axis_cap() {
        let env = env_with(&[[300.0, 300.0]]);
        // 200 m away on the diagonal, 40 m/s asked: each axis capped at 20 m
        let u = towards(&env, [300.0, 300.0], 40.0);
        assert!((u[0] - 1.0).abs() < 1e-6 && (u[1] - 1.0).abs() < 1e-6);
        // x-dominant: x capped at 20 m, y scaled by the same factor
        let u = towards(&env, [300.0, 150.0], 40.0);
        assert!(
            (u[0] - 1.0).abs() < 1e-6 && (u[1] - 0.25).abs() < 1e-6,
            "{u:?}"
        );
        // close target: lands on it
        let u = towards(&env, [105.0, 100.0], 40.0);
        assert!((u[0] - 0.25).abs() < 1e-6 && u[1] == 0.0);
    }

    #[test]
    fn tour_reaches_and_hovers() {
        let mut env = env_with(&[[110.0, 100.0], [390.0, 390.0]]);
        let mut t = Tour::default();
        t.reset(&env, 0);
        env.step(t.act(&env)).unwrap();
        assert_eq!(env.position(), [110.0, 100.0]);
        // buffers are empty at the start, so it moves on at once
        let u = t.act(&env);
        assert!(u[0] > 0.0 && u[1] > 0.0);
    }

    #[test]
    fn greedy_targets_largest_backlog() {
        let env = env_with(&[[110.0, 100.0], [390.0, 390.0]]);
        // at the start every backlog is 0: go to the nearest
        let u = Greedy.act(&env);
        assert!((u[0] - 0.5).abs() < 1e-6 && u[1] == 0.0, "{u:?}");
    }

    #[test]
    fn baselines_by_name() {
        for n in BASELINES {
            assert!(baseline(n).is_some());
        }
        assert!(baseline("sac").is_none());
    }
}
