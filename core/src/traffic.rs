//! Data generation and the BLSs' buffers (`docs/model.md` "Data generation").
//!
//! Each slot each BLS gets a request with probability `p_req`; its size is
//! `Normal(mean, std)` bits with a negative draw counting as 0. A buffer holds
//! at most `Q_max` bits and what overflows is lost. Arrivals come before
//! transmission inside a slot.

use rand_core::RngCore;

/// One slot's arrival for one BLS, in bits (0 when no request comes).
#[inline]
pub fn arrival_bits<R: RngCore>(rng: &mut R, p_req: f32, mean_bits: f32, std_bits: f32) -> f32 {
    if crate::rng::bernoulli(rng, p_req) {
        (mean_bits + std_bits * crate::rng::standard_normal(rng)).max(0.0)
    } else {
        0.0
    }
}

/// Adds `arrival` bits to a buffer of capacity `q_max`; returns the new
/// backlog and the bits lost to overflow. `backlog + lost` is always
/// `old + arrival`.
#[inline]
pub fn enqueue(backlog_bits: f32, arrival_bits: f32, q_max_bits: f32) -> (f32, f32) {
    let filled = backlog_bits + arrival_bits;
    if filled > q_max_bits {
        (q_max_bits, filled - q_max_bits)
    } else {
        (filled, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overflow_is_lost() {
        assert_eq!(enqueue(19_000.0, 2_500.0, 20_000.0), (20_000.0, 1_500.0));
        assert_eq!(enqueue(1_000.0, 2_000.0, 20_000.0), (3_000.0, 0.0));
    }

    #[test]
    fn arrival_statistics() {
        let mut r = crate::rng::seeded(5);
        let n = 100_000;
        let (mut hits, mut sum) = (0usize, 0.0f64);
        for _ in 0..n {
            let a = arrival_bits(&mut r, 0.1, 2000.0, 500.0);
            assert!(a >= 0.0);
            if a > 0.0 {
                hits += 1;
                sum += a as f64;
            }
        }
        assert!((9_400..10_600).contains(&hits), "{hits}");
        let mean = sum / hits as f64;
        assert!((mean - 2000.0).abs() < 20.0, "{mean}");
    }

    #[test]
    fn negative_sizes_count_as_zero() {
        let mut r = crate::rng::seeded(6);
        for _ in 0..10_000 {
            assert!(arrival_bits(&mut r, 1.0, 0.0, 1000.0) >= 0.0);
        }
    }
}
