//! `bridge` and `sitl`: a policy flying an autopilot over MAVLink, and the
//! simulated vehicle it can fly.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use aerocharge_mavlink_bridge::bridge::SignalAction;
use aerocharge_mavlink_bridge::sitl::Dynamics;
use aerocharge_mavlink_bridge::{link, Autopilot, Bridge, BridgeConfig, EndAction, Link};
use aerocharge_mavlink_bridge::{Sitl, SitlConfig};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use super::{emitln, load_scenario, parse_ned, parse_pair, parse_point, read, write_json};

/// `--autopilot` / `--flavour`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum AutopilotArg {
    /// ArduPilot Copter (GUIDED).
    #[value(alias = "arducopter", alias = "apm")]
    Ardupilot,
    /// PX4 (OFFBOARD).
    Px4,
}

impl From<AutopilotArg> for Autopilot {
    fn from(a: AutopilotArg) -> Self {
        match a {
            AutopilotArg::Ardupilot => Autopilot::ArduPilot,
            AutopilotArg::Px4 => Autopilot::Px4,
        }
    }
}

/// `--end`: what the vehicle does after the last slot.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum EndArg {
    /// Return to launch.
    Rtl,
    /// Land where it is.
    Land,
}

/// `--on-signal`: what a first SIGINT / SIGTERM commands.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SignalArg {
    /// Return to launch.
    Rtl,
    /// Land where it is.
    Land,
    /// Hold position and altitude with no pilot needed (ArduPilot BRAKE, PX4 AUTO.LOITER).
    #[value(alias = "loiter")]
    Hold,
}

/// `--dynamics`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum DynamicsArg {
    /// ArduCopter's position controller and rates, as measured.
    Copter,
    /// A fast first-order vehicle.
    Agile,
}

/// `bridge`.
#[derive(Args)]
pub struct BridgeArgs {
    /// Weight file (policy.bin, float or int8).
    #[arg(long)]
    policy: PathBuf,
    /// rust-mavlink address: udpout:HOST:PORT, udpin:HOST:PORT, tcpout:HOST:PORT, serial:DEV:BAUD.
    #[arg(long)]
    connect: String,
    /// The autopilot's conventions.
    #[arg(long, value_enum, default_value = "ardupilot")]
    autopilot: AutopilotArg,
    /// Scenario TOML (area, altitude, slots, the BLS field).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Episode seed of the bridge's BLS-field twin.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Mission seconds per wall second (match the simulator's --speedup).
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Area coordinates X,Y of the vehicle's home (its HOME_POSITION); default the scenario's UAV start.
    #[arg(long)]
    origin: Option<String>,
    /// How far the area is turned on the ground, degrees counter-clockwise from east
    /// (90: area +x points north); the vehicle's `sitl --heading` must match.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    heading: f32,
    /// Per-slot CSV log (targets, reported positions, P_U, link and mode events).
    #[arg(long)]
    log: Option<PathBuf>,
    /// After the last slot.
    #[arg(long, value_enum, default_value = "rtl")]
    end: EndArg,
    /// Also accept and send MAVLink 1.
    #[arg(long)]
    mavlink1: bool,
    /// Write the bridge's report (slots, events, counters) as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
    /// On SIGINT / SIGTERM once airborne: stop the mission and command this (before take-off nothing is commanded; a second signal aborts at once).
    #[arg(long, value_enum, default_value = "rtl")]
    on_signal: SignalArg,
    /// Wait this long for the vehicle's position estimate (a cold ArduPilot SITL needs about 41 s), s.
    #[arg(long, default_value_t = 120.0)]
    ready_timeout: f64,
    /// Send position-only targets (no velocity feed-forward along the slot).
    #[arg(long)]
    no_feed_forward: bool,
    /// Wait this long for landed and disarmed after the end command, s (default: from the distance home and the altitude; 0: do not wait).
    #[arg(long)]
    landing_timeout: Option<f64>,
    /// Serve a live view of the flight on this address (127.0.0.1:8080, say): each slot as the
    /// bridge closes it at the reported position (`aerocharge view` replays the log after).
    #[arg(long)]
    view: Option<String>,
}

impl BridgeArgs {
    fn config(&self) -> Result<BridgeConfig> {
        Ok(BridgeConfig {
            autopilot: self.autopilot.into(),
            scenario: load_scenario(&self.scenario)?,
            seed: self.seed,
            origin_m: self.origin.as_deref().map(parse_point).transpose()?,
            heading_deg: self.heading,
            time_scale: self.time_scale,
            end: match self.end {
                EndArg::Rtl => EndAction::Rtl,
                EndArg::Land => EndAction::Land,
            },
            allow_mavlink1: self.mavlink1,
            on_signal: match self.on_signal {
                SignalArg::Rtl => SignalAction::Rtl,
                SignalArg::Land => SignalAction::Land,
                SignalArg::Hold => SignalAction::Hold,
            },
            ready_timeout_s: self.ready_timeout,
            feed_forward: !self.no_feed_forward,
            landing_timeout_s: self.landing_timeout,
            ..BridgeConfig::default()
        })
    }
}

/// Flies the policy; the report is written whatever happened.
pub fn bridge(a: BridgeArgs) -> Result<()> {
    let cfg = a.config()?;
    let blob = read(&a.policy)?;
    let log: Option<Box<dyn std::io::Write + Send>> = match &a.log {
        Some(p) => Some(Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("{}: cannot create", p.display()))?,
        ))),
        None => None,
    };
    let (stop, signal) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
    );
    let viewed = match &a.view {
        Some(addr) => Some(super::view::live(
            addr,
            &cfg.scenario,
            cfg.seed,
            &a.policy.to_string_lossy(),
        )?),
        None => None,
    };
    let mut bridge = Bridge::connect(cfg, &blob, &a.connect, log)?;
    if let Some((live, _)) = &viewed {
        let live = live.clone();
        bridge.on_slot(move |c| {
            // a slot the view cannot score is left out of the view only
            let _ = live.push(c.position_m, c.p_u_w, c.target_m);
        });
    }
    bridge.set_signal(signal.clone());
    let abort = stop.clone();
    // the first signal ends the mission cleanly, a second aborts
    ctrlc::set_handler(move || {
        if signal.swap(true, Ordering::Relaxed) {
            abort.store(true, Ordering::Relaxed);
        }
    })
    .context("cannot install the signal handler")?;
    // every event as it happens, on stderr
    bridge.on_event(|e| eprintln!("{:9.2} s  {:?}  {}", e.t_s, e.kind, e.detail));
    let flown = bridge.fly(&stop);
    if let Some((live, _)) = &viewed {
        live.finish(std::time::Duration::from_secs(2));
    }
    let r = bridge.report();
    if let Some(p) = &a.report {
        // nothing the flight learnt is lost
        write_json(p, r)?;
    }
    // the flight's own score, also where it was cut short
    if let Some(m) = &r.flown {
        eprintln!(
            "flown, scored from the reported positions over {} slots: {}",
            m.slots,
            aerocharge_train::evaluate::measures_line(m)
        );
    }
    flown?;
    emitln(&format!(
        "{:?}: {} slots flown, {} refused actions, {} late slots, {} reconnects, landed {}",
        r.outcome,
        r.slots.len(),
        r.refused_actions,
        r.late_slots,
        r.reconnects,
        r.landed
    ))
}

/// `sitl`.
#[derive(Args)]
pub struct SitlArgs {
    /// Address to listen on (udpin:HOST:PORT; a bare HOST:PORT means udpin).
    #[arg(long)]
    listen: String,
    /// Which autopilot to imitate.
    #[arg(long, value_enum, default_value = "ardupilot")]
    flavour: AutopilotArg,
    /// Scenario TOML (the BLS field and slot timing).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Episode seed of the BLS field (as `evaluate --seed`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Area coordinates X,Y of home (where it takes off); default the scenario's UAV start.
    #[arg(long)]
    origin: Option<String>,
    /// How far the area is turned on the ground, degrees counter-clockwise from east
    /// (as the bridge's --heading).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    heading: f32,
    /// Home's position N,E,D (m) in the vehicle's local NED frame, whose origin is the EKF's
    /// (ArduPilot keeps the EKF origin where GPS locked and sets home where it arms); the
    /// bridge reads it from HOME_POSITION. Default 0,0,0.
    #[arg(long, allow_negative_numbers = true)]
    home_ned: Option<String>,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Probability that a message, either direction, is lost.
    #[arg(long, default_value_t = 0.0)]
    drop: f32,
    /// Probability that line noise (garbage, unknown ids, undecodable frames) follows a message.
    #[arg(long, default_value_t = 0.0)]
    noise: f32,
    /// Added one-way latency, ms (simulated).
    #[arg(long, default_value_t = 0.0)]
    latency: f64,
    /// Link blackout T0..T1, seconds after the episode starts.
    #[arg(long)]
    blackout: Option<String>,
    /// A pilot takes over this many seconds after the episode starts (ArduPilot LOITER, PX4
    /// AUTO.LOITER, with the sticks held: LOITER holds its altitude).
    #[arg(long)]
    pilot_takeover: Option<f64>,
    /// Give up after this many simulated seconds.
    #[arg(long, default_value_t = 1200.0)]
    max_time: f64,
    /// Vehicle dynamics; default copter for ardupilot, agile for px4.
    #[arg(long, value_enum)]
    dynamics: Option<DynamicsArg>,
    /// Seconds after boot before the EKF navigates and positions flow (0: at once).
    #[arg(long, default_value_t = 40.0)]
    ready_delay: f64,
    /// Boot flying at this altitude (m), armed, in GUIDED / OFFBOARD (a vehicle to re-attach to).
    #[arg(long)]
    start_airborne: Option<f32>,
    /// Write the flown episode's metrics, track and events as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Serve a live view of the scored slots on this address (127.0.0.1:8080, say).
    #[arg(long)]
    view: Option<String>,
}

impl SitlArgs {
    fn config(&self) -> Result<SitlConfig> {
        let base = SitlConfig::for_flavour(self.flavour.into());
        let blackout = self.blackout.as_deref();
        Ok(SitlConfig {
            dynamics: match self.dynamics {
                Some(DynamicsArg::Copter) => Dynamics::Copter,
                Some(DynamicsArg::Agile) => Dynamics::Agile,
                None => base.dynamics,
            },
            ready_delay_s: self.ready_delay,
            start_airborne_m: self.start_airborne,
            scenario: load_scenario(&self.scenario)?,
            seed: self.seed,
            origin_m: self.origin.as_deref().map(parse_point).transpose()?,
            heading_deg: self.heading,
            home_ned_m: self
                .home_ned
                .as_deref()
                .map(parse_ned)
                .transpose()?
                .unwrap_or([0.0; 3]),
            speedup: self.speedup,
            drop: self.drop,
            noise: self.noise,
            latency_s: self.latency / 1000.0,
            blackout: blackout
                .map(|b| parse_pair("--blackout", b, "..", "T0..T1 in seconds"))
                .transpose()?,
            pilot_takeover_s: self.pilot_takeover,
            max_time_s: self.max_time,
            ..base
        })
    }
}

/// Runs the simulated vehicle until the episode is scored.
pub fn sitl(a: SitlArgs) -> Result<()> {
    let cfg = a.config()?;
    let viewed = match &a.view {
        Some(addr) => Some(super::view::live(addr, &cfg.scenario, cfg.seed, "sitl")?),
        None => None,
    };
    let mut vehicle = Sitl::new(cfg)?;
    if let Some((live, _)) = &viewed {
        let live = live.clone();
        vehicle.on_slot(move |s| {
            let _ = live.push([s.x_m, s.y_m], s.p_u_w, [s.target_x_m, s.target_y_m]);
        });
    }
    let address = link::listen_address(&a.listen);
    let mut link = Link::open(&address, (1, 1), false)
        .with_context(|| format!("cannot listen on `{address}`"))?;
    let r = vehicle.run(&mut link, &AtomicBool::new(false));
    if let Some((live, _)) = &viewed {
        live.finish(std::time::Duration::from_secs(2));
    }
    let m = &r.metrics;
    emitln(&format!(
        "{} slots scored: {}; \
         {} setpoints ({} outside the area), {} dropped, {} blacked out; final mode {}, landed {}",
        r.slots_scored,
        aerocharge_train::evaluate::measures_line(m),
        r.setpoints,
        r.setpoints_outside_area,
        r.dropped,
        r.blacked_out,
        r.final_mode,
        r.landed
    ))?;
    match a.out {
        Some(p) => write_json(&p, &r),
        None => Ok(()),
    }
}
