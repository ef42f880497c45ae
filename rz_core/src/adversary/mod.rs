//! Learned and white-box observation adversaries against a frozen victim.
//!
//! - The **learned** adversaries (black-box, ATLA-PPO and BA-DDPG style) see only the clean
//!   observation and the victim's reward: an actor network outputs δ = ε·tanh(μ(ô)) on
//!   running-normalised observations ô, and the victim — a [`Model`] planning with its own
//!   search configuration — is frozen inside the environment ([`VictimEnv`]); the adversary's
//!   reward is −r. [`ppo`] trains it with the clipped PPO objective and GAE, [`ddpg`] with
//!   DDPG (replay, Polyak-averaged target networks, Gaussian or OU exploration). The victim's
//!   search is batched across the N parallel environments, which is where the time goes.
//! - [`LearnedAttacker`] plays a trained actor as an [`Attacker`]: the deterministic mean
//!   action, always projected onto the ball.
//! - [`mad::MadAttacker`] is **white-box**: it reads the victim's own representation and
//!   prediction networks and searches the ball (random restarts + coordinate steps, a fixed
//!   query budget) for the õ maximising KL(π(h(o)) ‖ π(h(õ))) of the root policy.
//!
//! ε is in raw observation units throughout ([`EpsUnit::Raw`]): the adversary normalises its
//! own input, but δ is added to the raw observation the victim sees. No files here: the CLI
//! saves the actor weights and the normaliser state.

pub mod ddpg;
pub mod mad;
pub mod ppo;

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::defense::{Defender, Defense};
use crate::env::{BatchStep, EnvFactory, EnvSpec, EnvState, NativeEnvs, SavedEnv, VectorEnv};
use crate::error::CoreError;
use crate::perturb::{AttackFaults, Attacker, EpsUnit, Epsilon, StdScale, project, project_dim};
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state, stream};
use crate::search::{
    Model, RootResult, SearchArena, SearchConfig, SearchOptions, child_action, search,
};
use crate::space::{Action, ActionSpace};

/// Purpose labels of the adversaries' random streams (disjoint from [`crate::train::purpose`]).
pub mod purpose {
    /// Victim environment resets during adversary training.
    pub const ADV_ENV: u64 = 101;
    /// The victim's search during adversary training.
    pub const ADV_SEARCH: u64 = 102;
    /// The adversary's exploration (PPO sampling, DDPG noise).
    pub const ADV_EXPLORE: u64 = 103;
    /// Minibatch shuffling and replay sampling.
    pub const ADV_SAMPLE: u64 = 104;
    /// Network initialisation.
    pub const ADV_INIT: u64 = 105;
    /// The victim's defense (its random ball points) during adversary training.
    pub const ADV_DEFENSE: u64 = 106;
}

/// The two learning algorithms.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AdvAlgo {
    /// PPO (ATLA-PPO style).
    Ppo,
    /// DDPG (BA-DDPG style).
    Ddpg,
}

impl AdvAlgo {
    /// Parses `ppo` or `ddpg`.
    pub fn parse(name: &str) -> Result<Self, CoreError> {
        match name {
            "ppo" => Ok(Self::Ppo),
            "ddpg" => Ok(Self::Ddpg),
            other => Err(CoreError::InvalidConfig {
                field: "adversary algo",
                value: other.to_string(),
                reason: "expected ppo or ddpg",
            }),
        }
    }

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ppo => "ppo",
            Self::Ddpg => "ddpg",
        }
    }
}

pub use crate::norm::{NORM_CLIP, RunningNorm};

/// Scales rewards by the running standard deviation of the discounted return (per environment),
/// as PPO implementations (and SB3's VecNormalize) do.
#[derive(Clone, Debug)]
pub struct ReturnScaler {
    gamma: f64,
    returns: Vec<f64>,
    stats: RunningNorm,
}

impl ReturnScaler {
    /// One running return per environment.
    pub fn new(num_envs: usize, gamma: f32) -> Self {
        Self {
            gamma: f64::from(gamma),
            returns: vec![0.0; num_envs],
            stats: RunningNorm::new(1),
        }
    }

    /// Folds one batched step's rewards in (resetting the running return where `done`).
    pub fn observe(&mut self, rewards: &[f32], done: &[bool]) {
        let mut batch = Vec::with_capacity(rewards.len());
        for (i, (&r, &d)) in rewards.iter().zip(done).enumerate() {
            self.returns[i] = self.returns[i] * self.gamma + f64::from(r);
            batch.push(self.returns[i] as f32);
            if d {
                self.returns[i] = 0.0;
            }
        }
        self.stats.update(&batch);
    }

    /// The factor rewards are multiplied by.
    pub fn scale(&self) -> f32 {
        (1.0 / (self.stats.var[0] + 1e-8).sqrt()).min(1e4) as f32
    }

    /// The running returns and their statistics (checkpoints).
    pub fn export_state(&self) -> ReturnScalerSnapshot {
        ReturnScalerSnapshot {
            returns: self.returns.clone(),
            stats: self.stats.clone(),
        }
    }

    /// Continues from saved running returns (one per environment) and statistics.
    pub fn import_state(&mut self, s: ReturnScalerSnapshot) -> Result<(), CoreError> {
        if s.returns.len() != self.returns.len() {
            return Err(CoreError::DimensionMismatch {
                what: "saved running returns",
                expected: self.returns.len(),
                got: s.returns.len(),
            });
        }
        s.stats.validate(1)?;
        self.returns = s.returns;
        self.stats = s.stats;
        Ok(())
    }
}

/// A [`ReturnScaler`]'s state.
#[derive(Clone, Debug, PartialEq)]
pub struct ReturnScalerSnapshot {
    /// The running discounted return of each environment.
    pub returns: Vec<f64>,
    /// Their running statistics (width 1).
    pub stats: RunningNorm,
}

/// A [`VictimEnv`]'s state between two steps (checkpoints of a run whose adversary keeps
/// training).
#[derive(Clone, Debug, PartialEq)]
pub struct VictimEnvSnapshot {
    /// Each environment's dynamic state.
    pub envs: Vec<EnvState>,
    /// Each environment's reset stream.
    pub env_rngs: Vec<RngState>,
    /// The current clean observations, `num_envs × obs_dim`.
    pub clean: Vec<f32>,
    /// The last perturbed observations, `num_envs × obs_dim`.
    pub seen: Vec<f32>,
    /// The victim's search stream.
    pub search_rng: RngState,
    /// The victim's return so far in each environment's episode.
    pub victim_returns: Vec<f64>,
    /// Returns of finished episodes not yet taken.
    pub finished: Vec<f64>,
    /// Environment steps taken.
    pub steps: u64,
    /// Largest ‖õ − o‖∞ applied so far.
    pub max_linf: f32,
}

/// A two-hidden-layer tanh MLP, the adversaries' actor and critics.
#[derive(Module, Debug)]
pub struct Mlp {
    l1: Linear,
    l2: Linear,
    out: Linear,
}

impl Mlp {
    /// `d_in → hidden → hidden → d_out` on `device`.
    pub fn new(d_in: usize, hidden: usize, d_out: usize, device: &Device) -> Self {
        Self {
            l1: LinearConfig::new(d_in, hidden).init(device),
            l2: LinearConfig::new(hidden, hidden).init(device),
            out: LinearConfig::new(hidden, d_out).init(device),
        }
    }

    /// # Shapes
    /// `[B, d_in] -> [B, d_out]`
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.out
            .forward(self.l2.forward(self.l1.forward(x).tanh()).tanh())
    }
}

/// A `[rows, cols]` tensor from a row-major vector.
pub(crate) fn matrix(data: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

/// Reads a tensor back into a vector.
pub(crate) fn readback<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, CoreError> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| CoreError::Backend(format!("{e:?}")))
}

/// The frozen victim and N parallel environments: the adversary's environment.
///
/// Each step takes one action per environment in [-1, 1]^obs_dim, adds δ = ε·a to the clean
/// observation (projected onto the ball), runs the victim's batched greedy search (no
/// exploration noise, most visited action: the victim as evaluated) on the perturbed
/// observations, steps every environment and returns the adversary's reward −r. Finished
/// environments restart at once.
pub struct VictimEnv {
    env: Box<dyn VectorEnv>,
    clean: Vec<f32>,
    seen: Vec<f32>,
    eps: Epsilon,
    obs_dim: usize,
    search: VictimSearch,
    victim_returns: Vec<f64>,
    finished: Vec<f64>,
    steps: u64,
    max_linf: f32,
    /// With ε in std units: the scale, and the adversary's view of the observations, z.
    units: Option<(StdScale, Vec<f32>)>,
}

/// What a [`VictimEnv`] keeps for a victim that plans: its search settings, random stream and
/// arena, and its run-time defenses. A [`Victim`] that does not search leaves it untouched.
pub struct VictimSearch {
    space: ActionSpace,
    cfg: SearchConfig,
    rng: CoreRng,
    arena: SearchArena,
    results: Vec<RootResult>,
    /// The victim's defenses at work (`None`: undefended), and each environment's episode
    /// count (a filter restarts with every episode).
    defender: Option<(Defender, Vec<u64>)>,
    /// What the victim searched from (the filtered observations; `seen` without a filter).
    acted_on: Vec<f32>,
}

/// Who an adversary attacks: one action per environment from the observations the victim is
/// shown. Every [`Model`] is one, planning with the environment's [`VictimSearch`] (greedy,
/// no root noise, its defenses in the loop); a policy network that acts directly (the
/// ATLA-PPO agent) is another.
pub trait Victim {
    /// The actions on `seen` (`n × obs_dim`, the perturbed observations).
    fn act(
        &mut self,
        seen: &[f32],
        n: usize,
        search: &mut VictimSearch,
    ) -> Result<Vec<Action>, CoreError>;
}

impl<M: Model + ?Sized> Victim for M {
    fn act(
        &mut self,
        seen: &[f32],
        n: usize,
        search: &mut VictimSearch,
    ) -> Result<Vec<Action>, CoreError> {
        search.searched(self, seen, n)
    }
}

/// What one batched step of a [`VictimEnv`] returns (one entry per environment).
#[derive(Clone, Debug, Default)]
pub struct VictimStep {
    /// The adversary's reward −r.
    pub reward: Vec<f32>,
    /// The victim's episode reached a terminal state.
    pub terminated: Vec<bool>,
    /// The victim's episode hit its time limit.
    pub truncated: Vec<bool>,
    /// For finished environments, the clean observation the episode ended on (the current
    /// observation has already been reset).
    pub final_obs: Vec<Option<Vec<f32>>>,
}

impl VictimEnv {
    /// `num_envs` copies of the victim's environment (made by its factory with purpose
    /// [`purpose::ADV_ENV`]) under budget `eps`, the victim searching with its search
    /// settings; every random stream derives from `seed`.
    pub fn new(
        victim: &VictimSpec,
        num_envs: usize,
        eps: Epsilon,
        seed: u64,
    ) -> Result<Self, CoreError> {
        victim.search.validate()?;
        if num_envs == 0 {
            return Err(CoreError::InvalidConfig {
                field: "num_envs",
                value: "0".into(),
                reason: "must be >= 1",
            });
        }
        let env = victim
            .envs
            .make(&victim.env, num_envs, seed, purpose::ADV_ENV)?;
        let clean = env.observations().to_vec();
        if let Some(u) = &victim.std_units {
            crate::error::check_vector("std-unit mean", &u.mean, env.observation_dim())?;
        }
        let units = victim.std_units.clone().map(|u| {
            let mut view = vec![0.0; clean.len()];
            u.standardise(&clean, &mut view);
            (u, view)
        });
        if let Some(d) = &victim.defense.ball {
            crate::error::check_vector("defense radius", d.radius(), env.observation_dim())?;
        }
        if let Some(f) = &victim.defense.filter
            && f.model().obs_dim != env.observation_dim()
        {
            return Err(CoreError::DimensionMismatch {
                what: "filter dynamics model",
                expected: env.observation_dim(),
                got: f.model().obs_dim,
            });
        }
        let search = VictimSearch {
            defender: victim.defense.is_on().then(|| {
                let rng = stream(seed, purpose::ADV_DEFENSE, 0);
                let enc = env.action_space().encoding_dim();
                (
                    Defender::new(&victim.defense, num_envs, enc, rng),
                    vec![0; num_envs],
                )
            }),
            acted_on: Vec::with_capacity(clean.len()),
            space: env.action_space().clone(),
            cfg: victim.search.clone(),
            rng: stream(seed, purpose::ADV_SEARCH, 0),
            arena: SearchArena::default(),
            results: Vec::new(),
        };
        Ok(Self {
            units,
            search,
            obs_dim: env.observation_dim(),
            env,
            seen: clean.clone(),
            clean,
            eps,
            victim_returns: vec![0.0; num_envs],
            finished: Vec::new(),
            steps: 0,
            max_linf: 0.0,
        })
    }

    /// Number of parallel environments.
    pub fn num_envs(&self) -> usize {
        self.env.num_envs()
    }

    /// Observation width (= the adversary's action width).
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The adversary's observations, `num_envs × obs_dim`: the clean ones, standardised when
    /// ε is in std units ([`VictimSpec::std_units`]).
    pub fn obs(&self) -> &[f32] {
        match &self.units {
            Some((_, view)) => view,
            None => &self.clean,
        }
    }

    /// Plays with budget `eps` from now on (the ATLA agent's ε ramp).
    pub fn set_eps(&mut self, eps: Epsilon) {
        self.eps = eps;
    }

    /// Measures ε with `scale` from now on (a victim whose normaliser moves: the ATLA agent
    /// between rounds). Only an environment built in std units has a scale to replace.
    pub fn set_std_scale(&mut self, scale: StdScale) -> Result<(), CoreError> {
        crate::error::check_vector("std-unit mean", &scale.mean, self.obs_dim)?;
        let Some((s, _)) = &mut self.units else {
            return Err(CoreError::InvalidConfig {
                field: "eps_unit",
                value: "raw".into(),
                reason: "this adversary environment measures eps in raw units; it has no scale to replace",
            });
        };
        *s = scale;
        self.refresh_view();
        Ok(())
    }

    /// Refreshes the standardised view after `clean` changed.
    fn refresh_view(&mut self) {
        if let Some((scale, view)) = &mut self.units {
            scale.standardise(&self.clean, view);
        }
    }

    /// Environment steps taken (all environments together).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Largest ‖õ − o‖∞ applied so far.
    pub fn max_linf(&self) -> f32 {
        self.max_linf
    }

    /// The victim's undiscounted returns of the episodes finished since the last call.
    pub fn take_returns(&mut self) -> Vec<f64> {
        std::mem::take(&mut self.finished)
    }

    /// The state a checkpoint needs to continue exactly (see [`VictimEnvSnapshot`]).
    /// A defended victim is not saved (its defense's stream is not part of the format): the
    /// adversaries trained against one (`rz_train adversary/robustness --defense`) run whole.
    pub fn export_state(&self) -> Result<VictimEnvSnapshot, CoreError> {
        if self.search.defender.is_some() {
            return Err(CoreError::Snapshot {
                what: "adversary environment",
                reason: "a defended victim's state is not saved; train its adversary in one go"
                    .into(),
            });
        }
        let saved = self.env.export_state().ok_or_else(|| CoreError::Snapshot {
            what: "adversary environment",
            reason: format!("{} cannot save its state", self.env.name()),
        })?;
        let (envs, env_rngs) = saved.into_iter().map(|s| (s.env, s.rng)).unzip();
        Ok(VictimEnvSnapshot {
            envs,
            env_rngs,
            clean: self.clean.clone(),
            seen: self.seen.clone(),
            search_rng: rng_state(&self.search.rng)?,
            victim_returns: self.victim_returns.clone(),
            finished: self.finished.clone(),
            steps: self.steps,
            max_linf: self.max_linf,
        })
    }

    /// Continues from `s`, taken from a [`VictimEnv`] of the same environment and size.
    pub fn import_state(&mut self, s: VictimEnvSnapshot) -> Result<(), CoreError> {
        let n = self.num_envs();
        let counts = [
            ("saved adversary environments", s.envs.len(), n),
            ("saved adversary reset streams", s.env_rngs.len(), n),
            ("saved victim returns", s.victim_returns.len(), n),
            (
                "saved adversary observations",
                s.clean.len(),
                n * self.obs_dim,
            ),
            (
                "saved perturbed observations",
                s.seen.len(),
                n * self.obs_dim,
            ),
        ];
        for (what, got, expected) in counts {
            if got != expected {
                return Err(CoreError::DimensionMismatch {
                    what,
                    expected,
                    got,
                });
            }
        }
        let saved: Vec<SavedEnv> = s
            .envs
            .into_iter()
            .zip(s.env_rngs)
            .map(|(env, rng)| SavedEnv { env, rng })
            .collect();
        self.env.import_state(&saved, &s.clean)?;
        self.clean = s.clean;
        self.seen = s.seen;
        self.search.rng = rng_from_state(s.search_rng)?;
        self.victim_returns = s.victim_returns;
        self.finished = s.finished;
        self.steps = s.steps;
        self.max_linf = s.max_linf;
        self.refresh_view();
        Ok(())
    }

    /// Puts õ = o + ε·s_d·a (a clamped to [-1, 1], non-finite components 0; s_d = σ_d in std
    /// units, else 1) into `seen`, projected per dimension onto the ball.
    fn apply(&mut self, actions: &[f32]) {
        let e = self.eps.get() as f32;
        let d = self.obs_dim;
        for (j, ((s, &c), &a)) in self
            .seen
            .iter_mut()
            .zip(&self.clean)
            .zip(actions)
            .enumerate()
        {
            let a = if a.is_finite() {
                a.clamp(-1.0, 1.0)
            } else {
                0.0
            };
            let unit = self.units.as_ref().map_or(1.0, |(u, _)| u.std[j % d]);
            *s = c + e * unit * a;
            project_dim(c, s, e * unit);
            self.max_linf = self.max_linf.max((*s - c).abs() / unit);
        }
    }

    /// One batched step. `actions` is `num_envs × obs_dim`, each component in [-1, 1]
    /// (clamped; non-finite components count as 0).
    pub fn step<V: Victim + ?Sized>(
        &mut self,
        victim: &mut V,
        actions: &[f32],
    ) -> Result<VictimStep, CoreError> {
        let (n, d) = (self.num_envs(), self.obs_dim);
        if actions.len() != n * d {
            return Err(CoreError::DimensionMismatch {
                what: "adversary actions",
                expected: n * d,
                got: actions.len(),
            });
        }
        self.apply(actions);
        let actions = victim.act(&self.seen, n, &mut self.search)?;
        let step = self.env.step(&actions)?;
        let mut out = VictimStep {
            reward: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            final_obs: Vec::with_capacity(n),
        };
        for i in 0..n {
            self.steps += 1;
            self.victim_returns[i] += step.reward[i];
            out.reward.push(-(step.reward[i] as f32));
            out.terminated.push(step.terminated[i]);
            out.truncated.push(step.truncated[i]);
            if step.done(i) {
                if let Some((_, episodes)) = &mut self.search.defender {
                    episodes[i] += 1;
                }
                self.finished.push(self.victim_returns[i]);
                self.victim_returns[i] = 0.0;
                let mut last = BatchStep::row(&step.final_obs, i, d).to_vec();
                if let Some((scale, _)) = &self.units {
                    let raw = last.clone();
                    scale.standardise(&raw, &mut last);
                }
                out.final_obs.push(Some(last));
            } else {
                out.final_obs.push(None);
            }
        }
        self.clean.copy_from_slice(&step.obs);
        self.refresh_view();
        Ok(out)
    }
}

impl VictimSearch {
    /// Whether the victim's run-time defenses are on.
    pub fn is_defended(&self) -> bool {
        self.defender.is_some()
    }

    /// The searching victim's greedy actions on `seen`: searched from the filter's estimates
    /// when it has one, the child its ball defense picks (else the most visited).
    fn searched<M: Model + ?Sized>(
        &mut self,
        victim: &mut M,
        seen: &[f32],
        n: usize,
    ) -> Result<Vec<Action>, CoreError> {
        let d = seen.len() / n.max(1);
        self.acted_on.clear();
        match &mut self.defender {
            Some((def, episodes)) => {
                for (i, row) in seen.chunks_exact(d).enumerate() {
                    def.observe(i, episodes[i], row, &mut self.acted_on);
                }
            }
            None => self.acted_on.extend_from_slice(seen),
        }
        let options = SearchOptions {
            add_exploration_noise: false,
        };
        let (rng, arena) = (&mut self.rng, &mut self.arena);
        let obs = &self.acted_on;
        search(
            victim,
            obs,
            n,
            &self.cfg,
            options,
            rng,
            arena,
            &mut self.results,
        )?;
        let Some((def, _)) = &mut self.defender else {
            return Ok((self.results.iter())
                .map(|res| child_action(res, res.recommended(), &self.space))
                .collect());
        };
        let discount = self.cfg.discount;
        let choice = def.choose(victim, obs, n, &self.results, discount)?;
        let actions: Vec<Action> = (self.results.iter().zip(choice))
            .map(|(res, &i)| child_action(res, i, &self.space))
            .collect();
        for (i, a) in actions.iter().enumerate() {
            def.played(i, a, &self.space);
        }
        Ok(actions)
    }
}

/// A trained adversary actor played as an [`Attacker`]: δ = ε·tanh(μ(normalise(o))), the
/// deterministic mean action, projected onto the ball. Black-box at evaluation too: it reads
/// only the clean observation.
///
/// An actor that cannot run (a backend failure, or an observation whose width is not the one
/// it was trained on) leaves the observation clean and records a [`CoreError::AttackerFailed`]
/// in its [`AttackFaults`] (shared by every copy made with [`Self::with_eps`], or the ones the
/// trainer or evaluator hands it), which the code running the collection or evaluation returns.
pub struct LearnedAttacker {
    name: String,
    actor: Mlp,
    norm: RunningNorm,
    eps: Epsilon,
    device: Device,
    buf: Vec<f32>,
    faults: AttackFaults,
}

impl LearnedAttacker {
    /// Wraps an inference (non-autodiff) actor trained with `algo`, its normaliser and the
    /// budget it plays with (which may differ from the one it was trained at).
    pub fn new(algo: AdvAlgo, actor: Mlp, norm: RunningNorm, eps: Epsilon, device: Device) -> Self {
        Self {
            name: algo.name().to_string(),
            actor,
            norm,
            eps,
            device,
            buf: Vec::new(),
            faults: AttackFaults::default(),
        }
    }

    /// The same actor with another budget, reporting its failures where this one does.
    pub fn with_eps(&self, eps: Epsilon) -> Self {
        Self {
            name: self.name.clone(),
            actor: self.actor.clone(),
            norm: self.norm.clone(),
            eps,
            device: self.device.clone(),
            buf: Vec::new(),
            faults: self.faults.clone(),
        }
    }

    /// The actor network.
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }

    /// The observation normaliser.
    pub fn normalizer(&self) -> &RunningNorm {
        &self.norm
    }

    /// The units of ε (raw observations).
    pub fn eps_unit(&self) -> EpsUnit {
        EpsUnit::Raw
    }

    /// Where this attacker (and its copies) record a failure to perturb.
    pub fn faults(&self) -> &AttackFaults {
        &self.faults
    }

    /// tanh(μ) for a batch of clean observations (`rows × obs_dim`), in [-1, 1].
    /// Observations that are not whole rows are an error.
    pub fn mean_actions(&mut self, clean: &[f32]) -> Result<Vec<f32>, CoreError> {
        let d = self.norm.dim();
        let rows = clean.len() / d.max(1);
        if rows * d != clean.len() {
            return Err(CoreError::DimensionMismatch {
                what: "observations given to the learned attacker (whole rows of its normaliser's width)",
                expected: (rows + 1) * d,
                got: clean.len(),
            });
        }
        self.norm.normalize_into(clean, &mut self.buf);
        let x = matrix(self.buf.clone(), rows, d, &self.device);
        readback(self.actor.forward(x).tanh())
    }

    /// Writes `clean + ε·tanh(μ)` into `out` (which holds `clean`), before projection; an
    /// error when the widths do not fit or the backend fails. At ε = 0 the actor is not run.
    fn try_perturb(&mut self, clean: &[f32], out: &mut [f32]) -> Result<(), CoreError> {
        if clean.len() != self.norm.dim() {
            return Err(CoreError::DimensionMismatch {
                what: "observation given to the learned attacker (its normaliser's width)",
                expected: self.norm.dim(),
                got: clean.len(),
            });
        }
        if self.eps.get() == 0.0 {
            return Ok(());
        }
        let a = self.mean_actions(clean)?;
        if a.len() != clean.len() {
            return Err(CoreError::DimensionMismatch {
                what: "learned attacker's action (one offset per observation dimension)",
                expected: clean.len(),
                got: a.len(),
            });
        }
        let e = self.eps.get() as f32;
        for ((o, &c), &a) in out.iter_mut().zip(clean).zip(&a) {
            *o = c + e * a;
        }
        Ok(())
    }
}

impl Attacker for LearnedAttacker {
    fn name(&self) -> &str {
        &self.name
    }

    fn eps(&self) -> Epsilon {
        self.eps
    }

    fn perturb(&mut self, clean: &[f32], out: &mut [f32], _rng: &mut CoreRng) {
        out.copy_from_slice(clean);
        if let Err(cause) = self.try_perturb(clean, out) {
            out.copy_from_slice(clean);
            self.faults.record(CoreError::AttackerFailed {
                attacker: self.name.clone(),
                eps: self.eps.get(),
                cause: Box::new(cause),
            });
        }
        project(clean, out, self.eps);
    }

    fn report_to(&mut self, faults: &AttackFaults) {
        self.faults = faults.clone();
    }
}

/// Statistics of one adversary training iteration.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AdvIterStats {
    /// Environment steps so far.
    pub env_steps: u64,
    /// The victim's returns of the episodes finished in this iteration.
    pub victim_returns: Vec<f64>,
    /// Policy (actor) loss, mean over the iteration's updates.
    pub policy_loss: f32,
    /// Value (critic) loss, mean over the iteration's updates.
    pub value_loss: f32,
    /// PPO: mean approximate KL between old and new policy; DDPG: mean Q of the actor's action.
    pub aux: f32,
    /// Gradient updates taken so far.
    pub updates: u64,
}

/// Either learner behind one interface, for the CLI.
pub enum AdversaryTrainer {
    /// PPO.
    Ppo(Box<ppo::PpoTrainer>),
    /// DDPG.
    Ddpg(Box<ddpg::DdpgTrainer>),
}

impl AdversaryTrainer {
    /// Runs one iteration (a PPO rollout + update, or a DDPG chunk of steps with its updates).
    pub fn iterate<V: Victim + ?Sized>(
        &mut self,
        victim: &mut V,
    ) -> Result<AdvIterStats, CoreError> {
        match self {
            Self::Ppo(t) => t.iterate(victim),
            Self::Ddpg(t) => t.iterate(victim),
        }
    }

    /// Environment steps so far.
    pub fn env_steps(&self) -> u64 {
        match self {
            Self::Ppo(t) => t.env_steps(),
            Self::Ddpg(t) => t.env_steps(),
        }
    }

    /// The current actor as an attacker with budget `eps`.
    pub fn attacker(&self, eps: Epsilon) -> LearnedAttacker {
        match self {
            Self::Ppo(t) => t.attacker(eps),
            Self::Ddpg(t) => t.attacker(eps),
        }
    }

    /// Largest ‖õ − o‖∞ applied during training.
    pub fn max_linf(&self) -> f32 {
        match self {
            Self::Ppo(t) => t.max_linf(),
            Self::Ddpg(t) => t.max_linf(),
        }
    }
}

/// Everything the learners need besides their own hyperparameters.
#[derive(Clone, Debug)]
pub struct VictimSpec {
    /// The victim's environment.
    pub env: EnvSpec,
    /// Makes its copies.
    pub envs: std::sync::Arc<dyn EnvFactory>,
    /// The victim's search settings (used as deployed: greedy, no root noise).
    pub search: SearchConfig,
    /// ε in std units of this scale (the victim's frozen normaliser); `None`: raw units.
    pub std_units: Option<StdScale>,
    /// The victim's run-time defenses, in the loop of every step.
    pub defense: Defense,
}

impl VictimSpec {
    /// A victim on native environments.
    pub fn native(env: impl Into<EnvSpec>, search: SearchConfig) -> Self {
        Self {
            env: env.into(),
            envs: std::sync::Arc::new(NativeEnvs),
            search,
            std_units: None,
            defense: Defense::NONE,
        }
    }
}

/// Hyperparameters of both learners, saved with every adversary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct AdversaryConfig {
    /// PPO settings.
    #[serde(default)]
    pub ppo: ppo::PpoConfig,
    /// DDPG settings.
    #[serde(default)]
    pub ddpg: ddpg::DdpgConfig,
}

impl AdversaryConfig {
    /// Builds the learner for `algo` against `victim` with budget `eps`.
    pub fn trainer(
        &self,
        algo: AdvAlgo,
        victim: VictimSpec,
        eps: Epsilon,
        seed: u64,
    ) -> Result<AdversaryTrainer, CoreError> {
        Ok(match algo {
            AdvAlgo::Ppo => AdversaryTrainer::Ppo(Box::new(ppo::PpoTrainer::new(
                self.ppo.clone(),
                victim,
                eps,
                seed,
            )?)),
            AdvAlgo::Ddpg => AdversaryTrainer::Ddpg(Box::new(ddpg::DdpgTrainer::new(
                self.ddpg.clone(),
                victim,
                eps,
                seed,
            )?)),
        })
    }

    /// The actor's hidden width for `algo`.
    pub fn hidden(&self, algo: AdvAlgo) -> usize {
        match algo {
            AdvAlgo::Ppo => self.ppo.hidden,
            AdvAlgo::Ddpg => self.ddpg.hidden,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_norm_matches_the_batch_statistics() {
        let mut n = RunningNorm::new(2);
        let data: Vec<f32> = (0..200)
            .map(|i| (i % 7) as f32 * 0.5 + (i % 2) as f32)
            .collect();
        n.update(&data[..100]);
        n.update(&data[100..]);
        for j in 0..2 {
            let col: Vec<f64> = data.chunks(2).map(|r| f64::from(r[j])).collect();
            let m = col.iter().sum::<f64>() / 100.0;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 100.0;
            assert!((n.mean[j] - m).abs() < 1e-3, "mean {} vs {m}", n.mean[j]);
            assert!((n.var[j] - v).abs() < 1e-3, "var {} vs {v}", n.var[j]);
        }
        assert!(n.validate(2).is_ok());
        assert!(n.validate(3).is_err());
    }
}
