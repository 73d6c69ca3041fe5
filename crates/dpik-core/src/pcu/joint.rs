//! What a joint PCU adds to its body: one joint, its elimination (ALGORITHM.md
//! §3, §3a) and its motion (§4).

use super::body::Body;
use super::coupled::MAP;
use crate::error::{Error, Input};
use crate::kinematics::{JointModel, Limits, Pose};
use crate::levels;
use crate::message::{Cost, Coupled, Down, FaultKind, Status, Up};
use crate::quadratic::Policy;
use crate::screw::{Screw, Twist};

/// The joint of a joint PCU (ALGORITHM.md §5): its geometry, limits,
/// damping μ and position, and what it keeps from tick to tick (its
/// policy, its screw at the current pose, its lock and limit state).
#[derive(Clone, Debug)]
pub struct JointPcu {
    model: JointModel,
    limits: Limits,
    damping: f64,
    q: f64,
    qdot: f64,
    /// A pose came down since it was built.
    posed: bool,
    /// The position the body's pose was computed at: the frame is
    /// recomputed only when it or the parent's pose changed.
    posed_q: f64,
    screw: Screw,
    policy: Policy,
    /// On a relative task's coupled path (ALGORITHM.md §9), the policy's
    /// feedback on the other end's twist: `q̇ = k0 − kᵀ V_parent − k₂ᵀ V_o`.
    k2: Twist,
    lock: Lock,
    /// The last tick moved the joint (dt > 0): limits are enforced.
    moving: bool,
    /// The q̇ the policy asked for in the last tick, before any clamp: the
    /// direction the joint is heading.
    intent: f64,
    /// Held at a position limit it pushes into (see [`Limits::pushes_into`]);
    /// `policy` is then the one it would follow if free.
    blocked: bool,
    /// Ticks in which the joint clamped its q̇ to its limits.
    clamps: u64,
    clamped: bool,
    /// The strict levels the last up pass found near-singular at this
    /// joint (ALGORITHM.md §10; bit `k − 1` for level `k`).
    near_singular: u8,
}

/// A joint's lock state (a brake, a fault of its drive, an operator's order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Lock {
    Free,
    /// Locked since the last tick: this tick's up pass already counted on the
    /// joint, so only the down pass holds it still.
    Locking,
    Locked,
}

impl JointPcu {
    /// A joint from its geometry, limits, damping `μ ≥ 0` and position `q`
    /// (rad or m), each checked.
    pub(super) fn new(
        model: JointModel,
        limits: Limits,
        damping: f64,
        q: f64,
    ) -> Result<JointPcu, Error> {
        let mut joint = JointPcu {
            model,
            limits,
            damping: 0.0,
            q: 0.0,
            qdot: 0.0,
            posed: false,
            posed_q: 0.0,
            screw: Screw::ZERO,
            policy: Policy::STILL,
            k2: Twist::zeros(),
            lock: Lock::Free,
            moving: false,
            intent: 0.0,
            blocked: false,
            clamps: 0,
            clamped: false,
            near_singular: 0,
        };
        joint.set_damping(damping)?;
        joint.set_position(q)?;
        Ok(joint)
    }

    /// The end of the up pass at a joint: unless `status` is a fault, the
    /// joint eliminates itself from the cost gathered in `msg` and keeps its
    /// policy. Held (locked), it passes the cost up unchanged (as if `μ =
    /// ∞`: upstream joints take over) after checking its numbers; blocked
    /// at a position limit it pushes into, it passes the cost up unchanged
    /// too but keeps the policy it would follow if free, to see when it
    /// would leave the limit. Returns `msg`'s fault.
    #[inline]
    pub(super) fn finish_up(
        &mut self,
        body: &Body,
        msg: &mut Up,
        tick: u64,
        mut status: Status,
    ) -> Status {
        self.k2 = Twist::zeros();
        if !self.posed && !status.is_fault() {
            status = Status::fault(FaultKind::NoPose, body.id);
        }
        if status.is_fault() {
            self.policy = Policy::STILL;
            *msg = Up::fault(tick, status);
            return status;
        }
        msg.tick = tick;
        let held = self.hold();
        let levels = body.levels;
        let out = if held {
            msg.is_finite(levels).then_some((Policy::STILL, 0))
        } else if self.blocked {
            let mut free = msg.cost;
            self.eliminate(body, &mut free[..levels])
        } else {
            self.eliminate(body, &mut msg.cost[..levels])
        };
        match out {
            Some((p, near_singular)) => {
                (self.policy, self.near_singular) = (p, near_singular);
                Status::OK
            }
            None => {
                self.policy = Policy::STILL;
                let status = Status::fault(FaultKind::NonFinite, body.id);
                *msg = Up::fault(tick, status);
                status
            }
        }
    }

    /// True if the joint is held locked in this up pass (a lock ordered
    /// since the last one takes hold now).
    #[inline]
    fn hold(&mut self) -> bool {
        let held = self.lock == Lock::Locked;
        if self.lock == Lock::Locking {
            self.lock = Lock::Locked;
        }
        held
    }

    /// Eliminates the joint from the costs of its network's levels:
    /// ALGORITHM.md §3 or §3a, by the rule of §10 where there are several
    /// levels, with the levels it found near-singular; `None` if a cost
    /// held a non-finite number.
    #[inline]
    fn eliminate(&self, body: &Body, costs: &mut [Cost]) -> Option<(Policy, u8)> {
        levels::eliminate(costs, body.form, &self.screw, self.effective_damping())
    }

    /// The end of the up step on a coupled path (ALGORITHM.md §9 steps 1
    /// and 3): unless `status` is a fault, the joint eliminates itself from
    /// `wide` with `s` padded to `(s, 0)` and keeps its policy, and on the
    /// b-path carries the map through itself. Held or blocked, the joint
    /// passes the cost up unchanged, as in [`JointPcu::finish_up`], and the
    /// map as for a still joint.
    pub(super) fn finish_path(
        &mut self,
        body: &Body,
        wide: &mut Coupled,
        tick: u64,
        mut status: Status,
    ) {
        if !self.posed && !status.is_fault() {
            status = Status::fault(FaultKind::NoPose, body.id);
        }
        let fault = |status| (Policy::STILL, Twist::zeros(), Coupled::fault(tick, status));
        if status.is_fault() {
            (self.policy, self.k2, *wide) = fault(status);
            return;
        }
        wide.tick = tick;
        let held = self.hold();
        let mu = self.effective_damping();
        let (form, levels) = (body.form, body.levels);
        let out = if held {
            wide.is_finite(levels)
                .then_some(((Policy::STILL, Twist::zeros()), 0))
        } else if self.blocked {
            let mut free = wide.cost;
            levels::eliminate(&mut free[..levels], form, &self.screw, mu)
        } else {
            levels::eliminate(&mut wide.cost[..levels], form, &self.screw, mu)
        };
        let Some(((policy, k2), near_singular)) = out else {
            (self.policy, self.k2, *wide) = fault(Status::fault(FaultKind::NonFinite, body.id));
            return;
        };
        (self.policy, self.k2, self.near_singular) = (policy, k2, near_singular);
        if wide.status.flags & MAP != 0 && !held && !self.blocked {
            wide.map.through(self.screw.twist(), &policy, &k2);
        }
    }

    /// The down step at a joint (ALGORITHM.md §4–5), in place: `q̇ = k0 −
    /// kᵀ V_parent` (on a coupled path, `− k₂ᵀ V_o` with `V_o` in `side`),
    /// `V = V_parent + s q̇`; `q` advances by `q̇ dt`, then the link's new
    /// pose follows from the parent's new pose, for the next tick. On a
    /// fault the joint commands `q̇ = 0` and passes the fault on. A
    /// pose-only message only updates the pose.
    #[inline]
    pub(super) fn down(&mut self, body: &mut Body, msg: &mut Down, side: Option<&Coupled>) {
        if msg.status.is_pose_only() {
            body.tick = msg.tick;
            if msg.is_finite() {
                self.pass_pose(body, msg);
            } else {
                self.posed = false;
                *msg = Down::new(
                    body.tick,
                    Status::fault(FaultKind::NonFinite, body.id),
                    0.0,
                    &body.pose,
                    &Twist::zeros(),
                );
            }
            return;
        }
        let tick = body.next_tick();
        let status = body.accept(tick, msg);
        body.tick = tick;
        if status.is_fault() {
            self.qdot = 0.0;
            body.twist = Twist::zeros();
            *msg = Down::new(tick, status, 0.0, &body.pose, &body.twist);
            return;
        }
        // A locked joint commands q̇ = 0 at once; its children see the twist
        // it really produces and compensate in this tick (ALGORITHM.md §4).
        let free = self.lock == Lock::Free;
        self.intent = if free {
            match side {
                None => self.policy.apply(&msg.twist),
                Some(side) => self.policy.apply(&msg.twist) - self.k2.dot(&side.twist),
            }
        } else {
            0.0
        };
        self.qdot = if self.blocked { 0.0 } else { self.intent };
        self.moving = msg.dt > 0.0;
        self.clamped = self.blocked && free;
        if self.clamped {
            self.clamps += 1;
        }
        if self.moving {
            self.saturate(msg.dt);
        }
        // At a position limit and pushing into it: held there from the next
        // tick (an active-set step; upstream joints then take over), until
        // the free policy would leave the limit.
        self.blocked = self.moving && free && self.limits.pushes_into(self.q, self.intent);
        body.twist = msg.twist + self.screw.twist() * self.qdot;
        body.advance(msg.dt);
        self.pass_pose(body, msg);
        msg.twist = body.twist;
    }

    /// A moving tick of `dt` s: clamps `q̇` into the joint's limits
    /// ([`Limits::velocity_bounds`]), counting it, and advances `q`, never
    /// past a limit (the product `q̇ dt` may round one ulp beyond). The
    /// twist sent on is the one the clamped `q̇` really produces, so the
    /// joints downstream compensate in this tick (ALGORITHM.md §4).
    fn saturate(&mut self, dt: f64) {
        let Limits {
            lower,
            upper,
            velocity,
        } = self.limits;
        let next = self.q + self.qdot * dt;
        // The common case, without divisions: within the speed limit and,
        // after the step, within the range (or no range: lower ≥ upper).
        if self.qdot.abs() <= velocity && ((lower <= next && next <= upper) || lower >= upper) {
            self.q = next;
            return;
        }
        let (lo, hi) = self.limits.velocity_bounds(self.q, dt);
        if self.qdot < lo || self.qdot > hi {
            self.qdot = self.qdot.clamp(lo, hi);
            self.clamped = true;
            self.clamps += 1;
        }
        let before = self.q;
        self.q += self.qdot * dt;
        if let Some((lower, upper)) = self.limits.range() {
            if (lower..=upper).contains(&before) {
                self.q = self.q.clamp(lower, upper);
            }
        }
    }

    /// μ in this tick's elimination: the joint's own, plus
    /// [`Limits::damping_near`] a position limit it was heading for in the
    /// last tick, while the robot moves (a velocity-only tick, dt = 0, is
    /// the exact optimum with the joint's μ).
    #[inline]
    fn effective_damping(&self) -> f64 {
        if self.moving {
            self.damping + self.limits.damping_near(self.q, self.intent)
        } else {
            self.damping
        }
    }

    /// Turns the parent's pose in `msg` into this link's, for the child.
    #[inline]
    fn pass_pose(&mut self, body: &mut Body, msg: &mut Down) {
        let same = self.set_frame(body, &msg.pose(), msg.status.is_pose_unchanged());
        msg.status = msg.status.with_pose_unchanged(same);
        msg.rotation = *body.pose.rotation.matrix();
        msg.translation = body.pose.translation.vector;
    }

    /// The joint frame, link pose and screw from the parent's pose and `q`
    /// (ALGORITHM.md §1), unless neither changed since the last computation
    /// (`parent_unchanged`: the parent says its pose is the one it sent
    /// before; a velocity-only tick, a pose pass at unchanged positions): the
    /// result would be the same. Returns true if the pose did not change.
    fn set_frame(&mut self, body: &mut Body, parent: &Pose, parent_unchanged: bool) -> bool {
        if self.posed && parent_unchanged && self.posed_q == self.q {
            return true;
        }
        self.posed_q = self.q;
        let frame = self.model.joint_frame(parent);
        body.pose = self.model.link_pose(&frame, self.q);
        self.screw = self.model.screw(&frame);
        self.posed = true;
        false
    }

    /// The joint's geometry.
    pub fn model(&self) -> &JointModel {
        &self.model
    }

    /// The joint's limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Position (rad or m).
    pub fn q(&self) -> f64 {
        self.q
    }

    /// Velocity of the last tick (rad/s or m/s).
    pub fn qdot(&self) -> f64 {
        self.qdot
    }

    /// The damping μ.
    pub fn damping(&self) -> f64 {
        self.damping
    }

    /// The joint's screw at the current pose.
    pub fn screw(&self) -> &Screw {
        &self.screw
    }

    /// Sets the position (an encoder reading); the pose follows with the next
    /// down message.
    pub fn set_position(&mut self, q: f64) -> Result<(), Error> {
        crate::error::check_numbers(Input::Position, [&q])?;
        self.q = q;
        Ok(())
    }

    /// Locks or frees the joint. Locked, it commands `q̇ = 0` from the next down
    /// pass on (its downstream joints compensate in that same tick), and from
    /// the tick after it passes its up message through unchanged (as if
    /// `μ = ∞`), so that upstream joints take over.
    pub fn set_locked(&mut self, locked: bool) {
        self.lock = match (locked, self.lock) {
            (false, _) => Lock::Free,
            (true, Lock::Free) => Lock::Locking,
            (true, held) => held,
        };
    }

    /// Commands zero velocity now; [`super::Pcu::halt`] also zeroes the
    /// link's twist.
    pub(super) fn halt(&mut self) {
        self.qdot = 0.0;
    }

    /// Ticks in which the joint clamped its q̇ to its limits, since built.
    pub fn clamps(&self) -> u64 {
        self.clamps
    }

    /// True if the last tick clamped q̇.
    pub fn clamped(&self) -> bool {
        self.clamped
    }

    /// The strict priority level the last up pass found near-singular at
    /// this joint, bit `k − 1` for level `k` (ALGORITHM.md §10): the joint
    /// moves it by less than [`crate::SINGULAR_BELOW`] of its scale, so
    /// that its gains for it are large.
    pub fn near_singular(&self) -> u8 {
        self.near_singular
    }

    /// True if the joint is locked.
    pub fn is_locked(&self) -> bool {
        self.lock != Lock::Free
    }

    /// True if the joint is outside its position range (it moves back; see
    /// [`Limits::velocity_bounds`]).
    pub fn outside_range(&self) -> bool {
        let range = self.limits.range();
        range.is_some_and(|(lower, upper)| !(lower..=upper).contains(&self.q))
    }

    /// Sets the damping μ ≥ 0.
    pub fn set_damping(&mut self, mu: f64) -> Result<(), Error> {
        crate::error::check_numbers(Input::Damping, [&mu])?;
        if mu < 0.0 {
            return Err(Error::NegativeDamping { value: mu });
        }
        self.damping = mu;
        Ok(())
    }
}
