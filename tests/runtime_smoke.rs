use dpik::prelude::*;

#[test]
fn smoke() {
    for transport in [TransportKind::InProcess, TransportKind::Iceoryx2] {
        let s = Structure::default_robot();
        let hands = ["left_hand", "right_hand"];
        let tasks: Vec<TaskSpec> = hands.iter().map(|h| TaskSpec::new(*h, Task::of(TaskKind::Pose))).collect();
        let damping = Damping::Uniform(1e-4);
        let mut seq = Sequential::new(&s, &tasks, &damping).unwrap();
        let mut rt = Runtime::new(&s, &tasks, &damping, Options { transport, cpus: std::env::var("PIN").ok().map(|_| vec![0]), ..Options::default() }).unwrap();
        let goal: Vec<f64> = (0..s.dof()).map(|i| 0.5 * ((i as f64) * 0.7).sin()).collect();
        let start: Vec<f64> = (0..s.dof()).map(|i| if i % 4 == 3 { 0.6 } else { 0.1 }).collect();
        seq.set_positions(&start).unwrap();
        rt.set_positions(&start).unwrap();
        for (i, h) in hands.iter().enumerate() {
            let r = Reference::Pose { target: s.link_pose(&goal, h).unwrap(), feedforward: Twist::zeros(), gains: Gains::uniform(100.0).unwrap() };
            seq.set_reference(i, r).unwrap();
            rt.set_reference(i, r).unwrap();
        }
        let t0 = std::time::Instant::now();
        for k in 0..200 {
            let g = seq.tick(1e-3).unwrap().gamma;
            rt.tick(1e-3).unwrap();
            assert_eq!(seq.velocities(), rt.velocities(), "{transport:?} tick {k}");
            assert_eq!(g.to_bits(), rt.gamma().to_bits());
        }
        println!("{transport:?}: {:?} per tick, {:?}", t0.elapsed() / 200, rt.stats());
        rt.close().unwrap();
    }
}
