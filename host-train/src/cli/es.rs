//! `es`: evolution strategies on a residual correction of the planner
//! (`aerocharge_train::es`), fresh or resumed.

use std::path::PathBuf;

use aerocharge_train::es::{EsConfig, EsRun};
use anyhow::{bail, Result};
use clap::Args;

use super::{emitln, load_scenario, progress};

/// `es`.
#[derive(Args)]
pub struct EsArgs {
    /// Scenario TOML.
    #[arg(long, conflicts_with = "resume")]
    scenario: Option<PathBuf>,
    /// Iterations [400]; with --resume, the new total.
    #[arg(long)]
    iterations: Option<usize>,
    /// The correction's scale rho, in (0, 2] [0.3].
    #[arg(long, conflicts_with = "resume")]
    rho: Option<f64>,
    /// Hidden width [16].
    #[arg(long, conflicts_with = "resume")]
    hidden: Option<usize>,
    /// Training episodes per candidate [16].
    #[arg(long, conflicts_with = "resume")]
    episodes: Option<usize>,
    /// Candidates per iteration, even [32].
    #[arg(long, conflicts_with = "resume")]
    population: Option<usize>,
    /// Perturbation scale sigma [0.1].
    #[arg(long, conflicts_with = "resume")]
    sigma: Option<f64>,
    /// Adam's step size [0.03].
    #[arg(long, conflicts_with = "resume")]
    lr: Option<f64>,
    /// Seed of the initial network and the noise [229].
    #[arg(long, conflicts_with = "resume")]
    seed: Option<u64>,
    /// Validate the centre every N iterations, 0 never [10]; the best
    /// qualifying one is policy-best.bin.
    #[arg(long, conflicts_with = "resume")]
    validate_every: Option<usize>,
    /// Validation episodes [50].
    #[arg(long, conflicts_with = "resume")]
    validation_episodes: Option<usize>,
    /// Fair bits off an episode's score per border slot [0].
    #[arg(long, conflicts_with = "resume")]
    border_cost: Option<f64>,
    /// Run directory.
    #[arg(long, required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// The correction's third output sets the planner's dwell (its leave
    /// fraction times 4^u, 1/4 to 4) instead of correcting its power: a
    /// format-version-3 blob (docs/learning.md, "Learned dwell")
    #[arg(long)]
    dwell: bool,
    /// Weight of the total data in the fitness (f1 + w data - border cost);
    /// above 0 a validated centre must also collect the planner's data [0]
    #[arg(long)]
    data_weight: Option<f64>,
    /// Above 0, score a candidate by its soft share of episodes won against
    /// the planner, mean tanh((F - F_planner) / S), instead of its mean
    /// fitness [0]
    #[arg(long, conflicts_with = "resume")]
    win_scale: Option<f64>,
    /// Continue the run in DIR from its checkpoint.
    #[arg(long, conflicts_with = "out")]
    resume: Option<PathBuf>,
}

/// Runs the iterations left behind a bar, then names the result.
pub fn es(a: EsArgs) -> Result<()> {
    let (mut run, dir) = match (a.resume, a.out) {
        (Some(dir), _) => (EsRun::resume(&dir, a.iterations)?, dir),
        (None, Some(dir)) => {
            let d = EsConfig::default();
            let cfg = EsConfig {
                iterations: a.iterations.unwrap_or(d.iterations),
                rho: a.rho.unwrap_or(d.rho),
                hidden: a.hidden.unwrap_or(d.hidden),
                episodes: a.episodes.unwrap_or(d.episodes),
                population: a.population.unwrap_or(d.population),
                sigma: a.sigma.unwrap_or(d.sigma),
                lr: a.lr.unwrap_or(d.lr),
                seed: a.seed.unwrap_or(d.seed),
                validate_every: a.validate_every.unwrap_or(d.validate_every),
                validation_episodes: a.validation_episodes.unwrap_or(d.validation_episodes),
                border_cost: a.border_cost.unwrap_or(d.border_cost),
                dwell: a.dwell,
                data_weight: a.data_weight.unwrap_or(d.data_weight),
                win_scale: a.win_scale.unwrap_or(d.win_scale),
            };
            (EsRun::new(cfg, load_scenario(&a.scenario)?, &dir)?, dir)
        }
        (None, None) => bail!("give --out DIR or --resume DIR"),
    };
    let bar = progress(run.st.config.iterations as u64, "iterations");
    bar.set_position(run.st.iteration as u64);
    let mut last = None;
    while !run.finished() {
        let log = run.iteration()?;
        bar.inc(1);
        last = Some(log);
    }
    bar.finish_and_clear();
    if let Some(l) = last {
        emitln(&format!(
            "iteration {}: centre {:.1}, planner {:.1} on the same {} episodes ({:+.2} %)",
            l.iteration,
            l.centre,
            l.planner,
            run.st.config.episodes,
            100.0 * (l.centre / l.planner - 1.0)
        ))?;
    }
    emitln(&format!(
        "{}: the final centre, a residual of rho {} on the planner (`aerocharge evaluate --policy` flies it)",
        dir.join("policy.bin").display(),
        run.st.config.rho,
    ))?;
    match run.best_blob()? {
        Some((it, _)) => emitln(&format!(
            "{}: the best validated centre (after {it} iterations; validation.csv)",
            dir.join("policy-best.bin").display()
        )),
        None => emitln("no validated centre qualified (validation.csv): no policy-best.bin"),
    }
}
