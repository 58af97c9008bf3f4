//! Wireless power transfer: Friis downlink and nonlinear energy harvesting
//! (paper Eq. 1-2, `docs/model.md` "WPT" and "Harvest-then-transmit").
//!
//! The linear forms ([`received_power_w`], [`Harvester::harvested_w`]) follow
//! the paper's equations literally; the dB forms ([`path_loss_db`],
//! [`Harvester::harvested_dbm`]) are what the environment computes, and the
//! tests hold the two together.

use crate::units::{dbm_to_w, lin_to_db, w_to_dbm};

/// Speed of light, in m/s, as `docs/model.md` rounds it: its wavelength
/// `lambda = c / f = 0.32787 m` at 915 MHz implies `c = 3e8` (the exact
/// 299 792 458 m/s would give 0.32764 m and `beta_0` 0.006 dB lower).
pub const SPEED_OF_LIGHT: f32 = 3.0e8;

/// Carrier wavelength `lambda = c / f`, in m (`docs/model.md`: 0.32787 m at 915 MHz).
#[inline]
pub fn wavelength_m(carrier_hz: f32) -> f32 {
    SPEED_OF_LIGHT / carrier_hz
}

/// Reference gain `beta_0 = G_T G_R lambda^2 / (4 pi)^2` (linear), the Friis
/// constant of Eq. 1 and the reference gain of Eq. 4 (`docs/model.md`: one carrier,
/// one antenna pair, so both links share it; -31.67 dB at the defaults).
#[inline]
pub fn reference_gain(gain_tx: f32, gain_rx: f32, wavelength_m: f32) -> f32 {
    let four_pi = 4.0 * core::f32::consts::PI;
    gain_tx * gain_rx * wavelength_m * wavelength_m / (four_pi * four_pi)
}

/// Path loss `10 log10(d^alpha)` in dB from the *squared* distance `d2` (m^2):
/// `10 log10(d^alpha) = 5 alpha log10(d^2)`, which spares a square root.
#[inline]
pub fn path_loss_db(d2: f32, alpha: f32) -> f32 {
    5.0 * alpha * libm::log10f(d2)
}

/// Received RF power, paper Eq. 1 in linear units:
/// `P_R = P_U beta_0 / d^alpha`, in W.
#[inline]
pub fn received_power_w(p_u_w: f32, beta0: f32, d_m: f32, alpha: f32) -> f32 {
    p_u_w * beta0 / libm::powf(d_m, alpha)
}

/// The distance at which `P_R` falls to `p_min_w` for a transmit power
/// `p_u_w`: `d = (P_U beta_0 / P_min)^(1 / alpha)`, in m. `docs/model.md` fixes the
/// default `D_max = 72 m` this way (72.2 m at 10 W and -40 dBm).
#[inline]
pub fn coverage_distance_m(p_u_w: f32, beta0: f32, alpha: f32, p_min_w: f32) -> f32 {
    libm::powf(p_u_w * beta0 / p_min_w, 1.0 / alpha)
}

/// The rectifier: paper Eq. 2 with `docs/model.md`'s efficiency polynomial.
///
/// `P_H = 0` below `P_min`; `eta(P_R) P_R` between `P_min` and `P_max`; and
/// the saturation constant `eta(P_max) P_max` above, where
/// `eta(x) = c0 + c1 x + c2 x^2` in `x = P_R` in dBm, clamped to `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Harvester {
    p_min_dbm: f32,
    p_max_dbm: f32,
    eta: [f32; 3],
    saturation_dbm: f32,
}

impl Harvester {
    /// A rectifier with activation threshold `p_min_dbm`, saturation
    /// `p_max_dbm` and efficiency polynomial coefficients `eta = [c0, c1, c2]`.
    pub fn new(p_min_dbm: f32, p_max_dbm: f32, eta: [f32; 3]) -> Self {
        let mut h = Harvester {
            p_min_dbm,
            p_max_dbm,
            eta,
            saturation_dbm: 0.0,
        };
        h.saturation_dbm = p_max_dbm + lin_to_db(h.efficiency(p_max_dbm));
        h
    }

    /// Conversion efficiency `eta(x)` at input power `x` dBm, by Horner's rule,
    /// clamped to `[0, 1]` (`docs/model.md`: 5 % at -40 dBm, 40 % at -20 dBm,
    /// 60 % at 0 dBm with the defaults).
    #[inline]
    pub fn efficiency(&self, x_dbm: f32) -> f32 {
        let [c0, c1, c2] = self.eta;
        (c0 + x_dbm * (c1 + x_dbm * c2)).clamp(0.0, 1.0)
    }

    /// Harvested DC power in dBm for a received power `p_r_dbm`, or `None`
    /// when the BLS harvests nothing (below `P_min`, or zero efficiency).
    /// Eq. 2 in the dB domain: `P_H[dBm] = x + 10 log10(eta(x))`.
    #[inline]
    pub fn harvested_dbm(&self, p_r_dbm: f32) -> Option<f32> {
        if p_r_dbm.is_nan() || p_r_dbm < self.p_min_dbm {
            return None;
        }
        let out = if p_r_dbm >= self.p_max_dbm {
            self.saturation_dbm
        } else {
            p_r_dbm + lin_to_db(self.efficiency(p_r_dbm))
        };
        // eta = 0 gives -inf: nothing harvested.
        if out > f32::NEG_INFINITY {
            Some(out)
        } else {
            None
        }
    }

    /// Harvested DC power in W for a received power `p_r_w` W: Eq. 2 as the
    /// paper writes it, in linear units (the reference for
    /// [`Harvester::harvested_dbm`]).
    pub fn harvested_w(&self, p_r_w: f32) -> f32 {
        let x = w_to_dbm(p_r_w);
        if x.is_nan() || x < self.p_min_dbm {
            0.0
        } else if x < self.p_max_dbm {
            self.efficiency(x) * p_r_w
        } else {
            self.efficiency(self.p_max_dbm) * dbm_to_w(self.p_max_dbm)
        }
    }
}

/// The BLS's uplink transmit power under harvest-then-transmit
/// (`docs/model.md`): it spends in `(1 - tau) t_d` what it harvested in `tau t_d`,
/// so `p_i = P_H tau / (1 - tau)` (W).
#[inline]
pub fn uplink_power_w(p_h_w: f32, tau: f32) -> f32 {
    p_h_w * tau / (1.0 - tau)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn default_harvester() -> Harvester {
        Harvester::new(-40.0, 0.0, [0.60, 0.00625, -1.875e-4])
    }

    #[test]
    fn wavelength_and_reference_gain() {
        let lambda = wavelength_m(915e6);
        assert!((lambda - 0.32787).abs() < 1e-5, "{lambda}");
        let beta0 = reference_gain(1.0, 1.0, lambda);
        // (0.32787 / (4 pi))^2 = 6.8074e-4 = -31.67 dB
        assert!((beta0 - 6.8074e-4).abs() < 1e-7, "{beta0}");
        assert!((lin_to_db(beta0) + 31.67).abs() < 0.005);
    }

    #[test]
    fn efficiency_at_model_points() {
        let h = default_harvester();
        assert!((h.efficiency(-40.0) - 0.05).abs() < 1e-6);
        assert!((h.efficiency(-20.0) - 0.40).abs() < 1e-6);
        assert!((h.efficiency(0.0) - 0.60).abs() < 1e-6);
        // clamped: far below the fitted range the polynomial is negative
        assert_eq!(h.efficiency(-100.0), 0.0);
    }

    #[test]
    fn harvested_piecewise() {
        let h = default_harvester();
        assert_eq!(h.harvested_w(0.99e-7), 0.0);
        assert!(h.harvested_dbm(-40.01).is_none());
        // at P_min: 5 % of 1e-7 W
        assert!((h.harvested_w(1e-7) - 5e-9).abs() < 1e-12);
        // -20 dBm = 1e-5 W at 40 %
        assert!((h.harvested_w(1e-5) - 4e-6).abs() < 1e-10);
        // saturation: eta(P_max) P_max = 0.6 mW, whatever comes in above
        assert!((h.harvested_w(1e-3) - 6e-4).abs() < 1e-9);
        assert!((h.harvested_w(5.0) - 6e-4).abs() < 1e-9);
        let sat = h.harvested_dbm(10.0).unwrap();
        assert!((dbm_to_w(sat) - 6e-4).abs() < 1e-8);
    }

    #[test]
    fn db_and_linear_forms_agree() {
        let h = default_harvester();
        for i in 0..=50 {
            let x = -45.0 + i as f32;
            let lin = h.harvested_w(dbm_to_w(x));
            let db = h.harvested_dbm(x).map(dbm_to_w).unwrap_or(0.0);
            assert!(
                (lin - db).abs() <= 1e-4 * lin.max(1e-12),
                "{x}: {lin} vs {db}"
            );
        }
    }

    #[test]
    fn d_max_where_p_r_reaches_p_min_at_10_w() {
        let beta0 = reference_gain(1.0, 1.0, wavelength_m(915e6));
        let d = coverage_distance_m(10.0, beta0, 2.6, 1e-7);
        // 26 log10 d = 40 - 31.67 + 40  =>  d = 72.2 m
        assert!((d - 72.2).abs() < 0.1, "{d}");
        let p_r = received_power_w(10.0, beta0, d, 2.6);
        assert!((p_r - 1e-7).abs() < 1e-11);
        // dB path loss agrees with the linear form
        let pl = path_loss_db(d * d, 2.6);
        assert!((w_to_dbm(10.0) + lin_to_db(beta0) - pl - w_to_dbm(p_r)).abs() < 1e-3);
    }

    #[test]
    fn uplink_power_split() {
        assert_eq!(uplink_power_w(2e-6, 0.5), 2e-6);
        assert!((uplink_power_w(1e-6, 0.25) - 1e-6 / 3.0).abs() < 1e-12);
    }
}
