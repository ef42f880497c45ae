//! `rz_train robustness`: one agent judged under every protocol of SPEC section 5, at one or
//! more budgets (issue 28).
//!
//! At each ε, side by side:
//! - **seen**: the fixed attacker the agent was trained against (`--seen`; the paper's own
//!   protocol, which evaluates with the adversary it collected D_WC with);
//! - **transfer**: fixed attackers trained against other agents (`--transfer`);
//! - **adaptive**: a portfolio searched or trained against this very agent *at this ε* — PPO
//!   at several seeds and hyperparameter settings, DDPG, the white-box `mad` (and with
//!   `--critic` the white-box `critic`), and the best
//!   constant corner of the ε-box (all 2^d for d ≤ 8, a random sample beyond) — and its
//!   minimum, the adaptive worst case; each learned member's curve says whether it was still
//!   improving when its training stopped;
//! - **random**: uniform and Gaussian noise.
//!
//! Writes `report.json` (format 2), `report.md`, `return_vs_eps.png`, every evaluation under
//! `eps<E>/evals/` and the adversaries it trained under `eps<E>/adversaries/<label>/`. A rerun
//! into the same folder reuses every adversary already trained with the same settings, so a
//! killed report resumes where its training stopped.

mod portfolio;
pub mod report;

use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::defense::DefensePlan;
use crate::error::{TrainError, io};
use crate::eval::{
    AttackSpec, EvalReport, PreparedAttack, baseline_scale, run_agent, run_baseline, write,
};
use crate::plot::{Series, lines};
use rz_core::adversary::{AdvAlgo, AdversaryConfig};
use rz_core::atla::PolicyAgent;
use rz_core::defense::Defense;
use rz_core::env::EnvSpec;
use rz_core::perturb::{EpsUnit, Epsilon};
use rz_store::baseline::BaselineMeta;
use rz_store::checkpoint::{Agent, load_agent};

pub use report::{AtEps, Protocol, Report, Row, markdown, worst};

/// A PPO hyperparameter setting of the adaptive portfolio.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PpoSetting {
    /// The adversary configuration as given (`--adv-config`, else the defaults).
    Default,
    /// An entropy bonus of 0.01 and a third of the learning rate: slower, wider exploration.
    Entropy,
}

impl PpoSetting {
    /// Parses `default` or `entropy`.
    pub fn parse(name: &str) -> Result<Self, TrainError> {
        match name {
            "default" => Ok(Self::Default),
            "entropy" => Ok(Self::Entropy),
            other => Err(rz_core::CoreError::InvalidConfig {
                field: "ppo_settings",
                value: other.to_string(),
                reason: "expected default or entropy",
            }
            .into()),
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Default => "default",
            Self::Entropy => "entropy",
        }
    }

    /// `base` with this setting applied.
    pub fn apply(self, base: &AdversaryConfig) -> AdversaryConfig {
        let mut c = base.clone();
        if self == Self::Entropy {
            c.ppo.entropy_coef = 0.01;
            c.ppo.learning_rate = base.ppo.learning_rate / 3.0;
        }
        c
    }
}

/// The adaptive portfolio: what is trained or searched against the agent at every ε.
#[derive(Clone, Debug, Serialize)]
pub struct Portfolio {
    /// PPO seeds per setting (`adv_seed`, `adv_seed + 1`, ...).
    pub ppo_seeds: usize,
    /// PPO settings.
    pub ppo_settings: Vec<PpoSetting>,
    /// A DDPG adversary (seed `adv_seed`).
    pub ddpg: bool,
    /// The white-box `mad`.
    pub mad: bool,
    /// The white-box `critic` (off unless asked for: the reports before it lack it).
    pub critic: bool,
    /// Random corners tried when the observation has more than [`EXHAUSTIVE_CORNERS`]
    /// dimensions (all 2^d are tried up to that); 0: no corner search.
    pub corners: usize,
    /// Screening episodes per corner.
    pub corner_episodes: usize,
    /// Adversaries already trained against this agent (`--adaptive ALGO:DIR`), each joining
    /// the portfolio at the ε it was trained at.
    pub given: Vec<(AdvAlgo, PathBuf)>,
}

/// Up to this many observation dimensions every corner of the ε-box is tried.
pub const EXHAUSTIVE_CORNERS: usize = 8;

/// What the command was asked to do.
#[derive(Clone, Debug)]
pub struct RobustnessArgs {
    /// The agent's run folder.
    pub checkpoint: PathBuf,
    /// The budgets, the headline first; every one gets its own adaptive portfolio.
    pub eps: Vec<Epsilon>,
    /// Their unit (and that of every attack and adversary here).
    pub eps_unit: EpsUnit,
    /// Report folder.
    pub out: PathBuf,
    /// The fixed attacker the agent was trained against.
    pub seen: Option<PathBuf>,
    /// Fixed attackers trained against other agents.
    pub transfer: Vec<PathBuf>,
    /// The adaptive portfolio.
    pub portfolio: Portfolio,
    /// Evaluation episodes per row.
    pub episodes: usize,
    /// Environment steps of each adversary trained here.
    pub adv_steps: u64,
    /// Evaluation seed.
    pub seed: u64,
    /// First seed of the adversaries' training.
    pub adv_seed: u64,
    /// Adversary hyperparameters (the `default` PPO setting and DDPG).
    pub adv_config: AdversaryConfig,
    /// The agent's run-time defenses: every row at ε but the bare natural one is played with
    /// them, their radius ε unless a spec gives one, and every adversary is trained against
    /// them.
    pub defense: DefensePlan,
}

/// The agent judged: a MuZero run folder, or a model-free baseline (`rz_train baseline`),
/// which has no search (so no run-time defense) and no networks the white-box attacks read.
pub(crate) enum Judged {
    /// A MuZero agent (S-MuZero, RobustZero and their variants).
    MuZero(Box<Agent>),
    /// A PPO or ATLA-PPO agent.
    Baseline(Box<(BaselineMeta, PolicyAgent)>),
}

impl Judged {
    fn load(dir: &Path) -> Result<Self, TrainError> {
        if rz_store::baseline::is_baseline(dir) {
            return Ok(Self::Baseline(Box::new(rz_store::baseline::load(dir)?)));
        }
        let device = rz_core::net::backend::Backend::Flex.device()?;
        Ok(Self::MuZero(Box::new(load_agent(dir, &device)?)))
    }

    /// The task.
    pub fn env(&self) -> &EnvSpec {
        match self {
            Self::MuZero(a) => &a.config.env,
            Self::Baseline(b) => &b.0.env,
        }
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        match self {
            Self::MuZero(a) => a.state.spec.obs_dim,
            Self::Baseline(b) => b.0.obs_dim,
        }
    }

    /// The MuZero agent, when it is one.
    pub fn muzero(&self) -> Option<&Agent> {
        match self {
            Self::MuZero(a) => Some(a),
            Self::Baseline(_) => None,
        }
    }

    /// The file whose CRC-32 identifies the weights adversaries were trained against.
    fn weights(&self, dir: &Path) -> PathBuf {
        match self {
            Self::MuZero(a) => a.checkpoint.join("model.bpk"),
            Self::Baseline(_) => dir.join(rz_store::baseline::ACTOR),
        }
    }

    /// Algorithm name and training env steps, for the report.
    fn identity(&self) -> (String, u64) {
        match self {
            Self::MuZero(a) => (a.config.algo.name().into(), a.state.env_steps),
            Self::Baseline(b) => (b.0.algo.clone(), b.0.env_steps),
        }
    }
}

/// One agent loaded, and how its evaluations are run and written.
pub(crate) struct Judge<'a> {
    pub args: &'a RobustnessArgs,
    pub agent: Judged,
    /// CRC-32 of the agent's `model.bpk`: adversaries trained against other weights (an agent
    /// retrained into the same folder) are never reused.
    pub victim_crc: u32,
    /// The defenses, their filter fitted on this agent.
    pub plan: DefensePlan,
}

impl Judge<'_> {
    /// The defenses the agent plays with at budget `at` (none at 0: the bare agent).
    pub fn defense_at(&self, at: Epsilon) -> Result<Defense, TrainError> {
        match self.agent.muzero() {
            Some(agent) if at.get() > 0.0 => self.plan.at(agent, at, self.args.eps_unit),
            _ => Ok(Defense::NONE),
        }
    }

    /// The resolved label of [`Self::defense_at`] (`None`: undefended), as adversaries record it.
    pub fn defense_label(&self, at: Epsilon) -> Option<String> {
        self.defense_at(at).ok().and_then(|d| d.label())
    }

    /// Evaluates `spec` at `eps` with `episodes` episodes at `seed`, the agent defended as at
    /// budget `at`; writes the JSON to `file` (relative to the report folder) unless it is
    /// `None`, and returns the report.
    pub fn evaluate(
        &self,
        spec: AttackSpec,
        eps: Option<Epsilon>,
        at: Epsilon,
        episodes: usize,
        seed: u64,
        file: Option<&str>,
    ) -> Result<(EvalReport, f64), TrainError> {
        let t = Instant::now();
        let unit = self.args.eps_unit;
        let dir = &self.args.checkpoint;
        let r = match &self.agent {
            Judged::MuZero(agent) => {
                let mut prepared = PreparedAttack::new(spec, eps, unit, agent)?;
                if let Some(d) = &self.plan.dynamics {
                    prepared = prepared.with_dynamics(d);
                }
                let defense = self.defense_at(at)?;
                run_agent(agent, dir, &prepared, &defense, episodes, seed, None)?
            }
            Judged::Baseline(b) => {
                let (meta, policy) = (&b.0, &b.1);
                let scale = baseline_scale(unit, meta);
                let target = (&meta.env, meta.obs_dim);
                let prepared = PreparedAttack::prepare(spec, eps, unit, target, scale)?;
                run_baseline(meta, policy, dir, &prepared, episodes, seed)?
            }
        };
        if let Some(f) = file {
            write(&r, &self.args.out.join(f))?;
        }
        Ok((r, t.elapsed().as_secs_f64()))
    }

    /// A full evaluation (the report's episodes and seed) as a row.
    pub fn row(
        &self,
        protocol: Protocol,
        label: &str,
        spec: AttackSpec,
        eps: Epsilon,
        adversary: Option<report::AdversaryRef>,
    ) -> Result<Row, TrainError> {
        let file = format!("{}/evals/{}.json", eps_dir(eps), label.replace(':', "_"));
        let kind = spec.name();
        let kind = kind.split(':').next().unwrap_or_default().to_string();
        let (r, wall_s) = self.evaluate(
            spec,
            Some(eps),
            eps,
            self.args.episodes,
            self.args.seed,
            Some(&file),
        )?;
        eprintln!(
            "{:>9} {label:<22} eps {} -> {:8.2} ± {:.2} ({wall_s:.0} s)",
            protocol.name(),
            r.eps,
            r.mean,
            r.std
        );
        Ok(Row {
            protocol,
            attack: label.to_string(),
            kind,
            white_box: r.white_box,
            eps: r.eps,
            mean: r.mean,
            std: r.std,
            max_linf_observed: r.max_linf_observed,
            queries: r.queries,
            wall_s,
            evaluation: file,
            adversary,
            overridden: (r.defense.as_ref().and_then(|d| d.stats))
                .map(|s| s.overrides as f64 / s.decisions.max(1) as f64),
        })
    }
}

/// The folder of one ε's evaluations and adversaries: `eps0.2`.
pub fn eps_dir(eps: Epsilon) -> String {
    format!("eps{}", eps.get())
}

fn check_args(args: &RobustnessArgs, agent: &Judged) -> Result<(), TrainError> {
    let mut seen = Vec::new();
    for e in &args.eps {
        if e.get() <= 0.0 || seen.contains(&e.get()) {
            return Err(rz_core::CoreError::InvalidConfig {
                field: "eps",
                value: e.get().to_string(),
                reason: "every budget must be > 0 and listed once",
            }
            .into());
        }
        seen.push(e.get());
    }
    if args.eps.is_empty() {
        return Err(rz_core::CoreError::InvalidConfig {
            field: "eps",
            value: String::new(),
            reason: "at least one budget",
        }
        .into());
    }
    // Given adversaries are checked before any slow work (the defenses once the filter's
    // dynamics are fitted, in `run`).
    let fixed = args.seen.iter().chain(&args.transfer);
    let given = args.portfolio.given.iter().map(|(_, d)| d);
    for d in fixed.chain(given) {
        rz_store::adversary::load(d, agent.env(), agent.obs_dim(), args.eps[0])?;
    }
    Ok(())
}

/// Runs every protocol at every ε.
pub fn run(args: &RobustnessArgs) -> Result<Report, TrainError> {
    let start = Instant::now();
    let agent = Judged::load(&args.checkpoint)?;
    check_args(args, &agent)?;
    std::fs::create_dir_all(&args.out).map_err(io(&args.out))?;
    let victim_crc = rz_store::manifest::file_crc32(&agent.weights(&args.checkpoint))?;
    let mut plan = args.defense.clone();
    match agent.muzero() {
        Some(a) => plan.fit(a)?,
        None if plan.is_on() => {
            return Err(rz_core::CoreError::InvalidConfig {
                field: "defense",
                value: plan.label().unwrap_or_default(),
                reason: "the run-time defenses act on a searching agent's root; a baseline agent has none",
            }
            .into());
        }
        None => {}
    }
    if let Some(d) = &plan.dynamics {
        write(d, &args.out.join("dynamics.json"))?;
    }
    let judge = Judge {
        args,
        agent,
        victim_crc,
        plan,
    };
    // Every budget's defenses can be made (a radius > 0, a normaliser for std units).
    for &e in &args.eps {
        judge.defense_at(e)?;
    }
    let natural = judge.row(
        Protocol::Natural,
        "none",
        AttackSpec::Noise("none".into()),
        Epsilon::ZERO,
        None,
    )?;
    let mut at = Vec::new();
    for &eps in &args.eps {
        at.push(at_eps(&judge, eps)?);
    }
    let (algo, agent_env_steps) = judge.agent.identity();
    let report = Report {
        format: 2,
        checkpoint: args.checkpoint.display().to_string(),
        env: judge.agent.env().name(),
        algo,
        agent_env_steps,
        eps_unit: args.eps_unit,
        episodes: args.episodes,
        seed: args.seed,
        portfolio: args.portfolio.clone(),
        defense: args.defense.label(),
        natural,
        at,
        wall_s: start.elapsed().as_secs_f64(),
    };
    write_outputs(&report, &args.out)?;
    Ok(report)
}

/// Every protocol at one ε.
fn at_eps(judge: &Judge, eps: Epsilon) -> Result<AtEps, TrainError> {
    let args = judge.args;
    let mut a = AtEps::new(eps.get());
    if args.defense.is_on() {
        // The defended agent's own clean return at this budget.
        let none = AttackSpec::Noise("none".into());
        a.natural = Some(judge.row(Protocol::Natural, "none", none, eps, None)?);
    }
    if let Some(dir) = &args.seen {
        a.seen.push(portfolio::fixed_row(
            judge,
            Protocol::Seen,
            "seen",
            dir,
            eps,
        )?);
    }
    for (i, dir) in args.transfer.iter().enumerate() {
        let label = format!("transfer-{}", i + 1);
        a.transfer.push(portfolio::fixed_row(
            judge,
            Protocol::Transfer,
            &label,
            dir,
            eps,
        )?);
    }
    portfolio::adaptive(judge, eps, &mut a)?;
    for mode in ["uniform", "gaussian"] {
        a.random.push(judge.row(
            Protocol::Random,
            mode,
            AttackSpec::Noise(mode.into()),
            eps,
            None,
        )?);
    }
    a.conclude();
    Ok(a)
}

fn write_outputs(report: &Report, out: &Path) -> Result<(), TrainError> {
    write(report, &out.join("report.json"))?;
    let md = out.join("report.md");
    std::fs::write(&md, markdown(report)).map_err(io(&md))?;
    let curve = |pick: &dyn Fn(&AtEps) -> Option<f64>| -> Vec<(f64, f64)> {
        std::iter::once((0.0, report.natural.mean))
            .chain(report.at.iter().filter_map(|a| Some((a.eps, pick(a)?))))
            .collect()
    };
    let mut series = vec![
        Series {
            label: "adaptive worst case".into(),
            points: curve(&|a| a.adaptive_worst.as_ref().map(|w| w.mean)),
        },
        Series {
            label: "uniform noise".into(),
            points: curve(&|a| a.random.first().map(|r| r.mean)),
        },
    ];
    if report.at.iter().any(|a| !a.seen.is_empty()) {
        series.push(Series {
            label: "seen attacker".into(),
            points: curve(&|a| a.seen.first().map(|r| r.mean)),
        });
    }
    let unit = report.eps_unit.name();
    lines(
        &out.join("return_vs_eps.png"),
        &format!(
            "{} {} under attack (eps in {unit} units)",
            report.algo, report.env
        ),
        &format!("eps (l_inf, {unit} units)"),
        &format!("mean return over {} episodes", report.episodes),
        &series,
    )
}
