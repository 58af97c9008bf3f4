//! The scenario loader (TOML) on arbitrary text: parsing never panics; a
//! scenario that parses is valid, builds an environment that steps without
//! panicking, and prints as TOML that parses back to the same scenario.
#![no_main]

use std::path::Path;

use aerocharge_core::Env;
use aerocharge_train::scenario_file::{parse, to_toml};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(s) = parse(text, Path::new("fuzz.toml")) else {
        return;
    };
    assert!(s.validate().is_ok());
    // the printed scenario is the same scenario
    let again = parse(&to_toml(&s), Path::new("printed.toml")).expect("printed TOML parses");
    assert_eq!(format!("{s:?}"), format!("{again:?}"));
    // a valid scenario flies: a few slots of a fixed action
    let mut env = Env::new(s).expect("a valid scenario builds an environment");
    env.reset(0);
    for k in 0..4 {
        if env.is_done() {
            break;
        }
        let u = [0.5, -0.25, if k % 2 == 0 { 1.0 } else { -1.0 }];
        let step = env.step(u).expect("an action in [-1, 1] steps");
        assert!(step.reward.is_finite(), "{step:?}");
    }
});
