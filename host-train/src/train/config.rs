//! `TrainConfig`: the presets, the TOML file and its validation.

use super::*;

/// What acts during the first `learning_starts` steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Warmup {
    /// Uniform random actions (SAC's usual warm-up; the paper's Algorithm 1
    /// acts with the initial policy). Default.
    #[default]
    Uniform,
    /// The `tour` baseline, with each action replaced by a uniform one with
    /// probability `warmup_epsilon`: demonstrations in the replay buffer,
    /// learned from off-policy like any other transition.
    Tour,
    /// The `planner` baseline (`host-train/src/planner.rs`), likewise
    /// mixed with uniform actions: the strongest demonstrations there are.
    Planner,
}

/// Everything a training run is configured by.
///
/// In TOML (`config.toml`'s `[train]` table) the algorithm is the `algo`
/// key and its settings the table of that name (`[train.sac]`, ...); a
/// table of another algorithm is refused ([`load_train_config`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "TrainConfigFile", into = "TrainConfigFile")]
pub struct TrainConfig {
    /// Algorithm and its settings. Default SAC with PFAM and VRC on (with
    /// `per`: SAC-PPV).
    pub algo: AlgoConfig,
    /// Training episodes. Default 12000 (paper).
    pub episodes: usize,
    /// Run seed. Default 0.
    pub seed: u64,
    /// Prioritized replay. Default true.
    pub per: bool,
    /// PER's `alpha`. Default 0.6.
    pub per_alpha: f64,
    /// PER's `beta` at the start, annealed linearly to 1. Default 0.4.
    pub per_beta0: f64,
    /// PER's priority floor. Default 1e-6.
    pub per_eps: f64,
    /// Replay capacity. Default 1e6 (paper).
    pub buffer: usize,
    /// Minibatch. Default 256 (paper).
    pub batch: usize,
    /// Steps acted by the warm-up policy before learning starts. Default 5000.
    pub learning_starts: usize,
    /// The warm-up policy of the off-policy algorithms. Default `uniform`.
    pub warmup: Warmup,
    /// With `warmup = "tour"`, the probability of a uniform action instead
    /// of the tour's. Default 0.3.
    pub warmup_epsilon: f64,
    /// Once learning has started, the share of training episodes that the
    /// warm-up's demonstrator (`warmup = "tour"` or `"planner"`) takes over
    /// at a slot drawn uniformly from the episode's: the learner acts
    /// before it, the demonstrator re-plans from the state the learner left
    /// and acts the rest (with `warmup_epsilon` uniform actions), its
    /// actions marked as demonstrations. So the imitated states follow the
    /// learner's (roll-in by the learner, roll-out by the demonstrator, as
    /// in DAgger). Default 0 (demonstrations from the warm-up only).
    pub demo_share: f64,
    /// Evaluate every this many episodes. Default 50.
    pub eval_every: usize,
    /// Episodes per evaluation. Default 10.
    pub eval_episodes: usize,
    /// Checkpoint every this many episodes. Default 50.
    pub checkpoint_every: usize,
    /// Threads: 2 runs the two actor passes and the twin critics side by
    /// side (results are bit-identical to 1). Default 2.
    pub threads: usize,
    /// Factor on every reward before it is stored (replay or rollout).
    /// The environment's metrics are unscaled. Default 1 (the paper's reward).
    pub reward_scale: f64,
    /// Gradient updates per environment step once learning starts
    /// (off-policy algorithms). Default 1 (the paper's Algorithm 1).
    pub updates_per_step: usize,
    /// n-step returns (off-policy algorithms): a stored transition is
    /// `(s_t, a_t, sum_{k<n} gamma^k r_{t+k}, s_{t+n})` and the critics
    /// bootstrap with `gamma^n`; the last `n - 1` slots of an episode,
    /// which have no `s_{t+n}`, are not stored. The intermediate entropy
    /// terms are left out, as in n-step SAC implementations. Not with VRC
    /// (its centering is defined for one step) nor PPO (GAE). Default 1.
    pub n_step: usize,
    /// Where above 0, the actor learns a correction of this scale on the
    /// planner's action (`a = clip(b + rho u, -1, 1)`, the planner's `b`
    /// appended to the observation: [`crate::residual`]); the warm-up's
    /// planner demonstrations are then `u = 0`. In `(0, 2]`; default 0
    /// (the actor's output is the action).
    pub residual: f64,
}

/// [`TrainConfig`] as it is written: `algo` and one table per algorithm,
/// every key defaulted. Only the chosen algorithm's table is kept when read;
/// the others are written with their defaults (and left out of
/// `config.toml`), so a checkpoint's encoding has one fixed layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct TrainConfigFile {
    algo: Algo,
    episodes: usize,
    seed: u64,
    per: bool,
    per_alpha: f64,
    per_beta0: f64,
    per_eps: f64,
    buffer: usize,
    batch: usize,
    learning_starts: usize,
    warmup: Warmup,
    warmup_epsilon: f64,
    demo_share: f64,
    eval_every: usize,
    eval_episodes: usize,
    checkpoint_every: usize,
    threads: usize,
    reward_scale: f64,
    updates_per_step: usize,
    n_step: usize,
    residual: f64,
    sac: SacConfig,
    td3: Td3Config,
    tqc: TqcConfig,
    ppo: PpoConfig,
}

impl Default for TrainConfigFile {
    fn default() -> Self {
        TrainConfig::default().into()
    }
}

impl From<TrainConfigFile> for TrainConfig {
    fn from(f: TrainConfigFile) -> Self {
        let algo = match f.algo {
            Algo::Sac => AlgoConfig::Sac(f.sac),
            Algo::Td3 => AlgoConfig::Td3(f.td3),
            Algo::Tqc => AlgoConfig::Tqc(f.tqc),
            Algo::Ppo => AlgoConfig::Ppo(f.ppo),
        };
        TrainConfig {
            algo,
            episodes: f.episodes,
            seed: f.seed,
            per: f.per,
            per_alpha: f.per_alpha,
            per_beta0: f.per_beta0,
            per_eps: f.per_eps,
            buffer: f.buffer,
            batch: f.batch,
            learning_starts: f.learning_starts,
            warmup: f.warmup,
            warmup_epsilon: f.warmup_epsilon,
            demo_share: f.demo_share,
            eval_every: f.eval_every,
            eval_episodes: f.eval_episodes,
            checkpoint_every: f.checkpoint_every,
            threads: f.threads,
            reward_scale: f.reward_scale,
            updates_per_step: f.updates_per_step,
            n_step: f.n_step,
            residual: f.residual,
        }
    }
}

impl From<TrainConfig> for TrainConfigFile {
    fn from(c: TrainConfig) -> Self {
        let mut f = TrainConfigFile {
            algo: c.algo.algo(),
            episodes: c.episodes,
            seed: c.seed,
            per: c.per,
            per_alpha: c.per_alpha,
            per_beta0: c.per_beta0,
            per_eps: c.per_eps,
            buffer: c.buffer,
            batch: c.batch,
            learning_starts: c.learning_starts,
            warmup: c.warmup,
            warmup_epsilon: c.warmup_epsilon,
            demo_share: c.demo_share,
            eval_every: c.eval_every,
            eval_episodes: c.eval_episodes,
            checkpoint_every: c.checkpoint_every,
            threads: c.threads,
            reward_scale: c.reward_scale,
            updates_per_step: c.updates_per_step,
            n_step: c.n_step,
            residual: c.residual,
            sac: SacConfig::default(),
            td3: Td3Config::default(),
            tqc: TqcConfig::default(),
            ppo: PpoConfig::default(),
        };
        match c.algo {
            AlgoConfig::Sac(s) => f.sac = s,
            AlgoConfig::Td3(s) => f.td3 = s,
            AlgoConfig::Tqc(s) => f.tqc = s,
            AlgoConfig::Ppo(s) => f.ppo = s,
        }
        f
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            algo: AlgoConfig::Sac(SacConfig::default()),
            episodes: 12_000,
            seed: 0,
            per: true,
            per_alpha: 0.6,
            per_beta0: 0.4,
            per_eps: 1e-6,
            buffer: 1_000_000,
            batch: 256,
            learning_starts: 5_000,
            warmup: Warmup::Uniform,
            warmup_epsilon: 0.3,
            demo_share: 0.0,
            eval_every: 50,
            eval_episodes: 10,
            checkpoint_every: 50,
            threads: 2,
            reward_scale: 1.0,
            updates_per_step: 1,
            n_step: 1,
            residual: 0.0,
        }
    }
}

/// The algorithm names [`TrainConfig::preset`] takes.
pub const PRESETS: [&str; 5] = ["sac-ppv", "sac", "td3", "tqc", "ppo"];

impl TrainConfig {
    /// The paper's variants: `sac-ppv` (PFAM, PER, VRC), `sac` (none), and
    /// the baselines `td3`, `tqc`, `ppo` (without PER).
    pub fn preset(name: &str) -> Option<TrainConfig> {
        let algo = match name {
            "sac-ppv" => return Some(TrainConfig::default()),
            "sac" => AlgoConfig::Sac(SacConfig {
                pfam: false,
                vrc: false,
                ..SacConfig::default()
            }),
            "td3" => AlgoConfig::default_for(Algo::Td3),
            "tqc" => AlgoConfig::default_for(Algo::Tqc),
            "ppo" => AlgoConfig::default_for(Algo::Ppo),
            _ => return None,
        };
        Some(TrainConfig {
            algo,
            per: false,
            ..TrainConfig::default()
        })
    }

    /// The variant's name: `sac-ppv`, `sac`, `sac+pfam+per` and so on,
    /// `td3`, `tqc` (with `+per` where on).
    pub fn name(&self) -> String {
        let sac = match &self.algo {
            AlgoConfig::Td3(_) if self.per => return "td3+per".into(),
            AlgoConfig::Td3(_) => return "td3".into(),
            AlgoConfig::Tqc(_) => return "tqc".into(),
            AlgoConfig::Ppo(_) => return "ppo".into(),
            AlgoConfig::Sac(sac) => sac,
        };
        let on = [(sac.pfam, "pfam"), (self.per, "per"), (sac.vrc, "vrc")];
        if on.iter().all(|o| o.0) {
            return "sac-ppv".into();
        }
        let mut s = String::from("sac");
        for (flag, name) in on {
            if flag {
                s += "+";
                s += name;
            }
        }
        s
    }

    /// Fresh networks of the chosen algorithm for observations of `od`.
    pub fn fresh_learner(&self, od: usize, rng: &mut Rng) -> LearnerState {
        match &self.algo {
            AlgoConfig::Sac(c) => LearnerState::Sac(Sac::<f32>::new(c.clone(), od, 3, rng).st),
            AlgoConfig::Td3(c) => LearnerState::Td3(Td3::<f32>::new(c.clone(), od, 3, rng).st),
            AlgoConfig::Tqc(c) => LearnerState::Tqc(Tqc::<f32>::new(c.clone(), od, 3, rng).st),
            AlgoConfig::Ppo(c) => LearnerState::Ppo(Ppo::<f32>::new(c.clone(), od, 3, rng).st),
        }
    }

    /// The learner for `state` under this config; `None` when the state is
    /// another algorithm's.
    pub fn learner(&self, state: LearnerState, od: usize) -> Option<Learner> {
        // n-step targets bootstrap gamma^n ahead (`n_step`).
        let g = |gamma: f64| gamma.powi(self.n_step as i32);
        let algo = match &self.algo {
            AlgoConfig::Sac(c) => AlgoConfig::Sac(SacConfig {
                gamma: g(c.gamma),
                ..c.clone()
            }),
            AlgoConfig::Td3(c) => AlgoConfig::Td3(Td3Config {
                gamma: g(c.gamma),
                ..c.clone()
            }),
            AlgoConfig::Tqc(c) => AlgoConfig::Tqc(TqcConfig {
                gamma: g(c.gamma),
                ..c.clone()
            }),
            AlgoConfig::Ppo(c) => AlgoConfig::Ppo(c.clone()),
        };
        Learner::from_state(state, algo, od, self.threads > 1)
    }

    /// The discount of the chosen algorithm (per step).
    pub fn gamma(&self) -> f64 {
        self.algo.gamma()
    }

    /// Hidden widths of the chosen algorithm.
    pub fn hidden(&self) -> &[usize] {
        self.algo.hidden()
    }

    /// Sets the hidden widths of the chosen algorithm.
    pub fn set_hidden(&mut self, h: Vec<usize>) {
        self.algo.set_hidden(h)
    }

    /// Checks the values, the algorithm's own included; the error names the
    /// field and the range.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad =
            |field: &'static str, allowed: &'static str| Err(TrainError::Config { field, allowed });
        let algo = self.algo.algo();
        if algo == Algo::Tqc && self.per {
            return bad(
                "per",
                "false for tqc (its quantile loss has no single TD error)",
            );
        }
        self.algo
            .validate()
            .map_err(|ConfigError { field, allowed }| TrainError::Config { field, allowed })?;
        if self.episodes == 0 {
            return bad("episodes", ">= 1");
        }
        if self.batch == 0 || self.batch > self.buffer {
            return bad("batch", "1..=buffer");
        }
        if !(self.per_alpha >= 0.0 && self.per_alpha <= 1.0) {
            return bad("per_alpha", "[0, 1]");
        }
        if !(self.per_beta0 >= 0.0 && self.per_beta0 <= 1.0) {
            return bad("per_beta0", "[0, 1]");
        }
        if !(self.per_eps > 0.0 && self.per_eps.is_finite()) {
            return bad("per_eps", "finite and > 0");
        }
        if self.hidden().is_empty()
            || self
                .hidden()
                .iter()
                .any(|h| !(2..=aerocharge_core::weights::MAX_WIDTH).contains(h))
        {
            return bad("hidden", "1..=5 layers of 2..=256 units");
        }
        if self.hidden().len() + 1 > aerocharge_core::weights::MAX_LAYERS {
            return bad("hidden", "1..=5 layers of 2..=256 units");
        }
        if self.eval_every == 0 || self.checkpoint_every == 0 || self.eval_episodes == 0 {
            return bad("eval_every / checkpoint_every / eval_episodes", ">= 1");
        }
        if self.threads == 0 {
            return bad("threads", ">= 1");
        }
        if self.warmup != Warmup::Uniform && algo == Algo::Ppo {
            return bad("warmup", "uniform with algo = ppo (on-policy: no warm-up)");
        }
        if !(self.warmup_epsilon >= 0.0 && self.warmup_epsilon <= 1.0) {
            return bad("warmup_epsilon", "[0, 1]");
        }
        if !(self.demo_share >= 0.0 && self.demo_share <= 1.0) {
            return bad("demo_share", "[0, 1]");
        }
        if !(self.residual >= 0.0 && self.residual <= 2.0) {
            return bad("residual", "[0, 2] (0: off)");
        }
        if self.residual > 0.0 {
            if algo == Algo::Ppo {
                return bad("residual", "0 with algo = ppo (off-policy algorithms only)");
            }
            if self.warmup == Warmup::Tour {
                return bad(
                    "residual",
                    "0 with warmup = \"tour\" (the residual's demonstrator is the planner)",
                );
            }
            if self.demo_share > 0.0 {
                return bad("residual", "0 with demo_share > 0");
            }
        }
        if self.demo_share > 0.0 && self.warmup == Warmup::Uniform {
            return bad(
                "demo_share",
                "0 unless warmup = \"tour\" or \"planner\" (the demonstrator that takes over)",
            );
        }
        let bc = self.algo.sac().is_some_and(|s| s.bc_weight > 0.0);
        if bc && (self.warmup == Warmup::Uniform || self.warmup_epsilon >= 1.0) {
            return bad(
                "sac.bc_weight",
                "0 unless warmup = \"tour\" or \"planner\" with warmup_epsilon < 1 (it clones their demonstrations)",
            );
        }
        if !(self.reward_scale > 0.0 && self.reward_scale.is_finite()) {
            return bad("reward_scale", "finite and > 0");
        }
        if !(1..=32).contains(&self.n_step) {
            return bad("n_step", "[1, 32]");
        }
        let vrc = self.algo.sac().is_some_and(|s| s.vrc);
        if self.n_step > 1 && (algo == Algo::Ppo || vrc) {
            return bad("n_step", "1 with algo = ppo or sac.vrc = true");
        }
        if !(1..=64).contains(&self.updates_per_step) {
            return bad("updates_per_step", "[1, 64]");
        }
        Ok(())
    }
}

/// Effective config and scenario as one TOML document; `[train]` holds the
/// table of the run's algorithm only.
pub fn config_toml(cfg: &TrainConfig, scenario: &Scenario) -> String {
    let mut train = toml::Table::try_from(cfg).expect("a config always serialises");
    for other in [Algo::Sac, Algo::Td3, Algo::Tqc, Algo::Ppo] {
        if other != cfg.algo.algo() {
            train.remove(other.table());
        }
    }
    let both = toml::Table::from_iter([("train".to_owned(), toml::Value::Table(train))]);
    let train = toml::to_string(&both).expect("a TOML table always prints");
    let sc = crate::scenario_file::to_toml(scenario);
    let sc_table: String = sc
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    format!("# AeroCharge training run: [train] and [scenario] in force.\n{train}\n[scenario]\n{sc_table}")
}

/// Reads the `[train]` table of a TOML file (a run's `config.toml` or any
/// subset of its keys; missing keys take [`TrainConfig::default`], a
/// `[scenario]` table is ignored here) and validates it. A table of an
/// algorithm other than `algo` is refused: its settings would not be used.
pub fn load_train_config(path: &Path) -> Result<TrainConfig, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| io_err(path, e.message()))?;
    let train = match table.get("train") {
        Some(toml::Value::Table(t)) => t.clone(),
        Some(_) => return Err(io_err(path, "`train` is not a table")),
        None => toml::Table::new(),
    };
    let cfg: TrainConfig = train
        .clone()
        .try_into()
        .map_err(|e: toml::de::Error| io_err(path, e.message()))?;
    let chosen = cfg.algo.algo();
    for other in [Algo::Sac, Algo::Td3, Algo::Tqc, Algo::Ppo] {
        if other != chosen && train.contains_key(other.table()) {
            return Err(io_err(
                path,
                format!(
                    "[train.{}] is given but algo = \"{}\": only the chosen algorithm's table is read; remove it",
                    other.table(),
                    chosen.table()
                ),
            ));
        }
    }
    cfg.validate()?;
    Ok(cfg)
}
