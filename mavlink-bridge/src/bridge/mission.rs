//! The mission: one policy step per slot, the setpoint stream between
//! slots, pauses when the vehicle leaves GUIDED / OFFBOARD or the link is
//! stale, the end command and the landing wait.

use super::*;

/// The target being streamed: from `from` towards `to` over `dur` mission
/// seconds from `t0` (a fixed point when `dur` is 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Stream {
    pub(super) from: [f32; 3],
    pub(super) to: [f32; 3],
    pub(super) t0: f64,
    pub(super) dur: f64,
}

impl Stream {
    pub(super) fn fixed(p: [f32; 3]) -> Stream {
        Stream {
            from: p,
            to: p,
            t0: 0.0,
            dur: 0.0,
        }
    }

    /// Position and velocity of the reference at `t`: along the segment
    /// at `(to - from) / dur`, then at rest on `to`.
    pub(super) fn at(&self, t: f64) -> ([f32; 3], [f32; 3]) {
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
pub(super) const RETURN_MPS: f64 = 10.0;
pub(super) const DESCENT_MPS: f64 = 1.5;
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
pub(super) fn allowance_s(t: f64) -> f64 {
    30.0 + 2.0 * t
}

impl<'p> Bridge<'p> {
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
            Some(l) => l.flush().map_err(BridgeError::Log),
            None => Ok(()),
        };
        result.and(flushed)
    }

    /// The signal's end: stop streaming the mission, command the action,
    /// wait for its ACK. `stop` still aborts at once. Before take-off (and
    /// with the vehicle not airborne) nothing is commanded: a vehicle on
    /// the ground, perhaps disarmed, has nothing to return from.
    pub(super) fn on_signal(&mut self, stop: &AtomicBool) -> BridgeError {
        self.ending = true;
        let action = self.cfg.on_signal;
        if !self.launched && !self.airborne() {
            self.stream = None;
            self.event(
                EventKind::Signal,
                "stopping before take-off: nothing commanded".into(),
            );
            return BridgeError::SignalledOnGround;
        }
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
            SignalAction::Hold => {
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

    pub(super) fn fly_inner(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        self.handshake(stop)?;
        let outcome = self.mission(stop)?;
        if outcome == Outcome::Completed {
            self.finish(stop)?;
        }
        self.event(EventKind::End, format!("{outcome:?}"));
        self.report.outcome = outcome;
        Ok(())
    }

    /// The setpoint of stream `st` at `now`: with the feed-forward on and
    /// the reference moving, position and velocity; else position only.
    pub(super) fn setpoint(&self, st: &Stream, now: f64) -> MavMessage {
        let (p, v) = st.at(now);
        if self.cfg.feed_forward && v != [0.0; 3] {
            msg::position_velocity_target(self.target_ids, ms(now), p, v)
        } else {
            msg::position_target(self.target_ids, ms(now), p)
        }
    }

    /// Why the mission cannot step now, if it cannot.
    pub(super) fn hold(&self) -> Option<Hold> {
        self.hold_hard()
            .or_else(|| (!self.fresh()).then_some(Hold::Stale))
    }

    /// The freshest position sample is at most `stale_s` old.
    pub(super) fn fresh(&self) -> bool {
        let now = self.clock.now();
        self.vehicle
            .position
            .is_some_and(|(t, _, _)| now - t <= self.cfg.stale_s)
    }

    /// Link, mode and arming: the holds that pause at once.
    pub(super) fn hold_hard(&self) -> Option<Hold> {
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
    pub(super) fn wait_pause(
        &mut self,
        why: Hold,
        stop: &AtomicBool,
    ) -> Result<Option<String>, BridgeError> {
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

    pub(super) fn mission(&mut self, stop: &AtomicBool) -> Result<Outcome, BridgeError> {
        let sc = self.cfg.scenario.clone();
        let mut twin = Env::new(sc.clone())?;
        twin.reset(self.cfg.seed);
        // a residual blob's planner plans its route in the twin
        self.pilot.reset(&twin);
        let t_d = f64::from(sc.slot_s);
        let mut target = sc.uav_start_m;
        let down = self.altitude_ned();
        let [n0, e0] = self.frame.to_ned(target);
        let mut prev_ned = [n0, e0, down];
        self.stream = Some(Stream::fixed(prev_ned));
        let mut obs = [0.0f32; OBS_MAX + 3];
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
                // close the previous slot in the twin at the flown position:
                // the flight's own score
                if twin.step_at(reported, p).is_ok() {
                    if let Some(f) = self.on_slot.as_mut() {
                        f(&ClosedSlot {
                            slot: twin.metrics().slots,
                            position_m: reported,
                            p_u_w: p,
                            target_m: target,
                        });
                    }
                    if k == sc.slots {
                        if let Some(l) = self.log.as_mut() {
                            let _ = l.close(now, k, reported, p).and_then(|()| l.flush());
                        }
                    }
                    // what the `operator` observation reads of the vehicle:
                    // the target it chases and its velocity (finite: the
                    // parser refuses what is not)
                    let v = self.frame.velocity_from_ned(vn, ve);
                    let _ = twin.set_vehicle(target, v);
                    let mut m = *twin.metrics();
                    if m.slots == sc.slots {
                        twin.score_bound();
                        m = *twin.metrics();
                    }
                    self.report.flown = Some(m);
                }
            }
            if k == sc.slots {
                break;
            }
            // the kernel's action (its correction on the planner's, for a
            // residual blob); a kernel error (non-finite output, say) or a
            // non-finite action flies the fallback: SAFE_ACTION, holding the
            // last target at minimum power, or a residual's planner action
            let scratch = &mut self.scratch;
            let mut inference_us = 0.0;
            let d = self.pilot.decide(&twin, &mut obs, |k, o| {
                let t0 = Instant::now();
                let r = k.act(o, scratch);
                inference_us = t0.elapsed().as_secs_f32() * 1e6;
                r
            });
            let (u, refused) = (d.action, d.refused.is_some());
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
                reported_alt_m: self.frame.altitude(ned[2]),
                sample_age_s: now - t_rx,
                p_u_w: p_u,
                inference_us,
            };
            if let Some(l) = self.log.as_mut() {
                // flushed every slot: a killed bridge leaves its log
                let _ = l.slot(&rec).and_then(|()| l.flush());
            }
            self.report.slots.push(rec);
        }
        Ok(Outcome::Completed)
    }

    pub(super) fn finish(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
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
        let [hn, he, _] = self.frame.home_ned;
        let (distance, altitude) = self.vehicle.position.map_or((0.0, 0.0), |(_, p, _)| {
            let up = self.frame.altitude(p[2]);
            (f64::from((p[0] - hn).hypot(p[1] - he)), f64::from(up))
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
                !b.vehicle.armed
                    && b.vehicle
                        .position
                        .is_some_and(|(_, p, _)| b.frame.altitude(p[2]) < 0.5)
            })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
