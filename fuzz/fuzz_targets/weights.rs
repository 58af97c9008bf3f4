//! The weight decoder and kernel on arbitrary bytes: decoding never panics,
//! and a blob that decodes gives, for any observation, an error or an
//! action in [-1, 1]^3 (never NaN).
#![no_main]

use aerocharge_core::policy::{PolicyNet, Scratch};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(net) = PolicyNet::from_bytes(data) else {
        return;
    };
    let dim = net.header().obs_dim as usize;
    let mut scratch = Scratch::new();
    // observations drawn from the input's own bytes, plus edge values
    let mut obs = [0.0f32; 256];
    for (i, v) in obs.iter_mut().take(dim).enumerate() {
        let b = data.get(i % data.len().max(1)).copied().unwrap_or(0);
        *v = (b as f32 - 128.0) / 16.0;
    }
    for probe in [0.0f32, 1.0, -1e30, f32::NAN] {
        obs[0] = probe;
        if let Ok(u) = net.act(&obs[..dim], &mut scratch) {
            assert!(u.iter().all(|x| x.is_finite() && x.abs() <= 1.0), "{u:?}");
        }
    }
});
