//! `rz_train eval`: greedy evaluation of a checkpoint over N episodes, optionally under a noise
//! attacker, printed as mean ± std and written as JSON.

use serde::Serialize;
use std::path::Path;

use crate::checkpoint::load_agent;
use crate::error::{TrainError, io};
use crate::train::mean_std;
use rz_core::perturb::{EpsUnit, Epsilon, noise_attacker};
use rz_core::train::{evaluate, inference_model};

/// The JSON an evaluation writes.
#[derive(Debug, Serialize)]
pub struct EvalReport {
    /// Environment name.
    pub env: String,
    /// Algorithm the agent was trained with.
    pub algo: String,
    /// Episodes played.
    pub episodes: usize,
    /// Mean return.
    pub mean: f64,
    /// Standard deviation of the return.
    pub std: f64,
    /// Every episode's return.
    pub returns: Vec<f64>,
    /// Attack mode.
    pub attack: String,
    /// Attack budget.
    pub eps: f64,
    /// Units of eps.
    pub eps_unit: EpsUnit,
    /// Largest ‖õ − o‖∞ applied.
    pub max_linf_observed: f32,
    /// Evaluation seed.
    pub seed: u64,
    /// Environment steps played.
    pub env_steps: u64,
    /// Checkpoint folder.
    pub checkpoint: String,
}

/// Evaluates the run in `dir`.
pub fn run(
    dir: &Path,
    episodes: usize,
    seed: u64,
    attack: &str,
    eps: Epsilon,
) -> Result<EvalReport, TrainError> {
    if episodes == 0 {
        return Err(rz_core::CoreError::InvalidConfig {
            field: "episodes",
            value: "0".into(),
            reason: "must be >= 1",
        }
        .into());
    }
    // Validate the attack name before the (slow) load.
    noise_attacker(attack, eps)?;
    let device = rz_core::net::backend::Backend::Flex.device()?;
    let agent = load_agent(dir, &device)?;
    let mut model = inference_model(agent.net, agent.state.spec.clone(), agent.config.backend)?;
    let outcome = evaluate(
        &mut model,
        agent.config.env,
        episodes,
        seed,
        &agent.config.search,
        |_| noise_attacker(attack, eps).expect("attack name validated above"),
    )?;
    let (mean, std) = mean_std(&outcome.returns);
    Ok(EvalReport {
        env: agent.config.env.name().into(),
        algo: agent.config.algo.name().into(),
        episodes,
        mean,
        std,
        returns: outcome.returns,
        attack: attack.into(),
        eps: eps.get(),
        eps_unit: EpsUnit::Raw,
        max_linf_observed: outcome.max_linf,
        seed,
        env_steps: outcome.steps,
        checkpoint: dir.display().to_string(),
    })
}

/// Writes the report as pretty JSON.
pub fn write(report: &EvalReport, path: &Path) -> Result<(), TrainError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io(parent))?;
    }
    let text = serde_json::to_string_pretty(report).map_err(|e| TrainError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    std::fs::write(path, text + "\n").map_err(io(path))
}
