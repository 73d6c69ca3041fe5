//! One control session (ALGORITHM.md §6): the tasks reach their targets,
//! then track their trajectories, on whatever drives the robot — the
//! sequential executor, the actor runtime, a robot of modules, any of them
//! recorded. The `dpik` program and the Python bindings both drive it; they
//! only turn their arguments into [`Aim`]s and its results into their own.
//!
//! Whatever ends a phase early, the robot is left still and the run says
//! why: a fault (or any failure) stops every joint and is noted as an
//! [`EventKind::Fault`] event before the error returns; an interruption
//! (the caller's callback said stop) stops every joint and is noted as
//! [`EventKind::Interrupted`]; targets that were not reached are noted as
//! [`EventKind::Unreachable`] or [`EventKind::Note`].

use crate::error::{Error, Result};
use crate::motion::{self, ControlLoop, Drive, EventKind, Goal, Reached, TickState, Tracked};
use dpik_core::{Gains, Pose, Reference, Trajectory, Twist};
use dpik_model::{Error as ModelError, Structure, TaskSpec};

/// What one task is asked to do in a phase of a session.
#[derive(Clone, Debug, PartialEq)]
pub enum Aim {
    /// Zero velocity: the task asks for no motion of its tool (it may
    /// still drift where other tasks move the joints it shares).
    Still,
    /// Hold its tool where it is at the phase's start: a pose reference
    /// at the tool's pose now.
    Hold,
    /// Reach this pose of its tool (world frame; a relative task's in its
    /// other link's frame), with the session's gains.
    Pose(Pose),
    /// Track this trajectory of its tool, sampled by the task's PCU on its
    /// own clock, with the session's gains.
    Track(Box<Trajectory>),
}

/// How a session ended, for a caller that reports one word (the program's
/// exit code); an `Err` of a phase is a fault or a failure of the transport.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Every target reached, every trajectory run.
    Done,
    /// A target was not reached (out of reach, or out of ticks), or a task
    /// was lost with its module.
    NotReached,
    /// The caller stopped it: the robot stands still, the log is complete.
    Interrupted,
}

/// A control session on `drive`, for the robot `robot` (the one `drive`
/// was built for) and its tasks, in their order.
pub struct Session<'a, D: Drive> {
    drive: &'a mut D,
    robot: &'a Structure,
    tasks: &'a [TaskSpec],
    control: ControlLoop,
    gains: Gains,
    outcome: Outcome,
}

impl<'a, D: Drive> Session<'a, D> {
    /// A session of `drive` with the closed loop `control` (its period and
    /// its feedback's gain and speed bounds, checked here).
    pub fn new(
        drive: &'a mut D,
        robot: &'a Structure,
        tasks: &'a [TaskSpec],
        control: ControlLoop,
    ) -> Result<Session<'a, D>> {
        if !(control.period.is_finite() && control.period > 0.0) {
            return Err(Error::Value {
                what: "tick period (s), finite and > 0",
                value: control.period,
            });
        }
        let gains = control
            .gains()
            .map_err(|source| Error::Control { source })?;
        Ok(Session {
            drive,
            robot,
            tasks,
            control,
            gains,
            outcome: Outcome::Done,
        })
    }

    /// The outcome of the phases run so far.
    pub fn outcome(&self) -> Outcome {
        self.outcome
    }

    /// The robot now: the one the driver drives (a robot of modules
    /// changes as they join and leave), else the one it was built for.
    pub fn robot(&self) -> &Structure {
        self.drive.structure().unwrap_or(self.robot)
    }

    /// Whether a link of task `index` is gone from the robot (its module
    /// left).
    pub fn is_lost(&self, index: usize) -> bool {
        let robot = self.robot();
        self.tasks
            .get(index)
            .is_some_and(|t| t.links().any(|l| robot.link(l).is_err()))
    }

    /// The tasks lost with their modules, by index.
    pub fn lost(&self) -> Vec<usize> {
        (0..self.tasks.len()).filter(|&i| self.is_lost(i)).collect()
    }

    /// The pose task `index` acts on now: its tool's, in the world or, for a
    /// relative task, in its other link's frame; `None` if the task is
    /// lost.
    pub fn tool_pose(&self, index: usize) -> Result<Option<Pose>> {
        let count = self.tasks.len();
        let spec = self
            .tasks
            .get(index)
            .ok_or(ModelError::NoSuchTask { index, count })?;
        if self.is_lost(index) {
            return Ok(None);
        }
        Ok(Some(pose_of(self.robot(), spec, &self.drive.positions())?))
    }

    /// Reach (ALGORITHM.md §6): every task takes its aim (`aims`, one per
    /// task; a rigid hold keeps its own, a lost task takes none), then
    /// closed-loop ticks run until every task is within `goal`, the robot
    /// stalls short of it, `goal.max_ticks` ran, or `on_tick` returns
    /// false (interrupted: the robot stops).
    pub fn reach(
        &mut self,
        aims: &[Aim],
        goal: &Goal,
        mut on_tick: impl FnMut(&TickState<'_>) -> bool,
    ) -> Result<Reached> {
        let dt = self.control.period;
        let run = (self.set_aims(aims))
            .and_then(|()| motion::reach(&mut *self.drive, dt, goal, |s, _| on_tick(s)));
        let reached = self.stopped_on_failure(run)?;
        if reached.interrupted {
            self.interrupted()?;
        } else if !reached.converged {
            let kind = if reached.unreachable {
                EventKind::Unreachable
            } else {
                EventKind::Note
            };
            self.drive.event(kind, "the targets were not reached")?;
            self.outcome = Outcome::NotReached;
        }
        self.note_lost();
        Ok(reached)
    }

    /// Track: every task takes its aim (as in [`Session::reach`]), then
    /// `ticks` closed-loop ticks run, each task's error measured from
    /// `settle` s on, or until `on_tick` returns false (interrupted: the
    /// robot stops).
    pub fn track(
        &mut self,
        aims: &[Aim],
        ticks: u64,
        settle: f64,
        mut on_tick: impl FnMut(&TickState<'_>) -> bool,
    ) -> Result<Tracked> {
        let dt = self.control.period;
        let run = (self.set_aims(aims))
            .and_then(|()| motion::track(&mut *self.drive, dt, ticks, settle, |s, _| on_tick(s)));
        let tracked = self.stopped_on_failure(run)?;
        if tracked.interrupted {
            self.interrupted()?;
        }
        self.note_lost();
        Ok(tracked)
    }

    /// What a phase returns, after stopping the robot and noting the
    /// failure if it failed.
    fn stopped_on_failure<T>(&mut self, done: Result<T>) -> Result<T> {
        if let Err(e) = &done {
            // The robot stops and the log says why, whatever else fails.
            let _ = self.drive.stop();
            let _ = self.drive.event(EventKind::Fault, &e.to_string());
        }
        done
    }

    /// Gives every task its aim, in task order.
    fn set_aims(&mut self, aims: &[Aim]) -> Result<()> {
        if aims.len() != self.tasks.len() {
            return Err(ModelError::Dimension {
                what: "aims (one per task)",
                expected: self.tasks.len(),
                got: aims.len(),
            }
            .into());
        }
        for (i, aim) in aims.iter().enumerate() {
            // A rigid hold keeps its own reference; a lost task takes none.
            if self.tasks[i].hold || self.is_lost(i) {
                continue;
            }
            let gains = self.gains;
            let reference = match aim {
                Aim::Still => Reference::Velocity(Twist::zeros()),
                Aim::Hold => match self.tool_pose(i)? {
                    Some(target) => Reference::Pose {
                        target,
                        feedforward: Twist::zeros(),
                        gains,
                    },
                    None => continue,
                },
                Aim::Pose(target) => Reference::Pose {
                    target: *target,
                    feedforward: Twist::zeros(),
                    gains,
                },
                Aim::Track(trajectory) => Reference::Track {
                    trajectory: **trajectory,
                    gains,
                },
            };
            self.drive.set_reference(i, reference)?;
        }
        Ok(())
    }

    /// The caller stopped the phase: every joint stops, and the run says so.
    fn interrupted(&mut self) -> Result<()> {
        self.outcome = Outcome::Interrupted;
        self.drive.stop()?;
        self.drive.event(
            EventKind::Interrupted,
            "interrupted: every joint commanded zero velocity",
        )
    }

    /// A task lost with its module did not get where it was asked to.
    fn note_lost(&mut self) {
        if self.outcome == Outcome::Done && !self.lost().is_empty() {
            self.outcome = Outcome::NotReached;
        }
    }
}

/// The pose `spec` acts on at `q`: its tool's, in the world or, for a
/// relative task, in its other link's frame.
pub fn pose_of(robot: &Structure, spec: &TaskSpec, q: &[f64]) -> Result<Pose> {
    let tool = robot.link_pose(q, &spec.link)? * spec.task.tool();
    Ok(match &spec.relative_to {
        Some(b) => robot.link_pose(q, b)?.inverse() * tool,
        None => tool,
    })
}
