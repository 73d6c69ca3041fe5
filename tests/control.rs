//! Operational-space control (ALGORITHM.md §6) with the PCUs' trajectories and
//! joint limits: tracking a circle, reaching targets out of reach or beyond
//! the limits, the same on the actor runtime bit for bit.

mod common;

use dpik::motion::{self, Drive, Goal};
use dpik::prelude::*;
use nalgebra::{UnitQuaternion, Vector3};

const DT: f64 = 1e-3;

fn gains() -> Gains {
    Gains::uniform(50.0)
        .unwrap()
        .with_max_speeds(1.0, 0.5)
        .unwrap()
}

/// A circle of 0.1 m at 0.5 Hz through the tool's pose `now`, about `axis`.
fn circle(now: &Pose, axis: Vector3<f64>, start: Vector3<f64>) -> Trajectory {
    let centre = now.translation.vector - start * 0.1;
    let orientation = UnitQuaternion::from_rotation_matrix(&now.rotation);
    Trajectory::circle(centre, axis, start, 0.1, 0.5, orientation).unwrap()
}

/// Tracks circles (about `axis`, from the tool along `start`) with the tasks
/// in `circles` (others hold their pose) for 4 s at 1 kHz from `q0`; returns
/// each task's largest position error after the first second. The starting
/// configurations are away from singularities, where a circle of 0.1 m at
/// 0.5 Hz asks no joint for more than its speed limit.
fn track(
    s: &Structure,
    links: &[&str],
    circles: &[bool],
    q0: &[f64],
    (axis, start): (Vector3<f64>, Vector3<f64>),
) -> Vec<f64> {
    let tasks = common::pose_specs(links);
    let mut exec = Sequential::new(s, &tasks, &Damping::Uniform(1e-4)).unwrap();
    exec.set_positions(q0).unwrap();
    for (i, l) in links.iter().enumerate() {
        let now = s.link_pose(q0, l).unwrap();
        let r = if circles[i] {
            Reference::Track {
                trajectory: circle(&now, axis, start),
                gains: gains(),
            }
        } else {
            Reference::Pose {
                target: now,
                feedforward: Twist::zeros(),
                gains: gains(),
            }
        };
        exec.set_reference(i, r).unwrap();
    }
    let t = exec.track(DT, 4000, 1.0).unwrap();
    assert_eq!(t.ticks, 4000);
    t.tasks.iter().map(|e| e.max_position).collect()
}

#[test]
fn the_built_in_robot_tracks_a_circle_with_each_hand_to_a_millimetre() {
    let s = Structure::default_robot();
    let mut q0: Vec<f64> = (0..s.dof())
        .map(|i| if i % 4 == 3 { 0.6 } else { 0.1 })
        .collect();
    q0[s.joint_index("trunk_pitch").unwrap()] = 0.6;
    let plane = (Vector3::y(), Vector3::x());
    let e = track(&s, &["left_hand", "right_hand"], &[true, true], &q0, plane);
    assert!(e.iter().all(|&x| x < 1e-3), "{e:?}");
}

#[test]
fn panda_tracks_a_circle_to_a_millimetre() {
    let s = common::robot("panda_description/urdf/panda.urdf");
    let mut q0 = s.neutral();
    (q0[3], q0[5]) = (-1.5, 1.5);
    let e = track(
        &s,
        &["panda_hand_tcp"],
        &[true],
        &q0,
        (Vector3::x(), Vector3::y()),
    );
    assert!(e[0] < 1e-3, "{e:?}");
}

#[test]
fn talos_tracks_circles_with_both_hands_while_both_feet_hold() {
    let s = common::robot("talos_data/robots/talos_reduced.urdf");
    let mut q0 = s.neutral();
    for (name, q) in [
        ("arm_left_4_joint", -1.5),
        ("arm_right_4_joint", -1.5),
        ("arm_left_2_joint", 0.3),
        ("arm_right_2_joint", -0.3),
    ] {
        q0[s.joint_index(name).unwrap()] = q;
    }
    let links = [
        "gripper_left_base_link",
        "gripper_right_base_link",
        "left_sole_link",
        "right_sole_link",
    ];
    for plane in [(Vector3::x(), Vector3::y()), (Vector3::y(), Vector3::z())] {
        let e = track(&s, &links, &[true, true, false, false], &q0, plane);
        assert!(e.iter().all(|&x| x < 1e-3), "{plane:?}: {e:?}");
    }
}

/// Every joint within its limits (a URDF range where `lower < upper`).
fn within_limits(s: &Structure, q: &[f64]) -> Result<(), String> {
    for (j, x) in s.joints().iter().zip(q) {
        if let Some((lo, hi)) = j.limits.range() {
            if *x < lo || *x > hi {
                return Err(format!("{} at {x} outside [{lo}, {hi}]", j.name));
            }
        }
    }
    Ok(())
}

fn within_speed(s: &Structure, v: &[f64]) -> Result<(), String> {
    for (j, x) in s.joints().iter().zip(v) {
        if x.abs() > j.limits.velocity {
            return Err(format!(
                "{} at {x} rad/s over {}",
                j.name, j.limits.velocity
            ));
        }
    }
    Ok(())
}

/// Reaches `target` (a position) with `link` from `q0` with gains `g`,
/// checking after every tick that no joint is past a position or speed limit.
fn reach_position(
    s: &Structure,
    link: &str,
    q0: &[f64],
    target: Vector3<f64>,
    g: Gains,
    exec_on: &str,
) -> (motion::Reached, Vec<f64>) {
    let tasks = [TaskSpec::new(link, Task::of(TaskKind::Position))];
    let reference = Reference::Pose {
        target: Pose::from_parts(target.into(), Default::default()),
        feedforward: Twist::zeros(),
        gains: g,
    };
    let goal = Goal::new(1e-5, 1e-4, 20_000);
    let mut check = |_: &motion::TickState<'_>, d: &dyn Drive| {
        within_limits(s, &d.positions()).unwrap();
        within_speed(s, &d.velocities()).unwrap();
        true
    };
    let damping = Damping::Uniform(1e-4);
    if exec_on == "sequential" {
        let mut exec = Sequential::new(s, &tasks, &damping).unwrap();
        exec.set_positions(q0).unwrap();
        exec.set_reference(0, reference).unwrap();
        let r = motion::reach(&mut exec, DT, &goal, &mut check).unwrap();
        (r, exec.positions())
    } else {
        let options = Options {
            transport: TransportKind::InProcess,
            deadline: std::time::Duration::from_secs(5),
            ..Options::default()
        };
        let mut rt = Runtime::new(s, &tasks, &damping, options).unwrap();
        rt.set_positions(q0).unwrap();
        rt.set_reference(0, reference).unwrap();
        let r = motion::reach(&mut rt, DT, &goal, &mut check).unwrap();
        let q = rt.positions().to_vec();
        rt.close().unwrap();
        (r, q)
    }
}

/// First-order optimality of `min ‖target − x(q)‖²` within the joints'
/// limits: the gradient `g = Jᵀ e` (nearly) vanishes on joints away from
/// their limits and points out of the range on joints at one.
fn assert_best_reachable(s: &Structure, link: &str, q: &[f64], target: Vector3<f64>) {
    let x = s.link_pose(q, link).unwrap().translation.vector;
    let e = target - x;
    let j = s.jacobian(q, link, &Pose::identity()).unwrap();
    let scale = e.norm() * j.norm();
    for (k, joint) in s.joints().iter().enumerate() {
        let g: f64 = (0..3).map(|r| j[(r + 3, k)] * e[r]).sum();
        let (near_lower, near_upper) = match joint.limits.range() {
            Some((lo, hi)) => {
                // The bounds are exact: a joint at its limit is on it.
                let margin = 1e-9 * (hi - lo);
                (q[k] - lo < margin, hi - q[k] < margin)
            }
            None => (false, false),
        };
        if near_lower {
            assert!(
                g < 2e-2 * scale,
                "{} at its lower limit wants lower: {g}",
                joint.name
            );
        } else if near_upper {
            assert!(
                g > -2e-2 * scale,
                "{} at its upper limit wants higher: {g}",
                joint.name
            );
        } else {
            assert!(
                g.abs() < 2e-2 * scale,
                "{}: gradient {g} of {scale}",
                joint.name
            );
        }
    }
}

#[test]
fn a_target_out_of_reach_ends_at_the_best_reachable_pose_and_is_reported() {
    let s = common::robot("panda_description/urdf/panda.urdf");
    let mut q0 = s.neutral();
    (q0[3], q0[5]) = (-1.5, 1.5);
    for target in [Vector3::new(0.0, 0.0, 2.0), Vector3::new(1.5, 0.0, 0.4)] {
        for on in ["sequential", "inproc"] {
            let (r, q) = reach_position(&s, "panda_hand_tcp", &q0, target, gains(), on);
            assert!(!r.converged && r.unreachable, "{on} {target:?}: {r:?}");
            assert!(r.position_error > 0.3, "{r:?}");
            assert_best_reachable(&s, "panda_hand_tcp", &q, target);
        }
    }
}

#[test]
fn a_joint_driven_into_its_limits_is_held_there_reported_and_never_past_them() {
    // The built-in robot with its left elbow limited to ±0.2 rad, asked for
    // the hand's position with the elbow at 1.2 rad, by a fast loop.
    let (before, after) = dpik::DEFAULT_ROBOT_URDF
        .split_once(r#"<joint name="left_elbow""#)
        .unwrap();
    let after = after.replacen(
        r#"<limit lower="-2.8" upper="2.8""#,
        r#"<limit lower="-0.2" upper="0.2""#,
        1,
    );
    let urdf = format!(r#"{before}<joint name="left_elbow"{after}"#);
    let s = Structure::from_urdf_str(&urdf).unwrap();
    let elbow = s.joint_index("left_elbow").unwrap();
    assert_eq!(s.joints()[elbow].limits.range(), Some((-0.2, 0.2)));
    let limited = s
        .joints()
        .iter()
        .filter(|j| j.limits.range() == Some((-0.2, 0.2)));
    assert_eq!(limited.count(), 1, "only the elbow");
    let mut bent = vec![0.1; s.dof()];
    bent[elbow] = 1.2;
    let target = s.link_pose(&bent, "left_hand").unwrap().translation.vector;
    let q0 = vec![0.1; s.dof()];
    let fast = Gains::uniform(200.0).unwrap();
    for on in ["sequential", "inproc"] {
        let (r, q) = reach_position(&s, "left_hand", &q0, target, fast, on);
        assert!(r.held > 0, "{on}: the limits were met, and counted: {r:?}");
        within_limits(&s, &q).unwrap();
        if r.converged {
            // Other joints made up for the elbow.
            assert!(r.position_error <= 1e-5);
        } else {
            assert!(r.unreachable, "{on}: {r:?}");
            assert_best_reachable(&s, "left_hand", &q, target);
        }
    }
}

#[test]
fn velocity_ticks_ignore_limits_and_stay_the_exact_optimum() {
    // dt = 0 computes the unconstrained optimum; nothing moves.
    let s = common::robot("panda_description/urdf/panda.urdf");
    let mut task = Task::of(TaskKind::Pose);
    task.set_velocity(&[0.0, 0.0, 30.0, 20.0, 0.0, 0.0])
        .unwrap();
    let tasks = [TaskSpec::new("panda_hand_tcp", task)];
    let (e_q, e_c, _, _) = common::compare(&s, &s.neutral(), &tasks, &[1e-4; 9]);
    assert!(e_q < 1e-9 && e_c < 1e-9, "{e_q} {e_c}");
}

#[test]
fn tracking_on_the_runtime_equals_the_sequential_executor_bit_for_bit() {
    let s = Structure::default_robot();
    let links = ["left_hand", "right_hand"];
    let tasks = common::pose_specs(&links);
    let q0: Vec<f64> = (0..s.dof())
        .map(|i| if i % 4 == 3 { 0.6 } else { 0.1 })
        .collect();
    let left = s.link_pose(&q0, links[0]).unwrap();
    let right = s.link_pose(&q0, links[1]).unwrap();
    let lift = |p: &Pose, dz: f64| {
        let mut p = *p;
        p.translation.vector.z += dz;
        p
    };
    // A circle on one hand, timed waypoints (more than one command's worth)
    // on the other.
    let points: Vec<Waypoint> = (0..7)
        .map(|k| Waypoint::new(0.1 * k as f64, &lift(&right, 0.01 * (k % 3) as f64)))
        .collect();
    let references = [
        Reference::Track {
            trajectory: circle(&left, Vector3::z(), Vector3::x()),
            gains: gains(),
        },
        Reference::Track {
            trajectory: Trajectory::waypoints(&points).unwrap(),
            gains: gains(),
        },
    ];
    let damping = Damping::Uniform(1e-4);
    let mut exec = Sequential::new(&s, &tasks, &damping).unwrap();
    exec.set_positions(&q0).unwrap();
    let options = Options {
        transport: TransportKind::InProcess,
        deadline: std::time::Duration::from_secs(5),
        ..Options::default()
    };
    let mut rt = Runtime::new(&s, &tasks, &damping, options).unwrap();
    rt.set_positions(&q0).unwrap();
    for (i, r) in references.iter().enumerate() {
        exec.set_reference(i, *r).unwrap();
        rt.set_reference(i, *r).unwrap();
    }
    for tick in 0..800 {
        exec.tick(DT).unwrap();
        rt.tick(DT).unwrap();
        assert_eq!(exec.positions(), rt.positions(), "tick {tick}");
        assert_eq!(exec.velocities(), rt.velocities(), "tick {tick}");
    }
    rt.close().unwrap();
}

#[test]
fn a_settle_time_that_is_not_a_time_is_refused_before_any_tick() {
    let s = Structure::default_robot();
    let tasks = common::pose_specs(&["left_hand"]);
    let mut exec = Sequential::new(&s, &tasks, &Damping::default()).unwrap();
    for settle in [f64::NAN, -1.0, f64::INFINITY] {
        let e = exec.track(DT, 10, settle).unwrap_err();
        assert!(
            matches!(e, dpik::Error::Value { value, .. } if value.to_bits() == settle.to_bits()),
            "{e}"
        );
        assert!(e.to_string().contains("settle time"), "{e}");
    }
    assert_eq!(exec.track(DT, 10, 0.0).unwrap().ticks, 10);
}
