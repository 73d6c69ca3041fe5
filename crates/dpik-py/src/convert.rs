//! numpy in and out, and Rust errors as Python exceptions.
//!
//! Every array argument is read as float64 (anything `numpy.asarray` turns
//! into one is accepted); a wrong shape raises `dpik.InvalidInputError` (a
//! `ValueError`) naming the argument and the shape it must have.

use dpik::telemetry::Error as TelemetryError;
use dpik::{Error, ModelError};
use dpik_core::Pose;
use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyModule, PyType};
use std::fmt::Display;

/// The Python class (in `dpik.errors`) a Rust error becomes.
fn class_of(e: &Error) -> &'static str {
    match e {
        Error::Model(e) => model_class(e),
        Error::Fault { .. }
        | Error::WorkerLost { .. }
        | Error::ModulesLost { .. }
        | Error::Faulted { .. }
        | Error::TaskLost { .. } => "FaultError",
        Error::Transport(_)
        | Error::Ports { .. }
        | Error::Spawn { .. }
        | Error::Worker { .. }
        | Error::WorkerInput { .. }
        | Error::Panicked { .. }
        | Error::Refused { .. } => "TransportError",
        Error::Closed => "ClosedError",
        Error::Recording(e) => match e.downcast_ref::<TelemetryError>() {
            Some(TelemetryError::Model(e)) => model_class(e),
            Some(TelemetryError::LiveAddress { .. }) => "InvalidInputError",
            _ => "DpikError",
        },
        Error::Interrupted { .. } => "DpikError",
        _ => "InvalidInputError",
    }
}

/// The Python class of what the model refuses.
fn model_class(e: &ModelError) -> &'static str {
    match e {
        ModelError::Io { .. }
        | ModelError::Xml { .. }
        | ModelError::Urdf { .. }
        | ModelError::UrdfJoint { .. }
        | ModelError::UnknownLink { .. }
        | ModelError::SeveralRoots { .. }
        | ModelError::Cycle { .. }
        | ModelError::UnsupportedJoint { .. }
        | ModelError::ZeroAxis { .. }
        | ModelError::NonFinite { .. }
        | ModelError::DuplicateName { .. }
        | ModelError::BadLimits { .. }
        | ModelError::Module { .. }
        | ModelError::Collision { .. } => "UrdfError",
        ModelError::NoSuchLink { .. }
        | ModelError::NoSuchJoint { .. }
        | ModelError::NoSuchTask { .. } => "UnknownNameError",
        _ => "InvalidInputError",
    }
}

/// The exception class `name` of `dpik.errors` (the module is imported
/// once; an error is rare enough to look its class up by name).
pub fn exception<'py>(py: Python<'py>, name: &'static str) -> PyResult<Bound<'py, PyType>> {
    static ERRORS: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    let module = ERRORS.get_or_try_init(py, || py.import("dpik.errors").map(Bound::unbind))?;
    Ok(module.bind(py).getattr(name)?.cast_into()?)
}

/// A `PyErr` of class `name` (of `dpik.errors`) with `message`.
pub fn raise(name: &'static str, message: String) -> PyErr {
    Python::attach(|py| match exception(py, name) {
        Ok(class) => PyErr::from_type(class, message),
        Err(e) => e,
    })
}

/// A Rust error as its Python exception, with the Rust message; a wait
/// that [`python_interrupt`] ended raises what the signal's handler raised
/// (`KeyboardInterrupt` for Ctrl-C).
pub fn to_py(e: impl Into<Error>) -> PyErr {
    let e: Error = e.into();
    if let Error::Interrupted { .. } = e {
        return SIGNALLED
            .take()
            .unwrap_or_else(|| pyo3::exceptions::PyKeyboardInterrupt::new_err(e.to_string()));
    }
    raise(class_of(&e), e.to_string())
}

thread_local! {
    /// The exception a signal handler raised during a wait, until the
    /// wait's error takes it.
    static SIGNALLED: std::cell::Cell<Option<PyErr>> = const { std::cell::Cell::new(None) };
}

/// The interrupt of a runtime started from Python: its waits (the start,
/// a recovery, a structure change) ask Python whether a signal came, and
/// end when its handler raised (Ctrl-C: `KeyboardInterrupt`), which the
/// call then raises.
pub fn python_interrupt() -> dpik::runtime::runtime::Interrupt {
    dpik::runtime::runtime::Interrupt::new(|| match Python::attach(|py| py.check_signals()) {
        Ok(()) => false,
        Err(e) => {
            SIGNALLED.set(Some(e));
            true
        }
    })
}

/// `InternalError` for a Rust panic that `#[guarded]` caught at an entry
/// point: a bug in dpik, never the caller's input. The panic's message
/// (its payload, when it is text) is kept; the panic hook has already
/// printed where it happened on stderr.
pub fn panicked(payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let message = match (
        payload.downcast_ref::<&str>(),
        payload.downcast_ref::<String>(),
    ) {
        (Some(s), _) => s.to_string(),
        (_, Some(s)) => s.clone(),
        _ => "(no message)".to_string(),
    };
    raise(
        "InternalError",
        format!("dpik panicked, a bug in dpik (please report it): {message}"),
    )
}

/// `InvalidInputError` (a `ValueError`) for argument `what`.
pub fn invalid(what: impl Display, message: impl Display) -> PyErr {
    raise("InvalidInputError", format!("{what}: {message}"))
}

/// An argument's name with an index, `targets[2]`, formatted only for an
/// error message.
#[derive(Clone, Copy)]
pub struct Item(pub &'static str, pub usize);

impl Display for Item {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}[{}]", self.0, self.1)
    }
}

/// The shape of an array, as numpy prints it.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        s => format!(
            "({})",
            s.iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Whether `obj` is one number: a Python int or float, or a numpy scalar
/// (`np.float32(…)`, a 0-d array).
pub fn is_number(obj: &Bound<'_, PyAny>) -> bool {
    obj.is_instance_of::<pyo3::types::PyFloat>()
        || obj.is_instance_of::<pyo3::types::PyInt>()
        || obj
            .getattr("ndim")
            .and_then(|n| n.extract::<usize>())
            .is_ok_and(|n| n == 0)
}

/// `obj` as a float64 numpy array (no copy if it already is one).
fn as_f64_array<'py>(obj: &Bound<'py, PyAny>, what: impl Display) -> PyResult<Bound<'py, PyAny>> {
    static ASARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    let py = obj.py();
    let asarray = ASARRAY.import(py, "numpy", "asarray")?;
    let numpy = py.import("numpy")?;
    // numpy would drop the imaginary parts (with a warning only).
    if numpy.call_method1("iscomplexobj", (obj,))?.is_truthy()? {
        return Err(invalid(what, "expected real numbers, got complex ones"));
    }
    let float64 = numpy.getattr("float64")?;
    asarray
        .call1((obj, float64))
        .map_err(|e| invalid(what, format!("not an array of numbers: {e}")))
}

/// A vector argument: `len` float64 values (any length if `None`).
pub fn vector(
    obj: &Bound<'_, PyAny>,
    what: impl Display + Copy,
    len: Option<usize>,
) -> PyResult<Vec<f64>> {
    vector_with(obj, what, len, <[f64]>::to_vec)
}

/// A vector argument of `len` float64 values (any length if `None`), handed
/// to `use_it` as a slice.
pub fn vector_with<R>(
    obj: &Bound<'_, PyAny>,
    what: impl Display + Copy,
    len: Option<usize>,
    use_it: impl FnOnce(&[f64]) -> R,
) -> PyResult<R> {
    let expected = |got: &[usize]| {
        let want = len.map_or_else(|| "(n,)".to_string(), |n| format!("({n},)"));
        invalid(
            what,
            format!("expected shape {want}, got {}", shape_text(got)),
        )
    };
    let read = |a: &Bound<'_, PyArray1<f64>>| -> PyResult<R> {
        if len.is_some_and(|n| n != a.len()) {
            return Err(expected(a.shape()));
        }
        // SAFETY: the slice is used at once, with the GIL held, by code that
        // does not call back into Python, and no other Rust reference to
        // the array's data exists: nothing can write it meanwhile. This skips
        // rust-numpy's borrow bookkeeping, a third of the call's overhead
        // for small arrays.
        if let Ok(s) = unsafe { a.as_slice() } {
            return Ok(use_it(s));
        }
        let copy: Vec<f64> = a.readonly().as_array().iter().copied().collect();
        Ok(use_it(&copy))
    };
    if let Ok(a) = obj.cast::<PyArray1<f64>>() {
        return read(a);
    }
    let any = as_f64_array(obj, what)?;
    match any.cast::<PyArray1<f64>>() {
        Ok(a) => read(a),
        Err(_) => {
            let shape: Vec<usize> = any.getattr("shape")?.extract()?;
            Err(expected(&shape))
        }
    }
}

/// A matrix argument of `cols` columns and `rows` rows (any if `None`),
/// row-major.
pub fn matrix(
    obj: &Bound<'_, PyAny>,
    what: &str,
    rows: Option<usize>,
    cols: usize,
) -> PyResult<(usize, Vec<f64>)> {
    let any = as_f64_array(obj, what)?;
    let expected = |got: &[usize]| {
        let rows = rows.map_or_else(|| "m".to_string(), |r| r.to_string());
        let got = shape_text(got);
        invalid(what, format!("expected shape ({rows}, {cols}), got {got}"))
    };
    let Ok(a) = any.cast::<PyArray2<f64>>() else {
        let shape: Vec<usize> = any.getattr("shape")?.extract()?;
        return Err(expected(&shape));
    };
    let r = a.readonly();
    let shape = r.shape();
    if shape[1] != cols || rows.is_some_and(|n| n != shape[0]) {
        return Err(expected(shape));
    }
    Ok((shape[0], r.as_array().iter().copied().collect()))
}

/// A 4×4 homogeneous transform argument: finite, last row `[0 0 0 1]`, a
/// rotation block orthonormal to 1e-6 (then re-orthonormalized).
pub fn pose(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Pose> {
    let (_, m) = matrix(obj, what, Some(4), 4)?;
    if let Some(x) = m.iter().find(|x| !x.is_finite()) {
        return Err(invalid(what, format!("has a non-finite entry ({x})")));
    }
    if m[12..] != [0.0, 0.0, 0.0, 1.0] {
        return Err(invalid(
            what,
            format!("last row must be [0, 0, 0, 1], got {:?}", &m[12..]),
        ));
    }
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off > 1e-6 || r.determinant() < 0.0 {
        return Err(invalid(
            what,
            format!(
                "the 3×3 block is not a rotation (‖RᵀR − I‖max = {off:.2e}, det = {:.3})",
                r.determinant()
            ),
        ));
    }
    let rotation = Rotation3::from_matrix_eps(&r, 1e-15, 100, Rotation3::identity());
    Ok(Pose::from_parts(
        Translation3::from(Vector3::new(m[3], m[7], m[11])),
        rotation,
    ))
}

/// A pose as a 4×4 numpy array.
pub fn pose_array<'py>(py: Python<'py>, p: &Pose) -> Bound<'py, PyArray2<f64>> {
    let h = p.to_homogeneous();
    let a = PyArray2::<f64>::zeros(py, [4, 4], false);
    {
        let mut w = a.readwrite();
        let mut v = w.as_array_mut();
        for i in 0..4 {
            for j in 0..4 {
                v[[i, j]] = h[(i, j)];
            }
        }
    }
    a
}
