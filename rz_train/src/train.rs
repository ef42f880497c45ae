//! `rz_train train`: runs a [`Trainer`] to its budget with a progress bar, a metrics line
//! (JSON) per log interval, a checkpoint at every interval and at the end, and a learning-curve
//! plot. `--resume` reloads weights, optimiser and counters from the run folder.
//! [`run_offline`] does the same for `--from-bags` runs (budget in updates, data from bags).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use crate::bagdata;
use crate::error::{TrainError, io};
use crate::eval::AttackSpec;
use crate::stats::{mean_of, mean_std};
use rz_core::adversary::LearnedAttacker;
use rz_core::adversary::ppo::PpoConfig;
use rz_core::config::TrainConfig;
use rz_core::perturb::Attacker;
use rz_core::train::{AttackerFactory, RobustStats, Trainer, UpdateStats};
use rz_store::checkpoint::{load_agent, load_consistency, load_optimizer, save, save_config};

/// The learned adversary a run's worst-case attacker refresh starts from, and the PPO
/// settings it continues with (see [`rz_core::train::refresh`]).
pub type RefreshFrom = (LearnedAttacker, PpoConfig);

/// One line of `metrics.jsonl`.
#[derive(Debug, Serialize)]
pub struct MetricsLine {
    /// Environment steps so far.
    pub env_steps: u64,
    /// Learner updates so far.
    pub updates: u64,
    /// Seconds since this process started training.
    pub wall_s: f64,
    /// Mean loss parts over the interval's updates (absent before learning starts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss: Option<UpdateStats>,
    /// Mean RobustZero statistics over the interval's updates (robustzero runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust: Option<RobustStats>,
    /// Mean return of collector episodes finished in the interval (with exploration).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collect_return: Option<f64>,
    /// Mean greedy evaluation return.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_return: Option<f64>,
    /// Its standard deviation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_std: Option<f64>,
    /// Evaluation episodes.
    pub eval_episodes: usize,
    /// Stored steps Reanalyse re-searched in the interval (absent when it is off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reanalysed_steps: Option<usize>,
    /// Mean return of the D_WC collector's episodes in the interval (runs with a worst-case
    /// collector; `collect_return` mixes both buffers).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collect_return_wc: Option<f64>,
    /// Worst-case attacker refreshes so far (runs that refresh it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adv_refreshes: Option<u64>,
    /// The agent's mean return under the exploring adversary during the interval's refreshes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adv_victim_return: Option<f64>,
}

/// The seed of the in-training evaluations (fixed per run so the curve compares like with like).
pub fn eval_seed(cfg: &TrainConfig) -> u64 {
    cfg.seed.wrapping_add(1_000_003)
}

/// Puts this thread (and the backend threads it starts later) in the float mode `cfg` asks
/// for: subnormals flushed to zero when `cfg.flush_denormals` is set. Says so on stderr when
/// this architecture has no such mode. Loading a checkpoint ([`rz_store::checkpoint`]) does
/// not do this: [`run`] and [`run_offline`] call it for the run they train, and the binary for
/// the saved run an `eval`, `adversary` or `robustness` command plays.
pub fn apply_float_mode(cfg: &TrainConfig) {
    if cfg.flush_denormals && !rz_fpu::flush_denormals() {
        eprintln!(
            "warning: flush_denormals is set but this CPU architecture has no flush-to-zero mode here; subnormals are kept"
        );
    }
}

/// Trains `cfg` into `out` (collecting under `worst_case` where the algorithm needs it), or
/// continues the run in `out` when `resume` is set.
pub fn run(
    cfg: TrainConfig,
    worst_case: Option<AttackerFactory>,
    refresh_from: Option<RefreshFrom>,
    out: &Path,
    resume: bool,
) -> Result<(), TrainError> {
    apply_float_mode(&cfg);
    drive(Trainer::new(cfg, worst_case)?, refresh_from, out, resume)
}

/// Offline retraining: loads the episodes of the bags named in `cfg.offline.bags` (see
/// [`bagdata`]), writes `out/offline_data.json`, starts from `cfg.offline.init_checkpoint`'s
/// networks when set (fresh optimiser), and trains `cfg.offline.updates` updates with
/// Reanalyse. `cfg.env_steps` becomes the number of recorded steps loaded.
pub fn run_offline(
    mut cfg: TrainConfig,
    obs_topic: Option<&str>,
    out: &Path,
    resume: bool,
) -> Result<(), TrainError> {
    let off = cfg
        .offline
        .clone()
        .ok_or(rz_core::CoreError::InvalidConfig {
            field: "offline",
            value: "none".into(),
            reason: "not an offline run",
        })?;
    let files: Vec<std::path::PathBuf> = off.bags.iter().map(Into::into).collect();
    let data = bagdata::load(
        &files,
        cfg.env,
        cfg.search.num_sampled_actions as usize,
        cfg.search.discount,
        obs_topic,
    )?;
    cfg.env_steps = data.report.steps as u64;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let report_path = out.join("offline_data.json");
    let text = serde_json::to_string_pretty(&data.report).map_err(|e| TrainError::Json {
        path: report_path.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&report_path, text + "\n").map_err(io(&report_path))?;
    eprintln!(
        "offline data: {} episodes, {} steps ({} worst-case, {} random-case), mean return {:.1}",
        data.report.episodes,
        data.report.steps,
        data.report.worst_case_episodes,
        data.report.random_case_episodes,
        data.report.mean_return
    );
    apply_float_mode(&cfg);
    let mut trainer = Trainer::offline(cfg, data.worst_case, data.random_case)?;
    if let (false, Some(dir)) = (resume, off.init_checkpoint.as_deref()) {
        let dir = Path::new(dir);
        let device = trainer.train_device()?;
        let agent = load_agent(dir, &device)?;
        if agent.state.spec != *trainer.spec() {
            return Err(TrainError::Checkpoint {
                path: dir.to_path_buf(),
                reason: "its networks do not match this run's (env or sizes differ)".into(),
            });
        }
        let ctr = load_consistency(dir, &agent, &device)?;
        trainer.init_weights(agent.net, ctr)?;
    }
    drive(trainer, None, out, resume)
}

/// Runs `trainer` to its budget (see the module docs).
/// `refresh_from` starts the worst-case attacker's refresh, on resume after the checkpoint's
/// refreshes.
fn drive(
    mut trainer: Trainer,
    refresh_from: Option<RefreshFrom>,
    out: &Path,
    resume: bool,
) -> Result<(), TrainError> {
    let mut refreshes_done = 0;
    if resume {
        let device = trainer.train_device()?;
        let agent = load_agent(out, &device)?;
        let ctr = load_consistency(out, &agent, &device)?;
        let optim = load_optimizer(out)?;
        let (steps, updates, weights) = (
            agent.state.env_steps,
            agent.state.updates,
            agent.state.weights,
        );
        refreshes_done = agent.state.adversary_refreshes.unwrap_or_default();
        trainer.restore(agent.net, ctr, optim, weights, steps, updates)?;
    } else {
        save_config(out, trainer.config())?;
    }
    if let Some((initial, ppo)) = refresh_from {
        trainer.enable_adversary_refresh(&initial, ppo, refreshes_done)?;
    }
    let cfg = trainer.config().clone();
    let metrics_path = out.join("metrics.jsonl");
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .map_err(io(&metrics_path))?;
    let bar = ProgressBar::with_draw_target(Some(trainer.budget()), ProgressDrawTarget::stderr());
    let unit = if trainer.is_offline() {
        "updates"
    } else {
        "env steps"
    };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {unit} {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.progress());
    let start = Instant::now();
    let interval = trainer.log_interval();
    let mut next_log = (trainer.progress() / interval + 1) * interval;
    let mut stats = Vec::new();
    let mut robust = Vec::new();
    let mut returns = Vec::new();
    let mut reanalysed = 0;
    let mut wc_returns = Vec::new();
    let mut adv_returns = Vec::new();
    while !trainer.finished() {
        let report = trainer.iterate()?;
        reanalysed += report.reanalysed_steps;
        wc_returns.extend(report.wc_returns);
        adv_returns.extend(report.adversary.and_then(|a| a.victim_return));
        stats.extend(report.stats);
        robust.extend(report.robust);
        returns.extend(report.returns);
        bar.set_position(trainer.progress());
        let last = trainer.finished();
        if trainer.progress() >= next_log || last {
            next_log = (trainer.progress() / interval + 1) * interval;
            let (eval_return, eval_std) = if cfg.eval_episodes > 0 {
                let outcome = trainer.evaluate(cfg.eval_episodes, eval_seed(&cfg))?;
                let (m, s) = mean_std(&outcome.returns);
                (Some(m), Some(s))
            } else {
                (None, None)
            };
            let line = MetricsLine {
                env_steps: report.env_steps,
                updates: report.updates,
                wall_s: start.elapsed().as_secs_f64(),
                loss: UpdateStats::mean(&stats),
                robust: RobustStats::mean(&robust),
                collect_return: mean_of(&returns),
                eval_return,
                eval_std,
                eval_episodes: cfg.eval_episodes,
                reanalysed_steps: (reanalysed > 0).then_some(reanalysed),
                collect_return_wc: mean_of(&wc_returns),
                adv_refreshes: trainer.adversary_refresh().map(|r| r.refreshes()),
                adv_victim_return: mean_of(&adv_returns),
            };
            let text = serde_json::to_string(&line).map_err(|e| TrainError::Json {
                path: metrics_path.clone(),
                message: e.to_string(),
            })?;
            writeln!(metrics, "{text}").map_err(io(&metrics_path))?;
            bar.set_message(format!(
                "eval {:.1} | loss {:.3}",
                eval_return.unwrap_or(f64::NAN),
                line.loss
                    .as_ref()
                    .map(|l| l.total)
                    .or(line.robust.as_ref().map(|r| r.total))
                    .unwrap_or(f32::NAN)
            ));
            if !bar.is_hidden() {
                bar.println(&text);
            } else {
                eprintln!("{text}");
            }
            stats.clear();
            robust.clear();
            returns.clear();
            wc_returns.clear();
            adv_returns.clear();
            reanalysed = 0;
            save(out, &trainer)?;
        }
    }
    bar.finish();
    crate::plot::learning_curve(out)?;
    Ok(())
}

/// The worst-case attacker factory for `--adversary SPEC`: a learned adversary (`ppo:DIR`,
/// `ddpg:DIR`, trained with `rz_train adversary` for the same env and observation size), or a
/// noise mode (`uniform` | `gaussian`) — a stand-in that is NOT a worst case, for wiring and
/// tests only. The adversary plays with the run's budget `eps`.
pub fn worst_case_factory(
    spec: &str,
    eps: rz_core::perturb::Epsilon,
    env: rz_core::env::EnvKind,
    obs_dim: usize,
) -> Result<AttackerFactory, TrainError> {
    match AttackSpec::parse(spec)? {
        AttackSpec::Learned(_, dir) => {
            let (_, attacker) = rz_store::adversary::load(&dir, env, obs_dim, eps)?;
            Ok(learned_factory(attacker))
        }
        AttackSpec::Noise(mode) => {
            rz_core::perturb::noise_attacker(&mode, eps)?;
            Ok(Box::new(move |_| {
                rz_core::perturb::noise_attacker(&mode, eps)
                    .expect("mode validated when the factory was built")
            }))
        }
        AttackSpec::Mad => Err(rz_core::CoreError::InvalidConfig {
            field: "adversary",
            value: spec.to_string(),
            reason: "the white-box attack does not collect training data: expected ppo:DIR, ddpg:DIR, uniform or gaussian",
        }
        .into()),
    }
}

/// Every collector environment plays a copy of `attacker` (loaded once).
pub fn learned_factory(attacker: LearnedAttacker) -> AttackerFactory {
    Box::new(move |_| Box::new(attacker.with_eps(attacker.eps())))
}
