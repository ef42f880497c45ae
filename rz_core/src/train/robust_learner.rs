//! The RobustZero update (paper Algorithm 2), on a worst-case batch B̃ from D_WC and a
//! random-case batch B̂ from D_RC:
//!
//! ```text
//! L̃ = S-MuZero loss on B̃ (perturbed õ into h) + c3·L̃_ctr,   L̃_ctr = −cos(P2(P1(h(õ))), sg(P1(h(o))))   (Eq. 2, 3)
//! L̂ = S-MuZero loss on B̂ (perturbed ô into h) + c3·L̂_ctr,   L̂_ctr likewise on B̂                    (Eq. 2, 4)
//! w1 = 0.1·w1' + 0.9·2·sg(1/(1 + exp(λ1(L̃_ctr + 1))))                                                (Eq. 7, 12)
//! L' = L̃ + w1·L̂                                                                                     (Eq. 6 without the decay)
//! w2 = 0.1·w2' + 0.9·sg(λ2·‖∇θ L'‖₂/‖θ‖₂)                                                             (Eq. 10, 13)
//! θ ← (1 − ς·w2)·θ − ς·Adam(clip(∇θ L')),   φ ← φ − ς·Adam(clip(∇φ L'))
//! ```
//!
//! o is the clean observation recorded with õ (ô); the consistency target sg(P1(h(o))) gets
//! no gradient. The paper's step θ ← θ − ς(∇θ L' + w2·θ) is plain gradient descent; with Adam
//! in its place, a w2·θ added to the gradient is rescaled by Adam's normaliser and vanishes
//! (with the released λ2, w2 ≈ 1e-7 is ~1e-5 of a gradient element). So w2 decays θ
//! decoupled instead, after clipping, exactly as the baselines' `weight_decay` does
//! ([`crate::train::learner`]): the decay part of the paper's step, ς·w2·θ, is kept as it is,
//! Adam replaces the gradient part; and λ2's default is rescaled so that w2 is a decay of the
//! baselines' size (see [`crate::robust::RobustConfig::lambda2`]). The decay never touches φ. A position without a clean observation is an error online and
//! is counted offline (its target is then the perturbed observation; see
//! [`RobustStats::ctr_clean_missing`]).

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor};

use crate::config::TrainConfig;
use crate::error::CoreError;
use crate::net::RobustNet;
use crate::net::grad::{clip_global_norm, grad_norm, param_norm};
use crate::net::loss::{BatchTensors, muzero_loss};
use crate::net::smooth::batch_penalty;
use crate::net::{MuZeroNet, NetSpec};
use crate::replay::{ReplayBuffer, TrainBatch};
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state};
use crate::robust::{AdaptiveWeights, CtrWindow};
use crate::train::learner::{decay_decoupled, sample_batch};
use crate::train::target::{TargetNet, complete_bootstrap};

/// What one RobustZero update measured (logged every interval in `metrics.jsonl`, as the
/// mean over the interval's updates unless a field says otherwise).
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
    /// What Eq. 7 read for L̃_ctr: L̃_ctr itself, or its window-normalised value under
    /// `robust.w1_ctr_window`; NaN when w1 is not derived from it.
    pub w1_input: f32,
    /// w1 used; NaN with one buffer (nothing to weigh).
    pub w1: f32,
    /// The smallest w1 of the updates a metrics line covers (one update: its w1).
    pub w1_min: f32,
    /// The largest w1 of the updates a metrics line covers.
    pub w1_max: f32,
    /// The w1 of the last update a metrics line covers (the checkpoint's w1).
    pub w1_last: f32,
    /// w2 used: the decoupled decay coefficient of θ.
    pub w2: f32,
    /// The effective decay of the step: the fraction ς·w2 of θ removed (comparable with the
    /// baselines' `loss.decay_per_step`).
    pub decay_per_step: f32,
    /// ‖∇θ L'‖₂ before clipping.
    pub grad_norm_theta: f32,
    /// ‖θ‖₂ before the step.
    pub param_norm_theta: f32,
    /// Positions of the consistency term whose episode stored no clean observation, so that
    /// the perturbed one stood in for the target (offline data only; online it is an error),
    /// summed over the updates a metrics line covers.
    pub ctr_clean_missing: u64,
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
            w1_input: f32::NAN,
            w1: f32::NAN,
            w1_min: f32::NAN,
            w1_max: f32::NAN,
            w1_last: f32::NAN,
            ..Self::default()
        }
    }

    /// The mean over several updates (`w1_min`, `w1_max`, `w1_last` and `ctr_clean_missing`
    /// as their names say).
    pub fn mean(all: &[RobustStats]) -> Option<RobustStats> {
        let last = all.last()?;
        let n = all.len() as f32;
        let mut m = RobustStats {
            w1_min: f32::NAN,
            w1_max: f32::NAN,
            w1_last: last.w1_last,
            ..RobustStats::default()
        };
        for s in all {
            m.total += s.total / n;
            m.loss_wc += s.loss_wc / n;
            m.loss_rc += s.loss_rc / n;
            m.ctr_wc += s.ctr_wc / n;
            m.ctr_rc += s.ctr_rc / n;
            m.w1_input += s.w1_input / n;
            m.w1 += s.w1 / n;
            // f32::min/max skip NaN: the range of the measured w1, NaN when none is.
            m.w1_min = m.w1_min.min(s.w1_min);
            m.w1_max = m.w1_max.max(s.w1_max);
            m.w2 += s.w2 / n;
            m.decay_per_step += s.decay_per_step / n;
            m.grad_norm_theta += s.grad_norm_theta / n;
            m.param_norm_theta += s.param_norm_theta / n;
            m.ctr_clean_missing += s.ctr_clean_missing;
        }
        Some(m)
    }
}

/// One buffer's part of L': its loss (S-MuZero loss + c3·L_ctr) and L_ctr.
struct Branch {
    loss: Tensor<1>,
    ctr: Option<Tensor<1>>,
    /// Positions whose consistency target had to be the perturbed observation.
    clean_missing: usize,
}

/// θ, φ, their optimiser and the adaptive weights.
pub struct RobustLearner {
    net: Option<RobustNet>,
    optim: ModuleOptimizer,
    spec: NetSpec,
    device: Device,
    rng: CoreRng,
    weights: AdaptiveWeights,
    ctr_window: CtrWindow,
    updates: u64,
    /// θ's value target network (`value_bootstrap = "target-net"`), made at the first update.
    target: Option<TargetNet>,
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
    /// the decay, decoupled (see the module docs).
    pub fn new(net: RobustNet, spec: NetSpec, device: Device, rng: CoreRng) -> Self {
        Self {
            net: Some(net),
            optim: AdamConfig::new().init(),
            spec,
            device,
            rng,
            weights: AdaptiveWeights::default(),
            ctr_window: CtrWindow::default(),
            updates: 0,
            target: None,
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
        if let Some(t) = self.target.as_mut() {
            t.set_obs_scale(scale.clone());
        }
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
        let target = TargetNet::restored(net, &self.net().mu, spec, device, copied_at);
        self.target = Some(target);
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
        self.target = None;
        Ok(())
    }

    /// One buffer's part of L' (Eq. 3 or 4): the S-MuZero loss of `batch`, whose perturbed
    /// observations feed h (with the smoothness regulariser κ·L_SA when `robust.sa_weight` > 0,
    /// as for every learner), plus c3·L_ctr with the clean observations as the target. A
    /// position without a clean observation is an error online (`buffer` names where it was
    /// sampled) and counted offline.
    fn branch(
        &self,
        net: &RobustNet,
        batch: &TrainBatch,
        cfg: &TrainConfig,
        buffer: &'static str,
    ) -> Result<Branch, CoreError> {
        let t = BatchTensors::new(batch, &self.device);
        let mut out = muzero_loss(&net.mu, &self.spec, &t, &cfg.loss);
        if let Some(sa) = batch_penalty(&net.mu, &self.device, batch, &out.latent0, &cfg.robust)? {
            out.total = out.total + sa;
        }
        if !cfg.robust.uses_consistency() {
            return Ok(Branch {
                loss: out.total,
                ctr: None,
                clean_missing: 0,
            });
        }
        // Online with ε = 0 nothing is recorded, and the observation is the clean one.
        let online = cfg.offline.is_none();
        if batch.clean_missing > 0 && online && cfg.robust.eps > 0.0 {
            return Err(CoreError::MissingCleanObservations {
                buffer,
                missing: batch.clean_missing,
                batch: batch.batch,
            });
        }
        let clean = Tensor::<2>::from_data(
            burn::tensor::TensorData::new(batch.clean_obs.clone(), [batch.batch, batch.obs_dim]),
            &self.device,
        );
        let ctr = net.ctr.loss(out.latent0, net.mu.represent(clean));
        Ok(Branch {
            loss: out.total + ctr.clone().mul_scalar(cfg.robust.c3),
            ctr: Some(ctr),
            clean_missing: if online { 0 } else { batch.clean_missing },
        })
    }

    /// L' = L̃ + w1·L̂ (Eq. 6 without the decay) from the branches present, with w1 from
    /// L̃_ctr (Eq. 7, 12); fills the losses, L_ctr and w1 of `stats`.
    fn combine(
        &mut self,
        wc: Option<Branch>,
        rc: Option<Branch>,
        cfg: &TrainConfig,
        stats: &mut RobustStats,
    ) -> Result<Tensor<1>, CoreError> {
        let r = &cfg.robust;
        let ctr_wc = wc
            .as_ref()
            .and_then(|b| b.ctr.clone())
            .map(scalar)
            .transpose()?;
        let w1_input = ctr_wc.map(|l| self.ctr_window.input(r.w1_ctr_window, l));
        let w1 = self.weights.next_w1(r, w1_input);
        stats.ctr_wc = ctr_wc.unwrap_or(f32::NAN);
        for b in [&wc, &rc].into_iter().flatten() {
            stats.ctr_clean_missing += b.clean_missing as u64;
        }
        if let Some(b) = &rc {
            stats.ctr_rc = scalar_or_nan(b.ctr.clone())?;
        }
        match (wc, rc) {
            (Some(lw), Some(lr)) => {
                stats.loss_wc = scalar(lw.loss.clone())?;
                stats.loss_rc = scalar(lr.loss.clone())?;
                stats.w1_input = w1_input.unwrap_or(f32::NAN);
                (stats.w1, stats.w1_min, stats.w1_max, stats.w1_last) = (w1, w1, w1, w1);
                Ok(lw.loss + lr.loss.mul_scalar(w1))
            }
            // One buffer (only-wc / only-rc): nothing is weighed, w1 stays unmeasured.
            (Some(lw), None) => {
                stats.loss_wc = scalar(lw.loss.clone())?;
                Ok(lw.loss)
            }
            (None, Some(lr)) => {
                stats.loss_rc = scalar(lr.loss.clone())?;
                Ok(lr.loss)
            }
            (None, None) => Err(CoreError::InvalidConfig {
                field: "robust.ablation",
                value: "none".into(),
                reason: "no buffer left to train on",
            }),
        }
    }

    /// One update (see the module docs): D_WC then D_RC sampled, L' and its gradients, w2,
    /// clipping, the decoupled decay of θ and the Adam step; `None` while a buffer the
    /// configuration trains on is empty.
    pub fn update(
        &mut self,
        wc: &ReplayBuffer,
        rc: &ReplayBuffer,
        cfg: &TrainConfig,
    ) -> Result<Option<RobustStats>, CoreError> {
        let r = &cfg.robust;
        let mut batches = [None, None];
        for (slot, (used, buffer)) in batches
            .iter_mut()
            .zip([(r.uses_wc(), wc), (r.uses_rc(), rc)])
        {
            if used {
                let Some(mut b) = sample_batch(buffer, &self.spec, cfg, &mut self.rng) else {
                    return Ok(None);
                };
                let theta = &self
                    .net
                    .as_ref()
                    .expect("network present between updates")
                    .mu;
                let counts = (self.updates, cfg.target_net_interval);
                let (spec, device) = (&self.spec, &self.device);
                complete_bootstrap(&mut self.target, theta, spec, device, counts, &mut b)?;
                *slot = Some(b);
            }
        }
        let net = self.net.take().expect("network present between updates");
        let mut stats = RobustStats::unmeasured();
        let batches = batches.each_ref().map(Option::as_ref);
        let total = match self.loss(&net, batches, cfg, &mut stats) {
            Ok(t) => t,
            Err(e) => {
                self.net = Some(net);
                return Err(e);
            }
        };
        stats.total = scalar(total.clone())?;
        let mut grads = GradientsParams::from_grads(total.backward(), &net);
        stats.grad_norm_theta = grad_norm(&net.mu, &grads);
        stats.param_norm_theta = param_norm(&net.mu);
        stats.w2 = self
            .weights
            .next_w2(r, stats.grad_norm_theta, stats.param_norm_theta);
        clip_global_norm(&net, &mut grads, cfg.grad_clip_norm);
        // The decoupled decay, on θ only (φ is never decayed), then Adam on θ and φ.
        let RobustNet { mu, ctr } = net;
        let lr = cfg.learning_rate_at(self.updates);
        let (mu, decay_per_step) = decay_decoupled(mu, lr, stats.w2);
        stats.decay_per_step = decay_per_step;
        let net = RobustNet { mu, ctr };
        self.net = Some(self.optim.step(lr, net, grads));
        self.updates += 1;
        Ok(Some(stats))
    }

    /// L' of the worst-case and random-case batches present (see [`Self::combine`]).
    fn loss(
        &mut self,
        net: &RobustNet,
        [wc, rc]: [Option<&TrainBatch>; 2],
        cfg: &TrainConfig,
        stats: &mut RobustStats,
    ) -> Result<Tensor<1>, CoreError> {
        let wc = wc.map(|b| self.branch(net, b, cfg, "D_WC")).transpose()?;
        let rc = rc.map(|b| self.branch(net, b, cfg, "D_RC")).transpose()?;
        self.combine(wc, rc, cfg, stats)
    }
}

#[cfg(test)]
mod tests {
    //! One update on buffers holding a single one-step episode each, so every sampled
    //! position is that step and each figure of the update can be recomputed from the
    //! episodes' observations: which observations feed which term, c3, w1 mixing, and a decay
    //! that is decoupled and touches θ only.

    use std::collections::HashMap;

    use burn::module::ParamId;
    use burn::tensor::TensorData;

    use super::*;
    use crate::config::{OfflineConfig, TrainConfig};
    use crate::env::EnvKind;
    use crate::net::consistency::Consistency;
    use crate::replay::Episode;
    use crate::rng::stream;
    use crate::robust::{Ablation, w1_raw};

    const O_WC: [f32; 3] = [0.4, -0.3, 0.2];
    const SEEN_WC: [f32; 3] = [0.6, -0.1, 0.0];
    const O_RC: [f32; 3] = [-0.5, 0.1, 0.3];
    const SEEN_RC: [f32; 3] = [-0.45, 0.05, 0.38];
    const B: usize = 4;

    fn spec() -> NetSpec {
        NetSpec::tiny(3, 2)
    }

    fn cfg() -> TrainConfig {
        let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 0, 1000);
        cfg.batch_size = B;
        cfg.unroll_steps = 1;
        cfg.td_steps = 1;
        cfg.learning_rate = 1e-2;
        cfg.robust.eps = 0.2;
        cfg.robust.c3 = 0.7;
        cfg.robust.lambda1 = 1.5;
        cfg
    }

    /// A terminated one-step episode seen as `seen`, clean `clean` (absent: not recorded).
    /// The random-case buffers (their `seen` is `SEEN_RC`) get other targets, so that L̃ and
    /// L̂ differ and a swapped weight shows.
    fn buffer(seen: [f32; 3], clean: Option<[f32; 3]>) -> ReplayBuffer {
        let rc = seen == SEEN_RC;
        let mut b = ReplayBuffer::new(100);
        b.push(Episode {
            obs: seen.to_vec(),
            clean_obs: clean.map(|c| c.to_vec()),
            act_d: vec![1],
            rewards: vec![if rc { -2.0 } else { 1.0 }],
            root_values: vec![0.5],
            child_d: vec![0, 1],
            child_policy: if rc { vec![0.05, 0.95] } else { vec![0.6, 0.4] },
            terminated: true,
            ..Episode::default()
        });
        b
    }

    fn device() -> Device {
        Device::flex().autodiff()
    }

    /// Seeded under the backend's init lock: the checks below hold for almost every
    /// initialisation, but a tiny φ can be born dead, and without the lock another test's
    /// draws would pick this one's weights.
    fn fresh_net(device: &Device) -> RobustNet {
        let s = spec();
        crate::net::backend::seeded_module(device, 5, || RobustNet {
            mu: MuZeroNet::new(&s, device),
            ctr: Consistency::new(6, 5, 4, device),
        })
    }

    fn learner(net: RobustNet, device: &Device) -> RobustLearner {
        RobustLearner::new(net, spec(), device.clone(), stream(4, 0, 0))
    }

    /// `B` copies of one observation.
    fn rows(o: [f32; 3], device: &Device) -> Tensor<2> {
        let v: Vec<f32> = (0..B).flat_map(|_| o).collect();
        Tensor::from_data(TensorData::new(v, [B, 3]), device)
    }

    /// The S-MuZero loss of the buffer's batch and −cos(P2(P1(h(seen))), sg(P1(h(target)))),
    /// recomputed outside the learner from the observations themselves.
    fn expected(
        net: &RobustNet,
        buf: &ReplayBuffer,
        seen: [f32; 3],
        target: [f32; 3],
    ) -> (f32, f32) {
        let (d, cfg) = (device(), cfg());
        let batch = sample_batch(buf, &spec(), &cfg, &mut stream(9, 9, 9)).expect("batch");
        let seen_rows: Vec<f32> = (0..B).flat_map(|_| seen).collect();
        assert_eq!(batch.obs, seen_rows, "the batch holds what the agent saw");
        let mu = muzero_loss(&net.mu, &spec(), &BatchTensors::new(&batch, &d), &cfg.loss).total;
        let ctr = net.ctr.loss(
            net.mu.represent(rows(seen, &d)),
            net.mu.represent(rows(target, &d)),
        );
        (scalar(mu).expect("mu"), scalar(ctr).expect("ctr"))
    }

    fn near(got: f32, want: f32, what: &str) {
        assert!(
            (got - want).abs() <= 1e-5 * want.abs().max(1.0),
            "{what}: got {got}, want {want}"
        );
    }

    #[test]
    fn one_update_combines_the_terms_as_eqs_3_4_6_7() {
        let d = device();
        let net = fresh_net(&d);
        let (wc, rc) = (buffer(SEEN_WC, Some(O_WC)), buffer(SEEN_RC, Some(O_RC)));
        // Recomputed before the update changes the weights.
        let (mu_wc, ctr_wc) = expected(&net, &wc, SEEN_WC, O_WC);
        let (mu_rc, ctr_rc) = expected(&net, &rc, SEEN_RC, O_RC);
        // The swapped wiring gives other numbers, so the checks below can tell them apart.
        let (_, ctr_swapped) = expected(&net, &wc, SEEN_WC, SEEN_WC);
        assert!((ctr_swapped - ctr_wc).abs() > 1e-4 && (ctr_rc - ctr_wc).abs() > 1e-4);
        let cfg = cfg();
        let s = learner(net, &d)
            .update(&wc, &rc, &cfg)
            .expect("update")
            .expect("stats");
        // L̃_ctr from the perturbed worst-case observations against their clean ones.
        near(s.ctr_wc, ctr_wc, "L̃_ctr");
        near(s.ctr_rc, ctr_rc, "L̂_ctr");
        // Eq. 3 and 4: L = S-MuZero loss on the perturbed batch + c3·L_ctr (c3 = 0.7).
        near(s.loss_wc, mu_wc + 0.7 * ctr_wc, "L̃");
        near(s.loss_rc, mu_rc + 0.7 * ctr_rc, "L̂");
        // Eq. 7 and 12 from w1 = 0: 0.9·2/(1 + exp(1.5·(L̃_ctr + 1))).
        let w1 = 0.9 * 2.0 / (1.0 + (1.5 * (ctr_wc + 1.0)).exp());
        near(s.w1, w1, "w1");
        near(s.w1_input, ctr_wc, "w1 reads L̃_ctr itself by default");
        assert_eq!((s.w1_min, s.w1_max, s.w1_last), (s.w1, s.w1, s.w1));
        // Eq. 6 without the decay: L' = L̃ + w1·L̂ (w1 weighs the random case).
        near(s.total, s.loss_wc + w1 * s.loss_rc, "L'");
        assert!(
            (s.loss_wc - s.loss_rc).abs() > 0.1 && (w1 - 1.0).abs() > 0.05,
            "{s:?}"
        );
        assert_eq!(s.ctr_clean_missing, 0);
    }

    #[test]
    fn c3_gates_the_consistency_term_and_phi_trains_only_through_it() {
        let d = device();
        let net = fresh_net(&d);
        let (wc, rc) = (buffer(SEEN_WC, Some(O_WC)), buffer(SEEN_RC, Some(O_RC)));
        let phi0 = values(&net.ctr);
        let (mu_wc, _) = expected(&net, &wc, SEEN_WC, O_WC);
        let mut c = cfg();
        c.robust.c3 = 0.0;
        let mut l = learner(net.clone(), &d);
        let s = l.update(&wc, &rc, &c).expect("update").expect("stats");
        near(s.loss_wc, mu_wc, "c3 = 0 leaves the S-MuZero loss alone");
        assert!(s.ctr_wc.is_finite(), "L̃_ctr is still measured");
        assert_eq!(
            values(&l.net().ctr),
            phi0,
            "no consistency term: φ gets no step"
        );
        let mut l = learner(net, &d);
        l.update(&wc, &rc, &cfg()).expect("update");
        assert!(
            max_change(&phi0, &values(&l.net().ctr)) > 1e-4,
            "with c3 > 0 the consistency term trains φ"
        );
    }

    #[test]
    fn the_step_and_the_decay_follow_the_scheduled_rate() {
        let d = device();
        let (wc, rc) = (buffer(SEEN_WC, Some(O_WC)), buffer(SEEN_RC, Some(O_RC)));
        let mut c = cfg();
        c.robust.ablation = Some(Ablation::W2);
        c.robust.w2_fixed = 10.0;
        c.lr_schedule = crate::config::LrSchedule::Linear {
            final_fraction: 0.0,
        };
        // Two planned updates: rates 1e-2, 5e-3, then 0 held.
        c.updates_per_env_step = 1.0;
        c.env_steps = c.min_replay_steps as u64 + 2;
        let mut l = learner(fresh_net(&d), &d);
        let mut decays = Vec::new();
        for _ in 0..2 {
            decays.push(
                l.update(&wc, &rc, &c)
                    .expect("update")
                    .expect("stats")
                    .decay_per_step,
            );
        }
        let before = values(&l.net().mu);
        decays.push(
            l.update(&wc, &rc, &c)
                .expect("update")
                .expect("stats")
                .decay_per_step,
        );
        near(decays[0], 0.1, "ς0·w2 = 1e-2 · 10");
        near(decays[1], 0.05, "halfway: ς = 5e-3");
        assert_eq!(decays[2], 0.0, "after the plan: ς = 0");
        assert_eq!(values(&l.net().mu), before, "a zero rate moves nothing");
    }

    #[test]
    fn decay_is_decoupled_after_clipping_and_touches_theta_only() {
        let d = device();
        let net = fresh_net(&d);
        let (wc, rc) = (buffer(SEEN_WC, Some(O_WC)), buffer(SEEN_RC, Some(O_RC)));
        let theta0 = values(&net.mu);
        let run = |w2: f32| {
            let mut c = cfg();
            c.robust.ablation = Some(Ablation::W2);
            c.robust.w2_fixed = w2;
            let mut l = learner(net.clone(), &d);
            let s = l.update(&wc, &rc, &c).expect("update").expect("stats");
            (s, values(&l.net().mu), values(&l.net().ctr))
        };
        let (s_on, theta_on, phi_on) = run(10.0);
        let (s_off, theta_off, phi_off) = run(0.0);
        near(s_on.decay_per_step, 0.1, "ς·w2 = 1e-2 · 10");
        assert_eq!(s_off.decay_per_step, 0.0);
        assert_eq!(s_on.w2, 10.0);
        assert_eq!(phi_on, phi_off, "φ: same gradient step, no decay");
        // Same gradients and Adam steps, so the only difference is −ς·w2·θ0: a decay added to
        // the gradient (coupled, or before clipping) would leave another difference.
        let mut worst = 0.0f32;
        for (id, t0) in &theta0 {
            for ((a, b), t) in theta_on[id].iter().zip(&theta_off[id]).zip(t0) {
                worst = worst.max((a - b + 0.1 * t).abs());
            }
        }
        assert!(worst < 1e-5, "θ_on − θ_off = −0.1·θ0, off by {worst}");
        assert_eq!(s_on.grad_norm_theta, s_off.grad_norm_theta);
    }

    #[test]
    fn missing_clean_observations_fail_online_and_are_counted_offline() {
        let d = device();
        let net = fresh_net(&d);
        let (wc, rc) = (buffer(SEEN_WC, None), buffer(SEEN_RC, Some(O_RC)));
        let err = learner(net.clone(), &d)
            .update(&wc, &rc, &cfg())
            .expect_err("online: no clean target");
        assert_eq!(
            err,
            CoreError::MissingCleanObservations {
                buffer: "D_WC",
                missing: B,
                batch: B
            }
        );
        // Offline (bags): the perturbed observation stands in for the target, counted.
        let (_, ctr_self) = expected(&net, &wc, SEEN_WC, SEEN_WC);
        let mut c = cfg();
        c.offline = Some(OfflineConfig::new(10));
        let mut l = learner(net, &d);
        let s = l.update(&wc, &rc, &c).expect("update").expect("stats");
        assert_eq!(s.ctr_clean_missing, B as u64);
        near(
            s.ctr_wc,
            ctr_self,
            "offline target: the perturbed observation",
        );
        let two = RobustStats::mean(&[s, s]).expect("mean");
        assert_eq!(
            two.ctr_clean_missing,
            2 * B as u64,
            "summed over a line's updates"
        );
        // The learner keeps its network after an error and trains on.
        let mut online = learner(fresh_net(&d), &d);
        assert!(online.update(&wc, &rc, &cfg()).is_err());
        let good = buffer(SEEN_WC, Some(O_WC));
        assert!(online.update(&good, &rc, &cfg()).expect("update").is_some());
    }

    #[test]
    fn the_window_option_feeds_eq_7_a_normalised_ctr() {
        let d = device();
        let (wc, rc) = (buffer(SEEN_WC, Some(O_WC)), buffer(SEEN_RC, Some(O_RC)));
        let mut c = cfg();
        c.robust.w1_ctr_window = 4;
        let mut l = learner(fresh_net(&d), &d);
        let mut inputs = Vec::new();
        let mut prev = 0.0;
        for _ in 0..3 {
            let s = l.update(&wc, &rc, &c).expect("update").expect("stats");
            // Eq. 7 and 12 applied to what was read.
            near(s.w1, 0.1 * prev + 0.9 * w1_raw(s.w1_input, 1.5, 2.0), "w1");
            prev = s.w1;
            inputs.push((s.ctr_wc, s.w1_input));
        }
        // The first update reads L̃_ctr itself, each later one ±1 at the window's extremes.
        assert_eq!(inputs[0].0, inputs[0].1);
        for &(ctr, input) in &inputs[1..] {
            let (lo, hi) = inputs
                .iter()
                .map(|p| p.0)
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
            assert!((-1.0..=1.0).contains(&input));
            if ctr == lo {
                assert_eq!(input, -1.0);
            }
            if ctr == hi {
                assert_eq!(input, 1.0);
            }
        }
    }

    fn values<M: Module>(m: &M) -> HashMap<ParamId, Vec<f32>> {
        crate::net::grad::param_values(m).expect("readback")
    }

    fn max_change(a: &HashMap<ParamId, Vec<f32>>, b: &HashMap<ParamId, Vec<f32>>) -> f32 {
        a.iter()
            .flat_map(|(id, va)| va.iter().zip(&b[id]).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f32::max)
    }
}
