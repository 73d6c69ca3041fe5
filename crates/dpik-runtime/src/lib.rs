//! # dpik-runtime: dpik on std
//!
//! The structure model and URDF import ([`Structure`]), the PCU network
//! ([`Network`]), the sequential executor that runs one distributed tick
//! in-process with the very PCU code of `dpik-core` ([`Sequential`]), and the
//! centralized reference solver it is held to ([`oracle`]), and the actor
//! runtime ([`Runtime`]): one thread per PCU, messages over iceoryx2 shared
//! memory or in-process channels ([`transport`]).
//!
//! Twists are **angular-first** `[ω; v]` everywhere (rad/s, m/s), world axes
//! = the root link's frame.
#![warn(missing_docs)]

mod coupling;
mod error;
pub mod log;
pub mod modules;
pub mod motion;
pub mod oracle;
pub mod runtime;
mod sequential;
pub mod structure;
mod tasks;
pub mod transport;
mod units;
pub mod xml;

pub use error::{Error, Result};
pub use log::{EventKind, Recorded, Recorder, TaskLog, Telemetry, TickLog};
pub use motion::{ControlLoop, Drive, Goal, Reached, TaskOutcome, TickState, TrackError, Tracked};
pub use runtime::{Injection, Interrupt, Options, Parts, Placement, Runtime, Stats, TransportKind};
pub use sequential::{Sequential, TickReport, Traffic};
pub use structure::{Network, PcuKind, PcuNode, Structure};
pub use tasks::TaskSpec;
pub use units::Damping;

/// The URDF of the built-in default robot: a modular Y-shaped structure (a
/// 3-joint trunk, a Y node, two 6-joint arms, a hand on each).
pub const DEFAULT_ROBOT_URDF: &str = include_str!("../robots/dpik_y.urdf");

/// The text of the regular file at `path`. Anything else (a FIFO, a device,
/// a folder) is refused before it is opened: reading a FIFO would block until
/// someone writes it.
pub fn read_text(path: &std::path::Path) -> std::io::Result<String> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file",
        ));
    }
    std::fs::read_to_string(path)
}
