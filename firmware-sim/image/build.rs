//! Why this exists: (1) puts `memory.x` where `cortex-m-rt`'s `link.x`
//! finds it; (2) copies the weights and golden data the host test generated
//! (directory in `AEROCHARGE_FW_DATA`: policy.bin, policy_q8.bin,
//! shipped.bin, any_layout.bin, golden.bin) into `OUT_DIR`, where `main.rs`
//! embeds them with `include_bytes!`.

use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x is in the crate");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=AEROCHARGE_FW_DATA");
    let data = std::env::var_os("AEROCHARGE_FW_DATA").map(PathBuf::from).unwrap_or_else(|| {
        panic!("set AEROCHARGE_FW_DATA to the directory with policy.bin, policy_q8.bin, shipped.bin, any_layout.bin and golden.bin (the host test `tests/tests/qemu.rs` writes them)")
    });
    for f in [
        "policy.bin",
        "policy_q8.bin",
        "shipped.bin",
        "any_layout.bin",
        "golden.bin",
    ] {
        let src = data.join(f);
        std::fs::copy(&src, out.join(f)).unwrap_or_else(|e| panic!("{}: {e}", src.display()));
        println!("cargo:rerun-if-changed={}", src.display());
    }
}
