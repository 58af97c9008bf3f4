//! The per-slot CSV log: one row per slot and one per event.
use std::io::Write;

pub(super) const HEADER: &str = "t_s,kind,slot,target_x_m,target_y_m,target_north_m,target_east_m,target_down_m,reported_x_m,reported_y_m,reported_alt_m,sample_age_s,p_u_w,u_x,u_y,u_p,refused,detail";

pub(super) struct CsvLog(pub Box<dyn Write + Send>);

impl CsvLog {
    pub(super) fn slot(&mut self, r: &super::SlotRecord) -> std::io::Result<()> {
        writeln!(
            self.0,
            "{:.3},slot,{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.2},{:.3},{:.4},{:.5},{:.5},{:.5},{},",
            r.t_s,
            r.slot,
            r.target_m[0],
            r.target_m[1],
            r.target_ned[0],
            r.target_ned[1],
            r.target_ned[2],
            r.reported_m[0],
            r.reported_m[1],
            r.reported_alt_m,
            r.sample_age_s,
            r.p_u_w,
            r.action[0],
            r.action[1],
            r.action[2],
            r.refused as u8
        )
    }

    pub(super) fn event(&mut self, e: &super::BridgeEvent) -> std::io::Result<()> {
        let detail = e.detail.replace([',', '\n'], ";");
        writeln!(self.0, "{:.3},{:?},,,,,,,,,,,,,,,,{detail}", e.t_s, e.kind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::{BridgeEvent, EventKind};

    #[test]
    fn an_event_row_has_every_column() {
        /// A log file in memory, read back after the log is dropped.
        #[derive(Clone, Default)]
        struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
        impl Write for Shared {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let out = Shared::default();
        let mut log = CsvLog(Box::new(out.clone()));
        let e = BridgeEvent {
            t_s: 1.5,
            kind: EventKind::Handshake,
            detail: "armed, mode 4\nnext".into(),
            wall: std::time::Instant::now(),
        };
        log.event(&e).unwrap();
        drop(log);
        let row = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        // commas and line ends of the detail would break the row
        assert_eq!(row, "1.500,Handshake,,,,,,,,,,,,,,,,armed; mode 4;next\n");
        assert_eq!(row.split(',').count(), HEADER.split(',').count());
    }
}
