//! What the root adds to its body: the fixed base closes the up pass and
//! opens the down pass (ALGORITHM.md §5).

use super::body::Body;
use crate::error::Error;
use crate::kinematics::Pose;
use crate::levels::MAX_LEVELS;
use crate::message::{
    Change, Decision, Down, Kkt, PcuId, Prices, RowId, Status, Sweep, Up, MAX_ROWS,
};
use crate::screw::Twist;

/// The root's part (ALGORITHM.md §5): the fixed base link, `V = 0`, its pose
/// the world frame. Its `γ` is the optimal cost of the tick, one per
/// priority level (§10). It runs the tick's sweeps (§12): after each up
/// pass it decides what comes down next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Root {
    gammas: [f64; MAX_LEVELS],
    levels: usize,
    status: Status,
    /// What the last up pass brought: a cost (with its flags) or a sweep's
    /// reduction.
    phase: Phase,
    /// Sweeps of the tick under way, and the most a tick may run.
    running: u32,
    max_sweeps: u32,
    /// The last tick's: its sweeps, and whether they ran out.
    sweeps: u32,
    exhausted: bool,
    /// The row the last decision had join, if one did.
    joined: Option<RowId>,
    /// The working rows' multipliers at the last reduction
    /// ([`Kkt::multipliers`], the row that joined last checked last).
    solved: Result<[f64; MAX_ROWS], usize>,
    prices: Prices,
}

/// What the root's last up pass brought (or, out of sweeps, that the
/// tick closes next).
// One per network, in place (no heap in a tick): the reduction's sums are
// the root's to keep until its decision.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Cost(Status),
    Reduced(Sweep, Kkt),
    Closing,
}

impl Default for Root {
    fn default() -> Root {
        Root {
            gammas: [0.0; MAX_LEVELS],
            levels: 0,
            status: Status::OK,
            phase: Phase::Cost(Status::OK),
            running: 0,
            max_sweeps: Root::MAX_SWEEPS,
            sweeps: 0,
            exhausted: false,
            solved: Ok([0.0; MAX_ROWS]),
            joined: None,
            prices: Prices::NONE,
        }
    }
}

impl Root {
    /// The closing of the up pass: keeps the tick's optimal cost of each of
    /// the network's `levels` levels, the cost at `V = 0` (`γ`, ALGORITHM.md
    /// §3, or `‖z‖² + ρ`, §3a) of the gathered `acc`, and the status (the
    /// fault that came up, if any), which it returns.
    pub(super) fn close(&mut self, status: Status, acc: &mut Up, levels: usize) -> Status {
        self.levels = levels;
        if status.is_fault() {
            *acc = Up::fault(acc.tick, status);
            self.gammas = [f64::NAN; MAX_LEVELS];
        } else {
            for (g, cost) in self.gammas.iter_mut().zip(&acc.cost[..levels]) {
                *g = cost.at_rest();
            }
        }
        self.status = status;
        if self.running == 0 {
            self.exhausted = false;
        }
        self.phase = Phase::Cost(acc.status);
        status
    }

    /// The closing of a sweep's up pass (ALGORITHM.md §12) with the
    /// reduction `sweep` of the whole tree and the status that came up.
    pub(super) fn reduced(&mut self, status: Status, sweep: &Sweep, kkt: &Kkt) {
        if status.is_fault() {
            self.status = status;
            self.gammas = [f64::NAN; MAX_LEVELS];
        }
        let n = kkt.count;
        let joined = (self.joined).and_then(|id| kkt.ids[..n].iter().position(|&i| i == id));
        self.solved = kkt.multipliers(joined);
        self.prices = match self.solved {
            Ok(lambda) => Prices {
                count: kkt.count,
                ids: kkt.ids,
                lambda,
            },
            Err(_) => Prices::NONE,
        };
        self.phase = Phase::Reduced(*sweep, *kkt);
    }

    /// What a sweep's reduction asks of the working rows (ALGORITHM.md
    /// §12), and whether it must come before anything else: a row that
    /// adds no rank to the others (the row that joined last checked last:
    /// it is the one that cut the step by rounding), or one past the most a
    /// reduction carries (the one that joined last), leaves for the rest of
    /// the tick at once ([`Change::Degenerate`], no step: the sweep's `q̇`
    /// held a dependent set); after a whole step, the row whose multiplier
    /// `λ = G⁻¹ h` has the wrong sign by the most (below `−1e-9 (1 + max
    /// |λ|)`) leaves; else the rows' multipliers, if a held joint needs
    /// them.
    fn rows_decision(&self, k: &Kkt) -> Option<(Change, bool)> {
        if k.count == 0 {
            return None;
        }
        let n = k.count;
        let lambda = match self.solved {
            Ok(_) if k.overflow => {
                let last = self.joined.unwrap_or(k.ids[n - 1]);
                return Some((Change::Degenerate(last), true));
            }
            Ok(lambda) => lambda,
            Err(r) => return Some((Change::Degenerate(k.ids[r]), true)),
        };
        let size = lambda[..n].iter().fold(0.0_f64, |m, l| m.max(l.abs()));
        let (worst, least) = (0..n)
            .map(|r| (r, lambda[r]))
            .fold((0, f64::INFINITY), |w, x| if x.1 < w.1 { x } else { w });
        if least < -1e-9 * (1.0 + size) {
            return Some((Change::LeaveRow(k.ids[worst]), false));
        }
        k.unpriced.then_some((Change::Price(self.prices), false))
    }

    /// What follows the last up pass in a tick of period `dt`, before the
    /// tick's closing message (ALGORITHM.md §12), if anything: after a
    /// cost, a sweep, where a joint is bounded (or, in a velocity-only
    /// tick, still held at a bound); after a sweep, the decision its
    /// reduction asks for — the step cut by the first bound it met (that
    /// joint joins), else the worst wrong-signed multiplier's joint
    /// leaves, else nothing (the sweep's `q̇` is the optimum). Once the
    /// tick has run its sweeps, that decision is its last
    /// ([`Status::ITERATE`]: no up pass follows) and the tick closes at the
    /// feasible point it steps to (`exhausted`).
    fn next(&mut self, tick: u64, dt: f64) -> Option<Down> {
        match self.phase {
            Phase::Cost(up) => {
                let flag = if dt > 0.0 {
                    Status::BOUNDED
                } else {
                    Status::HELD
                };
                if up.flags & flag == 0 {
                    return None;
                }
                self.running += 1;
                let status = Status {
                    flags: Status::SWEEP,
                    ..Status::OK
                };
                let mut msg = Down::new(tick, status, dt, &Pose::identity(), &Twist::zeros());
                msg.set_iterate(&Twist::zeros());
                Some(msg)
            }
            Phase::Reduced(s, k) => {
                let rows = self.rows_decision(&k);
                let mut decision = match rows {
                    _ if s.stale => Decision {
                        alpha: 0.0,
                        change: Change::Redo,
                    },
                    Some((change, true)) => Decision { alpha: 0.0, change },
                    // The first sweep's step is not whole, and the rows
                    // held (the last tick's) do not hold at the iterate, or
                    // it violates a row: the active set's steps must start
                    // from a feasible point where its rows hold.
                    _ if self.running == 1 && (k.count > 0 || k.infeasible) && s.alpha < 1.0 => {
                        Decision {
                            alpha: 0.0,
                            change: Change::Cold { zero: k.infeasible },
                        }
                    }
                    _ if s.alpha < 1.0 && s.join.is_some() => {
                        let pcu = s.join.unwrap_or(PcuId(0));
                        let change = match s.join_row {
                            None => Change::Join(pcu),
                            Some(slot) => Change::JoinRow(RowId { pcu, slot }),
                        };
                        Decision {
                            alpha: s.alpha,
                            change,
                        }
                    }
                    Some((change @ Change::LeaveRow(_), _)) => Decision { alpha: 1.0, change },
                    _ if s.lambda > 0.0 && s.leave.is_some() => Decision {
                        alpha: 1.0,
                        change: Change::Leave(s.leave.unwrap_or(PcuId(0))),
                    },
                    Some((change, _)) => Decision { alpha: 1.0, change },
                    None => return None,
                };
                self.joined = match decision.change {
                    Change::JoinRow(r) => Some(r),
                    _ => None,
                };
                // A row that would join a full working set: the step to it
                // is the tick's last, at a feasible point, and the set is
                // as it was.
                let full = matches!(decision.change, Change::JoinRow(_)) && k.count >= MAX_ROWS;
                // There, an iterate that violates rows (a start in
                // penetration) is no point to stop at: the tick moves at
                // the sweep's q̇, which keeps the working rows and pushes
                // those links apart.
                if full && k.infeasible {
                    self.exhausted = true;
                    return None;
                }
                if full {
                    decision.change = Change::Redo;
                }
                let mut msg = Down::decision(tick, &decision);
                // A redo changes no working set: it does not count.
                if decision.change == Change::Redo && !full {
                    self.running -= 1;
                } else if self.running >= self.max_sweeps || full {
                    self.exhausted = true;
                    self.phase = Phase::Closing;
                    msg.status.flags |= Status::ITERATE;
                }
                Some(msg)
            }
            Phase::Closing => None,
        }
    }

    /// The opening of the down pass, in place: `msg` is the handle's — a
    /// pose-only message numbered by the last tick (before the first tick,
    /// after new positions; every PCU it reaches counts its ticks on from
    /// there), or [`Down::period`], the tick's period. On exit it is the
    /// root's message to every child: `V = 0` and the world pose, the fault
    /// from the up pass if any (every joint then commands zero velocity).
    pub(super) fn open(&mut self, body: &mut Body, msg: &mut Down) {
        if msg.status.is_pose_only() {
            body.tick = msg.tick;
            *msg = Down::pose_only(body.tick, &Pose::identity());
            // The base never moves.
            msg.status = msg.status.with_pose_unchanged(true);
            return;
        }
        let dt = msg.dt;
        if !self.status.is_fault() {
            if let Some(next) = self.next(body.next_tick(), dt) {
                *msg = next;
                return;
            }
        }
        let mut status = self.status.with_pose_unchanged(!self.status.is_fault());
        // Out of sweeps: every joint moves at the iterate the last decision
        // stepped it to.
        match self.phase {
            Phase::Closing => status.flags |= Status::ITERATE,
            Phase::Reduced(..) => status.flags |= Status::SWEPT,
            Phase::Cost(_) => {}
        }
        (self.sweeps, self.running, self.joined) = (self.running, 0, None);
        body.tick += 1;
        body.advance(dt);
        *msg = Down::new(body.tick, status, dt, &Pose::identity(), &Twist::zeros());
    }

    /// The most sweeps a tick runs unless set ([`Root::set_max_sweeps`]).
    pub const MAX_SWEEPS: u32 = 16;

    /// Sets the most sweeps a tick may run (ALGORITHM.md §12); 0 is
    /// refused ([`Error::NoSweeps`]).
    pub fn set_max_sweeps(&mut self, sweeps: u32) -> Result<(), Error> {
        if sweeps == 0 {
            return Err(Error::NoSweeps);
        }
        self.max_sweeps = sweeps;
        Ok(())
    }

    /// The most sweeps a tick may run.
    pub fn max_sweeps(&self) -> u32 {
        self.max_sweeps
    }

    /// The sweeps the last tick ran (ALGORITHM.md §12; 0 where none was
    /// needed: no bounded joint, or a velocity-only tick with none held).
    pub fn sweeps(&self) -> u32 {
        self.sweeps
    }

    /// True if the last tick ran out of sweeps before its active set was
    /// the optimum's: it moved at the last feasible point.
    pub fn exhausted(&self) -> bool {
        self.exhausted
    }

    /// The working rows' multipliers `λ_r ≥ 0` at the last tick's last
    /// reduction (ALGORITHM.md §12, by the KKT identity; none where they
    /// were not unique).
    pub fn row_multipliers(&self) -> &Prices {
        &self.prices
    }

    /// A fault raised in the root's name: the next down pass stops every
    /// joint.
    pub(super) fn raise(&mut self, status: Status) {
        self.status = status;
    }

    /// The status of the last up pass: the fault that came up (or was
    /// raised in the root's name), if any.
    pub fn status(&self) -> Status {
        self.status
    }

    /// The optimal cost of the last up pass: residual task error plus
    /// damping, over every level (ALGORITHM.md §10: the sum of
    /// [`Root::gammas`]).
    pub fn gamma(&self) -> f64 {
        crate::levels::total(self.gammas())
    }

    /// The optimal cost of each level in the last up pass, highest first:
    /// its residual task error (the lowest's with the damping).
    pub fn gammas(&self) -> &[f64] {
        &self.gammas[..self.levels.max(1)]
    }
}
