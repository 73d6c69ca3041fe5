//! One PCU actor: a thread that owns one PCU of `dpik-core` and its ports,
//! and only moves messages; the math is the PCU's.

use crate::transport::{Inbound, PcuPorts, TResult, Wiring};
use crate::units::{ActorPcu, Unit};
use dpik_core::message::control::REPORTED_TASKS;
use dpik_core::{
    Command, Down, FaultKind, FromPcu, Injection, PcuId, Report, Status, Task, TickDone, Up,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long an idle actor sleeps between looks at its ports.
const IDLE: Duration = Duration::from_millis(200);

pub(crate) struct Actor<P: PcuPorts> {
    pub unit: ActorPcu,
    pub wiring: Wiring,
    pub ports: P,
    pub deadline: Duration,
    /// Set when the runtime could not start: return at the next wake-up.
    stop: Arc<AtomicBool>,
    ups: Vec<Option<Up>>,
    /// The tick under way: its period, once the handle began it (tips, root).
    dt: Option<f64>,
    since: Option<Instant>,
    sent: [u32; 2],
    injected: Option<Injection>,
    /// Sent this tick, so that a fault is passed on only where not yet.
    up_sent: bool,
    /// The children's messages of the tick, in port order.
    taken: Vec<Up>,
}

impl<P: PcuPorts> Actor<P> {
    pub fn new(
        unit: ActorPcu,
        wiring: Wiring,
        ports: P,
        deadline: Duration,
        stop: Arc<AtomicBool>,
    ) -> Actor<P> {
        let n = wiring.children.len();
        Actor {
            unit,
            wiring,
            ports,
            deadline,
            stop,
            ups: vec![None; n],
            dt: None,
            since: None,
            sent: [0, 0],
            injected: None,
            up_sent: false,
            taken: Vec::with_capacity(n),
        }
    }

    fn id(&self) -> PcuId {
        PcuId(self.wiring.pcu as u32)
    }

    /// Runs until a shutdown command.
    pub fn run(&mut self) -> TResult<()> {
        let mut inbox = Vec::with_capacity(8);
        loop {
            inbox.clear();
            let timeout = match self.since {
                Some(t) => self.deadline.saturating_sub(t.elapsed()),
                None => IDLE,
            };
            self.ports.wait(timeout, &mut inbox)?;
            if self.stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            if self.injected == Some(Injection::Silence) {
                if inbox
                    .iter()
                    .any(|m| matches!(m, Inbound::Command(c) if **c == Command::Shutdown))
                {
                    return Ok(());
                }
                continue;
            }
            if inbox.is_empty() {
                if self.since.is_some_and(|t| t.elapsed() >= self.deadline) {
                    self.time_out()?;
                }
                continue;
            }
            for m in inbox.drain(..) {
                if self.injected == Some(Injection::Panic) {
                    panic!("injected panic in PCU {}", self.wiring.pcu);
                }
                match m {
                    Inbound::Command(c) if *c == Command::Shutdown => return Ok(()),
                    Inbound::Command(c) => self.command(&c)?,
                    Inbound::Up { port, msg } => self.on_up(port, msg)?,
                    Inbound::Down(msg) => self.on_down(msg)?,
                }
            }
        }
    }

    fn start(&mut self) {
        if self.since.is_none() {
            self.since = Some(Instant::now());
            self.sent = [0, 0];
            self.up_sent = false;
        }
    }

    fn report(&mut self, report: Report, wake: bool) -> TResult<()> {
        let pcu = self.wiring.pcu as u32;
        self.ports.report(&FromPcu { pcu, report }, wake)
    }

    /// Applies one command; its acknowledgement or refusal (with the core's
    /// reason) goes to the handle.
    fn command(&mut self, c: &Command) -> TResult<()> {
        let done: Result<(), dpik_core::Error> = match (c, &mut self.unit) {
            (Command::Begin { dt, .. }, _) => {
                self.start();
                self.dt = Some(*dt);
                return self.try_up();
            }
            (Command::PosePass, ActorPcu::Root(r)) => {
                let msg = r.pose_pass();
                let tip = self.wiring.children.is_empty();
                self.report(Report::Pose { tick: msg.tick }, tip)?;
                return self.ports.send_down(&msg);
            }
            (Command::Inject(i), _) => {
                self.injected = Some(*i);
                Ok(())
            }
            (Command::SetPosition(q), ActorPcu::Unit(Unit::Joint(j))) => j.set_position(*q),
            (Command::SetLocked(locked), ActorPcu::Unit(Unit::Joint(j))) => {
                j.set_locked(*locked);
                Ok(())
            }
            (Command::Halt, ActorPcu::Unit(Unit::Joint(j))) => {
                j.halt();
                Ok(())
            }
            (Command::Halt, _) => Ok(()),
            (Command::SetVelocity { slot, theta, rows }, unit) => {
                task_mut(unit, *slot).and_then(|t| t.set_velocity_rows(theta, *rows as usize))
            }
            (Command::SetReference { slot, reference }, unit) => {
                task_mut(unit, *slot).and_then(|t| t.set_reference(*reference))
            }
            // A position for a Y node, a pose pass for a joint, …
            _ => Err(dpik_core::Error::WrongPcu),
        };
        let report = match done {
            Ok(()) => match &self.unit {
                ActorPcu::Unit(Unit::Joint(j)) => Report::Ack {
                    q: j.q(),
                    qdot: j.qdot(),
                },
                _ => Report::Ack { q: 0.0, qdot: 0.0 },
            },
            Err(e) => Report::Refused(e),
        };
        self.report(report, true)
    }

    fn on_up(&mut self, port: usize, msg: Up) -> TResult<()> {
        self.start();
        if let Some(slot) = self.ups.get_mut(port) {
            *slot = Some(msg);
        }
        self.try_up()
    }

    /// The up pass, once every child has spoken (and, at a tip or the root,
    /// once the handle began the tick).
    fn try_up(&mut self) -> TResult<()> {
        if self.ups.iter().any(Option::is_none) || self.since.is_none() {
            return Ok(());
        }
        let needs_begin = self.ups.is_empty() || matches!(self.unit, ActorPcu::Root(_));
        if needs_begin && self.dt.is_none() {
            return Ok(());
        }
        // Into a buffer kept across ticks: no allocation per tick.
        self.taken.clear();
        self.taken
            .extend(self.ups.iter_mut().filter_map(Option::take));
        let ups = &self.taken;
        let mut out = ups.first().copied().unwrap_or(Up::fault(0, Status::OK));
        match &mut self.unit {
            ActorPcu::Unit(Unit::Joint(j)) => j.up(&mut out, !ups.is_empty()),
            ActorPcu::Unit(Unit::Y(y)) => y.up(&mut out, ups[1..].iter()),
            ActorPcu::Root(r) => {
                let status = r.up(ups.iter());
                let msg = r.down(self.dt.unwrap_or(0.0));
                self.sent[1] += self.wiring.children.len() as u32;
                let mut done = TickDone::new(msg.tick, status);
                done.gamma = r.gamma();
                done.sent = self.sent;
                self.finish();
                // Report first: the tips' reports then come last, and wake the handle.
                let wake = self.wiring.children.is_empty() || status.is_fault();
                self.report(Report::Tick(done), wake)?;
                return self.ports.send_down(&msg);
            }
        }
        if self.injected == Some(Injection::NonFinite) {
            out.quadratic.gamma = f64::NAN;
            self.injected = None;
        }
        self.ports.send_up(&out)?;
        self.sent[0] += 1;
        self.up_sent = true;
        Ok(())
    }

    fn on_down(&mut self, mut msg: Down) -> TResult<()> {
        let pose_only = msg.status.is_pose_only();
        if !pose_only {
            self.start();
        }
        let ActorPcu::Unit(unit) = &mut self.unit else {
            return Ok(());
        };
        unit.down(&mut msg);
        let tip = self.wiring.children.is_empty();
        if pose_only {
            self.report(Report::Pose { tick: msg.tick }, tip)?;
            return self.ports.send_down(&msg);
        }
        self.sent[1] += self.wiring.children.len() as u32;
        let mut done = TickDone::new(msg.tick, msg.status);
        done.sent = self.sent;
        if let Some(j) = unit.joint() {
            done.q = j.q();
            done.qdot = j.qdot();
            done.clamped = j.clamped();
        }
        let pose = *unit.pose();
        for (i, t) in unit.tasks().iter().enumerate() {
            if let Some(e) = t.pose_error_norms(&pose) {
                let slot = &mut done.errors[i.min(REPORTED_TASKS - 1)];
                // The last slot holds the largest of the rest.
                *slot = Some(slot.map_or(e, |s| s.max(e)));
            }
        }
        self.finish();
        // Report first, then pass on: the tips' reports come last and wake the handle.
        self.report(Report::Tick(done), tip || msg.status.is_fault())?;
        self.ports.send_down(&msg)
    }

    fn finish(&mut self) {
        self.since = None;
        self.dt = None;
    }

    /// A neighbour's message did not come within the deadline: name it, pass
    /// the fault both ways where not yet sent, command zero velocity.
    fn time_out(&mut self) -> TResult<()> {
        let silent = match self.ups.iter().position(Option::is_none) {
            Some(port) if !self.up_sent => self.wiring.children[port],
            _ => self.wiring.parent.unwrap_or(self.wiring.pcu),
        };
        let status = Status::fault(FaultKind::Timeout, PcuId(silent as u32));
        self.fail(status)
    }

    /// Passes `status` on to the neighbours that still wait for this PCU, stops
    /// the joint, and reports.
    pub fn fail(&mut self, status: Status) -> TResult<()> {
        let tick = self.current_tick();
        if !self.up_sent && self.wiring.parent.is_some() {
            self.ports.send_up(&Up::fault(tick, status))?;
        }
        let mut pose = dpik_core::Pose::identity();
        if let ActorPcu::Unit(Unit::Joint(j)) = &mut self.unit {
            j.halt();
            pose = *j.pose();
        }
        let down = Down::new(tick, status, 0.0, &pose, &dpik_core::Twist::zeros());
        self.ports.send_down(&down)?;
        for u in &mut self.ups {
            *u = None;
        }
        self.finish();
        self.report(Report::Fault { tick, status }, true)
    }

    fn current_tick(&self) -> u64 {
        1 + match &self.unit {
            ActorPcu::Root(r) => r.tick(),
            ActorPcu::Unit(u) => u.tick(),
        }
    }

    /// The fault that a panic of this actor raises.
    pub fn panicked(&self) -> Status {
        Status::fault(FaultKind::Panicked, self.id())
    }
}

fn task_mut(unit: &mut ActorPcu, slot: u32) -> Result<&mut Task, dpik_core::Error> {
    match unit {
        ActorPcu::Root(p) => p.task_mut(slot as usize),
        ActorPcu::Unit(u) => u.task_mut(slot as usize),
    }
}
