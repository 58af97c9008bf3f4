//! The weight format: what a trained actor is on disk and in flash, shared
//! by the float kernel ([`crate::policy`]) and the int8 one
//! ([`crate::qpolicy`]). Encoding, decoding and every check on a blob's
//! shape live here; the kernels only compute.
//!
//! ## Version 1
//!
//! A `postcard` encoding of a blob: a header (magic, format version,
//! observation mode and size, layer sizes, output head, PFAM placement and
//! `lambda`, CRC-32 of the parameters), 0-3 padding bytes, and the
//! parameters as one length-prefixed byte string, starting at a multiple of
//! 4 from the blob's start. The magic names the parameter layout:
//!
//! - `b"ACPW"` ([`MAGIC`], float): for each linear layer `l` with `n_in`
//!   inputs and `n_out` outputs, its weight matrix row by row (`W[o][i]`,
//!   one row per output), then its bias (`n_out` values), all little-endian
//!   `f32`;
//! - `b"ACQ8"` ([`crate::qpolicy::Q8_MAGIC`], int8): see [`crate::qpolicy`].
//!
//! ## Version 2
//!
//! Version 1 with one more header field after the checksum: the
//! [`ActionMode`], how the network's output is flown (as it is, or as a
//! residual correction of scale `rho` on the planner, [`crate::residual`]).
//! The encoder writes the oldest version that holds the header: version 1
//! for [`ActionMode::Absolute`] (so every blob written before version 2
//! exists is still what the encoder writes today, byte for byte), version 2
//! for a residual. The decoder reads both; a version-1 blob is `Absolute`.
//!
//! ## Version 3
//!
//! Version 2's layout, with one more [`ActionMode`] variant:
//! [`ActionMode::ResidualDwell`] (variant 2), a residual whose third output
//! sets the planner's dwell rather than correcting its power. Version 3 is
//! written for that mode only, so every blob of modes 0 and 1 is still
//! written as before, byte for byte; a kernel that reads only up to version
//! 2 refuses a version-3 blob by its version instead of misreading its mode.
//!
//! The committed blobs `core/tests/golden/small-v1.bin`, `small-v2.bin` and
//! `small-v3.bin`
//! pin the encodings byte for byte: a change of format fails
//! `golden_blobs_are_byte_exact`, and must come with a new
//! [`FORMAT_VERSION`].

use serde::{Deserialize, Serialize};

use crate::checksum::crc32;
use crate::scenario::{ObservationMode, Scenario};
use crate::ACTION_DIM;

/// The blob's first four bytes.
pub const MAGIC: [u8; 4] = *b"ACPW";
/// The newest format version this kernel reads and writes.
pub const FORMAT_VERSION: u16 = 3;
/// The version that holds [`ActionMode::Residual`].
pub const RESIDUAL_VERSION: u16 = 2;
/// The version that holds [`ActionMode::ResidualDwell`].
pub const DWELL_VERSION: u16 = 3;
/// The oldest format version this kernel reads (and writes for an
/// [`ActionMode::Absolute`] policy).
pub const OLDEST_VERSION: u16 = 1;
/// Widest layer (inputs included) the kernel accepts; fixes [`crate::policy::Scratch`].
pub const MAX_WIDTH: usize = 256;
/// Most linear layers the kernel accepts.
pub const MAX_LAYERS: usize = 6;

/// What the last layer outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Head {
    /// `2 A` values, `(mean, log_std)`; the action is `tanh(mean)`.
    Gaussian,
    /// `A` values; the action is `tanh(y)`.
    Deterministic,
}

impl Head {
    /// Outputs of the last layer for an action of `action_dim` values.
    pub const fn outputs(self, action_dim: usize) -> usize {
        match self {
            Head::Gaussian => 2 * action_dim,
            Head::Deterministic => action_dim,
        }
    }
}

/// How the network's output `u` in `[-1, 1]^3` becomes the flown action
/// (format version 2; a version-1 blob is [`ActionMode::Absolute`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ActionMode {
    /// `a = u`: the action of Eq. 14-16 itself.
    Absolute,
    /// `a = clip(b + rho u, -1, 1)`, `b` the planner's action
    /// ([`crate::residual`]); the network reads the observation with `b`
    /// appended (`obs_dim` = the scenario's observation + 3).
    Residual {
        /// The correction's scale, in `(0, 2]`.
        rho: f32,
    },
    /// A residual with a learned dwell (format version 3): the move is
    /// corrected as under [`ActionMode::Residual`], `a_{1,2} = clip(b_{1,2}
    /// + rho u_{1,2}, -1, 1)`, the power is the planner's, `a_3 = b_3`, and
    /// `u_3` sets the planner's leave fraction for the next slot to
    /// `4^{u_3}` times its own ([`crate::residual`]). Reads what a residual
    /// reads (`obs_dim` = the scenario's observation + 3).
    ResidualDwell {
        /// The move correction's scale, in `(0, 2]`.
        rho: f32,
    },
}

impl ActionMode {
    /// The residual's `rho`, if one.
    pub fn rho(self) -> Option<f32> {
        match self {
            ActionMode::Absolute => None,
            ActionMode::Residual { rho } | ActionMode::ResidualDwell { rho } => Some(rho),
        }
    }

    /// The oldest format version that holds this mode.
    pub const fn version(self) -> u16 {
        match self {
            ActionMode::Absolute => OLDEST_VERSION,
            ActionMode::Residual { .. } => RESIDUAL_VERSION,
            ActionMode::ResidualDwell { .. } => DWELL_VERSION,
        }
    }

    /// Values the network reads beyond the scenario's observation (the
    /// planner's action under a residual).
    pub const fn extra_inputs(self) -> usize {
        match self {
            ActionMode::Absolute => 0,
            ActionMode::Residual { .. } | ActionMode::ResidualDwell { .. } => crate::ACTION_DIM,
        }
    }
}

/// The blob's header.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`MAGIC`].
    pub magic: [u8; 4],
    /// The format version: set by the encoder (the oldest that holds the
    /// action mode, [`ActionMode::version`]), read back by the decoder.
    pub version: u16,
    /// The observation layout the policy was trained on.
    pub observation: ObservationMode,
    /// Observation length (the first layer's inputs).
    pub obs_dim: u16,
    /// Action length (3).
    pub action_dim: u8,
    /// Output head.
    pub head: Head,
    /// Layer sizes, input first: `[obs_dim, h_1, ..., outputs]`.
    pub sizes: heapless::Vec<u16, { MAX_LAYERS + 1 }>,
    /// Bit `h` set: SimAM after hidden layer `h` (0-based).
    pub pfam_mask: u8,
    /// SimAM's `lambda`.
    pub pfam_lambda: f32,
    /// CRC-32 of the parameter bytes.
    pub checksum: u32,
    /// How the output is flown (version 2 on; `Absolute` in version 1).
    pub action: ActionMode,
}

/// The version-1 header on the wire: [`Header`] without `action`.
#[derive(Serialize, Deserialize)]
struct HeaderV1 {
    magic: [u8; 4],
    version: u16,
    observation: ObservationMode,
    obs_dim: u16,
    action_dim: u8,
    head: Head,
    sizes: heapless::Vec<u16, { MAX_LAYERS + 1 }>,
    pfam_mask: u8,
    pfam_lambda: f32,
    checksum: u32,
}

impl HeaderV1 {
    fn of(h: &Header) -> Self {
        HeaderV1 {
            magic: h.magic,
            version: h.version,
            observation: h.observation,
            obs_dim: h.obs_dim,
            action_dim: h.action_dim,
            head: h.head,
            sizes: h.sizes.clone(),
            pfam_mask: h.pfam_mask,
            pfam_lambda: h.pfam_lambda,
            checksum: h.checksum,
        }
    }

    fn into_header(self) -> Header {
        Header {
            magic: self.magic,
            version: self.version,
            observation: self.observation,
            obs_dim: self.obs_dim,
            action_dim: self.action_dim,
            head: self.head,
            sizes: self.sizes,
            pfam_mask: self.pfam_mask,
            pfam_lambda: self.pfam_lambda,
            checksum: self.checksum,
            action: ActionMode::Absolute,
        }
    }
}

impl Header {
    /// Checks that a policy with this header reads `scenario`'s observation:
    /// the same layout, and its length (plus the planner's action under a
    /// residual). The one fit check every consumer of a blob (evaluation,
    /// firmware, bridge, Python) runs.
    pub fn check_fits(&self, scenario: &Scenario) -> Result<(), FitError> {
        let err = FitError {
            policy_mode: self.observation,
            policy_dim: usize::from(self.obs_dim),
            scenario_mode: scenario.observation,
            scenario_dim: scenario.observation_len(),
            action: self.action,
        };
        let extra = self.action.extra_inputs();
        if err.policy_mode == err.scenario_mode && err.policy_dim == err.scenario_dim + extra {
            Ok(())
        } else {
            Err(err)
        }
    }
}

/// A policy trained for another observation than the scenario's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitError {
    /// The blob's observation layout.
    pub policy_mode: ObservationMode,
    /// The blob's network input length.
    pub policy_dim: usize,
    /// The scenario's layout.
    pub scenario_mode: ObservationMode,
    /// The scenario's observation length.
    pub scenario_dim: usize,
    /// The blob's action mode.
    pub action: ActionMode,
}

impl core::fmt::Display for FitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.action {
            ActionMode::Absolute => write!(
                f,
                "policy takes {:?} observations of {} values",
                self.policy_mode, self.policy_dim
            )?,
            ActionMode::Residual { rho } => write!(
                f,
                "policy (a residual of rho {rho} on the planner) takes {:?} observations of {} \
                 values and the planner's 3-value action",
                self.policy_mode,
                self.policy_dim.saturating_sub(crate::ACTION_DIM)
            )?,
            ActionMode::ResidualDwell { rho } => write!(
                f,
                "policy (a residual of rho {rho} on the planner, with a learned dwell) takes {:?} \
                 observations of {} values and the planner's 3-value action",
                self.policy_mode,
                self.policy_dim.saturating_sub(crate::ACTION_DIM)
            )?,
        }
        write!(
            f,
            "; the scenario gives {:?} with {}",
            self.scenario_mode, self.scenario_dim
        )
    }
}

impl core::error::Error for FitError {}

/// The whole blob on the wire, either header version.
#[derive(Serialize, Deserialize)]
struct Wire<'a, H> {
    header: H,
    #[serde(borrow)]
    pad: &'a [u8],
    #[serde(borrow)]
    params: &'a [u8],
}

/// The whole blob: the header, padding, and the borrowed parameter bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct Blob<'a> {
    /// The header.
    pub header: Header,
    /// 0 to 3 zero bytes that put the parameters at a multiple of 4 from
    /// the blob's start, so a 4-aligned blob has 4-aligned parameters.
    pub pad: &'a [u8],
    /// Little-endian `f32` parameters, layer by layer (`W` rows, then `b`).
    pub params: &'a [u8],
}

impl<'a> Blob<'a> {
    /// Decodes a blob's structure (either version, by the version after
    /// the magic), checking nothing else; returns the bytes after it.
    pub fn read(bytes: &'a [u8]) -> Result<(Blob<'a>, &'a [u8]), WeightError> {
        let err = |e| match e {
            postcard::Error::DeserializeUnexpectedEnd => WeightError::Truncated,
            _ => WeightError::Malformed,
        };
        let ((_, version), _): (([u8; 4], u16), _) =
            postcard::take_from_bytes(bytes).map_err(err)?;
        if version == 1 {
            let (w, rest): (Wire<'a, HeaderV1>, _) =
                postcard::take_from_bytes(bytes).map_err(err)?;
            let blob = Blob {
                header: w.header.into_header(),
                pad: w.pad,
                params: w.params,
            };
            Ok((blob, rest))
        } else {
            let (w, rest): (Wire<'a, Header>, _) = postcard::take_from_bytes(bytes).map_err(err)?;
            let blob = Blob {
                header: w.header,
                pad: w.pad,
                params: w.params,
            };
            Ok((blob, rest))
        }
    }

    /// Encodes the blob in its header's version into `out`; returns the
    /// length. Nothing is checked (see [`encode`]).
    pub fn write(&self, out: &mut [u8]) -> Result<usize, WeightError> {
        let used = if self.header.version == 1 {
            let w = Wire {
                header: HeaderV1::of(&self.header),
                pad: self.pad,
                params: self.params,
            };
            postcard::to_slice(&w, out).map(|u| u.len())
        } else {
            let w = Wire {
                header: &self.header,
                pad: self.pad,
                params: self.params,
            };
            postcard::to_slice(&w, out).map(|u| u.len())
        };
        used.map_err(|_| WeightError::BufferTooSmall)
    }
}

/// Why a weight blob was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum WeightError {
    /// The bytes end before the blob does.
    #[error("weight blob is truncated")]
    Truncated,
    /// The bytes are not a blob (postcard could not decode the header).
    #[error("weight blob is malformed")]
    Malformed,
    /// Bytes follow the blob.
    #[error("{0} bytes follow the weight blob")]
    TrailingBytes(usize),
    /// Not an AeroCharge weight blob.
    #[error("not an AeroCharge weight blob (bad magic)")]
    BadMagic,
    /// A format version this kernel does not read.
    #[error(
        "weight format version {found}, this kernel reads {OLDEST_VERSION} to {FORMAT_VERSION}"
    )]
    UnsupportedVersion {
        /// The blob's version.
        found: u16,
    },
    /// The header's shape is inconsistent or beyond the kernel's limits.
    #[error("weight blob shape: {0}")]
    Shape(&'static str),
    /// The parameter bytes do not match the layer sizes.
    #[error("weight blob holds {found} parameter bytes, its layers need {expected}")]
    ParamLength {
        /// Bytes the layer sizes need.
        expected: usize,
        /// Bytes present.
        found: usize,
    },
    /// The parameters do not match their checksum.
    #[error("weight checksum mismatch: header {expected:#010x}, data {found:#010x}")]
    Checksum {
        /// The header's CRC.
        expected: u32,
        /// The data's CRC.
        found: u32,
    },
    /// A parameter is NaN or infinite.
    #[error("weight parameter {0} is not finite")]
    NonFinite(usize),
    /// The output buffer of [`encode`] is too small.
    #[error("output buffer too small for the weight blob")]
    BufferTooSmall,
}

/// Number of `f32` parameters of an MLP with layer sizes `sizes`.
pub fn param_count(sizes: &[u16]) -> usize {
    sizes
        .windows(2)
        .map(|w| (w[0] as usize + 1) * w[1] as usize)
        .sum()
}

/// Checks a header's shape (everything but the parameters themselves)
/// against the format's `magic`.
pub(crate) fn check_shape(h: &Header, magic: [u8; 4]) -> Result<(), WeightError> {
    if h.magic != magic {
        return Err(WeightError::BadMagic);
    }
    if !(OLDEST_VERSION..=FORMAT_VERSION).contains(&h.version) {
        return Err(WeightError::UnsupportedVersion { found: h.version });
    }
    if h.version < h.action.version() {
        return Err(WeightError::Shape(match h.action {
            ActionMode::ResidualDwell { .. } => {
                "a residual with a learned dwell needs format version 3"
            }
            _ => "a residual needs format version 2",
        }));
    }
    if let Some(rho) = h.action.rho() {
        if !(rho.is_finite() && rho > 0.0 && rho <= 2.0) {
            return Err(WeightError::Shape("residual rho must be in (0, 2]"));
        }
        if usize::from(h.obs_dim) <= ACTION_DIM {
            return Err(WeightError::Shape(
                "a residual reads more than the planner's action",
            ));
        }
    }
    let sizes = &h.sizes;
    if sizes.len() < 2 {
        return Err(WeightError::Shape("fewer than one layer"));
    }
    if sizes.iter().any(|&s| s == 0 || s as usize > MAX_WIDTH) {
        return Err(WeightError::Shape("a layer width is 0 or above MAX_WIDTH"));
    }
    if sizes[0] != h.obs_dim {
        return Err(WeightError::Shape("first layer width differs from obs_dim"));
    }
    if h.action_dim as usize != ACTION_DIM {
        return Err(WeightError::Shape("action_dim is not 3"));
    }
    if sizes[sizes.len() - 1] as usize != h.head.outputs(ACTION_DIM) {
        return Err(WeightError::Shape(
            "last layer width does not match the head",
        ));
    }
    let hidden = sizes.len() - 2;
    if h.pfam_mask >> hidden != 0 {
        return Err(WeightError::Shape(
            "PFAM placed after a layer that is not hidden",
        ));
    }
    for l in 0..hidden {
        if h.pfam_mask & (1 << l) != 0 && sizes[l + 1] < 2 {
            return Err(WeightError::Shape("PFAM needs at least 2 units"));
        }
    }
    if h.pfam_mask != 0 && !(h.pfam_lambda.is_finite() && h.pfam_lambda > 0.0) {
        return Err(WeightError::Shape("PFAM lambda must be finite and > 0"));
    }
    Ok(())
}

/// Writes a blob for `header` (its `checksum` is computed here) and
/// `params_le` (little-endian `f32` bytes) into `out`; returns the length.
pub fn encode(header: &Header, params_le: &[u8], out: &mut [u8]) -> Result<usize, WeightError> {
    encode_as(
        header,
        params_le,
        out,
        MAGIC,
        4 * param_count(&header.sizes),
    )
}

/// [`encode`] for a format with its own `magic` and parameter length.
pub(crate) fn encode_as(
    header: &Header,
    params_le: &[u8],
    out: &mut [u8],
    magic: [u8; 4],
    expected: usize,
) -> Result<usize, WeightError> {
    let mut header = header.clone();
    header.checksum = crc32(params_le);
    header.version = header.action.version();
    check_shape(&header, magic)?;
    if params_le.len() != expected {
        return Err(WeightError::ParamLength {
            expected,
            found: params_le.len(),
        });
    }
    // Choose the padding that puts the parameter bytes at a multiple of 4:
    // the parameters start right after the blob minus their own length.
    let zeros = [0u8; 3];
    for pad in 0..4 {
        let used = Blob {
            header: header.clone(),
            pad: &zeros[..pad],
            params: params_le,
        }
        .write(out)?;
        if (used - params_le.len()) % 4 == 0 {
            return Ok(used);
        }
    }
    // Four consecutive pad lengths cover every residue mod 4.
    Err(WeightError::Malformed)
}

/// Decodes a blob of the format with `magic` and checks everything but the
/// parameter values: shape, padding, trailing bytes, length (`param_len`
/// of the sizes), checksum.
pub(crate) fn decode_as<'a>(
    bytes: &'a [u8],
    magic: [u8; 4],
    param_len: impl Fn(&[u16]) -> usize,
) -> Result<Blob<'a>, WeightError> {
    let (blob, rest) = Blob::read(bytes)?;
    check_shape(&blob.header, magic)?;
    if blob.pad.len() > 3 {
        return Err(WeightError::Shape("more than 3 padding bytes"));
    }
    if !rest.is_empty() {
        return Err(WeightError::TrailingBytes(rest.len()));
    }
    let expected = param_len(&blob.header.sizes);
    if blob.params.len() != expected {
        return Err(WeightError::ParamLength {
            expected,
            found: blob.params.len(),
        });
    }
    let found = crc32(blob.params);
    if found != blob.header.checksum {
        return Err(WeightError::Checksum {
            expected: blob.header.checksum,
            found,
        });
    }
    Ok(blob)
}

#[inline]
pub(crate) fn le_f32(c: &[u8]) -> f32 {
    match c {
        [a, b, c, d] => f32::from_le_bytes([*a, *b, *c, *d]),
        _ => 0.0,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A small net: 4 -> 5 -> 5 -> 6 with PFAM after the first hidden layer,
    /// parameters `p_k = 0.1 sin(k)`.
    pub(crate) fn small() -> (Header, std::vec::Vec<u8>) {
        let mut sizes = heapless::Vec::new();
        for s in [4u16, 5, 5, 6] {
            sizes.push(s).unwrap();
        }
        let h = Header {
            magic: MAGIC,
            version: OLDEST_VERSION,
            observation: ObservationMode::Paper,
            obs_dim: 4,
            action_dim: 3,
            head: Head::Gaussian,
            sizes,
            pfam_mask: 1,
            pfam_lambda: 1e-4,
            checksum: 0,
            action: ActionMode::Absolute,
        };
        let n = param_count(&h.sizes);
        let params: std::vec::Vec<u8> = (0..n)
            .flat_map(|k| (0.1 * (k as f32).sin()).to_le_bytes())
            .collect();
        (h, params)
    }

    /// [`small`] encoded.
    pub(crate) fn blob() -> std::vec::Vec<u8> {
        let (h, p) = small();
        let mut out = std::vec![0u8; 4096];
        let n = encode(&h, &p, &mut out).unwrap();
        out.truncate(n);
        out
    }

    /// [`small`] as a residual of `rho` 0.25 (format version 2).
    pub(crate) fn small_residual() -> (Header, std::vec::Vec<u8>) {
        let (h, p) = small();
        let h = Header {
            version: RESIDUAL_VERSION,
            action: ActionMode::Residual { rho: 0.25 },
            ..h
        };
        (h, p)
    }

    /// [`small`] as a residual with a learned dwell, `rho` 0.25 (format
    /// version 3).
    pub(crate) fn small_dwell() -> (Header, std::vec::Vec<u8>) {
        let (h, p) = small();
        let h = Header {
            version: DWELL_VERSION,
            action: ActionMode::ResidualDwell { rho: 0.25 },
            ..h
        };
        (h, p)
    }

    fn encoded((h, p): (Header, std::vec::Vec<u8>)) -> std::vec::Vec<u8> {
        let mut out = std::vec![0u8; 4096];
        let n = encode(&h, &p, &mut out).unwrap();
        out.truncate(n);
        out
    }

    /// The committed version-1 encoding of [`small`].
    const GOLDEN_V1: &[u8] = include_bytes!("../tests/golden/small-v1.bin");
    /// The committed version-2 encoding of [`small_residual`].
    const GOLDEN_V2: &[u8] = include_bytes!("../tests/golden/small-v2.bin");
    /// The committed version-3 encoding of [`small_dwell`].
    const GOLDEN_V3: &[u8] = include_bytes!("../tests/golden/small-v3.bin");

    #[test]
    fn golden_blobs_are_byte_exact() {
        if std::env::var_os("AEROCHARGE_BLESS_GOLDEN").is_some() {
            // only for a deliberate new format (with a new FORMAT_VERSION)
            std::fs::write("tests/golden/small-v1.bin", blob()).unwrap();
            std::fs::write("tests/golden/small-v2.bin", encoded(small_residual())).unwrap();
            std::fs::write("tests/golden/small-v3.bin", encoded(small_dwell())).unwrap();
            return;
        }
        // the encoder writes exactly the committed bytes ...
        assert_eq!(blob(), GOLDEN_V1, "the v1 encoding changed");
        // ... whose layout is the documented one: postcard varints and the
        // magic first, the parameters last and 4-aligned
        // magic; version 1 and the observation mode (Paper = variant 0) as
        // varints; obs_dim 4, action_dim 3, head 0 (Gaussian); 4 sizes
        assert_eq!(
            &GOLDEN_V1[..14],
            b"ACPW\x01\x00\x04\x03\x00\x04\x04\x05\x05\x06"
        );
        let (h, p) = small();
        let (decoded, rest) = Blob::read(GOLDEN_V1).unwrap();
        assert!(rest.is_empty());
        assert_eq!(
            decoded.header,
            Header {
                checksum: crc32(&p),
                ..h.clone()
            }
        );
        assert_eq!(decoded.params, &p[..]);
        let at = GOLDEN_V1.len() - p.len();
        assert_eq!(at % 4, 0);
        assert_eq!(&GOLDEN_V1[at..], &p[..]);
        // 91 parameters of 4 bytes after a 28-byte header (with padding)
        assert_eq!(GOLDEN_V1.len(), 28 + 4 * 91);

        // version 2: the same header with version 2, then after the
        // checksum the action mode (Residual = variant 1) and rho as 4
        // little-endian bytes
        assert_eq!(
            encoded(small_residual()),
            GOLDEN_V2,
            "the v2 encoding changed"
        );
        assert_eq!(&GOLDEN_V2[..5], b"ACPW\x02");
        assert_eq!(&GOLDEN_V2[5..14], &GOLDEN_V1[5..14]);
        let crc = crc32(&p);
        // the v1 header ends with the checksum (a varint), then padding:
        // the v2 one puts [1, 0.25f32 LE] right after that checksum
        let mut v1_head = std::vec![0u8; 64];
        let k = postcard::to_slice(&HeaderV1::of(&Header { checksum: crc, ..h }), &mut v1_head)
            .unwrap()
            .len();
        assert_eq!(&GOLDEN_V2[5..k], &GOLDEN_V1[5..k]);
        assert_eq!(GOLDEN_V2[k], 1);
        assert_eq!(&GOLDEN_V2[k + 1..k + 5], &0.25f32.to_le_bytes());
        let (decoded, rest) = Blob::read(GOLDEN_V2).unwrap();
        assert!(rest.is_empty());
        assert_eq!(decoded.header.action, ActionMode::Residual { rho: 0.25 });
        assert_eq!(decoded.header.version, 2);
        assert_eq!(decoded.params, &p[..]);
        assert_eq!((GOLDEN_V2.len() - p.len()) % 4, 0);

        // version 3: version 2's bytes but for the version and the action
        // mode's variant (ResidualDwell = 2)
        assert_eq!(encoded(small_dwell()), GOLDEN_V3, "the v3 encoding changed");
        assert_eq!(GOLDEN_V3.len(), GOLDEN_V2.len());
        assert_eq!(GOLDEN_V3[4], 3);
        assert_eq!(GOLDEN_V3[k], 2);
        for (i, (a, b)) in GOLDEN_V3.iter().zip(GOLDEN_V2).enumerate() {
            if i != 4 && i != k {
                assert_eq!(a, b, "byte {i}");
            }
        }
        let (decoded, rest) = Blob::read(GOLDEN_V3).unwrap();
        assert!(rest.is_empty());
        assert_eq!(
            decoded.header.action,
            ActionMode::ResidualDwell { rho: 0.25 }
        );
        assert_eq!(decoded.header.version, 3);
        assert_eq!(decoded.params, &p[..]);
    }

    #[test]
    fn the_encoder_writes_the_oldest_version_that_holds_the_header() {
        // whatever version the caller put in the header
        for v in [0u16, 1, 2, 7] {
            let (h, p) = small();
            let b = encoded((Header { version: v, ..h }, p.clone()));
            assert_eq!(b, GOLDEN_V1);
            let (h, _) = small_residual();
            let b = encoded((Header { version: v, ..h }, p.clone()));
            assert_eq!(b, GOLDEN_V2);
            let (h, _) = small_dwell();
            let b = encoded((Header { version: v, ..h }, p));
            assert_eq!(b, GOLDEN_V3);
        }
    }

    #[test]
    fn a_bad_residual_is_refused_by_name() {
        let mut out = [0u8; 4096];
        for rho in [0.0f32, -0.1, 2.5, f32::NAN, f32::INFINITY] {
            let (h, p) = small_residual();
            let h = Header {
                action: ActionMode::Residual { rho },
                ..h
            };
            assert_eq!(
                encode(&h, &p, &mut out),
                Err(WeightError::Shape("residual rho must be in (0, 2]")),
                "{rho}"
            );
        }
        // a v1 header cannot say residual: the bytes of GOLDEN_V2 with the
        // version set back to 1 decode as a (malformed) v1 blob
        let mut b = GOLDEN_V2.to_vec();
        b[4] = 1;
        assert!(decode_as(&b, MAGIC, |s| 4 * param_count(s)).is_err());
        // and a residual's own check: version 2 required
        let (h, _) = small_residual();
        assert_eq!(
            check_shape(&Header { version: 1, ..h }, MAGIC),
            Err(WeightError::Shape("a residual needs format version 2"))
        );
        // a learned dwell needs version 3, and its rho is checked as a
        // residual's
        let (h, p) = small_dwell();
        assert_eq!(
            check_shape(
                &Header {
                    version: 2,
                    ..h.clone()
                },
                MAGIC
            ),
            Err(WeightError::Shape(
                "a residual with a learned dwell needs format version 3"
            ))
        );
        let h = Header {
            action: ActionMode::ResidualDwell { rho: 3.0 },
            ..h
        };
        assert_eq!(
            encode(&h, &p, &mut out),
            Err(WeightError::Shape("residual rho must be in (0, 2]"))
        );
        // a kernel of version 2 would refuse GOLDEN_V3 by its version: so
        // does this one for a version past its own
        let mut b = GOLDEN_V3.to_vec();
        b[4] = 4;
        assert_eq!(
            decode_as(&b, MAGIC, |s| 4 * param_count(s)).map(|_| ()),
            Err(WeightError::UnsupportedVersion { found: 4 })
        );
    }

    #[test]
    fn a_residual_fits_the_observation_plus_the_planners_action() {
        // 4 inputs = 1 + 3: no layout has 1 value, so the residual fits
        // nothing here; widen the net to the paper layout of N = 1 (4) + 3
        let (h, _) = small_residual();
        let one = Scenario {
            n_sensors: 1,
            sensors: heapless::Vec::new(),
            ..Scenario::default()
        };
        let e = h.check_fits(&one).unwrap_err();
        assert_eq!(
            e.to_string(),
            "policy (a residual of rho 0.25 on the planner) takes Paper observations of 1 \
             values and the planner's 3-value action; the scenario gives Paper with 4"
        );
        let h7 = Header { obs_dim: 7, ..h };
        assert_eq!(h7.check_fits(&one), Ok(()));
        // the same width read as an absolute policy does not fit
        let abs = Header {
            action: ActionMode::Absolute,
            ..h7
        };
        assert!(abs.check_fits(&one).is_err());
    }

    #[test]
    fn header_fits_only_its_observation() {
        let (h, _) = small(); // 4 inputs, paper layout: 2 + 2 N with N = 1
        let one = Scenario {
            n_sensors: 1,
            sensors: heapless::Vec::new(),
            ..Scenario::default()
        };
        assert_eq!(h.check_fits(&one), Ok(()));
        let e = h.check_fits(&Scenario::default()).unwrap_err(); // 42 values
        assert_eq!(
            (e.policy_dim, e.scenario_dim, e.scenario_mode),
            (4, 42, ObservationMode::Paper)
        );
        assert_eq!(
            e.to_string(),
            "policy takes Paper observations of 4 values; the scenario gives Paper with 42"
        );
        let extended = Scenario {
            observation: ObservationMode::Extended,
            ..one
        };
        let e = h.check_fits(&extended).unwrap_err();
        assert_eq!(e.scenario_mode, ObservationMode::Extended);
    }

    #[test]
    fn round_trip() {
        let b = blob();
        let (h, p) = small();
        let decoded = decode_as(&b, MAGIC, |s| 4 * param_count(s)).unwrap();
        assert_eq!(decoded.header.sizes, h.sizes);
        assert_eq!(decoded.header.checksum, crc32(&p));
        assert_eq!(decoded.params, &p[..]);
    }

    #[test]
    fn param_count_by_hand() {
        // (4 + 1) 5 + (5 + 1) 5 + (5 + 1) 6 = 25 + 30 + 36
        assert_eq!(param_count(&[4, 5, 5, 6]), 91);
        assert_eq!(
            param_count(&[42, 256, 256, 6]),
            43 * 256 + 257 * 256 + 257 * 6
        );
    }

    proptest! {
        #[test]
        fn decoding_never_panics_on_any_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let _ = decode_as(&bytes, MAGIC, |s| 4 * param_count(s));
        }
    }
}
