//! What the root adds to its body: the fixed base closes the up pass and
//! opens the down pass (ALGORITHM.md §5).

use super::body::Body;
use crate::kinematics::Pose;
use crate::levels::MAX_LEVELS;
use crate::message::{Down, Status, Up};
use crate::screw::Twist;

/// The root's part (ALGORITHM.md §5): the fixed base link, `V = 0`, its pose
/// the world frame. Its `γ` is the optimal cost of the tick, one per
/// priority level (§10).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Root {
    gammas: [f64; MAX_LEVELS],
    levels: usize,
    status: Status,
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
        status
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
        body.tick += 1;
        body.advance(dt);
        *msg = Down::new(
            body.tick,
            self.status.with_pose_unchanged(!self.status.is_fault()),
            dt,
            &Pose::identity(),
            &Twist::zeros(),
        );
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
