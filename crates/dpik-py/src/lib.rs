//! # dpik-py: dpik from Python
//!
//! The native module `dpik._dpik`, re-exported by the `dpik` package
//! (`crates/dpik-py/python/dpik`). numpy in and out: joint order is
//! `robot.joint_names`, poses are 4×4 transforms (m), twists and task rows
//! are angular-first `[ω; v]` (rad/s, m/s) in the root link's axes. Every
//! Rust error becomes an exception of `dpik.errors` carrying the Rust
//! message; the GIL is released while Rust computes.

mod cache;
mod collision;
mod convert;
mod robot;
mod runtime;
mod solve;
mod task;
mod trajectory;

use pyo3::prelude::*;

/// Panics with `message`, inside `#[guarded]` as every entry point is: the
/// tests' way to see a panic arrive as `dpik.InternalError`. Private (not in
/// the stub).
#[dpik_py_macros::guarded]
#[pyfunction]
fn _panic(message: &str) {
    panic!("{message}")
}

#[pymodule]
fn _dpik(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<robot::PyRobot>()?;
    m.add_class::<collision::PyScene>()?;
    m.add_class::<collision::PyGeometry>()?;
    m.add_class::<task::PyTask>()?;
    m.add_class::<runtime::PyRuntime>()?;
    m.add_class::<trajectory::PyTrajectory>()?;
    m.add_function(wrap_pyfunction!(solve::solve_velocity, m)?)?;
    m.add_function(wrap_pyfunction!(solve::solve_velocity_reference, m)?)?;
    m.add_function(wrap_pyfunction!(runtime::worker_main, m)?)?;
    m.add_function(wrap_pyfunction!(runtime::serve, m)?)?;
    m.add_function(wrap_pyfunction!(runtime::module_run, m)?)?;
    m.add_function(wrap_pyfunction!(runtime::split_modules, m)?)?;
    m.add_function(wrap_pyfunction!(_panic, m)?)?;
    m.add("DEFAULT_DAMPING", dpik::Damping::DEFAULT_MU)?;
    m.add("UP_MESSAGE_BYTES", dpik_core::Up::SIZE)?;
    m.add("DOWN_MESSAGE_BYTES", dpik_core::Down::SIZE)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
