//! Layers and their backward passes, on row-major batches.
//!
//! Parameters live in the caller's flat slices, laid out as the kernel's
//! weight format lays them (`W` as `n_out` rows of `n_in`, then `b`), so a
//! network's parameter vector is exported without reshuffling.

use super::matmul::{gemm_nn, gemm_nt, gemm_tn};
use super::Real;

/// Linear forward: `y (B x n_out) = x (B x n_in) W^T + b`.
pub fn linear_forward<T: Real>(
    x: &[T],
    w: &[T],
    b: &[T],
    batch: usize,
    n_in: usize,
    n_out: usize,
    y: &mut [T],
) {
    for row in y[..batch * n_out].chunks_exact_mut(n_out) {
        row.copy_from_slice(b);
    }
    gemm_nt(batch, n_out, n_in, x, w, y, true);
}

/// Linear backward. Given `dy = dL/dy`, writes `dL/dW` and `dL/db` into
/// `grad = Some((gw, gb))` (overwriting) and `dL/dx = dy W` into `dx`.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward<T: Real>(
    x: &[T],
    dy: &[T],
    w: &[T],
    batch: usize,
    n_in: usize,
    n_out: usize,
    grad: Option<(&mut [T], &mut [T])>,
    dx: Option<&mut [T]>,
) {
    if let Some((gw, gb)) = grad {
        // dW (n_out x n_in) = dy^T (n_out x B) x (B x n_in)
        gemm_tn(n_out, n_in, batch, dy, x, gw, false);
        gb.iter_mut().for_each(|g| *g = T::zero());
        for row in dy[..batch * n_out].chunks_exact(n_out) {
            for (g, &d) in gb.iter_mut().zip(row) {
                *g += d;
            }
        }
    }
    if let Some(dx) = dx {
        gemm_nn(batch, n_in, n_out, dy, w, dx, false);
    }
}

/// ReLU in place.
pub fn relu<T: Real>(x: &mut [T]) {
    for v in x {
        *v = v.max(T::zero());
    }
}

/// ReLU backward in place: zero `dy` where the ReLU output `out` is 0
/// (`out > 0` exactly where the pre-activation was `> 0`). A select, not a
/// branch, so it vectorises.
pub fn relu_backward<T: Real>(out: &[T], dy: &mut [T]) {
    for (d, &o) in dy.iter_mut().zip(out) {
        *d = if o > T::zero() { *d } else { T::zero() };
    }
}

#[inline]
fn sigmoid<T: Real>(x: T) -> T {
    T::one() / (T::one() + (-x).exp())
}

/// SimAM forward, row by row (`m` units a row): `y = x sigmoid(e_inv)` with
/// `e_inv = (x - mu)^2 / (4 (var + lambda)) + 0.5`, `var` over `m - 1`
/// (`docs/model.md`; Yang et al. 2021). The sigmoids go to `sig` for the
/// backward pass.
pub fn simam_forward<T: Real>(x: &[T], m: usize, lambda: T, y: &mut [T], sig: &mut [T]) {
    let mf = T::c(m as f64);
    for ((xr, yr), sr) in x
        .chunks_exact(m)
        .zip(y.chunks_exact_mut(m))
        .zip(sig.chunks_exact_mut(m))
    {
        let mu = xr.iter().copied().sum::<T>() / mf;
        let var = xr.iter().map(|&v| (v - mu) * (v - mu)).sum::<T>() / (mf - T::one());
        let k = T::one() / (T::c(4.0) * (var + lambda));
        for ((o, s), &v) in yr.iter_mut().zip(sr.iter_mut()).zip(xr) {
            let d = v - mu;
            *s = sigmoid(d * d * k + T::c(0.5));
            *o = v * *s;
        }
    }
}

/// SimAM backward in place: `g` holds `dL/dy` and becomes `dL/dx`.
///
/// With `d = x - mu`, `k = 1 / (4 (var + lambda))`, `s = sigmoid(d^2 k + 1/2)`
/// and `q = g x s (1 - s)`:
/// `dL/dx_j = g_j s_j + 2 k q_j d_j - (2 k / m) sum_i q_i d_i
///           - 8 k^2 / (m - 1) (sum_i q_i d_i^2) d_j`
/// (the mean's own term vanishes because `sum_i d_i = 0`).
pub fn simam_backward<T: Real>(x: &[T], sig: &[T], m: usize, lambda: T, g: &mut [T]) {
    let mf = T::c(m as f64);
    let two = T::c(2.0);
    for ((xr, sr), gr) in x
        .chunks_exact(m)
        .zip(sig.chunks_exact(m))
        .zip(g.chunks_exact_mut(m))
    {
        let mu = xr.iter().copied().sum::<T>() / mf;
        let var = xr.iter().map(|&v| (v - mu) * (v - mu)).sum::<T>() / (mf - T::one());
        let k = T::one() / (T::c(4.0) * (var + lambda));
        let (mut a, mut bq) = (T::zero(), T::zero());
        for ((&v, &s), &gi) in xr.iter().zip(sr).zip(gr.iter()) {
            let d = v - mu;
            let q = gi * v * s * (T::one() - s);
            a += q * d;
            bq += q * d * d;
        }
        let c_mean = two * k / mf * a;
        let c_var = T::c(8.0) * k * k / (mf - T::one()) * bq;
        for ((&v, &s), gi) in xr.iter().zip(sr).zip(gr.iter_mut()) {
            let d = v - mu;
            let q = *gi * v * s * (T::one() - s);
            *gi = *gi * s + two * k * q * d - c_mean - c_var * d;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::check::{central, rel};

    /// Loss `L = sum_i c_i y_i` with fixed pseudo-random `c`, so `dL/dy = c`.
    fn coeffs(n: usize) -> Vec<f64> {
        (0..n).map(|i| ((i * 7 + 3) as f64).sin()).collect()
    }

    #[test]
    fn linear_gradients() {
        let (b, ni, no) = (3, 4, 5);
        let mut x: Vec<f64> = (0..b * ni).map(|i| (i as f64 * 0.3).cos()).collect();
        let mut p: Vec<f64> = (0..(ni + 1) * no)
            .map(|i| (i as f64 * 0.7).sin() * 0.5)
            .collect();
        let c = coeffs(b * no);
        let loss = |x: &[f64], p: &[f64]| {
            let mut y = vec![0.0; b * no];
            linear_forward(x, &p[..ni * no], &p[ni * no..], b, ni, no, &mut y);
            y.iter().zip(&c).map(|(y, c)| y * c).sum::<f64>()
        };
        let (mut gw, mut gb, mut dx) = (vec![0.0; ni * no], vec![0.0; no], vec![0.0; b * ni]);
        linear_backward(
            &x,
            &c,
            &p[..ni * no],
            b,
            ni,
            no,
            Some((&mut gw, &mut gb)),
            Some(&mut dx),
        );
        let g: Vec<f64> = gw.iter().chain(&gb).copied().collect();
        for i in 0..p.len() {
            let xs = x.clone();
            let fd = central(&mut p, i, 1e-6, |p| loss(&xs, p));
            assert!(rel(fd, g[i], 1e-6) < 1e-7, "param {i}: {fd} vs {}", g[i]);
        }
        for i in 0..x.len() {
            let ps = p.clone();
            let fd = central(&mut x, i, 1e-6, |x| loss(x, &ps));
            assert!(rel(fd, dx[i], 1e-6) < 1e-7, "x {i}");
        }
    }

    #[test]
    fn simam_gradients() {
        let (b, m) = (3, 6);
        let mut x: Vec<f64> = (0..b * m).map(|i| 1.0 + (i as f64 * 1.3).sin()).collect();
        let c = coeffs(b * m);
        let loss = |x: &[f64]| {
            let (mut y, mut s) = (vec![0.0; b * m], vec![0.0; b * m]);
            simam_forward(x, m, 1e-4, &mut y, &mut s);
            y.iter().zip(&c).map(|(y, c)| y * c).sum::<f64>()
        };
        let mut g = c.clone();
        let (mut y, mut sig) = (vec![0.0; b * m], vec![0.0; b * m]);
        simam_forward(&x, m, 1e-4, &mut y, &mut sig);
        simam_backward(&x, &sig, m, 1e-4, &mut g);
        for i in 0..x.len() {
            let fd = central(&mut x, i, 1e-6, loss);
            assert!(rel(fd, g[i], 1e-6) < 1e-6, "x {i}: {fd} vs {}", g[i]);
        }
    }

    #[test]
    fn simam_matches_kernel() {
        let x: Vec<f32> = (0..16).map(|i| (i as f32 * 0.9).sin().abs()).collect();
        let (mut y, mut sig) = (vec![0.0f32; 16], vec![0.0f32; 16]);
        simam_forward(&x, 16, 1e-4, &mut y, &mut sig);
        let mut k = x.clone();
        aerocharge_core::ops::simam(&mut k, 1e-4);
        for (a, b) in y.iter().zip(&k) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn relu_gradient_away_from_kink() {
        let mut out = [-1.0, 0.5, 2.0, -0.1];
        relu(&mut out);
        let mut dy = [1.0, 2.0, 3.0, 4.0];
        relu_backward(&out, &mut dy);
        assert_eq!(dy, [0.0, 2.0, 3.0, 0.0]);
    }
}
