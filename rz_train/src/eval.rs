//! `rz_train eval`: greedy evaluation of a checkpoint over N episodes, optionally under an
//! observation attack, printed as mean ± std and written as JSON.
//!
//! Attacks: `none`, `uniform`, `gaussian` (black-box noise), `ppo:ADV_DIR` / `ddpg:ADV_DIR`
//! (black-box learned adversaries, see [`rz_store::adversary`]), `corner:SIGNS` and
//! `switch:SIGNS@P` (a constant corner of the box, and one flipped every P steps), `mad`
//! (white-box: it reads the victim's own networks; the JSON then carries the number of model
//! queries it made) and `stealth:SIGNS@S` (white-box on the bias filter's dynamics). ε is in
//! `--eps-unit` units. `--filter` / `--defense` put the run-time defenses of
//! [`crate::defense`] in the agent's loop.

use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::defense::DefensePlan;
use crate::error::{TrainError, io};
use crate::record::EvalRecorder;
use crate::stats::mean_std;
use rz_core::adversary::AdvAlgo;
use rz_core::adversary::mad::{MadAttacker, MadConfig, Objective};
use rz_core::atla::PolicyAgent;
use rz_core::defense::{Defense, DefenseStats};
use rz_core::env::EnvSpec;
use rz_core::filter::{LinearDynamics, StealthOffset};
use rz_core::net::infer::BurnModel;
use rz_core::perturb::{
    AttackFaults, Attacker, EpsUnit, Epsilon, StdScale, StdUnits, noise_attacker, reporting,
};
use rz_core::search::RootRule;
use rz_core::train::{EvalOutcome, EvalStep, evaluate_observed, inference_model};
use rz_store::adversary::{self, AdversaryMeta};
use rz_store::baseline::BaselineMeta;
use rz_store::checkpoint::{Agent, load_agent};

/// A parsed `--attack` value.
#[derive(Clone, Debug, PartialEq)]
pub enum AttackSpec {
    /// `none`, `uniform` or `gaussian`.
    Noise(String),
    /// The white-box KL attack.
    Mad,
    /// The white-box critic attack on the victim's own model (`rz_core::adversary::mad`).
    Critic,
    /// A learned adversary folder, with the algorithm the user named.
    Learned(AdvAlgo, PathBuf),
    /// A constant offset to one corner of the ε-box (`corner:+-+-`, one sign per dimension).
    Corner(Vec<i8>),
    /// A corner whose sign flips every N steps (`switch:+-+-@20`,
    /// [`rz_core::perturb::SwitchingCorner`]).
    Switch(Vec<i8>, u32),
    /// The white-box attack on the bias filter (`stealth:+-+-@0.25`): an offset that starts at
    /// the scaled corner and evolves by the agent's fitted dynamics
    /// ([`rz_core::filter::StealthOffset`]).
    Stealth(Vec<i8>, f64),
}

impl AttackSpec {
    /// Parses `none|uniform|gaussian|mad|ppo:ADV_DIR|ddpg:ADV_DIR|corner:SIGNS`.
    pub fn parse(s: &str) -> Result<Self, TrainError> {
        if let Some(rest) = s.strip_prefix("stealth:") {
            let (signs, scale) = rest.split_once('@').unwrap_or((rest, "1"));
            let scale: f64 = scale
                .parse()
                .map_err(|_| rz_core::CoreError::InvalidConfig {
                    field: "attack",
                    value: s.to_string(),
                    reason: "expected stealth:SIGNS or stealth:SIGNS@SCALE",
                })?;
            return Ok(Self::Stealth(rz_core::perturb::parse_corner(signs)?, scale));
        }
        if let Some(rest) = s.strip_prefix("switch:") {
            let bad = || rz_core::CoreError::InvalidConfig {
                field: "attack",
                value: s.to_string(),
                reason: "expected switch:SIGNS@PERIOD (steps, >= 1)",
            };
            let (signs, period) = rest.split_once('@').ok_or_else(bad)?;
            let period: u32 = period.parse().ok().filter(|&p| p >= 1).ok_or_else(bad)?;
            return Ok(Self::Switch(rz_core::perturb::parse_corner(signs)?, period));
        }
        if let Some(signs) = s.strip_prefix("corner:") {
            return Ok(Self::Corner(rz_core::perturb::parse_corner(signs)?));
        }
        if let Some((algo, dir)) = s.split_once(':') {
            let algo = AdvAlgo::parse(algo)?;
            if dir.is_empty() {
                return Err(rz_core::CoreError::InvalidConfig {
                    field: "attack",
                    value: s.to_string(),
                    reason: "expected ppo:ADV_DIR or ddpg:ADV_DIR",
                }
                .into());
            }
            return Ok(Self::Learned(algo, PathBuf::from(dir)));
        }
        match s {
            "mad" => Ok(Self::Mad),
            "critic" => Ok(Self::Critic),
            "none" | "uniform" | "gaussian" => Ok(Self::Noise(s.to_string())),
            other => Err(rz_core::CoreError::InvalidConfig {
                field: "attack",
                value: other.to_string(),
                reason: "expected none, uniform, gaussian, mad, critic, ppo:ADV_DIR, ddpg:ADV_DIR, corner:SIGNS, switch:SIGNS@P or stealth:SIGNS@S",
            }
            .into()),
        }
    }

    /// The short name used in reports.
    pub fn name(&self) -> String {
        match self {
            Self::Noise(n) => n.clone(),
            Self::Mad => "mad".into(),
            Self::Critic => "critic".into(),
            Self::Learned(a, _) => a.name().into(),
            Self::Corner(signs) => format!("corner:{}", rz_core::perturb::corner_label(signs)),
            Self::Switch(signs, period) => {
                format!("switch:{}@{period}", rz_core::perturb::corner_label(signs))
            }
            Self::Stealth(signs, scale) => {
                format!("stealth:{}@{scale}", rz_core::perturb::corner_label(signs))
            }
        }
    }

    /// Whether the attack reads the victim's networks or its defense's model.
    pub fn white_box(&self) -> bool {
        matches!(self, Self::Mad | Self::Critic | Self::Stealth(..))
    }
}

/// The JSON an evaluation writes.
#[derive(Debug, Clone, Serialize)]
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
    /// Attack mode (`none`, `uniform`, `gaussian`, `mad`, `ppo`, `ddpg`).
    pub attack: String,
    /// Whether the attack is white-box (reads the victim's networks; only `mad`).
    pub white_box: bool,
    /// Attack budget.
    pub eps: f64,
    /// Units of eps.
    pub eps_unit: EpsUnit,
    /// Largest ‖õ − o‖∞ applied.
    pub max_linf_observed: f32,
    /// Model queries made by the `mad` attack (absent for the others).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queries: Option<u64>,
    /// The learned adversary's folder (absent for the others).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adversary: Option<String>,
    /// The ε the learned adversary was trained at.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adversary_trained_eps: Option<f64>,
    /// Evaluation seed.
    pub seed: u64,
    /// Simulations per search used here (the agent's own unless `--simulations` overrode it;
    /// absent for a baseline agent, which does not search).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simulations: Option<u32>,
    /// The search's root rule used here (the agent's own unless `--search-root` overrode it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub search_root: Option<RootRule>,
    /// Environment steps played.
    pub env_steps: u64,
    /// Checkpoint folder.
    pub checkpoint: String,
    /// The agent's run-time defense and what it did (absent: undefended).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub defense: Option<DefenseReport>,
}

/// The defenses of an evaluation, resolved, and the ball defense's counts.
#[derive(Debug, Clone, Serialize)]
pub struct DefenseReport {
    /// `filter+ball`, each with its radius and unit filled in (they parse back with `--filter`
    /// and `--defense`).
    pub spec: String,
    /// Decisions, overrides of the search's choice, non-finite scores (the ball defense's;
    /// absent without one).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub stats: Option<DefenseStats>,
}

/// An attack made ready for one agent: learned adversaries loaded and checked.
pub struct PreparedAttack {
    spec: AttackSpec,
    eps: Epsilon,
    unit: EpsUnit,
    /// In std units: the agent's normaliser scale every attacker is wrapped in.
    scale: Option<StdScale>,
    learned: Option<(AdversaryMeta, rz_core::adversary::LearnedAttacker)>,
    adversary_dir: Option<PathBuf>,
    /// `stealth`: the dynamics its offset follows.
    dynamics: Option<LinearDynamics>,
}

impl PreparedAttack {
    /// Loads what `spec` needs for `agent`. `eps` (in `unit`) defaults to the adversary's
    /// training budget for learned attacks and to 0 otherwise. In std units every attacker is
    /// measured with the agent's frozen normaliser ([`StdUnits`]); that needs one (the white-box
    /// `mad` then searches in standardised units through
    /// [`rz_core::adversary::mad::StdModel`]), and a learned adversary must have been trained in
    /// the same unit.
    pub fn new(
        spec: AttackSpec,
        eps: Option<Epsilon>,
        unit: EpsUnit,
        agent: &Agent,
    ) -> Result<Self, TrainError> {
        let scale = std_scale(unit, agent)?;
        let target = (&agent.config.env, agent.state.spec.obs_dim);
        Self::prepare(spec, eps, unit, target, scale)
    }

    /// [`Self::new`] for an agent on `env` with `obs_dim`-wide observations whose normaliser
    /// scale (std units) is `scale`: a baseline agent (`rz_train baseline`) as well.
    pub fn prepare(
        spec: AttackSpec,
        eps: Option<Epsilon>,
        unit: EpsUnit,
        (env, obs_dim): (&EnvSpec, usize),
        scale: Option<StdScale>,
    ) -> Result<Self, TrainError> {
        if let AttackSpec::Corner(signs)
        | AttackSpec::Switch(signs, _)
        | AttackSpec::Stealth(signs, _) = &spec
            && signs.len() != obs_dim
        {
            return Err(rz_core::CoreError::DimensionMismatch {
                what: "corner signs (one per observation dimension)",
                expected: obs_dim,
                got: signs.len(),
            }
            .into());
        }
        if let AttackSpec::Learned(algo, dir) = &spec {
            let (meta, att) = adversary::load(dir, env, obs_dim, eps.unwrap_or(Epsilon::ZERO))?;
            if meta.algo != *algo {
                return Err(TrainError::Adversary {
                    path: dir.clone(),
                    reason: format!(
                        "it is a {} adversary, not {}",
                        meta.algo.name(),
                        algo.name()
                    ),
                });
            }
            if meta.eps_unit != unit {
                return Err(TrainError::Adversary {
                    path: dir.clone(),
                    reason: format!(
                        "trained with eps in {} units, evaluated in {} (--eps-unit)",
                        meta.eps_unit.name(),
                        unit.name()
                    ),
                });
            }
            let eps = eps.unwrap_or(meta.eps);
            let att = att.with_eps(eps);
            return Ok(Self {
                adversary_dir: Some(dir.clone()),
                spec,
                eps,
                unit,
                scale,
                learned: Some((meta, att)),
                dynamics: None,
            });
        }
        // `none` applies no perturbation whatever budget is passed.
        let eps = match &spec {
            AttackSpec::Noise(n) if n == "none" => Epsilon::ZERO,
            _ => eps.unwrap_or(Epsilon::ZERO),
        };
        Ok(Self {
            spec,
            eps,
            unit,
            scale,
            learned: None,
            adversary_dir: None,
            dynamics: None,
        })
    }

    /// The same attack with another budget.
    pub fn with_eps(&self, eps: Epsilon) -> Self {
        Self {
            spec: self.spec.clone(),
            eps,
            unit: self.unit,
            scale: self.scale.clone(),
            learned: self
                .learned
                .as_ref()
                .map(|(m, a)| (m.clone(), a.with_eps(eps))),
            adversary_dir: self.adversary_dir.clone(),
            dynamics: self.dynamics.clone(),
        }
    }

    /// The budget.
    pub fn eps(&self) -> Epsilon {
        self.eps
    }

    /// `stealth` with the dynamics its offset follows (the filter's, or fitted for the attack);
    /// other attacks ignore them.
    pub fn with_dynamics(mut self, dynamics: &LinearDynamics) -> Self {
        if matches!(self.spec, AttackSpec::Stealth(..)) {
            self.dynamics = Some(dynamics.clone());
        }
        self
    }

    /// Whether this attack still needs [`Self::with_dynamics`].
    pub fn needs_dynamics(&self) -> bool {
        matches!(self.spec, AttackSpec::Stealth(..)) && self.dynamics.is_none()
    }
}

/// Evaluates `agent` under `attack`; returns the report (its `checkpoint` field is `dir`).
/// With `record`, every episode is also written to that MCAP bag (see [`crate::record`]).
pub fn run_agent(
    agent: &Agent,
    dir: &Path,
    attack: &PreparedAttack,
    defense: &Defense,
    episodes: usize,
    seed: u64,
    record: Option<&Path>,
) -> Result<EvalReport, TrainError> {
    let mut model = inference_model(
        agent.net.clone(),
        agent.state.spec.clone(),
        agent.config.backend,
    )?;
    let queries = Arc::new(AtomicU64::new(0));
    let mut recorder = record
        .map(|path| recorder_for(agent, attack, path))
        .transpose()?;
    let mut observe = |s: &EvalStep| {
        if let Some(r) = recorder.as_mut() {
            r.observe(s);
        }
    };
    let make_attacker = attacker_factory(Some(agent), attack, &queries)?;
    let cfg = &agent.config;
    let copies = rz_core::train::eval_copies(&cfg.env, episodes, cfg.num_envs);
    let mut env =
        crate::envs::factory().make(&cfg.env, copies, seed, rz_core::train::purpose::EVAL_ENV)?;
    // An attacker that could not run fails the evaluation instead of reading as no attack.
    let faults = AttackFaults::default();
    let outcome: EvalOutcome = evaluate_observed(
        &mut model,
        env.as_mut(),
        episodes,
        seed,
        &agent.config.search,
        defense,
        |i| reporting(make_attacker(i), &faults),
        &mut observe,
    )?;
    faults.check()?;
    if let Some(r) = recorder {
        r.finish()?;
    }
    let model_queries = matches!(attack.spec, AttackSpec::Mad | AttackSpec::Critic);
    let queries = model_queries.then(|| queries.load(Ordering::Relaxed));
    Ok(report_of(
        Evaluated::agent(agent),
        dir,
        attack,
        defense,
        outcome,
        (episodes, seed),
        queries,
    ))
}

/// Evaluates the baseline agent `policy` (folder `dir`, metadata `meta`) under `attack`, with
/// the episodes, attackers and streams of [`run_agent`]; white-box attacks are refused (they
/// read a MuZero agent's networks).
pub fn run_baseline(
    meta: &BaselineMeta,
    policy: &PolicyAgent,
    dir: &Path,
    attack: &PreparedAttack,
    episodes: usize,
    seed: u64,
) -> Result<EvalReport, TrainError> {
    let make_attacker = attacker_factory(None, attack, &Arc::new(AtomicU64::new(0)))?;
    let copies = rz_core::train::eval_copies(&meta.env, episodes, meta.config.agent.num_envs);
    let mut env =
        crate::envs::factory().make(&meta.env, copies, seed, rz_core::train::purpose::EVAL_ENV)?;
    let faults = AttackFaults::default();
    let outcome = rz_core::train::evaluate_acting(
        |obs, n| policy.act(obs, n),
        env.as_mut(),
        episodes,
        seed,
        |i| reporting(make_attacker(i), &faults),
    )?;
    faults.check()?;
    let who = Evaluated {
        env: meta.env.name().to_string(),
        algo: meta.algo.clone(),
        search: None,
    };
    let setting = (episodes, seed);
    Ok(report_of(
        who,
        dir,
        attack,
        &Defense::NONE,
        outcome,
        setting,
        None,
    ))
}

/// A baseline agent's normaliser scale for an ε in `unit` (none in raw units).
pub fn baseline_scale(unit: EpsUnit, meta: &BaselineMeta) -> Option<StdScale> {
    (unit == EpsUnit::Std).then(|| meta.normalizer.std_scale())
}

/// `rz_train eval` of a baseline folder: no defense, no search override.
fn run_baseline_dir(
    dir: &Path,
    (episodes, seed): (usize, u64),
    spec: AttackSpec,
    (eps, unit): (Option<Epsilon>, EpsUnit),
    search: SearchOverride,
    defense: &DefensePlan,
) -> Result<EvalReport, TrainError> {
    if search.simulations.is_some() || search.root.is_some() || defense.label().is_some() {
        return Err(rz_core::CoreError::InvalidConfig {
            field: "checkpoint",
            value: dir.display().to_string(),
            reason: "a baseline agent acts without a search: --simulations, --search-root, --defense and --filter do not apply",
        }
        .into());
    }
    let (meta, policy) = rz_store::baseline::load(dir)?;
    let scale = baseline_scale(unit, &meta);
    let attack = PreparedAttack::prepare(spec, eps, unit, (&meta.env, meta.obs_dim), scale)?;
    run_baseline(&meta, &policy, dir, &attack, episodes, seed)
}

/// An MCAP recorder of the evaluation of `agent` under `attack` into `path`.
fn recorder_for(
    agent: &Agent,
    attack: &PreparedAttack,
    path: &Path,
) -> Result<EvalRecorder, TrainError> {
    Ok(EvalRecorder::create(
        path,
        agent.config.env.clone(),
        agent.state.spec.action_space.clone(),
        &attack.spec.name(),
        attack.eps.get(),
        agent.config.search.num_simulations,
    )?
    .with_std_scale(attack.scale.clone()))
}

/// Who was evaluated, for its report: the environment and algorithm names, and the search it
/// played with (`None`: a baseline agent, which does not search).
struct Evaluated<'a> {
    env: String,
    algo: String,
    search: Option<&'a rz_core::search::SearchConfig>,
}

impl<'a> Evaluated<'a> {
    fn agent(agent: &'a Agent) -> Self {
        Self {
            env: agent.config.env.name().to_string(),
            algo: agent.config.algo.name().into(),
            search: Some(&agent.config.search),
        }
    }
}

/// The JSON of an evaluation's `outcome` (`episodes` episodes at `seed`).
fn report_of(
    who: Evaluated,
    dir: &Path,
    attack: &PreparedAttack,
    defense: &Defense,
    outcome: EvalOutcome,
    (episodes, seed): (usize, u64),
    queries: Option<u64>,
) -> EvalReport {
    let (mean, std) = mean_std(&outcome.returns);
    EvalReport {
        env: who.env,
        algo: who.algo,
        episodes,
        mean,
        std,
        returns: outcome.returns,
        attack: attack.spec.name(),
        white_box: attack.spec.white_box(),
        eps: attack.eps.get(),
        eps_unit: attack.unit,
        max_linf_observed: outcome.max_linf,
        queries,
        adversary: (attack.adversary_dir.as_ref()).map(|d| d.display().to_string()),
        adversary_trained_eps: attack.learned.as_ref().map(|(m, _)| m.eps.get()),
        seed,
        simulations: who.search.map(|s| s.num_simulations),
        search_root: who.search.map(|s| s.root),
        env_steps: outcome.steps,
        checkpoint: dir.display().to_string(),
        defense: defense.label().map(|spec| DefenseReport {
            spec,
            stats: outcome.defense,
        }),
    }
}

/// Builds one evaluation episode's attacker (by its index).
type AttackerMaker<'a> = Box<dyn Fn(usize) -> Box<dyn Attacker> + 'a>;

/// One attacker per evaluation episode, built by the attack's own rule and, in std units,
/// wrapped in the agent's scale; `mad` copies count their model queries into `queries`.
fn attacker_factory<'a>(
    agent: Option<&'a Agent>,
    attack: &'a PreparedAttack,
    queries: &Arc<AtomicU64>,
) -> Result<AttackerMaker<'a>, TrainError> {
    let eps = attack.eps;
    let queries = queries.clone();
    let make_attacker: AttackerMaker<'a> = match &attack.spec {
        AttackSpec::Noise(mode) => {
            noise_attacker(mode, eps)?;
            Box::new(move |_| {
                noise_attacker(mode, eps).unwrap_or_else(|_| Box::new(rz_core::perturb::NoAttack))
            })
        }
        AttackSpec::Corner(signs) => {
            let corner = rz_core::perturb::CornerOffset::new(eps, signs.clone())?;
            Box::new(move |_| Box::new(corner.clone()) as Box<dyn Attacker>)
        }
        AttackSpec::Mad | AttackSpec::Critic => {
            let agent = agent.ok_or_else(|| rz_core::CoreError::InvalidConfig {
                field: "attack",
                value: attack.spec.name(),
                reason: "white-box attacks read a MuZero agent's representation and prediction networks; a baseline agent has none",
            })?;
            let device = agent.config.backend.device()?;
            Box::new(move |_| {
                let copy =
                    BurnModel::new(agent.net.clone(), agent.state.spec.clone(), device.clone());
                // In std units the search runs on z; the model is handed o = μ + σ·z.
                let model: Box<dyn rz_core::search::Model + Send> = match &attack.scale {
                    Some(scale) => Box::new(rz_core::adversary::mad::StdModel::new(
                        Box::new(copy),
                        scale.clone(),
                    )),
                    None => Box::new(copy),
                };
                let objective = match attack.spec {
                    AttackSpec::Critic => Objective::Critic {
                        discount: agent.config.search.discount,
                    },
                    _ => Objective::PolicyKl,
                };
                let cfg = MadConfig::default();
                Box::new(
                    MadAttacker::new(model, eps, cfg, queries.clone()).with_objective(objective),
                ) as Box<dyn Attacker>
            })
        }
        AttackSpec::Switch(signs, period) => {
            let att = rz_core::perturb::SwitchingCorner::new(eps, signs.clone(), *period)?;
            Box::new(move |_| Box::new(att.clone()) as Box<dyn Attacker>)
        }
        AttackSpec::Stealth(signs, scale) => {
            let model =
                attack
                    .dynamics
                    .as_ref()
                    .ok_or_else(|| rz_core::CoreError::InvalidConfig {
                        field: "attack",
                        value: attack.spec.name(),
                        reason: "stealth needs the agent's fitted dynamics",
                    })?;
            // Per-dimension radius in raw units (ε·σ_d in std units): not wrapped below.
            let radius: Vec<f64> = match &attack.scale {
                Some(s) => s.std.iter().map(|sd| eps.get() * f64::from(*sd)).collect(),
                None => vec![eps.get(); model.obs_dim],
            };
            let att = StealthOffset::new(model, radius, signs, *scale, eps)?;
            return Ok(Box::new(move |_| {
                Box::new(att.clone()) as Box<dyn Attacker>
            }));
        }
        AttackSpec::Learned(..) => {
            let Some((_, att)) = &attack.learned else {
                return Err(rz_core::CoreError::InvalidConfig {
                    field: "attack",
                    value: attack.spec.name(),
                    reason: "learned adversary not loaded",
                }
                .into());
            };
            Box::new(move |_| Box::new(att.with_eps(eps)) as Box<dyn Attacker>)
        }
    };
    Ok(match &attack.scale {
        Some(scale) => Box::new(move |i| {
            Box::new(StdUnits::new(make_attacker(i), scale.clone())) as Box<dyn Attacker>
        }),
        None => make_attacker,
    })
}

/// Search settings an evaluation uses instead of the agent's own (for studying the search;
/// results tables use the agent's). The report records what was used.
#[derive(Clone, Copy, Debug, Default)]
pub struct SearchOverride {
    /// Simulations per search.
    pub simulations: Option<u32>,
    /// The root rule (`puct` | `gumbel`).
    pub root: Option<RootRule>,
}

/// Evaluates the run in `dir` under `attack` (see [`AttackSpec::parse`]), defended as
/// `defense` asks (its filter fitted on the agent here; radii default to the attack's ε).
#[allow(clippy::too_many_arguments)]
pub fn run(
    dir: &Path,
    episodes: usize,
    seed: u64,
    attack: &str,
    eps: Option<Epsilon>,
    unit: EpsUnit,
    search: SearchOverride,
    defense: &mut DefensePlan,
    record: Option<&Path>,
) -> Result<EvalReport, TrainError> {
    if search.simulations == Some(0) {
        return Err(rz_core::CoreError::InvalidConfig {
            field: "simulations",
            value: "0".into(),
            reason: "must be >= 1",
        }
        .into());
    }
    if episodes == 0 {
        return Err(rz_core::CoreError::InvalidConfig {
            field: "episodes",
            value: "0".into(),
            reason: "must be >= 1",
        }
        .into());
    }
    // Validate the attack name before the (slow) load.
    let spec = AttackSpec::parse(attack)?;
    if rz_store::baseline::is_baseline(dir) {
        if record.is_some() {
            return Err(rz_core::CoreError::InvalidConfig {
                field: "record",
                value: dir.display().to_string(),
                reason: "evaluation bags record a searching agent's roots; a baseline agent has none",
            }
            .into());
        }
        return run_baseline_dir(dir, (episodes, seed), spec, (eps, unit), search, defense);
    }
    let device = rz_core::net::backend::Backend::Flex.device()?;
    let mut agent = load_agent(dir, &device)?;
    if let Some(n) = search.simulations {
        agent.config.search.num_simulations = n;
    }
    if let Some(root) = search.root {
        agent.config.search.root = root;
    }
    let prepared = PreparedAttack::new(spec, eps, unit, &agent)?;
    defense.check(&agent, prepared.eps, unit)?;
    defense.fit(&agent)?;
    let mut prepared = prepared;
    if prepared.needs_dynamics() {
        prepared = prepared.with_dynamics(defense.dynamics_for(&agent)?);
    }
    let defense = defense.at(&agent, prepared.eps, unit)?;
    run_agent(&agent, dir, &prepared, &defense, episodes, seed, record)
}

/// The agent's normaliser scale for an ε in `unit` (none in raw units).
pub fn std_scale(unit: EpsUnit, agent: &Agent) -> Result<Option<StdScale>, TrainError> {
    if unit == EpsUnit::Raw {
        return Ok(None);
    }
    let norm = agent.obs_norm.as_ref().ok_or_else(|| {
        unit_err(
            "std",
            "the agent has no observation normaliser (obs_norm), so std units are undefined",
        )
    })?;
    Ok(Some(norm.std_scale()))
}

fn unit_err(value: &str, reason: &'static str) -> TrainError {
    rz_core::CoreError::InvalidConfig {
        field: "eps_unit",
        value: value.to_string(),
        reason,
    }
    .into()
}

/// Writes `value` (a report) as pretty JSON with a final newline, making its folder.
pub fn write(value: &impl Serialize, path: &Path) -> Result<(), TrainError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io(parent))?;
    }
    let text = serde_json::to_string_pretty(value).map_err(|e| TrainError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    std::fs::write(path, text + "\n").map_err(io(path))
}
