//! # aerocharge-firmware-sim
//!
//! The trained policy running as flight-controller firmware would run it:
//! one control step per slot at a fixed rate, all state in fixed-size
//! structures (no heap), and deadline accounting: every step is timed
//! against its budget, and a step that overruns is counted and reported,
//! never silently absorbed.
//!
//! The crate is `no_std` and builds for the host and for
//! `thumbv7em-none-eabihf`; the Cortex-M4F image in `firmware-sim/image`
//! runs it under QEMU (`mps2-an386`), and the host runs the very same code in
//! its tests, so the two can be compared number for number.
//!
//! Time comes from a [`Clock`]: SysTick on the microcontroller, a monotonic
//! clock or a scripted one on the host.
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

use core::marker::PhantomData;

use aerocharge_core::kernel::{Kernel, KernelScratch};
use aerocharge_core::ops::{KernelMath, Math};
use aerocharge_core::residual::Pilot;
use aerocharge_core::weights::{FitError, WeightError};
use aerocharge_core::{Env, EnvError, EpisodeMetrics, Scenario, ScenarioError, OBS_MAX};

/// A monotonic tick source.
pub trait Clock {
    /// Ticks since an arbitrary origin; never decreases.
    fn now(&mut self) -> u64;
    /// Waits until `deadline` (ticks). The default returns at once: a
    /// simulation skips idle time; a real loop would sleep (WFI) here.
    fn wait_until(&mut self, deadline: u64) {
        let _ = deadline;
    }
}

/// Why the firmware refused to start or stopped.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FirmwareError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The weights are invalid.
    #[error(transparent)]
    Weights(#[from] WeightError),
    /// The weights were trained for another observation layout or size.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// The environment refused a step.
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// Deadline accounting of the loop so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopStats {
    /// Steps run.
    pub steps: u32,
    /// Steps whose work took longer than the budget.
    pub overruns: u32,
    /// Longest step, ticks.
    pub max_ticks: u64,
    /// All steps' work, ticks.
    pub total_ticks: u64,
    /// Observations the kernel refused (the step flew
    /// [`aerocharge_core::ops::SAFE_ACTION`], or under a residual blob the
    /// planner's own action).
    pub refused: u32,
}

/// The control loop: environment (standing in for the vehicle and the
/// sensors), kernel, and the accounting. Fixed size; the weights are
/// borrowed (from flash on the microcontroller), float or int8 alike, and
/// flown as their header says: the network's action, or its correction on
/// the planner ([`aerocharge_core::residual`]), which then runs here too.
/// `M` is the kernel's `exp` and `tanh`: by default core's
/// [`Math`] (core's own `exp` and libm's `tanh`, `ops::Horner`; micromath's
/// with the `fast-math` feature, which the firmware image leaves off).
pub struct Controller<'w, M: KernelMath = Math> {
    math: PhantomData<M>,
    env: Env,
    pilot: Pilot<'w>,
    scratch: KernelScratch,
    /// The observation, and a residual's planner action after it.
    obs: [f32; OBS_MAX + 3],
    period: u64,
    budget: u64,
    stats: LoopStats,
}

impl<'w> Controller<'w> {
    /// Checks the scenario and the weights, a float (`ACPW`) or int8
    /// (`ACQ8`) blob, and that they fit each other.
    /// `period` is the slot length in ticks, `budget` the work allowed per
    /// step (`budget <= period` on a real loop).
    pub fn new(
        scenario: Scenario,
        weights: &'w [u8],
        period: u64,
        budget: u64,
    ) -> Result<Self, FirmwareError> {
        Controller::new_in(scenario, weights, period, budget)
    }
}

impl<'w, M: KernelMath> Controller<'w, M> {
    /// [`Controller::new`] with the kernel's `exp` and `tanh` from `M`
    /// (`Controller::<Fast>::new_in`): how the host reproduces the
    /// firmware's own runs whatever its own features.
    pub fn new_in(
        scenario: Scenario,
        weights: &'w [u8],
        period: u64,
        budget: u64,
    ) -> Result<Self, FirmwareError> {
        scenario.validate()?;
        let pilot = Pilot::new(Kernel::from_bytes(weights)?, &scenario)?;
        Ok(Controller {
            math: PhantomData,
            env: Env::new(scenario)?,
            pilot,
            scratch: KernelScratch::new(),
            obs: [0.0; OBS_MAX + 3],
            period,
            budget,
            stats: LoopStats::default(),
        })
    }

    /// Starts an episode with `seed` and clears the accounting.
    pub fn reset(&mut self, seed: u64) {
        self.env.reset(seed);
        self.pilot.reset(&self.env);
        self.stats = LoopStats::default();
    }

    /// The action for the current state: the kernel's (over the planner's
    /// for a residual blob), or the fallback, counted, if it refuses the
    /// observation.
    fn decide(&mut self) -> [f32; 3] {
        let scratch = &mut self.scratch;
        let d = self
            .pilot
            .decide(&self.env, &mut self.obs, |k, o| k.act_in::<M>(o, scratch));
        self.stats.refused += d.refused.is_some() as u32;
        d.action
    }

    /// One slot: read the state, decide, act; time the work, account for
    /// an overrun, then wait for the next slot boundary. Returns true when
    /// the episode is over.
    pub fn step<C: Clock>(&mut self, clock: &mut C) -> Result<bool, FirmwareError> {
        let start = clock.now();
        let u = self.decide();
        let out = self.env.step(u)?;
        let took = clock.now().saturating_sub(start);
        let s = &mut self.stats;
        s.steps += 1;
        s.total_ticks += took;
        s.max_ticks = s.max_ticks.max(took);
        if took > self.budget {
            s.overruns += 1;
        }
        clock.wait_until(start + self.period);
        Ok(out.done)
    }

    /// Runs the episode to its end from `reset(seed)`.
    pub fn run_episode<C: Clock>(
        &mut self,
        seed: u64,
        clock: &mut C,
    ) -> Result<EpisodeMetrics, FirmwareError> {
        self.reset(seed);
        while !self.step(clock)? {}
        Ok(*self.env.metrics())
    }

    /// The accounting so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// The environment (metrics, last slot).
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// The kernel (float or int8, by the blob's magic).
    pub fn kernel(&self) -> &Kernel<'w> {
        self.pilot.kernel()
    }

    /// What flies the blob: the kernel, and the planner under it for a
    /// residual.
    pub fn pilot(&self) -> &Pilot<'w> {
        &self.pilot
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use aerocharge_core::planner::Planner;
    use aerocharge_core::weights::{
        encode, param_count, ActionMode, Head, Header, FORMAT_VERSION, MAGIC,
    };
    use aerocharge_core::MotionMode;
    use aerocharge_core::ObservationMode;
    use std::vec::Vec;

    /// A 42-8-6 policy with parameters `0.05 sin(k)`.
    fn blob(obs_dim: u16) -> Vec<u8> {
        blob_as(obs_dim, ObservationMode::Paper, 0.05, ActionMode::Absolute)
    }

    /// An `obs_dim`-8-6 policy for `mode` with parameters `scale sin(k)`,
    /// flown as `action` says.
    fn blob_as(obs_dim: u16, mode: ObservationMode, scale: f32, action: ActionMode) -> Vec<u8> {
        let mut sizes = heapless::Vec::new();
        for s in [obs_dim, 8, 6] {
            sizes.push(s).unwrap();
        }
        let h = Header {
            magic: MAGIC,
            version: FORMAT_VERSION,
            observation: mode,
            obs_dim,
            action_dim: 3,
            head: Head::Gaussian,
            sizes,
            pfam_mask: 1,
            pfam_lambda: 1e-4,
            checksum: 0,
            action,
        };
        let p: Vec<u8> = (0..param_count(&h.sizes))
            .flat_map(|k| (scale * (k as f32).sin()).to_le_bytes())
            .collect();
        let mut out = std::vec![0u8; p.len() + 128];
        let n = encode(&h, &p, &mut out).unwrap();
        out.truncate(n);
        out
    }

    /// A clock whose every `now()` returns the next scripted value.
    struct Scripted<'a> {
        times: &'a [u64],
        i: usize,
        waited: Vec<u64>,
    }

    impl Clock for Scripted<'_> {
        fn now(&mut self) -> u64 {
            let t = self.times[self.i.min(self.times.len() - 1)];
            self.i += 1;
            t
        }
        fn wait_until(&mut self, deadline: u64) {
            self.waited.push(deadline);
        }
    }

    #[test]
    fn overruns_are_counted_not_absorbed() {
        let b = blob(42);
        let sc = Scenario {
            slots: 3,
            ..Scenario::default()
        };
        let mut c = Controller::new(sc, &b, 100, 50).unwrap();
        c.reset(1);
        // three steps taking 40, 70 and 50 ticks: one overrun (70 > 50)
        let mut clock = Scripted {
            times: &[0, 40, 100, 170, 200, 250],
            i: 0,
            waited: Vec::new(),
        };
        assert!(!c.step(&mut clock).unwrap());
        assert!(!c.step(&mut clock).unwrap());
        assert!(c.step(&mut clock).unwrap());
        let s = *c.stats();
        assert_eq!(
            (s.steps, s.overruns, s.max_ticks, s.total_ticks),
            (3, 1, 70, 160)
        );
        assert_eq!(clock.waited, [100, 200, 300]);
        assert_eq!(s.refused, 0);
        // the episode is over: a further step is an error, not a panic
        assert!(matches!(
            c.step(&mut clock),
            Err(FirmwareError::Env(EnvError::EpisodeOver))
        ));
    }

    #[test]
    fn same_episode_as_the_env_with_the_kernel() {
        let b = blob(42);
        let mut c = Controller::new(Scenario::default(), &b, 1, 1).unwrap();
        let mut clock = Scripted {
            times: &[0],
            i: 0,
            waited: Vec::new(),
        };
        let m = c.run_episode(9, &mut clock).unwrap();
        // the same loop by hand
        let net = aerocharge_core::policy::PolicyNet::from_bytes(&b).unwrap();
        let mut env = Env::new(Scenario::default()).unwrap();
        env.reset(9);
        let (mut obs, mut s) = ([0.0f32; OBS_MAX], aerocharge_core::policy::Scratch::new());
        while !env.is_done() {
            let n = env.observe(&mut obs).unwrap();
            env.step(net.act(&obs[..n], &mut s).unwrap()).unwrap();
        }
        assert_eq!(&m, env.metrics());
        assert_eq!(c.stats().steps, 200);
    }

    /// A 42-8-6 int8 policy: per layer, `n_out` scales and biases (`f32`),
    /// then the `i8` weights padded to 4 bytes (`core/src/qpolicy.rs`).
    fn blob_q8() -> Vec<u8> {
        let (sizes, mut p) = ([42usize, 8, 6], Vec::new());
        for w in sizes.windows(2) {
            let (ni, no) = (w[0], w[1]);
            for o in 0..no {
                p.extend_from_slice(&(0.002 * (o + 1) as f32).to_le_bytes());
            }
            for o in 0..no {
                p.extend_from_slice(&(0.01 * o as f32 - 0.02).to_le_bytes());
            }
            let q: Vec<u8> = (0..ni * no)
                .map(|k| ((k * 37 % 255) as i32 - 127) as i8 as u8)
                .collect();
            p.extend_from_slice(&q);
            p.resize(p.len().next_multiple_of(4), 0);
        }
        let mut h = {
            let f = blob(42);
            aerocharge_core::policy::PolicyNet::from_bytes(&f)
                .unwrap()
                .header()
                .clone()
        };
        h.magic = aerocharge_core::qpolicy::Q8_MAGIC;
        let mut out = std::vec![0u8; p.len() + 256];
        let n = aerocharge_core::qpolicy::encode_q8(&h, &p, &mut out).unwrap();
        out.truncate(n);
        out
    }

    #[test]
    fn flies_an_int8_blob_as_its_own_kernel_would() {
        let b = blob_q8();
        let mut c = Controller::new(Scenario::default(), &b, 1, 1).unwrap();
        assert!(c.kernel().is_q8());
        let mut clock = Scripted {
            times: &[0],
            i: 0,
            waited: Vec::new(),
        };
        let m = c.run_episode(9, &mut clock).unwrap();
        // the same loop by hand, through the int8 kernel itself
        let net = aerocharge_core::qpolicy::QPolicyNet::from_bytes(&b).unwrap();
        let mut env = Env::new(Scenario::default()).unwrap();
        env.reset(9);
        let mut obs = [0.0f32; OBS_MAX];
        let mut s = aerocharge_core::qpolicy::QScratch::new();
        while !env.is_done() {
            let n = env.observe(&mut obs).unwrap();
            env.step(net.act(&obs[..n], &mut s).unwrap()).unwrap();
        }
        assert_eq!(&m, env.metrics());
        assert_eq!((c.stats().steps, c.stats().refused), (200, 0));
    }

    #[test]
    fn refuses_mismatched_or_bad_weights() {
        let b = blob(10);
        assert!(matches!(
            Controller::new(Scenario::default(), &b, 1, 1),
            Err(FirmwareError::Fit(FitError {
                policy_dim: 10,
                scenario_dim: 42,
                ..
            }))
        ));
        let b = blob(42);
        assert!(matches!(
            Controller::new(Scenario::default(), &b[..b.len() - 1], 1, 1),
            Err(FirmwareError::Weights(WeightError::Truncated))
        ));
        let bad = Scenario {
            n_sensors: 0,
            ..Scenario::default()
        };
        assert!(matches!(
            Controller::new(bad, &b, 1, 1),
            Err(FirmwareError::Scenario(_))
        ));
    }

    /// A clock at 0: no accounting, only the episode.
    struct Zero;

    impl Clock for Zero {
        fn now(&mut self) -> u64 {
            0
        }
    }

    #[test]
    fn a_residual_blob_flies_its_correction_on_the_planner() {
        // the planner runs in the loop: a zero correction flies it exactly,
        // a non-zero one flies clip(b + rho u), on its own route
        let sc = Scenario {
            observation: ObservationMode::Operator,
            motion: MotionMode::Copter,
            slots: 80,
            ..Scenario::default()
        };
        let n = sc.observation_len() as u16 + 3;
        let rho = ActionMode::Residual { rho: 0.3 };
        let mut env = Env::new(sc.clone()).unwrap();
        env.reset(6);
        let mut p = Planner::default();
        p.reset(&env);
        while !env.is_done() {
            let a = p.act(&env);
            env.step(a).unwrap();
        }
        // both residual modes: zero flies the planner, non-zero differs
        for mode in [rho, ActionMode::ResidualDwell { rho: 0.3 }] {
            let zero = blob_as(n, ObservationMode::Operator, 0.0, mode);
            let mut c = Controller::new(sc.clone(), &zero, 1, 1).unwrap();
            assert_eq!(c.pilot().residual().map(|r| r.mode()), Some(mode));
            let m = c.run_episode(6, &mut Zero).unwrap();
            assert_eq!(&m, env.metrics());
            assert_eq!(c.stats().refused, 0);
            let some = blob_as(n, ObservationMode::Operator, 0.05, mode);
            let mut c = Controller::new(sc.clone(), &some, 1, 1).unwrap();
            let m = c.run_episode(6, &mut Zero).unwrap();
            assert_ne!(m.total_data_bits, env.metrics().total_data_bits);
        }
        // a residual's width flown as a plain policy is refused by name
        let plain = blob_as(n, ObservationMode::Operator, 0.0, ActionMode::Absolute);
        assert!(matches!(
            Controller::new(sc, &plain, 1, 1),
            Err(FirmwareError::Fit(FitError {
                action: ActionMode::Absolute,
                ..
            }))
        ));
    }
}
