//! The Sampled MuZero training objective on an unrolled batch (SPEC section 1):
//! Σ_k [ c_v·CE(value_k, z_k) + c_p·(−Σ_i π̂_k,i log π_θ(a_k,i | s_k)) ] + Σ_{k≥1} CE(reward_k, u_k),
//! averaged over the batch, with the dynamics gradient halved at every unroll step and an
//! optional entropy bonus. The policy target π̂ is the search's visit distribution over its K
//! sampled actions; the log-density is the pre-squash Gaussian's (the tanh Jacobian is constant
//! in θ, so it changes neither the gradient nor the optimum) times the categoricals'.
//!
//! With a temporal head (`net.temporal_dim` > 0) and `temporal_weight` λ > 0 the total adds
//! EfficientZero's self-supervised temporal consistency (Ye et al., NeurIPS 2021), which the
//! paper's code base (Sampled EfficientZero) trains every agent with:
//! λ · Σ_{k=1..U} −cos(P2(P1(s_k)), sg(P1(h(o_{t+k})))), averaged over the batch, where s_k is
//! the k-th unrolled latent (its gradient halved like every head's) and o_{t+k} the observation
//! the episode actually reached (the one searched from); a step past the episode's last stored
//! observation is masked.

use burn::tensor::activation::{log_softmax, softmax, softplus};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::consistency::cosine_rows;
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
    /// λ of the temporal consistency (module docs; EfficientZero uses 2). Default 0: off, and
    /// omitted from config files. Above 0 it needs the head (`net.temporal_dim` > 0).
    #[serde(default, skip_serializing_if = "crate::skip::is_default")]
    pub temporal_weight: f32,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            value_weight: quarter(),
            reward_weight: one(),
            policy_weight: one(),
            entropy_weight: entropy_default(),
            temporal_weight: 0.0,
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
    /// `[B·U, obs_dim]` the observations reached after each row's, row-major over (row, k),
    /// and `[B, U]` their mask; `None` when the batch carries none.
    next_obs: Option<(Tensor<2>, Tensor<2>)>,
    batch: usize,
    unroll: usize,
    k: usize,
}

impl BatchTensors {
    /// Uploads a CPU batch.
    pub fn new(b: &TrainBatch, device: &Device) -> Self {
        assert!(
            !b.bootstrap_pending(),
            "a batch's pending bootstrap values are completed before it is trained on"
        );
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
            next_obs: (!b.next_obs.is_empty()).then(|| {
                let rows = n * u;
                let obs = TensorData::new(b.next_obs.clone(), [rows, b.obs_dim]);
                (Tensor::from_data(obs, device), f2(&b.next_obs_mask, u))
            }),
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
    /// Temporal consistency Σ_k −cos averaged over the batch, in [−U, U] (0 without the term).
    pub temporal: Tensor<1>,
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

/// The temporal consistency's stopped targets sg(P1(h(o_{t+k}))), `[B, U, P]`, and their mask
/// `[B, U]`.
fn temporal_targets(net: &MuZeroNet, t: &BatchTensors) -> (Tensor<3>, Tensor<2>) {
    let head = net
        .temporal()
        .expect("validated: loss.temporal_weight > 0 needs net.temporal_dim > 0");
    let (obs, mask) = t
        .next_obs
        .clone()
        .expect("batches carry next_obs when loss.temporal_weight > 0 (learner::sample_batch)");
    let z = head.project(net.represent(obs)).detach();
    let p = z.dims()[1];
    (z.reshape([t.batch, t.unroll, p]), mask)
}

/// −Σ_rows mask·cos(P2(P1(s_k)), target_k) / B for the unrolled latent `latent` = s_k of step
/// `k` (1-based) and the targets of [`temporal_targets`].
fn temporal_step(
    net: &MuZeroNet,
    latent: Tensor<2>,
    targets: &(Tensor<3>, Tensor<2>),
    k: usize,
) -> Tensor<1> {
    let head = net.temporal().expect("checked by temporal_targets");
    let n = latent.dims()[0];
    let online = head.predict(head.project(latent));
    let target = targets.0.clone().narrow(1, k - 1, 1).squeeze_dim::<2>(1);
    let mask = targets.1.clone().narrow(1, k - 1, 1).squeeze_dim::<1>(1);
    (cosine_rows(online, target) * mask)
        .sum()
        .neg()
        .mul_scalar(1.0 / n as f32)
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
    let mut temporal = zero();
    let targets = (cfg.temporal_weight > 0.0).then(|| temporal_targets(net, t));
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
            if let Some(targets) = &targets {
                temporal = temporal + temporal_step(net, latent.clone(), targets, step + 1);
            }
        }
    }
    let total = value.clone().mul_scalar(cfg.value_weight)
        + reward.clone().mul_scalar(cfg.reward_weight)
        + policy.clone().mul_scalar(cfg.policy_weight)
        - entropy.clone().mul_scalar(cfg.entropy_weight)
        + temporal.clone().mul_scalar(cfg.temporal_weight);
    LossOutput {
        total,
        value,
        reward,
        policy,
        entropy,
        temporal,
        latent0,
    }
}

#[cfg(test)]
mod tests {
    //! The loss on a one-position batch whose heads output constants (zero weights, chosen
    //! biases), so every value and bias gradient is worked out by hand below: value, reward and
    //! policy softmaxes are (1/4, 1/2, 1/4), (1/4, 1/4, 1/2) and (3/4, 1/4).

    use super::*;
    use crate::net::NetConfig;
    use crate::space::ActionSpace;
    use burn::module::Param;
    use burn::nn::Linear;
    use burn::optim::GradientsParams;

    const LN2: f32 = std::f32::consts::LN_2;
    const LN3: f32 = 1.098_612_3;

    fn spec() -> NetSpec {
        NetSpec {
            config: NetConfig {
                latent_dim: 4,
                hidden: 4,
                head_hidden: 4,
                value_support_range: 1,
                reward_support_range: 1,
                temporal_dim: 0,
            },
            obs_dim: 2,
            action_space: ActionSpace::discrete(2),
        }
    }

    /// A head that outputs `bias` whatever its input.
    fn constant(hidden: usize, bias: &[f32], device: &Device) -> Linear {
        Linear {
            weight: Param::from_tensor(Tensor::zeros([hidden, bias.len()], device)),
            bias: Some(Param::from_tensor(Tensor::from_data(
                TensorData::new(bias.to_vec(), [bias.len()]),
                device,
            ))),
        }
    }

    fn net(device: &Device) -> MuZeroNet {
        let mut net =
            crate::net::backend::seeded_module(device, 3, || MuZeroNet::new(&spec(), device));
        net.value_out = constant(4, &[0.0, LN2, 0.0], device);
        net.reward_out = constant(4, &[0.0, 0.0, LN2], device);
        net.policy_out = constant(4, &[LN3, 0.0], device);
        net
    }

    /// One position, unroll 1, K = 2 sampled actions (0 and 1 at both steps).
    /// Targets: value bin 1 then bin 0, reward bin 2, policy (1, 0) then (0, 1); the masks of
    /// the value at step 1, the reward and the policy at step 1 as given.
    fn batch([value1, reward, policy1]: [f32; 3]) -> TrainBatch {
        TrainBatch {
            batch: 1,
            unroll: 1,
            k: 2,
            obs_dim: 2,
            enc_dim: 2,
            dc: 0,
            dd: 1,
            value_bins: 3,
            reward_bins: 3,
            obs: vec![0.5, -0.5],
            clean_obs: vec![0.5, -0.5],
            clean_missing: 0,
            actions: vec![1.0, 0.0],
            value_target: vec![0.0, 1.0, 0.0, 1.0, 0.0, 0.0],
            value_mask: vec![1.0, value1],
            reward_target: vec![0.0, 0.0, 1.0],
            reward_mask: vec![reward],
            policy_u: Vec::new(),
            policy_d: vec![0, 1, 0, 1],
            policy_target: vec![1.0, 0.0, 0.0, 1.0],
            policy_mask: vec![1.0, policy1],
            value_scalar: vec![0.0, 0.0],
            next_obs: Vec::new(),
            next_obs_mask: Vec::new(),
            sa_start: Vec::new(),
            ..TrainBatch::default()
        }
    }

    const ALL: [f32; 3] = [1.0; 3];

    /// Distinct weights, so a swapped or dropped weight changes the total.
    fn weights() -> LossConfig {
        LossConfig {
            value_weight: 0.25,
            reward_weight: 2.0,
            policy_weight: 0.5,
            entropy_weight: 0.1,
            temporal_weight: 0.0,
        }
    }

    fn read<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_into_vec::<f32>().expect("f32")
    }

    fn close(got: &[f32], want: &[f32], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}");
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{what}: got {got:?}, want {want:?}");
        }
    }

    fn bias_grad(g: &GradientsParams, head: &Linear) -> Vec<f32> {
        let id = head.bias.as_ref().expect("bias").id;
        read(g.get::<1>(id).expect("the head's bias has a gradient"))
    }

    // Hand values. Entropy of (3/4, 1/4): H = ln 4 − (3/4) ln 3.
    const H: f32 = 2.0 * LN2 - 0.75 * LN3;

    #[test]
    fn loss_parts_and_total_match_the_hand_values() {
        let d = Device::flex().autodiff();
        let (n, cfg) = (net(&d), weights());
        let out = muzero_loss(&n, &spec(), &BatchTensors::new(&batch(ALL), &d), &cfg);
        // value: CE((0,1,0), (1/4,1/2,1/4)) + CE((1,0,0), ·) = ln 2 + ln 4.
        let value = 3.0 * LN2;
        // reward (k = 1 only): CE((0,0,1), (1/4,1/4,1/2)) = ln 2.
        let reward = LN2;
        // policy: −ln(3/4) − ln(1/4) = ln(4/3) + ln 4.
        let policy = 4.0 * LN2 - LN3;
        // entropy: the mean over both steps of H.
        let entropy = H;
        close(&read(out.value), &[value], "value");
        close(&read(out.reward), &[reward], "reward");
        close(&read(out.policy), &[policy], "policy");
        close(&read(out.entropy), &[entropy], "entropy");
        let total = 0.25 * value + 2.0 * reward + 0.5 * policy - 0.1 * entropy;
        close(&read(out.total), &[total], "total");
    }

    #[test]
    fn each_term_reads_its_own_mask() {
        let d = Device::flex().autodiff();
        let (n, cfg) = (net(&d), weights());
        let loss = |masks| muzero_loss(&n, &spec(), &BatchTensors::new(&batch(masks), &d), &cfg);
        // Value at step 1 masked: step 0's ln 2 only; reward and policy untouched.
        let out = loss([0.0, 1.0, 1.0]);
        close(&read(out.value), &[LN2], "value of step 0 only");
        close(&read(out.reward), &[LN2], "reward");
        close(&read(out.policy), &[4.0 * LN2 - LN3], "policy");
        // Reward masked: nothing else moves.
        let out = loss([1.0, 0.0, 1.0]);
        close(&read(out.value), &[3.0 * LN2], "value");
        close(&read(out.reward), &[0.0], "no reward target");
        close(&read(out.policy), &[4.0 * LN2 - LN3], "policy");
        // Policy at step 1 masked: step 0's ln(4/3), and the entropy (a mean over the U + 1
        // steps) loses step 1's H.
        let out = loss([1.0, 1.0, 0.0]);
        close(&read(out.value), &[3.0 * LN2], "value");
        close(
            &read(out.policy),
            &[2.0 * LN2 - LN3],
            "policy of step 0 only",
        );
        close(&read(out.entropy), &[0.5 * H], "entropy");
    }

    #[test]
    fn head_gradients_point_from_the_prediction_to_the_target() {
        let d = Device::flex().autodiff();
        let (n, cfg) = (net(&d), weights());
        let out = muzero_loss(&n, &spec(), &BatchTensors::new(&batch(ALL), &d), &cfg);
        let g = GradientsParams::from_grads(out.total.backward(), &n);
        // d CE / d logits = softmax − target, weighted and summed over the steps.
        // value: 0.25·((1/4,1/2,1/4) − (0,1,0) + (1/4,1/2,1/4) − (1,0,0)).
        close(
            &bias_grad(&g, &n.value_out),
            &[-0.125, 0.0, 0.125],
            "value head",
        );
        // reward: 2·((1/4,1/4,1/2) − (0,0,1)).
        close(
            &bias_grad(&g, &n.reward_out),
            &[0.5, 0.5, -1.0],
            "reward head",
        );
        // policy: 0.5·(2·(3/4,1/4) − (1,0) − (0,1)) = (0.25, −0.25), minus the entropy bonus
        // 0.1·dH/db = 0.1·(−p_j(ln p_j + H)) averaged over the two steps.
        let dh = |p: f32| -p * (p.ln() + H);
        let bonus = [0.1 * dh(0.75), 0.1 * dh(0.25)];
        close(
            &bias_grad(&g, &n.policy_out),
            &[0.25 - bonus[0], -0.25 - bonus[1]],
            "policy head",
        );
        // The bonus pushes towards the uniform policy: it lowers the larger logit.
        assert!(bonus[0] < 0.0 && bonus[1] > 0.0);
    }

    /// [`spec`] with a temporal head of width 8 (the constant heads of [`net`] are kept).
    fn temporal_spec() -> NetSpec {
        let mut s = spec();
        s.config.temporal_dim = 8;
        s
    }

    fn temporal_net(device: &Device) -> MuZeroNet {
        let mut n = crate::net::backend::seeded_module(device, 7, || {
            MuZeroNet::new(&temporal_spec(), device)
        });
        let plain = net(device);
        (n.value_out, n.reward_out, n.policy_out) =
            (plain.value_out, plain.reward_out, plain.policy_out);
        n
    }

    /// [`batch`] with the observation reached after the row's, `next`, and its mask.
    fn temporal_batch(next: [f32; 2], mask: f32) -> TrainBatch {
        TrainBatch {
            next_obs: next.to_vec(),
            next_obs_mask: vec![mask],
            ..batch(ALL)
        }
    }

    #[test]
    fn the_temporal_term_is_the_negative_cosine_of_the_unrolled_latent_and_h_of_what_came() {
        let d = Device::flex().autodiff();
        let n = temporal_net(&d);
        let head = n.temporal().expect("a temporal head");
        let cfg = LossConfig {
            temporal_weight: 2.0,
            ..weights()
        };
        let b = temporal_batch([0.25, 0.75], 1.0);
        let out = muzero_loss(&n, &temporal_spec(), &BatchTensors::new(&b, &d), &cfg);
        // By the network's own pieces: s1 = g(h(o0), a0); −cos(P2(P1(s1)), P1(h(o1))).
        let row = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [1, 2]), &d);
        let (s1, _) = n.dynamics(n.represent(row(b.obs.clone())), row(b.actions.clone()));
        let want = -read(crate::net::consistency::cosine_rows(
            head.predict(head.project(s1)),
            head.project(n.represent(row(b.next_obs.clone()))),
        ))[0];
        close(&read(out.temporal.clone()), &[want], "temporal");
        // It enters the total with its weight, and the other parts are as without it.
        let plain = muzero_loss(
            &net(&d),
            &spec(),
            &BatchTensors::new(&batch(ALL), &d),
            &weights(),
        );
        close(
            &read(out.total),
            &[read(plain.total)[0] + 2.0 * want],
            "total",
        );
        // A reached observation that is not stored (past the episode) is masked.
        let masked = muzero_loss(
            &n,
            &temporal_spec(),
            &BatchTensors::new(&temporal_batch([0.25, 0.75], 0.0), &d),
            &cfg,
        );
        close(&read(masked.temporal), &[0.0], "masked");
        // Another reached observation changes the term: the target is read.
        let other = muzero_loss(
            &n,
            &temporal_spec(),
            &BatchTensors::new(&temporal_batch([-0.9, 0.4], 1.0), &d),
            &cfg,
        );
        assert!((read(other.temporal)[0] - want).abs() > 1e-4);
    }

    #[test]
    fn the_temporal_target_branch_is_stopped_and_the_online_branch_trained() {
        let d = Device::flex().autodiff();
        let n = temporal_net(&d);
        let cfg = LossConfig {
            temporal_weight: 1.0,
            value_weight: 0.0,
            reward_weight: 0.0,
            policy_weight: 0.0,
            entropy_weight: 0.0,
        };
        let mut t = BatchTensors::new(&temporal_batch([0.25, 0.75], 1.0), &d);
        let leaf = |v: [f32; 2]| {
            Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 2]), &d).require_grad()
        };
        let (obs, next) = (leaf([0.5, -0.5]), leaf([0.25, 0.75]));
        t.obs = obs.clone();
        t.next_obs = t.next_obs.map(|(_, mask)| (next.clone(), mask));
        let g = muzero_loss(&n, &temporal_spec(), &t, &cfg).total.backward();
        let online = obs
            .grad(&g)
            .map(read)
            .expect("the unrolled branch is trained");
        assert!(online.iter().any(|x| x.abs() > 1e-7), "{online:?}");
        let target = next.grad(&g).map(read);
        assert!(
            target.as_ref().is_none_or(|v| v.iter().all(|x| *x == 0.0)),
            "sg(P1(h(o_t+k))): no gradient reaches the reached observation, got {target:?}"
        );
    }
}
