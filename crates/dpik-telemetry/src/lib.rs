//! What a control run shows: an MCAP log and a live view (the Foxglove
//! WebSocket protocol), both through the Foxglove SDK, with the same
//! channels. Foxglove's own schemas where one exists, schemas derived from
//! dpik's types for the rest; protobuf encoding.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | every link's pose in the root link's frame |
//! | `/joint_states` | `foxglove.JointStates` | per joint: name, position, velocity |
//! | `/targets` | `foxglove.PosesInFrame` | the target pose of every task that has one (root frame) |
//! | `/tasks` | `taskstates.TaskStates` | per task: link, position and orientation error |
//! | `/tick` | `tick.Tick` | tick number, root γ, latency, joints held at a bound |
//! | `/events` | `foxglove.Log` | held, faults, interruptions, modules that join or leave (only when they happen) |
//! | `/scene` | `foxglove.SceneUpdate` | the robot's links as shapes attached to the `/tf` frames; per relative task, every tick, the object its two links hold (`held/<i>`: a box from `b`'s origin to `a`'s tool, attached to `b`'s frame) |
//! | `/robot_description` | `robotdescription.RobotDescription` | the URDF text (`data`) |
//!
//! The per-tick channels (`/tf` to `/tick`) carry one message per tick,
//! whose log time and `timestamp` field are the tick's time: the run's
//! start plus the ticks' periods. `/scene` and `/robot_description` are
//! sent at the start and every [`SCENE_EVERY`] ticks, for a viewer that
//! connects later, and again when the structure changes (modules join or
//! leave: the scene's update first deletes every entity before it). The MCAP file is flushed every [`FLUSH_EVERY`] ticks;
//! [`Telemetry::finish`] writes its summary, and dropping it does too, so
//! the log is complete after a normal end, a fault or Ctrl-C. A live viewer
//! never holds the tick up: each has a bounded queue whose oldest messages
//! are dropped when it falls behind. A [`Recorder`] sends a driver's every
//! tick, whichever executor it is.
#![warn(missing_docs)]

mod error;
mod recorder;
mod scene;
mod schemas;
mod telemetry;

pub use error::{Error, Result};
pub use recorder::ClearanceRun;
pub use recorder::{Recorded, Recorder};
pub use schemas::{RobotDescription, TaskState, TaskStates, Tick};
pub use telemetry::{
    ClearanceLog, TaskLog, Telemetry, TickLog, DEFAULT_LIVE, FLUSH_EVERY, SCENE_EVERY,
};
