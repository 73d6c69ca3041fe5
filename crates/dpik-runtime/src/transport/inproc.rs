//! Plain in-process channels: one inbox per PCU, one for the handle.

use super::{ControlPorts, Inbound, PcuPorts, TResult, Transport, TransportError, Wiring};
use dpik_core::{Command, Down, FromPcu, Up};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// In-process channels (`std::sync::mpsc`).
pub struct InProcess {
    inboxes: Vec<Sender<Inbound>>,
    pending: Mutex<Vec<Option<Receiver<Inbound>>>>,
    posted: Vec<Posted>,
    reports: Arc<Reports>,
}

/// Commands posted to a PCU without waking it (`ControlPorts::post`).
type Posted = Arc<Mutex<Vec<Command>>>;

/// The handle's inbox: a queue that wakes the handle only when asked to.
#[derive(Default)]
pub struct Reports {
    queue: Mutex<Vec<FromPcu>>,
    ready: Condvar,
}

impl InProcess {
    /// Channels for a network of `pcus` PCUs.
    pub fn new(pcus: usize) -> InProcess {
        let (inboxes, rx): (Vec<_>, Vec<_>) = (0..pcus).map(|_| channel()).unzip();
        InProcess {
            inboxes,
            pending: Mutex::new(rx.into_iter().map(Some).collect()),
            posted: (0..pcus).map(|_| Posted::default()).collect(),
            reports: Arc::default(),
        }
    }
}

/// A PCU's end of the channels.
pub struct InProcessPcu {
    inbox: Receiver<Inbound>,
    posted: Posted,
    parent: Option<(Sender<Inbound>, usize)>,
    children: Vec<Sender<Inbound>>,
    reports: Arc<Reports>,
}

/// The handle's end.
pub struct InProcessControl {
    inboxes: Vec<Sender<Inbound>>,
    posted: Vec<Posted>,
    reports: Arc<Reports>,
}

/// The channel `what` lost its other end (or its lock, to a panic).
fn gone<T>(what: &'static str, pcu: Option<usize>) -> impl FnOnce(T) -> TransportError {
    move |_| TransportError::Disconnected { what, pcu }
}

impl Transport for InProcess {
    type Pcu = InProcessPcu;
    type Control = InProcessControl;

    fn pcu_ports(&self, w: &Wiring) -> TResult<InProcessPcu> {
        let inbox = self.pending.lock().map_err(gone("inbox list", None))?[w.pcu]
            .take()
            .ok_or(TransportError::PortsTaken { pcu: w.pcu })?;
        Ok(InProcessPcu {
            inbox,
            posted: self.posted[w.pcu].clone(),
            parent: w
                .parent
                .map(|p| (self.inboxes[p].clone(), w.port_in_parent)),
            children: w
                .children
                .iter()
                .map(|&c| self.inboxes[c].clone())
                .collect(),
            reports: self.reports.clone(),
        })
    }

    fn control_ports(&self, _pcus: usize) -> TResult<InProcessControl> {
        Ok(InProcessControl {
            inboxes: self.inboxes.clone(),
            posted: self.posted.clone(),
            reports: self.reports.clone(),
        })
    }

    fn cleanup(&self) -> TResult<()> {
        Ok(())
    }
}

impl PcuPorts for InProcessPcu {
    fn send_up(&mut self, msg: &Up) -> TResult<()> {
        if let Some((p, port)) = &self.parent {
            p.send(Inbound::Up {
                port: *port,
                msg: *msg,
            })
            .map_err(gone("inbox of the parent", None))?;
        }
        Ok(())
    }

    fn send_down(&mut self, msg: &Down) -> TResult<()> {
        for c in &self.children {
            c.send(Inbound::Down(*msg))
                .map_err(gone("inbox of a child", None))?;
        }
        Ok(())
    }

    fn report(&mut self, report: &FromPcu, wake: bool) -> TResult<()> {
        self.reports
            .queue
            .lock()
            .map_err(gone("report queue", None))?
            .push(*report);
        if wake {
            self.reports.ready.notify_one();
        }
        Ok(())
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<Inbound>) -> TResult<()> {
        match self.inbox.recv_timeout(timeout) {
            Ok(m) => into.push(m),
            Err(RecvTimeoutError::Timeout) => return Ok(()),
            Err(RecvTimeoutError::Disconnected) => return Err(gone("own inbox", None)(())),
        }
        into.extend(self.inbox.try_iter());
        let posted =
            std::mem::take(&mut *self.posted.lock().map_err(gone("posted commands", None))?);
        into.extend(posted.into_iter().map(|c| Inbound::Command(Box::new(c))));
        // Commands first, as over any transport.
        into.sort_by_key(|m| !matches!(m, Inbound::Command(_)));
        Ok(())
    }
}

impl ControlPorts for InProcessControl {
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        self.inboxes[pcu]
            .send(Inbound::Command(Box::new(*cmd)))
            .map_err(gone("inbox", Some(pcu)))
    }

    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        self.posted[pcu]
            .lock()
            .map_err(gone("posted commands", Some(pcu)))?
            .push(*cmd);
        Ok(())
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<FromPcu>) -> TResult<()> {
        let mut q = self
            .reports
            .queue
            .lock()
            .map_err(gone("report queue", None))?;
        if q.is_empty() {
            q = self
                .reports
                .ready
                .wait_timeout(q, timeout)
                .map_err(gone("report queue", None))?
                .0;
        }
        into.append(&mut q);
        Ok(())
    }
}
