//! The fuzz targets' shared code: rz_node's `params.rs` and `names.rs`, compiled here from
//! their own source files (`#[path]`) against a stand-in for rz_node's error type, so the
//! parameter / YAML parser is fuzzed as written without building rz_node's dependencies
//! (burn, ros2-client) with coverage instrumentation. The targets themselves are in
//! `fuzz_targets/`.

#![allow(missing_docs)]

/// The variants of rz_node's `NodeError` that `params.rs` and `names.rs` construct, with the
/// same fields (the compiler checks that they match the real uses).
pub mod error {
    use thiserror::Error;

    #[derive(Debug, Error)]
    pub enum NodeError {
        #[error("invalid ROS name {name:?}: {reason}")]
        InvalidName { name: String, reason: &'static str },
        #[error("bad --ros-args argument {arg:?}: {reason}")]
        RosArgs { arg: String, reason: &'static str },
        #[error("parameter error: {0}")]
        Param(String),
        #[error("cannot read {path}: {source}")]
        Io {
            path: String,
            source: std::io::Error,
        },
    }
}

#[path = "../../rz_node/src/names.rs"]
#[allow(dead_code)]
pub mod names;

#[path = "../../rz_node/src/params.rs"]
pub mod params;
