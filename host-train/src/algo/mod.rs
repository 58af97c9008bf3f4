//! The learning algorithms, one file each, readable top to bottom.
//!
//! - [`sac`]: SAC (Haarnoja et al. 2018) with the three SAC-PPV switches:
//!   PFAM in the actor, PER, and value-based reward centering (VRC).

pub mod sac;

/// Concatenates `a` (`batch x na`) and `b` (`batch x nb`) row by row into
/// `out` (`batch x (na + nb)`): the critic's `(s, a)` input.
pub fn concat_rows<T: Copy>(
    a: &[T],
    na: usize,
    b: &[T],
    nb: usize,
    batch: usize,
    out: &mut Vec<T>,
) {
    out.clear();
    for r in 0..batch {
        out.extend_from_slice(&a[r * na..(r + 1) * na]);
        out.extend_from_slice(&b[r * nb..(r + 1) * nb]);
    }
}
