//! Telemetry and the link's two directions: what the vehicle streams,
//! the latency queue, and its event log.

use super::*;

impl Sitl {
    pub(super) fn receive(&mut self, now: f64, m: MavMessage) {
        if self.lost(now) {
            return;
        }
        if self.cfg.latency_s > 0.0 {
            self.inbound.push_back((now + self.cfg.latency_s, m));
        } else {
            self.handle(now, m);
        }
    }

    pub(super) fn emit(&mut self, now: f64, m: MavMessage) {
        if self.lost(now) {
            return;
        }
        self.outbound.push_back((now + self.cfg.latency_s, m));
    }

    pub(super) fn event(&mut self, t: f64, kind: VehicleEventKind, what: String) {
        self.report.events.push(VehicleEvent { t_s: t, kind, what });
    }

    /// An I/O error, logged once per second at most (a closed TCP peer
    /// fails every pass).
    pub(super) fn io_error(&mut self, t: f64, what: String) {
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

    pub(super) fn telemetry(&mut self, now: f64) {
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
            let h = self.cfg.home_ned_m;
            let m = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: h[0] + self.pos[0],
                y: h[1] + self.pos[1],
                z: h[2] + self.pos[2],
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
}
