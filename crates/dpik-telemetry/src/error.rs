use std::path::PathBuf;

/// What the telemetry of a run (its MCAP log, its live view) refuses or
/// fails at.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// What the model refuses (joint positions of the wrong length).
    #[error(transparent)]
    Model(#[from] dpik_model::Error),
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
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// A recording that failed stops the run it records: to its driver, the
/// error is the runtime's [`dpik_runtime::Error::Recording`].
impl From<Error> for dpik_runtime::Error {
    fn from(e: Error) -> dpik_runtime::Error {
        dpik_runtime::Error::Recording(Box::new(e))
    }
}
