//! Host-vs-kernel parity: the trainer's actor (gemm, f32) and the no_std
//! kernel reading the exported `policy.bin` agree on 1000 observations.

use aerocharge_core::policy::{PolicyNet, Scratch};
use aerocharge_core::rng;
use aerocharge_core::weights::Head;
use aerocharge_core::ObservationMode;
use aerocharge_train::algo::sac::{Sac, SacConfig};
use aerocharge_train::export::actor_blob;
use aerocharge_train::nn::mlp::MlpCache;

fn check(cfg: SacConfig, obs_dim: usize, weight_scale: f32, mode: ObservationMode) {
    let mut r = rng::seeded(31);
    let mut sac = Sac::<f32>::new(cfg, obs_dim, 3, &mut r);
    // larger weights than the initialisation: activations of order 1-10
    sac.st
        .actor
        .params
        .iter_mut()
        .for_each(|p| *p *= weight_scale);
    let blob = actor_blob(
        &sac.st.actor,
        mode,
        Head::Gaussian,
        aerocharge_core::weights::ActionMode::Absolute,
    )
    .unwrap();
    let net = PolicyNet::from_bytes(&blob).unwrap();
    let mut scratch = Scratch::new();
    let mut cache = MlpCache::default();
    let mut worst = 0.0f32;
    for _ in 0..1000 {
        let obs: Vec<f32> = (0..obs_dim).map(|_| rng::uniform(&mut r)).collect();
        let host = sac.st.actor.forward(&obs, 1, &mut cache).to_vec();
        let kern = net.forward(&obs, &mut scratch).unwrap().to_vec();
        let u = net.act(&obs, &mut scratch).unwrap();
        for j in 0..6 {
            let err = (host[j] - kern[j]).abs() / host[j].abs().max(1.0);
            worst = worst.max(err);
        }
        for j in 0..3 {
            assert!((u[j] - host[j].tanh()).abs() < 1e-5);
        }
    }
    assert!(worst < 1e-5, "worst relative error {worst}");
}

#[test]
fn paper_actor_with_pfam() {
    check(SacConfig::default(), 42, 3.0, ObservationMode::Paper);
}

#[test]
fn plain_actor_extended_observation() {
    let cfg = SacConfig {
        pfam: false,
        hidden: vec![64, 64],
        ..SacConfig::default()
    };
    check(cfg, 63, 3.0, ObservationMode::Extended);
}

#[test]
fn three_hidden_layers() {
    let cfg = SacConfig {
        hidden: vec![32, 48, 16],
        ..SacConfig::default()
    };
    check(cfg, 12, 2.0, ObservationMode::Paper);
}
