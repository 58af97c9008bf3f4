//! What a learned dwell chose, layout by layout: flies a residual blob of
//! weight format 3 (`ActionMode::ResidualDwell`) and the planner on `L`
//! layouts from placement seed `S`, `K` episodes each, and writes one CSV
//! row per layout: the mean of `log4` of the leave scale the policy set
//! (`u_3` as flown, clamped: -1 dwells longest, +1 moves on soonest), the
//! same over each quarter of the episode, the
//! share of slots it set a longer dwell than the planner's (scale < 1) and
//! a shorter one (scale > 1), the slots in which the planner's own move
//! held its target (under the policy: before the correction), and each
//! one's cumulative f1, total data and final Jain (means over the `K`
//! episodes). The reading of docs/learning.md, "Where it gains less".
//!
//! `cargo run --release -p aerocharge-train --example dwell_log -- SCENARIO.toml BLOB L S K OUT.csv`

use anyhow::{bail, Context, Result};

use aerocharge_core::planner::PlannerConfig;
use aerocharge_core::Env;
use aerocharge_train::export::KernelPolicy;
use aerocharge_train::layouts::layout_scenario;
use aerocharge_train::policy::{baseline, Policy};

/// Per-episode sums of one flight.
#[derive(Default)]
struct Flight {
    log4_scale: f64,
    /// The same by quarter of the episode.
    quarter: [f64; 4],
    longer: f64,
    shorter: f64,
    holds: f64,
    f1: f64,
    data: f64,
    jain: f64,
}

fn fly<P: Policy + ?Sized>(
    env: &mut Env,
    policy: &mut P,
    seed: u64,
    mut scale: impl FnMut(&P) -> Option<f32>,
    mut base: impl FnMut(&P, [f32; 3]) -> [f32; 3],
) -> Result<Flight> {
    let mut f = Flight::default();
    env.reset(seed);
    policy.reset(env, seed);
    let mut slots = 0.0;
    let total = f64::from(env.scenario().slots);
    while !env.is_done() {
        let u = policy.act(env);
        if let Some(s) = scale(policy) {
            // the scale relative to the planner's own fraction
            f.log4_scale += f64::from(s).log(4.0);
            let q = ((4.0 * slots / total) as usize).min(3);
            f.quarter[q] += f64::from(s).log(4.0) * 4.0 / total;
            f.longer += f64::from(u8::from(s < 0.999));
            f.shorter += f64::from(u8::from(s > 1.001));
        }
        let b = base(policy, u);
        f.holds += f64::from(u8::from(b[0] == 0.0 && b[1] == 0.0));
        env.step(u)?;
        slots += 1.0;
    }
    let m = env.metrics();
    f.log4_scale /= slots;
    f.longer /= slots;
    f.shorter /= slots;
    f.f1 = f64::from(m.f1_cumulative);
    f.data = f64::from(m.total_data_bits);
    f.jain = f64::from(m.final_jain);
    Ok(f)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, blob, layouts, seed, episodes, out] = &args[..] else {
        bail!("usage: dwell_log SCENARIO.toml BLOB L S K OUT.csv");
    };
    let sc = aerocharge_train::scenario_file::load(Some(std::path::Path::new(scenario)))
        .with_context(|| scenario.clone())?;
    let bytes = std::fs::read(blob).with_context(|| blob.clone())?;
    let (layouts, seed, episodes): (u64, u64, u64) =
        (layouts.parse()?, seed.parse()?, episodes.parse()?);
    let mut text = String::from(
        "placement_seed,log4_scale,log4_q1,log4_q2,log4_q3,log4_q4,longer,shorter,holds,planner_holds,f1,planner_f1,data,planner_data,jain,planner_jain\n",
    );
    for l in 0..layouts {
        let lsc = layout_scenario(&sc, seed + l);
        let planner_leave = PlannerConfig::default().leave_fraction_for(lsc.motion);
        let mut env = Env::new(lsc.clone())?;
        let mut pol = KernelPolicy::new(&bytes, &lsc)?;
        if pol.leave_fraction().is_none() {
            bail!("{blob}: not a residual blob");
        }
        let mut plan = baseline("planner").context("no planner")?;
        let (mut a, mut b) = (Flight::default(), Flight::default());
        for e in 0..episodes {
            // the leave fraction in force over the planner's own (reset: 1x)
            let x = fly(
                &mut env,
                &mut pol,
                e,
                |p| Some(p.leave_fraction()? / planner_leave),
                |p, u| p.planner_action().unwrap_or(u),
            )?;
            let y = fly(&mut env, plan.as_mut(), e, |_| None, |_, u| u)?;
            for (s, f) in [(&mut a, x), (&mut b, y)] {
                s.log4_scale += f.log4_scale;
                for (q, v) in s.quarter.iter_mut().zip(f.quarter) {
                    *q += v;
                }
                s.longer += f.longer;
                s.shorter += f.shorter;
                s.holds += f.holds;
                s.f1 += f.f1;
                s.data += f.data;
                s.jain += f.jain;
            }
        }
        let k = episodes as f64;
        text += &format!(
            "{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.2},{:.2},{:.1},{:.1},{:.1},{:.1},{:.4},{:.4}\n",
            seed + l,
            a.log4_scale / k,
            a.quarter[0] / k,
            a.quarter[1] / k,
            a.quarter[2] / k,
            a.quarter[3] / k,
            a.longer / k,
            a.shorter / k,
            a.holds / k,
            b.holds / k,
            a.f1 / k,
            b.f1 / k,
            a.data / k,
            b.data / k,
            a.jain / k,
            b.jain / k
        );
    }
    std::fs::write(out, text).with_context(|| out.clone())?;
    println!("{out}: {layouts} layouts from placement seed {seed}, {episodes} episodes each");
    Ok(())
}
