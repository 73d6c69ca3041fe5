//! # dpik — distributed, dynamic-programming kinematic inversion for modular robots
//!
//! Every joint of a chain or tree has its own processing unit (PCU) that talks
//! only to its neighbours, with constant-size messages; each control tick is
//! still the exact optimum of the centralized weighted damped least squares
//! `min Σ_t ‖θ̄_t − H_t X(p_t) V_b(t)‖²_{W_t} + Σ_i μ_i q̇_i²`.
//!
//! Conventions: world frame = the root link's frame; twists are
//! **angular-first** `[ω; v]` (rad/s, m/s); spatial twists are referred to the
//! world origin; poses are [`Pose`] (rotation matrix + translation, m).
//!
//! ```
//! use dpik::prelude::*;
//!
//! let robot = Structure::default_robot();
//! let tasks = [
//!     TaskSpec::new("left_hand", Task::of(TaskKind::Pose)),
//!     TaskSpec::new("right_hand", Task::of(TaskKind::Position)),
//! ];
//! let mut exec = Sequential::new(&robot, &tasks, &Damping::Uniform(1e-3))?;
//! exec.set_velocity_target(0, &[0.0, 0.0, 0.1, 0.05, 0.0, 0.0])?; // [ω; v]
//! exec.set_velocity_target(1, &[0.0, -0.05, 0.0])?;
//! let report = exec.tick(0.0)?; // one velocity tick, no integration
//! assert!(report.gamma.is_finite());
//! let qdot = exec.velocities();
//! assert_eq!(qdot.len(), robot.dof());
//! # Ok::<(), dpik::Error>(())
//! ```

pub use dpik_core as core;
pub use dpik_model as model;
pub use dpik_runtime as runtime;
pub use dpik_telemetry as telemetry;
pub use dpik_transport as transport;

pub use dpik_core::{
    pose_error, Cost, Coupled, Down, Factor, FaultKind, Form, Gains, Inequality, Injection,
    JointKind, JointModel, JointPcu, Kind, Limits, PathEnd, Pcu, PcuId, Policy, Pose, PoseError,
    Quadratic, Reference, Root, Screw, Selection, Status, Task, TaskKind, Trajectory, Twist, Up,
    Waypoint, Wide, YNode, MAX_LEVELS, MAX_LINK_ROWS, MAX_MAGNITUDE, MAX_ROWS, RANK_TOLERANCE,
    SINGULAR_BELOW,
};
pub use dpik_model::{
    modules, oracle, read_text, Damping, Error as ModelError, Network, PcuKind, PcuNode, Structure,
    TaskSpec, DEFAULT_ROBOT_URDF,
};
pub use dpik_runtime::{
    motion, ControlLoop, Drive, Error, EventKind, Goal, Interrupt, ModuleEvent, Options, Parts,
    Passes, Placement, Reached, Result, RowCount, Runtime, Sequential, Stats, TickReport, Traffic,
    TransportKind,
};
pub use dpik_telemetry::{Recorded, Recorder, Telemetry};
pub use nalgebra;

/// The handful of names a user of dpik touches.
pub mod prelude {
    pub use crate::{
        ControlLoop, Damping, Drive, Gains, Goal, Options, Placement, Pose, PoseError, Reference,
        Runtime, Selection, Sequential, Structure, Task, TaskKind, TaskSpec, Trajectory,
        TransportKind, Twist, Waypoint,
    };
}
