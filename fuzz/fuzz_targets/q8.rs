//! The int8 kernel on arbitrary networks: the input spells a valid int8
//! blob (shape, any finite scales and biases, any weight bytes, PFAM where
//! it may go, the checksum computed) and observations; the kernel never
//! panics, and gives an error or an action in [-1, 1]^3, with every
//! kernel math. The CRC would stop raw bytes at decoding, so this target
//! builds the blob itself.
#![no_main]

use aerocharge_core::ops::{Fast, Horner, Libm};
use aerocharge_core::qpolicy::{encode_q8, q8_param_bytes, QPolicyNet, QScratch, Q8_MAGIC};
use aerocharge_core::weights::{Head, Header, FORMAT_VERSION, MAX_LAYERS};
use aerocharge_core::ObservationMode;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 8 {
        return;
    }
    // widths 1..=256 (the input), 2..=256 (hidden), 0-2 hidden layers
    let hidden = (data[0] % 3) as usize;
    let mut sizes = heapless::Vec::<u16, { MAX_LAYERS + 1 }>::new();
    let _ = sizes.push(1 + data[1] as u16);
    for h in 0..hidden {
        let _ = sizes.push(2 + (data[2 + h] as u16 % 255));
    }
    let _ = sizes.push(6);
    let pfam_mask = data[4] & ((1u8 << hidden) - 1);
    let header = Header {
        magic: Q8_MAGIC,
        version: FORMAT_VERSION,
        observation: ObservationMode::Paper,
        obs_dim: sizes[0],
        action_dim: 3,
        head: Head::Gaussian,
        sizes: sizes.clone(),
        pfam_mask,
        pfam_lambda: f32::from(data[5]) * 1e-3,
        checksum: 0,
    };
    let body = &data[6..];
    let mut k = 0usize;
    let mut byte = || {
        k += 1;
        body[k % body.len()]
    };
    let mut params = Vec::with_capacity(q8_param_bytes(&sizes));
    for w in sizes.windows(2) {
        let (ni, no) = (w[0] as usize, w[1] as usize);
        for _ in 0..2 * no {
            let v = f32::from_le_bytes([byte(), byte(), byte(), byte()]);
            let v = if v.is_finite() { v } else { 1.0 };
            params.extend_from_slice(&v.to_le_bytes());
        }
        for _ in 0..ni * no {
            params.push(byte());
        }
        while params.len() % 4 != 0 {
            params.push(0);
        }
    }
    let mut blob = vec![0u8; params.len() + 256];
    let Ok(n) = encode_q8(&header, &params, &mut blob) else {
        return;
    };
    // an unaligned copy too: the kernel picks its loop by alignment
    let mut shifted = vec![0u8; n + 1];
    shifted[1..].copy_from_slice(&blob[..n]);
    for bytes in [&blob[..n], &shifted[1..]] {
        let Ok(net) = QPolicyNet::from_bytes(bytes) else {
            return;
        };
        let dim = sizes[0] as usize;
        let mut obs = vec![0.0f32; dim];
        for (i, v) in obs.iter_mut().enumerate() {
            *v = (body[i % body.len()] as f32 - 128.0) * 0.37;
        }
        let mut s = QScratch::new();
        for probe in [0.0f32, 1e30, -1e-30, f32::NAN] {
            obs[0] = probe;
            for u in [
                net.act_in::<Horner>(&obs, &mut s),
                net.act_in::<Libm>(&obs, &mut s),
                net.act_in::<Fast>(&obs, &mut s),
            ]
            .into_iter()
            .flatten()
            {
                assert!(u.iter().all(|x| x.is_finite() && x.abs() <= 1.0), "{u:?}");
            }
        }
    }
});
