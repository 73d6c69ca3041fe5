//! `dpik.Trajectory`: a path a task's PCU follows on its own clock.

use crate::convert::{invalid, matrix, pose, pose_array, vector};
use dpik_core::{Trajectory as CoreTrajectory, Waypoint};
use dpik_py_macros::guarded;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use numpy::PyArray1;
use pyo3::prelude::*;

/// A trajectory of a task's tool frame, held and sampled by the PCU that owns
/// the task at its own tick time (s since `Runtime.track` began): no one
/// streams it targets. Build one with `Trajectory.circle`, `Trajectory.line`
/// or `Trajectory.waypoints`. Positions in m, world (root) frame.
#[pyclass(frozen, module = "dpik", name = "Trajectory")]
pub struct PyTrajectory {
    pub inner: CoreTrajectory,
}

fn vec3(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vector3<f64>> {
    Ok(Vector3::from_column_slice(&vector(obj, what, Some(3))?))
}

/// An orientation given as a 3×3 rotation or a 4×4 pose (its rotation).
fn orientation(obj: &Bound<'_, PyAny>) -> PyResult<UnitQuaternion<f64>> {
    if let Ok(p) = pose(obj, "orientation") {
        return Ok(UnitQuaternion::from_rotation_matrix(&p.rotation));
    }
    let (_, m) = matrix(obj, "orientation", Some(3), 3)?;
    let r = Matrix3::from_row_slice(&m);
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if !off.is_finite() || off > 1e-6 || r.determinant() < 0.0 {
        return Err(invalid(
            "orientation",
            "expected a 3×3 rotation or a 4×4 pose",
        ));
    }
    Ok(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_eps(&r, 1e-15, 100, Rotation3::identity()),
    ))
}

#[guarded]
#[pymethods]
impl PyTrajectory {
    /// A circle of `radius` m at `frequency` Hz about `axis` (default z)
    /// through `center`, starting at `center + radius · start` (default x;
    /// its part along `axis` is removed), at a constant `orientation` (3×3 or
    /// 4×4; identity if omitted).
    #[staticmethod]
    #[pyo3(signature = (center, radius, frequency, axis = None, start = None, orientation = None))]
    fn circle(
        center: &Bound<'_, PyAny>,
        radius: f64,
        frequency: f64,
        axis: Option<&Bound<'_, PyAny>>,
        start: Option<&Bound<'_, PyAny>>,
        orientation: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyTrajectory> {
        let axis = axis.map_or(Ok(Vector3::z()), |a| vec3(a, "axis"))?;
        let start = start.map_or(Ok(Vector3::x()), |a| vec3(a, "start"))?;
        let rot = orientation.map_or(Ok(UnitQuaternion::identity()), self::orientation)?;
        let inner =
            CoreTrajectory::circle(vec3(center, "center")?, axis, start, radius, frequency, rot)
                .map_err(|e| invalid("circle", e))?;
        Ok(PyTrajectory { inner })
    }

    /// A straight line from pose `start` to pose `end` (4×4) in `duration` s,
    /// eased in and out; orientation by slerp.
    #[staticmethod]
    fn line(
        start: &Bound<'_, PyAny>,
        end: &Bound<'_, PyAny>,
        duration: f64,
    ) -> PyResult<PyTrajectory> {
        let inner = CoreTrajectory::line(&pose(start, "start")?, &pose(end, "end")?, duration)
            .map_err(|e| invalid("line", e))?;
        Ok(PyTrajectory { inner })
    }

    /// Timed waypoints: `times` (n,) s, strictly increasing, and `poses`, n
    /// 4×4 transforms (1 ≤ n ≤ 16). Positions by a C¹ cubic spline,
    /// orientations by slerp; held before the first and after the last.
    #[staticmethod]
    fn waypoints(times: &Bound<'_, PyAny>, poses: &Bound<'_, PyAny>) -> PyResult<PyTrajectory> {
        let times = vector(times, "times", None)?;
        let poses: Vec<Bound<'_, PyAny>> = poses
            .try_iter()
            .map_err(|_| invalid("poses", "expected a sequence of 4×4 arrays"))?
            .collect::<PyResult<_>>()?;
        if poses.len() != times.len() {
            return Err(invalid(
                "poses",
                format!(
                    "expected one per time ({}), got {}",
                    times.len(),
                    poses.len()
                ),
            ));
        }
        let mut points = Vec::with_capacity(times.len());
        for (i, (t, p)) in times.iter().zip(&poses).enumerate() {
            points.push(Waypoint::new(*t, &pose(p, &format!("poses[{i}]"))?));
        }
        let inner = CoreTrajectory::waypoints(&points).map_err(|e| invalid("waypoints", e))?;
        Ok(PyTrajectory { inner })
    }

    /// How long it moves (s); `inf` for a circle.
    #[getter]
    fn duration(&self) -> f64 {
        self.inner.duration()
    }

    /// The desired pose (4×4) and feed-forward twist `[ω; v]` (6,) at `t` s.
    fn sample<'py>(
        &self,
        py: Python<'py>,
        t: f64,
    ) -> (Bound<'py, numpy::PyArray2<f64>>, Bound<'py, PyArray1<f64>>) {
        let (p, v) = self.inner.sample(t);
        (pose_array(py, &p), PyArray1::from_slice(py, v.as_slice()))
    }

    fn __repr__(&self) -> String {
        match &self.inner {
            CoreTrajectory::Circle {
                radius, frequency, ..
            } => {
                format!("Trajectory.circle(radius={radius}, frequency={frequency})")
            }
            CoreTrajectory::Waypoints { len, .. } => {
                format!(
                    "Trajectory.waypoints({len} points, {} s)",
                    self.inner.duration()
                )
            }
            _ => format!("Trajectory({} s)", self.inner.duration()),
        }
    }
}
