//! # dpik-model: the robot, as dpik models it
//!
//! The structure and its URDF import ([`Structure`]), the PCU network it
//! makes ([`Network`]: one PCU per movable joint, a Y node where a link has
//! several child joints, the root), module files ([`modules`]: read, write,
//! split a URDF into modules, assemble modules into a robot), tasks as a
//! user names them ([`TaskSpec`]), per-joint damping ([`Damping`]), the
//! coupled paths of relative tasks ([`coupling`]) and the centralized
//! reference solver every executor is held to ([`oracle`]). No transport,
//! no thread: what is true of a robot whatever runs it.
//!
//! Twists are **angular-first** `[ω; v]` everywhere (rad/s, m/s), world axes
//! = the root link's frame.
#![warn(missing_docs)]

pub mod coupling;
mod damping;
mod error;
pub mod modules;
pub mod oracle;
pub mod structure;
pub mod tasks;
pub mod xml;

pub use damping::Damping;
pub use error::{Error, Result};
pub use structure::{check_positions, Network, PcuKind, PcuNode, Structure};
pub use tasks::TaskSpec;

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
