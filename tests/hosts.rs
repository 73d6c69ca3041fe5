//! Workers on other hosts, over Zenoh: `dpik worker --zenoh-listen` processes
//! on this machine (loopback endpoints), placed by a placement file, so that
//! every edge between workers and the handle's commands and reports take
//! Zenoh. Bit for bit the sequential executor's ticks; a worker killed or
//! stopped is named within the deadline.

mod common;
use common::*;
use dpik::prelude::*;
use dpik::Error;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// `dpik worker --zenoh-listen` processes, killed when dropped.
struct Workers(Vec<(Child, String)>);

impl Workers {
    fn start(n: usize) -> Workers {
        Workers(
            (0..n)
                .map(|_| {
                    // A port nobody listens on now.
                    let port = std::net::TcpListener::bind("127.0.0.1:0")
                        .unwrap()
                        .local_addr()
                        .unwrap()
                        .port();
                    let endpoint = format!("tcp/127.0.0.1:{port}");
                    let child = Command::new(env!("CARGO_BIN_EXE_dpik"))
                        .args(["worker", "--zenoh-listen", &endpoint])
                        .stdin(Stdio::null())
                        .spawn()
                        .unwrap();
                    (child, endpoint)
                })
                .collect(),
        )
    }

    /// A placement file: the root's part on the first worker, the part
    /// from each of `from` on the next ones.
    fn plan(&self, from: &[&str]) -> tempfile_path::TempPath {
        let mut text = format!("[[worker]]\nzenoh = \"{}\"\n", self.0[0].1);
        for (name, (_, endpoint)) in from.iter().zip(&self.0[1..]) {
            text += &format!("\n[[worker]]\nfrom = \"{name}\"\nzenoh = \"{endpoint}\"\n");
        }
        tempfile_path::TempPath::with(&text)
    }

    fn pid(&self, k: usize) -> i32 {
        self.0[k].0.id() as i32
    }
}

impl Drop for Workers {
    fn drop(&mut self) {
        for (c, _) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A file in the temp folder, removed when dropped.
mod tempfile_path {
    pub struct TempPath(pub std::path::PathBuf);
    impl TempPath {
        pub fn with(text: &str) -> TempPath {
            static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
            let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let p =
                std::env::temp_dir().join(format!("dpik-hosts-{}-{n}.toml", std::process::id()));
            std::fs::write(&p, text).unwrap();
            TempPath(p)
        }
    }
    impl Drop for TempPath {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }
}

fn options(plan: &tempfile_path::TempPath, deadline: Duration) -> Options {
    Options {
        placement: Placement::Hosts(plan.0.clone()),
        deadline,
        ..Options::default()
    }
}

#[test]
fn panda_talos_and_a_random_tree_over_zenoh_match_bit_for_bit() {
    let _serial = serial();
    let workers = Workers::start(3);
    let talos = [
        "gripper_left_base_link",
        "gripper_right_base_link",
        "left_sole_link",
        "right_sole_link",
    ];
    let (tree, tree_links) = tree_of(60);
    let net = tree.network();
    let (a, b) = (net.nodes[20].name.clone(), net.nodes[45].name.clone());
    let picks: Vec<&str> = tree_links
        .iter()
        .skip(3)
        .step_by(tree_links.len() / 6)
        .take(6)
        .map(String::as_str)
        .collect();
    let cases: Vec<(Structure, Vec<&str>, Vec<&str>)> = vec![
        (
            robot("panda_description/urdf/panda.urdf"),
            vec!["panda_hand_tcp"],
            vec!["panda_joint4"],
        ),
        (
            robot("talos_data/robots/talos_reduced.urdf"),
            talos.to_vec(),
            vec!["arm_left_1_joint", "leg_right_1_joint"],
        ),
        (tree, picks, vec![a.as_str(), b.as_str()]),
    ];
    for (s, links, from) in cases {
        let plan = workers.plan(&from);
        let (tasks, refs) = pose_tasks(&s, &links, 5);
        lockstep(
            &s,
            &tasks,
            &refs,
            1000,
            options(&plan, Duration::from_secs(5)),
        );
    }
}

#[test]
fn a_killed_or_stopped_worker_on_zenoh_is_named_within_the_deadline() {
    let _serial = serial();
    let s = Structure::default_robot();
    let (tasks, refs) = pose_tasks(&s, &["left_hand", "right_hand"], 3);
    for (signal, state) in [
        (libc::SIGKILL, "is gone from Zenoh"),
        (libc::SIGSTOP, "fell silent"),
    ] {
        let workers = Workers::start(2);
        let plan = workers.plan(&["left_shoulder_pitch"]);
        let deadline = Duration::from_millis(500);
        let mut rt = Runtime::new(
            &s,
            &tasks,
            &Damping::Uniform(1e-3),
            options(&plan, deadline),
        )
        .unwrap();
        assert_eq!(rt.stats().transport, TransportKind::Zenoh);
        let at = workers.0[1].1.clone();
        let slack = Duration::from_millis(800);
        lose_worker_1(
            &mut rt,
            &refs,
            workers.pid(1),
            signal,
            (&at, state),
            deadline,
            slack,
        );
        rt.close().unwrap();
        if signal == libc::SIGSTOP {
            // SAFETY: as above.
            unsafe { libc::kill(workers.pid(1), libc::SIGCONT) };
        }
    }
}

#[test]
fn a_placement_file_that_is_wrong_says_what_and_where() {
    let s = Structure::default_robot();
    for (text, says) in [
        ("[[worker]]\nfrom = \"left_elbow\"\nzenoh = \"tcp/127.0.0.1:1\"\n", "exactly one [[worker]] without `from`"),
        (
            "[[worker]]\nzenoh = \"tcp/127.0.0.1:1\"\n[[worker]]\nfrom = \"elbow\"\nzenoh = \"tcp/127.0.0.1:2\"\n",
            "`from = \"elbow\"` names no PCU below the root; the PCUs are: trunk_yaw",
        ),
        ("[[worker]]\nzenoh = 3\n", "invalid type"),
        ("[[worker]]\nzenoh = \"tcp/127.0.0.1:1\"\nhost = \"x\"\n", "unknown field `host`"),
    ] {
        let plan = tempfile_path::TempPath::with(text);
        let e = Runtime::new(&s, &[], &Damping::default(), options(&plan, Duration::from_secs(1)))
            .err()
            .unwrap();
        assert!(matches!(e, Error::Placement { .. }) && e.to_string().contains(says), "{e}");
        assert!(e.to_string().contains(&plan.0.display().to_string()), "{e}");
    }
}

#[test]
fn a_worker_leaves_the_runtime_of_a_killed_handle_and_serves_the_next() {
    let _serial = serial();
    let workers = Workers::start(1);
    let plan = workers.plan(&[]);
    // A handle in another process: the demo, killed mid-run.
    let mut handle = Command::new(env!("CARGO_BIN_EXE_dpik"))
        .args(["demo", "--quiet", "--ticks", "100000", "--placement"])
        .arg(&plan.0)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    if let Some(status) = handle.try_wait().unwrap() {
        let mut err = String::new();
        std::io::Read::read_to_string(&mut handle.stderr.take().unwrap(), &mut err).unwrap();
        panic!("the demo ended ({status}) before it was killed: {err}");
    }
    handle.kill().unwrap();
    handle.wait().unwrap();
    // The worker is free again: a new runtime gets it and ticks.
    let s = Structure::default_robot();
    let mut rt = Runtime::new(
        &s,
        &[],
        &Damping::default(),
        options(&plan, Duration::from_secs(5)),
    )
    .unwrap();
    rt.run(10, 1e-3).unwrap();
    rt.close().unwrap();
}
