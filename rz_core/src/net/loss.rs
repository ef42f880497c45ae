//! The Sampled MuZero training objective on an unrolled batch (SPEC section 1):
//! Σ_k [ c_v·CE(value_k, z_k) + c_p·(−Σ_i π̂_k,i log π_θ(a_k,i | s_k)) ] + Σ_{k≥1} CE(reward_k, u_k),
//! averaged over the batch, with the dynamics gradient halved at every unroll step and an
//! optional entropy bonus. The policy target π̂ is the search's visit distribution over its K
//! sampled actions; the log-density is the pre-squash Gaussian's (the tanh Jacobian is constant
//! in θ, so it changes neither the gradient nor the optimum) times the categoricals'.

use burn::tensor::activation::{log_softmax, softmax, softplus};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::{MuZeroNet, NetSpec};
use crate::policy::MIN_STD;
use crate::replay::TrainBatch;

fn one() -> f32 {
    1.0
}
fn quarter() -> f32 {
    0.25
}
fn entropy_default() -> f32 {
    5e-3
}

/// Loss weights (LightZero's sampled MuZero defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// c_v, weight of the value cross-entropy (default 0.25).
    #[serde(default = "quarter")]
    pub value_weight: f32,
    /// Weight of the reward cross-entropy (default 1).
    #[serde(default = "one")]
    pub reward_weight: f32,
    /// c_p, weight of the policy cross-entropy (default 1).
    #[serde(default = "one")]
    pub policy_weight: f32,
    /// Weight of the policy entropy bonus (default 5e-3; 0 disables).
    #[serde(default = "entropy_default")]
    pub entropy_weight: f32,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            value_weight: quarter(),
            reward_weight: one(),
            policy_weight: one(),
            entropy_weight: entropy_default(),
        }
    }
}

/// The batch as tensors on the training device.
pub struct BatchTensors {
    obs: Tensor<2>,
    /// `[B, U, A]`
    actions: Tensor<3>,
    /// `[B, U+1, V]`
    value_target: Tensor<3>,
    /// `[B, U+1]`
    value_mask: Tensor<2>,
    /// `[B, U, R]`
    reward_target: Tensor<3>,
    /// `[B, U]`
    reward_mask: Tensor<2>,
    /// `[B, U+1, K, dc]` pre-squash sampled actions
    policy_u: Option<Tensor<4>>,
    /// per discrete dim: `[B, U+1, K]` indices
    policy_d: Vec<Tensor<3, Int>>,
    /// `[B, U+1, K]`
    policy_target: Tensor<3>,
    /// `[B, U+1]`
    policy_mask: Tensor<2>,
    batch: usize,
    unroll: usize,
    k: usize,
}

impl BatchTensors {
    /// Uploads a CPU batch.
    pub fn new(b: &TrainBatch, device: &Device) -> Self {
        let (n, u, k) = (b.batch, b.unroll, b.k);
        let f3 = |v: &Vec<f32>, d1, d2| {
            Tensor::<3>::from_data(TensorData::new(v.clone(), [n, d1, d2]), device)
        };
        let f2 =
            |v: &Vec<f32>, d1| Tensor::<2>::from_data(TensorData::new(v.clone(), [n, d1]), device);
        let dc = b.dc;
        let policy_u = (dc > 0).then(|| {
            Tensor::<4>::from_data(
                TensorData::new(b.policy_u.clone(), [n, u + 1, k, dc]),
                device,
            )
        });
        let dd = b.dd;
        let policy_d = (0..dd)
            .map(|j| {
                let idx: Vec<i64> = (0..n * (u + 1) * k)
                    .map(|i| i64::from(b.policy_d[i * dd + j]))
                    .collect();
                Tensor::<3, Int>::from_data(TensorData::new(idx, [n, u + 1, k]), device)
            })
            .collect();
        Self {
            obs: Tensor::from_data(TensorData::new(b.obs.clone(), [n, b.obs_dim]), device),
            actions: f3(&b.actions, u, b.enc_dim),
            value_target: f3(&b.value_target, u + 1, b.value_bins),
            value_mask: f2(&b.value_mask, u + 1),
            reward_target: f3(&b.reward_target, u, b.reward_bins),
            reward_mask: f2(&b.reward_mask, u),
            policy_u,
            policy_d,
            policy_target: f3(&b.policy_target, u + 1, k),
            policy_mask: f2(&b.policy_mask, u + 1),
            batch: n,
            unroll: u,
            k,
        }
    }

    /// Observations `[B, obs_dim]`, e.g. for a consistency loss.
    pub fn obs(&self) -> Tensor<2> {
        self.obs.clone()
    }
}

/// The loss and its parts (scalars, `[1]`), plus the step-0 latent h(o) for extra terms.
pub struct LossOutput {
    /// The weighted total.
    pub total: Tensor<1>,
    /// Value cross-entropy summed over steps.
    pub value: Tensor<1>,
    /// Reward cross-entropy summed over steps.
    pub reward: Tensor<1>,
    /// Policy cross-entropy summed over steps.
    pub policy: Tensor<1>,
    /// Mean policy entropy.
    pub entropy: Tensor<1>,
    /// h(o) at step 0, `[B, latent_dim]`.
    pub latent0: Tensor<2>,
}

/// Soft-target cross-entropy per row: `[B, C] x [B, C] -> [B]`.
fn soft_ce(logits: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    (target * log_softmax(logits, 1))
        .sum_dim(1)
        .neg()
        .squeeze_dim(1)
}

/// Per-row log-density of the K sampled actions and the policy entropy.
///
/// # Shapes
/// `params: [B, P]` -> `(log_prob: [B, K], entropy: [B])`
fn log_prob_and_entropy(
    spec: &NetSpec,
    params: Tensor<2>,
    t: &BatchTensors,
    step: usize,
) -> (Tensor<2>, Tensor<1>) {
    let space = &spec.action_space;
    let (n, k) = (t.batch, t.k);
    let dc = space.continuous_dim();
    let device = params.device();
    let mut logp = Tensor::<2>::zeros([n, k], &device);
    let mut entropy = Tensor::<1>::zeros([n], &device);
    if let Some(u_all) = &t.policy_u {
        let mean = params.clone().narrow(1, 0, dc);
        let std = softplus(params.clone().narrow(1, dc, dc), 1.0).add_scalar(MIN_STD);
        let u = u_all.clone().narrow(1, step, 1).reshape([n, k, dc]);
        let z = (u - mean.unsqueeze_dim::<3>(1)) / std.clone().unsqueeze_dim::<3>(1);
        let half_ln_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        let lp = z.square().mul_scalar(-0.5) - std.clone().log().unsqueeze_dim::<3>(1);
        logp = logp
            + lp.sum_dim(2)
                .reshape([n, k])
                .sub_scalar(half_ln_2pi * dc as f32);
        entropy = entropy
            + std
                .log()
                .sum_dim(1)
                .squeeze_dim(1)
                .add_scalar((half_ln_2pi + 0.5) * dc as f32);
    }
    let mut offset = 2 * dc;
    for (j, &choices) in space.discrete.iter().enumerate() {
        let logits = params.clone().narrow(1, offset, choices);
        let ls = log_softmax(logits.clone(), 1);
        let idx = t.policy_d[j].clone().narrow(1, step, 1).reshape([n, k]);
        logp = logp + ls.clone().gather(1, idx);
        entropy = entropy + (softmax(logits, 1) * ls).sum_dim(1).neg().squeeze_dim(1);
        offset += choices;
    }
    (logp, entropy)
}

/// Unrolls `net` over the batch and returns the loss.
pub fn muzero_loss(
    net: &MuZeroNet,
    spec: &NetSpec,
    t: &BatchTensors,
    cfg: &LossConfig,
) -> LossOutput {
    let (n, u, k) = (t.batch, t.unroll, t.k);
    let inv_b = 1.0 / n as f32;
    let device = t.obs.device();
    let zero = || Tensor::<1>::zeros([1], &device);
    let (mut value, mut reward, mut policy, mut entropy) = (zero(), zero(), zero(), zero());
    let latent0 = net.represent(t.obs.clone());
    let mut latent = latent0.clone();
    for step in 0..=u {
        let (params, value_logits) = net.predict(latent.clone());
        let vt = t
            .value_target
            .clone()
            .narrow(1, step, 1)
            .squeeze_dim::<2>(1);
        let vm = t.value_mask.clone().narrow(1, step, 1).squeeze_dim::<1>(1);
        value = value + (soft_ce(value_logits, vt) * vm).sum().mul_scalar(inv_b);
        let (logp, ent) = log_prob_and_entropy(spec, params, t, step);
        let pt = t.policy_target.clone().narrow(1, step, 1).reshape([n, k]);
        let pm = t.policy_mask.clone().narrow(1, step, 1).squeeze_dim::<1>(1);
        let ce = (pt * logp).sum_dim(1).neg().squeeze_dim::<1>(1);
        policy = policy + (ce * pm.clone()).sum().mul_scalar(inv_b);
        entropy = entropy + (ent * pm).sum().mul_scalar(inv_b / (u + 1) as f32);
        if step < u {
            let a = t.actions.clone().narrow(1, step, 1).squeeze_dim::<2>(1);
            let (next, reward_logits) = net.dynamics(latent, a);
            let rt = t
                .reward_target
                .clone()
                .narrow(1, step, 1)
                .squeeze_dim::<2>(1);
            let rm = t.reward_mask.clone().narrow(1, step, 1).squeeze_dim::<1>(1);
            reward = reward + (soft_ce(reward_logits, rt) * rm).sum().mul_scalar(inv_b);
            // Halve the gradient flowing back through the dynamics (MuZero).
            latent = next.clone().mul_scalar(0.5) + next.detach().mul_scalar(0.5);
        }
    }
    let total = value.clone().mul_scalar(cfg.value_weight)
        + reward.clone().mul_scalar(cfg.reward_weight)
        + policy.clone().mul_scalar(cfg.policy_weight)
        - entropy.clone().mul_scalar(cfg.entropy_weight);
    LossOutput {
        total,
        value,
        reward,
        policy,
        entropy,
        latent0,
    }
}
