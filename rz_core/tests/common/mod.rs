//! Helpers shared by the integration test files: a tiny training config and collected episodes.
#![allow(dead_code)]

use burn::module::Module;
use rz_core::config::TrainConfig;
use rz_core::env::{EnvFactory, EnvKind, NativeEnvs};
use rz_core::net::MuZeroNet;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::NoAttack;
use rz_core::replay::Episode;
use rz_core::train::reanalyse::ReanalyseTargets;
use rz_core::train::{Collector, net_spec, purpose};

/// `env`'s defaults shrunk to test size: 2 environments, batch 16, width-16 networks, 6
/// simulations over 4 sampled actions (none uniform), 1 evaluation episode, online Reanalyse
/// off (tests that want it switch it on).
pub fn tiny(env: EnvKind, seed: u64, env_steps: u64) -> TrainConfig {
    let mut cfg = TrainConfig::for_env(env, seed, env_steps);
    cfg.batch_size = 16;
    cfg.num_envs = 2;
    cfg.net.latent_dim = 16;
    cfg.net.hidden = 16;
    cfg.net.head_hidden = 16;
    cfg.search.num_simulations = 6;
    cfg.search.num_sampled_actions = 4;
    cfg.search.root_uniform_samples = 0;
    cfg.reanalyse_steps_per_iteration = 0;
    cfg.reanalyse_targets = ReanalyseTargets::All;
    cfg.eval_episodes = 1;
    cfg
}

/// An untrained model for `cfg` and at least `min_episodes` finished episodes it collected
/// (clean observations, `steps` environment steps per collect call).
pub fn collected(
    cfg: &TrainConfig,
    steps: usize,
    min_episodes: usize,
) -> (BurnModel, Vec<Episode>) {
    let spec = net_spec(cfg).expect("native");
    let device = cfg.backend.device().expect("flex");
    // Seeded: unseeded, the weights were whatever the tests run before left in the backend's
    // global stream, so they changed with the test order.
    let train = device.clone().autodiff();
    let net = rz_core::net::backend::seeded(&device, 3, || MuZeroNet::new(&spec, &train));
    let mut model = BurnModel::new(net.valid(), spec, device);
    let k = cfg.search.num_sampled_actions as usize;
    let env = NativeEnvs
        .make(&cfg.env, cfg.num_envs, 1, purpose::COLLECT_ENV)
        .expect("envs");
    let mut c = Collector::new(env, 1, k, |_| Box::new(NoAttack));
    let mut eps = Vec::new();
    while eps.len() < min_episodes {
        eps.extend(
            c.collect(&mut model, &cfg.search, steps, 1.0)
                .expect("collect"),
        );
    }
    (model, eps)
}
