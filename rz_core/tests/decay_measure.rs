//! What Adam's coupled L2 decay did per step, the measurement behind
//! `rz_core::config::DEFAULT_WEIGHT_DECAY` (issue 28). Not a check: ignored by default, it
//! trains an S-MuZero agent for 3k environment steps (about a minute per task) and prints, for
//! a few batches, how much the old coupled term λ = 1e-4 moved θ in one Adam step (the same
//! step taken with and without it from the same optimiser state).
//!
//! `cargo test -p rz_core --test decay_measure -- --ignored --nocapture`

use std::collections::HashMap;

use burn::module::{Module, ParamId};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};

use rz_core::config::TrainConfig;
use rz_core::env::EnvKind;
use rz_core::net::grad::{clip_global_norm, param_values};
use rz_core::net::loss::{BatchTensors, muzero_loss};
use rz_core::replay::ReplayBuffer;
use rz_core::train::learner::sample_batch;
use rz_core::train::{LearnerKind, Trainer};

fn values<M: Module>(m: &M) -> HashMap<ParamId, Vec<f32>> {
    param_values(m).expect("readback")
}

#[test]
#[ignore = "a measurement (about a minute), not a check"]
fn coupled_l2_decay_per_adam_step() {
    for env in [EnvKind::Cartpole, EnvKind::Pendulum] {
        let mut cfg = TrainConfig::for_env(env, 0, 3000);
        cfg.min_replay_steps = 500;
        cfg.search.num_simulations = 16;
        cfg.reanalyse_steps_per_iteration = 0;
        let mut t = Trainer::new(cfg.clone(), None).expect("trainer");
        while !t.finished() {
            t.iterate().expect("iterate");
        }
        let LearnerKind::Plain(l) = t.learner() else {
            panic!("smuzero trains the plain learner");
        };
        let (net, state) = (l.net().clone(), l.optimizer_bytes().expect("state"));
        let snapshot = t.export_state().expect("state");
        let buffer = ReplayBuffer::from_snapshot(snapshot.rc.expect("D_RC").buffer);
        let (spec, device) = (t.spec().clone(), t.train_device().expect("device"));
        let theta = values(&net);
        let norm = theta
            .values()
            .flatten()
            .map(|x| f64::from(*x).powi(2))
            .sum::<f64>()
            .sqrt();
        let mut rng = rz_core::rng::stream(5, 5, 5);
        for trial in 0..3 {
            let batch = sample_batch(&buffer, &spec, &cfg, &mut rng).expect("batch");
            let step = |decay: Option<WeightDecayConfig>| {
                let out = muzero_loss(&net, &spec, &BatchTensors::new(&batch, &device), &cfg.loss);
                let mut g = GradientsParams::from_grads(out.total.backward(), &net);
                clip_global_norm(&net, &mut g, cfg.grad_clip_norm);
                let optim = AdamConfig::new().with_weight_decay(decay).init();
                let mut optim = optim.from_bytes(state.clone()).expect("state");
                values(&optim.step(cfg.learning_rate, net.clone(), g))
            };
            let with = step(Some(WeightDecayConfig::new(1e-4)));
            let without = step(None);
            // The shrink: −⟨Δ, θ⟩/‖θ‖², Δ what the coupled term changed.
            let (mut moved, mut shrink) = (0.0f64, 0.0f64);
            for (id, t0) in &theta {
                for ((a, b), t) in with[id].iter().zip(&without[id]).zip(t0) {
                    let d = f64::from(a - b);
                    moved += d * d;
                    shrink -= d * f64::from(*t);
                }
            }
            println!(
                "{env:?}, update {}, batch {trial}: ‖θ‖ = {norm:.2}; the coupled 1e-4 shrank θ by {:.3e} of ‖θ‖ and moved it by {:.3e}",
                t.updates(),
                shrink / (norm * norm),
                moved.sqrt() / norm
            );
        }
    }
}
