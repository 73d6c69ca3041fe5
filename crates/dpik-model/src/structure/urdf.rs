//! URDF import. A first pass with roxmltree checks the XML, finds names and
//! line numbers, and keeps only what kinematics reads (links by name, joints
//! whole), so visual, collision and material details that urdf-rs 0.10 may
//! refuse (an empty `<texture/>`, say) never stop a robot from loading. urdf-rs
//! then parses the joints.

use super::robot::{Joint, Link, Mimic, Shape, Structure, Visual};
use crate::error::{Error, Result};
use dpik_core::{JointKind, JointModel, Limits, Pose};
use nalgebra::{Rotation3, Translation3, Vector3};
use std::collections::HashMap;

/// The URDF of the built-in default robot: a modular Y-shaped structure (a
/// 3-joint trunk, a Y node, two 6-joint arms, a hand on each).
pub const DEFAULT_ROBOT_URDF: &str = include_str!("../../robots/dpik_y.urdf");

impl Structure {
    /// Loads a URDF file.
    pub fn from_urdf_file(path: impl AsRef<std::path::Path>) -> Result<Structure> {
        let path = path.as_ref();
        let xml = crate::xml::read_text(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut structure = parse(&xml, &path.display().to_string())?;
        structure.file = Some(path.to_path_buf());
        Ok(structure)
    }

    /// Loads a URDF document from a string.
    pub fn from_urdf_str(xml: &str) -> Result<Structure> {
        parse(xml, "<string>")
    }

    /// The built-in default robot: a modular Y-shaped structure (a trunk, a Y
    /// node, two 6-joint arms), embedded in the crate.
    pub fn default_robot() -> Structure {
        parse(DEFAULT_ROBOT_URDF, "dpik_y.urdf").expect("the built-in robot loads")
        // ok: tested
    }
}

struct Element<'a> {
    name: String,
    line: u32,
    node: roxmltree::Node<'a, 'a>,
}

impl Element<'_> {
    /// `field` of this joint holds `value`, which must be finite.
    fn non_finite(&self, file: &str, field: &'static str, value: f64) -> Error {
        Error::NonFinite {
            file: file.to_string(),
            joint: self.name.clone(),
            field,
            value,
            line: self.line,
        }
    }
}

pub(super) fn parse(xml: &str, file: &str) -> Result<Structure> {
    let file_s = file.to_string();
    let doc = crate::xml::document(xml, file)?;
    let robot = doc.root_element();
    if robot.tag_name().name() != "robot" {
        return Err(Error::Urdf {
            file: file_s,
            message: format!(
                "the root element is <{}>, not <robot>",
                robot.tag_name().name()
            ),
        });
    }
    // Line numbers by binary search in a line index built once (roxmltree's
    // text_pos_at rescans from the start: quadratic over 100,000 joints).
    let newlines: Vec<usize> = xml.match_indices('\n').map(|(i, _)| i).collect();
    let line_of =
        |n: &roxmltree::Node<'_, '_>| newlines.partition_point(|&i| i < n.range().start) as u32 + 1;
    let collect = |tag: &'static str| -> Result<Vec<Element<'_>>> {
        let mut seen: HashMap<String, u32> = HashMap::new();
        let mut out = Vec::new();
        for node in robot.children().filter(|n| n.has_tag_name(tag)) {
            let line = line_of(&node);
            let name = node.attribute("name").ok_or_else(|| Error::Urdf {
                file: file.to_string(),
                message: format!("line {line}: <{tag}> without a name"),
            })?;
            if let Some(&first) = seen.get(name) {
                return Err(Error::DuplicateName {
                    file: file.to_string(),
                    element: tag,
                    name: name.to_string(),
                    first,
                    line,
                });
            }
            seen.insert(name.to_string(), line);
            out.push(Element {
                name: name.to_string(),
                line,
                node,
            });
        }
        Ok(out)
    };
    let links = collect("link")?;
    let joints = collect("joint")?;
    if links.is_empty() {
        return Err(Error::Urdf {
            file: file.to_string(),
            message: "the robot has no <link>".into(),
        });
    }

    // The kinematic subset, for urdf-rs: the joints verbatim, a chunk at a
    // time (urdf-rs builds whole-document trees: 100,000 joints at once would
    // take a gigabyte). Links are checked here, by name.
    let head = match robot.attribute("version") {
        Some(v) => format!("<robot name=\"r\" version=\"{}\">", escape(v)),
        None => "<robot name=\"r\">".to_string(),
    };
    let mut parsed: Vec<urdf_rs::Joint> = Vec::with_capacity(joints.len());
    let read = |chunk: &[Element<'_>]| {
        let mut lean = head.clone();
        for j in chunk {
            lean.push_str(&xml[j.node.range()]);
        }
        lean.push_str("</robot>");
        urdf_rs::read_from_string(&lean)
    };
    for chunk in joints.chunks(512) {
        match read(chunk) {
            Ok(part) => parsed.extend(part.joints),
            // urdf-rs's messages name neither line nor joint: find the
            // joint, one at a time.
            Err(e) => {
                let (el, e) = chunk
                    .iter()
                    .find_map(|j| read(std::slice::from_ref(j)).err().map(|e| (j, e)))
                    .unwrap_or((&chunk[0], e));
                return Err(Error::UrdfJoint {
                    file: file.to_string(),
                    joint: el.name.clone(),
                    message: e.to_string(),
                    line: el.line,
                });
            }
        }
    }
    let name = robot.attribute("name").unwrap_or("robot").to_string();

    build(xml, file, &name, &links, &joints, &parsed)
}

/// Up to three numbers of attribute `name` of `node` (missing: `default`).
fn numbers<const N: usize>(
    node: &roxmltree::Node<'_, '_>,
    name: &str,
    default: [f64; N],
) -> Option<[f64; N]> {
    let Some(text) = node.attribute(name) else {
        return Some(default);
    };
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|x| x.parse().ok().filter(|v: &f64| v.is_finite()))
        .collect::<Option<_>>()?;
    v.try_into().ok()
}

/// The primitive visuals of a link element. Meshes are not drawn, and a
/// visual whose numbers do not parse is left out, like every other detail
/// that is not kinematics: the picture falls back to a capsule.
fn visuals(link: &roxmltree::Node<'_, '_>) -> Vec<Visual> {
    fn child<'a, 'i>(n: &roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
        n.children().find(|c| c.has_tag_name(tag))
    }
    link.children()
        .filter(|n| n.has_tag_name("visual"))
        .filter_map(|v| {
            let origin = child(&v, "origin");
            let xyz = origin.map_or(Some([0.0; 3]), |o| numbers(&o, "xyz", [0.0; 3]))?;
            let rpy = origin.map_or(Some([0.0; 3]), |o| numbers(&o, "rpy", [0.0; 3]))?;
            let geometry = child(&v, "geometry")?;
            let shape = geometry
                .children()
                .find_map(|g| match g.tag_name().name() {
                    "box" => numbers(&g, "size", [f64::NAN; 3])
                        .filter(|s| s.iter().all(|x| x.is_finite() && *x > 0.0))
                        .map(|size| Shape::Box { size }),
                    "cylinder" => {
                        let [radius] = numbers(&g, "radius", [f64::NAN])?;
                        let [length] = numbers(&g, "length", [f64::NAN])?;
                        (radius > 0.0 && length > 0.0).then_some(Shape::Cylinder { radius, length })
                    }
                    "sphere" => {
                        let [radius] = numbers(&g, "radius", [f64::NAN])?;
                        (radius > 0.0).then_some(Shape::Sphere { radius })
                    }
                    _ => None,
                })?;
            Some(Visual {
                origin: Pose::from_parts(
                    Translation3::from(Vector3::from(xyz)),
                    Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]),
                ),
                shape,
            })
        })
        .collect()
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('"', "&quot;")
        .replace('<', "&lt;")
}

fn build(
    xml: &str,
    file: &str,
    name: &str,
    links: &[Element<'_>],
    joints: &[Element<'_>],
    parsed: &[urdf_rs::Joint],
) -> Result<Structure> {
    let link_index: HashMap<&str, usize> = links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();
    // urdf-rs keeps the document order of the joints.
    let mut parent_of: Vec<Option<usize>> = vec![None; links.len()];
    let mut out_joints: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
    for (ji, (el, j)) in joints.iter().zip(parsed).enumerate() {
        let unknown = |role, link: &str| Error::UnknownLink {
            file: file.to_string(),
            joint: el.name.clone(),
            role,
            link: link.to_string(),
            line: el.line,
        };
        let p = *link_index
            .get(j.parent.link.as_str())
            .ok_or_else(|| unknown("parent", &j.parent.link))?;
        let c = *link_index
            .get(j.child.link.as_str())
            .ok_or_else(|| unknown("child", &j.child.link))?;
        if let Some(other) = parent_of[c] {
            return Err(Error::Cycle {
                file: file.to_string(),
                link: links[c].name.clone(),
                detail: format!(
                    ": it is the child of both '{}' and '{}'",
                    joints[other].name, el.name
                ),
            });
        }
        parent_of[c] = Some(ji);
        out_joints[p].push(ji);
    }
    let roots: Vec<usize> = (0..links.len())
        .filter(|&l| parent_of[l].is_none())
        .collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => {
            return Err(Error::Cycle {
                file: file.to_string(),
                link: links[0].name.clone(),
                detail: ": no link is the root".into(),
            })
        }
        _ => {
            return Err(Error::SeveralRoots {
                file: file.to_string(),
                roots: roots.iter().map(|&l| links[l].name.clone()).collect(),
            })
        }
    };

    // Depth-first pre-order from the root (first child in the file first; the
    // order of q), folding fixed joints into offsets. No recursion: chains may
    // be 100,000 joints deep.
    let mut placed: Vec<Option<(usize, Pose)>> = vec![None; links.len()];
    let mut movable: Vec<Joint> = Vec::new();
    placed[root] = Some((0, Pose::identity()));
    let mut stack: Vec<(usize, usize, Pose)> = out_joints[root]
        .iter()
        .rev()
        .map(|&ji| (ji, 0, Pose::identity()))
        .collect();
    while let Some((ji, body, offset)) = stack.pop() {
        let (el, j) = (&joints[ji], &parsed[ji]);
        let origin = offset * joint_origin(file, el, j)?;
        let c = link_index[j.child.link.as_str()];
        let kind = match j.joint_type {
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Revolute => Some(JointKind::Revolute),
            urdf_rs::JointType::Continuous => Some(JointKind::Continuous),
            urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
            ref other => {
                return Err(Error::UnsupportedJoint {
                    file: file.to_string(),
                    joint: el.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                    line: el.line,
                })
            }
        };
        let here = match kind {
            None => (body, origin),
            Some(kind) => {
                let axis = finite3(file, el, "axis", &j.axis.xyz)?;
                let model = JointModel::new(kind, axis, origin).map_err(|e| match e {
                    dpik_core::Error::ZeroAxis => Error::ZeroAxis {
                        file: file.to_string(),
                        joint: el.name.clone(),
                        line: el.line,
                    },
                    source => Error::Joint {
                        joint: el.name.clone(),
                        source,
                    },
                })?;
                let limits = limits(file, el, kind, &j.limit)?;
                let mimic = match &j.mimic {
                    Some(m) => Some(mimic(file, el, m)?),
                    None => None,
                };
                movable.push(Joint {
                    name: el.name.clone(),
                    model,
                    limits,
                    parent_body: body,
                    mimic,
                });
                (movable.len(), Pose::identity())
            }
        };
        placed[c] = Some(here);
        stack.extend(out_joints[c].iter().rev().map(|&cj| (cj, here.0, here.1)));
    }
    let mut out_links = Vec::with_capacity(links.len());
    for (i, el) in links.iter().enumerate() {
        let (body, offset) = placed[i].ok_or_else(|| Error::Cycle {
            file: file.to_string(),
            link: el.name.clone(),
            detail: ": it cannot be reached from the root".into(),
        })?;
        out_links.push(Link {
            name: el.name.clone(),
            body,
            offset,
            visuals: visuals(&el.node),
        });
    }
    Ok(Structure::new(
        name.to_string(),
        xml,
        root,
        out_links,
        movable,
    ))
}

/// A joint's `<mimic>`, with finite multiplier and offset. (Which joint it
/// names is checked by [`Structure::broken_mimics`]: real URDFs name joints
/// that are not there, and dpik does not enforce mimics.)
fn mimic(file: &str, el: &Element<'_>, m: &urdf_rs::Mimic) -> Result<Mimic> {
    let (multiplier, offset) = (m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0));
    if !multiplier.is_finite() {
        return Err(el.non_finite(file, "mimic multiplier", multiplier));
    }
    if !offset.is_finite() {
        return Err(el.non_finite(file, "mimic offset", offset));
    }
    Ok(Mimic {
        joint: m.joint.clone(),
        multiplier,
        offset,
    })
}

fn finite3(
    file: &str,
    el: &Element<'_>,
    field: &'static str,
    v: &[f64; 3],
) -> Result<Vector3<f64>> {
    if let Some(&value) = v.iter().find(|x| !x.is_finite()) {
        return Err(el.non_finite(file, field, value));
    }
    Ok(Vector3::from(*v))
}

fn joint_origin(file: &str, el: &Element<'_>, j: &urdf_rs::Joint) -> Result<Pose> {
    let xyz = finite3(file, el, "origin xyz", &j.origin.xyz)?;
    let rpy = finite3(file, el, "origin rpy", &j.origin.rpy)?;
    Ok(Pose::from_parts(
        Translation3::from(xyz),
        Rotation3::from_euler_angles(rpy.x, rpy.y, rpy.z),
    ))
}

fn limits(
    file: &str,
    el: &Element<'_>,
    kind: JointKind,
    l: &urdf_rs::JointLimit,
) -> Result<Limits> {
    for (field, value) in [
        ("limit lower", l.lower),
        ("limit upper", l.upper),
        ("limit velocity", l.velocity),
    ] {
        if value.is_nan() {
            return Err(el.non_finite(file, field, value));
        }
    }
    let bad = |reason: String| Error::BadLimits {
        file: file.to_string(),
        joint: el.name.clone(),
        reason,
        line: el.line,
    };
    if l.velocity < 0.0 {
        return Err(bad(format!(
            "limit velocity is negative ({}); a speed limit is >= 0 (0: none)",
            l.velocity
        )));
    }
    if kind != JointKind::Continuous && l.lower > l.upper {
        return Err(bad(format!(
            "limit lower ({}) is above limit upper ({})",
            l.lower, l.upper
        )));
    }
    // velocity="0" (or none given): real URDFs use it for "no limit".
    let velocity = if l.velocity > 0.0 {
        l.velocity
    } else {
        f64::INFINITY
    };
    Ok(match kind {
        JointKind::Continuous => Limits {
            velocity,
            ..Limits::NONE
        },
        _ => Limits {
            lower: l.lower,
            upper: l.upper,
            velocity,
            acceleration: f64::INFINITY,
        },
    })
}
