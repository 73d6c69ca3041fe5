//! The schemas of what a run shows: Foxglove's own where one exists (the
//! SDK's `foxglove::schemas`), dpik's own derived from their types for the
//! rest; the channels of a run; the conversions of dpik's poses into them.

use dpik_core::Pose;
use dpik_runtime::EventKind;
use foxglove::schemas::log::Level as LogLevel;
use foxglove::schemas::{
    FrameTransforms, JointStates, Log, PosesInFrame, Quaternion, SceneUpdate, Timestamp, Vector3,
};
use foxglove::{Channel, Context};
use nalgebra::UnitQuaternion;
use std::sync::Arc;

pub use derived::{RobotDescription, TaskState, TaskStates, Tick};

/// dpik's own messages, their schemas derived from the types (in a module
/// of their own: the derive names `Result` as the prelude's).
mod derived {
    use foxglove::schemas::Timestamp;

    /// One task's state in a tick (`/tasks`).
    #[derive(Clone, Debug, foxglove::Encode)]
    pub struct TaskState {
        /// The task's link.
        pub link: String,
        /// Its priority level (ALGORITHM.md §10): 1 the highest.
        pub level: u32,
        /// Position error (m), for a task with a target.
        pub position_error: Option<f64>,
        /// Orientation error (rad), for a task with a target.
        pub orientation_error: Option<f64>,
    }

    /// Every task's state in a tick (`/tasks`).
    #[derive(Clone, Debug, foxglove::Encode)]
    pub struct TaskStates {
        /// The tick's time.
        pub timestamp: Timestamp,
        /// In the order of the tasks.
        pub tasks: Vec<TaskState>,
    }

    /// One tick's figures (`/tick`).
    #[derive(Clone, Debug, foxglove::Encode)]
    pub struct Tick {
        /// The tick's time.
        pub timestamp: Timestamp,
        /// Tick number (1 for the first).
        pub tick: u64,
        /// The root's γ: the tick's optimal cost (over every level).
        pub gamma: f64,
        /// Each priority level's optimal cost, level 1 first (ALGORITHM.md
        /// §10: the lowest's with the damping).
        pub level_costs: Vec<f64>,
        /// The tick's latency (µs), where measured.
        pub latency_us: Option<f64>,
        /// Joints at which a strict level was near-singular.
        pub near_singular: u32,
        /// Joints held at a bound of their q̇ (a position or speed limit,
        /// ALGORITHM.md §12).
        pub at_bound: u32,
        /// Where the run watches its collision geometry: the pairs (of
        /// links, of a link and an obstacle) nearer than its margin.
        pub pairs_near: Option<u32>,
        /// Where it watches: the distance of the nearest of them (m,
        /// negative in penetration; none when no pair is near).
        pub min_distance: Option<f64>,
    }

    /// The robot's URDF (`/robot_description`).
    #[derive(Clone, Debug, foxglove::Encode)]
    pub struct RobotDescription {
        /// The URDF text.
        pub data: String,
    }
}

/// The channels of a run.
pub(crate) struct Channels {
    pub tf: Channel<FrameTransforms>,
    pub joints: Channel<JointStates>,
    pub targets: Channel<PosesInFrame>,
    pub tasks: Channel<TaskStates>,
    pub tick: Channel<Tick>,
    pub events: Channel<Log>,
    pub scene: Channel<SceneUpdate>,
    pub description: Channel<RobotDescription>,
}

impl Channels {
    pub fn new(ctx: &Arc<Context>) -> Channels {
        let b = |topic: &str| ctx.channel_builder(topic);
        Channels {
            tf: b("/tf").build(),
            joints: b("/joint_states").build(),
            targets: b("/targets").build(),
            tasks: b("/tasks").build(),
            tick: b("/tick").build(),
            events: b("/events").build(),
            scene: b("/scene").build(),
            description: b("/robot_description").build(),
        }
    }
}

pub(crate) fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

pub(crate) fn vector(v: &nalgebra::Vector3<f64>) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

pub(crate) fn quaternion(p: &Pose) -> Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(&p.rotation);
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

pub(crate) fn pose(p: &Pose) -> foxglove::schemas::Pose {
    foxglove::schemas::Pose {
        position: Some(vector(&p.translation.vector)),
        orientation: Some(quaternion(p)),
    }
}

/// How loud an event of `kind` is in `/events`.
pub(crate) fn level(kind: EventKind) -> LogLevel {
    match kind {
        EventKind::Fault => LogLevel::Error,
        EventKind::Note | EventKind::Joined => LogLevel::Info,
        _ => LogLevel::Warning,
    }
}
