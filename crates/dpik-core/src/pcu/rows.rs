//! What a link keeps of its collision rows (ALGORITHM.md §12): the rows the
//! host gave it for the tick, which of them are in the working set, and
//! their part of a sweep.

use crate::error::{Error, Input};
use crate::message::{Change, Decision, Kkt, PcuId, RowId, Sweep};
use crate::screw::Twist;

/// The most collision rows one link holds in a tick.
pub const MAX_LINK_ROWS: usize = 16;

/// A row outside the working set joins it only where the sweep's `q̇`
/// violates it by more than this (m/s), relative to `1 + |b|`: below it,
/// the violation is rounding of a row the sweep keeps.
const JOIN_TOLERANCE: f64 = 1e-10;

/// One collision row of a link (ALGORITHM.md §12, the velocity damper):
/// `cᵀ V ≥ b` on the link's spatial twist `V = [ω; v_o]` (world frame,
/// referred to the world origin, as the PCUs carry it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inequality {
    /// `c` (angular first): `ḋ = cᵀ V`, for a witness point `p` and a
    /// normal `n` from the link toward the obstacle `c = −[p × n; n]`.
    pub c: Twist,
    /// `b` (m/s).
    pub b: f64,
    /// The host's name for what it keeps the link from (an obstacle's
    /// index): of the rows of a key, the nearest (in `c`) to one that was
    /// in the working set at the end of the last tick starts this one in
    /// it.
    pub key: u32,
}

/// A link's rows of the tick and its part of the active set.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Rows {
    list: [Inequality; MAX_LINK_ROWS],
    count: usize,
    /// Bit `k`: row `k` is in the working set.
    working: u16,
    /// Bit `k`: row `k` added no rank to the working set this tick
    /// ([`Change::Degenerate`]): it cuts no more steps.
    degenerate: u16,
    /// Its rows' part of the last sweep's reduction.
    pub(super) part: Sweep,
    /// The last sweep's iterate violates one of its rows.
    pub(super) infeasible: bool,
}

impl Rows {
    pub(super) const NONE: Rows = Rows {
        list: [Inequality {
            c: Twist::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            b: 0.0,
            key: 0,
        }; MAX_LINK_ROWS],
        count: 0,
        working: 0,
        degenerate: 0,
        part: Sweep::WHOLE,
        infeasible: false,
    };

    /// The tick's rows, each checked; each row that was working at the
    /// end of the last tick makes the new row of its key nearest it (in
    /// `c`, and not matched to another) working again.
    pub(super) fn set(&mut self, rows: &[Inequality]) -> Result<(), Error> {
        if rows.len() > MAX_LINK_ROWS {
            return Err(Error::TooManyRows {
                count: rows.len(),
                max: MAX_LINK_ROWS,
            });
        }
        for r in rows {
            crate::error::check_numbers(Input::Row, r.c.iter().chain([&r.b]))?;
        }
        let mut working = 0u16;
        for (_, old) in self.working() {
            let nearest = (rows.iter().enumerate())
                .filter(|(k, r)| r.key == old.key && working & (1 << k) == 0)
                .map(|(k, r)| (k, (r.c - old.c).norm_squared()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((k, _)) = nearest {
                working |= 1 << k;
            }
        }
        self.list[..rows.len()].copy_from_slice(rows);
        (self.count, self.working, self.degenerate) = (rows.len(), working, 0);
        Ok(())
    }

    /// The tick's rows.
    pub(super) fn list(&self) -> &[Inequality] {
        &self.list[..self.count]
    }

    /// True if row `k` is in the working set.
    pub(super) fn is_working(&self, k: usize) -> bool {
        self.working & (1 << k) != 0
    }

    /// The rows in the working set, with their slots.
    pub(super) fn working(&self) -> impl Iterator<Item = (u8, &Inequality)> {
        let w = self.working;
        (self.list[..self.count].iter().enumerate())
            .filter(move |(k, _)| w & (1 << k) != 0)
            .map(|(k, r)| (k as u8, r))
    }

    /// A sweep's part (ALGORITHM.md §12): for each row outside the working
    /// set, the longest step from the iterate's twist `vx` toward the
    /// sweep's `vv` that keeps `cᵀ V ≥ b` — a row the iterate already
    /// violates (a start in penetration) cuts the step at 0 and joins at
    /// once, unless the sweep's twist moves it back.
    pub(super) fn sweep(&mut self, id: PcuId, vx: &Twist, vv: &Twist) {
        (self.part, self.infeasible) = (Sweep::WHOLE, false);
        for (k, r) in self.list[..self.count].iter().enumerate() {
            let (gx, gv) = (r.c.dot(vx) - r.b, r.c.dot(vv) - r.b);
            let tolerance = JOIN_TOLERANCE * (1.0 + r.b.abs());
            self.infeasible |= gx < -tolerance;
            if (self.working | self.degenerate) & (1 << k) != 0 {
                continue;
            }
            if gv >= -tolerance {
                continue;
            }
            let alpha = if gx > 0.0 {
                (gx / (gx - gv)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            if alpha < self.part.alpha {
                (self.part.alpha, self.part.join, self.part.join_row) =
                    (alpha, Some(id), Some(k as u8));
            }
        }
    }

    /// The root's decision: a row of this link joins or leaves.
    pub(super) fn decide(&mut self, id: PcuId, d: &Decision) {
        match d.change {
            Change::JoinRow(r) if r.pcu == id && (r.slot as usize) < self.count => {
                self.working |= 1 << r.slot;
            }
            Change::LeaveRow(r) if r.pcu == id => self.working &= !(1u16 << (r.slot % 16)),
            Change::Cold { .. } => self.working = 0,
            Change::Degenerate(r) if r.pcu == id => {
                self.working &= !(1u16 << (r.slot % 16));
                self.degenerate |= 1u16 << (r.slot % 16);
            }
            _ => {}
        }
    }

    /// Its working rows into a reduction's sums, and whether the iterate
    /// violates one of its rows.
    pub(super) fn add_to(&self, id: PcuId, kkt: &mut Kkt) {
        kkt.infeasible |= self.infeasible;
        for (slot, r) in self.working() {
            kkt.push(RowId { pcu: id, slot }, &r.c);
        }
    }
}
