//! `dpik`: the main job. With no arguments (`cargo run --release`), the
//! built-in Y-shaped robot reaches a pose with each hand by closed-loop IK,
//! one distributed DP tick per control period, on the actor runtime: one
//! thread per PCU, messages over iceoryx2 shared memory.

use dpik::prelude::*;
use std::process::ExitCode;

const HELP: &str = "dpik — distributed DP kinematic inversion for modular robots

USAGE:
    dpik [demo] [--transport iceoryx2|inproc|sequential]
                       the built-in robot reaches a pose with each hand
                       (default: the actor runtime over iceoryx2)
    dpik inspect FILE  load a URDF and print its PCU network
    dpik --help        this text

EXAMPLES:
    cargo run --release
    cargo run --release -- demo --transport inproc
    cargo run --release -- inspect robot.urdf";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>()
        .as_slice()
    {
        [] | ["demo"] => demo("iceoryx2"),
        ["demo", "--transport", t] | ["--transport", t] => demo(t),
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

fn demo(transport: &str) -> dpik::Result<()> {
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
    let gains = Gains::uniform(100.0).map_err(|source| dpik::Error::Task {
        index: 0,
        link: hands[0].into(),
        source,
    })?;
    let references: Vec<Reference> = hands
        .iter()
        .map(|h| {
            Ok(Reference::Pose {
                target: robot.link_pose(&goal, h)?,
                feedforward: Twist::zeros(),
                gains,
            })
        })
        .collect::<dpik::Result<_>>()?;
    for (h, r) in hands.iter().zip(&references) {
        if let Reference::Pose { target, .. } = r {
            let p = target.translation.vector;
            println!(
                "target {h}: position [{:.3}, {:.3}, {:.3}] m",
                p.x, p.y, p.z
            );
        }
    }
    let net = robot.network();
    println!(
        "{}: {} joints, {} PCUs ({} Y node), depth {}, messages of {} (up) and {} (down) bytes",
        robot.name(),
        robot.dof(),
        net.nodes.len(),
        net.counts().1,
        net.depth(),
        dpik::Up::SIZE,
        dpik::Down::SIZE
    );
    let damping = Damping::Uniform(1e-4);
    let dt = 1e-3;
    let started = std::time::Instant::now();
    let mut last_print = std::time::Instant::now();
    let mut progress = |tick: u64, pos: f64, rot: f64| {
        if tick.is_multiple_of(100) || last_print.elapsed().as_secs_f64() >= 1.0 {
            last_print = std::time::Instant::now();
            println!("tick {tick:>5}  t = {:.3} s  position error {pos:.3e} m  orientation error {rot:.3e} rad", tick as f64 * dt);
        }
    };
    let (reached, stats) = if transport == "sequential" {
        println!("executor: sequential (in-process, one tick = up pass + down pass)");
        let mut exec = Sequential::new(&robot, &tasks, &damping)?;
        exec.set_positions(&start)?;
        for (i, r) in references.iter().enumerate() {
            exec.set_reference(i, *r)?;
        }
        (exec.reach(dt, 20_000, 1e-6, 1e-6, &mut progress)?, None)
    } else {
        let kind: TransportKind = transport.parse().map_err(dpik::Error::Transport)?;
        println!("runtime: one thread per PCU, transport {transport}");
        let mut rt = Runtime::new(
            &robot,
            &tasks,
            &damping,
            Options {
                transport: kind,
                ..Options::default()
            },
        )?;
        rt.set_positions(&start)?;
        for (i, r) in references.iter().enumerate() {
            rt.set_reference(i, *r)?;
        }
        let reached = rt.reach(dt, 20_000, 1e-6, 1e-6, &mut progress)?;
        rt.stop()?;
        let stats = rt.stats();
        rt.close()?;
        (reached, Some(stats))
    };
    let wall = started.elapsed();
    println!(
        "{} after {} ticks: position error {:.2e} m, orientation error {:.2e} rad ({:.3} s of robot time, {:.1} ms of wall time)",
        if reached.converged { "reached" } else { "NOT reached" },
        reached.ticks,
        reached.position_error,
        reached.orientation_error,
        reached.ticks as f64 * dt,
        wall.as_secs_f64() * 1e3,
    );
    if let Some(s) = stats {
        println!(
            "tick latency: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; per tick {} messages, {} bytes (up {} B, down {} B each)",
            s.latency_p50_us, s.latency_p99_us, s.latency_max_us, s.messages_per_tick, s.bytes_per_tick, s.up_bytes, s.down_bytes
        );
    }
    if !reached.converged {
        return Err(dpik::Error::Transport(
            "the targets were not reached".into(),
        ));
    }
    Ok(())
}
