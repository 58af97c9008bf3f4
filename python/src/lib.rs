//! `aerocharge._core`: the Rust half of the Python package.
//!
//! Thin bindings, no model code: [`aerocharge_core::Env`] stepped one slot
//! per call ([`Core`]) or a batch of them per call into NumPy arrays the
//! caller preallocated ([`VectorCore`]); the `no_std` policy kernel on a
//! float or int8 blob ([`Policy`]); and `aerocharge evaluate` itself
//! ([`evaluate`]). The Gymnasium classes (`aerocharge.Env`,
//! `aerocharge.VectorEnv`) are Python, in `aerocharge/__init__.py`, over
//! these.
//!
//! Every error reaches Python as an exception with the message the CLI
//! prints (the field and its allowed range for a scenario, the expected
//! shape for an action): `ValueError` for bad input, `RuntimeError` for a
//! step after the episode's end. Nothing here panics on what Python hands
//! it.

use std::path::Path;

use aerocharge_core::kernel::{Kernel, KernelScratch};
use aerocharge_core::ops::KernelError;
use aerocharge_core::residual::Pilot as CorePilot;
use aerocharge_core::{Env, EpisodeMetrics, ObservationMode, Scenario, SlotInfo, OBS_MAX};
use aerocharge_train::evaluate::{self as eval, Evaluation};
use aerocharge_train::export::KernelPolicy;
use aerocharge_train::policy::{baseline, Policy as BaselinePolicy, BASELINES};
use aerocharge_train::scenario_file;
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1,
    PyReadwriteArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// `ValueError` with `msg`.
fn value_error(msg: impl ToString) -> PyErr {
    PyValueError::new_err(msg.to_string())
}

/// A scenario from TOML text (`None`: docs/model.md's defaults), validated
/// as `aerocharge` validates a file; `source` names it in errors.
fn parse_scenario(toml: Option<&str>, source: &str) -> PyResult<Scenario> {
    match toml {
        None => Ok(Scenario::default()),
        Some(text) => scenario_file::parse(text, Path::new(source)).map_err(value_error),
    }
}

/// The observation's bounds for `scenario`, entry by entry
/// (docs/model.md "MDP"): positions normalised by the area, in `[0, 1]`;
/// `ego` and `operator` offsets `(x_i - x) / w` in `[-1, 1]`; backlogs over
/// `Q_max`, delivered shares and the fraction of the episode left in
/// `[0, 1]`; the `operator` vehicle's velocity (one step per slot reads 1)
/// in `[-2, 2]`, room for the controller's overshoot.
fn observation_bounds(s: &Scenario) -> (Vec<f32>, Vec<f32>) {
    let (n, len) = (s.n_sensors, s.observation_len());
    let mut lo = vec![0.0f32; len];
    let mut hi = vec![1.0f32; len];
    let (base, stride) = match s.observation {
        ObservationMode::Paper | ObservationMode::Extended => return (lo, hi),
        ObservationMode::Ego => (3, 3),
        ObservationMode::Operator => {
            lo[3..5].fill(-1.0);
            lo[5..7].fill(-2.0);
            hi[5..7].fill(2.0);
            (7, 4)
        }
    };
    for k in 0..n {
        lo[base + stride * k] = -1.0;
        lo[base + 1 + stride * k] = -1.0;
    }
    (lo, hi)
}

/// The mode's name as the scenario file spells it.
fn mode_name(m: ObservationMode) -> &'static str {
    match m {
        ObservationMode::Paper => "paper",
        ObservationMode::Extended => "extended",
        ObservationMode::Ego => "ego",
        ObservationMode::Operator => "operator",
    }
}

/// A JSON value as the Python object `json.loads` would give.
fn to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value as J;
    Ok(match v {
        J::Null => py.None().into_bound(py),
        J::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        J::Number(x) => match (x.as_u64(), x.as_i64()) {
            (Some(u), _) => u.into_pyobject(py)?.into_any(),
            (_, Some(i)) => i.into_pyobject(py)?.into_any(),
            _ => x.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        J::String(s) => s.into_pyobject(py)?.into_any(),
        J::Array(xs) => {
            let l = PyList::empty(py);
            for x in xs {
                l.append(to_py(py, x)?)?;
            }
            l.into_any()
        }
        J::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// An episode's measures under the names of `aerocharge evaluate --out`;
/// without `bound` the upper bound's two keys are left out (not computed).
fn metrics_dict<'py>(
    py: Python<'py>,
    m: &EpisodeMetrics,
    bound: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let mut v = serde_json::to_value(m).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    if !bound {
        if let Some(o) = v.as_object_mut() {
            o.remove("data_bound_bits");
            o.remove("bound_fraction");
        }
    }
    to_py(py, &v)
}

/// The slot's measures for Gymnasium's `info` (keys interned: built once).
fn slot_dict<'py>(py: Python<'py>, s: &SlotInfo, n: usize) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item(intern!(py, "slot"), s.t)?;
    d.set_item(intern!(py, "data_bits"), s.data_total_bits)?;
    d.set_item(intern!(py, "data_bits_per_bls"), s.data_bits[..n].to_vec())?;
    d.set_item(intern!(py, "fair_data_bits"), s.fair_data_bits)?;
    d.set_item(intern!(py, "jain"), s.jain)?;
    d.set_item(
        intern!(py, "energy_j"),
        s.energy_propulsion_j + s.energy_charging_j,
    )?;
    d.set_item(intern!(py, "energy_propulsion_j"), s.energy_propulsion_j)?;
    d.set_item(intern!(py, "energy_charging_j"), s.energy_charging_j)?;
    d.set_item(intern!(py, "lost_bits"), s.lost_bits)?;
    d.set_item(intern!(py, "p_u_w"), s.p_u_w)?;
    d.set_item(
        intern!(py, "position_m"),
        (s.position_m[0], s.position_m[1]),
    )?;
    d.set_item(intern!(py, "border_hit"), s.border_hit)?;
    Ok(d)
}

/// An action from anything NumPy can read as three numbers: a float32
/// array is read in place, anything else through `float()` of each entry.
fn action_of(a: &Bound<'_, PyAny>) -> PyResult<[f32; 3]> {
    if let Ok(arr) = a.cast::<PyArray1<f32>>() {
        if arr.len() != 3 {
            return Err(value_error(format!(
                "action: expected shape (3,), got ({},)",
                arr.len()
            )));
        }
        // element reads: no borrow of the whole array to register
        let get = |i: usize| arr.get_owned([i]).unwrap_or(f32::NAN);
        return finite([get(0), get(1), get(2)]);
    }
    let seq: Vec<f64> = a.extract().map_err(|_| {
        value_error("action: expected 3 numbers (a float array of shape (3,))".to_string())
    })?;
    if seq.len() != 3 {
        return Err(value_error(format!(
            "action: expected shape (3,), got ({},)",
            seq.len()
        )));
    }
    finite([seq[0] as f32, seq[1] as f32, seq[2] as f32])
}

/// Refuses a NaN or infinite action component by index.
fn finite(u: [f32; 3]) -> PyResult<[f32; 3]> {
    match u.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(value_error(format!(
            "action[{i}] = {}: allowed a finite number (values outside [-1, 1] are clamped)",
            u[i]
        ))),
        None => Ok(u),
    }
}

/// What [`Core::step`] returns: observation, reward, truncated, info.
type Stepped1<'py> = (Bound<'py, PyArray1<f32>>, f32, bool, Bound<'py, PyDict>);

/// One environment: `reset` and `step` as Gymnasium calls them, the
/// episode seed chosen by the Python side.
#[pyclass(module = "aerocharge._core")]
pub struct Core {
    env: Env,
    obs: [f32; OBS_MAX],
    /// Score the upper bound at each episode's end (milliseconds each).
    bound: bool,
    /// Fill each step's info with the slot's measures (off: an empty dict
    /// but at the episode's end: half a step's cost from Python).
    slot_info: bool,
}

impl Core {
    fn observation<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let n = self
            .env
            .observe(&mut self.obs)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(PyArray1::from_slice(py, &self.obs[..n]))
    }
}

#[pymethods]
impl Core {
    /// `Core(toml=None, source="<scenario>", bound=False, slot_info=True)`:
    /// the scenario as TOML text; `bound` scores the upper bound of the
    /// collectable data at each episode's end, as `evaluate` does (a few
    /// milliseconds); `slot_info` fills every step's info with the slot's
    /// measures (off: an empty dict but at the episode's end).
    #[new]
    #[pyo3(signature = (toml=None, source="<scenario>", bound=false, slot_info=true))]
    fn new(toml: Option<&str>, source: &str, bound: bool, slot_info: bool) -> PyResult<Self> {
        let s = parse_scenario(toml, source)?;
        Ok(Core {
            env: Env::new(s).map_err(value_error)?,
            obs: [0.0; OBS_MAX],
            bound,
            slot_info,
        })
    }

    /// The effective scenario as TOML (every default and the drawn BLS
    /// positions spelled out), as `aerocharge scenario` prints it.
    fn scenario_toml(&self) -> PyResult<String> {
        let s = scenario_file::with_drawn_sensors(self.env.scenario()).map_err(value_error)?;
        Ok(scenario_file::to_toml(&s))
    }

    /// `(low, high)` of the observation, entry by entry.
    fn observation_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        observation_bounds(self.env.scenario())
    }

    /// `paper`, `extended`, `ego` or `operator`.
    #[getter]
    fn observation_mode(&self) -> &'static str {
        mode_name(self.env.scenario().observation)
    }

    /// Slots per episode `T`.
    #[getter]
    fn slots(&self) -> u32 {
        self.env.scenario().slots
    }

    /// Number of BLSs `N`.
    #[getter]
    fn n_sensors(&self) -> usize {
        self.env.scenario().n_sensors
    }

    /// BLS positions, m, this episode.
    fn sensors(&self) -> Vec<(f32, f32)> {
        self.env.sensors().iter().map(|s| (s[0], s[1])).collect()
    }

    /// UAV position, m.
    fn position(&self) -> (f32, f32) {
        let [x, y] = self.env.position();
        (x, y)
    }

    /// Starts the episode of `seed` and returns its first observation.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.env.reset(seed);
        self.observation(py)
    }

    /// One slot: `(observation, reward, truncated, info)`; after slot `T`
    /// `truncated` is true and `info["episode"]` holds the episode's
    /// measures (the upper bound of the collectable data included, as
    /// `evaluate` scores it).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Stepped1<'py>> {
        let u = action_of(action)?;
        let out = self.env.step(u).map_err(|e| match e {
            aerocharge_core::EnvError::EpisodeOver => PyRuntimeError::new_err(
                "step after the episode's last slot: call reset() first".to_string(),
            ),
            e => value_error(e),
        })?;
        let info = if self.slot_info {
            slot_dict(py, self.env.last_slot(), self.env.scenario().n_sensors)?
        } else {
            PyDict::new(py)
        };
        if out.done {
            if self.bound {
                self.env.score_bound();
            }
            info.set_item("episode", metrics_dict(py, self.env.metrics(), self.bound)?)?;
        }
        Ok((self.observation(py)?, out.reward, out.done, info))
    }

    /// The episode's measures so far (after the last slot: with the bound).
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let scored = self.bound && self.env.is_done();
        metrics_dict(py, self.env.metrics(), scored)
    }
}

/// `num_envs` environments stepped in one call, with Gymnasium's
/// next-step autoreset: an env whose episode ended at the last call is reset
/// by this one (its action ignored, reward 0, neither flag set).
#[pyclass(module = "aerocharge._core")]
pub struct VectorCore {
    envs: Vec<Env>,
    /// The next episode seed of each env, and the stride between its seeds.
    next_seed: Vec<u64>,
    stride: u64,
    /// Envs that ended their episode at the last step.
    ended: Vec<bool>,
    threads: usize,
    bound: bool,
    /// Each env's outcome of the last step (kept: no allocation per step).
    scratch: Vec<Stepped>,
}

impl VectorCore {
    fn observe_all(envs: &[Env], mut obs: numpy::ndarray::ArrayViewMut2<'_, f32>) -> PyResult<()> {
        let mut buf = [0.0f32; OBS_MAX];
        for (i, e) in envs.iter().enumerate() {
            let n = e
                .observe(&mut buf)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            for (o, b) in obs.row_mut(i).iter_mut().zip(&buf[..n]) {
                *o = *b;
            }
        }
        Ok(())
    }

    fn check_rows(what: &str, got: &[usize], want: &[usize]) -> PyResult<()> {
        if got != want {
            return Err(value_error(format!(
                "{what}: expected shape {want:?}, got {got:?}"
            )));
        }
        Ok(())
    }
}

/// What one env's step left for the caller.
#[derive(Clone, Copy, Default)]
struct Stepped {
    reward: f32,
    done: bool,
    reset: bool,
    error: bool,
}

/// Steps (or resets) one env, its observation written straight into its
/// row `obs` (exactly the observation's length).
fn step_one(
    env: &mut Env,
    ended: &mut bool,
    next_seed: &mut u64,
    (stride, bound): (u64, bool),
    u: &[f32],
    obs: &mut [f32],
) -> Stepped {
    let mut r = Stepped::default();
    if *ended {
        env.reset(*next_seed);
        *next_seed = next_seed.wrapping_add(stride);
        *ended = false;
        r.reset = true;
    } else {
        // finite: checked for the whole batch before any env moved
        match env.step([u[0], u[1], u[2]]) {
            Ok(out) => {
                r.reward = out.reward;
                r.done = out.done;
                if out.done {
                    if bound {
                        env.score_bound();
                    }
                    *ended = true;
                }
            }
            Err(_) => r.error = true,
        }
    }
    if env.observe(obs).is_err() {
        r.error = true;
    }
    r
}

/// One measure over the envs of a vector, as Gymnasium's `_add_info` types
/// it: int64 for the counts, float64 for the rest.
enum Column {
    Ints(Vec<i64>),
    Floats(Vec<f64>),
}

/// A C-contiguous array's elements, or a `ValueError` naming it.
fn contiguous<'a>(what: &str, s: Result<&'a [f32], numpy::AsSliceError>) -> PyResult<&'a [f32]> {
    s.map_err(|_| value_error(format!("{what}: expected a C-contiguous float32 array")))
}

#[pymethods]
impl VectorCore {
    /// `VectorCore(num_envs, toml=None, source="<scenario>", threads=1,
    /// bound=False)`.
    #[new]
    #[pyo3(signature = (num_envs, toml=None, source="<scenario>", threads=1, bound=false))]
    fn new(
        num_envs: usize,
        toml: Option<&str>,
        source: &str,
        threads: usize,
        bound: bool,
    ) -> PyResult<Self> {
        if !(1..=65_536).contains(&num_envs) {
            return Err(value_error(format!(
                "num_envs = {num_envs}: allowed 1..=65536"
            )));
        }
        if !(1..=256).contains(&threads) {
            return Err(value_error(format!("threads = {threads}: allowed 1..=256")));
        }
        let s = parse_scenario(toml, source)?;
        let env = Env::new(s).map_err(value_error)?;
        Ok(VectorCore {
            envs: vec![env; num_envs],
            next_seed: (0..num_envs as u64).collect(),
            stride: num_envs as u64,
            ended: vec![false; num_envs],
            threads,
            bound,
            scratch: Vec::with_capacity(num_envs),
        })
    }

    /// Resets every env, env `i` to the episode of `seed + i` (its later
    /// episodes: `seed + i + k num_envs`), into `obs` of shape
    /// `(num_envs, obs_len)`.
    fn reset(&mut self, seed: u64, mut obs: PyReadwriteArray2<'_, f32>) -> PyResult<()> {
        let k = self.envs.len();
        let len = self.envs[0].scenario().observation_len();
        Self::check_rows("obs", obs.shape(), &[k, len])?;
        for (i, e) in self.envs.iter_mut().enumerate() {
            let s = seed.wrapping_add(i as u64);
            e.reset(s);
            self.next_seed[i] = s.wrapping_add(self.stride);
            self.ended[i] = false;
        }
        Self::observe_all(&self.envs, obs.as_array_mut())
    }

    /// Steps every env with its row of `actions` `(num_envs, 3)`, writing
    /// `obs`, `rewards`, `truncated` and `autoreset` (the envs this call
    /// reset) in place. A NaN or infinite action is refused before any env
    /// moves. Returns the envs whose episode ended, for their `info`.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f32>,
        mut obs: PyReadwriteArray2<'_, f32>,
        mut rewards: PyReadwriteArray1<'_, f32>,
        mut truncated: PyReadwriteArray1<'_, bool>,
        mut autoreset: PyReadwriteArray1<'_, bool>,
    ) -> PyResult<Vec<usize>> {
        let k = self.envs.len();
        let len = self.envs[0].scenario().observation_len();
        Self::check_rows("actions", actions.shape(), &[k, 3])?;
        Self::check_rows("obs", obs.shape(), &[k, len])?;
        Self::check_rows("rewards", rewards.shape(), &[k])?;
        Self::check_rows("truncated", truncated.shape(), &[k])?;
        Self::check_rows("autoreset", autoreset.shape(), &[k])?;
        let u = contiguous("actions", actions.as_slice())?;
        // refuse before anything moves: the batch stays consistent
        for (i, row) in u.chunks_exact(3).enumerate() {
            if self.ended[i] {
                continue;
            }
            if let Some(j) = row.iter().position(|x| !x.is_finite()) {
                return Err(value_error(format!(
                    "actions[{i}, {j}] = {}: allowed a finite number (values outside [-1, 1] are clamped)",
                    row[j]
                )));
            }
        }
        let o = obs
            .as_slice_mut()
            .map_err(|_| value_error("obs: expected a C-contiguous float32 array"))?;
        let mut out = std::mem::take(&mut self.scratch);
        out.resize(k, Stepped::default());
        let stride = (self.stride, self.bound);
        let work = |envs: &mut [Env],
                    ended: &mut [bool],
                    seeds: &mut [u64],
                    u: &[f32],
                    o: &mut [f32],
                    res: &mut [Stepped]| {
            for (i, ((e, d), (sd, r))) in envs
                .iter_mut()
                .zip(ended.iter_mut())
                .zip(seeds.iter_mut().zip(res.iter_mut()))
                .enumerate()
            {
                *r = step_one(
                    e,
                    d,
                    sd,
                    stride,
                    &u[3 * i..3 * i + 3],
                    &mut o[len * i..len * (i + 1)],
                );
            }
        };
        if self.threads <= 1 || k < 2 * self.threads {
            work(
                &mut self.envs,
                &mut self.ended,
                &mut self.next_seed,
                u,
                o,
                &mut out,
            );
        } else {
            let chunk = k.div_ceil(self.threads);
            let envs = &mut self.envs;
            let ended = &mut self.ended;
            let seeds = &mut self.next_seed;
            let res = &mut out;
            py.detach(|| {
                rayon::scope(|s| {
                    let parts = envs
                        .chunks_mut(chunk)
                        .zip(ended.chunks_mut(chunk))
                        .zip(seeds.chunks_mut(chunk).zip(res.chunks_mut(chunk)))
                        .zip(u.chunks(3 * chunk).zip(o.chunks_mut(len * chunk)));
                    for (((e, d), (sd, r)), (uu, oo)) in parts {
                        s.spawn(move |_| work(e, d, sd, uu, oo, r));
                    }
                })
            });
        }
        let mut rw = rewards.as_array_mut();
        let mut tr = truncated.as_array_mut();
        let mut ar = autoreset.as_array_mut();
        let mut done = Vec::new();
        let mut refused = None;
        for (i, r) in out.iter().enumerate() {
            if r.error && refused.is_none() {
                refused = Some(i);
            }
            rw[i] = r.reward;
            tr[i] = r.done;
            ar[i] = r.reset;
            if r.done {
                done.push(i);
            }
        }
        self.scratch = out;
        if let Some(i) = refused {
            return Err(PyRuntimeError::new_err(format!(
                "env {i}: the step was refused"
            )));
        }
        Ok(done)
    }

    /// The measures of the envs in `ended` as Gymnasium's vector `infos`
    /// entry: `(episode, mask)`, where `episode` maps each measure's name to
    /// an array over all envs (float64, or int64 for the counts, 0 where
    /// the env did not end) beside its `_name` mask, and `mask` marks the
    /// envs in `ended`. What `VectorEnv._add_info` builds from each env's
    /// `metrics(i)`, in one call: the values come from Rust, not from one
    /// Python dict per env.
    fn episode_infos<'py>(
        &self,
        py: Python<'py>,
        ended: Vec<usize>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyArray1<bool>>)> {
        let k = self.envs.len();
        let mut mask = vec![false; k];
        // (name, values over all envs), in the metrics' serde order
        let mut cols: Vec<(String, Column)> = Vec::new();
        for &i in &ended {
            let e = self
                .envs
                .get(i)
                .ok_or_else(|| value_error(format!("env {i}: allowed 0..{k}")))?;
            mask[i] = true;
            let mut v = serde_json::to_value(e.metrics())
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            let o = v
                .as_object_mut()
                .ok_or_else(|| PyRuntimeError::new_err("episode metrics are not a map"))?;
            if !(self.bound && e.is_done()) {
                o.remove("data_bound_bits");
                o.remove("bound_fraction");
            }
            for (at, (key, x)) in o.iter().enumerate() {
                // every env's map has the same keys in the same order: look
                // at the same place first
                let found = match cols.get(at) {
                    Some(c) if c.0 == *key => Some(at),
                    _ => cols.iter().position(|c| c.0 == *key),
                };
                let c = match found {
                    Some(c) => &mut cols[c].1,
                    None => {
                        let col = if x.is_u64() || x.is_i64() {
                            Column::Ints(vec![0; k])
                        } else {
                            Column::Floats(vec![0.0; k])
                        };
                        cols.push((key.clone(), col));
                        &mut cols.last_mut().expect("just pushed").1
                    }
                };
                match c {
                    Column::Ints(v) => v[i] = x.as_i64().unwrap_or(0),
                    // serde_json writes a NaN as null: keep it NaN
                    Column::Floats(v) => v[i] = x.as_f64().unwrap_or(f64::NAN),
                }
            }
        }
        let d = PyDict::new(py);
        let m = PyArray1::from_slice(py, &mask);
        for (key, col) in cols {
            match col {
                Column::Ints(v) => d.set_item(&key, PyArray1::from_vec(py, v))?,
                Column::Floats(v) => d.set_item(&key, PyArray1::from_vec(py, v))?,
            }
            d.set_item(format!("_{key}"), PyArray1::from_slice(py, &mask))?;
        }
        Ok((d, m))
    }

    /// The last slot's measures of env `i` (`info` of a single env).
    fn slot_info<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        let e = self
            .envs
            .get(i)
            .ok_or_else(|| value_error(format!("env {i}: allowed 0..{}", self.envs.len())))?;
        slot_dict(py, e.last_slot(), e.scenario().n_sensors)
    }

    /// The episode's measures of env `i`.
    fn metrics<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyAny>> {
        let e = self
            .envs
            .get(i)
            .ok_or_else(|| value_error(format!("env {i}: allowed 0..{}", self.envs.len())))?;
        metrics_dict(py, e.metrics(), self.bound && e.is_done())
    }
}

self_cell::self_cell!(
    /// The blob and the kernel decoded over it, decoded and checked once
    /// (the kernel borrows the bytes it reads).
    struct OwnedKernel {
        owner: Vec<u8>,
        #[covariant]
        dependent: Kernel,
    }
);

/// The policy kernel (`aerocharge_core::kernel`, the code a flight
/// controller runs) on a float or int8 weight blob.
#[pyclass(module = "aerocharge._core")]
pub struct Policy {
    /// Decoded and checked (magic, sizes, checksum) when the `Policy` is made.
    net: OwnedKernel,
    /// The kernel's working memory, kept between calls.
    scratch: Box<KernelScratch>,
}

impl Policy {
    /// The kernel over the blob, checked against `scenario` (for `evaluate`
    /// and `check`).
    fn kernel(&self, scenario: &Scenario) -> PyResult<KernelPolicy<'_>> {
        KernelPolicy::new(self.net.borrow_owner(), scenario).map_err(value_error)
    }

    /// The kernel's action for one observation: the decoded kernel and its
    /// scratch, nothing decoded or allocated per call. The kernel refuses
    /// a wrong length or a non-finite value. For a residual blob the input
    /// ends with the planner's action `b` and the action is
    /// `clip(b + rho u, -1, 1)` (with the planner's power under a learned
    /// dwell, whose dwell only a `Pilot` can set), as
    /// `aerocharge_core::residual::flown` flies it.
    fn act_row(&mut self, obs: &[f32]) -> Result<[f32; 3], KernelError> {
        let Policy { net, scratch, .. } = self;
        let k = net.borrow_dependent();
        let u = k.act(obs, scratch)?;
        let mode = k.header().action;
        Ok(match obs.len().checked_sub(3).map(|at| &obs[at..]) {
            Some(&[b0, b1, b2]) => {
                aerocharge_core::residual::flown(mode, [b0, b1, b2], u).unwrap_or(u)
            }
            _ => u,
        })
    }
}

#[pymethods]
impl Policy {
    /// `Policy(blob, source="<blob>")`: checks the blob (magic, sizes,
    /// checksum) before anything runs.
    #[new]
    #[pyo3(signature = (blob, source="<blob>"))]
    fn new(blob: Vec<u8>, source: &str) -> PyResult<Self> {
        let net = OwnedKernel::try_new(blob, |b| Kernel::from_bytes(b))
            .map_err(|e| value_error(format!("{source}: {e}")))?;
        let h = net.borrow_dependent().header();
        let n = usize::from(h.obs_dim).checked_sub(h.action.extra_inputs());
        if n.and_then(|n| h.observation.sensors(n)).is_none() {
            return Err(value_error(format!(
                "{source}: the blob's {} values fit no {} observation",
                h.obs_dim,
                mode_name(h.observation)
            )));
        }
        Ok(Policy {
            net,
            scratch: Box::default(),
        })
    }

    /// Refuses a scenario whose observation the blob was not trained for.
    #[pyo3(signature = (toml=None, source="<scenario>"))]
    fn check(&self, toml: Option<&str>, source: &str) -> PyResult<()> {
        let s = parse_scenario(toml, source)?;
        self.kernel(&s).map(|_| ())
    }

    /// A residual blob's `rho` (it corrects the planner's action), else
    /// None.
    #[getter]
    fn rho(&self) -> Option<f32> {
        self.net.borrow_dependent().header().action.rho()
    }

    /// True for a residual whose third output sets the planner's dwell
    /// (`ActionMode::ResidualDwell`).
    #[getter]
    fn dwell(&self) -> bool {
        matches!(
            self.net.borrow_dependent().header().action,
            aerocharge_core::weights::ActionMode::ResidualDwell { .. }
        )
    }

    /// Input length the blob reads (the observation, plus the planner's
    /// 3-value action for a residual).
    #[getter]
    fn obs_dim(&self) -> usize {
        usize::from(self.net.borrow_dependent().header().obs_dim)
    }

    /// `paper`, `extended`, `ego` or `operator`.
    #[getter]
    fn observation_mode(&self) -> &'static str {
        mode_name(self.net.borrow_dependent().header().observation)
    }

    /// True for an int8 blob.
    #[getter]
    fn quantized(&self) -> bool {
        self.net.borrow_dependent().is_q8()
    }

    /// The action `tanh(mean)` of one observation `(obs_dim,)` -> `(3,)`.
    fn act_one<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let o = obs.as_array();
        let u = match o.as_slice() {
            Some(v) => self.act_row(v),
            None => self.act_row(&o.to_vec()),
        }
        .map_err(value_error)?;
        Ok(PyArray1::from_slice(py, &u))
    }

    /// The actions of a batch `(B, obs_dim)` -> `(B, 3)`, written into one
    /// preallocated array.
    fn act_batch<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let o = obs.as_array();
        let mut out = vec![0.0f32; 3 * o.nrows()];
        let mut row = vec![0.0f32; o.ncols()];
        for (i, r) in o.outer_iter().enumerate() {
            let u = match r.as_slice() {
                Some(v) => self.act_row(v),
                None => {
                    for (d, x) in row.iter_mut().zip(r.iter()) {
                        *d = *x;
                    }
                    self.act_row(&row)
                }
            }
            .map_err(|e| value_error(format!("obs[{i}]: {e}")))?;
            out[3 * i..3 * i + 3].copy_from_slice(&u);
        }
        let a = numpy::ndarray::Array2::from_shape_vec((o.nrows(), 3), out).map_err(value_error)?;
        Ok(PyArray2::from_owned_array(py, a))
    }
}

self_cell::self_cell!(
    /// The blob and what flies it ([`aerocharge_core::residual::Pilot`]:
    /// the kernel, over the planner for a residual blob), decoded and
    /// checked once against the env's scenario.
    struct OwnedPilot {
        owner: Vec<u8>,
        #[covariant]
        dependent: CorePilot,
    }
);

/// A blob flown in one [`Core`] env step by step, as the CLI, the firmware
/// loop and the bridge fly it: for a residual blob the planner runs on the
/// env's state, once per slot.
#[pyclass(module = "aerocharge._core", name = "Pilot")]
pub struct PilotCore {
    pilot: OwnedPilot,
    /// The scenario the blob was checked against (the env's).
    scenario: Scenario,
    obs: Box<[f32; OBS_MAX + 3]>,
    scratch: Box<KernelScratch>,
    /// Slots the kernel refused (flown as the fallback).
    refused: u64,
    /// The env was reset since the pilot was made (its route is planned).
    ready: bool,
}

impl PilotCore {
    fn same_env(&self, core: &Core) -> PyResult<()> {
        if core.env.scenario() == &self.scenario {
            Ok(())
        } else {
            Err(value_error(
                "env: not the scenario this Pilot was made for (make one per env)",
            ))
        }
    }
}

#[pymethods]
impl PilotCore {
    /// `Pilot(blob, core, source)`: the blob checked against the env's
    /// scenario.
    #[new]
    #[pyo3(signature = (blob, core, source="<blob>"))]
    fn new(blob: Vec<u8>, core: PyRef<'_, Core>, source: &str) -> PyResult<Self> {
        let s = core.env.scenario().clone();
        let pilot = OwnedPilot::try_new(blob, |b| {
            let k = Kernel::from_bytes(b).map_err(|e| e.to_string())?;
            CorePilot::new(k, &s).map_err(|e| e.to_string())
        })
        .map_err(|e| value_error(format!("{source}: {e}")))?;
        Ok(PilotCore {
            pilot,
            scenario: s,
            obs: Box::new([0.0; OBS_MAX + 3]),
            scratch: Box::default(),
            refused: 0,
            ready: false,
        })
    }

    /// After the env's `reset`: a residual's planner plans its route.
    fn reset(&mut self, core: PyRef<'_, Core>) -> PyResult<()> {
        self.same_env(&core)?;
        self.pilot.with_dependent_mut(|_, p| p.reset(&core.env));
        self.ready = true;
        Ok(())
    }

    /// The action for the env's coming slot, `(3,)`.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        core: PyRef<'_, Core>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.same_env(&core)?;
        if !self.ready {
            return Err(PyRuntimeError::new_err(
                "act before reset: call pilot.reset() after env.reset()",
            ));
        }
        let PilotCore {
            pilot,
            obs,
            scratch,
            ..
        } = self;
        let d = pilot
            .with_dependent_mut(|_, p| p.decide(&core.env, &mut obs[..], |k, o| k.act(o, scratch)));
        self.refused += d.refused.is_some() as u64;
        Ok(PyArray1::from_slice(py, &d.action))
    }

    /// Slots whose kernel output was refused (the fallback flown).
    #[getter]
    fn refused(&self) -> u64 {
        self.refused
    }
}

/// A policy Python hands `evaluate`: a callable of the observation.
struct Callable<'py> {
    f: Bound<'py, PyAny>,
    obs: [f32; OBS_MAX],
    error: Option<PyErr>,
}

impl BaselinePolicy for Callable<'_> {
    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, env: &Env) -> [f32; 3] {
        if self.error.is_some() {
            return [f32::NAN; 3];
        }
        let r = env
            .observe(&mut self.obs)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
            .and_then(|n| {
                let py = self.f.py();
                let o = PyArray1::from_slice(py, &self.obs[..n]);
                let a = self.f.call1((o,))?;
                let np = py.import("numpy")?;
                let a = np.call_method1("asarray", (a, "float32"))?;
                action_of(&a.call_method1("reshape", (-1,))?)
            });
        match r {
            Ok(u) => u,
            Err(e) => {
                // a NaN action stops the episode; the error is raised after
                self.error = Some(e);
                [f32::NAN; 3]
            }
        }
    }
}

/// `evaluate(policy, episodes, toml, source, seed)`: what
/// `aerocharge evaluate --out` writes, as JSON text. `policy` is a baseline
/// name, a [`Policy`] or a callable of the observation.
#[pyfunction]
#[pyo3(signature = (policy, episodes=100, toml=None, source="<scenario>", seed=0, name=None))]
fn evaluate(
    policy: &Bound<'_, PyAny>,
    episodes: usize,
    toml: Option<&str>,
    source: &str,
    seed: u64,
    name: Option<String>,
) -> PyResult<String> {
    if !(1..=1_000_000).contains(&episodes) {
        return Err(value_error(format!(
            "episodes = {episodes}: allowed 1..=1000000"
        )));
    }
    let s = parse_scenario(toml, source)?;
    let run = |p: &mut dyn BaselinePolicy, name: &str| -> PyResult<Evaluation> {
        eval::evaluate(&s, name, p, episodes, seed, || {}).map_err(value_error)
    };
    let e = if let Ok(n) = policy.extract::<String>() {
        let Some(mut b) = baseline(&n) else {
            return Err(value_error(format!(
                "policy {n:?}: allowed a baseline ({}), an aerocharge.Policy or a callable",
                BASELINES.join(", ")
            )));
        };
        run(b.as_mut(), name.as_deref().unwrap_or(&n))?
    } else if let Ok(p) = policy.cast::<Policy>() {
        let p = p.borrow();
        let mut k = p.kernel(&s)?;
        run(&mut k, name.as_deref().unwrap_or("policy"))?
    } else if policy.is_callable() {
        let mut c = Callable {
            f: policy.clone(),
            obs: [0.0; OBS_MAX],
            error: None,
        };
        let r = run(&mut c, name.as_deref().unwrap_or("callable"));
        if let Some(e) = c.error {
            return Err(e);
        }
        r?
    } else {
        return Err(value_error(
            "policy: allowed a baseline name, an aerocharge.Policy or a callable",
        ));
    };
    serde_json::to_string(&e).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// `base` TOML with the keys of `overrides` TOML replacing its own, as TOML.
#[pyfunction]
#[pyo3(signature = (base, overrides, source="<scenario>"))]
fn merge_toml(base: &str, overrides: &str, source: &str) -> PyResult<String> {
    let parse = |text: &str, what: &str| {
        text.parse::<toml::Table>()
            .map_err(|e| value_error(format!("{what}: {}", e.message().trim())))
    };
    let mut t = parse(base, source)?;
    for (k, v) in parse(overrides, "overrides")? {
        t.insert(k, v);
    }
    Ok(t.to_string())
}

/// The baselines' names.
#[pyfunction]
fn baselines() -> Vec<&'static str> {
    BASELINES.to_vec()
}

/// The module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Core>()?;
    m.add_class::<VectorCore>()?;
    m.add_class::<Policy>()?;
    m.add_class::<PilotCore>()?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(baselines, m)?)?;
    m.add_function(wrap_pyfunction!(merge_toml, m)?)?;
    m.add("OBS_MAX", OBS_MAX)?;
    Ok(())
}
