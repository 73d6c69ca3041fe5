//! URDF import: every refusal is a typed error naming the problem, and the
//! details kinematics never reads do not stop a robot from loading.

use dpik::prelude::*;
use dpik::ModelError as Error;

const LINKS: &str = r#"<link name="a"/><link name="b"/><link name="c"/>"#;

fn robot(body: &str) -> String {
    format!("<robot name=\"t\">{body}</robot>")
}

fn joint(name: &str, kind: &str, parent: &str, child: &str, extra: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>{extra}</joint>"#
    )
}

fn load(xml: &str) -> Result<Structure, Error> {
    Structure::from_urdf_str(xml)
}

/// `dpik inspect` of `xml` written to a file: its exit code, stdout, stderr.
fn inspect(xml: &str) -> (Option<i32>, String, String) {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let file = std::env::temp_dir().join(format!("dpik-inspect-{}-{n}.urdf", std::process::id()));
    std::fs::write(&file, xml).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dpik"))
        .arg("inspect")
        .arg(&file)
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&file);
    let text = |b: &[u8]| String::from_utf8_lossy(b).to_string();
    (o.status.code(), text(&o.stdout), text(&o.stderr))
}

#[test]
fn a_missing_file_names_the_file() {
    let e = Structure::from_urdf_file("/no/such/robot.urdf").unwrap_err();
    assert!(matches!(e, Error::Io { .. }));
    assert!(e.to_string().contains("/no/such/robot.urdf"), "{e}");
}

#[test]
fn malformed_xml_gives_line_and_column() {
    let e = load("<robot name=\"t\">\n<link name=\"a\">\n</robot>").unwrap_err();
    let Error::Xml { line, .. } = &e else {
        panic!("{e:?}")
    };
    assert_eq!(*line, 3, "{e}");
}

/// 20,000 nested elements (closed, or not), inside `<robot>` or inside a
/// link: an error naming where the nesting goes too deep, never a stack
/// overflow; the same for a module file; and from the CLI, exit 2.
#[test]
fn nesting_too_deep_is_an_error_not_a_crash() {
    let n = 20_000;
    let deep = [
        format!(
            "<robot name=\"t\">{}{}</robot>",
            "<a>".repeat(n),
            "</a>".repeat(n)
        ),
        format!(
            "<robot name=\"t\"><link name=\"a\">{}",
            "<visual>".repeat(n)
        ),
        "<robot>".repeat(n),
    ];
    for xml in &deep {
        let e = load(xml).unwrap_err();
        assert!(matches!(e, Error::Xml { line: 1, .. }), "{e}");
        assert!(e.to_string().contains("nested more than 256 deep"), "{e}");
        let m = dpik::modules::Module::from_str(xml, "deep.module.urdf").unwrap_err();
        assert!(m.to_string().contains("deep.module.urdf:1:"), "{m}");
    }
    let (code, _, err) = inspect(&deep[1]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("nested more than 256 deep"), "{err}");
}

/// Limits no joint can have are refused, naming the joint; velocity="0"
/// (which real URDFs use for "no limit") is no limit, and `inspect` says so.
#[test]
fn impossible_limits_are_refused_and_no_velocity_limit_is_reported() {
    let with = |limit: &str| {
        robot(&format!(
            r#"<link name="a"/><link name="b"/>{}"#,
            joint(
                "j",
                "revolute",
                "a",
                "b",
                &format!("<axis xyz=\"0 0 1\"/>{limit}")
            )
        ))
    };
    let e = load(&with(
        r#"<limit lower="1" upper="-1" effort="1" velocity="1"/>"#,
    ))
    .unwrap_err();
    assert!(matches!(e, Error::BadLimits { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("joint 'j': limit lower (1) is above limit upper (-1)"),
        "{e}"
    );
    let e = load(&with(
        r#"<limit lower="-1" upper="1" effort="1" velocity="-2"/>"#,
    ))
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("joint 'j': limit velocity is negative (-2)"),
        "{e}"
    );
    let free = with(r#"<limit lower="-1" upper="1" effort="1" velocity="0"/>"#);
    let s = load(&free).unwrap();
    assert_eq!(s.joints()[0].limits.velocity, f64::INFINITY);
    let (_, out, _) = inspect(&free);
    assert!(
        out.contains("joints without a velocity limit (velocity=\"0\" or none in the URDF): j"),
        "{out}"
    );
}

#[test]
fn not_a_robot_is_refused() {
    let e = load("<model/>").unwrap_err();
    assert!(
        matches!(e, Error::Urdf { .. }) && e.to_string().contains("<model>"),
        "{e}"
    );
}

#[test]
fn unknown_link_references_name_joint_and_link() {
    let e = load(&robot(&format!(
        "{LINKS}{}",
        joint("j1", "revolute", "a", "zz", "")
    )))
    .unwrap_err();
    let Error::UnknownLink {
        joint, link, role, ..
    } = &e
    else {
        panic!("{e:?}")
    };
    assert_eq!(
        (joint.as_str(), link.as_str(), *role),
        ("j1", "zz", "child")
    );
}

#[test]
fn several_roots_are_listed() {
    let e = load(&robot(&format!(
        "{LINKS}{}",
        joint("j1", "revolute", "a", "b", "")
    )))
    .unwrap_err();
    let Error::SeveralRoots { roots, .. } = &e else {
        panic!("{e:?}")
    };
    assert_eq!(roots, &["a".to_string(), "c".to_string()]);
}

#[test]
fn cycles_are_refused() {
    // b → c → b with a separate root a: a link with two parents.
    let xml = robot(&format!(
        "{LINKS}{}{}{}",
        joint("j1", "revolute", "a", "b", ""),
        joint("j2", "revolute", "b", "c", ""),
        joint("j3", "revolute", "c", "b", "")
    ));
    assert!(matches!(load(&xml).unwrap_err(), Error::Cycle { .. }));
    // A pure cycle: no root at all.
    let xml = robot(&format!(
        r#"<link name="a"/><link name="b"/>{}{}"#,
        joint("j1", "revolute", "a", "b", ""),
        joint("j2", "revolute", "b", "a", "")
    ));
    assert!(matches!(load(&xml).unwrap_err(), Error::Cycle { .. }));
}

#[test]
fn floating_and_planar_joints_are_refused_by_name() {
    for kind in ["floating", "planar"] {
        let e = load(&robot(&format!(
            "{LINKS}{}{}",
            joint("free", kind, "a", "b", ""),
            joint("j2", "fixed", "b", "c", "")
        )))
        .unwrap_err();
        let Error::UnsupportedJoint { joint, kind: k, .. } = &e else {
            panic!("{e:?}")
        };
        assert_eq!((joint.as_str(), k.as_str()), ("free", kind));
    }
}

#[test]
fn zero_axes_are_refused_and_others_normalized() {
    let e = load(&robot(&format!(
        "{LINKS}{}{}",
        joint("j1", "revolute", "a", "b", r#"<axis xyz="0 0 0"/>"#),
        joint("j2", "fixed", "b", "c", "")
    )))
    .unwrap_err();
    assert!(
        matches!(&e, Error::ZeroAxis { joint, .. } if joint == "j1"),
        "{e:?}"
    );
    let s = load(&robot(&format!(
        "{LINKS}{}{}",
        joint("j1", "revolute", "a", "b", r#"<axis xyz="0 0 2"/>"#),
        joint("j2", "fixed", "b", "c", "")
    )))
    .unwrap();
    assert_eq!(*s.joints()[0].model.axis(), dpik::nalgebra::Vector3::z());
}

#[test]
fn non_finite_numbers_name_the_joint_and_field() {
    let cases = [
        (r#"<origin xyz="0 nan 0"/>"#, "origin xyz"),
        (r#"<origin rpy="0 0 inf"/>"#, "origin rpy"),
        (r#"<axis xyz="0 NaN 1"/>"#, "axis"),
        (
            r#"<limit lower="nan" upper="1" velocity="1" effort="1"/>"#,
            "limit lower",
        ),
    ];
    for (extra, want) in cases {
        let e = load(&robot(&format!(
            "{LINKS}{}{}",
            joint("j1", "revolute", "a", "b", extra),
            joint("j2", "fixed", "b", "c", "")
        )))
        .unwrap_err();
        let Error::NonFinite { joint, field, .. } = &e else {
            panic!("{extra}: {e:?}")
        };
        assert_eq!((joint.as_str(), *field), ("j1", want), "{e}");
    }
}

#[test]
fn duplicate_names_give_both_lines() {
    let e =
        load("<robot name=\"t\">\n<link name=\"a\"/>\n<link name=\"a\"/>\n</robot>").unwrap_err();
    let Error::DuplicateName {
        element,
        name,
        first,
        line,
        ..
    } = &e
    else {
        panic!("{e:?}")
    };
    assert_eq!(
        (*element, name.as_str(), *first, *line),
        ("link", "a", 2, 3)
    );
    let e = load(&robot(&format!(
        "{LINKS}{}{}",
        joint("j", "revolute", "a", "b", ""),
        joint("j", "revolute", "b", "c", "")
    )))
    .unwrap_err();
    assert!(
        matches!(
            &e,
            Error::DuplicateName {
                element: "joint",
                ..
            }
        ),
        "{e:?}"
    );
}

#[test]
fn visual_and_material_details_do_not_stop_a_robot() {
    // urdf-rs 0.10 alone refuses this file (the empty <texture/>); kinematics
    // never reads it.
    let xml = r#"<robot name="t">
      <material name="m"><texture/></material>
      <link name="a"><visual><geometry><mesh filename="package://x/y.dae"/></geometry><material name="m"><texture/></material></visual></link>
      <link name="b"><inertial><mass value="1"/></inertial></link>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
      <gazebo reference="a"><material>Gazebo/Grey</material></gazebo>
      <transmission name="tr"><type>x</type></transmission>
    </robot>"#;
    assert!(
        urdf_rs::read_from_string(xml).is_err(),
        "urdf-rs now accepts it: this test no longer tests the workaround"
    );
    let s = load(xml).unwrap();
    assert_eq!(s.joint_names(), ["j"]);
}

#[test]
fn mimic_joints_load_as_independent_joints_and_are_listed() {
    let xml = robot(&format!(
        "{LINKS}{}{}",
        joint(
            "j1",
            "revolute",
            "a",
            "b",
            r#"<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/>"#
        ),
        joint(
            "j2",
            "revolute",
            "b",
            "c",
            r#"<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/><mimic joint="j1" multiplier="2" offset="0.1"/>"#
        )
    ));
    let s = load(&xml).unwrap();
    assert_eq!(s.dof(), 2);
    assert_eq!(s.mimic_joints(), ["j2"]);
    let m = s.joints()[1].mimic.as_ref().unwrap();
    assert_eq!((m.joint.as_str(), m.multiplier, m.offset), ("j1", 2.0, 0.1));
}

#[test]
fn fixed_joints_fold_and_tasks_attach_to_links_behind_them() {
    let s = Structure::default_robot();
    assert_eq!(s.dof(), 15);
    let hand = s.link("left_hand").unwrap();
    let wrist = s.link("left_wrist_pitch_link").unwrap();
    assert_eq!(hand.body, wrist.body);
    let net = s.network();
    let (joints, ys, _) = net.counts();
    assert_eq!((joints, ys), (15, 1));
    let e = s.link("nope").unwrap_err();
    assert!(
        e.to_string().contains("left_hand"),
        "the error lists the links: {e}"
    );
}

#[test]
fn bad_tasks_and_dimensions_are_typed_errors() {
    let s = Structure::default_robot();
    let e = Sequential::new(
        &s,
        &[TaskSpec::new("nope", Task::of(TaskKind::Pose))],
        &Damping::Uniform(1e-3),
    )
    .err()
    .unwrap();
    assert!(matches!(e, dpik::Error::Model(Error::NoSuchLink { .. })));
    let e = Sequential::new(&s, &[], &Damping::PerJoint(vec![1.0; 3]))
        .err()
        .unwrap();
    assert!(matches!(
        e,
        dpik::Error::Model(Error::Dimension {
            what: "damping",
            expected: 15,
            got: 3
        })
    ));
    let e = Sequential::new(&s, &[], &Damping::Uniform(-1.0))
        .err()
        .unwrap();
    assert!(e.to_string().contains("damping"), "{e}");
    let mut exec = Sequential::new(
        &s,
        &[TaskSpec::new("left_hand", Task::of(TaskKind::Position))],
        &Damping::Uniform(1e-3),
    )
    .unwrap();
    assert!(matches!(
        exec.set_positions(&[0.0; 4]),
        Err(dpik::Error::Model(Error::Dimension { .. }))
    ));
    let mut q = vec![0.0; 15];
    q[4] = f64::NAN;
    let e = exec.set_positions(&q).unwrap_err();
    assert!(e.to_string().contains("left_shoulder_roll"), "{e}");
    let e = exec.set_velocity_target(0, &[1.0]).unwrap_err();
    assert!(e.to_string().contains("left_hand"), "{e}");
    assert!(matches!(
        exec.set_velocity_target(3, &[1.0]),
        Err(dpik::Error::Model(Error::NoSuchTask { index: 3, count: 1 }))
    ));
}

/// A mimic relation naming no other movable joint is reported (real URDFs
/// have them; dpik does not enforce mimics), by `broken_mimics` and by
/// `inspect`.
#[test]
fn a_mimic_of_an_unknown_joint_is_reported() {
    let with = |mimic: &str| {
        robot(&format!(
            r#"<link name="a"/><link name="b"/><link name="c"/>{}{}"#,
            joint("j1", "revolute", "a", "b", r#"<axis xyz="0 0 1"/>"#),
            joint(
                "j2",
                "revolute",
                "b",
                "c",
                &format!("<axis xyz=\"0 0 1\"/>{mimic}")
            )
        ))
    };
    let s = load(&with(r#"<mimic joint="j1" multiplier="-1"/>"#)).unwrap();
    assert_eq!(s.mimic_joints(), ["j2"]);
    assert!(s.broken_mimics().is_empty());
    for name in ["ghost", "j2"] {
        let s = load(&with(&format!(r#"<mimic joint="{name}"/>"#))).unwrap();
        assert_eq!(s.broken_mimics(), [("j2", name)]);
    }
    let e = load(&with(r#"<mimic joint="j1" multiplier="nan"/>"#)).unwrap_err();
    assert!(e.to_string().contains("mimic multiplier"), "{e}");
    let (_, out, _) = inspect(&with(r#"<mimic joint="ghost"/>"#));
    assert!(
        out.contains("warning: mimic joint 'j2' names 'ghost', which is no other movable joint"),
        "{out}"
    );
}

/// urdf-rs's own complaints come with the joint's line and name.
#[test]
fn an_invalid_joint_element_is_named_with_its_line() {
    let xml = robot(&format!(
        r#"<link name="a"/><link name="b"/>{}
<joint name="broken" type="revolute"><child link="b"/></joint>"#,
        joint("ok", "fixed", "a", "b", "")
    ));
    let e = load(&xml).unwrap_err();
    assert!(
        matches!(&e, Error::UrdfJoint { joint, line, .. } if joint == "broken" && *line > 1),
        "{e}"
    );
    assert!(e.to_string().contains("parent"), "{e}");
}

/// A path that is not a regular file (a FIFO nobody writes) is refused at
/// once instead of blocking the reader.
#[test]
fn a_fifo_is_refused_instead_of_read() {
    let fifo = std::env::temp_dir().join(format!("dpik-fifo-{}.urdf", std::process::id()));
    let _ = std::fs::remove_file(&fifo);
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid C string path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let e = Structure::from_urdf_file(&fifo).unwrap_err();
    let folder = Structure::from_urdf_file(std::env::temp_dir()).unwrap_err();
    let _ = std::fs::remove_file(&fifo);
    assert!(matches!(e, Error::Io { .. }), "{e}");
    assert!(e.to_string().contains("not a regular file"), "{e}");
    assert!(
        folder.to_string().contains("not a regular file"),
        "{folder}"
    );
}

/// Finite numbers too large for a tick (beyond ±MAX_MAGNITUDE) are refused
/// where they enter, naming the input, the joint or the task, and the value:
/// never a PCU fault or a NaN later.
#[test]
fn numbers_too_large_for_a_tick_are_refused_where_they_enter() {
    assert_eq!(dpik::MAX_MAGNITUDE, 1e12);
    let s = Structure::default_robot();
    let tasks = [TaskSpec::new("left_hand", Task::of(TaskKind::Pose))];
    let mut exec = Sequential::new(&s, &tasks, &Damping::Uniform(1e-3)).unwrap();
    let e = exec.set_velocity_target(0, &[1e200; 6]).unwrap_err();
    assert!(
        e.to_string().contains("left_hand") && e.to_string().contains("1e200"),
        "{e}"
    );
    let mut q = vec![0.0; 15];
    q[0] = 1e13;
    let e = exec.set_positions(&q).unwrap_err();
    assert!(e.to_string().contains("trunk_yaw"), "{e}");
    assert!(Task::of(TaskKind::Pose).with_weight(1e308).is_err());
    assert!(Selection::new(&[[1e200, 0.0, 0.0, 0.0, 0.0, 0.0]]).is_err());
    let tool = Pose::from_parts(
        nalgebra::Translation3::new(1e308, 0.0, 0.0),
        nalgebra::Rotation3::identity(),
    );
    assert!(Task::of(TaskKind::Pose).with_tool(tool).is_err());
    assert!(Sequential::new(&s, &tasks, &Damping::Uniform(1e300)).is_err());
    let e = load(&robot(&format!(
        r#"<link name="a"/><link name="b"/>{}"#,
        joint(
            "j",
            "revolute",
            "a",
            "b",
            r#"<origin xyz="1e308 0 0"/><axis xyz="0 0 1"/>"#
        )
    )))
    .unwrap_err();
    assert!(
        e.to_string().contains("'j'") && e.to_string().contains("beyond"),
        "{e}"
    );
    // Within the bound, a tick is finite.
    exec.set_velocity_target(0, &[1e12; 6]).unwrap();
    exec.tick(1e-3).unwrap();
    assert!(exec.velocities().iter().all(|v| v.is_finite()));
}
