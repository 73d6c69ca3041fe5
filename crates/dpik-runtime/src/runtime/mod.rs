//! The actor runtime: one actor per PCU (joint PCUs, Y nodes, the root), each
//! seeing only its own parameters, exchanging the fixed-size `Up` and `Down`
//! messages. A [`Placement`] puts the actors on worker threads, each running
//! a connected part of the structure: inside a worker the messages are
//! handed over in memory, between workers they take a
//! [`Transport`](dpik_transport) — iceoryx2 shared memory by default,
//! in-process channels as the baseline. Every tick runs the very PCU code of
//! `dpik-core` on the very messages of the [`Sequential`](crate::Sequential)
//! executor, so its results are the same, bit for bit, on every placement.

mod actor;
mod blame;
mod deploy;
pub mod discovery;
mod handle;
mod hosts;
mod latency;
pub mod modular;
mod options;
mod placement;
mod process;
mod spawn;
mod stats;
mod worker;

pub use dpik_core::Injection;
pub use handle::Runtime;
pub use hosts::{serve, HostPlan, HostWorker, Site};
pub use options::{Interrupt, Options, TransportKind};
pub use placement::{Parts, Placement};
pub use process::{check_worker_part, worker_main};
pub use stats::Stats;
