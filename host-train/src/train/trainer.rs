//! The training loop: episodes, updates, periodic evaluation and checkpoints.

use super::*;
use crate::tensorboard::{self, EventWriter, TbError, TB_DIR};

fn tb_err(e: TbError) -> TrainError {
    io_err(&e.path, e.message)
}

/// The run, as it goes.
pub struct Trainer {
    /// The checkpointable state.
    pub ck: Checkpoint,
    pub(super) learner: Learner,
    dir: PathBuf,
    env: Env,
    /// What acts in a `tour` or `planner` warm-up.
    demo: Box<dyn crate::policy::Policy + Send>,
    /// With `residual > 0`: the planner the actor corrects.
    residual: Option<Residual>,
    /// `tb/`: the CSVs' rows as TensorBoard scalars.
    tb: EventWriter,
}

/// The actor's input buffer: the largest observation, and a residual's
/// base action after it.
const IN_MAX: usize = OBS_MAX + 3;

/// One episode's training summary.
#[derive(Clone, Copy, Debug, Default)]
pub struct EpisodeLog {
    /// Episode index (0-based).
    pub episode: usize,
    /// Undiscounted return.
    pub episode_return: f64,
    /// `f1`.
    pub f1: f64,
}

/// What an episode's slots add up for its `metrics.csv` row.
#[derive(Clone, Copy, Debug, Default)]
struct Accumulated {
    /// Sum of the updates' critic losses.
    loss_sum: f64,
    /// Updates made.
    updates: u64,
    /// Sum of the updates' mean `log pi`.
    logp_sum: f64,
    /// `u_1`, `u_2` components beyond [`SATURATED`].
    saturated: u32,
}

impl Trainer {
    /// A fresh run writing into `dir` (created; existing files are replaced).
    pub fn new(cfg: TrainConfig, scenario: Scenario, dir: &Path) -> Result<Trainer, TrainError> {
        cfg.validate()?;
        scenario.validate()?;
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let od = input_len(&cfg, &scenario);
        let mut rng = rng::seeded(cfg.seed ^ 0x5AC0_5AC0);
        let learner = cfg.fresh_learner(od, &mut rng);
        let replay = if cfg.per {
            Replay::Prioritized(PrioritizedReplay::new(
                od,
                3,
                cfg.buffer,
                cfg.per_alpha,
                cfg.per_eps,
            ))
        } else {
            Replay::Uniform(ReplayBuffer::new(od, 3, cfg.buffer))
        };
        std::fs::write(dir.join("config.toml"), config_toml(&cfg, &scenario))
            .map_err(|e| io_err(&dir.join("config.toml"), e))?;
        let ck = Checkpoint {
            version: CHECKPOINT_VERSION,
            config: cfg,
            scenario,
            episodes_done: 0,
            steps: 0,
            wall_s: 0.0,
            learner,
            replay,
            rng,
            rollout: Rollout::default(),
            best: None,
            metrics_rows: Vec::new(),
            eval_rows: Vec::new(),
        };
        Trainer::start(ck, dir)
    }

    /// Continues the run in `dir` from its checkpoint; `episodes`, if given,
    /// replaces the planned total, and `threads` the thread count (which
    /// leaves the results bit-identical). Nothing else of a run changes.
    pub fn resume(
        dir: &Path,
        episodes: Option<usize>,
        threads: Option<usize>,
    ) -> Result<Trainer, TrainError> {
        let mut ck = Checkpoint::read(dir)?;
        ck.config.episodes = episodes.unwrap_or(ck.config.episodes);
        ck.config.threads = threads.unwrap_or(ck.config.threads);
        ck.config.validate()?;
        Trainer::start(ck, dir)
    }

    /// The run from its checkpointable state: the learner, the environment,
    /// and the CSVs rewritten from the rows the state holds.
    fn start(ck: Checkpoint, dir: &Path) -> Result<Trainer, TrainError> {
        let env = Env::new(ck.scenario.clone())?;
        let od = input_len(&ck.config, &ck.scenario);
        let Some(learner) = ck.config.learner(ck.learner.clone(), od) else {
            return Err(TrainError::Checkpoint {
                path: dir.join("checkpoint.bin"),
                message: format!(
                    "its learner is not of the config's algorithm `{}`",
                    ck.config.algo.algo().table()
                ),
            });
        };
        let demo: Box<dyn crate::policy::Policy + Send> = match ck.config.warmup {
            Warmup::Planner => Box::new(crate::planner::Planner::default()),
            Warmup::Uniform | Warmup::Tour => Box::new(crate::policy::Tour::default()),
        };
        let residual = (ck.config.residual > 0.0)
            .then(|| Residual::new(ck.config.residual as f32, &ck.scenario));
        // the event files keep the episodes the checkpoint holds; a run of
        // an older build, with none, gets its rows so far
        let tb_dir = dir.join(TB_DIR);
        let backfill = tensorboard::event_files(&tb_dir)
            .map_err(tb_err)?
            .is_empty();
        let tb = EventWriter::resume(&tb_dir, ck.episodes_done as i64).map_err(tb_err)?;
        let mut t = Trainer {
            learner,
            ck,
            dir: dir.to_owned(),
            env,
            demo,
            residual,
            tb,
        };
        t.write_csvs()?;
        if backfill {
            let rows = t.ck.metrics_rows.clone();
            for r in &rows {
                t.tb_row("train", METRICS_HEADER, r, &[])?;
            }
            let rows = t.ck.eval_rows.clone();
            for r in &rows {
                t.tb_row("eval", EVAL_HEADER, r, &[])?;
            }
        }
        Ok(t)
    }

    /// A `metrics.csv` or `eval.csv` row as scalars `prefix/column` at its
    /// episode, with `extra` scalars after them.
    fn tb_row(
        &mut self,
        prefix: &str,
        header: &str,
        row: &str,
        extra: &[(&str, f64)],
    ) -> Result<(), TrainError> {
        let step = tensorboard::first_column(row).unwrap_or_default();
        self.tb
            .csv_row(prefix, step, header, row, "episode", extra)
            .map_err(tb_err)
    }

    /// The last periodic evaluation: after which episode (1-based count)
    /// and its mean `f1`.
    pub fn last_eval(&self) -> Option<(usize, f64)> {
        let row = self.ck.eval_rows.last()?;
        let mut cols = row.split(',');
        let episode: usize = cols.next()?.parse().ok()?;
        let f1 = cols.nth(2)?.parse().ok()?;
        Some((episode + 1, f1))
    }

    /// True when every planned episode ran.
    pub fn finished(&self) -> bool {
        self.ck.episodes_done >= self.ck.config.episodes
    }

    fn write_csvs(&self) -> Result<(), TrainError> {
        for (name, header, rows) in [
            ("metrics.csv", METRICS_HEADER, &self.ck.metrics_rows),
            ("eval.csv", EVAL_HEADER, &self.ck.eval_rows),
        ] {
            let mut text = format!("{header}\n");
            for r in rows {
                text += r;
                text.push('\n');
            }
            let path = self.dir.join(name);
            std::fs::write(&path, text).map_err(|e| io_err(&path, e))?;
        }
        Ok(())
    }

    fn append(&self, name: &str, row: &str) -> Result<(), TrainError> {
        let path = self.dir.join(name);
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| io_err(&path, e))?;
        writeln!(f, "{row}").map_err(|e| io_err(&path, e))
    }

    /// The actor as a weight blob.
    pub fn policy_blob(&self) -> Result<Vec<u8>, TrainError> {
        let (actor, head) = self.learner.actor();
        let action = match &self.residual {
            Some(r) => aerocharge_core::weights::ActionMode::Residual { rho: r.rho() },
            None => aerocharge_core::weights::ActionMode::Absolute,
        };
        Ok(actor_blob(
            actor,
            self.ck.scenario.observation,
            head,
            action,
        )?)
    }

    /// Evaluates the current actor through the kernel.
    pub fn evaluate(&self, episodes: usize) -> Result<Evaluation, TrainError> {
        let blob = self.policy_blob()?;
        let mut p = KernelPolicy::new(&blob, &self.ck.scenario)?;
        Ok(evaluate(
            &self.ck.scenario,
            &self.ck.config.name(),
            &mut p,
            episodes,
            EVAL_SEED,
            || {},
        )?)
    }

    /// Runs one training episode (and the evaluation and checkpoint due
    /// after it).
    pub fn episode(&mut self) -> Result<EpisodeLog, TrainError> {
        let start = Instant::now();
        let cfg = self.ck.config.clone();
        let k = self.ck.episodes_done;
        let episode_seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(k as u64);
        self.env.reset(episode_seed);
        if cfg.warmup != Warmup::Uniform && (self.ck.steps as usize) < cfg.learning_starts {
            // the tour or planner plans its order once per episode, for the
            // warm-up only
            self.demo.reset(&self.env, episode_seed);
        }
        if let Some(r) = &mut self.residual {
            r.reset(&self.env);
            r.plan(&self.env);
        }
        let acc = if matches!(self.learner, Learner::Ppo(_)) {
            self.on_policy_slots(&cfg)
        } else {
            let takeover = self.takeover_slot(&cfg);
            self.off_policy_slots(&cfg, takeover, episode_seed)
        };
        self.finish_episode(&cfg, k, acc, start)
    }

    /// The slots of an on-policy (PPO) episode: act from the current
    /// policy, store the step in the rollout, and learn from every full
    /// rollout.
    fn on_policy_slots(&mut self, cfg: &TrainConfig) -> Accumulated {
        let Learner::Ppo(ppo) = &mut self.learner else {
            unreachable!("called for PPO only");
        };
        let n = self.ck.scenario.observation_len();
        let mut acc = Accumulated::default();
        let (mut obs, mut next) = ([0.0f32; OBS_MAX], [0.0f32; OBS_MAX]);
        self.env
            .observe(&mut obs)
            .expect("OBS_MAX fits every layout");
        while !self.env.is_done() {
            let (a, u, lp) = ppo.act(&obs[..n], &mut self.ck.rng);
            acc.saturated += a[..2].iter().filter(|x| x.abs() > SATURATED).count() as u32;
            let out = self.env.step(a).expect("tanh actions are finite");
            self.env
                .observe(&mut next)
                .expect("OBS_MAX fits every layout");
            let r = &mut self.ck.rollout;
            r.obs.extend_from_slice(&obs[..n]);
            r.next_obs.extend_from_slice(&next[..n]);
            r.u.extend_from_slice(&u);
            r.log_prob.push(lp);
            r.rew.push((out.reward as f64 * cfg.reward_scale) as f32);
            r.end.push(out.done);
            obs = next;
            self.ck.steps += 1;
            if r.len() >= ppo.cfg.rollout {
                let rollout = std::mem::take(&mut self.ck.rollout);
                acc.loss_sum += ppo.update(&rollout, &mut self.ck.rng).1;
                acc.updates += 1;
            }
        }
        acc
    }

    /// The slot from which the demonstrator acts this episode
    /// (`demo_share`), drawn once learning has started; `None` when the
    /// learner acts the whole episode. No draw is made with `demo_share = 0`,
    /// so runs without it are unchanged.
    fn takeover_slot(&mut self, cfg: &TrainConfig) -> Option<u32> {
        if cfg.demo_share <= 0.0 || (self.ck.steps as usize) < cfg.learning_starts {
            return None;
        }
        if (rng::uniform(&mut self.ck.rng) as f64) >= cfg.demo_share {
            return None;
        }
        let t = self.ck.scenario.slots;
        Some(((rng::uniform(&mut self.ck.rng) * t as f32) as u32).min(t - 1))
    }

    /// The slots of an off-policy episode: the warm-up policy or the
    /// learner acts (the demonstrator from slot `takeover` on, where
    /// given), the transition (n-step where asked) goes to the replay, and
    /// `updates_per_step` updates follow each step once learning starts.
    fn off_policy_slots(
        &mut self,
        cfg: &TrainConfig,
        takeover: Option<u32>,
        episode_seed: u64,
    ) -> Accumulated {
        let n = input_len(cfg, &self.ck.scenario);
        let planned = (cfg.episodes as f64 * self.ck.scenario.slots as f64).max(1.0);
        let mut acc = Accumulated::default();
        let (mut obs, mut next) = ([0.0f32; IN_MAX], [0.0f32; IN_MAX]);
        self.observe(&mut obs);
        let mut batch = Batch::default();
        // the last n slots (obs, action, stored reward, demo), oldest first
        let mut pending: std::collections::VecDeque<([f32; IN_MAX], [f32; 3], f32, bool)> =
            std::collections::VecDeque::with_capacity(cfg.n_step);
        let gamma = cfg.gamma();
        while !self.env.is_done() {
            let slot = self.env.metrics().slots;
            let (a, demo): ([f32; 3], bool) = if (self.ck.steps as usize) < cfg.learning_starts {
                self.warmup_action(cfg)
            } else if let Some(from) = takeover.filter(|&from| slot >= from) {
                if slot == from {
                    // re-plan from the state the learner left
                    self.demo.reset(&self.env, episode_seed);
                }
                self.warmup_action(cfg)
            } else {
                (self.learner.act(&obs[..n], &mut self.ck.rng), false)
            };
            acc.saturated += a[..2].iter().filter(|x| x.abs() > SATURATED).count() as u32;
            // `a` is what the actor learns (a correction under `residual`)
            let env = &self.env;
            let flown = self.residual.as_mut().map_or(a, |r| r.action(env, a));
            let out = self
                .env
                .step(flown)
                .expect("actions from tanh or uniform are finite");
            if let Some(r) = &mut self.residual {
                if !out.done {
                    // the next slot's planner action: part of the next state
                    r.plan(&self.env);
                }
            }
            self.observe(&mut next);
            let r = (out.reward as f64 * cfg.reward_scale) as f32;
            if cfg.n_step == 1 {
                self.ck.replay.push(&obs[..n], &a, r, &next[..n], demo);
            } else {
                pending.push_back((obs, a, r, demo));
                if pending.len() == cfg.n_step {
                    // sum_{k<n} gamma^k r_{t+k}, in f64, oldest first
                    let (ret, _) = pending.iter().fold((0.0f64, 1.0f64), |(s, d), p| {
                        (s + d * p.2 as f64, d * gamma)
                    });
                    let (o0, a0, _, d0) = pending.pop_front().expect("n >= 2 entries");
                    self.ck
                        .replay
                        .push(&o0[..n], &a0, ret as f32, &next[..n], d0);
                }
            }
            obs = next;
            self.ck.steps += 1;
            if (self.ck.steps as usize) < cfg.learning_starts || self.ck.replay.len() < cfg.batch {
                continue;
            }
            for _ in 0..cfg.updates_per_step {
                let stats = match &mut self.ck.replay {
                    Replay::Uniform(b) => {
                        b.sample(&mut self.ck.rng, cfg.batch, &mut batch);
                        self.learner.update(&batch, &mut self.ck.rng)
                    }
                    Replay::Prioritized(p) => {
                        let progress = (self.ck.steps as f64 / planned).min(1.0);
                        let beta = cfg.per_beta0 + (1.0 - cfg.per_beta0) * progress;
                        p.sample(&mut self.ck.rng, cfg.batch, beta, &mut batch);
                        let s = self.learner.update(&batch, &mut self.ck.rng);
                        if let Some(td) = self.learner.td_errors() {
                            p.update(&batch.idx, td);
                        }
                        s
                    }
                };
                if let Some(stats) = stats {
                    acc.loss_sum += stats.critic_loss;
                    acc.logp_sum += stats.log_prob;
                    acc.updates += 1;
                }
            }
        }
        acc
    }

    /// The actor's input at the env's state: the observation (and under
    /// `residual` the planner's action for the coming slot after it).
    fn observe(&self, out: &mut [f32; IN_MAX]) {
        match &self.residual {
            Some(r) => r.observe(&self.env, out),
            None => self.env.observe(out),
        }
        .expect("IN_MAX fits every layout");
    }

    /// The warm-up's action, and whether the demonstrator chose it:
    /// uniform, or the tour's (planner's) with probability
    /// `1 - warmup_epsilon`. Under `residual` the planner's is the
    /// correction 0 (the planner flies as it is).
    fn warmup_action(&mut self, cfg: &TrainConfig) -> ([f32; 3], bool) {
        let uniform = |r: &mut Rng| std::array::from_fn(|_| 2.0 * rng::uniform(r) - 1.0);
        match cfg.warmup {
            Warmup::Uniform => (uniform(&mut self.ck.rng), false),
            Warmup::Planner if self.residual.is_some() => {
                if (rng::uniform(&mut self.ck.rng) as f64) < cfg.warmup_epsilon {
                    (uniform(&mut self.ck.rng), false)
                } else {
                    ([0.0; 3], true)
                }
            }
            Warmup::Tour | Warmup::Planner => {
                let demo = self.demo.act(&self.env);
                if (rng::uniform(&mut self.ck.rng) as f64) < cfg.warmup_epsilon {
                    (uniform(&mut self.ck.rng), false)
                } else {
                    (demo, true)
                }
            }
        }
    }

    /// After episode `k`: its `metrics.csv` row, and the evaluation and
    /// checkpoint due.
    fn finish_episode(
        &mut self,
        cfg: &TrainConfig,
        k: usize,
        acc: Accumulated,
        start: Instant,
    ) -> Result<EpisodeLog, TrainError> {
        let Accumulated {
            loss_sum,
            updates,
            logp_sum,
            saturated,
        } = acc;
        let m = *self.env.metrics();
        self.ck.wall_s += start.elapsed().as_secs_f64();
        self.ck.episodes_done += 1;
        let critic_loss = if updates > 0 {
            loss_sum / updates as f64
        } else {
            0.0
        };
        let entropy = if updates > 0 {
            -logp_sum / updates as f64
        } else {
            f64::NAN
        };
        let saturated = saturated as f64 / (2 * m.slots) as f64;
        let row = crate::csv_row::line(&MetricsRow {
            episode: k,
            steps: self.ck.steps,
            episode_return: m.episode_return,
            f1: m.f1,
            f2: m.f2,
            f1_over_f2: m.f1_over_f2,
            final_jain: m.final_jain,
            lost_bits: m.lost_bits,
            alpha: self.learner.temperature(),
            critic_loss,
            r_bar: self.learner.r_bar(),
            entropy,
            saturated,
            wall_s: self.ck.wall_s,
        });
        self.append("metrics.csv", &row)?;
        self.tb_row("train", METRICS_HEADER, &row, &[])?;
        self.ck.metrics_rows.push(row);
        let done = self.ck.episodes_done;
        if done % cfg.eval_every == 0 || done == cfg.episodes {
            let e = self.evaluate(cfg.eval_episodes)?;
            let g = |k: Metric| e.get(k).map_or(f64::NAN, |s| s.mean);
            let f1_ci95 = e.get(Metric::F1).map_or(f64::NAN, |s| s.ci95);
            let row = crate::csv_row::line(&EvalRow {
                episode: k,
                steps: self.ck.steps,
                return_mean: g(Metric::EpisodeReturn),
                f1_mean: g(Metric::F1),
                f1_ci95,
                f2_mean: g(Metric::F2),
                f1_over_f2_mean: g(Metric::F1OverF2),
                final_jain_mean: g(Metric::FinalJain),
                f1_per_slot_mean: g(Metric::F1PerSlot),
                f1_cumulative_mean: g(Metric::F1Cumulative),
                total_data_mean: g(Metric::TotalDataBits),
                worst_share_mean: g(Metric::WorstShare),
                unserved_bls_mean: g(Metric::UnservedBls),
                border_slots_mean: g(Metric::BorderSlots),
            });
            self.append("eval.csv", &row)?;
            // the intervals eval.csv has no column for: both readings of
            // fairness and the data
            let ci = |k: Metric| e.get(k).map_or(f64::NAN, |s| s.ci95);
            self.tb_row(
                "eval",
                EVAL_HEADER,
                &row,
                &[
                    ("f1_per_slot_ci95", ci(Metric::F1PerSlot)),
                    ("f1_cumulative_ci95", ci(Metric::F1Cumulative)),
                    ("total_data_ci95", ci(Metric::TotalDataBits)),
                ],
            )?;
            self.ck.eval_rows.push(row);
            let f1 = g(Metric::F1);
            if self.ck.best.is_none_or(|b| f1 > b.f1_mean) {
                let best = BestEval {
                    episodes: done,
                    steps: self.ck.steps,
                    f1_mean: f1,
                    f1_ci95,
                    f1_over_f2_mean: g(Metric::F1OverF2),
                };
                self.ck.best = Some(best);
                write_atomic(&self.dir.join("policy-best.bin"), &self.policy_blob()?)?;
                let json = serde_json::to_string_pretty(&best).expect("plain numbers serialise");
                write_atomic(&self.dir.join("best.json"), json.as_bytes())?;
            }
        }
        if done % cfg.checkpoint_every == 0 || done == cfg.episodes {
            self.checkpoint()?;
        }
        Ok(EpisodeLog {
            episode: k,
            episode_return: m.episode_return as f64,
            f1: m.f1 as f64,
        })
    }

    /// Writes `checkpoint.bin` and `policy.bin` atomically.
    pub fn checkpoint(&mut self) -> Result<(), TrainError> {
        self.ck.learner = self.learner.state();
        let bytes = postcard::to_allocvec(&self.ck).map_err(|e| io_err(&self.dir, e))?;
        write_atomic(&self.dir.join("checkpoint.bin"), &bytes)?;
        write_atomic(&self.dir.join("policy.bin"), &self.policy_blob()?)
    }
}

/// The actor's input length: the scenario's observation, and the planner's
/// action after it under `residual`.
pub(super) fn input_len(cfg: &TrainConfig, scenario: &Scenario) -> usize {
    scenario.observation_len() + if cfg.residual > 0.0 { 3 } else { 0 }
}
