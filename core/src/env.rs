//! The MDP of the paper's Sec. IV-A over the system model.
//!
//! One [`Env::step`] is one slot of length `t_d`, in this order:
//!
//! 1. **Action** (`docs/model.md` "MDP"): `u` in `[-1, 1]^3` (clamped; non-finite is
//!    an error) maps to `a_x = max_step u_1`, `a_y = max_step u_2`,
//!    `P_U = P_min^U + (u_3 + 1) / 2 (P_max^U - P_min^U)`.
//! 2. **Motion** (Eq. 9, C1-C4): `c_t = c_{t-1} + (a_x, a_y)`, clipped to the
//!    area; a clipped move pays the border penalty `r_P` once in the slot.
//!    Under `motion = "copter"` the target `g_t = g_{t-1} + (a_x, a_y)` is
//!    clipped (and pays `r_P`) instead, and [`crate::motion`]'s controller
//!    flies towards it through the slot at 100 Hz: `c_t` is where it ends.
//! 3. **Energy** (Eq. 10-11): `E_t = P(v) t_d + P_U tau t_d / eta_amp`, with
//!    `v` the speed actually flown.
//! 4. **Arrivals** (`docs/model.md` "Data generation"), then
//! 5. **Service**: every BLS within `D_max` of the new position harvests
//!    (Eq. 1-2) during `tau t_d` and sends `min(backlog, R (1 - tau) t_d)` over
//!    its `B / N` subchannel (Eq. 6-8), unless `R < R_th` (C6).
//! 6. **Score**: fair data `sum_i D_i J` (Eq. 12-13, `J` per the fairness
//!    mode), and the reward of Eq. 18:
//!    `r_t = xi (sum_{t'<=t} fair_t') / (sum_{t'<=t} E_t') - r_P,t`
//!    (or, by the reward mode, the slot's own ratio or the running ratio's
//!    increment; [`crate::RewardMode`]).
//!
//! The episode ends after `T` slots ([`StepOutcome::done`]); it is a time
//! limit, not a terminal state of the dynamics.
//!
//! `step` allocates nothing and is O(N); the costly transcendental work is
//! done only for the BLSs within `D_max` (typically 0-2 of 20).

use crate::channel;
use crate::energy::{charging_energy_j, Propulsion};
use crate::fairness::jain;
use crate::motion::{CopterLimits, CopterState};
use crate::rng::{self, Rng};
use crate::scenario::{
    ChannelMode, FairnessMode, MotionMode, ObservationMode, RewardMode, Scenario, ScenarioError,
    TrafficMode,
};
use crate::traffic;
use crate::units::{lin_to_db, w_to_dbm};
use crate::uplink;
use crate::wpt::{self, Harvester};
use crate::N_MAX;

/// Why a step or an observation was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// An action component was NaN or infinite; nothing was changed.
    #[error("action component {0} is not finite")]
    NonFiniteAction(usize),
    /// The episode already ran its `T` slots; call [`Env::reset`].
    #[error("the episode is over; reset the environment")]
    EpisodeOver,
    /// The observation buffer is shorter than the observation.
    #[error("observation buffer holds {got} values, {need} needed")]
    ObservationBuffer {
        /// Values the observation has.
        need: usize,
        /// Values the buffer holds.
        got: usize,
    },
    /// A measured vehicle state ([`Env::set_vehicle`]) held NaN or an
    /// infinity (component 0-1 the target, 2-3 the velocity); nothing was
    /// changed.
    #[error("vehicle state component {0} is not finite")]
    NonFiniteVehicle(usize),
}

/// The result of one [`Env::step`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// Reward `r_t` (Eq. 18).
    pub reward: f32,
    /// True after slot `T`: the episode is over.
    pub done: bool,
}

/// What happened in the last slot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlotInfo {
    /// Slot index `t`, 1-based (0 before the first step).
    pub t: u32,
    /// UAV position after the move, m.
    pub position_m: [f32; 2],
    /// UAV transmit power `P_U`, W.
    pub p_u_w: f32,
    /// Propulsion energy `E_P`, J.
    pub energy_propulsion_j: f32,
    /// Charging energy `E_C`, J.
    pub energy_charging_j: f32,
    /// Data delivered by each BLS `D_i,t`, bit (first `N` entries used).
    pub data_bits: [f32; N_MAX],
    /// `sum_i D_i,t`, bit.
    pub data_total_bits: f32,
    /// The Jain's index that weighs this slot's data in `f1`.
    pub jain: f32,
    /// `sum_i D_i,t J`, bit.
    pub fair_data_bits: f32,
    /// Data lost to buffer overflow in this slot, bit.
    pub lost_bits: f32,
    /// Reward `r_t`.
    pub reward: f32,
    /// The move was clipped at the border (and paid `r_P`).
    pub border_hit: bool,
}

impl SlotInfo {
    const EMPTY: SlotInfo = SlotInfo {
        t: 0,
        position_m: [0.0; 2],
        p_u_w: 0.0,
        energy_propulsion_j: 0.0,
        energy_charging_j: 0.0,
        data_bits: [0.0; N_MAX],
        data_total_bits: 0.0,
        jain: 0.0,
        fair_data_bits: 0.0,
        lost_bits: 0.0,
        reward: 0.0,
        border_hit: false,
    };
}

/// The per-episode metrics `docs/model.md` asks every evaluation to report.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct EpisodeMetrics {
    /// Slots run so far.
    pub slots: u32,
    /// Fair data collected `f1` (Eq. 13) under the scenario's fairness
    /// mode, bit: [`EpisodeMetrics::f1_per_slot`] or
    /// [`EpisodeMetrics::f1_cumulative`].
    pub f1: f32,
    /// `f1` with the slot's own Jain's index, `sum_t (sum_i D_i,t) J(D_.,t)`:
    /// Eq. 12-13 literally (the paper's formula), whatever the mode, bit.
    pub f1_per_slot: f32,
    /// `f1` with the Jain's index of the deliveries so far,
    /// `sum_t (sum_i D_i,t) J(C_.,t)`: the paper's stated intent ("long-term
    /// fairness"), whatever the mode, bit.
    pub f1_cumulative: f32,
    /// UAV energy `f2` (Eq. 14), J.
    pub f2: f32,
    /// `f1 / f2`, bit/J.
    pub f1_over_f2: f32,
    /// Total data collected `sum_t sum_i D_i,t`, bit.
    pub total_data_bits: f32,
    /// Jain's index of the cumulative deliveries at the end.
    pub final_jain: f32,
    /// The worst-served BLS's share, `min_i C_i / mean_i C_i` (0 when
    /// nothing was delivered): 1 when every BLS delivered alike.
    pub worst_share: f32,
    /// BLSs that delivered nothing in the episode.
    pub unserved_bls: u32,
    /// Fraction of the generated data that was collected,
    /// `total_data_bits / generated_bits` (0 when nothing was generated, as
    /// in `full-buffer`).
    pub collected_fraction: f32,
    /// An upper bound on the data any policy could have collected in this
    /// episode ([`crate::bound`]), bit: 0 until [`Env::score_bound`] sets it
    /// (evaluations call it after the last slot; `step` never computes it),
    /// and 0 on the random channel, which has none.
    pub data_bound_bits: f32,
    /// `total_data_bits / data_bound_bits` (0 where there is no bound).
    pub bound_fraction: f32,
    /// Data generated by the BLSs' requests, bit (0 in `full-buffer`).
    pub generated_bits: f32,
    /// Data lost to buffer overflow, bit.
    pub lost_bits: f32,
    /// Data still buffered at the end, bit.
    pub backlog_left_bits: f32,
    /// Undiscounted return `sum_t r_t`.
    pub episode_return: f32,
    /// Slots that paid the border penalty.
    pub border_slots: u32,
}

/// One of the episode metrics: the one list that evaluation tables, the
/// training CSVs and the firmware's golden file walk, so that none keeps a
/// list of names of its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// [`EpisodeMetrics::f1`].
    F1,
    /// [`EpisodeMetrics::f1_per_slot`].
    F1PerSlot,
    /// [`EpisodeMetrics::f1_cumulative`].
    F1Cumulative,
    /// [`EpisodeMetrics::f2`].
    F2,
    /// [`EpisodeMetrics::f1_over_f2`].
    F1OverF2,
    /// [`EpisodeMetrics::total_data_bits`].
    TotalDataBits,
    /// [`EpisodeMetrics::final_jain`].
    FinalJain,
    /// [`EpisodeMetrics::worst_share`].
    WorstShare,
    /// [`EpisodeMetrics::unserved_bls`].
    UnservedBls,
    /// [`EpisodeMetrics::collected_fraction`].
    CollectedFraction,
    /// [`EpisodeMetrics::data_bound_bits`].
    DataBoundBits,
    /// [`EpisodeMetrics::bound_fraction`].
    BoundFraction,
    /// [`EpisodeMetrics::generated_bits`].
    GeneratedBits,
    /// [`EpisodeMetrics::lost_bits`].
    LostBits,
    /// [`EpisodeMetrics::backlog_left_bits`].
    BacklogLeftBits,
    /// [`EpisodeMetrics::episode_return`].
    EpisodeReturn,
    /// [`EpisodeMetrics::border_slots`].
    BorderSlots,
}

impl Metric {
    /// What an evaluation reports, in table order.
    /// The paper's measures first (`f1` under the scenario's mode, `f2`,
    /// their ratio), then the operator's: `f1` on both readings of fairness,
    /// the data, and how evenly it came.
    pub const EVALUATED: [Metric; 17] = [
        Metric::F1,
        Metric::F2,
        Metric::F1OverF2,
        Metric::F1PerSlot,
        Metric::F1Cumulative,
        Metric::TotalDataBits,
        Metric::GeneratedBits,
        Metric::CollectedFraction,
        Metric::DataBoundBits,
        Metric::BoundFraction,
        Metric::FinalJain,
        Metric::WorstShare,
        Metric::UnservedBls,
        Metric::LostBits,
        Metric::BacklogLeftBits,
        Metric::EpisodeReturn,
        Metric::BorderSlots,
    ];

    /// What the firmware image compares with the host's golden episode,
    /// in the golden file's order (`f32` each).
    pub const FIRMWARE_GOLDEN: [Metric; 7] = [
        Metric::F1,
        Metric::F2,
        Metric::TotalDataBits,
        Metric::FinalJain,
        Metric::LostBits,
        Metric::BacklogLeftBits,
        Metric::EpisodeReturn,
    ];

    /// The name of the field (and of CSV columns and JSON keys).
    pub const fn name(self) -> &'static str {
        match self {
            Metric::F1 => "f1",
            Metric::F1PerSlot => "f1_per_slot",
            Metric::F1Cumulative => "f1_cumulative",
            Metric::F2 => "f2",
            Metric::F1OverF2 => "f1_over_f2",
            Metric::TotalDataBits => "total_data_bits",
            Metric::FinalJain => "final_jain",
            Metric::WorstShare => "worst_share",
            Metric::UnservedBls => "unserved_bls",
            Metric::CollectedFraction => "collected_fraction",
            Metric::DataBoundBits => "data_bound_bits",
            Metric::BoundFraction => "bound_fraction",
            Metric::GeneratedBits => "generated_bits",
            Metric::LostBits => "lost_bits",
            Metric::BacklogLeftBits => "backlog_left_bits",
            Metric::EpisodeReturn => "episode_return",
            Metric::BorderSlots => "border_slots",
        }
    }
}

impl EpisodeMetrics {
    /// The value of `metric` (`border_slots` and `unserved_bls` as counts in
    /// `f32`).
    pub fn get(&self, metric: Metric) -> f32 {
        match metric {
            Metric::F1 => self.f1,
            Metric::F1PerSlot => self.f1_per_slot,
            Metric::F1Cumulative => self.f1_cumulative,
            Metric::WorstShare => self.worst_share,
            Metric::UnservedBls => self.unserved_bls as f32,
            Metric::CollectedFraction => self.collected_fraction,
            Metric::DataBoundBits => self.data_bound_bits,
            Metric::BoundFraction => self.bound_fraction,
            Metric::F2 => self.f2,
            Metric::F1OverF2 => self.f1_over_f2,
            Metric::TotalDataBits => self.total_data_bits,
            Metric::FinalJain => self.final_jain,
            Metric::GeneratedBits => self.generated_bits,
            Metric::LostBits => self.lost_bits,
            Metric::BacklogLeftBits => self.backlog_left_bits,
            Metric::EpisodeReturn => self.episode_return,
            Metric::BorderSlots => self.border_slots as f32,
        }
    }
}

/// Constants derived once from the scenario (reciprocals and dB offsets
/// hoisted out of the per-sensor loop).
#[derive(Clone, Copy, Debug)]
struct Derived {
    n: usize,
    beta0_db: f32,
    alpha: f32,
    d_max2: f32,
    z2: f32,
    harvester: Harvester,
    propulsion: Propulsion,
    /// `10 log10(tau / (1 - tau))`: harvested power to uplink power.
    split_db: f32,
    /// `(1 - tau) t_d`, s.
    uplink_s: f32,
    /// `1 / (P(0) t_d)`, 1/J: the `fair-data` reward's fixed energy.
    inv_hover_slot_j: f32,
    /// `B / N`, Hz.
    subchannel_hz: f32,
    /// `tau t_d / eta_amp`, s.
    charge_s: f32,
    los_a: f32,
    los_b: f32,
    inv_w: f32,
    inv_h: f32,
    inv_q_max: f32,
    inv_slots: f32,
    copter: CopterLimits,
    /// Controller steps per slot under `motion = "copter"`, and their length.
    copter_steps: u32,
    copter_dt: f32,
    inv_slot_s: f32,
    /// `t_d / a_max`, s/m: a velocity of one step per slot reads 1.
    inv_v: f32,
}

/// Controller rate of `motion = "copter"`, Hz (ArduCopter runs its position
/// controller at 100 Hz and more).
const COPTER_HZ: f32 = 100.0;

/// The environment: scenario, state and episode accounting, all fixed-size.
///
/// # Examples
///
/// ```
/// use aerocharge_core::{Env, Scenario, OBS_MAX};
///
/// let mut env = Env::new(Scenario::default())?;
/// env.reset(7);
/// let mut obs = [0.0f32; OBS_MAX];
/// let n = env.observe(&mut obs).unwrap();
/// assert_eq!(n, 42); // 2 + 2 N for N = 20
/// let out = env.step([0.5, -0.5, 1.0]).unwrap(); // 10 m east, 10 m south, 10 W
/// assert_eq!(env.position(), [110.0, 90.0]);
/// assert!(out.reward.is_finite() && !out.done);
/// # Ok::<(), aerocharge_core::ScenarioError>(())
/// ```
#[derive(Clone, Debug)]
pub struct Env {
    sc: Scenario,
    k: Derived,
    rng: Rng,
    sensors: [[f32; 2]; N_MAX],
    backlog: [f32; N_MAX],
    delivered: [f32; N_MAX],
    generated: [f32; N_MAX],
    pos: [f32; 2],
    /// `motion = "copter"`: the vehicle, and its target `g_t`.
    vehicle: CopterState,
    goal: [f32; 2],
    cum_fair: f32,
    cum_energy: f32,
    metrics: EpisodeMetrics,
    last: SlotInfo,
}

/// Maps an action `u` (already clamped to `[-1, 1]^3`) to the displacement
/// `(a_x, a_y)` in m and the transmit power `P_U` in W (`docs/model.md` "MDP").
#[inline]
pub fn controls(sc: &Scenario, u: [f32; 3]) -> (f32, f32, f32) {
    (
        sc.max_step_m * u[0],
        sc.max_step_m * u[1],
        sc.p_u_min_w + 0.5 * (u[2] + 1.0) * (sc.p_u_max_w - sc.p_u_min_w),
    )
}

/// Data a BLS at squared 3-D distance `d2` delivers in one slot under UAV
/// power `p_u_dbm`, from `backlog` bits, with the large- and small-scale
/// fade `fade(P_LoS)` (Eq. 1-8): harvest during `tau t_d`, then uplink over
/// `B / N` during `(1 - tau) t_d`, nothing below `R_th` (C6).
#[inline]
fn link_bits(
    sc: &Scenario,
    k: &Derived,
    d2: f32,
    p_u_dbm: f32,
    backlog: f32,
    fade: impl FnOnce(f32) -> f32,
) -> f32 {
    let pl_db = wpt::path_loss_db(d2, k.alpha);
    // Eq. 1 in dB: P_R = P_U + beta_0 - 10 log10 d^alpha.
    let p_r_dbm = p_u_dbm + k.beta0_db - pl_db;
    let Some(p_h_dbm) = k.harvester.harvested_dbm(p_r_dbm) else {
        return 0.0;
    };
    let p_tx_dbm = p_h_dbm + k.split_db;
    let theta = channel::elevation_deg(sc.altitude_m, libm::sqrtf(d2));
    let p_los = channel::los_probability(theta, k.los_a, k.los_b);
    let fade = fade(p_los);
    // Eq. 3-6: |h|^2 = fade beta_0 d^-alpha.
    let gain_db = k.beta0_db - pl_db + lin_to_db(fade);
    let snr = crate::units::db_to_lin(uplink::snr_db(p_tx_dbm, gain_db, sc.noise_dbm));
    let rate = uplink::rate_bps(k.subchannel_hz, snr);
    uplink::data_sent_bits(backlog, rate, sc.rate_threshold_bps, k.uplink_s)
}

impl Env {
    /// Validates the scenario and builds an environment reset with seed 0.
    pub fn new(scenario: Scenario) -> Result<Env, ScenarioError> {
        scenario.validate()?;
        let sc = scenario;
        let n = sc.n_sensors;
        let tau = sc.wpt_fraction;
        let beta0 = wpt::reference_gain(sc.gain_tx, sc.gain_rx, wpt::wavelength_m(sc.carrier_hz));
        let (los_a, los_b) = sc.los_coefficients();
        let propulsion = Propulsion::new(&sc.propulsion());
        let k = Derived {
            n,
            beta0_db: lin_to_db(beta0),
            alpha: sc.path_loss_exponent,
            d_max2: sc.d_max_m * sc.d_max_m,
            z2: sc.altitude_m * sc.altitude_m,
            harvester: Harvester::new(sc.eh_p_min_dbm, sc.eh_p_max_dbm, sc.eh_eta),
            propulsion,
            split_db: lin_to_db(tau / (1.0 - tau)),
            uplink_s: (1.0 - tau) * sc.slot_s,
            // P(0) > 0 and t_d > 0 (validated)
            inv_hover_slot_j: 1.0 / (propulsion.power_w(0.0) * sc.slot_s),
            subchannel_hz: sc.bandwidth_hz / n as f32,
            charge_s: charging_energy_j(1.0, tau, sc.slot_s, sc.amp_efficiency),
            los_a,
            los_b,
            inv_w: 1.0 / sc.area_width_m,
            inv_h: 1.0 / sc.area_height_m,
            inv_q_max: 1.0 / sc.buffer_bits,
            inv_slots: 1.0 / sc.slots as f32,
            copter: sc.copter_limits(),
            copter_steps: libm::roundf(sc.slot_s * COPTER_HZ).max(1.0) as u32,
            copter_dt: sc.slot_s / libm::roundf(sc.slot_s * COPTER_HZ).max(1.0),
            inv_slot_s: 1.0 / sc.slot_s,
            inv_v: sc.slot_s / sc.max_step_m,
        };
        let mut env = Env {
            sc,
            k,
            rng: rng::seeded(0),
            sensors: [[0.0; 2]; N_MAX],
            backlog: [0.0; N_MAX],
            delivered: [0.0; N_MAX],
            generated: [0.0; N_MAX],
            pos: [0.0; 2],
            vehicle: CopterState::at_rest([0.0; 2]),
            goal: [0.0; 2],
            cum_fair: 0.0,
            cum_energy: 0.0,
            metrics: EpisodeMetrics::default(),
            last: SlotInfo::EMPTY,
        };
        env.place_sensors(None);
        env.reset(0);
        Ok(env)
    }

    fn place_sensors(&mut self, episode_seed: Option<u64>) {
        let n = self.k.n;
        if !self.sc.sensors.is_empty() {
            self.sensors[..n].copy_from_slice(&self.sc.sensors);
            return;
        }
        let mut r = rng::seeded(match episode_seed {
            // a stream of its own, so placement does not shift the episode's draws
            Some(s) => s ^ 0x9E37_79B9_7F4A_7C15,
            None => self.sc.placement_seed,
        });
        let (w, h) = (self.sc.area_width_m, self.sc.area_height_m);
        for s in &mut self.sensors[..n] {
            *s = [w * rng::uniform(&mut r), h * rng::uniform(&mut r)];
        }
    }

    /// Starts a new episode whose randomness comes from `seed` alone: the same
    /// scenario and seed give a bit-identical episode.
    pub fn reset(&mut self, seed: u64) {
        self.rng = rng::seeded(seed);
        if self.sc.redraw_sensors && self.sc.sensors.is_empty() {
            self.place_sensors(Some(seed));
        }
        let start = match self.sc.traffic {
            TrafficMode::Bernoulli => 0.0,
            TrafficMode::FullBuffer => self.sc.buffer_bits,
        };
        self.backlog = [start; N_MAX];
        self.delivered = [0.0; N_MAX];
        self.generated = [0.0; N_MAX];
        self.pos = self.sc.uav_start_m;
        self.vehicle = CopterState::at_rest(self.pos);
        self.goal = self.pos;
        self.cum_fair = 0.0;
        self.cum_energy = 0.0;
        self.metrics = EpisodeMetrics {
            backlog_left_bits: start * self.k.n as f32,
            unserved_bls: self.k.n as u32,
            ..EpisodeMetrics::default()
        };
        self.last = SlotInfo {
            position_m: self.pos,
            ..SlotInfo::EMPTY
        };
    }

    /// Runs one slot. O(N), no allocation. A non-finite action is refused
    /// with nothing changed; components outside `[-1, 1]` are clamped.
    pub fn step(&mut self, action: [f32; 3]) -> Result<StepOutcome, EnvError> {
        if self.metrics.slots >= self.sc.slots {
            return Err(EnvError::EpisodeOver);
        }
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction(i));
        }
        let u = action.map(|a| a.clamp(-1.0, 1.0));
        let (ax, ay, p_u) = controls(&self.sc, u);
        match self.sc.motion {
            // Motion (Eq. 9), clipped to the area (C1, C2).
            MotionMode::Ideal => {
                let want = [self.pos[0] + ax, self.pos[1] + ay];
                Ok(self.advance(want, p_u, None))
            }
            MotionMode::Copter => {
                let (want, pushed) = self.fly_copter(ax, ay);
                Ok(self.advance(want, p_u, Some(pushed)))
            }
        }
    }

    /// `motion = "copter"`: moves the target by `(a_x, a_y)` (clipped to the
    /// area; `true` when clipped) and flies the controller through the slot
    /// behind a reference moving from the old target to the new one at
    /// `(g_t - g_{t-1}) / t_d`. Returns where the vehicle ends the slot.
    fn fly_copter(&mut self, ax: f32, ay: f32) -> ([f32; 2], bool) {
        let k = &self.k;
        let want = [self.goal[0] + ax, self.goal[1] + ay];
        let g = [
            want[0].clamp(0.0, self.sc.area_width_m),
            want[1].clamp(0.0, self.sc.area_height_m),
        ];
        let from = self.goal;
        let step = [g[0] - from[0], g[1] - from[1]];
        let v = [step[0] * k.inv_slot_s, step[1] * k.inv_slot_s];
        let inv_n = 1.0 / k.copter_steps as f32;
        for i in 1..=k.copter_steps {
            let f = i as f32 * inv_n;
            let r = [from[0] + f * step[0], from[1] + f * step[1]];
            self.vehicle.step(&k.copter, r, v, k.copter_dt);
        }
        self.goal = g;
        (self.vehicle.pos, want != g)
    }

    /// Scores one slot that a real (or simulated) vehicle flew: it ended the
    /// slot at `position_m` (area frame, m) while charging with `p_u_w` W.
    ///
    /// This is [`Env::step`] with the motion of Eq. 9 replaced by the
    /// measured position: the propulsion energy (Eq. 10) takes the speed from
    /// the displacement actually flown in the slot, and the harvest, uplink
    /// and score (Eq. 1-8, 12-13, 18) are computed at `position_m`. A
    /// position outside the area is clipped onto its border and pays `r_P`,
    /// as a clipped move does in `step`; `p_u_w` is clamped to
    /// `[P_min^U, P_max^U]` (C5). Non-finite inputs are refused with nothing
    /// changed ([`EnvError::NonFiniteAction`], component 0-1 for the
    /// position, 2 for the power).
    pub fn step_at(&mut self, position_m: [f32; 2], p_u_w: f32) -> Result<StepOutcome, EnvError> {
        if self.metrics.slots >= self.sc.slots {
            return Err(EnvError::EpisodeOver);
        }
        let input = [position_m[0], position_m[1], p_u_w];
        if let Some(i) = input.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction(i));
        }
        let p_u = p_u_w.clamp(self.sc.p_u_min_w, self.sc.p_u_max_w);
        let out = self.advance(position_m, p_u, None);
        // No model of the vehicle flew this slot: it is where it was
        // measured, its target with it (the `operator` observation's vehicle
        // entries read 0).
        self.vehicle = CopterState::at_rest(self.pos);
        self.goal = self.pos;
        Ok(out)
    }

    /// Records a measured vehicle's state after [`Env::step_at`]: the target
    /// it was last sent and its velocity (area frame, m and m/s), which the
    /// `operator` observation reads under `motion = "copter"` as it reads
    /// the copter model's after [`Env::step`]. The bridge calls it with the
    /// setpoint it streams and the velocity the vehicle reports. Nothing
    /// else depends on it. Non-finite values are refused with nothing
    /// changed.
    pub fn set_vehicle(
        &mut self,
        target_m: [f32; 2],
        velocity_mps: [f32; 2],
    ) -> Result<(), EnvError> {
        let input = [target_m[0], target_m[1], velocity_mps[0], velocity_mps[1]];
        if let Some(i) = input.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::NonFiniteVehicle(i));
        }
        self.goal = target_m;
        self.vehicle.vel = velocity_mps;
        Ok(())
    }

    /// The slot dynamics after the motion has been decided: the UAV wants to
    /// end the slot at `want` (clipped to the area here) with power `p_u`.
    /// `pushed` overrides the border test (the copter's target was clipped;
    /// its vehicle overshooting the border is clipped without penalty).
    fn advance(&mut self, want: [f32; 2], p_u: f32, pushed: Option<bool>) -> StepOutcome {
        let k = self.k;
        let n = k.n;
        let new = [
            want[0].clamp(0.0, self.sc.area_width_m),
            want[1].clamp(0.0, self.sc.area_height_m),
        ];
        // Under `motion = "copter"` only the scored position is clipped: the
        // vehicle itself keeps the overshoot past the border that its
        // momentum carries it into (a real copter does, behind a target held
        // on the fence), and comes back under its own controller.
        let border_hit = pushed.unwrap_or(new != want);
        let flown = [new[0] - self.pos[0], new[1] - self.pos[1]];
        self.pos = new;

        // Energy (Eq. 10-11).
        let e_p = k
            .propulsion
            .slot_energy_j(flown[0], flown[1], self.sc.slot_s);
        let e_c = p_u * k.charge_s;

        // Arrivals, then service.
        let (mut lost, mut generated) = (0.0, 0.0);
        if self.sc.traffic == TrafficMode::Bernoulli {
            for (b, g) in self.backlog[..n].iter_mut().zip(&mut self.generated[..n]) {
                let a = traffic::arrival_bits(
                    &mut self.rng,
                    self.sc.p_request,
                    self.sc.request_mean_bits,
                    self.sc.request_std_bits,
                );
                generated += a;
                *g += a;
                let (nb, l) = traffic::enqueue(*b, a, self.sc.buffer_bits);
                *b = nb;
                lost += l;
            }
        }
        let p_u_dbm = w_to_dbm(p_u);
        let mut data = [0.0f32; N_MAX];
        let mut total = 0.0;
        for (i, sent) in data[..n].iter_mut().enumerate() {
            let [sx, sy] = self.sensors[i];
            let (dx, dy) = (sx - new[0], sy - new[1]);
            let d2 = dx * dx + dy * dy + k.z2;
            if d2 > k.d_max2 {
                continue;
            }
            *sent = self.serve(i, d2, p_u_dbm);
            total += *sent;
        }
        // `reward = "log-utility"`: U_t - U_{t-1} = sum_i ln(1 + D_i / (C_ref + C_i)),
        // with C_i what BLS i delivered before this slot (one log per BLS served).
        let mut utility_gain = 0.0;
        let log_utility = self.sc.reward == RewardMode::LogUtility;
        for (c, d) in self.delivered[..n].iter_mut().zip(&data[..n]) {
            if log_utility && *d > 0.0 {
                utility_gain += libm::log1pf(d / (self.sc.utility_ref_bits + *c));
            }
            *c += d;
        }
        if self.sc.traffic == TrafficMode::FullBuffer {
            self.backlog[..n].fill(self.sc.buffer_bits);
        }

        // Score (Eq. 12-13, 18), on both readings of fairness: the mode's
        // weighs the reward and `f1`, both are reported.
        let j_slot = jain(&data[..n]);
        let j_cum = jain(&self.delivered[..n]);
        let j = match self.sc.fairness {
            FairnessMode::PerSlot => j_slot,
            FairnessMode::Cumulative => j_cum,
        };
        let fair = total * j;
        let energy = e_p + e_c;
        // E_t > 0 always: P(v) >= P(v*) > 0 and t_d > 0 (validated).
        let ratio_before = if self.cum_energy > 0.0 {
            self.cum_fair / self.cum_energy
        } else {
            0.0
        };
        self.cum_fair += fair;
        self.cum_energy += energy;
        let penalty = if border_hit {
            self.sc.border_penalty
        } else {
            0.0
        };
        let ratio_now = self.cum_fair / self.cum_energy;
        let paid = match self.sc.reward {
            // Eq. 18: the running ratio.
            RewardMode::RunningRatio => ratio_now,
            RewardMode::SlotRatio => fair / energy,
            RewardMode::Increment => ratio_now - ratio_before,
            RewardMode::FairData => fair * k.inv_hover_slot_j,
            RewardMode::LogUtility => utility_gain,
        };
        let reward = self.sc.xi * paid - penalty;

        let m = &mut self.metrics;
        m.slots += 1;
        m.f1 = self.cum_fair;
        m.f2 = self.cum_energy;
        m.f1_over_f2 = self.cum_fair / self.cum_energy;
        m.f1_per_slot += total * j_slot;
        m.f1_cumulative += total * j_cum;
        m.total_data_bits += total;
        m.lost_bits += lost;
        m.generated_bits += generated;
        m.episode_return += reward;
        m.border_slots += border_hit as u32;
        m.final_jain = j_cum;
        m.backlog_left_bits = self.backlog[..n].iter().sum();
        let (least, unserved) = self.delivered[..n]
            .iter()
            .fold((f32::INFINITY, 0u32), |(lo, z), &c| {
                (lo.min(c), z + (c <= 0.0) as u32)
            });
        let delivered_sum: f32 = self.delivered[..n].iter().sum();
        // min C_i / mean C = N min C_i / sum C (0 when nothing came).
        m.worst_share = if delivered_sum > 0.0 {
            n as f32 * least / delivered_sum
        } else {
            0.0
        };
        m.unserved_bls = unserved;
        m.collected_fraction = if m.generated_bits > 0.0 {
            m.total_data_bits / m.generated_bits
        } else {
            0.0
        };

        self.last = SlotInfo {
            t: m.slots,
            position_m: new,
            p_u_w: p_u,
            energy_propulsion_j: e_p,
            energy_charging_j: e_c,
            data_bits: data,
            data_total_bits: total,
            jain: j,
            fair_data_bits: fair,
            lost_bits: lost,
            reward,
            border_hit,
        };
        StepOutcome {
            reward,
            done: m.slots >= self.sc.slots,
        }
    }

    /// Data BLS `i` at squared 3-D distance `d2 <= D_max^2` delivers in this
    /// slot under UAV power `p_u_dbm`, taken from its backlog (Eq. 1-8).
    #[inline]
    fn serve(&mut self, i: usize, d2: f32, p_u_dbm: f32) -> f32 {
        let (sc, k, rng) = (&self.sc, &self.k, &mut self.rng);
        let sent = link_bits(sc, k, d2, p_u_dbm, self.backlog[i], |p_los| {
            match sc.channel {
                ChannelMode::Expected => channel::expected_fade(p_los, sc.nlos_kappa),
                ChannelMode::Random => channel::random_fade(rng, p_los, sc.nlos_kappa),
            }
        });
        self.backlog[i] -= sent;
        sent
    }

    /// Sets [`EpisodeMetrics::data_bound_bits`] and
    /// [`EpisodeMetrics::bound_fraction`] from [`Env::data_bound_bits`] (on
    /// the expected channel; the random channel has no bound and keeps 0).
    /// Costs a few milliseconds: call it once, after the last slot.
    pub fn score_bound(&mut self) {
        if self.sc.channel != ChannelMode::Expected {
            return;
        }
        let bound = self.data_bound_bits();
        let m = &mut self.metrics;
        m.data_bound_bits = bound;
        m.bound_fraction = if bound > 0.0 {
            m.total_data_bits / bound
        } else {
            0.0
        };
    }

    /// [`crate::bound::collectable_bits`] for this episode so far: the data
    /// generated up to now, the scenario's reach and capacities. A bound on
    /// the expected channel only (see the module). O(N^2 (r / h)^2) with a
    /// grid step `h` of 2 m: about a million distances for N = 20.
    pub fn data_bound_bits(&self) -> f32 {
        let sc = &self.sc;
        let n = self.k.n;
        let full_buffer = [f32::INFINITY; N_MAX];
        let generated = match sc.traffic {
            TrafficMode::Bernoulli => self.generated(),
            TrafficMode::FullBuffer => &full_buffer[..n],
        };
        // per slot: the per-axis cap on the diagonal, or twice the copter's
        // speed limit (its velocity overshoots the limit only briefly)
        let reach = match sc.motion {
            MotionMode::Ideal => sc.max_step_m * core::f32::consts::SQRT_2,
            MotionMode::Copter => (sc.max_step_m * core::f32::consts::SQRT_2)
                .max(2.0 * sc.copter_speed_mps * sc.slot_s),
        };
        let range = libm::sqrtf((self.k.d_max2 - self.k.z2).max(0.0));
        // c(d) at TABLE points over [0, r]; c falls with d, so the value at
        // the start of each interval bounds the interval from above.
        const TABLE: usize = 64;
        let dd = range / (TABLE - 1) as f32;
        let mut c = [0.0f32; TABLE];
        for (j, v) in c.iter_mut().enumerate() {
            *v = self
                .capacity_bits(j as f32 * dd, sc.p_u_max_w)
                .min(sc.buffer_bits);
        }
        let c_up = |d: f32| -> f32 {
            if d > range {
                0.0
            } else if dd > 0.0 {
                c[((d / dd) as usize).min(TABLE - 1)]
            } else {
                c[0]
            }
        };
        const H: f32 = 2.0;
        let margin = H * core::f32::consts::FRAC_1_SQRT_2;
        let cells = libm::ceilf((range + margin) / H) as i32;
        let mut joint = [0.0f32; N_MAX];
        for i in 0..n {
            let [x, y] = self.sensors[i];
            let mut best = c[0];
            for gx in -cells..=cells {
                for gy in -cells..=cells {
                    let (ox, oy) = (gx as f32 * H, gy as f32 * H);
                    if libm::sqrtf(ox * ox + oy * oy) - margin > range {
                        continue;
                    }
                    let (px, py) = (x + ox, y + oy);
                    let phi: f32 = self.sensors[..n]
                        .iter()
                        .map(|s| {
                            let d =
                                libm::sqrtf((s[0] - px) * (s[0] - px) + (s[1] - py) * (s[1] - py));
                            c_up((d - margin).max(0.0))
                        })
                        .sum();
                    best = best.max(phi);
                }
            }
            joint[i] = best;
        }
        crate::bound::collectable_bits(&crate::bound::BoundInputs {
            sensors: self.sensors(),
            generated_bits: generated,
            start_m: sc.uav_start_m,
            capacity_bits: c[0],
            slot_cap_bits: &joint[..n],
            range_m: range,
            reach_m: reach,
            slots: sc.slots,
        })
    }

    /// The most a BLS can deliver in one slot with the UAV at horizontal
    /// distance `horizontal_m` and power `p_u_w`, its buffer never the limit,
    /// on the expected channel (Eq. 1-8 with the fade of Eq. 6), bit. 0
    /// beyond `D_max` or below `R_th`. Directly above the BLS
    /// (`horizontal_m = 0`) at `P_max^U` it is the largest value any
    /// position and power reach (path loss, LoS probability and harvest all
    /// improve as the UAV comes closer and charges harder): the per-slot
    /// capacity of a BLS.
    pub fn capacity_bits(&self, horizontal_m: f32, p_u_w: f32) -> f32 {
        let d2 = horizontal_m * horizontal_m + self.k.z2;
        if d2 > self.k.d_max2 || p_u_w.is_nan() || p_u_w <= 0.0 {
            return 0.0;
        }
        let sc = &self.sc;
        link_bits(sc, &self.k, d2, w_to_dbm(p_u_w), f32::INFINITY, |p_los| {
            channel::expected_fade(p_los, sc.nlos_kappa)
        })
    }

    /// Writes the observation (`docs/model.md` "MDP") into `out` and returns its
    /// length, [`Scenario::observation_len`].
    pub fn observe(&self, out: &mut [f32]) -> Result<usize, EnvError> {
        let n = self.k.n;
        let need = self.sc.observation_len();
        if out.len() < need {
            return Err(EnvError::ObservationBuffer {
                need,
                got: out.len(),
            });
        }
        out[0] = self.pos[0] * self.k.inv_w;
        out[1] = self.pos[1] * self.k.inv_h;
        match self.sc.observation {
            ObservationMode::Ego => {
                self.observe_ego(&mut out[..need], 3);
                return Ok(need);
            }
            ObservationMode::Operator => {
                self.observe_operator(&mut out[..need]);
                return Ok(need);
            }
            ObservationMode::Paper | ObservationMode::Extended => {}
        }
        for (i, s) in self.sensors[..n].iter().enumerate() {
            out[2 + 2 * i] = s[0] * self.k.inv_w;
            out[3 + 2 * i] = s[1] * self.k.inv_h;
        }
        if self.sc.observation == ObservationMode::Extended {
            let base = 2 + 2 * n;
            for i in 0..n {
                out[base + i] = self.backlog[i] * self.k.inv_q_max;
            }
            out[base + n] = (self.sc.slots - self.metrics.slots) as f32 * self.k.inv_slots;
        }
        Ok(need)
    }

    /// BLS indices nearest the UAV first (2-D distance, ties by index).
    /// O(N^2) insertion sort on the stack, no allocation.
    fn nearest_first(&self) -> [u8; N_MAX] {
        let n = self.k.n;
        let [x, y] = self.pos;
        let mut d2 = [0.0f32; N_MAX];
        let mut order = [0u8; N_MAX];
        for i in 0..n {
            let [sx, sy] = self.sensors[i];
            d2[i] = (sx - x) * (sx - x) + (sy - y) * (sy - y);
            // insertion: shift farther BLSs right; equal distances keep index order
            let mut j = i;
            while j > 0 && d2[usize::from(order[j - 1])] > d2[i] {
                order[j] = order[j - 1];
                j -= 1;
            }
            order[j] = i as u8;
        }
        order
    }

    /// The `ego` observation after the UAV's position (`out[0..2]`, already
    /// written): time left, then BLSs nearest first, `stride` values each
    /// at the end of `out` (3 for `ego`; `operator` adds a fourth after
    /// them). Returns the order written.
    fn observe_ego(&self, out: &mut [f32], stride: usize) -> [u8; N_MAX] {
        let [x, y] = self.pos;
        out[2] = (self.sc.slots - self.metrics.slots) as f32 * self.k.inv_slots;
        let base = out.len() - stride * self.k.n;
        let order = self.nearest_first();
        for (k, &i) in order[..self.k.n].iter().enumerate() {
            let i = usize::from(i);
            let [sx, sy] = self.sensors[i];
            let o = base + stride * k;
            out[o] = (sx - x) * self.k.inv_w;
            out[o + 1] = (sy - y) * self.k.inv_h;
            out[o + 2] = self.backlog[i] * self.k.inv_q_max;
        }
        order
    }

    /// The `operator` observation (`docs/model.md` "MDP", options): `ego`'s,
    /// with the vehicle's state after the time left and each BLS's
    /// delivered share after its backlog.
    fn observe_operator(&self, out: &mut [f32]) {
        let n = self.k.n;
        let order = self.observe_ego(out, 4);
        // The target's offset from the vehicle and the vehicle's velocity:
        // what a position controller's lag hides from `ego`. Nothing lags
        // under ideal motion.
        let (offset, vel) = match self.sc.motion {
            MotionMode::Copter => (
                [
                    (self.goal[0] - self.pos[0]) * self.k.inv_w,
                    (self.goal[1] - self.pos[1]) * self.k.inv_h,
                ],
                [
                    self.vehicle.vel[0] * self.k.inv_v,
                    self.vehicle.vel[1] * self.k.inv_v,
                ],
            ),
            MotionMode::Ideal => ([0.0; 2], [0.0; 2]),
        };
        out[3..7].copy_from_slice(&[offset[0], offset[1], vel[0], vel[1]]);
        // Delivered share C_i / (C_i + mean C): 0 for a BLS that sent
        // nothing, 1/2 at the mean, towards 1 for the best served; 1/2 for
        // all while nothing was delivered (all alike).
        let mean = self.delivered[..n].iter().sum::<f32>() / n as f32;
        for (k, &i) in order[..n].iter().enumerate() {
            let c = self.delivered[usize::from(i)];
            out[7 + 4 * k + 3] = if mean > 0.0 { c / (c + mean) } else { 0.5 };
        }
    }

    /// The scenario this environment runs.
    pub fn scenario(&self) -> &Scenario {
        &self.sc
    }

    /// BLS positions `(x, y)`, m.
    pub fn sensors(&self) -> &[[f32; 2]] {
        &self.sensors[..self.k.n]
    }

    /// Current backlog of each BLS, bit.
    pub fn backlog(&self) -> &[f32] {
        &self.backlog[..self.k.n]
    }

    /// What each BLS has delivered this episode, bit.
    pub fn delivered(&self) -> &[f32] {
        &self.delivered[..self.k.n]
    }

    /// What each BLS's requests have generated this episode, bit (all 0 in
    /// `full-buffer`): delivered + lost + still buffered.
    pub fn generated(&self) -> &[f32] {
        &self.generated[..self.k.n]
    }

    /// UAV position `(x, y)`, m.
    pub fn position(&self) -> [f32; 2] {
        self.pos
    }

    /// Where the actions steer, `(x, y)`, m: the UAV's position under
    /// `motion = "ideal"`, the controller's target `g_t` under `"copter"`
    /// (the next action moves it by `(a_x, a_y)`).
    pub fn steered_position(&self) -> [f32; 2] {
        match self.sc.motion {
            MotionMode::Ideal => self.pos,
            MotionMode::Copter => self.goal,
        }
    }

    /// The episode's metrics so far.
    pub fn metrics(&self) -> &EpisodeMetrics {
        &self.metrics
    }

    /// What happened in the last slot.
    pub fn last_slot(&self) -> &SlotInfo {
        &self.last
    }

    /// True once the episode ran its `T` slots.
    pub fn is_done(&self) -> bool {
        self.metrics.slots >= self.sc.slots
    }

    /// The propulsion model in force.
    pub fn propulsion(&self) -> &Propulsion {
        &self.k.propulsion
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metric_names_are_their_serde_names() {
        let m = EpisodeMetrics {
            f1: 1.0,
            f1_per_slot: 12.0,
            f1_cumulative: 13.0,
            worst_share: 14.0,
            unserved_bls: 15,
            collected_fraction: 16.0,
            data_bound_bits: 17.0,
            bound_fraction: 18.0,
            f2: 2.0,
            f1_over_f2: 3.0,
            total_data_bits: 4.0,
            final_jain: 5.0,
            generated_bits: 6.0,
            lost_bits: 7.0,
            backlog_left_bits: 8.0,
            episode_return: 9.0,
            border_slots: 10,
            slots: 11,
        };
        let all = Metric::EVALUATED;
        let json = serde_json::to_value(m).unwrap();
        for metric in all {
            let name = serde_json::to_value(metric).unwrap();
            assert_eq!(name, metric.name());
            assert_eq!(json[metric.name()].as_f64().unwrap() as f32, m.get(metric));
        }
        for g in Metric::FIRMWARE_GOLDEN {
            assert!(Metric::EVALUATED.contains(&g));
        }
    }
    use proptest::prelude::*;

    /// 20 BLSs, BLS 0 right below the UAV's start and the others far away
    /// (> D_max), full buffers, expected channel.
    fn hover_scenario() -> Scenario {
        let mut s = Scenario {
            traffic: TrafficMode::FullBuffer,
            uav_start_m: [200.0, 200.0],
            ..Scenario::default()
        };
        s.sensors.push([200.0, 200.0]).unwrap();
        for i in 1..20 {
            let x = 20.0 * i as f32;
            s.sensors.push([x, 390.0]).unwrap();
        }
        s
    }

    #[test]
    fn full_buffer_slot_above_one_bls_by_hand() {
        // docs/model.md by hand, d = z_U = 50 m, P_U = 10 W (u_3 = 1), N = 20:
        // beta_0 = (0.32787 / 4 pi)^2 = 6.8074e-4; d^2.6 = 26 141
        // P_R = 10 * 6.8074e-4 / 26 141 = 2.6041e-7 W = -35.843 dBm
        // eta(-35.843) = 0.6 - 0.224021 - 0.240887 = 0.135088
        // P_H = p_i = 3.51783e-8 W (tau = 0.5)
        // theta = 90 deg, P_LoS = 1  =>  |h|^2 = 2.60411e-8
        // SNR = 3.51783e-8 * 2.60411e-8 / 1e-14 = 0.0916081
        // R = 50 kHz * log2(1.0916081) = 6322.75 bit/s;  D = 0.5 R = 3161.37 bit
        let mut env = Env::new(hover_scenario()).unwrap();
        let out = env.step([0.0, 0.0, 1.0]).unwrap();
        let slot = env.last_slot();
        assert!(
            (slot.data_bits[0] - 3161.37).abs() < 0.5,
            "{}",
            slot.data_bits[0]
        );
        assert!(slot.data_bits[1..20].iter().all(|&d| d == 0.0));
        assert!((slot.jain - 0.05).abs() < 1e-6);
        // E = P(0) * 1 s + 10 W * 0.5 s = 168.49 + 5 = 173.49 J
        assert!((slot.energy_propulsion_j - 168.49).abs() < 0.005);
        assert_eq!(slot.energy_charging_j, 5.0);
        // r = (3161.37 / 20) / 173.49 = 0.91111
        assert!((out.reward - 0.91111).abs() < 2e-4, "{}", out.reward);
        assert_eq!(slot.position_m, [200.0, 200.0]);
        assert!(!slot.border_hit);
    }

    #[test]
    fn slot_ratio_and_increment_rewards_by_hand() {
        // Slot 1 as above: fair = 3161.37 / 20 = 158.07 bit, E = 173.49 J.
        // Slot 2 moves 10 m east (BLS 0 at 10 m offset, still served):
        // every mode pays from the same slot score.
        let run = |mode: RewardMode| {
            let mut s = hover_scenario();
            s.reward = mode;
            let mut env = Env::new(s).unwrap();
            let r1 = env.step([0.0, 0.0, 1.0]).unwrap().reward;
            let r2 = env.step([0.5, 0.0, 1.0]).unwrap().reward;
            (r1, r2, *env.last_slot(), *env.metrics())
        };
        let (p1, p2, slot, m) = run(RewardMode::RunningRatio);
        let (s1, s2, slot_s, m_s) = run(RewardMode::SlotRatio);
        let (i1, i2, _, m_i) = run(RewardMode::Increment);
        let (d1, d2, _, m_d) = run(RewardMode::FairData);
        assert_eq!(m.f1, m_d.f1);
        // the metrics do not depend on the reward mode
        assert_eq!(m.f1, m_s.f1);
        assert_eq!(m.f2, m_i.f2);
        assert_eq!(
            slot,
            SlotInfo {
                reward: slot.reward,
                ..slot_s
            }
        );
        // slot 1: every mode pays 0.91111 (nothing came before)
        for r in [p1, s1, i1] {
            assert!((r - 0.91111).abs() < 2e-4, "{r}");
        }
        // slot 2: P(10) = 126.03 W, E = 131.03 J
        let e2 = slot.energy_propulsion_j + slot.energy_charging_j;
        assert!((e2 - 131.03).abs() < 0.01, "{e2}");
        let f2 = slot.fair_data_bits;
        assert!((s2 - f2 / e2).abs() < 1e-6);
        assert!((p2 - m.f1 / m.f2).abs() < 1e-6);
        // increment: the running ratio's change, so r1 + r2 = f1 / f2
        assert!(
            (i1 + i2 - m.f1 / m.f2).abs() < 1e-6,
            "{} {}",
            i1 + i2,
            m.f1 / m.f2
        );
        // fair data over the hover slot's P(0) t_d = 168.49 J: slot 1 pays
        // 158.07 / 168.49 = 0.93816, and r1 + r2 = f1 / 168.49
        assert!((d1 - 0.93816).abs() < 2e-4, "{d1}");
        assert!((d2 - f2 / 168.49).abs() < 1e-4, "{d2}");
        assert!((d1 + d2 - m.f1 / 168.49).abs() < 2e-4);
    }

    #[test]
    fn copter_motion_follows_its_target_within_the_controllers_limits() {
        let sc = Scenario {
            motion: MotionMode::Copter,
            ..Scenario::default()
        };
        let mut env = Env::new(sc).unwrap();
        // 8 m east per slot (under the 10 m/s limit): the feed-forward
        // reference is tracked to centimetres once the copter is up to speed
        for _ in 0..20 {
            env.step([0.4, 0.0, 1.0]).unwrap();
        }
        let goal = env.steered_position();
        assert!((goal[0] - 260.0).abs() < 1e-3 && goal[1] == 100.0);
        let lag = goal[0] - env.position()[0];
        assert!(lag.abs() < 0.5, "lag {lag}");
        // the propulsion energy is priced at the speed flown: 8 m/s
        let e = env.last_slot().energy_propulsion_j;
        let want = env.propulsion().power_w(8.0);
        assert!((e - want).abs() < 0.5, "{e} vs {want}");
        // 20 m per slot is twice the speed limit: the target runs ahead,
        // the vehicle flies at most 10 m per slot
        let before = env.position()[0];
        for _ in 0..5 {
            let x0 = env.position()[0];
            env.step([1.0, 0.0, 1.0]).unwrap();
            assert!(env.position()[0] - x0 <= 10.0 + 1e-3);
        }
        assert!(env.steered_position()[0] - env.position()[0] > 40.0);
        assert!(env.position()[0] - before > 30.0);
        // the target is clipped at the border and pays r_P; the vehicle
        // never leaves the area
        let mut pushed = 0;
        while !env.is_done() {
            let out = env.step([1.0, 0.0, 1.0]).unwrap();
            pushed += (out.reward < 0.0) as u32;
            assert!(env.position()[0] <= 400.0);
        }
        assert_eq!(env.steered_position()[0], 400.0);
        assert!(pushed > 100 && env.metrics().border_slots == pushed);
        assert!((env.position()[0] - 400.0).abs() < 0.01, "it arrived");
    }

    #[test]
    fn a_copter_overshooting_the_border_is_scored_on_it_and_keeps_its_overshoot() {
        // Cruising west at 8 m/s onto the western border, the target held on
        // it: the controller, flown open loop beside the Env, carries the
        // vehicle past x = 0 before it turns back. The Env scores every slot
        // at that vehicle clipped to the area, and the vehicle itself keeps
        // its overshoot (the model before issue 23 put it back on the border
        // each slot, and a flown vehicle came out 9 m behind it).
        let sc = Scenario {
            motion: MotionMode::Copter,
            uav_start_m: [60.0, 100.0],
            ..Scenario::default()
        };
        let mut env = Env::new(sc.clone()).unwrap();
        let lim = sc.copter_limits();
        let mut copter = CopterState::at_rest([60.0, 100.0]);
        let mut goal = [60.0f32, 100.0];
        let steps = libm::roundf(sc.slot_s * COPTER_HZ) as u32;
        let dt = sc.slot_s / steps as f32;
        let mut outside = 0;
        let actions = [[-0.4f32, 0.0, 1.0]; 12]
            .into_iter()
            .chain([[0.2, 0.0, 1.0]; 12]);
        for a in actions {
            env.step(a).unwrap();
            let (ax, ay, _) = controls(&sc, a);
            let from = goal;
            goal = [(goal[0] + ax).clamp(0.0, 400.0), goal[1] + ay];
            let v = [
                (goal[0] - from[0]) / sc.slot_s,
                (goal[1] - from[1]) / sc.slot_s,
            ];
            for i in 1..=steps {
                let f = i as f32 / steps as f32;
                let r = [
                    from[0] + f * (goal[0] - from[0]),
                    from[1] + f * (goal[1] - from[1]),
                ];
                copter.step(&lim, r, v, dt);
            }
            outside += (copter.pos[0] < 0.0) as u32;
            let want = [copter.pos[0].clamp(0.0, 400.0), copter.pos[1]];
            let got = env.position();
            assert!(
                (got[0] - want[0]).abs() < 1e-3 && (got[1] - want[1]).abs() < 1e-3,
                "{got:?} vs {want:?}"
            );
        }
        assert!(
            outside >= 2,
            "the controller overshoots for {outside} slot ends"
        );
        assert!(env.metrics().border_slots > 0);
    }

    /// Four BLSs around a UAV at (100, 100), full buffers, 4 slots: BLSs 1,
    /// 2, 3 are 40 m away, BLS 0 200 m.
    fn four_bls(observation: ObservationMode) -> Scenario {
        let mut s = Scenario {
            observation,
            traffic: TrafficMode::FullBuffer,
            uav_start_m: [100.0, 100.0],
            slots: 4,
            ..Scenario::default()
        };
        for p in [[300.0, 100.0], [100.0, 140.0], [60.0, 100.0], [100.0, 60.0]] {
            s.sensors.push(p).unwrap();
        }
        s.n_sensors = 4;
        s
    }

    #[test]
    fn operator_observation_by_hand() {
        let mut s = four_bls(ObservationMode::Operator);
        let mut env = Env::new(s.clone()).unwrap();
        let mut o = [9.0f32; 24];
        // 7 + 4 N values: UAV (0.25, 0.25), 4 of 4 slots left, no lag, no
        // velocity
        assert_eq!(env.observe(&mut o).unwrap(), 23);
        assert_eq!(&o[..7], &[0.25, 0.25, 1.0, 0.0, 0.0, 0.0, 0.0]);
        // nearest first as in `ego` (BLSs 1, 2, 3, 0); nothing delivered
        // yet: every share 1/2
        let want = [
            [0.0, 0.1, 1.0, 0.5],
            [-0.1, 0.0, 1.0, 0.5],
            [0.0, -0.1, 1.0, 0.5],
            [0.5, 0.0, 1.0, 0.5],
        ];
        for (k, w) in want.iter().enumerate() {
            let got = &o[7 + 4 * k..11 + 4 * k];
            // 40 m * (1 / 400 m) is 0.1 to f32 rounding
            assert!(
                got.iter().zip(w).all(|(g, w)| (g - w).abs() < 1e-6),
                "rank {k}: {got:?}"
            );
        }
        assert_eq!(o[23], 9.0, "nothing written past the observation");
        // C = (0, 100, 300, 0) bit: mean 100, C_i / (C_i + 100) =
        // (0, 1/2, 3/4, 0), written by rank (BLSs 1, 2, 3, 0)
        env.delivered[..4].copy_from_slice(&[0.0, 100.0, 300.0, 0.0]);
        env.observe(&mut o).unwrap();
        let shares: [f32; 4] = core::array::from_fn(|k| o[10 + 4 * k]);
        assert_eq!(shares, [0.5, 0.75, 0.0, 0.0]);

        // Copter: a full step east moves the target 20 m; the vehicle lags
        // behind it, moving east
        s.motion = MotionMode::Copter;
        let mut env = Env::new(s).unwrap();
        env.step([1.0, 0.0, 1.0]).unwrap();
        env.observe(&mut o).unwrap();
        let [x, y] = env.position();
        assert_eq!(env.goal, [120.0, 100.0]);
        // the reciprocals are hoisted as the env hoists them
        let (inv_w, inv_v) = (1.0f32 / 400.0, 1.0f32 / 20.0);
        assert_eq!((o[0], o[1]), (x * inv_w, y * inv_w));
        assert!(x > 100.0 && x < 120.0, "the vehicle lags: x = {x}");
        assert_eq!((o[3], o[4]), ((120.0 - x) * inv_w, (100.0 - y) * inv_w));
        // v t_d / a_max with t_d = 1 s, a_max = 20 m
        let v = env.vehicle.vel;
        assert!(v[0] > 0.0);
        assert_eq!((o[5], o[6]), (v[0] * inv_v, v[1] * inv_v));
        // a measured slot (the bridge's) leaves no model state behind ...
        env.step_at([130.0, 100.0], 10.0).unwrap();
        env.observe(&mut o).unwrap();
        assert_eq!(&o[3..7], &[0.0; 4]);
        // ... until the measured vehicle's state is recorded: sent to
        // (150, 90), flying (4, -2) m/s
        env.set_vehicle([150.0, 90.0], [4.0, -2.0]).unwrap();
        env.observe(&mut o).unwrap();
        assert_eq!(
            &o[3..7],
            &[20.0 * inv_w, -10.0 * inv_w, 4.0 * inv_v, -2.0 * inv_v]
        );
        assert_eq!(
            env.set_vehicle([150.0, 90.0], [4.0, f32::NAN]),
            Err(EnvError::NonFiniteVehicle(3))
        );
        env.observe(&mut o).unwrap();
        assert_eq!(o[6], -2.0 * inv_v, "nothing changed");
    }

    #[test]
    fn ego_observation_sorts_by_distance() {
        let s = four_bls(ObservationMode::Ego);
        let mut env = Env::new(s).unwrap();
        let mut o = [9.0f32; 16];
        assert_eq!(env.observe(&mut o).unwrap(), 15);
        // UAV (0.25, 0.25); 4 slots left of 4
        assert_eq!(&o[..3], &[0.25, 0.25, 1.0]);
        // BLSs 1, 2, 3 are 40 m away (ties keep index order), BLS 0 200 m
        let want = [
            [0.0, 0.1, 1.0],
            [-0.1, 0.0, 1.0],
            [0.0, -0.1, 1.0],
            [0.5, 0.0, 1.0],
        ];
        for (k, w) in want.iter().enumerate() {
            for c in 0..3 {
                assert!(
                    (o[3 + 3 * k + c] - w[c]).abs() < 1e-6,
                    "rank {k}: {:?}",
                    &o[3 + 3 * k..6 + 3 * k]
                );
            }
        }
        assert_eq!(o[15], 9.0, "nothing written past the observation");
        // 20 m east, at (120, 100): BLSs 1 and 3 tie at 44.7 m, then BLS 2
        // (60 m), then BLS 0 (180 m)
        env.step([1.0, 0.0, 1.0]).unwrap();
        env.observe(&mut o).unwrap();
        assert_eq!(o[2], 0.75);
        let want = [-0.05, 0.1, -0.05, -0.1, -0.15, 0.0, 0.45, 0.0];
        for (k, w) in want.chunks(2).enumerate() {
            assert!((o[3 + 3 * k] - w[0]).abs() < 1e-6, "rank {k} x");
            assert!((o[4 + 3 * k] - w[1]).abs() < 1e-6, "rank {k} y");
        }
    }

    #[test]
    fn power_mapping_and_min_power() {
        let mut env = Env::new(hover_scenario()).unwrap();
        env.step([0.0, 0.0, -1.0]).unwrap();
        assert_eq!(env.last_slot().p_u_w, 1.0);
        assert_eq!(env.last_slot().energy_charging_j, 0.5);
        // 1 W: P_R = -45.84 dBm < P_min: nothing harvested, nothing sent
        assert_eq!(env.last_slot().data_total_bits, 0.0);
        env.step([0.0, 0.0, 0.0]).unwrap();
        assert_eq!(env.last_slot().p_u_w, 5.5);
    }

    #[test]
    fn cumulative_fairness_weighs_by_history() {
        let mut s = hover_scenario();
        s.fairness = FairnessMode::Cumulative;
        let mut env = Env::new(s).unwrap();
        env.step([0.0, 0.0, 1.0]).unwrap();
        // only BLS 0 ever delivered: J(C) = 1/20, as per slot here
        assert!((env.last_slot().jain - 0.05).abs() < 1e-6);
        assert!((env.metrics().final_jain - 0.05).abs() < 1e-6);
    }

    /// Two BLSs 60 m apart (out of each other's range at 50 m altitude and
    /// D_max = 72 m), full buffers, 60 m steps: one slot above each.
    fn two_bls_scenario(fairness: FairnessMode) -> Scenario {
        let mut s = Scenario {
            traffic: TrafficMode::FullBuffer,
            uav_start_m: [200.0, 200.0],
            n_sensors: 2,
            max_step_m: 60.0,
            fairness,
            ..Scenario::default()
        };
        s.sensors.push([200.0, 200.0]).unwrap();
        s.sensors.push([260.0, 200.0]).unwrap();
        s
    }

    #[test]
    fn operator_measures_by_hand() {
        // N = 2: B / N = 500 kHz, R = 500 kHz log2(1.0916081) = 63 228 bit/s
        // right below, 0.5 s of uplink = 31 614 bit > Q_max: each visit
        // empties the full 20 000-bit buffer.
        for mode in [FairnessMode::PerSlot, FairnessMode::Cumulative] {
            let mut env = Env::new(two_bls_scenario(mode)).unwrap();
            assert_eq!(env.metrics().unserved_bls, 2);
            env.step([0.0, 0.0, 1.0]).unwrap();
            // D = (20 000, 0): J(D) = J(C) = 1/2
            let m = *env.metrics();
            assert_eq!(env.last_slot().data_bits[..2], [20_000.0, 0.0]);
            assert_eq!((m.f1_per_slot, m.f1_cumulative), (10_000.0, 10_000.0));
            assert_eq!((m.worst_share, m.unserved_bls), (0.0, 1));
            env.step([1.0, 0.0, 1.0]).unwrap();
            // D = (0, 20 000): J(D) = 1/2, but C = (20 000, 20 000): J(C) = 1
            let m = *env.metrics();
            assert_eq!(env.last_slot().data_bits[..2], [0.0, 20_000.0]);
            assert_eq!(m.f1_per_slot, 10_000.0 + 10_000.0);
            assert_eq!(m.f1_cumulative, 10_000.0 + 20_000.0);
            assert_eq!((m.worst_share, m.unserved_bls), (1.0, 0));
            assert_eq!(m.final_jain, 1.0);
            // the mode's f1 is one of the two readings, bit for bit
            let f1 = match mode {
                FairnessMode::PerSlot => m.f1_per_slot,
                FairnessMode::Cumulative => m.f1_cumulative,
            };
            assert_eq!(m.f1, f1);
            // full buffers generate nothing: no fraction to report
            assert_eq!((m.generated_bits, m.collected_fraction), (0.0, 0.0));
        }
    }

    #[test]
    fn worst_share_and_collected_fraction_with_traffic() {
        let mut s = two_bls_scenario(FairnessMode::PerSlot);
        s.traffic = TrafficMode::Bernoulli;
        let mut env = Env::new(s).unwrap();
        env.reset(3);
        for t in 0..env.scenario().slots {
            // alternate between the two BLSs
            let u = if t % 2 == 0 { 1.0 } else { -1.0 };
            env.step([u, 0.0, 1.0]).unwrap();
        }
        let m = *env.metrics();
        let c = env.delivered();
        assert!(c[0] > 0.0 && c[1] > 0.0);
        let want = c[0].min(c[1]) / (0.5 * (c[0] + c[1]));
        assert!(
            (m.worst_share - want).abs() < 1e-6,
            "{} {want}",
            m.worst_share
        );
        assert!(m.generated_bits > 0.0);
        assert_eq!(m.collected_fraction, m.total_data_bits / m.generated_bits);
        // generated = collected + lost + left, to f32 rounding
        let balance = m.total_data_bits + m.lost_bits + m.backlog_left_bits;
        assert!((balance - m.generated_bits).abs() < 1e-4 * m.generated_bits);
    }

    #[test]
    fn border_is_clipped_and_penalised() {
        let mut env = Env::new(Scenario::default()).unwrap();
        for t in 1..=7 {
            let out = env.step([-1.0, -0.5, 0.0]).unwrap();
            let slot = *env.last_slot();
            // x: 100 - 20 t reaches 0 at t = 5
            let x = (100.0 - 20.0 * t as f32).max(0.0);
            assert_eq!(slot.position_m[0], x);
            assert_eq!(slot.border_hit, t > 5);
            if t > 5 {
                // y still moves 10 m, x not at all: v = 10 m/s
                assert!((slot.energy_propulsion_j - 126.03).abs() < 0.005);
                assert!(out.reward < 0.0);
            }
        }
        assert_eq!(env.metrics().border_slots, 2);
    }

    #[test]
    fn refuses_bad_actions_and_overrun() {
        let mut env = Env::new(Scenario {
            slots: 2,
            ..Scenario::default()
        })
        .unwrap();
        assert_eq!(
            env.step([f32::NAN, 0.0, 0.0]),
            Err(EnvError::NonFiniteAction(0))
        );
        assert_eq!(
            env.step([0.0, 0.0, f32::INFINITY]),
            Err(EnvError::NonFiniteAction(2))
        );
        assert_eq!(env.metrics().slots, 0);
        // out-of-range is clamped: 5.0 flies like 1.0
        env.step([5.0, 0.0, 0.0]).unwrap();
        assert_eq!(env.position(), [120.0, 100.0]);
        assert!(env.step([0.0; 3]).unwrap().done);
        assert_eq!(env.step([0.0; 3]), Err(EnvError::EpisodeOver));
        env.reset(1);
        assert!(env.step([0.0; 3]).is_ok());
    }

    #[test]
    fn flown_positions_score_like_the_model() {
        // Replaying the positions and powers `step` produced through
        // `step_at` gives the same episode, bit for bit, random channel
        // included (the draws happen in the same order).
        let s = Scenario {
            channel: ChannelMode::Random,
            ..Scenario::default()
        };
        let actions = [
            [0.7, -0.2, 0.3],
            [-1.0, 0.4, -1.0],
            [0.0, 1.0, 1.0],
            [2.0, 0.0, 0.5],
        ];
        let (slots, metrics) = run(&s, 11, &actions);
        let mut env = Env::new(s).unwrap();
        env.reset(11);
        for (i, info) in slots.iter().enumerate() {
            env.step_at(info.position_m, info.p_u_w).unwrap();
            assert_eq!(env.last_slot().data_bits, info.data_bits, "slot {i}");
            assert_eq!(
                env.last_slot().energy_propulsion_j,
                info.energy_propulsion_j
            );
        }
        let m = env.metrics();
        assert_eq!(
            (m.f1, m.f2, m.lost_bits),
            (metrics.f1, metrics.f2, metrics.lost_bits)
        );
        // The border penalty of clipped moves is not replayed: the flown
        // positions are inside the area, so only the reward differs.
        assert!(metrics.border_slots > 0);
        assert_eq!(m.border_slots, 0);
    }

    #[test]
    fn step_at_clips_and_refuses() {
        let mut env = Env::new(Scenario::default()).unwrap();
        assert_eq!(
            env.step_at([f32::NAN, 0.0], 1.0),
            Err(EnvError::NonFiniteAction(0))
        );
        assert_eq!(
            env.step_at([0.0, 0.0], f32::INFINITY),
            Err(EnvError::NonFiniteAction(2))
        );
        assert_eq!(env.metrics().slots, 0);
        // 30 m east of the start in one slot, power above P_max: 10 W used.
        env.step_at([130.0, 100.0], 50.0).unwrap();
        assert_eq!(env.last_slot().p_u_w, 10.0);
        let p = env.propulsion().power_w(30.0);
        assert!((env.last_slot().energy_propulsion_j - p).abs() < 1e-3 * p);
        // Outside the area: clipped onto the border and penalised.
        env.step_at([-5.0, 100.0], 1.0).unwrap();
        assert_eq!(env.position(), [0.0, 100.0]);
        assert!(env.last_slot().border_hit);
    }

    #[test]
    fn observation_layouts() {
        let mut s = hover_scenario();
        let env = Env::new(s.clone()).unwrap();
        let mut obs = [0.0f32; crate::OBS_MAX];
        assert_eq!(env.observe(&mut obs), Ok(42));
        assert_eq!(&obs[..4], &[0.5, 0.5, 0.5, 0.5]);
        assert!((obs[4] - 0.05).abs() < 1e-7 && (obs[5] - 0.975).abs() < 1e-7);
        assert_eq!(
            env.observe(&mut obs[..10]),
            Err(EnvError::ObservationBuffer { need: 42, got: 10 })
        );
        s.observation = ObservationMode::Extended;
        s.traffic = TrafficMode::Bernoulli;
        s.slots = 4;
        let mut env = Env::new(s).unwrap();
        assert_eq!(env.observe(&mut obs), Ok(63));
        assert_eq!(obs[62], 1.0);
        env.step([0.0, 0.0, 1.0]).unwrap();
        env.observe(&mut obs).unwrap();
        assert_eq!(obs[62], 0.75);
        for i in 0..20 {
            assert!((obs[42 + i] - env.backlog()[i] / 20_000.0).abs() < 1e-6);
        }
    }

    #[test]
    fn placement_is_seeded_and_redrawable() {
        let a = Env::new(Scenario::default()).unwrap();
        let b = Env::new(Scenario::default()).unwrap();
        assert_eq!(a.sensors(), b.sensors());
        let other = Env::new(Scenario {
            placement_seed: 1,
            ..Scenario::default()
        })
        .unwrap();
        assert_ne!(a.sensors(), other.sensors());
        let mut r = Env::new(Scenario {
            redraw_sensors: true,
            ..Scenario::default()
        })
        .unwrap();
        r.reset(5);
        let first = r.sensors().to_vec();
        r.reset(6);
        assert_ne!(first, r.sensors());
        r.reset(5);
        assert_eq!(first, r.sensors());
    }

    /// Runs an episode with actions from `seed`, returning every slot.
    fn run(s: &Scenario, seed: u64, actions: &[[f32; 3]]) -> (Vec<SlotInfo>, EpisodeMetrics) {
        let mut env = Env::new(s.clone()).unwrap();
        env.reset(seed);
        let mut slots = Vec::new();
        for a in actions.iter().cycle() {
            let out = env.step(*a).unwrap();
            slots.push(*env.last_slot());
            if out.done {
                break;
            }
        }
        (slots, *env.metrics())
    }

    fn scenario_strategy() -> impl Strategy<Value = Scenario> {
        (
            prop_oneof![Just(TrafficMode::Bernoulli), Just(TrafficMode::FullBuffer)],
            prop_oneof![Just(ChannelMode::Expected), Just(ChannelMode::Random)],
            prop_oneof![Just(FairnessMode::PerSlot), Just(FairnessMode::Cumulative)],
            1usize..=64,
            0u64..1000,
        )
            .prop_map(|(traffic, channel, fairness, n, placement_seed)| Scenario {
                traffic,
                channel,
                fairness,
                n_sensors: n,
                placement_seed,
                slots: 60,
                // dense traffic so buffers overflow now and then
                p_request: 0.5,
                request_mean_bits: 4000.0,
                ..Scenario::default()
            })
    }

    #[test]
    fn log_utility_reward_by_hand() {
        // Slot 1 as above: BLS 0 alone delivers D = 3161.37 bit, C_ref = 1000:
        // r_1 = ln(1 + 3161.37 / 1000) = ln 4.16137 = 1.42584.
        // Slot 2 (10 m east, BLS 0 still served): r_2 = ln(1 + D_2 / (1000 + 3161.37)),
        // and r_1 + r_2 = ln(1 + C_0 / 1000), the utility of what came.
        let mut s = hover_scenario();
        s.reward = RewardMode::LogUtility;
        let mut env = Env::new(s).unwrap();
        let r1 = env.step([0.0, 0.0, 1.0]).unwrap().reward;
        assert!((r1 - 1.42584).abs() < 2e-4, "{r1}");
        let r2 = env.step([0.5, 0.0, 1.0]).unwrap().reward;
        let d2 = env.last_slot().data_bits[0];
        assert!(d2 > 0.0);
        let c0 = env.delivered()[0];
        assert!(
            (r2 - libm::logf(1.0 + d2 / (1000.0 + (c0 - d2)))).abs() < 1e-5,
            "{r2}"
        );
        assert!((r1 + r2 - libm::logf(1.0 + c0 / 1000.0)).abs() < 1e-5);
        // the reference scales the utility: C_ref = 3161.37 makes slot 1 pay ln 2
        let mut s = hover_scenario();
        s.reward = RewardMode::LogUtility;
        s.utility_ref_bits = 3161.37;
        let mut env = Env::new(s).unwrap();
        let r = env.step([0.0, 0.0, 1.0]).unwrap().reward;
        assert!((r - core::f32::consts::LN_2).abs() < 1e-4, "{r}");
        // and a reference of 0 is refused by name
        let mut s = hover_scenario();
        s.utility_ref_bits = 0.0;
        let Err(e) = Env::new(s) else {
            panic!("C_ref = 0 refused")
        };
        assert!(format!("{e}").contains("utility_ref_bits"), "{e}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn episode_invariants(
            s in scenario_strategy(),
            seed in any::<u64>(),
            actions in proptest::collection::vec(proptest::array::uniform3(-1.5f32..1.5), 1..40),
        ) {
            let (slots, m) = run(&s, seed, &actions);
            prop_assert_eq!(slots.len(), 60);
            let n = s.n_sensors;
            for slot in &slots {
                let [x, y] = slot.position_m;
                prop_assert!((0.0..=400.0).contains(&x) && (0.0..=400.0).contains(&y));
                prop_assert!(slot.energy_propulsion_j > 0.0 && slot.energy_charging_j > 0.0);
                prop_assert!((0.0..=1.0).contains(&slot.jain));
                prop_assert!(slot.data_bits[..n].iter().all(|&d| d >= 0.0 && d <= s.buffer_bits));
                prop_assert!(slot.reward.is_finite());
                prop_assert!((1.0..=10.0).contains(&slot.p_u_w));
            }
            prop_assert!((0.0..=1.0).contains(&m.final_jain));
            if s.traffic == TrafficMode::Bernoulli {
                // conservation: what was generated was delivered, lost or is still buffered
                let balance = m.generated_bits - m.total_data_bits - m.lost_bits - m.backlog_left_bits;
                prop_assert!(balance.abs() <= 1e-3 * m.generated_bits.max(1.0), "{}", balance);
            }
            prop_assert!(m.f1 <= m.total_data_bits * (1.0 + 1e-5));
        }

        #[test]
        fn log_utility_return_is_the_final_utility(
            seed in any::<u64>(),
            c0 in 10.0f32..1e5,
            actions in proptest::collection::vec(proptest::array::uniform3(-1.0f32..1.0), 1..40),
        ) {
            // sum_t r_t = sum_i ln(1 + C_i,T / C_ref) with no border penalty
            let s = Scenario {
                reward: RewardMode::LogUtility,
                utility_ref_bits: c0,
                border_penalty: 0.0,
                p_request: 0.3,
                ..Scenario::default()
            };
            let mut env = Env::new(s).unwrap();
            env.reset(seed);
            let mut ret = 0.0f64;
            for t in 0..200 {
                ret += env.step(actions[t % actions.len()]).unwrap().reward as f64;
            }
            let u: f64 = env
                .delivered()
                .iter()
                .map(|&c| (1.0 + c as f64 / c0 as f64).ln())
                .sum();
            prop_assert!((ret - u).abs() <= 1e-4 * u.max(1.0), "{} {}", ret, u);
        }

        #[test]
        fn same_seed_bit_identical(
            s in scenario_strategy(),
            seed in any::<u64>(),
            actions in proptest::collection::vec(proptest::array::uniform3(-1.0f32..1.0), 1..20),
        ) {
            let (a, ma) = run(&s, seed, &actions);
            let (b, mb) = run(&s, seed, &actions);
            prop_assert_eq!(a, b);
            prop_assert_eq!(ma, mb);
        }

        #[test]
        fn data_never_exceeds_backlog(seed in any::<u64>(), u in proptest::array::uniform3(-1.0f32..1.0)) {
            let mut env = Env::new(Scenario { p_request: 0.3, ..Scenario::default() }).unwrap();
            env.reset(seed);
            for _ in 0..200 {
                env.step(u).unwrap();
                let slot = env.last_slot();
                for i in 0..20 {
                    // sent + still buffered = the buffer after arrivals, which Q_max caps
                    let left = env.backlog()[i];
                    prop_assert!(left >= 0.0);
                    prop_assert!(slot.data_bits[i] + left <= 20_000.0 * (1.0 + 1e-6));
                }
            }
        }
    }
}
