//! The links' `<collision>` elements of a URDF, read strictly: a shape
//! that cannot be used is an error naming the link, the line and the value.

use super::mesh;
use super::solid::{Collider, Solid};
use crate::error::{Error, Result};
use crate::structure::Structure;
use dpik_core::Pose;
use nalgebra::{Rotation3, Translation3, Vector3};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

/// A mesh file and its scale (the bits of each factor).
type MeshKey = (PathBuf, [u64; 3]);

/// Each link's colliders (the structure's link order), from the URDF the
/// structure was read from; meshes resolved from its file's folder.
pub(super) fn colliders(structure: &Structure) -> Result<Vec<Vec<Collider>>> {
    let file = structure
        .file()
        .map_or_else(|| "<string>".to_string(), |p| p.display().to_string());
    let xml = structure.urdf();
    let doc = crate::xml::document(xml, &file)?;
    let index: HashMap<&str, usize> = structure
        .links()
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();
    let mut out = vec![Vec::new(); structure.links().len()];
    // A mesh read once however many links use it.
    let mut hulls: HashMap<MeshKey, Arc<[[f64; 3]]>> = HashMap::new();
    for link in doc
        .root_element()
        .children()
        .filter(|n| n.has_tag_name("link"))
    {
        let name = link.attribute("name").unwrap_or_default();
        let Some(&i) = index.get(name) else { continue };
        for c in link.children().filter(|n| n.has_tag_name("collision")) {
            let line = doc.text_pos_at(c.range().start).row;
            let fail = |message: String| Error::Collision {
                file: file.clone(),
                link: name.to_string(),
                message: format!("line {line}: {message}"),
            };
            let origin = match c.children().find(|n| n.has_tag_name("origin")) {
                Some(o) => pose(&o).map_err(fail)?,
                None => Pose::identity(),
            };
            let geometry = c
                .children()
                .find(|n| n.has_tag_name("geometry"))
                .ok_or_else(|| fail("<collision> without <geometry>".into()))?;
            let g = geometry
                .children()
                .find(|n| n.is_element())
                .ok_or_else(|| fail("<geometry> without a shape".into()))?;
            let solid = match g.tag_name().name() {
                "box" => Solid::Box {
                    size: numbers(&g, "size").map_err(fail)?,
                },
                "sphere" => Solid::Sphere {
                    radius: number(&g, "radius").map_err(fail)?,
                },
                "cylinder" => Solid::Cylinder {
                    radius: number(&g, "radius").map_err(fail)?,
                    length: number(&g, "length").map_err(fail)?,
                },
                "capsule" => Solid::Capsule {
                    radius: number(&g, "radius").map_err(fail)?,
                    length: number(&g, "length").map_err(fail)?,
                },
                "mesh" => {
                    let filename = g
                        .attribute("filename")
                        .ok_or_else(|| fail("<mesh> without a filename".into()))?;
                    let scale = match g.attribute("scale") {
                        Some(_) => numbers(&g, "scale").map_err(fail)?,
                        None => [1.0; 3],
                    };
                    let path = mesh::resolve(filename, structure.file()).map_err(fail)?;
                    let key = (path.clone(), scale.map(f64::to_bits));
                    let points = match hulls.get(&key) {
                        Some(p) => p.clone(),
                        None => {
                            let p: Arc<[[f64; 3]]> =
                                mesh::vertices(&path, scale).map_err(fail)?.into();
                            hulls.insert(key, p.clone());
                            p
                        }
                    };
                    Solid::Convex { points, file: path }
                }
                other => return Err(fail(format!("<{other}> is not a URDF collision shape"))),
            };
            out[i].push(Collider::new(origin, solid).map_err(fail)?);
        }
    }
    Ok(out)
}

/// An `<origin xyz rpy>` (m, rad).
pub(super) fn pose(o: &roxmltree::Node<'_, '_>) -> std::result::Result<Pose, String> {
    let xyz = match o.attribute("xyz") {
        Some(_) => numbers(o, "xyz")?,
        None => [0.0; 3],
    };
    let rpy = match o.attribute("rpy") {
        Some(_) => numbers(o, "rpy")?,
        None => [0.0; 3],
    };
    Ok(Pose::from_parts(
        Translation3::from(Vector3::from(xyz)),
        Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

/// Three finite numbers in attribute `name`.
fn numbers(n: &roxmltree::Node<'_, '_>, name: &str) -> std::result::Result<[f64; 3], String> {
    let text = n.attribute(name).unwrap_or_default();
    let v: Option<Vec<f64>> = text
        .split_whitespace()
        .map(|x| x.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect();
    v.and_then(|v| v.try_into().ok()).ok_or_else(|| {
        format!(
            "<{}> {name}=\"{text}\" is not three finite numbers",
            n.tag_name().name()
        )
    })
}

/// One finite number in attribute `name`.
fn number(n: &roxmltree::Node<'_, '_>, name: &str) -> std::result::Result<f64, String> {
    let text = n.attribute(name).unwrap_or_default();
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| {
            format!(
                "<{}> {name}=\"{text}\" is not a finite number",
                n.tag_name().name()
            )
        })
}
