//! Operational-space control around the tick (ALGORITHM.md §6), the same for
//! whatever runs the ticks: reach target poses, track trajectories, with
//! convergence, tracking error and limit held reported per task.
//!
//! The references themselves (a pose, a trajectory) live in the PCUs that own
//! the tasks; this loop only starts ticks of period `dt` and reads what the
//! PCUs report after each.

use crate::error::{Error, Result};
use dpik_core::{Gains, PoseError, Reference};
use dpik_model::Structure;

/// What runs closed-loop ticks: the [`Sequential`](crate::Sequential)
/// executor or the actor [`Runtime`](crate::Runtime).
pub trait Drive {
    /// One tick of period `dt` (s).
    fn tick(&mut self, dt: f64) -> Result<()>;
    /// Per task, its pose error after the last tick; `None` for a velocity
    /// reference.
    fn task_errors(&self, out: &mut Vec<Option<PoseError>>) -> Result<()>;
    /// Joint positions after the last tick (rad or m).
    fn positions(&self) -> Vec<f64>;
    /// Joint velocities of the last tick (rad/s or m/s).
    fn velocities(&self) -> Vec<f64>;
    /// The root's γ of the last tick.
    fn gamma(&self) -> f64;
    /// The root's `γ_k` of the last tick, one per priority level, level 1
    /// first (ALGORITHM.md §10).
    fn gammas(&self) -> Vec<f64> {
        vec![self.gamma()]
    }
    /// Where the last tick found a strict priority level near-singular:
    /// (joint index in `q`, level).
    fn near_singular(&self) -> Vec<(usize, u32)> {
        Vec::new()
    }
    /// Joints (indices in `q`) held at a bound of their q̇ (a position or
    /// speed limit, ALGORITHM.md §12) at the end of the last tick.
    fn at_bounds(&self) -> Vec<usize>;
    /// The sweeps of the last tick's bounds (ALGORITHM.md §12; 0 where none
    /// ran), and whether they ran out before the optimum (the joints then
    /// moved at the last feasible point).
    fn sweeps(&self) -> (u32, bool);
    /// Gives task `index` its reference (a velocity, a pose, a trajectory).
    fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()>;
    /// Gives task `index` the desired velocity `θ̄` (its rows; angular
    /// first, world axes) for the next tick.
    fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()>;
    /// Every joint commands zero velocity.
    fn stop(&mut self) -> Result<()>;
    /// Latency of the last tick (µs), where the driver measures it.
    fn latency_us(&self) -> Option<f64> {
        None
    }
    /// Changes of the robot since the last call: modules that joined, left
    /// or were left out, each at a tick boundary. A driver of a fixed robot
    /// has none.
    fn changes(&mut self) -> Vec<ModuleEvent> {
        Vec::new()
    }
    /// The robot now, for a driver whose robot changes while it runs
    /// (`None`: the robot it was built for).
    fn structure(&self) -> Option<&Structure> {
        None
    }
    /// Notes an event of the run (a fault, an interruption, a target out of
    /// reach) where the driver records the run; nothing otherwise.
    fn event(&mut self, kind: EventKind, message: &str) -> Result<()> {
        let _ = (kind, message);
        Ok(())
    }

    /// [`reach`] with tolerances `tol_position` (m), `tol_orientation`
    /// (rad) and at most `max_ticks` ticks of period `dt` (s); `progress` is
    /// called after every tick with the tick number and the largest errors
    /// over the tasks.
    fn reach(
        &mut self,
        dt: f64,
        max_ticks: u64,
        tol_position: f64,
        tol_orientation: f64,
        mut progress: impl FnMut(u64, PoseError),
    ) -> Result<Reached>
    where
        Self: Sized,
    {
        let goal = Goal::new(tol_position, tol_orientation, max_ticks);
        reach(self, dt, &goal, |s, _| {
            progress(s.tick, worst(s.errors));
            true
        })
    }

    /// [`track`]: `ticks` ticks of period `dt` along the trajectories the
    /// tasks hold, errors measured from `settle` s on.
    fn track(&mut self, dt: f64, ticks: u64, settle: f64) -> Result<Tracked>
    where
        Self: Sized,
    {
        track(self, dt, ticks, settle, |_, _| true)
    }
}

/// The largest orientation and position errors over the tasks that have one.
pub(crate) fn worst(errors: &[Option<PoseError>]) -> PoseError {
    errors
        .iter()
        .flatten()
        .fold(PoseError::default(), |a, e| a.max(*e))
}

/// When a reach has converged, or given up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Goal {
    /// Position tolerance (m).
    pub tol_position: f64,
    /// Orientation tolerance (rad).
    pub tol_orientation: f64,
    /// Most ticks.
    pub max_ticks: u64,
    /// A target is declared unreachable when for this many ticks the tasks'
    /// distance to their tolerances has not come below its best by more
    /// than `STALL_RATIO` of it: the robot came to its best pose (the
    /// least-squares best within the joints' limits) and gains no more.
    pub stall_ticks: u64,
}

impl Goal {
    /// Relative progress below which a window of ticks counts as a stall.
    pub const STALL_RATIO: f64 = 1e-3;
    /// Position tolerance unless told (m): 10 µm, below the repeatability
    /// of the arms dpik drives, so that a reached target is reached for the
    /// robot too.
    pub const DEFAULT_TOL_POSITION: f64 = 1e-5;
    /// Orientation tolerance unless told (rad): 1e-4, the angle that moves
    /// a point 10 cm from the tool by 10 µm.
    pub const DEFAULT_TOL_ORIENTATION: f64 = 1e-4;
    /// Most ticks unless told: 20 s at 1 kHz. At the default speed bound
    /// (0.5 m/s) a tool crosses a 2 m workspace in 4 s; the rest is margin
    /// for the exponential approach (50/s) and joint limits.
    pub const DEFAULT_MAX_TICKS: u64 = 20_000;

    /// How far the tasks are from the tolerances, in tolerances:
    /// `Σ max(0, e_p/tol_p − 1) + max(0, e_r/tol_r − 1)`; 0 when all are met.
    fn excess(&self, errors: &[Option<PoseError>]) -> f64 {
        let over = |e: f64, tol: f64| {
            if e <= tol {
                0.0
            } else if tol > 0.0 {
                e / tol - 1.0
            } else {
                e
            }
        };
        errors
            .iter()
            .flatten()
            .map(|e| {
                over(e.position, self.tol_position) + over(e.orientation, self.tol_orientation)
            })
            .sum()
    }

    /// Tolerances (m, rad) and the most ticks; stalls judged over 1000 ticks.
    pub fn new(tol_position: f64, tol_orientation: f64, max_ticks: u64) -> Goal {
        Goal {
            tol_position,
            tol_orientation,
            max_ticks,
            stall_ticks: 1000,
        }
    }
}

impl Default for Goal {
    fn default() -> Goal {
        Goal::new(
            Goal::DEFAULT_TOL_POSITION,
            Goal::DEFAULT_TOL_ORIENTATION,
            Goal::DEFAULT_MAX_TICKS,
        )
    }
}

/// The closed loop around the tick (ALGORITHM.md §6): its period and the
/// feedback's gain and speed bounds. The CLI and the Python bindings start
/// from [`ControlLoop::DEFAULT`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlLoop {
    /// Tick period (s).
    pub period: f64,
    /// Gain `K` on orientation and position errors (1/s).
    pub gain: f64,
    /// Bound of the feedback's linear speed (m/s).
    pub max_speed: f64,
    /// Bound of the feedback's angular speed (rad/s).
    pub max_rate: f64,
}

impl ControlLoop {
    /// 1 kHz; gain 50/s (an error's time constant of 20 ms, 20 ticks: fast,
    /// and far from the discrete loop's stability bound of 2/period); the
    /// feedback bounded to 0.5 m/s and 1 rad/s, speeds that arms of the
    /// robot datasets allow near everywhere, so that a far target is
    /// approached at a steady speed rather than with a jump.
    pub const DEFAULT: ControlLoop = ControlLoop {
        period: 1e-3,
        gain: 50.0,
        max_speed: 0.5,
        max_rate: 1.0,
    };

    /// The gains `K` of this loop, checked.
    pub fn gains(&self) -> std::result::Result<Gains, dpik_core::Error> {
        Gains::uniform(self.gain)?.with_max_speeds(self.max_rate, self.max_speed)
    }
}

impl Default for ControlLoop {
    fn default() -> ControlLoop {
        ControlLoop::DEFAULT
    }
}

/// One task at the end of a reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskOutcome {
    /// Position error left (m; 0 for a velocity task).
    pub position_error: f64,
    /// Orientation error left (rad).
    pub orientation_error: f64,
    /// Within both tolerances at the end.
    pub reached: bool,
    /// The tick at which it last came within tolerance (None if it did not).
    pub ticks: Option<u64>,
}

/// How a reach ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Reached {
    /// Ticks run.
    pub ticks: u64,
    /// Largest position error left over the tasks (m).
    pub position_error: f64,
    /// Largest orientation error left (rad).
    pub orientation_error: f64,
    /// Every task within tolerance.
    pub converged: bool,
    /// Not converged, and the errors stopped improving: the targets are
    /// out of reach (of the workspace, or of the joint limits); the robot
    /// is at its least-squares best pose, at rest unless `speed` says
    /// otherwise.
    pub unreachable: bool,
    /// The largest joint speed of the last tick (rad/s or m/s): near 0
    /// where the robot rests. Near a singularity with little damping the
    /// exact tick may move joints back and forth at their speed limits
    /// while the errors stay put.
    pub speed: f64,
    /// Per task, in the order given.
    pub tasks: Vec<TaskOutcome>,
    /// Joint-ticks that ended with a joint held at a bound of its q̇.
    pub held: u64,
    /// The sweeps of the ticks' bounds (ALGORITHM.md §12).
    pub sweeps: SweepCount,
    /// The run was stopped by the caller (its callback returned false).
    pub interrupted: bool,
}

/// The sweeps a run's ticks took for their bounds (ALGORITHM.md §12).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SweepCount {
    /// Over every tick.
    pub total: u64,
    /// The most in one tick.
    pub max: u32,
    /// Ticks that ran out of sweeps and moved at their last feasible point.
    pub exhausted: u64,
}

impl SweepCount {
    /// Counts the last tick of `drive`.
    fn add(&mut self, drive: &(impl Drive + ?Sized)) {
        let (sweeps, exhausted) = drive.sweeps();
        self.total += u64::from(sweeps);
        self.max = self.max.max(sweeps);
        self.exhausted += u64::from(exhausted);
    }

    /// Sweeps per tick over `ticks` ticks (0 for none).
    pub fn mean(&self, ticks: u64) -> f64 {
        match ticks {
            0 => 0.0,
            n => self.total as f64 / n as f64,
        }
    }
}

/// One task's tracking error over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackError {
    /// Largest position error after the settling time (m).
    pub max_position: f64,
    /// Root mean square position error after the settling time (m).
    pub rms_position: f64,
    /// Largest orientation error after the settling time (rad).
    pub max_orientation: f64,
}

/// How a tracking run went.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracked {
    /// Ticks run.
    pub ticks: u64,
    /// Per task (zeros for a velocity task).
    pub tasks: Vec<TrackError>,
    /// Joint-ticks that ended with a joint held at a bound of its q̇.
    pub held: u64,
    /// The sweeps of the ticks' bounds (ALGORITHM.md §12).
    pub sweeps: SweepCount,
    /// The run was stopped by the caller.
    pub interrupted: bool,
}

/// What the loop tells its caller after every tick.
#[derive(Clone, Debug)]
pub struct TickState<'a> {
    /// Ticks run so far (1 after the first).
    pub tick: u64,
    /// Time since the run began (s): `tick · dt`.
    pub time: f64,
    /// Per task, its pose error after the tick.
    pub errors: &'a [Option<PoseError>],
    /// Joints held at a bound at the end of this tick.
    pub at_bounds: &'a [usize],
    /// Changes of the robot at this tick's boundary (see [`Drive::changes`]).
    pub changes: &'a [ModuleEvent],
}

/// Closed-loop ticks of period `dt` (s) until every task is within `goal`'s
/// tolerances, the robot stalls short of them (unreachable), `goal.max_ticks`
/// ran, or `on_tick` returns false (interrupted). The pose references must
/// already be in the PCUs.
pub fn reach(
    drive: &mut impl Drive,
    dt: f64,
    goal: &Goal,
    mut on_tick: impl FnMut(&TickState<'_>, &dyn Drive) -> bool,
) -> Result<Reached> {
    let mut errors = Vec::new();
    drive.task_errors(&mut errors)?;
    let within = |e: &Option<PoseError>| {
        e.is_none_or(|e| e.position <= goal.tol_position && e.orientation <= goal.tol_orientation)
    };
    let mut since: Vec<Option<u64>> = errors.iter().map(|e| within(e).then_some(0)).collect();
    let (mut ticks, mut held, mut interrupted) = (0u64, 0u64, false);
    let mut sweeps = SweepCount::default();
    // The best distance to the tolerances so far, and the tick it last
    // improved by more than STALL_RATIO.
    let (mut best, mut improved) = (f64::INFINITY, 0u64);
    let mut unreachable = false;
    // Before any tick the runtime knows no errors: tick at least once.
    let mut first = true;
    while ticks < goal.max_ticks && (first || !errors.iter().all(within)) {
        first = false;
        drive.tick(dt)?;
        ticks += 1;
        drive.task_errors(&mut errors)?;
        let at_bounds = drive.at_bounds();
        held += at_bounds.len() as u64;
        sweeps.add(drive);
        for (s, e) in since.iter_mut().zip(&errors) {
            *s = if within(e) { s.or(Some(ticks)) } else { None };
        }
        let state = TickState {
            tick: ticks,
            time: ticks as f64 * dt,
            errors: &errors,
            at_bounds: &at_bounds,
            changes: &drive.changes(),
        };
        if !on_tick(&state, drive) {
            interrupted = true;
            break;
        }
        let now = goal.excess(&errors);
        if now < best * (1.0 - Goal::STALL_RATIO) {
            (best, improved) = (now, ticks);
        }
        if now > 0.0 && ticks - improved >= goal.stall_ticks {
            unreachable = true;
            break;
        }
    }
    let left = worst(&errors);
    let tasks: Vec<TaskOutcome> = errors
        .iter()
        .zip(&since)
        .map(|(e, s)| {
            let left = e.unwrap_or_default();
            TaskOutcome {
                position_error: left.position,
                orientation_error: left.orientation,
                reached: within(e),
                ticks: *s,
            }
        })
        .collect();
    let converged = tasks.iter().all(|t| t.reached);
    Ok(Reached {
        ticks,
        position_error: left.position,
        orientation_error: left.orientation,
        converged,
        unreachable: unreachable && !converged,
        speed: drive
            .velocities()
            .iter()
            .fold(0.0, |m: f64, v| m.max(v.abs())),
        tasks,
        held,
        sweeps,
        interrupted,
    })
}

/// `ticks` closed-loop ticks of period `dt` (s) along the trajectories the
/// PCUs hold, measuring each task's error from `settle` s on.
pub fn track(
    drive: &mut impl Drive,
    dt: f64,
    ticks: u64,
    settle: f64,
    mut on_tick: impl FnMut(&TickState<'_>, &dyn Drive) -> bool,
) -> Result<Tracked> {
    if !settle.is_finite() || settle < 0.0 {
        return Err(Error::Value {
            what: "settle time (s), finite and >= 0",
            value: settle,
        });
    }
    let mut errors = Vec::new();
    drive.task_errors(&mut errors)?;
    let mut stats = vec![TrackError::default(); errors.len()];
    let mut squares = vec![0.0; errors.len()];
    let (mut counted, mut held, mut done, mut interrupted) = (0u64, 0u64, 0u64, false);
    let mut sweeps = SweepCount::default();
    while done < ticks {
        drive.tick(dt)?;
        done += 1;
        drive.task_errors(&mut errors)?;
        let at_bounds = drive.at_bounds();
        held += at_bounds.len() as u64;
        sweeps.add(drive);
        let time = done as f64 * dt;
        if time > settle {
            counted += 1;
            for ((s, sq), e) in stats.iter_mut().zip(&mut squares).zip(&errors) {
                if let Some(e) = e {
                    s.max_position = s.max_position.max(e.position);
                    s.max_orientation = s.max_orientation.max(e.orientation);
                    *sq += e.position * e.position;
                }
            }
        }
        let state = TickState {
            tick: done,
            time,
            errors: &errors,
            at_bounds: &at_bounds,
            changes: &drive.changes(),
        };
        if !on_tick(&state, drive) {
            interrupted = true;
            break;
        }
    }
    for (s, sq) in stats.iter_mut().zip(&squares) {
        s.rms_position = if counted > 0 {
            (sq / counted as f64).sqrt()
        } else {
            0.0
        };
    }
    Ok(Tracked {
        ticks: done,
        tasks: stats,
        held,
        sweeps,
        interrupted,
    })
}

/// A change of the structure, at a tick boundary.
#[derive(Clone, Debug, PartialEq)]
pub enum ModuleEvent {
    /// These modules joined: from tick `tick` their PCUs are part of every
    /// pass.
    Joined {
        /// The number of the first tick of the new structure (ticks are
        /// numbered from 1 over every structure, and every PCU's messages
        /// carry the number).
        tick: u64,
        /// The modules that joined.
        modules: Vec<String>,
    },
    /// These modules left (asked to, or were lost, or hung from one that
    /// did); the tasks on their links (a relative task: on either of its
    /// links) are dropped.
    Left {
        /// The first tick of the new structure.
        tick: u64,
        /// The modules that left.
        modules: Vec<String>,
        /// The links of the tasks that were dropped (a relative task's as
        /// `a <-> b`).
        lost_tasks: Vec<String>,
        /// Whether they asked to leave (a module process stopped by Ctrl-C
        /// or SIGTERM, and those below it); otherwise they were lost.
        asked: bool,
    },
    /// A module alive was left out (its description, or where it plugs, is
    /// wrong); the rest runs without it and what hangs from it.
    Refused {
        /// The first tick of the structure without it.
        tick: u64,
        /// The module.
        module: String,
        /// Why, naming the module and the connector.
        reason: String,
    },
}

impl std::fmt::Display for ModuleEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ModuleEvent::Joined { tick, modules } => {
                write!(f, "tick {tick}: module(s) joined: {}", modules.join(", "))
            }
            ModuleEvent::Left {
                tick,
                modules,
                lost_tasks,
                asked,
            } => {
                write!(
                    f,
                    "tick {tick}: module(s) {}: {}",
                    if *asked { "left as asked" } else { "lost" },
                    modules.join(", ")
                )?;
                if !lost_tasks.is_empty() {
                    write!(f, "; task(s) lost on {}", lost_tasks.join(", "))?;
                }
                Ok(())
            }
            ModuleEvent::Refused {
                tick,
                module,
                reason,
            } => write!(f, "tick {tick}: module '{module}' left out: {reason}"),
        }
    }
}

/// What an event is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EventKind {
    /// The joints held at a bound of their q̇ changed (ALGORITHM.md §12).
    Bound,
    /// A PCU raised a fault.
    Fault,
    /// The run was interrupted (Ctrl-C).
    Interrupted,
    /// The targets are out of reach.
    Unreachable,
    /// A strict priority level is near-singular at some joints (its gains
    /// are large; ALGORITHM.md §10).
    NearSingular,
    /// Modules joined the structure.
    Joined,
    /// Modules left the structure (asked to, or were lost).
    Left,
    /// A module alive was left out of the structure.
    Refused,
    /// A pair of the robot's parts (two links, a link and an obstacle)
    /// came into penetration, or none is any more.
    Contact,
    /// Anything else worth a line.
    Note,
}

impl EventKind {
    /// Its name, one word.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Bound => "bound",
            EventKind::Fault => "fault",
            EventKind::Interrupted => "interrupted",
            EventKind::Unreachable => "unreachable",
            EventKind::NearSingular => "near-singular",
            EventKind::Joined => "joined",
            EventKind::Left => "left",
            EventKind::Refused => "refused",
            EventKind::Contact => "contact",
            EventKind::Note => "note",
        }
    }
}

impl ModuleEvent {
    /// What the event is about.
    pub fn kind(&self) -> EventKind {
        match self {
            ModuleEvent::Joined { .. } => EventKind::Joined,
            ModuleEvent::Left { .. } => EventKind::Left,
            ModuleEvent::Refused { .. } => EventKind::Refused,
        }
    }
}
