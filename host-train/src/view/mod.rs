//! The flight view: an episode, a flown log or a live flight drawn in the
//! browser (`aerocharge view`, `bridge --view`, `sitl --view`).
//!
//! Every source becomes a [`Flight`]: the field ([`FlightHeader`]) and one
//! [`SlotView`] per slot, each BLS's backlog and deliveries and the slot's
//! measures after it. A policy is flown through [`Env::step`]
//! ([`Flight::of_policy`]: the episode `evaluate` measures); a flown
//! trajectory (a `trace`, a bridge log, a SITL report, a live vehicle) is
//! scored slot by slot at its positions through [`Env::step_at`]
//! ([`FlightBuilder`]), the scoring the bridge and the simulated vehicle use
//! for a flight's own score. [`load`] reads each file kind; [`draw`]
//! draws a slot (SVG for the page, the same scene rasterised for a GIF);
//! [`server`] serves the page, replays and live flights.

pub mod draw;
pub mod server;

use std::path::{Path, PathBuf};

use aerocharge_core::{Env, EnvError, Scenario, ScenarioError};
use serde::Serialize;

use crate::evaluate::run_episode_with;
use crate::policy::Policy;
use crate::track::coverage_radius;

/// Why a flight could not be built or read.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// A file could not be read, or is not what it claims.
    #[error("{path}: {message}")]
    File {
        /// File.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A slot could not be flown or scored.
    #[error("slot {slot}: {error}")]
    Env {
        /// 1-based slot.
        slot: u32,
        /// What the environment said.
        error: EnvError,
    },
    /// The server could not start.
    #[error("view server on {addr}: {message}")]
    Server {
        /// Address.
        addr: String,
        /// What went wrong.
        message: String,
    },
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> ViewError {
    ViewError::File {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// The field a flight flies over.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlightHeader {
    /// What flew (a policy, a file).
    pub name: String,
    /// Episode seed of the field and traffic.
    pub seed: u64,
    /// Area width and height, m.
    pub area_m: [f32; 2],
    /// BLS positions, m.
    pub sensors: Vec<[f32; 2]>,
    /// Ground radius within which a BLS takes part in a slot, m.
    pub radius_m: f32,
    /// A BLS's buffer, bit (the backlog's full scale).
    pub buffer_bits: f32,
    /// Slots of an episode.
    pub slots: u32,
    /// The UAV's start, m.
    pub start_m: [f32; 2],
}

/// One slot as the view draws it: where the UAV and its target were at the
/// slot's end, each BLS's state, and the episode's measures so far.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SlotView {
    /// Slot `t`, 1-based.
    pub t: u32,
    /// UAV position at the slot's end, m.
    pub uav_m: [f32; 2],
    /// The target it was flying to (its own position under ideal motion).
    pub target_m: [f32; 2],
    /// Charging power `P_U`, W.
    pub p_u_w: f32,
    /// Each BLS's backlog after the slot, bit.
    pub backlog_bits: Vec<f32>,
    /// Each BLS's deliveries so far, bit.
    pub delivered_bits: Vec<f32>,
    /// BLSs that delivered in this slot (the uplink links).
    pub uplink: Vec<usize>,
    /// BLSs within the coverage radius (the power links).
    pub charged: Vec<usize>,
    /// Data collected in the slot, bit.
    pub data_slot_bits: f32,
    /// Data collected so far, bit.
    pub data_bits: f32,
    /// Jain's index of the slot's own deliveries (the per-slot reading).
    pub jain_slot: f32,
    /// Jain's index of the deliveries so far (the cumulative reading).
    pub jain_cumulative: f32,
    /// `f1` so far on the per-slot reading, bit.
    pub f1_per_slot: f32,
    /// `f1` so far on the cumulative reading, bit.
    pub f1_cumulative: f32,
    /// UAV energy so far `f2`, J.
    pub energy_j: f32,
    /// The slot paid the border penalty.
    pub border: bool,
    /// Border slots so far.
    pub border_slots: u32,
}

/// A flight: its field and its slots.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Flight {
    /// The field.
    pub header: FlightHeader,
    /// Slots `1..`, in order.
    pub slots: Vec<SlotView>,
}

/// Jain's index `(sum x)^2 / (n sum x^2)`; 0 where nothing was delivered.
pub fn jain(xs: &[f32]) -> f32 {
    let s: f32 = xs.iter().sum();
    let s2: f32 = xs.iter().map(|x| x * x).sum();
    if s2 <= 0.0 || xs.is_empty() {
        0.0
    } else {
        s * s / (xs.len() as f32 * s2)
    }
}

/// Each BLS's share of the deliveries so far, `C_i / sum C` (0 when
/// nothing was delivered).
pub fn shares(delivered: &[f32]) -> Vec<f32> {
    let s: f32 = delivered.iter().sum();
    delivered
        .iter()
        .map(|c| if s > 0.0 { c / s } else { 0.0 })
        .collect()
}

fn header(env: &Env, name: &str, seed: u64) -> FlightHeader {
    let sc = env.scenario();
    FlightHeader {
        name: name.to_owned(),
        seed,
        area_m: [sc.area_width_m, sc.area_height_m],
        sensors: env.sensors().to_vec(),
        radius_m: coverage_radius(sc),
        buffer_bits: sc.buffer_bits,
        slots: sc.slots,
        start_m: env.position(),
    }
}

/// The view of the slot `env` just ran, flown towards `target`.
fn slot_view(env: &Env, target: [f32; 2]) -> SlotView {
    let s = env.last_slot();
    let m = env.metrics();
    let n = env.sensors().len();
    let r = coverage_radius(env.scenario());
    let data = &s.data_bits[..n];
    let p = s.position_m;
    SlotView {
        t: s.t,
        uav_m: p,
        target_m: target,
        p_u_w: s.p_u_w,
        backlog_bits: env.backlog().to_vec(),
        delivered_bits: env.delivered().to_vec(),
        uplink: (0..n).filter(|&i| data[i] > 0.0).collect(),
        charged: env
            .sensors()
            .iter()
            .enumerate()
            .filter(|(_, q)| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= r * r)
            .map(|(i, _)| i)
            .collect(),
        data_slot_bits: s.data_total_bits,
        data_bits: m.total_data_bits,
        jain_slot: jain(data),
        jain_cumulative: jain(env.delivered()),
        f1_per_slot: m.f1_per_slot,
        f1_cumulative: m.f1_cumulative,
        energy_j: m.f2,
        border: s.border_hit,
        border_slots: m.border_slots,
    }
}

impl Flight {
    /// One episode of `policy` from seed `seed`, as `evaluate` flies it.
    pub fn of_policy(
        sc: &Scenario,
        policy: &mut dyn Policy,
        seed: u64,
        name: &str,
    ) -> Result<Flight, ViewError> {
        let mut env = Env::new(sc.clone())?;
        env.reset(seed);
        let header = header(&env, name, seed);
        let mut slots = Vec::with_capacity(sc.slots as usize);
        run_episode_with(&mut env, policy, seed, |e| {
            slots.push(slot_view(e, e.steered_position()))
        })
        .map_err(|error| ViewError::Env {
            slot: slots.len() as u32 + 1,
            error,
        })?;
        Ok(Flight { header, slots })
    }

    /// The last slot, if any flew.
    pub fn last(&self) -> Option<&SlotView> {
        self.slots.last()
    }
}

/// A flown trajectory scored slot by slot at its positions
/// ([`Env::step_at`]), as it arrives: a file read row by row or a live
/// vehicle.
pub struct FlightBuilder {
    env: Env,
    flight: Flight,
}

impl FlightBuilder {
    /// An empty flight over episode `seed` of `sc`.
    pub fn new(sc: &Scenario, seed: u64, name: &str) -> Result<FlightBuilder, ViewError> {
        let mut env = Env::new(sc.clone())?;
        env.reset(seed);
        let header = header(&env, name, seed);
        Ok(FlightBuilder {
            env,
            flight: Flight {
                header,
                slots: Vec::new(),
            },
        })
    }

    /// Scores the next slot, which ended at `position_m` charging with
    /// `p_u_w` while flying to `target_m`, and returns its view without
    /// keeping it (a live flight keeps its slots where it serves them). A
    /// slot past the episode or a non-finite input is refused with nothing
    /// changed.
    pub fn score(
        &mut self,
        position_m: [f32; 2],
        p_u_w: f32,
        target_m: [f32; 2],
    ) -> Result<SlotView, ViewError> {
        let slot = self.env.metrics().slots + 1;
        if !(target_m[0].is_finite() && target_m[1].is_finite()) {
            return Err(ViewError::Env {
                slot,
                error: EnvError::NonFiniteAction(0),
            });
        }
        self.env
            .step_at(position_m, p_u_w)
            .map_err(|error| ViewError::Env { slot, error })?;
        Ok(slot_view(&self.env, target_m))
    }

    /// [`FlightBuilder::score`], the view kept in the flight.
    pub fn push(
        &mut self,
        position_m: [f32; 2],
        p_u_w: f32,
        target_m: [f32; 2],
    ) -> Result<&SlotView, ViewError> {
        let view = self.score(position_m, p_u_w, target_m)?;
        self.flight.slots.push(view);
        Ok(self.flight.slots.last().expect("just pushed"))
    }

    /// The flight so far.
    pub fn flight(&self) -> &Flight {
        &self.flight
    }

    /// The flight, done.
    pub fn finish(self) -> Flight {
        self.flight
    }
}

/// Reads a per-slot CSV as `aerocharge trace` and `evaluate --trace` write
/// it (`t,x,y,p_u,...`): each row a slot that ended at `(x, y)` with `p_u`.
pub fn of_trace(sc: &Scenario, path: &Path, seed: u64) -> Result<Flight, ViewError> {
    let mut r = csv::Reader::from_path(path).map_err(|e| file_err(path, e))?;
    let h = r.headers().map_err(|e| file_err(path, e))?.clone();
    let want = crate::trace::slot_header(sc.n_sensors);
    if h.iter().collect::<Vec<_>>().join(",") != want {
        return Err(file_err(
            path,
            format!(
                "not a per-slot trace of this scenario's {} BLSs: its header should be `{want}`",
                sc.n_sensors
            ),
        ));
    }
    let mut b = FlightBuilder::new(sc, seed, &name_of(path))?;
    for (line, rec) in r.records().enumerate() {
        let rec = rec.map_err(|e| file_err(path, e))?;
        let num = |i: usize| number(&rec, i, &h, path, line + 2);
        let p = [num(1)?, num(2)?];
        b.push(p, num(3)?, p)
            .map_err(|e| at_line(path, line + 2, e))?;
    }
    finish(b, path)
}

/// Column `i` of a CSV row as a finite number, or an error naming the
/// file, the line and the column.
fn number(
    rec: &csv::StringRecord,
    i: usize,
    header: &csv::StringRecord,
    path: &Path,
    line: usize,
) -> Result<f32, ViewError> {
    rec.get(i)
        .and_then(|v| v.parse::<f32>().ok())
        .filter(|v| v.is_finite())
        .ok_or_else(|| {
            let col = header.get(i).unwrap_or("?");
            file_err(path, format!("line {line}: column `{col}` is not a number"))
        })
}

fn at_line(path: &Path, line: usize, e: ViewError) -> ViewError {
    file_err(path, format!("line {line}: {e}"))
}

fn finish(b: FlightBuilder, path: &Path) -> Result<Flight, ViewError> {
    let f = b.finish();
    if f.slots.is_empty() {
        return Err(file_err(path, "no slots"));
    }
    Ok(f)
}

fn name_of(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Reads a bridge log (`aerocharge bridge --log`): its `slot` rows carry
/// the position reported at each slot's start, so slot `k` is scored at the
/// position of row `k + 1` with row `k`'s power and target, as the bridge
/// scores its own flight; the last slot is closed by the bridge's `close`
/// row.
pub fn of_bridge_log(sc: &Scenario, path: &Path, seed: u64) -> Result<Flight, ViewError> {
    let mut r = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .map_err(|e| file_err(path, e))?;
    let h = r.headers().map_err(|e| file_err(path, e))?.clone();
    let col = |name: &str| {
        h.iter()
            .position(|c| c == name)
            .ok_or_else(|| file_err(path, format!("no `{name}` column: not a bridge log")))
    };
    let (kind, rx, ry) = (col("kind")?, col("reported_x_m")?, col("reported_y_m")?);
    let (tx, ty, pu) = (col("target_x_m")?, col("target_y_m")?, col("p_u_w")?);
    let mut b = FlightBuilder::new(sc, seed, &name_of(path))?;
    let mut prev: Option<(f32, [f32; 2])> = None;
    for (line, rec) in r.records().enumerate() {
        let rec = rec.map_err(|e| file_err(path, e))?;
        let k = rec.get(kind).unwrap_or_default();
        if k != "slot" && k != "close" {
            continue;
        }
        let num = |i: usize| number(&rec, i, &h, path, line + 2);
        let reported = [num(rx)?, num(ry)?];
        if let Some((p_u, target)) = prev {
            if b.flight().slots.len() < sc.slots as usize {
                b.push(reported, p_u, target)
                    .map_err(|e| at_line(path, line + 2, e))?;
            }
        }
        prev = (k == "slot")
            .then(|| Ok::<_, ViewError>((num(pu)?, [num(tx)?, num(ty)?])))
            .transpose()?;
    }
    finish(b, path)
}

/// Reads a simulated vehicle's report (`aerocharge sitl --out`): its
/// `track`, each slot scored where the vehicle ended it.
pub fn of_sitl_report(sc: &Scenario, path: &Path, seed: Option<u64>) -> Result<Flight, ViewError> {
    #[derive(serde::Deserialize)]
    struct Slot {
        x_m: f32,
        y_m: f32,
        p_u_w: f32,
        // reports of older builds have no target
        target_x_m: Option<f32>,
        target_y_m: Option<f32>,
    }
    #[derive(serde::Deserialize)]
    struct Report {
        seed: u64,
        track: Vec<Slot>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
    let r: Report = serde_json::from_str(&text).map_err(|e| file_err(path, e))?;
    let mut b = FlightBuilder::new(sc, seed.unwrap_or(r.seed), &name_of(path))?;
    for (i, s) in r.track.iter().enumerate() {
        let p = [s.x_m, s.y_m];
        let target = [s.target_x_m.unwrap_or(p[0]), s.target_y_m.unwrap_or(p[1])];
        b.push(p, s.p_u_w, target)
            .map_err(|e| file_err(path, format!("track[{i}]: {e}")))?;
    }
    finish(b, path)
}

/// A bridge's report (`aerocharge bridge --report`): its `slots`, scored as
/// [`of_bridge_log`] scores a log's rows (the last slot, which the report
/// does not close, is left out).
pub fn of_bridge_report(sc: &Scenario, path: &Path, seed: u64) -> Result<Flight, ViewError> {
    #[derive(serde::Deserialize)]
    struct Slot {
        target_m: [f32; 2],
        reported_m: [f32; 2],
        p_u_w: f32,
    }
    #[derive(serde::Deserialize)]
    struct Report {
        slots: Vec<Slot>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
    let r: Report = serde_json::from_str(&text).map_err(|e| file_err(path, e))?;
    let mut b = FlightBuilder::new(sc, seed, &name_of(path))?;
    for (i, w) in r.slots.windows(2).enumerate() {
        b.push(w[1].reported_m, w[0].p_u_w, w[0].target_m)
            .map_err(|e| file_err(path, format!("slots[{}]: {e}", i + 1)))?;
    }
    finish(b, path)
}

/// What `aerocharge view FILE` reads, by what the file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// A per-slot trace CSV.
    Trace,
    /// A bridge CSV log.
    BridgeLog,
    /// A simulated vehicle's JSON report.
    SitlReport,
    /// A bridge's JSON report.
    BridgeReport,
    /// An `evaluate --out` JSON (its policy is flown again on the episode's seed).
    Evaluation,
    /// A training run directory (its `policy-best.bin` on its evaluation seeds).
    RunDir,
}

/// Tells what `path` is: a directory with a `config.toml` is a run; a CSV
/// by its header; a JSON by its keys.
pub fn source_of(path: &Path) -> Result<Source, ViewError> {
    if path.is_dir() {
        if path.join("config.toml").is_file() {
            return Ok(Source::RunDir);
        }
        return Err(file_err(
            path,
            "a directory without config.toml: not a training run",
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
    let first = text.lines().next().unwrap_or_default();
    if first.starts_with("t,x,y,p_u,") {
        return Ok(Source::Trace);
    }
    if first.starts_with("t_s,kind,slot,") {
        return Ok(Source::BridgeLog);
    }
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|_| {
        file_err(
            path,
            "neither a trace or bridge CSV nor a JSON report (sitl --out, bridge --report, evaluate --out)",
        )
    })?;
    let has = |k: &str| v.get(k).is_some() || v.get(0).and_then(|e| e.get(k)).is_some();
    if has("track") {
        Ok(Source::SitlReport)
    } else if has("slots") && has("outcome") {
        Ok(Source::BridgeReport)
    } else if has("episodes") && has("policy") {
        Ok(Source::Evaluation)
    } else {
        Err(file_err(path, "a JSON file of no kind the view reads"))
    }
}

#[cfg(test)]
mod tests;
