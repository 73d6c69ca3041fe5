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

pub mod collision;
pub mod coupling;
mod damping;
mod error;
pub mod modules;
pub mod oracle;
pub mod qp;
pub mod structure;
pub mod tasks;
pub mod xml;

pub use damping::Damping;
pub use error::{Error, Result};
pub use structure::DEFAULT_ROBOT_URDF;
pub use structure::{check_positions, Network, PcuKind, PcuNode, Structure};
pub use tasks::TaskSpec;
pub use xml::read_text;
