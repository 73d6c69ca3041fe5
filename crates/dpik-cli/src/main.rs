//! `dpik`: the main job. With no arguments (`cargo run --release`), the
//! built-in Y-shaped robot reaches a pose with each hand and then tracks a
//! circle with each, by closed-loop IK, one distributed DP tick per control
//! period, on the actor runtime: one thread per PCU, messages over iceoryx2
//! shared memory. `dpik run ROBOT.urdf …` drives any robot; `dpik inspect`
//! shows its PCU network.

mod args;
mod session;

use args::{Cli, Commands, InspectArgs, Parsed, RunOptions, TrackArg};
use clap::CommandFactory;
use dpik::prelude::*;
use session::{task_at, Outcome, Plan};
use std::process::ExitCode;

/// Errors in what the user gave, as opposed to failures of the run.
fn is_input_error(e: &dpik::Error) -> bool {
    if let dpik::Error::Recording(e) = e {
        // A live view's address that is not HOST:PORT; the rest are the
        // log's and the view's failures.
        return matches!(
            e.downcast_ref::<dpik::telemetry::Error>(),
            Some(dpik::telemetry::Error::LiveAddress { .. })
        );
    }
    !matches!(
        e,
        dpik::Error::Fault { .. }
            | dpik::Error::Faulted { .. }
            | dpik::Error::Transport(_)
            | dpik::Error::Ports { .. }
            | dpik::Error::Spawn { .. }
            | dpik::Error::Panicked { .. }
            | dpik::Error::Closed
            | dpik::Error::Refused { .. }
            | dpik::Error::Worker { .. }
            | dpik::Error::WorkerLost { .. }
            | dpik::Error::WorkerInput { .. }
    )
}

fn main() -> ExitCode {
    let cli = match args::parse(std::env::args_os()) {
        Ok(Parsed::Run(c)) => *c,
        Ok(Parsed::Print(text)) => {
            print!("{text}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("dpik: error: {e}");
            return ExitCode::from(2);
        }
    };
    // The commands that stop the robot on Ctrl-C or SIGTERM take the signal
    // from the start: one that comes while the PCUs start ends the run at
    // its first tick (log complete, nothing left in /dev/shm) instead of
    // killing the process.
    if matches!(
        cli.command,
        None | Some(
            Commands::Demo(_) | Commands::Run(_) | Commands::Modules(args::ModulesSub::Launch(_))
        ) | Some(Commands::Modules(args::ModulesSub::Run(_)))
    ) {
        let _ = session::interrupt_flag();
    }
    let result = match cli.command {
        None => demo(cli.demo),
        Some(Commands::Demo(d)) => demo(d),
        Some(Commands::Run(a)) => run(a),
        Some(Commands::Inspect(a)) => inspect(&a).map(|()| Outcome::Done),
        Some(Commands::Worker(w)) => match w.zenoh_listen {
            Some(listen) => dpik::runtime::runtime::serve(&[listen], &w.zenoh_connect),
            None => dpik::runtime::runtime::worker_main(
                &mut std::io::stdin().lock(),
                &mut std::io::stdout().lock(),
            ),
        }
        .map(|()| Outcome::Done),
        Some(Commands::Modules(args::ModulesSub::Split(a))) => split(&a).map(|()| Outcome::Done),
        Some(Commands::Modules(args::ModulesSub::Launch(a))) => launch(&a),
        Some(Commands::Modules(args::ModulesSub::Urdf(a))) => {
            assembled_urdf(&a).map(|()| Outcome::Done)
        }
        Some(Commands::Modules(args::ModulesSub::Run(m))) => {
            dpik::runtime::runtime::discovery::run_module_on(
                &m.file,
                m.plug,
                &m.zenoh_listen,
                &m.zenoh_connect,
                session::interrupt_flag(),
                m.host
                    .unwrap_or_else(dpik::runtime::runtime::discovery::host_id),
            )
            .map(|()| Outcome::Done)
        }
        Some(Commands::Completions { shell }) => {
            clap_complete::generate(shell, &mut Cli::command(), "dpik", &mut std::io::stdout());
            return ExitCode::SUCCESS;
        }
    };
    match result {
        Ok(Outcome::Done) => ExitCode::SUCCESS,
        Ok(Outcome::NotReached) => ExitCode::from(3),
        Ok(Outcome::Interrupted) => ExitCode::from(session::interrupted_exit_code()),
        Err(e) => {
            eprintln!("dpik: error: {e}");
            ExitCode::from(if is_input_error(&e) { 2 } else { 1 })
        }
    }
}

fn describe(robot: &Structure, tasks: &[TaskSpec]) {
    let net = robot.network();
    let (joints, ys, _) = net.counts();
    let levels = dpik::model::tasks::levels(tasks);
    let priorities = match levels {
        1 => String::new(),
        l => format!(" at {l} priority levels"),
    };
    println!(
        "{}: {} joints, {} joint PCUs, {} Y node(s), depth {}; messages of {} (up) and {} (down) bytes for any structure{priorities}",
        robot.name(),
        robot.dof(),
        joints,
        ys,
        net.depth(),
        dpik::Up::wire_size(levels),
        dpik::Down::SIZE
    );
    for (joint, names) in robot.broken_mimics() {
        println!("warning: mimic joint '{joint}' names '{names}', which is no other movable joint of the robot");
    }
}

/// A robot from a URDF file, or from a folder of module files.
fn load(path: &std::path::Path) -> dpik::Result<Structure> {
    Ok(if path.is_dir() {
        dpik::modules::load_dir(path)?
    } else {
        Structure::from_urdf_file(path)?
    })
}

fn run(a: args::RunArgs) -> dpik::Result<Outcome> {
    let robot = match (&a.modules, &a.urdf) {
        (Some(base), _) => return run_on_modules(base, a.clone()),
        (None, Some(path)) => load(path)?,
        // clap requires one of them.
        (None, None) => Structure::default_robot(),
    };
    let quiet = a.options.quiet;
    let watch = match (&a.scene, &a.srdf) {
        (None, None) => None,
        (scene, srdf) => Some((
            geometry(&robot, srdf.as_deref(), scene.as_deref())?.0,
            a.collision_margin,
        )),
    };
    if a.keep_clear && a.options.transport != args::Exec::Sequential {
        return Err(dpik::Error::Rows {
            reason: "--keep-clear runs on the sequential executor: add --transport sequential"
                .into(),
        });
    }
    let mut plan = Plan::from_args(robot, &a.tasks, &a.relatives, &a.tracks, a.options)?;
    plan.watch = watch;
    plan.keep_clear = a.keep_clear;
    if !quiet {
        describe(&plan.robot, &plan.tasks);
    }
    session::execute(&plan)
}

/// `dpik run --modules BASE`: the robot the running modules form, followed
/// as modules join and leave.
fn run_on_modules(base: &str, mut a: args::RunArgs) -> dpik::Result<Outcome> {
    a.options.placement = dpik::Placement::Modules(base.to_string());
    let t0 = std::time::Instant::now();
    let damping = dpik::Damping::Uniform(a.options.damping);
    let (m, plan) = dpik::runtime::runtime::modular::Modular::connect_then(
        base,
        session::runtime_options(&a.options),
        a.on_loss.into(),
        std::time::Duration::from_secs(10),
        |found| {
            let p = Plan::from_args(
                found.structure.clone(),
                &a.tasks,
                &a.relatives,
                &a.tracks,
                a.options.clone(),
            )?;
            Ok((p.tasks.clone(), damping, p))
        },
    )?;
    if !plan.options.quiet {
        println!(
            "modules: {} found from base '{base}' and assembled in {:.2} s",
            m.inventory().modules.len(),
            t0.elapsed().as_secs_f64()
        );
        describe(&plan.robot, &plan.tasks);
    }
    session::execute_on_modules(&plan, m)
}

/// The built-in robot: both hands reach poses it can reach (the hands' poses
/// at another configuration), then each tracks a circle of 5 cm at 0.5 Hz;
/// or (scene carry) both hands hold a box and carry it.
fn demo(d: args::DemoArgs) -> dpik::Result<Outcome> {
    let a = d.options;
    match d.scene {
        args::Scene::Carry => return carry(a),
        args::Scene::Priorities => return priorities(a),
        args::Scene::Circles => {}
    }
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
    let tasks: Vec<TaskSpec> = hands
        .iter()
        .map(|h| TaskSpec::new(*h, Task::of(TaskKind::Pose)))
        .collect();
    if !a.quiet {
        describe(&robot, &tasks);
        println!("demo: both hands reach a pose, then each tracks a circle of 5 cm at 0.5 Hz");
    }
    let plan = Plan {
        watch: None,
        keep_clear: false,
        robot,
        tasks,
        targets,
        tracks,
        start,
        options: a,
    };
    session::execute(&plan)
}

/// The built-in robot's two hands hold a virtual box (the right hand keeps
/// its pose relative to the left: a closed chain, `TaskSpec::rigid`) and
/// carry it 5 cm up, then along a circle of 5 cm at 0.5 Hz; the log and the
/// live view draw the box between the hands.
fn carry(a: RunOptions) -> dpik::Result<Outcome> {
    let robot = Structure::default_robot();
    let start: Vec<f64> = (0..robot.dof())
        .map(|i| if i % 4 == 3 { 0.6 } else { 0.1 })
        .collect();
    let now = robot.link_pose(&start, "left_hand")?;
    let up = Pose::from_parts(
        (now.translation.vector + nalgebra::Vector3::new(0.0, 0.0, 0.05)).into(),
        now.rotation,
    );
    let plan = Plan {
        watch: None,
        keep_clear: false,
        tasks: vec![
            TaskSpec::new("left_hand", Task::of(TaskKind::Pose)),
            TaskSpec::rigid("right_hand", "left_hand"),
        ],
        targets: vec![Some(up), None],
        tracks: vec![
            Some(TrackArg::Circle {
                link: "left_hand".into(),
                radius: 0.05,
                frequency: 0.5,
                axis: [1.0, 0.0, 0.0],
            }),
            None,
        ],
        start,
        robot,
        options: a,
    };
    if !plan.options.quiet {
        describe(&plan.robot, &plan.tasks);
        println!(
            "demo: both hands hold a box (right_hand rigid to left_hand) and carry it 5 cm up, \
             then along a circle of 5 cm at 0.5 Hz"
        );
    }
    session::execute(&plan)
}

/// A strict hierarchy (ALGORITHM.md §10) on the built-in robot: the left
/// hand holds its pose at level 1 while the right hand, at level 2, reaches
/// for a point 0.3 m further out — further than the right arm and the
/// trunk can take it without moving the left hand. The right hand gets as
/// close as the left hand's freedom allows, the left hand's level met
/// exactly every tick; the log's `/tick` carries both levels' costs. The
/// damping is 1e-2 unless `--damping` says otherwise.
fn priorities(a: RunOptions) -> dpik::Result<Outcome> {
    const PRIORITIES_DAMPING: f64 = 1e-2;
    let robot = Structure::default_robot();
    let start: Vec<f64> = (0..robot.dof())
        .map(|i| if i % 4 == 3 { 0.6 } else { 0.1 })
        .collect();
    let right = robot.link_pose(&start, "right_hand")?;
    let chest = robot.link_pose(&start, "chest")?;
    let out = right.translation.vector - chest.translation.vector;
    let far = right.translation.vector + out.normalize() * 0.3;
    let plan = Plan {
        watch: None,
        keep_clear: false,
        tasks: vec![
            TaskSpec::new("left_hand", task_at(0, "left_hand", TaskKind::Pose, 1)?),
            TaskSpec::new(
                "right_hand",
                task_at(1, "right_hand", TaskKind::Position, 2)?,
            ),
        ],
        targets: vec![None, Some(Pose::from_parts(far.into(), right.rotation))],
        tracks: vec![None, None],
        start,
        robot,
        options: RunOptions {
            ticks: a.ticks.or(Some(3000)),
            // Damped enough that the lowest level's optimum keeps every
            // joint within its speed limit: no clamp breaks level 1.
            damping: if a.damping == Damping::DEFAULT_MU {
                PRIORITIES_DAMPING
            } else {
                a.damping
            },
            ..a
        },
    };
    if !plan.options.quiet {
        describe(&plan.robot, &plan.tasks);
        println!(
            "demo: the left hand holds its pose (level 1) while the right hand (level 2) reaches for \
             a point 0.3 m further out: it gets as close as the left hand's freedom allows"
        );
    }
    match session::execute(&plan)? {
        // Level 2 out of reach is the scene: the right hand at its best.
        Outcome::NotReached => Ok(Outcome::Done),
        other => Ok(other),
    }
}

/// `dpik modules urdf`: the URDF the running modules form.
fn assembled_urdf(a: &args::ModuleUrdfArgs) -> dpik::Result<()> {
    let found = dpik::runtime::runtime::discovery::connect(
        &a.base,
        &[],
        &a.zenoh_connect,
        std::time::Duration::from_secs(10),
    )?;
    match &a.output {
        Some(path) => std::fs::write(path, &found.urdf).map_err(|source| {
            dpik::Error::Model(dpik::ModelError::Io {
                path: path.clone(),
                source,
            })
        }),
        None => {
            print!("{}", found.urdf);
            Ok(())
        }
    }
}

/// `dpik modules launch`: one module process per module file, stopped
/// together on Ctrl-C (or SIGTERM).
fn launch(a: &args::LaunchArgs) -> dpik::Result<Outcome> {
    use dpik::modules;
    let (found, plugs) = modules::read_dir(&a.dir)?;
    let exe = std::env::current_exe().map_err(|source| {
        dpik::Error::Model(dpik::ModelError::Io {
            path: "this executable".into(),
            source,
        })
    })?;
    let mut children: Vec<(String, std::process::Child)> = Vec::new();
    let stop = |children: &mut Vec<(String, std::process::Child)>| {
        for (_, c) in children {
            let _ = c.kill();
            let _ = c.wait();
        }
    };
    let interrupted = session::interrupt_flag();
    // The base first: the others connect to it.
    let mut order: Vec<&modules::Module> = found.iter().collect();
    order.sort_by_key(|m| m.name != plugs.base);
    for m in order {
        if interrupted.load(std::sync::atomic::Ordering::SeqCst) {
            stop(&mut children);
            return Ok(Outcome::Interrupted);
        }
        let file = a.dir.join(modules::file_name(&m.name));
        let mut c = std::process::Command::new(&exe);
        c.args(["modules", "run"]).arg(&file);
        match plugs.plugs.get(&m.name) {
            Some(p) => c.args(["--plug", p, "--zenoh-connect", &a.zenoh_listen]),
            None => c.args(["--zenoh-listen", &a.zenoh_listen]),
        };
        // A module process ends with this one, even if it is killed.
        // SAFETY: prctl is async-signal-safe; nothing is allocated between
        // fork and exec.
        unsafe {
            use std::os::unix::process::CommandExt;
            c.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
        match c.stdin(std::process::Stdio::null()).spawn() {
            Ok(child) => children.push((m.name.clone(), child)),
            Err(e) => {
                stop(&mut children);
                return Err(dpik::Error::Model(dpik::ModelError::Module {
                    module: m.name.clone(),
                    file: file.display().to_string(),
                    reason: format!("cannot start its process: {e}"),
                }));
            }
        }
    }
    println!(
        "{} module process(es) from {}; the base '{}' listens on {} (Ctrl-C stops them)",
        children.len(),
        a.dir.display(),
        plugs.base,
        a.zenoh_listen
    );
    while !children.is_empty() {
        if interrupted.load(std::sync::atomic::Ordering::SeqCst) {
            stop(&mut children);
            return Ok(Outcome::Interrupted);
        }
        children.retain_mut(|(name, c)| match c.try_wait() {
            Ok(None) => true,
            Ok(Some(status)) => {
                eprintln!("dpik: module '{name}' ended ({status})");
                false
            }
            Err(_) => false,
        });
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    Ok(Outcome::Done)
}

/// `dpik modules split`: the module files and plugs.toml of a URDF.
fn split(a: &args::SplitArgs) -> dpik::Result<()> {
    use dpik::modules;
    let xml = dpik::read_text(&a.urdf).map_err(|source| {
        dpik::Error::Model(dpik::ModelError::Io {
            path: a.urdf.clone(),
            source,
        })
    })?;
    let (ms, plugs) = modules::split(&xml, &a.urdf.display().to_string(), &a.prefix)?;
    modules::write_dir(&a.dir, &ms, &plugs)?;
    println!(
        "{} module(s) in {} (base '{}'), plugs in {}",
        ms.len(),
        a.dir.display(),
        plugs.base,
        a.dir.join("plugs.toml").display()
    );
    Ok(())
}

fn inspect(a: &InspectArgs) -> dpik::Result<()> {
    let s = load(&a.urdf)?;
    let geometry = (a.collisions || a.srdf.is_some() || a.scene.is_some())
        .then(|| geometry(&s, a.srdf.as_deref(), a.scene.as_deref()))
        .transpose()?;
    let net = s.network();
    let specs = (a.tasks.iter().enumerate())
        .map(|(index, t)| {
            let task = task_at(index, &t.link, t.kind, t.priority)?;
            Ok(TaskSpec::new(t.link.clone(), task))
        })
        .collect::<dpik::Result<Vec<_>>>()?;
    describe(&s, &specs);
    let levels = dpik::model::tasks::levels(&specs);
    let mut owned: Vec<Vec<String>> = vec![Vec::new(); net.nodes.len()];
    for t in &a.tasks {
        let link = s.link(&t.link)?;
        let kind = args::kind_name(t.kind);
        let at = match levels {
            1 => String::new(),
            _ => format!(" at level {}", t.priority),
        };
        owned[net.owner[link.body]].push(format!("{kind} task on {}{at}", t.link));
    }
    if levels > 1 {
        for l in 1..=levels as u32 {
            let on: Vec<&str> = (a.tasks.iter())
                .filter(|t| t.priority == l)
                .map(|t| t.link.as_str())
                .collect();
            println!("priority level {l}: {}", on.join(", "));
        }
    }
    let mut depth = vec![0usize; net.nodes.len()];
    for (i, n) in net.nodes.iter().enumerate() {
        if let Some(p) = n.parent {
            depth[i] = depth[p] + 1;
        }
        let kind = match n.kind {
            dpik::PcuKind::Root => "root",
            dpik::PcuKind::Joint { .. } => "joint",
            _ => "Y node",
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
    let unlimited: Vec<&str> = s
        .joints()
        .iter()
        .filter(|j| j.limits.velocity == f64::INFINITY)
        .map(|j| j.name.as_str())
        .collect();
    if !unlimited.is_empty() {
        println!(
            "joints without a velocity limit (velocity=\"0\" or none in the URDF): {}",
            unlimited.join(", ")
        );
    }
    if let Some(g) = &geometry {
        collisions(&s, g, a)?;
    }
    Ok(())
}

/// The collision geometry of `s` with the pairs an SRDF disables left out
/// and a scene's obstacles, each if given, and how many pairs it had
/// before the SRDF.
fn geometry(
    s: &dpik::Structure,
    srdf: Option<&std::path::Path>,
    scene: Option<&std::path::Path>,
) -> dpik::Result<(dpik::model::collision::Geometry, usize)> {
    use dpik::model::collision::{Geometry, Scene};
    let mut g = Geometry::from_structure(s)?;
    let all = g.pairs().len();
    if let Some(srdf) = srdf {
        g = g.without_srdf_file(srdf)?;
    }
    if let Some(scene) = scene {
        g = g.with_scene(Scene::from_toml_file(scene)?);
    }
    Ok((g, all))
}

/// `dpik inspect --collisions`: the solids, the pairs, the obstacles, and
/// the pairs within the margin at the neutral configuration.
fn collisions(
    s: &dpik::Structure,
    (g, all): &(dpik::model::collision::Geometry, usize),
    a: &InspectArgs,
) -> dpik::Result<()> {
    let links = (0..s.links().len()).filter(|&l| !g.colliders(l).is_empty());
    let solids: usize = (0..s.links().len()).map(|l| g.colliders(l).len()).sum();
    let left_out = match a.srdf {
        Some(_) => format!(" ({} left out by the SRDF)", all - g.pairs().len()),
        None => String::new(),
    };
    println!(
        "collision geometry: {solids} solids on {} links; {} self-collision pairs{left_out}; {} obstacles",
        links.count(),
        g.pairs().len(),
        g.scene().obstacles().len()
    );
    let near = g.proximities(s, &s.neutral(), a.collision_margin)?;
    println!(
        "at the neutral configuration, {} pairs within {} m{}",
        near.len(),
        a.collision_margin,
        if near.is_empty() { "" } else { ":" }
    );
    for p in &near {
        let what = if p.distance < 0.0 {
            "in penetration"
        } else {
            "apart"
        };
        println!(
            "  {} – {}: {:.4} m {what}",
            g.name(p.a),
            g.name(p.b),
            p.distance.abs()
        );
    }
    Ok(())
}
