//! MCAP logs of a control run that Foxglove opens without ROS: JSON messages
//! with JSON-schema schemas, one message per tick per channel.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | every link's pose in the root link's frame (the 3D panel shows the structure move) |
//! | `/joint_states` | `dpik.JointState` | names, positions, velocities (mirrors `sensor_msgs/JointState`) |
//! | `/tasks` | `dpik.TaskState` | per task: link, target pose, position and orientation error |
//! | `/tick` | `dpik.Tick` | tick number, root γ, latency, joints clamped |
//! | `/events` | `dpik.Event` | clamps, faults, interruptions (only when they happen) |
//!
//! Every message's own `timestamp` field equals its log time (Foxglove's 3D
//! panel reads the field): the run's start time plus the ticks' periods. The
//! file is written in chunks and flushed every [`FLUSH_EVERY`] ticks;
//! [`McapLog::finish`] writes the summary, and dropping the log finishes it
//! too, so the log is complete after a normal end, a fault or Ctrl-C.

use crate::error::{Error, Result};
use crate::motion::{Drive, TickState};
use crate::structure::Structure;
use dpik_core::Pose;
use mcap::records::MessageHeader;
use nalgebra::UnitQuaternion;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Ticks between two flushes of the file.
pub const FLUSH_EVERY: u64 = 100;

const TIME: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#;

fn vector3() -> Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn quaternion() -> Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}})
}

fn time_schema() -> Value {
    serde_json::from_str(TIME).expect("a literal") // ok: a constant
}

fn numbers() -> Value {
    json!({"type": "array", "items": {"type": "number"}})
}

/// The channels: (topic, schema name, JSON schema).
fn channels() -> Vec<(&'static str, &'static str, Value)> {
    let frame = json!({
        "type": "object",
        "title": "foxglove.FrameTransform",
        "properties": {
            "timestamp": time_schema(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vector3(),
            "rotation": quaternion(),
        }
    });
    let pose = json!({"type": "object", "properties": {"position": vector3(), "orientation": quaternion()}});
    vec![
        (
            "/tf",
            "foxglove.FrameTransforms",
            json!({"title": "foxglove.FrameTransforms", "type": "object",
                   "properties": {"transforms": {"type": "array", "items": frame}}}),
        ),
        (
            "/joint_states",
            "dpik.JointState",
            json!({"title": "dpik.JointState", "type": "object",
                   "description": "Joint positions (rad or m) and velocities (rad/s or m/s), as sensor_msgs/JointState",
                   "properties": {"timestamp": time_schema(),
                                  "name": {"type": "array", "items": {"type": "string"}},
                                  "position": numbers(), "velocity": numbers(), "effort": numbers()}}),
        ),
        (
            "/tasks",
            "dpik.TaskState",
            json!({"title": "dpik.TaskState", "type": "object",
                   "properties": {"timestamp": time_schema(),
                                  "tasks": {"type": "array", "items": {"type": "object", "properties": {
                                      "link": {"type": "string"},
                                      "target": pose,
                                      "position_error": {"type": "number", "description": "m"},
                                      "orientation_error": {"type": "number", "description": "rad"}}}}}}),
        ),
        (
            "/tick",
            "dpik.Tick",
            json!({"title": "dpik.Tick", "type": "object",
                   "properties": {"timestamp": time_schema(), "tick": {"type": "integer"},
                                  "gamma": {"type": "number", "description": "the root's optimal cost"},
                                  "latency_us": {"type": "number"},
                                  "clamped": {"type": "integer", "description": "joints that clamped q̇ to their limits"}}}),
        ),
        (
            "/events",
            "dpik.Event",
            json!({"title": "dpik.Event", "type": "object",
                   "properties": {"timestamp": time_schema(), "tick": {"type": "integer"},
                                  "kind": {"type": "string", "enum": ["clamp", "fault", "interrupted", "unreachable", "note"]},
                                  "message": {"type": "string"}}}),
        ),
    ]
}

/// A channel of the log, by purpose.
#[derive(Clone, Copy)]
enum Topic {
    Tf = 0,
    Joints = 1,
    Tasks = 2,
    Tick = 3,
    Events = 4,
}

/// What one tick logs about a task.
#[derive(Clone, Debug)]
pub struct TaskLog<'a> {
    /// The task's link.
    pub link: &'a str,
    /// Its target pose now (world), if it has one.
    pub target: Option<Pose>,
    /// (orientation error in rad, position error in m), if it has a target.
    pub error: Option<(f64, f64)>,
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

/// An MCAP log being written.
pub struct McapLog {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    channels: [u16; 5],
    sequence: u32,
    start_ns: u64,
    structure: Structure,
    joint_names: Vec<String>,
    messages: u64,
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn pose_json(p: &Pose) -> Value {
    let q = UnitQuaternion::from_rotation_matrix(&p.rotation);
    let t = p.translation.vector;
    json!({"position": {"x": t.x, "y": t.y, "z": t.z},
           "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}})
}

impl McapLog {
    /// Creates `path` for a run of `structure`, time stamps from now.
    pub fn create(path: impl AsRef<Path>, structure: &Structure) -> Result<McapLog> {
        let path = path.as_ref().to_path_buf();
        let fail = |e: &dyn std::fmt::Display| Error::Log {
            path: path.clone(),
            message: e.to_string(),
        };
        let file = File::create(&path).map_err(|e| fail(&e))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(concat!("dpik ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(256 * 1024))
            .create(BufWriter::new(file))
            .map_err(|e| fail(&e))?;
        let mut ids = [0u16; 5];
        for (i, (topic, name, schema)) in channels().into_iter().enumerate() {
            let data = serde_json::to_vec(&schema).map_err(|e| fail(&e))?;
            let schema_id = writer
                .add_schema(name, "jsonschema", &data)
                .map_err(|e| fail(&e))?;
            ids[i] = writer
                .add_channel(schema_id, topic, "json", &BTreeMap::new())
                .map_err(|e| fail(&e))?;
        }
        let start_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        Ok(McapLog {
            writer,
            path,
            channels: ids,
            sequence: 0,
            start_ns,
            structure: structure.clone(),
            joint_names: structure
                .joint_names()
                .iter()
                .map(|s| s.to_string())
                .collect(),
            messages: 0,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn error(&self, e: &dyn std::fmt::Display) -> Error {
        Error::Log {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    fn write(&mut self, topic: Topic, ns: u64, mut body: Value) -> Result<()> {
        body["timestamp"] = stamp(ns);
        let data = serde_json::to_vec(&body).map_err(|e| self.error(&e))?;
        self.sequence += 1;
        let header = MessageHeader {
            channel_id: self.channels[topic as usize],
            sequence: self.sequence,
            log_time: ns,
            publish_time: ns,
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| self.error(&e))?;
        self.messages += 1;
        Ok(())
    }

    fn ns(&self, time: f64) -> u64 {
        self.start_ns + (time.max(0.0) * 1e9).round() as u64
    }

    /// Logs one tick on every channel (and a clamp event if a joint clamped).
    pub fn tick(&mut self, t: &TickLog<'_>) -> Result<()> {
        let ns = self.ns(t.time);
        let poses = self.structure.forward_kinematics(t.q)?;
        let root = self.structure.root_link().to_string();
        let transforms: Vec<Value> = self
            .structure
            .links()
            .iter()
            .zip(&poses)
            .filter(|(l, _)| l.name != root)
            .map(|(l, p)| {
                let q = UnitQuaternion::from_rotation_matrix(&p.rotation);
                let v = p.translation.vector;
                json!({"timestamp": stamp(ns), "parent_frame_id": root, "child_frame_id": l.name,
                       "translation": {"x": v.x, "y": v.y, "z": v.z},
                       "rotation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}})
            })
            .collect();
        self.write(Topic::Tf, ns, json!({ "transforms": transforms }))?;
        let names = self.joint_names.clone();
        self.write(
            Topic::Joints,
            ns,
            json!({"name": names, "position": t.q, "velocity": t.qdot, "effort": []}),
        )?;
        let tasks: Vec<Value> = t
            .tasks
            .iter()
            .map(|task| {
                let (r, p) = task
                    .error
                    .map_or((Value::Null, Value::Null), |(r, p)| (json!(r), json!(p)));
                json!({"link": task.link,
                       "target": task.target.as_ref().map_or(Value::Null, pose_json),
                       "position_error": p, "orientation_error": r})
            })
            .collect();
        self.write(Topic::Tasks, ns, json!({ "tasks": tasks }))?;
        self.write(
            Topic::Tick,
            ns,
            json!({"tick": t.tick, "gamma": t.gamma, "latency_us": t.latency_us, "clamped": t.clamped.len()}),
        )?;
        if !t.clamped.is_empty() {
            let joints: Vec<&str> = t
                .clamped
                .iter()
                .map(|&j| self.joint_names[j].as_str())
                .collect();
            let message = format!("clamped to their limits: {}", joints.join(", "));
            self.event(t.tick, t.time, "clamp", &message)?;
        }
        if t.tick.is_multiple_of(FLUSH_EVERY) {
            self.writer.flush().map_err(|e| self.error(&e))?;
        }
        Ok(())
    }

    /// Logs tick `tick` at `time` s of a closed loop, from what the loop
    /// reports ([`TickState`]) and what the driver holds after it.
    pub fn closed_loop_tick(
        &mut self,
        tick: u64,
        time: f64,
        state: &TickState<'_>,
        drive: &dyn Drive,
        tasks: &[TaskLog<'_>],
    ) -> Result<()> {
        let (q, qdot) = (drive.positions(), drive.velocities());
        self.tick(&TickLog {
            tick,
            time,
            q: &q,
            qdot: &qdot,
            gamma: drive.gamma(),
            latency_us: drive.latency_us(),
            tasks,
            clamped: state.clamped,
        })
    }

    /// Logs an event: `kind` is "clamp", "fault", "interrupted",
    /// "unreachable" or "note".
    pub fn event(&mut self, tick: u64, time: f64, kind: &str, message: &str) -> Result<()> {
        let ns = self.ns(time);
        self.write(
            Topic::Events,
            ns,
            json!({"tick": tick, "kind": kind, "message": message}),
        )
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish().map_err(|e| self.error(&e))?;
        Ok(())
    }
}
