//! Grid search of the planner's settings on layouts and episode seeds drawn
//! apart from every evaluation seed: placement seeds 7001-7006 and the
//! default layout, episode seeds 50 000.. (evaluations use 0..99 on the
//! default layout and layout seeds 1 000 000.. for `any-layout`). Scored by
//! the mean over both motions and the layouts of cumulative `f1` and total
//! data, each relative to the tour's on the same episodes.
//!
//! `cargo run --release -p aerocharge-train --example tune_planner [EPISODES]`

use aerocharge_core::{Env, MotionMode, Scenario};
use aerocharge_train::evaluate::run_episode;
use aerocharge_train::planner::{Planner, PlannerConfig};
use aerocharge_train::policy::{Policy, Tour};

const SEED: u64 = 50_000;

fn scenarios() -> Vec<Scenario> {
    let mut out = Vec::new();
    for motion in [MotionMode::Ideal, MotionMode::Copter] {
        for layout in [
            None,
            Some(7001),
            Some(7002),
            Some(7003),
            Some(7004),
            Some(7005),
            Some(7006),
        ] {
            let mut s = Scenario {
                motion,
                ..Scenario::default()
            };
            if let Some(p) = layout {
                s.placement_seed = p;
            }
            out.push(s);
        }
    }
    out
}

/// Mean cumulative f1 and total data of `p` on `s` over `episodes`.
fn score(s: &Scenario, p: &mut dyn Policy, episodes: u64) -> (f64, f64) {
    let mut env = Env::new(s.clone()).expect("valid scenario");
    let (mut f, mut d) = (0.0, 0.0);
    for k in 0..episodes {
        let m = run_episode(&mut env, p, SEED + k).expect("finite actions");
        f += f64::from(m.f1_cumulative);
        d += f64::from(m.total_data_bits);
    }
    (f / episodes as f64, d / episodes as f64)
}

fn main() {
    let episodes: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10);
    let scenarios = scenarios();
    let tour: Vec<(f64, f64)> = scenarios
        .iter()
        .map(|s| score(s, &mut Tour::default(), episodes))
        .collect();
    // each motion tuned on its own: ideal motion reads leave_fraction and
    // speed_factor, copter motion copter_leave_fraction and arrive_radius_m
    let d = PlannerConfig::default();
    let mut grid = Vec::new();
    for leave_fraction in [0.5f32, 0.75, 1.0, 1.5] {
        for speed_factor in [1.25f32, 1.5, 2.0] {
            for skip_fraction in [0.0f32, 0.1, 0.2] {
                for share_floor in [0.5f32, 0.8] {
                    grid.push((
                        MotionMode::Ideal,
                        PlannerConfig {
                            leave_fraction,
                            speed_factor,
                            skip_fraction,
                            share_floor,
                            ..d
                        },
                    ));
                }
            }
        }
    }
    for copter_leave_fraction in [2.0f32, 3.0, 4.5, 7.0] {
        for arrive_radius_m in [4.0f32, 7.0, 10.0, 15.0] {
            for skip_fraction in [0.0f32, 0.1, 0.2] {
                for share_floor in [0.5f32, 0.8] {
                    grid.push((
                        MotionMode::Copter,
                        PlannerConfig {
                            copter_leave_fraction,
                            arrive_radius_m,
                            skip_fraction,
                            share_floor,
                            ..d
                        },
                    ));
                }
            }
        }
    }
    for motion in [MotionMode::Ideal, MotionMode::Copter] {
        let mut results = Vec::new();
        for cfg in grid
            .iter()
            .filter(|g| g.0 == motion)
            .map(|g| g.1)
            .chain([d])
        {
            let mut rel = 0.0;
            let mut k = 0.0;
            for (s, t) in scenarios
                .iter()
                .zip(&tour)
                .filter(|(s, _)| s.motion == motion)
            {
                let (f, dd) = score(s, &mut Planner::new(cfg), episodes);
                rel += 0.5 * (f / t.0 + dd / t.1);
                k += 1.0;
            }
            results.push((rel / k, cfg));
        }
        let default = results.last().copied();
        results.sort_by(|a, b| b.0.total_cmp(&a.0));
        println!("{motion:?}: planner / tour, mean of cumulative f1 and total data");
        for r in results.iter().take(8) {
            println!("{:.4} {:?}", r.0, r.1);
        }
        if let Some(r) = default {
            println!("default: {:.4} {:?}", r.0, r.1);
        }
    }
}
