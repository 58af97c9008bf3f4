//! The subcommands: one argument struct and one function each, over the
//! library. Nothing here computes what a library function could; a
//! function parses, calls, and prints.

use std::path::{Path, PathBuf};

use aerocharge_train::policy;
use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

mod bench;
mod es;
mod experiment;
mod fly;
mod run;
mod train;
mod view;

/// The command line.
#[derive(Parser)]
#[command(
    name = "aerocharge",
    version,
    about = "UAV wireless power transfer and data collection from batteryless sensors"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the effective scenario as TOML, every default included.
    Scenario(run::ScenarioArgs),
    /// Run one episode from an action CSV (header u1,u2,u3) and write a per-slot CSV.
    Trace(run::TraceArgs),
    /// Evaluate a policy over episodes and print mean and 95 % CI of each metric.
    Evaluate(run::EvaluateArgs),
    /// Train SAC-PPV, SAC or an ablation; writes a run directory (see README).
    Train(train::TrainArgs),
    /// Evolution strategies on a residual correction of the planner, scored on whole
    /// episodes' cumulative f1 (docs/learning.md, "Residual on the planner").
    Es(es::EsArgs),
    /// Post-training int8 quantization of a weight file, with its error report.
    Quantize(run::QuantizeArgs),
    /// What another exp and tanh in the kernel cost a policy against libm's: micromath's (core's
    /// fast-math feature, --against fast) or core's own exp (the default, --against horner).
    #[command(alias = "fast-math")]
    Math(run::MathArgs),
    /// Fly a policy over MAVLink: ArduPilot Copter (GUIDED) or PX4 (OFFBOARD).
    Bridge(fly::BridgeArgs),
    /// A SITL-style simulated vehicle that scores the flown trajectory.
    Sitl(fly::SitlArgs),
    /// Diagnose a SAC run: its critic against Monte-Carlo returns of the same states.
    Diagnose(run::DiagnoseArgs),
    /// What the scenario's f1 itself rewards: the best fixed hover point and
    /// the best loops over two and three points, by search over the layout.
    Optimum(run::OptimumArgs),
    /// A flight in the browser (replay of a trace, log, report, evaluation or run;
    /// two side by side), or as an animated GIF.
    View(view::ViewArgs),
    /// The paper's experiments: the grid of runs, its figures (Figs. 3-7) and tables.
    Experiment {
        #[command(subcommand)]
        what: experiment::ExperimentCommand,
    },
    /// Figures of single flights.
    Plot {
        #[command(subcommand)]
        what: experiment::PlotCommand,
    },
    /// Throughput benchmarks.
    Bench {
        #[command(subcommand)]
        what: bench::BenchCommand,
    },
}

/// Runs the command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Scenario(a) => run::scenario(a),
        Command::Trace(a) => run::trace(a),
        Command::Evaluate(a) => run::evaluate(a),
        Command::Train(a) => train::train(a),
        Command::Es(a) => es::es(a),
        Command::Quantize(a) => run::quantize(a),
        Command::Math(a) => run::math(a),
        Command::Bridge(a) => fly::bridge(a),
        Command::Sitl(a) => fly::sitl(a),
        Command::Diagnose(a) => run::diagnose(a),
        Command::Optimum(a) => run::optimum(a),
        Command::View(a) => view::view(a),
        Command::Experiment { what } => experiment::run(what),
        Command::Plot { what } => experiment::run_plot(what),
        Command::Bench { what } => bench::run(what),
    }
}

/// The weight file behind `--policy NAME`, or `None` for a baseline.
fn policy_blob(name: &str) -> Result<Option<Vec<u8>>> {
    if policy::baseline(name).is_some() {
        return Ok(None);
    }
    if !Path::new(name).is_file() {
        bail!(
            "--policy `{name}`: neither a baseline ({}) nor a weight file",
            policy::BASELINES.join(", ")
        );
    }
    Ok(Some(
        std::fs::read(name).with_context(|| format!("{name}: cannot read"))?,
    ))
}

/// The policy `name`: a baseline, or the kernel over `blob`.
fn load_policy<'a>(
    name: &str,
    blob: Option<&'a [u8]>,
    s: &aerocharge_core::Scenario,
) -> Result<Box<dyn policy::Policy + 'a>> {
    Ok(match blob {
        None => policy::baseline(name).expect("checked by policy_blob"),
        Some(b) => Box::new(
            aerocharge_train::export::KernelPolicy::new(b, s).with_context(|| name.to_owned())?,
        ),
    })
}

/// Reads a file, naming it in the error.
fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))
}

/// Writes `text` to stdout. A closed pipe (`aerocharge scenario | head`)
/// ends the program quietly, as it would a shell tool, instead of panicking.
fn emit(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        other => Ok(other?),
    }
}

/// [`emit`] with a newline.
fn emitln(line: &str) -> Result<()> {
    emit(&format!("{line}\n"))
}

/// A bar over `len` items called `what`.
fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {what} ({{per_sec}}, ETA {{eta}})"
        ))
        .expect("a valid template"),
    );
    bar
}

/// `A<sep>B` as two numbers, for `--flag`; errors name the flag and the
/// expected form.
fn parse_pair<T>(flag: &str, s: &str, sep: &str, form: &str) -> Result<(T, T)>
where
    T: std::str::FromStr,
    T::Err: std::error::Error + Send + Sync + 'static,
{
    let (a, b) = s
        .split_once(sep)
        .with_context(|| format!("{flag} `{s}`: expected {form}"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<T>()
            .with_context(|| format!("{flag} `{s}`: `{v}` is not a number"))
    };
    Ok((p(a)?, p(b)?))
}

/// `X,Y` in metres, for `--origin`.
fn parse_point(s: &str) -> Result<[f32; 2]> {
    let (x, y) = parse_pair("--origin", s, ",", "X,Y in metres")?;
    Ok([x, y])
}

/// `N,E,D` in metres, for `--home-ned`.
fn parse_ned(s: &str) -> Result<[f32; 3]> {
    let (n, ed) = s
        .split_once(',')
        .with_context(|| format!("--home-ned `{s}`: expected N,E,D in metres"))?;
    let (e, d) = parse_pair("--home-ned", ed, ",", "N,E,D in metres")?;
    let n = n
        .trim()
        .parse::<f32>()
        .with_context(|| format!("--home-ned `{s}`: `{n}` is not a number"))?;
    Ok([n, e, d])
}

/// Writes `value` as pretty JSON.
fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))
}

/// `--scenario FILE` or the defaults.
fn load_scenario(path: &Option<PathBuf>) -> Result<aerocharge_core::Scenario> {
    Ok(aerocharge_train::scenario_file::load(path.as_deref())?)
}
