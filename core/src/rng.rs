//! Random draws for the model, over any [`rand_core::RngCore`].
//!
//! The environment uses [`Rng`] (xoshiro128++: 32-bit native, so it is as fast
//! on a Cortex-M4 as on the host). Every draw is built from `next_u32` with
//! `f32` arithmetic through `libm`, so one seed gives a bit-identical episode
//! on every target.

use rand_core::{RngCore, SeedableRng};

/// The environment's generator.
pub type Rng = rand_xoshiro::Xoshiro128PlusPlus;

/// A generator seeded from a `u64` (SplitMix64 expansion, as
/// [`SeedableRng::seed_from_u64`] defines it).
pub fn seeded(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

/// Uniform on `[0, 1)` with 24 random bits (every value exactly representable).
#[inline]
pub fn uniform<R: RngCore>(rng: &mut R) -> f32 {
    (rng.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Uniform on `(0, 1]`: safe to take the logarithm of.
#[inline]
pub fn uniform_open0<R: RngCore>(rng: &mut R) -> f32 {
    1.0 - uniform(rng)
}

/// Bernoulli trial with success probability `p`.
#[inline]
pub fn bernoulli<R: RngCore>(rng: &mut R, p: f32) -> bool {
    uniform(rng) < p
}

/// Standard normal by the Box-Muller transform (one of the pair is used, so a
/// draw always costs two `u32`s and the stream stays easy to reason about).
#[inline]
pub fn standard_normal<R: RngCore>(rng: &mut R) -> f32 {
    let u1 = uniform_open0(rng);
    let u2 = uniform(rng);
    libm::sqrtf(-2.0 * libm::logf(u1)) * libm::cosf(2.0 * core::f32::consts::PI * u2)
}

/// Exponential with mean 1 by inversion: `-ln(U)`, `U` on `(0, 1]`. This is
/// the power `|h~|^2` of a unit-power Rayleigh fade.
#[inline]
pub fn exponential1<R: RngCore>(rng: &mut R) -> f32 {
    -libm::logf(uniform_open0(rng))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moments(mut f: impl FnMut() -> f32, n: usize) -> (f64, f64) {
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let x = f() as f64;
            s += x;
            s2 += x * x;
        }
        let m = s / n as f64;
        (m, s2 / n as f64 - m * m)
    }

    #[test]
    fn uniform_range_and_moments() {
        let mut r = seeded(1);
        for _ in 0..10_000 {
            let u = uniform(&mut r);
            assert!((0.0..1.0).contains(&u));
            let v = uniform_open0(&mut r);
            assert!(v > 0.0 && v <= 1.0);
        }
        let (m, v) = moments(|| uniform(&mut r), 200_000);
        assert!((m - 0.5).abs() < 0.005 && (v - 1.0 / 12.0).abs() < 0.002);
    }

    #[test]
    fn normal_and_exponential_moments() {
        let mut r = seeded(2);
        let (m, v) = moments(|| standard_normal(&mut r), 200_000);
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.02, "{m} {v}");
        let (m, v) = moments(|| exponential1(&mut r), 200_000);
        assert!((m - 1.0).abs() < 0.01 && (v - 1.0).abs() < 0.03, "{m} {v}");
    }

    #[test]
    fn bernoulli_frequency() {
        let mut r = seeded(3);
        let hits = (0..100_000).filter(|_| bernoulli(&mut r, 0.1)).count();
        assert!((9_500..10_500).contains(&hits), "{hits}");
    }

    #[test]
    fn same_seed_same_stream() {
        let (mut a, mut b) = (seeded(7), seeded(7));
        for _ in 0..100 {
            assert_eq!(a.next_u32(), b.next_u32());
        }
    }
}
