//! One PCU actor: it owns one PCU of `dpik-core` and only moves its
//! messages; the math is the PCU's. Where it runs (its own thread, or a
//! worker with other actors) is the worker's business: the actor hands what
//! it sends to an [`Outbox`].

use crate::transport::{Inbound, TResult, Wiring};
use crate::units::{ActorPcu, Unit};
use dpik_core::message::control::REPORTED_TASKS;
use dpik_core::{
    Command, Down, FaultKind, FromPcu, Injection, PcuId, Report, Status, Task, TickDone, Up,
};
use std::time::{Duration, Instant};

/// Where an actor's messages go: its neighbours (in the same worker or
/// through the transport) and the handle.
pub(crate) trait Outbox {
    /// The up message of the PCU of `from`, to its parent.
    fn up(&mut self, from: &Wiring, msg: &Up) -> TResult<()>;
    /// The down message of the PCU of `from`, to every child.
    fn down(&mut self, from: &Wiring, msg: &Down) -> TResult<()>;
    /// A report to the handle; `wake`: it is one the handle waits for last.
    fn report(&mut self, report: &FromPcu, wake: bool) -> TResult<()>;
}

pub(crate) struct Actor {
    pub unit: ActorPcu,
    pub wiring: Wiring,
    pub deadline: Duration,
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

impl Actor {
    pub fn new(unit: ActorPcu, wiring: Wiring, deadline: Duration) -> Actor {
        let n = wiring.children.len();
        Actor {
            unit,
            wiring,
            deadline,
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

    /// When this actor's tick began, if one is under way.
    pub fn since(&self) -> Option<Instant> {
        self.since
    }

    /// Takes one message. Once silenced, it takes none.
    pub fn take(&mut self, m: Inbound, out: &mut impl Outbox) -> TResult<()> {
        match self.injected {
            Some(Injection::Silence) => return Ok(()),
            Some(Injection::Panic) => panic!("injected panic in PCU {}", self.wiring.pcu),
            _ => {}
        }
        match m {
            Inbound::Command(c) => self.command(&c, out),
            Inbound::Up { port, msg } => self.on_up(port, msg, out),
            Inbound::Down(msg) => self.on_down(msg, out),
        }
    }

    /// Raises a timeout fault if a neighbour's message is overdue at `now`.
    pub fn check_deadline(&mut self, now: Instant, out: &mut impl Outbox) -> TResult<()> {
        if self.injected == Some(Injection::Silence) {
            return Ok(());
        }
        match self.since {
            Some(t) if now.saturating_duration_since(t) >= self.deadline => self.time_out(out),
            _ => Ok(()),
        }
    }

    fn start(&mut self) {
        if self.since.is_none() {
            self.since = Some(Instant::now());
            self.sent = [0, 0];
            self.up_sent = false;
        }
    }

    fn report(&self, report: Report, wake: bool, out: &mut impl Outbox) -> TResult<()> {
        let pcu = self.wiring.pcu as u32;
        out.report(&FromPcu { pcu, report }, wake)
    }

    /// Applies one command; its acknowledgement or refusal (with the core's
    /// reason) goes to the handle.
    fn command(&mut self, c: &Command, out: &mut impl Outbox) -> TResult<()> {
        let done: Result<(), dpik_core::Error> = match (c, &mut self.unit) {
            (Command::Begin { dt, .. }, _) => {
                self.start();
                self.dt = Some(*dt);
                return self.try_up(out);
            }
            (Command::PosePass { tick }, ActorPcu::Root(r)) => {
                let msg = r.pose_pass(*tick);
                let tip = self.wiring.children.is_empty();
                self.report(Report::Pose { tick: msg.tick }, tip, out)?;
                return out.down(&self.wiring, &msg);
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
        self.report(report, true, out)
    }

    fn on_up(&mut self, port: usize, msg: Up, out: &mut impl Outbox) -> TResult<()> {
        self.start();
        if let Some(slot) = self.ups.get_mut(port) {
            *slot = Some(msg);
        }
        self.try_up(out)
    }

    /// The up pass, once every child has spoken (and, at a tip or the root,
    /// once the handle began the tick).
    fn try_up(&mut self, out: &mut impl Outbox) -> TResult<()> {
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
        let mut up = ups.first().copied().unwrap_or(Up::fault(0, Status::OK));
        match &mut self.unit {
            ActorPcu::Unit(Unit::Joint(j)) => j.up(&mut up, !ups.is_empty()),
            ActorPcu::Unit(Unit::Y(y)) => y.up(&mut up, ups[1..].iter()),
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
                self.report(Report::Tick(done), wake, out)?;
                return out.down(&self.wiring, &msg);
            }
        }
        if self.injected == Some(Injection::NonFinite) {
            up.poison();
            self.injected = None;
        }
        out.up(&self.wiring, &up)?;
        self.sent[0] += 1;
        self.up_sent = true;
        Ok(())
    }

    fn on_down(&mut self, mut msg: Down, out: &mut impl Outbox) -> TResult<()> {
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
            self.report(Report::Pose { tick: msg.tick }, tip, out)?;
            return out.down(&self.wiring, &msg);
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
        self.report(Report::Tick(done), tip || msg.status.is_fault(), out)?;
        out.down(&self.wiring, &msg)
    }

    fn finish(&mut self) {
        self.since = None;
        self.dt = None;
    }

    /// A neighbour's message did not come within the deadline: name it, pass
    /// the fault both ways where not yet sent, command zero velocity.
    fn time_out(&mut self, out: &mut impl Outbox) -> TResult<()> {
        let silent = match self.ups.iter().position(Option::is_none) {
            Some(port) if !self.up_sent => self.wiring.children[port],
            _ => self.wiring.parent.unwrap_or(self.wiring.pcu),
        };
        let status = Status::fault(FaultKind::Timeout, PcuId(silent as u32));
        self.fail(status, out)
    }

    /// Passes `status` on to the neighbours that still wait for this PCU, stops
    /// the joint, and reports.
    pub fn fail(&mut self, status: Status, out: &mut impl Outbox) -> TResult<()> {
        let tick = self.current_tick();
        if !self.up_sent && self.wiring.parent.is_some() {
            out.up(&self.wiring, &Up::fault(tick, status))?;
        }
        let mut pose = dpik_core::Pose::identity();
        if let ActorPcu::Unit(Unit::Joint(j)) = &mut self.unit {
            j.halt();
            pose = *j.pose();
        }
        let down = Down::new(tick, status, 0.0, &pose, &dpik_core::Twist::zeros());
        out.down(&self.wiring, &down)?;
        for u in &mut self.ups {
            *u = None;
        }
        self.finish();
        self.report(Report::Fault { tick, status }, true, out)
    }

    fn current_tick(&self) -> u64 {
        1 + match &self.unit {
            ActorPcu::Root(r) => r.tick(),
            ActorPcu::Unit(u) => u.tick(),
        }
    }

    /// The fault that a panic of this actor raises. The actor takes no
    /// message after it.
    pub fn panicked(&mut self) -> Status {
        self.injected = Some(Injection::Silence);
        Status::fault(FaultKind::Panicked, self.id())
    }
}

fn task_mut(unit: &mut ActorPcu, slot: u32) -> Result<&mut Task, dpik_core::Error> {
    match unit {
        ActorPcu::Root(p) => p.task_mut(slot as usize),
        ActorPcu::Unit(u) => u.task_mut(slot as usize),
    }
}
