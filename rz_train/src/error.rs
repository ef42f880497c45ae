//! Errors of the training CLI library, each carrying what the user needs to fix it.

use std::path::PathBuf;
use thiserror::Error;

/// Everything that can fail outside the pure core.
#[derive(Debug, Error)]
pub enum TrainError {
    /// A core error (bad config value, dimension mismatch...).
    #[error(transparent)]
    Core(#[from] rz_core::CoreError),
    /// A run folder, adversary folder or config file could not be read or written (see
    /// [`rz_store`]).
    #[error(transparent)]
    Store(#[from] rz_store::StoreError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A JSON file is malformed or has unknown or mistyped keys.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message (names the offending key).
        message: String,
    },
    /// A checkpoint folder is missing or incomplete.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An adversary folder is missing, incomplete or does not fit the agent.
    #[error("adversary {path}: {reason}")]
    Adversary {
        /// The folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A bag could not be written or read, or its content does not fit the run.
    #[error("bag {path}: {message}")]
    Bag {
        /// The bag file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Drawing a plot failed.
    #[error("plot {path}: {message}")]
    Plot {
        /// The PNG.
        path: PathBuf,
        /// The cause.
        message: String,
    },
}

/// Attaches a path to an I/O error.
pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> TrainError {
    let path = path.into();
    move |source| TrainError::Io { path, source }
}
