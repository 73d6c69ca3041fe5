//! The steps of a relative task's coupled paths (ALGORITHM.md §9) that every
//! kind of PCU shares, on its [`Body`]: what a PCU on a path adds to the
//! coupled message on its way up, and what the common ancestor does with it.

use super::body::{Body, Meet, Received};
use crate::levels::MAX_LEVELS;
use crate::message::{Cost, Coupled, FaultKind, Status, Up};
use crate::quadratic::{Form, Quadratic};
use crate::wide::Map;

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

impl Received for Coupled {
    fn status(&self) -> Status {
        self.status
    }
    fn tick(&self) -> u64 {
        self.tick
    }
    fn is_finite(&self, levels: usize) -> bool {
        Coupled::is_finite(self, levels)
    }
}

/// Status flag of a coupled message going up the b-path: its map is live.
pub(crate) const MAP: u32 = 8;

impl Body {
    /// The 6-dim cost of `V` at the body, per level: its off-path
    /// children's and its tasks' (the relative one excepted), as a Y node
    /// gathers them, and the flags its children carried up.
    fn six<'a>(
        &mut self,
        tick: u64,
        others: impl IntoIterator<Item = &'a Up>,
    ) -> Result<([Cost; MAX_LEVELS], Status), Status> {
        let mut acc = Up::empty(tick, self.form);
        let status = self.gather(tick, others, &mut acc);
        if status.is_fault() {
            return Err(status);
        }
        Ok((acc.cost, acc.status))
    }

    /// Puts the relative task's terms `‖θ̄ − B V_a + B V_b‖²` into `wide`
    /// (ALGORITHM.md §9 step 1), at the body's pose, at the task's level.
    fn add_relative(&mut self, wide: &mut Coupled) {
        let (form, pose) = (self.form, self.pose);
        for t in self.tasks.iter_mut().filter(|t| t.is_relative()) {
            let Some(cost) = wide.cost.get_mut(t.priority() as usize - 1) else {
                continue;
            };
            match form {
                Form::Information => {
                    let mut q = Quadratic::ZERO;
                    t.add_quadratic(&pose, &mut q);
                    cost.add_relative(form, &q, &[]);
                }
                Form::SquareRoot => {
                    let (rows, m) = t.factor_rows(&pose);
                    cost.add_relative(form, &Quadratic::ZERO, &rows[..m]);
                }
            }
        }
    }

    /// Checks a coupled message for `tick` and the body's form.
    fn accept_coupled(&self, tick: u64, msg: &Coupled) -> Status {
        let status = self.accept(tick, msg);
        if !status.is_fault() && msg.status.form() != self.form {
            Status::fault(FaultKind::WrongForm, self.id)
        } else {
            status
        }
    }

    /// Up at a PCU of a coupled path (ALGORITHM.md §9 steps 1 and 3),
    /// before any elimination: `wide` holds the on-path child's message
    /// (`Through`), the coupling message (`B`: its cost of `(V_c, V_b)`
    /// becomes one of `(V_b, V_c)`, the map starts at `G = I, F = 0, f = 0`
    /// and `b`'s pose is put in), or anything (`A`: the relative task's
    /// terms start it); the body's 6-dim costs are added in the first slot.
    pub(super) fn open_path<'a>(
        &mut self,
        tick: u64,
        others: impl IntoIterator<Item = &'a Up>,
        wide: &mut Coupled,
        end: PathEnd,
    ) -> Status {
        if end != PathEnd::A {
            let status = self.accept_coupled(tick, wide);
            if status.is_fault() {
                return status;
            }
        }
        let (six, carried) = match self.six(tick, others) {
            Ok(six) => six,
            Err(status) => return status,
        };
        let (form, levels) = (self.form, self.levels);
        if end == PathEnd::A {
            *wide = Coupled::empty(tick, form);
        }
        for (cost, six) in wide.cost[..levels].iter_mut().zip(&six) {
            if end == PathEnd::B {
                cost.swap(form);
            }
            cost.add_first(form, six);
        }
        match end {
            PathEnd::A => self.add_relative(wide),
            PathEnd::B => {
                wide.map = Map::identity();
                wide.status.flags |= MAP;
                wide.set_pose(&self.pose);
            }
            PathEnd::Through => {}
        }
        wide.status.carry(carried);
        Status::OK
    }

    /// The coupling pass through a b-path PCU (ALGORITHM.md §9 step 2): the
    /// message goes on to the on-path child as it came, or with the fault.
    pub(super) fn pass_coupling(&self, tick: u64, wide: &mut Coupled) {
        let status = self.accept_coupled(tick, wide);
        if status.is_fault() {
            *wide = Coupled::fault(tick, status);
        }
    }

    /// At the common ancestor `c`, opening (ALGORITHM.md §9 step 2): `wide`
    /// holds the a-path's cost of `(V_c, V_b)`, or, where `c` is `a`
    /// (`is_a`), is made from `c`'s relative task; it is then the coupling
    /// message for the b-path (or, where `c` is `b`, what [`Body::close`]
    /// collapses).
    pub(super) fn open(&mut self, tick: u64, wide: &mut Coupled, is_a: bool) {
        if is_a {
            *wide = Coupled::empty(tick, self.form);
            self.add_relative(wide);
            return;
        }
        self.pass_coupling(tick, wide);
    }

    /// At the common ancestor `c`, closing (ALGORITHM.md §9 step 3): `acc`,
    /// an empty message or the first off-path child's, gathers the other
    /// off-path children and `c`'s tasks (as [`Body::gather`]), then the
    /// collapse of `wide`'s cost of `(V_c, V_c)` — the b-path's, or where
    /// `c` is `b` (`is_b`) the a-path's. Keeps the map and `b`'s pose for
    /// the down pass; a relative task of `c`'s own (`c` is `a`) learns `b`'s
    /// pose.
    pub(super) fn close<'a>(
        &mut self,
        tick: u64,
        others: impl IntoIterator<Item = &'a Up>,
        wide: &Coupled,
        is_b: bool,
        acc: &mut Up,
    ) -> Status {
        let status = if is_b {
            self.accept_header(tick, wide)
        } else {
            self.accept_coupled(tick, wide)
        };
        if status.is_fault() {
            return status;
        }
        let status = self.gather(tick, others, acc);
        if status.is_fault() {
            return status;
        }
        acc.status.carry(wide.status);
        for (a, cost) in acc.cost[..self.levels].iter_mut().zip(&wide.cost) {
            if !a.add(&cost.collapse(self.form)) {
                return Status::fault(FaultKind::WrongForm, self.id);
            }
        }
        *self.meet = if is_b {
            Meet {
                map: Map::identity(),
                pose_b: self.pose,
            }
        } else {
            Meet {
                map: wide.map,
                pose_b: wide.pose(),
            }
        };
        let (pose_b, pose) = (self.meet.pose_b, self.pose);
        for t in self.tasks.iter_mut().filter(|t| t.is_relative()) {
            t.set_partner(&pose_b, &pose);
        }
        Status::OK
    }

    /// At the common ancestor, after its own down step (ALGORITHM.md §9 step
    /// 4): the coupled messages down the a-path (`V_b = (G + F) V_c + f` and
    /// `b`'s pose) and down the b-path (`V_c`, the body's twist), for the
    /// down message's `status`.
    pub(super) fn sides(&self, tick: u64, status: Status) -> (Coupled, Coupled) {
        let mut a = Coupled::fault(tick, status);
        let mut b = a;
        if !status.is_fault() {
            a.twist = self.meet.map.predict(&self.twist);
            a.set_pose(&self.meet.pose_b);
            b.twist = self.twist;
        }
        (a, b)
    }

    /// A coupled message that came down to a PCU of a path: the fault it
    /// holds or raises, and where the PCU is `a` its relative task learns
    /// `b`'s pose (with the body's own pose of the same tick).
    pub(super) fn receive_side(&mut self, tick: u64, side: &Coupled, end: PathEnd) -> Status {
        let status = self.accept(tick, side);
        if !status.is_fault() && end == PathEnd::A {
            let (pose_b, pose) = (side.pose(), self.pose);
            for t in self.tasks.iter_mut().filter(|t| t.is_relative()) {
                t.set_partner(&pose_b, &pose);
            }
        }
        status
    }
}
