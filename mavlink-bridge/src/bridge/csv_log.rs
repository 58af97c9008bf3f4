//! The per-slot CSV log: one row per slot and one per event, both
//! [`LogRow`]s written by `csv::Writer` (an event leaves the slot columns
//! empty). Numbers keep the fixed decimals they always had.

use std::io::Write;

use serde::{Serialize, Serializer};

/// The log's header: the fields of [`LogRow`].
pub(super) const HEADER: &str = "t_s,kind,slot,target_x_m,target_y_m,target_north_m,target_east_m,target_down_m,reported_x_m,reported_y_m,reported_alt_m,sample_age_s,p_u_w,u_x,u_y,u_p,refused,detail";

/// A number with `D` decimals, or an empty field for `None`.
fn fixed<const D: usize, S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(v) => s.collect_str(&format_args!("{v:.D$}")),
        None => s.serialize_none(),
    }
}

/// One line of the log.
#[derive(Debug, Default, Serialize)]
pub(super) struct LogRow {
    #[serde(serialize_with = "fixed::<3, _>")]
    t_s: Option<f64>,
    /// `slot`, or the event's kind.
    kind: String,
    slot: Option<u32>,
    #[serde(serialize_with = "fixed::<3, _>")]
    target_x_m: Option<f64>,
    #[serde(serialize_with = "fixed::<3, _>")]
    target_y_m: Option<f64>,
    #[serde(serialize_with = "fixed::<3, _>")]
    target_north_m: Option<f64>,
    #[serde(serialize_with = "fixed::<3, _>")]
    target_east_m: Option<f64>,
    #[serde(serialize_with = "fixed::<3, _>")]
    target_down_m: Option<f64>,
    #[serde(serialize_with = "fixed::<3, _>")]
    reported_x_m: Option<f64>,
    #[serde(serialize_with = "fixed::<3, _>")]
    reported_y_m: Option<f64>,
    #[serde(serialize_with = "fixed::<2, _>")]
    reported_alt_m: Option<f64>,
    #[serde(serialize_with = "fixed::<3, _>")]
    sample_age_s: Option<f64>,
    #[serde(serialize_with = "fixed::<4, _>")]
    p_u_w: Option<f64>,
    #[serde(serialize_with = "fixed::<5, _>")]
    u_x: Option<f64>,
    #[serde(serialize_with = "fixed::<5, _>")]
    u_y: Option<f64>,
    #[serde(serialize_with = "fixed::<5, _>")]
    u_p: Option<f64>,
    refused: Option<u8>,
    /// An event's text (commas and line ends as `;`).
    detail: String,
}

/// The log, over any writer.
pub(super) struct CsvLog(csv::Writer<Box<dyn Write + Send>>);

impl CsvLog {
    /// A log on `w`, its header written.
    pub(super) fn new(w: Box<dyn Write + Send>) -> std::io::Result<CsvLog> {
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .terminator(csv::Terminator::Any(b'\n'))
            .from_writer(w);
        w.write_record(HEADER.split(','))?;
        Ok(CsvLog(w))
    }

    /// A slot's row.
    pub(super) fn slot(&mut self, r: &super::SlotRecord) -> std::io::Result<()> {
        let f = |x: f32| Some(f64::from(x));
        let row = LogRow {
            t_s: Some(r.t_s),
            kind: "slot".into(),
            slot: Some(r.slot),
            target_x_m: f(r.target_m[0]),
            target_y_m: f(r.target_m[1]),
            target_north_m: f(r.target_ned[0]),
            target_east_m: f(r.target_ned[1]),
            target_down_m: f(r.target_ned[2]),
            reported_x_m: f(r.reported_m[0]),
            reported_y_m: f(r.reported_m[1]),
            reported_alt_m: f(r.reported_alt_m),
            sample_age_s: Some(r.sample_age_s),
            p_u_w: f(r.p_u_w),
            u_x: f(r.action[0]),
            u_y: f(r.action[1]),
            u_p: f(r.action[2]),
            refused: Some(u8::from(r.refused)),
            detail: String::new(),
        };
        Ok(self.0.serialize(row)?)
    }

    /// The row that closes slot `slot`: the position the vehicle reported
    /// at its end, which no `slot` row carries for the last slot (a
    /// `slot` row's position is the one at that slot's start).
    pub(super) fn close(
        &mut self,
        t_s: f64,
        slot: u32,
        reported_m: [f32; 2],
        p_u_w: f32,
    ) -> std::io::Result<()> {
        let row = LogRow {
            t_s: Some(t_s),
            kind: "close".into(),
            slot: Some(slot),
            reported_x_m: Some(f64::from(reported_m[0])),
            reported_y_m: Some(f64::from(reported_m[1])),
            p_u_w: Some(f64::from(p_u_w)),
            ..LogRow::default()
        };
        Ok(self.0.serialize(row)?)
    }

    /// An event's row.
    pub(super) fn event(&mut self, e: &super::BridgeEvent) -> std::io::Result<()> {
        let row = LogRow {
            t_s: Some(e.t_s),
            kind: format!("{:?}", e.kind),
            detail: e.detail.replace([',', '\n'], ";"),
            ..LogRow::default()
        };
        Ok(self.0.serialize(row)?)
    }

    /// Flushes what is written so far.
    pub(super) fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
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
        let mut log = CsvLog::new(Box::new(out.clone())).unwrap();
        let e = BridgeEvent {
            t_s: 1.5,
            kind: EventKind::Handshake,
            detail: "armed, mode 4\nnext".into(),
            wall: std::time::Instant::now(),
        };
        log.event(&e).unwrap();
        drop(log);
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        let (header, row) = text.split_once('\n').unwrap();
        assert_eq!(header, HEADER);
        // commas and line ends of the detail would break the row
        assert_eq!(row, "1.500,Handshake,,,,,,,,,,,,,,,,armed; mode 4;next\n");
        assert_eq!(row.split(',').count(), HEADER.split(',').count());
        // the header is the row's fields
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(LogRow::default()).unwrap();
        let fields = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(fields.lines().next(), Some(HEADER));
    }
}
