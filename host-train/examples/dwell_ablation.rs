//! Which of a learned dwell's outputs carries its gain: flies a residual
//! blob of weight format 3 (`ActionMode::ResidualDwell`) on `L` layouts
//! from placement seed `S`, `K` episodes each (episode seeds 0..K), four
//! ways: as trained (`full`), its move correction alone (`u_3` set to 0:
//! the planner's own dwell), its dwell alone (`u_1 = u_2 = 0`: the
//! planner's own move), and the planner (all three 0). One CSV row per
//! layout with each way's means of cumulative f1, total data and final
//! Jain (docs/learning.md, "What the learned dwell chose").
//!
//! `cargo run --release -p aerocharge-train --example dwell_ablation -- SCENARIO.toml BLOB L S K OUT.csv`

use anyhow::{bail, Context, Result};

use aerocharge_core::kernel::{Kernel, KernelScratch};
use aerocharge_core::residual::Residual;
use aerocharge_core::weights::ActionMode;
use aerocharge_core::Env;
use aerocharge_train::layouts::layout_scenario;

/// Which outputs are flown: the move's two, the dwell's one.
const WAYS: [(&str, [bool; 3]); 4] = [
    ("full", [true, true, true]),
    ("move", [true, true, false]),
    ("dwell", [false, false, true]),
    ("planner", [false, false, false]),
];

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, blob, layouts, seed, episodes, out] = &args[..] else {
        bail!("usage: dwell_ablation SCENARIO.toml BLOB L S K OUT.csv");
    };
    let sc = aerocharge_train::scenario_file::load(Some(std::path::Path::new(scenario)))
        .with_context(|| scenario.clone())?;
    let bytes = std::fs::read(blob).with_context(|| blob.clone())?;
    let kernel = Kernel::from_bytes(&bytes).map_err(|e| anyhow::anyhow!("{blob}: {e:?}"))?;
    let ActionMode::ResidualDwell { rho } = kernel.header().action else {
        bail!("{blob}: not a learned-dwell blob (weight format 3)");
    };
    let (layouts, seed, episodes): (u64, u64, u64) =
        (layouts.parse()?, seed.parse()?, episodes.parse()?);
    let mut scratch = Box::<KernelScratch>::default();
    let mut obs = vec![0.0f32; 512];
    let mut text = String::from("placement_seed");
    for (name, _) in WAYS {
        text += &format!(",f1_{name},data_{name},jain_{name}");
    }
    text += "\n";
    for l in 0..layouts {
        let lsc = layout_scenario(&sc, seed + l);
        kernel
            .header()
            .check_fits(&lsc)
            .map_err(|e| anyhow::anyhow!("{blob}: {e:?}"))?;
        let mut env = Env::new(lsc.clone())?;
        text += &format!("{}", seed + l);
        for (_, keep) in WAYS {
            let (mut f1, mut data, mut jain) = (0.0f64, 0.0f64, 0.0f64);
            for e in 0..episodes {
                env.reset(e);
                let mut r = Residual::with_dwell(rho, &lsc);
                r.reset(&env);
                while !env.is_done() {
                    r.plan(&env);
                    let n = r.observe(&env, &mut obs)?;
                    let u = kernel
                        .act(&obs[..n], &mut scratch)
                        .map_err(|e| anyhow::anyhow!("kernel: {e:?}"))?;
                    let u: [f32; 3] = std::array::from_fn(|k| if keep[k] { u[k] } else { 0.0 });
                    let a = r.action(&env, u);
                    env.step(a)?;
                }
                let m = env.metrics();
                f1 += f64::from(m.f1_cumulative);
                data += f64::from(m.total_data_bits);
                jain += f64::from(m.final_jain);
            }
            let k = episodes as f64;
            text += &format!(",{:.1},{:.1},{:.4}", f1 / k, data / k, jain / k);
        }
        text += "\n";
    }
    std::fs::write(out, text).with_context(|| out.clone())?;
    println!("{out}: {layouts} layouts from placement seed {seed}, {episodes} episodes each");
    Ok(())
}
