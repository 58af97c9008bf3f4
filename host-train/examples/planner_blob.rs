//! Writes the planner as a weight blob: a residual blob (weight format 2)
//! whose correction is 0 everywhere, so that whatever flies a blob (the
//! MAVLink bridge, the firmware loop, Python's `Pilot`) flies the planner
//! exactly. How the planner was flown against a real ArduCopter SITL
//! beside `policies/default.bin` (docs/mavlink.md).
//!
//! `cargo run --release -p aerocharge-train --example planner_blob -- SCENARIO.toml OUT.bin`

use anyhow::{bail, Context, Result};

use aerocharge_core::weights::{ActionMode, Head};
use aerocharge_train::export::{actor_blob, KernelPolicy};
use aerocharge_train::nn::mlp::Mlp;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, output] = &args[..] else {
        bail!("usage: planner_blob SCENARIO.toml OUT.bin");
    };
    let sc = aerocharge_train::scenario_file::load(Some(std::path::Path::new(scenario)))
        .with_context(|| scenario.clone())?;
    let od = sc.observation_len() + 3;
    let mut r = aerocharge_core::rng::seeded(0);
    let mut net = Mlp::<f32>::new(&[od, 2, 3], &[false], 0.0, &mut r);
    net.params.iter_mut().for_each(|p| *p = 0.0);
    let rho = ActionMode::Residual { rho: 0.3 };
    let blob = actor_blob(&net, sc.observation, Head::Deterministic, rho)?;
    KernelPolicy::new(&blob, &sc)?;
    std::fs::write(output, &blob).with_context(|| output.clone())?;
    println!(
        "{output}: the planner as a {}-byte residual blob for {scenario}",
        blob.len()
    );
    Ok(())
}
