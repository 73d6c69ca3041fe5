//! Operational-space tasks: a selection `H` of a tool point's twist, its weight
//! and its desired value (ALGORITHM.md §2), the task's quadratic (§3) and the
//! closed-loop IK reference (§6).

use crate::error::{check_numbers, Error, Input, TrajectoryFault};
use crate::factor::{Factor, Row};
use crate::kinematics::{pose_error, Pose};
use crate::levels::MAX_LEVELS;
use crate::quadratic::Quadratic;
use crate::screw::{twist_at, Twist};
use crate::trajectory::Trajectory;
use nalgebra::{Vector3, Vector6};

/// A tool's distance to its target pose: the norms of the orientation error
/// (rad) and of the position error (m) of ALGORITHM.md §6.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseError {
    /// Orientation error (rad): the rotation vector's norm.
    pub orientation: f64,
    /// Position error (m).
    pub position: f64,
}

impl PoseError {
    /// The larger of each part (NaN-free parts win: `NaN.max(x) = x`).
    pub fn max(self, other: PoseError) -> PoseError {
        PoseError {
            orientation: self.orientation.max(other.orientation),
            position: self.position.max(other.position),
        }
    }
}

/// The first six entries of `theta`, zero-padded to six: a velocity target
/// as [`Task::set_velocity_rows`] takes it, with `theta.len()` beside it.
pub(crate) fn padded(theta: &[f64]) -> Vector6<f64> {
    let mut v = Vector6::zeros();
    let n = theta.len().min(6);
    v.as_mut_slice()[..n].copy_from_slice(&theta[..n]);
    v
}

/// The usual selections.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum TaskKind {
    /// All of `[ω; v]`: `H = I₆`, 6 rows.
    Pose,
    /// Linear velocity of the tool point: `H = [0 I₃]`, 3 rows.
    Position,
    /// Angular velocity: `H = [I₃ 0]`, 3 rows.
    Orientation,
}

/// A selection `H` (m×6, 1 ≤ m ≤ 6) applied to the tool point's twist
/// `[ω; v_p]` (angular-first, world axes). Any linear map; rank-deficient allowed.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Selection {
    rows: [Vector6<f64>; 6],
    m: usize,
    /// The usual kind whose `H` this is, exactly, if any: its quadratic has
    /// a closed form ([`Quadratic::add_angular_rows`],
    /// [`Quadratic::add_linear_rows`]).
    kind: Option<TaskKind>,
}

impl Selection {
    /// `H` from its rows (each `[h_ω; h_v]`, world axes).
    pub fn new(rows: &[[f64; 6]]) -> Result<Selection, Error> {
        let m = rows.len();
        if m == 0 || m > 6 {
            return Err(Error::SelectionRows { rows: m });
        }
        check_numbers(Input::Selection, rows.iter().flatten())?;
        let mut out = [Vector6::zeros(); 6];
        for (o, r) in out.iter_mut().zip(rows) {
            *o = Vector6::from(*r);
        }
        let kind = [TaskKind::Pose, TaskKind::Position, TaskKind::Orientation]
            .into_iter()
            .find(|&k| {
                let usual = Selection::of(k);
                usual.m == m && usual.rows == out
            });
        Ok(Selection { rows: out, m, kind })
    }

    /// The selection of a [`TaskKind`].
    pub fn of(kind: TaskKind) -> Selection {
        let (first, m) = match kind {
            TaskKind::Pose => (0, 6),
            TaskKind::Position => (3, 3),
            TaskKind::Orientation => (0, 3),
        };
        let mut rows = [Vector6::zeros(); 6];
        for (i, row) in rows.iter_mut().take(m).enumerate() {
            row[first + i] = 1.0;
        }
        Selection {
            rows,
            m,
            kind: Some(kind),
        }
    }

    /// Number of rows `m`.
    pub fn rows(&self) -> usize {
        self.m
    }

    /// Row `i` of `H`.
    pub fn row(&self, i: usize) -> &Vector6<f64> {
        &self.rows[i]
    }

    /// `H x` for a 6-vector (entries past `m` are zero).
    pub fn apply(&self, x: &Vector6<f64>) -> Vector6<f64> {
        let mut out = Vector6::zeros();
        for i in 0..self.m {
            out[i] = self.rows[i].dot(x);
        }
        out
    }
}

/// Closed-loop IK gains `K` (1/s): orientation rows and position rows, and
/// the largest speeds the feedback `K e` may ask for (rad/s, m/s; ∞ for no
/// bound). Bounding the feedback keeps a far or unreachable target from
/// asking for speeds no joint can give; the feed-forward is not bounded.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Gains {
    /// Gain on the orientation error (1/s).
    pub orientation: f64,
    /// Gain on the position error (1/s).
    pub position: f64,
    /// Largest angular speed of the feedback (rad/s).
    pub max_angular: f64,
    /// Largest linear speed of the feedback (m/s).
    pub max_linear: f64,
}

impl Gains {
    /// The same gain on orientation and position, unbounded feedback.
    pub fn uniform(k: f64) -> Result<Gains, Error> {
        Gains::new(k, k)
    }

    /// Checked gains, unbounded feedback.
    pub fn new(orientation: f64, position: f64) -> Result<Gains, Error> {
        for g in [orientation, position] {
            check_numbers(Input::Gain, [&g])?;
            if g < 0.0 {
                return Err(Error::NegativeGain { value: g });
            }
        }
        Ok(Gains {
            orientation,
            position,
            max_angular: f64::INFINITY,
            max_linear: f64::INFINITY,
        })
    }

    /// The same gains with the feedback bounded to `max_angular` rad/s and
    /// `max_linear` m/s (each > 0; ∞ for no bound).
    pub fn with_max_speeds(self, max_angular: f64, max_linear: f64) -> Result<Gains, Error> {
        for v in [max_angular, max_linear] {
            if v.is_nan() || v <= 0.0 {
                return Err(Error::Trajectory {
                    what: TrajectoryFault::SpeedBound,
                    value: v,
                });
            }
        }
        Ok(Gains {
            max_angular,
            max_linear,
            ..self
        })
    }

    /// Checks gains built field by field.
    fn check(&self) -> Result<(), Error> {
        Gains::new(self.orientation, self.position)?
            .with_max_speeds(self.max_angular, self.max_linear)?;
        Ok(())
    }

    /// The feedback `K e` of a pose error `e = [e_ω; e_p]` (ALGORITHM.md §6),
    /// each half scaled down to its speed bound.
    pub fn feedback(&self, e: &Vector6<f64>) -> Vector6<f64> {
        let bounded = |v: Vector3<f64>, max: f64| {
            let n = v.norm();
            if n > max {
                v * (max / n)
            } else {
                v
            }
        };
        let w = bounded(
            Vector3::new(e[0], e[1], e[2]) * self.orientation,
            self.max_angular,
        );
        let v = bounded(
            Vector3::new(e[3], e[4], e[5]) * self.position,
            self.max_linear,
        );
        Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z)
    }
}

/// Where a task's desired value `θ̄` comes from.
// Fixed size, no heap: a PCU holds any reference as is.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Reference {
    /// `θ̄` given directly (m entries used; rad/s and m/s, world axes).
    Velocity(Vector6<f64>),
    /// Closed-loop IK toward a desired tool pose (world frame), with a
    /// feed-forward tool twist `ẋ_d = [ω_d; v_d]` at the tool point:
    /// `θ̄ = H (ẋ_d + K e)` (ALGORITHM.md §6).
    Pose {
        /// Desired pose of the tool frame.
        target: Pose,
        /// Feed-forward `[ω_d; v_d]` (rad/s, m/s), zero to reach.
        feedforward: Twist,
        /// The gains `K`.
        gains: Gains,
    },
    /// Closed-loop IK along a trajectory the task's PCU samples at its own
    /// tick time (s since the reference was set): `x_d(t)`, `ẋ_d(t)`.
    Track {
        /// The path.
        trajectory: Trajectory,
        /// The gains `K`.
        gains: Gains,
    },
}

impl Reference {
    /// The desired tool pose, feed-forward twist and gains at `t` s since the
    /// reference was set; `None` for a velocity reference.
    #[inline]
    pub fn target_at(&self, t: f64) -> Option<(Pose, Twist, Gains)> {
        match self {
            Reference::Velocity(_) => None,
            Reference::Pose {
                target,
                feedforward,
                gains,
            } => Some((*target, *feedforward, *gains)),
            Reference::Track { trajectory, gains } => {
                let (pose, twist) = trajectory.sample(t);
                Some((pose, twist, *gains))
            }
        }
    }
}

/// One task on a body (ALGORITHM.md §2): selection `H`, per-row weights
/// (diagonal `W ⪰ 0`), a tool frame in the body's frame, and its reference.
/// The PCU that owns the body owns the task.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Task {
    selection: Selection,
    weights: [f64; 6],
    tool: Pose,
    reference: Reference,
    /// Time since the reference was set (s): the sum of the periods of the
    /// ticks the owner PCU ran since.
    elapsed: f64,
    /// From the last up pass: the tool point (world, m) and `θ̄`.
    point: Vector3<f64>,
    theta: Vector6<f64>,
    /// For a relative task (ALGORITHM.md §9), the other body.
    partner: Option<Partner>,
    /// Its priority level (ALGORITHM.md §10): 1 the highest.
    priority: u8,
}

/// The other body `b` of a relative task, as the task's PCU (on `a`) knows it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
struct Partner {
    /// The frame a relative pose is measured in, in `b`'s body frame.
    frame: Pose,
    /// That frame's world pose, and this task's tool pose, of one tick: the
    /// last that reached the PCU (`None` before the first).
    poses: Option<(Pose, Pose)>,
    /// A rigid hold waiting for its first poses: then its target becomes
    /// the relative pose they show, with these gains.
    hold: Option<Gains>,
}

impl Task {
    /// A task of selection `H` on the tool frame `tool` (in the body frame),
    /// weight 1 on every row, reference `θ̄ = 0`.
    pub fn new(selection: Selection, tool: Pose) -> Result<Task, Error> {
        let m = tool.rotation.matrix();
        check_numbers(Input::Tool, m.iter().chain(tool.translation.vector.iter()))?;
        Ok(Task {
            selection,
            weights: [1.0; 6],
            tool,
            reference: Reference::Velocity(Vector6::zeros()),
            elapsed: 0.0,
            point: Vector3::zeros(),
            theta: Vector6::zeros(),
            partner: None,
            priority: 1,
        })
    }

    /// A task of a usual kind at the body's own frame.
    pub fn of(kind: TaskKind) -> Task {
        Task {
            selection: Selection::of(kind),
            weights: [1.0; 6],
            tool: Pose::identity(),
            reference: Reference::Velocity(Vector6::zeros()),
            elapsed: 0.0,
            point: Vector3::zeros(),
            theta: Vector6::zeros(),
            partner: None,
            priority: 1,
        }
    }

    /// This task made relative (ALGORITHM.md §9): its rows act on the twist
    /// of its tool point relative to another body `b`, `H X(p) (V_a − V_b)`
    /// (world axes), and a pose reference is the tool's pose in `frame`
    /// (a frame fixed to `b`, given in `b`'s body frame). A velocity
    /// reference is that relative twist, world axes, angular-first.
    pub fn relative_to(mut self, frame: Pose) -> Result<Task, Error> {
        let m = frame.rotation.matrix();
        check_numbers(Input::Tool, m.iter().chain(frame.translation.vector.iter()))?;
        self.partner = Some(Partner {
            frame,
            poses: None,
            hold: None,
        });
        Ok(self)
    }

    /// A relative task that holds the relative pose it first sees (a closed
    /// chain: both hands on one rigid object), with gains `gains`: until
    /// then its reference is the relative twist 0.
    pub fn holding(mut self, gains: Gains) -> Result<Task, Error> {
        gains.check()?;
        match &mut self.partner {
            Some(p) => p.hold = Some(gains),
            None => return Err(Error::NotRelative),
        }
        self.reference = Reference::Velocity(Vector6::zeros());
        Ok(self)
    }

    /// True for a relative task ([`Task::relative_to`]).
    pub fn is_relative(&self) -> bool {
        self.partner.is_some()
    }

    /// True for a relative task still waiting for the pose it holds.
    pub fn is_holding(&self) -> bool {
        self.partner.is_some_and(|p| p.hold.is_some())
    }

    /// A relative task's frame on `b`, in `b`'s body frame.
    pub fn partner_frame(&self) -> Option<&Pose> {
        self.partner.as_ref().map(|p| &p.frame)
    }

    /// A relative task learns the world pose of `b`'s body and, of the same
    /// tick, its own body's (ALGORITHM.md §9: `b`'s pose rides up the
    /// b-path and down the a-path); a hold takes them as its target.
    pub fn set_partner(&mut self, body_b: &Pose, body_a: &Pose) {
        let tool = self.tool_pose(body_a);
        let Some(p) = &mut self.partner else { return };
        let frame = body_b * p.frame;
        p.poses = Some((frame, tool));
        if let Some(gains) = p.hold.take() {
            self.reference = Reference::Pose {
                target: frame.inverse() * tool,
                feedforward: Twist::zeros(),
                gains,
            };
            self.elapsed = 0.0;
        }
    }

    /// `θ̄` of a relative task (ALGORITHM.md §9, §6 applied to `b⁻¹ a`) for
    /// the world pose `frame` of its frame on `b` and its tool's `tool`:
    /// the velocity given, or `H R (ẋ_d + K e)` with `e` the error of the
    /// relative pose `frame⁻¹ tool` toward the target and `ẋ_d` the
    /// feed-forward, both in `frame`'s axes, and `R = diag(R_f, R_f)` the
    /// frame's rotation to world axes.
    pub fn relative_desired(&self, frame: &Pose, tool: &Pose) -> Vector6<f64> {
        match self.reference.target_at(self.elapsed) {
            None => self.velocity(),
            Some((target, feedforward, gains)) => {
                let e = pose_error(&(frame.inverse() * tool), &target);
                let local = feedforward + gains.feedback(&e);
                let r = frame.rotation;
                let w = r * Vector3::new(local[0], local[1], local[2]);
                let v = r * Vector3::new(local[3], local[4], local[5]);
                self.selection
                    .apply(&Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z))
            }
        }
    }

    /// The velocity reference's `θ̄` (zero for another reference).
    fn velocity(&self) -> Vector6<f64> {
        match &self.reference {
            Reference::Velocity(v) => *v,
            _ => Vector6::zeros(),
        }
    }

    /// For a relative task with a pose or trajectory reference: the
    /// (orientation, position) error norms (rad, m) of its tool relative to
    /// `b` now, from both bodies' world poses; `None` for a velocity
    /// reference or an absolute task.
    pub fn relative_error_norms(&self, body_a: &Pose, body_b: &Pose) -> Option<PoseError> {
        let p = self.partner.as_ref()?;
        let (target, _, _) = self.reference.target_at(self.elapsed)?;
        let rel = (body_b * p.frame).inverse() * self.tool_pose(body_a);
        Some(self.error_norms(&pose_error(&rel, &target)))
    }

    /// The error norms a PCU reports after a tick (rad, m; `None` for a
    /// velocity reference): an absolute task's of its body's pose `body`
    /// now ([`Task::pose_error_norms`]); a relative task's of the two poses
    /// that last reached its PCU, both of one tick — the start of the tick
    /// just done (`b`'s pose after it reaches `a` with the next tick).
    pub fn reported_error_norms(&self, body: &Pose) -> Option<PoseError> {
        let Some(p) = &self.partner else {
            return self.pose_error_norms(body);
        };
        let (frame, tool) = p.poses?;
        let (target, _, _) = self.reference.target_at(self.elapsed)?;
        Some(self.error_norms(&pose_error(&(frame.inverse() * tool), &target)))
    }

    /// The same weight on every row.
    pub fn with_weight(self, w: f64) -> Result<Task, Error> {
        self.with_weights(&[w; 6][..self.selection.m])
    }

    /// One weight per row of `H` (diagonal `W`).
    pub fn with_weights(mut self, w: &[f64]) -> Result<Task, Error> {
        let m = self.selection.m;
        if w.len() != m {
            return Err(Error::WeightRows {
                expected: m,
                got: w.len(),
            });
        }
        for (row, &value) in w.iter().enumerate() {
            check_numbers(Input::Weight, [&value])?;
            if value < 0.0 {
                return Err(Error::NegativeWeight { row, value });
            }
        }
        self.weights = [0.0; 6];
        self.weights[..m].copy_from_slice(w);
        Ok(self)
    }

    /// Replaces the tool frame (in the body frame).
    pub fn with_tool(self, tool: Pose) -> Result<Task, Error> {
        let mut t = Task::new(self.selection, tool)?;
        t.weights = self.weights;
        t.reference = self.reference;
        t.priority = self.priority;
        Ok(t)
    }

    /// The task at priority level `level` (ALGORITHM.md §10), 1 (the
    /// highest, and every task's unless told) to [`MAX_LEVELS`]: it is met
    /// as well as it can be within the freedom that the tasks of the levels
    /// above leave.
    pub fn with_priority(mut self, level: u32) -> Result<Task, Error> {
        if level == 0 || level as usize > MAX_LEVELS {
            return Err(Error::Priority {
                level,
                max: MAX_LEVELS as u32,
            });
        }
        self.priority = level as u8;
        Ok(self)
    }

    /// Its priority level: 1 the highest.
    pub fn priority(&self) -> u32 {
        u32::from(self.priority)
    }

    /// Rows `m` of `H`.
    pub fn rows(&self) -> usize {
        self.selection.m
    }

    /// The selection `H`.
    pub fn selection(&self) -> &Selection {
        &self.selection
    }

    /// The per-row weights (entries past `m` are zero).
    pub fn weights(&self) -> &[f64] {
        &self.weights[..self.selection.m]
    }

    /// The tool frame in the body frame.
    pub fn tool(&self) -> &Pose {
        &self.tool
    }

    /// The reference.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// Sets `θ̄` directly (m entries; rad/s and m/s, world axes).
    pub fn set_velocity(&mut self, theta: &[f64]) -> Result<(), Error> {
        self.set_velocity_rows(&padded(theta), theta.len())
    }

    /// Sets `θ̄` from the first `rows` entries of `theta` (as a command
    /// carries it), where `rows` must be the task's row count; the rest of
    /// `theta` is ignored.
    pub fn set_velocity_rows(&mut self, theta: &Vector6<f64>, rows: usize) -> Result<(), Error> {
        let m = self.selection.m;
        if rows != m {
            return Err(Error::TargetRows {
                expected: m,
                got: rows,
            });
        }
        check_numbers(Input::Target, theta.iter().take(m))?;
        let mut v = *theta;
        v.as_mut_slice()[m..].fill(0.0);
        self.reference = Reference::Velocity(v);
        Ok(())
    }

    /// Sets a reference (checked: finite numbers within
    /// ±[`MAX_MAGNITUDE`](crate::MAX_MAGNITUDE)).
    pub fn set_reference(&mut self, reference: Reference) -> Result<(), Error> {
        match &reference {
            Reference::Velocity(v) => check_numbers(Input::Target, v.iter())?,
            Reference::Pose {
                target,
                feedforward,
                gains,
            } => {
                gains.check()?;
                check_numbers(
                    Input::Target,
                    target
                        .rotation
                        .matrix()
                        .iter()
                        .chain(target.translation.vector.iter())
                        .chain(feedforward.iter()),
                )?;
            }
            Reference::Track { trajectory, gains } => {
                gains.check()?;
                trajectory.check()?;
            }
        }
        self.reference = reference;
        self.elapsed = 0.0;
        Ok(())
    }

    /// Time since the reference was set (s).
    pub fn elapsed(&self) -> f64 {
        self.elapsed
    }

    /// The owner PCU ran a tick of period `dt` (s): the trajectory's clock
    /// advances.
    #[inline]
    pub fn advance(&mut self, dt: f64) {
        self.elapsed += dt;
    }

    /// The tool frame's world pose, from the body's world pose.
    #[inline]
    pub fn tool_pose(&self, body: &Pose) -> Pose {
        body * self.tool
    }

    /// `θ̄` for the current tool pose (ALGORITHM.md §6): the given velocity, or
    /// `H (ẋ_d + K e)` with `e` the [`pose_error`] toward the target.
    /// For a relative task, [`Task::relative_desired`] at the poses it last
    /// learnt ([`Task::set_partner`]), and the relative twist 0 before any.
    pub fn desired(&self, tool_pose: &Pose) -> Vector6<f64> {
        if let Some(p) = &self.partner {
            return match &p.poses {
                Some((frame, tool)) => self.relative_desired(frame, tool),
                None if p.hold.is_some() => Vector6::zeros(),
                None => self.velocity(),
            };
        }
        match self.reference.target_at(self.elapsed) {
            None => match &self.reference {
                Reference::Velocity(v) => *v,
                _ => unreachable!("only a velocity reference has no target"), // ok: target_at
            },
            Some((target, feedforward, gains)) => {
                let e = pose_error(tool_pose, &target);
                self.selection.apply(&(feedforward + gains.feedback(&e)))
            }
        }
    }

    /// The task's quadratic at the body's current pose (ALGORITHM.md §3):
    /// `B = H X(p)`, `P = Bᵀ W B`, `r = Bᵀ W θ̄`, `γ = θ̄ᵀ W θ̄`. Row `h = [h_ω; h_v]`
    /// of `H` gives row `[h_ω + p × h_v; h_v]` of `B`. Adds into `acc`.
    #[inline]
    pub fn add_quadratic(&mut self, body: &Pose, acc: &mut Quadratic) {
        let tool_pose = self.tool_pose(body);
        self.point = tool_pose.translation.vector;
        self.theta = self.desired(&tool_pose);
        let (w, th) = (&self.weights, &self.theta);
        let three = |a: &[f64]| [a[0], a[1], a[2]];
        match self.selection.kind {
            Some(TaskKind::Pose) => {
                acc.add_angular_rows(&three(&w[..3]), &three(&th.as_slice()[..3]));
                acc.add_linear_rows(&self.point, &three(&w[3..]), &three(&th.as_slice()[3..]));
                return;
            }
            Some(TaskKind::Orientation) => {
                acc.add_angular_rows(&three(&w[..3]), &three(&th.as_slice()[..3]));
                return;
            }
            Some(TaskKind::Position) => {
                acc.add_linear_rows(&self.point, &three(&w[..3]), &three(&th.as_slice()[..3]));
                return;
            }
            None => {}
        }
        for i in 0..self.selection.m {
            let h = &self.selection.rows[i];
            let hv = Vector3::new(h[3], h[4], h[5]);
            let top = self.point.cross(&hv);
            let b = Vector6::new(h[0] + top.x, h[1] + top.y, h[2] + top.z, h[3], h[4], h[5]);
            acc.add_row(&b, self.weights[i], self.theta[i]);
        }
    }

    /// The task's rows at the body's current pose, folded into a factor
    /// (ALGORITHM.md §3a): `[W^½ B | W^½ θ̄]` with `B = H X(p)`, row
    /// `h = [h_ω; h_v]` of `H` giving row `[h_ω + p × h_v; h_v]` of `B`.
    #[inline]
    pub fn add_factor(&mut self, body: &Pose, acc: &mut Factor) {
        let (mut rows, m) = self.factor_rows(body);
        acc.add_rows(&mut rows[..m]);
    }

    /// The task's rows `[W^½ B | W^½ θ̄]` at the body's current pose (as
    /// [`Task::add_factor`] folds them), and how many there are.
    #[inline]
    pub fn factor_rows(&mut self, body: &Pose) -> ([Row; 6], usize) {
        let tool_pose = self.tool_pose(body);
        self.point = tool_pose.translation.vector;
        self.theta = self.desired(&tool_pose);
        let mut rows: [Row; 6] = [[0.0; 7]; 6];
        let m = self.selection.m;
        for (i, row) in rows[..m].iter_mut().enumerate() {
            let h = &self.selection.rows[i];
            let hv = Vector3::new(h[3], h[4], h[5]);
            let top = self.point.cross(&hv);
            let b = Vector6::new(h[0] + top.x, h[1] + top.y, h[2] + top.z, h[3], h[4], h[5]);
            *row = Factor::row(&b, self.weights[i], self.theta[i]);
        }
        (rows, m)
    }

    /// For a pose or trajectory reference, the (orientation, position) error
    /// norms (rad, m) of the tool now, from the body's world pose, each 0 if
    /// the selection has no row on it; `None` for a velocity reference.
    pub fn pose_error_norms(&self, body: &Pose) -> Option<PoseError> {
        let (target, _, _) = self.reference.target_at(self.elapsed)?;
        let e = pose_error(&self.tool_pose(body), &target);
        Some(self.error_norms(&e))
    }

    /// The norms of the parts of a pose error `e` the selection acts on.
    fn error_norms(&self, e: &Vector6<f64>) -> PoseError {
        // Only the parts the selection acts on: a position task has no
        // orientation error to report, an orientation task no position error.
        let (mut angular, mut linear) = (false, false);
        for i in 0..self.selection.m {
            let h = &self.selection.rows[i];
            angular |= h.fixed_rows::<3>(0).iter().any(|x| *x != 0.0);
            linear |= h.fixed_rows::<3>(3).iter().any(|x| *x != 0.0);
        }
        let (r, p) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
        PoseError {
            orientation: if angular { r } else { 0.0 },
            position: if linear { p } else { 0.0 },
        }
    }

    /// `θ̄` of the last up pass.
    pub fn last_desired(&self) -> &[f64] {
        &self.theta.as_slice()[..self.selection.m]
    }

    /// The task's weighted residual `‖θ̄ − H X(p) V‖²_W` for the body's spatial
    /// twist `V` this tick (θ̄ and `p` from the last up pass).
    pub fn residual(&self, v: &Twist) -> f64 {
        let at = self.selection.apply(&twist_at(&self.point, v));
        (0..self.selection.m)
            .map(|i| {
                let d = self.theta[i] - at[i];
                self.weights[i] * d * d
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Translation3};

    #[test]
    fn quadratic_of_a_task_is_its_weighted_error() {
        let sel = Selection::new(&[
            [0.2, 0.0, 1.0, 0.5, -1.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        ])
        .unwrap();
        let tool = Pose::from_parts(Translation3::new(0.1, 0.2, 0.3), Rotation3::identity());
        let mut t = Task::new(sel, tool)
            .unwrap()
            .with_weights(&[2.0, 0.5])
            .unwrap();
        t.set_velocity(&[0.3, -0.7]).unwrap();
        let body = Pose::from_parts(
            Translation3::new(1.0, -1.0, 0.5),
            Rotation3::from_euler_angles(0.1, 0.2, 0.3),
        );
        let mut q = Quadratic::ZERO;
        t.add_quadratic(&body, &mut q);
        let v = Vector6::new(0.4, -0.1, 0.2, 1.0, 0.5, -0.3);
        assert!((q.cost(&v) - t.residual(&v)).abs() < 1e-13);
    }

    #[test]
    fn the_closed_forms_of_the_usual_kinds_are_their_weighted_error() {
        let rows = |k: usize, zeros: usize| {
            let mut r = [[0.0; 6]; 6];
            for (i, row) in r.iter_mut().take(k).enumerate() {
                row[3 + i] = 1.0;
            }
            (r, k + zeros)
        };
        let selections = [
            Selection::of(TaskKind::Pose),
            Selection::of(TaskKind::Position),
            Selection::of(TaskKind::Orientation),
            Selection::new(&rows(3, 0).0[..rows(3, 0).1]).unwrap(),
            // Position rows and three zero rows: not a usual kind; the zero
            // rows still cost their θ̄², which no twist can reduce.
            Selection::new(&rows(3, 3).0[..rows(3, 3).1]).unwrap(),
        ];
        assert_eq!(selections[3].kind, Some(TaskKind::Position));
        assert_eq!(selections[4].kind, None);
        let tool = Pose::from_parts(
            Translation3::new(0.1, 0.2, 0.3),
            Rotation3::from_euler_angles(0.3, 0.0, -0.2),
        );
        let body = Pose::from_parts(
            Translation3::new(1.0, -1.0, 0.5),
            Rotation3::from_euler_angles(0.1, 0.2, 0.3),
        );
        for sel in selections {
            let m = sel.rows();
            let w: [f64; 6] = core::array::from_fn(|i| 0.5 + i as f64);
            let theta: [f64; 6] = core::array::from_fn(|i| 0.3 - 0.2 * i as f64);
            let mut t = Task::new(sel, tool).unwrap().with_weights(&w[..m]).unwrap();
            t.set_velocity(&theta[..m]).unwrap();
            let mut q = Quadratic::ZERO;
            t.add_quadratic(&body, &mut q);
            for v in [
                Vector6::new(0.4, -0.1, 0.2, 1.0, 0.5, -0.3),
                Vector6::new(-2.0, 0.3, 0.0, 0.1, -0.7, 1.5),
            ] {
                let (c, e) = (q.cost(&v), t.residual(&v));
                assert!((c - e).abs() < 1e-13 * (1.0 + e), "{m} rows: {c} != {e}");
            }
        }
    }

    #[test]
    fn bad_tasks_are_refused() {
        assert_eq!(Selection::new(&[]), Err(Error::SelectionRows { rows: 0 }));
        assert_eq!(
            Selection::new(&[[0.0; 6]; 7]),
            Err(Error::SelectionRows { rows: 7 })
        );
        let t = Task::of(TaskKind::Position);
        assert_eq!(
            t.with_weight(-1.0),
            Err(Error::NegativeWeight {
                row: 0,
                value: -1.0
            })
        );
        assert_eq!(
            t.with_weights(&[1.0]),
            Err(Error::WeightRows {
                expected: 3,
                got: 1
            })
        );
        let mut t = t;
        assert_eq!(
            t.set_velocity(&[0.0; 6]),
            Err(Error::TargetRows {
                expected: 3,
                got: 6
            })
        );
        assert_eq!(
            t.set_velocity(&[f64::NAN, 0.0, 0.0]),
            Err(Error::NonFinite {
                what: Input::Target
            })
        );
    }

    #[test]
    fn pose_reference_gives_gain_times_error_plus_feedforward() {
        let mut t = Task::of(TaskKind::Pose);
        let target = Pose::from_parts(Translation3::new(0.0, 0.0, 1.0), Rotation3::identity());
        let ff = Vector6::new(0.0, 0.0, 0.1, 0.2, 0.0, 0.0);
        t.set_reference(Reference::Pose {
            target,
            feedforward: ff,
            gains: Gains::new(2.0, 10.0).unwrap(),
        })
        .unwrap();
        let theta = t.desired(&Pose::identity());
        assert!((theta - Vector6::new(0.0, 0.0, 0.1, 0.2, 0.0, 10.0)).norm() < 1e-15);
    }
}
