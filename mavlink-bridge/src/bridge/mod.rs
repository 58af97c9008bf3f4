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
//! follow the flight); run core's kernel, through
//! [`aerocharge_core::residual::Pilot`]: for a residual blob (its header
//! says so) the planner runs in the twin, its action is appended to the
//! observation and the kernel's output corrects it; refuse a non-finite
//! action (the slot flies [`aerocharge_core::ops::SAFE_ACTION`]: hold, minimum power; a residual
//! flies the planner's own action); clamp to `[-1, 1]^3`;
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
use aerocharge_core::residual::Pilot;
use aerocharge_core::weights::{FitError, WeightError};
use aerocharge_core::{Env, EpisodeMetrics, Scenario, ScenarioError, OBS_MAX};

use crate::autopilot::Autopilot;
use crate::clock::{Clock, Every};
use crate::dialect::{MavCmd, MavLandedState, MavMessage, MavModeFlag, MavResult, MavType};
use crate::frame::AreaFrame;
use crate::link::{Link, LinkStats};
use crate::msg;

mod config;
mod csv_log;
mod handshake;
mod link_service;
mod mission;

pub use config::{
    BridgeConfig, BridgeError, EndAction, NotReady, SignalAction, Timeout, UnknownChoice,
};
use link_service::ms;
pub use mission::landing_limit_s;
use mission::{allowance_s, Stream, DESCENT_MPS, RETURN_MPS};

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
    /// The action was refused and the fallback flown ([`aerocharge_core::ops::SAFE_ACTION`], or a
    /// residual's planner action).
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
    /// Home's local NED position (north, east, down) that the area was
    /// placed against, from `HOME_POSITION`; `None`: the vehicle did not
    /// say, and home was taken at the local origin.
    pub home_ned: Option<[f32; 3]>,
    /// The flown episode scored by the bridge itself: every closed slot
    /// through [`Env::step_at`] at the position the vehicle reported at
    /// the slot's end and the `P_U` commanded for it, so that a flight
    /// against any autopilot, real or simulated, has its f1 (both fairness
    /// readings), data, f2 and final Jain. `slots` says how many slots were
    /// scored (`T` when the mission completed). `None` before slot 1 closes.
    pub flown: Option<EpisodeMetrics>,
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
    /// The last HOME_POSITION's local position (north, east, down), m.
    home: Option<[f32; 3]>,
}

/// The EKF flags the bridge needs before it flies: horizontal velocity and
/// absolute horizontal position.
const EKF_NAVIGATING: u16 = 0x0002 | 0x0010;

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
    /// The kernel, over the planner (run in the twin) for a residual blob.
    pilot: Pilot<'p>,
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
    on_slot: Option<SlotHook>,
    /// Home was asked for and the area placed ([`Bridge::latch_home`]).
    home_latched: bool,
    /// Take-off was commanded (or the vehicle was found airborne): from
    /// here on a signal commands `on_signal`, before it nothing.
    launched: bool,
}

/// A callback for every event as it happens ([`Bridge::on_event`]).
type EventHook = Box<dyn FnMut(&BridgeEvent) + Send>;

/// A slot closed at the position the vehicle reported at its end: what the
/// bridge scores its own flight with ([`BridgeReport::flown`]), handed to
/// [`Bridge::on_slot`] as it happens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosedSlot {
    /// Slot `k`, 1-based.
    pub slot: u32,
    /// Where the vehicle ended it, area frame, m.
    pub position_m: [f32; 2],
    /// `P_U` in force in it, W.
    pub p_u_w: f32,
    /// The target it was flying to, area frame, m.
    pub target_m: [f32; 2],
}

/// A callback for every closed slot ([`Bridge::on_slot`]).
type SlotHook = Box<dyn FnMut(&ClosedSlot) + Send>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_policy_is_an_error_not_a_panic() {
        let cfg = BridgeConfig::default();
        for blob in [&b""[..], b"ACPW", &[0xFFu8; 64][..]] {
            let r = Bridge::connect(cfg.clone(), blob, "udpout:127.0.0.1:9", None);
            assert!(matches!(r, Err(BridgeError::Weights(_))), "{:?}", r.err());
        }
    }

    #[test]
    fn a_residual_blob_connects_only_to_its_own_observation() {
        // the committed ES residual reads the `operator` observation (87
        // values) and the planner's action: flown on its own scenario it
        // connects; on the default (`paper`) scenario it is refused by name
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let blob = std::fs::read(root.join("docs/results/residual/es-copter.bin")).unwrap();
        let mut cfg = BridgeConfig::default();
        let r = Bridge::connect(cfg.clone(), &blob, "udpout:127.0.0.1:9", None);
        let e = r.err().expect("refused on the paper observation");
        assert!(matches!(e, BridgeError::Fit(_)), "{e:?}");
        assert!(
            e.to_string().contains(
                "policy (a residual of rho 0.3 on the planner) takes Operator observations of 87"
            ),
            "{e}"
        );
        cfg.scenario.observation = aerocharge_core::ObservationMode::Operator;
        cfg.scenario.motion = aerocharge_core::MotionMode::Copter;
        let b = Bridge::connect(cfg, &blob, "udpout:127.0.0.1:9", None).unwrap();
        assert_eq!(b.pilot.residual().map(|r| r.rho()), Some(0.3));
    }
}
