//! UAV propulsion and charging energy (paper Eq. 9-11; Zeng, Xu and Zhang,
//! "Energy minimization for wireless communication with rotary-wing UAV",
//! 2019; `docs/model.md` "UAV motion and energy").

/// Rotary-wing propulsion power model with its constants hoisted.
///
/// `P(v) = P0 (1 + 3 v^2 / U_tip^2)
///       + Pi (sqrt(1 + v^4 / (4 v0^4)) - v^2 / (2 v0^2))^(1/2)
///       + 0.5 d0 rho s A v^3`  (W, `v` in m/s).
///
/// With `w = v^2 / (2 v0^2)` the induced term is
/// `Pi sqrt(sqrt(1 + w^2) - w) = Pi / sqrt(sqrt(1 + w^2) + w)`; the second
/// form has no cancellation at high speed and is what [`Propulsion::power_w`]
/// computes. The blade-profile and parasite terms are one Horner polynomial
/// in `v`: `P0 + v^2 (3 P0 / U_tip^2 + (0.5 d0 rho s A) v)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Propulsion {
    p0: f32,
    pi: f32,
    profile_k: f32,
    parasite_k: f32,
    inv_2v0sq: f32,
}

/// Physical constants of [`Propulsion`] (`docs/model.md` defaults in
/// [`PropulsionParams::DEFAULT`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PropulsionParams {
    /// Blade profile power in hover `P0`, W.
    pub p0_w: f32,
    /// Induced power in hover `Pi`, W.
    pub pi_w: f32,
    /// Rotor blade tip speed `U_tip`, m/s.
    pub u_tip_mps: f32,
    /// Mean rotor induced velocity in hover `v0`, m/s.
    pub v0_mps: f32,
    /// Fuselage drag ratio `d0`.
    pub d0: f32,
    /// Air density `rho`, kg/m^3.
    pub rho: f32,
    /// Rotor solidity `s`.
    pub solidity: f32,
    /// Rotor disc area `A`, m^2.
    pub rotor_area_m2: f32,
}

impl PropulsionParams {
    /// `docs/model.md`'s values (Zeng et al. 2019, Table I).
    pub const DEFAULT: PropulsionParams = PropulsionParams {
        p0_w: 79.86,
        pi_w: 88.63,
        u_tip_mps: 120.0,
        v0_mps: 4.03,
        d0: 0.6,
        rho: 1.225,
        solidity: 0.05,
        rotor_area_m2: 0.503,
    };
}

impl Propulsion {
    /// Hoists the model's constants.
    pub fn new(p: &PropulsionParams) -> Self {
        Propulsion {
            p0: p.p0_w,
            pi: p.pi_w,
            profile_k: 3.0 * p.p0_w / (p.u_tip_mps * p.u_tip_mps),
            parasite_k: 0.5 * p.d0 * p.rho * p.solidity * p.rotor_area_m2,
            inv_2v0sq: 1.0 / (2.0 * p.v0_mps * p.v0_mps),
        }
    }

    /// Propulsion power `P(v)` in W at horizontal speed `v_mps` >= 0.
    #[inline]
    pub fn power_w(&self, v_mps: f32) -> f32 {
        let v2 = v_mps * v_mps;
        let w = v2 * self.inv_2v0sq;
        let induced = self.pi / libm::sqrtf(libm::sqrtf(1.0 + w * w) + w);
        self.p0 + v2 * (self.profile_k + self.parasite_k * v_mps) + induced
    }

    /// Propulsion energy of one slot, paper Eq. 10: `E_P = P(v) t_d` with
    /// `v = ||(a_x, a_y)|| / t_d` for the displacement actually flown.
    #[inline]
    pub fn slot_energy_j(&self, dx_m: f32, dy_m: f32, slot_s: f32) -> f32 {
        let v = libm::sqrtf(dx_m * dx_m + dy_m * dy_m) / slot_s;
        self.power_w(v) * slot_s
    }

    /// The speed in `(0, v_max]` that minimises energy per metre, `P(v) / v`
    /// (the "maximum-range" speed), by golden-section search (`P(v) / v` is
    /// unimodal on `v > 0` for this model). 60 iterations shrink the bracket
    /// by `0.618^60 ~ 3e-13`, far below `f32` resolution.
    pub fn min_energy_per_metre_speed(&self, v_max_mps: f32) -> f32 {
        let f = |v: f32| self.power_w(v) / v;
        let g = 0.618_034_f32;
        let (mut a, mut b) = (1e-3f32, v_max_mps);
        let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
        let (mut fc, mut fd) = (f(c), f(d));
        for _ in 0..60 {
            if fc < fd {
                b = d;
                d = c;
                fd = fc;
                c = b - g * (b - a);
                fc = f(c);
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + g * (b - a);
                fd = f(d);
            }
        }
        0.5 * (a + b)
    }
}

/// UAV energy spent on charging in one slot (`docs/model.md`; the paper's
/// undefined `E^C`): `E_C = P_U tau t_d / eta_amp`, J.
#[inline]
pub fn charging_energy_j(p_u_w: f32, tau: f32, slot_s: f32, amp_efficiency: f32) -> f32 {
    p_u_w * tau * slot_s / amp_efficiency
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn model() -> Propulsion {
        Propulsion::new(&PropulsionParams::DEFAULT)
    }

    /// The paper's formula exactly as written, in f64, as the reference.
    fn literal(v: f64) -> f64 {
        let (p0, pi, u, v0) = (79.86, 88.63, 120.0, 4.03f64);
        p0 * (1.0 + 3.0 * v * v / (u * u))
            + pi * ((1.0 + v.powi(4) / (4.0 * v0.powi(4))).sqrt() - v * v / (2.0 * v0 * v0)).sqrt()
            + 0.5 * 0.6 * 1.225 * 0.05 * 0.503 * v.powi(3)
    }

    #[test]
    fn model_check_values() {
        let m = model();
        assert!(
            (m.power_w(0.0) - 168.49).abs() < 0.005,
            "{}",
            m.power_w(0.0)
        );
        assert!(
            (m.power_w(10.0) - 126.03).abs() < 0.005,
            "{}",
            m.power_w(10.0)
        );
        assert!(
            (m.power_w(20.0) - 178.30).abs() < 0.005,
            "{}",
            m.power_w(20.0)
        );
    }

    #[test]
    fn stable_form_matches_literal() {
        let m = model();
        for i in 0..=300 {
            let v = i as f32 * 0.1;
            let want = literal(v as f64);
            assert!(((m.power_w(v) as f64) - want).abs() < 1e-4 * want, "{v}");
        }
    }

    #[test]
    fn slot_energy_and_charging() {
        let m = model();
        // 12 m x, 16 m y in 1 s = 20 m/s
        assert!((m.slot_energy_j(12.0, 16.0, 1.0) - 178.30).abs() < 0.005);
        // 2 s slot, 20 m = 10 m/s for 2 s
        assert!((m.slot_energy_j(20.0, 0.0, 2.0) - 2.0 * 126.03).abs() < 0.01);
        assert_eq!(charging_energy_j(10.0, 0.5, 1.0, 1.0), 5.0);
        assert_eq!(charging_energy_j(10.0, 0.5, 1.0, 0.5), 10.0);
    }

    #[test]
    fn max_range_speed_is_a_minimum() {
        let m = model();
        let v = m.min_energy_per_metre_speed(40.0);
        let f = |v: f32| m.power_w(v) / v;
        assert!(v > 5.0 && v < 40.0, "{v}");
        assert!(f(v) <= f(v - 0.5) && f(v) <= f(v + 0.5));
        // a cap below the optimum binds
        assert!((m.min_energy_per_metre_speed(8.0) - 8.0).abs() < 1e-3);
    }

    proptest! {
        #[test]
        fn power_positive(v in 0.0f32..100.0) {
            let p = model().power_w(v);
            prop_assert!(p.is_finite() && p > 0.0);
        }
    }
}
