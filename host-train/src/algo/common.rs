//! What the learners share: the minibatch in the working precision, one
//! critic's forward pass, tanh-Gaussian exploration (SAC, TQC), and running
//! two closures side by side.

use aerocharge_core::rng::{self, Rng};

use crate::nn::gaussian::{self, HeadCache};
use crate::nn::mlp::{Mlp, MlpCache};
use crate::nn::Real;
use crate::replay::Batch;

/// A hyperparameter out of range: the field, as `table.key`, and what it
/// may be.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("train config field `{field}`: allowed {allowed}")]
pub struct ConfigError {
    /// The field, e.g. `ppo.minibatch`.
    pub field: &'static str,
    /// Its allowed values.
    pub allowed: &'static str,
}

/// `Ok` when `ok`, else the [`ConfigError`] for `field`.
pub(crate) fn require(
    ok: bool,
    field: &'static str,
    allowed: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError { field, allowed })
    }
}

/// The checks every learner's `lr`, `gamma` (and `tau`, where it has one)
/// take: `lr` finite and > 0, `gamma` in `[0, 1)`, `tau` in `(0, 1]`.
pub(crate) fn check_common(
    table: [&'static str; 3],
    lr: f64,
    gamma: f64,
    tau: Option<f64>,
) -> Result<(), ConfigError> {
    require(lr > 0.0 && lr.is_finite(), table[0], "finite and > 0")?;
    require((0.0..1.0).contains(&gamma), table[1], "[0, 1)")?;
    match tau {
        Some(tau) => require(tau > 0.0 && tau <= 1.0, table[2], "(0, 1]"),
        None => Ok(()),
    }
}

/// Concatenates `a` (`batch x na`) and `b` (`batch x nb`) row by row into
/// `out` (`batch x (na + nb)`): the critic's `(s, a)` input.
pub fn concat_rows<T: Copy>(
    a: &[T],
    na: usize,
    b: &[T],
    nb: usize,
    batch: usize,
    out: &mut Vec<T>,
) {
    out.clear();
    for r in 0..batch {
        out.extend_from_slice(&a[r * na..(r + 1) * na]);
        out.extend_from_slice(&b[r * nb..(r + 1) * nb]);
    }
}

/// `(a(), b())`, on two threads when `par`.
pub(crate) fn both<A: Send, B: Send>(
    par: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if par {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

/// One critic's forward pass on `qin`, the values into `out`.
pub(crate) fn q_forward<T: Real>(
    net: &Mlp<T>,
    qin: &[T],
    batch: usize,
    cache: &mut MlpCache<T>,
    out: &mut Vec<T>,
) {
    let q = net.forward(qin, batch, cache);
    out.clear();
    out.extend_from_slice(q);
}

/// A stochastic action from a tanh-Gaussian actor for one observation
/// (SAC's and TQC's exploration), with the caller's buffers.
pub(crate) fn explore_gaussian<T: Real>(
    actor: &Mlp<T>,
    obs: &[f32],
    act_dim: usize,
    rng: &mut Rng,
    (x, eps, cache, head): (
        &mut Vec<T>,
        &mut Vec<T>,
        &mut MlpCache<T>,
        &mut HeadCache<T>,
    ),
) -> Vec<f32> {
    to_t(obs, x);
    eps.clear();
    eps.extend((0..act_dim).map(|_| T::c(rng::standard_normal(rng) as f64)));
    let y = actor.forward(x, 1, cache);
    gaussian::sample(y, eps, 1, act_dim, head);
    head.action.iter().map(|a| a.f64() as f32).collect()
}

/// Copies a minibatch's observations, actions, rewards, next observations
/// and done flags into the working precision.
pub(crate) fn load_batch<T: Real>(b: &Batch, dst: [&mut Vec<T>; 5]) {
    let [obs, act, rew, next_obs, done] = dst;
    to_t(&b.obs, obs);
    to_t(&b.act, act);
    to_t(&b.rew, rew);
    to_t(&b.next_obs, next_obs);
    to_t(&b.done, done);
}

/// `src` converted into `dst` in the working precision.
pub(crate) fn to_t<T: Real>(src: &[f32], dst: &mut Vec<T>) {
    dst.clear();
    dst.extend(src.iter().map(|&v| T::c(v as f64)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concat_rows_by_hand() {
        // two rows: [1 2 | 9], [3 4 | 8]
        let mut out = vec![7.0];
        concat_rows(&[1.0, 2.0, 3.0, 4.0], 2, &[9.0, 8.0], 1, 2, &mut out);
        assert_eq!(out, [1.0, 2.0, 9.0, 3.0, 4.0, 8.0]);
    }

    #[test]
    fn batch_in_working_precision() {
        let b = Batch {
            obs: vec![0.5, -0.25],
            act: vec![1.0],
            rew: vec![2.0],
            next_obs: vec![0.125, 0.0],
            done: vec![0.0],
            ..Batch::default()
        };
        let mut v: [Vec<f64>; 5] = Default::default();
        let [o, a, r, n, d] = &mut v;
        load_batch(&b, [o, a, r, n, d]);
        assert_eq!(v[0], [0.5, -0.25]);
        assert_eq!(v[3], [0.125, 0.0]);
        assert_eq!((v[1][0], v[2][0], v[4][0]), (1.0, 2.0, 0.0));
        let (x, y) = both(true, || 1 + 1, || "two");
        assert_eq!((x, y), (2, "two"));
    }
}
