//! Module files: robots of example-robot-data cut into modules by
//! `dpik modules split`, and the robot their folder forms — the same robot,
//! ticking bit for bit as from its URDF; bad plugs named by module and
//! connector.

mod common;
use common::*;
use dpik::prelude::*;
use dpik::runtime::runtime::discovery::{self, Inventory};
use dpik::runtime::runtime::modular::{Modular, OnLoss};
use dpik::ModuleEvent;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A folder in the temp folder, removed when dropped.
struct Dir(PathBuf);

impl Dir {
    fn new(name: &str) -> Dir {
        let d = std::env::temp_dir().join(format!("dpik-modules-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        Dir(d)
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn dpik(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dpik"))
        .args(args)
        .output()
        .unwrap()
}

fn split(urdf: &Path, dir: &Path, prefix: &str) -> String {
    let o = dpik(&[
        "modules",
        "split",
        urdf.to_str().unwrap(),
        dir.to_str().unwrap(),
        "--prefix",
        prefix,
    ]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// Panda's module files in a folder of their own, every name prefixed.
fn panda_modules(name: &str, prefix: &str) -> Dir {
    let dir = Dir::new(name);
    split(
        &robots_dir().join("panda_description/urdf/panda.urdf"),
        &dir.0,
        prefix,
    );
    dir
}

/// The options of a runtime on modules reached through `connect`.
fn modular_options(connect: &[String], deadline: std::time::Duration) -> Options {
    Options {
        zenoh_connect: connect.to_vec(),
        deadline,
        ..Options::default()
    }
}

/// `ticks` closed-loop ticks of the sequential executor on `a` and `b`:
/// q̇ and γ equal to the bit, every tick.
fn same_ticks(a: &Structure, b: &Structure, links: &[&str]) {
    let (tasks, refs) = pose_tasks(a, links, 4);
    let damping = Damping::Uniform(1e-3);
    let mut ea = Sequential::new(a, &tasks, &damping).unwrap();
    let mut eb = Sequential::new(b, &tasks, &damping).unwrap();
    let q0: Vec<f64> = a.neutral().iter().map(|x| x + 0.1).collect();
    ea.set_positions(&q0).unwrap();
    eb.set_positions(&q0).unwrap();
    for (i, r) in refs.iter().enumerate() {
        ea.set_reference(i, *r).unwrap();
        eb.set_reference(i, *r).unwrap();
    }
    let mut moved = 0.0f64;
    for k in 0..300 {
        let (ga, gb) = (ea.tick(1e-3).unwrap().gamma, eb.tick(1e-3).unwrap().gamma);
        assert_eq!(ga.to_bits(), gb.to_bits(), "{} tick {k}: γ", a.name());
        let (va, vb) = (ea.velocities(), eb.velocities());
        assert!(
            va.iter().zip(&vb).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{} tick {k}: q̇ differs",
            a.name()
        );
        moved = moved.max(va.iter().fold(0.0, |m: f64, x| m.max(x.abs())));
    }
    assert!(moved > 1e-3, "the test moved nothing");
}

#[test]
fn panda_and_talos_from_their_module_files_tick_as_from_their_urdfs() {
    let talos_tips = [
        "gripper_left_base_link",
        "gripper_right_base_link",
        "left_sole_link",
        "right_sole_link",
    ];
    for (rel, links) in [
        ("panda_description/urdf/panda.urdf", &["panda_hand_tcp"][..]),
        ("talos_data/robots/talos_reduced.urdf", &talos_tips[..]),
    ] {
        let urdf = robots_dir().join(rel);
        let from_urdf = Structure::from_urdf_file(&urdf).unwrap();
        let dir = Dir::new(from_urdf.name());
        let said = split(&urdf, &dir.0, "");
        let count = from_urdf.dof() + 1;
        assert!(said.starts_with(&format!("{count} module(s)")), "{said}");
        let files = std::fs::read_dir(&dir.0)
            .unwrap()
            .filter(|e| {
                let name = e.as_ref().unwrap().file_name();
                name.to_string_lossy().ends_with(".module.urdf")
            })
            .count();
        assert_eq!(files, count);
        let from_modules = dpik::modules::load_dir(&dir.0).unwrap();
        assert_eq!(from_urdf.joint_names(), from_modules.joint_names());
        assert_eq!(from_urdf.root_link(), from_modules.root_link());
        same_ticks(&from_urdf, &from_modules, links);
        // The CLI takes the folder as the robot.
        let o = dpik(&["inspect", dir.0.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            out.contains(&format!("{} joints", from_urdf.dof())),
            "{out}"
        );
    }
}

#[test]
fn a_prefixed_split_renames_every_module() {
    let urdf = robots_dir().join("panda_description/urdf/panda.urdf");
    let dir = Dir::new("prefixed");
    split(&urdf, &dir.0, "right/");
    let s = dpik::modules::load_dir(&dir.0).unwrap();
    assert!(s.joint_names().iter().all(|j| j.starts_with("right/")));
    assert!(s.link_names().iter().all(|l| l.starts_with("right/")));
    let plugs = std::fs::read_to_string(dir.0.join("plugs.toml")).unwrap();
    assert!(plugs.contains("base = \"right/panda_link0\""), "{plugs}");
}

#[test]
fn a_bad_plug_is_one_line_naming_the_module_and_the_connector() {
    let dir = panda_modules("bad", "");
    let plugs = dir.0.join("plugs.toml");
    let good = std::fs::read_to_string(&plugs).unwrap();
    for (text, says) in [
        (
            good.replace("\"panda_joint2:c0\"", "\"panda_joint2:c9\""),
            "module 'panda_joint3' (",
        ),
        (
            good.replace("\"panda_joint2:c0\"", "\"panda_joint1:c0\""),
            "both plug into panda_joint1:c0",
        ),
        (
            // joint3 and joint4 on each other, joint5 where joint3 was.
            good.replace(
                "panda_joint3 = \"panda_joint2:c0\"",
                "panda_joint3 = \"panda_joint4:c0\"",
            )
            .replace(
                "panda_joint5 = \"panda_joint4:c0\"",
                "panda_joint5 = \"panda_joint2:c0\"",
            ),
            "does not hang from the base 'panda_link0' (a cycle",
        ),
        (good.replace("base =", "bass ="), "plugs.toml"),
    ] {
        std::fs::write(&plugs, &text).unwrap();
        let o = dpik(&["inspect", dir.0.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(says), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    std::fs::write(
        &plugs,
        good.replace("\"panda_joint2:c0\"", "\"panda_joint2:c9\""),
    )
    .unwrap();
    let e = dpik::modules::load_dir(&dir.0).unwrap_err().to_string();
    assert!(
        e.contains("it plugs into panda_joint2:c9, but module 'panda_joint2' has no connector 'c9'; its connectors are: c0"),
        "{e}"
    );
}

/// `dpik modules run` processes, killed when dropped.
struct Modules(Vec<std::process::Child>);

impl Drop for Modules {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// One module process per file of `dir`, each with its plug from
/// plugs.toml; the base listens on `endpoint`, the others connect to it.
fn launch(dir: &Path, endpoint: &str) -> Modules {
    launch_some(dir, endpoint, &[], &[])
}

/// [`launch`], but without the modules of `skip` and with the plugs of
/// `plug` instead of plugs.toml's.
fn launch_some(dir: &Path, endpoint: &str, skip: &[&str], plug: &[(&str, &str)]) -> Modules {
    launch_on(dir, endpoint, skip, plug, |_| None)
}

/// [`launch_some`], each module saying it runs on the host `host` gives it
/// (None: this one).
fn launch_on(
    dir: &Path,
    endpoint: &str,
    skip: &[&str],
    plug: &[(&str, &str)],
    host: impl Fn(&str) -> Option<&'static str>,
) -> Modules {
    let plugs = dpik::modules::Plugs::read(&dir.join("plugs.toml")).unwrap();
    let (modules, _) = dpik::modules::read_dir(dir).unwrap();
    Modules(
        modules
            .iter()
            .filter(|m| !skip.contains(&m.name.as_str()))
            .map(|m| {
                let given = plug
                    .iter()
                    .find(|(n, _)| *n == m.name)
                    .map(|(_, p)| p.to_string());
                let plug = given.or(plugs.plugs.get(&m.name).cloned());
                start_module_on(dir, &m.name, plug, endpoint, host(&m.name))
            })
            .collect(),
    )
}

/// `dpik modules run` of module `name` of `dir`: plugged at `plug` and
/// connecting to `endpoint`, or the base listening there.
fn start_module(
    dir: &Path,
    name: &str,
    plug: Option<String>,
    endpoint: &str,
) -> std::process::Child {
    start_module_on(dir, name, plug, endpoint, None)
}

/// [`start_module`], saying it runs on `host` (None: this one).
fn start_module_on(
    dir: &Path,
    name: &str,
    plug: Option<String>,
    endpoint: &str,
    host: Option<&str>,
) -> std::process::Child {
    let file = dir.join(dpik::modules::file_name(name));
    let mut c = Command::new(env!("CARGO_BIN_EXE_dpik"));
    c.args(["modules", "run"]).arg(&file);
    if let Some(h) = host {
        c.args(["--host", h]);
    }
    match plug {
        Some(p) => c.args(["--plug", &p, "--zenoh-connect", endpoint]),
        None => c.args(["--zenoh-listen", endpoint]),
    };
    c.stdin(std::process::Stdio::null()).spawn().unwrap()
}

/// The robot the modules hanging from `base` form, once all `count` are
/// found (module processes started together may take a few seconds to
/// reach each other).
fn connect_all(base: &str, connect: &[String], count: usize) -> Inventory {
    let until = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let found =
            discovery::connect(base, &[], connect, std::time::Duration::from_secs(20)).unwrap();
        if found.modules.len() == count || std::time::Instant::now() > until {
            assert_eq!(found.modules.len(), count);
            return found;
        }
    }
}

fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    format!("tcp/127.0.0.1:{port}")
}

#[test]
fn panda_assembled_from_module_processes_ticks_bit_for_bit() {
    let _serial = serial();
    let urdf = robots_dir().join("panda_description/urdf/panda.urdf");
    let from_urdf = Structure::from_urdf_file(&urdf).unwrap();
    let dir = Dir::new("processes");
    split(&urdf, &dir.0, "");
    let endpoint = free_endpoint();
    let _modules = launch(&dir.0, &endpoint);
    let connect = vec![endpoint.clone()];
    let found = connect_all("panda_link0", &connect, from_urdf.dof() + 1);
    assert_eq!(found.structure.joint_names(), from_urdf.joint_names());
    let (tasks, refs) = pose_tasks(&found.structure, &["panda_hand_tcp"], 6);
    let options = Options {
        placement: Placement::Modules("panda_link0".into()),
        zenoh_connect: connect.clone(),
        deadline: std::time::Duration::from_secs(5),
        ..Options::default()
    };
    // Modules of one host: every edge between them over iceoryx2.
    let rt = Runtime::on_modules(&found, &tasks, &Damping::Uniform(1e-3), options.clone()).unwrap();
    let stats = rt.stats();
    assert_eq!(stats.transport, TransportKind::Iceoryx2);
    assert_eq!((stats.edges_transported, stats.edges_over_zenoh), (9, 0));
    rt.close().unwrap();
    lockstep(&found.structure, &tasks, &refs, 300, options);
    // The CLI: the robot the modules form, each PCU on its module.
    let o = dpik(&[
        "run",
        "--modules",
        "panda_link0",
        "--zenoh-connect",
        &endpoint,
        "--task",
        "panda_hand_tcp:position:0.4,0.2,0.5",
        "--ticks",
        "50",
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        matches!(o.status.code(), Some(0 | 3)),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.contains("modules: 10 found from base 'panda_link0' and assembled in "),
        "{out}"
    );
    assert!(
        out.contains("placement modules:panda_link0: 10 module(s)"),
        "{out}"
    );
}

/// The position error (m) of `link` to `target` in the structure now.
fn error_of(m: &mut Modular, link: &str, target: &Pose) -> f64 {
    let q = m.runtime().unwrap().positions().to_vec();
    let at = m.structure().link_pose(&q, link).unwrap();
    (at.translation.vector - target.translation.vector).norm()
}

/// Ticks until an event comes (at most 30 s); returns it.
fn tick_until_event(m: &mut Modular) -> ModuleEvent {
    let until = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let _ = m.tick(1e-3);
        if let Some(e) = m.events().into_iter().next() {
            return e;
        }
        assert!(std::time::Instant::now() < until, "no event within 30 s");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}

fn pose_reference(target: Pose) -> Reference {
    Reference::Pose {
        target,
        feedforward: Twist::zeros(),
        gains: Gains::uniform(20.0).unwrap(),
    }
}

/// Panda's module files twice: a left arm whose base has a spare connector
/// half a metre to the side, and a right arm (every name prefixed
/// `right/`) for it.
fn two_pandas(name: &str) -> (Dir, Dir) {
    let urdf = robots_dir().join("panda_description/urdf/panda.urdf");
    let left = Dir::new(&format!("{name}left"));
    let right = Dir::new(&format!("{name}right"));
    split(&urdf, &left.0, "");
    split(&urdf, &right.0, "right/");
    let base_file = left.0.join("panda_link0.module.urdf");
    let base = std::fs::read_to_string(&base_file).unwrap().replace(
        "</module>",
        "  <connector name=\"spare\" link=\"panda_link0\"><origin xyz=\"0 0.5 0\" rpy=\"0 0 0\"/></connector>\n</module>",
    );
    std::fs::write(&base_file, base).unwrap();
    (left, right)
}

/// `ticks` ticks of `m` and of a sequential executor of its structure and
/// tasks now, from its positions, with `refs` (by the runtime's task
/// index): q̇ equal to the bit every tick.
fn same_as_sequential(m: &mut Modular, refs: &[(usize, Reference)], ticks: u64, damping: &Damping) {
    let tasks: Vec<TaskSpec> = m.tasks().into_iter().cloned().collect();
    let mut seq = Sequential::new(m.structure(), &tasks, damping).unwrap();
    seq.set_positions(m.runtime().unwrap().positions()).unwrap();
    for &(i, r) in refs {
        seq.set_reference(i, r).unwrap();
    }
    for k in 0..ticks {
        m.tick(1e-3).unwrap();
        seq.tick(1e-3).unwrap();
        let same = (seq
            .velocities()
            .iter()
            .zip(m.runtime().unwrap().velocities()))
        .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "tick {k}: q̇ differs");
    }
}

/// Two Pandas on one base, each joint a module process: the right hand
/// holds its grip on the left one (a relative task whose coupled paths run
/// through every module of both arms) while the left hand reaches, bit for
/// bit as the sequential executor. A right-arm module lost drops the
/// relative task, named; the arm back, the task added again runs on the
/// paths found anew.
#[test]
fn a_relative_task_across_modules_ticks_bit_for_bit_through_a_loss_and_a_join() {
    let _serial = serial();
    let (left, right) = two_pandas("rel-");
    let endpoint = free_endpoint();
    let connect = vec![endpoint.clone()];
    let _left = launch(&left.0, &endpoint);
    let mut modules = launch_some(
        &right.0,
        &endpoint,
        &["right/panda_link0", "right/panda_joint4"],
        &[("right/panda_joint1", "panda_link0:spare")],
    );
    let plug = || Some("right/panda_joint3:c0".to_string());
    modules.0.push(start_module(
        &right.0,
        "right/panda_joint4",
        plug(),
        &endpoint,
    ));
    connect_all("panda_link0", &connect, 19);
    let options = modular_options(&connect, std::time::Duration::from_secs(1));
    let damping = Damping::Uniform(1e-3);
    let grip = TaskSpec::rigid("right/panda_hand_tcp", "panda_hand_tcp");
    let tasks = [
        TaskSpec::new("panda_hand_tcp", Task::of(TaskKind::Pose)),
        grip.clone(),
    ];
    let mut m =
        Modular::connect("panda_link0", &tasks, &damping, options, OnLoss::Continue).unwrap();
    let q = m.runtime().unwrap().positions().to_vec();
    let goal: Vec<f64> = q.iter().map(|x| x + 0.1).collect();
    let target = m.structure().link_pose(&goal, "panda_hand_tcp").unwrap();
    m.set_reference(0, pose_reference(target)).unwrap();
    let refs = [(0, pose_reference(target))];
    same_as_sequential(&mut m, &refs, 300, &damping);
    let err = m.runtime().unwrap().task_errors()[1].unwrap();
    assert!(err.position < 1e-3 && err.orientation < 1e-3, "{err:?}");
    // The right arm's fourth joint lost: the grip goes with it.
    let victim = modules.0.last_mut().unwrap();
    victim.kill().unwrap();
    victim.wait().unwrap();
    match m.tick(1e-3) {
        Ok(()) | Err(dpik::Error::WorkerLost { .. }) => {}
        Err(e) => panic!("{e}"),
    }
    m.tick(1e-3).unwrap();
    match m.events().as_slice() {
        [ModuleEvent::Left { lost_tasks, .. }] => assert_eq!(
            lost_tasks,
            &vec!["right/panda_hand_tcp <-> panda_hand_tcp".to_string()]
        ),
        other => panic!("expected a leave, got {other:?}"),
    }
    assert!(m.is_lost(1));
    same_as_sequential(&mut m, &refs, 100, &damping);
    // Back, and the grip asked for again.
    *modules.0.last_mut().unwrap() =
        start_module(&right.0, "right/panda_joint4", plug(), &endpoint);
    match tick_until_event(&mut m) {
        ModuleEvent::Joined { modules: back, .. } => assert_eq!(back.len(), 6, "{back:?}"),
        other => panic!("expected a join, got {other:?}"),
    }
    m.add_task(grip, None).unwrap();
    same_as_sequential(&mut m, &refs, 300, &damping);
    m.close().unwrap();
}

#[test]
fn a_second_arm_plugged_mid_run_joins_and_its_hand_converges() {
    let _serial = serial();
    let (left, right) = two_pandas("");
    let endpoint = free_endpoint();
    let connect = vec![endpoint.clone()];
    let _first = launch(&left.0, &endpoint);
    connect_all("panda_link0", &connect, 10);
    let options = modular_options(&connect, std::time::Duration::from_secs(5));
    let tasks = [TaskSpec::new("panda_hand_tcp", Task::of(TaskKind::Pose))];
    let damping = Damping::Uniform(1e-3);
    let mut m = Modular::connect("panda_link0", &tasks, &damping, options, OnLoss::Stop).unwrap();
    // Targets where the links are at another configuration: reachable.
    let q = m.runtime().unwrap().positions().to_vec();
    let goal: Vec<f64> = q.iter().map(|x| x + 0.1).collect();
    let left_target = m.structure().link_pose(&goal, "panda_hand_tcp").unwrap();
    m.set_reference(0, pose_reference(left_target)).unwrap();
    for _ in 0..50 {
        m.tick(1e-3).unwrap();
    }
    // The second arm, without its base, on the spare connector.
    let _second = launch_some(
        &right.0,
        &endpoint,
        &["right/panda_link0"],
        &[("right/panda_joint1", "panda_link0:spare")],
    );
    match tick_until_event(&mut m) {
        ModuleEvent::Joined { tick, modules } => {
            assert!(tick >= 50, "{tick}");
            // The tick the event names is the first the new structure's
            // PCUs ran (its number is in their messages).
            assert_eq!(m.runtime().unwrap().last_tick(), tick);
            assert_eq!(modules.len(), 9, "{modules:?}");
            assert!(
                modules.iter().all(|n| n.starts_with("right/")),
                "{modules:?}"
            );
        }
        other => panic!("expected a join, got {other:?}"),
    }
    assert_eq!(m.structure().dof(), 18);
    // Its joints start at their neutral positions, at zero velocity.
    let q = m.runtime().unwrap().positions().to_vec();
    let names = m.structure().joint_names();
    let neutral = m.structure().neutral();
    for (i, n) in names.iter().enumerate() {
        if n.starts_with("right/") {
            assert_eq!(q[i], neutral[i], "{n}");
        }
    }
    // A task on its hand converges; the first hand's keeps converging.
    let goal: Vec<f64> = q.iter().map(|x| x - 0.1).collect();
    let right_target = m
        .structure()
        .link_pose(&goal, "right/panda_hand_tcp")
        .unwrap();
    let spec = TaskSpec::new("right/panda_hand_tcp", Task::of(TaskKind::Pose));
    m.add_task(spec, Some(pose_reference(right_target)))
        .unwrap();
    // From this boundary the ticks are the sequential executor's, bit for bit.
    let refs = [
        (0, pose_reference(left_target)),
        (1, pose_reference(right_target)),
    ];
    same_as_sequential(&mut m, &refs, 1500, &damping);
    assert!(error_of(&mut m, "right/panda_hand_tcp", &right_target) < 1e-4);
    assert!(error_of(&mut m, "panda_hand_tcp", &left_target) < 1e-4);
    m.close().unwrap();
}

#[test]
fn a_middle_module_killed_is_lost_under_both_policies_and_rejoins_when_restarted() {
    let _serial = serial();
    let dir = panda_modules("loss", "");
    let endpoint = free_endpoint();
    let connect = vec![endpoint.clone()];
    let mut modules = launch_some(&dir.0, &endpoint, &["panda_joint4"], &[]);
    modules.0.push(start_module(
        &dir.0,
        "panda_joint4",
        Some("panda_joint3:c0".into()),
        &endpoint,
    ));
    connect_all("panda_link0", &connect, 10);
    let options = modular_options(&connect, std::time::Duration::from_millis(500));
    let tasks = [
        TaskSpec::new("panda_hand_tcp", Task::of(TaskKind::Pose)),
        TaskSpec::new("panda_link3", Task::of(TaskKind::Position)),
    ];
    let damping = Damping::Uniform(1e-3);
    for policy in [OnLoss::Continue, OnLoss::Stop] {
        let mut m =
            Modular::connect("panda_link0", &tasks, &damping, options.clone(), policy).unwrap();
        // Where panda_link3 is at another configuration of joints 1–3.
        let q = m.runtime().unwrap().positions().to_vec();
        let goal: Vec<f64> = q.iter().map(|x| x + 0.1).collect();
        let elbow = m.structure().link_pose(&goal, "panda_link3").unwrap();
        m.set_reference(1, pose_reference(elbow)).unwrap();
        for _ in 0..20 {
            m.tick(1e-3).unwrap();
        }
        // panda_joint4's process: the last one started.
        let victim = modules.0.last_mut().unwrap();
        victim.kill().unwrap();
        victim.wait().unwrap();
        // Lost during a tick (the tick fails, naming it), or seen gone at the
        // tick boundary before it (the structure changes there).
        let t0 = std::time::Instant::now();
        let ticked = m.tick(1e-3);
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(5),
            "{:?}",
            t0.elapsed()
        );
        match ticked {
            Err(e @ dpik::Error::WorkerLost { .. }) => {
                assert!(e.to_string().contains("module panda_joint4"), "{e}")
            }
            Err(e @ dpik::Error::ModulesLost { .. }) => {
                assert_eq!(policy, OnLoss::Stop);
                assert!(e.to_string().contains("panda_joint4"), "{e}")
            }
            Err(e) => panic!("{e}"),
            Ok(()) => assert_eq!(policy, OnLoss::Continue),
        }
        if policy == OnLoss::Stop {
            assert!(m.runtime().unwrap().velocities().iter().all(|&v| v == 0.0));
        }
        if policy == OnLoss::Stop {
            // Every tick fails until recover().
            for _ in 0..3 {
                let e = m.tick(1e-3).unwrap_err().to_string();
                assert!(e.contains("until recover()"), "{e}");
            }
            m.recover().unwrap();
        }
        m.tick(1e-3).unwrap();
        match m.events().as_slice() {
            [ModuleEvent::Left {
                modules: gone,
                lost_tasks,
                ..
            }] => {
                assert_eq!(gone.len(), 6, "{gone:?}");
                assert!(gone.contains(&"panda_joint4".to_string()));
                assert_eq!(lost_tasks, &vec!["panda_hand_tcp".to_string()]);
            }
            other => panic!("expected a leave, got {other:?}"),
        }
        assert_eq!(m.structure().dof(), 3);
        // The task that remains converges.
        for _ in 0..1500 {
            m.tick(1e-3).unwrap();
        }
        assert!(error_of(&mut m, "panda_link3", &elbow) < 1e-4);
        // The killed module, started again, re-joins with the modules below it.
        *modules.0.last_mut().unwrap() = start_module(
            &dir.0,
            "panda_joint4",
            Some("panda_joint3:c0".into()),
            &endpoint,
        );
        match tick_until_event(&mut m) {
            ModuleEvent::Joined { modules: back, .. } => assert_eq!(back.len(), 6, "{back:?}"),
            other => panic!("expected a join, got {other:?}"),
        }
        assert_eq!(m.structure().dof(), 9);
        m.close().unwrap();
    }
}

#[test]
fn launch_starts_every_module_and_ctrl_c_stops_them_all() {
    let _serial = serial();
    let dir = panda_modules("launch", "");
    let endpoint = free_endpoint();
    let mut launch = Command::new(env!("CARGO_BIN_EXE_dpik"))
        .args(["modules", "launch"])
        .arg(&dir.0)
        .args(["--zenoh-listen", &endpoint])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let found = connect_all("panda_link0", std::slice::from_ref(&endpoint), 10);
    assert_eq!(found.structure.dof(), 9);
    // The module processes are the launcher's children.
    let children = || {
        let out = Command::new("pgrep")
            .args(["-P", &launch.id().to_string()])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).lines().count()
    };
    assert_eq!(children(), 10);
    // The robot the modules formed, written out as a URDF.
    let o = dpik(&[
        "modules",
        "urdf",
        "panda_link0",
        "--zenoh-connect",
        &endpoint,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let written = Structure::from_urdf_str(&String::from_utf8_lossy(&o.stdout)).unwrap();
    assert_eq!(written.joint_names(), found.structure.joint_names());
    // SAFETY: a signal to the process this test started.
    unsafe { libc::kill(launch.id() as i32, libc::SIGINT) };
    let status = launch.wait().unwrap();
    assert_eq!(status.code(), Some(130));
    let mut out = String::new();
    std::io::Read::read_to_string(&mut launch.stdout.take().unwrap(), &mut out).unwrap();
    assert!(out.contains("10 module process(es)"), "{out}");
    // Nothing is left: every module process was the launcher's and is gone.
    let left = Command::new("pgrep")
        .args(["-f", dir.0.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        left.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&left.stdout)
    );
}

#[test]
fn a_module_that_plugs_in_wrong_is_refused_and_the_robot_runs_on() {
    let _serial = serial();
    let urdf = robots_dir().join("panda_description/urdf/panda.urdf");
    let (dir, other) = (Dir::new("refused"), Dir::new("refused-other"));
    split(&urdf, &dir.0, "");
    split(&urdf, &other.0, "x/");
    let endpoint = free_endpoint();
    let connect = vec![endpoint.clone()];
    let _modules = launch(&dir.0, &endpoint);
    connect_all("panda_link0", &connect, 10);
    let options = modular_options(&connect, std::time::Duration::from_secs(5));
    let tasks = [TaskSpec::new("panda_hand_tcp", Task::of(TaskKind::Pose))];
    let damping = Damping::Uniform(1e-3);
    let mut m = Modular::connect("panda_link0", &tasks, &damping, options, OnLoss::Stop).unwrap();
    for (module, plug, says) in [
        (
            "x/panda_joint1",
            "panda_link0:nowhere",
            "has no connector 'nowhere'; its connectors are: c0",
        ),
        (
            "x/panda_joint2",
            "panda_joint1:c0",
            "it and module 'panda_joint2' both plug into panda_joint1:c0",
        ),
    ] {
        let mut stray = Modules(vec![start_module(
            &other.0,
            module,
            Some(plug.into()),
            &endpoint,
        )]);
        match tick_until_event(&mut m) {
            ModuleEvent::Refused {
                module: who,
                reason,
                ..
            } => {
                assert_eq!(who, module);
                assert!(reason.contains(says), "{reason}");
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
        // The robot runs on, as it was.
        assert_eq!(m.structure().dof(), 9);
        for _ in 0..20 {
            m.tick(1e-3).unwrap();
        }
        stray.0[0].kill().unwrap();
    }
    m.close().unwrap();
}

#[test]
fn a_module_asked_to_leave_leaves_at_a_boundary_and_the_rest_runs_on() {
    let _serial = serial();
    let dir = panda_modules("leave", "");
    let endpoint = free_endpoint();
    let connect = vec![endpoint.clone()];
    let _modules = launch_some(&dir.0, &endpoint, &["panda_joint6"], &[]);
    let mut leaver = start_module(
        &dir.0,
        "panda_joint6",
        Some("panda_joint5:c0".into()),
        &endpoint,
    );
    connect_all("panda_link0", &connect, 10);
    let options = modular_options(&connect, std::time::Duration::from_secs(5));
    let tasks = [
        TaskSpec::new("panda_link3", Task::of(TaskKind::Position)),
        TaskSpec::new("panda_hand_tcp", Task::of(TaskKind::Pose)),
    ];
    let damping = Damping::Uniform(1e-3);
    // Under stop: a module that asks to leave is no loss.
    let mut m = Modular::connect("panda_link0", &tasks, &damping, options, OnLoss::Stop).unwrap();
    for _ in 0..20 {
        m.tick(1e-3).unwrap();
    }
    // SAFETY: a signal to a process this test started.
    unsafe { libc::kill(leaver.id() as i32, libc::SIGTERM) };
    match tick_until_event(&mut m) {
        ModuleEvent::Left {
            modules,
            lost_tasks,
            asked,
            ..
        } => {
            assert!(asked);
            assert_eq!(modules.len(), 4, "{modules:?}");
            assert!(modules.contains(&"panda_joint6".to_string()), "{modules:?}");
            assert_eq!(lost_tasks, vec!["panda_hand_tcp".to_string()]);
        }
        other => panic!("expected a leave, got {other:?}"),
    }
    assert_eq!(m.structure().dof(), 5);
    for _ in 0..100 {
        m.tick(1e-3).unwrap();
    }
    // The module ended by itself once its runtime was over.
    let until = std::time::Instant::now() + std::time::Duration::from_secs(15);
    let status = loop {
        if let Some(s) = leaver.try_wait().unwrap() {
            break s;
        }
        assert!(
            std::time::Instant::now() < until,
            "the leaving module did not end"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    assert!(status.success(), "{status}");
    m.close().unwrap();
}

#[test]
fn modules_on_two_hosts_talk_iceoryx2_on_each_and_zenoh_between() {
    let _serial = serial();
    let dir = panda_modules("two-hosts", "");
    let endpoint = free_endpoint();
    let connect = vec![endpoint.clone()];
    // The wrist and the hand stand on another host.
    let far = [
        "panda_joint5",
        "panda_joint6",
        "panda_joint7",
        "panda_finger_joint1",
        "panda_finger_joint2",
    ];
    let mut modules = launch_on(&dir.0, &endpoint, &[], &[], |m| {
        far.contains(&m).then_some("far")
    });
    let found = connect_all("panda_link0", &connect, 10);
    let (tasks, refs) = pose_tasks(&found.structure, &["panda_hand_tcp"], 9);
    let options = Options {
        placement: Placement::Modules("panda_link0".into()),
        zenoh_connect: connect.clone(),
        deadline: std::time::Duration::from_secs(5),
        ..Options::default()
    };
    let rt = Runtime::on_modules(&found, &tasks, &Damping::Uniform(1e-3), options.clone()).unwrap();
    let stats = rt.stats();
    // Base–1–2–3–4 over this host's iceoryx2; 4–5 over Zenoh; 5–6, 6–7 and
    // the hand's Y node to both fingers over the other host's iceoryx2;
    // joint 7 to its Y node in memory.
    assert_eq!(stats.transport, TransportKind::Iceoryx2);
    assert_eq!(
        (
            stats.edges_in_memory,
            stats.edges_transported,
            stats.edges_over_zenoh
        ),
        (1, 9, 1)
    );
    // The other host's services are its own.
    let far_files = || {
        let dir = std::env::temp_dir().join("dpik-iceoryx2");
        std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with('f'))
            .count()
            + std::fs::read_dir("/dev/shm")
                .into_iter()
                .flatten()
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with("dpik_f"))
                .count()
    };
    assert!(far_files() > 0);
    rt.close().unwrap();
    lockstep(&found.structure, &tasks, &refs, 300, options);
    // Its modules removed them when the runtimes ended.
    let no_far_files = || {
        let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while far_files() > 0 {
            assert!(
                std::time::Instant::now() < until,
                "files of the other host left: {:?} {:?}",
                std::fs::read_dir(std::env::temp_dir().join("dpik-iceoryx2"))
                    .map(|d| d.flatten().map(|e| e.file_name()).collect::<Vec<_>>()),
                std::fs::read_dir("/dev/shm").map(|d| d
                    .flatten()
                    .map(|e| e.file_name())
                    .filter(|n| n.to_string_lossy().starts_with("dpik_f"))
                    .collect::<Vec<_>>())
            );
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    };
    no_far_files();
    // A module of the other host killed: it and those below it leave, the
    // rest goes on; started again, it re-joins with them.
    let (all, _) = dpik::modules::read_dir(&dir.0).unwrap();
    let six = all.iter().position(|m| m.name == "panda_joint6").unwrap();
    let hold = [TaskSpec::new("panda_link4", Task::of(TaskKind::Pose))];
    let options = modular_options(&connect, std::time::Duration::from_millis(500));
    let mut m = Modular::connect(
        "panda_link0",
        &hold,
        &Damping::Uniform(1e-3),
        options,
        OnLoss::Continue,
    )
    .unwrap();
    for _ in 0..20 {
        m.tick(1e-3).unwrap();
    }
    modules.0[six].kill().unwrap();
    modules.0[six].wait().unwrap();
    match tick_until_event(&mut m) {
        ModuleEvent::Left {
            modules: gone,
            asked: false,
            ..
        } => assert_eq!(gone.len(), 4, "{gone:?}"),
        other => panic!("expected a loss, got {other:?}"),
    }
    assert_eq!(m.structure().dof(), 5);
    for _ in 0..20 {
        m.tick(1e-3).unwrap();
    }
    modules.0[six] = start_module_on(
        &dir.0,
        "panda_joint6",
        Some("panda_joint5:c0".into()),
        &endpoint,
        Some("far"),
    );
    match tick_until_event(&mut m) {
        ModuleEvent::Joined { modules: back, .. } => assert_eq!(back.len(), 4, "{back:?}"),
        other => panic!("expected a join, got {other:?}"),
    }
    assert_eq!(m.structure().dof(), 9);
    for _ in 0..100 {
        m.tick(1e-3).unwrap();
    }
    m.close().unwrap();
    no_far_files();
}

/// `dpik run --modules` on Panda's first three modules, tracking a circle
/// with panda_link3: the rest of the arm plugged in mid-run joins, then its
/// panda_joint4 is killed and (under `--on-loss continue`) it and the
/// modules below it leave while the circle goes on; the output names both
/// changes, and the MCAP log has them as events and shows the robot of
/// each structure (3, 9, then 3 joints). Ctrl-C then ends the run with a
/// complete log.
#[test]
fn dpik_run_on_modules_follows_a_join_and_a_loss_into_its_log() {
    use std::io::BufRead;
    let _serial = serial();
    let dir = panda_modules("cli-follow", "");
    let first = [
        "panda_link0",
        "panda_joint1",
        "panda_joint2",
        "panda_joint3",
    ];
    let (all, _) = dpik::modules::read_dir(&dir.0).unwrap();
    let rest: Vec<&str> = all
        .iter()
        .map(|m| m.name.as_str())
        .filter(|n| !first.contains(n))
        .collect();
    let endpoint = free_endpoint();
    let connect = vec![endpoint.clone()];
    let mut modules = launch_some(&dir.0, &endpoint, &rest, &[]);
    connect_all("panda_link0", &connect, first.len());
    let log = dir.0.join("run.mcap");
    let mut run = Command::new(env!("CARGO_BIN_EXE_dpik"))
        .args([
            "run",
            "--modules",
            "panda_link0",
            "--zenoh-connect",
            &endpoint,
        ])
        .args(["--on-loss", "continue", "--ticks", "100000000"])
        .args(["--track", "panda_link3:circle:0.02,0.5", "--mcap"])
        .arg(&log)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Its output, line by line, as it comes.
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let stdout = run.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let mut out = String::new();
    let mut wait_for = |what: &str| {
        let until = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while !out.contains(what) {
            let left = until.saturating_duration_since(std::time::Instant::now());
            match rx.recv_timeout(left) {
                Ok(line) => out.push_str(&(line + "\n")),
                Err(_) => panic!("no '{what}' within 60 s in:\n{out}"),
            }
        }
    };
    wait_for("track:");
    let plugs = dpik::modules::Plugs::read(&dir.0.join("plugs.toml")).unwrap();
    for name in &rest {
        let plug = plugs.plugs.get(*name).cloned();
        modules.0.push(start_module(&dir.0, name, plug, &endpoint));
    }
    wait_for("module(s) joined");
    // The whole arm tracks for a while.
    std::thread::sleep(std::time::Duration::from_millis(300));
    let victim = rest.iter().position(|n| *n == "panda_joint4").unwrap();
    let child = &mut modules.0[first.len() + victim];
    child.kill().unwrap();
    child.wait().unwrap();
    wait_for("module(s) lost");
    // A few more ticks on what remains, then Ctrl-C.
    std::thread::sleep(std::time::Duration::from_millis(500));
    unsafe {
        libc::kill(run.id() as i32, libc::SIGINT);
    }
    let status = run.wait().unwrap();
    reader.join().unwrap();
    out.extend(rx.try_iter().map(|l| l + "\n"));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut run.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(130), "{out}{err}");
    let joined = out.lines().find(|l| l.contains("joined")).unwrap();
    for name in &rest {
        assert!(joined.contains(name), "{joined}");
    }
    let lost = out.lines().find(|l| l.contains("lost")).unwrap();
    assert!(
        lost.contains("panda_joint4") && !lost.contains("panda_joint3"),
        "{lost}"
    );
    let l = common::mcap_log::Log::read(&log);
    let ticks = l.check_ticks();
    assert!(ticks > 100, "{ticks} ticks: {out}");
    assert_eq!(l.events("joined").len(), 1, "{out}");
    assert_eq!(l.events("left").len(), 1, "{out}");
    assert!(l.events("left")[0]["message"]
        .as_str()
        .unwrap()
        .contains("panda_joint4"));
    // The robot the log shows, structure after structure.
    let mut dofs: Vec<usize> = l.topics["/joint_states"]
        .iter()
        .map(|(_, b)| b["joints"].as_array().map_or(0, Vec::len))
        .collect();
    dofs.dedup();
    assert_eq!(dofs, vec![3, 9, 3]);
    // The circle went on while the arm was whole: its joints moved.
    let moving = l.topics["/joint_states"]
        .iter()
        .filter(|(_, b)| {
            let joints = b["joints"].as_array().unwrap();
            joints.len() == 9
                && joints
                    .iter()
                    .any(|j| j["velocity"].as_f64().is_some_and(|v| v.abs() > 1e-6))
        })
        .count();
    assert!(moving > 10, "{moving} ticks of the whole arm moved");
    let mut described: Vec<usize> = l.topics["/robot_description"]
        .iter()
        .map(|(_, b)| b["data"].as_str().unwrap().matches("<joint ").count())
        .collect();
    described.dedup();
    assert_eq!(described.len(), 3, "{described:?}");
    assert!(described[1] > described[0] && described[2] == described[0]);
}
