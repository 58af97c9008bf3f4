//! Decibel conversions.
//!
//! All in `f32` through `libm`. `dBm` is decibels relative to 1 mW, so
//! `P[dBm] = 10 log10(P[W]) + 30`.

/// `ln(10) / 10`: turns a dB value into the exponent of `e`.
const LN10_OVER_10: f32 = core::f32::consts::LN_10 / 10.0;

/// `10^(db / 10)`: a power ratio from decibels.
#[inline]
pub fn db_to_lin(db: f32) -> f32 {
    libm::expf(db * LN10_OVER_10)
}

/// `10 log10(x)`: decibels from a power ratio (`-inf` for 0).
#[inline]
pub fn lin_to_db(x: f32) -> f32 {
    10.0 * libm::log10f(x)
}

/// Watts from dBm.
#[inline]
pub fn dbm_to_w(dbm: f32) -> f32 {
    db_to_lin(dbm - 30.0)
}

/// dBm from watts.
#[inline]
pub fn w_to_dbm(w: f32) -> f32 {
    lin_to_db(w) + 30.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_points() {
        assert!((w_to_dbm(1.0) - 30.0).abs() < 1e-5);
        assert!((w_to_dbm(10.0) - 40.0).abs() < 1e-5);
        assert!((dbm_to_w(-40.0) - 1e-7).abs() < 1e-12);
        assert!((dbm_to_w(-110.0) - 1e-14).abs() < 1e-19);
        assert!((db_to_lin(3.0103) - 2.0).abs() < 1e-4);
    }

    #[test]
    fn round_trip() {
        for i in -150..60 {
            let dbm = i as f32;
            let back = w_to_dbm(dbm_to_w(dbm));
            assert!((back - dbm).abs() < 1e-3, "{dbm} -> {back}");
        }
    }
}
