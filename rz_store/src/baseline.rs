//! Baseline agent folders: the model-free agents of `rz_train baseline` (PPO and ATLA-PPO,
//! [`rz_core::atla`]). A folder holds
//! - `baseline.json`: what it is ([`BaselineMeta`]: algorithm, task, budget, settings, the
//!   observation normaliser),
//! - `actor.bpk`: the mean policy's network (burnpack, `obs_dim → act_dim`),
//! - `adversary/`: an ATLA-PPO agent's final adversary, in the adversary folder format
//!   ([`crate::adversary`]), its victim this folder.

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::{StoreError, core, read_json, write_json};
use rz_core::adversary::Mlp;
use rz_core::atla::{AtlaConfig, PolicyAgent};
use rz_core::env::EnvSpec;
use rz_core::norm::RunningNorm;
use rz_core::perturb::{EpsUnit, Epsilon};
use rz_core::space::ActionSpace;

/// Format version of `baseline.json`.
pub const FORMAT: u32 = 1;
/// The metadata's file name.
pub const META: &str = "baseline.json";
/// The actor's weights.
pub const ACTOR: &str = "actor.bpk";
/// The ATLA adversary's folder.
pub const ADVERSARY: &str = "adversary";

/// `baseline.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineMeta {
    /// Format version.
    pub format: u32,
    /// `ppo` or `atla-ppo`.
    pub algo: String,
    /// The task.
    pub env: EnvSpec,
    /// Its action space (continuous, normalised to [-1, 1]).
    pub action_space: ActionSpace,
    /// The adversary's budget during training (0 for PPO).
    pub eps: Epsilon,
    /// Units of ε.
    pub eps_unit: EpsUnit,
    /// Seed of the run.
    pub seed: u64,
    /// Agent environment steps trained.
    pub env_steps: u64,
    /// Adversary environment steps trained (0 for PPO).
    pub adversary_env_steps: u64,
    /// Observation width.
    pub obs_dim: usize,
    /// Wall-clock seconds of the training.
    pub wall_s: f64,
    /// The observation normaliser, frozen at the last rollout.
    pub normalizer: RunningNorm,
    /// The settings it was trained with.
    pub config: AtlaConfig,
}

fn err(path: &Path, reason: impl Into<String>) -> StoreError {
    StoreError::Baseline {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Writes `baseline.json` and `actor.bpk` into `dir` (created if needed).
pub fn save(dir: &Path, meta: &BaselineMeta, policy: &PolicyAgent) -> Result<(), StoreError> {
    std::fs::create_dir_all(dir).map_err(crate::error::io(dir))?;
    let weights = dir.join(ACTOR);
    policy
        .actor()
        .clone()
        .save_file(&weights)
        .map_err(|e| err(&weights, format!("writing weights: {e:?}")))?;
    write_json(&dir.join(META), meta)
}

/// Whether `dir` holds a baseline agent (`baseline.json`).
pub fn is_baseline(dir: &Path) -> bool {
    dir.join(META).is_file()
}

/// Loads the baseline agent in `dir` on the flex CPU device.
pub fn load(dir: &Path) -> Result<(BaselineMeta, PolicyAgent), StoreError> {
    let path = dir.join(META);
    let meta: BaselineMeta = read_json(&path)?;
    if meta.format != FORMAT {
        return Err(err(
            &path,
            format!("format {} (this build reads {FORMAT})", meta.format),
        ));
    }
    meta.normalizer
        .validate(meta.obs_dim)
        .map_err(core(&path))?;
    let act_dim = rz_core::atla::action_dim(&meta.action_space).map_err(core(&path))?;
    let weights = dir.join(ACTOR);
    if !weights.is_file() {
        return Err(err(&weights, "missing weights file"));
    }
    let device = Device::flex();
    let actor = Mlp::new(meta.obs_dim, meta.config.agent.hidden, act_dim, &device)
        .try_load_file(&weights)
        .map_err(|e| err(&weights, format!("unreadable or mismatched weights: {e:?}")))?;
    let policy = PolicyAgent::new(
        actor,
        meta.normalizer.clone(),
        meta.action_space.clone(),
        device,
    )
    .map_err(core(&path))?;
    Ok((meta, policy))
}
