//! The structure model: the robot ([`Structure`]: links, movable joints,
//! fixed joints folded into constant transforms, its kinematics), read from
//! URDF, and the PCU network it makes ([`Network`]).

mod network;
mod robot;
mod urdf;

pub use network::{Network, PcuKind, PcuNode};
pub use robot::{check_positions, Joint, Link, Mimic, Shape, Structure, Visual};
pub use urdf::DEFAULT_ROBOT_URDF;
