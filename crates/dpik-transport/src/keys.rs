//! Every Zenoh key expression dpik uses, built here and nowhere else. A name
//! inside a key (a module's, an endpoint, a runtime's tag) is one chunk,
//! escaped by [`chunk`] so that no name can reach another key.
//!
//! | key | what |
//! |---|---|
//! | `dpik/<tag>/handle` | a runtime's handle is alive (liveliness): its workers leave when it goes |
//! | `dpik/<tag>/alive/<part>` | worker `part` of the runtime is alive (liveliness) |
//! | `dpik/<tag>/w/<part>` | the samples for worker `part`: commands, up, down and coupled messages |
//! | `dpik/<tag>/r` | the workers' reports to the handle |
//! | `dpik/worker/<endpoint>` | a `dpik worker --zenoh-listen ENDPOINT` takes its parts (queryable) |
//! | `dpik/modules/alive/<module>` | a module process is alive (liveliness) |
//! | `dpik/modules/leaving/<module>` | it asked to leave (liveliness) |
//! | `dpik/modules/describe/<module>` | its module file, plug and host (queryable) |
//! | `dpik/modules/part/<module>` | it takes the part of a runtime placed on it (queryable) |

/// `name` as one chunk of a key: every byte but an ASCII letter, a digit
/// and `-` written as `_` and its two hex digits (a chunk holds no `/`,
/// `*`, `$`, `?` or `#`, and two names give two chunks).
pub fn chunk(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    for b in name.bytes() {
        if b.is_ascii_alphanumeric() || b == b'-' {
            out.push(b as char);
        } else {
            out.push_str(&format!("_{b:02x}"));
        }
    }
    out
}

/// The name of a [`chunk`], if it is one.
pub fn unchunk(chunk: &str) -> Option<String> {
    let mut bytes = Vec::with_capacity(chunk.len());
    let raw = chunk.as_bytes();
    let mut i = 0;
    while i < raw.len() {
        if raw[i] == b'_' {
            let hex = chunk.get(i + 1..i + 3)?;
            bytes.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            bytes.push(raw[i]);
            i += 1;
        }
    }
    String::from_utf8(bytes).ok()
}

/// The last chunk of `key`, unescaped: the name of whatever it names.
pub fn last_name(key: &str) -> Option<String> {
    key.rsplit('/').next().and_then(unchunk)
}

/// A runtime's key for `what`, under its `tag`.
fn of_runtime(tag: &str, what: &str) -> String {
    format!("dpik/{}/{what}", chunk(tag))
}

/// The liveliness key of a runtime's handle.
pub fn handle(tag: &str) -> String {
    of_runtime(tag, "handle")
}

/// The liveliness key of worker `part` of a runtime.
pub fn worker_alive(tag: &str, part: usize) -> String {
    of_runtime(tag, &format!("alive/{part}"))
}

/// The key expression of every worker's liveliness of a runtime; the part
/// is a key's last chunk.
pub fn workers_alive(tag: &str) -> String {
    of_runtime(tag, "alive/*")
}

/// Where worker `part` of a runtime takes its samples.
pub fn worker_inbox(tag: &str, part: usize) -> String {
    of_runtime(tag, &format!("w/{part}"))
}

/// Where a runtime's workers send their reports.
pub fn reports(tag: &str) -> String {
    of_runtime(tag, "r")
}

/// Where a worker listening on `endpoint` (`dpik worker --zenoh-listen`)
/// takes its parts.
pub fn worker(endpoint: &str) -> String {
    format!("dpik/worker/{}", chunk(endpoint))
}

/// What a module process announces and serves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModuleKey {
    /// It is alive (a liveliness token).
    Alive,
    /// It asked to leave (a liveliness token).
    Leaving,
    /// Its module file, plug and host (a queryable).
    Describe,
    /// It takes the part of a runtime placed on it (a queryable).
    Part,
}

impl ModuleKey {
    fn chunk(self) -> &'static str {
        match self {
            ModuleKey::Alive => "alive",
            ModuleKey::Leaving => "leaving",
            ModuleKey::Describe => "describe",
            ModuleKey::Part => "part",
        }
    }
}

/// Module `name`'s key for `what`.
pub fn module(what: ModuleKey, name: &str) -> String {
    format!("dpik/modules/{}/{}", what.chunk(), chunk(name))
}

/// The key expression of every module's key for `what`; the module is a
/// key's [`last_name`].
pub fn modules(what: ModuleKey) -> String {
    format!("dpik/modules/{}/*", what.chunk())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_their_keys_and_stay_one_chunk() {
        for name in [
            "panda_joint1",
            "right/panda_link0",
            "a:b*c$d?e#f",
            "ünï",
            "tcp/1.2.3.4:7447",
        ] {
            for k in [module(ModuleKey::Alive, name), worker(name), handle(name)] {
                let chunks: Vec<&str> = k.split('/').collect();
                let c = if k.ends_with("/handle") {
                    chunks[1]
                } else {
                    chunks[chunks.len() - 1]
                };
                assert!(
                    c.chars()
                        .all(|c| c.is_ascii_alphanumeric() || "-_".contains(c)),
                    "{k}"
                );
                assert_eq!(unchunk(c).as_deref(), Some(name));
            }
        }
        assert_ne!(worker("a_b"), worker("a/b"));
        assert_eq!(
            last_name(&module(ModuleKey::Part, "x/y")).as_deref(),
            Some("x/y")
        );
    }
}
