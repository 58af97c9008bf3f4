//! Merging the finished cells of an experiment: statistics across seeds,
//! the table, the learning curves, the baselines, and the figures.
//!
//! Every number is a cell's final evaluation ([`super::CellResult`],
//! measured through the kernel on the seeds `FINAL_SEED..`), never a
//! training-time episode; the curves of Figs. 3 and 6 are the training
//! returns from each cell's `metrics.csv`, as the paper plots them.
//!
//! Across the seeds of a cell: the mean, a 95 % percentile bootstrap
//! interval of it (10 000 resamples, seeded with [`BOOTSTRAP_SEED`]) and the
//! interquartile mean. The baselines are deterministic given the episode
//! seed, so theirs are over the evaluation episodes instead.

use std::fmt::Write as _;
use std::path::Path;

use aerocharge_core::Metric;
use serde::Serialize;

use super::{
    cell_scenario, cell_state, display_name, io_err, read_result, CellResult, CellState,
    ExperimentError, FinalMetrics, Manifest, ABLATION, ALGORITHMS, BASELINES, FINAL_SEED, MAIN_N,
    SWEEP_N,
};
use crate::evaluate::evaluate;
use crate::stats::{
    bootstrap_ci, bootstrap_ratio_ci, detectable_difference, iqm, permutation_test, summarize,
    welch, Welch,
};

/// Seed of every bootstrap resampling.
pub const BOOTSTRAP_SEED: u64 = 0xB007;

/// Bootstrap resamples.
pub const RESAMPLES: usize = 10_000;

/// The paper's reported gain of SAC-PPV over SAC in `f1` (Section VI).
pub const PAPER_GAIN_PERCENT: f64 = 10.80;

/// A statistic over seeds (or, for a baseline, over episodes).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stat {
    /// Values summarised.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Lower end of the 95 % bootstrap interval of the mean.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
    /// Interquartile mean.
    pub iqm: f64,
}

impl Stat {
    /// The statistics of `xs` (at least one value).
    pub fn of(xs: &[f64]) -> Stat {
        let mean = xs.iter().sum::<f64>() / xs.len().max(1) as f64;
        let (lo, hi) = bootstrap_ci(xs, 0.95, RESAMPLES, BOOTSTRAP_SEED).unwrap_or((mean, mean));
        Stat {
            n: xs.len(),
            mean,
            lo,
            hi,
            iqm: iqm(xs).unwrap_or(mean),
        }
    }
}

/// The reported metrics, in table order: metric, column title, unit.
/// The paper's `f1` (the setup's fairness mode), `f2` and their ratio
/// first, then the operator's measures: `f1` on both readings of fairness,
/// the data collected, the final cumulative Jain's index and the
/// worst-served BLS's share.
pub const METRICS: [(Metric, &str, &str); 12] = [
    (Metric::F1, "f1", "bit"),
    (Metric::F2, "f2", "J"),
    (Metric::F1OverF2, "f1/f2", "bit/J"),
    (Metric::F1PerSlot, "f1 per-slot", "bit"),
    (Metric::F1Cumulative, "f1 cumulative", "bit"),
    (Metric::TotalDataBits, "total data", "bit"),
    (Metric::FinalJain, "Jain", ""),
    (Metric::WorstShare, "worst share", ""),
    (Metric::UnservedBls, "unserved BLSs", ""),
    (Metric::BorderSlots, "border slots", ""),
    (Metric::LostBits, "data lost", "bit"),
    (Metric::EpisodeReturn, "return", ""),
];

/// One row of the table: a variant (or baseline) at one `N`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// Variant or baseline name.
    pub variant: String,
    /// Number of BLSs.
    pub n: usize,
    /// Trained seeds (0 for a baseline).
    pub seeds: usize,
    /// One [`Stat`] per entry of [`METRICS`].
    pub stats: Vec<Stat>,
}

impl Row {
    /// The statistic of `metric`.
    pub fn get(&self, metric: Metric) -> Option<&Stat> {
        METRICS
            .iter()
            .position(|m| m.0 == metric)
            .and_then(|i| self.stats.get(i))
    }
}

/// The SAC-PPV against SAC comparison in one measure at `N = 20`, over
/// the training seeds of each arm.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Gain {
    /// The measure (`f1`, `f1 per-slot`, `f1 cumulative`, `total data`).
    pub metric: String,
    /// Seeds of SAC-PPV and of SAC.
    pub seeds: (usize, usize),
    /// `100 (mean of SAC-PPV / mean of SAC - 1)`, %.
    pub percent: f64,
    /// Its 95 % percentile bootstrap interval (each arm resampled on its
    /// own, [`RESAMPLES`] times), %.
    pub percent_ci95: Option<(f64, f64)>,
    /// The paper's figure for `f1`, %.
    pub paper_percent: f64,
    /// Welch's t-test over the seeds (`None` with fewer than two each).
    pub welch: Option<Welch>,
    /// The permutation test's two-sided p.
    pub permutation_p: Option<f64>,
    /// `exact` (up to 20 seeds in all) or `Monte-Carlo`.
    pub permutation: &'static str,
    /// The smallest difference Welch's test at 5 % detects with 80 %
    /// power at these seeds and spreads, as % of SAC's mean.
    pub detectable_percent: Option<f64>,
    /// "significant at 5 %" or "not significant at 5 %" (by Welch's p).
    pub verdict: String,
}

impl Gain {
    /// The table cells of a comparison: the difference, its interval,
    /// Welch's and the permutation test's p and the detectable effect.
    pub fn cells(&self) -> String {
        let (lo, hi) = self.percent_ci95.unwrap_or((f64::NAN, f64::NAN));
        format!(
            "{:+.2} % | [{lo:+.2}, {hi:+.2}] % | {} | {} ({}) | {}",
            self.percent,
            self.welch.map_or("-".into(), |w| format!("{:.3}", w.p)),
            self.permutation_p.map_or("-".into(), |p| format!("{p:.4}")),
            self.permutation,
            self.detectable_percent
                .map_or("-".into(), |d| format!("{d:.2} %")),
        )
    }
}

/// SAC-PPV (`ppv`) against SAC (`sac`) in `metric`: the relative
/// difference with its bootstrap interval, Welch's and the permutation
/// test, and the detectable effect.
pub fn gain(metric: &str, ppv: &[f64], sac: &[f64]) -> Option<Gain> {
    if ppv.is_empty() || sac.is_empty() {
        return None;
    }
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let w = welch(ppv, sac);
    let verdict = match w {
        Some(w) if w.p < 0.05 => "significant at 5 %",
        Some(_) => "not significant at 5 %",
        None => "not significant at 5 % (too few seeds to test)",
    };
    let perm = permutation_test(ppv, sac, BOOTSTRAP_SEED);
    Some(Gain {
        metric: metric.to_owned(),
        seeds: (ppv.len(), sac.len()),
        percent: 100.0 * (mean(ppv) / mean(sac) - 1.0),
        percent_ci95: bootstrap_ratio_ci(ppv, sac, 0.95, RESAMPLES, BOOTSTRAP_SEED),
        paper_percent: PAPER_GAIN_PERCENT,
        welch: w,
        permutation_p: perm.map(|p| p.0),
        permutation: perm.map_or("exact", |p| p.1),
        detectable_percent: detectable_difference(ppv, sac, 0.05, 0.8)
            .map(|d| 100.0 * d / mean(sac)),
        verdict: verdict.into(),
    })
}

/// The measures SAC-PPV and SAC are compared in: the paper's `f1` (the
/// setup's reading), then the operator's.
pub const GAIN_METRICS: [(Metric, &str); 4] = [
    (Metric::F1, "f1"),
    (Metric::F1PerSlot, "f1 per-slot"),
    (Metric::F1Cumulative, "f1 cumulative"),
    (Metric::TotalDataBits, "total data"),
];

/// The measures of the ablation's comparisons: the paper's per-slot `f1`,
/// then the operator's cumulative `f1` and total data.
pub const ABLATION_METRICS: [(Metric, &str); 3] = [
    (Metric::F1PerSlot, "f1 per-slot"),
    (Metric::F1Cumulative, "f1 cumulative"),
    (Metric::TotalDataBits, "total data"),
];

/// One addition of Fig. 6 against SAC or SAC-PPV in one measure: `gain`
/// reads `variant` where [`gain`] reads SAC-PPV and `against` where it
/// reads SAC (its `paper_percent` is the paper's SAC-PPV figure, not a
/// claim about the addition).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// The addition (`sac+pfam`, `sac+per`, `sac+vrc`).
    pub variant: String,
    /// `sac` or `sac-ppv`.
    pub against: String,
    /// The relative difference and its tests.
    pub gain: Gain,
}

/// One training curve: per-episode mean over seeds with its 95 % band.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Curve {
    /// Variant.
    pub variant: String,
    /// Seeds averaged.
    pub seeds: usize,
    /// `(episode, mean, lo, hi)` of the smoothed training return.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// Everything merged from a directory.
#[derive(Clone, Debug, Serialize)]
pub struct Collected {
    /// The grid.
    pub manifest: Manifest,
    /// Finished cells.
    pub results: Vec<CellResult>,
    /// Cells not finished yet (ids).
    pub missing: Vec<String>,
    /// Rows: every variant at every `N` it has, then the baselines.
    pub rows: Vec<Row>,
    /// SAC-PPV against SAC, one per [`GAIN_METRICS`] (empty unless both ran).
    pub gains: Vec<Gain>,
    /// Fig. 6's additions (`sac+pfam`, `sac+per`, `sac+vrc`) each against
    /// SAC and against SAC-PPV, in [`ABLATION_METRICS`] (empty unless an
    /// addition and one of the two ran).
    pub ablation: Vec<Comparison>,
    /// Curves of Fig. 3 (the five algorithms at `N = 20`).
    pub fig3: Vec<Curve>,
    /// Curves of Fig. 6 (the ablation).
    pub fig6: Vec<Curve>,
}

/// Merges the finished cells of `dir` and evaluates the baselines.
pub fn collect(dir: &Path) -> Result<Collected, ExperimentError> {
    let manifest = Manifest::read(dir)?;
    let mut results = Vec::new();
    let mut missing = Vec::new();
    for c in &manifest.cells {
        if cell_state(dir, c) == CellState::Finished {
            results.push(read_result(dir, c)?);
        } else {
            missing.push(c.id());
        }
    }
    let mut rows = Vec::new();
    let variants = super::variants();
    for n in SWEEP_N {
        for v in &variants {
            let of: Vec<&CellResult> = results
                .iter()
                .filter(|r| r.cell.variant == *v && r.cell.n == n)
                .collect();
            if of.is_empty() {
                continue;
            }
            let stats = METRICS
                .iter()
                .map(|(k, ..)| Stat::of(&of.iter().map(|r| r.mean.get(*k)).collect::<Vec<_>>()))
                .collect();
            rows.push(Row {
                variant: (*v).to_owned(),
                n,
                seeds: of.len(),
                stats,
            });
        }
        if !manifest.cells.iter().any(|c| c.n == n) {
            continue;
        }
        for b in BASELINES {
            rows.push(baseline_row(&manifest, b, n)?);
        }
    }
    let of = |v: &str, m: Metric| -> Vec<f64> {
        results
            .iter()
            .filter(|r| r.cell.variant == v && r.cell.n == MAIN_N)
            .map(|r| r.mean.get(m))
            .collect()
    };
    let gains = GAIN_METRICS
        .iter()
        .filter_map(|(m, name)| gain(name, &of("sac-ppv", *m), &of("sac", *m)))
        .collect();
    let mut ablation = Vec::new();
    for v in ABLATION.iter().filter(|v| v.contains('+')) {
        for against in ["sac", "sac-ppv"] {
            for (m, name) in ABLATION_METRICS {
                if let Some(gain) = gain(name, &of(v, m), &of(against, m)) {
                    ablation.push(Comparison {
                        variant: (*v).to_owned(),
                        against: against.to_owned(),
                        gain,
                    });
                }
            }
        }
    }
    let curves = |vs: &[&str]| -> Result<Vec<Curve>, ExperimentError> {
        let mut out = Vec::new();
        for v in vs {
            let dirs: Vec<_> = results
                .iter()
                .filter(|r| r.cell.variant == *v && r.cell.n == MAIN_N)
                .map(|r| Manifest::cell_dir(dir, &r.cell))
                .collect();
            if !dirs.is_empty() {
                out.push(curve(v, &dirs, manifest.spec.smooth)?);
            }
        }
        Ok(out)
    };
    let fig3 = curves(&ALGORITHMS)?;
    let fig6 = curves(&ABLATION)?;
    Ok(Collected {
        manifest,
        results,
        missing,
        rows,
        gains,
        ablation,
        fig3,
        fig6,
    })
}

/// A baseline at `n` BLSs over the final evaluation's episodes.
fn baseline_row(m: &Manifest, name: &str, n: usize) -> Result<Row, ExperimentError> {
    let s = cell_scenario(&m.scenario, m.setup, n);
    let mut p =
        crate::policy::baseline(name).expect("every experiment baseline is a policy baseline");
    let e = evaluate(
        &s,
        name,
        p.as_mut(),
        m.spec.final_episodes,
        FINAL_SEED,
        || {},
    )
    .map_err(|e| ExperimentError::Invalid {
        what: format!("baseline {name} at N = {n}: {e}"),
    })?;
    // each episode as a one-episode mean, so that one lookup serves cells and episodes
    let per_episode: Vec<FinalMetrics> = e
        .episodes
        .iter()
        .map(|r| FinalMetrics::of(std::slice::from_ref(r)))
        .collect();
    let stats = METRICS
        .iter()
        .map(|(key, ..)| Stat::of(&per_episode.iter().map(|f| f.get(*key)).collect::<Vec<_>>()))
        .collect();
    Ok(Row {
        variant: name.to_owned(),
        n,
        seeds: 0,
        stats,
    })
}

/// The training return per episode of the runs in `dirs`, each smoothed by
/// a trailing moving mean of `window` episodes, then averaged across runs
/// with a 95 % t-interval band (over episodes that every run has).
fn curve(
    variant: &str,
    dirs: &[std::path::PathBuf],
    window: usize,
) -> Result<Curve, ExperimentError> {
    let mut runs = Vec::new();
    for d in dirs {
        let path = d.join("metrics.csv");
        let mut r = csv::Reader::from_path(&path).map_err(|e| io_err(&path, e))?;
        let col = r
            .headers()
            .map_err(|e| io_err(&path, e))?
            .iter()
            .position(|h| h == "return")
            .ok_or_else(|| io_err(&path, "no `return` column"))?;
        let mut ys = Vec::new();
        for rec in r.records() {
            let rec = rec.map_err(|e| io_err(&path, e))?;
            let y: f64 = rec
                .get(col)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| io_err(&path, "a `return` that is not a number"))?;
            ys.push(y);
        }
        runs.push(smooth(&ys, window));
    }
    let len = runs.iter().map(Vec::len).min().unwrap_or(0);
    let points = (0..len)
        .map(|k| {
            let xs: Vec<f64> = runs.iter().map(|r| r[k]).collect();
            let s = summarize(&xs).expect("at least one run");
            ((k + 1) as f64, s.mean, s.mean - s.ci95, s.mean + s.ci95)
        })
        .collect();
    Ok(Curve {
        variant: variant.to_owned(),
        seeds: runs.len(),
        points,
    })
}

/// Trailing moving mean: element `k` is the mean of `ys[k + 1 - w ..= k]`
/// (fewer at the start).
pub fn smooth(ys: &[f64], window: usize) -> Vec<f64> {
    let w = window.max(1);
    let mut sum = 0.0;
    let mut out = Vec::with_capacity(ys.len());
    for (k, y) in ys.iter().enumerate() {
        sum += y;
        if k >= w {
            sum -= ys[k - w];
        }
        out.push(sum / (k + 1).min(w) as f64);
    }
    out
}

impl Collected {
    /// The rows at `n`.
    pub fn rows_at(&self, n: usize) -> impl Iterator<Item = &Row> {
        self.rows.iter().filter(move |r| r.n == n)
    }

    /// The table as CSV: one row per variant and `N`, for each metric its
    /// mean, interval and IQM.
    pub fn table_csv(&self) -> String {
        let mut out = String::from("variant,n,seeds");
        for (k, ..) in METRICS {
            let m = k.name();
            let _ = write!(out, ",{m}_mean,{m}_lo,{m}_hi,{m}_iqm");
        }
        out.push('\n');
        for r in &self.rows {
            let _ = write!(out, "{},{},{}", r.variant, r.n, r.seeds);
            for s in &r.stats {
                let _ = write!(out, ",{},{},{},{}", s.mean, s.lo, s.hi, s.iqm);
            }
            out.push('\n');
        }
        out
    }

    /// One row per finished cell: its final means and cost.
    pub fn cells_csv(&self) -> String {
        let mut out = String::from(
            "cell,variant,n,seed,episodes,steps,train_wall_s,eval_episodes,f1,f2,f1_over_f2,final_jain,lost_bits,episode_return,total_data_bits,f1_per_slot,f1_cumulative,worst_share,unserved_bls,border_slots\n",
        );
        for r in &self.results {
            let m = &r.mean;
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{:.1},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                r.cell.id(),
                r.cell.variant,
                r.cell.n,
                r.cell.seed,
                r.episodes,
                r.steps,
                r.train_wall_s,
                r.eval_episodes,
                m.f1,
                m.f2,
                m.f1_over_f2,
                m.final_jain,
                m.lost_bits,
                m.episode_return,
                m.total_data_bits,
                m.f1_per_slot,
                m.f1_cumulative,
                m.worst_share,
                m.unserved_bls,
                m.border_slots
            );
        }
        out
    }

    /// The table at `N = 20` and the SAC-PPV comparison, as Markdown.
    pub fn table_md(&self) -> String {
        let m = &self.manifest;
        let mut out = format!(
            "Final evaluation at N = {MAIN_N}: each trained cell's `policy.bin` through the kernel on {} episodes (seeds {FINAL_SEED}..{}); \
             mean across seeds [95 % percentile bootstrap interval, {RESAMPLES} resamples] and interquartile mean (IQM). \
             `tour` and `greedy` are not trained: their interval is over the episodes.\n\n",
            m.spec.final_episodes,
            FINAL_SEED + m.spec.final_episodes as u64 - 1,
        );
        out += "| variant | seeds |";
        for (_, title, unit) in METRICS {
            if unit.is_empty() {
                let _ = write!(out, " {title} |");
            } else {
                let _ = write!(out, " {title} ({unit}) |");
            }
        }
        out += "\n|---|---|";
        for _ in METRICS {
            out += "---|";
        }
        out.push('\n');
        for r in self.rows_at(MAIN_N) {
            let _ = write!(out, "| {} | {} |", display_name(&r.variant), r.seeds);
            for s in &r.stats {
                let _ = write!(
                    out,
                    " {} [{}, {}] (IQM {}) |",
                    fmt(s.mean),
                    fmt(s.lo),
                    fmt(s.hi),
                    fmt(s.iqm)
                );
            }
            out.push('\n');
        }
        if !self.gains.is_empty() {
            out.push('\n');
            out += &self.gains_md();
        }
        out += &self.sweep_md();
        if !self.missing.is_empty() {
            let _ = writeln!(
                out,
                "\nNot finished ({} of {} cells): {}.",
                self.missing.len(),
                m.cells.len(),
                self.missing.join(", ")
            );
        }
        out
    }

    /// Fig. 5's numbers: mean f1 and f2 of every variant at every `N`
    /// (seeds in brackets where a variant has several).
    pub fn sweep_md(&self) -> String {
        let m = &self.manifest;
        let mut out = format!(
            "\nAgainst the number of BLSs (Fig. 5; each layout drawn from `placement_seed = {}`): mean f1 (bit) / f2 (J), trained seeds in brackets.\n\n| variant |",
            m.scenario.placement_seed
        );
        for n in SWEEP_N {
            let _ = write!(out, " N = {n} |");
        }
        out += "\n|---|";
        for _ in SWEEP_N {
            out += "---|";
        }
        out.push('\n');
        let mut names: Vec<&str> = ALGORITHMS.to_vec();
        names.extend(BASELINES);
        for v in names {
            let _ = write!(out, "| {} |", display_name(v));
            for n in SWEEP_N {
                match self.rows.iter().find(|r| r.variant == v && r.n == n) {
                    Some(r) => {
                        let (f1, f2) = (r.stats[0].mean, r.stats[1].mean);
                        if r.seeds > 0 {
                            let _ = write!(out, " {} / {} ({}) |", fmt(f1), fmt(f2), r.seeds);
                        } else {
                            let _ = write!(out, " {} / {} |", fmt(f1), fmt(f2));
                        }
                    }
                    None => out += " - |",
                }
            }
            out.push('\n');
        }
        out
    }

    /// The SAC-PPV against SAC sentence (in `f1`, the first of
    /// [`Collected::gains`]).
    pub fn gain_sentence(&self, g: &Gain) -> String {
        let test = match (&g.welch, g.permutation_p) {
            (Some(w), Some(p)) => format!(
                "Welch's t = {:.2}, df = {:.1}, p = {:.3}; {} permutation p = {:.3}",
                w.t, w.df, w.p, g.permutation, p
            ),
            (Some(w), None) => format!("Welch's t = {:.2}, df = {:.1}, p = {:.3}", w.t, w.df, w.p),
            (None, _) => "too few seeds for a test".into(),
        };
        let ci = g
            .percent_ci95
            .map(|(lo, hi)| format!(" [95 % bootstrap interval {lo:+.2}, {hi:+.2} %]"))
            .unwrap_or_default();
        let mde = g
            .detectable_percent
            .map(|d| format!("; the smallest effect these seeds detect at 80 % power: {d:.2} %"))
            .unwrap_or_default();
        format!(
            "SAC-PPV against SAC in {} at N = {MAIN_N}, {} and {} seeds: {:+.2} %{ci} (the paper, in f1: +{:.2} %); {test}: {}{mde}.",
            g.metric, g.seeds.0, g.seeds.1, g.percent, g.paper_percent, g.verdict
        )
    }

    /// The comparison in every measure of [`GAIN_METRICS`]: the `f1`
    /// sentence, then one row per measure.
    pub fn gains_md(&self) -> String {
        let mut out = String::new();
        if let Some(g) = self.gains.first() {
            out += &self.gain_sentence(g);
            out += "\n\n";
        }
        out += "| measure | SAC-PPV vs SAC | 95 % interval | Welch p | permutation p | detectable at 80 % power |\n|---|---|---|---|---|---|\n";
        for g in &self.gains {
            let _ = writeln!(out, "| {} | {} |", g.metric, g.cells());
        }
        out
    }

    /// The ablation's comparisons ([`Collected::ablation`]) as one
    /// Markdown table: a row per addition, reference and measure.
    pub fn ablation_md(&self) -> String {
        let mut out = String::from(
            "| addition | against | measure | difference | 95 % interval | Welch p | permutation p | detectable at 80 % power | seeds |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        for c in &self.ablation {
            let g = &c.gain;
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} / {} |",
                display_name(&c.variant),
                display_name(&c.against),
                g.metric,
                g.cells(),
                g.seeds.0,
                g.seeds.1,
            );
        }
        out
    }

    /// Writes `table.csv`, `table.md`, `cells.csv` and `results.json` into
    /// `dir`, and `ablation.md` where the grid has Fig. 6's additions.
    pub fn write_tables(&self, dir: &Path) -> Result<(), ExperimentError> {
        if !self.ablation.is_empty() {
            let path = dir.join("ablation.md");
            std::fs::write(&path, self.ablation_md()).map_err(|e| io_err(&path, e))?;
        }
        for (name, text) in [
            ("table.csv", self.table_csv()),
            ("table.md", self.table_md()),
            ("cells.csv", self.cells_csv()),
            (
                "results.json",
                serde_json::to_string_pretty(self).expect("results serialise"),
            ),
        ] {
            let path = dir.join(name);
            std::fs::write(&path, text).map_err(|e| io_err(&path, e))?;
        }
        Ok(())
    }
}

/// Four significant digits, without exponent for the table's ranges.
fn fmt(x: f64) -> String {
    let a = x.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 1000.0 {
        format!("{x:.0}")
    } else if a >= 10.0 {
        format!("{x:.1}")
    } else if a >= 1.0 {
        format!("{x:.3}")
    } else {
        format!("{x:.4}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_by_hand() {
        assert_eq!(smooth(&[1.0, 3.0, 5.0, 7.0], 2), vec![1.0, 2.0, 4.0, 6.0]);
        assert_eq!(smooth(&[1.0, 3.0], 1), vec![1.0, 3.0]);
        assert_eq!(smooth(&[2.0, 4.0, 6.0], 10), vec![2.0, 3.0, 4.0]);
    }

    #[test]
    fn gain_by_hand() {
        // SAC-PPV 110..114 against SAC 100..104: +10.78 %; both variances
        // 2.5 over 5 seeds: se 1, df 8, t = 10
        let ppv = [110.0, 111.0, 112.0, 113.0, 114.0];
        let sac = [100.0, 101.0, 102.0, 103.0, 104.0];
        let g = gain("f1", &ppv, &sac).unwrap();
        assert!((g.percent - 100.0 * (112.0 / 102.0 - 1.0)).abs() < 1e-12);
        let w = g.welch.unwrap();
        assert!((w.t - 10.0).abs() < 1e-12 && (w.df - 8.0).abs() < 1e-12);
        // fully separated 5 + 5: 2 of C(10, 5) = 252 splits
        assert_eq!(g.permutation, "exact");
        assert!((g.permutation_p.unwrap() - 2.0 / 252.0).abs() < 1e-12);
        // (t_{0.975, 8} + t_{0.8, 8}) se / mean SAC = 3.194894 / 102
        assert!((g.detectable_percent.unwrap() - 100.0 * 3.194_894 / 102.0).abs() < 1e-4);
        let (lo, hi) = g.percent_ci95.unwrap();
        assert!(
            lo < g.percent && g.percent < hi && lo > 5.0 && hi < 16.0,
            "{lo} {hi}"
        );
        assert_eq!(g.verdict, "significant at 5 %");
        assert!(gain("f1", &[], &sac).is_none());
    }

    #[test]
    fn the_ablation_compares_each_addition_with_sac_and_sac_ppv() {
        use super::super::{Budget, Cell, Setup};
        let root = std::env::temp_dir().join(format!("aerocharge-abl-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let variants: Vec<String> = ["sac", "sac+pfam", "sac-ppv"]
            .iter()
            .map(|v| v.to_string())
            .collect();
        let m = Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            aerocharge_core::Scenario::default(),
            Some(3),
            Some(&variants),
        )
        .unwrap();
        m.open(&root).unwrap();
        // per-slot f1 of each seed: SAC 100..102, SAC+PFAM 110..112,
        // SAC-PPV 120..122; the data twice that
        let base = |v: &str| match v {
            "sac" => 100.0,
            "sac+pfam" => 110.0,
            _ => 120.0,
        };
        for c in &m.cells {
            let dir = Manifest::cell_dir(&root, c);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join("metrics.csv"), "episode,return\n1,1.0\n").unwrap();
            let f1 = base(&c.variant) + c.seed as f64;
            let result = CellResult {
                cell: Cell::clone(c),
                episodes: 1,
                steps: 200,
                train_wall_s: 1.0,
                eval_episodes: 10,
                mean: FinalMetrics {
                    f1,
                    f1_per_slot: f1,
                    f1_cumulative: 3.0 * f1,
                    total_data_bits: 2.0 * f1,
                    ..FinalMetrics::default()
                },
            };
            std::fs::write(
                dir.join("final.json"),
                serde_json::to_string(&result).unwrap(),
            )
            .unwrap();
        }
        let c = collect(&root).unwrap();
        // one addition, two references, three measures
        assert_eq!(c.ablation.len(), 6);
        let find = |against: &str, metric: &str| {
            c.ablation
                .iter()
                .find(|a| {
                    a.variant == "sac+pfam" && a.against == against && a.gain.metric == metric
                })
                .unwrap()
        };
        let vs_sac = find("sac", "f1 per-slot");
        assert!((vs_sac.gain.percent - 100.0 * (111.0 / 101.0 - 1.0)).abs() < 1e-9);
        assert_eq!(vs_sac.gain.seeds, (3, 3));
        // fully separated 3 + 3: 2 of C(6, 3) = 20 splits
        assert!((vs_sac.gain.permutation_p.unwrap() - 0.1).abs() < 1e-12);
        let vs_ppv = find("sac-ppv", "total data");
        assert!((vs_ppv.gain.percent - 100.0 * (222.0 / 242.0 - 1.0)).abs() < 1e-9);
        // the scale of a measure does not move a relative difference
        let cum = find("sac", "f1 cumulative");
        assert!((cum.gain.percent - vs_sac.gain.percent).abs() < 1e-9);
        let md = c.ablation_md();
        assert_eq!(md.lines().count(), 2 + 6);
        assert!(
            md.contains("| SAC+PFAM | SAC | f1 per-slot | +9.90 % |"),
            "{md}"
        );
        c.write_tables(&root).unwrap();
        assert_eq!(
            std::fs::read_to_string(root.join("ablation.md")).unwrap(),
            md
        );
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn stat_of_seeds() {
        let s = Stat::of(&[1.0, 2.0, 3.0]);
        assert_eq!((s.n, s.mean, s.iqm), (3, 2.0, 2.0));
        assert!(s.lo >= 1.0 && s.lo < 2.0 && s.hi > 2.0 && s.hi <= 3.0);
        let one = Stat::of(&[5.0]);
        assert_eq!((one.lo, one.hi), (5.0, 5.0));
    }
}
