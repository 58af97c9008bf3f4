//! The bridge's settings, their validation, and its errors.

use super::*;

/// What to do after the last slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EndAction {
    /// `MAV_CMD_NAV_RETURN_TO_LAUNCH`.
    Rtl,
    /// `MAV_CMD_NAV_LAND` where the mission ended.
    Land,
}

/// What to do when the bridge is told to stop (SIGINT, SIGTERM) once the
/// vehicle has taken off: the mission stops and this is commanded. Before
/// take-off nothing is commanded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SignalAction {
    /// `MAV_CMD_NAV_RETURN_TO_LAUNCH`.
    Rtl,
    /// `MAV_CMD_NAV_LAND` where the vehicle is.
    Land,
    /// Hold position and altitude where the vehicle is, with no pilot
    /// needed: [`crate::Autopilot::hold_mode`] (ArduPilot BRAKE, PX4
    /// AUTO.LOITER). `loiter` is read as this too: ArduCopter's LOITER
    /// would sink and land with no pilot on the throttle.
    #[serde(alias = "loiter")]
    Hold,
}

impl std::str::FromStr for SignalAction {
    type Err = UnknownChoice;
    fn from_str(s: &str) -> Result<Self, UnknownChoice> {
        match s {
            "rtl" => Ok(SignalAction::Rtl),
            "land" => Ok(SignalAction::Land),
            "hold" | "loiter" => Ok(SignalAction::Hold),
            _ => Err(UnknownChoice {
                what: "signal action",
                found: s.to_owned(),
                expected: "`rtl`, `land` or `hold`",
            }),
        }
    }
}

impl std::str::FromStr for EndAction {
    type Err = UnknownChoice;
    fn from_str(s: &str) -> Result<Self, UnknownChoice> {
        match s {
            "rtl" => Ok(EndAction::Rtl),
            "land" => Ok(EndAction::Land),
            _ => Err(UnknownChoice {
                what: "end action",
                found: s.to_owned(),
                expected: "`rtl` or `land`",
            }),
        }
    }
}

/// The bridge's settings. Defaults in brackets.
#[derive(Clone, Debug)]
pub struct BridgeConfig {
    /// Autopilot conventions [ArduPilot].
    pub autopilot: Autopilot,
    /// Scenario (area, altitude, slots, the BLS field of the twin).
    pub scenario: Scenario,
    /// Episode seed of the twin (as `aerocharge evaluate --seed`) [0].
    pub seed: u64,
    /// Area coordinates of the vehicle's home, where it takes off (its
    /// HOME_POSITION places home in local NED), m [the scenario's
    /// `uav_start_m`].
    pub origin_m: Option<[f32; 2]>,
    /// How far the area is turned on the ground, degrees counter-clockwise
    /// from east ([`AreaFrame`]) [0: area `+x` east, `+y` north].
    pub heading_deg: f32,
    /// Our system id [255].
    pub system_id: u8,
    /// Our component id [191, `MAV_COMP_ID_ONBOARD_COMPUTER` in MAVLink's
    /// common set: what the bridge is; 190 would be `MISSIONPLANNER`].
    pub component_id: u8,
    /// Mission seconds per wall second [1].
    pub time_scale: f64,
    /// Re-send rate of the current target, Hz [20; at least 10].
    pub setpoint_hz: f64,
    /// Requested telemetry rate, Hz [20].
    pub telemetry_hz: f64,
    /// Heartbeat silence that declares the link lost, s [3].
    pub link_timeout_s: f64,
    /// Wait for one COMMAND_ACK, s [1].
    pub ack_timeout_s: f64,
    /// Re-sends of an unanswered or temporarily rejected command [5].
    pub retries: u32,
    /// Give up the first vehicle heartbeat after, s [60].
    pub connect_timeout_s: f64,
    /// Give up arming after, s [30].
    pub arm_deadline_s: f64,
    /// Give up reaching the altitude, or the start, after this long or, when
    /// longer, 30 s plus twice the time at 1.5 m/s of climb or descent
    /// (10 m/s to the start), s [60].
    pub takeoff_timeout_s: f64,
    /// Altitude held when within this, m [1].
    pub altitude_tolerance_m: f32,
    /// PX4: setpoints streamed before OFFBOARD is asked, s [1.5; > 1].
    pub offboard_lead_s: f64,
    /// A position sample older than this is stale, s [0.5].
    pub stale_s: f64,
    /// End the mission after a pause this long, s [120].
    pub pause_timeout_s: f64,
    /// After the last slot [RTL].
    pub end: EndAction,
    /// Wait for landing and disarm after the end command, s [none: derived
    /// from the distance home and the altitude, [`landing_limit_s`]; 0: do
    /// not wait].
    pub landing_timeout_s: Option<f64>,
    /// Wait for the vehicle's position estimate (a LOCAL_POSITION_NED and,
    /// where the autopilot reports one, an EKF on GPS), s [120: a cold
    /// ArduPilot SITL boot sends its first position after about 41 s].
    pub ready_timeout_s: f64,
    /// Send the velocity `step / t_d` with each target, the target moving
    /// from the previous one along the slot, so the position controller
    /// leads instead of chasing [true].
    pub feed_forward: bool,
    /// Commanded when told to stop ([`Bridge::set_signal`]) [RTL].
    pub on_signal: SignalAction,
    /// Accept (and send) MAVLink 1 [false].
    pub allow_mavlink1: bool,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            autopilot: Autopilot::ArduPilot,
            scenario: Scenario::default(),
            seed: 0,
            origin_m: None,
            heading_deg: 0.0,
            system_id: 255,
            component_id: 191,
            time_scale: 1.0,
            setpoint_hz: 20.0,
            telemetry_hz: 20.0,
            link_timeout_s: 3.0,
            ack_timeout_s: 1.0,
            retries: 5,
            connect_timeout_s: 60.0,
            arm_deadline_s: 30.0,
            takeoff_timeout_s: 60.0,
            altitude_tolerance_m: 1.0,
            offboard_lead_s: 1.5,
            stale_s: 0.5,
            pause_timeout_s: 120.0,
            end: EndAction::Rtl,
            landing_timeout_s: None,
            ready_timeout_s: 120.0,
            feed_forward: true,
            on_signal: SignalAction::Rtl,
            allow_mavlink1: false,
        }
    }
}

impl BridgeConfig {
    /// Checks every setting, naming the first bad one.
    pub fn validate(&self) -> Result<(), BridgeError> {
        let bad = |field, value: f64, allowed| {
            Err(BridgeError::Config {
                field,
                value: value.to_string(),
                allowed,
            })
        };
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        if !finite_pos(self.time_scale) || self.time_scale > 1000.0 {
            return bad("time_scale", self.time_scale, "in (0, 1000]");
        }
        if !(self.setpoint_hz.is_finite() && (10.0..=1000.0).contains(&self.setpoint_hz)) {
            return bad("setpoint_hz", self.setpoint_hz, "in [10, 1000] Hz");
        }
        if !(self.telemetry_hz.is_finite() && (1.0..=1000.0).contains(&self.telemetry_hz)) {
            return bad("telemetry_hz", self.telemetry_hz, "in [1, 1000] Hz");
        }
        if !(self.offboard_lead_s.is_finite() && self.offboard_lead_s > 1.0) {
            return bad("offboard_lead_s", self.offboard_lead_s, "> 1 s");
        }
        for (field, v) in [
            ("link_timeout_s", self.link_timeout_s),
            ("ack_timeout_s", self.ack_timeout_s),
            ("connect_timeout_s", self.connect_timeout_s),
            ("arm_deadline_s", self.arm_deadline_s),
            ("takeoff_timeout_s", self.takeoff_timeout_s),
            ("stale_s", self.stale_s),
            ("pause_timeout_s", self.pause_timeout_s),
            ("altitude_tolerance_m", f64::from(self.altitude_tolerance_m)),
        ] {
            if !finite_pos(v) {
                return bad(field, v, "> 0");
            }
        }
        if let Some(t) = self.landing_timeout_s {
            if !(t.is_finite() && t >= 0.0) {
                return bad("landing_timeout_s", t, ">= 0");
            }
        }
        if !finite_pos(self.ready_timeout_s) {
            return bad("ready_timeout_s", self.ready_timeout_s, "> 0");
        }
        if !(self.heading_deg.is_finite() && self.heading_deg.abs() <= 360.0) {
            return bad("heading_deg", f64::from(self.heading_deg), "in [-360, 360]");
        }
        if let Some(o) = self.origin_m {
            if !AreaFrame::valid_origin(&self.scenario, o) {
                return Err(BridgeError::Config {
                    field: "origin_m",
                    value: format!("{o:?}"),
                    allowed: "inside the area",
                });
            }
        }
        self.scenario.validate()?;
        Ok(())
    }
}

/// Why the bridge stopped short.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// A setting is out of range.
    #[error("bridge setting `{field}` = {value}: allowed {allowed}")]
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
    /// The policy blob is malformed.
    #[error("policy: {0}")]
    Weights(WeightError),
    /// The policy was trained for another observation.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// The connection could not be opened.
    #[error("cannot open `{address}`: {error}")]
    Open {
        /// The address.
        address: String,
        /// Why.
        error: std::io::Error,
    },
    /// No vehicle heartbeat arrived in time.
    #[error("no vehicle heartbeat within {0} s")]
    NoVehicle(f64),
    /// A command was refused.
    #[error("{command:?} refused: {result:?}")]
    Refused {
        /// The command.
        command: MavCmd,
        /// The vehicle's answer.
        result: MavResult,
    },
    /// A command got no answer after every retry.
    #[error("{command:?}: no COMMAND_ACK after {attempts} attempts")]
    NoAck {
        /// The command.
        command: MavCmd,
        /// Sends.
        attempts: u32,
    },
    /// A handshake step ran past its deadline.
    #[error(transparent)]
    Timeout(Timeout),
    /// The caller asked to stop.
    #[error("stopped")]
    Stopped,
    /// Told to stop by a signal: the mission stopped and `action` was
    /// commanded (`accepted` says whether the vehicle acknowledged it).
    #[error("interrupted: {action:?} commanded ({})", if *.accepted { "accepted" } else { "not acknowledged" })]
    Signalled {
        /// The action commanded.
        action: SignalAction,
        /// The vehicle acknowledged it.
        accepted: bool,
    },
    /// Told to stop by a signal before take-off: nothing was commanded
    /// (a vehicle on the ground needs no end action; ArduCopter disarms an
    /// idle armed vehicle by itself after `DISARM_DELAY`).
    #[error("interrupted before take-off: nothing commanded")]
    SignalledOnGround,
    /// Writing the CSV log failed.
    #[error("log: {0}")]
    Log(std::io::Error),
}

/// Which handshake step ran past its deadline.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum Timeout {
    /// No position estimate within `ready_timeout_s`.
    #[error("vehicle not ready within {limit_s} s: {why}")]
    NotReady {
        /// The limit, s.
        limit_s: f64,
        /// What was missing.
        why: NotReady,
    },
    /// The mission altitude was not reached and held.
    #[error("altitude {altitude_m} m not held within {limit_s:.0} s")]
    Altitude {
        /// The mission altitude, m.
        altitude_m: f32,
        /// The limit, s.
        limit_s: f64,
    },
    /// The episode's start was not reached.
    #[error("start {start_m:?} not reached within {limit_s:.0} s")]
    Start {
        /// The start, area coordinates, m.
        start_m: [f32; 2],
        /// The limit, s.
        limit_s: f64,
    },
}

/// What a vehicle that never got ready lacked.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NotReady {
    /// No `LOCAL_POSITION_NED` arrived.
    #[error("no LOCAL_POSITION_NED")]
    NoPosition,
    /// `EKF_STATUS_REPORT` flags without a horizontal position.
    #[error("EKF flags {0:#06x} lack horizontal position")]
    EkfFlags(u16),
    /// Positions but no estimate status.
    #[error("no position estimate")]
    NoEstimate,
}

/// A name that is none of the choices (`EndAction`, `SignalAction` and
/// `Dynamics` from text).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{found}`: expected {expected}")]
pub struct UnknownChoice {
    /// What was being named.
    pub what: &'static str,
    /// The text given.
    pub found: String,
    /// The choices.
    pub expected: &'static str,
}

// By hand rather than `#[from]`, which would also make the decoder's error
// the source and print it twice in a chained report (`{:#}`).
impl From<WeightError> for BridgeError {
    fn from(e: WeightError) -> Self {
        Self::Weights(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let e = BridgeConfig {
            setpoint_hz: 5.0,
            ..BridgeConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "bridge setting `setpoint_hz` = 5: allowed in [10, 1000] Hz"
        );
        let e = BridgeConfig {
            offboard_lead_s: 1.0,
            ..BridgeConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("offboard_lead_s"));
        let e = BridgeConfig {
            origin_m: Some([500.0, 10.0]),
            ..BridgeConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "bridge setting `origin_m` = [500.0, 10.0]: allowed inside the area"
        );
        assert!(BridgeConfig::default().validate().is_ok());
    }

    #[test]
    fn signal_actions_parse_by_name() {
        assert_eq!("hold".parse::<SignalAction>(), Ok(SignalAction::Hold));
        assert_eq!("loiter".parse::<SignalAction>(), Ok(SignalAction::Hold));
        assert_eq!(
            "hover".parse::<SignalAction>().unwrap_err().to_string(),
            "unknown signal action `hover`: expected `rtl`, `land` or `hold`"
        );
        assert_eq!("land".parse::<EndAction>(), Ok(EndAction::Land));
        assert_eq!(
            "hover".parse::<EndAction>().unwrap_err(),
            UnknownChoice {
                what: "end action",
                found: "hover".into(),
                expected: "`rtl` or `land`"
            }
        );
    }
}
