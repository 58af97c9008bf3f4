//! The vehicle's motion: ArduCopter's position controller or the agile
//! model, one step of `dt`.

use super::*;

impl Sitl {
    pub(super) fn airborne(&self) -> bool {
        self.pos[2] < -0.2
    }

    /// One physics step: the position controller for the current mode.
    pub(super) fn physics(&mut self, dt: f32, now: f64) {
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
    pub(super) fn physics_copter(&mut self, dt: f32, now: f64) {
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
        // ArduCopter's LOITER with no pilot on the throttle sinks at
        // PILOT_SPEED_DN and lands where it is
        let sinking = self.unpiloted_loiter();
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
            ([t[0], t[1]], v, (!sinking).then_some(t[2]))
        };
        // horizontal: only in the air (a copter on the ground does not slide)
        if self.airborne() {
            let lim = if ap == Autopilot::ArduPilot && self.mode == copter::BRAKE {
                CopterLimits {
                    accel_mps2: p.brake_decel_mps2,
                    ..p.horizontal
                }
            } else {
                p.horizontal
            };
            self.xy.step(&lim, r_xy, r_v, dt);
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
            None if sinking => p.pilot_speed_dn_mps,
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

    /// ArduPilot's LOITER with no pilot: the throttle stick is low (or
    /// absent), so it descends and lands where it is.
    pub(super) fn unpiloted_loiter(&self) -> bool {
        self.cfg.flavour == Autopilot::ArduPilot && self.mode == copter::LOITER && !self.pilot
    }

    /// [`Dynamics::Agile`]: the speed- and acceleration-limited point.
    pub(super) fn physics_agile(&mut self, dt: f32, now: f64) {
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
        } else if self.unpiloted_loiter() {
            Some(land_target(self.pos))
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
                let landing = self.mode == ap.land_mode()
                    || self.mode == ap.rtl_mode()
                    || self.unpiloted_loiter();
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
    pub(super) fn record_motion(&mut self, before: [f32; 2]) {
        let step = ((self.pos[0] - before[0]).powi(2) + (self.pos[1] - before[1]).powi(2)).sqrt();
        self.report.distance_m += f64::from(step);
        let v = (self.vel[0] * self.vel[0] + self.vel[1] * self.vel[1]).sqrt();
        self.report.max_speed_mps = self.report.max_speed_mps.max(v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sitl::testkit::*;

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
            "lag, position only: 3.5 m steps mean {small:.2} m; 8 m steps mean {big:.2} m, max \
             {big_max:.2} m; at the slot's end {small_end:.2} m (ArduPilot 4.4) and {big_end:.2} m \
             (26.4); with the velocity feed-forward {ff_end:.2} m (0.20)"
        );
        // ArduCopter 4.7 SITL, at each slot's end (docs/mavlink.md): the
        // bridge's own measurement adds the telemetry's age to these
        assert!(within(f64::from(small_end), 4.4, 0.15), "{small_end}");
        assert!(within(f64::from(big_end), 26.4, 0.15), "{big_end}");
        // the whole acceleration in the correction (the model before the
        // fix) would hold 8 m/s at about 14 m
        assert!(big_end > 20.0, "{big_end}");
        // the velocity feed-forward along the moving target leads: the
        // copter ends each slot near where the policy wanted it
        assert!(ff_end < 0.1 * big_end, "{ff_end} vs {big_end}");
    }

    /// Flies `secs` of physics in the current mode (watchdogs off).
    fn run_for(s: &mut Sitl, t: &mut f64, secs: f64) {
        let end = *t + secs;
        while *t < end {
            *t += f64::from(DT);
            s.physics(DT, *t);
        }
    }

    #[test]
    fn arducopters_loiter_sinks_and_lands_without_a_pilot() {
        // what a real ArduCopter SITL did after `--on-signal loiter`: with
        // no pilot on the throttle it descended at 2.5 m/s, touched down
        // and disarmed where it was
        let mut s = guided_airborne_in(copter(), 50.0);
        s.pos[0] = 100.0;
        s.target = Some(s.pos);
        let mut t = 0.0;
        s.set_mode(t, copter::LOITER, "test");
        run_for(&mut s, &mut t, 10.0);
        // 2.5 m/s after the 1 m/s^2 ramp: about 22 m down in 10 s
        let down = 50.0 + s.pos[2];
        assert!((down - 22.0).abs() < 1.5, "{down}");
        run_for(&mut s, &mut t, 30.0);
        assert!(!s.airborne() && !s.armed, "landed and disarmed");
        assert!((s.pos[0] - 100.0).abs() < 0.5, "where it was: {:?}", s.pos);
        // with a pilot on the sticks LOITER holds its altitude
        let mut s = guided_airborne_in(copter(), 50.0);
        s.pilot = true;
        s.set_mode(0.0, copter::LOITER, "test");
        let mut t = 0.0;
        run_for(&mut s, &mut t, 30.0);
        assert!((s.pos[2] + 50.0).abs() < 0.1 && s.armed, "{:?}", s.pos);
    }

    #[test]
    fn brake_stops_at_once_and_holds_position_and_altitude() {
        let mut s = guided_airborne_in(copter(), 50.0);
        s.target = Some([400.0, 0.0, -50.0]);
        let mut t = 0.0;
        run_for(&mut s, &mut t, 25.0);
        let v = s.vel[0].hypot(s.vel[1]);
        assert!((v - 10.0).abs() < 0.05, "cruising: {v}");
        let at = s.pos[0];
        s.set_mode(t, copter::BRAKE, "test");
        run_for(&mut s, &mut t, 60.0);
        // v^2 / (2 a) = 6.7 m at 7.5 m/s^2, plus the jerk-limited ramp
        // into it (5 m/s^3: 1.5 s at up to 10 m/s)
        let d = s.pos[0] - at;
        assert!(d > 6.0 && d < 25.0, "stopped {d} m on");
        assert!(s.vel[0].hypot(s.vel[1]) < 0.01);
        assert!((s.pos[2] + 50.0).abs() < 0.1 && s.armed, "{:?}", s.pos);
        // the GUIDED-flown 2.5 m/s^2 would need v^2 / (2 a) = 20 m and more
        assert_eq!(s.mode, copter::BRAKE);
    }
}
