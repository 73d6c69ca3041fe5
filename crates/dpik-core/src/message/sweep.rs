//! The messages of a tick's sweeps (ALGORITHM.md §12): the reduction that
//! goes up after a sweep ([`Reduction`]), and the root's decision that
//! comes down. On a transport both ride in the tick's two message types,
//! in numbers those messages do not use in their phase: a reduction in an
//! up message's first cost, a decision in a down message's twist (see
//! [`Up::reduction`], [`Down::decision`]); their status flags say which
//! they are.

use super::down::Down;
use super::status::{PcuId, Status};
use super::up::{Cost, Up};
use crate::kinematics::Pose;
use crate::quadratic::Quadratic;
use crate::screw::Twist;

/// What a sweep's up pass reduces (ALGORITHM.md §12, primal active set):
/// the first bound the step toward the sweep's `q̇` meets, and the held
/// joint whose multiplier has the wrong sign by the most. Each PCU adds its
/// joint's part ([`Sweep::combine`]); the result does not depend on the
/// order (ties go to the lower PCU index).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sweep {
    /// The longest step `α ∈ [0, 1]` from the iterate toward the sweep's
    /// `q̇` that keeps every free joint within its bounds (1: the whole
    /// step).
    pub alpha: f64,
    /// The joint whose bound cuts the step (where `alpha < 1`).
    pub join: Option<PcuId>,
    /// The largest wrong-signed multiplier of a joint held at a bound (cost
    /// per unit of `q̇`; 0 for none): releasing that joint lowers the cost.
    pub lambda: f64,
    /// The joint of `lambda`.
    pub leave: Option<PcuId>,
    /// A held joint's bound moved since its cost went up (the tick's period
    /// is not the one it assumed): the sweep must be redone.
    pub stale: bool,
}

impl Sweep {
    /// Nothing to report: the whole step, no multiplier of wrong sign.
    pub const WHOLE: Sweep = Sweep {
        alpha: 1.0,
        join: None,
        lambda: 0.0,
        leave: None,
        stale: false,
    };

    /// Adds another subtree's (or a joint's) part: the smaller step, the
    /// larger multiplier, ties to the lower PCU index.
    pub fn combine(&mut self, other: &Sweep) {
        let lower = |a: Option<PcuId>, b: Option<PcuId>| match (a, b) {
            (Some(a), Some(b)) => b.0 < a.0,
            (None, Some(_)) => true,
            _ => false,
        };
        if other.alpha < self.alpha || (other.alpha == self.alpha && lower(self.join, other.join)) {
            (self.alpha, self.join) = (other.alpha, other.join);
        }
        if other.lambda > self.lambda
            || (other.lambda == self.lambda && other.lambda > 0.0 && lower(self.leave, other.leave))
        {
            (self.lambda, self.leave) = (other.lambda, other.leave);
        }
        self.stale |= other.stale;
    }
}

/// A sweep's reduction as a PCU sends it to its parent: the tick, the
/// status (a fault travels as in any message) and its subtree's
/// [`Sweep`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reduction {
    /// The tick it belongs to.
    pub tick: u64,
    /// Flags and fault.
    pub status: Status,
    /// The subtree's reduction.
    pub sweep: Sweep,
}

impl Reduction {
    /// True if its numbers are finite.
    pub fn is_finite(&self) -> bool {
        self.sweep.alpha.is_finite() && self.sweep.lambda.is_finite()
    }
}

/// What the root decides after a sweep (ALGORITHM.md §12), for every joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// Every free joint's iterate moves by `alpha` toward its sweep's `q̇`.
    pub alpha: f64,
    /// Then the working set changes by one joint, or not at all.
    pub change: Change,
}

/// A change of the working set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Change {
    /// The joint's bound cut the step: it is held at that bound.
    Join(PcuId),
    /// The joint's multiplier has the wrong sign: it is free again.
    Leave(PcuId),
    /// None: the sweep is redone with the held joints' bounds of this
    /// tick's period ([`Sweep::stale`]).
    Redo,
}

/// A PCU index as a number of a message (`-1` for none), exactly.
fn id_number(id: Option<PcuId>) -> f64 {
    id.map_or(-1.0, |p| f64::from(p.0))
}

/// The PCU index of [`id_number`]; none for anything that is no index.
fn number_id(x: f64) -> Option<PcuId> {
    (x >= 0.0 && x <= f64::from(u32::MAX) && libm::trunc(x) == x).then_some(PcuId(x as u32))
}

impl Up {
    /// A sweep's reduction on the wire (flag [`Status::REDUCE`]): its
    /// numbers in the first cost's `γ` and `r` (`α, λ, join, leave,
    /// stale`).
    pub fn reduction(r: &Reduction) -> Up {
        let (tick, status, sweep) = (r.tick, r.status, &r.sweep);
        let mut q = Quadratic::ZERO;
        q.gamma = sweep.alpha;
        q.r[0] = sweep.lambda;
        q.r[1] = id_number(sweep.join);
        q.r[2] = id_number(sweep.leave);
        q.r[3] = f64::from(u8::from(sweep.stale));
        let mut up = Up::fault(tick, status);
        up.status.flags |= Status::REDUCE;
        up.cost[0] = Cost::Information(q);
        up
    }

    /// The reduction it carries, if it is one (a fault is one: it ends
    /// the tick whatever the phase), its status without the message's
    /// [`Status::REDUCE`].
    pub fn reduced(&self) -> Option<Reduction> {
        let tick = self.tick;
        let mut status = self.status;
        status.flags &= !Status::REDUCE;
        if status.is_fault() {
            let sweep = Sweep::WHOLE;
            return Some(Reduction {
                tick,
                status,
                sweep,
            });
        }
        let Cost::Information(q) = &self.cost[0] else {
            return None;
        };
        let sweep = Sweep {
            alpha: q.gamma,
            lambda: q.r[0],
            join: number_id(q.r[1]),
            leave: number_id(q.r[2]),
            stale: q.r[3] != 0.0,
        };
        self.status.is_reduction().then_some(Reduction {
            tick,
            status,
            sweep,
        })
    }
}

impl Down {
    /// The root's decision for `tick` (flag [`Status::DECIDE`]), in the
    /// twist's numbers (`α`, the change's kind and joint).
    pub fn decision(tick: u64, decision: &Decision) -> Down {
        let (kind, id) = match decision.change {
            Change::Join(p) => (0.0, Some(p)),
            Change::Leave(p) => (1.0, Some(p)),
            Change::Redo => (2.0, None),
        };
        let twist = Twist::new(decision.alpha, kind, id_number(id), 0.0, 0.0, 0.0);
        let status = Status {
            flags: Status::DECIDE,
            ..Status::OK
        };
        Down::new(tick, status, 0.0, &Pose::identity(), &twist)
    }

    /// The decision it carries, if it is one (a decision whose numbers are
    /// no decision is none).
    pub fn decided(&self) -> Option<Decision> {
        if !self.status.is_decision() {
            return None;
        }
        let t = &self.twist;
        let change = match (t[1], number_id(t[2])) {
            (0.0, Some(p)) => Change::Join(p),
            (1.0, Some(p)) => Change::Leave(p),
            (2.0, None) => Change::Redo,
            _ => return None,
        };
        (0.0..=1.0).contains(&t[0]).then_some(Decision {
            alpha: t[0],
            change,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reduction_and_a_decision_round_trip_through_their_messages() {
        let s = Sweep {
            alpha: 0.25,
            join: Some(PcuId(7)),
            lambda: 3.5,
            leave: None,
            stale: true,
        };
        let r = Reduction {
            tick: 9,
            status: Status::OK,
            sweep: s,
        };
        let up = Up::reduction(&r);
        assert_eq!(up.reduced(), Some(r));
        assert_eq!(Up::from_words(&up.to_frame()).unwrap().reduced(), Some(r));
        let cost = Up::empty(9, crate::quadratic::Form::Information);
        assert_eq!(cost.reduced(), None);
        for change in [
            Change::Join(PcuId(3)),
            Change::Leave(PcuId(0)),
            Change::Redo,
        ] {
            let d = Decision { alpha: 0.5, change };
            assert_eq!(Down::decision(4, &d).decided(), Some(d));
        }
        assert_eq!(Down::period(0.01).decided(), None);
    }

    #[test]
    fn a_reduction_does_not_depend_on_the_order_of_its_parts() {
        let parts = [
            Sweep {
                alpha: 0.5,
                join: Some(PcuId(4)),
                ..Sweep::WHOLE
            },
            Sweep {
                alpha: 0.5,
                join: Some(PcuId(2)),
                ..Sweep::WHOLE
            },
            Sweep {
                lambda: 2.0,
                leave: Some(PcuId(9)),
                ..Sweep::WHOLE
            },
            Sweep {
                lambda: 2.0,
                leave: Some(PcuId(5)),
                stale: true,
                ..Sweep::WHOLE
            },
        ];
        let fold = |order: &[usize]| {
            let mut acc = Sweep::WHOLE;
            for &i in order {
                acc.combine(&parts[i]);
            }
            acc
        };
        let a = fold(&[0, 1, 2, 3]);
        assert_eq!(a, fold(&[3, 2, 1, 0]));
        assert_eq!(a, fold(&[2, 0, 3, 1]));
        assert_eq!(
            (a.join, a.leave, a.stale),
            (Some(PcuId(2)), Some(PcuId(5)), true)
        );
    }
}
