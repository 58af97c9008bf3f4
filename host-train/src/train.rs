//! The training loop shared by the off-policy algorithms, and its run
//! directory.
//!
//! `DIR/` after `aerocharge train ... --out DIR`:
//!
//! | file | what |
//! |---|---|
//! | `config.toml` | the effective training config and scenario |
//! | `metrics.csv` | one row per episode (see [`METRICS_HEADER`]) |
//! | `eval.csv` | deterministic evaluation through the kernel every `eval_every` episodes |
//! | `checkpoint.bin` | everything needed to continue (networks, optimisers, replay, RNG, CSV rows), written atomically |
//! | `policy.bin` | the actor in the kernel's weight format, as last trained |
//! | `policy-best.bin` | the actor of the evaluation with the highest mean `f1` so far |
//! | `best.json` | which evaluation that was: episode, steps, `f1` mean and CI, `f1/f2` |
//!
//! Episode `k` of a run with seed `s` resets the environment with seed
//! `s * 1_000_003 + k`; evaluations use the fixed seeds `EVAL_SEED..`, the
//! same for every evaluation and every run, so curves compare. The end of an
//! episode is a time limit, not a terminal state: transitions are stored
//! with `done = 0` and the critics bootstrap through it.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use aerocharge_core::rng::{self, Rng};
use aerocharge_core::{Env, Metric, Scenario, OBS_MAX};
use serde::{Deserialize, Serialize};

use crate::algo::common::ConfigError;
use crate::algo::ppo::{Ppo, PpoConfig, Rollout};
use crate::algo::sac::{Sac, SacConfig};
use crate::algo::td3::{Td3, Td3Config};
use crate::algo::tqc::{Tqc, TqcConfig};
use crate::algo::{Algo, AlgoConfig, Learner, LearnerState};
use crate::csv_row::{display, fixed3};
use crate::evaluate::{evaluate, Evaluation};
use crate::export::{actor_blob, KernelPolicy};
use crate::replay::{Batch, PrioritizedReplay, ReplayBuffer};

/// First seed of the evaluation episodes.
pub const EVAL_SEED: u64 = 1_000_000_000;

/// Header of `metrics.csv`. Every column but `wall_s` is identical between
/// two runs with the same seed on the same machine.
pub const METRICS_HEADER: &str =
    "episode,steps,return,f1,f2,f1_over_f2,final_jain,lost_bits,alpha,critic_loss,r_bar,entropy,saturated,wall_s";

/// `|u|` above which a motion component counts as saturated in
/// `metrics.csv`'s `saturated` column (the fraction of the episode's
/// `u_1`, `u_2` beyond it; 0.95 is a 19 m step).
pub const SATURATED: f32 = 0.95;

/// Header of `eval.csv`.
pub const EVAL_HEADER: &str =
    "episode,steps,return_mean,f1_mean,f1_ci95,f2_mean,f1_over_f2_mean,final_jain_mean,\
f1_per_slot_mean,f1_cumulative_mean,total_data_mean,worst_share_mean,unserved_bls_mean,border_slots_mean";

/// One row of `metrics.csv` (its columns: [`METRICS_HEADER`]).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct MetricsRow {
    /// Episode index (0-based).
    pub episode: usize,
    /// Environment steps after it.
    pub steps: u64,
    /// Undiscounted return (unscaled).
    #[serde(rename = "return", serialize_with = "display")]
    pub episode_return: f32,
    /// `f1`, bit.
    #[serde(serialize_with = "display")]
    pub f1: f32,
    /// `f2`, J.
    #[serde(serialize_with = "display")]
    pub f2: f32,
    /// `f1 / f2`, bit/J.
    #[serde(serialize_with = "display")]
    pub f1_over_f2: f32,
    /// Cumulative Jain's index at the end.
    #[serde(serialize_with = "display")]
    pub final_jain: f32,
    /// Data lost to overflow, bit.
    #[serde(serialize_with = "display")]
    pub lost_bits: f32,
    /// SAC/TQC temperature (NaN where there is none).
    #[serde(serialize_with = "display")]
    pub alpha: f64,
    /// Mean critic loss over the episode's updates (0 without updates).
    #[serde(serialize_with = "display")]
    pub critic_loss: f64,
    /// VRC's `r_bar` (0 without VRC).
    #[serde(serialize_with = "display")]
    pub r_bar: f64,
    /// Mean `-log pi` of the updates' actions (NaN without updates).
    #[serde(serialize_with = "display")]
    pub entropy: f64,
    /// Fraction of `u_1`, `u_2` beyond [`SATURATED`].
    #[serde(serialize_with = "display")]
    pub saturated: f64,
    /// Wall seconds of the run so far.
    #[serde(serialize_with = "fixed3")]
    pub wall_s: f64,
}

/// One row of `eval.csv` (its columns: [`EVAL_HEADER`]).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct EvalRow {
    /// Episode index (0-based) after which it ran.
    pub episode: usize,
    /// Environment steps then.
    pub steps: u64,
    /// Mean return.
    #[serde(serialize_with = "display")]
    pub return_mean: f64,
    /// Mean `f1`, bit.
    #[serde(serialize_with = "display")]
    pub f1_mean: f64,
    /// 95 % CI half-width of that mean.
    #[serde(serialize_with = "display")]
    pub f1_ci95: f64,
    /// Mean `f2`, J.
    #[serde(serialize_with = "display")]
    pub f2_mean: f64,
    /// Mean `f1 / f2`, bit/J.
    #[serde(serialize_with = "display")]
    pub f1_over_f2_mean: f64,
    /// Mean final Jain's index.
    #[serde(serialize_with = "display")]
    pub final_jain_mean: f64,
    /// Mean `f1` on the per-slot reading of fairness, bit.
    #[serde(serialize_with = "display")]
    pub f1_per_slot_mean: f64,
    /// Mean `f1` on the cumulative reading, bit.
    #[serde(serialize_with = "display")]
    pub f1_cumulative_mean: f64,
    /// Mean total data collected, bit.
    #[serde(serialize_with = "display")]
    pub total_data_mean: f64,
    /// Mean worst-served BLS's share `min C_i / mean C`.
    #[serde(serialize_with = "display")]
    pub worst_share_mean: f64,
    /// Mean number of BLSs that delivered nothing.
    #[serde(serialize_with = "display")]
    pub unserved_bls_mean: f64,
    /// Mean number of border slots.
    #[serde(serialize_with = "display")]
    pub border_slots_mean: f64,
}

/// What acts during the first `learning_starts` steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Warmup {
    /// Uniform random actions (SAC's usual warm-up; the paper's Algorithm 1
    /// acts with the initial policy). Default.
    #[default]
    Uniform,
    /// The `tour` baseline, with each action replaced by a uniform one with
    /// probability `warmup_epsilon`: demonstrations in the replay buffer,
    /// learned from off-policy like any other transition.
    Tour,
}

/// Everything a training run is configured by.
///
/// In TOML (`config.toml`'s `[train]` table) the algorithm is the `algo`
/// key and its settings the table of that name (`[train.sac]`, ...); a
/// table of another algorithm is refused ([`load_train_config`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "TrainConfigFile", into = "TrainConfigFile")]
pub struct TrainConfig {
    /// Algorithm and its settings. Default SAC with PFAM and VRC on (with
    /// `per`: SAC-PPV).
    pub algo: AlgoConfig,
    /// Training episodes. Default 12000 (paper).
    pub episodes: usize,
    /// Run seed. Default 0.
    pub seed: u64,
    /// Prioritized replay. Default true.
    pub per: bool,
    /// PER's `alpha`. Default 0.6.
    pub per_alpha: f64,
    /// PER's `beta` at the start, annealed linearly to 1. Default 0.4.
    pub per_beta0: f64,
    /// PER's priority floor. Default 1e-6.
    pub per_eps: f64,
    /// Replay capacity. Default 1e6 (paper).
    pub buffer: usize,
    /// Minibatch. Default 256 (paper).
    pub batch: usize,
    /// Steps acted by the warm-up policy before learning starts. Default 5000.
    pub learning_starts: usize,
    /// The warm-up policy of the off-policy algorithms. Default `uniform`.
    pub warmup: Warmup,
    /// With `warmup = "tour"`, the probability of a uniform action instead
    /// of the tour's. Default 0.3.
    pub warmup_epsilon: f64,
    /// Evaluate every this many episodes. Default 50.
    pub eval_every: usize,
    /// Episodes per evaluation. Default 10.
    pub eval_episodes: usize,
    /// Checkpoint every this many episodes. Default 50.
    pub checkpoint_every: usize,
    /// Threads: 2 runs the two actor passes and the twin critics side by
    /// side (results are bit-identical to 1). Default 2.
    pub threads: usize,
    /// Factor on every reward before it is stored (replay or rollout).
    /// The environment's metrics are unscaled. Default 1 (the paper's reward).
    pub reward_scale: f64,
    /// Gradient updates per environment step once learning starts
    /// (off-policy algorithms). Default 1 (the paper's Algorithm 1).
    pub updates_per_step: usize,
    /// n-step returns (off-policy algorithms): a stored transition is
    /// `(s_t, a_t, sum_{k<n} gamma^k r_{t+k}, s_{t+n})` and the critics
    /// bootstrap with `gamma^n`; the last `n - 1` slots of an episode,
    /// which have no `s_{t+n}`, are not stored. The intermediate entropy
    /// terms are left out, as in n-step SAC implementations. Not with VRC
    /// (its centering is defined for one step) nor PPO (GAE). Default 1.
    pub n_step: usize,
}

/// [`TrainConfig`] as it is written: `algo` and one table per algorithm,
/// every key defaulted. Only the chosen algorithm's table is kept when read;
/// the others are written with their defaults (and left out of
/// `config.toml`), so a checkpoint's encoding has one fixed layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct TrainConfigFile {
    algo: Algo,
    episodes: usize,
    seed: u64,
    per: bool,
    per_alpha: f64,
    per_beta0: f64,
    per_eps: f64,
    buffer: usize,
    batch: usize,
    learning_starts: usize,
    warmup: Warmup,
    warmup_epsilon: f64,
    eval_every: usize,
    eval_episodes: usize,
    checkpoint_every: usize,
    threads: usize,
    reward_scale: f64,
    updates_per_step: usize,
    n_step: usize,
    sac: SacConfig,
    td3: Td3Config,
    tqc: TqcConfig,
    ppo: PpoConfig,
}

impl Default for TrainConfigFile {
    fn default() -> Self {
        TrainConfig::default().into()
    }
}

impl From<TrainConfigFile> for TrainConfig {
    fn from(f: TrainConfigFile) -> Self {
        let algo = match f.algo {
            Algo::Sac => AlgoConfig::Sac(f.sac),
            Algo::Td3 => AlgoConfig::Td3(f.td3),
            Algo::Tqc => AlgoConfig::Tqc(f.tqc),
            Algo::Ppo => AlgoConfig::Ppo(f.ppo),
        };
        TrainConfig {
            algo,
            episodes: f.episodes,
            seed: f.seed,
            per: f.per,
            per_alpha: f.per_alpha,
            per_beta0: f.per_beta0,
            per_eps: f.per_eps,
            buffer: f.buffer,
            batch: f.batch,
            learning_starts: f.learning_starts,
            warmup: f.warmup,
            warmup_epsilon: f.warmup_epsilon,
            eval_every: f.eval_every,
            eval_episodes: f.eval_episodes,
            checkpoint_every: f.checkpoint_every,
            threads: f.threads,
            reward_scale: f.reward_scale,
            updates_per_step: f.updates_per_step,
            n_step: f.n_step,
        }
    }
}

impl From<TrainConfig> for TrainConfigFile {
    fn from(c: TrainConfig) -> Self {
        let mut f = TrainConfigFile {
            algo: c.algo.algo(),
            episodes: c.episodes,
            seed: c.seed,
            per: c.per,
            per_alpha: c.per_alpha,
            per_beta0: c.per_beta0,
            per_eps: c.per_eps,
            buffer: c.buffer,
            batch: c.batch,
            learning_starts: c.learning_starts,
            warmup: c.warmup,
            warmup_epsilon: c.warmup_epsilon,
            eval_every: c.eval_every,
            eval_episodes: c.eval_episodes,
            checkpoint_every: c.checkpoint_every,
            threads: c.threads,
            reward_scale: c.reward_scale,
            updates_per_step: c.updates_per_step,
            n_step: c.n_step,
            sac: SacConfig::default(),
            td3: Td3Config::default(),
            tqc: TqcConfig::default(),
            ppo: PpoConfig::default(),
        };
        match c.algo {
            AlgoConfig::Sac(s) => f.sac = s,
            AlgoConfig::Td3(s) => f.td3 = s,
            AlgoConfig::Tqc(s) => f.tqc = s,
            AlgoConfig::Ppo(s) => f.ppo = s,
        }
        f
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            algo: AlgoConfig::Sac(SacConfig::default()),
            episodes: 12_000,
            seed: 0,
            per: true,
            per_alpha: 0.6,
            per_beta0: 0.4,
            per_eps: 1e-6,
            buffer: 1_000_000,
            batch: 256,
            learning_starts: 5_000,
            warmup: Warmup::Uniform,
            warmup_epsilon: 0.3,
            eval_every: 50,
            eval_episodes: 10,
            checkpoint_every: 50,
            threads: 2,
            reward_scale: 1.0,
            updates_per_step: 1,
            n_step: 1,
        }
    }
}

/// The algorithm names [`TrainConfig::preset`] takes.
pub const PRESETS: [&str; 5] = ["sac-ppv", "sac", "td3", "tqc", "ppo"];

impl TrainConfig {
    /// The paper's variants: `sac-ppv` (PFAM, PER, VRC), `sac` (none), and
    /// the baselines `td3`, `tqc`, `ppo` (without PER).
    pub fn preset(name: &str) -> Option<TrainConfig> {
        let algo = match name {
            "sac-ppv" => return Some(TrainConfig::default()),
            "sac" => AlgoConfig::Sac(SacConfig {
                pfam: false,
                vrc: false,
                ..SacConfig::default()
            }),
            "td3" => AlgoConfig::default_for(Algo::Td3),
            "tqc" => AlgoConfig::default_for(Algo::Tqc),
            "ppo" => AlgoConfig::default_for(Algo::Ppo),
            _ => return None,
        };
        Some(TrainConfig {
            algo,
            per: false,
            ..TrainConfig::default()
        })
    }

    /// The variant's name: `sac-ppv`, `sac`, `sac+pfam+per` and so on,
    /// `td3`, `tqc` (with `+per` where on).
    pub fn name(&self) -> String {
        let sac = match &self.algo {
            AlgoConfig::Td3(_) if self.per => return "td3+per".into(),
            AlgoConfig::Td3(_) => return "td3".into(),
            AlgoConfig::Tqc(_) => return "tqc".into(),
            AlgoConfig::Ppo(_) => return "ppo".into(),
            AlgoConfig::Sac(sac) => sac,
        };
        let on = [(sac.pfam, "pfam"), (self.per, "per"), (sac.vrc, "vrc")];
        if on.iter().all(|o| o.0) {
            return "sac-ppv".into();
        }
        let mut s = String::from("sac");
        for (flag, name) in on {
            if flag {
                s += "+";
                s += name;
            }
        }
        s
    }

    /// Fresh networks of the chosen algorithm for observations of `od`.
    pub fn fresh_learner(&self, od: usize, rng: &mut Rng) -> LearnerState {
        match &self.algo {
            AlgoConfig::Sac(c) => LearnerState::Sac(Sac::<f32>::new(c.clone(), od, 3, rng).st),
            AlgoConfig::Td3(c) => LearnerState::Td3(Td3::<f32>::new(c.clone(), od, 3, rng).st),
            AlgoConfig::Tqc(c) => LearnerState::Tqc(Tqc::<f32>::new(c.clone(), od, 3, rng).st),
            AlgoConfig::Ppo(c) => LearnerState::Ppo(Ppo::<f32>::new(c.clone(), od, 3, rng).st),
        }
    }

    /// The learner for `state` under this config; `None` when the state is
    /// another algorithm's.
    pub fn learner(&self, state: LearnerState, od: usize) -> Option<Learner> {
        // n-step targets bootstrap gamma^n ahead (`n_step`).
        let g = |gamma: f64| gamma.powi(self.n_step as i32);
        let algo = match &self.algo {
            AlgoConfig::Sac(c) => AlgoConfig::Sac(SacConfig {
                gamma: g(c.gamma),
                ..c.clone()
            }),
            AlgoConfig::Td3(c) => AlgoConfig::Td3(Td3Config {
                gamma: g(c.gamma),
                ..c.clone()
            }),
            AlgoConfig::Tqc(c) => AlgoConfig::Tqc(TqcConfig {
                gamma: g(c.gamma),
                ..c.clone()
            }),
            AlgoConfig::Ppo(c) => AlgoConfig::Ppo(c.clone()),
        };
        Learner::from_state(state, algo, od, self.threads > 1)
    }

    /// The discount of the chosen algorithm (per step).
    pub fn gamma(&self) -> f64 {
        self.algo.gamma()
    }

    /// Hidden widths of the chosen algorithm.
    pub fn hidden(&self) -> &[usize] {
        self.algo.hidden()
    }

    /// Sets the hidden widths of the chosen algorithm.
    pub fn set_hidden(&mut self, h: Vec<usize>) {
        self.algo.set_hidden(h)
    }

    /// Checks the values, the algorithm's own included; the error names the
    /// field and the range.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad =
            |field: &'static str, allowed: &'static str| Err(TrainError::Config { field, allowed });
        let algo = self.algo.algo();
        if algo == Algo::Tqc && self.per {
            return bad(
                "per",
                "false for tqc (its quantile loss has no single TD error)",
            );
        }
        self.algo
            .validate()
            .map_err(|ConfigError { field, allowed }| TrainError::Config { field, allowed })?;
        if self.episodes == 0 {
            return bad("episodes", ">= 1");
        }
        if self.batch == 0 || self.batch > self.buffer {
            return bad("batch", "1..=buffer");
        }
        if !(self.per_alpha >= 0.0 && self.per_alpha <= 1.0) {
            return bad("per_alpha", "[0, 1]");
        }
        if !(self.per_beta0 >= 0.0 && self.per_beta0 <= 1.0) {
            return bad("per_beta0", "[0, 1]");
        }
        if !(self.per_eps > 0.0 && self.per_eps.is_finite()) {
            return bad("per_eps", "finite and > 0");
        }
        if self.hidden().is_empty()
            || self
                .hidden()
                .iter()
                .any(|h| !(2..=aerocharge_core::weights::MAX_WIDTH).contains(h))
        {
            return bad("hidden", "1..=5 layers of 2..=256 units");
        }
        if self.hidden().len() + 1 > aerocharge_core::weights::MAX_LAYERS {
            return bad("hidden", "1..=5 layers of 2..=256 units");
        }
        if self.eval_every == 0 || self.checkpoint_every == 0 || self.eval_episodes == 0 {
            return bad("eval_every / checkpoint_every / eval_episodes", ">= 1");
        }
        if self.threads == 0 {
            return bad("threads", ">= 1");
        }
        if self.warmup == Warmup::Tour && algo == Algo::Ppo {
            return bad("warmup", "uniform with algo = ppo (on-policy: no warm-up)");
        }
        if !(self.warmup_epsilon >= 0.0 && self.warmup_epsilon <= 1.0) {
            return bad("warmup_epsilon", "[0, 1]");
        }
        if !(self.reward_scale > 0.0 && self.reward_scale.is_finite()) {
            return bad("reward_scale", "finite and > 0");
        }
        if !(1..=32).contains(&self.n_step) {
            return bad("n_step", "[1, 32]");
        }
        let vrc = self.algo.sac().is_some_and(|s| s.vrc);
        if self.n_step > 1 && (algo == Algo::Ppo || vrc) {
            return bad("n_step", "1 with algo = ppo or sac.vrc = true");
        }
        if !(1..=64).contains(&self.updates_per_step) {
            return bad("updates_per_step", "[1, 64]");
        }
        Ok(())
    }
}

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A config value out of range.
    #[error("train config field `{field}`: allowed {allowed}")]
    Config {
        /// Field.
        field: &'static str,
        /// Allowed values.
        allowed: &'static str,
    },
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] aerocharge_core::ScenarioError),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// File.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The checkpoint is unreadable or from another version.
    #[error("{path}: not a readable checkpoint ({message})")]
    Checkpoint {
        /// File.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Export or evaluation failed.
    #[error(transparent)]
    Export(#[from] crate::export::ExportError),
    /// The environment refused a step.
    #[error(transparent)]
    Eval(#[from] crate::evaluate::EvalError),
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// Replay of either kind.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Replay {
    /// Uniform.
    Uniform(ReplayBuffer),
    /// Prioritized.
    Prioritized(PrioritizedReplay),
}

impl Replay {
    /// The transitions, whichever the sampling.
    pub fn buffer(&self) -> &ReplayBuffer {
        match self {
            Replay::Uniform(b) => b,
            Replay::Prioritized(p) => &p.buffer,
        }
    }

    fn len(&self) -> usize {
        match self {
            Replay::Uniform(b) => b.len(),
            Replay::Prioritized(p) => p.buffer.len(),
        }
    }

    fn push(&mut self, o: &[f32], a: &[f32], r: f32, o2: &[f32]) {
        match self {
            Replay::Uniform(b) => {
                b.push(o, a, r, o2, false);
            }
            Replay::Prioritized(p) => p.push(o, a, r, o2, false),
        }
    }
}

/// Checkpoint format version.
const CHECKPOINT_VERSION: u32 = 2;

/// The best periodic evaluation so far (by mean `f1`), kept as
/// `policy-best.bin` and described by `best.json`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BestEval {
    /// Episodes trained when it was taken (1-based count).
    pub episodes: usize,
    /// Environment steps when it was taken.
    pub steps: u64,
    /// Mean `f1` over the evaluation episodes, bit.
    pub f1_mean: f64,
    /// 95 % CI half-width of that mean.
    pub f1_ci95: f64,
    /// Mean `f1 / f2`, bit/J.
    pub f1_over_f2_mean: f64,
}

/// Everything needed to continue a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    version: u32,
    /// The run's config.
    pub config: TrainConfig,
    /// The run's scenario.
    pub scenario: Scenario,
    /// Episodes completed.
    pub episodes_done: usize,
    /// Environment steps so far.
    pub steps: u64,
    /// Wall seconds so far.
    pub wall_s: f64,
    /// The learner.
    pub learner: LearnerState,
    /// The replay buffer.
    pub replay: Replay,
    /// The run's RNG (actions, minibatches).
    pub rng: Rng,
    /// PPO's rollout in progress (empty for the off-policy learners).
    pub rollout: Rollout,
    /// The best evaluation so far.
    pub best: Option<BestEval>,
    metrics_rows: Vec<String>,
    eval_rows: Vec<String>,
}

impl Checkpoint {
    /// Reads `dir/checkpoint.bin`, refusing another format version.
    pub fn read(dir: &Path) -> Result<Checkpoint, TrainError> {
        let path = dir.join("checkpoint.bin");
        let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
        let bad = |message: String| TrainError::Checkpoint {
            path: path.clone(),
            message,
        };
        // the version leads the encoding: read it alone first, so that an
        // older layout is named as such rather than failing to decode
        let (version, _) =
            postcard::take_from_bytes::<u32>(&bytes).map_err(|e| bad(e.to_string()))?;
        if version != CHECKPOINT_VERSION {
            return Err(bad(format!(
                "version {version}, expected {CHECKPOINT_VERSION}"
            )));
        }
        postcard::from_bytes(&bytes).map_err(|e| bad(e.to_string()))
    }
}

/// The run, as it goes.
pub struct Trainer {
    /// The checkpointable state.
    pub ck: Checkpoint,
    learner: Learner,
    dir: PathBuf,
    env: Env,
    tour: crate::policy::Tour,
}

/// One episode's training summary.
#[derive(Clone, Copy, Debug, Default)]
pub struct EpisodeLog {
    /// Episode index (0-based).
    pub episode: usize,
    /// Undiscounted return.
    pub episode_return: f64,
    /// `f1`.
    pub f1: f64,
}

/// What an episode's slots add up for its `metrics.csv` row.
#[derive(Clone, Copy, Debug, Default)]
struct Accumulated {
    /// Sum of the updates' critic losses.
    loss_sum: f64,
    /// Updates made.
    updates: u64,
    /// Sum of the updates' mean `log pi`.
    logp_sum: f64,
    /// `u_1`, `u_2` components beyond [`SATURATED`].
    saturated: u32,
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
    f.write_all(bytes).map_err(|e| io_err(&tmp, e))?;
    f.sync_all().map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))
}

/// Effective config and scenario as one TOML document; `[train]` holds the
/// table of the run's algorithm only.
pub fn config_toml(cfg: &TrainConfig, scenario: &Scenario) -> String {
    let mut train = toml::Table::try_from(cfg).expect("a config always serialises");
    for other in [Algo::Sac, Algo::Td3, Algo::Tqc, Algo::Ppo] {
        if other != cfg.algo.algo() {
            train.remove(other.table());
        }
    }
    let both = toml::Table::from_iter([("train".to_owned(), toml::Value::Table(train))]);
    let train = toml::to_string(&both).expect("a TOML table always prints");
    let sc = crate::scenario_file::to_toml(scenario);
    let sc_table: String = sc
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    format!("# AeroCharge training run: [train] and [scenario] in force.\n{train}\n[scenario]\n{sc_table}")
}

/// Reads the `[train]` table of a TOML file (a run's `config.toml` or any
/// subset of its keys; missing keys take [`TrainConfig::default`], a
/// `[scenario]` table is ignored here) and validates it. A table of an
/// algorithm other than `algo` is refused: its settings would not be used.
pub fn load_train_config(path: &Path) -> Result<TrainConfig, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| io_err(path, e.message()))?;
    let train = match table.get("train") {
        Some(toml::Value::Table(t)) => t.clone(),
        Some(_) => return Err(io_err(path, "`train` is not a table")),
        None => toml::Table::new(),
    };
    let cfg: TrainConfig = train
        .clone()
        .try_into()
        .map_err(|e: toml::de::Error| io_err(path, e.message()))?;
    let chosen = cfg.algo.algo();
    for other in [Algo::Sac, Algo::Td3, Algo::Tqc, Algo::Ppo] {
        if other != chosen && train.contains_key(other.table()) {
            return Err(io_err(
                path,
                format!(
                    "[train.{}] is given but algo = \"{}\": only the chosen algorithm's table is read; remove it",
                    other.table(),
                    chosen.table()
                ),
            ));
        }
    }
    cfg.validate()?;
    Ok(cfg)
}

impl Trainer {
    /// A fresh run writing into `dir` (created; existing files are replaced).
    pub fn new(cfg: TrainConfig, scenario: Scenario, dir: &Path) -> Result<Trainer, TrainError> {
        cfg.validate()?;
        scenario.validate()?;
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let od = scenario.observation_len();
        let mut rng = rng::seeded(cfg.seed ^ 0x5AC0_5AC0);
        let learner = cfg.fresh_learner(od, &mut rng);
        let replay = if cfg.per {
            Replay::Prioritized(PrioritizedReplay::new(
                od,
                3,
                cfg.buffer,
                cfg.per_alpha,
                cfg.per_eps,
            ))
        } else {
            Replay::Uniform(ReplayBuffer::new(od, 3, cfg.buffer))
        };
        std::fs::write(dir.join("config.toml"), config_toml(&cfg, &scenario))
            .map_err(|e| io_err(&dir.join("config.toml"), e))?;
        let ck = Checkpoint {
            version: CHECKPOINT_VERSION,
            config: cfg,
            scenario,
            episodes_done: 0,
            steps: 0,
            wall_s: 0.0,
            learner,
            replay,
            rng,
            rollout: Rollout::default(),
            best: None,
            metrics_rows: Vec::new(),
            eval_rows: Vec::new(),
        };
        Trainer::start(ck, dir)
    }

    /// Continues the run in `dir` from its checkpoint; `episodes`, if given,
    /// replaces the planned total, and `threads` the thread count (which
    /// leaves the results bit-identical). Nothing else of a run changes.
    pub fn resume(
        dir: &Path,
        episodes: Option<usize>,
        threads: Option<usize>,
    ) -> Result<Trainer, TrainError> {
        let mut ck = Checkpoint::read(dir)?;
        ck.config.episodes = episodes.unwrap_or(ck.config.episodes);
        ck.config.threads = threads.unwrap_or(ck.config.threads);
        ck.config.validate()?;
        Trainer::start(ck, dir)
    }

    /// The run from its checkpointable state: the learner, the environment,
    /// and the CSVs rewritten from the rows the state holds.
    fn start(ck: Checkpoint, dir: &Path) -> Result<Trainer, TrainError> {
        let env = Env::new(ck.scenario.clone())?;
        let od = ck.scenario.observation_len();
        let Some(learner) = ck.config.learner(ck.learner.clone(), od) else {
            return Err(TrainError::Checkpoint {
                path: dir.join("checkpoint.bin"),
                message: format!(
                    "its learner is not of the config's algorithm `{}`",
                    ck.config.algo.algo().table()
                ),
            });
        };
        let t = Trainer {
            learner,
            ck,
            dir: dir.to_owned(),
            env,
            tour: crate::policy::Tour::default(),
        };
        t.write_csvs()?;
        Ok(t)
    }

    /// The last periodic evaluation: after which episode (1-based count)
    /// and its mean `f1`.
    pub fn last_eval(&self) -> Option<(usize, f64)> {
        let row = self.ck.eval_rows.last()?;
        let mut cols = row.split(',');
        let episode: usize = cols.next()?.parse().ok()?;
        let f1 = cols.nth(2)?.parse().ok()?;
        Some((episode + 1, f1))
    }

    /// True when every planned episode ran.
    pub fn finished(&self) -> bool {
        self.ck.episodes_done >= self.ck.config.episodes
    }

    fn write_csvs(&self) -> Result<(), TrainError> {
        for (name, header, rows) in [
            ("metrics.csv", METRICS_HEADER, &self.ck.metrics_rows),
            ("eval.csv", EVAL_HEADER, &self.ck.eval_rows),
        ] {
            let mut text = format!("{header}\n");
            for r in rows {
                text += r;
                text.push('\n');
            }
            let path = self.dir.join(name);
            std::fs::write(&path, text).map_err(|e| io_err(&path, e))?;
        }
        Ok(())
    }

    fn append(&self, name: &str, row: &str) -> Result<(), TrainError> {
        let path = self.dir.join(name);
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| io_err(&path, e))?;
        writeln!(f, "{row}").map_err(|e| io_err(&path, e))
    }

    /// The actor as a weight blob.
    pub fn policy_blob(&self) -> Result<Vec<u8>, TrainError> {
        let (actor, head) = self.learner.actor();
        Ok(actor_blob(actor, self.ck.scenario.observation, head)?)
    }

    /// Evaluates the current actor through the kernel.
    pub fn evaluate(&self, episodes: usize) -> Result<Evaluation, TrainError> {
        let blob = self.policy_blob()?;
        let mut p = KernelPolicy::new(&blob, &self.ck.scenario)?;
        Ok(evaluate(
            &self.ck.scenario,
            &self.ck.config.name(),
            &mut p,
            episodes,
            EVAL_SEED,
            || {},
        )?)
    }

    /// Runs one training episode (and the evaluation and checkpoint due
    /// after it).
    pub fn episode(&mut self) -> Result<EpisodeLog, TrainError> {
        let start = Instant::now();
        let cfg = self.ck.config.clone();
        let k = self.ck.episodes_done;
        let episode_seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(k as u64);
        self.env.reset(episode_seed);
        if cfg.warmup == Warmup::Tour && (self.ck.steps as usize) < cfg.learning_starts {
            // the tour plans its order once per episode, for the warm-up only
            crate::policy::Policy::reset(&mut self.tour, &self.env, episode_seed);
        }
        let acc = if matches!(self.learner, Learner::Ppo(_)) {
            self.on_policy_slots(&cfg)
        } else {
            self.off_policy_slots(&cfg)
        };
        self.finish_episode(&cfg, k, acc, start)
    }

    /// The slots of an on-policy (PPO) episode: act from the current
    /// policy, store the step in the rollout, and learn from every full
    /// rollout.
    fn on_policy_slots(&mut self, cfg: &TrainConfig) -> Accumulated {
        let Learner::Ppo(ppo) = &mut self.learner else {
            unreachable!("called for PPO only");
        };
        let n = self.ck.scenario.observation_len();
        let mut acc = Accumulated::default();
        let (mut obs, mut next) = ([0.0f32; OBS_MAX], [0.0f32; OBS_MAX]);
        self.env
            .observe(&mut obs)
            .expect("OBS_MAX fits every layout");
        while !self.env.is_done() {
            let (a, u, lp) = ppo.act(&obs[..n], &mut self.ck.rng);
            acc.saturated += a[..2].iter().filter(|x| x.abs() > SATURATED).count() as u32;
            let out = self.env.step(a).expect("tanh actions are finite");
            self.env
                .observe(&mut next)
                .expect("OBS_MAX fits every layout");
            let r = &mut self.ck.rollout;
            r.obs.extend_from_slice(&obs[..n]);
            r.next_obs.extend_from_slice(&next[..n]);
            r.u.extend_from_slice(&u);
            r.log_prob.push(lp);
            r.rew.push((out.reward as f64 * cfg.reward_scale) as f32);
            r.end.push(out.done);
            obs = next;
            self.ck.steps += 1;
            if r.len() >= ppo.cfg.rollout {
                let rollout = std::mem::take(&mut self.ck.rollout);
                acc.loss_sum += ppo.update(&rollout, &mut self.ck.rng).1;
                acc.updates += 1;
            }
        }
        acc
    }

    /// The slots of an off-policy episode: the warm-up policy or the
    /// learner acts, the transition (n-step where asked) goes to the replay,
    /// and `updates_per_step` updates follow each step once learning starts.
    fn off_policy_slots(&mut self, cfg: &TrainConfig) -> Accumulated {
        let n = self.ck.scenario.observation_len();
        let planned = (cfg.episodes as f64 * self.ck.scenario.slots as f64).max(1.0);
        let mut acc = Accumulated::default();
        let (mut obs, mut next) = ([0.0f32; OBS_MAX], [0.0f32; OBS_MAX]);
        self.env
            .observe(&mut obs)
            .expect("OBS_MAX fits every layout");
        let mut batch = Batch::default();
        // the last n slots (obs, action, stored reward), oldest first
        let mut pending: std::collections::VecDeque<([f32; OBS_MAX], [f32; 3], f32)> =
            std::collections::VecDeque::with_capacity(cfg.n_step);
        let gamma = cfg.gamma();
        while !self.env.is_done() {
            let a: [f32; 3] = if (self.ck.steps as usize) < cfg.learning_starts {
                self.warmup_action(cfg)
            } else {
                self.learner.act(&obs[..n], &mut self.ck.rng)
            };
            acc.saturated += a[..2].iter().filter(|x| x.abs() > SATURATED).count() as u32;
            let out = self
                .env
                .step(a)
                .expect("actions from tanh or uniform are finite");
            self.env
                .observe(&mut next)
                .expect("OBS_MAX fits every layout");
            let r = (out.reward as f64 * cfg.reward_scale) as f32;
            if cfg.n_step == 1 {
                self.ck.replay.push(&obs[..n], &a, r, &next[..n]);
            } else {
                pending.push_back((obs, a, r));
                if pending.len() == cfg.n_step {
                    // sum_{k<n} gamma^k r_{t+k}, in f64, oldest first
                    let (ret, _) = pending.iter().fold((0.0f64, 1.0f64), |(s, d), p| {
                        (s + d * p.2 as f64, d * gamma)
                    });
                    let (o0, a0, _) = pending.pop_front().expect("n >= 2 entries");
                    self.ck.replay.push(&o0[..n], &a0, ret as f32, &next[..n]);
                }
            }
            obs = next;
            self.ck.steps += 1;
            if (self.ck.steps as usize) < cfg.learning_starts || self.ck.replay.len() < cfg.batch {
                continue;
            }
            for _ in 0..cfg.updates_per_step {
                let stats = match &mut self.ck.replay {
                    Replay::Uniform(b) => {
                        b.sample(&mut self.ck.rng, cfg.batch, &mut batch);
                        self.learner.update(&batch, &mut self.ck.rng)
                    }
                    Replay::Prioritized(p) => {
                        let progress = (self.ck.steps as f64 / planned).min(1.0);
                        let beta = cfg.per_beta0 + (1.0 - cfg.per_beta0) * progress;
                        p.sample(&mut self.ck.rng, cfg.batch, beta, &mut batch);
                        let s = self.learner.update(&batch, &mut self.ck.rng);
                        if let Some(td) = self.learner.td_errors() {
                            p.update(&batch.idx, td);
                        }
                        s
                    }
                };
                if let Some(stats) = stats {
                    acc.loss_sum += stats.critic_loss;
                    acc.logp_sum += stats.log_prob;
                    acc.updates += 1;
                }
            }
        }
        acc
    }

    /// The warm-up's action: uniform, or the tour's with probability
    /// `1 - warmup_epsilon`.
    fn warmup_action(&mut self, cfg: &TrainConfig) -> [f32; 3] {
        let uniform = |r: &mut Rng| std::array::from_fn(|_| 2.0 * rng::uniform(r) - 1.0);
        match cfg.warmup {
            Warmup::Uniform => uniform(&mut self.ck.rng),
            Warmup::Tour => {
                let tour = crate::policy::Policy::act(&mut self.tour, &self.env);
                if (rng::uniform(&mut self.ck.rng) as f64) < cfg.warmup_epsilon {
                    uniform(&mut self.ck.rng)
                } else {
                    tour
                }
            }
        }
    }

    /// After episode `k`: its `metrics.csv` row, and the evaluation and
    /// checkpoint due.
    fn finish_episode(
        &mut self,
        cfg: &TrainConfig,
        k: usize,
        acc: Accumulated,
        start: Instant,
    ) -> Result<EpisodeLog, TrainError> {
        let Accumulated {
            loss_sum,
            updates,
            logp_sum,
            saturated,
        } = acc;
        let m = *self.env.metrics();
        self.ck.wall_s += start.elapsed().as_secs_f64();
        self.ck.episodes_done += 1;
        let critic_loss = if updates > 0 {
            loss_sum / updates as f64
        } else {
            0.0
        };
        let entropy = if updates > 0 {
            -logp_sum / updates as f64
        } else {
            f64::NAN
        };
        let saturated = saturated as f64 / (2 * m.slots) as f64;
        let row = crate::csv_row::line(&MetricsRow {
            episode: k,
            steps: self.ck.steps,
            episode_return: m.episode_return,
            f1: m.f1,
            f2: m.f2,
            f1_over_f2: m.f1_over_f2,
            final_jain: m.final_jain,
            lost_bits: m.lost_bits,
            alpha: self.learner.temperature(),
            critic_loss,
            r_bar: self.learner.r_bar(),
            entropy,
            saturated,
            wall_s: self.ck.wall_s,
        });
        self.append("metrics.csv", &row)?;
        self.ck.metrics_rows.push(row);
        let done = self.ck.episodes_done;
        if done % cfg.eval_every == 0 || done == cfg.episodes {
            let e = self.evaluate(cfg.eval_episodes)?;
            let g = |k: Metric| e.get(k).map_or(f64::NAN, |s| s.mean);
            let f1_ci95 = e.get(Metric::F1).map_or(f64::NAN, |s| s.ci95);
            let row = crate::csv_row::line(&EvalRow {
                episode: k,
                steps: self.ck.steps,
                return_mean: g(Metric::EpisodeReturn),
                f1_mean: g(Metric::F1),
                f1_ci95,
                f2_mean: g(Metric::F2),
                f1_over_f2_mean: g(Metric::F1OverF2),
                final_jain_mean: g(Metric::FinalJain),
                f1_per_slot_mean: g(Metric::F1PerSlot),
                f1_cumulative_mean: g(Metric::F1Cumulative),
                total_data_mean: g(Metric::TotalDataBits),
                worst_share_mean: g(Metric::WorstShare),
                unserved_bls_mean: g(Metric::UnservedBls),
                border_slots_mean: g(Metric::BorderSlots),
            });
            self.append("eval.csv", &row)?;
            self.ck.eval_rows.push(row);
            let f1 = g(Metric::F1);
            if self.ck.best.is_none_or(|b| f1 > b.f1_mean) {
                let best = BestEval {
                    episodes: done,
                    steps: self.ck.steps,
                    f1_mean: f1,
                    f1_ci95,
                    f1_over_f2_mean: g(Metric::F1OverF2),
                };
                self.ck.best = Some(best);
                write_atomic(&self.dir.join("policy-best.bin"), &self.policy_blob()?)?;
                let json = serde_json::to_string_pretty(&best).expect("plain numbers serialise");
                write_atomic(&self.dir.join("best.json"), json.as_bytes())?;
            }
        }
        if done % cfg.checkpoint_every == 0 || done == cfg.episodes {
            self.checkpoint()?;
        }
        Ok(EpisodeLog {
            episode: k,
            episode_return: m.episode_return as f64,
            f1: m.f1 as f64,
        })
    }

    /// Writes `checkpoint.bin` and `policy.bin` atomically.
    pub fn checkpoint(&mut self) -> Result<(), TrainError> {
        self.ck.learner = self.learner.state();
        let bytes = postcard::to_allocvec(&self.ck).map_err(|e| io_err(&self.dir, e))?;
        write_atomic(&self.dir.join("checkpoint.bin"), &bytes)?;
        write_atomic(&self.dir.join("policy.bin"), &self.policy_blob()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_algorithm_is_validated_and_only_its_table_is_read() {
        // PPO's minibatch of 0 once reached chunks(0) and panicked
        let mut cfg = TrainConfig::preset("ppo").unwrap();
        if let AlgoConfig::Ppo(c) = &mut cfg.algo {
            c.minibatch = 0;
        }
        assert_eq!(
            cfg.validate().unwrap_err().to_string(),
            "train config field `ppo.minibatch`: allowed 1..=rollout"
        );
        let mut cfg = TrainConfig::preset("td3").unwrap();
        if let AlgoConfig::Td3(c) = &mut cfg.algo {
            c.gamma = 1.5;
        }
        assert!(cfg
            .validate()
            .unwrap_err()
            .to_string()
            .contains("td3.gamma"));
        let mut cfg = TrainConfig::preset("tqc").unwrap();
        if let AlgoConfig::Tqc(c) = &mut cfg.algo {
            c.drop_per_critic = c.n_quantiles;
        }
        assert!(cfg
            .validate()
            .unwrap_err()
            .to_string()
            .contains("tqc.drop_per_critic"));
        // config.toml holds the chosen algorithm's table only, and reads back
        let dir = tmp("tables");
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = TrainConfig::preset("td3").unwrap();
        let text = config_toml(&cfg, &Scenario::default());
        assert!(
            text.contains("[train.td3]") && !text.contains("[train.sac]"),
            "{text}"
        );
        let path = dir.join("td3.toml");
        std::fs::write(&path, &text).unwrap();
        assert_eq!(load_train_config(&path).unwrap(), cfg);
        // another algorithm's table is refused, not silently dropped
        std::fs::write(
            &path,
            "[train]\nalgo = \"td3\"\n[train.sac]\npfam = false\n",
        )
        .unwrap();
        let e = load_train_config(&path).unwrap_err().to_string();
        assert!(e.contains("[train.sac] is given but algo = \"td3\""), "{e}");
        // and a checkpoint's config round-trips through postcard
        let bytes = postcard::to_allocvec(&cfg).unwrap();
        assert_eq!(postcard::from_bytes::<TrainConfig>(&bytes).unwrap(), cfg);
    }

    #[test]
    fn csv_headers_are_the_rows_fields() {
        assert_eq!(
            crate::csv_row::header(&MetricsRow::default()),
            METRICS_HEADER
        );
        assert_eq!(crate::csv_row::header(&EvalRow::default()), EVAL_HEADER);
    }

    /// The SAC settings of a SAC config.
    fn sac(cfg: &mut TrainConfig) -> &mut SacConfig {
        cfg.algo.sac_mut().expect("a SAC config")
    }
    use aerocharge_core::weights::Head;

    fn tiny() -> (TrainConfig, Scenario) {
        let mut cfg = TrainConfig::preset("sac-ppv").unwrap();
        cfg.episodes = 6;
        cfg.batch = 32;
        cfg.buffer = 10_000;
        cfg.learning_starts = 40;
        cfg.eval_every = 3;
        cfg.eval_episodes = 2;
        cfg.checkpoint_every = 3;
        sac(&mut cfg).hidden = vec![16, 16];
        cfg.seed = 5;
        let sc = Scenario {
            slots: 20,
            n_sensors: 5,
            ..Scenario::default()
        };
        (cfg, sc)
    }

    fn tmp(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("aerocharge-train-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// metrics.csv without its last column (wall seconds).
    fn metrics(dir: &Path) -> Vec<String> {
        std::fs::read_to_string(dir.join("metrics.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_owned())
            .collect()
    }

    fn run(cfg: &TrainConfig, sc: &Scenario, dir: &Path) {
        let mut t = Trainer::new(cfg.clone(), sc.clone(), dir).unwrap();
        while !t.finished() {
            t.episode().unwrap();
        }
    }

    #[test]
    fn same_seed_same_metrics_and_every_file() {
        let (cfg, sc) = tiny();
        let (a, b) = (tmp("a"), tmp("b"));
        run(&cfg, &sc, &a);
        run(&cfg, &sc, &b);
        let ma = metrics(&a);
        assert_eq!(ma.len(), 7);
        assert_eq!(ma, metrics(&b));
        assert_eq!(
            std::fs::read(a.join("policy.bin")).unwrap(),
            std::fs::read(b.join("policy.bin")).unwrap()
        );
        let eval = std::fs::read_to_string(a.join("eval.csv")).unwrap();
        assert_eq!(eval.lines().count(), 3, "{eval}");
        assert!(std::fs::read_to_string(a.join("config.toml"))
            .unwrap()
            .contains("[scenario]"));
        // the exported policy flies through the kernel
        let blob = std::fs::read(a.join("policy.bin")).unwrap();
        assert!(KernelPolicy::new(&blob, &sc).is_ok());
        // an update happened: the critic loss column is non-zero at the end
        let last: Vec<&str> = ma[6].split(',').collect();
        assert!(last[9].parse::<f64>().unwrap() > 0.0);
        // one thread or two: the same run
        let d = tmp("d");
        run(
            &TrainConfig {
                threads: 1,
                ..cfg.clone()
            },
            &sc,
            &d,
        );
        assert_eq!(ma, metrics(&d));
        // another seed gives another run
        let c = tmp("c");
        run(&TrainConfig { seed: 6, ..cfg }, &sc, &c);
        assert_ne!(ma, metrics(&c));
    }

    /// Plain SAC acting the tour for the whole run (no update happens).
    fn tour_only() -> (TrainConfig, Scenario) {
        let (mut cfg, sc) = tiny();
        cfg.per = false;
        sac(&mut cfg).pfam = false;
        sac(&mut cfg).vrc = false;
        cfg.warmup = Warmup::Tour;
        cfg.warmup_epsilon = 0.0;
        cfg.episodes = 2;
        cfg.learning_starts = 1_000;
        (cfg, sc)
    }

    /// The tour's per-slot rewards in training episode `k` of `cfg`.
    fn tour_rewards(cfg: &TrainConfig, sc: &Scenario, k: u64) -> Vec<f32> {
        use crate::policy::Policy;
        let mut env = Env::new(sc.clone()).unwrap();
        let mut tour = crate::policy::Tour::default();
        let seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(k);
        env.reset(seed);
        tour.reset(&env, seed);
        let mut r = Vec::new();
        while !env.is_done() {
            let u = tour.act(&env);
            r.push(env.step(u).unwrap().reward);
        }
        r
    }

    #[test]
    fn tour_warmup_acts_the_tour_and_reward_scale_scales() {
        let (mut cfg, sc) = tour_only();
        let dir = tmp("tourwarm");
        let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
        t.episode().unwrap();
        let want = tour_rewards(&cfg, &sc, 0);
        assert_eq!(t.ck.replay.buffer().rewards(), &want[..]);
        cfg.reward_scale = 2.5;
        let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
        t.episode().unwrap();
        let got = t.ck.replay.buffer().rewards();
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(*g, (*w as f64 * 2.5) as f32);
        }
    }

    #[test]
    fn n_step_stores_discounted_sums() {
        let (mut cfg, sc) = tour_only();
        cfg.n_step = 3;
        let dir = tmp("nstep");
        let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
        t.episode().unwrap();
        let r = tour_rewards(&cfg, &sc, 0);
        let got = t.ck.replay.buffer().rewards();
        assert_eq!(
            got.len(),
            r.len() - 2,
            "the last n - 1 slots are not stored"
        );
        let g = cfg.gamma();
        for (k, x) in got.iter().enumerate() {
            let want = r[k] as f64 + g * r[k + 1] as f64 + g * g * r[k + 2] as f64;
            assert!((*x as f64 - want).abs() < 1e-5, "{k}: {x} vs {want}");
        }
        // with VRC or PPO, n-step is refused
        let mut bad = cfg.clone();
        sac(&mut bad).vrc = true;
        assert!(bad.validate().unwrap_err().to_string().contains("n_step"));
    }

    #[test]
    fn updates_per_step_multiplies_the_updates() {
        let (mut cfg, sc) = tiny();
        cfg.episodes = 3;
        for ups in [1, 3] {
            cfg.updates_per_step = ups;
            let dir = tmp(&format!("ups{ups}"));
            let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
            while !t.finished() {
                t.episode().unwrap();
            }
            let Learner::Sac(l) = &t.learner else {
                panic!("sac")
            };
            // 60 steps, learning from step 40 on: 21 steps with updates
            assert_eq!(l.st.updates, 21 * ups as u64);
        }
    }

    #[test]
    fn best_policy_is_the_best_evaluation() {
        let (mut cfg, sc) = tiny();
        cfg.eval_every = 1;
        let dir = tmp("best");
        run(&cfg, &sc, &dir);
        let eval = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
        let f1: Vec<f64> = eval
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
            .collect();
        assert_eq!(f1.len(), 6);
        let best: BestEval =
            serde_json::from_str(&std::fs::read_to_string(dir.join("best.json")).unwrap()).unwrap();
        let max = f1.iter().cloned().fold(f64::MIN, f64::max);
        assert_eq!(best.f1_mean, max);
        let first = f1.iter().position(|&x| x == max).unwrap();
        assert_eq!(best.episodes, first + 1);
        let blob = std::fs::read(dir.join("policy-best.bin")).unwrap();
        let mut p = KernelPolicy::new(&blob, &sc).unwrap();
        let e = evaluate(&sc, "best", &mut p, cfg.eval_episodes, EVAL_SEED, || {}).unwrap();
        assert_eq!(
            e.get(Metric::F1).unwrap().mean,
            max,
            "the saved actor is the evaluated one"
        );
    }

    #[test]
    fn a_run_config_loads_back_and_new_fields_are_checked() {
        let (mut cfg, sc) = tiny();
        cfg.n_step = 1;
        sac(&mut cfg).target_entropy = Some(-1.5);
        sac(&mut cfg).vrc_lr = Some(0.1);
        cfg.warmup = Warmup::Tour;
        let dir = tmp("cfg");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("config.toml");
        std::fs::write(&path, config_toml(&cfg, &sc)).unwrap();
        assert_eq!(load_train_config(&path).unwrap(), cfg);
        std::fs::write(&path, "[train]\nreward_scale = 0.0\n").unwrap();
        let e = load_train_config(&path).unwrap_err().to_string();
        assert!(e.contains("reward_scale") && e.contains("> 0"), "{e}");
        std::fs::write(&path, "[train]\nwarmup = \"tuor\"\n").unwrap();
        let e = load_train_config(&path).unwrap_err().to_string();
        assert!(e.contains("tuor"), "{e}");
        for (f, c) in [
            (
                "updates_per_step",
                TrainConfig {
                    updates_per_step: 0,
                    ..cfg.clone()
                },
            ),
            (
                "warmup_epsilon",
                TrainConfig {
                    warmup_epsilon: 1.5,
                    ..cfg.clone()
                },
            ),
            (
                "n_step",
                TrainConfig {
                    n_step: 0,
                    ..cfg.clone()
                },
            ),
        ] {
            assert!(c.validate().unwrap_err().to_string().contains(f), "{f}");
        }
    }

    #[test]
    fn resume_continues_bit_identically() {
        let (cfg, sc) = tiny();
        let (full, part) = (tmp("full"), tmp("part"));
        run(&cfg, &sc, &full);
        // stop after the checkpoint at episode 3 ("killed" after it: the
        // rows of episode 4 are written but not checkpointed)
        let mut t = Trainer::new(cfg.clone(), sc.clone(), &part).unwrap();
        for _ in 0..4 {
            t.episode().unwrap();
        }
        drop(t);
        assert_eq!(metrics(&part).len(), 5);
        let mut t = Trainer::resume(&part, None, None).unwrap();
        assert_eq!(t.ck.episodes_done, 3);
        assert_eq!(
            metrics(&part).len(),
            4,
            "rows after the checkpoint are dropped"
        );
        while !t.finished() {
            t.episode().unwrap();
        }
        assert_eq!(metrics(&full), metrics(&part));
        assert_eq!(
            std::fs::read(full.join("policy.bin")).unwrap(),
            std::fs::read(part.join("policy.bin")).unwrap()
        );
    }

    #[test]
    fn bad_config_and_checkpoint_are_errors() {
        let (mut cfg, sc) = tiny();
        sac(&mut cfg).gamma = 1.0;
        let e = Trainer::new(cfg, sc, &tmp("bad")).err().unwrap();
        assert_eq!(
            e.to_string(),
            "train config field `sac.gamma`: allowed [0, 1)"
        );
        let d = tmp("corrupt");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("checkpoint.bin"), b"not a checkpoint").unwrap();
        assert!(matches!(
            Trainer::resume(&d, None, None),
            Err(TrainError::Checkpoint { .. })
        ));
        assert!(matches!(
            Trainer::resume(&tmp("missing"), None, None),
            Err(TrainError::Io { .. })
        ));
        // an older layout is named by its version (varint 1 leads it)
        std::fs::write(d.join("checkpoint.bin"), [1u8, 0, 0, 0]).unwrap();
        let e = Trainer::resume(&d, None, None).err().unwrap().to_string();
        assert!(
            e.ends_with("not a readable checkpoint (version 1, expected 2)"),
            "{e}"
        );
        // PPO has no warm-up to act the tour in
        let (mut cfg, _) = tiny();
        cfg.algo = AlgoConfig::default_for(Algo::Ppo);
        cfg.per = false;
        cfg.warmup = Warmup::Tour;
        assert!(cfg.validate().unwrap_err().to_string().contains("warmup"));
    }

    #[test]
    fn td3_tqc_and_ppo_train_resume_and_fly() {
        for algo in ["td3", "tqc", "ppo"] {
            let (base, sc) = tiny();
            let mut cfg = TrainConfig::preset(algo).unwrap();
            cfg.episodes = base.episodes;
            cfg.batch = base.batch;
            cfg.buffer = base.buffer;
            cfg.learning_starts = base.learning_starts;
            cfg.eval_every = base.eval_every;
            cfg.eval_episodes = base.eval_episodes;
            cfg.checkpoint_every = base.checkpoint_every;
            cfg.set_hidden(vec![16, 16]);
            if let AlgoConfig::Tqc(c) = &mut cfg.algo {
                c.n_critics = 2;
                c.n_quantiles = 5;
                c.drop_per_critic = 1;
            }
            if let AlgoConfig::Ppo(c) = &mut cfg.algo {
                // rollouts of 30 steps over 20-slot episodes: the checkpoint
                // after episode 3 holds half a rollout, which resume continues
                c.rollout = 30;
                c.minibatch = 8;
                c.epochs = 2;
            }
            let (full, part) = (tmp(&format!("{algo}-full")), tmp(&format!("{algo}-part")));
            run(&cfg, &sc, &full);
            let mut t = Trainer::new(cfg.clone(), sc.clone(), &part).unwrap();
            for _ in 0..3 {
                t.episode().unwrap();
            }
            drop(t);
            let mut t = Trainer::resume(&part, None, None).unwrap();
            while !t.finished() {
                t.episode().unwrap();
            }
            assert_eq!(metrics(&full), metrics(&part), "{algo}");
            let blob = std::fs::read(full.join("policy.bin")).unwrap();
            let net = aerocharge_core::policy::PolicyNet::from_bytes(&blob).unwrap();
            let want = if algo == "td3" {
                Head::Deterministic
            } else {
                Head::Gaussian
            };
            assert_eq!(net.header().head, want);
            assert!(KernelPolicy::new(&blob, &sc).is_ok());
        }
        let mut bad = TrainConfig::preset("tqc").unwrap();
        bad.per = true;
        assert!(bad.validate().is_err());
    }

    #[test]
    fn presets_and_names() {
        assert_eq!(TrainConfig::preset("sac-ppv").unwrap().name(), "sac-ppv");
        let mut c = TrainConfig::preset("sac").unwrap();
        assert_eq!(c.name(), "sac");
        c.per = true;
        assert_eq!(c.name(), "sac+per");
        assert_eq!(TrainConfig::preset("td3").unwrap().name(), "td3");
        assert_eq!(TrainConfig::preset("tqc").unwrap().name(), "tqc");
        assert_eq!(TrainConfig::preset("ppo").unwrap().name(), "ppo");
        assert!(TrainConfig::preset("a2c").is_none());
    }
}
