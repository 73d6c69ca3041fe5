//! One tick, side by side in one run: the sequential DP tick (forward
//! kinematics + up pass + down pass) and the best centralized route from the
//! same state (forward kinematics + stacked Jacobian + Cholesky of the smaller
//! normal system), and the forward kinematics alone, which both pay.
//! `scripts/bench` runs this and prints the README table.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use dpik::oracle::Centralized;
mod common;

use common::{chain, pose, robot};
use dpik::prelude::*;
use std::hint::black_box;
use std::time::Duration;

fn cases() -> Vec<(String, Structure, Vec<TaskSpec>)> {
    let load = robot;
    let position = |links: &[&str]| {
        links
            .iter()
            .map(|l| TaskSpec::new(*l, Task::of(TaskKind::Position)))
            .collect::<Vec<_>>()
    };
    let mut out = vec![
        (
            "panda".to_string(),
            load("panda_description/urdf/panda.urdf"),
            pose(&["panda_hand_tcp"]),
        ),
        (
            "ur5".into(),
            load("ur_description/urdf/ur5_robot.urdf"),
            pose(&["tool0"]),
        ),
        (
            "talos_4ee".into(),
            load("talos_data/robots/talos_reduced.urdf"),
            pose(&[
                "gripper_left_base_link",
                "gripper_right_base_link",
                "left_sole_link",
                "right_sole_link",
            ]),
        ),
        (
            "allegro_4tips".into(),
            load("allegro_hand_description/urdf/allegro_right_hand.urdf"),
            position(&[
                "link_3.0_tip",
                "link_7.0_tip",
                "link_11.0_tip",
                "link_15.0_tip",
            ]),
        ),
    ];
    for n in [7usize, 100, 1000, 100_000] {
        let s = chain(n);
        let tip = format!("l{n}");
        out.push((format!("chain_{n}"), s, pose(&[tip.as_str()])));
    }
    out
}

fn tick(c: &mut Criterion) {
    for (name, s, mut tasks) in cases() {
        for (i, t) in tasks.iter_mut().enumerate() {
            let theta: Vec<f64> = (0..t.task.rows())
                .map(|r| 0.1 * (r as f64 + 1.0) * if i % 2 == 0 { 1.0 } else { -1.0 })
                .collect();
            t.task.set_velocity(&theta).expect("θ̄");
        }
        let q: Vec<f64> = s
            .neutral()
            .iter()
            .enumerate()
            .map(|(i, x)| x + 0.1 * ((i % 5) as f64 - 2.0))
            .collect();
        let mu = vec![1e-4; s.dof()];
        let mut exec =
            Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).expect("executor");
        exec.set_positions(&q).expect("q");
        let mut central = Centralized::new(&s, &tasks, &mu).expect("centralized");
        let mut g = c.benchmark_group(format!("tick/{name}"));
        if s.dof() >= 1000 {
            g.sample_size(20);
        }
        g.warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        // A closed-loop tick: q advances by q̇ dt, so the down pass recomputes
        // every pose (the forward kinematics of the next tick; a PCU whose q
        // and parent pose did not change would skip it). dt = 1e-9 s keeps the
        // configuration where it is (it drifts by about 1e-3 over a run).
        g.bench_function(BenchmarkId::new("dp_sequential", s.dof()), |b| {
            b.iter(|| black_box(exec.tick(1e-9).expect("tick").gamma))
        });
        g.bench_function(BenchmarkId::new("centralized_cholesky", s.dof()), |b| {
            b.iter(|| black_box(central.step(black_box(&q)).expect("positive definite")[0]))
        });
        // The floor both routes share: the frames alone.
        g.bench_function(BenchmarkId::new("forward_kinematics", s.dof()), |b| {
            b.iter(|| central.forward_kinematics(black_box(&q)))
        });
        g.finish();
    }
}

criterion_group!(benches, tick);
criterion_main!(benches);
