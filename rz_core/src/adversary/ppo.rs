//! PPO for the observation adversary (ATLA-PPO style): a Gaussian policy u ~ N(μ(ô), σ) with a
//! state-independent log σ, action a = tanh(u) and perturbation δ = ε·a; a value network on the
//! same normalised input; GAE(λ) advantages; the clipped surrogate objective; rewards scaled by
//! the running standard deviation of the discounted return. Time-limit truncations bootstrap
//! from the value of the final observation.
//!
//! The tanh Jacobian does not depend on the parameters, so the probability ratio of the squashed
//! policy equals that of the pre-squash Gaussian; the log-probabilities here are the Gaussian's.

use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Bytes, Device, Int, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::{
    AdvAlgo, AdvIterStats, LearnedAttacker, Mlp, ReturnScaler, ReturnScalerSnapshot, RunningNorm,
    Victim, VictimEnv, VictimEnvSnapshot, VictimSpec, VictimStep, matrix, purpose, readback,
};
use crate::error::CoreError;
use crate::net::grad::clip_global_norm;
use crate::perturb::Epsilon;
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state, splitmix64, stream};

fn d_envs() -> usize {
    16
}
fn d_rollout() -> usize {
    64
}
fn d_epochs() -> usize {
    10
}
fn d_minibatch() -> usize {
    256
}
fn d_lr() -> f64 {
    1e-3
}
fn d_gamma() -> f32 {
    0.99
}
fn d_lambda() -> f32 {
    0.95
}
fn d_clip() -> f32 {
    0.2
}
fn d_vcoef() -> f32 {
    0.5
}
fn d_ecoef() -> f32 {
    0.0
}
fn d_grad() -> f32 {
    0.5
}
fn d_hidden() -> usize {
    64
}
fn d_log_std() -> f32 {
    0.0
}

/// PPO hyperparameters (defaults sized for classic control on a small CPU budget).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    /// Parallel victim environments, one batched victim search per step (default 16).
    #[serde(default = "d_envs")]
    pub num_envs: usize,
    /// Steps per environment per rollout (default 64; a rollout is num_envs × this).
    #[serde(default = "d_rollout")]
    pub rollout_steps: usize,
    /// Passes over each rollout (default 10).
    #[serde(default = "d_epochs")]
    pub epochs: usize,
    /// Minibatch size (default 256).
    #[serde(default = "d_minibatch")]
    pub minibatch: usize,
    /// Adam learning rate (default 1e-3).
    #[serde(default = "d_lr")]
    pub learning_rate: f64,
    /// Discount of the adversary's return (default 0.99).
    #[serde(default = "d_gamma")]
    pub gamma: f32,
    /// GAE λ (default 0.95).
    #[serde(default = "d_lambda")]
    pub gae_lambda: f32,
    /// Clip range of the probability ratio (default 0.2).
    #[serde(default = "d_clip")]
    pub clip: f32,
    /// Weight of the value loss (default 0.5).
    #[serde(default = "d_vcoef")]
    pub value_coef: f32,
    /// Weight of the entropy bonus (default 0).
    #[serde(default = "d_ecoef")]
    pub entropy_coef: f32,
    /// Global gradient-norm clip (default 0.5).
    #[serde(default = "d_grad")]
    pub max_grad_norm: f32,
    /// Hidden width of actor and critic (default 64).
    #[serde(default = "d_hidden")]
    pub hidden: usize,
    /// Initial log σ of the pre-squash Gaussian (default 0).
    #[serde(default = "d_log_std")]
    pub init_log_std: f32,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            num_envs: d_envs(),
            rollout_steps: d_rollout(),
            epochs: d_epochs(),
            minibatch: d_minibatch(),
            learning_rate: d_lr(),
            gamma: d_gamma(),
            gae_lambda: d_lambda(),
            clip: d_clip(),
            value_coef: d_vcoef(),
            entropy_coef: d_ecoef(),
            max_grad_norm: d_grad(),
            hidden: d_hidden(),
            init_log_std: d_log_std(),
        }
    }
}

impl PpoConfig {
    /// Rejects values PPO cannot run with.
    pub fn validate(&self) -> Result<(), CoreError> {
        let bad = |field, value: String, reason| {
            Err(CoreError::InvalidConfig {
                field,
                value,
                reason,
            })
        };
        for (f, v) in [
            ("ppo.num_envs", self.num_envs),
            ("ppo.rollout_steps", self.rollout_steps),
            ("ppo.epochs", self.epochs),
            ("ppo.minibatch", self.minibatch),
            ("ppo.hidden", self.hidden),
        ] {
            if v == 0 {
                return bad(f, "0".into(), "must be >= 1");
            }
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad(
                "ppo.learning_rate",
                self.learning_rate.to_string(),
                "must be > 0",
            );
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad("ppo.gamma", self.gamma.to_string(), "must be in (0, 1]");
        }
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad(
                "ppo.gae_lambda",
                self.gae_lambda.to_string(),
                "must be in [0, 1]",
            );
        }
        if !(self.clip > 0.0 && self.clip.is_finite()) {
            return bad("ppo.clip", self.clip.to_string(), "must be > 0");
        }
        Ok(())
    }
}

/// Actor, critic and log σ, optimised together.
#[derive(Module, Debug)]
pub struct PpoNets {
    /// μ(ô): `obs_dim → act_dim` (the adversary's action is a perturbation: `act_dim = obs_dim`).
    pub actor: Mlp,
    /// V(ô): `obs_dim → 1`.
    pub critic: Mlp,
    /// log σ per action dimension.
    pub log_std: Param<Tensor<1>>,
}

impl PpoNets {
    fn new(obs_dim: usize, act_dim: usize, cfg: &PpoConfig, device: &Device) -> Self {
        Self {
            actor: Mlp::new(obs_dim, cfg.hidden, act_dim, device),
            critic: Mlp::new(obs_dim, cfg.hidden, 1, device),
            log_std: Param::from_tensor(Tensor::full([act_dim], cfg.init_log_std, device)),
        }
    }

    /// Log-density of pre-squash actions `u` under N(μ(ô), σ), summed over dimensions.
    ///
    /// # Shapes
    /// `obs: [B, obs_dim]`, `u: [B, act_dim]` -> `[B, 1]`
    pub fn log_prob(&self, obs: Tensor<2>, u: Tensor<2>) -> Tensor<2> {
        let d = u.dims()[1];
        let mu = self.actor.forward(obs);
        let log_std = self.log_std.val().clamp(-5.0, 2.0).unsqueeze_dim::<2>(0);
        let z = (u - mu) / log_std.clone().exp();
        (z.square().mul_scalar(-0.5) - log_std)
            .sum_dim(1)
            .sub_scalar(HALF_LN_2PI * d as f32)
    }
}

/// ½·ln(2π).
const HALF_LN_2PI: f32 = 0.918_938_5;

/// The distribution of a PPO policy's actions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Head {
    /// u ~ N(μ(ô), σ) per dimension, a = tanh(u) in [-1, 1] (the actor's width is the
    /// action's; the adversary's and a continuous-control agent's).
    Gaussian,
    /// One choice among the actor's width, a ~ softmax(logits(ô)) (an agent on a `Discrete(n)`
    /// task). The action handed to the environment and stored is the index, as a float.
    Categorical,
}

impl Head {
    /// Width of one stored action: the actor's for a Gaussian, 1 (the index) for a categorical.
    pub(crate) fn stored(self, act_dim: usize) -> usize {
        match self {
            Self::Gaussian => act_dim,
            Self::Categorical => 1,
        }
    }
}

/// Draws an index from the distribution softmax(`logits`); returns it and its log-probability.
fn sample_categorical(logits: &[f32], rng: &mut CoreRng) -> (usize, f32) {
    let top = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let w: Vec<f32> = logits.iter().map(|l| (l - top).exp()).collect();
    let total: f32 = w.iter().sum();
    let mut u = rand::RngExt::random::<f32>(rng) * total;
    let mut pick = w.len() - 1;
    for (i, &wi) in w.iter().enumerate() {
        if u < wi {
            pick = i;
            break;
        }
        u -= wi;
    }
    (pick, (w[pick] / total).ln())
}

/// A [`PpoTrainer`]'s whole state between two iterations: networks, optimiser, normalisers,
/// random streams and its environments (a run that keeps training its adversary saves it in
/// its checkpoints, so the adversary continues exactly).
#[derive(Clone, Debug, PartialEq)]
pub struct PpoSnapshot {
    /// Actor, critic and log σ as a burnpack record ([`PpoNets`]).
    pub nets: Vec<u8>,
    /// Adam's state (burnpack).
    pub optimizer: Vec<u8>,
    /// The observation normaliser.
    pub norm: RunningNorm,
    /// The reward scaler.
    pub scaler: ReturnScalerSnapshot,
    /// The exploration stream.
    pub explore_rng: RngState,
    /// The minibatch-shuffling stream.
    pub sample_rng: RngState,
    /// Gradient updates taken.
    pub updates: u64,
    /// The victim environments.
    pub env: VictimEnvSnapshot,
}

/// A burn record or optimiser (de)serialisation failure as a core error.
fn record_err(what: &'static str) -> impl FnOnce(burn::store::RecordError) -> CoreError {
    move |e| CoreError::Snapshot {
        what,
        reason: e.to_string(),
    }
}

/// The environment a [`PpoLearner`] plays in: `num_envs` copies stepped together, one action
/// in [-1, 1]^action_dim per copy (the adversary's perturbation direction, or the ATLA agent's
/// control), the learner's reward per copy.
pub(crate) trait PpoEnv {
    /// Copies stepped together.
    fn num_envs(&self) -> usize;
    /// Width of the learner's observations.
    fn obs_dim(&self) -> usize;
    /// Width of the learner's actor (the actions' width, or the number of choices).
    fn action_dim(&self) -> usize;
    /// The learner's current observations, `num_envs × obs_dim`.
    fn obs(&self) -> &[f32];
    /// One batched step (`actions`: `num_envs × action_dim`, or one index per copy for a
    /// categorical policy); rewards are the learner's.
    fn step(&mut self, actions: &[f32]) -> Result<VictimStep, CoreError>;
    /// Undiscounted returns, in the task's reward, of the episodes finished since the last
    /// call (the victim's for an adversary, the agent's own for an agent).
    fn take_returns(&mut self) -> Vec<f64>;
}

/// A [`VictimEnv`] with its victim: the adversary's environment.
struct Against<'a, V: ?Sized> {
    env: &'a mut VictimEnv,
    victim: &'a mut V,
}

impl<V: Victim + ?Sized> PpoEnv for Against<'_, V> {
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    fn action_dim(&self) -> usize {
        self.env.obs_dim()
    }
    fn obs(&self) -> &[f32] {
        self.env.obs()
    }
    fn step(&mut self, actions: &[f32]) -> Result<VictimStep, CoreError> {
        self.env.step(self.victim, actions)
    }
    fn take_returns(&mut self) -> Vec<f64> {
        self.env.take_returns()
    }
}

/// PPO itself — networks, optimiser, observation normaliser, reward scaler and random
/// streams — apart from the environment it plays in ([`PpoEnv`]): the adversary's learner
/// ([`PpoTrainer`]) and the ATLA-PPO agent ([`crate::atla`]) are both one.
pub(crate) struct PpoLearner {
    cfg: PpoConfig,
    obs_dim: usize,
    act_dim: usize,
    head: Head,
    nets: Option<PpoNets>,
    optim: ModuleOptimizer,
    device: Device,
    ad_device: Device,
    norm: RunningNorm,
    scaler: ReturnScaler,
    explore_rng: CoreRng,
    sample_rng: CoreRng,
    updates: u64,
}

/// When a [`PpoLearner`]'s weights are drawn from the backend's (global) stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Init {
    /// At their first use ([`crate::net::backend::seeded`]): the draw order every committed
    /// adversary was trained with. Another initialisation in the same process between the
    /// seeding and that use (parallel tests) changes them.
    Lazy,
    /// Under the seeding lock, at once ([`crate::net::backend::seeded_module`]): independent of
    /// other threads (the ATLA agent and its adversary, which train side by side).
    Eager,
}

/// One PPO iteration's figures (see [`PpoLearner::iterate`]).
pub(crate) struct PpoIter {
    /// The task returns of the episodes that ended in the rollout.
    pub returns: Vec<f64>,
    /// Mean clipped-surrogate loss.
    pub policy_loss: f32,
    /// Mean value loss.
    pub value_loss: f32,
    /// Mean approximate KL between the rollout's policy and the updated one.
    pub approx_kl: f32,
}

/// The PPO adversary learner.
pub struct PpoTrainer {
    learner: PpoLearner,
    env: VictimEnv,
}

impl PpoTrainer {
    /// A fresh learner against `victim` with budget `eps`.
    pub fn new(
        cfg: PpoConfig,
        victim: VictimSpec,
        eps: Epsilon,
        seed: u64,
    ) -> Result<Self, CoreError> {
        Self::with_init(cfg, victim, eps, seed, Init::Lazy)
    }

    /// [`Self::new`] with its weights drawn as `init` says.
    pub(crate) fn with_init(
        cfg: PpoConfig,
        victim: VictimSpec,
        eps: Epsilon,
        seed: u64,
        init: Init,
    ) -> Result<Self, CoreError> {
        cfg.validate()?;
        let env = VictimEnv::new(&victim, cfg.num_envs, eps, seed)?;
        let d = env.obs_dim();
        let learner = PpoLearner::new(
            cfg,
            (d, d, env.num_envs()),
            Head::Gaussian,
            (splitmix64(seed ^ purpose::ADV_INIT), init),
            stream(seed, purpose::ADV_EXPLORE, 0),
            stream(seed, purpose::ADV_SAMPLE, 0),
        )?;
        Ok(Self { learner, env })
    }

    /// Continues from a trained actor (ATLA-style alternation, where the adversary keeps
    /// learning as its victim changes): `from`'s actor weights and observation normaliser are
    /// copied; the critic, log σ and the optimiser start fresh. `from` may be a PPO or a DDPG
    /// actor as long as its observation size and hidden width match this learner's.
    pub fn warm_start(mut self, from: &LearnedAttacker) -> Result<Self, CoreError> {
        let l = &mut self.learner;
        from.normalizer().validate(l.obs_dim)?;
        let nets = l.nets.take().expect("networks present between updates");
        let actor = nets
            .actor
            .try_load_record(from.actor().clone().into_record())
            .map_err(|e| CoreError::InvalidConfig {
                field: "adversary",
                value: format!("{e:?}"),
                reason: "its actor does not fit this PPO learner (observation size or hidden width differ)",
            })?;
        l.nets = Some(PpoNets { actor, ..nets });
        l.norm = from.normalizer().clone();
        Ok(self)
    }

    /// The settings it trains with.
    pub fn config(&self) -> &PpoConfig {
        self.learner.config()
    }

    /// Environment steps so far.
    pub fn env_steps(&self) -> u64 {
        self.env.steps()
    }

    /// Largest ‖õ − o‖∞ applied so far.
    pub fn max_linf(&self) -> f32 {
        self.env.max_linf()
    }

    /// The victim environments (ATLA-PPO re-reads the victim's normaliser between phases).
    pub fn env_mut(&mut self) -> &mut VictimEnv {
        &mut self.env
    }

    /// The current mean policy as an attacker with budget `eps`.
    pub fn attacker(&self, eps: Epsilon) -> LearnedAttacker {
        LearnedAttacker::new(
            AdvAlgo::Ppo,
            self.learner.actor(),
            self.learner.normalizer().clone(),
            eps,
            self.learner.device().clone(),
        )
    }

    /// The state a checkpoint needs to continue exactly (see [`PpoSnapshot`]).
    pub fn export_state(&self) -> Result<PpoSnapshot, CoreError> {
        self.learner.export(self.env.export_state()?)
    }

    /// Continues from `s`, taken from a learner with the same settings against the same
    /// environment.
    pub fn import_state(&mut self, s: PpoSnapshot) -> Result<(), CoreError> {
        s.norm.validate(self.env.obs_dim())?;
        let env = self.learner.import(s)?;
        self.env.import_state(env)
    }

    /// One rollout of `num_envs × rollout_steps` steps and the PPO update on it.
    pub fn iterate<V: Victim + ?Sized>(
        &mut self,
        victim: &mut V,
    ) -> Result<AdvIterStats, CoreError> {
        let it = self.learner.iterate(&mut Against {
            env: &mut self.env,
            victim,
        })?;
        Ok(AdvIterStats {
            env_steps: self.env.steps(),
            victim_returns: it.returns,
            policy_loss: it.policy_loss,
            value_loss: it.value_loss,
            aux: it.approx_kl,
            updates: self.learner.updates(),
        })
    }
}

impl PpoLearner {
    /// A fresh learner for `obs_dim`-wide observations and an actor of width `act_dim`
    /// (`head` says what it parametrises) in `num_envs` copies; the networks are initialised
    /// from `init_seed`.
    pub(crate) fn new(
        cfg: PpoConfig,
        (obs_dim, act_dim, num_envs): (usize, usize, usize),
        head: Head,
        (init_seed, init): (u64, Init),
        explore_rng: CoreRng,
        sample_rng: CoreRng,
    ) -> Result<Self, CoreError> {
        cfg.validate()?;
        let device = Device::flex();
        let ad_device = device.clone().autodiff();
        let make = || PpoNets::new(obs_dim, act_dim, &cfg, &ad_device);
        let nets = match init {
            Init::Lazy => crate::net::backend::seeded(&device, init_seed, make),
            Init::Eager => crate::net::backend::seeded_module(&device, init_seed, make),
        };
        Ok(Self {
            optim: AdamConfig::new().init(),
            scaler: ReturnScaler::new(num_envs, cfg.gamma),
            norm: RunningNorm::new(obs_dim),
            obs_dim,
            act_dim,
            head,
            nets: Some(nets),
            device,
            ad_device,
            explore_rng,
            sample_rng,
            updates: 0,
            cfg,
        })
    }

    fn nets(&self) -> &PpoNets {
        self.nets
            .as_ref()
            .expect("networks present between updates")
    }

    /// The settings it trains with.
    pub(crate) fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// The observation normaliser (updated after every rollout).
    pub(crate) fn normalizer(&self) -> &RunningNorm {
        &self.norm
    }

    /// The inference copy of the mean policy's network, `obs_dim → act_dim`.
    pub(crate) fn actor(&self) -> Mlp {
        self.nets().actor.valid()
    }

    /// The inference device.
    pub(crate) fn device(&self) -> &Device {
        &self.device
    }

    /// Gradient updates taken.
    pub(crate) fn updates(&self) -> u64 {
        self.updates
    }

    /// The state of everything but the environment, in [`PpoSnapshot`]'s fields.
    fn export(&self, env: VictimEnvSnapshot) -> Result<PpoSnapshot, CoreError> {
        let nets = self.nets().clone().into_record().into_bytes();
        let nets = nets.map_err(record_err("adversary networks"))?;
        let optimizer = self.optim.into_bytes();
        let optimizer = optimizer.map_err(record_err("adversary optimiser"))?;
        Ok(PpoSnapshot {
            nets: nets.to_vec(),
            optimizer: optimizer.to_vec(),
            norm: self.norm.clone(),
            scaler: self.scaler.export_state(),
            explore_rng: rng_state(&self.explore_rng)?,
            sample_rng: rng_state(&self.sample_rng)?,
            updates: self.updates,
            env,
        })
    }

    /// Continues from `s` (its environment part is the caller's); returns that part.
    fn import(&mut self, s: PpoSnapshot) -> Result<VictimEnvSnapshot, CoreError> {
        s.norm.validate(self.obs_dim)?;
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(s.nets))
            .map_err(record_err("adversary networks"))?;
        let nets = self
            .nets()
            .clone()
            .try_load_record(record)
            .map_err(record_err("adversary networks"))?;
        let optim = self
            .optim
            .clone()
            .from_bytes(Bytes::from_bytes_vec(s.optimizer))
            .map_err(record_err("adversary optimiser"))?;
        self.scaler.import_state(s.scaler)?;
        self.nets = Some(nets);
        self.optim = optim;
        self.norm = s.norm;
        self.explore_rng = rng_from_state(s.explore_rng)?;
        self.sample_rng = rng_from_state(s.sample_rng)?;
        self.updates = s.updates;
        Ok(s.env)
    }

    fn values(&self, critic: &Mlp, norm_obs: Vec<f32>, rows: usize) -> Result<Vec<f32>, CoreError> {
        readback(critic.forward(matrix(norm_obs, rows, self.obs_dim, &self.device)))
    }

    /// One rollout of `num_envs × rollout_steps` steps in `env` and the PPO update on it.
    pub(crate) fn iterate(&mut self, env: &mut impl PpoEnv) -> Result<PpoIter, CoreError> {
        self.check_fits(env)?;
        let ro = self.rollout(env)?;
        let (adv, rets) = gae(
            &ro,
            env.num_envs(),
            self.cfg.rollout_steps,
            self.cfg.gamma,
            self.cfg.gae_lambda,
        );
        self.norm.update(&ro.raw);
        let (policy_loss, value_loss, approx_kl) = self.update(&ro, &adv, &rets)?;
        Ok(PpoIter {
            returns: ro.victim_returns,
            policy_loss,
            value_loss,
            approx_kl,
        })
    }

    fn check_fits(&self, env: &impl PpoEnv) -> Result<(), CoreError> {
        let dims = [
            ("PPO observations", self.obs_dim, env.obs_dim()),
            ("PPO actions", self.act_dim, env.action_dim()),
        ];
        for (what, expected, got) in dims {
            if expected != got {
                return Err(CoreError::DimensionMismatch {
                    what,
                    expected,
                    got,
                });
            }
        }
        Ok(())
    }

    /// One rollout of `rollout_steps` steps in every environment with the exploring policy.
    fn rollout(&mut self, env: &mut impl PpoEnv) -> Result<Rollout, CoreError> {
        let (n, d, a, t_max) = (
            env.num_envs(),
            self.obs_dim,
            self.act_dim,
            self.cfg.rollout_steps,
        );
        let valid = self.nets().valid();
        let log_std: Vec<f32> = readback(valid.log_std.val().clamp(-5.0, 2.0))?;
        let std: Vec<f32> = log_std.iter().map(|l| l.exp()).collect();
        let mut ro = Rollout::with_capacity(n * t_max, d, self.head.stored(a));
        for _ in 0..t_max {
            let clean = env.obs().to_vec();
            let on = self.norm.normalize(&clean);
            let x = matrix(on.clone(), n, d, &self.device);
            let mu = readback(valid.actor.forward(x.clone()))?;
            let v = readback(valid.critic.forward(x))?;
            let mut actions = Vec::with_capacity(n * a);
            for i in 0..n {
                let row = &mu[i * a..(i + 1) * a];
                let lp = match self.head {
                    Head::Gaussian => {
                        let mut lp = 0.0;
                        for (j, m) in row.iter().enumerate() {
                            let z: f32 = StandardNormal.sample(&mut self.explore_rng);
                            let u = m + std[j] * z;
                            ro.us.push(u);
                            actions.push(u.tanh());
                            lp += -0.5 * z * z - log_std[j] - HALF_LN_2PI;
                        }
                        lp
                    }
                    Head::Categorical => {
                        let (k, lp) = sample_categorical(row, &mut self.explore_rng);
                        ro.us.push(k as f32);
                        actions.push(k as f32);
                        lp
                    }
                };
                ro.logps.push(lp);
            }
            let step = env.step(&actions)?;
            let done: Vec<bool> = step
                .terminated
                .iter()
                .zip(&step.truncated)
                .map(|(a, b)| *a || *b)
                .collect();
            self.scaler.observe(&step.reward, &done);
            let scale = self.scaler.scale();
            let mut r: Vec<f32> = step.reward.iter().map(|x| x * scale).collect();
            self.bootstrap_truncated(&valid.critic, &step, &mut r)?;
            ro.obs_n.extend(on);
            ro.raw.extend(clean);
            ro.vals.extend(v);
            ro.rews.extend(r);
            ro.dones.extend(done);
            ro.victim_returns.extend(env.take_returns());
        }
        ro.last = self.values(&valid.critic, self.norm.normalize(env.obs()), n)?;
        Ok(ro)
    }

    /// Time-limit truncation: adds γ·V(final observation) to the rewards of the truncated
    /// environments.
    fn bootstrap_truncated(
        &self,
        critic: &Mlp,
        step: &VictimStep,
        r: &mut [f32],
    ) -> Result<(), CoreError> {
        let d = self.obs_dim;
        let trunc: Vec<usize> = (0..r.len()).filter(|&i| step.truncated[i]).collect();
        if trunc.is_empty() {
            return Ok(());
        }
        let mut fin = Vec::with_capacity(trunc.len() * d);
        for &i in &trunc {
            if let Some(o) = &step.final_obs[i] {
                fin.extend_from_slice(o);
            }
        }
        if fin.len() == trunc.len() * d {
            let fv = self.values(critic, self.norm.normalize(&fin), trunc.len())?;
            for (k, &i) in trunc.iter().enumerate() {
                r[i] += self.cfg.gamma * fv[k];
            }
        }
        Ok(())
    }

    /// `epochs` passes of clipped-PPO minibatch updates over the rollout; returns the mean
    /// policy loss, value loss and approximate KL.
    fn update(
        &mut self,
        ro: &Rollout,
        adv: &[f32],
        rets: &[f32],
    ) -> Result<(f32, f32, f32), CoreError> {
        let total = adv.len();
        let mb = self.cfg.minibatch.min(total);
        let mut idx: Vec<usize> = (0..total).collect();
        let (mut pl, mut vl, mut kl, mut count) = (0.0f32, 0.0f32, 0.0f32, 0usize);
        for _ in 0..self.cfg.epochs {
            idx.shuffle(&mut self.sample_rng);
            for chunk in idx.chunks(mb) {
                let parts = self.minibatch_step(ro, adv, rets, chunk)?;
                pl += parts[0];
                vl += parts[1];
                kl += parts[2];
                count += 1;
            }
        }
        let c = count.max(1) as f32;
        Ok((pl / c, vl / c, kl / c))
    }

    /// One gradient step on the rollout rows `chunk`; returns [policy loss, value loss, KL].
    fn minibatch_step(
        &mut self,
        ro: &Rollout,
        adv: &[f32],
        rets: &[f32],
        chunk: &[usize],
    ) -> Result<Vec<f32>, CoreError> {
        let (m, d, a) = (chunk.len(), self.obs_dim, self.head.stored(self.act_dim));
        let gather = |src: &[f32], w: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(m * w);
            for &k in chunk {
                out.extend_from_slice(&src[k * w..(k + 1) * w]);
            }
            out
        };
        let mut a_mb = gather(adv, 1);
        let mean = a_mb.iter().sum::<f32>() / m as f32;
        let sd = (a_mb.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / m as f32).sqrt();
        for a in &mut a_mb {
            *a = (*a - mean) / (sd + 1e-8);
        }
        let dev = &self.ad_device;
        let obs_t = matrix(gather(&ro.obs_n, d), m, d, dev);
        let u_t = matrix(gather(&ro.us, a), m, a, dev);
        let old_t = matrix(gather(&ro.logps, 1), m, 1, dev);
        let adv_t = matrix(a_mb, m, 1, dev);
        let ret_t = matrix(gather(rets, 1), m, 1, dev);
        let nets = self.nets.take().expect("networks present between updates");
        let (logp, entropy) = match self.head {
            Head::Gaussian => {
                let entropy = (nets.log_std.val().clamp(-5.0, 2.0))
                    .add_scalar(HALF_LN_2PI + 0.5)
                    .sum();
                (nets.log_prob(obs_t.clone(), u_t), entropy)
            }
            Head::Categorical => {
                let ls = log_softmax(nets.actor.forward(obs_t.clone()), 1);
                let idx: Vec<i64> = gather(&ro.us, 1).iter().map(|&k| k as i64).collect();
                let idx = Tensor::<2, Int>::from_data(TensorData::new(idx, [m, 1]), dev);
                let entropy = (ls.clone().exp() * ls.clone()).sum_dim(1).mean().neg();
                (ls.gather(1, idx), entropy)
            }
        };
        let ratio = (logp.clone() - old_t.clone()).exp();
        let s1 = ratio.clone() * adv_t.clone();
        let s2 = ratio.clamp(1.0 - self.cfg.clip, 1.0 + self.cfg.clip) * adv_t;
        let policy_loss = s1.min_pair(s2).mean().neg();
        let value_loss = (nets.critic.forward(obs_t) - ret_t).square().mean();
        let approx_kl = (old_t - logp).mean();
        let loss = policy_loss.clone() + value_loss.clone().mul_scalar(self.cfg.value_coef)
            - entropy.mul_scalar(self.cfg.entropy_coef);
        let parts = readback(Tensor::cat(
            vec![policy_loss, value_loss, approx_kl.detach()],
            0,
        ))?;
        let mut grads = GradientsParams::from_grads(loss.backward(), &nets);
        clip_global_norm(&nets, &mut grads, self.cfg.max_grad_norm);
        self.nets = Some(self.optim.step(self.cfg.learning_rate, nets, grads));
        self.updates += 1;
        Ok(parts)
    }
}

/// One PPO rollout, rows in `[t][env]` order.
struct Rollout {
    /// Normalised observations, `[n·T, d]`.
    obs_n: Vec<f32>,
    /// Raw observations, `[n·T, d]` (the normaliser's update).
    raw: Vec<f32>,
    /// Pre-squash actions, `[n·T, a]`.
    us: Vec<f32>,
    /// Their log-probabilities, `[n·T]`.
    logps: Vec<f32>,
    /// Critic values, `[n·T]`.
    vals: Vec<f32>,
    /// Scaled rewards (truncations bootstrapped), `[n·T]`.
    rews: Vec<f32>,
    /// Episode ends, `[n·T]`.
    dones: Vec<bool>,
    /// Victim returns of the episodes that ended.
    victim_returns: Vec<f64>,
    /// Values of the observations after the last step, `[n]`.
    last: Vec<f32>,
}

impl Rollout {
    fn with_capacity(total: usize, d: usize, a: usize) -> Self {
        Self {
            obs_n: Vec::with_capacity(total * d),
            raw: Vec::with_capacity(total * d),
            us: Vec::with_capacity(total * a),
            logps: Vec::with_capacity(total),
            vals: Vec::with_capacity(total),
            rews: Vec::with_capacity(total),
            dones: Vec::with_capacity(total),
            victim_returns: Vec::new(),
            last: Vec::new(),
        }
    }
}

/// GAE(γ, λ) advantages and returns of a rollout of `t_max` steps in `n` environments.
fn gae(ro: &Rollout, n: usize, t_max: usize, gamma: f32, lambda: f32) -> (Vec<f32>, Vec<f32>) {
    let total = n * t_max;
    let mut adv = vec![0.0f32; total];
    let mut next_adv = vec![0.0f32; n];
    for t in (0..t_max).rev() {
        for (i, next) in next_adv.iter_mut().enumerate() {
            let k = t * n + i;
            let next_v = if t + 1 < t_max {
                ro.vals[k + n]
            } else {
                ro.last[i]
            };
            let nonterminal = if ro.dones[k] { 0.0 } else { 1.0 };
            let delta = ro.rews[k] + gamma * next_v * nonterminal - ro.vals[k];
            *next = delta + gamma * lambda * nonterminal * *next;
            adv[k] = *next;
        }
    }
    let rets = adv.iter().zip(&ro.vals).map(|(a, v)| a + v).collect();
    (adv, rets)
}
