//! A robot as dpik models it: its links, its movable joints, its fixed
//! joints folded into constant transforms, and an independent forward
//! kinematics and Jacobian used by the oracle (ALGORITHM.md §7).

use crate::error::{Error, Result};
use dpik_core::{JointKind, JointModel, Limits, Pose};
use nalgebra::{DMatrix, Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

/// A link as the structure sees it: the moving body it belongs to, and its
/// constant offset in that body's frame (fixed joints folded in).
#[derive(Clone, Debug)]
pub struct Link {
    /// URDF name.
    pub name: String,
    /// The body (0 = root, `j + 1` = the body carried by joint `j`).
    pub body: usize,
    /// The link frame in the body frame.
    pub offset: Pose,
    /// The URDF's primitive visuals of the link (pictures only: the live
    /// view and the log draw them).
    pub visuals: Vec<Visual>,
}

/// A primitive visual of a link, in the link's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Visual {
    /// The shape's frame in the link frame (the URDF's `<origin>`).
    pub origin: Pose,
    /// The shape, centred on its frame (m).
    pub shape: Shape,
}

/// A URDF primitive shape (m).
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Shape {
    /// A box of these edge lengths along the frame's x, y, z.
    Box {
        /// Edge lengths.
        size: [f64; 3],
    },
    /// A cylinder along the frame's z.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Length.
        length: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius.
        radius: f64,
    },
}

/// A mimic relation read from the URDF. dpik drives mimic joints as
/// independent joints; this records what the file asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct Mimic {
    /// The joint mimicked.
    pub joint: String,
    /// `q = multiplier · q_joint + offset`.
    pub multiplier: f64,
    /// Offset (rad or m).
    pub offset: f64,
}

/// A movable joint.
#[derive(Clone, Debug)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// Geometry: kind, unit axis, origin in the parent body frame.
    pub model: JointModel,
    /// Limits from the URDF (±∞ where none).
    pub limits: Limits,
    /// The body the joint is mounted on.
    pub parent_body: usize,
    /// The mimic relation, if the URDF declares one (not enforced).
    pub mimic: Option<Mimic>,
}

/// A kinematic tree: the root body, movable joints in depth-first order
/// (parents before children; the order of `q`), and every URDF link.
#[derive(Clone, Debug)]
pub struct Structure {
    name: String,
    /// The URDF text it was read from.
    urdf: std::sync::Arc<str>,
    /// The URDF file it was read from (`None`: a string).
    pub(super) file: Option<std::path::PathBuf>,
    root: usize,
    links: Vec<Link>,
    joints: Vec<Joint>,
    /// Child joints of each body, in URDF order.
    children: Vec<Vec<usize>>,
}

impl Structure {
    pub(crate) fn new(
        name: String,
        urdf: &str,
        root: usize,
        links: Vec<Link>,
        joints: Vec<Joint>,
    ) -> Structure {
        let mut children = vec![Vec::new(); joints.len() + 1];
        for (j, joint) in joints.iter().enumerate() {
            children[joint.parent_body].push(j);
        }
        Structure {
            name,
            urdf: urdf.into(),
            file: None,
            root,
            links,
            joints,
            children,
        }
    }

    /// The robot's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The body that body `body` hangs from (None for the root, body 0).
    pub fn parent_body(&self, body: usize) -> Option<usize> {
        let joint = body.checked_sub(1)?;
        self.joints.get(joint).map(|j| j.parent_body)
    }

    /// The URDF text the structure was read from.
    pub fn urdf(&self) -> &str {
        &self.urdf
    }

    /// The URDF file the structure was read from, if it was read from one:
    /// relative mesh paths and `package://` resolve from its folder.
    pub fn file(&self) -> Option<&std::path::Path> {
        self.file.as_deref()
    }

    /// Degrees of freedom: the number of movable joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The movable joints, in the order of `q`.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Every URDF link.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// Joint names, in the order of `q`.
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Link names, in URDF order.
    pub fn link_names(&self) -> Vec<&str> {
        self.links.iter().map(|l| l.name.as_str()).collect()
    }

    /// The name of the root link.
    pub fn root_link(&self) -> &str {
        &self.links[self.root].name
    }

    /// Child joints of a body.
    pub fn child_joints(&self, body: usize) -> &[usize] {
        &self.children[body]
    }

    /// The joints with a mimic relation in the URDF, driven here as independent joints.
    pub fn mimic_joints(&self) -> Vec<&str> {
        self.joints
            .iter()
            .filter(|j| j.mimic.is_some())
            .map(|j| j.name.as_str())
            .collect()
    }

    /// The mimic relations that name no other movable joint of the
    /// structure (a typo in the URDF, a fixed joint, the joint itself):
    /// `(mimic joint, the name it gives)`. dpik drives mimic joints
    /// independently either way; these are reported, not refused.
    pub fn broken_mimics(&self) -> Vec<(&str, &str)> {
        self.joints
            .iter()
            .filter_map(|j| {
                let m = j.mimic.as_ref()?;
                let known = m.joint != j.name && self.joints.iter().any(|k| k.name == m.joint);
                (!known).then_some((j.name.as_str(), m.joint.as_str()))
            })
            .collect()
    }

    /// A link by name, or an error listing the links there are.
    pub fn link(&self, name: &str) -> Result<&Link> {
        self.links
            .iter()
            .find(|l| l.name == name)
            .ok_or_else(|| Error::NoSuchLink {
                link: name.to_string(),
                known: self.link_names().join(", "),
            })
    }

    /// Index of a joint by name.
    pub fn joint_index(&self, name: &str) -> Result<usize> {
        self.joints
            .iter()
            .position(|j| j.name == name)
            .ok_or_else(|| Error::NoSuchJoint {
                joint: name.to_string(),
                known: self.joint_names().join(", "),
            })
    }

    /// Replaces joint `joint`'s limits (a tighter range or speed for a task,
    /// an acceleration limit, which a URDF has not, or none:
    /// [`Limits::NONE`]); refused, naming the joint and the values, where a
    /// number is NaN, the speed or acceleration limit is not above 0, or
    /// `lower > upper` (`lower = upper`: no range, as in a URDF).
    pub fn set_limits(&mut self, joint: &str, limits: Limits) -> Result<()> {
        let i = self.joint_index(joint)?;
        let Limits {
            lower,
            upper,
            velocity,
            acceleration,
        } = limits;
        let numbers = [lower, upper, velocity, acceleration];
        let reason = if numbers.iter().any(|x| x.is_nan()) {
            Some(format!(
                "limits (lower {lower}, upper {upper}, velocity {velocity}, \
                 acceleration {acceleration}) hold a NaN"
            ))
        } else if velocity <= 0.0 {
            Some(format!(
                "speed limit {velocity} is not above 0 (none: infinity)"
            ))
        } else if acceleration <= 0.0 {
            Some(format!(
                "acceleration limit {acceleration} is not above 0 (none: infinity)"
            ))
        } else if lower > upper {
            Some(format!("lower limit {lower} is above upper limit {upper}"))
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(Error::InvalidLimits {
                joint: joint.to_string(),
                reason,
            });
        }
        self.joints[i].limits = limits;
        Ok(())
    }

    /// A configuration inside the limits: 0 where 0 is allowed, else the middle
    /// of the range.
    pub fn neutral(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| {
                let Limits { lower, upper, .. } = j.limits;
                if lower <= 0.0 && 0.0 <= upper {
                    0.0
                } else {
                    0.5 * (lower + upper)
                }
            })
            .collect()
    }

    pub(crate) fn check_positions(&self, q: &[f64]) -> Result<()> {
        check_positions(self.dof(), |j| self.joints[j].name.clone(), q)
    }

    /// World poses of every body (0 = root), by quaternion composition of the
    /// URDF transforms: a code path independent of the PCUs'.
    pub(crate) fn body_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut poses = vec![Isometry3::identity(); self.dof() + 1];
        for (j, joint) in self.joints.iter().enumerate() {
            let m = &joint.model;
            let o = m.origin();
            let origin = Isometry3::from_parts(
                o.translation,
                UnitQuaternion::from_rotation_matrix(&o.rotation),
            );
            let axis = Unit::new_normalize(*m.axis());
            let motion = match m.kind() {
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(axis.into_inner() * q[j]),
                    UnitQuaternion::identity(),
                ),
                _ => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&axis, q[j]),
                ),
            };
            poses[j + 1] = poses[joint.parent_body] * origin * motion;
        }
        poses
    }

    /// Forward kinematics of every link (URDF order), world = root link frame.
    pub fn forward_kinematics(&self, q: &[f64]) -> Result<Vec<Pose>> {
        self.check_positions(q)?;
        Ok(self.link_poses(&self.body_poses(q)))
    }

    /// Every link's world pose (URDF order) from the bodies' ([`Structure::body_poses`]).
    pub(crate) fn link_poses(&self, bodies: &[Isometry3<f64>]) -> Vec<Pose> {
        self.links
            .iter()
            .map(|l| to_matrix_pose(&(bodies[l.body] * to_quat_pose(&l.offset))))
            .collect()
    }

    /// The world pose of one link.
    pub fn link_pose(&self, q: &[f64], link: &str) -> Result<Pose> {
        let l = self.link(link)?;
        self.check_positions(q)?;
        Ok(to_matrix_pose(
            &(self.body_poses(q)[l.body] * to_quat_pose(&l.offset)),
        ))
    }

    /// The movable joints between the root and `body`, tip first.
    pub fn path_to_root(&self, mut body: usize) -> Vec<usize> {
        let mut path = Vec::new();
        while body != 0 {
            let j = body - 1;
            path.push(j);
            body = self.joints[j].parent_body;
        }
        path
    }

    /// The geometric Jacobian (6 × dof, **angular-first** `[ω; v]`, world
    /// axes) of the point at the origin of `link ∘ tool`: column `j` is
    /// `[k_j; k_j × (p − o_j)]` for a rotary joint with world axis `k_j`
    /// through `o_j`, `[0; k_j]` for a prismatic one, 0 off the path.
    pub fn jacobian(&self, q: &[f64], link: &str, tool: &Pose) -> Result<DMatrix<f64>> {
        let l = self.link(link)?;
        self.check_positions(q)?;
        let bodies = self.body_poses(q);
        let p = (bodies[l.body] * to_quat_pose(&l.offset) * to_quat_pose(tool))
            .translation
            .vector;
        Ok(self.jacobian_of(&bodies, l.body, &p))
    }

    /// The geometric Jacobian of the point of `link`'s body that is at world
    /// point `p` (m) now: `[ω; v_p] = J q̇` (angular-first, world axes). The
    /// rows of a relative task are `H (J_a(p) − J_b(p))` at `a`'s tool point.
    pub fn jacobian_at_point(
        &self,
        q: &[f64],
        link: &str,
        p: &Vector3<f64>,
    ) -> Result<DMatrix<f64>> {
        let l = self.link(link)?;
        self.check_positions(q)?;
        let bodies = self.body_poses(q);
        Ok(self.jacobian_of(&bodies, l.body, p))
    }

    pub(crate) fn jacobian_of(
        &self,
        bodies: &[Isometry3<f64>],
        body: usize,
        p: &Vector3<f64>,
    ) -> DMatrix<f64> {
        let p = *p;
        let l_body = body;
        let mut jac = DMatrix::zeros(6, self.dof());
        for j in self.path_to_root(l_body) {
            let joint = &self.joints[j];
            let o = joint.model.origin();
            let frame = bodies[joint.parent_body]
                * Isometry3::from_parts(
                    o.translation,
                    UnitQuaternion::from_rotation_matrix(&o.rotation),
                );
            let k: Vector3<f64> = frame.rotation * joint.model.axis();
            let (w, v) = match joint.model.kind() {
                JointKind::Prismatic => (Vector3::zeros(), k),
                _ => (k, k.cross(&(p - frame.translation.vector))),
            };
            jac.fixed_view_mut::<3, 1>(0, j).copy_from(&w);
            jac.fixed_view_mut::<3, 1>(3, j).copy_from(&v);
        }
        jac
    }
}

/// Joint positions of a structure of `dof` joints (named by `name`): the
/// right count, all finite; the error names the joint.
pub fn check_positions(dof: usize, name: impl Fn(usize) -> String, q: &[f64]) -> Result<()> {
    if q.len() != dof {
        return Err(Error::Dimension {
            what: "joint positions",
            expected: dof,
            got: q.len(),
        });
    }
    for (j, x) in q.iter().enumerate() {
        dpik_core::check_numbers(dpik_core::Input::Position, [x]).map_err(|source| {
            Error::Joint {
                joint: name(j),
                source,
            }
        })?;
    }
    Ok(())
}

fn to_quat_pose(p: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        p.translation,
        UnitQuaternion::from_rotation_matrix(&p.rotation),
    )
}

fn to_matrix_pose(p: &Isometry3<f64>) -> Pose {
    Pose::from_parts(p.translation, p.rotation.to_rotation_matrix())
}
