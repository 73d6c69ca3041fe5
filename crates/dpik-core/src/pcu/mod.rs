//! The PCU (ALGORITHM.md §5): one type, [`Pcu`], whatever its kind — a
//! joint PCU, a Y node or the root. Each is a plain value built from its
//! local parameters only, with one way to step it up (tips → root) and down
//! (root → tips); whoever moves the messages (the sequential executor, an
//! actor runtime) calls exactly these, and never asks which kind it holds
//! to do so.
//!
//! Every PCU has a body: its address, its form, the tasks on its link,
//! the tick it is at, its link's pose and twist. What differs by kind is
//! small and lives in [`Kind`]: a joint eliminates its own variable and
//! moves ([`JointPcu`]), the root closes the tick and keeps its optimal
//! cost ([`Root`]), a Y node only sums and forwards ([`YNode`]).
//!
//! The step functions transform a message where it lies: a joint turns the
//! message its child sent into the one it sends (eliminating its own
//! variable from the quadratic, ALGORITHM.md §3), and the message its parent
//! sent into the one its child receives (§4). Nothing is copied on a chain;
//! a transport copies only where it must (into a shared-memory sample, or
//! at a Y node's fan-out).

mod body;
mod coupled;
mod joint;
mod root;
mod rows;

pub use coupled::PathEnd;
pub use joint::JointPcu;
pub use root::Root;
pub use rows::{Inequality, MAX_LINK_ROWS};

use crate::error::Error;
use crate::kinematics::{JointModel, Limits, Pose};
use crate::message::{Command, Coupled, Down, Kkt, PcuId, Reduction, Status, Sweep, Up};
use crate::quadratic::Form;
use crate::screw::Twist;
use crate::task::Task;
use alloc::boxed::Box;
use alloc::vec::Vec;
use body::Body;

/// A PCU of any kind (ALGORITHM.md §5): its body and what its kind adds.
/// It knows its own parameters and nothing of the structure.
#[derive(Clone, Debug)]
pub struct Pcu {
    body: Body,
    kind: Kind,
}

/// What a PCU's kind adds to its body.
// Joint PCUs are nearly all of a network's: boxing the joint would only add
// an indirection to the hot loop.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
#[non_exhaustive]
pub enum Kind {
    /// The fixed base (ALGORITHM.md §5): `V = 0`, its pose the world frame;
    /// it closes the up pass and opens the down pass. With several child
    /// joints it is a Y node too.
    Root(Root),
    /// A link with two or more child joints: it sums its children's costs
    /// and its tasks' (§3), and forwards the same down message to every
    /// child (§4).
    YNode(YNode),
    /// One joint plus the link it carries: one upstream port, at most one
    /// downstream port.
    Joint(JointPcu),
}

/// What a PCU is built from: its local parameters (ALGORITHM.md §5), all a
/// runtime hands a worker process of it. [`Params::build`] checks them.
// Made once per PCU at start: boxing the joint's variant would save nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum Params {
    /// The root, with the tasks on the base link.
    Root {
        /// Its address.
        id: PcuId,
        /// The network's form (ALGORITHM.md §3a).
        form: Form,
        /// The network's priority levels (ALGORITHM.md §10).
        levels: usize,
        /// The tasks on its link.
        tasks: Vec<Task>,
    },
    /// A Y node, with the tasks on its link.
    YNode {
        /// Its address.
        id: PcuId,
        /// The network's form.
        form: Form,
        /// The network's priority levels.
        levels: usize,
        /// The tasks on its link.
        tasks: Vec<Task>,
    },
    /// A joint PCU.
    Joint {
        /// Its address.
        id: PcuId,
        /// The network's form.
        form: Form,
        /// The network's priority levels.
        levels: usize,
        /// Its joint's geometry.
        model: JointModel,
        /// Its joint's limits.
        limits: Limits,
        /// μ ≥ 0.
        damping: f64,
        /// Its position (rad or m).
        q: f64,
        /// The tasks on its link.
        tasks: Vec<Task>,
    },
}

impl Params {
    /// The PCU, its parameters checked (a joint's damping and position,
    /// the levels of its tasks).
    pub fn build(self) -> Result<Pcu, Error> {
        let (pcu, levels) = match self {
            Params::Root {
                id,
                form,
                levels,
                tasks,
            } => (Pcu::new_root(id, tasks).with_form(form), levels),
            Params::YNode {
                id,
                form,
                levels,
                tasks,
            } => (Pcu::new_y_node(id, tasks).with_form(form), levels),
            Params::Joint {
                id,
                form,
                levels,
                model,
                limits,
                damping,
                q,
                tasks,
            } => (
                Pcu::new_joint(id, model, limits, damping, q, tasks)?.with_form(form),
                levels,
            ),
        };
        pcu.with_levels(levels)
    }
}

/// A Y node has nothing of its own beyond its [`Pcu`]'s body: it sums and
/// forwards.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct YNode;

impl Pcu {
    /// The root from its local parameters: address and the tasks on the
    /// base link.
    pub fn new_root(id: PcuId, tasks: Vec<Task>) -> Pcu {
        Pcu::of(id, tasks, Kind::Root(Root::default()))
    }

    /// A Y node from its local parameters: address and the tasks on its link.
    pub fn new_y_node(id: PcuId, tasks: Vec<Task>) -> Pcu {
        Pcu::of(id, tasks, Kind::YNode(YNode))
    }

    /// A joint PCU from its local parameters: address, geometry, limits,
    /// damping `μ ≥ 0`, position `q` (rad or m) and the tasks on its link.
    pub fn new_joint(
        id: PcuId,
        model: JointModel,
        limits: Limits,
        damping: f64,
        q: f64,
        tasks: Vec<Task>,
    ) -> Result<Pcu, Error> {
        let joint = JointPcu::new(model, limits, damping, q)?;
        Ok(Pcu::of(id, tasks, Kind::Joint(joint)))
    }

    fn of(id: PcuId, tasks: Vec<Task>, kind: Kind) -> Pcu {
        Pcu {
            body: Body {
                id,
                form: Form::Information,
                levels: 1,
                tasks,
                tick: 0,
                pose: Pose::identity(),
                twist: Twist::zeros(),
                meet: Box::default(),
                rows: None,
            },
            kind,
        }
    }

    /// The form of the costs it passes up and takes (the network's;
    /// information unless set; ALGORITHM.md §3a).
    pub fn with_form(mut self, form: Form) -> Pcu {
        self.body.form = form;
        self
    }

    /// The network's priority levels (ALGORITHM.md §10; 1 unless set): the
    /// costs it passes up and takes. Refused out of `1..=MAX_LEVELS`, or
    /// where a task of the PCU's is at a lower level.
    pub fn with_levels(mut self, levels: usize) -> Result<Pcu, Error> {
        let refused = |level: usize, max: usize| Error::Priority {
            level: u32::try_from(level).unwrap_or(u32::MAX),
            max: max as u32,
        };
        if levels == 0 || levels > crate::levels::MAX_LEVELS {
            return Err(refused(levels, crate::levels::MAX_LEVELS));
        }
        let lowest = self
            .body
            .tasks
            .iter()
            .map(Task::priority)
            .max()
            .unwrap_or(1);
        if lowest as usize > levels {
            return Err(refused(lowest as usize, levels));
        }
        self.body.levels = levels;
        Ok(self)
    }

    /// The network keeps collision rows (ALGORITHM.md §12): its level 1
    /// holds the working rows as equalities, above every task, and each
    /// task sits one level below its priority (a task of priority `p` at
    /// level `p + 1`). Refused where the network's levels leave no room
    /// below the rows' for a task of the PCU's.
    pub fn with_rows(mut self) -> Result<Pcu, Error> {
        let lowest = self.body.tasks.iter().map(Task::priority).max();
        let levels = self.body.levels;
        if let Some(p) = lowest.filter(|&p| p as usize + 1 > levels) {
            return Err(Error::Priority {
                level: p + 1,
                max: levels as u32,
            });
        }
        if levels < 2 {
            return Err(Error::Priority {
                level: 2,
                max: levels as u32,
            });
        }
        self.body.rows = Some(Box::new(rows::Rows::NONE));
        Ok(self)
    }

    /// The collision rows of its link for the next tick (ALGORITHM.md
    /// §12), each checked: at most [`MAX_LINK_ROWS`], finite numbers, in a
    /// network that keeps rows ([`Pcu::with_rows`]) and not at the root
    /// (its link does not move). A row whose key was in the working set
    /// at the end of the last tick starts this tick in it.
    pub fn set_rows(&mut self, rows: &[Inequality]) -> Result<(), Error> {
        if matches!(self.kind, Kind::Root(_)) {
            return Err(Error::NoRows);
        }
        match &mut self.body.rows {
            Some(kept) => kept.set(rows),
            None => Err(Error::NoRows),
        }
    }

    /// Its link's collision rows of the tick.
    pub fn rows(&self) -> &[Inequality] {
        self.body.rows.as_ref().map_or(&[], |r| r.list())
    }

    /// True if its link's row `slot` is in the working set (at the end of
    /// the last tick: held as an equality).
    pub fn row_working(&self, slot: usize) -> bool {
        self.body.rows.as_ref().is_some_and(|r| r.is_working(slot))
    }

    /// True if the network keeps collision rows ([`Pcu::with_rows`]).
    pub fn keeps_rows(&self) -> bool {
        self.body.rows.is_some()
    }

    /// **Up** pass (ALGORITHM.md §3, §3a), in place. On entry `msg` holds
    /// the first child's message if `from_child` (anything otherwise: at a
    /// tip, or where every child is idle); `others` are the other
    /// children's, in port order. They are checked and summed with the
    /// link's tasks at the last received pose; then a joint eliminates its
    /// own variable and keeps its policy. On exit `msg` is the message for
    /// the parent; at the root, the tick's cost, whose value at `V = 0` it
    /// keeps as the tick's optimal cost ([`Root::gamma`]). Returns the
    /// fault `msg` carries, if any.
    #[inline]
    pub fn up<'a>(
        &mut self,
        msg: &mut Up,
        from_child: bool,
        others: impl IntoIterator<Item = &'a Up>,
    ) -> Status {
        // A free joint finds a non-finite number of its child's message in
        // its elimination; any other PCU checks every number on receipt.
        let numbers = !matches!(self.kind, Kind::Joint(_));
        let tick = self.body.next_tick();
        let mut status = self.body.take_child(msg, from_child, numbers);
        if !status.is_fault() {
            status = self.body.gather(tick, others, msg);
        }
        self.finish_up(msg, tick, status)
    }

    /// A sweep's **reduction** (ALGORITHM.md §12): its children's
    /// reductions (every child's, a coupled path's too), each checked
    /// (fault, tick, numbers) and combined with the joint's own part of
    /// the sweep; at the root the result is kept for the decision that
    /// comes down next. Returns the reduction for the parent, the first
    /// fault it met in its status. In a network that keeps collision rows,
    /// [`Pcu::reduce_rows`].
    pub fn reduce<'a>(&mut self, children: impl IntoIterator<Item = &'a Reduction>) -> Reduction {
        let children = children.into_iter().map(|r| (r, None));
        self.reduce_with(children, None)
    }

    /// [`Pcu::reduce`] in a network that keeps collision rows
    /// ([`Pcu::with_rows`]): each child's reduction with its rows' sums,
    /// and the subtree's sums into `kkt` (its link's tasks' wrench and
    /// working rows, its free joint's terms; ALGORITHM.md §12).
    pub fn reduce_rows<'a>(
        &mut self,
        children: impl IntoIterator<Item = (&'a Reduction, &'a Kkt)>,
        kkt: &mut Kkt,
    ) -> Reduction {
        let children = children.into_iter().map(|(r, k)| (r, Some(k)));
        self.reduce_with(children, Some(kkt))
    }

    fn reduce_with<'a>(
        &mut self,
        children: impl Iterator<Item = (&'a Reduction, Option<&'a Kkt>)>,
        mut kkt: Option<&mut Kkt>,
    ) -> Reduction {
        let tick = self.body.next_tick();
        let mut sweep = Sweep::WHOLE;
        let mut status = Status::OK;
        if let Some(k) = kkt.as_deref_mut() {
            *k = Kkt::EMPTY;
        }
        for (r, k) in children {
            let rows = k.zip(kkt.as_deref_mut());
            status = self.body.take_reduction(tick, r, &mut sweep, rows);
            if status.is_fault() {
                break;
            }
        }
        let rows = kkt.is_some() && self.body.rows.is_some();
        if let (true, Some(k)) = (rows, kkt.as_deref_mut()) {
            self.body.add_kkt(k);
            if let Some(part) = self.body.rows.as_ref().map(|r| r.part) {
                sweep.combine(&part);
            }
        }
        match &mut self.kind {
            Kind::Joint(j) => {
                let k = kkt.as_deref_mut().filter(|_| rows);
                sweep.combine(j.part(self.body.id, k));
            }
            Kind::Root(r) => r.reduced(status, &sweep, kkt.as_deref().unwrap_or(&Kkt::EMPTY)),
            Kind::YNode(_) => {}
        }
        Reduction {
            tick,
            status,
            sweep,
        }
    }

    /// The end of every up step: unless `status` is a fault, a joint
    /// eliminates itself from the cost gathered in `msg`, the root keeps the
    /// tick's cost; a fault becomes the message. Returns `msg`'s fault.
    #[inline]
    fn finish_up(&mut self, msg: &mut Up, tick: u64, status: Status) -> Status {
        match &mut self.kind {
            Kind::Joint(j) => j.finish_up(&self.body, msg, tick, status),
            Kind::YNode(_) => {
                if status.is_fault() {
                    *msg = Up::fault(tick, status);
                }
                status
            }
            Kind::Root(r) => r.close(status, msg, self.body.levels),
        }
    }

    /// **Down** pass (ALGORITHM.md §4–5), in place. On entry `msg` is the
    /// parent's message — at the root, the handle's: [`Down::period`] to
    /// open a tick, or [`Down::pose_only`] to start a pose pass numbered
    /// by its tick. On exit it is this PCU's message for its children: a
    /// joint applies its policy `q̇ = k0 − kᵀ V_parent`, moves, and sends
    /// `V = V_parent + s q̇` and its link's new pose; a Y node forwards what
    /// came; the root sends `V = 0` and the world frame. A fault travels on
    /// (every joint then commands `q̇ = 0`); a pose-only message only
    /// updates the poses.
    #[inline]
    pub fn down(&mut self, msg: &mut Down) {
        self.step_down(msg, None)
    }

    /// [`Pcu::down`]; on a coupled path with the side message `side`.
    #[inline]
    fn step_down(&mut self, msg: &mut Down, side: Option<&Coupled>) {
        let (id, next) = (self.body.id, self.body.next_tick());
        if let Some(rows) = &mut self.body.rows {
            if msg.tick == next && !msg.status.is_fault() {
                if let Some(d) = msg.decided() {
                    rows.decide(id, &d);
                }
            }
        }
        match &mut self.kind {
            Kind::Joint(j) => j.down(&mut self.body, msg, side),
            Kind::YNode(_) => self.body.forward(msg),
            Kind::Root(r) => r.open(&mut self.body, msg),
        }
        // A sweep's message on its way on: the link's sweep twist and its
        // iterate's (ALGORITHM.md §12).
        if let Some(rows) = &mut self.body.rows {
            if msg.status.is_sweep() && !msg.status.is_fault() {
                rows.sweep(id, &msg.iterate(), &msg.twist);
            }
        }
    }

    /// **Up** on a relative task's coupled path (ALGORITHM.md §9 steps 1 and
    /// 3), in place: `wide` is the on-path child's coupled message
    /// (`Through`), the coupling message (at `b`) or anything (at `a`);
    /// `others` the off-path children's up messages. On exit `wide` is the
    /// coupled message for the parent: the body's costs added in its first
    /// slot (`open_path` of `pcu/coupled.rs`); a joint then eliminates itself with
    /// `s` padded to `(s, 0)`, keeps its policy `q̇ = k0 − kᵀ V_parent −
    /// k₂ᵀ V_o` and on the b-path carries the map `V_b = G V + F V_c + f`
    /// through itself.
    pub fn up_path<'a>(
        &mut self,
        wide: &mut Coupled,
        end: PathEnd,
        others: impl IntoIterator<Item = &'a Up>,
    ) {
        let tick = self.body.next_tick();
        let status = self.body.open_path(tick, others, wide, end);
        match &mut self.kind {
            Kind::Joint(j) => j.finish_path(&self.body, wide, tick, status),
            _ if status.is_fault() => *wide = Coupled::fault(tick, status),
            _ => {}
        }
    }

    /// The coupling pass through a b-path PCU (ALGORITHM.md §9 step 2):
    /// `wide` goes on to the on-path child as it came (or with a fault).
    pub fn pass_coupling(&mut self, wide: &mut Coupled) {
        self.body.pass_coupling(self.body.next_tick(), wide);
    }

    /// As the common ancestor `c` of a relative task, opening (ALGORITHM.md
    /// §9 step 2): `wide` becomes the coupling message (`open` of
    /// `pcu/coupled.rs`; `is_a`: `c` is the task's body `a`).
    pub fn meet_open(&mut self, wide: &mut Coupled, is_a: bool) {
        self.body.open(self.body.next_tick(), wide, is_a);
    }

    /// As the common ancestor, closing (ALGORITHM.md §9 step 3): as
    /// [`Pcu::up`] over the off-path children (`msg`, `from_child`,
    /// `others`), plus the collapse of `wide` (the b-path's coupled
    /// message, or where `c` is `b` (`is_b`) the a-path's).
    pub fn meet_close<'a>(
        &mut self,
        msg: &mut Up,
        from_child: bool,
        others: impl IntoIterator<Item = &'a Up>,
        wide: &Coupled,
        is_b: bool,
    ) -> Status {
        let tick = self.body.next_tick();
        let mut status = self.body.take_child(msg, from_child, true);
        if !status.is_fault() {
            status = self.body.close(tick, others, wide, is_b, msg);
        }
        self.finish_up(msg, tick, status)
    }

    /// After its down step, the common ancestor's coupled messages for the
    /// a-path and the b-path (ALGORITHM.md §9 step 4), for the down
    /// message `msg` it sent.
    pub fn meet_sides(&self, msg: &Down) -> (Coupled, Coupled) {
        self.body.sides(msg.tick, msg.status)
    }

    /// **Down** on a coupled path (ALGORITHM.md §9 step 4): as
    /// [`Pcu::down`], a joint's policy with its feedback on the other end's
    /// twist in `side`, `q̇ = k0 − kᵀ V_parent − k₂ᵀ V_o`; at `a`, the
    /// relative task learns `b`'s pose from `side`. `side` goes on to the
    /// on-path child unchanged.
    pub fn down_path(&mut self, msg: &mut Down, side: &Coupled, end: PathEnd) {
        if msg.status.is_pose_only() {
            return self.step_down(msg, None);
        }
        let status = self.body.receive_side(self.body.next_tick(), side, end);
        if status.is_fault() && !msg.status.is_fault() {
            msg.status = status;
        }
        self.step_down(msg, Some(side));
    }

    /// Applies a command of the handle that changes the PCU's own state: a
    /// joint's position, lock or halt, a task's reference or velocity
    /// target (each checked by the joint or the task), the root's most
    /// sweeps a tick. A halt is nothing to
    /// a PCU without a joint; any other command for another kind of PCU is
    /// [`Error::WrongPcu`], as are the commands the PCU's runner handles
    /// itself (a tick's begin, a pose pass, a shutdown, an injection).
    pub fn apply(&mut self, cmd: &Command) -> Result<(), Error> {
        match (cmd, &mut self.kind) {
            (Command::SetPosition(q), Kind::Joint(j)) => j.set_position(*q),
            (Command::SetLocked(locked), Kind::Joint(j)) => {
                j.set_locked(*locked);
                Ok(())
            }
            (Command::SetMaxSweeps(n), Kind::Root(r)) => r.set_max_sweeps(*n),
            (Command::Halt, _) => {
                self.halt();
                Ok(())
            }
            (Command::SetVelocity { slot, theta, rows }, _) => self
                .task_mut(*slot as usize)?
                .set_velocity_rows(theta, *rows as usize),
            (Command::SetReference { slot, reference }, _) => {
                self.task_mut(*slot as usize)?.set_reference(*reference)
            }
            _ => Err(Error::WrongPcu),
        }
    }

    /// Commands zero velocity now (between ticks): a stop. Nothing to a PCU
    /// without a joint.
    pub fn halt(&mut self) {
        if let Kind::Joint(j) = &mut self.kind {
            j.halt();
            self.body.twist = Twist::zeros();
        }
    }

    /// What its kind adds: its joint, the root's cost, or nothing.
    pub fn kind(&self) -> &Kind {
        &self.kind
    }

    /// Its joint, for a joint PCU.
    pub fn joint(&self) -> Option<&JointPcu> {
        match &self.kind {
            Kind::Joint(j) => Some(j),
            _ => None,
        }
    }

    /// Its joint, for a joint PCU.
    pub fn joint_mut(&mut self) -> Option<&mut JointPcu> {
        match &mut self.kind {
            Kind::Joint(j) => Some(j),
            _ => None,
        }
    }

    /// The root's part, for the root.
    pub fn root(&self) -> Option<&Root> {
        match &self.kind {
            Kind::Root(r) => Some(r),
            _ => None,
        }
    }

    /// The root's part, to set how many sweeps a tick may run; none for
    /// another kind.
    pub fn root_mut(&mut self) -> Option<&mut Root> {
        match &mut self.kind {
            Kind::Root(r) => Some(r),
            _ => None,
        }
    }

    /// Raises a fault in the root's name (for example, the runtime saw a
    /// neighbour time out): the next down pass stops every joint. Nothing
    /// to another PCU.
    pub fn raise(&mut self, status: Status) {
        if let Kind::Root(r) = &mut self.kind {
            r.raise(status);
        }
    }

    /// The PCU's address.
    pub fn id(&self) -> PcuId {
        self.body.id
    }

    /// The form of the costs it passes up.
    pub fn form(&self) -> Form {
        self.body.form
    }

    /// The network's priority levels: the costs its messages carry.
    pub fn levels(&self) -> usize {
        self.body.levels
    }

    /// The last tick whose down pass reached the PCU (the root: the last
    /// tick it opened).
    pub fn tick(&self) -> u64 {
        self.body.tick
    }

    /// Its link's world pose (valid after a pose has come down; the root's
    /// is the world frame).
    pub fn pose(&self) -> &Pose {
        &self.body.pose
    }

    /// Its link's spatial twist of the last tick.
    pub fn twist(&self) -> &Twist {
        &self.body.twist
    }

    /// The tasks on its link, in slot order.
    pub fn tasks(&self) -> &[Task] {
        &self.body.tasks
    }

    /// One task on its link, to change its reference.
    pub fn task_mut(&mut self, index: usize) -> Result<&mut Task, Error> {
        let count = self.body.tasks.len();
        self.body
            .tasks
            .get_mut(index)
            .ok_or(Error::NoSuchTask { index, count })
    }
}
