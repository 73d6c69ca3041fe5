//! Starting the workers: one thread per part of the placement, each making
//! its own ports (a shared-memory port may not move between threads), then
//! the handle's.

use super::actor::Actor;
use super::options::{Interrupt, Options};
use super::worker::Worker;
use crate::error::{Error, Result};
use dpik_core::Pcu;
use dpik_model::structure::Network;
use dpik_transport::{ControlPorts, Transport, TransportError, Wiring};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Removes what the transport left, once every port is dropped.
pub(super) type Cleanup = Box<dyn Fn() -> std::result::Result<(), TransportError>>;

/// The running workers: the handle's ports, the cleanup, each worker (named
/// by its first PCU).
pub(super) struct Spawned {
    pub control: Box<dyn ControlPorts>,
    pub cleanup: Cleanup,
    pub members: Vec<(String, Member)>,
    /// The handle's liveliness token, for workers on other hosts.
    pub presence: Option<zenoh::liveliness::LivelinessToken>,
}

/// A worker: a thread of this process, a process of its own, or a worker
/// on another host (reached over Zenoh).
pub(super) enum Member {
    Thread(JoinHandle<()>),
    Process(std::process::Child),
    Remote { endpoint: String },
}

impl Member {
    /// Waits for the worker to end after its shutdown; a process that does
    /// not end within `grace` (stopped, or stuck) is killed. Reaps it. False
    /// if a thread panicked.
    pub fn join(self, grace: std::time::Duration) -> bool {
        match self {
            Member::Thread(h) => h.join().is_ok(),
            Member::Process(mut child) => {
                let until = std::time::Instant::now() + grace;
                while std::time::Instant::now() < until {
                    if let Ok(Some(_)) = child.try_wait() {
                        return true;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
                let _ = child.kill();
                let _ = child.wait();
                true
            }
            // It goes back to serving once it has its shutdown.
            Member::Remote { .. } => true,
        }
    }

    /// Kills a worker process and reaps it (a thread cannot be killed: it
    /// ends at its next look at the stop flag).
    pub fn kill(&mut self) {
        if let Member::Process(child) = self {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The PCUs of one worker, by part.
pub(super) type Group<P> = (usize, Vec<(Wiring, P)>);

/// The PCUs of `wirings` (with `with`, in the same order), grouped by part.
pub(super) fn groups<P>(wirings: Vec<Wiring>, with: Vec<P>) -> Vec<Group<P>> {
    let parts = Wiring::parts(&wirings);
    let mut mine: Vec<Vec<(Wiring, P)>> = (0..parts).map(|_| Vec::new()).collect();
    for (w, p) in wirings.into_iter().zip(with) {
        mine[w.part].push((w, p));
    }
    mine.into_iter().enumerate().collect()
}

/// A worker's name: its first PCU's.
pub(super) fn name_of<P>(network: &Network, pcus: &[(Wiring, P)]) -> String {
    pcus.first()
        .map_or_else(String::new, |(w, _)| network.nodes[w.pcu].name.clone())
}

/// Starts one worker thread per part of `wirings` on transport `t`, each
/// running the actors of its part, then the handle's ports. If any
/// worker's ports cannot be made, stops what started, cleans up and names
/// the worker's first PCU.
pub(super) fn spawn<T: Transport>(
    t: Arc<T>,
    network: &Network,
    wirings: Vec<Wiring>,
    pcus: Vec<Pcu>,
    options: &Options,
) -> Result<Spawned> {
    let stop = Arc::new(AtomicBool::new(false));
    let started = start_threads(&t, network, groups(wirings, pcus), options, &stop);
    with_control(&t, started, &stop)
}

/// The workers that `started`, and the handle's ports on `t`. On a
/// failure (of a worker, or of the handle's ports) stops what started,
/// cleans up and says why.
pub(super) fn with_control<T: Transport>(
    t: &Arc<T>,
    started: Result<Vec<(usize, String, Member)>>,
    stop: &AtomicBool,
) -> Result<Spawned> {
    let cleanup_t = t.clone();
    let cleanup: Cleanup = Box::new(move || cleanup_t.cleanup());
    let members = match started {
        Ok(m) => m,
        Err(e) => {
            let _ = cleanup();
            return Err(e);
        }
    };
    match t.control_ports() {
        Ok(c) => Ok(Spawned {
            control: Box::new(c),
            cleanup,
            members: members.into_iter().map(|(_, n, m)| (n, m)).collect(),
            presence: None,
        }),
        Err(source) => {
            abandon(members, stop);
            let _ = cleanup();
            Err(Error::Ports {
                pcu: "the handle".into(),
                source,
            })
        }
    }
}

/// Stops started workers: threads see `stop` at their next wake-up (within
/// their idle period), processes are killed and reaped.
pub(super) fn abandon(members: Vec<(usize, String, Member)>, stop: &AtomicBool) {
    stop.store(true, Ordering::Relaxed);
    for (_, _, mut m) in members {
        m.kill();
        if let Member::Thread(h) = m {
            let _ = h.join();
        }
    }
}

/// Starts one worker thread per group on transport `t` and waits until
/// each has made its ports; returns them by part. On a failure stops the
/// ones that started and names the first PCU of the worker that failed.
pub(super) fn start_threads<T: Transport>(
    t: &Arc<T>,
    network: &Network,
    groups: Vec<Group<Pcu>>,
    options: &Options,
    stop: &Arc<AtomicBool>,
) -> Result<Vec<(usize, String, Member)>> {
    // Each worker says whether its ports were made; the handle sends nothing
    // before every worker has.
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<(usize, Option<TransportError>)>();
    let mut threads: Vec<(usize, String, Member)> = Vec::with_capacity(groups.len());
    let mut spawn_error = None;
    for (part, mine) in groups {
        let (t, ready) = (t.clone(), ready_tx.clone());
        let stop = stop.clone();
        let name = name_of(network, &mine);
        let deadline = options.deadline;
        let cpu = options
            .cpus
            .as_ref()
            .filter(|c| !c.is_empty())
            .map(|c| c[part % c.len()]);
        let handle = std::thread::Builder::new()
            .name(format!("dpik-worker-{part}"))
            .stack_size(1 << 20)
            .spawn(move || {
                if let Some(cpu) = cpu {
                    pin_to(cpu);
                }
                let wirings: Vec<Wiring> = mine.iter().map(|(w, _)| w.clone()).collect();
                let ports = match t.worker_ports(part, &wirings) {
                    Ok(p) => {
                        let _ = ready.send((part, None));
                        p
                    }
                    Err(e) => {
                        let _ = ready.send((part, Some(e)));
                        return;
                    }
                };
                let actors = mine
                    .into_iter()
                    .map(|(w, unit)| Actor::new(unit, w, deadline))
                    .collect();
                // A transport failure ends the worker; its PCUs fall silent and
                // the handle names them at its deadline.
                let _ = Worker::new(part, actors, ports, deadline, stop).run();
            });
        match handle {
            Ok(h) => threads.push((part, name, Member::Thread(h))),
            Err(source) => {
                spawn_error = Some(Error::Spawn { pcu: name, source });
                break;
            }
        }
    }
    drop(ready_tx);
    // Each worker's ports within START (iceoryx2 makes a service in
    // milliseconds; one that takes longer is stuck), the interrupt asked
    // meanwhile.
    let name = |part: usize| {
        threads
            .iter()
            .find(|t| t.0 == part)
            .map_or_else(String::new, |t| t.1.clone())
    };
    use std::sync::mpsc::RecvTimeoutError;
    let until = std::time::Instant::now() + START;
    let mut heard = vec![false; threads.len()];
    let mut failure = None;
    while failure.is_none() && heard.iter().any(|h| !h) {
        if Interrupt::asked_of(options.interrupt.as_ref()) {
            failure = Some(Error::Interrupted {
                during: "started its worker threads",
            });
            break;
        }
        match ready_rx.recv_timeout(Interrupt::POLL) {
            Ok((part, None)) => {
                if let Some(k) = threads.iter().position(|t| t.0 == part) {
                    heard[k] = true;
                }
            }
            Ok((part, Some(source))) => {
                failure = Some(Error::Ports {
                    pcu: name(part),
                    source,
                })
            }
            Err(RecvTimeoutError::Timeout) if std::time::Instant::now() < until => {}
            Err(e) => {
                let k = heard.iter().position(|h| !h).unwrap_or(0);
                let (kind, why) = match e {
                    RecvTimeoutError::Timeout => (
                        std::io::ErrorKind::TimedOut,
                        format!("its worker made no ports within {} s", START.as_secs()),
                    ),
                    RecvTimeoutError::Disconnected => (
                        std::io::ErrorKind::Other,
                        "its worker ended before it made its ports".to_string(),
                    ),
                };
                failure = Some(Error::Spawn {
                    pcu: threads.get(k).map_or_else(String::new, |t| t.1.clone()),
                    source: std::io::Error::new(kind, why),
                })
            }
        }
    }
    let error = match (spawn_error, failure) {
        (None, None) => return Ok(threads),
        (Some(e), _) => e,
        (None, Some(e)) => e,
    };
    abandon(threads, stop);
    Err(error)
}

/// How long a worker thread may take to make its ports.
const START: std::time::Duration = std::time::Duration::from_secs(30);

/// The CPUs this process may run on (its affinity mask).
pub(super) fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is valid; sched_getaffinity fills it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

fn pin_to(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// File descriptors one worker thread takes in this process with its
/// iceoryx2 ports and its share of the handle's (measured: 61 per worker on
/// chains of 17 to 81 PCUs, `threads:2` to `pcu`).
const FDS_PER_ICEORYX2_WORKER: u64 = 64;
/// Memory mappings one worker thread takes: its stack and guard page, its
/// signal stack and guard page.
const MAPS_PER_THREAD: u64 = 4;
/// Memory mappings of one worker's iceoryx2 shared memory (measured: 34).
const MAPS_PER_ICEORYX2_WORKER: u64 = 36;

/// Whether this process can host `workers` more worker threads (over
/// iceoryx2 if `iceoryx2`), counted before any starts: file descriptors
/// (against the hard limit), threads and memory mappings. A start beyond them would fail part-way inside a
/// thread, or abort the process.
pub(super) fn check_capacity(workers: usize, iceoryx2: bool, placement: &str) -> Result<()> {
    let workers = workers as u64;
    let refuse = |reason: String| Error::Placement {
        placement: placement.to_string(),
        reason: format!(
            "{reason}; use threads:auto (one worker per core) or threads:N with fewer workers"
        ),
    };
    let entries = |path: &str| std::fs::read_dir(path).map_or(0, |d| d.count() as u64);
    let number = |path: &str| {
        std::fs::read_to_string(path)
            .ok()
            .and_then(|s| s.trim().parse::<u64>().ok())
    };
    if iceoryx2 {
        let need = entries("/proc/self/fd") + workers * FDS_PER_ICEORYX2_WORKER;
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit with a valid rlimit. (The transport raises
        // the soft limit to the hard one when it starts.)
        let got = unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } == 0;
        if got && need > limit.rlim_max {
            return Err(refuse(format!(
                "{workers} worker threads over iceoryx2 need about {need} file descriptors \
                 ({FDS_PER_ICEORYX2_WORKER} each); the limit (ulimit -n) is {}",
                limit.rlim_max
            )));
        }
    }
    let threads = entries("/proc/self/task") + workers;
    if let Some(max) = number("/proc/sys/kernel/threads-max").filter(|&m| threads > m) {
        return Err(refuse(format!(
            "{workers} worker threads would make {threads} threads; the kernel allows {max} \
             (kernel.threads-max)"
        )));
    }
    let per = MAPS_PER_THREAD
        + if iceoryx2 {
            MAPS_PER_ICEORYX2_WORKER
        } else {
            0
        };
    let maps = std::fs::read_to_string("/proc/self/maps").map_or(0, |m| m.lines().count() as u64)
        + workers * per;
    if let Some(max) = number("/proc/sys/vm/max_map_count").filter(|&m| maps > m) {
        return Err(refuse(format!(
            "{workers} worker threads need about {maps} memory mappings ({per} each); the kernel \
             allows {max} per process (vm.max_map_count)"
        )));
    }
    Ok(())
}
