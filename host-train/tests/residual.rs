//! The residual corrections of docs/learning.md ("Residual on the planner",
//! "Learned dwell") give the numbers their committed tables report, and
//! beat the planner where those say they do.

use std::path::PathBuf;

use aerocharge_core::Metric;
use aerocharge_train::evaluate::evaluate;
use aerocharge_train::export::KernelPolicy;
use aerocharge_train::planner::Planner;

/// The first `metric` row's mean in `text` (the residual's table).
fn committed(text: &str, metric: &str) -> f64 {
    let line = text
        .lines()
        .find(|l| l.split_whitespace().next() == Some(metric))
        .unwrap_or_else(|| panic!("{metric} in the committed table"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn the_committed_corrections_give_their_numbers_and_beat_the_planner() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("docs/results/residual");
    for (motion, scenario) in [
        ("ideal", "scenario.toml"),
        ("copter", "scenario-copter.toml"),
    ] {
        let sc = aerocharge_train::scenario_file::load(Some(
            &root.join("docs/results/operator-bc").join(scenario),
        ))
        .unwrap();
        let blob = std::fs::read(dir.join(format!("es-{motion}.bin"))).unwrap();
        let text = std::fs::read_to_string(dir.join(format!("evaluate-{motion}.txt"))).unwrap();
        // its header says it is a residual of rho 0.3 (format version 2)
        let mut p = KernelPolicy::new(&blob, &sc).unwrap();
        assert_eq!(p.rho(), Some(0.3));
        let es = evaluate(&sc, "es", &mut p, 100, 0, || {}).unwrap();
        assert_eq!(p.refused, 0);
        let planner = evaluate(&sc, "planner", &mut Planner::default(), 100, 0, || {}).unwrap();
        let mean = |e: &aerocharge_train::evaluate::Evaluation, m| e.get(m).unwrap().mean;
        for (m, name) in [
            (Metric::F1Cumulative, "f1_cumulative"),
            (Metric::TotalDataBits, "total_data_bits"),
            (Metric::FinalJain, "final_jain"),
        ] {
            let want = committed(&text, name);
            let got = mean(&es, m);
            assert!(
                (got - want).abs() <= 1e-6 * want.abs() + 1e-4,
                "{motion} {name}: {got} against the committed {want}"
            );
        }
        // above the planner, the 95 % intervals apart, on f1 and data
        for m in [Metric::F1Cumulative, Metric::TotalDataBits] {
            let (a, b) = (es.get(m).unwrap(), planner.get(m).unwrap());
            assert!(a.mean - a.ci95 > b.mean + b.ci95, "{motion} {m:?}");
        }
    }
}

#[test]
fn the_shipped_default_meets_every_part_3_target_under_copter_motion() {
    // policies/default.bin (the validated ES residual) on its own
    // scenario, 100 evaluation episodes, against the planner and the tour:
    // cumulative f1 and total data above both with the 95 % intervals
    // apart, final Jain no lower, f2 at most 5 % above, 0 border slots;
    // and the numbers of policies/default-evaluate.txt
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let sc =
        aerocharge_train::scenario_file::load(Some(&root.join("policies/default.toml"))).unwrap();
    assert_eq!(sc.motion, aerocharge_core::MotionMode::Copter);
    let blob = std::fs::read(root.join("policies/default.bin")).unwrap();
    let text = std::fs::read_to_string(root.join("policies/default-evaluate.txt")).unwrap();
    let mut p = KernelPolicy::new(&blob, &sc).unwrap();
    assert_eq!(p.rho(), Some(0.3), "the shipped policy is a residual");
    let ours = evaluate(&sc, "default", &mut p, 100, 0, || {}).unwrap();
    assert_eq!(p.refused, 0);
    let mut tour = aerocharge_train::policy::baseline("tour").unwrap();
    let baselines = [
        evaluate(&sc, "planner", &mut Planner::default(), 100, 0, || {}).unwrap(),
        evaluate(&sc, "tour", tour.as_mut(), 100, 0, || {}).unwrap(),
    ];
    let stat = |e: &aerocharge_train::evaluate::Evaluation, m| *e.get(m).unwrap();
    for (m, name) in [
        (Metric::F1Cumulative, "f1_cumulative"),
        (Metric::TotalDataBits, "total_data_bits"),
        (Metric::FinalJain, "final_jain"),
        (Metric::F2, "f2"),
    ] {
        let want = committed(&text, name);
        let got = stat(&ours, m).mean;
        assert!(
            (got - want).abs() <= 1e-6 * want.abs() + 1e-4,
            "{name}: {got} against the committed {want}"
        );
    }
    for b in &baselines {
        for m in [Metric::F1Cumulative, Metric::TotalDataBits] {
            let (a, c) = (stat(&ours, m), stat(b, m));
            assert!(
                a.mean - a.ci95 > c.mean + c.ci95,
                "{m:?} against {}",
                b.policy
            );
        }
        let jain = |e| stat(e, Metric::FinalJain).mean;
        assert!(jain(&ours) >= jain(b), "final Jain against {}", b.policy);
        let f2 = |e| stat(e, Metric::F2).mean;
        assert!(f2(&ours) <= 1.05 * f2(b), "f2 against {}", b.policy);
    }
    assert_eq!(stat(&ours, Metric::BorderSlots).mean, 0.0);
}

#[test]
fn the_shipped_any_layout_policy_gives_its_layout_table_and_what_it_does_and_does_not_meet() {
    // policies/any-layout.bin (an ensemble of three learned-dwell runs) on the first 100
    // evaluation layouts, 10 episodes each, against the planner, layout by
    // layout: the numbers of policies/any-layout-layouts.txt, and the part
    // of issue 20's part 4 that table shows met (docs/learning.md, "Learned
    // dwell": the rest is not)
    use aerocharge_train::layouts::{evaluate_layouts, paired, LayoutPlan, EVAL_LAYOUT_SEED};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let sc = aerocharge_train::scenario_file::load(Some(
        &root.join("policies/any-layout-scenario.toml"),
    ))
    .unwrap();
    let blob = std::fs::read(root.join("policies/any-layout.bin")).unwrap();
    let header = aerocharge_core::weights::Blob::read(&blob)
        .unwrap()
        .0
        .header;
    assert_eq!(
        header.action,
        aerocharge_core::weights::ActionMode::ResidualDwell { rho: 0.3 }
    );
    let plan = LayoutPlan {
        layouts: 100,
        layout_seed: EVAL_LAYOUT_SEED,
        episodes: 10,
        seed: 0,
    };
    let mut p = KernelPolicy::new(&blob, &sc).unwrap();
    let ours = evaluate_layouts(&sc, "any-layout", &mut p, plan, || {}).unwrap();
    assert_eq!(p.refused, 0);
    let planner = evaluate_layouts(&sc, "planner", &mut Planner::default(), plan, || {}).unwrap();
    let rows = paired(&ours, &planner).unwrap();
    let text = std::fs::read_to_string(root.join("policies/any-layout-layouts.txt")).unwrap();
    let row = |m: Metric| rows.iter().find(|r| r.metric == m).unwrap();
    for m in [
        Metric::F1Cumulative,
        Metric::TotalDataBits,
        Metric::FinalJain,
        Metric::F2,
    ] {
        // the first block's row: metric, ours +- ci, planner's +- ci, diff +- ci, better, worse
        let cols: Vec<&str> = text
            .lines()
            .find(|l| l.split_whitespace().next() == Some(m.name()))
            .unwrap()
            .split_whitespace()
            .collect();
        let want: f64 = cols[7].parse().unwrap();
        let got = row(m).diff.mean;
        assert!(
            (got - want).abs() <= 1e-6 * want.abs() + 1e-3,
            "{}: {got} against the committed {want}",
            m.name()
        );
        assert_eq!(row(m).better.to_string(), cols[10], "{}", m.name());
    }
    // met: cumulative f1 and total data above the planner's, the paired
    // intervals above 0; better on at least 80 of the 100 layouts; final
    // Jain no lower; less energy; never on the border
    let f1 = row(Metric::F1Cumulative);
    assert!(f1.diff.mean - f1.diff.ci95 > 0.0);
    let data = row(Metric::TotalDataBits);
    assert!(data.diff.mean - data.diff.ci95 > 0.0);
    assert!(f1.better >= 80, "better on {} of 100", f1.better);
    assert!(row(Metric::FinalJain).diff.mean >= 0.0);
    assert!(row(Metric::F2).diff.mean < 0.0);
    let border = ours
        .summary
        .iter()
        .find(|s| s.metric == Metric::BorderSlots)
        .unwrap();
    assert_eq!(border.summary.max, 0.0);
}

#[test]
fn softening_a_learned_dwell_scales_its_dwell_output_and_nothing_else() {
    // export::soften_dwell: u3 = tanh(alpha y3), u1 and u2 untouched, on
    // the scaled 64-hidden run's blob; and what it refuses, by name
    use aerocharge_train::export::{quantize_blob, soften_dwell, ExportError};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let sc = aerocharge_train::scenario_file::load(Some(
        &root.join("policies/any-layout-scenario.toml"),
    ))
    .unwrap();
    let blob =
        std::fs::read(root.join("docs/results/operator-any-layout/h64-scaled/policy-best.bin"))
            .unwrap();
    assert_eq!(
        soften_dwell(&blob, 1.0).unwrap(),
        blob,
        "alpha 1: the same bytes"
    );
    let (zero, half) = (
        soften_dwell(&blob, 0.0).unwrap(),
        soften_dwell(&blob, 0.5).unwrap(),
    );
    assert_eq!(zero.len(), blob.len());
    let mut kernels = [&blob, &zero, &half].map(|b| KernelPolicy::new(b, &sc).unwrap());
    let mut r = aerocharge_core::rng::seeded(7);
    let n = sc.observation_len() + 3;
    let mut moved = 0;
    for _ in 0..500 {
        let obs: Vec<f32> = (0..n)
            .map(|_| 2.0 * aerocharge_core::rng::uniform(&mut r) - 1.0)
            .collect();
        let [u, u0, uh] = kernels.each_mut().map(|k| k.act_obs(&obs).unwrap());
        assert_eq!(u[..2], u0[..2], "the move, bit for bit");
        assert_eq!(u[..2], uh[..2], "the move, bit for bit");
        assert_eq!(u0[2], 0.0, "alpha 0: the planner's own dwell");
        if u[2].abs() < 0.999 {
            let want = (0.5 * u[2].atanh()).tanh();
            assert!((uh[2] - want).abs() < 2e-5, "{} against {want}", uh[2]);
            moved += usize::from(u[2].abs() > 0.05);
        }
    }
    assert!(moved > 100, "the inputs reach the dwell output: {moved}");
    for alpha in [-0.1, 1.5, f32::NAN] {
        assert!(matches!(
            soften_dwell(&blob, alpha),
            Err(ExportError::Alpha(_))
        ));
    }
    let default = std::fs::read(root.join("policies/default.bin")).unwrap();
    let err = soften_dwell(&default, 0.5).unwrap_err();
    assert!(matches!(err, ExportError::NotDwell(_)), "{err}");
    assert!(err.to_string().contains("learned-dwell"), "{err}");
    assert!(
        soften_dwell(&blob[..blob.len() / 2], 0.5).is_err(),
        "truncated"
    );
    assert!(
        soften_dwell(&quantize_blob(&blob).unwrap(), 0.5).is_err(),
        "int8"
    );
}

#[test]
fn the_softened_blob_is_the_scaled_64_hidden_run_softened_by_half() {
    // docs/learning.md, "Softening the learned dwell": the blob chosen by
    // the rule of docs/results/operator-any-layout/softened/rule.txt, the
    // shipped any-layout.bin until the ensemble replaced it
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let d = root.join("docs/results/operator-any-layout");
    let run = std::fs::read(d.join("h64-scaled/policy-best.bin")).unwrap();
    let softened = std::fs::read(d.join("softened/any-layout-softened.bin")).unwrap();
    assert_eq!(
        aerocharge_train::export::soften_dwell(&run, 0.5).unwrap(),
        softened
    );
}

#[test]
fn the_shipped_any_layout_policy_is_the_ensemble_of_three_runs() {
    // docs/learning.md, "An ensemble of runs": the blob chosen by the rule
    // of docs/results/operator-any-layout/ensemble/rule.txt is the mean of
    // the scaled 64-hidden run, its seed-230 replicate and its
    // `--data-weight 2` twin, a 90-192-3 network, byte for byte
    use aerocharge_train::export::ensemble;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let d = root.join("docs/results/operator-any-layout");
    let members: Vec<Vec<u8>> = ["h64-scaled", "h64-s230", "h64-w2"]
        .iter()
        .map(|r| std::fs::read(d.join(r).join("policy-best.bin")).unwrap())
        .collect();
    let refs: Vec<&[u8]> = members.iter().map(Vec::as_slice).collect();
    let shipped = std::fs::read(root.join("policies/any-layout.bin")).unwrap();
    assert_eq!(ensemble(&refs).unwrap(), shipped);
    let header = aerocharge_core::weights::Blob::read(&shipped)
        .unwrap()
        .0
        .header;
    assert_eq!(&header.sizes[..], &[90, 192, 3]);
}

#[test]
fn a_dwell_softened_to_zero_keeps_the_planners_own_dwell_every_slot() {
    // soften_dwell(blob, 0) is the ablation "the move alone"
    // (docs/learning.md, "What the learned dwell chose"): along whole
    // episodes the leave fraction in force stays the planner's own, while
    // the blob itself moves it; the planner's own action is exposed before
    // the correction
    use aerocharge_core::planner::PlannerConfig;
    use aerocharge_train::export::soften_dwell;
    use aerocharge_train::policy::Policy;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let sc = aerocharge_train::scenario_file::load(Some(
        &root.join("policies/any-layout-scenario.toml"),
    ))
    .unwrap();
    let own = PlannerConfig::default().copter_leave_fraction;
    let blob = std::fs::read(root.join("policies/any-layout.bin")).unwrap();
    let zero = soften_dwell(&blob, 0.0).unwrap();
    let mut env = aerocharge_core::Env::new(sc.clone()).unwrap();
    for (bytes, keeps) in [(&zero, true), (&blob, false)] {
        let mut p = KernelPolicy::new(bytes, &sc).unwrap();
        let (mut same, mut slots, mut corrected) = (0, 0, 0);
        for seed in 0..2 {
            env.reset(seed);
            p.reset(&env, seed);
            while !env.is_done() {
                let a = p.act(&env);
                let b = p.planner_action().unwrap();
                corrected += usize::from(a[..2] != b[..2]);
                same += usize::from(p.leave_fraction() == Some(own));
                slots += 1;
                env.step(a).unwrap();
            }
        }
        assert!(
            corrected > slots / 2,
            "the move is corrected: {corrected} of {slots}"
        );
        if keeps {
            assert_eq!(same, slots, "alpha 0 keeps the planner's dwell");
        } else {
            assert!(
                same < slots / 10,
                "the blob sets its own: {same} of {slots}"
            );
        }
    }
}
