//! The steps of a relative task's coupled paths (ALGORITHM.md §9) that every
//! kind of PCU shares: what a PCU on a path adds to the coupled message on
//! its way up, and what the common ancestor does with it.

use super::{accept, accept_header, gather, Received};
use crate::kinematics::Pose;
use crate::message::{Coupled, FaultKind, PcuId, Status, Up};
use crate::quadratic::{Form, Quadratic};
use crate::task::Task;
use crate::wide::{Map, SixCost};

/// Where a PCU sits on a relative task's coupled path (ALGORITHM.md §9), as
/// whoever wires the structure tells it with each message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathEnd {
    /// Between the ends: the on-path child's coupled message comes up.
    Through,
    /// At `a`, the body of the relative task: the coupled message starts.
    A,
    /// At `b`, the other body: the coupling message from the common ancestor
    /// turns into the b-path's up message.
    B,
}

/// What the common ancestor `c` of a relative task keeps for the down pass:
/// the b-path's map `V_b = (G + F) V_c + f` and `b`'s pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Meet {
    map: Map,
    pose_b: Pose,
}

impl Default for Meet {
    fn default() -> Meet {
        Meet {
            map: Map::identity(),
            pose_b: Pose::identity(),
        }
    }
}

impl Received for Coupled {
    fn status(&self) -> Status {
        self.status
    }
    fn tick(&self) -> u64 {
        self.tick
    }
    fn is_finite(&self) -> bool {
        Coupled::is_finite(self)
    }
}

/// Status flag of a coupled message going up the b-path: its map is live.
pub(crate) const MAP: u32 = 8;

/// The 6-dim cost of `V` at a body: its off-path children's and its tasks'
/// (the relative one excepted), as a Y node gathers them.
fn six<'a>(
    id: PcuId,
    tick: u64,
    form: Form,
    tasks: &mut [Task],
    pose: &Pose,
    others: impl IntoIterator<Item = &'a Up>,
) -> Result<Up, Status> {
    let mut acc = Up::empty(tick, form);
    let status = gather(id, tick, form, tasks, pose, others, &mut acc);
    if status.is_fault() {
        Err(status)
    } else {
        Ok(acc)
    }
}

fn six_cost(up: &Up) -> SixCost {
    match up.factor() {
        Some(f) => SixCost::Factor(*f),
        None => SixCost::Quadratic(up.quadratic().copied().unwrap_or(Quadratic::ZERO)),
    }
}

/// Puts the relative task's terms `‖θ̄ − B V_a + B V_b‖²` into `wide`
/// (ALGORITHM.md §9 step 1), at its body's pose.
fn add_relative(form: Form, tasks: &mut [Task], pose: &Pose, wide: &mut Coupled) {
    for t in tasks.iter_mut().filter(|t| t.is_relative()) {
        match form {
            Form::Information => {
                let mut q = Quadratic::ZERO;
                t.add_quadratic(pose, &mut q);
                wide.cost.add_relative(form, &q, &[]);
            }
            Form::SquareRoot => {
                let (rows, m) = t.factor_rows(pose);
                wide.cost.add_relative(form, &Quadratic::ZERO, &rows[..m]);
            }
        }
    }
}

/// Checks a coupled message for `tick` and `form`.
fn accept_coupled(id: PcuId, tick: u64, form: Form, msg: &Coupled) -> Status {
    let status = accept(id, tick, msg);
    if !status.is_fault() && msg.status.form() != form {
        Status::fault(FaultKind::WrongForm, id)
    } else {
        status
    }
}

/// Up at a PCU of a coupled path (ALGORITHM.md §9 steps 1 and 3), before any
/// elimination: `wide` holds the on-path child's message (`Through`), the
/// coupling message (`B`: its cost of `(V_c, V_b)` becomes one of
/// `(V_b, V_c)`, the map starts at `G = I, F = 0, f = 0` and `b`'s pose
/// `pose` is put in), or anything (`A`: the relative task's terms start
/// it); the body's 6-dim costs are added in the first slot.
#[allow(clippy::too_many_arguments)]
pub(crate) fn open_path<'a>(
    id: PcuId,
    tick: u64,
    form: Form,
    tasks: &mut [Task],
    pose: &Pose,
    others: impl IntoIterator<Item = &'a Up>,
    wide: &mut Coupled,
    end: PathEnd,
) -> Status {
    if end != PathEnd::A {
        let status = accept_coupled(id, tick, form, wide);
        if status.is_fault() {
            return status;
        }
    }
    let six = match six(id, tick, form, tasks, pose, others) {
        Ok(up) => six_cost(&up),
        Err(status) => return status,
    };
    match end {
        PathEnd::A => {
            *wide = Coupled::empty(tick, form);
            wide.cost.add_first(form, &six);
            add_relative(form, tasks, pose, wide);
        }
        PathEnd::B => {
            wide.cost.swap(form);
            wide.cost.add_first(form, &six);
            wide.map = Map::identity();
            wide.status.flags |= MAP;
            wide.set_pose(pose);
        }
        PathEnd::Through => wide.cost.add_first(form, &six),
    }
    Status::OK
}

/// The coupling pass through a b-path PCU (ALGORITHM.md §9 step 2): the
/// message goes on to the on-path child as it came, or with the fault.
pub(crate) fn pass_coupling(id: PcuId, tick: u64, form: Form, wide: &mut Coupled) {
    let status = accept_coupled(id, tick, form, wide);
    if status.is_fault() {
        *wide = Coupled::fault(tick, status);
    }
}

/// At the common ancestor `c`, opening (ALGORITHM.md §9 step 2): `wide`
/// holds the a-path's cost of `(V_c, V_b)`, or, where `c` is `a`
/// (`is_a`), is made from `c`'s relative task; it is then the coupling
/// message for the b-path (or, where `c` is `b`, what [`close`] collapses).
pub(crate) fn open(
    id: PcuId,
    tick: u64,
    form: Form,
    tasks: &mut [Task],
    pose: &Pose,
    wide: &mut Coupled,
    is_a: bool,
) {
    if is_a {
        *wide = Coupled::empty(tick, form);
        add_relative(form, tasks, pose, wide);
        return;
    }
    pass_coupling(id, tick, form, wide);
}

/// At the common ancestor `c`, closing (ALGORITHM.md §9 step 3): `acc`, an
/// empty message or the first off-path child's, gathers the other off-path
/// children and `c`'s tasks (as [`gather`]), then the collapse of `wide`'s
/// cost of `(V_c, V_c)` — the b-path's, or where `c` is `b` (`is_b`) the
/// a-path's. Keeps the map and `b`'s pose for the down pass; a relative
/// task of `c`'s own (`c` is `a`) learns `b`'s pose.
#[allow(clippy::too_many_arguments)]
pub(crate) fn close<'a>(
    id: PcuId,
    tick: u64,
    form: Form,
    tasks: &mut [Task],
    pose: &Pose,
    others: impl IntoIterator<Item = &'a Up>,
    wide: &Coupled,
    is_b: bool,
    acc: &mut Up,
    meet: &mut Meet,
) -> Status {
    let status = if is_b {
        accept_header(id, tick, wide)
    } else {
        accept_coupled(id, tick, form, wide)
    };
    if status.is_fault() {
        return status;
    }
    let status = gather(id, tick, form, tasks, pose, others, acc);
    if status.is_fault() {
        return status;
    }
    let added = match wide.cost.collapse(form) {
        SixCost::Quadratic(q) => acc.quadratic_mut().map(|a| a.add(&q)),
        SixCost::Factor(f) => acc.factor_mut().map(|a| a.add(&f)),
    };
    if added.is_none() {
        return Status::fault(FaultKind::WrongForm, id);
    }
    if is_b {
        meet.map = Map::identity();
        meet.pose_b = *pose;
    } else {
        meet.map = wide.map;
        meet.pose_b = wide.pose();
    }
    for t in tasks.iter_mut().filter(|t| t.is_relative()) {
        t.set_partner(&meet.pose_b, pose);
    }
    Status::OK
}

/// At the common ancestor, after its own down step (ALGORITHM.md §9 step
/// 4): the coupled messages down the a-path (`V_b = (G + F) V_c + f` and
/// `b`'s pose) and down the b-path (`V_c`), for `c`'s twist `v_c` and the
/// down message's `status`.
pub(crate) fn sides(
    meet: &Meet,
    tick: u64,
    status: Status,
    v_c: &crate::Twist,
) -> (Coupled, Coupled) {
    let mut a = Coupled::fault(tick, status);
    let mut b = a;
    if !status.is_fault() {
        a.twist = meet.map.predict(v_c);
        a.set_pose(&meet.pose_b);
        b.twist = *v_c;
    }
    (a, b)
}

/// A coupled message that came down to a PCU of a path: the fault it holds
/// or raises, and where the PCU is `a` its relative task learns `b`'s pose
/// (with the body's own pose `pose` of the same tick).
pub(crate) fn receive_side(
    id: PcuId,
    tick: u64,
    side: &Coupled,
    tasks: &mut [Task],
    pose: &Pose,
    end: PathEnd,
) -> Status {
    let status = accept(id, tick, side);
    if !status.is_fault() && end == PathEnd::A {
        for t in tasks.iter_mut().filter(|t| t.is_relative()) {
            t.set_partner(&side.pose(), pose);
        }
    }
    status
}
