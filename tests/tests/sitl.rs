//! The closed SITL loop: the bridge flying a trained policy against the
//! simulated vehicle over loopback UDP (ephemeral ports), both flavours,
//! with packet loss, a blackout and a pilot taking over.
//!
//! Every flight runs at 10x simulated time and under a wall-clock watchdog;
//! flights take turns (one mutex) so that two of them never fight for this
//! machine's cores and distort each other's timing.

use std::io::{ErrorKind, Read, Write};
use std::net::{TcpListener, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use aerocharge_core::policy::Head;
use aerocharge_core::{ObservationMode, Scenario};
use aerocharge_mavlink_bridge::bridge::{BridgeEvent, EventKind, Outcome};
use aerocharge_mavlink_bridge::{
    Autopilot, Bridge, BridgeConfig, BridgeError, BridgeReport, EndAction, Link, Sitl, SitlConfig,
    SitlReport,
};
use aerocharge_train::algo::sac::{Sac, SacConfig};
use aerocharge_train::evaluate::evaluate;
use aerocharge_train::export::actor_blob;
use aerocharge_train::export::KernelPolicy;

use aerocharge_train::train::{TrainConfig, Trainer};

const SPEEDUP: f64 = 10.0;
const SEED: u64 = 7;

static TURN: Mutex<()> = Mutex::new(());

/// A PPO policy trained for a few hundred episodes (seconds), shared by
/// every test of this file.
fn policy() -> &'static [u8] {
    static BLOB: OnceLock<Vec<u8>> = OnceLock::new();
    BLOB.get_or_init(|| {
        let mut cfg = TrainConfig::preset("ppo").unwrap();
        cfg.episodes = 300;
        cfg.seed = 3;
        cfg.eval_every = 1000;
        cfg.checkpoint_every = 1000;
        cfg.set_hidden(vec![64, 64]);
        let dir = scratch_dir("policy");
        let mut t = Trainer::new(cfg, Scenario::default(), &dir).unwrap();
        while !t.finished() {
            t.episode().unwrap();
        }
        let blob = t.policy_blob().unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        blob
    })
}

fn scratch_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerocharge-sitl-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `aerocharge evaluate --policy` for one episode of `seed`.
fn evaluate_f1(blob: &[u8], sc: &Scenario, seed: u64) -> f32 {
    let mut p = KernelPolicy::new(blob, sc).unwrap();
    let e = evaluate(sc, "policy", &mut p, 1, seed, || {}).unwrap();
    e.episodes[0].f1 as f32
}

struct Flight {
    bridge: Result<BridgeReport, BridgeError>,
    sitl: SitlReport,
    wall: Duration,
}

/// Flies one mission with the shared policy: the vehicle on an ephemeral
/// port, the bridge connecting to it, both stopped by a watchdog after
/// `limit`.
fn fly(sitl: SitlConfig, bridge: BridgeConfig, limit: Duration, linger: Duration) -> Flight {
    fly_full(sitl, bridge, policy(), limit, linger, udpout)
}

/// The bridge's plain address for the vehicle's UDP port.
fn udpout(port: u16, _: Arc<AtomicBool>) -> String {
    format!("udpout:127.0.0.1:{port}")
}

/// [`fly`] with another policy `blob`, and the bridge's address made by
/// `via` from the vehicle's UDP port (a proxy may sit between them; it
/// stops with the flight).
fn fly_full(
    sitl: SitlConfig,
    bridge: BridgeConfig,
    blob: &[u8],
    limit: Duration,
    linger: Duration,
    via: impl FnOnce(u16, Arc<AtomicBool>) -> String,
) -> Flight {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = sock.local_addr().unwrap().port();
    let mut link = Link::udpin_socket(sock, (1, 1), false).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let vehicle = Sitl::new(sitl).unwrap();
    let s2 = stop.clone();
    let sitl_thread = std::thread::spawn(move || vehicle.run(&mut link, &s2));
    let s3 = stop.clone();
    let started = Instant::now();
    let watchdog = std::thread::spawn(move || {
        while started.elapsed() < limit && !s3.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(20));
        }
        s3.store(true, Ordering::Relaxed);
    });
    let address = via(port, stop.clone());
    let bridge = Bridge::connect(bridge, blob, &address, None).and_then(|b| b.run(&stop));
    // let the vehicle land and finish scoring, then stop everything
    let deadline = Instant::now() + linger;
    while !sitl_thread.is_finished() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    stop.store(true, Ordering::Relaxed);
    let sitl = sitl_thread.join().unwrap();
    watchdog.join().unwrap();
    Flight {
        bridge,
        sitl,
        wall: started.elapsed(),
    }
}

/// Both sides' events, for the test log.
fn dump(f: &Flight) {
    if let Ok(r) = &f.bridge {
        for e in &r.events {
            eprintln!("bridge {:8.2} {:?} {}", e.t_s, e.kind, e.detail);
        }
    }
    for e in &f.sitl.events {
        eprintln!("sitl   {:8.2} {}", e.t_s, e.what);
    }
}

fn configs(ap: Autopilot) -> (SitlConfig, BridgeConfig) {
    (
        SitlConfig {
            flavour: ap,
            seed: SEED,
            speedup: SPEEDUP,
            ..SitlConfig::default()
        },
        BridgeConfig {
            autopilot: ap,
            seed: SEED,
            time_scale: SPEEDUP,
            ..BridgeConfig::default()
        },
    )
}

fn full_episode(ap: Autopilot) {
    let (s, b) = configs(ap);
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(10));
    dump(&f);
    let report = f.bridge.expect("the bridge completes");
    let sc = Scenario::default();
    assert_eq!(report.outcome, Outcome::Completed);
    assert_eq!(report.slots.len(), sc.slots as usize);
    assert!(report.landed, "RTL ended landed and disarmed");
    for r in &report.slots {
        let [x, y] = r.target_m;
        assert!(
            x.is_finite()
                && y.is_finite()
                && (0.0..=400.0).contains(&x)
                && (0.0..=400.0).contains(&y)
        );
        assert_eq!(r.target_ned[2], -50.0);
    }
    assert_eq!(f.sitl.slots_scored, sc.slots);
    assert_eq!(f.sitl.setpoints_outside_area, 0);
    assert_eq!(f.sitl.setpoints_refused, 0);
    assert!(f.sitl.landed && !f.sitl.armed);
    // the mode switch came after enough setpoints (PX4) and was never refused
    assert!(!f
        .sitl
        .events
        .iter()
        .any(|e| e.what.contains("DO_SET_MODE -> MAV_RESULT_TEMP")));
    let flown = f.sitl.metrics.f1;
    let model = evaluate_f1(policy(), &sc, SEED);
    eprintln!(
        "{ap}: flown f1 {flown:.1} (f2 {:.0}), evaluate f1 {model:.1} ({:+.3} %), {:.1} s wall, \
         max setpoint gap {:.2} s, late slots {}, host stalls froze {:.3} s",
        f.sitl.metrics.f2,
        100.0 * (flown - model) / model,
        f.wall.as_secs_f64(),
        f.sitl.max_setpoint_gap_s,
        report.late_slots,
        f.sitl.frozen_s
    );
    // the re-send stream: 20 Hz nominal, >= 10 Hz over the episode
    let rate = f.sitl.setpoints as f64 / f64::from(sc.slots) / f64::from(sc.slot_s);
    assert!(rate >= 10.0, "{rate} setpoints/s");
    assert!(model > 1000.0, "the policy collects data: {model}");
    assert!(
        (flown - model).abs() <= 0.05 * model,
        "flown f1 {flown} vs evaluate {model}"
    );
}

#[test]
fn full_episode_ardupilot() {
    full_episode(Autopilot::ArduPilot);
}

#[test]
fn full_episode_px4() {
    full_episode(Autopilot::Px4);
}

fn short(ap: Autopilot, slots: u32) -> (SitlConfig, BridgeConfig) {
    let (mut s, mut b) = configs(ap);
    s.scenario.slots = slots;
    b.scenario.slots = slots;
    (s, b)
}

fn events(r: &BridgeReport, kind: EventKind) -> Vec<&BridgeEvent> {
    r.events.iter().filter(|e| e.kind == kind).collect()
}

#[test]
fn twenty_percent_loss_latency_and_line_noise_complete() {
    let (mut s, b) = short(Autopilot::Px4, 60);
    s.drop = 0.2;
    s.latency_s = 0.03;
    s.noise = 0.05;
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(10));
    dump(&f);
    let r = f.bridge.expect("completes under loss");
    assert_eq!(r.outcome, Outcome::Completed);
    assert_eq!(r.slots.len(), 60);
    assert!(
        f.sitl.dropped > 100,
        "loss was injected: {}",
        f.sitl.dropped
    );
    assert_eq!(f.sitl.slots_scored, 60);
    assert_eq!(f.sitl.setpoints_outside_area, 0);
    assert_eq!(
        f.sitl.offboard_losses, 0,
        "20 Hz at 20 % loss stays above 2 Hz"
    );
}

#[test]
fn blackout_pauses_holds_the_fence_and_resumes() {
    let (mut s, b) = short(Autopilot::ArduPilot, 50);
    s.blackout = Some((20.0, 25.0));
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(10));
    dump(&f);
    let r = f.bridge.expect("completes after the blackout");
    assert_eq!(r.outcome, Outcome::Completed);
    assert_eq!(r.slots.len(), 50);
    let lost = events(&r, EventKind::LinkLost);
    assert_eq!(lost.len(), 1, "one link loss");
    let (b0, b1) = f.sitl.blackout_wall.expect("the blackout happened");
    // The blackout starts 20 s after the vehicle's t0, the arrival of the
    // first slot's messages: on the bridge's clock, 20 s after it sent them
    // (no added latency here). Both clocks freeze alike through host stalls.
    let start = r.slots[0].t_s + 20.0;
    let after = lost[0].t_s - start;
    eprintln!(
        "link loss declared {after:.2} s after the blackout began ({:.2} s by the wall clock)",
        lost[0].wall.saturating_duration_since(b0).as_secs_f64() * SPEEDUP
    );
    assert!(lost[0].wall > b0, "declared after the blackout began");
    assert!(
        (0.0..=3.5).contains(&after),
        "declared {after} s after the blackout began"
    );
    // no policy step while the link was down, and it came back after
    let regained = events(&r, EventKind::LinkRegained);
    let back = regained.last().unwrap();
    assert!(back.wall > b1, "regained after the last lost message");
    assert!(!r
        .slots
        .iter()
        .any(|x| x.t_s > lost[0].t_s && x.t_s < back.t_s));
    assert!(
        r.slots.iter().any(|x| x.t_s > back.t_s),
        "the mission resumed"
    );
    assert!(!events(&r, EventKind::Resumed).is_empty());
    assert_eq!(f.sitl.setpoints_outside_area, 0);
    for x in &r.slots {
        assert!((0.0..=400.0).contains(&x.target_m[0]) && (0.0..=400.0).contains(&x.target_m[1]));
    }
}

#[test]
fn pilot_takeover_pauses_and_is_never_overridden() {
    let (mut s, mut b) = short(Autopilot::Px4, 60);
    s.pilot_takeover_s = Some(15.0);
    b.pause_timeout_s = 10.0;
    let f = fly(s, b, Duration::from_secs(60), Duration::ZERO);
    dump(&f);
    let r = f.bridge.expect("the bridge gives up cleanly");
    assert!(matches!(r.outcome, Outcome::Aborted(_)), "{:?}", r.outcome);
    let flown = r.slots.len();
    assert!(
        (14..=17).contains(&flown),
        "stepped until the take-over: {flown} slots"
    );
    assert!(events(&r, EventKind::Paused)
        .iter()
        .any(|e| e.detail.contains("AUTO.LOITER")));
    assert_eq!(
        f.sitl.set_mode_after_takeover, 0,
        "the bridge never switched back"
    );
    assert_eq!(f.sitl.final_mode, "AUTO.LOITER");
    assert!(f.sitl.armed, "the pilot still flies it");
}

/// A TCP-to-UDP relay in front of the vehicle that cuts its first TCP
/// connection after `cut` of wall time and accepts the next. Returns the
/// TCP port.
fn cutting_tcp_relay(udp_port: u16, cut: Duration, stop: Arc<AtomicBool>) -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    listener.set_nonblocking(true).unwrap();
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    udp.connect(("127.0.0.1", udp_port)).unwrap();
    udp.set_nonblocking(true).unwrap();
    std::thread::spawn(move || {
        let mut accepted = 0;
        let mut buf = [0u8; 2048];
        while !stop.load(Ordering::Relaxed) {
            let Ok((mut tcp, _)) = listener.accept() else {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            };
            accepted += 1;
            tcp.set_nonblocking(true).unwrap();
            let since = Instant::now();
            let cut_now = || accepted == 1 && since.elapsed() > cut;
            while !(stop.load(Ordering::Relaxed) || cut_now()) {
                match tcp.read(&mut buf) {
                    Ok(0) => break,
                    Ok(n) => drop(udp.send(&buf[..n])),
                    Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                    Err(_) => break,
                }
                while let Ok(n) = udp.recv(&mut buf) {
                    if tcp.write_all(&buf[..n]).is_err() {
                        break;
                    }
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            // dropping `tcp` closes the first connection mid-mission
        }
    });
    port
}

#[test]
fn tcp_connection_cut_mid_mission_reconnects_and_completes() {
    let (s, b) = short(Autopilot::ArduPilot, 30);
    // handshake about 1.5 s of wall time at 10x: cut 3 s in, mid-mission
    let f = fly_full(
        s,
        b,
        policy(),
        Duration::from_secs(60),
        Duration::from_secs(10),
        |port, stop| {
            let tcp = cutting_tcp_relay(port, Duration::from_secs(3), stop);
            format!("tcpout:127.0.0.1:{tcp}")
        },
    );
    dump(&f);
    let r = f.bridge.expect("completes after reconnecting");
    assert_eq!(r.outcome, Outcome::Completed);
    assert_eq!(r.slots.len(), 30);
    assert!(r.reconnects >= 1, "reconnected: {}", r.reconnects);
    let first_reconnect = events(&r, EventKind::Reconnect)[0].t_s;
    assert!(
        r.slots.iter().any(|x| x.t_s < first_reconnect),
        "the cut came mid-mission"
    );
    assert_eq!(f.sitl.slots_scored, 30);
}

#[test]
fn a_policy_gone_non_finite_holds_and_lands() {
    // weights scaled by 1e15: the outputs overflow, the kernel refuses them,
    // and every slot flies SAFE_ACTION (hold, minimum power)
    let mut r = aerocharge_core::rng::seeded(9);
    let mut sac = Sac::<f32>::new(SacConfig::default(), 42, 3, &mut r);
    sac.st.actor.params.iter_mut().for_each(|p| *p *= 1e15);
    let blob = actor_blob(&sac.st.actor, ObservationMode::Paper, Head::Gaussian).unwrap();
    let (s, mut b) = short(Autopilot::ArduPilot, 8);
    b.end = EndAction::Land;
    let f = fly_full(
        s,
        b,
        &blob,
        Duration::from_secs(60),
        Duration::from_secs(10),
        udpout,
    );
    let r = f.bridge.expect("completes");
    assert_eq!(r.outcome, Outcome::Completed);
    assert_eq!(r.refused_actions, 8);
    let start = Scenario::default().uav_start_m;
    for x in &r.slots {
        assert!(x.refused);
        assert_eq!(x.target_m, start, "held the start");
        assert_eq!(x.p_u_w, 1.0, "minimum power");
    }
    assert!(f
        .sitl
        .events
        .iter()
        .any(|e| e.what.contains("-> LAND (command)")));
    assert!(f.sitl.landed && !f.sitl.armed);
}

#[test]
fn a_mismatched_autopilot_is_refused_with_a_clear_error() {
    // ArduPilot's GUIDED (DO_SET_MODE 1, 4, 0) asks PX4 for main mode 4,
    // sub 0, which PX4 does not have
    let (mut s, b) = short(Autopilot::ArduPilot, 5);
    s.flavour = Autopilot::Px4;
    let f = fly(s, b, Duration::from_secs(30), Duration::ZERO);
    match f.bridge {
        Err(e @ BridgeError::Refused { .. }) => {
            assert_eq!(
                e.to_string(),
                "MAV_CMD_DO_SET_MODE refused: MAV_RESULT_DENIED"
            );
        }
        other => panic!("expected a refusal, got {:?}", other.map(|r| r.outcome)),
    }
}

#[test]
fn home_away_from_the_start_flies_there_first() {
    // home at area (60, 80): the vehicle takes off there, the bridge flies
    // it to the episode's start (100, 100) before slot 1
    let (mut s, mut b) = short(Autopilot::ArduPilot, 40);
    s.origin_m = Some([60.0, 80.0]);
    b.origin_m = Some([60.0, 80.0]);
    let sc = s.scenario.clone();
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(10));
    let r = f.bridge.expect("completes");
    assert!(r
        .events
        .iter()
        .any(|e| e.detail.starts_with("to the start")));
    let first = r.slots[0];
    assert!((first.reported_m[0] - 100.0).abs() < 1.0 && (first.reported_m[1] - 100.0).abs() < 1.0);
    // home is NED (0, 0): the start is 20 m north and 40 m east of it
    let [n, e, _] = first.target_ned;
    assert!(
        (n - (first.target_m[1] - 80.0)).abs() < 1e-4
            && (e - (first.target_m[0] - 60.0)).abs() < 1e-4
    );
    let flown = f.sitl.metrics.f1;
    let model = evaluate_f1(policy(), &sc, SEED);
    assert!(
        (flown - model).abs() <= 0.05 * model.max(1.0),
        "{flown} vs {model}"
    );
    assert_eq!(f.sitl.setpoints_outside_area, 0);
}

#[test]
fn a_policy_for_another_observation_is_refused_before_connecting() {
    let cfg = BridgeConfig {
        scenario: Scenario {
            n_sensors: 10,
            ..Scenario::default()
        },
        ..BridgeConfig::default()
    };
    match Bridge::connect(cfg, policy(), "udpout:127.0.0.1:9", None) {
        Err(e @ BridgeError::Observation { .. }) => assert_eq!(
            e.to_string(),
            "policy expects 42 observation values, the scenario gives 22"
        ),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a 42-input policy accepted for 10 BLSs"),
    }
}
