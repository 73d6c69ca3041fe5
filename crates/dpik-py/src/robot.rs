//! `dpik.Robot`: a kinematic tree loaded from a URDF.

use crate::cache::Solvers;
use crate::convert::{pose, pose_array, to_py, vector};
use dpik::{PcuKind, Structure};
use dpik_core::Pose;
use dpik_py_macros::guarded;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// A robot: its movable joints (revolute, continuous, prismatic) in
/// depth-first order — the order of `q` and `q̇` — and every URDF link.
/// Fixed joints are folded into the links' frames. Positions are in rad or m,
/// poses are 4×4 transforms in the root link's frame (m).
#[pyclass(frozen, module = "dpik", name = "Robot")]
pub struct PyRobot {
    pub structure: Arc<Structure>,
    /// Sequential executors built for the task sets `solve_velocity` met.
    pub solvers: Mutex<Solvers>,
}

impl PyRobot {
    pub(crate) fn of(structure: Structure) -> PyRobot {
        PyRobot {
            structure: Arc::new(structure),
            solvers: Mutex::new(Solvers::default()),
        }
    }

    /// `q` checked for length (finite values are checked by the structure).
    pub fn positions(&self, q: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        vector(q, "q", Some(self.structure.dof()))
    }

    fn limits<'py>(
        &self,
        py: Python<'py>,
        f: impl Fn(&dpik_core::Limits) -> f64,
    ) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> = self
            .structure
            .joints()
            .iter()
            .map(|j| f(&j.limits))
            .collect();
        PyArray1::from_vec(py, v)
    }
}

#[guarded]
#[pymethods]
impl PyRobot {
    /// Loads a URDF file (`str` or `os.PathLike`).
    #[staticmethod]
    fn from_urdf(py: Python<'_>, path: PathBuf) -> PyResult<PyRobot> {
        let s = py
            .detach(|| Structure::from_urdf_file(&path))
            .map_err(to_py)?;
        Ok(PyRobot::of(s))
    }

    /// The robot that a folder of module files (`*.module.urdf`, as
    /// `dpik modules split` writes them) and its `plugs.toml` form.
    #[staticmethod]
    fn from_modules(py: Python<'_>, path: PathBuf) -> PyResult<PyRobot> {
        let s = py
            .detach(|| dpik::modules::load_dir(&path))
            .map_err(to_py)?;
        Ok(PyRobot::of(s))
    }

    /// Loads a URDF document from a string.
    #[staticmethod]
    fn from_urdf_string(py: Python<'_>, xml: &str) -> PyResult<PyRobot> {
        let xml = xml.to_string();
        let s = py
            .detach(|| Structure::from_urdf_str(&xml))
            .map_err(to_py)?;
        Ok(PyRobot::of(s))
    }

    /// The built-in robot: a modular Y-shaped structure (a 3-joint trunk, a Y
    /// node, two 6-joint arms; links "left_hand" and "right_hand").
    #[staticmethod]
    fn default() -> PyRobot {
        PyRobot::of(Structure::default_robot())
    }

    /// The robot's name (the URDF `<robot name>`).
    #[getter]
    fn name(&self) -> &str {
        self.structure.name()
    }

    /// Degrees of freedom: the length of `q`.
    #[getter]
    fn dof(&self) -> usize {
        self.structure.dof()
    }

    /// The movable joints' names, in the order of `q` and `q̇`.
    #[getter]
    fn joint_names(&self) -> Vec<&str> {
        self.structure.joint_names()
    }

    /// Every link's name, in URDF order.
    #[getter]
    fn link_names(&self) -> Vec<&str> {
        self.structure.link_names()
    }

    /// The root link (the world frame).
    #[getter]
    fn root_link(&self) -> &str {
        self.structure.root_link()
    }

    /// Lower position limits (rad or m), `-inf` where none.
    #[getter]
    fn lower_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.limits(py, |l| l.lower)
    }

    /// Upper position limits (rad or m), `inf` where none.
    #[getter]
    fn upper_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.limits(py, |l| l.upper)
    }

    /// Velocity limits (rad/s or m/s), `inf` where none.
    #[getter]
    fn velocity_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.limits(py, |l| l.velocity)
    }

    /// Acceleration limits (rad/s² or m/s²), `inf` where none (a URDF has
    /// none; [`PyRobot::with_limits`] sets them).
    #[getter]
    fn acceleration_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.limits(py, |l| l.acceleration)
    }

    /// A copy of the robot with joint `joint`'s limits changed where given
    /// (`lower`/`upper` rad or m, `velocity` rad/s or m/s, `acceleration`
    /// rad/s² or m/s²; `inf` for none): the bounds every moving tick keeps
    /// exactly (ALGORITHM.md §12). Limits no joint can have raise
    /// `InvalidInputError` naming the joint and values.
    #[pyo3(signature = (joint, *, lower=None, upper=None, velocity=None, acceleration=None))]
    fn with_limits(
        &self,
        joint: &str,
        lower: Option<f64>,
        upper: Option<f64>,
        velocity: Option<f64>,
        acceleration: Option<f64>,
    ) -> PyResult<PyRobot> {
        let mut s = (*self.structure).clone();
        let i = s.joint_index(joint).map_err(to_py)?;
        let now = s.joints()[i].limits;
        let limits = dpik_core::Limits {
            lower: lower.unwrap_or(now.lower),
            upper: upper.unwrap_or(now.upper),
            velocity: velocity.unwrap_or(now.velocity),
            acceleration: acceleration.unwrap_or(now.acceleration),
        };
        s.set_limits(joint, limits).map_err(to_py)?;
        Ok(PyRobot::of(s))
    }

    /// Joints the URDF declares as mimic joints; dpik drives them as
    /// independent joints.
    #[getter]
    fn mimic_joints(&self) -> Vec<&str> {
        self.structure.mimic_joints()
    }

    /// Mimic relations that name no other movable joint (mimic joint, the
    /// name it gives): a URDF mistake, reported (dpik does not enforce
    /// mimics).
    #[getter]
    fn broken_mimics(&self) -> Vec<(&str, &str)> {
        self.structure.broken_mimics()
    }

    /// A configuration inside the limits: 0 where allowed, else mid-range.
    fn neutral<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.structure.neutral())
    }

    /// The pose of `link` at `q`: a 4×4 transform in the root frame (m).
    fn forward_kinematics<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        link: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.positions(q)?;
        let p = self.structure.link_pose(&q, link).map_err(to_py)?;
        Ok(pose_array(py, &p))
    }

    /// The geometric Jacobian at `q`, `(6, dof)`: rows `[ω; v]` (angular
    /// first), world axes, of the point at the origin of `link ∘ tool`
    /// (`tool`: 4×4 in the link frame, identity if omitted).
    #[pyo3(signature = (q, link, tool = None))]
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        link: &str,
        tool: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.positions(q)?;
        let tool = match tool {
            Some(t) => pose(t, "tool")?,
            None => Pose::identity(),
        };
        let j = self.structure.jacobian(&q, link, &tool).map_err(to_py)?;
        let a = PyArray2::<f64>::zeros(py, [6, j.ncols()], false);
        {
            let mut w = a.readwrite();
            let mut v = w.as_array_mut();
            for ((r, c), x) in v.indexed_iter_mut() {
                *x = j[(r, c)];
            }
        }
        Ok(a)
    }

    /// The PCU network, parents before children: one dict per PCU with
    /// `index`, `name`, `kind` ("root", "joint" or "ynode"), `joint` (the
    /// joint's name, or None), `parent` (index, or None) and `children`.
    fn pcus<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let net = self.structure.network();
        let names = self.structure.joint_names();
        net.nodes
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let d = PyDict::new(py);
                d.set_item("index", i)?;
                d.set_item("name", &n.name)?;
                let (kind, joint) = match n.kind {
                    PcuKind::Root => ("root", None),
                    PcuKind::Joint { joint } => ("joint", Some(names[joint])),
                    _ => ("ynode", None),
                };
                d.set_item("kind", kind)?;
                d.set_item("joint", joint)?;
                d.set_item("parent", n.parent)?;
                d.set_item("children", n.children.clone())?;
                Ok(d)
            })
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "Robot(name={:?}, dof={}, links={}, pcus={})",
            self.structure.name(),
            self.structure.dof(),
            self.structure.links().len(),
            self.structure.network().nodes.len()
        )
    }
}
