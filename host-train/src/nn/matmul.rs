//! Matrix products over `gemm`, behind a checked boundary.
//!
//! `gemm::gemm` takes raw pointers and strides. The three wrappers here take
//! row-major slices and their shapes, assert that every element the product
//! touches lies inside its slice, and only then call it: a shape mistake is a
//! panic here, never memory unsafety. This module is the crate's only
//! `unsafe` code.
#![allow(unsafe_code)]

use super::Real;

/// `dst (m x n) [+]= lhs (m x k) * rhs (k x n)` with explicit strides.
#[allow(clippy::too_many_arguments)]
fn raw<T: Real>(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [T],
    (dst_rs, dst_cs): (usize, usize),
    accumulate: bool,
    lhs: &[T],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[T],
    (rhs_rs, rhs_cs): (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(
        last(m, n, dst_rs, dst_cs) < dst.len(),
        "gemm: dst too small"
    );
    if k == 0 {
        if !accumulate {
            dst.iter_mut().for_each(|v| *v = T::zero());
        }
        return;
    }
    assert!(
        last(m, k, lhs_rs, lhs_cs) < lhs.len(),
        "gemm: lhs too small"
    );
    assert!(
        last(k, n, rhs_rs, rhs_cs) < rhs.len(),
        "gemm: rhs too small"
    );
    // Single-threaded: at these sizes (batch 256, width <= 256) gemm's own
    // threading measured slower here (62.8 against 111.9 SAC updates/s);
    // the trainer parallelises across the twin critics instead.
    let par = gemm::Parallelism::None;
    // SAFETY: the asserts above bound every index `gemm` reads or writes
    // (row i < m, col j < n, inner l < k at the given strides) inside the
    // slices; `dst` is borrowed mutably and so cannot alias `lhs` or `rhs`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            dst_cs as isize,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            T::one(),
            T::one(),
            false,
            false,
            false,
            par,
        );
    }
}

/// `c (m x n) [+]= a (m x k) * b^T`, `b` being `n x k`: a batch through a
/// layer, `y = x W^T`.
pub fn gemm_nt<T: Real>(
    m: usize,
    n: usize,
    k: usize,
    a: &[T],
    b: &[T],
    c: &mut [T],
    accumulate: bool,
) {
    raw(m, n, k, c, (n, 1), accumulate, a, (k, 1), b, (1, k));
}

/// `c (m x n) [+]= a (m x k) * b (k x n)`: the input gradient `dx = dy W`.
pub fn gemm_nn<T: Real>(
    m: usize,
    n: usize,
    k: usize,
    a: &[T],
    b: &[T],
    c: &mut [T],
    accumulate: bool,
) {
    raw(m, n, k, c, (n, 1), accumulate, a, (k, 1), b, (n, 1));
}

/// `c (m x n) = a (m x k) * b`, where `b` is `k x n` read with row stride
/// `b_rs >= n` (a column block of a wider matrix, e.g. `W[:, c0..]` passed
/// as `&w[c0..]`): the input gradient of selected columns only.
pub fn gemm_nn_cols<T: Real>(
    m: usize,
    n: usize,
    k: usize,
    a: &[T],
    b: &[T],
    b_rs: usize,
    c: &mut [T],
) {
    raw(m, n, k, c, (n, 1), false, a, (k, 1), b, (b_rs, 1));
}

/// `c (m x n) [+]= a^T * b`, `a` being `k x m` and `b` `k x n`: the weight
/// gradient `dW = dy^T x`.
pub fn gemm_tn<T: Real>(
    m: usize,
    n: usize,
    k: usize,
    a: &[T],
    b: &[T],
    c: &mut [T],
    accumulate: bool,
) {
    raw(m, n, k, c, (n, 1), accumulate, a, (1, m), b, (n, 1));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(
        m: usize,
        n: usize,
        k: usize,
        a: impl Fn(usize, usize) -> f64,
        b: impl Fn(usize, usize) -> f64,
    ) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|l| a(i, l) * b(l, j)).sum();
            }
        }
        c
    }

    #[test]
    fn three_layouts_match_naive() {
        let (m, n, k) = (7, 5, 3);
        let a: Vec<f64> = (0..m * k).map(|i| (i as f64 * 0.37).sin()).collect();
        let bt: Vec<f64> = (0..n * k).map(|i| (i as f64 * 0.11).cos()).collect();
        let mut c = vec![0.0; m * n];
        gemm_nt(m, n, k, &a, &bt, &mut c, false);
        let want = naive(m, n, k, |i, l| a[i * k + l], |l, j| bt[j * k + l]);
        assert!(c.iter().zip(&want).all(|(x, y)| (x - y).abs() < 1e-12));

        let b: Vec<f64> = (0..k * n).map(|i| (i as f64 * 0.23).cos()).collect();
        gemm_nn(m, n, k, &a, &b, &mut c, false);
        let want = naive(m, n, k, |i, l| a[i * k + l], |l, j| b[l * n + j]);
        assert!(c.iter().zip(&want).all(|(x, y)| (x - y).abs() < 1e-12));

        // a^T: a is k x m
        let at: Vec<f64> = (0..k * m).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut c2 = vec![1.0; m * n];
        gemm_tn(m, n, k, &at, &b, &mut c2, true);
        let want = naive(m, n, k, |i, l| at[l * m + i], |l, j| b[l * n + j]);
        assert!(c2
            .iter()
            .zip(&want)
            .all(|(x, y)| (x - (y + 1.0)).abs() < 1e-12));
    }

    #[test]
    #[should_panic(expected = "gemm: lhs too small")]
    fn shape_mistakes_panic_not_corrupt() {
        let mut c = vec![0.0f32; 4];
        gemm_nt(2, 2, 3, &[0.0; 5], &[0.0; 6], &mut c, false);
    }
}
