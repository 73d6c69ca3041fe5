//! The robot and its obstacles as Foxglove draws them (`/scene`).

use crate::schemas::{pose, vector};
use dpik_core::Pose;
use dpik_model::collision::{Scene, Solid};
use dpik_model::structure::{Shape, Structure};
use foxglove::schemas::{
    Color, CubePrimitive, CylinderPrimitive, Point3, SceneEntity, SceneUpdate, SpherePrimitive,
    TriangleListPrimitive,
};
use nalgebra::UnitQuaternion;

/// The robot as Foxglove draws it: per link an entity attached to the
/// link's `/tf` frame, with the URDF's primitive visuals, or where a link
/// has none, a capsule from its origin to each link it carries.
pub(crate) fn scene(structure: &Structure) -> SceneUpdate {
    let grey = Some(Color {
        r: 0.6,
        g: 0.65,
        b: 0.7,
        a: 1.0,
    });
    let links = structure.links();
    // At q = 0: a revolute joint moves no child link's origin in its parent
    // link's frame; a prismatic one would, and is drawn at q = 0.
    let poses = structure
        .forward_kinematics(&vec![0.0; structure.dof()])
        .unwrap_or_default();
    let entities = links
        .iter()
        .enumerate()
        .map(|(i, link)| {
            let mut e = SceneEntity {
                frame_id: link.name.clone(),
                id: link.name.clone(),
                frame_locked: true,
                ..Default::default()
            };
            for v in &link.visuals {
                let (p, c) = (Some(pose(&v.origin)), grey);
                match v.shape {
                    Shape::Box { size } => e.cubes.push(CubePrimitive {
                        pose: p,
                        size: Some(vector(&size.into())),
                        color: c,
                    }),
                    Shape::Cylinder { radius, length } => e.cylinders.push(CylinderPrimitive {
                        pose: p,
                        size: Some(vector(&[2.0 * radius, 2.0 * radius, length].into())),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: c,
                    }),
                    Shape::Sphere { radius } => e.spheres.push(SpherePrimitive {
                        pose: p,
                        size: Some(vector(&[2.0 * radius; 3].into())),
                        color: c,
                    }),
                    // A shape the scene has no primitive for: the link is
                    // drawn by its capsules if it has nothing else.
                    _ => {}
                }
            }
            if e.cubes.is_empty() && e.cylinders.is_empty() && e.spheres.is_empty() {
                capsules(&mut e, i, structure, &poses, grey);
            }
            e
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

/// Capsules from link `i`'s origin to the origins of the links it carries
/// (the child links of its joints, and the links fixed to it).
fn capsules(
    e: &mut SceneEntity,
    i: usize,
    structure: &Structure,
    poses: &[Pose],
    color: Option<Color>,
) {
    let (Some(me), links) = (poses.get(i), structure.links()) else {
        return;
    };
    let link = &links[i];
    let carried = links.iter().enumerate().filter(|(k, l)| {
        // Only a body's own link (the frame of its joint) carries others.
        *k != i
            && link.offset == Pose::identity()
            && (l.body == link.body
                || structure.parent_body(l.body) == Some(link.body) && l.offset == Pose::identity())
    });
    let radius = 0.02;
    e.spheres.push(SpherePrimitive {
        pose: Some(pose(&Pose::identity())),
        size: Some(vector(&[2.0 * radius; 3].into())),
        color,
    });
    for (k, _) in carried {
        let Some(other) = poses.get(k) else { continue };
        let d = (me.inverse() * other).translation.vector;
        let length = d.norm();
        if length < 1e-6 {
            continue;
        }
        // A cylinder along z, turned onto d, centred half-way.
        let turn = UnitQuaternion::rotation_between(&nalgebra::Vector3::z(), &d)
            .unwrap_or_else(|| UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0));
        let mid = Pose::from_parts((d / 2.0).into(), turn.to_rotation_matrix());
        e.cylinders.push(CylinderPrimitive {
            pose: Some(pose(&mid)),
            size: Some(vector(&[2.0 * radius, 2.0 * radius, length].into())),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color,
        });
        e.spheres.push(SpherePrimitive {
            pose: Some(pose(&Pose::from_parts(
                d.into(),
                nalgebra::Rotation3::identity(),
            ))),
            size: Some(vector(&[2.0 * radius; 3].into())),
            color,
        });
    }
}

/// A scene's obstacles as Foxglove draws them: an entity each in the world
/// frame (`frame`, the root link's), orange, its solid as primitives (a
/// capsule as a cylinder and two spheres, a half-space as a 4 m square
/// slab 1 mm thick under its plane, a mesh as its convex hull's
/// triangles).
pub(crate) fn obstacles(scene: &Scene, frame: &str) -> Vec<SceneEntity> {
    let orange = Some(Color {
        r: 0.95,
        g: 0.55,
        b: 0.15,
        a: 0.6,
    });
    let mut out = Vec::with_capacity(scene.obstacles().len());
    for o in scene.obstacles() {
        let mut e = SceneEntity {
            frame_id: frame.to_string(),
            id: format!("obstacle/{}", o.name),
            frame_locked: true,
            ..Default::default()
        };
        let at = o.collider.origin;
        let placed = |offset: Pose| Some(pose(&(at * offset)));
        let z = |h: f64| Pose::from_parts([0.0, 0.0, h].into(), nalgebra::Rotation3::identity());
        match &o.collider.solid {
            Solid::Box { size } => e.cubes.push(CubePrimitive {
                pose: placed(Pose::identity()),
                size: Some(vector(&(*size).into())),
                color: orange,
            }),
            Solid::Sphere { radius } => e.spheres.push(SpherePrimitive {
                pose: placed(Pose::identity()),
                size: Some(vector(&[2.0 * radius; 3].into())),
                color: orange,
            }),
            Solid::Cylinder { radius, length } | Solid::Capsule { radius, length } => {
                e.cylinders.push(CylinderPrimitive {
                    pose: placed(Pose::identity()),
                    size: Some(vector(&[2.0 * radius, 2.0 * radius, *length].into())),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: orange,
                });
                if matches!(o.collider.solid, Solid::Capsule { .. }) {
                    for h in [-length / 2.0, length / 2.0] {
                        e.spheres.push(SpherePrimitive {
                            pose: placed(z(h)),
                            size: Some(vector(&[2.0 * radius; 3].into())),
                            color: orange,
                        });
                    }
                }
            }
            Solid::HalfSpace { normal } => {
                let n = nalgebra::Vector3::from(*normal).normalize();
                let turn = UnitQuaternion::rotation_between(&nalgebra::Vector3::z(), &n)
                    .unwrap_or_else(|| {
                        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0)
                    });
                let slab = Pose::from_parts((-0.0005 * n).into(), turn.to_rotation_matrix());
                e.cubes.push(CubePrimitive {
                    pose: placed(slab),
                    size: Some(vector(&[4.0, 4.0, 0.001].into())),
                    color: orange,
                });
            }
            _ => {
                if let Some((vertices, triangles)) = o.collider.hull_triangles() {
                    let points = (triangles.iter().flatten())
                        .filter_map(|&i| vertices.get(i as usize))
                        .map(|p| Point3 {
                            x: p[0],
                            y: p[1],
                            z: p[2],
                        })
                        .collect();
                    e.triangles.push(TriangleListPrimitive {
                        pose: placed(Pose::identity()),
                        points,
                        color: orange,
                        ..Default::default()
                    });
                }
            }
        }
        out.push(e);
    }
    out
}
