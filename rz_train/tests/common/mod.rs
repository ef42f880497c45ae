//! Helpers shared by the `rz_train` CLI tests: the binary, a fresh temp folder and the tiny
//! training config that keeps end-to-end runs to a fraction of a second.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

/// The `rz_train` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rz_train"))
}

/// An empty folder `<tmp>/rz_train_<tag>_<pid>_<name>`.
pub fn tmp(tag: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rz_train_{tag}_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// A config overlay with tiny networks, few environments and short intervals.
pub const TINY: &str = r#"{"num_envs": 4, "batch_size": 32, "min_replay_steps": 200, "steps_per_iteration": 64,
  "log_interval": 300, "eval_episodes": 2, "search": {"num_simulations": 8},
  "net": {"latent_dim": 32, "hidden": 32, "head_hidden": 32}}"#;

/// The metrics lines of the run in `run` without their wall-clock fields (`wall_s`, `timing`),
/// the only fields two runs of the same seed may differ in.
pub fn metrics_without_wall(run: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .expect("metrics")
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).expect("json line");
            let o = v.as_object_mut().expect("object");
            o.remove("wall_s");
            o.remove("timing");
            v
        })
        .collect()
}
