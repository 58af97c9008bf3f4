//! One blob flying the mean of several runs' outputs before `tanh`
//! ([`aerocharge_train::export::ensemble`]): one-hidden-layer members of the
//! same observation and action mode, their hidden layers side by side
//! (docs/learning.md, "An ensemble of runs").
//!
//! `cargo run --release -p aerocharge-train --example ensemble -- OUT.bin IN.bin IN.bin ...`

use anyhow::{bail, Context, Result};

use aerocharge_train::export::ensemble;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [output, inputs @ ..] = &args[..] else {
        bail!("usage: ensemble OUT.bin IN.bin [IN.bin ...]");
    };
    if inputs.is_empty() {
        bail!("usage: ensemble OUT.bin IN.bin [IN.bin ...]");
    }
    let bytes = inputs
        .iter()
        .map(|i| std::fs::read(i).with_context(|| i.clone()))
        .collect::<Result<Vec<_>>>()?;
    let refs: Vec<&[u8]> = bytes.iter().map(Vec::as_slice).collect();
    let out = ensemble(&refs).context("the ensemble")?;
    std::fs::write(output, &out).with_context(|| output.clone())?;
    println!("{output}: the mean of {}", inputs.join(", "));
    Ok(())
}
