//! Child → parent: the downstream cost as a function of the parent's twist.

use super::Status;
use crate::factor::Factor;
use crate::quadratic::{Form, Quadratic};

/// The **up** message (ALGORITHM.md §5): tick number, status, and the cost of
/// everything downstream of the sender as a function of its parent body's
/// spatial twist (angular-first), in one of two forms (§3, §3a): a
/// [`Quadratic`] `(P, r, γ)` or a [`Factor`] `(R, z, ρ)`, 21 + 6 + 1 numbers
/// either way, plus the tasks' scale used for rank decisions. The status
/// flag [`Status::SQUARE_ROOT`] says which. 256 bytes, always.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Up {
    /// The tick this message belongs to.
    pub tick: u64,
    /// Flags and fault.
    pub status: Status,
    /// The downstream cost, in the form the status names (the numbers of a
    /// `Quadratic` or of a `Factor`: the two have one layout).
    cost: Quadratic,
}

impl Up {
    /// Bytes on the wire.
    pub const SIZE: usize = core::mem::size_of::<Up>();

    /// A message that carries only a fault (and a zero cost, in the
    /// information form).
    pub fn fault(tick: u64, status: Status) -> Up {
        Up {
            tick,
            status,
            cost: Quadratic::ZERO,
        }
    }

    /// A message with no cost yet (zero in either form), in `form`.
    pub fn empty(tick: u64, form: Form) -> Up {
        let mut up = Up::fault(tick, Status::OK);
        up.status = up.status.with_form(form);
        up
    }

    /// The form of the cost carried.
    #[inline]
    pub fn form(&self) -> Form {
        self.status.form()
    }

    /// The cost, if it is in the information form.
    #[inline]
    pub fn quadratic(&self) -> Option<&Quadratic> {
        (self.form() == Form::Information).then_some(&self.cost)
    }

    /// The cost, if it is in the information form.
    #[inline]
    pub fn quadratic_mut(&mut self) -> Option<&mut Quadratic> {
        (self.form() == Form::Information).then_some(&mut self.cost)
    }

    /// The cost, if it is in square-root form.
    #[inline]
    pub fn factor(&self) -> Option<&Factor> {
        (self.form() == Form::SquareRoot).then(|| bytemuck::cast_ref(&self.cost))
    }

    /// The cost, if it is in square-root form.
    #[inline]
    pub fn factor_mut(&mut self) -> Option<&mut Factor> {
        (self.form() == Form::SquareRoot).then(|| bytemuck::cast_mut(&mut self.cost))
    }

    /// The cost at `V = 0` (`γ`, or `‖z‖² + ρ`): at the root, the optimal
    /// cost of the tick (ALGORITHM.md §3, §3a).
    pub fn at_rest(&self) -> f64 {
        match self.factor() {
            Some(f) => f.at_rest(),
            None => self.cost.gamma,
        }
    }

    /// Makes the cost non-finite (a fault injected for tests of the fault path).
    pub fn poison(&mut self) {
        self.cost.gamma = f64::NAN;
    }

    /// True if every number is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.cost.is_finite()
    }
}
