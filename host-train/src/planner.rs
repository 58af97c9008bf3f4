//! `planner`: what an operator would script instead of learning, the
//! strongest non-learned baseline of the project (`docs/baselines.md`,
//! "planner").
//!
//! 1. **Order.** A closed route through every BLS, built nearest-neighbour
//!    from the UAV's start and improved by 2-opt (reverse a segment) and
//!    Or-opt (move a run of one to three BLSs elsewhere) until no move
//!    shortens it ([`route`]). The UAV laps it, entering at the BLS nearest
//!    its start, in the direction whose first leg is shorter.
//! 2. **Cruise.** At the speed that minimises propulsion energy per metre
//!    (`Propulsion::min_energy_per_metre_speed`), within the motion's limits:
//!    the per-slot cap under ideal motion, the copter's horizontal speed
//!    under `motion = "copter"`.
//! 3. **Dwell.** Above a BLS it stays while the backlog is worth a slot: at
//!    least `leave_fraction` of what the uplink delivers there in one slot
//!    ([`aerocharge_core::Env::capacity_bits`] at the vehicle's distance),
//!    and at most the slots a full buffer takes to empty, plus one. Under
//!    `motion = "copter"` the target waits on the BLS for the lagging
//!    vehicle (until it is within `arrive_radius_m`) only when the backlog
//!    is worth a dwell; otherwise it flies on at once, collecting in
//!    passing.
//! 4. **Skip.** The next BLS of the route is passed over (flown past, not
//!    stopped at) when the data it will hold on arrival, its backlog plus
//!    the mean arrivals during the flight there, is below `skip_fraction` of
//!    its buffer, unless its delivered share `C_j / mean C` is below
//!    `share_floor`: a BLS that has fallen behind is always served.
//!
//! It reads only what an operator's ground station knows: the layout, the
//! backlogs, what each BLS has delivered, the vehicle's position and the
//! scenario's mean traffic. Its parameters were tuned on layouts and seeds
//! drawn apart from every evaluation seed (`examples/tune_planner.rs`).

use aerocharge_core::{Env, MotionMode};

use crate::policy::{nearest_neighbour_order, towards, Policy};

/// The planner's settings; [`PlannerConfig::default`] holds the tuned values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerConfig {
    /// Stay above a BLS while its backlog is at least this fraction of one
    /// slot's delivery there (ideal motion).
    pub leave_fraction: f32,
    /// The same under `motion = "copter"`, whose slow, lagging flight makes
    /// every stop dearer.
    pub copter_leave_fraction: f32,
    /// Skip a BLS expected to hold less than this fraction of `Q_max` on
    /// arrival...
    pub skip_fraction: f32,
    /// ...unless its delivered share `C_j / mean C` is below this.
    pub share_floor: f32,
    /// Cruise speed as a multiple of the energy-optimal speed (capped by the
    /// motion's limits).
    pub speed_factor: f32,
    /// Under `motion = "copter"`, the vehicle counts as above a BLS within
    /// this horizontal distance, m.
    pub arrive_radius_m: f32,
    /// The steered position counts as on its target within this distance,
    /// m, when the planner's last action aimed at it (landed on it or held
    /// there); else within 1 mm. 1 mm by default (no difference); wider
    /// under a residual correction ([`crate::residual`]), which moves the
    /// UAV off the point aimed at by up to this much.
    pub reach_m: f32,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            leave_fraction: 1.5,
            copter_leave_fraction: 4.5,
            skip_fraction: 0.0,
            share_floor: 0.5,
            speed_factor: 1.5,
            arrive_radius_m: 4.0,
            reach_m: 1e-3,
        }
    }
}

/// The planner; see the module docs.
#[derive(Clone, Debug, Default)]
pub struct Planner {
    cfg: PlannerConfig,
    route: Vec<usize>,
    /// Index into `route` of the BLS flown to (or dwelt at).
    next: usize,
    /// Slots dwelt at the current BLS.
    dwelt: u32,
    /// The BLS the last action landed on or held at.
    aimed: Option<usize>,
    /// The leave fraction of the scenario's motion.
    leave: f32,
    dwell_cap: u32,
    speed_mps: f32,
    /// Mean arrivals per BLS and slot, bit.
    arrivals_per_slot: f32,
}

impl Planner {
    /// A planner with these settings.
    pub fn new(cfg: PlannerConfig) -> Self {
        Planner {
            cfg,
            ..Planner::default()
        }
    }

    /// The route, in visiting order from the entry BLS.
    pub fn route(&self) -> &[usize] {
        &self.route
    }

    /// The cruise speed in force, m/s.
    pub fn speed_mps(&self) -> f32 {
        self.speed_mps
    }

    /// True when the UAV should pass BLS `j` over on its way.
    fn skip(&self, env: &Env, j: usize) -> bool {
        let sc = env.scenario();
        let delivered = env.delivered();
        let mean = delivered.iter().sum::<f32>() / delivered.len() as f32;
        if mean > 0.0 && delivered[j] < self.cfg.share_floor * mean {
            return false;
        }
        let from = env.steered_position();
        let flight_s = dist(from, env.sensors()[j]) / self.speed_mps.max(1e-3);
        let on_arrival = env.backlog()[j] + self.arrivals_per_slot * flight_s / sc.slot_s;
        on_arrival < self.cfg.skip_fraction * sc.buffer_bits
    }

    /// Moves `next` on to the next BLS worth the flight (at most one lap).
    fn advance(&mut self, env: &Env) {
        let n = self.route.len();
        for _ in 0..n {
            self.next = (self.next + 1) % n;
            if !self.skip(env, self.route[self.next]) {
                break;
            }
        }
        self.dwelt = 0;
    }
}

impl Policy for Planner {
    fn reset(&mut self, env: &Env, _seed: u64) {
        let sc = env.scenario();
        let start = env.steered_position();
        let sensors = env.sensors();
        let cycle = route(sensors, start);
        // enter at the BLS nearest the start, towards its nearer neighbour
        let n = cycle.len();
        let first = (0..n)
            .min_by(|&a, &b| {
                dist(start, sensors[cycle[a]]).total_cmp(&dist(start, sensors[cycle[b]]))
            })
            .expect("a scenario has at least one BLS");
        let fwd: Vec<usize> = (0..n).map(|k| cycle[(first + k) % n]).collect();
        let mut back = fwd.clone();
        back[1..].reverse();
        let leg = |r: &[usize]| r.get(1).map_or(0.0, |&j| dist(sensors[r[0]], sensors[j]));
        self.route = if leg(&back) < leg(&fwd) { back } else { fwd };
        self.next = 0;
        self.dwelt = 0;
        self.aimed = None;
        let full = env.capacity_bits(0.0, sc.p_u_max_w).max(1.0);
        self.dwell_cap = (sc.buffer_bits / full).ceil() as u32 + 1;
        let v_max = match sc.motion {
            MotionMode::Ideal => sc.max_step_m * std::f32::consts::SQRT_2 / sc.slot_s,
            MotionMode::Copter => sc.copter_speed_mps,
        };
        let v_star = env.propulsion().min_energy_per_metre_speed(v_max);
        self.speed_mps = (self.cfg.speed_factor * v_star).min(v_max);
        self.leave = match sc.motion {
            MotionMode::Ideal => self.cfg.leave_fraction,
            MotionMode::Copter => self.cfg.copter_leave_fraction,
        };
        self.arrivals_per_slot = match sc.traffic {
            aerocharge_core::TrafficMode::Bernoulli => sc.p_request * sc.request_mean_bits,
            aerocharge_core::TrafficMode::FullBuffer => sc.buffer_bits,
        };
    }

    fn act(&mut self, env: &Env) -> [f32; 3] {
        let a = self.choose(env);
        // what the action aims at: the BLS it lands on (or holds at)
        let sc = env.scenario();
        let target = self.route[self.next];
        let [x, y] = env.steered_position();
        let landing = [x + a[0] * sc.max_step_m, y + a[1] * sc.max_step_m];
        let goal = env.sensors()[target];
        let holds = a[0] == 0.0 && a[1] == 0.0 && dist([x, y], goal) < self.cfg.reach_m;
        self.aimed = (dist(landing, goal) < 1e-3 || holds).then_some(target);
        a
    }
}

impl Planner {
    /// The action of [`Policy::act`], before what it aims at is noted.
    fn choose(&mut self, env: &Env) -> [f32; 3] {
        let sc = env.scenario();
        let sensors = env.sensors();
        let mut target = self.route[self.next];
        let off = dist(env.steered_position(), sensors[target]);
        let steered_there = off < 1e-3 || (self.aimed == Some(target) && off < self.cfg.reach_m);
        let offset = dist(env.position(), sensors[target]);
        let arrived = steered_there
            && match sc.motion {
                MotionMode::Ideal => true,
                MotionMode::Copter => offset <= self.cfg.arrive_radius_m,
            };
        if steered_there && !arrived {
            // the copter is still closing in on its target: hold the target
            // there if the backlog is worth a dwell, else fly on at once
            let full = env.capacity_bits(0.0, sc.p_u_max_w);
            if env.backlog()[target] >= self.leave * full && full > 0.0 {
                return [0.0, 0.0, 1.0];
            }
            self.advance(env);
            return towards(env, sensors[self.route[self.next]], self.speed_mps);
        }
        if arrived {
            let here = env.capacity_bits(offset, sc.p_u_max_w);
            let worth = env.backlog()[target] >= self.leave * here && here > 0.0;
            if worth && self.dwelt < self.dwell_cap {
                self.dwelt += 1;
                return [0.0, 0.0, 1.0];
            }
            self.advance(env);
            target = self.route[self.next];
        }
        towards(env, sensors[target], self.speed_mps)
    }
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Length of the closed route `order` through `points`, m.
pub fn cycle_length(points: &[[f32; 2]], order: &[usize]) -> f32 {
    let n = order.len();
    (0..n)
        .map(|k| dist(points[order[k]], points[order[(k + 1) % n]]))
        .sum()
}

/// A short closed route through every point: nearest neighbour from
/// `start`, then 2-opt and Or-opt moves while one shortens the route by
/// more than a millimetre. O(N^3) per sweep; N <= 64.
pub fn route(points: &[[f32; 2]], start: [f32; 2]) -> Vec<usize> {
    let n = points.len();
    let mut order = nearest_neighbour_order(points, start);
    if n < 4 {
        return order;
    }
    let d = |a: usize, b: usize| dist(points[a], points[b]);
    const EPS: f32 = 1e-3;
    let mut improved = true;
    while improved {
        improved = false;
        // 2-opt: reverse order[i+1..=j], replacing edges (i,i+1), (j,j+1).
        for i in 0..n - 1 {
            for j in i + 2..n {
                let (a, b) = (order[i], order[i + 1]);
                let (c, e) = (order[j], order[(j + 1) % n]);
                if a == e {
                    continue;
                }
                if d(a, c) + d(b, e) + EPS < d(a, b) + d(c, e) {
                    order[i + 1..=j].reverse();
                    improved = true;
                }
            }
        }
        // Or-opt: move a run of 1-3 points (either way round) between two others.
        for len in 1..=3usize.min(n - 2) {
            let mut i = 0;
            while i < n {
                let run: Vec<usize> = (0..len).map(|k| order[(i + k) % n]).collect();
                let prev = order[(i + n - 1) % n];
                let next = order[(i + len) % n];
                let removed = d(prev, run[0]) + d(run[len - 1], next) - d(prev, next);
                let rest: Vec<usize> = (0..n - len).map(|k| order[(i + len + k) % n]).collect();
                let mut best: Option<(f32, usize, bool)> = None;
                for p in 0..rest.len() {
                    let (u, v) = (rest[p], rest[(p + 1) % rest.len()]);
                    for flip in [false, true] {
                        let (h, t) = if flip {
                            (run[len - 1], run[0])
                        } else {
                            (run[0], run[len - 1])
                        };
                        let added = d(u, h) + d(t, v) - d(u, v);
                        if added + EPS < removed && best.is_none_or(|b| added < b.0) {
                            best = Some((added, p, flip));
                        }
                    }
                }
                if let Some((_, p, flip)) = best {
                    let mut seg = run.clone();
                    if flip {
                        seg.reverse();
                    }
                    let mut next_order = Vec::with_capacity(n);
                    next_order.extend_from_slice(&rest[..=p]);
                    next_order.extend_from_slice(&seg);
                    next_order.extend_from_slice(&rest[p + 1..]);
                    order = next_order;
                    improved = true;
                }
                i += 1;
            }
        }
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerocharge_core::Scenario;

    fn brute_force(points: &[[f32; 2]]) -> f32 {
        // every cycle with point 0 first
        fn go(points: &[[f32; 2]], order: &mut Vec<usize>, left: &mut Vec<usize>, best: &mut f32) {
            if left.is_empty() {
                *best = best.min(cycle_length(points, order));
                return;
            }
            for k in 0..left.len() {
                let i = left.remove(k);
                order.push(i);
                go(points, order, left, best);
                order.pop();
                left.insert(k, i);
            }
        }
        let mut best = f32::INFINITY;
        go(
            points,
            &mut vec![0],
            &mut (1..points.len()).collect(),
            &mut best,
        );
        best
    }

    #[test]
    fn route_is_near_the_brute_force_optimum() {
        let mut r = aerocharge_core::rng::seeded(99);
        let mut worst = 0.0f32;
        for trial in 0..40 {
            let n = 4 + trial % 5; // 4..=8
            let points: Vec<[f32; 2]> = (0..n)
                .map(|_| {
                    [
                        400.0 * aerocharge_core::rng::uniform(&mut r),
                        400.0 * aerocharge_core::rng::uniform(&mut r),
                    ]
                })
                .collect();
            let order = route(&points, [100.0, 100.0]);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..n).collect::<Vec<_>>(), "a permutation");
            let opt = brute_force(&points);
            let got = cycle_length(&points, &order);
            assert!(got >= opt - 1e-2);
            worst = worst.max(got / opt - 1.0);
        }
        // 2-opt + Or-opt on N <= 8: within 3 % of the optimum on every trial
        assert!(worst < 0.03, "worst excess {:.2} %", 100.0 * worst);
    }

    #[test]
    fn route_beats_nearest_neighbour_on_a_bad_case() {
        // nearest neighbour from (0, 0) zig-zags along two rows
        let points = [
            [0.0, 0.0],
            [100.0, 10.0],
            [200.0, 0.0],
            [300.0, 10.0],
            [0.0, 300.0],
            [300.0, 300.0],
        ];
        let order = route(&points, [0.0, 0.0]);
        // the optimum here is the convex hull order
        let opt = brute_force(&points);
        assert!((cycle_length(&points, &order) - opt).abs() < 1e-2);
    }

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
        p.reset(&env, 0);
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
        p.reset(&env, 0);
        assert_eq!(p.route()[0], 0);
        assert_eq!(p.act(&env), [0.0, 0.0, 1.0]);
    }
}

#[cfg(test)]
mod bound_tests {
    use super::*;
    use crate::policy::baseline;
    use aerocharge_core::{ChannelMode, Scenario, TrafficMode};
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
