//! The checkpoint: everything needed to continue a run, written atomically.

use super::*;

/// Replay of either kind.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Replay {
    /// Uniform.
    Uniform(ReplayBuffer),
    /// Prioritized.
    Prioritized(PrioritizedReplay),
}

impl Replay {
    /// The transitions, whichever the sampling.
    pub fn buffer(&self) -> &ReplayBuffer {
        match self {
            Replay::Uniform(b) => b,
            Replay::Prioritized(p) => &p.buffer,
        }
    }

    pub(super) fn len(&self) -> usize {
        match self {
            Replay::Uniform(b) => b.len(),
            Replay::Prioritized(p) => p.buffer.len(),
        }
    }

    /// Stores a transition; `demo` when the warm-up's demonstrator chose `a`.
    pub(super) fn push(&mut self, o: &[f32], a: &[f32], r: f32, o2: &[f32], demo: bool) {
        match self {
            Replay::Uniform(b) => {
                b.push(o, a, r, o2, false, demo);
            }
            Replay::Prioritized(p) => p.push(o, a, r, o2, false, demo),
        }
    }
}

/// Checkpoint format version (4: the config's `demo_share`; 5: its `residual`).
pub(super) const CHECKPOINT_VERSION: u32 = 5;

/// The best periodic evaluation so far (by mean `f1`), kept as
/// `policy-best.bin` and described by `best.json`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BestEval {
    /// Episodes trained when it was taken (1-based count).
    pub episodes: usize,
    /// Environment steps when it was taken.
    pub steps: u64,
    /// Mean `f1` over the evaluation episodes, bit.
    pub f1_mean: f64,
    /// 95 % CI half-width of that mean.
    pub f1_ci95: f64,
    /// Mean `f1 / f2`, bit/J.
    pub f1_over_f2_mean: f64,
}

/// Everything needed to continue a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    pub(super) version: u32,
    /// The run's config.
    pub config: TrainConfig,
    /// The run's scenario.
    pub scenario: Scenario,
    /// Episodes completed.
    pub episodes_done: usize,
    /// Environment steps so far.
    pub steps: u64,
    /// Wall seconds so far.
    pub wall_s: f64,
    /// The learner.
    pub learner: LearnerState,
    /// The replay buffer.
    pub replay: Replay,
    /// The run's RNG (actions, minibatches).
    pub rng: Rng,
    /// PPO's rollout in progress (empty for the off-policy learners).
    pub rollout: Rollout,
    /// The best evaluation so far.
    pub best: Option<BestEval>,
    pub(super) metrics_rows: Vec<String>,
    pub(super) eval_rows: Vec<String>,
}

impl Checkpoint {
    /// Reads `dir/checkpoint.bin`, refusing another format version.
    pub fn read(dir: &Path) -> Result<Checkpoint, TrainError> {
        let path = dir.join("checkpoint.bin");
        let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
        let bad = |message: String| TrainError::Checkpoint {
            path: path.clone(),
            message,
        };
        // the version leads the encoding: read it alone first, so that an
        // older layout is named as such rather than failing to decode
        let (version, _) =
            postcard::take_from_bytes::<u32>(&bytes).map_err(|e| bad(e.to_string()))?;
        if version != CHECKPOINT_VERSION {
            return Err(bad(format!(
                "version {version}, expected {CHECKPOINT_VERSION}"
            )));
        }
        postcard::from_bytes(&bytes).map_err(|e| bad(e.to_string()))
    }
}

pub(super) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    crate::atomic::write(path, bytes).map_err(|(p, e)| io_err(&p, e))
}
