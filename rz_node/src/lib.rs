//! ROS 2 runtime of RobustZero on ros2-client: the agent node (sampled MCTS as a controller,
//! with a real deadline and fallbacks), the attacker node (observation perturbation drills),
//! a small `rz topic` tool and the bag republisher `rz_republish` ([`republish`]). The
//! binaries in `src/bin/` are thin; the logic lives here.
//!
//! Parameters follow ROS conventions ([`params`]), names are validated ([`names`]), bad
//! input and unexpected publishers are gated per DDS writer ([`gate`]) and answered with a
//! fallback ([`fallback`]), drills follow a [`schedule`],
//! and the agent's `record` bag also taps the simulator's and attacker's topics ([`record`]).
//! With the cargo feature `secure`, every node can run with DDS Security ([`security`]);
//! `rz_relay` ([`relay`]) joins a plain domain to a secured one.

pub mod agent;
pub mod attacker;
pub mod cli;
pub mod error;
pub mod fallback;
pub mod gate;
pub mod model;
pub mod names;
pub mod params;
pub mod record;
pub mod relay;
pub mod republish;
pub mod ros;
pub mod schedule;
pub mod security;
pub mod stats;
pub mod worker;

pub use error::NodeError;

use std::time::{SystemTime, UNIX_EPOCH};

/// Wall-clock nanoseconds since the epoch (0 if the clock is before it).
pub fn now_nanos() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The current wall-clock time as a ROS stamp.
pub fn now_stamp() -> rz_msgs::Time {
    rz_msgs::Time::from_nanos(now_nanos())
}

/// Runs a node's async main on a multi-threaded tokio runtime with `worker_threads` workers.
pub fn block_on<F: std::future::Future>(
    worker_threads: usize,
    fut: F,
) -> std::io::Result<F::Output> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(worker_threads)
        .enable_all()
        .build()?;
    Ok(rt.block_on(fut))
}

/// A node's exit summary as one JSON object tagged `{"<node>": "summary", ...}`.
pub fn summary_json<T: serde::Serialize>(
    node: &str,
    stats: &T,
) -> serde_json::Result<serde_json::Value> {
    let mut v = serde_json::to_value(stats)?;
    if let Some(m) = v.as_object_mut() {
        m.insert(node.into(), "summary".into());
    }
    Ok(v)
}
