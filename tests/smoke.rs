mod common;
use common::*;
use dpik::prelude::*;

#[test]
fn default_robot_dp_equals_oracle() {
    let s = Structure::default_robot();
    let mut tasks = vec![TaskSpec::new("left_hand", Task::of(TaskKind::Pose)), TaskSpec::new("right_hand", Task::of(TaskKind::Pose))];
    tasks[0].task.set_velocity(&[0.1, -0.2, 0.3, 0.4, 0.5, -0.6]).unwrap();
    tasks[1].task.set_velocity(&[0.0, 0.2, 0.1, -0.4, 0.3, 0.2]).unwrap();
    let q: Vec<f64> = (0..s.dof()).map(|i| 0.1 * i as f64 - 0.4).collect();
    let mu = vec![1e-3; s.dof()];
    let (eq, ec, g, c) = compare(&s, &q, &tasks, &mu);
    println!("{eq:e} {ec:e} {g} {c}");
    assert!(eq < 1e-9 && ec < 1e-9);
}
