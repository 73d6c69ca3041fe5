//! The three kinds of PCU (ALGORITHM.md §5). Each is a plain struct built from
//! its local parameters only, with two pure step functions: `up` (tips → root)
//! and `down` (root → tips). Whoever moves the messages (the sequential
//! executor, an actor runtime) calls exactly these.
//!
//! The step functions transform a message where it lies: a joint turns the
//! message its child sent into the one it sends (eliminating its own
//! variable from the quadratic, ALGORITHM.md §3), and the message its parent
//! sent into the one its child receives (§4). Nothing is copied on a chain;
//! a transport copies only where it must (into a shared-memory sample, or
//! at a Y node's fan-out).

mod coupled;
mod joint;
mod root;
mod ynode;

pub use coupled::PathEnd;
pub use joint::JointPcu;
pub use root::Root;
pub use ynode::YNode;

use crate::factor::Factor;
use crate::kinematics::Pose;
use crate::message::{Down, FaultKind, PcuId, Status, Up};
use crate::quadratic::{Form, Quadratic};
use crate::task::Task;
use crate::Error;

/// What a receiver checks of any message: its status, tick and numbers.
trait Received {
    fn status(&self) -> Status;
    fn tick(&self) -> u64;
    fn is_finite(&self) -> bool;
}

impl Received for Up {
    fn status(&self) -> Status {
        self.status
    }
    fn tick(&self) -> u64 {
        self.tick
    }
    fn is_finite(&self) -> bool {
        Up::is_finite(self)
    }
}

impl Received for Down {
    fn status(&self) -> Status {
        self.status
    }
    fn tick(&self) -> u64 {
        self.tick
    }
    fn is_finite(&self) -> bool {
        Down::is_finite(self)
    }
}

/// Checks a received message for `tick`: the fault it carries, or one `id`
/// raises for a wrong tick or non-finite numbers.
#[inline]
fn accept(id: PcuId, tick: u64, msg: &impl Received) -> Status {
    let status = accept_header(id, tick, msg);
    if !status.is_fault() && !msg.is_finite() {
        Status::fault(FaultKind::NonFinite, id)
    } else {
        status
    }
}

/// [`accept`] without the numbers: for a receiver that checks them on what
/// it computes from them (a joint's elimination, [`Quadratic::eliminate`]).
///
/// [`Quadratic::eliminate`]: crate::Quadratic::eliminate
#[inline]
fn accept_header(id: PcuId, tick: u64, msg: &impl Received) -> Status {
    if msg.status().is_fault() {
        msg.status()
    } else if msg.tick() != tick {
        Status::fault(FaultKind::TickMismatch, id)
    } else {
        Status::OK
    }
}

/// Checks a received up message for `tick` as [`accept`] does (its numbers
/// only if `numbers`), and that its cost is in the receiver's `form`
/// (ALGORITHM.md §3a: one network, one form).
#[inline]
fn accept_up(id: PcuId, tick: u64, form: Form, msg: &Up, numbers: bool) -> Status {
    let status = if numbers {
        accept(id, tick, msg)
    } else {
        accept_header(id, tick, msg)
    };
    if !status.is_fault() && msg.form() != form {
        Status::fault(FaultKind::WrongForm, id)
    } else {
        status
    }
}

/// The Y-node combine at one body (ALGORITHM.md §3, §3a), in place: `acc`
/// holds the first child's message (checked by the caller) or an empty one,
/// in `form`; adds the other children's costs in the order given, then the
/// body's own tasks at `pose`. Returns the first fault among them.
#[inline]
fn gather<'a>(
    id: PcuId,
    tick: u64,
    form: Form,
    tasks: &mut [Task],
    pose: &Pose,
    others: impl IntoIterator<Item = &'a Up>,
    acc: &mut Up,
) -> Status {
    if acc.form() != form {
        return Status::fault(FaultKind::WrongForm, id);
    }
    match form {
        Form::Information => combine(id, tick, form, tasks, pose, others, acc.quadratic_mut()),
        Form::SquareRoot => combine(id, tick, form, tasks, pose, others, acc.factor_mut()),
    }
}

/// The cost of one form, as [`gather`] combines it.
trait Cost: Sized {
    /// The cost an up message carries, if it is in this form.
    fn of(msg: &Up) -> Option<&Self>;
    /// A Y node's combine (ALGORITHM.md §3 or §3a).
    fn add(&mut self, other: &Self);
    /// A task's terms at its body's pose `pose`.
    fn add_task(&mut self, task: &mut Task, pose: &Pose);
}

impl Cost for Quadratic {
    fn of(msg: &Up) -> Option<&Self> {
        msg.quadratic()
    }
    fn add(&mut self, other: &Self) {
        Quadratic::add(self, other)
    }
    fn add_task(&mut self, task: &mut Task, pose: &Pose) {
        task.add_quadratic(pose, self)
    }
}

impl Cost for Factor {
    fn of(msg: &Up) -> Option<&Self> {
        msg.factor()
    }
    fn add(&mut self, other: &Self) {
        Factor::add(self, other)
    }
    fn add_task(&mut self, task: &mut Task, pose: &Pose) {
        task.add_factor(pose, self)
    }
}

/// [`gather`] in one form: the other children's costs, each checked, then
/// the body's tasks.
#[inline]
fn combine<'a, C: Cost>(
    id: PcuId,
    tick: u64,
    form: Form,
    tasks: &mut [Task],
    pose: &Pose,
    others: impl IntoIterator<Item = &'a Up>,
    acc: Option<&mut C>,
) -> Status {
    let Some(acc) = acc else {
        return Status::fault(FaultKind::WrongForm, id);
    };
    for c in others {
        match (accept_up(id, tick, form, c, true), C::of(c)) {
            (status, Some(cost)) if !status.is_fault() => acc.add(cost),
            (status, _) => return status,
        }
    }
    // A relative task's terms go into its coupled message (ALGORITHM.md §9).
    for t in tasks.iter_mut().filter(|t| !t.is_relative()) {
        acc.add_task(t, pose);
    }
    Status::OK
}

/// A tick of period `dt` (s) ran: the tasks' trajectory clocks advance.
#[inline]
fn advance(tasks: &mut [Task], dt: f64) {
    for t in tasks {
        t.advance(dt);
    }
}

fn task_mut(tasks: &mut [Task], index: usize) -> Result<&mut Task, Error> {
    let count = tasks.len();
    tasks
        .get_mut(index)
        .ok_or(Error::NoSuchTask { index, count })
}
