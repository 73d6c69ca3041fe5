//! The control plane between the [`Runtime`](super::Runtime) handle and the
//! PCU actors: fixed-size commands in, reports out. Plain `#[repr(C)]` data,
//! carried by the same transport as the PCUs' own messages.

use dpik_core::{Gains, Pose, Reference, Status, Trajectory, Twist, Waypoint, MAX_WAYPOINTS};
use nalgebra::{Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// What a command asks of a PCU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandKind {
    /// `values[0]` is the joint's new position (an encoder reading).
    SetPosition = 1,
    /// Task `slot` of the PCU gets a velocity reference, `values[0..6]`.
    SetVelocity = 2,
    /// Task `slot` gets a pose reference: rotation (9, column-major),
    /// translation (3), feed-forward (6), gains (orientation, position),
    /// speed bounds (angular, linear).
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
    /// Task `slot` gets a trajectory to track: `values[0]` 0 for a circle,
    /// 1 for waypoints; `values[1..3]` the gains (orientation, position). A
    /// circle: centre (3), axis (3), start direction (3), radius, frequency,
    /// orientation quaternion (4, `[x y z w]`). Waypoints: `values[3]` their
    /// count. Both: `values[18..20]` the speed bounds (angular, linear); they follow in `AddWaypoints` commands, and the task takes the
    /// trajectory when the last has come.
    SetTrack = 9,
    /// Waypoints `values[0]` onward for the pending `SetTrack` of task
    /// `slot`: `values[1]` of them (up to 3), each time, position (3),
    /// quaternion (4, `[x y z w]`).
    AddWaypoints = 10,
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

    /// The commands that give task `slot` its `reference` (one, or more
    /// for a trajectory of waypoints).
    pub fn reference(slot: usize, reference: &Reference) -> Vec<Command> {
        let mut out = match reference {
            Reference::Velocity(v) => {
                let mut c = Command::new(CommandKind::SetVelocity);
                c.values[..6].copy_from_slice(v.as_slice());
                vec![c]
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
                c.values[20] = gains.max_angular;
                c.values[21] = gains.max_linear;
                vec![c]
            }
            Reference::Track { trajectory, gains } => {
                let mut c = Command::new(CommandKind::SetTrack);
                c.values[1] = gains.orientation;
                c.values[2] = gains.position;
                c.values[18] = gains.max_angular;
                c.values[19] = gains.max_linear;
                match trajectory {
                    Trajectory::Circle {
                        center,
                        axis,
                        start,
                        radius,
                        frequency,
                        orientation,
                    } => {
                        c.values[3..6].copy_from_slice(center.as_slice());
                        c.values[6..9].copy_from_slice(axis.as_slice());
                        c.values[9..12].copy_from_slice(start.as_slice());
                        c.values[12] = *radius;
                        c.values[13] = *frequency;
                        c.values[14..18].copy_from_slice(orientation.as_ref().coords.as_slice());
                        vec![c]
                    }
                    Trajectory::Waypoints { .. } => {
                        let points = trajectory.points();
                        c.values[0] = 1.0;
                        c.values[3] = points.len() as f64;
                        let mut out = vec![c];
                        for (k, chunk) in points.chunks(3).enumerate() {
                            let mut a = Command::new(CommandKind::AddWaypoints);
                            a.values[0] = (3 * k) as f64;
                            a.values[1] = chunk.len() as f64;
                            for (i, w) in chunk.iter().enumerate() {
                                let v = &mut a.values[2 + 8 * i..10 + 8 * i];
                                v[0] = w.time;
                                v[1..4].copy_from_slice(w.position.as_slice());
                                v[4..8].copy_from_slice(w.orientation.as_ref().coords.as_slice());
                            }
                            out.push(a);
                        }
                        out
                    }
                }
            }
        };
        for c in &mut out {
            c.slot = slot as u32;
        }
        out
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

/// One report from a PCU to the handle, 144 bytes.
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
    /// Per task slot of the PCU (the first [`REPORTED_TASKS`]; the last
    /// holds the largest of the rest): (orientation error in rad, position
    /// error in m) after the tick, NaN for a velocity reference.
    pub errors: [[f64; 2]; REPORTED_TASKS],
    /// Messages the PCU sent this tick: up, down.
    pub sent: [u32; 2],
    /// 1 if the joint clamped its q̇ to its limits in this tick.
    pub clamped: u32,
    /// Padding.
    pub _pad: u32,
}

/// Task slots per PCU whose errors a report carries one by one.
pub const REPORTED_TASKS: usize = 4;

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
            errors: [[f64::NAN; 2]; REPORTED_TASKS],
            sent: [0, 0],
            clamped: 0,
            _pad: 0,
        }
    }

    /// True for reports of `kind`.
    pub fn is(&self, kind: ReportKind) -> bool {
        self.kind == kind as u32
    }
}

/// What a PCU's actor collects of the reference commands for one task.
#[derive(Default)]
pub struct Assembler {
    pending: Option<Pending>,
}

struct Pending {
    slot: u32,
    gains: Gains,
    points: [Waypoint; MAX_WAYPOINTS],
    len: usize,
    got: usize,
}

/// A unit quaternion `[x y z w]` as sent (bit for bit), if it is one.
fn quaternion(v: &[f64]) -> Option<UnitQuaternion<f64>> {
    let q = Quaternion::new(v[3], v[0], v[1], v[2]);
    ((q.norm() - 1.0).abs() < 1e-9).then(|| UnitQuaternion::new_unchecked(q))
}

impl Assembler {
    /// Feeds one command: `Some(Ok((slot, reference)))` once a reference is
    /// complete, `Some(Err(()))` for a malformed one, `None` while waypoints
    /// are still to come or for a command that is no reference.
    pub fn feed(&mut self, c: &Command) -> Option<Result<(usize, Reference), ()>> {
        let v = &c.values;
        let slot = c.slot as usize;
        if c.is(CommandKind::SetVelocity) {
            return Some(Ok((
                slot,
                Reference::Velocity(Vector6::from_column_slice(&v[..6])),
            )));
        }
        if c.is(CommandKind::SetPose) {
            let target = Pose::from_parts(
                Translation3::from(Vector3::from_column_slice(&v[9..12])),
                Rotation3::from_matrix_unchecked(Matrix3::from_column_slice(&v[..9])),
            );
            let feedforward = Twist::from_column_slice(&v[12..18]);
            let gains = Gains {
                orientation: v[18],
                position: v[19],
                max_angular: v[20],
                max_linear: v[21],
            };
            return Some(Ok((
                slot,
                Reference::Pose {
                    target,
                    feedforward,
                    gains,
                },
            )));
        }
        let gains = Gains {
            orientation: v[1],
            position: v[2],
            max_angular: v[18],
            max_linear: v[19],
        };
        if c.is(CommandKind::SetTrack) && v[0] == 0.0 {
            let Some(orientation) = quaternion(&v[14..18]) else {
                return Some(Err(()));
            };
            // As sent, bit for bit; the task checks it when it takes it.
            let trajectory = Trajectory::Circle {
                center: Vector3::from_column_slice(&v[3..6]),
                axis: Vector3::from_column_slice(&v[6..9]),
                start: Vector3::from_column_slice(&v[9..12]),
                radius: v[12],
                frequency: v[13],
                orientation,
            };
            return Some(Ok((slot, Reference::Track { trajectory, gains })));
        }
        if c.is(CommandKind::SetTrack) {
            let len = v[3] as usize;
            if !(1..=MAX_WAYPOINTS).contains(&len) {
                return Some(Err(()));
            }
            self.pending = Some(Pending {
                slot: c.slot,
                gains,
                points: [Waypoint::new(0.0, &Pose::identity()); MAX_WAYPOINTS],
                len,
                got: 0,
            });
            return None;
        }
        if !c.is(CommandKind::AddWaypoints) {
            return None;
        }
        let Some(p) = self.pending.as_mut().filter(|p| p.slot == c.slot) else {
            return Some(Err(()));
        };
        let (first, count) = (v[0] as usize, v[1] as usize);
        if first != p.got || count > 3 || first + count > p.len {
            self.pending = None;
            return Some(Err(()));
        }
        for i in 0..count {
            let w = &v[2 + 8 * i..10 + 8 * i];
            let Some(orientation) = quaternion(&w[4..8]) else {
                self.pending = None;
                return Some(Err(()));
            };
            p.points[first + i] = Waypoint::at(w[0], Vector3::new(w[1], w[2], w[3]), orientation);
        }
        p.got += count;
        if p.got < p.len {
            return None;
        }
        let p = self.pending.take()?;
        Some(
            Trajectory::waypoints(&p.points[..p.len])
                .map(|trajectory| {
                    (
                        p.slot as usize,
                        Reference::Track {
                            trajectory,
                            gains: p.gains,
                        },
                    )
                })
                .map_err(|_| ()),
        )
    }
}
