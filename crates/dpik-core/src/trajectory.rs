//! Trajectories a task's PCU holds and samples at its own tick time
//! (ALGORITHM.md §6): no one streams it targets. A trajectory gives, at time
//! `t` (s since it was set), the desired tool pose `x_d(t)` (world frame) and
//! its feed-forward twist `ẋ_d(t) = [ω_d; v_d]` (rad/s, m/s, world axes, at
//! the tool point), the two inputs of `θ̄ = H (ẋ_d + K e)`.
//!
//! Fixed-size, `Copy`, no heap: a PCU on a microcontroller holds one as is.

use crate::error::{check_numbers, Error, Input, TrajectoryFault};
use crate::kinematics::Pose;
use crate::screw::Twist;
use core::f64::consts::PI;
use nalgebra::{Translation3, Unit, UnitQuaternion, Vector3};

/// Most waypoints a [`Trajectory::Waypoints`] holds.
pub const MAX_WAYPOINTS: usize = 16;

/// A timed pose on a path: time (s from the trajectory's start), position
/// (m, world) and orientation (world), and the path's velocity there (m/s),
/// chosen when the trajectory is built.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Waypoint {
    /// Time from the start of the trajectory (s).
    pub time: f64,
    /// Position of the tool point (m, world).
    pub position: Vector3<f64>,
    /// Orientation of the tool frame (world).
    pub orientation: UnitQuaternion<f64>,
    pub(crate) velocity: Vector3<f64>,
}

impl Waypoint {
    /// The tool frame at `pose` at `time` s.
    pub fn new(time: f64, pose: &Pose) -> Waypoint {
        Waypoint {
            time,
            position: pose.translation.vector,
            orientation: UnitQuaternion::from_rotation_matrix(&pose.rotation),
            velocity: Vector3::zeros(),
        }
    }

    /// The tool frame at `position` and `orientation` at `time` s.
    pub fn at(time: f64, position: Vector3<f64>, orientation: UnitQuaternion<f64>) -> Waypoint {
        Waypoint {
            time,
            position,
            orientation,
            velocity: Vector3::zeros(),
        }
    }

    fn pose(&self) -> Pose {
        Pose::from_parts(
            Translation3::from(self.position),
            self.orientation.to_rotation_matrix(),
        )
    }
}

/// A path of the tool frame in time.
// Fixed size, no heap: a PCU holds any trajectory as is.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Trajectory {
    /// A circle at constant speed and constant orientation:
    /// `p(t) = c + r (cos 2πft · u + sin 2πft · (n × u))`.
    Circle {
        /// Centre (m, world).
        center: Vector3<f64>,
        /// Unit normal `n` of the circle's plane; the motion turns about it.
        axis: Vector3<f64>,
        /// Unit direction `u` from the centre to the start point (⟂ `n`).
        start: Vector3<f64>,
        /// Radius (m).
        radius: f64,
        /// Turns per second (Hz; negative turns the other way).
        frequency: f64,
        /// The tool frame's orientation throughout (world).
        orientation: UnitQuaternion<f64>,
    },
    /// Timed waypoints: positions by a C¹ cubic Hermite spline (the velocity
    /// at an inner waypoint is the mean of its two chords' slopes, zero at
    /// both ends), orientations by slerp eased in and out on each segment.
    /// Before the first waypoint and after the last the pose is held.
    Waypoints {
        /// The waypoints, `len` of them, times increasing.
        points: [Waypoint; MAX_WAYPOINTS],
        /// How many.
        len: usize,
    },
}

/// A quaternion built without normalization (as a PCU receives one) must be
/// of unit norm.
fn unit_quaternion(q: &UnitQuaternion<f64>) -> Result<(), Error> {
    let norm = q.as_ref().norm();
    if (norm - 1.0).abs() < 1e-9 {
        Ok(())
    } else {
        Err(Error::Trajectory {
            what: TrajectoryFault::NotUnitQuaternion,
            value: norm,
        })
    }
}

impl Trajectory {
    /// A circle of `radius` m at `frequency` Hz about `axis` through
    /// `center`, starting at `center + radius · start` (the part of `start`
    /// along `axis` is removed), at a constant `orientation`.
    pub fn circle(
        center: Vector3<f64>,
        axis: Vector3<f64>,
        start: Vector3<f64>,
        radius: f64,
        frequency: f64,
        orientation: UnitQuaternion<f64>,
    ) -> Result<Trajectory, Error> {
        check_numbers(
            Input::Trajectory,
            center
                .iter()
                .chain(axis.iter())
                .chain(start.iter())
                .chain([&radius, &frequency]),
        )?;
        if radius <= 0.0 {
            return Err(Error::Trajectory {
                what: TrajectoryFault::Radius,
                value: radius,
            });
        }
        if frequency == 0.0 {
            return Err(Error::Trajectory {
                what: TrajectoryFault::Frequency,
                value: frequency,
            });
        }
        let n = Unit::try_new(axis, 1e-12).ok_or(Error::Trajectory {
            what: TrajectoryFault::ZeroAxis,
            value: axis.norm(),
        })?;
        let radial = start - n.into_inner() * n.dot(&start);
        let u = Unit::try_new(radial, 1e-12).ok_or(Error::Trajectory {
            what: TrajectoryFault::StartAlongAxis,
            value: radial.norm(),
        })?;
        Ok(Trajectory::Circle {
            center,
            axis: n.into_inner(),
            start: u.into_inner(),
            radius,
            frequency,
            orientation,
        })
    }

    /// A straight line from `from` to `to` in `duration` s (position along
    /// the segment, orientation by slerp, both eased in and out).
    pub fn line(from: &Pose, to: &Pose, duration: f64) -> Result<Trajectory, Error> {
        Trajectory::waypoints(&[Waypoint::new(0.0, from), Waypoint::new(duration, to)])
    }

    /// Through `points` (1 to [`MAX_WAYPOINTS`], times strictly increasing).
    pub fn waypoints(points: &[Waypoint]) -> Result<Trajectory, Error> {
        let len = points.len();
        if len == 0 || len > MAX_WAYPOINTS {
            return Err(Error::Trajectory {
                what: TrajectoryFault::WaypointCount,
                value: len as f64,
            });
        }
        for w in points {
            let q = w.orientation.as_ref().coords;
            check_numbers(
                Input::Trajectory,
                [&w.time]
                    .into_iter()
                    .chain(w.position.iter())
                    .chain(q.iter()),
            )?;
        }
        if let Some(w) = points.windows(2).find(|w| w[1].time <= w[0].time) {
            return Err(Error::Trajectory {
                what: TrajectoryFault::WaypointTimes,
                value: w[1].time,
            });
        }
        let mut out = [points[0]; MAX_WAYPOINTS];
        out[..len].copy_from_slice(points);
        for i in 0..len {
            out[i].velocity = if i == 0 || i + 1 == len {
                Vector3::zeros()
            } else {
                let before =
                    (out[i].position - out[i - 1].position) / (out[i].time - out[i - 1].time);
                let after =
                    (out[i + 1].position - out[i].position) / (out[i + 1].time - out[i].time);
                (before + after) * 0.5
            };
        }
        Ok(Trajectory::Waypoints { points: out, len })
    }

    /// Checks a trajectory built field by field (as a PCU receives one): what
    /// the constructors guarantee, a unit axis and start direction at right
    /// angles, a radius > 0, finite numbers, waypoints as
    /// [`Trajectory::waypoints`] accepts them.
    pub fn check(&self) -> Result<(), Error> {
        match self {
            Trajectory::Circle {
                center,
                axis,
                start,
                radius,
                frequency,
                orientation,
            } => {
                Trajectory::circle(*center, *axis, *start, *radius, *frequency, *orientation)?;
                unit_quaternion(orientation)?;
                let unit = |v: &Vector3<f64>| (v.norm() - 1.0).abs() < 1e-9;
                if !(unit(axis) && unit(start) && axis.dot(start).abs() < 1e-9) {
                    return Err(Error::Trajectory {
                        what: TrajectoryFault::NotOrthonormal,
                        value: axis.dot(start),
                    });
                }
                Ok(())
            }
            Trajectory::Waypoints { .. } => {
                for w in self.points() {
                    unit_quaternion(&w.orientation)?;
                }
                Trajectory::waypoints(self.points()).map(|_| ())
            }
        }
    }

    /// The waypoints of a [`Trajectory::Waypoints`] (empty for a circle).
    pub fn points(&self) -> &[Waypoint] {
        match self {
            Trajectory::Waypoints { points, len } => &points[..*len],
            Trajectory::Circle { .. } => &[],
        }
    }

    /// How long the trajectory moves (s): the last waypoint's time, or
    /// infinity for a circle.
    pub fn duration(&self) -> f64 {
        match self {
            Trajectory::Circle { .. } => f64::INFINITY,
            Trajectory::Waypoints { points, len } => points[len - 1].time,
        }
    }

    /// The desired tool pose and feed-forward twist `[ω_d; v_d]` at `t` s.
    pub fn sample(&self, t: f64) -> (Pose, Twist) {
        match self {
            Trajectory::Circle {
                center,
                axis,
                start,
                radius,
                frequency,
                orientation,
            } => {
                let w = axis.cross(start);
                let rate = 2.0 * PI * frequency;
                let (s, c) = libm::sincos(rate * t);
                let p = center + (start * c + w * s) * *radius;
                let v = (w * c - start * s) * (*radius * rate);
                let pose =
                    Pose::from_parts(Translation3::from(p), orientation.to_rotation_matrix());
                (pose, Twist::new(0.0, 0.0, 0.0, v.x, v.y, v.z))
            }
            Trajectory::Waypoints { points, len } => {
                let pts = &points[..*len];
                let last = &pts[len - 1];
                if t <= pts[0].time {
                    return (pts[0].pose(), Twist::zeros());
                }
                if t >= last.time {
                    return (last.pose(), Twist::zeros());
                }
                let i = pts
                    .windows(2)
                    .position(|w| t < w[1].time)
                    .unwrap_or(len - 2);
                segment(&pts[i], &pts[i + 1], t)
            }
        }
    }
}

/// Pose and twist at `t` on the segment from `a` to `b` (`a.time ≤ t < b.time`).
fn segment(a: &Waypoint, b: &Waypoint, t: f64) -> (Pose, Twist) {
    let h = b.time - a.time;
    let s = (t - a.time) / h;
    let (s2, s3) = (s * s, s * s * s);
    // Cubic Hermite basis and its derivative in s.
    let p = a.position * (2.0 * s3 - 3.0 * s2 + 1.0)
        + a.velocity * (h * (s3 - 2.0 * s2 + s))
        + b.position * (-2.0 * s3 + 3.0 * s2)
        + b.velocity * (h * (s3 - s2));
    let v = (a.position * (6.0 * s2 - 6.0 * s)
        + a.velocity * (h * (3.0 * s2 - 4.0 * s + 1.0))
        + b.position * (-6.0 * s2 + 6.0 * s)
        + b.velocity * (h * (3.0 * s2 - 2.0 * s)))
        / h;
    // Orientation: R(t) = exp(e(s) φ) R_a, φ the rotation vector of R_b R_aᵀ.
    let phi = crate::kinematics::rotation_vector(&(b.orientation * a.orientation.inverse()));
    let ease = 3.0 * s2 - 2.0 * s3;
    let rate = (6.0 * s - 6.0 * s2) / h;
    let r = UnitQuaternion::from_scaled_axis(phi * ease) * a.orientation;
    let w = phi * rate;
    let pose = Pose::from_parts(Translation3::from(p), r.to_rotation_matrix());
    (pose, Twist::new(w.x, w.y, w.z, v.x, v.y, v.z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::pose_error;
    use nalgebra::Rotation3;

    fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
        Pose::from_parts(
            Translation3::new(x, y, z),
            Rotation3::from_euler_angles(0.0, 0.0, yaw),
        )
    }

    /// The feed-forward twist is the time derivative of the sampled pose.
    fn check_derivative(tr: &Trajectory, t: f64) {
        let h = 1e-6;
        let (a, _) = tr.sample(t - h);
        let (b, _) = tr.sample(t + h);
        let (_, twist) = tr.sample(t);
        let fd = pose_error(&a, &b) / (2.0 * h);
        assert!((fd - twist).norm() < 1e-6, "t = {t}: {fd} vs {twist}");
    }

    #[test]
    fn a_circle_is_at_its_radius_and_its_twist_is_its_derivative() {
        let tr = Trajectory::circle(
            Vector3::new(0.3, 0.0, 0.5),
            Vector3::new(0.0, 0.0, 2.0),
            Vector3::new(1.0, 0.0, 0.3),
            0.1,
            0.5,
            UnitQuaternion::identity(),
        )
        .unwrap();
        let (p0, _) = tr.sample(0.0);
        assert!((p0.translation.vector - Vector3::new(0.4, 0.0, 0.5)).norm() < 1e-15);
        for k in 0..20 {
            let t = 0.137 * k as f64;
            let (p, v) = tr.sample(t);
            let d = p.translation.vector - Vector3::new(0.3, 0.0, 0.5);
            assert!((d.norm() - 0.1).abs() < 1e-14 && d.z.abs() < 1e-15);
            assert!((v.fixed_rows::<3>(3).norm() - 2.0 * PI * 0.1 * 0.5).abs() < 1e-14);
            check_derivative(&tr, t + 0.01);
        }
        let (p2, _) = tr.sample(2.0); // one turn at 0.5 Hz
        assert!((p2.translation.vector - p0.translation.vector).norm() < 1e-14);
    }

    #[test]
    fn waypoints_pass_through_their_poses_smoothly() {
        let pts = [
            Waypoint::new(0.0, &pose(0.0, 0.0, 0.0, 0.0)),
            Waypoint::new(1.0, &pose(0.2, 0.1, 0.0, 0.5)),
            Waypoint::new(1.5, &pose(0.3, -0.1, 0.2, -0.4)),
            Waypoint::new(3.0, &pose(0.0, 0.0, 0.4, 1.0)),
        ];
        let tr = Trajectory::waypoints(&pts).unwrap();
        for w in &pts {
            let (p, _) = tr.sample(w.time);
            assert!(pose_error(&p, &w.pose()).norm() < 1e-12, "at {}", w.time);
        }
        for k in 1..60 {
            check_derivative(&tr, 0.05 * k as f64 + 0.001);
        }
        // Velocity is continuous through an inner waypoint.
        let (_, before) = tr.sample(1.0 - 1e-9);
        let (_, after) = tr.sample(1.0 + 1e-9);
        assert!((before.fixed_rows::<3>(3) - after.fixed_rows::<3>(3)).norm() < 1e-6);
        // Held before and after.
        assert_eq!(tr.sample(-1.0).1, Twist::zeros());
        assert!(pose_error(&tr.sample(10.0).0, &pts[3].pose()).norm() < 1e-12);
        assert_eq!(tr.duration(), 3.0);
    }

    #[test]
    fn a_line_is_straight() {
        let a = pose(0.0, 0.0, 0.0, 0.0);
        let b = pose(0.3, 0.4, 0.0, 1.2);
        let tr = Trajectory::line(&a, &b, 2.0).unwrap();
        for k in 0..=20 {
            let (p, _) = tr.sample(0.1 * k as f64);
            let x = p.translation.vector;
            assert!((x.x * 0.4 - x.y * 0.3).abs() < 1e-15 && x.z == 0.0);
        }
        check_derivative(&tr, 0.7);
    }

    #[test]
    fn bad_trajectories_are_refused() {
        let w = Waypoint::new(1.0, &Pose::identity());
        assert!(matches!(
            Trajectory::waypoints(&[w, w]),
            Err(Error::Trajectory { .. })
        ));
        assert!(Trajectory::waypoints(&[]).is_err());
        assert!(Trajectory::waypoints(&[w; 17]).is_err());
        let z = Vector3::zeros();
        let x = Vector3::x();
        let id = UnitQuaternion::identity();
        assert!(Trajectory::circle(z, x, x, 0.1, 1.0, id).is_err()); // start along axis
        assert!(Trajectory::circle(z, z, x, 0.1, 1.0, id).is_err());
        assert!(Trajectory::circle(z, Vector3::z(), x, -0.1, 1.0, id).is_err());
        assert!(Trajectory::circle(z, Vector3::z(), x, 0.1, f64::NAN, id).is_err());
        assert!(matches!(
            Trajectory::circle(z, Vector3::z(), x, 0.1, 0.0, id),
            Err(Error::Trajectory {
                what: TrajectoryFault::Frequency,
                ..
            })
        ));
        assert!(Trajectory::circle(z, Vector3::z(), x, 0.1, -1.0, id).is_ok());
    }
}
