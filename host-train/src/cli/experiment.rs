//! `aerocharge experiment ...` and `aerocharge plot ...`: argument structs
//! and one function per subcommand over [`aerocharge_train::experiment`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use aerocharge_train::experiment::{
    self, collect, figures, slurm, Budget, CellResult, Manifest, Setup,
};
use aerocharge_train::{bench, plot, scenario_file, track};
use anyhow::{bail, Context, Result};
use clap::Subcommand;

/// What `experiment` does.
#[derive(Subcommand)]
pub enum ExperimentCommand {
    /// Run the paper's grid (Figs. 3-7 and the table) into DIR, resuming what is there.
    Paper {
        /// smoke (minutes), standard (a session on two cores) or full (the paper's grid).
        #[arg(long, value_enum)]
        budget: Budget,
        /// recipe (ego observation, slot-ratio reward, tour warm-up) or paper (the MDP as specified).
        #[arg(long, value_enum, default_value = "recipe")]
        setup: Setup,
        /// Cells trained at once (one core each).
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Seeds per cell of Figs. 3, 4 and 6 (default: the budget's).
        #[arg(long)]
        seeds: Option<usize>,
        /// Base scenario TOML (its n_sensors is set per cell).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Write DIR/slurm.sh (one array task per cell) instead of training here.
        #[arg(long, value_enum)]
        emit: Option<Emit>,
        /// Keep each finished cell's checkpoint.bin (its replay buffer: tens of MB).
        #[arg(long)]
        keep_checkpoints: bool,
        /// Experiment directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Train and measure one cell of the grid in DIR (what a Slurm array task runs).
    Cell {
        /// Experiment directory (its experiment.json).
        #[arg(long)]
        dir: PathBuf,
        /// Cell index, 0-based, in experiment.json's order.
        #[arg(long)]
        index: usize,
        /// Keep the cell's checkpoint.bin when it is done.
        #[arg(long)]
        keep_checkpoints: bool,
    },
    /// Redraw the figures and tables from the cells finished so far.
    Plot {
        /// Experiment directory.
        dir: PathBuf,
    },
    /// Merge every cell (all must be finished) and draw everything.
    Collect {
        /// Experiment directory.
        dir: PathBuf,
    },
}

/// What `--emit` writes.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Emit {
    /// A Slurm job-array script.
    Slurm,
}

/// What `plot` draws.
#[derive(Subcommand)]
pub enum PlotCommand {
    /// A flown path over the BLS field: a policy's evaluation episode, a SITL
    /// report (`sitl --out`) or a bridge log (`bridge --log`).
    Trajectory {
        /// A baseline (tour, greedy, ...) or a weight file, flown for one episode.
        #[arg(long, required_unless_present = "track", conflicts_with = "track")]
        policy: Option<String>,
        /// A SITL report (.json) or a bridge log (.csv).
        #[arg(long)]
        track: Option<PathBuf>,
        /// Scenario TOML (the field and the area).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Episode seed (for a bridge log: the bridge's --seed).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output stem: writes STEM.png and STEM.svg.
        #[arg(long)]
        out: PathBuf,
    },
}

/// A bar over training episodes, with a message slot (`train` and
/// `experiment`).
pub fn episode_bar(len: u64) -> indicatif::ProgressBar {
    let b = indicatif::ProgressBar::new(len);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} episodes ({per_sec}, ETA {eta}) {msg}",
        )
        .expect("a valid template"),
    );
    b
}

/// One line above the bar, or on stderr where the bar is hidden (a log).
fn say(b: &indicatif::ProgressBar, line: &str) {
    if b.is_hidden() {
        eprintln!("{line}");
    } else {
        b.println(line);
    }
}

/// Every 60 s until `stop`: episodes done, their rate and the time left.
fn heartbeat(b: &indicatif::ProgressBar, stop: &std::sync::atomic::AtomicBool, start: Instant) {
    let mut last = Instant::now();
    while !stop.load(std::sync::atomic::Ordering::SeqCst) {
        std::thread::sleep(std::time::Duration::from_millis(200));
        if last.elapsed().as_secs() < 60 {
            continue;
        }
        last = Instant::now();
        let (done, total) = (b.position(), b.length().unwrap_or(0));
        let t = start.elapsed().as_secs_f64();
        let rate = done as f64 / t.max(1e-9);
        let left = if rate > 0.0 {
            format!("{:.0} min left", (total - done) as f64 / rate / 60.0)
        } else {
            "time left unknown".into()
        };
        eprintln!(
            "{done}/{total} episodes after {:.0} min ({rate:.1} episodes/s), {left}",
            t / 60.0
        );
    }
}

fn cell_line(r: &CellResult, k: usize, total: usize) -> String {
    format!(
        "[{k}/{total}] {}: {} episodes in {:.0} s; f1 {:.0} bit, f2 {:.0} J",
        r.cell.id(),
        r.episodes,
        r.train_wall_s,
        r.mean.f1,
        r.mean.f2
    )
}

/// Runs `experiment ...`.
pub fn run(cmd: ExperimentCommand) -> Result<()> {
    match cmd {
        ExperimentCommand::Paper {
            budget,
            setup,
            jobs,
            seeds,
            scenario,
            emit,
            keep_checkpoints,
            out,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            let m = Manifest::new(budget, setup, s, seeds)?;
            m.open(&out)?;
            match emit {
                Some(Emit::Slurm) => emit_slurm(&m, &out)?,
                None => paper(&m, &out, jobs, keep_checkpoints)?,
            }
        }
        ExperimentCommand::Cell {
            dir,
            index,
            keep_checkpoints,
        } => {
            let m = Manifest::read(&dir)?;
            let Some(cell) = m.cells.get(index) else {
                bail!(
                    "--index {index}: allowed 0..={} ({} cells)",
                    m.cells.len() - 1,
                    m.cells.len()
                );
            };
            let b = episode_bar(m.spec.episodes as u64);
            let r = experiment::run_cell(&dir, &m, cell, keep_checkpoints, || b.inc(1))?;
            b.finish_and_clear();
            println!("{}", cell_line(&r, index + 1, m.cells.len()));
        }
        ExperimentCommand::Plot { dir } => draw(&dir, false)?,
        ExperimentCommand::Collect { dir } => draw(&dir, true)?,
    }
    Ok(())
}

/// Trains the grid's unfinished cells `jobs` at a time, then draws.
fn paper(m: &Manifest, out: &Path, jobs: usize, keep_checkpoints: bool) -> Result<()> {
    let start = Instant::now();
    let left = m.unfinished(out).len() as u64 * m.spec.episodes as u64;
    eprintln!(
        "{} cells ({:?} budget, {:?} setup) in {}: {} episodes to train on {jobs} job(s)",
        m.cells.len(),
        m.budget,
        m.setup,
        out.display(),
        left
    );
    let b = episode_bar(left);
    let tick = || b.inc(1);
    let done = |r: &CellResult, k: usize, total: usize| say(&b, &cell_line(r, k, total));
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| -> Result<()> {
        // off a terminal (a log file, a batch job) the bar is hidden:
        // a plain line every minute instead
        if b.is_hidden() {
            s.spawn(|| heartbeat(&b, &stop, start));
        }
        let r = experiment::run_grid(out, m, jobs, keep_checkpoints, &tick, &done);
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        Ok(r?)
    })?;
    b.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    draw(out, false)?;
    eprintln!("experiment wall time this call: {wall:.0} s");
    Ok(())
}

/// Tables and figures from `dir`; `strict` refuses an unfinished grid.
fn draw(dir: &Path, strict: bool) -> Result<()> {
    let c = collect::collect(dir)?;
    if strict && !c.missing.is_empty() {
        bail!(
            "{}: {} of {} cells not finished: {}",
            dir.display(),
            c.missing.len(),
            c.manifest.cells.len(),
            c.missing.join(", ")
        );
    }
    c.write_tables(dir)?;
    let files = figures::draw_all(&c, dir, dir)?;
    print!("{}", c.table_md());
    eprintln!(
        "{} cells finished of {}; wrote table.csv, table.md, cells.csv, results.json and {} figure files in {}",
        c.results.len(),
        c.manifest.cells.len(),
        files.len(),
        dir.display()
    );
    Ok(())
}

/// Measures each algorithm's single-core speed at the budget's width and
/// writes `DIR/slurm.sh`.
fn emit_slurm(m: &Manifest, dir: &Path) -> Result<()> {
    let mut speeds = Vec::new();
    for algo in experiment::ALGORITHMS {
        // PPO updates once per 2048-step rollout: time whole rollouts
        let episodes = if algo == "ppo" { 11 } else { 1 };
        let b = bench::train_steps(algo, &m.spec.hidden, episodes, 1)?;
        eprintln!(
            "{algo} {:?}: {:.1} env steps/s on one core",
            m.spec.hidden, b.steps_per_s
        );
        speeds.push((algo.to_owned(), b.steps_per_s));
    }
    let speed = slurm::Speed {
        steps_per_s: speeds,
    };
    let path = dir.join("slurm.sh");
    std::fs::create_dir_all(dir.join("slurm")).with_context(|| dir.display().to_string())?;
    std::fs::write(&path, slurm::script(m, dir, &speed))
        .with_context(|| format!("{}: cannot write", path.display()))?;
    println!(
        "wrote {} ({} array tasks); then: aerocharge experiment collect {}",
        path.display(),
        m.cells.len(),
        dir.display()
    );
    Ok(())
}

/// Runs `plot ...`.
pub fn run_plot(cmd: PlotCommand) -> Result<()> {
    match cmd {
        PlotCommand::Trajectory {
            policy: name,
            track: file,
            scenario,
            seed,
            out,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            let t = match (name, file) {
                (Some(n), _) => {
                    let blob = super::policy_blob(&n)?;
                    let mut p = super::load_policy(&n, blob.as_deref(), &s)?;
                    track::of_policy(&s, p.as_mut(), seed, &format!("{n}, episode seed {seed}"))?
                }
                (None, Some(f)) => {
                    let title = format!("flown: {}", f.display());
                    match f.extension().and_then(|e| e.to_str()) {
                        Some("json") => track::of_sitl_report(&s, &f, &title)?,
                        Some("csv") => track::of_bridge_log(&s, &f, seed, &title)?,
                        _ => bail!(
                            "--track {}: give a SITL report (.json) or a bridge log (.csv)",
                            f.display()
                        ),
                    }
                }
                (None, None) => bail!("give --policy or --track"),
            };
            let fig = plot::Trajectories {
                title: "Trajectory over the BLS field".into(),
                tracks: vec![t],
            };
            let files = plot::render(&out, &fig)?;
            println!("wrote {} and {}", files[0].display(), files[1].display());
        }
    }
    Ok(())
}
