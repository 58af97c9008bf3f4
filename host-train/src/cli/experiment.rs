//! `aerocharge experiment ...` and `aerocharge plot ...`: argument structs
//! and one function per subcommand over [`aerocharge_train::experiment`].

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Instant, SystemTime};

use aerocharge_train::experiment::{
    self, collect, figures, slurm, Budget, CellResult, Manifest, Setup,
};
use aerocharge_train::{bench, plot, scenario_file, track};
use anyhow::{bail, Context, Result};
use clap::Subcommand;

/// What `experiment` does.
// parsed once per process from the command line: the size of `Paper`'s
// options costs nothing worth an indirection
#[allow(clippy::large_enum_variant)]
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
        /// Only these variants, at N = 20 with `--seeds` seeds, comma-separated
        /// (`sac,sac-ppv`): part of the grid at more seeds. Default: the whole grid.
        #[arg(long, value_delimiter = ',')]
        variants: Option<Vec<String>>,
        /// Base scenario TOML (its n_sensors is set per cell).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Write DIR/slurm.sh (one array task per cell) instead of training here.
        #[arg(long, value_enum)]
        emit: Option<Emit>,
        #[command(flatten)]
        slurm: SlurmArgs,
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
    /// Measure every finished cell's policy again and rewrite its final.json
    /// with every measure this build records (cells from an older build).
    Remeasure {
        /// Experiment directory.
        dir: PathBuf,
    },
    /// Which cells are finished, running (a checkpoint written lately), stalled or not started.
    Status {
        /// Experiment directory.
        dir: PathBuf,
        /// A checkpoint older than this reads as stalled rather than running, s (the budget's
        /// checkpoint interval is a few episodes: seconds to minutes).
        #[arg(long, default_value_t = 600.0)]
        stale_s: f64,
    },
}

/// What `--emit slurm` asks of the cluster.
#[derive(clap::Args)]
pub struct SlurmArgs {
    /// Slurm partition (default: the cluster's).
    #[arg(long)]
    partition: Option<String>,
    /// Slurm account to charge (default: yours).
    #[arg(long)]
    account: Option<String>,
    /// Slurm quality of service (default: the cluster's).
    #[arg(long)]
    qos: Option<String>,
    /// Memory per task (a number with K, M, G or T).
    #[arg(long, default_value = "4G")]
    mem: String,
    /// At most this many array tasks at once.
    #[arg(long)]
    throttle: Option<usize>,
    /// Folder of the tasks' logs (default: DIR/slurm).
    #[arg(long)]
    log_dir: Option<PathBuf>,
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
            variants,
            scenario,
            emit,
            slurm,
            keep_checkpoints,
            out,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            let m = Manifest::new(budget, setup, s, seeds, variants.as_deref())?;
            let options = match emit {
                Some(Emit::Slurm) => Some(slurm_options(slurm, &out)?),
                None => None,
            };
            m.open(&out)?;
            match options {
                Some(o) => emit_slurm(&m, &out, &o)?,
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
            // SIGINT / SIGTERM (a cluster's time limit or preemption, which
            // slurm.sh forwards): checkpoint at the episode's end and exit
            // with status 75, resumable
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
                .context("cannot install the signal handler")?;
            let b = episode_bar(m.spec.episodes as u64);
            let r =
                experiment::run_cell_until(&dir, &m, cell, keep_checkpoints, &stop, || b.inc(1));
            b.finish_and_clear();
            let r = r?;
            println!("{}", cell_line(&r, index + 1, m.cells.len()));
        }
        ExperimentCommand::Status { dir, stale_s } => status(&dir, stale_s)?,
        ExperimentCommand::Remeasure { dir } => {
            let m = Manifest::read(&dir)?;
            let b = episode_bar(m.cells.len() as u64);
            let mut done = 0;
            for c in &m.cells {
                if experiment::remeasure(&dir, &m, c)? {
                    done += 1;
                }
                b.inc(1);
            }
            b.finish_and_clear();
            eprintln!("{done} finished cells of {} measured again", m.cells.len());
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

/// The cluster options, with the running binary's absolute path (and the
/// experiment directory made absolute: the tasks start elsewhere).
fn slurm_options(a: SlurmArgs, out: &Path) -> Result<slurm::SlurmOptions> {
    let binary = std::env::current_exe()
        .and_then(|p| p.canonicalize())
        .context("cannot find this binary's path for the script")?;
    let o = slurm::SlurmOptions {
        partition: a.partition,
        account: a.account,
        qos: a.qos,
        mem: a.mem,
        throttle: a.throttle,
        log_dir: a.log_dir.map(|l| absolute(&l)),
        ..slurm::SlurmOptions::new(binary)
    };
    o.validate()?;
    // the script quotes DIR in single quotes
    if absolute(out)
        .to_str()
        .is_none_or(|s| s.contains(['\'', '\n']))
    {
        bail!("--out {}: allowed a path without quotes", out.display());
    }
    Ok(o)
}

/// `p` against the working directory when relative.
fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// `experiment status DIR`: one line per cell that is not finished, and
/// the counts.
fn status(dir: &Path, stale_s: f64) -> Result<()> {
    let m = Manifest::read(dir)?;
    let now = SystemTime::now();
    let (mut finished, mut running, mut stalled, mut new) = (0, 0, 0, 0);
    for (i, cell) in m.cells.iter().enumerate() {
        let cdir = Manifest::cell_dir(dir, cell);
        match experiment::cell_state(dir, cell) {
            experiment::CellState::Finished => finished += 1,
            experiment::CellState::New => {
                new += 1;
                println!("{i:4} {}: not started", cell.id());
            }
            experiment::CellState::Started => {
                let ck = cdir.join("checkpoint.bin");
                let age = std::fs::metadata(&ck)
                    .and_then(|md| md.modified())
                    .ok()
                    .and_then(|t| now.duration_since(t).ok())
                    .map_or(f64::INFINITY, |d| d.as_secs_f64());
                let done = std::fs::read_to_string(cdir.join("metrics.csv"))
                    .map_or(0, |t| t.lines().count().saturating_sub(1));
                let what = if age <= stale_s {
                    running += 1;
                    "running"
                } else {
                    stalled += 1;
                    "stalled"
                };
                println!(
                    "{i:4} {}: {what}, checkpoint {age:.0} s old, {done} of {} episodes",
                    cell.id(),
                    m.spec.episodes
                );
            }
        }
    }
    println!(
        "{} cells: {finished} finished, {running} running, {stalled} stalled (checkpoint older than \
         {stale_s:.0} s), {new} not started",
        m.cells.len()
    );
    Ok(())
}

/// Measures each algorithm's single-core speed at the budget's width and
/// writes `DIR/slurm.sh`.
fn emit_slurm(m: &Manifest, dir: &Path, o: &slurm::SlurmOptions) -> Result<()> {
    let dir = &absolute(dir);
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
    let log = o.log_dir.clone().unwrap_or_else(|| dir.join("slurm"));
    std::fs::create_dir_all(&log).with_context(|| log.display().to_string())?;
    std::fs::write(&path, slurm::script(m, dir, &speed, o))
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
