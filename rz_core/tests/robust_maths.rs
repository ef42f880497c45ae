//! RobustZero's tensor maths: the stop-gradient really stops (the clean branch contributes no
//! gradient), the decoupled decay scales θ by 1 − ς·w and never touches φ, and
//! w2 = λ2‖g‖/‖θ‖ on a hand-made gradient.

use std::collections::HashMap;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::nn::{Linear, LinearConfig};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};

use rz_core::net::RobustNet;
use rz_core::net::consistency::{Consistency, negative_cosine};
use rz_core::net::grad::{grad_norm, param_norm, param_values};
use rz_core::net::{MuZeroNet, NetConfig, NetSpec};
use rz_core::robust::w2_raw;
use rz_core::space::ActionSpace;
use rz_core::train::learner::decay_decoupled;

fn device() -> Device {
    Device::flex().autodiff()
}

fn net(device: &Device) -> RobustNet {
    let spec = NetSpec {
        config: NetConfig {
            latent_dim: 8,
            hidden: 8,
            head_hidden: 8,
            value_support_range: 3,
            reward_support_range: 2,
            temporal_dim: 0,
        },
        obs_dim: 3,
        action_space: ActionSpace::discrete(2),
    };
    // Seeded under the backend's init lock, so the tests beside this one cannot change it.
    rz_core::net::backend::seeded(device, 5, || RobustNet {
        mu: MuZeroNet::new(&spec, device),
        ctr: Consistency::new(8, 6, 5, device),
    })
}

fn obs(v: Vec<f32>, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, [2, 3]), device)
}

/// Every float parameter's gradient as a flat vector, by id.
fn collect<M: Module>(m: &M, g: &GradientsParams) -> HashMap<ParamId, Vec<f32>> {
    struct C<'a> {
        g: &'a GradientsParams,
        out: HashMap<ParamId, Vec<f32>>,
    }
    impl ModuleVisitor for C<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            if let Some(t) = self.g.get::<D>(p.id) {
                self.out
                    .insert(p.id, t.into_data().try_into_vec::<f32>().expect("f32"));
            }
        }
    }
    let mut c = C {
        g,
        out: HashMap::new(),
    };
    m.visit(&mut c);
    c.out
}

fn max_diff(a: &HashMap<ParamId, Vec<f32>>, b: &HashMap<ParamId, Vec<f32>>) -> f32 {
    a.iter()
        .map(|(id, va)| {
            let vb = b.get(id).map(Vec::as_slice).unwrap_or(&[]);
            if vb.len() != va.len() {
                return f32::INFINITY;
            }
            va.iter()
                .zip(vb)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f32::max)
        })
        .fold(0.0, f32::max)
}

#[test]
fn stop_gradient_stops_the_clean_branch() {
    let d = device();
    let n = net(&d);
    let perturbed = vec![0.1, -0.4, 0.3, 0.9, 0.2, -0.7];
    let clean = vec![0.0, -0.5, 0.35, 1.0, 0.1, -0.6];

    // (a) the loss as training computes it.
    let la = n.ctr.loss(
        n.mu.represent(obs(perturbed.clone(), &d)),
        n.mu.represent(obs(clean.clone(), &d)),
    );
    let ga = collect(&n, &GradientsParams::from_grads(la.backward(), &n));

    // (b) the target precomputed by an inference copy and fed in as plain data.
    let (mu_v, ctr_v) = (n.mu.valid(), n.ctr.valid());
    let target = ctr_v.project(mu_v.represent(obs(clean.clone(), &Device::flex())));
    let target = Tensor::<2>::from_data(target.into_data(), &d);
    let lb = negative_cosine(
        n.ctr
            .predict(n.ctr.project(n.mu.represent(obs(perturbed.clone(), &d)))),
        target,
    );
    let gb = collect(&n, &GradientsParams::from_grads(lb.backward(), &n));
    assert!(
        max_diff(&ga, &gb) < 1e-5,
        "detached target differs from a constant target: {}",
        max_diff(&ga, &gb)
    );

    // (c) without the stop-gradient the representation's gradients change: the test can fail.
    let lc = negative_cosine(
        n.ctr
            .predict(n.ctr.project(n.mu.represent(obs(perturbed, &d)))),
        n.ctr.project(n.mu.represent(obs(clean, &d))),
    );
    let gc = collect(&n, &GradientsParams::from_grads(lc.backward(), &n));
    assert!(
        max_diff(&ga, &gc) > 1e-4,
        "gradient through the clean branch should differ"
    );
}

fn values<M: Module>(m: &M) -> HashMap<ParamId, Vec<f32>> {
    param_values(m).expect("readback")
}

#[test]
fn decoupled_decay_scales_theta_by_one_minus_lr_w_and_leaves_phi() {
    let d = device();
    let n = net(&d);
    let (theta0, phi0) = (values(&n.mu), values(&n.ctr));
    let RobustNet { mu, ctr } = n;
    let (mu, per_step) = decay_decoupled(mu, 0.1, 2.0);
    assert!((per_step - 0.2).abs() < 1e-7, "ς·w = 0.1·2, got {per_step}");
    let n = RobustNet { mu, ctr };
    assert_eq!(values(&n.ctr), phi0, "φ is never decayed");
    let theta1 = values(&n.mu);
    assert_eq!(theta1.len(), theta0.len());
    let worst = theta0
        .iter()
        .flat_map(|(id, v0)| v0.iter().zip(&theta1[id]).map(|(a, b)| (b - 0.8 * a).abs()))
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-6, "θ ← (1 − 0.2)·θ, off by {worst}");
    // The decayed θ still trains: its parameters keep requiring gradients.
    let loss = n.mu.represent(obs(vec![0.3; 6], &d)).sum();
    let g = GradientsParams::from_grads(loss.backward(), &n.mu);
    assert!(grad_norm(&n.mu, &g) > 0.0, "decayed θ lost its gradients");
    // No decay: the module comes back as it was.
    let (mu, zero) = decay_decoupled(n.mu, 3e-3, 0.0);
    assert_eq!((zero, values(&mu)), (0.0, theta1));
}

#[test]
fn w2_from_a_hand_made_gradient() {
    let d = device();
    let layer: Linear = LinearConfig::new(2, 2).with_bias(false).init(&d);
    // L = Σ W ⊙ C  ⇒  ∇W = C exactly.
    let c = Tensor::<2>::from_data(TensorData::new(vec![3.0f32, 0.0, 0.0, 4.0], [2, 2]), &d);
    let loss = (layer.weight.val() * c).sum();
    let grads = GradientsParams::from_grads(loss.backward(), &layer);
    let g = grad_norm(&layer, &grads);
    assert!((g - 5.0).abs() < 1e-5, "‖C‖ = 5, got {g}");
    let w = layer
        .weight
        .val()
        .inner()
        .into_data()
        .try_into_vec::<f32>()
        .expect("f32");
    let theta = w.iter().map(|x| x * x).sum::<f32>().sqrt();
    assert!((param_norm(&layer) - theta).abs() < 1e-5);
    let w2 = w2_raw(g, param_norm(&layer), 1e-4);
    assert!((w2 - 1e-4 * 5.0 / theta).abs() < 1e-9);
}
