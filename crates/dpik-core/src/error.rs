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
        /// Which input.
        what: Input,
    },
    /// A finite number beyond ±[`MAX_MAGNITUDE`].
    TooLarge {
        /// Which input.
        what: Input,
        /// The value given.
        value: f64,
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
    /// A trajectory (or a speed bound of its gains) the task cannot follow.
    Trajectory {
        /// What is wrong.
        what: TrajectoryFault,
        /// The value given.
        value: f64,
    },
    /// A command for another kind of PCU (a joint's position sent to a Y
    /// node, a pose pass to a joint).
    WrongPcu,
    /// A task slot index past the PCU's tasks.
    NoSuchTask {
        /// Index asked for.
        index: usize,
        /// Tasks the PCU owns.
        count: usize,
    },
    /// A hold (a closed chain) asked of a task that is not relative.
    NotRelative,
    /// A priority level out of `1..=max` (ALGORITHM.md §10).
    Priority {
        /// The level given.
        level: u32,
        /// The lowest level there may be.
        max: u32,
    },
    /// At most 0 sweeps asked of a tick's bounds (ALGORITHM.md §12): a tick
    /// needs at least one.
    NoSweeps,
    /// More collision rows given a link than it holds (ALGORITHM.md §12).
    TooManyRows {
        /// Rows given.
        count: usize,
        /// The most a link holds ([`crate::MAX_LINK_ROWS`]).
        max: usize,
    },
    /// Collision rows given a PCU whose network keeps none (built without
    /// the rows' level, ALGORITHM.md §12), or the root (its link, the
    /// world, does not move).
    NoRows,
}

/// The largest magnitude of any number dpik takes as input (lengths in m,
/// velocities, gains, weights, selection entries, damping, positions,
/// trajectories). A tick multiplies a handful of inputs (a weight, two
/// selection entries, lever arms, a gain and an error) and squares some
/// products: from inputs within ±1e12 no intermediate comes near f64's
/// 1.8e308, so a tick of accepted inputs is finite. Physical robots sit
/// many orders of magnitude inside it.
pub const MAX_MAGNITUDE: f64 = 1e12;

/// Checks that every number of `values` is finite and within
/// ±[`MAX_MAGNITUDE`]; else the error naming `what` (and the value).
pub fn check_numbers<'a>(
    what: Input,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<(), Error> {
    for &value in values {
        if !value.is_finite() {
            return Err(Error::NonFinite { what });
        }
        if value.abs() > MAX_MAGNITUDE {
            return Err(Error::TooLarge { what, value });
        }
    }
    Ok(())
}

/// The inputs a PCU checks, as named in [`Error::NonFinite`]. A wire code
/// each (`as u32`), so that a refusal crosses processes as it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
#[non_exhaustive]
pub enum Input {
    /// A task's selection `H`.
    Selection = 1,
    /// A task's weight.
    Weight = 2,
    /// A task's tool offset.
    Tool = 3,
    /// A task's target (`θ̄`, a pose, a feed-forward).
    Target = 4,
    /// A joint's damping μ.
    Damping = 5,
    /// A joint's axis.
    Axis = 6,
    /// A joint's origin transform.
    Origin = 7,
    /// A joint's position.
    Position = 8,
    /// A closed-loop IK gain.
    Gain = 9,
    /// A trajectory's numbers.
    Trajectory = 10,
    /// A collision row's numbers (ALGORITHM.md §12).
    Row = 11,
}

impl Input {
    /// Every input, in code order.
    pub const ALL: [Input; 11] = [
        Input::Selection,
        Input::Weight,
        Input::Tool,
        Input::Target,
        Input::Damping,
        Input::Axis,
        Input::Origin,
        Input::Position,
        Input::Gain,
        Input::Trajectory,
        Input::Row,
    ];

    /// The input of a wire code.
    pub fn from_code(code: u32) -> Option<Input> {
        Input::ALL.into_iter().find(|i| *i as u32 == code)
    }

    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Input::Selection => "selection",
            Input::Weight => "weight",
            Input::Tool => "tool",
            Input::Target => "target",
            Input::Damping => "damping",
            Input::Axis => "axis",
            Input::Origin => "origin",
            Input::Position => "position",
            Input::Gain => "gain",
            Input::Trajectory => "trajectory",
            Input::Row => "collision row",
        }
    }
}

impl fmt::Display for Input {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What is wrong with a trajectory or a speed bound ([`Error::Trajectory`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
#[non_exhaustive]
pub enum TrajectoryFault {
    /// A circle's radius is not > 0.
    Radius = 1,
    /// A circle's axis has zero length.
    ZeroAxis = 2,
    /// A circle's start direction lies along its axis.
    StartAlongAxis = 3,
    /// A circle's axis and start direction are not unit and at right angles.
    NotOrthonormal = 4,
    /// A speed bound is not > 0.
    SpeedBound = 5,
    /// The waypoint count is not 1 to 16.
    WaypointCount = 6,
    /// Waypoint times do not increase.
    WaypointTimes = 7,
    /// An orientation quaternion is not of unit norm.
    NotUnitQuaternion = 8,
    /// A circle's frequency is zero (it would never turn).
    Frequency = 9,
}

impl TrajectoryFault {
    /// Every fault, in code order.
    pub const ALL: [TrajectoryFault; 9] = [
        TrajectoryFault::Radius,
        TrajectoryFault::ZeroAxis,
        TrajectoryFault::StartAlongAxis,
        TrajectoryFault::NotOrthonormal,
        TrajectoryFault::SpeedBound,
        TrajectoryFault::WaypointCount,
        TrajectoryFault::WaypointTimes,
        TrajectoryFault::NotUnitQuaternion,
        TrajectoryFault::Frequency,
    ];

    /// The fault of a wire code.
    pub fn from_code(code: u32) -> Option<TrajectoryFault> {
        TrajectoryFault::ALL.into_iter().find(|i| *i as u32 == code)
    }
}

impl fmt::Display for TrajectoryFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TrajectoryFault::Radius => "circle radius must be > 0",
            TrajectoryFault::ZeroAxis => "circle axis has zero length",
            TrajectoryFault::StartAlongAxis => "circle start direction is along its axis",
            TrajectoryFault::NotOrthonormal => {
                "circle axis and start direction must be unit and at right angles"
            }
            TrajectoryFault::SpeedBound => "a speed bound must be > 0",
            TrajectoryFault::WaypointCount => "waypoint count must be 1 to 16",
            TrajectoryFault::WaypointTimes => "waypoint times must increase",
            TrajectoryFault::NotUnitQuaternion => "an orientation quaternion must have norm 1",
            TrajectoryFault::Frequency => {
                "circle frequency must be nonzero (negative turns the other way)"
            }
        })
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::SelectionRows { rows } => {
                write!(f, "a selection H needs 1 to 6 rows, got {rows}")
            }
            Error::NonFinite { what } => write!(f, "{what} contains a non-finite number"),
            Error::TooLarge { what, value } => write!(
                f,
                "{what} contains {value:e}, beyond the ±{MAX_MAGNITUDE:e} dpik accepts"
            ),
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
            Error::WrongPcu => write!(f, "the command is for another kind of PCU"),
            Error::NotRelative => write!(f, "only a relative task can hold a relative pose"),
            Error::Priority { level, max } => write!(
                f,
                "priority level {level} does not exist: levels go from 1 (the highest) to {max}"
            ),
            Error::NoSweeps => write!(f, "max sweeps is 0: a tick of bounds needs at least 1"),
            Error::TooManyRows { count, max } => write!(
                f,
                "{count} collision rows given one link: it holds at most {max}"
            ),
            Error::NoRows => write!(
                f,
                "collision rows given a PCU that keeps none (the root, or a network built without the rows' level)"
            ),
        }
    }
}

impl core::error::Error for Error {}

/// True if no entry is NaN or ±∞. A branch-free fold (no short circuit, no
/// serial float adds), so that it vectorizes.
#[inline]
pub(crate) fn all_finite(xs: &[f64]) -> bool {
    xs.iter()
        .fold(0u64, |bad, x| bad | u64::from(!x.is_finite()))
        == 0
}
