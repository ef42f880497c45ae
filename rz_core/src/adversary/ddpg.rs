//! DDPG for the observation adversary (BA-DDPG style): a deterministic actor a = tanh(μ(ô)),
//! δ = ε·a, a critic Q(ô, a), a replay buffer of raw transitions (normalised with the current
//! statistics when sampled), target networks updated by Polyak averaging, and Gaussian or
//! Ornstein–Uhlenbeck exploration noise on a. Time-limit truncations bootstrap from the final
//! observation; only true terminations cut the target.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::{
    AdvAlgo, AdvIterStats, LearnedAttacker, Mlp, ReturnScaler, RunningNorm, Victim, VictimEnv,
    VictimSpec, matrix, purpose, readback,
};
use crate::error::CoreError;
use crate::net::grad::clip_global_norm;
use crate::perturb::Epsilon;
use crate::rng::{CoreRng, splitmix64, stream};

/// The exploration noise process.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Noise {
    /// Independent N(0, σ) per step.
    #[default]
    Gaussian,
    /// Ornstein–Uhlenbeck: x ← x − θx + σ·N(0, 1), reset at episode start.
    Ou,
}

fn d_envs() -> usize {
    16
}
fn d_hidden() -> usize {
    64
}
fn d_lr() -> f64 {
    1e-3
}
fn d_gamma() -> f32 {
    0.99
}
fn d_tau() -> f32 {
    0.005
}
fn d_batch() -> usize {
    128
}
fn d_capacity() -> usize {
    100_000
}
fn d_warmup() -> usize {
    1_000
}
fn d_updates() -> usize {
    4
}
fn d_sigma() -> f32 {
    0.3
}
fn d_theta() -> f32 {
    0.15
}
fn d_chunk() -> usize {
    32
}
fn d_grad() -> f32 {
    1.0
}

/// DDPG hyperparameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DdpgConfig {
    /// Parallel victim environments (default 16).
    #[serde(default = "d_envs")]
    pub num_envs: usize,
    /// Hidden width of actor and critic (default 64).
    #[serde(default = "d_hidden")]
    pub hidden: usize,
    /// Actor learning rate (default 1e-3).
    #[serde(default = "d_lr")]
    pub actor_lr: f64,
    /// Critic learning rate (default 1e-3).
    #[serde(default = "d_lr")]
    pub critic_lr: f64,
    /// Discount (default 0.99).
    #[serde(default = "d_gamma")]
    pub gamma: f32,
    /// Polyak factor of the target networks (default 0.005).
    #[serde(default = "d_tau")]
    pub tau: f32,
    /// Minibatch size (default 128).
    #[serde(default = "d_batch")]
    pub batch_size: usize,
    /// Replay capacity in transitions (default 100,000).
    #[serde(default = "d_capacity")]
    pub replay_capacity: usize,
    /// Transitions of uniformly random actions before learning starts (default 1,000).
    #[serde(default = "d_warmup")]
    pub warmup_steps: usize,
    /// Gradient updates per batched environment step (default 4).
    #[serde(default = "d_updates")]
    pub updates_per_step: usize,
    /// Exploration noise process (default gaussian).
    #[serde(default)]
    pub noise: Noise,
    /// Noise scale σ in action units [-1, 1] (default 0.3).
    #[serde(default = "d_sigma")]
    pub noise_sigma: f32,
    /// OU mean reversion θ (default 0.15).
    #[serde(default = "d_theta")]
    pub ou_theta: f32,
    /// Batched steps per iteration (metrics granularity; default 32).
    #[serde(default = "d_chunk")]
    pub chunk_steps: usize,
    /// Global gradient-norm clip of both networks (default 1; 0 disables).
    #[serde(default = "d_grad")]
    pub max_grad_norm: f32,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        Self {
            num_envs: d_envs(),
            hidden: d_hidden(),
            actor_lr: d_lr(),
            critic_lr: d_lr(),
            gamma: d_gamma(),
            tau: d_tau(),
            batch_size: d_batch(),
            replay_capacity: d_capacity(),
            warmup_steps: d_warmup(),
            updates_per_step: d_updates(),
            noise: Noise::Gaussian,
            noise_sigma: d_sigma(),
            ou_theta: d_theta(),
            chunk_steps: d_chunk(),
            max_grad_norm: d_grad(),
        }
    }
}

impl DdpgConfig {
    /// Rejects values DDPG cannot run with.
    pub fn validate(&self) -> Result<(), CoreError> {
        for (field, v) in [
            ("ddpg.num_envs", self.num_envs),
            ("ddpg.hidden", self.hidden),
            ("ddpg.batch_size", self.batch_size),
            ("ddpg.replay_capacity", self.replay_capacity),
            ("ddpg.chunk_steps", self.chunk_steps),
        ] {
            if v == 0 {
                return Err(CoreError::InvalidConfig {
                    field,
                    value: "0".into(),
                    reason: "must be >= 1",
                });
            }
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(CoreError::InvalidConfig {
                field: "ddpg.tau",
                value: self.tau.to_string(),
                reason: "must be in (0, 1]",
            });
        }
        for (field, lr) in [
            ("ddpg.actor_lr", self.actor_lr),
            ("ddpg.critic_lr", self.critic_lr),
        ] {
            if !(lr.is_finite() && lr > 0.0) {
                return Err(CoreError::InvalidConfig {
                    field,
                    value: lr.to_string(),
                    reason: "must be > 0",
                });
            }
        }
        if !(self.noise_sigma.is_finite() && self.noise_sigma >= 0.0) {
            return Err(CoreError::InvalidConfig {
                field: "ddpg.noise_sigma",
                value: self.noise_sigma.to_string(),
                reason: "must be >= 0",
            });
        }
        Ok(())
    }
}

/// Raw transitions in a ring.
struct Replay {
    d: usize,
    cap: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next: Vec<f32>,
    term: Vec<f32>,
    len: usize,
    head: usize,
}

impl Replay {
    fn new(d: usize, cap: usize) -> Self {
        Self {
            d,
            cap,
            obs: vec![0.0; cap * d],
            act: vec![0.0; cap * d],
            rew: vec![0.0; cap],
            next: vec![0.0; cap * d],
            term: vec![0.0; cap],
            len: 0,
            head: 0,
        }
    }

    fn push(&mut self, obs: &[f32], act: &[f32], rew: f32, next: &[f32], term: bool) {
        let (h, d) = (self.head, self.d);
        self.obs[h * d..(h + 1) * d].copy_from_slice(obs);
        self.act[h * d..(h + 1) * d].copy_from_slice(act);
        self.next[h * d..(h + 1) * d].copy_from_slice(next);
        self.rew[h] = rew;
        self.term[h] = if term { 1.0 } else { 0.0 };
        self.head = (h + 1) % self.cap;
        self.len = (self.len + 1).min(self.cap);
    }
}

struct Flatten {
    parts: Vec<Tensor<1>>,
}

impl ModuleVisitor for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let n = t.shape().num_elements();
        self.parts.push(t.reshape([n]));
    }
}

struct Blend {
    parts: std::vec::IntoIter<Tensor<1>>,
    tau: f32,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let src = self.parts.next();
        let tau = self.tau;
        param.map(|t| match src {
            Some(s) => {
                let dims = t.dims();
                t.mul_scalar(1.0 - tau) + s.reshape(dims).mul_scalar(tau)
            }
            None => t,
        })
    }
}

/// target ← (1 − τ)·target + τ·online, parameter by parameter (both of the same module type,
/// so their parameters are visited in the same order).
pub fn polyak<M: Module>(target: M, online: &M, tau: f32) -> M {
    let mut f = Flatten { parts: Vec::new() };
    online.visit(&mut f);
    let mut b = Blend {
        parts: f.parts.into_iter(),
        tau,
    };
    target.map(&mut b)
}

/// The DDPG adversary learner.
pub struct DdpgTrainer {
    cfg: DdpgConfig,
    env: VictimEnv,
    actor: Option<Mlp>,
    critic: Option<Mlp>,
    target_actor: Mlp,
    target_critic: Mlp,
    actor_optim: ModuleOptimizer,
    critic_optim: ModuleOptimizer,
    device: Device,
    ad_device: Device,
    replay: Replay,
    norm: RunningNorm,
    scaler: ReturnScaler,
    ou: Vec<f32>,
    explore_rng: CoreRng,
    sample_rng: CoreRng,
    updates: u64,
}

impl DdpgTrainer {
    /// A fresh learner against `victim` with budget `eps`.
    pub fn new(
        cfg: DdpgConfig,
        victim: VictimSpec,
        eps: Epsilon,
        seed: u64,
    ) -> Result<Self, CoreError> {
        cfg.validate()?;
        let env = VictimEnv::new(&victim, cfg.num_envs, eps, seed)?;
        let device = Device::flex();
        let ad_device = device.clone().autodiff();
        let d = env.obs_dim();
        let (actor, critic) =
            crate::net::backend::seeded(&device, splitmix64(seed ^ purpose::ADV_INIT), || {
                (
                    Mlp::new(d, cfg.hidden, d, &ad_device),
                    Mlp::new(2 * d, cfg.hidden, 1, &ad_device),
                )
            });
        Ok(Self {
            target_actor: actor.valid(),
            target_critic: critic.valid(),
            actor: Some(actor),
            critic: Some(critic),
            actor_optim: AdamConfig::new().init(),
            critic_optim: AdamConfig::new().init(),
            replay: Replay::new(d, cfg.replay_capacity),
            norm: RunningNorm::new(d),
            scaler: ReturnScaler::new(cfg.num_envs, cfg.gamma),
            ou: vec![0.0; cfg.num_envs * d],
            explore_rng: stream(seed, purpose::ADV_EXPLORE, 0),
            sample_rng: stream(seed, purpose::ADV_SAMPLE, 0),
            updates: 0,
            device,
            ad_device,
            env,
            cfg,
        })
    }

    fn actor(&self) -> &Mlp {
        self.actor.as_ref().expect("actor present between updates")
    }

    /// Environment steps so far.
    pub fn env_steps(&self) -> u64 {
        self.env.steps()
    }

    /// Largest ‖õ − o‖∞ applied so far.
    pub fn max_linf(&self) -> f32 {
        self.env.max_linf()
    }

    /// The current deterministic actor as an attacker with budget `eps`.
    pub fn attacker(&self, eps: Epsilon) -> LearnedAttacker {
        LearnedAttacker::new(
            AdvAlgo::Ddpg,
            self.actor().valid(),
            self.norm.clone(),
            eps,
            self.device.clone(),
        )
    }

    /// One gradient update of critic and actor and the target networks' Polyak step; returns
    /// (critic loss, actor loss = −mean Q).
    fn update(&mut self) -> Result<(f32, f32), CoreError> {
        let (d, b) = (self.replay.d, self.cfg.batch_size);
        let mut obs = Vec::with_capacity(b * d);
        let mut act = Vec::with_capacity(b * d);
        let mut next = Vec::with_capacity(b * d);
        let mut rew = Vec::with_capacity(b);
        let mut term = Vec::with_capacity(b);
        let scale = self.scaler.scale();
        for _ in 0..b {
            let k = self.sample_rng.random_range(0..self.replay.len);
            obs.extend_from_slice(&self.replay.obs[k * d..(k + 1) * d]);
            act.extend_from_slice(&self.replay.act[k * d..(k + 1) * d]);
            next.extend_from_slice(&self.replay.next[k * d..(k + 1) * d]);
            rew.push(self.replay.rew[k] * scale);
            term.push(self.replay.term[k]);
        }
        let s = self.norm.normalize(&obs);
        let s2 = self.norm.normalize(&next);
        // Targets with the (inference) target networks.
        let s2_t = matrix(s2, b, d, &self.device);
        let a2 = self.target_actor.forward(s2_t.clone()).tanh();
        let q2 = readback(self.target_critic.forward(Tensor::cat(vec![s2_t, a2], 1)))?;
        let y: Vec<f32> = (0..b)
            .map(|i| rew[i] + self.cfg.gamma * (1.0 - term[i]) * q2[i])
            .collect();
        let dev = &self.ad_device;
        let s_t = matrix(s, b, d, dev);
        let a_t = matrix(act, b, d, dev);
        let y_t = matrix(y, b, 1, dev);
        // Critic.
        let critic = self.critic.take().expect("critic present between updates");
        let q = critic.forward(Tensor::cat(vec![s_t.clone(), a_t], 1));
        let critic_loss = (q - y_t).square().mean();
        let cl = readback(critic_loss.clone())?[0];
        let mut grads = GradientsParams::from_grads(critic_loss.backward(), &critic);
        clip_global_norm(&critic, &mut grads, self.cfg.max_grad_norm);
        let critic = self.critic_optim.step(self.cfg.critic_lr, critic, grads);
        // Actor: ascend Q(s, tanh(μ(s))); only the actor's gradients are applied.
        let actor = self.actor.take().expect("actor present between updates");
        let pa = actor.forward(s_t.clone()).tanh();
        let actor_loss = critic.forward(Tensor::cat(vec![s_t, pa], 1)).mean().neg();
        let al = readback(actor_loss.clone())?[0];
        let mut grads = GradientsParams::from_grads(actor_loss.backward(), &actor);
        clip_global_norm(&actor, &mut grads, self.cfg.max_grad_norm);
        let actor = self.actor_optim.step(self.cfg.actor_lr, actor, grads);
        let tau = self.cfg.tau;
        self.target_actor = polyak(self.target_actor.clone(), &actor.valid(), tau);
        self.target_critic = polyak(self.target_critic.clone(), &critic.valid(), tau);
        self.actor = Some(actor);
        self.critic = Some(critic);
        self.updates += 1;
        Ok((cl, al))
    }

    /// `chunk_steps` batched steps with exploration, each followed by its updates once the
    /// replay holds `warmup_steps` transitions.
    #[allow(clippy::needless_range_loop)]
    pub fn iterate<V: Victim + ?Sized>(
        &mut self,
        victim: &mut V,
    ) -> Result<AdvIterStats, CoreError> {
        let (n, d) = (self.env.num_envs(), self.env.obs_dim());
        let (mut cl, mut al, mut count) = (0.0f32, 0.0f32, 0usize);
        let mut victim_returns = Vec::new();
        for _ in 0..self.cfg.chunk_steps {
            let clean = self.env.obs().to_vec();
            let warm = self.replay.len >= self.cfg.warmup_steps;
            let mut actions = if warm {
                let x = matrix(self.norm.normalize(&clean), n, d, &self.device);
                readback(self.actor().valid().forward(x).tanh())?
            } else {
                (0..n * d)
                    .map(|_| self.explore_rng.random_range(-1.0f32..=1.0))
                    .collect()
            };
            if warm {
                let sigma = self.cfg.noise_sigma;
                for (k, a) in actions.iter_mut().enumerate() {
                    let z: f32 = StandardNormal.sample(&mut self.explore_rng);
                    let e = match self.cfg.noise {
                        Noise::Gaussian => sigma * z,
                        Noise::Ou => {
                            self.ou[k] += -self.cfg.ou_theta * self.ou[k] + sigma * z;
                            self.ou[k]
                        }
                    };
                    *a = (*a + e).clamp(-1.0, 1.0);
                }
            }
            let step = self.env.step(victim, &actions)?;
            let done: Vec<bool> = step
                .terminated
                .iter()
                .zip(&step.truncated)
                .map(|(a, b)| *a || *b)
                .collect();
            self.scaler.observe(&step.reward, &done);
            let now = self.env.obs().to_vec();
            for i in 0..n {
                let rows = i * d..(i + 1) * d;
                let next = step.final_obs[i].as_deref().unwrap_or(&now[rows.clone()]);
                self.replay.push(
                    &clean[rows.clone()],
                    &actions[rows.clone()],
                    step.reward[i],
                    next,
                    step.terminated[i],
                );
                if done[i] {
                    self.ou[rows].fill(0.0);
                }
            }
            self.norm.update(&clean);
            victim_returns.extend(self.env.take_returns());
            if self.replay.len >= self.cfg.warmup_steps.max(self.cfg.batch_size) {
                for _ in 0..self.cfg.updates_per_step {
                    let (c, a) = self.update()?;
                    cl += c;
                    al += a;
                    count += 1;
                }
            }
        }
        let c = count.max(1) as f32;
        Ok(AdvIterStats {
            env_steps: self.env.steps(),
            victim_returns,
            policy_loss: al / c,
            value_loss: cl / c,
            aux: -al / c,
            updates: self.updates,
        })
    }
}
