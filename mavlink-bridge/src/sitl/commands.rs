//! Command emulation: what the autopilot accepts, refuses and does for
//! each message (modes, arming, take-off, setpoints, watchdogs).

use super::*;

impl Sitl {
    pub(super) fn handle(&mut self, now: f64, m: MavMessage) {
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

    pub(super) fn for_us(sys: u8, comp: u8) -> bool {
        (sys == 1 || sys == 0) && (comp == 1 || comp == 0)
    }

    /// PX4's offboard-signal check: at least 2 setpoints in the last
    /// second (2 Hz).
    pub(super) fn setpoint_stream_alive(&self, now: f64) -> bool {
        self.setpoint_times
            .iter()
            .filter(|&&t| now - t <= OFFBOARD_WINDOW_S)
            .count()
            >= 2
    }

    pub(super) fn setpoint(&mut self, now: f64, s: &SET_POSITION_TARGET_LOCAL_NED_DATA) {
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
        // local NED to home-relative
        let h = self.cfg.home_ned_m;
        let (x, y, z) = (s.x - h[0], s.y - h[1], s.z - h[2]);
        self.report.setpoints += 1;
        if !self.frame.contains(self.frame.from_ned(x, y), 0.5) {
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
            self.target = Some([x, y, z.min(0.0)]);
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

    pub(super) fn set_mode(&mut self, now: f64, mode: u32, why: &str) {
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
        if mode == ap.pilot_mode()
            || mode == px4::POSCTL
            || mode == ap.mission_mode()
            || mode == ap.land_mode()
        {
            // hold where we are until told otherwise (LAND: descend here)
            self.target = self.airborne().then_some(self.pos);
        }
        if ap == Autopilot::ArduPilot && mode == copter::BRAKE {
            // stop as fast as BRAKE_MODE_DECEL_RATE allows and hold there,
            // at this altitude
            let a = self.cfg.copter.brake_decel_mps2;
            let v = self.vel[0].hypot(self.vel[1]);
            let k = v / (2.0 * a);
            self.target = self.airborne().then_some([
                self.pos[0] + self.vel[0] * k,
                self.pos[1] + self.vel[1] * k,
                self.pos[2],
            ]);
        }
        if mode == ap.rtl_mode() {
            self.rtl = RtlStage::Return;
            self.rtl_z = self.pos[2].min(-self.cfg.copter.rtl_alt_m);
        }
    }

    /// The EKF navigates on GPS: positions flow and arming may pass.
    pub(super) fn ready(&self, now: f64) -> bool {
        self.cfg.start_airborne_m.is_some() || now >= self.cfg.ready_delay_s
    }

    /// MAVLink's landed state of the vehicle now.
    pub(super) fn landed_state(&self) -> MavLandedState {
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

    pub(super) fn known_mode(&self, mode: u32) -> bool {
        match self.cfg.flavour {
            Autopilot::ArduPilot => matches!(
                mode,
                copter::STABILIZE
                    | copter::AUTO
                    | copter::GUIDED
                    | copter::LOITER
                    | copter::RTL
                    | copter::LAND
                    | copter::BRAKE
            ),
            Autopilot::Px4 => matches!(
                mode,
                px4::POSCTL | px4::LOITER | px4::RTL | px4::LAND | px4::OFFBOARD
            ),
        }
    }

    /// HOME_POSITION: home's local NED position and its global one.
    pub(super) fn home_position(&self) -> MavMessage {
        msg::home_position(self.cfg.home_ned_m, HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M)
    }

    pub(super) fn command(&mut self, now: f64, c: &COMMAND_LONG_DATA) -> MavResult {
        let ap = self.cfg.flavour;
        match c.command {
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                if c.param1 != msg::ID_HOME_POSITION as f32 || !self.cfg.home_position {
                    return MavResult::MAV_RESULT_UNSUPPORTED;
                }
                if !self.ready(now) {
                    // no home before the EKF has an origin
                    return MavResult::MAV_RESULT_FAILED;
                }
                // ArduPilot sends the message before its ACK
                self.emit(now, self.home_position());
                MavResult::MAV_RESULT_ACCEPTED
            }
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
                    // home is set at arming, and both autopilots say so
                    if self.cfg.home_position {
                        self.emit(now, self.home_position());
                    }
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
    pub(super) fn watchdogs(&mut self, now: f64) {
        let ap = self.cfg.flavour;
        if ap == Autopilot::Px4 && self.mode == px4::OFFBOARD && !self.setpoint_stream_alive(now) {
            self.report.offboard_losses += 1;
            self.set_mode(now, px4::LOITER, "offboard setpoints lost");
        }
        if let (Some(t0), Some(after)) = (self.t0, self.cfg.pilot_takeover_s) {
            if !self.takeover_done && now >= t0 + after {
                self.takeover_done = true;
                self.pilot = true;
                self.set_mode(now, ap.pilot_mode(), "pilot takes over");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sitl::testkit::*;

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
