//! The transport boundary: a PCU's ports as the structure builder wired
//! them, what reaches a PCU, and what a transport makes for the workers and
//! the handle.

use crate::error::TResult;
use dpik_core::{Command, Coupled, Down, FromPcu, Up};
use std::time::Duration;

/// A PCU's ports, as the structure builder wired them, and the parts
/// (workers) its neighbours run in.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Wiring {
    /// The PCU's index in the network.
    pub pcu: usize,
    /// Its upstream neighbour.
    pub parent: Option<usize>,
    /// Its downstream neighbours, in port order.
    pub children: Vec<usize>,
    /// Which of the parent's ports this PCU is.
    pub port_in_parent: usize,
    /// The part (worker) this PCU runs in.
    pub part: usize,
    /// The parent's part.
    pub parent_part: Option<usize>,
    /// Each child's part, in port order.
    pub child_parts: Vec<usize>,
    /// Its part in a relative task's coupled paths, whose edges carry
    /// [`Coupled`] messages besides (or instead of) the 6-dim ones.
    #[serde(default)]
    pub path: PathRole,
    /// The network's priority levels (ALGORITHM.md §10): how many costs its
    /// up and coupled messages carry on the wire.
    #[serde(default = "one_level")]
    pub levels: usize,
}

fn one_level() -> usize {
    1
}

/// A PCU's part in a relative task's coupled paths (ALGORITHM.md §9), as the
/// builder found them: which of its edges carry [`Coupled`] messages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PathRole {
    /// On no coupled path.
    #[default]
    Plain,
    /// On the a-path (`b` false: from `a` up to below the common ancestor)
    /// or the b-path; `child`: the port of the on-path child (`None` at `a`
    /// or `b` itself). Its up message to the parent is coupled.
    Path {
        /// On the b-path.
        b: bool,
        /// The on-path child's port.
        child: Option<usize>,
    },
    /// The common ancestor `c`: the ports of the a-path's and the b-path's
    /// first PCUs (`None` where `c` is `a`, or `b`).
    Meet {
        /// The a-path's port.
        a: Option<usize>,
        /// The b-path's port.
        b: Option<usize>,
    },
}

impl PathRole {
    /// Its edge to the parent carries coupled messages.
    pub fn coupled_parent(&self) -> bool {
        matches!(self, PathRole::Path { .. })
    }

    /// The ports of the children its coupled messages go to and come from.
    pub fn coupled_ports(&self) -> impl Iterator<Item = usize> {
        let (x, y) = match *self {
            PathRole::Plain => (None, None),
            PathRole::Path { child, .. } => (child, None),
            PathRole::Meet { a, b } => (a, b),
        };
        x.into_iter().chain(y)
    }

    /// Child port `port` exchanges coupled messages with it.
    pub fn is_coupled_port(&self, port: usize) -> bool {
        self.coupled_ports().any(|p| p == port)
    }
}

/// Which way a [`Coupled`] message goes on its edge (ALGORITHM.md §9).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Hop {
    /// Up a coupled path, to the parent (steps 1 and 3).
    Up,
    /// Down the b-path before its up pass: the coupling pass (step 2).
    Coupling,
    /// Down either path with the down message: the other end's twist
    /// (step 4).
    Side,
}

impl Hop {
    /// Its number on the wire.
    pub fn code(self) -> u32 {
        match self {
            Hop::Up => 0,
            Hop::Coupling => 1,
            Hop::Side => 2,
        }
    }

    /// The hop of a number on the wire.
    pub fn of_code(code: u32) -> Option<Hop> {
        match code {
            0 => Some(Hop::Up),
            1 => Some(Hop::Coupling),
            2 => Some(Hop::Side),
            _ => None,
        }
    }
}

impl Wiring {
    /// How many parts the PCUs of `wirings` run in.
    pub fn parts(wirings: &[Wiring]) -> usize {
        wirings.iter().map(|w| w.part + 1).max().unwrap_or(0)
    }

    /// The parent runs in another part.
    pub fn remote_parent(&self) -> bool {
        self.parent_part.is_some_and(|p| p != self.part)
    }

    /// Some child runs in another part.
    pub fn remote_children(&self) -> bool {
        self.child_parts.iter().any(|&p| p != self.part)
    }

    /// The neighbour PCU `to`'s part, if it is one (parent or child).
    pub fn part_of(&self, to: usize) -> Option<usize> {
        if self.parent == Some(to) {
            return self.parent_part;
        }
        let port = self.children.iter().position(|&c| c == to)?;
        self.child_parts.get(port).copied()
    }

    /// The edges of its coupled messages: each neighbour it sends them to
    /// (the parent, the on-path children), with that neighbour's part.
    pub fn coupled_edges(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let parent = match (self.path.coupled_parent(), self.parent, self.parent_part) {
            (true, Some(p), Some(k)) => Some((p, k)),
            _ => None,
        };
        let children = self
            .path
            .coupled_ports()
            .filter_map(|port| Some((*self.children.get(port)?, *self.child_parts.get(port)?)));
        parent.into_iter().chain(children)
    }
}

/// How large the services of one network's transport are: the numbers every
/// worker must agree on to open the same services, none of them a fact about
/// the structure beyond its size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Sizes {
    /// PCUs in the network (the range of PCU indices).
    pub pcus: usize,
    /// Parts (workers).
    pub parts: usize,
    /// PCUs in the largest part.
    pub largest_part: usize,
    /// The most parts any one part talks to.
    pub neighbours: usize,
    /// The network's priority levels (the costs its messages carry).
    #[serde(default = "one_level")]
    pub levels: usize,
}

impl Sizes {
    /// The sizes of `wirings`' network.
    pub fn of(wirings: &[Wiring]) -> Sizes {
        let parts = Wiring::parts(wirings);
        let mut size = vec![0usize; parts];
        let mut talks: Vec<std::collections::BTreeSet<usize>> = vec![Default::default(); parts];
        for w in wirings {
            size[w.part] += 1;
            for &p in w.parent_part.iter().chain(&w.child_parts) {
                if p != w.part {
                    talks[w.part].insert(p);
                }
            }
        }
        Sizes {
            pcus: wirings.len(),
            parts,
            largest_part: size.into_iter().max().unwrap_or(0),
            neighbours: talks.iter().map(|t| t.len()).max().unwrap_or(0),
            levels: wirings.iter().map(|w| w.levels).max().unwrap_or(1),
        }
    }
}

/// What reaches a PCU.
// The up message (its costs for up to MAX_LEVELS levels inline) is the
// largest and the most common variant: boxing it would allocate for every
// message of a tick.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Inbound {
    /// From downstream port `port`.
    Up {
        /// The port.
        port: usize,
        /// The message.
        msg: Up,
    },
    /// From the upstream port.
    Down(Down),
    /// A relative task's coupled message from the neighbour PCU `from`
    /// (boxed: 2 KB, on the coupled paths only).
    Coupled {
        /// The PCU that sent it.
        from: usize,
        /// Which way it goes.
        hop: Hop,
        /// The message.
        msg: Box<Coupled>,
    },
    /// From the handle (boxed: a command may carry a whole trajectory,
    /// the messages of a tick are small).
    Command(Box<Command>),
}

/// A transport: makes the ports of each worker (inside the worker's own
/// thread, since shared-memory ports may not move between threads) and of
/// the handle.
pub trait Transport: Send + Sync + 'static {
    /// One worker's ports.
    type Worker: WorkerPorts;
    /// The handle's ports.
    type Control: ControlPorts;
    /// Creates the ports of the worker of part `part`, which runs the PCUs
    /// of `pcus` (their wirings). Called in that worker's thread.
    fn worker_ports(&self, part: usize, pcus: &[Wiring]) -> TResult<Self::Worker>;
    /// Creates the handle's ports to every worker. Called in the handle's
    /// thread.
    fn control_ports(&self) -> TResult<Self::Control>;
    /// Removes every resource this transport left (files, shared memory),
    /// once all ports are dropped.
    fn cleanup(&self) -> TResult<()>;
}

/// What a worker does with its ports: the messages of its PCUs whose
/// neighbours run in other parts (inside a part, the worker hands them over
/// itself).
pub trait WorkerPorts {
    /// PCU `from`'s up message, to its parent in another part.
    fn send_up(&mut self, from: usize, msg: &Up) -> TResult<()>;
    /// PCU `from`'s down message, to its children in other parts.
    fn send_down(&mut self, from: usize, msg: &Down) -> TResult<()>;
    /// PCU `from`'s coupled message, to its neighbour `to` in another part.
    fn send_coupled(&mut self, from: usize, to: usize, hop: Hop, msg: &Coupled) -> TResult<()>;
    /// A report to the handle, without waking it.
    fn report(&mut self, report: &FromPcu) -> TResult<()>;
    /// Wakes the handle (the handle needs waking only by the last reports
    /// of a tick: the tips', since every PCU reports before it passes the
    /// down message on).
    fn wake_handle(&mut self) -> TResult<()>;
    /// Sends what `report` kept back, at the end of each of the worker's
    /// rounds (a transport that batches its reports).
    fn flush(&mut self) -> TResult<()> {
        Ok(())
    }
    /// Blocks until something arrives or `timeout` passes; appends what
    /// arrived, each with the PCU it is for, commands first. A zero
    /// `timeout` only takes what is there.
    fn wait(&mut self, timeout: Duration, into: &mut Vec<(usize, Inbound)>) -> TResult<()>;
}

/// What the handle does with its ports.
pub trait ControlPorts {
    /// To PCU `pcu`, waking its worker.
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()>;
    /// To PCU `pcu`, without waking its worker: the worker takes the command
    /// with whatever wakes it next, before that. Saves a wake-up where one is
    /// coming anyway.
    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()>;
    /// Wakes the worker of PCU `pcu` (to take what was posted).
    fn wake(&mut self, pcu: usize) -> TResult<()>;
    /// Blocks until reports arrive or `timeout` passes; appends them. A
    /// zero `timeout` only takes what is there.
    fn wait(&mut self, timeout: Duration, into: &mut Vec<FromPcu>) -> TResult<()>;
}
