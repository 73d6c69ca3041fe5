//! Starting the actors: one thread per PCU, each making its own ports (a
//! shared-memory port may not move between threads), then the handle's.

use super::actor::Actor;
use super::Options;
use crate::error::{Error, Result};
use crate::structure::Network;
use crate::transport::{ControlPorts, Transport, TransportError, Wiring};
use crate::units::ActorPcu;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Barrier};
use std::thread::JoinHandle;

/// Removes what the transport left, once every port is dropped.
pub(super) type Cleanup = Box<dyn Fn() -> std::result::Result<(), TransportError>>;

/// The running actors: the handle's ports, the cleanup, each PCU's thread.
pub(super) struct Spawned {
    pub control: Box<dyn ControlPorts>,
    pub cleanup: Cleanup,
    pub threads: Vec<(String, JoinHandle<()>)>,
}

/// Starts one thread per PCU of `network` on transport `t`. If any PCU's
/// ports cannot be made, stops what started, cleans up and names them.
pub(super) fn spawn<T: Transport>(
    t: Arc<T>,
    network: &Network,
    wirings: Vec<Wiring>,
    pcus: impl Iterator<Item = ActorPcu>,
    options: &Options,
) -> Result<Spawned> {
    let n = wirings.len();
    let barrier = Arc::new(Barrier::new(n + 1));
    let (err_tx, err_rx) = std::sync::mpsc::channel::<(String, TransportError)>();
    let mut threads = Vec::with_capacity(n);
    let stop = Arc::new(AtomicBool::new(false));
    for (w, unit) in wirings.into_iter().zip(pcus) {
        let (t, barrier, err_tx) = (t.clone(), barrier.clone(), err_tx.clone());
        let stop = stop.clone();
        let name = network.nodes[w.pcu].name.clone();
        let deadline = options.deadline;
        let cpu = options
            .cpus
            .as_ref()
            .filter(|c| !c.is_empty())
            .map(|c| c[w.pcu % c.len()]);
        let thread_name = name.clone();
        let handle = std::thread::Builder::new()
            .name(format!("pcu-{}", w.pcu))
            .stack_size(1 << 20)
            .spawn(move || {
                if let Some(cpu) = cpu {
                    pin_to(cpu);
                }
                let ports = t.pcu_ports(&w);
                let ports = match ports {
                    Ok(p) => {
                        barrier.wait();
                        p
                    }
                    Err(e) => {
                        let _ = err_tx.send((thread_name, e));
                        barrier.wait();
                        return;
                    }
                };
                let mut actor = Actor::new(unit, w, ports, deadline, stop);
                let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| actor.run()));
                if run.is_err() {
                    let status = actor.panicked();
                    let _ = actor.fail(status);
                }
            })
            .map_err(|source| Error::Spawn {
                pcu: name.clone(),
                source,
            })?;
        threads.push((name, handle));
    }
    let control = t.control_ports(n);
    barrier.wait();
    drop(err_tx);
    let failed: Vec<(String, TransportError)> = err_rx.try_iter().collect();
    let cleanup_t = t.clone();
    let cleanup: Cleanup = Box::new(move || cleanup_t.cleanup());
    let error = match (control, failed.into_iter().next()) {
        (Ok(c), None) => {
            return Ok(Spawned {
                control: Box::new(c),
                cleanup,
                threads,
            })
        }
        (_, Some((pcu, source))) => Error::Ports { pcu, source },
        (Err(source), None) => Error::Ports {
            pcu: "the handle".into(),
            source,
        },
    };
    // Stop what started (the actors see `stop` at their next wake-up,
    // within their idle period), then report.
    stop.store(true, Ordering::Relaxed);
    for (_, h) in threads {
        let _ = h.join();
    }
    let _ = cleanup();
    Err(error)
}

fn pin_to(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}
