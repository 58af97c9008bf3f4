//! The cross-compiled inference tests: the policy on a Cortex-M4F under
//! QEMU (mps2-an386).
//!
//! This test (1) exports an actor from the host trainer and computes golden
//! actions for 64 observations with the trainer's own forward pass, (2) runs
//! one episode in the firmware loop on the host, (3) builds the firmware
//! image with those weights and golden data embedded, (4) boots it in
//! `qemu-system-arm` with `-icount shift=0` under a timeout, and (5) requires
//! its `N passed, 0 failed` and a zero exit. The firmware's report
//! (instructions per layer, loop accounting, flash and RAM) is printed.
//!
//! Golden layout (little-endian): `b"ACGD"`, u32 n, u32 dim, n*dim f32
//! observations, n*3 f32 actions, u64 seed, u32 slots, then the 7 f32
//! metrics of `Metric::FIRMWARE_GOLDEN` (f1, f2, total data, final Jain,
//! lost, backlog left, return) of the float blob's episode, and the same 7
//! of the int8 blob's episode; then the shipped policy's (shipped.bin,
//! `policies/default.bin`, a residual on the planner) scenario
//! (`policies/default.toml`) as u32 length + postcard bytes, u64 seed, u32
//! slots and the 7 metrics of its episode; then the same for the shipped
//! any-layout policy (any_layout.bin, `policies/any-layout.bin`, a residual
//! with a learned dwell, 90-192-3) on `policies/any-layout-scenario.toml`
//! (a layout drawn from the episode seed).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use aerocharge_core::ops::Horner;
use aerocharge_core::weights::Head;
use aerocharge_core::{rng, Scenario};
use aerocharge_firmware_sim::{Clock, Controller};
use aerocharge_train::algo::sac::{Sac, SacConfig};
use aerocharge_train::export::{actor_blob, quantize_blob};
use aerocharge_train::nn::mlp::MlpCache;

const SEED: u64 = 7;
const N_OBS: usize = 64;
/// The seed of the shipped policy's episode.
const SHIPPED_SEED: u64 = 3;
/// The seed of the any-layout policy's episode (and so of its layout).
const ANY_LAYOUT_SEED: u64 = 5;

struct Zero;
impl Clock for Zero {
    fn now(&mut self) -> u64 {
        0
    }
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

/// Writes policy.bin and golden.bin into `dir`.
fn golden(dir: &Path) {
    let mut r = rng::seeded(2026);
    let mut sac = Sac::<f32>::new(SacConfig::default(), 42, 3, &mut r);
    // activations of order 1-10, so the comparison means something
    sac.st.actor.params.iter_mut().for_each(|p| *p *= 3.0);
    let blob = actor_blob(
        &sac.st.actor,
        aerocharge_core::ObservationMode::Paper,
        Head::Gaussian,
        aerocharge_core::weights::ActionMode::Absolute,
    )
    .unwrap();
    std::fs::write(dir.join("policy.bin"), &blob).unwrap();
    let q8 = quantize_blob(&blob).unwrap();
    std::fs::write(dir.join("policy_q8.bin"), &q8).unwrap();

    let mut g = Vec::new();
    g.extend_from_slice(b"ACGD");
    g.extend_from_slice(&(N_OBS as u32).to_le_bytes());
    g.extend_from_slice(&42u32.to_le_bytes());
    let obs: Vec<f32> = (0..N_OBS * 42).map(|_| rng::uniform(&mut r)).collect();
    for v in &obs {
        g.extend_from_slice(&v.to_le_bytes());
    }
    let mut cache = MlpCache::default();
    let y = sac.st.actor.forward(&obs, N_OBS, &mut cache).to_vec();
    for k in 0..N_OBS {
        for j in 0..3 {
            g.extend_from_slice(&y[k * 6 + j].tanh().to_le_bytes());
        }
    }
    // the host's run of the firmware loop
    let sc = Scenario::default();
    // the image's kernel math is the default one (core's own exp, libm's
    // tanh: ops::Horner, no fast-math): so is its twin's here
    let mut c = Controller::<Horner>::new_in(sc.clone(), &blob, 1, 1).unwrap();
    let m = c.run_episode(SEED, &mut Zero).unwrap();
    g.extend_from_slice(&SEED.to_le_bytes());
    g.extend_from_slice(&sc.slots.to_le_bytes());
    for metric in aerocharge_core::Metric::FIRMWARE_GOLDEN {
        g.extend_from_slice(&m.get(metric).to_le_bytes());
    }
    // and the int8 blob flown by the same loop
    let mut c = Controller::<Horner>::new_in(sc.clone(), &q8, 1, 1).unwrap();
    let m = c.run_episode(SEED, &mut Zero).unwrap();
    for metric in aerocharge_core::Metric::FIRMWARE_GOLDEN {
        g.extend_from_slice(&m.get(metric).to_le_bytes());
    }
    // the shipped policies on their own scenarios, as the image flies them
    shipped_episode(
        &mut g,
        dir,
        "default.bin",
        "default.toml",
        "shipped.bin",
        SHIPPED_SEED,
    );
    shipped_episode(
        &mut g,
        dir,
        "any-layout.bin",
        "any-layout-scenario.toml",
        "any_layout.bin",
        ANY_LAYOUT_SEED,
    );
    std::fs::write(dir.join("golden.bin"), &g).unwrap();
}

/// Copies `policies/BLOB` into `dir` as `file` and appends to the golden
/// data its scenario (`policies/SCENARIO`, u32 length + postcard bytes),
/// `seed`, the slots and the 7 metrics of the host's episode in the
/// firmware loop.
fn shipped_episode(g: &mut Vec<u8>, dir: &Path, blob: &str, scenario: &str, file: &str, seed: u64) {
    let bytes = std::fs::read(root().join("policies").join(blob)).unwrap();
    std::fs::write(dir.join(file), &bytes).unwrap();
    let sc = aerocharge_train::scenario_file::load(Some(&root().join("policies").join(scenario)))
        .unwrap();
    let mut buf = [0u8; 4096];
    let encoded = postcard::to_slice(&sc, &mut buf).unwrap();
    g.extend_from_slice(&(encoded.len() as u32).to_le_bytes());
    g.extend_from_slice(encoded);
    let mut c = Controller::<Horner>::new_in(sc.clone(), &bytes, 1, 1).unwrap();
    let m = c.run_episode(seed, &mut Zero).unwrap();
    assert_eq!(c.stats().refused, 0);
    g.extend_from_slice(&seed.to_le_bytes());
    g.extend_from_slice(&sc.slots.to_le_bytes());
    for metric in aerocharge_core::Metric::FIRMWARE_GOLDEN {
        g.extend_from_slice(&m.get(metric).to_le_bytes());
    }
}

/// Flash (text + rodata + data) and static RAM (data + bss) of an ELF32,
/// from its section headers.
fn footprint(elf: &[u8]) -> (u64, u64) {
    let u16_at = |o: usize| u16::from_le_bytes([elf[o], elf[o + 1]]) as usize;
    let u32_at = |o: usize| u32::from_le_bytes([elf[o], elf[o + 1], elf[o + 2], elf[o + 3]]) as u64;
    let (shoff, shentsize, shnum) = (u32_at(0x20) as usize, u16_at(0x2E), u16_at(0x30));
    let (mut flash, mut ram) = (0, 0);
    for i in 0..shnum {
        let sh = shoff + i * shentsize;
        let (kind, flags, size) = (u32_at(sh + 4), u32_at(sh + 8), u32_at(sh + 0x14));
        let alloc = flags & 0x2 != 0;
        let write = flags & 0x1 != 0;
        if !alloc {
            continue;
        }
        match (kind, write) {
            (8, _) => ram += size, // NOBITS: .bss, .uninit
            (_, true) => {
                ram += size; // .data: in RAM, and its image in flash
                flash += size;
            }
            _ => flash += size, // .vector_table, .text, .rodata
        }
    }
    (flash, ram)
}

#[test]
fn policy_on_cortex_m4_under_qemu() {
    let root = root();
    let data = root.join("target").join("firmware-data");
    std::fs::create_dir_all(&data).unwrap();
    golden(&data);

    let qemu = "qemu-system-arm";
    assert!(
        Command::new(qemu).arg("--version").output().is_ok(),
        "{qemu} not found: run ./scripts/setup.sh (it installs Debian's qemu-system-arm)"
    );

    let image = root.join("firmware-sim").join("image");
    let target_dir = root.join("target").join("firmware");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .current_dir(&image)
        .args(["build", "--release", "--target-dir"])
        .arg(&target_dir)
        .env("AEROCHARGE_FW_DATA", &data)
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env_remove("CARGO_BUILD_TARGET")
        .env_remove("CARGO_TARGET_DIR")
        .status()
        .expect("cargo runs");
    assert!(status.success(), "the firmware image did not build");
    let elf = target_dir
        .join("thumbv7em-none-eabihf")
        .join("release")
        .join("aerocharge-firmware-image");
    let bytes = std::fs::read(&elf).unwrap();
    let (flash, ram) = footprint(&bytes);
    let weights = std::fs::metadata(data.join("policy.bin")).unwrap().len();
    let weights_q8 = std::fs::metadata(data.join("policy_q8.bin")).unwrap().len();
    println!(
        "image: flash {flash} bytes (float weights {weights}, int8 weights {weights_q8}), static RAM {ram} bytes; \
         the loop's state (Controller, on the stack) is {} bytes on this host",
        std::mem::size_of::<Controller>()
    );

    // boot it, bounded in time
    let mut child = Command::new("timeout")
        .args([
            "120",
            qemu,
            "-machine",
            "mps2-an386",
            "-cpu",
            "cortex-m4",
            "-nographic",
        ])
        .args([
            "-icount",
            "shift=0",
            "-semihosting-config",
            "enable=on,target=native",
            "-kernel",
        ])
        .arg(&elf)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("timeout and qemu start");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(130),
            "qemu did not exit"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    assert!(status.success(), "firmware exit status {status}");
    let summary = stdout
        .lines()
        .find(|l| l.ends_with(" failed") && l.contains(" passed, "))
        .expect("a `N passed, N failed` line");
    assert!(summary.ends_with(", 0 failed"), "{summary}");
    assert!(!summary.starts_with("0 passed"), "{summary}");
}
