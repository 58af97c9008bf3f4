//! What the vehicle reports: the flown slots, its events and the score.

use super::*;

/// One scored slot of the flown episode.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct FlownSlot {
    /// Slot `k`, 1-based.
    pub slot: u32,
    /// Vehicle position at the slot's end, area frame, m.
    pub x_m: f32,
    /// See `x_m`.
    pub y_m: f32,
    /// Altitude, m.
    pub altitude_m: f32,
    /// `P_U` in force, W.
    pub p_u_w: f32,
    /// Data collected in the slot, bit.
    pub data_bits: f32,
    /// The target the vehicle was flying to at the slot's end, area frame,
    /// m (its own position before any setpoint).
    pub target_x_m: f32,
    /// See `target_x_m`.
    pub target_y_m: f32,
}

/// What kind of thing a [`VehicleEvent`] reports (like the bridge's
/// `EventKind`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleEventKind {
    /// A link read or write error (logged once per second at most).
    Link,
    /// A fault injected by the configuration (blackout).
    Fault,
    /// A command and the vehicle's answer.
    Command,
    /// A flight-mode change.
    Mode,
    /// Armed or disarmed, landed.
    Arming,
    /// The scored episode started or ended.
    Episode,
    /// A STATUSTEXT the vehicle sent.
    Says,
}

/// A timestamped vehicle event (mode changes, commands, faults).
#[derive(Clone, Debug, serde::Serialize)]
pub struct VehicleEvent {
    /// Simulated seconds since boot.
    pub t_s: f64,
    /// What kind of event.
    pub kind: VehicleEventKind,
    /// What happened.
    pub what: String,
}

/// What the simulated flight did and how it scored.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SitlReport {
    /// Flavour flown.
    pub flavour: Autopilot,
    /// Episode seed of the BLS field.
    pub seed: u64,
    /// The episode's metrics from the flown trajectory (f1, f2, ...).
    pub metrics: EpisodeMetrics,
    /// Slots scored (the scenario's `T` when the episode completed).
    pub slots_scored: u32,
    /// Episode start `t0`, simulated s since boot (`None`: never started).
    pub t0_s: Option<f64>,
    /// Every scored slot.
    pub track: Vec<FlownSlot>,
    /// Position targets obeyed or recorded.
    pub setpoints: u64,
    /// Position targets refused (wrong frame, ignored position bits,
    /// non-finite, wrong target system).
    pub setpoints_refused: u64,
    /// Position targets outside the area (0.5 m slack).
    pub setpoints_outside_area: u64,
    /// Longest gap between two position targets while in the mission
    /// mode after the episode started, s (the re-send stream's health).
    pub max_setpoint_gap_s: f64,
    /// `wpt_pwr` values received.
    pub wpt_power_msgs: u64,
    /// `DO_SET_MODE` commands received after the pilot took over.
    pub set_mode_after_takeover: u64,
    /// Times PX4 left OFFBOARD because setpoints stopped.
    pub offboard_losses: u32,
    /// Messages lost to `drop`, inbound and outbound.
    pub dropped: u64,
    /// Messages lost to the blackout.
    pub blacked_out: u64,
    /// Bursts of line noise sent.
    pub noise_sent: u64,
    /// Horizontal distance flown, m.
    pub distance_m: f64,
    /// Highest horizontal speed, m/s.
    pub max_speed_mps: f32,
    /// Final custom mode and its name.
    pub final_mode: String,
    /// Armed at the end.
    pub armed: bool,
    /// On the ground at the end.
    pub landed: bool,
    /// Altitude above home at the end, m.
    pub final_alt_m: f32,
    /// Link counters.
    pub link: LinkStats,
    /// Link read and write errors (the vehicle goes on).
    pub io_errors: u64,
    /// Mode changes, commands and faults, in order.
    pub events: Vec<VehicleEvent>,
    /// Longest wall time between two passes of the vehicle loop, ms (how
    /// long the host stalled the simulation).
    pub max_loop_gap_ms: f64,
    /// Wall time the simulated clock froze through host stalls, s.
    pub frozen_s: f64,
    /// Wall instants of the first and the last message the blackout ate
    /// (tests compare them with the bridge's events).
    #[serde(skip)]
    pub blackout_wall: Option<(Instant, Instant)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_serialise_with_their_kind() {
        let e = VehicleEvent {
            t_s: 2.5,
            kind: VehicleEventKind::Link,
            what: "link read error: reset".into(),
        };
        let v = serde_json::to_value(&e).unwrap();
        assert_eq!(v["kind"], "link");
        assert_eq!(v["what"], "link read error: reset");
    }
}
