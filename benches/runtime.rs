//! The actor runtime, side by side in one run: its placements (a thread per
//! PCU, worker threads, worker processes, workers over Zenoh) on the same
//! structures, and the floors they are held to — a bare relay along the same
//! threads (placement `pcu`), a bare iceoryx2 ping-pong between two threads,
//! a bare Zenoh ping-pong between two processes. Then the latency the main
//! job and a 1 kHz Talos loop see (percentiles, missed periods).
//! `scripts/bench` prints the README tables.

use criterion::{BenchmarkId, Criterion};
mod common;

use common::{chain, pose, robot};
use dpik::core::{Command, FromPcu, Report, TickDone};
use dpik::prelude::*;
use dpik::transport::{
    iceoryx2::Iceoryx2, inproc::InProcess, ControlPorts, Inbound, Transport, Wiring, WorkerPorts,
};
use dpik::{Down, Parts, Status, Up};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};
use zenoh::Wait;

fn cases() -> Vec<(String, Structure, Vec<TaskSpec>)> {
    let load = robot;
    let mut out: Vec<(String, Structure, Vec<TaskSpec>)> = [8usize, 32]
        .into_iter()
        .map(|n| {
            let tip = format!("l{n}");
            (format!("chain_{n}"), chain(n), pose(&[tip.as_str()]))
        })
        .collect();
    out.push((
        "dpik_y".into(),
        Structure::default_robot(),
        pose(&["left_hand", "right_hand"]),
    ));
    out.push((
        "talos_4ee".into(),
        load("talos_data/robots/talos_reduced.urdf"),
        pose(&[
            "gripper_left_base_link",
            "gripper_right_base_link",
            "left_sole_link",
            "right_sole_link",
        ]),
    ));
    out.push((
        "allegro_4tips".into(),
        load("allegro_hand_description/urdf/allegro_right_hand.urdf"),
        pose(&[
            "link_3.0_tip",
            "link_7.0_tip",
            "link_11.0_tip",
            "link_15.0_tip",
        ]),
    ));
    out
}

/// A bare relay: every thread forwards what it gets, up to the root and back
/// down to the tips; the tips report to the handle. No PCU math.
struct Relay {
    control: Box<dyn ControlPorts>,
    tips: Vec<usize>,
    threads: Vec<std::thread::JoinHandle<()>>,
    tick: u64,
    reports: Vec<FromPcu>,
    cleanup: Box<dyn Fn()>,
}

fn relay_actor<P: WorkerPorts>(mut p: P, w: Wiring) {
    let mut inbox = Vec::new();
    let mut waiting = 0usize;
    loop {
        inbox.clear();
        p.wait(Duration::from_millis(200), &mut inbox)
            .expect("wait");
        for (_, m) in inbox.drain(..) {
            match m {
                Inbound::Command(c) => match *c {
                    Command::Shutdown => return,
                    Command::Begin { tick, .. } => p
                        .send_up(w.pcu, &Up::fault(tick, Status::OK))
                        .expect("send"),
                    _ => {}
                },
                Inbound::Up { msg, .. } => {
                    waiting += 1;
                    if waiting == w.children.len() {
                        waiting = 0;
                        if w.parent.is_some() {
                            p.send_up(w.pcu, &msg).expect("send");
                        } else {
                            p.send_down(w.pcu, &Down::pose_only(msg.tick, &Pose::identity()))
                                .expect("send");
                        }
                    }
                }
                Inbound::Down(d) if w.children.is_empty() => {
                    p.report(&FromPcu {
                        pcu: w.pcu as u32,
                        report: Report::Tick(TickDone::new(d.tick, Status::OK)),
                    })
                    .expect("report");
                    p.wake_handle().expect("wake");
                }
                Inbound::Down(d) => p.send_down(w.pcu, &d).expect("send"),
                // The relay's structure has no relative task.
                Inbound::Coupled { .. } => {}
            }
        }
    }
}

impl Relay {
    fn new<T: Transport>(t: Arc<T>, wirings: Vec<Wiring>, cpus: Option<usize>) -> Relay {
        let n = wirings.len();
        let barrier = Arc::new(Barrier::new(n + 1));
        let tips = wirings
            .iter()
            .filter(|w| w.children.is_empty())
            .map(|w| w.pcu)
            .collect();
        let threads = wirings
            .into_iter()
            .map(|w| {
                let (t, barrier) = (t.clone(), barrier.clone());
                std::thread::Builder::new()
                    .stack_size(1 << 20)
                    .spawn(move || {
                        if let Some(cpu) = cpus {
                            pin(cpu);
                        }
                        let p = t
                            .worker_ports(w.part, std::slice::from_ref(&w))
                            .expect("ports");
                        barrier.wait();
                        relay_actor(p, w);
                    })
                    .expect("thread")
            })
            .collect();
        let control = Box::new(t.control_ports().expect("control"));
        barrier.wait();
        let cleanup = Box::new(move || t.cleanup().expect("cleanup"));
        Relay {
            control,
            tips,
            threads,
            tick: 0,
            reports: Vec::new(),
            cleanup,
        }
    }

    fn tick(&mut self) {
        self.tick += 1;
        let c = Command::Begin {
            tick: self.tick,
            dt: 0.0,
        };
        for &t in &self.tips {
            self.control.command(t, &c).expect("command");
        }
        let mut got = 0;
        while got < self.tips.len() {
            self.reports.clear();
            self.control
                .wait(Duration::from_secs(1), &mut self.reports)
                .expect("wait");
            let tick = Some(self.tick);
            got += self
                .reports
                .iter()
                .filter(|r| r.report.tick() == tick)
                .count();
        }
    }

    fn close(mut self, n: usize) {
        for i in 0..n {
            let _ = self.control.command(i, &Command::Shutdown);
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        self.control = Box::new(InProcess::new(&[]).control_ports().expect("placeholder"));
        (self.cleanup)();
    }
}

fn pin(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// Rounds of the interleaved comparison, and the time each block of ticks takes.
const ROUNDS: usize = 15;
const BLOCK: Duration = Duration::from_millis(40);

/// `a` against `b + c` under the same conditions: blocks of each in turn
/// (this VM's speed drifts for seconds at a time, longer than one criterion
/// measurement), and the median over the rounds of `a / (b + c)`, each the
/// mean time of one call divided by its `per` (hops, say).
fn interleaved(mut parts: [(&mut dyn FnMut(), f64); 3]) -> f64 {
    let mean = |f: &mut dyn FnMut(), n: usize| {
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        t.elapsed().as_secs_f64() / n as f64
    };
    let n = ((BLOCK.as_secs_f64() / mean(parts[0].0, 20)) as usize).max(10);
    let mut ratios: Vec<f64> = (0..ROUNDS)
        .map(|_| {
            let [a, b, c] = parts
                .each_mut()
                .map(|(f, per)| if *per > 0.0 { mean(*f, n) / *per } else { 0.0 });
            a / (b + c)
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    ratios[ROUNDS / 2]
}

/// Appends `key → value` to `target/bench-runtime-<what>.json` (one object
/// per run of the bench; `scripts/bench` reads it).
fn record(what: &str, key: &str, value: serde_json::Value) {
    // The workspace's target/ (this bench is the program's package's,
    // crates/dpik-cli), where scripts/bench reads it.
    let path = format!(
        "{}/../../target/bench-runtime-{what}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut runs: Vec<serde_json::Map<String, serde_json::Value>> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let started = RUN.with(|r| r.borrow_mut().insert(what.to_string()));
    if started || runs.is_empty() {
        runs.push(Default::default());
    }
    if let Some(run) = runs.last_mut() {
        run.insert(key.to_string(), value);
    }
    let _ = std::fs::write(&path, serde_json::to_string(&runs).expect("json"));
}

thread_local! {
    /// The files this run of the bench has written to.
    static RUN: std::cell::RefCell<std::collections::BTreeSet<String>> = Default::default();
}

fn unpin() {
    // SAFETY: as in pin().
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for cpu in 0..libc::CPU_SETSIZE as usize {
            libc::CPU_SET(cpu, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

fn placed(placement: &str, cpus: Option<Vec<usize>>) -> Options {
    Options {
        placement: placement.parse().expect("placement"),
        cpus,
        worker_program: Some(vec![env!("CARGO_BIN_EXE_dpik").into(), "worker".into()]),
        ..Options::default()
    }
}

/// Every case on every placement, and the two comparisons the placements
/// are held to: `pcu` pinned against the bare relay on its threads, and
/// `processes:2` against `threads:2`.
fn runtime(c: &mut Criterion) {
    let damping = Damping::Uniform(1e-4);
    for (name, s, tasks) in cases() {
        let net = s.network();
        let mut g = c.benchmark_group(format!("runtime_{name}"));
        g.sample_size(20)
            .warm_up_time(Duration::from_millis(300))
            .measurement_time(Duration::from_millis(1500));
        let depth = net.depth();
        let mut seq = Sequential::new(&s, &tasks, &damping).expect("sequential");
        g.bench_function(BenchmarkId::new("sequential", depth), |b| {
            b.iter(|| seq.tick(0.0).expect("tick").gamma)
        });
        // A thread per PCU, all on one CPU, against the bare relay there.
        pin(0);
        let mut rt =
            Runtime::new(&s, &tasks, &damping, placed("pcu", Some(vec![0]))).expect("runtime");
        g.bench_function(BenchmarkId::new("pcu_pinned", depth), |b| {
            b.iter(|| rt.tick(0.0).expect("tick"))
        });
        let wirings = Parts::of(&net, &Placement::Pcu).wirings(&net, 1);
        let mut relay = Relay::new(
            Arc::new(Iceoryx2::new(&wirings).expect("iceoryx2")),
            wirings.clone(),
            Some(0),
        );
        g.bench_function(BenchmarkId::new("relay_pinned", depth), |b| {
            b.iter(|| relay.tick())
        });
        let ratio = interleaved([
            (&mut || rt.tick(0.0).expect("tick"), 1.0),
            (&mut || relay.tick(), 1.0),
            (
                &mut || {
                    std::hint::black_box(seq.tick(0.0).expect("tick").gamma);
                },
                1.0,
            ),
        ]);
        record(
            "interleaved",
            &format!("{name}/pcu_pinned_vs_relay"),
            ratio.into(),
        );
        relay.close(wirings.len());
        rt.close().expect("close");
        unpin();
        for placement in ["threads:auto", "threads:1", "threads:2", "processes:2"] {
            let mut rt =
                Runtime::new(&s, &tasks, &damping, placed(placement, None)).expect("runtime");
            g.bench_function(BenchmarkId::new(placement.replace(':', "_"), depth), |b| {
                b.iter(|| rt.tick(0.0).expect("tick"))
            });
            rt.close().expect("close");
        }
        let mut threads =
            Runtime::new(&s, &tasks, &damping, placed("threads:2", None)).expect("runtime");
        let mut processes =
            Runtime::new(&s, &tasks, &damping, placed("processes:2", None)).expect("runtime");
        let ratio = interleaved([
            (&mut || processes.tick(0.0).expect("tick"), 1.0),
            (&mut || threads.tick(0.0).expect("tick"), 1.0),
            (&mut || (), 0.0),
        ]);
        record(
            "interleaved",
            &format!("{name}/processes_2_vs_threads_2"),
            ratio.into(),
        );
        threads.close().expect("close");
        processes.close().expect("close");
        g.finish();
    }
}

/// Talos' grippers as two absolute pose tasks and as one pose task of the
/// left relative to the right (ALGORITHM.md §9), both feet's pose tasks
/// beside: a thread per PCU on one CPU (every hop a wake-up), and worker
/// threads. The relative tick waits, on its critical path, for the coupling
/// pass down the b-path and the b-path's up pass after it: `2·d_b` hops
/// more (the b-path's PCUs, `d_b`, counted from the coupled messages the
/// runtime reports: each but `b` sends two down).
fn relative(c: &mut Criterion) {
    let s = robot("talos_data/robots/talos_reduced.urdf");
    let damping = Damping::Uniform(1e-4);
    let feet = pose(&["left_sole_link", "right_sole_link"]);
    let mut absolute = pose(&["gripper_left_base_link", "gripper_right_base_link"]);
    absolute.extend(feet.iter().cloned());
    let mut relative = vec![TaskSpec::relative(
        "gripper_left_base_link",
        "gripper_right_base_link",
        Task::of(TaskKind::Pose),
    )];
    relative.extend(feet);
    let mut g = c.benchmark_group("runtime_talos_relative");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(1500));
    pin(0);
    let on_one_cpu = || placed("pcu", Some(vec![0]));
    let mut abs = Runtime::new(&s, &absolute, &damping, on_one_cpu()).expect("runtime");
    let mut rel = Runtime::new(&s, &relative, &damping, on_one_cpu()).expect("runtime");
    rel.tick(0.0).expect("tick");
    let d_b = 1
        + (rel.stats().coupled_per_pcu.iter())
            .filter(|&&(_, down)| down == 2)
            .count();
    g.bench_function(BenchmarkId::new("absolute_pcu_pinned", d_b), |b| {
        b.iter(|| abs.tick(0.0).expect("tick"))
    });
    g.bench_function(BenchmarkId::new("relative_pcu_pinned", d_b), |b| {
        b.iter(|| rel.tick(0.0).expect("tick"))
    });
    let ratio = interleaved([
        (&mut || rel.tick(0.0).expect("tick"), 1.0),
        (&mut || abs.tick(0.0).expect("tick"), 1.0),
        (&mut || (), 0.0),
    ]);
    record(
        "interleaved",
        "talos_relative/relative_vs_absolute_pcu_pinned",
        ratio.into(),
    );
    abs.close().expect("close");
    rel.close().expect("close");
    unpin();
    let mut abs = Runtime::new(&s, &absolute, &damping, placed("threads:auto", None)).expect("rt");
    let mut rel = Runtime::new(&s, &relative, &damping, placed("threads:auto", None)).expect("rt");
    g.bench_function(BenchmarkId::new("absolute_threads_auto", d_b), |b| {
        b.iter(|| abs.tick(0.0).expect("tick"))
    });
    g.bench_function(BenchmarkId::new("relative_threads_auto", d_b), |b| {
        b.iter(|| rel.tick(0.0).expect("tick"))
    });
    abs.close().expect("close");
    rel.close().expect("close");
    g.finish();
}

/// Talos's feet, hands and head at one level and at three (ALGORITHM.md
/// §10: feet 1, hands 2, head 3) on the runtime at `threads:auto`: one
/// cost per level in every message; the ratio interleaved.
fn priorities(c: &mut Criterion) {
    let s = robot("talos_data/robots/talos_reduced.urdf");
    let damping = Damping::Uniform(1e-4);
    let links = [
        ("left_sole_link", TaskKind::Pose, 1),
        ("right_sole_link", TaskKind::Pose, 1),
        ("gripper_left_base_link", TaskKind::Pose, 2),
        ("gripper_right_base_link", TaskKind::Pose, 2),
        ("head_2_link", TaskKind::Orientation, 3),
    ];
    let at = |leveled: bool| -> Vec<TaskSpec> {
        (links.iter())
            .map(|&(l, kind, level)| {
                let level = if leveled { level } else { 1 };
                TaskSpec::new(l, Task::of(kind).with_priority(level).expect("a level"))
            })
            .collect()
    };
    let mut g = c.benchmark_group("runtime_talos_priorities");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(1500));
    let auto = || placed("threads:auto", None);
    let mut one = Runtime::new(&s, &at(false), &damping, auto()).expect("runtime");
    let mut three = Runtime::new(&s, &at(true), &damping, auto()).expect("runtime");
    g.bench_function(BenchmarkId::new("one_level_threads_auto", 1), |b| {
        b.iter(|| one.tick(0.0).expect("tick"))
    });
    g.bench_function(BenchmarkId::new("three_levels_threads_auto", 3), |b| {
        b.iter(|| three.tick(0.0).expect("tick"))
    });
    let ratio = interleaved([
        (&mut || three.tick(0.0).expect("tick"), 1.0),
        (&mut || one.tick(0.0).expect("tick"), 1.0),
        (&mut || (), 0.0),
    ]);
    record(
        "interleaved",
        "talos_priorities/three_vs_one_level_threads_auto",
        ratio.into(),
    );
    one.close().expect("close");
    three.close().expect("close");
    g.finish();
}

/// A bare iceoryx2 ping-pong between two threads pinned to one CPU, over the
/// runtime's own worker ports of a two-PCU network (publish, notify, wake,
/// receive): one round trip is two hops.
struct PingPong {
    control: Box<dyn ControlPorts>,
    ping: Box<dyn WorkerPorts>,
    far: Option<std::thread::JoinHandle<()>>,
    t: Arc<Iceoryx2>,
    inbox: Vec<(usize, Inbound)>,
}

impl PingPong {
    fn new() -> PingPong {
        pin(0);
        let net = chain(1).network();
        let wirings = Parts::of(&net, &Placement::Pcu).wirings(&net, 1);
        let t = Arc::new(Iceoryx2::new(&wirings).expect("iceoryx2"));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (t2, far_w) = (t.clone(), wirings[1].clone());
        let far = std::thread::spawn(move || {
            pin(0);
            let mut p = t2
                .worker_ports(1, std::slice::from_ref(&far_w))
                .expect("ports");
            ready_tx.send(()).expect("ready");
            let mut inbox = Vec::new();
            loop {
                inbox.clear();
                p.wait(Duration::from_millis(200), &mut inbox)
                    .expect("wait");
                for (_, m) in inbox.drain(..) {
                    match m {
                        Inbound::Down(d) => {
                            p.send_up(1, &Up::fault(d.tick, Status::OK)).expect("send")
                        }
                        Inbound::Command(_) => return,
                        Inbound::Up { .. } | Inbound::Coupled { .. } => {}
                    }
                }
            }
        });
        let ping = Box::new(
            t.worker_ports(0, std::slice::from_ref(&wirings[0]))
                .expect("ports"),
        );
        ready_rx.recv().expect("ready");
        let control = Box::new(t.control_ports().expect("control"));
        PingPong {
            control,
            ping,
            far: Some(far),
            t,
            inbox: Vec::new(),
        }
    }

    fn round_trip(&mut self) {
        self.ping
            .send_down(0, &Down::pose_only(1, &Pose::identity()))
            .expect("send");
        loop {
            self.inbox.clear();
            self.ping
                .wait(Duration::from_secs(1), &mut self.inbox)
                .expect("wait");
            if self
                .inbox
                .iter()
                .any(|(_, m)| matches!(m, Inbound::Up { .. }))
            {
                return;
            }
        }
    }

    fn close(mut self) {
        let _ = self.control.command(1, &Command::Shutdown);
        if let Some(f) = self.far.take() {
            let _ = f.join();
        }
        drop(self.ping);
        drop(self.control);
        self.t.cleanup().expect("cleanup");
        unpin();
    }
}

/// The far end of the bare Zenoh ping-pong: a process of this bench that
/// answers every ping.
fn zenoh_pong(endpoint: &str) {
    let s = dpik::transport::zenoh::open(&[endpoint.to_string()], &[]).expect("zenoh");
    let sub = s
        .declare_subscriber("dpik-bench/ping")
        .wait()
        .expect("subscriber");
    let publ = s
        .declare_publisher("dpik-bench/pong")
        .wait()
        .expect("publisher");
    while let Ok(m) = sub.recv() {
        publ.put(m.payload().clone()).wait().expect("put");
    }
}

fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    format!("tcp/127.0.0.1:{port}")
}

/// The floors: the iceoryx2 ping-pong, the Zenoh ping-pong between two
/// processes, and the runtime over Zenoh on a chain of three joints whose
/// edges each cross between workers (6 one-way hops a tick: the handle to
/// the tip's worker, two up, two down, the tip's worker to the handle).
fn floors(c: &mut Criterion) {
    let mut g = c.benchmark_group("runtime_floor");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(1500));
    let mut pp = PingPong::new();
    g.bench_function(BenchmarkId::new("iceoryx2_ping_pong_pinned", 2), |b| {
        b.iter(|| pp.round_trip())
    });
    pp.close();
    // The Zenoh ping-pong: this bench and a second process of it.
    let endpoint = free_endpoint();
    let mut pong = std::process::Command::new(std::env::current_exe().expect("exe"))
        .env("DPIK_BENCH_ZENOH_PONG", &endpoint)
        .spawn()
        .expect("pong");
    let s = dpik::transport::zenoh::open(&[], &[endpoint]).expect("zenoh");
    let sub = s
        .declare_subscriber("dpik-bench/pong")
        .wait()
        .expect("subscriber");
    let publ = s
        .declare_publisher("dpik-bench/ping")
        .wait()
        .expect("publisher");
    while !publ.matching_status().wait().expect("matching").matching() {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(200));
    let payload = vec![0u8; 12 + Up::SIZE];
    let mut ping = || {
        publ.put(payload.clone()).wait().expect("put");
        while sub
            .recv_timeout(Duration::from_secs(1))
            .expect("recv")
            .is_none()
        {}
    };
    g.bench_function(BenchmarkId::new("zenoh_ping_pong", 2), |b| {
        b.iter(&mut ping)
    });
    // The runtime over Zenoh: three `dpik worker` processes.
    let mut workers: Vec<(std::process::Child, String)> = (0..3)
        .map(|_| {
            let e = free_endpoint();
            let child = std::process::Command::new(env!("CARGO_BIN_EXE_dpik"))
                .args(["worker", "--zenoh-listen", &e])
                .spawn()
                .expect("worker");
            (child, e)
        })
        .collect();
    let plan = std::env::temp_dir().join(format!("dpik-bench-{}.toml", std::process::id()));
    std::fs::write(
        &plan,
        format!(
            "[[worker]]\nzenoh = \"{}\"\n[[worker]]\nfrom = \"j1\"\nzenoh = \"{}\"\n[[worker]]\nfrom = \"j2\"\nzenoh = \"{}\"\n",
            workers[0].1, workers[1].1, workers[2].1
        ),
    )
    .expect("plan");
    let s3 = chain(3);
    let tasks = pose(&["l3"]);
    let mut rt = Runtime::new(
        &s3,
        &tasks,
        &Damping::Uniform(1e-4),
        Options {
            placement: Placement::Hosts(plan.clone()),
            ..Options::default()
        },
    )
    .expect("runtime over zenoh");
    g.bench_function(BenchmarkId::new("runtime_zenoh_chain_3", 6), |b| {
        b.iter(|| rt.tick(0.0).expect("tick"))
    });
    let ratio = interleaved([
        (&mut || rt.tick(0.0).expect("tick"), 6.0),
        (&mut ping, 2.0),
        (&mut || (), 0.0),
    ]);
    record(
        "interleaved",
        "zenoh/runtime_hop_vs_ping_pong_hop",
        ratio.into(),
    );
    let stats = rt.stats();
    record(
        "interleaved",
        "zenoh/bytes_per_message",
        serde_json::json!([stats.up_bytes, stats.down_bytes]),
    );
    rt.close().expect("close");
    let _ = std::fs::remove_file(&plan);
    for (w, _) in &mut workers {
        let _ = w.kill();
        let _ = w.wait();
    }
    let _ = pong.kill();
    let _ = pong.wait();
    g.finish();
}

/// Percentiles of the tick the way a control loop sees them: the main job's
/// robot at the default placement, unpaced; Talos with four end-effectors at
/// 1 kHz for 10 s, each tick started on its period (missed periods counted).
fn latency() {
    let (name, s, tasks) = cases()
        .into_iter()
        .find(|c| c.0 == "dpik_y")
        .expect("dpik_y");
    let mut rt =
        Runtime::new(&s, &tasks, &Damping::default(), Options::default()).expect("runtime");
    rt.run(5000, 0.0).expect("ticks");
    let st = rt.stats();
    record(
        "latency",
        &format!("{name}/{}", st.placement),
        serde_json::json!({"p50_us": st.latency_p50_us, "p99_us": st.latency_p99_us,
            "max_us": st.latency_max_us, "ticks": st.ticks, "missed": st.missed_periods}),
    );
    rt.close().expect("close");
    let (name, s, tasks) = cases()
        .into_iter()
        .find(|c| c.0 == "talos_4ee")
        .expect("talos");
    let mut rt =
        Runtime::new(&s, &tasks, &Damping::default(), Options::default()).expect("runtime");
    let period = Duration::from_millis(1);
    let start = Instant::now();
    let mut late = 0u64;
    for k in 0..10_000u32 {
        let due = start + period * k;
        match due.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            None if Instant::now() > due + period => late += 1,
            None => {}
        }
        rt.tick(1e-3).expect("tick");
    }
    let st = rt.stats();
    record(
        "latency",
        &format!("{name}/{}/1kHz", st.placement),
        serde_json::json!({"p50_us": st.latency_p50_us, "p99_us": st.latency_p99_us,
            "max_us": st.latency_max_us, "ticks": st.ticks, "missed": st.missed_periods,
            "started_late": late}),
    );
    rt.close().expect("close");
}

fn main() {
    if let Ok(endpoint) = std::env::var("DPIK_BENCH_ZENOH_PONG") {
        zenoh_pong(&endpoint);
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    // DPIK_BENCH_RUNTIME=relative: the relative-task comparison alone.
    if std::env::var("DPIK_BENCH_RUNTIME").as_deref() == Ok("relative") {
        relative(&mut c);
        c.final_summary();
        return;
    }
    // DPIK_BENCH_RUNTIME=priorities: the priority levels alone.
    if std::env::var("DPIK_BENCH_RUNTIME").as_deref() == Ok("priorities") {
        priorities(&mut c);
        c.final_summary();
        return;
    }
    runtime(&mut c);
    relative(&mut c);
    priorities(&mut c);
    floors(&mut c);
    latency();
    c.final_summary();
}
