//! Reads an MCAP log of dpik back with the mcap crate and checks what every
//! log must hold.

use std::collections::BTreeMap;

/// One log, read back: per topic, the messages (log time, JSON body).
pub struct Log {
    pub topics: BTreeMap<String, Vec<(u64, serde_json::Value)>>,
    pub schemas: BTreeMap<String, String>,
}

impl Log {
    /// Reads `path`; panics if it is not a complete MCAP file (summary and
    /// footer written).
    pub fn read(path: &std::path::Path) -> Log {
        let bytes = std::fs::read(path).expect("the log exists");
        let summary = mcap::Summary::read(&bytes)
            .expect("a valid MCAP file")
            .expect("with its summary: the log was finished");
        let mut topics: BTreeMap<String, Vec<(u64, serde_json::Value)>> = BTreeMap::new();
        let mut schemas = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).expect("messages") {
            let m = m.expect("a readable message");
            let body: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON");
            if let Some(s) = &m.channel.schema {
                schemas.insert(m.channel.topic.clone(), s.name.clone());
                assert_eq!(s.encoding, "jsonschema");
            }
            assert_eq!(m.channel.message_encoding, "json");
            topics
                .entry(m.channel.topic.clone())
                .or_default()
                .push((m.log_time, body));
        }
        let stats = summary.stats.expect("statistics");
        let total: usize = topics.values().map(Vec::len).sum();
        assert_eq!(
            stats.message_count as usize, total,
            "the summary counts every message"
        );
        Log { topics, schemas }
    }

    /// Checks the per-tick channels: one message per tick each, ticks 1..=n
    /// in order, and every message's `timestamp` field equal to its log time.
    /// Returns n.
    pub fn check_ticks(&self) -> u64 {
        assert_eq!(self.schemas["/tf"], "foxglove.FrameTransforms");
        assert_eq!(self.schemas["/joint_states"], "dpik.JointState");
        assert_eq!(self.schemas["/tasks"], "dpik.TaskState");
        assert_eq!(self.schemas["/tick"], "dpik.Tick");
        let ticks = &self.topics["/tick"];
        let n = ticks.len() as u64;
        for (i, (_, body)) in ticks.iter().enumerate() {
            assert_eq!(
                body["tick"].as_u64(),
                Some(i as u64 + 1),
                "ticks in order, none missing"
            );
        }
        for topic in ["/tf", "/joint_states", "/tasks", "/tick", "/events"] {
            for (log_time, body) in self.topics.get(topic).into_iter().flatten() {
                let stamp = &body["timestamp"];
                let ns = stamp["sec"].as_u64().unwrap() * 1_000_000_000
                    + stamp["nsec"].as_u64().unwrap();
                assert_eq!(ns, *log_time, "{topic}: timestamp field = log time");
            }
        }
        for topic in ["/tf", "/joint_states", "/tasks"] {
            assert_eq!(
                self.topics[topic].len() as u64,
                n,
                "{topic}: one message per tick"
            );
        }
        for (_, body) in &self.topics["/tf"] {
            for t in body["transforms"].as_array().unwrap() {
                assert_eq!(t["timestamp"], body["timestamp"]);
                assert!(t["translation"]["x"].is_number() && t["rotation"]["w"].is_number());
            }
        }
        n
    }

    /// The events of `kind`.
    pub fn events(&self, kind: &str) -> Vec<&serde_json::Value> {
        self.topics
            .get("/events")
            .into_iter()
            .flatten()
            .map(|(_, b)| b)
            .filter(|b| b["kind"] == kind)
            .collect()
    }
}
