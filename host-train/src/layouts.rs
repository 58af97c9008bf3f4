//! `layouts`: a policy's measures across BLS layouts, the test of a policy
//! meant for any layout (issue 20, part 4; `docs/learning.md`, "Any
//! layout").
//!
//! Layout `l` (`l = 0..L`) is the scenario with its BLSs drawn from
//! placement seed `layout_seed + l` (uniform over the area, as
//! `placement_seed` draws them); each layout is flown for `K` episodes
//! (seeds `seed..seed + K`, the same on every layout). A layout's value of a
//! measure is the mean of its `K` episodes, so that "better on this layout"
//! compares expectations over arrivals and fades rather than single draws;
//! the summary over layouts is the mean and 95 % interval of those layout
//! means. Two policies flown on the same layouts and seeds are compared
//! per layout ([`paired`]): the mean difference with its 95 % interval and
//! the number of layouts on which the first is better.
//!
//! `1_000_000..` is the project's placement-seed range for any-layout
//! evaluations ([`EVAL_LAYOUT_SEED`]): the planner was tuned on 7001-7006
//! and training draws its layouts from episode seeds (`redraw_sensors`), a
//! stream apart.

use aerocharge_core::{Metric, Scenario};
use serde::Serialize;

use crate::evaluate::{evaluate, EvalError};
use crate::policy::Policy;
use crate::stats::{summarize, Summary};

/// First placement seed of the any-layout evaluations.
pub const EVAL_LAYOUT_SEED: u64 = 1_000_000;

/// One measure's value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MetricValue {
    /// The measure (serialised by its name).
    pub metric: Metric,
    /// Its value.
    pub value: f64,
}

/// One layout: its placement seed and the mean of each measure over its
/// episodes, in [`Metric::EVALUATED`] order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LayoutRecord {
    /// The layout's placement seed.
    pub placement_seed: u64,
    /// Mean over the layout's episodes.
    pub mean: Vec<MetricValue>,
}

impl LayoutRecord {
    /// The layout's mean of `metric`.
    pub fn get(&self, metric: Metric) -> Option<f64> {
        self.mean
            .iter()
            .find(|m| m.metric == metric)
            .map(|m| m.value)
    }
}

/// A policy across layouts.
#[derive(Clone, Debug, Serialize)]
pub struct LayoutEvaluation {
    /// Policy name.
    pub policy: String,
    /// Placement seed of the first layout.
    pub layout_seed: u64,
    /// First episode seed (of every layout).
    pub seed: u64,
    /// Episodes per layout `K`.
    pub episodes_per_layout: usize,
    /// Summaries of the layout means, in [`Metric::EVALUATED`] order.
    pub summary: Vec<crate::evaluate::MetricSummary>,
    /// Every layout.
    pub layouts: Vec<LayoutRecord>,
}

impl LayoutEvaluation {
    /// A plain-text table of the layout means: metric, mean, 95 % CI
    /// half-width, std, min, max over layouts.
    pub fn table(&self) -> String {
        let title = format!(
            "policy {} on {} layouts (placement seeds {}..), {} episodes each (seeds {}..): \
             layout means",
            self.policy,
            self.layouts.len(),
            self.layout_seed,
            self.episodes_per_layout,
            self.seed,
        );
        crate::evaluate::summary_table(&title, &self.summary)
    }
}

/// Why a layout evaluation did not run.
#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    /// The scenario fixes its layout.
    #[error(
        "the scenario lists its BLSs (`sensors`): an evaluation across layouts draws its own; \
         remove `sensors`"
    )]
    FixedLayout,
    /// No layouts or no episodes asked for.
    #[error("an evaluation across layouts needs at least 1 layout and 1 episode per layout")]
    Empty,
    /// An episode failed.
    #[error("layout {placement_seed}: {error}")]
    Episode {
        /// The layout's placement seed.
        placement_seed: u64,
        /// What failed.
        error: EvalError,
    },
}

/// The scenario of layout `placement_seed`: `scenario` with its BLSs drawn
/// from that seed (and not redrawn per episode).
pub fn layout_scenario(scenario: &Scenario, placement_seed: u64) -> Scenario {
    Scenario {
        placement_seed,
        redraw_sensors: false,
        ..scenario.clone()
    }
}

/// Which layouts and episodes an evaluation flies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayoutPlan {
    /// Layouts `L`.
    pub layouts: usize,
    /// Placement seed of the first.
    pub layout_seed: u64,
    /// Episodes per layout `K`.
    pub episodes: usize,
    /// First episode seed (of every layout).
    pub seed: u64,
}

/// Flies `policy` on the layouts and episodes of `plan`; `tick` after each
/// layout.
pub fn evaluate_layouts(
    scenario: &Scenario,
    name: &str,
    policy: &mut dyn Policy,
    plan: LayoutPlan,
    mut tick: impl FnMut(),
) -> Result<LayoutEvaluation, LayoutError> {
    let LayoutPlan {
        layouts,
        layout_seed,
        episodes,
        seed,
    } = plan;
    if !scenario.sensors.is_empty() {
        return Err(LayoutError::FixedLayout);
    }
    if layouts == 0 || episodes == 0 {
        return Err(LayoutError::Empty);
    }
    let mut records = Vec::with_capacity(layouts);
    for l in 0..layouts {
        let placement_seed = layout_seed.wrapping_add(l as u64);
        let s = layout_scenario(scenario, placement_seed);
        let e = evaluate(&s, name, policy, episodes, seed, || {}).map_err(|error| {
            LayoutError::Episode {
                placement_seed,
                error,
            }
        })?;
        let mean = e
            .summary
            .iter()
            .map(|m| MetricValue {
                metric: m.metric,
                value: m.summary.mean,
            })
            .collect();
        records.push(LayoutRecord {
            placement_seed,
            mean,
        });
        tick();
    }
    let summary = Metric::EVALUATED
        .into_iter()
        .filter_map(|metric| {
            let xs: Vec<f64> = records.iter().filter_map(|r| r.get(metric)).collect();
            summarize(&xs).map(|summary| crate::evaluate::MetricSummary { metric, summary })
        })
        .collect();
    Ok(LayoutEvaluation {
        policy: name.to_owned(),
        layout_seed,
        seed,
        episodes_per_layout: episodes,
        summary,
        layouts: records,
    })
}

/// Which way a measure improves: `Some(true)` higher, `Some(false)` lower,
/// `None` where the scenario and seeds fix it (the bits generated, the
/// bound) so that no policy is better on it.
pub const fn higher_is_better(metric: Metric) -> Option<bool> {
    match metric {
        Metric::GeneratedBits | Metric::DataBoundBits => None,
        Metric::F2
        | Metric::LostBits
        | Metric::BacklogLeftBits
        | Metric::UnservedBls
        | Metric::BorderSlots => Some(false),
        _ => Some(true),
    }
}

/// One measure of two policies paired layout by layout.
#[derive(Clone, Debug, Serialize)]
pub struct PairedMetric {
    /// The measure.
    pub metric: Metric,
    /// The per-layout difference `a - b`: mean, 95 % interval, range.
    #[serde(flatten)]
    pub diff: Summary,
    /// Layouts on which `a` is strictly better (by
    /// [`higher_is_better`]; 0 for a measure no policy changes).
    pub better: usize,
    /// Layouts on which `a` is strictly worse.
    pub worse: usize,
}

/// `a` against `b`, layout by layout: `None` unless both flew the same
/// layouts on the same seeds.
pub fn paired(a: &LayoutEvaluation, b: &LayoutEvaluation) -> Option<Vec<PairedMetric>> {
    let same = a.layouts.len() == b.layouts.len()
        && a.seed == b.seed
        && a.episodes_per_layout == b.episodes_per_layout
        && a.layouts
            .iter()
            .zip(&b.layouts)
            .all(|(x, y)| x.placement_seed == y.placement_seed);
    if !same {
        return None;
    }
    let out = Metric::EVALUATED
        .into_iter()
        .filter_map(|metric| {
            let d: Vec<f64> = a
                .layouts
                .iter()
                .zip(&b.layouts)
                .filter_map(|(x, y)| Some(x.get(metric)? - y.get(metric)?))
                .collect();
            let diff = summarize(&d)?;
            let (better, worse) = match higher_is_better(metric) {
                None => (0, 0),
                Some(up) => {
                    let sign = if up { 1.0 } else { -1.0 };
                    (
                        d.iter().filter(|&&x| sign * x > 0.0).count(),
                        d.iter().filter(|&&x| sign * x < 0.0).count(),
                    )
                }
            };
            Some(PairedMetric {
                metric,
                diff,
                better,
                worse,
            })
        })
        .collect();
    Some(out)
}

/// The paired comparison as a table: measure, `a`'s and `b`'s means over
/// layouts with their intervals, the paired difference with its interval,
/// and on how many layouts `a` is better and worse.
pub fn paired_table(a: &LayoutEvaluation, b: &LayoutEvaluation, rows: &[PairedMetric]) -> String {
    let mut out = format!(
        "{} vs {} on {} layouts (placement seeds {}..), {} episodes each (seeds {}..)\n\
         {:<20} {:>26} {:>26} {:>26} {:>8} {:>8}\n",
        a.policy,
        b.policy,
        a.layouts.len(),
        a.layout_seed,
        a.episodes_per_layout,
        a.seed,
        "metric",
        "first",
        "second",
        "first - second",
        "better",
        "worse"
    );
    let cell = |s: Option<&Summary>| {
        s.map_or("-".to_owned(), |s| {
            format!("{:.4} +- {:.4}", s.mean, s.ci95)
        })
    };
    fn get(e: &LayoutEvaluation, m: Metric) -> Option<&Summary> {
        e.summary.iter().find(|x| x.metric == m).map(|x| &x.summary)
    }
    for r in rows {
        out += &format!(
            "{:<20} {:>26} {:>26} {:>26} {:>8} {:>8}\n",
            r.metric.name(),
            cell(get(a, r.metric)),
            cell(get(b, r.metric)),
            cell(Some(&r.diff)),
            r.better,
            r.worse
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::baseline;

    fn run(name: &str, layouts: usize, episodes: usize) -> LayoutEvaluation {
        let s = Scenario {
            slots: 40,
            ..Scenario::default()
        };
        let mut p = baseline(name).unwrap();
        let plan = LayoutPlan {
            layouts,
            layout_seed: 500,
            episodes,
            seed: 3,
        };
        evaluate_layouts(&s, name, p.as_mut(), plan, || {}).unwrap()
    }

    #[test]
    fn a_layout_is_the_mean_of_its_episodes_on_its_own_placement() {
        let e = run("tour", 3, 2);
        assert_eq!(e.layouts.len(), 3);
        for (l, r) in e.layouts.iter().enumerate() {
            assert_eq!(r.placement_seed, 500 + l as u64);
            // by hand: the plain evaluation of that layout's scenario
            let s = layout_scenario(
                &Scenario {
                    slots: 40,
                    ..Scenario::default()
                },
                r.placement_seed,
            );
            let mut p = baseline("tour").unwrap();
            let plain = evaluate(&s, "tour", p.as_mut(), 2, 3, || {}).unwrap();
            let by_hand = (plain.episodes[0].get(Metric::F1Cumulative)
                + plain.episodes[1].get(Metric::F1Cumulative))
                / 2.0;
            assert!((r.get(Metric::F1Cumulative).unwrap() - by_hand).abs() < 1e-9);
        }
        // the layouts differ: so do their generated bits' means
        let g: Vec<f64> = e
            .layouts
            .iter()
            .map(|r| r.get(Metric::TotalDataBits).unwrap())
            .collect();
        assert!(g[0] != g[1] && g[1] != g[2], "{g:?}");
        let mean = g.iter().sum::<f64>() / 3.0;
        let s = e
            .summary
            .iter()
            .find(|m| m.metric == Metric::TotalDataBits)
            .unwrap();
        assert!((s.summary.mean - mean).abs() < 1e-9);
        assert_eq!(s.summary.n, 3);
    }

    #[test]
    fn pairing_counts_better_layouts_in_each_measures_direction() {
        let tour = run("tour", 4, 1);
        let hover = run("hover", 4, 1);
        let rows = paired(&tour, &hover).unwrap();
        let row = |m: Metric| rows.iter().find(|r| r.metric == m).unwrap();
        // the tour collects more than hovering at the start on every layout
        let data = row(Metric::TotalDataBits);
        assert_eq!((data.better, data.worse), (4, 0));
        let by_hand: f64 = tour
            .layouts
            .iter()
            .zip(&hover.layouts)
            .map(|(a, b)| {
                a.get(Metric::TotalDataBits).unwrap() - b.get(Metric::TotalDataBits).unwrap()
            })
            .sum::<f64>()
            / 4.0;
        assert!((data.diff.mean - by_hand).abs() < 1e-9);
        // the same arrivals on both: no policy is better on the bits generated
        let generated = row(Metric::GeneratedBits);
        assert_eq!((generated.better, generated.worse), (0, 0));
        assert_eq!(generated.diff.mean, 0.0);
        // lower f2 is better: a rotor craft hovering draws more than one
        // cruising (Eq. 10), so the tour is better on energy too
        let f2 = row(Metric::F2);
        assert!(f2.diff.mean < 0.0, "{}", f2.diff.mean);
        assert_eq!((f2.better, f2.worse), (4, 0));
        assert!(paired_table(&tour, &hover, &rows).contains("total_data_bits"));
        // other layouts or seeds are not paired
        let other = run("hover", 3, 1);
        assert!(paired(&tour, &other).is_none());
    }

    #[test]
    fn a_fixed_layout_or_nothing_to_run_is_refused() {
        let mut p = baseline("tour").unwrap();
        let mut s = Scenario::default();
        s.sensors.push([1.0, 1.0]).unwrap();
        let plan = LayoutPlan {
            layouts: 2,
            layout_seed: 0,
            episodes: 1,
            seed: 0,
        };
        let e = evaluate_layouts(&s, "tour", p.as_mut(), plan, || {}).unwrap_err();
        assert!(e.to_string().contains("`sensors`"), "{e}");
        let none = LayoutPlan { layouts: 0, ..plan };
        let e =
            evaluate_layouts(&Scenario::default(), "tour", p.as_mut(), none, || {}).unwrap_err();
        assert!(matches!(e, LayoutError::Empty));
    }
}
