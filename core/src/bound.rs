//! An upper bound on the data any policy can collect in an episode
//! (`docs/model.md` "Upper bound"), so that tables can say "% of the bound".
//!
//! A relaxation of the MDP that keeps three limits and drops the rest (the
//! route between BLSs, the rate's fall with distance, the order of
//! arrivals):
//!
//! 1. **Generation.** BLS `i` delivers at most what its requests generated,
//!    `x_i <= G_i` (no limit in `full-buffer`).
//! 2. **Reach.** The UAV covers at most `reach` metres a slot, so BLS `i`,
//!    at horizontal distance `d_i` from the start, is first within range
//!    (`r = sqrt(D_max^2 - z_U^2)`) in slot
//!    `t_i = max(1, ceil((d_i - r) / reach))`, and then delivers at most its
//!    capacity `c` a slot (the uplink directly below the UAV at `P_max^U`,
//!    the best any position and power give): `x_i <= c (T - t_i + 1)`.
//! 3. **Time.** In a slot with the UAV at `p`, the BLSs deliver together at
//!    most `Phi(p) = sum_j c(|p - s_j|)`, with `c(d)` the capacity at
//!    horizontal distance `d` (it falls with `d`). Let `M_i` be the largest
//!    `Phi` over the points within range of BLS `i`: a slot that serves a
//!    set `S` from `p` has `Phi(p) <= M_i` for every `i` in `S`, so
//!    `sum_{i in S} D_i / M_i <= sum_{i in S} D_i / Phi(p) <= 1`. Summed
//!    over the episode: `sum_i x_i / M_i <= T`. An isolated BLS has
//!    `M_i = c`; one in a cluster shares its slots' worth with its
//!    neighbours. `M_i` is taken over a grid of step `h` with every distance
//!    shortened by `h / sqrt 2` (the farthest a point of a cell lies from
//!    its centre), so the grid's value is never below the true maximum.
//!
//! Maximising `sum_i x_i` under (1)-(3) is a fractional knapsack: fill the
//! BLSs with the largest `M_i` first. O(N log N) here, no allocation; the
//! `M_i` cost O(N^2 (r / h)^2) once per layout ([`crate::Env::data_bound_bits`]).
//! The bound holds on the expected channel; the random channel's Rayleigh
//! fade has no largest value, so there it gives no bound.

use crate::N_MAX;

/// What the bound needs to know of a scenario and an episode.
#[derive(Clone, Copy, Debug)]
pub struct BoundInputs<'a> {
    /// BLS positions, m.
    pub sensors: &'a [[f32; 2]],
    /// Each BLS's generated data, bit (`f32::INFINITY` in `full-buffer`).
    pub generated_bits: &'a [f32],
    /// The UAV's start, m.
    pub start_m: [f32; 2],
    /// The most one BLS delivers in a slot (`c(0)`), bit.
    pub capacity_bits: f32,
    /// `M_i`: the most a slot that serves BLS `i` delivers from all BLSs
    /// together, bit (at least `capacity_bits`).
    pub slot_cap_bits: &'a [f32],
    /// Horizontal service range `r`, m.
    pub range_m: f32,
    /// The most the UAV covers in a slot, m.
    pub reach_m: f32,
    /// Slots `T`.
    pub slots: u32,
}

/// The largest total data (bit) limits (1)-(3) of the module docs allow.
pub fn collectable_bits(b: &BoundInputs<'_>) -> f32 {
    let n = b
        .sensors
        .len()
        .min(b.generated_bits.len())
        .min(b.slot_cap_bits.len())
        .min(N_MAX);
    if n == 0 || b.capacity_bits.is_nan() || b.capacity_bits <= 0.0 {
        return 0.0;
    }
    let c = b.capacity_bits;
    let mut cap = [0.0f32; N_MAX];
    let mut m = [0.0f32; N_MAX];
    for i in 0..n {
        let [x, y] = b.sensors[i];
        // NaN or too small a joint capacity cannot shrink the bound below c
        m[i] = if b.slot_cap_bits[i] >= c {
            b.slot_cap_bits[i]
        } else {
            c
        };
        let (dx, dy) = (x - b.start_m[0], y - b.start_m[1]);
        let d = libm::sqrtf(dx * dx + dy * dy);
        let first = if b.reach_m > 0.0 {
            libm::ceilf((d - b.range_m) / b.reach_m).max(1.0)
        } else if d <= b.range_m {
            1.0
        } else {
            f32::INFINITY
        };
        let slots_in_reach = (b.slots as f32 - first + 1.0).max(0.0);
        cap[i] = b.generated_bits[i].max(0.0).min(c * slots_in_reach);
    }
    // Fractional knapsack over the time budget T: largest M_i first (each
    // bit of BLS i costs 1 / M_i slots).
    let mut order = [0u8; N_MAX];
    for (i, o) in order[..n].iter_mut().enumerate() {
        *o = i as u8;
    }
    order[..n].sort_unstable_by(|&a, &b| m[usize::from(b)].total_cmp(&m[usize::from(a)]));
    let mut time_left = b.slots as f32;
    let mut total = 0.0f32;
    for &i in &order[..n] {
        let i = usize::from(i);
        let per_slot = m[i];
        let x = cap[i].min(time_left * per_slot);
        total += x;
        time_left -= x / per_slot;
        if time_left <= 0.0 {
            break;
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    const ISOLATED: [f32; 3] = [1000.0; 3];

    fn inputs<'a>(sensors: &'a [[f32; 2]], generated: &'a [f32]) -> BoundInputs<'a> {
        BoundInputs {
            sensors,
            generated_bits: generated,
            start_m: [0.0, 0.0],
            capacity_bits: 1000.0,
            slot_cap_bits: &ISOLATED[..sensors.len()],
            range_m: 50.0,
            reach_m: 20.0,
            slots: 10,
        }
    }

    #[test]
    fn generation_binds() {
        // two BLSs near the start, little data: all of it
        let s = [[0.0, 0.0], [0.0, 100.0]];
        let g = [500.0, 700.0];
        assert_eq!(collectable_bits(&inputs(&s, &g)), 1200.0);
    }

    #[test]
    fn reach_binds() {
        // 250 m away: first in range in slot ceil(200 / 20) = 10, one slot of 1000 bit
        let s = [[0.0, 250.0]];
        let g = [1e9];
        assert_eq!(collectable_bits(&inputs(&s, &g)), 1000.0);
        // out of reach for the whole episode
        let s = [[0.0, 400.0]];
        let mut b = inputs(&s, &g);
        b.slots = 5;
        assert_eq!(collectable_bits(&b), 0.0);
    }

    #[test]
    fn time_binds_and_clusters_share_it() {
        // three isolated BLSs at the start's reach, lots of data: 10 slots of 1000 bit in all
        let s = [[0.0, 0.0], [300.0, 0.0], [0.0, 300.0]];
        let g = [1e9; 3];
        let mut b = inputs(&s, &g);
        b.reach_m = 1e6;
        assert_eq!(collectable_bits(&b), 10_000.0);
        // two BLSs whose slots deliver at most 2000 bit together
        let s = [[0.0, 0.0], [60.0, 0.0]];
        let mut b = inputs(&s, &g[..2]);
        b.reach_m = 1e6;
        b.slot_cap_bits = &[2000.0, 2000.0];
        assert_eq!(collectable_bits(&b), 20_000.0);
        // the cluster is filled first: 5000 bit each from it (5 slots), then
        // the isolated one gets the other 5 slots
        let s = [[0.0, 0.0], [60.0, 0.0], [0.0, 300.0]];
        let g = [5000.0, 5000.0, 1e9];
        let mut b = inputs(&s, &g);
        b.reach_m = 1e6;
        b.slot_cap_bits = &[2000.0, 2000.0, 1000.0];
        assert_eq!(collectable_bits(&b), 15_000.0);
        // a joint capacity below c (or NaN) counts as c
        b.slot_cap_bits = &[f32::NAN, 10.0, 1000.0];
        assert_eq!(collectable_bits(&b), 10_000.0);
    }

    #[test]
    fn degenerate_inputs_give_zero() {
        let g = [1.0];
        let mut b = inputs(&[[0.0, 0.0]], &g);
        b.capacity_bits = f32::NAN;
        assert_eq!(collectable_bits(&b), 0.0);
        assert_eq!(collectable_bits(&inputs(&[], &[])), 0.0);
    }
}
