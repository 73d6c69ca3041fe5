//! Plain in-process channels: one inbox per worker, one for the handle.

use crate::error::{TResult, TransportError};
use crate::ports::{ControlPorts, Hop, Inbound, Transport, Wiring, WorkerPorts};
use dpik_core::{Command, Coupled, Down, FromPcu, Up};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// What a worker's inbox carries: a message and the PCU it is for.
type Letter = (usize, Inbound);

/// In-process channels (`std::sync::mpsc`).
pub struct InProcess {
    wirings: Vec<Wiring>,
    inboxes: Vec<Sender<Letter>>,
    pending: Mutex<Vec<Option<Receiver<Letter>>>>,
    posted: Vec<Posted>,
    reports: Arc<Reports>,
}

/// Commands posted to a worker without waking it (`ControlPorts::post`).
type Posted = Arc<Mutex<Vec<(usize, Command)>>>;

/// The handle's inbox: a queue that wakes the handle only when asked to.
#[derive(Default)]
pub struct Reports {
    queue: Mutex<Vec<FromPcu>>,
    ready: Condvar,
}

impl InProcess {
    /// Channels for the network of `wirings`.
    pub fn new(wirings: &[Wiring]) -> InProcess {
        let parts = Wiring::parts(wirings);
        let (inboxes, rx): (Vec<_>, Vec<_>) = (0..parts).map(|_| channel()).unzip();
        InProcess {
            wirings: wirings.to_vec(),
            inboxes,
            pending: Mutex::new(rx.into_iter().map(Some).collect()),
            posted: (0..parts).map(|_| Posted::default()).collect(),
            reports: Arc::default(),
        }
    }
}

/// A worker's end of the channels.
pub struct InProcessWorker {
    wirings: Vec<Wiring>,
    inbox: Receiver<Letter>,
    posted: Posted,
    inboxes: Vec<Sender<Letter>>,
    reports: Arc<Reports>,
}

/// The handle's end.
pub struct InProcessControl {
    part: Vec<usize>,
    inboxes: Vec<Sender<Letter>>,
    posted: Vec<Posted>,
    reports: Arc<Reports>,
}

/// The channel `what` lost its other end (or its lock, to a panic).
fn gone<T>(what: &'static str, pcu: Option<usize>) -> impl FnOnce(T) -> TransportError {
    move |_| TransportError::Disconnected { what, pcu }
}

impl Transport for InProcess {
    type Worker = InProcessWorker;
    type Control = InProcessControl;

    fn worker_ports(&self, part: usize, _pcus: &[Wiring]) -> TResult<InProcessWorker> {
        let inbox = self.pending.lock().map_err(gone("inbox list", None))?[part]
            .take()
            .ok_or(TransportError::PortsTaken { part })?;
        Ok(InProcessWorker {
            wirings: self.wirings.clone(),
            inbox,
            posted: self.posted[part].clone(),
            inboxes: self.inboxes.clone(),
            reports: self.reports.clone(),
        })
    }

    fn control_ports(&self) -> TResult<InProcessControl> {
        Ok(InProcessControl {
            part: self.wirings.iter().map(|w| w.part).collect(),
            inboxes: self.inboxes.clone(),
            posted: self.posted.clone(),
            reports: self.reports.clone(),
        })
    }

    fn cleanup(&self) -> TResult<()> {
        Ok(())
    }
}

impl WorkerPorts for InProcessWorker {
    fn send_up(&mut self, from: usize, msg: &Up) -> TResult<()> {
        let w = &self.wirings[from];
        if let (Some(p), Some(part)) = (w.parent, w.parent_part) {
            let up = Inbound::Up {
                port: w.port_in_parent,
                msg: *msg,
            };
            self.inboxes[part]
                .send((p, up))
                .map_err(gone("inbox of the parent", Some(p)))?;
        }
        Ok(())
    }

    fn send_down(&mut self, from: usize, msg: &Down) -> TResult<()> {
        let w = &self.wirings[from];
        for (&c, &part) in w.children.iter().zip(&w.child_parts) {
            if part != w.part {
                self.inboxes[part]
                    .send((c, Inbound::Down(*msg)))
                    .map_err(gone("inbox of a child", Some(c)))?;
            }
        }
        Ok(())
    }

    fn send_coupled(&mut self, from: usize, to: usize, hop: Hop, msg: &Coupled) -> TResult<()> {
        if let Some(part) = self.wirings[from].part_of(to) {
            let msg = Box::new(*msg);
            self.inboxes[part]
                .send((to, Inbound::Coupled { from, hop, msg }))
                .map_err(gone("inbox of a neighbour", Some(to)))?;
        }
        Ok(())
    }

    fn report(&mut self, report: &FromPcu) -> TResult<()> {
        self.reports
            .queue
            .lock()
            .map_err(gone("report queue", None))?
            .push(*report);
        Ok(())
    }

    fn wake_handle(&mut self) -> TResult<()> {
        self.reports.ready.notify_one();
        Ok(())
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<Letter>) -> TResult<()> {
        let start = into.len();
        match self.inbox.recv_timeout(timeout) {
            Ok(m) => into.push(m),
            Err(RecvTimeoutError::Timeout) => return Ok(()),
            Err(RecvTimeoutError::Disconnected) => return Err(gone("own inbox", None)(())),
        }
        into.extend(self.inbox.try_iter());
        let posted =
            std::mem::take(&mut *self.posted.lock().map_err(gone("posted commands", None))?);
        into.extend(
            posted
                .into_iter()
                .map(|(p, c)| (p, Inbound::Command(Box::new(c)))),
        );
        // Commands first, as over any transport.
        into[start..].sort_by_key(|(_, m)| !matches!(m, Inbound::Command(_)));
        Ok(())
    }
}

impl ControlPorts for InProcessControl {
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        self.inboxes[self.part[pcu]]
            .send((pcu, Inbound::Command(Box::new(*cmd))))
            .map_err(gone("inbox", Some(pcu)))
    }

    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        self.posted[self.part[pcu]]
            .lock()
            .map_err(gone("posted commands", Some(pcu)))?
            .push((pcu, *cmd));
        Ok(())
    }

    fn wake(&mut self, pcu: usize) -> TResult<()> {
        // What was posted goes into the inbox, which wakes the worker.
        let part = self.part[pcu];
        let posted = std::mem::take(
            &mut *self.posted[part]
                .lock()
                .map_err(gone("posted commands", Some(pcu)))?,
        );
        for (p, c) in posted {
            self.inboxes[part]
                .send((p, Inbound::Command(Box::new(c))))
                .map_err(gone("inbox", Some(p)))?;
        }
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
