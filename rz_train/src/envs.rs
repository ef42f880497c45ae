//! The environments rz_train runs: the native ones in-process, any gymnasium id in `rz_gym`
//! workers of the project's venv (`RZ_PYTHON`, else the cache's venv).

use std::sync::Arc;

use rz_core::CoreError;
use rz_core::config::TrainConfig;
use rz_core::env::EnvFactory;
use rz_core::net::NetSpec;
use rz_gym::GymEnvs;

/// The factory every command makes its environments with.
pub fn factory() -> Arc<dyn EnvFactory> {
    Arc::new(GymEnvs::default())
}

/// The network spec of `cfg`'s environment; a gymnasium one is asked for its spaces (one
/// copy in a worker, closed again).
pub fn net_spec(cfg: &TrainConfig) -> Result<NetSpec, CoreError> {
    if !cfg.env.is_gym() {
        return rz_core::train::net_spec(cfg);
    }
    let probe = factory().make(&cfg.env, 1, cfg.seed, 0)?;
    Ok(rz_core::train::net_spec_of(cfg, probe.as_ref()))
}
