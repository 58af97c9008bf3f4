//! `residual`: a learned correction on top of the planner (residual policy
//! learning: Silver et al. 2018, "Residual Policy Learning"; Johannink et
//! al. 2019, "Residual Reinforcement Learning for Robot Control"), and
//! [`Pilot`], what flies any blob: the kernel alone, or the kernel over the
//! planner when the blob's header says [`ActionMode::Residual`]. An option
//! beyond the paper (`docs/learning.md`, "Residual on the planner").
//!
//! Each slot the planner ([`crate::planner`]) proposes its action `b_t`; the
//! network reads the scenario's observation with `b_t` appended (`n + 3`
//! values) and outputs `u_t in [-1, 1]^3`; the UAV flies
//!
//! ```text
//! a_t = clip(b_t + rho u_t, -1, 1)      (per component)
//! ```
//!
//! A network that outputs 0 flies the planner exactly, and it sees what the
//! planner's route pointer and dwell counter decided, which the observation
//! alone does not carry. The planner counts its target as reached within
//! `rho max_step sqrt 2 + 1 mm` (the most one correction moves the steered
//! position) instead of 1 mm, so a corrected UAV still dwells and moves on.
//!
//! **Learned dwell** ([`ActionMode::ResidualDwell`]). The planner always
//! transmits at full power, and where it stops is decided by one constant,
//! its leave fraction: it stays above a BLS while the backlog is worth that
//! many slots' delivery. Under this mode the network's third output sets
//! that fraction instead of correcting the power:
//!
//! ```text
//! a_t = (clip(b_t,1 + rho u_t,1), clip(b_t,2 + rho u_t,2), b_t,3)
//! leave_{t+1} = 4^{u_t,3} leave        (u_t,3 in [-1, 1]: 1/4 to 4 times)
//! ```
//!
//! so the planner's dwell at slot `t + 1` follows the state at `t`
//! (backlogs, shares, the time left, the vehicle's lag). The corrected move
//! is fenced ([`fence`]): it never carries the steered position within
//! [`FENCE_MARGIN_M`] of the area's edge unless the planner's own move
//! does, so the correction never costs a border slot. Zero outputs still
//! fly the planner exactly (`4^0 = 1`, and the planner's move is inside
//! the fence).
//!
//! The planner is called exactly once per slot, at the state the slot's
//! action is chosen in ([`Residual::plan`]): it keeps a route pointer and a
//! dwell count, so a second call would move them on.

use crate::env::{Env, EnvError};
use crate::kernel::Kernel;
use crate::ops::{KernelError, SAFE_ACTION};
use crate::planner::{Planner, PlannerConfig};
use crate::scenario::Scenario;
use crate::weights::{ActionMode, FitError};
use crate::ACTION_DIM;

/// The planner and the correction's scale; see the module docs.
#[derive(Clone, Debug)]
pub struct Residual {
    planner: Planner,
    rho: f32,
    /// The third output sets the dwell ([`ActionMode::ResidualDwell`]).
    dwell: bool,
    base: [f32; ACTION_DIM],
}

impl Residual {
    /// A residual of scale `rho` (in `(0, 2]`, as the weight format checks)
    /// over the planner's tuned settings, its reach widened for
    /// `scenario`'s per-slot step.
    pub fn new(rho: f32, scenario: &Scenario) -> Self {
        let cfg = PlannerConfig {
            reach_m: rho * scenario.max_step_m * core::f32::consts::SQRT_2 + 1e-3,
            ..PlannerConfig::default()
        };
        Residual {
            planner: Planner::new(cfg),
            rho,
            dwell: false,
            base: [0.0; ACTION_DIM],
        }
    }

    /// [`Residual::new`] with a learned dwell ([`ActionMode::ResidualDwell`]).
    pub fn with_dwell(rho: f32, scenario: &Scenario) -> Self {
        Residual {
            dwell: true,
            ..Residual::new(rho, scenario)
        }
    }

    /// The residual a blob's action mode asks for (`None`: absolute).
    pub fn for_mode(mode: ActionMode, scenario: &Scenario) -> Option<Self> {
        match mode {
            ActionMode::Absolute => None,
            ActionMode::Residual { rho } => Some(Residual::new(rho, scenario)),
            ActionMode::ResidualDwell { rho } => Some(Residual::with_dwell(rho, scenario)),
        }
    }

    /// Its action mode.
    pub fn mode(&self) -> ActionMode {
        match self.dwell {
            false => ActionMode::Residual { rho: self.rho },
            true => ActionMode::ResidualDwell { rho: self.rho },
        }
    }

    /// The correction's scale `rho`.
    pub fn rho(&self) -> f32 {
        self.rho
    }

    /// The planner underneath.
    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// After [`Env::reset`]: the planner plans its route for the episode.
    pub fn reset(&mut self, env: &Env) {
        self.planner.reset(env);
        self.base = [0.0; ACTION_DIM];
    }

    /// The planner's action for the coming slot, `b_t` (call once per slot,
    /// before [`Residual::observe`] and [`Residual::action`]).
    pub fn plan(&mut self, env: &Env) {
        self.base = self.planner.act(env);
    }

    /// The planner's action of the slot, `b_t`.
    pub fn base(&self) -> [f32; ACTION_DIM] {
        self.base
    }

    /// The action of a slot whose output was refused: the planner's own,
    /// `b_t`, and under a learned dwell the planner's own dwell from the
    /// next slot on (the leave scale back to 1), so that a refused slot
    /// flies the planner whatever the last flown output asked for.
    pub fn fall_back(&mut self) -> [f32; ACTION_DIM] {
        if self.dwell {
            self.planner.set_leave_scale(1.0);
        }
        self.base
    }

    /// The network's input: `env`'s observation, then `b_t`; its length.
    pub fn observe(&self, env: &Env, out: &mut [f32]) -> Result<usize, EnvError> {
        let n = env.observe(out)?;
        let got = out.len();
        let tail = out
            .get_mut(n..n + ACTION_DIM)
            .ok_or(EnvError::ObservationBuffer {
                need: n + ACTION_DIM,
                got,
            })?;
        tail.copy_from_slice(&self.base);
        Ok(n + ACTION_DIM)
    }

    /// The action flown in `env`'s state for the network's output `u`
    /// ([`flown`]); under a learned dwell, fenced ([`fence`]), and the
    /// planner's leave fraction for the next slot set to `4^{u_3}` times
    /// its own.
    pub fn action(&mut self, env: &Env, u: [f32; ACTION_DIM]) -> [f32; ACTION_DIM] {
        let a = flown(self.mode(), self.base, u).unwrap_or(self.base);
        if !self.dwell {
            return a;
        }
        self.planner.set_leave_scale(dwell_scale(u[2]));
        fence(env, self.base, a)
    }
}

/// `clip(b + rho u, -1, 1)` per component: the planner's action `b`
/// corrected by the network's output `u`.
pub fn correct(b: [f32; ACTION_DIM], rho: f32, u: [f32; ACTION_DIM]) -> [f32; ACTION_DIM] {
    core::array::from_fn(|k| (b[k] + rho * u[k]).clamp(-1.0, 1.0))
}

/// The action a residual of `mode` flies for the planner's `b` and the
/// network's `u`: [`correct`], but for a learned dwell's power, which is
/// the planner's. `None` for an absolute mode (no planner).
pub fn flown(
    mode: ActionMode,
    b: [f32; ACTION_DIM],
    u: [f32; ACTION_DIM],
) -> Option<[f32; ACTION_DIM]> {
    match mode {
        ActionMode::Absolute => None,
        ActionMode::Residual { rho } => Some(correct(b, rho, u)),
        ActionMode::ResidualDwell { rho } => {
            let a = correct(b, rho, u);
            Some([a[0], a[1], b[2]])
        }
    }
}

/// Inside the fence: no move closer than this to the area's edge, m.
pub const FENCE_MARGIN_M: f32 = 1e-2;

/// The move of `a` limited, axis by axis, so that the steered position
/// ([`Env::steered_position`]) stays at least [`FENCE_MARGIN_M`] inside the
/// area: a correction never carries the UAV's target onto the border (the
/// slot that would pay `r_P`), as a flight controller's geofence holds a
/// commanded position. The planner's own move `b` is always allowed (each
/// axis's bounds are widened to hold it), so a zero correction flies the
/// planner exactly. The power is `a`'s.
pub fn fence(env: &Env, b: [f32; ACTION_DIM], a: [f32; ACTION_DIM]) -> [f32; ACTION_DIM] {
    let sc = env.scenario();
    let p = env.steered_position();
    let inv_step = 1.0 / sc.max_step_m;
    let size = [sc.area_width_m, sc.area_height_m];
    let mut out = a;
    for k in 0..2 {
        let lo = ((FENCE_MARGIN_M - p[k]) * inv_step).min(b[k]);
        let hi = ((size[k] - FENCE_MARGIN_M - p[k]) * inv_step).max(b[k]);
        // max then min, not clamp: never a panic, even on an area narrower
        // than the two margins (where hi < lo, and hi wins)
        out[k] = a[k].max(lo).min(hi);
    }
    out
}

/// A learned dwell's leave-fraction multiplier `4^{u_3}` for `u_3` in
/// `[-1, 1]` (clamped): `1/4` to `4`, `1` at 0.
pub fn dwell_scale(u3: f32) -> f32 {
    libm::exp2f(2.0 * u3.clamp(-1.0, 1.0))
}

/// One slot's decision by a [`Pilot`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// The action to fly, in `[-1, 1]^3`.
    pub action: [f32; ACTION_DIM],
    /// Why the kernel's output was not flown, if it was not: the action is
    /// then the fallback (the planner's own under a residual, else
    /// [`SAFE_ACTION`]).
    pub refused: Option<KernelError>,
}

/// What flies a blob: its kernel, and the planner under it when its header
/// says [`ActionMode::Residual`]. The one loop every consumer of a blob
/// (host evaluation, the firmware loop, the MAVLink bridge, Python) runs.
#[derive(Clone, Debug)]
pub struct Pilot<'a> {
    kernel: Kernel<'a>,
    residual: Option<Residual>,
}

impl<'a> Pilot<'a> {
    /// The kernel as its header says to fly it in `scenario`; a blob that
    /// reads another observation is a [`FitError`] naming both.
    pub fn new(kernel: Kernel<'a>, scenario: &Scenario) -> Result<Self, FitError> {
        kernel.header().check_fits(scenario)?;
        let residual = Residual::for_mode(kernel.header().action, scenario);
        Ok(Pilot { kernel, residual })
    }

    /// The kernel.
    pub fn kernel(&self) -> &Kernel<'a> {
        &self.kernel
    }

    /// The residual's planner and scale, if the blob is a residual.
    pub fn residual(&self) -> Option<&Residual> {
        self.residual.as_ref()
    }

    /// The network's input length: the observation's, plus 3 under a
    /// residual.
    pub fn input_len(&self) -> usize {
        usize::from(self.kernel.header().obs_dim)
    }

    /// After [`Env::reset`] (a residual plans its route).
    pub fn reset(&mut self, env: &Env) {
        if let Some(r) = &mut self.residual {
            r.reset(env);
        }
    }

    /// The slot's action in `env`'s state: the observation is written into
    /// `obs` (at least [`Pilot::input_len`] values), `infer` runs the kernel
    /// on it (the caller picks the math and may time it), and the output is
    /// flown as the header says. Never panics: a refused observation, a
    /// kernel error or a non-finite output flies the fallback, and says so:
    /// the safe action, or a residual's planner ([`Residual::fall_back`]:
    /// under a learned dwell with its own dwell again).
    pub fn decide(
        &mut self,
        env: &Env,
        obs: &mut [f32],
        infer: impl FnOnce(&Kernel<'a>, &[f32]) -> Result<[f32; ACTION_DIM], KernelError>,
    ) -> Decision {
        let expected = self.input_len();
        let n = match &mut self.residual {
            Some(r) => {
                r.plan(env);
                r.observe(env, obs)
            }
            None => env.observe(obs),
        };
        let u = match n {
            Ok(n) => obs.get(..n).map_or(
                Err(KernelError::ObservationLength { expected, got: n }),
                |o| infer(&self.kernel, o),
            ),
            Err(_) => Err(KernelError::ObservationLength {
                expected,
                got: obs.len(),
            }),
        };
        let u = u.and_then(|u| {
            if u.iter().all(|v| v.is_finite()) {
                Ok(u)
            } else {
                Err(KernelError::NonFiniteOutput)
            }
        });
        match (u, &mut self.residual) {
            (Ok(u), Some(r)) => Decision {
                action: r.action(env, u),
                refused: None,
            },
            (Ok(u), None) => Decision {
                action: u.map(|v| v.clamp(-1.0, 1.0)),
                refused: None,
            },
            (Err(e), residual) => Decision {
                action: residual.as_mut().map_or(SAFE_ACTION, |r| r.fall_back()),
                refused: Some(e),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::{encode, Head, Header, MAGIC, OLDEST_VERSION};
    use crate::{MotionMode, ObservationMode, OBS_MAX};
    use std::vec;
    use std::vec::Vec;

    /// A 2-layer blob reading `obs_dim` values whose every parameter is
    /// `w` (so its output is `tanh` of a constant sum: 0 for `w = 0`).
    fn blob(obs_dim: u16, w: f32, action: ActionMode) -> Vec<u8> {
        let n = crate::weights::param_count(&[obs_dim, 4, 6]);
        blob_of(obs_dim, &vec![w; n], action)
    }

    /// An `obs_dim`-4-6 Gaussian blob of these parameters.
    fn blob_of(obs_dim: u16, params: &[f32], action: ActionMode) -> Vec<u8> {
        let mut sizes = heapless::Vec::new();
        for s in [obs_dim, 4, 6] {
            sizes.push(s).unwrap();
        }
        let h = Header {
            magic: MAGIC,
            version: OLDEST_VERSION,
            observation: ObservationMode::Operator,
            obs_dim,
            action_dim: 3,
            head: Head::Gaussian,
            sizes,
            pfam_mask: 0,
            pfam_lambda: 0.0,
            checksum: 0,
            action,
        };
        let n = params.len();
        let params: Vec<u8> = params.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut out = vec![0u8; 8 * n + 256];
        let len = encode(&h, &params, &mut out).unwrap();
        out.truncate(len);
        out
    }

    fn scenario(motion: MotionMode) -> Scenario {
        Scenario {
            observation: ObservationMode::Operator,
            motion,
            slots: 60,
            ..Scenario::default()
        }
    }

    /// Flies a whole episode; returns the total data and the refusals.
    fn fly(pilot: &mut Pilot<'_>, env: &mut Env, seed: u64) -> (f32, u32) {
        let mut obs = [0.0f32; OBS_MAX + 3];
        let mut scratch = crate::kernel::KernelScratch::new();
        env.reset(seed);
        pilot.reset(env);
        let mut refused = 0;
        while !env.is_done() {
            let d = pilot.decide(env, &mut obs, |k, o| k.act(o, &mut scratch));
            refused += d.refused.is_some() as u32;
            env.step(d.action).unwrap();
        }
        (env.metrics().total_data_bits, refused)
    }

    fn planner_data(env: &mut Env, seed: u64) -> f32 {
        let mut p = Planner::default();
        env.reset(seed);
        p.reset(env);
        while !env.is_done() {
            let a = p.act(env);
            env.step(a).unwrap();
        }
        env.metrics().total_data_bits
    }

    #[test]
    fn a_zero_residual_flies_the_planner() {
        for motion in [MotionMode::Ideal, MotionMode::Copter] {
            let s = scenario(motion);
            let n = s.observation_len() as u16 + 3;
            let b = blob(n, 0.0, ActionMode::Residual { rho: 0.3 });
            let mut pilot = Pilot::new(Kernel::from_bytes(&b).unwrap(), &s).unwrap();
            assert_eq!(pilot.residual().map(Residual::rho), Some(0.3));
            let mut env = Env::new(s).unwrap();
            let (got, refused) = fly(&mut pilot, &mut env, 3);
            assert_eq!(refused, 0);
            assert_eq!(got, planner_data(&mut env, 3), "{motion:?}");
        }
    }

    #[test]
    fn a_refused_slot_falls_back_by_mode() {
        // weights so large the network overflows: every slot refused
        let s = scenario(MotionMode::Ideal);
        let n = s.observation_len() as u16;
        let mut env = Env::new(s.clone()).unwrap();
        // a residual flies the planner's own action
        let b = blob(n + 3, 3e38, ActionMode::Residual { rho: 0.3 });
        let mut pilot = Pilot::new(Kernel::from_bytes(&b).unwrap(), &s).unwrap();
        let (got, refused) = fly(&mut pilot, &mut env, 4);
        assert_eq!(refused, s.slots);
        assert_eq!(got, planner_data(&mut env, 4));
        // an absolute policy holds at the lowest power
        let b = blob(n, 3e38, ActionMode::Absolute);
        let mut pilot = Pilot::new(Kernel::from_bytes(&b).unwrap(), &s).unwrap();
        env.reset(4);
        pilot.reset(&env);
        let mut obs = [0.0f32; OBS_MAX + 3];
        let mut scratch = crate::kernel::KernelScratch::new();
        let d = pilot.decide(&env, &mut obs, |k, o| k.act(o, &mut scratch));
        assert_eq!(d.action, SAFE_ACTION);
        assert_eq!(d.refused, Some(KernelError::NonFiniteOutput));
        // an observation buffer too short: refused, not overrun
        let mut short = [0.0f32; 5];
        let d = pilot.decide(&env, &mut short, |k, o| k.act(o, &mut scratch));
        assert!(matches!(
            d.refused,
            Some(KernelError::ObservationLength { .. })
        ));
        // a non-finite output of the closure: refused
        let d = pilot.decide(&env, &mut obs, |_, _| Ok([f32::NAN, 0.0, 0.0]));
        assert_eq!(d.refused, Some(KernelError::NonFiniteOutput));
        assert_eq!(d.action, SAFE_ACTION);
    }

    #[test]
    fn a_refused_slot_gives_the_planner_its_own_dwell_back() {
        // a dwell blob whose output asks for 4x the leave fraction (u3 = 1,
        // from the bias), then one refused slot
        let s = scenario(MotionMode::Copter);
        let n = s.observation_len() as u16;
        let mut env = Env::new(s.clone()).unwrap();
        let inputs = usize::from(n + 3);
        let mut params = vec![0.0f32; crate::weights::param_count(&[n + 3, 4, 6])];
        // the third mean's bias (after the first layer, the last layer's
        // 6 x 4 weights and two biases): u3 = tanh(20) = 1 to f32
        params[(inputs + 1) * 4 + 24 + 2] = 20.0;
        let b = blob_of(n + 3, &params, ActionMode::ResidualDwell { rho: 0.3 });
        let mut pilot = Pilot::new(Kernel::from_bytes(&b).unwrap(), &s).unwrap();
        env.reset(5);
        pilot.reset(&env);
        let own = pilot.residual().unwrap().planner().leave_fraction();
        let mut obs = [0.0f32; OBS_MAX + 3];
        let mut scratch = crate::kernel::KernelScratch::new();
        let d = pilot.decide(&env, &mut obs, |k, o| k.act(o, &mut scratch));
        assert_eq!(d.refused, None);
        let leave = |p: &Pilot| p.residual().unwrap().planner().leave_fraction();
        assert!(
            (leave(&pilot) - 4.0 * own).abs() < 1e-5 * own,
            "{} vs {own}",
            leave(&pilot)
        );
        let d = pilot.decide(&env, &mut obs, |_, _| Ok([0.0, f32::INFINITY, 0.0]));
        assert_eq!(d.refused, Some(KernelError::NonFiniteOutput));
        assert_eq!(leave(&pilot), own);
    }

    #[test]
    fn the_action_is_the_clipped_sum() {
        let s = Scenario::default();
        let env = Env::new(s.clone()).unwrap();
        let mut r = Residual::new(0.5, &s);
        r.reset(&env);
        r.base = [0.8, -0.2, 1.0];
        // 0.8 + 0.5 = 1.3 -> 1; -0.2 - 0.5 = -0.7; 1 - 0.5 = 0.5
        assert_eq!(r.action(&env, [1.0, -1.0, -1.0]), [1.0, -0.7, 0.5]);
        assert_eq!(r.action(&env, [0.0; 3]), [0.8, -0.2, 1.0]);
        // a learned dwell keeps the planner's power and sets its dwell:
        // 4^{-1/2} = 1/2 of the leave fraction
        assert_eq!(
            flown(
                ActionMode::ResidualDwell { rho: 0.5 },
                r.base,
                [1.0, -1.0, -1.0]
            ),
            Some([1.0, -0.7, 1.0])
        );
        assert_eq!(flown(ActionMode::Absolute, r.base, [1.0; 3]), None);
        let mut d = Residual::with_dwell(0.5, &s);
        d.reset(&env);
        d.base = r.base;
        let leave = d.planner().leave_fraction();
        // the UAV starts at (100, 100), inside the fence on every side
        assert_eq!(d.action(&env, [1.0, -1.0, -0.5]), [1.0, -0.7, 1.0]);
        assert_eq!(d.planner().leave_fraction(), 0.5 * leave);
        d.action(&env, [0.0, 0.0, 1.0]);
        assert_eq!(d.planner().leave_fraction(), 4.0 * leave);
        assert_eq!(dwell_scale(0.0), 1.0);
        assert_eq!(dwell_scale(-7.0), 0.25);
        let mut buf = [0.0f32; OBS_MAX + 3];
        let n = r.observe(&env, &mut buf).unwrap();
        assert_eq!(n, s.observation_len() + 3);
        assert_eq!(&buf[n - 3..n], &[0.8, -0.2, 1.0]);
        let mut short = vec![0.0f32; s.observation_len()];
        assert!(r.observe(&env, &mut short).is_err());
    }

    #[test]
    fn the_fence_holds_a_correction_inside_the_area_and_the_planners_move() {
        // the UAV 5 m from the west edge: a full westward correction
        // (-20 m) stops 1 cm inside; eastward and the planner's own move
        // pass unchanged
        let s = Scenario {
            uav_start_m: [5.0, 200.0],
            ..Scenario::default()
        };
        let mut env = Env::new(s.clone()).unwrap();
        env.reset(0);
        let a = fence(&env, [0.0, 0.0, 1.0], [-1.0, 0.5, 1.0]);
        assert_eq!(a[0], (FENCE_MARGIN_M - 5.0) / 20.0);
        assert_eq!(&a[1..], &[0.5, 1.0]);
        assert_eq!(
            fence(&env, [0.0, 0.0, 1.0], [1.0, 0.5, 0.2]),
            [1.0, 0.5, 0.2]
        );
        assert_eq!(
            fence(&env, [-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]),
            [-1.0, 0.0, 1.0]
        );
        // the moved position is inside: no border slot
        env.step(a).unwrap();
        assert!(!env.last_slot().border_hit);
        assert!(env.position()[0] > 0.0);
        // an area narrower than the two margins: no panic; no room for a
        // correction, the planner's own move (here: hold) is what flies
        let narrow = Scenario {
            area_width_m: 0.015,
            uav_start_m: [0.007, 200.0],
            ..Scenario::default()
        };
        let mut env = Env::new(narrow).unwrap();
        env.reset(0);
        let a = fence(&env, [0.0, 0.0, 1.0], [1.0, 0.0, 1.0]);
        assert_eq!(a[0], 0.0);
    }

    #[test]
    fn a_learned_dwell_flies_the_planner_at_zero_and_never_touches_the_border() {
        for motion in [MotionMode::Ideal, MotionMode::Copter] {
            let s = scenario(motion);
            let n = s.observation_len() as u16 + 3;
            let mut env = Env::new(s.clone()).unwrap();
            // zero outputs: the planner, to the bit
            let b = blob(n, 0.0, ActionMode::ResidualDwell { rho: 0.3 });
            let mut pilot = Pilot::new(Kernel::from_bytes(&b).unwrap(), &s).unwrap();
            assert_eq!(
                pilot.residual().map(Residual::mode),
                Some(ActionMode::ResidualDwell { rho: 0.3 })
            );
            let (got, refused) = fly(&mut pilot, &mut env, 3);
            assert_eq!(refused, 0);
            assert_eq!(got, planner_data(&mut env, 3), "{motion:?}");
            // a constant push south-west at full scale: a plain residual
            // pays border slots, the fenced one none
            let push = |pilot: &mut Pilot<'_>, env: &mut Env| {
                env.reset(3);
                pilot.reset(env);
                let mut obs = [0.0f32; OBS_MAX + 3];
                while !env.is_done() {
                    let d = pilot.decide(env, &mut obs, |_, _| Ok([-1.0, -1.0, 0.0]));
                    env.step(d.action).unwrap();
                }
                env.metrics().border_slots
            };
            let plain = blob(n, 0.0, ActionMode::Residual { rho: 2.0 });
            let mut p = Pilot::new(Kernel::from_bytes(&plain).unwrap(), &s).unwrap();
            assert!(push(&mut p, &mut env) > 0, "{motion:?}");
            let fenced = blob(n, 0.0, ActionMode::ResidualDwell { rho: 2.0 });
            let mut p = Pilot::new(Kernel::from_bytes(&fenced).unwrap(), &s).unwrap();
            assert_eq!(push(&mut p, &mut env), 0, "{motion:?}");
        }
    }

    #[test]
    fn a_blob_for_another_mode_is_refused_by_name() {
        let s = scenario(MotionMode::Copter);
        let n = s.observation_len() as u16;
        // a residual's width read as absolute, and the other way round
        for (dim, action) in [
            (n + 3, ActionMode::Absolute),
            (n, ActionMode::Residual { rho: 0.3 }),
            (n, ActionMode::ResidualDwell { rho: 0.3 }),
        ] {
            let b = blob(dim, 0.0, action);
            let e = Pilot::new(Kernel::from_bytes(&b).unwrap(), &s).unwrap_err();
            assert_eq!(e.action, action);
            assert_eq!(e.scenario_dim, usize::from(n));
        }
        let b = blob(n, 0.0, ActionMode::Residual { rho: 0.3 });
        let e = Pilot::new(Kernel::from_bytes(&b).unwrap(), &s).unwrap_err();
        assert_eq!(
            std::string::ToString::to_string(&e),
            "policy (a residual of rho 0.3 on the planner) takes Operator observations of 84 \
             values and the planner's 3-value action; the scenario gives Operator with 87"
        );
    }
}
