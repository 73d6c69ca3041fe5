//! A scene: fixed obstacles in the world frame (the robot's root link).

use super::mesh;
use super::solid::{Collider, Solid};
use crate::error::{Error, Result};
use dpik_core::Pose;
use nalgebra::{Rotation3, Translation3, Vector3};
use serde::Deserialize;
use std::path::Path;

/// A fixed obstacle: a name and a solid placed in the world frame.
#[derive(Clone, Debug)]
pub struct Obstacle {
    /// Its name (unique in its scene).
    pub name: String,
    /// The solid and its pose in the world frame.
    pub collider: Collider,
}

/// Fixed obstacles, each named, in the world frame (the root link's).
///
/// In a TOML file, each obstacle is an `[[obstacle]]` table with a `name`,
/// one shape and an optional pose (`position`, m; `rpy`, rad, URDF's
/// roll-pitch-yaw):
///
/// ```toml
/// [[obstacle]]
/// name = "table"
/// box = [1.2, 0.8, 0.04]            # edge lengths along x, y, z
/// position = [0.6, 0.0, 0.38]
///
/// [[obstacle]]
/// name = "floor"
/// plane = [0.0, 0.0, 1.0]           # outward normal; the plane holds `position`
///
/// [[obstacle]]
/// name = "post"
/// capsule = { radius = 0.05, length = 0.6 }   # along its z; also `cylinder`
///
/// [[obstacle]]
/// name = "ball"
/// sphere = 0.1                      # radius
///
/// [[obstacle]]
/// name = "fixture"
/// mesh = { file = "fixture.stl", scale = [0.001, 0.001, 0.001] }  # convex hull; relative to the file
/// ```
#[derive(Clone, Debug, Default)]
pub struct Scene {
    obstacles: Vec<Obstacle>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    obstacle: Vec<Entry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    name: String,
    #[serde(rename = "box")]
    cuboid: Option<[f64; 3]>,
    sphere: Option<f64>,
    cylinder: Option<Round>,
    capsule: Option<Round>,
    plane: Option<[f64; 3]>,
    mesh: Option<MeshEntry>,
    position: Option<[f64; 3]>,
    rpy: Option<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Round {
    radius: f64,
    length: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MeshEntry {
    file: String,
    scale: Option<[f64; 3]>,
}

impl Scene {
    /// An empty scene.
    pub fn new() -> Scene {
        Scene::default()
    }

    /// Reads a scene file (TOML, as [`Scene`] shows); mesh files resolve
    /// from its folder.
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Scene> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::Scene {
            file: path.display().to_string(),
            obstacle: String::new(),
            message: format!("cannot read it: {e}"),
        })?;
        Scene::parse(&text, &path.display().to_string(), Some(path))
    }

    /// A scene from TOML text (mesh files must then be absolute).
    pub fn from_toml_str(text: &str) -> Result<Scene> {
        Scene::parse(text, "<string>", None)
    }

    fn parse(text: &str, file: &str, path: Option<&Path>) -> Result<Scene> {
        let parsed: File = toml::from_str(text).map_err(|e| Error::Scene {
            file: file.to_string(),
            obstacle: String::new(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let mut scene = Scene::new();
        for e in parsed.obstacle {
            let fail = |message: String| Error::Scene {
                file: file.to_string(),
                obstacle: e.name.clone(),
                message,
            };
            let mut solids = Vec::new();
            if let Some(size) = e.cuboid {
                solids.push(Solid::Box { size });
            }
            if let Some(radius) = e.sphere {
                solids.push(Solid::Sphere { radius });
            }
            if let Some(Round { radius, length }) = e.cylinder {
                solids.push(Solid::Cylinder { radius, length });
            }
            if let Some(Round { radius, length }) = e.capsule {
                solids.push(Solid::Capsule { radius, length });
            }
            if let Some(normal) = e.plane {
                solids.push(Solid::HalfSpace { normal });
            }
            if let Some(m) = &e.mesh {
                let found = mesh::resolve(&m.file, path).map_err(fail)?;
                solids.push(Solid::mesh(&found, m.scale.unwrap_or([1.0; 3])).map_err(fail)?);
            }
            let solid = match solids.len() {
                1 => solids.remove(0),
                0 => {
                    return Err(fail(
                        "no shape: give one of box, sphere, cylinder, capsule, plane, mesh".into(),
                    ))
                }
                n => return Err(fail(format!("{n} shapes: an obstacle has one"))),
            };
            let [x, y, z] = e.position.unwrap_or([0.0; 3]);
            let [r, p, w] = e.rpy.unwrap_or([0.0; 3]);
            let pose = Pose::from_parts(
                Translation3::from(Vector3::new(x, y, z)),
                Rotation3::from_euler_angles(r, p, w),
            );
            scene.add(&e.name, solid, pose).map_err(|err| match err {
                Error::Scene {
                    obstacle, message, ..
                } => Error::Scene {
                    file: file.to_string(),
                    obstacle,
                    message,
                },
                other => other,
            })?;
        }
        Ok(scene)
    }

    /// Adds an obstacle `name`, `solid` at `pose` in the world frame; fails
    /// on a name already in the scene or a number that cannot be used.
    pub fn add(&mut self, name: &str, solid: Solid, pose: Pose) -> Result<()> {
        let fail = |message: String| Error::Scene {
            file: "<scene>".to_string(),
            obstacle: name.to_string(),
            message,
        };
        if name.is_empty() {
            return Err(fail("an obstacle needs a name".into()));
        }
        if self.obstacles.iter().any(|o| o.name == name) {
            return Err(fail(
                "the scene already has an obstacle of this name".into(),
            ));
        }
        let collider = Collider::new(pose, solid).map_err(fail)?;
        self.obstacles.push(Obstacle {
            name: name.to_string(),
            collider,
        });
        Ok(())
    }

    /// The obstacles, in the order they were added.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }
}
