//! The architecture, held: the crates depend on each other only along the
//! arrows (core ← model ← runtime ← telemetry ← {program, Python};
//! core ← transport ← runtime), and inside a crate no module imports one of
//! a layer above its own (nor an item through the crate's root, or through
//! its parent module's root). Each crate's layers are listed here, lowest
//! first; a module new to a crate must be given its place.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The workspace's crates, their folders, and the dpik crates each may
/// depend on (the arrows).
const CRATES: &[(&str, &str, &[&str])] = &[
    ("dpik-core", "crates/dpik-core", &[]),
    ("dpik-model", "crates/dpik-model", &["dpik-core"]),
    ("dpik-transport", "crates/dpik-transport", &["dpik-core"]),
    (
        "dpik-runtime",
        "crates/dpik-runtime",
        &["dpik-core", "dpik-model", "dpik-transport"],
    ),
    (
        "dpik-telemetry",
        "crates/dpik-telemetry",
        &["dpik-core", "dpik-model", "dpik-runtime"],
    ),
    (
        "dpik",
        ".",
        &[
            "dpik-core",
            "dpik-model",
            "dpik-transport",
            "dpik-runtime",
            "dpik-telemetry",
        ],
    ),
    ("dpik-cli", "crates/dpik-cli", &["dpik"]),
    (
        "dpik-py",
        "crates/dpik-py",
        &["dpik", "dpik-core", "dpik-py-macros"],
    ),
];

/// Each crate's modules, by layer, lowest first; a module's own submodules
/// are listed under it (`runtime/`), the same way.
const LAYERS: &[(&str, &[&str])] = &[
    (
        "crates/dpik-core/src",
        &[
            "error",
            "screw",
            "kinematics",
            "trajectory",
            "quadratic",
            "factor",
            "cost",
            "wide",
            "levels",
            "task",
            "message",
            "pcu",
        ],
    ),
    (
        "crates/dpik-core/src/message",
        &["status", "up", "down", "sweep", "coupled", "control"],
    ),
    (
        "crates/dpik-core/src/pcu",
        &["rows", "body", "coupled", "root", "joint"],
    ),
    (
        "crates/dpik-model/src",
        &[
            "error",
            "xml",
            "structure",
            "damping",
            "tasks",
            "coupling",
            "oracle",
            "qp",
            "collision",
            "modules",
        ],
    ),
    (
        "crates/dpik-model/src/structure",
        &["robot", "urdf", "network"],
    ),
    (
        "crates/dpik-model/src/collision",
        &["mesh", "solid", "urdf", "scene"],
    ),
    (
        "crates/dpik-transport/src",
        &[
            "error", "ports", "poll", "keys", "inproc", "iceoryx2", "zenoh", "mixed",
        ],
    ),
    (
        "crates/dpik-runtime/src",
        &[
            "error",
            "units",
            "motion",
            "coupling",
            "sequential",
            "session",
            "runtime",
        ],
    ),
    (
        "crates/dpik-runtime/src/runtime",
        &[
            "latency",
            "placement",
            "options",
            "blame",
            "stats",
            "actor",
            "worker",
            "spawn",
            "process",
            "hosts",
            "discovery",
            "deploy",
            "handle",
            "modular",
        ],
    ),
    (
        "crates/dpik-telemetry/src",
        &["error", "schemas", "scene", "telemetry", "recorder"],
    ),
    ("crates/dpik-cli/src", &["args", "session"]),
    (
        "crates/dpik-py/src",
        &[
            "convert",
            "trajectory",
            "task",
            "cache",
            "robot",
            "collision",
            "solve",
            "runtime",
        ],
    ),
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The dpik crates a manifest's `[dependencies]` name.
fn dpik_dependencies(manifest: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(manifest).expect("manifest");
    let mut deps = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            inside = line == "[dependencies]";
            continue;
        }
        if !inside {
            continue;
        }
        let name = line.split(['=', '.', ' ']).next().unwrap_or("");
        if name.starts_with("dpik") {
            deps.push(name.to_string());
        }
    }
    deps
}

#[test]
fn the_crates_depend_on_each_other_only_along_the_arrows() {
    for (name, dir, allowed) in CRATES {
        for dep in dpik_dependencies(&root().join(dir).join("Cargo.toml")) {
            assert!(
                allowed.contains(&dep.as_str()),
                "{name} depends on {dep}, which is not on its arrows (it may take {allowed:?})"
            );
        }
    }
    // The transport knows the messages, nothing of the robot.
    let transport = dpik_dependencies(&root().join("crates/dpik-transport/Cargo.toml"));
    assert_eq!(transport, ["dpik-core"]);
    // The program's own dependencies are the program's: no library names
    // them (scripts/test checks the whole tree with `cargo tree`).
    let libraries = CRATES
        .iter()
        .filter(|(n, ..)| !["dpik-cli", "dpik-py"].contains(n));
    for (name, dir, _) in libraries {
        let text = std::fs::read_to_string(root().join(dir).join("Cargo.toml")).expect("manifest");
        let deps = text.split("[dependencies]").nth(1).unwrap_or("");
        let deps = deps.split("\n[").next().unwrap_or("");
        for program in [
            "clap",
            "clap_complete",
            "indicatif",
            "signal-hook-registry",
            "ctrlc",
        ] {
            assert!(
                !deps
                    .lines()
                    .any(|l| l.trim().starts_with(&format!("{program} "))
                        || l.trim().starts_with(&format!("{program}."))),
                "{name} depends on the program's {program}"
            );
        }
    }
}

/// `src` without comments, string and char literals, and `#[cfg(test)]`
/// modules (tests may reach anything).
fn code(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if b.get(i + 1) == Some(&b'*') => {
                i += 2;
                while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                    i += 1;
                }
                i += 2;
            }
            b'"' => {
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    i += if b[i] == b'\\' { 2 } else { 1 };
                }
                i += 1;
                out.push_str("\"\"");
            }
            b'r' if b.get(i + 1) == Some(&b'#') || b.get(i + 1) == Some(&b'"') => {
                // A raw string: r"…" or r#"…"#.
                let mut j = i + 1;
                let mut hashes = 0;
                while b.get(j) == Some(&b'#') {
                    hashes += 1;
                    j += 1;
                }
                if b.get(j) != Some(&b'"')
                    || (i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
                {
                    out.push('r');
                    i += 1;
                    continue;
                }
                j += 1;
                let close: Vec<u8> = std::iter::once(b'"')
                    .chain(std::iter::repeat_n(b'#', hashes))
                    .collect();
                while j < b.len() && !b[j..].starts_with(&close) {
                    j += 1;
                }
                i = j + close.len();
                out.push_str("\"\"");
            }
            b'\''
                if b.get(i + 2) == Some(&b'\'')
                    || (b.get(i + 1) == Some(&b'\\') && b.get(i + 3) == Some(&b'\'')) =>
            {
                // A char literal ('x' or '\n'); a lifetime has no closing quote.
                i += if b[i + 1] == b'\\' { 4 } else { 3 };
            }
            c => {
                out.push(c as char);
                i += 1;
            }
        }
    }
    // Drop `#[cfg(test)] mod tests { … }`.
    while let Some(at) = out.find("#[cfg(test)]") {
        let Some(open) = out[at..].find('{').map(|k| at + k) else {
            break;
        };
        let mut depth = 0;
        let mut end = open;
        for (k, c) in out[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + k + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        out.replace_range(at..end, "");
    }
    out
}

/// The paths a file's code reaches through `crate::`, `super::` (and
/// `self::`), each as the module path it starts with, for a file of module
/// `me`.
fn reached(code: &str, me: &[String]) -> Vec<Vec<String>> {
    let mut found = Vec::new();
    let b = code.as_bytes();
    let word = |i: usize| {
        b.get(i)
            .is_some_and(|c| c.is_ascii_alphanumeric() || *c == b'_')
    };
    let mut i = 0;
    while i < b.len() {
        let start = ["crate::", "super::", "self::"]
            .iter()
            .find(|p| code[i..].starts_with(**p) && (i == 0 || !word(i - 1)));
        let Some(p) = start else {
            i += 1;
            continue;
        };
        let mut base: Vec<String> = match *p {
            "crate::" => Vec::new(),
            "super::" => me[..me.len().saturating_sub(1)].to_vec(),
            _ => me.to_vec(),
        };
        i += p.len();
        while code[i..].starts_with("super::") {
            base.pop();
            i += "super::".len();
        }
        // One path, or a group of them in braces.
        let mut paths = Vec::new();
        collect(code, &mut i, &base, &mut paths);
        found.extend(paths);
    }
    found
}

/// The paths at `*i` (a name, `a::b`, or `{a, b::c}`) under `base`.
fn collect(code: &str, i: &mut usize, base: &[String], out: &mut Vec<Vec<String>>) {
    let b = code.as_bytes();
    let skip = |i: &mut usize| {
        while *i < b.len() && (b[*i] as char).is_whitespace() {
            *i += 1;
        }
    };
    skip(i);
    if b.get(*i) == Some(&b'{') {
        *i += 1;
        loop {
            skip(i);
            if *i >= b.len() || b[*i] == b'}' {
                *i += 1;
                return;
            }
            collect(code, i, base, out);
            skip(i);
            if b.get(*i) == Some(&b',') {
                *i += 1;
            }
        }
    }
    let mut path = base.to_vec();
    loop {
        let s = *i;
        while *i < b.len() && (b[*i].is_ascii_alphanumeric() || b[*i] == b'_') {
            *i += 1;
        }
        if s == *i {
            break;
        }
        path.push(code[s..*i].to_string());
        if code[*i..].starts_with("::") {
            *i += 2;
            if b.get(*i) == Some(&b'{') {
                collect(code, i, &path, out);
                return;
            }
        } else {
            break;
        }
    }
    out.push(path);
}

/// The module of a source file under `src`.
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file
        .strip_prefix(src)
        .expect("under src")
        .with_extension("");
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if matches!(
        parts.last().map(String::as_str),
        Some("mod" | "lib" | "main")
    ) {
        parts.pop();
    }
    parts
}

#[test]
fn no_module_imports_one_of_a_layer_above_its_own() {
    let layers: BTreeMap<PathBuf, &[&str]> = LAYERS
        .iter()
        .map(|(dir, mods)| (root().join(dir), *mods))
        .collect();
    let mut wrong = Vec::new();
    for (name, dir, _) in CRATES {
        let src = root().join(dir).join("src");
        let mut files = Vec::new();
        common::files_under(&src, "rs", &mut files);
        for file in files {
            let me = module_of(&src, &file);
            let text = std::fs::read_to_string(&file).expect("source");
            for path in reached(&code(&text), &me) {
                // The folder whose layers rank the two ends: their deepest
                // common module's.
                let common = me.iter().zip(&path).take_while(|(a, b)| a == b).count();
                if common == me.len() {
                    continue; // Into its own submodules (or itself).
                }
                let folder = src.join(me[..common].join("/"));
                let Some(order) = layers.get(&folder) else {
                    wrong.push(format!("{name}: {} has no layers listed", folder.display()));
                    continue;
                };
                let rank = |m: &str| order.iter().position(|x| *x == m);
                let from = &me[common];
                let Some(mine) = rank(from) else {
                    wrong.push(format!("{name}: module {} has no layer", me.join("::")));
                    continue;
                };
                match path.get(common).map(|m| (m, rank(m))) {
                    Some((_, Some(theirs))) if theirs < mine => {}
                    Some((_, Some(_))) => wrong.push(format!(
                        "{name}: {} imports {}, a layer above or beside its own",
                        me.join("::"),
                        path.join("::")
                    )),
                    // An item of the parent module itself (`crate::X`,
                    // `super::X` of a mod.rs's item): the top of the layers.
                    _ => wrong.push(format!(
                        "{name}: {} reaches {} through the root of {}",
                        me.join("::"),
                        path.join("::"),
                        if common == 0 {
                            "the crate".to_string()
                        } else {
                            me[..common].join("::")
                        }
                    )),
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports that run back up a layer:\n{}",
        wrong.join("\n")
    );
}
