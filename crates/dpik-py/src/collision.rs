//! `dpik.Scene` and `dpik.Geometry`: obstacles, a robot's collision
//! geometry and the distances between them.

use crate::convert::{pose, to_py, vector};
use crate::robot::PyRobot;
use dpik::model::collision::{Geometry, Part, Scene, Solid};
use dpik::ModelError;
use dpik_core::Pose;
use dpik_py_macros::guarded;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Fixed obstacles in the world frame (the robot's root link), each named:
/// boxes, spheres, cylinders and capsules (along their z), half-spaces
/// (floors, walls) and meshes (their convex hulls). Poses are 4×4
/// transforms (m); identity if omitted.
#[pyclass(frozen, module = "dpik", name = "Scene")]
pub struct PyScene {
    pub scene: Mutex<Scene>,
}

fn place(at: Option<&Bound<'_, PyAny>>) -> PyResult<Pose> {
    at.map_or(Ok(Pose::identity()), |p| pose(p, "pose"))
}

impl PyScene {
    fn obstacle_names(&self) -> Vec<String> {
        let scene = self.scene.lock().unwrap_or_else(|p| p.into_inner());
        scene.obstacles().iter().map(|o| o.name.clone()).collect()
    }

    fn add(&self, name: &str, solid: Solid, at: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let at = place(at)?;
        let mut scene = self.scene.lock().unwrap_or_else(|p| p.into_inner());
        scene.add(name, solid, at).map_err(to_py)
    }
}

fn three(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<[f64; 3]> {
    let v = vector(obj, what, Some(3))?;
    Ok([v[0], v[1], v[2]])
}

#[guarded]
#[pymethods]
impl PyScene {
    /// An empty scene.
    #[new]
    fn new() -> PyScene {
        PyScene {
            scene: Mutex::new(Scene::new()),
        }
    }

    /// Reads a scene file (TOML: `[[obstacle]]` tables, see the README).
    #[staticmethod]
    fn from_toml(py: Python<'_>, path: PathBuf) -> PyResult<PyScene> {
        let scene = py.detach(|| Scene::from_toml_file(&path)).map_err(to_py)?;
        Ok(PyScene {
            scene: Mutex::new(scene),
        })
    }

    /// A box of edge lengths `size` (3,) centred at `pose`.
    #[pyo3(signature = (name, size, pose = None))]
    fn add_box(
        &self,
        name: &str,
        size: &Bound<'_, PyAny>,
        pose: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let size = three(size, "size")?;
        self.add(name, Solid::Box { size }, pose)
    }

    /// A sphere of `radius` centred at `pose`.
    #[pyo3(signature = (name, radius, pose = None))]
    fn add_sphere(&self, name: &str, radius: f64, pose: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        self.add(name, Solid::Sphere { radius }, pose)
    }

    /// A cylinder along `pose`'s z, centred at it.
    #[pyo3(signature = (name, radius, length, pose = None))]
    fn add_cylinder(
        &self,
        name: &str,
        radius: f64,
        length: f64,
        pose: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        self.add(name, Solid::Cylinder { radius, length }, pose)
    }

    /// A capsule along `pose`'s z (`length`: its cylinder's), centred at it.
    #[pyo3(signature = (name, radius, length, pose = None))]
    fn add_capsule(
        &self,
        name: &str,
        radius: f64,
        length: f64,
        pose: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        self.add(name, Solid::Capsule { radius, length }, pose)
    }

    /// The half-space below the plane through `pose`'s origin with outward
    /// `normal` (in `pose`'s frame).
    #[pyo3(signature = (name, normal, pose = None))]
    fn add_plane(
        &self,
        name: &str,
        normal: &Bound<'_, PyAny>,
        pose: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let normal = three(normal, "normal")?;
        self.add(name, Solid::HalfSpace { normal }, pose)
    }

    /// The convex hull of a mesh file (STL or OBJ), scaled per axis.
    #[pyo3(signature = (name, file, scale = None, pose = None))]
    fn add_mesh(
        &self,
        py: Python<'_>,
        name: &str,
        file: PathBuf,
        scale: Option<&Bound<'_, PyAny>>,
        pose: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let scale = scale.map_or(Ok([1.0; 3]), |s| three(s, "scale"))?;
        let solid = py.detach(|| Solid::mesh(&file, scale)).map_err(|message| {
            to_py(ModelError::Scene {
                file: "<python>".into(),
                obstacle: name.to_string(),
                message,
            })
        })?;
        self.add(name, solid, pose)
    }

    /// The obstacles' names, in the order they were added.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.obstacle_names()
    }

    fn __len__(&self) -> usize {
        self.obstacle_names().len()
    }

    fn __repr__(&self) -> String {
        format!("Scene({:?})", self.obstacle_names())
    }
}

/// A robot's collision geometry: its links' URDF `<collision>` solids
/// (meshes as convex hulls, found as ROS tools find them), the
/// self-collision pairs (every two links neither on one body nor joined by
/// one joint, minus an SRDF's `<disable_collisions>`, or exactly `pairs`)
/// and a scene's obstacles.
#[pyclass(frozen, module = "dpik", name = "Geometry")]
pub struct PyGeometry {
    geometry: Geometry,
    structure: Arc<dpik::Structure>,
}

impl PyGeometry {
    fn solid_links(&self) -> Vec<(String, usize)> {
        let g = &self.geometry;
        (0..self.structure.links().len())
            .filter(|&l| !g.colliders(l).is_empty())
            .map(|l| (g.name(Part::Link(l)).into(), g.colliders(l).len()))
            .collect()
    }
}

#[guarded]
#[pymethods]
impl PyGeometry {
    #[new]
    #[pyo3(signature = (robot, *, srdf = None, pairs = None, scene = None))]
    fn new(
        py: Python<'_>,
        robot: &PyRobot,
        srdf: Option<PathBuf>,
        pairs: Option<Vec<(String, String)>>,
        scene: Option<&PyScene>,
    ) -> PyResult<PyGeometry> {
        let structure = robot.structure.clone();
        let scene = scene.map(|s| s.scene.lock().unwrap_or_else(|p| p.into_inner()).clone());
        let geometry = py
            .detach(|| -> Result<Geometry, ModelError> {
                let mut g = Geometry::from_structure(&structure)?;
                if let Some(srdf) = &srdf {
                    g = g.without_srdf_file(srdf)?;
                }
                if let Some(pairs) = &pairs {
                    let named: Vec<(&str, &str)> = pairs
                        .iter()
                        .map(|(a, b)| (a.as_str(), b.as_str()))
                        .collect();
                    g = g.with_pairs(&named)?;
                }
                Ok(match scene {
                    Some(s) => g.with_scene(s),
                    None => g,
                })
            })
            .map_err(to_py)?;
        Ok(PyGeometry {
            geometry,
            structure,
        })
    }

    /// The self-collision pairs, by link name.
    #[getter]
    fn pairs(&self) -> Vec<(String, String)> {
        let g = &self.geometry;
        g.pairs()
            .iter()
            .map(|&(a, b)| (g.name(Part::Link(a)).into(), g.name(Part::Link(b)).into()))
            .collect()
    }

    /// The links with collision solids, and how many each has.
    #[getter]
    fn solids(&self) -> Vec<(String, usize)> {
        self.solid_links()
    }

    /// Every self-collision pair and link–obstacle pair nearer than
    /// `within` (m) at `q`: dicts of `a`, `b` (names), `obstacle` (True
    /// where `b` is one), `distance` (m, negative in penetration),
    /// `point_a`, `point_b` (the nearest points, world frame, m) and
    /// `normal` (unit, from `a` towards `b`).
    #[pyo3(signature = (q, within = 0.05))]
    fn proximities<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        within: f64,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let q = vector(q, "q", Some(self.structure.dof()))?;
        let g = &self.geometry;
        let near = py
            .detach(|| g.proximities(&self.structure, &q, within))
            .map_err(to_py)?;
        let v = |x: &nalgebra::Vector3<f64>| PyArray1::from_slice(py, x.as_slice());
        near.iter()
            .map(|p| {
                let d = PyDict::new(py);
                d.set_item("a", g.name(p.a))?;
                d.set_item("b", g.name(p.b))?;
                d.set_item("obstacle", matches!(p.b, Part::Obstacle(_)))?;
                d.set_item("distance", p.distance)?;
                d.set_item("point_a", v(&p.point_a))?;
                d.set_item("point_b", v(&p.point_b))?;
                d.set_item("normal", v(&p.normal))?;
                Ok(d)
            })
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "Geometry(robot={:?}, links with solids={}, pairs={}, obstacles={})",
            self.structure.name(),
            self.solid_links().len(),
            self.geometry.pairs().len(),
            self.geometry.scene().obstacles().len()
        )
    }
}
