//! What a transport refuses or fails at.

use dpik_core::DecodeError;

/// A transport failure: what failed, on which service or PCU, and the
/// underlying error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {op} on '{service}': {source}")]
    Iceoryx2 {
        /// What was done.
        op: Op,
        /// The service (or node) it was done on.
        service: String,
        /// iceoryx2's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A Zenoh call failed.
    #[error("zenoh: {op} on '{key}': {message}")]
    Zenoh {
        /// What was done.
        op: Op,
        /// The key expression (or endpoints) it was done on.
        key: String,
        /// Zenoh's error.
        message: String,
    },
    /// Bytes that came on `service` (an iceoryx2 service, a Zenoh key) are
    /// no message.
    #[error("malformed message on '{service}': {reason}")]
    Decode {
        /// The service or key.
        service: String,
        /// What is wrong with them.
        reason: Malformed,
    },
    /// The transport's folder could not be made.
    #[error("cannot create '{}': {source}", path.display())]
    Io {
        /// The folder.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The other end of an in-process channel is gone (or its lock was
    /// poisoned by a panic).
    #[error("in-process transport: the other end of the {what}{} is gone", pcu.map(|p| format!(" of PCU {p}")).unwrap_or_default())]
    Disconnected {
        /// Which channel ("inbox", "report queue", …).
        what: &'static str,
        /// Whose, where it belongs to one PCU.
        pcu: Option<usize>,
    },
    /// A worker's ports were asked for twice.
    #[error("the ports of worker {part} were made twice")]
    PortsTaken {
        /// The worker's part.
        part: usize,
    },
    /// The runtime was closed.
    #[error("the runtime is closed")]
    Closed,
}

/// What a transport did when it failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Op {
    /// Made an iceoryx2 node.
    CreateNode,
    /// Set the iceoryx2 prefix of a runtime's files.
    SetPrefix,
    /// Set the iceoryx2 root path of a runtime's files.
    SetRootPath,
    /// Named an iceoryx2 service.
    NameService,
    /// Opened or created an iceoryx2 service.
    OpenService,
    /// Made a publisher.
    CreatePublisher,
    /// Made a subscriber.
    CreateSubscriber,
    /// Made an iceoryx2 notifier.
    CreateNotifier,
    /// Made an iceoryx2 listener.
    CreateListener,
    /// Sent a message.
    Send,
    /// Took what arrived.
    Receive,
    /// Woke a listener.
    Notify,
    /// Waited for what arrives.
    Wait,
    /// Made an eventfd to be woken by.
    MakeEventfd,
    /// Configured a Zenoh session.
    Configure,
    /// Opened a Zenoh session.
    OpenSession,
    /// Declared a Zenoh publisher.
    DeclarePublisher,
    /// Declared a Zenoh subscriber.
    DeclareSubscriber,
    /// Declared a Zenoh queryable.
    DeclareQueryable,
    /// Declared a Zenoh liveliness token.
    DeclareLivelinessToken,
    /// Declared a Zenoh liveliness subscriber.
    DeclareLivelinessSubscriber,
    /// Asked for the liveliness tokens of a key expression.
    LivelinessGet,
    /// Sent a Zenoh query.
    Get,
    /// Put a Zenoh sample.
    Put,
    /// Asked a publisher whether a subscriber matches.
    MatchingStatus,
    /// Waited for a subscriber to match.
    WaitForSubscriber,
    /// Sent a command to a PCU.
    Command,
}

impl std::fmt::Display for Op {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Op::CreateNode => "create node",
            Op::SetPrefix => "set prefix",
            Op::SetRootPath => "set root path",
            Op::NameService => "name service",
            Op::OpenService => "open or create service",
            Op::CreatePublisher => "create publisher",
            Op::CreateSubscriber => "create subscriber",
            Op::CreateNotifier => "create notifier",
            Op::CreateListener => "create listener",
            Op::Send => "send",
            Op::Receive => "receive",
            Op::Notify => "notify",
            Op::Wait => "wait",
            Op::MakeEventfd => "make an eventfd",
            Op::Configure => "configure",
            Op::OpenSession => "open session",
            Op::DeclarePublisher => "declare publisher",
            Op::DeclareSubscriber => "declare subscriber",
            Op::DeclareQueryable => "declare queryable",
            Op::DeclareLivelinessToken => "declare liveliness token",
            Op::DeclareLivelinessSubscriber => "declare liveliness subscriber",
            Op::LivelinessGet => "liveliness get",
            Op::Get => "get",
            Op::Put => "put",
            Op::MatchingStatus => "matching status",
            Op::WaitForSubscriber => "wait for a subscriber",
            Op::Command => "command",
        })
    }
}

/// Why bytes that came over a transport are no message.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Malformed {
    /// Their framing is wrong (what, with the length).
    Frame(String),
    /// A frame whose content is not a message of its kind (a command, a
    /// report, an up message whose cost is in no form).
    Content(DecodeError),
}

impl std::fmt::Display for Malformed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Malformed::Frame(what) => f.write_str(what),
            Malformed::Content(e) => e.fmt(f),
        }
    }
}

/// Context for an iceoryx2 result: `.on(Op::Send, &service)?`.
pub(crate) trait On<T> {
    /// The error, as a [`TransportError::Iceoryx2`] saying what was done on
    /// which service.
    fn on(self, op: Op, service: &str) -> TResult<T>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> On<T> for std::result::Result<T, E> {
    fn on(self, op: Op, service: &str) -> TResult<T> {
        self.map_err(|e| TransportError::Iceoryx2 {
            op,
            service: service.to_string(),
            source: Box::new(e),
        })
    }
}

/// Shorthand.
pub type TResult<T> = std::result::Result<T, TransportError>;
