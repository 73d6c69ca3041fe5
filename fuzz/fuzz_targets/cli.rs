//! The `dpik` command line from arbitrary bytes: parsed, or one line saying
//! what is wrong, never a panic. The first byte picks where the rest goes:
//! the value of `--task`, `--track`, `--period`, `--placement`, `--damping`
//! or `--plug` (each behind a command line that is otherwise valid, so that
//! their parsers see every input), or, split at NUL bytes, the whole
//! argument list (bytes that are not UTF-8 included).
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::ffi::OsString;
use std::os::unix::ffi::OsStringExt;

#[path = "../../crates/dpik-cli/src/args.rs"]
#[allow(dead_code)]
mod args;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let value = OsString::from_vec(rest.to_vec());
    let line: Vec<OsString> = match pick % 7 {
        0 => words(&["dpik", "run", "robot.urdf", "--task"], value),
        1 => words(&["dpik", "run", "robot.urdf", "--track"], value),
        2 => words(&["dpik", "run", "robot.urdf", "--task", "l:pose", "--period"], value),
        3 => words(&["dpik", "run", "robot.urdf", "--task", "l:pose", "--placement"], value),
        4 => words(&["dpik", "demo", "--damping"], value),
        5 => words(&["dpik", "modules", "run", "m.module.urdf", "--plug"], value),
        _ => std::iter::once(OsString::from("dpik"))
            .chain(rest.split(|b| *b == 0).map(|a| OsString::from_vec(a.to_vec())))
            .collect(),
    };
    match args::parse(line) {
        Ok(_) => {}
        Err(message) => assert!(!message.is_empty() && !message.contains('\n'), "{message:?}"),
    }
});

fn words(head: &[&str], last: OsString) -> Vec<OsString> {
    head.iter().map(OsString::from).chain([last]).collect()
}
