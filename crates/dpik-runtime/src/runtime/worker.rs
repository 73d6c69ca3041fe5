//! A worker: one thread that runs the actors of one connected part of the
//! network. A message between two PCUs of the part is handed over in memory,
//! in the order it was sent; a message to a PCU of another part takes the
//! transport. The actors do not know which.

use super::actor::{Actor, Outbox};
use dpik_core::{Command, Coupled, Down, FromPcu, Up};
use dpik_transport::{Hop, Inbound, TResult, Wiring, WorkerPorts};
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long an idle worker sleeps between looks at its ports.
const IDLE: Duration = Duration::from_millis(200);

pub(crate) struct Worker<P: WorkerPorts> {
    part: usize,
    actors: Vec<Actor>,
    /// PCU index → index in `actors`.
    local: HashMap<usize, usize>,
    ports: P,
    deadline: Duration,
    /// Set when the runtime could not start: return at the next wake-up.
    stop: Arc<AtomicBool>,
    /// Messages between the part's own PCUs, not yet taken.
    queue: VecDeque<(usize, Inbound)>,
    /// The earliest start of a tick under way in one of the actors (possibly
    /// of one that finished since): the deadlines are looked at once it is
    /// a deadline old.
    armed: Option<Instant>,
}

/// The outbox of one worker's actors: neighbours in the part get the message
/// through the worker's queue, the others through the transport.
struct Route<'a, P: WorkerPorts> {
    part: usize,
    ports: &'a mut P,
    queue: &'a mut VecDeque<(usize, Inbound)>,
    wake: &'a mut bool,
}

impl<P: WorkerPorts> Outbox for Route<'_, P> {
    fn up(&mut self, from: &Wiring, msg: &Up) -> TResult<()> {
        match (from.parent, from.parent_part) {
            (Some(p), Some(part)) if part == self.part => {
                let port = from.port_in_parent;
                self.queue.push_back((p, Inbound::Up { port, msg: *msg }));
                Ok(())
            }
            (Some(_), _) => self.ports.send_up(from.pcu, msg),
            _ => Ok(()),
        }
    }

    fn down(&mut self, from: &Wiring, msg: &Down) -> TResult<()> {
        for (&c, &part) in from.children.iter().zip(&from.child_parts) {
            if part == self.part {
                self.queue.push_back((c, Inbound::Down(*msg)));
            }
        }
        if from.remote_children() {
            self.ports.send_down(from.pcu, msg)?;
        }
        Ok(())
    }

    fn coupled(&mut self, from: &Wiring, to: usize, hop: Hop, msg: &Coupled) -> TResult<()> {
        match from.part_of(to) {
            Some(part) if part == self.part => {
                let msg = Box::new(*msg);
                let from = from.pcu;
                self.queue
                    .push_back((to, Inbound::Coupled { from, hop, msg }));
                Ok(())
            }
            Some(_) => self.ports.send_coupled(from.pcu, to, hop, msg),
            None => Ok(()),
        }
    }

    fn report(&mut self, report: &FromPcu, wake: bool) -> TResult<()> {
        *self.wake |= wake;
        self.ports.report(report)
    }
}

impl<P: WorkerPorts> Worker<P> {
    pub fn new(
        part: usize,
        actors: Vec<Actor>,
        ports: P,
        deadline: Duration,
        stop: Arc<AtomicBool>,
    ) -> Worker<P> {
        let local = actors
            .iter()
            .enumerate()
            .map(|(k, a)| (a.wiring.pcu, k))
            .collect();
        Worker {
            part,
            actors,
            local,
            ports,
            deadline,
            stop,
            queue: VecDeque::new(),
            armed: None,
        }
    }

    /// Runs until a shutdown command (to any of its PCUs).
    pub fn run(&mut self) -> TResult<()> {
        let mut inbox = Vec::with_capacity(8);
        loop {
            inbox.clear();
            let timeout = match self.armed {
                Some(t) => self.deadline.saturating_sub(t.elapsed()),
                None => IDLE,
            };
            self.ports.wait(timeout, &mut inbox)?;
            if self.stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            let mut wake = false;
            for (pcu, m) in inbox.drain(..) {
                if matches!(&m, Inbound::Command(c) if **c == Command::Shutdown) {
                    return Ok(());
                }
                self.queue.push_back((pcu, m));
                self.drain(&mut wake)?;
            }
            if self.armed.is_some_and(|t| t.elapsed() >= self.deadline) {
                self.check_deadlines(&mut wake)?;
            }
            self.ports.flush()?;
            if wake {
                self.ports.wake_handle()?;
            }
        }
    }

    /// Takes every queued message, and what taking them queues.
    fn drain(&mut self, wake: &mut bool) -> TResult<()> {
        while let Some((pcu, m)) = self.queue.pop_front() {
            let Some(&k) = self.local.get(&pcu) else {
                continue;
            };
            let mut out = Route {
                part: self.part,
                ports: &mut self.ports,
                queue: &mut self.queue,
                wake,
            };
            let actor = &mut self.actors[k];
            let taken =
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| actor.take(m, &mut out)));
            match taken {
                Ok(r) => r?,
                Err(_) => {
                    let status = actor.panicked();
                    actor.fail(status, &mut out)?;
                }
            }
            if self.armed.is_none() {
                self.armed = actor.since();
            }
        }
        Ok(())
    }

    /// Times out every actor whose neighbour is overdue; re-arms with the
    /// earliest tick still under way.
    fn check_deadlines(&mut self, wake: &mut bool) -> TResult<()> {
        let now = Instant::now();
        for actor in &mut self.actors {
            let mut out = Route {
                part: self.part,
                ports: &mut self.ports,
                queue: &mut self.queue,
                wake,
            };
            actor.check_deadline(now, &mut out)?;
        }
        // A fault passed to a neighbour in the part is taken now.
        self.drain(wake)?;
        self.armed = self.actors.iter().filter_map(Actor::since).min();
        Ok(())
    }
}
