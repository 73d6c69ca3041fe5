//! Child → parent: the downstream cost as a function of the parent's twist.

use super::status::{DecodeError, Status};
pub use crate::cost::Cost;
use crate::quadratic::{Form, Quadratic};

/// The **up** message (ALGORITHM.md §5): tick number, status, and the cost of
/// everything downstream of the sender as a function of its parent body's
/// spatial twist (angular-first). 264 bytes, always.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::NoUninit, bytemuck::CheckedBitPattern)]
#[repr(C)]
pub struct Up {
    /// The tick this message belongs to.
    pub tick: u64,
    /// Flags and fault.
    pub status: Status,
    /// The downstream cost, in the network's form.
    pub cost: Cost,
}

/// An up message's bytes as a transport carries them: any bit pattern. A
/// receiver takes it with [`Up::from_frame`], which checks that it is one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(transparent)]
pub struct UpFrame(pub [u64; Up::SIZE / 8]);

impl Up {
    /// Bytes on the wire.
    pub const SIZE: usize = core::mem::size_of::<Up>();

    /// A message that carries only a fault (and a zero cost, in the
    /// information form).
    pub fn fault(tick: u64, status: Status) -> Up {
        Up {
            tick,
            status,
            cost: Cost::Information(Quadratic::ZERO),
        }
    }

    /// A message with no cost yet, in `form`.
    pub fn empty(tick: u64, form: Form) -> Up {
        Up {
            tick,
            status: Status::OK,
            cost: Cost::zero(form),
        }
    }

    /// The form of the cost carried.
    #[inline]
    pub fn form(&self) -> Form {
        self.cost.form()
    }

    /// The cost at `V = 0`: at the root, the optimal cost of the tick
    /// ([`Cost::at_rest`]).
    pub fn at_rest(&self) -> f64 {
        self.cost.at_rest()
    }

    /// Makes the cost non-finite (a fault injected for tests of the fault path).
    pub fn poison(&mut self) {
        match &mut self.cost {
            Cost::Information(q) => q.gamma = f64::NAN,
            Cost::SquareRoot(f) => f.rho = f64::NAN,
        }
    }

    /// True if every number is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.cost.is_finite()
    }

    /// Its bytes, for a transport.
    #[inline]
    pub fn to_frame(&self) -> UpFrame {
        bytemuck::cast(*self)
    }

    /// The message of `frame`, or why its bytes are none (a form this build
    /// does not know).
    #[inline]
    pub fn from_frame(frame: &UpFrame) -> Result<Up, DecodeError> {
        // The cost's tag follows the tick (1 word) and the status (2).
        bytemuck::checked::try_cast(*frame).map_err(|_| DecodeError {
            tag: u32::try_from(frame.0[3]).unwrap_or(u32::MAX),
            what: "an up message whose cost is in a form this build does not know",
        })
    }
}
