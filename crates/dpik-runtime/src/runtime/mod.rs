//! The actor runtime: one actor per PCU (joint PCUs, Y nodes, the root), each
//! seeing only its own parameters, exchanging the fixed-size `Up` and `Down`
//! messages. A [`Placement`] puts the actors on worker threads, each running
//! a connected part of the structure: inside a worker the messages are
//! handed over in memory, between workers they take a
//! [`Transport`](dpik_transport) — iceoryx2 shared memory by default,
//! in-process channels as the baseline. Every tick runs the very PCU code of
//! `dpik-core` on the very messages of the [`Sequential`](crate::Sequential)
//! executor, so its results are the same, bit for bit, on every placement.

mod actor;
mod blame;
pub mod discovery;
mod handle;
mod hosts;
mod latency;
pub mod modular;
mod placement;
mod process;
mod spawn;
mod worker;

pub use dpik_core::Injection;
pub use handle::Runtime;
pub use hosts::{serve, HostPlan, HostWorker, Site};
pub use placement::{Parts, Placement};
pub use process::{check_worker_part, worker_main};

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
    /// may then connect to it), e.g. `tcp/0.0.0.0:7447`.
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoints the handle connects to, beside its workers'.
    pub zenoh_connect: Vec<String>,
    /// Asked every [`Interrupt::POLL`] while the runtime starts (its workers
    /// coming up, its first pose pass), while [`Runtime::recover`] waits and
    /// while [`Modular`](modular::Modular) looks for its modules: when it
    /// says so, the wait ends with
    /// [`Error::Interrupted`](crate::Error::Interrupted) and what had started
    /// is shut down. `None`: those waits are bounded by their timeouts only.
    pub interrupt: Option<Interrupt>,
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
        }
    }
}

/// Per-run statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Stats {
    /// Ticks completed.
    pub ticks: u64,
    /// Tick latency percentiles over the run (µs, to within 1%: counted in
    /// a histogram of constant size): from the handle's start of the tick
    /// to the last PCU's report.
    pub latency_p50_us: f64,
    /// 99th percentile (µs).
    pub latency_p99_us: f64,
    /// Largest (µs).
    pub latency_max_us: f64,
    /// Messages sent per tick, all PCUs (the same every tick).
    pub messages_per_tick: u64,
    /// Bytes sent per tick, all PCUs.
    pub bytes_per_tick: u64,
    /// Per PCU (network order), messages sent per tick: (up, down), a
    /// relative task's coupled messages counted by the way they went.
    pub messages_per_pcu: Vec<(u32, u32)>,
    /// Per PCU, of them, the coupled messages of relative tasks
    /// (ALGORITHM.md §9): (up, down; the coupling pass counted as down).
    pub coupled_per_pcu: Vec<(u32, u32)>,
    /// Up message size (bytes).
    pub up_bytes: usize,
    /// Down message size (bytes).
    pub down_bytes: usize,
    /// Coupled message size (bytes).
    pub coupled_bytes: usize,
    /// Where the PCUs ran.
    pub placement: Placement,
    /// Workers (threads, processes, workers on other hosts).
    pub workers: usize,
    /// The transport between the workers of the handle's host (Zenoh when
    /// every worker is on another host).
    pub transport: TransportKind,
    /// Edges of the structure whose two PCUs share a worker: their messages
    /// are handed over in memory.
    pub edges_in_memory: usize,
    /// Edges between two workers: their messages take a transport.
    pub edges_transported: usize,
    /// Those of them with an end on another host: Zenoh carries them (the
    /// others take `transport`).
    pub edges_over_zenoh: usize,
    /// Ticks with a period (dt > 0) whose latency exceeded it.
    pub missed_periods: u64,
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
