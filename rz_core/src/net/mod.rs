//! The three MuZero networks as burn modules: representation h, dynamics g (with reward head)
//! and prediction f (policy and value heads), MLPs with LayerNorm.
//!
//! Values and rewards are categorical over a [`Support`] of transformed scalars. The policy
//! head's output follows the layout in [`crate::policy`]. [`infer::BurnModel`] adapts a network
//! to the search's [`crate::search::Model`] trait; [`loss`] holds the training objective.

pub mod backend;
pub mod consistency;
pub mod grad;
pub mod infer;
pub mod loss;
pub mod smooth;

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::error::CoreError;
use crate::norm::ObsScale;
use crate::space::ActionSpace;
use crate::support::Support;
use consistency::Consistency;

fn default_latent() -> usize {
    128
}
fn default_hidden() -> usize {
    128
}
fn default_head_hidden() -> usize {
    128
}
fn default_value_range() -> u32 {
    50
}
fn default_reward_range() -> u32 {
    5
}

/// Network sizes. Stored in every checkpoint's config so evaluation rebuilds the same shapes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// Width of the latent state (default 128).
    #[serde(default = "default_latent")]
    pub latent_dim: usize,
    /// Hidden width of the representation and dynamics MLPs (default 128).
    #[serde(default = "default_hidden")]
    pub hidden: usize,
    /// Hidden width of the reward, value and policy heads (default 128).
    #[serde(default = "default_head_hidden")]
    pub head_hidden: usize,
    /// Value support range R: 2R+1 bins over h(value) (default 50, i.e. |value| up to ~2,600).
    #[serde(default = "default_value_range")]
    pub value_support_range: u32,
    /// Reward support range (default 5, |reward| up to ~35).
    #[serde(default = "default_reward_range")]
    pub reward_support_range: u32,
    /// Width of the temporal-consistency head's projection (0, the default: no head). With a
    /// head, θ holds a projector and predictor (P1: latent → d → d, P2: d → d/2 → d) that
    /// `loss.temporal_weight` trains (EfficientZero's self-supervised consistency, see
    /// [`loss`]); omitted from config files while 0.
    #[serde(default, skip_serializing_if = "crate::skip::is_default")]
    pub temporal_dim: usize,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            latent_dim: default_latent(),
            hidden: default_hidden(),
            head_hidden: default_head_hidden(),
            value_support_range: default_value_range(),
            reward_support_range: default_reward_range(),
            temporal_dim: 0,
        }
    }
}

impl NetConfig {
    /// The value support.
    pub fn value_support(&self) -> Support {
        Support {
            range: self.value_support_range,
        }
    }
    /// The reward support.
    pub fn reward_support(&self) -> Support {
        Support {
            range: self.reward_support_range,
        }
    }

    /// Rejects zero widths.
    pub fn validate(&self) -> Result<(), CoreError> {
        for (field, v) in [
            ("net.latent_dim", self.latent_dim),
            ("net.hidden", self.hidden),
            ("net.head_hidden", self.head_hidden),
        ] {
            if v == 0 {
                return Err(CoreError::InvalidConfig {
                    field,
                    value: "0".into(),
                    reason: "must be >= 1",
                });
            }
        }
        Ok(())
    }
}

/// Everything needed to build a network: sizes plus the task's observation and action shapes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetSpec {
    /// Network sizes.
    pub config: NetConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// The action space.
    pub action_space: ActionSpace,
}

#[cfg(test)]
impl NetSpec {
    /// A width-6 network over two discrete actions, reward support ±1, no temporal head: the
    /// unit tests' fixture, varied by observation width and value support.
    pub(crate) fn tiny(obs_dim: usize, value_support_range: u32) -> Self {
        NetSpec {
            config: NetConfig {
                latent_dim: 6,
                hidden: 6,
                head_hidden: 6,
                value_support_range,
                reward_support_range: 1,
                temporal_dim: 0,
            },
            obs_dim,
            action_space: ActionSpace::discrete(2),
        }
    }
}

/// A linear layer followed by LayerNorm.
#[derive(Module, Debug)]
pub struct LinearNorm {
    linear: Linear,
    norm: LayerNorm,
}

impl LinearNorm {
    fn new(d_in: usize, d_out: usize, device: &Device) -> Self {
        Self {
            linear: LinearConfig::new(d_in, d_out).init(device),
            norm: LayerNormConfig::new(d_out).init(device),
        }
    }

    /// # Shapes
    /// `[B, d_in] -> [B, d_out]`
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.norm.forward(self.linear.forward(x))
    }
}

/// h, g and f of MuZero with their heads.
#[derive(Module, Debug)]
pub struct MuZeroNet {
    repr_hidden: LinearNorm,
    repr_out: LinearNorm,
    dyn_hidden: LinearNorm,
    dyn_out: Linear,
    dyn_norm: LayerNorm,
    reward_hidden: LinearNorm,
    reward_out: Linear,
    pred_hidden: LinearNorm,
    value_out: Linear,
    policy_out: Linear,
    /// EfficientZero's temporal-consistency projector and predictor (`net.temporal_dim` > 0).
    temporal: Option<Consistency>,
    /// The frozen observation normaliser h reads through (none: raw observations). Not a
    /// parameter: checkpoints store its statistics beside the weights.
    #[module(skip)]
    obs_scale: Option<ObsScale>,
}

impl MuZeroNet {
    /// A freshly initialised network for `spec` on `device`.
    pub fn new(spec: &NetSpec, device: &Device) -> Self {
        let c = &spec.config;
        let (l, h, hh) = (c.latent_dim, c.hidden, c.head_hidden);
        let a = spec.action_space.encoding_dim();
        Self {
            repr_hidden: LinearNorm::new(spec.obs_dim, h, device),
            repr_out: LinearNorm::new(h, l, device),
            dyn_hidden: LinearNorm::new(l + a, h, device),
            dyn_out: LinearConfig::new(h, l).init(device),
            dyn_norm: LayerNormConfig::new(l).init(device),
            reward_hidden: LinearNorm::new(l, hh, device),
            reward_out: LinearConfig::new(hh, c.reward_support().bins()).init(device),
            pred_hidden: LinearNorm::new(l, hh, device),
            value_out: LinearConfig::new(hh, c.value_support().bins()).init(device),
            policy_out: LinearConfig::new(hh, spec.action_space.policy_dim()).init(device),
            temporal: (c.temporal_dim > 0)
                .then(|| Consistency::new(l, c.temporal_dim, (c.temporal_dim / 2).max(1), device)),
            obs_scale: None,
        }
    }

    /// The temporal-consistency head (projector P1, predictor P2), when `net.temporal_dim` > 0.
    pub fn temporal(&self) -> Option<&Consistency> {
        self.temporal.as_ref()
    }

    /// Sets (or, with `None`, removes) the observation normaliser h reads through.
    pub fn set_obs_scale(&mut self, scale: Option<ObsScale>) {
        self.obs_scale = scale;
    }

    /// The observation normaliser, when there is one.
    pub fn obs_scale(&self) -> Option<&ObsScale> {
        self.obs_scale.as_ref()
    }

    /// `obs` through the normaliser (unchanged without one).
    ///
    /// # Shapes
    /// `[B, obs_dim] -> [B, obs_dim]`
    fn normalise(&self, obs: Tensor<2>) -> Tensor<2> {
        let Some(s) = &self.obs_scale else {
            return obs;
        };
        let device = obs.device();
        let d = s.dim();
        let row = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, d]), &device);
        ((obs - row(&s.mean)) * row(&s.inv_std)).clamp(-s.clip, s.clip)
    }

    /// Representation h(o), reading `o` through the observation normaliser when set.
    ///
    /// # Shapes
    /// `obs: [B, obs_dim] -> latent: [B, latent_dim]`
    pub fn represent(&self, obs: Tensor<2>) -> Tensor<2> {
        let obs = self.normalise(obs);
        self.repr_out.forward(relu(self.repr_hidden.forward(obs)))
    }

    /// Dynamics g(s, a): the next latent (residual, LayerNorm'd) and the reward logits.
    ///
    /// # Shapes
    /// `latent: [B, latent_dim]`, `action: [B, encoding_dim]` ->
    /// `([B, latent_dim], [B, reward_bins])`
    pub fn dynamics(&self, latent: Tensor<2>, action: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let x = Tensor::cat(vec![latent.clone(), action], 1);
        let delta = self.dyn_out.forward(relu(self.dyn_hidden.forward(x)));
        let next = self.dyn_norm.forward(latent + delta);
        let reward = self
            .reward_out
            .forward(relu(self.reward_hidden.forward(next.clone())));
        (next, reward)
    }

    /// Prediction f(s): policy parameters and value logits.
    ///
    /// # Shapes
    /// `latent: [B, latent_dim] -> ([B, policy_dim], [B, value_bins])`
    pub fn predict(&self, latent: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let x = relu(self.pred_hidden.forward(latent));
        (
            self.policy_out.forward(x.clone()),
            self.value_out.forward(x),
        )
    }
}

/// θ (the MuZero networks) and φ (P1, P2) in one module, so one optimiser steps both.
#[derive(Module, Debug)]
pub struct RobustNet {
    /// θ.
    pub mu: MuZeroNet,
    /// φ.
    pub ctr: Consistency,
}
