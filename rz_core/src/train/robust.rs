//! The RobustZero update (paper Algorithm 2): a worst-case batch from D_WC and a random-case
//! batch from D_RC, L̃ and L̂ each the S-MuZero loss plus c3·L_ctr, w1 from L̃_ctr (Eq. 7, 12),
//! L' = L̃ + w1·L̂, then w2 from ‖∇θ L'‖ / ‖θ‖ (Eq. 10, 13) and the step on ∇θ L' + w2·θ for θ and
//! ∇φ L' for φ (the decay never touches φ). Gradients are clipped to the global norm after the
//! decay is added; Adam replaces the paper's plain step.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor};

use crate::config::TrainConfig;
use crate::error::CoreError;
use crate::net::consistency::RobustNet;
use crate::net::grad::{clip_global_norm, grad_norm, param_norm};
use crate::net::loss::{BatchTensors, muzero_loss};
use crate::net::{MuZeroNet, NetSpec};
use crate::replay::{ReplayBuffer, TrainBatch};
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state};
use crate::robust::AdaptiveWeights;
use crate::train::learner::sample_batch;

/// What one RobustZero update measured (logged every interval in `metrics.jsonl`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RobustStats {
    /// L' = L̃ + w1·L̂ (without the decay term).
    pub total: f32,
    /// L̃, the worst-case loss (incl. c3·L̃_ctr); NaN without D_WC.
    pub loss_wc: f32,
    /// L̂, the random-case loss (incl. c3·L̂_ctr); NaN without D_RC.
    pub loss_rc: f32,
    /// L̃_ctr; NaN without D_WC or the consistency term.
    pub ctr_wc: f32,
    /// L̂_ctr; NaN without D_RC or the consistency term.
    pub ctr_rc: f32,
    /// w1 used; NaN with one buffer (nothing to weigh).
    pub w1: f32,
    /// w2 used.
    pub w2: f32,
    /// ‖∇θ L'‖₂ before the decay and clipping.
    pub grad_norm_theta: f32,
    /// ‖θ‖₂.
    pub param_norm_theta: f32,
}

impl RobustStats {
    /// One update's record before anything is measured: the figures a branch may not have
    /// (its buffer, its consistency term, w1 when only one loss is left) are NaN, which the
    /// metrics file writes as null; the rest are filled by every update.
    fn unmeasured() -> Self {
        Self {
            loss_wc: f32::NAN,
            loss_rc: f32::NAN,
            ctr_wc: f32::NAN,
            ctr_rc: f32::NAN,
            w1: f32::NAN,
            ..Self::default()
        }
    }

    /// The mean over several updates.
    pub fn mean(all: &[RobustStats]) -> Option<RobustStats> {
        if all.is_empty() {
            return None;
        }
        let n = all.len() as f32;
        let mut m = RobustStats::default();
        for s in all {
            m.total += s.total / n;
            m.loss_wc += s.loss_wc / n;
            m.loss_rc += s.loss_rc / n;
            m.ctr_wc += s.ctr_wc / n;
            m.ctr_rc += s.ctr_rc / n;
            m.w1 += s.w1 / n;
            m.w2 += s.w2 / n;
            m.grad_norm_theta += s.grad_norm_theta / n;
            m.param_norm_theta += s.param_norm_theta / n;
        }
        Some(m)
    }
}

/// Adds `w2 · θ` to the gradient of every parameter of `theta` (a sub-module of the optimised
/// module); parameters outside it (φ) keep their gradients.
pub fn add_decay<M: Module>(theta: &M, grads: &mut GradientsParams, w2: f32) {
    struct Decay<'a> {
        grads: &'a mut GradientsParams,
        w2: f32,
    }
    impl ModuleVisitor for Decay<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.remove::<D>(param.id) {
                let decay = param.val().inner().mul_scalar(self.w2);
                self.grads.register(param.id, g + decay);
            }
        }
    }
    if w2 != 0.0 {
        theta.visit(&mut Decay { grads, w2 });
    }
}

/// θ, φ, their optimiser and the adaptive weights.
pub struct RobustLearner {
    net: Option<RobustNet>,
    optim: ModuleOptimizer,
    spec: NetSpec,
    device: Device,
    rng: CoreRng,
    weights: AdaptiveWeights,
    updates: u64,
}

fn scalar(t: Tensor<1>) -> Result<f32, CoreError> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| CoreError::Backend(format!("{e:?}")))
        .map(|v| v[0])
}

/// [`scalar`] of an optional term; NaN when the term is absent.
fn scalar_or_nan(t: Option<Tensor<1>>) -> Result<f32, CoreError> {
    t.map_or(Ok(f32::NAN), scalar)
}

impl RobustLearner {
    /// A learner for `net` on an autodiff device. Adam has no weight decay of its own: w2 is
    /// the decay.
    pub fn new(net: RobustNet, spec: NetSpec, device: Device, rng: CoreRng) -> Self {
        Self {
            net: Some(net),
            optim: AdamConfig::new().init(),
            spec,
            device,
            rng,
            weights: AdaptiveWeights::default(),
            updates: 0,
        }
    }

    /// θ and φ.
    pub fn net(&self) -> &RobustNet {
        self.net
            .as_ref()
            .expect("the network is only taken inside update")
    }

    /// Sets the observation normaliser θ's representation reads through (φ reads latents).
    pub fn set_obs_scale(&mut self, scale: Option<crate::norm::ObsScale>) {
        if let Some(n) = self.net.as_mut() {
            n.mu.set_obs_scale(scale);
        }
    }

    /// An inference copy of θ.
    pub fn inference_net(&self) -> MuZeroNet {
        self.net().mu.valid()
    }

    /// Updates taken.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Current adaptive weights.
    pub fn weights(&self) -> AdaptiveWeights {
        self.weights
    }

    /// Sets the adaptive weights (a checkpoint's exact values).
    pub fn set_weights(&mut self, weights: AdaptiveWeights) {
        self.weights = weights;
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

    /// Optimiser state as bytes.
    pub fn optimizer_bytes(&self) -> Result<Bytes, CoreError> {
        self.optim
            .into_bytes()
            .map_err(|e| CoreError::Backend(format!("optimizer state: {e:?}")))
    }

    /// Restores θ, φ, optimiser state, weights and counter.
    pub fn restore(
        &mut self,
        net: RobustNet,
        optim: Bytes,
        weights: AdaptiveWeights,
        updates: u64,
    ) -> Result<(), CoreError> {
        self.optim = self
            .optim
            .clone()
            .from_bytes(optim)
            .map_err(|e| CoreError::Backend(format!("optimizer state: {e:?}")))?;
        self.net = Some(net);
        self.weights = weights;
        self.updates = updates;
        Ok(())
    }

    /// The loss of one buffer's batch: S-MuZero loss + c3·L_ctr; returns (loss, L_ctr).
    fn branch(
        &self,
        net: &RobustNet,
        batch: &TrainBatch,
        cfg: &TrainConfig,
    ) -> (Tensor<1>, Option<Tensor<1>>) {
        let t = BatchTensors::new(batch, &self.device);
        let out = muzero_loss(&net.mu, &self.spec, &t, &cfg.loss);
        if !cfg.robust.uses_consistency() {
            return (out.total, None);
        }
        let clean = if batch.clean_obs.is_empty() {
            &batch.obs
        } else {
            &batch.clean_obs
        };
        let clean = Tensor::<2>::from_data(
            burn::tensor::TensorData::new(clean.clone(), [batch.batch, batch.obs_dim]),
            &self.device,
        );
        let ctr = net.ctr.loss(out.latent0, net.mu.represent(clean));
        (out.total + ctr.clone().mul_scalar(cfg.robust.c3), Some(ctr))
    }

    /// One update; `None` while a buffer the configuration trains on is empty.
    pub fn update(
        &mut self,
        wc: &ReplayBuffer,
        rc: &ReplayBuffer,
        cfg: &TrainConfig,
    ) -> Result<Option<RobustStats>, CoreError> {
        let r = &cfg.robust;
        let batch_wc = if r.uses_wc() {
            match sample_batch(wc, &self.spec, cfg, &mut self.rng) {
                Some(b) => Some(b),
                None => return Ok(None),
            }
        } else {
            None
        };
        let batch_rc = if r.uses_rc() {
            match sample_batch(rc, &self.spec, cfg, &mut self.rng) {
                Some(b) => Some(b),
                None => return Ok(None),
            }
        } else {
            None
        };
        let net = self.net.take().expect("network present between updates");
        let mut stats = RobustStats::unmeasured();
        let wc_part = batch_wc.as_ref().map(|b| self.branch(&net, b, cfg));
        let rc_part = batch_rc.as_ref().map(|b| self.branch(&net, b, cfg));
        let ctr_wc = wc_part
            .as_ref()
            .and_then(|(_, c)| c.clone())
            .map(scalar)
            .transpose()?;
        let w1 = self.weights.next_w1(r, ctr_wc);
        stats.ctr_wc = ctr_wc.unwrap_or(f32::NAN);
        if let Some((_, cr)) = &rc_part {
            stats.ctr_rc = scalar_or_nan(cr.clone())?;
        }
        let total = match (wc_part, rc_part) {
            (Some((lw, _)), Some((lr, _))) => {
                stats.loss_wc = scalar(lw.clone())?;
                stats.loss_rc = scalar(lr.clone())?;
                stats.w1 = w1;
                lw + lr.mul_scalar(w1)
            }
            // One buffer (only-wc / only-rc): nothing is weighed, w1 stays unmeasured.
            (Some((lw, _)), None) => {
                stats.loss_wc = scalar(lw.clone())?;
                lw
            }
            (None, Some((lr, _))) => {
                stats.loss_rc = scalar(lr.clone())?;
                lr
            }
            (None, None) => {
                self.net = Some(net);
                return Err(CoreError::InvalidConfig {
                    field: "robust.ablation",
                    value: "none".into(),
                    reason: "no buffer left to train on",
                });
            }
        };
        stats.total = scalar(total.clone())?;
        let mut grads = GradientsParams::from_grads(total.backward(), &net);
        stats.grad_norm_theta = grad_norm(&net.mu, &grads);
        stats.param_norm_theta = param_norm(&net.mu);
        let w2 = self
            .weights
            .next_w2(r, stats.grad_norm_theta, stats.param_norm_theta);
        stats.w2 = w2;
        add_decay(&net.mu, &mut grads, w2);
        clip_global_norm(&net, &mut grads, cfg.grad_clip_norm);
        self.net = Some(self.optim.step(cfg.learning_rate, net, grads));
        self.updates += 1;
        Ok(Some(stats))
    }
}
