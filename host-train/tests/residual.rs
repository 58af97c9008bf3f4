//! The residual corrections of docs/learning.md ("Residual on the planner")
//! give the numbers docs/results/residual/evaluate-{ideal,copter}.txt
//! reports, and beat the planner on the same 100 evaluation episodes.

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
