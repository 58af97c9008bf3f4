//! TensorBoard event files: every run's curves as they are written, so
//! that `tensorboard --logdir runs/` shows a run while it trains.
//!
//! A run directory gets `tb/events.out.tfevents.<unix seconds>.aerocharge`,
//! TensorBoard's documented record format (the format of TensorFlow's
//! `TFRecordWriter`):
//!
//! ```text
//! u64 length (little-endian) | u32 masked CRC-32C of those 8 bytes
//! length bytes: a protobuf `tensorflow.Event` | u32 masked CRC-32C of them
//! masked(c) = ((c >> 15) | (c << 17)) + 0xa282ead8   (mod 2^32)
//! ```
//!
//! The first event carries `file_version = "brain.Event:2"`; every other
//! one a `Summary` of scalars (`Summary.Value { tag, simple_value }`), so
//! a value is stored as `f32`. Only the four protobuf fields this needs
//! are written, by hand ([`encode_event`]): `Event.wall_time` (1, double),
//! `Event.step` (2, int64), `Event.file_version` (3, string),
//! `Event.summary` (5), and `Summary.value` (1) with its `tag` (1) and
//! `simple_value` (2, float). Writing them takes fifty lines; the crates
//! that write event files (`tensorboard-rs`, `tboard`) are unmaintained
//! and pull in a protobuf code generator and its runtime for these few
//! fields, so this module writes the format itself, reads back what it
//! wrote ([`read_events`], for the resumed run below and the tests), and
//! the test suite reads the files with TensorBoard's own reader
//! (`tensorboard.backend.event_processing.event_accumulator`,
//! `tests/py/tensorboard_read.py`).
//!
//! A resumed run ([`EventWriter::resume`]) keeps the events of the steps
//! its checkpoint holds and drops those written after it, so the curves
//! go on from the checkpoint without a second copy of any step.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The folder of a run's event files, inside its run directory.
pub const TB_DIR: &str = "tb";

/// `file_version` of the first event.
pub const FILE_VERSION: &str = "brain.Event:2";

/// An event file error: the path and what failed.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct TbError {
    /// The event file or folder.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

fn tb_err(path: &Path, e: impl std::fmt::Display) -> TbError {
    TbError {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// The record format's masked CRC.
pub fn masked_crc(data: &[u8]) -> u32 {
    let c = aerocharge_core::checksum::crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xA282_EAD8)
}

/// One event as this module writes and reads it.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    /// Seconds since the Unix epoch.
    pub wall_time: f64,
    /// The curve's x: episode, iteration or evaluation episode.
    pub step: i64,
    /// `Some` on the first event of a file.
    pub file_version: Option<String>,
    /// `(tag, value)` scalars.
    pub scalars: Vec<(String, f32)>,
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn len_field(out: &mut Vec<u8>, key: u8, bytes: &[u8]) {
    out.push(key);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// `e` as a protobuf `tensorflow.Event`.
pub fn encode_event(e: &Event) -> Vec<u8> {
    let mut out = Vec::with_capacity(32 + 24 * e.scalars.len());
    out.push(0x09); // wall_time: field 1, 64-bit
    out.extend_from_slice(&e.wall_time.to_le_bytes());
    out.push(0x10); // step: field 2, varint (int64: two's complement)
    varint(&mut out, e.step as u64);
    if let Some(v) = &e.file_version {
        len_field(&mut out, 0x1A, v.as_bytes()); // file_version: field 3
    }
    if !e.scalars.is_empty() {
        let mut summary = Vec::new();
        for (tag, value) in &e.scalars {
            let mut v = Vec::with_capacity(tag.len() + 8);
            len_field(&mut v, 0x0A, tag.as_bytes()); // Value.tag: field 1
            v.push(0x15); // Value.simple_value: field 2, 32-bit
            v.extend_from_slice(&value.to_le_bytes());
            len_field(&mut summary, 0x0A, &v); // Summary.value: field 1
        }
        len_field(&mut out, 0x2A, &summary); // summary: field 5
    }
    out
}

/// A protobuf reader over what [`encode_event`] writes (and any field it
/// does not know, skipped by its wire type).
struct Pb<'a> {
    b: &'a [u8],
}

impl<'a> Pb<'a> {
    fn varint(&mut self) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&byte, rest) = self.b.split_first()?;
            self.b = rest;
            v |= u64::from(byte & 0x7F) << shift;
            if byte & 0x80 == 0 {
                return Some(v);
            }
        }
        None
    }

    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        if self.b.len() < n {
            return None;
        }
        let (a, rest) = self.b.split_at(n);
        self.b = rest;
        Some(a)
    }

    /// The next field: its number and its payload by wire type.
    fn field(&mut self) -> Option<(u64, Wire<'a>)> {
        let key = self.varint()?;
        let wire = match key & 7 {
            0 => Wire::Varint(self.varint()?),
            1 => Wire::Fixed64(self.take(8)?),
            2 => {
                let n = usize::try_from(self.varint()?).ok()?;
                Wire::Bytes(self.take(n)?)
            }
            5 => Wire::Fixed32(self.take(4)?),
            _ => return None,
        };
        Some((key >> 3, wire))
    }
}

enum Wire<'a> {
    Varint(u64),
    Fixed64(&'a [u8]),
    Bytes(&'a [u8]),
    Fixed32(&'a [u8]),
}

/// Decodes one `tensorflow.Event`; `None` where the bytes are not one.
pub fn decode_event(bytes: &[u8]) -> Option<Event> {
    let mut e = Event {
        wall_time: 0.0,
        step: 0,
        file_version: None,
        scalars: Vec::new(),
    };
    let mut pb = Pb { b: bytes };
    while !pb.b.is_empty() {
        match pb.field()? {
            (1, Wire::Fixed64(b)) => e.wall_time = f64::from_le_bytes(b.try_into().ok()?),
            (2, Wire::Varint(v)) => e.step = v as i64,
            (3, Wire::Bytes(b)) => e.file_version = Some(String::from_utf8(b.to_vec()).ok()?),
            (5, Wire::Bytes(b)) => {
                let mut s = Pb { b };
                while !s.b.is_empty() {
                    let (1, Wire::Bytes(v)) = s.field()? else {
                        continue;
                    };
                    let (mut tag, mut value) = (None, None);
                    let mut vb = Pb { b: v };
                    while !vb.b.is_empty() {
                        match vb.field()? {
                            (1, Wire::Bytes(t)) => tag = Some(String::from_utf8(t.to_vec()).ok()?),
                            (2, Wire::Fixed32(f)) => {
                                value = Some(f32::from_le_bytes(f.try_into().ok()?))
                            }
                            _ => {}
                        }
                    }
                    if let (Some(t), Some(v)) = (tag, value) {
                        e.scalars.push((t, v));
                    }
                }
            }
            _ => {}
        }
    }
    Some(e)
}

/// One record of the file format around `data`.
pub fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

/// Every event of an event file, in order. A truncated last record (a run
/// killed while writing) ends the list; a record whose CRC does not match
/// is an error.
pub fn read_events(path: &Path) -> Result<Vec<Event>, TbError> {
    let bytes = std::fs::read(path).map_err(|e| tb_err(path, e))?;
    let mut out = Vec::new();
    let mut at = 0usize;
    while bytes.len() - at >= 12 {
        let len_bytes = &bytes[at..at + 8];
        let crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().expect("4 bytes"));
        if crc != masked_crc(len_bytes) {
            return Err(tb_err(path, format!("record at byte {at}: bad length CRC")));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| (at + 12).checked_add(l))
            .filter(|&e| e + 4 <= bytes.len())
        else {
            break; // cut short
        };
        let data = &bytes[at + 12..end];
        let crc = u32::from_le_bytes(bytes[end..end + 4].try_into().expect("4 bytes"));
        if crc != masked_crc(data) {
            return Err(tb_err(path, format!("record at byte {at}: bad data CRC")));
        }
        let e = decode_event(data)
            .ok_or_else(|| tb_err(path, format!("record at byte {at}: not an Event")))?;
        out.push(e);
        at = end + 4;
    }
    Ok(out)
}

/// The event files of a `tb/` folder, oldest first (by name: the Unix
/// seconds of their creation).
pub fn event_files(dir: &Path) -> Result<Vec<PathBuf>, TbError> {
    let mut files = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Ok(files);
    };
    for entry in rd {
        let p = entry.map_err(|e| tb_err(dir, e))?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if name.starts_with("events.out.tfevents.") {
            files.push(p);
        }
    }
    files.sort();
    Ok(files)
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The first column of a CSV row as a step (the episode or iteration that
/// `metrics.csv`, `eval.csv`, `es.csv` and `validation.csv` begin with).
pub fn first_column(row: &str) -> Option<i64> {
    row.split(',').next()?.parse().ok()
}

/// Appends scalar events to a run's event file, flushed after each call.
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl EventWriter {
    /// A new event file in `dir` (created if missing), after any there.
    pub fn create(dir: &Path) -> Result<EventWriter, TbError> {
        std::fs::create_dir_all(dir).map_err(|e| tb_err(dir, e))?;
        let t = now();
        // one file per second at most: a later name than any already there
        let mut secs = t as u64;
        let last = event_files(dir)?.last().cloned();
        let path = loop {
            let p = dir.join(format!("events.out.tfevents.{secs:010}.aerocharge"));
            if !p.exists() && last.as_ref().is_none_or(|l| p > *l) {
                break p;
            }
            secs += 1;
        };
        let file = File::create(&path).map_err(|e| tb_err(&path, e))?;
        let mut w = EventWriter {
            path,
            out: BufWriter::new(file),
        };
        w.write(&Event {
            wall_time: t,
            step: 0,
            file_version: Some(FILE_VERSION.into()),
            scalars: Vec::new(),
        })?;
        Ok(w)
    }

    /// Reopens the events of a resumed run in `dir`: every event file there
    /// is read, the events of steps below `keep_below` are written again
    /// (wall times kept) into one file, the rest dropped, and writing goes
    /// on after them. Without a file there it is [`EventWriter::create`].
    pub fn resume(dir: &Path, keep_below: i64) -> Result<EventWriter, TbError> {
        let old = event_files(dir)?;
        let mut kept = Vec::new();
        for f in &old {
            for e in read_events(f)? {
                if e.file_version.is_none() && e.step < keep_below {
                    kept.push(e);
                }
            }
        }
        let mut w = EventWriter::create(dir)?;
        for e in &kept {
            w.write(e)?;
        }
        w.flush()?;
        for f in &old {
            std::fs::remove_file(f).map_err(|e| tb_err(f, e))?;
        }
        Ok(w)
    }

    fn write(&mut self, e: &Event) -> Result<(), TbError> {
        self.out
            .write_all(&record(&encode_event(e)))
            .map_err(|err| tb_err(&self.path, err))
    }

    fn flush(&mut self) -> Result<(), TbError> {
        self.out.flush().map_err(|e| tb_err(&self.path, e))
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One event of `scalars` at `step`, now, flushed.
    pub fn scalars(&mut self, step: i64, scalars: Vec<(String, f32)>) -> Result<(), TbError> {
        self.write(&Event {
            wall_time: now(),
            step,
            file_version: None,
            scalars,
        })?;
        self.flush()
    }

    /// A CSV row as scalars `prefix/column` at `step`: every column of
    /// `header` but `skip` (the step's own column), each parsed as a number
    /// (a column that is not one, such as `true`/`false`, is 1 or 0; other
    /// text is left out); `extra` after them.
    pub fn csv_row(
        &mut self,
        prefix: &str,
        step: i64,
        header: &str,
        row: &str,
        skip: &str,
        extra: &[(&str, f64)],
    ) -> Result<(), TbError> {
        let mut scalars = Vec::new();
        for (h, v) in header.split(',').zip(row.split(',')) {
            if h == skip {
                continue;
            }
            let value = match v {
                "true" => 1.0,
                "false" => 0.0,
                _ => match v.parse::<f64>() {
                    Ok(x) => x,
                    Err(_) => continue,
                },
            };
            scalars.push((format!("{prefix}/{h}"), value as f32));
        }
        for (h, v) in extra {
            scalars.push((format!("{prefix}/{h}"), *v as f32));
        }
        self.scalars(step, scalars)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("aerocharge-tb-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn the_mask_of_the_check_string() {
        // aerocharge_core::checksum::crc32c("123456789") = 0xE3069283 (RFC 3720)
        // ((c >> 15) | (c << 17)) + 0xa282ead8 by hand for c = 0xE3069283:
        // 0x0001C60D | 0x25060000 = 0x2507C60D, plus 0xA282EAD8
        assert_eq!(masked_crc(b"123456789"), 0xC78A_B0E5);
    }

    #[test]
    fn an_event_encodes_as_protobuf_by_hand() {
        let e = Event {
            wall_time: 1.5,
            step: 300,
            file_version: None,
            scalars: vec![("a/b".into(), 2.0)],
        };
        let b = encode_event(&e);
        let mut want = vec![0x09];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        // step 300 = 0b10_0101100: varint 0xAC 0x02
        want.extend_from_slice(&[0x10, 0xAC, 0x02]);
        // summary { value { tag "a/b" simple_value 2.0 } }
        want.extend_from_slice(&[0x2A, 12, 0x0A, 10, 0x0A, 3, b'a', b'/', b'b', 0x15]);
        want.extend_from_slice(&2.0f32.to_le_bytes());
        assert_eq!(b, want);
        assert_eq!(decode_event(&b).unwrap(), e);
        // a negative step is a ten-byte varint and comes back
        let neg = Event { step: -1, ..e };
        assert_eq!(decode_event(&encode_event(&neg)).unwrap(), neg);
    }

    #[test]
    fn rows_written_are_read_back_and_a_resume_drops_the_steps_after_it() {
        let dir = tmp("resume");
        let header = "episode,return,f1,best";
        let mut w = EventWriter::create(&dir).unwrap();
        for k in 0..5 {
            let row = format!("{k},{}.5,NaN,{}", k * 10, k % 2 == 0);
            w.csv_row("train", k, header, &row, "episode", &[("x", 7.0)])
                .unwrap();
        }
        drop(w);
        let files = event_files(&dir).unwrap();
        assert_eq!(files.len(), 1);
        let ev = read_events(&files[0]).unwrap();
        assert_eq!(ev.len(), 6);
        assert_eq!(ev[0].file_version.as_deref(), Some(FILE_VERSION));
        let tags: Vec<&str> = ev[3].scalars.iter().map(|s| s.0.as_str()).collect();
        assert_eq!(tags, ["train/return", "train/f1", "train/best", "train/x"]);
        assert_eq!((ev[3].step, ev[3].scalars[0].1), (2, 20.5));
        assert_eq!((ev[3].scalars[2].1, ev[3].scalars[3].1), (1.0, 7.0));
        assert!(ev[3].scalars[1].1.is_nan());
        // the checkpoint holds steps 0..3: steps 3 and 4 go
        let mut w = EventWriter::resume(&dir, 3).unwrap();
        w.csv_row("train", 3, header, "3,99,1,false", "episode", &[])
            .unwrap();
        drop(w);
        let files = event_files(&dir).unwrap();
        assert_eq!(files.len(), 1, "{files:?}");
        let ev = read_events(&files[0]).unwrap();
        let steps: Vec<i64> = ev.iter().skip(1).map(|e| e.step).collect();
        assert_eq!(steps, vec![0, 1, 2, 3]);
        assert_eq!(ev[4].scalars[0], ("train/return".to_string(), 99.0));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_cut_record_ends_the_file_and_a_flipped_byte_is_refused() {
        let dir = tmp("cut");
        let mut w = EventWriter::create(&dir).unwrap();
        w.scalars(1, vec![("a".into(), 1.0)]).unwrap();
        let path = w.path().to_owned();
        drop(w);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert_eq!(read_events(&path).unwrap().len(), 1);
        let mut bad = bytes.clone();
        let n = bad.len();
        bad[n - 6] ^= 1;
        std::fs::write(&path, &bad).unwrap();
        let e = read_events(&path).unwrap_err().to_string();
        assert!(e.contains("bad data CRC"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
