//! Child → parent: the downstream cost as a function of the parent's twist.

use super::{all_finite, Status};
use crate::quadratic::{Quadratic, Sym6};
use nalgebra::Vector6;

/// The **up** message (ALGORITHM.md §5): tick number, status, and the
/// quadratic `(P, r, γ)` (21 + 6 + 1 numbers) of everything downstream of the
/// sender, as a function of its parent body's spatial twist (angular-first),
/// plus the tasks' scale used for rank decisions. 256 bytes, always.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Up {
    /// The tick this message belongs to.
    pub tick: u64,
    /// Flags and fault.
    pub status: Status,
    /// `P`, packed upper triangle ([`Sym6`]).
    pub p: [f64; 21],
    /// `r`.
    pub r: [f64; 6],
    /// `γ`.
    pub gamma: f64,
    /// Sum of the traces of the task quadratics folded in.
    pub scale: f64,
}

impl Up {
    /// Bytes on the wire.
    pub const SIZE: usize = core::mem::size_of::<Up>();

    /// The message of `q` for `tick`.
    #[inline]
    pub fn new(tick: u64, status: Status, q: &Quadratic) -> Up {
        Up {
            tick,
            status,
            p: q.p.0,
            r: q.r.into(),
            gamma: q.gamma,
            scale: q.scale,
        }
    }

    /// A message that carries only a fault.
    pub fn fault(tick: u64, status: Status) -> Up {
        Up::new(tick, status, &Quadratic::ZERO)
    }

    /// The quadratic carried.
    #[inline]
    pub fn quadratic(&self) -> Quadratic {
        Quadratic {
            p: Sym6(self.p),
            r: Vector6::from(self.r),
            gamma: self.gamma,
            scale: self.scale,
        }
    }

    /// True if every number is finite.
    pub fn is_finite(&self) -> bool {
        all_finite(&self.p)
            && all_finite(&self.r)
            && self.gamma.is_finite()
            && self.scale.is_finite()
    }
}
