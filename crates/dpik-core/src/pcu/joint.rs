//! The joint PCU: one joint and the link it carries.

use super::coupled::{self, Meet, PathEnd, MAP};
use super::{accept, accept_up, advance, gather, task_mut};
use crate::error::{Error, Input};
use crate::kinematics::{JointModel, Limits, Pose};
use crate::message::{Coupled, Down, FaultKind, PcuId, Status, Up};
use crate::quadratic::{Form, Policy};
use crate::screw::{Screw, Twist};
use crate::task::Task;
use alloc::vec::Vec;

/// A joint PCU (ALGORITHM.md §5): one joint plus the link it carries, one
/// upstream port, at most one downstream port. It knows its own geometry,
/// limits, damping μ, position and the tasks on its link, and nothing else.
#[derive(Clone, Debug)]
pub struct JointPcu {
    id: PcuId,
    form: Form,
    model: JointModel,
    limits: Limits,
    damping: f64,
    q: f64,
    qdot: f64,
    tasks: Vec<Task>,
    tick: u64,
    posed: bool,
    /// The carried link's world pose.
    pose: Pose,
    /// The position `pose` was computed at: the frame is recomputed only
    /// when it or the parent's pose changed.
    posed_q: f64,
    screw: Screw,
    policy: Policy,
    /// On a relative task's coupled path (ALGORITHM.md §9), the policy's
    /// feedback on the other end's twist: `q̇ = k0 − kᵀ V_parent − k₂ᵀ V_o`.
    k2: Twist,
    /// As the common ancestor of a relative task: what the down pass needs.
    meet: Meet,
    /// The link's spatial twist of the last tick.
    twist: Twist,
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
    /// A joint PCU from its local parameters: address, geometry, limits,
    /// damping `μ ≥ 0`, position `q` (rad or m) and the tasks on its link.
    pub fn new(
        id: PcuId,
        model: JointModel,
        limits: Limits,
        damping: f64,
        q: f64,
        tasks: Vec<Task>,
    ) -> Result<JointPcu, Error> {
        let mut pcu = JointPcu {
            id,
            form: Form::Information,
            model,
            limits,
            damping: 0.0,
            q: 0.0,
            qdot: 0.0,
            tasks,
            tick: 0,
            posed: false,
            pose: Pose::identity(),
            posed_q: 0.0,
            screw: Screw::ZERO,
            policy: Policy::STILL,
            k2: Twist::zeros(),
            meet: Meet::default(),
            twist: Twist::zeros(),
            lock: Lock::Free,
            moving: false,
            intent: 0.0,
            blocked: false,
            clamps: 0,
            clamped: false,
        };
        pcu.set_damping(damping)?;
        pcu.set_position(q)?;
        Ok(pcu)
    }

    /// The form of the costs it passes up (the network's; information unless set).
    pub fn with_form(mut self, form: Form) -> JointPcu {
        self.form = form;
        self
    }

    /// **Up** pass (ALGORITHM.md §3, §3a), in place. On entry `msg` is the
    /// message from the child port (`from_child`), or anything at a tip; on
    /// exit it is the message for the parent: the child's quadratic plus the
    /// link's tasks at the last received pose, with this joint eliminated.
    /// Keeps the policy. A non-finite number in the child's message is
    /// found by the elimination ([`Quadratic::eliminate`]), or by a check of
    /// every number where the joint does not eliminate itself (locked).
    ///
    /// [`Quadratic::eliminate`]: crate::Quadratic::eliminate
    #[inline]
    pub fn up(&mut self, msg: &mut Up, from_child: bool) {
        let tick = self.tick + 1;
        let mut status = self.take_child(msg, from_child, false);
        if !status.is_fault() {
            status = gather(
                self.id,
                tick,
                self.form,
                &mut self.tasks,
                &self.pose,
                [],
                msg,
            );
        }
        self.finish(msg, tick, status);
    }

    /// The end of the up pass: unless `status` is a fault, the joint
    /// eliminates itself from the cost gathered in `msg` (held, blocked or
    /// free, as [`JointPcu::up`] says) and keeps its policy.
    #[inline]
    fn finish(&mut self, msg: &mut Up, tick: u64, mut status: Status) {
        self.k2 = Twist::zeros();
        if !self.posed && !status.is_fault() {
            status = Status::fault(FaultKind::NoPose, self.id);
        }
        if status.is_fault() {
            self.policy = Policy::STILL;
            *msg = Up::fault(tick, status);
            return;
        }
        msg.tick = tick;
        let held = self.hold();
        let policy = if held {
            // As if μ = ∞: the cost passes up unchanged, upstream joints take over.
            msg.is_finite().then_some(Policy::STILL)
        } else if self.blocked {
            // Held by a position limit it pushes into: as locked (the cost
            // passes up unchanged), but the policy it would follow if free is
            // kept, to see when it would leave the limit.
            let mut free = *msg;
            self.eliminate(&mut free)
        } else {
            self.eliminate(msg)
        };
        match policy {
            Some(p) => self.policy = p,
            None => {
                self.policy = Policy::STILL;
                *msg = Up::fault(tick, Status::fault(FaultKind::NonFinite, self.id));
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

    /// **Up** on a relative task's coupled path (ALGORITHM.md §9 steps 1 and
    /// 3), in place: `wide` is the coupled message from the child (`Through`),
    /// the coupling message (at `b`), or anything (at `a`); `child`, at an
    /// end, the child's up message, if there is a child. On exit `wide` is
    /// the coupled message for the parent: the body's costs added (see
    /// `open_path` of `pcu/coupled.rs`), the joint eliminated with `s` padded to
    /// `(s, 0)`, its policy `q̇ = k0 − kᵀ V_parent − k₂ᵀ V_o` kept, and on the
    /// b-path the map `V_b = G V + F V_c + f` carried through the joint.
    /// Held or blocked, the joint passes the cost up unchanged, as in
    /// [`JointPcu::up`], and the map as for a still joint.
    pub fn up_path(&mut self, wide: &mut Coupled, end: PathEnd, child: Option<&Up>) {
        let tick = self.tick + 1;
        let mut status = coupled::open_path(
            self.id,
            tick,
            self.form,
            &mut self.tasks,
            &self.pose,
            child,
            wide,
            end,
        );
        if !self.posed && !status.is_fault() {
            status = Status::fault(FaultKind::NoPose, self.id);
        }
        let fault = |status| (Policy::STILL, Twist::zeros(), Coupled::fault(tick, status));
        if status.is_fault() {
            (self.policy, self.k2, *wide) = fault(status);
            return;
        }
        wide.tick = tick;
        let held = self.hold();
        let mu = self.effective_damping();
        let out = if held {
            wide.is_finite().then_some((Policy::STILL, Twist::zeros()))
        } else if self.blocked {
            wide.cost.clone().eliminate(self.form, &self.screw, mu)
        } else {
            wide.cost.eliminate(self.form, &self.screw, mu)
        };
        let Some((policy, k2)) = out else {
            (self.policy, self.k2, *wide) = fault(Status::fault(FaultKind::NonFinite, self.id));
            return;
        };
        (self.policy, self.k2) = (policy, k2);
        if wide.status.flags & MAP != 0 && !held && !self.blocked {
            wide.map.through(self.screw.twist(), &policy, &k2);
        }
    }

    /// The coupling pass through a b-path joint (ALGORITHM.md §9 step 2):
    /// `wide` goes on to the child as it came (or with a fault).
    pub fn pass_coupling(&mut self, wide: &mut Coupled) {
        coupled::pass_coupling(self.id, self.tick + 1, self.form, wide);
    }

    /// As the common ancestor `c` of a relative task (ALGORITHM.md §9 step 2;
    /// a joint is `c` only where `c` is `a` or `b`): `wide` becomes the
    /// coupling message (see `open` of `pcu/coupled.rs`).
    pub fn meet_open(&mut self, wide: &mut Coupled, is_a: bool) {
        let tick = self.tick + 1;
        coupled::open(
            self.id,
            tick,
            self.form,
            &mut self.tasks,
            &self.pose,
            wide,
            is_a,
        );
    }

    /// As the common ancestor, closing (ALGORITHM.md §9 step 3): the cost
    /// of `msg` (the child's up message, or anything at a tip: `from_child`)
    /// and of the link's tasks, plus the collapse of `wide` (the b-path's
    /// coupled message, or where `c` is `b` the a-path's), then the joint's
    /// own elimination as in [`JointPcu::up`].
    pub fn meet_close(&mut self, msg: &mut Up, from_child: bool, wide: &Coupled, is_b: bool) {
        let tick = self.tick + 1;
        let mut status = self.take_child(msg, from_child, true);
        if !status.is_fault() {
            status = coupled::close(
                self.id,
                tick,
                self.form,
                &mut self.tasks,
                &self.pose,
                [],
                wide,
                is_b,
                msg,
                &mut self.meet,
            );
        }
        self.finish(msg, tick, status);
    }

    /// After its down step, the common ancestor's coupled messages for the
    /// a-path and the b-path (ALGORITHM.md §9 step 4).
    pub fn meet_sides(&self, msg: &Down) -> (Coupled, Coupled) {
        coupled::sides(&self.meet, self.tick, msg.status, &self.twist)
    }

    /// **Down** on a coupled path (ALGORITHM.md §9 step 4): as
    /// [`JointPcu::down`], with `q̇ = k0 − kᵀ V_parent − k₂ᵀ V_o`, `V_o` the
    /// other end's twist in `side`; at `a`, the relative task learns `b`'s
    /// pose from `side`. `side` goes on to the on-path child unchanged.
    pub fn down_path(&mut self, msg: &mut Down, side: &Coupled, end: PathEnd) {
        if msg.status.is_pose_only() {
            return self.down(msg);
        }
        let status = coupled::receive_side(
            self.id,
            self.tick + 1,
            side,
            &mut self.tasks,
            &self.pose,
            end,
        );
        if status.is_fault() && !msg.status.is_fault() {
            msg.status = status;
        }
        self.step_down(msg, Some(self.k2.dot(&side.twist)));
    }

    /// The child's up message of the next tick, checked (its numbers too
    /// if `numbers`, see `accept_up`); at a tip (`!from_child`) `msg`
    /// becomes the empty message of that tick.
    #[inline]
    fn take_child(&self, msg: &mut Up, from_child: bool, numbers: bool) -> Status {
        let tick = self.tick + 1;
        if from_child {
            accept_up(self.id, tick, self.form, msg, numbers)
        } else {
            *msg = Up::empty(tick, self.form);
            Status::OK
        }
    }

    /// Eliminates the joint from the cost in `msg` (in the form `gather`
    /// checked it is in): ALGORITHM.md §3 or §3a; `None` if the cost held a
    /// non-finite number.
    #[inline]
    fn eliminate(&self, msg: &mut Up) -> Option<Policy> {
        let mu = self.effective_damping();
        match msg.quadratic_mut() {
            Some(q) => q.eliminate(&self.screw, mu),
            None => msg.factor_mut().and_then(|f| f.eliminate(&self.screw, mu)),
        }
    }

    /// **Down** pass (ALGORITHM.md §4–5), in place. On entry `msg` is the
    /// parent's message; on exit it is this joint's, for its child:
    /// `q̇ = k0 − kᵀ V_parent`, `V = V_parent + s q̇`; `q` advances by `q̇ dt`,
    /// then the link's new pose follows from the parent's new pose, for the
    /// next tick. On a fault the joint commands `q̇ = 0` and passes the fault
    /// on. A pose-only message only updates the pose.
    #[inline]
    pub fn down(&mut self, msg: &mut Down) {
        self.step_down(msg, None)
    }

    /// [`JointPcu::down`], with `feed` (`k₂ᵀ V_o` on a coupled path)
    /// taken off the policy's `q̇`.
    #[inline]
    fn step_down(&mut self, msg: &mut Down, feed: Option<f64>) {
        if msg.status.is_pose_only() {
            self.tick = msg.tick;
            if msg.is_finite() {
                self.pass_pose(msg);
            } else {
                self.posed = false;
                *msg = Down::new(
                    self.tick,
                    Status::fault(FaultKind::NonFinite, self.id),
                    0.0,
                    &self.pose,
                    &Twist::zeros(),
                );
            }
            return;
        }
        let tick = self.tick + 1;
        let status = accept(self.id, tick, msg);
        self.tick = tick;
        if status.is_fault() {
            self.qdot = 0.0;
            self.twist = Twist::zeros();
            *msg = Down::new(tick, status, 0.0, &self.pose, &self.twist);
            return;
        }
        // A locked joint commands q̇ = 0 at once; its children see the twist
        // it really produces and compensate in this tick (ALGORITHM.md §4).
        let free = self.lock == Lock::Free;
        self.intent = if free {
            match feed {
                None => self.policy.apply(&msg.twist),
                Some(f) => self.policy.apply(&msg.twist) - f,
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
        self.twist = msg.twist + self.screw.twist() * self.qdot;
        advance(&mut self.tasks, msg.dt);
        self.pass_pose(msg);
        msg.twist = self.twist;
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
    fn pass_pose(&mut self, msg: &mut Down) {
        let same = self.set_frame(&msg.pose(), msg.status.is_pose_unchanged());
        msg.status = msg.status.with_pose_unchanged(same);
        msg.rotation = *self.pose.rotation.matrix();
        msg.translation = self.pose.translation.vector;
    }

    /// The joint frame, link pose and screw from the parent's pose and `q`
    /// (ALGORITHM.md §1), unless neither changed since the last computation
    /// (`parent_unchanged`: the parent says its pose is the one it sent
    /// before; a velocity-only tick, a pose pass at unchanged positions): the
    /// result would be the same. Returns true if the pose did not change.
    fn set_frame(&mut self, parent: &Pose, parent_unchanged: bool) -> bool {
        if self.posed && parent_unchanged && self.posed_q == self.q {
            return true;
        }
        self.posed_q = self.q;
        let frame = self.model.joint_frame(parent);
        self.pose = self.model.link_pose(&frame, self.q);
        self.screw = self.model.screw(&frame);
        self.posed = true;
        false
    }

    /// The last tick whose down pass reached the PCU.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The PCU's address.
    pub fn id(&self) -> PcuId {
        self.id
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

    /// The carried link's world pose (valid after a pose has come down).
    pub fn pose(&self) -> &Pose {
        &self.pose
    }

    /// The joint's screw at the current pose.
    pub fn screw(&self) -> &Screw {
        &self.screw
    }

    /// The link's spatial twist of the last tick.
    pub fn twist(&self) -> &Twist {
        &self.twist
    }

    /// The tasks on the link.
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// One task on the link, to change its reference.
    pub fn task_mut(&mut self, index: usize) -> Result<&mut Task, Error> {
        task_mut(&mut self.tasks, index)
    }

    /// Sets the position (an encoder reading); the pose follows with the next
    /// down message.
    pub fn set_position(&mut self, q: f64) -> Result<(), Error> {
        crate::check_numbers(Input::Position, [&q])?;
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

    /// Commands zero velocity now (between ticks): a stop.
    pub fn halt(&mut self) {
        self.qdot = 0.0;
        self.twist = Twist::zeros();
    }

    /// Ticks in which the joint clamped its q̇ to its limits, since built.
    pub fn clamps(&self) -> u64 {
        self.clamps
    }

    /// True if the last tick clamped q̇.
    pub fn clamped(&self) -> bool {
        self.clamped
    }

    /// True if the joint is locked.
    pub fn is_locked(&self) -> bool {
        self.lock != Lock::Free
    }

    /// Sets the damping μ ≥ 0.
    pub fn set_damping(&mut self, mu: f64) -> Result<(), Error> {
        crate::check_numbers(Input::Damping, [&mu])?;
        if mu < 0.0 {
            return Err(Error::NegativeDamping { value: mu });
        }
        self.damping = mu;
        Ok(())
    }
}
