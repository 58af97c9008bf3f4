//! Figs. 3-7 from a [`Collected`] experiment.

use std::path::{Path, PathBuf};

use aerocharge_core::Metric;

use super::collect::{Collected, Curve, Row};
use super::{
    cell_scenario, display_name, ExperimentError, Manifest, ABLATION, ALGORITHMS, BASELINES,
    FINAL_SEED, MAIN_N,
};
use crate::export::KernelPolicy;
use crate::plot::{render, Bar, Bars, Curves, Line, Sweep, Trajectories};

fn plot_err(e: crate::plot::PlotError) -> ExperimentError {
    ExperimentError::Plot {
        file: e.file,
        message: e.message,
    }
}

fn lines(curves: &[Curve]) -> Vec<Line> {
    curves
        .iter()
        .map(|c| Line {
            name: format!("{} ({} seeds)", display_name(&c.variant), c.seeds),
            key: c.variant.clone(),
            points: c.points.clone(),
        })
        .collect()
}

fn bar(r: &Row, metric: Metric) -> Option<Bar> {
    let s = r.get(metric)?;
    Some(Bar {
        name: display_name(&r.variant),
        key: r.variant.clone(),
        mean: s.mean,
        lo: s.lo,
        hi: s.hi,
    })
}

/// A final-measures figure (Figs. 4 and 6) of `rows` at N = 20: the paper's
/// objective on both readings of fairness and the operator's measures.
fn final_bars(title: &str, rows: &[&Row], m: &Manifest) -> Bars {
    let panel = |metric: Metric| rows.iter().filter_map(|r| bar(r, metric)).collect();
    Bars {
        title: format!(
            "{title}, N = {MAIN_N} ({} evaluation episodes per policy; error bars: 95 % bootstrap interval)",
            m.spec.final_episodes
        ),
        panels: vec![
            ("f1, per-slot Jain (bit; Eq. 12-13)".into(), panel(Metric::F1PerSlot)),
            ("f1, cumulative Jain (bit)".into(), panel(Metric::F1Cumulative)),
            ("total data (bit)".into(), panel(Metric::TotalDataBits)),
            ("final cumulative Jain".into(), panel(Metric::FinalJain)),
            ("worst-served BLS (min C_i / mean C)".into(), panel(Metric::WorstShare)),
            ("f2, UAV energy (J)".into(), panel(Metric::F2)),
        ],
    }
}

/// Draws every figure the finished cells allow into `out`; returns the
/// files written.
pub fn draw_all(c: &Collected, dir: &Path, out: &Path) -> Result<Vec<PathBuf>, ExperimentError> {
    std::fs::create_dir_all(out).map_err(|e| super::io_err(out, e))?;
    let m = &c.manifest;
    let mut files = Vec::new();
    let smooth = m.spec.smooth;
    let curves = |title: &str, cs: &[Curve]| {
        Curves {
        title: format!(
            "{title}, N = {MAIN_N} (moving mean of {smooth} episodes; band: 95 % t-interval across seeds)"
        ),
        x_label: "training episode".into(),
        y_label: "training return per episode".into(),
        lines: lines(cs),
    }
    };
    if !c.fig3.is_empty() {
        let f = curves("Fig. 3: training return", &c.fig3);
        files.extend(render(&out.join("fig3-training"), &f).map_err(plot_err)?);
    }
    if !c.fig6.is_empty() {
        let f = curves("Fig. 6: ablation", &c.fig6);
        files.extend(render(&out.join("fig6-ablation"), &f).map_err(plot_err)?);
    }
    // Fig. 6, final: the ablation's policies on the same measures as Fig. 4
    let ablation: Vec<&Row> = ABLATION
        .iter()
        .filter_map(|v| c.rows_at(MAIN_N).find(|r| r.variant == *v && r.seeds > 0))
        .collect();
    if !ablation.is_empty() {
        let f = final_bars("Fig. 6: the ablation's final measures", &ablation, m);
        files.extend(render(&out.join("fig6-ablation-final"), &f).map_err(plot_err)?);
    }
    // Fig. 4: the algorithms, then the baselines, at N = 20
    let order: Vec<&str> = ALGORITHMS.iter().chain(&BASELINES).copied().collect();
    let rows: Vec<&Row> = order
        .iter()
        .filter_map(|v| c.rows_at(MAIN_N).find(|r| r.variant == *v))
        .collect();
    if rows.iter().any(|r| r.seeds > 0) {
        let f = final_bars("Fig. 4: final measures", &rows, m);
        files.extend(render(&out.join("fig4-final"), &f).map_err(plot_err)?);
    }
    // Fig. 5: return, f2, f1 against N
    let sweep_line = |v: &str, metric: Metric| -> Option<Line> {
        let points: Vec<(f64, f64, f64, f64)> = c
            .rows
            .iter()
            .filter(|r| r.variant == v)
            .filter_map(|r| r.get(metric).map(|s| (r.n as f64, s.mean, s.lo, s.hi)))
            .collect();
        (points.len() > 1).then(|| Line {
            name: display_name(v),
            key: v.to_owned(),
            points,
        })
    };
    let panel = |metric: Metric| -> Vec<Line> {
        order.iter().filter_map(|v| sweep_line(v, metric)).collect()
    };
    if !panel(Metric::F1).is_empty() {
        let f = Sweep {
            title: format!(
                "Fig. 5: against the number of BLSs (trained seeds per point: {} at N = {MAIN_N}, {} elsewhere; error bars: 95 % bootstrap interval)",
                m.spec.seeds, m.spec.sweep_seeds
            ),
            x_label: "number of BLSs N".into(),
            panels: vec![
                ("return per episode (the setup's reward)".into(), panel(Metric::EpisodeReturn)),
                ("f2, UAV energy (J)".into(), panel(Metric::F2)),
                ("f1, fair data (bit; the setup's Jain)".into(), panel(Metric::F1)),
                ("f1, cumulative Jain (bit)".into(), panel(Metric::F1Cumulative)),
                ("total data (bit)".into(), panel(Metric::TotalDataBits)),
                ("final cumulative Jain".into(), panel(Metric::FinalJain)),
            ],
        };
        files.extend(render(&out.join("fig5-sweep"), &f).map_err(plot_err)?);
    }
    // Fig. 7: the first finished SAC-PPV cell at N = 20 against the tour
    if let Some(r) = c
        .results
        .iter()
        .filter(|r| r.cell.variant == "sac-ppv" && r.cell.n == MAIN_N)
        .min_by_key(|r| r.cell.seed)
    {
        let s = cell_scenario(&m.scenario, m.setup, MAIN_N);
        let path = Manifest::cell_dir(dir, &r.cell).join("policy.bin");
        let blob = std::fs::read(&path).map_err(|e| super::io_err(&path, e))?;
        let mut p = KernelPolicy::new(&blob, &s).map_err(|e| super::io_err(&path, e))?;
        let mut tour = crate::policy::baseline("tour").expect("tour exists");
        let seed = FINAL_SEED;
        let track_err = |e: crate::track::TrackError| ExperimentError::Invalid {
            what: e.to_string(),
        };
        let a = crate::track::of_policy(&s, &mut p, seed, &format!("SAC-PPV ({})", r.cell.id()))
            .map_err(track_err)?;
        let b = crate::track::of_policy(&s, tour.as_mut(), seed, "tour").map_err(track_err)?;
        let f = Trajectories {
            title: format!("Fig. 7: one evaluation episode (seed {seed}), N = {MAIN_N}"),
            tracks: vec![a, b],
        };
        files.extend(render(&out.join("fig7-trajectory"), &f).map_err(plot_err)?);
    }
    Ok(files)
}
