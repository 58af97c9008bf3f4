//! What the objective itself rewards: the best fixed hover point and the
//! best loops over two and three hover points, found by search over the
//! layout (`aerocharge optimum`).
//!
//! A policy that parks over one cluster of BLSs (what every SAC and SAC-PPV
//! policy of `experiment paper --setup paper` learns, docs/results.md) is
//! a [`Loop`] of one point. If the best such point scored near the tour
//! and the planner on the paper's own `f1`, parking would be what the
//! objective asks for; [`search`] measures how far it is.
//!
//! The search, on the scenario's layout:
//! 1. every point of a square grid of `grid_m` over the field is hovered
//!    for a whole episode (fly there at the tour's speed, then hover at
//!    full power), scored on `screen_episodes` episodes;
//! 2. the `keep` best of them at least `2 grid_m` apart are the candidate
//!    hover points; every pair and every triple of candidates is flown as a
//!    loop (dwell `d` slots at each point in turn, for each `d` of
//!    `dwells`), scored on the same episodes;
//! 3. the best hover point, the best pair and the best triple are measured
//!    again on `final_episodes` episodes from [`FINAL_SEED`], the seeds of
//!    `aerocharge evaluate` and of the experiment's cells, so they stand
//!    beside the tour, the planner and the learned policies.
//!
//! The loops are a planned search, not an exhaustive one: a pair or triple
//! of points outside the screened candidates is never flown.

use aerocharge_core::{Env, Metric, Scenario};
use serde::Serialize;

use crate::evaluate::{evaluate, EvalError, Evaluation};
use crate::policy::{towards, Policy};

/// First seed of the final measurement (the evaluation seeds of
/// `aerocharge evaluate` and of an experiment's cells).
pub const FINAL_SEED: u64 = 0;

/// First seed of the screening episodes: apart from the final seeds.
pub const SCREEN_SEED: u64 = 7_000_000;

/// Flies to each of `points` in turn and hovers `dwell` slots over it at
/// full power, from the first point again after the last; a single point
/// is a fixed hover.
#[derive(Clone, Debug)]
pub struct Loop {
    points: Vec<[f32; 2]>,
    dwell: u32,
    next: usize,
    hovered: u32,
    speed_mps: f32,
}

impl Loop {
    /// A loop over `points` (at least one), `dwell` slots at each (at least 1).
    pub fn new(points: Vec<[f32; 2]>, dwell: u32) -> Loop {
        assert!(!points.is_empty(), "a loop needs a point");
        Loop {
            points,
            dwell: dwell.max(1),
            next: 0,
            hovered: 0,
            speed_mps: 0.0,
        }
    }
}

impl Policy for Loop {
    fn reset(&mut self, env: &Env, _seed: u64) {
        let sc = env.scenario();
        self.next = 0;
        self.hovered = 0;
        // the tour's speed: the least energy per metre, capped by a diagonal step
        let v_max = sc.max_step_m * std::f32::consts::SQRT_2 / sc.slot_s;
        self.speed_mps = env.propulsion().min_energy_per_metre_speed(v_max);
    }

    fn act(&mut self, env: &Env) -> [f32; 3] {
        let p = env.steered_position();
        let target = self.points[self.next];
        let d2 = (p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2);
        if d2 < 1e-6 {
            if self.points.len() == 1 || self.hovered < self.dwell {
                self.hovered += 1;
                return [0.0, 0.0, 1.0];
            }
            self.next = (self.next + 1) % self.points.len();
            self.hovered = 0;
        }
        towards(env, self.points[self.next], self.speed_mps)
    }
}

/// How [`search`] looks.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SearchConfig {
    /// Grid spacing of the screened hover points, m.
    pub grid_m: f32,
    /// Candidate hover points kept for the loops.
    pub keep: usize,
    /// Dwell of a loop at each point, slots.
    pub dwells: Vec<u32>,
    /// Episodes of the screening (seeds [`SCREEN_SEED`]..).
    pub screen_episodes: usize,
    /// Episodes of the final measurement (seeds [`FINAL_SEED`]..).
    pub final_episodes: usize,
    /// What is maximised.
    pub metric: Metric,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig {
            grid_m: 20.0,
            keep: 12,
            dwells: vec![5, 10, 20, 40],
            screen_episodes: 5,
            final_episodes: 100,
            metric: Metric::F1PerSlot,
        }
    }
}

/// One searched policy and its final measurement.
#[derive(Clone, Debug, Serialize)]
pub struct Found {
    /// `hover`, `loop of 2` or `loop of 3`.
    pub kind: String,
    /// Its points, m.
    pub points: Vec<[f32; 2]>,
    /// Dwell at each point, slots (the whole episode for a hover).
    pub dwell: u32,
    /// Mean of the maximised metric over the screening episodes.
    pub screened: f64,
    /// The final measurement (every metric, seeds [`FINAL_SEED`]..).
    pub evaluation: Evaluation,
}

/// What [`search`] found, and what it flew.
#[derive(Clone, Debug, Serialize)]
pub struct SearchResult {
    /// The search's settings.
    pub config: SearchConfig,
    /// Hover points screened.
    pub hover_points: usize,
    /// Loops screened.
    pub loops: usize,
    /// The best hover point, the best loop of two and of three.
    pub found: Vec<Found>,
}

fn mean_of(e: &Evaluation, m: Metric) -> f64 {
    e.get(m).map_or(f64::NAN, |s| s.mean)
}

/// A screened loop: its points, its dwell and its screening score.
type Screened = (Vec<[f32; 2]>, u32, f64);

fn score(sc: &Scenario, p: &mut Loop, cfg: &SearchConfig) -> Result<f64, EvalError> {
    let e = evaluate(sc, "loop", p, cfg.screen_episodes, SCREEN_SEED, || {})?;
    Ok(mean_of(&e, cfg.metric))
}

/// Searches `sc`'s layout as the module docs say; `tick` after every
/// screened policy.
pub fn search(
    sc: &Scenario,
    cfg: &SearchConfig,
    mut tick: impl FnMut(),
) -> Result<SearchResult, EvalError> {
    assert!(cfg.grid_m > 0.0 && cfg.keep >= 1 && !cfg.dwells.is_empty());
    // 1. every grid point hovered
    let nx = (sc.area_width_m / cfg.grid_m).floor() as usize;
    let ny = (sc.area_height_m / cfg.grid_m).floor() as usize;
    let mut hovers: Vec<([f32; 2], f64)> = Vec::with_capacity((nx + 1) * (ny + 1));
    for i in 0..=nx {
        for j in 0..=ny {
            let p = [i as f32 * cfg.grid_m, j as f32 * cfg.grid_m];
            let s = score(sc, &mut Loop::new(vec![p], 1), cfg)?;
            hovers.push((p, s));
            tick();
        }
    }
    let screened_points = hovers.len();
    hovers.sort_by(|a, b| b.1.total_cmp(&a.1));
    // 2. the best, spread apart, as candidates of the loops
    let mut cand: Vec<([f32; 2], f64)> = Vec::new();
    let sep2 = (2.0 * cfg.grid_m).powi(2);
    for &(p, s) in &hovers {
        if cand.len() == cfg.keep {
            break;
        }
        if cand
            .iter()
            .all(|(q, _)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) >= sep2)
        {
            cand.push((p, s));
        }
    }
    let k = cand.len();
    let p = |i: usize| cand[i].0;
    let pairs: Vec<Vec<[f32; 2]>> = (0..k)
        .flat_map(|a| (a + 1..k).map(move |b| vec![p(a), p(b)]))
        .collect();
    let triples: Vec<Vec<[f32; 2]>> = (0..k)
        .flat_map(|a| (a + 1..k).flat_map(move |b| (b + 1..k).map(move |c| vec![p(a), p(b), p(c)])))
        .collect();
    let mut loops = 0;
    // the best loop of a list at any dwell (the first of equals)
    let mut best_of = |sets: &[Vec<[f32; 2]>]| -> Result<Option<Screened>, EvalError> {
        let mut best: Option<Screened> = None;
        for pts in sets {
            for &d in &cfg.dwells {
                let s = score(sc, &mut Loop::new(pts.clone(), d), cfg)?;
                loops += 1;
                tick();
                if best.as_ref().is_none_or(|b| s > b.2) {
                    best = Some((pts.clone(), d, s));
                }
            }
        }
        Ok(best)
    };
    let best2 = best_of(&pairs)?;
    let best3 = best_of(&triples)?;
    // 3. the winners on the final seeds
    let mut found = Vec::new();
    let hover = hovers[0];
    let winners = [
        Some(("hover", vec![hover.0], sc.slots, hover.1)),
        best2.map(|(p, d, s)| ("loop of 2", p, d, s)),
        best3.map(|(p, d, s)| ("loop of 3", p, d, s)),
    ];
    for (kind, points, dwell, screened) in winners.into_iter().flatten() {
        let mut p = Loop::new(points.clone(), dwell);
        let evaluation = evaluate(sc, kind, &mut p, cfg.final_episodes, FINAL_SEED, || {})?;
        found.push(Found {
            kind: kind.into(),
            points,
            dwell,
            screened,
            evaluation,
        });
    }
    Ok(SearchResult {
        config: cfg.clone(),
        hover_points: screened_points,
        loops,
        found,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::run_episode;

    /// Two BLSs far apart, so that a hover serves one and a loop both.
    fn two_sensors() -> Scenario {
        Scenario {
            n_sensors: 2,
            sensors: heapless::Vec::from_slice(&[[100.0, 100.0], [300.0, 300.0]]).unwrap(),
            ..Scenario::default()
        }
    }

    #[test]
    fn a_loop_of_one_point_flies_there_and_stays() {
        let sc = two_sensors();
        let mut env = Env::new(sc.clone()).unwrap();
        let mut p = Loop::new(vec![[300.0, 300.0]], 1);
        run_episode(&mut env, &mut p, 3).unwrap();
        assert_eq!(env.steered_position(), [300.0, 300.0]);
    }

    #[test]
    fn a_loop_dwells_then_moves_on() {
        let sc = two_sensors();
        let mut env = Env::new(sc.clone()).unwrap();
        env.reset(0);
        // the start (100, 100) is the first point: dwell 3 slots there
        let mut p = Loop::new(vec![[100.0, 100.0], [120.0, 100.0]], 3);
        p.reset(&env, 0);
        for _ in 0..3 {
            let a = p.act(&env);
            assert_eq!(a, [0.0, 0.0, 1.0]);
            env.step(a).unwrap();
        }
        let a = p.act(&env);
        assert!(a[0] > 0.0 && a[1] == 0.0, "{a:?}");
    }

    #[test]
    fn the_search_finds_that_a_loop_serves_two_clusters_better_than_a_hover() {
        let sc = two_sensors();
        let cfg = SearchConfig {
            grid_m: 100.0,
            keep: 3,
            dwells: vec![20],
            screen_episodes: 1,
            final_episodes: 2,
            metric: Metric::TotalDataBits,
        };
        let r = search(&sc, &cfg, || {}).unwrap();
        // a 5 x 5 grid; 3 candidates: 3 pairs and 1 triple, one dwell each
        assert_eq!((r.hover_points, r.loops), (25, 4));
        assert_eq!(r.found[0].kind, "hover");
        let hover = r.found[0].points[0];
        assert!(
            hover == [100.0, 100.0] || hover == [300.0, 300.0],
            "{hover:?}"
        );
        let data = |f: &Found| mean_of(&f.evaluation, Metric::TotalDataBits);
        let pair = &r.found[1];
        assert_eq!(pair.kind, "loop of 2");
        let mut pts = pair.points.clone();
        pts.sort_by(|a, b| a[0].total_cmp(&b[0]));
        assert_eq!(pts, vec![[100.0, 100.0], [300.0, 300.0]]);
        assert!(data(pair) > 1.5 * data(&r.found[0]));
        assert_eq!(r.found[0].evaluation.episodes.len(), 2);
    }
}
