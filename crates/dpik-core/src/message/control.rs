//! The control plane: commands from the operator's handle to one PCU, and the
//! PCU's reports back. Typed enums in memory; each has one fixed-size
//! `#[repr(C)]` wire form ([`Frame`]), encoded and decoded here and nowhere
//! else, for transports that carry bytes (shared memory, a network).

pub use super::status::DecodeError;
use super::status::Status;
use crate::error::{Error, Input, TrajectoryFault};
use crate::kinematics::Pose;
use crate::levels::MAX_LEVELS;
use crate::task::{Gains, PoseError, Reference};
use crate::trajectory::{Trajectory, Waypoint, MAX_WAYPOINTS};
use nalgebra::{Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// Faults a test can inject into one PCU's actor (the runtime's
/// fault-injection hooks).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
#[non_exhaustive]
pub enum Injection {
    /// The actor panics at its next message.
    Panic = 1,
    /// The actor stops answering (a dead link).
    Silence = 2,
    /// The actor's next up message carries NaN.
    NonFinite = 3,
}

/// What the handle asks of one PCU.
// A reference is fixed-size (trajectories hold their waypoints inline).
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Command {
    /// The joint's new position (rad or m; an encoder reading).
    SetPosition(f64),
    /// Task `slot` of the PCU takes a velocity target: the first `rows`
    /// entries of `theta` (rad/s and m/s, angular-first, world axes).
    SetVelocity {
        /// The task's slot in its PCU.
        slot: u32,
        /// `θ̄`, zero-padded to six entries.
        theta: Vector6<f64>,
        /// How many entries were given (the task checks it against its rows).
        rows: u32,
    },
    /// Task `slot` of the PCU takes `reference` (a pose to reach, a
    /// trajectory to track, or a velocity).
    SetReference {
        /// The task's slot in its PCU.
        slot: u32,
        /// The reference, as the PCU's task checks it.
        reference: Reference,
    },
    /// Locks (`true`) or frees the joint.
    SetLocked(bool),
    /// The root: the most sweeps a tick of bounds may run (ALGORITHM.md
    /// §12; at least 1).
    SetMaxSweeps(u32),
    /// Tick `tick` begins, of period `dt` (s): the tips start the up pass,
    /// the root keeps the period for its down pass.
    Begin {
        /// The tick number.
        tick: u64,
        /// Its period (s; 0 for a velocity-only tick).
        dt: f64,
    },
    /// The root starts a pose-only down pass, numbered `tick`: every PCU
    /// counts its ticks on from there (a runtime that takes a robot over
    /// from another announces the tick it goes on from this way).
    PosePass {
        /// The number of the last tick (0 before the first).
        tick: u64,
    },
    /// Every joint commands zero velocity.
    Halt,
    /// The actor returns.
    Shutdown,
    /// A test hook: the actor misbehaves as told.
    Inject(Injection),
}

/// Task slots per PCU whose errors a [`Report::Tick`] carries one by one.
pub const REPORTED_TASKS: usize = 4;

/// What one PCU finished in a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickDone {
    /// The tick.
    pub tick: u64,
    /// A fault the PCU raised or passed on ([`Status::OK`] if none).
    pub status: Status,
    /// The joint's position after the tick (rad or m; 0 for other PCUs).
    pub q: f64,
    /// The joint's velocity of the tick.
    pub qdot: f64,
    /// The root's `γ_k` of each priority level, level 1 first (ALGORITHM.md
    /// §10; 0 for other PCUs and beyond the network's levels).
    pub gammas: [f64; MAX_LEVELS],
    /// Per task slot of the PCU (the first [`REPORTED_TASKS`]; the last
    /// holds the largest of the rest): its pose error after the tick, `None`
    /// for a velocity reference.
    pub errors: [Option<PoseError>; REPORTED_TASKS],
    /// Messages the PCU sent this tick: up, down (those of a relative
    /// task's coupled paths counted by the way they went).
    pub sent: [u32; 2],
    /// Of them, coupled messages (ALGORITHM.md §9): up, down.
    pub coupled: [u32; 2],
    /// The joint ended the tick held at a bound of its `q̇` (ALGORITHM.md
    /// §12).
    pub at_bound: bool,
    /// The root: the sweeps of the tick's bounds (§12).
    pub sweeps: u32,
    /// The root: the sweeps ran out before the optimum (the joints moved
    /// at the last feasible point).
    pub exhausted: bool,
    /// The strict priority levels near-singular at the joint in this tick
    /// ([`crate::JointPcu::near_singular`]).
    pub near_singular: u8,
}

impl TickDone {
    /// A report of tick `tick` with nothing in it yet.
    pub fn new(tick: u64, status: Status) -> TickDone {
        TickDone {
            tick,
            status,
            q: 0.0,
            qdot: 0.0,
            gammas: [0.0; MAX_LEVELS],
            errors: [None; REPORTED_TASKS],
            sent: [0, 0],
            coupled: [0, 0],
            at_bound: false,
            sweeps: 0,
            exhausted: false,
            near_singular: 0,
        }
    }
}

/// What one PCU tells the handle.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Report {
    /// A command was applied; a joint's position and velocity after it.
    Ack {
        /// Position (rad or m).
        q: f64,
        /// Velocity (rad/s or m/s).
        qdot: f64,
    },
    /// A command was refused, and why (the handle adds the names).
    Refused(Error),
    /// The PCU finished its part of a tick (a fault in `status` if it
    /// raised or passed one on).
    Tick(TickDone),
    /// The PCU forwarded the pose-only pass of tick `tick`.
    Pose {
        /// The tick.
        tick: u64,
    },
    /// The PCU raised a fault outside a tick's messages (a timeout, a panic).
    Fault {
        /// The tick.
        tick: u64,
        /// The fault.
        status: Status,
    },
}

impl Report {
    /// The fault this report carries, if any.
    pub fn status(&self) -> Status {
        match self {
            Report::Tick(t) => t.status,
            Report::Fault { status, .. } => *status,
            _ => Status::OK,
        }
    }

    /// The tick of a tick, pose or fault report.
    pub fn tick(&self) -> Option<u64> {
        match self {
            Report::Tick(t) => Some(t.tick),
            Report::Pose { tick } | Report::Fault { tick, .. } => Some(*tick),
            _ => None,
        }
    }
}

/// A report with the index of the PCU that sent it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FromPcu {
    /// The sender's index in the network.
    pub pcu: u32,
    /// What it says.
    pub report: Report,
}

/// One fixed-size wire message: a tag naming the variant, one 32-bit and
/// one 64-bit header word, and `N` numbers. Integers up to 2⁵³ travel as
/// `f64` exactly.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Frame<const N: usize> {
    /// Which variant.
    pub tag: u32,
    /// A small integer of the variant (a slot, a PCU index).
    pub word: u32,
    /// A tick number, where the variant has one.
    pub tick: u64,
    /// The variant's numbers, in the order its encoder writes them.
    pub values: [f64; N],
}

/// Numbers in a command's frame: enough for a trajectory of
/// [`MAX_WAYPOINTS`] waypoints of 11 numbers each, its gains and its count.
pub const COMMAND_VALUES: usize = 6 + 11 * MAX_WAYPOINTS;
/// Numbers in a report's frame.
pub const REPORT_VALUES: usize = 20 + MAX_LEVELS;

/// A command on the wire.
pub type CommandFrame = Frame<COMMAND_VALUES>;
/// A report on the wire (with the sender's index in `word`).
pub type ReportFrame = Frame<REPORT_VALUES>;

const _: () = assert!(core::mem::size_of::<CommandFrame>() == 16 + 8 * COMMAND_VALUES);
const _: () = assert!(core::mem::size_of::<ReportFrame>() == 16 + 8 * REPORT_VALUES);

/// Writes numbers into a frame in order.
struct Writer<'a> {
    values: &'a mut [f64],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, x: f64) {
        self.values[self.at] = x;
        self.at += 1;
    }

    fn put_all(&mut self, xs: &[f64]) {
        self.values[self.at..self.at + xs.len()].copy_from_slice(xs);
        self.at += xs.len();
    }

    fn gains(&mut self, g: &Gains) {
        self.put_all(&[g.orientation, g.position, g.max_angular, g.max_linear]);
    }

    fn quaternion(&mut self, q: &UnitQuaternion<f64>) {
        // [x y z w], as nalgebra stores it.
        self.put_all(q.as_ref().coords.as_slice());
    }

    fn pose_error(&mut self, e: &Option<PoseError>) {
        let e = e.unwrap_or(PoseError {
            orientation: f64::NAN,
            position: f64::NAN,
        });
        self.put_all(&[e.orientation, e.position]);
    }

    fn error(&mut self, e: &Error) {
        let (code, a, b) = match *e {
            Error::SelectionRows { rows } => (1, rows as f64, 0.0),
            Error::NonFinite { what } => (2, what as u32 as f64, 0.0),
            Error::NegativeWeight { row, value } => (3, row as f64, value),
            Error::NegativeDamping { value } => (4, 0.0, value),
            Error::NegativeGain { value } => (5, 0.0, value),
            Error::ZeroAxis => (6, 0.0, 0.0),
            Error::TargetRows { expected, got } => (7, expected as f64, got as f64),
            Error::WeightRows { expected, got } => (8, expected as f64, got as f64),
            Error::Trajectory { what, value } => (9, what as u32 as f64, value),
            Error::NoSuchTask { index, count } => (10, index as f64, count as f64),
            Error::WrongPcu => (11, 0.0, 0.0),
            Error::TooLarge { what, value } => (12, what as u32 as f64, value),
            Error::NotRelative => (13, 0.0, 0.0),
            Error::Priority { level, max } => (14, level as f64, max as f64),
            Error::NoSweeps => (15, 0.0, 0.0),
            Error::TooManyRows { count, max } => (16, count as f64, max as f64),
            Error::NoRows => (17, 0.0, 0.0),
        };
        self.put_all(&[code as f64, a, b]);
    }
}

/// Reads numbers from a frame in the order they were written.
struct Reader<'a> {
    values: &'a [f64],
    at: usize,
    tag: u32,
}

impl Reader<'_> {
    fn take(&mut self) -> f64 {
        let x = self.values[self.at];
        self.at += 1;
        x
    }

    fn take_n<const K: usize>(&mut self) -> [f64; K] {
        let mut out = [0.0; K];
        out.copy_from_slice(&self.values[self.at..self.at + K]);
        self.at += K;
        out
    }

    fn bad(&self, what: &'static str) -> DecodeError {
        DecodeError {
            tag: self.tag,
            what,
        }
    }

    /// A count or index sent as a number.
    fn count(&mut self, what: &'static str) -> Result<usize, DecodeError> {
        let x = self.take();
        if x >= 0.0 && x <= u32::MAX as f64 && libm::trunc(x) == x {
            Ok(x as usize)
        } else {
            Err(self.bad(what))
        }
    }

    fn vector3(&mut self) -> Vector3<f64> {
        Vector3::from(self.take_n::<3>())
    }

    fn gains(&mut self) -> Gains {
        let [orientation, position, max_angular, max_linear] = self.take_n::<4>();
        Gains {
            orientation,
            position,
            max_angular,
            max_linear,
        }
    }

    /// As sent, bit for bit: the PCU's task checks its norm.
    fn quaternion(&mut self) -> UnitQuaternion<f64> {
        let [x, y, z, w] = self.take_n::<4>();
        UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z))
    }

    fn pose_error(&mut self) -> Option<PoseError> {
        let [orientation, position] = self.take_n::<2>();
        (!orientation.is_nan()).then_some(PoseError {
            orientation,
            position,
        })
    }

    fn error(&mut self) -> Result<Error, DecodeError> {
        let code = self.count("error code")?;
        let a = self.take();
        let b = self.take();
        let int = |x: f64| x as usize;
        Ok(match code {
            1 => Error::SelectionRows { rows: int(a) },
            2 => Error::NonFinite {
                what: Input::from_code(a as u32).ok_or(self.bad("input code"))?,
            },
            3 => Error::NegativeWeight {
                row: int(a),
                value: b,
            },
            4 => Error::NegativeDamping { value: b },
            5 => Error::NegativeGain { value: b },
            6 => Error::ZeroAxis,
            7 => Error::TargetRows {
                expected: int(a),
                got: int(b),
            },
            8 => Error::WeightRows {
                expected: int(a),
                got: int(b),
            },
            9 => Error::Trajectory {
                what: TrajectoryFault::from_code(a as u32)
                    .ok_or(self.bad("trajectory fault code"))?,
                value: b,
            },
            10 => Error::NoSuchTask {
                index: int(a),
                count: int(b),
            },
            11 => Error::WrongPcu,
            13 => Error::NotRelative,
            14 => Error::Priority {
                level: a as u32,
                max: b as u32,
            },
            15 => Error::NoSweeps,
            16 => Error::TooManyRows {
                count: int(a),
                max: int(b),
            },
            17 => Error::NoRows,
            12 => Error::TooLarge {
                what: Input::from_code(a as u32).ok_or(self.bad("input code"))?,
                value: b,
            },
            _ => return Err(self.bad("error code")),
        })
    }
}

mod tag {
    pub const SET_POSITION: u32 = 1;
    pub const SET_VELOCITY: u32 = 2;
    pub const SET_POSE: u32 = 3;
    pub const SET_CIRCLE: u32 = 4;
    pub const SET_WAYPOINTS: u32 = 5;
    pub const SET_LOCKED: u32 = 6;
    pub const BEGIN: u32 = 7;
    pub const POSE_PASS: u32 = 8;
    pub const HALT: u32 = 9;
    pub const SHUTDOWN: u32 = 10;
    pub const INJECT: u32 = 11;
    pub const SET_MAX_SWEEPS: u32 = 12;

    pub const ACK: u32 = 1;
    pub const REFUSED: u32 = 2;
    pub const TICK: u32 = 3;
    pub const POSE: u32 = 4;
    pub const FAULT: u32 = 5;
}

impl Command {
    /// Task `slot` takes the velocity target `theta` (its rows; rad/s and
    /// m/s, angular-first, world axes), as given: the task checks its length.
    pub fn velocity(slot: u32, theta: &[f64]) -> Command {
        Command::SetVelocity {
            slot,
            theta: crate::task::padded(theta),
            rows: u32::try_from(theta.len()).unwrap_or(u32::MAX),
        }
    }

    /// The command's wire form.
    pub fn encode(&self) -> CommandFrame {
        let mut f = Frame {
            tag: 0,
            word: 0,
            tick: 0,
            values: [0.0; COMMAND_VALUES],
        };
        let mut w = Writer {
            values: &mut f.values,
            at: 0,
        };
        f.tag = match self {
            Command::SetPosition(q) => {
                w.put(*q);
                tag::SET_POSITION
            }
            Command::SetVelocity { slot, theta, rows } => {
                f.word = *slot;
                w.put(f64::from(*rows));
                w.put_all(theta.as_slice());
                tag::SET_VELOCITY
            }
            Command::SetReference { slot, reference } => {
                f.word = *slot;
                match reference {
                    Reference::Velocity(v) => {
                        w.put(6.0);
                        w.put_all(v.as_slice());
                        tag::SET_VELOCITY
                    }
                    Reference::Pose {
                        target,
                        feedforward,
                        gains,
                    } => {
                        w.put_all(target.rotation.matrix().as_slice());
                        w.put_all(target.translation.vector.as_slice());
                        w.put_all(feedforward.as_slice());
                        w.gains(gains);
                        tag::SET_POSE
                    }
                    Reference::Track { trajectory, gains } => {
                        w.gains(gains);
                        match trajectory {
                            Trajectory::Circle {
                                center,
                                axis,
                                start,
                                radius,
                                frequency,
                                orientation,
                            } => {
                                w.put_all(center.as_slice());
                                w.put_all(axis.as_slice());
                                w.put_all(start.as_slice());
                                w.put_all(&[*radius, *frequency]);
                                w.quaternion(orientation);
                                tag::SET_CIRCLE
                            }
                            Trajectory::Waypoints { points, len } => {
                                w.put(*len as f64);
                                for p in &points[..*len] {
                                    w.put(p.time);
                                    w.put_all(p.position.as_slice());
                                    w.quaternion(&p.orientation);
                                    w.put_all(p.velocity.as_slice());
                                }
                                tag::SET_WAYPOINTS
                            }
                        }
                    }
                }
            }
            Command::SetLocked(locked) => {
                w.put(if *locked { 1.0 } else { 0.0 });
                tag::SET_LOCKED
            }
            Command::SetMaxSweeps(n) => {
                f.word = *n;
                tag::SET_MAX_SWEEPS
            }
            Command::Begin { tick, dt } => {
                f.tick = *tick;
                w.put(*dt);
                tag::BEGIN
            }
            Command::PosePass { tick } => {
                f.tick = *tick;
                tag::POSE_PASS
            }
            Command::Halt => tag::HALT,
            Command::Shutdown => tag::SHUTDOWN,
            Command::Inject(i) => {
                f.word = *i as u32;
                tag::INJECT
            }
        };
        f
    }

    /// The command of a wire form. A velocity of six given entries decodes as
    /// [`Command::SetVelocity`]; nothing is checked here that the PCU's task
    /// checks when it takes the command.
    pub fn decode(f: &CommandFrame) -> Result<Command, DecodeError> {
        let mut r = Reader {
            values: &f.values,
            at: 0,
            tag: f.tag,
        };
        let slot = f.word;
        Ok(match f.tag {
            tag::SET_POSITION => Command::SetPosition(r.take()),
            tag::SET_VELOCITY => {
                let rows = r.count("velocity rows")? as u32;
                Command::SetVelocity {
                    slot,
                    rows,
                    theta: Vector6::from(r.take_n::<6>()),
                }
            }
            tag::SET_POSE => {
                let rotation = Matrix3::from_column_slice(&r.take_n::<9>());
                let translation = r.vector3();
                let feedforward = Vector6::from(r.take_n::<6>());
                let gains = r.gains();
                Command::SetReference {
                    slot,
                    reference: Reference::Pose {
                        target: Pose::from_parts(
                            Translation3::from(translation),
                            Rotation3::from_matrix_unchecked(rotation),
                        ),
                        feedforward,
                        gains,
                    },
                }
            }
            tag::SET_CIRCLE => {
                let gains = r.gains();
                let trajectory = Trajectory::Circle {
                    center: r.vector3(),
                    axis: r.vector3(),
                    start: r.vector3(),
                    radius: r.take(),
                    frequency: r.take(),
                    orientation: r.quaternion(),
                };
                Command::SetReference {
                    slot,
                    reference: Reference::Track { trajectory, gains },
                }
            }
            tag::SET_WAYPOINTS => {
                let gains = r.gains();
                let len = r.count("waypoint count")?;
                if !(1..=MAX_WAYPOINTS).contains(&len) {
                    return Err(r.bad("waypoint count"));
                }
                let mut points = [Waypoint::new(0.0, &Pose::identity()); MAX_WAYPOINTS];
                for p in &mut points[..len] {
                    p.time = r.take();
                    p.position = r.vector3();
                    p.orientation = r.quaternion();
                    p.velocity = r.vector3();
                }
                // Unused slots repeat the first point, as Trajectory::waypoints builds them.
                let first = points[0];
                points[len..].fill(first);
                Command::SetReference {
                    slot,
                    reference: Reference::Track {
                        trajectory: Trajectory::Waypoints { points, len },
                        gains,
                    },
                }
            }
            tag::SET_LOCKED => Command::SetLocked(r.take() != 0.0),
            tag::SET_MAX_SWEEPS => Command::SetMaxSweeps(f.word),
            tag::BEGIN => Command::Begin {
                tick: f.tick,
                dt: r.take(),
            },
            tag::POSE_PASS => Command::PosePass { tick: f.tick },
            tag::HALT => Command::Halt,
            tag::SHUTDOWN => Command::Shutdown,
            tag::INJECT => Command::Inject(match f.word {
                1 => Injection::Panic,
                2 => Injection::Silence,
                3 => Injection::NonFinite,
                _ => return Err(r.bad("injection")),
            }),
            _ => return Err(r.bad("unknown command")),
        })
    }
}

impl FromPcu {
    /// The report's wire form.
    pub fn encode(&self) -> ReportFrame {
        let mut f = Frame {
            tag: 0,
            word: self.pcu,
            tick: 0,
            values: [0.0; REPORT_VALUES],
        };
        let mut w = Writer {
            values: &mut f.values,
            at: 0,
        };
        let status = |w: &mut Writer, s: &Status| {
            for x in [s.flags, s.fault, s.pcu, s.reserved] {
                w.put(f64::from(x));
            }
        };
        f.tag = match &self.report {
            Report::Ack { q, qdot } => {
                w.put_all(&[*q, *qdot]);
                tag::ACK
            }
            Report::Refused(e) => {
                w.error(e);
                tag::REFUSED
            }
            Report::Tick(t) => {
                f.tick = t.tick;
                status(&mut w, &t.status);
                w.put_all(&[t.q, t.qdot]);
                w.put_all(&t.gammas);
                for e in &t.errors {
                    w.pose_error(e);
                }
                w.put_all(&[
                    f64::from(t.sent[0]),
                    f64::from(t.sent[1]),
                    f64::from(t.coupled[0]),
                    f64::from(t.coupled[1]),
                    // Exactly: below 2^53.
                    f64::from(t.sweeps) * 4.0
                        + f64::from(u8::from(t.exhausted)) * 2.0
                        + f64::from(u8::from(t.at_bound)),
                    f64::from(t.near_singular),
                ]);
                tag::TICK
            }
            Report::Pose { tick } => {
                f.tick = *tick;
                tag::POSE
            }
            Report::Fault { tick, status: s } => {
                f.tick = *tick;
                status(&mut w, s);
                tag::FAULT
            }
        };
        f
    }

    /// The report of a wire form.
    pub fn decode(f: &ReportFrame) -> Result<FromPcu, DecodeError> {
        let mut r = Reader {
            values: &f.values,
            at: 0,
            tag: f.tag,
        };
        let status = |r: &mut Reader| -> Result<Status, DecodeError> {
            let mut w = [0u32; 4];
            for x in &mut w {
                *x = r.count("status")? as u32;
            }
            Ok(Status {
                flags: w[0],
                fault: w[1],
                pcu: w[2],
                reserved: w[3],
            })
        };
        let report = match f.tag {
            tag::ACK => {
                let [q, qdot] = r.take_n::<2>();
                Report::Ack { q, qdot }
            }
            tag::REFUSED => Report::Refused(r.error()?),
            tag::TICK => {
                let mut t = TickDone::new(f.tick, status(&mut r)?);
                [t.q, t.qdot] = r.take_n::<2>();
                t.gammas = r.take_n::<MAX_LEVELS>();
                for e in &mut t.errors {
                    *e = r.pose_error();
                }
                t.sent = [r.count("sent")? as u32, r.count("sent")? as u32];
                t.coupled = [r.count("coupled")? as u32, r.count("coupled")? as u32];
                let bounds = r.count("sweeps")?;
                t.at_bound = bounds & 1 != 0;
                t.exhausted = bounds & 2 != 0;
                t.sweeps = u32::try_from(bounds >> 2).map_err(|_| r.bad("sweeps"))?;
                let levels = r.count("near-singular levels")?;
                t.near_singular = u8::try_from(levels)
                    .ok()
                    .filter(|&l| u32::from(l) < 1 << MAX_LEVELS)
                    .ok_or_else(|| r.bad("near-singular levels"))?;
                Report::Tick(t)
            }
            tag::POSE => Report::Pose { tick: f.tick },
            tag::FAULT => Report::Fault {
                tick: f.tick,
                status: status(&mut r)?,
            },
            _ => return Err(r.bad("unknown report")),
        };
        Ok(FromPcu {
            pcu: f.word,
            report,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{FaultKind, PcuId};

    fn round_trip(c: Command) {
        assert_eq!(Command::decode(&c.encode()), Ok(c), "{c:?}");
    }

    fn gains() -> Gains {
        Gains::new(2.0, 3.0)
            .unwrap()
            .with_max_speeds(0.5, 0.25)
            .unwrap()
    }

    #[test]
    fn every_command_round_trips() {
        let pose = Pose::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            Rotation3::from_euler_angles(0.3, -0.1, 1.2),
        );
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let circle = Trajectory::circle(
            Vector3::new(0.1, 0.2, 0.3),
            Vector3::z(),
            Vector3::x(),
            0.05,
            0.5,
            q,
        )
        .unwrap();
        let points: [Waypoint; MAX_WAYPOINTS] = core::array::from_fn(|i| {
            Waypoint::at(i as f64 * 0.5, Vector3::new(i as f64, 0.5, -0.25), q)
        });
        let mut commands = alloc::vec![
            Command::SetPosition(-0.7),
            Command::SetVelocity {
                slot: 2,
                theta: Vector6::new(1.0, 2.0, 3.0, 0.0, 0.0, 0.0),
                rows: 3,
            },
            Command::SetReference {
                slot: 1,
                reference: Reference::Pose {
                    target: pose,
                    feedforward: Vector6::new(0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
                    gains: gains(),
                },
            },
            Command::SetReference {
                slot: 0,
                reference: Reference::Track {
                    trajectory: circle,
                    gains: gains(),
                },
            },
            Command::SetLocked(true),
            Command::SetLocked(false),
            Command::SetMaxSweeps(7),
            Command::Begin {
                tick: u64::MAX - 3,
                dt: 1e-3,
            },
            Command::PosePass { tick: 0 },
            Command::PosePass { tick: u64::MAX - 7 },
            Command::Halt,
            Command::Shutdown,
            Command::Inject(Injection::Panic),
            Command::Inject(Injection::Silence),
            Command::Inject(Injection::NonFinite),
        ];
        for n in [1, 2, MAX_WAYPOINTS] {
            commands.push(Command::SetReference {
                slot: 3,
                reference: Reference::Track {
                    trajectory: Trajectory::waypoints(&points[..n]).unwrap(),
                    gains: gains(),
                },
            });
        }
        for c in commands {
            round_trip(c);
        }
        // A velocity reference travels as a six-row velocity target.
        let v = Vector6::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0);
        let c = Command::SetReference {
            slot: 4,
            reference: Reference::Velocity(v),
        };
        assert_eq!(
            Command::decode(&c.encode()),
            Ok(Command::SetVelocity {
                slot: 4,
                theta: v,
                rows: 6
            })
        );
    }

    #[test]
    fn every_report_round_trips() {
        let fault = Status::fault(FaultKind::Timeout, PcuId(7));
        let mut tick = TickDone::new(42, fault);
        tick.q = 0.5;
        tick.qdot = -0.25;
        tick.gammas = [1e-12, 2.0, 0.0, 0.5];
        tick.near_singular = 0b101;
        tick.errors[1] = Some(PoseError {
            orientation: 0.1,
            position: 0.0,
        });
        tick.errors[3] = Some(PoseError {
            orientation: 0.0,
            position: 2.5,
        });
        tick.sent = [1, 3];
        tick.coupled = [1, 2];
        tick.at_bound = true;
        tick.sweeps = 3;
        let mut reports = alloc::vec![
            Report::Ack { q: 1.0, qdot: -2.0 },
            Report::Tick(tick),
            Report::Tick(TickDone::new(1, Status::OK)),
            Report::Pose { tick: 9 },
            Report::Fault {
                tick: 3,
                status: fault,
            },
        ];
        let errors = [
            Error::SelectionRows { rows: 7 },
            Error::NegativeWeight {
                row: 2,
                value: -1.5,
            },
            Error::NegativeDamping { value: -1.0 },
            Error::NegativeGain { value: -2.0 },
            Error::ZeroAxis,
            Error::TargetRows {
                expected: 3,
                got: 6,
            },
            Error::WeightRows {
                expected: 6,
                got: 2,
            },
            Error::NoSuchTask { index: 4, count: 1 },
            Error::WrongPcu,
            Error::NotRelative,
            Error::Priority { level: 9, max: 4 },
            Error::NoSweeps,
            Error::TooManyRows { count: 9, max: 8 },
            Error::NoRows,
        ];
        reports.extend(errors.iter().map(|e| Report::Refused(*e)));
        for what in Input::ALL {
            reports.push(Report::Refused(Error::NonFinite { what }));
            reports.push(Report::Refused(Error::TooLarge { what, value: -2e15 }));
        }
        for what in TrajectoryFault::ALL {
            reports.push(Report::Refused(Error::Trajectory { what, value: 0.5 }));
        }
        for (pcu, report) in reports.into_iter().enumerate() {
            let m = FromPcu {
                pcu: pcu as u32,
                report,
            };
            assert_eq!(FromPcu::decode(&m.encode()), Ok(m), "{m:?}");
        }
    }

    #[test]
    fn a_velocity_command_keeps_the_length_given() {
        let c = Command::velocity(2, &[1.0, 2.0, 3.0]);
        let want = Vector6::new(1.0, 2.0, 3.0, 0.0, 0.0, 0.0);
        assert_eq!(
            c,
            Command::SetVelocity {
                slot: 2,
                theta: want,
                rows: 3
            }
        );
        let Command::SetVelocity { rows, .. } = Command::velocity(0, &[0.0; 7]) else {
            panic!("a velocity command")
        };
        assert_eq!(rows, 7, "the task, not the command, refuses 7 rows");
    }

    #[test]
    fn malformed_frames_are_refused() {
        let mut f = Command::Halt.encode();
        f.tag = 999;
        assert!(Command::decode(&f).is_err());
        let mut f = Command::Inject(Injection::Panic).encode();
        f.word = 77;
        assert!(Command::decode(&f).is_err());
        let mut f = Command::SetVelocity {
            slot: 0,
            theta: Vector6::zeros(),
            rows: 1,
        }
        .encode();
        f.values[0] = 1.5;
        assert!(Command::decode(&f).is_err());
        let mut f = FromPcu {
            pcu: 0,
            report: Report::Refused(Error::ZeroAxis),
        }
        .encode();
        f.values[0] = 99.0;
        assert!(FromPcu::decode(&f).is_err());
    }
}
