//! How a runtime runs: its [`Options`], the transport between its workers
//! ([`TransportKind`]), and the question its long waits ask ([`Interrupt`]).

use super::placement::Placement;
use std::time::Duration;

/// Which transport carries the PCUs' messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum TransportKind {
    /// iceoryx2 inter-process shared-memory services (the default).
    Iceoryx2,
    /// Plain in-process channels.
    InProcess,
    /// Zenoh: what a placement file's workers take between them, whatever
    /// `transport` says.
    Zenoh,
}

impl std::str::FromStr for TransportKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "iceoryx2" => Ok(TransportKind::Iceoryx2),
            "inproc" => Ok(TransportKind::InProcess),
            other => Err(format!(
                "unknown transport '{other}': use iceoryx2, inproc (or sequential for the demo)"
            )),
        }
    }
}

/// How a runtime runs.
#[derive(Clone, Debug)]
pub struct Options {
    /// Where the PCUs run.
    pub placement: Placement,
    /// The transport between workers.
    pub transport: TransportKind,
    /// How long a PCU waits for a neighbour's message once its tick began
    /// before it raises a timeout fault. The handle gives a tick twice that.
    pub deadline: Duration,
    /// Pin worker `k`'s thread to CPU `cpus[k % cpus.len()]` (None: the
    /// kernel places them; with placement `pcu`, worker `k` is PCU `k`). A
    /// tick along a chain is sequential: one CPU for all avoids cross-CPU
    /// wake-ups.
    pub cpus: Option<Vec<usize>>,
    /// The program (and its first arguments) that runs a worker process of
    /// placement `processes:N`, given its part on standard input; `None`:
    /// this executable with the argument `worker` (right for `dpik`).
    pub worker_program: Option<Vec<std::ffi::OsString>>,
    /// Zenoh endpoints the handle listens on (a placement file's workers
    /// may then connect to it), e.g. `tcp/192.168.1.10:7447` (an address
    /// of the robot's own network: no credentials guard the sessions yet).
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoints the handle connects to, beside its workers'.
    pub zenoh_connect: Vec<String>,
    /// Asked every [`Interrupt::POLL`] while the runtime starts (its workers
    /// coming up, its first pose pass), while [`Runtime::recover`](super::Runtime::recover) waits and
    /// while [`Modular`](super::modular::Modular) looks for its modules: when it
    /// says so, the wait ends with
    /// [`Error::Interrupted`](crate::Error::Interrupted) and what had started
    /// is shut down. `None`: those waits are bounded by their timeouts only.
    pub interrupt: Option<Interrupt>,
    /// The most sweeps a tick of joint bounds may run (ALGORITHM.md §12;
    /// at least 1): a tick that runs out moves at the last feasible point
    /// and says so.
    pub max_sweeps: u32,
}

/// A question a long wait asks now and then: "should I give up?" (Python
/// asks whether Ctrl-C was pressed; a program may read a signal's flag).
#[derive(Clone)]
pub struct Interrupt(std::sync::Arc<dyn Fn() -> bool + Send + Sync>);

impl Interrupt {
    /// How often a wait asks.
    pub const POLL: Duration = Duration::from_millis(50);

    /// The interrupt that asks `asked`.
    pub fn new(asked: impl Fn() -> bool + Send + Sync + 'static) -> Interrupt {
        Interrupt(std::sync::Arc::new(asked))
    }

    /// The interrupt that says so once `flag` is set.
    pub fn flag(flag: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Interrupt {
        Interrupt::new(move || flag.load(std::sync::atomic::Ordering::SeqCst))
    }

    /// Whether to give up now.
    pub fn asked(&self) -> bool {
        (self.0)()
    }

    /// [`Interrupt::asked`] of an optional interrupt (never, without one).
    pub(crate) fn asked_of(i: Option<&Interrupt>) -> bool {
        i.is_some_and(Interrupt::asked)
    }
}

impl std::fmt::Debug for Interrupt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Interrupt")
    }
}

impl Options {
    /// The deadline unless told: 500 ms, far above any tick's latency on a
    /// loaded machine (a few ms), short enough that a dead PCU stops the
    /// robot within a second.
    pub const DEFAULT_DEADLINE: Duration = Duration::from_millis(500);
    /// The longest deadline taken: an hour (a PCU silent for longer is dead
    /// for any robot).
    pub const MAX_DEADLINE: Duration = Duration::from_secs(3600);
}

impl Default for Options {
    fn default() -> Options {
        Options {
            placement: Placement::default(),
            transport: TransportKind::Iceoryx2,
            deadline: Options::DEFAULT_DEADLINE,
            cpus: None,
            worker_program: None,
            zenoh_listen: Vec::new(),
            zenoh_connect: Vec::new(),
            interrupt: None,
            max_sweeps: dpik_core::Root::MAX_SWEEPS,
        }
    }
}

impl std::fmt::Display for TransportKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::InProcess => "inproc",
            TransportKind::Zenoh => "zenoh",
        })
    }
}
