//! Workers on other hosts, over Zenoh: `dpik worker --zenoh-listen` processes
//! on this machine (loopback endpoints), placed by a placement file, so that
//! every edge to them and the handle's commands and reports to them take
//! Zenoh; with threads and worker processes of the handle's host in the same
//! file, edges between those take iceoryx2. Bit for bit the sequential
//! executor's ticks; a worker killed or stopped is named within the deadline.

mod common;
use common::*;
use dpik::prelude::*;
use dpik::runtime::runtime::{HostPlan, Site};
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
        worker_program: Some(worker_program()),
        ..Options::default()
    }
}

/// Talos placed on every kind of worker: the root's part a thread, the
/// left arm from its first joint a worker process, from its fourth joint
/// the first Zenoh worker, the right leg the second, the right arm a
/// thread. Edges: thread–process over iceoryx2, process–Zenoh,
/// thread–Zenoh.
fn talos_everywhere(workers: &Workers) -> tempfile_path::TempPath {
    tempfile_path::TempPath::with(&format!(
        "[[worker]]\nthread = true\n\n\
         [[worker]]\nfrom = \"arm_left_1_joint\"\nprocess = true\n\n\
         [[worker]]\nfrom = \"arm_left_4_joint\"\nzenoh = \"{}\"\n\n\
         [[worker]]\nfrom = \"leg_right_1_joint\"\nzenoh = \"{}\"\n\n\
         [[worker]]\nfrom = \"arm_right_1_joint\"\nthread = true\n",
        workers.0[0].1, workers.0[1].1
    ))
}

const TALOS_TIPS: [&str; 4] = [
    "gripper_left_base_link",
    "gripper_right_base_link",
    "left_sole_link",
    "right_sole_link",
];

#[test]
fn threads_processes_and_zenoh_workers_in_one_file_match_bit_for_bit() {
    let _serial = serial();
    let workers = Workers::start(2);
    let talos = robot("talos_data/robots/talos_reduced.urdf");
    let plan = talos_everywhere(&workers);
    let (tasks, refs) = pose_tasks(&talos, &TALOS_TIPS, 7);
    let o = options(&plan, Duration::from_secs(5));
    let rt = Runtime::new(&talos, &tasks, &Damping::Uniform(1e-3), o.clone()).unwrap();
    let stats = rt.stats();
    // Parts: root thread, right arm thread, left arm process, its wrist on
    // Zenoh, right leg on Zenoh: four edges between workers, two of them
    // with an end on another host (root–leg, arm–wrist).
    assert_eq!(stats.workers, 5);
    assert_eq!(stats.transport, TransportKind::Iceoryx2);
    assert_eq!((stats.edges_transported, stats.edges_over_zenoh), (4, 2));
    drop(rt);
    lockstep(&talos, &tasks, &refs, 1000, o);
}

#[test]
fn a_worker_lost_in_a_file_of_threads_processes_and_zenoh_is_named() {
    let _serial = serial();
    let talos = robot("talos_data/robots/talos_reduced.urdf");
    let (tasks, refs) = pose_tasks(&talos, &TALOS_TIPS, 8);
    let deadline = Duration::from_millis(500);
    // The Zenoh worker of the left wrist, then the worker process of the
    // left arm above it.
    for lose in ["zenoh", "process"] {
        let workers = Workers::start(2);
        let plan = talos_everywhere(&workers);
        let mut rt = Runtime::new(
            &talos,
            &tasks,
            &Damping::Uniform(1e-3),
            options(&plan, deadline),
        )
        .unwrap();
        let (pid, at) = match lose {
            "zenoh" => (workers.pid(0), format!("zenoh {}", workers.0[0].1)),
            _ => {
                let pid = rt.worker_pids()[0] as i32;
                (pid, format!("process {pid}"))
            }
        };
        let state = if lose == "zenoh" {
            "is gone from Zenoh"
        } else {
            "was killed"
        };
        let (_, sites) = HostPlan::read(&plan.0)
            .unwrap()
            .parts(&talos.network(), "")
            .unwrap();
        let worker = match lose {
            "zenoh" => sites
                .iter()
                .position(|s| *s == Site::Zenoh(workers.0[0].1.clone())),
            _ => sites.iter().position(|s| *s == Site::Process),
        }
        .unwrap();
        let slack = Duration::from_millis(800);
        lose_worker(
            &mut rt,
            &refs,
            worker,
            pid,
            libc::SIGKILL,
            (&at, state),
            deadline,
            slack,
        );
        rt.close().unwrap();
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
        lose_worker(
            &mut rt,
            &refs,
            1,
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
        ("[[worker]]\nthread = true\nprocess = true\n", "worker 0: give exactly one of `thread = true`"),
        ("[[worker]]\nthread = true\n[[worker]]\nfrom = \"left_elbow\"\n", "worker 1: give exactly one of"),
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

#[test]
fn the_summary_counts_the_edges_each_transport_carried() {
    let _serial = serial();
    let workers = Workers::start(1);
    // The built-in robot: the root's part a thread, the left arm a worker
    // process, the right arm on the Zenoh worker.
    let plan = tempfile_path::TempPath::with(&format!(
        "[[worker]]\nthread = true\n\n\
         [[worker]]\nfrom = \"left_shoulder_pitch\"\nprocess = true\n\n\
         [[worker]]\nfrom = \"right_shoulder_pitch\"\nzenoh = \"{}\"\n",
        workers.0[0].1
    ));
    let o = Command::new(env!("CARGO_BIN_EXE_dpik"))
        .args(["demo", "--ticks", "50", "--placement"])
        .arg(&plan.0)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    // 50 ticks do not reach the demo's targets (exit 3).
    assert_eq!(
        o.status.code(),
        Some(3),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let want = format!(
        "placement {}: 3 worker(s); 14 edge(s) in memory, 1 over iceoryx2, 1 over zenoh",
        plan.0.display()
    );
    assert!(out.contains(&want), "{out}");
}

/// A relative task whose coupled paths cross every kind of edge: Talos'
/// left gripper relative to the right one (its a-path the left arm — a
/// worker process, then a Zenoh worker from its fourth joint —, its b-path
/// the right arm on a thread) while both feet hold (one leg on the other
/// Zenoh worker): the coupled messages over iceoryx2, Zenoh and in memory,
/// bit for bit the sequential executor's ticks.
#[test]
fn a_relative_task_across_threads_processes_and_zenoh_matches_bit_for_bit() {
    let _serial = serial();
    let workers = Workers::start(2);
    let talos = robot("talos_data/robots/talos_reduced.urdf");
    let plan = talos_everywhere(&workers);
    let (mut tasks, refs) = pose_tasks(&talos, &["left_sole_link", "right_sole_link"], 3);
    tasks.push(TaskSpec::relative(
        "gripper_left_base_link",
        "gripper_right_base_link",
        Task::of(TaskKind::Pose),
    ));
    // The grippers close in at 5 cm/s along world x.
    let theta = [0.0, 0.0, 0.0, 0.05, 0.0, 0.0];
    tasks[2].task.set_velocity(&theta).unwrap();
    lockstep(
        &talos,
        &tasks,
        &refs,
        300,
        options(&plan, Duration::from_secs(5)),
    );
}
