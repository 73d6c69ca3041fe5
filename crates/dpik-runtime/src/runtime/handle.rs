//! The operator's handle on a running network of PCU actors: it starts
//! ticks, delivers commands and collects the PCUs' reports.

use super::blame::blame;
use super::hosts::{spawn_plan, HostPlan, Site};
use super::placement::{Parts, Placement};
use super::process::{lost, spawn_processes};
use super::spawn::{spawn, Cleanup, Member, Spawned};
use super::{Interrupt, Options, Stats, TransportKind};
use crate::error::{Error, Result};
use crate::motion::Drive;
use crate::units::{Layout, Spec};
use dpik_core::message::control::REPORTED_TASKS;
use dpik_core::{
    Command, Coupled, Down, FaultKind, FromPcu, Injection, Pcu, PoseError, Reference, Report, Up,
};
use dpik_model::structure::{Network, PcuKind, Structure};
use dpik_model::Damping;
use dpik_model::Error as ModelError;
use dpik_model::TaskSpec;
use dpik_transport::iceoryx2::{Iceoryx2, COMMAND_BUFFER};
use dpik_transport::inproc::InProcess;
use dpik_transport::zenoh::Zenoh;
use dpik_transport::{ControlPorts, PathRole, TResult, TransportError};
use std::marker::PhantomData;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A running network of PCU actors. Its handle lives in the thread that
/// built it (shared-memory ports do not move between threads).
pub struct Runtime {
    control: Box<dyn ControlPorts>,
    cleanup: Cleanup,
    /// Per part, its worker (named by its first PCU).
    members: Vec<(String, Member)>,
    network: Network,
    layout: Layout,
    parts: Parts,
    placement: Placement,
    transport: TransportKind,
    /// The Zenoh transport of a placement file's workers on other hosts.
    zenoh: Option<Arc<Zenoh>>,
    /// Per part: the other host its worker is on (`None`: this one).
    part_hosts: Vec<Option<String>>,
    /// The handle's liveliness token there.
    _presence: Option<zenoh::liveliness::LivelinessToken>,
    /// Ticks whose latency exceeded their period.
    missed: u64,
    tips: Vec<usize>,
    /// One tip of each worker that has tips: waking it wakes the worker.
    tip_workers: Vec<usize>,
    deadline: Duration,
    /// Asked while a pose pass waits (the start's and `recover`'s).
    interrupt: Option<Interrupt>,
    q: Vec<f64>,
    qdot: Vec<f64>,
    gamma: f64,
    /// Per task, its pose error after the last tick.
    task_errors: Vec<Option<PoseError>>,
    /// Per PCU, the task errors of its last report.
    reported_errors: Vec<[Option<PoseError>; REPORTED_TASKS]>,
    /// Joints that clamped in the last tick.
    clamped: Vec<usize>,
    tick: u64,
    latencies: super::latency::Latencies,
    per_pcu: Vec<(u32, u32)>,
    /// Of them, coupled messages (ALGORITHM.md §9).
    coupled_per_pcu: Vec<(u32, u32)>,
    /// Per PCU: it takes a relative task's coupling message from its parent
    /// (on a b-path), for [`blame`].
    fed: Vec<bool>,
    fault: Option<(u64, String, FaultKind)>,
    closed: bool,
    reports: Vec<FromPcu>,
    /// Per PCU, whether the reports being collected hold one of it.
    heard: Vec<bool>,
    _not_send: PhantomData<*const ()>,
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

    fn build(
        structure: &Structure,
        tasks: &[TaskSpec],
        damping: &Damping,
        options: Options,
        placed: Option<(Parts, Vec<Site>)>,
    ) -> Result<Runtime> {
        if options.deadline.is_zero() || options.deadline > Options::MAX_DEADLINE {
            return Err(Error::Value {
                what: "deadline (s), > 0 and at most 3600",
                value: options.deadline.as_secs_f64(),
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
        let network = structure.network();
        let couplings = dpik_model::coupling::find(structure, tasks, &network)?;
        let n = network.nodes.len();
        let (parts, sites) = match (&options.placement, placed) {
            (_, Some(placed)) => placed,
            (Placement::Hosts(file), None) => {
                let (part, sites) =
                    HostPlan::read(file)?.parts(&network, &file.display().to_string())?;
                let count = sites.len();
                (Parts { part, count }, sites)
            }
            (Placement::Modules(base), None) => {
                let (part, sites) = super::discovery::parts(
                    base,
                    structure,
                    &network,
                    &options.zenoh_listen,
                    &options.zenoh_connect,
                )?;
                let count = sites.len();
                (Parts { part, count }, sites)
            }
            (p, None) => (Parts::of(&network, p), Vec::new()),
        };
        let mut wirings = parts.wirings(&network);
        crate::coupling::wire(&mut wirings, &couplings);
        let fed: Vec<bool> = (wirings.iter())
            .map(|w| matches!(w.path, PathRole::Path { b: true, .. }))
            .collect();
        // The PCUs the handle begins each tick with: the tips, and the
        // common ancestors that are their relative task's `a` (they open
        // the coupling pass before any child speaks).
        let tips: Vec<usize> = (0..n)
            .filter(|&i| {
                network.nodes[i].children.is_empty()
                    || matches!(wirings[i].path, PathRole::Meet { a: None, .. })
            })
            .collect();
        let params = Spec::of(structure, tasks, damping, None, &network)?;
        let layout = Layout::new(structure, tasks, &network)?;
        let mut zenoh = None;
        let Spawned {
            control,
            cleanup,
            members,
            presence,
        } = match (&options.placement, options.transport) {
            (Placement::Hosts(_) | Placement::Modules(_), _) => {
                let (spawned, z) = spawn_plan(&network, wirings, params, &sites, &options)?;
                zenoh = z;
                spawned
            }
            (Placement::Processes(_), TransportKind::Iceoryx2) => {
                let t = Arc::new(Iceoryx2::new(&wirings)?);
                spawn_processes(t, &network, wirings, params, &options)?
            }
            (Placement::Processes(_), _) => {
                return Err(Error::Placement {
                    placement: options.placement.to_string(),
                    reason: "worker processes talk over iceoryx2 (--transport iceoryx2)".into(),
                })
            }
            (_, TransportKind::InProcess) => {
                let placement = options.placement.to_string();
                super::spawn::check_capacity(parts.count, false, &placement)?;
                spawn(
                    Arc::new(InProcess::new(&wirings)),
                    &network,
                    wirings,
                    actors(params)?,
                    &options,
                )?
            }
            (_, TransportKind::Zenoh) => {
                return Err(Error::Placement {
                    placement: options.placement.to_string(),
                    reason: "Zenoh carries the edges of a placement file (FILE.toml) that names \
                             its workers; threads take iceoryx2 or in-process channels"
                        .into(),
                })
            }
            (_, TransportKind::Iceoryx2) => {
                let placement = options.placement.to_string();
                super::spawn::check_capacity(parts.count, true, &placement)?;
                let t = Arc::new(Iceoryx2::new(&wirings)?);
                spawn(t, &network, wirings, actors(params)?, &options)?
            }
        };
        let part_hosts: Vec<Option<String>> =
            sites.iter().map(|s| s.host().map(String::from)).collect();
        // Over Zenoh only: every worker on another host, no two on one.
        let alone = |h: &Option<String>| part_hosts.iter().filter(|x| *x == h).count() == 1;
        let transport = match options.placement {
            Placement::Hosts(_) | Placement::Modules(_)
                if part_hosts.iter().all(|h| h.is_some() && alone(h)) =>
            {
                TransportKind::Zenoh
            }
            Placement::Hosts(_) | Placement::Modules(_) => TransportKind::Iceoryx2,
            _ => options.transport,
        };
        let mut tip_workers: Vec<usize> = Vec::new();
        for &t in &tips {
            if !tip_workers.iter().any(|&w| parts.part[w] == parts.part[t]) {
                tip_workers.push(t);
            }
        }
        let mut rt = Runtime {
            parts,
            placement: options.placement.clone(),
            transport,
            zenoh,
            part_hosts,
            _presence: presence,
            missed: 0,
            tip_workers,
            control,
            cleanup,
            members,
            tips,
            deadline: options.deadline,
            interrupt: options.interrupt.clone(),
            q: structure.neutral(),
            qdot: vec![0.0; structure.dof()],
            gamma: 0.0,
            task_errors: vec![None; tasks.len()],
            reported_errors: vec![[None; REPORTED_TASKS]; n],
            clamped: Vec::new(),
            tick: 0,
            latencies: super::latency::Latencies::new(),
            per_pcu: vec![(0, 0); n],
            coupled_per_pcu: vec![(0, 0); n],
            fed,
            fault: None,
            closed: false,
            reports: Vec::with_capacity(2 * n),
            heard: vec![false; n],
            layout,
            network,
            _not_send: PhantomData,
        };
        rt.pose_pass()?;
        Ok(rt)
    }

    /// The process id of each worker process (placement `processes:N`), in
    /// part order; empty when the workers are threads of this process.
    pub fn worker_pids(&self) -> Vec<u32> {
        self.members
            .iter()
            .filter_map(|(_, m)| match m {
                Member::Process(c) => Some(c.id()),
                _ => None,
            })
            .collect()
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
        &self.q
    }

    /// Joint velocities of the last tick.
    pub fn velocities(&self) -> &[f64] {
        &self.qdot
    }

    /// The root's γ of the last tick: the optimal cost.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    fn command(&mut self, pcu: usize, cmd: &Command) -> Result<()> {
        Ok(self.control.command(pcu, cmd)?)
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
        let _ = self.control.wait(Duration::ZERO, &mut late);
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
            self.control.wait(left, &mut buf)?;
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
        self.qdot.iter_mut().for_each(|v| *v = 0.0);
        let name = self.name(pcu);
        self.fault = Some((tick, name.clone(), kind));
        let silent = (kind == FaultKind::Timeout).then_some(pcu);
        if let Some((worker, at, state)) = self.lost_worker(silent) {
            // Its first silent PCU: the blamed one if it is there, else the
            // first of its part.
            let first = if self.parts.part.get(pcu) == Some(&worker) {
                pcu
            } else {
                self.parts
                    .part
                    .iter()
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

    /// A worker that died, stopped or fell silent: its part, where it ran,
    /// and its state. `silent`: the PCU a timeout names.
    fn lost_worker(&mut self, silent: Option<usize>) -> Option<(usize, String, String)> {
        let process = self
            .members
            .iter_mut()
            .enumerate()
            .find_map(|(k, (_, m))| match m {
                Member::Process(child) => {
                    lost(child).map(|s| (k, format!("process {}", child.id()), s))
                }
                _ => None,
            });
        if process.is_some() {
            return process;
        }
        let z = self.zenoh.as_ref()?;
        let remote = |k: usize| match self.members.get(k) {
            Some((_, Member::Remote { endpoint })) => Some(format!("zenoh {endpoint}")),
            _ => None,
        };
        let alive = z.alive(Duration::from_millis(300));
        for (k, a) in alive.iter().enumerate() {
            if let (false, Some(at)) = (a, remote(k)) {
                let gone = "is gone from Zenoh (its process ended, or its link was cut)";
                return Some((k, at, gone.into()));
            }
        }
        let k = self.parts.part.get(silent?).copied()?;
        Some((k, remote(k)?, "fell silent".into()))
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
        self.q.copy_from_slice(q);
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
        if self.tips.first() == Some(&0) {
            self.command(0, &begin)?;
        } else {
            self.control.post(0, &begin)?;
        }
        // Every tip's Begin posted, then each worker with tips woken once.
        for i in 0..self.tips.len() {
            let t = self.tips[i];
            if t != 0 {
                self.control.post(t, &begin)?;
            }
        }
        for i in 0..self.tip_workers.len() {
            let t = self.tip_workers[i];
            if t != 0 {
                self.control.wake(t)?;
            }
        }
        let n = self.network.nodes.len();
        let got = self.collect(n, 2 * self.deadline, None, |r| {
            matches!(r.report, Report::Tick(_) | Report::Fault { .. })
                && r.report.tick() == Some(tick)
        })?;
        let took = started.elapsed();
        self.latencies.push(took.as_secs_f64() * 1e6);
        if dt > 0.0 && took.as_secs_f64() > dt {
            self.missed += 1;
        }
        if let Some((pcu, kind)) = blame(&got, &self.network, &self.fed) {
            return self.fail(tick, pcu, kind);
        }
        self.clamped.clear();
        for r in &got {
            let Report::Tick(t) = &r.report else { continue };
            let i = r.pcu as usize;
            self.per_pcu[i] = (t.sent[0], t.sent[1]);
            self.coupled_per_pcu[i] = (t.coupled[0], t.coupled[1]);
            self.reported_errors[i] = t.errors;
            match self.network.nodes[i].kind {
                PcuKind::Joint { joint } => {
                    self.q[joint] = t.q;
                    self.qdot[joint] = t.qdot;
                    if t.clamped {
                        self.clamped.push(joint);
                    }
                }
                PcuKind::Root => self.gamma = t.gamma,
                _ => {}
            }
        }
        for (t, &(node, slot)) in self.layout.task_slot.iter().enumerate() {
            self.task_errors[t] = self.reported_errors[node][slot.min(REPORTED_TASKS - 1)];
        }
        self.clamped.sort_unstable();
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
        Ok(self.qdot.clone())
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
        crate::motion::worst(&self.task_errors)
    }

    /// Per task, its pose error as its PCU reported after the last tick;
    /// `None` for a velocity reference.
    pub fn task_errors(&self) -> &[Option<PoseError>] {
        &self.task_errors
    }

    /// Locks or frees the joint named `joint` (see
    /// [`dpik_core::JointPcu::set_locked`]).
    pub fn set_locked(&mut self, joint: &str, locked: bool) -> Result<()> {
        let node = self.layout.joint_node[self.layout.joint(joint)?];
        self.check_usable()?;
        self.command_and_ack(&[(node, Command::SetLocked(locked))], Self::refused_by)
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
        self.qdot.iter_mut().for_each(|x| *x = 0.0);
        Ok(())
    }

    /// Statistics of the run so far.
    pub fn stats(&self) -> Stats {
        let messages: u64 = self.per_pcu.iter().map(|&(u, d)| u64::from(u + d)).sum();
        let part = &self.parts.part;
        let local = (1..part.len())
            .filter(|&i| {
                self.network.nodes[i]
                    .parent
                    .is_some_and(|p| part[p] == part[i])
            })
            .count();
        // Between two hosts: the workers of one host share its iceoryx2.
        let host = |k: usize| self.part_hosts.get(k).cloned().flatten();
        let over_zenoh = (1..part.len())
            .filter(|&i| {
                self.network.nodes[i]
                    .parent
                    .is_some_and(|p| part[p] != part[i] && host(part[p]) != host(part[i]))
            })
            .count();
        let bytes: u64 = (self.per_pcu.iter().zip(&self.coupled_per_pcu))
            .map(|(&(u, d), &(cu, cd))| {
                let size = |n: u32, s: usize| u64::from(n) * s as u64;
                let (u6, d6) = (u.saturating_sub(cu), d.saturating_sub(cd));
                size(u6, Up::SIZE) + size(d6, Down::SIZE) + size(cu + cd, Coupled::SIZE)
            })
            .sum();
        Stats {
            ticks: self.latencies.count(),
            latency_p50_us: self.latencies.percentile(0.5),
            latency_p99_us: self.latencies.percentile(0.99),
            latency_max_us: self.latencies.max(),
            messages_per_tick: messages,
            bytes_per_tick: bytes,
            messages_per_pcu: self.per_pcu.clone(),
            coupled_per_pcu: self.coupled_per_pcu.clone(),
            coupled_bytes: Coupled::SIZE,
            up_bytes: Up::SIZE,
            down_bytes: Down::SIZE,
            placement: self.placement.clone(),
            workers: self.parts.count,
            transport: self.transport,
            edges_in_memory: local,
            edges_transported: self.network.nodes.len().saturating_sub(1) - local,
            edges_over_zenoh: over_zenoh,
            missed_periods: self.missed,
        }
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
        // One shutdown per worker, to its first PCU.
        for k in 0..self.parts.count {
            if let Some(first) = self.parts.part.iter().position(|&p| p == k) {
                let _ = self.control.command(first, &Command::Shutdown);
            }
        }
        let mut panicked = Vec::new();
        // A worker process that does not end at its shutdown (one that was
        // stopped, say) is killed after twice the deadline.
        let grace = (2 * self.deadline).min(Duration::from_secs(5));
        for (name, m) in self.members.drain(..) {
            if !m.join(grace) {
                panicked.push(name);
            }
        }
        // The handle's ports go before the files they use.
        self.control = Box::new(Closed);
        (self.cleanup)()?;
        if !panicked.is_empty() {
            return Err(Error::Panicked { pcus: panicked });
        }
        Ok(())
    }
}

impl Drive for Runtime {
    fn tick(&mut self, dt: f64) -> Result<()> {
        Runtime::tick(self, dt)
    }

    fn task_errors(&self, out: &mut Vec<Option<PoseError>>) -> Result<()> {
        out.clear();
        out.extend_from_slice(&self.task_errors);
        Ok(())
    }

    fn positions(&self) -> Vec<f64> {
        self.q.clone()
    }

    fn velocities(&self) -> Vec<f64> {
        self.qdot.clone()
    }

    fn gamma(&self) -> f64 {
        self.gamma
    }

    fn clamped(&self) -> Vec<usize> {
        self.clamped.clone()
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
        self.latencies.last()
    }
}

impl Drop for Runtime {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// The actors of every PCU, from their local parameters.
fn actors(params: Vec<Spec>) -> Result<Vec<Pcu>> {
    params.into_iter().map(Spec::build).collect()
}

/// The ports of a closed runtime: every call says so.
struct Closed;

impl ControlPorts for Closed {
    fn command(&mut self, _: usize, _: &Command) -> TResult<()> {
        Err(TransportError::Closed)
    }
    fn post(&mut self, _: usize, _: &Command) -> TResult<()> {
        Err(TransportError::Closed)
    }
    fn wake(&mut self, _: usize) -> TResult<()> {
        Err(TransportError::Closed)
    }
    fn wait(&mut self, _: Duration, _: &mut Vec<FromPcu>) -> TResult<()> {
        Err(TransportError::Closed)
    }
}
