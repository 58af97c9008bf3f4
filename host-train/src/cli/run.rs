//! `scenario`, `trace`, `evaluate`, `quantize` and `diagnose`: the
//! subcommands that run episodes of a scenario.

use std::path::{Path, PathBuf};

use aerocharge_train::{evaluate, export, layouts, scenario_file, trace, train};
use anyhow::{bail, Context, Result};
use clap::Args;

use super::{emit, emitln, load_policy, load_scenario, policy_blob, progress, read, write_json};

/// `scenario`.
#[derive(Args)]
pub struct ScenarioArgs {
    /// Scenario TOML (missing keys take docs/model.md's defaults).
    #[arg(long)]
    scenario: Option<PathBuf>,
}

/// Prints the effective scenario, the drawn BLS positions included.
pub fn scenario(a: ScenarioArgs) -> Result<()> {
    let s = load_scenario(&a.scenario)?;
    emit(&scenario_file::to_toml(&scenario_file::with_drawn_sensors(
        &s,
    )?))
}

/// `trace`.
#[derive(Args)]
pub struct TraceArgs {
    /// Scenario TOML.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Action CSV, one row per slot, values in [-1, 1].
    #[arg(long)]
    actions: PathBuf,
    /// Episode seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output CSV (default: stdout).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Replays an action CSV and writes the per-slot CSV.
pub fn trace(a: TraceArgs) -> Result<()> {
    let s = load_scenario(&a.scenario)?;
    let actions = trace::read_actions(&a.actions)?;
    let m = match &a.out {
        Some(path) => {
            let file = std::fs::File::create(path)
                .with_context(|| format!("{}: cannot create", path.display()))?;
            trace::run_trace(&s, &actions, a.seed, file, &a.actions, path)?
        }
        None => {
            let out = std::io::stdout().lock();
            trace::run_trace(&s, &actions, a.seed, out, &a.actions, Path::new("stdout"))?
        }
    };
    eprintln!("{} slots: {}", m.slots, evaluate::measures_line(&m));
    Ok(())
}

/// `evaluate`.
#[derive(Args)]
pub struct EvaluateArgs {
    /// Policy: tour, greedy, random, hover, or a weight file (policy.bin, policy-best.bin)
    /// run through the kernel. Several (`--policy A B ...`) are compared on the same seeds.
    #[arg(long, num_args = 1.., required = true)]
    policy: Vec<String>,
    /// Number of episodes (seeds seed, seed+1, ...).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Scenario TOML.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// First episode seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the summary and every episode as JSON, and beside it (E.tb/) every
    /// episode as TensorBoard events, one run per policy.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the first episode's per-slot CSV (the columns of `trace`).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Fly this many layouts instead of the scenario's one: BLSs drawn from
    /// placement seeds --layout-seed.., --episodes episodes on each; the
    /// first policy is paired with each other one layout by layout.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    layouts: Option<u64>,
    /// Placement seed of the first layout under --layouts (1 000 000..: the
    /// project's any-layout evaluation range, apart from tuning and training).
    #[arg(long, default_value_t = layouts::EVAL_LAYOUT_SEED, requires = "layouts")]
    layout_seed: u64,
}

/// Evaluates one policy, or compares several on the same seeds.
pub fn evaluate(a: EvaluateArgs) -> Result<()> {
    let s = load_scenario(&a.scenario)?;
    if a.policy.len() > 1 && a.trace.is_some() {
        bail!("--trace takes one --policy");
    }
    let episodes = a.episodes as usize;
    if let Some(layouts) = a.layouts {
        if a.trace.is_some() {
            bail!("--trace flies one episode: not with --layouts");
        }
        return evaluate_layouts(&s, &a, layouts as usize, episodes);
    }
    let mut all = Vec::new();
    for n in &a.policy {
        let blob = policy_blob(n)?;
        let mut p = load_policy(n, blob.as_deref(), &s)?;
        let bar = progress(a.episodes, "episodes");
        all.push(evaluate::evaluate(
            &s,
            n,
            p.as_mut(),
            episodes,
            a.seed,
            || bar.inc(1),
        )?);
        bar.finish_and_clear();
        if let Some(path) = &a.trace {
            let mut env = aerocharge_core::Env::new(s.clone())?;
            let text = evaluate::trace_episode(&mut env, p.as_mut(), a.seed)?;
            std::fs::write(path, text)
                .with_context(|| format!("{}: cannot write", path.display()))?;
        }
    }
    match all.as_slice() {
        [e] => emit(&e.table())?,
        _ => emit(&evaluate::compare(&all))?,
    }
    if let Some(path) = &a.out {
        // beside E.json: E.tb/<policy>/, one TensorBoard run per policy
        evaluate::write_tensorboard(&path.with_extension("tb"), &all)?;
    }
    match (a.out, all.as_slice()) {
        (Some(path), [e]) => write_json(&path, e),
        (Some(path), _) => write_json(&path, &all),
        (None, _) => Ok(()),
    }
}

/// `evaluate --layouts`: every policy across the same layouts, then the
/// first paired with each other one.
fn evaluate_layouts(
    s: &aerocharge_core::Scenario,
    a: &EvaluateArgs,
    layouts: usize,
    episodes: usize,
) -> Result<()> {
    let mut all = Vec::new();
    for n in &a.policy {
        let blob = policy_blob(n)?;
        let mut p = load_policy(n, blob.as_deref(), s)?;
        let bar = progress(layouts as u64, "layouts");
        let plan = layouts::LayoutPlan {
            layouts,
            layout_seed: a.layout_seed,
            episodes,
            seed: a.seed,
        };
        all.push(layouts::evaluate_layouts(s, n, p.as_mut(), plan, || {
            bar.inc(1)
        })?);
        bar.finish_and_clear();
    }
    let mut text = String::new();
    let mut pairs = Vec::new();
    for (i, e) in all.iter().enumerate() {
        match all.first().filter(|_| i > 0) {
            Some(first) => {
                let rows = layouts::paired(first, e).context("same layouts and seeds")?;
                text += &layouts::paired_table(first, e, &rows);
                pairs.push(rows);
            }
            None if all.len() == 1 => text += &e.table(),
            None => {}
        }
    }
    emit(&text)?;
    match &a.out {
        Some(path) => write_json(
            path,
            &serde_json::json!({ "evaluations": all, "paired_with_first": pairs }),
        ),
        None => Ok(()),
    }
}

/// How a kernel comparison (`quantize`, `fast-math`) is sized.
#[derive(Args)]
pub struct CompareArgs {
    /// Scenario TOML for the evaluation.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Random observations (and as many trajectory states) for the action-error report.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    samples: u64,
    /// Episodes for the f1 comparison.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
}

/// `quantize`.
#[derive(Args)]
pub struct QuantizeArgs {
    /// Float weight file (policy.bin).
    #[arg(long)]
    policy: PathBuf,
    /// Int8 weight file to write.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    compare: CompareArgs,
}

/// Quantizes a float blob and reports what it costs.
pub fn quantize(a: QuantizeArgs) -> Result<()> {
    let s = load_scenario(&a.compare.scenario)?;
    let blob = read(&a.policy)?;
    let q8 = export::quantize_blob(&blob).with_context(|| a.policy.display().to_string())?;
    std::fs::write(&a.out, &q8).with_context(|| format!("{}: cannot write", a.out.display()))?;
    let (samples, episodes) = (a.compare.samples as usize, a.compare.episodes as usize);
    let r = export::quantize_report(&blob, &q8, &s, samples, episodes)?;
    emitln(&format!(
        "{}: {} bytes (float {} bytes); action error over {samples} uniform observations: max {:.3e}, mean {:.3e}",
        a.out.display(),
        q8.len(),
        blob.len(),
        r.uniform_max,
        r.uniform_mean
    ))?;
    emitln(&format!(
        "action error along the float policy's trajectories ({samples} states): max {:.3e}, mean {:.3e}",
        r.trajectory_max, r.trajectory_mean
    ))?;
    emitln(&format!(
        "f1 over {episodes} episodes: float {:.1}, int8 {:.1} ({:+.2} %)",
        r.f1_reference,
        r.f1_other,
        r.f1_change_pct()
    ))
}

/// `math` (also spelt `fast-math`).
#[derive(Args)]
pub struct MathArgs {
    /// Weight file (float or int8).
    #[arg(long)]
    policy: PathBuf,
    /// Which exp and tanh to measure against libm's: micromath's (core's fast-math feature) or
    /// core's own exp (the default kernel's).
    #[arg(long, value_enum, default_value = "fast")]
    against: MathArg,
    #[command(flatten)]
    compare: CompareArgs,
    /// Write the report as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The `exp` and `tanh` a comparison measures against libm's.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum MathArg {
    /// micromath's `exp`, and `tanh` from it (core's `fast-math`).
    Fast,
    /// core's own `exp` (Cody-Waite and a degree-7 polynomial), libm's `tanh`: the default.
    Horner,
}

/// What another `exp` and `tanh` cost a policy against libm's.
pub fn math(a: MathArgs) -> Result<()> {
    let s = load_scenario(&a.compare.scenario)?;
    let blob = read(&a.policy)?;
    let (samples, episodes) = (a.compare.samples as usize, a.compare.episodes as usize);
    let (math, name) = match a.against {
        MathArg::Fast => (export::MathChoice::Fast, "fast-math"),
        MathArg::Horner => (export::MathChoice::Horner, "horner"),
    };
    let r = export::math_report(&blob, &s, math, samples, episodes)
        .with_context(|| a.policy.display().to_string())?;
    emitln(&format!(
        "{name} against libm, {}: action error over {samples} uniform observations: max {:.3e}, mean {:.3e}; \
         along the libm policy's trajectories: max {:.3e}, mean {:.3e}",
        a.policy.display(),
        r.uniform_max,
        r.uniform_mean,
        r.trajectory_max,
        r.trajectory_mean
    ))?;
    emitln(&format!(
        "f1 over {episodes} episodes: libm {:.1}, {name} {:.1} ({:+.3} %)",
        r.f1_reference,
        r.f1_other,
        r.f1_change_pct()
    ))?;
    match a.out {
        Some(p) => write_json(&p, &r),
        None => Ok(()),
    }
}

/// `diagnose`.
#[derive(Args)]
pub struct DiagnoseArgs {
    /// Run directory (its checkpoint.bin).
    #[arg(long)]
    run: PathBuf,
    /// Episodes flown with the exploring policy (evaluation seeds).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Width of the reported slot ranges.
    #[arg(long, default_value_t = 25)]
    bucket: u32,
    /// Write the report as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// A SAC run's critic against Monte-Carlo returns.
pub fn diagnose(a: DiagnoseArgs) -> Result<()> {
    let ck = train::Checkpoint::read(&a.run)?;
    let od = ck.scenario.observation_len();
    let Some(aerocharge_train::algo::Learner::Sac(mut sac)) =
        ck.config.learner(ck.learner.clone(), od)
    else {
        bail!("{}: diagnose reads SAC runs only", a.run.display());
    };
    let mut rng = aerocharge_core::rng::seeded(0xD1A6);
    let rep = aerocharge_train::diagnose::q_against_mc(
        &mut sac,
        &ck.scenario,
        a.episodes as usize,
        train::EVAL_SEED,
        ck.config.reward_scale,
        a.bucket,
        &mut rng,
    )?;
    emit(&rep.table())?;
    match a.out {
        Some(path) => write_json(&path, &rep),
        None => Ok(()),
    }
}

/// `optimum`.
#[derive(Args)]
pub struct OptimumArgs {
    /// Scenario TOML (its layout is searched).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Grid spacing of the hover points screened, m.
    #[arg(long, default_value_t = 20.0)]
    grid: f32,
    /// Best hover points kept as the loops' candidates.
    #[arg(long, default_value_t = 12, value_parser = clap::value_parser!(u64).range(2..=40))]
    keep: u64,
    /// Dwells of a loop at each point, slots.
    #[arg(long, value_delimiter = ',', default_value = "5,10,20,40")]
    dwells: Vec<u32>,
    /// Screening episodes per candidate.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..))]
    screen_episodes: u64,
    /// Final episodes of the winners (evaluation seeds 0..).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Write the result (every winner's full evaluation) as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The best fixed hover point and the best loops of two and three points
/// on the paper's per-slot `f1` (the scenario's `f1` reading).
pub fn optimum(a: OptimumArgs) -> Result<()> {
    let s = load_scenario(&a.scenario)?;
    if !(a.grid.is_finite() && a.grid >= 1.0) {
        bail!("--grid {}: must be at least 1 m", a.grid);
    }
    if a.dwells.is_empty() || a.dwells.contains(&0) {
        bail!("--dwells: give slots of at least 1, e.g. 5,10,20,40");
    }
    let cfg = aerocharge_train::optimum::SearchConfig {
        grid_m: a.grid,
        keep: a.keep as usize,
        dwells: a.dwells,
        screen_episodes: a.screen_episodes as usize,
        final_episodes: a.episodes as usize,
        metric: aerocharge_core::Metric::F1,
    };
    let nx = (s.area_width_m / cfg.grid_m).floor() as u64 + 1;
    let ny = (s.area_height_m / cfg.grid_m).floor() as u64 + 1;
    let k = cfg.keep as u64;
    let loops = (k * (k - 1) / 2 + k * (k - 1) * (k - 2) / 6) * cfg.dwells.len() as u64;
    let bar = progress(nx * ny + loops, "policies screened");
    let r = aerocharge_train::optimum::search(&s, &cfg, || bar.inc(1))?;
    bar.finish_and_clear();
    emitln(&format!(
        "{} hover points and {} loops screened on {} episodes each; winners on {} episodes from seed 0 (mean, 95 % CI):",
        r.hover_points, r.loops, cfg.screen_episodes, cfg.final_episodes
    ))?;
    for f in &r.found {
        let m = |metric| {
            f.evaluation.get(metric).map_or("-".to_owned(), |s| {
                format!("{:.0} +- {:.0}", s.mean, s.ci95)
            })
        };
        let pts: Vec<String> = f
            .points
            .iter()
            .map(|p| format!("({:.0}, {:.0})", p[0], p[1]))
            .collect();
        emitln(&format!(
            "{:<10} {} dwell {:>3}: f1 {} | f1 per-slot {} | f1 cumulative {} | data {}",
            f.kind,
            pts.join(" "),
            f.dwell,
            m(aerocharge_core::Metric::F1),
            m(aerocharge_core::Metric::F1PerSlot),
            m(aerocharge_core::Metric::F1Cumulative),
            m(aerocharge_core::Metric::TotalDataBits),
        ))?;
    }
    match a.out {
        Some(path) => write_json(&path, &r),
        None => Ok(()),
    }
}
