//! Closed-loop IK (ALGORITHM.md §6) on the built-in robot converges.

use dpik::prelude::*;

#[test]
fn the_default_robot_reaches_two_hand_poses_to_a_micrometre() {
    let robot = Structure::default_robot();
    let hands = ["left_hand", "right_hand"];
    let tasks: Vec<TaskSpec> = hands
        .iter()
        .map(|h| TaskSpec::new(*h, Task::of(TaskKind::Pose)))
        .collect();
    let mut exec = Sequential::new(&robot, &tasks, &Damping::Uniform(1e-4)).unwrap();
    let start: Vec<f64> = (0..robot.dof())
        .map(|i| if i % 4 == 3 { 0.6 } else { 0.1 })
        .collect();
    exec.set_positions(&start).unwrap();
    let goal: Vec<f64> = (0..robot.dof())
        .map(|i| 0.5 * ((i as f64) * 0.7).sin())
        .collect();
    let mut targets = Vec::new();
    for (i, h) in hands.iter().enumerate() {
        let target = robot.link_pose(&goal, h).unwrap();
        targets.push(target);
        exec.set_reference(
            i,
            Reference::Pose {
                target,
                feedforward: Twist::zeros(),
                gains: Gains::uniform(100.0).unwrap(),
            },
        )
        .unwrap();
    }
    let initial = exec.pose_error(0).unwrap().unwrap();
    assert!(
        initial.position > 0.1,
        "the start is far from the target: {initial:?}"
    );
    let r = exec.reach(1e-3, 5000, 1e-6, 1e-6, |_, _| {}).unwrap();
    assert!(r.converged, "{r:?}");
    // Checked independently: the structure's FK at the executor's q.
    let q = exec.positions();
    for (h, target) in hands.iter().zip(&targets) {
        let at = robot.link_pose(&q, h).unwrap();
        let e = dpik::pose_error(&at, target);
        assert!(
            e.fixed_rows::<3>(3).norm() < 1e-6 && e.fixed_rows::<3>(0).norm() < 1e-6,
            "{h}: {e:?}"
        );
    }
}
