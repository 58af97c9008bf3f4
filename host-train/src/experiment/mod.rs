//! The paper's experiments (Section VI) as one grid of training runs.
//!
//! `aerocharge experiment paper --budget B --out DIR` lays out every cell
//! of the grid as its own run directory under `DIR/runs/` (the format of
//! [`crate::train`]), trains what is missing, measures each finished
//! policy through the kernel on the fixed evaluation seeds, and draws the
//! figures and tables ([`collect`], [`crate::plot`]). A second call on the
//! same `DIR` resumes a cell from its checkpoint and never redoes a
//! finished one.
//!
//! | figure | cells |
//! |---|---|
//! | Fig. 3, 4 | SAC-PPV, SAC, TD3, TQC, PPO at `N = 20`, `seeds` seeds |
//! | Fig. 6 | SAC, SAC+PFAM, SAC+PER, SAC+VRC, SAC-PPV at `N = 20`, `seeds` seeds |
//! | Fig. 5 | the five algorithms at `N = 10, 20, 30, 40`, `sweep_seeds` seeds |
//! | Fig. 7 | the first SAC-PPV cell's policy and the tour, one evaluation episode |
//!
//! Cells shared by two figures run once. `DIR/experiment.json` holds the
//! grid's [`Manifest`]; `DIR/runs/<cell>/final.json` marks a finished cell
//! with its [`CellResult`].

pub mod collect;
pub mod figures;
pub mod slurm;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

use aerocharge_core::{Metric, ObservationMode, RewardMode, Scenario};
use serde::{Deserialize, Serialize};

use crate::evaluate::{evaluate, EpisodeRecord};
use crate::export::KernelPolicy;
use crate::train::{Checkpoint, TrainConfig, TrainError, Trainer, Warmup};

/// First seed of the final evaluation: episodes `0..final_episodes`, the
/// seeds `aerocharge evaluate` uses by default, and disjoint from the
/// training episodes and from the periodic evaluations (`EVAL_SEED..`)
/// that pick `policy-best.bin`.
pub const FINAL_SEED: u64 = 0;

/// The five algorithms of Figs. 3-5, in the paper's order.
pub const ALGORITHMS: [&str; 5] = ["sac-ppv", "sac", "td3", "tqc", "ppo"];

/// The ablation of Fig. 6.
pub const ABLATION: [&str; 5] = ["sac", "sac+pfam", "sac+per", "sac+vrc", "sac-ppv"];

/// Every trained variant of the grid once: the five algorithms, then the
/// ablation's own (`sac+pfam`, `sac+per`, `sac+vrc`).
pub fn variants() -> Vec<&'static str> {
    let mut v = ALGORITHMS.to_vec();
    v.extend(ABLATION.iter().filter(|a| !ALGORITHMS.contains(a)));
    v
}

/// The number of BLSs of Fig. 5.
pub const SWEEP_N: [usize; 4] = [10, 20, 30, 40];

/// `N` of Figs. 3, 4 and 6.
pub const MAIN_N: usize = 20;

/// The non-learned reference policies of Fig. 4 and the table.
pub const BASELINES: [&str; 3] = ["planner", "tour", "greedy"];

/// The paper's name of a variant (`sac+pfam` is `SAC+PFAM`).
pub fn display_name(variant: &str) -> String {
    match variant {
        "planner" | "tour" | "greedy" => variant.to_owned(),
        _ => variant.to_uppercase(),
    }
}

/// How much of the paper's grid to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Budget {
    /// Every figure and table from a few episodes per cell: the pipeline
    /// end to end in minutes (tested in CI).
    Smoke,
    /// What two cores finish in a session (see [`Budget::spec`]).
    Standard,
    /// The paper's grid: 12 000 episodes, 256-256 networks, 5 seeds.
    Full,
}

/// What the agent sees and is paid, and how the replay buffer starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Setup {
    /// The project's training recipe (docs/learning.md): the `ego`
    /// observation, the `slot-ratio` reward, and for the off-policy
    /// algorithms the replay buffer seeded with the `tour` (30 % uniform
    /// actions). Metrics (f1, f2, ...) are the paper's either way.
    Recipe,
    /// The paper's MDP as specified: its observation, the running-ratio
    /// reward of Eq. 18, and uniform random warm-up actions.
    Paper,
}

/// The per-cell sizes of a budget.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BudgetSpec {
    /// Training episodes per cell.
    pub episodes: usize,
    /// Hidden widths of every network.
    pub hidden: Vec<usize>,
    /// Seeds per cell of Figs. 3, 4 and 6.
    pub seeds: usize,
    /// Seeds per cell of the N sweep (Fig. 5).
    pub sweep_seeds: usize,
    /// Warm-up steps before learning starts (off-policy algorithms).
    pub learning_starts: usize,
    /// Periodic evaluation every this many episodes (the curves' `eval.csv`).
    pub eval_every: usize,
    /// Episodes per periodic evaluation.
    pub eval_episodes: usize,
    /// Episodes of the final evaluation of each cell (seeds `FINAL_SEED..`).
    pub final_episodes: usize,
    /// Moving-average window of the training curves, episodes.
    pub smooth: usize,
    /// Only these variants, at `N = 20` with `seeds` seeds (`--variants`):
    /// part of the grid at more seeds. `None` is the whole grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variants: Option<Vec<String>>,
}

impl Budget {
    /// The sizes of this budget.
    ///
    /// `standard` was sized from the learning curves of docs/learning.md
    /// (the recipe's SAC reaches 90 % of its 1 500-episode score by
    /// episode 350 and 95 % by about 1 000) and this machine's speed with
    /// two cells at once at 64-64 (env steps/s: TD3 2 300, SAC 1 400,
    /// SAC-PPV 1 050, TQC 290): 1 000 episodes, 64-64, 3 seeds, 1 seed per
    /// cell of the N sweep, about 75-80 minutes with `--jobs 2`.
    pub fn spec(self) -> BudgetSpec {
        match self {
            Budget::Smoke => BudgetSpec {
                episodes: 4,
                hidden: vec![32, 32],
                seeds: 2,
                sweep_seeds: 1,
                learning_starts: 400,
                eval_every: 2,
                eval_episodes: 2,
                final_episodes: 10,
                smooth: 2,
                variants: None,
            },
            Budget::Standard => BudgetSpec {
                episodes: 1_000,
                hidden: vec![64, 64],
                seeds: 3,
                sweep_seeds: 1,
                learning_starts: 20_000,
                eval_every: 50,
                eval_episodes: 5,
                final_episodes: 100,
                smooth: 25,
                variants: None,
            },
            Budget::Full => BudgetSpec {
                episodes: 12_000,
                hidden: vec![256, 256],
                seeds: 5,
                sweep_seeds: 5,
                learning_starts: 20_000,
                eval_every: 100,
                eval_episodes: 10,
                final_episodes: 100,
                smooth: 100,
                variants: None,
            },
        }
    }
}

/// One training run of the grid.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cell {
    /// `sac-ppv`, `sac`, `sac+pfam`, ..., `td3`, `tqc`, `ppo`.
    pub variant: String,
    /// Number of BLSs.
    pub n: usize,
    /// Training seed.
    pub seed: u64,
}

impl Cell {
    /// Its directory name under `runs/`: `n20-sac+pfam-s0`.
    pub fn id(&self) -> String {
        format!("n{}-{}-s{}", self.n, self.variant, self.seed)
    }
}

/// The grid as laid out in `DIR/experiment.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Budget name.
    pub budget: Budget,
    /// Setup.
    pub setup: Setup,
    /// The sizes in force (seeds overridden by `--seeds` where given).
    pub spec: BudgetSpec,
    /// The base scenario (its `n_sensors` is replaced per cell).
    pub scenario: Scenario,
    /// Every cell, longest first.
    pub cells: Vec<Cell>,
}

/// What a finished cell measured: its policy (`policy.bin`, the last
/// trained actor) through the kernel on `final_episodes` episodes from
/// [`FINAL_SEED`], and what its training cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// The cell.
    pub cell: Cell,
    /// Training episodes.
    pub episodes: usize,
    /// Environment steps.
    pub steps: u64,
    /// Training wall time, s.
    pub train_wall_s: f64,
    /// Final-evaluation episodes.
    pub eval_episodes: usize,
    /// Mean over those episodes of each metric.
    pub mean: FinalMetrics,
}

/// Episode means of the metrics the table reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FinalMetrics {
    /// Fair data `f1`, bit.
    pub f1: f64,
    /// UAV energy `f2`, J.
    pub f2: f64,
    /// `f1 / f2`, bit/J.
    pub f1_over_f2: f64,
    /// Cumulative Jain's index at the episode's end.
    pub final_jain: f64,
    /// Data lost to buffer overflow, bit.
    pub lost_bits: f64,
    /// Undiscounted return.
    pub episode_return: f64,
    /// Data collected, bit.
    pub total_data_bits: f64,
    /// `f1` on the per-slot reading (Eq. 12-13 literally), bit; NaN in a
    /// cell written before it was recorded.
    #[serde(default = "not_recorded")]
    pub f1_per_slot: f64,
    /// `f1` on the cumulative reading ("long-term fairness"), bit.
    #[serde(default = "not_recorded")]
    pub f1_cumulative: f64,
    /// The worst-served BLS's share `min C_i / mean C`.
    #[serde(default = "not_recorded")]
    pub worst_share: f64,
    /// BLSs that delivered nothing.
    #[serde(default = "not_recorded")]
    pub unserved_bls: f64,
    /// Slots that paid the border penalty.
    #[serde(default = "not_recorded")]
    pub border_slots: f64,
}

/// A measure that a cell result written by an older build does not hold.
fn not_recorded() -> f64 {
    f64::NAN
}

impl FinalMetrics {
    /// The value of `metric` (NaN for one the table does not keep).
    pub fn get(&self, metric: Metric) -> f64 {
        match metric {
            Metric::F1 => self.f1,
            Metric::F2 => self.f2,
            Metric::F1OverF2 => self.f1_over_f2,
            Metric::FinalJain => self.final_jain,
            Metric::LostBits => self.lost_bits,
            Metric::EpisodeReturn => self.episode_return,
            Metric::TotalDataBits => self.total_data_bits,
            Metric::F1PerSlot => self.f1_per_slot,
            Metric::F1Cumulative => self.f1_cumulative,
            Metric::WorstShare => self.worst_share,
            Metric::UnservedBls => self.unserved_bls,
            Metric::BorderSlots => self.border_slots,
            _ => f64::NAN,
        }
    }

    /// Means over `episodes`.
    pub fn of(episodes: &[EpisodeRecord]) -> FinalMetrics {
        let k = episodes.len().max(1) as f64;
        let mean = |m: Metric| episodes.iter().map(|e| e.get(m)).sum::<f64>() / k;
        FinalMetrics {
            f1: mean(Metric::F1),
            f2: mean(Metric::F2),
            f1_over_f2: mean(Metric::F1OverF2),
            final_jain: mean(Metric::FinalJain),
            lost_bits: mean(Metric::LostBits),
            episode_return: mean(Metric::EpisodeReturn),
            total_data_bits: mean(Metric::TotalDataBits),
            f1_per_slot: mean(Metric::F1PerSlot),
            f1_cumulative: mean(Metric::F1Cumulative),
            worst_share: mean(Metric::WorstShare),
            unserved_bls: mean(Metric::UnservedBls),
            border_slots: mean(Metric::BorderSlots),
        }
    }
}

/// The exit status of `experiment cell` stopped by a signal with its
/// checkpoint written ([`ExperimentError::Interrupted`]): `EX_TEMPFAIL`,
/// "try again", which `slurm.sh` reads as "requeue me".
pub const RESUMABLE: u8 = 75;

/// Why an experiment stopped.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A cell's training was asked to stop (a signal: a cluster's time
    /// limit, a preemption) and stopped at an episode boundary with its
    /// checkpoint written: running the cell again resumes there, with no
    /// episode lost or trained twice.
    #[error(
        "cell {cell}: interrupted after {episodes} of {total} episodes, checkpointed; \
         run it again to resume"
    )]
    Interrupted {
        /// The cell's id.
        cell: String,
        /// Episodes in the checkpoint.
        episodes: usize,
        /// Episodes the cell trains.
        total: usize,
    },
    /// A cell's training or evaluation failed.
    #[error("cell {cell}: {error}")]
    Cell {
        /// The cell's id.
        cell: String,
        /// What failed.
        error: TrainError,
    },
    /// A file could not be read, written or parsed.
    #[error("{path}: {message}")]
    Io {
        /// File.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// `DIR` holds another experiment.
    #[error(
        "{dir}: holds a {found} experiment; give another --out or the same budget, setup, seeds and variants"
    )]
    Mismatch {
        /// The directory.
        dir: PathBuf,
        /// What it holds.
        found: String,
    },
    /// A value out of range.
    #[error("{what}")]
    Invalid {
        /// What and the allowed range.
        what: String,
    },
    /// A figure could not be drawn.
    #[error("figure {file}: {message}")]
    Plot {
        /// The figure's file.
        file: PathBuf,
        /// What the drawing backend said.
        message: String,
    },
}

pub(crate) fn io_err(path: &Path, e: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// The scenario of a cell with `n` BLSs under `setup`: the BLSs are drawn
/// from the base scenario's `placement_seed` (an explicit `sensors` list
/// applies only where its length is `n`).
pub fn cell_scenario(base: &Scenario, setup: Setup, n: usize) -> Scenario {
    let mut s = base.clone();
    if s.n_sensors != n {
        s.n_sensors = n;
        s.sensors.clear();
    }
    if setup == Setup::Recipe {
        s.observation = ObservationMode::Ego;
        s.reward = RewardMode::SlotRatio;
    }
    s
}

/// The training config of `variant` under `spec` and `setup`, one thread.
pub fn cell_config(
    variant: &str,
    seed: u64,
    spec: &BudgetSpec,
    setup: Setup,
) -> Result<TrainConfig, ExperimentError> {
    let mut parts = variant.split('+');
    let base = parts.next().unwrap_or_default();
    let mut cfg = TrainConfig::preset(base).ok_or_else(|| ExperimentError::Invalid {
        what: format!("variant `{variant}`: unknown algorithm `{base}`"),
    })?;
    for extra in parts {
        match (base, extra) {
            ("sac", "per") => cfg.per = true,
            ("sac", "pfam" | "vrc") => {
                let sac = cfg.algo.sac_mut().expect("the sac preset is SAC");
                match extra {
                    "pfam" => sac.pfam = true,
                    _ => sac.vrc = true,
                }
            }
            _ => {
                return Err(ExperimentError::Invalid {
                    what: format!(
                        "variant `{variant}`: `+{extra}` applies to sac only (pfam, per, vrc)"
                    ),
                })
            }
        }
    }
    cfg.seed = seed;
    cfg.episodes = spec.episodes;
    cfg.set_hidden(spec.hidden.clone());
    cfg.eval_every = spec.eval_every;
    cfg.eval_episodes = spec.eval_episodes;
    cfg.checkpoint_every = spec.eval_every.max(10);
    cfg.threads = 1;
    if cfg.algo.algo() != crate::algo::Algo::Ppo {
        match setup {
            // 20 000 steps of tour demonstrations (docs/learning.md)
            Setup::Recipe => {
                cfg.learning_starts = spec.learning_starts;
                cfg.warmup = Warmup::Tour;
                cfg.warmup_epsilon = 0.3;
            }
            // uniform actions for the trainer's default 5 000 steps (fewer in smoke)
            Setup::Paper => {
                cfg.learning_starts = spec
                    .learning_starts
                    .min(TrainConfig::default().learning_starts)
            }
        }
    }
    Ok(cfg)
}

/// Relative cost of a variant's cell, to start the longest first (measured
/// updates per second at 64-64: TQC about a fifth of SAC, PPO's epochs a
/// fraction of one update per step).
fn cost(variant: &str, n: usize) -> f64 {
    let algo = match variant.split('+').next().unwrap_or_default() {
        "tqc" => 5.0,
        "sac-ppv" => 1.6,
        "sac" => 1.0 + 0.3 * variant.matches('+').count() as f64,
        "td3" => 0.7,
        _ => 0.4,
    };
    algo * (1.0 + n as f64 / 40.0)
}

/// Every cell of the grid, without duplicates, most expensive first.
pub fn grid(spec: &BudgetSpec) -> Vec<Cell> {
    let mut cells: Vec<Cell> = Vec::new();
    let mut add = |variant: &str, n: usize, seeds: usize| {
        for seed in 0..seeds as u64 {
            let c = Cell {
                variant: variant.to_owned(),
                n,
                seed,
            };
            if !cells.contains(&c) {
                cells.push(c);
            }
        }
    };
    if let Some(vs) = &spec.variants {
        for v in vs {
            add(v, MAIN_N, spec.seeds);
        }
        cells.sort_by(|a, b| cost(&b.variant, b.n).total_cmp(&cost(&a.variant, a.n)));
        return cells;
    }
    for v in ALGORITHMS {
        add(v, MAIN_N, spec.seeds);
    }
    for v in ABLATION {
        add(v, MAIN_N, spec.seeds);
    }
    for n in SWEEP_N {
        for v in ALGORITHMS {
            add(v, n, spec.sweep_seeds);
        }
    }
    // stable: equal costs keep the order above
    cells.sort_by(|a, b| cost(&b.variant, b.n).total_cmp(&cost(&a.variant, a.n)));
    cells
}

impl Manifest {
    /// The grid of `budget` under `setup` on `scenario`; `seeds` replaces
    /// the budget's seeds per cell (and caps the sweep's); `variants`, where
    /// given, keeps only those variants at `N = 20` (no sweep).
    pub fn new(
        budget: Budget,
        setup: Setup,
        scenario: Scenario,
        seeds: Option<usize>,
        variants: Option<&[String]>,
    ) -> Result<Manifest, ExperimentError> {
        let mut spec = budget.spec();
        if let Some(vs) = variants {
            let known = self::variants();
            if vs.is_empty() {
                return Err(ExperimentError::Invalid {
                    what: format!("--variants: give at least one of {}", known.join(", ")),
                });
            }
            let mut kept: Vec<String> = Vec::new();
            for v in vs {
                if !known.contains(&v.as_str()) {
                    return Err(ExperimentError::Invalid {
                        what: format!("--variants {v}: allowed {}", known.join(", ")),
                    });
                }
                if !kept.contains(v) {
                    kept.push(v.clone());
                }
            }
            spec.variants = Some(kept);
        }
        if let Some(k) = seeds {
            if !(1..=100).contains(&k) {
                return Err(ExperimentError::Invalid {
                    what: format!("--seeds {k}: allowed 1..=100"),
                });
            }
            spec.seeds = k;
            spec.sweep_seeds = spec.sweep_seeds.min(k);
        }
        scenario.validate().map_err(|e| ExperimentError::Invalid {
            what: e.to_string(),
        })?;
        let cells = grid(&spec);
        // every cell's config and scenario is valid before anything runs
        for c in &cells {
            let cfg = cell_config(&c.variant, c.seed, &spec, setup)?;
            cfg.validate().map_err(|e| ExperimentError::Invalid {
                what: format!("cell {}: {e}", c.id()),
            })?;
            cell_scenario(&scenario, setup, c.n)
                .validate()
                .map_err(|e| ExperimentError::Invalid {
                    what: format!("cell {}: {e}", c.id()),
                })?;
        }
        Ok(Manifest {
            budget,
            setup,
            spec,
            scenario,
            cells,
        })
    }

    /// Writes `DIR/experiment.json`, or checks that the one there is this
    /// grid (a resumed experiment).
    pub fn open(&self, dir: &Path) -> Result<(), ExperimentError> {
        let path = dir.join("experiment.json");
        if path.exists() {
            let found = Manifest::read(dir)?;
            if found != *self {
                return Err(ExperimentError::Mismatch {
                    dir: dir.to_owned(),
                    found: format!(
                        "{:?}/{:?} ({} seeds{}, {} cells)",
                        found.budget,
                        found.setup,
                        found.spec.seeds,
                        match &found.spec.variants {
                            Some(vs) => format!(" of {}", vs.join(",")),
                            None => String::new(),
                        },
                        found.cells.len()
                    )
                    .to_lowercase(),
                });
            }
            return Ok(());
        }
        std::fs::create_dir_all(dir.join("runs")).map_err(|e| io_err(dir, e))?;
        let text = serde_json::to_string_pretty(self).expect("a manifest serialises");
        std::fs::write(&path, text).map_err(|e| io_err(&path, e))
    }

    /// Reads `DIR/experiment.json`.
    pub fn read(dir: &Path) -> Result<Manifest, ExperimentError> {
        let path = dir.join("experiment.json");
        let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
        serde_json::from_str(&text).map_err(|e| io_err(&path, e))
    }

    /// The cells of the grid in `dir` without a result yet, in order.
    pub fn unfinished(&self, dir: &Path) -> Vec<&Cell> {
        self.cells
            .iter()
            .filter(|c| cell_state(dir, c) != CellState::Finished)
            .collect()
    }

    /// The run directory of `cell`.
    pub fn cell_dir(dir: &Path, cell: &Cell) -> PathBuf {
        dir.join("runs").join(cell.id())
    }
}

/// Where a cell stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellState {
    /// `final.json` is there.
    Finished,
    /// A checkpoint is there: training resumes from it.
    Started,
    /// Nothing yet.
    New,
}

/// The state of `cell` in `dir`.
pub fn cell_state(dir: &Path, cell: &Cell) -> CellState {
    let d = Manifest::cell_dir(dir, cell);
    if d.join("final.json").is_file() {
        CellState::Finished
    } else if d.join("checkpoint.bin").is_file() {
        CellState::Started
    } else {
        CellState::New
    }
}

/// Reads a finished cell's `final.json`.
pub fn read_result(dir: &Path, cell: &Cell) -> Result<CellResult, ExperimentError> {
    let path = Manifest::cell_dir(dir, cell).join("final.json");
    let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
    serde_json::from_str(&text).map_err(|e| io_err(&path, e))
}

/// Writes `cdir/final.json` through a temporary file and a rename, so that
/// a cell is never seen finished with half a result.
fn write_result(cdir: &Path, result: &CellResult) -> Result<(), ExperimentError> {
    let path = cdir.join("final.json");
    let tmp = cdir.join("final.json.tmp");
    let text = serde_json::to_string_pretty(result).expect("a result serialises");
    std::fs::write(&tmp, text).map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))
}

/// Trains `cell` to the end (resuming its checkpoint if there is one),
/// measures its `policy.bin` through the kernel and writes `final.json`;
/// the checkpoint (replay buffer included) is removed once the result is
/// written unless `keep_checkpoint`. `tick` is called after every episode.
pub fn run_cell(
    dir: &Path,
    m: &Manifest,
    cell: &Cell,
    keep_checkpoint: bool,
    tick: impl FnMut(),
) -> Result<CellResult, ExperimentError> {
    run_cell_until(dir, m, cell, keep_checkpoint, &AtomicBool::new(false), tick)
}

/// [`run_cell`], stopping at the next episode boundary once `stop` is set:
/// the checkpoint is written there and [`ExperimentError::Interrupted`]
/// returned, so that the next run of the cell resumes exactly where this
/// one stopped (what a Slurm task does at its time limit or when
/// preempted: `slurm.sh` forwards the signal).
pub fn run_cell_until(
    dir: &Path,
    m: &Manifest,
    cell: &Cell,
    keep_checkpoint: bool,
    stop: &AtomicBool,
    mut tick: impl FnMut(),
) -> Result<CellResult, ExperimentError> {
    let wrap = |error: TrainError| ExperimentError::Cell {
        cell: cell.id(),
        error,
    };
    let cdir = Manifest::cell_dir(dir, cell);
    let mut t = match cell_state(dir, cell) {
        CellState::Finished => return read_result(dir, cell),
        CellState::Started => Trainer::resume(&cdir, None, None).map_err(wrap)?,
        CellState::New => {
            let cfg = cell_config(&cell.variant, cell.seed, &m.spec, m.setup)?;
            Trainer::new(cfg, cell_scenario(&m.scenario, m.setup, cell.n), &cdir).map_err(wrap)?
        }
    };
    while !t.finished() {
        if stop.load(Ordering::Relaxed) {
            t.checkpoint().map_err(wrap)?;
            return Err(ExperimentError::Interrupted {
                cell: cell.id(),
                episodes: t.ck.episodes_done,
                total: t.ck.config.episodes,
            });
        }
        t.episode().map_err(wrap)?;
        tick();
    }
    let result = measure(&cdir, cell, &t.ck, m.spec.final_episodes)?;
    write_result(&cdir, &result)?;
    if !keep_checkpoint {
        let ck = cdir.join("checkpoint.bin");
        std::fs::remove_file(&ck).map_err(|e| io_err(&ck, e))?;
    }
    Ok(result)
}

/// The final evaluation of a trained cell: `policy.bin` read back from
/// disk, run through the kernel for `episodes` episodes from
/// [`FINAL_SEED`].
fn measure(
    cdir: &Path,
    cell: &Cell,
    ck: &Checkpoint,
    episodes: usize,
) -> Result<CellResult, ExperimentError> {
    let mean = measure_policy(cdir, cell, &ck.scenario, episodes)?;
    Ok(CellResult {
        cell: cell.clone(),
        episodes: ck.episodes_done,
        steps: ck.steps,
        train_wall_s: ck.wall_s,
        eval_episodes: episodes,
        mean,
    })
}

/// The final evaluation of the cell's `policy.bin` in `cdir` on `scenario`:
/// `episodes` episodes from [`FINAL_SEED`] through the kernel.
fn measure_policy(
    cdir: &Path,
    cell: &Cell,
    scenario: &Scenario,
    episodes: usize,
) -> Result<FinalMetrics, ExperimentError> {
    let path = cdir.join("policy.bin");
    let blob = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
    let wrap = |error: TrainError| ExperimentError::Cell {
        cell: cell.id(),
        error,
    };
    let mut p = KernelPolicy::new(&blob, scenario).map_err(|e| wrap(e.into()))?;
    let e = evaluate(scenario, &cell.id(), &mut p, episodes, FINAL_SEED, || {})
        .map_err(|e| wrap(e.into()))?;
    Ok(FinalMetrics::of(&e.episodes))
}

/// Measures a finished cell's `policy.bin` again, as [`run_cell`] does, and
/// rewrites its `final.json` with every measure this build records (a cell
/// written by an older build lacks the operator's); the training figures
/// (episodes, steps, wall time) are kept. `Ok(false)` where the cell is not
/// finished. Training is deterministic, so a cell copied from another
/// experiment of the same budget, setup and seed is this cell.
pub fn remeasure(dir: &Path, m: &Manifest, cell: &Cell) -> Result<bool, ExperimentError> {
    if cell_state(dir, cell) != CellState::Finished {
        return Ok(false);
    }
    let old = read_result(dir, cell)?;
    let cdir = Manifest::cell_dir(dir, cell);
    let scenario = cell_scenario(&m.scenario, m.setup, cell.n);
    let mean = measure_policy(&cdir, cell, &scenario, m.spec.final_episodes)?;
    let result = CellResult {
        eval_episodes: m.spec.final_episodes,
        mean,
        ..old
    };
    write_result(&cdir, &result)?;
    Ok(true)
}

/// Runs every unfinished cell of `m` in `dir` on `jobs` worker threads,
/// longest first. `done(result, finished, total)` is called as each cell
/// finishes; `tick` after every training episode of any cell.
pub fn run_grid(
    dir: &Path,
    m: &Manifest,
    jobs: usize,
    keep_checkpoints: bool,
    tick: &(dyn Fn() + Sync),
    done: &(dyn Fn(&CellResult, usize, usize) + Sync),
) -> Result<(), ExperimentError> {
    if jobs == 0 {
        return Err(ExperimentError::Invalid {
            what: "--jobs 0: allowed 1 or more".into(),
        });
    }
    let todo = m.unfinished(dir);
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(m.cells.len() - todo.len());
    let first_error: Mutex<Option<ExperimentError>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..jobs.min(todo.len()) {
            s.spawn(|| loop {
                if first_error.lock().map(|e| e.is_some()).unwrap_or(true) {
                    return;
                }
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(cell) = todo.get(i) else { return };
                match run_cell(dir, m, cell, keep_checkpoints, tick) {
                    Ok(r) => {
                        let k = finished.fetch_add(1, Ordering::SeqCst) + 1;
                        done(&r, k, m.cells.len());
                    }
                    Err(e) => {
                        if let Ok(mut slot) = first_error.lock() {
                            slot.get_or_insert(e);
                        }
                        return;
                    }
                }
            });
        }
    });
    match first_error.into_inner() {
        Ok(Some(e)) => Err(e),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_has_every_figure_once() {
        let spec = Budget::Standard.spec();
        let cells = grid(&spec);
        // 5 algorithms x 3 seeds + 3 new ablation variants x 3 seeds
        // + 3 more N x 5 algorithms x 1 seed
        assert_eq!(cells.len(), 15 + 9 + 15);
        let ids: std::collections::HashSet<String> = cells.iter().map(Cell::id).collect();
        assert_eq!(ids.len(), cells.len());
        for v in ALGORITHMS.iter().chain(&ABLATION) {
            for seed in 0..3 {
                assert!(ids.contains(&format!("n20-{v}-s{seed}")), "{v} {seed}");
            }
        }
        for n in SWEEP_N {
            for v in ALGORITHMS {
                assert!(ids.contains(&format!("n{n}-{v}-s0")));
            }
        }
        // TQC's cells, the dearest, lead
        assert_eq!(cells[0].variant, "tqc");
        let full = grid(&Budget::Full.spec());
        assert_eq!(full.len(), 5 * 5 + 3 * 5 + 3 * 5 * 5);
    }

    #[test]
    fn variants_map_to_configs() {
        let spec = Budget::Smoke.spec();
        let c = cell_config("sac+pfam", 2, &spec, Setup::Recipe).unwrap();
        assert_eq!(c.name(), "sac+pfam");
        assert_eq!((c.seed, c.episodes, c.threads), (2, 4, 1));
        assert_eq!(c.warmup, Warmup::Tour);
        assert_eq!(
            cell_config("sac-ppv", 0, &spec, Setup::Paper)
                .unwrap()
                .name(),
            "sac-ppv"
        );
        for v in ALGORITHMS.iter().chain(&ABLATION) {
            let c = cell_config(v, 0, &spec, Setup::Recipe).unwrap();
            assert_eq!(c.name(), *v);
            c.validate().unwrap();
        }
        let ppo = cell_config("ppo", 0, &spec, Setup::Recipe).unwrap();
        assert_eq!(ppo.warmup, Warmup::Uniform);
        assert!(cell_config("td3+pfam", 0, &spec, Setup::Recipe).is_err());
        assert!(cell_config("dqn", 0, &spec, Setup::Recipe).is_err());
    }

    #[test]
    fn cell_scenarios_redraw_for_n() {
        let base = Scenario::default();
        let s = cell_scenario(&base, Setup::Recipe, 40);
        assert_eq!((s.n_sensors, s.observation), (40, ObservationMode::Ego));
        s.validate().unwrap();
        let p = cell_scenario(&base, Setup::Paper, 20);
        assert_eq!(p, base);
    }

    #[test]
    fn variants_keep_part_of_the_grid_at_more_seeds() {
        let vs = ["sac".to_string(), "sac-ppv".into(), "sac".into()];
        let m = Manifest::new(
            Budget::Standard,
            Setup::Paper,
            Scenario::default(),
            Some(10),
            Some(&vs),
        )
        .unwrap();
        // duplicates dropped; 2 variants x 10 seeds, all at N = 20, SAC-PPV (dearer) first
        assert_eq!(m.cells.len(), 20);
        assert!(m.cells.iter().all(|c| c.n == MAIN_N));
        assert!(m.cells[..10].iter().all(|c| c.variant == "sac-ppv"));
        let seeds: Vec<u64> = m.cells[10..].iter().map(|c| c.seed).collect();
        assert_eq!(seeds, (0..10).collect::<Vec<_>>());
        assert_eq!(
            m.spec.variants.as_deref(),
            Some(&["sac".to_string(), "sac-ppv".into()][..])
        );
        // the whole grid's manifest has no `variants` key (older ones still read)
        let whole = Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            Scenario::default(),
            None,
            None,
        )
        .unwrap();
        let json = serde_json::to_string(&whole).unwrap();
        assert!(!json.contains("variants"));
        assert_eq!(serde_json::from_str::<Manifest>(&json).unwrap(), whole);
        // a subset in a directory of another subset is refused by name
        let dir = std::env::temp_dir().join(format!("aerocharge-var-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        m.open(&dir).unwrap();
        let other = Manifest::new(
            Budget::Standard,
            Setup::Paper,
            Scenario::default(),
            Some(10),
            Some(&["sac".to_string()]),
        )
        .unwrap();
        let e = other.open(&dir).unwrap_err().to_string();
        assert!(e.contains("(10 seeds of sac,sac-ppv, 20 cells)"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
        for bad in [vec![], vec!["sac".to_string(), "dqn".into()]] {
            let e = Manifest::new(
                Budget::Smoke,
                Setup::Recipe,
                Scenario::default(),
                None,
                Some(&bad),
            )
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("--variants") && e.contains("sac-ppv, sac, td3"),
                "{e}"
            );
        }
    }

    #[test]
    fn manifest_refuses_another_grid_in_the_same_dir() {
        let dir = std::env::temp_dir().join(format!("aerocharge-exp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let m = Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            Scenario::default(),
            None,
            None,
        )
        .unwrap();
        m.open(&dir).unwrap();
        m.open(&dir).unwrap();
        let other = Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            Scenario::default(),
            Some(3),
            None,
        )
        .unwrap();
        let e = other.open(&dir).unwrap_err().to_string();
        assert!(e.contains("smoke/recipe (2 seeds"), "{e}");
        assert!(Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            Scenario::default(),
            Some(0),
            None
        )
        .is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    const METRIC_KEYS: [Metric; 12] = [
        Metric::F1,
        Metric::F2,
        Metric::F1OverF2,
        Metric::FinalJain,
        Metric::LostBits,
        Metric::EpisodeReturn,
        Metric::TotalDataBits,
        Metric::F1PerSlot,
        Metric::F1Cumulative,
        Metric::WorstShare,
        Metric::UnservedBls,
        Metric::BorderSlots,
    ];

    #[test]
    fn remeasure_restores_the_measures_an_older_build_did_not_record() {
        let root = std::env::temp_dir().join(format!("aerocharge-rem-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let m = Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            Scenario::default(),
            None,
            None,
        )
        .unwrap();
        m.open(&root).unwrap();
        let cell = m.cells.last().unwrap();
        // not finished: nothing to measure
        assert!(!remeasure(&root, &m, cell).unwrap());
        let fresh = run_cell(&root, &m, cell, false, || {}).unwrap();
        // a final.json as an older build wrote it: no operator's measures
        let path = Manifest::cell_dir(&root, cell).join("final.json");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        for k in [
            "f1_cumulative",
            "worst_share",
            "unserved_bls",
            "border_slots",
        ] {
            v["mean"].as_object_mut().unwrap().remove(k);
        }
        std::fs::write(&path, v.to_string()).unwrap();
        assert!(read_result(&root, cell)
            .unwrap()
            .mean
            .f1_cumulative
            .is_nan());
        assert!(remeasure(&root, &m, cell).unwrap());
        let again = read_result(&root, cell).unwrap();
        // the training figures kept; the same policy measures the same (to
        // the last bits serde_json's float parsing reads back)
        assert_eq!(
            (
                &again.cell,
                again.episodes,
                again.steps,
                again.eval_episodes
            ),
            (
                &fresh.cell,
                fresh.episodes,
                fresh.steps,
                fresh.eval_episodes
            )
        );
        // a float read back from JSON may differ from the one written in its
        // last bit (serde_json's default parser): a wall time of 0.012133934 s
        // came back one ulp off
        let (wa, wb) = (again.train_wall_s, fresh.train_wall_s);
        assert!((wa - wb).abs() <= 1e-12 * wb.abs(), "{wa} vs {wb}");
        for k in METRIC_KEYS {
            let (a, b) = (again.mean.get(k), fresh.mean.get(k));
            assert!((a - b).abs() <= 1e-12 * b.abs(), "{k:?}: {a} vs {b}");
        }
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn an_interrupted_cell_resumes_with_nothing_lost_or_trained_twice() {
        // what a Slurm task killed at its time limit goes through: stopped
        // after episode 3 of 4 (past the 400 warm-up steps: the learner has
        // updated), checkpointed, run again; against the same cell run
        // straight through in another directory
        let root = std::env::temp_dir().join(format!("aerocharge-int-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let m = Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            Scenario::default(),
            None,
            None,
        )
        .unwrap();
        let cell = &m.cells[0];
        let (cut, whole) = (root.join("cut"), root.join("whole"));
        for d in [&cut, &whole] {
            m.open(d).unwrap();
        }
        let stop = AtomicBool::new(false);
        let mut episodes = 0;
        let e = run_cell_until(&cut, &m, cell, false, &stop, || {
            episodes += 1;
            if episodes == 3 {
                stop.store(true, Ordering::Relaxed);
            }
        })
        .unwrap_err();
        match e {
            ExperimentError::Interrupted {
                episodes, total, ..
            } => assert_eq!((episodes, total), (3, 4)),
            other => panic!("{other}"),
        }
        assert_eq!(cell_state(&cut, cell), CellState::Started);
        let mut resumed = 0;
        let a = run_cell(&cut, &m, cell, false, || resumed += 1).unwrap();
        assert_eq!(resumed, 1, "only the episode left is trained");
        let b = run_cell(&whole, &m, cell, false, || {}).unwrap();
        assert_eq!((a.episodes, a.steps), (b.episodes, b.steps));
        assert_eq!(a.mean.f1.to_bits(), b.mean.f1.to_bits());
        assert_eq!(a.mean.f2.to_bits(), b.mean.f2.to_bits());
        // every metrics.csv row but its wall-clock column
        let rows = |d: &Path| -> Vec<String> {
            std::fs::read_to_string(Manifest::cell_dir(d, cell).join("metrics.csv"))
                .unwrap()
                .lines()
                .map(|l| l.rsplit_once(',').map_or(l, |(a, _)| a).to_owned())
                .collect()
        };
        assert_eq!(rows(&cut), rows(&whole));
        assert_eq!(rows(&cut).len(), 5);
        let blob =
            |d: &Path| std::fs::read(Manifest::cell_dir(d, cell).join("policy.bin")).unwrap();
        assert_eq!(blob(&cut), blob(&whole));
        let _ = std::fs::remove_dir_all(&root);
    }
}
