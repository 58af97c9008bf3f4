//! The scenario: every parameter of `docs/model.md` with its default, and the
//! validation that every other module relies on.
//!
//! A [`Scenario`] is plain data (serde, so the host loads it from TOML with
//! missing keys taking their defaults). [`Scenario::validate`] returns the
//! first field out of range as a [`ScenarioError`] that names the field, its
//! value and the allowed range; [`crate::Env::new`] refuses an invalid
//! scenario, so after construction no computation can meet a zero bandwidth or
//! a NaN coordinate.

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::channel;
use crate::energy::PropulsionParams;
use crate::N_MAX;

/// How BLSs generate data (`docs/model.md` "Data generation").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrafficMode {
    /// Bernoulli requests of normal size into finite buffers (the paper).
    #[default]
    Bernoulli,
    /// Every buffer is always full: no arrivals, no loss. Deterministic
    /// under the `expected` channel.
    FullBuffer,
}

/// Which `|h|^2` the uplink uses (`docs/model.md` "Air-to-ground channel").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChannelMode {
    /// The expected gain of Eq. 6.
    #[default]
    Expected,
    /// A LoS/NLoS draw and a Rayleigh fade per BLS per slot.
    Random,
}

/// Which Jain's index weighs a slot's data in `f1` (`docs/model.md` "Objectives").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FairnessMode {
    /// `J` of the slot's own deliveries (Eq. 12-13 literally).
    #[default]
    PerSlot,
    /// `J` of what each BLS has delivered so far ("long-term fairness").
    Cumulative,
}

/// What the agent observes (`docs/model.md` "MDP").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObservationMode {
    /// UAV `(x, y)` and every BLS `(x, y)`, normalised: `2 + 2 N` values.
    #[default]
    Paper,
    /// `Paper` plus each backlog / `Q_max` and the fraction of the episode
    /// left: `3 + 3 N` values.
    Extended,
    /// UAV-centred (an option beyond the paper and `Extended`): UAV `(x, y)`
    /// normalised, the fraction of the episode left, then for every BLS,
    /// nearest first (2-D distance, ties by index), its offset from the UAV
    /// `((x_i - x) / w, (y_i - y) / h)` and its backlog / `Q_max`:
    /// `3 + 3 N` values. The same policy reads any layout of `N` BLSs.
    Ego,
    /// `Ego` plus what long-term fairness and a lagging vehicle need (an
    /// option beyond the paper, issue 20): UAV `(x, y)` normalised, the
    /// fraction of the episode left, the target's offset from the vehicle
    /// `((g_x - x) / w, (g_y - y) / h)` and the vehicle's velocity
    /// `v t_d / a_max` per axis (both 0 under `motion = "ideal"`), then for
    /// every BLS, nearest first, its offset, its backlog / `Q_max` and its
    /// delivered share `C_i / (C_i + mean C)` (1/2 while nothing was
    /// delivered): `7 + 4 N` values.
    Operator,
}

impl ObservationMode {
    /// Observation length for `n` BLSs.
    pub const fn len(self, n: usize) -> usize {
        match self {
            ObservationMode::Paper => 2 + 2 * n,
            ObservationMode::Extended | ObservationMode::Ego => 3 + 3 * n,
            ObservationMode::Operator => 7 + 4 * n,
        }
    }

    /// The number of BLSs whose observation has `len` values, or `None`
    /// when no `N >= 1` gives that length (the inverse of [`Self::len`]).
    pub const fn sensors(self, len: usize) -> Option<usize> {
        let (fixed, per) = match self {
            ObservationMode::Paper => (2, 2),
            ObservationMode::Extended | ObservationMode::Ego => (3, 3),
            ObservationMode::Operator => (7, 4),
        };
        if len > fixed && (len - fixed) % per == 0 {
            Some((len - fixed) / per)
        } else {
            None
        }
    }
}

/// How the per-slot reward is formed from the slot's score (`docs/model.md`
/// "Reward"). Every mode leaves `f1`, `f2` and the other metrics unchanged:
/// only what the learner is paid per slot differs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardMode {
    /// The paper's Eq. 18: `r_t = xi (sum_{t'<=t} fair_t') / (sum_{t'<=t} E_t') - r_P`,
    /// a running ratio: every slot's reward carries all earlier slots' data.
    #[default]
    RunningRatio,
    /// The slot's own ratio: `r_t = xi fair_t / E_t - r_P`. A function of the
    /// slot alone (Markov in the `extended` observation); its sum over an
    /// episode is `f1 / mean(E_t)` up to the spread of the slot energies.
    SlotRatio,
    /// The increment of the running ratio:
    /// `r_t = xi (F_t / E_t - F_{t-1} / E_{t-1}) - r_P` with `F`, `E` the
    /// sums so far (`F_0 / E_0 = 0`): the episode's undiscounted return is
    /// exactly `xi f1 / f2` less the penalties.
    Increment,
    /// The slot's fair data over a fixed energy, that of a hover slot:
    /// `r_t = xi fair_t / (P(0) t_d) - r_P`. The episode's undiscounted
    /// return is `xi f1 / (P(0) t_d)` less the penalties: proportional to
    /// `f1` itself (with `fairness = "cumulative"`, the long-term objective
    /// an operator judges by), and of the size of `slot-ratio`'s rewards.
    /// The energy spent is not paid for.
    FairData,
    /// The increment of a proportional-fairness utility
    /// `U_t = sum_i ln(1 + C_i,t / C_ref)` of what each BLS has delivered so
    /// far (`C_ref = utility_ref_bits`):
    /// `r_t = xi sum_i ln(1 + D_i,t / (C_ref + C_i,t-1)) - r_P`. The episode's
    /// undiscounted return is exactly `xi U_T` less the penalties: a bit is
    /// worth more the less its BLS has delivered, so no BLS is worth leaving
    /// unserved. The energy spent is not paid for.
    LogUtility,
}

/// How the UAV moves within a slot (`docs/model.md` "Motion").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotionMode {
    /// The paper's Eq. 9: the UAV ends the slot exactly at
    /// `c_{t-1} + (a_x, a_y)`.
    #[default]
    Ideal,
    /// A copter's position controller ([`crate::motion`], the `copter_*`
    /// limits) follows a target `g_t = g_{t-1} + (a_x, a_y)` (clipped to the
    /// area), fed as a reference moving from `g_{t-1}` to `g_t` during the
    /// slot with the velocity `(g_t - g_{t-1}) / t_d`, as the MAVLink bridge
    /// streams it; the slot is scored where the vehicle is at its end.
    Copter,
}

/// Propagation environment of the LoS model (Al-Hourani et al. 2014).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Environment {
    /// Suburban/open (the paper's desert): `a = 4.88, b = 0.43`.
    #[default]
    Suburban,
    /// Urban: `a = 9.61, b = 0.16`.
    Urban,
    /// Dense urban: `a = 12.08, b = 0.11`.
    DenseUrban,
    /// High-rise urban: `a = 27.23, b = 0.08`.
    HighRise,
    /// The scenario's own `los_a`, `los_b`.
    Custom,
}

/// A complete scenario. Field docs give the unit, the default and its source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Traffic model. Default `bernoulli`.
    pub traffic: TrafficMode,
    /// Uplink channel model. Default `expected`.
    pub channel: ChannelMode,
    /// Fairness weighting of `f1` and the reward. Default `per-slot`.
    pub fairness: FairnessMode,
    /// Observation layout. Default `paper`.
    pub observation: ObservationMode,
    /// Reward of a slot. Default `running-ratio` (the paper's Eq. 18).
    pub reward: RewardMode,
    /// Motion within a slot. Default `ideal` (the paper's Eq. 9).
    pub motion: MotionMode,
    /// LoS environment preset. Default `suburban`.
    pub environment: Environment,

    /// Area width (x in `[0, w]`), m. Default 400 (paper).
    pub area_width_m: f32,
    /// Area height (y in `[0, h]`), m. Default 400 (paper).
    pub area_height_m: f32,
    /// UAV altitude `z_U`, m. Default 50 (paper).
    pub altitude_m: f32,
    /// UAV start `(x, y)`, m. Default (100, 100) (paper).
    pub uav_start_m: [f32; 2],
    /// Number of BLSs `N`, 1..=64. Default 20 (paper).
    pub n_sensors: usize,
    /// Explicit BLS positions `[[x, y], ...]`, m; empty: drawn uniformly from
    /// `placement_seed`.
    pub sensors: heapless::Vec<[f32; 2], N_MAX>,
    /// Seed of the uniform BLS placement. Default 0.
    pub placement_seed: u64,
    /// Redraw the BLS placement each episode from the episode seed (ignored
    /// when `sensors` is given). Default false (paper: static BLSs).
    pub redraw_sensors: bool,

    /// Slot length `t_d`, s. Default 1.
    pub slot_s: f32,
    /// Slots per episode `T`. Default 200.
    pub slots: u32,
    /// Largest displacement per axis per slot (C3, C4), m. Default 20 (paper).
    pub max_step_m: f32,
    /// Smallest UAV transmit power `P_min^U` (C5), W. Default 1.
    pub p_u_min_w: f32,
    /// Largest UAV transmit power `P_max^U` (C5), W. Default 10.
    pub p_u_max_w: f32,

    /// Carrier frequency, Hz. Default 915e6.
    pub carrier_hz: f32,
    /// UAV antenna gain `G_T` (linear). Default 1 (0 dBi, omnidirectional).
    pub gain_tx: f32,
    /// BLS antenna gain `G_R` (linear). Default 1.
    pub gain_rx: f32,
    /// Path-loss exponent `alpha`. Default 2.6 (paper).
    pub path_loss_exponent: f32,
    /// Coverage distance `D_max` (3-D), m. Default 72.
    pub d_max_m: f32,
    /// Rectifier activation threshold `P_min`, dBm. Default -40.
    pub eh_p_min_dbm: f32,
    /// Rectifier saturation `P_max`, dBm. Default 0.
    pub eh_p_max_dbm: f32,
    /// Efficiency polynomial `eta(x) = c0 + c1 x + c2 x^2`, x in dBm.
    /// Default [0.60, 0.00625, -1.875e-4].
    pub eh_eta: [f32; 3],
    /// WPT fraction `tau` of a slot. Default 0.5.
    pub wpt_fraction: f32,
    /// UAV power-amplifier efficiency `eta_amp`. Default 1.
    pub amp_efficiency: f32,

    /// LoS-model `a` (used when `environment = "custom"`). Default 4.88.
    pub los_a: f32,
    /// LoS-model `b` (used when `environment = "custom"`). Default 0.43.
    pub los_b: f32,
    /// NLoS extra attenuation `kappa`. Default 0.2.
    pub nlos_kappa: f32,

    /// Total uplink bandwidth `B`, Hz, split equally. Default 1e6.
    pub bandwidth_hz: f32,
    /// Noise power per subchannel `sigma^2`, dBm. Default -110 (paper).
    pub noise_dbm: f32,
    /// Minimum rate `R_th` (C6), bit/s. Default 1000.
    pub rate_threshold_bps: f32,

    /// Request probability per BLS per slot. Default 0.1.
    pub p_request: f32,
    /// Mean request size, bit. Default 2000.
    pub request_mean_bits: f32,
    /// Standard deviation of the request size, bit. Default 500.
    pub request_std_bits: f32,
    /// Buffer capacity `Q_max`, bit. Default 20000.
    pub buffer_bits: f32,

    /// Blade profile power `P0`, W. Default 79.86.
    pub p0_w: f32,
    /// Induced power `Pi`, W. Default 88.63.
    pub pi_w: f32,
    /// Tip speed `U_tip`, m/s. Default 120.
    pub u_tip_mps: f32,
    /// Mean induced velocity in hover `v0`, m/s. Default 4.03.
    pub v0_mps: f32,
    /// Fuselage drag ratio `d0`. Default 0.6.
    pub drag_ratio: f32,
    /// Air density `rho`, kg/m^3. Default 1.225.
    pub air_density: f32,
    /// Rotor solidity `s`. Default 0.05.
    pub rotor_solidity: f32,
    /// Rotor disc area `A`, m^2. Default 0.503.
    pub rotor_area_m2: f32,

    /// Reward weight `xi`, J/bit. Default 1 (see `docs/model.md`).
    pub xi: f32,
    /// Border penalty `r_P` per slot spent pushing against the border.
    /// Default 1.
    pub border_penalty: f32,
    /// `reward = "log-utility"`: the reference `C_ref` of the utility
    /// `ln(1 + C_i / C_ref)`, bit, > 0. Default 1 000 (project's choice: half a
    /// request of `request_mean_bits`).
    pub utility_ref_bits: f32,

    /// `motion = "copter"`: horizontal speed limit, m/s. Default 10
    /// (ArduCopter `WPNAV_SPEED`).
    pub copter_speed_mps: f32,
    /// `motion = "copter"`: horizontal acceleration limit, m/s^2. Default 2.5
    /// (`WPNAV_ACCEL`).
    pub copter_accel_mps2: f32,
    /// `motion = "copter"`: horizontal jerk limit, m/s^3. Default 5
    /// (`PSC_JERK_XY`).
    pub copter_jerk_mps3: f32,
    /// `motion = "copter"`: position gain, 1/s. Default 1 (`PSC_POSXY_P`).
    pub copter_pos_gain: f32,
    /// `motion = "copter"`: velocity gain, 1/s. Default 2 (`PSC_VELXY_P`).
    pub copter_vel_gain: f32,
}

impl Default for Scenario {
    fn default() -> Self {
        let p = PropulsionParams::DEFAULT;
        let copter = crate::motion::CopterLimits::ARDUCOPTER;
        Scenario {
            traffic: TrafficMode::Bernoulli,
            channel: ChannelMode::Expected,
            fairness: FairnessMode::PerSlot,
            observation: ObservationMode::Paper,
            reward: RewardMode::RunningRatio,
            motion: MotionMode::Ideal,
            environment: Environment::Suburban,
            area_width_m: 400.0,
            area_height_m: 400.0,
            altitude_m: 50.0,
            uav_start_m: [100.0, 100.0],
            n_sensors: 20,
            sensors: heapless::Vec::new(),
            placement_seed: 0,
            redraw_sensors: false,
            slot_s: 1.0,
            slots: 200,
            max_step_m: 20.0,
            p_u_min_w: 1.0,
            p_u_max_w: 10.0,
            carrier_hz: 915e6,
            gain_tx: 1.0,
            gain_rx: 1.0,
            path_loss_exponent: 2.6,
            d_max_m: 72.0,
            eh_p_min_dbm: -40.0,
            eh_p_max_dbm: 0.0,
            eh_eta: [0.60, 0.00625, -1.875e-4],
            wpt_fraction: 0.5,
            amp_efficiency: 1.0,
            los_a: channel::SUBURBAN.0,
            los_b: channel::SUBURBAN.1,
            nlos_kappa: 0.2,
            bandwidth_hz: 1e6,
            noise_dbm: -110.0,
            rate_threshold_bps: 1000.0,
            p_request: 0.1,
            request_mean_bits: 2000.0,
            request_std_bits: 500.0,
            buffer_bits: 20_000.0,
            p0_w: p.p0_w,
            pi_w: p.pi_w,
            u_tip_mps: p.u_tip_mps,
            v0_mps: p.v0_mps,
            drag_ratio: p.d0,
            air_density: p.rho,
            rotor_solidity: p.solidity,
            rotor_area_m2: p.rotor_area_m2,
            xi: 1.0,
            border_penalty: 1.0,
            utility_ref_bits: 1000.0,
            copter_speed_mps: copter.speed_mps,
            copter_accel_mps2: copter.accel_mps2,
            copter_jerk_mps3: copter.jerk_mps3,
            copter_pos_gain: copter.pos_gain,
            copter_vel_gain: copter.vel_gain,
        }
    }
}

/// What a field must satisfy; the `Display` of a [`ScenarioError`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Bound {
    /// Finite and `> 0`.
    Positive,
    /// Finite and `>= 0`.
    NonNegative,
    /// Finite.
    Finite,
    /// In `[lo, hi]` (or open at an end where the flag says so).
    Range {
        /// Lower end.
        lo: f32,
        /// Upper end.
        hi: f32,
        /// `lo` itself excluded.
        lo_open: bool,
        /// `hi` itself excluded.
        hi_open: bool,
    },
    /// `>=` (or `>` when `strict`) another field's value.
    AtLeast {
        /// The other field.
        other: &'static str,
        /// Its value.
        value: f32,
        /// Strictly greater.
        strict: bool,
    },
    /// Equal to another field's value.
    Equals {
        /// The other field.
        other: &'static str,
        /// Its value.
        value: f32,
    },
}

impl Bound {
    fn holds(&self, v: f32) -> bool {
        // Written so that NaN fails every bound.
        match *self {
            Bound::Positive => v.is_finite() && v > 0.0,
            Bound::NonNegative => v.is_finite() && v >= 0.0,
            Bound::Finite => v.is_finite(),
            Bound::Range {
                lo,
                hi,
                lo_open,
                hi_open,
            } => {
                let above = if lo_open { v > lo } else { v >= lo };
                let below = if hi_open { v < hi } else { v <= hi };
                v.is_finite() && above && below
            }
            Bound::AtLeast {
                value,
                strict: true,
                ..
            } => v.is_finite() && v > value,
            Bound::AtLeast { value, .. } => v.is_finite() && v >= value,
            Bound::Equals { value, .. } => v == value,
        }
    }
}

impl fmt::Display for Bound {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Bound::Positive => write!(f, "a finite number > 0"),
            Bound::NonNegative => write!(f, "a finite number >= 0"),
            Bound::Finite => write!(f, "a finite number"),
            Bound::Range {
                lo,
                hi,
                lo_open,
                hi_open,
            } => write!(
                f,
                "{}{lo}, {hi}{}",
                if lo_open { '(' } else { '[' },
                if hi_open { ')' } else { ']' }
            ),
            Bound::AtLeast {
                other,
                value,
                strict,
            } => write!(f, "{} {other} ({value})", if strict { ">" } else { ">=" }),
            Bound::Equals { other, value } => write!(f, "equal to {other} ({value})"),
        }
    }
}

/// An invalid scenario field: its name (with an index for `sensors`), the
/// value found and what is allowed.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("scenario field `{field}{}` = {value}: allowed {bound}", Index(*.index))]
pub struct ScenarioError {
    /// The field's TOML key.
    pub field: &'static str,
    /// Element index, for array fields.
    pub index: Option<usize>,
    /// The offending value.
    pub value: f32,
    /// What the field must satisfy.
    pub bound: Bound,
}

struct Index(Option<usize>);

impl fmt::Display for Index {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(i) => write!(f, "[{i}]"),
            None => Ok(()),
        }
    }
}

fn check(field: &'static str, value: f32, bound: Bound) -> Result<(), ScenarioError> {
    check_at(field, None, value, bound)
}

fn check_at(
    field: &'static str,
    index: Option<usize>,
    value: f32,
    bound: Bound,
) -> Result<(), ScenarioError> {
    if bound.holds(value) {
        Ok(())
    } else {
        Err(ScenarioError {
            field,
            index,
            value,
            bound,
        })
    }
}

const fn closed(lo: f32, hi: f32) -> Bound {
    Bound::Range {
        lo,
        hi,
        lo_open: false,
        hi_open: false,
    }
}

impl Scenario {
    /// The LoS coefficients `(a, b)` in force: the preset's, or
    /// `(los_a, los_b)` for [`Environment::Custom`].
    pub fn los_coefficients(&self) -> (f32, f32) {
        match self.environment {
            Environment::Suburban => channel::SUBURBAN,
            Environment::Urban => channel::URBAN,
            Environment::DenseUrban => channel::DENSE_URBAN,
            Environment::HighRise => channel::HIGH_RISE,
            Environment::Custom => (self.los_a, self.los_b),
        }
    }

    /// The propulsion constants of this scenario.
    pub fn propulsion(&self) -> PropulsionParams {
        PropulsionParams {
            p0_w: self.p0_w,
            pi_w: self.pi_w,
            u_tip_mps: self.u_tip_mps,
            v0_mps: self.v0_mps,
            d0: self.drag_ratio,
            rho: self.air_density,
            solidity: self.rotor_solidity,
            rotor_area_m2: self.rotor_area_m2,
        }
    }

    /// The `copter_*` limits as the controller's.
    pub fn copter_limits(&self) -> crate::motion::CopterLimits {
        crate::motion::CopterLimits {
            speed_mps: self.copter_speed_mps,
            accel_mps2: self.copter_accel_mps2,
            jerk_mps3: self.copter_jerk_mps3,
            pos_gain: self.copter_pos_gain,
            vel_gain: self.copter_vel_gain,
        }
    }

    /// Observation length of this scenario.
    pub fn observation_len(&self) -> usize {
        self.observation.len(self.n_sensors)
    }

    /// Checks every field; the first one out of range is the error.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        use Bound::*;
        check("area_width_m", self.area_width_m, Positive)?;
        check("area_height_m", self.area_height_m, Positive)?;
        check("altitude_m", self.altitude_m, Positive)?;
        let (w, h) = (self.area_width_m, self.area_height_m);
        check_at("uav_start_m", Some(0), self.uav_start_m[0], closed(0.0, w))?;
        check_at("uav_start_m", Some(1), self.uav_start_m[1], closed(0.0, h))?;
        check(
            "n_sensors",
            self.n_sensors as f32,
            closed(1.0, N_MAX as f32),
        )?;
        if !self.sensors.is_empty() {
            check(
                "sensors",
                self.sensors.len() as f32,
                Equals {
                    other: "n_sensors",
                    value: self.n_sensors as f32,
                },
            )?;
        }
        for (i, s) in self.sensors.iter().enumerate() {
            check_at("sensors.x", Some(i), s[0], closed(0.0, w))?;
            check_at("sensors.y", Some(i), s[1], closed(0.0, h))?;
        }
        check("slot_s", self.slot_s, Positive)?;
        check("slots", self.slots as f32, closed(1.0, 1e7))?;
        check("max_step_m", self.max_step_m, Positive)?;
        check("p_u_min_w", self.p_u_min_w, Positive)?;
        check(
            "p_u_max_w",
            self.p_u_max_w,
            AtLeast {
                other: "p_u_min_w",
                value: self.p_u_min_w,
                strict: false,
            },
        )?;
        check("carrier_hz", self.carrier_hz, Positive)?;
        check("gain_tx", self.gain_tx, Positive)?;
        check("gain_rx", self.gain_rx, Positive)?;
        check(
            "path_loss_exponent",
            self.path_loss_exponent,
            closed(1.0, 8.0),
        )?;
        check(
            "d_max_m",
            self.d_max_m,
            AtLeast {
                other: "altitude_m",
                value: self.altitude_m,
                strict: false,
            },
        )?;
        check("eh_p_min_dbm", self.eh_p_min_dbm, closed(-200.0, 100.0))?;
        check(
            "eh_p_max_dbm",
            self.eh_p_max_dbm,
            AtLeast {
                other: "eh_p_min_dbm",
                value: self.eh_p_min_dbm,
                strict: true,
            },
        )?;
        for (i, &c) in self.eh_eta.iter().enumerate() {
            check_at("eh_eta", Some(i), c, Finite)?;
        }
        let open01 = Range {
            lo: 0.0,
            hi: 1.0,
            lo_open: true,
            hi_open: true,
        };
        check("wpt_fraction", self.wpt_fraction, open01)?;
        check(
            "amp_efficiency",
            self.amp_efficiency,
            Range {
                lo: 0.0,
                hi: 1.0,
                lo_open: true,
                hi_open: false,
            },
        )?;
        check("los_a", self.los_a, Positive)?;
        check("los_b", self.los_b, Positive)?;
        check("nlos_kappa", self.nlos_kappa, closed(0.0, 1.0))?;
        check("bandwidth_hz", self.bandwidth_hz, Positive)?;
        check("noise_dbm", self.noise_dbm, closed(-250.0, 100.0))?;
        check("rate_threshold_bps", self.rate_threshold_bps, NonNegative)?;
        check("p_request", self.p_request, closed(0.0, 1.0))?;
        check("request_mean_bits", self.request_mean_bits, NonNegative)?;
        check("request_std_bits", self.request_std_bits, NonNegative)?;
        check("buffer_bits", self.buffer_bits, Positive)?;
        check("p0_w", self.p0_w, Positive)?;
        check("pi_w", self.pi_w, Positive)?;
        check("u_tip_mps", self.u_tip_mps, Positive)?;
        check("v0_mps", self.v0_mps, Positive)?;
        check("drag_ratio", self.drag_ratio, NonNegative)?;
        check("air_density", self.air_density, NonNegative)?;
        check("rotor_solidity", self.rotor_solidity, NonNegative)?;
        check("rotor_area_m2", self.rotor_area_m2, NonNegative)?;
        check("xi", self.xi, Positive)?;
        check("border_penalty", self.border_penalty, NonNegative)?;
        check("utility_ref_bits", self.utility_ref_bits, Positive)?;
        check(
            "copter_speed_mps",
            self.copter_speed_mps,
            closed(0.1, 100.0),
        )?;
        check(
            "copter_accel_mps2",
            self.copter_accel_mps2,
            closed(0.1, 100.0),
        )?;
        check(
            "copter_jerk_mps3",
            self.copter_jerk_mps3,
            closed(0.1, 1000.0),
        )?;
        check("copter_pos_gain", self.copter_pos_gain, closed(0.01, 100.0))?;
        check("copter_vel_gain", self.copter_vel_gain, closed(0.01, 100.0))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        Scenario::default().validate().unwrap();
        assert_eq!(Scenario::default().observation_len(), 42);
        for mode in [
            ObservationMode::Paper,
            ObservationMode::Extended,
            ObservationMode::Ego,
            ObservationMode::Operator,
        ] {
            for n in 1..=64 {
                assert_eq!(mode.sensors(mode.len(n)), Some(n), "{mode:?}, N = {n}");
            }
            assert_eq!(mode.sensors(mode.len(5) + 1), None, "{mode:?}");
            assert_eq!(mode.sensors(0), None, "{mode:?}");
        }
        assert_eq!(ObservationMode::Operator.len(20), 87);
    }

    #[test]
    fn errors_name_field_value_and_range() {
        let mut s = Scenario {
            p_u_min_w: 12.0,
            ..Scenario::default()
        };
        let e = s.validate().unwrap_err();
        assert_eq!(e.field, "p_u_max_w");
        assert_eq!(
            e.to_string(),
            "scenario field `p_u_max_w` = 10: allowed >= p_u_min_w (12)"
        );
        s = Scenario {
            n_sensors: 0,
            ..Scenario::default()
        };
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "scenario field `n_sensors` = 0: allowed [1, 64]"
        );
        s = Scenario::default();
        s.n_sensors = 2;
        s.sensors.push([10.0, 10.0]).unwrap();
        s.sensors.push([10.0, 401.0]).unwrap();
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "scenario field `sensors.y[1]` = 401: allowed [0, 400]"
        );
        s.sensors.pop();
        assert_eq!(s.validate().unwrap_err().field, "sensors");
        s = Scenario {
            altitude_m: f32::NAN,
            ..Scenario::default()
        };
        assert_eq!(s.validate().unwrap_err().field, "altitude_m");
        s = Scenario {
            wpt_fraction: 1.0,
            ..Scenario::default()
        };
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "scenario field `wpt_fraction` = 1: allowed (0, 1)"
        );
    }

    #[test]
    fn presets() {
        let mut s = Scenario::default();
        assert_eq!(s.los_coefficients(), (4.88, 0.43));
        s.environment = Environment::HighRise;
        assert_eq!(s.los_coefficients(), (27.23, 0.08));
        s.environment = Environment::Custom;
        s.los_a = 1.0;
        assert_eq!(s.los_coefficients(), (1.0, 0.43));
    }
}
