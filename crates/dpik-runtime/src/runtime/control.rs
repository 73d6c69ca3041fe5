//! The control plane between the [`Runtime`](super::Runtime) handle and the
//! PCU actors: fixed-size commands in, reports out. Plain `#[repr(C)]` data,
//! carried by the same transport as the PCUs' own messages.

use dpik_core::{Gains, Pose, Reference, Status, Twist};
use nalgebra::{Matrix3, Rotation3, Translation3, Vector3, Vector6};

/// What a command asks of a PCU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandKind {
    /// `values[0]` is the joint's new position (an encoder reading).
    SetPosition = 1,
    /// Task `slot` of the PCU gets a velocity reference, `values[0..6]`.
    SetVelocity = 2,
    /// Task `slot` gets a pose reference: rotation (9, column-major),
    /// translation (3), feed-forward (6), gains (orientation, position).
    SetPose = 3,
    /// `values[0]` ≠ 0 locks the joint, 0 frees it.
    SetLocked = 4,
    /// Tick `tick` begins, period `values[0]` (s): the tips start the up pass,
    /// the root keeps the period for its down pass.
    Begin = 5,
    /// The root starts a pose-only down pass.
    PosePass = 6,
    /// Every joint commands zero velocity.
    Halt = 7,
    /// The actor returns.
    Shutdown = 8,
}

/// One command, 232 bytes whatever it carries.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Command {
    /// A [`CommandKind`].
    pub kind: u32,
    /// Task slot in the PCU, where it applies.
    pub slot: u32,
    /// Tick number, where it applies.
    pub tick: u64,
    /// The arguments.
    pub values: [f64; 26],
}

impl Command {
    /// A command with no arguments.
    pub fn new(kind: CommandKind) -> Command {
        Command {
            kind: kind as u32,
            slot: 0,
            tick: 0,
            values: [0.0; 26],
        }
    }

    /// A command with one argument.
    pub fn with(kind: CommandKind, value: f64) -> Command {
        let mut c = Command::new(kind);
        c.values[0] = value;
        c
    }

    /// Task `slot` takes `reference`.
    pub fn reference(slot: usize, reference: &Reference) -> Command {
        let mut c = match reference {
            Reference::Velocity(v) => {
                let mut c = Command::new(CommandKind::SetVelocity);
                c.values[..6].copy_from_slice(v.as_slice());
                c
            }
            Reference::Pose {
                target,
                feedforward,
                gains,
            } => {
                let mut c = Command::new(CommandKind::SetPose);
                c.values[..9].copy_from_slice(target.rotation.matrix().as_slice());
                c.values[9..12].copy_from_slice(target.translation.vector.as_slice());
                c.values[12..18].copy_from_slice(feedforward.as_slice());
                c.values[18] = gains.orientation;
                c.values[19] = gains.position;
                c
            }
        };
        c.slot = slot as u32;
        c
    }

    /// The reference a `SetVelocity` or `SetPose` command carries.
    pub fn to_reference(&self) -> Option<Reference> {
        let v = &self.values;
        if self.kind == CommandKind::SetVelocity as u32 {
            return Some(Reference::Velocity(Vector6::from_column_slice(&v[..6])));
        }
        if self.kind != CommandKind::SetPose as u32 {
            return None;
        }
        let target = Pose::from_parts(
            Translation3::from(Vector3::from_column_slice(&v[9..12])),
            Rotation3::from_matrix_unchecked(Matrix3::from_column_slice(&v[..9])),
        );
        let feedforward = Twist::from_column_slice(&v[12..18]);
        Some(Reference::Pose {
            target,
            feedforward,
            gains: Gains {
                orientation: v[18],
                position: v[19],
            },
        })
    }

    /// True for commands of `kind`.
    pub fn is(&self, kind: CommandKind) -> bool {
        self.kind == kind as u32
    }
}

/// What a report says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum ReportKind {
    /// A command was applied (`tick` = 0).
    Ack = 1,
    /// The PCU finished its part of tick `tick`.
    Tick = 2,
    /// The PCU forwarded the pose-only pass.
    Pose = 3,
    /// The PCU raised or received a fault (`status`).
    Fault = 4,
    /// A command was refused (non-finite numbers, no such task).
    Refused = 5,
}

/// One report from a PCU to the handle, 96 bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Report {
    /// The PCU.
    pub pcu: u32,
    /// A [`ReportKind`].
    pub kind: u32,
    /// The tick.
    pub tick: u64,
    /// Fault, if any.
    pub status: Status,
    /// The joint's position after the tick (rad or m).
    pub q: f64,
    /// The joint's velocity of the tick.
    pub qdot: f64,
    /// The root's γ.
    pub gamma: f64,
    /// Largest orientation error (rad) over the PCU's pose tasks.
    pub orientation_error: f64,
    /// Largest position error (m) over the PCU's pose tasks.
    pub position_error: f64,
    /// Messages the PCU sent this tick: up, down.
    pub sent: [u32; 2],
}

impl Report {
    /// An empty report of `kind` from `pcu`.
    pub fn new(pcu: u32, kind: ReportKind, tick: u64) -> Report {
        Report {
            pcu,
            kind: kind as u32,
            tick,
            status: Status::OK,
            q: 0.0,
            qdot: 0.0,
            gamma: 0.0,
            orientation_error: 0.0,
            position_error: 0.0,
            sent: [0, 0],
        }
    }

    /// True for reports of `kind`.
    pub fn is(&self, kind: ReportKind) -> bool {
        self.kind == kind as u32
    }
}
