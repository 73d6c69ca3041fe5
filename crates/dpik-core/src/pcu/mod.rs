//! The three kinds of PCU (ALGORITHM.md §5). Each is a plain struct built from
//! its local parameters only, with two pure step functions: `up` (tips → root)
//! and `down` (root → tips). Whoever moves the messages (the sequential
//! executor, an actor runtime) calls exactly these.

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

/// The Y-node combine at one body (ALGORITHM.md §3): the sum of the children's
/// quadratics, in the order given, and of the body's own tasks at `pose`. The
/// first fault among the children travels on; a child's message of the wrong
/// tick or with non-finite numbers raises one, in `id`'s name.
fn gather<'a>(
    id: PcuId,
    tick: u64,
    tasks: &mut [Task],
    pose: &Pose,
    children: impl IntoIterator<Item = &'a Up>,
) -> (Quadratic, Status) {
    let mut acc = Quadratic::ZERO;
    let mut status = Status::OK;
    for c in children {
        if status.is_fault() {
            continue;
        }
        status = if c.status.is_fault() {
            c.status
        } else if c.tick != tick {
            Status::fault(FaultKind::TickMismatch, id)
        } else if !c.is_finite() {
            Status::fault(FaultKind::NonFinite, id)
        } else {
            acc.add(&c.quadratic());
            Status::OK
        };
    }
    for t in tasks.iter_mut() {
        t.add_quadratic(pose, &mut acc);
    }
    (acc, status)
}

/// Checks a received down message of a velocity tick: the fault it carries,
/// or one `id` raises for a wrong tick or non-finite numbers.
fn accept_down(id: PcuId, tick: u64, msg: &Down) -> Status {
    if msg.status.is_fault() {
        msg.status
    } else if msg.tick != tick {
        Status::fault(FaultKind::TickMismatch, id)
    } else if !msg.is_finite() {
        Status::fault(FaultKind::NonFinite, id)
    } else {
        Status::OK
    }
}

fn task_mut(tasks: &mut [Task], index: usize) -> Result<&mut Task, Error> {
    let count = tasks.len();
    tasks
        .get_mut(index)
        .ok_or(Error::NoSuchTask { index, count })
}
