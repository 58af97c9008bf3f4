//! What the float and the int8 kernels share: the observation check, the
//! hidden activation (ReLU, then SimAM where PFAM is placed), the output
//! check and the `tanh` head, and the kernels' error.
//!
//! SimAM (Yang et al. 2021) over a layer's `M` units (`docs/model.md`,
//! "Learning defaults"): `mu` and `var = sum (x - mu)^2 / (M - 1)`,
//! `e_inv = (x - mu)^2 / (4 (var + lambda)) + 0.5`, `x <- x sigmoid(e_inv)`.

use crate::ACTION_DIM;

/// The transcendental functions of the kernels: SimAM's sigmoid needs
/// `exp`, the head `tanh`.
pub trait KernelMath {
    /// `e^x`.
    fn exp(x: f32) -> f32;
    /// `e^x` for `|x| <= 87` only (SimAM's arguments when its inputs are
    /// finite, see [`simam_with`]): an implementation may skip its range
    /// checks here, and give any value outside. [`KernelMath::exp`] unless
    /// overridden.
    #[inline]
    fn exp_within_87(x: f32) -> f32 {
        Self::exp(x)
    }
    /// `tanh(x)`.
    fn tanh(x: f32) -> f32;
}

/// libm's `expf` and `tanhf` (within about an ulp): the reference, and
/// what the host trainer's own forward pass matches.
#[derive(Clone, Copy, Debug)]
pub struct Libm;

impl KernelMath for Libm {
    #[inline]
    fn exp(x: f32) -> f32 {
        libm::expf(x)
    }
    #[inline]
    fn tanh(x: f32) -> f32 {
        libm::tanhf(x)
    }
}

/// micromath's `exp` (`2^(x log2 e)`: the integer part into the exponent
/// bits, the fraction by a 4-term series; about 1e-3 relative error), and
/// `tanh(x) = (e^{2x} - 1) / (e^{2x} + 1)` from it, with `|x|` capped at 9
/// where `tanh` is 1 in `f32`.
#[derive(Clone, Copy, Debug)]
pub struct Fast;

impl KernelMath for Fast {
    #[inline]
    fn exp(x: f32) -> f32 {
        micromath::F32Ext::exp(x)
    }
    #[inline]
    fn tanh(x: f32) -> f32 {
        let e = Self::exp(2.0 * x.clamp(-9.0, 9.0));
        (e - 1.0) / (e + 1.0)
    }
}

/// An `exp` written out for the Cortex-M4F (`tanh` is libm's): the range
/// reduction and polynomial of every `expf`, without libm's branches, its
/// `scalbnf` call and its division.
///
/// `e^x = 2^k e^r` with `k = round_half_even(x log2 e)` (the `1.5 * 2^23`
/// sum, as the int8 quantizer rounds) and `r = x - k ln2` in two steps
/// (Cody and Waite: `ln2_hi` has 15 significant bits, so `k ln2_hi` is
/// exact for `|k| < 2^9`), `|r| <= ln2 / 2`; `e^r` by Taylor's degree-7
/// polynomial in Horner form, `1 + (r + r^2 (1/2! + r (1/3! + ...)))`, the
/// small terms first so that the 1 rounds once; its truncation error
/// `|r|^8 / 8!` is below `6e-9` relative; `2^k` added to the result's
/// exponent bits. Within 1 ulp of the exact value on `[-87, 88.7]` (0.98
/// at most on a `2^-12` grid, `exp_is_within_an_ulp`); below `-87` it
/// returns 0 (the exact value is under `1.7e-38`, about the smallest
/// normal `f32`), above `88.7` infinity, and NaN stays NaN. About 20-25
/// instructions inlined, against about 60 for libm's `expf` on this path.
#[derive(Clone, Copy, Debug)]
pub struct Horner;

impl Horner {
    /// `e^x`, see the type's docs.
    #[inline]
    pub fn exp(x: f32) -> f32 {
        // one integer compare for the common case |x| <= 87 (the bits of
        // |x| order as its value; NaN's are above every finite one's)
        if x.to_bits() & 0x7FFF_FFFF > 0x42AE_0000 {
            if x.is_nan() {
                return x;
            }
            if x < -87.0 {
                return 0.0;
            }
            if x > 88.7 {
                return f32::INFINITY;
            }
        }
        Horner::exp_within_87(x)
    }

    /// [`Horner::exp`] without its range checks, for `|x| <= 87` (exact up
    /// to 88.7 too); elsewhere some value, never a panic.
    #[inline]
    pub fn exp_within_87(x: f32) -> f32 {
        const LOG2E: f32 = core::f32::consts::LOG2_E;
        // ln 2 in two parts: 0.693145751953125 and 1.4286068e-6
        const LN2_HI: f32 = f32::from_bits(0x3F31_7200);
        const LN2_LO: f32 = f32::from_bits(0x35BF_BE8E);
        // 1.5 * 2^23
        const MAGIC: f32 = 12_582_912.0;
        // 1/n! for n = 2..=7
        const C: [f32; 6] = [
            0.5,
            1.0 / 6.0,
            1.0 / 24.0,
            1.0 / 120.0,
            1.0 / 720.0,
            1.0 / 5040.0,
        ];
        let t = x * LOG2E + MAGIC;
        let k = t - MAGIC; // exact: an integer in [-126, 128]
        let ki = (t.to_bits() as i32).wrapping_sub(0x4B40_0000);
        let r = (x - k * LN2_HI) - k * LN2_LO;
        // the small terms summed before the 1, which rounds once
        let tail = r * r * (C[0] + r * (C[1] + r * (C[2] + r * (C[3] + r * (C[4] + r * C[5])))));
        let p = 1.0 + (r + tail);
        // p in [0.70, 1.42]: 2^k p stays normal for k in [-126, 128] here
        f32::from_bits((p.to_bits() as i32).wrapping_add(ki.wrapping_shl(23)) as u32)
    }
}

impl KernelMath for Horner {
    #[inline]
    fn exp(x: f32) -> f32 {
        Horner::exp(x)
    }
    #[inline]
    fn exp_within_87(x: f32) -> f32 {
        Horner::exp_within_87(x)
    }
    #[inline]
    fn tanh(x: f32) -> f32 {
        libm::tanhf(x)
    }
}

/// What the kernels use: [`Fast`] with the `fast-math` feature, else
/// [`Horner`].
#[cfg(feature = "fast-math")]
pub type Math = Fast;
/// What the kernels use: [`Fast`] with the `fast-math` feature, else
/// [`Horner`] (core's own `exp`, under an ulp, and libm's `tanh`).
#[cfg(not(feature = "fast-math"))]
pub type Math = Horner;

/// The action a caller should fly when the kernel refuses an observation:
/// hold position (`u_1 = u_2 = 0`) at the lowest transmit power.
pub const SAFE_ACTION: [f32; ACTION_DIM] = [0.0, 0.0, -1.0];

/// Why the kernel refused to act.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum KernelError {
    /// The observation has the wrong length.
    #[error("observation has {got} values, the policy takes {expected}")]
    ObservationLength {
        /// The policy's `obs_dim`.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// An observation value is NaN or infinite.
    #[error("observation value {0} is not finite")]
    NonFiniteObservation(usize),
    /// The network produced a non-finite value (extreme inputs).
    #[error("the network produced a non-finite output")]
    NonFiniteOutput,
}

/// Refuses an observation of the wrong length or with a non-finite value.
pub(crate) fn check_observation(obs: &[f32], n_in: usize) -> Result<(), KernelError> {
    if obs.len() != n_in {
        return Err(KernelError::ObservationLength {
            expected: n_in,
            got: obs.len(),
        });
    }
    match obs.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(KernelError::NonFiniteObservation(i)),
        None => Ok(()),
    }
}

/// What follows each hidden layer: ReLU, then SimAM where PFAM is placed.
#[inline]
pub(crate) fn hidden_activation<M: KernelMath>(y: &mut [f32], pfam: bool, lambda: f32) {
    // a compare, not f32::max, which is a call to libm's fmaxf per value on
    // the Cortex-M4F; NaN and -0.0 become 0.0
    for v in y.iter_mut() {
        *v = if *v > 0.0 { *v } else { 0.0 };
    }
    if pfam {
        simam_with::<M>(y, lambda);
    }
}

/// The last layer's outputs, refused if any is not finite.
pub(crate) fn checked_output(out: &[f32]) -> Result<&[f32], KernelError> {
    if out.iter().any(|v| !v.is_finite()) {
        return Err(KernelError::NonFiniteOutput);
    }
    Ok(out)
}

/// The action head: `tanh` of the first [`ACTION_DIM`] outputs.
pub(crate) fn squash<M: KernelMath>(y: &[f32]) -> [f32; ACTION_DIM] {
    let mut u = [0.0f32; ACTION_DIM];
    for (u, &m) in u.iter_mut().zip(y) {
        *u = M::tanh(m);
    }
    u
}

/// SimAM in place over `x` (`x.len() >= 2`), `docs/model.md`'s formula,
/// with libm's `exp`.
#[inline]
pub fn simam(x: &mut [f32], lambda: f32) {
    simam_with::<Libm>(x, lambda)
}

/// [`simam`] with the `exp` of `M`.
///
/// Every `e_inv` is at most `(M - 1) / 4 + 1/2` when `mu`, `var` and the
/// scale `inv` are finite and `lambda >= 0`: each `(x - mu)^2` is at most
/// their sum, `(M - 1) var`. For `M <= 256` units that is 64.25, inside
/// [`KernelMath::exp_within_87`]'s range, so then the loop skips `exp`'s
/// range checks; any other input takes the checked `exp` (and gives the
/// NaNs it should).
#[inline]
pub fn simam_with<M: KernelMath>(x: &mut [f32], lambda: f32) {
    let m = x.len() as f32;
    let mu = x.iter().sum::<f32>() / m;
    let var = x.iter().map(|v| (v - mu) * (v - mu)).sum::<f32>() / (m - 1.0);
    let inv = 1.0 / (4.0 * (var + lambda));
    let bounded = mu.is_finite()
        && var.is_finite()
        && inv.is_finite()
        && inv >= 0.0
        && lambda >= 0.0
        && x.len() <= 256;
    if bounded {
        simam_gates(x, mu, inv, M::exp_within_87);
    } else {
        simam_gates(x, mu, inv, M::exp);
    }
}

/// SimAM's last pass, `x sigmoid(e_inv)` as one division,
/// `x / (1 + e^-e_inv)`, with the `exp` given (a function item: one loop
/// per `exp`, each inlined).
#[inline]
fn simam_gates(x: &mut [f32], mu: f32, inv: f32, exp: impl Fn(f32) -> f32) {
    for v in x.iter_mut() {
        let d = *v - mu;
        *v /= 1.0 + exp(-(d * d * inv + 0.5));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simam_by_hand() {
        // x = [0, 1, 2, 3]: mu = 1.5, var = 5/3; lambda = 0
        // e_inv(0) = 2.25 / (20/3) + 0.5 = 0.8375, sigmoid = 0.69792
        let mut x = [0.0f32, 1.0, 2.0, 3.0];
        simam(&mut x, 0.0);
        assert_eq!(x[0], 0.0);
        // x = 1: e_inv = 0.25 / 6.6667 + 0.5 = 0.5375, sigmoid = 0.63123
        assert!((x[1] - 0.631_23).abs() < 1e-5, "{}", x[1]);
        // x = 3: e_inv = 0.8375, 3 * 0.69792 = 2.09376
        assert!((x[3] - 2.093_76).abs() < 1e-4, "{}", x[3]);
    }

    /// SimAM with the checked `exp` on every unit: the reference.
    fn simam_checked(x: &mut [f32], lambda: f32) {
        let m = x.len() as f32;
        let mu = x.iter().sum::<f32>() / m;
        let var = x.iter().map(|v| (v - mu) * (v - mu)).sum::<f32>() / (m - 1.0);
        let inv = 1.0 / (4.0 * (var + lambda));
        for v in x.iter_mut() {
            let d = *v - mu;
            *v /= 1.0 + Horner::exp(-(d * d * inv + 0.5));
        }
    }

    #[test]
    fn simam_skips_exp_checks_only_where_its_bound_holds() {
        // one outlier among 256 zeros: the largest e_inv there can be,
        // (M - 1) / 4 + 1/2 = 64.25 (with lambda 0), inside exp's range
        let mut x = [0.0f32; 256];
        x[17] = 1000.0;
        let d = 1000.0 - 1000.0 / 256.0;
        let var = (d * d + 255.0 * (1000.0f32 / 256.0).powi(2)) / 255.0;
        let e_max = d * d / (4.0 * var) + 0.5;
        assert!(e_max <= 64.25 + 1e-3 && e_max > 64.0, "{e_max}");
        // the unchecked exp is the checked one on all of that range
        for k in 0..=6425 {
            let e = k as f32 / 100.0;
            assert_eq!(
                Horner::exp_within_87(-e).to_bits(),
                Horner::exp(-e).to_bits()
            );
        }
        let mut want = x;
        simam_checked(&mut want, 0.0);
        simam_with::<Horner>(&mut x, 0.0);
        assert_eq!(x.map(f32::to_bits), want.map(f32::to_bits));
        // ordinary values and two units, lambda > 0
        let mut y: [f32; 256] = core::array::from_fn(|j| ((j * 73 % 101) as f32).sqrt());
        let mut want = y;
        simam_checked(&mut want, 1e-4);
        simam_with::<Horner>(&mut y, 1e-4);
        assert_eq!(y.map(f32::to_bits), want.map(f32::to_bits));
        let (mut two, mut want) = ([0.0f32, 3.0], [0.0f32, 3.0]);
        simam_checked(&mut want, 0.0);
        simam_with::<Horner>(&mut two, 0.0);
        assert_eq!(two, want);
        // outside the bound the checked exp runs: an infinity gives NaN as
        // it should, a constant layer with lambda 0 (inv infinite) too,
        // and a negative lambda is never trusted
        let mut z = [1.0f32, f32::INFINITY, 2.0];
        simam_with::<Horner>(&mut z, 0.0);
        assert!(z.iter().all(|v| v.is_nan()));
        let mut c = [2.0f32; 4];
        simam_with::<Horner>(&mut c, 0.0);
        assert!(c.iter().all(|v| v.is_nan()));
        let (mut n, mut want) = ([0.0f32, 1.0, 5.0], [0.0f32, 1.0, 5.0]);
        simam_checked(&mut want, -3.0);
        simam_with::<Horner>(&mut n, -3.0);
        assert_eq!(n.map(f32::to_bits), want.map(f32::to_bits));
    }

    #[test]
    fn exp_is_within_an_ulp() {
        // every 2^-12 on [-87, 88.7], and around the ends and the ties of k
        let ulps = |x: f32| {
            let got = Horner::exp(x);
            let want = (x as f64).exp();
            let ulp = f64::from(f32::from_bits((want as f32).to_bits() + 1) - want as f32);
            (f64::from(got) - want).abs() / ulp
        };
        let mut worst = (0.0f64, 0.0f32);
        let mut k = -87 * 4096;
        while k <= (88.7f32 * 4096.0) as i32 {
            let x = k as f32 / 4096.0;
            let e = ulps(x);
            if e > worst.0 {
                worst = (e, x);
            }
            k += 1;
        }
        for j in -200..=200 {
            for x in [
                (j as f32 + 0.5) * core::f32::consts::LN_2,
                f32::from_bits(((j as f32 + 0.5) * core::f32::consts::LN_2).to_bits() + 1),
            ] {
                if (-87.0..=88.7).contains(&x) && ulps(x) > worst.0 {
                    worst = (ulps(x), x);
                }
            }
        }
        assert!(worst.0 < 1.0, "{} ulp at {}", worst.0, worst.1); // 0.98 measured
        assert_eq!(Horner::exp(0.0), 1.0);
        assert_eq!((Horner::exp(-87.5), Horner::exp(-1e30)), (0.0, 0.0));
        assert_eq!(Horner::exp(89.0), f32::INFINITY);
        assert!(Horner::exp(f32::NAN).is_nan());
        assert!(Horner::exp(-87.0) > 0.0 && Horner::exp(88.7).is_finite());
    }

    #[test]
    fn fast_math_tracks_libm() {
        let (mut worst_exp, mut worst_tanh) = (0.0f32, 0.0f32);
        for k in -2000..=2000 {
            let x = k as f32 * 0.005; // [-10, 10]
            let (a, b) = (Libm::exp(x), Fast::exp(x));
            worst_exp = worst_exp.max(((a - b) / a).abs());
            worst_tanh = worst_tanh.max((Libm::tanh(x) - Fast::tanh(x)).abs());
        }
        assert!(worst_exp < 3e-3, "exp relative error {worst_exp}"); // 2.4e-3 measured
        assert!(worst_tanh < 2e-3, "tanh error {worst_tanh}");
        // the head saturates exactly, never NaN
        for x in [-1e30f32, -50.0, 50.0, 1e30] {
            assert_eq!(Fast::tanh(x).abs(), 1.0, "{x}");
        }
        assert_eq!(Fast::tanh(0.0), 0.0);
    }

    #[test]
    fn checks_and_head_by_hand() {
        assert_eq!(
            check_observation(&[0.0; 3], 4),
            Err(KernelError::ObservationLength {
                expected: 4,
                got: 3
            })
        );
        assert_eq!(
            check_observation(&[0.0, f32::INFINITY], 2),
            Err(KernelError::NonFiniteObservation(1))
        );
        assert_eq!(check_observation(&[1.0, -1.0], 2), Ok(()));
        assert_eq!(
            checked_output(&[1.0, f32::NAN]),
            Err(KernelError::NonFiniteOutput)
        );
        // tanh of the first three outputs only (a Gaussian head's means)
        let u = squash::<Libm>(&[0.0, 0.5, -40.0, 9.0, 9.0, 9.0]);
        assert_eq!(u[0], 0.0);
        assert!((u[1] - 0.462_117_16).abs() < 1e-7);
        assert_eq!(u[2], -1.0);
        // ReLU without SimAM
        let mut y = [-1.0f32, 0.0, 2.5];
        hidden_activation::<Libm>(&mut y, false, 1e-4);
        assert_eq!(y, [0.0, 0.0, 2.5]);
    }
}
