//! Rewrites a float weight blob written before format version 2 (whose
//! header cannot say "residual") as a residual blob of scale `rho`: the
//! same parameters, the header's action mode set. How the committed ES
//! blobs of `docs/results/residual/` were brought to version 2.
//!
//! `cargo run --release -p aerocharge-train --example residual_header -- IN OUT RHO`

use anyhow::{bail, Context, Result};

use aerocharge_core::weights::{self, ActionMode, Blob, Header};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output, rho] = &args[..] else {
        bail!("usage: residual_header IN OUT RHO");
    };
    let rho: f32 = rho.parse().context("RHO: a number in (0, 2]")?;
    let bytes = std::fs::read(input).with_context(|| input.clone())?;
    // a float blob only: decoded and checked in full first
    aerocharge_core::policy::PolicyNet::from_bytes(&bytes).with_context(|| input.clone())?;
    let (blob, _) = Blob::read(&bytes)?;
    let header = Header {
        action: ActionMode::Residual { rho },
        ..blob.header
    };
    let mut out = vec![0u8; bytes.len() + 64];
    let n = weights::encode(&header, blob.params, &mut out).with_context(|| output.clone())?;
    std::fs::write(output, &out[..n]).with_context(|| output.clone())?;
    println!("{output}: {n} bytes, format version 2, residual rho {rho}");
    Ok(())
}
