//! The MCAP log and the live view of a run: the sinks of its channels.

use crate::error::{Error, Result};
use crate::scene::{obstacles, scene};
use crate::schemas::{
    level, pose, quaternion, timestamp, vector, Channels, RobotDescription, TaskState, TaskStates,
    Tick,
};
use dpik_core::{Pose, PoseError};
use dpik_model::collision::Scene;
use dpik_model::structure::Structure;
use dpik_runtime::EventKind;
use foxglove::schemas::{
    scene_entity_deletion, Color, CubePrimitive, FrameTransform, FrameTransforms, JointState,
    JointStates, Log, PosesInFrame, SceneEntity, SceneEntityDeletion, SceneUpdate,
};
use foxglove::{Context, McapWriterHandle, WebSocketServerHandle};
use nalgebra::UnitQuaternion;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    /// Its priority level.
    pub level: u32,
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
    /// The root's `γ_k`, one per priority level.
    pub gammas: &'a [f64],
    /// (joint, level) where a strict level was near-singular.
    pub near_singular: &'a [(usize, u32)],
    /// Tick latency (µs), where measured.
    pub latency_us: Option<f64>,
    /// The tasks.
    pub tasks: &'a [TaskLog<'a>],
    /// Joints (indices in `q`) held at a bound of their `q̇` at the end of
    /// this tick (ALGORITHM.md §12).
    pub at_bounds: &'a [usize],
    /// Where the run watches its collision geometry: the pairs near.
    pub clearance: Option<ClearanceLog<'a>>,
}

/// What one tick logs of the robot's clearance: how many pairs are nearer
/// than the run's margin, and the nearest.
#[derive(Clone, Copy, Debug)]
pub struct ClearanceLog<'a> {
    /// The pairs nearer than the margin.
    pub near: usize,
    /// The nearest pair's parts (a link, a link or an obstacle) and their
    /// distance (m; negative in penetration).
    pub nearest: Option<(&'a str, &'a str, f64)>,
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
    /// The last tick's near-singular levels (an event when they change).
    near_singular: Vec<(usize, u32)>,
    /// The joints held at a bound in the last tick logged.
    at_bounds: Vec<usize>,
    /// The scene's obstacles, drawn with the robot.
    obstacles: Vec<SceneEntity>,
    /// A pair was in penetration in the last tick logged.
    penetrating: bool,
    messages: u64,
    /// Dropped last: the channels and sinks belong to it.
    _ctx: Arc<Context>,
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
            near_singular: Vec::new(),
            at_bounds: Vec::new(),
            obstacles: Vec::new(),
            penetrating: false,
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
        self.scene.entities.extend(self.obstacles.iter().cloned());
        self.scene.deletions = vec![SceneEntityDeletion {
            timestamp: Some(timestamp(ns)),
            r#type: scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }];
        self.send_scene(ns);
        self.scene.deletions.clear();
    }

    /// The obstacles of `scene` are drawn with the robot from now on (in
    /// the world frame, the root link's).
    pub fn set_obstacles(&mut self, scene: &Scene) {
        self.scene
            .entities
            .retain(|e| !e.id.starts_with("obstacle/"));
        self.obstacles = obstacles(scene, &self.root);
        self.scene.entities.extend(self.obstacles.iter().cloned());
        self.send_scene(self.start_ns);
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

    /// Logs one tick on every per-tick channel (and an event where the
    /// joints held at a bound, or the near-singular levels, changed).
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
                level: k.level,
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
            level_costs: t.gammas.to_vec(),
            near_singular: t.near_singular.len() as u32,
            latency_us: t.latency_us,
            at_bound: t.at_bounds.len() as u32,
            pairs_near: t.clearance.map(|c| c.near as u32),
            min_distance: t.clearance.and_then(|c| c.nearest).map(|(_, _, d)| d),
        };
        c.tick.log_with_time(&tick, ns);
        if let Some(c) = t.clearance {
            let nearest = c.nearest.filter(|&(_, _, d)| d < 0.0);
            if nearest.is_some() != self.penetrating {
                self.penetrating = nearest.is_some();
                let message = match nearest {
                    Some((a, b, d)) => {
                        format!("{a} and {b} in penetration ({:.1} mm deep)", -d * 1e3)
                    }
                    None => "no pair in penetration".to_string(),
                };
                self.event(t.time, EventKind::Contact, &message)?;
            }
        }
        if t.at_bounds != self.at_bounds.as_slice() {
            self.at_bounds = t.at_bounds.to_vec();
            let joints: Vec<&str> = (t.at_bounds.iter())
                .map(|&j| self.joint_names[j].as_str())
                .collect();
            let message = if joints.is_empty() {
                "no joint at a bound".to_string()
            } else {
                format!(
                    "held at a bound (position or speed limit): {}",
                    joints.join(", ")
                )
            };
            self.event(t.time, EventKind::Bound, &message)?;
        }
        if t.near_singular != self.near_singular.as_slice() {
            self.near_singular = t.near_singular.to_vec();
            if !t.near_singular.is_empty() {
                let at: Vec<String> = (t.near_singular.iter())
                    .map(|&(j, l)| format!("level {l} at {}", self.joint_names[j]))
                    .collect();
                let message = format!("near-singular (large gains, exact): {}", at.join(", "));
                self.event(t.time, EventKind::NearSingular, &message)?;
            }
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
            level: level(kind) as i32,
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
