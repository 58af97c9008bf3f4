//! A learned-dwell blob (weight format 3) with its dwell output softened by
//! `alpha` ([`aerocharge_train::export::soften_dwell`]): `u_3 = tanh(alpha
//! y_3)`. `policies/any-layout.bin` is
//! `scale_dwell docs/results/operator-any-layout/h64-scaled/policy-best.bin 0.5`
//! (docs/learning.md, "Softening the learned dwell").
//!
//! `cargo run --release -p aerocharge-train --example scale_dwell -- IN.bin ALPHA OUT.bin`

use anyhow::{bail, Context, Result};

use aerocharge_train::export::soften_dwell;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, alpha, output] = &args[..] else {
        bail!("usage: scale_dwell IN.bin ALPHA OUT.bin");
    };
    let alpha: f32 = alpha
        .parse()
        .with_context(|| format!("ALPHA `{alpha}`: a number in [0, 1]"))?;
    let bytes = std::fs::read(input).with_context(|| input.clone())?;
    let out = soften_dwell(&bytes, alpha).with_context(|| input.clone())?;
    std::fs::write(output, &out).with_context(|| output.clone())?;
    println!("{output}: {input} with its dwell output times {alpha}");
    Ok(())
}
