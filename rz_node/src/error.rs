//! The crate's error type.

use thiserror::Error;

/// Everything that can go wrong in the node library (parsing, names, set-up).
#[derive(Debug, Error)]
pub enum NodeError {
    /// A topic, node or namespace name breaks the ROS 2 naming rules.
    #[error("invalid ROS name {name:?}: {reason}")]
    InvalidName {
        /// The offending name.
        name: String,
        /// Which rule it breaks.
        reason: &'static str,
    },
    /// A `--ros-args` argument could not be parsed.
    #[error("bad --ros-args argument {arg:?}: {reason}")]
    RosArgs {
        /// The argument.
        arg: String,
        /// Why.
        reason: &'static str,
    },
    /// A parameter has a wrong type or value, or is unknown.
    #[error("parameter error: {0}")]
    Param(String),
    /// A drill schedule could not be parsed.
    #[error("bad drill schedule {spec:?}: {reason}")]
    Schedule {
        /// The schedule text (or the segment).
        spec: String,
        /// Why.
        reason: String,
    },
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The core rejected a configuration or failed during inference.
    #[error(transparent)]
    Core(#[from] rz_core::CoreError),
    /// Loading a checkpoint failed.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// ros2-client failed to create an entity.
    #[error("ros2: {0}")]
    Ros(String),
    /// DDS Security was asked for (`ROS_SECURITY_ENABLE=true`) but cannot be honoured: a build
    /// without the `secure` feature, missing credentials under `ROS_SECURITY_STRATEGY=Enforce`,
    /// credentials RustDDS rejects, or a malformed security setting.
    #[error("DDS Security: {0}")]
    Security(String),
}
