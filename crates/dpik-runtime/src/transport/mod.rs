//! The transport boundary: how the PCU actors' messages move. The actor code
//! does not know which transport it runs on.
//!
//! - [`iceoryx2`]: inter-process shared-memory services (the default).
//! - [`inproc`]: plain in-process channels, the baseline that shows what
//!   shared memory costs.

pub mod iceoryx2;
pub mod inproc;

use dpik_core::message::control::DecodeError;
use dpik_core::{Command, Down, FromPcu, Up};
use std::time::Duration;

/// A PCU's ports, as the structure builder wired them.
#[derive(Clone, Debug)]
pub struct Wiring {
    /// The PCU's index in the network.
    pub pcu: usize,
    /// Its upstream neighbour.
    pub parent: Option<usize>,
    /// Its downstream neighbours, in port order.
    pub children: Vec<usize>,
    /// Which of the parent's ports this PCU is.
    pub port_in_parent: usize,
}

impl Wiring {
    /// The ports of every PCU of `network`, in network order.
    pub fn of(network: &crate::Network) -> Vec<Wiring> {
        let nodes = &network.nodes;
        nodes
            .iter()
            .enumerate()
            .map(|(i, node)| Wiring {
                pcu: i,
                parent: node.parent,
                children: node.children.clone(),
                port_in_parent: node.parent.map_or(0, |p| {
                    nodes[p].children.iter().position(|&c| c == i).unwrap_or(0)
                }),
            })
            .collect()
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
        /// What was done ("create publisher", "send up", "wait", …).
        op: &'static str,
        /// The service (or node) it was done on.
        service: String,
        /// iceoryx2's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A message on `service` did not decode.
    #[error("malformed message on '{service}': {source}")]
    Decode {
        /// The service.
        service: String,
        /// What is wrong with it.
        source: DecodeError,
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
    /// A PCU's ports were asked for twice.
    #[error("the ports of PCU {pcu} were made twice")]
    PortsTaken {
        /// The PCU.
        pcu: usize,
    },
    /// The runtime was closed.
    #[error("the runtime is closed")]
    Closed,
}

/// Context for an iceoryx2 result: `.on("send up", &service)?`.
pub(crate) trait On<T> {
    /// The error, as a [`TransportError::Iceoryx2`] saying what was done on
    /// which service.
    fn on(self, op: &'static str, service: &str) -> TResult<T>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> On<T> for std::result::Result<T, E> {
    fn on(self, op: &'static str, service: &str) -> TResult<T> {
        self.map_err(|e| TransportError::Iceoryx2 {
            op,
            service: service.to_string(),
            source: Box::new(e),
        })
    }
}

/// Shorthand.
pub type TResult<T> = std::result::Result<T, TransportError>;

/// A transport: makes the ports of each PCU (inside the PCU's own thread,
/// since shared-memory ports may not move between threads) and of the handle.
pub trait Transport: Send + Sync + 'static {
    /// One PCU's ports.
    type Pcu: PcuPorts;
    /// The handle's ports.
    type Control: ControlPorts;
    /// Creates the ports of the PCU of `wiring`. Called in that PCU's thread.
    fn pcu_ports(&self, wiring: &Wiring) -> TResult<Self::Pcu>;
    /// Creates the handle's ports to every PCU. Called in the handle's thread.
    fn control_ports(&self, pcus: usize) -> TResult<Self::Control>;
    /// Removes every resource this transport left (files, shared memory),
    /// once all ports are dropped.
    fn cleanup(&self) -> TResult<()>;
}

/// What a PCU actor does with its ports.
pub trait PcuPorts {
    /// To the parent.
    fn send_up(&mut self, msg: &Up) -> TResult<()>;
    /// To every child.
    fn send_down(&mut self, msg: &Down) -> TResult<()>;
    /// To the handle; `wake` also wakes it (the handle needs waking only by
    /// the last reports of a tick: the tips', since every PCU reports before
    /// it passes the down message on).
    fn report(&mut self, report: &FromPcu, wake: bool) -> TResult<()>;
    /// Blocks until something arrives or `timeout` passes; appends what
    /// arrived, commands first.
    fn wait(&mut self, timeout: Duration, into: &mut Vec<Inbound>) -> TResult<()>;
}

/// What the handle does with its ports.
pub trait ControlPorts {
    /// To PCU `pcu`.
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()>;
    /// To PCU `pcu`, without waking it: it takes the command with whatever
    /// wakes it next (a neighbour's message), before that message. Saves a
    /// wake-up where one is coming anyway.
    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()>;
    /// Blocks until reports arrive or `timeout` passes; appends them.
    fn wait(&mut self, timeout: Duration, into: &mut Vec<FromPcu>) -> TResult<()>;
}
