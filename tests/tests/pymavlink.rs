//! Interoperability with pymavlink, MAVLink's reference implementation
//! (from PyPI, in the repository's `.venv`, which `scripts/setup.sh`
//! creates):
//!
//! 1. pymavlink decodes the bridge's HEARTBEAT, SET_POSITION_TARGET_LOCAL_NED,
//!    COMMAND_LONG and NAMED_VALUE_FLOAT frames with identical field values;
//! 2. a pymavlink vehicle (`tests/py/vehicle.py`) takes the bridge through
//!    the ArduPilot handshake (an arming refusal included) and a short
//!    mission, recording what it decoded, which must be exactly what the
//!    bridge says it sent.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use aerocharge_core::weights::Head;
use aerocharge_core::{rng, ObservationMode, Scenario};
use aerocharge_mavlink_bridge::bridge::Outcome;
use aerocharge_mavlink_bridge::dialect::{MavCmd, MavMessage};
use aerocharge_mavlink_bridge::{mavlink, msg, Autopilot, Bridge, BridgeConfig};
use aerocharge_train::algo::sac::{Sac, SacConfig};
use aerocharge_train::export::actor_blob;
use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

/// The venv's Python; a missing venv is a failure with the fix in it.
fn python() -> PathBuf {
    let p = repo().join(".venv/bin/python");
    let ok = Command::new(&p)
        .args(["-c", "import pymavlink"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "{} with pymavlink is missing: run scripts/setup.sh",
        p.display()
    );
    p
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerocharge-pymavlink-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn f(v: &Value) -> f32 {
    v.as_f64().expect("a number") as f32
}

#[test]
fn pymavlink_decodes_the_bridge_frames_identically() {
    let target = (1, 1);
    let header = mavlink::MavHeader {
        system_id: 255,
        component_id: 191,
        sequence: 17,
    };
    let messages = [
        msg::gcs_heartbeat(),
        msg::position_target(target, 123_456, [12.345_678, -98.765_43, -50.0]),
        msg::command(
            target,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 50.0],
            2,
        ),
        msg::wpt_power(7_000, 6.125_125),
    ];
    let mut bytes = Vec::new();
    for m in &messages {
        mavlink::write_v2_msg(&mut bytes, header, m).unwrap();
    }
    let path = scratch("frames.bin");
    std::fs::write(&path, &bytes).unwrap();
    let out = Command::new(python())
        .arg(repo().join("tests/py/decode.py"))
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoded: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(decoded.len(), 4, "every frame decodes");
    for d in &decoded {
        assert_eq!(d["_srcSystem"], 255);
        assert_eq!(d["_srcComponent"], 191);
        assert_eq!(d["_v2"], true);
    }
    let hb = &decoded[0];
    assert_eq!(hb["mavpackettype"], "HEARTBEAT");
    assert_eq!(hb["type"], 6); // MAV_TYPE_GCS
    assert_eq!(hb["autopilot"], 8); // MAV_AUTOPILOT_INVALID
    assert_eq!(hb["base_mode"], 0);
    assert_eq!(hb["custom_mode"], 0);
    assert_eq!(hb["system_status"], 4); // MAV_STATE_ACTIVE
    assert_eq!(hb["mavlink_version"], 3);
    let sp = &decoded[1];
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(ours) = &messages[1] else {
        unreachable!()
    };
    assert_eq!(sp["mavpackettype"], "SET_POSITION_TARGET_LOCAL_NED");
    assert_eq!(sp["time_boot_ms"], 123_456);
    assert_eq!(sp["target_system"], 1);
    assert_eq!(sp["target_component"], 1);
    assert_eq!(sp["coordinate_frame"], 1); // MAV_FRAME_LOCAL_NED
    assert_eq!(sp["type_mask"], 0x0DF8);
    assert_eq!(
        (f(&sp["x"]), f(&sp["y"]), f(&sp["z"])),
        (ours.x, ours.y, ours.z)
    );
    for k in ["vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate"] {
        assert_eq!(f(&sp[k]), 0.0, "{k}");
    }
    let cmd = &decoded[2];
    assert_eq!(cmd["command"], 22);
    assert_eq!(cmd["confirmation"], 2);
    assert_eq!(f(&cmd["param7"]), 50.0);
    let nv = &decoded[3];
    assert_eq!(nv["name"], "wpt_pwr");
    assert_eq!(f(&nv["value"]), 6.125_125);
    assert_eq!(nv["time_boot_ms"], 7_000);
}

#[test]
fn pymavlink_vehicle_takes_the_bridge_through_the_ardupilot_handshake() {
    const SCALE: f64 = 5.0;
    let record = scratch("vehicle.json");
    let mut child = Command::new(python())
        .arg(repo().join("tests/py/vehicle.py"))
        .arg(&record)
        .arg(SCALE.to_string())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let port: u16 = first.trim().parse().expect("the script prints its port");

    let mut r = rng::seeded(5);
    let sac = Sac::<f32>::new(SacConfig::default(), 42, 3, &mut r);
    let blob = actor_blob(
        &sac.st.actor,
        ObservationMode::Paper,
        Head::Gaussian,
        aerocharge_core::weights::ActionMode::Absolute,
    )
    .unwrap();
    let cfg = BridgeConfig {
        autopilot: Autopilot::ArduPilot,
        scenario: Scenario {
            slots: 5,
            ..Scenario::default()
        },
        time_scale: SCALE,
        ..BridgeConfig::default()
    };
    let stop = AtomicBool::new(false);
    let report = Bridge::connect(cfg, &blob, &format!("udpout:127.0.0.1:{port}"), None)
        .unwrap()
        .run(&stop)
        .expect("handshake and mission complete");
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("vehicle.py did not finish");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "vehicle.py saw the RTL");
    assert_eq!(report.outcome, Outcome::Completed);
    assert_eq!(report.slots.len(), 5);
    assert!(report.landed);

    let rec: Value = serde_json::from_str(&std::fs::read_to_string(&record).unwrap()).unwrap();
    // the handshake, in order, as pymavlink decoded it
    let cmds: Vec<(i64, f32, f32)> = rec["commands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["command"].as_i64().unwrap(),
                f(&c["param1"]),
                f(&c["param2"]),
            )
        })
        .collect();
    let ids: Vec<i64> = cmds.iter().map(|c| c.0).collect();
    // SET_MESSAGE_INTERVAL x2, DO_SET_MODE, ARM (refused once), REQUEST_MESSAGE
    // HOME_POSITION, TAKEOFF, RTL
    assert_eq!(ids, [511, 511, 176, 400, 400, 512, 22, 20], "{cmds:?}");
    assert_eq!(cmds[5].1, 242.0, "REQUEST_MESSAGE HOME_POSITION");
    assert_eq!(
        report.home_ned,
        Some([0.0; 3]),
        "pymavlink's HOME_POSITION decoded"
    );
    assert_eq!((cmds[0].1, cmds[0].2), (32.0, 50_000.0));
    assert_eq!((cmds[1].1, cmds[1].2), (33.0, 50_000.0));
    assert_eq!(
        (cmds[2].1, cmds[2].2),
        (1.0, 4.0),
        "DO_SET_MODE custom GUIDED"
    );
    assert_eq!(f(&rec["commands"][6]["param7"]), 50.0, "take-off altitude");

    let hbs = rec["heartbeats"].as_array().unwrap();
    assert!(hbs.len() >= 3);
    for h in hbs {
        assert_eq!(
            (h["type"].as_i64(), h["autopilot"].as_i64()),
            (Some(6), Some(8))
        );
        assert_eq!(
            (h["_srcSystem"].as_i64(), h["_srcComponent"].as_i64()),
            (Some(255), Some(191))
        );
        assert_eq!(h["_v2"], true);
    }
    // every slot's target reached pymavlink with the same f32 values: with
    // the velocity feed-forward (the default) each slot's first setpoint is
    // the previous target with the velocity towards the new one (type_mask
    // 0x0DC0); a setpoint at rest is position only (0x0DF8)
    let sps = rec["setpoints"].as_array().unwrap();
    for sp in sps {
        let mask = sp["type_mask"].as_i64().unwrap();
        assert!(mask == 0x0DF8 || mask == 0x0DC0, "type_mask {mask:#x}");
        assert_eq!(sp["coordinate_frame"], 1);
        assert_eq!(f(&sp["z"]), -50.0);
        if mask == 0x0DC0 {
            assert_eq!(f(&sp["vz"]), 0.0);
        }
    }
    let mut from = [0.0f32, 0.0, -50.0];
    for s in &report.slots {
        let to = s.target_ned;
        let v = [to[0] - from[0], to[1] - from[1]];
        assert!(
            sps.iter().any(|sp| {
                (f(&sp["x"]), f(&sp["y"]), f(&sp["z"])) == (from[0], from[1], from[2])
                    && (f(&sp["vx"]), f(&sp["vy"])) == (v[0], v[1])
            }),
            "slot {} start {from:?} with velocity {v:?} not decoded",
            s.slot,
        );
        from = to;
    }
    let powers: Vec<f32> = rec["named"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["name"] == "wpt_pwr")
        .map(|v| f(&v["value"]))
        .collect();
    let sent: Vec<f32> = report.slots.iter().map(|s| s.p_u_w).collect();
    assert_eq!(powers, sent, "P_U per slot, identical");
}
