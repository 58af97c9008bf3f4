//! A multicopter's horizontal position controller (`motion = "copter"`,
//! `docs/model.md` "Motion"), after ArduPilot's `AC_PosControl` with its
//! default copter parameters.
//!
//! The paper's Eq. 9 moves the UAV by exactly the action each slot (the
//! `ideal` motion). A real copter in GUIDED mode follows position targets
//! through a controller limited in speed, acceleration and jerk, and lags
//! behind large steps (measured against ArduCopter SITL 4.7: 4.4 m behind
//! 3.5 m steps, up to 19.7 m behind 8 m steps, `docs/mavlink.md`). This
//! module is that controller, shared by the MDP ([`crate::Env`] under
//! `motion = "copter"`) and the project's simulated vehicle, so a policy
//! can be trained and scored on the vehicle it will fly.
//!
//! One [`CopterState::step`] of `dt` seconds, for a reference position `p*`
//! moving at the feed-forward velocity `v*`:
//!
//! 1. `v_des = v* + sqrt_controller(p* - p, k_p, a_max)` (the correction
//!    that can still stop in time), its norm capped at `v_max`;
//! 2. `a_des = k_v (v_des - v)`, its norm capped at `a_max`;
//! 3. the acceleration moves towards `a_des` by at most `j_max dt`;
//! 4. `v += a dt` (norm capped at `v_max`), `p += v dt`.
//!
//! `f32` throughout, no allocation; every step is a handful of products and
//! at most two square roots.

/// The controller's limits and gains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CopterLimits {
    /// Horizontal speed limit `v_max` (ArduPilot `WPNAV_SPEED`), m/s.
    pub speed_mps: f32,
    /// Horizontal acceleration limit `a_max` (`WPNAV_ACCEL`), m/s^2.
    pub accel_mps2: f32,
    /// Horizontal jerk limit `j_max` (`PSC_JERK_XY`), m/s^3.
    pub jerk_mps3: f32,
    /// Position gain `k_p` (`PSC_POSXY_P`), 1/s.
    pub pos_gain: f32,
    /// Velocity gain `k_v` (`PSC_VELXY_P`), 1/s.
    pub vel_gain: f32,
}

impl CopterLimits {
    /// ArduCopter's defaults: 10 m/s, 2.5 m/s^2, 5 m/s^3, `k_p` 1, `k_v` 2.
    pub const ARDUCOPTER: CopterLimits = CopterLimits {
        speed_mps: 10.0,
        accel_mps2: 2.5,
        jerk_mps3: 5.0,
        pos_gain: 1.0,
        vel_gain: 2.0,
    };
}

/// ArduPilot's `sqrt_controller`: the speed that closes `error` (m) with
/// gain `p` near the target and, farther out, the speed from which the
/// acceleration `accel` still stops in time.
///
/// `p error` within `accel / p^2`, else `sqrt(2 accel (error - accel / (2 p^2)))`
/// (continuous in value and slope at the joint). `error >= 0`.
///
/// # Examples
///
/// ```
/// use aerocharge_core::motion::sqrt_controller;
/// assert_eq!(sqrt_controller(1.0, 1.0, 2.5), 1.0);
/// // 10 m out at 2.5 m/s^2: sqrt(2 * 2.5 * (10 - 1.25)) = 6.614 m/s
/// assert!((sqrt_controller(10.0, 1.0, 2.5) - 6.6144).abs() < 1e-3);
/// ```
pub fn sqrt_controller(error: f32, p: f32, accel: f32) -> f32 {
    let linear = accel / (p * p);
    if error <= linear {
        p * error
    } else {
        libm::sqrtf(2.0 * accel * (error - 0.5 * linear))
    }
}

/// Scales `v` down to norm `max` when longer.
#[inline]
fn cap(v: [f32; 2], max: f32) -> [f32; 2] {
    let n2 = v[0] * v[0] + v[1] * v[1];
    if n2 > max * max {
        let k = max / libm::sqrtf(n2);
        [v[0] * k, v[1] * k]
    } else {
        v
    }
}

/// The vehicle's horizontal state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CopterState {
    /// Position, m.
    pub pos: [f32; 2],
    /// Velocity, m/s.
    pub vel: [f32; 2],
    /// Acceleration, m/s^2.
    pub acc: [f32; 2],
}

impl CopterState {
    /// At rest at `pos`.
    pub const fn at_rest(pos: [f32; 2]) -> CopterState {
        CopterState {
            pos,
            vel: [0.0; 2],
            acc: [0.0; 2],
        }
    }

    /// One control and integration step of `dt` s towards the reference
    /// position `target` moving at `target_vel` (see the module docs).
    pub fn step(&mut self, lim: &CopterLimits, target: [f32; 2], target_vel: [f32; 2], dt: f32) {
        let e = [target[0] - self.pos[0], target[1] - self.pos[1]];
        let d = libm::sqrtf(e[0] * e[0] + e[1] * e[1]);
        let corr = if d > 1e-6 {
            let s = sqrt_controller(d, lim.pos_gain, lim.accel_mps2) / d;
            [e[0] * s, e[1] * s]
        } else {
            [0.0; 2]
        };
        let v_des = cap(
            [target_vel[0] + corr[0], target_vel[1] + corr[1]],
            lim.speed_mps,
        );
        let a_des = cap(
            [
                lim.vel_gain * (v_des[0] - self.vel[0]),
                lim.vel_gain * (v_des[1] - self.vel[1]),
            ],
            lim.accel_mps2,
        );
        let da = cap(
            [a_des[0] - self.acc[0], a_des[1] - self.acc[1]],
            lim.jerk_mps3 * dt,
        );
        self.acc = [self.acc[0] + da[0], self.acc[1] + da[1]];
        self.vel = cap(
            [
                self.vel[0] + self.acc[0] * dt,
                self.vel[1] + self.acc[1] * dt,
            ],
            lim.speed_mps,
        );
        self.pos = [
            self.pos[0] + self.vel[0] * dt,
            self.pos[1] + self.vel[1] * dt,
        ];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: CopterLimits = CopterLimits::ARDUCOPTER;

    fn speed(s: &CopterState) -> f32 {
        libm::sqrtf(s.vel[0] * s.vel[0] + s.vel[1] * s.vel[1])
    }

    #[test]
    fn sqrt_controller_is_continuous_at_the_joint() {
        let (p, a) = (1.0, 2.5);
        let joint = a / (p * p);
        let below = sqrt_controller(joint - 1e-4, p, a);
        let above = sqrt_controller(joint + 1e-4, p, a);
        assert!((below - above).abs() < 1e-3, "{below} {above}");
        assert_eq!(sqrt_controller(0.0, p, a), 0.0);
    }

    #[test]
    fn never_exceeds_speed_accel_and_jerk() {
        let mut s = CopterState::at_rest([0.0, 0.0]);
        let dt = 0.01;
        let mut prev_acc = s.acc;
        for _ in 0..6000 {
            s.step(&L, [300.0, 100.0], [0.0; 2], dt);
            let a = libm::sqrtf(s.acc[0] * s.acc[0] + s.acc[1] * s.acc[1]);
            let j =
                libm::sqrtf((s.acc[0] - prev_acc[0]).powi(2) + (s.acc[1] - prev_acc[1]).powi(2))
                    / dt;
            assert!(speed(&s) <= L.speed_mps + 1e-4);
            assert!(a <= L.accel_mps2 + 1e-4);
            assert!(j <= L.jerk_mps3 + 1e-2, "{j}");
            prev_acc = s.acc;
        }
        // and it arrives and stops
        assert!((s.pos[0] - 300.0).abs() < 0.05 && (s.pos[1] - 100.0).abs() < 0.05);
        assert!(speed(&s) < 0.05);
    }

    #[test]
    fn a_long_leg_cruises_at_the_speed_limit() {
        let mut s = CopterState::at_rest([0.0, 0.0]);
        let mut top = 0.0f32;
        for _ in 0..3000 {
            s.step(&L, [400.0, 0.0], [0.0; 2], 0.01);
            top = top.max(speed(&s));
        }
        assert!((top - 10.0).abs() < 1e-3, "{top}");
    }

    #[test]
    fn feed_forward_tracks_a_ramp_closely() {
        // a reference moving at 5 m/s along x, followed for 30 s: with the
        // velocity fed forward the lag stays small; without it, the
        // controller chases with the sqrt controller's lag
        let run = |ff: bool| {
            let mut s = CopterState::at_rest([0.0, 0.0]);
            let dt = 0.01;
            let mut t = 0.0f32;
            for _ in 0..3000 {
                t += dt;
                let v = if ff { [5.0, 0.0] } else { [0.0; 2] };
                s.step(&L, [5.0 * t, 0.0], v, dt);
            }
            5.0 * t - s.pos[0]
        };
        let (with, without) = (run(true), run(false));
        assert!(with.abs() < 0.1, "{with}");
        // chasing at 5 m/s: sqrt(2 a (e - a/2)) = 5 gives e = 6.25 m
        assert!((without - 6.25).abs() < 0.1, "{without}");
    }
}
