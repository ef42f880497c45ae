//! `rz_train adversary`: trains a learned observation adversary (PPO or DDPG, black-box)
//! against a frozen victim checkpoint, with a progress bar, and saves it as an adversary folder
//! ([`rz_store::adversary`]: `adversary.json`, `actor.bpk`) plus:
//! - `metrics.jsonl`: one line per iteration (victim return under attack, losses),
//! - `learning_curve.png`: the victim's return under the adversary during training.

use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use crate::defense::DefensePlan;
use crate::error::{TrainError, io};
use crate::plot::{Series, lines};
use crate::stats::mean_std;
use rz_core::adversary::{AdvAlgo, AdversaryConfig, LearnedAttacker, VictimSpec};
use rz_core::perturb::{EpsUnit, Epsilon};
use rz_core::train::inference_model;
use rz_store::adversary::{AdversaryMeta, FORMAT, save};
use rz_store::checkpoint::load_agent;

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

/// What a training run produced.
pub struct TrainedAdversary {
    /// The saved metadata.
    pub meta: AdversaryMeta,
    /// The attacker (at the trained ε).
    pub attacker: LearnedAttacker,
}

/// `learning_curve.png`: the victim's return per training iteration (nothing without one).
fn plot_curve(out: &Path, meta: &AdversaryMeta, curve: Vec<(f64, f64)>) -> Result<(), TrainError> {
    if curve.is_empty() {
        return Ok(());
    }
    lines(
        &out.join("learning_curve.png"),
        &format!(
            "{} adversary vs {} victim, eps {} ({} units)",
            meta.algo.name(),
            meta.env.name(),
            meta.eps.get(),
            meta.eps_unit.name()
        ),
        "adversary environment steps",
        "victim return under attack (exploring adversary)",
        &[Series {
            label: "victim return per iteration".into(),
            points: curve,
        }],
    )
}

/// What to train: an adversary of `algo` against the victim in `victim`, at budget `eps`.
pub struct AdversaryJob<'a> {
    /// The victim's run folder.
    pub victim: &'a Path,
    /// PPO or DDPG.
    pub algo: AdvAlgo,
    /// The l_inf budget, in `unit`.
    pub eps: Epsilon,
    /// Its unit.
    pub unit: EpsUnit,
    /// Environment steps of the training.
    pub env_steps: u64,
    /// Seed of the training.
    pub seed: u64,
    /// The adversary folder written.
    pub out: &'a Path,
    /// Hyperparameters.
    pub config: AdversaryConfig,
    /// The victim's run-time defenses, in the loop of every step (radii: `eps` unless a spec
    /// gives one); a filter is fitted here unless the plan already was.
    pub defense: &'a DefensePlan,
    /// No progress bar.
    pub quiet: bool,
}

/// Trains the adversary of `job` and saves it into `job.out`. The victim plays in the calling
/// thread's float mode (the `rz_train` binary sets the victim run's own, see
/// `flush_denormals`).
pub fn train(job: AdversaryJob) -> Result<TrainedAdversary, TrainError> {
    if job.env_steps == 0 {
        return Err(rz_core::CoreError::InvalidConfig {
            field: "env_steps",
            value: "0".into(),
            reason: "must be >= 1",
        }
        .into());
    }
    if rz_store::baseline::is_baseline(job.victim) {
        return train_against_baseline(job);
    }
    let device = Device::flex();
    let agent = load_agent(job.victim, &device)?;
    let obs_dim = agent.state.spec.obs_dim;
    let env = agent.config.env.clone();
    // In std units the adversary sees the standardised observation and moves each dimension by
    // up to ε·σ_d of the victim's normaliser; it plays wrapped in the same scale.
    let std_units = crate::eval::std_scale(job.unit, &agent)?;
    let mut plan = job.defense.clone();
    plan.fit(&agent)?;
    let defense = plan.at(&agent, job.eps, job.unit)?;
    let victim_defense = defense.label();
    let mut victim = inference_model(agent.net, agent.state.spec.clone(), agent.config.backend)?;
    let mut trainer = job.config.trainer(
        job.algo,
        VictimSpec {
            env: env.clone(),
            envs: crate::envs::factory(),
            search: agent.config.search.clone(),
            std_units,
            defense,
        },
        job.eps,
        job.seed,
    )?;
    std::fs::create_dir_all(job.out).map_err(io(job.out))?;
    let start = Instant::now();
    let trained = train_loop(&mut trainer, &mut victim, job.env_steps, job.out, job.quiet)?;
    let target = (env, obs_dim, agent.state.env_steps);
    finish(job, &trainer, trained, start, target, victim_defense)
}

/// [`train`] against a baseline agent (`rz_train baseline`): the PPO or ATLA-PPO policy acts
/// in the loop directly (no search, so no run-time defense); in std units it is measured with
/// the agent's frozen normaliser.
fn train_against_baseline(job: AdversaryJob) -> Result<TrainedAdversary, TrainError> {
    let (meta, mut victim) = rz_store::baseline::load(job.victim)?;
    if job.defense.label().is_some() {
        return Err(rz_core::CoreError::InvalidConfig {
            field: "defense",
            value: job.defense.label().unwrap_or_default(),
            reason: "the run-time defenses act on a searching agent's root; a baseline agent has none",
        }
        .into());
    }
    let mut trainer = job.config.trainer(
        job.algo,
        VictimSpec {
            env: meta.env.clone(),
            envs: crate::envs::factory(),
            search: rz_core::search::SearchConfig::default(),
            std_units: crate::eval::baseline_scale(job.unit, &meta),
            defense: rz_core::defense::Defense::NONE,
        },
        job.eps,
        job.seed,
    )?;
    std::fs::create_dir_all(job.out).map_err(io(job.out))?;
    let start = Instant::now();
    let (curve, all_returns) =
        train_loop(&mut trainer, &mut victim, job.env_steps, job.out, job.quiet)?;
    let victim_env_steps = meta.env_steps;
    finish(
        job,
        &trainer,
        (curve, all_returns),
        start,
        (meta.env, meta.obs_dim, victim_env_steps),
        None,
    )
}

/// Saves what [`train_loop`] trained (the adversary folder and its learning curve).
fn finish(
    job: AdversaryJob,
    trainer: &rz_core::adversary::AdversaryTrainer,
    (curve, all_returns): (Curve, Vec<(u64, f64)>),
    start: Instant,
    (env, obs_dim, victim_env_steps): (rz_core::env::EnvSpec, usize, u64),
    victim_defense: Option<String>,
) -> Result<TrainedAdversary, TrainError> {
    let wall_s = start.elapsed().as_secs_f64();
    let cutoff = job.env_steps - job.env_steps / 10;
    let tail: Vec<f64> = all_returns
        .iter()
        .filter(|(s, _)| *s >= cutoff)
        .map(|(_, r)| *r)
        .collect();
    let attacker = trainer.attacker(job.eps);
    let meta = AdversaryMeta {
        format: FORMAT,
        algo: job.algo,
        eps: job.eps,
        eps_unit: job.unit,
        victim: job.victim.display().to_string(),
        victim_env_steps,
        env,
        obs_dim,
        hidden: job.config.hidden(job.algo),
        seed: job.seed,
        env_steps: trainer.env_steps(),
        wall_s,
        final_victim_return: (!tail.is_empty()).then(|| mean_std(&tail).0),
        normalizer: attacker.normalizer().clone(),
        config: job.config,
        victim_defense,
    };
    save(job.out, &meta, &attacker)?;
    plot_curve(job.out, &meta, curve)?;
    Ok(TrainedAdversary { meta, attacker })
}

/// (env steps, mean return) points of a learning curve.
type Curve = Vec<(f64, f64)>;

/// Iterates `trainer` against `victim` until `env_steps`, writing `out/metrics.jsonl` and a
/// progress bar; returns the learning curve (env steps, mean victim return per iteration) and
/// every finished episode's (env steps, return).
fn train_loop<V: rz_core::adversary::Victim>(
    trainer: &mut rz_core::adversary::AdversaryTrainer,
    victim: &mut V,
    env_steps: u64,
    out: &Path,
    quiet: bool,
) -> Result<(Curve, Vec<(u64, f64)>), TrainError> {
    let start = Instant::now();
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
    let mut curve = Vec::new();
    let mut all_returns: Vec<(u64, f64)> = Vec::new();
    while trainer.env_steps() < env_steps {
        let st = trainer.iterate(victim)?;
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
    Ok((curve, all_returns))
}
