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
pub use solid::{Collider, Solid, Triangles};

use crate::error::{Error, Result};
use crate::qp::Row;
use crate::structure::Structure;
use nalgebra::Vector3;
use parry3d_f64::math::Pose as PPose;
use parry3d_f64::query;
use std::collections::HashSet;
use std::path::Path;

/// Two solids as parry sees them: each one's pose and shape.
type Solids<'a> = (
    (&'a PPose, &'a parry3d_f64::shape::SharedShape),
    (&'a PPose, &'a parry3d_f64::shape::SharedShape),
);

/// A parry vector as nalgebra's.
fn vector(p: parry3d_f64::math::Vector) -> Vector3<f64> {
    Vector3::new(p.x, p.y, p.z)
}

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

/// How near a robot's parts are at one configuration: how many pairs (of
/// links, and of a link and an obstacle) are nearer than a distance, and
/// the nearest of them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Clearance {
    /// The pairs nearer than the distance asked for.
    pub near: usize,
    /// The nearest of them (its distance negative in penetration).
    pub nearest: Option<Proximity>,
}

/// One velocity damper row on the links' own twists (see
/// [`Geometry::obstacle_rows`], [`Geometry::pair_rows`]): `cᵀ V_a ≥ b`
/// against an obstacle, `cᵀ V_a + c_bᵀ V_b ≥ b` between two links.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkRow {
    /// The point it is at: `a` a link, `b` an obstacle or a link.
    pub proximity: Proximity,
    /// Link `a`'s part, `−[p_a × n; n]`, angular first, world frame.
    pub c: nalgebra::Vector6<f64>,
    /// Link `b`'s part, `[p_b × n; n]` (none for an obstacle).
    pub c_b: Option<nalgebra::Vector6<f64>>,
    /// `−ξ (d − d_s) / (d_i − d_s)`.
    pub b: f64,
}

/// The velocity damper (ALGORITHM.md §12; Faverjon and Tournassoud, in
/// mc_rtc's form): a pair nearer than `influence` gets the row
/// `ḋ ≥ −ξ (d − security) / (influence − security)`, `ḋ = nᵀ (v_b(p_b) −
/// v_a(p_a))` at the witness points: it may approach at up to `ξ` at the
/// influence distance, not at all at the security distance, and nearer
/// than that (in penetration too) it must move apart.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Damper {
    /// `d_i` (m): pairs nearer than this get a row.
    pub influence: f64,
    /// `d_s` (m): the distance the row keeps, `0 ≤ d_s < d_i`.
    pub security: f64,
    /// `ξ` (m/s): the approach speed allowed at `d_i`.
    pub xi: f64,
}

impl Default for Damper {
    /// mc_rtc's distances (`iDist` 0.1 m, `sDist` 0.05 m) and its damping
    /// offset, 0.1 m/s, as a fixed `ξ` (mc_rtc's automatic damping, set
    /// from the pair's speed as it enters, is not dpik's).
    fn default() -> Damper {
        Damper {
            influence: 0.1,
            security: 0.05,
            xi: 0.1,
        }
    }
}

impl Damper {
    /// Checks the numbers: finite, `0 ≤ d_s < d_i`, `ξ > 0`.
    pub fn checked(self) -> Result<Damper> {
        let Damper {
            influence,
            security,
            xi,
        } = self;
        if !(influence.is_finite() && security.is_finite() && xi.is_finite())
            || security < 0.0
            || security >= influence
            || xi <= 0.0
        {
            return Err(Error::Pairs {
                file: "<damper>".into(),
                message: format!(
                    "influence {influence} m, security {security} m, ξ {xi} m/s: they must be finite, \
                     0 ≤ security < influence and ξ > 0"
                ),
            });
        }
        Ok(self)
    }

    /// The row's bound `−ξ (d − d_s) / (d_i − d_s)` at distance `d`.
    pub fn bound(&self, d: f64) -> f64 {
        -self.xi * (d - self.security) / (self.influence - self.security)
    }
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

    /// Every pair of parts checked: the self-collision pairs (in
    /// [`Geometry::pairs`]' order), then each link with solids against each
    /// obstacle.
    fn part_pairs(&self) -> impl Iterator<Item = (Part, Part)> + '_ {
        let links = (0..self.links.len()).filter(|&l| !self.links[l].is_empty());
        let obstacles = self.scene.obstacles().len();
        (self
            .pairs
            .iter()
            .map(|&(a, b)| (Part::Link(a), Part::Link(b))))
        .chain(
            links
                .flat_map(move |a| (0..obstacles).map(move |o| (Part::Link(a), Part::Obstacle(o)))),
        )
    }

    /// A part's solids.
    fn solids(&self, part: Part) -> &[Collider] {
        match part {
            Part::Link(l) => self.colliders(l),
            Part::Obstacle(o) => std::slice::from_ref(&self.scene.obstacles()[o].collider),
        }
    }

    /// Every pair of [`Geometry::part_pairs`] at `q`, as
    /// [`Geometry::each_placed_pair`] hands them. Returns the bodies' world
    /// poses at `q` (for their Jacobians).
    fn each_solid_pair(
        &self,
        structure: &Structure,
        q: &[f64],
        within: f64,
        each: impl FnMut(Part, Part, Solids<'_>, bool),
    ) -> Result<Vec<nalgebra::Isometry3<f64>>> {
        let links = structure.links();
        if links.len() != self.names.len()
            || links.iter().zip(&self.names).any(|(l, n)| &l.name != n)
        {
            return Err(Error::Pairs {
                file: "<query>".to_string(),
                message: format!(
                    "this geometry is of a robot with {} links, asked about '{}' with {}",
                    self.names.len(),
                    structure.name(),
                    links.len()
                ),
            });
        }
        structure.check_positions(q)?;
        let bodies = structure.body_poses(q);
        let poses: Vec<_> = structure
            .link_poses(&bodies)
            .into_iter()
            .map(Some)
            .collect();
        self.each_placed_pair(&poses, self.part_pairs(), within, each);
        Ok(bodies)
    }

    /// Each solid pair of the pairs of parts `pairs` whose bounding boxes
    /// come within `within` of each other, the links at the world poses
    /// `frames` (one per link; a pair with a link of none is skipped),
    /// handed to `each` as parry shapes and poses, half-space first (parry
    /// 0.31 measures a solid against a half-space from the wrong side when
    /// the solid is asked first) with `true` where that swapped them.
    fn each_placed_pair(
        &self,
        frames: &[Option<dpik_core::Pose>],
        pairs: impl Iterator<Item = (Part, Part)>,
        within: f64,
        mut each: impl FnMut(Part, Part, Solids<'_>, bool),
    ) {
        use parry3d_f64::bounding_volume::BoundingVolume;
        // Each solid's parry pose and bounding box, once.
        let boxed = |c: &Collider, frame: &dpik_core::Pose| {
            let p = c.placed(frame);
            let aabb = c.parry().compute_aabb(&p).loosened(within / 2.0);
            (p, aabb)
        };
        let links: Vec<Vec<_>> = (self.links.iter().zip(frames))
            .map(|(cs, f)| match f {
                Some(f) => cs.iter().map(|c| boxed(c, f)).collect(),
                None => Vec::new(),
            })
            .collect();
        let world = dpik_core::Pose::identity();
        let obstacles: Vec<_> = (self.scene.obstacles().iter())
            .map(|o| boxed(&o.collider, &world))
            .collect();
        let of = |part: Part| match part {
            Part::Link(l) => links.get(l).map_or(&[][..], |v| &v[..]),
            Part::Obstacle(o) => std::slice::from_ref(&obstacles[o]),
        };
        for (a, b) in pairs {
            for (x, (px, ax)) in self.solids(a).iter().zip(of(a)) {
                for (y, (py, ay)) in self.solids(b).iter().zip(of(b)) {
                    // Boxes apart by more than `within` along an axis: the
                    // solids are too.
                    if !ax.intersects(ay) {
                        continue;
                    }
                    if matches!(y.solid, Solid::HalfSpace { .. }) {
                        each(a, b, ((py, y.parry()), (px, x.parry())), true);
                    } else {
                        each(a, b, ((px, x.parry()), (py, y.parry())), false);
                    }
                }
            }
        }
    }

    /// The points of the contact manifolds of a solid pair of parts `a`,
    /// `b` nearer than `influence`, added to `out` (`manifolds`: parry's
    /// scratch): each with its distance, witness points and the normal from
    /// `a` towards `b`, world frame.
    fn manifold_points(
        a: Part,
        b: Part,
        ((p1, g1), (p2, g2)): Solids<'_>,
        swapped: bool,
        influence: f64,
        manifolds: &mut Vec<parry3d_f64::query::ContactManifold<(), ()>>,
        out: &mut Vec<Proximity>,
    ) {
        use parry3d_f64::query::{DefaultQueryDispatcher, PersistentQueryDispatcher};
        manifolds.clear();
        let pos12 = p1.inv_mul(p2);
        if DefaultQueryDispatcher
            .contact_manifolds(&pos12, &**g1, &**g2, influence, manifolds, &mut None)
            .is_err()
        {
            return;
        }
        for m in manifolds.iter() {
            let n1 = vector(p1.rotation * m.local_n1);
            for c in m.points.iter().filter(|c| c.dist < influence) {
                let w1 = vector(p1.transform_point(c.local_p1));
                let w2 = vector(p2.transform_point(c.local_p2));
                let (point_a, point_b, normal) = if swapped { (w2, w1, -n1) } else { (w1, w2, n1) };
                out.push(Proximity {
                    a,
                    b,
                    distance: c.dist,
                    point_a,
                    point_b,
                    normal,
                });
            }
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
        let mut out: Vec<Proximity> = Vec::new();
        self.each_solid_pair(
            structure,
            q,
            within,
            |a, b, ((p1, g1), (p2, g2)), swapped| {
                let Ok(Some(c)) = query::contact(p1, &**g1, p2, &**g2, within) else {
                    return;
                };
                let c = if swapped { c.flipped() } else { c };
                let found = Proximity {
                    a,
                    b,
                    distance: c.dist,
                    point_a: vector(c.point1),
                    point_b: vector(c.point2),
                    normal: vector(c.normal1),
                };
                match out.last_mut() {
                    Some(last) if last.a == a && last.b == b => {
                        if found.distance < last.distance {
                            *last = found;
                        }
                    }
                    _ => out.push(found),
                }
            },
        )?;
        Ok(out)
    }

    /// The pairs nearer than `within` (m, ≥ 0) at positions `q`, and the
    /// nearest ([`Geometry::proximities`], counted).
    pub fn clearance(&self, structure: &Structure, q: &[f64], within: f64) -> Result<Clearance> {
        let found = self.proximities(structure, q, within)?;
        let nearest = found
            .iter()
            .min_by(|x, y| x.distance.total_cmp(&y.distance))
            .copied();
        Ok(Clearance {
            near: found.len(),
            nearest,
        })
    }

    /// The velocity damper's rows at `q` (see [`Damper`]): for every pair
    /// nearer than `d_i`, one `aᵀ q̇ ≥ b` at each point of the contact
    /// manifold of each of their solids' pairs within `d_i` (two solids'
    /// faces that meet flat give several points, so that turning one face
    /// cannot bring its far corner in unseen), with the point's distance,
    /// witness points and normal; `a = (J_b(p_b) − J_a(p_a))ᵀ n` from the
    /// linear rows of the links' point Jacobians (an obstacle does not move).
    pub fn damper_rows(
        &self,
        structure: &Structure,
        q: &[f64],
        damper: &Damper,
    ) -> Result<Vec<(Proximity, Row)>> {
        let damper = damper.checked()?;
        let mut points = Vec::new();
        let mut manifolds = Vec::new();
        let bodies =
            self.each_solid_pair(structure, q, damper.influence, |a, b, solids, swapped| {
                let d = damper.influence;
                Self::manifold_points(a, b, solids, swapped, d, &mut manifolds, &mut points);
            })?;
        // The point Jacobians from the traversal's forward kinematics.
        let links = structure.links();
        Ok(points
            .into_iter()
            .map(|p| {
                let velocity = |part: Part, at: &Vector3<f64>| match part {
                    Part::Link(l) => {
                        let j = structure.jacobian_of(&bodies, links[l].body, at);
                        j.rows(3, 3).transpose() * p.normal
                    }
                    Part::Obstacle(_) => nalgebra::DVector::zeros(structure.dof()),
                };
                let a = velocity(p.b, &p.point_b) - velocity(p.a, &p.point_a);
                let b = damper.bound(p.distance);
                (p, Row { a, b })
            })
            .collect())
    }

    /// The velocity damper's rows of link `link` against the scene's
    /// obstacles, from the link's world pose `pose` alone — what the link's
    /// PCU computes (ALGORITHM.md §12): for every point of [`Geometry::damper_rows`]
    /// between the link and an obstacle, `cᵀ V ≥ b` on the link's spatial
    /// twist `V = [ω; v]` (world frame, referred to the world origin, as
    /// the PCUs carry it), `c = −[p × n; n]` at the link's witness point
    /// `p` with the normal `n` from the link towards the obstacle: `ḋ = cᵀ
    /// V`. The same rows as [`Geometry::damper_rows`]' with `a = Jᵀ c`.
    pub fn obstacle_rows(
        &self,
        link: usize,
        pose: &dpik_core::Pose,
        damper: &Damper,
    ) -> Result<Vec<LinkRow>> {
        let obstacles = 0..self.scene.obstacles().len();
        let pairs = obstacles.map(|o| (Part::Link(link), Part::Obstacle(o)));
        self.rows_of(&[(link, pose)], pairs, damper)
    }

    /// The velocity damper's rows of the self-collision pair of links `a`
    /// and `b` (`a < b`, one of [`Geometry::pairs`]) from their world poses
    /// alone — what the pair's common ancestor computes from the poses
    /// carried up both paths (ALGORITHM.md §12): `c_aᵀ V_a + c_bᵀ V_b ≥ b`
    /// on the links' spatial twists, `c_a = −[p_a × n; n]`, `c_b = [p_b ×
    /// n; n]` ([`LinkRow::c`], [`LinkRow::c_b`]). A pair that is not one
    /// of the geometry's has none.
    pub fn pair_rows(
        &self,
        (a, pose_a): (usize, &dpik_core::Pose),
        (b, pose_b): (usize, &dpik_core::Pose),
        damper: &Damper,
    ) -> Result<Vec<LinkRow>> {
        let pair = self
            .pairs
            .contains(&(a, b))
            .then_some((Part::Link(a), Part::Link(b)));
        self.rows_of(&[(a, pose_a), (b, pose_b)], pair.into_iter(), damper)
    }

    /// The rows of `pairs` with the links `placed` at their world poses.
    fn rows_of(
        &self,
        placed: &[(usize, &dpik_core::Pose)],
        pairs: impl Iterator<Item = (Part, Part)>,
        damper: &Damper,
    ) -> Result<Vec<LinkRow>> {
        let damper = damper.checked()?;
        let mut frames = vec![None; self.links.len()];
        for &(link, pose) in placed {
            let Some(slot) = frames.get_mut(link) else {
                return Err(Error::Pairs {
                    file: "<query>".to_string(),
                    message: format!(
                        "link {link} does not exist: this geometry has {} links",
                        self.links.len()
                    ),
                });
            };
            *slot = Some(*pose);
        }
        let (mut points, mut manifolds) = (Vec::new(), Vec::new());
        self.each_placed_pair(&frames, pairs, damper.influence, |a, b, solids, swapped| {
            let d = damper.influence;
            Self::manifold_points(a, b, solids, swapped, d, &mut manifolds, &mut points);
        });
        let moment = |at: &Vector3<f64>, n: &Vector3<f64>| {
            let w = at.cross(n);
            nalgebra::Vector6::new(w.x, w.y, w.z, n.x, n.y, n.z)
        };
        Ok(points
            .into_iter()
            .map(|p| LinkRow {
                proximity: p,
                c: -moment(&p.point_a, &p.normal),
                c_b: matches!(p.b, Part::Link(_)).then(|| moment(&p.point_b, &p.normal)),
                b: damper.bound(p.distance),
            })
            .collect())
    }
}
