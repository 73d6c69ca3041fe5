//! The `dpik` program's arguments, on clap: typed values for `--task`,
//! `--track` and `--period`, defaults from `dpik-runtime`, help generated
//! from these definitions, and every mistake as one line naming the argument.

use clap::error::{ContextKind, ContextValue, ErrorKind};
use clap::{Args, Parser, Subcommand, ValueEnum};
use dpik::motion::{ControlLoop, Goal};
use dpik::{Damping, Placement, TaskKind};
use std::path::PathBuf;

const AFTER_HELP: &str = "\
TASKS AND TRAJECTORIES (positions in m in the root link's frame, quaternions x,y,z,w):
    --task LINK:pose:X,Y,Z,QX,QY,QZ,QW    reach a pose (LINK:pose alone: hold it)
    --task LINK:position:X,Y,Z            reach a position (orientation free)
    --task LINK:orientation:QX,QY,QZ,QW   reach an orientation (position free)
    --task LINK:KIND[:VALUES]@LEVEL       at priority LEVEL, 1 (the highest, and every
                          task's unless told) to 4: met as well as it can be within
                          the freedom the levels above leave (ALGORITHM.md §10)
    --relative A B KIND[:VALUES]          link A relative to link B (three arguments:
                          link names may hold ':'): KIND pose, position or orientation
                          as for --task, the values in B's frame (no values: hold the
                          relative pose), @LEVEL as for --task; KIND rigid: a closed
                          chain, A keeps its pose relative to B (both hands holding a box)
    --track LINK:circle:RADIUS,FREQ[,AX,AY,AZ]
                          after reaching, a circle of RADIUS m at FREQ Hz about the
                          axis (default z) from where LINK is
    --track LINK:line:X,Y,Z,QX,QY,QZ,QW,SECONDS
                          after reaching, a straight line to that pose

EXIT CODES:
    0 done · 1 the run failed (a PCU fault, the transport, the log) · 2 bad arguments
    or input (URDF, link names) · 3 a target was not reached (or its task was lost
    with its module) · 130 interrupted by Ctrl-C, 143 by SIGTERM (the robot stopped,
    the log complete)

EXAMPLES:
    cargo run --release
    dpik demo --transport inproc --mcap demo.mcap
    dpik run panda.urdf --task panda_hand_tcp:position:0.4,0.2,0.5 --mcap run.mcap
    dpik run panda.urdf --task panda_hand_tcp:pose --track panda_hand_tcp:circle:0.1,0.5
    dpik inspect talos.urdf --task gripper_left_base_link:pose
    dpik run talos.urdf --task left_sole_link:pose@1 --task gripper_left_base_link:position:0.3,0.4,0.1@2
    dpik modules split panda.urdf panda/ && dpik run panda/ --task panda_hand_tcp:pose
    dpik completions bash > /etc/bash_completion.d/dpik";

/// dpik — distributed DP kinematic inversion for modular robots.
///
/// With no command, the built-in robot reaches a pose with each hand, then
/// tracks a circle with each (`dpik demo`).
#[derive(Parser, Debug)]
#[command(
    name = "dpik",
    version,
    after_help = AFTER_HELP,
    args_conflicts_with_subcommands = true,
    disable_help_subcommand = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Commands>,
    /// The demo's options, when no command is given.
    #[command(flatten)]
    pub demo: DemoArgs,
}

/// `dpik demo` (and `dpik` alone).
#[derive(Args, Clone, Debug)]
pub struct DemoArgs {
    /// What the built-in robot does.
    #[arg(long, value_enum, default_value_t = Scene::Circles)]
    pub scene: Scene,
    #[command(flatten)]
    pub options: RunOptions,
}

/// The demo's scenes.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scene {
    /// Both hands reach a pose, then each tracks a circle.
    Circles,
    /// Both hands hold a box (the right keeps its pose relative to the
    /// left: a closed chain) and carry it up, then along a circle.
    Carry,
    /// A strict hierarchy: the left hand holds its pose (priority 1) while
    /// the right hand (priority 2) reaches for a point beyond its reach.
    Priorities,
}

/// What `dpik` does.
#[derive(Subcommand, Debug)]
pub enum Commands {
    /// The built-in robot reaches a pose with each hand, then tracks a circle
    /// with each (the default); or, with --scene carry, carries a box in
    /// both hands.
    #[command(after_help = AFTER_HELP)]
    Demo(DemoArgs),
    /// Reach targets, then track trajectories, on any robot.
    #[command(after_help = AFTER_HELP)]
    Run(RunArgs),
    /// The PCU network: joints, Y nodes, tasks, message sizes.
    Inspect(InspectArgs),
    /// Prints a shell completion script for dpik.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Runs one worker: of a runtime placed on processes (`--placement
    /// processes:N`; the handle starts it and gives it its part on standard
    /// input, it says "ready" on standard output), or, with
    /// --zenoh-listen, for placement files' runtimes on any host, one after
    /// another, each giving it its part over Zenoh.
    Worker(WorkerArgs),
    /// Module files: a robot as the modules a designer plugs together.
    #[command(subcommand)]
    Modules(ModulesSub),
}

/// `dpik modules …`.
#[derive(Subcommand, Debug)]
pub enum ModulesSub {
    /// Cuts a URDF into module files (one per movable joint with the links
    /// fixed to it, and the base: the root link), and writes DIR/plugs.toml
    /// (which module plugs into which connector). `dpik run DIR` and
    /// `dpik inspect DIR` take the folder as the robot.
    Split(SplitArgs),
    /// Starts one module process (`dpik modules run`) per module file of
    /// DIR, each with its plug from DIR/plugs.toml — the base listening on
    /// ENDPOINT, the others connecting to it — and stops them all on Ctrl-C.
    Launch(LaunchArgs),
    /// Writes the URDF of the robot that running modules form (found from
    /// its base module over Zenoh) to standard output or FILE.
    Urdf(ModuleUrdfArgs),
    /// Runs one module: announces it (its file, its plug) over Zenoh and
    /// runs its PCU for the runtimes of the robot it is part of (`dpik run
    /// --modules BASE`), one after another.
    Run(ModuleRunArgs),
}

/// `dpik modules urdf`.
#[derive(Args, Clone, Debug)]
pub struct ModuleUrdfArgs {
    /// The base module's name.
    #[arg(value_name = "BASE")]
    pub base: String,
    /// Zenoh endpoints to reach the modules through (such as the base's).
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
    /// Write it here instead of standard output.
    #[arg(short, long, value_name = "FILE")]
    pub output: Option<PathBuf>,
}

/// `dpik modules launch`.
#[derive(Args, Clone, Debug)]
pub struct LaunchArgs {
    /// The folder of module files and plugs.toml (`dpik modules split`).
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// The base module's Zenoh endpoint (the others connect to it; so does
    /// `dpik run --modules BASE --zenoh-connect ENDPOINT`).
    #[arg(
        long = "zenoh-listen",
        value_name = "ENDPOINT",
        default_value = dpik::runtime::runtime::discovery::BASE
    )]
    pub zenoh_listen: String,
}

/// `dpik modules run`.
#[derive(Args, Clone, Debug)]
pub struct ModuleRunArgs {
    /// The module file.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Where it is plugged: its parent module and that module's connector
    /// (none for the base module).
    #[arg(long, value_name = "PARENT:CONNECTOR", value_parser = plug)]
    pub plug: Option<dpik::modules::Plug>,
    /// Zenoh endpoints it listens on: the base module's, where the others
    /// (its Zenoh clients) connect (default tcp/127.0.0.1:7447).
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoints it connects to (another module's, such as the base's).
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
    /// The host it says it runs on (default: this machine's id). Modules of
    /// one host talk iceoryx2 among themselves and to a handle there; a
    /// name of your own stands a module on a host of that name (to try two
    /// hosts on one machine).
    #[arg(long, value_name = "NAME")]
    pub host: Option<String>,
}

fn plug(text: &str) -> Result<dpik::modules::Plug, String> {
    text.parse()
}

/// `dpik modules split`.
#[derive(Args, Clone, Debug)]
pub struct SplitArgs {
    /// The robot.
    #[arg(value_name = "ROBOT.urdf")]
    pub urdf: PathBuf,
    /// The folder to write the module files and plugs.toml into.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Prefix every link and joint name (and so every module's) with P, so
    /// that a second robot's modules do not clash with the first's.
    #[arg(long, value_name = "P", default_value = "")]
    pub prefix: String,
}

/// `dpik worker`.
#[derive(Args, Clone, Debug, Default)]
pub struct WorkerArgs {
    /// Serve runtimes over Zenoh on this endpoint (e.g. tcp/192.168.1.11:7447,
    /// an address of the robot's own network): the endpoint a placement file
    /// names for this worker. No credentials guard it yet: anyone who
    /// reaches it can command the robot.
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
    pub zenoh_listen: Option<String>,
    /// Zenoh endpoints to connect to as well (other workers, a handle that
    /// listens).
    #[arg(
        long = "zenoh-connect",
        value_name = "ENDPOINT",
        requires = "zenoh_listen"
    )]
    pub zenoh_connect: Vec<String>,
}

/// What runs the ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Exec {
    /// The actor runtime, over iceoryx2 shared memory between its workers.
    Iceoryx2,
    /// The actor runtime, over in-process channels between its workers.
    Inproc,
    /// The sequential executor, in this thread.
    Sequential,
}

/// What the rest of a robot of modules does when a module is lost.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OnLossArg {
    /// Every joint commands zero velocity; the run ends with the fault.
    Stop,
    /// The modules that remain serve their remaining tasks.
    Continue,
}

impl From<OnLossArg> for dpik::runtime::runtime::modular::OnLoss {
    fn from(o: OnLossArg) -> Self {
        match o {
            OnLossArg::Stop => Self::Stop,
            OnLossArg::Continue => Self::Continue,
        }
    }
}

/// The options of a control session (`demo` and `run`).
#[derive(Args, Clone, Debug)]
pub struct RunOptions {
    /// Tick period (1ms, 500us, 0.002s; a bare number is in seconds).
    #[arg(long, value_name = "DURATION", value_parser = period,
          default_value_t = ControlLoop::DEFAULT.period, allow_hyphen_values = true)]
    pub period: f64,
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..),
          allow_hyphen_values = true, help = ticks_help())]
    pub ticks: Option<u64>,
    /// What runs the ticks.
    #[arg(long, value_enum, value_name = "T", default_value_t = Exec::Iceoryx2)]
    pub transport: Exec,
    /// Where the PCUs run: pcu (a thread each), threads:N (N worker threads,
    /// each a connected part of the structure), threads:auto (one per core),
    /// processes:N (the parts in worker processes) or FILE.toml (parts on
    /// threads, worker processes and workers on other hosts, over iceoryx2
    /// on this host and Zenoh to the others).
    #[arg(long, value_name = "P", value_parser = placement,
          default_value_t = Placement::default())]
    pub placement: Placement,
    /// Zenoh endpoints the handle listens on (placement files only).
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoints the handle connects to, beside its workers'.
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
    /// Log every tick to FILE (MCAP; opens in Foxglove).
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    /// Serve a live view of the run on ADDR (HOST:PORT, the Foxglove
    /// WebSocket protocol: connect to it from Foxglove); the ticks then keep
    /// to the wall clock, one period each.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = dpik::telemetry::DEFAULT_LIVE)]
    pub live: Option<String>,
    /// Joint damping μ, >= 0 (below 1e-6, μ = 0 included, the tick runs in
    /// square-root form, exact without damping too).
    #[arg(long, value_name = "MU", value_parser = non_negative,
          default_value_t = Damping::DEFAULT_MU, allow_hyphen_values = true)]
    pub damping: f64,
    /// The most sweeps a tick of joint bounds may run, >= 1 (ALGORITHM.md
    /// §12): a tick that runs out moves at its last feasible point, and the
    /// summary counts it.
    #[arg(long = "max-sweeps", value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..),
          default_value_t = dpik::Root::MAX_SWEEPS)]
    pub max_sweeps: u32,
    /// Closed-loop gain (1/s).
    #[arg(long, value_name = "K", value_parser = positive,
          default_value_t = ControlLoop::DEFAULT.gain, allow_hyphen_values = true)]
    pub gain: f64,
    /// Position tolerance (m).
    #[arg(long, value_name = "M", value_parser = positive,
          default_value_t = Goal::DEFAULT_TOL_POSITION, allow_hyphen_values = true)]
    pub tol: f64,
    /// Orientation tolerance (rad).
    #[arg(long = "tol-rot", value_name = "RAD", value_parser = positive,
          default_value_t = Goal::DEFAULT_TOL_ORIENTATION, allow_hyphen_values = true)]
    pub tol_rot: f64,
    /// Bound of the feedback's linear speed (m/s).
    #[arg(long = "max-speed", value_name = "V", value_parser = positive,
          default_value_t = ControlLoop::DEFAULT.max_speed, allow_hyphen_values = true)]
    pub max_speed: f64,
    /// Bound of the feedback's angular speed (rad/s).
    #[arg(long = "max-rate", value_name = "W", value_parser = positive,
          default_value_t = ControlLoop::DEFAULT.max_rate, allow_hyphen_values = true)]
    pub max_rate: f64,
    /// Print only errors.
    #[arg(long, short)]
    pub quiet: bool,
}

fn ticks_help() -> String {
    format!(
        "Most ticks to reach; ticks to track [default: {} to reach; two turns of a circle, \
         or a line's duration, to track]",
        Goal::DEFAULT_MAX_TICKS
    )
}

impl RunOptions {
    /// The closed loop these options ask for.
    pub fn control_loop(&self) -> ControlLoop {
        ControlLoop {
            period: self.period,
            gain: self.gain,
            max_speed: self.max_speed,
            max_rate: self.max_rate,
        }
    }
}

/// `dpik run`.
#[derive(Args, Clone, Debug)]
#[command(group(clap::ArgGroup::new("geometry").multiple(true)))]
pub struct RunArgs {
    /// The robot: a URDF, or a folder of module files and its plugs.toml.
    #[arg(value_name = "ROBOT.urdf|DIR", required_unless_present = "modules")]
    pub urdf: Option<PathBuf>,
    /// The robot that running module processes (`dpik modules run`) form,
    /// found from its base module of this name over Zenoh (reached through
    /// --zenoh-connect), each PCU on its module (placement modules:BASE).
    #[arg(long, value_name = "BASE", conflicts_with_all = ["urdf", "placement"])]
    pub modules: Option<String>,
    /// With --modules, what the rest of the robot does when a module is lost
    /// (killed, or its link cut) while the robot runs: stop (every joint
    /// zero velocity; the run ends with the fault) or continue (the modules
    /// that remain serve their remaining tasks from the next tick). Modules
    /// that join are part of the robot from the next tick either way.
    #[arg(long, value_enum, default_value_t = OnLossArg::Stop, requires = "modules")]
    pub on_loss: OnLossArg,
    /// A task and its target, at a priority level (see below).
    #[arg(long = "task", value_name = "LINK:KIND[:VALUES][@LEVEL]", value_parser = task)]
    pub tasks: Vec<TaskArg>,
    /// A trajectory to track after the reach (see below).
    #[arg(long = "track", value_name = "LINK:SHAPE:VALUES", value_parser = track)]
    pub tracks: Vec<TrackArg>,
    /// A relative task: link A relative to link B (see below).
    #[arg(long = "relative", num_args = 3, value_names = ["A", "B", "KIND[:VALUES][@LEVEL]"])]
    pub relative_words: Vec<String>,
    /// The relative tasks of `--relative`, parsed.
    #[arg(skip)]
    pub relatives: Vec<RelativeArg>,
    /// Fixed obstacles, a TOML file of [[obstacle]] tables: drawn in the
    /// log and the live view, and the robot's distance to them measured
    /// every tick (see --collision-margin).
    #[arg(
        long,
        value_name = "FILE.toml",
        conflicts_with = "modules",
        group = "geometry"
    )]
    pub scene: Option<PathBuf>,
    /// Leave out the self-collision pairs an SRDF disables; the others are
    /// measured every tick (see --collision-margin).
    #[arg(
        long,
        value_name = "FILE.srdf",
        conflicts_with = "modules",
        group = "geometry"
    )]
    pub srdf: Option<PathBuf>,
    /// With --scene or --srdf: pairs nearer than this (m) count as near,
    /// every tick (logged in /tick, summed up at the end).
    #[arg(long, value_name = "M", value_parser = non_negative,
          default_value_t = COLLISION_MARGIN, conflicts_with = "modules", requires = "geometry")]
    pub collision_margin: f64,
    /// Keep every link off the scene's obstacles: the velocity damper's
    /// rows (influence 0.1 m, security 0.05 m, ξ 0.1 m/s) held exactly in
    /// each tick, in the active set of the joint bounds (ALGORITHM.md §12).
    /// On the sequential executor (--transport sequential); self-collision
    /// pairs are measured, not kept.
    #[arg(long, requires = "scene", conflicts_with = "modules")]
    pub keep_clear: bool,
    #[command(flatten)]
    pub options: RunOptions,
}

/// The distance (m) within which `run` and `inspect` count pairs as near.
pub const COLLISION_MARGIN: f64 = 0.05;

/// A relative task as given by `--relative A B KIND[:VALUES]`.
#[derive(Clone, Debug, PartialEq)]
pub struct RelativeArg {
    /// Link `a`, whose tool the task moves.
    pub a: String,
    /// Link `b`, whose frame the target is in.
    pub b: String,
    /// `pose`, `position` or `orientation` with its target (in `b`'s
    /// frame) as for `--task`; `None`: rigid.
    pub task: Option<TaskArg>,
}

/// `--relative`'s three words.
fn relative(words: &[String]) -> Result<RelativeArg, String> {
    let [a, b, kind] = words else {
        return Err("expected three arguments A B KIND[:VALUES]".into());
    };
    if a.is_empty() || b.is_empty() {
        return Err("expected two link names A B before KIND[:VALUES]".into());
    }
    let task = match kind.as_str() {
        "rigid" => None,
        // The kind and values as --task takes them, on link A.
        k => Some(
            task_on(a.clone(), k).map_err(|e| match e.starts_with("unknown task kind") {
                true => format!("{e}, or rigid"),
                false => e,
            })?,
        ),
    };
    Ok(RelativeArg {
        a: a.clone(),
        b: b.clone(),
        task,
    })
}

/// `dpik inspect`.
#[derive(Args, Clone, Debug)]
pub struct InspectArgs {
    /// The robot: a URDF, or a folder of module files and its plugs.toml.
    #[arg(value_name = "ROBOT.urdf|DIR")]
    pub urdf: PathBuf,
    /// A task, to show which PCU owns it (and its priority level).
    #[arg(long = "task", value_name = "LINK:KIND[:VALUES][@LEVEL]", value_parser = task)]
    pub tasks: Vec<TaskArg>,
    /// Show the collision geometry (the links' <collision> solids, meshes
    /// as convex hulls), the self-collision pairs and the pairs nearer than
    /// the margin at the neutral configuration.
    #[arg(long)]
    pub collisions: bool,
    /// Leave out the self-collision pairs an SRDF disables (implies
    /// --collisions).
    #[arg(long, value_name = "FILE.srdf")]
    pub srdf: Option<PathBuf>,
    /// Fixed obstacles, a TOML file of [[obstacle]] tables (implies
    /// --collisions).
    #[arg(long, value_name = "FILE.toml")]
    pub scene: Option<PathBuf>,
    /// The distance (m) within which pairs are listed.
    #[arg(long, value_name = "M", value_parser = non_negative,
          default_value_t = COLLISION_MARGIN)]
    pub collision_margin: f64,
}

/// A task as given by `--task LINK:KIND[:VALUES][@LEVEL]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskArg {
    pub link: String,
    pub kind: TaskKind,
    /// Its priority level (ALGORITHM.md §10): 1 the highest.
    pub priority: u32,
    /// Target position (m, root frame), if given.
    pub position: Option<[f64; 3]>,
    /// Target orientation `[x, y, z, w]`, if given.
    pub orientation: Option<[f64; 4]>,
}

/// The word for a task kind, as `--task` takes it.
pub fn kind_name(kind: TaskKind) -> &'static str {
    match kind {
        TaskKind::Position => "position",
        TaskKind::Orientation => "orientation",
        _ => "pose",
    }
}

/// A trajectory as given by `--track LINK:SHAPE:VALUES`.
#[derive(Clone, Debug, PartialEq)]
pub enum TrackArg {
    /// A circle from the link's pose when tracking starts.
    Circle {
        link: String,
        radius: f64,
        frequency: f64,
        axis: [f64; 3],
    },
    /// A straight line to a pose, in `seconds`.
    Line {
        link: String,
        position: [f64; 3],
        orientation: [f64; 4],
        seconds: f64,
    },
}

impl TrackArg {
    /// The link it moves.
    pub fn link(&self) -> &str {
        match self {
            TrackArg::Circle { link, .. } | TrackArg::Line { link, .. } => link,
        }
    }
}

fn numbers(text: &str) -> Result<Vec<f64>, String> {
    text.split(',')
        .map(|x| {
            let v: f64 = x
                .trim()
                .parse()
                .map_err(|_| format!("'{x}' is not a number"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("{v} is not finite"))
            }
        })
        .collect()
}

fn fixed<const N: usize>(what: &str, v: &[f64]) -> Result<[f64; N], String> {
    <[f64; N]>::try_from(v).map_err(|_| format!("{what}: expected {N} numbers, got {}", v.len()))
}

/// `LINK:KIND[:VALUES]`.
fn task(text: &str) -> Result<TaskArg, String> {
    let (link, rest) = text.split_once(':').unwrap_or((text, "pose"));
    if link.is_empty() {
        return Err("expected LINK:KIND[:VALUES]".into());
    }
    task_on(link.to_string(), rest)
}

/// `KIND[:VALUES][@LEVEL]` of a task on `link`.
fn task_on(link: String, text: &str) -> Result<TaskArg, String> {
    let (text, priority) = match text.rsplit_once('@') {
        None => (text, 1),
        Some((text, level)) => {
            let max = dpik::MAX_LEVELS as u32;
            match level.parse::<u32>() {
                Ok(l @ 1..) if l <= max => (text, l),
                _ => {
                    return Err(format!(
                        "priority level '{level}': expected 1 (the highest) to {max}"
                    ))
                }
            }
        }
    };
    let mut parts = text.splitn(2, ':');
    let kind = parts.next().unwrap_or("pose");
    let kind = match kind {
        "pose" => TaskKind::Pose,
        "position" => TaskKind::Position,
        "orientation" => TaskKind::Orientation,
        other => {
            return Err(format!(
                "unknown task kind '{other}': use pose, position or orientation"
            ))
        }
    };
    let values = parts.next().map(numbers).transpose()?;
    let mut t = TaskArg {
        link,
        kind,
        priority,
        position: None,
        orientation: None,
    };
    match (kind, values.as_deref()) {
        (_, None) => {}
        (TaskKind::Position, Some(v)) => t.position = Some(fixed("x,y,z", v)?),
        (TaskKind::Orientation, Some(v)) => t.orientation = Some(fixed("qx,qy,qz,qw", v)?),
        (_, Some(v)) => {
            let v: [f64; 7] = fixed("x,y,z,qx,qy,qz,qw", v)?;
            t.position = Some([v[0], v[1], v[2]]);
            t.orientation = Some([v[3], v[4], v[5], v[6]]);
        }
    }
    if let Some(q) = t.orientation {
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err(format!(
                "the quaternion (qx,qy,qz,qw) has norm {n:.4}, expected 1"
            ));
        }
    }
    Ok(t)
}

/// `LINK:circle:RADIUS,FREQUENCY[,AX,AY,AZ]` or
/// `LINK:line:X,Y,Z,QX,QY,QZ,QW,SECONDS`.
fn track(text: &str) -> Result<TrackArg, String> {
    let parts: Vec<&str> = text.splitn(3, ':').collect();
    let [link, shape, values] = parts[..] else {
        return Err("expected LINK:circle:RADIUS,FREQUENCY[,AX,AY,AZ] or LINK:line:X,Y,Z,QX,QY,QZ,QW,SECONDS".into());
    };
    let v = numbers(values)?;
    let link = link.to_string();
    match shape {
        "circle" => {
            let (radius, frequency, axis) = match v[..] {
                [r, f] => (r, f, [0.0, 0.0, 1.0]),
                [r, f, x, y, z] => (r, f, [x, y, z]),
                _ => return Err("expected RADIUS,FREQUENCY[,AX,AY,AZ]".into()),
            };
            if radius <= 0.0 {
                return Err(format!("the radius must be > 0 m, got {radius}"));
            }
            if frequency == 0.0 {
                return Err(
                    "the frequency must be nonzero Hz (negative turns the other way)".into(),
                );
            }
            if axis.iter().all(|x| *x == 0.0) {
                return Err("the axis has zero length".into());
            }
            Ok(TrackArg::Circle {
                link,
                radius,
                frequency,
                axis,
            })
        }
        "line" => {
            let v: [f64; 8] = fixed("x,y,z,qx,qy,qz,qw,seconds", &v)?;
            if v[7] <= 0.0 {
                return Err(format!("the duration must be > 0 s, got {}", v[7]));
            }
            Ok(TrackArg::Line {
                link,
                position: [v[0], v[1], v[2]],
                orientation: [v[3], v[4], v[5], v[6]],
                seconds: v[7],
            })
        }
        other => Err(format!("unknown trajectory '{other}': use circle or line")),
    }
}

/// `1ms`, `500us`, `0.002s`, `0.002` (s).
fn period(text: &str) -> Result<f64, String> {
    let (number, scale) = if let Some(n) = text.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = text.strip_suffix("us") {
        (n, 1e-6)
    } else if let Some(n) = text.strip_suffix('s') {
        (n, 1.0)
    } else {
        (text, 1.0)
    };
    match number.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v * scale),
        _ => Err("expected a positive duration such as 1ms, 500us or 0.002s".into()),
    }
}

fn number(text: &str, allow_zero: bool) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && (v > 0.0 || (allow_zero && v == 0.0)) => Ok(v),
        _ => Err(format!(
            "expected a finite number {}",
            if allow_zero { ">= 0" } else { "> 0" }
        )),
    }
}

fn positive(text: &str) -> Result<f64, String> {
    number(text, false)
}

fn placement(text: &str) -> Result<Placement, String> {
    text.parse()
}

fn non_negative(text: &str) -> Result<f64, String> {
    number(text, true)
}

/// What the command line asks for, or what `--help`/`--version` print.
pub enum Parsed {
    /// Run this.
    Run(Box<Cli>),
    /// Print this and exit 0.
    Print(String),
}

/// Parses the arguments (program name first); a mistake is one line,
/// without clap's usage block.
pub fn parse<I, T>(args: I) -> Result<Parsed, String>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let args: Vec<std::ffi::OsString> = args.into_iter().map(Into::into).collect();
    match Cli::try_parse_from(&args) {
        Ok(cli) => check(cli).map(|c| Parsed::Run(Box::new(c))),
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => {
            Ok(Parsed::Print(e.render().to_string()))
        }
        Err(e) => {
            // The message quotes arguments: it is made from the arguments
            // with their control characters escaped, so that it stays one
            // whole line whatever they hold (the same mistake, shown).
            let shown: Vec<String> = args
                .iter()
                .map(|a| printable(&a.to_string_lossy()))
                .collect();
            match Cli::try_parse_from(&shown) {
                Err(s) if s.kind() == e.kind() => Err(printable(&one_line(&s))),
                _ => Err(printable(&one_line(&e))),
            }
        }
    }
}

/// `text` with its control characters escaped (`\n`, `\u{c}`): a message
/// that quotes an argument stays one line, whatever the argument holds.
fn printable(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() {
            out.extend(c.escape_debug());
        } else {
            out.push(c);
        }
    }
    out
}

/// What clap cannot say: a run needs something to do.
fn check(mut cli: Cli) -> Result<Cli, String> {
    if let Some(Commands::Run(r)) = &mut cli.command {
        r.relatives = (r.relative_words.chunks(3))
            .map(|w| {
                relative(w).map_err(|e| format!("--relative {}: {e}", printable(&w.join(" "))))
            })
            .collect::<Result<_, _>>()?;
        if r.tasks.is_empty() && r.tracks.is_empty() && r.relatives.is_empty() {
            return Err(
                "run needs at least one --task with a target, a --track or a --relative".into(),
            );
        }
    }
    Ok(cli)
}

/// clap's error as one line naming the argument.
fn one_line(e: &clap::Error) -> String {
    let context = |kind| match e.get(kind) {
        Some(ContextValue::String(s)) => s.clone(),
        Some(ContextValue::Strings(v)) => v.join(", "),
        _ => String::new(),
    };
    match e.kind() {
        ErrorKind::InvalidSubcommand => format!(
            "unknown command '{}': use demo, run, inspect or completions (see dpik --help)",
            context(ContextKind::InvalidSubcommand)
        ),
        ErrorKind::UnknownArgument => {
            let arg = context(ContextKind::InvalidArg);
            if arg.starts_with('-') {
                format!("unknown option '{arg}' (see dpik --help)")
            } else {
                format!("unknown command '{arg}': use demo, run, inspect or completions (see dpik --help)")
            }
        }
        ErrorKind::MissingRequiredArgument => format!(
            "missing {} (see dpik --help)",
            context(ContextKind::InvalidArg)
        ),
        _ => {
            let text = e.render().to_string();
            let first = text.lines().next().unwrap_or_default();
            first.strip_prefix("error: ").unwrap_or(first).to_string()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cli(s: &str) -> Cli {
        match parse(std::iter::once("dpik").chain(s.split_whitespace())) {
            Ok(Parsed::Run(c)) => *c,
            Ok(Parsed::Print(p)) => panic!("{s}: printed {p}"),
            Err(e) => panic!("{s}: {e}"),
        }
    }

    fn mistake(s: &str) -> String {
        match parse(std::iter::once("dpik").chain(s.split_whitespace())) {
            Err(e) => e,
            Ok(_) => panic!("{s}: accepted"),
        }
    }

    #[test]
    fn a_mistake_quoting_control_characters_stays_one_line() {
        // Found by the fuzz target `cli`: an argument with a newline.
        for (args, shown) in [
            (vec!["dpik", "\n\u{c}m--mcap"], "'\\n\\u{c}m--mcap'"),
            (
                vec!["dpik", "run", "r.urdf", "--task", "hand:po\nse"],
                "unknown task kind 'po\\nse'",
            ),
            (
                vec![
                    "dpik",
                    "run",
                    "r.urdf",
                    "--task",
                    "hand:position:1,2\u{7},3",
                ],
                "'2\\u{7}' is not a number",
            ),
        ] {
            let e = match parse(args.clone()) {
                Err(e) => e,
                Ok(_) => panic!("{args:?}: accepted"),
            };
            assert!(!e.chars().any(char::is_control), "{args:?}: {e:?}");
            assert!(e.contains(shown), "{args:?}: {e}");
        }
    }

    #[test]
    fn a_run_line_parses_into_typed_values() {
        let Some(Commands::Run(a)) = cli(
            "run r.urdf --task hand:pose:0.1,0.2,0.3,0,0,0,1 --task foot:position \
             --track foot:circle:0.1,0.5 --period 2ms --ticks 300 --transport inproc --mcap o.mcap",
        )
        .command
        else {
            panic!("not a run")
        };
        assert_eq!(a.urdf, Some(PathBuf::from("r.urdf")));
        assert_eq!(a.tasks[0].position, Some([0.1, 0.2, 0.3]));
        assert_eq!(a.tasks[0].orientation, Some([0.0, 0.0, 0.0, 1.0]));
        assert_eq!(a.tasks[1].kind, TaskKind::Position);
        assert_eq!(a.tracks[0].link(), "foot");
        assert!((a.options.period - 2e-3).abs() < 1e-15);
        assert_eq!(a.options.ticks, Some(300));
        assert_eq!(a.options.transport, Exec::Inproc);
        assert_eq!(a.options.mcap, Some(PathBuf::from("o.mcap")));
    }

    #[test]
    fn relative_tasks_take_link_names_with_colons_as_their_own_arguments() {
        let c = cli(
            "run r.urdf --relative ns:hand/a ns:hand/b position:0,-0.3,0 \
                     --relative l r rigid",
        );
        let Some(Commands::Run(r)) = c.command else {
            panic!("not a run")
        };
        let first = &r.relatives[0];
        assert_eq!(
            (first.a.as_str(), first.b.as_str()),
            ("ns:hand/a", "ns:hand/b")
        );
        let t = first.task.as_ref().unwrap();
        assert_eq!(
            (t.kind, t.position),
            (TaskKind::Position, Some([0.0, -0.3, 0.0]))
        );
        assert_eq!(t.link, "ns:hand/a");
        assert_eq!(r.relatives[1].task, None);
        assert!(r.tasks.is_empty());
    }

    #[test]
    fn a_task_takes_its_priority_level_after_an_at_sign() {
        let Some(Commands::Run(a)) = cli(
            "run r.urdf --task hand:position:0.1,0.2,0.3@2 --task foot:pose@1 --task head \
             --relative a b orientation@3",
        )
        .command
        else {
            panic!("not a run")
        };
        assert_eq!(a.tasks[0].position, Some([0.1, 0.2, 0.3]));
        let levels: Vec<u32> = a.tasks.iter().map(|t| t.priority).collect();
        assert_eq!(levels, [2, 1, 1]);
        let r = a.relatives[0].task.as_ref().unwrap();
        assert_eq!((r.kind, r.priority), (TaskKind::Orientation, 3));
    }

    #[test]
    fn defaults_come_from_the_library() {
        let c = cli("");
        assert!(c.command.is_none());
        let o = &c.demo.options;
        assert_eq!(o.control_loop(), ControlLoop::DEFAULT);
        assert_eq!(o.damping, Damping::DEFAULT_MU);
        assert_eq!(
            (o.tol, o.tol_rot),
            (Goal::DEFAULT_TOL_POSITION, Goal::DEFAULT_TOL_ORIENTATION)
        );
        assert_eq!(o.transport, Exec::Iceoryx2);
        assert_eq!(o.placement, Placement::ThreadsAuto);
        assert_eq!(
            cli("--placement pcu").demo.options.placement,
            Placement::Pcu
        );
        assert!(cli("--quiet").demo.options.quiet);
        assert!(matches!(cli("demo -q").command, Some(Commands::Demo(d)) if d.options.quiet));
        assert!(matches!(
            cli("completions zsh").command,
            Some(Commands::Completions { .. })
        ));
    }

    #[test]
    fn mistakes_are_one_line_naming_the_argument() {
        for (line, want) in [
            (
                "run r.urdf --task hand:pose:1,2",
                "expected 7 numbers, got 2",
            ),
            ("run r.urdf --task hand:speed", "unknown task kind 'speed'"),
            (
                "run r.urdf --task hand:pose@0",
                "priority level '0': expected 1 (the highest) to 4",
            ),
            ("run r.urdf --task hand:pose@two", "priority level 'two'"),
            ("run r.urdf --task hand:position@5", "priority level '5'"),
            (
                "run r.urdf --task hand:pose:0,0,0,0,0,0,2",
                "has norm 2.0000",
            ),
            (
                "run r.urdf --task hand:position:a,b,c",
                "'a' is not a number",
            ),
            ("run r.urdf --task h:pose --period fast", "--period"),
            ("run r.urdf --task h:pose --period -1ms", "--period"),
            ("run r.urdf --task h:pose --ticks -3", "--ticks"),
            ("run r.urdf --task h:pose --ticks 0", "--ticks"),
            ("run r.urdf --task h:pose --damping -1", "--damping"),
            ("run r.urdf --task h:pose --gain 0", "--gain"),
            ("run r.urdf --task h:pose --max-sweeps 0", "--max-sweeps"),
            ("run r.urdf --task h:pose --collision-margin 0.1", "--scene"),
            ("run r.urdf --task h:pose --transport udp", "--transport"),
            (
                "run r.urdf --task h:pose --placement threads:x",
                "--placement",
            ),
            (
                "run r.urdf --task h:pose --frobnicate",
                "unknown option '--frobnicate'",
            ),
            ("run r.urdf", "at least one --task"),
            ("run --task h:pose", "ROBOT.urdf"),
            ("inspect", "ROBOT.urdf"),
            ("fly", "unknown command 'fly'"),
            ("completions tcsh", "tcsh"),
            (
                "run r.urdf --track h:square:1",
                "unknown trajectory 'square'",
            ),
            ("run r.urdf --track h:circle:-1,1", "radius must be > 0"),
            (
                "run r.urdf --track h:circle:0.1,0",
                "frequency must be nonzero",
            ),
            (
                "run r.urdf --track h:circle:0.1,1,0,0,0",
                "axis has zero length",
            ),
            ("run r.urdf --task h:pose --mcap", "--mcap"),
            ("demo --task h:pose", "--task"),
        ] {
            let e = mistake(line);
            assert!(e.contains(want) && !e.contains('\n'), "{line}: {e}");
        }
    }

    #[test]
    fn help_and_version_are_printed_not_errors() {
        for line in ["--help", "run --help", "inspect -h", "--version"] {
            let p = parse(std::iter::once("dpik").chain(line.split_whitespace()));
            assert!(matches!(p, Ok(Parsed::Print(_))), "{line}");
        }
    }
}
