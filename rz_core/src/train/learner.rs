//! The learner: samples unrolled batches from replay and takes Adam steps on the MuZero loss
//! with global-norm gradient clipping.

use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor};

use crate::config::TrainConfig;
use crate::error::CoreError;
use crate::net::grad::clip_global_norm;
use crate::net::loss::{BatchTensors, muzero_loss};
use crate::net::{MuZeroNet, NetSpec};
use crate::replay::{BatchShape, ReplayBuffer, TrainBatch};
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state};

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
        }
        Some(m)
    }
}

/// Samples an unrolled batch of `cfg.batch_size` positions from `buffer` for `spec`'s network;
/// `None` while the buffer is empty.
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
    };
    buffer.sample(
        cfg.batch_size,
        shape,
        &spec.action_space,
        spec.config.value_support(),
        spec.config.reward_support(),
        rng,
    )
}

/// Network, optimiser and sampling state of the learner.
pub struct Learner {
    net: Option<MuZeroNet>,
    optim: ModuleOptimizer,
    spec: NetSpec,
    device: Device,
    rng: CoreRng,
    updates: u64,
}

impl Learner {
    /// A learner for `net` (on an autodiff device) with Adam as configured.
    pub fn new(
        net: MuZeroNet,
        spec: NetSpec,
        device: Device,
        cfg: &TrainConfig,
        rng: CoreRng,
    ) -> Self {
        let mut adam = AdamConfig::new();
        if cfg.weight_decay > 0.0 {
            adam = adam.with_weight_decay(Some(WeightDecayConfig::new(cfg.weight_decay)));
        }
        Self {
            net: Some(net),
            optim: adam.init(),
            spec,
            device,
            rng,
            updates: 0,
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

    /// One Adam step on a fresh batch; `None` while replay is empty.
    pub fn update(
        &mut self,
        buffer: &ReplayBuffer,
        cfg: &TrainConfig,
    ) -> Result<Option<UpdateStats>, CoreError> {
        let Some(batch) = sample_batch(buffer, &self.spec, cfg, &mut self.rng) else {
            return Ok(None);
        };
        let tensors = BatchTensors::new(&batch, &self.device);
        let net = self.net.take().expect("network present between updates");
        let out = muzero_loss(&net, &self.spec, &tensors, &cfg.loss);
        let parts = Tensor::cat(
            vec![
                out.total.clone(),
                out.value,
                out.reward,
                out.policy,
                out.entropy,
            ],
            0,
        );
        let mut grads = GradientsParams::from_grads(out.total.backward(), &net);
        let grad_norm = clip_global_norm(&net, &mut grads, cfg.grad_clip_norm);
        self.net = Some(self.optim.step(cfg.learning_rate, net, grads));
        self.updates += 1;
        let v = parts
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| CoreError::Backend(format!("{e:?}")))?;
        Ok(Some(UpdateStats {
            total: v[0],
            value: v[1],
            reward: v[2],
            policy: v[3],
            entropy: v[4],
            grad_norm,
        }))
    }

    /// Number of float parameters.
    pub fn num_params(&self) -> usize {
        self.net().num_params()
    }
}
