//! Relative tasks and closed chains (ALGORITHM.md §9): the distributed tick
//! against the centralized oracle's rows `H X(p) (J_a − J_b)`, the refused
//! cases, a closed loop carrying a box, and the actor runtime's coupled
//! messages on every placement against the sequential executor, bit for
//! bit.

mod common;
use common::*;
use dpik::nalgebra::{Translation3, Vector3};
use dpik::prelude::*;
use dpik::{oracle, Error, FaultKind, Form, Injection};
use std::time::Duration;

/// The runtime's routes for relative tasks: a thread per PCU over both
/// transports, worker threads sharing PCUs (coupled edges inside a worker
/// and between workers), and worker processes (spawned `dpik worker`).
fn routes() -> Vec<Options> {
    use TransportKind::*;
    let n = |k| std::num::NonZeroUsize::new(k).unwrap();
    [
        (Placement::Pcu, InProcess),
        (Placement::Pcu, Iceoryx2),
        (Placement::Threads(n(2)), Iceoryx2),
        (Placement::Threads(n(3)), InProcess),
        (Placement::Processes(n(2)), Iceoryx2),
    ]
    .into_iter()
    .map(|(placement, transport)| Options {
        placement,
        transport,
        deadline: Duration::from_secs(5),
        worker_program: Some(worker_program()),
        ..Options::default()
    })
    .collect()
}

/// One velocity tick in `form` against the oracle at `q`: the relative q̇
/// error and the cost's.
fn against_oracle(
    s: &Structure,
    q: &[f64],
    tasks: &[TaskSpec],
    mu: &[f64],
    form: Form,
) -> (f64, f64) {
    let damping = Damping::PerJoint(mu.to_vec());
    let mut exec = Sequential::with_form(s, tasks, &damping, form).unwrap();
    exec.set_positions(q).unwrap();
    let gamma = exec.tick(0.0).unwrap().gamma;
    let sol = oracle::solve(s, q, tasks, mu).unwrap();
    let e_q = rel(&exec.velocities(), sol.qdot.as_slice(), 1e-3);
    let e_c = (gamma - sol.cost).abs() / sol.cost.abs().max(1e-12);
    (e_q, e_c)
}

/// [`against_oracle`] in both forms: q̇ and cost to 1e-9; `what` names
/// the case.
fn both_forms_equal_the_oracle(
    s: &Structure,
    q: &[f64],
    tasks: &[TaskSpec],
    mu: &[f64],
    what: &str,
) {
    for form in [Form::Information, Form::SquareRoot] {
        let (e_q, e_c) = against_oracle(s, q, tasks, mu, form);
        assert!(
            e_q < 1e-9 && e_c < 1e-9,
            "{what}, {form:?}: q̇ {e_q:e}, cost {e_c:e}"
        );
    }
}

/// 1–3 relative tasks whose coupled paths are disjoint (pairs drawn at
/// random, those the executor refuses for sharing a PCU drawn again), plus
/// 0–3 absolute tasks.
fn random_relative_tasks(s: &Structure, links: &[String], rng: &mut Lcg) -> Vec<TaskSpec> {
    let pick =
        |rng: &mut Lcg| links[(rng.next() * links.len() as f64) as usize % links.len()].clone();
    let want = 1 + (rng.next() * 3.0) as usize % 3;
    let mut tasks: Vec<TaskSpec> = Vec::new();
    for _ in 0..40 {
        if tasks.len() == want {
            break;
        }
        let (a, b) = (pick(rng), pick(rng));
        let candidate = random_task(&a, Some(&b), rng);
        let mut trial = tasks.clone();
        trial.push(candidate);
        if Sequential::new(s, &trial, &Damping::Uniform(1e-3)).is_ok() {
            tasks = trial;
        }
    }
    for _ in 0..(rng.next() * 4.0) as usize {
        let a = pick(rng);
        tasks.push(random_task(&a, None, rng));
    }
    tasks
}

#[test]
fn relative_tasks_on_random_trees_equal_the_oracle() {
    let mut relative = 0;
    for seed in 0..60u64 {
        let (xml, links) = tree_urdf(2 + (seed as usize * 7) % 60, seed);
        let s = Structure::from_urdf_str(&xml).unwrap();
        let mut rng = Lcg(seed ^ 0xa11ce);
        let tasks = random_relative_tasks(&s, &links, &mut rng);
        relative += tasks.iter().filter(|t| t.relative_to.is_some()).count();
        let q: Vec<f64> = (0..s.dof()).map(|_| 2.5 * rng.sym()).collect();
        // Damped (information form) and undamped on every other joint
        // (square-root form).
        let mu: Vec<f64> = (0..s.dof())
            .map(|_| 10f64.powf(-3.0 * rng.next()))
            .collect();
        both_forms_equal_the_oracle(&s, &q, &tasks, &mu, &format!("seed {seed}"));
    }
    assert!(relative >= 60, "only {relative} relative tasks drawn");
}

#[test]
fn a_body_relative_to_its_ancestor_and_the_reverse_equal_the_oracle() {
    let s = Structure::from_urdf_str(&chain_urdf(12, 3)).unwrap();
    let links: Vec<String> = s.link_names().iter().map(|l| l.to_string()).collect();
    let mut rng = Lcg(5);
    // b an ancestor of a (a hand relative to the torso), a an ancestor of b,
    // and either relative to the fixed base.
    for (a, b) in [(11, 4), (4, 11), (12, 0), (0, 12), (7, 6)] {
        let tasks = vec![
            random_task(&links[a], Some(&links[b]), &mut rng),
            random_task(&links[12], None, &mut rng),
        ];
        let q: Vec<f64> = (0..s.dof()).map(|_| 2.0 * rng.sym()).collect();
        let mu = vec![1e-3; s.dof()];
        both_forms_equal_the_oracle(&s, &q, &tasks, &mu, &format!("{a} rel {b}"));
    }
}

#[test]
fn talos_grippers_relative_to_each_other_while_both_feet_hold_equal_the_oracle() {
    let s = robot("talos_data/robots/talos_reduced.urdf");
    let mut rng = Lcg(17);
    for k in 0..6 {
        let mut tasks = vec![
            random_task(
                "gripper_left_base_link",
                Some("gripper_right_base_link"),
                &mut rng,
            ),
            TaskSpec::new("left_sole_link", Task::of(TaskKind::Pose)),
            TaskSpec::new("right_sole_link", Task::of(TaskKind::Pose)),
        ];
        if k % 2 == 1 {
            tasks.push(random_task("gripper_left_base_link", None, &mut rng));
        }
        let q: Vec<f64> = s.neutral().iter().map(|x| x + 0.3 * rng.sym()).collect();
        let mu = vec![if k < 3 { 1e-4 } else { 0.0 }; s.dof()];
        for form in [Form::Information, Form::SquareRoot] {
            if mu[0] == 0.0 && form == Form::Information {
                continue;
            }
            let (e_q, e_c) = against_oracle(&s, &q, &tasks, &mu, form);
            // Undamped, the minimizer is not unique (more joints than rows):
            // the minimum is (ALGORITHM.md §2).
            let e_q = if mu[0] == 0.0 { 0.0 } else { e_q };
            assert!(
                e_q < 1e-9 && e_c < 1e-9,
                "case {k}, {form:?}: q̇ {e_q:e}, cost {e_c:e}"
            );
        }
    }
}

#[test]
fn two_arm_robots_hands_relative_to_each_other_equal_the_oracle() {
    for (urdf, a, b) in [
        (
            "baxter_description/urdf/baxter.urdf",
            "left_hand_link",
            "right_hand_link",
        ),
        (
            "pr2_description/urdf/pr2.urdf",
            "l_gripper_tool_frame",
            "r_gripper_tool_frame",
        ),
    ] {
        let s = robot(urdf);
        let mut rng = Lcg(23);
        for _ in 0..4 {
            let tasks = vec![
                random_task(a, Some(b), &mut rng),
                random_task(b, None, &mut rng),
            ];
            let q: Vec<f64> = s.neutral().iter().map(|x| x + 0.3 * rng.sym()).collect();
            let mu = vec![1e-3; s.dof()];
            both_forms_equal_the_oracle(&s, &q, &tasks, &mu, urdf);
        }
    }
}

#[test]
fn relative_tasks_sharing_a_path_are_refused_naming_both() {
    let s = robot("talos_data/robots/talos_reduced.urdf");
    let tasks = vec![
        TaskSpec::rigid("gripper_left_base_link", "gripper_right_base_link"),
        TaskSpec::new("left_sole_link", Task::of(TaskKind::Pose)),
        TaskSpec::rigid("arm_left_7_link", "base_link"),
    ];
    let err = Sequential::new(&s, &tasks, &Damping::default())
        .err()
        .expect("refused");
    let text = err.to_string();
    assert!(
        matches!(
            err,
            Error::Model(dpik::ModelError::RelativeOverlap {
                first: 0,
                second: 2,
                ..
            })
        ),
        "{text}"
    );
    assert!(
        text.contains("gripper_left_base_link <-> gripper_right_base_link"),
        "{text}"
    );
    assert!(text.contains("arm_left_7_link <-> base_link"), "{text}");
    // A body relative to itself (two links of one body).
    let err = Sequential::new(
        &s,
        &[TaskSpec::rigid(
            "gripper_left_base_link",
            "gripper_left_base_link",
        )],
        &Damping::default(),
    )
    .err()
    .expect("refused");
    assert!(
        matches!(
            err,
            Error::Model(dpik::ModelError::RelativeToItself { index: 0, .. })
        ),
        "{err}"
    );
    // The actor runtime finds the same paths and refuses the same way.
    let err = Runtime::new(&s, &tasks, &Damping::default(), Options::default())
        .err()
        .expect("refused");
    assert!(
        matches!(
            err,
            Error::Model(dpik::ModelError::RelativeOverlap {
                first: 0,
                second: 2,
                ..
            })
        ),
        "{err}"
    );
}

/// Talos' box scene: arms bent, the left gripper tracks a 0.2 m line in 2 s,
/// the right one holds its grip (rigid), both feet hold their poses. The
/// start, the tasks, and the references by task index.
fn talos_box(s: &Structure) -> (Vec<f64>, Vec<TaskSpec>, Vec<(usize, Reference)>) {
    let mut q0 = s.neutral();
    for (name, q) in [
        ("arm_left_4_joint", -1.5),
        ("arm_right_4_joint", -1.5),
        ("arm_left_2_joint", 0.3),
        ("arm_right_2_joint", -0.3),
    ] {
        q0[s.joint_index(name).unwrap()] = q;
    }
    let tasks = vec![
        TaskSpec::new("gripper_left_base_link", Task::of(TaskKind::Pose)),
        TaskSpec::rigid("gripper_right_base_link", "gripper_left_base_link"),
        TaskSpec::new("left_sole_link", Task::of(TaskKind::Pose)),
        TaskSpec::new("right_sole_link", Task::of(TaskKind::Pose)),
    ];
    let start = s.link_pose(&q0, "gripper_left_base_link").unwrap();
    let end = Pose::from_parts(
        Translation3::from(start.translation.vector + Vector3::new(0.0, 0.2, 0.0)),
        start.rotation,
    );
    let line = Trajectory::line(&start, &end, 2.0).unwrap();
    let gains = Gains::uniform(50.0).unwrap();
    let mut refs = vec![(
        0,
        Reference::Track {
            trajectory: line,
            gains,
        },
    )];
    for (i, link) in ["left_sole_link", "right_sole_link"].iter().enumerate() {
        let target = s.link_pose(&q0, link).unwrap();
        let hold = Reference::Pose {
            target,
            feedforward: Twist::zeros(),
            gains,
        };
        refs.push((2 + i, hold));
    }
    (q0, tasks, refs)
}

/// Talos' two grippers carry a box 0.2 m along a line (the left one tracks
/// the line, the right one holds its pose relative to the left: a closed
/// chain) while both feet hold: the relative pose error stays below 1 mm and
/// 1 mrad on every tick, and the box gets there.
#[test]
fn talos_carries_a_box_along_a_line_keeping_its_grip() {
    let s = robot("talos_data/robots/talos_reduced.urdf");
    let (q0, tasks, refs) = talos_box(&s);
    for form in [Form::Information, Form::SquareRoot] {
        let mut exec = Sequential::with_form(&s, &tasks, &Damping::Uniform(1e-4), form).unwrap();
        exec.set_positions(&q0).unwrap();
        for &(i, r) in &refs {
            exec.set_reference(i, r).unwrap();
        }
        let (mut worst_p, mut worst_r) = (0.0f64, 0.0f64);
        for _ in 0..2500 {
            exec.tick(1e-3).unwrap();
            // The hold's target is the relative pose it first saw; before
            // that it has none (and reports none).
            if let Some(e) = exec.pose_error(1).unwrap() {
                worst_p = worst_p.max(e.position);
                worst_r = worst_r.max(e.orientation);
            }
        }
        eprintln!("{form:?}: the grip's worst error {worst_p:e} m, {worst_r:e} rad");
        assert!(
            worst_p < 1e-3 && worst_r < 1e-3,
            "{form:?}: grip moved {worst_p} m, {worst_r} rad"
        );
        let reached = exec.pose_error(0).unwrap().unwrap();
        assert!(
            reached.position < 1e-3,
            "{form:?}: the box is {} m from the line's end",
            reached.position
        );
        let moved = s
            .link_pose(&exec.positions(), "gripper_right_base_link")
            .unwrap();
        let before = s.link_pose(&q0, "gripper_right_base_link").unwrap();
        let d = (moved.translation.vector - before.translation.vector).norm();
        assert!(
            (d - 0.2).abs() < 2e-3,
            "{form:?}: the right gripper moved {d} m"
        );
    }
}

#[test]
fn relative_tasks_on_every_placement_equal_the_sequential_executor_bit_for_bit() {
    let _serial = serial();
    let mut relative = 0;
    for seed in [3u64, 8, 21, 34] {
        let (xml, links) = tree_urdf(12 + seed as usize, seed);
        let s = Structure::from_urdf_str(&xml).unwrap();
        let mut rng = Lcg(seed ^ 0xbeef);
        let tasks = random_relative_tasks(&s, &links, &mut rng);
        relative += tasks.iter().filter(|t| t.relative_to.is_some()).count();
        for options in routes() {
            lockstep(&s, &tasks, &[], 200, options);
        }
        // Undamped on every other joint: the square-root form (ALGORITHM.md
        // §3a) on the coupled paths too.
        let mu = (0..s.dof()).map(|i| [0.0, 1e-3][i % 2]).collect();
        let damping = Damping::PerJoint(mu);
        let q0: Vec<f64> = s.neutral().iter().map(|x| x + 0.2 * rng.sym()).collect();
        for options in routes().into_iter().skip(1).take(2) {
            lockstep_damped(&s, &tasks, &[], &q0, 200, options, &damping);
        }
    }
    assert!(relative >= 4, "only {relative} relative tasks drawn");
    // b an ancestor of a, a an ancestor of b (the common ancestor opens
    // the coupling pass itself), relative to the fixed base (the root is
    // the common ancestor), neighbours.
    let s = Structure::from_urdf_str(&chain_urdf(12, 3)).unwrap();
    let links: Vec<String> = s.link_names().iter().map(|l| l.to_string()).collect();
    let mut rng = Lcg(7);
    for (a, b) in [(11, 4), (4, 11), (12, 0), (0, 12), (7, 6)] {
        let tasks = vec![
            random_task(&links[a], Some(&links[b]), &mut rng),
            random_task(&links[12], None, &mut rng),
        ];
        for options in routes().into_iter().take(3) {
            lockstep(&s, &tasks, &[], 200, options);
        }
    }
}

/// The box of [`talos_carries_a_box_along_a_line_keeping_its_grip`] on the
/// runtime: every tick's q̇ and γ equal to the sequential executor's, bit
/// for bit, and the grip the runtime reports held.
#[test]
fn talos_carries_the_box_on_the_runtime_bit_for_bit() {
    let _serial = serial();
    let s = robot("talos_data/robots/talos_reduced.urdf");
    let (q0, tasks, refs) = talos_box(&s);
    let damping = Damping::Uniform(1e-4);
    let n = std::num::NonZeroUsize::new(2).unwrap();
    for (placement, transport) in [
        (Placement::Threads(n), TransportKind::Iceoryx2),
        (Placement::Pcu, TransportKind::InProcess),
    ] {
        let route = format!("{placement} over {transport}");
        let options = Options {
            placement,
            transport,
            deadline: Duration::from_secs(5),
            ..Options::default()
        };
        let mut seq = Sequential::new(&s, &tasks, &damping).unwrap();
        let mut rt = Runtime::new(&s, &tasks, &damping, options).unwrap();
        seq.set_positions(&q0).unwrap();
        rt.set_positions(&q0).unwrap();
        for &(i, r) in &refs {
            seq.set_reference(i, r).unwrap();
            rt.set_reference(i, r).unwrap();
        }
        let mut worst = 0.0f64;
        for k in 0..2500 {
            let gamma = seq.tick(1e-3).unwrap().gamma;
            rt.tick(1e-3).unwrap();
            let same = (seq.velocities().iter().zip(rt.velocities()))
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "{route}, tick {k}: q̇ differs");
            assert_eq!(
                gamma.to_bits(),
                rt.gamma().to_bits(),
                "{route}, tick {k}: γ"
            );
            // As the PCU of the right gripper saw it, at the tick's start.
            if let Some(e) = rt.task_errors()[1] {
                worst = worst.max(e.position / 1e-3).max(e.orientation / 1e-3);
            }
        }
        assert!(worst < 1.0, "{route}: the grip moved {worst} mm (mrad)");
        let moved = s
            .link_pose(rt.positions(), "gripper_right_base_link")
            .unwrap();
        let before = s.link_pose(&q0, "gripper_right_base_link").unwrap();
        let d = (moved.translation.vector - before.translation.vector).norm();
        assert!(
            (d - 0.2).abs() < 2e-3,
            "{route}: the right gripper moved {d} m"
        );
        rt.close().unwrap();
    }
}

/// The built-in robot's right hand holding a pose relative to its left
/// (the right arm the a-path, the left the b-path) while the left reaches,
/// on `options`; returns the structure, the runtime after 5 ticks and the
/// sequential executor after the same 5.
fn coupled_faulty(options: Options) -> (Structure, Runtime, Sequential) {
    let s = Structure::default_robot();
    let q0: Vec<f64> = (0..s.dof()).map(|i| 0.1 + 0.05 * i as f64).collect();
    let rel =
        s.link_pose(&q0, "left_hand").unwrap().inverse() * s.link_pose(&q0, "right_hand").unwrap();
    let goal: Vec<f64> = q0.iter().map(|x| x + 0.1).collect();
    let gains = Gains::uniform(20.0).unwrap();
    let hold = |target| Reference::Pose {
        target,
        feedforward: Twist::zeros(),
        gains,
    };
    let tasks = vec![
        TaskSpec::new("left_hand", Task::of(TaskKind::Pose)),
        TaskSpec::relative("right_hand", "left_hand", Task::of(TaskKind::Pose)),
    ];
    let refs = vec![
        (0, hold(s.link_pose(&goal, "left_hand").unwrap())),
        (1, hold(rel)),
    ];
    let damping = Damping::Uniform(1e-3);
    let mut rt = Runtime::new(&s, &tasks, &damping, options).unwrap();
    let mut seq = Sequential::new(&s, &tasks, &damping).unwrap();
    rt.set_positions(&q0).unwrap();
    seq.set_positions(&q0).unwrap();
    for &(i, r) in &refs {
        rt.set_reference(i, r).unwrap();
        seq.set_reference(i, r).unwrap();
    }
    rt.run(5, 1e-3).unwrap();
    for _ in 0..5 {
        seq.tick(1e-3).unwrap();
    }
    (s, rt, seq)
}

/// Faults inside a relative task's coupled paths: a non-finite coupled
/// message (rejected by its receiver), a silent PCU on the b-path and one
/// on the a-path (named within the deadline): the fault stops every joint;
/// after `recover()` the ticks are those of the sequential executor that
/// ran the same ticks before (and stopped where the fault stopped the
/// runtime), bit for bit.
/// A locked joint on the b-path holds, bit for bit too.
#[test]
fn faults_in_the_coupled_paths_are_named_and_recovered_from() {
    let _serial = serial();
    let deadline = Duration::from_millis(500);
    let n = std::num::NonZeroUsize::new(2).unwrap();
    for (placement, transport) in [
        (Placement::Pcu, TransportKind::InProcess),
        (Placement::Threads(n), TransportKind::Iceoryx2),
    ] {
        let options = Options {
            placement,
            transport,
            deadline,
            ..Options::default()
        };
        let route = format!("{} over {}", options.placement, options.transport);
        for (victim, what, named, kind) in [
            // The b-path's coupled message up, poisoned: its parent rejects it.
            (
                "left_wrist_pitch",
                Injection::NonFinite,
                "left_wrist_yaw",
                FaultKind::NonFinite,
            ),
            (
                "left_elbow",
                Injection::Silence,
                "left_elbow",
                FaultKind::Timeout,
            ),
            (
                "right_elbow",
                Injection::Silence,
                "right_elbow",
                FaultKind::Timeout,
            ),
        ] {
            let (s, mut rt, mut seq) = coupled_faulty(options.clone());
            rt.inject(victim, what).unwrap();
            let t0 = std::time::Instant::now();
            match rt.tick(1e-3) {
                Err(Error::Fault { pcu, kind: k, .. }) => {
                    assert!(pcu == named && k == kind, "{route}, {victim}: {pcu} {k:?}")
                }
                other => panic!("{route}, {victim}: expected a fault, got {other:?}"),
            }
            assert!(t0.elapsed() < 2 * deadline + Duration::from_millis(300));
            assert!(rt.velocities().iter().all(|&v| v == 0.0));
            if what == Injection::Silence {
                // A silent PCU stays silent: the runtime cannot recover it.
                let _ = rt.close();
                continue;
            }
            rt.recover().unwrap();
            // The fault moved nothing; recover() stopped every joint.
            seq.stop();
            seq.set_positions(rt.positions()).unwrap();
            // A locked joint on the b-path, on both.
            seq.set_locked("left_elbow", true).unwrap();
            rt.set_locked("left_elbow", true).unwrap();
            let elbow = s.joint_index("left_elbow").unwrap();
            let held = rt.positions()[elbow];
            for k in 0..100 {
                rt.tick(1e-3).unwrap();
                seq.tick(1e-3).unwrap();
                let same = (seq.velocities().iter().zip(rt.velocities()))
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{route}: tick {k} after recover() differs");
            }
            assert_eq!(
                rt.positions()[elbow],
                held,
                "{route}: the locked joint moved"
            );
            rt.close().unwrap();
        }
    }
}
