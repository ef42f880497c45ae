//! A learner update split over threads (`learner_threads`) takes the gradient of the unsplit
//! batch: the chunks' weighted gradients, summed, match one thread's for every parameter (up
//! to float summation order), and so do the loss parts. Also `TrainBatch::rows`, the split.

use std::collections::HashMap;

use burn::module::ParamId;
use burn::optim::GradientsParams;

use rz_core::config::TrainConfig;
use rz_core::env::EnvKind;
use rz_core::replay::ReplayBuffer;
use rz_core::train::learner::{batch_grads, sample_batch};
use rz_core::train::{LearnerKind, Trainer};

/// Every parameter's gradient, flat, by id.
fn flat(net: &rz_core::net::MuZeroNet, g: &GradientsParams) -> HashMap<ParamId, Vec<f32>> {
    use burn::module::{Module, ModuleVisitor, Param};
    use burn::tensor::Tensor;
    struct Read<'a>(&'a GradientsParams, HashMap<ParamId, Vec<f32>>);
    impl ModuleVisitor for Read<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            if let Some(t) = self.0.get::<D>(p.id) {
                let v = t.into_data().try_into_vec::<f32>().expect("readback");
                self.1.insert(p.id, v);
            }
        }
    }
    let mut r = Read(g, HashMap::new());
    net.visit(&mut r);
    r.1
}

#[test]
fn split_updates_take_the_unsplit_gradient() {
    let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 0, 600);
    cfg.min_replay_steps = 200;
    cfg.search.num_simulations = 4;
    cfg.batch_size = 37; // uneven chunks: 12 + 12 + 13, 18 + 19
    let mut t = Trainer::new(cfg.clone(), None).expect("trainer");
    while !t.finished() {
        t.iterate().expect("iterate");
    }
    let LearnerKind::Plain(l) = t.learner() else {
        panic!("smuzero trains the plain learner");
    };
    let net = l.net().clone();
    let snapshot = t.export_state().expect("state");
    let buffer = ReplayBuffer::from_snapshot(snapshot.rc.expect("D_RC").buffer);
    let (spec, device) = (t.spec().clone(), t.train_device().expect("device"));
    let batch =
        sample_batch(&buffer, &spec, &cfg, &mut rz_core::rng::stream(3, 3, 3)).expect("batch");
    // The split itself: rows concatenate back to the batch.
    let (a, b) = (batch.rows(0..18), batch.rows(18..37));
    assert_eq!((a.batch, b.batch), (18, 19));
    assert_eq!([a.obs.clone(), b.obs.clone()].concat(), batch.obs);
    assert_eq!(
        [a.policy_target.clone(), b.policy_target.clone()].concat(),
        batch.policy_target
    );
    assert_eq!(
        [a.value_target.clone(), b.value_target.clone()].concat(),
        batch.value_target
    );
    let (g1, parts1) = batch_grads(&net, &spec, &batch, &cfg, &device, 1).expect("one thread");
    let one = flat(&net, &g1);
    assert!(!one.is_empty(), "gradients of every parameter");
    for threads in [2, 3] {
        let (g, parts) = batch_grads(&net, &spec, &batch, &cfg, &device, threads).expect("split");
        let split = flat(&net, &g);
        assert_eq!(
            split.len(),
            one.len(),
            "{threads} threads: a gradient for every parameter"
        );
        let (mut diff, mut norm) = (0.0f64, 0.0f64);
        for (id, g1) in &one {
            for (x, y) in g1.iter().zip(&split[id]) {
                diff += f64::from(x - y).powi(2);
                norm += f64::from(*x).powi(2);
            }
        }
        assert!(norm > 0.0);
        assert!(
            diff.sqrt() < 1e-4 * norm.sqrt(),
            "{threads} threads: |Δ∇| {} vs |∇| {}",
            diff.sqrt(),
            norm.sqrt()
        );
        for (p, q) in parts1.iter().zip(&parts) {
            assert!(
                (p - q).abs() <= 1e-4 * p.abs().max(1.0),
                "loss parts {parts1:?} vs {parts:?}"
            );
        }
    }
}
