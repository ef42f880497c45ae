//! Run folders. A run directory holds:
//! - `config.json`: the full typed [`TrainConfig`] (evaluation rebuilds everything from it),
//! - `checkpoint/model.bpk`: the network weights (burnpack),
//! - `checkpoint/consistency.bpk`: RobustZero's projector/predictor (robustzero runs),
//! - `checkpoint/optimizer.bpk`: Adam's state (for `--resume`),
//! - `checkpoint/state.json`: counters and the network spec ([`CheckpointState`]),
//! - `checkpoint/adversary/`: the worst-case attacker of a run that keeps training it, in the
//!   adversary folder format ([`crate::adversary`]).
//!
//! The `checkpoint/` folder is written to `checkpoint.tmp/` first and renamed into place, so a
//! run killed while saving keeps its previous checkpoint.
//!
//! Loading does not touch the calling thread's float mode: the loaded [`Agent::config`] says
//! whether the run flushed subnormals to zero (`flush_denormals`); the binary decides.

use burn::module::Module;
use burn::tensor::{Bytes, Device};
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::{StoreError, core, io, read_json, write_json};
use rz_core::config::TrainConfig;
use rz_core::net::consistency::Consistency;
use rz_core::net::{MuZeroNet, NetSpec};
use rz_core::robust::AdaptiveWeights;
use rz_core::train::Trainer;

/// Format version of `state.json`.
pub const FORMAT: u32 = 1;

/// Counters and shapes saved with the weights (`checkpoint/state.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointState {
    /// Format version.
    pub format: u32,
    /// Environment steps collected when saved.
    pub env_steps: u64,
    /// Learner updates taken when saved.
    pub updates: u64,
    /// The network's shapes.
    pub spec: NetSpec,
    /// RobustZero's adaptive weights when saved (absent for S-MuZero runs).
    #[serde(default)]
    pub weights: Option<AdaptiveWeights>,
    /// Worst-case attacker refreshes made (runs that refresh it; the schedule resumes from it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adversary_refreshes: Option<u64>,
}

/// A loaded agent.
pub struct Agent {
    /// The run's configuration.
    pub config: TrainConfig,
    /// Counters and spec.
    pub state: CheckpointState,
    /// The weights, on the device given to [`load_agent`].
    pub net: MuZeroNet,
}

fn ckpt_err(path: &Path, reason: impl Into<String>) -> StoreError {
    StoreError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Writes `config.json` into `dir` (created if needed).
pub fn save_config(dir: &Path, cfg: &TrainConfig) -> Result<(), StoreError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    write_json(&dir.join("config.json"), cfg)
}

/// Saves the trainer's config into `dir/config.json` and its weights, optimiser, counters
/// (and refreshed worst-case attacker, if any) into `dir/checkpoint/`.
pub fn save(dir: &Path, trainer: &Trainer) -> Result<(), StoreError> {
    save_config(dir, trainer.config())?;
    let tmp = dir.join("checkpoint.tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let learner = trainer.learner();
    let model = tmp.join("model.bpk");
    learner
        .muzero()
        .clone()
        .save_file(&model)
        .map_err(|e| ckpt_err(&model, format!("writing weights: {e:?}")))?;
    if let Some(ctr) = learner.consistency() {
        let path = tmp.join("consistency.bpk");
        ctr.clone()
            .save_file(&path)
            .map_err(|e| ckpt_err(&path, format!("writing projector/predictor: {e:?}")))?;
    }
    crate::adversary::save_refreshed(&tmp.join("adversary"), dir, trainer)?;
    let optim_path = tmp.join("optimizer.bpk");
    let optim = learner.optimizer_bytes().map_err(core(&optim_path))?;
    std::fs::write(&optim_path, &optim[..]).map_err(io(&optim_path))?;
    write_json(
        &tmp.join("state.json"),
        &CheckpointState {
            format: FORMAT,
            env_steps: trainer.env_steps(),
            updates: trainer.updates(),
            spec: trainer.spec().clone(),
            weights: learner.weights(),
            adversary_refreshes: trainer.adversary_refresh().map(|r| r.refreshes()),
        },
    )?;
    let dest = dir.join("checkpoint");
    if dest.exists() {
        std::fs::remove_dir_all(&dest).map_err(io(&dest))?;
    }
    std::fs::rename(&tmp, &dest).map_err(io(&dest))
}

/// The full config of the run in `dir` (its `config.json`, validated), without the weights:
/// the first step of [`load_agent`], with the same errors.
pub fn load_run_config(dir: &Path) -> Result<TrainConfig, StoreError> {
    if !dir.is_dir() {
        return Err(ckpt_err(dir, "no such directory"));
    }
    crate::config::load_full(&dir.join("config.json"))
}

/// Reads `dir/checkpoint/state.json` and checks its format version.
pub fn load_state(dir: &Path) -> Result<CheckpointState, StoreError> {
    let state: CheckpointState = read_json(&dir.join("checkpoint").join("state.json"))?;
    if state.format != FORMAT {
        return Err(ckpt_err(
            dir,
            format!("format {} (this build reads {FORMAT})", state.format),
        ));
    }
    Ok(state)
}

/// Loads config, counters and weights of the run in `dir` onto `device`.
pub fn load_agent(dir: &Path, device: &Device) -> Result<Agent, StoreError> {
    let config = load_run_config(dir)?;
    let state = load_state(dir)?;
    let expected = rz_core::train::net_spec(&config);
    if expected != state.spec {
        return Err(ckpt_err(
            dir,
            "config.json and checkpoint/state.json describe different networks",
        ));
    }
    let model = dir.join("checkpoint").join("model.bpk");
    if !model.is_file() {
        return Err(ckpt_err(&model, "missing weights file"));
    }
    let net = MuZeroNet::new(&state.spec, device)
        .try_load_file(&model)
        .map_err(|e| ckpt_err(&model, format!("unreadable or mismatched weights: {e:?}")))?;
    Ok(Agent { config, state, net })
}

/// The saved projector/predictor of a RobustZero run in `dir`, if present.
pub fn load_consistency(
    dir: &Path,
    agent: &Agent,
    device: &Device,
) -> Result<Option<Consistency>, StoreError> {
    let path = dir.join("checkpoint").join("consistency.bpk");
    if !path.is_file() {
        return Ok(None);
    }
    let r = &agent.config.robust;
    Consistency::new(
        agent.state.spec.config.latent_dim,
        r.projector_dim,
        r.predictor_hidden,
        device,
    )
    .try_load_file(&path)
    .map(Some)
    .map_err(|e| {
        ckpt_err(
            &path,
            format!("unreadable or mismatched projector/predictor: {e:?}"),
        )
    })
}

/// The saved optimiser state of the run in `dir`.
pub fn load_optimizer(dir: &Path) -> Result<Bytes, StoreError> {
    let path = dir.join("checkpoint").join("optimizer.bpk");
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    Ok(Bytes::from_bytes_vec(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn committed() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/cartpole_smuzero")
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("rz_store_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("checkpoint")).expect("scratch dir");
        dir
    }

    /// A copy of the committed run folder, its config.json replaced by `config`.
    fn copy_with_config(name: &str, config: &str) -> std::path::PathBuf {
        let dir = scratch(name);
        for f in ["model.bpk", "state.json"] {
            std::fs::copy(
                committed().join("checkpoint").join(f),
                dir.join("checkpoint").join(f),
            )
            .expect("copy");
        }
        std::fs::write(dir.join("config.json"), config).expect("config");
        dir
    }

    #[test]
    fn the_committed_checkpoint_loads() {
        let agent = load_agent(&committed(), &Device::flex()).expect("loads");
        assert_eq!(agent.state.format, FORMAT);
        assert_eq!(agent.state.env_steps, 50_000);
        assert_eq!(agent.state.updates, 12_000);
        assert_eq!(agent.state.spec.obs_dim, 4);
        assert_eq!(agent.state.weights, None);
        assert_eq!(agent.state.adversary_refreshes, None);
        assert!(
            !agent.config.flush_denormals,
            "written before the key existed"
        );
        assert_eq!(
            load_run_config(&committed()).expect("config").env,
            agent.config.env
        );
        assert!(
            load_consistency(&committed(), &agent, &Device::flex())
                .expect("ok")
                .is_none()
        );
    }

    #[test]
    fn state_json_keeps_its_layout() {
        // Written by rz_train before `weights` and `adversary_refreshes` existed: both read as
        // absent, and saving writes `weights` always and `adversary_refreshes` only when set.
        let state = load_state(&committed()).expect("state");
        let text = serde_json::to_string_pretty(&state).expect("json");
        assert!(text.contains("\"weights\": null"));
        assert!(!text.contains("adversary_refreshes"));
        let back: CheckpointState = serde_json::from_str(&text).expect("round trip");
        assert_eq!(back, state);
    }

    #[test]
    fn loading_leaves_the_float_mode_alone() {
        // A run trained with flush_denormals: loading it must not switch this thread's mode
        // (binaries do that themselves from the loaded config).
        let text = std::fs::read_to_string(committed().join("config.json")).expect("config");
        let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
        v["flush_denormals"] = true.into();
        let dir = copy_with_config("ftz", &v.to_string());
        let before = rz_fpu::flushing_denormals();
        let agent = load_agent(&dir, &Device::flex()).expect("loads");
        assert!(agent.config.flush_denormals);
        assert_eq!(rz_fpu::flushing_denormals(), before);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn broken_run_folders_say_what_is_wrong() {
        let err = load_agent(Path::new("/nonexistent/run"), &Device::flex()).err();
        let err = err.expect("missing folder");
        assert_eq!(
            err.to_string(),
            "checkpoint /nonexistent/run: no such directory"
        );
        assert_eq!(err.path(), Path::new("/nonexistent/run"));

        let dir = copy_with_config("badjson", "{\"env\": ");
        let err = load_agent(&dir, &Device::flex()).err().expect("bad json");
        assert!(matches!(err, StoreError::Json { .. }), "{err}");
        assert_eq!(err.path(), dir.join("config.json"));

        let text = std::fs::read_to_string(committed().join("config.json")).expect("config");
        let dir = copy_with_config("noweights", &text);
        std::fs::remove_file(dir.join("checkpoint").join("model.bpk")).expect("rm");
        let err = load_agent(&dir, &Device::flex()).err().expect("no weights");
        assert!(err.to_string().contains("missing weights file"), "{err}");

        std::fs::write(dir.join("checkpoint").join("model.bpk"), b"not burnpack").expect("w");
        let err = load_agent(&dir, &Device::flex())
            .err()
            .expect("junk weights");
        assert!(
            err.to_string().contains("unreadable or mismatched weights"),
            "{err}"
        );

        let state = dir.join("checkpoint").join("state.json");
        let s = std::fs::read_to_string(&state).expect("state");
        std::fs::write(&state, s.replace("\"format\": 1", "\"format\": 9")).expect("w");
        let err = load_agent(&dir, &Device::flex()).err().expect("format");
        assert!(
            err.to_string().contains("format 9 (this build reads 1)"),
            "{err}"
        );

        std::fs::write(&state, s.replace("\"obs_dim\": 4", "\"obs_dim\": 5")).expect("w");
        let err = load_agent(&dir, &Device::flex()).err().expect("spec");
        assert!(
            err.to_string().contains("describe different networks"),
            "{err}"
        );

        let err = load_optimizer(&dir).expect_err("no optimizer");
        assert!(matches!(err, StoreError::Io { .. }), "{err}");
        assert_eq!(err.path(), dir.join("checkpoint").join("optimizer.bpk"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
