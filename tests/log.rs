//! MCAP logs written through the closed loop, read back: complete after a PCU
//! fault (the CLI tests cover a normal end and Ctrl-C).

mod common;

use common::mcap_log::Log;
use dpik::motion::{self, Goal};
use dpik::prelude::*;
use dpik::{EventKind, Injection, Recorded, Recorder, Telemetry};

#[test]
fn a_log_is_complete_after_a_pcu_fault() {
    let s = Structure::default_robot();
    let links = ["left_hand", "right_hand"];
    let tasks = common::pose_specs(&links);
    let options = Options {
        transport: TransportKind::InProcess,
        deadline: std::time::Duration::from_secs(5),
        ..Options::default()
    };
    let mut rt = Runtime::new(&s, &tasks, &Damping::Uniform(1e-4), options).unwrap();
    let q0 = vec![0.2; s.dof()];
    rt.set_positions(&q0).unwrap();
    let mut goal = q0.clone();
    goal[3] = 0.5;
    for (i, l) in links.iter().enumerate() {
        let target = s.link_pose(&goal, l).unwrap();
        let gains = Gains::uniform(20.0).unwrap();
        rt.set_reference(
            i,
            Reference::Pose {
                target,
                feedforward: Twist::zeros(),
                gains,
            },
        )
        .unwrap();
    }
    let path = std::env::temp_dir().join(format!("dpik-fault-{}.mcap", std::process::id()));
    let mut log = Recorder::new(Telemetry::new(&s, Some(&path), None).unwrap(), &tasks);
    // 50 ticks, logged; then a PCU sends NaN and the next tick faults.
    let goal = Goal::new(1e-12, 1e-12, 50);
    let first = motion::reach(
        &mut Recorded::new(&mut rt, Some(&mut log)),
        1e-3,
        &goal,
        |_, _| true,
    )
    .unwrap();
    assert_eq!(first.ticks, 50);
    rt.inject("left_elbow", Injection::NonFinite).unwrap();
    let fault = motion::reach(
        &mut Recorded::new(&mut rt, Some(&mut log)),
        1e-3,
        &goal,
        |_, _| true,
    )
    .unwrap_err();
    assert!(matches!(fault, dpik::Error::Fault { .. }), "{fault}");
    assert!(
        rt.velocities().iter().all(|v| *v == 0.0),
        "every joint stopped"
    );
    log.event(EventKind::Fault, &fault.to_string()).unwrap();
    log.finish().unwrap();
    rt.close().unwrap();
    let l = Log::read(&path);
    assert_eq!(l.check_ticks(), 50);
    let faults = l.events("fault");
    assert_eq!(faults.len(), 1);
    // The elbow's parent received the NaN and raised the fault.
    let message = faults[0]["message"].as_str().unwrap();
    assert!(
        message.contains("'left_upper_arm_yaw'") && message.contains("non-finite"),
        "{message}"
    );
    std::fs::remove_file(&path).unwrap();
}
