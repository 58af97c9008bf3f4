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

mod config;
mod report;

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
    // vehicle state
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
    landed_at: Option<f64>,
    // queues for latency: (release time, message)
    inbound: VecDeque<(f64, MavMessage)>,
    outbound: VecDeque<(f64, MavMessage)>,
    report: SitlReport,
}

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
            frame: AreaFrame::with_origin(&cfg.scenario, cfg.origin_m),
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
            landed_at: None,
            inbound: VecDeque::new(),
            outbound: VecDeque::new(),
            report,
            cfg,
        })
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

    /// Scored, landed and disarmed for 3 s (so the last heartbeats and
    /// positions tell the bridge).
    fn finished(&mut self, now: f64) -> bool {
        let down =
            self.report.slots_scored >= self.cfg.scenario.slots && !self.armed && !self.airborne();
        match (down, self.landed_at) {
            (false, _) => {
                self.landed_at = None;
                false
            }
            (true, None) => {
                self.landed_at = Some(now);
                false
            }
            (true, Some(t)) => now - t >= 3.0,
        }
    }

    fn finish(mut self, link: LinkStats) -> SitlReport {
        self.report.metrics = *self.env.metrics();
        self.report.final_mode = self.cfg.flavour.mode_name(self.mode);
        self.report.armed = self.armed;
        self.report.landed = !self.airborne();
        self.report.link = link;
        self.report.frozen_s = self.clock.frozen().as_secs_f64();
        self.report
    }

    fn airborne(&self) -> bool {
        self.pos[2] < -0.2
    }

    fn event(&mut self, t: f64, kind: VehicleEventKind, what: String) {
        self.report.events.push(VehicleEvent { t_s: t, kind, what });
    }

    /// An I/O error, logged once per second at most (a closed TCP peer
    /// fails every pass).
    fn io_error(&mut self, t: f64, what: String) {
        self.report.io_errors += 1;
        let quiet = self
            .report
            .events
            .iter()
            .rev()
            .find(|e| e.kind == VehicleEventKind::Link)
            .is_some_and(|e| t - e.t_s < 1.0);
        if !quiet {
            self.event(t, VehicleEventKind::Link, what);
        }
    }

    /// True while the blackout cuts the link.
    fn blacked_out(&mut self, now: f64) -> bool {
        let (Some((a, b)), Some(t0)) = (self.cfg.blackout, self.t0) else {
            return false;
        };
        let on = now >= t0 + a && now < t0 + b;
        match (on, &mut self.report.blackout_wall) {
            (true, None) => {
                let w = Instant::now();
                self.report.blackout_wall = Some((w, w));
                self.event(
                    now,
                    VehicleEventKind::Fault,
                    format!("blackout {a}..{b} s after t0 begins"),
                );
            }
            (true, Some((_, end))) => *end = Instant::now(),
            _ => {}
        }
        on
    }

    /// One burst of line noise (see [`SitlConfig::noise`]).
    fn noise(&mut self) -> Vec<u8> {
        let r = &mut self.fault_rng;
        let kind = (rng::uniform(r) * 3.0) as u32;
        let n = 12 + (rng::uniform(r) * 100.0) as usize;
        let mut junk: Vec<u8> = (0..n).map(|_| (rng::uniform(r) * 256.0) as u8).collect();
        match kind {
            0 => {
                // random bytes with stray STX markers
                junk[n / 3] = 0xFD;
                junk[n / 2] = 0xFE;
            }
            1 => {
                // a well-formed frame of an unknown message id, 0xABCDEF
                junk[0] = 0xFD;
                junk[2] = 0;
                junk[7..10].copy_from_slice(&[0xEF, 0xCD, 0xAB]);
            }
            _ => {
                // a CRC-valid HEARTBEAT whose MAV_TYPE (200) does not exist
                let hb = msg::vehicle_heartbeat(self.cfg.flavour, self.mode, self.armed, true);
                let f = msg::undecodable_frame((1, 1), &hb);
                if !f.is_empty() {
                    junk = f;
                }
            }
        }
        junk
    }

    /// The fault injector: true when this message is lost.
    fn lost(&mut self, now: f64) -> bool {
        if self.blacked_out(now) {
            self.report.blacked_out += 1;
            return true;
        }
        if self.cfg.drop > 0.0 && rng::bernoulli(&mut self.fault_rng, self.cfg.drop) {
            self.report.dropped += 1;
            return true;
        }
        false
    }

    fn receive(&mut self, now: f64, m: MavMessage) {
        if self.lost(now) {
            return;
        }
        if self.cfg.latency_s > 0.0 {
            self.inbound.push_back((now + self.cfg.latency_s, m));
        } else {
            self.handle(now, m);
        }
    }

    fn emit(&mut self, now: f64, m: MavMessage) {
        if self.lost(now) {
            return;
        }
        self.outbound.push_back((now + self.cfg.latency_s, m));
    }

    fn for_us(sys: u8, comp: u8) -> bool {
        (sys == 1 || sys == 0) && (comp == 1 || comp == 0)
    }

    fn handle(&mut self, now: f64, m: MavMessage) {
        match m {
            MavMessage::COMMAND_LONG(c) if Self::for_us(c.target_system, c.target_component) => {
                let result = self.command(now, &c);
                self.event(
                    now,
                    VehicleEventKind::Command,
                    format!("{:?} -> {:?}", c.command, result),
                );
                self.emit(now, msg::ack(c.command, result));
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => self.setpoint(now, &s),
            MavMessage::NAMED_VALUE_FLOAT(v) if msg::value_name(&v) == msg::WPT_POWER_NAME => {
                self.report.wpt_power_msgs += 1;
                if !v.value.is_finite() {
                    return;
                }
                let p = v
                    .value
                    .clamp(self.cfg.scenario.p_u_min_w, self.cfg.scenario.p_u_max_w);
                if self.t0.is_none() {
                    if !(self.cfg.flavour.is_mission_mode(self.mode) && self.airborne()) {
                        return;
                    }
                    self.t0 = Some(now);
                    self.report.t0_s = Some(now);
                    self.bridge_t0_ms = v.time_boot_ms;
                    self.event(
                        now,
                        VehicleEventKind::Episode,
                        "episode starts (first wpt_pwr)".into(),
                    );
                }
                // the slot the bridge stamped: 1 + whole slots since its first
                let slot_ms = f64::from(self.cfg.scenario.slot_s) * 1000.0;
                let k = (f64::from(v.time_boot_ms.wrapping_sub(self.bridge_t0_ms)) / slot_ms)
                    .round() as usize
                    + 1;
                if let Some(s) = self.power_by_slot.get_mut(k) {
                    *s = p;
                }
            }
            _ => {}
        }
    }

    /// PX4's offboard-signal check: at least 2 setpoints in the last
    /// second (2 Hz).
    fn setpoint_stream_alive(&self, now: f64) -> bool {
        self.setpoint_times
            .iter()
            .filter(|&&t| now - t <= OFFBOARD_WINDOW_S)
            .count()
            >= 2
    }

    fn setpoint(&mut self, now: f64, s: &SET_POSITION_TARGET_LOCAL_NED_DATA) {
        let pos_ignored = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE;
        if !Self::for_us(s.target_system, s.target_component)
            || s.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED
            || s.type_mask.intersects(pos_ignored)
            || !(s.x.is_finite() && s.y.is_finite() && s.z.is_finite())
        {
            self.report.setpoints_refused += 1;
            return;
        }
        self.report.setpoints += 1;
        if !self.frame.contains(self.frame.from_ned(s.x, s.y), 0.5) {
            self.report.setpoints_outside_area += 1;
        }
        // the newest entry is never pruned: it is the previous setpoint
        if let (Some(_), Some(&last)) = (self.t0, self.setpoint_times.back()) {
            if self.cfg.flavour.is_mission_mode(self.mode) {
                let gap = now - last;
                self.report.max_setpoint_gap_s = self.report.max_setpoint_gap_s.max(gap);
            }
        }
        self.setpoint_times.push_back(now);
        while self
            .setpoint_times
            .front()
            .is_some_and(|&t| now - t > OFFBOARD_WINDOW_S)
        {
            self.setpoint_times.pop_front();
        }
        let obey = self.cfg.flavour.is_mission_mode(self.mode)
            && self.armed
            && match self.cfg.flavour {
                Autopilot::ArduPilot => self.airborne(),
                Autopilot::Px4 => true,
            };
        if obey {
            self.target = Some([s.x, s.y, s.z.min(0.0)]);
            let vel_ignored = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE;
            self.ref_vel =
                if !s.type_mask.intersects(vel_ignored) && s.vx.is_finite() && s.vy.is_finite() {
                    [s.vx, s.vy]
                } else {
                    [0.0; 2]
                };
            self.last_setpoint = now;
        }
    }

    fn set_mode(&mut self, now: f64, mode: u32, why: &str) {
        if mode == self.mode {
            return;
        }
        let ap = self.cfg.flavour;
        self.event(
            now,
            VehicleEventKind::Mode,
            format!(
                "mode {} -> {} ({why})",
                ap.mode_name(self.mode),
                ap.mode_name(mode)
            ),
        );
        self.mode = mode;
        self.ref_vel = [0.0; 2];
        if mode == ap.hold_mode()
            || mode == px4::POSCTL
            || mode == ap.mission_mode()
            || mode == ap.land_mode()
        {
            // hold where we are until told otherwise (LAND: descend here)
            self.target = self.airborne().then_some(self.pos);
        }
        if mode == ap.rtl_mode() {
            self.rtl = RtlStage::Return;
            self.rtl_z = self.pos[2].min(-self.cfg.copter.rtl_alt_m);
        }
    }

    /// The EKF navigates on GPS: positions flow and arming may pass.
    fn ready(&self, now: f64) -> bool {
        self.cfg.start_airborne_m.is_some() || now >= self.cfg.ready_delay_s
    }

    /// MAVLink's landed state of the vehicle now.
    fn landed_state(&self) -> MavLandedState {
        let ap = self.cfg.flavour;
        if !self.airborne() {
            if self.armed && self.takeoff_at.is_some() && self.target.is_some_and(|t| t[2] < -0.5) {
                MavLandedState::MAV_LANDED_STATE_TAKEOFF
            } else {
                MavLandedState::MAV_LANDED_STATE_ON_GROUND
            }
        } else if self.mode == ap.land_mode()
            || (self.mode == ap.rtl_mode() && self.rtl == RtlStage::Descend)
        {
            MavLandedState::MAV_LANDED_STATE_LANDING
        } else {
            MavLandedState::MAV_LANDED_STATE_IN_AIR
        }
    }

    fn known_mode(&self, mode: u32) -> bool {
        match self.cfg.flavour {
            Autopilot::ArduPilot => matches!(
                mode,
                copter::STABILIZE
                    | copter::AUTO
                    | copter::GUIDED
                    | copter::LOITER
                    | copter::RTL
                    | copter::LAND
            ),
            Autopilot::Px4 => matches!(
                mode,
                px4::POSCTL | px4::LOITER | px4::RTL | px4::LAND | px4::OFFBOARD
            ),
        }
    }

    fn command(&mut self, now: f64, c: &COMMAND_LONG_DATA) -> MavResult {
        let ap = self.cfg.flavour;
        match c.command {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let slot = match c.param1 {
                    p if p == msg::ID_LOCAL_POSITION_NED as f32 => 0,
                    p if p == msg::ID_GLOBAL_POSITION_INT as f32 => 1,
                    _ => return MavResult::MAV_RESULT_UNSUPPORTED,
                };
                let us = c.param2;
                let period = if us < 0.0 {
                    None
                } else if us == 0.0 {
                    Some(0.25) // the default rate, 4 Hz
                } else if us.is_finite() {
                    Some((f64::from(us) * 1e-6).max(0.001))
                } else {
                    return MavResult::MAV_RESULT_DENIED;
                };
                self.intervals[slot] = period;
                let timer = Every::new(period.unwrap_or(1.0), now);
                if slot == 0 {
                    self.local_timer = timer;
                } else {
                    self.global_timer = timer;
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if self.takeover_done {
                    self.report.set_mode_after_takeover += 1;
                }
                let Some(mode) = ap.decode_set_mode(c.param1, c.param2, c.param3) else {
                    return MavResult::MAV_RESULT_DENIED;
                };
                if !self.known_mode(mode) {
                    return MavResult::MAV_RESULT_DENIED;
                }
                if ap == Autopilot::Px4 && mode == px4::OFFBOARD && !self.setpoint_stream_alive(now)
                {
                    return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
                }
                self.set_mode(now, mode, "DO_SET_MODE");
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if c.param1 == 1.0 {
                    if self.armed {
                        return MavResult::MAV_RESULT_ACCEPTED;
                    }
                    if now < self.cfg.prearm_s || !self.ready(now) {
                        self.emit(
                            now,
                            msg::statustext(
                                MavSeverity::MAV_SEVERITY_CRITICAL,
                                "PreArm: Need Position Estimate",
                            ),
                        );
                        return match ap {
                            Autopilot::ArduPilot => MavResult::MAV_RESULT_FAILED,
                            Autopilot::Px4 => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                        };
                    }
                    let refused = match ap {
                        Autopilot::ArduPilot => {
                            matches!(self.mode, copter::RTL | copter::LAND | copter::AUTO)
                        }
                        Autopilot::Px4 => {
                            self.mode == px4::OFFBOARD && !self.setpoint_stream_alive(now)
                        }
                    };
                    if refused {
                        return MavResult::MAV_RESULT_DENIED;
                    }
                    self.armed = true;
                    self.event(now, VehicleEventKind::Arming, "armed".into());
                    MavResult::MAV_RESULT_ACCEPTED
                } else if c.param1 == 0.0 {
                    if self.airborne() && c.param2 != FORCE_DISARM {
                        return MavResult::MAV_RESULT_DENIED;
                    }
                    self.armed = false;
                    self.event(now, VehicleEventKind::Arming, "disarmed".into());
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => match ap {
                Autopilot::Px4 => MavResult::MAV_RESULT_UNSUPPORTED,
                Autopilot::ArduPilot => {
                    let alt = c.param7;
                    if !self.armed
                        || self.mode != copter::GUIDED
                        || self.airborne()
                        || !(alt.is_finite() && alt > 0.0)
                    {
                        return MavResult::MAV_RESULT_FAILED;
                    }
                    self.target = Some([self.pos[0], self.pos[1], -alt]);
                    self.takeoff_at = Some(now);
                    MavResult::MAV_RESULT_ACCEPTED
                }
            },
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH | MavCmd::MAV_CMD_NAV_LAND => {
                if !self.airborne() || !self.armed {
                    return MavResult::MAV_RESULT_DENIED;
                }
                let mode = if c.command == MavCmd::MAV_CMD_NAV_LAND {
                    ap.land_mode()
                } else {
                    ap.rtl_mode()
                };
                self.set_mode(now, mode, "command");
                MavResult::MAV_RESULT_ACCEPTED
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    /// The PX4 OFFBOARD watchdog and the scripted pilot.
    fn watchdogs(&mut self, now: f64) {
        let ap = self.cfg.flavour;
        if ap == Autopilot::Px4 && self.mode == px4::OFFBOARD && !self.setpoint_stream_alive(now) {
            self.report.offboard_losses += 1;
            self.set_mode(now, px4::LOITER, "offboard setpoints lost");
        }
        if let (Some(t0), Some(after)) = (self.t0, self.cfg.pilot_takeover_s) {
            if !self.takeover_done && now >= t0 + after {
                self.takeover_done = true;
                self.set_mode(now, ap.hold_mode(), "pilot takes over");
            }
        }
    }

    /// One physics step: the position controller for the current mode.
    fn physics(&mut self, dt: f32, now: f64) {
        match self.cfg.dynamics {
            Dynamics::Agile => self.physics_agile(dt, now),
            Dynamics::Copter => self.physics_copter(dt, now),
        }
    }

    /// [`Dynamics::Copter`]: ArduCopter's horizontal controller
    /// ([`CopterState::step`]) behind the mode's reference, the vertical
    /// `sqrt_controller` limited to `climb_mps` / `descent_mps` at
    /// `accel_z_mps2`, landing at `descent_mps` down to `land_alt_low_m`
    /// and at `land_speed_mps` below, RTL's return, loiter and descent.
    fn physics_copter(&mut self, dt: f32, now: f64) {
        let ap = self.cfg.flavour;
        let p = self.cfg.copter;
        if self.xy.pos != [self.pos[0], self.pos[1]] {
            // moved from outside the controller (a test, a reset)
            self.xy = CopterState {
                pos: [self.pos[0], self.pos[1]],
                vel: [self.vel[0], self.vel[1]],
                acc: [0.0; 2],
            };
        }
        if !self.armed {
            if !self.airborne() {
                self.vel = [0.0; 3];
                self.xy = CopterState::at_rest([self.pos[0], self.pos[1]]);
            }
            return;
        }
        // the horizontal reference (position, feed-forward) and the
        // altitude goal (None: land here)
        let here = [self.pos[0], self.pos[1]];
        let home = [0.0f32, 0.0];
        let (r_xy, r_v, z_goal): ([f32; 2], [f32; 2], Option<f32>) = if self.mode == ap.land_mode()
        {
            let t = self.target.map_or(here, |t| [t[0], t[1]]);
            (t, [0.0; 2], None)
        } else if self.mode == ap.rtl_mode() {
            match self.rtl {
                RtlStage::Return => {
                    let d = (here[0] - home[0]).hypot(here[1] - home[1]);
                    let v = self.vel[0].hypot(self.vel[1]);
                    if d < 2.0 && v < 0.5 {
                        self.rtl = RtlStage::Loiter(now);
                    }
                    (home, [0.0; 2], Some(self.rtl_z))
                }
                RtlStage::Loiter(since) => {
                    if now - since >= p.rtl_loiter_s {
                        self.rtl = RtlStage::Descend;
                    }
                    (home, [0.0; 2], Some(self.rtl_z))
                }
                RtlStage::Descend => (home, [0.0; 2], None),
            }
        } else if self.mode == copter::STABILIZE && ap == Autopilot::ArduPilot {
            return;
        } else {
            let Some(mut t) = self.target else {
                if !self.airborne() {
                    self.vel = [0.0; 3];
                }
                return;
            };
            let mut v = [0.0; 2];
            if ap.is_mission_mode(self.mode)
                && now - self.last_setpoint <= GUIDED_VELOCITY_TIMEOUT_S
            {
                // a position + velocity target moves on at its velocity
                // until the next one arrives
                v = self.ref_vel;
                t[0] += v[0] * dt;
                t[1] += v[1] * dt;
                self.target = Some(t);
            }
            ([t[0], t[1]], v, Some(t[2]))
        };
        // horizontal: only in the air (a copter on the ground does not slide)
        if self.airborne() {
            self.xy.step(&p.horizontal, r_xy, r_v, dt);
        } else {
            self.xy = CopterState::at_rest(here);
        }
        let before = here;
        self.pos[0] = self.xy.pos[0];
        self.pos[1] = self.xy.pos[1];
        self.vel[0] = self.xy.vel[0];
        self.vel[1] = self.xy.vel[1];
        // vertical (down positive)
        let spooling = self
            .takeoff_at
            .is_some_and(|t| now < t + p.takeoff_delay_s && !self.airborne());
        let vz_want = match z_goal {
            _ if spooling => 0.0,
            None => {
                if -self.pos[2] > p.land_alt_low_m {
                    p.descent_mps
                } else {
                    p.land_speed_mps
                }
            }
            Some(z) => {
                let e = z - self.pos[2];
                let v = sqrt_controller(e.abs(), p.pos_z_gain, p.accel_z_mps2);
                (v * e.signum()).clamp(-p.climb_mps, p.descent_mps)
            }
        };
        let az = p.accel_z_mps2 * dt;
        self.vel[2] += (vz_want - self.vel[2]).clamp(-az, az);
        self.pos[2] += self.vel[2] * dt;
        if self.pos[2] >= 0.0 {
            self.pos[2] = 0.0;
            self.vel[2] = self.vel[2].min(0.0);
            if z_goal.is_none() {
                self.vel = [0.0; 3];
                self.xy = CopterState::at_rest([self.pos[0], self.pos[1]]);
                let since = *self.touchdown_at.get_or_insert(now);
                if now - since >= p.disarm_delay_s {
                    self.armed = false;
                    self.touchdown_at = None;
                    self.takeoff_at = None;
                    self.event(now, VehicleEventKind::Arming, "landed, disarmed".into());
                }
            }
        } else {
            self.touchdown_at = None;
        }
        self.record_motion(before);
    }

    /// [`Dynamics::Agile`]: the speed- and acceleration-limited point.
    fn physics_agile(&mut self, dt: f32, now: f64) {
        let ap = self.cfg.flavour;
        let land_target = |p: [f32; 3]| [p[0], p[1], 0.0];
        let goal = if !self.armed {
            None
        } else if self.mode == ap.land_mode() {
            Some(land_target(self.pos))
        } else if self.mode == ap.rtl_mode() {
            let h = (self.pos[0] * self.pos[0] + self.pos[1] * self.pos[1]).sqrt();
            Some(if h > 1.0 {
                [0.0, 0.0, self.pos[2]]
            } else {
                [0.0, 0.0, 0.0]
            })
        } else if self.mode == copter::STABILIZE && ap == Autopilot::ArduPilot {
            None
        } else {
            self.target
        };
        let Some(goal) = goal else {
            if !self.airborne() {
                self.vel = [0.0; 3];
            }
            return;
        };
        let c = &self.cfg;
        // horizontal
        let (ex, ey) = (goal[0] - self.pos[0], goal[1] - self.pos[1]);
        let d = (ex * ex + ey * ey).sqrt();
        let speed = c
            .max_speed_mps
            .min((2.0 * c.max_accel_mps2 * d).sqrt())
            .min(c.position_gain * d);
        let want = if d > 1e-6 {
            [ex / d * speed, ey / d * speed]
        } else {
            [0.0, 0.0]
        };
        let (dvx, dvy) = (want[0] - self.vel[0], want[1] - self.vel[1]);
        let dv = (dvx * dvx + dvy * dvy).sqrt();
        let k = if dv > c.max_accel_mps2 * dt {
            c.max_accel_mps2 * dt / dv
        } else {
            1.0
        };
        self.vel[0] += dvx * k;
        self.vel[1] += dvy * k;
        // vertical (down positive)
        let ez = goal[2] - self.pos[2];
        let vz_lim = if ez < 0.0 { c.climb_mps } else { c.descent_mps };
        let vz_want = if goal[2] >= 0.0 {
            // landing: descend at the landing speed until touchdown
            c.descent_mps.min(1.0 + ez.max(0.0))
        } else {
            (c.position_gain * ez).clamp(-vz_lim, vz_lim)
        };
        let az = 2.0 * c.max_accel_mps2.min(10.0) * dt;
        self.vel[2] += (vz_want - self.vel[2]).clamp(-az, az);
        let before = [self.pos[0], self.pos[1]];
        for i in 0..3 {
            self.pos[i] += self.vel[i] * dt;
        }
        if self.pos[2] >= 0.0 {
            // on the ground
            self.pos[2] = 0.0;
            self.vel[2] = self.vel[2].min(0.0);
            if goal[2] >= 0.0 && self.vel[2] >= 0.0 {
                self.vel = [0.0; 3];
                let landing = self.mode == ap.land_mode() || self.mode == ap.rtl_mode();
                if landing && self.armed {
                    self.armed = false;
                    self.event(now, VehicleEventKind::Arming, "landed, disarmed".into());
                }
            }
        }
        self.record_motion(before);
    }

    /// Adds the horizontal step from `before` to the distance flown and
    /// keeps the highest horizontal speed.
    fn record_motion(&mut self, before: [f32; 2]) {
        let step = ((self.pos[0] - before[0]).powi(2) + (self.pos[1] - before[1]).powi(2)).sqrt();
        self.report.distance_m += f64::from(step);
        let v = (self.vel[0] * self.vel[0] + self.vel[1] * self.vel[1]).sqrt();
        self.report.max_speed_mps = self.report.max_speed_mps.max(v);
    }

    /// Closes every slot due by `now` (see the module docs).
    fn score(&mut self, now: f64) {
        let Some(t0) = self.t0 else { return };
        let slot_s = f64::from(self.cfg.scenario.slot_s);
        while self.report.slots_scored < self.cfg.scenario.slots
            && now >= t0 + f64::from(self.report.slots_scored + 1) * slot_s
        {
            let k = self.report.slots_scored as usize + 1;
            if let Some(&p) = self.power_by_slot.get(k) {
                if p.is_finite() {
                    self.last_power = p;
                }
            }
            let area = self.frame.from_ned(self.pos[0], self.pos[1]);
            if self.env.step_at(area, self.last_power).is_err() {
                break;
            }
            let s = self.env.last_slot();
            self.report.track.push(FlownSlot {
                slot: s.t,
                x_m: s.position_m[0],
                y_m: s.position_m[1],
                altitude_m: -self.pos[2],
                p_u_w: s.p_u_w,
                data_bits: s.data_total_bits,
            });
            self.report.slots_scored += 1;
            if self.report.slots_scored == self.cfg.scenario.slots {
                self.event(now, VehicleEventKind::Episode, "episode scored".into());
            }
        }
    }

    fn telemetry(&mut self, now: f64) {
        let ms = (now * 1000.0) as u32;
        let delay = self.cfg.ready_delay_s;
        if self.cfg.start_airborne_m.is_none() && delay > 0.0 {
            const SAID: [(f64, &str); 3] = [
                (0.25, "GPS 1: detected as u-blox at 230400 baud"),
                (0.5, "EKF3 IMU0 origin set"),
                (1.0, "EKF3 IMU0 is using GPS"),
            ];
            while let Some(&(at, text)) = SAID.get(usize::from(self.ready_said)) {
                if now < at * delay {
                    break;
                }
                self.ready_said += 1;
                self.event(now, VehicleEventKind::Says, format!("says: {text}"));
                self.emit(now, msg::statustext(MavSeverity::MAV_SEVERITY_INFO, text));
            }
        }
        if self.status_timer.due(now) {
            if self.cfg.flavour == Autopilot::ArduPilot {
                let flags = if self.ready(now) {
                    msg::EKF_READY
                } else {
                    0x0001 | 0x0080 // attitude, constant-position mode
                };
                self.emit(now, msg::ekf_status(flags));
            }
            let landed = self.landed_state();
            self.emit(now, msg::extended_sys_state(landed));
        }
        if !self.ready(now) {
            return;
        }
        if self.intervals[0].is_some() && self.local_timer.due(now) {
            let m = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: self.pos[0],
                y: self.pos[1],
                z: self.pos[2],
                vx: self.vel[0],
                vy: self.vel[1],
                vz: self.vel[2],
            });
            self.emit(now, m);
        }
        if self.intervals[1].is_some() && self.global_timer.due(now) {
            let lat = HOME_LAT_DEG
                + f64::from(self.pos[0]) / EARTH_RADIUS_M * (180.0 / std::f64::consts::PI);
            let lon = HOME_LON_DEG
                + f64::from(self.pos[1]) / (EARTH_RADIUS_M * HOME_LAT_DEG.to_radians().cos())
                    * (180.0 / std::f64::consts::PI);
            let cm = |v: f32| (v * 100.0).clamp(-32768.0, 32767.0) as i16;
            let m = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: ms,
                lat: (lat * 1e7).round() as i32,
                lon: (lon * 1e7).round() as i32,
                alt: ((HOME_ALT_M - f64::from(self.pos[2])) * 1000.0).round() as i32,
                relative_alt: (-self.pos[2] * 1000.0).round() as i32,
                vx: cm(self.vel[0]),
                vy: cm(self.vel[1]),
                vz: cm(self.vel[2]),
                hdg: u16::MAX,
            });
            self.emit(now, m);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn guided_airborne(alt: f32) -> Sitl {
        guided_airborne_in(SitlConfig::agile(Autopilot::ArduPilot), alt)
    }

    fn guided_airborne_in(cfg: SitlConfig, alt: f32) -> Sitl {
        let mut s = Sitl::new(cfg).unwrap();
        s.armed = true;
        s.mode = copter::GUIDED;
        s.pos = [0.0, 0.0, -alt];
        s.target = Some(s.pos);
        s
    }

    #[test]
    fn controller_respects_speed_and_acceleration_limits() {
        let mut s = guided_airborne(50.0);
        s.target = Some([200.0, 0.0, -50.0]);
        let dt = 1.0 / 200.0;
        let mut v_prev = 0.0f32;
        let mut t = 0.0;
        while t < 20.0 {
            s.physics(dt, t);
            let v = s.vel[0].hypot(s.vel[1]);
            assert!(v <= 30.0 + 1e-3, "speed {v}");
            assert!((v - v_prev).abs() <= 40.0 * dt + 1e-3, "accel");
            v_prev = v;
            t += f64::from(dt);
        }
        assert!((s.pos[0] - 200.0).abs() < 0.05, "arrived: {:?}", s.pos);
        assert!(s.vel[0].abs() < 0.05);
        // 200 m at 30 m/s with 40 m/s^2 takes at least 200/30 + 30/40 s
        assert!(s.report.max_speed_mps > 29.9);
    }

    /// Time for a step of `d` m from rest to within 0.1 m.
    fn settle_time(d: f32) -> f64 {
        let mut s = guided_airborne(50.0);
        s.target = Some([d, 0.0, -50.0]);
        let dt = 1.0 / 200.0;
        let mut t = 0.0;
        while (s.pos[0] - d).abs() > 0.1 && t < 10.0 {
            s.physics(dt, t);
            t += f64::from(dt);
        }
        t
    }

    #[test]
    fn slot_sized_steps_settle_in_a_slot_or_about() {
        // 10 m (the trained policies' largest typical move) within a 1 s
        // slot; the 20 m and 28.3 m extremes of one slot take longer
        let (t5, t10, t20, t28) = (
            settle_time(5.0),
            settle_time(10.0),
            settle_time(20.0),
            settle_time(28.3),
        );
        eprintln!("settle: 5 m {t5:.2} s, 10 m {t10:.2} s, 20 m {t20:.2} s, 28.3 m {t28:.2} s");
        assert!(t5 < 0.8 && t10 < 1.05, "{t5} {t10}");
        // 20 m needs more than a slot at 40 m/s^2 (at least 2 sqrt(d / a)
        // = 1.41 s rest to rest; arriving within 0.1 m is a little sooner)
        assert!(t20 > 1.2 && t28 > t20, "{t20} {t28}");
    }

    #[test]
    fn rtl_flies_home_lands_and_disarms() {
        let mut s = guided_airborne(50.0);
        s.pos = [120.0, -80.0, -50.0];
        s.set_mode(0.0, copter::RTL, "test");
        let dt = 1.0 / 200.0;
        let mut t = 0.0;
        while s.armed && t < 60.0 {
            s.physics(dt, t);
            t += f64::from(dt);
        }
        assert!(!s.armed, "landed and disarmed after {t} s at {:?}", s.pos);
        assert!(s.pos[0].hypot(s.pos[1]) < 1.0 && s.pos[2] == 0.0);
        // 144 m at up to 30 m/s, then 50 m down at 3 m/s
        assert!(t > 50.0 / 3.0 && t < 30.0, "{t}");
    }

    #[test]
    fn telemetry_streams_only_at_the_requested_rates() {
        let mut s = Sitl::new(SitlConfig::agile(Autopilot::ArduPilot)).unwrap();
        let count = |s: &Sitl, id: u32| {
            s.outbound
                .iter()
                .filter(|(_, m)| mavlink::Message::message_id(m) == id)
                .count()
        };
        let interval = |id: u32, us: f32| COMMAND_LONG_DATA {
            param1: id as f32,
            param2: us,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        };
        // no position streams until asked
        for i in 0..1000 {
            s.telemetry(f64::from(i) * 0.001);
        }
        assert_eq!(
            count(&s, msg::ID_LOCAL_POSITION_NED) + count(&s, msg::ID_GLOBAL_POSITION_INT),
            0
        );
        assert_eq!(
            s.command(1.0, &interval(32, 50_000.0)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            s.command(1.0, &interval(33, 200_000.0)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        for i in 0..1000 {
            s.telemetry(1.0 + f64::from(i) * 0.001);
        }
        assert_eq!(count(&s, msg::ID_LOCAL_POSITION_NED), 20); // 20 Hz for 1 s
        assert_eq!(count(&s, msg::ID_GLOBAL_POSITION_INT), 5); // 5 Hz
                                                               // -1 disables; an unknown id is unsupported
        assert_eq!(
            s.command(2.0, &interval(32, -1.0)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            s.command(2.0, &interval(77, 1000.0)),
            MavResult::MAV_RESULT_UNSUPPORTED
        );
        s.outbound.clear();
        for i in 0..1000 {
            s.telemetry(2.0 + f64::from(i) * 0.001);
        }
        assert_eq!(count(&s, msg::ID_LOCAL_POSITION_NED), 0);
        assert_eq!(count(&s, msg::ID_GLOBAL_POSITION_INT), 5);
    }

    #[test]
    fn takeoff_refused_unless_armed_in_guided() {
        let mut s = Sitl::new(SitlConfig::agile(Autopilot::ArduPilot)).unwrap();
        let takeoff = cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 50.0);
        assert_eq!(s.command(3.0, &takeoff), MavResult::MAV_RESULT_FAILED);
        let arm = cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0);
        // pre-arm checks refuse during the first 2 s
        assert_eq!(s.command(1.0, &arm), MavResult::MAV_RESULT_FAILED);
        assert_eq!(s.command(3.0, &arm), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(
            s.command(3.0, &takeoff),
            MavResult::MAV_RESULT_FAILED,
            "not GUIDED"
        );
        let guided = cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 0.0);
        assert_eq!(s.command(3.0, &guided), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(s.command(3.0, &takeoff), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(s.target, Some([0.0, 0.0, -50.0]));
        let bogus = cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 77.0, 0.0);
        assert_eq!(s.command(3.0, &bogus), MavResult::MAV_RESULT_DENIED);
        let other = cmd(MavCmd::MAV_CMD_DO_FLIGHTTERMINATION, 1.0, 0.0, 0.0);
        assert_eq!(s.command(3.0, &other), MavResult::MAV_RESULT_UNSUPPORTED);
    }

    #[test]
    fn px4_refuses_offboard_without_setpoints_and_leaves_it_when_they_stop() {
        let mut s = Sitl::new(SitlConfig::for_flavour(Autopilot::Px4)).unwrap();
        let [p1, p2, p3] = Autopilot::Px4.set_mode_params(px4::OFFBOARD);
        let offboard = COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            param3: p3,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        };
        assert_eq!(
            s.command(5.0, &offboard),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) =
            msg::position_target((1, 1), 0, [0.0, 0.0, -50.0])
        else {
            unreachable!()
        };
        for i in 0..12 {
            s.setpoint(5.0 + 0.1 * f64::from(i), &sp);
        }
        assert_eq!(s.command(6.1, &offboard), MavResult::MAV_RESULT_ACCEPTED);
        s.watchdogs(6.95); // 6.0 and 6.1 in the last second: 2 Hz
        assert_eq!(s.mode, px4::OFFBOARD);
        s.watchdogs(7.2); // one setpoint in the last second: below 2 Hz
        assert_eq!(s.mode, px4::LOITER);
        assert_eq!(s.report.offboard_losses, 1);
    }

    #[test]
    fn refuses_offset_frames_and_ignored_positions() {
        let mut s = guided_airborne(50.0);
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(mut sp) =
            msg::position_target((1, 1), 0, [10.0, 0.0, -50.0])
        else {
            unreachable!()
        };
        sp.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_OFFSET_NED;
        s.setpoint(1.0, &sp);
        sp.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
        sp.type_mask |= PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE;
        s.setpoint(1.0, &sp);
        sp.type_mask = PositionTargetTypemask::from_bits_retain(msg::TYPE_MASK_POSITION);
        sp.x = f32::NAN;
        s.setpoint(1.0, &sp);
        assert_eq!(s.report.setpoints_refused, 3);
        assert_eq!(s.target, Some([0.0, 0.0, -50.0]));
        sp.x = 500.0; // 400 m north of a 400 m area's start at y = 100
        s.setpoint(1.0, &sp);
        assert_eq!(s.report.setpoints_outside_area, 1);
        assert_eq!(s.target, Some([500.0, 0.0, -50.0]));
    }

    // ArduCopter as measured against a real ArduPilot SITL (issue: take-off
    // to holding 50 m in 26.9 s, RTL to disarmed 77-81 s from up to 177 m,
    // 4.4 m behind 3.5 m steps, up to 19.7 m (mean 15.9 m) behind 8 m
    // steps); the copter dynamics must land within 25 % of each.

    const DT: f32 = 1.0 / 200.0;

    fn copter() -> SitlConfig {
        SitlConfig {
            ready_delay_s: 0.0,
            ..SitlConfig::default()
        }
    }

    fn cmd(command: MavCmd, p1: f32, p2: f32, p7: f32) -> COMMAND_LONG_DATA {
        COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: p7,
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }
    }

    fn within(x: f64, want: f64, frac: f64) -> bool {
        (x - want).abs() <= frac * want
    }

    #[test]
    fn copter_takes_off_to_50_m_in_arducopters_time() {
        let mut s = Sitl::new(copter()).unwrap();
        let guided = cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 0.0);
        assert_eq!(s.command(3.0, &guided), MavResult::MAV_RESULT_ACCEPTED);
        let arm = cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0);
        assert_eq!(s.command(3.0, &arm), MavResult::MAV_RESULT_ACCEPTED);
        let takeoff = cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 50.0);
        assert_eq!(s.command(3.0, &takeoff), MavResult::MAV_RESULT_ACCEPTED);
        // the bridge's test: within 1 m and |vz| < 0.5 m/s for 1 s
        let (mut t, mut held_since) = (3.0, None);
        let mut top_climb = 0.0f32;
        while t < 80.0 {
            t += f64::from(DT);
            s.physics(DT, t);
            top_climb = top_climb.max(-s.vel[2]);
            let ok = (s.pos[2] + 50.0).abs() <= 1.0 && s.vel[2].abs() < 0.5;
            match (ok, held_since) {
                (false, _) => held_since = None,
                (true, None) => held_since = Some(t),
                (true, Some(h)) if t - h >= 1.0 => break,
                _ => {}
            }
        }
        let took = t - 3.0;
        eprintln!("take-off to holding 50 m: {took:.1} s (ArduPilot 26.9 s)");
        assert!(within(took, 26.9, 0.25), "{took}");
        assert!(
            (top_climb - 2.5).abs() < 0.01,
            "WPNAV_SPEED_UP: {top_climb}"
        );
    }

    /// RTL from `(north, east)` at 50 m to landed and disarmed, s.
    fn rtl_time(from: [f32; 2]) -> f64 {
        let mut s = guided_airborne_in(copter(), 50.0);
        s.pos = [from[0], from[1], -50.0];
        s.target = Some(s.pos);
        s.set_mode(0.0, copter::RTL, "test");
        let mut t = 0.0;
        while s.armed && t < 300.0 {
            t += f64::from(DT);
            s.physics(DT, t);
            assert!(s.vel[0].hypot(s.vel[1]) <= 10.0 + 1e-3);
        }
        assert!(!s.armed && s.pos[2] == 0.0);
        assert!(s.pos[0].hypot(s.pos[1]) < 2.0, "landed home: {:?}", s.pos);
        t
    }

    #[test]
    fn copter_rtl_takes_arducopters_time() {
        let near = rtl_time([150.0, -94.0]); // 177 m out
        let corner = rtl_time([300.0, 300.0]); // 424 m: the area's far corner from (100, 100)
        eprintln!("RTL: 177 m {near:.1} s (ArduPilot 77-81 s), 424 m {corner:.1} s");
        assert!(within(near, 79.0, 0.25), "{near}");
        assert!(corner > 100.0, "{corner}");
    }

    /// Lag behind a target moving `step` m east at each 1 s slot, over
    /// `slots` slots after 20 to settle: `(mean, max)` of the distance from
    /// the newest target sampled at every physics step (as a log of the
    /// 20 Hz telemetry against the targets sent measures it), and the mean
    /// distance from the slot's target at each slot's end. Position-only
    /// targets as the bridge re-sends them, or (`feed_forward`) the
    /// target moving along the slot with the velocity `step / 1 s`.
    fn lag_behind_steps(step: f32, slots: u32, feed_forward: bool) -> (f32, f32, f32) {
        let mut s = guided_airborne_in(copter(), 50.0);
        let (mut t, mut goal) = (0.0f64, 0.0f32);
        let (mut sum, mut max, mut n, mut end_sum) = (0.0f32, 0.0f32, 0u32, 0.0f32);
        for k in 0..20 + slots {
            let from = goal;
            goal += step;
            for i in 0..200 {
                let f = (i + 1) as f32 / 200.0;
                if i % 10 == 0 {
                    let m = if feed_forward {
                        let ned = [0.0, from + f * step, -50.0];
                        msg::position_velocity_target((1, 1), 0, ned, [0.0, step, 0.0])
                    } else {
                        msg::position_target((1, 1), 0, [0.0, goal, -50.0])
                    };
                    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) = m else {
                        unreachable!()
                    };
                    s.setpoint(t, &sp);
                }
                t += f64::from(DT);
                s.physics(DT, t);
                if k >= 20 {
                    let lag = (goal - s.pos[1]).abs();
                    sum += lag;
                    max = max.max(lag);
                    n += 1;
                }
            }
            if k >= 20 {
                end_sum += (goal - s.pos[1]).abs();
            }
        }
        (sum / n as f32, max, end_sum / slots as f32)
    }

    #[test]
    fn copter_lags_behind_steps_as_arducopter_does() {
        let (small, _, small_end) = lag_behind_steps(3.5, 40, false);
        let (big, big_max, big_end) = lag_behind_steps(8.0, 40, false);
        let (_, _, ff_end) = lag_behind_steps(8.0, 40, true);
        eprintln!(
            "lag, position only: 3.5 m steps mean {small:.2} m (ArduPilot 4.4); 8 m steps mean \
             {big:.2} m, max {big_max:.2} m (15.9, 19.7); at the slot's end {small_end:.2} m and \
             {big_end:.2} m; with the velocity feed-forward {ff_end:.2} m"
        );
        assert!(within(f64::from(small), 4.4, 0.25), "{small}");
        assert!(within(f64::from(big), 15.9, 0.25), "{big}");
        assert!(within(f64::from(big_max), 19.7, 0.25), "{big_max}");
        // the velocity feed-forward along the moving target leads: the
        // copter ends each slot near where the policy wanted it
        assert!(ff_end < 0.1 * big_end, "{ff_end} vs {big_end}");
    }

    #[test]
    fn copter_is_ready_only_after_the_ekf_delay() {
        let mut s = Sitl::new(SitlConfig::default()).unwrap();
        let interval = cmd(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 32.0, 50_000.0, 0.0);
        assert_eq!(s.command(0.5, &interval), MavResult::MAV_RESULT_ACCEPTED);
        let arm = cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0);
        assert_eq!(s.command(30.0, &arm), MavResult::MAV_RESULT_FAILED);
        let mut first_position = None;
        let mut texts = Vec::new();
        let mut ekf = Vec::new();
        for i in 0..50_000 {
            let t = 0.5 + f64::from(i) * 0.001;
            s.telemetry(t);
            for (_, m) in s.outbound.drain(..) {
                match m {
                    MavMessage::LOCAL_POSITION_NED(_) => {
                        first_position.get_or_insert(t);
                    }
                    MavMessage::STATUSTEXT(d) => texts.push((t, msg::statustext_text(&d))),
                    MavMessage::EKF_STATUS_REPORT(d) => ekf.push((t, d.flags.bits())),
                    _ => {}
                }
            }
        }
        let first = first_position.expect("positions after the delay");
        assert!((40.0..40.1).contains(&first), "{first}");
        assert_eq!(texts.len(), 4, "{texts:?}"); // the refused arm's PreArm and three milestones
        assert!(texts[0].1.starts_with("PreArm"));
        assert!(texts[3].1.contains("using GPS") && (texts[3].0 - 40.0).abs() < 0.01);
        assert!(ekf
            .iter()
            .all(|&(t, f)| (f == msg::EKF_READY) == (t >= 40.0)));
        assert_eq!(s.command(41.0, &arm), MavResult::MAV_RESULT_ACCEPTED);
    }

    #[test]
    fn a_vehicle_may_boot_airborne_in_the_mission_mode() {
        let mut s = Sitl::new(SitlConfig {
            start_airborne_m: Some(30.0),
            ..SitlConfig::default()
        })
        .unwrap();
        assert!(s.armed && s.airborne() && s.mode == copter::GUIDED);
        assert_eq!(s.landed_state(), MavLandedState::MAV_LANDED_STATE_IN_AIR);
        assert!(s.ready(0.0));
        // it holds its position and altitude
        for i in 0..400 {
            s.physics(DT, f64::from(i) * f64::from(DT));
        }
        assert!((s.pos[2] + 30.0).abs() < 1e-3 && s.pos[0].abs() < 1e-3);
    }
}
