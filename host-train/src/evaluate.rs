//! Evaluation: run a policy for K episodes and summarise the per-episode
//! metrics `docs/model.md` asks for (mean and 95 % confidence interval).
//!
//! Episode `k` uses seed `seed + k`, so two evaluations with the same seed
//! see the same arrivals and fades, and policies can be compared pairwise.

use aerocharge_core::{Env, EnvError, EpisodeMetrics, Metric, Scenario, ScenarioError};
use serde::Serialize;

use crate::policy::Policy;
use crate::stats::{summarize, Summary};

/// Why an evaluation stopped.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The policy produced an action the environment refused.
    #[error("episode {episode}, slot {slot}: {error}")]
    Step {
        /// Episode index.
        episode: usize,
        /// Slot about to run (1-based).
        slot: u32,
        /// The environment's refusal.
        error: EnvError,
    },
}

/// One episode's metrics with its seed (in JSON: `seed` beside every field
/// of [`EpisodeMetrics`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EpisodeRecord {
    /// Episode seed.
    pub seed: u64,
    /// What the environment measured.
    #[serde(flatten)]
    pub metrics: EpisodeMetrics,
}

impl EpisodeRecord {
    fn new(seed: u64, m: &EpisodeMetrics) -> Self {
        EpisodeRecord { seed, metrics: *m }
    }

    /// The value of `metric`, widened to `f64`.
    pub fn get(&self, metric: Metric) -> f64 {
        f64::from(self.metrics.get(metric))
    }
}

/// One episode's measures on one line: `f1` on both readings of fairness,
/// the data, how evenly it came, the energy and the border slots (a trace's
/// or a simulated flight's summary).
pub fn measures_line(m: &EpisodeMetrics) -> String {
    format!(
        "f1 {:.1} bit (per-slot {:.1}, cumulative {:.1}), data {:.1} of {:.1} bit generated ({:.1} %), \
         lost {:.1} bit, final Jain {:.4}, worst share {:.4}, {} BLSs unserved, f2 {:.1} J, \
         f1/f2 {:.4} bit/J, {} border slots",
        m.f1,
        m.f1_per_slot,
        m.f1_cumulative,
        m.total_data_bits,
        m.generated_bits,
        100.0 * m.collected_fraction,
        m.lost_bits,
        m.final_jain,
        m.worst_share,
        m.unserved_bls,
        m.f2,
        m.f1_over_f2,
        m.border_slots
    )
}

/// A metric's summary over the episodes.
#[derive(Clone, Debug, Serialize)]
pub struct MetricSummary {
    /// The metric (serialised by its name).
    pub metric: Metric,
    /// Its statistics.
    #[serde(flatten)]
    pub summary: Summary,
}

/// An evaluation's result: every episode and the summaries.
#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    /// Policy name.
    pub policy: String,
    /// First episode seed.
    pub seed: u64,
    /// Summaries in [`Metric::EVALUATED`] order.
    pub summary: Vec<MetricSummary>,
    /// Per-episode records.
    pub episodes: Vec<EpisodeRecord>,
}

impl Evaluation {
    /// The summary of `metric`.
    pub fn get(&self, metric: Metric) -> Option<&Summary> {
        self.summary
            .iter()
            .find(|m| m.metric == metric)
            .map(|m| &m.summary)
    }

    /// A plain-text table: metric, mean, 95 % CI half-width, std, min, max.
    pub fn table(&self) -> String {
        let title = format!(
            "policy {} over {} episodes (seeds {}..{})",
            self.policy,
            self.episodes.len(),
            self.seed,
            self.seed + self.episodes.len() as u64,
        );
        summary_table(&title, &self.summary)
    }
}

/// `title`, then one line per summary: metric, mean, 95 % CI half-width,
/// std, min, max.
pub fn summary_table(title: &str, summary: &[MetricSummary]) -> String {
    let mut out = format!(
        "{title}\n{:<20} {:>14} {:>12} {:>12} {:>14} {:>14}\n",
        "metric", "mean", "+-95% CI", "std", "min", "max"
    );
    for m in summary {
        let s = &m.summary;
        out += &format!(
            "{:<20} {:>14.4} {:>12.4} {:>12.4} {:>14.4} {:>14.4}\n",
            m.metric.name(),
            s.mean,
            s.ci95,
            s.std,
            s.min,
            s.max
        );
    }
    out
}

/// Several evaluations on the same seeds as one table: metric, then each
/// policy's mean with its 95 % CI.
pub fn compare(evals: &[Evaluation]) -> String {
    let Some(first) = evals.first() else {
        return String::new();
    };
    let names: Vec<&str> = evals.iter().map(|e| e.policy.as_str()).collect();
    let width = names.iter().map(|n| n.len()).max().unwrap_or(0).max(26);
    let mut out = format!(
        "{} episodes, seeds {}..: {}\n{:<20}",
        first.episodes.len(),
        first.seed,
        names.join(" vs "),
        "metric"
    );
    for n in &names {
        out += &format!(" {n:>width$}");
    }
    out.push('\n');
    for m in &first.summary {
        out += &format!("{:<20}", m.metric.name());
        for e in evals {
            let cell = e.get(m.metric).map_or("-".to_owned(), |s| {
                format!("{:.4} +- {:.4}", s.mean, s.ci95)
            });
            out += &format!(" {cell:>width$}");
        }
        out.push('\n');
    }
    out
}

/// Runs one episode of `policy` from `env.reset(seed)` to the end.
pub fn run_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    seed: u64,
) -> Result<EpisodeMetrics, EnvError> {
    run_episode_with(env, policy, seed, |_| {})
}

/// [`run_episode`], calling `after_slot` with the environment after every
/// slot.
pub fn run_episode_with(
    env: &mut Env,
    policy: &mut dyn Policy,
    seed: u64,
    after_slot: impl FnMut(&Env),
) -> Result<EpisodeMetrics, EnvError> {
    play_slots(env, policy, seed, after_slot)?;
    env.score_bound();
    Ok(*env.metrics())
}

/// [`run_episode`] without the upper bound on the collectable data (a few
/// milliseconds an episode, ten times its slots): its measures but
/// `data_bound_bits` and `bound_fraction`. For loops that score many
/// episodes on `f1` alone ([`crate::es`]).
pub fn play_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    seed: u64,
) -> Result<EpisodeMetrics, EnvError> {
    play_slots(env, policy, seed, |_| {})?;
    Ok(*env.metrics())
}

/// The episode's slots from `env.reset(seed)`.
fn play_slots(
    env: &mut Env,
    policy: &mut dyn Policy,
    seed: u64,
    mut after_slot: impl FnMut(&Env),
) -> Result<(), EnvError> {
    env.reset(seed);
    policy.reset(env, seed);
    while !env.is_done() {
        let u = policy.act(env);
        env.step(u)?;
        after_slot(env);
    }
    Ok(())
}

/// Runs one episode of `policy` from `env.reset(seed)` and returns the
/// per-slot CSV ([`crate::trace::slot_header`] and one row per slot).
pub fn trace_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    seed: u64,
) -> Result<String, EnvError> {
    let n = env.scenario().n_sensors;
    let mut text = crate::trace::slot_header(n) + "\n";
    run_episode_with(env, policy, seed, |e| {
        text += &crate::trace::slot_row(e.last_slot(), n);
        text.push('\n');
    })?;
    Ok(text)
}

/// Evaluates `policy` for `episodes` episodes with seeds `seed..`; `tick` is
/// called after each episode (a progress bar, say).
pub fn evaluate(
    scenario: &Scenario,
    name: &str,
    policy: &mut dyn Policy,
    episodes: usize,
    seed: u64,
    mut tick: impl FnMut(),
) -> Result<Evaluation, EvalError> {
    let mut env = Env::new(scenario.clone())?;
    let mut records = Vec::with_capacity(episodes);
    for k in 0..episodes {
        let s = seed.wrapping_add(k as u64);
        let m = run_episode(&mut env, policy, s).map_err(|error| EvalError::Step {
            episode: k,
            slot: env.metrics().slots + 1,
            error,
        })?;
        records.push(EpisodeRecord::new(s, &m));
        tick();
    }
    let summary = Metric::EVALUATED
        .into_iter()
        .filter_map(|metric| {
            let xs: Vec<f64> = records.iter().map(|r| r.get(metric)).collect();
            summarize(&xs).map(|summary| MetricSummary { metric, summary })
        })
        .collect();
    Ok(Evaluation {
        policy: name.to_owned(),
        seed,
        summary,
        episodes: records,
    })
}

/// The folder name of a policy's events under [`write_tensorboard`]: its
/// name with every character but letters, digits, `-`, `_` and `.` as `_`
/// (`runs/a/policy.bin` is `runs_a_policy.bin`).
pub fn tb_run_name(policy: &str) -> String {
    policy
        .chars()
        .map(|c| match c {
            'a'..='z' | 'A'..='Z' | '0'..='9' | '-' | '_' | '.' => c,
            _ => '_',
        })
        .collect()
}

/// Writes each evaluation as TensorBoard events in `dir/<policy>/`
/// ([`tb_run_name`]): at step = episode seed, every measure of
/// [`Metric::EVALUATED`] as `evaluate/<name>`, so that TensorBoard overlays
/// the policies episode by episode. A folder of the same name is replaced.
pub fn write_tensorboard(
    dir: &std::path::Path,
    all: &[Evaluation],
) -> Result<(), crate::tensorboard::TbError> {
    for e in all {
        let d = dir.join(tb_run_name(&e.policy));
        let mut w = crate::tensorboard::EventWriter::resume(&d, 0)?;
        for r in &e.episodes {
            let scalars = Metric::EVALUATED
                .iter()
                .map(|m| (format!("evaluate/{}", m.name()), r.get(*m) as f32))
                .collect();
            w.scalars(r.seed as i64, scalars)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::baseline;

    fn eval(name: &str, episodes: usize) -> Evaluation {
        let mut p = baseline(name).unwrap();
        evaluate(&Scenario::default(), name, p.as_mut(), episodes, 0, || {}).unwrap()
    }

    #[test]
    fn deterministic_for_a_seed() {
        let a = eval("random", 3);
        let b = eval("random", 3);
        assert_eq!(a.episodes, b.episodes);
        assert_eq!(a.episodes.len(), 3);
        assert_eq!(a.episodes[2].seed, 2);
    }

    #[test]
    fn tour_beats_hover_and_random() {
        let tour = eval("tour", 5);
        let hover = eval("hover", 5);
        let random = eval("random", 5);
        let f1 = |e: &Evaluation| e.get(Metric::F1).unwrap().mean;
        assert!(
            f1(&tour) > 2.0 * f1(&random),
            "{} vs {}",
            f1(&tour),
            f1(&random)
        );
        assert!(f1(&tour) > f1(&hover));
        // every tour episode visits BLSs: the cumulative Jain's index is well above 1/N
        assert!(tour.get(Metric::FinalJain).unwrap().min > 0.3);
    }

    #[test]
    fn summary_matches_records() {
        let e = eval("greedy", 4);
        let mean_f2 = e.episodes.iter().map(|r| r.get(Metric::F2)).sum::<f64>() / 4.0;
        assert!((e.get(Metric::F2).unwrap().mean - mean_f2).abs() < 1e-9);
        assert!(e.table().lines().count() == 2 + Metric::EVALUATED.len());
    }
}
