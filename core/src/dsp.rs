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
//! ## `dot2_q8`: two int8 rows against packed int16 pairs, `SMLAD`
//!
//! The int8 kernel's exact `i32` dot products, two multiply-adds per
//! instruction. The activations are packed once per layer ([`pack_pairs`]):
//! for inputs `x0 x1 x2 x3`, the words `A = x0 | x2 << 16` and
//! `B = x1 | x3 << 16` (`i16` halves). One `ldr` brings four weights of a
//! row, `sxtb16` sign-extends bytes 0 and 2 into halves and
//! `sxtb16 ..., ror #8` bytes 1 and 3, and `smlad acc, lo, A, acc` adds
//! `w0 x0 + w2 x2`, `smlad acc, hi, B, acc` adds `w1 x1 + w3 x3`. Four
//! groups of four inputs per loop pass:
//!
//! ```text
//! ldrd a, b, [x], #8   @ one group's pairs, for both rows
//! ldr w, [w0], #4 ; sxtb16 lo, w ; sxtb16 hi, w, ror #8
//! smlad s0, lo, a, s0 ; smlad s0, hi, b, s0
//! ...                  @ row 1 the same, then three more groups
//! subs n, n, #1 ; bne
//! ```
//!
//! 46 instructions for 32 multiply-adds (1.44 per MAC); the last 0-3
//! groups go through a one-group loop. The sums are exact
//! integers (at most 256 * 127 * 127, far inside `i32`), so the order does
//! not matter and the fallback gives the same values.
//!
//! ## `gemv_q8`: a whole int8 layer in one block
//!
//! `dot2_q8` is called once per pair of rows, and the calls cost about as
//! much as a fifth of the arithmetic. `gemv_q8` runs every row of a layer
//! inside one `asm!` block, with the loop state (output pointer, rows
//! left, passes) in a small array in memory, in one of two loops:
//!
//! - four rows per pass (`gemv4_q8`), one group of four inputs at a time:
//!   `ldrd` brings the group's pairs for all four rows, and each row spends
//!   one `ldr`, two `sxtb16` and two `smlad` on it; four groups per pass,
//!   then the last 0-3 groups one by one: 86 instructions per 64
//!   multiply-adds (1.34 per MAC). Any row alignment (`ldr` reads unaligned
//!   words on the Armv7-M).
//! - two rows, eight inputs at a time (`gemv2_q8_wide`): `ldm` brings the
//!   four pair words of eight inputs, each row one `ldrd` of eight weights,
//!   four `sxtb16` and four `smlad`; sixteen inputs per pass: 40
//!   instructions per 32 multiply-adds (1.25 per MAC). Rows word-aligned
//!   (`ldrd` faults on an unaligned address) and whole passes (`n_in` a
//!   multiple of 16).
//!
//! `gemv_q8` picks the second where it may. Each row reads whole groups;
//! the bytes past a row's end meet zero pairs (see its docs).
//!
//! ## Safety
//!
//! `dot4_blocks8`'s assembly reads `8 blocks` `f32`s from `x` and from each
//! row, and writes the four accumulators; `dot2_q8`'s reads `4 groups`
//! bytes of each row and `2 groups` words of packed pairs. The safe
//! wrappers derive the counts from the slices' lengths, so neither reads
//! past them. `dot4_blocks8` and `dot2_q8` do not touch the stack, and
//! each names every register it changes (`s0`-`s3` and `s8`-`s23`, or the
//! integer temporaries, and the pointers and the counter); the compiler
//! saves the callee-saved ones (`s16`-`s23` under AAPCS-VFP) around it.
//! The two `gemv` loops need fourteen integer registers where `asm!` hands
//! out twelve: they also use `r6` and `r7` (LLVM's base and frame
//! pointers, which may not be operands), pushed on the stack first and
//! popped last, so both hold their values again when the block ends and
//! `sp` is balanced; every other register they write is declared. An
//! interrupt in between sees an ordinary stack (the pushes are below
//! `sp`'s old value). `ldrd` and `ldm` need 4-aligned addresses: the pairs
//! are `u32`s, and the wide loop checks the rows' alignment first. The
//! four-row loop's and `dot2_q8`'s weight rows may sit anywhere (`ldr`
//! reads unaligned words on the Armv7-M).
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

/// Packs int8 activations into the pair words of `dot2_q8` (four inputs
/// to two words; see the module's docs); returns the inputs packed, a
/// multiple of four.
#[inline]
pub fn pack_pairs(q: &[i8], out: &mut [u32]) -> usize {
    let groups = (q.len() / 4).min(out.len() / 2);
    let half = |v: i8| v as i16 as u16 as u32;
    for (g, pair) in q.chunks_exact(4).take(groups).zip(out.chunks_exact_mut(2)) {
        pair.copy_from_slice(&pair_words([
            half(g[0]),
            half(g[1]),
            half(g[2]),
            half(g[3]),
        ]));
    }
    4 * groups
}

/// The two pair words of one group of four inputs whose `i16` bits are in
/// the low halves of `h`: `A = h0 | h2 << 16`, `B = h1 | h3 << 16` (see
/// the module's docs); the one place that layout is written.
#[inline]
pub fn pair_words(h: [u32; 4]) -> [u32; 2] {
    [h[0] | h[2] << 16, h[1] | h[3] << 16]
}

/// `acc[r] += sum_j rows[r][j] x[j]` (`rows` bytes read as `i8`) for the
/// first `4 g` inputs, `g` the largest count of groups of four that every
/// row and the packed pairs `xp` ([`pack_pairs`]) hold; returns `4 g`.
#[inline]
pub fn dot2_q8(acc: &mut [i32; 2], xp: &[u32], rows: [&[u8]; 2]) -> usize {
    let len = rows[0].len().min(rows[1].len()).min(2 * xp.len());
    let groups = len / 4;
    if groups == 0 {
        return 0;
    }
    imp::dot2_q8(acc, xp, rows, groups / 4, groups % 4);
    4 * groups
}

/// The integer matrix-vector product of an int8 layer:
/// `out[r] = sum_{j < 4 g} w[r stride + j] x[j]` (bytes read as `i8`) for
/// every `r < out.len()`, where `xp` holds the `g = xp.len() / 2` packed
/// groups of the input ([`pack_pairs`]).
///
/// Each row reads `4 g` bytes from its start, whole groups, even when the
/// layer's `n_in` (`<= stride`) is not a multiple of four: the pairs past
/// `n_in` must be zero ([`pack_pairs`] of a zero-padded input), so the bytes
/// read past a row's end (the next row's first weights, or whatever
/// follows in `w`) add exactly nothing. A row whose `4 g` bytes would run
/// past `w` reads only what `w` holds. Four rows at a time through
/// `SMLAD` on the Cortex-M4 (see the module's docs), the last 0-3 rows two
/// at a time and one by one.
pub fn gemv_q8(out: &mut [i32], xp: &[u32], w: &[u8], stride: usize) {
    let g = xp.len() / 2;
    let xp = &xp[..2 * g];
    let rows = out.len();
    // rows whose 4 g bytes lie in w
    let whole = match (w.len() - (4 * g).min(w.len())).checked_div(stride) {
        _ if 4 * g > w.len() => 0,
        Some(more) => rows.min(more + 1),
        None => rows, // stride 0: every row is the first
    };
    // word-aligned rows of whole passes: two rows at a time, eight weights
    // and eight inputs per load (`ldrd`, `ldm` need aligned words)
    let wide = g % 4 == 0 && stride % 4 == 0 && (w.as_ptr() as usize) % 4 == 0;
    let mut r = 0;
    if g > 0 && wide && whole >= 2 {
        let pairs = whole / 2;
        imp::gemv2_q8_wide(&mut out[..2 * pairs], xp, w, stride, pairs);
        r = 2 * pairs;
    } else if g > 0 && whole >= 4 {
        let blocks = whole / 4;
        imp::gemv4_q8(&mut out[..4 * blocks], xp, w, stride, blocks);
        r = 4 * blocks;
    }
    while r + 1 < whole {
        let (r0, r1) = (&w[r * stride..], &w[(r + 1) * stride..]);
        let mut s = [0i32; 2];
        let done = dot2_q8(&mut s, xp, [&r0[..4 * g], &r1[..4 * g]]);
        debug_assert_eq!(done, 4 * g);
        out[r] = s[0];
        out[r + 1] = s[1];
        r += 2;
    }
    for (k, o) in out.iter_mut().enumerate().skip(r) {
        let from = (k * stride).min(w.len());
        let row = &w[from..(from + 4 * g).min(w.len())];
        *o = dot_q8_portable(xp, row);
    }
}

/// `sum_j row[j] x[j]` over the bytes of `row` (at most `2 xp.len()`), the
/// inputs unpacked from `xp`: the reference the assembly must equal.
fn dot_q8_portable(xp: &[u32], row: &[u8]) -> i32 {
    let half = |word: u32, high: bool| (if high { word >> 16 } else { word }) as u16 as i16 as i32;
    row.iter()
        .enumerate()
        .map(|(j, &b)| {
            // x[4k] = lo(A), x[4k+1] = lo(B), x[4k+2] = hi(A), x[4k+3] = hi(B)
            let word = xp[2 * (j / 4) + (j % 2)];
            b as i8 as i32 * half(word, j % 4 >= 2)
        })
        .sum()
}

#[cfg(target_arch = "arm")]
mod imp {
    /// The step every int8 loop is made of: weight word `$w` (bytes
    /// `w0 w1 w2 w3`) sign-extended into halves, `$lo = (w0, w2)` and
    /// `$hi = (w1, w3)` (`$hi` may be `$w` itself), and two `smlad` adding
    /// `w0 x0 + w2 x2` (pair word `$a`) and `w1 x1 + w3 x3` (`$b`) to `$s`.
    macro_rules! q8_word {
        ($w:expr, $lo:expr, $hi:expr, $a:expr, $b:expr, $s:expr) => {
            concat!(
                "sxtb16 ",
                $lo,
                ", ",
                $w,
                "\n",
                "sxtb16 ",
                $hi,
                ", ",
                $w,
                ", ror #8\n",
                "smlad ",
                $s,
                ", ",
                $lo,
                ", ",
                $a,
                ", ",
                $s,
                "\n",
                "smlad ",
                $s,
                ", ",
                $hi,
                ", ",
                $b,
                ", ",
                $s,
                "\n",
            )
        };
    }

    /// One group of four inputs for both int8 rows: the pairs, then per row
    /// one weight word, its two sign-extended halves and two `smlad`.
    macro_rules! q8_group {
        () => {
            concat!(
                "ldrd {a}, {b}, [{x}], #8\n",
                q8_row!("w0", "s0"),
                q8_row!("w1", "s1"),
            )
        };
    }

    /// Row `$w`'s four weights of the group into accumulator `$s`.
    macro_rules! q8_row {
        ($w:literal, $s:literal) => {
            concat!(
                "ldr {w}, [{",
                $w,
                "}], #4\n",
                q8_word!("{w}", "{lo}", "{hi}", "{a}", "{b}", concat!("{", $s, "}")),
            )
        };
    }

    /// Row `$w`'s eight weights against `s8`-`s15` into `$acc`, in index
    /// order.
    macro_rules! f32_row {
        ($w:literal, $acc:literal) => {
            concat!(
                "vldmia {",
                $w,
                "}!, {{s16-s23}}\n",
                "vmla.f32 ",
                $acc,
                ", s16, s8\n",
                "vmla.f32 ",
                $acc,
                ", s17, s9\n",
                "vmla.f32 ",
                $acc,
                ", s18, s10\n",
                "vmla.f32 ",
                $acc,
                ", s19, s11\n",
                "vmla.f32 ",
                $acc,
                ", s20, s12\n",
                "vmla.f32 ",
                $acc,
                ", s21, s13\n",
                "vmla.f32 ",
                $acc,
                ", s22, s14\n",
                "vmla.f32 ",
                $acc,
                ", s23, s15\n",
            )
        };
    }

    /// One group of four inputs for the four rows of a block: the pairs in
    /// `r0`/`r1`, then per row (pointers `r10`, `r11`, `r12`, `lr`) one
    /// weight word into `r2`, its halves in `r3` and `r2`, two `smlad` into
    /// the row's accumulator (`r4`, `r5`, `r8`, `r9`).
    macro_rules! q8_group4 {
        () => {
            concat!(
                "ldrd r0, r1, [r6], #8\n",
                q8_row4!("r10", "r4"),
                q8_row4!("r11", "r5"),
                q8_row4!("r12", "r8"),
                q8_row4!("lr", "r9"),
            )
        };
    }

    /// One row's weight word of the group, from `$w` into `$s`.
    macro_rules! q8_row4 {
        ($w:literal, $s:literal) => {
            concat!(
                "ldr r2, [",
                $w,
                "], #4\n",
                q8_word!("r2", "r3", "r2", "r0", "r1", $s),
            )
        };
    }

    /// `out[r]` for the `4 blocks` rows at `w + r stride`, each `2 xp.len()`
    /// bytes (`xp.len() = 2 g`, `g >= 1`), four rows per pass; the caller
    /// ([`super::gemv_q8`]) checked that every row's bytes lie in `w` and
    /// that `out` holds `4 blocks` values.
    ///
    /// Fourteen registers: the pairs (`r0`, `r1`), the weight word and its
    /// halves (`r2`, `r3`), four accumulators (`r4`, `r5`, `r8`, `r9`),
    /// four row pointers (`r10`-`r12`, `lr`), the input pointer (`r6`) and
    /// the pass counter (`r7`). `r6` and `r7` (LLVM's base and frame
    /// pointers, which `asm!` does not hand out) are pushed first and
    /// popped last, so they hold their values again when the block ends;
    /// the loop state (`st`) lives in memory, its address on the stack.
    pub(super) fn gemv4_q8(out: &mut [i32], xp: &[u32], w: &[u8], stride: usize, blocks: usize) {
        let g = xp.len() / 2;
        debug_assert!(g >= 1 && blocks >= 1 && out.len() >= 4 * blocks);
        debug_assert!(w.len() >= (4 * blocks - 1) * stride + 4 * g);
        // [out, x, w, stride, blocks left, passes, rest, 4 stride - 4 g]
        let mut st: [usize; 8] = [
            out.as_mut_ptr() as usize,
            xp.as_ptr() as usize,
            w.as_ptr() as usize,
            stride,
            blocks,
            g / 4,
            g % 4,
            (4 * stride).wrapping_sub(4 * g),
        ];
        // SAFETY: see the module's "Safety" and the caller's checks: each
        // row pointer reads 4 g bytes of its row, all inside `w`; `xp` is
        // 4-aligned for `ldrd`; the stores write `4 blocks` values of `out`;
        // `st` is a live local; r6 and r7 are restored before the block
        // ends and sp is balanced.
        unsafe {
            core::arch::asm!(
                "push {{r6, r7}}",
                "push {{r0}}",
                "ldr r10, [r0, #8]",
                "ldr r2, [r0, #12]",
                "add r11, r10, r2",
                "add r12, r11, r2",
                "add lr, r12, r2",
                // a block of four rows
                "1:",
                "ldr r0, [sp]",
                "ldr r6, [r0, #4]",
                "ldr r7, [r0, #20]",
                "movs r4, #0",
                "movs r5, #0",
                "mov.w r8, #0",
                "mov.w r9, #0",
                "cmp r7, #0",
                "beq 3f",
                "2:",
                q8_group4!(),
                q8_group4!(),
                q8_group4!(),
                q8_group4!(),
                "subs r7, r7, #1",
                "bne 2b",
                "3:",
                "ldr r0, [sp]",
                "ldr r7, [r0, #24]",
                "cmp r7, #0",
                "beq 5f",
                "4:",
                q8_group4!(),
                "subs r7, r7, #1",
                "bne 4b",
                "5:",
                // store the four sums, step to the next block's rows
                "ldr r0, [sp]",
                "ldr r1, [r0]",
                "stmia r1!, {{r4, r5, r8, r9}}",
                "str r1, [r0]",
                // every row pointer is 4 g past its row's start: the same
                // step takes each to its row four rows on
                "ldr r2, [r0, #28]",
                "add r10, r10, r2",
                "add r11, r11, r2",
                "add r12, r12, r2",
                "add lr, lr, r2",
                "ldr r1, [r0, #16]",
                "subs r1, r1, #1",
                "str r1, [r0, #16]",
                "bne 1b",
                "pop {{r0}}",
                "pop {{r6, r7}}",
                inout("r0") st.as_mut_ptr() => _,
                out("r1") _,
                out("r2") _,
                out("r3") _,
                out("r4") _,
                out("r5") _,
                out("r8") _,
                out("r9") _,
                out("r10") _,
                out("r11") _,
                out("r12") _,
                out("lr") _,
            );
        }
        let _ = st;
    }

    /// Two groups (eight inputs) of one row: its eight weights by one
    /// `ldrd` from `$w` into `r8`/`r9`, against the pairs in `r0`-`r3`, into
    /// `$s`.
    macro_rules! q8_row_wide {
        ($w:literal, $s:literal) => {
            concat!(
                "ldrd r8, r9, [",
                $w,
                "], #8\n",
                q8_word!("r8", "r12", "r8", "r0", "r1", $s),
                q8_word!("r9", "r12", "r9", "r2", "r3", $s),
            )
        };
    }

    /// Eight inputs for both rows: their four pair words by one `ldm`.
    macro_rules! q8_eight_wide {
        () => {
            concat!(
                "ldm r6!, {{r0, r1, r2, r3}}\n",
                q8_row_wide!("r10", "r4"),
                q8_row_wide!("r11", "r5"),
            )
        };
    }

    /// `out[r]` for the `2 pairs` rows at `w + r stride`, each `2 xp.len()`
    /// bytes, `xp.len() = 2 g` with `g` a positive multiple of four, rows
    /// and `xp` word-aligned (`ldrd`, `ldm`); two rows per pass, sixteen
    /// inputs per loop pass. The caller ([`super::gemv_q8`]) checked all of
    /// it and that the rows' bytes lie in `w`.
    ///
    /// Registers: the pairs of eight inputs (`r0`-`r3`), two weight words
    /// and a half (`r8`, `r9`, `r12`), two accumulators (`r4`, `r5`), two
    /// row pointers (`r10`, `r11`), the input pointer (`r6`), the pass
    /// counter (`r7`) and the loop state's address (`lr`); `r6` and `r7`
    /// are pushed and popped as in [`gemv4_q8`].
    pub(super) fn gemv2_q8_wide(
        out: &mut [i32],
        xp: &[u32],
        w: &[u8],
        stride: usize,
        pairs: usize,
    ) {
        let g = xp.len() / 2;
        debug_assert!(g >= 4 && g % 4 == 0 && pairs >= 1 && out.len() >= 2 * pairs);
        debug_assert!(w.len() >= (2 * pairs - 1) * stride + 4 * g);
        debug_assert!(stride % 4 == 0 && (w.as_ptr() as usize) % 4 == 0);
        // [out, x, w, stride, pairs left, passes, -, 2 stride - 4 g]
        let mut st: [usize; 8] = [
            out.as_mut_ptr() as usize,
            xp.as_ptr() as usize,
            w.as_ptr() as usize,
            stride,
            pairs,
            g / 4,
            0,
            (2 * stride).wrapping_sub(4 * g),
        ];
        // SAFETY: as gemv4_q8: each row pointer reads 4 g bytes of its row
        // inside `w`, word-aligned for `ldrd`; `xp` is word-aligned for
        // `ldm`; the stores write `2 pairs` values of `out`; r6 and r7 are
        // restored and sp is balanced.
        unsafe {
            core::arch::asm!(
                "push {{r6, r7}}",
                "ldr r10, [lr, #8]",
                "ldr r2, [lr, #12]",
                "add r11, r10, r2",
                "1:",
                "ldr r6, [lr, #4]",
                "ldr r7, [lr, #20]",
                "movs r4, #0",
                "movs r5, #0",
                "2:",
                q8_eight_wide!(),
                q8_eight_wide!(),
                "subs r7, r7, #1",
                "bne 2b",
                "ldr r0, [lr]",
                "stmia r0!, {{r4, r5}}",
                "str r0, [lr]",
                "ldr r2, [lr, #28]",
                "add r10, r10, r2",
                "add r11, r11, r2",
                "ldr r1, [lr, #16]",
                "subs r1, r1, #1",
                "str r1, [lr, #16]",
                "bne 1b",
                "pop {{r6, r7}}",
                inout("lr") st.as_mut_ptr() => _,
                out("r0") _,
                out("r1") _,
                out("r2") _,
                out("r3") _,
                out("r4") _,
                out("r5") _,
                out("r8") _,
                out("r9") _,
                out("r10") _,
                out("r11") _,
                out("r12") _,
            );
        }
        let _ = st;
    }

    /// `4 passes + rest >= 1` groups of four inputs, `rest < 4`; every
    /// row holds that many bytes times four, and `xp` words times two
    /// (checked by [`super::dot2_q8`]).
    #[inline]
    pub(super) fn dot2_q8(
        acc: &mut [i32; 2],
        xp: &[u32],
        rows: [&[u8]; 2],
        passes: usize,
        rest: usize,
    ) {
        let groups = 4 * passes + rest;
        debug_assert!(groups >= 1 && rest < 4 && xp.len() >= 2 * groups);
        debug_assert!(rows.iter().all(|r| r.len() >= 4 * groups));
        let (mut a0, mut a1) = (acc[0], acc[1]);
        // SAFETY: see the module's "Safety": the pointers cover what the
        // loop reads (the caller's check), `xp` is 4-aligned for `ldrd`,
        // and every register written is an operand.
        unsafe {
            core::arch::asm!(
                "cmp {n}, #0",
                "beq 3f",
                "2:",
                q8_group!(),
                q8_group!(),
                q8_group!(),
                q8_group!(),
                "subs {n}, {n}, #1",
                "bne 2b",
                // the last 0-3 groups, one per pass
                "3:",
                "cmp {r}, #0",
                "beq 5f",
                "4:",
                q8_group!(),
                "subs {r}, {r}, #1",
                "bne 4b",
                "5:",
                s0 = inout(reg) a0,
                s1 = inout(reg) a1,
                x = inout(reg) xp.as_ptr() => _,
                w0 = inout(reg) rows[0].as_ptr() => _,
                w1 = inout(reg) rows[1].as_ptr() => _,
                n = inout(reg) passes => _,
                r = inout(reg) rest => _,
                a = out(reg) _,
                b = out(reg) _,
                w = out(reg) _,
                lo = out(reg) _,
                hi = out(reg) _,
                options(nostack, readonly),
            );
        }
        *acc = [a0, a1];
    }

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
                f32_row!("w0", "s0"),
                f32_row!("w1", "s1"),
                f32_row!("w2", "s2"),
                f32_row!("w3", "s3"),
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
    /// The portable twin of the two-row wide `SMLAD` loop: the same exact
    /// sums.
    pub(super) fn gemv2_q8_wide(
        out: &mut [i32],
        xp: &[u32],
        w: &[u8],
        stride: usize,
        pairs: usize,
    ) {
        gemv4_q8_rows(&mut out[..2 * pairs], xp, w, stride);
    }

    /// The portable twin of the four-row `SMLAD` loop: the same exact sums.
    pub(super) fn gemv4_q8(out: &mut [i32], xp: &[u32], w: &[u8], stride: usize, blocks: usize) {
        gemv4_q8_rows(&mut out[..4 * blocks], xp, w, stride);
    }

    /// Every row of `out`, each `2 xp.len()` bytes at `w + r stride`.
    fn gemv4_q8_rows(out: &mut [i32], xp: &[u32], w: &[u8], stride: usize) {
        let n = 2 * xp.len();
        for (r, o) in out.iter_mut().enumerate() {
            *o = super::dot_q8_portable(xp, &w[r * stride..r * stride + n]);
        }
    }

    /// The portable twin of the `SMLAD` loop: the same exact sums.
    #[inline]
    pub(super) fn dot2_q8(
        acc: &mut [i32; 2],
        xp: &[u32],
        rows: [&[u8]; 2],
        passes: usize,
        rest: usize,
    ) {
        let n = 4 * (4 * passes + rest);
        for (a, row) in acc.iter_mut().zip(rows) {
            *a += super::dot_q8_portable(xp, &row[..n]);
        }
    }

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
    fn int8_pairs_give_the_exact_dot_product() {
        // 37 inputs: two passes of four groups and one group here, one
        // input left to the caller
        let x: [i8; 37] = core::array::from_fn(|j| ((j * 29) % 255) as i32 as i8);
        let rows: [[u8; 37]; 2] =
            core::array::from_fn(|r| core::array::from_fn(|j| ((r * 37 + j) * 83 % 256) as u8));
        let mut xp = [0u32; 18];
        assert_eq!(pack_pairs(&x, &mut xp), 36);
        // the extremes pack as their i16 halves
        let mut ext = [0u32; 2];
        pack_pairs(&[-128, 127, -1, 0], &mut ext);
        assert_eq!(ext, [0xFFFF_FF80, 0x0000_007F]);
        let mut acc = [5i32, -7];
        assert_eq!(dot2_q8(&mut acc, &xp, [&rows[0], &rows[1]]), 36);
        for r in 0..2 {
            let want: i32 = [5, -7][r]
                + (0..36)
                    .map(|j| rows[r][j] as i8 as i32 * x[j] as i32)
                    .sum::<i32>();
            assert_eq!(acc[r], want, "row {r}");
        }
        // fewer than four groups: the rest loop alone
        let mut a = [0i32; 2];
        assert_eq!(dot2_q8(&mut a, &xp[..5], [&rows[0], &rows[1]]), 8);
        let want: i32 = (0..8).map(|j| rows[1][j] as i8 as i32 * x[j] as i32).sum();
        assert_eq!(a[1], want);
        assert_eq!(dot2_q8(&mut a, &xp[..1], [&rows[0], &rows[1]]), 0);
    }

    /// `sum_j w[r stride + j] x[j]` for `j < n`, the plain way.
    fn naive(x: &[i8], w: &[u8], stride: usize, r: usize) -> i32 {
        (0..x.len())
            .map(|j| w[r * stride + j] as i8 as i32 * x[j] as i32)
            .sum()
    }

    #[test]
    fn gemv_is_the_exact_product_for_every_shape() {
        // widths that are and are not whole groups, row counts with 0-3
        // rows past the blocks of four, and the extremes of i8
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for (ni, rows) in [
            (1usize, 1usize),
            (3, 5),
            (4, 4),
            (42, 256),
            (42, 7),
            (256, 6),
            (17, 9),
            (64, 3),
        ] {
            let mut x: std::vec::Vec<i8> = (0..ni).map(|_| next() as i8).collect();
            x[0] = -127;
            let mut w: std::vec::Vec<u8> = (0..ni * rows).map(|_| next() as u8).collect();
            w[0] = 0x80; // -128 in a weight byte
            let words = 2 * ni.div_ceil(4);
            let mut padded = x.clone();
            padded.resize(4 * ni.div_ceil(4), 0);
            let mut xp = std::vec![0u32; words];
            assert_eq!(pack_pairs(&padded, &mut xp), padded.len());
            let mut out = std::vec![i32::MIN; rows];
            gemv_q8(&mut out, &xp, &w, ni);
            for r in 0..rows {
                assert_eq!(out[r], naive(&x, &w, ni, r), "{ni}x{rows} row {r}");
            }
            // with bytes after the weights (the next layer's), the rows read
            // past their end into them, and the zero pairs cancel it
            w.extend((0..16).map(|_| next() as u8));
            let mut out2 = std::vec![0i32; rows];
            gemv_q8(&mut out2, &xp, &w, ni);
            assert_eq!(out2, out, "{ni}x{rows} with trailing bytes");
        }
        // no groups, no rows: nothing read, nothing written
        let mut out = [7i32; 3];
        gemv_q8(&mut out, &[], &[1, 2, 3], 1);
        assert_eq!(out, [0; 3]);
        gemv_q8(&mut [], &[0; 2], &[], 4);
    }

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
