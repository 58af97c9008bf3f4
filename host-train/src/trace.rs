//! Replaying an action trace: an action CSV in, a per-slot CSV out.
//!
//! Input: header `u1,u2,u3`, then one row per slot with values in
//! `[-1, 1]`; at most `T` rows (fewer run a partial episode). Output: header
//! `t,x,y,p_u,energy_propulsion,energy_charging,data_total,jain,reward`
//! then `data_0 .. data_{N-1}`, one row per slot.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use aerocharge_core::{Env, EpisodeMetrics, Scenario};

use crate::csv_row::display;

/// Why a trace was refused; one line naming the file and the row.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The action file could not be read or the output written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        error: std::io::Error,
    },
    /// The CSV itself is malformed.
    #[error("{path}:{line}: {message}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What went wrong.
        message: String,
    },
    /// The header is not `u1,u2,u3`.
    #[error("{path}:1: header must be `u1,u2,u3`, found `{found}`")]
    Header {
        /// The file.
        path: PathBuf,
        /// The header found.
        found: String,
    },
    /// A value is not a number in `[-1, 1]`.
    #[error("{path}:{line}: column {column}: `{value}` is not a number in [-1, 1]")]
    Value {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// Column name.
        column: &'static str,
        /// The text found.
        value: String,
    },
    /// More rows than the episode has slots, or none.
    #[error("{path}: {rows} action rows; the scenario runs 1..={slots} slots")]
    Length {
        /// The file.
        path: PathBuf,
        /// Rows found.
        rows: usize,
        /// Slots per episode.
        slots: u32,
    },
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] aerocharge_core::ScenarioError),
}

const COLUMNS: [&str; 3] = ["u1", "u2", "u3"];

/// Reads an action CSV from `reader`; `path` names it in errors.
pub fn parse_actions(reader: impl Read, path: &Path) -> Result<Vec<[f32; 3]>, TraceError> {
    let mut rdr = csv::ReaderBuilder::new()
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(reader);
    let csv_err = |e: csv::Error| TraceError::Csv {
        path: path.to_owned(),
        line: e.position().map_or(0, |p| p.line()),
        message: e.to_string(),
    };
    let header = rdr.headers().map_err(csv_err)?.clone();
    if header.iter().ne(COLUMNS) {
        return Err(TraceError::Header {
            path: path.to_owned(),
            found: header.iter().collect::<Vec<_>>().join(","),
        });
    }
    let mut actions = Vec::new();
    for record in rdr.records() {
        let record = record.map_err(csv_err)?;
        let line = record.position().map_or(0, |p| p.line());
        if record.len() != 3 {
            return Err(TraceError::Csv {
                path: path.to_owned(),
                line,
                message: format!("{} columns, expected 3 (u1,u2,u3)", record.len()),
            });
        }
        let mut u = [0.0f32; 3];
        for (k, field) in record.iter().enumerate() {
            match field.parse::<f32>() {
                Ok(v) if (-1.0..=1.0).contains(&v) => u[k] = v,
                _ => {
                    return Err(TraceError::Value {
                        path: path.to_owned(),
                        line,
                        column: COLUMNS[k],
                        value: field.to_owned(),
                    })
                }
            }
        }
        actions.push(u);
    }
    Ok(actions)
}

/// Reads an action CSV file.
pub fn read_actions(path: &Path) -> Result<Vec<[f32; 3]>, TraceError> {
    let file = std::fs::File::open(path).map_err(|error| TraceError::Io {
        path: path.to_owned(),
        error,
    })?;
    parse_actions(std::io::BufReader::new(file), path)
}

/// Header of the per-slot CSV for `n` BLSs:
/// `t,x,y,p_u,energy_propulsion,energy_charging,data_total,jain,reward,data_0..`.
pub fn slot_header(n: usize) -> String {
    let mut header =
        String::from("t,x,y,p_u,energy_propulsion,energy_charging,data_total,jain,reward");
    for i in 0..n {
        header += &format!(",data_{i}");
    }
    header
}

/// The fixed columns of a per-slot CSV row (see [`slot_header`]); the
/// `data_i` columns follow.
#[derive(Clone, Copy, Debug, serde::Serialize)]
struct SlotRow {
    t: u32,
    #[serde(serialize_with = "display")]
    x: f32,
    #[serde(serialize_with = "display")]
    y: f32,
    #[serde(serialize_with = "display")]
    p_u: f32,
    #[serde(serialize_with = "display")]
    energy_propulsion: f32,
    #[serde(serialize_with = "display")]
    energy_charging: f32,
    #[serde(serialize_with = "display")]
    data_total: f32,
    #[serde(serialize_with = "display")]
    jain: f32,
    #[serde(serialize_with = "display")]
    reward: f32,
}

/// A number written in its `Display` form.
#[derive(Clone, Copy, Debug)]
struct Shown(f32);

impl serde::Serialize for Shown {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        display(&self.0, s)
    }
}

/// One row of the per-slot CSV (see [`slot_header`]), written by
/// `csv::Writer` from the fixed columns and the per-BLS data.
pub fn slot_row(s: &aerocharge_core::SlotInfo, n: usize) -> String {
    let row = SlotRow {
        t: s.t,
        x: s.position_m[0],
        y: s.position_m[1],
        p_u: s.p_u_w,
        energy_propulsion: s.energy_propulsion_j,
        energy_charging: s.energy_charging_j,
        data_total: s.data_total_bits,
        jain: s.jain,
        reward: s.reward,
    };
    let data: Vec<Shown> = s.data_bits[..n].iter().map(|&d| Shown(d)).collect();
    crate::csv_row::line(&(row, data))
}

/// Runs `actions` from `reset(seed)` and writes the per-slot CSV to `out`
/// (`out_name` names it in errors). Returns the episode's metrics.
pub fn run_trace(
    scenario: &Scenario,
    actions: &[[f32; 3]],
    seed: u64,
    out: impl Write,
    actions_path: &Path,
    out_name: &Path,
) -> Result<EpisodeMetrics, TraceError> {
    if actions.is_empty() || actions.len() > scenario.slots as usize {
        return Err(TraceError::Length {
            path: actions_path.to_owned(),
            rows: actions.len(),
            slots: scenario.slots,
        });
    }
    let mut env = Env::new(scenario.clone())?;
    env.reset(seed);
    let n = scenario.n_sensors;
    let io_err = |error: std::io::Error| TraceError::Io {
        path: out_name.to_owned(),
        error,
    };
    let mut w = std::io::BufWriter::new(out);
    writeln!(w, "{}", slot_header(n)).map_err(io_err)?;
    for &u in actions {
        // Validated above to be finite; the episode has room for every row.
        env.step(u).expect("finite actions within T slots");
        writeln!(w, "{}", slot_row(env.last_slot(), n)).map_err(io_err)?;
    }
    w.flush().map_err(io_err)?;
    Ok(*env.metrics())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("a.csv")
    }

    #[test]
    fn parses_and_reports_lines() {
        let a = parse_actions("u1,u2,u3\n0.5,-1,1\n0,0,0\n".as_bytes(), p()).unwrap();
        assert_eq!(a, vec![[0.5, -1.0, 1.0], [0.0; 3]]);
        let e = parse_actions("x,y\n".as_bytes(), p()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a.csv:1: header must be `u1,u2,u3`, found `x,y`"
        );
        let e = parse_actions("u1,u2,u3\n0,0,0\n0,1.5,0\n".as_bytes(), p()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a.csv:3: column u2: `1.5` is not a number in [-1, 1]"
        );
        let e = parse_actions("u1,u2,u3\n0,0\n".as_bytes(), p()).unwrap_err();
        assert_eq!(e.to_string(), "a.csv:2: 2 columns, expected 3 (u1,u2,u3)");
        let e = parse_actions("u1,u2,u3\nNaN,0,0\n".as_bytes(), p()).unwrap_err();
        assert!(e.to_string().contains("column u1: `NaN`"));
    }

    #[test]
    fn writes_one_row_per_slot() {
        let s = Scenario {
            n_sensors: 3,
            ..Scenario::default()
        };
        let actions = vec![[1.0, 0.0, 1.0]; 4];
        let mut out = Vec::new();
        let m = run_trace(&s, &actions, 7, &mut out, p(), Path::new("-")).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "t,x,y,p_u,energy_propulsion,energy_charging,data_total,jain,reward,data_0,data_1,data_2"
        );
        assert_eq!(lines.len(), 5);
        assert!(lines[4].starts_with("4,180,100,10,"), "{}", lines[4]);
        assert_eq!(m.slots, 4);
        let too_many = vec![[0.0; 3]; 201];
        let e = run_trace(
            &Scenario::default(),
            &too_many,
            0,
            Vec::new(),
            p(),
            Path::new("-"),
        );
        assert!(matches!(e, Err(TraceError::Length { rows: 201, .. })));
    }
}
