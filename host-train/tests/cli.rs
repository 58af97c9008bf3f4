//! The `aerocharge` binary end to end: good input works, bad input ends with
//! one line on stderr and a non-zero exit, never a panic.

use std::path::PathBuf;
use std::process::{Command, Output};

mod common;
use common::aerocharge;

fn tmp(name: &str, content: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aerocharge-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    p
}

/// Asserts a clean failure whose single stderr line contains `needle`.
fn fails_with(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, got {err}");
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(err.contains(needle), "`{needle}` not in {err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// Asserts a usage error from clap (exit code 2) that names `needle` and,
/// for a bad choice, lists the choices `choices`.
fn usage_error(out: &Output, needle: &str, choices: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(err.contains(needle), "`{needle}` not in {err}");
    for c in choices {
        assert!(err.contains(c), "choice `{c}` not listed in {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

/// Asserts a clean failure whose last stderr line is the error containing
/// `needle` (commands that show progress on stderr first: the bridge).
fn fails_last_with(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let last = err.trim_end().lines().last().unwrap_or("");
    assert!(last.starts_with("error: "), "{err}");
    assert!(last.contains(needle), "`{needle}` not in {last}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn scenario_prints_every_default() {
    let out = aerocharge(&["scenario"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for key in [
        "n_sensors = 20",
        "d_max_m = 72.0",
        "noise_dbm = -110.0",
        "fairness = \"per-slot\"",
    ] {
        assert!(text.contains(key), "{key} missing:\n{text}");
    }
    // the BLS positions drawn from placement_seed, not `sensors = []`; the
    // printed scenario flies the same episodes as the defaults
    let line = text.lines().find(|l| l.starts_with("sensors = ")).unwrap();
    assert_eq!(line.matches('[').count(), 21, "{line}");
    let printed = tmp("printed.toml", &text);
    let eval = |extra: &[&str]| {
        let mut args = vec!["evaluate", "--policy", "tour", "--episodes", "2"];
        args.extend_from_slice(extra);
        String::from_utf8(aerocharge(&args).stdout).unwrap()
    };
    assert_eq!(eval(&[]), eval(&["--scenario", printed.to_str().unwrap()]));
    // and a file overrides
    let f = tmp("s.toml", "n_sensors = 5\nchannel = \"random\"\n");
    let out = aerocharge(&["scenario", "--scenario", f.to_str().unwrap()]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("n_sensors = 5") && text.contains("channel = \"random\""));
}

#[test]
fn bad_scenarios_name_file_line_or_field() {
    fails_with(
        &aerocharge(&["scenario", "--scenario", "/no/such/file.toml"]),
        "/no/such/file.toml",
    );
    let f = tmp("bad1.toml", "slots = 10\naltitude_m = = 3\n");
    fails_with(
        &aerocharge(&["scenario", "--scenario", f.to_str().unwrap()]),
        "bad1.toml:2:",
    );
    let f = tmp("bad2.toml", "p_u_min_w = 0\n");
    fails_with(
        &aerocharge(&["scenario", "--scenario", f.to_str().unwrap()]),
        "`p_u_min_w` = 0: allowed a finite number > 0",
    );
    // each thing said once (the cause is not repeated by the chain)
    let out = aerocharge(&["scenario", "--scenario", "/no/such/file.toml"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
    let f = tmp("bad3.toml", "n_sensors = 65\n");
    fails_with(
        &aerocharge(&[
            "evaluate",
            "--policy",
            "tour",
            "--scenario",
            f.to_str().unwrap(),
        ]),
        "[1, 64]",
    );
}

#[test]
fn trace_round_trip_and_errors() {
    let actions = tmp("a.csv", "u1,u2,u3\n1,0,1\n0,1,-1\n");
    let out_csv = actions.with_file_name("trace.csv");
    let out = aerocharge(&[
        "trace",
        "--actions",
        actions.to_str().unwrap(),
        "--seed",
        "3",
        "--out",
        out_csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&out_csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[0].ends_with(",data_18,data_19"));
    assert!(lines[1].starts_with("1,120,100,10,"), "{}", lines[1]);
    assert!(lines[2].starts_with("2,120,120,1,"), "{}", lines[2]);

    let bad = tmp("b.csv", "u1,u2,u3\n0,0,0\n0,0,0,0\n");
    fails_with(
        &aerocharge(&["trace", "--actions", bad.to_str().unwrap()]),
        "b.csv:3: 4 columns",
    );
    let bad = tmp("c.csv", "u1,u2,u3\n0,x,0\n");
    fails_with(
        &aerocharge(&["trace", "--actions", bad.to_str().unwrap()]),
        "c.csv:2: column u2: `x`",
    );
    fails_with(
        &aerocharge(&["trace", "--actions", "/no/actions.csv"]),
        "/no/actions.csv",
    );
}

#[test]
fn evaluate_writes_json_and_rejects_unknown_policy() {
    let json = tmp("e.json", "");
    let out = aerocharge(&[
        "evaluate",
        "--policy",
        "greedy",
        "--episodes",
        "3",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.contains("f1_over_f2") && table.contains("final_jain"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["episodes"].as_array().unwrap().len(), 3);
    assert_eq!(v["summary"][0]["metric"], "f1");
    assert!(v["summary"][0]["ci95"].as_f64().unwrap() >= 0.0);
    fails_with(
        &aerocharge(&["evaluate", "--policy", "sac"]),
        "neither a baseline",
    );
    usage_error(
        &aerocharge(&["evaluate", "--policy", "tour", "--episodes", "0"]),
        "invalid value '0' for '--episodes",
        &[],
    );
}

#[test]
fn evaluate_across_layouts_pairs_the_first_policy_with_the_others() {
    let sc = tmp("layouts.toml", "slots = 30\n");
    let json = tmp("layouts.json", "");
    let out = aerocharge(&[
        "evaluate",
        "--scenario",
        sc.to_str().unwrap(),
        "--layouts",
        "3",
        "--layout-seed",
        "77",
        "--episodes",
        "2",
        "--policy",
        "tour",
        "hover",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(
        table.contains("tour vs hover on 3 layouts (placement seeds 77..), 2 episodes each"),
        "{table}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let layouts = v["evaluations"][0]["layouts"].as_array().unwrap();
    assert_eq!(layouts.len(), 3);
    assert_eq!(layouts[2]["placement_seed"], 79);
    let paired = v["paired_with_first"][0].as_array().unwrap();
    let data = paired
        .iter()
        .find(|r| r["metric"] == "total_data_bits")
        .unwrap();
    assert_eq!(
        data["better"].as_u64().unwrap() + data["worse"].as_u64().unwrap(),
        3
    );
    // a scenario that lists its BLSs cannot be flown on other layouts
    let fixed = tmp("fixed.toml", "n_sensors = 1\nsensors = [[10.0, 10.0]]\n");
    fails_with(
        &aerocharge(&[
            "evaluate",
            "--scenario",
            fixed.to_str().unwrap(),
            "--layouts",
            "2",
            "--policy",
            "tour",
        ]),
        "remove `sensors`",
    );
    usage_error(
        &aerocharge(&["evaluate", "--policy", "tour", "--layout-seed", "5"]),
        "--layouts",
        &[],
    );
}

#[test]
fn train_then_evaluate_through_the_kernel() {
    let sc = tmp("small.toml", "slots = 20\nn_sensors = 4\n");
    let dir = std::env::temp_dir().join(format!("aerocharge-cli-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = aerocharge(&[
        "train",
        "--algo",
        "sac",
        "--per",
        "--scenario",
        sc.to_str().unwrap(),
        "--episodes",
        "3",
        "--learning-starts",
        "20",
        "--hidden",
        "8,8",
        "--eval-every",
        "1",
        "--final-episodes",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("sac+per vs tour"), "{stdout}");
    for f in [
        "config.toml",
        "metrics.csv",
        "eval.csv",
        "checkpoint.bin",
        "policy.bin",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let policy = dir.join("policy.bin");
    let out = aerocharge(&[
        "evaluate",
        "--policy",
        policy.to_str().unwrap(),
        "--episodes",
        "2",
        "--scenario",
        sc.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // the policy was trained on 4 sensors: the default scenario's 20 do not fit
    fails_with(
        &aerocharge(&[
            "evaluate",
            "--policy",
            policy.to_str().unwrap(),
            "--episodes",
            "1",
        ]),
        "observations of 10 values",
    );
    // int8: quantize with its report, then fly it through the int8 kernel
    let q8 = dir.join("policy_q8.bin");
    let out = aerocharge(&[
        "quantize",
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        q8.to_str().unwrap(),
        "--scenario",
        sc.to_str().unwrap(),
        "--samples",
        "200",
        "--episodes",
        "2",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("f1 over 2 episodes: float") && text.contains("int8"),
        "{text}"
    );
    let out = aerocharge(&[
        "evaluate",
        "--policy",
        q8.to_str().unwrap(),
        "--episodes",
        "2",
        "--scenario",
        sc.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    fails_with(
        &aerocharge(&[
            "quantize",
            "--policy",
            q8.to_str().unwrap(),
            "--out",
            "/tmp/x.bin",
            "--scenario",
            sc.to_str().unwrap(),
        ]),
        "bad magic",
    );
    // a corrupt blob is a typed one-line error
    let mut bytes = std::fs::read(&policy).unwrap();
    let n = bytes.len();
    bytes[n - 3] ^= 0xFF;
    let bad = tmp("bad.bin", "");
    std::fs::write(&bad, &bytes).unwrap();
    fails_with(
        &aerocharge(&[
            "evaluate",
            "--policy",
            bad.to_str().unwrap(),
            "--scenario",
            sc.to_str().unwrap(),
        ]),
        "checksum mismatch",
    );
    std::fs::write(&bad, &bytes[..n / 2]).unwrap();
    fails_with(
        &aerocharge(&[
            "evaluate",
            "--policy",
            bad.to_str().unwrap(),
            "--scenario",
            sc.to_str().unwrap(),
        ]),
        "truncated",
    );
    // --resume refuses what it would otherwise ignore
    let d = dir.to_str().unwrap();
    for extra in [
        &["--hidden", "8,8"][..],
        &["--pfam"][..],
        &["--seed", "3"][..],
        &["--algo", "td3"][..],
        &["--scenario", "s.toml"][..],
        &["--learning-starts", "5"][..],
    ] {
        let mut args = vec!["train", "--resume", d];
        args.extend_from_slice(extra);
        usage_error(&aerocharge(&args), "cannot be used with", &[extra[0]]);
    }
    // resume a finished run with more episodes
    let out = aerocharge(&[
        "train",
        "--resume",
        dir.to_str().unwrap(),
        "--episodes",
        "4",
        "--final-episodes",
        "1",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows, 5);
}

#[test]
fn sitl_and_bridge_reject_bad_settings() {
    fails_with(
        &aerocharge(&["sitl", "--listen", "127.0.0.1:0", "--drop", "2"]),
        "sitl setting `drop` = 2: allowed in [0, 1]",
    );
    fails_with(
        &aerocharge(&["sitl", "--listen", "127.0.0.1:0", "--blackout", "5"]),
        "expected T0..T1",
    );
    fails_with(
        &aerocharge(&["sitl", "--listen", "127.0.0.1:0", "--origin", "60;80"]),
        "--origin `60;80`: expected X,Y in metres",
    );
    fails_with(
        &aerocharge(&["sitl", "--listen", "127.0.0.1:0", "--origin", "60,north"]),
        "`north` is not a number",
    );
    fails_with(
        &aerocharge(&["sitl", "--listen", "127.0.0.1:0", "--heading", "400"]),
        "sitl setting `heading_deg` = 400: allowed in [-360, 360]",
    );
    usage_error(
        &aerocharge(&["sitl", "--listen", "127.0.0.1:0", "--flavour", "inav"]),
        "invalid value 'inav' for '--flavour",
        &["ardupilot", "px4"],
    );
    // an alias of the old parser still works: arducopter is ardupilot
    // (refused here for the drop rate, after the flavour was accepted)
    fails_with(
        &aerocharge(&[
            "sitl",
            "--listen",
            "127.0.0.1:0",
            "--flavour",
            "arducopter",
            "--drop",
            "2",
        ]),
        "sitl setting `drop` = 2",
    );
    for (cmd, flag, bad, choices) in [
        ("bridge", "--end", "hover", &["rtl", "land"][..]),
        ("bridge", "--autopilot", "inav", &["ardupilot", "px4"][..]),
        (
            "bridge",
            "--on-signal",
            "panic",
            &["rtl", "land", "hold"][..],
        ),
        ("sitl", "--dynamics", "plane", &["copter", "agile"][..]),
        (
            "train",
            "--algo",
            "dqn",
            &["sac-ppv", "sac", "td3", "tqc", "ppo"][..],
        ),
    ] {
        let mut args = vec![cmd, flag, bad];
        args.extend_from_slice(match cmd {
            "bridge" => &["--policy", "p.bin", "--connect", "udpout:127.0.0.1:9"][..],
            "sitl" => &["--listen", "127.0.0.1:0"][..],
            _ => &["--out", "/tmp/never"][..],
        });
        usage_error(
            &aerocharge(&args),
            &format!("invalid value '{bad}' for '{flag}"),
            choices,
        );
    }
    let bogus = tmp("bogus.bin", "not a policy");
    let b = bogus.to_str().unwrap();
    fails_with(
        &aerocharge(&["bridge", "--policy", b, "--connect", "udpout:127.0.0.1:9"]),
        "policy",
    );
    fails_with(
        &aerocharge(&[
            "bridge",
            "--policy",
            "/nonexistent.bin",
            "--connect",
            "udpout:127.0.0.1:9",
        ]),
        "cannot read",
    );
}

/// A tiny PPO policy trained through the binary into `dir/run`; its path.
fn tiny_policy(dir: &std::path::Path, episodes: &str, hidden: &str) -> PathBuf {
    let run = dir.join("run");
    let out = aerocharge(&[
        "train",
        "--algo",
        "ppo",
        "--episodes",
        episodes,
        "--hidden",
        hidden,
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    run.join("policy.bin")
}

/// `aerocharge sitl` at 10x on a free loopback UDP port with `extra`
/// arguments; the process and its `HOST:PORT`.
fn spawn_sitl(flavour: &str, extra: &[&str]) -> (std::process::Child, String) {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let listen = format!("127.0.0.1:{port}");
    let child = Command::new(env!("CARGO_BIN_EXE_aerocharge"))
        .args([
            "sitl",
            "--listen",
            &listen,
            "--flavour",
            flavour,
            "--speedup",
            "10",
        ])
        .args(extra)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    (child, listen)
}

#[test]
fn bridge_flies_the_sitl_vehicle_through_the_cli() {
    let dir = std::env::temp_dir().join(format!("aerocharge-cli-sitl-{}", std::process::id()));
    let policy = tiny_policy(&dir, "20", "16,16");
    let scenario = tmp("short.toml", "slots = 10\n");
    let sitl_json = dir.join("sitl.json");
    let (mut sitl, listen) = spawn_sitl(
        "ardupilot",
        &[
            "--ready-delay",
            "5",
            "--max-time",
            "300",
            "--scenario",
            scenario.to_str().unwrap(),
            "--out",
            sitl_json.to_str().unwrap(),
        ],
    );
    let log = dir.join("bridge.csv");
    let out = aerocharge(&[
        "bridge",
        "--policy",
        policy.to_str().unwrap(),
        "--connect",
        &format!("udpout:{listen}"),
        "--time-scale",
        "10",
        "--scenario",
        scenario.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
    ]);
    let status = sitl.wait().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(status.success());
    assert!(stdout.starts_with("Completed: 10 slots flown"), "{stdout}");
    let csv = std::fs::read_to_string(&log).unwrap();
    let kind = |l: &str| l.split(',').nth(1).map(str::to_owned);
    assert_eq!(
        csv.lines()
            .filter(|l| kind(l).as_deref() == Some("slot"))
            .count(),
        10
    );
    assert!(csv
        .lines()
        .any(|l| l.contains("MAV_CMD_NAV_TAKEOFF accepted")));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sitl_json).unwrap()).unwrap();
    assert_eq!(report["slots_scored"], 10);
    assert_eq!(report["landed"], true);
    assert!(report["metrics"]["f2"].as_f64().unwrap() > 0.0);
    // both records of the flight draw as a trajectory
    for (track, stem) in [(&sitl_json, "flown-sitl"), (&log, "flown-bridge")] {
        let stem = dir.join(stem);
        let out = aerocharge(&[
            "plot",
            "trajectory",
            "--track",
            track.to_str().unwrap(),
            "--scenario",
            scenario.to_str().unwrap(),
            "--out",
            stem.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let png = std::fs::read(stem.with_extension("png")).unwrap();
        assert_eq!(&png[..4], b"\x89PNG");
        assert!(stem.with_extension("svg").exists());
    }
}

#[test]
fn a_refused_handshake_fails_cleanly_and_keeps_the_report() {
    let dir = std::env::temp_dir().join(format!("aerocharge-cli-refused-{}", std::process::id()));
    let policy = tiny_policy(&dir, "10", "8,8");
    let (mut sitl, listen) = spawn_sitl("px4", &["--max-time", "60", "--ready-delay", "0"]);
    let report = dir.join("report.json");
    let out = aerocharge(&[
        "bridge",
        "--policy",
        policy.to_str().unwrap(),
        "--connect",
        &format!("udpout:{listen}"),
        "--autopilot",
        "ardupilot",
        "--time-scale",
        "10",
        "--report",
        report.to_str().unwrap(),
    ]);
    let _ = sitl.kill();
    let _ = sitl.wait();
    fails_last_with(&out, "MAV_CMD_DO_SET_MODE refused: MAV_RESULT_DENIED");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(
        r["outcome"]["Aborted"].as_str().unwrap().contains("DENIED"),
        "{}",
        r["outcome"]
    );
    assert!(
        r["events"].as_array().unwrap().len() >= 4,
        "the handshake so far is kept"
    );
}

#[test]
fn recipe_config_best_policy_compare_trace_and_diagnose() {
    let sc = tmp(
        "ego.toml",
        "slots = 20\nn_sensors = 4\nobservation = \"ego\"\nreward = \"slot-ratio\"\n",
    );
    let cfg = tmp(
        "recipe.toml",
        "[train]\nalgo = \"sac\"\nper = false\nwarmup = \"tour\"\nlearning_starts = 30\nthreads = 1\n\
         [train.sac]\nhidden = [8, 8]\npfam = false\nvrc = false\n",
    );
    let dir = std::env::temp_dir().join(format!("aerocharge-cli-recipe-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (s, d) = (sc.to_str().unwrap(), dir.to_str().unwrap());
    let out = aerocharge(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        s,
        "--episodes",
        "4",
        "--eval-every",
        "2",
        "--final-episodes",
        "2",
        "--out",
        d,
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("best evaluation after episode"), "{stdout}");
    let toml = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    for key in [
        "warmup = \"tour\"",
        "learning_starts = 30",
        "observation = \"ego\"",
        "reward = \"slot-ratio\"",
    ] {
        assert!(toml.contains(key), "{key} not in\n{toml}");
    }
    let best = dir.join("policy-best.bin");
    let json = std::fs::read_to_string(dir.join("best.json")).unwrap();
    assert!(json.contains("\"episodes\""), "{json}");
    // several policies side by side, one column each
    let trace = dir.join("trace.csv");
    let out = aerocharge(&[
        "evaluate",
        "--scenario",
        s,
        "--episodes",
        "2",
        "--policy",
        best.to_str().unwrap(),
        dir.join("policy.bin").to_str().unwrap(),
        "tour",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("vs tour"), "{text}");
    let f1 = text.lines().find(|l| l.starts_with("f1 ")).unwrap();
    assert_eq!(f1.matches("+-").count(), 3, "{f1}");
    // one policy's first episode, slot by slot
    let out = aerocharge(&[
        "evaluate",
        "--scenario",
        s,
        "--episodes",
        "1",
        "--policy",
        "tour",
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let csv = std::fs::read_to_string(&trace).unwrap();
    assert_eq!(csv.lines().count(), 21);
    assert!(csv.starts_with("t,x,y,p_u,"));
    fails_with(
        &aerocharge(&[
            "evaluate",
            "--policy",
            "tour",
            "hover",
            "--trace",
            trace.to_str().unwrap(),
        ]),
        "--trace takes one --policy",
    );
    // the critic against Monte-Carlo returns
    let out = aerocharge(&["diagnose", "--run", d, "--episodes", "2", "--bucket", "10"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("critic against soft Monte-Carlo returns, 2 episodes"),
        "{text}"
    );
    assert_eq!(text.lines().count(), 2 + 3, "{text}");
    // --config replaces the preset: an --algo beside it is refused, not ignored
    let out = aerocharge(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--algo",
        "td3",
        "--out",
        d,
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with '--algo"));
    // a bad config names the field
    let bad = tmp("bad-recipe.toml", "[train]\nupdates_per_step = 0\n");
    fails_with(
        &aerocharge(&["train", "--config", bad.to_str().unwrap(), "--out", d]),
        "updates_per_step",
    );
}

#[test]
fn sigterm_stops_the_mission_commands_rtl_and_keeps_log_and_report() {
    let dir = std::env::temp_dir().join(format!("aerocharge-cli-signal-{}", std::process::id()));
    let policy = tiny_policy(&dir, "10", "8,8");
    let scenario = tmp("signal.toml", "slots = 60\n");
    let sitl_json = dir.join("sitl.json");
    let (mut sitl, listen) = spawn_sitl(
        "ardupilot",
        &[
            "--ready-delay",
            "0",
            "--max-time",
            "400",
            "--scenario",
            scenario.to_str().unwrap(),
            "--out",
            sitl_json.to_str().unwrap(),
        ],
    );
    let (log, report) = (dir.join("signal.csv"), dir.join("signal.json"));
    let bridge = Command::new(env!("CARGO_BIN_EXE_aerocharge"))
        .args([
            "bridge",
            "--policy",
            policy.to_str().unwrap(),
            "--connect",
            &format!("udpout:{listen}"),
            "--time-scale",
            "10",
            "--scenario",
            scenario.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // wait for the mission to be 5 slots in (the log is flushed per slot)
    let slots = |text: &str| {
        text.lines()
            .filter(|l| l.split(',').nth(1) == Some("slot"))
            .count()
    };
    let started = std::time::Instant::now();
    while slots(&std::fs::read_to_string(&log).unwrap_or_default()) < 5 {
        assert!(
            started.elapsed().as_secs() < 60,
            "the mission never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let killed = Command::new("kill")
        .args(["-TERM", &bridge.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = bridge.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("error: interrupted: Rtl commanded (accepted)"),
        "{stderr}"
    );
    let csv = std::fs::read_to_string(&log).unwrap();
    let flown = slots(&csv);
    assert!((5..60).contains(&flown), "{flown} slots in the log");
    assert!(csv.contains(",Signal,") && csv.contains("MAV_CMD_NAV_RETURN_TO_LAUNCH accepted"));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(
        r["outcome"]["Aborted"]
            .as_str()
            .unwrap()
            .contains("interrupted"),
        "{}",
        r["outcome"]
    );
    assert_eq!(r["slots"].as_array().unwrap().len(), flown);
    // the vehicle flew home and landed on RTL
    let status = sitl.wait().unwrap();
    assert!(status.success());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sitl_json).unwrap()).unwrap();
    assert_eq!(v["final_mode"], "RTL");
    assert_eq!(v["landed"], true);
}

#[test]
fn fast_math_reports_what_it_costs_the_shipped_policy() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let (p, s) = (
        root.join("policies/paper-metric.bin"),
        root.join("policies/paper-metric.toml"),
    );
    let json = tmp("fast.json", "");
    let out = aerocharge(&[
        "fast-math",
        "--policy",
        p.to_str().unwrap(),
        "--scenario",
        s.to_str().unwrap(),
        "--samples",
        "500",
        "--episodes",
        "3",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("fast-math against libm"), "{text}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // micromath's exp is within a few 1e-3: the actions differ, a little
    let worst = v["uniform_max"].as_f64().unwrap();
    assert!(worst > 0.0 && worst < 5e-3, "{worst}");
    let (a, b) = (
        v["f1_reference"].as_f64().unwrap(),
        v["f1_other"].as_f64().unwrap(),
    );
    assert!(a > 1000.0 && (a - b).abs() < 0.01 * a, "{a} vs {b}");
    // `math --against horner`: core's own exp, which this actor (no SimAM,
    // so no exp at all) does not even call: the same actions exactly
    let out = aerocharge(&[
        "math",
        "--against",
        "horner",
        "--policy",
        p.to_str().unwrap(),
        "--scenario",
        s.to_str().unwrap(),
        "--samples",
        "200",
        "--episodes",
        "2",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("horner against libm") && text.contains("max 0.000e0"),
        "{text}"
    );
}

#[test]
fn bench_env_steps_random_or_constant_actions() {
    let out = aerocharge(&["bench", "env", "--steps", "500"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.starts_with("env: 500 steps in ") && text.contains("uniform random actions"),
        "{text}"
    );
    let out = aerocharge(&["bench", "env", "--steps", "500", "--action", "0.3,-0.2,1"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("the constant action [0.3, -0.2, 1.0]"),
        "{text}"
    );
    fails_with(
        &aerocharge(&["bench", "env", "--steps", "5", "--action", "0,NaN,1"]),
        "--action [0.0, NaN, 1.0]: allowed three finite numbers",
    );
    fails_with(
        &aerocharge(&["bench", "env", "--action", "0,1"]),
        "--action [0.0, 1.0]: allowed three finite numbers",
    );
}

#[test]
fn es_and_residual_flights_refuse_bad_input_and_fly_their_blob() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let committed = root.join("docs/results/residual/es-copter.bin");
    let copter = root.join("docs/results/operator-bc/scenario-copter.toml");
    // a residual blob's header says what it reads: flown in a scenario of
    // another observation it is refused, naming both
    let ego = tmp("ego.toml", "observation = \"ego\"\nmotion = \"copter\"\n");
    fails_with(
        &aerocharge(&[
            "evaluate",
            "--scenario",
            ego.to_str().unwrap(),
            "--policy",
            committed.to_str().unwrap(),
        ]),
        "policy (a residual of rho 0.3 on the planner) takes Operator observations of 87 \
         values and the planner's 3-value action; the scenario gives Ego with 63",
    );
    // the committed correction flies as one, by its header alone
    let out = aerocharge(&[
        "evaluate",
        "--episodes",
        "2",
        "--scenario",
        copter.to_str().unwrap(),
        "--policy",
        committed.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // es: settings out of range are named; a run writes its files and resumes
    let dir = std::env::temp_dir().join(format!("aerocharge-cli-es-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    fails_with(
        &aerocharge(&["es", "--population", "5", "--out", dir.to_str().unwrap()]),
        "es field `population`: allowed an even number >= 2",
    );
    fails_with(
        &aerocharge(&["es", "--win-scale=-1", "--out", dir.to_str().unwrap()]),
        "es field `win_scale`: allowed finite and >= 0",
    );
    let small = tmp(
        "es.toml",
        "slots = 20\nn_sensors = 4\nobservation = \"operator\"\n",
    );
    let args = [
        "es",
        "--scenario",
        small.to_str().unwrap(),
        "--iterations",
        "1",
        "--episodes",
        "1",
        "--population",
        "2",
        "--hidden",
        "4",
        "--out",
        dir.to_str().unwrap(),
    ];
    let out = aerocharge(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = aerocharge(&["es", "--resume", dir.to_str().unwrap(), "--iterations", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("es.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    fails_with(
        &aerocharge(&["es", "--resume", root.join("policies").to_str().unwrap()]),
        "checkpoint.bin",
    );
}

#[test]
fn view_refuses_what_it_cannot_show_by_name() {
    let run = aerocharge;
    fails_with(&run(&["view"]), "nothing to show");
    let junk = tmp("view-junk.csv", "a,b\n1,2\n");
    fails_with(
        &run(&["view", junk.to_str().unwrap()]),
        "neither a trace or bridge CSV",
    );
    let other = tmp("view-other.json", "{\"x\": 1}\n");
    fails_with(
        &run(&["view", other.to_str().unwrap()]),
        "of no kind the view reads",
    );
    // a trace of 20 BLSs under a 5-BLS scenario
    let trace = tmp("view-trace.csv", "");
    let out = run(&[
        "evaluate",
        "--policy",
        "tour",
        "--episodes",
        "1",
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let five = tmp("view-five.toml", "n_sensors = 5\n");
    fails_with(
        &run(&[
            "view",
            trace.to_str().unwrap(),
            "--scenario",
            five.to_str().unwrap(),
        ]),
        "5 BLSs",
    );
    // side by side on different fields
    fails_with(
        &run(&[
            "view",
            trace.to_str().unwrap(),
            "--policy",
            "tour",
            "planner",
        ]),
        "3 flights",
    );
    let ev = tmp("view-ev.json", "");
    let out = run(&[
        "evaluate",
        "--policy",
        "tour",
        "--episodes",
        "2",
        "--out",
        ev.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    fails_with(
        &run(&["view", ev.to_str().unwrap(), "--episode", "5"]),
        "--episode 5: the file has 2 episodes",
    );
    fails_with(
        &run(&["view", "--policy", "nope.bin"]),
        "neither a baseline",
    );
    // a training run directory: its policy on an evaluation episode
    let dir = std::env::temp_dir().join(format!("aerocharge-cli-view-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = run(&[
        "train",
        "--algo",
        "sac",
        "--hidden",
        "8,8",
        "--episodes",
        "2",
        "--learning-starts",
        "100",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run_gif = dir.join("view.gif");
    let out = run(&[
        "view",
        dir.to_str().unwrap(),
        "--gif",
        run_gif.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("200 slots"));
    std::fs::remove_dir_all(&dir).unwrap();
    let gif = trace.with_extension("gif");
    let out = run(&[
        "view",
        ev.to_str().unwrap(),
        "--episode",
        "1",
        "--gif",
        gif.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(&std::fs::read(&gif).unwrap()[..6], b"GIF89a");
}

#[test]
fn optimum_refuses_bad_settings() {
    let run = aerocharge;
    fails_with(&run(&["optimum", "--grid", "0.5"]), "--grid 0.5");
    fails_with(&run(&["optimum", "--dwells", "0,5"]), "--dwells");
    usage_error(&run(&["optimum", "--keep", "1"]), "--keep", &[]);
}
