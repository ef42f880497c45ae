//! `rz_train adversary`: trains a learned observation adversary (PPO or DDPG, black-box)
//! against a frozen victim checkpoint, and the adversary checkpoint format.
//!
//! An adversary folder holds:
//! - `adversary.json`: [`AdversaryMeta`] — algorithm, ε and its unit, the victim's path, env and
//!   observation size, the actor's hidden width, the normaliser state and every hyperparameter,
//! - `actor.bpk`: the actor weights (burnpack),
//! - `metrics.jsonl`: one line per iteration (victim return under attack, losses),
//! - `learning_curve.png`: the victim's return under the adversary during training.

use burn::module::Module;
use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::checkpoint::load_agent;
use crate::error::{TrainError, io};
use crate::plot::{Series, lines};
use crate::train::mean_std;
use rz_core::adversary::{AdvAlgo, AdversaryConfig, LearnedAttacker, Mlp, RunningNorm, VictimSpec};
use rz_core::env::EnvKind;
use rz_core::perturb::{EpsUnit, Epsilon};
use rz_core::train::inference_model;

/// Format version of `adversary.json`.
pub const FORMAT: u32 = 1;

/// What `adversary.json` records.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdversaryMeta {
    /// Format version.
    pub format: u32,
    /// `ppo` or `ddpg`.
    pub algo: AdvAlgo,
    /// The budget it was trained with.
    pub eps: Epsilon,
    /// Units of ε (raw observations).
    pub eps_unit: EpsUnit,
    /// The victim run folder it was trained against.
    pub victim: String,
    /// The victim's environment steps when the adversary was trained.
    pub victim_env_steps: u64,
    /// The environment.
    pub env: EnvKind,
    /// Observation size (= the actor's input and output width).
    pub obs_dim: usize,
    /// Actor hidden width.
    pub hidden: usize,
    /// Seed of the adversary's training.
    pub seed: u64,
    /// Environment steps it was trained for.
    pub env_steps: u64,
    /// Wall-clock seconds of the training.
    pub wall_s: f64,
    /// Victim return under this adversary in the last tenth of training (exploring policy).
    pub final_victim_return: Option<f64>,
    /// The observation normaliser.
    pub normalizer: RunningNorm,
    /// Hyperparameters.
    pub config: AdversaryConfig,
}

/// One line of the adversary's `metrics.jsonl`.
#[derive(Debug, Serialize)]
struct AdvMetrics {
    env_steps: u64,
    updates: u64,
    wall_s: f64,
    /// Mean victim return of the episodes finished in this iteration.
    victim_return: Option<f64>,
    episodes: usize,
    policy_loss: f32,
    value_loss: f32,
    aux: f32,
}

fn adv_err(path: &Path, reason: impl Into<String>) -> TrainError {
    TrainError::Adversary {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// What a training run produced.
pub struct TrainedAdversary {
    /// The saved metadata.
    pub meta: AdversaryMeta,
    /// The attacker (at the trained ε).
    pub attacker: LearnedAttacker,
}

/// Trains an adversary against the victim in `victim_dir` and saves it into `out`.
#[allow(clippy::too_many_arguments)]
pub fn train(
    victim_dir: &Path,
    algo: AdvAlgo,
    eps: Epsilon,
    env_steps: u64,
    seed: u64,
    out: &Path,
    config: AdversaryConfig,
    quiet: bool,
) -> Result<TrainedAdversary, TrainError> {
    if env_steps == 0 {
        return Err(rz_core::CoreError::InvalidConfig {
            field: "env_steps",
            value: "0".into(),
            reason: "must be >= 1",
        }
        .into());
    }
    let device = Device::flex();
    let agent = load_agent(victim_dir, &device)?;
    let obs_dim = agent.state.spec.obs_dim;
    let env = agent.config.env;
    let mut victim = inference_model(agent.net, agent.state.spec.clone(), agent.config.backend)?;
    let mut trainer = config.trainer(
        algo,
        VictimSpec {
            env,
            search: agent.config.search.clone(),
        },
        eps,
        seed,
    )?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let metrics_path = out.join("metrics.jsonl");
    let mut metrics = std::fs::File::create(&metrics_path).map_err(io(&metrics_path))?;
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::with_draw_target(Some(env_steps), ProgressDrawTarget::stderr())
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} adversary env steps {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let mut curve = Vec::new();
    let mut all_returns: Vec<(u64, f64)> = Vec::new();
    while trainer.env_steps() < env_steps {
        let st = trainer.iterate(&mut victim)?;
        let (m, _) = mean_std(&st.victim_returns);
        let vr = (!st.victim_returns.is_empty()).then_some(m);
        for r in &st.victim_returns {
            all_returns.push((st.env_steps, *r));
        }
        let line = AdvMetrics {
            env_steps: st.env_steps,
            updates: st.updates,
            wall_s: start.elapsed().as_secs_f64(),
            victim_return: vr,
            episodes: st.victim_returns.len(),
            policy_loss: st.policy_loss,
            value_loss: st.value_loss,
            aux: st.aux,
        };
        let text = serde_json::to_string(&line).map_err(|e| TrainError::Json {
            path: metrics_path.clone(),
            message: e.to_string(),
        })?;
        writeln!(metrics, "{text}").map_err(io(&metrics_path))?;
        if let Some(v) = vr {
            curve.push((st.env_steps as f64, v));
            bar.set_message(format!("victim return {v:.1}"));
        }
        bar.set_position(st.env_steps.min(env_steps));
    }
    bar.finish_and_clear();
    let wall_s = start.elapsed().as_secs_f64();
    let cutoff = env_steps - env_steps / 10;
    let tail: Vec<f64> = all_returns
        .iter()
        .filter(|(s, _)| *s >= cutoff)
        .map(|(_, r)| *r)
        .collect();
    let attacker = trainer.attacker(eps);
    let meta = AdversaryMeta {
        format: FORMAT,
        algo,
        eps,
        eps_unit: EpsUnit::Raw,
        victim: victim_dir.display().to_string(),
        victim_env_steps: agent.state.env_steps,
        env,
        obs_dim,
        hidden: config.hidden(algo),
        seed,
        env_steps: trainer.env_steps(),
        wall_s,
        final_victim_return: (!tail.is_empty()).then(|| mean_std(&tail).0),
        normalizer: attacker.normalizer().clone(),
        config,
    };
    save(out, &meta, &attacker)?;
    if !curve.is_empty() {
        lines(
            &out.join("learning_curve.png"),
            &format!(
                "{} adversary vs {} victim, eps {} (raw units)",
                algo.name(),
                env.name(),
                eps.get()
            ),
            "adversary environment steps",
            "victim return under attack (exploring adversary)",
            &[Series {
                label: "victim return per iteration".into(),
                points: curve,
            }],
        )?;
    }
    Ok(TrainedAdversary { meta, attacker })
}

/// Writes `adversary.json` and `actor.bpk` into `dir`.
pub fn save(
    dir: &Path,
    meta: &AdversaryMeta,
    attacker: &LearnedAttacker,
) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let weights = dir.join("actor.bpk");
    attacker
        .actor()
        .clone()
        .save_file(&weights)
        .map_err(|e| adv_err(&weights, format!("writing weights: {e:?}")))?;
    let path = dir.join("adversary.json");
    let text = serde_json::to_string_pretty(meta).map_err(|e| TrainError::Json {
        path: path.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&path, text + "\n").map_err(io(&path))
}

/// Saves the worst-case adversary a run keeps training against its agent (see
/// [`rz_core::train::refresh`]) into `dir`, in the adversary folder format, so that it can be
/// inspected, reused as an `--adversary`, and continued from on `--resume`.
pub fn save_refreshed(
    dir: &Path,
    run_dir: &Path,
    trainer: &rz_core::train::Trainer,
) -> Result<(), TrainError> {
    let Some(r) = trainer.adversary_refresh() else {
        return Ok(());
    };
    let cfg = trainer.config();
    let attacker = r.attacker();
    let config = AdversaryConfig {
        ppo: r.ppo_config().clone(),
        ..AdversaryConfig::default()
    };
    let meta = AdversaryMeta {
        format: FORMAT,
        algo: AdvAlgo::Ppo,
        eps: Epsilon::new(cfg.robust.eps)?,
        eps_unit: attacker.eps_unit(),
        victim: run_dir.display().to_string(),
        victim_env_steps: trainer.env_steps(),
        env: cfg.env,
        obs_dim: trainer.spec().obs_dim,
        hidden: config.hidden(AdvAlgo::Ppo),
        seed: cfg.seed,
        env_steps: r.adv_env_steps(),
        wall_s: r.wall_s(),
        final_victim_return: r.last_victim_return(),
        normalizer: attacker.normalizer().clone(),
        config,
    };
    save(dir, &meta, &attacker)
}

/// Loads the adversary in `dir` and checks it fits an agent for `env` with `obs_dim`
/// observations; the attacker plays with budget `eps`.
pub fn load(
    dir: &Path,
    env: EnvKind,
    obs_dim: usize,
    eps: Epsilon,
) -> Result<(AdversaryMeta, LearnedAttacker), TrainError> {
    if !dir.is_dir() {
        return Err(adv_err(dir, "no such directory"));
    }
    let path: PathBuf = dir.join("adversary.json");
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let meta: AdversaryMeta = serde_json::from_str(&text).map_err(|e| TrainError::Json {
        path: path.clone(),
        message: e.to_string(),
    })?;
    if meta.format != FORMAT {
        return Err(adv_err(
            dir,
            format!("format {} (this build reads {FORMAT})", meta.format),
        ));
    }
    if meta.env != env || meta.obs_dim != obs_dim {
        return Err(adv_err(
            dir,
            format!(
                "trained for {} (obs size {}), but the agent is {} (obs size {obs_dim})",
                meta.env.name(),
                meta.obs_dim,
                env.name()
            ),
        ));
    }
    meta.normalizer.validate(obs_dim)?;
    let device = Device::flex();
    let weights = dir.join("actor.bpk");
    if !weights.is_file() {
        return Err(adv_err(&weights, "missing weights file"));
    }
    let actor = Mlp::new(obs_dim, meta.hidden, obs_dim, &device)
        .try_load_file(&weights)
        .map_err(|e| adv_err(&weights, format!("unreadable or mismatched weights: {e:?}")))?;
    let attacker = LearnedAttacker::new(meta.algo, actor, meta.normalizer.clone(), eps, device);
    Ok((meta, attacker))
}
