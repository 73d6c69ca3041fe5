//! Child → parent: the downstream cost as a function of the parent's twist.

use super::status::{DecodeError, Status};
use crate::factor::Factor;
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

/// The cost an up message carries, in one of the two forms of ALGORITHM.md
/// §3 and §3a: 21 + 6 + 1 numbers either way, plus the tasks' scale used
/// for rank decisions.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::NoUninit, bytemuck::CheckedBitPattern)]
#[repr(u64)]
pub enum Cost {
    /// `(P, r, γ)`: `C(V) = Vᵀ P V − 2 rᵀ V + γ` (§3).
    Information(Quadratic),
    /// `(R, z, ρ)`: `C(V) = ‖R V − z‖² + ρ` (§3a).
    SquareRoot(Factor),
}

impl Cost {
    /// No cost at all, in `form`.
    pub fn zero(form: Form) -> Cost {
        match form {
            Form::Information => Cost::Information(Quadratic::ZERO),
            Form::SquareRoot => Cost::SquareRoot(Factor::ZERO),
        }
    }

    /// Its form.
    #[inline]
    pub fn form(&self) -> Form {
        match self {
            Cost::Information(_) => Form::Information,
            Cost::SquareRoot(_) => Form::SquareRoot,
        }
    }

    /// The cost at `V = 0` (`γ`, or `‖z‖² + ρ`): at the root, the optimal
    /// cost of the tick (ALGORITHM.md §3, §3a).
    #[inline]
    pub fn at_rest(&self) -> f64 {
        match self {
            Cost::Information(q) => q.gamma,
            Cost::SquareRoot(f) => f.at_rest(),
        }
    }

    /// True if every number is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        match self {
            Cost::Information(q) => q.is_finite(),
            Cost::SquareRoot(f) => f.is_finite(),
        }
    }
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
