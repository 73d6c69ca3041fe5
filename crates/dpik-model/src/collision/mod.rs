//! Collision geometry (ALGORITHM.md §12): the links' URDF `<collision>`
//! shapes (boxes, spheres, cylinders, capsules; meshes as their convex
//! hulls), a [`Scene`] of fixed obstacles, the self-collision pairs, and
//! the distances, witness points and normals between them, by parry3d.
//!
//! A link's solids are in its frame; an obstacle's in the world frame (the
//! root link's). Distances are in metres, negative in penetration (the
//! depth).

mod mesh;
mod scene;
mod solid;
mod urdf;

pub use scene::{Obstacle, Scene};
pub use solid::{Collider, Solid};

use crate::error::{Error, Result};
use crate::structure::Structure;
use nalgebra::Vector3;
use parry3d_f64::query;
use std::collections::HashSet;
use std::path::Path;

/// One side of a proximity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Part {
    /// A link, by its index in [`Structure::links`].
    Link(usize),
    /// An obstacle, by its index in [`Scene::obstacles`].
    Obstacle(usize),
}

/// Two parts within the distance asked for: the nearest of their solids.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    /// The first part (always a link).
    pub a: Part,
    /// The second part (a link further in the structure's order, or an
    /// obstacle).
    pub b: Part,
    /// Their distance (m); negative: the depth of their penetration.
    pub distance: f64,
    /// The point of `a` nearest `b` (world frame, m).
    pub point_a: Vector3<f64>,
    /// The point of `b` nearest `a` (world frame, m).
    pub point_b: Vector3<f64>,
    /// The unit normal from `a` towards `b` (world frame).
    pub normal: Vector3<f64>,
}

/// A robot's collision geometry, its self-collision pairs and a scene.
#[derive(Clone, Debug)]
pub struct Geometry {
    names: Vec<String>,
    links: Vec<Vec<Collider>>,
    /// Link pairs checked against each other, `(a, b)` with `a < b`.
    pairs: Vec<(usize, usize)>,
    scene: Scene,
}

impl Geometry {
    /// The collision geometry of `structure`'s URDF, meshes found from the
    /// file it was read from ([`Structure::file`]); self-collision pairs:
    /// every two links with solids that are neither on one body nor on
    /// bodies joined by one joint (they cannot move relative to each other,
    /// or touch by design); no obstacles.
    pub fn from_structure(structure: &Structure) -> Result<Geometry> {
        let links = urdf::colliders(structure)?;
        let names = structure.links().iter().map(|l| l.name.clone()).collect();
        let mut g = Geometry {
            names,
            links,
            pairs: Vec::new(),
            scene: Scene::new(),
        };
        let body: Vec<usize> = structure.links().iter().map(|l| l.body).collect();
        let adjacent = |a: usize, b: usize| {
            let (x, y) = (body[a], body[b]);
            x == y || structure.parent_body(x) == Some(y) || structure.parent_body(y) == Some(x)
        };
        for a in 0..g.links.len() {
            for b in a + 1..g.links.len() {
                if !g.links[a].is_empty() && !g.links[b].is_empty() && !adjacent(a, b) {
                    g.pairs.push((a, b));
                }
            }
        }
        Ok(g)
    }

    /// Leaves out the pairs an SRDF file's `<disable_collisions link1 link2>`
    /// name (MoveIt's); fails on a link the robot does not have.
    pub fn without_srdf_file(self, path: impl AsRef<Path>) -> Result<Geometry> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let xml = crate::xml::read_text(path).map_err(|e| Error::Pairs {
            file: file.clone(),
            message: format!("cannot read the SRDF: {e}"),
        })?;
        self.without_srdf(&xml, &file)
    }

    /// [`Geometry::without_srdf_file`] for SRDF text read from `file`.
    pub fn without_srdf(mut self, xml: &str, file: &str) -> Result<Geometry> {
        let doc = crate::xml::document(xml, file)?;
        let mut off = HashSet::new();
        for d in doc
            .root_element()
            .children()
            .filter(|n| n.has_tag_name("disable_collisions"))
        {
            let line = doc.text_pos_at(d.range().start).row;
            let link = |attr: &str| {
                let name = d.attribute(attr).unwrap_or_default();
                self.link_index(name).ok_or_else(|| Error::Pairs {
                    file: file.to_string(),
                    message: format!(
                        "line {line}: <disable_collisions {attr}=\"{name}\">: the robot has no link '{name}'"
                    ),
                })
            };
            let (a, b) = (link("link1")?, link("link2")?);
            off.insert((a.min(b), a.max(b)));
        }
        self.pairs.retain(|p| !off.contains(p));
        Ok(self)
    }

    /// Checks exactly these link pairs (by name) against each other,
    /// instead of the default; fails on a link the robot does not have, one
    /// without collision geometry, or a link paired with itself.
    pub fn with_pairs(mut self, pairs: &[(&str, &str)]) -> Result<Geometry> {
        let mut out = Vec::new();
        for &(x, y) in pairs {
            let fail = |message: String| Error::Pairs {
                file: "<list>".to_string(),
                message: format!("('{x}', '{y}'): {message}"),
            };
            let index = |n: &str| {
                let i = self
                    .link_index(n)
                    .ok_or_else(|| fail(format!("the robot has no link '{n}'")))?;
                if self.links[i].is_empty() {
                    return Err(fail(format!("link '{n}' has no collision geometry")));
                }
                Ok(i)
            };
            let (a, b) = (index(x)?, index(y)?);
            if a == b {
                return Err(fail("a link paired with itself".into()));
            }
            let p = (a.min(b), a.max(b));
            if !out.contains(&p) {
                out.push(p);
            }
        }
        self.pairs = out;
        Ok(self)
    }

    /// The same geometry among `scene`'s obstacles (replacing any scene).
    pub fn with_scene(mut self, scene: Scene) -> Geometry {
        self.scene = scene;
        self
    }

    fn link_index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Link `i`'s solids ([`Structure::links`]' order).
    pub fn colliders(&self, link: usize) -> &[Collider] {
        self.links.get(link).map_or(&[], Vec::as_slice)
    }

    /// The self-collision pairs, by link index.
    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The name of a part: its link's or its obstacle's.
    pub fn name(&self, part: Part) -> &str {
        match part {
            Part::Link(i) => self.names.get(i).map_or("", String::as_str),
            Part::Obstacle(i) => self
                .scene
                .obstacles()
                .get(i)
                .map_or("", |o| o.name.as_str()),
        }
    }

    /// Every self-collision pair and every link–obstacle pair nearer than
    /// `within` (m, ≥ 0) at positions `q`: the nearest of their solids,
    /// pairs first (in [`Geometry::pairs`]' order), then obstacles (by
    /// link, then obstacle).
    pub fn proximities(
        &self,
        structure: &Structure,
        q: &[f64],
        within: f64,
    ) -> Result<Vec<Proximity>> {
        if !(within.is_finite() && within >= 0.0) {
            return Err(Error::Pairs {
                file: "<query>".to_string(),
                message: format!("distance {within} m is not finite and ≥ 0"),
            });
        }
        let poses = structure.forward_kinematics(q)?;
        let mut out = Vec::new();
        let nearest = |a: Part,
                       b: Part,
                       xs: &[Collider],
                       fa: &dpik_core::Pose,
                       ys: &[Collider],
                       fb: &dpik_core::Pose| {
            let mut best: Option<Proximity> = None;
            for x in xs {
                let px = x.placed(fa);
                for y in ys {
                    let py = y.placed(fb);
                    // parry measures every pair of convex solids dpik
                    // builds (half-spaces only ever meet a link's solid,
                    // and are asked first: parry 0.31's solid–half-space
                    // order measures the half-space from the wrong side).
                    let c = if matches!(y.solid, Solid::HalfSpace { .. }) {
                        query::contact(&py, &**y.parry(), &px, &**x.parry(), within)
                            .map(|c| c.map(|c| c.flipped()))
                    } else {
                        query::contact(&px, &**x.parry(), &py, &**y.parry(), within)
                    };
                    let Ok(Some(c)) = c else {
                        continue;
                    };
                    if best.is_none_or(|b| c.dist < b.distance) {
                        let v = |p: parry3d_f64::math::Vector| Vector3::new(p.x, p.y, p.z);
                        best = Some(Proximity {
                            a,
                            b,
                            distance: c.dist,
                            point_a: v(c.point1),
                            point_b: v(c.point2),
                            normal: v(c.normal1),
                        });
                    }
                }
            }
            best
        };
        for &(a, b) in &self.pairs {
            out.extend(nearest(
                Part::Link(a),
                Part::Link(b),
                &self.links[a],
                &poses[a],
                &self.links[b],
                &poses[b],
            ));
        }
        let world = dpik_core::Pose::identity();
        for (a, xs) in self.links.iter().enumerate().filter(|(_, x)| !x.is_empty()) {
            for (o, obstacle) in self.scene.obstacles().iter().enumerate() {
                out.extend(nearest(
                    Part::Link(a),
                    Part::Obstacle(o),
                    xs,
                    &poses[a],
                    std::slice::from_ref(&obstacle.collider),
                    &world,
                ));
            }
        }
        Ok(out)
    }
}
