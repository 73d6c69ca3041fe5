//! The `dpik` program end to end, run as a subprocess: demo, run with an
//! MCAP log, inspect, Ctrl-C, and one-line errors with nonzero exit codes.

mod common;

use common::mcap_log::Log;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// One program at a time: the runtime's threads share two cores here.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn dpik(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dpik"))
        .args(args)
        .output()
        .expect("dpik runs")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// A file in a scratch folder of its own, removed with the folder when
/// dropped.
struct Scratch(PathBuf, PathBuf);

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.1);
    }
}

fn scratch(name: &str) -> Scratch {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("dpik-cli-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    Scratch(dir.join(name), dir)
}

fn panda() -> String {
    common::robots_dir()
        .join("panda_description/urdf/panda.urdf")
        .display()
        .to_string()
}

#[test]
fn demo_reaches_then_tracks_and_logs_every_tick() {
    let _serial = serial();
    let log = scratch("demo.mcap");
    let o = dpik(&[
        "demo",
        "--transport",
        "inproc",
        "--mcap",
        log.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert!(out.contains("reached after"), "{out}");
    assert!(out.contains("tracked 4000 ticks"), "{out}");
    let l = Log::read(&log);
    let n = l.check_ticks();
    assert!(n > 4000, "reach and track ticks: {n}");
    // The 3D panel's frames: every link but the root, each tick.
    let frames = l.topics["/tf"][0].1["transforms"].as_array().unwrap().len();
    assert_eq!(frames, dpik::Structure::default_robot().links().len() - 1);
    let tasks = &l.topics["/tasks"][0].1["tasks"];
    assert_eq!(tasks[0]["link"], "left_hand");
    assert!(tasks[0]["position_error"].is_number());
    let targets = &l.topics["/targets"][0].1["poses"];
    assert_eq!(targets.as_array().unwrap().len(), 2, "both hands' targets");
    assert!(targets[0]["position"]["x"].is_number());
}

/// The demo's carry scene: the right hand rigid to the left (a closed
/// chain) while the left carries the box; the grip holds within a tenth of
/// a millimetre, and the log draws the box on the left hand's frame.
#[test]
fn the_carry_scene_holds_the_grip_and_draws_the_box() {
    let _serial = serial();
    let log = scratch("carry.mcap");
    let o = dpik(&["demo", "--scene", "carry", "--mcap", log.to_str().unwrap()]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert!(out.contains("tracked 4000 ticks"), "{out}");
    let grip = (out.lines())
        .find(|l| l.contains("right_hand <-> left_hand") && l.contains("holding:"))
        .unwrap_or_else(|| panic!("{out}"));
    let mm: f64 = grip
        .split("max position error ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|x| x.parse().ok())
        .unwrap();
    assert!(mm < 0.1, "{grip}");
    assert!(out.contains("coupled"), "{out}");
    let l = Log::read(&log);
    assert!(l.check_ticks() > 4000);
    let held = (l.topics["/scene"].iter())
        .flat_map(|(_, m)| m["entities"].as_array().cloned().unwrap_or_default())
        .filter(|e| e["id"] == "held/1")
        .collect::<Vec<_>>();
    assert!(held.len() > 4000, "{} box updates", held.len());
    assert_eq!(held[0]["frame_id"], "left_hand");
    let size = held[0]["cubes"][0]["size"]["x"].as_f64().unwrap();
    let last = held.last().unwrap()["cubes"][0]["size"]["x"]
        .as_f64()
        .unwrap();
    assert!(size > 0.05 && (size - last).abs() < 1e-3, "{size} {last}");
}

/// `dpik demo --scene priorities`: the left hand (level 1) holds its pose
/// while the right hand (level 2) reaches for a point beyond its reach;
/// the log's `/tick` carries both levels' costs, level 1's nil to 1e-9 of
/// level 2's every tick, and the left hand stays put.
#[test]
fn the_priorities_scene_holds_level_one_while_level_two_does_its_best() {
    let _serial = serial();
    let log = scratch("priorities.mcap");
    let o = dpik(&[
        "demo",
        "--scene",
        "priorities",
        "--mcap",
        log.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert!(out.contains("at 2 priority levels"), "{out}");
    let l = Log::read(&log);
    let n = l.check_ticks();
    assert!(n > 100, "{n} ticks");
    let costs: Vec<(f64, f64)> = (l.topics["/tick"].iter())
        .map(|(_, m)| {
            let c = m["level_costs"].as_array().unwrap();
            (c[0].as_f64().unwrap_or(0.0), c[1].as_f64().unwrap())
        })
        .collect();
    for (k, &(one, two)) in costs.iter().enumerate() {
        assert!(
            one <= 1e-9 * two.max(1e-12),
            "tick {}: level 1 {one:e}, level 2 {two:e}",
            k + 1
        );
    }
    // Level 2 does its best: the right hand closes in on the point, which
    // stays out of reach.
    let right = |i: usize| {
        l.topics["/tasks"][i].1["tasks"][1]["position_error"]
            .as_f64()
            .unwrap()
    };
    let (first, last) = (right(0), right(l.topics["/tasks"].len() - 1));
    assert!(
        last < 0.9 * first && last > 0.05,
        "right hand {first} → {last} m"
    );
    let levels: Vec<u64> = l.topics["/tasks"][0].1["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["level"].as_u64().unwrap())
        .collect();
    assert_eq!(levels, [1, 2]);
    let left = (out.lines())
        .find(|x| x.trim_start().starts_with("left_hand"))
        .unwrap_or_else(|| panic!("{out}"));
    let err_m: f64 = left
        .split("position error ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{left}"));
    assert!(err_m < 1e-6, "{left}");
}

/// `--relative A B KIND[:VALUES]` on Talos (link names as their own
/// arguments): the right gripper reaches a position 0.3 m from the left in
/// the left's frame while both feet hold, on the runtime.
#[test]
fn run_reaches_a_relative_target_on_talos() {
    let _serial = serial();
    let talos = common::robots_dir().join("talos_data/robots/talos_reduced.urdf");
    let o = dpik(&[
        "run",
        talos.to_str().unwrap(),
        "--relative",
        "gripper_right_base_link",
        "gripper_left_base_link",
        "position:0,-0.3,0",
        "--task",
        "left_sole_link:pose",
        "--task",
        "right_sole_link:pose",
        "--placement",
        "threads:2",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    let line = (out.lines())
        .find(|l| l.contains("gripper_right_base_link <-> gripper_left_base_link"))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(line.contains("reached at tick"), "{line}");
}

#[test]
fn the_default_command_runs_the_demo_over_iceoryx2() {
    let _serial = serial();
    let o = dpik(&["--quiet"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    // Quiet also when the output is not a terminal (here, a pipe).
    assert!(out.is_empty() && err.is_empty(), "{out}\n{err}");
    // Nothing left in the temp folder: the run's iceoryx2 folder is gone,
    // and the folder of every runtime's with it unless another has one.
    let base = std::env::temp_dir().join("dpik-iceoryx2");
    if let Ok(d) = std::fs::read_dir(&base) {
        assert!(d.count() > 0, "{} left empty", base.display());
    }
}

#[test]
fn the_summary_names_the_placement_and_the_transport_of_its_edges() {
    let _serial = serial();
    // The built-in robot: 17 PCUs, 16 edges.
    for (placement, want) in [
        (
            "pcu",
            "placement pcu: 17 worker thread(s); 0 edge(s) in memory, 16 over iceoryx2",
        ),
        (
            "threads:1",
            "placement threads:1: 1 worker thread(s); 16 edge(s) in memory, 0 over iceoryx2",
        ),
        ("threads:auto", "placement threads:auto: "),
    ] {
        // 50 ticks do not reach the demo's targets (exit 3); the summary
        // comes all the same.
        let o = dpik(&["demo", "--placement", placement, "--ticks", "50"]);
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(3), "{out}\n{err}");
        assert!(out.contains(want), "{placement}: {out}");
        assert!(out.contains("ticks over their period"), "{out}");
    }
}

/// `dpik run` of Panda's hand to a point, then around a circle for `ticks`
/// ticks, on the sequential executor, with the arguments `extra`.
fn panda_circle(ticks: u32, extra: &[&str]) -> Output {
    let ticks = ticks.to_string();
    let mut args = vec![
        "run",
        "--task",
        "panda_hand_tcp:position:0.4,0.2,0.5",
        "--track",
        "panda_hand_tcp:circle:0.1,0.5,0,1,0",
        "--ticks",
        &ticks,
        "--transport",
        "sequential",
    ];
    let robot = panda();
    args.insert(1, &robot);
    args.extend_from_slice(extra);
    dpik(&args)
}

#[test]
fn run_reaches_a_panda_target_tracks_a_circle_and_logs_it() {
    let _serial = serial();
    let log = scratch("panda.mcap");
    let o = panda_circle(3000, &["--mcap", log.to_str().unwrap()]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert!(out.contains("reached after"), "{out}");
    let track = out.lines().find(|l| l.contains("tracking:")).unwrap();
    let mm: f64 = track
        .split("max position error ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|x| x.parse().ok())
        .unwrap();
    assert!(mm < 1.0, "{track}");
    let l = Log::read(&log);
    assert!(l.check_ticks() > 3000);
    let joints = &l.topics["/joint_states"][0].1["joints"];
    assert_eq!(joints[0]["name"], "panda_joint1");
    assert!(joints[0]["position"].is_number() && joints[0]["velocity"].is_number());
}

#[test]
fn an_unreachable_target_ends_with_exit_code_3() {
    let _serial = serial();
    let o = dpik(&[
        "run",
        &panda(),
        "--task",
        "panda_hand_tcp:position:0,0,2",
        "--transport",
        "sequential",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(3), "{:?}", text(&o));
    let o = dpik(&[
        "run",
        &panda(),
        "--task",
        "panda_hand_tcp:position:0,0,2",
        "--transport",
        "sequential",
        "--max-sweeps",
        "1",
    ]);
    let out = text(&o).0;
    assert!(
        out.contains("UNREACHABLE (at its least-squares best pose; joints at up to "),
        "{out}"
    );
    // Pressed against its limits, the arm's ticks need more than one sweep:
    // with one, they move at their last feasible point, and say so.
    assert!(out.contains("sweeps per tick 1.00 mean, 1 max, "), "{out}");
    assert!(out.contains("tick(s) out of sweeps"), "{out}");
}

#[test]
fn inspect_shows_the_priority_levels() {
    let o = dpik(&[
        "inspect",
        &panda(),
        "--task",
        "panda_hand_tcp:position@1",
        "--task",
        "panda_link4:position@2",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert!(out.contains("at 2 priority levels"), "{out}");
    assert!(out.contains("priority level 1: panda_hand_tcp"), "{out}");
    assert!(
        out.contains("position task on panda_link4 at level 2"),
        "{out}"
    );
    assert!(out.contains("messages of 504 (up)"), "{out}");
}

#[test]
fn inspect_prints_the_pcu_network_and_where_tasks_sit() {
    let _serial = serial();
    let o = dpik(&["inspect", &panda(), "--task", "panda_hand_tcp:pose"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        out.contains("messages of 264 (up) and 176 (down) bytes"),
        "{out}"
    );
    assert!(out.contains("panda_joint7 (joint)"), "{out}");
    assert!(out.contains("← pose task on panda_hand_tcp"), "{out}");
}

#[test]
fn inspect_shows_collision_geometry_pairs_and_obstacles_or_names_a_bad_scene() {
    let _serial = serial();
    let srdf = common::robots_dir().join("panda_description/srdf/panda.srdf");
    let scene = scratch("scene.toml");
    std::fs::write(
        &*scene,
        "[[obstacle]]\nname = \"table\"\nbox = [1.0, 1.0, 0.02]\nposition = [0.5, 0.0, 0.3]\n",
    )
    .unwrap();
    let o = dpik(&[
        "inspect",
        &panda(),
        "--srdf",
        &srdf.display().to_string(),
        "--scene",
        &scene.display().to_string(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        out.contains("collision geometry: 17 solids on 11 links; 20 self-collision pairs (22 left out by the SRDF); 1 obstacles"),
        "{out}"
    );
    // The table's top (z = 0.31) cuts through panda_link2 at neutral.
    assert!(out.contains("panda_link2 – table: "), "{out}");
    assert!(out.contains("in penetration"), "{out}");
    std::fs::write(
        &*scene,
        "[[obstacle]]\nname = \"table\"\nbox = [1.0, 1.0]\n",
    )
    .unwrap();
    let o = dpik(&["inspect", &panda(), "--scene", &scene.display().to_string()]);
    let (out, err) = text(&o);
    assert!(!o.status.success());
    assert!(out.is_empty(), "nothing printed before the error: {out}");
    assert!(err.contains("scene.toml") && err.contains("box"), "{err}");
}

#[test]
fn help_shows_examples() {
    let _serial = serial();
    let o = dpik(&["--help"]);
    assert!(o.status.success());
    let out = text(&o).0;
    assert!(out.contains("EXAMPLES") && out.contains("--mcap") && out.contains("EXIT CODES"));
    // Every command has its own help, generated from its options.
    for (command, option) in [
        ("demo", "--live"),
        ("run", "--track"),
        ("inspect", "--task"),
        ("completions", "bash"),
    ] {
        let o = dpik(&[command, "--help"]);
        let out = text(&o).0;
        assert!(
            o.status.success() && out.contains(option),
            "{command}: {out}"
        );
    }
    let o = dpik(&["--version"]);
    assert!(text(&o).0.starts_with("dpik "), "{:?}", text(&o));
}

#[test]
fn completions_are_printed_for_each_shell() {
    for shell in ["bash", "zsh", "fish"] {
        let o = dpik(&["completions", shell]);
        let out = text(&o).0;
        assert!(o.status.success(), "{shell}");
        // Options by their long names (fish writes `-l transport`).
        for word in ["inspect", "transport", "mcap", "live", "sequential"] {
            assert!(out.contains(word), "{shell} completes {word}");
        }
    }
}

/// One line on stderr, starting `dpik: error:`, and exit code `code`.
fn fails(args: &[&str], code: i32, want: &str) {
    let o = dpik(args);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(code), "{args:?}: {out}{err}");
    assert_eq!(err.lines().count(), 1, "{args:?}: one line: {err}");
    assert!(
        err.starts_with("dpik: error: ") && err.contains(want),
        "{args:?}: {err}"
    );
}

#[test]
fn bad_arguments_and_bad_files_are_one_line_errors() {
    let _serial = serial();
    let p = panda();
    fails(&["frobnicate"], 2, "unknown command 'frobnicate'");
    fails(&["run", &p], 2, "at least one --task");
    fails(&["run", "--task", "a:pose"], 2, "ROBOT.urdf");
    fails(&["demo", "--live", "localhost"], 2, "HOST:PORT");
    fails(&["demo", "--transport", "udp"], 2, "--transport");
    fails(&["completions", "tcsh"], 2, "tcsh");
    fails(
        &["run", &p, "--task", "panda_hand_tcp:pose:1,2,3"],
        2,
        "expected 7 numbers",
    );
    fails(
        &[
            "run",
            &p,
            "--task",
            "panda_hand_tcp:pose",
            "--period",
            "-1ms",
        ],
        2,
        "--period",
    );
    fails(
        &["run", &p, "--task", "nope:position:0,0,1"],
        2,
        "unknown link 'nope'",
    );
    fails(
        &[
            "run",
            &p,
            "--relative",
            "panda_hand_tcp",
            "panda_link0",
            "speed",
        ],
        2,
        "--relative panda_hand_tcp panda_link0 speed: unknown task kind 'speed'",
    );
    fails(
        &["run", &p, "--relative", "panda_hand_tcp", "panda_link0"],
        2,
        "3 values required for '--relative",
    );
    fails(
        &["run", &p, "--relative", "panda_hand_tcp", "nope", "rigid"],
        2,
        "unknown link 'nope'",
    );
    fails(
        &[
            "run",
            &p,
            "--relative",
            "panda_hand",
            "panda_hand_tcp",
            "rigid",
        ],
        2,
        "same body",
    );
    fails(
        &["run", "/no/such.urdf", "--task", "a:pose"],
        2,
        "cannot read URDF file '/no/such.urdf'",
    );
    let bad = scratch("bad.urdf");
    std::fs::write(&bad, "<robot name='r'><link name='a'></robot>").unwrap();
    fails(&["inspect", bad.to_str().unwrap()], 2, "malformed XML");
    let log = scratch("no-such-dir/x.mcap");
    fails(
        &[
            "run",
            &p,
            "--task",
            "panda_hand_tcp:position:0.4,0.2,0.5",
            "--mcap",
            log.to_str().unwrap(),
        ],
        1,
        "MCAP log",
    );
}

/// Waits until `path` holds at least `bytes`.
fn wait_for(path: &Path, bytes: u64) {
    let start = Instant::now();
    while std::fs::metadata(path).map_or(0, |m| m.len()) < bytes {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the log did not grow"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn ctrl_c_stops_the_robot_and_leaves_a_complete_log() {
    let _serial = serial();
    for transport in ["iceoryx2", "sequential"] {
        let log = scratch(&format!("interrupted-{transport}.mcap"));
        let _ = std::fs::remove_file(&log);
        let child = Command::new(env!("CARGO_BIN_EXE_dpik"))
            .args([
                "run",
                &panda(),
                "--task",
                "panda_hand_tcp:pose",
                "--track",
                "panda_hand_tcp:circle:0.05,0.5,0,1,0",
                "--ticks",
                "10000000",
                "--transport",
                transport,
                "--mcap",
                log.to_str().unwrap(),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Some ticks are on disk (the log flushes every 100 ticks).
        wait_for(&log, 1_000_000);
        unsafe {
            libc::kill(child.id() as i32, libc::SIGINT);
        }
        let o = child.wait_with_output().unwrap();
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(130), "{transport}: {out}{err}");
        assert!(
            out.contains("interrupted: every joint commanded zero velocity"),
            "{out}"
        );
        let l = Log::read(&log);
        assert!(l.check_ticks() > 50);
        assert_eq!(l.events("interrupted").len(), 1);
    }
}

/// How many iceoryx2 files (its folder under the temp dir, /dev/shm) the
/// process `pid` has.
fn iceoryx2_files_of(pid: u32) -> usize {
    let count = |dir: PathBuf, prefix: String| {
        std::fs::read_dir(dir)
            .map(|d| {
                d.flatten()
                    .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                    .count()
            })
            .unwrap_or(0)
    };
    count(
        std::env::temp_dir().join("dpik-iceoryx2"),
        format!("{pid}-"),
    ) + count("/dev/shm".into(), format!("dpik_{pid}_"))
}

/// Waits until process `pid` catches SIGTERM (bit 15 of `SigCgt` in
/// /proc/PID/status): the program's first line has run. Before it no program
/// can take a signal (the loader is still mapping the binary, which on a
/// loaded machine takes longer than the delays below).
fn wait_until_it_catches_sigterm(pid: u32) {
    let start = Instant::now();
    loop {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        let caught = status
            .lines()
            .find_map(|l| l.strip_prefix("SigCgt:"))
            .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
            .is_some_and(|mask| mask & (1 << (libc::SIGTERM - 1)) != 0);
        if caught {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "pid {pid} never caught SIGTERM"
        );
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// SIGTERM (or Ctrl-C) while the PCUs start, before the first tick, ends
/// the run at its first tick like one mid-run: exit 143, a complete log,
/// no file left; not the signal's default (killed, files left). The delays
/// count from the program's first line.
#[test]
fn a_signal_during_the_start_ends_the_run_cleanly() {
    let _serial = serial();
    for after_ms in [5, 30] {
        let log = scratch(&format!("early-{after_ms}.mcap"));
        let _ = std::fs::remove_file(&log);
        let child = Command::new(env!("CARGO_BIN_EXE_dpik"))
            .args([
                "demo",
                "--ticks",
                "10000000",
                "--mcap",
                log.to_str().unwrap(),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_until_it_catches_sigterm(child.id());
        std::thread::sleep(Duration::from_millis(after_ms));
        unsafe {
            libc::kill(child.id() as i32, libc::SIGTERM);
        }
        let pid = child.id();
        let o = child.wait_with_output().unwrap();
        let (out, err) = text(&o);
        assert_eq!(
            o.status.code(),
            Some(143),
            "after {after_ms} ms: {out}{err}"
        );
        let l = Log::read(&log);
        assert!(l.check_ticks() >= 1);
        assert_eq!(l.events("interrupted").len(), 1);
        assert_eq!(iceoryx2_files_of(pid), 0, "after {after_ms} ms");
    }
}

/// A chain of `n` revolute joints, links `l0` to `l{n}`.
fn chain_urdf(n: usize) -> String {
    let mut s = String::from(r#"<robot name="chain"><link name="l0"/>"#);
    for i in 0..n {
        s += &format!(
            r#"<link name="l{}"/><joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{}"/><origin xyz="0 0 0.01"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>"#,
            i + 1,
            i + 1
        );
    }
    s + "</robot>"
}

/// A placement this process cannot host is refused before any worker
/// starts, naming the limit: file descriptors for threads over iceoryx2
/// (here `ulimit -n 600`), memory mappings for 20,000 threads; no hang,
/// no file left.
#[test]
fn a_placement_beyond_the_process_limits_is_refused_before_it_starts() {
    let _serial = serial();
    let small = scratch("chain40.urdf");
    std::fs::write(&small, chain_urdf(40)).unwrap();
    let huge = scratch("chain20000.urdf");
    std::fs::write(&huge, chain_urdf(20_000)).unwrap();
    for (urdf, tip, transport, limit, want) in [
        (&small, "l40", "iceoryx2", "ulimit -n 600;", "ulimit -n"),
        (&huge, "l20000", "inproc", "", "vm.max_map_count"),
    ] {
        let child = Command::new("sh")
            .arg("-c")
            .arg(format!("{limit} exec \"$0\" \"$@\""))
            .arg(env!("CARGO_BIN_EXE_dpik"))
            .args(["run", urdf.to_str().unwrap(), "--placement", "pcu"])
            .args([
                "--transport",
                transport,
                "--task",
                &format!("{tip}:position"),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = child.id();
        let o = child.wait_with_output().unwrap();
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(2), "{out}{err}");
        assert!(err.contains(want) && err.contains("threads:auto"), "{err}");
        assert_eq!(iceoryx2_files_of(pid), 0);
    }
}

/// `dpik run --scene --srdf`: the box on the hand's circle is drawn in the
/// log, every tick's `/tick` carries the pairs near and the nearest
/// distance — the distance dpik-model's geometry gives at that tick's
/// logged positions — a pair that comes into penetration is an event, and
/// the summary names the nearest pair.
#[test]
fn run_with_a_scene_measures_the_clearance_every_tick_and_draws_the_obstacles() {
    use dpik::model::collision::{Geometry, Scene};
    let _serial = serial();
    let log = scratch("run.mcap");
    let scene = log.with_file_name("box.toml");
    std::fs::write(
        &scene,
        "[[obstacle]]\nname = \"box\"\nbox = [0.1, 0.1, 0.1]\nposition = [0.5, 0.2, 0.5]\n",
    )
    .unwrap();
    let srdf = common::robots_dir().join("panda_description/srdf/panda.srdf");
    let o = panda_circle(
        1000,
        &[
            "--scene",
            scene.to_str().unwrap(),
            "--srdf",
            srdf.to_str().unwrap(),
            "--collision-margin",
            "0.02",
            "--mcap",
            log.to_str().unwrap(),
        ],
    );
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    let line = (out.lines())
        .find(|l| l.starts_with("clearance (measured, not kept"))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(
        line.contains("within 20.0 mm") && line.contains(" and box at -"),
        "{line}"
    );
    let l = Log::read(&log);
    let boxes: Vec<_> = (l.topics["/scene"].iter())
        .flat_map(|(_, m)| m["entities"].as_array().cloned().unwrap_or_default())
        .filter(|e| e["id"] == "obstacle/box")
        .collect();
    assert!(!boxes.is_empty());
    assert_eq!(boxes[0]["frame_id"], "panda_link0");
    assert_eq!(boxes[0]["cubes"][0]["size"]["x"].as_f64(), Some(0.1));
    // Each tick's figures are the geometry's at that tick's positions.
    let robot = dpik::Structure::from_urdf_file(panda()).unwrap();
    let g = Geometry::from_structure(&robot)
        .unwrap()
        .without_srdf_file(&srdf)
        .unwrap()
        .with_scene(Scene::from_toml_file(&scene).unwrap());
    let ticks = &l.topics["/tick"];
    let joints = &l.topics["/joint_states"];
    assert_eq!(ticks.len(), joints.len());
    let (mut near, mut deepest) = (0, 0.0f64);
    for ((_, t), (_, j)) in ticks.iter().zip(joints).step_by(97) {
        let q: Vec<f64> = (j["joints"].as_array().unwrap().iter())
            .map(|x| x["position"].as_f64().unwrap())
            .collect();
        let c = g.clearance(&robot, &q, 0.02).unwrap();
        assert_eq!(t["pairs_near"].as_u64(), Some(c.near as u64), "{t}");
        let logged = t["min_distance"].as_f64();
        let want = c.nearest.map(|p| p.distance);
        assert_eq!(logged.is_some(), want.is_some(), "{t}");
        if let (Some(a), Some(b)) = (logged, want) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
            deepest = deepest.min(b);
        }
        near += c.near;
    }
    assert!(
        near > 0 && deepest < 0.0,
        "{near} pairs near, deepest {deepest}"
    );
    let contacts = l.events("contact");
    assert!(
        contacts
            .iter()
            .any(|e| e["message"].as_str().unwrap().contains("in penetration")),
        "{contacts:?}"
    );
}

/// `dpik run --scene --keep-clear` (ALGORITHM.md §12): a box halfway
/// along the straight path to the hand's target keeps it from the target —
/// the run ends not reached (exit 3) — and no link comes nearer the box
/// than the damper's 50 mm less 0.1 mm at any 25th logged tick (the
/// distances dpik-model's geometry gives at the logged positions); the
/// summary says it is kept, and elsewhere than the sequential executor the
/// option is refused by name.
#[test]
fn run_keeping_clear_keeps_the_hand_off_a_box_in_its_way() {
    use dpik::model::collision::{Geometry, Scene};
    let _serial = serial();
    let robot = dpik::Structure::from_urdf_file(panda()).unwrap();
    let start = (robot.link_pose(&robot.neutral(), "panda_hand_tcp").unwrap())
        .translation
        .vector;
    let goal = start + nalgebra::Vector3::new(0.0, 0.5, 0.0);
    let mid = (start + goal) / 2.0;
    let log = scratch("kept.mcap");
    let scene = log.with_file_name("kept-box.toml");
    std::fs::write(
        &scene,
        format!(
            "[[obstacle]]\nname = \"box\"\nbox = [0.1, 0.06, 0.1]\nposition = [{}, {}, {}]\n",
            mid.x, mid.y, mid.z
        ),
    )
    .unwrap();
    let (scene, mcap) = (scene.to_str().unwrap(), log.to_str().unwrap());
    let task = format!("panda_hand_tcp:position:{},{},{}", goal.x, goal.y, goal.z);
    let o = dpik(&[
        "run",
        &panda(),
        "--task",
        &task,
        "--ticks",
        "2000",
        "--transport",
        "sequential",
        "--scene",
        scene,
        "--keep-clear",
        "--mcap",
        mcap,
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(3), "{out}\n{err}");
    assert!(out.contains("NOT reached"), "{out}");
    assert!(
        out.lines()
            .any(|l| l.starts_with("clearance (obstacles kept off")),
        "{out}"
    );
    let g = (Geometry::from_structure(&robot).unwrap())
        .with_pairs(&[])
        .unwrap()
        .with_scene(Scene::from_toml_file(scene).unwrap());
    let l = Log::read(&log);
    let mut nearest = f64::INFINITY;
    for (_, j) in l.topics["/joint_states"].iter().step_by(25) {
        let q: Vec<f64> = (j["joints"].as_array().unwrap().iter())
            .map(|x| x["position"].as_f64().unwrap())
            .collect();
        let c = g.clearance(&robot, &q, 0.1).unwrap();
        nearest = nearest.min(c.nearest.map_or(f64::INFINITY, |p| p.distance));
    }
    assert!(
        (0.0499..0.06).contains(&nearest),
        "nearest {nearest} m\n{out}"
    );
    let o = dpik(&[
        "run",
        &panda(),
        "--task",
        &task,
        "--scene",
        scene,
        "--keep-clear",
        "--transport",
        "inproc",
    ]);
    let (out, err) = text(&o);
    assert!(!o.status.success(), "{out}");
    assert!(err.contains("--transport sequential"), "{err}");
}
