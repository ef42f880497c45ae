//! An SA-style smoothness regulariser on the representation (Zhang et al., "Robust deep
//! reinforcement learning against adversarial perturbations on state observations", NeurIPS
//! 2020, whose SA-PPO penalises the policy's change inside the ε-ball): for MuZero the penalty is
//! on h, which every head and the whole search read,
//!
//! ```text
//! L_SA = mean_b mean_d (h(õ_b) − h(o_b))²_d,   õ_b ≈ argmax_{õ ∈ B_ε(o_b)} ‖h(õ) − h(o_b)‖²
//! ```
//!
//! The inner maximisation is projected gradient ascent (PGD, signed steps of 2.5/n of the radius,
//! n steps) from a uniform start in the box (a start at o would sit at the distance's minimum,
//! where its gradient is 0). The box is ε per dimension in raw units, ε·σ_d in std units
//! (σ the run's observation normaliser). The offsets are searched at the current θ and then
//! held fixed; the penalty's gradient reaches θ through both h(õ) and h(o).

use burn::tensor::{Device, Tensor, TensorData};

use super::MuZeroNet;
use crate::error::CoreError;
use crate::norm::ObsScale;
use crate::perturb::EpsUnit;
use crate::replay::TrainBatch;
use crate::robust::RobustConfig;

/// The per-dimension half-width of the box around an observation, in raw units: `eps` in raw
/// units, or `eps`·σ_d with σ from `scale` in std units (an error without a normaliser).
///
/// # Shapes
/// `-> [obs_dim]`
pub fn box_radius(
    eps: f64,
    unit: EpsUnit,
    scale: Option<&ObsScale>,
    obs_dim: usize,
) -> Result<Vec<f32>, CoreError> {
    match (unit, scale) {
        (EpsUnit::Raw, _) => Ok(vec![eps as f32; obs_dim]),
        (EpsUnit::Std, Some(s)) => Ok(s.inv_std.iter().map(|&i| eps as f32 / i).collect()),
        (EpsUnit::Std, None) => Err(CoreError::InvalidConfig {
            field: "robust.eps_unit",
            value: "std".into(),
            reason: "the smoothness regulariser's box in std units needs the run's observation normaliser",
        }),
    }
}

/// The offsets δ (|δ_bd| ≤ radius_d) of `steps` PGD steps maximising ‖h(o + δ) − h(o)‖² for
/// each row, from δ₀ = `start` ⊙ radius; `clean` is h(o) (the loss's own, detached here).
///
/// # Shapes
/// `obs`, `start` (in [−1, 1]): `[B, D]` row-major; `clean`: `[B, latent_dim]`; `radius`:
/// `[D]`; `-> [B·D]`
pub fn pgd_offsets(
    net: &MuZeroNet,
    device: &Device,
    obs: &[f32],
    clean: Tensor<2>,
    start: &[f32],
    radius: &[f32],
    steps: usize,
) -> Result<Vec<f32>, CoreError> {
    let d = radius.len();
    let b = obs.len() / d.max(1);
    let rows = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [b, d]), device);
    let clean = clean.detach();
    let mut delta: Vec<f32> = (0..b * d).map(|i| start[i] * radius[i % d]).collect();
    let alpha = 2.5 / steps.max(1) as f32;
    for _ in 0..steps {
        let moved: Vec<f32> = obs.iter().zip(&delta).map(|(o, x)| o + x).collect();
        let x = rows(moved).require_grad();
        let dist = (net.represent(x.clone()) - clean.clone()).square().sum();
        let grads = dist.backward();
        let g = x
            .grad(&grads)
            .ok_or_else(|| CoreError::Backend("no gradient reached the PGD input".into()))?
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| CoreError::Backend(format!("{e:?}")))?;
        for (i, x) in delta.iter_mut().enumerate() {
            let r = radius[i % d];
            *x = (*x + alpha * r * g[i].signum()).clamp(-r, r);
        }
    }
    Ok(delta)
}

/// L_SA (module docs) for the rows `obs`, whose h(o) is `clean` (trained through), with the
/// offsets `delta` of [`pgd_offsets`].
///
/// # Shapes
/// `obs`, `delta`: `[B, D]` row-major; `clean`: `[B, latent_dim]` -> `[1]`
pub fn penalty(
    net: &MuZeroNet,
    device: &Device,
    obs: &[f32],
    clean: Tensor<2>,
    delta: &[f32],
    obs_dim: usize,
) -> Tensor<1> {
    let b = obs.len() / obs_dim.max(1);
    let worst: Vec<f32> = obs.iter().zip(delta).map(|(o, x)| o + x).collect();
    let worst = Tensor::<2>::from_data(TensorData::new(worst, [b, obs_dim]), device);
    (net.represent(worst) - clean).square().mean()
}

/// κ·L_SA for a training batch (its rows' observations and PGD starts, `batch.sa_start`), or
/// `None` when the regulariser is off (`robust.sa_weight` 0). `clean` is h of the batch's
/// observations as the MuZero loss computed it ([`super::loss::LossOutput::latent0`]), so h(o)
/// is evaluated once per update.
pub fn batch_penalty(
    net: &MuZeroNet,
    device: &Device,
    batch: &TrainBatch,
    clean: &Tensor<2>,
    robust: &RobustConfig,
) -> Result<Option<Tensor<1>>, CoreError> {
    if robust.sa_weight == 0.0 {
        return Ok(None);
    }
    let d = batch.obs_dim;
    if batch.sa_start.len() != batch.obs.len() {
        return Err(CoreError::DimensionMismatch {
            what: "PGD starts of the smoothness regulariser",
            expected: batch.obs.len(),
            got: batch.sa_start.len(),
        });
    }
    let radius = box_radius(robust.eps, robust.eps_unit, net.obs_scale(), d)?;
    let delta = pgd_offsets(
        net,
        device,
        &batch.obs,
        clean.clone(),
        &batch.sa_start,
        &radius,
        robust.sa_steps,
    )?;
    let l = penalty(net, device, &batch.obs, clean.clone(), &delta, d);
    Ok(Some(l.mul_scalar(robust.sa_weight)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::{NetConfig, NetSpec};
    use crate::space::ActionSpace;

    fn net(device: &Device) -> MuZeroNet {
        let spec = NetSpec {
            config: NetConfig {
                latent_dim: 8,
                hidden: 16,
                head_hidden: 8,
                value_support_range: 2,
                reward_support_range: 1,
                temporal_dim: 0,
            },
            obs_dim: 3,
            action_space: ActionSpace::discrete(2),
        };
        crate::net::backend::seeded_module(device, 4, || MuZeroNet::new(&spec, device))
    }

    const OBS: [f32; 6] = [0.2, -0.4, 0.1, -0.3, 0.5, 0.0];
    const START: [f32; 6] = [0.5, -0.5, 0.25, -1.0, 1.0, 0.0];

    /// h(OBS).
    fn h(n: &MuZeroNet, d: &Device) -> Tensor<2> {
        n.represent(Tensor::from_data(TensorData::new(OBS.to_vec(), [2, 3]), d))
    }

    fn distance(n: &MuZeroNet, d: &Device, delta: &[f32]) -> f32 {
        penalty(n, d, &OBS, h(n, d), delta, 3)
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32")[0]
    }

    #[test]
    fn the_box_is_eps_raw_or_eps_sigma_in_std_units() {
        assert_eq!(
            box_radius(0.1, EpsUnit::Raw, None, 2).expect("raw"),
            vec![0.1f32; 2]
        );
        let scale = ObsScale {
            mean: vec![0.0; 2],
            inv_std: vec![2.0, 0.5],
            clip: 10.0,
        };
        assert_eq!(
            box_radius(0.1, EpsUnit::Std, Some(&scale), 2).expect("std"),
            vec![0.05f32, 0.2]
        );
        assert!(box_radius(0.1, EpsUnit::Std, None, 2).is_err());
    }

    #[test]
    fn pgd_stays_in_the_box_and_finds_a_farther_point_than_its_start() {
        let d = Device::flex().autodiff();
        let n = net(&d);
        let radius = [0.1f32, 0.2, 0.05];
        let start = pgd_offsets(&n, &d, &OBS, h(&n, &d), &START, &radius, 0).expect("no step");
        let expect: Vec<f32> = START
            .iter()
            .enumerate()
            .map(|(i, s)| s * radius[i % 3])
            .collect();
        assert_eq!(start, expect, "0 steps: the start");
        let found = pgd_offsets(&n, &d, &OBS, h(&n, &d), &START, &radius, 5).expect("pgd");
        assert!(
            found
                .iter()
                .enumerate()
                .all(|(i, x)| x.abs() <= radius[i % 3] + 1e-7),
            "{found:?}"
        );
        let (before, after) = (distance(&n, &d, &start), distance(&n, &d, &found));
        assert!(
            after > before && before > 0.0,
            "PGD ascended: {before} -> {after}"
        );
    }

    #[test]
    fn the_penalty_is_off_at_weight_0_and_trains_h_otherwise() {
        let d = Device::flex().autodiff();
        let n = net(&d);
        let batch = TrainBatch {
            batch: 2,
            obs_dim: 3,
            obs: OBS.to_vec(),
            sa_start: START.to_vec(),
            ..TrainBatch::default()
        };
        let mut robust = RobustConfig {
            eps: 0.1,
            ..RobustConfig::default()
        };
        assert!(
            batch_penalty(&n, &d, &batch, &h(&n, &d), &robust)
                .expect("off")
                .is_none()
        );
        robust.sa_weight = 2.0;
        let p = batch_penalty(&n, &d, &batch, &h(&n, &d), &robust)
            .expect("runs")
            .expect("on");
        let delta = pgd_offsets(&n, &d, &OBS, h(&n, &d), &START, &[0.1; 3], 3).expect("pgd");
        let v = p.clone().into_data().try_into_vec::<f32>().expect("f32")[0];
        assert!(
            (v - 2.0 * distance(&n, &d, &delta)).abs() < 1e-7,
            "κ·L_SA at PGD's offsets"
        );
        let grads = burn::optim::GradientsParams::from_grads(p.backward(), &n);
        let w = n.repr_hidden.linear.weight.id;
        let g = grads.get::<2>(w).expect("h's first layer has a gradient");
        assert!(
            g.into_data()
                .try_into_vec::<f32>()
                .expect("f32")
                .iter()
                .any(|x| x.abs() > 0.0)
        );
        // A start vector of the wrong size is an error, not a silent zero start.
        let short = TrainBatch {
            sa_start: vec![0.0; 2],
            ..batch
        };
        assert!(batch_penalty(&n, &d, &short, &h(&n, &d), &robust).is_err());
    }
}
