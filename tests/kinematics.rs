//! Forward kinematics and Jacobians against finite differences (ALGORITHM.md §7).

mod common;
use common::*;
use dpik::nalgebra::{DMatrix, Vector3};
use dpik::prelude::*;

/// Finite-difference Jacobian of the tool point: angular rows from the
/// rotation change (world axes), linear rows from the position change.
fn fd_jacobian(s: &Structure, q: &[f64], link: &str, tool: &Pose) -> DMatrix<f64> {
    let h = 1e-6;
    let mut jac = DMatrix::zeros(6, s.dof());
    for j in 0..s.dof() {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[j] += h;
        qm[j] -= h;
        let t0 = s.link_pose(q, link).unwrap() * tool;
        let tp = s.link_pose(&qp, link).unwrap() * tool;
        let tm = s.link_pose(&qm, link).unwrap() * tool;
        // ω = vee(Ṙ Rᵀ), Ṙ by central differences (an angle-axis of the tiny
        // rotation would lose digits in acos).
        let wm = (tp.rotation.matrix() - tm.rotation.matrix()) / (2.0 * h)
            * t0.rotation.matrix().transpose();
        let w = Vector3::new(
            wm[(2, 1)] - wm[(1, 2)],
            wm[(0, 2)] - wm[(2, 0)],
            wm[(1, 0)] - wm[(0, 1)],
        ) * 0.5;
        let v: Vector3<f64> = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
        for r in 0..3 {
            jac[(r, j)] = w[r];
            jac[(r + 3, j)] = v[r];
        }
    }
    jac
}

#[test]
fn jacobians_match_finite_differences_on_trees_and_the_default_robot() {
    let (xml, links) = tree_urdf(40, 11);
    let tree = Structure::from_urdf_str(&xml).unwrap();
    let robot = Structure::default_robot();
    let tool = Pose::from_parts(
        dpik::nalgebra::Translation3::new(0.05, -0.1, 0.2),
        dpik::nalgebra::Rotation3::from_euler_angles(0.3, 0.1, -0.2),
    );
    for (s, names) in [
        (&tree, links.clone()),
        (
            &robot,
            vec!["left_hand".to_string(), "right_hand".into(), "chest".into()],
        ),
    ] {
        let mut rng = Lcg(5);
        let q: Vec<f64> = (0..s.dof()).map(|_| 2.0 * rng.sym()).collect();
        for link in names.iter().step_by(3) {
            let analytic = s.jacobian(&q, link, &tool).unwrap();
            let numeric = fd_jacobian(s, &q, link, &tool);
            let err = (&analytic - &numeric).abs().max();
            assert!(
                err < 1e-7,
                "{link}: Jacobian differs from finite differences by {err:e}"
            );
        }
    }
}

#[test]
fn pcu_forward_kinematics_matches_the_structure_on_a_deep_chain() {
    // The PCUs' pose path (rotation matrices, axis-specialized) against the
    // structure's (quaternions): 1000 joints with general axes, where
    // compounding rounding would show.
    let s = Structure::from_urdf_str(&chain_urdf(1000, 9)).unwrap();
    let mut rng = Lcg(9);
    let q: Vec<f64> = (0..s.dof()).map(|_| 3.0 * rng.sym()).collect();
    let tip = format!("l{}", s.dof());
    let mut exec = Sequential::new(
        &s,
        &[TaskSpec::new(tip.as_str(), Task::of(TaskKind::Pose))],
        &Damping::Uniform(1e-3),
    )
    .unwrap();
    exec.set_positions(&q).unwrap();
    let dp = exec.tool_pose(0).unwrap();
    let reference = s.link_pose(&q, &tip).unwrap();
    let dr = (dp.rotation.matrix() - reference.rotation.matrix()).norm();
    let dt = (dp.translation.vector - reference.translation.vector).norm();
    assert!(
        dr < 1e-11 && dt < 1e-11,
        "rotation {dr:e}, translation {dt:e}"
    );
}

#[test]
fn integrating_the_dp_velocity_moves_the_tool_as_asked() {
    // One small closed-form step: x(q + q̇ dt) − x(q) ≈ J q̇ dt; the DP's q̇
    // realizes the asked tool twist where the task is reachable.
    let s = Structure::default_robot();
    let mut task = Task::of(TaskKind::Position);
    task.set_velocity(&[0.02, -0.01, 0.03]).unwrap();
    let mut exec = Sequential::new(
        &s,
        &[TaskSpec::new("left_hand", task)],
        &Damping::Uniform(1e-8),
    )
    .unwrap();
    let q0: Vec<f64> = (0..s.dof()).map(|i| 0.3 + 0.05 * i as f64).collect();
    exec.set_positions(&q0).unwrap();
    let before = exec.tool_pose(0).unwrap().translation.vector;
    let dt = 1e-4;
    exec.tick(dt).unwrap();
    let after = exec.tool_pose(0).unwrap().translation.vector;
    let v = (after - before) / dt;
    assert!(
        (v - Vector3::new(0.02, -0.01, 0.03)).norm() < 1e-5,
        "tool moved at {v:?}"
    );
    // And the executor's q is the Structure's: its pose matches the FK.
    let fk = s
        .link_pose(&exec.positions(), "left_hand")
        .unwrap()
        .translation
        .vector;
    assert!((fk - after).norm() < 1e-12);
}
