//! A SITL-style simulated multicopter speaking MAVLink as ArduPilot Copter
//! or PX4 does, carrying the BLS field of `aerocharge-core` to score the
//! trajectory it actually flies.
//!
//! **Vehicle.** System 1, component 1. HEARTBEAT at 1 Hz with the flavour's
//! `autopilot`, base mode and custom mode ([`crate::autopilot`]).
//! `LOCAL_POSITION_NED` and `GLOBAL_POSITION_INT` stream only at the rates
//! asked for with `MAV_CMD_SET_MESSAGE_INTERVAL` (as ArduPilot's and PX4's
//! companion links do when no stream is configured). Commands are answered
//! with COMMAND_ACK and refused as the real autopilots refuse them:
//!
//! | command | refused when | result |
//! |---|---|---|
//! | `COMPONENT_ARM_DISARM` (arm) | pre-arm checks still running (first `prearm_s`) | ArduPilot `FAILED`, PX4 `TEMPORARILY_REJECTED` |
//! | | ArduPilot in RTL / LAND / AUTO; PX4 in OFFBOARD without a setpoint stream | `DENIED` |
//! | `COMPONENT_ARM_DISARM` (disarm) | flying (without the 21196 force code) | `DENIED` |
//! | `DO_SET_MODE` | no `CUSTOM_MODE_ENABLED`, unknown mode | `DENIED` |
//! | | PX4 OFFBOARD while setpoints do not stream | `TEMPORARILY_REJECTED` |
//! | `NAV_TAKEOFF` | ArduPilot: not armed, not GUIDED, already flying | `FAILED` |
//! | | PX4 (its AUTO.TAKEOFF is not modelled) | `UNSUPPORTED` |
//! | `NAV_RETURN_TO_LAUNCH`, `NAV_LAND` | not flying | `DENIED` |
//! | anything else | always | `UNSUPPORTED` |
//!
//! Position targets (`SET_POSITION_TARGET_LOCAL_NED`, `MAV_FRAME_LOCAL_NED`,
//! position bits used) are obeyed in GUIDED / OFFBOARD only, and by
//! ArduPilot only once airborne (take-off is `NAV_TAKEOFF`'s job); PX4 takes
//! off on a z setpoint. PX4 enters OFFBOARD only while setpoints stream at
//! 2 Hz or more (at least 2 in the last second) and leaves it for
//! AUTO.LOITER as soon as they fall below that. ArduPilot GUIDED holds the last
//! target indefinitely.
//!
//! **Dynamics**, integrated at `physics_hz`. [`Dynamics::Copter`] (the
//! ArduPilot flavour's default): ArduCopter's position controller with its
//! default parameters ([`CopterParams`], [`aerocharge_core::motion`]),
//! position + velocity targets moving on at their velocity between
//! messages as in GUIDED, take-off at 2.5 m/s after a 2 s spool-up,
//! landing at 1.5 m/s then 0.5 m/s below 10 m, RTL's return, 5 s loiter and
//! descent; calibrated against a real ArduPilot SITL (`docs/mavlink.md`).
//! [`Dynamics::Agile`]: a kinematic point whose commanded velocity points
//! at the target with magnitude `min(v_max, sqrt(2 a_max d), k_p d)` (`d`
//! the distance left: it can always stop in time), the velocity moving
//! towards it by at most `a_max dt` per step; vertical likewise with climb
//! and descent limits.
//!
//! **Readiness.** No position streams for `ready_delay_s` after boot (the
//! EKF's start-up); STATUSTEXT tells the milestones, `EKF_STATUS_REPORT`
//! (ArduPilot) its flags, and arming fails until then.
//!
//! **Scoring.** The first `NAMED_VALUE_FLOAT "wpt_pwr"` received in the
//! mission mode while airborne starts the episode at `t0`. Slot `k`
//! (1-based) closes at `t0 + k t_d`: the vehicle's position then, mapped to
//! the area frame ([`AreaFrame`]), and the `P_U` the bridge stamped for that
//! slot (its `time_boot_ms` gives the slot; a lost one keeps the previous
//! power, as a charger holds its last command) go through
//! [`Env::step_at`]. The BLS field runs on the vehicle's clock: if the
//! bridge pauses, the slots keep closing with the UAV where it is.
//!
//! **Faults.** Every message in either direction is dropped with
//! probability `drop`, delayed by `latency_s`, and lost entirely during the
//! blackout interval, given in seconds after the episode start `t0` so that
//! it falls mid-mission whatever the handshake took.
//!
//! All times are simulated seconds ([`Clock`] at `speedup`).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use aerocharge_core::rng::{self, Rng};
use aerocharge_core::{Env, EpisodeMetrics, Scenario, ScenarioError};

use aerocharge_core::motion::{sqrt_controller, CopterLimits, CopterState};

use crate::autopilot::{copter, px4, Autopilot};
use crate::clock::{Clock, Every};
use crate::dialect::{
    MavCmd, MavFrame, MavLandedState, MavMessage, MavResult, MavSeverity, PositionTargetTypemask,
    COMMAND_LONG_DATA, GLOBAL_POSITION_INT_DATA, LOCAL_POSITION_NED_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use crate::frame::AreaFrame;
use crate::link::{Link, LinkStats};
use crate::msg;

mod commands;
mod config;
mod faults;
mod physics;
mod report;
mod scoring;
mod telemetry;
#[cfg(test)]
mod testkit;

pub use config::{CopterParams, Dynamics, SitlConfig, SitlError};
pub use report::{FlownSlot, SitlReport, VehicleEvent, VehicleEventKind};

/// Home of the simulated vehicle: ArduPilot SITL's default (CMAC, Canberra).
const HOME_LAT_DEG: f64 = -35.363_262;
const HOME_LON_DEG: f64 = 149.165_237;
const HOME_ALT_M: f64 = 584.0;
const EARTH_RADIUS_M: f64 = 6_378_137.0;
/// PX4's OFFBOARD watchdog window: fewer than 2 setpoints in it (below
/// 2 Hz) end OFFBOARD.
const OFFBOARD_WINDOW_S: f64 = 1.0;
/// ArduPilot's force-disarm magic number.
const FORCE_DISARM: f32 = 21196.0;

/// ArduCopter RTL's stages.
#[derive(Clone, Copy, Debug, PartialEq)]
enum RtlStage {
    /// Flying home at the return altitude.
    Return,
    /// Above home since this instant, for `rtl_loiter_s`.
    Loiter(f64),
    /// The final descent.
    Descend,
}

/// ArduPilot GUIDED drops a velocity target this long after its last
/// update (`GUIDED_TIMEOUT`), s.
const GUIDED_VELOCITY_TIMEOUT_S: f64 = 3.0;

/// The simulated vehicle and its world.
pub struct Sitl {
    cfg: SitlConfig,
    clock: Clock,
    frame: AreaFrame,
    env: Env,
    fault_rng: Rng,
    // vehicle state; positions relative to home (the local NED origin
    // plus `cfg.home_ned_m`), which the link adds and takes off
    pos: [f32; 3],
    vel: [f32; 3],
    armed: bool,
    mode: u32,
    target: Option<[f32; 3]>,
    /// Arrival times of the setpoints of the last second (and the newest).
    setpoint_times: VecDeque<f64>,
    /// Copter dynamics: the horizontal state, the feed-forward velocity of
    /// the newest setpoint (NE, m/s) and its arrival, RTL's stage and
    /// return altitude, take-off and touchdown instants.
    xy: CopterState,
    ref_vel: [f32; 2],
    last_setpoint: f64,
    rtl: RtlStage,
    rtl_z: f32,
    takeoff_at: Option<f64>,
    touchdown_at: Option<f64>,
    /// Readiness messages sent (0-3) and the 1 Hz status timer.
    ready_said: u8,
    status_timer: Every,
    intervals: [Option<f64>; 2],
    local_timer: Every,
    global_timer: Every,
    // scoring
    t0: Option<f64>,
    bridge_t0_ms: u32,
    power_by_slot: Vec<f32>,
    last_power: f32,
    takeover_done: bool,
    /// A pilot holds the sticks (after `pilot_takeover_s`): LOITER holds
    /// altitude; without one, ArduPilot's LOITER sinks.
    pilot: bool,
    landed_at: Option<f64>,
    // queues for latency: (release time, message)
    inbound: VecDeque<(f64, MavMessage)>,
    outbound: VecDeque<(f64, MavMessage)>,
    report: SitlReport,
    on_slot: Option<SlotHook>,
}

/// A callback for every scored slot as it happens ([`Sitl::on_slot`]).
pub type SlotHook = Box<dyn FnMut(&FlownSlot) + Send>;

impl Sitl {
    /// Checks the settings and boots the vehicle on the ground at home,
    /// disarmed, in STABILIZE (ArduPilot) or POSCTL (PX4).
    pub fn new(cfg: SitlConfig) -> Result<Sitl, SitlError> {
        cfg.validate()?;
        let mut env = Env::new(cfg.scenario.clone())?;
        env.reset(cfg.seed);
        let mut mode = match cfg.flavour {
            Autopilot::ArduPilot => copter::STABILIZE,
            Autopilot::Px4 => px4::POSCTL,
        };
        let (mut pos, mut armed, mut target) = ([0.0; 3], false, None);
        if let Some(alt) = cfg.start_airborne_m {
            mode = cfg.flavour.mission_mode();
            pos = [0.0, 0.0, -alt];
            armed = true;
            target = Some(pos);
        }
        let report = SitlReport {
            flavour: cfg.flavour,
            seed: cfg.seed,
            metrics: *env.metrics(),
            slots_scored: 0,
            t0_s: None,
            track: Vec::new(),
            setpoints: 0,
            setpoints_refused: 0,
            setpoints_outside_area: 0,
            max_setpoint_gap_s: 0.0,
            wpt_power_msgs: 0,
            set_mode_after_takeover: 0,
            offboard_losses: 0,
            dropped: 0,
            blacked_out: 0,
            noise_sent: 0,
            distance_m: 0.0,
            max_speed_mps: 0.0,
            final_mode: String::new(),
            final_alt_m: 0.0,
            armed: false,
            landed: true,
            link: LinkStats::default(),
            io_errors: 0,
            events: Vec::new(),
            max_loop_gap_ms: 0.0,
            frozen_s: 0.0,
            blackout_wall: None,
        };
        Ok(Sitl {
            frame: AreaFrame::new(&cfg.scenario, cfg.origin_m, cfg.heading_deg),
            clock: Clock::new(cfg.speedup),
            fault_rng: rng::seeded(cfg.fault_seed),
            env,
            pos,
            vel: [0.0; 3],
            armed,
            mode,
            target,
            setpoint_times: VecDeque::new(),
            xy: CopterState::at_rest([0.0; 2]),
            ref_vel: [0.0; 2],
            last_setpoint: f64::NEG_INFINITY,
            rtl: RtlStage::Return,
            rtl_z: 0.0,
            takeoff_at: None,
            touchdown_at: None,
            ready_said: 0,
            status_timer: Every::new(1.0, 0.0),
            intervals: [None, None],
            local_timer: Every::new(1.0, 0.0),
            global_timer: Every::new(1.0, 0.0),
            t0: None,
            bridge_t0_ms: 0,
            power_by_slot: vec![f32::NAN; cfg.scenario.slots as usize + 2],
            last_power: cfg.scenario.p_u_min_w,
            takeover_done: false,
            pilot: false,
            landed_at: None,
            inbound: VecDeque::new(),
            outbound: VecDeque::new(),
            report,
            on_slot: None,
            cfg,
        })
    }

    /// Called with every slot as it is scored (a live view, say).
    pub fn on_slot(&mut self, f: impl FnMut(&FlownSlot) + Send + 'static) {
        self.on_slot = Some(Box::new(f));
    }

    /// Flies until the episode is scored and the vehicle has landed and
    /// disarmed, `stop` is set, or `max_time_s` passes. I/O errors on the
    /// link are counted and the loop goes on (UDP has no connection to lose).
    pub fn run(mut self, link: &mut Link, stop: &AtomicBool) -> SitlReport {
        let dt = 1.0 / self.cfg.physics_hz;
        let mut heartbeat = Every::new(1.0, 0.0);
        let mut physics_t = 0.0;
        let mut last_pass = Instant::now();
        loop {
            let gap = last_pass.elapsed().as_secs_f64() * 1e3;
            self.report.max_loop_gap_ms = self.report.max_loop_gap_ms.max(gap);
            last_pass = Instant::now();
            let now = self.clock.now();
            if stop.load(Ordering::Relaxed) || now > self.cfg.max_time_s {
                break;
            }
            while physics_t + dt <= now {
                physics_t += dt;
                self.physics(dt as f32, physics_t);
                self.score(physics_t);
            }
            loop {
                match link.poll() {
                    Ok(Some((_, m))) => self.receive(now, m),
                    Ok(None) => break,
                    Err(e) => {
                        self.io_error(now, format!("link read error: {e}"));
                        break;
                    }
                }
            }
            while self.inbound.front().is_some_and(|(t, _)| *t <= now) {
                if let Some((_, m)) = self.inbound.pop_front() {
                    self.handle(now, m);
                }
            }
            self.watchdogs(now);
            if heartbeat.due(now) {
                let flying = self.airborne();
                self.emit(
                    now,
                    msg::vehicle_heartbeat(self.cfg.flavour, self.mode, self.armed, flying),
                );
            }
            self.telemetry(now);
            while self.outbound.front().is_some_and(|(t, _)| *t <= now) {
                if let Some((_, m)) = self.outbound.pop_front() {
                    if let Err(e) = link.send(&m) {
                        self.io_error(now, format!("link write error: {e}"));
                    }
                    if self.cfg.noise > 0.0 && rng::bernoulli(&mut self.fault_rng, self.cfg.noise) {
                        let junk = self.noise();
                        if link.send_noise(&junk).is_ok() {
                            self.report.noise_sent += 1;
                        }
                    }
                }
            }
            if self.finished(now) {
                break;
            }
            self.clock.sleep_towards(now + dt);
        }
        self.finish(link.stats)
    }
}
