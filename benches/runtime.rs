//! Tick latency of the actor runtime, over iceoryx2 and over in-process
//! channels, pinned to one CPU and not, beside the sequential executor; and
//! the floor: a bare message relay along the same threads, the same 2 × depth
//! hops, over the same transport. `scripts/bench` prints the README table.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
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

fn cases() -> Vec<(String, Structure, Vec<TaskSpec>)> {
    let load = robot;
    let mut out: Vec<(String, Structure, Vec<TaskSpec>)> = [2usize, 8, 32, 128]
        .into_iter()
        .map(|n| {
            let tip = format!("l{n}");
            (format!("chain_{n}"), chain(n), pose(&[tip.as_str()]))
        })
        .collect();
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

/// The runtime against its floor under the same conditions: blocks of ticks
/// of the runtime, of the relay and of the sequential executor in turn (this
/// VM's speed drifts for seconds at a time, longer than one criterion
/// measurement), and the median over the rounds of
/// `runtime / (relay + sequential)`.
fn interleaved(rt: &mut Runtime, relay: &mut Relay, seq: &mut Sequential) -> f64 {
    let mean = |f: &mut dyn FnMut(), n: usize| {
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        t.elapsed().as_secs_f64() / n as f64
    };
    let mut rt_tick = || {
        rt.tick(0.0).expect("tick");
    };
    let mut relay_tick = || relay.tick();
    let mut seq_tick = || {
        std::hint::black_box(seq.tick(0.0).expect("tick").gamma);
    };
    let n = ((BLOCK.as_secs_f64() / mean(&mut rt_tick, 20)) as usize).max(10);
    let mut ratios: Vec<f64> = (0..ROUNDS)
        .map(|_| {
            let a = mean(&mut rt_tick, n);
            let b = mean(&mut relay_tick, n);
            let c = mean(&mut seq_tick, n);
            a / (b + c)
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    ratios[ROUNDS / 2]
}

/// Appends `case/route → ratio` to `target/bench-runtime-interleaved.json`
/// (one object per run of the bench; `scripts/bench` reads it).
fn record(case: &str, route: &str, ratio: f64) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/target/bench-runtime-interleaved.json"
    );
    let mut runs: Vec<serde_json::Map<String, serde_json::Value>> = std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    if RUN_STARTED.swap(false, std::sync::atomic::Ordering::Relaxed) || runs.is_empty() {
        runs.push(Default::default());
    }
    if let Some(run) = runs.last_mut() {
        run.insert(format!("{case}/{route}"), ratio.into());
    }
    let _ = std::fs::write(path, serde_json::to_string(&runs).expect("json"));
}

/// True until the first record of this run of the bench.
static RUN_STARTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

fn runtime(c: &mut Criterion) {
    for (name, s, tasks) in cases() {
        let net = s.network();
        // The relay's threads: one per PCU, as placement `pcu`.
        let wirings = Wiring::of(&net, &Parts::of(&net, Placement::Pcu).part);
        let mut g = c.benchmark_group(format!("runtime/{name}"));
        g.sample_size(20)
            .warm_up_time(Duration::from_millis(300))
            .measurement_time(Duration::from_millis(1500));
        let damping = Damping::Uniform(1e-4);
        let mut seq = Sequential::new(&s, &tasks, &damping).expect("sequential");
        g.bench_function(BenchmarkId::new("sequential", net.depth()), |b| {
            b.iter(|| seq.tick(0.0).expect("tick").gamma)
        });
        for (tname, transport) in [
            ("iceoryx2", TransportKind::Iceoryx2),
            ("inproc", TransportKind::InProcess),
        ] {
            for pinned in [true, false] {
                let cpus = pinned.then(|| vec![0]);
                let tag = format!("{tname}_{}", if pinned { "pinned" } else { "unpinned" });
                if pinned {
                    pin(0);
                } else {
                    // SAFETY: as in pin().
                    unsafe {
                        let mut set: libc::cpu_set_t = std::mem::zeroed();
                        for cpu in 0..libc::CPU_SETSIZE as usize {
                            libc::CPU_SET(cpu, &mut set);
                        }
                        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                    }
                }
                let mut rt = Runtime::new(
                    &s,
                    &tasks,
                    &damping,
                    Options {
                        placement: Placement::Pcu,
                        transport,
                        cpus,
                        ..Options::default()
                    },
                )
                .expect("runtime");
                g.bench_function(
                    BenchmarkId::new(format!("runtime_{tag}"), net.depth()),
                    |b| b.iter(|| rt.tick(0.0).expect("tick")),
                );
                let mut relay = match transport {
                    TransportKind::Iceoryx2 => Relay::new(
                        Arc::new(Iceoryx2::new(&wirings).expect("iceoryx2")),
                        wirings.clone(),
                        pinned.then_some(0),
                    ),
                    _ => Relay::new(
                        Arc::new(InProcess::new(&wirings)),
                        wirings.clone(),
                        pinned.then_some(0),
                    ),
                };
                g.bench_function(BenchmarkId::new(format!("relay_{tag}"), net.depth()), |b| {
                    b.iter(|| relay.tick())
                });
                let ratio = interleaved(&mut rt, &mut relay, &mut seq);
                record(&name, &tag, ratio);
                relay.close(wirings.len());
                rt.close().expect("close");
            }
        }
        g.finish();
    }
}

criterion_group!(benches, runtime);
criterion_main!(benches);
