//! What records a run: a [`Recorder`] sends a driver's every tick to a
//! [`Telemetry`], [`Recorded`] is the driver it records.

use crate::telemetry::{ClearanceLog, TaskLog, Telemetry, TickLog};
use dpik_core::{Pose, PoseError, Reference};
use dpik_model::collision::{Clearance, Geometry, Proximity};
use dpik_model::{Structure, TaskSpec};
use dpik_runtime::{Drive, EventKind, ModuleEvent, Result};
use std::time::{Duration, Instant};

/// Sends every tick of whatever drives the robot to a [`Telemetry`]: the
/// tasks' targets from the references given through it, their errors and
/// the joints from the driver after each tick. A tick of period `dt` moves
/// the run's clock by `dt`; a velocity-only tick (`dt = 0`) is stamped with
/// the wall clock. With a live view the ticks keep to the wall clock (one
/// period each), so that a viewer sees the robot move at its real speed.
pub struct Recorder {
    telemetry: Telemetry,
    links: Vec<String>,
    /// Per task: a relative task's other link, and its tool.
    partners: Vec<Option<String>>,
    tools: Vec<Pose>,
    /// Per task, its reference and the run's time when it was set (s).
    /// Per task, its priority level.
    levels: Vec<u32>,
    refs: Vec<Option<(Reference, f64)>>,
    errors: Vec<Option<PoseError>>,
    tick: u64,
    time: f64,
    /// The wall clock at the first tick.
    started: Option<Instant>,
}

impl Recorder {
    /// A recorder of the run of `tasks` (in their order) into `telemetry`.
    pub fn new(telemetry: Telemetry, tasks: &[TaskSpec]) -> Recorder {
        Recorder {
            links: tasks.iter().map(|t| t.link.clone()).collect(),
            partners: tasks.iter().map(|t| t.relative_to.clone()).collect(),
            tools: tasks.iter().map(|t| *t.task.tool()).collect(),
            levels: tasks.iter().map(|t| t.task.priority()).collect(),
            refs: vec![None; tasks.len()],
            errors: Vec::with_capacity(tasks.len()),
            tick: 0,
            time: 0.0,
            started: None,
            telemetry,
        }
    }

    /// The telemetry it writes.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// Ticks recorded so far.
    pub fn ticks(&self) -> u64 {
        self.tick
    }

    /// Logs an event now (at the last tick's time).
    pub fn event(&mut self, kind: EventKind, message: &str) -> crate::error::Result<()> {
        self.telemetry.event(self.time, kind, message)
    }

    /// Finishes the telemetry (see [`Telemetry::finish`]).
    pub fn finish(self) -> crate::error::Result<()> {
        self.telemetry.finish()
    }

    /// Task `index` took `reference` now (`None`: a velocity target, no
    /// pose to show).
    fn set(&mut self, index: usize, reference: Option<Reference>) {
        let time = self.time;
        if let Some(slot) = self.refs.get_mut(index) {
            *slot = reference.map(|r| (r, time));
        }
    }

    fn after_tick<D: Drive + ?Sized>(
        &mut self,
        d: &D,
        dt: f64,
        clearance: Option<ClearanceLog<'_>>,
    ) -> Result<()> {
        self.tick += 1;
        let start = *self.started.get_or_insert_with(Instant::now);
        if dt > 0.0 {
            self.time += dt;
            let due = Duration::try_from_secs_f64(self.time)
                .ok()
                .and_then(|t| start.checked_add(t));
            if let (Some(due), true) = (due, self.telemetry.live_port().is_some()) {
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
            }
        } else {
            self.time = self.time.max(start.elapsed().as_secs_f64());
        }
        d.task_errors(&mut self.errors)?;
        let time = self.time;
        let tasks: Vec<TaskLog<'_>> = (self.links.iter().zip(&self.partners).zip(&self.tools))
            .zip(&self.refs)
            .zip(&self.errors)
            .zip(&self.levels)
            .map(|(((((link, b), tool), r), e), &level)| TaskLog {
                link,
                level,
                relative_to: b.as_deref(),
                tool: *tool,
                target: r
                    .as_ref()
                    .and_then(|(r, set)| r.target_at(time - set))
                    .map(|(p, _, _)| p),
                error: *e,
            })
            .collect();
        let (q, qdot, at_bounds) = (d.positions(), d.velocities(), d.at_bounds());
        let (gammas, near_singular) = (d.gammas(), d.near_singular());
        Ok(self.telemetry.tick(&TickLog {
            tick: self.tick,
            time,
            q: &q,
            qdot: &qdot,
            gamma: d.gamma(),
            gammas: &gammas,
            near_singular: &near_singular,
            latency_us: d.latency_us(),
            tasks: &tasks,
            at_bounds: &at_bounds,
            clearance,
        })?)
    }
}

/// A driver whose ticks a [`Recorder`] records, if there is one; a plain
/// driver otherwise. The driver's changes of the robot (modules that join
/// or leave) are logged as events, and the robot the log shows changes with
/// them.
pub struct Recorded<'a, D: Drive + ?Sized> {
    drive: &'a mut D,
    recorder: Option<&'a mut Recorder>,
    /// The driver's changes at the last tick, until [`Drive::changes`].
    changes: Vec<ModuleEvent>,
    /// The collision geometry it watches, if any.
    watch: Option<Watch>,
}

/// A robot's collision geometry watched tick by tick: the pairs nearer
/// than a margin at the positions each tick ends at.
struct Watch {
    geometry: Geometry,
    structure: Structure,
    margin: f64,
    run: ClearanceRun,
}

/// How near a run's parts came (its robot's links, to each other and to
/// its scene's obstacles), measured at the positions each tick ended at.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClearanceRun {
    /// The margin (m): a pair nearer than this is near.
    pub margin: f64,
    /// Ticks watched.
    pub ticks: u64,
    /// The most pairs near in one tick, and the first tick with that many.
    pub most_near: (usize, u64),
    /// The nearest any pair came, and its tick (none: no pair was near).
    pub nearest: Option<(Proximity, u64)>,
    /// Ticks that ended with a pair in penetration.
    pub penetrating: u64,
}

impl ClearanceRun {
    fn add(&mut self, c: &Clearance) {
        self.ticks += 1;
        if c.near > self.most_near.0 {
            self.most_near = (c.near, self.ticks);
        }
        if let Some(p) = c.nearest {
            if self.nearest.is_none_or(|(n, _)| p.distance < n.distance) {
                self.nearest = Some((p, self.ticks));
            }
            if p.distance < 0.0 {
                self.penetrating += 1;
            }
        }
    }
}

impl<'a, D: Drive + ?Sized> Recorded<'a, D> {
    /// `drive`, recorded by `recorder` if given.
    pub fn new(drive: &'a mut D, recorder: Option<&'a mut Recorder>) -> Recorded<'a, D> {
        Recorded {
            drive,
            recorder,
            changes: Vec::new(),
            watch: None,
        }
    }

    /// Watches the collision geometry `geometry` of `structure` (the robot
    /// driven): after every tick, the pairs nearer than `margin` (m, finite
    /// and ≥ 0) at the positions it ended at, logged with the tick where
    /// it is recorded (an event when a pair comes into penetration) and
    /// summed up in [`Recorded::clearance`]. Its scene's obstacles are
    /// drawn with the robot.
    pub fn watching(
        mut self,
        geometry: Geometry,
        structure: &Structure,
        margin: f64,
    ) -> Result<Recorded<'a, D>> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(dpik_runtime::Error::Value {
                what: "collision margin (m), finite and >= 0",
                value: margin,
            });
        }
        if let Some(r) = self.recorder.as_deref_mut() {
            r.telemetry.set_obstacles(geometry.scene());
        }
        self.watch = Some(Watch {
            geometry,
            structure: structure.clone(),
            margin,
            run: ClearanceRun {
                margin,
                ..ClearanceRun::default()
            },
        });
        Ok(self)
    }

    /// How near the robot's parts came so far, where it watches them.
    pub fn clearance(&self) -> Option<&ClearanceRun> {
        self.watch.as_ref().map(|w| &w.run)
    }

    /// Takes the driver's changes of the robot and logs them (also when the
    /// tick they came with failed).
    fn take_changes(&mut self) -> Result<()> {
        let changes = self.drive.changes();
        if let Some(r) = self.recorder.as_deref_mut() {
            for c in &changes {
                r.event(c.kind(), &c.to_string())?;
            }
            let moved = changes
                .iter()
                .any(|c| !matches!(c, ModuleEvent::Refused { .. }));
            if let (true, Some(s)) = (moved, self.drive.structure()) {
                r.telemetry.set_structure(r.time, s);
            }
        }
        self.changes.extend(changes);
        Ok(())
    }
}

impl<D: Drive + ?Sized> Drive for Recorded<'_, D> {
    fn tick(&mut self, dt: f64) -> Result<()> {
        let ticked = self.drive.tick(dt);
        self.take_changes()?;
        ticked?;
        let mut clearance = None;
        if let Some(w) = &mut self.watch {
            let q = self.drive.positions();
            let c = (w.geometry.clearance(&w.structure, &q, w.margin))
                .map_err(dpik_runtime::Error::Model)?;
            w.run.add(&c);
            clearance = Some(c);
        }
        let log = match (&self.watch, &clearance) {
            (Some(w), Some(c)) => Some(ClearanceLog {
                near: c.near,
                nearest: (c.nearest)
                    .map(|p| (w.geometry.name(p.a), w.geometry.name(p.b), p.distance)),
            }),
            _ => None,
        };
        match &mut self.recorder {
            Some(r) => r.after_tick(&*self.drive, dt, log),
            None => Ok(()),
        }
    }

    fn task_errors(&self, out: &mut Vec<Option<PoseError>>) -> Result<()> {
        self.drive.task_errors(out)
    }

    fn positions(&self) -> Vec<f64> {
        self.drive.positions()
    }

    fn velocities(&self) -> Vec<f64> {
        self.drive.velocities()
    }

    fn gamma(&self) -> f64 {
        self.drive.gamma()
    }

    fn gammas(&self) -> Vec<f64> {
        self.drive.gammas()
    }

    fn near_singular(&self) -> Vec<(usize, u32)> {
        self.drive.near_singular()
    }

    fn at_bounds(&self) -> Vec<usize> {
        self.drive.at_bounds()
    }

    fn sweeps(&self) -> (u32, bool) {
        self.drive.sweeps()
    }

    fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        self.drive.set_reference(index, reference)?;
        if let Some(r) = self.recorder.as_deref_mut() {
            r.set(index, Some(reference));
        }
        Ok(())
    }

    /// The task has no target pose to show from now on.
    fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        self.drive.set_velocity_target(index, theta)?;
        if let Some(r) = self.recorder.as_deref_mut() {
            r.set(index, None);
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        self.drive.stop()
    }

    fn latency_us(&self) -> Option<f64> {
        self.drive.latency_us()
    }

    fn changes(&mut self) -> Vec<ModuleEvent> {
        std::mem::take(&mut self.changes)
    }

    fn structure(&self) -> Option<&Structure> {
        self.drive.structure()
    }

    /// Logs the event, if recording.
    fn event(&mut self, kind: EventKind, message: &str) -> Result<()> {
        match &mut self.recorder {
            Some(r) => Ok(r.event(kind, message)?),
            None => Ok(()),
        }
    }
}
