//! The storage error: every variant names the file or folder and says what was wrong with it.

use std::path::{Path, PathBuf};
use thiserror::Error;

/// Everything that can fail reading or writing a run folder, an adversary folder or a config
/// file. The messages are the ones `rz_train` has always printed.
#[derive(Debug, Error)]
pub enum StoreError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A JSON file is malformed, has unknown or mistyped keys, or could not be serialised.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message (names the offending key).
        message: String,
    },
    /// The core rejected a value read from the file (a config value out of range, a
    /// normaliser of the wrong size...) or failed producing one to write (the optimiser's
    /// state). The message is the core's own, as `rz_train` has always printed it.
    #[error("{error}")]
    Core {
        /// The file or folder the value belongs to.
        path: PathBuf,
        /// What the core said.
        error: rz_core::CoreError,
    },
    /// A run folder's checkpoint is missing, incomplete, of another format or does not match
    /// its config.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The folder or file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An adversary folder is missing, incomplete, of another format or does not fit the agent.
    #[error("adversary {path}: {reason}")]
    Adversary {
        /// The folder or file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A baseline agent folder (`rz_train baseline`) is missing, incomplete or of another
    /// format.
    #[error("baseline agent {path}: {reason}")]
    Baseline {
        /// The folder or file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl StoreError {
    /// The file or folder the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Self::Io { path, .. }
            | Self::Json { path, .. }
            | Self::Core { path, .. }
            | Self::Checkpoint { path, .. }
            | Self::Adversary { path, .. }
            | Self::Baseline { path, .. } => path,
        }
    }
}

/// Attaches `path` to an I/O error.
pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Attaches `path` to a serde_json error.
pub(crate) fn json(path: &Path) -> impl Fn(serde_json::Error) -> StoreError + '_ {
    move |e| StoreError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Attaches `path` to a core error.
pub(crate) fn core(path: &Path) -> impl FnOnce(rz_core::CoreError) -> StoreError + '_ {
    move |error| StoreError::Core {
        path: path.to_path_buf(),
        error,
    }
}

/// Writes `value` as pretty JSON with a final newline (the format of every JSON file here).
pub(crate) fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), StoreError> {
    let text = serde_json::to_string_pretty(value).map_err(json(path))?;
    std::fs::write(path, text + "\n").map_err(io(path))
}

/// Reads and parses a JSON file.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, StoreError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(json(path))
}
