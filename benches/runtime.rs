//! Tick latency of the actor runtime, over iceoryx2 and over in-process
//! channels, pinned to one CPU and not, beside the sequential executor; and
//! the floor: a bare message relay along the same threads, the same 2 × depth
//! hops, over the same transport. `scripts/bench` prints the README table.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
mod common;

use common::{chain, pose, robot};
use dpik::prelude::*;
use dpik::runtime::runtime::control::{Command, CommandKind, Report, ReportKind};
use dpik::transport::{
    iceoryx2::Iceoryx2, inproc::InProcess, ControlPorts, Inbound, PcuPorts, Transport, Wiring,
};
use dpik::{Down, Status, Up};
use std::sync::{Arc, Barrier};
use std::time::Duration;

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
    reports: Vec<Report>,
    cleanup: Box<dyn Fn()>,
}

fn relay_actor<P: PcuPorts>(mut p: P, w: Wiring) {
    let mut inbox = Vec::new();
    let mut waiting = 0usize;
    loop {
        inbox.clear();
        p.wait(Duration::from_millis(200), &mut inbox)
            .expect("wait");
        for m in inbox.drain(..) {
            match m {
                Inbound::Command(c) if c.is(CommandKind::Shutdown) => return,
                Inbound::Command(c) => p.send_up(&Up::fault(c.tick, Status::OK)).expect("send"),
                Inbound::Up { msg, .. } => {
                    waiting += 1;
                    if waiting == w.children.len() {
                        waiting = 0;
                        if w.parent.is_some() {
                            p.send_up(&msg).expect("send");
                        } else {
                            p.send_down(&Down::pose_only(msg.tick, &Pose::identity()))
                                .expect("send");
                        }
                    }
                }
                Inbound::Down(d) if w.children.is_empty() => p
                    .report(&Report::new(w.pcu as u32, ReportKind::Tick, d.tick), true)
                    .expect("report"),
                Inbound::Down(d) => p.send_down(&d).expect("send"),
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
                        let p = t.pcu_ports(&w).expect("ports");
                        barrier.wait();
                        relay_actor(p, w);
                    })
                    .expect("thread")
            })
            .collect();
        let control = Box::new(t.control_ports(n).expect("control"));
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
        let mut c = Command::new(CommandKind::Begin);
        c.tick = self.tick;
        for &t in &self.tips {
            self.control.command(t, &c).expect("command");
        }
        let mut got = 0;
        while got < self.tips.len() {
            self.reports.clear();
            self.control
                .wait(Duration::from_secs(1), &mut self.reports)
                .expect("wait");
            got += self.reports.iter().filter(|r| r.tick == self.tick).count();
        }
    }

    fn close(mut self, n: usize) {
        for i in 0..n {
            let _ = self
                .control
                .command(i, &Command::new(CommandKind::Shutdown));
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        self.control = Box::new(InProcess::new(0).control_ports(0).expect("placeholder"));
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

fn runtime(c: &mut Criterion) {
    for (name, s, tasks) in cases() {
        let net = s.network();
        let wirings = Wiring::of(&net);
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
                rt.close().expect("close");
                let mut relay = match transport {
                    TransportKind::Iceoryx2 => Relay::new(
                        Arc::new(Iceoryx2::new(&wirings).expect("iceoryx2")),
                        wirings.clone(),
                        pinned.then_some(0),
                    ),
                    _ => Relay::new(
                        Arc::new(InProcess::new(wirings.len())),
                        wirings.clone(),
                        pinned.then_some(0),
                    ),
                };
                g.bench_function(BenchmarkId::new(format!("relay_{tag}"), net.depth()), |b| {
                    b.iter(|| relay.tick())
                });
                relay.close(wirings.len());
            }
        }
        g.finish();
    }
}

criterion_group!(benches, runtime);
criterion_main!(benches);
