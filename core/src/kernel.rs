//! Either inference kernel, chosen by the blob's magic: the float kernel
//! ([`crate::policy`], `b"ACPW"`) or the int8 one ([`crate::qpolicy`],
//! `b"ACQ8"`). What every consumer of a `policy.bin` (evaluation, the
//! firmware loop, the MAVLink bridge) flies, so a quantized blob works
//! wherever a float one does.

use crate::ops::{KernelError, KernelMath};
use crate::policy::{PolicyNet, Scratch};
use crate::qpolicy::{QPolicyNet, QScratch, Q8_MAGIC};
use crate::weights::{Header, WeightError};
use crate::ACTION_DIM;

/// A checked policy of either format, borrowing its parameters.
#[derive(Clone, Debug)]
pub enum Kernel<'a> {
    /// `f32` weights.
    F32(PolicyNet<'a>),
    /// int8 weights with per-row scales.
    Q8(QPolicyNet<'a>),
}

/// Activation storage for either kernel (no heap; 4 864 bytes at the
/// largest width: the float kernel's two 256-value vectors, and the int8
/// kernel's two plus its 256 quantized inputs and their 128 packed pairs).
#[derive(Clone, Debug, Default)]
pub struct KernelScratch {
    f32: Scratch,
    q8: QScratch,
}

impl KernelScratch {
    /// Zeroed scratch, usable in a `static`.
    pub const fn new() -> Self {
        KernelScratch {
            f32: Scratch::new(),
            q8: QScratch::new(),
        }
    }
}

impl<'a> Kernel<'a> {
    /// Checks and decodes a blob of either format; every malformed input is
    /// a [`WeightError`], never a panic.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, WeightError> {
        if bytes.get(..4) == Some(&Q8_MAGIC[..]) {
            QPolicyNet::from_bytes(bytes).map(Kernel::Q8)
        } else {
            PolicyNet::from_bytes(bytes).map(Kernel::F32)
        }
    }

    /// The blob's header (observation layout, sizes, head, PFAM).
    pub fn header(&self) -> &Header {
        match self {
            Kernel::F32(n) => n.header(),
            Kernel::Q8(n) => n.header(),
        }
    }

    /// True for an int8 blob.
    pub fn is_q8(&self) -> bool {
        matches!(self, Kernel::Q8(_))
    }

    /// The action `tanh(mean)` in `[-1, 1]^3` for one observation; a wrong
    /// length or a non-finite value is a [`KernelError`].
    pub fn act(
        &self,
        obs: &[f32],
        scratch: &mut KernelScratch,
    ) -> Result<[f32; ACTION_DIM], KernelError> {
        match self {
            Kernel::F32(n) => n.act(obs, &mut scratch.f32),
            Kernel::Q8(n) => n.act(obs, &mut scratch.q8),
        }
    }

    /// [`Kernel::act`] with the transcendental functions of `M`
    /// ([`crate::ops::Libm`] or [`crate::ops::Fast`]), whatever the
    /// `fast-math` feature says.
    pub fn act_in<M: KernelMath>(
        &self,
        obs: &[f32],
        scratch: &mut KernelScratch,
    ) -> Result<[f32; ACTION_DIM], KernelError> {
        match self {
            Kernel::F32(n) => n.act_in::<M>(obs, &mut scratch.f32),
            Kernel::Q8(n) => n.act_in::<M>(obs, &mut scratch.q8),
        }
    }
}
