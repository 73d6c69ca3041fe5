//! # dpik-core: the PCU algorithms of distributed DP kinematic inversion
//!
//! Every joint of a modular robot, with the link it carries, is a 1-DoF
//! "atomic manipulator" with its own processing and communication unit (PCU).
//! This crate holds what one PCU computes, and nothing else: the PCU
//! ([`Pcu`], of one [`Kind`]: a [`JointPcu`], a [`YNode`] or the [`Root`]),
//! the constant-size value function it passes up ([`Quadratic`], or
//! [`Factor`] in square-root form: a [`Cost`]), the tasks it owns
//! ([`Task`]), the joint screws ([`Screw`]) and the messages ([`Up`],
//! [`Down`], and [`Coupled`] on a relative task's paths). No PCU can see the
//! structure: each constructor takes local parameters only.
//!
//! Conventions (ALGORITHM.md §1): the world frame is the root link's frame;
//! twists are **angular-first** `[ω; v]` (rad/s, m/s); a spatial twist is
//! referred to the world origin. Poses are `IsometryMatrix3<f64>` in metres.
//!
//! `#![no_std]`: the per-tick path allocates nothing. Building a PCU stores its
//! tasks in an `alloc::vec::Vec`, once, at construction.
#![no_std]
#![warn(missing_docs)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod cost;
mod error;
mod factor;
pub mod kinematics;
pub mod levels;
pub mod message;
pub mod pcu;
mod quadratic;
mod screw;
mod task;
pub mod trajectory;
mod wide;

pub use error::{check_numbers, Error, Input, TrajectoryFault, MAX_MAGNITUDE};
pub use factor::{Factor, Row, Tri6};
pub use kinematics::{pose_error, JointKind, JointModel, Limits, Pose};
pub use levels::{total, MAX_LEVELS, SINGULAR_BELOW};
pub use message::{
    Change, Command, Cost, Coupled, Decision, DecodeError, Down, FaultKind, FromPcu, Injection,
    Kkt, PcuId, Prices, Reduction, Report, RowId, Status, Sweep, TickDone, Up, UpFrame, MAX_ROWS,
    ROW_RANK_TOLERANCE,
};
pub use pcu::{Inequality, JointPcu, Kind, Params, PathEnd, Pcu, Root, YNode, MAX_LINK_ROWS};
pub use quadratic::{Form, Policy, Quadratic, Sym6, RANK_TOLERANCE};
pub use screw::{twist_at, Screw, Twist};
pub use task::{Gains, PoseError, Reference, Selection, Task, TaskKind};
pub use trajectory::{Trajectory, Waypoint, MAX_WAYPOINTS};
pub use wide::{Map, Mat12, Vec12, Wide, WIDE};
