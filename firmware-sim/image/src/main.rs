//! AeroCharge on a Cortex-M4F (QEMU mps2-an386), weights in flash.
//!
//! (a) Golden observations: the kernel's actions against the ones the host
//!     trainer computed from the same weights (max abs error <= 1e-5).
//! (b) A whole episode of core's MDP in the firmware loop with the float
//!     blob and another with the int8 blob, each one's metrics against the
//!     host's run of the same loop and seed (libm's exp and tanh on both;
//!     `fast-math` is measured beside them, not flown).
//! (c) The shipped policy (`policies/default.bin`, a residual on the
//!     planner: the planner's 2-opt / Or-opt route and dwell rules run here
//!     too) on its own scenario, decoded from the golden data, against the
//!     host's episode.
//! (d) The shipped any-layout policy (`policies/any-layout.bin`, a
//!     residual with a learned dwell, the ensemble of three runs: a 90-192-3
//!     network) on its scenario, a layout drawn from the episode seed,
//!     against the host's episode.
//! Then the cost: instructions per inference per layer, from SysTick
//! under `-icount shift=0` (1 instruction = 1 ns; SysTick at 25 MHz, so one
//! tick = 40 instructions).
//!
//! Prints `N passed, N failed` and exits through semihosting, failing on any
//! mismatch.
#![no_std]
#![no_main]

use aerocharge_core::ops::{Fast, Horner, Libm};
use aerocharge_core::policy::{PolicyNet, Scratch};
use aerocharge_core::qpolicy::{QPolicyNet, QScratch};
use aerocharge_core::{Scenario, OBS_MAX};
use aerocharge_firmware_sim::{Clock, Controller};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use panic_semihosting as _;

/// A 4-aligned wrapper, so the kernel reads the weights as `f32`s.
#[repr(C, align(4))]
struct Aligned<T: ?Sized>(T);

/// The actor, embedded 4-aligned: read in place from flash.
static POLICY_ALIGNED: &Aligned<[u8]> =
    &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/policy.bin")));
static POLICY: &[u8] = &POLICY_ALIGNED.0;
/// The same actor after `aerocharge quantize`: int8 weights, 4-aligned too
/// (the kernel's `ldrd`/`ldm` path reads whole aligned words).
static POLICY_Q8_ALIGNED: &Aligned<[u8]> =
    &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/policy_q8.bin")));
static POLICY_Q8: &[u8] = &POLICY_Q8_ALIGNED.0;
/// The shipped policy, 4-aligned.
static SHIPPED_ALIGNED: &Aligned<[u8]> =
    &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/shipped.bin")));
static SHIPPED: &[u8] = &SHIPPED_ALIGNED.0;
/// The shipped any-layout policy, 4-aligned.
static ANY_LAYOUT_ALIGNED: &Aligned<[u8]> =
    &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/any_layout.bin")));
static ANY_LAYOUT: &[u8] = &ANY_LAYOUT_ALIGNED.0;
/// Golden data from the host (see `tests/tests/qemu.rs` for the layout).
static GOLDEN: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/golden.bin"));

/// Instructions per SysTick tick under `-icount shift=0` on the 25 MHz MPS2.
const INSTR_PER_TICK: u64 = 40;

/// SysTick as a 64-bit tick counter (it counts down from 2^24 - 1; read it
/// at least every 0.67 s of virtual time).
struct SysTickClock {
    last: u32,
    ticks: u64,
}

impl Clock for SysTickClock {
    fn now(&mut self) -> u64 {
        let cur = SYST::get_current();
        self.ticks += (self.last.wrapping_sub(cur) & 0x00FF_FFFF) as u64;
        self.last = cur;
        self.ticks
    }
}

/// A little-endian reader over the golden blob that never panics.
struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let s = self.b.get(self.at..self.at + n)?;
        self.at += n;
        Some(s)
    }
    fn u32(&mut self) -> Option<u32> {
        let s = self.take(4)?;
        Some(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(self.u32()? as u64 | (self.u32()? as u64) << 32)
    }
    fn f32(&mut self) -> Option<f32> {
        self.u32().map(f32::from_bits)
    }
}

/// Where the golden observations and actions lie in [`GOLDEN`].
struct Golden {
    n_obs: usize,
    dim: usize,
    obs_at: usize,
    act_at: usize,
}

impl Golden {
    /// The largest `|act(obs_k) - golden_k|` over every golden observation,
    /// or `None` if the kernel refused one (or the data does not fit).
    fn max_error(
        &self,
        obs: &mut [f32],
        mut act: impl FnMut(&[f32]) -> Option<[f32; 3]>,
    ) -> Option<f32> {
        if self.dim > obs.len() {
            return None;
        }
        let mut max_err = 0.0f32;
        for k in 0..self.n_obs {
            let mut ro = Reader {
                b: GOLDEN,
                at: self.obs_at + 4 * k * self.dim,
            };
            for v in obs[..self.dim].iter_mut() {
                *v = ro.f32().unwrap_or(f32::NAN);
            }
            let mut ra = Reader {
                b: GOLDEN,
                at: self.act_at + 12 * k,
            };
            for ui in act(&obs[..self.dim])? {
                let e = (ui - ra.f32().unwrap_or(f32::NAN)).abs();
                max_err = if e.is_nan() {
                    f32::INFINITY
                } else {
                    max_err.max(e)
                };
            }
        }
        Some(max_err)
    }
}

/// Times one inference (`run` records `clock.now()` after each layer into
/// its marks) and prints instructions per layer and per MAC.
fn report_cost(
    label: &str,
    sizes: &[u16],
    clock: &mut SysTickClock,
    run: impl FnOnce(&mut SysTickClock, &mut [u64; 8]),
) {
    let layers = sizes.len() - 1;
    let mut marks = [0u64; 8];
    let start = clock.now();
    run(clock, &mut marks);
    let (mut prev, mut total_macs) = (start, 0u64);
    for l in 0..layers {
        let macs = sizes[l] as u64 * sizes[l + 1] as u64;
        total_macs += macs;
        hprintln!(
            "{} layer {} ({}x{}): {} instructions, {} MACs",
            label,
            l,
            sizes[l],
            sizes[l + 1],
            (marks[l] - prev) * INSTR_PER_TICK,
            macs
        );
        prev = marks[l];
    }
    let total = (prev - start) * INSTR_PER_TICK;
    hprintln!(
        "{} inference: {} instructions for {} MACs = {} milli-instructions per MAC",
        label,
        total,
        total_macs,
        total * 1000 / total_macs.max(1)
    );
}

struct Tally {
    passed: u32,
    failed: u32,
}

impl Tally {
    fn check(&mut self, name: &str, ok: bool) {
        if ok {
            self.passed += 1;
        } else {
            self.failed += 1;
        }
        hprintln!("{} {}", if ok { "ok  " } else { "FAIL" }, name);
    }
}

fn finish(t: &Tally) -> ! {
    hprintln!("{} passed, {} failed", t.passed, t.failed);
    debug::exit(if t.failed == 0 {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    #[allow(clippy::empty_loop)]
    loop {}
}

/// One episode of `blob` in the firmware loop, its metrics against the
/// host's run of the same loop (`want`), and the loop's accounting.
#[allow(clippy::too_many_arguments)]
fn episode(
    t: &mut Tally,
    label: &str,
    blob: &'static [u8],
    scenario: Scenario,
    seed: u64,
    slots: u32,
    want: &[f32],
    clock: &mut SysTickClock,
) {
    // period and budget: 25 ms of SysTick each (far above one step here)
    let mut c = match Controller::new(scenario, blob, 625_000, 625_000) {
        Ok(c) => c,
        Err(_) => {
            t.check("controller", false);
            return;
        }
    };
    let Ok(m) = c.run_episode(seed, clock) else {
        t.check("episode runs", false);
        return;
    };
    let got = aerocharge_core::Metric::FIRMWARE_GOLDEN.map(|k| m.get(k));
    let exact = got
        .iter()
        .zip(want)
        .all(|(a, b)| a.to_bits() == b.to_bits());
    let close = got
        .iter()
        .zip(want)
        .all(|(a, b)| (a - b).abs() <= 1e-4 * b.abs().max(1.0));
    hprintln!(
        "{} episode seed {}: f1 {} (host {}), f2 {} (host {}), bit-identical: {}",
        label,
        seed,
        got[0],
        want[0],
        got[1],
        want[1],
        exact
    );
    let s = c.stats();
    hprintln!(
        "{} loop: {} steps, {} overruns, max {} instructions per step, mean {}",
        label,
        s.steps,
        s.overruns,
        s.max_ticks * INSTR_PER_TICK,
        s.total_ticks * INSTR_PER_TICK / s.steps.max(1) as u64
    );
    t.check("episode slots", m.slots == slots);
    t.check("episode metrics match the host", close);
    t.check("no step overran its budget", s.overruns == 0);
}

/// One shipped policy's golden episode: its scenario (u32 length +
/// postcard bytes), seed, slots and the host's metrics into `want`; `None`
/// when the data is short or the scenario does not decode.
fn shipped_golden(r: &mut Reader, want: &mut [f32]) -> Option<(Scenario, u64, u32)> {
    let n = r.u32()?;
    let scenario = postcard::from_bytes::<Scenario>(r.take(n as usize)?).ok()?;
    let (seed, slots) = (r.u64()?, r.u32()?);
    for w in want.iter_mut() {
        *w = r.f32()?;
    }
    Some((scenario, seed, slots))
}

/// xorshift32: the test's own deterministic inputs, no dependency.
struct XorShift(u32);

impl XorShift {
    fn next(&mut self) -> u32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 17;
        self.0 ^= self.0 << 5;
        self.0
    }
}

/// `core/src/dsp.rs`'s assembly against plain loops the compiler writes,
/// on this core: 200 random int8 layers (widths 1-64, 42 and 256, 1-9
/// rows, weights at every alignment, with and without bytes after them)
/// through `gemv_q8` and `dot2_q8`, and 100 random float row blocks
/// through `dot4_blocks8`, whose sums must be the same bits. True when
/// every case agrees.
fn dsp_agrees() -> bool {
    use aerocharge_core::dsp;
    let mut r = XorShift(0x9E37_79B9);
    let mut ok = true;
    // 9 rows of 256, 3 bytes of misalignment, 16 trailing bytes
    let mut wbuf = [0u8; 9 * 256 + 3 + 16];
    let mut x = [0i8; 256];
    let mut xp = [0u32; 128];
    for case in 0..200 {
        let ni = match case % 10 {
            0 => 256,
            1 => 42,
            _ => 1 + (r.next() % 64) as usize,
        };
        let rows = 1 + (r.next() % 9) as usize;
        let (shift, tail) = ((r.next() % 4) as usize, (r.next() % 2) as usize * 16);
        for v in wbuf.iter_mut() {
            *v = r.next() as u8;
        }
        let w = &wbuf[shift..shift + ni * rows + tail];
        for v in x[..ni].iter_mut() {
            *v = ((r.next() % 255) as i32 - 127) as i8; // [-127, 127], as quantized
        }
        let groups = ni.div_ceil(4);
        // the input zero-padded to whole groups, packed
        let mut padded = [0i8; 256];
        padded[..ni].copy_from_slice(&x[..ni]);
        dsp::pack_pairs(&padded[..4 * groups], &mut xp);
        let mut out = [0i32; 9];
        dsp::gemv_q8(&mut out[..rows], &xp[..2 * groups], w, ni);
        for (k, &o) in out[..rows].iter().enumerate() {
            let want: i32 = (0..ni)
                .map(|j| w[k * ni + j] as i8 as i32 * x[j] as i32)
                .sum();
            ok &= o == want;
        }
        if rows >= 2 {
            let mut s = [3i32, -5];
            let done = dsp::dot2_q8(&mut s, &xp[..2 * groups], [&w[..ni], &w[ni..2 * ni]]);
            for (k, &v) in s.iter().enumerate() {
                let want: i32 = [3, -5][k]
                    + (0..done)
                        .map(|j| w[k * ni + j] as i8 as i32 * x[j] as i32)
                        .sum::<i32>();
                ok &= v == want;
            }
        }
    }
    let mut xf = [0.0f32; 64];
    let mut wf = [[0.0f32; 64]; 4];
    let f = |v: u32| (v >> 8) as f32 / (1 << 24) as f32 * 4.0 - 2.0;
    for _ in 0..100 {
        let n = 1 + (r.next() % 64) as usize;
        for v in xf[..n].iter_mut() {
            *v = f(r.next());
        }
        for row in wf.iter_mut() {
            for v in row[..n].iter_mut() {
                *v = f(r.next());
            }
        }
        let mut acc = [f(r.next()), f(r.next()), f(r.next()), f(r.next())];
        let start = acc;
        let done = dsp::dot4_blocks8(
            &mut acc,
            &xf[..n],
            [&wf[0][..n], &wf[1][..n], &wf[2][..n], &wf[3][..n]],
        );
        for k in 0..4 {
            let mut want = start[k];
            for j in 0..done {
                want += wf[k][j] * xf[j];
            }
            ok &= acc[k].to_bits() == want.to_bits();
        }
    }
    ok
}

#[entry]
fn main() -> ! {
    let mut t = Tally {
        passed: 0,
        failed: 0,
    };
    let Some(mut cp) = cortex_m::Peripherals::take() else {
        t.check("peripherals", false);
        finish(&t)
    };
    cp.SYST.set_clock_source(SystClkSource::Core);
    cp.SYST.set_reload(0x00FF_FFFF);
    cp.SYST.clear_current();
    cp.SYST.enable_counter();
    let mut clock = SysTickClock {
        last: SYST::get_current(),
        ticks: 0,
    };

    let net = match PolicyNet::from_bytes(POLICY) {
        Ok(n) => n,
        Err(_) => {
            t.check("weights decode", false);
            finish(&t)
        }
    };
    t.check("weights decode from flash", true);
    t.check(
        "dsp assembly agrees with plain loops on random inputs",
        dsp_agrees(),
    );
    t.check("weights read as aligned f32", net.aligned());

    // (a) golden observations
    let mut r = Reader { b: GOLDEN, at: 0 };
    let header = (r.take(4), r.u32(), r.u32());
    let (Some(b"ACGD"), Some(n_obs), Some(dim)) = header else {
        t.check("golden header", false);
        finish(&t)
    };
    let (n_obs, dim) = (n_obs as usize, dim as usize);
    let golden = Golden {
        n_obs,
        dim,
        obs_at: r.at,
        act_at: r.at + 4 * n_obs * dim,
    };
    let act_at = golden.act_at;
    let mut scratch = Scratch::new();
    let mut obs = [0.0f32; OBS_MAX];
    // the default kernel math (core's own exp: ops::Horner)
    let err = golden.max_error(&mut obs, |o| net.act_in::<Horner>(o, &mut scratch).ok());
    hprintln!(
        "golden: {} observations, max abs action error {:?}",
        n_obs,
        err
    );
    t.check("golden actions within 1e-5", err.is_some_and(|e| e <= 1e-5));
    // libm's exp, measured beside it
    let libm_err = golden.max_error(&mut obs, |o| net.act_in::<Libm>(o, &mut scratch).ok());
    hprintln!("libm: max abs action error {:?}", libm_err);
    t.check(
        "libm actions within 1e-5",
        libm_err.is_some_and(|e| e <= 1e-5),
    );
    // micromath's exp and tanh (core's fast-math), measured beside libm
    let fast_err = golden.max_error(&mut obs, |o| net.act_in::<Fast>(o, &mut scratch).ok());
    hprintln!("fast-math: max abs action error {:?}", fast_err);
    t.check(
        "fast-math actions within 2e-3",
        fast_err.is_some_and(|e| e <= 2e-3),
    );

    // cost of one inference, per layer, with the default math, libm's and
    // fast-math's
    let sizes = &net.header().sizes;
    report_cost("float", sizes, &mut clock, |clock, marks| {
        let _ = net.forward_in::<Horner>(&obs[..dim], &mut scratch, |l| marks[l] = clock.now());
    });
    report_cost("float libm", sizes, &mut clock, |clock, marks| {
        let _ = net.forward_in::<Libm>(&obs[..dim], &mut scratch, |l| marks[l] = clock.now());
    });
    report_cost("float fast-math", sizes, &mut clock, |clock, marks| {
        let _ = net.forward_in::<Fast>(&obs[..dim], &mut scratch, |l| marks[l] = clock.now());
    });

    // the int8 kernel: error against the float golden actions, and its cost
    match QPolicyNet::from_bytes(POLICY_Q8) {
        Ok(qnet) => {
            let mut qs = QScratch::new();
            let q_err = golden.max_error(&mut obs, |o| qnet.act_in::<Horner>(o, &mut qs).ok());
            hprintln!(
                "int8: {} weight bytes, max abs action error {:?} against float",
                POLICY_Q8.len(),
                q_err
            );
            t.check(
                "int8 actions within 0.05 of float",
                q_err.is_some_and(|e| e <= 0.05),
            );
            report_cost("int8", sizes, &mut clock, |clock, marks| {
                let _ = qnet.forward_in::<Horner>(&obs[..dim], &mut qs, |l| marks[l] = clock.now());
            });
            report_cost("int8 libm", sizes, &mut clock, |clock, marks| {
                let _ = qnet.forward_in::<Libm>(&obs[..dim], &mut qs, |l| marks[l] = clock.now());
            });
            report_cost("int8 fast-math", sizes, &mut clock, |clock, marks| {
                let _ = qnet.forward_in::<Fast>(&obs[..dim], &mut qs, |l| marks[l] = clock.now());
            });
        }
        Err(_) => t.check("int8 weights decode", false),
    }

    // (b) one episode in the firmware loop against the host's
    r.at = act_at + 12 * n_obs;
    let (Some(seed), Some(slots)) = (r.u64(), r.u32()) else {
        t.check("golden episode", false);
        finish(&t)
    };
    let mut want = [0.0f32; aerocharge_core::Metric::FIRMWARE_GOLDEN.len()];
    for (label, blob) in [("float", POLICY), ("int8", POLICY_Q8)] {
        for w in want.iter_mut() {
            *w = r.f32().unwrap_or(f32::NAN);
        }
        let sc = Scenario::default();
        episode(&mut t, label, blob, sc, seed, slots, &want, &mut clock);
    }

    // (c) the shipped policy on its scenario (postcard-encoded)
    let Some((scenario, seed, slots)) = shipped_golden(&mut r, &mut want) else {
        t.check("golden episode of the shipped policy", false);
        finish(&t)
    };
    let residual = aerocharge_core::kernel::Kernel::from_bytes(SHIPPED)
        .ok()
        .and_then(|k| k.header().action.rho());
    hprintln!(
        "shipped: {} weight bytes, residual rho {:?}",
        SHIPPED.len(),
        residual
    );
    episode(
        &mut t, "shipped", SHIPPED, scenario, seed, slots, &want, &mut clock,
    );

    // (d) the any-layout policy on its scenario, the same way
    let Some((scenario, seed, slots)) = shipped_golden(&mut r, &mut want) else {
        t.check("golden episode of the any-layout policy", false);
        finish(&t)
    };
    match PolicyNet::from_bytes(ANY_LAYOUT) {
        Ok(net) => {
            let sizes = &net.header().sizes;
            hprintln!(
                "any-layout: {} weight bytes, layers {:?}, action {:?}",
                ANY_LAYOUT.len(),
                sizes.as_slice(),
                net.header().action
            );
            let dim = sizes[0] as usize;
            let mut scratch = Scratch::new();
            // the cost of one inference: it does not depend on the input
            let x = [0.5f32; OBS_MAX + 3];
            report_cost("any-layout", sizes, &mut clock, |clock, marks| {
                let _ =
                    net.forward_in::<Horner>(&x[..dim], &mut scratch, |l| marks[l] = clock.now());
            });
        }
        Err(_) => t.check("any-layout weights decode", false),
    }
    episode(
        &mut t,
        "any-layout",
        ANY_LAYOUT,
        scenario,
        seed,
        slots,
        &want,
        &mut clock,
    );
    finish(&t)
}
