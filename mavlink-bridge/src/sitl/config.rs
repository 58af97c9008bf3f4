//! The vehicle's settings: dynamics, ArduCopter's parameters, faults to
//! inject, and their validation.

use super::*;

/// How the simulated vehicle moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Dynamics {
    /// ArduCopter's position controller with its default parameters
    /// ([`CopterParams`]), as a real ArduPilot SITL flew (`docs/mavlink.md`):
    /// the `ardupilot` flavour's default.
    Copter,
    /// An agile point (`max_speed_mps` 30, `max_accel_mps2` 40, `k_p` 6) that
    /// tracks a slot's step within the slot: the `px4` flavour's default, and
    /// the explicit option for tests of the link rather than of the vehicle.
    Agile,
}

impl std::str::FromStr for Dynamics {
    type Err = crate::bridge::UnknownChoice;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "copter" => Ok(Dynamics::Copter),
            "agile" => Ok(Dynamics::Agile),
            _ => Err(crate::bridge::UnknownChoice {
                what: "dynamics",
                found: s.to_owned(),
                expected: "`copter` or `agile`",
            }),
        }
    }
}

/// ArduCopter's parameters (4.x defaults, their names in brackets) that
/// [`Dynamics::Copter`] follows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CopterParams {
    /// Horizontal controller: `WPNAV_SPEED` 10 m/s, `WPNAV_ACCEL` 2.5 m/s^2,
    /// `PSC_JERK_XY` 5 m/s^3, `PSC_POSXY_P` 1, `PSC_VELXY_P` 2.
    pub horizontal: CopterLimits,
    /// Climb rate limit (`WPNAV_SPEED_UP`), m/s [2.5].
    pub climb_mps: f32,
    /// Descent rate limit above `land_alt_low_m` (`WPNAV_SPEED_DN`), m/s [1.5].
    pub descent_mps: f32,
    /// Vertical acceleration limit (`WPNAV_ACCEL_Z`), m/s^2 [1].
    pub accel_z_mps2: f32,
    /// Vertical position gain (`PSC_POSZ_P`), 1/s [1].
    pub pos_z_gain: f32,
    /// Final descent rate below `land_alt_low_m` (`LAND_SPEED`), m/s [0.5].
    pub land_speed_mps: f32,
    /// Altitude of the slow final descent (`LAND_ALT_LOW`), m [10].
    pub land_alt_low_m: f32,
    /// Loiter above home before RTL's descent (`RTL_LOIT_TIME`), s [5].
    pub rtl_loiter_s: f64,
    /// Lowest altitude RTL returns at (`RTL_ALT`), m [15].
    pub rtl_alt_m: f32,
    /// From NAV_TAKEOFF to the climb (motor spool-up, take-off ramp), s [2].
    pub takeoff_delay_s: f64,
    /// From touchdown to the land detector's disarm, s [1].
    pub disarm_delay_s: f64,
    /// LOITER's descent with no pilot on the throttle, or the stick low
    /// (`PILOT_SPEED_DN`, 0 meaning `PILOT_SPEED_UP`), m/s [2.5]: what a
    /// real ArduCopter SITL did after `--on-signal loiter` (it touched down
    /// and disarmed where it was).
    pub pilot_speed_dn_mps: f32,
    /// BRAKE's deceleration limit (`BRAKE_MODE_DECEL_RATE`), m/s^2 [7.5].
    pub brake_decel_mps2: f32,
}

impl Default for CopterParams {
    fn default() -> Self {
        CopterParams {
            horizontal: CopterLimits::ARDUCOPTER,
            climb_mps: 2.5,
            descent_mps: 1.5,
            accel_z_mps2: 1.0,
            pos_z_gain: 1.0,
            land_speed_mps: 0.5,
            land_alt_low_m: 10.0,
            rtl_loiter_s: 5.0,
            rtl_alt_m: 15.0,
            takeoff_delay_s: 2.0,
            disarm_delay_s: 1.0,
            pilot_speed_dn_mps: 2.5,
            brake_decel_mps2: 7.5,
        }
    }
}

/// The simulated vehicle's settings. Defaults in brackets.
#[derive(Clone, Debug)]
pub struct SitlConfig {
    /// Which autopilot to imitate.
    pub flavour: Autopilot,
    /// How the vehicle moves [`Dynamics::Copter`; [`SitlConfig::for_flavour`]
    /// gives PX4 [`Dynamics::Agile`]].
    pub dynamics: Dynamics,
    /// The copter's parameters (with [`Dynamics::Copter`]).
    pub copter: CopterParams,
    /// Seconds after boot before the EKF navigates on GPS, s [40, as
    /// ArduPilot SITL's first LOCAL_POSITION_NED at 41.4-41.7 s]: until then
    /// no position is sent, arming fails its pre-arm check, and STATUSTEXT
    /// tells the progress ("GPS 1: detected" at a quarter, "EKF3 IMU0 origin
    /// set" at half, "EKF3 IMU0 is using GPS" at the end). 0 for quick tests.
    pub ready_delay_s: f64,
    /// Boot already flying at this altitude (m), armed, in the mission mode,
    /// ready: a vehicle that a bridge re-attaches to [none].
    pub start_airborne_m: Option<f32>,
    /// The BLS field and slot timing [`Scenario::default`].
    pub scenario: Scenario,
    /// Episode seed of the BLS field (as `aerocharge evaluate --seed`) [0].
    pub seed: u64,
    /// Area coordinates of home (where it takes off), m [the scenario's
    /// `uav_start_m`].
    pub origin_m: Option<[f32; 2]>,
    /// How far the area is turned, degrees counter-clockwise from east, as
    /// the bridge's `heading_deg` [0].
    pub heading_deg: f32,
    /// Home's position in the vehicle's local NED frame (north, east, down),
    /// m [0, 0, 0]: where the EKF origin lies against home. ArduPilot keeps
    /// the EKF origin where GPS first locked and moves home to where the
    /// vehicle arms, so the two differ when it was carried after boot.
    /// Positions go out and setpoints come in relative to the origin,
    /// `HOME_POSITION` reports home, and home is where it takes off, returns
    /// and lands.
    pub home_ned_m: [f32; 3],
    /// Answers `MAV_CMD_REQUEST_MESSAGE` for HOME_POSITION and sends it at
    /// arming [true]; false: an older autopilot that refuses the request
    /// (`MAV_RESULT_UNSUPPORTED`) and never sends it.
    pub home_position: bool,
    /// Simulated seconds per wall second [1].
    pub speedup: f64,
    /// Probability that a message (either direction) is lost [0].
    pub drop: f32,
    /// Probability that line noise follows an outbound message [0]: random
    /// bytes, frames with unknown message ids, and CRC-valid frames that do
    /// not decode (an invalid enum), all of which the peer must skip.
    pub noise: f32,
    /// Added one-way latency, s [0].
    pub latency_s: f64,
    /// Link blackout `[start, end)`, s after the episode start `t0`.
    pub blackout: Option<(f64, f64)>,
    /// A "pilot" takes over this many seconds after `t0`: LOITER (PX4
    /// AUTO.LOITER), sticks held, so that it holds its altitude.
    pub pilot_takeover_s: Option<f64>,
    /// Seed of the fault injector [1].
    pub fault_seed: u64,
    /// Horizontal speed limit, m/s [30]: the rotary-wing model's speed
    /// range; one slot of the MDP may ask for up to `sqrt(2) 20 m` per second.
    pub max_speed_mps: f32,
    /// Horizontal acceleration limit, m/s^2 [40].
    pub max_accel_mps2: f32,
    /// Position-loop gain `k_p`, 1/s [6].
    pub position_gain: f32,
    /// Climb rate limit, m/s [5].
    pub climb_mps: f32,
    /// Descent rate limit, m/s [3].
    pub descent_mps: f32,
    /// Seconds after boot during which pre-arm checks fail [2].
    pub prearm_s: f64,
    /// Physics rate, Hz [200].
    pub physics_hz: f64,
    /// Give up after this many simulated seconds [1200].
    pub max_time_s: f64,
}

impl SitlConfig {
    /// The defaults for `flavour`: ArduPilot flies [`Dynamics::Copter`], PX4
    /// (not measured against a real PX4) [`Dynamics::Agile`].
    pub fn for_flavour(flavour: Autopilot) -> SitlConfig {
        SitlConfig {
            flavour,
            dynamics: match flavour {
                Autopilot::ArduPilot => Dynamics::Copter,
                Autopilot::Px4 => Dynamics::Agile,
            },
            ..SitlConfig::default()
        }
    }

    /// The agile vehicle, ready at once: for tests of the link and the
    /// bridge's logic rather than of the vehicle's dynamics.
    pub fn agile(flavour: Autopilot) -> SitlConfig {
        SitlConfig {
            flavour,
            dynamics: Dynamics::Agile,
            ready_delay_s: 0.0,
            ..SitlConfig::default()
        }
    }
}

impl Default for SitlConfig {
    fn default() -> Self {
        SitlConfig {
            flavour: Autopilot::ArduPilot,
            dynamics: Dynamics::Copter,
            copter: CopterParams::default(),
            ready_delay_s: 40.0,
            start_airborne_m: None,
            scenario: Scenario::default(),
            seed: 0,
            origin_m: None,
            heading_deg: 0.0,
            home_ned_m: [0.0; 3],
            home_position: true,
            speedup: 1.0,
            drop: 0.0,
            noise: 0.0,
            latency_s: 0.0,
            blackout: None,
            pilot_takeover_s: None,
            fault_seed: 1,
            max_speed_mps: 30.0,
            max_accel_mps2: 40.0,
            position_gain: 6.0,
            climb_mps: 5.0,
            descent_mps: 3.0,
            prearm_s: 2.0,
            physics_hz: 200.0,
            max_time_s: 1200.0,
        }
    }
}

/// A setting outside its range.
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    /// A field of [`SitlConfig`] is out of range.
    #[error("sitl setting `{field}` = {value}: allowed {allowed}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What it may be.
        allowed: &'static str,
    },
    /// The scenario does not validate.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
}

impl SitlConfig {
    /// Checks every setting, naming the first bad one.
    pub fn validate(&self) -> Result<(), SitlError> {
        let bad = |field, value: String, allowed| {
            Err(SitlError::Config {
                field,
                value,
                allowed,
            })
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.speedup) || self.speedup > 1000.0 {
            return bad("speedup", self.speedup.to_string(), "in (0, 1000]");
        }
        if !(0.0..=1.0).contains(&self.drop) {
            return bad("drop", self.drop.to_string(), "in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.noise) {
            return bad("noise", self.noise.to_string(), "in [0, 1]");
        }
        if !(self.latency_s.is_finite() && (0.0..=10.0).contains(&self.latency_s)) {
            return bad("latency_s", self.latency_s.to_string(), "in [0, 10] s");
        }
        if let Some((a, b)) = self.blackout {
            if !(a.is_finite() && b.is_finite() && 0.0 <= a && a < b) {
                return bad("blackout", format!("{a}..{b}"), "T0..T1 with 0 <= T0 < T1");
            }
        }
        if let Some(t) = self.pilot_takeover_s {
            if !(t.is_finite() && t >= 0.0) {
                return bad("pilot_takeover_s", t.to_string(), ">= 0");
            }
        }
        for (field, v) in [
            ("max_speed_mps", self.max_speed_mps),
            ("max_accel_mps2", self.max_accel_mps2),
            ("position_gain", self.position_gain),
            ("climb_mps", self.climb_mps),
            ("descent_mps", self.descent_mps),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v.to_string(), "> 0");
            }
        }
        let c = &self.copter;
        for (field, v) in [
            ("copter.horizontal.speed_mps", c.horizontal.speed_mps),
            ("copter.horizontal.accel_mps2", c.horizontal.accel_mps2),
            ("copter.horizontal.jerk_mps3", c.horizontal.jerk_mps3),
            ("copter.horizontal.pos_gain", c.horizontal.pos_gain),
            ("copter.horizontal.vel_gain", c.horizontal.vel_gain),
            ("copter.climb_mps", c.climb_mps),
            ("copter.descent_mps", c.descent_mps),
            ("copter.accel_z_mps2", c.accel_z_mps2),
            ("copter.pos_z_gain", c.pos_z_gain),
            ("copter.land_speed_mps", c.land_speed_mps),
            ("copter.pilot_speed_dn_mps", c.pilot_speed_dn_mps),
            ("copter.brake_decel_mps2", c.brake_decel_mps2),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v.to_string(), "> 0");
            }
        }
        for (field, v) in [
            ("copter.rtl_loiter_s", c.rtl_loiter_s),
            ("copter.takeoff_delay_s", c.takeoff_delay_s),
            ("copter.disarm_delay_s", c.disarm_delay_s),
            ("copter.land_alt_low_m", f64::from(c.land_alt_low_m)),
            ("copter.rtl_alt_m", f64::from(c.rtl_alt_m)),
            ("ready_delay_s", self.ready_delay_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v.to_string(), ">= 0");
            }
        }
        if let Some(a) = self.start_airborne_m {
            if !(a.is_finite() && a > 1.0 && a <= 500.0) {
                return bad("start_airborne_m", a.to_string(), "in (1, 500] m");
            }
        }
        if !(self.prearm_s.is_finite() && self.prearm_s >= 0.0) {
            return bad("prearm_s", self.prearm_s.to_string(), ">= 0");
        }
        if !pos(self.physics_hz) || self.physics_hz > 10_000.0 {
            return bad("physics_hz", self.physics_hz.to_string(), "in (0, 10000]");
        }
        if !pos(self.max_time_s) {
            return bad("max_time_s", self.max_time_s.to_string(), "> 0");
        }
        if !(self.heading_deg.is_finite() && self.heading_deg.abs() <= 360.0) {
            return bad(
                "heading_deg",
                self.heading_deg.to_string(),
                "in [-360, 360]",
            );
        }
        if let Some(o) = self.origin_m {
            if !AreaFrame::valid_origin(&self.scenario, o) {
                return bad("origin_m", format!("{o:?}"), "inside the area");
            }
        }
        let h = self.home_ned_m;
        if !(h.iter().all(|v| v.is_finite())
            && h[0].hypot(h[1]) <= 10_000.0
            && h[2].abs() <= 1_000.0)
        {
            return bad(
                "home_ned_m",
                format!("{h:?}"),
                "finite, within 10 km of the origin and 1 km of its height",
            );
        }
        self.scenario.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let e = SitlConfig {
            drop: 1.5,
            ..SitlConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "sitl setting `drop` = 1.5: allowed in [0, 1]"
        );
        let e = SitlConfig {
            blackout: Some((5.0, 2.0)),
            ..SitlConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("`blackout` = 5..2"), "{e}");
        assert!(SitlConfig::default().validate().is_ok());
    }

    #[test]
    fn dynamics_by_name_and_flavour() {
        assert_eq!("agile".parse::<Dynamics>(), Ok(Dynamics::Agile));
        assert_eq!(
            "plane".parse::<Dynamics>().unwrap_err().to_string(),
            "unknown dynamics `plane`: expected `copter` or `agile`"
        );
        assert_eq!(
            SitlConfig::for_flavour(Autopilot::ArduPilot).dynamics,
            Dynamics::Copter
        );
        assert_eq!(
            SitlConfig::for_flavour(Autopilot::Px4).dynamics,
            Dynamics::Agile
        );
    }
}
