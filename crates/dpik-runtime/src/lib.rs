//! # dpik-runtime: what runs the ticks
//!
//! The PCUs of a robot as both executors build them, the sequential
//! executor that runs one distributed tick in-process with the very PCU
//! code of `dpik-core` ([`Sequential`]), the closed loop around the tick
//! ([`motion`]: reach, track, and [`Drive`], whatever runs the ticks), the
//! control session the program and the Python bindings both drive
//! ([`session`]), and the actor runtime ([`Runtime`]): one actor per PCU on worker threads,
//! processes, hosts or modules ([`runtime`]), their messages over a
//! transport of `dpik-transport`.
//!
//! Twists are **angular-first** `[ω; v]` everywhere (rad/s, m/s), world axes
//! = the root link's frame.
#![warn(missing_docs)]

mod coupling;
mod error;
pub mod motion;
pub mod runtime;
mod sequential;
pub mod session;
mod units;

pub use error::{Error, Result};
pub use motion::{
    ControlLoop, Drive, EventKind, Goal, ModuleEvent, Reached, SweepCount, TaskOutcome, TickState,
    TrackError, Tracked,
};
pub use runtime::{Injection, Interrupt, Options, Parts, Placement, Runtime, Stats, TransportKind};
pub use sequential::{Passes, RowCount, Sequential, TickReport, Traffic};
pub use session::{Aim, Outcome, Session};
