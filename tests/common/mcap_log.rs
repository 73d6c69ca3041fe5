//! Reads an MCAP log of dpik back with the mcap crate, decodes every
//! message from the protobuf schema the log carries (prost-reflect), and
//! checks what every log must hold.

use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor, ReflectMessage, Value};
use serde_json::{Map, Value as Json};
use std::collections::BTreeMap;

/// A decoded protobuf message as JSON: fields by their proto names, a
/// `google.protobuf.Timestamp` as `{seconds, nanos}`, unset optional
/// fields left out.
pub fn to_json(m: &DynamicMessage) -> Json {
    let mut out = Map::new();
    for field in m.descriptor().fields() {
        if field.supports_presence() && !m.has_field(&field) {
            continue;
        }
        out.insert(field.name().to_string(), value(&m.get_field(&field)));
    }
    Json::Object(out)
}

fn value(v: &Value) -> Json {
    match v {
        Value::Bool(b) => Json::from(*b),
        Value::I32(x) => Json::from(*x),
        Value::I64(x) => Json::from(*x),
        Value::U32(x) => Json::from(*x),
        Value::U64(x) => Json::from(*x),
        Value::F32(x) => Json::from(*x),
        Value::F64(x) => Json::from(*x),
        Value::String(s) => Json::from(s.as_str()),
        Value::Bytes(b) => Json::from(b.len()),
        Value::EnumNumber(n) => Json::from(*n),
        Value::Message(m) => to_json(m),
        Value::List(l) => Json::Array(l.iter().map(value).collect()),
        Value::Map(m) => Json::Object(
            m.iter()
                .map(|(k, v)| (format!("{k:?}"), value(v)))
                .collect(),
        ),
    }
}

/// The descriptor of protobuf schema `name` from its `FileDescriptorSet`.
pub fn descriptor(name: &str, data: &[u8]) -> MessageDescriptor {
    let pool = DescriptorPool::decode(data).expect("a FileDescriptorSet");
    pool.get_message_by_name(name)
        .unwrap_or_else(|| panic!("the schema holds {name}"))
}

/// One log, read back: per topic, the messages (log time, body as JSON).
pub struct Log {
    pub topics: BTreeMap<String, Vec<(u64, Json)>>,
    pub schemas: BTreeMap<String, String>,
}

impl Log {
    /// Reads `path`; panics if it is not a complete MCAP file (summary and
    /// footer written) or a message does not decode with its schema.
    pub fn read(path: &std::path::Path) -> Log {
        let bytes = std::fs::read(path).expect("the log exists");
        let summary = mcap::Summary::read(&bytes)
            .expect("a valid MCAP file")
            .expect("with its summary: the log was finished");
        let mut topics: BTreeMap<String, Vec<(u64, Json)>> = BTreeMap::new();
        let mut schemas = BTreeMap::new();
        let mut descriptors: BTreeMap<u16, MessageDescriptor> = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).expect("messages") {
            let m = m.expect("a readable message");
            let s = m
                .channel
                .schema
                .as_ref()
                .expect("every channel has a schema");
            assert_eq!(s.encoding, "protobuf");
            assert_eq!(m.channel.message_encoding, "protobuf");
            schemas.insert(m.channel.topic.clone(), s.name.clone());
            let d = descriptors
                .entry(m.channel.id)
                .or_insert_with(|| descriptor(&s.name, &s.data));
            let body = DynamicMessage::decode(d.clone(), &m.data[..])
                .unwrap_or_else(|e| panic!("{}: does not decode: {e}", m.channel.topic));
            topics
                .entry(m.channel.topic.clone())
                .or_default()
                .push((m.log_time, to_json(&body)));
        }
        let stats = summary.stats.expect("statistics");
        let total: usize = topics.values().map(Vec::len).sum();
        assert_eq!(
            stats.message_count as usize, total,
            "the summary counts every message"
        );
        Log { topics, schemas }
    }

    /// Checks the per-tick channels: Foxglove's schemas, one message per
    /// tick each, ticks 1..=n in order, every message's `timestamp` field
    /// equal to its log time; and the robot: its URDF and one entity per
    /// link in the scene. Returns n.
    pub fn check_ticks(&self) -> u64 {
        for (topic, schema) in [
            ("/tf", "foxglove.FrameTransforms"),
            ("/joint_states", "foxglove.JointStates"),
            ("/targets", "foxglove.PosesInFrame"),
            ("/tasks", "taskstates.TaskStates"),
            ("/tick", "tick.Tick"),
            ("/scene", "foxglove.SceneUpdate"),
            ("/robot_description", "robotdescription.RobotDescription"),
        ] {
            assert_eq!(self.schemas[topic], schema, "{topic}");
        }
        if self.topics.contains_key("/events") {
            assert_eq!(self.schemas["/events"], "foxglove.Log");
        }
        let ticks = &self.topics["/tick"];
        let n = ticks.len() as u64;
        for (i, (_, body)) in ticks.iter().enumerate() {
            assert_eq!(
                body["tick"].as_u64(),
                Some(i as u64 + 1),
                "ticks in order, none missing"
            );
        }
        let ns = |stamp: &Json| {
            stamp["seconds"].as_i64().unwrap_or(0) as u64 * 1_000_000_000
                + stamp["nanos"].as_i64().unwrap_or(0) as u64
        };
        for topic in ["/joint_states", "/targets", "/tasks", "/tick", "/events"] {
            for (log_time, body) in self.topics.get(topic).into_iter().flatten() {
                assert_eq!(
                    ns(&body["timestamp"]),
                    *log_time,
                    "{topic}: timestamp field = log time"
                );
            }
        }
        for topic in ["/tf", "/joint_states", "/targets", "/tasks"] {
            assert_eq!(
                self.topics[topic].len() as u64,
                n,
                "{topic}: one message per tick"
            );
        }
        for (log_time, body) in &self.topics["/tf"] {
            for t in body["transforms"].as_array().unwrap() {
                assert_eq!(ns(&t["timestamp"]), *log_time);
                assert!(t["translation"]["x"].is_number() && t["rotation"]["w"].is_number());
            }
        }
        let urdf = &self.topics["/robot_description"][0].1["data"];
        assert!(urdf.as_str().unwrap().contains("<robot"), "the URDF");
        let frames = self.topics["/tf"][0].1["transforms"]
            .as_array()
            .unwrap()
            .len();
        let entities = self.topics["/scene"][0].1["entities"].as_array().unwrap();
        assert_eq!(entities.len(), frames + 1, "one entity per link");
        n
    }

    /// The events of `kind` (the `name` of their `foxglove.Log`).
    pub fn events(&self, kind: &str) -> Vec<&Json> {
        self.topics
            .get("/events")
            .into_iter()
            .flatten()
            .map(|(_, b)| b)
            .filter(|b| b["name"] == kind)
            .collect()
    }
}
