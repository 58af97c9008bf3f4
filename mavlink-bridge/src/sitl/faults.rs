//! Faults the configuration injects: message loss, the link blackout and
//! line noise.

use super::*;

impl Sitl {
    /// True while the blackout cuts the link.
    pub(super) fn blacked_out(&mut self, now: f64) -> bool {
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
    pub(super) fn noise(&mut self) -> Vec<u8> {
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
    pub(super) fn lost(&mut self, now: f64) -> bool {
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blackout_window_and_drops_by_hand() {
        let mut s = Sitl::new(SitlConfig {
            blackout: Some((2.0, 4.0)),
            ..SitlConfig::agile(Autopilot::ArduPilot)
        })
        .unwrap();
        // no episode start yet: no blackout
        assert!(!s.blacked_out(12.5));
        s.t0 = Some(10.0);
        assert!(!s.blacked_out(11.9));
        assert!(s.blacked_out(12.0) && s.blacked_out(13.9));
        assert!(!s.blacked_out(14.0));
        // the begin is one event, however many messages it cuts
        let faults = s
            .report
            .events
            .iter()
            .filter(|e| e.kind == VehicleEventKind::Fault);
        assert_eq!(faults.count(), 1);
        assert!(s.lost(13.0) && s.report.blacked_out == 1);
        let mut d = Sitl::new(SitlConfig {
            drop: 1.0,
            ..SitlConfig::agile(Autopilot::ArduPilot)
        })
        .unwrap();
        assert!((0..10).all(|k| d.lost(k as f64)));
        assert_eq!(d.report.dropped, 10);
        // noise bursts are long enough to hold a frame header
        assert!((0..20).all(|_| d.noise().len() >= 12));
    }
}
