//! Every URDF that example-robot-data ships loads: the usual robotics tools
//! load them all, so dpik must too.

mod common;
use dpik::prelude::*;

#[test]
fn every_shipped_urdf_loads_and_its_dp_equals_the_oracle() {
    let dir = common::robots_dir();
    let mut files = Vec::new();
    common::files_under(&dir, "urdf", &mut files);
    assert!(
        files.len() > 30,
        "found only {} URDFs under {}",
        files.len(),
        dir.display()
    );
    let mut failures = Vec::new();
    let mut loaded = 0;
    for f in &files {
        // A file with no <link> at all (ur3.urdf is an empty xacro stub) is
        // refused by urdfdom too; it must be refused with that reason.
        let empty = !std::fs::read_to_string(f).unwrap().contains("<link");
        match (Structure::from_urdf_file(f), empty) {
            (Ok(s), false) => {
                let net = s.network();
                assert_eq!(net.counts().0, s.dof(), "{}", f.display());
                loaded += 1;
                // A pose task on every leaf link; the DP equals the oracle.
                let leaves: Vec<TaskSpec> = s
                    .links()
                    .iter()
                    .filter(|l| l.body > 0 && s.child_joints(l.body).is_empty())
                    .map(|l| {
                        let mut t = Task::of(TaskKind::Pose);
                        t.set_velocity(&[0.1, -0.2, 0.3, 0.05, 0.1, -0.1]).unwrap();
                        TaskSpec::new(l.name.as_str(), t)
                    })
                    .collect();
                let mut rng = common::Lcg(s.dof() as u64);
                let q: Vec<f64> = s.neutral().iter().map(|x| x + 0.3 * rng.sym()).collect();
                let (e_q, e_c, _, _) = common::compare(&s, &q, &leaves, &vec![1e-3; s.dof()]);
                if !(e_q < 1e-9 && e_c < 1e-9) {
                    failures.push(format!(
                        "{}: DP differs from the oracle: q̇ {e_q:e}, cost {e_c:e}",
                        f.display()
                    ));
                }
            }
            (Err(e), true) if e.to_string().contains("no <link>") => {}
            (Ok(_), true) => failures.push(format!("{}: loads, but has no link", f.display())),
            (Err(e), _) => failures.push(format!("{e}")),
        }
    }
    assert!(loaded > 60, "only {loaded} loaded");
    assert!(
        failures.is_empty(),
        "{} of {} URDFs fail:\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
}

/// Every shipped URDF's collision geometry loads (STL, OBJ and COLLADA
/// meshes; `package:///` paths too), and its pairs are measured at the
/// neutral configuration.
#[test]
fn every_shipped_urdf_collision_geometry_loads() {
    use dpik::model::collision::Geometry;
    let dir = common::robots_dir();
    let mut files = Vec::new();
    common::files_under(&dir, "urdf", &mut files);
    let (mut loaded, mut solids, mut pairs) = (0, 0, 0);
    for f in &files {
        let Ok(s) = Structure::from_urdf_file(f) else {
            continue;
        };
        let g = Geometry::from_structure(&s).unwrap_or_else(|e| panic!("{e}"));
        loaded += 1;
        solids += (0..s.links().len())
            .map(|l| g.colliders(l).len())
            .sum::<usize>();
        pairs += g.pairs().len();
        let near = g.proximities(&s, &s.neutral(), 0.0).unwrap();
        assert!(
            near.iter().all(|p| p.distance.is_finite()),
            "{}",
            f.display()
        );
    }
    eprintln!("{loaded} URDFs' collision geometry loads ({solids} solids, {pairs} pairs)");
    assert!(loaded > 60, "only {loaded} loaded");
}
