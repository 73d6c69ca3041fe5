//! `dpik.Runtime`: the actor runtime (one thread per PCU) from Python.
//!
//! The runtime's handle holds shared-memory ports that must stay in the thread
//! that made them, so the Python object is `unsendable` (used from another
//! thread it raises instead of touching the ports). Every call releases the
//! GIL while the PCUs work; the PCU threads never call Python.

use crate::convert::{invalid, pose, to_py, vector};
use crate::robot::PyRobot;
use crate::solve::{damping_of, target_list, task_list};
use crate::task::PyTask;
use crate::trajectory::PyTrajectory;
use dpik_core::{Gains, Reference, Twist};
use dpik_runtime::{
    motion, ControlLoop, Drive, Error, Goal, Options, Placement, Recorded, Recorder, Runtime,
    Telemetry, TransportKind,
};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::time::Duration;

/// Moves a value into `Python::detach`, which runs its closure on the calling
/// thread: what the handle's ports require (they never leave this thread).
struct SameThread<T>(T);
// SAFETY: `detach` runs the closure synchronously on the current thread, and
// `PyRuntime` is `unsendable`, so the runtime is only ever used on the thread
// that built it; nothing is sent anywhere.
unsafe impl<T> Send for SameThread<T> {}

impl<T> SameThread<T> {
    /// The value (a method, so that a closure captures the whole wrapper).
    fn take(self) -> T {
        self.0
    }
}

/// How many ticks a closed loop runs between two checks for Ctrl-C.
const CHUNK: u64 = 200;

/// A running network of PCU actors for a robot and its tasks (joint PCUs, Y
/// nodes, the root), exchanging constant-size messages. `placement` says
/// where they run: `"threads:auto"` (the default: one worker thread per
/// core, each running a connected part of the structure), `"threads:N"`, or
/// `"pcu"` (a thread per PCU), or `"processes:N"` (the parts of `threads:N`,
/// each in a worker process: this Python running `python -m dpik worker`),
/// or `"FILE.toml"` (a placement file: parts on threads, worker processes
/// and `dpik worker --zenoh-listen` workers on other hosts, over iceoryx2
/// on this host and Zenoh to the others; `zenoh_listen`, `zenoh_connect`:
/// the handle's own endpoints). Between workers the messages take iceoryx2
/// shared memory (`transport="iceoryx2"`, the default) or in-process
/// channels (`"inproc"`). Every tick equals `solve_velocity`'s result
/// exactly, on every placement. Use it as a context manager, or call
/// `close()`.
///
/// `cpus`: pin the worker threads round-robin to these CPUs (None: the
/// kernel places them). `deadline` (s): how long a PCU waits for a neighbour before
/// it raises a timeout fault. `mcap`: log every tick to this MCAP file;
/// `live`: serve a live view at `"HOST:PORT"` (the Foxglove WebSocket
/// protocol), the closed loops then keeping to the wall clock.
#[pyclass(unsendable, module = "dpik", name = "Runtime")]
pub struct PyRuntime {
    inner: Option<Runtime>,
    recorder: Option<Recorder>,
    tasks: Vec<Py<PyTask>>,
    dof: usize,
    structure: dpik_runtime::Structure,
}

impl PyRuntime {
    /// Starts the runtime of `structure` (on the modules `found`, if given).
    #[allow(clippy::too_many_arguments)]
    fn start(
        py: Python<'_>,
        structure: &dpik_runtime::Structure,
        tasks: Vec<Py<PyTask>>,
        damping: dpik_runtime::Damping,
        options: Options,
        mcap: Option<std::path::PathBuf>,
        live: Option<String>,
        found: Option<dpik_runtime::runtime::discovery::Inventory>,
    ) -> PyResult<PyRuntime> {
        let specs: Vec<_> = tasks.iter().map(|t| t.get().spec.clone()).collect();
        let recorder = match (&mcap, &live) {
            (None, None) => None,
            _ => {
                let t = Telemetry::new(structure, mcap.as_deref(), live.as_deref());
                Some(Recorder::new(t.map_err(to_py)?, &specs))
            }
        };
        // The runtime is built on this thread (its ports stay here); only the
        // wait for the PCU threads to connect runs without the GIL.
        let rt = SameThread((structure.clone(), specs, damping, options, found));
        let rt = py
            .detach(move || {
                let (s, specs, damping, options, found) = rt.take();
                match found {
                    Some(f) => Runtime::on_modules(&f, &specs, &damping, options),
                    None => Runtime::new(&s, &specs, &damping, options),
                }
                .map(SameThread)
            })
            .map_err(to_py)?;
        Ok(PyRuntime {
            inner: Some(rt.0),
            recorder,
            tasks,
            dof: structure.dof(),
            structure: structure.clone(),
        })
    }

    fn handle(&mut self) -> PyResult<&mut Runtime> {
        self.inner.as_mut().ok_or_else(|| to_py(Error::Closed))
    }

    /// Runs `f` on the runtime, recorded if there is a log or a live view,
    /// with the GIL released.
    fn run_recorded<T: Send>(
        &mut self,
        py: Python<'_>,
        f: impl FnOnce(&mut Recorded<'_, Runtime>) -> Result<T, Error>,
    ) -> PyResult<T> {
        let rt = self.inner.as_mut().ok_or_else(|| to_py(Error::Closed))?;
        let both = SameThread((rt, self.recorder.as_mut()));
        let f = SameThread(f);
        py.detach(move || {
            let (rt, recorder) = both.take();
            f.take()(&mut Recorded::new(rt, recorder))
        })
        .map_err(to_py)
    }

    /// Runs `f` on the runtime with the GIL released.
    fn run<T: Send>(
        &mut self,
        py: Python<'_>,
        f: impl FnOnce(&mut Runtime) -> Result<T, Error>,
    ) -> PyResult<T> {
        let rt = SameThread(self.handle()?);
        let f = SameThread(f);
        py.detach(move || {
            let rt = rt.take();
            let f = f.take();
            f(rt)
        })
        .map_err(to_py)
    }
}

/// The gains of a closed loop: `gain` (1/s), the feedback bounded to
/// `max_speed` m/s and `max_rate` rad/s (None: unbounded).
fn gains(gain: f64, max_speed: Option<f64>, max_rate: Option<f64>) -> PyResult<Gains> {
    Gains::uniform(gain)
        .map_err(|e| invalid("gain", e))?
        .with_max_speeds(
            max_rate.unwrap_or(f64::INFINITY),
            max_speed.unwrap_or(f64::INFINITY),
        )
        .map_err(|e| invalid("max_speed/max_rate", e))
}

/// One reference per item of argument `what`: None holds the task at zero
/// velocity, a 4×4 pose is a target, and (where `track`) a
/// `dpik.Trajectory` is tracked.
fn references(
    items: &[Bound<'_, PyAny>],
    what: &str,
    gains: Gains,
    track: bool,
) -> PyResult<Vec<Reference>> {
    items
        .iter()
        .enumerate()
        .map(|(i, x)| {
            if x.is_none() {
                return Ok(Reference::Velocity(Twist::zeros()));
            }
            if let Some(t) = x.cast::<PyTrajectory>().ok().filter(|_| track) {
                return Ok(Reference::Track {
                    trajectory: t.get().inner,
                    gains,
                });
            }
            Ok(Reference::Pose {
                target: pose(x, &format!("{what}[{i}]"))?,
                feedforward: Twist::zeros(),
                gains,
            })
        })
        .collect()
}

/// `dt`: a tick period, seconds > 0.
fn check_period(dt: f64) -> PyResult<()> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(invalid("dt", format!("expected seconds > 0, got {dt}")))
    }
}

/// A closed loop's callback: every `CHUNK` ticks, takes the GIL back to see
/// whether Ctrl-C was pressed; if so keeps the `KeyboardInterrupt` and stops.
fn interruptible(tick: u64, signal: &mut Option<PyErr>) -> bool {
    if !tick.is_multiple_of(CHUNK) {
        return true;
    }
    match Python::attach(|py| py.check_signals()) {
        Ok(()) => true,
        Err(e) => {
            *signal = Some(e);
            false
        }
    }
}

impl PyRuntime {
    /// One item per task from a sequence argument.
    fn per_task<'py>(
        &self,
        obj: &Bound<'py, PyAny>,
        what: &str,
    ) -> PyResult<Vec<Bound<'py, PyAny>>> {
        let items: Vec<Bound<'py, PyAny>> = obj
            .try_iter()
            .map_err(|_| invalid(what, "expected a sequence, one item per task"))?
            .collect::<PyResult<_>>()?;
        if items.len() != self.tasks.len() {
            return Err(invalid(
                what,
                format!(
                    "expected one per task ({}), got {}",
                    self.tasks.len(),
                    items.len()
                ),
            ));
        }
        Ok(items)
    }

    /// One dict per task: its `link`, and what `fill` puts from its item.
    fn task_dicts<'py, T>(
        &self,
        py: Python<'py>,
        items: &[T],
        fill: impl Fn(&Bound<'py, PyDict>, &T) -> PyResult<()>,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        items
            .iter()
            .zip(&self.tasks)
            .map(|(item, task)| {
                let d = PyDict::new(py);
                d.set_item("link", &task.get().spec.link)?;
                fill(&d, item)?;
                Ok(d)
            })
            .collect()
    }

    /// Gives every task its reference, in task order.
    fn set_references(&mut self, py: Python<'_>, refs: Vec<Reference>) -> PyResult<()> {
        self.run_recorded(py, |rt| {
            for (i, r) in refs.into_iter().enumerate() {
                rt.set_reference(i, r)?;
            }
            Ok(())
        })
    }

    /// After a closed loop: if Ctrl-C stopped it, every joint stops and the
    /// `KeyboardInterrupt` is raised.
    fn after_signal(&mut self, py: Python<'_>, signal: Option<PyErr>) -> PyResult<()> {
        match signal {
            Some(e) => {
                let _ = self.run(py, Runtime::stop);
                Err(e)
            }
            None => Ok(()),
        }
    }
}

/// `python -m dpik worker`: runs one worker process of a runtime placed on
/// processes, its part read from standard input; returns the exit status
/// (0, or 1 with the error on standard error).
#[pyfunction]
#[pyo3(name = "_worker_main")]
pub fn worker_main(py: Python<'_>) -> i32 {
    let run = py.detach(|| {
        dpik_runtime::runtime::worker_main(
            &mut std::io::stdin().lock(),
            &mut std::io::stdout().lock(),
        )
    });
    match run {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("dpik worker: error: {e}");
            1
        }
    }
}

/// `python -m dpik worker --zenoh-listen …`: serves runtimes over Zenoh, one
/// after another; returns only on an error (exit status 1, the error on
/// standard error).
#[pyfunction]
#[pyo3(name = "_serve")]
pub fn serve(py: Python<'_>, listen: String, connect: Vec<String>) -> i32 {
    match py.detach(|| dpik_runtime::runtime::serve(&[listen], &connect)) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("dpik worker: error: {e}");
            1
        }
    }
}

/// `python -m dpik modules run FILE [--plug PARENT:CONNECTOR]`: announces
/// the module and serves the runtimes that place its PCUs on it; returns
/// only on an error (exit status 1, the error on standard error; 2 for a
/// bad module or plug).
#[pyfunction]
#[pyo3(name = "_module_run")]
pub fn module_run(
    py: Python<'_>,
    file: std::path::PathBuf,
    plug: Option<String>,
    listen: Vec<String>,
    connect: Vec<String>,
) -> i32 {
    let plug = match plug
        .map(|p| p.parse::<dpik_runtime::modules::Plug>())
        .transpose()
    {
        Ok(p) => p,
        Err(e) => {
            eprintln!("dpik modules run: error: --plug {e}");
            return 2;
        }
    };
    // This process only runs the module: Ctrl-C and SIGTERM ask it to leave.
    let leave = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = leave.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst));
    match py.detach(|| {
        dpik_runtime::runtime::discovery::run_module(&file, plug, &listen, &connect, leave)
    }) {
        Ok(()) => 0,
        Err(e @ Error::Module { .. }) => {
            eprintln!("dpik modules run: error: {e}");
            2
        }
        Err(e) => {
            eprintln!("dpik modules run: error: {e}");
            1
        }
    }
}

/// Cuts the URDF file `urdf` into module files in `dir` (one per movable
/// joint with the links fixed to it, and the base: the root link), every
/// name prefixed with `prefix`, and writes `dir/plugs.toml`. Returns the
/// modules' names, the base first.
#[pyfunction]
#[pyo3(signature = (urdf, dir, prefix = ""))]
pub fn split_modules(
    py: Python<'_>,
    urdf: std::path::PathBuf,
    dir: std::path::PathBuf,
    prefix: &str,
) -> PyResult<Vec<String>> {
    let prefix = prefix.to_string();
    py.detach(move || {
        use dpik_runtime::modules;
        let xml = std::fs::read_to_string(&urdf).map_err(|source| Error::Io {
            path: urdf.clone(),
            source,
        })?;
        let (ms, plugs) = modules::split(&xml, &urdf.display().to_string(), &prefix)?;
        modules::write_dir(&dir, &ms, &plugs)?;
        Ok(ms.into_iter().map(|m| m.name).collect())
    })
    .map_err(to_py)
}

#[pymethods]
impl PyRuntime {
    #[new]
    #[pyo3(signature = (
        robot,
        tasks,
        damping = None,
        transport = "iceoryx2",
        cpus = None,
        deadline = Options::DEFAULT_DEADLINE.as_secs_f64(),
        mcap = None,
        live = None,
        placement = "threads:auto",
        zenoh_listen = Vec::new(),
        zenoh_connect = Vec::new(),
    ))]
    #[allow(clippy::too_many_arguments)] // Python keyword arguments
    fn new(
        py: Python<'_>,
        robot: &Bound<'_, PyRobot>,
        tasks: &Bound<'_, PyAny>,
        damping: Option<&Bound<'_, PyAny>>,
        transport: &str,
        cpus: Option<Vec<usize>>,
        deadline: f64,
        mcap: Option<std::path::PathBuf>,
        live: Option<String>,
        placement: &str,
        zenoh_listen: Vec<String>,
        zenoh_connect: Vec<String>,
    ) -> PyResult<PyRuntime> {
        let r = robot.get();
        let dof = r.structure.dof();
        let tasks = task_list(tasks)?;
        let damping = damping_of(damping, dof)?;
        let transport: TransportKind = transport
            .parse()
            .map_err(|e: String| invalid("transport", e))?;
        let deadline = Duration::try_from_secs_f64(deadline)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or_else(|| invalid("deadline", format!("expected seconds > 0, got {deadline}")))?;
        if cpus.as_ref().is_some_and(|c| c.is_empty()) {
            return Err(invalid("cpus", "expected at least one CPU, or None"));
        }
        let placement: Placement = placement
            .parse()
            .map_err(|e: String| invalid("placement", e))?;
        // A pip install puts no `dpik` binary on the PATH: worker processes
        // are this Python, running `python -m dpik worker`.
        let executable: std::path::PathBuf = py.import("sys")?.getattr("executable")?.extract()?;
        let options = Options {
            placement,
            transport,
            deadline,
            cpus,
            worker_program: Some(vec![
                executable.into_os_string(),
                "-m".into(),
                "dpik".into(),
                "worker".into(),
            ]),
            zenoh_listen,
            zenoh_connect,
        };
        PyRuntime::start(py, &r.structure, tasks, damping, options, mcap, live, None)
    }

    /// The runtime of the robot that running module processes (`dpik
    /// modules run`, `dpik modules launch`) form: finds the modules alive on
    /// the Zenoh network that `zenoh_connect` reaches, keeps those that hang
    /// from the module `base`, assembles them and runs each PCU on its
    /// module (placement `"modules:BASE"`). Waits up to `within` seconds for
    /// the base. Its robot is `Runtime.robot`.
    #[staticmethod]
    #[pyo3(signature = (
        base,
        tasks,
        damping = None,
        deadline = Options::DEFAULT_DEADLINE.as_secs_f64(),
        zenoh_listen = Vec::new(),
        zenoh_connect = Vec::new(),
        within = 10.0,
    ))]
    #[allow(clippy::too_many_arguments)] // Python keyword arguments
    fn connect(
        py: Python<'_>,
        base: &str,
        tasks: &Bound<'_, PyAny>,
        damping: Option<&Bound<'_, PyAny>>,
        deadline: f64,
        zenoh_listen: Vec<String>,
        zenoh_connect: Vec<String>,
        within: f64,
    ) -> PyResult<PyRuntime> {
        let deadline = Duration::try_from_secs_f64(deadline)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or_else(|| invalid("deadline", format!("expected seconds > 0, got {deadline}")))?;
        let within = Duration::try_from_secs_f64(within)
            .map_err(|_| invalid("within", format!("expected seconds >= 0, got {within}")))?;
        let (b, l, c) = (
            base.to_string(),
            zenoh_listen.clone(),
            zenoh_connect.clone(),
        );
        let found = py
            .detach(move || dpik_runtime::runtime::discovery::connect(&b, &l, &c, within))
            .map_err(to_py)?;
        let tasks = task_list(tasks)?;
        let damping = damping_of(damping, found.structure.dof())?;
        let options = Options {
            deadline,
            zenoh_listen,
            zenoh_connect,
            ..Options::default()
        };
        let structure = found.structure.clone();
        PyRuntime::start(
            py,
            &structure,
            tasks,
            damping,
            options,
            None,
            None,
            Some(found),
        )
    }

    /// The robot it runs.
    #[getter]
    fn robot(&self) -> crate::robot::PyRobot {
        crate::robot::PyRobot::of(self.structure.clone())
    }

    /// The port the live view listens on (None without one).
    #[getter]
    fn live_port(&self) -> Option<u16> {
        self.recorder
            .as_ref()
            .and_then(|r| r.telemetry().live_port())
    }

    /// Degrees of freedom.
    #[getter]
    fn dof(&self) -> usize {
        self.dof
    }

    /// True once `close()` ran (or the `with` block ended).
    #[getter]
    fn closed(&self) -> bool {
        self.inner.is_none()
    }

    /// Sets every joint's position `(dof,)` and sends the poses down.
    fn set_positions(&mut self, py: Python<'_>, q: &Bound<'_, PyAny>) -> PyResult<()> {
        let q = vector(q, "q", Some(self.dof))?;
        self.run(py, |rt| rt.set_positions(&q))
    }

    /// The joint positions after the last tick `(dof,)`.
    #[getter]
    fn positions<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(PyArray1::from_slice(py, self.handle()?.positions()))
    }

    /// The joint velocities of the last tick `(dof,)`.
    #[getter]
    fn velocities<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(PyArray1::from_slice(py, self.handle()?.velocities()))
    }

    /// The root's `γ` of the last tick: its optimal cost.
    #[getter]
    fn cost(&mut self) -> PyResult<f64> {
        Ok(self.handle()?.gamma())
    }

    /// One distributed tick with these targets (one `(task.rows,)` array per
    /// task), without integration: returns `q̇` `(dof,)`.
    fn step_velocity<'py>(
        &mut self,
        py: Python<'py>,
        targets: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let targets = target_list(targets, &self.tasks)?;
        let qdot = self.run_recorded(py, |d| {
            for (i, t) in targets.iter().enumerate() {
                d.set_velocity_target(i, t.values())?;
            }
            d.tick(0.0)?;
            Ok(d.velocities())
        })?;
        Ok(PyArray1::from_vec(py, qdot))
    }

    /// Closed-loop IK (ALGORITHM.md §6) toward `poses` (one 4×4 target of
    /// the task's tool frame per task, root frame; `None` holds that task
    /// still), ticks of period `dt` (s), gain `gain` (1/s) on orientation and
    /// position, until every task is within `tol` (m) and `tol_orientation`
    /// (rad), the robot stalls short of them (`unreachable`), or `max_ticks`
    /// ran; the feedback is bounded to `max_speed` m/s and `max_rate` rad/s
    /// (None: unbounded). The defaults are dpik's, the same as the CLI's
    /// (`dpik run --help`). Returns a dict: `ticks`, `position_error`
    /// (m), `orientation_error` (rad), `converged`, `unreachable`, `clamps`
    /// (joint-ticks clamped to the joints' limits) and per task (`tasks`) its
    /// errors, `reached` and the tick it was reached at.
    /// Ctrl-C stops the robot (every joint at zero velocity) and raises
    /// `KeyboardInterrupt`.
    #[pyo3(signature = (
        poses,
        dt = ControlLoop::DEFAULT.period,
        gain = ControlLoop::DEFAULT.gain,
        max_ticks = Goal::DEFAULT_MAX_TICKS,
        tol = Goal::DEFAULT_TOL_POSITION,
        tol_orientation = Goal::DEFAULT_TOL_ORIENTATION,
        max_speed = Some(ControlLoop::DEFAULT.max_speed),
        max_rate = Some(ControlLoop::DEFAULT.max_rate),
    ))]
    #[allow(clippy::too_many_arguments)]
    fn reach<'py>(
        &mut self,
        py: Python<'py>,
        poses: &Bound<'py, PyAny>,
        dt: f64,
        gain: f64,
        max_ticks: u64,
        tol: f64,
        tol_orientation: f64,
        max_speed: Option<f64>,
        max_rate: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let poses = self.per_task(poses, "poses")?;
        check_period(dt)?;
        let tol_o = tol_orientation;
        for (what, v) in [("tol", tol), ("tol_orientation", tol_o)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(
                    what,
                    format!("expected a finite value >= 0, got {v}"),
                ));
            }
        }
        let gains = gains(gain, max_speed, max_rate)?;
        let refs = references(&poses, "poses", gains, false)?;
        self.set_references(py, refs)?;
        let goal = Goal::new(tol, tol_o, max_ticks);
        let mut signal = None;
        let r = self.run_recorded(py, |rt| {
            motion::reach(rt, dt, &goal, |s, _| interruptible(s.tick, &mut signal))
        })?;
        self.after_signal(py, signal)?;
        let d = PyDict::new(py);
        d.set_item("ticks", r.ticks)?;
        d.set_item("position_error", r.position_error)?;
        d.set_item("orientation_error", r.orientation_error)?;
        d.set_item("converged", r.converged)?;
        d.set_item("unreachable", r.unreachable)?;
        d.set_item("clamps", r.clamps)?;
        let tasks = self.task_dicts(py, &r.tasks, |d, t| {
            d.set_item("position_error", t.position_error)?;
            d.set_item("orientation_error", t.orientation_error)?;
            d.set_item("reached", t.reached)?;
            d.set_item("ticks", t.ticks)
        })?;
        d.set_item("tasks", tasks)?;
        Ok(d)
    }

    /// Tracks one trajectory per task (a `dpik.Trajectory`, a 4×4 pose to
    /// hold, or None to keep the task at zero velocity) for `duration` s in
    /// ticks of `dt` s with gain `gain` (1/s). The PCUs sample their
    /// trajectories at their own tick time. Returns a dict: `ticks`,
    /// `clamps`, and per task (`tasks`) the largest and RMS position error
    /// (m) and the largest orientation error (rad) after `settle` s.
    /// Ctrl-C stops the robot and raises `KeyboardInterrupt`.
    #[pyo3(signature = (
        trajectories,
        duration,
        dt = ControlLoop::DEFAULT.period,
        gain = ControlLoop::DEFAULT.gain,
        settle = 1.0,
        max_speed = Some(ControlLoop::DEFAULT.max_speed),
        max_rate = Some(ControlLoop::DEFAULT.max_rate),
    ))]
    #[allow(clippy::too_many_arguments)] // Python keyword arguments
    fn track<'py>(
        &mut self,
        py: Python<'py>,
        trajectories: &Bound<'py, PyAny>,
        duration: f64,
        dt: f64,
        gain: f64,
        settle: f64,
        max_speed: Option<f64>,
        max_rate: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let items = self.per_task(trajectories, "trajectories")?;
        check_period(dt)?;
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(invalid(
                "duration",
                format!("expected seconds >= 0, got {duration}"),
            ));
        }
        let gains = gains(gain, max_speed, max_rate)?;
        let refs = references(&items, "trajectories", gains, true)?;
        self.set_references(py, refs)?;
        let ticks = (duration / dt).round() as u64;
        let mut signal = None;
        let r = self.run_recorded(py, |rt| {
            motion::track(rt, dt, ticks, settle, |s, _| {
                interruptible(s.tick, &mut signal)
            })
        })?;
        self.after_signal(py, signal)?;
        let d = PyDict::new(py);
        d.set_item("ticks", r.ticks)?;
        d.set_item("clamps", r.clamps)?;
        let tasks = self.task_dicts(py, &r.tasks, |d, t| {
            d.set_item("max_position_error", t.max_position)?;
            d.set_item("rms_position_error", t.rms_position)?;
            d.set_item("max_orientation_error", t.max_orientation)
        })?;
        d.set_item("tasks", tasks)?;
        Ok(d)
    }

    /// Every joint commands zero velocity.
    fn stop(&mut self, py: Python<'_>) -> PyResult<()> {
        self.run(py, Runtime::stop)
    }

    /// Locks (`True`) or frees a joint by name.
    fn set_locked(&mut self, py: Python<'_>, joint: &str, locked: bool) -> PyResult<()> {
        self.run(py, |rt| rt.set_locked(joint, locked))
    }

    /// Statistics of the run so far: `ticks`, tick latency `latency_p50_us`,
    /// `latency_p99_us`, `latency_max_us` (µs), `messages_per_tick`,
    /// `bytes_per_tick`, `up_bytes` and `down_bytes` (message sizes),
    /// `placement`, `workers`, `transport`, `edges_in_memory`,
    /// `edges_transported` (between workers), `edges_over_zenoh` (those of
    /// them with an end on another host) and `missed_periods` (ticks with
    /// dt > 0 whose latency exceeded dt).
    fn stats<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.handle()?.stats();
        let d = PyDict::new(py);
        d.set_item("ticks", s.ticks)?;
        d.set_item("latency_p50_us", s.latency_p50_us)?;
        d.set_item("latency_p99_us", s.latency_p99_us)?;
        d.set_item("latency_max_us", s.latency_max_us)?;
        d.set_item("messages_per_tick", s.messages_per_tick)?;
        d.set_item("bytes_per_tick", s.bytes_per_tick)?;
        d.set_item("up_bytes", s.up_bytes)?;
        d.set_item("down_bytes", s.down_bytes)?;
        d.set_item("placement", s.placement.to_string())?;
        d.set_item("workers", s.workers)?;
        d.set_item("transport", s.transport.to_string())?;
        d.set_item("edges_in_memory", s.edges_in_memory)?;
        d.set_item("edges_transported", s.edges_transported)?;
        d.set_item("edges_over_zenoh", s.edges_over_zenoh)?;
        d.set_item("missed_periods", s.missed_periods)?;
        Ok(d)
    }

    /// Stops every PCU thread, joins them and removes every shared-memory
    /// resource. Closing twice is allowed; any other call after it raises
    /// `ClosedError`.
    fn close(&mut self, py: Python<'_>) -> PyResult<()> {
        let closed = match self.inner.take() {
            Some(rt) => {
                let rt = SameThread(rt);
                py.detach(move || rt.take().close()).map_err(to_py)
            }
            None => Ok(()),
        };
        // The log is finished even if the runtime could not be cleaned.
        let finished = match self.recorder.take() {
            Some(r) => r.finish().map_err(to_py),
            None => Ok(()),
        };
        closed.and(finished)
    }

    fn __enter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(
        &mut self,
        py: Python<'_>,
        _args: &Bound<'_, pyo3::types::PyTuple>,
    ) -> PyResult<bool> {
        self.close(py)?;
        Ok(false)
    }

    fn __repr__(&self) -> String {
        format!(
            "Runtime(dof={}, tasks={}, {})",
            self.dof,
            self.tasks.len(),
            if self.inner.is_some() {
                "running"
            } else {
                "closed"
            }
        )
    }
}
