//! `rz_train baseline`: trains a model-free baseline agent — vanilla PPO, or ATLA-PPO with its
//! adversary ([`rz_core::atla`]) — to a budget of agent env steps, with a metrics line (JSON)
//! and a greedy natural evaluation every `eval_every` agent steps, and saves it as a baseline
//! folder ([`rz_store::baseline`]; an ATLA agent's final adversary in `OUT/adversary/`). The
//! run is made in one go (it is cheap: no search); a killed run starts over.

use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{TrainError, io};
use crate::stats::mean_std;
use rz_core::adversary::LearnedAttacker;
use rz_core::atla::{AtlaConfig, AtlaTrainer, PolicyAgent, evaluate};
use rz_core::env::EnvSpec;
use rz_core::perturb::{EpsUnit, Epsilon, StdScale};
use rz_core::train::purpose;
use rz_store::baseline::{self, BaselineMeta};

/// The two baselines.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BaselineAlgo {
    /// PPO without an adversary.
    Ppo,
    /// ATLA-PPO: PPO alternating with a PPO observation adversary.
    AtlaPpo,
}

impl BaselineAlgo {
    /// `ppo` or `atla-ppo`.
    pub fn parse(s: &str) -> Result<Self, TrainError> {
        match s {
            "ppo" => Ok(Self::Ppo),
            "atla-ppo" => Ok(Self::AtlaPpo),
            other => Err(TrainError::Core(rz_core::CoreError::InvalidConfig {
                field: "algo",
                value: other.to_string(),
                reason: "a baseline is ppo or atla-ppo",
            })),
        }
    }

    /// Its name in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ppo => "ppo",
            Self::AtlaPpo => "atla-ppo",
        }
    }
}

/// What `rz_train baseline` was asked for.
#[derive(Clone, Debug)]
pub struct BaselineArgs {
    /// The task (continuous actions).
    pub env: EnvSpec,
    /// PPO or ATLA-PPO.
    pub algo: BaselineAlgo,
    /// The adversary's budget (ATLA-PPO only, > 0).
    pub eps: Epsilon,
    /// Its unit: raw, or std (standard deviations of the agent's running normaliser).
    pub eps_unit: EpsUnit,
    /// Agent env steps to train for.
    pub env_steps: u64,
    /// Seed of every stream.
    pub seed: u64,
    /// The baseline folder written.
    pub out: PathBuf,
    /// Settings (`--config` over the defaults).
    pub config: AtlaConfig,
    /// Agent steps between two metrics lines (each with a greedy evaluation).
    pub eval_every: u64,
    /// Episodes of each greedy evaluation (one per copy).
    pub eval_episodes: usize,
    /// Episodes of the final evaluation (`OUT/eval.json`, seed [`FINAL_SEED`]).
    pub final_episodes: usize,
}

/// The seed of the final evaluation (the one `rz_train eval` reports use).
pub const FINAL_SEED: u64 = 12345;

/// `OUT/eval.json`: the final agent's greedy return, natural and under its own final
/// adversary (ATLA-PPO: the attacker it was trained against last, the seen protocol).
#[derive(Debug, Serialize)]
pub struct FinalEval {
    /// `ppo` or `atla-ppo`.
    pub algo: String,
    /// The task.
    pub env: String,
    /// The training adversary's budget.
    pub eps: f64,
    /// Its unit.
    pub eps_unit: EpsUnit,
    /// Episodes per figure.
    pub episodes: usize,
    /// Their seed.
    pub seed: u64,
    /// Natural return, mean and std.
    pub natural: (f64, f64),
    /// Under its own final adversary, mean and std (ATLA-PPO only).
    pub own_adversary: Option<(f64, f64)>,
}

/// One line of `OUT/metrics.jsonl`.
#[derive(Debug, Serialize)]
struct Line {
    env_steps: u64,
    adversary_env_steps: u64,
    /// The budget of the last round (below ε while it ramps up).
    eps: f64,
    wall_s: f64,
    /// Mean agent return of the training episodes since the last line (under the adversary).
    train_return: Option<f64>,
    /// Mean agent return in the adversary's rollouts since the last line.
    attacked_return: Option<f64>,
    eval_return: f64,
    eval_std: f64,
    eval_episodes: usize,
    policy_loss: f32,
    approx_kl: f32,
}

fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// The greedy return of `policy` over `episodes` episodes (one per copy, seed `seed`, the
/// evaluation purpose's streams), natural or under `attacker` (its ε measured with the scale
/// given, or raw).
pub fn greedy_returns(
    policy: &PolicyAgent,
    env: &EnvSpec,
    episodes: usize,
    seed: u64,
    attacker: Option<(&mut LearnedAttacker, Option<&StdScale>)>,
) -> Result<Vec<f64>, TrainError> {
    let envs = crate::envs::factory().make(env, episodes, seed, purpose::EVAL_ENV)?;
    Ok(evaluate(policy, envs, attacker)?)
}

/// Trains the baseline and writes its folder (see the module docs).
pub fn run(args: &BaselineArgs) -> Result<(), TrainError> {
    let eps = match args.algo {
        BaselineAlgo::Ppo => Epsilon::ZERO,
        BaselineAlgo::AtlaPpo if args.eps.get() > 0.0 => args.eps,
        BaselineAlgo::AtlaPpo => {
            return Err(TrainError::Core(rz_core::CoreError::InvalidConfig {
                field: "eps",
                value: "0".into(),
                reason: "atla-ppo trains against an adversary: give --eps > 0",
            }));
        }
    };
    let mut config = args.config.clone();
    if args.algo == BaselineAlgo::Ppo {
        config.adversary_iterations = 0;
    }
    let start = Instant::now();
    let budget = (eps, args.eps_unit);
    let mut t = AtlaTrainer::new(config, &args.env, crate::envs::factory(), budget, args.seed)?;
    std::fs::create_dir_all(&args.out).map_err(io(&args.out))?;
    let metrics = args.out.join("metrics.jsonl");
    let mut file = std::fs::File::create(&metrics).map_err(io(&metrics))?;
    let (mut train, mut attacked) = (Vec::new(), Vec::new());
    let mut next = args.eval_every;
    let mut adv_steps = 0;
    while t.agent_steps() < args.env_steps {
        let r = t.round()?;
        train.extend(r.agent_returns);
        attacked.extend(r.attacked_returns);
        adv_steps = r.adversary_steps;
        if r.agent_steps >= next || r.agent_steps >= args.env_steps {
            next = (r.agent_steps / args.eval_every + 1) * args.eval_every;
            let policy = t.policy()?;
            let eval = greedy_returns(&policy, &args.env, args.eval_episodes, args.seed, None)?;
            let (m, s) = mean_std(&eval);
            let line = Line {
                env_steps: r.agent_steps,
                adversary_env_steps: adv_steps,
                eps: r.eps,
                wall_s: start.elapsed().as_secs_f64(),
                train_return: mean(&std::mem::take(&mut train)),
                attacked_return: mean(&std::mem::take(&mut attacked)),
                eval_return: m,
                eval_std: s,
                eval_episodes: eval.len(),
                policy_loss: r.policy_loss,
                approx_kl: r.approx_kl,
            };
            let text = serde_json::to_string(&line).map_err(|e| TrainError::Json {
                path: metrics.clone(),
                message: e.to_string(),
            })?;
            writeln!(file, "{text}").map_err(io(&metrics))?;
            eprintln!("{text}");
        }
    }
    save(args, &t, adv_steps, start.elapsed().as_secs_f64())?;
    final_eval(args, &t)
}

fn final_eval(args: &BaselineArgs, t: &AtlaTrainer) -> Result<(), TrainError> {
    let policy = t.policy()?;
    let (n, seed) = (args.final_episodes, FINAL_SEED);
    let natural = mean_std(&greedy_returns(&policy, &args.env, n, seed, None)?);
    let scale = (t.eps_unit() == EpsUnit::Std).then(|| policy.normalizer().std_scale());
    let own_adversary = match t.attacker() {
        Some(mut att) => {
            let attack = Some((&mut att, scale.as_ref()));
            Some(mean_std(&greedy_returns(
                &policy, &args.env, n, seed, attack,
            )?))
        }
        None => None,
    };
    let report = FinalEval {
        algo: args.algo.name().to_string(),
        env: args.env.name(),
        eps: t.eps().get(),
        eps_unit: t.eps_unit(),
        episodes: n,
        seed,
        natural,
        own_adversary,
    };
    eprintln!(
        "{} {}: natural {:.1} ± {:.1}{}",
        report.env,
        report.algo,
        natural.0,
        natural.1,
        own_adversary.map_or(String::new(), |(m, s)| format!(
            ", under its own adversary (eps {} {}) {m:.1} ± {s:.1}",
            report.eps,
            report.eps_unit.name()
        ))
    );
    crate::eval::write(&report, &args.out.join("eval.json"))
}

fn save(
    args: &BaselineArgs,
    t: &AtlaTrainer,
    adv_steps: u64,
    wall_s: f64,
) -> Result<(), TrainError> {
    let policy = t.policy()?;
    let meta = BaselineMeta {
        format: baseline::FORMAT,
        algo: args.algo.name().to_string(),
        env: args.env.clone(),
        action_space: policy.space().clone(),
        eps: t.eps(),
        eps_unit: t.eps_unit(),
        seed: args.seed,
        env_steps: t.agent_steps(),
        adversary_env_steps: adv_steps,
        obs_dim: policy.normalizer().dim(),
        wall_s,
        normalizer: policy.normalizer().clone(),
        config: t.config().clone(),
    };
    baseline::save(&args.out, &meta, &policy)?;
    if let Some(attacker) = t.attacker() {
        save_adversary(&args.out, t, &meta, &attacker)?;
    }
    Ok(())
}

/// The ATLA agent's final adversary, in the adversary folder format, its victim `out`.
fn save_adversary(
    out: &Path,
    t: &AtlaTrainer,
    meta: &BaselineMeta,
    attacker: &LearnedAttacker,
) -> Result<(), TrainError> {
    use rz_core::adversary::{AdvAlgo, AdversaryConfig};
    let config = AdversaryConfig {
        ppo: t.config().adversary.clone(),
        ..AdversaryConfig::default()
    };
    let adv = rz_store::adversary::AdversaryMeta {
        format: rz_store::adversary::FORMAT,
        algo: AdvAlgo::Ppo,
        eps: meta.eps,
        eps_unit: meta.eps_unit,
        victim: out.display().to_string(),
        victim_env_steps: meta.env_steps,
        env: meta.env.clone(),
        obs_dim: meta.obs_dim,
        hidden: config.ppo.hidden,
        seed: meta.seed,
        env_steps: meta.adversary_env_steps,
        wall_s: meta.wall_s,
        final_victim_return: None,
        normalizer: attacker.normalizer().clone(),
        config,
        victim_defense: None,
    };
    rz_store::adversary::save(&out.join(baseline::ADVERSARY), &adv, attacker)?;
    Ok(())
}
