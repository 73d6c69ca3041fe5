use std::path::PathBuf;

/// Everything dpik-model refuses: a robot's files, names, tasks and values,
/// with the names and values the user needs.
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
    /// Limits given for a joint that no joint can have.
    #[error("joint '{joint}': {reason}")]
    InvalidLimits {
        /// The joint.
        joint: String,
        /// What is wrong, with the values.
        reason: String,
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
    /// A link's `<collision>` element, or the mesh it names, cannot be used.
    #[error("{file}: link '{link}': collision geometry: {message}")]
    Collision {
        /// The URDF file (or `<string>`).
        file: String,
        /// The link.
        link: String,
        /// What is wrong, naming the element, value or mesh file.
        message: String,
    },
    /// A constrained tick that cannot be posed or solved: bounds or rows that
    /// cannot be used, no feasible velocity, or the QP solver's failure.
    #[error("constrained tick: {message}")]
    Qp {
        /// What is wrong, naming the joint, row or value.
        message: String,
    },
    /// A scene of obstacles that cannot be used.
    #[error("{file}: {}{message}", if obstacle.is_empty() { String::new() } else { format!("obstacle '{obstacle}': ") })]
    Scene {
        /// The scene file (or `<string>`, or `<python>`).
        file: String,
        /// The obstacle ('' where the problem is not one obstacle's).
        obstacle: String,
        /// What is wrong, naming the field and value.
        message: String,
    },
    /// Self-collision pairs that cannot be used (an SRDF, or a list).
    #[error("{file}: collision pairs: {message}")]
    Pairs {
        /// The SRDF file (or `<string>`, `<list>`).
        file: String,
        /// What is wrong, naming the link.
        message: String,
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
