//! The learner of S-MuZero and its perturbed baselines (`smuzero`, `smuzero-worst`,
//! `smuzero-random`): samples unrolled batches from replay and takes Adam steps on the MuZero
//! loss with global-norm gradient clipping and a decoupled weight decay.
//!
//! # Decay: one semantics for every variant
//! Every learner, RobustZero's included ([`crate::train::robust_learner`]), decays θ the same way:
//! decoupled from the gradient, AdamW-style (Loshchilov & Hutter, 2019), after clipping,
//!
//! ```text
//! θ ← (1 − ς·w)·θ − ς·Adam(clip(∇θ L))
//! ```
//!
//! with ς the learning rate and w the decay coefficient ([`decay_decoupled`]). The fraction of
//! θ the decay removes per step is exactly ς·w, whatever the gradients, and every update logs
//! it (`decay_per_step`), so the variants' regularisation can be compared number for number.
//! The baselines' w is the constant `weight_decay`; RobustZero's is its adaptive w2 (Eq. 10),
//! under the `w2` ablation the constant `robust.w2_fixed`. An L2 term added to the gradient
//! instead (Adam's built-in decay, or the paper's w2·θ before clipping) is rescaled by Adam's
//! per-element normaliser: its effect then depends on the gradients' size, which is what made
//! the old coupled baselines (L2 1e-4) and RobustZero (w2 ≈ 1e-7) incomparable.

use burn::module::{Module, ModuleMapper, Param};
use burn::optim::{AdamConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor};
use rand::RngExt;

use crate::config::{TrainConfig, ValueBootstrap};
use crate::error::CoreError;
use crate::net::grad::{clip_global_norm, param_norm};
use crate::net::loss::{BatchTensors, muzero_loss};
use crate::net::smooth::batch_penalty;
use crate::net::{MuZeroNet, NetSpec};
use crate::replay::{BatchShape, ReplayBuffer, TrainBatch};
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state};
use crate::train::target::{TargetNet, complete_bootstrap};

/// Loss parts and gradient norm of one update (as logged in `metrics.jsonl`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct UpdateStats {
    /// Weighted total loss.
    pub total: f32,
    /// Value cross-entropy (summed over unroll steps).
    pub value: f32,
    /// Reward cross-entropy.
    pub reward: f32,
    /// Policy cross-entropy.
    pub policy: f32,
    /// Mean policy entropy.
    pub entropy: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
    /// ‖θ‖₂ before the step.
    pub param_norm: f32,
    /// The effective decay of the step: the fraction ς·w of θ the decoupled decay removed
    /// (`learning_rate · weight_decay`; see the module docs).
    pub decay_per_step: f32,
    /// Temporal consistency Σ_k −cos ([`crate::net::loss`]); omitted from metrics lines while
    /// the term is off (`loss.temporal_weight` 0), where it is 0.
    #[serde(skip_serializing_if = "crate::skip::is_default")]
    pub temporal: f32,
    /// κ·L_SA, the smoothness regulariser's weighted term ([`crate::net::smooth`]); omitted
    /// from metrics lines while it is off (`robust.sa_weight` 0).
    #[serde(skip_serializing_if = "crate::skip::is_default")]
    pub smooth: f32,
}

impl UpdateStats {
    /// The mean of several updates' statistics.
    pub fn mean(all: &[UpdateStats]) -> Option<UpdateStats> {
        if all.is_empty() {
            return None;
        }
        let n = all.len() as f32;
        let mut m = UpdateStats::default();
        for s in all {
            m.total += s.total / n;
            m.value += s.value / n;
            m.reward += s.reward / n;
            m.policy += s.policy / n;
            m.entropy += s.entropy / n;
            m.grad_norm += s.grad_norm / n;
            m.param_norm += s.param_norm / n;
            m.decay_per_step += s.decay_per_step / n;
            m.temporal += s.temporal / n;
            m.smooth += s.smooth / n;
        }
        Some(m)
    }
}

/// Decoupled weight decay (see the module docs): every float parameter of `theta` multiplied
/// by 1 − ς·w, outside the optimiser, so neither Adam's normaliser nor gradient clipping
/// rescales it. Apply it to θ alone (never to RobustZero's φ) right before the optimiser step;
/// the gradients, taken at the old θ, still match the parameters by id. Returns the decayed
/// module and ς·w, the fraction of θ removed (0 and `theta` unchanged when ς·w is 0).
pub fn decay_decoupled<M: Module>(theta: M, learning_rate: f64, w: f32) -> (M, f32) {
    struct Shrink(f32);
    impl ModuleMapper for Shrink {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let factor = self.0;
            param.map(|t| {
                // A fresh leaf with the parameter's autodiff settings, like the optimiser's own.
                let require_grad = t.is_require_grad();
                let strategy = t.gradient_checkpointing_strategy();
                let mut out = Tensor::from_inner(t.inner().mul_scalar(factor));
                if let Some(strategy) = strategy {
                    out = out.with_gradient_checkpointing_strategy(strategy);
                }
                if require_grad {
                    out.require_grad()
                } else {
                    out
                }
            })
        }
    }
    let per_step = (learning_rate * f64::from(w)) as f32;
    if per_step == 0.0 {
        return (theta, 0.0);
    }
    (theta.map(&mut Shrink(1.0 - per_step)), per_step)
}

/// The gradients of the MuZero loss (the mean over `batch`'s rows) at `net`, and the loss
/// parts [total, value, reward, policy, entropy, temporal, smooth], with the rows split over `threads` threads
/// (at most one per row). Each thread takes a contiguous chunk on its own fork of `net` (its
/// own autodiff graph; parameter ids are kept), its mean loss weighted by the chunk's share of
/// the rows, and the chunks' gradients are summed by burn's `GradientsAccumulator`: the
/// unsplit gradient up to float summation order. One thread computes exactly the unsplit loss.
pub fn batch_grads(
    net: &MuZeroNet,
    spec: &NetSpec,
    batch: &TrainBatch,
    cfg: &TrainConfig,
    device: &Device,
    threads: usize,
) -> Result<(GradientsParams, Vec<f32>), CoreError> {
    let n = batch.batch;
    let threads = threads.clamp(1, n.max(1));
    if threads == 1 {
        return chunk_grads(net, spec, batch, cfg, device, None);
    }
    let parts: Vec<TrainBatch> = (0..threads)
        .map(|i| batch.rows(i * n / threads..(i + 1) * n / threads))
        .collect();
    let share = |p: &TrainBatch| Some(p.batch as f32 / n as f32);
    let results = std::thread::scope(|s| {
        let handles: Vec<_> = parts[1..]
            .iter()
            .map(|p| {
                let fork = net.clone().fork(device);
                s.spawn(move || chunk_grads(&fork, spec, p, cfg, device, share(p)))
            })
            .collect();
        let mut all = vec![chunk_grads(
            net,
            spec,
            &parts[0],
            cfg,
            device,
            share(&parts[0]),
        )];
        for h in handles {
            let panicked = || Err(CoreError::Backend("learner thread panicked".into()));
            all.push(h.join().unwrap_or_else(|_| panicked()));
        }
        all
    });
    let mut acc = GradientsAccumulator::<MuZeroNet>::new();
    let mut sum = vec![0.0f32; 7];
    for r in results {
        let (g, v) = r?;
        acc.accumulate(net, g);
        sum.iter_mut().zip(v).for_each(|(s, x)| *s += x);
    }
    Ok((acc.grads(), sum))
}

/// One chunk's gradients and loss parts, both scaled by `weight` when given.
fn chunk_grads(
    net: &MuZeroNet,
    spec: &NetSpec,
    batch: &TrainBatch,
    cfg: &TrainConfig,
    device: &Device,
    weight: Option<f32>,
) -> Result<(GradientsParams, Vec<f32>), CoreError> {
    let tensors = BatchTensors::new(batch, device);
    let out = muzero_loss(net, spec, &tensors, &cfg.loss);
    let smooth = batch_penalty(net, device, batch, &out.latent0, &cfg.robust)?;
    let zero = || Tensor::<1>::zeros([1], device);
    let total = match &smooth {
        Some(s) => out.total + s.clone(),
        None => out.total,
    };
    let parts = [
        total.clone(),
        out.value,
        out.reward,
        out.policy,
        out.entropy,
        out.temporal,
        smooth.unwrap_or_else(zero),
    ];
    let mut parts = Tensor::cat(parts.to_vec(), 0);
    let mut total = total;
    if let Some(w) = weight {
        parts = parts.mul_scalar(w);
        total = total.mul_scalar(w);
    }
    let grads = GradientsParams::from_grads(total.backward(), net);
    let v = parts
        .into_data()
        .try_into_vec::<f32>()
        .map_err(|e| CoreError::Backend(format!("{e:?}")))?;
    Ok((grads, v))
}

/// Samples an unrolled batch of `cfg.batch_size` positions from `buffer` for `spec`'s network;
/// `None` while the buffer is empty. With the smoothness regulariser on, `rng` then draws the
/// rows' PGD starts (`sa_start`).
pub fn sample_batch(
    buffer: &ReplayBuffer,
    spec: &NetSpec,
    cfg: &TrainConfig,
    rng: &mut CoreRng,
) -> Option<TrainBatch> {
    let shape = BatchShape {
        obs_dim: spec.obs_dim,
        unroll: cfg.unroll_steps,
        k: cfg.search.num_sampled_actions as usize,
        td_steps: cfg.td_steps,
        discount: cfg.search.discount,
        next_obs: cfg.loss.temporal_weight > 0.0,
        net_bootstrap: cfg.value_bootstrap == ValueBootstrap::TargetNet,
    };
    let mut batch = buffer.sample(
        cfg.batch_size,
        shape,
        &spec.action_space,
        spec.config.value_support(),
        spec.config.reward_support(),
        rng,
    )?;
    if cfg.robust.sa_weight > 0.0 {
        batch.sa_start = (0..batch.obs.len())
            .map(|_| rng.random_range(-1.0f32..=1.0))
            .collect();
    }
    Some(batch)
}

/// Network, optimiser and sampling state of the learner.
pub struct Learner {
    net: Option<MuZeroNet>,
    optim: ModuleOptimizer,
    spec: NetSpec,
    device: Device,
    rng: CoreRng,
    updates: u64,
    /// The value target network (`value_bootstrap = "target-net"`), made at the first update.
    target: Option<TargetNet>,
}

impl Learner {
    /// A learner for `net` (on an autodiff device): Adam without a decay of its own. The decay
    /// is decoupled and read from the config of every [`Self::update`] (`weight_decay`, see
    /// the module docs), so `_cfg` configures nothing here.
    pub fn new(
        net: MuZeroNet,
        spec: NetSpec,
        device: Device,
        _cfg: &TrainConfig,
        rng: CoreRng,
    ) -> Self {
        Self {
            net: Some(net),
            optim: AdamConfig::new().init(),
            spec,
            device,
            rng,
            updates: 0,
            target: None,
        }
    }

    /// The training network.
    pub fn net(&self) -> &MuZeroNet {
        self.net
            .as_ref()
            .expect("the network is only taken inside update")
    }

    /// Sets the observation normaliser θ's representation reads through.
    pub fn set_obs_scale(&mut self, scale: Option<crate::norm::ObsScale>) {
        if let Some(t) = self.target.as_mut() {
            t.set_obs_scale(scale.clone());
        }
        if let Some(n) = self.net.as_mut() {
            n.set_obs_scale(scale);
        }
    }

    /// An inference copy (no autodiff) of the current weights.
    pub fn inference_net(&self) -> MuZeroNet {
        self.net().valid()
    }

    /// The optimiser state serialised (burnpack bytes), for checkpoints.
    pub fn optimizer_bytes(&self) -> Result<Bytes, CoreError> {
        self.optim
            .into_bytes()
            .map_err(|e| CoreError::Backend(format!("optimizer state: {e:?}")))
    }

    /// Replaces network, optimiser state (bytes from [`Self::optimizer_bytes`]) and update
    /// counter (resume).
    pub fn restore(&mut self, net: MuZeroNet, optim: Bytes, updates: u64) -> Result<(), CoreError> {
        self.optim = self
            .optim
            .clone()
            .from_bytes(optim)
            .map_err(|e| CoreError::Backend(format!("optimizer state: {e:?}")))?;
        self.net = Some(net);
        self.updates = updates;
        self.target = None;
        Ok(())
    }

    /// Updates taken so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The replay-sampling stream's state (checkpoints).
    pub fn rng_state(&self) -> Result<RngState, CoreError> {
        rng_state(&self.rng)
    }

    /// Continues the replay-sampling stream from a saved state.
    pub fn set_rng_state(&mut self, state: RngState) -> Result<(), CoreError> {
        self.rng = rng_from_state(state)?;
        Ok(())
    }

    /// One step on a fresh batch (clipped Adam plus the decoupled decay `cfg.weight_decay`);
    /// `None` while replay is empty.
    pub fn update(
        &mut self,
        buffer: &ReplayBuffer,
        cfg: &TrainConfig,
    ) -> Result<Option<UpdateStats>, CoreError> {
        let Some(mut batch) = sample_batch(buffer, &self.spec, cfg, &mut self.rng) else {
            return Ok(None);
        };
        let counts = (self.updates, cfg.target_net_interval);
        let theta = self.net.as_ref().expect("network present between updates");
        let (spec, device) = (&self.spec, &self.device);
        complete_bootstrap(&mut self.target, theta, spec, device, counts, &mut batch)?;
        let net = self.net.take().expect("network present between updates");
        let threads = cfg.learner_threads;
        let grads = batch_grads(&net, &self.spec, &batch, cfg, &self.device, threads);
        let (mut grads, v) = match grads {
            Ok(g) => g,
            Err(e) => {
                self.net = Some(net);
                return Err(e);
            }
        };
        let grad_norm = clip_global_norm(&net, &mut grads, cfg.grad_clip_norm);
        let param_norm = param_norm(&net);
        let lr = cfg.learning_rate_at(self.updates);
        let (net, decay_per_step) = decay_decoupled(net, lr, cfg.weight_decay);
        self.net = Some(self.optim.step(lr, net, grads));
        self.updates += 1;
        Ok(Some(UpdateStats {
            total: v[0],
            value: v[1],
            reward: v[2],
            policy: v[3],
            entropy: v[4],
            grad_norm,
            param_norm,
            decay_per_step,
            temporal: v[5],
            smooth: v[6],
        }))
    }

    /// The update count at which θ was last copied into the value target network; `None`
    /// without one (`value_bootstrap = "search"`, or no update yet).
    pub fn target_copied_at(&self) -> Option<u64> {
        self.target.as_ref().map(TargetNet::copied_at)
    }

    /// The value target network's weights and the update count they were copied at (`None`
    /// until the first update of a `target-net` run), for checkpoints.
    pub fn target(&self) -> Option<(&MuZeroNet, u64)> {
        self.target.as_ref().map(|t| (t.net(), t.copied_at()))
    }

    /// Puts back a saved target (`net` an inference copy, copied at update `copied_at`); call
    /// it after [`Self::restore`], which drops the target.
    pub fn restore_target(&mut self, net: MuZeroNet, copied_at: u64) {
        let (spec, device) = (self.spec.clone(), &self.device);
        let target = TargetNet::restored(net, self.net(), spec, device, copied_at);
        self.target = Some(target);
    }

    /// Number of float parameters.
    pub fn num_params(&self) -> usize {
        self.net().num_params()
    }
}
