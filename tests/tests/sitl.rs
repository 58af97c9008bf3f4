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

use aerocharge_core::weights::Head;
use aerocharge_core::{MotionMode, ObservationMode, Scenario};
use aerocharge_mavlink_bridge::bridge::{BridgeEvent, EventKind, Outcome, SignalAction, Timeout};
use aerocharge_mavlink_bridge::sitl::Dynamics;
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

thread_local! {
    /// Set before a flight: raise the bridge's signal flag this long
    /// (wall) after it starts.
    static SIGNAL_AFTER: std::cell::Cell<Option<Duration>> = const { std::cell::Cell::new(None) };
}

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
    e.episodes[0].metrics.f1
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
    let signal_after = SIGNAL_AFTER.with(|c| c.take());
    let bridge = Bridge::connect(bridge, blob, &address, None).and_then(|mut b| {
        if let Some(after) = signal_after {
            // a "signal handler": the flag set mid-mission from another thread
            let flag = Arc::new(AtomicBool::new(false));
            b.set_signal(flag.clone());
            std::thread::spawn(move || {
                std::thread::sleep(after);
                flag.store(true, Ordering::Relaxed);
            });
        }
        b.fly(&stop)?;
        Ok(b.report().clone())
    });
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

/// The agile vehicle, ready at once: these tests are about the link and
/// the bridge's logic; the copter dynamics have tests of their own below.
fn configs(ap: Autopilot) -> (SitlConfig, BridgeConfig) {
    (
        SitlConfig {
            seed: SEED,
            speedup: SPEEDUP,
            ..SitlConfig::agile(ap)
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
    let blob = actor_blob(
        &sac.st.actor,
        ObservationMode::Paper,
        Head::Gaussian,
        aerocharge_core::weights::ActionMode::Absolute,
    )
    .unwrap();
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
fn a_field_turned_37_degrees_scores_as_evaluate() {
    // the area turned 37 degrees on the ground (area +x is 37 degrees north
    // of east), home away from the start, and home away from the EKF's
    // local origin (35 m north, 20 m west, 1.5 m below it): the bridge
    // learns home from HOME_POSITION, and its targets and the vehicle's
    // scoring go through the same turned, shifted frame
    let (mut s, mut b) = configs(Autopilot::ArduPilot);
    s.heading_deg = 37.0;
    b.heading_deg = 37.0;
    s.origin_m = Some([60.0, 80.0]);
    b.origin_m = Some([60.0, 80.0]);
    let home = [35.0f32, -20.0, 1.5];
    s.home_ned_m = home;
    let sc = s.scenario.clone();
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(10));
    let r = f.bridge.expect("completes");
    assert_eq!(r.outcome, Outcome::Completed);
    assert_eq!(r.home_ned, Some(home), "home from HOME_POSITION");
    // it came with arming, as ArduPilot sends it: nothing was asked
    assert!(!f
        .sitl
        .events
        .iter()
        .any(|e| e.what.contains("MAV_CMD_REQUEST_MESSAGE")));
    assert_eq!(f.sitl.slots_scored, sc.slots);
    assert_eq!(f.sitl.setpoints_outside_area, 0, "the fence holds turned");
    // each NED target is the area target turned and shifted:
    // home + R(37) (p - origin), at the altitude above home
    let (c, sn) = (37f32.to_radians().cos(), 37f32.to_radians().sin());
    for slot in &r.slots {
        let (dx, dy) = (slot.target_m[0] - 60.0, slot.target_m[1] - 80.0);
        let (east, north) = (c * dx - sn * dy, sn * dx + c * dy);
        let [n, e, d] = slot.target_ned;
        assert!(
            (n - home[0] - north).abs() < 1e-3 && (e - home[1] - east).abs() < 1e-3,
            "{slot:?}"
        );
        assert_eq!(d, home[2] - sc.altitude_m, "altitude above home");
        assert!(
            (slot.reported_alt_m - sc.altitude_m).abs() < 1.0,
            "reported altitude above home: {slot:?}"
        );
    }
    let flown = f.sitl.metrics.f1;
    let model = evaluate_f1(policy(), &sc, SEED);
    eprintln!(
        "heading 37: flown f1 {flown:.1}, evaluate {model:.1} ({:+.3} %)",
        100.0 * (flown - model) / model
    );
    assert!(
        (flown - model).abs() <= 0.05 * model,
        "flown f1 {flown} vs evaluate {model}"
    );
}

#[test]
fn px4_with_home_off_the_local_origin_flies_and_lands_at_home() {
    // PX4 sets home at arming too: home 8 m south, 12 m east of the local
    // origin and 2 m above it; the mission altitude and the landing are
    // measured from home, and the area is placed against it
    let (mut s, b) = short(Autopilot::Px4, 6);
    let home = [-8.0f32, 12.0, -2.0];
    s.home_ned_m = home;
    let sc = s.scenario.clone();
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(10));
    let r = f.bridge.expect("completes");
    assert_eq!(r.outcome, Outcome::Completed);
    assert_eq!(r.home_ned, Some(home));
    assert_eq!(f.sitl.slots_scored, sc.slots);
    assert_eq!(f.sitl.setpoints_outside_area, 0);
    // the start is home's area point: a target's local NED is home plus
    // its offset from the start, north = +y, east = +x
    let [sx, sy] = sc.uav_start_m;
    for slot in &r.slots {
        let [n, e, d] = slot.target_ned;
        assert!(
            (n - home[0] - (slot.target_m[1] - sy)).abs() < 1e-3
                && (e - home[1] - (slot.target_m[0] - sx)).abs() < 1e-3,
            "{slot:?}"
        );
        assert_eq!(d, home[2] - sc.altitude_m);
        assert!(
            (slot.reported_alt_m - sc.altitude_m).abs() < 1.0,
            "{slot:?}"
        );
    }
    // the vehicle flew at the mission altitude above home, where it scores
    for flown in &f.sitl.track {
        assert!(
            (flown.altitude_m - sc.altitude_m).abs() < 1.0,
            "flown at {} m above home",
            flown.altitude_m
        );
    }
    assert!(r.landed && f.sitl.landed && !f.sitl.armed, "landed at home");
}

#[test]
fn a_vehicle_without_home_position_keeps_home_at_the_local_origin() {
    // an autopilot that refuses MAV_CMD_REQUEST_MESSAGE and never sends
    // HOME_POSITION: the bridge says so and flies with home at the origin
    let (mut s, b) = short(Autopilot::ArduPilot, 4);
    s.home_position = false;
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(10));
    let r = f.bridge.expect("completes");
    assert_eq!(r.outcome, Outcome::Completed);
    assert_eq!(r.home_ned, None);
    assert!(r
        .events
        .iter()
        .any(|e| e.detail == "no HOME_POSITION: home taken at the local origin"));
    assert!(r
        .events
        .iter()
        .any(|e| e.detail.contains("MAV_CMD_REQUEST_MESSAGE refused")));
    assert_eq!(f.sitl.slots_scored, 4);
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
        Err(e @ BridgeError::Fit(_)) => assert_eq!(
            e.to_string(),
            "policy takes Paper observations of 42 values; the scenario gives Paper with 22"
        ),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a 42-input policy accepted for 10 BLSs"),
    }
}

// ---- the copter vehicle (ArduCopter's dynamics and readiness, measured
// against a real ArduPilot SITL: docs/mavlink.md)

/// The ArduPilot flavour with the copter dynamics, ready after `ready_s`.
fn copter_configs(slots: u32, ready_s: f64) -> (SitlConfig, BridgeConfig) {
    let (_, mut b) = short(Autopilot::ArduPilot, slots);
    let mut s = SitlConfig {
        seed: SEED,
        speedup: SPEEDUP,
        ready_delay_s: ready_s,
        ..SitlConfig::for_flavour(Autopilot::ArduPilot)
    };
    assert_eq!(s.dynamics, Dynamics::Copter);
    s.scenario.slots = slots;
    b.scenario.slots = slots;
    (s, b)
}

#[test]
fn a_cold_vehicle_is_waited_for_and_its_status_shown() {
    // positions only after 15 s: the old bridge gave up after 5 s
    let (s, b) = copter_configs(10, 15.0);
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(15));
    dump(&f);
    let r = f.bridge.expect("waits and completes");
    assert_eq!(r.outcome, Outcome::Completed);
    let hs = events(&r, EventKind::Handshake);
    assert!(hs.iter().any(|e| e
        .detail
        .starts_with("waiting for the vehicle's position estimate")));
    let ready = hs
        .iter()
        .find(|e| e.detail.starts_with("position estimate ready"))
        .expect("ready event");
    assert!(ready.t_s > 10.0, "{}", ready.t_s);
    let said: Vec<&str> = events(&r, EventKind::Vehicle)
        .iter()
        .map(|e| e.detail.as_str())
        .collect();
    assert!(
        said.iter().any(|t| t.contains("EKF3 IMU0 is using GPS")),
        "{said:?}"
    );
    assert!(r.landed);
}

#[test]
fn a_vehicle_that_never_gets_ready_times_out_by_name() {
    let (s, mut b) = copter_configs(5, 1000.0);
    b.ready_timeout_s = 8.0;
    let f = fly(s, b, Duration::from_secs(30), Duration::ZERO);
    match f.bridge {
        Err(e @ BridgeError::Timeout(Timeout::NotReady { .. })) => assert_eq!(
            e.to_string(),
            "vehicle not ready within 8 s: no LOCAL_POSITION_NED"
        ),
        other => panic!("expected a timeout, got {:?}", other.map(|r| r.outcome)),
    }
}

/// An open-loop "policy with large steps" under the `extended`
/// observation: it reads only the fraction of the episode left and flies
/// a zig-zag, 8 m steps east for 20 slots, 8 m west for 20, ..., drifting
/// 2 m north per slot, at full power. Hand-set weights: pairs of ReLU
/// ramps of the time feature make each reversal within one slot. Having no
/// feedback, it flies the same actions whatever the vehicle does, so a
/// flight and `evaluate` differ only by the motion.
fn zigzag_policy() -> Vec<u8> {
    let sc = Scenario {
        observation: ObservationMode::Extended,
        ..Scenario::default()
    };
    let (od, hidden) = (sc.observation_len(), 18);
    let slots = sc.slots as f32;
    let mut r = aerocharge_core::rng::seeded(1);
    let mut actor =
        aerocharge_train::nn::mlp::Mlp::<f32>::new(&[od, hidden, 3], &[false], 1e-4, &mut r);
    let p = &mut actor.params;
    p.iter_mut().for_each(|v| *v = 0.0);
    let level = 0.4f32.atanh();
    // hidden unit 2k, 2k+1: relu(tau_a - tau), relu(tau_b - tau) at the
    // k-th reversal (slot 20 (k + 1)); W1 is hidden x od, then b1
    let tau = od - 1;
    let b1 = hidden * od;
    for k in 0..9 {
        let t = 20.0 * (k + 1) as f32;
        for (j, at) in [(2 * k, t - 1.0), (2 * k + 1, t)] {
            p[j * od + tau] = -1.0;
            p[b1 + j] = 1.0 - at / slots;
        }
    }
    // W2 is 3 x hidden, then b2: u_x alternates, u_y and u_p constant
    let w2 = b1 + hidden;
    let b2 = w2 + 3 * hidden;
    for k in 0..9 {
        let sign = if k % 2 == 0 { -1.0 } else { 1.0 };
        let c = sign * 2.0 * level * slots;
        p[w2 + 2 * k] = c;
        p[w2 + 2 * k + 1] = -c;
    }
    p[b2] = level;
    p[b2 + 1] = 0.1f32.atanh();
    p[b2 + 2] = 3.0;
    actor_blob(
        &actor,
        ObservationMode::Extended,
        Head::Deterministic,
        aerocharge_core::weights::ActionMode::Absolute,
    )
    .unwrap()
}

#[test]
fn the_zigzag_policy_flies_its_zigzag() {
    let blob = zigzag_policy();
    let sc = Scenario {
        observation: ObservationMode::Extended,
        ..Scenario::default()
    };
    let mut k = aerocharge_train::export::KernelPolicy::new(&blob, &sc).unwrap();
    let mut env = aerocharge_core::Env::new(sc).unwrap();
    let mut xs = Vec::new();
    while !env.is_done() {
        let u = aerocharge_train::policy::Policy::act(&mut k, &env);
        env.step(u).unwrap();
        xs.push(env.position()[0]);
    }
    // 100 + 8 t east for 20 slots, back west for 20, ...
    assert!((xs[19] - 260.0).abs() < 1e-2, "{}", xs[19]);
    assert!((xs[39] - 100.0).abs() < 1e-2, "{}", xs[39]);
    assert!((xs[59] - 260.0).abs() < 1e-2, "{}", xs[59]);
}

#[test]
fn the_copter_flight_agrees_with_evaluate_under_copter_motion() {
    // a policy with large steps (the open-loop zig-zag) flown on the
    // realistic vehicle, velocity feed-forward on (the default), against
    // `evaluate` with motion = "copter" (the same controller) and with the
    // paper's ideal motion
    let blob = zigzag_policy();
    let (mut s, mut b) = copter_configs(200, 0.0);
    let sc = Scenario {
        observation: ObservationMode::Extended,
        ..Scenario::default()
    };
    s.scenario = sc.clone();
    b.scenario = sc.clone();
    let f = fly_full(
        s,
        b,
        &blob,
        Duration::from_secs(120),
        Duration::from_secs(20),
        udpout,
    );
    let r = f.bridge.expect("completes");
    assert_eq!(r.outcome, Outcome::Completed);
    assert!(r.landed, "RTL landed within the derived limit");
    let flown = f.sitl.metrics.f1;
    // the bridge scores the flight itself from the positions it was told
    let own = r.flown.expect("the bridge's own score");
    assert_eq!(own.slots, 200);
    eprintln!(
        "the bridge's own score: {}",
        aerocharge_train::evaluate::measures_line(&own)
    );
    // 0.1-1.4 % apart here, idle or loaded (the bridge closes each slot at
    // its own clock with the last 20 Hz sample carried forward; the vehicle
    // at the exact instant). A CI rehearsal (2026-12-21) once gave 4.5 %,
    // the vehicle 4.6 % off `evaluate`: host stalls were counted per clock
    // then, and a thread held off the CPU froze its side's clock alone
    // (docs/mavlink.md, "Time"). Both sides now count stalls on the
    // process's one time base.
    assert!(
        (own.f1 - flown).abs() <= 0.025 * flown,
        "the bridge's f1 {} vs the vehicle's {flown} (late slots {}, host stalls froze {:.3} s)",
        own.f1,
        r.late_slots,
        f.sitl.frozen_s
    );
    assert!(own.f1_per_slot > 0.0 && own.f1_cumulative > 0.0 && own.f2 > 0.0);
    let copter = evaluate_f1(
        &blob,
        &Scenario {
            motion: MotionMode::Copter,
            ..sc.clone()
        },
        SEED,
    );
    let ideal = evaluate_f1(&blob, &sc, SEED);
    eprintln!(
        "copter vehicle, zig-zag: flown f1 {flown:.1}, evaluate copter {copter:.1} ({:+.2} %), ideal {ideal:.1} ({:+.2} %)",
        100.0 * (flown - copter) / copter,
        100.0 * (flown - ideal) / ideal
    );
    assert!(
        (flown - copter).abs() <= 0.05 * copter,
        "flown {flown} vs evaluate (copter) {copter}"
    );
}

#[test]
fn the_shipped_operator_policy_flies_the_readme_flight() {
    // README's flight: policies/default.bin (the `operator` observation,
    // trained under copter motion) with policies/default.toml on the
    // ArduPilot copter vehicle, 20 slots; the bridge feeds the observation
    // the target it streams and the velocity the vehicle reports, and scores
    // its own flight as the vehicle does
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let blob = std::fs::read(root.join("policies/default.bin")).unwrap();
    let mut sc =
        aerocharge_train::scenario_file::load(Some(&root.join("policies/default.toml"))).unwrap();
    assert_eq!(
        (sc.observation, sc.motion),
        (ObservationMode::Operator, MotionMode::Copter)
    );
    sc.slots = 20;
    let (mut s, mut b) = copter_configs(20, 0.0);
    s.scenario = sc.clone();
    b.scenario = sc;
    b.landing_timeout_s = Some(0.0);
    let f = fly_full(
        s,
        b,
        &blob,
        Duration::from_secs(60),
        Duration::from_secs(1),
        udpout,
    );
    dump(&f);
    let r = f.bridge.expect("completes");
    assert_eq!(r.outcome, Outcome::Completed);
    assert_eq!((r.slots.len(), r.refused_actions), (20, 0));
    let own = r.flown.expect("the bridge's own score");
    assert_eq!(f.sitl.slots_scored, 20);
    assert!(own.total_data_bits > 0.0 && f.sitl.metrics.total_data_bits > 0.0);
    let gap = (own.f1 - f.sitl.metrics.f1).abs() / f.sitl.metrics.f1;
    assert!(gap < 0.05, "{} vs {}", own.f1, f.sitl.metrics.f1);
}

#[test]
fn reattaches_to_an_airborne_vehicle_without_arming_or_take_off() {
    let (mut s, b) = copter_configs(10, 40.0);
    s.start_airborne_m = Some(30.0);
    let f = fly(s, b, Duration::from_secs(60), Duration::from_secs(15));
    dump(&f);
    let r = f.bridge.expect("re-attaches and completes");
    assert_eq!(r.outcome, Outcome::Completed);
    let hs = events(&r, EventKind::Handshake);
    assert!(hs.iter().any(|e| e
        .detail
        .starts_with("re-attaching: armed and airborne at 30.0 m in GUIDED")));
    let cmds: Vec<&str> = events(&r, EventKind::Command)
        .iter()
        .map(|e| e.detail.as_str())
        .collect();
    assert!(
        !cmds
            .iter()
            .any(|c| c.contains("TAKEOFF") || c.contains("ARM_DISARM")),
        "{cmds:?}"
    );
    // climbed from 30 m to the mission's 50 m before slot 1
    assert!((r.slots[0].reported_alt_m - 50.0).abs() <= 1.0);
    assert!(r.landed && f.sitl.landed);
}

#[test]
fn a_signal_stops_the_mission_and_commands_rtl() {
    let (s, b) = copter_configs(200, 0.0);
    // take-off takes ~25 s of the vehicle's time: 4 s of wall at 10x
    // puts the signal some slots into the mission
    SIGNAL_AFTER.with(|c| c.set(Some(Duration::from_secs(5))));
    let f = fly(s, b, Duration::from_secs(90), Duration::from_secs(30));
    dump(&f);
    match &f.bridge {
        Err(BridgeError::Signalled { action, accepted }) => {
            assert_eq!(*action, SignalAction::Rtl);
            assert!(*accepted);
        }
        other => panic!(
            "expected Signalled, got {:?}",
            other.as_ref().map(|r| r.outcome.clone())
        ),
    }
    assert!(f
        .sitl
        .events
        .iter()
        .any(|e| e.what.contains("-> RTL (command)")));
    assert!(f.sitl.landed && !f.sitl.armed, "RTL landed and disarmed");
}

#[test]
fn a_hold_signal_holds_the_vehicle_where_it_is_with_no_pilot() {
    // `--on-signal hold` (and its old name `loiter`): a real ArduCopter in
    // LOITER with no pilot sank and landed where it was; BRAKE holds
    let (s, mut b) = copter_configs(200, 0.0);
    b.on_signal = "loiter".parse().unwrap();
    assert_eq!(b.on_signal, SignalAction::Hold);
    SIGNAL_AFTER.with(|c| c.set(Some(Duration::from_secs(5))));
    // 6 s of wall after the bridge ends is a minute of the vehicle's time:
    // LOITER at 2.5 m/s would have landed from 50 m in it
    let f = fly(s, b, Duration::from_secs(90), Duration::from_secs(6));
    dump(&f);
    match &f.bridge {
        Err(BridgeError::Signalled { action, accepted }) => {
            assert_eq!(*action, SignalAction::Hold);
            assert!(*accepted);
        }
        other => panic!(
            "expected Signalled, got {:?}",
            other.as_ref().map(|r| r.outcome.clone())
        ),
    }
    assert_eq!(f.sitl.final_mode, "BRAKE");
    assert!(f.sitl.armed && !f.sitl.landed);
    assert!(
        (f.sitl.final_alt_m - 50.0).abs() < 1.0,
        "held at {} m",
        f.sitl.final_alt_m
    );
}

#[test]
fn a_signal_before_take_off_commands_nothing() {
    // the EKF takes 40 s (4 s of wall): the signal comes while the bridge
    // waits for it, with the vehicle disarmed on the ground
    let (s, b) = copter_configs(200, 40.0);
    SIGNAL_AFTER.with(|c| c.set(Some(Duration::from_secs(1))));
    let f = fly(s, b, Duration::from_secs(30), Duration::from_secs(1));
    dump(&f);
    assert!(
        matches!(f.bridge, Err(BridgeError::SignalledOnGround)),
        "{:?}",
        f.bridge.as_ref().map(|r| r.outcome.clone())
    );
    let commanded: Vec<&str> = f
        .sitl
        .events
        .iter()
        .map(|e| e.what.as_str())
        .filter(|w| {
            [
                "RETURN_TO_LAUNCH",
                "NAV_LAND",
                "DO_SET_MODE",
                "ARM_DISARM",
                "TAKEOFF",
            ]
            .iter()
            .any(|c| w.contains(c))
        })
        .collect();
    assert!(commanded.is_empty(), "{commanded:?}");
    assert!(!f.sitl.armed && f.sitl.landed);
    assert_eq!(f.sitl.final_mode, "STABILIZE");
}

/// Distance from each slot's target to where the vehicle reported itself
/// at the next slot's start, after the first 20 slots: `(mean, max)` over
/// every slot, and the mean over the steady ones (the same step as in the
/// 8 slots before: the controller is not turning round).
fn slot_end_lag(r: &BridgeReport) -> (f32, f32, f32) {
    let step = |k: usize| {
        let (a, b) = (r.slots[k - 1].target_m, r.slots[k].target_m);
        [b[0] - a[0], b[1] - a[1]]
    };
    let (mut all, mut steady) = (Vec::new(), Vec::new());
    for k in 20..r.slots.len() - 1 {
        let ([tx, ty], [rx, ry]) = (r.slots[k].target_m, r.slots[k + 1].reported_m);
        let lag = (tx - rx).hypot(ty - ry);
        all.push(lag);
        if (k - 8..k).all(|j| step(j) == step(k)) {
            steady.push(lag);
        }
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    (
        mean(&all),
        all.iter().cloned().fold(0.0, f32::max),
        mean(&steady),
    )
}

/// A policy that steps `step_m` east every slot, whatever it sees (paper
/// observation, zero weights, the step in the output bias).
fn constant_step_policy(step_m: f32) -> Vec<u8> {
    let mut r = aerocharge_core::rng::seeded(1);
    let mut actor = aerocharge_train::nn::mlp::Mlp::<f32>::new(&[42, 2, 3], &[false], 1e-4, &mut r);
    actor.params.iter_mut().for_each(|v| *v = 0.0);
    let n = actor.params.len();
    actor.params[n - 3] = (step_m / 20.0).atanh();
    actor.params[n - 1] = 3.0;
    actor_blob(
        &actor,
        ObservationMode::Paper,
        Head::Deterministic,
        aerocharge_core::weights::ActionMode::Absolute,
    )
    .unwrap()
}

/// Writes the constant-step policies of the lag measurement below as
/// `step-3.5.bin` and `step-8.bin` into `$AEROCHARGE_OUT`, to fly them
/// against a real autopilot by hand (`aerocharge bridge --policy ...`):
/// `AEROCHARGE_OUT=DIR cargo test --release -p aerocharge-tests --test sitl -- --ignored write_constant_step`.
#[test]
#[ignore]
fn write_constant_step_policies() {
    let dir = PathBuf::from(std::env::var_os("AEROCHARGE_OUT").expect("AEROCHARGE_OUT"));
    for (step, name) in [(3.5f32, "step-3.5.bin"), (8.0, "step-8.bin")] {
        std::fs::write(dir.join(name), constant_step_policy(step)).unwrap();
    }
}

/// A measurement for docs/mavlink.md, not a check (eight short flights):
/// `cargo test --release -p aerocharge-tests --test sitl -- --ignored --nocapture`.
#[test]
#[ignore]
fn measure_lag_with_and_without_feed_forward() {
    for step in [3.5f32, 8.0] {
        for ff in [true, false] {
            let blob = constant_step_policy(step);
            // east from x = 100 until the border at 400
            let slots = (280.0 / step) as u32;
            let (s, mut b) = copter_configs(slots, 0.0);
            b.feed_forward = ff;
            b.landing_timeout_s = Some(0.0);
            let f = fly_full(
                s,
                b,
                &blob,
                Duration::from_secs(120),
                Duration::from_secs(2),
                udpout,
            );
            let r = f.bridge.expect("completes");
            let (mean, max, steady) = slot_end_lag(&r);
            eprintln!(
                "{step} m steps, feed-forward {ff}: lag at the slot's end mean {mean:.2} m, \
                 max {max:.2} m, steady {steady:.2} m"
            );
        }
    }
}

/// A policy flown on the copter vehicle, seeds 7-14, against
/// `evaluate --seed S --episodes 1` under `motion = "copter"` with the same
/// scenario: the flown f1 as the vehicle scored it and as the bridge scored
/// itself, and the share of seeds within 3 %. Each flight's actions are also
/// replayed open loop through the model, which separates what the vehicle
/// model misses (the replay against the flight) from the policy's branching
/// on centimetres (the closed-loop `evaluate` against the replay);
/// `AEROCHARGE_SLOT_TRACE=1` prints every slot end of both.
fn fly_against_evaluate(blob: &[u8], sc: &Scenario) -> usize {
    let copter = Scenario {
        motion: MotionMode::Copter,
        ..sc.clone()
    };
    let mut errors = Vec::new();
    for seed in 7..=14u64 {
        let (mut s, mut b) = copter_configs(200, 0.0);
        s.scenario = sc.clone();
        s.seed = seed;
        b.scenario = sc.clone();
        b.seed = seed;
        b.landing_timeout_s = Some(0.0);
        let f = fly_full(
            s,
            b,
            blob,
            Duration::from_secs(120),
            Duration::from_secs(1),
            udpout,
        );
        let r = f.bridge.expect("completes");
        let m = f.sitl.metrics;
        let own = r.flown.map_or(f32::NAN, |m| m.f1);
        let model = evaluate_f1(blob, &copter, seed);
        let e = 100.0 * (m.f1 - model) / model;
        errors.push(e);
        // the flown actions replayed open loop through the model: what the
        // vehicle model itself misses, apart from the policy's branching
        let mut env = aerocharge_core::Env::new(copter.clone()).unwrap();
        env.reset(seed);
        let mut first_apart = None;
        let (mut sum_d, mut max_d, mut p_apart, mut data_model) = (0.0f32, 0.0f32, 0, 0.0f32);
        for (rec, fl) in r.slots.iter().zip(&f.sitl.track) {
            env.step(rec.action).unwrap();
            let at = env.last_slot();
            let d =
                ((fl.x_m - at.position_m[0]).powi(2) + (fl.y_m - at.position_m[1]).powi(2)).sqrt();
            sum_d += d;
            max_d = max_d.max(d);
            p_apart += ((fl.p_u_w - at.p_u_w).abs() > 1e-3) as u32;
            data_model += at.data_total_bits;
            if std::env::var_os("AEROCHARGE_SLOT_TRACE").is_some() {
                eprintln!(
                    "    slot {} flown ({:.2}, {:.2}) model ({:.2}, {:.2}) {d:.3} m, data {:.1} / {:.1}",
                    rec.slot, fl.x_m, fl.y_m, at.position_m[0], at.position_m[1], fl.data_bits,
                    at.data_total_bits
                );
            }
            if first_apart.is_none() && d > 1.0 {
                first_apart = Some(rec.slot);
            }
        }
        let data_flown: f32 = f.sitl.track.iter().map(|t| t.data_bits).sum();
        eprintln!(
            "  slot ends against the replay: {} slots, mean {:.3} m apart, max {max_d:.3} m, \
             {p_apart} powers differ, data {data_flown:.0} against {data_model:.0} bit",
            f.sitl.track.len(),
            sum_d / f.sitl.track.len().max(1) as f32,
        );
        let replay = env.metrics().f1;
        eprintln!(
            "seed {seed}: flown f1 {:.1} (per-slot {:.1}, cumulative {:.1}, data {:.0} bit, \
             final Jain {:.3}; the bridge's own score {own:.1}), evaluate copter {model:.1}: \
             {e:+.2} %; its actions replayed open loop {replay:.1} ({:+.2} %), first slot more \
             than 1 m apart {first_apart:?}",
            m.f1,
            m.f1_per_slot,
            m.f1_cumulative,
            m.total_data_bits,
            m.final_jain,
            100.0 * (m.f1 - replay) / replay,
        );
    }
    let within = errors.iter().filter(|e| e.abs() <= 3.0).count();
    let mean = errors.iter().sum::<f32>() / errors.len() as f32;
    eprintln!(
        "{within} of {} seeds within 3 %, mean error {mean:+.2} %",
        errors.len()
    );
    within
}

/// `policies/paper-metric.bin` (trained under ideal motion) flown on the copter vehicle against `evaluate`
/// ([`fly_against_evaluate`]). Run by hand (about 25 s of wall a flight):
/// `cargo test --release -p aerocharge-tests --test sitl -- --ignored measure_paper_metric --nocapture`.
#[test]
#[ignore]
fn measure_paper_metric_policy_flights_against_evaluate() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let blob = std::fs::read(root.join("policies/paper-metric.bin")).unwrap();
    let sc = aerocharge_train::scenario_file::load(Some(&root.join("policies/paper-metric.toml")))
        .unwrap();
    fly_against_evaluate(&blob, &sc);
}

/// The shipped operator policy (`policies/default.bin`, trained under copter
/// motion) flown the same way; `AEROCHARGE_POLICY=BLOB AEROCHARGE_SCENARIO=TOML`
/// flies another:
/// `cargo test --release -p aerocharge-tests --test sitl -- --ignored measure_operator --nocapture`.
#[test]
#[ignore]
fn measure_operator_policy_flights_against_evaluate() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let pick = |var: &str, default: &str| {
        std::env::var_os(var).map_or_else(|| root.join(default), PathBuf::from)
    };
    let blob = std::fs::read(pick("AEROCHARGE_POLICY", "policies/default.bin")).unwrap();
    let sc = aerocharge_train::scenario_file::load(Some(&pick(
        "AEROCHARGE_SCENARIO",
        "policies/default.toml",
    )))
    .unwrap();
    fly_against_evaluate(&blob, &sc);
}
