//! What a joint PCU adds to its body: one joint, its elimination (ALGORITHM.md
//! §3, §3a) and its motion (§4).

use super::body::Body;
use super::coupled::MAP;
use crate::error::{Error, Input};
use crate::kinematics::{JointModel, Limits, Pose};
use crate::levels;
use crate::message::{
    Change, Cost, Coupled, Decision, Down, FaultKind, Kkt, PcuId, Prices, Status, Sweep, Up,
};
use crate::quadratic::Policy;
use crate::screw::{Screw, Twist};

/// The joint of a joint PCU (ALGORITHM.md §5): its geometry, limits,
/// damping μ and position, and what it keeps from tick to tick (its
/// policy, its screw at the current pose, its lock, and its part in the
/// active set of the tick's bounds, §12).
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
    /// Its part in the active set of the tick's bounds (ALGORITHM.md §12).
    active: Active,
    /// Ticks that ended with the joint held at a bound.
    held_ticks: u64,
    /// The strict levels the last up pass found near-singular at this
    /// joint (ALGORITHM.md §10; bit `k − 1` for level `k`).
    near_singular: u8,
}

/// Which of its bounds a joint is held at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    Lower,
    Upper,
}

impl Side {
    /// The bound of this side of `(lower, upper)`.
    fn of(self, (lower, upper): (f64, f64)) -> f64 {
        match self {
            Side::Lower => lower,
            Side::Upper => upper,
        }
    }
}

/// What a joint keeps for the primal active set of its tick's bounds
/// (ALGORITHM.md §12): whether it is in the working set, its iterate, and
/// its part of the last sweep's reduction.
#[derive(Clone, Copy, Debug)]
struct Active {
    /// The period of the last sweep (s; 0 before the first): a held joint's
    /// bound in the next up pass is the one of this period (and of its
    /// `q̇` of the last tick, for an acceleration limit).
    dt: f64,
    /// Held at this bound (in the working set), at `q̇ = value`.
    held: Option<Side>,
    value: f64,
    /// Held: the policy it would follow if free (and its feedback on a
    /// coupled path's other end), and the curvature of its cost in its
    /// `q̇`, for its multiplier.
    free: Policy,
    free_k2: Twist,
    curvature: f64,
    /// Held, and a strict level (the collision rows') eliminates it: its
    /// multiplier needs the rows' ([`Change::Price`]), kept in `prices`
    /// until the working set changes.
    strict: bool,
    prices: Option<Prices>,
    /// The bounds of the tick under way, `lower ≤ q̇ ≤ upper`.
    bounds: (f64, f64),
    /// The tick of `iterate` (the first sweep of a tick starts it).
    tick: u64,
    /// The active set's feasible point, and the last sweep's `q̇`.
    iterate: f64,
    swept: f64,
    /// The bound the step toward `swept` meets first, if any.
    hits: Option<Side>,
    /// Its part of the last sweep's reduction.
    part: Sweep,
    /// The last tick ended with the joint held at a bound.
    at_bound: bool,
}

impl Active {
    const NEW: Active = Active {
        dt: 0.0,
        held: None,
        value: 0.0,
        free: Policy::STILL,
        free_k2: Twist::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        curvature: 0.0,
        strict: false,
        prices: None,
        bounds: (f64::NEG_INFINITY, f64::INFINITY),
        tick: 0,
        iterate: 0.0,
        swept: 0.0,
        hits: None,
        part: Sweep::WHOLE,
        at_bound: false,
    };
}

/// A held joint leaves its bound only where its free optimum lies inside
/// by more than this, relative to `1 + |bound|` (rad/s or m/s): below it,
/// the multiplier's sign is rounding, and the joint at its bound is the
/// optimum to that accuracy.
const LEAVE_TOLERANCE: f64 = 1e-9;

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
            active: Active::NEW,
            held_ticks: 0,
            near_singular: 0,
        };
        joint.set_damping(damping)?;
        joint.set_position(q)?;
        Ok(joint)
    }

    /// The end of the up pass at a joint: unless `status` is a fault, the
    /// joint eliminates itself from the cost gathered in `msg` and keeps its
    /// policy. Held (locked), it passes the cost up unchanged (as if `μ =
    /// ∞`: upstream joints take over) after checking its numbers; held at a
    /// bound (ALGORITHM.md §12), it substitutes its fixed `q̇` into every
    /// level and keeps the policy it would follow if free, for its
    /// multiplier. Returns `msg`'s fault.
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
        let locked = self.hold();
        let (form, levels, mu) = (body.form, body.levels, self.damping);
        let costs = &mut msg.cost[..levels];
        let out = if locked {
            costs
                .iter()
                .all(Cost::is_finite)
                .then_some((Policy::STILL, 0))
        } else if let Some(value) = self.held_value() {
            levels::hold(costs, form, &self.screw, value, mu).map(|(p, held, near)| {
                let a = &mut self.active;
                (a.free, a.curvature) = (held.free, held.curvature);
                a.strict = held.strict && body.rows.is_some();
                (p, near)
            })
        } else {
            levels::eliminate(costs, form, &self.screw, mu)
        };
        self.mark(&mut msg.status);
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

    /// Held at a bound in this up pass: the bound's `q̇` at the current
    /// position over the last sweep's period (ALGORITHM.md §12), kept. A
    /// bound that is no number there (no period yet, no limit on that
    /// side) frees the joint.
    fn held_value(&mut self) -> Option<f64> {
        let a = &mut self.active;
        let side = a.held?;
        let value = (a.dt > 0.0)
            .then(|| side.of(self.limits.bounds(self.q, self.qdot, a.dt)))
            .filter(|v| v.is_finite());
        match value {
            Some(v) => a.value = v,
            None => a.held = None,
        }
        value
    }

    /// The flags of an up message from this joint: its `q̇` is bounded
    /// (ALGORITHM.md §12), it is held at a bound.
    fn mark(&self, status: &mut Status) {
        let l = &self.limits;
        let range = l.lower.is_finite() || l.upper.is_finite();
        if l.velocity.is_finite() || l.acceleration.is_finite() || range {
            status.flags |= Status::BOUNDED;
        }
        if self.active.held.is_some() {
            status.flags |= Status::HELD;
        }
    }

    /// The end of the up step on a coupled path (ALGORITHM.md §9 steps 1
    /// and 3): unless `status` is a fault, the joint eliminates itself from
    /// `wide` with `s` padded to `(s, 0)` and keeps its policy, and on the
    /// b-path carries the map through itself. Locked, the joint passes the
    /// cost up unchanged, as in [`JointPcu::finish_up`], and the map as for
    /// a still joint; held at a bound, it substitutes its fixed `q̇`.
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
        let locked = self.hold();
        let (form, levels, mu) = (body.form, body.levels, self.damping);
        let out = if locked {
            wide.is_finite(levels)
                .then_some(((Policy::STILL, Twist::zeros()), 0))
        } else if let Some(value) = self.held_value() {
            let costs = &mut wide.cost[..levels];
            levels::hold(costs, form, &self.screw, value, mu).map(|(p, held, near)| {
                let a = &mut self.active;
                ((a.free, a.free_k2), a.curvature) = (held.free, held.curvature);
                a.strict = held.strict && body.rows.is_some();
                (p, near)
            })
        } else {
            levels::eliminate(&mut wide.cost[..levels], form, &self.screw, mu)
        };
        let Some(((policy, k2), near_singular)) = out else {
            (self.policy, self.k2, *wide) = fault(Status::fault(FaultKind::NonFinite, body.id));
            return;
        };
        (self.policy, self.k2, self.near_singular) = (policy, k2, near_singular);
        self.mark(&mut wide.status);
        if wide.status.flags & MAP != 0 && !locked {
            wide.map.through(self.screw.twist(), &policy, &k2);
        }
    }

    /// The down step at a joint (ALGORITHM.md §4–5, §12), in place. A
    /// sweep's message: the joint computes its `q̇` of the sweep, `k0 − kᵀ
    /// V_parent` (on a coupled path `− k₂ᵀ V_o`, `V_o` in `side`) or its
    /// held value, and its part of the reduction, and sends `V = V_parent +
    /// s q̇` on; nothing moves. A decision: the joint steps its iterate and
    /// joins or leaves the working set. The tick's closing message: the
    /// joint moves at the sweeps' result (without sweeps, at its policy's
    /// `q̇`), `q` advances by `q̇ dt`, then the link's new pose follows
    /// from the parent's new pose, for the next tick. On a fault the joint
    /// commands `q̇ = 0` and passes the fault on. A pose-only message only
    /// updates the pose.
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
        let mut status = body.accept(tick, msg);
        let decision = msg.decided();
        if msg.status.is_decision() && decision.is_none() && !status.is_fault() {
            status = Status::fault(FaultKind::WrongPhase, body.id);
        }
        if status.is_fault() {
            body.tick = tick;
            self.qdot = 0.0;
            self.active.held = None;
            body.twist = Twist::zeros();
            *msg = Down::new(tick, status, 0.0, &body.pose, &body.twist);
            return;
        }
        let free = self.lock == Lock::Free;
        if msg.status.is_sweep() {
            self.sweep(body, msg, side, tick);
            return;
        }
        if let Some(d) = decision {
            self.decide(body.id, &d);
            return;
        }
        body.tick = tick;
        // A locked joint commands q̇ = 0 at once; its children see the twist
        // it really produces and compensate in this tick (ALGORITHM.md §4).
        let a = &mut self.active;
        let (iterate, swept) = (Status::ITERATE, Status::SWEPT);
        self.qdot = if !free {
            0.0
        } else if a.tick == tick && msg.status.flags & iterate != 0 {
            a.iterate
        } else if a.tick == tick && msg.status.flags & swept != 0 {
            a.swept
        } else {
            self.policy.apply(&msg.twist) - side.map_or(0.0, |o| self.k2.dot(&o.twist))
        };
        if !free {
            a.held = None;
        }
        a.at_bound =
            a.tick == tick && a.held.is_some() && msg.status.flags & (iterate | swept) != 0;
        if a.at_bound {
            self.held_ticks += 1;
        }
        self.advance(msg.dt);
        body.twist = msg.twist + self.screw.twist() * self.qdot;
        body.advance(msg.dt);
        self.pass_pose(body, msg);
        msg.twist = body.twist;
    }

    /// A sweep's down step (ALGORITHM.md §12): the joint's `q̇` of the
    /// working set's optimum given `V_parent`, its bounds over the sweep's
    /// period, and its part of the reduction — free, the step `α` toward
    /// that `q̇` its bounds allow; held, its multiplier
    /// `λ = 2 a (q̇_free − value)` toward the inside (`a`: the curvature of
    /// its cost in `q̇`, `q̇_free` the `q̇` it would take if free), which has
    /// the wrong sign where positive. The first sweep of a tick starts the
    /// iterate: the held value, or 0 moved into the bounds.
    fn sweep(&mut self, body: &mut Body, msg: &mut Down, side: Option<&Coupled>, tick: u64) {
        let other = side.map_or(Twist::zeros(), |o| o.twist);
        let a = &mut self.active;
        let dt = msg.dt;
        let bounds = if dt > 0.0 {
            self.limits.bounds(self.q, self.qdot, dt)
        } else {
            (f64::NEG_INFINITY, f64::INFINITY)
        };
        let first = a.tick != tick;
        (a.tick, a.dt, a.bounds, a.part, a.hits) = (tick, dt, bounds, Sweep::WHOLE, None);
        if first {
            a.prices = None;
        }
        let id = Some(body.id);
        let v = if self.lock != Lock::Free {
            a.iterate = 0.0;
            0.0
        } else if let Some(held) = a.held {
            let c = a.value;
            a.iterate = c;
            a.part.stale = held.of(bounds) != c;
            let free = a.free.apply(&msg.twist) - a.free_k2.dot(&other);
            let inward = match held {
                Side::Lower => free - c,
                Side::Upper => c - free,
            };
            // Eliminated by the rows' level, its multiplier is the
            // reduction's ([`JointPcu::part`]).
            let own = !a.strict;
            if own && bounds.0 < bounds.1 && inward > LEAVE_TOLERANCE * (1.0 + c.abs()) {
                (a.part.lambda, a.part.leave) = (2.0 * a.curvature * inward, id);
            }
            c
        } else {
            let v = self.policy.apply(&msg.twist) - self.k2.dot(&other);
            if first {
                a.iterate = 0.0_f64.clamp(bounds.0, bounds.1);
            }
            let x = a.iterate;
            let (edge, hits) = if v > bounds.1 {
                (bounds.1, Side::Upper)
            } else if v < bounds.0 {
                (bounds.0, Side::Lower)
            } else {
                (v, Side::Upper)
            };
            if edge != v {
                a.hits = Some(hits);
                a.part.alpha = ((edge - x) / (v - x)).clamp(0.0, 1.0);
                a.part.join = id;
            }
            v
        };
        a.swept = v;
        body.twist = msg.twist + self.screw.twist() * v;
        msg.twist = body.twist;
        if body.rows.is_some() {
            let iterate = msg.iterate() + self.screw.twist() * a.iterate;
            msg.set_iterate(&iterate);
        }
    }

    /// The root's decision after a sweep (ALGORITHM.md §12): a free joint's
    /// iterate moves by `α` toward its sweep's `q̇` (to it exactly where
    /// `α = 1`); the joint named joins the working set at the bound its
    /// step met, or leaves it; a redo takes each held joint's bound of the
    /// sweep's period (none there: it is free).
    fn decide(&mut self, id: PcuId, d: &Decision) {
        if self.lock != Lock::Free {
            return;
        }
        let a = &mut self.active;
        if !matches!(d.change, Change::Price(_) | Change::Redo) {
            a.prices = None;
        }
        if let Change::Cold { zero: true } = d.change {
            a.held = None;
            a.iterate = 0.0_f64.clamp(a.bounds.0, a.bounds.1);
            return;
        }
        if a.held.is_none() {
            a.iterate = if d.alpha == 1.0 {
                a.swept
            } else {
                a.iterate + d.alpha * (a.swept - a.iterate)
            };
        }
        match d.change {
            Change::Join(p) if p == id => {
                if let Some(side) = a.hits {
                    a.held = Some(side);
                    a.value = side.of(a.bounds);
                    a.iterate = a.value;
                }
            }
            Change::Leave(p) if p == id => a.held = None,
            Change::Price(p) => a.prices = Some(p),
            Change::Redo => {
                if let Some(side) = a.held {
                    let c = side.of(a.bounds);
                    if c.is_finite() {
                        a.value = c;
                    } else {
                        a.held = None;
                    }
                }
            }
            _ => {}
        }
    }

    /// Its part of the last sweep's reduction (ALGORITHM.md §12); where
    /// the network keeps collision rows, its terms of the rows' sums
    /// `kkt` too: free, `a_r = c_rᵀ s` into `G` and `h`
    /// ([`Kkt::add_free_joint`]); held and eliminated by the rows' level,
    /// its multiplier `ν = ∂f − Σ_r λ_r a_r` from the rows' multipliers
    /// the root sent ([`Change::Price`]), or, without them, the mark that
    /// it needs them.
    pub(super) fn part(&mut self, id: PcuId, kkt: Option<&mut Kkt>) -> &Sweep {
        let Some(kkt) = kkt else {
            return &self.active.part;
        };
        if self.lock != Lock::Free {
            return &self.active.part;
        }
        let (s, mu, a) = (*self.screw.twist(), self.damping, &mut self.active);
        let Some(side) = a.held else {
            kkt.add_free_joint(&s, mu, a.swept);
            return &self.active.part;
        };
        if !a.strict || kkt.count == 0 {
            return &self.active.part;
        }
        let Some(prices) = &a.prices else {
            kkt.unpriced = true;
            return &self.active.part;
        };
        let df = 2.0 * (s.dot(&kkt.wrench) + mu * a.value);
        let (mut nu, mut size) = (df, df.abs());
        for r in 0..kkt.count {
            let Some(lambda) = prices.of(kkt.ids[r]) else {
                kkt.unpriced = true;
                return &self.active.part;
            };
            let term = lambda * kkt.c[r].dot(&s);
            (nu, size) = (nu - term, size + term.abs());
        }
        let wrong = match side {
            Side::Lower => -nu,
            Side::Upper => nu,
        };
        if a.bounds.0 < a.bounds.1 && wrong > LEAVE_TOLERANCE * (1.0 + size) {
            (a.part.lambda, a.part.leave) = (wrong, Some(id));
        }
        &self.active.part
    }

    /// A moving tick of `dt` s: `q` advances by `q̇ dt`, never past a limit
    /// it was within (the product may round one ulp beyond the bound the
    /// sweeps kept it to).
    fn advance(&mut self, dt: f64) {
        let before = self.q;
        self.q += self.qdot * dt;
        if let Some((lower, upper)) = self.limits.range() {
            if (lower..=upper).contains(&before) {
                self.q = self.q.clamp(lower, upper);
            }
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

    /// Ticks that ended with the joint held at a bound of its `q̇`
    /// (ALGORITHM.md §12), since built.
    pub fn held_ticks(&self) -> u64 {
        self.held_ticks
    }

    /// True if the last tick ended with the joint held at a bound of its
    /// `q̇` (its position or speed limit, ALGORITHM.md §12).
    pub fn at_bound(&self) -> bool {
        self.active.at_bound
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
