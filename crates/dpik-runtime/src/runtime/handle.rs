//! The operator's handle on a running network of PCU actors: it starts
//! ticks, delivers commands and collects the PCUs' reports.

use super::blame::blame;
use super::deploy::Deployment;
use super::hosts::{HostPlan, Site};
use super::options::{Interrupt, Options};
use super::placement::{Parts, Placement};
use super::stats::{Counts, Stats};
use crate::error::{Error, Result};
use crate::motion::Drive;
use crate::units::{Layout, Spec};
use dpik_core::message::control::REPORTED_TASKS;
use dpik_core::{Command, FaultKind, FromPcu, Injection, PoseError, Reference, Report};
use dpik_model::structure::{Network, PcuKind, Structure};
use dpik_model::{Damping, Error as ModelError, TaskSpec};
use dpik_transport::iceoryx2::COMMAND_BUFFER;
use dpik_transport::{PathRole, Wiring};
use std::marker::PhantomData;
use std::time::{Duration, Instant};

/// A running network of PCU actors. Its handle lives in the thread that
/// built it (shared-memory ports do not move between threads).
///
/// What it deploys (its workers and the ports to them, `deploy.rs`), what
/// it runs (the network, its tick, the robot's state as the PCUs report it)
/// and what it counts (`stats.rs`) are kept apart.
pub struct Runtime {
    deployed: Deployment,
    counts: Counts,
    network: Network,
    layout: Layout,
    /// Per PCU: it takes a relative task's coupling message from its parent
    /// (on a b-path), for [`blame`].
    fed: Vec<bool>,
    deadline: Duration,
    /// Asked while a pose pass waits (the start's and `recover`'s).
    interrupt: Option<Interrupt>,
    /// The number of the last tick begun.
    tick: u64,
    /// The robot as the PCUs reported it after the last tick.
    robot: Reported,
    fault: Option<(u64, String, FaultKind)>,
    closed: bool,
    /// The reports being collected, and per PCU whether they hold one of it.
    reports: Vec<FromPcu>,
    heard: Vec<bool>,
    _not_send: PhantomData<*const ()>,
}

/// The robot as the PCUs reported it after the last tick.
struct Reported {
    q: Vec<f64>,
    qdot: Vec<f64>,
    /// The root's `γ_k`, one per priority level.
    gammas: Vec<f64>,
    /// Per task, its pose error.
    task_errors: Vec<Option<PoseError>>,
    /// Per PCU, the task errors of its last report.
    reported_errors: Vec<[Option<PoseError>; REPORTED_TASKS]>,
    /// Joints held at a bound.
    at_bounds: Vec<usize>,
    /// (joint, level) where a strict level was near-singular.
    near_singular: Vec<(usize, u32)>,
    /// The root's sweeps of the tick's bounds, and whether they ran out.
    sweeps: (u32, bool),
}

impl Runtime {
    /// Starts one actor per PCU of `structure`, with `tasks` on the PCUs that
    /// own their bodies, and runs the pose-only pass from the neutral
    /// configuration.
    pub fn new(
        structure: &Structure,
        tasks: &[TaskSpec],
        damping: &Damping,
        options: Options,
    ) -> Result<Runtime> {
        Runtime::build(structure, tasks, damping, options, None)
    }

    /// A runtime on the robot that running modules form (`found`, from
    /// [`discovery::connect`](super::discovery::connect)): each PCU on the
    /// module that carries it (placement `modules:BASE`).
    pub fn on_modules(
        found: &super::discovery::Inventory,
        tasks: &[TaskSpec],
        damping: &Damping,
        options: Options,
    ) -> Result<Runtime> {
        let network = found.structure.network();
        let (part, sites) = super::discovery::parts_of(found, &network);
        let options = Options {
            placement: Placement::Modules(found.base().to_string()),
            ..options
        };
        let count = sites.len();
        Runtime::build(
            &found.structure,
            tasks,
            damping,
            options,
            Some((Parts { part, count }, sites)),
        )
    }

    /// The steps of a start: the options checked, the PCUs placed in
    /// parts, their ports wired (the coupled paths of relative tasks
    /// included), each PCU's local parameters, the workers started, and the
    /// first pose pass.
    fn build(
        structure: &Structure,
        tasks: &[TaskSpec],
        damping: &Damping,
        options: Options,
        placed: Option<(Parts, Vec<Site>)>,
    ) -> Result<Runtime> {
        check(&options)?;
        let network = structure.network();
        let (parts, sites) = match placed {
            Some(placed) => placed,
            None => place(structure, &network, &options)?,
        };
        let wirings = wire(structure, tasks, &network, &parts)?;
        let fed = (wirings.iter())
            .map(|w| matches!(w.path, PathRole::Path { b: true, .. }))
            .collect();
        let specs = Spec::of(structure, tasks, damping, None, &network)?;
        let layout = Layout::new(structure, tasks, &network)?;
        let deployed = Deployment::start(&network, wirings, specs, parts, &sites, &options)?;
        let n = network.nodes.len();
        let mut rt = Runtime {
            deployed,
            counts: Counts::new(n),
            fed,
            deadline: options.deadline,
            interrupt: options.interrupt.clone(),
            tick: 0,
            robot: Reported {
                q: structure.neutral(),
                qdot: vec![0.0; structure.dof()],
                gammas: vec![0.0; dpik_model::tasks::levels(tasks)],
                task_errors: vec![None; tasks.len()],
                reported_errors: vec![[None; REPORTED_TASKS]; n],
                at_bounds: Vec::new(),
                near_singular: Vec::new(),
                sweeps: (0, false),
            },
            fault: None,
            closed: false,
            reports: Vec::with_capacity(2 * n),
            heard: vec![false; n],
            layout,
            network,
            _not_send: PhantomData,
        };
        rt.pose_pass()?;
        if options.max_sweeps != dpik_core::Root::MAX_SWEEPS {
            rt.set_max_sweeps(options.max_sweeps)?;
        }
        Ok(rt)
    }

    /// The process id of each worker process (placement `processes:N`), in
    /// part order; empty when the workers are threads of this process.
    pub fn worker_pids(&self) -> Vec<u32> {
        self.deployed.worker_pids()
    }

    /// The PCU network.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Degrees of freedom.
    pub fn dof(&self) -> usize {
        self.layout.dof()
    }

    /// Joint positions after the last tick (rad or m, the order of `q`).
    pub fn positions(&self) -> &[f64] {
        &self.robot.q
    }

    /// Joint velocities of the last tick.
    pub fn velocities(&self) -> &[f64] {
        &self.robot.qdot
    }

    /// The root's γ of the last tick: the optimal cost (over every
    /// priority level).
    pub fn gamma(&self) -> f64 {
        dpik_core::total(&self.robot.gammas)
    }

    /// The root's `γ_k` of the last tick, one per priority level, level 1
    /// first (ALGORITHM.md §10).
    pub fn gammas(&self) -> &[f64] {
        &self.robot.gammas
    }

    /// Where the last tick found a strict priority level near-singular
    /// (ALGORITHM.md §10): (joint index in `q`, level), sorted; empty
    /// where the tick is the exact lexicographic optimum.
    pub fn near_singular(&self) -> &[(usize, u32)] {
        &self.robot.near_singular
    }

    fn command(&mut self, pcu: usize, cmd: &Command) -> Result<()> {
        Ok(self.deployed.control.command(pcu, cmd)?)
    }

    fn check_usable(&self) -> Result<()> {
        if self.closed {
            return Err(Error::Closed);
        }
        if let Some((tick, pcu, kind)) = &self.fault {
            return Err(Error::Faulted {
                tick: *tick,
                pcu: pcu.clone(),
                kind: *kind,
            });
        }
        Ok(())
    }

    /// After a fault: every PCU commands zero velocity, takes the handle's
    /// tick number and the poses again (a pose pass), and the runtime runs
    /// on. Fails, naming the cause, if that pass faults again (a worker that
    /// is gone stays gone: close the runtime). Nothing to do on a runtime
    /// that did not fault.
    pub fn recover(&mut self) -> Result<()> {
        if self.closed {
            return Err(Error::Closed);
        }
        let Some(fault) = self.fault.take() else {
            return Ok(());
        };
        // Reports of the failed tick that came late are not this pass's.
        let mut late = Vec::new();
        let _ = self.deployed.control.wait(Duration::ZERO, &mut late);
        let recovered = self.stop().and_then(|()| self.pose_pass());
        if recovered.is_err() && self.fault.is_none() {
            // Not recovered: still faulted, as before.
            self.fault = Some(fault);
        }
        recovered
    }

    /// Waits until reports accepted by `want` came from `expected` PCUs, or
    /// `timeout` passed; returns those that came. (A PCU may report twice in
    /// a failed tick: its own timeout, then the fault its neighbour passed.)
    /// With `interrupt`, asked every [`Interrupt::POLL`], it ends with
    /// [`Error::Interrupted`] (`during`) when that says so.
    fn collect(
        &mut self,
        expected: usize,
        timeout: Duration,
        interrupt: Option<(&Interrupt, &'static str)>,
        want: impl Fn(&FromPcu) -> bool,
    ) -> Result<Vec<FromPcu>> {
        let until = Instant::now() + timeout;
        let mut got: Vec<FromPcu> = Vec::with_capacity(expected);
        self.heard.clear();
        self.heard.resize(self.network.nodes.len(), false);
        let mut distinct = 0;
        while distinct < expected {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            let left = match interrupt {
                Some((i, during)) if i.asked() => return Err(Error::Interrupted { during }),
                Some(_) => left.min(Interrupt::POLL),
                None => left,
            };
            self.reports.clear();
            let mut buf = std::mem::take(&mut self.reports);
            self.deployed.control.wait(left, &mut buf)?;
            for r in buf.iter().filter(|r| want(r)) {
                if let Some(h) = self.heard.get_mut(r.pcu as usize) {
                    distinct += usize::from(!*h);
                    *h = true;
                }
                got.push(*r);
            }
            self.reports = buf;
        }
        Ok(got)
    }

    fn name(&self, pcu: usize) -> String {
        self.network
            .nodes
            .get(pcu)
            .map_or_else(|| format!("#{pcu}"), |n| n.name.clone())
    }

    /// Sends the commands and waits for each PCU's acknowledgement; a refusal
    /// is the error `refused` makes of the PCU's reason, a silence a timeout
    /// fault naming the PCU.
    fn command_and_ack(
        &mut self,
        cmds: &[(usize, Command)],
        refused: impl Fn(&Self, usize, dpik_core::Error) -> Error,
    ) -> Result<()> {
        // At most COMMAND_BUFFER in flight: a worker's command queue holds
        // that many, whatever the size of its part.
        let mut got = Vec::with_capacity(cmds.len());
        for chunk in cmds.chunks(COMMAND_BUFFER) {
            for (pcu, c) in chunk {
                self.command(*pcu, c)?;
            }
            let acks = self.collect(chunk.len(), 2 * self.deadline, None, |r| {
                matches!(r.report, Report::Ack { .. } | Report::Refused(_))
            })?;
            let short = acks.len() < chunk.len();
            got.extend(acks);
            if short {
                break;
            }
        }
        for r in &got {
            if let Report::Refused(source) = r.report {
                return Err(refused(self, r.pcu as usize, source));
            }
        }
        if got.len() < cmds.len() {
            let answered: Vec<usize> = got.iter().map(|r| r.pcu as usize).collect();
            let silent = cmds
                .iter()
                .map(|(p, _)| *p)
                .find(|p| !answered.contains(p))
                .unwrap_or(0);
            return self.fail(self.tick, silent, FaultKind::Timeout);
        }
        Ok(())
    }

    /// A refusal named by the PCU alone.
    fn refused_by(&self, pcu: usize, source: dpik_core::Error) -> Error {
        Error::Refused {
            pcu: self.name(pcu),
            source,
        }
    }

    fn fail<T>(&mut self, tick: u64, pcu: usize, kind: FaultKind) -> Result<T> {
        // Every joint commanded zero velocity (ALGORITHM.md §5, faults).
        self.robot.qdot.iter_mut().for_each(|v| *v = 0.0);
        let name = self.name(pcu);
        self.fault = Some((tick, name.clone(), kind));
        let silent = (kind == FaultKind::Timeout).then_some(pcu);
        if let Some((worker, at, state)) = self.deployed.lost_worker(silent) {
            // Its first silent PCU: the blamed one if it is there, else the
            // first of its part.
            let first = if self.deployed.parts.part.get(pcu) == Some(&worker) {
                pcu
            } else {
                (self.deployed.parts.part.iter())
                    .position(|&p| p == worker)
                    .unwrap_or(pcu)
            };
            return Err(Error::WorkerLost {
                tick,
                worker,
                at,
                state,
                pcu: self.name(first),
            });
        }
        Err(Error::Fault {
            tick,
            pcu: name,
            kind,
        })
    }

    fn pose_pass(&mut self) -> Result<()> {
        self.command(0, &Command::PosePass { tick: self.tick })?;
        let n = self.network.nodes.len();
        let interrupt = self.interrupt.clone();
        let during = interrupt.as_ref().map(|i| (i, "made its pose pass"));
        let got = self.collect(n, 2 * self.deadline, during, |r| {
            matches!(r.report, Report::Pose { .. })
        })?;
        match blame(&got, &self.network, &self.fed) {
            Some((pcu, kind)) => self.fail(self.tick, pcu, kind),
            None => Ok(()),
        }
    }

    /// Sets every joint's position (the order of `q`) and sends the poses down.
    pub fn set_positions(&mut self, q: &[f64]) -> Result<()> {
        // Checked whole before any PCU takes its value, so that a bad one
        // changes no joint.
        let names = &self.layout.joint_names;
        dpik_model::check_positions(self.dof(), |j| names[j].clone(), q)?;
        self.check_usable()?;
        let cmds: Vec<(usize, Command)> = q
            .iter()
            .enumerate()
            .map(|(j, &x)| (self.layout.joint_node[j], Command::SetPosition(x)))
            .collect();
        self.command_and_ack(&cmds, |rt, pcu, source| match rt.network.nodes[pcu].kind {
            PcuKind::Joint { joint } => Error::Model(ModelError::Joint {
                joint: rt.layout.joint_names[joint].clone(),
                source,
            }),
            _ => rt.refused_by(pcu, source),
        })?;
        self.robot.q.copy_from_slice(q);
        self.pose_pass()
    }

    /// Delivers task `index`'s reference to the PCU that owns the task, which
    /// checks it; a refusal names the task and its link.
    pub fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        let (node, slot) = self.layout.task(index)?;
        self.check_usable()?;
        let cmd = Command::SetReference {
            slot: slot as u32,
            reference,
        };
        self.command_and_ack(&[(node, cmd)], |rt, _, source| {
            rt.layout.task_error(index, source)
        })
    }

    /// Task `index`'s desired velocity `θ̄` (its rows; angular-first, world
    /// axes), checked by the task's PCU.
    pub fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        let (node, slot) = self.layout.task(index)?;
        self.check_usable()?;
        let cmd = Command::velocity(slot as u32, theta);
        self.command_and_ack(&[(node, cmd)], |rt, _, source| {
            rt.layout.task_error(index, source)
        })
    }

    /// The number of the last tick begun (0 before the first); every PCU's
    /// messages of that tick carry it.
    pub fn last_tick(&self) -> u64 {
        self.tick
    }

    /// Numbers the next tick `last + 1` (and on from there): a runtime that
    /// takes over a robot from another goes on with its tick numbers. Its
    /// PCUs learn the number from the next pose pass (`set_positions`).
    pub(crate) fn number_ticks_after(&mut self, last: u64) {
        self.tick = last;
    }

    /// One distributed tick of period `dt` (s; 0: velocity only, no
    /// integration). Returns after every PCU reported, or with the fault that
    /// one raised (every joint then commands zero velocity).
    pub fn tick(&mut self, dt: f64) -> Result<()> {
        if !dt.is_finite() || dt < 0.0 {
            return Err(Error::Value {
                what: "tick period dt (s), finite and >= 0",
                value: dt,
            });
        }
        self.check_usable()?;
        self.tick += 1;
        let tick = self.tick;
        let started = Instant::now();
        let begin = Command::Begin { tick, dt };
        // The root needs the period only when its children's messages have
        // come, and they wake it: posted first, without a wake-up of its own
        // (a whole hop on one CPU). A root with no child is a tip, as is a
        // root that opens a relative task's coupling pass.
        if self.deployed.tips.first() == Some(&0) {
            self.command(0, &begin)?;
        } else {
            self.deployed.control.post(0, &begin)?;
        }
        // Every tip's Begin posted, then each worker with tips woken once.
        for i in 0..self.deployed.tips.len() {
            let t = self.deployed.tips[i];
            if t != 0 {
                self.deployed.control.post(t, &begin)?;
            }
        }
        for i in 0..self.deployed.tip_workers.len() {
            let t = self.deployed.tip_workers[i];
            if t != 0 {
                self.deployed.control.wake(t)?;
            }
        }
        let n = self.network.nodes.len();
        let got = self.collect(n, 2 * self.deadline, None, |r| {
            matches!(r.report, Report::Tick(_) | Report::Fault { .. })
                && r.report.tick() == Some(tick)
        })?;
        let took = started.elapsed();
        self.counts.tick(took, dt);
        if let Some((pcu, kind)) = blame(&got, &self.network, &self.fed) {
            return self.fail(tick, pcu, kind);
        }
        self.robot.at_bounds.clear();
        self.robot.near_singular.clear();
        for r in &got {
            let Report::Tick(t) = &r.report else { continue };
            let i = r.pcu as usize;
            self.counts.sent(i, t.sent, t.coupled);
            self.robot.reported_errors[i] = t.errors;
            match self.network.nodes[i].kind {
                PcuKind::Joint { joint } => {
                    self.robot.q[joint] = t.q;
                    self.robot.qdot[joint] = t.qdot;
                    if t.at_bound {
                        self.robot.at_bounds.push(joint);
                    }
                    let levels = dpik_core::levels::listed(t.near_singular);
                    (self.robot.near_singular).extend(levels.map(|l| (joint, l)));
                }
                PcuKind::Root => {
                    let levels = self.robot.gammas.len();
                    self.robot.gammas.copy_from_slice(&t.gammas[..levels]);
                    self.robot.sweeps = (t.sweeps, t.exhausted);
                }
                _ => {}
            }
        }
        for (t, &(node, slot)) in self.layout.task_slot.iter().enumerate() {
            self.robot.task_errors[t] =
                self.robot.reported_errors[node][slot.min(REPORTED_TASKS - 1)];
        }
        self.robot.at_bounds.sort_unstable();
        self.robot.near_singular.sort_unstable();
        Ok(())
    }

    /// Sets the velocity targets of every task (one slice per task) and runs
    /// one tick without integration: returns q̇.
    pub fn step_velocity(&mut self, targets: &[&[f64]]) -> Result<Vec<f64>> {
        let tasks = self.layout.task_slot.len();
        if targets.len() != tasks {
            return Err(Error::Model(ModelError::Dimension {
                what: "targets (one per task)",
                expected: tasks,
                got: targets.len(),
            }));
        }
        for (i, t) in targets.iter().enumerate() {
            self.set_velocity_target(i, t)?;
        }
        self.tick(0.0)?;
        Ok(self.robot.qdot.clone())
    }

    /// `n` closed-loop ticks of period `dt`.
    pub fn run(&mut self, n: u64, dt: f64) -> Result<()> {
        for _ in 0..n {
            self.tick(dt)?;
        }
        Ok(())
    }

    /// The largest orientation and position errors over the pose tasks, as
    /// the PCUs reported after the last tick.
    pub fn pose_error(&self) -> PoseError {
        crate::motion::worst(&self.robot.task_errors)
    }

    /// Per task, its pose error as its PCU reported after the last tick;
    /// `None` for a velocity reference.
    pub fn task_errors(&self) -> &[Option<PoseError>] {
        &self.robot.task_errors
    }

    /// Locks or frees the joint named `joint` (see
    /// [`dpik_core::JointPcu::set_locked`]).
    pub fn set_locked(&mut self, joint: &str, locked: bool) -> Result<()> {
        let node = self.layout.joint_node[self.layout.joint(joint)?];
        self.check_usable()?;
        self.command_and_ack(&[(node, Command::SetLocked(locked))], Self::refused_by)
    }

    /// Sets the most sweeps a tick of bounds may run (ALGORITHM.md §12; at
    /// least 1, [`dpik_core::Root::MAX_SWEEPS`] unless set): a tick that
    /// runs out moves at the last feasible point. 0 is refused.
    pub fn set_max_sweeps(&mut self, sweeps: u32) -> Result<()> {
        self.check_usable()?;
        self.command_and_ack(&[(0, Command::SetMaxSweeps(sweeps))], Self::refused_by)
    }

    /// Every joint commands zero velocity.
    pub fn stop(&mut self) -> Result<()> {
        if self.closed {
            return Err(Error::Closed);
        }
        let cmds: Vec<(usize, Command)> = self
            .layout
            .joint_node
            .iter()
            .map(|&n| (n, Command::Halt))
            .collect();
        self.command_and_ack(&cmds, Self::refused_by)?;
        self.robot.qdot.iter_mut().for_each(|x| *x = 0.0);
        Ok(())
    }

    /// Statistics of the run so far.
    pub fn stats(&self) -> Stats {
        let d = &self.deployed;
        let (local, over_zenoh) = d.edges(&self.network);
        let between = self.network.nodes.len().saturating_sub(1) - local;
        (self.counts).stats(
            &d.placement,
            d.parts.count,
            d.transport,
            (local, between, over_zenoh),
            self.robot.gammas.len(),
        )
    }

    /// Test hook: injects a fault into one PCU's actor, named as in the
    /// network.
    #[doc(hidden)]
    pub fn inject(&mut self, pcu: &str, what: Injection) -> Result<()> {
        let i = self
            .network
            .nodes
            .iter()
            .position(|n| n.name == pcu)
            .ok_or_else(|| {
                Error::Model(ModelError::NoSuchJoint {
                    joint: pcu.to_string(),
                    known: self
                        .network
                        .nodes
                        .iter()
                        .map(|n| n.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                })
            })?;
        self.command_and_ack(&[(i, Command::Inject(what))], Self::refused_by)
    }

    /// Stops every actor, joins their threads and removes every transport
    /// resource. Errors name what could not be cleaned.
    pub fn close(mut self) -> Result<()> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<()> {
        if self.closed {
            return Ok(());
        }
        self.closed = true;
        // A worker process that does not end at its shutdown (one that was
        // stopped, say) is killed after twice the deadline.
        self.deployed
            .shutdown((2 * self.deadline).min(Duration::from_secs(5)))
    }
}

impl Drive for Runtime {
    fn tick(&mut self, dt: f64) -> Result<()> {
        Runtime::tick(self, dt)
    }

    fn task_errors(&self, out: &mut Vec<Option<PoseError>>) -> Result<()> {
        out.clear();
        out.extend_from_slice(&self.robot.task_errors);
        Ok(())
    }

    fn positions(&self) -> Vec<f64> {
        self.robot.q.clone()
    }

    fn velocities(&self) -> Vec<f64> {
        self.robot.qdot.clone()
    }

    fn gamma(&self) -> f64 {
        Runtime::gamma(self)
    }

    fn gammas(&self) -> Vec<f64> {
        self.robot.gammas.clone()
    }

    fn near_singular(&self) -> Vec<(usize, u32)> {
        self.robot.near_singular.clone()
    }

    fn at_bounds(&self) -> Vec<usize> {
        self.robot.at_bounds.clone()
    }

    fn sweeps(&self) -> (u32, bool) {
        self.robot.sweeps
    }

    fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        Runtime::set_reference(self, index, reference)
    }

    fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        Runtime::set_velocity_target(self, index, theta)
    }

    fn stop(&mut self) -> Result<()> {
        Runtime::stop(self)
    }

    fn latency_us(&self) -> Option<f64> {
        self.counts.last_latency_us()
    }
}

impl Drop for Runtime {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// A runtime's options, checked before anything starts.
fn check(options: &Options) -> Result<()> {
    if options.deadline.is_zero() || options.deadline > Options::MAX_DEADLINE {
        return Err(Error::Value {
            what: "deadline (s), > 0 and at most 3600",
            value: options.deadline.as_secs_f64(),
        });
    }
    if options.max_sweeps == 0 {
        return Err(Error::Value {
            what: "max sweeps, at least 1",
            value: 0.0,
        });
    }
    if let Some(cpus) = &options.cpus {
        let allowed = super::spawn::allowed_cpus();
        if let Some(c) = cpus.iter().find(|c| !allowed.contains(c)) {
            return Err(Error::Placement {
                placement: format!("cpus {cpus:?}"),
                reason: format!(
                    "CPU {c} is not one this process may run on (it may run on {allowed:?})"
                ),
            });
        }
    }
    Ok(())
}

/// The parts the placement of `options` makes of `network` (the PCUs of
/// `structure`), and for a placement file or modules where each part runs.
fn place(
    structure: &Structure,
    network: &Network,
    options: &Options,
) -> Result<(Parts, Vec<Site>)> {
    let (part, sites) = match &options.placement {
        Placement::Hosts(file) => {
            HostPlan::read(file)?.parts(network, &file.display().to_string())?
        }
        Placement::Modules(base) => super::discovery::parts(
            base,
            structure,
            network,
            &options.zenoh_listen,
            &options.zenoh_connect,
        )?,
        p => return Ok((Parts::of(network, p), Vec::new())),
    };
    let count = sites.len();
    Ok((Parts { part, count }, sites))
}

/// The ports of every PCU of `network` in `parts`, each told its part in
/// the coupled paths of the relative tasks of `tasks` (refused where two
/// share a PCU).
fn wire(
    structure: &Structure,
    tasks: &[TaskSpec],
    network: &Network,
    parts: &Parts,
) -> Result<Vec<Wiring>> {
    let couplings = dpik_model::coupling::find(structure, tasks, network)?;
    let mut wirings = parts.wirings(network, dpik_model::tasks::levels(tasks));
    crate::coupling::wire(&mut wirings, &couplings);
    Ok(wirings)
}
