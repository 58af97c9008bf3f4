//! The action-trace CSV reader on arbitrary bytes: it never panics, and a
//! trace it accepts holds only finite actions in [-1, 1]^3.
#![no_main]

use std::path::Path;

use aerocharge_train::trace::parse_actions;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(actions) = parse_actions(data, Path::new("fuzz.csv")) else {
        return;
    };
    for u in &actions {
        assert!(u.iter().all(|x| x.is_finite() && (-1.0..=1.0).contains(x)), "{u:?}");
    }
});
