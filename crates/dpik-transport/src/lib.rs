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
mod poll;
pub mod zenoh;

mod error;
mod ports;

pub use error::{Malformed, Op, TResult, TransportError};
pub use ports::{ControlPorts, Hop, Inbound, PathRole, Sizes, Transport, Wiring, WorkerPorts};
