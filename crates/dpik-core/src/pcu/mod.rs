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

mod joint;
mod root;
mod ynode;

pub use joint::JointPcu;
pub use root::Root;
pub use ynode::YNode;

use crate::kinematics::Pose;
use crate::message::{Down, FaultKind, PcuId, Status, Up};
use crate::quadratic::Quadratic;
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
    if msg.status().is_fault() {
        msg.status()
    } else if msg.tick() != tick {
        Status::fault(FaultKind::TickMismatch, id)
    } else if !msg.is_finite() {
        Status::fault(FaultKind::NonFinite, id)
    } else {
        Status::OK
    }
}

/// The Y-node combine at one body (ALGORITHM.md §3), in place: `acc` holds
/// the first child's message (checked by the caller); adds the other
/// children's quadratics in the order given, then the body's own tasks at
/// `pose`. Returns the first fault among them.
#[inline]
fn gather<'a>(
    id: PcuId,
    tick: u64,
    tasks: &mut [Task],
    pose: &Pose,
    others: impl IntoIterator<Item = &'a Up>,
    acc: &mut Quadratic,
) -> Status {
    for c in others {
        let status = accept(id, tick, c);
        if status.is_fault() {
            return status;
        }
        acc.add(&c.quadratic);
    }
    for t in tasks.iter_mut() {
        t.add_quadratic(pose, acc);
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
