//! `aerocharge`: the command line over `aerocharge-train`. It parses
//! arguments, dispatches, and turns every error into one line on stderr
//! and a non-zero exit.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use aerocharge_mavlink_bridge::bridge::SignalAction;
use aerocharge_mavlink_bridge::sitl::Dynamics;
use aerocharge_mavlink_bridge::{Bridge, BridgeConfig, EndAction, Link, Sitl, SitlConfig};
use aerocharge_train::{bench, evaluate, policy, scenario_file, trace, train};
use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

mod experiment_cli;

#[derive(Parser)]
#[command(
    name = "aerocharge",
    version,
    about = "UAV wireless power transfer and data collection from batteryless sensors"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the effective scenario as TOML, every default included.
    Scenario {
        /// Scenario TOML (missing keys take docs/model.md's defaults).
        #[arg(long)]
        scenario: Option<PathBuf>,
    },
    /// Run one episode from an action CSV (header u1,u2,u3) and write a per-slot CSV.
    Trace {
        /// Scenario TOML.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Action CSV, one row per slot, values in [-1, 1].
        #[arg(long)]
        actions: PathBuf,
        /// Episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output CSV (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Evaluate a policy over episodes and print mean and 95 % CI of each metric.
    Evaluate {
        /// Policy: tour, greedy, random, hover, or a weight file (policy.bin, policy-best.bin)
        /// run through the kernel. Several (`--policy A B ...`) are compared on the same seeds.
        #[arg(long, num_args = 1.., required = true)]
        policy: Vec<String>,
        /// Number of episodes (seeds seed, seed+1, ...).
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// Scenario TOML.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// First episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write the summary and every episode as JSON.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write the first episode's per-slot CSV (the columns of `trace`).
        #[arg(long)]
        trace: Option<PathBuf>,
    },
    /// Train SAC-PPV, SAC or an ablation; writes a run directory (see README).
    Train {
        /// sac-ppv (PFAM + PER + VRC), sac (none; add them with --pfam/--per/--vrc), td3, tqc or ppo.
        #[arg(long, default_value = "sac-ppv")]
        algo: String,
        /// Add PFAM (SimAM) to the actor.
        #[arg(long)]
        pfam: bool,
        /// Add prioritized replay.
        #[arg(long)]
        per: bool,
        /// Add value-based reward centering.
        #[arg(long)]
        vrc: bool,
        /// Scenario TOML.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Training episodes (default 12000, the paper's).
        #[arg(long)]
        episodes: Option<usize>,
        /// Run seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Hidden widths, e.g. 256,256.
        #[arg(long, value_delimiter = ',')]
        hidden: Option<Vec<usize>>,
        /// Uniform random actions for the first N steps.
        #[arg(long)]
        learning_starts: Option<usize>,
        /// Evaluate (through the kernel) every N episodes.
        #[arg(long)]
        eval_every: Option<usize>,
        /// Checkpoint every N episodes.
        #[arg(long)]
        checkpoint_every: Option<usize>,
        /// Threads (2: actor passes and twin critics side by side, bit-identical to 1).
        #[arg(long)]
        threads: Option<usize>,
        /// Factor on every stored reward (default 1, the paper's reward).
        #[arg(long)]
        reward_scale: Option<f64>,
        /// Gradient updates per environment step (default 1).
        #[arg(long)]
        updates_per_step: Option<usize>,
        /// A training config TOML: its `[train]` table (any subset of the keys of a run's
        /// config.toml) replaces the --algo preset; the flags above still override it.
        #[arg(long, conflicts_with_all = ["resume", "algo"])]
        config: Option<PathBuf>,
        /// Episodes of the final comparison with the tour baseline.
        #[arg(long, default_value_t = 20)]
        final_episodes: usize,
        /// Run directory.
        #[arg(long, required_unless_present = "resume")]
        out: Option<PathBuf>,
        /// Continue the run in DIR from its checkpoint.
        #[arg(long, conflicts_with = "out")]
        resume: Option<PathBuf>,
    },
    /// Post-training int8 quantization of a weight file, with its error report.
    Quantize {
        /// Float weight file (policy.bin).
        #[arg(long)]
        policy: PathBuf,
        /// Int8 weight file to write.
        #[arg(long)]
        out: PathBuf,
        /// Scenario TOML for the evaluation.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Random observations for the action-error report.
        #[arg(long, default_value_t = 10_000)]
        samples: usize,
        /// Episodes for the f1 comparison.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
    },
    /// Fly a policy over MAVLink: ArduPilot Copter (GUIDED) or PX4 (OFFBOARD).
    Bridge {
        /// Weight file (policy.bin, float or int8).
        #[arg(long)]
        policy: PathBuf,
        /// rust-mavlink address: udpout:HOST:PORT, udpin:HOST:PORT, tcpout:HOST:PORT, serial:DEV:BAUD.
        #[arg(long)]
        connect: String,
        /// ardupilot or px4.
        #[arg(long, default_value = "ardupilot")]
        autopilot: String,
        /// Scenario TOML (area, altitude, slots, the BLS field).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Episode seed of the bridge's BLS-field twin.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Mission seconds per wall second (match the simulator's --speedup).
        #[arg(long, default_value_t = 1.0)]
        time_scale: f64,
        /// Area coordinates X,Y of the vehicle's home (the NED origin); default the scenario's UAV start.
        #[arg(long)]
        origin: Option<String>,
        /// Per-slot CSV log (targets, reported positions, P_U, link and mode events).
        #[arg(long)]
        log: Option<PathBuf>,
        /// After the last slot: rtl or land.
        #[arg(long, default_value = "rtl")]
        end: String,
        /// Also accept and send MAVLink 1.
        #[arg(long)]
        mavlink1: bool,
        /// Write the bridge's report (slots, events, counters) as JSON.
        #[arg(long)]
        report: Option<PathBuf>,
        /// On SIGINT / SIGTERM: stop the mission and command rtl, land or loiter (a second signal aborts at once).
        #[arg(long, default_value = "rtl")]
        on_signal: String,
        /// Wait this long for the vehicle's position estimate (a cold ArduPilot SITL needs about 41 s), s.
        #[arg(long, default_value_t = 120.0)]
        ready_timeout: f64,
        /// Send position-only targets (no velocity feed-forward along the slot).
        #[arg(long)]
        no_feed_forward: bool,
        /// Wait this long for landed and disarmed after the end command, s (default: from the distance home and the altitude; 0: do not wait).
        #[arg(long)]
        landing_timeout: Option<f64>,
    },
    /// A SITL-style simulated vehicle that scores the flown trajectory.
    Sitl {
        /// Address to listen on (udpin:HOST:PORT; a bare HOST:PORT means udpin).
        #[arg(long)]
        listen: String,
        /// ardupilot or px4.
        #[arg(long, default_value = "ardupilot")]
        flavour: String,
        /// Scenario TOML (the BLS field and slot timing).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Episode seed of the BLS field (as `evaluate --seed`).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Area coordinates X,Y of home (the NED origin); default the scenario's UAV start.
        #[arg(long)]
        origin: Option<String>,
        /// Simulated seconds per wall second.
        #[arg(long, default_value_t = 1.0)]
        speedup: f64,
        /// Probability that a message, either direction, is lost.
        #[arg(long, default_value_t = 0.0)]
        drop: f32,
        /// Probability that line noise (garbage, unknown ids, undecodable frames) follows a message.
        #[arg(long, default_value_t = 0.0)]
        noise: f32,
        /// Added one-way latency, ms (simulated).
        #[arg(long, default_value_t = 0.0)]
        latency: f64,
        /// Link blackout T0..T1, seconds after the episode starts.
        #[arg(long)]
        blackout: Option<String>,
        /// A pilot switches to the hold mode this many seconds after the episode starts.
        #[arg(long)]
        pilot_takeover: Option<f64>,
        /// Give up after this many simulated seconds.
        #[arg(long, default_value_t = 1200.0)]
        max_time: f64,
        /// Vehicle dynamics: copter (ArduCopter's controller and rates, as measured) or agile; default copter for ardupilot, agile for px4.
        #[arg(long)]
        dynamics: Option<String>,
        /// Seconds after boot before the EKF navigates and positions flow (0: at once).
        #[arg(long, default_value_t = 40.0)]
        ready_delay: f64,
        /// Boot flying at this altitude (m), armed, in GUIDED / OFFBOARD (a vehicle to re-attach to).
        #[arg(long)]
        start_airborne: Option<f32>,
        /// Write the flown episode's metrics, track and events as JSON.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Diagnose a SAC run: its critic against Monte-Carlo returns of the same states.
    Diagnose {
        /// Run directory (its checkpoint.bin).
        #[arg(long)]
        run: PathBuf,
        /// Episodes flown with the exploring policy (evaluation seeds).
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Width of the reported slot ranges.
        #[arg(long, default_value_t = 25)]
        bucket: u32,
        /// Write the report as JSON.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The paper's experiments: the grid of runs, its figures (Figs. 3-7) and tables.
    Experiment {
        #[command(subcommand)]
        what: experiment_cli::ExperimentCommand,
    },
    /// Figures of single flights.
    Plot {
        #[command(subcommand)]
        what: experiment_cli::PlotCommand,
    },
    /// Throughput benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Environment steps per second, single-threaded (N = 20, expected channel, paper observation by default).
    Env {
        /// Scenario TOML.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Steps to time.
        #[arg(long, default_value_t = 5_000_000)]
        steps: u64,
    },
    /// Updates per second at 256-256 and 64-64 (batch 256): SAC-PPV with GFLOP/s
    /// and end-to-end env steps/s, or another algorithm.
    Train {
        /// sac-ppv, sac, td3, tqc or ppo.
        #[arg(long, default_value = "sac-ppv")]
        algo: String,
        /// Updates to time per configuration.
        #[arg(long, default_value_t = 300)]
        updates: u64,
        /// Only these hidden widths (default: 256,256 then 64,64).
        #[arg(long, value_delimiter = ',')]
        hidden: Option<Vec<usize>>,
        /// Only this many threads (default: 1 then 2).
        #[arg(long)]
        threads: Option<usize>,
    },
}

/// The weight file behind `--policy NAME`, or `None` for a baseline.
pub(crate) fn policy_blob(name: &str) -> Result<Option<Vec<u8>>> {
    if policy::baseline(name).is_some() {
        return Ok(None);
    }
    if !Path::new(name).is_file() {
        bail!(
            "--policy `{name}`: neither a baseline ({}) nor a weight file",
            policy::BASELINES.join(", ")
        );
    }
    Ok(Some(
        std::fs::read(name).with_context(|| format!("{name}: cannot read"))?,
    ))
}

/// The policy `name`: a baseline, or the kernel over `blob`.
pub(crate) fn load_policy<'a>(
    name: &str,
    blob: Option<&'a [u8]>,
    s: &aerocharge_core::Scenario,
) -> Result<Box<dyn policy::Policy + 'a>> {
    Ok(match blob {
        None => policy::baseline(name).expect("checked by policy_blob"),
        Some(b) => Box::new(
            aerocharge_train::export::KernelPolicy::new(b, s).with_context(|| name.to_owned())?,
        ),
    })
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Experiment { what } => experiment_cli::run(what)?,
        Command::Plot { what } => experiment_cli::run_plot(what)?,
        Command::Scenario { scenario } => {
            let s = scenario_file::load(scenario.as_deref())?;
            emit(&scenario_file::to_toml(&scenario_file::with_drawn_sensors(&s)?))?;
        }
        Command::Trace {
            scenario,
            actions,
            seed,
            out,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            let a = trace::read_actions(&actions)?;
            let m = match &out {
                Some(path) => {
                    let file = std::fs::File::create(path)
                        .with_context(|| format!("{}: cannot create", path.display()))?;
                    trace::run_trace(&s, &a, seed, file, &actions, path)?
                }
                None => trace::run_trace(
                    &s,
                    &a,
                    seed,
                    std::io::stdout().lock(),
                    &actions,
                    Path::new("stdout"),
                )?,
            };
            eprintln!(
                "{} slots: f1 = {:.1} bit, f2 = {:.1} J, f1/f2 = {:.4} bit/J, data = {:.1} bit, jain = {:.4}",
                m.slots, m.f1, m.f2, m.f1_over_f2, m.total_data_bits, m.final_jain
            );
        }
        Command::Evaluate {
            policy: name,
            episodes,
            scenario,
            seed,
            out,
            trace,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            if episodes == 0 {
                bail!("--episodes must be at least 1");
            }
            if name.len() > 1 && trace.is_some() {
                bail!("--trace takes one --policy");
            }
            let mut all = Vec::new();
            for n in &name {
                let blob = policy_blob(n)?;
                let mut p = load_policy(n, blob.as_deref(), &s)?;
                let bar = progress(episodes as u64, "episodes");
                all.push(evaluate::evaluate(
                    &s,
                    n,
                    p.as_mut(),
                    episodes,
                    seed,
                    || bar.inc(1),
                )?);
                bar.finish_and_clear();
                if let Some(path) = &trace {
                    let mut env = aerocharge_core::Env::new(s.clone())?;
                    let text = evaluate::trace_episode(&mut env, p.as_mut(), seed)?;
                    std::fs::write(path, text)
                        .with_context(|| format!("{}: cannot write", path.display()))?;
                }
            }
            match all.as_slice() {
                [e] => {
                    emit(&e.table())?;
                    if let Some(path) = out {
                        write_json(&path, e)?;
                    }
                }
                _ => {
                    emit(&evaluate::compare(&all))?;
                    if let Some(path) = out {
                        write_json(&path, &all)?;
                    }
                }
            }
        }
        Command::Train {
            algo,
            pfam,
            per,
            vrc,
            scenario,
            episodes,
            seed,
            hidden,
            learning_starts,
            eval_every,
            checkpoint_every,
            threads,
            reward_scale,
            updates_per_step,
            config,
            final_episodes,
            out,
            resume,
        } => {
            let mut t = match (&resume, &out) {
                (Some(dir), _) => train::Trainer::resume(dir, episodes)?,
                (None, Some(dir)) => {
                    let s = scenario_file::load(scenario.as_deref())?;
                    let mut cfg = match &config {
                        Some(path) => train::load_train_config(path)?,
                        None => match train::TrainConfig::preset(&algo) {
                            Some(c) => c,
                            None => bail!(
                                "--algo `{algo}`: unknown; choose sac-ppv, sac, td3, tqc or ppo"
                            ),
                        },
                    };
                    cfg.seed = seed;
                    cfg.per |= per;
                    cfg.sac.pfam |= pfam;
                    cfg.sac.vrc |= vrc;
                    if let Some(n) = episodes {
                        cfg.episodes = n;
                    }
                    if let Some(h) = hidden {
                        cfg.set_hidden(h);
                    }
                    if let Some(n) = learning_starts {
                        cfg.learning_starts = n;
                    }
                    if let Some(n) = eval_every {
                        cfg.eval_every = n;
                    }
                    if let Some(n) = checkpoint_every {
                        cfg.checkpoint_every = n;
                    }
                    if let Some(n) = threads {
                        cfg.threads = n;
                    }
                    if let Some(x) = reward_scale {
                        cfg.reward_scale = x;
                    }
                    if let Some(n) = updates_per_step {
                        cfg.updates_per_step = n;
                    }
                    train::Trainer::new(cfg, s, dir)?
                }
                (None, None) => bail!("give --out DIR or --resume DIR"),
            };
            let dir = resume.or(out).expect("one of them is set");
            let total = t.ck.config.episodes as u64;
            let bar = experiment_cli::episode_bar(total);
            bar.set_position(t.ck.episodes_done as u64);
            let mut recent = std::collections::VecDeque::new();
            while !t.finished() {
                let log = t.episode()?;
                recent.push_back(log.episode_return);
                if recent.len() > 20 {
                    recent.pop_front();
                }
                let mean = recent.iter().sum::<f64>() / recent.len() as f64;
                bar.set_message(format!("mean return (last 20) {mean:.2}"));
                bar.inc(1);
            }
            bar.finish_and_clear();
            emitln(&format!(
                "{}: {} episodes, {} steps, {:.0} s; run directory {}",
                t.ck.config.name(),
                t.ck.episodes_done,
                t.ck.steps,
                t.ck.wall_s,
                dir.display()
            ))?;
            if let Some(b) = t.ck.best {
                emitln(&format!(
                    "best evaluation after episode {} ({} steps): f1 {:.1} +- {:.1}, f1/f2 {:.4}; kept as {}",
                    b.episodes,
                    b.steps,
                    b.f1_mean,
                    b.f1_ci95,
                    b.f1_over_f2_mean,
                    dir.join("policy-best.bin").display()
                ))?;
            }
            let learned = t.evaluate(final_episodes)?;
            let mut tour = policy::baseline("tour").expect("tour exists");
            let base = evaluate::evaluate(
                &t.ck.scenario,
                "tour",
                tour.as_mut(),
                final_episodes,
                train::EVAL_SEED,
                || {},
            )?;
            emit(&evaluate::compare(&[learned, base]))?;
        }
        Command::Bridge {
            policy,
            connect,
            autopilot,
            scenario,
            seed,
            time_scale,
            origin,
            log,
            end,
            mavlink1,
            report,
            on_signal,
            ready_timeout,
            no_feed_forward,
            landing_timeout,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            let blob = std::fs::read(&policy)
                .with_context(|| format!("{}: cannot read", policy.display()))?;
            let cfg = BridgeConfig {
                autopilot: autopilot.parse()?,
                scenario: s,
                seed,
                origin_m: origin.as_deref().map(parse_point).transpose()?,
                time_scale,
                end: end.parse::<EndAction>().map_err(anyhow::Error::msg)?,
                allow_mavlink1: mavlink1,
                on_signal: on_signal
                    .parse::<SignalAction>()
                    .map_err(anyhow::Error::msg)?,
                ready_timeout_s: ready_timeout,
                feed_forward: !no_feed_forward,
                landing_timeout_s: landing_timeout,
                ..BridgeConfig::default()
            };
            let log: Option<Box<dyn std::io::Write + Send>> = match &log {
                Some(p) => Some(Box::new(std::io::BufWriter::new(
                    std::fs::File::create(p)
                        .with_context(|| format!("{}: cannot create", p.display()))?,
                ))),
                None => None,
            };
            let stop = std::sync::Arc::new(AtomicBool::new(false));
            let signal = std::sync::Arc::new(AtomicBool::new(false));
            let mut bridge = Bridge::connect(cfg, &blob, &connect, log)?;
            bridge.set_signal(signal.clone());
            {
                let (stop, signal) = (stop.clone(), signal.clone());
                // the first signal ends the mission cleanly, a second aborts
                ctrlc::set_handler(move || {
                    if signal.swap(true, std::sync::atomic::Ordering::Relaxed) {
                        stop.store(true, std::sync::atomic::Ordering::Relaxed);
                    }
                })
                .context("cannot install the signal handler")?;
            }
            // every event as it happens, on stderr (progress, the
            // autopilot's STATUSTEXT, commands, pauses)
            bridge.on_event(|e| eprintln!("{:9.2} s  {:?}  {}", e.t_s, e.kind, e.detail));
            let flown = bridge.fly(&stop);
            let r = bridge.report();
            if let Some(p) = &report {
                // written whatever happened: nothing the flight learnt is lost
                write_json(p, r)?;
            }
            flown?;
            emitln(&format!(
                "{:?}: {} slots flown, {} refused actions, {} late slots, {} reconnects, landed {}",
                r.outcome,
                r.slots.len(),
                r.refused_actions,
                r.late_slots,
                r.reconnects,
                r.landed
            ))?;
        }
        Command::Sitl {
            listen,
            flavour,
            scenario,
            seed,
            origin,
            speedup,
            drop,
            noise,
            latency,
            blackout,
            pilot_takeover,
            max_time,
            out,
            dynamics,
            ready_delay,
            start_airborne,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            let blackout = match blackout {
                Some(b) => Some(parse_interval(&b)?),
                None => None,
            };
            let flavour = flavour.parse()?;
            let base = SitlConfig::for_flavour(flavour);
            let dynamics = match dynamics {
                Some(d) => d.parse::<Dynamics>().map_err(anyhow::Error::msg)?,
                None => base.dynamics,
            };
            let cfg = SitlConfig {
                dynamics,
                ready_delay_s: ready_delay,
                start_airborne_m: start_airborne,
                scenario: s,
                seed,
                origin_m: origin.as_deref().map(parse_point).transpose()?,
                speedup,
                drop,
                noise,
                latency_s: latency / 1000.0,
                blackout,
                pilot_takeover_s: pilot_takeover,
                max_time_s: max_time,
                ..base
            };
            let vehicle = Sitl::new(cfg)?;
            // a bare HOST:PORT listens on UDP; anything else is a rust-mavlink address
            let scheme = listen.split(':').next().unwrap_or("");
            let address = match scheme {
                "udpin" | "udpout" | "udpbcast" | "tcpin" | "tcpout" | "serial" => listen.clone(),
                _ => format!("udpin:{listen}"),
            };
            let mut link = Link::open(&address, (1, 1), false)
                .with_context(|| format!("cannot listen on `{address}`"))?;
            let stop = AtomicBool::new(false);
            let r = vehicle.run(&mut link, &stop);
            let m = &r.metrics;
            emitln(&format!(
                "{} slots scored: f1 {:.1} bit, f2 {:.1} J, f1/f2 {:.4} bit/J, final Jain {:.4}; \
                 {} setpoints ({} outside the area), {} dropped, {} blacked out; final mode {}, landed {}",
                r.slots_scored,
                m.f1,
                m.f2,
                m.f1_over_f2,
                m.final_jain,
                r.setpoints,
                r.setpoints_outside_area,
                r.dropped,
                r.blacked_out,
                r.final_mode,
                r.landed
            ))?;
            if let Some(p) = out {
                write_json(&p, &r)?;
            }
        }
        Command::Quantize {
            policy: path,
            out,
            scenario,
            samples,
            episodes,
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            if episodes == 0 || samples == 0 {
                bail!("--episodes and --samples must be at least 1");
            }
            let blob =
                std::fs::read(&path).with_context(|| format!("{}: cannot read", path.display()))?;
            let q8 = aerocharge_train::export::quantize_blob(&blob)
                .with_context(|| path.display().to_string())?;
            std::fs::write(&out, &q8)
                .with_context(|| format!("{}: cannot write", out.display()))?;
            let mut f = aerocharge_train::export::KernelPolicy::new(&blob, &s)
                .with_context(|| path.display().to_string())?;
            let mut q = aerocharge_train::export::KernelPolicy::new(&q8, &s)?;
            let mut r = aerocharge_core::rng::seeded(1);
            let dim = s.observation_len();
            let (mut worst, mut sum) = (0.0f32, 0.0f64);
            for _ in 0..samples {
                let obs: Vec<f32> = (0..dim)
                    .map(|_| aerocharge_core::rng::uniform(&mut r))
                    .collect();
                let (a, b) = (f.act_obs(&obs)?, q.act_obs(&obs)?);
                for j in 0..3 {
                    let e = (a[j] - b[j]).abs();
                    worst = worst.max(e);
                    sum += e as f64;
                }
            }
            // and along the float policy's own trajectories (the states it flies)
            let (mut worst_traj, mut sum_traj, mut n_traj) = (0.0f32, 0.0f64, 0usize);
            let mut env = aerocharge_core::Env::new(s.clone())?;
            let mut obs = [0.0f32; aerocharge_core::OBS_MAX];
            let mut seed = 0;
            while n_traj < samples {
                env.reset(seed);
                seed += 1;
                while !env.is_done() && n_traj < samples {
                    let n = env.observe(&mut obs)?;
                    let (a, b) = (f.act_obs(&obs[..n])?, q.act_obs(&obs[..n])?);
                    for j in 0..3 {
                        let e = (a[j] - b[j]).abs();
                        worst_traj = worst_traj.max(e);
                        sum_traj += e as f64;
                    }
                    n_traj += 1;
                    env.step(a)?;
                }
            }
            let ef = evaluate::evaluate(&s, "f32", &mut f, episodes, 0, || {})?;
            let eq = evaluate::evaluate(&s, "int8", &mut q, episodes, 0, || {})?;
            let (f1f, f1q) = (
                ef.get("f1").map_or(0.0, |x| x.mean),
                eq.get("f1").map_or(0.0, |x| x.mean),
            );
            emitln(&format!(
                "{}: {} bytes (float {} bytes); action error over {samples} uniform observations: max {worst:.3e}, mean {:.3e}",
                out.display(),
                q8.len(),
                blob.len(),
                sum / (3 * samples) as f64
            ))?;
            emitln(&format!(
                "action error along the float policy's trajectories ({samples} states): max {worst_traj:.3e}, mean {:.3e}",
                sum_traj / (3 * samples) as f64
            ))?;
            emitln(&format!(
                "f1 over {episodes} episodes: float {f1f:.1}, int8 {f1q:.1} ({:+.2} %)",
                100.0 * (f1q - f1f) / f1f.abs().max(1e-9)
            ))?;
        }
        Command::Diagnose {
            run,
            episodes,
            bucket,
            out,
        } => {
            let ck = train::Checkpoint::read(&run)?;
            let od = ck.scenario.observation_len();
            let aerocharge_train::algo::Learner::Sac(mut sac) =
                ck.config.learner(ck.learner.clone(), od)
            else {
                bail!("{}: diagnose reads SAC runs only", run.display());
            };
            let mut rng = aerocharge_core::rng::seeded(0xD1A6);
            let rep = aerocharge_train::diagnose::q_against_mc(
                &mut sac,
                &ck.scenario,
                episodes.max(1),
                train::EVAL_SEED,
                ck.config.reward_scale,
                bucket,
                &mut rng,
            )?;
            emit(&rep.table())?;
            if let Some(path) = out {
                write_json(&path, &rep)?;
            }
        }
        Command::Bench {
            what: BenchCommand::Env { scenario, steps },
        } => {
            let s = scenario_file::load(scenario.as_deref())?;
            if steps == 0 {
                bail!("--steps must be at least 1");
            }
            let b = bench::env_steps(&s, steps)?;
            emitln(&format!(
                "env: {} steps in {:.3} s = {:.0} steps/s ({:.1} ns/step), N = {}, channel {:?}, observation {:?}",
                b.steps, b.seconds, b.steps_per_s, b.ns_per_step, s.n_sensors, s.channel, s.observation
            ))?;
        }
        Command::Bench {
            what:
                BenchCommand::Train {
                    algo,
                    updates,
                    hidden,
                    threads,
                },
        } => {
            let Some(preset) = train::TrainConfig::preset(&algo) else {
                bail!("--algo `{algo}`: unknown; choose sac-ppv, sac, td3, tqc or ppo");
            };
            if algo == "ppo" {
                for threads in [1, 2] {
                    let b = bench::train_steps("ppo", &preset.ppo.hidden, 20, threads)?;
                    emitln(&format!(
                        "ppo {:?} end to end, {threads} thread(s): {:.1} env steps/s ({} steps, a 2048-step rollout of 10 epochs x 32 minibatches every 2048)",
                        preset.ppo.hidden, b.steps_per_s, b.steps
                    ))?;
                }
                return Ok(());
            }
            let all_threads = threads.is_none() && hidden.is_none();
            let threads: Vec<usize> = threads.map(|t| vec![t]).unwrap_or(vec![1, 2]);
            let widths: Vec<Vec<usize>> = hidden
                .map(|h| vec![h])
                .unwrap_or(vec![vec![256, 256], vec![64, 64]]);
            if algo != "sac-ppv" && algo != "sac" {
                for &threads in &threads {
                    for hidden in &widths {
                        let mut cfg = train::TrainConfig {
                            threads,
                            ..preset.clone()
                        };
                        cfg.set_hidden(hidden.clone());
                        let b = bench::learner_updates(&cfg, 42, updates);
                        emitln(&format!(
                            "{algo} {hidden:?} batch 256, {threads} thread(s): {:.1} updates/s",
                            b.updates_per_s
                        ))?;
                    }
                }
                return Ok(());
            }
            for &threads in &threads {
                for hidden in &widths {
                    let cfg = aerocharge_train::algo::sac::SacConfig {
                        hidden: hidden.clone(),
                        ..preset.sac.clone()
                    };
                    let b = bench::sac_updates(&cfg, 42, 256, updates, threads == 2);
                    emitln(&format!(
                        "{algo} {:?} batch 256, {} thread(s){}: {:.1} updates/s, {:.1} GFLOP/s",
                        hidden,
                        threads,
                        if threads == 2 {
                            " (critics in parallel)"
                        } else {
                            ""
                        },
                        b.updates_per_s,
                        b.gflops
                    ))?;
                }
            }
            if !all_threads || algo != "sac-ppv" {
                return Ok(());
            }
            for threads in [1, 2] {
                let b = bench::train_steps("sac-ppv", &[256, 256], 2, threads)?;
                emitln(&format!(
                    "training end to end, 256-256, {} thread(s): {:.1} env steps/s ({} steps, one update each)",
                    threads, b.steps_per_s, b.steps
                ))?;
            }
        }
    }
    Ok(())
}

/// Writes `text` to stdout. A closed pipe (`aerocharge scenario | head`)
/// ends the program quietly, as it would a shell tool, instead of panicking.
fn emit(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        other => Ok(other?),
    }
}

/// [`emit`] with a newline.
fn emitln(line: &str) -> Result<()> {
    emit(&format!("{line}\n"))
}

fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {what} ({{per_sec}}, ETA {{eta}})"
        ))
        .expect("a valid template"),
    );
    bar
}

/// `A<sep>B` as two numbers, for `--flag`; errors name the flag and the
/// expected form.
fn parse_pair<T>(flag: &str, s: &str, sep: &str, form: &str) -> Result<(T, T)>
where
    T: std::str::FromStr,
    T::Err: std::error::Error + Send + Sync + 'static,
{
    let (a, b) = s
        .split_once(sep)
        .with_context(|| format!("{flag} `{s}`: expected {form}"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<T>()
            .with_context(|| format!("{flag} `{s}`: `{v}` is not a number"))
    };
    Ok((p(a)?, p(b)?))
}

/// `T0..T1` in seconds.
fn parse_interval(s: &str) -> Result<(f64, f64)> {
    parse_pair("--blackout", s, "..", "T0..T1 in seconds")
}

/// `X,Y` in metres.
fn parse_point(s: &str) -> Result<[f32; 2]> {
    let (x, y) = parse_pair("--origin", s, ",", "X,Y in metres")?;
    Ok([x, y])
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))
}
