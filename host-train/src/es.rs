//! `es`: evolution strategies on a residual correction of the planner
//! (OpenAI-ES: Salimans et al. 2017, "Evolution Strategies as a Scalable
//! Alternative to Reinforcement Learning"), scored directly on the
//! cumulative `f1` of whole episodes. The derivative-free counterpart of the
//! SAC and TD3 residual runs (`train --residual`), which learn through a
//! critic; `docs/learning.md`, "Residual on the planner".
//!
//! The correction ([`crate::residual`]) is a small MLP `od + 3 -> H -> 3`
//! (ReLU, then `tanh`: the kernel's deterministic head) whose output layer
//! starts at 0, so iteration 0 flies the planner exactly; under `dwell` its
//! third output sets the planner's dwell ([`ActionMode::ResidualDwell`]).
//! Iteration `i`:
//!
//! 1. draws `P / 2` noise vectors `eps_j ~ N(0, I)` and scores the `P`
//!    antithetic candidates `theta +- sigma eps_j` on the same `K` training
//!    episodes (seeds `TRAIN_SEED + K i ..`, apart from the evaluation seeds
//!    0..99 and the trainer's `EVAL_SEED..`: common random numbers), each
//!    flown through the kernel as `evaluate` flies the blob (a residual: its header says so);
//! 2. ranks the scores into `s in [-1/2, 1/2]` (centred ranks: invariant to
//!    the scale of `f1`) and estimates the ascent direction
//!    `g = 1 / (P sigma) sum_j (s_j+ - s_j-) eps_j`;
//! 3. moves `theta` by Adam (`beta = (0.9, 0.999)`, `eps = 1e-8`) along `g`;
//! 4. scores the new centre and the planner on the same `K` episodes (the
//!    paired gain `es.csv` logs).
//!
//! Every `validate_every` iterations the centre is also flown on
//! `validation_episodes` episodes of their own (seeds [`VALIDATION_SEED`]..,
//! apart from the training and the evaluation seeds) beside the planner:
//! the centre with the highest cumulative `f1` (plus `data_weight` times
//! the data) among those whose mean final Jain is at least the planner's,
//! that never touched the border there and, with a `data_weight`, that
//! collected at least the planner's data is kept as `policy-best.bin`
//! (model selection on the operator's constraints, never on the evaluation
//! seeds; it changes nothing of the run itself). The scores of step 1 are
//! the same fitness, less `border_cost` per border slot; under `win_scale
//! S > 0` a candidate's score is instead its soft share of the `K`
//! episodes won against the planner, `1/K sum_e tanh((F_e - F_e^pl) / S)`
//! (the planner flown once per iteration on the same episodes): an
//! objective nearer "better than the planner on most layouts" than the
//! mean is.
//!
//! The candidates are scored on all cores; the result does not depend on
//! their number. `DIR/` holds `config.toml`, `es.csv`, `validation.csv`,
//! `policy.bin` (the centre after the last iteration), `policy-best.bin`
//! (once a validated centre qualifies), `checkpoint.bin` (`--resume`) and
//! `tb/`, TensorBoard's event files ([`crate::tensorboard`]): `es.csv`'s
//! columns as `es/<column>` with the candidates' spread
//! (`es/candidate_std`) and the Adam step's length (`es/step_norm`), and
//! `validation.csv`'s as `validation/<column>`, at step = iteration.

use std::path::{Path, PathBuf};

use aerocharge_core::rng::{self, Rng};
use aerocharge_core::weights::{ActionMode, Head};
use aerocharge_core::{Env, Scenario, ScenarioError};
use serde::{Deserialize, Serialize};

use crate::evaluate::play_episode;
use crate::export::{actor_blob, ExportError, KernelPolicy};
use crate::nn::mlp::Mlp;
use crate::planner::Planner;
use crate::policy::Policy;
use crate::tensorboard::{self, EventWriter, TbError, TB_DIR};

/// First training episode seed: apart from 0..99 and `EVAL_SEED..`.
pub const TRAIN_SEED: u64 = 20_000_000;

/// First validation episode seed: apart from the training seeds (up to
/// `TRAIN_SEED + K * iterations`, below this for any run under 625 000
/// iterations of 16), the evaluation seeds and `EVAL_SEED..`.
pub const VALIDATION_SEED: u64 = 30_000_000;

/// The run's settings, with the defaults of docs/learning.md's runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EsConfig {
    /// Iterations. Default 400.
    pub iterations: usize,
    /// The correction's scale `rho`, in `(0, 2]`. Default 0.3.
    pub rho: f64,
    /// Hidden width `H`, 2..=256. Default 16.
    pub hidden: usize,
    /// Training episodes per candidate `K`, >= 1. Default 16.
    pub episodes: usize,
    /// Candidates per iteration `P`, even, >= 2. Default 32.
    pub population: usize,
    /// Perturbation scale `sigma`, > 0. Default 0.1.
    pub sigma: f64,
    /// Adam's step size, > 0. Default 0.03.
    pub lr: f64,
    /// Seed of the initial hidden layer and of the noise. Default 229.
    pub seed: u64,
    /// Validate the centre every this many iterations (0: never). Default
    /// 10.
    pub validate_every: usize,
    /// Validation episodes, >= 1. Default 50.
    pub validation_episodes: usize,
    /// Fair bits taken off an episode's score per border slot, >= 0: the
    /// fitness is `f1_cumulative - border_cost * border_slots`. Default 0
    /// (the score is the cumulative f1 alone).
    pub border_cost: f64,
    /// The correction's third output sets the planner's dwell instead of
    /// its power ([`ActionMode::ResidualDwell`]). Default false.
    pub dwell: bool,
    /// Weight of the total data in the fitness, >= 0: the fitness is
    /// `f1_cumulative + data_weight * total_data - border_cost *
    /// border_slots` (both bits), and above 0 a validated centre must also
    /// collect at least the planner's data to qualify. Default 0.
    pub data_weight: f64,
    /// Above 0, a candidate's score is a soft share of its episodes won
    /// against the planner: the mean over the iteration's episodes of
    /// `tanh((F_e - F_e^planner) / win_scale)`, `F_e` the episode's fitness
    /// above (bits). It weighs the episodes where the candidate is close to
    /// or behind the planner and saturates the large wins; a large scale
    /// ranks as the mean does. Validation is unchanged. Default 0 (the
    /// mean fitness).
    pub win_scale: f64,
}

impl Default for EsConfig {
    fn default() -> Self {
        EsConfig {
            iterations: 400,
            rho: 0.3,
            hidden: 16,
            episodes: 16,
            population: 32,
            sigma: 0.1,
            lr: 0.03,
            seed: 229,
            validate_every: 10,
            validation_episodes: 50,
            border_cost: 0.0,
            dwell: false,
            data_weight: 0.0,
            win_scale: 0.0,
        }
    }
}

impl EsConfig {
    /// How the run's blobs are flown: a residual of `rho`, with a learned
    /// dwell under `dwell`.
    pub fn action_mode(&self) -> ActionMode {
        let rho = self.rho as f32;
        match self.dwell {
            false => ActionMode::Residual { rho },
            true => ActionMode::ResidualDwell { rho },
        }
    }

    /// Checks every field; the error names it and its range.
    pub fn validate(&self) -> Result<(), EsError> {
        let bad =
            |field: &'static str, allowed: &'static str| Err(EsError::Config { field, allowed });
        if self.iterations == 0 {
            return bad("iterations", ">= 1");
        }
        if !(self.rho > 0.0 && self.rho <= 2.0) {
            return bad("rho", "(0, 2]");
        }
        if !(2..=aerocharge_core::weights::MAX_WIDTH).contains(&self.hidden) {
            return bad("hidden", "2..=256");
        }
        if self.episodes == 0 {
            return bad("episodes", ">= 1");
        }
        if self.population < 2 || self.population % 2 != 0 {
            return bad("population", "an even number >= 2");
        }
        if !(self.sigma > 0.0 && self.sigma.is_finite()) {
            return bad("sigma", "finite and > 0");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", "finite and > 0");
        }
        if self.validation_episodes == 0 {
            return bad("validation_episodes", ">= 1");
        }
        if !(self.border_cost >= 0.0 && self.border_cost.is_finite()) {
            return bad("border_cost", "finite and >= 0");
        }
        if !(self.data_weight >= 0.0 && self.data_weight.is_finite()) {
            return bad("data_weight", "finite and >= 0");
        }
        if !(self.win_scale >= 0.0 && self.win_scale.is_finite()) {
            return bad("win_scale", "finite and >= 0");
        }
        Ok(())
    }
}

/// What can go wrong in a run.
#[derive(Debug, thiserror::Error)]
pub enum EsError {
    /// A setting is out of range.
    #[error("es field `{field}`: allowed {allowed}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its allowed range.
        allowed: &'static str,
    },
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The correction does not fit the kernel.
    #[error(transparent)]
    Export(#[from] ExportError),
    /// A file could not be written or read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> EsError {
    EsError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// Checkpoint format version.
const ES_CHECKPOINT_VERSION: u32 = 4;

/// Everything a run needs to go on, bit for bit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EsState {
    version: u32,
    /// The settings.
    pub config: EsConfig,
    /// The scenario.
    pub scenario: Scenario,
    /// The network (its parameters: the centre `theta`).
    pub net: Mlp<f32>,
    /// Adam's first and second moments.
    m1: Vec<f32>,
    m2: Vec<f32>,
    /// Iterations done.
    pub iteration: usize,
    rng: Rng,
    /// `es.csv`'s rows.
    rows: Vec<String>,
    /// `validation.csv`'s rows.
    validation_rows: Vec<String>,
    /// The planner's mean cumulative f1 and final Jain on the validation
    /// episodes (computed at the first validation).
    planner_validation: Option<(f64, f64, f64)>,
    /// The best qualifying centre: its iteration count, validation rank
    /// (f1 plus `data_weight` times the data) and parameters.
    best: Option<(usize, f64, Vec<f32>)>,
}

/// The operator's measures of one policy on the validation episodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Validation {
    /// Mean cumulative f1.
    pub f1: f64,
    /// Mean final cumulative Jain.
    pub jain: f64,
    /// Border slots, all episodes together.
    pub border_slots: u64,
    /// Mean total data, bit.
    pub data: f64,
}

impl Validation {
    /// The fitness of these measures: mean cumulative f1, plus
    /// `data_weight` times the mean data, less `border_cost` per border
    /// slot and episode (`episodes` of them).
    pub fn fitness(&self, episodes: usize, border_cost: f64, data_weight: f64) -> f64 {
        self.f1 + data_weight * self.data - border_cost * self.border_slots as f64 / episodes as f64
    }
}

/// `validation.csv`'s header.
pub const VALIDATION_HEADER: &str =
    "iterations,f1_cumulative,final_jain,border_slots,planner_f1_cumulative,planner_final_jain,qualifies,best";

/// The measures of `p` on `seeds`.
pub fn validate(env: &mut Env, p: &mut dyn Policy, seeds: &[u64]) -> Validation {
    let (mut f1, mut jain, mut border, mut data) = (0.0, 0.0, 0, 0.0);
    for &s in seeds {
        let m = play_episode(env, p, s).expect("kernel and planner actions are finite");
        f1 += f64::from(m.f1_cumulative);
        jain += f64::from(m.final_jain);
        border += u64::from(m.border_slots);
        data += f64::from(m.total_data_bits);
    }
    let n = seeds.len() as f64;
    Validation {
        f1: f1 / n,
        jain: jain / n,
        border_slots: border,
        data: data / n,
    }
}

/// One iteration's log: the centre's and the planner's mean cumulative `f1`
/// on the iteration's episodes, and the candidates' range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationLog {
    /// 0-based.
    pub iteration: usize,
    /// The new centre's score.
    pub centre: f64,
    /// The planner's on the same episodes.
    pub planner: f64,
    /// The lowest and highest candidate scores (mean fitness, or the soft
    /// share won under [`EsConfig::win_scale`]).
    pub candidates: (f64, f64),
}

/// `es.csv`'s header.
pub const ES_HEADER: &str =
    "iteration,centre_f1_cumulative,planner_f1_cumulative,gain,candidate_min,candidate_max";

/// A run writing into its directory.
pub struct EsRun {
    /// The checkpointable state.
    pub st: EsState,
    dir: PathBuf,
    /// `tb/`: `es.csv`'s and `validation.csv`'s rows as TensorBoard scalars.
    tb: EventWriter,
}

fn tb_err(e: TbError) -> EsError {
    io_err(&e.path, e.message)
}

/// The run's event files from its state: the iterations the state holds
/// are kept (a run of an older build, with none, gets its rows so far).
fn open_events(dir: &Path, st: &EsState) -> Result<EventWriter, EsError> {
    let tb_dir = dir.join(TB_DIR);
    let backfill = tensorboard::event_files(&tb_dir)
        .map_err(tb_err)?
        .is_empty();
    let mut tb = EventWriter::resume(&tb_dir, st.iteration as i64).map_err(tb_err)?;
    if backfill {
        for r in &st.rows {
            es_event(&mut tb, r, &[])?;
        }
        for r in &st.validation_rows {
            validation_event(&mut tb, r)?;
        }
    }
    Ok(tb)
}

/// An `es.csv` row as scalars `es/<column>` at its iteration.
fn es_event(tb: &mut EventWriter, row: &str, extra: &[(&str, f64)]) -> Result<(), EsError> {
    let step = tensorboard::first_column(row).unwrap_or(0);
    tb.csv_row("es", step, ES_HEADER, row, "iteration", extra)
        .map_err(tb_err)
}

/// A `validation.csv` row as scalars `validation/<column>` at the 0-based
/// iteration after which it ran.
fn validation_event(tb: &mut EventWriter, row: &str) -> Result<(), EsError> {
    let done = tensorboard::first_column(row).unwrap_or(1);
    tb.csv_row("validation", done - 1, VALIDATION_HEADER, row, "", &[])
        .map_err(tb_err)
}

/// Standard normal by Box-Muller (two uniforms per draw).
fn normal(r: &mut Rng) -> f32 {
    let u1 = rng::uniform(r).max(1e-12);
    let u2 = rng::uniform(r);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f32::consts::PI * u2).cos()
}

/// [`Validation::fitness`] of `p` over `seeds` (no upper bound scored).
pub fn score(
    env: &mut Env,
    p: &mut dyn Policy,
    seeds: &[u64],
    border_cost: f64,
    data_weight: f64,
) -> f64 {
    validate(env, p, seeds).fitness(seeds.len(), border_cost, data_weight)
}

/// The fitness of `p` on each of `seeds` ([`Validation::fitness`] of one
/// episode).
pub fn episode_scores(
    env: &mut Env,
    p: &mut dyn Policy,
    seeds: &[u64],
    border_cost: f64,
    data_weight: f64,
) -> Vec<f64> {
    seeds
        .iter()
        .map(|&s| score(env, p, &[s], border_cost, data_weight))
        .collect()
}

/// The measures of `p` on each of `seeds` alone, in order.
fn validate_each(env: &mut Env, p: &mut dyn Policy, seeds: &[u64]) -> Vec<Validation> {
    seeds.iter().map(|&s| validate(env, p, &[s])).collect()
}

/// The mean of per-episode measures: [`validate`] on their seeds, to the
/// bit (the same sums in the same order, over the same count).
fn mean_of(each: &[Validation]) -> Validation {
    let (mut f1, mut jain, mut border, mut data) = (0.0, 0.0, 0, 0.0);
    for v in each {
        f1 += v.f1;
        jain += v.jain;
        border += v.border_slots;
        data += v.data;
    }
    let n = each.len() as f64;
    Validation {
        f1: f1 / n,
        jain: jain / n,
        border_slots: border,
        data: data / n,
    }
}

/// The soft share of episodes won of [`EsConfig::win_scale`]: the mean of
/// `tanh((mine_e - theirs_e) / scale)`.
pub fn soft_wins(mine: &[f64], theirs: &[f64], scale: f64) -> f64 {
    assert_eq!(mine.len(), theirs.len(), "one score per episode each");
    let sum: f64 = mine
        .iter()
        .zip(theirs)
        .map(|(a, b)| ((a - b) / scale).tanh())
        .sum();
    sum / mine.len().max(1) as f64
}

/// How a candidate is scored: its mean fitness, or its soft share of
/// episodes won against the planner's per-episode fitness.
#[derive(Clone, Copy)]
enum Scoring<'a> {
    Mean,
    Wins { planner: &'a [f64], scale: f64 },
}

/// The correction with parameters `params` as a kernel blob.
fn blob(
    sc: &Scenario,
    net: &Mlp<f32>,
    params: &[f32],
    mode: ActionMode,
) -> Result<Vec<u8>, ExportError> {
    let mut m = net.clone();
    m.params.copy_from_slice(params);
    actor_blob(&m, sc.observation, Head::Deterministic, mode)
}

/// The correction with parameters `params`, flown through the kernel on
/// `seeds`.
fn score_params(
    sc: &Scenario,
    net: &Mlp<f32>,
    params: &[f32],
    mode: ActionMode,
    seeds: &[u64],
    (border_cost, data_weight): (f64, f64),
    scoring: Scoring,
) -> Result<f64, EsError> {
    let b = blob(sc, net, params, mode)?;
    let mut p = KernelPolicy::new(&b, sc)?;
    let mut env = Env::new(sc.clone())?;
    Ok(match scoring {
        Scoring::Mean => score(&mut env, &mut p, seeds, border_cost, data_weight),
        Scoring::Wins { planner, scale } => {
            let mine = episode_scores(&mut env, &mut p, seeds, border_cost, data_weight);
            soft_wins(&mine, planner, scale)
        }
    })
}

/// The ascent direction's estimate, before its `1 / (P sigma)`:
/// `sum_j (s_2j - s_2j+1) eps_j`, where `scores[2j]` and `scores[2j + 1]`
/// are those of `theta + sigma eps_j` and `theta - sigma eps_j` and `s` are
/// their centred ranks in `[-1/2, 1/2]` (ties keep their order).
pub fn estimate(scores: &[f64], eps: &[Vec<f32>]) -> Vec<f32> {
    assert_eq!(scores.len(), 2 * eps.len(), "two scores per noise vector");
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let mut rank = vec![0.0f32; scores.len()];
    for (pos, &i) in order.iter().enumerate() {
        rank[i] = pos as f32 / (scores.len() - 1) as f32 - 0.5;
    }
    let mut g = vec![0.0f32; eps.first().map_or(0, Vec::len)];
    for (j, e) in eps.iter().enumerate() {
        let w = rank[2 * j] - rank[2 * j + 1];
        for (gi, ei) in g.iter_mut().zip(e) {
            *gi += w * ei;
        }
    }
    g
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EsError> {
    crate::atomic::write(path, bytes).map_err(|(p, e)| io_err(&p, e))
}

impl EsRun {
    /// A fresh run in `dir` (created; its files are replaced).
    pub fn new(config: EsConfig, scenario: Scenario, dir: &Path) -> Result<EsRun, EsError> {
        config.validate()?;
        scenario.validate()?;
        Env::new(scenario.clone())?;
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let mut r = rng::seeded(config.seed);
        // the observation and what the action mode appends (the planner's
        // action)
        let od = scenario.observation_len() + config.action_mode().extra_inputs();
        let mut net = Mlp::<f32>::new(&[od, config.hidden, 3], &[false], 0.0, &mut r);
        // the output layer (weights, then biases) starts at 0: the planner
        let out_start = (od + 1) * config.hidden;
        for p in &mut net.params[out_start..] {
            *p = 0.0;
        }
        let n = net.params.len();
        let toml = format!(
            "[es]\n{}\n[scenario]\n{}",
            toml::to_string(&config).map_err(|e| io_err(dir, e))?,
            crate::scenario_file::to_toml(&scenario)
        );
        std::fs::write(dir.join("config.toml"), toml)
            .map_err(|e| io_err(&dir.join("config.toml"), e))?;
        let run = EsRun {
            st: EsState {
                version: ES_CHECKPOINT_VERSION,
                config,
                scenario,
                net,
                m1: vec![0.0; n],
                m2: vec![0.0; n],
                iteration: 0,
                rng: r,
                rows: Vec::new(),
                validation_rows: Vec::new(),
                planner_validation: None,
                best: None,
            },
            dir: dir.to_owned(),
            tb: EventWriter::resume(&dir.join(TB_DIR), 0).map_err(tb_err)?,
        };
        run.write_csv()?;
        Ok(run)
    }

    /// Continues the run in `dir` from its checkpoint; `iterations`, if
    /// given, replaces the planned total.
    pub fn resume(dir: &Path, iterations: Option<usize>) -> Result<EsRun, EsError> {
        let path = dir.join("checkpoint.bin");
        let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
        let (version, _) =
            postcard::take_from_bytes::<u32>(&bytes).map_err(|e| io_err(&path, e))?;
        if version != ES_CHECKPOINT_VERSION {
            return Err(io_err(
                &path,
                format!("version {version}, expected {ES_CHECKPOINT_VERSION}"),
            ));
        }
        let mut st: EsState = postcard::from_bytes(&bytes).map_err(|e| io_err(&path, e))?;
        st.config.iterations = iterations.unwrap_or(st.config.iterations);
        st.config.validate()?;
        let tb = open_events(dir, &st)?;
        let run = EsRun {
            st,
            dir: dir.to_owned(),
            tb,
        };
        run.write_csv()?;
        Ok(run)
    }

    /// True once every planned iteration is done.
    pub fn finished(&self) -> bool {
        self.st.iteration >= self.st.config.iterations
    }

    /// The centre as a weight blob (a residual blob: its header records
    /// the mode and `rho`).
    pub fn policy_blob(&self) -> Result<Vec<u8>, EsError> {
        Ok(blob(
            &self.st.scenario,
            &self.st.net,
            &self.st.net.params,
            self.st.config.action_mode(),
        )?)
    }

    /// The best validated centre as a weight blob, once one qualified:
    /// its iteration count and the blob.
    pub fn best_blob(&self) -> Result<Option<(usize, Vec<u8>)>, EsError> {
        let mode = self.st.config.action_mode();
        match &self.st.best {
            None => Ok(None),
            Some((it, _, params)) => Ok(Some((
                *it,
                blob(&self.st.scenario, &self.st.net, params, mode)?,
            ))),
        }
    }

    fn write_csv(&self) -> Result<(), EsError> {
        for (name, header, rows) in [
            ("es.csv", ES_HEADER, &self.st.rows),
            (
                "validation.csv",
                VALIDATION_HEADER,
                &self.st.validation_rows,
            ),
        ] {
            let mut text = String::from(header);
            text.push('\n');
            for r in rows {
                text += r;
                text.push('\n');
            }
            write_atomic(&self.dir.join(name), text.as_bytes())?;
        }
        Ok(())
    }

    /// Validates the centre (after `done` iterations) and keeps it as the
    /// best if it qualifies and beats the best so far.
    fn validate_centre(&mut self, done: usize) -> Result<(), EsError> {
        let cfg = &self.st.config;
        let sc = self.st.scenario.clone();
        let seeds: Vec<u64> = (0..cfg.validation_episodes as u64)
            .map(|j| VALIDATION_SEED + j)
            .collect();
        let mut env = Env::new(sc.clone())?;
        let (pf1, pjain, pdata) = match self.st.planner_validation {
            Some(p) => p,
            None => {
                let v = validate(&mut env, &mut Planner::default(), &seeds);
                (v.f1, v.jain, v.data)
            }
        };
        self.st.planner_validation = Some((pf1, pjain, pdata));
        let b = self.policy_blob()?;
        let v = validate(&mut env, &mut KernelPolicy::new(&b, &sc)?, &seeds);
        let w = cfg.data_weight;
        let qualifies = v.jain >= pjain && v.border_slots == 0 && (w == 0.0 || v.data >= pdata);
        // ranked by f1 plus the data's weight (f1 alone by default)
        let rank = v.f1 + w * v.data;
        let better = self.st.best.as_ref().is_none_or(|(_, r, _)| rank > *r);
        if qualifies && better {
            self.st.best = Some((done, rank, self.st.net.params.clone()));
        }
        self.st.validation_rows.push(format!(
            "{done},{},{},{},{pf1},{pjain},{},{}",
            v.f1,
            v.jain,
            v.border_slots,
            u8::from(qualifies),
            u8::from(qualifies && better)
        ));
        Ok(())
    }

    /// One iteration (see the module docs), then `es.csv`, `policy.bin` and
    /// `checkpoint.bin`.
    pub fn iteration(&mut self) -> Result<IterationLog, EsError> {
        let cfg = self.st.config.clone();
        let sc = self.st.scenario.clone();
        let it = self.st.iteration;
        let (mode, sigma, lr) = (cfg.action_mode(), cfg.sigma as f32, cfg.lr as f32);
        let cost = (cfg.border_cost, cfg.data_weight);
        let k = cfg.episodes as u64;
        let pairs = cfg.population / 2;
        let n = self.st.net.params.len();
        let seeds: Vec<u64> = (0..k).map(|j| TRAIN_SEED + k * it as u64 + j).collect();
        let eps: Vec<Vec<f32>> = (0..pairs)
            .map(|_| (0..n).map(|_| normal(&mut self.st.rng)).collect())
            .collect();
        let theta = self.st.net.params.clone();
        // the planner, flown once: its per-episode fitness for win_scale,
        // and its mean for the log
        let planner_each = {
            let mut env = Env::new(sc.clone())?;
            validate_each(&mut env, &mut Planner::default(), &seeds)
        };
        let planner_episodes: Vec<f64> = planner_each
            .iter()
            .map(|v| v.fitness(1, cost.0, cost.1))
            .collect();
        let scoring = match cfg.win_scale > 0.0 {
            false => Scoring::Mean,
            true => Scoring::Wins {
                planner: &planner_episodes,
                scale: cfg.win_scale,
            },
        };
        let cands: Vec<Vec<f32>> = eps
            .iter()
            .flat_map(|e| {
                let plus = theta.iter().zip(e).map(|(t, e)| t + sigma * e).collect();
                let minus = theta.iter().zip(e).map(|(t, e)| t - sigma * e).collect();
                [plus, minus]
            })
            .collect();
        // the candidates, split over the cores
        let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
        let chunk = cands.len().div_ceil(threads);
        let mut scores = vec![0.0f64; cands.len()];
        let net = &self.st.net;
        let results: Vec<Result<(), EsError>> = std::thread::scope(|s| {
            let handles: Vec<_> = cands
                .chunks(chunk)
                .zip(scores.chunks_mut(chunk))
                .map(|(cs, ss)| {
                    let (sc, seeds) = (&sc, &seeds);
                    s.spawn(move || {
                        for (c, out) in cs.iter().zip(ss.iter_mut()) {
                            *out = score_params(sc, net, c, mode, seeds, cost, scoring)?;
                        }
                        Ok(())
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a scoring thread does not panic"))
                .collect()
        });
        results.into_iter().collect::<Result<(), EsError>>()?;
        let g = estimate(&scores, &eps);
        // Adam, descending -g (ascending the score)
        let scale = 1.0 / (2.0 * pairs as f32 * sigma);
        let t = (it + 1) as i32;
        let (b1, b2) = (0.9f32, 0.999f32);
        let st = &mut self.st;
        let mut step2 = 0.0f64;
        for i in 0..n {
            let gi = -g[i] * scale;
            st.m1[i] = b1 * st.m1[i] + (1.0 - b1) * gi;
            st.m2[i] = b2 * st.m2[i] + (1.0 - b2) * gi * gi;
            let mh = st.m1[i] / (1.0 - b1.powi(t));
            let vh = st.m2[i] / (1.0 - b2.powi(t));
            let d = lr * mh / (vh.sqrt() + 1e-8);
            step2 += f64::from(d) * f64::from(d);
            st.net.params[i] -= d;
        }
        // the log keeps the mean fitness, whatever the candidates' scoring
        let centre = score_params(
            &sc,
            &st.net,
            &st.net.params,
            mode,
            &seeds,
            cost,
            Scoring::Mean,
        )?;
        let planner = mean_of(&planner_each).fitness(seeds.len(), cost.0, cost.1);
        let lo = scores.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        st.rows.push(format!(
            "{it},{centre},{planner},{},{lo},{hi}",
            centre / planner - 1.0
        ));
        // beside the row: the candidates' spread (their scores' standard
        // deviation) and the length of the Adam step taken
        let mean = scores.iter().sum::<f64>() / scores.len() as f64;
        let var = scores.iter().map(|x| (x - mean).powi(2)).sum::<f64>()
            / (scores.len().max(2) - 1) as f64;
        es_event(
            &mut self.tb,
            st.rows.last().expect("just pushed"),
            &[("candidate_std", var.sqrt()), ("step_norm", step2.sqrt())],
        )?;
        st.iteration += 1;
        let every = st.config.validate_every;
        if every > 0 && st.iteration % every == 0 {
            let done = st.iteration;
            self.validate_centre(done)?;
            if let Some(r) = self.st.validation_rows.last() {
                validation_event(&mut self.tb, r)?;
            }
            if let Some((_, b)) = self.best_blob()? {
                write_atomic(&self.dir.join("policy-best.bin"), &b)?;
            }
        }
        self.write_csv()?;
        write_atomic(&self.dir.join("policy.bin"), &self.policy_blob()?)?;
        let bytes = postcard::to_allocvec(&self.st).map_err(|e| io_err(&self.dir, e))?;
        write_atomic(&self.dir.join("checkpoint.bin"), &bytes)?;
        Ok(IterationLog {
            iteration: it,
            centre,
            planner,
            candidates: (lo, hi),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> (EsConfig, Scenario) {
        let cfg = EsConfig {
            iterations: 3,
            hidden: 4,
            episodes: 2,
            population: 4,
            ..EsConfig::default()
        };
        let sc = Scenario {
            slots: 30,
            n_sensors: 5,
            observation: aerocharge_core::ObservationMode::Operator,
            ..Scenario::default()
        };
        (cfg, sc)
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("aerocharge-es-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn validation_keeps_the_best_qualifying_centre_and_changes_nothing_else() {
        let (mut cfg, sc) = tiny();
        cfg.iterations = 4;
        cfg.validation_episodes = 3;
        let (with, without) = (tmp("val"), tmp("noval"));
        cfg.validate_every = 1;
        let mut a = EsRun::new(cfg.clone(), sc.clone(), &with).unwrap();
        cfg.validate_every = 0;
        let mut b = EsRun::new(cfg.clone(), sc.clone(), &without).unwrap();
        while !a.finished() {
            a.iteration().unwrap();
            b.iteration().unwrap();
        }
        // the run itself is the same with or without validation
        assert_eq!(a.st.net, b.st.net);
        for f in ["es.csv", "policy.bin"] {
            assert_eq!(
                std::fs::read(with.join(f)).unwrap(),
                std::fs::read(without.join(f)).unwrap()
            );
        }
        // one validation row per iteration, recomputed here by hand
        let text = std::fs::read_to_string(with.join("validation.csv")).unwrap();
        let rows: Vec<Vec<f64>> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        assert_eq!(rows.len(), 4);
        let seeds: Vec<u64> = (0..3).map(|j| VALIDATION_SEED + j).collect();
        let mut env = Env::new(sc.clone()).unwrap();
        let p = validate(&mut env, &mut Planner::default(), &seeds);
        let mut best: Option<(usize, f64)> = None;
        for r in &rows {
            assert_eq!((r[4], r[5]), (p.f1, p.jain), "the planner's, every row");
            let qualifies = r[2] >= p.jain && r[3] == 0.0;
            assert_eq!(r[6], f64::from(u8::from(qualifies)));
            if qualifies && best.is_none_or(|(_, f1)| r[1] > f1) {
                best = Some((r[0] as usize, r[1]));
            }
        }
        match (best, a.best_blob().unwrap()) {
            (None, None) => assert!(!with.join("policy-best.bin").exists()),
            (Some((it, f1)), Some((got, blob))) => {
                assert_eq!(it, got);
                assert_eq!(std::fs::read(with.join("policy-best.bin")).unwrap(), blob);
                // the kept blob scores its row's f1 on the validation seeds
                let v = validate(
                    &mut env,
                    &mut KernelPolicy::new(&blob, &sc).unwrap(),
                    &seeds,
                );
                assert_eq!(v.f1, f1);
            }
            (want, got) => panic!("best {want:?}, kept {:?}", got.map(|g| g.0)),
        }
        assert!(!without.join("policy-best.bin").exists());
        // the field's range is named
        let e = EsConfig {
            validation_episodes: 0,
            ..EsConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "es field `validation_episodes`: allowed >= 1"
        );
    }

    #[test]
    fn the_border_cost_comes_off_the_score_per_border_slot() {
        // a policy flying into the east border every slot
        struct East;
        impl Policy for East {
            fn reset(&mut self, _: &Env, _: u64) {}
            fn act(&mut self, _: &Env) -> [f32; 3] {
                [1.0, 0.0, 1.0]
            }
        }
        let (_, sc) = tiny();
        let mut env = Env::new(sc).unwrap();
        let seeds = [3u64, 4];
        let plain = score(&mut env, &mut East, &seeds, 0.0, 0.0);
        let costly = score(&mut env, &mut East, &seeds, 250.0, 0.0);
        let border: f64 = seeds
            .iter()
            .map(|&s| f64::from(play_episode(&mut env, &mut East, s).unwrap().border_slots))
            .sum::<f64>()
            / 2.0;
        assert!(border > 10.0, "{border}");
        assert!((plain - costly - 250.0 * border).abs() < 1e-6);
        // the data's weight adds the mean data, bit for bit
        let data: f64 = seeds
            .iter()
            .map(|&s| {
                f64::from(
                    play_episode(&mut env, &mut East, s)
                        .unwrap()
                        .total_data_bits,
                )
            })
            .sum::<f64>()
            / 2.0;
        assert!(data > 0.0);
        let weighted = score(&mut env, &mut East, &seeds, 250.0, 1.5);
        assert!((weighted - costly - 1.5 * data).abs() < 1e-6);
        let v = Validation {
            f1: 10.0,
            jain: 0.5,
            border_slots: 4,
            data: 100.0,
        };
        // 10 + 2 x 100 - 3 x 4 / 2
        assert_eq!(v.fitness(2, 3.0, 2.0), 204.0);
    }

    #[test]
    fn the_start_flies_the_planner_exactly() {
        // output layer 0: the correction is tanh(0) = 0 everywhere
        let (cfg, sc) = tiny();
        let seeds = [7u64, 8, 9];
        let mut env = Env::new(sc.clone()).unwrap();
        let planner = score(&mut env, &mut Planner::default(), &seeds, 0.0, 1.0);
        for dwell in [false, true] {
            let cfg = EsConfig {
                dwell,
                ..cfg.clone()
            };
            let run = EsRun::new(cfg.clone(), sc.clone(), &tmp("start")).unwrap();
            let (net, mode) = (&run.st.net, cfg.action_mode());
            let es = score_params(
                &sc,
                net,
                &net.params,
                mode,
                &seeds,
                (0.0, 1.0),
                Scoring::Mean,
            )
            .unwrap();
            assert_eq!(es, planner, "{mode:?}");
        }
    }

    #[test]
    fn an_iteration_moves_the_centre_and_resume_is_bit_identical() {
        let (cfg, sc) = tiny();
        let (full, part) = (tmp("full"), tmp("part"));
        let mut a = EsRun::new(cfg.clone(), sc.clone(), &full).unwrap();
        let start = a.st.net.params.clone();
        while !a.finished() {
            a.iteration().unwrap();
        }
        // Adam's first step moves every parameter with a nonzero estimate
        // by about lr; the output layer leaves 0
        assert_ne!(a.st.net.params, start);
        let od = sc.observation_len() + 3;
        assert!(a.st.net.params[(od + 1) * cfg.hidden..]
            .iter()
            .any(|&p| p != 0.0));
        let mut b = EsRun::new(cfg.clone(), sc.clone(), &part).unwrap();
        b.iteration().unwrap();
        drop(b);
        let mut b = EsRun::resume(&part, None).unwrap();
        assert_eq!(b.st.iteration, 1);
        while !b.finished() {
            b.iteration().unwrap();
        }
        assert_eq!(a.st, b.st);
        for f in ["es.csv", "validation.csv", "policy.bin", "checkpoint.bin"] {
            assert_eq!(
                std::fs::read(full.join(f)).unwrap(),
                std::fs::read(part.join(f)).unwrap(),
                "{f}"
            );
        }
        let csv = std::fs::read_to_string(full.join("es.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1 + cfg.iterations);
        // the blob says it is a residual of the run's rho, and flies as one
        let blob = std::fs::read(full.join("policy.bin")).unwrap();
        let k = KernelPolicy::new(&blob, &sc).unwrap();
        assert_eq!(k.rho(), Some(0.3));
        // a run with a learned dwell writes its mode in the header
        let dwell = EsConfig {
            dwell: true,
            iterations: 1,
            ..cfg
        };
        assert_eq!(dwell.action_mode(), ActionMode::ResidualDwell { rho: 0.3 });
        let mut d = EsRun::new(dwell, sc.clone(), &tmp("dwell")).unwrap();
        d.iteration().unwrap();
        let blob = d.policy_blob().unwrap();
        let h = aerocharge_core::weights::Blob::read(&blob)
            .unwrap()
            .0
            .header;
        assert_eq!(h.action, ActionMode::ResidualDwell { rho: 0.3 });
        assert_eq!(h.version, 3);
    }

    #[test]
    fn soft_wins_by_hand() {
        // one win by 2 scales and one tie: (tanh 2 + 0) / 2
        let w = soft_wins(&[12.0, 5.0], &[10.0, 5.0], 1.0);
        assert!((w - 0.482_013_790_037_908).abs() < 1e-12, "{w}");
        // a win and a loss of the same size cancel
        assert_eq!(soft_wins(&[3.0, 1.0], &[1.0, 3.0], 2.0), 0.0);
        // saturated: the share won less the share lost
        let w = soft_wins(&[1e6, 1e6, -1e6], &[0.0; 3], 1.0);
        assert!((w - 1.0 / 3.0).abs() < 1e-12, "{w}");
    }

    #[test]
    fn win_scale_ranks_as_the_mean_when_large_and_acts_when_small() {
        let (cfg, sc) = tiny();
        let sc = Scenario {
            motion: aerocharge_core::MotionMode::Copter,
            ..sc
        };
        let run = |win_scale: f64, name: &str| {
            let c = EsConfig {
                dwell: true,
                win_scale,
                ..cfg.clone()
            };
            let mut r = EsRun::new(c, sc.clone(), &tmp(name)).unwrap();
            let logs: Vec<IterationLog> = (0..3).map(|_| r.iteration().unwrap()).collect();
            (r.st.net.params.clone(), logs)
        };
        let (mean, mean_logs) = run(0.0, "wins-off");
        let (large, large_logs) = run(1e12, "wins-large");
        let (small, _) = run(1.0, "wins-small");
        assert_eq!(
            mean, large,
            "a scale of 1e12 bit orders candidates as the mean does"
        );
        // the centre's and the planner's columns keep the mean fitness under
        // either scoring (the candidates' range is in the scoring's units)
        let columns =
            |l: &[IterationLog]| l.iter().map(|l| (l.centre, l.planner)).collect::<Vec<_>>();
        assert_eq!(columns(&mean_logs), columns(&large_logs));
        assert!(large_logs.iter().all(|l| l.candidates.1.abs() < 1e-6));
        assert_ne!(
            mean, small,
            "a scale of 1 bit counts wins and ranks otherwise"
        );
        assert!(EsConfig {
            win_scale: -1.0,
            ..cfg.clone()
        }
        .validate()
        .is_err());
        assert!(EsConfig {
            win_scale: f64::NAN,
            ..cfg
        }
        .validate()
        .is_err());
    }

    #[test]
    fn the_estimate_climbs_a_known_score() {
        // on a smooth score with a known maximum, -sum (x - 1)^2 from x = 0,
        // the estimate points up the slope in every component
        let mut r = rng::seeded(3);
        let (n, pairs, sigma) = (8, 50, 0.1f32);
        let f = |x: &[f32]| -> f64 { -x.iter().map(|v| f64::from(v - 1.0).powi(2)).sum::<f64>() };
        let eps: Vec<Vec<f32>> = (0..pairs)
            .map(|_| (0..n).map(|_| normal(&mut r)).collect())
            .collect();
        let scores: Vec<f64> = eps
            .iter()
            .flat_map(|e| {
                let p: Vec<f32> = e.iter().map(|e| sigma * e).collect();
                let m: Vec<f32> = e.iter().map(|e| -sigma * e).collect();
                [f(&p), f(&m)]
            })
            .collect();
        let g = estimate(&scores, &eps);
        assert!(g.iter().all(|&x| x > 0.0), "{g:?}");
        // one pair by hand: the better of the two gets rank +1/2, the
        // other -1/2, so the estimate is +-eps
        let e = vec![vec![1.0f32, -2.0]];
        assert_eq!(estimate(&[3.0, 1.0], &e), vec![1.0, -2.0]);
        assert_eq!(estimate(&[1.0, 3.0], &e), vec![-1.0, 2.0]);
    }

    #[test]
    fn settings_are_refused_by_name() {
        let (cfg, sc) = tiny();
        for (c, field) in [
            (
                EsConfig {
                    data_weight: -0.5,
                    ..cfg.clone()
                },
                "data_weight",
            ),
            (
                EsConfig {
                    border_cost: -1.0,
                    ..cfg.clone()
                },
                "border_cost",
            ),
            (
                EsConfig {
                    border_cost: f64::INFINITY,
                    ..cfg.clone()
                },
                "border_cost",
            ),
            (
                EsConfig {
                    rho: 0.0,
                    ..cfg.clone()
                },
                "rho",
            ),
            (
                EsConfig {
                    rho: f64::NAN,
                    ..cfg.clone()
                },
                "rho",
            ),
            (
                EsConfig {
                    population: 5,
                    ..cfg.clone()
                },
                "population",
            ),
            (
                EsConfig {
                    hidden: 1,
                    ..cfg.clone()
                },
                "hidden",
            ),
            (
                EsConfig {
                    episodes: 0,
                    ..cfg.clone()
                },
                "episodes",
            ),
            (
                EsConfig {
                    sigma: -1.0,
                    ..cfg.clone()
                },
                "sigma",
            ),
            (
                EsConfig {
                    lr: f64::INFINITY,
                    ..cfg.clone()
                },
                "lr",
            ),
            (
                EsConfig {
                    iterations: 0,
                    ..cfg.clone()
                },
                "iterations",
            ),
        ] {
            let e = EsRun::new(c, sc.clone(), &tmp("bad"))
                .err()
                .unwrap()
                .to_string();
            assert!(e.contains(&format!("`{field}`")), "{e}");
        }
        let e = EsRun::resume(&tmp("none"), None).err().unwrap().to_string();
        assert!(e.contains("checkpoint.bin"), "{e}");
    }
}
