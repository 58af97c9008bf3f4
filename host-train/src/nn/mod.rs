//! Hand-written neural-network layers for the trainers: forward and backward
//! passes over the `gemm` crate, and Adam.
//!
//! Everything is generic over [`Real`] (`f32` for training, `f64` for the
//! finite-difference gradient checks, where `f32` differences would drown in
//! rounding). Batches are row-major `batch x features` slices.
//!
//! - [`matmul`]: the only `unsafe` in the crate, a checked wrapper of
//!   `gemm::gemm`.
//! - [`layers`]: [`layers::Linear`], ReLU and SimAM (PFAM), each with its
//!   backward pass.
//! - [`mlp`]: a stack of them with the cache its backward pass needs.
//! - [`gaussian`]: the tanh-squashed Gaussian policy head.
//! - [`adam`]: Adam (Kingma and Ba 2015).

pub mod adam;
pub mod gaussian;
pub mod layers;
pub mod matmul;
pub mod mlp;

/// A float type the layers compute in.
pub trait Real:
    num_traits::Float
    + Copy
    + Default
    + Send
    + Sync
    + std::fmt::Debug
    + std::iter::Sum
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::ops::MulAssign
    + 'static
{
    /// From an `f64` constant.
    fn c(x: f64) -> Self;
    /// To `f64`.
    fn f64(self) -> f64;
}

impl Real for f32 {
    fn c(x: f64) -> Self {
        x as f32
    }
    fn f64(self) -> f64 {
        self as f64
    }
}

impl Real for f64 {
    fn c(x: f64) -> Self {
        x
    }
    fn f64(self) -> f64 {
        self
    }
}

#[cfg(test)]
pub(crate) mod check {
    //! Central finite differences for the gradient checks.

    /// Relative error `|a - b| / max(|a|, |b|, floor)`.
    pub fn rel(a: f64, b: f64, floor: f64) -> f64 {
        (a - b).abs() / a.abs().max(b.abs()).max(floor)
    }

    /// `(f(x + h) - f(x - h)) / 2h` for coordinate `i` of `x`.
    pub fn central(x: &mut [f64], i: usize, h: f64, mut f: impl FnMut(&[f64]) -> f64) -> f64 {
        let x0 = x[i];
        x[i] = x0 + h;
        let fp = f(x);
        x[i] = x0 - h;
        let fm = f(x);
        x[i] = x0;
        (fp - fm) / (2.0 * h)
    }
}
