//! Scoring: each elapsed slot flown through the BLS field at the
//! vehicle's position, and the end of the episode.

use super::*;

impl Sitl {
    /// Closes every slot due by `now` (see the module docs).
    pub(super) fn score(&mut self, now: f64) {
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
            let target = self
                .target
                .map_or(s.position_m, |t| self.frame.from_ned(t[0], t[1]));
            let flown = FlownSlot {
                slot: s.t,
                x_m: s.position_m[0],
                y_m: s.position_m[1],
                altitude_m: -self.pos[2],
                p_u_w: s.p_u_w,
                data_bits: s.data_total_bits,
                target_x_m: target[0],
                target_y_m: target[1],
            };
            if let Some(f) = self.on_slot.as_mut() {
                f(&flown);
            }
            self.report.track.push(flown);
            self.report.slots_scored += 1;
            if self.report.slots_scored == self.cfg.scenario.slots {
                self.event(now, VehicleEventKind::Episode, "episode scored".into());
            }
        }
    }

    /// Scored, landed and disarmed for 3 s (so the last heartbeats and
    /// positions tell the bridge).
    pub(super) fn finished(&mut self, now: f64) -> bool {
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

    pub(super) fn finish(mut self, link: LinkStats) -> SitlReport {
        self.report.metrics = *self.env.metrics();
        self.report.final_mode = self.cfg.flavour.mode_name(self.mode);
        self.report.armed = self.armed;
        self.report.landed = !self.airborne();
        self.report.final_alt_m = -self.pos[2];
        self.report.link = link;
        self.report.frozen_s = self.clock.frozen().as_secs_f64();
        self.report
    }
}

#[cfg(test)]
mod tests {
    use crate::sitl::testkit::*;

    #[test]
    fn each_elapsed_slot_is_scored_where_the_vehicle_is() {
        let mut s = guided_airborne(50.0);
        s.score(5.0);
        assert_eq!(
            s.report.slots_scored, 0,
            "nothing before the episode starts"
        );
        s.t0 = Some(1.0);
        s.score(3.5); // slots 1 and 2 have ended by t0 + 2.5 s
        assert_eq!(s.report.slots_scored, 2);
        let area = s.frame.from_ned(s.pos[0], s.pos[1]);
        let t = &s.report.track;
        assert_eq!((t[0].slot, t[1].slot), (1, 2));
        assert_eq!([t[1].x_m, t[1].y_m], area);
        assert_eq!(t[1].altitude_m, 50.0);
        // not finished while airborne, armed and unscored
        assert!(!s.finished(4.0));
    }
}
