//! `value_bootstrap = "target-net"` through a whole (tiny) run: the learner's target network
//! is copied from θ every `target_net_interval` updates, the run is reproducible from its seed,
//! and it trains differently from the stored-search-value bootstrap (the option is wired, not
//! ignored). The targets themselves are checked by hand in `replay` and `train::target`.

use burn::module::Module;
use rz_core::config::Algo;
use rz_core::config::{TrainConfig, ValueBootstrap};
use rz_core::env::EnvKind;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::{Epsilon, noise_attacker};
use rz_core::search::{Inference, Model};
use rz_core::train::{AttackerFactory, LearnerKind, Trainer};

fn cfg(bootstrap: ValueBootstrap) -> TrainConfig {
    let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 0, 600);
    cfg.min_replay_steps = 200;
    cfg.search.num_simulations = 4;
    cfg.batch_size = 16;
    cfg.value_bootstrap = bootstrap;
    cfg.target_net_interval = 7;
    cfg
}

/// The trained network's value and policy at a fixed observation, and the learner's update
/// count and last target copy.
fn train(bootstrap: ValueBootstrap) -> (Vec<f32>, u64, Option<u64>) {
    let mut t = Trainer::new(cfg(bootstrap), None).expect("trainer");
    while !t.finished() {
        t.iterate().expect("iterate");
    }
    let LearnerKind::Plain(l) = t.learner() else {
        panic!("smuzero trains the plain learner");
    };
    let device = t.train_device().expect("device").without_autodiff();
    let mut model = BurnModel::new(l.net().valid(), t.spec().clone(), device);
    let mut out = Inference::default();
    model
        .initial(&[0.01, -0.2, 0.03, 0.1], 1, &mut out)
        .expect("inference");
    let outputs = [out.value, out.policy].concat();
    (outputs, l.updates(), l.target_copied_at())
}

#[test]
fn target_net_runs_copy_theta_on_schedule_reproducibly_and_differ_from_search() {
    let (a, updates, copied) = train(ValueBootstrap::TargetNet);
    assert!(updates > 20, "the run updates ({updates})");
    // Made at update 0, copied at every multiple of 7 since: the last copy is the largest
    // multiple of 7 below the count (the copy happens before that update).
    assert_eq!(copied, Some((updates - 1) / 7 * 7));
    let (again, ..) = train(ValueBootstrap::TargetNet);
    assert_eq!(a, again, "same seed, same network");
    let (search, _, none) = train(ValueBootstrap::Search);
    assert_eq!(none, None, "no target network with the stored bootstrap");
    assert_ne!(a, search, "the bootstrap changes what is learned");
}

#[test]
fn robustzero_bootstraps_both_buffers_from_its_target_network() {
    let mut cfg = cfg(ValueBootstrap::TargetNet);
    cfg.algo = Algo::Robustzero;
    cfg.robust.eps = 0.05;
    let eps = Epsilon::new(0.05).expect("valid");
    let worst: AttackerFactory =
        Box::new(move |_| noise_attacker("uniform", eps).expect("known mode"));
    let mut t = Trainer::new(cfg, Some(worst)).expect("trainer");
    while !t.finished() {
        t.iterate().expect("iterate");
    }
    let LearnerKind::Robust(l) = t.learner() else {
        panic!("robustzero trains the robust learner");
    };
    let updates = l.updates();
    assert!(updates > 20, "the run updates ({updates})");
    assert_eq!(l.target_copied_at(), Some((updates - 1) / 7 * 7));
}
