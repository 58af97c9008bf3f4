//! # aerocharge-train
//!
//! The host side of AeroCharge: everything that needs `std` (files, TOML,
//! CSV, JSON, threads, clocks) around the `no_std` model in
//! [`aerocharge_core`]. The `aerocharge` binary only parses arguments and
//! dispatches to these modules.
//!
//! - [`scenario_file`]: loading, validating and printing scenarios as TOML.
//! - [`policy`]: the [`policy::Policy`] interface and the non-learned
//!   baselines (`tour`, `greedy`, `random`, `hover`).
//! - [`trace`]: replaying an action CSV into a per-slot CSV.
//! - [`residual`]: a learned correction on the planner's action.
//! - [`es`]: evolution strategies on a residual correction of the planner.
//! - [`evaluate`]: episodes, per-episode metrics and their confidence
//!   intervals.
//! - [`bench`]: throughput measurements.
//! - [`experiment`]: the paper's grid of runs, its statistics and figures.
//! - [`plot`]: figures (PNG and SVG) with `plotters`.
//! - [`track`]: flown paths from a policy, a SITL report or a bridge log.
// `unsafe` is denied everywhere but `nn::matmul`, the checked boundary around
// `gemm::gemm` (which takes raw pointers).
#![deny(unsafe_code)]
#![deny(missing_docs)]

pub mod algo;
mod atomic;
pub mod bench;
pub mod csv_row;
pub mod diagnose;
pub mod es;
pub mod evaluate;
pub mod experiment;
pub mod export;
pub mod layouts;
pub mod nn;
pub mod optimum;
pub mod planner;
pub mod plot;
pub mod policy;
pub mod replay;
pub mod residual;
pub mod scenario_file;
pub mod stats;
pub mod tensorboard;
pub mod trace;
pub mod track;
pub mod train;
pub mod view;
