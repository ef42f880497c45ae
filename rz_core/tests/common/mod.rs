//! Helpers shared by the Reanalyse test files.

use burn::module::Module;
use rz_core::config::TrainConfig;
use rz_core::net::MuZeroNet;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::NoAttack;
use rz_core::replay::Episode;
use rz_core::train::{Collector, net_spec};

/// An untrained model for `cfg` and at least `min_episodes` finished episodes it collected
/// (clean observations, `steps` environment steps per collect call).
pub fn collected(
    cfg: &TrainConfig,
    steps: usize,
    min_episodes: usize,
) -> (BurnModel, Vec<Episode>) {
    let spec = net_spec(cfg);
    let device = cfg.backend.device().expect("flex");
    let net = MuZeroNet::new(&spec, &device.clone().autodiff());
    let mut model = BurnModel::new(net.valid(), spec, device);
    let k = cfg.search.num_sampled_actions as usize;
    let mut c = Collector::new(cfg.env, cfg.num_envs, 1, k, |_| Box::new(NoAttack));
    let mut eps = Vec::new();
    while eps.len() < min_episodes {
        eps.extend(
            c.collect(&mut model, &cfg.search, steps, 1.0)
                .expect("collect"),
        );
    }
    (model, eps)
}
