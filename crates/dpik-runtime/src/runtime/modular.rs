//! A robot of running modules that join and leave while it runs. The
//! handle starts every tick, so the tick boundary at which the structure
//! changes is the tick it starts on the new structure: when a module
//! appears (its liveliness token) or one is lost, the handle ends the
//! runtime of the old structure after its last tick (every module goes
//! back to serving), finds the modules that now hang from the base,
//! assembles the robot they form and starts the runtime of that one (the
//! events name the tick it starts on, counted over every structure). Joints keep their
//! positions by name; a joint that joins starts at its neutral position,
//! at zero velocity; tasks on links that are gone are reported lost and
//! dropped, never silently.

use super::discovery::{inventory, Inventory};
use super::{Options, Runtime};
use crate::error::{Error, Result};
use crate::structure::Structure;
use crate::tasks::TaskSpec;
use crate::units::Damping;
use dpik_core::Reference;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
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

/// A change of the structure, at a tick boundary.
#[derive(Clone, Debug, PartialEq)]
pub enum ModuleEvent {
    /// These modules joined: from tick `tick` their PCUs are part of every
    /// pass.
    Joined {
        /// The first tick of the new structure.
        tick: u64,
        /// The modules that joined.
        modules: Vec<String>,
    },
    /// These modules left (asked to, or were lost, or hung from one that
    /// did); the tasks on their links are dropped.
    Left {
        /// The first tick of the new structure.
        tick: u64,
        /// The modules that left.
        modules: Vec<String>,
        /// The links of the tasks that were dropped.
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

/// A running robot of modules.
pub struct Modular {
    session: zenoh::Session,
    base: String,
    found: Inventory,
    runtime: Option<Runtime>,
    tasks: Vec<(TaskSpec, Option<Reference>)>,
    damping: Damping,
    options: Options,
    on_loss: OnLoss,
    /// Set by the liveliness subscriber when a module appears or goes.
    changed: Arc<AtomicBool>,
    _watch: zenoh::pubsub::Subscriber<()>,
    /// Ticks completed, over every structure.
    ticks: u64,
    /// Set when a tick failed: the runtime starts again at the boundary.
    faulted: bool,
    /// The modules lost, after a loss under [`OnLoss::Stop`].
    stopped: Option<Vec<String>>,
    events: Vec<ModuleEvent>,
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
        let session = crate::transport::zenoh::open(&options.zenoh_listen, &options.zenoh_connect)?;
        let changed = Arc::new(AtomicBool::new(false));
        let flag = changed.clone();
        let pattern = "dpik/modules/alive/*";
        let watch = session
            .liveliness()
            .declare_subscriber(pattern)
            .callback(move |_| flag.store(true, Ordering::Relaxed))
            .wait()
            .map_err(|e| {
                Error::Transport(crate::transport::TransportError::Zenoh {
                    op: "declare liveliness subscriber",
                    key: pattern.into(),
                    message: e.to_string(),
                })
            })?;
        let found = inventory(&session, base, SETTLE)?;
        let runtime = Runtime::on_modules(&found, tasks, damping, options.clone())?;
        changed.store(false, Ordering::Relaxed);
        let events = refusals(0, &found, &[]);
        Ok(Modular {
            session,
            base: base.to_string(),
            found,
            runtime: Some(runtime),
            tasks: tasks.iter().map(|t| (t.clone(), None)).collect(),
            damping: damping.clone(),
            options,
            on_loss,
            changed,
            _watch: watch,
            ticks: 0,
            faulted: false,
            stopped: None,
            events,
        })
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

    /// The tasks now (those on links that are gone were dropped), in the
    /// order of the runtime's task indices.
    pub fn tasks(&self) -> Vec<&TaskSpec> {
        self.tasks.iter().map(|(t, _)| t).collect()
    }

    /// Sets task `index`'s reference (kept across changes of the structure).
    pub fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        self.runtime()?.set_reference(index, reference)?;
        if let Some(t) = self.tasks.get_mut(index) {
            t.1 = Some(reference);
        }
        Ok(())
    }

    /// Adds a task (with its reference, if given) on a link of the structure
    /// now: the runtime starts again with it at this tick boundary. Returns
    /// its index.
    pub fn add_task(&mut self, spec: TaskSpec, reference: Option<Reference>) -> Result<usize> {
        self.found.structure.link(&spec.link)?;
        self.tasks.push((spec, reference));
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
        if self.stopped.is_none() && self.changed.swap(false, Ordering::Relaxed) {
            let force = std::mem::take(&mut self.faulted);
            let left = self.reassemble(force)?;
            if !left.is_empty() && self.on_loss == OnLoss::Stop {
                self.stopped = Some(left);
            }
        }
        if let Some(modules) = &self.stopped {
            return Err(Error::ModulesLost {
                tick: self.ticks,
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
                self.changed.store(true, Ordering::Relaxed);
                Err(e)
            }
            Err(e) => Err(e),
        }
    }

    /// After a loss under [`OnLoss::Stop`]: the structure that remains runs
    /// from the next tick.
    pub fn recover(&mut self) -> Result<()> {
        if self.stopped.is_none() && self.changed.swap(false, Ordering::Relaxed) {
            let force = std::mem::take(&mut self.faulted);
            self.reassemble(force)?;
        }
        self.stopped = None;
        Ok(())
    }

    /// Ends the runtime of the structure now and starts that of the modules
    /// hanging from the base now; returns the modules lost (gone without
    /// asking to leave, and those below them).
    fn reassemble(&mut self, force: bool) -> Result<Vec<String>> {
        let found = inventory(&self.session, &self.base, SETTLE)?;
        let names = |i: &Inventory| -> Vec<String> {
            i.modules.iter().map(|(m, _)| m.name.clone()).collect()
        };
        if !force && names(&found) == names(&self.found) {
            // Only modules left out came or went: the runtime goes on.
            self.events
                .extend(refusals(self.ticks, &found, &self.found.refused));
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
        let mu: HashMap<String, f64> = match &self.damping {
            Damping::PerJoint(m) => self
                .found
                .structure
                .joint_names()
                .into_iter()
                .map(String::from)
                .zip(m.iter().copied())
                .collect(),
            Damping::Uniform(_) => HashMap::new(),
        };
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
        let (kept, lost): (Vec<_>, Vec<_>) = std::mem::take(&mut self.tasks)
            .into_iter()
            .partition(|(t, _)| links.contains(&t.link.as_str()));
        let damping = match &self.damping {
            Damping::Uniform(m) => Damping::Uniform(*m),
            Damping::PerJoint(_) => Damping::PerJoint(
                found
                    .structure
                    .joint_names()
                    .iter()
                    .map(|j| mu.get(*j).copied().unwrap_or(Damping::DEFAULT_MU))
                    .collect(),
            ),
        };
        let specs: Vec<TaskSpec> = kept.iter().map(|(t, _)| t.clone()).collect();
        let mut runtime = Runtime::on_modules(&found, &specs, &damping, self.options.clone())?;
        let neutral = found.structure.neutral();
        let q0: Vec<f64> = found
            .structure
            .joint_names()
            .iter()
            .zip(neutral)
            .map(|(j, n)| q.get(*j).copied().unwrap_or(n))
            .collect();
        runtime.set_positions(&q0)?;
        for (i, (_, r)) in kept.iter().enumerate() {
            if let Some(r) = r {
                runtime.set_reference(i, *r)?;
            }
        }
        let tick = self.ticks;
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
                lost_tasks: lost
                    .iter()
                    .filter(|(t, _)| links.contains(&t.link))
                    .map(|(t, _)| t.link.clone())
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
        self.tasks = kept;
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
