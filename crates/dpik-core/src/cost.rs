//! The cost of everything downstream of a body, in either form (ALGORITHM.md
//! §3 and §3a): what an up message carries, and what a coupled path's cost
//! collapses to.

use crate::factor::Factor;
use crate::quadratic::{Form, Quadratic};
use crate::screw::Twist;

/// A 6-dim cost (of a body's twist) in one of the two forms of ALGORITHM.md
/// §3 and §3a, as an up message carries it: 21 + 6 + 1 numbers either way, plus the tasks' scale used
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

    /// The Y-node combine (ALGORITHM.md §3, §3a): adds `other`; false, and
    /// nothing added, where it is in another form.
    #[inline]
    pub fn add(&mut self, other: &Cost) -> bool {
        match (self, other) {
            (Cost::Information(a), Cost::Information(b)) => a.add(b),
            (Cost::SquareRoot(a), Cost::SquareRoot(b)) => a.add(b),
            _ => return false,
        }
        true
    }

    /// The cost at `v`.
    pub fn cost(&self, v: &Twist) -> f64 {
        match self {
            Cost::Information(q) => q.cost(v),
            Cost::SquareRoot(f) => f.cost(v),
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
