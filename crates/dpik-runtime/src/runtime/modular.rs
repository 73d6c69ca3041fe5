//! A robot of running modules that join and leave while it runs. The
//! handle starts every tick, so the tick boundary at which the structure
//! changes is the tick it starts on the new structure: when a module
//! appears or goes (its liveliness token), a scout thread takes an
//! inventory of the modules that hang from the base while the ticks go on;
//! at the next boundary (or at once, when a module is lost in a tick) the
//! handle ends the runtime of the old structure after its last tick (every
//! module goes back to serving), assembles the robot the modules now form
//! and starts the runtime of that one (the events name the tick it starts
//! on, counted over every structure). Joints keep their
//! positions by name; a joint that joins starts at its neutral position,
//! at zero velocity; tasks on links that are gone are reported lost and
//! dropped, never silently (a task keeps the index it was given; a lost
//! one has no error and takes no reference).

use super::discovery::{inventory, Inventory};
use super::handle::Runtime;
use super::options::Options;
use crate::error::{Error, Result};
use crate::motion::{Drive, ModuleEvent};
use dpik_core::{PoseError, Reference};
use dpik_model::structure::Structure;
use dpik_model::Damping;
use dpik_model::Error as ModelError;
use dpik_model::TaskSpec;
use dpik_transport::Op;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;
use zenoh::Wait;

/// What the rest of the robot does when a module is lost.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum OnLoss {
    /// Every joint commands zero velocity until [`Modular::recover`] (the
    /// default, as a safe controller would). A module that asks to leave
    /// is not a loss: the rest runs on.
    #[default]
    Stop,
    /// The remaining structure serves its remaining tasks from the next
    /// tick.
    Continue,
}

/// A task as given, and whether its link is gone.
struct Slot {
    spec: TaskSpec,
    reference: Option<Reference>,
    lost: bool,
}

/// A running robot of modules.
pub struct Modular {
    session: zenoh::Session,
    base: String,
    found: Inventory,
    runtime: Option<Runtime>,
    /// Every task given, in the order given.
    tasks: Vec<Slot>,
    damping: Damping,
    options: Options,
    on_loss: OnLoss,
    /// Inventories taken whenever a module appears or goes.
    scout: Scout,
    _watch: zenoh::pubsub::Subscriber<()>,
    /// Ticks completed, over every structure.
    ticks: u64,
    /// Set when a tick failed: the runtime starts again at the boundary.
    faulted: bool,
    /// The modules lost, after a loss under [`OnLoss::Stop`].
    stopped: Option<Vec<String>>,
    events: Vec<ModuleEvent>,
}

/// Takes an inventory in a thread of its own whenever a module appears or
/// goes (the liveliness subscriber sets `changed`), so that ticks never wait
/// for the modules to settle: a tick boundary adopts the latest one.
struct Scout {
    found: mpsc::Receiver<Result<Inventory>>,
    quit: Arc<AtomicBool>,
}

impl Scout {
    fn start(session: zenoh::Session, base: String, changed: Arc<AtomicBool>) -> Result<Scout> {
        let (tx, found) = mpsc::channel();
        let quit = Arc::new(AtomicBool::new(false));
        let stop = quit.clone();
        std::thread::Builder::new()
            .name("dpik-scout".into())
            .spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    if !changed.swap(false, Ordering::Relaxed) {
                        std::thread::sleep(Duration::from_millis(10));
                    } else if tx.send(inventory(&session, &base, SETTLE, None)).is_err() {
                        break;
                    }
                }
            })
            .map_err(|source| Error::Spawn {
                pcu: "the modules' scout".into(),
                source,
            })?;
        Ok(Scout { found, quit })
    }

    /// The latest inventory taken since the last call, if any.
    fn latest(&self) -> Option<Result<Inventory>> {
        self.found.try_iter().last()
    }
}

impl Drop for Scout {
    fn drop(&mut self) {
        // It ends after the inventory it may be taking.
        self.quit.store(true, Ordering::Relaxed);
    }
}

/// The modules `found` refused that `before` did not.
fn refusals(tick: u64, found: &Inventory, before: &[(String, String)]) -> Vec<ModuleEvent> {
    found
        .refused
        .iter()
        .filter(|r| !before.contains(r))
        .map(|(module, reason)| ModuleEvent::Refused {
            tick,
            module: module.clone(),
            reason: reason.clone(),
        })
        .collect()
}

/// How long modules starting together may take to announce themselves.
const SETTLE: Duration = Duration::from_secs(10);

impl Modular {
    /// Connects to the modules hanging from `base` (over the Zenoh
    /// endpoints of `options`), starts a runtime on the robot they form,
    /// with `tasks` on it.
    pub fn connect(
        base: &str,
        tasks: &[TaskSpec],
        damping: &Damping,
        options: Options,
        on_loss: OnLoss,
    ) -> Result<Modular> {
        let (m, ()) = Modular::connect_then(base, options, on_loss, SETTLE, |_| {
            Ok((tasks.to_vec(), damping.clone(), ()))
        })?;
        Ok(m)
    }

    /// [`Modular::connect`], waiting up to `within` for the base, with the
    /// tasks and the damping (and whatever else `plan` returns beside them)
    /// made from the modules found, so that task arguments are checked
    /// against the robot they form.
    pub fn connect_then<T>(
        base: &str,
        options: Options,
        on_loss: OnLoss,
        within: Duration,
        plan: impl FnOnce(&Inventory) -> Result<(Vec<TaskSpec>, Damping, T)>,
    ) -> Result<(Modular, T)> {
        let session = dpik_transport::zenoh::open(&options.zenoh_listen, &options.zenoh_connect)?;
        let changed = Arc::new(AtomicBool::new(false));
        let flag = changed.clone();
        let pattern = dpik_transport::keys::modules(dpik_transport::keys::ModuleKey::Alive);
        let watch = session
            .liveliness()
            .declare_subscriber(&pattern)
            .callback(move |_| flag.store(true, Ordering::Relaxed))
            .wait()
            .map_err(|e| {
                Error::Transport(dpik_transport::TransportError::Zenoh {
                    op: Op::DeclareLivelinessSubscriber,
                    key: pattern,
                    message: e.to_string(),
                })
            })?;
        let found = inventory(&session, base, within, options.interrupt.as_ref())?;
        let (tasks, damping, planned) = plan(&found)?;
        let runtime = Runtime::on_modules(&found, &tasks, &damping, options.clone())?;
        changed.store(false, Ordering::Relaxed);
        let scout = Scout::start(session.clone(), base.to_string(), changed)?;
        let events = refusals(1, &found, &[]);
        let m = Modular {
            session,
            base: base.to_string(),
            found,
            runtime: Some(runtime),
            tasks: tasks
                .iter()
                .map(|t| Slot {
                    spec: t.clone(),
                    reference: None,
                    lost: false,
                })
                .collect(),
            damping,
            options,
            on_loss,
            scout,
            _watch: watch,
            ticks: 0,
            faulted: false,
            stopped: None,
            events,
        };
        Ok((m, planned))
    }

    /// The robot the modules form now.
    pub fn structure(&self) -> &Structure {
        &self.found.structure
    }

    /// The modules now, the base first.
    pub fn inventory(&self) -> &Inventory {
        &self.found
    }

    /// The runtime of the structure now.
    pub fn runtime(&mut self) -> Result<&mut Runtime> {
        self.runtime.as_mut().ok_or(Error::Closed)
    }

    /// The tasks the runtime serves now (those on links that are gone were
    /// dropped), in the order of the runtime's task indices.
    pub fn tasks(&self) -> Vec<&TaskSpec> {
        self.tasks
            .iter()
            .filter(|t| !t.lost)
            .map(|t| &t.spec)
            .collect()
    }

    /// Whether task `index` (as given) was lost with the links it was on.
    pub fn is_lost(&self, index: usize) -> bool {
        self.tasks.get(index).is_some_and(|t| t.lost)
    }

    /// The runtime's index of task `index` (as given to [`Modular::connect`]
    /// and [`Modular::add_task`]); an error for a task that was lost.
    fn served(&self, index: usize) -> Result<usize> {
        match self.tasks.get(index) {
            None => Err(Error::Model(ModelError::NoSuchTask {
                index,
                count: self.tasks.len(),
            })),
            Some(t) if t.lost => Err(Error::TaskLost {
                index,
                link: t.spec.link.clone(),
            }),
            Some(_) => Ok(self.tasks[..index].iter().filter(|t| !t.lost).count()),
        }
    }

    /// Sets task `index`'s reference (kept across changes of the structure).
    pub fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        let at = self.served(index)?;
        self.runtime()?.set_reference(at, reference)?;
        self.tasks[index].reference = Some(reference);
        Ok(())
    }

    /// Gives task `index` the desired velocity `θ̄` for the next tick (see
    /// [`Runtime::set_velocity_target`]); a velocity reference is not kept
    /// across changes of the structure (set it before every tick).
    pub fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        let at = self.served(index)?;
        self.runtime()?.set_velocity_target(at, theta)?;
        self.tasks[index].reference = None;
        Ok(())
    }

    /// Adds a task (with its reference, if given) on a link of the structure
    /// now: the runtime starts again with it at this tick boundary. Returns
    /// its index.
    pub fn add_task(&mut self, spec: TaskSpec, reference: Option<Reference>) -> Result<usize> {
        for link in spec.links() {
            self.found.structure.link(link)?;
        }
        self.tasks.push(Slot {
            spec,
            reference,
            lost: false,
        });
        self.reassemble(true)?;
        Ok(self.tasks.len() - 1)
    }

    /// The changes of the structure since the last call.
    pub fn events(&mut self) -> Vec<ModuleEvent> {
        std::mem::take(&mut self.events)
    }

    /// One tick. At a tick boundary where modules appeared or went, the
    /// structure changes first. A module lost during the tick fails it
    /// (every joint commands zero velocity); then under [`OnLoss::Stop`]
    /// every later tick fails until [`Modular::recover`], under
    /// [`OnLoss::Continue`] the next tick runs on what remains.
    pub fn tick(&mut self, dt: f64) -> Result<()> {
        if self.stopped.is_none() {
            let left = self.boundary()?;
            if !left.is_empty() && self.on_loss == OnLoss::Stop {
                self.stopped = Some(left);
            }
        }
        if let Some(modules) = &self.stopped {
            return Err(Error::ModulesLost {
                tick: self.ticks + 1,
                modules: modules.clone(),
            });
        }
        match self.runtime()?.tick(dt) {
            Ok(()) => {
                self.ticks += 1;
                Ok(())
            }
            Err(e @ Error::WorkerLost { .. }) => {
                // The next tick starts on what remains (and, under stop,
                // fails until recover()).
                self.faulted = true;
                Err(e)
            }
            Err(e) => Err(e),
        }
    }

    /// After a loss under [`OnLoss::Stop`]: the structure that remains runs
    /// from the next tick.
    pub fn recover(&mut self) -> Result<()> {
        if self.stopped.is_none() {
            self.boundary()?;
        }
        self.stopped = None;
        // A fault of the runtime itself (see Runtime::recover).
        self.runtime()?.recover()
    }

    /// At a tick boundary: after a failed tick, the structure of the modules
    /// that answer now; otherwise the latest inventory the scout took, if it
    /// took one. Returns the modules lost.
    fn boundary(&mut self) -> Result<Vec<String>> {
        if std::mem::take(&mut self.faulted) {
            return self.reassemble(true);
        }
        match self.scout.latest() {
            Some(found) => self.adopt(found?, false),
            None => Ok(Vec::new()),
        }
    }

    /// Ends the runtime of the structure now and starts that of the modules
    /// hanging from the base now; returns the modules lost (gone without
    /// asking to leave, and those below them).
    fn reassemble(&mut self, force: bool) -> Result<Vec<String>> {
        let found = inventory(&self.session, &self.base, SETTLE, None)?;
        self.adopt(found, force)
    }

    /// [`Modular::reassemble`] with the modules `found`: the runtime starts
    /// again if they are not those it runs on, or if `force`.
    fn adopt(&mut self, found: Inventory, force: bool) -> Result<Vec<String>> {
        let names = |i: &Inventory| -> Vec<String> {
            i.modules.iter().map(|(m, _)| m.name.clone()).collect()
        };
        if !force && names(&found) == names(&self.found) {
            // Only modules left out came or went: the runtime goes on.
            self.events
                .extend(refusals(self.ticks + 1, &found, &self.found.refused));
            self.found.refused = found.refused;
            return Ok(Vec::new());
        }
        let old = self.runtime.take().ok_or(Error::Closed)?;
        let q: HashMap<String, f64> = self
            .found
            .structure
            .joint_names()
            .into_iter()
            .map(String::from)
            .zip(old.positions().iter().copied())
            .collect();
        let damping = self.damping.carried(
            &self.found.structure.joint_names(),
            &found.structure.joint_names(),
        );
        // A lost module's runtime fails to close cleanly; its modules are
        // serving again either way.
        let _ = old.close();
        let before: Vec<String> = self
            .found
            .modules
            .iter()
            .map(|(m, _)| m.name.clone())
            .collect();
        let now: Vec<String> = found.modules.iter().map(|(m, _)| m.name.clone()).collect();
        let joined: Vec<String> = now
            .iter()
            .filter(|m| !before.contains(m))
            .cloned()
            .collect();
        let left: Vec<String> = before
            .iter()
            .filter(|m| !now.contains(m))
            .cloned()
            .collect();
        let links: Vec<&str> = found.structure.link_names();
        // The tasks lost now: served until this boundary, their link (or a
        // relative task's other link) gone.
        let mut lost = Vec::new();
        for t in self.tasks.iter_mut().filter(|t| !t.lost) {
            if !t.spec.links().all(|l| links.contains(&l)) {
                t.lost = true;
                let named: Vec<String> = t.spec.links().map(String::from).collect();
                lost.push((t.spec.label(), named));
            }
        }
        let kept: Vec<&Slot> = self.tasks.iter().filter(|t| !t.lost).collect();
        let specs: Vec<TaskSpec> = kept.iter().map(|t| t.spec.clone()).collect();
        let mut runtime = Runtime::on_modules(&found, &specs, &damping, self.options.clone())?;
        let neutral = found.structure.neutral();
        let q0: Vec<f64> = found
            .structure
            .joint_names()
            .iter()
            .zip(neutral)
            .map(|(j, n)| q.get(*j).copied().unwrap_or(n))
            .collect();
        // Its ticks are numbered on from the last one's: the pose pass of the
        // positions announces the boundary down the tree to every PCU.
        runtime.number_ticks_after(self.ticks);
        runtime.set_positions(&q0)?;
        for (i, t) in kept.iter().enumerate() {
            if let Some(r) = t.reference {
                runtime.set_reference(i, r)?;
            }
        }
        let tick = self.ticks + 1;
        self.events
            .extend(refusals(tick, &found, &self.found.refused));
        // Those that asked to leave, or hung from one that did; the others
        // were lost.
        let asked_by = |m: &str| -> bool {
            let mut at = Some(m.to_string());
            while let Some(name) = at {
                if found.leaving.contains(&name) {
                    return true;
                }
                at = self
                    .found
                    .modules
                    .iter()
                    .find(|(x, _)| x.name == name)
                    .and_then(|(_, p)| p.as_ref().map(|p| p.parent.clone()));
            }
            false
        };
        let (asked, gone): (Vec<String>, Vec<String>) = left.into_iter().partition(|m| asked_by(m));
        let links_of = |names: &[String]| -> Vec<String> {
            self.found
                .modules
                .iter()
                .filter(|(m, _)| names.contains(&m.name))
                .flat_map(|(m, _)| m.links.clone())
                .collect()
        };
        for (modules, asked) in [(asked, true), (gone.clone(), false)] {
            if modules.is_empty() {
                continue;
            }
            let links = links_of(&modules);
            self.events.push(ModuleEvent::Left {
                tick,
                lost_tasks: (lost.iter())
                    .filter(|(_, named)| named.iter().any(|l| links.contains(l)))
                    .map(|(label, _)| label.clone())
                    .collect(),
                modules,
                asked,
            });
        }
        if !joined.is_empty() {
            self.events.push(ModuleEvent::Joined {
                tick,
                modules: joined,
            });
        }
        self.found = found;
        self.damping = damping;
        self.runtime = Some(runtime);
        Ok(gone)
    }

    /// Ends the runtime; the modules go back to serving.
    pub fn close(mut self) -> Result<()> {
        match self.runtime.take() {
            Some(r) => r.close(),
            None => Ok(()),
        }
    }
}

/// The closed loop of [`motion`](crate::motion) on a robot of modules. Task
/// indices are those given; a lost task has no error (`None`), and its
/// reference is not set again (its loss is a [`ModuleEvent::Left`]). Under
/// [`OnLoss::Continue`], a tick in which a module is lost commands zero
/// velocity everywhere and counts as run; the structure that remains runs
/// from the next (a worker that fell silent while every module is still
/// there fails the tick). Under [`OnLoss::Stop`] it fails the tick, and so every
/// later tick (the loop ends there).
impl Drive for Modular {
    fn tick(&mut self, dt: f64) -> Result<()> {
        match Modular::tick(self, dt) {
            Err(e @ Error::WorkerLost { .. }) if self.on_loss == OnLoss::Continue => {
                self.ticks += 1;
                self.faulted = false;
                // Unless no module is gone: then the fault stands.
                match self.reassemble(true)?.is_empty() {
                    true => Err(e),
                    false => Ok(()),
                }
            }
            r => r,
        }
    }

    fn task_errors(&self, out: &mut Vec<Option<PoseError>>) -> Result<()> {
        let served = self.runtime.as_ref().ok_or(Error::Closed)?.task_errors();
        let mut next = served.iter();
        out.clear();
        out.extend(self.tasks.iter().map(|t| match t.lost {
            true => None,
            false => next.next().copied().flatten(),
        }));
        Ok(())
    }

    fn positions(&self) -> Vec<f64> {
        self.runtime
            .as_ref()
            .map_or_else(Vec::new, |r| r.positions().to_vec())
    }

    fn velocities(&self) -> Vec<f64> {
        self.runtime
            .as_ref()
            .map_or_else(Vec::new, |r| r.velocities().to_vec())
    }

    fn gamma(&self) -> f64 {
        self.runtime.as_ref().map_or(0.0, Runtime::gamma)
    }

    fn gammas(&self) -> Vec<f64> {
        self.runtime.as_ref().map_or_else(Vec::new, Drive::gammas)
    }

    fn near_singular(&self) -> Vec<(usize, u32)> {
        self.runtime
            .as_ref()
            .map_or_else(Vec::new, Drive::near_singular)
    }

    fn at_bounds(&self) -> Vec<usize> {
        self.runtime
            .as_ref()
            .map_or_else(Vec::new, Drive::at_bounds)
    }

    fn sweeps(&self) -> (u32, bool) {
        self.runtime.as_ref().map_or((0, false), Drive::sweeps)
    }

    fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        if self.is_lost(index) {
            return Ok(());
        }
        Modular::set_reference(self, index, reference)
    }

    fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        if self.is_lost(index) {
            return Ok(());
        }
        Modular::set_velocity_target(self, index, theta)
    }

    fn stop(&mut self) -> Result<()> {
        self.runtime()?.stop()
    }

    fn latency_us(&self) -> Option<f64> {
        self.runtime.as_ref().and_then(Drive::latency_us)
    }

    fn changes(&mut self) -> Vec<ModuleEvent> {
        self.events()
    }

    fn structure(&self) -> Option<&Structure> {
        Some(&self.found.structure)
    }
}
