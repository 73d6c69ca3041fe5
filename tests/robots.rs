//! Real robots from `example-robot-data` (installed by scripts/test): each
//! loads, and the DP equals the oracle (ALGORITHM.md §7).

mod common;
use common::*;
use dpik::prelude::*;

fn check(path: &str, tasks: &[(&str, TaskKind)], dof: usize) {
    let s = robot(path);
    assert_eq!(s.dof(), dof, "{path}: {:?}", s.joint_names());
    let mut rng = Lcg(dof as u64);
    let specs: Vec<TaskSpec> = tasks
        .iter()
        .map(|(link, kind)| {
            let mut t = Task::of(*kind);
            let theta: Vec<f64> = (0..t.rows()).map(|_| rng.sym()).collect();
            t.set_velocity(&theta).unwrap();
            TaskSpec::new(*link, t)
        })
        .collect();
    for trial in 0..5 {
        let q: Vec<f64> = s
            .joints()
            .iter()
            .map(|j| {
                let (lo, hi) = (j.limits.lower.max(-3.0), j.limits.upper.min(3.0));
                lo + (hi - lo) * rng.next()
            })
            .collect();
        let mu: Vec<f64> = (0..s.dof())
            .map(|_| 10f64.powf(-1.0 - 4.0 * rng.next()))
            .collect();
        let (e_q, e_c, gamma, cost) = compare(&s, &q, &specs, &mu);
        assert!(
            e_q < 1e-9 && e_c < 1e-9,
            "{path} trial {trial}: q̇ {e_q:e}, γ {gamma} vs {cost} ({e_c:e})"
        );
    }
}

#[test]
fn panda() {
    check(
        "panda_description/urdf/panda.urdf",
        &[("panda_hand_tcp", TaskKind::Pose)],
        9,
    );
}

#[test]
fn ur5() {
    check(
        "ur_description/urdf/ur5_robot.urdf",
        &[("tool0", TaskKind::Pose)],
        6,
    );
}

#[test]
fn talos_both_hands_and_both_feet() {
    let tasks = [
        ("gripper_left_base_link", TaskKind::Pose),
        ("gripper_right_base_link", TaskKind::Pose),
        ("left_sole_link", TaskKind::Pose),
        ("right_sole_link", TaskKind::Pose),
    ];
    check("talos_data/robots/talos_reduced.urdf", &tasks, 32);
    let s = robot("talos_data/robots/talos_reduced.urdf");
    assert!(!s.mimic_joints().is_empty() || s.dof() == 32);
}

#[test]
fn allegro_four_fingertips() {
    let tips = [
        "link_3.0_tip",
        "link_7.0_tip",
        "link_11.0_tip",
        "link_15.0_tip",
    ]
    .map(|l| (l, TaskKind::Position));
    check(
        "allegro_hand_description/urdf/allegro_right_hand.urdf",
        &tips,
        16,
    );
}

#[test]
fn solo_four_feet() {
    let feet = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"].map(|l| (l, TaskKind::Position));
    check("solo_description/robots/solo12.urdf", &feet, 12);
}

#[test]
fn a_reused_executor_follows_new_positions_exactly() {
    // Frames are recomputed only where a position or a parent pose changed:
    // change one joint at a time (the first, a middle one, the last) and the
    // tick must still equal a fresh oracle solve.
    let s = robot("panda_description/urdf/panda.urdf");
    let tasks = [TaskSpec::new("panda_hand_tcp", {
        let mut t = Task::of(TaskKind::Pose);
        t.set_velocity(&[0.1, -0.2, 0.3, 0.05, 0.1, -0.1]).unwrap();
        t
    })];
    let mu = vec![1e-4; s.dof()];
    let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
    let mut q = s.neutral();
    for (k, j) in [0usize, 3, 6, 0, 6].iter().enumerate() {
        q[*j] += 0.3 + 0.1 * k as f64;
        exec.set_positions(&q).unwrap();
        exec.tick(0.0).unwrap();
        let sol = dpik::oracle::solve(&s, &q, &tasks, &mu).unwrap();
        let e = common::rel(&exec.velocities(), sol.qdot.as_slice(), 1e-3);
        assert!(e < 1e-9, "step {k} (joint {j}): {e}");
        // A second velocity tick at the same positions: the same answer.
        let again = exec.tick(0.0).unwrap().gamma;
        assert!((again - sol.cost).abs() <= 1e-9 * sol.cost.abs().max(1e-12));
    }
}
