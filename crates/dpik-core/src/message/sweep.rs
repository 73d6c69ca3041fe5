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
use crate::screw::Twist;

/// The most collision rows a network's working set holds at once
/// (ALGORITHM.md §12): what a sweep's reduction carries of them.
pub const MAX_ROWS: usize = 6;

/// A collision row where it lives: the PCU whose link it is on, and its
/// slot among that link's rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowId {
    /// The PCU.
    pub pcu: PcuId,
    /// The row's slot at that PCU.
    pub slot: u8,
}

impl RowId {
    /// As a number of a message, exactly (`256 pcu + slot`).
    fn number(self) -> f64 {
        f64::from(self.pcu.0) * 256.0 + f64::from(self.slot)
    }

    /// The id of [`RowId::number`]; none for anything that is no id.
    fn of_number(x: f64) -> Option<RowId> {
        let ok = x >= 0.0 && x < 256.0 * (f64::from(u32::MAX) + 1.0) && libm::trunc(x) == x;
        ok.then(|| RowId {
            pcu: PcuId((x / 256.0) as u32),
            slot: (x % 256.0) as u8,
        })
    }
}

/// What a sweep's up pass reduces (ALGORITHM.md §12, primal active set):
/// the first bound or collision row the step toward the sweep's `q̇`
/// meets, and the held joint whose multiplier has the wrong sign by the
/// most. Each PCU adds its part ([`Sweep::combine`]); the result does not
/// depend on the order (ties go to the lower PCU index, a joint's bound
/// before its link's rows).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sweep {
    /// The longest step `α ∈ [0, 1]` from the iterate toward the sweep's
    /// `q̇` that keeps every free joint within its bounds and every row
    /// outside the working set satisfied (1: the whole step).
    pub alpha: f64,
    /// The joint whose bound (or the PCU whose row) cuts the step (where
    /// `alpha < 1`).
    pub join: Option<PcuId>,
    /// Where a row cuts it: its slot at `join` (none: the joint's bound).
    pub join_row: Option<u8>,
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
        join_row: None,
        lambda: 0.0,
        leave: None,
        stale: false,
    };

    /// Adds another subtree's (or a joint's) part: the smaller step, the
    /// larger multiplier, ties to the lower PCU index (and slot). True if
    /// `other`'s step (and what cuts it) is the one kept.
    pub fn combine(&mut self, other: &Sweep) -> bool {
        let lower = |a: Option<PcuId>, b: Option<PcuId>| match (a, b) {
            (Some(a), Some(b)) => b.0 < a.0,
            (None, Some(_)) => true,
            _ => false,
        };
        let slot = |r: Option<u8>| r.map_or(-1, i32::from);
        let before = |s: &Sweep, o: &Sweep| {
            lower(s.join, o.join) || (s.join == o.join && slot(o.join_row) < slot(s.join_row))
        };
        let won = other.alpha < self.alpha || (other.alpha == self.alpha && before(self, other));
        if won {
            (self.alpha, self.join, self.join_row) = (other.alpha, other.join, other.join_row);
        }
        if other.lambda > self.lambda
            || (other.lambda == self.lambda && other.lambda > 0.0 && lower(self.leave, other.leave))
        {
            (self.lambda, self.leave) = (other.lambda, other.leave);
        }
        self.stale |= other.stale;
        won
    }
}

/// What a sweep's up pass sums for the working rows' multipliers by the
/// KKT identity (ALGORITHM.md §12): at the working set's optimum `∇f =
/// A_Wᵀ λ` over the free joints, so `G λ = h` with `G = Σ_i a_i a_iᵀ`,
/// `h = Σ_i a_i ∂_i f`, `a_{r,i} = c_rᵀ s_i` (row `r`'s part of joint
/// `i`'s screw), both sums over the free joints; `∂_i f = 2 (s_iᵀ w_i +
/// μ_i q̇_i)`, `w_i` the subtree's task wrench. Each PCU adds its part:
/// its link's tasks' wrench and working rows, then its free joint's terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kkt {
    /// `Σ_t (P_t V_t − r_t)` over the subtree's tasks (each task's own
    /// quadratic at its link's sweep twist `V_t`, world frame): half their
    /// cost's gradient in a twist common to all of them.
    pub wrench: Twist,
    /// The subtree's working rows (at most [`MAX_ROWS`]).
    pub count: usize,
    /// Each one's id.
    pub ids: [RowId; MAX_ROWS],
    /// Each one's `c` (`cᵀ V_link ≥ b`, world frame, angular first).
    pub c: [Twist; MAX_ROWS],
    /// `h_r` over the subtree's free joints.
    pub h: [f64; MAX_ROWS],
    /// `G` over the subtree's free joints, its upper triangle by rows.
    pub gram: [f64; MAX_ROWS * (MAX_ROWS + 1) / 2],
    /// A joint held at a bound whose multiplier needs the rows' (its
    /// subtree alone cannot keep the working rows) has not had them.
    pub unpriced: bool,
    /// The working rows were more than [`MAX_ROWS`]: some are not here.
    pub overflow: bool,
    /// The sweep's iterate violates a row (of the working set or not).
    pub infeasible: bool,
}

/// The index of `G[r][s]`, `r ≤ s`, in [`Kkt::gram`].
pub(crate) fn gram_index(r: usize, s: usize) -> usize {
    let (r, s) = if r <= s { (r, s) } else { (s, r) };
    r * MAX_ROWS - r * (r.saturating_sub(1)) / 2 + (s - r)
}

impl Kkt {
    /// Nothing summed: no task, no row.
    pub const EMPTY: Kkt = Kkt {
        wrench: Twist::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        count: 0,
        ids: [RowId {
            pcu: PcuId(0),
            slot: 0,
        }; MAX_ROWS],
        c: [Twist::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0); MAX_ROWS],
        h: [0.0; MAX_ROWS],
        gram: [0.0; MAX_ROWS * (MAX_ROWS + 1) / 2],
        unpriced: false,
        overflow: false,
        infeasible: false,
    };

    /// Adds another subtree's part: the wrenches add, the rows follow
    /// this one's (no joint below either subtree moves the other's rows:
    /// their `G` entries across are 0).
    pub fn combine(&mut self, other: &Kkt) {
        self.wrench += other.wrench;
        self.unpriced |= other.unpriced;
        self.overflow |= other.overflow;
        self.infeasible |= other.infeasible;
        let base = self.count;
        for r in 0..other.count {
            if self.count == MAX_ROWS {
                self.overflow = true;
                break;
            }
            let k = self.count;
            (self.ids[k], self.c[k], self.h[k]) = (other.ids[r], other.c[r], other.h[r]);
            for s in r..other.count.min(MAX_ROWS - base) {
                self.gram[gram_index(k, base + s)] = other.gram[gram_index(r, s)];
            }
            self.count += 1;
        }
    }

    /// Adds a working row of the subtree's own link.
    pub fn push(&mut self, id: RowId, c: &Twist) {
        if self.count == MAX_ROWS {
            self.overflow = true;
            return;
        }
        let k = self.count;
        (self.ids[k], self.c[k], self.h[k]) = (id, *c, 0.0);
        for s in k..MAX_ROWS {
            self.gram[gram_index(k, s)] = 0.0;
        }
        self.count += 1;
    }

    /// A free joint's terms: `a_r = c_rᵀ s`, `G += a aᵀ`, `h += a ∂f`
    /// with `∂f = 2 (sᵀ w + μ q̇)` at its sweep's `q̇`.
    pub fn add_free_joint(&mut self, s: &Twist, mu: f64, qdot: f64) {
        if self.count == 0 {
            return;
        }
        let a = self.row_parts(s);
        let df = 2.0 * (s.dot(&self.wrench) + mu * qdot);
        for (h, a) in self.h.iter_mut().zip(&a).take(self.count) {
            *h += a * df;
        }
        for r in 0..self.count {
            for s in r..self.count {
                self.gram[gram_index(r, s)] += a[r] * a[s];
            }
        }
    }

    /// `a_r = c_rᵀ s` of each working row, for a joint of screw `s`.
    fn row_parts(&self, s: &Twist) -> [f64; MAX_ROWS] {
        let mut a = [0.0; MAX_ROWS];
        for (a, c) in a.iter_mut().zip(&self.c).take(self.count) {
            *a = c.dot(s);
        }
        a
    }

    /// The rows' multipliers `λ = G⁻¹ h` (ALGORITHM.md §12), by Cholesky
    /// in the rows' order with `last` (a row's index) moved to the end;
    /// where a row adds no rank to those before it (less than
    /// [`ROW_RANK_TOLERANCE`] of its `a` lies outside their span over the free
    /// joints), `Err` with its index: it has no multiplier of its own.
    pub fn multipliers(&self, last: Option<usize>) -> Result<[f64; MAX_ROWS], usize> {
        let n = self.count;
        let mut order: [usize; MAX_ROWS] = core::array::from_fn(|k| k);
        if let Some(j) = last.filter(|&j| j < n) {
            order[j..n].rotate_left(1);
        }
        let g = |r: usize, s: usize| self.gram[gram_index(order[r], order[s])];
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let mut l = [[0.0; MAX_ROWS]; MAX_ROWS];
        for j in 0..n {
            let d = g(j, j) - dot(&l[j][..j], &l[j][..j]);
            if d.is_nan() || d <= ROW_RANK_TOLERANCE * g(j, j) {
                return Err(order[j]);
            }
            l[j][j] = libm::sqrt(d);
            for i in j + 1..n {
                l[i][j] = (g(j, i) - dot(&l[i][..j], &l[j][..j])) / l[j][j];
            }
        }
        // L y = h, then Lᵀ λ = y, in the order of the factor.
        let mut y = [0.0; MAX_ROWS];
        for i in 0..n {
            y[i] = (self.h[order[i]] - dot(&l[i][..i], &y[..i])) / l[i][i];
        }
        let mut x = [0.0; MAX_ROWS];
        for i in (0..n).rev() {
            let below: f64 = (i + 1..n).map(|k| l[k][i] * x[k]).sum();
            x[i] = (y[i] - below) / l[i][i];
        }
        let mut lambda = [0.0; MAX_ROWS];
        for (i, &r) in order[..n].iter().enumerate() {
            lambda[r] = x[i];
        }
        Ok(lambda)
    }

    /// True if its numbers are finite.
    pub fn is_finite(&self) -> bool {
        crate::error::all_finite(self.wrench.as_slice())
            && self
                .c
                .iter()
                .all(|c| crate::error::all_finite(c.as_slice()))
            && crate::error::all_finite(&self.h)
            && crate::error::all_finite(&self.gram)
    }
}

/// A row joins the working set only where at least this fraction of its
/// `a` (over the free joints) lies outside the other working rows' span:
/// in exact arithmetic a row that cuts a step always does (the step keeps
/// the working rows and moves that row), so one below it cut the step by
/// rounding (ALGORITHM.md §12: keep the working set independent).
pub const ROW_RANK_TOLERANCE: f64 = 1e-10;

/// A sweep's reduction as a PCU sends it to its parent: the tick, the
/// status (a fault travels as in any message) and its subtree's [`Sweep`];
/// in a network that keeps collision rows its [`Kkt`] sums go beside it
/// ([`crate::Pcu::reduce_rows`], [`Up::reduction`]).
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

/// The working rows' multipliers, as the root sends them to the joints
/// held at a bound whose multipliers need them (ALGORITHM.md §12).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prices {
    /// How many.
    pub count: usize,
    /// Each row's id.
    pub ids: [RowId; MAX_ROWS],
    /// Each row's multiplier `λ_r`.
    pub lambda: [f64; MAX_ROWS],
}

impl Prices {
    /// No row's.
    pub const NONE: Prices = Prices {
        count: 0,
        ids: [RowId {
            pcu: PcuId(0),
            slot: 0,
        }; MAX_ROWS],
        lambda: [0.0; MAX_ROWS],
    };

    /// The multiplier of row `id`, if it is one of them.
    pub fn of(&self, id: RowId) -> Option<f64> {
        let n = self.count.min(MAX_ROWS);
        (self.ids[..n].iter().position(|&i| i == id)).map(|k| self.lambda[k])
    }
}

/// What the root decides after a sweep (ALGORITHM.md §12), for every joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// Every free joint's iterate moves by `alpha` toward its sweep's `q̇`.
    pub alpha: f64,
    /// Then the working set changes by one joint or row, or not at all.
    pub change: Change,
}

/// A change of the working set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Change {
    /// The joint's bound cut the step: it is held at that bound.
    Join(PcuId),
    /// The joint's multiplier has the wrong sign: it is free again.
    Leave(PcuId),
    /// None: the sweep is redone with the held joints' bounds of this
    /// tick's period ([`Sweep::stale`]).
    Redo,
    /// The row cut the step: it is held as an equality.
    JoinRow(RowId),
    /// The row's multiplier has the wrong sign: it is an inequality again.
    LeaveRow(RowId),
    /// The row adds no rank to the working set (to rounding, it is the
    /// others' combination): it leaves and takes no part in the rest of
    /// the tick's sweeps, which it would cut at no step to join again.
    Degenerate(RowId),
    /// None: the sweep is redone with the rows' multipliers known to the
    /// held joints that need them ([`Kkt::unpriced`]).
    Price(Prices),
    /// Every row leaves the working set, with no step: the first sweep's
    /// `q̇` with the rows the tick started with (the last tick's) held is
    /// not feasible, and they do not hold at the iterate; where the iterate
    /// (with the held joints at their bounds) violates a row (`zero`),
    /// every joint is free again and its iterate starts again from 0 moved
    /// into its bounds.
    Cold {
        /// Start the iterate again from 0.
        zero: bool,
    },
}

/// A PCU index as a number of a message (`-1` for none), exactly.
fn id_number(id: Option<PcuId>) -> f64 {
    id.map_or(-1.0, |p| f64::from(p.0))
}

/// The PCU index of [`id_number`]; none for anything that is no index.
fn number_id(x: f64) -> Option<PcuId> {
    (x >= 0.0 && x <= f64::from(u32::MAX) && libm::trunc(x) == x).then_some(PcuId(x as u32))
}

/// Where a reduction's numbers lie on the wire: the sweep's seven, the
/// wrench, then per working row its id, `h` and `c`, and `G`, in the
/// first three levels' costs: a network that keeps rows carries its
/// reductions in frames of at least three levels.
const IDS: usize = 13;
const H: usize = IDS + MAX_ROWS;
const GRAM: usize = H + MAX_ROWS;
const C: usize = GRAM + MAX_ROWS * (MAX_ROWS + 1) / 2;
const WIRE: usize = 3 * 29;
const _: () = assert!(C + 6 * MAX_ROWS <= WIRE);
// A price decision's (id, λ) pairs fill the pose's twelve numbers.
const _: () = assert!(2 * MAX_ROWS <= 12);

impl Up {
    /// A sweep's reduction and its rows' sums on the wire (flag
    /// [`Status::REDUCE`]; [`Kkt::EMPTY`] where the network keeps no
    /// rows): their numbers in the first three costs (the second and third
    /// only where there are rows: a network that keeps them carries its
    /// reductions in frames of at least three levels).
    pub fn reduction(r: &Reduction, k: &Kkt) -> Up {
        let (tick, status, sweep) = (r.tick, r.status, &r.sweep);
        let mut x = [0.0; WIRE];
        let flags = u8::from(sweep.stale)
            | u8::from(k.unpriced) << 1
            | u8::from(k.overflow) << 2
            | u8::from(k.infeasible) << 3;
        x[..7].copy_from_slice(&[
            sweep.alpha,
            sweep.lambda,
            id_number(sweep.join),
            sweep.join_row.map_or(-1.0, f64::from),
            id_number(sweep.leave),
            f64::from(flags),
            k.count as f64,
        ]);
        x[7..13].copy_from_slice(k.wrench.as_slice());
        for r in 0..k.count.min(MAX_ROWS) {
            x[IDS + r] = k.ids[r].number();
            x[H + r] = k.h[r];
            x[C + 6 * r..C + 6 * r + 6].copy_from_slice(k.c[r].as_slice());
        }
        x[GRAM..C].copy_from_slice(&k.gram);
        let mut up = Up::fault(tick, status);
        up.status.flags |= Status::REDUCE;
        for (cost, numbers) in up.cost.iter_mut().zip(x.chunks_exact(29)) {
            let mut q = [0.0; 29];
            q.copy_from_slice(numbers);
            *cost = Cost::Information(bytemuck::cast(q));
        }
        up
    }

    /// The reduction and rows' sums it carries, if it is one (a fault is
    /// one: it ends the tick whatever the phase), its status without the
    /// message's [`Status::REDUCE`].
    pub fn reduced(&self) -> Option<(Reduction, Kkt)> {
        let tick = self.tick;
        let mut status = self.status;
        status.flags &= !Status::REDUCE;
        if status.is_fault() {
            let sweep = Sweep::WHOLE;
            let r = Reduction {
                tick,
                status,
                sweep,
            };
            return Some((r, Kkt::EMPTY));
        }
        if !self.status.is_reduction() {
            return None;
        }
        let mut x = [0.0; WIRE];
        for (cost, numbers) in self.cost.iter().zip(x.chunks_exact_mut(29)) {
            let Cost::Information(q) = cost else {
                return None;
            };
            numbers.copy_from_slice(&bytemuck::cast::<_, [f64; 29]>(*q));
        }
        let flags = x[5] as u8;
        let count = x[6] as usize;
        if x[6] < 0.0 || libm::trunc(x[6]) != x[6] || count > MAX_ROWS {
            return None;
        }
        let sweep = Sweep {
            alpha: x[0],
            lambda: x[1],
            join: number_id(x[2]),
            join_row: number_id(x[3]).and_then(|p| u8::try_from(p.0).ok()),
            leave: number_id(x[4]),
            stale: flags & 1 != 0,
        };
        let mut kkt = Kkt {
            wrench: Twist::from_column_slice(&x[7..13]),
            count,
            unpriced: flags & 2 != 0,
            overflow: flags & 4 != 0,
            infeasible: flags & 8 != 0,
            ..Kkt::EMPTY
        };
        for r in 0..count {
            kkt.ids[r] = RowId::of_number(x[IDS + r])?;
            kkt.h[r] = x[H + r];
            kkt.c[r] = Twist::from_column_slice(&x[C + 6 * r..C + 6 * r + 6]);
        }
        kkt.gram.copy_from_slice(&x[GRAM..C]);
        let r = Reduction {
            tick,
            status,
            sweep,
        };
        Some((r, kkt))
    }
}

impl Down {
    /// The root's decision for `tick` (flag [`Status::DECIDE`]): `α`, the
    /// change's kind and joint or row in the twist's numbers, the rows'
    /// multipliers of [`Change::Price`] in the pose's.
    pub fn decision(tick: u64, decision: &Decision) -> Down {
        let none = -1.0;
        let (kind, id, slot) = match decision.change {
            Change::Join(p) => (0.0, id_number(Some(p)), none),
            Change::Leave(p) => (1.0, id_number(Some(p)), none),
            Change::Redo => (2.0, none, none),
            Change::JoinRow(r) => (3.0, id_number(Some(r.pcu)), f64::from(r.slot)),
            Change::LeaveRow(r) => (4.0, id_number(Some(r.pcu)), f64::from(r.slot)),
            Change::Degenerate(r) => (6.0, id_number(Some(r.pcu)), f64::from(r.slot)),
            Change::Cold { zero } => (7.0, none, f64::from(u8::from(zero))),
            Change::Price(p) => (5.0, p.count as f64, none),
        };
        let twist = Twist::new(decision.alpha, kind, id, slot, 0.0, 0.0);
        let status = Status {
            flags: Status::DECIDE,
            ..Status::OK
        };
        let mut down = Down::new(tick, status, 0.0, &Pose::identity(), &twist);
        if let Change::Price(p) = &decision.change {
            let mut x = [0.0; 12];
            for r in 0..p.count.min(MAX_ROWS) {
                (x[2 * r], x[2 * r + 1]) = (p.ids[r].number(), p.lambda[r]);
            }
            down.rotation.as_mut_slice().copy_from_slice(&x[..9]);
            down.translation.as_mut_slice().copy_from_slice(&x[9..]);
        }
        down
    }

    /// The decision it carries, if it is one (a decision whose numbers are
    /// no decision is none).
    pub fn decided(&self) -> Option<Decision> {
        if !self.status.is_decision() {
            return None;
        }
        let t = &self.twist;
        let row = |pcu: Option<PcuId>| {
            let slot = u8::try_from(number_id(t[3])?.0).ok()?;
            Some(RowId { pcu: pcu?, slot })
        };
        let change = match (t[1], number_id(t[2])) {
            (0.0, Some(p)) => Change::Join(p),
            (1.0, Some(p)) => Change::Leave(p),
            (2.0, None) => Change::Redo,
            (3.0, p) => Change::JoinRow(row(p)?),
            (4.0, p) => Change::LeaveRow(row(p)?),
            (6.0, p) => Change::Degenerate(row(p)?),
            (7.0, None) if t[3] == 0.0 || t[3] == 1.0 => Change::Cold { zero: t[3] == 1.0 },
            (5.0, Some(n)) if n.0 as usize <= MAX_ROWS => {
                let mut x = [0.0; 12];
                x[..9].copy_from_slice(self.rotation.as_slice());
                x[9..].copy_from_slice(self.translation.as_slice());
                let mut p = Prices {
                    count: n.0 as usize,
                    ids: [RowId {
                        pcu: PcuId(0),
                        slot: 0,
                    }; MAX_ROWS],
                    lambda: [0.0; MAX_ROWS],
                };
                for r in 0..p.count {
                    (p.ids[r], p.lambda[r]) = (RowId::of_number(x[2 * r])?, x[2 * r + 1]);
                }
                Change::Price(p)
            }
            _ => return None,
        };
        (0.0..=1.0).contains(&t[0]).then_some(Decision {
            alpha: t[0],
            change,
        })
    }

    /// In a sweep (ALGORITHM.md §12): the twist the iterate gives the
    /// link, `Σ s_j x_j` over its joints (world frame), carried in the
    /// first two columns of the pose's rotation (a sweep moves no pose).
    pub fn iterate(&self) -> Twist {
        Twist::from_column_slice(&self.rotation.as_slice()[..6])
    }

    /// Sets [`Down::iterate`].
    pub fn set_iterate(&mut self, v: &Twist) {
        self.rotation.as_mut_slice()[..6].copy_from_slice(v.as_slice());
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
            join_row: None,
            lambda: 3.5,
            leave: None,
            stale: true,
        };
        let mut kkt = Kkt::EMPTY;
        for (k, pcu) in [3u32, 9].into_iter().enumerate() {
            let c = Twist::from_fn(|i, _| (i + 7 * k) as f64 - 2.5);
            kkt.push(
                RowId {
                    pcu: PcuId(pcu),
                    slot: k as u8 + 1,
                },
                &c,
            );
        }
        kkt.add_free_joint(&Twist::new(0.1, 0.2, 0.3, 1.0, 0.0, -1.0), 0.5, 0.25);
        kkt.wrench = Twist::new(1.0, -2.0, 3.0, 0.0, 0.5, 0.25);
        kkt.unpriced = true;
        let r = Reduction {
            tick: 9,
            status: Status::OK,
            sweep: Sweep {
                join_row: Some(2),
                ..s
            },
        };
        let up = Up::reduction(&r, &kkt);
        assert_eq!(up.reduced(), Some((r, kkt)));
        assert_eq!(
            Up::from_words(&up.to_frame()).unwrap().reduced(),
            Some((r, kkt))
        );
        let cost = Up::empty(9, crate::quadratic::Form::Information);
        assert_eq!(cost.reduced(), None);
        let row = RowId {
            pcu: PcuId(70_000),
            slot: 7,
        };
        let prices = Prices {
            count: 2,
            ids: [
                row,
                RowId {
                    pcu: PcuId(2),
                    slot: 0,
                },
                row,
                row,
                row,
                row,
            ],
            lambda: [0.5, -1.25, 0.0, 0.0, 0.0, 0.0],
        };
        for change in [
            Change::Join(PcuId(3)),
            Change::Leave(PcuId(0)),
            Change::Redo,
            Change::JoinRow(row),
            Change::LeaveRow(row),
            Change::Degenerate(row),
            Change::Cold { zero: true },
            Change::Cold { zero: false },
        ] {
            let d = Decision { alpha: 0.5, change };
            assert_eq!(Down::decision(4, &d).decided(), Some(d));
        }
        let d = Decision {
            alpha: 1.0,
            change: Change::Price(prices),
        };
        let Some(Decision {
            change: Change::Price(p),
            ..
        }) = Down::decision(4, &d).decided()
        else {
            panic!("a price decision");
        };
        assert_eq!(
            (p.count, p.of(row), p.of(prices.ids[1])),
            (2, Some(0.5), Some(-1.25))
        );
        assert_eq!(Down::period(0.01).decided(), None);
    }

    /// The rows' multipliers solve `G λ = h` (ALGORITHM.md §12), and a
    /// row that adds no rank is named.
    #[test]
    fn the_rows_multipliers_solve_their_gram_system() {
        let mut kkt = Kkt::EMPTY;
        let id = |k: u8| RowId {
            pcu: PcuId(1),
            slot: k,
        };
        let cs = [
            Twist::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
            Twist::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.5),
            Twist::new(0.0, 0.0, 1.0, 0.0, 0.2, 1.0),
        ];
        for (k, c) in cs.iter().enumerate() {
            kkt.push(id(k as u8), c);
        }
        kkt.wrench = Twist::new(0.3, -0.2, 0.1, 0.4, 0.5, -0.6);
        let screws: [Twist; 5] = core::array::from_fn(|j| {
            Twist::from_fn(|i, _| libm::sin(0.7 * ((3 * j + i) as f64).powi(2) + 0.5))
        });
        for (j, s) in screws.iter().enumerate() {
            kkt.add_free_joint(s, 0.1, 0.2 * j as f64);
        }
        let lambda = kkt.multipliers(Some(1)).expect("independent rows");
        assert_eq!(
            kkt.multipliers(None).map(|l| l.map(|x| (x * 1e6).round())),
            Ok(lambda.map(|x| (x * 1e6).round()))
        );
        // G λ = h, G and h from their definitions.
        for r in 0..3 {
            let mut g_lambda = 0.0;
            let mut h = 0.0;
            for (j, s) in screws.iter().enumerate() {
                let df = 2.0 * (s.dot(&kkt.wrench) + 0.1 * 0.2 * j as f64);
                h += cs[r].dot(s) * df;
                for (q, c) in cs.iter().enumerate() {
                    g_lambda += cs[r].dot(s) * c.dot(s) * lambda[q];
                }
            }
            assert!(
                (g_lambda - h).abs() < 1e-10 * (1.0 + h.abs()),
                "{g_lambda} vs {h}"
            );
            assert!((kkt.h[r] - h).abs() < 1e-12 * (1.0 + h.abs()));
        }
        // A fourth row, the sum of the first two, adds no rank.
        let mut dependent = Kkt::EMPTY;
        for (k, c) in [cs[0], cs[1], cs[0] + cs[1]].iter().enumerate() {
            dependent.push(id(k as u8), c);
        }
        for s in &screws {
            dependent.add_free_joint(s, 0.0, 0.0);
        }
        assert_eq!(dependent.multipliers(None), Err(2));
        assert_eq!(dependent.multipliers(Some(0)), Err(0));
    }

    /// Two subtrees' sums combine as one tree's: the rows follow each
    /// other, their `G` blocks on the diagonal.
    #[test]
    fn two_subtrees_sums_combine_block_by_block() {
        let id = |k: u8| RowId {
            pcu: PcuId(k as u32),
            slot: 0,
        };
        let c = |k: usize| Twist::from_fn(|i, _| libm::cos((5 * k + i) as f64));
        let s = |k: usize| Twist::from_fn(|i, _| libm::sin((7 * k + i) as f64 + 1.0));
        let (mut left, mut right) = (Kkt::EMPTY, Kkt::EMPTY);
        left.push(id(0), &c(0));
        left.add_free_joint(&s(0), 0.0, 0.0);
        left.add_free_joint(&s(1), 0.0, 0.0);
        for k in 1..3 {
            right.push(id(k as u8), &c(k));
        }
        right.add_free_joint(&s(2), 0.0, 0.0);
        let mut both = left;
        both.combine(&right);
        assert_eq!(both.count, 3);
        let a = |r: usize, j: usize| c(r).dot(&s(j));
        let g =
            |r: usize, q: usize, js: &[usize]| js.iter().map(|&j| a(r, j) * a(q, j)).sum::<f64>();
        assert_eq!(both.gram[gram_index(0, 0)], g(0, 0, &[0, 1]));
        assert_eq!(both.gram[gram_index(0, 1)], 0.0);
        assert_eq!(both.gram[gram_index(1, 2)], g(1, 2, &[2]));
        assert_eq!(both.ids[..3], [id(0), id(1), id(2)]);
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
