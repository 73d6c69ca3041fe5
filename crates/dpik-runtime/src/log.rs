//! What a control run shows: an MCAP log and a live view (the Foxglove
//! WebSocket protocol), both through the Foxglove SDK, with the same
//! channels. Foxglove's own schemas where one exists, schemas derived from
//! dpik's types for the rest; protobuf encoding.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | every link's pose in the root link's frame |
//! | `/joint_states` | `foxglove.JointStates` | per joint: name, position, velocity |
//! | `/targets` | `foxglove.PosesInFrame` | the target pose of every task that has one (root frame) |
//! | `/tasks` | `taskstates.TaskStates` | per task: link, position and orientation error |
//! | `/tick` | `tick.Tick` | tick number, root γ, latency, joints clamped |
//! | `/events` | `foxglove.Log` | clamps, faults, interruptions, modules that join or leave (only when they happen) |
//! | `/scene` | `foxglove.SceneUpdate` | the robot's links as shapes attached to the `/tf` frames; per relative task, every tick, the object its two links hold (`held/<i>`: a box from `b`'s origin to `a`'s tool, attached to `b`'s frame) |
//! | `/robot_description` | `robotdescription.RobotDescription` | the URDF text (`data`) |
//!
//! The per-tick channels (`/tf` to `/tick`) carry one message per tick,
//! whose log time and `timestamp` field are the tick's time: the run's
//! start plus the ticks' periods. `/scene` and `/robot_description` are
//! sent at the start and every [`SCENE_EVERY`] ticks, for a viewer that
//! connects later, and again when the structure changes (modules join or
//! leave: the scene's update first deletes every entity before it). The MCAP file is flushed every [`FLUSH_EVERY`] ticks;
//! [`Telemetry::finish`] writes its summary, and dropping it does too, so
//! the log is complete after a normal end, a fault or Ctrl-C. A live viewer
//! never holds the tick up: each has a bounded queue whose oldest messages
//! are dropped when it falls behind. A [`Recorder`] sends a driver's every
//! tick, whichever executor it is.

use crate::error::{Error, Result};
use crate::motion::Drive;
use crate::runtime::modular::ModuleEvent;
use crate::structure::{Shape, Structure};
use crate::tasks::TaskSpec;
use dpik_core::{Pose, PoseError, Reference};
use foxglove::schemas::log::Level as LogLevel;
use foxglove::schemas::{
    scene_entity_deletion, Color, CubePrimitive, CylinderPrimitive, FrameTransform,
    FrameTransforms, JointState, JointStates, Log, PosesInFrame, Quaternion, SceneEntity,
    SceneEntityDeletion, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, Context, McapWriterHandle, WebSocketServerHandle};
use nalgebra::UnitQuaternion;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Ticks between two flushes of the MCAP file.
pub const FLUSH_EVERY: u64 = 100;
/// Ticks between two sendings of the scene and the robot description.
pub const SCENE_EVERY: u64 = 1000;
/// Where the live view listens unless told.
pub const DEFAULT_LIVE: &str = "127.0.0.1:8765";

/// What one tick logs about a task.
#[derive(Clone, Debug)]
pub struct TaskLog<'a> {
    /// The task's link.
    pub link: &'a str,
    /// A relative task's other link.
    pub relative_to: Option<&'a str>,
    /// Its tool frame, in its link's frame.
    pub tool: Pose,
    /// Its target pose now (world; a relative task's in its other link's
    /// frame), if it has one.
    pub target: Option<Pose>,
    /// Its pose error, if it has a target.
    pub error: Option<PoseError>,
}

/// What one tick logs.
#[derive(Clone, Debug)]
pub struct TickLog<'a> {
    /// Tick number.
    pub tick: u64,
    /// Time since the start of the run (s).
    pub time: f64,
    /// Joint positions.
    pub q: &'a [f64],
    /// Joint velocities.
    pub qdot: &'a [f64],
    /// The root's γ.
    pub gamma: f64,
    /// Tick latency (µs), where measured.
    pub latency_us: Option<f64>,
    /// The tasks.
    pub tasks: &'a [TaskLog<'a>],
    /// Joints (indices in `q`) that clamped this tick.
    pub clamped: &'a [usize],
}

/// What an event is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EventKind {
    /// Joints clamped their q̇ to their limits.
    Clamp,
    /// A PCU raised a fault.
    Fault,
    /// The run was interrupted (Ctrl-C).
    Interrupted,
    /// The targets are out of reach.
    Unreachable,
    /// Modules joined the structure.
    Joined,
    /// Modules left the structure (asked to, or were lost).
    Left,
    /// A module alive was left out of the structure.
    Refused,
    /// Anything else worth a line.
    Note,
}

impl EventKind {
    fn name(self) -> &'static str {
        match self {
            EventKind::Clamp => "clamp",
            EventKind::Fault => "fault",
            EventKind::Interrupted => "interrupted",
            EventKind::Unreachable => "unreachable",
            EventKind::Joined => "joined",
            EventKind::Left => "left",
            EventKind::Refused => "refused",
            EventKind::Note => "note",
        }
    }

    fn level(self) -> LogLevel {
        match self {
            EventKind::Fault => LogLevel::Error,
            EventKind::Note | EventKind::Joined => LogLevel::Info,
            _ => LogLevel::Warning,
        }
    }
}

pub use derived::{RobotDescription, TaskState, TaskStates, Tick};

/// dpik's own messages, their schemas derived from the types (in a module
/// of their own: the derive names `Result` as the prelude's).
mod derived {
    use foxglove::schemas::Timestamp;

    /// One task's state in a tick (`/tasks`).
    #[derive(Clone, Debug, foxglove::Encode)]
    pub struct TaskState {
        /// The task's link.
        pub link: String,
        /// Position error (m), for a task with a target.
        pub position_error: Option<f64>,
        /// Orientation error (rad), for a task with a target.
        pub orientation_error: Option<f64>,
    }

    /// Every task's state in a tick (`/tasks`).
    #[derive(Clone, Debug, foxglove::Encode)]
    pub struct TaskStates {
        /// The tick's time.
        pub timestamp: Timestamp,
        /// In the order of the tasks.
        pub tasks: Vec<TaskState>,
    }

    /// One tick's figures (`/tick`).
    #[derive(Clone, Debug, foxglove::Encode)]
    pub struct Tick {
        /// The tick's time.
        pub timestamp: Timestamp,
        /// Tick number (1 for the first).
        pub tick: u64,
        /// The root's γ: the tick's optimal cost.
        pub gamma: f64,
        /// The tick's latency (µs), where measured.
        pub latency_us: Option<f64>,
        /// Joints that clamped q̇ to their limits.
        pub clamped: u32,
    }

    /// The robot's URDF (`/robot_description`).
    #[derive(Clone, Debug, foxglove::Encode)]
    pub struct RobotDescription {
        /// The URDF text.
        pub data: String,
    }
}

/// The channels of a run.
struct Channels {
    tf: Channel<FrameTransforms>,
    joints: Channel<JointStates>,
    targets: Channel<PosesInFrame>,
    tasks: Channel<TaskStates>,
    tick: Channel<Tick>,
    events: Channel<Log>,
    scene: Channel<SceneUpdate>,
    description: Channel<RobotDescription>,
}

impl Channels {
    fn new(ctx: &Arc<Context>) -> Channels {
        let b = |topic: &str| ctx.channel_builder(topic);
        Channels {
            tf: b("/tf").build(),
            joints: b("/joint_states").build(),
            targets: b("/targets").build(),
            tasks: b("/tasks").build(),
            tick: b("/tick").build(),
            events: b("/events").build(),
            scene: b("/scene").build(),
            description: b("/robot_description").build(),
        }
    }
}

/// The MCAP log and the live view of a run (either or both).
pub struct Telemetry {
    channels: Channels,
    mcap: Option<(McapWriterHandle<BufWriter<File>>, PathBuf)>,
    live: Option<WebSocketServerHandle>,
    start_ns: u64,
    structure: Structure,
    joint_names: Vec<String>,
    root: String,
    scene: SceneUpdate,
    messages: u64,
    /// Dropped last: the channels and sinks belong to it.
    _ctx: Arc<Context>,
}

fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn vector(v: &nalgebra::Vector3<f64>) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quaternion(p: &Pose) -> Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(&p.rotation);
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn pose(p: &Pose) -> foxglove::schemas::Pose {
    foxglove::schemas::Pose {
        position: Some(vector(&p.translation.vector)),
        orientation: Some(quaternion(p)),
    }
}

/// The robot as Foxglove draws it: per link an entity attached to the
/// link's `/tf` frame, with the URDF's primitive visuals, or where a link
/// has none, a capsule from its origin to each link it carries.
fn scene(structure: &Structure) -> SceneUpdate {
    let grey = Some(Color {
        r: 0.6,
        g: 0.65,
        b: 0.7,
        a: 1.0,
    });
    let links = structure.links();
    // At q = 0: a revolute joint moves no child link's origin in its parent
    // link's frame; a prismatic one would, and is drawn at q = 0.
    let poses = structure
        .forward_kinematics(&vec![0.0; structure.dof()])
        .unwrap_or_default();
    let entities = links
        .iter()
        .enumerate()
        .map(|(i, link)| {
            let mut e = SceneEntity {
                frame_id: link.name.clone(),
                id: link.name.clone(),
                frame_locked: true,
                ..Default::default()
            };
            for v in &link.visuals {
                let (p, c) = (Some(pose(&v.origin)), grey);
                match v.shape {
                    Shape::Box { size } => e.cubes.push(CubePrimitive {
                        pose: p,
                        size: Some(vector(&size.into())),
                        color: c,
                    }),
                    Shape::Cylinder { radius, length } => e.cylinders.push(CylinderPrimitive {
                        pose: p,
                        size: Some(vector(&[2.0 * radius, 2.0 * radius, length].into())),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: c,
                    }),
                    Shape::Sphere { radius } => e.spheres.push(SpherePrimitive {
                        pose: p,
                        size: Some(vector(&[2.0 * radius; 3].into())),
                        color: c,
                    }),
                }
            }
            if e.cubes.is_empty() && e.cylinders.is_empty() && e.spheres.is_empty() {
                capsules(&mut e, i, structure, &poses, grey);
            }
            e
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

/// Capsules from link `i`'s origin to the origins of the links it carries
/// (the child links of its joints, and the links fixed to it).
fn capsules(
    e: &mut SceneEntity,
    i: usize,
    structure: &Structure,
    poses: &[Pose],
    color: Option<Color>,
) {
    let (Some(me), links) = (poses.get(i), structure.links()) else {
        return;
    };
    let link = &links[i];
    let carried = links.iter().enumerate().filter(|(k, l)| {
        // Only a body's own link (the frame of its joint) carries others.
        *k != i
            && link.offset == Pose::identity()
            && (l.body == link.body
                || structure.parent_body(l.body) == Some(link.body) && l.offset == Pose::identity())
    });
    let radius = 0.02;
    e.spheres.push(SpherePrimitive {
        pose: Some(pose(&Pose::identity())),
        size: Some(vector(&[2.0 * radius; 3].into())),
        color,
    });
    for (k, _) in carried {
        let Some(other) = poses.get(k) else { continue };
        let d = (me.inverse() * other).translation.vector;
        let length = d.norm();
        if length < 1e-6 {
            continue;
        }
        // A cylinder along z, turned onto d, centred half-way.
        let turn = UnitQuaternion::rotation_between(&nalgebra::Vector3::z(), &d)
            .unwrap_or_else(|| UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0));
        let mid = Pose::from_parts((d / 2.0).into(), turn.to_rotation_matrix());
        e.cylinders.push(CylinderPrimitive {
            pose: Some(pose(&mid)),
            size: Some(vector(&[2.0 * radius, 2.0 * radius, length].into())),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color,
        });
        e.spheres.push(SpherePrimitive {
            pose: Some(pose(&Pose::from_parts(
                d.into(),
                nalgebra::Rotation3::identity(),
            ))),
            size: Some(vector(&[2.0 * radius; 3].into())),
            color,
        });
    }
}

impl Telemetry {
    /// Telemetry of a run of `structure`, time stamps from now: an MCAP log
    /// at `mcap` (created or overwritten) and a live view served at `live`
    /// (`HOST:PORT`), each if given.
    pub fn new(
        structure: &Structure,
        mcap: Option<&Path>,
        live: Option<&str>,
    ) -> Result<Telemetry> {
        let ctx = Context::new();
        let mcap = match mcap {
            Some(path) => {
                let fail = |message: String| Error::Log {
                    path: path.to_path_buf(),
                    message,
                };
                let file = File::create(path).map_err(|e| fail(e.to_string()))?;
                let options = foxglove::McapWriteOptions::new()
                    .compression(None)
                    .chunk_size(Some(256 * 1024))
                    .library(concat!("dpik ", env!("CARGO_PKG_VERSION")));
                let writer = ctx
                    .mcap_writer_with_options(options)
                    .create(BufWriter::new(file))
                    .map_err(|e| fail(e.to_string()))?;
                Some((writer, path.to_path_buf()))
            }
            None => None,
        };
        let live = match live {
            Some(addr) => Some(serve(&ctx, addr)?),
            None => None,
        };
        let start_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let mut t = Telemetry {
            channels: Channels::new(&ctx),
            mcap,
            live,
            start_ns,
            structure: structure.clone(),
            joint_names: structure
                .joint_names()
                .iter()
                .map(|s| s.to_string())
                .collect(),
            root: structure.root_link().to_string(),
            scene: scene(structure),
            messages: 0,
            _ctx: ctx,
        };
        t.send_scene(start_ns);
        Ok(t)
    }

    /// The MCAP file, if one is written.
    pub fn path(&self) -> Option<&Path> {
        self.mcap.as_ref().map(|(_, p)| p.as_path())
    }

    /// The port the live view listens on, if it runs.
    pub fn live_port(&self) -> Option<u16> {
        self.live.as_ref().map(WebSocketServerHandle::port)
    }

    /// Messages sent so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn ns(&self, time: f64) -> u64 {
        self.start_ns + (time.max(0.0) * 1e9).round() as u64
    }

    /// From `time` s of the run on, the robot is `structure` (modules
    /// joined or left): the scene is replaced and the robot description sent
    /// again; later ticks give its joints.
    pub fn set_structure(&mut self, time: f64, structure: &Structure) {
        let ns = self.ns(time);
        self.structure = structure.clone();
        self.joint_names = structure
            .joint_names()
            .iter()
            .map(|s| s.to_string())
            .collect();
        self.root = structure.root_link().to_string();
        self.scene = scene(structure);
        self.scene.deletions = vec![SceneEntityDeletion {
            timestamp: Some(timestamp(ns)),
            r#type: scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }];
        self.send_scene(ns);
        self.scene.deletions.clear();
    }

    /// The objects the relative tasks' links hold, at the tick of `t`: per
    /// task a box from its other link `b`'s origin to its tool, in `b`'s
    /// frame (it moves with `b`, and stays put on it while the grip holds).
    /// `link` gives a link's world pose at the tick, `None` for one gone
    /// with its module (a task of it then holds nothing).
    fn held(&self, t: &TickLog<'_>, link: impl Fn(&str) -> Option<Pose>) -> SceneUpdate {
        let brown = Some(Color {
            r: 0.72,
            g: 0.52,
            b: 0.3,
            a: 0.9,
        });
        let mut entities = Vec::new();
        for (i, k) in t.tasks.iter().enumerate() {
            let Some(b) = k.relative_to else { continue };
            let (Some(a), Some(frame)) = (link(k.link), link(b)) else {
                continue;
            };
            let rel = frame.inverse() * a * k.tool;
            let d = rel.translation.vector;
            let along = UnitQuaternion::rotation_between(&nalgebra::Vector3::x(), &d)
                .unwrap_or_else(UnitQuaternion::identity);
            let at = Pose::from_parts((d / 2.0).into(), along.to_rotation_matrix());
            entities.push(SceneEntity {
                timestamp: Some(timestamp(self.ns(t.time))),
                frame_id: b.to_string(),
                id: format!("held/{i}"),
                frame_locked: true,
                cubes: vec![CubePrimitive {
                    pose: Some(pose(&at)),
                    size: Some(vector(&[d.norm().max(0.02), 0.06, 0.06].into())),
                    color: brown,
                }],
                ..Default::default()
            });
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    fn send_scene(&mut self, ns: u64) {
        let stamp = Some(timestamp(ns));
        for e in &mut self.scene.entities {
            e.timestamp = stamp;
        }
        self.channels.scene.log_with_time(&self.scene, ns);
        let urdf = RobotDescription {
            data: self.structure.urdf().to_string(),
        };
        self.channels.description.log_with_time(&urdf, ns);
        self.messages += 2;
    }

    /// Logs one tick on every per-tick channel (and a clamp event if a joint
    /// clamped).
    pub fn tick(&mut self, t: &TickLog<'_>) -> Result<()> {
        let ns = self.ns(t.time);
        let stamp = Some(timestamp(ns));
        let c = &self.channels;
        self.messages += 5;
        // Nothing is built for a channel nobody takes (a live view without
        // a viewer and no log): the loop then pays nothing.
        let relative = t.tasks.iter().any(|k| k.relative_to.is_some());
        let needed =
            c.tf.has_sinks() || (relative && (c.targets.has_sinks() || c.scene.has_sinks()));
        // Every link's pose, once, for the channels that need them.
        let poses = match needed {
            true => self.structure.forward_kinematics(t.q)?,
            false => Vec::new(),
        };
        let link = |name: &str| {
            let i = self.structure.links().iter().position(|l| l.name == name)?;
            poses.get(i).copied()
        };
        if c.tf.has_sinks() {
            let transforms = self
                .structure
                .links()
                .iter()
                .zip(&poses)
                .filter(|(l, _)| l.name != self.root)
                .map(|(l, p)| FrameTransform {
                    timestamp: stamp,
                    parent_frame_id: self.root.clone(),
                    child_frame_id: l.name.clone(),
                    translation: Some(vector(&p.translation.vector)),
                    rotation: Some(quaternion(p)),
                })
                .collect();
            c.tf.log_with_time(&FrameTransforms { transforms }, ns);
        }
        if c.joints.has_sinks() {
            let joints = self
                .joint_names
                .iter()
                .zip(t.q.iter().zip(t.qdot))
                .map(|(name, (&q, &v))| JointState {
                    name: name.clone(),
                    position: Some(q),
                    velocity: Some(v),
                    ..Default::default()
                })
                .collect();
            let joints = JointStates {
                timestamp: stamp,
                joints,
            };
            c.joints.log_with_time(&joints, ns);
        }
        if c.targets.has_sinks() {
            let mut targets = Vec::with_capacity(t.tasks.len());
            for k in t.tasks {
                let Some(target) = &k.target else { continue };
                // A relative task's target moves with its other link (none
                // where that link is gone with its module).
                match k.relative_to.map(link) {
                    Some(Some(b)) => targets.push(pose(&(b * target))),
                    Some(None) => {}
                    None => targets.push(pose(target)),
                }
            }
            let targets = PosesInFrame {
                timestamp: stamp,
                frame_id: self.root.clone(),
                poses: targets,
            };
            c.targets.log_with_time(&targets, ns);
        }
        if c.scene.has_sinks() && relative {
            c.scene.log_with_time(&self.held(t, link), ns);
            self.messages += 1;
        }
        if c.tasks.has_sinks() {
            let tasks = t.tasks.iter().map(|k| TaskState {
                link: k.link.to_string(),
                position_error: k.error.map(|e| e.position),
                orientation_error: k.error.map(|e| e.orientation),
            });
            let tasks = TaskStates {
                timestamp: timestamp(ns),
                tasks: tasks.collect(),
            };
            c.tasks.log_with_time(&tasks, ns);
        }
        let tick = Tick {
            timestamp: timestamp(ns),
            tick: t.tick,
            gamma: t.gamma,
            latency_us: t.latency_us,
            clamped: t.clamped.len() as u32,
        };
        c.tick.log_with_time(&tick, ns);
        if !t.clamped.is_empty() {
            let joints: Vec<&str> = t
                .clamped
                .iter()
                .map(|&j| self.joint_names[j].as_str())
                .collect();
            let message = format!("clamped to their limits: {}", joints.join(", "));
            self.event(t.time, EventKind::Clamp, &message)?;
        }
        if t.tick.is_multiple_of(SCENE_EVERY) {
            self.send_scene(ns);
        }
        if t.tick.is_multiple_of(FLUSH_EVERY) {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&self) -> Result<()> {
        match &self.mcap {
            Some((w, path)) => w.flush().map_err(|e| Error::Log {
                path: path.clone(),
                message: e.to_string(),
            }),
            None => Ok(()),
        }
    }

    /// Logs an event at `time` s of the run.
    pub fn event(&mut self, time: f64, kind: EventKind, message: &str) -> Result<()> {
        let ns = self.ns(time);
        let log = Log {
            timestamp: Some(timestamp(ns)),
            level: kind.level() as i32,
            message: message.to_string(),
            name: kind.name().to_string(),
            ..Default::default()
        };
        self.channels.events.log_with_time(&log, ns);
        self.messages += 1;
        Ok(())
    }

    /// Writes the MCAP summary, closes the file and stops the live view.
    pub fn finish(mut self) -> Result<()> {
        self.close()
    }

    fn close(&mut self) -> Result<()> {
        if let Some(live) = self.live.take() {
            live.stop().wait_blocking();
        }
        match self.mcap.take() {
            Some((w, path)) => w.close().map(drop).map_err(|e| Error::Log {
                path,
                message: e.to_string(),
            }),
            None => Ok(()),
        }
    }
}

impl Drop for Telemetry {
    fn drop(&mut self) {
        let _ = self.close();
    }
}

/// Starts the live view's server on `addr` (`HOST:PORT`) for `ctx`.
fn serve(ctx: &Arc<Context>, addr: &str) -> Result<WebSocketServerHandle> {
    let fail = |message: String| Error::Live {
        addr: addr.to_string(),
        message,
    };
    let bad = || Error::LiveAddress {
        addr: addr.to_string(),
    };
    let (host, port) = addr.rsplit_once(':').ok_or_else(bad)?;
    let port: u16 = port.parse().map_err(|_| bad())?;
    if host.is_empty() {
        return Err(bad());
    }
    ctx.websocket_server()
        .name("dpik")
        .bind(host, port)
        .start_blocking()
        .map_err(|e| fail(e.to_string()))
}

/// Sends every tick of whatever drives the robot to a [`Telemetry`]: the
/// tasks' targets from the references given through it, their errors and
/// the joints from the driver after each tick. A tick of period `dt` moves
/// the run's clock by `dt`; a velocity-only tick (`dt = 0`) is stamped with
/// the wall clock. With a live view the ticks keep to the wall clock (one
/// period each), so that a viewer sees the robot move at its real speed.
pub struct Recorder {
    telemetry: Telemetry,
    links: Vec<String>,
    /// Per task: a relative task's other link, and its tool.
    partners: Vec<Option<String>>,
    tools: Vec<Pose>,
    /// Per task, its reference and the run's time when it was set (s).
    refs: Vec<Option<(Reference, f64)>>,
    errors: Vec<Option<PoseError>>,
    tick: u64,
    time: f64,
    /// The wall clock at the first tick.
    started: Option<Instant>,
}

impl Recorder {
    /// A recorder of the run of `tasks` (in their order) into `telemetry`.
    pub fn new(telemetry: Telemetry, tasks: &[TaskSpec]) -> Recorder {
        Recorder {
            links: tasks.iter().map(|t| t.link.clone()).collect(),
            partners: tasks.iter().map(|t| t.relative_to.clone()).collect(),
            tools: tasks.iter().map(|t| *t.task.tool()).collect(),
            refs: vec![None; tasks.len()],
            errors: Vec::with_capacity(tasks.len()),
            tick: 0,
            time: 0.0,
            started: None,
            telemetry,
        }
    }

    /// The telemetry it writes.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// Ticks recorded so far.
    pub fn ticks(&self) -> u64 {
        self.tick
    }

    /// Logs an event now (at the last tick's time).
    pub fn event(&mut self, kind: EventKind, message: &str) -> Result<()> {
        self.telemetry.event(self.time, kind, message)
    }

    /// Finishes the telemetry (see [`Telemetry::finish`]).
    pub fn finish(self) -> Result<()> {
        self.telemetry.finish()
    }

    /// Task `index` took `reference` now (`None`: a velocity target, no
    /// pose to show).
    fn set(&mut self, index: usize, reference: Option<Reference>) {
        let time = self.time;
        if let Some(slot) = self.refs.get_mut(index) {
            *slot = reference.map(|r| (r, time));
        }
    }

    fn after_tick<D: Drive + ?Sized>(&mut self, d: &D, dt: f64) -> Result<()> {
        self.tick += 1;
        let start = *self.started.get_or_insert_with(Instant::now);
        if dt > 0.0 {
            self.time += dt;
            let due = Duration::try_from_secs_f64(self.time)
                .ok()
                .and_then(|t| start.checked_add(t));
            if let (Some(due), true) = (due, self.telemetry.live.is_some()) {
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
            }
        } else {
            self.time = self.time.max(start.elapsed().as_secs_f64());
        }
        d.task_errors(&mut self.errors)?;
        let time = self.time;
        let tasks: Vec<TaskLog<'_>> = (self.links.iter().zip(&self.partners).zip(&self.tools))
            .zip(&self.refs)
            .zip(&self.errors)
            .map(|((((link, b), tool), r), e)| TaskLog {
                link,
                relative_to: b.as_deref(),
                tool: *tool,
                target: r
                    .as_ref()
                    .and_then(|(r, set)| r.target_at(time - set))
                    .map(|(p, _, _)| p),
                error: *e,
            })
            .collect();
        let (q, qdot, clamped) = (d.positions(), d.velocities(), d.clamped());
        self.telemetry.tick(&TickLog {
            tick: self.tick,
            time,
            q: &q,
            qdot: &qdot,
            gamma: d.gamma(),
            latency_us: d.latency_us(),
            tasks: &tasks,
            clamped: &clamped,
        })
    }
}

/// A driver whose ticks a [`Recorder`] records, if there is one; a plain
/// driver otherwise. The driver's changes of the robot (modules that join
/// or leave) are logged as events, and the robot the log shows changes with
/// them.
pub struct Recorded<'a, D: Drive + ?Sized> {
    drive: &'a mut D,
    recorder: Option<&'a mut Recorder>,
    /// The driver's changes at the last tick, until [`Drive::changes`].
    changes: Vec<ModuleEvent>,
}

impl<'a, D: Drive + ?Sized> Recorded<'a, D> {
    /// `drive`, recorded by `recorder` if given.
    pub fn new(drive: &'a mut D, recorder: Option<&'a mut Recorder>) -> Recorded<'a, D> {
        Recorded {
            drive,
            recorder,
            changes: Vec::new(),
        }
    }

    /// Takes the driver's changes of the robot and logs them (also when the
    /// tick they came with failed).
    fn take_changes(&mut self) -> Result<()> {
        let changes = self.drive.changes();
        if let Some(r) = self.recorder.as_deref_mut() {
            for c in &changes {
                let kind = match c {
                    ModuleEvent::Joined { .. } => EventKind::Joined,
                    ModuleEvent::Left { .. } => EventKind::Left,
                    ModuleEvent::Refused { .. } => EventKind::Refused,
                };
                r.event(kind, &c.to_string())?;
            }
            let moved = changes
                .iter()
                .any(|c| !matches!(c, ModuleEvent::Refused { .. }));
            if let (true, Some(s)) = (moved, self.drive.structure()) {
                r.telemetry.set_structure(r.time, s);
            }
        }
        self.changes.extend(changes);
        Ok(())
    }

    /// Logs an event, if recording.
    pub fn event(&mut self, kind: EventKind, message: &str) -> Result<()> {
        match &mut self.recorder {
            Some(r) => r.event(kind, message),
            None => Ok(()),
        }
    }
}

impl<D: Drive + ?Sized> Drive for Recorded<'_, D> {
    fn tick(&mut self, dt: f64) -> Result<()> {
        let ticked = self.drive.tick(dt);
        self.take_changes()?;
        ticked?;
        match &mut self.recorder {
            Some(r) => r.after_tick(&*self.drive, dt),
            None => Ok(()),
        }
    }

    fn task_errors(&self, out: &mut Vec<Option<PoseError>>) -> Result<()> {
        self.drive.task_errors(out)
    }

    fn positions(&self) -> Vec<f64> {
        self.drive.positions()
    }

    fn velocities(&self) -> Vec<f64> {
        self.drive.velocities()
    }

    fn gamma(&self) -> f64 {
        self.drive.gamma()
    }

    fn clamped(&self) -> Vec<usize> {
        self.drive.clamped()
    }

    fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        self.drive.set_reference(index, reference)?;
        if let Some(r) = self.recorder.as_deref_mut() {
            r.set(index, Some(reference));
        }
        Ok(())
    }

    /// The task has no target pose to show from now on.
    fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        self.drive.set_velocity_target(index, theta)?;
        if let Some(r) = self.recorder.as_deref_mut() {
            r.set(index, None);
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        self.drive.stop()
    }

    fn latency_us(&self) -> Option<f64> {
        self.drive.latency_us()
    }

    fn changes(&mut self) -> Vec<ModuleEvent> {
        std::mem::take(&mut self.changes)
    }

    fn structure(&self) -> Option<&Structure> {
        self.drive.structure()
    }
}
