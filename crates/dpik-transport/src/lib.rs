//! # dpik-transport: how the PCUs' messages move
//!
//! The transport boundary of dpik: a PCU's ports as the structure builder
//! wired them ([`Wiring`]), what reaches a PCU ([`Inbound`]), the traits a
//! transport implements for the workers and the handle ([`Transport`],
//! [`WorkerPorts`], [`ControlPorts`]), and the transports. The actor code
//! does not know which transport it runs on; a transport knows the messages
//! of `dpik-core` and nothing of the robot.
//!
//! - [`iceoryx2`]: inter-process shared-memory services (the default).
//! - [`inproc`]: plain in-process channels, the baseline that shows what
//!   shared memory costs.
//! - [`zenoh`]: Zenoh between hosts; every key expression is built in
//!   [`keys`].
//! - [`mixed`]: iceoryx2 between the workers of the handle's host, Zenoh to
//!   those on other hosts (a placement file that names both).
#![warn(missing_docs)]

pub mod iceoryx2;
pub mod inproc;
pub mod keys;
pub mod mixed;
pub mod poll;
pub mod zenoh;

use dpik_core::{Command, Coupled, DecodeError, Down, FromPcu, Up};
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
        }
    }
}

/// What reaches a PCU.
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

/// A transport failure: what failed, on which service or PCU, and the
/// underlying error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {op} on '{service}': {source}")]
    Iceoryx2 {
        /// What was done.
        op: Op,
        /// The service (or node) it was done on.
        service: String,
        /// iceoryx2's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A Zenoh call failed.
    #[error("zenoh: {op} on '{key}': {message}")]
    Zenoh {
        /// What was done.
        op: Op,
        /// The key expression (or endpoints) it was done on.
        key: String,
        /// Zenoh's error.
        message: String,
    },
    /// Bytes that came on `service` (an iceoryx2 service, a Zenoh key) are
    /// no message.
    #[error("malformed message on '{service}': {reason}")]
    Decode {
        /// The service or key.
        service: String,
        /// What is wrong with them.
        reason: Malformed,
    },
    /// The transport's folder could not be made.
    #[error("cannot create '{}': {source}", path.display())]
    Io {
        /// The folder.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The other end of an in-process channel is gone (or its lock was
    /// poisoned by a panic).
    #[error("in-process transport: the other end of the {what}{} is gone", pcu.map(|p| format!(" of PCU {p}")).unwrap_or_default())]
    Disconnected {
        /// Which channel ("inbox", "report queue", …).
        what: &'static str,
        /// Whose, where it belongs to one PCU.
        pcu: Option<usize>,
    },
    /// A worker's ports were asked for twice.
    #[error("the ports of worker {part} were made twice")]
    PortsTaken {
        /// The worker's part.
        part: usize,
    },
    /// The runtime was closed.
    #[error("the runtime is closed")]
    Closed,
}

/// What a transport did when it failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Op {
    /// Made an iceoryx2 node.
    CreateNode,
    /// Set the iceoryx2 prefix of a runtime's files.
    SetPrefix,
    /// Set the iceoryx2 root path of a runtime's files.
    SetRootPath,
    /// Named an iceoryx2 service.
    NameService,
    /// Opened or created an iceoryx2 service.
    OpenService,
    /// Made a publisher.
    CreatePublisher,
    /// Made a subscriber.
    CreateSubscriber,
    /// Made an iceoryx2 notifier.
    CreateNotifier,
    /// Made an iceoryx2 listener.
    CreateListener,
    /// Sent a message.
    Send,
    /// Took what arrived.
    Receive,
    /// Woke a listener.
    Notify,
    /// Waited for what arrives.
    Wait,
    /// Made an eventfd to be woken by.
    MakeEventfd,
    /// Configured a Zenoh session.
    Configure,
    /// Opened a Zenoh session.
    OpenSession,
    /// Declared a Zenoh publisher.
    DeclarePublisher,
    /// Declared a Zenoh subscriber.
    DeclareSubscriber,
    /// Declared a Zenoh queryable.
    DeclareQueryable,
    /// Declared a Zenoh liveliness token.
    DeclareLivelinessToken,
    /// Declared a Zenoh liveliness subscriber.
    DeclareLivelinessSubscriber,
    /// Asked for the liveliness tokens of a key expression.
    LivelinessGet,
    /// Sent a Zenoh query.
    Get,
    /// Put a Zenoh sample.
    Put,
    /// Asked a publisher whether a subscriber matches.
    MatchingStatus,
    /// Waited for a subscriber to match.
    WaitForSubscriber,
    /// Sent a command to a PCU.
    Command,
}

impl std::fmt::Display for Op {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Op::CreateNode => "create node",
            Op::SetPrefix => "set prefix",
            Op::SetRootPath => "set root path",
            Op::NameService => "name service",
            Op::OpenService => "open or create service",
            Op::CreatePublisher => "create publisher",
            Op::CreateSubscriber => "create subscriber",
            Op::CreateNotifier => "create notifier",
            Op::CreateListener => "create listener",
            Op::Send => "send",
            Op::Receive => "receive",
            Op::Notify => "notify",
            Op::Wait => "wait",
            Op::MakeEventfd => "make an eventfd",
            Op::Configure => "configure",
            Op::OpenSession => "open session",
            Op::DeclarePublisher => "declare publisher",
            Op::DeclareSubscriber => "declare subscriber",
            Op::DeclareQueryable => "declare queryable",
            Op::DeclareLivelinessToken => "declare liveliness token",
            Op::DeclareLivelinessSubscriber => "declare liveliness subscriber",
            Op::LivelinessGet => "liveliness get",
            Op::Get => "get",
            Op::Put => "put",
            Op::MatchingStatus => "matching status",
            Op::WaitForSubscriber => "wait for a subscriber",
            Op::Command => "command",
        })
    }
}

/// Why bytes that came over a transport are no message.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Malformed {
    /// Their framing is wrong (what, with the length).
    Frame(String),
    /// A frame whose content is not a message of its kind (a command, a
    /// report, an up message whose cost is in no form).
    Content(DecodeError),
}

impl std::fmt::Display for Malformed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Malformed::Frame(what) => f.write_str(what),
            Malformed::Content(e) => e.fmt(f),
        }
    }
}

/// Context for an iceoryx2 result: `.on(Op::Send, &service)?`.
pub(crate) trait On<T> {
    /// The error, as a [`TransportError::Iceoryx2`] saying what was done on
    /// which service.
    fn on(self, op: Op, service: &str) -> TResult<T>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> On<T> for std::result::Result<T, E> {
    fn on(self, op: Op, service: &str) -> TResult<T> {
        self.map_err(|e| TransportError::Iceoryx2 {
            op,
            service: service.to_string(),
            source: Box::new(e),
        })
    }
}

/// Shorthand.
pub type TResult<T> = std::result::Result<T, TransportError>;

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
