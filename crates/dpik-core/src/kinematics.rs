//! Kinematics primitives of one joint: its frame, its screw, the pose of the
//! link it carries (ALGORITHM.md §1), and the pose error of closed-loop IK (§6).

use crate::error::{Error, Input};
use crate::screw::Screw;
use nalgebra::{
    IsometryMatrix3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};

/// A rigid pose (rotation matrix + translation, metres). A link pose maps the
/// link frame into the world (root link) frame.
pub type Pose = IsometryMatrix3<f64>;

/// The kinds of 1-DoF joints a PCU can drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum JointKind {
    /// Rotation about the axis within position limits (rad).
    Revolute,
    /// Rotation about the axis without position limits (rad).
    Continuous,
    /// Translation along the axis (m).
    Prismatic,
}

impl JointKind {
    /// True for revolute and continuous joints.
    pub fn is_rotary(self) -> bool {
        !matches!(self, JointKind::Prismatic)
    }
}

/// A joint's limits, in its own units (rad or m, rad/s or m/s). ±∞ where none.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Limits {
    /// Lowest position.
    pub lower: f64,
    /// Highest position.
    pub upper: f64,
    /// Highest speed, `|q̇| ≤ velocity`.
    pub velocity: f64,
    /// Highest acceleration, `|q̈| ≤ acceleration` (rad/s² or m/s²; a URDF
    /// gives none): over a tick of `dt`, `|q̇ − q̇_last| ≤ acceleration · dt`.
    #[cfg_attr(feature = "serde", serde(default = "infinite"))]
    pub acceleration: f64,
}

/// No limit, for a field a file leaves out.
#[cfg(feature = "serde")]
fn infinite() -> f64 {
    f64::INFINITY
}

impl Limits {
    /// No limits at all.
    pub const NONE: Limits = Limits {
        lower: f64::NEG_INFINITY,
        upper: f64::INFINITY,
        velocity: f64::INFINITY,
        acceleration: f64::INFINITY,
    };

    /// The position range, if the joint has one: `lower < upper`. (A URDF
    /// that leaves both at their default 0 gives none.)
    pub fn range(&self) -> Option<(f64, f64)> {
        (self.lower < self.upper).then_some((self.lower, self.upper))
    }

    /// The bounds `(lo, hi)` of the `q̇` a joint at `q`, last moving at
    /// `qdot`, may command over a tick of `dt > 0` s (ALGORITHM.md §12):
    /// `|q̇| ≤ velocity`, `lower ≤ q + q̇ dt ≤ upper` and `|q̇ − qdot| ≤
    /// acceleration · dt`. A joint already outside its range may only move
    /// back toward it: into it within the tick where its speed limit
    /// allows, else at exactly its speed limit (`lo = hi`). Where the
    /// acceleration limit cannot be kept with the others (a joint braking
    /// at its position limit faster than it may), the others hold: the
    /// bound nearest `qdot` that keeps them (`lo = hi`).
    pub fn bounds(&self, q: f64, qdot: f64, dt: f64) -> (f64, f64) {
        let (lo, hi) = self.velocity_bounds(q, dt);
        let reach = self.acceleration * dt;
        if !reach.is_finite() {
            return (lo, hi);
        }
        let (a, b) = (qdot - reach, qdot + reach);
        if b < lo {
            (lo, lo)
        } else if a > hi {
            (hi, hi)
        } else {
            (lo.max(a), hi.min(b))
        }
    }

    /// [`Limits::bounds`] without the acceleration limit: the position
    /// range over the period and the speed limit alone.
    pub fn velocity_bounds(&self, q: f64, dt: f64) -> (f64, f64) {
        let (mut lo, mut hi) = (-self.velocity, self.velocity);
        if let Some((lower, upper)) = self.range() {
            lo = lo.max((lower - q) / dt);
            hi = hi.min((upper - q) / dt);
            if lo > hi {
                // Outside by more than a tick at full speed: back at full speed.
                return if q < lower {
                    (self.velocity, self.velocity)
                } else {
                    (-self.velocity, -self.velocity)
                };
            }
        }
        (lo, hi)
    }
}

/// How the axis sits in the joint frame: along a coordinate axis (the common
/// case, composed with four products) or anywhere.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
enum AxisShape {
    /// Coordinate axis `index`, pointing `sign` (±1).
    Coordinate {
        index: usize,
        sign: f64,
    },
    General,
}

/// The geometry of one joint, local to it: kind, unit axis in the joint frame,
/// and the joint frame in its parent link's frame (URDF `<origin>`, with any
/// fixed joints before it folded in).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct JointModel {
    kind: JointKind,
    axis: Vector3<f64>,
    origin: Pose,
    shape: AxisShape,
    /// The origin's rotation is exactly the identity (a URDF `rpy="0 0 0"`,
    /// most joints of many robots): the joint frame is the parent's rotation
    /// with a shifted origin, without a rotation product.
    unrotated: bool,
}

impl JointModel {
    /// A joint of `kind` moving along or about `axis` (joint frame, normalized
    /// here), whose frame sits at `origin` in the parent link frame.
    pub fn new(kind: JointKind, axis: Vector3<f64>, origin: Pose) -> Result<JointModel, Error> {
        crate::error::check_numbers(Input::Axis, axis.iter())?;
        let m = origin.rotation.matrix();
        crate::error::check_numbers(
            Input::Origin,
            m.iter().chain(origin.translation.vector.iter()),
        )?;
        let n = axis.norm();
        if n == 0.0 || !n.is_finite() {
            return Err(Error::ZeroAxis);
        }
        let axis = axis / n;
        let shape = (0..3)
            .find(|&i| axis[i].abs() == 1.0)
            .map_or(AxisShape::General, |index| AxisShape::Coordinate {
                index,
                sign: axis[index],
            });
        Ok(JointModel {
            kind,
            axis,
            origin,
            shape,
            unrotated: *m == Matrix3::identity(),
        })
    }

    /// The joint's kind.
    pub fn kind(&self) -> JointKind {
        self.kind
    }

    /// The unit axis, in the joint frame.
    pub fn axis(&self) -> &Vector3<f64> {
        &self.axis
    }

    /// The joint frame in the parent link frame.
    pub fn origin(&self) -> &Pose {
        &self.origin
    }

    /// The joint frame in the world, from the parent link's world pose.
    #[inline]
    pub fn joint_frame(&self, parent: &Pose) -> Pose {
        if self.unrotated {
            let t = parent.translation.vector + parent.rotation * self.origin.translation.vector;
            return Pose::from_parts(Translation3::from(t), parent.rotation);
        }
        parent * self.origin
    }

    /// The joint's spatial screw from its world frame (ALGORITHM.md §1):
    /// revolute `[k; p × k]`, prismatic `[0; k]`, with `k` the world axis and
    /// `p` the joint frame's origin. It does not depend on the joint's own `q`.
    #[inline]
    pub fn screw(&self, frame: &Pose) -> Screw {
        let k = self.world_axis(frame);
        if self.kind.is_rotary() {
            Screw::revolute(&k, &frame.translation.vector)
        } else {
            Screw::prismatic(&k)
        }
    }

    #[inline]
    fn world_axis(&self, frame: &Pose) -> Vector3<f64> {
        let r = frame.rotation.matrix();
        match self.shape {
            AxisShape::Coordinate { index, sign } => r.column(index) * sign,
            AxisShape::General => r * self.axis,
        }
    }

    /// The pose of the link the joint carries: `frame ∘ motion(q)`, with `q` in
    /// rad (rotary) or m (prismatic).
    #[inline]
    pub fn link_pose(&self, frame: &Pose, q: f64) -> Pose {
        let r = frame.rotation.matrix();
        if !self.kind.is_rotary() {
            let t = frame.translation.vector + self.world_axis(frame) * q;
            return Pose::from_parts(Translation3::from(t), frame.rotation);
        }
        let rot = match self.shape {
            AxisShape::Coordinate { index, sign } => {
                let (s, c) = libm::sincos(sign * q);
                let (a, b) = ((index + 1) % 3, (index + 2) % 3);
                let (ca, cb) = (r.column(a).into_owned(), r.column(b).into_owned());
                let mut out = *r;
                out.set_column(a, &(ca * c + cb * s));
                out.set_column(b, &(cb * c - ca * s));
                out
            }
            AxisShape::General => {
                // R Rot(a, q) = c R + s R[a]× + (1 − c) (R a) aᵀ, every term linear
                // in R so that rounding in R does not compound along a chain.
                let (s, c) = libm::sincos(q);
                let a = &self.axis;
                let (c0, c1, c2) = (r.column(0), r.column(1), r.column(2));
                let k = r * a;
                let cross = [
                    c1 * a.z - c2 * a.y,
                    c2 * a.x - c0 * a.z,
                    c0 * a.y - c1 * a.x,
                ];
                let mut out = Matrix3::zeros();
                for (i, rx) in cross.iter().enumerate() {
                    let v = r.column(i) * c + rx * s + k * ((1.0 - c) * a[i]);
                    out.set_column(i, &v);
                }
                out
            }
        };
        Pose::from_parts(frame.translation, Rotation3::from_matrix_unchecked(rot))
    }
}

/// The rotation vector (axis × angle, rad, angle in [0, π]) of `q`, through
/// `θ = 2 atan2(|v|, w)`: exact near the identity.
pub fn rotation_vector(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (mut w, mut v) = (q.w, q.imag());
    if w < 0.0 {
        w = -w;
        v = -v;
    }
    let n = v.norm();
    if n > 0.0 {
        v * (2.0 * libm::atan2(n, w) / n)
    } else {
        Vector3::zeros()
    }
}

/// The pose error of closed-loop IK (ALGORITHM.md §6), angular-first, world
/// axes: `[rotation vector of R_d Rᵀ (rad); p_d − p (m)]`.
///
/// The rotation vector is taken through the unit quaternion, `θ = 2 atan2(|v|, w)`:
/// exact near the identity, where `acos` of a trace rounded past 1 gives NaN
/// and loses half the digits.
pub fn pose_error(current: &Pose, desired: &Pose) -> Vector6<f64> {
    let rot = desired.rotation * current.rotation.inverse();
    let omega = rotation_vector(&UnitQuaternion::from_rotation_matrix(&rot));
    let p = desired.translation.vector - current.translation.vector;
    Vector6::new(omega.x, omega.y, omega.z, p.x, p.y, p.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, UnitQuaternion};

    fn reference_link_pose(m: &JointModel, parent: &Pose, q: f64) -> Isometry3<f64> {
        let parent = Isometry3::from_parts(
            parent.translation,
            UnitQuaternion::from_rotation_matrix(&parent.rotation),
        );
        let origin = Isometry3::from_parts(
            m.origin.translation,
            UnitQuaternion::from_rotation_matrix(&m.origin.rotation),
        );
        let axis = nalgebra::Unit::new_normalize(m.axis);
        let motion = if m.kind.is_rotary() {
            Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&axis, q),
            )
        } else {
            Isometry3::translation(axis.x * q, axis.y * q, axis.z * q)
        };
        parent * origin * motion
    }

    #[test]
    fn link_pose_matches_quaternion_composition_for_every_axis_shape() {
        let parent = Pose::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            Rotation3::from_euler_angles(0.3, -0.7, 1.1),
        );
        let origin = Pose::from_parts(
            Translation3::new(0.0, 0.5, -0.1),
            Rotation3::from_euler_angles(-0.2, 0.4, 0.9),
        );
        let axes = [
            Vector3::x(),
            -Vector3::y(),
            Vector3::z(),
            Vector3::new(0.3, -0.4, 1.2),
        ];
        for kind in [JointKind::Revolute, JointKind::Prismatic] {
            for axis in axes {
                let m = JointModel::new(kind, axis, origin).unwrap();
                let frame = m.joint_frame(&parent);
                let got = m.link_pose(&frame, 0.77);
                let want = reference_link_pose(&m, &parent, 0.77);
                let dr =
                    (got.rotation.matrix() - want.rotation.to_rotation_matrix().matrix()).norm();
                let dt = (got.translation.vector - want.translation.vector).norm();
                assert!(dr < 1e-14 && dt < 1e-14, "{kind:?} {axis:?}: {dr} {dt}");
            }
        }
    }

    #[test]
    fn zero_and_non_finite_axes_are_refused() {
        assert_eq!(
            JointModel::new(JointKind::Revolute, Vector3::zeros(), Pose::identity()),
            Err(Error::ZeroAxis)
        );
        assert_eq!(
            JointModel::new(
                JointKind::Revolute,
                Vector3::new(f64::NAN, 0.0, 1.0),
                Pose::identity()
            ),
            Err(Error::NonFinite { what: Input::Axis })
        );
    }

    #[test]
    fn pose_error_is_the_rotation_vector_and_position_difference() {
        let current = Pose::from_parts(Translation3::new(1.0, 2.0, 3.0), Rotation3::identity());
        let desired = Pose::from_parts(
            Translation3::new(1.5, 2.0, 2.0),
            Rotation3::from_axis_angle(&Vector3::z_axis(), 0.25),
        );
        let e = pose_error(&current, &desired);
        assert!((e - Vector6::new(0.0, 0.0, 0.25, 0.5, 0.0, -1.0)).norm() < 1e-15);
    }

    #[test]
    fn pose_error_is_finite_and_exact_near_the_identity_and_at_pi() {
        // Rotations a rounding away from the identity: the trace rounds past 3.
        for angle in [0.0, 1e-300, 1e-12, 1e-9, 3.0, core::f64::consts::PI] {
            let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8));
            let r = Rotation3::from_axis_angle(&axis, angle);
            let current = Pose::from_parts(Translation3::identity(), Rotation3::identity());
            let desired = Pose::from_parts(Translation3::identity(), r);
            let e = pose_error(&current, &desired);
            let want = axis.into_inner() * angle;
            assert!(e.iter().all(|x| x.is_finite()), "{angle}: {e:?}");
            assert!(
                (e.fixed_rows::<3>(0) - want).norm() <= 1e-15 * angle.max(1.0),
                "{angle}: {e:?}"
            );
        }
        // A rotation that is the identity but for rounding.
        let r = Rotation3::from_euler_angles(0.1, 0.2, 0.3);
        let current = Pose::from_parts(Translation3::identity(), r);
        let almost = Rotation3::from_matrix_unchecked(r.matrix() * (1.0 + 1e-16));
        let e = pose_error(
            &current,
            &Pose::from_parts(Translation3::identity(), almost),
        );
        assert!(e.iter().all(|x| x.is_finite()) && e.norm() < 1e-14, "{e:?}");
    }
}
