//! The int8 policy kernel: the same network as [`crate::policy`] with 8-bit
//! weights and activations and 32-bit accumulation, for a quarter of the
//! flash.
//!
//! ## Format (`b"ACQ8"`, version 1)
//!
//! A [`Blob`] with magic [`Q8_MAGIC`] and the same [`Header`]; per linear
//! layer the parameter bytes hold `n_out` per-row weight scales (`f32`), the
//! `n_out` biases (`f32`), then the `n_out x n_in` weights as `i8`, row by
//! row, padded with zeros to a multiple of 4 bytes (so the next layer's
//! floats stay 4-aligned).
//!
//! ## Arithmetic
//!
//! Each layer's input `x` is quantized symmetrically with one scale,
//! `s_x = max |x| / 127`, `x_q = round_half_even(x / s_x)`; row `o` computes the exact
//! integer dot product `acc = sum_i w_q[o][i] x_q[i]` (at most
//! 256 * 127 * 127, far inside `i32`) and
//! `y[o] = (acc s_w[o]) s_x + b[o]`. ReLU, SimAM and the tanh head run in
//! `f32` as in the float kernel. Weights are quantized per output row
//! (per channel) by `aerocharge quantize` on the host.

use crate::dsp::pair_words;
use crate::ops::{check_observation, checked_output, squash, KernelError, KernelMath, Math};
use crate::weights::{decode_as, encode_as, le_f32, Blob, Header, WeightError, MAX_WIDTH};
use crate::ACTION_DIM;

/// The int8 blob's first four bytes.
pub const Q8_MAGIC: [u8; 4] = *b"ACQ8";

/// Bytes of one layer's int8 weights, padded to a multiple of 4.
const fn padded(n: usize) -> usize {
    n.div_ceil(4) * 4
}

/// Parameter bytes of an int8 network with layer sizes `sizes`.
pub fn q8_param_bytes(sizes: &[u16]) -> usize {
    sizes
        .windows(2)
        .map(|w| {
            let (ni, no) = (w[0] as usize, w[1] as usize);
            8 * no + padded(ni * no)
        })
        .sum()
}

/// Writes an int8 blob (header `magic` must be [`Q8_MAGIC`]; the checksum
/// is computed here) into `out`; returns the length.
pub fn encode_q8(header: &Header, params: &[u8], out: &mut [u8]) -> Result<usize, WeightError> {
    encode_as(header, params, out, Q8_MAGIC, q8_param_bytes(&header.sizes))
}

/// Activation storage for [`QPolicyNet::act`].
#[derive(Clone, Debug)]
pub struct QScratch {
    a: [f32; MAX_WIDTH],
    b: [f32; MAX_WIDTH],
    /// A layer's quantized input, packed into the pairs of
    /// [`crate::dsp::gemv_q8`].
    p: [u32; MAX_WIDTH / 2],
    /// The integer dot products of a layer, before scaling.
    acc: [i32; MAX_WIDTH],
}

impl QScratch {
    /// Zeroed scratch, usable in a `static`.
    pub const fn new() -> Self {
        QScratch {
            a: [0.0; MAX_WIDTH],
            b: [0.0; MAX_WIDTH],
            p: [0; MAX_WIDTH / 2],
            acc: [0; MAX_WIDTH],
        }
    }
}

impl Default for QScratch {
    fn default() -> Self {
        Self::new()
    }
}

/// A decoded, checked int8 policy borrowing its parameters.
#[derive(Clone, Debug)]
pub struct QPolicyNet<'a> {
    header: Header,
    params: &'a [u8],
}

impl<'a> QPolicyNet<'a> {
    /// Decodes and checks an int8 blob (shape, length, checksum, every
    /// scale and bias finite).
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, WeightError> {
        let Blob { header, params, .. } = decode_as(bytes, Q8_MAGIC, q8_param_bytes)?;
        let mut off = 0;
        for w in header.sizes.windows(2) {
            let (ni, no) = (w[0] as usize, w[1] as usize);
            let floats = &params[off..off + 8 * no];
            if let Some(i) = floats.chunks_exact(4).position(|c| !le_f32(c).is_finite()) {
                return Err(WeightError::NonFinite(off / 4 + i));
            }
            off += 8 * no + padded(ni * no);
        }
        Ok(QPolicyNet { header, params })
    }

    /// The header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Runs the network; returns the last layer's outputs.
    pub fn forward<'s>(
        &self,
        obs: &[f32],
        scratch: &'s mut QScratch,
    ) -> Result<&'s [f32], KernelError> {
        self.forward_with(obs, scratch, |_| {})
    }

    /// [`QPolicyNet::forward`] with a hook after each linear layer.
    pub fn forward_with<'s>(
        &self,
        obs: &[f32],
        scratch: &'s mut QScratch,
        after_layer: impl FnMut(usize),
    ) -> Result<&'s [f32], KernelError> {
        self.forward_in::<Math>(obs, scratch, after_layer)
    }

    /// [`Self::forward_with`] with the transcendental functions of `M`
    /// ([`crate::ops::Libm`] or [`crate::ops::Fast`]) whatever the
    /// `fast-math` feature says: what measures one against the other.
    #[inline(never)]
    pub fn forward_in<'s, M: KernelMath>(
        &self,
        obs: &[f32],
        scratch: &'s mut QScratch,
        mut after_layer: impl FnMut(usize),
    ) -> Result<&'s [f32], KernelError> {
        let n_in = self.header.obs_dim as usize;
        check_observation(obs, n_in)?;
        let QScratch { a, b, p, acc } = scratch;
        let (mut x, mut y) = (a, b);
        x[..n_in].copy_from_slice(obs);
        let sizes = &self.header.sizes;
        let layers = sizes.len() - 1;
        let mut off = 0usize;
        // max |x| of the next layer's input when the last pass over it
        // found it (a hidden layer without SimAM)
        let mut next_max: Option<Option<f32>> = None;
        for l in 0..layers {
            let (ni, no) = (sizes[l] as usize, sizes[l + 1] as usize);
            let scales = &self.params[off..off + 4 * no];
            let bias = &self.params[off + 4 * no..off + 8 * no];
            // the weights to the end of the parameters: a row of `ni` bytes
            // is read in whole groups of four, and the zero pairs past `ni`
            // cancel what that reads of the next row (dsp::gemv_q8)
            let w = &self.params[off + 8 * no..];
            off += 8 * no + padded(ni * no);
            let max = next_max.take().unwrap_or_else(|| max_abs(&x[..ni]));
            let (s_x, words) = quantize_packed_with(&x[..ni], max, &mut p[..]);
            crate::dsp::gemv_q8(&mut acc[..no], &p[..words], w, ni);
            let rows = y[..no]
                .iter_mut()
                .zip(&acc[..no])
                .zip(scales.chunks_exact(4).zip(bias.chunks_exact(4)));
            let hidden = l + 1 < layers;
            let pfam = self.header.pfam_mask & (1 << l) != 0;
            if !hidden {
                for ((yo, &sum), (sc, bo)) in rows {
                    *yo = row_value(sum, sc, s_x, bo);
                }
            } else {
                // ReLU in the same pass, on the bits: `v` is never NaN (a
                // finite sum times a finite scale is finite or infinite,
                // times s_x > 0, or s_x = 0 with a zero sum, plus a finite
                // bias), so a set sign bit (-0.0 included) is exactly what
                // gives +0.0. The next input's max with it: the bits of
                // values >= 0 order as the values.
                let mut top = 0u32;
                for ((yo, &sum), (sc, bo)) in rows {
                    let v = row_value(sum, sc, s_x, bo).to_bits() as i32;
                    let relu = (v & !(v >> 31)) as u32;
                    top = top.max(relu);
                    *yo = f32::from_bits(relu);
                }
                if pfam {
                    crate::ops::simam_with::<M>(&mut y[..no], self.header.pfam_lambda);
                } else {
                    next_max = Some(finite_max(f32::from_bits(top)));
                }
            }
            core::mem::swap(&mut x, &mut y);
            after_layer(l);
        }
        checked_output(&x[..sizes[layers] as usize])
    }

    /// The deterministic action `tanh(y[0..3])`, never NaN.
    pub fn act(
        &self,
        obs: &[f32],
        scratch: &mut QScratch,
    ) -> Result<[f32; ACTION_DIM], KernelError> {
        self.act_in::<Math>(obs, scratch)
    }

    /// [`Self::act`] with the transcendental functions of `M`.
    pub fn act_in<M: KernelMath>(
        &self,
        obs: &[f32],
        scratch: &mut QScratch,
    ) -> Result<[f32; ACTION_DIM], KernelError> {
        Ok(squash::<M>(self.forward_in::<M>(obs, scratch, |_| {})?))
    }
}

/// Row `o`'s output `(acc s_w) s_x + b` from its integer sum, its weight
/// scale and bias bytes and the input's scale, in that order: `acc s_w` is
/// finite or infinite, never NaN, and `s_x` is 0 only with a zero sum, so
/// the value is never NaN either.
#[inline]
fn row_value(sum: i32, scale: &[u8], s_x: f32, bias: &[u8]) -> f32 {
    sum as f32 * le_f32(scale) * s_x + le_f32(bias)
}

/// `1.5 * 2^23`: for `|v| < 2^22`, `v + ROUND_MAGIC` rounded to `f32` (the
/// FPU's round-to-nearest-even, the same on every IEEE target) is
/// `ROUND_MAGIC + round_half_even(v)`, whose low 16 bits are that integer in
/// two's complement (`0x4B40_0000` has none set).
const ROUND_MAGIC: f32 = 12_582_912.0;

/// `round_half_even(v)` as an `i16`'s bits in the low half of a `u32`, for
/// `|v| <= 2^15`; on the Cortex-M4F one `vadd` and one `vmov`, no branch.
/// NaN and the infinities give 0.
#[inline]
fn round_half(v: f32) -> u32 {
    (v + ROUND_MAGIC).to_bits() & 0xFFFF
}

/// `round_half_even(v)` clamped to `[-127, 127]`, for `|v| <= 2^15`.
#[inline]
fn round_to_i8(v: f32) -> i8 {
    (round_half(v) as u16 as i16).clamp(-127, 127) as i8
}

/// `max |x|` over the finite values, or `None` when a value is not finite
/// or all are zero (the layer's input then quantizes to zeros): the
/// magnitudes compared as integers (`|x|`'s bits order as its value), not
/// through f32::max, a call to libm's fmaxf per value on the Cortex-M4F.
#[inline]
fn max_abs(x: &[f32]) -> Option<f32> {
    let m = x.iter().fold(0u32, |m, v| m.max(v.to_bits() & 0x7FFF_FFFF));
    finite_max(f32::from_bits(m))
}

/// `max` when it may scale a layer: finite, and large enough that
/// `127 / max` is finite too (not a tiny subnormal).
#[inline]
fn finite_max(max: f32) -> Option<f32> {
    (max.is_finite() && max >= 1e-30).then_some(max)
}

/// [`quantize`] straight into the pair words of [`crate::dsp::gemv_q8`]:
/// groups of four inputs to two words ([`crate::dsp::pack_pairs`]'s
/// layout), the last group padded with zeros; returns `s_x` and the words
/// written, `2 ceil(n / 4)`. `xp` must hold that many.
#[inline]
pub fn quantize_packed(x: &[f32], xp: &mut [u32]) -> (f32, usize) {
    quantize_packed_with(x, max_abs(x), xp)
}

/// [`quantize_packed`] with `max |x|` already known ([`max_abs`]).
#[inline]
fn quantize_packed_with(x: &[f32], max: Option<f32>, xp: &mut [u32]) -> (f32, usize) {
    let words = 2 * x.len().div_ceil(4);
    let xp = &mut xp[..words];
    let Some(max) = max else {
        xp.fill(0);
        return (0.0, words);
    };
    // |x inv| <= 127 (1 + 2^-23): rounds into [-127, 127], no clamp needed
    let inv = 127.0 / max;
    let half = |v: f32| round_half(v * inv);
    let mut groups = x.chunks_exact(4);
    for (g, pair) in (&mut groups).zip(xp.chunks_exact_mut(2)) {
        pair.copy_from_slice(&pair_words([
            half(g[0]),
            half(g[1]),
            half(g[2]),
            half(g[3]),
        ]));
    }
    let rest = groups.remainder();
    if !rest.is_empty() {
        let v = |i: usize| rest.get(i).map_or(0, |&x| half(x));
        xp[words - 2..].copy_from_slice(&pair_words([v(0), v(1), v(2), v(3)]));
    }
    (max / 127.0, words)
}

/// Symmetric int8 quantization of `x` into `q`: `q = round_half_even(x /
/// s_x)` with `s_x = max |x| / 127`; returns `s_x` (0 for an all-zero or
/// non-finite input, which quantizes to zeros).
#[inline]
pub fn quantize(x: &[f32], q: &mut [i8]) -> f32 {
    let Some(max) = max_abs(x) else {
        q.iter_mut().for_each(|v| *v = 0);
        return 0.0;
    };
    let inv = 127.0 / max;
    for (qi, &xi) in q.iter_mut().zip(x) {
        *qi = round_to_i8(xi * inv);
    }
    max / 127.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::simam;
    use crate::weights::{Head, FORMAT_VERSION};
    use crate::ObservationMode;

    /// A 4-5-6 int8 net with PFAM, weights `((k * 37) mod 255) - 127`.
    fn blob() -> std::vec::Vec<u8> {
        let mut p = std::vec::Vec::new();
        for (ni, no) in [(4usize, 5usize), (5, 6)] {
            for o in 0..no {
                p.extend_from_slice(&(0.01 * (o + 1) as f32).to_le_bytes());
            }
            for o in 0..no {
                p.extend_from_slice(&(0.1 * o as f32 - 0.2).to_le_bytes());
            }
            for k in 0..ni * no {
                p.push((((k * 37) % 255) as i32 - 127) as i8 as u8);
            }
            while p.len() % 4 != 0 {
                p.push(0);
            }
        }
        encoded(&[4, 5, 6], 1, &p)
    }

    /// The int8 blob of layer sizes `sizes` (Paper observation, Gaussian
    /// head, lambda 1e-4) and parameter bytes `params`.
    fn encoded(sizes: &[u16], pfam_mask: u8, params: &[u8]) -> std::vec::Vec<u8> {
        let mut hs = heapless::Vec::new();
        for &s in sizes {
            hs.push(s).unwrap();
        }
        let h = Header {
            magic: Q8_MAGIC,
            version: FORMAT_VERSION,
            observation: ObservationMode::Paper,
            obs_dim: sizes[0],
            action_dim: 3,
            head: Head::Gaussian,
            sizes: hs,
            pfam_mask,
            pfam_lambda: 1e-4,
            checksum: 0,
            action: crate::weights::ActionMode::Absolute,
        };
        let mut out = std::vec![0u8; params.len() + 256];
        let n = encode_q8(&h, params, &mut out).unwrap();
        out.truncate(n);
        out
    }

    #[test]
    fn rounding_is_half_even_on_the_quantizer_range() {
        // every value an eighth apart, and the f32 neighbours of each
        for k in -128 * 8..=128 * 8 {
            let v = k as f32 / 8.0;
            for v in [
                v,
                f32::from_bits(v.to_bits() + 1),
                f32::from_bits(v.to_bits().max(1) - 1),
            ] {
                if v.abs() > 127.01 {
                    continue;
                }
                let want = v.round_ties_even().clamp(-127.0, 127.0) as i8;
                assert_eq!(round_to_i8(v), want, "{v}");
            }
        }
        assert_eq!(round_to_i8(0.49999997), 0);
        assert_eq!((round_to_i8(-2.5), round_to_i8(2.5)), (-2, 2));
        assert_eq!((round_to_i8(-3.5), round_to_i8(3.5)), (-4, 4));
        assert_eq!((round_to_i8(f32::NAN), round_to_i8(f32::INFINITY)), (0, 0));
        assert_eq!(round_to_i8(-127.004), -127);
    }

    #[test]
    fn packed_quantization_is_the_plain_one_in_pairs() {
        // 42 inputs: ten whole groups and a padded one
        let x: [f32; 42] = core::array::from_fn(|j| ((j * 37 % 23) as f32 - 11.0) * 0.173);
        let mut q = [0i8; 42];
        let s = quantize(&x, &mut q);
        let mut xp = [u32::MAX; 22];
        let (s2, words) = quantize_packed(&x, &mut xp);
        assert_eq!((s2.to_bits(), words), (s.to_bits(), 22));
        let mut padded = [0i8; 44];
        padded[..42].copy_from_slice(&q);
        let mut want = [0u32; 22];
        crate::dsp::pack_pairs(&padded, &mut want);
        assert_eq!(xp, want);
        // a non-finite input zeroes the layer, as does an all-zero one
        let mut bad = x;
        bad[5] = f32::INFINITY;
        assert_eq!(quantize_packed(&bad, &mut xp), (0.0, 22));
        assert_eq!(xp, [0; 22]);
        assert_eq!(quantize(&[0.0; 3], &mut q[..3]), 0.0);
        assert_eq!(quantize(&[f32::NAN, 1.0], &mut q[..2]), 0.0);
    }

    #[test]
    fn quantize_by_hand() {
        let mut q = [0i8; 4];
        let s = quantize(&[0.5, -1.0, 0.25, 0.0], &mut q);
        assert_eq!(q, [64, -127, 32, 0]);
        assert!((s - 1.0 / 127.0).abs() < 1e-9);
        assert_eq!(quantize(&[0.0; 4], &mut q), 0.0);
        assert_eq!(q, [0; 4]);
    }

    #[test]
    fn integer_layer_by_hand() {
        let b = blob();
        let net = QPolicyNet::from_bytes(&b).unwrap();
        let mut s = QScratch::new();
        let obs = [1.0f32, -0.5, 0.25, 0.0];
        let y = net
            .forward_in::<crate::ops::Libm>(&obs, &mut s, |_| {})
            .unwrap()
            .to_vec();
        // layer 0 by hand: x_q = [127, -64, 32, 0], s_x = 1/127
        let w = |k: usize| (((k * 37) % 255) as i32 - 127) as f32;
        let xq = [127.0f32, -64.0, 32.0, 0.0];
        let mut h = [0.0f32; 5];
        for o in 0..5 {
            let acc: f32 = (0..4).map(|i| w(o * 4 + i) * xq[i]).sum();
            h[o] = (acc * (0.01 * (o + 1) as f32) / 127.0 + (0.1 * o as f32 - 0.2)).max(0.0);
        }
        simam(&mut h, 1e-4);
        // layer 1 from the hand-made hidden activations
        let mut q1 = [0i8; 5];
        let s1 = quantize(&h, &mut q1);
        for o in 0..6 {
            let acc: f32 = (0..5).map(|i| w(o * 5 + i) * q1[i] as f32).sum();
            let want = acc * (0.01 * (o + 1) as f32) * s1 + (0.1 * o as f32 - 0.2);
            assert!(
                (y[o] - want).abs() < 1e-4 * want.abs().max(1.0),
                "{o}: {} vs {want}",
                y[o]
            );
        }
        let u = net.act(&obs, &mut s).unwrap();
        assert!(u.iter().all(|v| v.abs() <= 1.0));
    }

    #[test]
    fn malformed_q8_blobs_are_typed() {
        let good = blob();
        assert!(QPolicyNet::from_bytes(&good).is_ok());
        assert_eq!(
            QPolicyNet::from_bytes(&good[..good.len() - 1]).unwrap_err(),
            WeightError::Truncated
        );
        let mut c = good.clone();
        let last = c.len() - 2;
        c[last] ^= 1;
        assert!(matches!(
            QPolicyNet::from_bytes(&c).unwrap_err(),
            WeightError::Checksum { .. }
        ));
        // an f32 blob is not an int8 one, and the other way round
        let mut m = good.clone();
        m[3] = b'W';
        assert_eq!(
            QPolicyNet::from_bytes(&m).unwrap_err(),
            WeightError::BadMagic
        );
        assert_eq!(
            crate::policy::PolicyNet::from_bytes(&good).unwrap_err(),
            WeightError::BadMagic
        );
        let net = QPolicyNet::from_bytes(&good).unwrap();
        let mut s = QScratch::new();
        assert_eq!(
            net.act(&[f32::NAN, 0.0, 0.0, 0.0], &mut s).unwrap_err(),
            KernelError::NonFiniteObservation(0)
        );
    }

    /// An int8 blob of layer sizes `sizes` (last 6, Gaussian head) whose
    /// parameters come from `bytes` (cycled): scales in (0, 0.02], biases
    /// in [-1, 1], every weight byte as it is. With `wild`, the scales and biases are any finite `f32` the bytes
    /// spell instead (huge, tiny, subnormal, negative scales).
    fn random_blob_with(
        sizes: &[u16],
        pfam_mask: u8,
        bytes: &[u8],
        wild: bool,
    ) -> std::vec::Vec<u8> {
        let mut k = 0usize;
        let mut byte = || {
            k += 1;
            bytes[k % bytes.len()]
        };
        let wild_f32 = |byte: &mut dyn FnMut() -> u8| {
            let v = f32::from_le_bytes([byte(), byte(), byte(), byte()]);
            if v.is_finite() {
                v
            } else {
                f32::MAX
            }
        };
        let mut p = std::vec::Vec::new();
        for w in sizes.windows(2) {
            let (ni, no) = (w[0] as usize, w[1] as usize);
            for _ in 0..no {
                let v = if wild {
                    wild_f32(&mut byte)
                } else {
                    (1 + byte() as u32) as f32 * 7.8e-5
                };
                p.extend_from_slice(&v.to_le_bytes());
            }
            for _ in 0..no {
                let v = if wild {
                    wild_f32(&mut byte)
                } else {
                    (byte() as f32 - 127.5) / 127.5
                };
                p.extend_from_slice(&v.to_le_bytes());
            }
            for _ in 0..ni * no {
                p.push(byte());
            }
            while p.len() % 4 != 0 {
                p.push(0);
            }
        }
        encoded(sizes, pfam_mask, &p)
    }

    /// The int8 forward pass written plainly: quantize, the integer dot
    /// product row by row, scale, ReLU, SimAM.
    fn reference_forward(blob: &[u8], obs: &[f32]) -> std::vec::Vec<f32> {
        let net = QPolicyNet::from_bytes(blob).unwrap();
        let h = net.header();
        let mut x = obs.to_vec();
        let mut off = 0;
        let layers = h.sizes.len() - 1;
        for l in 0..layers {
            let (ni, no) = (h.sizes[l] as usize, h.sizes[l + 1] as usize);
            let f = |i: usize| le_f32(&net.params[i..i + 4]);
            let mut q = std::vec![0i8; ni];
            let s_x = quantize(&x, &mut q);
            let mut y: std::vec::Vec<f32> = (0..no)
                .map(|o| {
                    let w = &net.params[off + 8 * no + o * ni..off + 8 * no + (o + 1) * ni];
                    let acc: i32 = w
                        .iter()
                        .zip(&q)
                        .map(|(&w, &q)| w as i8 as i32 * q as i32)
                        .sum();
                    acc as f32 * f(off + 4 * o) * s_x + f(off + 4 * no + 4 * o)
                })
                .collect();
            if l + 1 < layers {
                for v in y.iter_mut() {
                    *v = if *v > 0.0 { *v } else { 0.0 };
                }
                if h.pfam_mask & (1 << l) != 0 {
                    crate::ops::simam_with::<crate::ops::Horner>(&mut y, h.pfam_lambda);
                }
            }
            off += 8 * no + padded(ni * no);
            x = y;
        }
        x
    }

    proptest::proptest! {
        #[test]
        fn never_panics_on_any_bytes(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..400)) {
            let _ = QPolicyNet::from_bytes(&bytes);
        }

        #[test]
        fn the_kernel_is_the_plain_int8_forward_pass(
            obs_dim in 1u16..=70,
            hidden in proptest::collection::vec(2u16..=70, 0..=2),
            pfam_mask in 0u8..4,
            bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 64..512),
            obs_scale in 0.0f32..50.0,
            wild in proptest::prelude::any::<bool>(),
        ) {
            // every width, so whole and padded groups, the four-row and the
            // two-row wide loops and the rest rows; with and without SimAM
            let mut sizes = std::vec![obs_dim];
            sizes.extend(&hidden);
            sizes.push(6);
            // PFAM only after hidden layers
            let hidden_mask = (1u8 << hidden.len()) - 1;
            // wild: overflows to infinity and the layers it zeroes, on
            // the same terms as the plain pass
            let blob = random_blob_with(&sizes, pfam_mask & hidden_mask, &bytes, wild);
            let net = QPolicyNet::from_bytes(&blob).unwrap();
            let obs: std::vec::Vec<f32> = (0..sizes[0] as usize)
                .map(|i| (bytes[i % bytes.len()] as f32 - 128.0) / 128.0 * obs_scale)
                .collect();
            let mut s = QScratch::new();
            let got = net.forward_in::<crate::ops::Horner>(&obs, &mut s, |_| {});
            let want = reference_forward(&blob, &obs);
            match got {
                Ok(y) => {
                    proptest::prop_assert_eq!(y.len(), want.len());
                    for (a, b) in y.iter().zip(&want) {
                        proptest::prop_assert_eq!(a.to_bits(), b.to_bits(), "{:?} vs {:?}", y, want);
                    }
                    // what the kernel returns is finite; the head keeps it in [-1, 1]
                    let u = net.act_in::<crate::ops::Horner>(&obs, &mut s).unwrap();
                    proptest::prop_assert!(u.iter().all(|v| v.abs() <= 1.0));
                }
                Err(e) => proptest::prop_assert!(want.iter().any(|v| !v.is_finite()), "{:?}", e),
            }
        }
    }
}
