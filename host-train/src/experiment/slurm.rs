//! A Slurm job array for the grid: one array task per cell, each the same
//! CLI on one cell (`aerocharge experiment cell --dir DIR --index I`),
//! then `aerocharge experiment collect DIR` once they are done.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{ExperimentError, Manifest, MAIN_N};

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

/// A task's time limit, s: twice the longest cell at `speed`, and never
/// less than ten minutes nor than three times the grace, because Slurm may
/// send the `--signal` up to 60 s early and a limit inside the grace would
/// signal (and requeue) every task as soon as it starts.
pub fn time_limit_s(m: &Manifest, speed: &Speed, grace_s: u32) -> f64 {
    (2.0 * longest_cell_s(m, speed))
        .max(600.0)
        .max(3.0 * f64::from(grace_s) + 60.0)
}

/// What a cluster asks of a job, beyond the grid itself.
#[derive(Clone, Debug, PartialEq)]
pub struct SlurmOptions {
    /// `--partition` [the cluster's default].
    pub partition: Option<String>,
    /// `--account` [the user's default].
    pub account: Option<String>,
    /// `--qos` [the cluster's default].
    pub qos: Option<String>,
    /// `--mem` per task, a number with an optional K, M, G or T [4G].
    pub mem: String,
    /// At most this many tasks at once (`--array=0-K%N`) [no limit].
    pub throttle: Option<usize>,
    /// Where the tasks' logs go [`DIR/slurm`].
    pub log_dir: Option<PathBuf>,
    /// The `aerocharge` the script runs unless `AEROCHARGE` is set: the
    /// absolute path of the binary that wrote it.
    pub binary: PathBuf,
    /// Seconds before the time limit that Slurm signals the task
    /// (`--signal=B:USR1@S`), to checkpoint and requeue [120].
    pub grace_s: u32,
}

impl SlurmOptions {
    /// The defaults, running `binary`.
    pub fn new(binary: PathBuf) -> SlurmOptions {
        SlurmOptions {
            partition: None,
            account: None,
            qos: None,
            mem: "4G".into(),
            throttle: None,
            log_dir: None,
            binary,
            grace_s: 120,
        }
    }

    /// Refuses what would break the script: empty values, whitespace or
    /// quotes in a name, a memory size Slurm does not read, a zero
    /// throttle, a relative binary.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |what: String| Err(ExperimentError::Invalid { what });
        for (flag, v) in [
            ("--partition", &self.partition),
            ("--account", &self.account),
            ("--qos", &self.qos),
        ] {
            if let Some(v) = v {
                let ok = !v.is_empty()
                    && v.chars()
                        .all(|c| c.is_ascii_alphanumeric() || "-_.,".contains(c));
                if !ok {
                    return bad(format!(
                        "{flag} `{v}`: allowed letters, digits and - _ . , (no spaces or quotes)"
                    ));
                }
            }
        }
        let digits = self.mem.trim_end_matches(['K', 'M', 'G', 'T']);
        let suffixes = self.mem.len() - digits.len();
        if digits.is_empty()
            || suffixes > 1
            || !digits.chars().all(|c| c.is_ascii_digit())
            || digits.chars().all(|c| c == '0')
        {
            return bad(format!(
                "--mem `{}`: allowed a positive whole number with an optional K, M, G or T (4G)",
                self.mem
            ));
        }
        if self.throttle == Some(0) {
            return bad("--throttle 0: allowed 1 or more tasks at once".into());
        }
        let quoted = |p: &Path| p.to_str().is_some_and(|s| !s.contains(['\'', '\n']));
        if !self.binary.is_absolute() || !quoted(&self.binary) {
            return bad(format!(
                "the binary `{}`: allowed an absolute path without quotes",
                self.binary.display()
            ));
        }
        if let Some(l) = &self.log_dir {
            if !quoted(l) || l.to_str().is_some_and(|s| s.contains(' ')) {
                return bad(format!(
                    "--log-dir `{}`: allowed a path without spaces or quotes",
                    l.display()
                ));
            }
        }
        Ok(())
    }
}

/// The job-array script for the experiment in `dir`: one task per cell,
/// one CPU each, and a time limit of twice the longest cell at `speed`
/// (a compute node may be slower than the machine that measured it).
///
/// A task that reaches its limit or is preempted loses nothing: Slurm
/// signals the batch shell `grace_s` before the limit (`--signal=B:USR1`),
/// the script forwards SIGTERM to `experiment cell`, which checkpoints at
/// the end of its episode and exits with [`super::RESUMABLE`]; the script
/// then requeues the task (`--requeue`, `scontrol requeue`), and the
/// requeued task resumes from the checkpoint. A SIGTERM (a preemption, a
/// `scancel`) is forwarded the same way; Slurm requeues a preempted task
/// itself.
pub fn script(m: &Manifest, dir: &Path, speed: &Speed, o: &SlurmOptions) -> String {
    let k = m.cells.len();
    let limit = time_limit_s(m, speed, o.grace_s);
    let log = o.log_dir.clone().unwrap_or_else(|| dir.join("slurm"));
    let log = log.display();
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
        "# Time limit: twice the longest cell at that speed ({:.0} s), at least 10 minutes.",
        longest_cell_s(m, speed)
    );
    let _ = writeln!(s, "# Submit: sbatch {dir}/slurm.sh ; when every task is done: aerocharge experiment collect {dir}");
    let _ = writeln!(s, "# Progress: aerocharge experiment status {dir}");
    let _ = writeln!(s, "#SBATCH --job-name=aerocharge-paper");
    let throttle = o.throttle.map(|t| format!("%{t}")).unwrap_or_default();
    let _ = writeln!(s, "#SBATCH --array=0-{}{throttle}", k - 1);
    let _ = writeln!(s, "#SBATCH --cpus-per-task=1");
    let _ = writeln!(s, "#SBATCH --mem={}", o.mem);
    let _ = writeln!(s, "#SBATCH --time={}", hms(limit));
    let _ = writeln!(s, "#SBATCH --output={log}/%A_%a.out");
    let _ = writeln!(s, "#SBATCH --open-mode=append");
    for (flag, v) in [
        ("partition", &o.partition),
        ("account", &o.account),
        ("qos", &o.qos),
    ] {
        if let Some(v) = v {
            let _ = writeln!(s, "#SBATCH --{flag}={v}");
        }
    }
    let _ = writeln!(s, "#SBATCH --requeue");
    let _ = writeln!(s, "#SBATCH --signal=B:USR1@{}", o.grace_s);
    let _ = writeln!(s, "set -uo pipefail");
    let _ = writeln!(s, "AEROCHARGE=\"${{AEROCHARGE:-{}}}\"", o.binary.display());
    let _ = writeln!(
        s,
        "TASK=\"${{SLURM_ARRAY_JOB_ID:-0}}_${{SLURM_ARRAY_TASK_ID}}\""
    );
    let _ = writeln!(
        s,
        "\"$AEROCHARGE\" experiment cell --dir '{dir}' --index \"$SLURM_ARRAY_TASK_ID\" &"
    );
    let _ = writeln!(s, "CELL=$!");
    s.push_str(
        r#"# Stop the cell (it checkpoints at its episode's end and exits 75), then
# requeue the task when asked to ($1 = requeue): the requeued task resumes.
stop_cell() {
    kill -TERM "$CELL" 2>/dev/null
    status=0
    wait "$CELL" || status=$?
    if [ "$status" -eq 75 ] && [ "${1:-}" = requeue ]; then
        echo "task $TASK checkpointed before its time limit: requeued"
        if command -v scontrol >/dev/null 2>&1; then
            scontrol requeue "$TASK" || status=$?
        else
            echo "scontrol not found: resubmit task $TASK to resume it"
        fi
    fi
    exit "$status"
}
trap 'stop_cell requeue' USR1
trap 'stop_cell' TERM INT
status=0
wait "$CELL" || status=$?
exit "$status"
"#,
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
            None,
        )
        .unwrap();
        let speed = Speed {
            steps_per_s: vec![("sac".into(), 80.0), ("tqc".into(), 40.0)],
        };
        let s = script(
            &m,
            Path::new("/scratch/exp"),
            &speed,
            &SlurmOptions::new("/opt/bin/aerocharge".into()),
        );
        assert!(s.contains("AEROCHARGE=\"${AEROCHARGE:-/opt/bin/aerocharge}\""));
        assert!(s.contains("#SBATCH --mem=4G\n"));
        assert!(s.contains("#SBATCH --requeue\n#SBATCH --signal=B:USR1@120\n"));
        assert!(s.contains("#SBATCH --output=/scratch/exp/slurm/%A_%a.out"));
        assert!(!s.contains("--partition") && !s.contains("--qos"));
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
        // a grid of short cells still gets ten minutes: the signal comes
        // 120 s (and up to 60 s more) before the limit
        let smoke = Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            aerocharge_core::Scenario::default(),
            None,
            None,
        )
        .unwrap();
        assert_eq!(time_limit_s(&smoke, &speed, 120), 600.0);
        assert_eq!(time_limit_s(&smoke, &speed, 300), 960.0);
        assert_eq!(hms(59.0), "00:01:00");
        assert_eq!(hms(3601.0), "01:01:00");
    }

    #[test]
    fn cluster_options_reach_the_script_and_bad_ones_are_named() {
        let m = Manifest::new(
            Budget::Smoke,
            Setup::Recipe,
            aerocharge_core::Scenario::default(),
            None,
            None,
        )
        .unwrap();
        let speed = Speed {
            steps_per_s: vec![("sac".into(), 80.0)],
        };
        let o = SlurmOptions {
            partition: Some("gpu-short".into()),
            account: Some("proj_42".into()),
            qos: Some("normal".into()),
            mem: "6G".into(),
            throttle: Some(8),
            log_dir: Some("/scratch/logs".into()),
            ..SlurmOptions::new("/opt/bin/aerocharge".into())
        };
        o.validate().unwrap();
        let s = script(&m, Path::new("/scratch/exp"), &speed, &o);
        for line in [
            format!("#SBATCH --array=0-{}%8", m.cells.len() - 1),
            "#SBATCH --mem=6G".into(),
            "#SBATCH --partition=gpu-short".into(),
            "#SBATCH --account=proj_42".into(),
            "#SBATCH --qos=normal".into(),
            "#SBATCH --output=/scratch/logs/%A_%a.out".into(),
        ] {
            assert!(s.lines().any(|l| l == line), "{line} missing from\n{s}");
        }
        let refused = |o: SlurmOptions| match o.validate() {
            Err(ExperimentError::Invalid { what }) => what,
            other => panic!("{other:?}"),
        };
        let base = SlurmOptions::new("/opt/bin/aerocharge".into());
        for (o, names) in [
            (
                SlurmOptions {
                    partition: Some("a b".into()),
                    ..base.clone()
                },
                "--partition `a b`",
            ),
            (
                SlurmOptions {
                    qos: Some("x';rm".into()),
                    ..base.clone()
                },
                "--qos",
            ),
            (
                SlurmOptions {
                    mem: "4GB".into(),
                    ..base.clone()
                },
                "--mem `4GB`",
            ),
            (
                SlurmOptions {
                    mem: "0".into(),
                    ..base.clone()
                },
                "--mem `0`",
            ),
            (
                SlurmOptions {
                    throttle: Some(0),
                    ..base.clone()
                },
                "--throttle 0",
            ),
            (
                SlurmOptions::new("aerocharge".into()),
                "allowed an absolute path",
            ),
        ] {
            let what = refused(o);
            assert!(what.contains(names), "{what}");
        }
        for ok in ["512M", "16G", "1T", "2048"] {
            SlurmOptions {
                mem: ok.into(),
                ..base.clone()
            }
            .validate()
            .unwrap();
        }
    }
}
