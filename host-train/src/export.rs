//! Export of a trained actor into the kernel's weight format
//! ([`aerocharge_core::weights`]), and the kernel as a [`Policy`].

use aerocharge_core::kernel::{Kernel, KernelScratch};
use aerocharge_core::ops::KernelError;
use aerocharge_core::policy::PolicyNet;
use aerocharge_core::qpolicy;
use aerocharge_core::weights::{ActionMode, FitError, Head, Header, WeightError};
use aerocharge_core::{ops, weights};
use aerocharge_core::{Env, Metric, ObservationMode, Scenario, OBS_MAX};

use crate::nn::mlp::Mlp;
use crate::policy::Policy;
use crate::residual::Pilot;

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
    #[error(transparent)]
    Fit(#[from] FitError),
    /// The kernel refused an observation.
    #[error(transparent)]
    Kernel(#[from] KernelError),
    /// The scenario of a comparison is invalid.
    #[error(transparent)]
    Scenario(#[from] aerocharge_core::ScenarioError),
    /// A comparison's evaluation failed.
    #[error(transparent)]
    Eval(#[from] crate::evaluate::EvalError),
    /// [`soften_dwell`] needs a learned-dwell blob.
    #[error("not a learned-dwell blob (weight format 3): its action mode is {0:?}")]
    NotDwell(ActionMode),
    /// [`soften_dwell`]'s factor is not in `[0, 1]`.
    #[error("alpha {0}: the dwell's factor must be a number in [0, 1]")]
    Alpha(f32),
    /// [`ensemble`] was given no blob.
    #[error("an ensemble needs at least one member")]
    NoMembers,
    /// An [`ensemble`] member cannot join the others.
    #[error("ensemble member {member}: {what}")]
    Member {
        /// Its index in the list, from 0.
        member: usize,
        /// What is wrong with it.
        what: &'static str,
    },
    /// An [`ensemble`] member is not a good float blob.
    #[error("ensemble member {member}: {source}")]
    MemberBlob {
        /// Its index in the list, from 0.
        member: usize,
        /// Why it was refused.
        source: WeightError,
    },
}

/// Encodes `actor` (its parameters already in the kernel's layout) as a
/// weight blob flown as `action` says.
pub fn actor_blob(
    actor: &Mlp<f32>,
    observation: ObservationMode,
    head: Head,
    action: ActionMode,
) -> Result<Vec<u8>, ExportError> {
    if actor.sizes.len() > weights::MAX_LAYERS + 1 {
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
        magic: weights::MAGIC,
        version: weights::FORMAT_VERSION,
        observation,
        obs_dim: sizes[0],
        action_dim: aerocharge_core::ACTION_DIM as u8,
        head,
        sizes,
        pfam_mask: mask,
        pfam_lambda: actor.lambda as f32,
        checksum: 0,
        action,
    };
    encode_floats(&header, &actor.params)
}

/// A float blob as its header and its parameters, after the kernel's own
/// checks (shape, length, checksum, finiteness; an int8 blob is refused).
fn float_blob(bytes: &[u8]) -> Result<(Header, Vec<f32>), WeightError> {
    PolicyNet::from_bytes(bytes)?;
    let (blob, _) = weights::Blob::read(bytes)?;
    let params = blob
        .params
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((blob.header, params))
}

/// Encodes `params` (the kernel's layout) under `header`, its checksum
/// computed by [`weights::encode`].
fn encode_floats(header: &Header, params: &[f32]) -> Result<Vec<u8>, ExportError> {
    let le: Vec<u8> = params.iter().flat_map(|p| p.to_le_bytes()).collect();
    let mut out = vec![0u8; le.len() + 256];
    let n = weights::encode(header, &le, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// Which `exp` and `tanh` a [`KernelPolicy`] computes with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MathChoice {
    /// The build's ([`aerocharge_core::ops::Math`]: core's own `exp` unless
    /// core's `fast-math` feature is on).
    Build,
    /// libm's.
    Libm,
    /// core's own `exp` ([`aerocharge_core::ops::Horner`]) and libm's `tanh`.
    Horner,
    /// micromath's ([`aerocharge_core::ops::Fast`]).
    Fast,
}

/// The kernel flying a blob (float or int8, told apart by the magic): what
/// `aerocharge evaluate --policy policy.bin` and the in-training
/// evaluations run.
pub struct KernelPolicy<'a> {
    /// The kernel, over the planner when the blob's header says residual.
    pilot: Pilot<'a>,
    math: MathChoice,
    scratch: Box<KernelScratch>,
    /// The observation, and room for a residual's base action after it.
    obs: [f32; OBS_MAX + 3],
    /// Observations the kernel refused (flown as [`ops::SAFE_ACTION`], or
    /// under a residual as the planner's own action).
    pub refused: u64,
}

impl<'a> KernelPolicy<'a> {
    /// Checks the blob and that it fits `scenario`'s observation (plus the
    /// planner's action for a residual blob, flown as its header says).
    pub fn new(bytes: &'a [u8], scenario: &Scenario) -> Result<Self, ExportError> {
        let net = Kernel::from_bytes(bytes)?;
        Ok(KernelPolicy {
            pilot: Pilot::new(net, scenario)?,
            math: MathChoice::Build,
            scratch: Box::default(),
            obs: [0.0; OBS_MAX + 3],
            refused: 0,
        })
    }

    /// True for an int8 blob.
    pub fn is_q8(&self) -> bool {
        self.pilot.kernel().is_q8()
    }

    /// The residual's scale, for a residual blob.
    pub fn rho(&self) -> Option<f32> {
        self.pilot.residual().map(|r| r.rho())
    }

    /// The planner's leave fraction in force under a residual blob (after a
    /// learned dwell's output set it, [`aerocharge_core::residual`]): what
    /// the next slot's dwell decision uses.
    pub fn leave_fraction(&self) -> Option<f32> {
        self.pilot.residual().map(|r| r.planner().leave_fraction())
    }

    /// The planner's own action of the last slot under a residual blob,
    /// before the correction.
    pub fn planner_action(&self) -> Option<[f32; 3]> {
        self.pilot.residual().map(|r| r.base())
    }

    /// The same kernel with the transcendental functions of `math`.
    pub fn with_math(self, math: MathChoice) -> Self {
        KernelPolicy { math, ..self }
    }

    /// The kernel's output for a network input (the observation, plus the
    /// planner's action for a residual blob).
    pub fn act_obs(&mut self, obs: &[f32]) -> Result<[f32; 3], KernelError> {
        infer(self.pilot.kernel(), self.math, obs, &mut self.scratch)
    }
}

fn infer(
    net: &Kernel<'_>,
    math: MathChoice,
    obs: &[f32],
    scratch: &mut KernelScratch,
) -> Result<[f32; 3], KernelError> {
    match math {
        MathChoice::Build => net.act(obs, scratch),
        MathChoice::Libm => net.act_in::<ops::Libm>(obs, scratch),
        MathChoice::Horner => net.act_in::<ops::Horner>(obs, scratch),
        MathChoice::Fast => net.act_in::<ops::Fast>(obs, scratch),
    }
}

impl Policy for KernelPolicy<'_> {
    fn reset(&mut self, env: &Env, _seed: u64) {
        self.pilot.reset(env);
    }

    fn act(&mut self, env: &Env) -> [f32; 3] {
        let (math, scratch) = (self.math, &mut self.scratch);
        let d = self
            .pilot
            .decide(env, &mut self.obs, |k, o| infer(k, math, o, scratch));
        self.refused += d.refused.is_some() as u64;
        d.action
    }
}

/// Post-training quantization of a float blob into the int8 format
/// ([`aerocharge_core::qpolicy`]): per output row, `s_w = max |w| / 127` and
/// `w_q = round(w / s_w)`; biases stay `f32`.
pub fn quantize_blob(f32_blob: &[u8]) -> Result<Vec<u8>, ExportError> {
    let (header, params) = float_blob(f32_blob)?;
    let mut out = Vec::new();
    let mut off = 0;
    for w in header.sizes.windows(2) {
        let (ni, no) = (w[0] as usize, w[1] as usize);
        let (weights, bias) = (
            &params[off..off + ni * no],
            &params[off + ni * no..off + (ni + 1) * no],
        );
        off += (ni + 1) * no;
        let scales: Vec<f32> = weights
            .chunks_exact(ni)
            .map(|row| {
                let m = row.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                if m > 0.0 {
                    m / 127.0
                } else {
                    1.0
                }
            })
            .collect();
        for s in &scales {
            out.extend_from_slice(&s.to_le_bytes());
        }
        for b in bias {
            out.extend_from_slice(&b.to_le_bytes());
        }
        for (row, s) in weights.chunks_exact(ni).zip(&scales) {
            out.extend(
                row.iter()
                    .map(|v| (v / s).round().clamp(-127.0, 127.0) as i8 as u8),
            );
        }
        while out.len() % 4 != 0 {
            out.push(0);
        }
    }
    let header = Header {
        magic: qpolicy::Q8_MAGIC,
        ..header
    };
    let mut buf = vec![0u8; out.len() + 256];
    let n = qpolicy::encode_q8(&header, &out, &mut buf)?;
    buf.truncate(n);
    Ok(buf)
}

/// A learned-dwell blob ([`ActionMode::ResidualDwell`], float) with its
/// dwell output softened: the last layer's `u_3` row, weights and bias,
/// times `alpha`, so that the flown `u_3 = tanh(alpha y_3)` and the leave
/// scale `4^{u_3}` strays less from the planner's own. The move outputs are
/// untouched, and so is every other byte but the checksum. `alpha = 1`
/// gives the blob back byte for byte; `alpha = 0` flies its move
/// correction over the planner's own dwell. `policies/any-layout.bin` is
/// the scaled 64-hidden run's blob at `alpha = 0.5` (docs/learning.md,
/// "Softening the learned dwell").
pub fn soften_dwell(blob: &[u8], alpha: f32) -> Result<Vec<u8>, ExportError> {
    if !(0.0..=1.0).contains(&alpha) {
        return Err(ExportError::Alpha(alpha));
    }
    let (h, mut params) = float_blob(blob)?;
    if !matches!(h.action, ActionMode::ResidualDwell { .. }) {
        return Err(ExportError::NotDwell(h.action));
    }
    let (ni, no) = match h.sizes[..] {
        [.., ni, no] => (usize::from(ni), usize::from(no)),
        _ => return Err(ExportError::Shape("fewer than two layer sizes")),
    };
    if no < 3 || params.len() < (ni + 1) * no {
        return Err(ExportError::Shape(
            "the last layer has fewer than 3 outputs",
        ));
    }
    // the last layer: `no` rows of `ni` weights, then `no` biases
    let off = params.len() - (ni + 1) * no;
    params[off + 2 * ni..off + 3 * ni]
        .iter_mut()
        .for_each(|w| *w *= alpha);
    params[off + ni * no + 2] *= alpha;
    encode_floats(&h, &params)
}

/// One blob flying the mean of several: members with one hidden layer
/// each (no SimAM), the same observation, head and action mode, become the
/// network whose hidden layer is theirs side by side and whose output
/// before `tanh` is the mean of theirs, `y = 1/K sum_k (W_k h_k + b_k)`
/// (the hidden activation acts unit by unit, so each `h_k` is the member's
/// own). Exact up to the rounding of `W_k / K`; one member gives its blob
/// back byte for byte. The width is the sum of the members' and must fit
/// the kernel's [`weights::MAX_WIDTH`] (docs/learning.md, "An ensemble of
/// runs").
pub fn ensemble(members: &[&[u8]]) -> Result<Vec<u8>, ExportError> {
    let first = members.first().ok_or(ExportError::NoMembers)?;
    let bad = |member, what| ExportError::Member { member, what };
    let mut parsed = Vec::with_capacity(members.len());
    for (i, b) in members.iter().enumerate() {
        let (h, params) =
            float_blob(b).map_err(|source| ExportError::MemberBlob { member: i, source })?;
        if h.sizes.len() != 3 {
            return Err(bad(i, "not one hidden layer"));
        }
        if h.pfam_mask != 0 {
            return Err(bad(i, "SimAM after its hidden layer mixes its units"));
        }
        parsed.push((h, params));
    }
    let h0 = parsed[0].0.clone();
    for (i, (h, _)) in parsed.iter().enumerate() {
        if h.observation != h0.observation || h.obs_dim != h0.obs_dim {
            return Err(bad(i, "another observation than member 0's"));
        }
        if h.head != h0.head || h.action_dim != h0.action_dim || h.sizes[2] != h0.sizes[2] {
            return Err(bad(i, "another output than member 0's"));
        }
        if h.action != h0.action {
            return Err(bad(i, "another action mode than member 0's"));
        }
    }
    if members.len() == 1 {
        return Ok(first.to_vec());
    }
    let (ni, no) = (usize::from(h0.sizes[0]), usize::from(h0.sizes[2]));
    let hidden: Vec<usize> = parsed
        .iter()
        .map(|(h, _)| usize::from(h.sizes[1]))
        .collect();
    // the first member whose width takes the sum past the kernel's
    let mut width = 0;
    for (i, h) in hidden.iter().enumerate() {
        width += h;
        if width > weights::MAX_WIDTH {
            return Err(bad(i, "the summed width passes the kernel's MAX_WIDTH"));
        }
    }
    let floats: Vec<&[f32]> = parsed.iter().map(|(_, p)| p.as_slice()).collect();
    // per layer: `no` rows of `ni` weights, then `no` biases
    let mut out: Vec<f32> = Vec::with_capacity((ni + 1) * width + (width + 1) * no);
    for (p, &h) in floats.iter().zip(&hidden) {
        out.extend_from_slice(&p[..ni * h]);
    }
    for (p, &h) in floats.iter().zip(&hidden) {
        out.extend_from_slice(&p[ni * h..(ni + 1) * h]);
    }
    let k = members.len() as f32;
    for o in 0..no {
        for (p, &h) in floats.iter().zip(&hidden) {
            let last = &p[(ni + 1) * h..];
            out.extend(last[o * h..(o + 1) * h].iter().map(|w| w / k));
        }
    }
    for o in 0..no {
        let sum: f32 = floats
            .iter()
            .zip(&hidden)
            .map(|(p, &h)| p[(ni + 1) * h + h * no + o])
            .sum();
        out.push(sum / k);
    }
    let mut header = h0;
    header.sizes[1] =
        u16::try_from(width).map_err(|_| ExportError::Shape("layer wider than u16"))?;
    encode_floats(&header, &out)
}

/// How far one kernel's actions are from a reference kernel's: over
/// uniform observations, along the reference policy's own trajectories, and
/// in `f1` over the same episodes.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct KernelComparison {
    /// Observations (and trajectory states) compared.
    pub samples: usize,
    /// Largest `|u_ref - u|` over uniform observations in `[0, 1)`.
    pub uniform_max: f32,
    /// Mean of it over the `3 samples` action components.
    pub uniform_mean: f64,
    /// Largest error along the reference policy's trajectories.
    pub trajectory_max: f32,
    /// Mean of that.
    pub trajectory_mean: f64,
    /// Episodes of the `f1` comparison.
    pub episodes: usize,
    /// Mean `f1` of the reference, bit.
    pub f1_reference: f64,
    /// Mean `f1` of the other kernel, bit.
    pub f1_other: f64,
}

impl KernelComparison {
    /// `f1`'s change from the reference, %.
    pub fn f1_change_pct(&self) -> f64 {
        100.0 * (self.f1_other - self.f1_reference) / self.f1_reference.abs().max(1e-9)
    }
}

/// Compares `other` with `reference` on `scenario`: `samples` uniform
/// observations (seeded), `samples` states of the reference's episodes
/// (seeds 0, 1, ...), and `f1` over `episodes` episodes from seed 0.
pub fn compare_kernels(
    reference: &mut KernelPolicy,
    other: &mut KernelPolicy,
    scenario: &Scenario,
    samples: usize,
    episodes: usize,
) -> Result<KernelComparison, ExportError> {
    let err = |a: [f32; 3], b: [f32; 3]| (0..3).map(move |j| (a[j] - b[j]).abs());
    let mut r = aerocharge_core::rng::seeded(1);
    let dim = scenario.observation_len();
    let (mut uniform_max, mut uniform_sum) = (0.0f32, 0.0f64);
    for _ in 0..samples {
        let obs: Vec<f32> = (0..dim)
            .map(|_| aerocharge_core::rng::uniform(&mut r))
            .collect();
        let a = reference.act_obs(&obs).map_err(ExportError::from)?;
        let b = other.act_obs(&obs).map_err(ExportError::from)?;
        for e in err(a, b) {
            uniform_max = uniform_max.max(e);
            uniform_sum += e as f64;
        }
    }
    let (mut trajectory_max, mut trajectory_sum, mut n) = (0.0f32, 0.0f64, 0usize);
    let mut env = Env::new(scenario.clone())?;
    let mut obs = [0.0f32; OBS_MAX];
    let mut seed = 0;
    while n < samples {
        env.reset(seed);
        seed += 1;
        while !env.is_done() && n < samples {
            let k = env.observe(&mut obs).expect("OBS_MAX fits every layout");
            let a = reference.act_obs(&obs[..k]).map_err(ExportError::from)?;
            let b = other.act_obs(&obs[..k]).map_err(ExportError::from)?;
            for e in err(a, b) {
                trajectory_max = trajectory_max.max(e);
                trajectory_sum += e as f64;
            }
            n += 1;
            env.step(a).expect("kernel actions are finite");
        }
    }
    let f1 = |p: &mut KernelPolicy, name: &str| -> Result<f64, ExportError> {
        let e = crate::evaluate::evaluate(scenario, name, p, episodes, 0, || {})?;
        Ok(e.get(Metric::F1).map_or(f64::NAN, |s| s.mean))
    };
    let per = (3 * samples.max(1)) as f64;
    Ok(KernelComparison {
        samples,
        uniform_max,
        uniform_mean: uniform_sum / per,
        trajectory_max,
        trajectory_mean: trajectory_sum / per,
        episodes,
        f1_reference: f1(reference, "reference")?,
        f1_other: f1(other, "other")?,
    })
}

/// What quantization costs: the int8 blob's size against the float one's,
/// and the int8 kernel against the float one ([`compare_kernels`]).
pub fn quantize_report(
    f32_blob: &[u8],
    q8_blob: &[u8],
    scenario: &Scenario,
    samples: usize,
    episodes: usize,
) -> Result<KernelComparison, ExportError> {
    let mut f = KernelPolicy::new(f32_blob, scenario)?;
    let mut q = KernelPolicy::new(q8_blob, scenario)?;
    compare_kernels(&mut f, &mut q, scenario, samples, episodes)
}

/// What computing a blob's kernel with `math` ([`MathChoice::Horner`], the
/// default, or [`MathChoice::Fast`], core's `fast-math`) costs against the
/// same kernel with libm's `exp` and `tanh`.
pub fn math_report(
    blob: &[u8],
    scenario: &Scenario,
    math: MathChoice,
    samples: usize,
    episodes: usize,
) -> Result<KernelComparison, ExportError> {
    let mut reference = KernelPolicy::new(blob, scenario)?.with_math(MathChoice::Libm);
    let mut other = KernelPolicy::new(blob, scenario)?.with_math(math);
    compare_kernels(&mut reference, &mut other, scenario, samples, episodes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::sac::{Sac, SacConfig};
    use crate::nn::mlp::MlpCache;
    use aerocharge_core::rng::{self, Rng};

    #[test]
    fn quantized_actions_track_the_float_ones() {
        let mut r = rng::seeded(3);
        let sac = Sac::<f32>::new(SacConfig::default(), 42, 3, &mut r);
        let blob = actor_blob(
            &sac.st.actor,
            ObservationMode::Paper,
            Head::Gaussian,
            ActionMode::Absolute,
        )
        .unwrap();
        let q8 = quantize_blob(&blob).unwrap();
        // about a quarter of the size
        assert!(q8.len() * 3 < blob.len(), "{} vs {}", q8.len(), blob.len());
        let sc = Scenario::default();
        let (mut f, mut q) = (
            KernelPolicy::new(&blob, &sc).unwrap(),
            KernelPolicy::new(&q8, &sc).unwrap(),
        );
        assert!(q.is_q8() && !f.is_q8());
        let mut worst = 0.0f32;
        for _ in 0..1000 {
            let obs: Vec<f32> = (0..42).map(|_| rng::uniform(&mut r)).collect();
            let (a, b) = (f.act_obs(&obs).unwrap(), q.act_obs(&obs).unwrap());
            for j in 0..3 {
                worst = worst.max((a[j] - b[j]).abs());
            }
        }
        eprintln!("worst int8 action error over 1000 observations: {worst}");
        assert!(worst < 0.02, "worst action error {worst}");
        assert!(worst > 0.0, "quantization changes something");
        // a corrupt float blob is refused before quantizing
        assert!(quantize_blob(&blob[..blob.len() - 1]).is_err());
    }

    #[test]
    fn the_default_exp_tracks_libm_and_micromath_does_not_as_closely() {
        // a PFAM actor (SimAM after the first hidden layer, the exp's user)
        let mut r = rng::seeded(5);
        let sac = Sac::<f32>::new(SacConfig::default(), 42, 3, &mut r);
        let blob = actor_blob(
            &sac.st.actor,
            ObservationMode::Paper,
            Head::Gaussian,
            ActionMode::Absolute,
        )
        .unwrap();
        let sc = Scenario::default();
        let h = math_report(&blob, &sc, MathChoice::Horner, 500, 2).unwrap();
        assert!(
            h.uniform_max < 1e-5 && h.trajectory_max < 1e-5,
            "{} {}",
            h.uniform_max,
            h.trajectory_max
        );
        let f = math_report(&blob, &sc, MathChoice::Fast, 500, 2).unwrap();
        assert!(f.uniform_max > h.uniform_max && f.uniform_max < 5e-3);
        // the build's math is the default one
        let mut build = KernelPolicy::new(&blob, &sc).unwrap();
        let mut horner = KernelPolicy::new(&blob, &sc)
            .unwrap()
            .with_math(MathChoice::Horner);
        let obs: Vec<f32> = (0..42).map(|_| rng::uniform(&mut r)).collect();
        assert_eq!(build.act_obs(&obs).unwrap(), horner.act_obs(&obs).unwrap());
    }

    #[test]
    fn an_ensemble_flies_the_mean_of_its_members_before_tanh() {
        // three one-hidden-layer members of widths 8, 5 and 3: the
        // ensemble is 45-16-3 and its output is tanh of the mean of theirs
        let mut r = rng::seeded(11);
        let mode = ActionMode::ResidualDwell { rho: 0.3 };
        let sc = Scenario::default();
        let od = sc.observation_len() + 3;
        let nets: Vec<Mlp<f32>> = [8, 5, 3]
            .iter()
            .map(|&h| Mlp::<f32>::new(&[od, h, 3], &[false], 0.0, &mut r))
            .collect();
        let blob = |m: &Mlp<f32>| {
            actor_blob(m, ObservationMode::Paper, Head::Deterministic, mode).unwrap()
        };
        let blobs: Vec<Vec<u8>> = nets.iter().map(blob).collect();
        let refs: Vec<&[u8]> = blobs.iter().map(Vec::as_slice).collect();
        let e = ensemble(&refs).unwrap();
        let h = weights::Blob::read(&e).unwrap().0.header;
        assert_eq!(&h.sizes[..], &[od as u16, 16, 3]);
        assert_eq!(h.action, mode);
        let mut k = KernelPolicy::new(&e, &sc).unwrap();
        let mut caches: Vec<MlpCache<f32>> = vec![MlpCache::default(); 3];
        let mut worst = 0.0f32;
        for _ in 0..300 {
            let obs: Vec<f32> = (0..od).map(|_| 2.0 * rng::uniform(&mut r) - 1.0).collect();
            let mut mean = [0.0f32; 3];
            for (m, c) in nets.iter().zip(&mut caches) {
                for (s, y) in mean.iter_mut().zip(m.forward(&obs, 1, c)) {
                    *s += y / 3.0;
                }
            }
            let u = k.act_obs(&obs).unwrap();
            for j in 0..3 {
                worst = worst.max((u[j] - mean[j].tanh()).abs());
            }
        }
        assert!(worst < 1e-5, "largest error {worst}");
        // one member: its own bytes
        assert_eq!(ensemble(&refs[..1]).unwrap(), blobs[0]);
        // a permutation of the members flies the same actions
        let p = ensemble(&[refs[2], refs[0], refs[1]]).unwrap();
        let mut kp = KernelPolicy::new(&p, &sc).unwrap();
        let obs: Vec<f32> = (0..od).map(|_| rng::uniform(&mut r)).collect();
        let (a, b) = (k.act_obs(&obs).unwrap(), kp.act_obs(&obs).unwrap());
        for j in 0..3 {
            assert!((a[j] - b[j]).abs() < 1e-5, "{a:?} {b:?}");
        }
    }

    #[test]
    fn an_ensemble_refuses_members_that_cannot_join_by_name() {
        let mut r = rng::seeded(12);
        let dwell = ActionMode::ResidualDwell { rho: 0.3 };
        let od = Scenario::default().observation_len() + 3;
        let net =
            |sizes: &[usize], pfam: &[bool], r: &mut Rng| Mlp::<f32>::new(sizes, pfam, 1e-4, r);
        let make =
            |m: &Mlp<f32>, obs, action| actor_blob(m, obs, Head::Deterministic, action).unwrap();
        let a = make(
            &net(&[od, 4, 3], &[false], &mut r),
            ObservationMode::Paper,
            dwell,
        );
        let member = |e: Result<Vec<u8>, ExportError>| match e {
            Err(ExportError::Member { member, what }) => (member, what),
            other => panic!("{other:?}"),
        };
        assert!(matches!(ensemble(&[]), Err(ExportError::NoMembers)));
        let rho = make(
            &net(&[od, 4, 3], &[false], &mut r),
            ObservationMode::Paper,
            ActionMode::ResidualDwell { rho: 0.2 },
        );
        assert_eq!(
            member(ensemble(&[&a, &rho])),
            (1, "another action mode than member 0's")
        );
        let plain = make(
            &net(&[od, 4, 3], &[false], &mut r),
            ObservationMode::Paper,
            ActionMode::Residual { rho: 0.3 },
        );
        assert_eq!(member(ensemble(&[&a, &plain])).0, 1);
        let other_obs = make(
            &net(&[od + 1, 4, 3], &[false], &mut r),
            ObservationMode::Paper,
            dwell,
        );
        assert_eq!(
            member(ensemble(&[&a, &other_obs])),
            (1, "another observation than member 0's")
        );
        let deep = make(
            &net(&[od, 4, 4, 3], &[false, false], &mut r),
            ObservationMode::Paper,
            dwell,
        );
        assert_eq!(member(ensemble(&[&a, &deep])), (1, "not one hidden layer"));
        let simam = make(
            &net(&[od, 4, 3], &[true], &mut r),
            ObservationMode::Paper,
            dwell,
        );
        let (i, what) = member(ensemble(&[&simam, &a]));
        assert_eq!(i, 0);
        assert!(what.contains("SimAM"), "{what}");
        let wide = make(
            &net(&[od, 200, 3], &[false], &mut r),
            ObservationMode::Paper,
            dwell,
        );
        let (i, what) = member(ensemble(&[&a, &wide, &a, &wide]));
        assert_eq!(i, 3);
        assert!(what.contains("MAX_WIDTH"), "{what}");
        // a corrupt, truncated or int8 member is refused as a bad blob, by its place
        let mut corrupt = a.clone();
        let last = corrupt.len() - 1;
        corrupt[last] ^= 0x40;
        let refused = |e: Result<Vec<u8>, ExportError>| match e {
            Err(e @ ExportError::MemberBlob { member, .. }) => (member, e.to_string()),
            other => panic!("{other:?}"),
        };
        let (i, msg) = refused(ensemble(&[&a, &corrupt]));
        assert_eq!(i, 1);
        assert!(msg.starts_with("ensemble member 1: "), "{msg}");
        assert_eq!(
            refused(ensemble(&[&a[..a.len() / 2], &a])).0,
            0,
            "truncated"
        );
        let q8 = quantize_blob(&a).unwrap();
        assert_eq!(refused(ensemble(&[&a, &a, &q8])).0, 2, "int8");
    }
}
