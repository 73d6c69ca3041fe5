//! Child → parent: the downstream cost as a function of the parent's twist.

use super::{all_finite, Status};
use crate::quadratic::Quadratic;

/// The **up** message (ALGORITHM.md §5): tick number, status, and the
/// [`Quadratic`] `(P, r, γ)` (21 + 6 + 1 numbers, plus the tasks' scale used
/// for rank decisions) of everything downstream of the sender, as a function
/// of its parent body's spatial twist (angular-first). 256 bytes, always.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Up {
    /// The tick this message belongs to.
    pub tick: u64,
    /// Flags and fault.
    pub status: Status,
    /// The downstream cost.
    pub quadratic: Quadratic,
}

impl Up {
    /// Bytes on the wire.
    pub const SIZE: usize = core::mem::size_of::<Up>();

    /// A message that carries only a fault.
    pub fn fault(tick: u64, status: Status) -> Up {
        Up {
            tick,
            status,
            quadratic: Quadratic::ZERO,
        }
    }

    /// True if every number is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        let q = &self.quadratic;
        all_finite(&q.p.0) && all_finite(q.r.as_slice()) && (q.gamma + q.scale).is_finite()
    }
}
