//! Export of a trained actor into the kernel's weight format
//! ([`aerocharge_core::policy`]), and the kernel as a [`Policy`].

use aerocharge_core::policy::{self, Head, Header, KernelError, PolicyNet, Scratch, WeightError};
use aerocharge_core::{Env, ObservationMode, Scenario, OBS_MAX};

use crate::nn::mlp::Mlp;
use crate::policy::Policy;

/// Why an actor could not be exported or a blob not flown.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The network does not fit the kernel (too wide, too deep).
    #[error("actor does not fit the kernel: {0}")]
    Shape(&'static str),
    /// The blob is bad.
    #[error(transparent)]
    Weights(#[from] WeightError),
    /// The policy was trained for another observation.
    #[error("policy takes {policy_mode:?} observations of {policy_dim} values; the scenario gives {scenario_mode:?} with {scenario_dim}")]
    Observation {
        /// The blob's mode.
        policy_mode: ObservationMode,
        /// The blob's size.
        policy_dim: usize,
        /// The scenario's mode.
        scenario_mode: ObservationMode,
        /// The scenario's size.
        scenario_dim: usize,
    },
}

/// Encodes `actor` (its parameters already in the kernel's layout) as a
/// weight blob.
pub fn actor_blob(
    actor: &Mlp<f32>,
    observation: ObservationMode,
    head: Head,
) -> Result<Vec<u8>, ExportError> {
    if actor.sizes.len() > policy::MAX_LAYERS + 1 {
        return Err(ExportError::Shape(
            "more layers than the kernel's MAX_LAYERS",
        ));
    }
    let mut sizes = heapless::Vec::new();
    for &s in &actor.sizes {
        let s = u16::try_from(s).map_err(|_| ExportError::Shape("layer wider than u16"))?;
        sizes
            .push(s)
            .map_err(|_| ExportError::Shape("too many layers"))?;
    }
    let mut mask = 0u8;
    for (h, &on) in actor.pfam.iter().enumerate() {
        if on {
            mask |= 1 << h;
        }
    }
    let header = Header {
        magic: policy::MAGIC,
        version: policy::FORMAT_VERSION,
        observation,
        obs_dim: sizes[0],
        action_dim: aerocharge_core::ACTION_DIM as u8,
        head,
        sizes,
        pfam_mask: mask,
        pfam_lambda: actor.lambda as f32,
        checksum: 0,
    };
    let params: Vec<u8> = actor.params.iter().flat_map(|p| p.to_le_bytes()).collect();
    let mut out = vec![0u8; params.len() + 256];
    let n = policy::encode(&header, &params, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// The kernel flying a blob: what `aerocharge evaluate --policy policy.bin`
/// and the in-training evaluations run.
pub struct KernelPolicy<'a> {
    net: PolicyNet<'a>,
    obs: [f32; OBS_MAX],
    scratch: Scratch,
    /// Observations the kernel refused (flown as [`policy::SAFE_ACTION`]).
    pub refused: u64,
}

impl<'a> KernelPolicy<'a> {
    /// Checks the blob and that it fits `scenario`'s observation.
    pub fn new(bytes: &'a [u8], scenario: &Scenario) -> Result<Self, ExportError> {
        let net = PolicyNet::from_bytes(bytes)?;
        let h = net.header();
        let dim = scenario.observation_len();
        if h.observation != scenario.observation || h.obs_dim as usize != dim {
            return Err(ExportError::Observation {
                policy_mode: h.observation,
                policy_dim: h.obs_dim as usize,
                scenario_mode: scenario.observation,
                scenario_dim: dim,
            });
        }
        Ok(KernelPolicy {
            net,
            obs: [0.0; OBS_MAX],
            scratch: Scratch::new(),
            refused: 0,
        })
    }

    /// The kernel's action for an observation.
    pub fn act_obs(&mut self, obs: &[f32]) -> Result<[f32; 3], KernelError> {
        self.net.act(obs, &mut self.scratch)
    }
}

impl Policy for KernelPolicy<'_> {
    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, env: &Env) -> [f32; 3] {
        let n = env
            .observe(&mut self.obs)
            .expect("OBS_MAX fits every layout");
        match self.net.act(&self.obs[..n], &mut self.scratch) {
            Ok(u) => u,
            Err(_) => {
                self.refused += 1;
                policy::SAFE_ACTION
            }
        }
    }
}
