use dpik_core::FaultKind;
use std::path::PathBuf;

/// Everything dpik-runtime refuses, with the names and values the user needs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The URDF file cannot be read.
    #[error("cannot read URDF file '{}': {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not well-formed XML.
    #[error("{file}:{line}:{column}: malformed XML: {message}")]
    Xml {
        /// The file (or `<string>`).
        file: String,
        /// Line of the error.
        line: u32,
        /// Column of the error.
        column: u32,
        /// What the XML parser says.
        message: String,
    },
    /// The XML is not a URDF robot, or a joint element is not valid URDF.
    #[error("{file}: invalid URDF: {message}")]
    Urdf {
        /// The file.
        file: String,
        /// What is wrong.
        message: String,
    },
    /// A joint element that is not valid URDF (urdf-rs's reason).
    #[error("{file}:{line}: joint '{joint}': invalid URDF: {message}")]
    UrdfJoint {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// What is wrong.
        message: String,
        /// Line of the joint.
        line: u32,
    },
    /// A joint names a link that does not exist.
    #[error("{file}:{line}: joint '{joint}' refers to unknown {role} link '{link}'")]
    UnknownLink {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// "parent" or "child".
        role: &'static str,
        /// The missing link.
        link: String,
        /// Line of the joint.
        line: u32,
    },
    /// More than one link is no joint's child.
    #[error("{file}: several root links {roots:?}: a URDF tree has exactly one link that is no joint's child")]
    SeveralRoots {
        /// The file.
        file: String,
        /// The links without a parent joint.
        roots: Vec<String>,
    },
    /// The joints form a cycle (or a link has two parent joints).
    #[error("{file}: the joints form a cycle through link '{link}'{detail}")]
    Cycle {
        /// The file.
        file: String,
        /// A link on the cycle.
        link: String,
        /// More about it.
        detail: String,
    },
    /// A joint of a type dpik cannot drive.
    #[error("{file}:{line}: joint '{joint}' is {kind}; dpik drives revolute, continuous and prismatic joints and folds fixed ones")]
    UnsupportedJoint {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// Its type.
        kind: String,
        /// Line of the joint.
        line: u32,
    },
    /// A movable joint's axis has zero length.
    #[error("{file}:{line}: joint '{joint}' has a zero-length axis")]
    ZeroAxis {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// Line of the joint.
        line: u32,
    },
    /// A number in the file is NaN or infinite where it must be finite.
    #[error("{file}:{line}: joint '{joint}': {field} is not finite ({value})")]
    NonFinite {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// Which number: "origin xyz", "origin rpy", "axis", "limit lower", …
        field: &'static str,
        /// The value read.
        value: f64,
        /// Line of the joint.
        line: u32,
    },
    /// A joint's limits that no joint can have.
    #[error("{file}:{line}: joint '{joint}': {reason}")]
    BadLimits {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// What is wrong, with the values.
        reason: String,
        /// Line of the joint.
        line: u32,
    },
    /// Two links or two joints share a name.
    #[error("{file}:{line}: duplicate {element} name '{name}' (first at line {first})")]
    DuplicateName {
        /// The file.
        file: String,
        /// "link" or "joint".
        element: &'static str,
        /// The name.
        name: String,
        /// Line of the first.
        first: u32,
        /// Line of the second.
        line: u32,
    },
    /// A link name that the structure does not have.
    #[error("unknown link '{link}'; the links are: {known}")]
    NoSuchLink {
        /// The name asked for.
        link: String,
        /// The links there are.
        known: String,
    },
    /// A joint name that the structure does not have.
    #[error("unknown joint '{joint}'; the joints are: {known}")]
    NoSuchJoint {
        /// The name asked for.
        joint: String,
        /// The joints there are.
        known: String,
    },
    /// A task index past the tasks given.
    #[error("task {index} does not exist; there are {count} tasks")]
    NoSuchTask {
        /// Index asked for.
        index: usize,
        /// Tasks there are.
        count: usize,
    },
    /// A task whose link left with its module.
    #[error("task {index} on link '{link}' was lost with its module (the link is gone)")]
    TaskLost {
        /// Index of the task, as given.
        index: usize,
        /// Its link.
        link: String,
    },
    /// A relative task between a body and itself.
    #[error("task {index} on link '{link}' is relative to '{other}', which is on the same body (the relative twist is always 0)")]
    RelativeToItself {
        /// Index of the task.
        index: usize,
        /// Its link.
        link: String,
        /// The other link.
        other: String,
    },
    /// Two relative tasks whose coupled paths share a PCU.
    #[error("relative tasks {first} ('{first_links}') and {second} ('{second_links}') share PCU '{pcu}' on their coupled paths; dpik solves relative tasks whose paths (from the deepest common ancestor to both bodies) share no PCU")]
    RelativeOverlap {
        /// Index of the first task.
        first: usize,
        /// Its links, `a ↔ b`.
        first_links: String,
        /// Index of the second task.
        second: usize,
        /// Its links.
        second_links: String,
        /// A PCU on both tasks' paths.
        pcu: String,
    },
    /// A task the core refuses.
    #[error("task {index} on link '{link}': {source}")]
    Task {
        /// Index of the task.
        index: usize,
        /// Its link.
        link: String,
        /// Why.
        source: dpik_core::Error,
    },
    /// A joint value the core refuses.
    #[error("joint '{joint}': {source}")]
    Joint {
        /// The joint.
        joint: String,
        /// Why.
        source: dpik_core::Error,
    },
    /// A vector of the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Dimension {
        /// What it is ("joint positions", "damping", …).
        what: &'static str,
        /// Length wanted.
        expected: usize,
        /// Length given.
        got: usize,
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
    /// The transport failed (shared memory, a channel).
    #[error("transport: {0}")]
    Transport(#[from] crate::transport::TransportError),
    /// The ports of a PCU (or of the handle) could not be made.
    #[error("transport: cannot make the ports of PCU '{pcu}': {source}")]
    Ports {
        /// The PCU.
        pcu: String,
        /// Why.
        source: crate::transport::TransportError,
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
    /// A module file, a plug or a set of modules that cannot form a robot.
    #[error("{}: {reason}", module_at(module, file))]
    Module {
        /// The module ('' where the problem is not one module's).
        module: String,
        /// Its file (or the `plugs.toml`; '' if none).
        file: String,
        /// What is wrong, naming the connector and the other module.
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
    /// The MCAP log could not be written.
    #[error("MCAP log '{}': {message}", path.display())]
    Log {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A live view's address that is not `HOST:PORT`.
    #[error("live view address '{addr}': expected HOST:PORT, such as 127.0.0.1:8765")]
    LiveAddress {
        /// The address given.
        addr: String,
    },
    /// The live view could not be served.
    #[error("live view at '{addr}': {message}")]
    Live {
        /// The address asked for.
        addr: String,
        /// What went wrong.
        message: String,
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
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// How an error names a module and its file.
fn module_at(module: &str, file: &str) -> String {
    match (module.is_empty(), file.is_empty()) {
        (false, false) => format!("module '{module}' ({file})"),
        (false, true) => format!("module '{module}'"),
        (true, false) => file.to_string(),
        (true, true) => "modules".to_string(),
    }
}
