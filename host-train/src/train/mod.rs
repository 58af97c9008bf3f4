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
//! | `tb/` | TensorBoard event files ([`crate::tensorboard`]): every column of `metrics.csv` as `train/<column>` and of `eval.csv` as `eval/<column>` (with the intervals of per-slot and cumulative `f1` and of the data), at step = episode, flushed each episode |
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
use crate::residual::Residual;

mod checkpoint;
mod config;
mod error;
mod rows;
mod trainer;

pub use checkpoint::*;
pub use config::*;
pub use error::*;
pub use rows::*;
pub use trainer::*;

#[cfg(test)]
mod tests;
