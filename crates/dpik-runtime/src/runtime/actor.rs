//! One PCU actor: it owns one PCU of `dpik-core` and only moves its
//! messages; the math is the PCU's. Where it runs (its own thread, or a
//! worker with other actors) is the worker's business: the actor hands what
//! it sends to an [`Outbox`].

use dpik_core::message::control::REPORTED_TASKS;
use dpik_core::{
    Command, Coupled, Down, FaultKind, Form, FromPcu, Injection, PathEnd, Pcu, PcuId, Pose,
    Reduction, Report, Status, TickDone, Up, MAX_LEVELS,
};
use dpik_transport::{Hop, Inbound, PathRole, TResult, Wiring};
use std::time::{Duration, Instant};

/// Where an actor's messages go: its neighbours (in the same worker or
/// through the transport) and the handle.
pub(crate) trait Outbox {
    /// The up message of the PCU of `from`, to its parent.
    fn up(&mut self, from: &Wiring, msg: &Up) -> TResult<()>;
    /// The down message of the PCU of `from`, to every child.
    fn down(&mut self, from: &Wiring, msg: &Down) -> TResult<()>;
    /// A coupled message of the PCU of `from`, to its neighbour `to`.
    fn coupled(&mut self, from: &Wiring, to: usize, hop: Hop, msg: &Coupled) -> TResult<()>;
    /// A report to the handle; `wake`: it is one the handle waits for last.
    fn report(&mut self, report: &FromPcu, wake: bool) -> TResult<()>;
}

/// The coupled messages of the tick under way (ALGORITHM.md §9), kept
/// until the step that takes them.
#[derive(Default)]
struct Held {
    /// The on-path child's coupled message up; at the common ancestor, the
    /// a-path's.
    from_a: Option<Box<Coupled>>,
    /// At the common ancestor: the b-path's.
    from_b: Option<Box<Coupled>>,
    /// At `b`: the coupling message, for its up step.
    coupling: Option<Box<Coupled>>,
    /// On the b-path: the coupling message came (and went on, above `b`).
    passed: bool,
    /// At the common ancestor, once opened: the coupling message (where
    /// `c` is `b`, the a-path's cost it closes with).
    opened: Option<Box<Coupled>>,
    /// On a path: the parent's down message and side message, until both
    /// came.
    down: Option<Down>,
    side: Option<Box<Coupled>>,
}

/// What the actor's next up pass carries within a tick (ALGORITHM.md
/// §12): costs, or a sweep's reduction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Cost,
    Reduce,
}

pub(crate) struct Actor {
    pub pcu: Pcu,
    pub wiring: Wiring,
    pub deadline: Duration,
    ups: Vec<Option<Up>>,
    /// The tick under way: its period, once the handle began it (tips, root).
    dt: Option<f64>,
    since: Option<Instant>,
    sent: [u32; 2],
    /// Of them, coupled: up, down.
    coupled: [u32; 2],
    held: Held,
    injected: Option<Injection>,
    /// Sent this tick, so that a fault is passed on only where not yet.
    up_sent: bool,
    /// The children's messages of the tick, in port order.
    taken: Vec<Up>,
    /// What the next up pass of the tick carries.
    phase: Phase,
    /// The children's reductions of the sweep under way.
    reductions: Vec<Reduction>,
}

impl Actor {
    pub fn new(pcu: Pcu, wiring: Wiring, deadline: Duration) -> Actor {
        let n = wiring.children.len();
        Actor {
            pcu,
            wiring,
            deadline,
            ups: vec![None; n],
            dt: None,
            since: None,
            sent: [0, 0],
            coupled: [0, 0],
            held: Held::default(),
            injected: None,
            up_sent: false,
            taken: Vec::with_capacity(n),
            phase: Phase::Cost,
            reductions: Vec::with_capacity(n),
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
            Inbound::Coupled { from, hop, msg } => self.on_coupled(from, hop, msg, out),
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
            self.coupled = [0, 0];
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
        let done = match c {
            Command::Begin { dt, .. } => {
                self.start();
                self.dt = Some(*dt);
                return self.try_up(out);
            }
            Command::PosePass { tick } if self.is_root() => {
                let mut msg = Down::pose_only(*tick, &Pose::identity());
                self.pcu.down(&mut msg);
                let tip = self.wiring.children.is_empty();
                self.report(Report::Pose { tick: msg.tick }, tip, out)?;
                return out.down(&self.wiring, &msg);
            }
            Command::Inject(i) => {
                self.injected = Some(*i);
                Ok(())
            }
            // A position for a Y node, a pose pass for a joint, …: the PCU
            // refuses what is not for its kind.
            c => self.pcu.apply(c),
        };
        let report = match (done, self.pcu.joint()) {
            (Ok(()), Some(j)) => Report::Ack {
                q: j.q(),
                qdot: j.qdot(),
            },
            (Ok(()), None) => Report::Ack { q: 0.0, qdot: 0.0 },
            (Err(e), _) => Report::Refused(e),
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

    /// The handle begins its tick: a tip, the root, and a relative task's
    /// common ancestor that is `a` (it opens the coupling pass).
    fn needs_begin(&self) -> bool {
        self.ups.is_empty()
            || self.is_root()
            || matches!(self.wiring.path, PathRole::Meet { a: None, .. })
    }

    /// The root: the PCU with no parent, which closes the up pass and opens
    /// the down pass.
    fn is_root(&self) -> bool {
        self.wiring.parent.is_none()
    }

    /// The up pass, once every child has spoken (and, at a tip or the root,
    /// once the handle began the tick); on a coupled path, once its coupled
    /// messages came (ALGORITHM.md §9).
    fn try_up(&mut self, out: &mut impl Outbox) -> TResult<()> {
        if self.since.is_none() || self.up_sent || (self.needs_begin() && self.dt.is_none()) {
            return Ok(());
        }
        if self.phase == Phase::Reduce {
            return self.try_reduce(out);
        }
        let path = self.wiring.path;
        if let PathRole::Meet { a, b } = path {
            if self.held.opened.is_none() {
                if a.is_some() && self.held.from_a.is_none() {
                    return Ok(());
                }
                self.meet_open(a.is_none(), b, out)?;
            }
        }
        let waiting = match path {
            PathRole::Plain => false,
            PathRole::Path { child: Some(_), .. } => self.held.from_a.is_none(),
            PathRole::Path { b, child: None } => b && self.held.coupling.is_none(),
            PathRole::Meet { b, .. } => b.is_some() && self.held.from_b.is_none(),
        };
        let off_path_missing =
            (self.ups.iter().enumerate()).any(|(p, u)| u.is_none() && !path.is_coupled_port(p));
        if waiting || off_path_missing {
            return Ok(());
        }
        // Into a buffer kept across ticks: no allocation per tick. The
        // coupled ports hold no up message.
        self.taken.clear();
        self.taken
            .extend(self.ups.iter_mut().filter_map(Option::take));
        match path {
            PathRole::Plain => self.up_plain(out),
            PathRole::Path { b, child } => self.up_on_path(end(b, child), out),
            PathRole::Meet { b, .. } => self.meet_close(b.is_none(), out),
        }
    }

    /// A sweep's reduction (ALGORITHM.md §12), once every child's came (a
    /// coupled path's child sends its reduction as an up message too): up
    /// to the parent as an up message, or at the root the decision.
    fn try_reduce(&mut self, out: &mut impl Outbox) -> TResult<()> {
        if self.ups.iter().any(Option::is_none) {
            return Ok(());
        }
        // Into a buffer kept across ticks: a cost where a reduction was due
        // is the sender's fault.
        let id = self.id();
        self.reductions.clear();
        let reduced = self.ups.iter_mut().filter_map(Option::take).map(|u| {
            u.reduced().map_or(
                Reduction {
                    tick: u.tick,
                    status: Status::fault(FaultKind::WrongPhase, id),
                    sweep: dpik_core::Sweep::WHOLE,
                },
                |(r, _)| r,
            )
        });
        self.reductions.extend(reduced);
        let r = self.pcu.reduce(self.reductions.iter());
        if self.is_root() {
            return self.root_done(r.status, out);
        }
        self.send_up(Up::reduction(&r, &dpik_core::Kkt::EMPTY), out)
    }

    /// ALGORITHM.md §3 (§3a): the children's messages, in port order, in
    /// `taken`.
    fn up_plain(&mut self, out: &mut impl Outbox) -> TResult<()> {
        let ups = &self.taken;
        let mut up = ups.first().copied().unwrap_or(Up::fault(0, Status::OK));
        let status = self.pcu.up(&mut up, !ups.is_empty(), ups.iter().skip(1));
        if self.is_root() {
            return self.root_done(status, out);
        }
        self.send_up(up, out)
    }

    fn send_up(&mut self, mut up: Up, out: &mut impl Outbox) -> TResult<()> {
        if self.injected == Some(Injection::NonFinite) {
            up.poison();
            self.injected = None;
        }
        out.up(&self.wiring, &up)?;
        self.sent[0] += 1;
        self.up_sent = true;
        Ok(())
    }

    /// Up a coupled path (ALGORITHM.md §9 steps 1, 3): the off-path
    /// children's messages in `taken`; the coupled message goes to the
    /// parent.
    fn up_on_path(&mut self, end: PathEnd, out: &mut impl Outbox) -> TResult<()> {
        let held = match end {
            PathEnd::Through => self.held.from_a.take(),
            PathEnd::B => self.held.coupling.take(),
            PathEnd::A => None,
        };
        let mut wide = held.unwrap_or_else(|| Box::new(Coupled::empty(0, Form::Information)));
        self.pcu.up_path(&mut wide, end, self.taken.iter());
        if self.injected == Some(Injection::NonFinite) {
            wide.poison();
            self.injected = None;
        }
        if let Some(parent) = self.wiring.parent {
            out.coupled(&self.wiring, parent, Hop::Up, &wide)?;
            self.sent[0] += 1;
            self.coupled[0] += 1;
        }
        self.up_sent = true;
        // The next up pass of the tick (after a decision) has its own
        // coupling pass.
        self.held.passed = false;
        Ok(())
    }

    /// The common ancestor opens (ALGORITHM.md §9 step 2): the coupling
    /// message goes down the b-path (where `c` is not `b`).
    fn meet_open(&mut self, is_a: bool, b: Option<usize>, out: &mut impl Outbox) -> TResult<()> {
        let held = self.held.from_a.take();
        let mut wide = held.unwrap_or_else(|| Box::new(Coupled::empty(0, Form::Information)));
        self.pcu.meet_open(&mut wide, is_a);
        if let Some(port) = b {
            self.send_coupled(port, Hop::Coupling, &wide, out)?;
            self.sent[1] += 1;
            self.coupled[1] += 1;
        }
        self.held.opened = Some(wide);
        Ok(())
    }

    /// The common ancestor closes (ALGORITHM.md §9 step 3) with the
    /// off-path children's messages in `taken`.
    fn meet_close(&mut self, is_b: bool, out: &mut impl Outbox) -> TResult<()> {
        let opened = self.held.opened.take();
        let wide = if is_b {
            opened
        } else {
            self.held.from_b.take()
        };
        let wide = wide.unwrap_or_else(|| Box::new(Coupled::empty(0, Form::Information)));
        let ups = &self.taken;
        let mut up = ups.first().copied().unwrap_or(Up::fault(0, Status::OK));
        let first = !ups.is_empty();
        let status = (self.pcu).meet_close(&mut up, first, ups.iter().skip(1), &wide, is_b);
        if self.is_root() {
            return self.root_done(status, out);
        }
        self.send_up(up, out)
    }

    /// The root's up pass is done with `status`: its report, then its down
    /// message (and, as a common ancestor, the side messages).
    fn root_done(&mut self, status: Status, out: &mut impl Outbox) -> TResult<()> {
        let meet = matches!(self.wiring.path, PathRole::Meet { .. });
        let mut msg = Down::period(self.dt.unwrap_or(0.0));
        self.pcu.down(&mut msg);
        while msg.status.is_in_sweeps() {
            let sides = meet.then(|| self.pcu.meet_sides(&msg));
            self.pass_sweeps(&msg, sides, out)?;
            if !msg.status.is_last_decision() {
                return Ok(());
            }
            // Out of sweeps: the closing message follows the last decision.
            msg = Down::period(self.dt.unwrap_or(0.0));
            self.pcu.down(&mut msg);
        }
        let mut gammas = [f64::NAN; MAX_LEVELS];
        if let Some(r) = self.pcu.root() {
            gammas = [0.0; MAX_LEVELS];
            gammas[..r.gammas().len()].copy_from_slice(r.gammas());
        }
        let sides = meet.then(|| self.pcu.meet_sides(&msg));
        self.sent[1] += self.wiring.children.len() as u32;
        self.count_sides();
        let mut done = TickDone::new(msg.tick, status);
        done.gammas = gammas;
        if let Some(r) = self.pcu.root() {
            (done.sweeps, done.exhausted) = (r.sweeps(), r.exhausted());
        }
        done.sent = self.sent;
        done.coupled = self.coupled;
        self.finish();
        // Report first: the tips' reports then come last, and wake the handle.
        let wake = self.wiring.children.is_empty() || status.is_fault();
        self.report(Report::Tick(done), wake, out)?;
        out.down(&self.wiring, &msg)?;
        match sides {
            Some(sides) => self.send_sides(&sides, out),
            None => Ok(()),
        }
    }

    /// A down message of the tick's sweeps (ALGORITHM.md §12), after its
    /// step: on to the children (a sweep's with the side messages `sides`
    /// where it has them; a decision needs none), then the next up pass of
    /// the tick begins here — after a sweep its reduction, after a decision
    /// the costs (at a tip at once); after the last decision, none (the
    /// closing message follows).
    fn pass_sweeps(
        &mut self,
        msg: &Down,
        sides: Option<(Coupled, Coupled)>,
        out: &mut impl Outbox,
    ) -> TResult<()> {
        self.sent[1] += self.wiring.children.len() as u32;
        out.down(&self.wiring, msg)?;
        let sweep = msg.status.is_sweep();
        if let (true, Some(sides)) = (sweep, sides) {
            self.count_sides();
            self.send_sides(&sides, out)?;
        }
        if msg.status.is_last_decision() {
            return Ok(());
        }
        self.phase = if sweep { Phase::Reduce } else { Phase::Cost };
        // What is held for the next up pass stays: a coupling message may
        // overtake the decision that opens its pass (another channel).
        self.up_sent = false;
        self.try_up(out)
    }

    /// Counts the side messages it sends with its down message.
    fn count_sides(&mut self) {
        let n = self.wiring.path.coupled_ports().count() as u32;
        self.sent[1] += n;
        self.coupled[1] += n;
    }

    /// The side messages with the down message (ALGORITHM.md §9 step 4):
    /// `(a-path's, b-path's)` at the common ancestor; on a path, the one it
    /// took, to the on-path child.
    fn send_sides(&mut self, sides: &(Coupled, Coupled), out: &mut impl Outbox) -> TResult<()> {
        match self.wiring.path {
            PathRole::Plain => Ok(()),
            PathRole::Path { child, .. } => match child {
                Some(port) => self.send_coupled(port, Hop::Side, &sides.0, out),
                None => Ok(()),
            },
            PathRole::Meet { a, b } => {
                if let Some(port) = a {
                    self.send_coupled(port, Hop::Side, &sides.0, out)?;
                }
                match b {
                    Some(port) => self.send_coupled(port, Hop::Side, &sides.1, out),
                    None => Ok(()),
                }
            }
        }
    }

    /// To the child on port `port`.
    fn send_coupled(
        &self,
        port: usize,
        hop: Hop,
        msg: &Coupled,
        out: &mut impl Outbox,
    ) -> TResult<()> {
        match self.wiring.children.get(port) {
            Some(&to) => out.coupled(&self.wiring, to, hop, msg),
            None => Ok(()),
        }
    }

    /// A coupled message from the neighbour `from` (ALGORITHM.md §9). One
    /// of a tick already done (after a fault), or from a PCU that is not the
    /// neighbour it would come from, is dropped.
    fn on_coupled(
        &mut self,
        from: usize,
        hop: Hop,
        mut msg: Box<Coupled>,
        out: &mut impl Outbox,
    ) -> TResult<()> {
        let from_parent = self.wiring.parent == Some(from);
        if msg.tick < self.current_tick() || (hop != Hop::Up && !from_parent) {
            return Ok(());
        }
        self.start();
        let path = self.wiring.path;
        match hop {
            Hop::Up => {
                let port = self.wiring.children.iter().position(|&c| c == from);
                match (path, port) {
                    (PathRole::Path { child: Some(p), .. }, Some(q))
                    | (PathRole::Meet { a: Some(p), .. }, Some(q))
                        if p == q =>
                    {
                        self.held.from_a = Some(msg)
                    }
                    (PathRole::Meet { b: Some(p), .. }, Some(q)) if p == q => {
                        self.held.from_b = Some(msg)
                    }
                    // Not from an edge of its paths.
                    _ => return Ok(()),
                }
                self.try_up(out)
            }
            Hop::Coupling => {
                let PathRole::Path { b: true, child } = path else {
                    return Ok(());
                };
                self.held.passed = true;
                match child {
                    Some(port) => {
                        self.pcu.pass_coupling(&mut msg);
                        self.send_coupled(port, Hop::Coupling, &msg, out)?;
                        self.sent[1] += 1;
                        self.coupled[1] += 1;
                        Ok(())
                    }
                    None => {
                        self.held.coupling = Some(msg);
                        self.try_up(out)
                    }
                }
            }
            Hop::Side => {
                if path.coupled_parent() {
                    self.held.side = Some(msg);
                    self.try_down(out)?;
                }
                Ok(())
            }
        }
    }

    fn on_down(&mut self, msg: Down, out: &mut impl Outbox) -> TResult<()> {
        // A decision comes without a side message (ALGORITHM.md §12).
        let alone = msg.status.is_pose_only() || msg.status.is_decision();
        if !alone && self.wiring.path.coupled_parent() {
            // On a path: with the side message.
            self.start();
            self.held.down = Some(msg);
            return self.try_down(out);
        }
        self.down_step(msg, None, out)
    }

    /// On a path: the down step, once the down and the side message came.
    fn try_down(&mut self, out: &mut impl Outbox) -> TResult<()> {
        if self.held.down.is_none() || self.held.side.is_none() {
            return Ok(());
        }
        match (self.held.down.take(), self.held.side.take()) {
            (Some(msg), Some(side)) => self.down_step(msg, Some(side), out),
            _ => Ok(()),
        }
    }

    /// The down step of a PCU other than the root: on a path with the side
    /// message `side`.
    fn down_step(
        &mut self,
        mut msg: Down,
        side: Option<Box<Coupled>>,
        out: &mut impl Outbox,
    ) -> TResult<()> {
        let pose_only = msg.status.is_pose_only();
        if !pose_only {
            self.start();
        }
        // A fault that ends its tick while it still waits for a child's
        // message (its parent timed out first, or a common ancestor above a
        // b-path did): it reports that child as silent, for the handle's
        // blame (the down message passes the fault on as it came).
        let waited = (!self.up_sent)
            .then(|| self.awaited())
            .filter(|&a| Some(a) != self.wiring.parent);
        let path = self.wiring.path;
        let unit = &mut self.pcu;
        let mut sides = None;
        match (path, &side) {
            (PathRole::Path { b, child }, Some(side)) => {
                unit.down_path(&mut msg, side, end(b, child));
                sides = Some((**side, **side));
            }
            (PathRole::Meet { .. }, _) if !pose_only => {
                unit.down(&mut msg);
                sides = Some(unit.meet_sides(&msg));
            }
            _ => unit.down(&mut msg),
        }
        if msg.status.is_in_sweeps() {
            return self.pass_sweeps(&msg, sides, out);
        }
        let tip = self.wiring.children.is_empty();
        if pose_only {
            self.report(Report::Pose { tick: msg.tick }, tip, out)?;
            return out.down(&self.wiring, &msg);
        }
        let mut done = TickDone::new(msg.tick, msg.status);
        if let (true, Some(child)) = (msg.status.is_fault(), waited) {
            done.status = Status::fault(FaultKind::Timeout, PcuId(child as u32));
        }
        if let Some(j) = unit.joint() {
            done.q = j.q();
            done.qdot = j.qdot();
            done.at_bound = j.at_bound();
            done.near_singular = j.near_singular();
        }
        let pose = *unit.pose();
        for (i, t) in unit.tasks().iter().enumerate() {
            if let Some(e) = t.reported_error_norms(&pose) {
                let slot = &mut done.errors[i.min(REPORTED_TASKS - 1)];
                // The last slot holds the largest of the rest.
                *slot = Some(slot.map_or(e, |s| s.max(e)));
            }
        }
        self.sent[1] += self.wiring.children.len() as u32;
        if sides.is_some() {
            self.count_sides();
        }
        done.sent = self.sent;
        done.coupled = self.coupled;
        self.finish();
        // Report first, then pass on: the tips' reports come last and wake the handle.
        self.report(Report::Tick(done), tip || msg.status.is_fault(), out)?;
        out.down(&self.wiring, &msg)?;
        match sides {
            Some(sides) => self.send_sides(&sides, out),
            None => Ok(()),
        }
    }

    fn finish(&mut self) {
        self.since = None;
        self.dt = None;
        self.held = Held::default();
        self.phase = Phase::Cost;
    }

    /// A neighbour's message did not come within the deadline: name it, pass
    /// the fault both ways where not yet sent, command zero velocity.
    fn time_out(&mut self, out: &mut impl Outbox) -> TResult<()> {
        let status = Status::fault(FaultKind::Timeout, PcuId(self.awaited() as u32));
        self.fail(status, out)
    }

    /// The neighbour whose message it waits for (itself, where it waits
    /// for the handle only).
    fn awaited(&self) -> usize {
        let w = &self.wiring;
        let parent = w.parent.unwrap_or(w.pcu);
        if self.up_sent {
            return parent;
        }
        let child = |port: usize| w.children.get(port).copied().unwrap_or(parent);
        if self.phase == Phase::Reduce {
            let missing = self.ups.iter().position(Option::is_none);
            return missing.map_or(parent, child);
        }
        let held = &self.held;
        match w.path {
            PathRole::Path { b: true, .. } if !held.passed => return parent,
            PathRole::Path {
                child: Some(port), ..
            } if held.from_a.is_none() => return child(port),
            PathRole::Meet { a: Some(port), .. }
                if held.opened.is_none() && held.from_a.is_none() =>
            {
                return child(port)
            }
            PathRole::Meet { b: Some(port), .. }
                if held.opened.is_some() && held.from_b.is_none() =>
            {
                return child(port)
            }
            _ => {}
        }
        match (self.ups.iter().enumerate())
            .position(|(p, u)| u.is_none() && !w.path.is_coupled_port(p))
        {
            Some(port) => child(port),
            None => parent,
        }
    }

    /// Passes `status` on to the neighbours that still wait for this PCU, stops
    /// the joint, and reports.
    pub fn fail(&mut self, status: Status, out: &mut impl Outbox) -> TResult<()> {
        let tick = self.current_tick();
        let coupled = self.phase == Phase::Cost && self.wiring.path.coupled_parent();
        match self.wiring.parent {
            Some(p) if !self.up_sent && coupled => {
                out.coupled(&self.wiring, p, Hop::Up, &Coupled::fault(tick, status))?;
            }
            Some(_) if !self.up_sent => out.up(&self.wiring, &Up::fault(tick, status))?,
            _ => {}
        }
        self.pcu.halt();
        let down = Down::new(
            tick,
            status,
            0.0,
            self.pcu.pose(),
            &dpik_core::Twist::zeros(),
        );
        out.down(&self.wiring, &down)?;
        // The on-path children wait for a side message with it.
        let side = Coupled::fault(tick, status);
        self.send_sides(&(side, side), out)?;
        for u in &mut self.ups {
            *u = None;
        }
        self.finish();
        self.report(Report::Fault { tick, status }, true, out)
    }

    fn current_tick(&self) -> u64 {
        1 + self.pcu.tick()
    }

    /// The fault that a panic of this actor raises. The actor takes no
    /// message after it.
    pub fn panicked(&mut self) -> Status {
        self.injected = Some(Injection::Silence);
        Status::fault(FaultKind::Panicked, self.id())
    }
}

/// Where a PCU of a path sits: `b` for the b-path, `child` its on-path
/// child's port (none at the path's end).
fn end(b: bool, child: Option<usize>) -> PathEnd {
    match (child, b) {
        (Some(_), _) => PathEnd::Through,
        (None, false) => PathEnd::A,
        (None, true) => PathEnd::B,
    }
}
