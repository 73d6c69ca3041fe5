//! What a runtime deploys: its workers (threads, worker processes, workers
//! on other hosts, modules), the handle's ports to them, where each part
//! runs, and what removes their resources when it closes.

use super::hosts::{spawn_plan, Site};
use super::options::{Options, TransportKind};
use super::placement::{Parts, Placement};
use super::process::{lost, spawn_processes};
use super::spawn::{spawn, Cleanup, Member, Spawned};
use crate::error::{Error, Result};
use crate::units::Spec;
use dpik_core::{Command, FromPcu, Pcu};
use dpik_model::structure::Network;
use dpik_transport::iceoryx2::Iceoryx2;
use dpik_transport::inproc::InProcess;
use dpik_transport::zenoh::Zenoh;
use dpik_transport::{ControlPorts, PathRole, TResult, TransportError, Wiring};
use std::sync::Arc;
use std::time::Duration;

/// A runtime's workers and the handle's ports to them.
pub(super) struct Deployment {
    /// The handle's ports.
    pub control: Box<dyn ControlPorts>,
    cleanup: Cleanup,
    /// Per part, its worker (named by its first PCU).
    members: Vec<(String, Member)>,
    /// Each PCU's part.
    pub parts: Parts,
    /// Where the PCUs run.
    pub placement: Placement,
    /// The transport between the workers of the handle's host (Zenoh when
    /// every worker is on another host).
    pub transport: TransportKind,
    /// The Zenoh transport of a placement file's workers on other hosts.
    zenoh: Option<Arc<Zenoh>>,
    /// Per part: the other host its worker is on (`None`: this one).
    part_hosts: Vec<Option<String>>,
    /// The handle's liveliness token there.
    _presence: Option<zenoh::liveliness::LivelinessToken>,
    /// The PCUs the handle begins each tick with: the tips, and the common
    /// ancestors that are their relative task's `a` (they open the coupling
    /// pass before any child speaks).
    pub tips: Vec<usize>,
    /// One tip of each worker that has tips: waking it wakes the worker.
    pub tip_workers: Vec<usize>,
}

impl Deployment {
    /// Starts the workers of `parts` (where `sites` says, for a placement
    /// file or modules; threads or worker processes otherwise), each given
    /// its PCUs' wirings and local parameters, and makes the handle's ports.
    pub fn start(
        network: &Network,
        wirings: Vec<Wiring>,
        specs: Vec<Spec>,
        parts: Parts,
        sites: &[Site],
        options: &Options,
    ) -> Result<Deployment> {
        let tips: Vec<usize> = (0..network.nodes.len())
            .filter(|&i| {
                network.nodes[i].children.is_empty()
                    || matches!(wirings[i].path, PathRole::Meet { a: None, .. })
            })
            .collect();
        let placement = options.placement.to_string();
        let mut zenoh = None;
        let Spawned {
            control,
            cleanup,
            members,
            presence,
        } = match (&options.placement, options.transport) {
            (Placement::Hosts(_) | Placement::Modules(_), _) => {
                let (spawned, z) = spawn_plan(network, wirings, specs, sites, options)?;
                zenoh = z;
                spawned
            }
            (Placement::Processes(_), TransportKind::Iceoryx2) => {
                let t = Arc::new(Iceoryx2::new(&wirings)?);
                spawn_processes(t, network, wirings, specs, options)?
            }
            (Placement::Processes(_), _) => {
                return Err(Error::Placement {
                    placement,
                    reason: "worker processes talk over iceoryx2 (--transport iceoryx2)".into(),
                })
            }
            (_, TransportKind::InProcess) => {
                super::spawn::check_capacity(parts.count, false, &placement)?;
                let t = Arc::new(InProcess::new(&wirings));
                spawn(t, network, wirings, pcus(specs)?, options)?
            }
            (_, TransportKind::Zenoh) => {
                return Err(Error::Placement {
                    placement,
                    reason: "Zenoh carries the edges of a placement file (FILE.toml) that names \
                             its workers; threads take iceoryx2 or in-process channels"
                        .into(),
                })
            }
            (_, TransportKind::Iceoryx2) => {
                super::spawn::check_capacity(parts.count, true, &placement)?;
                let t = Arc::new(Iceoryx2::new(&wirings)?);
                spawn(t, network, wirings, pcus(specs)?, options)?
            }
        };
        let part_hosts: Vec<Option<String>> =
            sites.iter().map(|s| s.host().map(String::from)).collect();
        // Over Zenoh only: every worker on another host, no two on one.
        let alone = |h: &Option<String>| part_hosts.iter().filter(|x| *x == h).count() == 1;
        let transport = match options.placement {
            Placement::Hosts(_) | Placement::Modules(_)
                if part_hosts.iter().all(|h| h.is_some() && alone(h)) =>
            {
                TransportKind::Zenoh
            }
            Placement::Hosts(_) | Placement::Modules(_) => TransportKind::Iceoryx2,
            _ => options.transport,
        };
        let mut tip_workers: Vec<usize> = Vec::new();
        for &t in &tips {
            if !tip_workers.iter().any(|&w| parts.part[w] == parts.part[t]) {
                tip_workers.push(t);
            }
        }
        Ok(Deployment {
            control,
            cleanup,
            members,
            parts,
            placement: options.placement.clone(),
            transport,
            zenoh,
            part_hosts,
            _presence: presence,
            tips,
            tip_workers,
        })
    }

    /// The process id of each worker process, in part order.
    pub fn worker_pids(&self) -> Vec<u32> {
        self.members
            .iter()
            .filter_map(|(_, m)| match m {
                Member::Process(c) => Some(c.id()),
                _ => None,
            })
            .collect()
    }

    /// A worker that died, stopped or fell silent: its part, where it ran,
    /// and its state. `silent`: the PCU a timeout names.
    pub fn lost_worker(&mut self, silent: Option<usize>) -> Option<(usize, String, String)> {
        let process = self
            .members
            .iter_mut()
            .enumerate()
            .find_map(|(k, (_, m))| match m {
                Member::Process(child) => {
                    lost(child).map(|s| (k, format!("process {}", child.id()), s))
                }
                _ => None,
            });
        if process.is_some() {
            return process;
        }
        let z = self.zenoh.as_ref()?;
        let remote = |k: usize| match self.members.get(k) {
            Some((_, Member::Remote { endpoint })) => Some(format!("zenoh {endpoint}")),
            _ => None,
        };
        let alive = z.alive(Duration::from_millis(300));
        for (k, a) in alive.iter().enumerate() {
            if let (false, Some(at)) = (a, remote(k)) {
                let gone = "is gone from Zenoh (its process ended, or its link was cut)";
                return Some((k, at, gone.into()));
            }
        }
        let k = self.parts.part.get(silent?).copied()?;
        Some((k, remote(k)?, "fell silent".into()))
    }

    /// The edges of `network` (the one deployed) whose two PCUs share a
    /// worker, and those between workers with an end on another host.
    pub fn edges(&self, network: &Network) -> (usize, usize) {
        let part = &self.parts.part;
        let parent_of = |i: usize| network.nodes[i].parent;
        let local = (1..part.len())
            .filter(|&i| parent_of(i).is_some_and(|p| part[p] == part[i]))
            .count();
        // Between two hosts: the workers of one host share its iceoryx2.
        let host = |k: usize| self.part_hosts.get(k).cloned().flatten();
        let over_zenoh = (1..part.len())
            .filter(|&i| {
                parent_of(i).is_some_and(|p| part[p] != part[i] && host(part[p]) != host(part[i]))
            })
            .count();
        (local, over_zenoh)
    }

    /// Stops every worker, joins it (a worker process that does not end
    /// within `grace` is killed) and removes every transport resource.
    /// Errors name the PCUs whose threads ended in a panic, or what could
    /// not be cleaned.
    pub fn shutdown(&mut self, grace: Duration) -> Result<()> {
        // One shutdown per worker, to its first PCU.
        for k in 0..self.parts.count {
            if let Some(first) = self.parts.part.iter().position(|&p| p == k) {
                let _ = self.control.command(first, &Command::Shutdown);
            }
        }
        let mut panicked = Vec::new();
        for (name, m) in self.members.drain(..) {
            if !m.join(grace) {
                panicked.push(name);
            }
        }
        // The handle's ports go before the files they use.
        self.control = Box::new(Closed);
        (self.cleanup)()?;
        if !panicked.is_empty() {
            return Err(Error::Panicked { pcus: panicked });
        }
        Ok(())
    }
}

/// The PCUs of their local parameters.
fn pcus(specs: Vec<Spec>) -> Result<Vec<Pcu>> {
    specs.into_iter().map(Spec::build).collect()
}

/// The ports of a closed runtime: every call says so.
struct Closed;

impl ControlPorts for Closed {
    fn command(&mut self, _: usize, _: &Command) -> TResult<()> {
        Err(TransportError::Closed)
    }
    fn post(&mut self, _: usize, _: &Command) -> TResult<()> {
        Err(TransportError::Closed)
    }
    fn wake(&mut self, _: usize) -> TResult<()> {
        Err(TransportError::Closed)
    }
    fn wait(&mut self, _: Duration, _: &mut Vec<FromPcu>) -> TResult<()> {
        Err(TransportError::Closed)
    }
}
