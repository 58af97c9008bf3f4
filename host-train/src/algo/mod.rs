//! The learning algorithms, one file each, readable top to bottom.
//!
//! - [`sac`]: SAC (Haarnoja et al. 2018) with the three SAC-PPV switches:
//!   PFAM in the actor, PER, and value-based reward centering (VRC);
//! - [`td3`]: TD3 (Fujimoto et al. 2018);
//! - [`tqc`]: TQC (Kuznetsov et al. 2020);
//! - [`ppo`]: PPO (Schulman et al. 2017), on-policy;
//! - [`common`]: the pieces several of them use.

pub mod common;
pub mod ppo;
pub mod sac;
pub mod td3;
pub mod tqc;

/// Which algorithm (the names of `config.toml`'s `algo` key).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// SAC with the switches in [`sac::SacConfig`] and `TrainConfig::per`.
    Sac,
    /// TD3.
    Td3,
    /// TQC.
    Tqc,
    /// PPO.
    Ppo,
}

impl Algo {
    /// The name of the algorithm's table in `config.toml`.
    pub fn table(self) -> &'static str {
        match self {
            Algo::Sac => "sac",
            Algo::Td3 => "td3",
            Algo::Tqc => "tqc",
            Algo::Ppo => "ppo",
        }
    }
}

/// The algorithm with its own settings: a run carries the settings of the
/// algorithm it trains and no other.
#[derive(Clone, Debug, PartialEq)]
pub enum AlgoConfig {
    /// SAC, and SAC-PPV with its switches on.
    Sac(sac::SacConfig),
    /// TD3.
    Td3(td3::Td3Config),
    /// TQC.
    Tqc(tqc::TqcConfig),
    /// PPO.
    Ppo(ppo::PpoConfig),
}

impl AlgoConfig {
    /// Which algorithm.
    pub fn algo(&self) -> Algo {
        match self {
            AlgoConfig::Sac(_) => Algo::Sac,
            AlgoConfig::Td3(_) => Algo::Td3,
            AlgoConfig::Tqc(_) => Algo::Tqc,
            AlgoConfig::Ppo(_) => Algo::Ppo,
        }
    }

    /// The algorithm's defaults.
    pub fn default_for(algo: Algo) -> AlgoConfig {
        match algo {
            Algo::Sac => AlgoConfig::Sac(sac::SacConfig::default()),
            Algo::Td3 => AlgoConfig::Td3(td3::Td3Config::default()),
            Algo::Tqc => AlgoConfig::Tqc(tqc::TqcConfig::default()),
            Algo::Ppo => AlgoConfig::Ppo(ppo::PpoConfig::default()),
        }
    }

    /// The SAC settings, when the algorithm is SAC.
    pub fn sac(&self) -> Option<&sac::SacConfig> {
        match self {
            AlgoConfig::Sac(c) => Some(c),
            _ => None,
        }
    }

    /// [`AlgoConfig::sac`], mutable.
    pub fn sac_mut(&mut self) -> Option<&mut sac::SacConfig> {
        match self {
            AlgoConfig::Sac(c) => Some(c),
            _ => None,
        }
    }

    /// The discount (per step).
    pub fn gamma(&self) -> f64 {
        match self {
            AlgoConfig::Sac(c) => c.gamma,
            AlgoConfig::Td3(c) => c.gamma,
            AlgoConfig::Tqc(c) => c.gamma,
            AlgoConfig::Ppo(c) => c.gamma,
        }
    }

    /// Hidden widths.
    pub fn hidden(&self) -> &[usize] {
        match self {
            AlgoConfig::Sac(c) => &c.hidden,
            AlgoConfig::Td3(c) => &c.hidden,
            AlgoConfig::Tqc(c) => &c.hidden,
            AlgoConfig::Ppo(c) => &c.hidden,
        }
    }

    /// Sets the hidden widths.
    pub fn set_hidden(&mut self, h: Vec<usize>) {
        match self {
            AlgoConfig::Sac(c) => c.hidden = h,
            AlgoConfig::Td3(c) => c.hidden = h,
            AlgoConfig::Tqc(c) => c.hidden = h,
            AlgoConfig::Ppo(c) => c.hidden = h,
        }
    }

    /// Checks every field of the algorithm's settings.
    pub fn validate(&self) -> Result<(), common::ConfigError> {
        match self {
            AlgoConfig::Sac(c) => c.validate(),
            AlgoConfig::Td3(c) => c.validate(),
            AlgoConfig::Tqc(c) => c.validate(),
            AlgoConfig::Ppo(c) => c.validate(),
        }
    }
}

#[cfg(test)]
pub(crate) mod toy {
    //! The toy task every off-policy algorithm must clear, and a central
    //! difference helper.

    use aerocharge_core::rng::{self, Rng};

    use crate::replay::{Batch, ReplayBuffer};

    /// What the toy harness needs of an agent.
    pub trait ToyAgent {
        /// An exploring action.
        fn explore(&mut self, o: &[f32], r: &mut Rng) -> Vec<f32>;
        /// One update on a minibatch.
        fn learn(&mut self, b: &Batch, r: &mut Rng);
        /// The deterministic action.
        fn greedy(&mut self, o: &[f32]) -> Vec<f32>;
    }

    /// A point in [-1, 1]^2 steered to the origin: `p' = clip(p + 0.2 a)`,
    /// `r = -|p'|`, 25 steps from a uniform start. Uniform random actions
    /// score about -17; flying straight in scores about -2.
    pub struct Point {
        pub p: [f32; 2],
        t: usize,
    }

    impl Point {
        pub fn reset(r: &mut Rng) -> Point {
            Point {
                p: [2.0 * rng::uniform(r) - 1.0, 2.0 * rng::uniform(r) - 1.0],
                t: 0,
            }
        }
        pub fn step(&mut self, a: &[f32]) -> (f32, bool) {
            for k in 0..2 {
                self.p[k] = (self.p[k] + 0.2 * a[k].clamp(-1.0, 1.0)).clamp(-1.0, 1.0);
            }
            self.t += 1;
            (-(self.p[0].hypot(self.p[1])), self.t == 25)
        }
    }

    /// Trains `agent` for `steps` (uniform actions for the first `warmup`,
    /// one update per step after), then returns its mean deterministic
    /// return over 20 episodes.
    pub fn point_task_return(
        agent: &mut impl ToyAgent,
        r: &mut Rng,
        steps: usize,
        warmup: usize,
    ) -> f32 {
        let mut buf = ReplayBuffer::new(2, 2, 100_000);
        let mut batch = Batch::default();
        let mut env = Point::reset(r);
        for step in 0..steps {
            let o = env.p;
            let a: Vec<f32> = if step < warmup {
                vec![2.0 * rng::uniform(r) - 1.0, 2.0 * rng::uniform(r) - 1.0]
            } else {
                agent.explore(&o, r)
            };
            let (rew, end) = env.step(&a);
            buf.push(&o, &a, rew, &env.p, false, false);
            if end {
                env = Point::reset(r);
            }
            if step >= warmup {
                buf.sample(r, 64, &mut batch);
                agent.learn(&batch, r);
            }
        }
        let mut total = 0.0;
        for _ in 0..20 {
            let mut e = Point::reset(r);
            loop {
                let a = agent.greedy(&e.p);
                let (rew, end) = e.step(&a);
                total += rew;
                if end {
                    break;
                }
            }
        }
        total / 20.0
    }

    /// `(f(x + h) - f(x - h)) / 2h` at coordinate `i`, `h = 1e-6`.
    pub fn fd_param(x: &mut [f64], i: usize, mut f: impl FnMut(&[f64]) -> f64) -> f64 {
        let h = 1e-6;
        let x0 = x[i];
        x[i] = x0 + h;
        let fp = f(x);
        x[i] = x0 - h;
        let fm = f(x);
        x[i] = x0;
        (fp - fm) / (2.0 * h)
    }
}

use aerocharge_core::rng::Rng;
use aerocharge_core::weights::Head;
use serde::{Deserialize, Serialize};

use crate::nn::mlp::Mlp;
use crate::replay::Batch;

/// The off-policy learners behind one interface, for the training loop.
#[derive(Clone, Debug)]
pub enum Learner {
    /// SAC / SAC-PPV.
    Sac(Box<sac::Sac<f32>>),
    /// TD3.
    Td3(Box<td3::Td3<f32>>),
    /// TQC.
    Tqc(Box<tqc::Tqc<f32>>),
    /// PPO (on-policy: the training loop drives it through rollouts).
    Ppo(Box<ppo::Ppo<f32>>),
}

/// A learner's checkpointable state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum LearnerState {
    /// SAC's.
    Sac(sac::SacState<f32>),
    /// TD3's.
    Td3(td3::Td3State<f32>),
    /// TQC's.
    Tqc(tqc::TqcState<f32>),
    /// PPO's.
    Ppo(ppo::PpoState<f32>),
}

/// What the training loop logs of an update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stats {
    /// The critics' loss.
    pub critic_loss: f64,
    /// Mean `log pi(a~|s)` of the fresh actions (SAC; NaN where the
    /// algorithm has no stochastic actor update).
    pub log_prob: f64,
}

impl Learner {
    /// Rebuilds a learner from its state and its algorithm's settings;
    /// `None` when the two are of different algorithms.
    pub fn from_state(
        st: LearnerState,
        cfg: AlgoConfig,
        obs_dim: usize,
        parallel: bool,
    ) -> Option<Learner> {
        Some(match (st, cfg) {
            (LearnerState::Ppo(s), AlgoConfig::Ppo(c)) => {
                Learner::Ppo(Box::new(ppo::Ppo::from_state(c, s, obs_dim, 3)))
            }
            (LearnerState::Sac(s), AlgoConfig::Sac(c)) => {
                let mut l = sac::Sac::from_state(c, s, obs_dim, 3);
                l.set_parallel(parallel);
                Learner::Sac(Box::new(l))
            }
            (LearnerState::Td3(s), AlgoConfig::Td3(c)) => {
                let mut l = td3::Td3::from_state(c, s, obs_dim, 3);
                l.set_parallel(parallel);
                Learner::Td3(Box::new(l))
            }
            (LearnerState::Tqc(s), AlgoConfig::Tqc(c)) => {
                Learner::Tqc(Box::new(tqc::Tqc::from_state(c, s, obs_dim, 3)))
            }
            _ => return None,
        })
    }

    /// The state to checkpoint.
    pub fn state(&self) -> LearnerState {
        match self {
            Learner::Sac(l) => LearnerState::Sac(l.st.clone()),
            Learner::Td3(l) => LearnerState::Td3(l.st.clone()),
            Learner::Tqc(l) => LearnerState::Tqc(l.st.clone()),
            Learner::Ppo(l) => LearnerState::Ppo(l.st.clone()),
        }
    }

    /// An exploring action.
    pub fn act(&mut self, obs: &[f32], rng: &mut Rng) -> [f32; 3] {
        let a = match self {
            Learner::Sac(l) => l.act(obs, rng),
            Learner::Td3(l) => l.act(obs, rng),
            Learner::Tqc(l) => l.act(obs, rng),
            Learner::Ppo(l) => return l.act(obs, rng).0,
        };
        [a[0], a[1], a[2]]
    }

    /// One off-policy update; `None` for PPO, which learns from rollouts.
    pub fn update(&mut self, b: &Batch, rng: &mut Rng) -> Option<Stats> {
        let (critic_loss, log_prob) = match self {
            Learner::Sac(l) => {
                let s = l.update(b, rng);
                (s.critic_loss, s.log_prob)
            }
            Learner::Td3(l) => (l.update(b, rng).0, f64::NAN),
            Learner::Tqc(l) => (l.update(b, rng).0, f64::NAN),
            Learner::Ppo(_) => return None,
        };
        Some(Stats {
            critic_loss,
            log_prob,
        })
    }

    /// TD errors of the last update, for PER (SAC and TD3).
    pub fn td_errors(&self) -> Option<&[f32]> {
        match self {
            Learner::Sac(l) => Some(l.td_errors()),
            Learner::Td3(l) => Some(l.td_errors()),
            Learner::Tqc(_) | Learner::Ppo(_) => None,
        }
    }

    /// The actor and the head to export it with.
    pub fn actor(&self) -> (&Mlp<f32>, Head) {
        match self {
            Learner::Sac(l) => (&l.st.actor, Head::Gaussian),
            Learner::Td3(l) => (&l.st.actor, Head::Deterministic),
            Learner::Tqc(l) => (&l.st.actor, Head::Gaussian),
            Learner::Ppo(l) => (&l.st.actor, Head::Gaussian),
        }
    }

    /// The entropy temperature (0 for TD3).
    pub fn temperature(&self) -> f64 {
        match self {
            Learner::Sac(l) => l.alpha() as f64,
            Learner::Td3(_) | Learner::Ppo(_) => 0.0,
            Learner::Tqc(l) => l.alpha() as f64,
        }
    }

    /// VRC's `r_bar` (0 where it does not apply).
    pub fn r_bar(&self) -> f64 {
        match self {
            Learner::Sac(l) => l.st.r_bar,
            _ => 0.0,
        }
    }
}
