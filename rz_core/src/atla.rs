//! ATLA-PPO (Zhang et al., ICLR 2021, "Robust Reinforcement Learning on State Observations
//! with Learned Optimal Adversary"): a PPO agent trained in alternation with a PPO adversary
//! that perturbs the agent's observations inside the ε-ball — the model-free baseline of
//! issue 29 — and plain PPO (the same agent with no adversary).
//!
//! - The **agent** is a policy network that acts directly: a = tanh(μ(ô)) (or the most
//!   probable choice on a discrete task), ô the running-normalised observation it is shown
//!   ([`PolicyAgent`]); it learns with the project's PPO
//!   ([`crate::adversary::ppo`]: clipped surrogate, GAE(λ), reward scaling by the running
//!   return std, truncations bootstrapped) in `num_envs` copies of the task ([`AgentEnv`]),
//!   every observation it sees perturbed by the adversary's current mean policy.
//! - The **adversary** is the project's PPO observation adversary ([`PpoTrainer`]) with the
//!   current agent frozen inside its environment, rewarded −r.
//! - A **round** is `agent_iterations` PPO iterations of the agent, then
//!   `adversary_iterations` of the adversary (each iteration one rollout and its update).
//!   With `adversary_iterations = 0` (or ε = 0) it is vanilla PPO. With `eps_ramp_steps`
//!   the budget grows linearly from 0 to ε over that many agent steps (SA-PPO's schedule): an
//!   adversary at full strength from the first step can keep the agent from learning the task
//!   at all (results/baselines/, Pendulum at ε 0.2).
//!
//! What is not the published method: the agent is an MLP (ATLA's best agents are LSTMs, with
//! the SA regulariser on top), and hybrid or MultiDiscrete action spaces are refused (a
//! continuous space gets a Gaussian policy, a single `Discrete(n)` a categorical one). No files
//! here: `rz_train baseline` saves the agent.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

pub use crate::adversary::ppo::Head;
use crate::adversary::ppo::{Init, PpoConfig, PpoEnv, PpoLearner, PpoTrainer};
use crate::adversary::{
    LearnedAttacker, Mlp, Victim, VictimSearch, VictimSpec, VictimStep, matrix, readback,
};
use crate::defense::Defense;
use crate::env::{BatchStep, EnvFactory, EnvSpec, VectorEnv};
use crate::error::CoreError;
use crate::norm::RunningNorm;
use crate::perturb::{Attacker, EpsUnit, Epsilon, StdScale, project_dim};
use crate::rng::{splitmix64, stream};
use crate::search::SearchConfig;
use crate::space::{Action, ActionSpace};
use burn::tensor::Device;

/// Purpose labels of the ATLA agent's random streams (disjoint from the adversary's and the
/// trainer's).
pub mod purpose {
    /// The agent's environment resets.
    pub const AGENT_ENV: u64 = 201;
    /// The agent's exploration.
    pub const AGENT_EXPLORE: u64 = 202;
    /// The agent's minibatch shuffling.
    pub const AGENT_SAMPLE: u64 = 203;
    /// The agent's network initialisation.
    pub const AGENT_INIT: u64 = 204;
    /// The adversary's streams (its learner derives its own from this seed).
    pub const ADVERSARY: u64 = 205;
}

fn d_agent_iterations() -> usize {
    1
}
fn d_adversary_iterations() -> usize {
    1
}

/// ATLA-PPO's settings, saved beside every baseline agent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AtlaConfig {
    /// The agent's PPO settings (its `num_envs` copies of the task).
    #[serde(default)]
    pub agent: PpoConfig,
    /// The adversary's PPO settings.
    #[serde(default)]
    pub adversary: PpoConfig,
    /// Agent iterations per round (default 1).
    #[serde(default = "d_agent_iterations")]
    pub agent_iterations: usize,
    /// Adversary iterations per round (default 1; 0: vanilla PPO).
    #[serde(default = "d_adversary_iterations")]
    pub adversary_iterations: usize,
    /// Agent env steps over which the budget grows linearly from 0 to ε (SA-PPO's schedule),
    /// for the agent's and the adversary's rollouts alike; 0 (the default): ε from the start.
    #[serde(default)]
    pub eps_ramp_steps: u64,
}

impl Default for AtlaConfig {
    fn default() -> Self {
        Self {
            agent: PpoConfig::default(),
            adversary: PpoConfig::default(),
            agent_iterations: d_agent_iterations(),
            adversary_iterations: d_adversary_iterations(),
            eps_ramp_steps: 0,
        }
    }
}

impl AtlaConfig {
    /// Rejects settings no run can use.
    pub fn validate(&self) -> Result<(), CoreError> {
        self.agent.validate()?;
        self.adversary.validate()?;
        if self.agent_iterations == 0 {
            return Err(CoreError::InvalidConfig {
                field: "agent_iterations",
                value: "0".into(),
                reason: "must be >= 1",
            });
        }
        Ok(())
    }
}

/// The width of the agent's actor on `space` and what it parametrises: one Gaussian mean per
/// continuous dimension (a continuous space), or one logit per choice (a single `Discrete(n)`
/// dimension); anything else (hybrid, MultiDiscrete) is refused with the reason.
pub fn action_head(space: &ActionSpace) -> Result<(usize, Head), CoreError> {
    match (space.continuous_dim(), space.discrete.as_slice()) {
        (c, []) if c > 0 => Ok((c, Head::Gaussian)),
        (0, &[n]) if n > 1 => Ok((n, Head::Categorical)),
        (c, d) => Err(CoreError::InvalidConfig {
            field: "env",
            value: format!("{c} continuous action dimensions and discrete ones {d:?}"),
            reason: "the PPO baseline agent acts in a continuous space (Gaussian) or a single Discrete(n) one (categorical); hybrid and MultiDiscrete spaces are not built",
        }),
    }
}

/// The actor's width on `space` ([`action_head`]).
pub fn action_dim(space: &ActionSpace) -> Result<usize, CoreError> {
    action_head(space).map(|(w, _)| w)
}

/// The action an agent's stored value (a Gaussian's squashed sample row, or a categorical
/// index as a float) stands for.
fn to_action(head: Head, row: &[f32]) -> Action {
    match head {
        Head::Gaussian => Action {
            continuous: row.to_vec(),
            discrete: Vec::new(),
        },
        Head::Categorical => Action {
            continuous: Vec::new(),
            discrete: vec![row[0].max(0.0) as u32],
        },
    }
}

/// A policy network that acts directly, as deployed: a = tanh(μ(ô)) (continuous) or the
/// most probable choice (discrete), ô = clip((o − m)/s) with the normaliser frozen at the last
/// rollout.
#[derive(Clone, Debug)]
pub struct PolicyAgent {
    actor: Mlp,
    norm: RunningNorm,
    space: ActionSpace,
    device: Device,
}

impl PolicyAgent {
    /// An agent acting in `space` (continuous, or one `Discrete(n)`: [`action_head`]) with
    /// `actor` (`obs_dim →` its width) and its observation normaliser.
    pub fn new(
        actor: Mlp,
        norm: RunningNorm,
        space: ActionSpace,
        device: Device,
    ) -> Result<Self, CoreError> {
        action_dim(&space)?;
        Ok(Self {
            actor,
            norm,
            space,
            device,
        })
    }

    /// The mean policy's network.
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }

    /// The observation normaliser.
    pub fn normalizer(&self) -> &RunningNorm {
        &self.norm
    }

    /// The action space.
    pub fn space(&self) -> &ActionSpace {
        &self.space
    }

    /// The greedy (mean) actions on `obs` (`n × obs_dim`).
    pub fn act(&self, obs: &[f32], n: usize) -> Result<Vec<Action>, CoreError> {
        let d = self.norm.dim();
        if obs.len() != n * d {
            return Err(CoreError::DimensionMismatch {
                what: "observations given to the PPO agent (rows × its normaliser's width)",
                expected: n * d,
                got: obs.len(),
            });
        }
        let x = matrix(self.norm.normalize(obs), n, d, &self.device);
        let out = readback(self.actor.forward(x))?;
        let (w, head) = action_head(&self.space)?;
        if out.len() != n * w {
            return Err(CoreError::DimensionMismatch {
                what: "PPO agent's actor outputs",
                expected: n * w,
                got: out.len(),
            });
        }
        Ok(out
            .chunks_exact(w)
            .map(|row| match head {
                Head::Gaussian => {
                    to_action(head, &row.iter().map(|m| m.tanh()).collect::<Vec<_>>())
                }
                Head::Categorical => to_action(head, &[argmax(row) as f32]),
            })
            .collect())
    }
}

/// The first index of the largest value.
fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = i;
        }
    }
    best
}

impl Victim for PolicyAgent {
    fn act(
        &mut self,
        seen: &[f32],
        n: usize,
        search: &mut VictimSearch,
    ) -> Result<Vec<Action>, CoreError> {
        if search.is_defended() {
            return Err(CoreError::InvalidConfig {
                field: "defense",
                value: "on".into(),
                reason: "the run-time defenses act on a searching agent's root; the PPO agent has none",
            });
        }
        PolicyAgent::act(self, seen, n)
    }
}

/// The agent's environment: `num_envs` copies of the task, every observation the agent is
/// shown perturbed by the adversary's mean policy (when there is one), the agent's reward r.
pub struct AgentEnv {
    env: Box<dyn VectorEnv>,
    act_dim: usize,
    head: Head,
    clean: Vec<f32>,
    seen: Vec<f32>,
    returns: Vec<f64>,
    finished: Vec<f64>,
    steps: u64,
    /// The adversary's current mean policy and its budget; `None`: clean observations.
    attacker: Option<LearnedAttacker>,
    /// In std units: the agent's normaliser scale the round's ε is measured with.
    scale: Option<StdScale>,
}

impl AgentEnv {
    fn new(env: Box<dyn VectorEnv>) -> Result<Self, CoreError> {
        let (act_dim, head) = action_head(env.action_space())?;
        let clean = env.observations().to_vec();
        Ok(Self {
            returns: vec![0.0; env.num_envs()],
            act_dim,
            head,
            seen: clean.clone(),
            clean,
            env,
            finished: Vec::new(),
            steps: 0,
            attacker: None,
            scale: None,
        })
    }

    /// Perturbs every observation from now on with `attacker` (`None`: none), its ε measured
    /// with `scale` (std units) or raw.
    fn set_attacker(
        &mut self,
        attacker: Option<LearnedAttacker>,
        scale: Option<StdScale>,
    ) -> Result<(), CoreError> {
        self.attacker = attacker;
        self.scale = scale;
        self.refresh_seen()
    }

    /// `seen` = `clean` perturbed by the attacker (see [`perturb_rows`]).
    fn refresh_seen(&mut self) -> Result<(), CoreError> {
        match &mut self.attacker {
            Some(att) => perturb_rows(att, self.scale.as_ref(), &self.clean, &mut self.seen),
            None => {
                self.seen.copy_from_slice(&self.clean);
                Ok(())
            }
        }
    }

    /// Agent steps taken (all copies together).
    pub fn steps(&self) -> u64 {
        self.steps
    }
}

impl PpoEnv for AgentEnv {
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }
    fn obs_dim(&self) -> usize {
        self.env.observation_dim()
    }
    fn action_dim(&self) -> usize {
        self.act_dim
    }
    fn obs(&self) -> &[f32] {
        &self.seen
    }
    fn step(&mut self, actions: &[f32]) -> Result<VictimStep, CoreError> {
        let (n, d) = (self.num_envs(), self.obs_dim());
        let acts: Vec<Action> = actions
            .chunks_exact(self.head.stored(self.act_dim))
            .map(|row| to_action(self.head, row))
            .collect();
        let step: &BatchStep = self.env.step(&acts)?;
        let mut out = VictimStep::default();
        for i in 0..n {
            self.steps += 1;
            self.returns[i] += step.reward[i];
            out.reward.push(step.reward[i] as f32);
            out.terminated.push(step.terminated[i]);
            out.truncated.push(step.truncated[i]);
            let done = step.done(i);
            out.final_obs
                .push(done.then(|| BatchStep::row(&step.final_obs, i, d).to_vec()));
            if done {
                self.finished.push(std::mem::take(&mut self.returns[i]));
            }
        }
        self.clean.copy_from_slice(&step.obs);
        self.refresh_seen()?;
        Ok(out)
    }
    fn take_returns(&mut self) -> Vec<f64> {
        std::mem::take(&mut self.finished)
    }
}

/// What one round did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AtlaRound {
    /// Agent steps so far.
    pub agent_steps: u64,
    /// The budget the round was played with (below ε while it ramps up).
    pub eps: f64,
    /// Adversary steps so far.
    pub adversary_steps: u64,
    /// The agent's returns (under the adversary of the round) of the episodes it finished.
    pub agent_returns: Vec<f64>,
    /// The agent's returns in the adversary's rollouts (the adversary's view of its success).
    pub attacked_returns: Vec<f64>,
    /// The agent's mean clipped-surrogate loss in the round's last iteration.
    pub policy_loss: f32,
    /// The agent's mean approximate KL in that iteration.
    pub approx_kl: f32,
}

/// ATLA-PPO's alternation of an agent and its adversary (see the module docs).
pub struct AtlaTrainer {
    cfg: AtlaConfig,
    agent: PpoLearner,
    env: AgentEnv,
    adversary: Option<PpoTrainer>,
    eps: Epsilon,
    unit: EpsUnit,
    space: ActionSpace,
}

impl AtlaTrainer {
    /// A fresh agent on `spec` (copies made by `envs`) and, when `eps > 0` and
    /// `adversary_iterations > 0`, its adversary with budget `eps` in `unit`. In std units the
    /// budget is measured with the agent's observation normaliser as it stands at the start of
    /// each round (it moves as the agent learns): the adversary sees standardised observations
    /// and moves dimension d by up to ε·σ_d, as in SA-PPO/ATLA.
    pub fn new(
        cfg: AtlaConfig,
        spec: &EnvSpec,
        envs: Arc<dyn EnvFactory>,
        (eps, unit): (Epsilon, EpsUnit),
        seed: u64,
    ) -> Result<Self, CoreError> {
        cfg.validate()?;
        let vec_env = envs.make(spec, cfg.agent.num_envs, seed, purpose::AGENT_ENV)?;
        let space = vec_env.action_space().clone();
        let env = AgentEnv::new(vec_env)?;
        let dims = (env.obs_dim(), env.action_dim(), env.num_envs());
        let agent = PpoLearner::new(
            cfg.agent.clone(),
            dims,
            env.head,
            (splitmix64(seed ^ purpose::AGENT_INIT), Init::Eager),
            stream(seed, purpose::AGENT_EXPLORE, 0),
            stream(seed, purpose::AGENT_SAMPLE, 0),
        )?;
        let adversary = (eps.get() > 0.0 && cfg.adversary_iterations > 0)
            .then(|| {
                let victim = VictimSpec {
                    env: spec.clone(),
                    envs,
                    search: SearchConfig::default(),
                    std_units: (unit == EpsUnit::Std).then(|| agent.normalizer().std_scale()),
                    defense: Defense::NONE,
                };
                let adv_seed = splitmix64(seed ^ purpose::ADVERSARY);
                PpoTrainer::with_init(cfg.adversary.clone(), victim, eps, adv_seed, Init::Eager)
            })
            .transpose()?;
        Ok(Self {
            cfg,
            agent,
            env,
            adversary,
            eps,
            unit,
            space,
        })
    }

    /// The settings.
    pub fn config(&self) -> &AtlaConfig {
        &self.cfg
    }

    /// The budget the adversary plays with.
    pub fn eps(&self) -> Epsilon {
        self.eps
    }

    /// Its unit.
    pub fn eps_unit(&self) -> EpsUnit {
        self.unit
    }

    /// In std units: the scale the budget is measured with now (the agent's normaliser).
    fn scale(&self) -> Option<StdScale> {
        (self.unit == EpsUnit::Std).then(|| self.agent.normalizer().std_scale())
    }

    /// Agent steps so far (the run's budget counts these).
    pub fn agent_steps(&self) -> u64 {
        self.env.steps()
    }

    /// The agent as it would be deployed now.
    pub fn policy(&self) -> Result<PolicyAgent, CoreError> {
        PolicyAgent::new(
            self.agent.actor(),
            self.agent.normalizer().clone(),
            self.space.clone(),
            self.agent.device().clone(),
        )
    }

    /// The adversary's current mean policy at the full budget, when the run has one.
    pub fn attacker(&self) -> Option<LearnedAttacker> {
        self.adversary.as_ref().map(|a| a.attacker(self.eps))
    }

    /// The budget of the round starting now: ε, or its share of the ramp so far.
    pub fn round_eps(&self) -> Epsilon {
        let ramp = self.cfg.eps_ramp_steps;
        if ramp == 0 || self.agent_steps() >= ramp {
            return self.eps;
        }
        let share = self.agent_steps() as f64 / ramp as f64;
        Epsilon::new(self.eps.get() * share).unwrap_or(Epsilon::ZERO)
    }

    /// One round: the agent's iterations under the adversary's current mean policy, then the
    /// adversary's iterations against the agent as it now is.
    pub fn round(&mut self) -> Result<AtlaRound, CoreError> {
        let mut out = AtlaRound::default();
        let scale = self.scale();
        let eps = self.round_eps();
        let attacker = self.adversary.as_ref().map(|a| a.attacker(eps));
        self.env.set_attacker(attacker, scale.clone())?;
        out.eps = eps.get();
        for _ in 0..self.cfg.agent_iterations {
            let it = self.agent.iterate(&mut self.env)?;
            out.agent_returns.extend(it.returns);
            out.policy_loss = it.policy_loss;
            out.approx_kl = it.approx_kl;
        }
        let scale = self.scale();
        if let Some(adv) = &mut self.adversary {
            if let Some(sc) = scale {
                adv.env_mut().set_std_scale(sc)?;
            }
            adv.env_mut().set_eps(eps);
            let mut victim = PolicyAgent::new(
                self.agent.actor(),
                self.agent.normalizer().clone(),
                self.space.clone(),
                self.agent.device().clone(),
            )?;
            for _ in 0..self.cfg.adversary_iterations {
                let it = adv.iterate(&mut victim)?;
                out.attacked_returns.extend(it.victim_returns);
            }
            out.adversary_steps = adv.env_steps();
        }
        out.agent_steps = self.env.steps();
        Ok(out)
    }
}

/// `seen` = `clean` + ε·s·tanh(μ(x)) for every row, projected per dimension onto the ball of
/// radius ε·s: in raw units s = 1 and x the clean row; in std units (`scale` given) s = σ_d and
/// x the standardised row (o − m)/σ, the view the adversary was trained on. `seen` = `clean`
/// at ε = 0. A failing attacker is an error, never a clean observation.
pub fn perturb_rows(
    att: &mut LearnedAttacker,
    scale: Option<&StdScale>,
    clean: &[f32],
    seen: &mut [f32],
) -> Result<(), CoreError> {
    if seen.len() != clean.len() {
        return Err(CoreError::DimensionMismatch {
            what: "perturbed observations buffer",
            expected: clean.len(),
            got: seen.len(),
        });
    }
    seen.copy_from_slice(clean);
    let e = att.eps().get() as f32;
    if e == 0.0 {
        return Ok(());
    }
    let a = match scale {
        Some(sc) => {
            let mut z = vec![0.0; clean.len()];
            sc.standardise(clean, &mut z);
            att.mean_actions(&z)?
        }
        None => att.mean_actions(clean)?,
    };
    if a.len() != clean.len() {
        return Err(CoreError::DimensionMismatch {
            what: "learned attacker's offsets (one per observation dimension)",
            expected: clean.len(),
            got: a.len(),
        });
    }
    let d = att.normalizer().dim();
    for (j, ((s, &c), &a)) in seen.iter_mut().zip(clean).zip(&a).enumerate() {
        let r = e * scale.map_or(1.0, |sc| sc.std[j % d]);
        *s = c + r * a;
        project_dim(c, s, r);
    }
    Ok(())
}

/// The greedy return of `policy` in the first episode of every copy of `env` (one episode
/// per copy, so short episodes are not favoured), one entry per copy: the natural return with
/// no attacker, else the return under `attacker` (applied as in training, [`perturb_rows`],
/// its ε measured with the scale given, or raw).
pub fn evaluate(
    policy: &PolicyAgent,
    mut env: Box<dyn VectorEnv>,
    mut attacker: Option<(&mut LearnedAttacker, Option<&StdScale>)>,
) -> Result<Vec<f64>, CoreError> {
    let n = env.num_envs();
    let mut seen = Vec::new();
    let mut running = vec![0.0f64; n];
    let mut first: Vec<Option<f64>> = vec![None; n];
    while first.iter().any(Option::is_none) {
        let obs = env.observations();
        seen.resize(obs.len(), 0.0);
        match &mut attacker {
            Some((att, scale)) => perturb_rows(att, *scale, obs, &mut seen)?,
            None => seen.copy_from_slice(obs),
        }
        let actions = policy.act(&seen, n)?;
        let step = env.step(&actions)?;
        for (i, (r, f)) in running.iter_mut().zip(&mut first).enumerate() {
            *r += step.reward[i];
            if step.done(i) && f.is_none() {
                *f = Some(*r);
            }
        }
    }
    Ok(first.into_iter().flatten().collect())
}
