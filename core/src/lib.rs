//! # aerocharge-core
//!
//! The system model of a UAV that charges batteryless sensors (BLSs) by RF
//! wireless power transfer (WPT) and collects their data over an OFDMA uplink,
//! and the Markov decision process built on it, after Zhang et al., *Energy
//! Transfer and Data Collection from Batteryless Sensors in Low-altitude
//! Wireless Networks* (the paper), with every gap the paper leaves closed by the
//! project's `docs/model.md`.
//!
//! ## Design
//!
//! This crate is what a flight controller runs, so it is `no_std`, allocates
//! nothing, computes in `f32` only (through `libm`, so results are bit-identical
//! on every target) and cannot panic on any input that passed validation.
//! Capacities are compile-time constants ([`N_MAX`] sensors, [`OBS_MAX`]
//! observation values); a [`Scenario`] is checked once by [`Scenario::validate`]
//! and every later computation may rely on it.
//!
//! Power and channel quantities span more than twelve orders of magnitude
//! (a 10 W transmitter, a -110 dBm noise floor), so the hot path works in the dB
//! domain and converts to linear units only where a formula needs them (the
//! Shannon rate). The linear forms of the paper's equations are kept beside the
//! dB ones as reference implementations and tested against each other.
//!
//! One module per model, data flowing one way:
//! [`wpt`] (Eq. 1-2) and [`channel`] (Eq. 3-6) feed [`uplink`] (Eq. 7-8);
//! [`traffic`] fills the sensors' buffers; [`energy`] prices the flight
//! (Eq. 9-11); [`fairness`] scores the slot (Eq. 12); [`env`] ties them into the
//! MDP of Sec. IV-A with the reward of Eq. 18.
//!
//! ## What the model leaves out
//!
//! The UAV flies at one fixed altitude; its speed changes instantly at slot
//! boundaries under the paper's `ideal` motion (the `copter` motion of
//! [`motion`] limits speed, acceleration and jerk instead; neither prices
//! acceleration); the WPT link has no small-scale fading
//! (only the uplink does, in [`ChannelMode::Random`]); BLSs neither store energy
//! across slots nor contend for subchannels (each gets `B / N`).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
// `unsafe` is denied everywhere but `dsp`, the documented and tested
// boundary around the Cortex-M4F instructions the compiler does not emit.
#![deny(unsafe_code)]
#![deny(missing_docs)]

pub mod bound;
pub mod channel;
pub mod checksum;
pub mod dsp;
pub mod energy;
pub mod env;
pub mod fairness;
pub mod kernel;
pub mod motion;
pub mod ops;
pub mod planner;
pub mod policy;
pub mod qpolicy;
pub mod residual;
pub mod rng;
pub mod scenario;
pub mod traffic;
pub mod units;
pub mod uplink;
pub mod weights;
pub mod wpt;

pub use env::{Env, EnvError, EpisodeMetrics, Metric, SlotInfo, StepOutcome};
pub use scenario::{
    ChannelMode, Environment, FairnessMode, MotionMode, ObservationMode, RewardMode, Scenario,
    ScenarioError, TrafficMode,
};

/// Largest number of BLSs a scenario may hold; fixes every per-sensor array.
pub const N_MAX: usize = 64;

/// Largest observation: the `operator` layout for [`N_MAX`] sensors,
/// `7 + 4 N` values.
pub const OBS_MAX: usize = 7 + 4 * N_MAX;

/// Size of the action: `(u_1, u_2, u_3)` in `[-1, 1]^3`.
pub const ACTION_DIM: usize = 3;
