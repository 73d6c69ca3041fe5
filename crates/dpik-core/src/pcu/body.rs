//! What every PCU has, whatever its kind ([`Body`]), and the steps every
//! kind shares: taking a received message (its status, tick, numbers and
//! form checked), the Y-node combine of children's costs and the body's
//! tasks (ALGORITHM.md §3, §3a), and keeping the parent's pose and twist on
//! the way down (§4).

use super::rows::Rows;
use crate::factor::Factor;
use crate::kinematics::Pose;
use crate::message::{Cost, Down, FaultKind, Kkt, PcuId, Reduction, Status, Sweep, Up};
use crate::quadratic::{Form, Quadratic};
use crate::screw::Twist;
use crate::task::Task;
use crate::wide::Map;
use alloc::boxed::Box;
use alloc::vec::Vec;

/// What every PCU has, whatever its kind.
#[derive(Clone, Debug)]
pub(crate) struct Body {
    pub(super) id: PcuId,
    /// The form of the costs it passes up (the network's, ALGORITHM.md §3a).
    pub(super) form: Form,
    /// The network's priority levels (ALGORITHM.md §10), 1 to
    /// [`crate::levels::MAX_LEVELS`]: the costs its messages carry.
    pub(super) levels: usize,
    /// The tasks on its link, in slot order.
    pub(super) tasks: Vec<Task>,
    /// The last tick whose down pass reached it.
    pub(super) tick: u64,
    /// Its link's world pose (the root's: the world frame).
    pub(super) pose: Pose,
    /// Its link's spatial twist of the last tick (the root's: 0).
    pub(super) twist: Twist,
    /// As the common ancestor of a relative task: what the down pass needs.
    ///
    /// Out of line (made with the PCU, never in a tick): only a relative
    /// task's common ancestor uses it, and kept in the body its 744 bytes
    /// would spread every PCU's tick state over more cache lines (a
    /// 100,000-joint chain ticks in 14 ms out of line, in 24 ms inline).
    pub(super) meet: Box<Meet>,
    /// Where the network keeps collision rows (ALGORITHM.md §12), its
    /// link's of the tick (out of line: made with the PCU, never in a
    /// tick), at the network's level 1, each task one level lower than its
    /// priority says.
    pub(super) rows: Option<Box<Rows>>,
}

/// What a receiver checks of any message: its status, tick and numbers
/// (of its network's `levels` levels).
pub(super) trait Received {
    fn status(&self) -> Status;
    fn tick(&self) -> u64;
    fn is_finite(&self, levels: usize) -> bool;
}

impl Received for Up {
    fn status(&self) -> Status {
        self.status
    }
    fn tick(&self) -> u64 {
        self.tick
    }
    fn is_finite(&self, levels: usize) -> bool {
        Up::is_finite(self, levels)
    }
}

impl Received for Reduction {
    fn status(&self) -> Status {
        self.status
    }
    fn tick(&self) -> u64 {
        self.tick
    }
    fn is_finite(&self, _: usize) -> bool {
        Reduction::is_finite(self)
    }
}

impl Received for Down {
    fn status(&self) -> Status {
        self.status
    }
    fn tick(&self) -> u64 {
        self.tick
    }
    fn is_finite(&self, _: usize) -> bool {
        Down::is_finite(self)
    }
}

impl Body {
    /// The number of the tick under way (the up pass of the next tick).
    #[inline]
    pub(super) fn next_tick(&self) -> u64 {
        self.tick + 1
    }

    /// Checks a received message for `tick`: the fault it carries, or one
    /// this PCU raises for a wrong tick or non-finite numbers.
    #[inline]
    pub(super) fn accept(&self, tick: u64, msg: &impl Received) -> Status {
        let status = self.accept_header(tick, msg);
        if !status.is_fault() && !msg.is_finite(self.levels) {
            Status::fault(FaultKind::NonFinite, self.id)
        } else {
            status
        }
    }

    /// [`Body::accept`] without the numbers: for a receiver that checks
    /// them on what it computes from them (a joint's elimination,
    /// [`crate::Quadratic::eliminate`]).
    #[inline]
    pub(super) fn accept_header(&self, tick: u64, msg: &impl Received) -> Status {
        if msg.status().is_fault() {
            msg.status()
        } else if msg.tick() != tick {
            Status::fault(FaultKind::TickMismatch, self.id)
        } else {
            Status::OK
        }
    }

    /// Checks a received up message for `tick` as [`Body::accept`] does
    /// (its numbers only if `numbers`), and that its cost is in this PCU's
    /// form (ALGORITHM.md §3a: one network, one form).
    #[inline]
    fn accept_up(&self, tick: u64, msg: &Up, numbers: bool) -> Status {
        let status = if numbers {
            self.accept(tick, msg)
        } else {
            self.accept_header(tick, msg)
        };
        if !status.is_fault() && msg.form() != self.form {
            Status::fault(FaultKind::WrongForm, self.id)
        } else {
            status
        }
    }

    /// The first child's up message of the tick under way, checked (its
    /// numbers too if `numbers`, see [`Body::accept_up`]); without one
    /// (`!from_child`) `msg` becomes the empty message of that tick.
    #[inline]
    pub(super) fn take_child(&self, msg: &mut Up, from_child: bool, numbers: bool) -> Status {
        let tick = self.next_tick();
        if from_child {
            self.accept_up(tick, msg, numbers)
        } else {
            *msg = Up::empty(tick, self.form);
            Status::OK
        }
    }

    /// A child's reduction of a sweep (ALGORITHM.md §12), checked (fault,
    /// tick, numbers) and combined into `sweep`, and its rows' sums (where
    /// the network keeps rows) into the second of `rows`; its fault, if
    /// any.
    pub(super) fn take_reduction(
        &self,
        tick: u64,
        msg: &Reduction,
        sweep: &mut Sweep,
        rows: Option<(&Kkt, &mut Kkt)>,
    ) -> Status {
        let mut status = self.accept(tick, msg);
        if let (false, Some((k, _))) = (status.is_fault(), &rows) {
            if !k.is_finite() {
                status = Status::fault(FaultKind::NonFinite, self.id);
            }
        }
        if !status.is_fault() {
            sweep.combine(&msg.sweep);
            if let Some((k, kkt)) = rows {
                kkt.combine(k);
            }
        }
        status
    }

    /// Its own part of a sweep's sums for the rows' multipliers
    /// (ALGORITHM.md §12): its tasks' wrench `Σ_t (P_t V − r_t)`, each
    /// task's own quadratic at the link's pose and sweep twist `V`, and
    /// its working rows.
    pub(super) fn add_kkt(&mut self, kkt: &mut Kkt) {
        let v = self.twist;
        for t in self.tasks.iter_mut().filter(|t| !t.is_relative()) {
            let mut q = Quadratic::ZERO;
            t.add_quadratic(&self.pose, &mut q);
            kkt.wrench += q.p.mul_vec(&v) - q.r;
        }
        if let Some(rows) = &self.rows {
            rows.add_to(self.id, kkt);
        }
    }

    /// The Y-node combine at the body (ALGORITHM.md §3, §3a), in place, at
    /// every level (§10): `acc` holds the first child's message (checked)
    /// or an empty one, in the body's form; adds the other children's costs
    /// in the order given, then each of the body's own tasks, at its pose,
    /// to its level's (a relative task's terms go into its coupled message
    /// instead, §9). Returns the first fault among them.
    #[inline]
    pub(super) fn gather<'a>(
        &mut self,
        tick: u64,
        others: impl IntoIterator<Item = &'a Up>,
        acc: &mut Up,
    ) -> Status {
        let wrong = Status::fault(FaultKind::WrongForm, self.id);
        if acc.form() != self.form {
            return wrong;
        }
        let levels = self.levels;
        for c in others {
            let status = self.accept_up(tick, c, true);
            if status.is_fault() {
                return status;
            }
            acc.status.carry(c.status);
            for (a, b) in acc.cost[..levels].iter_mut().zip(&c.cost) {
                if !a.add(b) {
                    return wrong;
                }
            }
        }
        // The working rows as equalities at level 1, above every task
        // (ALGORITHM.md §12), the tasks one level lower.
        let first = usize::from(self.rows.is_some());
        if let Some(rows) = &self.rows {
            if !rows.list().is_empty() {
                acc.status.flags |= Status::BOUNDED | Status::HELD;
            }
            for (_, r) in rows.working() {
                match &mut acc.cost[0] {
                    Cost::Information(q) => q.add_row(&r.c, 1.0, r.b),
                    Cost::SquareRoot(f) => f.add_rows(&mut [Factor::row(&r.c, 1.0, r.b)]),
                }
            }
        }
        for t in self.tasks.iter_mut().filter(|t| !t.is_relative()) {
            // A PCU's tasks are at its network's levels (Pcu::with_levels).
            let Some(cost) = acc.cost.get_mut(t.priority() as usize - 1 + first) else {
                return wrong;
            };
            match cost {
                Cost::Information(q) => t.add_quadratic(&self.pose, q),
                Cost::SquareRoot(f) => t.add_factor(&self.pose, f),
            }
        }
        Status::OK
    }

    /// A Y node's down step, and the part of every down step that keeps
    /// the parent's pose and twist: `msg` is forwarded unchanged unless it
    /// carries a fault this PCU raises.
    #[inline]
    pub(super) fn forward(&mut self, msg: &mut Down) {
        if msg.status.is_pose_only() {
            self.tick = msg.tick;
            self.pose = msg.pose();
            return;
        }
        let tick = self.next_tick();
        let status = self.accept(tick, msg);
        if status.is_fault() {
            self.tick = tick;
            self.twist = Twist::zeros();
            *msg = Down::new(tick, status, 0.0, &self.pose, &self.twist);
            return;
        }
        // A sweep's twist is the body's of that sweep; a decision's numbers
        // are no twist (ALGORITHM.md §12). Neither ends the tick.
        if msg.status.is_sweep() {
            self.twist = msg.twist;
        }
        if msg.status.is_in_sweeps() {
            return;
        }
        self.tick = tick;
        self.twist = msg.twist;
        self.pose = msg.pose();
        self.advance(msg.dt);
    }

    /// A tick of period `dt` (s) ran: the tasks' trajectory clocks advance.
    #[inline]
    pub(super) fn advance(&mut self, dt: f64) {
        for t in &mut self.tasks {
            t.advance(dt);
        }
    }
}

/// What the common ancestor `c` of a relative task keeps for the down pass:
/// the b-path's map `V_b = (G + F) V_c + f` and `b`'s pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Meet {
    pub(super) map: Map,
    pub(super) pose_b: Pose,
}

impl Default for Meet {
    fn default() -> Meet {
        Meet {
            map: Map::identity(),
            pose_b: Pose::identity(),
        }
    }
}
