//! The actor runtime: one thread per PCU (joint PCUs, Y nodes, the root), each
//! seeing only its own parameters and its ports, exchanging the fixed-size
//! `Up` and `Down` messages over a [`Transport`](crate::transport) — iceoryx2
//! shared memory by default, in-process channels as the baseline. Every tick
//! runs the very PCU code of `dpik-core` in the very order of the
//! [`Sequential`](crate::Sequential) executor, so its results are the same,
//! bit for bit.

mod actor;
pub mod control;

pub use actor::Injection;

use crate::error::{Error, Result};
use crate::motion::Drive;
use crate::sequential::Damping;
use crate::sequential::Unit;
use crate::structure::{Network, PcuKind, Structure};
use crate::tasks::TaskSpec;
use crate::transport::iceoryx2::Iceoryx2;
use crate::transport::inproc::InProcess;
use crate::transport::{ControlPorts, Transport, TransportError, Wiring};
use actor::Actor;
use control::{Command, CommandKind, Report, ReportKind, REPORTED_TASKS};
use dpik_core::{Down, FaultKind, Reference, Task, Up};
use std::marker::PhantomData;
use std::sync::{Arc, Barrier};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Which transport carries the PCUs' messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransportKind {
    /// iceoryx2 inter-process shared-memory services (the default).
    Iceoryx2,
    /// Plain in-process channels.
    InProcess,
}

impl std::str::FromStr for TransportKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "iceoryx2" => Ok(TransportKind::Iceoryx2),
            "inproc" => Ok(TransportKind::InProcess),
            other => Err(format!(
                "unknown transport '{other}': use iceoryx2, inproc (or sequential for the demo)"
            )),
        }
    }
}

/// How a runtime runs.
#[derive(Clone, Debug)]
pub struct Options {
    /// The transport.
    pub transport: TransportKind,
    /// How long a PCU waits for a neighbour's message once its tick began
    /// before it raises a timeout fault. The handle gives a tick twice that.
    pub deadline: Duration,
    /// Pin PCU `i`'s thread to CPU `cpus[i % cpus.len()]` (None: the kernel
    /// places them). A tick along a chain is sequential: one CPU for all
    /// avoids cross-CPU wake-ups.
    pub cpus: Option<Vec<usize>>,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            transport: TransportKind::Iceoryx2,
            deadline: Duration::from_millis(500),
            cpus: None,
        }
    }
}

/// Per-run statistics.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    /// Ticks completed.
    pub ticks: u64,
    /// Tick latency percentiles over the run (µs): from the handle's start of
    /// the tick to the last PCU's report.
    pub latency_p50_us: f64,
    /// 99th percentile (µs).
    pub latency_p99_us: f64,
    /// Largest (µs).
    pub latency_max_us: f64,
    /// Messages sent per tick, all PCUs (the same every tick).
    pub messages_per_tick: u64,
    /// Bytes sent per tick, all PCUs.
    pub bytes_per_tick: u64,
    /// Per PCU (network order), messages sent per tick: (up, down).
    pub messages_per_pcu: Vec<(u32, u32)>,
    /// Up message size (bytes).
    pub up_bytes: usize,
    /// Down message size (bytes).
    pub down_bytes: usize,
}

type Cleanup = Box<dyn Fn() -> std::result::Result<(), TransportError>>;

/// A running network of PCU actors. Its handle lives in the thread that
/// built it (shared-memory ports do not move between threads).
pub struct Runtime {
    control: Box<dyn ControlPorts>,
    cleanup: Cleanup,
    threads: Vec<(String, JoinHandle<()>)>,
    network: Network,
    joint_node: Vec<usize>,
    joint_names: Vec<String>,
    task_slot: Vec<(usize, usize)>,
    task_links: Vec<String>,
    task_rows: Vec<usize>,
    tips: Vec<usize>,
    deadline: Duration,
    q: Vec<f64>,
    qdot: Vec<f64>,
    gamma: f64,
    /// Per task, (orientation, position) error after the last tick.
    task_errors: Vec<Option<(f64, f64)>>,
    /// Per PCU, the task errors of its last report.
    reported_errors: Vec<[[f64; 2]; REPORTED_TASKS]>,
    /// Joints that clamped in the last tick.
    clamped: Vec<usize>,
    tick: u64,
    latencies: Vec<f64>,
    per_pcu: Vec<(u32, u32)>,
    fault: Option<(u64, String, FaultKind)>,
    closed: bool,
    reports: Vec<Report>,
    _not_send: PhantomData<*const ()>,
}

fn transport_error(e: TransportError) -> Error {
    Error::Transport(e.0)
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
        let network = structure.network();
        let n = network.nodes.len();
        let wirings = Wiring::of(&network);
        let units: Vec<Unit> = crate::sequential::build_units(structure, tasks, damping, &network)?;
        let task_slot = network.task_slots(structure, tasks)?;
        let joint_node = network.joint_nodes(structure.dof());
        let (control, cleanup, threads) = match options.transport {
            TransportKind::Iceoryx2 => {
                let t = Arc::new(Iceoryx2::new(&wirings).map_err(transport_error)?);
                spawn(t, &network, wirings, units, &options)?
            }
            TransportKind::InProcess => spawn(
                Arc::new(InProcess::new(n)),
                &network,
                wirings,
                units,
                &options,
            )?,
        };
        let tips = (0..n)
            .filter(|&i| network.nodes[i].children.is_empty())
            .collect();
        let mut rt = Runtime {
            control,
            cleanup,
            threads,
            joint_names: structure
                .joint_names()
                .iter()
                .map(|s| s.to_string())
                .collect(),
            joint_node,
            task_slot,
            task_links: tasks.iter().map(|t| t.link.clone()).collect(),
            task_rows: tasks.iter().map(|t| t.task.rows()).collect(),
            tips,
            deadline: options.deadline,
            q: structure.neutral(),
            qdot: vec![0.0; structure.dof()],
            gamma: 0.0,
            task_errors: vec![None; tasks.len()],
            reported_errors: vec![[[f64::NAN; 2]; REPORTED_TASKS]; n],
            clamped: Vec::new(),
            tick: 0,
            latencies: Vec::new(),
            per_pcu: vec![(0, 0); n],
            fault: None,
            closed: false,
            reports: Vec::with_capacity(2 * n),
            network,
            _not_send: PhantomData,
        };
        rt.pose_pass()?;
        Ok(rt)
    }

    /// The PCU network.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Degrees of freedom.
    pub fn dof(&self) -> usize {
        self.joint_node.len()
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
        self.control.command(pcu, cmd).map_err(transport_error)
    }

    fn check_usable(&self) -> Result<()> {
        if self.closed {
            return Err(Error::Closed);
        }
        if let Some((tick, pcu, kind)) = &self.fault {
            return Err(Error::Fault {
                tick: *tick,
                pcu: pcu.clone(),
                kind: *kind,
            });
        }
        Ok(())
    }

    /// Waits until `expected` reports accepted by `want` came, or `timeout`
    /// passed; returns those that came.
    fn collect(
        &mut self,
        expected: usize,
        timeout: Duration,
        want: impl Fn(&Report) -> bool,
    ) -> Result<Vec<Report>> {
        let until = Instant::now() + timeout;
        let mut got: Vec<Report> = Vec::with_capacity(expected);
        while got.len() < expected {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            self.reports.clear();
            let mut buf = std::mem::take(&mut self.reports);
            self.control.wait(left, &mut buf).map_err(transport_error)?;
            got.extend(buf.iter().filter(|r| want(r)).copied());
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
    /// or a silence is an error naming the PCU.
    fn command_and_ack(&mut self, cmds: Vec<(usize, Command)>) -> Result<()> {
        let expected = cmds.len();
        for (pcu, c) in &cmds {
            self.command(*pcu, c)?;
        }
        let got = self.collect(expected, 2 * self.deadline, |r| {
            r.is(ReportKind::Ack) || r.is(ReportKind::Refused)
        })?;
        if let Some(r) = got.iter().find(|r| r.is(ReportKind::Refused)) {
            return Err(Error::Refused {
                pcu: self.name(r.pcu as usize),
            });
        }
        if got.len() < expected {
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

    fn fail<T>(&mut self, tick: u64, pcu: usize, kind: FaultKind) -> Result<T> {
        // Every joint commanded zero velocity (ALGORITHM.md §5, faults).
        self.qdot.iter_mut().for_each(|v| *v = 0.0);
        let name = self.name(pcu);
        self.fault = Some((tick, name.clone(), kind));
        Err(Error::Fault {
            tick,
            pcu: name,
            kind,
        })
    }

    fn pose_pass(&mut self) -> Result<()> {
        self.command(0, &Command::new(CommandKind::PosePass))?;
        let n = self.network.nodes.len();
        let got = self.collect(n, 2 * self.deadline, |r| r.is(ReportKind::Pose))?;
        match blame(&got, &self.network) {
            Some((pcu, kind)) => self.fail(self.tick, pcu, kind),
            None => Ok(()),
        }
    }

    /// Sets every joint's position (the order of `q`) and sends the poses down.
    pub fn set_positions(&mut self, q: &[f64]) -> Result<()> {
        self.check_usable()?;
        crate::structure::check_positions(self.dof(), |j| self.joint_names[j].clone(), q)?;
        let cmds = q
            .iter()
            .enumerate()
            .map(|(j, &x)| {
                (
                    self.joint_node[j],
                    Command::with(CommandKind::SetPosition, x),
                )
            })
            .collect();
        self.command_and_ack(cmds)?;
        self.q.copy_from_slice(q);
        self.pose_pass()
    }

    /// Delivers task `index`'s reference to the PCU that owns the task.
    pub fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        self.check_usable()?;
        let count = self.task_slot.len();
        let &(node, slot) = self
            .task_slot
            .get(index)
            .ok_or(Error::NoSuchTask { index, count })?;
        // Checked here, so that a bad value names the task.
        let mut probe = Task::of(dpik_core::TaskKind::Pose);
        probe
            .set_reference(reference)
            .map_err(|source| Error::Task {
                index,
                link: self.task_links[index].clone(),
                source,
            })?;
        let cmds = Command::reference(slot, &reference)
            .into_iter()
            .map(|c| (node, c))
            .collect();
        self.command_and_ack(cmds)
    }

    /// Task `index`'s desired velocity `θ̄` (its rows; angular-first, world axes).
    pub fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        let count = self.task_slot.len();
        if index >= count {
            return Err(Error::NoSuchTask { index, count });
        }
        let rows = self.task_rows[index];
        let refused = |source| Error::Task {
            index,
            link: self.task_links[index].clone(),
            source,
        };
        if theta.len() != rows {
            return Err(refused(dpik_core::Error::TargetRows {
                expected: rows,
                got: theta.len(),
            }));
        }
        if theta.iter().any(|x| !x.is_finite()) {
            return Err(refused(dpik_core::Error::NonFinite { what: "target" }));
        }
        let mut v = dpik_core::Twist::zeros();
        v.as_mut_slice()[..rows].copy_from_slice(theta);
        self.set_reference(index, Reference::Velocity(v))
    }

    /// One distributed tick of period `dt` (s; 0: velocity only, no
    /// integration). Returns after every PCU reported, or with the fault that
    /// one raised (every joint then commands zero velocity).
    pub fn tick(&mut self, dt: f64) -> Result<()> {
        self.check_usable()?;
        if !dt.is_finite() || dt < 0.0 {
            return Err(Error::Value {
                what: "tick period dt (s), finite and >= 0",
                value: dt,
            });
        }
        self.tick += 1;
        let tick = self.tick;
        let started = Instant::now();
        let mut begin = Command::with(CommandKind::Begin, dt);
        begin.tick = tick;
        // The root needs the period only when its children's messages have
        // come, and they wake it: posted first, without a wake-up of its own
        // (a whole hop on one CPU). A root with no child is a tip.
        if self.network.nodes[0].children.is_empty() {
            self.command(0, &begin)?;
        } else {
            self.control.post(0, &begin).map_err(transport_error)?;
        }
        for i in 0..self.tips.len() {
            let t = self.tips[i];
            if t != 0 {
                self.command(t, &begin)?;
            }
        }
        let n = self.network.nodes.len();
        let got = self.collect(n, 2 * self.deadline, |r| {
            r.tick == tick && (r.is(ReportKind::Tick) || r.is(ReportKind::Fault))
        })?;
        self.latencies.push(started.elapsed().as_secs_f64() * 1e6);
        if let Some((pcu, kind)) = blame(&got, &self.network) {
            return self.fail(tick, pcu, kind);
        }
        self.clamped.clear();
        for r in &got {
            let i = r.pcu as usize;
            self.per_pcu[i] = (r.sent[0], r.sent[1]);
            self.reported_errors[i] = r.errors;
            match self.network.nodes[i].kind {
                PcuKind::Joint { joint } => {
                    self.q[joint] = r.q;
                    self.qdot[joint] = r.qdot;
                    if r.clamped != 0 {
                        self.clamped.push(joint);
                    }
                }
                PcuKind::Root => self.gamma = r.gamma,
                PcuKind::YNode { .. } => {}
            }
        }
        for (t, &(node, slot)) in self.task_slot.iter().enumerate() {
            let e = self.reported_errors[node][slot.min(REPORTED_TASKS - 1)];
            self.task_errors[t] = (!e[0].is_nan()).then_some((e[0], e[1]));
        }
        self.clamped.sort_unstable();
        Ok(())
    }

    /// Sets the velocity targets of every task (one slice per task) and runs
    /// one tick without integration: returns q̇.
    pub fn step_velocity(&mut self, targets: &[&[f64]]) -> Result<Vec<f64>> {
        if targets.len() != self.task_slot.len() {
            return Err(Error::Dimension {
                what: "targets (one per task)",
                expected: self.task_slot.len(),
                got: targets.len(),
            });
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

    /// The largest (orientation, position) pose error over the pose tasks,
    /// as the PCUs reported after the last tick.
    pub fn pose_error(&self) -> (f64, f64) {
        crate::motion::worst(&self.task_errors)
    }

    /// Per task, (orientation error in rad, position error in m) as its PCU
    /// reported after the last tick; `None` for a velocity reference.
    pub fn task_errors(&self) -> &[Option<(f64, f64)>] {
        &self.task_errors
    }

    /// Locks or frees a joint by name (see [`dpik_core::JointPcu::set_locked`]).
    pub fn set_locked(&mut self, joint: &str, locked: bool) -> Result<()> {
        self.check_usable()?;
        let j = self
            .joint_names
            .iter()
            .position(|n| n == joint)
            .ok_or_else(|| Error::NoSuchJoint {
                joint: joint.to_string(),
                known: self.joint_names.join(", "),
            })?;
        self.command_and_ack(vec![(
            self.joint_node[j],
            Command::with(CommandKind::SetLocked, if locked { 1.0 } else { 0.0 }),
        )])
    }

    /// Every joint commands zero velocity.
    pub fn stop(&mut self) -> Result<()> {
        if self.closed {
            return Err(Error::Closed);
        }
        let cmds = self
            .joint_node
            .iter()
            .map(|&n| (n, Command::new(CommandKind::Halt)))
            .collect();
        self.command_and_ack(cmds)?;
        self.qdot.iter_mut().for_each(|x| *x = 0.0);
        Ok(())
    }

    /// Statistics of the run so far.
    pub fn stats(&self) -> Stats {
        let mut l = self.latencies.clone();
        l.sort_by(f64::total_cmp);
        let pct = |p: f64| {
            if l.is_empty() {
                0.0
            } else {
                l[((l.len() - 1) as f64 * p).round() as usize]
            }
        };
        let messages: u64 = self.per_pcu.iter().map(|&(u, d)| u64::from(u + d)).sum();
        let bytes: u64 = self
            .per_pcu
            .iter()
            .map(|&(u, d)| u64::from(u) * Up::SIZE as u64 + u64::from(d) * Down::SIZE as u64)
            .sum();
        Stats {
            ticks: self.latencies.len() as u64,
            latency_p50_us: pct(0.5),
            latency_p99_us: pct(0.99),
            latency_max_us: l.last().copied().unwrap_or(0.0),
            messages_per_tick: messages,
            bytes_per_tick: bytes,
            messages_per_pcu: self.per_pcu.clone(),
            up_bytes: Up::SIZE,
            down_bytes: Down::SIZE,
        }
    }

    /// Test hook: injects a fault into one PCU's actor.
    #[doc(hidden)]
    pub fn inject(&mut self, pcu: &str, what: Injection) -> Result<()> {
        let i = self
            .network
            .nodes
            .iter()
            .position(|n| n.name == pcu)
            .ok_or_else(|| Error::NoSuchJoint {
                joint: pcu.to_string(),
                known: String::new(),
            })?;
        let mut c = Command::new(CommandKind::Halt);
        c.kind = actor::INJECT;
        c.slot = what as u32;
        self.command_and_ack(vec![(i, c)])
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
        for i in 0..self.network.nodes.len() {
            let _ = self
                .control
                .command(i, &Command::new(CommandKind::Shutdown));
        }
        let mut panicked = Vec::new();
        for (name, t) in self.threads.drain(..) {
            if t.join().is_err() {
                panicked.push(name);
            }
        }
        // The handle's ports go before the files they use.
        self.control = Box::new(Closed);
        (self.cleanup)().map_err(transport_error)?;
        if !panicked.is_empty() {
            return Err(Error::Transport(format!(
                "threads of PCUs {panicked:?} ended in a panic"
            )));
        }
        Ok(())
    }
}

impl Drive for Runtime {
    fn tick(&mut self, dt: f64) -> Result<()> {
        Runtime::tick(self, dt)
    }

    fn task_errors(&self, out: &mut Vec<Option<(f64, f64)>>) -> Result<()> {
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

    fn stop(&mut self) -> Result<()> {
        Runtime::stop(self)
    }

    fn latency_us(&self) -> Option<f64> {
        self.latencies.last().copied()
    }
}

impl Drop for Runtime {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

struct Closed;
impl ControlPorts for Closed {
    fn command(&mut self, _: usize, _: &Command) -> crate::transport::TResult<()> {
        Err(TransportError("runtime closed".into()))
    }
    fn post(&mut self, _: usize, _: &Command) -> crate::transport::TResult<()> {
        Err(TransportError("runtime closed".into()))
    }
    fn wait(&mut self, _: Duration, _: &mut Vec<Report>) -> crate::transport::TResult<()> {
        Err(TransportError("runtime closed".into()))
    }
}

type Spawned = (
    Box<dyn ControlPorts>,
    Cleanup,
    Vec<(String, JoinHandle<()>)>,
);

fn spawn<T: Transport>(
    t: Arc<T>,
    network: &Network,
    wirings: Vec<Wiring>,
    units: Vec<Unit>,
    options: &Options,
) -> Result<Spawned> {
    let n = wirings.len();
    let barrier = Arc::new(Barrier::new(n + 1));
    let (err_tx, err_rx) = std::sync::mpsc::channel::<String>();
    let mut threads = Vec::with_capacity(n);
    for (w, unit) in wirings.into_iter().zip(units) {
        let (t, barrier, err_tx) = (t.clone(), barrier.clone(), err_tx.clone());
        let name = network.nodes[w.pcu].name.clone();
        let deadline = options.deadline;
        let cpu = options
            .cpus
            .as_ref()
            .filter(|c| !c.is_empty())
            .map(|c| c[w.pcu % c.len()]);
        let handle = std::thread::Builder::new()
            .name(format!("pcu-{}", w.pcu))
            .stack_size(1 << 20)
            .spawn(move || {
                if let Some(cpu) = cpu {
                    pin_to(cpu);
                }
                let ports = t.pcu_ports(&w);
                if let Err(e) = &ports {
                    let _ = err_tx.send(format!("PCU {}: {}", w.pcu, e.0));
                }
                barrier.wait();
                let Ok(ports) = ports else { return };
                let mut actor = Actor::new(unit, w, ports, deadline);
                let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| actor.run()));
                if run.is_err() {
                    let status = actor.panicked();
                    let _ = actor.fail(status);
                }
            })
            .map_err(|e| {
                Error::Transport(format!("cannot start the thread of PCU '{name}': {e}"))
            })?;
        threads.push((name, handle));
    }
    let control = t.control_ports(n);
    barrier.wait();
    drop(err_tx);
    let errors: Vec<String> = err_rx.try_iter().collect();
    let cleanup_t = t.clone();
    let cleanup: Cleanup = Box::new(move || cleanup_t.cleanup());
    let control = match (control, errors.is_empty()) {
        (Ok(c), true) => c,
        (c, _) => {
            // Stop what started, then report.
            if let Ok(mut c) = c {
                for i in 0..n {
                    let _ = c.command(i, &Command::new(CommandKind::Shutdown));
                }
            }
            for (_, h) in threads {
                let _ = h.join();
            }
            let _ = cleanup();
            return Err(Error::Transport(errors.join("; ")));
        }
    };
    Ok((Box::new(control), cleanup, threads))
}

/// The cause of a failed tick, from the reports that came: a fault a PCU
/// raised itself (panic, non-finite or mistimed message) first; else a PCU
/// that a neighbour named as silent and that did not report; else the first
/// PCU that did not report though all its children did (timeouts cascade, so
/// the first one to arrive is not the cause; a PCU whose children all fell
/// silent, such as a root whose only child died, never began the tick and is
/// not the cause either). None if the tick is complete and clean.
fn blame(got: &[Report], network: &Network) -> Option<(usize, FaultKind)> {
    let n = network.nodes.len();
    let reported = |i: usize| got.iter().any(|r| r.pcu as usize == i);
    let faults: Vec<(FaultKind, usize)> = got
        .iter()
        .filter_map(|r| r.status.fault_kind())
        .map(|(k, p)| (k, p.0 as usize))
        .collect();
    if let Some(&(k, p)) = faults.iter().find(|(k, _)| *k != FaultKind::Timeout) {
        return Some((p, k));
    }
    if let Some(&(k, p)) = faults.iter().find(|(_, p)| !reported(*p)) {
        return Some((p, k));
    }
    let silent = |i: usize| {
        let children = &network.nodes[i].children;
        !reported(i) && children.iter().all(|&c| reported(c))
    };
    if let Some(p) = (0..n).find(|&i| silent(i)) {
        return Some((p, FaultKind::Timeout));
    }
    faults.first().map(|&(k, p)| (p, k))
}

fn pin_to(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}
