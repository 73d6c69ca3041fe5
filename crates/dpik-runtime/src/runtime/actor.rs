//! One PCU actor: a thread that owns one PCU of `dpik-core` and its ports,
//! and only moves messages; the math is the PCU's.

use super::control::{Assembler, Command, CommandKind, Report, ReportKind, REPORTED_TASKS};
use crate::sequential::Unit;
use crate::transport::{Inbound, PcuPorts, TResult, Wiring};
use dpik_core::{Down, FaultKind, PcuId, Status, Task, Up};
use std::time::{Duration, Instant};

/// Faults a test can inject into one actor (fault-injection hooks).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Injection {
    /// The actor panics at its next message.
    Panic = 1,
    /// The actor stops answering (a dead link).
    Silence = 2,
    /// The actor's next up message carries NaN.
    NonFinite = 3,
}

/// The command that carries an [`Injection`] (not part of the public protocol).
pub(crate) const INJECT: u32 = 100;

/// How long an idle actor sleeps between looks at its ports.
const IDLE: Duration = Duration::from_millis(200);

pub(crate) struct Actor<P: PcuPorts> {
    pub unit: Unit,
    pub wiring: Wiring,
    pub ports: P,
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
    /// Reference commands that come in several parts (trajectories).
    references: Assembler,
}

impl<P: PcuPorts> Actor<P> {
    pub fn new(unit: Unit, wiring: Wiring, ports: P, deadline: Duration) -> Actor<P> {
        let n = wiring.children.len();
        Actor {
            unit,
            wiring,
            ports,
            deadline,
            ups: vec![None; n],
            dt: None,
            since: None,
            sent: [0, 0],
            injected: None,
            up_sent: false,
            references: Assembler::default(),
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
            if self.injected == Some(Injection::Silence) {
                if inbox
                    .iter()
                    .any(|m| matches!(m, Inbound::Command(c) if c.is(CommandKind::Shutdown)))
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
                    Inbound::Command(c) if c.is(CommandKind::Shutdown) => return Ok(()),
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

    fn command(&mut self, c: &Command) -> TResult<()> {
        let me = self.wiring.pcu as u32;
        let mut ack = Report::new(me, ReportKind::Ack, 0);
        let refused = |mut r: Report| {
            r.kind = ReportKind::Refused as u32;
            r
        };
        if c.kind == INJECT {
            self.injected = match c.slot {
                1 => Some(Injection::Panic),
                2 => Some(Injection::Silence),
                _ => Some(Injection::NonFinite),
            };
            return self.ports.report(&ack, true);
        }
        if c.is(CommandKind::Begin) {
            self.start();
            self.dt = Some(c.values[0]);
            return self.try_up();
        }
        if c.is(CommandKind::PosePass) {
            if let Unit::Root(r) = &self.unit {
                let msg = r.pose_pass();
                let tip = self.wiring.children.is_empty();
                self.ports
                    .report(&Report::new(me, ReportKind::Pose, msg.tick), tip)?;
                return self.ports.send_down(&msg);
            }
            return self.ports.report(&refused(ack), true);
        }
        let ok = match (&mut self.unit, c.kind) {
            (Unit::Joint(j), k) if k == CommandKind::SetPosition as u32 => {
                j.set_position(c.values[0]).is_ok()
            }
            (Unit::Joint(j), k) if k == CommandKind::SetLocked as u32 => {
                j.set_locked(c.values[0] != 0.0);
                true
            }
            (Unit::Joint(j), k) if k == CommandKind::Halt as u32 => {
                j.halt();
                true
            }
            (_, k) if k == CommandKind::Halt as u32 => true,
            (unit, _) => match self.references.feed(c) {
                Some(Ok((slot, r))) => {
                    task_mut(unit, slot).is_some_and(|t| t.set_reference(r).is_ok())
                }
                Some(Err(())) => false,
                // A part of a trajectory: taken, the rest is to come.
                None => c.is(CommandKind::SetTrack) || c.is(CommandKind::AddWaypoints),
            },
        };
        if let Unit::Joint(j) = &self.unit {
            ack.q = j.q();
            ack.qdot = j.qdot();
        }
        self.ports
            .report(&if ok { ack } else { refused(ack) }, true)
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
        let needs_begin = self.ups.is_empty() || matches!(self.unit, Unit::Root(_));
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
            Unit::Joint(j) => j.up(&mut out, !ups.is_empty()),
            Unit::Y(y) => y.up(&mut out, ups[1..].iter()),
            Unit::Root(r) => {
                let status = r.up(ups.iter());
                let msg = r.down(self.dt.unwrap_or(0.0));
                self.sent[1] += self.wiring.children.len() as u32;
                let mut rep = Report::new(
                    self.wiring.pcu as u32,
                    if status.is_fault() {
                        ReportKind::Fault
                    } else {
                        ReportKind::Tick
                    },
                    msg.tick,
                );
                rep.status = status;
                rep.gamma = r.gamma();
                rep.sent = self.sent;
                self.finish();
                // Report first: the tips' reports then come last, and wake the handle.
                self.ports
                    .report(&rep, self.wiring.children.is_empty() || status.is_fault())?;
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
        match &mut self.unit {
            Unit::Joint(j) => j.down(&mut msg),
            Unit::Y(y) => y.down(&mut msg),
            Unit::Root(_) => return Ok(()),
        }
        let me = self.wiring.pcu as u32;
        let tip = self.wiring.children.is_empty();
        if pose_only {
            self.ports
                .report(&Report::new(me, ReportKind::Pose, msg.tick), tip)?;
            return self.ports.send_down(&msg);
        }
        self.sent[1] += self.wiring.children.len() as u32;
        let kind = if msg.status.is_fault() {
            ReportKind::Fault
        } else {
            ReportKind::Tick
        };
        let mut rep = Report::new(me, kind, msg.tick);
        rep.status = msg.status;
        rep.sent = self.sent;
        let (tasks, pose): (&[Task], _) = match &self.unit {
            Unit::Joint(j) => {
                rep.q = j.q();
                rep.qdot = j.qdot();
                rep.clamped = u32::from(j.clamped());
                (j.tasks(), *j.pose())
            }
            Unit::Y(y) => (y.tasks(), *y.pose()),
            Unit::Root(_) => (&[], dpik_core::Pose::identity()),
        };
        for (i, t) in tasks.iter().enumerate() {
            if let Some((rot, pos)) = t.pose_error_norms(&pose) {
                let e = &mut rep.errors[i.min(REPORTED_TASKS - 1)];
                // The last slot holds the largest of the rest (NaN.max(x) = x).
                *e = [e[0].max(rot), e[1].max(pos)];
            }
        }
        self.finish();
        // Report first, then pass on: the tips' reports come last and wake the handle.
        self.ports.report(&rep, tip || msg.status.is_fault())?;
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
        let mut down = Down::new(
            tick,
            status,
            0.0,
            &dpik_core::Pose::identity(),
            &dpik_core::Twist::zeros(),
        );
        if let Unit::Joint(j) = &mut self.unit {
            j.halt();
            down = Down::new(tick, status, 0.0, j.pose(), &dpik_core::Twist::zeros());
        }
        self.ports.send_down(&down)?;
        for u in &mut self.ups {
            *u = None;
        }
        self.finish();
        let mut rep = Report::new(self.wiring.pcu as u32, ReportKind::Fault, tick);
        rep.status = status;
        self.ports.report(&rep, true)
    }

    fn current_tick(&self) -> u64 {
        match &self.unit {
            Unit::Root(r) => r.tick() + 1,
            Unit::Joint(j) => j.tick() + 1,
            Unit::Y(y) => y.tick() + 1,
        }
    }

    /// The fault that a panic of this actor raises.
    pub fn panicked(&self) -> Status {
        Status::fault(FaultKind::Panicked, self.id())
    }
}

fn task_mut(unit: &mut Unit, slot: usize) -> Option<&mut Task> {
    match unit {
        Unit::Root(p) => p.task_mut(slot).ok(),
        Unit::Joint(p) => p.task_mut(slot).ok(),
        Unit::Y(p) => p.task_mut(slot).ok(),
    }
}
