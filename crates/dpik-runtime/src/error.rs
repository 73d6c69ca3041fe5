use dpik_core::FaultKind;

/// Everything dpik-runtime refuses or fails at, with the names and values
/// the user needs; what the model refuses (a robot's files, names, tasks)
/// is a [`dpik_model::Error`] inside.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The robot, a name or a task the model refuses.
    #[error(transparent)]
    Model(#[from] dpik_model::Error),
    /// A task whose link left with its module.
    #[error("task {index} on link '{link}' was lost with its module (the link is gone)")]
    TaskLost {
        /// Index of the task, as given.
        index: usize,
        /// Its link.
        link: String,
    },
    /// A call on a runtime that faulted and was not recovered.
    #[error(
        "the runtime faulted at tick {tick} (PCU '{pcu}': {kind}); every joint is at zero velocity until recover() (or close())"
    )]
    Faulted {
        /// The tick of the fault.
        tick: u64,
        /// The PCU that raised it.
        pcu: String,
        /// What happened.
        kind: FaultKind,
    },
    /// A PCU raised a fault during a tick; every joint commanded zero velocity.
    #[error(
        "tick {tick}: PCU '{pcu}' raised a fault: {kind}; every joint commanded zero velocity"
    )]
    Fault {
        /// The tick.
        tick: u64,
        /// The PCU that raised it.
        pcu: String,
        /// What happened.
        kind: FaultKind,
    },
    /// A number out of its range.
    #[error("{what}: got {value}")]
    Value {
        /// What it is and what it must be.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// Tasks at several priority levels in the information form.
    #[error(
        "tasks at {levels} priority levels need the square-root form (ALGORITHM.md §10): \
         in the information form, the rounding of a level already met is above the rank rule"
    )]
    InformationForm {
        /// The network's levels.
        levels: usize,
    },
    /// The transport failed (shared memory, a channel).
    #[error("transport: {0}")]
    Transport(#[from] dpik_transport::TransportError),
    /// The ports of a PCU (or of the handle) could not be made.
    #[error("transport: cannot make the ports of PCU '{pcu}': {source}")]
    Ports {
        /// The PCU.
        pcu: String,
        /// Why.
        source: dpik_transport::TransportError,
    },
    /// A PCU's thread could not be started.
    #[error("cannot start the thread of PCU '{pcu}': {source}")]
    Spawn {
        /// The PCU.
        pcu: String,
        /// Why.
        source: std::io::Error,
    },
    /// A placement that cannot be built as asked.
    #[error("placement '{placement}': {reason}")]
    Placement {
        /// The placement.
        placement: String,
        /// Why not.
        reason: String,
    },
    /// Modules of a running robot are gone, and the policy is to stop.
    #[error("tick {tick}: module(s) {} gone; every joint commands zero velocity until recover()", modules.join(", "))]
    ModulesLost {
        /// The tick that did not run.
        tick: u64,
        /// The modules gone (lost, or below one lost).
        modules: Vec<String>,
    },
    /// A worker process could not be started, or did not come up.
    #[error("worker {worker} ({program}): {reason}")]
    Worker {
        /// The worker (its part's index).
        worker: usize,
        /// The program it was started as.
        program: String,
        /// What went wrong.
        reason: String,
    },
    /// This process, run as a worker, cannot take its part.
    #[error("this worker: {reason}")]
    WorkerInput {
        /// What is wrong.
        reason: String,
    },
    /// A worker process died or stopped during a tick.
    #[error("tick {tick}: worker {worker} ({at}) {state}; its first silent PCU is '{pcu}'; every other joint commanded zero velocity")]
    WorkerLost {
        /// The tick.
        tick: u64,
        /// The worker (its part's index).
        worker: usize,
        /// Where it ran: `process PID`, or `zenoh ENDPOINT`.
        at: String,
        /// "exited with …", "was killed by signal …", "is stopped", "is gone
        /// from Zenoh …", "fell silent".
        state: String,
        /// Its first PCU that fell silent.
        pcu: String,
    },
    /// PCU threads ended in a panic (found when the runtime closed).
    #[error("the threads of PCUs {pcus:?} ended in a panic")]
    Panicked {
        /// Their PCUs.
        pcus: Vec<String>,
    },
    /// The runtime was closed.
    #[error("the runtime is closed")]
    Closed,
    /// The start (or a recovery) was interrupted by its
    /// [`Interrupt`](crate::runtime::Interrupt); what had started is shut down.
    #[error("interrupted while the runtime {during}; what had started is shut down")]
    Interrupted {
        /// "started its workers", "made its first pose pass", …
        during: &'static str,
    },
    /// A PCU refused a command, and why.
    #[error("PCU '{pcu}' refused the command: {source}")]
    Refused {
        /// The PCU.
        pcu: String,
        /// Its reason.
        source: dpik_core::Error,
    },
    /// A closed loop whose gains or speed bounds the core refuses.
    #[error("closed loop: {source}")]
    Control {
        /// Why.
        source: dpik_core::Error,
    },
    /// Collision rows that cannot be kept as asked (ALGORITHM.md §12).
    #[error("collision rows: {reason}")]
    Rows {
        /// Why not.
        reason: String,
    },
    /// What records the run (an MCAP log, a live view) failed; the run
    /// stopped.
    #[error("{0}")]
    Recording(Box<dyn std::error::Error + Send + Sync>),
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
