//! `planner`: what an operator would script instead of learning, the
//! strongest non-learned baseline of the project (`docs/baselines.md`,
//! "planner"), and the base a residual policy corrects
//! ([`crate::residual`]). It lives here, `no_std` and without a heap, so
//! that a flight controller can fly it and a residual on it: the bridge,
//! the firmware loop and the host's evaluation run this one code.
//!
//! 1. **Order.** A closed route through every BLS, built nearest-neighbour
//!    from the UAV's start and improved by 2-opt (reverse a segment) and
//!    Or-opt (move a run of one to three BLSs elsewhere) until no move
//!    shortens it ([`route`]). The UAV laps it, entering at the BLS nearest
//!    its start, in the direction whose first leg is shorter.
//! 2. **Cruise.** At the speed that minimises propulsion energy per metre
//!    ([`crate::energy::Propulsion::min_energy_per_metre_speed`]), within the
//!    motion's limits: the per-slot cap under ideal motion, the copter's
//!    horizontal speed under `motion = "copter"`.
//! 3. **Dwell.** Above a BLS it stays while the backlog is worth a slot: at
//!    least `leave_fraction` of what the uplink delivers there in one slot
//!    ([`Env::capacity_bits`] at the vehicle's distance), and at most the
//!    slots a full buffer takes to empty, plus one. Under `motion =
//!    "copter"` the target waits on the BLS for the lagging vehicle (until
//!    it is within `arrive_radius_m`) only when the backlog is worth a
//!    dwell; otherwise it flies on at once, collecting in passing.
//! 4. **Skip.** The next BLS of the route is passed over (flown past, not
//!    stopped at) when the data it will hold on arrival, its backlog plus
//!    the mean arrivals during the flight there, is below `skip_fraction` of
//!    its buffer, unless its delivered share `C_j / mean C` is below
//!    `share_floor`: a BLS that has fallen behind is always served.
//!
//! It reads only what an operator's ground station knows: the layout, the
//! backlogs, what each BLS has delivered, the vehicle's position and the
//! scenario's mean traffic. Its parameters were tuned on layouts and seeds
//! drawn apart from every evaluation seed (`host-train/examples/tune_planner.rs`).
//!
//! Everything is `f32` through `libm`, so the host and a Cortex-M4 fly the
//! same actions to the bit.

use crate::env::Env;
use crate::scenario::{MotionMode, TrafficMode};
use crate::N_MAX;

/// A visiting order: indices into the scenario's BLSs.
pub type Order = heapless::Vec<u8, N_MAX>;

/// Full transmit power: `u_3 = 1` maps to `P_max^U`.
const FULL_POWER: f32 = 1.0;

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

impl PlannerConfig {
    /// The leave fraction for `motion`: [`Self::leave_fraction`] or
    /// [`Self::copter_leave_fraction`].
    pub const fn leave_fraction_for(&self, motion: MotionMode) -> f32 {
        match motion {
            MotionMode::Ideal => self.leave_fraction,
            MotionMode::Copter => self.copter_leave_fraction,
        }
    }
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

/// The planner; see the module docs. 136 bytes on a 64-bit host, no heap: `reset` plans the
/// route into a fixed array of [`N_MAX`] indices.
#[derive(Clone, Debug, Default)]
pub struct Planner {
    cfg: PlannerConfig,
    route: Order,
    /// Index into `route` of the BLS flown to (or dwelt at).
    next: usize,
    /// Slots dwelt at the current BLS.
    dwelt: u32,
    /// The BLS the last action landed on or held at.
    aimed: Option<u8>,
    /// The leave fraction of the scenario's motion.
    leave: f32,
    /// What the leave fraction is multiplied by (1 after
    /// [`Planner::reset`]; a residual with a learned dwell sets it,
    /// [`crate::residual`]).
    leave_scale: f32,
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

    /// Its settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// The route, in visiting order from the entry BLS (empty before the
    /// first [`Planner::reset`]).
    pub fn route(&self) -> &[u8] {
        &self.route
    }

    /// The cruise speed in force, m/s.
    pub fn speed_mps(&self) -> f32 {
        self.speed_mps
    }

    /// After [`Env::reset`]: plans the episode's route from the UAV's start.
    pub fn reset(&mut self, env: &Env) {
        let sc = env.scenario();
        let start = env.steered_position();
        let sensors = env.sensors();
        let cycle = route(sensors, start);
        // enter at the BLS nearest the start, towards its nearer neighbour
        let n = cycle.len();
        let first = (0..n)
            .min_by(|&a, &b| {
                let (pa, pb) = (at(sensors, cycle[a]), at(sensors, cycle[b]));
                dist(start, pa).total_cmp(&dist(start, pb))
            })
            .unwrap_or(0);
        let mut fwd = Order::new();
        for k in 0..n {
            let _ = fwd.push(cycle[(first + k) % n]);
        }
        let mut back = fwd.clone();
        if n > 1 {
            back[1..].reverse();
        }
        let leg = |r: &[u8]| match r {
            [a, b, ..] => dist(at(sensors, *a), at(sensors, *b)),
            _ => 0.0,
        };
        self.route = if leg(&back) < leg(&fwd) { back } else { fwd };
        self.next = 0;
        self.dwelt = 0;
        self.aimed = None;
        let full = env.capacity_bits(0.0, sc.p_u_max_w).max(1.0);
        self.dwell_cap = libm::ceilf(sc.buffer_bits / full) as u32 + 1;
        let v_max = match sc.motion {
            MotionMode::Ideal => sc.max_step_m * core::f32::consts::SQRT_2 / sc.slot_s,
            MotionMode::Copter => sc.copter_speed_mps,
        };
        let v_star = env.propulsion().min_energy_per_metre_speed(v_max);
        self.speed_mps = (self.cfg.speed_factor * v_star).min(v_max);
        self.leave = self.cfg.leave_fraction_for(sc.motion);
        self.leave_scale = 1.0;
        self.arrivals_per_slot = match sc.traffic {
            TrafficMode::Bernoulli => sc.p_request * sc.request_mean_bits,
            TrafficMode::FullBuffer => sc.buffer_bits,
        };
    }

    /// The action for the coming slot. Call it once per slot: it moves the
    /// route pointer and the dwell count on. Before any [`Planner::reset`]
    /// (no route) it hovers at full power.
    pub fn act(&mut self, env: &Env) -> [f32; 3] {
        if self.route.is_empty() {
            return [0.0, 0.0, FULL_POWER];
        }
        let a = self.choose(env);
        // what the action aims at: the BLS it lands on (or holds at)
        let sc = env.scenario();
        let target = self.route[self.next];
        let [x, y] = env.steered_position();
        let landing = [x + a[0] * sc.max_step_m, y + a[1] * sc.max_step_m];
        let goal = at(env.sensors(), target);
        let holds = a[0] == 0.0 && a[1] == 0.0 && dist([x, y], goal) < self.cfg.reach_m;
        self.aimed = (dist(landing, goal) < 1e-3 || holds).then_some(target);
        a
    }

    /// Multiplies the leave fraction of the coming decisions by `scale`,
    /// clamped to `[1/4, 4]` (a non-finite `scale` is taken as 1). The UAV
    /// stays while the backlog is at least that many slots' delivery, so a
    /// larger one moves on sooner and a smaller one dwells longer (tested:
    /// `a_larger_leave_fraction_moves_on_sooner`).
    /// [`Planner::reset`] sets it back to 1.
    pub fn set_leave_scale(&mut self, scale: f32) {
        self.leave_scale = if scale.is_finite() {
            scale.clamp(0.25, 4.0)
        } else {
            1.0
        };
    }

    /// The leave fraction in force: the motion's, times the scale.
    pub fn leave_fraction(&self) -> f32 {
        self.leave * self.leave_scale
    }

    /// True when the UAV should pass BLS `j` over on its way.
    fn skip(&self, env: &Env, j: u8) -> bool {
        let sc = env.scenario();
        let delivered = env.delivered();
        let mean = delivered.iter().sum::<f32>() / delivered.len() as f32;
        let j = usize::from(j);
        if mean > 0.0
            && delivered
                .get(j)
                .is_some_and(|&c| c < self.cfg.share_floor * mean)
        {
            return false;
        }
        let from = env.steered_position();
        let flight_s = dist(from, at(env.sensors(), j as u8)) / self.speed_mps.max(1e-3);
        let backlog = env.backlog().get(j).copied().unwrap_or(0.0);
        let on_arrival = backlog + self.arrivals_per_slot * flight_s / sc.slot_s;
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

    /// The action of [`Planner::act`], before what it aims at is noted.
    fn choose(&mut self, env: &Env) -> [f32; 3] {
        let sc = env.scenario();
        let sensors = env.sensors();
        let mut target = self.route[self.next];
        let off = dist(env.steered_position(), at(sensors, target));
        let steered_there = off < 1e-3 || (self.aimed == Some(target) && off < self.cfg.reach_m);
        let offset = dist(env.position(), at(sensors, target));
        let arrived = steered_there
            && match sc.motion {
                MotionMode::Ideal => true,
                MotionMode::Copter => offset <= self.cfg.arrive_radius_m,
            };
        let backlog = |j: u8| env.backlog().get(usize::from(j)).copied().unwrap_or(0.0);
        if steered_there && !arrived {
            // the copter is still closing in on its target: hold the target
            // there if the backlog is worth a dwell, else fly on at once
            let full = env.capacity_bits(0.0, sc.p_u_max_w);
            if backlog(target) >= self.leave_fraction() * full && full > 0.0 {
                return [0.0, 0.0, FULL_POWER];
            }
            self.advance(env);
            let next = at(sensors, self.route[self.next]);
            return towards(env, next, self.speed_mps);
        }
        if arrived {
            let here = env.capacity_bits(offset, sc.p_u_max_w);
            let worth = backlog(target) >= self.leave_fraction() * here && here > 0.0;
            if worth && self.dwelt < self.dwell_cap {
                self.dwelt += 1;
                return [0.0, 0.0, FULL_POWER];
            }
            self.advance(env);
            target = self.route[self.next];
        }
        towards(env, at(sensors, target), self.speed_mps)
    }
}

/// BLS `j`'s position (the origin for an index past the layout, which a
/// route built from that layout never holds).
fn at(points: &[[f32; 2]], j: u8) -> [f32; 2] {
    points.get(usize::from(j)).copied().unwrap_or([0.0, 0.0])
}

/// Euclidean distance, m.
fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    libm::sqrtf(dx * dx + dy * dy)
}

fn dist2(a: [f32; 2], b: [f32; 2]) -> f32 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    dx * dx + dy * dy
}

/// The action that flies from the steered position towards `target` at
/// most `speed_mps`, each axis within the per-slot cap `max_step_m`; at
/// full power. Within 1 mm of the target it holds.
pub fn towards(env: &Env, target: [f32; 2], speed_mps: f32) -> [f32; 3] {
    let sc = env.scenario();
    let [x, y] = env.steered_position();
    let (dx, dy) = (target[0] - x, target[1] - y);
    let dist = libm::sqrtf(dx * dx + dy * dy);
    if dist < 1e-3 {
        return [0.0, 0.0, FULL_POWER];
    }
    let step = dist.min(speed_mps * sc.slot_s);
    let (sx, sy) = (dx / dist * step, dy / dist * step);
    // Keep the direction when the per-axis cap binds: scale both axes.
    let over = (sx.abs().max(sy.abs()) / sc.max_step_m).max(1.0);
    [
        sx / over / sc.max_step_m,
        sy / over / sc.max_step_m,
        FULL_POWER,
    ]
}

/// The nearest-neighbour order through `points` (at most [`N_MAX`]) from
/// `start`: always the nearest point not yet taken (ties: the first found).
/// O(N^2).
pub fn nearest_neighbour_order(points: &[[f32; 2]], start: [f32; 2]) -> Order {
    let points = &points[..points.len().min(N_MAX)];
    let mut left = Order::new();
    for i in 0..points.len() {
        let _ = left.push(i as u8);
    }
    let mut order = Order::new();
    let mut here = start;
    while !left.is_empty() {
        let k = (0..left.len())
            .min_by(|&a, &b| {
                let (pa, pb) = (at(points, left[a]), at(points, left[b]));
                dist2(here, pa).total_cmp(&dist2(here, pb))
            })
            .unwrap_or(0);
        let i = left.swap_remove(k);
        here = at(points, i);
        let _ = order.push(i);
    }
    order
}

/// Length of the closed route `order` through `points`, m.
pub fn cycle_length(points: &[[f32; 2]], order: &[u8]) -> f32 {
    let n = order.len();
    (0..n)
        .map(|k| dist(at(points, order[k]), at(points, order[(k + 1) % n])))
        .sum()
}

/// A short closed route through every point (at most [`N_MAX`]): nearest
/// neighbour from `start`, then 2-opt and Or-opt moves while one shortens
/// the route by more than a millimetre. O(N^3) per sweep.
pub fn route(points: &[[f32; 2]], start: [f32; 2]) -> Order {
    let mut order = nearest_neighbour_order(points, start);
    let n = order.len();
    if n < 4 {
        return order;
    }
    let d = |a: u8, b: u8| dist(at(points, a), at(points, b));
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
                let mut run = [0u8; 3];
                for (k, r) in run.iter_mut().take(len).enumerate() {
                    *r = order[(i + k) % n];
                }
                let (head, tail) = (run[0], run[len - 1]);
                let prev = order[(i + n - 1) % n];
                let next = order[(i + len) % n];
                let removed = d(prev, head) + d(tail, next) - d(prev, next);
                let mut rest = Order::new();
                for k in 0..n - len {
                    let _ = rest.push(order[(i + len + k) % n]);
                }
                let mut best: Option<(f32, usize, bool)> = None;
                for p in 0..rest.len() {
                    let (u, v) = (rest[p], rest[(p + 1) % rest.len()]);
                    for flip in [false, true] {
                        let (h, t) = if flip { (tail, head) } else { (head, tail) };
                        let added = d(u, h) + d(t, v) - d(u, v);
                        if added + EPS < removed && best.is_none_or(|b| added < b.0) {
                            best = Some((added, p, flip));
                        }
                    }
                }
                if let Some((_, p, flip)) = best {
                    let seg = &mut run[..len];
                    if flip {
                        seg.reverse();
                    }
                    let mut next_order = Order::new();
                    for &j in rest[..=p].iter().chain(seg.iter()).chain(&rest[p + 1..]) {
                        let _ = next_order.push(j);
                    }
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
    use std::vec;
    use std::vec::Vec;

    fn brute_force(points: &[[f32; 2]]) -> f32 {
        // every cycle with point 0 first
        fn go(points: &[[f32; 2]], order: &mut Vec<u8>, left: &mut Vec<u8>, best: &mut f32) {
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
            &mut (1..points.len() as u8).collect(),
            &mut best,
        );
        best
    }

    #[test]
    fn route_is_near_the_brute_force_optimum() {
        let mut r = crate::rng::seeded(99);
        let mut worst = 0.0f32;
        for trial in 0..40 {
            let n = 4 + trial % 5; // 4..=8
            let points: Vec<[f32; 2]> = (0..n)
                .map(|_| {
                    [
                        400.0 * crate::rng::uniform(&mut r),
                        400.0 * crate::rng::uniform(&mut r),
                    ]
                })
                .collect();
            let order = route(&points, [100.0, 100.0]);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(
                sorted[..],
                (0..n as u8).collect::<Vec<_>>()[..],
                "a permutation"
            );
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

    /// Slots in which the planner holds its target (`[0, 0]` moves) over
    /// one copter episode of the default scenario, the leave fraction
    /// scaled by `scale` every slot.
    fn holds(scale: f32) -> usize {
        let sc = crate::scenario::Scenario {
            motion: MotionMode::Copter,
            ..crate::scenario::Scenario::default()
        };
        let slots = sc.slots;
        let mut env = Env::new(sc).unwrap();
        env.reset(3);
        let mut p = Planner::new(PlannerConfig::default());
        p.reset(&env);
        let mut held = 0;
        for _ in 0..slots {
            p.set_leave_scale(scale);
            let a = p.act(&env);
            held += usize::from(a[0] == 0.0 && a[1] == 0.0);
            env.step(a).unwrap();
        }
        held
    }

    #[test]
    fn a_larger_leave_fraction_moves_on_sooner() {
        // it stays while the backlog is at least `leave` slots' delivery:
        // the larger the fraction, the fewer slots it holds
        let (short, plain, long) = (holds(2.0), holds(1.0), holds(0.5));
        assert!(short < plain && plain < long, "{short} {plain} {long}");
    }

    #[test]
    #[cfg(target_pointer_width = "64")]
    fn the_planner_is_as_small_as_its_docs_say() {
        assert_eq!(core::mem::size_of::<Planner>(), 136);
    }
}
