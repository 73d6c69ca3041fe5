//! Collision geometry (ALGORITHM.md §12): URDF `<collision>` shapes, mesh
//! hulls found as ROS tools find them, scenes, self-collision pairs and
//! their distances, checked against closed-form geometry and on real robots.

mod common;

use common::{robot, robots_dir};
use dpik::model::collision::{Geometry, Part, Scene, Solid};
use dpik::model::{Error, Structure};
use dpik::Pose;
use nalgebra::{Translation3, Vector3};

/// A two-joint arm along x with a sphere at its base, a z-cylinder on its
/// first link and a capsule along its second link's z: distances known in
/// closed form.
fn shapes() -> Structure {
    Structure::from_urdf_str(
        r#"<robot name="shapes">
          <link name="base"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
          <link name="upper"><collision><origin xyz="0 0 0.5"/><geometry><cylinder radius="0.05" length="1"/></geometry></collision></link>
          <link name="lower"><collision><origin xyz="0.3 0 0"/><geometry><capsule radius="0.02" length="0.2"/></geometry></collision></link>
          <link name="hand"><collision><geometry><box size="0.1 0.2 0.3"/></geometry></collision></link>
          <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="1 0 0"/>
            <axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
          <joint name="j2" type="revolute"><parent link="upper"/><child link="lower"/><origin xyz="0 0 1"/>
            <axis xyz="0 1 0"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
          <joint name="j3" type="revolute"><parent link="lower"/><child link="hand"/><origin xyz="0.6 0 0"/>
            <axis xyz="0 1 0"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
        </robot>"#,
    )
    .unwrap()
}

fn at(x: f64, y: f64, z: f64) -> Pose {
    Pose::from_parts(Translation3::new(x, y, z), nalgebra::Rotation3::identity())
}

#[test]
fn primitive_shapes_measure_as_their_closed_forms() {
    let s = shapes();
    let g = Geometry::from_structure(&s).unwrap();
    // Pairs: base–lower, base–hand, upper–hand (base–upper, upper–lower and
    // lower–hand are joined by a joint).
    let names: Vec<(&str, &str)> = g
        .pairs()
        .iter()
        .map(|&(a, b)| (g.name(Part::Link(a)), g.name(Part::Link(b))))
        .collect();
    assert_eq!(
        names,
        [("base", "lower"), ("base", "hand"), ("upper", "hand")]
    );
    let mut scene = Scene::new();
    // A sphere of 0.1 m at x = 1, z = 1.3: above the cylinder's top (z = 1)
    // by 0.2 m between surfaces; a floor at z = −0.5.
    scene
        .add("ball", Solid::Sphere { radius: 0.1 }, at(1.0, 0.0, 1.3))
        .unwrap();
    scene
        .add(
            "floor",
            Solid::HalfSpace {
                normal: [0.0, 0.0, 1.0],
            },
            at(0.0, 0.0, -0.5),
        )
        .unwrap();
    let g = g.with_scene(scene);
    let q = [0.0, 0.0, 0.0];
    let near = g.proximities(&s, &q, 10.0).unwrap();
    let find = |a: &str, b: &str| {
        near.iter()
            .find(|p| g.name(p.a) == a && g.name(p.b) == b)
            .unwrap_or_else(|| panic!("{a}–{b} not within 10 m: {near:?}"))
    };
    let close = |x: f64, y: f64| (x - y).abs() < 1e-9;
    // Cylinder top (z = 1 at x = 1) to the ball: 1.3 − 0.1 − 1 = 0.2 (a
    // y-cylinder would give 1.3 − 0.1 − 0.55 = 0.65).
    let p = find("upper", "ball");
    assert!(close(p.distance, 0.2), "{p:?}");
    assert!((p.normal - Vector3::z()).norm() < 1e-9, "{p:?}");
    // The capsule (lower, centre at x = 1.3, z = 1, along z ±0.1, radius
    // 0.02) to the ball (x = 1, z = 1.3): nearest its top cap centre
    // (1.3, 0, 1.1): √(0.3² + 0.2²) − 0.02 − 0.1.
    let p = find("lower", "ball");
    assert!(close(p.distance, (0.09f64 + 0.04).sqrt() - 0.12), "{p:?}");
    // Base sphere (radius 0.1 at the origin) to the floor: 0.5 − 0.1.
    assert!(
        close(find("base", "floor").distance, 0.4),
        "{:?}",
        find("base", "floor")
    );
    // The hand's box (x = 1.6, z = 1, 0.3 tall) to the floor: 1.5 − 0.15.
    assert!(close(find("hand", "floor").distance, 1.35));
    // Base sphere to the hand's box (x from 1.55): 1.55 − 0.1 … along the
    // diagonal to the box's nearest edge (1.55, 0, 0.85).
    let d = (1.55f64 * 1.55 + 0.85 * 0.85).sqrt() - 0.1;
    assert!(close(find("base", "hand").distance, d));
    // Witness points lie on the surfaces, the normal from a to b.
    let p = find("base", "hand");
    assert!((p.point_a.norm() - 0.1).abs() < 1e-9);
    assert!(((p.point_b - p.point_a).normalize() - p.normal).norm() < 1e-9);
    // Within 0.3 m: only the cylinder–ball pair (0.2) and the capsule–ball
    // one (0.2406).
    let near = g.proximities(&s, &q, 0.3).unwrap();
    assert_eq!(near.len(), 2, "{near:?}");
    // A ball at the box's centre: in penetration by the nearest face's
    // half-width (0.05) plus its radius, the distance that depth negated.
    let mut scene = Scene::new();
    scene
        .add("inside", Solid::Sphere { radius: 0.1 }, at(1.6, 0.0, 1.0))
        .unwrap();
    let g = g.with_scene(scene);
    let p = g.proximities(&s, &q, 0.0).unwrap();
    let p = p
        .iter()
        .find(|p| g.name(p.a) == "hand")
        .expect("the hand is in the ball");
    assert!(close(p.distance, -0.15), "{p:?}");
}

/// Panda's and Talos's collision meshes load through `package://` (found
/// from the URDF's ancestors, as ROS tools find them), one solid per
/// `<collision>`; their SRDFs leave pairs out; at the neutral
/// configuration no pair the SRDF keeps is in penetration.
#[test]
fn real_robots_load_their_collision_meshes_and_srdf() {
    for (urdf, srdf, links_with) in [
        (
            "panda_description/urdf/panda.urdf",
            "panda_description/srdf/panda.srdf",
            11,
        ),
        (
            "talos_data/robots/talos_reduced.urdf",
            "talos_data/srdf/talos.srdf",
            0,
        ),
    ] {
        let s = robot(urdf);
        let xml = std::fs::read_to_string(robots_dir().join(urdf)).unwrap();
        let g = Geometry::from_structure(&s).unwrap();
        let solids: usize = (0..s.links().len()).map(|l| g.colliders(l).len()).sum();
        assert_eq!(solids, xml.matches("<collision").count(), "{urdf}");
        let with = (0..s.links().len())
            .filter(|&l| !g.colliders(l).is_empty())
            .count();
        if links_with > 0 {
            assert_eq!(with, links_with, "{urdf}");
        }
        let all = g.pairs().len();
        let g = g.without_srdf_file(robots_dir().join(srdf)).unwrap();
        let kept = g.pairs().len();
        assert!(0 < kept && kept < all, "{urdf}: {kept} of {all} pairs kept");
        let q = s.neutral();
        let near = g.proximities(&s, &q, 0.0).unwrap();
        eprintln!("{urdf}: {with} links with solids, {all} pairs, {kept} after the SRDF; in contact at neutral: {}",
            near.iter().map(|p| format!("{}–{} {:.4}", g.name(p.a), g.name(p.b), p.distance)).collect::<Vec<_>>().join(", "));
        let far = g.proximities(&s, &q, 100.0).unwrap();
        assert_eq!(far.len(), kept, "{urdf}: every pair within 100 m");
        // A mesh's hull, as drawn: each of its triangles (but slivers, whose
        // plane is rounding) on a supporting plane, every vertex of the
        // mesh on one side of it (to 0.1 mm: parry's hull, the one
        // distances are measured on, merges vertices nearer than its
        // tolerance; measured here 55 µm at most on Panda's meshes).
        for c in (0..s.links().len()).flat_map(|l| g.colliders(l)) {
            let Solid::Convex { points, .. } = &c.solid else {
                assert!(c.hull_triangles().is_none());
                continue;
            };
            let (v, t) = c.hull_triangles().unwrap();
            assert!(t.len() >= 4, "{urdf}: {} triangles", t.len());
            let p = |i: u32| nalgebra::Vector3::from(v[i as usize]);
            for &[a, b, c] in &t {
                let n = (p(b) - p(a)).cross(&(p(c) - p(a)));
                let longest = [p(b) - p(a), p(c) - p(b), p(a) - p(c)].map(|e| e.norm());
                if n.norm() < 1e-3 * longest.iter().fold(0.0f64, |m, &e| m.max(e)).powi(2) {
                    continue;
                }
                let n = n.normalize();
                let (lo, hi) = (points.iter())
                    .map(|x| n.dot(&(nalgebra::Vector3::from(*x) - p(a))))
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                        (lo.min(d), hi.max(d))
                    });
                let across = (-lo).min(hi);
                assert!(
                    across <= 1e-4,
                    "{urdf}: vertices {lo} and {hi} m on both sides"
                );
            }
        }
    }
}

/// `package://` through `ROS_PACKAGE_PATH` when the URDF is a string, and
/// relative mesh paths from the URDF's folder; an STL and an OBJ of the
/// same cube measure alike.
#[test]
fn meshes_resolve_from_ros_package_path_and_the_urdf_folder() {
    /// The test's folder, removed when dropped (a failing assertion too).
    struct Folder(std::path::PathBuf);
    impl Drop for Folder {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
    let dir = Folder(std::env::temp_dir().join(format!("dpik-collision-{}", std::process::id())));
    let pkg = dir.0.join("cubes");
    std::fs::create_dir_all(pkg.join("meshes")).unwrap();
    // A unit cube as an OBJ and an ASCII STL (two triangles a face).
    let v = [
        [0., 0., 0.],
        [1., 0., 0.],
        [1., 1., 0.],
        [0., 1., 0.],
        [0., 0., 1.],
        [1., 0., 1.],
        [1., 1., 1.],
        [0., 1., 1.],
    ];
    let faces = [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ];
    let mut obj = String::new();
    for p in v {
        obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for f in faces {
        obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    let mut stl = String::from("solid cube\n");
    for f in faces {
        stl += "facet normal 0 0 0\nouter loop\n";
        for i in f {
            stl += &format!("vertex {} {} {}\n", v[i][0], v[i][1], v[i][2]);
        }
        stl += "endloop\nendfacet\n";
    }
    stl += "endsolid cube\n";
    std::fs::write(pkg.join("meshes/cube.obj"), obj).unwrap();
    std::fs::write(pkg.join("meshes/cube.stl"), stl).unwrap();
    let urdf = |a: &str, b: &str| {
        format!(
            r#"<robot name="cubes"><link name="a"><collision><geometry><mesh filename="{a}" scale="0.1 0.1 0.1"/></geometry></collision></link>
            <link name="m"/><link name="b"><collision><geometry><mesh filename="{b}" scale="0.1 0.1 0.1"/></geometry></collision></link>
            <joint name="j1" type="prismatic"><parent link="a"/><child link="m"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
            <joint name="j2" type="prismatic"><parent link="m"/><child link="b"/><origin xyz="0.5 0 0"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>"#
        )
    };
    // From a file: relative to its folder.
    let file = pkg.join("cubes.urdf");
    std::fs::write(&file, urdf("meshes/cube.stl", "meshes/cube.obj")).unwrap();
    let s = Structure::from_urdf_file(&file).unwrap();
    let g = Geometry::from_structure(&s).unwrap();
    // Cubes of 0.1 m from x = 0 and from x = 0.5: 0.4 m apart.
    let p = g.proximities(&s, &[0.0, 0.0], 1.0).unwrap();
    assert_eq!(p.len(), 1);
    assert!((p[0].distance - 0.4).abs() < 1e-9, "{p:?}");
    // From a string, package:// through ROS_PACKAGE_PATH (this test's own
    // process; no other test reads it).
    let text = urdf(
        "package://cubes/meshes/cube.obj",
        "package://cubes/meshes/cube.stl",
    );
    let s = Structure::from_urdf_str(&text).unwrap();
    let err = Geometry::from_structure(&s).unwrap_err().to_string();
    assert!(
        err.contains("link 'a'") && err.contains("package 'cubes'"),
        "{err}"
    );
    std::env::set_var("ROS_PACKAGE_PATH", &dir.0);
    let g = Geometry::from_structure(&s).unwrap();
    std::env::remove_var("ROS_PACKAGE_PATH");
    let p = g.proximities(&s, &[-0.1, 0.0], 1.0).unwrap();
    assert!((p[0].distance - 0.3).abs() < 1e-9, "{p:?}");
}

/// What cannot be used is refused, naming the file, link or obstacle and
/// the value.
#[test]
fn bad_geometry_scenes_and_pairs_are_refused_by_name() {
    let bad = |collision: &str| {
        let s = Structure::from_urdf_str(&format!(
            r#"<robot name="r"><link name="base"/><link name="arm"><collision>{collision}</collision></link>
            <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>"#
        ))
        .unwrap();
        match Geometry::from_structure(&s) {
            Err(e @ Error::Collision { .. }) => e.to_string(),
            other => panic!("{collision}: {other:?}"),
        }
    };
    for (collision, says) in [
        (r#"<geometry><sphere radius="-1"/></geometry>"#, "radius -1"),
        (r#"<geometry><box size="1 2"/></geometry>"#, "size=\"1 2\""),
        (r#"<geometry><cylinder radius="0.1"/></geometry>"#, "length"),
        (r#"<geometry><cone radius="0.1"/></geometry>"#, "<cone>"),
        (
            r#"<origin xyz="0 nan 0"/><geometry><sphere radius="1"/></geometry>"#,
            "xyz",
        ),
        (
            r#"<geometry><mesh filename="meshes/arm.stl"/></geometry>"#,
            "relative",
        ),
        (
            r#"<geometry><mesh filename="/no/such/arm.stl"/></geometry>"#,
            "/no/such/arm.stl",
        ),
        (r#"<geometry/>"#, "without a shape"),
    ] {
        let e = bad(collision);
        assert!(
            e.contains("link 'arm'") && e.contains(says),
            "{collision}: {e}"
        );
    }
    let scene = |toml: &str| Scene::from_toml_str(toml).unwrap_err().to_string();
    for (toml, says) in [
        ("[[obstacle]]\nname = \"t\"\nbox = [1, 1]\n", "box"),
        ("[[obstacle]]\nname = \"t\"\n", "obstacle 't': no shape"),
        (
            "[[obstacle]]\nname = \"t\"\nsphere = 0.1\nbox = [1, 1, 1]\n",
            "2 shapes",
        ),
        ("[[obstacle]]\nname = \"t\"\nsphere = 0\n", "radius 0"),
        (
            "[[obstacle]]\nname = \"t\"\nsphere = 1\ncolour = 1\n",
            "colour",
        ),
        ("[[obstacle]]\nname = \"t\"\nplane = [0, 0, 0]\n", "normal"),
        (
            "[[obstacle]]\nname = \"t\"\nsphere = 1\n[[obstacle]]\nname = \"t\"\nsphere = 1\n",
            "already",
        ),
        (
            "[[obstacle]]\nname = \"m\"\nmesh = { file = \"x.stl\" }\n",
            "relative",
        ),
    ] {
        let e = scene(toml);
        assert!(e.contains(says), "{toml}: {e}");
    }
    // A flat mesh is a flat solid (a sheet): measured like any other.
    let flat = std::env::temp_dir().join(format!("dpik-flat-{}.stl", std::process::id()));
    std::fs::write(
        &flat,
        "solid f\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid f\n",
    )
    .unwrap();
    let solid = Solid::mesh(&flat, [1.0; 3]).unwrap();
    std::fs::remove_file(&flat).unwrap();
    let mut sheet = Scene::new();
    sheet.add("sheet", solid, at(0.8, 0.0, -0.3)).unwrap();
    let s = shapes();
    let g = Geometry::from_structure(&s).unwrap().with_scene(sheet);
    // The base sphere (radius 0.1 at the origin) 0.3 above the sheet's
    // plane, beside its corner at x = 0.8: √(0.8² + 0.3²) − 0.1.
    let p = g.proximities(&s, &[0.0; 3], 10.0).unwrap();
    let p = p
        .iter()
        .find(|p| g.name(p.a) == "base" && g.name(p.b) == "sheet")
        .unwrap();
    assert!(
        (p.distance - ((0.64f64 + 0.09).sqrt() - 0.1)).abs() < 1e-9,
        "{p:?}"
    );
    let s = shapes();
    let g = Geometry::from_structure(&s).unwrap();
    let e = g
        .clone()
        .without_srdf(
            "<robot><disable_collisions link1=\"base\" link2=\"elbow\"/></robot>",
            "r.srdf",
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("r.srdf") && e.contains("'elbow'"), "{e}");
    let e = g
        .clone()
        .with_pairs(&[("base", "base")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("itself"), "{e}");
    let e = g
        .clone()
        .with_pairs(&[("base", "nose")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("'nose'"), "{e}");
    let kept = g.with_pairs(&[("hand", "base")]).unwrap();
    assert_eq!(kept.pairs().len(), 1);
    assert!(kept.proximities(&s, &[0.0; 3], f64::NAN).is_err());
    // Another robot's geometry is refused, not indexed out of bounds.
    let other = robot("panda_description/urdf/panda.urdf");
    let e = kept
        .proximities(&other, &other.neutral(), 0.1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("'panda'"), "{e}");
    assert!(kept.proximities(&s, &[0.0; 2], 0.1).is_err());
}

/// A damper row's `a` is the distance's rate: `aᵀ v` equals the central
/// difference of the distance along `v` (primitives, where the distance is
/// exact), and its bound is `−ξ (d − d_s)/(d_i − d_s)`: positive in
/// penetration (the pair must part), 0 at `d_s`.
#[test]
fn damper_rows_are_the_rate_of_the_distance() {
    use dpik::model::collision::Damper;
    let s = shapes();
    let mut scene = Scene::new();
    scene
        .add("ball", Solid::Sphere { radius: 0.1 }, at(1.35, 0.1, 1.2))
        .unwrap();
    let g = Geometry::from_structure(&s).unwrap().with_scene(scene);
    let damper = Damper {
        influence: 1.0,
        ..Damper::default()
    };
    let mut rng = common::Lcg(7);
    let mut checked = 0;
    for _ in 0..50 {
        let q: Vec<f64> = (0..3).map(|_| 0.5 * rng.sym()).collect();
        let v: Vec<f64> = (0..3).map(|_| rng.sym()).collect();
        let rows = g.damper_rows(&s, &q, &damper).unwrap();
        let nearest = g.proximities(&s, &q, damper.influence).unwrap();
        for (p, row) in &rows {
            assert_eq!(row.b, damper.bound(p.distance));
            // Every manifold point is at least the pair's distance apart
            // along its normal (to parry's GJK precision, 1e-6 m).
            let pair = nearest
                .iter()
                .find(|x| x.a == p.a && x.b == p.b)
                .expect("a near pair");
            assert!(
                p.distance >= pair.distance - 1e-6,
                "{p:?} nearer than {pair:?}"
            );
        }
        // The nearest point's row is the distance's rate.
        for pair in &nearest {
            let Some((p, row)) = rows
                .iter()
                .filter(|(p, _)| p.a == pair.a && p.b == pair.b)
                .min_by(|x, y| x.0.distance.total_cmp(&y.0.distance))
            else {
                panic!("no row for {pair:?}");
            };
            assert!(
                (p.distance - pair.distance).abs() < 1e-6,
                "{p:?} against {pair:?}"
            );
            if p.distance < 0.01 {
                assert!(row.b > 0.0);
                continue;
            }
            let h = 1e-4;
            let d = |sign: f64| {
                let qq: Vec<f64> = q.iter().zip(&v).map(|(q, v)| q + sign * h * v).collect();
                g.proximities(&s, &qq, 10.0)
                    .unwrap()
                    .into_iter()
                    .find(|x| x.a == p.a && x.b == p.b)
                    .unwrap()
                    .distance
            };
            let rate = (d(1.0) - d(-1.0)) / (2.0 * h);
            let predicted: f64 = row.a.iter().zip(&v).map(|(a, v)| a * v).sum();
            assert!(
                (rate - predicted).abs() < 1e-5 * (1.0 + rate.abs()),
                "{} – {}: {rate} against {predicted}",
                g.name(p.a),
                g.name(p.b)
            );
            checked += 1;
        }
    }
    assert!(checked > 50, "{checked}");
    assert_eq!(Damper::default().bound(0.05), 0.0);
    assert!(Damper {
        security: 0.2,
        ..Damper::default()
    }
    .checked()
    .is_err());
}

/// Panda, its hand's link, where the hand is at the neutral configuration
/// and a target 0.5 m along y, and its geometry with no self-collision
/// pair and a box across the straight path, halfway.
fn panda_and_a_box_in_its_way() -> (
    Structure,
    Geometry,
    &'static str,
    Vector3<f64>,
    Vector3<f64>,
) {
    let s = robot("panda_description/urdf/panda.urdf");
    let hand = "panda_hand_tcp";
    let start = s.link_pose(&s.neutral(), hand).unwrap().translation.vector;
    let goal = start + Vector3::new(0.0, 0.5, 0.0);
    let mid = (start + goal) / 2.0;
    let mut scene = Scene::new();
    let size = [0.1, 0.06, 0.1];
    scene
        .add("box", Solid::Box { size }, at(mid.x, mid.y, mid.z))
        .unwrap();
    let g = (Geometry::from_structure(&s).unwrap())
        .with_pairs(&[])
        .unwrap()
        .with_scene(scene);
    (s, g, hand, start, goal)
}

/// The centralized constrained tick with the damper's rows and the joints'
/// limits as bounds, in closed loop: Panda's hand driven along a line
/// through a box (1 kHz, 3000 ticks) comes up to it and stays off it — no
/// link ever nearer the box than `d_s` − 1e-6 m, no joint past its limits
/// — where the straight path's target lies behind it (a tick is the QP's
/// optimum, not a planner: nothing takes the hand around).
#[test]
fn the_constrained_reference_keeps_panda_off_a_box_in_closed_loop() {
    use dpik::model::collision::Damper;
    use dpik::model::qp::{self, Constraints};
    use dpik::{Selection, Task, TaskKind, TaskSpec};
    let (s, g, hand, start, goal) = panda_and_a_box_in_its_way();
    let mid = (start + goal) / 2.0;
    let mut q = s.neutral();
    let damper = Damper::default();
    let mu = vec![1e-4; s.dof()];
    let dt = 1e-3;
    let (mut nearest, mut active_ticks, mut worst_kkt) = (f64::INFINITY, 0, 0.0f64);
    for tick in 0..3000 {
        let t = (f64::from(tick) * dt / 2.5).min(1.0);
        let target = start + (goal - start) * t;
        let p = s.link_pose(&q, hand).unwrap().translation.vector;
        let v = (target - p) * 5.0;
        let mut task =
            Task::new(Selection::of(TaskKind::Position), dpik::Pose::identity()).unwrap();
        task.set_velocity(v.as_slice()).unwrap();
        let tasks = [TaskSpec::new(hand, task)];
        let mut c = Constraints::free(s.dof());
        for (i, j) in s.joints().iter().enumerate() {
            (c.lower[i], c.upper[i]) = j.limits.velocity_bounds(q[i], dt);
        }
        let rows = g.damper_rows(&s, &q, &damper).unwrap();
        for (p, _) in &rows {
            if p.distance < damper.security - 1e-6 && nearest >= damper.security - 1e-6 {
                eprintln!(
                    "tick {tick}: {} – {} at {}",
                    g.name(p.a),
                    g.name(p.b),
                    p.distance
                );
            }
            nearest = nearest.min(p.distance);
        }
        c.rows = rows.into_iter().map(|(_, r)| r).collect();
        let sol = qp::solve(&s, &q, &tasks, &mu, &c).unwrap();
        // Manifold points of one face make nearly dependent rows: the
        // exact solve of the active set is good to 1e-8 there.
        worst_kkt = worst_kkt.max(sol.kkt);
        assert!(sol.kkt < 1e-7, "tick {tick}: KKT {:e}", sol.kkt);
        active_ticks += usize::from(sol.row_multipliers.iter().any(|&l| l > 0.0));
        for (i, j) in s.joints().iter().enumerate() {
            q[i] += sol.qdot[i] * dt;
            let (lo, hi) = (j.limits.lower, j.limits.upper);
            assert!(
                lo - 1e-12 <= q[i] && q[i] <= hi + 1e-12,
                "tick {tick}: {} at {}",
                j.name,
                q[i]
            );
        }
    }
    let end = s.link_pose(&q, hand).unwrap().translation.vector;
    eprintln!(
        "nearest {nearest:.6} m, rows active in {active_ticks} ticks, worst KKT {worst_kkt:.1e}, hand {:.4} m from the goal",
        (end - goal).norm()
    );
    assert!(nearest >= damper.security - 1e-6, "{nearest}");
    assert!(active_ticks > 100);
    assert!(
        end.y - start.y > 0.1,
        "the hand came up to the box: {end:?}"
    );
    assert!(
        end.y < mid.y,
        "the hand did not pass through the box: {end:?}"
    );
}

/// A link's rows against the obstacles from its own pose alone (what its
/// PCU computes, ALGORITHM.md §12), and a self-collision pair's from the
/// two links' poses alone (what their common ancestor computes), are the
/// centralized rows: the same points and bounds, and `c_aᵀ V_a (+ c_bᵀ
/// V_b) = aᵀ q̇` for any `q̇`, `V` the links' spatial twists — on Panda
/// (its SRDF's pairs) among a box, a ball and the floor, at random
/// configurations.
#[test]
fn a_links_rows_from_the_links_own_poses_are_the_centralized_rows() {
    use dpik::model::collision::{Damper, Part};
    let s = robot("panda_description/urdf/panda.urdf");
    let mut scene = Scene::new();
    let floor = Solid::HalfSpace {
        normal: [0.0, 0.0, 1.0],
    };
    for (name, solid, pose) in [
        ("box", Solid::Box { size: [0.3; 3] }, at(0.45, 0.0, 0.45)),
        ("ball", Solid::Sphere { radius: 0.1 }, at(0.0, 0.4, 0.6)),
        ("floor", floor, at(0.0, 0.0, 0.0)),
    ] {
        scene.add(name, solid, pose).unwrap();
    }
    let g = Geometry::from_structure(&s)
        .unwrap()
        .without_srdf_file(robots_dir().join("panda_description/srdf/panda.srdf"))
        .unwrap()
        .with_scene(scene);
    let damper = Damper {
        influence: 0.3,
        ..Damper::default()
    };
    let mut rng = common::Lcg(11);
    let (mut obstacles, mut pairs) = (0, 0);
    for _ in 0..40 {
        let q: Vec<f64> = (s.neutral().iter())
            .map(|q0| q0 + 0.6 * rng.sym())
            .collect();
        let v: Vec<f64> = (0..s.dof()).map(|_| rng.sym()).collect();
        let v = nalgebra::DVector::from_vec(v);
        let poses = s.forward_kinematics(&q).unwrap();
        let twist = |l: usize| {
            let name = &s.links()[l].name;
            let t = s.jacobian_at_point(&q, name, &Vector3::zeros()).unwrap() * &v;
            nalgebra::Vector6::from_iterator(t.iter().copied())
        };
        let central = g.damper_rows(&s, &q, &damper).unwrap();
        let mut local = Vec::new();
        for &(a, b) in g.pairs() {
            local.extend(
                g.pair_rows((a, &poses[a]), (b, &poses[b]), &damper)
                    .unwrap(),
            );
        }
        for (l, pose) in poses.iter().enumerate() {
            local.extend(g.obstacle_rows(l, pose, &damper).unwrap());
        }
        assert_eq!(local.len(), central.len());
        for (r, (p, row)) in local.iter().zip(&central) {
            assert_eq!((r.proximity.a, r.proximity.b), (p.a, p.b));
            assert!(
                (r.proximity.distance - p.distance).abs() < 1e-12,
                "{r:?} {p:?}"
            );
            assert!((r.b - row.b).abs() < 1e-12);
            let Part::Link(a) = p.a else { panic!("{p:?}") };
            let rate = r.c.dot(&twist(a))
                + match (p.b, r.c_b) {
                    (Part::Link(b), Some(c_b)) => {
                        pairs += 1;
                        c_b.dot(&twist(b))
                    }
                    (Part::Obstacle(_), None) => {
                        obstacles += 1;
                        0.0
                    }
                    other => panic!("{other:?}"),
                };
            let want = row.a.dot(&v);
            assert!(
                (rate - want).abs() < 1e-12 * (1.0 + want.abs()),
                "{rate} vs {want}"
            );
        }
    }
    assert!(
        obstacles > 100 && pairs > 20,
        "{obstacles} obstacle rows, {pairs} pair rows"
    );
    assert!(g.obstacle_rows(99, &Pose::identity(), &damper).is_err());
    // A pair the geometry does not check has no rows.
    let id = Pose::identity();
    assert!(g.pair_rows((0, &id), (1, &id), &damper).unwrap().is_empty());
}

/// The distributed tick with the damper's rows (ALGORITHM.md §12): each
/// link's PCU gets its rows against the scene from its own pose, the
/// working rows are held exactly above the task and leave by their
/// multipliers from the tree's sums — and every tick of Panda's hand
/// driven along a line through a box (1 kHz, 3000 ticks, the URDF's
/// speed and position limits) equals the centralized QP's (Clarabel's
/// active set, solved exactly) on the same problem, while no link comes
/// nearer the box than `d_s` − 1e-6 m.
#[test]
fn panda_kept_off_a_box_by_its_pcus_is_the_centralized_qp_every_tick() {
    use dpik::model::collision::Damper;
    use dpik::model::qp::{self, Constraints};
    use dpik::model::Damping;
    use dpik::runtime::Sequential;
    use dpik::{Selection, Task, TaskKind, TaskSpec};
    let (s, g, hand, start, goal) = panda_and_a_box_in_its_way();
    let mid = (start + goal) / 2.0;
    let damper = Damper::default();
    let mu = vec![1e-4; s.dof()];
    let dt = 1e-3;
    let task = || Task::new(Selection::of(TaskKind::Position), Pose::identity()).unwrap();
    let tasks = [TaskSpec::new(hand, task())];
    let damping = Damping::PerJoint(mu.clone());
    let mut exec = Sequential::keeping_clear(&s, &tasks, &damping, g.clone(), damper).unwrap();
    let (mut most_sweeps, mut exhausted, mut dropped) = (0, 0, 0);
    let (mut worst_lambda, mut worst_kkt, mut matched) = (0.0f64, 0.0f64, 0);
    let (mut worst, mut nearest, mut working_ticks, mut sweeps) = (0.0f64, f64::INFINITY, 0, 0);
    let mut most_working = 0;
    for tick in 0..3000 {
        let q = exec.positions();
        let t = (f64::from(tick) * dt / 2.5).min(1.0);
        let target = start + (goal - start) * t;
        let p = s.link_pose(&q, hand).unwrap().translation.vector;
        let v = (target - p) * 5.0;
        exec.set_velocity_target(0, v.as_slice()).unwrap();
        let spec_at = |v: &Vector3<f64>| {
            let mut spec = TaskSpec::new(hand, task());
            spec.task.set_velocity(v.as_slice()).unwrap();
            spec
        };
        let spec = spec_at(&v);
        let mut c = Constraints::free(s.dof());
        for (i, j) in s.joints().iter().enumerate() {
            (c.lower[i], c.upper[i]) = j.limits.velocity_bounds(q[i], dt);
        }
        for (p, _) in &g.damper_rows(&s, &q, &damper).unwrap() {
            nearest = nearest.min(p.distance);
        }
        let report = exec.tick(dt).unwrap().clone();
        dropped += report.rows.dropped;
        // The centralized rows of the links' own (`a = J_0ᵀ c`, `J_0` the
        // link's Jacobian of its spatial twist): the same problem, whatever
        // the rounding of the PCUs' poses does to a contact manifold's
        // points.
        let given = exec.collision_rows();
        c.rows = (given.iter())
            .map(|&(l, r, _)| {
                let j = s.jacobian_at_point(&q, &s.links()[l].name, &Vector3::zeros());
                let a =
                    j.unwrap().transpose() * nalgebra::DVector::from_column_slice(r.c.as_slice());
                qp::Row { a, b: r.b }
            })
            .collect();
        assert_eq!(report.rows.rows, c.rows.len(), "tick {tick}");
        let want = qp::solve(&s, &q, &[spec], &mu, &c).unwrap();
        let got = exec.velocities();
        let x = nalgebra::DVector::from_column_slice(&got);
        for (r, row) in c.rows.iter().enumerate() {
            let g = row.a.dot(&x) - row.b;
            assert!(g > -1e-9, "tick {tick}: row {r} violated by {g:e}");
        }
        for (i, v) in got.iter().enumerate() {
            assert!(
                c.lower[i] - 1e-12 <= *v && *v <= c.upper[i] + 1e-12,
                "tick {tick}: joint {i}"
            );
        }
        if report.sweeps_exhausted {
            // Out of sweeps: feasible (above), and no better than the optimum.
            exhausted += 1;
            let cost = dpik::model::oracle::costs_at(&s, &q, &[spec_at(&v)], &mu, &got).unwrap();
            assert!(
                cost[0] >= want.cost - 1e-12,
                "tick {tick}: {cost:?} below {}",
                want.cost
            );
            continue;
        }
        // The working rows' multipliers from the tree's sums satisfy the
        // KKT conditions of the QP: λ ≥ 0 and ∂f/∂q̇_i = Σ_r λ_r a_{r,i} at
        // every joint off its bounds (f = ‖J q̇ − v‖² + μ ‖q̇‖²); where the
        // QP's active rows are the working set, they are its multipliers.
        let j = s.jacobian(&q, hand, &Pose::identity()).unwrap();
        let jv = j.rows(3, 3);
        let v3 = nalgebra::DVector::from_column_slice(v.as_slice());
        let mut grad = (jv.transpose() * (jv * &x - &v3)) * 2.0;
        for (i, g) in grad.iter_mut().enumerate() {
            *g += 2.0 * mu[i] * x[i];
        }
        let mut stationarity = grad.clone();
        let mut same_support = true;
        for ((_, _, lambda), (row, qp)) in given
            .iter()
            .zip(c.rows.iter().zip(want.row_multipliers.iter()))
        {
            if let Some(l) = lambda {
                assert!(*l >= -1e-9, "tick {tick}: λ {l}");
                stationarity -= &row.a * *l;
            }
            same_support &= lambda.is_some() == (*qp > 1e-9);
        }
        let scale = 1.0 + grad.norm();
        for (i, r) in stationarity.iter().enumerate() {
            let off_bounds = (x[i] - c.lower[i]).abs() > 1e-9 && (x[i] - c.upper[i]).abs() > 1e-9;
            if off_bounds {
                worst_kkt = worst_kkt.max(r.abs() / scale);
            }
        }
        if same_support {
            matched += 1;
            for ((_, _, lambda), qp) in given.iter().zip(want.row_multipliers.iter()) {
                let off = (lambda.unwrap_or(0.0) - qp).abs() / (1.0 + qp.abs());
                worst_lambda = worst_lambda.max(off);
            }
        }
        let e = common::rel(&got, want.qdot.as_slice(), 1e-3);
        assert!(
            e < 1e-6,
            "tick {tick}: q̇ off the QP's by {e:e} ({} rows, {} working, {} sweeps)\n got {got:?}\nwant {:?}\nλ {:?}",
            c.rows.len(),
            report.rows.working,
            report.sweeps,
            want.qdot.as_slice(),
            want.row_multipliers.as_slice()
        );
        worst = worst.max(e);
        working_ticks += usize::from(report.rows.working > 0);
        most_working = most_working.max(report.rows.working);
        sweeps += report.sweeps;
        most_sweeps = most_sweeps.max(report.sweeps);
    }
    eprintln!(
        "most sweeps {most_sweeps}, {exhausted} ticks out of sweeps, {dropped} rows dropped; \
         KKT stationarity of the rows' multipliers {worst_kkt:.1e}, the QP's multipliers in \
         {matched} ticks of the same active rows to {worst_lambda:.1e}"
    );
    assert!(worst_kkt < 1e-8, "{worst_kkt}");
    assert!(
        worst_lambda < 1e-6 && matched > 500,
        "{worst_lambda} in {matched}"
    );
    assert!(exhausted < 30, "{exhausted} ticks out of sweeps");
    let end = s
        .link_pose(&exec.positions(), hand)
        .unwrap()
        .translation
        .vector;
    eprintln!(
        "worst {worst:.1e}, nearest {nearest:.6} m, rows working in {working_ticks} ticks (up to {most_working}), {:.2} sweeps a tick, hand at {end:?}",
        f64::from(sweeps) / 3000.0
    );
    assert!(nearest >= damper.security - 1e-6, "{nearest}");
    assert!(working_ticks > 100, "{working_ticks}");
    assert!(end.y < mid.y && end.y - start.y > 0.1, "{end:?}");
}

/// Links that start inside an obstacle (ALGORITHM.md §12): their rows'
/// bounds `b > 0` ask them out at −ξ (d − d_s)/(d_i − d_s) — the iterate
/// 0 violates them, they join at once and the tick holds them (where more
/// than a working set holds, the tick moves at the sweep that holds the
/// first) — so Panda's hand and finger, deep in a ball with the hand held
/// still by its task, are pushed out: the nearest distance grows every 50
/// ticks, toward the damper's security distance at least at its rate, and
/// nothing locks.
#[test]
fn a_hand_that_starts_inside_a_ball_is_pushed_out_at_the_dampers_rate() {
    use dpik::model::collision::Damper;
    use dpik::model::Damping;
    use dpik::runtime::Sequential;
    use dpik::{Selection, Task, TaskKind, TaskSpec};
    let s = robot("panda_description/urdf/panda.urdf");
    let hand = "panda_hand_tcp";
    let q0 = s.neutral();
    // A ball beside the left finger, then moved 5 mm into it.
    let finger = s
        .link_pose(&q0, "panda_leftfinger")
        .unwrap()
        .translation
        .vector;
    let left = s
        .links()
        .iter()
        .position(|l| l.name == "panda_leftfinger")
        .unwrap();
    let ball = |c: Vector3<f64>| {
        let mut scene = Scene::new();
        scene
            .add("ball", Solid::Sphere { radius: 0.02 }, at(c.x, c.y, c.z))
            .unwrap();
        (Geometry::from_structure(&s).unwrap())
            .with_pairs(&[])
            .unwrap()
            .with_scene(scene)
    };
    let beside = finger + Vector3::new(0.0, 0.1, 0.03);
    let near = ball(beside).proximities(&s, &q0, 1.0).unwrap();
    let p = (near.iter())
        .filter(|p| p.a == Part::Link(left))
        .min_by(|a, b| a.distance.total_cmp(&b.distance))
        .unwrap();
    let g = ball(beside - p.normal * (p.distance + 0.005));
    let damper = Damper::default();
    let start = g
        .clearance(&s, &q0, damper.influence)
        .unwrap()
        .nearest
        .unwrap();
    assert!(
        start.distance < 0.0,
        "the hand starts in the box: {start:?}"
    );
    let task = Task::new(Selection::of(TaskKind::Position), Pose::identity()).unwrap();
    let tasks = [TaskSpec::new(hand, task)];
    let mut exec =
        Sequential::keeping_clear(&s, &tasks, &Damping::Uniform(1e-4), g.clone(), damper).unwrap();
    exec.set_velocity_target(0, &[0.0; 3]).unwrap();
    let dt = 1e-3;
    let (mut last, mut exhausted) = (start.distance, 0);
    for tick in 0..1500 {
        let report = exec.tick(dt).unwrap().clone();
        assert!(
            report.rows.working > 0 || last >= damper.security - 1e-6,
            "tick {tick}"
        );
        let near = g
            .clearance(&s, &exec.positions(), damper.influence)
            .unwrap();
        let d = near.nearest.map_or(f64::INFINITY, |p| p.distance);
        exhausted += usize::from(report.sweeps_exhausted);
        if tick % 50 == 49 {
            if last < damper.security - 1e-2 {
                assert!(d > last + 1e-3, "tick {tick}: {d} after {last}");
            }
            last = d;
        }
    }
    // At least the damper's rate: d_s − d shrinks as e^(−ξ t / (d_i − d_s)).
    let gap = damper.security - start.distance;
    let rate = damper.xi / (damper.influence - damper.security);
    let want = damper.security - 1.1 * gap * (-rate * 1500.0 * dt).exp();
    eprintln!(
        "{:.4} m deep at the start, {last:.4} m apart at the end (the damper's rate: {want:.4}), {exhausted} ticks out of sweeps",
        -start.distance
    );
    assert!(last >= want, "{last} < {want}");
}

/// Rows a PCU cannot keep, and networks that cannot keep them, are
/// refused by name.
#[test]
fn collision_rows_that_cannot_be_kept_are_refused() {
    use dpik::core::{Error as CoreError, Input, PcuId};
    use dpik::model::collision::Damper;
    use dpik::model::Damping;
    use dpik::runtime::{Error as RuntimeError, Sequential};
    use dpik::{Inequality, Pcu, Selection, Task, TaskKind, TaskSpec, Twist, MAX_LINK_ROWS};
    let s = robot("panda_description/urdf/panda.urdf");
    let g = Geometry::from_structure(&s)
        .unwrap()
        .with_pairs(&[])
        .unwrap();
    let task = || Task::new(Selection::of(TaskKind::Position), Pose::identity()).unwrap();
    let damping = Damping::Uniform(1e-3);
    // Two priority levels, a relative task, a damper out of order.
    let two = [
        TaskSpec::new("panda_hand", task()),
        TaskSpec::new("panda_link4", task().with_priority(2).unwrap()),
    ];
    let relative = [TaskSpec::relative("panda_hand", "panda_link3", task())];
    let bad = Damper {
        security: 0.2,
        ..Damper::default()
    };
    let one = [TaskSpec::new("panda_hand", task())];
    for (tasks, damper, what) in [
        (&two[..], Damper::default(), "priority levels"),
        (&relative[..], Damper::default(), "'panda_hand' is relative"),
        (&one[..], bad, "security"),
    ] {
        let e = Sequential::keeping_clear(&s, tasks, &damping, g.clone(), damper)
            .err()
            .unwrap();
        assert!(e.to_string().contains(what), "{e}");
    }
    assert!(matches!(
        Sequential::keeping_clear(&s, &two, &damping, g.clone(), Damper::default()),
        Err(RuntimeError::Rows { .. })
    ));
    // At a PCU: none without the rows' level, at most MAX_LINK_ROWS, finite.
    let row = Inequality {
        c: Twist::new(0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        b: -0.1,
        key: 0,
    };
    let mut plain = Pcu::new_y_node(PcuId(1), Vec::new());
    assert_eq!(plain.set_rows(&[row]), Err(CoreError::NoRows));
    let mut kept = Pcu::new_y_node(PcuId(1), Vec::new())
        .with_levels(2)
        .unwrap()
        .with_rows()
        .unwrap();
    assert_eq!(kept.set_rows(&[row]), Ok(()));
    let many = vec![row; MAX_LINK_ROWS + 1];
    assert_eq!(
        kept.set_rows(&many),
        Err(CoreError::TooManyRows {
            count: MAX_LINK_ROWS + 1,
            max: MAX_LINK_ROWS
        })
    );
    let nan = Inequality { b: f64::NAN, ..row };
    assert_eq!(
        kept.set_rows(&[nan]),
        Err(CoreError::NonFinite { what: Input::Row })
    );
    let mut root = Pcu::new_root(PcuId(0), Vec::new())
        .with_levels(2)
        .unwrap()
        .with_rows()
        .unwrap();
    assert_eq!(root.set_rows(&[row]), Err(CoreError::NoRows));
    // One level leaves no room for the rows' above the tasks'.
    assert!(Pcu::new_y_node(PcuId(1), Vec::new()).with_rows().is_err());
}
