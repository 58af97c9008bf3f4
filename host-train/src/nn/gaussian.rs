//! The tanh-squashed Gaussian policy head of SAC (Haarnoja et al. 2018,
//! Appendix C), with CleanRL's bounded log standard deviation.
//!
//! The actor outputs `(mean, r)` per action dimension; then
//! `log_std = LOG_STD_MIN + (LOG_STD_MAX - LOG_STD_MIN) (tanh(r) + 1) / 2`,
//! `u = mean + exp(log_std) eps` (reparameterisation, `eps ~ N(0, 1)`),
//! `a = tanh(u)` and
//! `log pi(a|s) = sum_j [-eps_j^2 / 2 - log_std_j - ln(2 pi) / 2 - ln(1 - a_j^2 + 1e-6)]`.

use super::Real;

/// Lower bound of the log standard deviation.
pub const LOG_STD_MIN: f64 = -5.0;
/// Upper bound of the log standard deviation.
pub const LOG_STD_MAX: f64 = 2.0;
/// The guard inside `ln(1 - a^2 + 1e-6)`.
const SQUASH_EPS: f64 = 1e-6;

/// A sampled batch and what its backward pass needs.
#[derive(Clone, Debug, Default)]
pub struct HeadCache<T> {
    batch: usize,
    adim: usize,
    /// Actions `a = tanh(u)`, `batch x adim`.
    pub action: Vec<T>,
    /// `log pi(a|s)`, one per row.
    pub log_prob: Vec<T>,
    eps: Vec<T>,
    std: Vec<T>,
    tanh_r: Vec<T>,
}

/// Samples actions from the actor's output `y` (`batch x 2 adim`) with the
/// standard normal draws `eps` (`batch x adim`).
pub fn sample<T: Real>(y: &[T], eps: &[T], batch: usize, adim: usize, c: &mut HeadCache<T>) {
    c.batch = batch;
    c.adim = adim;
    let n = batch * adim;
    for v in [&mut c.action, &mut c.eps, &mut c.std, &mut c.tanh_r] {
        v.resize(n, T::zero());
    }
    c.log_prob.resize(batch, T::zero());
    let half_span = T::c(0.5 * (LOG_STD_MAX - LOG_STD_MIN));
    let half_ln_2pi = T::c(0.5 * (2.0 * std::f64::consts::PI).ln());
    for row in 0..batch {
        let mut lp = T::zero();
        for j in 0..adim {
            let mean = y[row * 2 * adim + j];
            let tr = y[row * 2 * adim + adim + j].tanh();
            let log_std = T::c(LOG_STD_MIN) + half_span * (tr + T::one());
            let std = log_std.exp();
            let e = eps[row * adim + j];
            let a = (mean + std * e).tanh();
            let k = row * adim + j;
            c.action[k] = a;
            c.eps[k] = e;
            c.std[k] = std;
            c.tanh_r[k] = tr;
            lp += -T::c(0.5) * e * e
                - log_std
                - half_ln_2pi
                - (T::one() - a * a + T::c(SQUASH_EPS)).ln();
        }
        c.log_prob[row] = lp;
    }
}

/// Backward through [`sample`]: given `ga = dL/da` (`batch x adim`) and
/// `gl = dL/dlog_pi` (`batch`), writes `dL/dy` (`batch x 2 adim`).
///
/// With `s = 1 - a^2` (`da/du`) and `w = 2 a s / (s + 1e-6)` (`d(-ln(s + 1e-6))/du`):
/// `dL/dmean = ga s + gl w` and
/// `dL/dlog_std = (ga s + gl w) std eps - gl`, then
/// `dL/dr = dL/dlog_std (LOG_STD_MAX - LOG_STD_MIN) / 2 (1 - tanh(r)^2)`.
pub fn backward<T: Real>(c: &HeadCache<T>, ga: &[T], gl: &[T], dy: &mut [T]) {
    let (batch, adim) = (c.batch, c.adim);
    let half_span = T::c(0.5 * (LOG_STD_MAX - LOG_STD_MIN));
    for row in 0..batch {
        for j in 0..adim {
            let k = row * adim + j;
            let a = c.action[k];
            let s = T::one() - a * a;
            let w = T::c(2.0) * a * s / (s + T::c(SQUASH_EPS));
            let du = ga[k] * s + gl[row] * w;
            let dls = du * c.std[k] * c.eps[k] - gl[row];
            dy[row * 2 * adim + j] = du;
            dy[row * 2 * adim + adim + j] =
                dls * half_span * (T::one() - c.tanh_r[k] * c.tanh_r[k]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::check::{central, rel};

    #[test]
    fn gradients() {
        let (batch, adim) = (3, 2);
        let mut y: Vec<f64> = (0..batch * 2 * adim)
            .map(|i| (i as f64 * 0.9).sin() * 0.8)
            .collect();
        let eps: Vec<f64> = (0..batch * adim).map(|i| (i as f64 * 1.7).cos()).collect();
        let ca: Vec<f64> = (0..batch * adim)
            .map(|i| (i as f64 * 0.4 + 1.0).sin())
            .collect();
        let cl: Vec<f64> = (0..batch).map(|i| 0.3 + i as f64 * 0.2).collect();
        let loss = |y: &[f64]| {
            let mut c = HeadCache::default();
            sample(y, &eps, batch, adim, &mut c);
            c.action.iter().zip(&ca).map(|(a, w)| a * w).sum::<f64>()
                + c.log_prob.iter().zip(&cl).map(|(l, w)| l * w).sum::<f64>()
        };
        let mut c = HeadCache::default();
        sample(&y, &eps, batch, adim, &mut c);
        let mut dy = vec![0.0; y.len()];
        backward(&c, &ca, &cl, &mut dy);
        for i in 0..y.len() {
            let fd = central(&mut y, i, 1e-6, loss);
            assert!(rel(fd, dy[i], 1e-6) < 1e-6, "y {i}: {fd} vs {}", dy[i]);
        }
    }

    #[test]
    fn log_prob_by_hand() {
        // mean 0, r = 0 => log_std = -1.5, eps = 0 => a = 0
        // log pi = -(-1.5) - 0.918939 - ln(1 + 1e-6) = 0.581060
        let mut c = HeadCache::default();
        sample(&[0.0f64, 0.0], &[0.0], 1, 1, &mut c);
        assert_eq!(c.action[0], 0.0);
        assert!(
            (c.log_prob[0] - 0.581_060).abs() < 1e-5,
            "{}",
            c.log_prob[0]
        );
    }
}
