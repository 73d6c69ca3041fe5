//! The actor runtime: the sequential executor's results bit for bit, on every
//! placement and both transports; faults that never hang; clean start and
//! close.

mod common;
use common::*;
use dpik::prelude::*;
use dpik::runtime::Injection;
use dpik::{Error, FaultKind, Form};
use std::time::{Duration, Instant};

/// Where the PCUs run and what carries their messages between workers.
#[derive(Clone, Debug)]
struct Route(Placement, TransportKind);

fn threads_n(n: usize) -> Placement {
    Placement::Threads(std::num::NonZeroUsize::new(n).unwrap())
}

/// Every placement: thread per PCU on both transports, worker threads (one,
/// two, one per core) over iceoryx2, two over channels, two and four worker
/// processes (spawned `dpik worker` binaries).
fn routes() -> [Route; 8] {
    use TransportKind::*;
    let processes = |n| Placement::Processes(std::num::NonZeroUsize::new(n).unwrap());
    [
        Route(Placement::Pcu, InProcess),
        Route(Placement::Pcu, Iceoryx2),
        Route(threads_n(1), Iceoryx2),
        Route(threads_n(2), Iceoryx2),
        Route(threads_n(2), InProcess),
        Route(Placement::ThreadsAuto, Iceoryx2),
        Route(processes(2), Iceoryx2),
        Route(processes(4), Iceoryx2),
    ]
}

/// The routes of the fault tests: a PCU alone on its thread and one that
/// shares its worker, over both transports.
fn fault_routes() -> [Route; 4] {
    use TransportKind::*;
    [
        Route(Placement::Pcu, InProcess),
        Route(Placement::Pcu, Iceoryx2),
        Route(threads_n(2), Iceoryx2),
        Route(threads_n(3), InProcess),
    ]
}

/// Tests that expect no fault run many runtimes at once on 2 cores: a
/// generous deadline, so that load is not taken for a dead neighbour. (The
/// fault tests set their own, short one.)
fn options(route: Route) -> Options {
    Options {
        placement: route.0,
        transport: route.1,
        deadline: Duration::from_secs(5),
        worker_program: Some(worker_program()),
        ..Options::default()
    }
}

#[test]
fn idle_branches_skipped_by_the_sequential_executor_match_the_runtime() {
    // Panda's fingers carry no task: within their range they are an idle
    // branch the sequential executor does not run (the runtime runs every
    // PCU); outside it they move back, and the executor runs them.
    let _serial = serial();
    let s = robot("panda_description/urdf/panda.urdf");
    let (tasks, refs) = pose_tasks(&s, &["panda_hand_tcp"], 5);
    let fingers: Vec<usize> = ["panda_finger_joint1", "panda_finger_joint2"]
        .iter()
        .map(|n| s.joints().iter().position(|j| j.name == *n).unwrap())
        .collect();
    let mut q0 = s.neutral();
    for (i, x) in q0.iter_mut().enumerate() {
        *x += 0.1 * ((i % 3) as f64 - 1.0);
    }
    for &f in &fingers {
        q0[f] = 0.02;
    }
    let seq = lockstep_from(&s, &tasks, &refs, &q0, 300, options(routes()[3].clone()));
    let net = seq.network();
    for &f in &fingers {
        let node = net
            .nodes
            .iter()
            .position(|n| n.name == s.joints()[f].name)
            .unwrap();
        assert_eq!(seq.report().traffic[node].up_messages, 0, "finger {f} ran");
        assert_eq!(seq.positions()[f], 0.02);
    }
    // 5 cm past the upper limit (0.04 m): back at the joint's speed limit.
    for &f in &fingers {
        q0[f] = 0.09;
    }
    let seq = lockstep_from(&s, &tasks, &refs, &q0, 300, options(routes()[3].clone()));
    for &f in &fingers {
        let q = seq.positions()[f];
        assert!((0.0..=0.04).contains(&q), "finger {f} at {q}");
    }
}

#[test]
fn chains_of_7_and_100_joints_match_the_sequential_executor_bit_for_bit() {
    let _serial = serial();
    for n in [7usize, 100] {
        let s = Structure::from_urdf_str(&chain_urdf(n, 3)).unwrap();
        let tip = format!("l{n}");
        let (tasks, refs) = pose_tasks(&s, &[tip.as_str()], 1);
        for t in routes() {
            lockstep(&s, &tasks, &refs, 1000, options(t));
        }
    }
}

#[test]
fn a_random_tree_of_60_pcus_with_6_tasks_matches_bit_for_bit() {
    let _serial = serial();
    let (s, links) = tree_of(60);
    let picks: Vec<&str> = links
        .iter()
        .skip(3)
        .step_by(links.len() / 6)
        .take(6)
        .map(String::as_str)
        .collect();
    let (tasks, refs) = pose_tasks(&s, &picks, 2);
    for t in routes() {
        lockstep(&s, &tasks, &refs, 1000, options(t));
    }
}

/// Tasks at three priority levels (ALGORITHM.md §10), on Talos (feet,
/// hands, head) and on a random tree with a relative task at level 2: one
/// cost per level in every message, on every placement and transport, bit
/// for bit against the sequential executor (q̇, each level's γ, the
/// near-singular reports).
#[test]
fn hierarchies_match_the_sequential_executor_bit_for_bit_on_every_placement() {
    let _serial = serial();
    let level = |mut t: TaskSpec, l: u32| {
        t.task = t.task.with_priority(l).unwrap();
        t
    };
    let talos = robot("talos_data/robots/talos_reduced.urdf");
    let (tasks, refs) = pose_tasks(
        &talos,
        &[
            "left_sole_link",
            "right_sole_link",
            "gripper_left_base_link",
            "gripper_right_base_link",
            "head_2_link",
        ],
        5,
    );
    let tasks: Vec<TaskSpec> = (tasks.into_iter().zip([1, 1, 2, 2, 3]))
        .map(|(t, l)| level(t, l))
        .collect();
    for t in routes() {
        lockstep(&talos, &tasks, &refs, 300, options(t));
    }
    let (s, links) = tree_of(30);
    let (mut tasks, refs) = pose_tasks(&s, &[links[9].as_str(), links[20].as_str()], 3);
    tasks = vec![level(tasks[0].clone(), 1), level(tasks[1].clone(), 3)];
    let mut rng = Lcg(8);
    let relative = (0..200)
        .map(|_| {
            let pick = |rng: &mut Lcg| {
                links[(rng.next() * links.len() as f64) as usize % links.len()].clone()
            };
            level(
                random_task(&pick(&mut rng), Some(&pick(&mut rng)), &mut rng),
                2,
            )
        })
        .find(|t| {
            let mut all = tasks.clone();
            all.push(t.clone());
            Sequential::new(&s, &all, &Damping::Uniform(1e-3)).is_ok()
        })
        .expect("a relative task the executor takes");
    // Its own velocity target (random_task's): lockstep sets the others'.
    tasks.push(relative);
    for t in routes() {
        lockstep(&s, &tasks, &refs, 300, options(t));
    }
}

/// Without damping on some or all joints the messages are in square-root
/// form (ALGORITHM.md §3a); the runtime still equals the sequential executor
/// bit for bit, on every placement.
#[test]
fn undamped_structures_in_square_root_form_match_bit_for_bit() {
    let _serial = serial();
    let chain = Structure::from_urdf_str(&chain_urdf(100, 3)).unwrap();
    let (tree, links) = tree_of(60);
    let talos = robot("talos_data/robots/talos_reduced.urdf");
    let some = |s: &Structure| {
        Damping::PerJoint(
            (0..s.dof())
                .map(|j| if j % 2 == 0 { 0.0 } else { 1e-3 })
                .collect(),
        )
    };
    let cases = [
        (&chain, vec!["l100"], Damping::Uniform(0.0)),
        (
            &tree,
            links
                .iter()
                .skip(3)
                .step_by(links.len() / 4)
                .take(4)
                .map(String::as_str)
                .collect(),
            some(&tree),
        ),
        (
            &talos,
            vec![
                "gripper_left_base_link",
                "gripper_right_base_link",
                "left_sole_link",
                "right_sole_link",
            ],
            Damping::Uniform(0.0),
        ),
    ];
    for (s, picks, damping) in cases {
        let (tasks, refs) = pose_tasks(s, &picks, 2);
        let mut rng = Lcg(s.dof() as u64);
        let q0: Vec<f64> = s.neutral().iter().map(|x| x + 0.2 * rng.sym()).collect();
        for t in routes() {
            let seq = lockstep_damped(s, &tasks, &refs, &q0, 300, options(t), &damping);
            assert_eq!(seq.form(), Form::SquareRoot);
        }
    }
}

#[test]
fn panda_talos_and_allegro_match_bit_for_bit() {
    let _serial = serial();
    let cases: [(&str, &[&str]); 3] = [
        ("panda_description/urdf/panda.urdf", &["panda_hand_tcp"]),
        (
            "talos_data/robots/talos_reduced.urdf",
            &[
                "gripper_left_base_link",
                "gripper_right_base_link",
                "left_sole_link",
                "right_sole_link",
            ],
        ),
        (
            "allegro_hand_description/urdf/allegro_right_hand.urdf",
            &[
                "link_3.0_tip",
                "link_7.0_tip",
                "link_11.0_tip",
                "link_15.0_tip",
            ],
        ),
    ];
    for (path, links) in cases {
        let s = robot(path);
        let (tasks, refs) = pose_tasks(&s, links, 5);
        for t in routes() {
            lockstep(&s, &tasks, &refs, 1000, options(t));
        }
    }
}

fn faulty(route: Route, deadline: Duration) -> (Structure, Runtime) {
    let s = Structure::default_robot();
    let (tasks, refs) = pose_tasks(&s, &["left_hand", "right_hand"], 9);
    let mut rt = Runtime::new(
        &s,
        &tasks,
        &Damping::Uniform(1e-3),
        Options {
            deadline,
            ..options(route)
        },
    )
    .unwrap();
    for (i, r) in refs.iter().enumerate() {
        rt.set_reference(i, *r).unwrap();
    }
    rt.run(5, 1e-3).unwrap();
    (s, rt)
}

fn expect_fault(rt: &mut Runtime, pcu: &str, kinds: &[FaultKind], deadline: Duration) {
    let t0 = Instant::now();
    let e = rt.tick(1e-3).unwrap_err();
    let took = t0.elapsed();
    match &e {
        Error::Fault {
            pcu: p, kind: k, ..
        } => assert!(
            p == pcu && kinds.contains(k),
            "expected {kinds:?} of '{pcu}': {e}"
        ),
        other => panic!("expected a fault of '{pcu}', got {other}"),
    }
    assert!(
        took < 2 * deadline + Duration::from_millis(300),
        "the fault took {took:?}"
    );
    // Every joint commanded zero velocity, and the runtime stays faulted.
    assert!(rt.velocities().iter().all(|&v| v == 0.0));
    assert!(matches!(rt.tick(1e-3), Err(Error::Faulted { .. })));
}

#[test]
fn a_silent_neighbour_times_out_within_the_deadline_and_is_named() {
    let _serial = serial();
    for t in fault_routes() {
        let deadline = Duration::from_secs(1);
        let (_, mut rt) = faulty(t, deadline);
        rt.inject("left_elbow", Injection::Silence).unwrap();
        expect_fault(&mut rt, "left_elbow", &[FaultKind::Timeout], deadline);
        rt.close().unwrap();
    }
}

#[test]
fn a_silent_only_child_of_the_root_is_named() {
    // The root takes its period with its children's messages (no wake-up of
    // its own): with its only child silent it never begins the tick, and
    // the handle names the child that fell silent, not the root.
    let _serial = serial();
    let s = Structure::from_urdf_str(
        "<robot name=\"one\"><link name=\"base\"/><link name=\"arm\"/>\
         <joint name=\"shoulder\" type=\"revolute\"><parent link=\"base\"/><child link=\"arm\"/>\
         <origin xyz=\"0 0 0.1\"/><axis xyz=\"0 0 1\"/>\
         <limit lower=\"-3\" upper=\"3\" velocity=\"2\" effort=\"1\"/></joint></robot>",
    )
    .unwrap();
    let tasks = [TaskSpec::new("arm", Task::of(TaskKind::Orientation))];
    for t in fault_routes() {
        let deadline = Duration::from_millis(500);
        let options = Options {
            deadline,
            ..options(t)
        };
        let mut rt = Runtime::new(&s, &tasks, &Damping::Uniform(1e-3), options).unwrap();
        rt.step_velocity(&[&[0.0, 0.0, 0.1]]).unwrap();
        rt.inject("shoulder", Injection::Silence).unwrap();
        expect_fault(&mut rt, "shoulder", &[FaultKind::Timeout], deadline);
        rt.close().unwrap();
    }
}

#[test]
fn a_panicking_pcu_is_detected_and_the_runtime_closes_cleanly() {
    let _serial = serial();
    for t in fault_routes() {
        let deadline = Duration::from_secs(1);
        // The default hook symbolizes a backtrace when RUST_BACKTRACE is set:
        // on 2 loaded cores that stalls every thread for over a second, and
        // healthy PCUs then miss deadlines too. A message-only hook keeps the
        // injected panic as cheap as it would be on a robot.
        static QUIET: std::sync::Once = std::sync::Once::new();
        QUIET.call_once(|| std::panic::set_hook(Box::new(|info| eprintln!("{info}"))));
        let (_, mut rt) = faulty(t, deadline);
        rt.inject("right_shoulder_roll", Injection::Panic).unwrap();
        // A panicking thread reports its panic; one whose panic hook is slow
        // (symbolizing a backtrace under load) falls silent first and is
        // named by its neighbours' timeouts: the same PCU either way.
        expect_fault(
            &mut rt,
            "right_shoulder_roll",
            &[FaultKind::Panicked, FaultKind::Timeout],
            deadline,
        );
        // The panicked thread is reported by close, which still cleans up.
        assert!(matches!(rt.close(), Ok(()) | Err(Error::Transport(_))));
    }
}

#[test]
fn a_non_finite_message_is_rejected_by_its_receiver() {
    let _serial = serial();
    for t in fault_routes() {
        let deadline = Duration::from_secs(1);
        let (_, mut rt) = faulty(t, deadline);
        let q = rt.positions().to_vec();
        rt.inject("left_wrist_pitch", Injection::NonFinite).unwrap();
        // left_wrist_pitch's parent, left_wrist_yaw, receives the NaN and faults.
        expect_fault(&mut rt, "left_wrist_yaw", &[FaultKind::NonFinite], deadline);
        assert_eq!(rt.positions(), &q[..], "nothing moved");
        rt.close().unwrap();
    }
}

/// After a fault every call says the runtime faulted, until recover();
/// a call that is wrong in itself says so even then; recovered, the runtime
/// ticks as the sequential executor does, bit for bit.
#[test]
fn a_faulted_runtime_says_so_until_recovered_then_ticks_as_before() {
    let _serial = serial();
    for t in fault_routes() {
        let deadline = Duration::from_secs(1);
        let (s, mut rt) = faulty(t.clone(), deadline);
        rt.inject("left_wrist_pitch", Injection::NonFinite).unwrap();
        assert!(matches!(rt.tick(1e-3), Err(Error::Fault { .. })));
        for e in [
            rt.tick(1e-3).unwrap_err(),
            rt.set_positions(&vec![0.0; s.dof()]).unwrap_err(),
            rt.set_locked("left_elbow", true).unwrap_err(),
        ] {
            assert!(matches!(e, Error::Faulted { .. }), "{t:?}: {e}");
            assert!(
                e.to_string().contains("left_wrist_yaw")
                    && e.to_string().contains("until recover()"),
                "{e}"
            );
        }
        assert!(matches!(
            rt.set_locked("ghost", true),
            Err(Error::Model(dpik::ModelError::NoSuchJoint { .. }))
        ));
        assert!(matches!(
            rt.set_positions(&[0.0]),
            Err(Error::Model(dpik::ModelError::Dimension { .. }))
        ));
        rt.recover().unwrap();
        rt.recover().unwrap(); // nothing to do
        assert!(rt.velocities().iter().all(|&v| v == 0.0));
        let (tasks, refs) = pose_tasks(&s, &["left_hand", "right_hand"], 9);
        let mut seq = Sequential::new(&s, &tasks, &Damping::Uniform(1e-3)).unwrap();
        seq.set_positions(rt.positions()).unwrap();
        for (i, r) in refs.iter().enumerate() {
            seq.set_reference(i, *r).unwrap();
        }
        for k in 0..50 {
            rt.tick(1e-3).unwrap();
            seq.tick(1e-3).unwrap();
            let same = seq
                .velocities()
                .iter()
                .zip(rt.velocities())
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{t:?}: tick {k} after recover() differs");
        }
        rt.close().unwrap();
    }
}

#[test]
fn a_locked_joint_holds_and_the_task_still_converges() {
    let _serial = serial();
    for t in fault_routes() {
        let s = Structure::default_robot();
        let mut task = Task::of(TaskKind::Position);
        let goal: Vec<f64> = (0..s.dof())
            .map(|i| 0.3 * ((i as f64) * 0.9).cos())
            .collect();
        let target = s.link_pose(&goal, "left_hand").unwrap();
        task.set_reference(Reference::Pose {
            target,
            feedforward: Twist::zeros(),
            gains: Gains::uniform(20.0).unwrap(),
        })
        .unwrap();
        let tasks = [TaskSpec::new("left_hand", task)];
        let mut rt = Runtime::new(&s, &tasks, &Damping::Uniform(1e-4), options(t.clone())).unwrap();
        rt.run(3, 1e-3).unwrap();
        rt.set_locked("left_elbow", true).unwrap();
        let elbow = s.joint_index("left_elbow").unwrap();
        let held = rt.positions()[elbow];
        let r = rt.reach(1e-3, 5000, 1e-6, 10.0, |_, _| {}).unwrap();
        assert!(r.converged, "{t:?}: {r:?}");
        assert_eq!(rt.positions()[elbow], held, "the locked joint moved");
        // The position task is met, checked independently.
        let at = s.link_pose(rt.positions(), "left_hand").unwrap();
        assert!((at.translation.vector - target.translation.vector).norm() < 1e-6);
        rt.close().unwrap();
    }
}

fn threads() -> usize {
    std::fs::read_dir("/proc/self/task")
        .map(|d| d.count())
        .unwrap_or(0)
}

#[test]
fn twenty_runtimes_in_a_loop_leave_no_threads_and_no_resources() {
    let _serial = serial();
    let s = Structure::default_robot();
    let tasks = [TaskSpec::new("left_hand", Task::of(TaskKind::Pose))];
    let before = threads();
    for k in 0..20 {
        let placement = [Placement::Pcu, Placement::default()][k % 2].clone();
        let mut rt = Runtime::new(
            &s,
            &tasks,
            &Damping::Uniform(1e-3),
            options(Route(placement, TransportKind::Iceoryx2)),
        )
        .unwrap();
        rt.tick(0.0).unwrap();
        rt.close().unwrap();
    }
    nothing_left(before);
}

/// No more threads than `before` (give or take the other tests' of this
/// binary, which run in parallel threads; a runtime's PCU threads each
/// would show) and no iceoryx2 resource of this process left.
fn nothing_left(before: usize) {
    assert!(
        threads() <= before + 2,
        "threads: {before} before, {} after",
        threads()
    );
    let left: Vec<_> = dpik::transport::iceoryx2::resources_of_this_process()
        .into_iter()
        .filter(|p| !p.to_string_lossy().contains("keep"))
        .collect();
    assert!(
        left.is_empty() || std::env::var("RUST_TEST_THREADS").is_err(),
        "left behind: {left:?}"
    );
}

#[test]
fn an_interrupt_ends_the_start_at_every_stage_and_leaves_nothing_running() {
    // The interrupt says "stop" on its k-th question: k = 1 in the workers'
    // start (threads or processes), the last questions in the first pose
    // pass. An interrupt that never says so lets the same start finish.
    let _serial = serial();
    let s = Structure::from_urdf_str(&chain_urdf(12, 5)).unwrap();
    let tasks = [TaskSpec::new("l12", Task::of(TaskKind::Pose))];
    let before = threads();
    let mut stages = std::collections::BTreeSet::new();
    for route in [
        Route(Placement::Pcu, TransportKind::InProcess),
        Route(threads_n(2), TransportKind::Iceoryx2),
        Route(
            Placement::Processes(std::num::NonZeroUsize::new(2).unwrap()),
            TransportKind::Iceoryx2,
        ),
    ] {
        // How many times a whole start asks (its last questions are the
        // pose pass's); then interrupts at its first questions and around
        // its last (a start's count moves with the machine's load), and one
        // that never stops it.
        let counted = |k: usize| {
            let asked = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
            let a = asked.clone();
            let o = Options {
                interrupt: Some(dpik::Interrupt::new(move || {
                    a.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1 >= k
                })),
                ..options(route.clone())
            };
            (asked, o)
        };
        let (asked, o) = counted(usize::MAX);
        Runtime::new(&s, &tasks, &Damping::Uniform(1e-3), o)
            .unwrap()
            .close()
            .unwrap();
        let total = asked.load(std::sync::atomic::Ordering::SeqCst);
        let mut ks: Vec<usize> = (1..=3).chain(total.saturating_sub(3)..=total + 1).collect();
        ks.sort_unstable();
        ks.dedup();
        ks.retain(|&k| k > 0);
        ks.push(1000000);
        for k in ks {
            let (asked, o) = counted(k);
            match Runtime::new(&s, &tasks, &Damping::Uniform(1e-3), o) {
                Ok(mut rt) => {
                    assert!(
                        asked.load(std::sync::atomic::Ordering::SeqCst) < k,
                        "{route:?}, k = {k}: the start went on after its interrupt said stop"
                    );
                    rt.tick(0.0).unwrap();
                    rt.close().unwrap();
                }
                Err(Error::Interrupted { during }) => {
                    stages.insert(during);
                }
                Err(e) => panic!("{route:?}, k = {k}: {e}"),
            }
        }
    }
    // Each stage was interrupted at least once.
    for stage in [
        "started its worker threads",
        "started its worker processes",
        "made its pose pass",
    ] {
        assert!(
            stages.contains(stage),
            "{stage} never interrupted: {stages:?}"
        );
    }
    nothing_left(before);
}

#[test]
fn two_runtimes_at_once_do_not_see_each_other() {
    let _serial = serial();
    let s = Structure::default_robot();
    let (tasks, refs) = pose_tasks(&s, &["left_hand"], 4);
    let mut a = Runtime::new(
        &s,
        &tasks,
        &Damping::Uniform(1e-3),
        options(Route(Placement::default(), TransportKind::Iceoryx2)),
    )
    .unwrap();
    let mut b = Runtime::new(
        &s,
        &tasks,
        &Damping::Uniform(1e-3),
        options(Route(Placement::default(), TransportKind::Iceoryx2)),
    )
    .unwrap();
    a.set_reference(0, refs[0]).unwrap();
    a.run(10, 1e-3).unwrap();
    b.tick(1e-3).unwrap();
    assert!(
        b.velocities().iter().all(|&v| v == 0.0),
        "b has no target and must not move"
    );
    assert!(a.velocities().iter().any(|&v| v != 0.0));
    a.close().unwrap();
    b.close().unwrap();
}

#[test]
fn bad_calls_are_typed_errors() {
    let _serial = serial();
    let s = Structure::default_robot();
    let tasks = [TaskSpec::new("left_hand", Task::of(TaskKind::Position))];
    let mut rt = Runtime::new(
        &s,
        &tasks,
        &Damping::Uniform(1e-3),
        options(routes()[4].clone()),
    )
    .unwrap();
    assert!(matches!(
        rt.set_positions(&[0.0; 3]),
        Err(Error::Model(dpik::ModelError::Dimension { .. }))
    ));
    assert!(matches!(
        rt.set_velocity_target(2, &[0.0; 3]),
        Err(Error::Model(dpik::ModelError::NoSuchTask {
            index: 2,
            count: 1
        }))
    ));
    assert!(matches!(
        rt.set_velocity_target(0, &[f64::NAN; 3]),
        Err(Error::Model(dpik::ModelError::Task { .. }))
    ));
    assert!(matches!(
        rt.set_locked("nope", true),
        Err(Error::Model(dpik::ModelError::NoSuchJoint { .. }))
    ));
    assert!(matches!(
        rt.step_velocity(&[]),
        Err(Error::Model(dpik::ModelError::Dimension { .. }))
    ));
    // The task's PCU is the check: its refusal names the task, its link and why.
    let e = rt.set_velocity_target(0, &[0.0; 7]).unwrap_err();
    assert!(
        matches!(
            &e,
            Error::Model(dpik::ModelError::Task {
                index: 0,
                link,
                source: dpik::core::Error::TargetRows {
                    expected: 3,
                    got: 7
                },
            }) if link == "left_hand"
        ),
        "{e}"
    );
    rt.stop().unwrap();
    assert!(rt.velocities().iter().all(|&v| v == 0.0));
    rt.close().unwrap();
    for deadline in [Duration::ZERO, Options::MAX_DEADLINE * 2] {
        let o = Options {
            deadline,
            ..options(routes()[4].clone())
        };
        let e = Runtime::new(&s, &tasks, &Damping::default(), o).err();
        assert!(
            matches!(e, Some(Error::Value { .. })),
            "{deadline:?}: {e:?}"
        );
    }
}

/// A runtime's process is killed with SIGKILL; the next runtime's start
/// cleans what it left (iceoryx2's dead-node cleanup, then the files) and works.
#[test]
fn after_a_sigkill_the_next_start_cleans_up_and_works() {
    let _serial = serial();
    if let Ok(ready) = std::env::var("DPIK_VICTIM") {
        let s = Structure::default_robot();
        // Worker processes: they must end with it.
        let placement = Placement::Processes(std::num::NonZeroUsize::new(2).unwrap());
        let rt = Runtime::new(
            &s,
            &[],
            &Damping::Uniform(1e-3),
            options(Route(placement, TransportKind::Iceoryx2)),
        )
        .unwrap();
        let pids: Vec<String> = rt.worker_pids().iter().map(|p| p.to_string()).collect();
        std::fs::write(ready, pids.join(" ")).unwrap();
        std::thread::sleep(Duration::from_secs(60));
        drop(rt);
        return;
    }
    let flag = std::env::temp_dir().join(format!("dpik-victim-{}", std::process::id()));
    let _ = std::fs::remove_file(&flag);
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "after_a_sigkill_the_next_start_cleans_up_and_works",
            "--exact",
            "--test-threads=1",
        ])
        .env("DPIK_VICTIM", &flag)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let t0 = Instant::now();
    while !flag.exists() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(flag.exists(), "the victim did not start");
    std::thread::sleep(Duration::from_millis(50));
    let workers: Vec<u32> = std::fs::read_to_string(&flag)
        .unwrap()
        .split_whitespace()
        .map(|p| p.parse().unwrap())
        .collect();
    assert_eq!(workers.len(), 2);
    let _ = std::fs::remove_file(&flag);
    let theirs = |pid: u32| {
        let dir = std::env::temp_dir().join("dpik-iceoryx2");
        let mut n = std::fs::read_dir(&dir)
            .map(|d| {
                d.flatten()
                    .filter(|e| {
                        e.file_name()
                            .to_string_lossy()
                            .starts_with(&format!("{pid}-"))
                    })
                    .count()
            })
            .unwrap_or(0);
        n += std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .filter(|e| {
                        e.file_name()
                            .to_string_lossy()
                            .starts_with(&format!("dpik_{pid}_"))
                    })
                    .count()
            })
            .unwrap_or(0);
        n
    };
    // SAFETY: kill with a pid this test spawned.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    child.wait().unwrap();
    // Its worker processes end with it (and are reaped by init).
    let t0 = Instant::now();
    let alive = |p: &u32| {
        std::fs::read_to_string(format!("/proc/{p}/stat")).is_ok_and(|s| {
            !s.rsplit_once(')')
                .is_some_and(|(_, r)| r.trim_start().starts_with('Z'))
        })
    };
    while workers.iter().any(alive) && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        !workers.iter().any(alive),
        "workers {workers:?} outlived their handle"
    );
    assert!(
        theirs(pid) > 0,
        "the killed process left nothing to clean: the test tests nothing"
    );
    let s = Structure::default_robot();
    let mut rt = Runtime::new(
        &s,
        &[TaskSpec::new("left_hand", Task::of(TaskKind::Pose))],
        &Damping::Uniform(1e-3),
        options(Route(Placement::default(), TransportKind::Iceoryx2)),
    )
    .unwrap();
    assert_eq!(
        theirs(pid),
        0,
        "the dead process's resources are still there"
    );
    rt.tick(0.0).unwrap();
    rt.close().unwrap();
}

#[test]
fn a_deep_chain_starts_every_time_though_its_threads_race_to_create_services() {
    let _serial = serial();
    // 129 threads open or create their neighbours' services at once.
    let s = Structure::from_urdf_str(&chain_urdf(128, 8)).unwrap();
    for _ in 0..5 {
        let mut rt = Runtime::new(
            &s,
            &[],
            &Damping::Uniform(1e-3),
            options(Route(Placement::Pcu, TransportKind::Iceoryx2)),
        )
        .unwrap();
        rt.tick(0.0).unwrap();
        rt.close().unwrap();
    }
}

/// Panda and Talos driven hard (gains 200 toward far goals), so that
/// joints sit at their speed limits for many ticks and the tick's sweeps
/// (ALGORITHM.md §12) change their working sets: every placement and
/// transport equals the sequential executor bit for bit, tick by tick.
#[test]
fn bounded_ticks_match_bit_for_bit_on_every_placement() {
    let _serial = serial();
    let cases: [(&str, &[&str]); 2] = [
        ("panda_description/urdf/panda.urdf", &["panda_hand_tcp"]),
        (
            "talos_data/robots/talos_reduced.urdf",
            &["gripper_left_base_link", "gripper_right_base_link"],
        ),
    ];
    for (path, links) in cases {
        let s = robot(path);
        let (tasks, mut refs) = pose_tasks(&s, links, 11);
        for r in &mut refs {
            if let Reference::Pose { gains, .. } = r {
                *gains = Gains::uniform(200.0).unwrap();
            }
        }
        // The same run alone: joints reach their bounds and leave them.
        let mut seq = Sequential::new(&s, &tasks, &Damping::Uniform(1e-3)).unwrap();
        let mut rng = Lcg(s.dof() as u64);
        let q0: Vec<f64> = s.neutral().iter().map(|x| x + 0.2 * rng.sym()).collect();
        seq.set_positions(&q0).unwrap();
        for (i, r) in refs.iter().enumerate() {
            seq.set_reference(i, *r).unwrap();
        }
        let (mut held, mut changes, mut last) = (0, 0, Vec::new());
        for _ in 0..200 {
            let report = seq.tick(1e-3).unwrap();
            held += usize::from(!report.at_bound.is_empty());
            changes += usize::from(report.at_bound != last);
            last = report.at_bound.clone();
        }
        assert!(
            held > 20 && changes > 2,
            "{path}: {held} ticks at a bound, {changes} changes"
        );
        for t in routes() {
            lockstep(&s, &tasks, &refs, 200, options(t));
        }
    }
}
