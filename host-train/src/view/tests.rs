//! The flight view's tests: a flight's numbers against `evaluate`'s, every
//! file kind read back, bad input refused by name, the drawing's elements.

use super::*;
use crate::evaluate::evaluate;
use crate::policy::baseline;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerocharge-view-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn jain_and_shares_by_hand() {
    // (1 + 3)^2 / (2 (1 + 9)) = 0.8
    assert!((jain(&[1.0, 3.0]) - 0.8).abs() < 1e-6);
    assert_eq!(jain(&[0.0, 0.0]), 0.0);
    assert_eq!(shares(&[1.0, 3.0]), vec![0.25, 0.75]);
    assert_eq!(shares(&[0.0, 0.0]), vec![0.0, 0.0]);
}

#[test]
fn a_policy_flight_ends_on_the_measures_evaluate_reports() {
    let s = Scenario::default();
    let f = Flight::of_policy(&s, baseline("tour").unwrap().as_mut(), 3, "tour").unwrap();
    let e = evaluate(&s, "tour", baseline("tour").unwrap().as_mut(), 1, 3, || {}).unwrap();
    let m = &e.episodes[0].metrics;
    let last = f.last().unwrap();
    assert_eq!(f.slots.len(), s.slots as usize);
    assert_eq!(last.data_bits, m.total_data_bits);
    assert_eq!(last.f1_per_slot, m.f1_per_slot);
    assert_eq!(last.f1_cumulative, m.f1_cumulative);
    assert_eq!(last.energy_j, m.f2);
    assert_eq!(last.border_slots, m.border_slots);
    assert!((last.jain_cumulative - m.final_jain).abs() < 1e-6);
    // deliveries add up slot by slot
    let sum: f32 = f.slots.iter().map(|v| v.data_slot_bits).sum();
    assert!((sum - last.data_bits).abs() < 1e-2 * last.data_bits.max(1.0));
    // an uplink link is a BLS that delivered; a power link one in range
    for v in &f.slots {
        for &i in &v.uplink {
            assert!(
                v.charged.contains(&i),
                "slot {}: BLS {i} uplinks out of range",
                v.t
            );
        }
    }
}

#[test]
fn a_trace_replays_to_the_episode_it_was_written_from() {
    let s = Scenario::default();
    let d = tmp("trace");
    let mut env = Env::new(s.clone()).unwrap();
    let text =
        crate::evaluate::trace_episode(&mut env, baseline("tour").unwrap().as_mut(), 5).unwrap();
    let path = d.join("t.csv");
    std::fs::write(&path, &text).unwrap();
    assert_eq!(source_of(&path).unwrap(), Source::Trace);
    let f = of_trace(&s, &path, 5).unwrap();
    let direct = Flight::of_policy(&s, baseline("tour").unwrap().as_mut(), 5, "tour").unwrap();
    // ideal motion: the scored positions are the flown ones
    let (a, b) = (f.last().unwrap(), direct.last().unwrap());
    assert_eq!(f.slots.len(), direct.slots.len());
    assert!((a.data_bits - b.data_bits).abs() <= 1e-3 * b.data_bits);
    assert!((a.f1_per_slot - b.f1_per_slot).abs() <= 1e-3 * b.f1_per_slot);
    assert_eq!(a.backlog_bits.len(), s.n_sensors);
    // another seed is another field's traffic: refused nowhere, but differs
    let other = of_trace(&s, &path, 6).unwrap();
    assert_ne!(other.last().unwrap().data_bits, a.data_bits);
    // a truncated trace: its slots so far; a corrupt one: the line named
    let cut: String = text.lines().take(11).map(|l| format!("{l}\n")).collect();
    std::fs::write(&path, cut).unwrap();
    assert_eq!(of_trace(&s, &path, 5).unwrap().slots.len(), 10);
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    lines[1] = lines[1].replacen(',', ",x", 1);
    let bad = lines.join("\n");
    std::fs::write(&path, bad).unwrap();
    let e = of_trace(&s, &path, 5).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("not a number"), "{e}");
    // a trace of another scenario (5 BLSs) is refused by its header
    let five = Scenario {
        n_sensors: 5,
        ..Scenario::default()
    };
    std::fs::write(&path, &text).unwrap();
    let e = of_trace(&five, &path, 5).unwrap_err().to_string();
    assert!(e.contains("5 BLSs"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_bridge_log_scores_each_slot_at_the_next_reported_position() {
    let s = Scenario {
        slots: 3,
        ..Scenario::default()
    };
    let d = tmp("log");
    let log = d.join("b.csv");
    let head = "t_s,kind,slot,target_x_m,target_y_m,target_north_m,target_east_m,target_down_m,reported_x_m,reported_y_m,reported_alt_m,sample_age_s,p_u_w,u_x,u_y,u_p,refused,detail\n";
    std::fs::write(
        &log,
        format!(
            "{head}0.1,Armed,,,,,,,,,,,,,,,,armed\n\
             1.000,slot,1,110.000,100.000,0,0,-50,100.000,100.000,50,0.01,10.0000,0.5,0,1,0,\n\
             2.000,slot,2,120.000,100.000,0,0,-50,108.000,100.000,50,0.01,5.0000,0.5,0,0,0,\n\
             3.000,slot,3,130.000,100.000,0,0,-50,118.000,100.000,50,0.01,1.0000,0.5,0,0,0,\n\
             4.000,close,3,,,,,,128.000,100.000,,,1.0000,,,,,\n"
        ),
    )
    .unwrap();
    assert_eq!(source_of(&log).unwrap(), Source::BridgeLog);
    let f = of_bridge_log(&s, &log, 0).unwrap();
    assert_eq!(f.slots.len(), 3);
    assert_eq!(f.slots[0].uav_m, [108.0, 100.0]);
    assert_eq!(f.slots[0].target_m, [110.0, 100.0]);
    assert_eq!(f.slots[0].p_u_w, 10.0);
    assert_eq!(f.slots[2].uav_m, [128.0, 100.0]);
    // the same slots through the builder
    let mut b = FlightBuilder::new(&s, 0, "b").unwrap();
    b.push([108.0, 100.0], 10.0, [110.0, 100.0]).unwrap();
    b.push([118.0, 100.0], 5.0, [120.0, 100.0]).unwrap();
    b.push([128.0, 100.0], 1.0, [130.0, 100.0]).unwrap();
    assert_eq!(b.flight().slots, f.slots);
    // past the episode and a NaN are refused, nothing changed
    assert!(b.push([1.0, 1.0], 1.0, [1.0, 1.0]).is_err());
    assert_eq!(b.flight().slots.len(), 3);
    let mut b = FlightBuilder::new(&s, 0, "b").unwrap();
    assert!(b.push([f32::NAN, 1.0], 1.0, [1.0, 1.0]).is_err());
    assert!(b.push([1.0, 1.0], 1.0, [f32::NAN, 1.0]).is_err());
    assert!(b.flight().slots.is_empty());
    // not a bridge log
    std::fs::write(&log, "a,b\n1,2\n").unwrap();
    assert!(source_of(&log).is_err());
    let e = of_bridge_log(&s, &log, 0).unwrap_err().to_string();
    assert!(e.contains("no `kind` column"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_drawing_has_every_bls_the_uav_and_the_target() {
    let s = Scenario::default();
    let a = Flight::of_policy(&s, baseline("tour").unwrap().as_mut(), 7, "tour").unwrap();
    let k = 40;
    let svg = draw::frame(std::slice::from_ref(&a), k).to_svg();
    assert_eq!(svg.matches("class=\"bls\"").count(), s.n_sensors);
    assert_eq!(svg.matches("class=\"uav\"").count(), 1);
    assert_eq!(svg.matches("class=\"target\"").count(), 1);
    let p = a.slots[k - 1].uav_m;
    assert!(svg.contains(&format!(
        "data-x=\"{}\" data-y=\"{}\" data-slot=\"{k}\"",
        p[0], p[1]
    )));
    // two side by side: both fields and a difference bar per BLS
    let b = Flight::of_policy(&s, baseline("planner").unwrap().as_mut(), 7, "planner").unwrap();
    let svg = draw::frame(&[a.clone(), b], k).to_svg();
    assert_eq!(svg.matches("class=\"bls\"").count(), 2 * s.n_sensors);
    assert_eq!(svg.matches("class=\"share-diff\"").count(), s.n_sensors);
    // text is escaped
    let mut odd = a;
    odd.header.name = "<a&b>".into();
    let svg = draw::frame(&[odd], 1).to_svg();
    assert!(svg.contains("&lt;a&amp;b&gt;") && !svg.contains("<a&b>"));
}

#[test]
fn the_gif_has_a_frame_per_step() {
    let s = Scenario {
        slots: 10,
        ..Scenario::default()
    };
    let d = tmp("gif");
    let f = Flight::of_policy(&s, baseline("tour").unwrap().as_mut(), 7, "tour").unwrap();
    let path = d.join("a.gif");
    draw::gif(&[f], &path, 5, 500).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(&bytes[..6], b"GIF89a");
    // frames 0, 5, 10, then the end held 4 more times (2 s at 500 ms)
    let frames = bytes.windows(2).filter(|w| w == &[0x21, 0xF9]).count();
    assert_eq!(frames, 3 + 4);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_server_serves_the_view_and_nothing_else() {
    use std::io::{Read, Write};
    let s = Scenario {
        slots: 5,
        ..Scenario::default()
    };
    let f = Flight::of_policy(&s, baseline("tour").unwrap().as_mut(), 1, "tour").unwrap();
    let srv = server::serve("127.0.0.1:0", server::Shared::replay(vec![f])).unwrap();
    let get = |req: &str| {
        let mut c = std::net::TcpStream::connect(srv.addr()).unwrap();
        c.write_all(req.as_bytes()).unwrap();
        let mut out = String::new();
        c.read_to_string(&mut out).unwrap();
        out
    };
    let page = get("GET / HTTP/1.0\r\n\r\n");
    assert!(
        page.starts_with("HTTP/1.0 200") || page.starts_with("HTTP/1.1 200"),
        "{page}"
    );
    assert!(page.contains("AeroCharge flight view"));
    let slots = get("GET /api/slots?flight=0&from=3 HTTP/1.0\r\n\r\n");
    let body = slots.split("\r\n\r\n").nth(1).unwrap();
    let v: serde_json::Value = serde_json::from_str(body).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 2);
    assert!(get("GET /api/frame?k=2 HTTP/1.0\r\n\r\n").contains("class=\"uav\""));
    assert!(get("GET /etc/passwd HTTP/1.0\r\n\r\n").contains(" 404 "));
    assert!(get("GET /api/slots?flight=9 HTTP/1.0\r\n\r\n").contains(" 404 "));
    assert!(get("POST / HTTP/1.0\r\nContent-Length: 0\r\n\r\n").contains(" 405 "));
    // a replay's event stream says done at once, after its slots
    let ev = get("GET /api/events HTTP/1.0\r\n\r\n");
    assert_eq!(ev.matches("event: slot").count(), 5);
    assert!(ev.contains("event: done"));
    srv.stop();
}

#[test]
fn a_live_flight_streams_each_slot_as_it_is_pushed() {
    use std::io::{BufRead, BufReader, Write};
    let s = Scenario {
        slots: 3,
        ..Scenario::default()
    };
    let live = server::Live::new(FlightBuilder::new(&s, 0, "live").unwrap());
    let srv = server::serve("127.0.0.1:0", live.shared()).unwrap();
    let mut c = std::net::TcpStream::connect(srv.addr()).unwrap();
    c.write_all(b"GET /api/events HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let mut r = BufReader::new(c);
    let mut next_event = || {
        let mut line = String::new();
        loop {
            line.clear();
            r.read_line(&mut line).unwrap();
            if line.starts_with("event: ") {
                return line.trim().to_owned();
            }
        }
    };
    live.push([110.0, 100.0], 10.0, [120.0, 100.0]).unwrap();
    assert_eq!(next_event(), "event: slot");
    live.push([120.0, 100.0], 10.0, [130.0, 100.0]).unwrap();
    assert_eq!(next_event(), "event: slot");
    live.finish(std::time::Duration::from_secs(2));
    assert_eq!(next_event(), "event: done");
    srv.stop();
}
