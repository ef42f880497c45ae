//! The crate's one error type: every variant names the environment and carries what the
//! worker said or how it ended.

use std::time::Duration;

/// What can go wrong with a gymnasium worker.
#[derive(Debug, thiserror::Error)]
pub enum GymError {
    /// The worker process could not be started.
    #[error("{env_id}: cannot start the gymnasium worker `{python}`: {source}")]
    Spawn {
        /// The environment id.
        env_id: String,
        /// The Python interpreter tried.
        python: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The worker refused the environment at start (unknown id, unsupported space, bad kwargs).
    #[error("{env_id}: {reason}")]
    Refused {
        /// The environment id.
        env_id: String,
        /// The worker's reason.
        reason: String,
    },
    /// The worker's handshake was not what this build speaks.
    #[error("{env_id}: bad worker handshake: {reason}")]
    Handshake {
        /// The environment id.
        env_id: String,
        /// What was wrong.
        reason: String,
    },
    /// The worker reported an error for one request (e.g. the env raised in `step`).
    #[error("{env_id}: the environment failed in {op}: {message}")]
    Env {
        /// The environment id.
        env_id: String,
        /// The request (`reset`, `step`, `bench`).
        op: &'static str,
        /// The worker's message.
        message: String,
    },
    /// The worker died (its output ended) while a request was outstanding.
    #[error(
        "{env_id}: the gymnasium worker died during {op} ({status}); its last stderr lines:\n{stderr}"
    )]
    Died {
        /// The environment id.
        env_id: String,
        /// The request.
        op: &'static str,
        /// Its exit status, as far as known.
        status: String,
        /// The tail of its stderr.
        stderr: String,
    },
    /// The worker did not answer in time.
    #[error(
        "{env_id}: the gymnasium worker did not answer {op} within {timeout:?} (hung env?); it was killed"
    )]
    Timeout {
        /// The environment id.
        env_id: String,
        /// The request.
        op: &'static str,
        /// The limit.
        timeout: Duration,
    },
    /// A malformed reply (wrong length) or request (wrong number of actions).
    #[error("{env_id}: {reason}")]
    Protocol {
        /// The environment id.
        env_id: String,
        /// What was wrong.
        reason: String,
    },
    /// I/O on the worker's pipes.
    #[error("{env_id}: worker pipe: {source}")]
    Io {
        /// The environment id.
        env_id: String,
        /// The OS error.
        source: std::io::Error,
    },
}
