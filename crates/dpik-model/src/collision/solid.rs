//! Convex solids and their parry3d shapes.

use dpik_core::Pose;
use nalgebra::{Rotation3, Vector3};
use parry3d_f64::math::{Pose as PPose, Rot3, Vector as PVector};
use parry3d_f64::shape::SharedShape;
use std::path::PathBuf;
use std::sync::Arc;

/// A convex solid in its own frame (m). URDF's conventions: a box centred
/// on the frame, a cylinder and a capsule along its z (a capsule's `length`
/// is that of its cylinder, between the centres of its end caps).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Solid {
    /// A box of these edge lengths along x, y, z.
    Box {
        /// Edge lengths.
        size: [f64; 3],
    },
    /// A sphere.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Length.
        length: f64,
    },
    /// A capsule along z.
    Capsule {
        /// Radius.
        radius: f64,
        /// Length of its cylinder.
        length: f64,
    },
    /// The convex hull of a mesh's vertices (scaled, in the frame).
    Convex {
        /// The mesh's vertices (the solid is their hull).
        points: Arc<[[f64; 3]]>,
        /// The mesh file it came from.
        file: PathBuf,
    },
    /// The half-space `nᵀ x ≤ 0` below the plane through the frame's
    /// origin with outward unit normal `n` (a floor, a wall): obstacles only.
    HalfSpace {
        /// The outward normal (unit).
        normal: [f64; 3],
    },
}

impl Solid {
    /// The convex hull of the mesh file at `path` (STL or OBJ), its
    /// vertices scaled by `scale` per axis; the message says why not.
    pub fn mesh(path: &std::path::Path, scale: [f64; 3]) -> Result<Solid, String> {
        Ok(Solid::Convex {
            points: super::mesh::vertices(path, scale)?.into(),
            file: path.to_path_buf(),
        })
    }

    /// The parry3d shape and its pose in this solid's frame (parry's
    /// cylinder runs along y), or what is wrong with a number.
    pub(crate) fn shape(&self) -> Result<(SharedShape, PPose), String> {
        let positive = |what: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(format!("{what} {v} is not a positive finite length (m)"))
            }
        };
        let at = PPose::identity();
        Ok(match self {
            Solid::Box { size } => {
                let [x, y, z] = *size;
                let half = |a, v| positive(a, v).map(|v| v / 2.0);
                (
                    SharedShape::cuboid(half("size x", x)?, half("size y", y)?, half("size z", z)?),
                    at,
                )
            }
            Solid::Sphere { radius } => (SharedShape::ball(positive("radius", *radius)?), at),
            Solid::Cylinder { radius, length } => (
                SharedShape::cylinder(
                    positive("length", *length)? / 2.0,
                    positive("radius", *radius)?,
                ),
                // y (parry's axis) onto z.
                PPose::from_rotation(Rot3::from_rotation_x(core::f64::consts::FRAC_PI_2)),
            ),
            Solid::Capsule { radius, length } => (
                SharedShape::capsule_z(
                    positive("length", *length)? / 2.0,
                    positive("radius", *radius)?,
                ),
                at,
            ),
            Solid::Convex { points, file } => {
                let pts: Vec<PVector> = points
                    .iter()
                    .map(|p| PVector::new(p[0], p[1], p[2]))
                    .collect();
                if pts.iter().any(|p| !p.is_finite()) {
                    return Err(format!(
                        "{} has a vertex that is not finite",
                        file.display()
                    ));
                }
                let hull = SharedShape::convex_hull(&pts).ok_or_else(|| {
                    format!(
                        "the convex hull of the {} vertices of {} is degenerate (empty, flat or a line)",
                        pts.len(),
                        file.display()
                    )
                })?;
                (hull, at)
            }
            Solid::HalfSpace { normal } => {
                let n = Vector3::from(*normal);
                let norm = n.norm();
                if !norm.is_finite() || norm < 1e-9 || n.iter().any(|x| !x.is_finite()) {
                    return Err(format!("normal {normal:?} is not a finite non-zero vector"));
                }
                let n = n / norm;
                (SharedShape::halfspace(PVector::new(n.x, n.y, n.z)), at)
            }
        })
    }
}

/// A triangle mesh: its vertices (m), and per triangle three indices into
/// them.
pub type Triangles = (Vec<[f64; 3]>, Vec<[u32; 3]>);

/// A solid placed in a frame: a link's (its URDF `<collision>` origin) or
/// the world's (an obstacle).
#[derive(Clone)]
pub struct Collider {
    /// The solid's frame in the link's (or the world's) frame.
    pub origin: Pose,
    /// The solid.
    pub solid: Solid,
    shape: SharedShape,
    /// The parry shape's pose in the solid's frame.
    offset: PPose,
}

impl std::fmt::Debug for Collider {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Collider")
            .field("origin", &self.origin)
            .field("solid", &self.solid)
            .finish_non_exhaustive()
    }
}

impl Collider {
    /// A solid at `origin`, its numbers checked (the message names the one
    /// that is wrong).
    pub fn new(origin: Pose, solid: Solid) -> Result<Collider, String> {
        if !origin.translation.vector.iter().all(|x| x.is_finite())
            || !origin.rotation.matrix().iter().all(|x| x.is_finite())
        {
            return Err(format!("origin {origin} is not finite"));
        }
        let (shape, offset) = solid.shape()?;
        Ok(Collider {
            origin,
            solid,
            shape,
            offset,
        })
    }

    /// parry's pose of the shape when the collider's frame is at `frame`
    /// (world).
    pub(crate) fn placed(&self, frame: &Pose) -> PPose {
        to_parry(&(frame * self.origin)) * self.offset
    }

    pub(crate) fn parry(&self) -> &SharedShape {
        &self.shape
    }

    /// A convex mesh's hull as triangles in the collider's frame; `None`
    /// for any other solid.
    pub fn hull_triangles(&self) -> Option<Triangles> {
        let hull = self.shape.as_convex_polyhedron()?;
        let (vertices, triangles) = hull.to_trimesh();
        let vertices = vertices
            .into_iter()
            .map(|v| {
                let p = self.offset.transform_point(v);
                [p.x, p.y, p.z]
            })
            .collect();
        Some((vertices, triangles))
    }
}

/// A pose as parry's.
pub(crate) fn to_parry(p: &Pose) -> PPose {
    let r: Rotation3<f64> = p.rotation;
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
    let t = p.translation.vector;
    PPose::from_parts(
        PVector::new(t.x, t.y, t.z),
        Rot3::from_xyzw(q.i, q.j, q.k, q.w),
    )
}
