//! `dpik.Runtime`: the actor runtime (one thread per PCU) from Python.
//!
//! The runtime's handle holds shared-memory ports that must stay in the thread
//! that made them: every call checks that it comes from that thread and
//! raises `WrongThreadError` otherwise, before touching the ports. Every call
//! releases the GIL while the PCUs work; the PCU threads never call Python.

use crate::convert::{invalid, is_number, pose, python_interrupt, to_py, vector};
use crate::robot::PyRobot;
use crate::solve::{damping_of, target_list, task_list};
use crate::task::PyTask;
use crate::trajectory::PyTrajectory;
use dpik::runtime::runtime::modular::{Modular, OnLoss};
use dpik::runtime::{Aim, Session};
use dpik::{
    ControlLoop, Drive, Error, Goal, ModuleEvent, Options, Placement, Recorded, Recorder, Runtime,
    TaskSpec, Telemetry, TransportKind,
};
use dpik_py_macros::guarded;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::time::Duration;

/// Moves a value into `Python::detach`, which runs its closure on the calling
/// thread: what the handle's ports require (they never leave this thread).
struct SameThread<T>(T);
// SAFETY: `detach` runs the closure synchronously on the current thread, and
// a `PyRuntime`'s runtime is only reached through `Owned`, on the thread
// that built it; nothing is sent anywhere.
unsafe impl<T> Send for SameThread<T> {}

/// A value that is used only on the thread that made it: [`Owned::get_mut`]
/// from any other thread raises `WrongThreadError` (pyo3's `unsendable`
/// would panic instead).
struct Owned<T> {
    owner: std::thread::ThreadId,
    value: T,
}
// SAFETY: the value is only used through `get`/`get_mut`, which refuse every
// thread but its owner. It is dropped wherever the last reference to the
// Python object goes; it is then no longer reachable from anywhere else
// (the ports' reference counts are all within the value), so ending the
// runtime there (its PCU threads shut down, its files removed) is a use by
// one thread at a time, as the ports require.
unsafe impl<T> Send for Owned<T> {}
// SAFETY: as above; `&Owned` gives no access but through `get`.
unsafe impl<T> Sync for Owned<T> {}

impl<T> Owned<T> {
    fn new(value: T) -> Owned<T> {
        Owned {
            owner: std::thread::current().id(),
            value,
        }
    }

    fn check(&self) -> PyResult<()> {
        if std::thread::current().id() == self.owner {
            return Ok(());
        }
        Err(crate::convert::raise(
            "WrongThreadError",
            "this Runtime belongs to the thread that made it (its shared-memory ports \
             cannot move); make and use each Runtime in one thread"
                .into(),
        ))
    }

    fn get(&self) -> PyResult<&T> {
        self.check()?;
        Ok(&self.value)
    }

    fn get_mut(&mut self) -> PyResult<&mut T> {
        self.check()?;
        Ok(&mut self.value)
    }
}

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
#[pyclass(module = "dpik", name = "Runtime")]
pub struct PyRuntime {
    inner: Owned<Option<Inner>>,
    recorder: Owned<Option<Recorder>>,
    tasks: Vec<Py<PyTask>>,
    structure: dpik::Structure,
    /// Changes of a robot of modules, until `events()`.
    events: Vec<ModuleEvent>,
}

/// What a `Runtime` drives: the runtime of a robot, or the robot that
/// running modules form, followed as they join and leave.
enum Inner {
    Fixed(Box<Runtime>),
    Modules(Box<Modular>),
}

impl Inner {
    fn runtime(&mut self) -> Result<&mut Runtime, Error> {
        match self {
            Inner::Fixed(r) => Ok(r.as_mut()),
            Inner::Modules(m) => m.runtime(),
        }
    }

    fn drive(&mut self) -> &mut (dyn Drive + 'static) {
        match self {
            Inner::Fixed(r) => r.as_mut(),
            Inner::Modules(m) => m.as_mut(),
        }
    }

    fn close(self) -> Result<(), Error> {
        match self {
            Inner::Fixed(r) => (*r).close(),
            Inner::Modules(m) => (*m).close(),
        }
    }
}

impl PyRuntime {
    /// Starts the runtime of `structure` (on the modules `found`, if given).
    #[allow(clippy::too_many_arguments)]
    fn start(
        py: Python<'_>,
        structure: &dpik::Structure,
        tasks: Vec<Py<PyTask>>,
        damping: dpik::Damping,
        options: Options,
        mcap: Option<std::path::PathBuf>,
        live: Option<String>,
        found: Option<dpik::runtime::runtime::discovery::Inventory>,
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
            inner: Owned::new(Some(Inner::Fixed(Box::new(rt.0)))),
            recorder: Owned::new(recorder),
            tasks,
            structure: structure.clone(),
            events: Vec::new(),
        })
    }

    fn handle(&mut self) -> PyResult<&mut Runtime> {
        let inner = self.inner.get_mut()?.as_mut();
        inner
            .ok_or_else(|| to_py(Error::Closed))?
            .runtime()
            .map_err(to_py)
    }

    /// The robot now (for a robot of modules, the one they form now).
    fn structure(&self) -> PyResult<&dpik::Structure> {
        Ok(match self.inner.get()? {
            Some(Inner::Modules(m)) => m.structure(),
            _ => &self.structure,
        })
    }

    /// Runs `f` on what the runtime drives, recorded if there is a log or a
    /// live view, with the GIL released; keeps the changes of the robot
    /// that `f` did not take.
    fn run_recorded<T: Send>(
        &mut self,
        py: Python<'_>,
        f: impl FnOnce(&mut Recorded<'_, dyn Drive>) -> Result<T, Error>,
    ) -> PyResult<T> {
        let inner = self.inner.get_mut()?.as_mut();
        let inner = inner.ok_or_else(|| to_py(Error::Closed))?;
        let both = SameThread((inner.drive(), self.recorder.get_mut()?.as_mut()));
        let f = SameThread(f);
        let (done, changes) = py
            .detach(move || {
                let (drive, recorder) = both.take();
                let mut d = Recorded::new(drive, recorder);
                let done = f.take()(&mut d);
                SameThread((done, d.changes()))
            })
            .take();
        self.events.extend(changes);
        done.map_err(to_py)
    }

    /// Runs `f` on a session (reach, track) of what the runtime drives,
    /// recorded if there is a log or a live view, with the closed loop
    /// `control`, the GIL released; keeps the changes of the robot.
    fn run_session<T: Send>(
        &mut self,
        py: Python<'_>,
        control: ControlLoop,
        f: impl FnOnce(&mut Session<'_, Recorded<'_, dyn Drive>>) -> Result<T, Error>,
    ) -> PyResult<T> {
        let specs: Vec<TaskSpec> = self.tasks.iter().map(|t| t.get().spec.clone()).collect();
        let robot = self.structure.clone();
        self.run_recorded(py, move |d| {
            let mut session = Session::new(d, &robot, &specs, control)?;
            f(&mut session)
        })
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

/// The closed loop of a `reach` or `track` call: period `dt` (s), gain
/// `gain` (1/s), the feedback bounded to `max_speed` m/s and `max_rate`
/// rad/s (None: unbounded); the session checks it.
fn control(dt: f64, gain: f64, max_speed: Option<f64>, max_rate: Option<f64>) -> ControlLoop {
    ControlLoop {
        period: dt,
        gain,
        max_speed: max_speed.unwrap_or(f64::INFINITY),
        max_rate: max_rate.unwrap_or(f64::INFINITY),
    }
}

/// One aim per item of argument `what`: None keeps the task at zero
/// velocity, a 4×4 pose is a target, and (where `track`) a
/// `dpik.Trajectory` is tracked.
fn aims(items: &[Bound<'_, PyAny>], what: &str, track: bool) -> PyResult<Vec<Aim>> {
    items
        .iter()
        .enumerate()
        .map(|(i, x)| {
            if x.is_none() {
                return Ok(Aim::Still);
            }
            if let Some(t) = x.cast::<PyTrajectory>().ok().filter(|_| track) {
                return Ok(Aim::Track(Box::new(t.get().inner)));
            }
            Ok(Aim::Pose(pose(x, &format!("{what}[{i}]"))?))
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
                let link = &task.get().spec.link;
                d.set_item("link", link)?;
                // Its link left with its module.
                d.set_item("lost", self.structure()?.link(link).is_err())?;
                fill(&d, item)?;
                Ok(d)
            })
            .collect()
    }
}

/// `python -m dpik worker`: runs one worker process of a runtime placed on
/// processes, its part read from standard input; returns the exit status
/// (0, or 1 with the error on standard error).
#[guarded]
#[pyfunction]
#[pyo3(name = "_worker_main")]
pub fn worker_main(py: Python<'_>) -> i32 {
    let run = py.detach(|| {
        dpik::runtime::runtime::worker_main(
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
#[guarded]
#[pyfunction]
#[pyo3(name = "_serve")]
pub fn serve(py: Python<'_>, listen: String, connect: Vec<String>) -> i32 {
    match py.detach(|| dpik::runtime::runtime::serve(&[listen], &connect)) {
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
#[guarded]
#[pyfunction]
#[pyo3(name = "_module_run")]
pub fn module_run(
    py: Python<'_>,
    file: std::path::PathBuf,
    plug: Option<String>,
    listen: Vec<String>,
    connect: Vec<String>,
) -> i32 {
    let plug = match plug.map(|p| p.parse::<dpik::modules::Plug>()).transpose() {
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
        dpik::runtime::runtime::discovery::run_module(&file, plug, &listen, &connect, leave)
    }) {
        Ok(()) => 0,
        Err(e @ Error::Model(dpik::ModelError::Module { .. })) => {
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
#[guarded]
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
        use dpik::modules;
        let xml = dpik::read_text(&urdf).map_err(|source| dpik::ModelError::Io {
            path: urdf.clone(),
            source,
        })?;
        let (ms, plugs) = modules::split(&xml, &urdf.display().to_string(), &prefix)?;
        modules::write_dir(&dir, &ms, &plugs)?;
        Ok::<_, dpik::ModelError>(ms.into_iter().map(|m| m.name).collect())
    })
    .map_err(to_py)
}

#[guarded]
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
        cpus: Option<Vec<i64>>,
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
        let cpus = cpus
            .map(|c| {
                c.into_iter()
                    .map(|k| {
                        usize::try_from(k).map_err(|_| {
                            invalid("cpus", format!("expected CPU numbers >= 0, got {k}"))
                        })
                    })
                    .collect::<PyResult<Vec<usize>>>()
            })
            .transpose()?;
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
            interrupt: Some(python_interrupt()),
            max_sweeps: dpik::Root::MAX_SWEEPS,
        };
        PyRuntime::start(py, &r.structure, tasks, damping, options, mcap, live, None)
    }

    /// The runtime of the robot that running module processes (`dpik
    /// modules run`, `dpik modules launch`) form: finds the modules alive on
    /// the Zenoh network that `zenoh_connect` reaches, keeps those that hang
    /// from the module `base`, assembles them and runs each PCU on its
    /// module (placement `"modules:BASE"`). Waits up to `within` seconds for
    /// the base. It follows the modules as they join and leave, at tick
    /// boundaries: `Runtime.robot` is the robot they form now, `events()`
    /// says what changed. A module lost while the robot runs fails that
    /// tick (`FaultError`, every joint at zero velocity); then with
    /// `on_loss="stop"` (the default) every tick fails until `recover()`,
    /// with `"continue"` the modules that remain serve their remaining tasks
    /// from the next tick. A task on a link that left is lost: it keeps its
    /// index and has no error (`"lost": True` in the results).
    #[staticmethod]
    #[pyo3(signature = (
        base,
        tasks,
        damping = None,
        deadline = Options::DEFAULT_DEADLINE.as_secs_f64(),
        zenoh_listen = Vec::new(),
        zenoh_connect = Vec::new(),
        within = 10.0,
        on_loss = "stop",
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
        on_loss: &str,
    ) -> PyResult<PyRuntime> {
        let deadline = Duration::try_from_secs_f64(deadline)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or_else(|| invalid("deadline", format!("expected seconds > 0, got {deadline}")))?;
        let within = Duration::try_from_secs_f64(within)
            .map_err(|_| invalid("within", format!("expected seconds >= 0, got {within}")))?;
        let on_loss = match on_loss {
            "stop" => OnLoss::Stop,
            "continue" => OnLoss::Continue,
            other => {
                return Err(invalid(
                    "on_loss",
                    format!("expected 'stop' or 'continue', got '{other}'"),
                ))
            }
        };
        let tasks = task_list(tasks)?;
        let specs: Vec<_> = tasks.iter().map(|t| t.get().spec.clone()).collect();
        // Per joint: its length is checked against the robot found.
        let damping = match damping {
            Some(d) if !is_number(d) => dpik::Damping::PerJoint(vector(d, "damping", None)?),
            d => damping_of(d, 1)?,
        };
        let options = Options {
            deadline,
            zenoh_listen,
            zenoh_connect,
            interrupt: Some(python_interrupt()),
            ..Options::default()
        };
        let base = base.to_string();
        // Built on this thread (its ports stay here).
        let m = SameThread((damping, specs));
        let m = py
            .detach(move || {
                let (damping, specs) = m.take();
                Modular::connect_then(&base, options, on_loss, within, |found| {
                    let dof = found.structure.dof();
                    match &damping {
                        dpik::Damping::PerJoint(mu) if mu.len() != dof => {
                            Err(Error::Model(dpik::ModelError::Dimension {
                                what: "damping (one per joint of the robot found)",
                                expected: dof,
                                got: mu.len(),
                            }))
                        }
                        _ => Ok((specs, damping, ())),
                    }
                })
                .map(|(m, ())| SameThread(m))
            })
            .map_err(to_py)?
            .take();
        let structure = m.structure().clone();
        Ok(PyRuntime {
            inner: Owned::new(Some(Inner::Modules(Box::new(m)))),
            recorder: Owned::new(None),
            tasks,
            structure,
            events: Vec::new(),
        })
    }

    /// The changes of a robot of modules (`Runtime.connect`) since the
    /// last call, each a dict: `kind` (`"joined"`, `"left"`, `"refused"`),
    /// `tick` (the first tick of the new structure), `message` (one line),
    /// and `modules` (joined, left), `lost_tasks` (the links of the tasks
    /// lost), `asked` (they asked to leave, rather than were lost), or
    /// `module` and `reason` (refused). Always empty for a runtime of a
    /// robot.
    fn events<'py>(&mut self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        if let Some(Inner::Modules(m)) = self.inner.get_mut()? {
            self.events.extend(m.events());
        }
        std::mem::take(&mut self.events)
            .into_iter()
            .map(|e| {
                let d = PyDict::new(py);
                d.set_item("message", e.to_string())?;
                match e {
                    ModuleEvent::Joined { tick, modules } => {
                        d.set_item("kind", "joined")?;
                        d.set_item("tick", tick)?;
                        d.set_item("modules", modules)?;
                    }
                    ModuleEvent::Left {
                        tick,
                        modules,
                        lost_tasks,
                        asked,
                    } => {
                        d.set_item("kind", "left")?;
                        d.set_item("tick", tick)?;
                        d.set_item("modules", modules)?;
                        d.set_item("lost_tasks", lost_tasks)?;
                        d.set_item("asked", asked)?;
                    }
                    ModuleEvent::Refused {
                        tick,
                        module,
                        reason,
                    } => {
                        d.set_item("kind", "refused")?;
                        d.set_item("tick", tick)?;
                        d.set_item("module", module)?;
                        d.set_item("reason", reason)?;
                    }
                }
                Ok(d)
            })
            .collect()
    }

    /// After a `FaultError`: every PCU commands zero velocity, takes the
    /// poses again, and the runtime runs on (until then every call but
    /// `close()` raises `FaultError` saying the runtime faulted). For a
    /// robot of modules after a module was lost with `on_loss="stop"`: the
    /// modules that remain run from the next tick. Raises if it cannot (a
    /// worker that is gone: close the runtime).
    fn recover(&mut self, py: Python<'_>) -> PyResult<()> {
        let inner = self.inner.get_mut()?.as_mut();
        let inner = inner.ok_or_else(|| to_py(Error::Closed))?;
        let inner = SameThread(inner);
        py.detach(move || match inner.take() {
            Inner::Fixed(r) => r.recover(),
            Inner::Modules(m) => m.recover(),
        })
        .map_err(to_py)
    }

    /// The robot it runs.
    #[getter]
    fn robot(&self) -> PyResult<crate::robot::PyRobot> {
        Ok(crate::robot::PyRobot::of(self.structure()?.clone()))
    }

    /// The port the live view listens on (None without one).
    #[getter]
    fn live_port(&self) -> PyResult<Option<u16>> {
        let recorder = self.recorder.get()?.as_ref();
        Ok(recorder.and_then(|r| r.telemetry().live_port()))
    }

    /// Degrees of freedom.
    #[getter]
    fn dof(&self) -> PyResult<usize> {
        Ok(self.structure()?.dof())
    }

    /// True once `close()` ran (or the `with` block ended).
    #[getter]
    fn closed(&self) -> PyResult<bool> {
        Ok(self.inner.get()?.is_none())
    }

    /// Sets every joint's position `(dof,)` and sends the poses down.
    fn set_positions(&mut self, py: Python<'_>, q: &Bound<'_, PyAny>) -> PyResult<()> {
        let q = vector(q, "q", Some(self.structure()?.dof()))?;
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

    /// The root's `γ` of the last tick: its optimal cost (summed over the
    /// priority levels).
    #[getter]
    fn cost(&mut self) -> PyResult<f64> {
        Ok(self.handle()?.gamma())
    }

    /// Each priority level's optimal cost in the last tick, `(L,)`, level 1
    /// first (ALGORITHM.md §10; the lowest's with the damping).
    #[getter]
    fn level_costs<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(PyArray1::from_slice(py, self.handle()?.gammas()))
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
    /// (m), `orientation_error` (rad), `converged`, `unreachable`, `speed`
    /// (the largest joint speed of the last tick), `held` (joint-ticks that
    /// ended with a joint held at a bound), `sweeps` and per task (`tasks`)
    /// its errors, `reached` and the tick it was reached at.
    /// Ctrl-C stops the robot (every joint at zero velocity) and raises
    /// `KeyboardInterrupt`.
    #[pyo3(signature = (
        poses,
        dt = ControlLoop::DEFAULT.period,
        gain = ControlLoop::DEFAULT.gain,
        max_ticks = Goal::DEFAULT_MAX_TICKS as i64,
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
        max_ticks: i64,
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
        let aims = aims(&poses, "poses", false)?;
        let max_ticks = u64::try_from(max_ticks).map_err(|_| {
            invalid(
                "max_ticks",
                format!("expected a count >= 0, got {max_ticks}"),
            )
        })?;
        let goal = Goal::new(tol, tol_o, max_ticks);
        let (mut signal, mut changes) = (None, Vec::new());
        let control = control(dt, gain, max_speed, max_rate);
        let r = self.run_session(py, control, |s| {
            s.reach(&aims, &goal, |st| {
                changes.extend_from_slice(st.changes);
                interruptible(st.tick, &mut signal)
            })
        });
        self.events.extend(changes);
        let r = r?;
        if let Some(e) = signal {
            return Err(e);
        }
        let d = PyDict::new(py);
        d.set_item("ticks", r.ticks)?;
        d.set_item("position_error", r.position_error)?;
        d.set_item("orientation_error", r.orientation_error)?;
        d.set_item("converged", r.converged)?;
        d.set_item("unreachable", r.unreachable)?;
        d.set_item("speed", r.speed)?;
        d.set_item("held", r.held)?;
        d.set_item("sweeps", sweeps(py, &r.sweeps, r.ticks)?)?;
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
    /// `held`, and per task (`tasks`) the largest and RMS position error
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
        if !(settle.is_finite() && settle >= 0.0) {
            return Err(invalid(
                "settle",
                format!("expected seconds >= 0, got {settle}"),
            ));
        }
        let aims = aims(&items, "trajectories", true)?;
        let ticks = (duration / dt).round() as u64;
        let (mut signal, mut changes) = (None, Vec::new());
        let control = control(dt, gain, max_speed, max_rate);
        let r = self.run_session(py, control, |s| {
            s.track(&aims, ticks, settle, |st| {
                changes.extend_from_slice(st.changes);
                interruptible(st.tick, &mut signal)
            })
        });
        self.events.extend(changes);
        let r = r?;
        if let Some(e) = signal {
            return Err(e);
        }
        let d = PyDict::new(py);
        d.set_item("ticks", r.ticks)?;
        d.set_item("held", r.held)?;
        d.set_item("sweeps", sweeps(py, &r.sweeps, r.ticks)?)?;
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
        self.run_recorded(py, |d| d.stop())
    }

    /// Fault injection, to test how a controller handles a fault: the PCU
    /// named `pcu` (as in the network) sends NaN in its next up message
    /// (`"non_finite"`), panics (`"panic"`) or falls silent (`"silence"`).
    fn _inject(&mut self, py: Python<'_>, pcu: &str, what: &str) -> PyResult<()> {
        let what = match what {
            "non_finite" => dpik_core::Injection::NonFinite,
            "panic" => dpik_core::Injection::Panic,
            "silence" => dpik_core::Injection::Silence,
            other => {
                return Err(invalid(
                    "what",
                    format!("unknown fault '{other}': use non_finite, panic or silence"),
                ))
            }
        };
        self.run(py, |rt| rt.inject(pcu, what))
    }

    /// Locks (`True`) or frees a joint by name.
    fn set_locked(&mut self, py: Python<'_>, joint: &str, locked: bool) -> PyResult<()> {
        self.run(py, |rt| rt.set_locked(joint, locked))
    }

    /// The most sweeps a tick of joint bounds may run (at least 1; 16
    /// unless set): a tick that runs out moves at the last feasible point
    /// (counted in `reach`'s and `track`'s `sweeps`).
    fn set_max_sweeps(&mut self, py: Python<'_>, sweeps: u32) -> PyResult<()> {
        self.run(py, |rt| rt.set_max_sweeps(sweeps))
    }

    /// Statistics of the run so far: `ticks`, tick latency `latency_p50_us`,
    /// `latency_p99_us`, `latency_max_us` (µs), `messages_per_tick`,
    /// `bytes_per_tick`, `up_bytes` and `down_bytes` (message sizes),
    /// `coupled_messages_per_tick` and `coupled_bytes` (relative tasks'
    /// coupled messages, among the messages, and their size),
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
        let coupled: u64 = (s.coupled_per_pcu.iter())
            .map(|&(u, d)| u64::from(u) + u64::from(d))
            .sum();
        d.set_item("coupled_messages_per_tick", coupled)?;
        d.set_item("coupled_bytes", s.coupled_bytes)?;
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
        let closed = match self.inner.get_mut()?.take() {
            Some(rt) => {
                let rt = SameThread(rt);
                py.detach(move || rt.take().close()).map_err(to_py)
            }
            None => Ok(()),
        };
        // The log is finished even if the runtime could not be cleaned.
        let finished = match self.recorder.get_mut()?.take() {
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
        let state = match self.inner.get() {
            Ok(Some(_)) => "running",
            Ok(None) => "closed",
            Err(_) => "of another thread",
        };
        let dof = self.structure().map_or(self.structure.dof(), |s| s.dof());
        format!("Runtime(dof={dof}, tasks={}, {state})", self.tasks.len())
    }
}

/// A run's sweeps of its bounds (ALGORITHM.md §12) as Python's `Sweeps`:
/// `mean` and `max` per tick, and `exhausted`, the ticks that ran out.
fn sweeps<'py>(
    py: Python<'py>,
    count: &dpik::runtime::SweepCount,
    ticks: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("mean", count.mean(ticks))?;
    d.set_item("max", count.max)?;
    d.set_item("exhausted", count.exhausted)?;
    Ok(d)
}
