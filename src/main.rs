//! `dpik`: the main job. With no arguments (`cargo run --release`), the
//! built-in Y-shaped robot reaches a pose with each hand by closed-loop IK,
//! one distributed DP tick per control period, on the sequential executor.

use dpik::prelude::*;
use std::process::ExitCode;

const HELP: &str = "dpik — distributed DP kinematic inversion for modular robots

USAGE:
    dpik [demo]        the built-in robot reaches a pose with each hand
    dpik inspect FILE  load a URDF and print its PCU network
    dpik --help        this text

EXAMPLES:
    cargo run --release
    cargo run --release -- inspect robot.urdf";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>()
        .as_slice()
    {
        [] | ["demo"] => demo(),
        ["inspect", file] => inspect(file),
        ["--help"] | ["-h"] | ["help"] => {
            println!("{HELP}");
            Ok(())
        }
        _ => {
            eprintln!("dpik: unknown arguments {args:?}\n\n{HELP}");
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dpik: {e}");
            ExitCode::FAILURE
        }
    }
}

fn inspect(file: &str) -> dpik::Result<()> {
    let s = Structure::from_urdf_file(file)?;
    let net = s.network();
    let (joints, ys, _) = net.counts();
    println!(
        "{}: {} joints, {} joint PCUs, {} Y nodes, depth {}",
        s.name(),
        s.dof(),
        joints,
        ys,
        net.depth()
    );
    println!(
        "messages: up {} bytes, down {} bytes, for any structure",
        dpik::Up::SIZE,
        dpik::Down::SIZE
    );
    let mut depth = vec![0usize; net.nodes.len()];
    for (i, n) in net.nodes.iter().enumerate() {
        if let Some(p) = n.parent {
            depth[i] = depth[p] + 1;
        }
        let kind = match n.kind {
            dpik::PcuKind::Root => "root",
            dpik::PcuKind::Joint { .. } => "joint",
            dpik::PcuKind::YNode { .. } => "Y node",
        };
        println!("{}{} ({kind})", "  ".repeat(depth[i]), n.name);
    }
    if !s.mimic_joints().is_empty() {
        println!(
            "mimic joints, driven as independent joints: {}",
            s.mimic_joints().join(", ")
        );
    }
    Ok(())
}

fn demo() -> dpik::Result<()> {
    let robot = Structure::default_robot();
    let hands = ["left_hand", "right_hand"];
    // Targets the robot can reach: the hands' poses at another configuration.
    let goal: Vec<f64> = (0..robot.dof())
        .map(|i| 0.5 * ((i as f64) * 0.7).sin())
        .collect();
    let start: Vec<f64> = (0..robot.dof())
        .map(|i| if i % 4 == 3 { 0.6 } else { 0.1 })
        .collect();
    let tasks: Vec<TaskSpec> = hands
        .iter()
        .map(|h| TaskSpec::new(*h, Task::of(TaskKind::Pose)))
        .collect();
    let mut exec = Sequential::new(&robot, &tasks, &Damping::Uniform(1e-4))?;
    exec.set_positions(&start)?;
    let gains = Gains::uniform(100.0).map_err(|source| dpik::Error::Task {
        index: 0,
        link: hands[0].into(),
        source,
    })?;
    for (i, h) in hands.iter().enumerate() {
        let target = robot.link_pose(&goal, h)?;
        let p = target.translation.vector;
        println!(
            "target {h}: position [{:.3}, {:.3}, {:.3}] m",
            p.x, p.y, p.z
        );
        exec.set_reference(
            i,
            Reference::Pose {
                target,
                feedforward: Twist::zeros(),
                gains,
            },
        )?;
    }
    let net = exec.network();
    println!(
        "{}: {} joints, {} PCUs ({} Y node), depth {}, messages of {} and {} bytes",
        robot.name(),
        robot.dof(),
        net.nodes.len(),
        net.counts().1,
        net.depth(),
        dpik::Up::SIZE,
        dpik::Down::SIZE
    );
    let dt = 1e-3;
    let started = std::time::Instant::now();
    let reached = exec.reach(dt, 20_000, 1e-6, 1e-6, |tick, pos, rot| {
        if tick % 100 == 0 {
            println!("tick {tick:>5}  t = {:.3} s  position error {pos:.3e} m  orientation error {rot:.3e} rad", tick as f64 * dt);
        }
    })?;
    let wall = started.elapsed();
    for (i, h) in hands.iter().enumerate() {
        if let Some((rot, pos)) = exec.pose_error(i)? {
            println!("{h}: position error {pos:.2e} m, orientation error {rot:.2e} rad");
        }
    }
    println!(
        "{} after {} ticks ({:.3} s of robot time, {:.1} ms of wall time, {:.2} µs per tick)",
        if reached.converged {
            "reached"
        } else {
            "NOT reached"
        },
        reached.ticks,
        reached.ticks as f64 * dt,
        wall.as_secs_f64() * 1e3,
        wall.as_secs_f64() * 1e6 / reached.ticks.max(1) as f64
    );
    Ok(())
}
