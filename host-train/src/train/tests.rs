//! The training loop's tests: configs, determinism, resume, every algorithm.

use super::*;

#[test]
fn every_algorithm_is_validated_and_only_its_table_is_read() {
    // PPO's minibatch of 0 once reached chunks(0) and panicked
    let mut cfg = TrainConfig::preset("ppo").unwrap();
    if let AlgoConfig::Ppo(c) = &mut cfg.algo {
        c.minibatch = 0;
    }
    assert_eq!(
        cfg.validate().unwrap_err().to_string(),
        "train config field `ppo.minibatch`: allowed 1..=rollout"
    );
    let mut cfg = TrainConfig::preset("td3").unwrap();
    if let AlgoConfig::Td3(c) = &mut cfg.algo {
        c.gamma = 1.5;
    }
    assert!(cfg
        .validate()
        .unwrap_err()
        .to_string()
        .contains("td3.gamma"));
    let mut cfg = TrainConfig::preset("tqc").unwrap();
    if let AlgoConfig::Tqc(c) = &mut cfg.algo {
        c.drop_per_critic = c.n_quantiles;
    }
    assert!(cfg
        .validate()
        .unwrap_err()
        .to_string()
        .contains("tqc.drop_per_critic"));
    // config.toml holds the chosen algorithm's table only, and reads back
    let dir = tmp("tables");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = TrainConfig::preset("td3").unwrap();
    let text = config_toml(&cfg, &Scenario::default());
    assert!(
        text.contains("[train.td3]") && !text.contains("[train.sac]"),
        "{text}"
    );
    let path = dir.join("td3.toml");
    std::fs::write(&path, &text).unwrap();
    assert_eq!(load_train_config(&path).unwrap(), cfg);
    // another algorithm's table is refused, not silently dropped
    std::fs::write(
        &path,
        "[train]\nalgo = \"td3\"\n[train.sac]\npfam = false\n",
    )
    .unwrap();
    let e = load_train_config(&path).unwrap_err().to_string();
    assert!(e.contains("[train.sac] is given but algo = \"td3\""), "{e}");
    // and a checkpoint's config round-trips through postcard
    let bytes = postcard::to_allocvec(&cfg).unwrap();
    assert_eq!(postcard::from_bytes::<TrainConfig>(&bytes).unwrap(), cfg);
}

#[test]
fn csv_headers_are_the_rows_fields() {
    assert_eq!(
        crate::csv_row::header(&MetricsRow::default()),
        METRICS_HEADER
    );
    assert_eq!(crate::csv_row::header(&EvalRow::default()), EVAL_HEADER);
}

/// The SAC settings of a SAC config.
fn sac(cfg: &mut TrainConfig) -> &mut SacConfig {
    cfg.algo.sac_mut().expect("a SAC config")
}
use aerocharge_core::weights::Head;

fn tiny() -> (TrainConfig, Scenario) {
    let mut cfg = TrainConfig::preset("sac-ppv").unwrap();
    cfg.episodes = 6;
    cfg.batch = 32;
    cfg.buffer = 10_000;
    cfg.learning_starts = 40;
    cfg.eval_every = 3;
    cfg.eval_episodes = 2;
    cfg.checkpoint_every = 3;
    sac(&mut cfg).hidden = vec![16, 16];
    cfg.seed = 5;
    let sc = Scenario {
        slots: 20,
        n_sensors: 5,
        ..Scenario::default()
    };
    (cfg, sc)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerocharge-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// metrics.csv without its last column (wall seconds).
fn metrics(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_owned())
        .collect()
}

fn run(cfg: &TrainConfig, sc: &Scenario, dir: &Path) {
    let mut t = Trainer::new(cfg.clone(), sc.clone(), dir).unwrap();
    while !t.finished() {
        t.episode().unwrap();
    }
}

#[test]
fn same_seed_same_metrics_and_every_file() {
    let (cfg, sc) = tiny();
    let (a, b) = (tmp("a"), tmp("b"));
    run(&cfg, &sc, &a);
    run(&cfg, &sc, &b);
    let ma = metrics(&a);
    assert_eq!(ma.len(), 7);
    assert_eq!(ma, metrics(&b));
    assert_eq!(
        std::fs::read(a.join("policy.bin")).unwrap(),
        std::fs::read(b.join("policy.bin")).unwrap()
    );
    let eval = std::fs::read_to_string(a.join("eval.csv")).unwrap();
    assert_eq!(eval.lines().count(), 3, "{eval}");
    assert!(std::fs::read_to_string(a.join("config.toml"))
        .unwrap()
        .contains("[scenario]"));
    // the exported policy flies through the kernel
    let blob = std::fs::read(a.join("policy.bin")).unwrap();
    assert!(KernelPolicy::new(&blob, &sc).is_ok());
    // an update happened: the critic loss column is non-zero at the end
    let last: Vec<&str> = ma[6].split(',').collect();
    assert!(last[9].parse::<f64>().unwrap() > 0.0);
    // one thread or two: the same run
    let d = tmp("d");
    run(
        &TrainConfig {
            threads: 1,
            ..cfg.clone()
        },
        &sc,
        &d,
    );
    assert_eq!(ma, metrics(&d));
    // another seed gives another run
    let c = tmp("c");
    run(&TrainConfig { seed: 6, ..cfg }, &sc, &c);
    assert_ne!(ma, metrics(&c));
}

/// Plain SAC acting the tour for the whole run (no update happens).
fn tour_only() -> (TrainConfig, Scenario) {
    let (mut cfg, sc) = tiny();
    cfg.per = false;
    sac(&mut cfg).pfam = false;
    sac(&mut cfg).vrc = false;
    cfg.warmup = Warmup::Tour;
    cfg.warmup_epsilon = 0.0;
    cfg.episodes = 2;
    cfg.learning_starts = 1_000;
    (cfg, sc)
}

/// The tour's per-slot rewards in training episode `k` of `cfg`.
fn tour_rewards(cfg: &TrainConfig, sc: &Scenario, k: u64) -> Vec<f32> {
    demo_rewards(&mut crate::policy::Tour::default(), cfg, sc, k)
}

/// `demo`'s per-slot rewards in training episode `k` of `cfg`.
fn demo_rewards(
    demo: &mut dyn crate::policy::Policy,
    cfg: &TrainConfig,
    sc: &Scenario,
    k: u64,
) -> Vec<f32> {
    let mut env = Env::new(sc.clone()).unwrap();
    let seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(k);
    env.reset(seed);
    demo.reset(&env, seed);
    let mut r = Vec::new();
    while !env.is_done() {
        let u = demo.act(&env);
        r.push(env.step(u).unwrap().reward);
    }
    r
}

#[test]
fn planner_warmup_acts_the_planner() {
    let (mut cfg, sc) = tour_only();
    cfg.warmup = Warmup::Planner;
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &tmp("planwarm")).unwrap();
    t.episode().unwrap();
    t.episode().unwrap();
    let mut want = demo_rewards(&mut crate::planner::Planner::default(), &cfg, &sc, 0);
    want.extend(demo_rewards(
        &mut crate::planner::Planner::default(),
        &cfg,
        &sc,
        1,
    ));
    assert_eq!(t.ck.replay.buffer().rewards(), &want[..]);
    // not the tour's: the demonstrations differ
    let tour = tour_rewards(&cfg, &sc, 0);
    assert_ne!(&want[..tour.len()], &tour[..]);
}

#[test]
fn demonstrations_are_marked_and_behaviour_cloning_needs_them() {
    // every warm-up step the planner chose is a demonstration, none of the
    // uniform ones (about half at warmup_epsilon = 0.5)
    let (mut cfg, sc) = tour_only();
    cfg.warmup = Warmup::Planner;
    cfg.warmup_epsilon = 0.5;
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &tmp("demomark")).unwrap();
    t.episode().unwrap();
    let marks = t.ck.replay.buffer().demo_marks().to_vec();
    let n = marks.iter().filter(|&&m| m == 1.0).count();
    assert_eq!(marks.len(), sc.slots as usize);
    assert!(n > 0 && n < marks.len(), "{n} of {}", marks.len());
    assert!(marks.iter().all(|&m| m == 0.0 || m == 1.0));
    // with no uniform actions, all are demonstrations
    cfg.warmup_epsilon = 0.0;
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &tmp("demomark0")).unwrap();
    t.episode().unwrap();
    assert!(t.ck.replay.buffer().demo_marks().iter().all(|&m| m == 1.0));
    // a uniform warm-up demonstrates nothing
    cfg.warmup = Warmup::Uniform;
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &tmp("demomarku")).unwrap();
    t.episode().unwrap();
    assert!(t.ck.replay.buffer().demo_marks().iter().all(|&m| m == 0.0));
    // and behaviour cloning without demonstrations is refused by name
    sac(&mut cfg).bc_weight = 0.4;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("sac.bc_weight") && e.contains("planner"), "{e}");
    cfg.warmup = Warmup::Planner;
    cfg.warmup_epsilon = 1.0;
    assert!(cfg.validate().is_err());
    cfg.warmup_epsilon = 0.3;
    assert!(cfg.validate().is_ok());
    sac(&mut cfg).bc_weight = f64::NAN;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("sac.bc_weight") && e.contains(">= 0"), "{e}");
}

#[test]
fn the_demonstrator_takes_over_from_the_learners_state() {
    // after a warm-up of one episode, demo_share = 1 hands every episode to
    // the planner at a drawn slot: the learner's actions before it (not
    // marked), the planner's re-planned from the state reached after it
    // (all marked, as warmup_epsilon = 0)
    let (mut cfg, sc) = tour_only();
    cfg.warmup = Warmup::Planner;
    cfg.learning_starts = sc.slots as usize;
    cfg.batch = 8;
    cfg.episodes = 4;
    cfg.demo_share = 1.0;
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &tmp("takeover")).unwrap();
    for _ in 0..4 {
        t.episode().unwrap();
    }
    let buf = t.ck.replay.buffer();
    let marks = buf.demo_marks().to_vec();
    let t_len = sc.slots as usize;
    assert_eq!(marks.len(), 4 * t_len);
    assert!(marks[..t_len].iter().all(|&m| m == 1.0));
    let mut froms = Vec::new();
    for k in 1..4 {
        let ep = &marks[k * t_len..(k + 1) * t_len];
        let from = ep.iter().position(|&m| m == 1.0).expect("a takeover slot");
        assert!(ep[from..].iter().all(|&m| m == 1.0), "episode {k}: {ep:?}");
        froms.push(from);
        // replay the stored actions: the marked ones are a fresh planner's
        // on the state the learner's actions reached
        let mut b = crate::replay::Batch::default();
        buf.gather(&(k * t_len..(k + 1) * t_len).collect::<Vec<_>>(), &mut b);
        let mut env = Env::new(sc.clone()).unwrap();
        let seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(k as u64);
        env.reset(seed);
        let mut planner = crate::planner::Planner::default();
        for slot in 0..t_len {
            let a: [f32; 3] = b.act[3 * slot..3 * slot + 3].try_into().unwrap();
            if slot == from {
                planner.reset(&env);
            }
            if slot >= from {
                assert_eq!(a, planner.act(&env), "episode {k}, slot {slot}");
            }
            env.step(a).unwrap();
        }
    }
    // the slots are drawn, not fixed
    assert!(froms.iter().any(|&f| f != froms[0]), "{froms:?}");
    // with demo_share = 0 nothing after the warm-up is marked
    cfg.demo_share = 0.0;
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &tmp("takeover0")).unwrap();
    for _ in 0..2 {
        t.episode().unwrap();
    }
    assert!(t.ck.replay.buffer().demo_marks()[t_len..]
        .iter()
        .all(|&m| m == 0.0));
    // and the option is checked by name
    cfg.demo_share = 1.5;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("demo_share") && e.contains("[0, 1]"), "{e}");
    cfg.demo_share = 0.5;
    cfg.warmup = Warmup::Uniform;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("demo_share") && e.contains("planner"), "{e}");
}

#[test]
fn tour_warmup_acts_the_tour_and_reward_scale_scales() {
    let (mut cfg, sc) = tour_only();
    let dir = tmp("tourwarm");
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
    t.episode().unwrap();
    let want = tour_rewards(&cfg, &sc, 0);
    assert_eq!(t.ck.replay.buffer().rewards(), &want[..]);
    cfg.reward_scale = 2.5;
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
    t.episode().unwrap();
    let got = t.ck.replay.buffer().rewards();
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(*g, (*w as f64 * 2.5) as f32);
    }
}

#[test]
fn n_step_stores_discounted_sums() {
    let (mut cfg, sc) = tour_only();
    cfg.n_step = 3;
    let dir = tmp("nstep");
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
    t.episode().unwrap();
    let r = tour_rewards(&cfg, &sc, 0);
    let got = t.ck.replay.buffer().rewards();
    assert_eq!(
        got.len(),
        r.len() - 2,
        "the last n - 1 slots are not stored"
    );
    let g = cfg.gamma();
    for (k, x) in got.iter().enumerate() {
        let want = r[k] as f64 + g * r[k + 1] as f64 + g * g * r[k + 2] as f64;
        assert!((*x as f64 - want).abs() < 1e-5, "{k}: {x} vs {want}");
    }
    // with VRC or PPO, n-step is refused
    let mut bad = cfg.clone();
    sac(&mut bad).vrc = true;
    assert!(bad.validate().unwrap_err().to_string().contains("n_step"));
}

#[test]
fn updates_per_step_multiplies_the_updates() {
    let (mut cfg, sc) = tiny();
    cfg.episodes = 3;
    for ups in [1, 3] {
        cfg.updates_per_step = ups;
        let dir = tmp(&format!("ups{ups}"));
        let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
        while !t.finished() {
            t.episode().unwrap();
        }
        let Learner::Sac(l) = &t.learner else {
            panic!("sac")
        };
        // 60 steps, learning from step 40 on: 21 steps with updates
        assert_eq!(l.st.updates, 21 * ups as u64);
    }
}

#[test]
fn best_policy_is_the_best_evaluation() {
    let (mut cfg, sc) = tiny();
    cfg.eval_every = 1;
    let dir = tmp("best");
    run(&cfg, &sc, &dir);
    let eval = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
    let f1: Vec<f64> = eval
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    assert_eq!(f1.len(), 6);
    let best: BestEval =
        serde_json::from_str(&std::fs::read_to_string(dir.join("best.json")).unwrap()).unwrap();
    let max = f1.iter().cloned().fold(f64::MIN, f64::max);
    assert_eq!(best.f1_mean, max);
    let first = f1.iter().position(|&x| x == max).unwrap();
    assert_eq!(best.episodes, first + 1);
    let blob = std::fs::read(dir.join("policy-best.bin")).unwrap();
    let mut p = KernelPolicy::new(&blob, &sc).unwrap();
    let e = evaluate(&sc, "best", &mut p, cfg.eval_episodes, EVAL_SEED, || {}).unwrap();
    assert_eq!(
        e.get(Metric::F1).unwrap().mean,
        max,
        "the saved actor is the evaluated one"
    );
}

#[test]
fn a_run_config_loads_back_and_new_fields_are_checked() {
    let (mut cfg, sc) = tiny();
    cfg.n_step = 1;
    sac(&mut cfg).target_entropy = Some(-1.5);
    sac(&mut cfg).vrc_lr = Some(0.1);
    cfg.warmup = Warmup::Tour;
    let dir = tmp("cfg");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("config.toml");
    std::fs::write(&path, config_toml(&cfg, &sc)).unwrap();
    assert_eq!(load_train_config(&path).unwrap(), cfg);
    std::fs::write(&path, "[train]\nreward_scale = 0.0\n").unwrap();
    let e = load_train_config(&path).unwrap_err().to_string();
    assert!(e.contains("reward_scale") && e.contains("> 0"), "{e}");
    std::fs::write(&path, "[train]\nwarmup = \"tuor\"\n").unwrap();
    let e = load_train_config(&path).unwrap_err().to_string();
    assert!(e.contains("tuor"), "{e}");
    for (f, c) in [
        (
            "updates_per_step",
            TrainConfig {
                updates_per_step: 0,
                ..cfg.clone()
            },
        ),
        (
            "warmup_epsilon",
            TrainConfig {
                warmup_epsilon: 1.5,
                ..cfg.clone()
            },
        ),
        (
            "n_step",
            TrainConfig {
                n_step: 0,
                ..cfg.clone()
            },
        ),
    ] {
        assert!(c.validate().unwrap_err().to_string().contains(f), "{f}");
    }
}

#[test]
fn resume_continues_bit_identically() {
    let (cfg, sc) = tiny();
    let (full, part) = (tmp("full"), tmp("part"));
    run(&cfg, &sc, &full);
    // stop after the checkpoint at episode 3 ("killed" after it: the
    // rows of episode 4 are written but not checkpointed)
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &part).unwrap();
    for _ in 0..4 {
        t.episode().unwrap();
    }
    drop(t);
    assert_eq!(metrics(&part).len(), 5);
    let mut t = Trainer::resume(&part, None, None).unwrap();
    assert_eq!(t.ck.episodes_done, 3);
    assert_eq!(
        metrics(&part).len(),
        4,
        "rows after the checkpoint are dropped"
    );
    while !t.finished() {
        t.episode().unwrap();
    }
    assert_eq!(metrics(&full), metrics(&part));
    assert_eq!(
        std::fs::read(full.join("policy.bin")).unwrap(),
        std::fs::read(part.join("policy.bin")).unwrap()
    );
}

#[test]
fn bad_config_and_checkpoint_are_errors() {
    let (mut cfg, sc) = tiny();
    sac(&mut cfg).gamma = 1.0;
    let e = Trainer::new(cfg, sc, &tmp("bad")).err().unwrap();
    assert_eq!(
        e.to_string(),
        "train config field `sac.gamma`: allowed [0, 1)"
    );
    let d = tmp("corrupt");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("checkpoint.bin"), b"not a checkpoint").unwrap();
    assert!(matches!(
        Trainer::resume(&d, None, None),
        Err(TrainError::Checkpoint { .. })
    ));
    assert!(matches!(
        Trainer::resume(&tmp("missing"), None, None),
        Err(TrainError::Io { .. })
    ));
    // an older layout is named by its version (varint 1 leads it)
    std::fs::write(d.join("checkpoint.bin"), [1u8, 0, 0, 0]).unwrap();
    let e = Trainer::resume(&d, None, None).err().unwrap().to_string();
    assert!(
        e.ends_with("not a readable checkpoint (version 1, expected 5)"),
        "{e}"
    );
    // PPO has no warm-up to act the tour in
    let (mut cfg, _) = tiny();
    cfg.algo = AlgoConfig::default_for(Algo::Ppo);
    cfg.per = false;
    cfg.warmup = Warmup::Tour;
    assert!(cfg.validate().unwrap_err().to_string().contains("warmup"));
    cfg.warmup = Warmup::Planner;
    assert!(cfg.validate().unwrap_err().to_string().contains("warmup"));
}

#[test]
fn td3_tqc_and_ppo_train_resume_and_fly() {
    for algo in ["td3", "tqc", "ppo"] {
        let (base, sc) = tiny();
        let mut cfg = TrainConfig::preset(algo).unwrap();
        cfg.episodes = base.episodes;
        cfg.batch = base.batch;
        cfg.buffer = base.buffer;
        cfg.learning_starts = base.learning_starts;
        cfg.eval_every = base.eval_every;
        cfg.eval_episodes = base.eval_episodes;
        cfg.checkpoint_every = base.checkpoint_every;
        cfg.set_hidden(vec![16, 16]);
        if let AlgoConfig::Tqc(c) = &mut cfg.algo {
            c.n_critics = 2;
            c.n_quantiles = 5;
            c.drop_per_critic = 1;
        }
        if let AlgoConfig::Ppo(c) = &mut cfg.algo {
            // rollouts of 30 steps over 20-slot episodes: the checkpoint
            // after episode 3 holds half a rollout, which resume continues
            c.rollout = 30;
            c.minibatch = 8;
            c.epochs = 2;
        }
        let (full, part) = (tmp(&format!("{algo}-full")), tmp(&format!("{algo}-part")));
        run(&cfg, &sc, &full);
        let mut t = Trainer::new(cfg.clone(), sc.clone(), &part).unwrap();
        for _ in 0..3 {
            t.episode().unwrap();
        }
        drop(t);
        let mut t = Trainer::resume(&part, None, None).unwrap();
        while !t.finished() {
            t.episode().unwrap();
        }
        assert_eq!(metrics(&full), metrics(&part), "{algo}");
        let blob = std::fs::read(full.join("policy.bin")).unwrap();
        let net = aerocharge_core::policy::PolicyNet::from_bytes(&blob).unwrap();
        let want = if algo == "td3" {
            Head::Deterministic
        } else {
            Head::Gaussian
        };
        assert_eq!(net.header().head, want);
        assert!(KernelPolicy::new(&blob, &sc).is_ok());
    }
    let mut bad = TrainConfig::preset("tqc").unwrap();
    bad.per = true;
    assert!(bad.validate().is_err());
}

#[test]
fn presets_and_names() {
    assert_eq!(TrainConfig::preset("sac-ppv").unwrap().name(), "sac-ppv");
    let mut c = TrainConfig::preset("sac").unwrap();
    assert_eq!(c.name(), "sac");
    c.per = true;
    assert_eq!(c.name(), "sac+per");
    assert_eq!(TrainConfig::preset("td3").unwrap().name(), "td3");
    assert_eq!(TrainConfig::preset("tqc").unwrap().name(), "tqc");
    assert_eq!(TrainConfig::preset("ppo").unwrap().name(), "ppo");
    assert!(TrainConfig::preset("a2c").is_none());
}

#[test]
fn a_residual_run_corrects_the_planner_and_flies_through_the_kernel() {
    // the warm-up's demonstrations are the correction 0 (the planner flies
    // as it is, so the stored rewards are the planner's), the actor reads
    // the observation plus the planner's action, and the blob is flown as a
    // residual (refused as a plain policy)
    let (mut cfg, sc) = tour_only();
    cfg.warmup = Warmup::Planner;
    cfg.residual = 0.3;
    cfg.learning_starts = sc.slots as usize;
    cfg.batch = 8;
    cfg.episodes = 3;
    let dir = tmp("residual");
    let mut t = Trainer::new(cfg.clone(), sc.clone(), &dir).unwrap();
    t.episode().unwrap();
    let want = demo_rewards(&mut crate::planner::Planner::default(), &cfg, &sc, 0);
    assert_eq!(t.ck.replay.buffer().rewards(), &want[..]);
    let od = sc.observation_len() + 3;
    let stored = t.ck.replay.buffer();
    assert_eq!(stored.obs_dim(), od);
    // every stored action of the warm-up is the correction 0
    assert!(stored.actions().iter().all(|&a| a == 0.0));
    // the last 3 inputs of the first state are the planner's first action
    let env = Env::new(sc.clone()).unwrap();
    let mut first = env.clone();
    first.reset(cfg.seed.wrapping_mul(1_000_003));
    let mut p = crate::planner::Planner::default();
    crate::policy::Policy::reset(&mut p, &first, 0);
    let b = crate::policy::Policy::act(&mut p, &first);
    assert_eq!(&stored.observations()[od - 3..od], &b[..]);
    while !t.finished() {
        t.episode().unwrap();
    }
    let blob = std::fs::read(dir.join("policy.bin")).unwrap();
    let mut k = KernelPolicy::new(&blob, &sc).unwrap();
    assert_eq!(k.rho(), Some(0.3), "the header records the residual");
    let m = crate::evaluate::run_episode(&mut first, &mut k, 0).unwrap();
    assert_eq!(k.refused, 0);
    assert!(m.total_data_bits > 0.0);
    // a plain run writes a plain blob
    let (plain, _) = tiny();
    let pdir = tmp("residual-plain");
    let mut cfg2 = plain.clone();
    cfg2.episodes = 1;
    cfg2.learning_starts = 10_000;
    run(&cfg2, &sc, &pdir);
    let pblob = std::fs::read(pdir.join("policy.bin")).unwrap();
    assert_eq!(KernelPolicy::new(&pblob, &sc).unwrap().rho(), None);
    // the residual's limits are refused by name
    for (bad, what) in [(2.5, "[0, 2]"), (f64::NAN, "[0, 2]")] {
        cfg.residual = bad;
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("residual") && e.contains(what), "{e}");
    }
    cfg.residual = 0.3;
    cfg.warmup = Warmup::Tour;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("residual") && e.contains("tour"), "{e}");
    cfg.warmup = Warmup::Planner;
    cfg.demo_share = 0.5;
    assert!(cfg.validate().unwrap_err().to_string().contains("residual"));
}
