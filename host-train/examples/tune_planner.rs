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
    let mut results = Vec::new();
    for leave_fraction in [0.75f32, 1.0, 1.5, 2.0, 3.0] {
        for skip_fraction in [0.0f32, 0.1, 0.2] {
            for share_floor in [0.5f32, 0.8] {
                for speed_factor in [1.25f32, 1.5, 2.0] {
                    for arrive_radius_m in [10.0f32, 20.0, 35.0] {
                        let cfg = PlannerConfig {
                            leave_fraction,
                            skip_fraction,
                            share_floor,
                            speed_factor,
                            arrive_radius_m,
                        };
                        let (mut ideal, mut copter) = (0.0, 0.0);
                        for (s, t) in scenarios.iter().zip(&tour) {
                            let (f, d) = score(s, &mut Planner::new(cfg), episodes);
                            let rel = 0.5 * (f / t.0 + d / t.1);
                            match s.motion {
                                MotionMode::Ideal => ideal += rel,
                                MotionMode::Copter => copter += rel,
                            }
                        }
                        let k = scenarios.len() as f64 / 2.0;
                        results.push(((ideal / k).min(copter / k), ideal / k, copter / k, cfg));
                    }
                }
            }
        }
    }
    results.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!(
        "worse motion's score, ideal, copter (planner / tour, mean of cumulative f1 and data)"
    );
    for r in results.iter().take(15) {
        println!("{:.4} {:.4} {:.4} {:?}", r.0, r.1, r.2, r.3);
    }
    let d = PlannerConfig::default();
    if let Some(r) = results.iter().find(|r| r.3 == d) {
        println!("default: {:.4} {:.4} {:.4} {:?}", r.0, r.1, r.2, r.3);
    }
}
