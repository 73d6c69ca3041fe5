//! `dpik`: the main job. With no arguments (`cargo run --release`), the
//! built-in Y-shaped robot reaches a pose with each hand and then tracks a
//! circle with each, by closed-loop IK, one distributed DP tick per control
//! period, on the actor runtime: one thread per PCU, messages over iceoryx2
//! shared memory. `dpik run ROBOT.urdf …` drives any robot; `dpik inspect`
//! shows its PCU network.

mod args;
mod session;

use args::{Command, RunArgs, TrackArg};
use dpik::prelude::*;
use session::{Outcome, Plan};
use std::process::ExitCode;

const HELP: &str = "dpik — distributed DP kinematic inversion for modular robots

USAGE:
    dpik [demo] [OPTIONS]            the built-in robot reaches a pose with each hand,
                                     then tracks a circle with each
    dpik run ROBOT.urdf --task … [--track …] [OPTIONS]
                                     reach targets, then track trajectories
    dpik inspect ROBOT.urdf [--task …]
                                     the PCU network: joints, Y nodes, tasks, message sizes
    dpik --help                      this text

TASKS AND TRAJECTORIES (positions in m in the root link's frame, quaternions x,y,z,w):
    --task LINK:pose:X,Y,Z,QX,QY,QZ,QW    reach a pose (LINK:pose alone: hold it)
    --task LINK:position:X,Y,Z            reach a position (orientation free)
    --task LINK:orientation:QX,QY,QZ,QW   reach an orientation (position free)
    --track LINK:circle:RADIUS,FREQ[,AX,AY,AZ]
                                     after reaching, a circle of RADIUS m at FREQ Hz about
                                     the axis (default z) from where LINK is
    --track LINK:line:X,Y,Z,QX,QY,QZ,QW,SECONDS
                                     after reaching, a straight line to that pose

OPTIONS:
    --period 1ms          tick period (also 500us, 0.002s)
    --ticks N             most ticks to reach; ticks to track (default: 20000; two turns)
    --transport T         iceoryx2 (default: one thread per PCU over shared memory),
                          inproc (threads, in-process channels) or sequential
    --mcap FILE           log every tick to FILE (MCAP, opens in Foxglove)
    --damping MU          joint damping μ (default 1e-4)
    --gain K              closed-loop gain, 1/s (default 50)
    --tol M               position tolerance, m (default 1e-5)
    --tol-rot RAD         orientation tolerance, rad (default 1e-4)
    --max-speed V         bound of the feedback's linear speed, m/s (default 0.5)
    --max-rate W          bound of the feedback's angular speed, rad/s (default 1)
    --quiet               print only errors

EXIT CODES:
    0 done · 1 the run failed (a PCU fault, the transport, the log) · 2 bad arguments
    or input (URDF, link names) · 3 a target was not reached · 130 interrupted (Ctrl-C)

EXAMPLES:
    cargo run --release
    dpik demo --transport inproc --mcap demo.mcap
    dpik run panda.urdf --task panda_hand_tcp:position:0.4,0.2,0.5 --mcap run.mcap
    dpik run panda.urdf --task panda_hand_tcp:pose --track panda_hand_tcp:circle:0.1,0.5
    dpik inspect talos.urdf --task gripper_left_base_link:pose";

/// Errors in what the user gave, as opposed to failures of the run.
fn is_input_error(e: &dpik::Error) -> bool {
    !matches!(
        e,
        dpik::Error::Fault { .. }
            | dpik::Error::Transport(_)
            | dpik::Error::Closed
            | dpik::Error::Refused { .. }
            | dpik::Error::Log { .. }
    )
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let command = match args::parse(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("dpik: error: {e}");
            return ExitCode::from(2);
        }
    };
    let result = match command {
        Command::Help => {
            println!("{HELP}");
            return ExitCode::SUCCESS;
        }
        Command::Demo(a) => demo(a),
        Command::Run(a) => run(a),
        Command::Inspect(a) => inspect(&a).map(|()| Outcome::Done),
    };
    match result {
        Ok(Outcome::Done) => ExitCode::SUCCESS,
        Ok(Outcome::NotReached) => ExitCode::from(3),
        Ok(Outcome::Interrupted) => ExitCode::from(130),
        Err(e) => {
            eprintln!("dpik: error: {e}");
            ExitCode::from(if is_input_error(&e) { 2 } else { 1 })
        }
    }
}

fn load(a: &RunArgs) -> dpik::Result<Structure> {
    match &a.urdf {
        Some(path) => Structure::from_urdf_file(path),
        None => Ok(Structure::default_robot()),
    }
}

fn describe(robot: &Structure) {
    let net = robot.network();
    let (joints, ys, _) = net.counts();
    println!(
        "{}: {} joints, {} joint PCUs, {} Y node(s), depth {}; messages of {} (up) and {} (down) bytes for any structure",
        robot.name(),
        robot.dof(),
        joints,
        ys,
        net.depth(),
        dpik::Up::SIZE,
        dpik::Down::SIZE
    );
}

fn run(a: RunArgs) -> dpik::Result<Outcome> {
    let robot = load(&a)?;
    let quiet = a.quiet;
    let plan = Plan::from_args(robot, a)?;
    if !quiet {
        describe(&plan.robot);
    }
    session::execute(&plan)
}

/// The built-in robot: both hands reach poses it can reach (the hands' poses
/// at another configuration), then each tracks a circle of 5 cm at 0.5 Hz.
fn demo(a: RunArgs) -> dpik::Result<Outcome> {
    let robot = Structure::default_robot();
    let hands = ["left_hand", "right_hand"];
    let goal: Vec<f64> = (0..robot.dof())
        .map(|i| 0.5 * ((i as f64) * 0.7).sin())
        .collect();
    let start: Vec<f64> = (0..robot.dof())
        .map(|i| if i % 4 == 3 { 0.6 } else { 0.1 })
        .collect();
    let mut targets = Vec::new();
    for h in hands {
        targets.push(Some(robot.link_pose(&goal, h)?));
    }
    let tracks = hands
        .iter()
        .map(|h| {
            Some(TrackArg::Circle {
                link: h.to_string(),
                radius: 0.05,
                frequency: 0.5,
                axis: [1.0, 0.0, 0.0],
            })
        })
        .collect();
    let tasks = hands
        .iter()
        .map(|h| TaskSpec::new(*h, Task::of(TaskKind::Pose)))
        .collect();
    if !a.quiet {
        describe(&robot);
        println!("demo: both hands reach a pose, then each tracks a circle of 5 cm at 0.5 Hz");
    }
    let plan = Plan {
        robot,
        tasks,
        targets,
        tracks,
        start,
        args: a,
    };
    session::execute(&plan)
}

fn inspect(a: &RunArgs) -> dpik::Result<()> {
    let s = load(a)?;
    let net = s.network();
    describe(&s);
    let mut owned: Vec<Vec<String>> = vec![Vec::new(); net.nodes.len()];
    for t in &a.tasks {
        let link = s.link(&t.link)?;
        owned[net.owner[link.body]].push(format!("{} task on {}", t.kind, t.link));
    }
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
        let tasks = if owned[i].is_empty() {
            String::new()
        } else {
            format!("  ← {}", owned[i].join(", "))
        };
        println!("{}{} ({kind}){tasks}", "  ".repeat(depth[i]), n.name);
    }
    if !s.mimic_joints().is_empty() {
        println!(
            "mimic joints, driven as independent joints: {}",
            s.mimic_joints().join(", ")
        );
    }
    Ok(())
}
