use core::fmt;

/// What a PCU's constructor or a task refuses. `Copy`, no heap, fit for `no_std`.
///
/// The runtime crate wraps these with the joint, link or task name the user
/// gave; here the facts are the numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// A selection `H` must have between 1 and 6 rows.
    SelectionRows {
        /// Rows given.
        rows: usize,
    },
    /// A number that must be finite is not (NaN or ±∞).
    NonFinite {
        /// Which input: "selection", "weight", "tool", "target", "damping", "axis", "origin", "position", "gain".
        what: &'static str,
    },
    /// A task weight must be ≥ 0 (W is positive semi-definite).
    NegativeWeight {
        /// Row of `H` the weight belongs to.
        row: usize,
        /// The value given.
        value: f64,
    },
    /// A joint's damping μ must be ≥ 0.
    NegativeDamping {
        /// The value given.
        value: f64,
    },
    /// A gain of closed-loop IK must be ≥ 0.
    NegativeGain {
        /// The value given.
        value: f64,
    },
    /// A joint axis of zero length has no direction.
    ZeroAxis,
    /// A target vector must have as many entries as the task has rows.
    TargetRows {
        /// Rows the task has.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// A weight vector must have as many entries as the task has rows.
    WeightRows {
        /// Rows the task has.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// A trajectory the task cannot follow.
    Trajectory {
        /// What is wrong.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// A task slot index past the PCU's tasks.
    NoSuchTask {
        /// Index asked for.
        index: usize,
        /// Tasks the PCU owns.
        count: usize,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::SelectionRows { rows } => {
                write!(f, "a selection H needs 1 to 6 rows, got {rows}")
            }
            Error::NonFinite { what } => write!(f, "{what} contains a non-finite number"),
            Error::NegativeWeight { row, value } => {
                write!(f, "weight of row {row} is {value}, must be >= 0")
            }
            Error::NegativeDamping { value } => write!(f, "damping is {value}, must be >= 0"),
            Error::NegativeGain { value } => write!(f, "gain is {value}, must be >= 0"),
            Error::ZeroAxis => write!(f, "joint axis has zero length"),
            Error::TargetRows { expected, got } => {
                write!(f, "target has {got} entries, the task has {expected} rows")
            }
            Error::WeightRows { expected, got } => {
                write!(f, "weight has {got} entries, the task has {expected} rows")
            }
            Error::Trajectory { what, value } => write!(f, "{what} (got {value})"),
            Error::NoSuchTask { index, count } => {
                write!(f, "task slot {index} does not exist, the PCU owns {count}")
            }
        }
    }
}

impl core::error::Error for Error {}
