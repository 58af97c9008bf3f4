//! A multicopter's horizontal position controller (`motion = "copter"`,
//! `docs/model.md` "Motion"), after ArduPilot's `AC_PosControl` with its
//! default copter parameters.
//!
//! The paper's Eq. 9 moves the UAV by exactly the action each slot (the
//! `ideal` motion). A real copter in GUIDED mode follows position targets
//! through a controller limited in speed, acceleration and jerk, and lags
//! behind large steps (against ArduCopter SITL 4.7, `docs/mavlink.md`:
//! 26.4 m behind targets stepping 8 m a slot, at each slot's end, without
//! the velocity feed-forward; 0.20 m with it). This
//! module is that controller, shared by the MDP ([`crate::Env`] under
//! `motion = "copter"`) and the project's simulated vehicle, so a policy
//! can be trained and scored on the vehicle it will fly.
//!
//! One [`CopterState::step`] of `dt` seconds, for a reference position `p*`
//! moving at the feed-forward velocity `v*`, as ArduPilot's
//! `shape_pos_vel_accel_xy` and `shape_vel_accel_xy` shape the position
//! controller's desired trajectory (`libraries/AP_Math/control.cpp`,
//! ArduCopter 4.7.0-dev, which the vehicle then tracks closely):
//!
//! 1. `v_des = v* + sqrt_controller(p* - p, k_p, a_max / 2)` (the correction
//!    that can still stop in time at *half* the acceleration limit, as
//!    ArduPilot's `accel_tc_max = 0.5 accel_max`), the correction and the
//!    sum each capped at `v_max`;
//! 2. `a_des = sqrt_controller(v_des - v, k_v, j_max)` (the velocity loop is
//!    itself a square-root controller, limited by the jerk), capped at
//!    `a_max` with the cross-track part kept to at least `a_max / sqrt 2`
//!    when the along-track part dominates ([`limit_accel_corner`]);
//! 3. the acceleration moves towards `a_des` by at most `j_max dt`;
//! 4. `p += v dt + a dt^2 / 2`, `v += a dt`.
//!
//! Each square-root controller is clamped to `error / dt`, so that no step
//! overshoots its error. ArduPilot derives the gains from the limits,
//! `k_p = j_max / (2 a_max)` and `k_v = j_max / a_max`: 1 and 2 /s for its
//! defaults, the defaults here.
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

/// [`sqrt_controller`] with ArduPilot's last-step clamp: at most
/// `error / dt`, the rate that closes the error within the step.
#[inline]
fn sqrt_controller_dt(error: f32, p: f32, accel: f32, dt: f32) -> f32 {
    sqrt_controller(error, p, accel).min(error / dt)
}

/// `v` scaled to norm `r(|v|)`, the norm-shaping of a vector error through a
/// scalar controller; zero for a zero vector.
#[inline]
fn shaped(v: [f32; 2], r: impl Fn(f32) -> f32) -> [f32; 2] {
    let n = libm::sqrtf(v[0] * v[0] + v[1] * v[1]);
    if n > 0.0 {
        let k = r(n) / n;
        [v[0] * k, v[1] * k]
    } else {
        [0.0; 2]
    }
}

/// ArduPilot's corner limit of the correcting acceleration `a` to norm
/// `a_max`, with `dir` the desired velocity (the along-track direction):
/// where the along-track part dominates, the cross-track part is capped at
/// `a_max / sqrt 2` first and the along-track part gets what is left, so
/// that a turn keeps its authority; otherwise (or with no direction) a plain
/// norm cap.
pub fn limit_accel_corner(dir: [f32; 2], a: [f32; 2], a_max: f32) -> [f32; 2] {
    let n2 = dir[0] * dir[0] + dir[1] * dir[1];
    if n2 <= 0.0 {
        return cap(a, a_max);
    }
    let inv = 1.0 / libm::sqrtf(n2);
    let u = [dir[0] * inv, dir[1] * inv];
    let along = u[0] * a[0] + u[1] * a[1];
    let cross = [a[0] - u[0] * along, a[1] - u[1] * along];
    let cross2 = cross[0] * cross[0] + cross[1] * cross[1];
    if along * along <= cross2 {
        return cap(a, a_max);
    }
    let cross = cap(cross, core::f32::consts::FRAC_1_SQRT_2 * a_max);
    let left = (a_max * a_max - (cross[0] * cross[0] + cross[1] * cross[1])).max(0.0);
    let lim = libm::sqrtf(left);
    let along = along.clamp(-lim, lim);
    [cross[0] + u[0] * along, cross[1] + u[1] * along]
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
        // 1. position error -> velocity correction at half the acceleration
        let e = [target[0] - self.pos[0], target[1] - self.pos[1]];
        let half_a = 0.5 * lim.accel_mps2;
        let corr = cap(
            shaped(e, |d| sqrt_controller_dt(d, lim.pos_gain, half_a, dt)),
            lim.speed_mps,
        );
        let v_des = cap(
            [target_vel[0] + corr[0], target_vel[1] + corr[1]],
            lim.speed_mps,
        );
        // 2. velocity error -> acceleration, jerk as its second-order limit
        let ve = [v_des[0] - self.vel[0], v_des[1] - self.vel[1]];
        let a_des = limit_accel_corner(
            v_des,
            shaped(ve, |d| {
                sqrt_controller_dt(d, lim.vel_gain, lim.jerk_mps3, dt)
            }),
            lim.accel_mps2,
        );
        // 3. jerk limit
        let da = cap(
            [a_des[0] - self.acc[0], a_des[1] - self.acc[1]],
            lim.jerk_mps3 * dt,
        );
        self.acc = [self.acc[0] + da[0], self.acc[1] + da[1]];
        // 4. integration (`update_pos_vel_accel_xy`)
        let h = 0.5 * dt * dt;
        self.pos = [
            self.pos[0] + self.vel[0] * dt + self.acc[0] * h,
            self.pos[1] + self.vel[1] * dt + self.acc[1] * h,
        ];
        self.vel = [
            self.vel[0] + self.acc[0] * dt,
            self.vel[1] + self.acc[1] * dt,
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
    fn the_corner_limit_by_hand() {
        let close =
            |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5;
        // along-track dominates: the cross-track 1 stays (below 2.5 / sqrt 2
        // = 1.768), the along-track part gets sqrt(2.5^2 - 1) = 2.2913
        let a = limit_accel_corner([3.0, 0.0], [5.0, 1.0], 2.5);
        assert!(close(a, [2.291_288, 1.0]), "{a:?}");
        // a large cross-track part is cut to 1.768 first
        let a = limit_accel_corner([1.0, 0.0], [9.0, 4.0], 2.5);
        assert!(close(a, [1.767_767, 1.767_767]), "{a:?}");
        // cross-track dominates, or no direction: a plain norm cap
        let a = limit_accel_corner([1.0, 0.0], [3.0, 4.0], 2.5);
        assert!(close(a, [1.5, 2.0]), "{a:?}");
        let a = limit_accel_corner([0.0, 0.0], [6.0, 8.0], 2.5);
        assert!(close(a, [1.5, 2.0]), "{a:?}");
        // within the limit: unchanged
        assert_eq!(limit_accel_corner([1.0, 0.0], [1.0, 0.5], 2.5), [1.0, 0.5]);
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
        // chasing at 5 m/s on half the acceleration, a' = 1.25 m/s^2:
        // sqrt(2 a' (e - a' / 2)) = 5 gives e = 10.625 m (the whole 2.5 m/s^2
        // would give 6.25 m, ArduPilot's real lag is the former)
        assert!((without - 10.625).abs() < 0.1, "{without}");
    }
}
