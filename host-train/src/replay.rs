//! Replay buffers: uniform (SAC) and proportional prioritized replay (PER,
//! Schaul et al. 2016) over a sum-tree.
//!
//! Transitions are stored column-wise in `f32` (`obs`, `act`, `rew`,
//! `next_obs`, `done`), growing up to the capacity and then overwriting the
//! oldest. PER keeps `p_i^alpha` in a sum-tree with `p_i = |delta_i| + eps`;
//! new transitions enter at the largest priority seen so far, so each is
//! replayed at least once soon. Sampling is stratified (one draw in each of
//! `B` equal slices of the total), and the importance-sampling weights
//! `w_i = (N P(i))^-beta` are normalised by the batch's largest weight
//! (`docs/model.md` "Learning defaults").

use aerocharge_core::rng::{self, Rng};
use rand_core::RngCore;
use serde::{Deserialize, Serialize};

/// A sampled minibatch, reused across updates.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Rows.
    pub size: usize,
    /// `size x obs_dim`.
    pub obs: Vec<f32>,
    /// `size x act_dim`.
    pub act: Vec<f32>,
    /// Rewards.
    pub rew: Vec<f32>,
    /// `size x obs_dim`.
    pub next_obs: Vec<f32>,
    /// 1 for a terminal transition, else 0.
    pub done: Vec<f32>,
    /// Buffer indices, for priority updates.
    pub idx: Vec<usize>,
    /// Importance-sampling weights (1 for uniform replay).
    pub weight: Vec<f32>,
    /// 1 for a demonstration (the warm-up's tour or planner acted), else 0.
    pub demo: Vec<f32>,
}

/// Transitions in a ring of fixed capacity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
    demo: Vec<f32>,
}

/// Uniform index in `0..n` from 32 random bits (`n < 2^32`).
fn below(rng: &mut Rng, n: usize) -> usize {
    ((rng.next_u32() as u64 * n as u64) >> 32) as usize
}

impl ReplayBuffer {
    /// An empty buffer; storage grows as transitions arrive.
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Self {
        ReplayBuffer {
            obs_dim,
            act_dim,
            capacity: capacity.max(1),
            len: 0,
            next: 0,
            obs: Vec::new(),
            act: Vec::new(),
            rew: Vec::new(),
            next_obs: Vec::new(),
            done: Vec::new(),
            demo: Vec::new(),
        }
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The stored rewards by slot index (in arrival order until the ring
    /// first wraps).
    pub fn rewards(&self) -> &[f32] {
        &self.rew
    }

    /// Values per stored observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The stored observations, `obs_dim` values each, like [`Self::rewards`].
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// The stored actions, `act_dim` values each, like [`Self::rewards`].
    pub fn actions(&self) -> &[f32] {
        &self.act
    }

    /// The demonstration marks (1 or 0) by slot index, like [`Self::rewards`].
    pub fn demo_marks(&self) -> &[f32] {
        &self.demo
    }

    /// Stores a transition (`demo` when a demonstrator chose `act`);
    /// returns its index.
    pub fn push(
        &mut self,
        obs: &[f32],
        act: &[f32],
        rew: f32,
        next_obs: &[f32],
        done: bool,
        demo: bool,
    ) -> usize {
        let i = self.next;
        if self.len < self.capacity {
            self.obs.extend_from_slice(obs);
            self.act.extend_from_slice(act);
            self.rew.push(rew);
            self.next_obs.extend_from_slice(next_obs);
            self.done.push(done as u8 as f32);
            self.demo.push(demo as u8 as f32);
            self.len += 1;
        } else {
            let (o, a) = (self.obs_dim, self.act_dim);
            self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
            self.act[i * a..(i + 1) * a].copy_from_slice(act);
            self.rew[i] = rew;
            self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
            self.done[i] = done as u8 as f32;
            self.demo[i] = demo as u8 as f32;
        }
        self.next = (i + 1) % self.capacity;
        i
    }

    /// Copies the transitions `idx` into `b` (weights set to 1).
    pub fn gather(&self, idx: &[usize], b: &mut Batch) {
        let (o, a, n) = (self.obs_dim, self.act_dim, idx.len());
        b.size = n;
        b.obs.resize(n * o, 0.0);
        b.next_obs.resize(n * o, 0.0);
        b.act.resize(n * a, 0.0);
        b.rew.resize(n, 0.0);
        b.done.resize(n, 0.0);
        b.demo.resize(n, 0.0);
        b.weight.clear();
        b.weight.resize(n, 1.0);
        if b.idx.as_slice() != idx {
            b.idx.clear();
            b.idx.extend_from_slice(idx);
        }
        for (r, &i) in idx.iter().enumerate() {
            b.obs[r * o..(r + 1) * o].copy_from_slice(&self.obs[i * o..(i + 1) * o]);
            b.next_obs[r * o..(r + 1) * o].copy_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            b.act[r * a..(r + 1) * a].copy_from_slice(&self.act[i * a..(i + 1) * a]);
            b.rew[r] = self.rew[i];
            b.done[r] = self.done[i];
            b.demo[r] = self.demo[i];
        }
    }

    /// A uniform minibatch of `n` (with replacement).
    pub fn sample(&self, rng: &mut Rng, n: usize, b: &mut Batch) {
        let mut idx = std::mem::take(&mut b.idx);
        idx.clear();
        idx.extend((0..n).map(|_| below(rng, self.len)));
        self.gather(&idx, b);
        b.idx = idx;
    }
}

/// A binary sum-tree over `capacity` leaves: O(log n) update and prefix search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SumTree {
    leaves: usize,
    tree: Vec<f64>,
}

impl SumTree {
    /// All-zero tree for `capacity` leaves.
    pub fn new(capacity: usize) -> Self {
        let leaves = capacity.max(1).next_power_of_two();
        SumTree {
            leaves,
            tree: vec![0.0; 2 * leaves],
        }
    }

    /// Sum of all leaves.
    pub fn total(&self) -> f64 {
        self.tree[1]
    }

    /// Leaf `i`'s value.
    pub fn get(&self, i: usize) -> f64 {
        self.tree[self.leaves + i]
    }

    /// Sets leaf `i` to `v` and updates its ancestors.
    pub fn set(&mut self, i: usize, v: f64) {
        let mut k = self.leaves + i;
        self.tree[k] = v;
        while k > 1 {
            k /= 2;
            self.tree[k] = self.tree[2 * k] + self.tree[2 * k + 1];
        }
    }

    /// The leaf where the running sum passes `prefix` (`0 <= prefix < total`).
    pub fn find(&self, mut prefix: f64) -> usize {
        let mut k = 1;
        while k < self.leaves {
            let left = self.tree[2 * k];
            if prefix < left {
                k *= 2;
            } else {
                prefix -= left;
                k = 2 * k + 1;
            }
        }
        k - self.leaves
    }
}

/// Proportional prioritized replay.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrioritizedReplay {
    /// The transitions.
    pub buffer: ReplayBuffer,
    tree: SumTree,
    /// Priority exponent `alpha` (0.6).
    pub alpha: f64,
    /// Priority floor `eps` (1e-6).
    pub eps: f64,
    max_priority: f64,
}

impl PrioritizedReplay {
    /// An empty buffer.
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize, alpha: f64, eps: f64) -> Self {
        PrioritizedReplay {
            buffer: ReplayBuffer::new(obs_dim, act_dim, capacity),
            tree: SumTree::new(capacity),
            alpha,
            eps,
            max_priority: 1.0,
        }
    }

    /// Stores a transition at the largest priority so far.
    pub fn push(
        &mut self,
        obs: &[f32],
        act: &[f32],
        rew: f32,
        next_obs: &[f32],
        done: bool,
        demo: bool,
    ) {
        let i = self.buffer.push(obs, act, rew, next_obs, done, demo);
        self.tree.set(i, self.max_priority.powf(self.alpha));
    }

    /// `P(i) = p_i^alpha / sum_j p_j^alpha`.
    pub fn probability(&self, i: usize) -> f64 {
        self.tree.get(i) / self.tree.total()
    }

    /// A stratified minibatch of `n` with IS weights for exponent `beta`.
    pub fn sample(&self, rng: &mut Rng, n: usize, beta: f64, b: &mut Batch) {
        let total = self.tree.total();
        let seg = total / n as f64;
        let len = self.buffer.len();
        let mut idx = std::mem::take(&mut b.idx);
        idx.clear();
        for k in 0..n {
            let u = rng::uniform(rng) as f64;
            let prefix = ((k as f64 + u) * seg).min(total * (1.0 - 1e-12));
            idx.push(self.tree.find(prefix).min(len - 1));
        }
        self.buffer.gather(&idx, b);
        b.idx = idx;
        // w_i = (N P(i))^-beta / max_j w_j
        let ws: Vec<f64> = b
            .idx
            .iter()
            .map(|&i| (len as f64 * self.probability(i)).powf(-beta))
            .collect();
        let w_max = ws.iter().copied().fold(0.0, f64::max);
        for (w, v) in b.weight.iter_mut().zip(ws) {
            *w = (v / w_max) as f32;
        }
    }

    /// New priorities `p_i = |delta_i| + eps` for the sampled `idx`.
    pub fn update(&mut self, idx: &[usize], td: &[f32]) {
        for (&i, &d) in idx.iter().zip(td) {
            let p = (d.abs() as f64) + self.eps;
            self.max_priority = self.max_priority.max(p);
            self.tree.set(i, p.powf(self.alpha));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_overwrites_oldest() {
        let mut b = ReplayBuffer::new(1, 1, 3);
        for k in 0..5 {
            let v = k as f32;
            b.push(&[v], &[v], v, &[v + 1.0], k == 4, k == 3);
        }
        assert_eq!(b.len(), 3);
        let mut batch = Batch::default();
        b.gather(&[0, 1, 2], &mut batch);
        // slots 0, 1 hold transitions 3, 4; slot 2 holds 2
        assert_eq!(batch.rew, vec![3.0, 4.0, 2.0]);
        assert_eq!(batch.done, vec![0.0, 1.0, 0.0]);
        assert_eq!(batch.next_obs, vec![4.0, 5.0, 3.0]);
        // the demonstration mark travels with its transition
        assert_eq!(batch.demo, vec![1.0, 0.0, 0.0]);
    }

    #[test]
    fn sum_tree_totals_after_updates() {
        let mut t = SumTree::new(5);
        for (i, v) in [1.0, 2.0, 3.0, 4.0, 5.0].iter().enumerate() {
            t.set(i, *v);
        }
        assert_eq!(t.total(), 15.0);
        t.set(2, 0.5);
        assert_eq!(t.total(), 12.5);
        t.set(4, 0.0);
        assert_eq!(t.total(), 7.5);
        // prefix search: [1, 2, 0.5, 4, 0]
        assert_eq!(t.find(0.0), 0);
        assert_eq!(t.find(0.99), 0);
        assert_eq!(t.find(1.0), 1);
        assert_eq!(t.find(3.2), 2);
        assert_eq!(t.find(3.5), 3);
        assert_eq!(t.find(7.49), 3);
    }

    #[test]
    fn sampling_frequencies_follow_priorities() {
        // priorities p = |delta| + eps with alpha = 0.6
        let n = 8;
        let mut per = PrioritizedReplay::new(1, 1, n, 0.6, 1e-6);
        for k in 0..n {
            per.push(&[k as f32], &[0.0], 0.0, &[0.0], false, false);
        }
        let td: Vec<f32> = (0..n).map(|k| (k + 1) as f32).collect();
        let idx: Vec<usize> = (0..n).collect();
        per.update(&idx, &td);
        let mut r = rng::seeded(9);
        let mut counts = vec![0usize; n];
        let mut b = Batch::default();
        let draws = 4000;
        for _ in 0..draws {
            per.sample(&mut r, 32, 0.4, &mut b);
            for &i in &b.idx {
                counts[i] += 1;
            }
        }
        let total = (draws * 32) as f64;
        let chi2: f64 = (0..n)
            .map(|i| {
                let e = total * per.probability(i);
                (counts[i] as f64 - e).powi(2) / e
            })
            .sum();
        // 7 degrees of freedom: the 99.9 % quantile is 24.3
        assert!(chi2 < 24.3, "chi2 = {chi2}, counts {counts:?}");
        // and the expected probabilities are the formula's
        let z: f64 = (1..=n).map(|k| (k as f64 + 1e-6).powf(0.6)).sum();
        assert!((per.probability(7) - (8.0f64 + 1e-6).powf(0.6) / z).abs() < 1e-12);
    }

    #[test]
    fn importance_weights() {
        let mut per = PrioritizedReplay::new(1, 1, 4, 1.0, 0.0);
        for k in 0..4 {
            per.push(&[k as f32], &[0.0], 0.0, &[0.0], false, false);
        }
        per.update(&[0, 1, 2, 3], &[1.0, 1.0, 1.0, 5.0]);
        // P = [1, 1, 1, 5] / 8; w = (4 P)^-1 = [2, 2, 2, 0.4], / max 2 = [1, 1, 1, 0.2]
        let mut b = Batch::default();
        let mut r = rng::seeded(1);
        per.sample(&mut r, 8, 1.0, &mut b);
        for (&i, &w) in b.idx.iter().zip(&b.weight) {
            let want = if i == 3 { 0.2 } else { 1.0 };
            assert!((w - want).abs() < 1e-6, "{i}: {w}");
        }
        // beta = 0: all weights 1
        per.sample(&mut r, 8, 0.0, &mut b);
        assert!(b.weight.iter().all(|&w| w == 1.0));
    }

    #[test]
    fn new_transitions_enter_at_max_priority() {
        let mut per = PrioritizedReplay::new(1, 1, 4, 0.6, 1e-6);
        per.push(&[0.0], &[0.0], 0.0, &[0.0], false, false);
        per.update(&[0], &[9.0]);
        per.push(&[1.0], &[0.0], 0.0, &[0.0], false, false);
        assert!((per.probability(0) - per.probability(1)).abs() < 1e-9);
    }
}
