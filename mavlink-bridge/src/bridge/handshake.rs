//! The handshake: commands with retries, mode changes, waiting for the
//! position estimate, arming, take-off or re-attaching, and flying to the
//! episode's start.

use super::*;

impl<'p> Bridge<'p> {
    /// Sends a command and waits for its COMMAND_ACK (see the module docs).
    pub(super) fn command(
        &mut self,
        cmd: MavCmd,
        p: [f32; 7],
        stop: &AtomicBool,
    ) -> Result<(), BridgeError> {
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

    pub(super) fn set_mode(&mut self, mode: u32, stop: &AtomicBool) -> Result<(), BridgeError> {
        let [a, b, c] = self.cfg.autopilot.set_mode_params(mode);
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [a, b, c, 0.0, 0.0, 0.0, 0.0],
            stop,
        )
    }

    /// The mission altitude as a local NED `down`: `altitude_m` above home.
    pub(super) fn altitude_ned(&self) -> f32 {
        self.frame.down(self.cfg.scenario.altitude_m)
    }

    /// Places the area against the home the vehicle reports in
    /// HOME_POSITION, whose local NED position is not the local origin when
    /// the vehicle moved between the EKF origin and arming. Called once
    /// armed (both ArduPilot and PX4 set home at arming, and may send it
    /// then; the handshake forgets any HOME_POSITION from before the arm
    /// command) or on re-attaching. Without one since, it asks
    /// (`MAV_CMD_REQUEST_MESSAGE` 242). A vehicle that refuses the request
    /// or does not send the message within `ack_timeout_s` keeps home at
    /// the local origin, and an event says so; later HOME_POSITIONs that
    /// move home are reported as events and do not move the area in flight.
    pub(super) fn latch_home(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        if self.vehicle.home.is_none() {
            let asked = self.command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [msg::ID_HOME_POSITION as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                stop,
            );
            match asked {
                Ok(()) | Err(BridgeError::Refused { .. } | BridgeError::NoAck { .. }) => {}
                Err(e) => return Err(e),
            }
            let deadline = self.clock.now() + self.cfg.ack_timeout_s;
            self.wait_until(deadline, stop, |b| b.vehicle.home.is_some())?;
        }
        self.home_latched = true;
        match self.vehicle.home {
            Some(home) => {
                let before = self.altitude_ned();
                self.frame.set_home(home);
                self.report.home_ned = Some(home);
                // a stream already held at the mission altitude (PX4's
                // OFFBOARD lead, a re-attached vehicle's hold) moves with it
                let now_down = self.altitude_ned();
                if let Some(st) = self.stream.as_mut() {
                    for p in [&mut st.from, &mut st.to] {
                        if p[2] == before {
                            p[2] = now_down;
                        }
                    }
                }
                self.event(
                    EventKind::Handshake,
                    format!(
                        "home at local NED ({:.2}, {:.2}, {:.2}) m",
                        home[0], home[1], home[2]
                    ),
                );
            }
            None => self.event(
                EventKind::Handshake,
                "no HOME_POSITION: home taken at the local origin".into(),
            ),
        }
        Ok(())
    }

    pub(super) fn handshake(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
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
        // home is set at arming: an earlier HOME_POSITION may be stale
        self.vehicle.home = None;
        self.arm(stop)?;
        // PX4 climbs to the streamed setpoint as soon as it is armed in
        // OFFBOARD; ArduPilot waits for NAV_TAKEOFF below
        self.launched = ap == Autopilot::Px4;
        self.latch_home(stop)?;
        if ap == Autopilot::ArduPilot {
            self.launched = true;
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
    pub(super) fn wait_ready(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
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
                    (false, _) => NotReady::NoPosition,
                    (true, Some(f)) => NotReady::EkfFlags(f),
                    (true, None) => NotReady::NoEstimate,
                };
                return Err(BridgeError::Timeout(Timeout::NotReady {
                    limit_s: self.cfg.ready_timeout_s,
                    why,
                }));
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
    pub(super) fn airborne(&self) -> bool {
        let up = self
            .vehicle
            .position
            .is_some_and(|(_, p, _)| self.frame.altitude(p[2]) > 1.0);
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
    pub(super) fn reattach(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        let ap = self.cfg.autopilot;
        self.launched = true;
        self.latch_home(stop)?;
        let p = self.vehicle.position.map_or([0.0; 3], |p| p.1);
        let mode = self.vehicle.mode.map_or("?".into(), |m| ap.mode_name(m));
        self.event(
            EventKind::Handshake,
            format!(
                "re-attaching: armed and airborne at {:.1} m in {mode}",
                self.frame.altitude(p[2])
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
    pub(super) fn wait_altitude(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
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
            return Err(BridgeError::Timeout(Timeout::Altitude {
                altitude_m: self.cfg.scenario.altitude_m,
                limit_s: limit,
            }));
        }
        self.event(EventKind::Handshake, "altitude held".into());
        Ok(())
    }

    /// Flies from home to the episode's start when they differ (another
    /// origin than the UAV start), so that slot 1 begins where the model's
    /// episode does.
    pub(super) fn fly_to_start(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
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
            return Err(BridgeError::Timeout(Timeout::Start {
                start_m: start,
                limit_s: limit,
            }));
        }
        // settle before the first slot
        self.pump_for(1.0, stop)?;
        Ok(())
    }

    pub(super) fn arm(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeouts_say_which_step() {
        let t = Timeout::NotReady {
            limit_s: 120.0,
            why: NotReady::EkfFlags(0x0001),
        };
        assert_eq!(
            t.to_string(),
            "vehicle not ready within 120 s: EKF flags 0x0001 lack horizontal position"
        );
        let t = Timeout::Altitude {
            altitude_m: 50.0,
            limit_s: 61.4,
        };
        assert_eq!(t.to_string(), "altitude 50 m not held within 61 s");
        let t = Timeout::Start {
            start_m: [100.0, 100.0],
            limit_s: 30.0,
        };
        assert_eq!(
            t.to_string(),
            "start [100.0, 100.0] not reached within 30 s"
        );
        // transparent: the bridge's error says the same, and has no
        // source that a chained report would repeat
        let e = BridgeError::Timeout(t);
        assert_eq!(e.to_string(), t.to_string());
        assert!(std::error::Error::source(&e).is_none());
    }
}
