//! A Slurm job array for the grid: one array task per cell, each the same
//! CLI on one cell (`aerocharge experiment cell --dir DIR --index I`),
//! then `aerocharge experiment collect DIR` once they are done.

use std::fmt::Write as _;
use std::path::Path;

use super::{Manifest, MAIN_N};

/// Measured training speed of one cell, environment steps per second on
/// one core, by algorithm (the first part of the variant's name).
#[derive(Clone, Debug, PartialEq)]
pub struct Speed {
    /// `(algorithm, steps/s)`.
    pub steps_per_s: Vec<(String, f64)>,
}

impl Speed {
    fn of(&self, variant: &str) -> f64 {
        let algo = variant.split('+').next().unwrap_or_default();
        self.steps_per_s
            .iter()
            .find(|(a, _)| a == algo)
            .map(|(_, s)| *s)
            .unwrap_or_else(|| {
                self.steps_per_s
                    .iter()
                    .map(|(_, s)| *s)
                    .fold(f64::INFINITY, f64::min)
            })
    }
}

/// The longest cell's expected seconds at `speed`: its steps over the
/// speed, with `N` scaling the cost of a step as the observation grows.
pub fn longest_cell_s(m: &Manifest, speed: &Speed) -> f64 {
    let slots = m.scenario.slots as f64;
    m.cells
        .iter()
        .map(|c| {
            let steps = m.spec.episodes as f64 * slots;
            let n_factor = (3.0 + 3.0 * c.n as f64) / (3.0 + 3.0 * MAIN_N as f64);
            steps / speed.of(&c.variant) * n_factor.max(1.0)
        })
        .fold(0.0, f64::max)
}

/// `HH:MM:SS`, rounded up to the minute.
fn hms(seconds: f64) -> String {
    let minutes = (seconds / 60.0).ceil().max(1.0) as u64;
    format!("{:02}:{:02}:00", minutes / 60, minutes % 60)
}

/// The job-array script for the experiment in `dir`: one task per cell,
/// one CPU each, and a time limit of twice the longest cell at `speed`
/// (a compute node may be slower than the machine that measured it).
pub fn script(m: &Manifest, dir: &Path, speed: &Speed) -> String {
    let k = m.cells.len();
    let limit = 2.0 * longest_cell_s(m, speed);
    let dir = dir.display();
    let mut s = String::new();
    let _ = writeln!(s, "#!/usr/bin/env bash");
    let _ = writeln!(
        s,
        "# AeroCharge: the paper's grid ({:?} budget, {:?} setup), one array task per cell.",
        m.budget, m.setup
    );
    let _ = writeln!(
        s,
        "# {} cells: {} episodes each, hidden {:?}, {} seeds ({} in the N sweep).",
        k, m.spec.episodes, m.spec.hidden, m.spec.seeds, m.spec.sweep_seeds
    );
    let _ = writeln!(
        s,
        "# Measured single-core speed (env steps/s) when this script was written:"
    );
    for (a, v) in &speed.steps_per_s {
        let _ = writeln!(s, "#   {a}: {v:.1}");
    }
    let _ = writeln!(
        s,
        "# Time limit: twice the longest cell at that speed ({:.0} s).",
        limit / 2.0
    );
    let _ = writeln!(s, "# Submit: sbatch {dir}/slurm.sh ; when every task is done: aerocharge experiment collect {dir}");
    let _ = writeln!(s, "#SBATCH --job-name=aerocharge-paper");
    let _ = writeln!(s, "#SBATCH --array=0-{}", k - 1);
    let _ = writeln!(s, "#SBATCH --cpus-per-task=1");
    let _ = writeln!(s, "#SBATCH --mem=4G");
    let _ = writeln!(s, "#SBATCH --time={}", hms(limit));
    let _ = writeln!(s, "#SBATCH --output={dir}/slurm/%A_%a.out");
    let _ = writeln!(s, "set -euo pipefail");
    let _ = writeln!(s, "AEROCHARGE=\"${{AEROCHARGE:-aerocharge}}\"");
    let _ = writeln!(
        s,
        "# a task killed at its limit resumes from its checkpoint when resubmitted"
    );
    let _ = writeln!(
        s,
        "\"$AEROCHARGE\" experiment cell --dir '{dir}' --index \"$SLURM_ARRAY_TASK_ID\""
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::{Budget, Setup};

    #[test]
    fn the_array_covers_every_cell() {
        let m = Manifest::new(
            Budget::Full,
            Setup::Recipe,
            aerocharge_core::Scenario::default(),
            None,
        )
        .unwrap();
        let speed = Speed {
            steps_per_s: vec![("sac".into(), 80.0), ("tqc".into(), 40.0)],
        };
        let s = script(&m, Path::new("/scratch/exp"), &speed);
        assert!(s.contains(&format!("#SBATCH --array=0-{}", m.cells.len() - 1)));
        // the longest: a TQC cell at N = 40, 12000 x 200 steps at 40 steps/s
        // scaled by (3 + 120) / 63: 117 143 s; twice that, in minutes, rounded up
        let want = 2.0 * 12_000.0 * 200.0 / 40.0 * (123.0 / 63.0);
        assert!((longest_cell_s(&m, &speed) * 2.0 - want).abs() < 1e-6);
        let minutes = (want / 60.0).ceil() as u64;
        assert!(
            s.contains(&format!(
                "#SBATCH --time={:02}:{:02}:00",
                minutes / 60,
                minutes % 60
            )),
            "{s}"
        );
        assert_eq!(hms(59.0), "00:01:00");
        assert_eq!(hms(3601.0), "01:01:00");
    }
}
