//! MCAP logs written through the closed loop, read back: complete after a PCU
//! fault (the CLI tests cover a normal end and Ctrl-C).

mod common;

use common::mcap_log::Log;
use dpik::motion::{self, Drive, Goal, TickState};
use dpik::prelude::*;
use dpik::runtime::{Injection, McapLog, TaskLog};

fn log_tick(log: &mut McapLog, offset: u64, s: &TickState<'_>, d: &dyn Drive, links: &[&str]) {
    let tasks: Vec<TaskLog<'_>> = links
        .iter()
        .zip(s.errors)
        .map(|(l, e)| TaskLog {
            link: l,
            target: None,
            error: *e,
        })
        .collect();
    let tick = offset + s.tick;
    log.closed_loop_tick(tick, tick as f64 * 1e-3, s, d, &tasks)
        .unwrap();
}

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
    let mut log = McapLog::create(&path, &s).unwrap();
    // 50 ticks, logged; then a PCU sends NaN and the next tick faults.
    let first = motion::reach(&mut rt, 1e-3, &Goal::new(1e-12, 1e-12, 50), |st, d| {
        log_tick(&mut log, 0, st, d, &links);
        true
    })
    .unwrap();
    assert_eq!(first.ticks, 50);
    rt.inject("left_elbow", Injection::NonFinite).unwrap();
    let fault = motion::reach(&mut rt, 1e-3, &Goal::new(1e-12, 1e-12, 50), |st, d| {
        log_tick(&mut log, 50, st, d, &links);
        true
    })
    .unwrap_err();
    assert!(matches!(fault, dpik::Error::Fault { .. }), "{fault}");
    assert!(
        rt.velocities().iter().all(|v| *v == 0.0),
        "every joint stopped"
    );
    log.event(51, 0.051, "fault", &fault.to_string()).unwrap();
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
