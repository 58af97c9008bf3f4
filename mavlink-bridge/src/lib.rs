//! AeroCharge over MAVLink: a trained policy flying a real autopilot's
//! position controller, and a SITL-style vehicle to fly it against.
//!
//! - [`bridge`]: the companion computer. Handshake (heartbeat, message
//!   intervals, GUIDED / OFFBOARD, arming, take-off), then one policy step
//!   per slot: freshest `LOCAL_POSITION_NED` in, absolute geofenced
//!   `SET_POSITION_TARGET_LOCAL_NED` out, re-sent at >= 10 Hz, `P_U`
//!   published as `NAMED_VALUE_FLOAT "wpt_pwr"`; failsafes for link loss and
//!   pilot take-over; RTL or land at the end; a wait for the vehicle's
//!   position estimate, re-attaching to a vehicle already flying, and a
//!   clean stop (the configured RTL, land or loiter) on a signal.
//! - [`sitl`]: a simulated multicopter (system 1, component 1) with
//!   ArduPilot and PX4 flavours: ArduCopter's position controller, rates and
//!   EKF start-up as a real ArduPilot SITL measured (or an agile point),
//!   telemetry at the requested rates, fault injection, and the BLS field of
//!   `aerocharge-core` scoring the trajectory actually flown.
//! - [`autopilot`]: the two autopilots' mode numbers and conventions.
//! - [`frame`]: the area frame of the model against the vehicle's NED frame.
//! - [`link`]: a MAVLink connection that never blocks and never dies of a
//!   bad packet.
//! - [`clock`]: scaled time, so a 200-slot episode flies in seconds.
//! - [`msg`]: the messages both sides build.
//!
//! Data flows one way: this crate uses core's models and kernel; core knows
//! nothing of MAVLink.
//!
//! # Examples
//!
//! A vehicle on one thread, the bridge flying `policy.bin` against it at
//! ten times real time (`docs/mavlink.md` has the whole story):
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use aerocharge_mavlink_bridge::{Autopilot, Bridge, BridgeConfig, Link, Sitl, SitlConfig};
//!
//! let stop = AtomicBool::new(false);
//! let vehicle = Sitl::new(SitlConfig { speedup: 10.0, ..SitlConfig::for_flavour(Autopilot::Px4) })?;
//! let mut link = Link::open("udpin:127.0.0.1:14550", (1, 1), false)?;
//! let sim = std::thread::spawn(move || vehicle.run(&mut link, &AtomicBool::new(false)));
//!
//! let policy = std::fs::read("runs/sac-ppv/policy.bin")?;
//! let cfg = BridgeConfig { autopilot: Autopilot::Px4, time_scale: 10.0, ..BridgeConfig::default() };
//! let report = Bridge::connect(cfg, &policy, "udpout:127.0.0.1:14550", None)?.run(&stop)?;
//! let flown = sim.join().expect("the vehicle thread");
//! println!("{:?}: f1 {} bit over {} slots", report.outcome, flown.metrics.f1, flown.slots_scored);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod autopilot;
pub mod bridge;
pub mod clock;
pub mod frame;
pub mod link;
pub mod msg;
pub mod sitl;

pub use bridge::{
    Bridge, BridgeConfig, BridgeError, BridgeReport, ClosedSlot, EndAction, Outcome, SignalAction,
};
pub use sitl::{Dynamics, FlownSlot, Sitl, SitlConfig, SitlReport, VehicleEventKind};

pub use autopilot::Autopilot;

pub use frame::AreaFrame;
pub use link::Link;

/// The rust-mavlink crate this one speaks through.
pub use mavlink;
/// The dialect both sides speak (ArduPilot's, which includes `common`).
pub use mavlink::dialects::ardupilotmega as dialect;
