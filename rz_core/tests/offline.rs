//! Reanalyse and the offline trainer: re-searched targets replace recorded ones with the
//! collector's layout, the Bellman bootstrap of truncated episodes, and an offline run that
//! trains from given episodes without collecting.

mod common;

use common::collected;
use rz_core::config::{Algo, OfflineConfig, TrainConfig};
use rz_core::env::EnvKind;
use rz_core::replay::Episode;
use rz_core::rng::stream;
use rz_core::search::SearchOptions;
use rz_core::train::Trainer;
use rz_core::train::reanalyse::{
    ReanalyseOptions, ReanalyseScratch, ReanalyseTargets, bellman_final_value, reanalyse_episode,
};

const NO_NOISE: ReanalyseOptions = ReanalyseOptions {
    search: SearchOptions {
        add_exploration_noise: false,
    },
    targets: ReanalyseTargets::All,
};

fn tiny(env: EnvKind) -> TrainConfig {
    common::tiny(env, 3, 1000)
}

#[test]
fn reanalyse_rewrites_targets_in_the_collector_layout() {
    let cfg = tiny(EnvKind::Pendulum);
    let (mut model, eps) = collected(&cfg, 200, 2);
    let k = cfg.search.num_sampled_actions as usize;
    let mut ep = eps[0].clone();
    let t = ep.len();
    // Spoil every target; lengths stay as recorded.
    ep.root_values.iter_mut().for_each(|v| *v = 999.0);
    ep.child_policy.iter_mut().for_each(|p| *p = 0.0);
    let mut rng = stream(0, 10, 0);
    let mut scratch = ReanalyseScratch::default();
    reanalyse_episode(
        &mut model,
        &mut ep,
        3,
        &cfg.search,
        NO_NOISE,
        &mut rng,
        &mut scratch,
    )
    .expect("reanalyse");
    assert_eq!(ep.root_values.len(), t);
    assert_eq!(ep.child_c.len(), t * k);
    assert_eq!(ep.child_policy.len(), t * k);
    assert!(ep.root_values.iter().all(|v| v.is_finite() && *v != 999.0));
    for row in ep.child_policy.chunks(k) {
        let s: f32 = row.iter().sum();
        assert!((s - 1.0).abs() < 1e-4, "visit policy sums to {s}");
    }
    assert!(ep.child_c.iter().all(|x| (-1.0..=1.0).contains(x)));
    // Pendulum always truncates: the bootstrap follows the Bellman identity.
    assert!(!ep.terminated);
    let expected = (ep.root_values[t - 1] - ep.rewards[t - 1]) / cfg.search.discount;
    assert!((ep.final_value - expected).abs() < 1e-5);
    // Observation lengths that do not fit are an error, not a panic.
    let mut bad = ep.clone();
    bad.obs.pop();
    assert!(
        reanalyse_episode(
            &mut model,
            &mut bad,
            3,
            &cfg.search,
            NO_NOISE,
            &mut rng,
            &mut scratch
        )
        .is_err()
    );
}

#[test]
fn value_only_reanalyse_keeps_the_recorded_policy_targets() {
    let cfg = tiny(EnvKind::Pendulum);
    let (mut model, eps) = collected(&cfg, 200, 2);
    let recorded = eps[0].clone();
    let mut ep = recorded.clone();
    ep.root_values.iter_mut().for_each(|v| *v = 999.0);
    ep.final_value = 999.0;
    let options = ReanalyseOptions {
        targets: ReanalyseTargets::Values,
        ..NO_NOISE
    };
    let mut scratch = ReanalyseScratch::default();
    reanalyse_episode(
        &mut model,
        &mut ep,
        3,
        &cfg.search,
        options,
        &mut stream(0, 10, 0),
        &mut scratch,
    )
    .expect("reanalyse");
    assert_eq!(ep.root_values.len(), recorded.len());
    assert!(ep.root_values.iter().all(|v| v.is_finite() && *v != 999.0));
    let t = ep.len();
    let expected = (ep.root_values[t - 1] - ep.rewards[t - 1]) / cfg.search.discount;
    assert!((ep.final_value - expected).abs() < 1e-5);
    assert_eq!(ep.child_c, recorded.child_c);
    assert_eq!(ep.child_d, recorded.child_d);
    assert_eq!(ep.child_policy, recorded.child_policy);
    // The same search with every target refreshed does change the policy targets.
    let mut all = recorded.clone();
    reanalyse_episode(
        &mut model,
        &mut all,
        3,
        &cfg.search,
        NO_NOISE,
        &mut stream(0, 10, 0),
        &mut scratch,
    )
    .expect("reanalyse");
    assert_ne!(all.child_c, recorded.child_c);
    assert_eq!(all.root_values, ep.root_values);
}

#[test]
fn bellman_bootstrap_by_hand() {
    let ep = Episode {
        rewards: vec![-1.0, -2.0],
        root_values: vec![-10.0, -8.0],
        ..Episode::default()
    };
    // (v_{T-1} - r_{T-1}) / gamma = (-8 + 2) / 0.5
    assert_eq!(bellman_final_value(&ep, 0.5), -12.0);
    assert_eq!(bellman_final_value(&Episode::default(), 0.997), 0.0);
}

#[test]
fn offline_trainer_updates_without_collecting() {
    let mut cfg = tiny(EnvKind::Cartpole);
    let (_, eps) = collected(&cfg, 64, 2);
    let steps: usize = eps.iter().map(Episode::len).sum();
    let mut off = OfflineConfig::new(10);
    off.updates_per_iteration = 4;
    off.reanalyse_steps_per_iteration = 16;
    cfg.offline = Some(off);
    let mut trainer = Trainer::offline(cfg.clone(), Vec::new(), eps.clone()).expect("offline");
    assert!(trainer.is_offline());
    assert_eq!(trainer.env_steps(), steps as u64);
    assert_eq!(trainer.budget(), 10);
    let mut iterations = 0;
    while !trainer.finished() {
        let r = trainer.iterate().expect("iterate");
        assert!(r.stats.is_some(), "plain learner statistics");
        assert!(r.returns.is_empty(), "nothing is collected offline");
        iterations += 1;
    }
    assert_eq!((trainer.updates(), iterations), (10, 3));
    assert_eq!(trainer.env_steps(), steps as u64, "data size unchanged");

    // RobustZero needs the worst-case buffer unless the only-rc ablation drops it.
    let mut rz = cfg.clone();
    rz.algo = Algo::Robustzero;
    let err = Trainer::offline(rz.clone(), Vec::new(), eps.clone())
        .err()
        .expect("no D_WC");
    assert!(err.to_string().contains("worst-case"), "{err}");
    rz.robust.ablation = Some(rz_core::robust::Ablation::OnlyRc);
    assert!(Trainer::offline(rz, Vec::new(), eps).is_ok());
    // Without offline settings it is a configuration error.
    let mut online = cfg;
    online.offline = None;
    assert!(Trainer::offline(online, Vec::new(), Vec::new()).is_err());
}
