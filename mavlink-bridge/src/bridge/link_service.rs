//! The link service: connecting, receiving and tracking the vehicle's
//! state, sending, reconnecting with back-off, and the event stream.

use super::*;

/// First and longest wait before reopening a broken connection.
const RECONNECT_FIRST: Duration = Duration::from_millis(100);
const RECONNECT_MAX: Duration = Duration::from_secs(5);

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
        let pilot = Pilot::new(Kernel::from_bytes(policy)?, &cfg.scenario)?;
        let link = open(address, &cfg)?;
        let log = log
            .map(csv_log::CsvLog::new)
            .transpose()
            .map_err(BridgeError::Log)?;
        let clock = Clock::new(cfg.time_scale);
        Ok(Bridge {
            frame: AreaFrame::new(&cfg.scenario, cfg.origin_m, cfg.heading_deg),
            address: address.to_string(),
            link,
            pilot,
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
            launched: false,
            on_event: None,
            on_slot: None,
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
                home_ned: None,
                flown: None,
            },
            home_latched: false,
            cfg,
        })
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

    /// Called with every slot as the bridge closes it at the vehicle's
    /// reported position (a live view, say).
    pub fn on_slot(&mut self, f: impl FnMut(&ClosedSlot) + Send + 'static) {
        self.on_slot = Some(Box::new(f));
    }

    pub(super) fn event(&mut self, kind: EventKind, detail: String) {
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
    pub(super) fn pump(&mut self) {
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

    pub(super) fn send(&mut self, m: &MavMessage) {
        if self.broken.is_some() {
            return; // lost, as a radio out of range loses it
        }
        if let Err(e) = self.link.send(m) {
            self.broke(e);
        }
    }

    /// Marks the connection broken after an I/O error; [`Bridge::pump`]
    /// reopens it.
    pub(super) fn broke(&mut self, e: std::io::Error) {
        if self.broken.is_none() {
            self.event(EventKind::Reconnect, format!("I/O error: {e}"));
            self.broken = Some((Instant::now() + RECONNECT_FIRST, RECONNECT_FIRST));
        }
    }

    /// One reopening attempt when one is due: 0.1 s, 0.2 s, ... up to 5 s
    /// of wall time apart. The loops around keep running meanwhile (stop
    /// flags, pause timeouts), and the silence declares the link lost.
    pub(super) fn try_reconnect(&mut self) {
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

    pub(super) fn receive(&mut self, now: f64, sys: u32, comp: u8, m: MavMessage) {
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
            MavMessage::HOME_POSITION(h)
                if sys as u8 == self.target_ids.0
                    && h.x.is_finite()
                    && h.y.is_finite()
                    && h.z.is_finite() =>
            {
                let home = [h.x, h.y, h.z];
                let latched = self.frame.home_ned;
                let moved = (home[0] - latched[0]).hypot(home[1] - latched[1]) > 0.5
                    || (home[2] - latched[2]).abs() > 0.5;
                if self.home_latched && moved && self.vehicle.home != Some(home) {
                    self.event(
                        EventKind::Vehicle,
                        format!(
                            "home moved to local NED {home:?}; the area stays against {latched:?}"
                        ),
                    );
                }
                self.vehicle.home = Some(home);
            }
            MavMessage::STATUSTEXT(t) if sys as u8 == self.target_ids.0 => {
                let text = msg::statustext_text(&t);
                self.event(EventKind::Vehicle, format!("{:?}: {text}", t.severity));
            }
            _ => {}
        }
    }

    /// Pumps until `done` holds (true) or mission time `deadline` (false).
    pub(super) fn wait_until(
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
    pub(super) fn pump_for(&mut self, secs: f64, stop: &AtomicBool) -> Result<(), BridgeError> {
        let until = self.clock.now() + secs;
        self.wait_until(until, stop, |_| false).map(|_| ())
    }
}

pub(super) fn open(address: &str, cfg: &BridgeConfig) -> Result<Link, BridgeError> {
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
pub(super) fn ms(t: f64) -> u32 {
    (t * 1000.0) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_and_bad_addresses() {
        assert_eq!(ms(1.2345), 1234);
        assert_eq!(ms(0.0), 0);
        let Err(e) = open("nonsense:1:2", &BridgeConfig::default()) else {
            panic!("a bad address opened");
        };
        assert!(
            e.to_string().starts_with("cannot open `nonsense:1:2`: "),
            "{e}"
        );
        // our identity: system 255, component 191 (ONBOARD_COMPUTER)
        let c = BridgeConfig::default();
        assert_eq!((c.system_id, c.component_id), (255, 191));
    }
}
