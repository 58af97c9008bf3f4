//! Air-to-ground channel: probabilistic LoS and the expected gain
//! (paper Eq. 3-6, `docs/model.md` "Air-to-ground channel").

use rand_core::RngCore;

/// Al-Hourani et al. (2014) LoS-model coefficients `(a, b)` (the paper's
/// `C` and `D` in Eq. 5) for the suburban/open environment, `docs/model.md`'s
/// default (the paper's desert).
pub const SUBURBAN: (f32, f32) = (4.88, 0.43);
/// Urban preset `(a, b)`.
pub const URBAN: (f32, f32) = (9.61, 0.16);
/// Dense-urban preset `(a, b)`.
pub const DENSE_URBAN: (f32, f32) = (12.08, 0.11);
/// High-rise urban preset `(a, b)`.
pub const HIGH_RISE: (f32, f32) = (27.23, 0.08);

/// Elevation angle in degrees, `theta = (180 / pi) asin(z_U / d)` (paper,
/// below Eq. 5), for altitude `z_m` and 3-D distance `d_m >= z_m`.
#[inline]
pub fn elevation_deg(z_m: f32, d_m: f32) -> f32 {
    (180.0 / core::f32::consts::PI) * libm::asinf((z_m / d_m).min(1.0))
}

/// LoS probability, paper Eq. 5: `P_LoS = 1 / (1 + a exp(-b (theta - a)))`
/// (the paper's `C` appears twice on purpose, `docs/model.md`).
#[inline]
pub fn los_probability(theta_deg: f32, a: f32, b: f32) -> f32 {
    1.0 / (1.0 + a * libm::expf(-b * (theta_deg - a)))
}

/// The LoS/NLoS mixture factor of Eq. 6: `P_LoS + (1 - P_LoS) kappa`, so that
/// `E[|h|^2] = factor * beta_0 d^-alpha`.
#[inline]
pub fn expected_fade(p_los: f32, kappa: f32) -> f32 {
    p_los + (1.0 - p_los) * kappa
}

/// Expected channel gain, paper Eq. 6 in linear units:
/// `(P_LoS + (1 - P_LoS) kappa) beta_0 d^-alpha`.
#[inline]
pub fn expected_gain(p_los: f32, kappa: f32, beta0: f32, d_m: f32, alpha: f32) -> f32 {
    expected_fade(p_los, kappa) * beta0 / libm::powf(d_m, alpha)
}

/// One random fade for the `random` channel mode: LoS with probability
/// `p_los` (factor 1) or NLoS (factor `kappa`), times a Rayleigh
/// small-scale power `|h~|^2 ~ Exp(1)` (paper Eq. 3-4). Its mean is
/// [`expected_fade`].
#[inline]
pub fn random_fade<R: RngCore>(rng: &mut R, p_los: f32, kappa: f32) -> f32 {
    let large = if crate::rng::bernoulli(rng, p_los) {
        1.0
    } else {
        kappa
    };
    large * crate::rng::exponential1(rng)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elevation_at_hand_angles() {
        assert!((elevation_deg(50.0, 50.0) - 90.0).abs() < 1e-4);
        assert!((elevation_deg(50.0, 100.0) - 30.0).abs() < 1e-4);
    }

    #[test]
    fn los_probability_by_hand() {
        // theta = 30 deg (z = 50 m, d = 100 m)
        // urban: 1 / (1 + 9.61 exp(-0.16 (30 - 9.61))) = 1 / (1 + 9.61 * 0.038293) = 0.73099
        let (a, b) = URBAN;
        let p = los_probability(elevation_deg(50.0, 100.0), a, b);
        assert!((p - 0.73099).abs() < 1e-4, "{p}");
        // suburban: 1 / (1 + 4.88 exp(-0.43 * 25.12)) = 1 / (1 + 9.924e-5) = 0.999901
        let (a, b) = SUBURBAN;
        let p = los_probability(30.0, a, b);
        assert!((p - 0.999_901).abs() < 2e-6, "{p}");
        // at theta = a the logistic sits at 1 / (1 + a)
        assert!((los_probability(a, a, b) - 1.0 / (1.0 + a)).abs() < 1e-6);
    }

    #[test]
    fn expected_gain_mixture() {
        assert!((expected_fade(0.73099, 0.2) - (0.73099 + 0.26901 * 0.2)).abs() < 1e-6);
        let g = expected_gain(1.0, 0.2, 6.8074e-4, 50.0, 2.6);
        // 6.8074e-4 / 50^2.6 = 6.8074e-4 / 26 141 = 2.6041e-8
        assert!((g - 2.6041e-8).abs() < 1e-11, "{g}");
    }

    #[test]
    fn random_fade_mean_is_expected_fade() {
        let mut r = crate::rng::seeded(11);
        let n = 200_000;
        let mean: f64 = (0..n)
            .map(|_| random_fade(&mut r, 0.7, 0.2) as f64)
            .sum::<f64>()
            / n as f64;
        let want = expected_fade(0.7, 0.2) as f64;
        assert!((mean - want).abs() < 0.01, "{mean} vs {want}");
    }
}
