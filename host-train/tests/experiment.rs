//! `aerocharge experiment` end to end on the `smoke` budget: every figure
//! and table, resuming without retraining, the Slurm array and `collect`
//! over cells trained by separate processes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::aerocharge;

fn ok(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    String::from_utf8_lossy(&out.stdout).into_owned() + &err
}

/// A Slurm cluster that answers with a node up (`scripts/slurm-local.sh`
/// starts one; `scripts/test.sh` does so and sets `AEROCHARGE_SLURM=required`,
/// under which a missing cluster fails the test instead of skipping it).
fn slurm_cluster() -> Result<(), String> {
    let up = Command::new("sinfo")
        .args(["-h", "-N", "-o", "%T"])
        .output()
        .map_err(|e| format!("sinfo: {e}"))
        .and_then(|o| {
            let t = String::from_utf8_lossy(&o.stdout).into_owned();
            if o.status.success()
                && t.lines()
                    .any(|l| ["idle", "mixed", "allocated"].contains(&l.trim()))
            {
                Ok(())
            } else {
                Err(format!(
                    "sinfo: no node up: {}{}",
                    t.trim(),
                    String::from_utf8_lossy(&o.stderr).trim()
                ))
            }
        });
    if let (Err(why), Ok("required")) = (&up, std::env::var("AEROCHARGE_SLURM").as_deref()) {
        panic!("AEROCHARGE_SLURM=required but {why}");
    }
    up
}

/// `sbatch --parsable ARGS`: the job id.
fn sbatch(args: &[&str]) -> String {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let id = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    id.split(';').next().unwrap().to_owned()
}

/// Waits until no task of `job` is pending or running (`squeue`), at most
/// `limit_s`.
fn wait_gone(job: &str, limit_s: u64) {
    let t0 = std::time::Instant::now();
    loop {
        let out = Command::new("squeue")
            .args(["-h", "-j", job, "-o", "%i %T"])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        if out.status.success() && text.trim().is_empty() {
            return;
        }
        assert!(
            t0.elapsed().as_secs() < limit_s,
            "job {job} still queued after {limit_s} s: {text}"
        );
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
}

/// Lines in a cell's `metrics.csv` (its header and one per episode).
fn logged_rows(cdir: &Path) -> usize {
    std::fs::read_to_string(cdir.join("metrics.csv")).map_or(0, |t| t.lines().count())
}

/// Waits until a cell's `metrics.csv` has `rows` lines, at most `limit_s`;
/// the lines it has then.
fn wait_for_rows(cdir: &Path, rows: usize, limit_s: u64) -> usize {
    let t0 = std::time::Instant::now();
    while logged_rows(cdir) < rows && t0.elapsed().as_secs() < limit_s {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    logged_rows(cdir)
}

fn fresh(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerocharge-exp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const FIGURES: [&str; 6] = [
    "fig3-training",
    "fig4-final",
    "fig5-sweep",
    "fig6-ablation",
    "fig6-ablation-final",
    "fig7-trajectory",
];

/// A PNG that decodes to its stated size, and an SVG that parses as XML
/// with an `<svg>` root.
fn assert_valid_figures(dir: &Path) {
    for f in FIGURES {
        let png = dir.join(format!("{f}.png"));
        let decoder = png::Decoder::new(std::fs::File::open(&png).expect("png written"));
        let mut reader = decoder.read_info().expect("a PNG header");
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).expect("PNG pixels decode");
        assert!(
            info.width >= 800 && info.height >= 500,
            "{f}: {}x{}",
            info.width,
            info.height
        );
        // not a blank page: more than one colour
        assert!(buf.iter().any(|&b| b != buf[0]), "{f}: blank");
        let svg = std::fs::read_to_string(dir.join(format!("{f}.svg"))).expect("svg written");
        let doc = roxmltree::Document::parse(&svg).expect("the SVG parses");
        assert_eq!(doc.root_element().tag_name().name(), "svg", "{f}");
        assert!(svg.contains("<text"), "{f}: labelled");
        // the final-measures figures carry both readings of fairness and
        // the operator's measures (issue 22)
        if f.contains("final") {
            for panel in [
                "per-slot Jain",
                "cumulative Jain (bit)",
                "total data",
                "worst-served",
            ] {
                assert!(svg.contains(panel), "{f}: no {panel} panel");
            }
        }
    }
}

fn mtimes(dir: &Path) -> Vec<(PathBuf, std::time::SystemTime)> {
    let mut v: Vec<_> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path().join("metrics.csv");
            let t = std::fs::metadata(&p).unwrap().modified().unwrap();
            (p, t)
        })
        .collect();
    v.sort();
    v
}

#[test]
fn smoke_budget_draws_every_figure_and_resumes_without_training() {
    let dir = fresh("smoke");
    let d = dir.to_str().unwrap();
    let text = ok(&aerocharge(&[
        "experiment",
        "paper",
        "--budget",
        "smoke",
        "--jobs",
        "2",
        "--out",
        d,
    ]));
    assert!(text.contains("31 cells"), "{text}");
    assert_valid_figures(&dir);
    // the table: 8 variants and 3 baselines at N = 20, 5 and 3 at each other N
    let table = std::fs::read_to_string(dir.join("table.csv")).unwrap();
    let rows: Vec<&str> = table.lines().skip(1).collect();
    assert_eq!(rows.len(), 11 + 3 * 8, "{table}");
    // the operator's measures beside the paper's
    let header = table.lines().next().unwrap();
    for m in [
        "f1_per_slot",
        "f1_cumulative",
        "total_data_bits",
        "final_jain",
        "worst_share",
    ] {
        assert!(header.contains(&format!(",{m}_mean,")), "{m}: {header}");
    }
    for v in [
        "sac-ppv", "sac", "td3", "tqc", "ppo", "sac+pfam", "sac+per", "sac+vrc", "planner", "tour",
        "greedy",
    ] {
        assert!(
            rows.iter().any(|r| r.starts_with(&format!("{v},20,"))),
            "{v}"
        );
    }
    for n in [10, 30, 40] {
        for v in [
            "sac-ppv", "sac", "td3", "tqc", "ppo", "planner", "tour", "greedy",
        ] {
            assert!(
                rows.iter().any(|r| r.starts_with(&format!("{v},{n},"))),
                "{v} {n}"
            );
        }
    }
    let md = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(md.contains("| SAC-PPV | 2 |"), "{md}");
    assert!(md.contains("(the paper, in f1: +10.80 %)"), "{md}");
    // the comparison in the operator's measures too, with its interval and power
    assert!(md.contains("| f1 cumulative | "), "{md}");
    assert!(md.contains("| total data | "), "{md}");
    assert!(md.contains("95 % bootstrap interval"), "{md}");
    assert!(md.contains("at 80 % power"), "{md}");
    assert!(
        md.contains("significant at 5 %"),
        "the verdict sentence: {md}"
    );
    let cells = std::fs::read_to_string(dir.join("cells.csv")).unwrap();
    assert_eq!(cells.lines().count(), 1 + 31);
    // finished cells keep no checkpoint (their replay buffer)
    assert!(!dir.join("runs/n20-sac-s0/checkpoint.bin").exists());
    assert!(dir.join("runs/n20-sac-s0/policy.bin").exists());

    // a second call trains nothing and rewrites no run
    let before = mtimes(&dir);
    let text = ok(&aerocharge(&[
        "experiment",
        "paper",
        "--budget",
        "smoke",
        "--jobs",
        "2",
        "--out",
        d,
    ]));
    assert!(text.contains("0 episodes to train"), "{text}");
    assert_eq!(mtimes(&dir), before);
    assert_eq!(
        std::fs::read_to_string(dir.join("table.csv")).unwrap(),
        table
    );

    // another grid in the same directory is refused, naming what is there
    let out = aerocharge(&[
        "experiment",
        "paper",
        "--budget",
        "smoke",
        "--seeds",
        "3",
        "--out",
        d,
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("holds a smoke/recipe (2 seeds"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn slurm_cells_in_separate_processes_collect_to_the_same_table() {
    let dir = fresh("slurm");
    let d = dir.to_str().unwrap();
    // cluster options are checked before anything is written
    let quoted = format!("{d}'q");
    for (flag, value, out, says) in [
        (
            "--mem",
            "4GB",
            d,
            "--mem `4GB`: allowed a positive whole number",
        ),
        ("--throttle", "0", d, "--throttle 0: allowed 1 or more"),
        (
            "--partition",
            "a;b",
            d,
            "--partition `a;b`: allowed letters",
        ),
        (
            "--mem",
            "4G",
            quoted.as_str(),
            "allowed a path without quotes",
        ),
    ] {
        let out = aerocharge(&[
            "experiment",
            "paper",
            "--budget",
            "smoke",
            "--emit",
            "slurm",
            flag,
            value,
            "--out",
            out,
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(says), "{err}");
    }
    assert!(!dir.exists());
    let text = ok(&aerocharge(&[
        "experiment",
        "paper",
        "--budget",
        "smoke",
        "--emit",
        "slurm",
        "--out",
        d,
    ]));
    assert!(text.contains("31 array tasks"), "{text}");
    let script = std::fs::read_to_string(dir.join("slurm.sh")).unwrap();
    assert!(script.contains("#SBATCH --array=0-30"), "{script}");
    // the binary that wrote it, by its absolute path, unless AEROCHARGE is set
    let me = Path::new(env!("CARGO_BIN_EXE_aerocharge"))
        .canonicalize()
        .unwrap();
    assert!(
        script.contains(&format!("AEROCHARGE=\"${{AEROCHARGE:-{}}}\"", me.display())),
        "{script}"
    );
    assert!(script.contains("#SBATCH --mem=4G") && script.contains("#SBATCH --requeue"));
    let status = ok(&aerocharge(&["experiment", "status", d]));
    assert!(
        status.contains("31 cells: 0 finished, 0 running, 0 stalled (checkpoint older than 600 s), 31 not started"),
        "{status}"
    );
    assert!(script.contains("#SBATCH --cpus-per-task=1"));
    assert!(script.contains("#SBATCH --time="));
    let syntax = Command::new("bash")
        .arg("-n")
        .arg(dir.join("slurm.sh"))
        .output()
        .unwrap();
    assert!(
        syntax.status.success(),
        "{}",
        String::from_utf8_lossy(&syntax.stderr)
    );
    // collect refuses an unfinished grid
    let out = aerocharge(&["experiment", "collect", d]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("31 of 31 cells not finished"));
    match slurm_cluster() {
        Ok(()) => {
            // the real thing: the array submitted with sbatch, every task
            // waited for with squeue
            let job = sbatch(&[dir.join("slurm.sh").to_str().unwrap()]);
            wait_gone(&job, 900);
            for i in 0..31 {
                let log = dir.join("slurm").join(format!("{job}_{i}.out"));
                let text = std::fs::read_to_string(&log).unwrap_or_default();
                assert!(
                    text.contains(&format!("[{}/31]", i + 1)),
                    "{}: {text}",
                    log.display()
                );
            }
            eprintln!("Slurm job {job}: 31 array tasks finished");
        }
        Err(why) => {
            // each array task as its own process, as Slurm would run them
            eprintln!("no Slurm cluster ({why}): each array task run by bash instead");
            for i in 0..31 {
                let out = Command::new("bash")
                    .arg(dir.join("slurm.sh"))
                    .env("AEROCHARGE", env!("CARGO_BIN_EXE_aerocharge"))
                    .env("SLURM_ARRAY_TASK_ID", i.to_string())
                    .output()
                    .unwrap();
                assert!(
                    out.status.success(),
                    "task {i}: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
            }
        }
    }
    let out = aerocharge(&["experiment", "cell", "--dir", d, "--index", "31"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--index 31: allowed 0..=30"));
    let status = ok(&aerocharge(&["experiment", "status", d]));
    assert!(
        status.contains("31 cells: 31 finished, 0 running"),
        "{status}"
    );
    ok(&aerocharge(&["experiment", "collect", d]));
    assert_valid_figures(&dir);
    // the same grid in one process
    let one = fresh("one");
    ok(&aerocharge(&[
        "experiment",
        "paper",
        "--budget",
        "smoke",
        "--jobs",
        "2",
        "--out",
        one.to_str().unwrap(),
    ]));
    for f in ["table.csv", "cells.csv"] {
        let a = std::fs::read_to_string(dir.join(f)).unwrap();
        let b = std::fs::read_to_string(one.join(f)).unwrap();
        if f == "cells.csv" {
            // wall times differ; everything else is the same
            let strip = |s: &str| -> Vec<String> {
                s.lines()
                    .map(|l| {
                        let mut c: Vec<&str> = l.split(',').collect();
                        c.remove(6);
                        c.join(",")
                    })
                    .collect()
            };
            assert_eq!(strip(&a), strip(&b));
        } else {
            assert_eq!(a, b, "{f}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&one);
}

#[test]
fn trajectory_plots_from_a_policy_and_bad_input() {
    let dir = fresh("traj");
    std::fs::create_dir_all(&dir).unwrap();
    let stem = dir.join("tour");
    let text = ok(&aerocharge(&[
        "plot",
        "trajectory",
        "--policy",
        "tour",
        "--seed",
        "2",
        "--out",
        stem.to_str().unwrap(),
    ]));
    assert!(text.contains("tour.png"), "{text}");
    assert!(dir.join("tour.png").exists() && dir.join("tour.svg").exists());
    let out = aerocharge(&[
        "plot",
        "trajectory",
        "--policy",
        "nope.bin",
        "--out",
        stem.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("neither a baseline"));
    let bad = dir.join("x.txt");
    std::fs::write(&bad, "x").unwrap();
    let out = aerocharge(&[
        "plot",
        "trajectory",
        "--track",
        bad.to_str().unwrap(),
        "--out",
        stem.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("give a SITL report (.json) or a bridge log (.csv)"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_task_signalled_before_its_limit_checkpoints_and_asks_to_be_requeued() {
    // a standard-budget cell (1000 episodes: long enough to signal in the
    // middle), its task script run as Slurm would, USR1 sent to the batch
    // shell as `--signal=B:USR1@120` does before the time limit
    use aerocharge_train::experiment::{slurm, Budget, Manifest, Setup};
    let dir = fresh("signal");
    let m = Manifest::new(
        Budget::Standard,
        Setup::Recipe,
        aerocharge_core::Scenario::default(),
        None,
        None,
    )
    .unwrap();
    m.open(&dir).unwrap();
    let speed = slurm::Speed {
        steps_per_s: vec![("sac".into(), 100.0)],
    };
    let me = Path::new(env!("CARGO_BIN_EXE_aerocharge"))
        .canonicalize()
        .unwrap();
    let o = slurm::SlurmOptions::new(me);
    o.validate().unwrap();
    std::fs::write(dir.join("slurm.sh"), slurm::script(&m, &dir, &speed, &o)).unwrap();
    let cell = &m.cells[0];
    let cdir = Manifest::cell_dir(&dir, cell);
    // an empty PATH: no scontrol (there is one where scripts/test.sh has
    // started a cluster, and job 77 is not in it), so the script says how to
    // resume instead; the script needs nothing but bash's builtins
    let empty = dir.join("no-bin");
    std::fs::create_dir_all(&empty).unwrap();
    let bash = ["/bin/bash", "/usr/bin/bash"]
        .into_iter()
        .find(|b| Path::new(b).is_file())
        .expect("bash");
    let task = Command::new(bash)
        .arg(dir.join("slurm.sh"))
        .env("SLURM_ARRAY_TASK_ID", "0")
        .env("SLURM_ARRAY_JOB_ID", "77")
        .env_remove("AEROCHARGE")
        .env("PATH", &empty)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // a few episodes in
    assert!(wait_for_rows(&cdir, 4, 60) >= 4, "the cell did not start");
    let kill = Command::new("kill")
        .args(["-USR1", &task.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = task.wait_with_output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "{text}");
    assert!(
        text.contains("task 77_0 checkpointed before its time limit: requeued"),
        "{text}"
    );
    assert!(
        text.contains("scontrol not found: resubmit task 77_0 to resume it"),
        "{text}"
    );
    assert!(text.contains("interrupted after"), "{text}");
    // the checkpoint holds every episode trained so far
    let episodes = logged_rows(&cdir) - 1;
    let ck = aerocharge_train::train::Checkpoint::read(&cdir).unwrap();
    assert_eq!(ck.episodes_done, episodes);
    assert!((3..1000).contains(&episodes), "{episodes}");
    let status = ok(&aerocharge(&[
        "experiment",
        "status",
        dir.to_str().unwrap(),
    ]));
    assert!(
        status.contains(&format!("{}: running, checkpoint", cell.id()))
            && status.contains(&format!("{episodes} of 1000 episodes")),
        "{status}"
    );
    let stalled = ok(&aerocharge(&[
        "experiment",
        "status",
        dir.to_str().unwrap(),
        "--stale-s",
        "0",
    ]));
    assert!(stalled.contains("1 stalled"), "{stalled}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_task_signalled_under_slurm_is_requeued_and_resumes_with_nothing_lost() {
    // a real Slurm task of a 30-episode cell signalled as the time limit
    // nears (`scancel --signal=USR1 --batch`, what `--signal=B:USR1@120`
    // sends): the script checkpoints the cell and requeues the task, which
    // Slurm runs again to the end; against the same cell trained straight
    // through in this process
    use aerocharge_train::experiment::{run_cell, slurm, Budget, Manifest, Setup};
    if let Err(why) = slurm_cluster() {
        eprintln!("skipped: no Slurm cluster ({why}); scripts/slurm-local.sh starts one");
        return;
    }
    let dir = fresh("requeue");
    let mut m = Manifest::new(
        Budget::Smoke,
        Setup::Recipe,
        aerocharge_core::Scenario::default(),
        None,
        None,
    )
    .unwrap();
    m.spec.episodes = 30;
    m.open(&dir).unwrap();
    let me = Path::new(env!("CARGO_BIN_EXE_aerocharge"))
        .canonicalize()
        .unwrap();
    let speed = slurm::Speed {
        steps_per_s: vec![("sac".into(), 100.0)],
    };
    let o = slurm::SlurmOptions::new(me);
    std::fs::write(dir.join("slurm.sh"), slurm::script(&m, &dir, &speed, &o)).unwrap();
    std::fs::create_dir_all(dir.join("slurm")).unwrap();
    // the cheapest cell, SAC at N = 10, is task `index`
    let index = m
        .cells
        .iter()
        .position(|c| c.variant == "sac" && c.n == 10)
        .expect("a SAC cell at N = 10");
    let cell = &m.cells[index];
    let cdir = Manifest::cell_dir(&dir, cell);
    let job = sbatch(&[
        &format!("--array={index}"),
        dir.join("slurm.sh").to_str().unwrap(),
    ]);
    assert!(wait_for_rows(&cdir, 6, 120) >= 6, "the task did not start");
    let task = format!("{job}_{index}");
    let signal = Command::new("scancel")
        .args(["--signal=USR1", "--batch", &task])
        .output()
        .unwrap();
    assert!(
        signal.status.success(),
        "{}",
        String::from_utf8_lossy(&signal.stderr)
    );
    // requeued, run again, finished. Slurm holds a requeued job until its
    // old credential has expired (about 150 s here); releasing it sooner
    // (`scontrol update StartTime=now`) was tried and got the task killed
    // at launch with "Job credential revoked"
    let t0 = std::time::Instant::now();
    while !cdir.join("final.json").is_file() && t0.elapsed().as_secs() < 600 {
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    wait_gone(&job, 60);
    let log = std::fs::read_to_string(dir.join("slurm").join(format!("{task}.out"))).unwrap();
    assert!(
        log.contains(&format!(
            "task {task} checkpointed before its time limit: requeued"
        )),
        "{log}"
    );
    assert!(log.contains("interrupted after"), "{log}");
    assert!(
        log.contains(&format!("[{}/", index + 1)),
        "the requeued task finished the cell: {log}"
    );
    let show = Command::new("scontrol")
        .args(["show", "job", &task])
        .output()
        .unwrap();
    let show = String::from_utf8_lossy(&show.stdout);
    assert!(show.contains("Restarts=1"), "{show}");
    // nothing lost or trained twice: the same rows (but wall time), the
    // same policy, as one uninterrupted run of the cell
    let whole = fresh("requeue-whole");
    m.open(&whole).unwrap();
    run_cell(&whole, &m, cell, false, || {}).unwrap();
    let rows = |d: &Path| -> Vec<String> {
        std::fs::read_to_string(Manifest::cell_dir(d, cell).join("metrics.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').map_or(l, |(a, _)| a).to_owned())
            .collect()
    };
    assert_eq!(rows(&dir).len(), 31);
    assert_eq!(rows(&dir), rows(&whole));
    let blob = |d: &Path| std::fs::read(Manifest::cell_dir(d, cell).join("policy.bin")).unwrap();
    assert_eq!(blob(&dir), blob(&whole));
    let stopped = log
        .lines()
        .find(|l| l.contains("interrupted after"))
        .unwrap_or_default();
    eprintln!("Slurm task {task}: {stopped}; requeued (Restarts=1) and finished");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&whole);
}
