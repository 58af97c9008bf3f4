//! The companion computer: a trained policy flying an autopilot's position
//! controller over MAVLink.
//!
//! **Identity.** System 255, component 191 (`MAV_COMP_ID_ONBOARD_COMPUTER`:
//! a companion computer), MAVLink 2
//! unless MAVLink 1 is allowed, HEARTBEAT (`MAV_TYPE_GCS`) at 1 Hz from
//! the first moment to the last, whatever else happens.
//!
//! **Handshake** ([`Bridge::run`]):
//! 1. wait for the vehicle's HEARTBEAT (its system and component become the
//!    command target);
//! 2. `MAV_CMD_SET_MESSAGE_INTERVAL` for `LOCAL_POSITION_NED` (32) and
//!    `GLOBAL_POSITION_INT` (33) at `telemetry_hz`, then wait up to
//!    `ready_timeout_s` for the position estimate (a `LOCAL_POSITION_NED`
//!    and, where `EKF_STATUS_REPORT` comes, horizontal velocity and
//!    absolute position in its flags), with a progress event every 5 s and
//!    every STATUSTEXT as an event; a vehicle already armed and airborne
//!    (`EXTENDED_SYS_STATE` IN_AIR, or armed above 1 m) is re-attached to:
//!    steps 3-5 are skipped but for the mission mode, and step 6 holds its
//!    position at the mission altitude;
//! 3. mode: ArduPilot `MAV_CMD_DO_SET_MODE` GUIDED (custom mode 4); PX4
//!    streams setpoints at the take-off point for `offboard_lead_s` (> 1 s)
//!    first, then OFFBOARD (main mode 6);
//! 4. arm with `MAV_CMD_COMPONENT_ARM_DISARM`, retrying while pre-arm checks
//!    refuse, until `arm_deadline_s`;
//! 5. take off to the scenario altitude: ArduPilot `MAV_CMD_NAV_TAKEOFF`,
//!    PX4 the streamed `z = -altitude` setpoint;
//! 6. wait until the altitude is held (within `altitude_tolerance_m`,
//!    climbing slower than 0.5 m/s, for 1 s).
//!
//! Every command waits for its COMMAND_ACK for `ack_timeout_s` and is sent
//! again up to `retries` times when none comes or the answer is
//! `TEMPORARILY_REJECTED`; `DENIED`, `FAILED` and `UNSUPPORTED` end it with
//! [`BridgeError::Refused`] (arming retries those until its deadline, since
//! pre-arm checks answer so).
//!
//! **Mission**, one policy step per slot of `t_d` (`docs/model.md` "MDP"):
//! drain the link and take the freshest `LOCAL_POSITION_NED` (a sample
//! older than `stale_s` is never acted on); map NED to the area frame
//! ([`AreaFrame`]); step the twin of the BLS field ([`Env::step_at`] with
//! the reported position, so the observation's backlogs and slot count
//! follow the flight); run core's kernel; refuse a non-finite action (the
//! slot flies [`SAFE_ACTION`]: hold, minimum power); clamp to `[-1, 1]^3`;
//! map to `(a_x, a_y, P_U)` ([`controls`]); form the absolute target
//! `previous target + (a_x, a_y)` clamped to the area: a geofence that holds
//! whatever the policy says. The target goes out at once as
//! `SET_POSITION_TARGET_LOCAL_NED` (`MAV_FRAME_LOCAL_NED`, `z = -altitude`)
//! and `P_U` as `NAMED_VALUE_FLOAT "wpt_pwr"` stamped with the slot's
//! start; a separate timer re-sends the target at `setpoint_hz` (>= 10 Hz).
//! With `feed_forward` the target moves from the previous one to the new
//! one along the slot and carries the velocity `step / t_d` (type_mask
//! `0x0DC0`), else it is the new target alone (`0x0DF8`). The observed
//! position is the freshest sample carried to the slot boundary with its
//! velocity. After `T` slots and one slot more for the last move: RTL or
//! land, as configured, and a wait for landed and disarmed of
//! [`landing_limit_s`] (distance home and altitude).
//!
//! **Signals.** [`Bridge::set_signal`]'s flag stops the mission: the
//! configured [`SignalAction`] is commanded and acknowledged, and
//! [`Bridge::fly`] returns [`BridgeError::Signalled`] with the report and
//! the (per-slot flushed) CSV log kept.
//!
//! **Failsafes.** No vehicle HEARTBEAT for `link_timeout_s` (3 s) declares
//! the link lost: the policy stops stepping (the vehicle holds the last
//! target), and the slot clock restarts when heartbeats return. A mode
//! other than GUIDED / OFFBOARD (a pilot, an autopilot failsafe) pauses the
//! mission; the bridge never switches back, and resumes only if someone
//! else re-selects the mode. A pause longer than `pause_timeout_s` ends the
//! mission as [`Outcome::Aborted`] without commands (the pilot or the
//! autopilot has the vehicle). Undecodable packets are counted and skipped
//! ([`Link`]); other I/O errors reopen the connection with exponential
//! backoff.
//!
//! All times are mission seconds on a [`Clock`] at `time_scale`.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aerocharge_core::env::controls;
use aerocharge_core::kernel::{Kernel, KernelScratch};
use aerocharge_core::ops::SAFE_ACTION;
use aerocharge_core::weights::{FitError, WeightError};
use aerocharge_core::{Env, Scenario, ScenarioError, OBS_MAX};

use crate::autopilot::Autopilot;
use crate::clock::{Clock, Every};
use crate::dialect::{MavCmd, MavLandedState, MavMessage, MavModeFlag, MavResult, MavType};
use crate::frame::AreaFrame;
use crate::link::{Link, LinkStats};
use crate::msg;

/// What to do after the last slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EndAction {
    /// `MAV_CMD_NAV_RETURN_TO_LAUNCH`.
    Rtl,
    /// `MAV_CMD_NAV_LAND` where the mission ended.
    Land,
}

/// What to do when the bridge is told to stop (SIGINT, SIGTERM): the
/// mission stops and this is commanded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SignalAction {
    /// `MAV_CMD_NAV_RETURN_TO_LAUNCH`.
    Rtl,
    /// `MAV_CMD_NAV_LAND` where the vehicle is.
    Land,
    /// The autopilot's hold mode (ArduPilot LOITER, PX4 AUTO.LOITER).
    Loiter,
}

impl std::str::FromStr for SignalAction {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rtl" => Ok(SignalAction::Rtl),
            "land" => Ok(SignalAction::Land),
            "loiter" => Ok(SignalAction::Loiter),
            _ => Err(format!(
                "unknown signal action `{s}`: expected `rtl`, `land` or `loiter`"
            )),
        }
    }
}

impl std::str::FromStr for EndAction {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rtl" => Ok(EndAction::Rtl),
            "land" => Ok(EndAction::Land),
            _ => Err(format!(
                "unknown end action `{s}`: expected `rtl` or `land`"
            )),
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
    /// Area coordinates of the vehicle's home, the NED origin, m [the
    /// scenario's `uav_start_m`].
    pub origin_m: Option<[f32; 2]>,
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
    #[error("{0}")]
    Timeout(String),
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
    /// Writing the CSV log failed.
    #[error("log: {0}")]
    Log(std::io::Error),
}

// By hand rather than `#[from]`, which would also make the decoder's error
// the source and print it twice in a chained report (`{:#}`).
impl From<WeightError> for BridgeError {
    fn from(e: WeightError) -> Self {
        Self::Weights(e)
    }
}

/// How the mission ended.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub enum Outcome {
    /// All `T` slots flown and the end action accepted.
    Completed,
    /// Ended early (a pause too long, the vehicle disarmed); no command sent.
    Aborted(String),
}

/// Kinds of [`BridgeEvent`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum EventKind {
    /// Handshake progress.
    Handshake,
    /// No heartbeat for `link_timeout_s`.
    LinkLost,
    /// Heartbeats are back.
    LinkRegained,
    /// The vehicle's mode changed.
    ModeChanged,
    /// The mission paused (link, mode, stale telemetry).
    Paused,
    /// The mission resumed.
    Resumed,
    /// The connection failed and was reopened.
    Reconnect,
    /// A command result.
    Command,
    /// A STATUSTEXT from the autopilot.
    Vehicle,
    /// Told to stop by a signal.
    Signal,
    /// The mission ended.
    End,
}

/// A timestamped event.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BridgeEvent {
    /// Mission seconds since start.
    pub t_s: f64,
    /// What.
    pub kind: EventKind,
    /// Details.
    pub detail: String,
    /// Wall instant (tests compare it with the vehicle's).
    #[serde(skip)]
    pub wall: Instant,
}

/// One slot as the bridge flew it.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct SlotRecord {
    /// Slot `k`, 1-based.
    pub slot: u32,
    /// Mission seconds at the slot's start.
    pub t_s: f64,
    /// The kernel's action (after the non-finite check, before clamping).
    pub action: [f32; 3],
    /// The action was refused and [`SAFE_ACTION`] flown.
    pub refused: bool,
    /// Commanded target, area frame, m.
    pub target_m: [f32; 2],
    /// The same target in NED (north, east, down), m.
    pub target_ned: [f32; 3],
    /// Reported position at the slot's start, area frame, m.
    pub reported_m: [f32; 2],
    /// Reported altitude, m.
    pub reported_alt_m: f32,
    /// Age of that sample, s.
    pub sample_age_s: f64,
    /// `P_U`, W.
    pub p_u_w: f32,
    /// Kernel time, wall microseconds.
    pub inference_us: f32,
}

/// What the bridge did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BridgeReport {
    /// How it ended.
    pub outcome: Outcome,
    /// Autopilot flown.
    pub autopilot: Autopilot,
    /// Slots flown.
    pub slots: Vec<SlotRecord>,
    /// Events in order.
    pub events: Vec<BridgeEvent>,
    /// Actions refused (non-finite or a kernel error).
    pub refused_actions: u32,
    /// Slots that started more than 10 % of `t_d` late.
    pub late_slots: u32,
    /// Reconnections after I/O errors.
    pub reconnects: u32,
    /// The vehicle was seen landed and disarmed after the end command.
    pub landed: bool,
    /// Link counters (of the last connection).
    pub link: LinkStats,
    /// Wall time the simulated clock froze through host stalls, s.
    pub frozen_s: f64,
}

#[derive(Clone, Copy, Debug, Default)]
struct Vehicle {
    last_heartbeat: Option<f64>,
    mode: Option<u32>,
    armed: bool,
    /// (receive time, north, east, down, vertical speed)
    position: Option<(f64, [f32; 3], f32)>,
    /// Horizontal velocity (north, east) of that sample, m/s.
    velocity_ne: [f32; 2],
    /// The last EKF_STATUS_REPORT's flags, where the autopilot sends them.
    ekf_flags: Option<u16>,
    /// The last EXTENDED_SYS_STATE's landed state.
    landed_state: Option<MavLandedState>,
}

/// The EKF flags the bridge needs before it flies: horizontal velocity and
/// absolute horizontal position.
const EKF_NAVIGATING: u16 = 0x0002 | 0x0010;

/// The target being streamed: from `from` towards `to` over `dur` mission
/// seconds from `t0` (a fixed point when `dur` is 0).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Stream {
    from: [f32; 3],
    to: [f32; 3],
    t0: f64,
    dur: f64,
}

impl Stream {
    fn fixed(p: [f32; 3]) -> Stream {
        Stream {
            from: p,
            to: p,
            t0: 0.0,
            dur: 0.0,
        }
    }

    /// Position and velocity of the reference at `t`: along the segment
    /// at `(to - from) / dur`, then at rest on `to`.
    fn at(&self, t: f64) -> ([f32; 3], [f32; 3]) {
        if self.dur <= 0.0 || t >= self.t0 + self.dur {
            return (self.to, [0.0; 3]);
        }
        let f = ((t - self.t0) / self.dur).clamp(0.0, 1.0) as f32;
        let inv = 1.0 / self.dur as f32;
        let mut p = [0.0; 3];
        let mut v = [0.0; 3];
        for i in 0..3 {
            let d = self.to[i] - self.from[i];
            p[i] = self.from[i] + f * d;
            v[i] = d * inv;
        }
        (p, v)
    }
}

/// ArduCopter's defaults behind [`landing_limit_s`]: return speed
/// (`RTL_SPEED` = `WPNAV_SPEED`), descent above 10 m (`WPNAV_SPEED_DN`),
/// final descent (`LAND_SPEED`), loiter above home (`RTL_LOIT_TIME`).
const RETURN_MPS: f64 = 10.0;
const DESCENT_MPS: f64 = 1.5;
const LAND_MPS: f64 = 0.5;
const LOITER_S: f64 = 5.0;

/// How long to wait for landed and disarmed after RTL from `distance_m`
/// out at `altitude_m` (0 m for LAND): twice the time at ArduCopter's
/// default speeds, plus 30 s. From the far corner of the default area
/// (424 m, 50 m) that is 218 s; a real ArduPilot needed 77-81 s from 177 m.
pub fn landing_limit_s(distance_m: f64, altitude_m: f64) -> f64 {
    let alt = altitude_m.max(0.0);
    let t = distance_m.max(0.0) / RETURN_MPS
        + LOITER_S
        + (alt - 10.0).max(0.0) / DESCENT_MPS
        + alt.min(10.0) / LAND_MPS;
    allowance_s(t)
}

/// The wait the bridge allows for a manoeuvre that takes `t` s at
/// ArduCopter's default speeds: twice that, plus 30 s.
fn allowance_s(t: f64) -> f64 {
    30.0 + 2.0 * t
}

/// Why the mission is not stepping.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Hold {
    Link,
    Mode(u32),
    Stale,
    Disarmed,
}

/// The bridge: one connection, one policy, one mission.
pub struct Bridge<'p> {
    cfg: BridgeConfig,
    address: String,
    link: Link,
    kernel: Kernel<'p>,
    scratch: Box<KernelScratch>,
    clock: Clock,
    frame: AreaFrame,
    target_ids: (u8, u8),
    vehicle: Vehicle,
    link_up: bool,
    acks: Vec<(MavCmd, MavResult)>,
    stream: Option<Stream>,
    heartbeat: Every,
    resend: Every,
    log: Option<csv_log::CsvLog>,
    /// After an I/O error: when to try reopening, and the backoff.
    broken: Option<(Instant, Duration)>,
    report: BridgeReport,
    /// Set by a signal handler: stop the mission, command `on_signal`.
    signal: Option<Arc<AtomicBool>>,
    /// The signal was seen and is being handled (waits ignore it).
    ending: bool,
    on_event: Option<EventHook>,
}

/// A callback for every event as it happens ([`Bridge::on_event`]).
type EventHook = Box<dyn FnMut(&BridgeEvent) + Send>;

/// First and longest wait before reopening a broken connection.
const RECONNECT_FIRST: Duration = Duration::from_millis(100);
const RECONNECT_MAX: Duration = Duration::from_secs(5);

mod csv_log {
    //! The per-slot CSV log: one row per slot and one per event.
    use std::io::Write;

    pub const HEADER: &str = "t_s,kind,slot,target_x_m,target_y_m,target_north_m,target_east_m,target_down_m,reported_x_m,reported_y_m,reported_alt_m,sample_age_s,p_u_w,u_x,u_y,u_p,refused,detail";

    pub struct CsvLog(pub Box<dyn Write + Send>);

    impl CsvLog {
        pub fn slot(&mut self, r: &super::SlotRecord) -> std::io::Result<()> {
            writeln!(
                self.0,
                "{:.3},slot,{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.2},{:.3},{:.4},{:.5},{:.5},{:.5},{},",
                r.t_s,
                r.slot,
                r.target_m[0],
                r.target_m[1],
                r.target_ned[0],
                r.target_ned[1],
                r.target_ned[2],
                r.reported_m[0],
                r.reported_m[1],
                r.reported_alt_m,
                r.sample_age_s,
                r.p_u_w,
                r.action[0],
                r.action[1],
                r.action[2],
                r.refused as u8
            )
        }

        pub fn event(&mut self, e: &super::BridgeEvent) -> std::io::Result<()> {
            let detail = e.detail.replace([',', '\n'], ";");
            writeln!(self.0, "{:.3},{:?},,,,,,,,,,,,,,,,{detail}", e.t_s, e.kind)
        }
    }
}

impl<'p> Bridge<'p> {
    /// Checks the settings and the policy against the scenario, and opens
    /// `address` (a rust-mavlink address: `udpout:127.0.0.1:14550`,
    /// `udpin:0.0.0.0:14550`, `tcpout:host:5760`, `serial:/dev/ttyACM0:57600`).
    pub fn connect(
        cfg: BridgeConfig,
        policy: &'p [u8],
        address: &str,
        log: Option<Box<dyn Write + Send>>,
    ) -> Result<Bridge<'p>, BridgeError> {
        cfg.validate()?;
        let kernel = Kernel::from_bytes(policy)?;
        kernel.header().check_fits(&cfg.scenario)?;
        let link = open(address, &cfg)?;
        let mut log = log.map(csv_log::CsvLog);
        if let Some(l) = log.as_mut() {
            writeln!(l.0, "{}", csv_log::HEADER).map_err(BridgeError::Log)?;
        }
        let clock = Clock::new(cfg.time_scale);
        Ok(Bridge {
            frame: AreaFrame::with_origin(&cfg.scenario, cfg.origin_m),
            address: address.to_string(),
            link,
            kernel,
            scratch: Box::default(),
            clock,
            target_ids: (1, 1),
            vehicle: Vehicle::default(),
            link_up: false,
            acks: Vec::new(),
            stream: None,
            heartbeat: Every::new(1.0, 0.0),
            resend: Every::new(1.0 / cfg.setpoint_hz, 0.0),
            log,
            broken: None,
            signal: None,
            ending: false,
            on_event: None,
            report: BridgeReport {
                outcome: Outcome::Aborted("not started".into()),
                autopilot: cfg.autopilot,
                slots: Vec::new(),
                events: Vec::new(),
                refused_actions: 0,
                late_slots: 0,
                reconnects: 0,
                landed: false,
                link: LinkStats::default(),
                frozen_s: 0.0,
            },
            cfg,
        })
    }

    /// Handshake, mission, end action. Returns the report when the mission
    /// completed or was aborted by a failsafe, an error when the handshake
    /// or the end command failed; [`Bridge::fly`] keeps the report then.
    pub fn run(mut self, stop: &AtomicBool) -> Result<BridgeReport, BridgeError> {
        self.fly(stop)?;
        Ok(self.report)
    }

    /// [`Bridge::run`], keeping the report (and the CSV log, flushed) in
    /// either case: read it with [`Bridge::report`].
    pub fn fly(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let mut result = self.fly_inner(stop);
        if let Err(BridgeError::Signalled { .. }) = result {
            result = Err(self.on_signal(stop));
        }
        if let Err(e) = &result {
            self.event(EventKind::End, format!("error: {e}"));
            self.report.outcome = Outcome::Aborted(e.to_string());
        }
        self.report.link = self.link.stats;
        self.report.frozen_s = self.clock.frozen().as_secs_f64();
        let flushed = match self.log.as_mut() {
            Some(l) => l.0.flush().map_err(BridgeError::Log),
            None => Ok(()),
        };
        result.and(flushed)
    }

    /// What the bridge did so far.
    pub fn report(&self) -> &BridgeReport {
        &self.report
    }

    /// A flag a signal handler sets: once set, the mission stops, the
    /// configured [`SignalAction`] is commanded and acknowledged (within
    /// the usual `ack_timeout_s` and `retries`), and [`Bridge::fly`] returns
    /// [`BridgeError::Signalled`] with the log flushed and the report kept.
    pub fn set_signal(&mut self, flag: Arc<AtomicBool>) {
        self.signal = Some(flag);
    }

    /// Called with every event as it happens (a progress line on stderr,
    /// say), besides the report and the CSV log.
    pub fn on_event(&mut self, f: impl FnMut(&BridgeEvent) + Send + 'static) {
        self.on_event = Some(Box::new(f));
    }

    /// The signal's end: stop streaming the mission, command the action,
    /// wait for its ACK. `stop` still aborts at once.
    fn on_signal(&mut self, stop: &AtomicBool) -> BridgeError {
        self.ending = true;
        let action = self.cfg.on_signal;
        self.event(EventKind::Signal, format!("stopping: {action:?}"));
        let accepted = match action {
            SignalAction::Rtl | SignalAction::Land => {
                self.stream = None;
                let cmd = if action == SignalAction::Rtl {
                    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
                } else {
                    MavCmd::MAV_CMD_NAV_LAND
                };
                self.command(
                    cmd,
                    [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, 0.0],
                    stop,
                )
            }
            SignalAction::Loiter => {
                let r = self.set_mode(self.cfg.autopilot.hold_mode(), stop);
                self.stream = None;
                r
            }
        };
        let accepted = match accepted {
            Ok(()) => true,
            Err(BridgeError::Stopped) => return BridgeError::Stopped,
            Err(e) => {
                self.event(EventKind::Signal, format!("{action:?} failed: {e}"));
                false
            }
        };
        BridgeError::Signalled { action, accepted }
    }

    fn fly_inner(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        self.handshake(stop)?;
        let outcome = self.mission(stop)?;
        if outcome == Outcome::Completed {
            self.finish(stop)?;
        }
        self.event(EventKind::End, format!("{outcome:?}"));
        self.report.outcome = outcome;
        Ok(())
    }

    fn event(&mut self, kind: EventKind, detail: String) {
        let e = BridgeEvent {
            t_s: self.clock.now(),
            kind,
            detail,
            wall: Instant::now(),
        };
        if let Some(l) = self.log.as_mut() {
            // a failing log must not bring the vehicle down: the error
            // surfaces at the end, when the log is flushed
            let _ = l.event(&e);
        }
        if let Some(f) = self.on_event.as_mut() {
            f(&e);
        }
        self.report.events.push(e);
    }

    /// One pass: read everything waiting, run the failsafe timers, send
    /// what is due.
    fn pump(&mut self) {
        let now = self.clock.now();
        self.try_reconnect();
        while self.broken.is_none() {
            match self.link.poll() {
                Ok(Some((h, m))) => self.receive(now, h.system_id, h.component_id, m),
                Ok(None) => break,
                Err(e) => self.broke(e),
            }
        }
        if self.link_up
            && self
                .vehicle
                .last_heartbeat
                .is_some_and(|t| now - t > self.cfg.link_timeout_s)
        {
            self.link_up = false;
            self.event(
                EventKind::LinkLost,
                format!("no heartbeat for {} s", self.cfg.link_timeout_s),
            );
        }
        if self.heartbeat.due(now) {
            self.send(&msg::gcs_heartbeat());
        }
        if self.resend.due(now) {
            if let Some(st) = self.stream {
                let m = self.setpoint(&st, now);
                self.send(&m);
            }
        }
    }

    /// The setpoint of stream `st` at `now`: with the feed-forward on and
    /// the reference moving, position and velocity; else position only.
    fn setpoint(&self, st: &Stream, now: f64) -> MavMessage {
        let (p, v) = st.at(now);
        if self.cfg.feed_forward && v != [0.0; 3] {
            msg::position_velocity_target(self.target_ids, ms(now), p, v)
        } else {
            msg::position_target(self.target_ids, ms(now), p)
        }
    }

    fn send(&mut self, m: &MavMessage) {
        if self.broken.is_some() {
            return; // lost, as a radio out of range loses it
        }
        if let Err(e) = self.link.send(m) {
            self.broke(e);
        }
    }

    /// Marks the connection broken after an I/O error; [`Bridge::pump`]
    /// reopens it.
    fn broke(&mut self, e: std::io::Error) {
        if self.broken.is_none() {
            self.event(EventKind::Reconnect, format!("I/O error: {e}"));
            self.broken = Some((Instant::now() + RECONNECT_FIRST, RECONNECT_FIRST));
        }
    }

    /// One reopening attempt when one is due: 0.1 s, 0.2 s, ... up to 5 s
    /// of wall time apart. The loops around keep running meanwhile (stop
    /// flags, pause timeouts), and the silence declares the link lost.
    fn try_reconnect(&mut self) {
        let Some((at, wait)) = self.broken else {
            return;
        };
        if Instant::now() < at {
            return;
        }
        match open(&self.address, &self.cfg) {
            Ok(l) => {
                let stats = self.link.stats;
                self.link = l;
                self.link.stats.parse_errors += stats.parse_errors;
                self.broken = None;
                self.report.reconnects += 1;
                self.event(EventKind::Reconnect, "reopened".into());
            }
            Err(e) => {
                self.event(EventKind::Reconnect, e.to_string());
                let wait = (wait * 2).min(RECONNECT_MAX);
                self.broken = Some((Instant::now() + wait, wait));
            }
        }
    }

    fn receive(&mut self, now: f64, sys: u32, comp: u8, m: MavMessage) {
        match m {
            MavMessage::HEARTBEAT(h) => {
                if h.mavtype == MavType::MAV_TYPE_GCS
                    || h.autopilot == crate::dialect::MavAutopilot::MAV_AUTOPILOT_INVALID
                {
                    return; // another ground station
                }
                if self.vehicle.last_heartbeat.is_none() {
                    self.target_ids = (sys as u8, comp);
                }
                if sys as u8 != self.target_ids.0 {
                    return;
                }
                self.vehicle.last_heartbeat = Some(now);
                self.vehicle.armed = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if !self.link_up {
                    self.link_up = true;
                    self.event(
                        EventKind::LinkRegained,
                        format!("heartbeat from {sys}/{comp}"),
                    );
                }
                if self.vehicle.mode != Some(h.custom_mode) {
                    let name = self.cfg.autopilot.mode_name(h.custom_mode);
                    self.event(EventKind::ModeChanged, name);
                    self.vehicle.mode = Some(h.custom_mode);
                }
            }
            // a non-finite sample is dropped: the last good one ages instead
            MavMessage::LOCAL_POSITION_NED(p)
                if sys as u8 == self.target_ids.0
                    && p.x.is_finite()
                    && p.y.is_finite()
                    && p.z.is_finite() =>
            {
                self.vehicle.position = Some((now, [p.x, p.y, p.z], p.vz));
                self.vehicle.velocity_ne = if p.vx.is_finite() && p.vy.is_finite() {
                    [p.vx, p.vy]
                } else {
                    [0.0; 2]
                };
            }
            MavMessage::COMMAND_ACK(a) => self.acks.push((a.command, a.result)),
            MavMessage::EKF_STATUS_REPORT(r) if sys as u8 == self.target_ids.0 => {
                self.vehicle.ekf_flags = Some(r.flags.bits());
            }
            MavMessage::EXTENDED_SYS_STATE(x) if sys as u8 == self.target_ids.0 => {
                self.vehicle.landed_state = Some(x.landed_state);
            }
            MavMessage::STATUSTEXT(t) if sys as u8 == self.target_ids.0 => {
                let text = msg::statustext_text(&t);
                self.event(EventKind::Vehicle, format!("{:?}: {text}", t.severity));
            }
            _ => {}
        }
    }

    /// Pumps until `done` holds (true) or mission time `deadline` (false).
    fn wait_until(
        &mut self,
        deadline: f64,
        stop: &AtomicBool,
        mut done: impl FnMut(&Self) -> bool,
    ) -> Result<bool, BridgeError> {
        loop {
            self.pump();
            if done(self) {
                return Ok(true);
            }
            let now = self.clock.now();
            if now >= deadline {
                return Ok(false);
            }
            if stop.load(Ordering::Relaxed) {
                return Err(BridgeError::Stopped);
            }
            if !self.ending
                && self
                    .signal
                    .as_ref()
                    .is_some_and(|s| s.load(Ordering::Relaxed))
            {
                return Err(BridgeError::Signalled {
                    action: self.cfg.on_signal,
                    accepted: false,
                });
            }
            let next = self.resend.next().min(self.heartbeat.next()).min(deadline);
            self.clock.sleep_towards(next);
        }
    }

    /// Keeps the link serviced (heartbeat, setpoint stream, failsafe
    /// timers) for `secs` mission seconds.
    fn pump_for(&mut self, secs: f64, stop: &AtomicBool) -> Result<(), BridgeError> {
        let until = self.clock.now() + secs;
        self.wait_until(until, stop, |_| false).map(|_| ())
    }

    /// Sends a command and waits for its COMMAND_ACK (see the module docs).
    fn command(&mut self, cmd: MavCmd, p: [f32; 7], stop: &AtomicBool) -> Result<(), BridgeError> {
        let attempts = self.cfg.retries + 1;
        for attempt in 0..attempts {
            self.acks.retain(|(c, _)| *c != cmd);
            self.send(&msg::command(
                self.target_ids,
                cmd,
                p,
                attempt.min(255) as u8,
            ));
            let mut deadline = self.clock.now() + self.cfg.ack_timeout_s;
            loop {
                self.wait_until(deadline, stop, |b| b.acks.iter().any(|(c, _)| *c == cmd))?;
                let Some(i) = self.acks.iter().position(|(c, _)| *c == cmd) else {
                    break; // timed out: send again
                };
                let (_, result) = self.acks.remove(i);
                match result {
                    MavResult::MAV_RESULT_ACCEPTED => {
                        self.event(EventKind::Command, format!("{cmd:?} accepted"));
                        return Ok(());
                    }
                    MavResult::MAV_RESULT_IN_PROGRESS => {
                        deadline = self.clock.now() + self.cfg.ack_timeout_s;
                    }
                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED => {
                        self.event(EventKind::Command, format!("{cmd:?} temporarily rejected"));
                        self.pump_for(self.cfg.ack_timeout_s.min(0.5), stop)?;
                        break;
                    }
                    other => {
                        self.event(EventKind::Command, format!("{cmd:?} refused: {other:?}"));
                        return Err(BridgeError::Refused {
                            command: cmd,
                            result: other,
                        });
                    }
                }
            }
        }
        Err(BridgeError::NoAck {
            command: cmd,
            attempts,
        })
    }

    fn set_mode(&mut self, mode: u32, stop: &AtomicBool) -> Result<(), BridgeError> {
        let [a, b, c] = self.cfg.autopilot.set_mode_params(mode);
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [a, b, c, 0.0, 0.0, 0.0, 0.0],
            stop,
        )
    }

    fn altitude_ned(&self) -> f32 {
        -self.cfg.scenario.altitude_m
    }

    fn handshake(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let ap = self.cfg.autopilot;
        let t = self.clock.now();
        if !self.wait_until(t + self.cfg.connect_timeout_s, stop, |b| b.link_up)? {
            return Err(BridgeError::NoVehicle(self.cfg.connect_timeout_s));
        }
        let interval_us = (1e6 / self.cfg.telemetry_hz) as f32;
        for id in [msg::ID_LOCAL_POSITION_NED, msg::ID_GLOBAL_POSITION_INT] {
            self.command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
                stop,
            )?;
        }
        self.wait_ready(stop)?;
        if self.airborne() {
            return self.reattach(stop);
        }
        let home = self.vehicle.position.map_or([0.0; 3], |p| p.1);
        if ap == Autopilot::Px4 {
            // OFFBOARD needs the stream first
            self.stream = Some(Stream::fixed([home[0], home[1], self.altitude_ned()]));
            self.pump_for(self.cfg.offboard_lead_s, stop)?;
        }
        self.set_mode(ap.mission_mode(), stop)?;
        self.arm(stop)?;
        if ap == Autopilot::ArduPilot {
            let alt = self.cfg.scenario.altitude_m;
            self.command(
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, alt],
                stop,
            )?;
        }
        self.event(EventKind::Handshake, "taking off".into());
        self.wait_altitude(stop)?;
        self.fly_to_start(stop)
    }

    /// Waits for the vehicle's position estimate: a LOCAL_POSITION_NED and,
    /// where EKF_STATUS_REPORT comes, horizontal velocity and absolute
    /// position in its flags; a progress event every 5 s.
    fn wait_ready(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let ready = |b: &Self| {
            b.vehicle.position.is_some()
                && b.vehicle
                    .ekf_flags
                    .is_none_or(|f| f & EKF_NAVIGATING == EKF_NAVIGATING)
        };
        let t0 = self.clock.now();
        let deadline = t0 + self.cfg.ready_timeout_s;
        loop {
            let until = (self.clock.now() + 5.0).min(deadline);
            if self.wait_until(until, stop, ready)? {
                let waited = self.clock.now() - t0;
                self.event(
                    EventKind::Handshake,
                    format!("position estimate ready after {waited:.1} s"),
                );
                return Ok(());
            }
            let now = self.clock.now();
            if now >= deadline {
                let why = match (self.vehicle.position.is_some(), self.vehicle.ekf_flags) {
                    (false, _) => "no LOCAL_POSITION_NED".to_string(),
                    (true, Some(f)) => format!("EKF flags {f:#06x} lack horizontal position"),
                    (true, None) => "no position estimate".to_string(),
                };
                return Err(BridgeError::Timeout(format!(
                    "vehicle not ready within {} s: {why}",
                    self.cfg.ready_timeout_s
                )));
            }
            self.event(
                EventKind::Handshake,
                format!(
                    "waiting for the vehicle's position estimate: {:.0} s of {} s",
                    now - t0,
                    self.cfg.ready_timeout_s
                ),
            );
        }
    }

    /// Armed and in the air already: EXTENDED_SYS_STATE says IN_AIR, or,
    /// without it, the vehicle is armed more than 1 m up.
    fn airborne(&self) -> bool {
        let up = self.vehicle.position.is_some_and(|(_, p, _)| p[2] < -1.0);
        self.vehicle.armed
            && match self.vehicle.landed_state {
                Some(s) => {
                    s == MavLandedState::MAV_LANDED_STATE_IN_AIR
                        || (up && s == MavLandedState::MAV_LANDED_STATE_UNDEFINED)
                }
                None => up,
            }
    }

    /// Re-attaches to a vehicle that is already flying: no arming, no
    /// take-off; the mission mode if it is not in it, then the mission
    /// altitude above where it is.
    fn reattach(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let ap = self.cfg.autopilot;
        let p = self.vehicle.position.map_or([0.0; 3], |p| p.1);
        let mode = self.vehicle.mode.map_or("?".into(), |m| ap.mode_name(m));
        self.event(
            EventKind::Handshake,
            format!(
                "re-attaching: armed and airborne at {:.1} m in {mode}",
                -p[2]
            ),
        );
        // hold the position, at the mission altitude
        self.stream = Some(Stream::fixed([p[0], p[1], self.altitude_ned()]));
        if !self.vehicle.mode.is_some_and(|m| ap.is_mission_mode(m)) {
            if ap == Autopilot::Px4 {
                self.pump_for(self.cfg.offboard_lead_s, stop)?;
            }
            self.set_mode(ap.mission_mode(), stop)?;
        }
        self.wait_altitude(stop)?;
        self.fly_to_start(stop)
    }

    /// Waits until the mission altitude is held: within
    /// `altitude_tolerance_m`, `|v_z| < 0.5` m/s, for 1 s.
    fn wait_altitude(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let want = self.altitude_ned();
        let tol = self.cfg.altitude_tolerance_m;
        // a long climb or descent (a re-attached vehicle far above or below):
        // twice the time at ArduCopter's 1.5 m/s descent, plus 30 s, when
        // that is longer
        let dh = self
            .vehicle
            .position
            .map_or(0.0, |(_, p, _)| f64::from((p[2] - want).abs()));
        let limit = self
            .cfg
            .takeoff_timeout_s
            .max(allowance_s(dh / DESCENT_MPS));
        let deadline = self.clock.now() + limit;
        let mut held_since: Option<f64> = None;
        let held = self.wait_until(deadline, stop, |b| {
            let ok = b
                .vehicle
                .position
                .is_some_and(|(_, p, vz)| (p[2] - want).abs() <= tol && vz.abs() < 0.5);
            let now = b.clock.now();
            match (ok, held_since) {
                (false, _) => {
                    held_since = None;
                    false
                }
                (true, None) => {
                    held_since = Some(now);
                    false
                }
                (true, Some(s)) => now - s >= 1.0,
            }
        })?;
        if !held {
            return Err(BridgeError::Timeout(format!(
                "altitude {} m not held within {limit:.0} s",
                self.cfg.scenario.altitude_m
            )));
        }
        self.event(EventKind::Handshake, "altitude held".into());
        Ok(())
    }

    /// Flies from home to the episode's start when they differ (another
    /// origin than the UAV start), so that slot 1 begins where the model's
    /// episode does.
    fn fly_to_start(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let start = self.cfg.scenario.uav_start_m;
        let [n, e] = self.frame.to_ned(start);
        let near = |b: &Self| {
            b.vehicle
                .position
                .is_some_and(|(_, p, _)| (p[0] - n).hypot(p[1] - e) <= b.cfg.altitude_tolerance_m)
        };
        if near(self) {
            return Ok(());
        }
        self.event(EventKind::Handshake, format!("to the start {start:?}"));
        self.stream = Some(Stream::fixed([n, e, self.altitude_ned()]));
        // far away (a re-attached vehicle, a distant home): twice the time
        // at ArduCopter's 10 m/s, plus 30 s, when that is longer
        let d = self
            .vehicle
            .position
            .map_or(0.0, |(_, p, _)| f64::from((p[0] - n).hypot(p[1] - e)));
        let limit = self.cfg.takeoff_timeout_s.max(allowance_s(d / RETURN_MPS));
        let deadline = self.clock.now() + limit;
        if !self.wait_until(deadline, stop, near)? {
            return Err(BridgeError::Timeout(format!(
                "start {start:?} not reached within {limit:.0} s"
            )));
        }
        // settle before the first slot
        self.pump_for(1.0, stop)?;
        Ok(())
    }

    fn arm(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let deadline = self.clock.now() + self.cfg.arm_deadline_s;
        loop {
            match self.command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                stop,
            ) {
                Ok(()) => return Ok(()),
                Err(BridgeError::Refused { result, .. })
                    if matches!(
                        result,
                        MavResult::MAV_RESULT_FAILED | MavResult::MAV_RESULT_DENIED
                    ) && self.clock.now() + 1.0 < deadline =>
                {
                    // pre-arm checks: try again in a second
                    self.pump_for(1.0, stop)?;
                }
                Err(BridgeError::NoAck { .. }) if self.clock.now() < deadline => {}
                Err(e) => return Err(e),
            }
        }
    }

    /// Why the mission cannot step now, if it cannot.
    fn hold(&self) -> Option<Hold> {
        self.hold_hard()
            .or_else(|| (!self.fresh()).then_some(Hold::Stale))
    }

    /// The freshest position sample is at most `stale_s` old.
    fn fresh(&self) -> bool {
        let now = self.clock.now();
        self.vehicle
            .position
            .is_some_and(|(t, _, _)| now - t <= self.cfg.stale_s)
    }

    /// Link, mode and arming: the holds that pause at once.
    fn hold_hard(&self) -> Option<Hold> {
        if !self.link_up {
            return Some(Hold::Link);
        }
        match self.vehicle.mode {
            Some(m) if !self.cfg.autopilot.is_mission_mode(m) => return Some(Hold::Mode(m)),
            _ => {}
        }
        if !self.vehicle.armed {
            return Some(Hold::Disarmed);
        }
        None
    }

    /// Waits out a pause. `Ok(None)`: resumed; `Ok(Some(why))`: give up.
    fn wait_pause(&mut self, why: Hold, stop: &AtomicBool) -> Result<Option<String>, BridgeError> {
        let detail = match why {
            Hold::Link => "link lost".to_string(),
            Hold::Mode(m) => format!(
                "mode {} (not ours: never overridden)",
                self.cfg.autopilot.mode_name(m)
            ),
            Hold::Stale => "no fresh LOCAL_POSITION_NED".to_string(),
            Hold::Disarmed => "vehicle disarmed".to_string(),
        };
        self.event(EventKind::Paused, detail.clone());
        if why == Hold::Disarmed {
            return Ok(Some(detail));
        }
        let deadline = self.clock.now() + self.cfg.pause_timeout_s;
        if self.wait_until(deadline, stop, |b| b.hold().is_none())? {
            self.event(EventKind::Resumed, String::new());
            return Ok(None);
        }
        let still = self.hold();
        Ok(Some(format!(
            "paused {} s: {still:?}",
            self.cfg.pause_timeout_s
        )))
    }

    fn mission(&mut self, stop: &AtomicBool) -> Result<Outcome, BridgeError> {
        let sc = self.cfg.scenario.clone();
        let mut twin = Env::new(sc.clone())?;
        twin.reset(self.cfg.seed);
        let t_d = f64::from(sc.slot_s);
        let mut target = sc.uav_start_m;
        let down = self.altitude_ned();
        let [n0, e0] = self.frame.to_ned(target);
        let mut prev_ned = [n0, e0, down];
        self.stream = Some(Stream::fixed(prev_ned));
        let mut obs = [0.0f32; OBS_MAX];
        let mut p_u_prev: Option<f32> = None;
        let mut anchor = self.clock.now();
        let mut since_anchor = 0u32;
        let mut k = 0u32;
        // T slots, then one more boundary to close the last one
        while k <= sc.slots {
            let start = anchor + f64::from(since_anchor) * t_d;
            let mut paused = None;
            self.wait_until(start, stop, |b| {
                paused = b.hold_hard();
                paused.is_some()
            })?;
            if paused.is_none() {
                paused = self.hold_hard();
            }
            if paused.is_none() && !self.fresh() {
                // a late sample: wait for a fresh one, keeping the slot clock
                let t = self.clock.now() + self.cfg.stale_s;
                if !self.wait_until(t, stop, |b| b.fresh())? {
                    paused = Some(Hold::Stale);
                }
            }
            if let Some(why) = paused {
                if let Some(give_up) = self.wait_pause(why, stop)? {
                    return Ok(Outcome::Aborted(give_up));
                }
                anchor = self.clock.now();
                since_anchor = 0;
                continue;
            }
            let now = self.clock.now();
            if now - start > 0.1 * t_d {
                self.report.late_slots += 1;
            }
            let Some((t_rx, ned, _)) = self.vehicle.position else {
                continue;
            };
            // the sample carried to the slot boundary with its velocity
            // (at most `stale_s` old: a 20 Hz stream is up to 50 ms behind)
            let age = (now - t_rx) as f32;
            let [vn, ve] = self.vehicle.velocity_ne;
            let reported = self.frame.from_ned(ned[0] + vn * age, ned[1] + ve * age);
            if let Some(p) = p_u_prev {
                // close the previous slot in the twin at the flown position
                let _ = twin.step_at(reported, p);
            }
            if k == sc.slots {
                break;
            }
            let n = twin.observe(&mut obs).unwrap_or(0);
            let t0 = Instant::now();
            let result = self.kernel.act(&obs[..n], &mut self.scratch);
            let inference_us = t0.elapsed().as_secs_f32() * 1e6;
            // a kernel error (non-finite output, say) or a non-finite action
            // flies SAFE_ACTION: hold the last target at minimum power
            let (u, refused) = match result {
                Ok(u) if u.iter().all(|v| v.is_finite()) => (u, false),
                _ => (SAFE_ACTION, true),
            };
            self.report.refused_actions += refused as u32;
            let (ax, ay, p_u) = controls(&sc, u.map(|v| v.clamp(-1.0, 1.0)));
            target = self.frame.fence([target[0] + ax, target[1] + ay]);
            let [tn, te] = self.frame.to_ned(target);
            let ned_target = [tn, te, down];
            // the reference moves from the previous target to this one
            // along the slot (position only without the feed-forward)
            let st = Stream {
                from: prev_ned,
                to: ned_target,
                t0: now,
                dur: t_d,
            };
            prev_ned = ned_target;
            self.stream = Some(st);
            let stamp = ms(now);
            let sp = self.setpoint(&st, now);
            self.send(&sp);
            self.send(&msg::wpt_power(stamp, p_u));
            p_u_prev = Some(p_u);
            k += 1;
            since_anchor += 1;
            let rec = SlotRecord {
                slot: k,
                t_s: now,
                action: u,
                refused,
                target_m: target,
                target_ned: ned_target,
                reported_m: reported,
                reported_alt_m: -ned[2],
                sample_age_s: now - t_rx,
                p_u_w: p_u,
                inference_us,
            };
            if let Some(l) = self.log.as_mut() {
                // flushed every slot: a killed bridge leaves its log
                let _ = l.slot(&rec).and_then(|()| l.0.flush());
            }
            self.report.slots.push(rec);
        }
        Ok(Outcome::Completed)
    }

    fn finish(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let cmd = match self.cfg.end {
            EndAction::Rtl => MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            EndAction::Land => MavCmd::MAV_CMD_NAV_LAND,
        };
        self.command(
            cmd,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, 0.0],
            stop,
        )?;
        self.stream = None;
        let (distance, altitude) = self.vehicle.position.map_or((0.0, 0.0), |(_, p, _)| {
            (f64::from(p[0].hypot(p[1])), f64::from(-p[2]))
        });
        let limit = self
            .cfg
            .landing_timeout_s
            .unwrap_or_else(|| match self.cfg.end {
                EndAction::Rtl => landing_limit_s(distance, altitude),
                EndAction::Land => landing_limit_s(0.0, altitude),
            });
        if limit > 0.0 {
            self.event(
                EventKind::Handshake,
                format!("waiting up to {limit:.0} s for landed and disarmed"),
            );
            let deadline = self.clock.now() + limit;
            self.report.landed = self.wait_until(deadline, stop, |b| {
                !b.vehicle.armed && b.vehicle.position.is_some_and(|(_, p, _)| p[2] > -0.5)
            })?;
        }
        Ok(())
    }
}

fn open(address: &str, cfg: &BridgeConfig) -> Result<Link, BridgeError> {
    let mut link = Link::open(
        address,
        (cfg.system_id, cfg.component_id),
        cfg.allow_mavlink1,
    )
    .map_err(|error| BridgeError::Open {
        address: address.to_string(),
        error,
    })?;
    if cfg.allow_mavlink1 {
        link.send_v1();
    }
    Ok(link)
}

/// Mission seconds to a `time_boot_ms` stamp.
fn ms(t: f64) -> u32 {
    (t * 1000.0) as u32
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
    fn landing_limit_by_hand() {
        // overhead at 50 m: 5 s loiter + 40 m at 1.5 m/s + 10 m at 0.5 m/s
        // = 51.67 s, twice that plus 30 s
        assert!((landing_limit_s(0.0, 50.0) - 133.333).abs() < 1e-3);
        // the far corner of the default area, 424.26 m out
        let far = landing_limit_s(300.0f64.hypot(300.0), 50.0);
        assert!((far - 218.19).abs() < 0.01, "{far}");
        // on the ground: only the loiter term and the margin
        assert_eq!(landing_limit_s(0.0, -3.0), 40.0);
    }

    #[test]
    fn the_stream_moves_along_the_slot_then_holds() {
        let st = Stream {
            from: [0.0, 0.0, -50.0],
            to: [8.0, -4.0, -50.0],
            t0: 10.0,
            dur: 1.0,
        };
        let (p, v) = st.at(10.25);
        assert_eq!(p, [2.0, -1.0, -50.0]);
        assert_eq!(v, [8.0, -4.0, 0.0]);
        assert_eq!(st.at(11.0), ([8.0, -4.0, -50.0], [0.0; 3]));
        assert_eq!(
            st.at(9.0).0,
            [0.0, 0.0, -50.0],
            "before its start: the old target"
        );
        let fixed = Stream::fixed([1.0, 2.0, 3.0]);
        assert_eq!(fixed.at(123.0), ([1.0, 2.0, 3.0], [0.0; 3]));
    }

    #[test]
    fn signal_actions_parse_by_name() {
        assert_eq!("loiter".parse::<SignalAction>(), Ok(SignalAction::Loiter));
        assert!("hover".parse::<SignalAction>().unwrap_err().contains("rtl"));
    }

    #[test]
    fn bad_policy_is_an_error_not_a_panic() {
        let cfg = BridgeConfig::default();
        for blob in [&b""[..], b"ACPW", &[0xFFu8; 64][..]] {
            let r = Bridge::connect(cfg.clone(), blob, "udpout:127.0.0.1:9", None);
            assert!(matches!(r, Err(BridgeError::Weights(_))), "{:?}", r.err());
        }
    }
}
