//! The planner with its leave fraction on a fixed schedule: `4^{s_q}` times
//! its own in quarter `q` of the episode, no network. Flies `L` layouts
//! from placement seed `S`, `K` episodes each (episode seeds 0..K), and
//! writes one CSV row per layout with the means of cumulative f1, total
//! data and final Jain, to pair layout by layout with `dwell_log`'s rows:
//! is a learned dwell more than the schedule an operator could script?
//! (docs/learning.md, "What the learned dwell chose").
//!
//! `cargo run --release -p aerocharge-train --example scheduled_dwell -- SCENARIO.toml L S K s1,s2,s3,s4 OUT.csv`

use anyhow::{bail, Context, Result};

use aerocharge_core::planner::{Planner, PlannerConfig};
use aerocharge_core::Env;
use aerocharge_train::layouts::layout_scenario;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, layouts, seed, episodes, schedule, out] = &args[..] else {
        bail!("usage: scheduled_dwell SCENARIO.toml L S K s1,s2,s3,s4 OUT.csv");
    };
    let sc = aerocharge_train::scenario_file::load(Some(std::path::Path::new(scenario)))
        .with_context(|| scenario.clone())?;
    let (layouts, seed, episodes): (u64, u64, u64) =
        (layouts.parse()?, seed.parse()?, episodes.parse()?);
    let s: Vec<f32> = schedule
        .split(',')
        .map(|v| v.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("schedule `{schedule}`: four numbers"))?;
    let [s1, s2, s3, s4] = s[..] else {
        bail!("schedule `{schedule}`: four numbers, log4 of the scale per quarter");
    };
    let quarters = [s1, s2, s3, s4].map(|v| 4f32.powf(v.clamp(-1.0, 1.0)));
    let mut text = String::from("placement_seed,f1,data,jain\n");
    for l in 0..layouts {
        let mut env = Env::new(layout_scenario(&sc, seed + l))?;
        let total = env.scenario().slots as usize;
        let (mut f1, mut data, mut jain) = (0.0f64, 0.0f64, 0.0f64);
        for e in 0..episodes {
            env.reset(e);
            let mut p = Planner::new(PlannerConfig::default());
            p.reset(&env);
            let mut t = 0usize;
            while !env.is_done() {
                p.set_leave_scale(quarters[(4 * t / total).min(3)]);
                let a = p.act(&env);
                env.step(a)?;
                t += 1;
            }
            let m = env.metrics();
            f1 += f64::from(m.f1_cumulative);
            data += f64::from(m.total_data_bits);
            jain += f64::from(m.final_jain);
        }
        let k = episodes as f64;
        text += &format!(
            "{},{:.1},{:.1},{:.4}\n",
            seed + l,
            f1 / k,
            data / k,
            jain / k
        );
    }
    std::fs::write(out, text).with_context(|| out.clone())?;
    println!("{out}: {layouts} layouts from placement seed {seed}, {episodes} episodes each");
    Ok(())
}
