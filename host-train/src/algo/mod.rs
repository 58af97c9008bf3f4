//! The learning algorithms, one file each, readable top to bottom.
//!
//! - [`sac`]: SAC (Haarnoja et al. 2018) with the three SAC-PPV switches:
//!   PFAM in the actor, PER, and value-based reward centering (VRC).

pub mod ppo;
pub mod sac;
pub mod td3;
pub mod tqc;

/// Concatenates `a` (`batch x na`) and `b` (`batch x nb`) row by row into
/// `out` (`batch x (na + nb)`): the critic's `(s, a)` input.
pub fn concat_rows<T: Copy>(
    a: &[T],
    na: usize,
    b: &[T],
    nb: usize,
    batch: usize,
    out: &mut Vec<T>,
) {
    out.clear();
    for r in 0..batch {
        out.extend_from_slice(&a[r * na..(r + 1) * na]);
        out.extend_from_slice(&b[r * nb..(r + 1) * nb]);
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
            buf.push(&o, &a, rew, &env.p, false);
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

use aerocharge_core::policy::Head;
use aerocharge_core::rng::Rng;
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
    /// Rebuilds a learner from its state and configs.
    #[allow(clippy::too_many_arguments)]
    pub fn from_state(
        st: LearnerState,
        sac_cfg: &sac::SacConfig,
        td3_cfg: &td3::Td3Config,
        tqc_cfg: &tqc::TqcConfig,
        ppo_cfg: &ppo::PpoConfig,
        obs_dim: usize,
        parallel: bool,
    ) -> Learner {
        match st {
            LearnerState::Ppo(s) => Learner::Ppo(Box::new(ppo::Ppo::from_state(
                ppo_cfg.clone(),
                s,
                obs_dim,
                3,
            ))),
            LearnerState::Sac(s) => {
                let mut l = sac::Sac::from_state(sac_cfg.clone(), s, obs_dim, 3);
                l.set_parallel(parallel);
                Learner::Sac(Box::new(l))
            }
            LearnerState::Td3(s) => {
                let mut l = td3::Td3::from_state(td3_cfg.clone(), s, obs_dim, 3);
                l.set_parallel(parallel);
                Learner::Td3(Box::new(l))
            }
            LearnerState::Tqc(s) => Learner::Tqc(Box::new(tqc::Tqc::from_state(
                tqc_cfg.clone(),
                s,
                obs_dim,
                3,
            ))),
        }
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
