//! The float policy kernel: a hand-written MLP with PFAM (SimAM) that runs
//! a trained actor straight from its serialized weights ([`crate::weights`],
//! magic `b"ACPW"`).
//!
//! ## Borrowing, not copying
//!
//! [`PolicyNet::from_bytes`] checks the blob once (shape, checksum, every
//! parameter finite) and keeps a borrow of the parameter bytes: on a
//! microcontroller the weights stay in flash, and the only RAM the kernel
//! uses is the caller's [`Scratch`] (two activation vectors of
//! [`MAX_WIDTH`]). After the check no accessor can fail on the weights: every
//! later error is about the observation. A blob stored at a 4-aligned
//! address (the firmware aligns its `include_bytes!`) is read as `f32`s
//! directly; any other placement is read byte-wise, with the same result.
//!
//! ## The network (`docs/model.md` "Learning defaults")
//!
//! `h_1 = ReLU(W_1 x + b_1)`, then SimAM ([`crate::ops::simam`]) on `h_1`
//! where the header's PFAM mask says so, ... , `y = W_L h_{L-1} + b_L`. The
//! action is `tanh(y[0..3])`: for a Gaussian head `y` is `(mean, log_std)`
//! and the deterministic action is the squashed mean; a deterministic head
//! (TD3) outputs the pre-squash action directly.

use crate::ops::{
    check_observation, checked_output, hidden_activation, squash, KernelError, KernelMath, Math,
};
use crate::weights::{decode_as, le_f32, param_count, Header, WeightError, MAGIC, MAX_WIDTH};
use crate::ACTION_DIM;

/// Activation storage for [`PolicyNet::act`]: the only RAM the kernel uses.
#[derive(Clone, Debug)]
pub struct Scratch {
    a: [f32; MAX_WIDTH],
    b: [f32; MAX_WIDTH],
}

impl Scratch {
    /// Zeroed scratch, usable in a `static`.
    pub const fn new() -> Self {
        Scratch {
            a: [0.0; MAX_WIDTH],
            b: [0.0; MAX_WIDTH],
        }
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

/// A decoded, checked policy borrowing its parameters from the blob.
#[derive(Clone, Debug)]
pub struct PolicyNet<'a> {
    header: Header,
    params: &'a [u8],
    /// The same parameters as `f32`s, when they are 4-aligned in memory
    /// (and the target is little-endian): the fast path.
    floats: Option<&'a [f32]>,
}

impl<'a> PolicyNet<'a> {
    /// Decodes and checks a blob (shape, length, checksum, finiteness).
    /// O(parameters); nothing is copied.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, WeightError> {
        let blob = decode_as(bytes, MAGIC, |sizes| 4 * param_count(sizes))?;
        if let Some(i) = blob
            .params
            .chunks_exact(4)
            .position(|c| !le_f32(c).is_finite())
        {
            return Err(WeightError::NonFinite(i));
        }
        let floats = if cfg!(target_endian = "little") {
            bytemuck::try_cast_slice::<u8, f32>(blob.params).ok()
        } else {
            None
        };
        Ok(PolicyNet {
            header: blob.header,
            params: blob.params,
            floats,
        })
    }

    /// The header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// True when the parameters are read as aligned `f32`s (a blob placed at
    /// a 4-aligned address); else they are assembled from bytes. Both paths
    /// compute the same values in the same order.
    pub fn aligned(&self) -> bool {
        self.floats.is_some()
    }

    /// Runs the network on `obs` and returns the last layer's outputs (in
    /// `scratch`): `(mean, log_std)` for a Gaussian head.
    pub fn forward<'s>(
        &self,
        obs: &[f32],
        scratch: &'s mut Scratch,
    ) -> Result<&'s [f32], KernelError> {
        self.forward_with(obs, scratch, |_| {})
    }

    /// [`PolicyNet::forward`], calling `after_layer(l)` when linear layer
    /// `l` (with its activation and SimAM) is done: the hook the firmware
    /// uses to time each layer.
    pub fn forward_with<'s>(
        &self,
        obs: &[f32],
        scratch: &'s mut Scratch,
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
        scratch: &'s mut Scratch,
        mut after_layer: impl FnMut(usize),
    ) -> Result<&'s [f32], KernelError> {
        let n_in = self.header.obs_dim as usize;
        check_observation(obs, n_in)?;
        let Scratch { a, b } = scratch;
        let (mut x, mut y) = (a, b);
        x[..n_in].copy_from_slice(obs);
        let sizes = &self.header.sizes;
        let layers = sizes.len() - 1;
        let mut off = 0usize;
        for l in 0..layers {
            let (ni, no) = (sizes[l] as usize, sizes[l + 1] as usize);
            let (wo, bo) = (off, off + ni * no);
            off += (ni + 1) * no;
            match self.floats {
                Some(p) => linear_f32(&x[..ni], &p[wo..bo], &p[bo..bo + no], &mut y[..no]),
                None => {
                    let p = self.params;
                    linear(
                        &x[..ni],
                        |o| {
                            p[4 * (wo + o * ni)..4 * (wo + (o + 1) * ni)]
                                .chunks_exact(4)
                                .map(le_f32)
                        },
                        |o| le_f32(&p[4 * (bo + o)..4 * (bo + o + 1)]),
                        &mut y[..no],
                    )
                }
            }
            if l + 1 < layers {
                hidden_activation::<M>(
                    &mut y[..no],
                    self.header.pfam_mask & (1 << l) != 0,
                    self.header.pfam_lambda,
                );
            }
            core::mem::swap(&mut x, &mut y);
            after_layer(l);
        }
        checked_output(&x[..sizes[layers] as usize])
    }

    /// The deterministic action `tanh(mean)` in `[-1, 1]^3` for `obs`.
    /// Never NaN: a bad observation is an error (fly [`crate::ops::SAFE_ACTION`]).
    pub fn act(
        &self,
        obs: &[f32],
        scratch: &mut Scratch,
    ) -> Result<[f32; ACTION_DIM], KernelError> {
        self.act_in::<Math>(obs, scratch)
    }

    /// [`Self::act`] with the transcendental functions of `M`.
    pub fn act_in<M: KernelMath>(
        &self,
        obs: &[f32],
        scratch: &mut Scratch,
    ) -> Result<[f32; ACTION_DIM], KernelError> {
        Ok(squash::<M>(self.forward_in::<M>(obs, scratch, |_| {})?))
    }
}

/// `y = W x + b`, row `o` of `W` from `row(o)` (`x.len()` values) and
/// `b[o]` from `bias(o)`.
///
/// Four output rows at a time: each `x[i]` is loaded once for four
/// multiply-adds (on the Cortex-M4 this took the 256x256 layer from 4.6 to
/// 2.6 instructions per MAC, `docs/embedded.md`). Every row still sums `b + w_0 x_0 + w_1 x_1 + ...`
/// in index order, so the result does not depend on the blocking (or on the
/// weights' path, aligned `f32` or bytes).
#[inline(always)]
fn linear<I: Iterator<Item = f32>>(
    x: &[f32],
    row: impl Fn(usize) -> I,
    bias: impl Fn(usize) -> f32,
    y: &mut [f32],
) {
    let n_out = y.len();
    let mut o = 0;
    while o + 4 <= n_out {
        let mut acc = [bias(o), bias(o + 1), bias(o + 2), bias(o + 3)];
        let rows = x
            .iter()
            .zip(row(o))
            .zip(row(o + 1))
            .zip(row(o + 2))
            .zip(row(o + 3));
        for ((((&xi, w0), w1), w2), w3) in rows {
            acc[0] += w0 * xi;
            acc[1] += w1 * xi;
            acc[2] += w2 * xi;
            acc[3] += w3 * xi;
        }
        y[o..o + 4].copy_from_slice(&acc);
        o += 4;
    }
    while o < n_out {
        let mut acc = bias(o);
        for (&xi, w) in x.iter().zip(row(o)) {
            acc += w * xi;
        }
        y[o] = acc;
        o += 1;
    }
}

/// [`linear`] for aligned `f32` weights (`w`: `y.len()` rows of `x.len()`),
/// the fast path: four rows at a time, their first `8 k` inputs through
/// [`crate::dsp::dot4_blocks8`] (on the Cortex-M4F eight weights per
/// `vldmia`), the rest here. Same sums in the same order as [`linear`].
#[inline(always)]
fn linear_f32(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32]) {
    let n = x.len();
    let mut blocks = w.chunks_exact(4 * n);
    let mut o = 0;
    for block in &mut blocks {
        let (r0, rest) = block.split_at(n);
        let (r1, rest) = rest.split_at(n);
        let (r2, r3) = rest.split_at(n);
        let mut acc = [b[o], b[o + 1], b[o + 2], b[o + 3]];
        let done = crate::dsp::dot4_blocks8(&mut acc, x, [r0, r1, r2, r3]);
        for i in done..n {
            acc[0] += r0[i] * x[i];
            acc[1] += r1[i] * x[i];
            acc[2] += r2[i] * x[i];
            acc[3] += r3[i] * x[i];
        }
        y[o..o + 4].copy_from_slice(&acc);
        o += 4;
    }
    for (row, (yo, &bo)) in blocks
        .remainder()
        .chunks_exact(n)
        .zip(y[o..].iter_mut().zip(&b[o..]))
    {
        let mut acc = bo;
        for (&wi, &xi) in row.iter().zip(x) {
            acc += wi * xi;
        }
        *yo = acc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checksum::crc32;
    use crate::ops::Libm;
    use crate::weights::tests::{blob, small};
    use crate::weights::{encode, Blob, Head};
    use proptest::prelude::*;

    /// Reference forward pass in f64 straight from the formulas.
    fn reference(obs: &[f32]) -> std::vec::Vec<f64> {
        let (h, p) = small();
        let params: std::vec::Vec<f64> = p.chunks_exact(4).map(|c| le_f32(c) as f64).collect();
        let mut x: std::vec::Vec<f64> = obs.iter().map(|&v| v as f64).collect();
        let mut off = 0;
        let layers = h.sizes.len() - 1;
        for l in 0..layers {
            let (ni, no) = (h.sizes[l] as usize, h.sizes[l + 1] as usize);
            let mut y = std::vec![0.0; no];
            for o in 0..no {
                y[o] = params[off + ni * no + o]
                    + (0..ni)
                        .map(|i| params[off + o * ni + i] * x[i])
                        .sum::<f64>();
            }
            off += (ni + 1) * no;
            if l + 1 < layers {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
                if l == 0 {
                    let m = no as f64;
                    let mu = y.iter().sum::<f64>() / m;
                    let var = y.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / (m - 1.0);
                    for v in y.iter_mut() {
                        let e_inv = (*v - mu).powi(2) / (4.0 * (var + 1e-4)) + 0.5;
                        *v /= 1.0 + (-e_inv).exp();
                    }
                }
            }
            x = y;
        }
        x
    }

    #[test]
    fn matches_reference() {
        let b = blob();
        let net = PolicyNet::from_bytes(&b).unwrap();
        let mut s = Scratch::new();
        for k in 0..50 {
            let obs: [f32; 4] = core::array::from_fn(|i| ((k * 7 + i * 3) as f32).cos() * 3.0);
            let want = reference(&obs);
            let got = net.forward_in::<Libm>(&obs, &mut s, |_| {}).unwrap();
            for (g, w) in got.iter().zip(&want) {
                assert!((*g as f64 - w).abs() < 1e-6, "{g} vs {w}");
            }
            let u = net.act_in::<Libm>(&obs, &mut s).unwrap();
            for j in 0..3 {
                assert!((u[j] as f64 - want[j].tanh()).abs() < 1e-6);
            }
            // micromath's exp: within a few 1e-3 of the reference
            let f = net.act_in::<crate::ops::Fast>(&obs, &mut s).unwrap();
            for j in 0..3 {
                assert!((f[j] as f64 - want[j].tanh()).abs() < 5e-3, "{f:?}");
            }
        }
    }

    #[test]
    fn every_malformed_class_is_typed() {
        let good = blob();
        // truncated anywhere
        for cut in [0, 1, 3, 10, good.len() - 1] {
            let e = PolicyNet::from_bytes(&good[..cut]).unwrap_err();
            assert!(
                matches!(e, WeightError::Truncated | WeightError::Malformed),
                "{cut}: {e:?}"
            );
        }
        assert_eq!(
            PolicyNet::from_bytes(&good[..good.len() - 1]).unwrap_err(),
            WeightError::Truncated
        );
        // trailing
        let mut t = good.clone();
        t.push(0);
        assert_eq!(
            PolicyNet::from_bytes(&t).unwrap_err(),
            WeightError::TrailingBytes(1)
        );
        // bad magic
        let mut m = good.clone();
        m[0] = b'X';
        assert_eq!(
            PolicyNet::from_bytes(&m).unwrap_err(),
            WeightError::BadMagic
        );
        // corrupt parameter byte: checksum
        let mut c = good.clone();
        let last = c.len() - 2;
        c[last] ^= 0x40;
        assert!(matches!(
            PolicyNet::from_bytes(&c).unwrap_err(),
            WeightError::Checksum { .. }
        ));
        let (h, p) = small();
        let mut out = [0u8; 4096];
        // wrong version
        let mut hv = h.clone();
        hv.version = crate::weights::FORMAT_VERSION + 1;
        let n = Blob {
            header: Header {
                checksum: crc32(&p),
                ..hv
            },
            pad: &[],
            params: &p,
        }
        .write(&mut out)
        .unwrap();
        assert_eq!(
            PolicyNet::from_bytes(&out[..n]).unwrap_err(),
            WeightError::UnsupportedVersion {
                found: crate::weights::FORMAT_VERSION + 1
            }
        );
        // wrong shape
        let mut hs = h.clone();
        hs.obs_dim = 5;
        assert_eq!(
            encode(&hs, &p, &mut out).unwrap_err(),
            WeightError::Shape("first layer width differs from obs_dim")
        );
        let mut hs = h.clone();
        hs.head = Head::Deterministic;
        assert!(matches!(
            encode(&hs, &p, &mut out).unwrap_err(),
            WeightError::Shape(_)
        ));
        let mut hs = h.clone();
        hs.pfam_mask = 0b100;
        assert!(matches!(
            encode(&hs, &p, &mut out).unwrap_err(),
            WeightError::Shape(_)
        ));
        // wrong parameter count
        assert_eq!(
            encode(&h, &p[..p.len() - 4], &mut out).unwrap_err(),
            WeightError::ParamLength {
                expected: p.len(),
                found: p.len() - 4
            }
        );
        // non-finite parameter, with a valid checksum
        let mut pn = p.clone();
        pn[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
        let n = encode(&h, &pn, &mut out).unwrap();
        assert_eq!(
            PolicyNet::from_bytes(&out[..n]).unwrap_err(),
            WeightError::NonFinite(2)
        );
        // too small an output buffer
        assert_eq!(
            encode(&h, &p, &mut out[..20]).unwrap_err(),
            WeightError::BufferTooSmall
        );
    }

    #[test]
    fn bad_observations_are_errors() {
        let b = blob();
        let net = PolicyNet::from_bytes(&b).unwrap();
        let mut s = Scratch::new();
        assert_eq!(
            net.act(&[0.0; 3], &mut s).unwrap_err(),
            KernelError::ObservationLength {
                expected: 4,
                got: 3
            }
        );
        assert_eq!(
            net.act(&[0.0, f32::NAN, 0.0, 0.0], &mut s).unwrap_err(),
            KernelError::NonFiniteObservation(1)
        );
        // huge but finite inputs overflow to inf inside: an error, not a NaN action
        let r = net.act(&[f32::MAX; 4], &mut s);
        assert!(r.is_err() || r.unwrap().iter().all(|u| u.is_finite()));
    }

    #[test]
    fn aligned_and_byte_paths_agree() {
        let b = blob();
        let (blob_parsed, _) = Blob::read(&b).unwrap();
        let offset = blob_parsed.params.as_ptr() as usize - b.as_ptr() as usize;
        assert_eq!(offset % 4, 0, "parameters at a multiple of 4");
        // the same bytes at an address one past a 4-aligned one
        let mut words = std::vec![0u32; b.len() / 4 + 2];
        let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        bytes[1..1 + b.len()].copy_from_slice(&b);
        let odd = PolicyNet::from_bytes(&bytes[1..1 + b.len()]).unwrap();
        let mut words2 = std::vec![0u32; b.len() / 4 + 1];
        let bytes2: &mut [u8] = bytemuck::cast_slice_mut(&mut words2);
        bytes2[..b.len()].copy_from_slice(&b);
        let even = PolicyNet::from_bytes(&bytes2[..b.len()]).unwrap();
        assert!(even.aligned() && !odd.aligned());
        let (mut s1, mut s2) = (Scratch::new(), Scratch::new());
        for k in 0..20 {
            let obs: [f32; 4] = core::array::from_fn(|i| ((k * 5 + i) as f32).sin() * 2.0);
            let a = even.forward(&obs, &mut s1).unwrap();
            let c = odd.forward(&obs, &mut s2).unwrap();
            assert_eq!(a, c);
        }
    }

    proptest! {
        #[test]
        fn never_panics_on_mutated_blob(i in 0usize..200, v in any::<u8>()) {
            let mut b = blob();
            let i = i % b.len();
            b[i] = v;
            if let Ok(net) = PolicyNet::from_bytes(&b) {
                let mut s = Scratch::new();
                let r = net.act(&[0.5; 4], &mut s);
                if let Ok(u) = r { prop_assert!(u.iter().all(|x| x.is_finite() && x.abs() <= 1.0)); }
            }
        }

        #[test]
        fn actions_bounded(obs in proptest::array::uniform4(-1e3f32..1e3)) {
            let b = blob();
            let net = PolicyNet::from_bytes(&b).unwrap();
            let u = net.act(&obs, &mut Scratch::new()).unwrap();
            prop_assert!(u.iter().all(|x| x.is_finite() && x.abs() <= 1.0));
        }
    }
}
