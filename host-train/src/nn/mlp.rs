//! A multilayer perceptron: Linear, ReLU and optional SimAM after each hidden
//! layer, then a linear output; one flat parameter vector in the kernel's
//! weight layout.

use aerocharge_core::rng::{self, Rng};
use serde::{Deserialize, Serialize};

use super::layers::{
    linear_backward, linear_forward, relu, relu_backward, simam_backward, simam_forward,
};
use super::matmul::gemm_nn_cols;
use super::Real;

/// The network: layer sizes, where SimAM sits, and the parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp<T> {
    /// `[n_in, h_1, ..., n_out]`.
    pub sizes: Vec<usize>,
    /// SimAM after hidden layer `h` (one flag per hidden layer).
    pub pfam: Vec<bool>,
    /// SimAM's `lambda`.
    pub lambda: f64,
    /// All parameters: for each layer `W` (`n_out` rows of `n_in`), then `b`.
    pub params: Vec<T>,
}

/// What a forward pass keeps for its backward pass; reused across calls, so
/// a training step allocates nothing once the batch size is steady.
#[derive(Clone, Debug, Default)]
pub struct MlpCache<T> {
    batch: usize,
    x: Vec<T>,
    /// Per hidden layer: ReLU output (the SimAM input), where SimAM is on.
    relu: Vec<Vec<T>>,
    /// Per hidden layer: SimAM's sigmoids, where SimAM is on.
    sig: Vec<Vec<T>>,
    /// Per hidden layer: the next layer's input.
    act: Vec<Vec<T>>,
    out: Vec<T>,
    da: Vec<T>,
    db: Vec<T>,
}

impl<T: Real> MlpCache<T> {
    /// The last forward pass's output.
    pub fn out(&self) -> &[T] {
        &self.out
    }
}

fn fit<T: Real>(v: &mut Vec<T>, n: usize) {
    if v.len() != n {
        v.resize(n, T::zero());
    }
}

impl<T: Real> Mlp<T> {
    /// A network with PyTorch's default initialisation: every weight and bias
    /// of a layer uniform in `+-1 / sqrt(n_in)`.
    pub fn new(sizes: &[usize], pfam: &[bool], lambda: f64, rng: &mut Rng) -> Self {
        assert!(sizes.len() >= 2 && pfam.len() == sizes.len() - 2);
        let mut params = Vec::new();
        for w in sizes.windows(2) {
            let bound = 1.0 / (w[0] as f64).sqrt();
            for _ in 0..(w[0] + 1) * w[1] {
                let u = rng::uniform(rng) as f64;
                params.push(T::c(bound * (2.0 * u - 1.0)));
            }
        }
        Mlp {
            sizes: sizes.to_vec(),
            pfam: pfam.to_vec(),
            lambda,
            params,
        }
    }

    /// Number of parameters.
    pub fn n_params(&self) -> usize {
        self.params.len()
    }

    /// Multiply-accumulates of one forward pass for one sample.
    pub fn macs(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1]).sum()
    }

    /// Multiply-accumulates of the input gradient past the first layer
    /// (what a backward pass costs besides the weight gradients when the
    /// network's own input needs no gradient), per sample.
    pub fn macs_after_first(&self) -> usize {
        self.sizes.windows(2).skip(1).map(|w| w[0] * w[1]).sum()
    }

    fn layer_range(&self, l: usize) -> (usize, usize, usize) {
        let start: usize = self
            .sizes
            .windows(2)
            .take(l)
            .map(|w| (w[0] + 1) * w[1])
            .sum();
        let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
        (start, start + ni * no, start + (ni + 1) * no)
    }

    /// Forward pass of a `batch x n_in` input; the output (`batch x n_out`)
    /// stays in the cache for [`Mlp::backward`].
    pub fn forward<'c>(&self, x: &[T], batch: usize, cache: &'c mut MlpCache<T>) -> &'c [T] {
        let layers = self.sizes.len() - 1;
        let hidden = layers - 1;
        cache.batch = batch;
        fit(&mut cache.x, batch * self.sizes[0]);
        cache.x.copy_from_slice(&x[..batch * self.sizes[0]]);
        cache.relu.resize_with(hidden, Vec::new);
        cache.sig.resize_with(hidden, Vec::new);
        cache.act.resize_with(hidden, Vec::new);
        for l in 0..layers {
            let (wo, bo, end) = self.layer_range(l);
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let (w, b) = (&self.params[wo..bo], &self.params[bo..end]);
            if l == hidden {
                fit(&mut cache.out, batch * no);
                let input = if l == 0 { &cache.x } else { &cache.act[l - 1] };
                linear_forward(input, w, b, batch, ni, no, &mut cache.out);
                break;
            }
            fit(&mut cache.act[l], batch * no);
            let (before, rest) = cache.act.split_at_mut(l);
            let input = if l == 0 { &cache.x } else { &before[l - 1] };
            let act = &mut rest[0];
            linear_forward(input, w, b, batch, ni, no, act);
            relu(act);
            if self.pfam[l] {
                fit(&mut cache.relu[l], batch * no);
                fit(&mut cache.sig[l], batch * no);
                cache.relu[l].copy_from_slice(act);
                simam_forward(
                    &cache.relu[l],
                    no,
                    T::c(self.lambda),
                    act,
                    &mut cache.sig[l],
                );
            }
        }
        &cache.out
    }

    /// Backward pass from `dout = dL/dy` (`batch x n_out`) of the last
    /// forward: writes `dL/dparams` into `grad` (overwriting) and, for
    /// `dx = Some((buf, c0))`, the input gradient of columns `c0..n_in` into
    /// `buf` (`batch x (n_in - c0)`), each only if asked.
    pub fn backward(
        &self,
        cache: &mut MlpCache<T>,
        dout: &[T],
        mut grad: Option<&mut [T]>,
        dx: Option<(&mut [T], usize)>,
    ) {
        let layers = self.sizes.len() - 1;
        let batch = cache.batch;
        let width = *self.sizes.iter().max().expect("sizes is not empty");
        let MlpCache {
            x,
            relu: relu_out,
            sig,
            act,
            da,
            db,
            ..
        } = cache;
        fit(da, batch * width);
        fit(db, batch * width);
        let n_out = self.sizes[layers];
        da[..batch * n_out].copy_from_slice(&dout[..batch * n_out]);
        let mut dx = dx;
        for l in (0..layers).rev() {
            let (wo, bo, end) = self.layer_range(l);
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let input: &[T] = if l == 0 { x } else { &act[l - 1] };
            let g = grad.as_deref_mut().map(|g| {
                let (gw, gb) = g[wo..end].split_at_mut(bo - wo);
                (gw, gb)
            });
            let w = &self.params[wo..bo];
            if l == 0 {
                linear_backward(input, &da[..batch * no], w, batch, ni, no, g, None);
                if let Some((buf, c0)) = dx.as_mut() {
                    // dx[:, c0..] = dy W[:, c0..]
                    gemm_nn_cols(batch, ni - *c0, no, &da[..batch * no], &w[*c0..], ni, buf);
                }
                break;
            }
            linear_backward(
                input,
                &da[..batch * no],
                w,
                batch,
                ni,
                no,
                g,
                Some(&mut db[..batch * ni]),
            );
            let h = l - 1;
            if self.pfam[h] {
                simam_backward(
                    &relu_out[h],
                    &sig[h],
                    ni,
                    T::c(self.lambda),
                    &mut db[..batch * ni],
                );
                relu_backward(&relu_out[h], &mut db[..batch * ni]);
            } else {
                relu_backward(&act[h], &mut db[..batch * ni]);
            }
            std::mem::swap(da, db);
        }
    }

    /// Polyak averaging into `self` (a target network):
    /// `theta' <- tau theta + (1 - tau) theta'`.
    pub fn polyak_from(&mut self, online: &Mlp<T>, tau: T) {
        for (t, &o) in self.params.iter_mut().zip(&online.params) {
            *t = tau * o + (T::one() - tau) * *t;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::check::{central, rel};

    fn loss(net: &Mlp<f64>, x: &[f64], batch: usize, c: &[f64]) -> f64 {
        let mut cache = MlpCache::default();
        let y = net.forward(x, batch, &mut cache);
        y.iter().zip(c).map(|(y, c)| y * c).sum()
    }

    fn check(pfam: &[bool], sizes: &[usize]) {
        let mut r = rng::seeded(3);
        let mut net: Mlp<f64> = Mlp::new(sizes, pfam, 1e-4, &mut r);
        let batch = 4;
        let n_in = sizes[0];
        let n_out = *sizes.last().unwrap();
        let mut x: Vec<f64> = (0..batch * n_in)
            .map(|i| (i as f64 * 0.77).sin() * 2.0)
            .collect();
        let c: Vec<f64> = (0..batch * n_out).map(|i| (i as f64 * 1.9).cos()).collect();
        let mut cache = MlpCache::default();
        net.forward(&x, batch, &mut cache);
        let mut grad = vec![0.0; net.n_params()];
        let mut dx = vec![0.0; batch * n_in];
        net.backward(&mut cache, &c, Some(&mut grad), Some((&mut dx, 0)));
        // a column block alone agrees with the full input gradient
        let mut tail = vec![0.0; batch * (n_in - 2)];
        net.backward(&mut cache, &c, None, Some((&mut tail, 2)));
        for r in 0..batch {
            for j in 2..n_in {
                assert!((tail[r * (n_in - 2) + j - 2] - dx[r * n_in + j]).abs() < 1e-12);
            }
        }
        let mut params = net.params.clone();
        for i in 0..params.len() {
            let fd = central(&mut params, i, 1e-6, |p| {
                net.params.copy_from_slice(p);
                loss(&net, &x, batch, &c)
            });
            assert!(
                rel(fd, grad[i], 1e-6) < 1e-5,
                "param {i}: {fd} vs {}",
                grad[i]
            );
        }
        net.params.copy_from_slice(&params);
        for i in 0..x.len() {
            let fd = central(&mut x, i, 1e-6, |x| loss(&net, x, batch, &c));
            assert!(rel(fd, dx[i], 1e-6) < 1e-5, "x {i}: {fd} vs {}", dx[i]);
        }
    }

    #[test]
    fn gradients_plain() {
        check(&[false, false], &[5, 7, 6, 3]);
    }

    #[test]
    fn gradients_with_pfam_after_first() {
        check(&[true, false], &[5, 7, 6, 3]);
    }

    #[test]
    fn gradients_with_pfam_everywhere() {
        check(&[true, true], &[5, 7, 6, 4]);
    }

    #[test]
    fn polyak() {
        let mut r = rng::seeded(1);
        let a: Mlp<f32> = Mlp::new(&[2, 3, 1], &[false], 1e-4, &mut r);
        let mut t: Mlp<f32> = Mlp::new(&[2, 3, 1], &[false], 1e-4, &mut r);
        let before = t.params.clone();
        t.polyak_from(&a, 0.005);
        for i in 0..before.len() {
            assert!((t.params[i] - (0.005 * a.params[i] + 0.995 * before[i])).abs() < 1e-7);
        }
    }
}
