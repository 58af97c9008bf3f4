//! Jain's fairness index (paper Eq. 12, `docs/model.md` "Objectives").

/// Jain's index `J(x) = (sum x)^2 / (N sum x^2)` over `xs` (`N = xs.len()`),
/// with `J = 0` when every value is 0 (and for an empty slice). Rounding can
/// push the quotient a hair past 1, so it is clamped to `[0, 1]`. O(N).
pub fn jain(xs: &[f32]) -> f32 {
    let (mut s, mut s2) = (0.0f32, 0.0f32);
    for &x in xs {
        s += x;
        s2 += x * x;
    }
    if s2 > 0.0 {
        (s * s / (xs.len() as f32 * s2)).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn edge_cases() {
        assert_eq!(jain(&[0.0; 20]), 0.0);
        assert_eq!(jain(&[]), 0.0);
        let mut one = [0.0f32; 20];
        one[7] = 1234.0;
        assert!((jain(&one) - 1.0 / 20.0).abs() < 1e-7);
        assert_eq!(jain(&[3.5; 20]), 1.0);
        // (1 + 3)^2 / (2 (1 + 9)) = 0.8
        assert!((jain(&[1.0, 3.0]) - 0.8).abs() < 1e-7);
    }

    proptest! {
        #[test]
        fn bounded(xs in proptest::collection::vec(0.0f32..1e6, 1..64)) {
            let j = jain(&xs);
            prop_assert!((0.0..=1.0).contains(&j));
            if xs.iter().any(|&x| x > 0.0) {
                prop_assert!(j >= 1.0 / xs.len() as f32 - 1e-5);
            }
        }
    }
}
