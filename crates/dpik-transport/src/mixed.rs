//! Two transports in one runtime: iceoryx2 between the workers of one host
//! (the handle's threads and worker processes, or the modules of another
//! host, among themselves), Zenoh between hosts. Each edge between workers
//! takes the one its two ends share; the handle commands a worker of its
//! host over iceoryx2 and a remote one over Zenoh, and takes reports from
//! both.
//!
//! Each half is given the wirings with the other half's edges shown as
//! edges inside the worker: it makes no ports for them. A worker (and the
//! handle) sleeps on both halves at once, polling their descriptors.

use crate::error::{Op, TResult, TransportError};
use crate::iceoryx2::{Iceoryx2, Iceoryx2Control, Iceoryx2Worker};
use crate::poll::wait_any;
use crate::ports::{ControlPorts, Hop, Inbound, Transport, Wiring, WorkerPorts};
use crate::zenoh::{Zenoh, ZenohControl, ZenohWorker};
use dpik_core::{Command, Coupled, Down, FromPcu, Up};
use std::time::Duration;

/// The transports of a runtime whose workers are on several hosts.
pub struct Mixed {
    ice: Iceoryx2,
    zenoh: Zenoh,
    /// Per part: whether its worker is on another host.
    remote: Vec<bool>,
    /// Each PCU's part (the handle's side).
    part: Vec<usize>,
    /// A worker's side on another host than the handle's: the handle is
    /// reached over Zenoh.
    far: bool,
}

impl Mixed {
    /// iceoryx2 between the parts of this host, Zenoh to those whose
    /// `remote` is true; `part`: each PCU's part (the handle's side knows
    /// every PCU's, a worker process none).
    pub fn new(ice: Iceoryx2, zenoh: Zenoh, remote: Vec<bool>, part: Vec<usize>) -> Mixed {
        Mixed {
            ice,
            zenoh,
            remote,
            part,
            far: false,
        }
    }

    /// The side of a worker on another host than the handle's: iceoryx2
    /// (`ice`, that host's own) between the parts of its host, Zenoh to
    /// those whose `remote` is true and to the handle (its commands, the
    /// worker's reports).
    pub fn far(ice: Iceoryx2, zenoh: Zenoh, remote: Vec<bool>) -> Mixed {
        Mixed {
            far: true,
            ..Mixed::new(ice, zenoh, remote, Vec::new())
        }
    }

    /// The iceoryx2 half.
    pub fn iceoryx2(&self) -> &Iceoryx2 {
        &self.ice
    }

    /// The Zenoh half.
    pub fn zenoh(&self) -> &Zenoh {
        &self.zenoh
    }

    fn is_remote(&self, part: usize) -> bool {
        self.remote.get(part).copied().unwrap_or(false)
    }
}

/// Whether a PCU of `pcus` has a neighbour in a part that `remote` marks.
pub fn remote_neighbours(pcus: &[Wiring], remote: &[bool]) -> bool {
    pcus.iter().any(|w| {
        w.parent_part
            .iter()
            .chain(&w.child_parts)
            .any(|&k| remote.get(k).copied().unwrap_or(false))
    })
}

/// `pcus` with every neighbour whose part `carried` refuses shown in the
/// PCU's own part: the half given them makes no ports for those edges.
fn carried(pcus: &[Wiring], carried: impl Fn(usize) -> bool) -> Vec<Wiring> {
    pcus.iter()
        .map(|w| {
            let mine = |k: usize| if carried(k) { k } else { w.part };
            Wiring {
                parent_part: w.parent_part.map(mine),
                child_parts: w.child_parts.iter().map(|&k| mine(k)).collect(),
                ..w.clone()
            }
        })
        .collect()
}

/// The ports of a worker of the handle's host that has neighbours on other
/// hosts.
pub struct MixedWorker {
    ice: Iceoryx2Worker,
    /// None for a worker of the handle's host all of whose neighbours are
    /// on it.
    zenoh: Option<ZenohWorker>,
    /// The handle is on another host: reports go over Zenoh.
    far: bool,
}

/// The handle's ports to the workers of its host and of the others.
pub struct MixedControl {
    ice: Iceoryx2Control,
    zenoh: ZenohControl,
    remote: Vec<bool>,
    part: Vec<usize>,
}

impl Transport for Mixed {
    type Worker = MixedWorker;
    type Control = MixedControl;

    fn worker_ports(&self, part: usize, pcus: &[Wiring]) -> TResult<MixedWorker> {
        let zenoh = if self.far || remote_neighbours(pcus, &self.remote) {
            let only = carried(pcus, |k| self.is_remote(k));
            Some(self.zenoh.worker_ports(part, &only)?)
        } else {
            None
        };
        Ok(MixedWorker {
            ice: self
                .ice
                .worker_ports(part, &carried(pcus, |k| !self.is_remote(k)))?,
            zenoh,
            far: self.far,
        })
    }

    fn control_ports(&self) -> TResult<MixedControl> {
        let remote = &self.remote;
        Ok(MixedControl {
            ice: self.ice.control_ports()?,
            zenoh: self
                .zenoh
                .control_with(self.zenoh.reports()?, |k| remote[k])?,
            remote: self.remote.clone(),
            part: self.part.clone(),
        })
    }

    fn cleanup(&self) -> TResult<()> {
        self.ice.cleanup()
    }
}

fn waited(e: std::io::Error) -> TransportError {
    TransportError::Zenoh {
        op: Op::Wait,
        key: "iceoryx2 and Zenoh".into(),
        message: e.to_string(),
    }
}

impl WorkerPorts for MixedWorker {
    fn send_up(&mut self, from: usize, msg: &Up) -> TResult<()> {
        // The half that does not carry this edge has no port for it.
        self.ice.send_up(from, msg)?;
        match &mut self.zenoh {
            Some(z) => z.send_up(from, msg),
            None => Ok(()),
        }
    }

    fn send_down(&mut self, from: usize, msg: &Down) -> TResult<()> {
        self.ice.send_down(from, msg)?;
        match &mut self.zenoh {
            Some(z) => z.send_down(from, msg),
            None => Ok(()),
        }
    }

    fn send_coupled(&mut self, from: usize, to: usize, hop: Hop, msg: &Coupled) -> TResult<()> {
        self.ice.send_coupled(from, to, hop, msg)?;
        match &mut self.zenoh {
            Some(z) => z.send_coupled(from, to, hop, msg),
            None => Ok(()),
        }
    }

    fn report(&mut self, report: &FromPcu) -> TResult<()> {
        match (&mut self.zenoh, self.far) {
            (Some(z), true) => z.report(report),
            _ => self.ice.report(report),
        }
    }

    fn wake_handle(&mut self) -> TResult<()> {
        match (&mut self.zenoh, self.far) {
            (Some(z), true) => z.wake_handle(),
            _ => self.ice.wake_handle(),
        }
    }

    fn flush(&mut self) -> TResult<()> {
        match (&mut self.zenoh, self.far) {
            (Some(z), true) => z.flush(),
            _ => self.ice.flush(),
        }
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<(usize, Inbound)>) -> TResult<()> {
        let Some(zenoh) = &mut self.zenoh else {
            return self.ice.wait(timeout, into);
        };
        wait_any(&[self.ice.fd(), zenoh.fd()], timeout).map_err(waited)?;
        let start = into.len();
        self.ice.collect(into)?;
        zenoh.collect(into)?;
        // Commands first, as over any transport.
        into[start..].sort_by_key(|(_, m)| !matches!(m, Inbound::Command(_)));
        Ok(())
    }
}

impl MixedControl {
    fn is_remote(&self, pcu: usize) -> bool {
        self.part
            .get(pcu)
            .and_then(|&k| self.remote.get(k))
            .copied()
            .unwrap_or(false)
    }
}

impl ControlPorts for MixedControl {
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        if self.is_remote(pcu) {
            self.zenoh.command(pcu, cmd)
        } else {
            self.ice.command(pcu, cmd)
        }
    }

    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        if self.is_remote(pcu) {
            self.zenoh.post(pcu, cmd)
        } else {
            self.ice.post(pcu, cmd)
        }
    }

    fn wake(&mut self, pcu: usize) -> TResult<()> {
        if self.is_remote(pcu) {
            self.zenoh.wake(pcu)
        } else {
            self.ice.wake(pcu)
        }
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<FromPcu>) -> TResult<()> {
        wait_any(&[self.ice.fd(), self.zenoh.fd()], timeout).map_err(waited)?;
        self.ice.collect(into)?;
        self.zenoh.wait(Duration::ZERO, into)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_half_sees_only_its_own_edges_between_workers() {
        // PCU 1 in part 0 (this host); its parent in part 1 (another host),
        // its children in parts 2 (this host) and 0.
        let w = Wiring {
            pcu: 1,
            parent: Some(0),
            children: vec![2, 3],
            port_in_parent: 0,
            part: 0,
            parent_part: Some(1),
            child_parts: vec![2, 0],
            path: Default::default(),
            levels: 1,
        };
        let remote = [false, true, false];
        let pcus = std::slice::from_ref(&w);
        assert!(remote_neighbours(pcus, &remote));
        assert!(!remote_neighbours(pcus, &[false, false, false]));
        let ice = carried(pcus, |k| !remote[k]);
        assert_eq!(
            (ice[0].parent_part, &ice[0].child_parts),
            (Some(0), &vec![2, 0])
        );
        assert!(!ice[0].remote_parent() && ice[0].remote_children());
        let zenoh = carried(pcus, |k| remote[k]);
        assert_eq!(
            (zenoh[0].parent_part, &zenoh[0].child_parts),
            (Some(1), &vec![0, 0])
        );
        assert!(zenoh[0].remote_parent() && !zenoh[0].remote_children());
        // Everything else is the PCU's own.
        assert_eq!((ice[0].pcu, &ice[0].children), (w.pcu, &w.children));
    }
}
