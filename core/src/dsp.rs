//! The one place in core with `unsafe`: the Cortex-M4F instructions the
//! compiler does not pick on its own, behind safe functions that check
//! every precondition themselves, with a portable fallback that gives
//! bit-identical results on every other target.
//!
//! ## `dot4_blocks8`: four rows against one input, eight inputs at a time
//!
//! `acc[r] += w_r[j] x[j]` for `j` in `0..8 blocks`, in index order, for
//! the four rows `r` at once. On `target_arch = "arm"` it is one loop of
//! hand-placed instructions per block of eight inputs:
//!
//! ```text
//! vldmia x!,  {s8-s15}     @ x[j..j+8]: one instruction for eight loads
//! vldmia w0!, {s16-s23}    @ row 0's eight weights
//! vmla.f32 s0, s16, s8     @ acc0 += w * x, eight times, j ascending
//! ...                      @ the same for rows 1, 2, 3 (s1, s2, s3)
//! subs n, n, #1 ; bne      @ next block
//! ```
//!
//! 39 instructions for 32 multiply-adds, where the compiler's own loop
//! spent 79 (one `vldr` per weight). `vmla.f32` is the *chained*
//! multiply-accumulate of VFPv4: the product is rounded, then the sum, just
//! as `acc + w * x` in Rust, so the fallback (the same loop in Rust) gives
//! the same bits; `tests/tests/qemu.rs` checks it on the emulated core
//! (golden actions and whole episodes, bit for bit).
//!
//! ## Safety
//!
//! The assembly reads `8 blocks` `f32`s from `x` and from each row, and
//! writes the four accumulators; the safe wrapper derives `blocks` from the
//! slices' lengths, so it never reads past them. It touches no stack, and
//! names every register it changes (`s0`-`s3`, `s8`-`s23`, the pointers and
//! the counter); the compiler saves `s16`-`s23` (callee-saved under
//! AAPCS-VFP) around it.
#![allow(unsafe_code)]

/// `acc[r] += rows[r][j] * x[j]` for `j` in `0..8 b`, index order, where
/// `b` is the largest count of whole blocks of eight that `x` and every row
/// hold; returns `8 b`, the inputs done (the caller does the rest).
#[inline]
pub fn dot4_blocks8(acc: &mut [f32; 4], x: &[f32], rows: [&[f32]; 4]) -> usize {
    let len = rows.iter().fold(x.len(), |m, r| m.min(r.len()));
    let blocks = len / 8;
    if blocks == 0 {
        return 0;
    }
    imp::dot4_blocks8(acc, x, rows, blocks);
    8 * blocks
}

#[cfg(target_arch = "arm")]
mod imp {
    /// `blocks >= 1`, and `x` and every row hold at least `8 blocks` values
    /// (checked by [`super::dot4_blocks8`]).
    #[inline]
    pub(super) fn dot4_blocks8(acc: &mut [f32; 4], x: &[f32], rows: [&[f32]; 4], blocks: usize) {
        debug_assert!(blocks >= 1 && x.len() >= 8 * blocks);
        debug_assert!(rows.iter().all(|r| r.len() >= 8 * blocks));
        // SAFETY: see the module's "Safety": the pointers cover 8 blocks
        // values each (the caller's check), the accumulators are a valid
        // &mut [f32; 4], and every register written is declared.
        unsafe {
            core::arch::asm!(
                "vldmia {acc}, {{s0-s3}}",
                "2:",
                "vldmia {x}!, {{s8-s15}}",
                "vldmia {w0}!, {{s16-s23}}",
                "vmla.f32 s0, s16, s8",
                "vmla.f32 s0, s17, s9",
                "vmla.f32 s0, s18, s10",
                "vmla.f32 s0, s19, s11",
                "vmla.f32 s0, s20, s12",
                "vmla.f32 s0, s21, s13",
                "vmla.f32 s0, s22, s14",
                "vmla.f32 s0, s23, s15",
                "vldmia {w1}!, {{s16-s23}}",
                "vmla.f32 s1, s16, s8",
                "vmla.f32 s1, s17, s9",
                "vmla.f32 s1, s18, s10",
                "vmla.f32 s1, s19, s11",
                "vmla.f32 s1, s20, s12",
                "vmla.f32 s1, s21, s13",
                "vmla.f32 s1, s22, s14",
                "vmla.f32 s1, s23, s15",
                "vldmia {w2}!, {{s16-s23}}",
                "vmla.f32 s2, s16, s8",
                "vmla.f32 s2, s17, s9",
                "vmla.f32 s2, s18, s10",
                "vmla.f32 s2, s19, s11",
                "vmla.f32 s2, s20, s12",
                "vmla.f32 s2, s21, s13",
                "vmla.f32 s2, s22, s14",
                "vmla.f32 s2, s23, s15",
                "vldmia {w3}!, {{s16-s23}}",
                "vmla.f32 s3, s16, s8",
                "vmla.f32 s3, s17, s9",
                "vmla.f32 s3, s18, s10",
                "vmla.f32 s3, s19, s11",
                "vmla.f32 s3, s20, s12",
                "vmla.f32 s3, s21, s13",
                "vmla.f32 s3, s22, s14",
                "vmla.f32 s3, s23, s15",
                "subs {n}, {n}, #1",
                "bne 2b",
                "vstmia {acc}, {{s0-s3}}",
                acc = in(reg) acc.as_mut_ptr(),
                x = inout(reg) x.as_ptr() => _,
                w0 = inout(reg) rows[0].as_ptr() => _,
                w1 = inout(reg) rows[1].as_ptr() => _,
                w2 = inout(reg) rows[2].as_ptr() => _,
                w3 = inout(reg) rows[3].as_ptr() => _,
                n = inout(reg) blocks => _,
                out("s0") _, out("s1") _, out("s2") _, out("s3") _,
                out("s8") _, out("s9") _, out("s10") _, out("s11") _,
                out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                out("s16") _, out("s17") _, out("s18") _, out("s19") _,
                out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                options(nostack),
            );
        }
    }
}

#[cfg(not(target_arch = "arm"))]
mod imp {
    /// The portable twin of the assembly: the same sums in the same order.
    #[inline]
    pub(super) fn dot4_blocks8(acc: &mut [f32; 4], x: &[f32], rows: [&[f32]; 4], blocks: usize) {
        let n = 8 * blocks;
        for (a, row) in acc.iter_mut().zip(rows) {
            for (&w, &xj) in row[..n].iter().zip(&x[..n]) {
                *a += w * xj;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_of_eight_in_index_order() {
        // 19 inputs: two blocks done here, three left to the caller
        let x: [f32; 19] = core::array::from_fn(|j| 0.1 * j as f32 - 0.7);
        let rows: [[f32; 19]; 4] =
            core::array::from_fn(|r| core::array::from_fn(|j| ((r * 19 + j) as f32).sin()));
        let mut acc = [1.0f32, -2.0, 0.5, 0.0];
        let done = dot4_blocks8(&mut acc, &x, [&rows[0], &rows[1], &rows[2], &rows[3]]);
        assert_eq!(done, 16);
        for r in 0..4 {
            // the reference: the bias first, then j = 0, 1, ... one by one
            let mut want = [1.0f32, -2.0, 0.5, 0.0][r];
            for j in 0..16 {
                want += rows[r][j] * x[j];
            }
            assert_eq!(acc[r].to_bits(), want.to_bits(), "row {r}");
        }
        // a short row limits the blocks; nothing happens below eight
        let mut a2 = [0.0f32; 4];
        assert_eq!(
            dot4_blocks8(&mut a2, &x, [&rows[0], &rows[1][..9], &rows[2], &rows[3]]),
            8
        );
        assert_eq!(
            dot4_blocks8(&mut a2, &x[..7], [&rows[0], &rows[1], &rows[2], &rows[3]]),
            0
        );
    }
}
