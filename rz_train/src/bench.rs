//! `rz_train bench`: search, self-play, learner and network-forward throughput in the
//! Pendulum setting (K = 20, 50 simulations, learner batch 256), written as JSON, and with
//! `--gym ID` self-play on gymnasium environments beside their worker's own rate. Each figure
//! runs for a fixed wall-clock slice so the whole benchmark stays under 30 s.

use burn::module::Module;
use serde::Serialize;
use std::time::{Duration, Instant};

use crate::bench_sweep::timed;
use crate::error::TrainError;
use rz_core::config::{TrainConfig, ValueBootstrap};
use rz_core::env::{EnvKind, EnvSpec, NativeVecEnv};
use rz_core::net::MuZeroNet;
use rz_core::net::backend::Backend;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::NoAttack;
use rz_core::replay::ReplayBuffer;
use rz_core::rng::stream;
use rz_core::search::{Inference, Model};
use rz_core::space::Action;
use rz_core::train::{Collector, Learner, net_spec, purpose};

/// The benchmark's output.
#[derive(Debug, Serialize)]
pub struct BenchReport {
    /// Simulations per second, one tree per search call.
    pub mcts_sims_per_s_batch1: f64,
    /// Simulations per second (all trees counted), 16 trees per call.
    pub mcts_sims_per_s_batch16: f64,
    /// Environment steps per second of the 8-environment collector (search included).
    pub selfplay_env_steps_per_s: f64,
    /// Learner updates per second at batch 256, unroll 5.
    pub learner_updates_per_s: f64,
    /// The same with the value targets bootstrapped by a target network (`value_bootstrap =
    /// "target-net"`, the gymnasium default): one more batched initial inference per update.
    pub learner_updates_per_s_target_net: f64,
    /// Median µs of one recurrent inference (dynamics + prediction) at batch 1.
    pub net_forward_us_batch1: f64,
    /// Median µs of one recurrent inference at batch 16.
    pub net_forward_us_batch16: f64,
    /// Backend name.
    pub backend: String,
    /// Latent width.
    pub latent: usize,
    /// Hidden and head width.
    pub hidden: usize,
    /// Sampled actions per node.
    pub k: u32,
    /// Simulations per search.
    pub simulations: u32,
    /// Build profile of this binary.
    pub profile: String,
    /// Self-play on gymnasium environments (`--gym`), when asked for.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub gym: Vec<GymSelfplay>,
}

/// Self-play on a gymnasium environment hosted by an `rz_gym` worker, beside the worker's
/// own stepping rate (fixed actions through the same framing, no search), which bounds it.
#[derive(Debug, Serialize)]
pub struct GymSelfplay {
    /// The gymnasium id.
    pub env: String,
    /// Copies in the worker's vector env.
    pub num_envs: usize,
    /// Sampled actions per node.
    pub k: u32,
    /// Simulations per search.
    pub simulations: u32,
    /// Environment steps per second of the collector (batched search + worker step).
    pub selfplay_env_steps_per_s: f64,
    /// Environment steps per second of the worker alone.
    pub worker_env_steps_per_s: f64,
    /// Share of self-play wall time spent waiting for the worker (worker rate bound).
    pub worker_share: f64,
}

/// Measures [`GymSelfplay`] on `id` with a fresh network of width `latent`.
pub fn run_gym(
    id: &str,
    backend: Backend,
    latent: usize,
    slice: Duration,
) -> Result<GymSelfplay, TrainError> {
    let spec = EnvSpec::parse(&format!("gym:{id}"), None)?;
    let mut cfg = TrainConfig::for_spec(spec.clone(), 0, 1_000_000);
    cfg.backend = backend;
    (cfg.net.latent_dim, cfg.net.hidden, cfg.net.head_hidden) = (latent, latent, latent);
    let factory = crate::envs::factory();
    let n = cfg.num_envs;
    let mut env = factory.make(&spec, n, 0, purpose::COLLECT_ENV)?;
    let space = env.action_space().clone();
    let fixed = vec![
        Action {
            continuous: vec![0.0; space.continuous_dim()],
            discrete: vec![0; space.discrete_dim()],
        };
        n
    ];
    let worker = timed(slice, || {
        env.step(&fixed)?;
        Ok(n as u64)
    })?;
    let env = factory.make(&spec, n, 1, purpose::COLLECT_ENV)?;
    let net_spec = rz_core::train::net_spec_of(&cfg, env.as_ref());
    let device = backend.device()?;
    let net = MuZeroNet::new(&net_spec, &device);
    let mut model = BurnModel::new(net, net_spec, device);
    let k = cfg.search.num_sampled_actions as usize;
    let mut collector = Collector::new(env, 0, k, |_| Box::new(NoAttack));
    let selfplay = timed(slice, || {
        collector.collect(&mut model, &cfg.search, 64, 1.0)?;
        Ok(64)
    })?;
    Ok(GymSelfplay {
        env: id.to_string(),
        num_envs: n,
        k: cfg.search.num_sampled_actions,
        simulations: cfg.search.num_simulations,
        selfplay_env_steps_per_s: selfplay,
        worker_env_steps_per_s: worker,
        worker_share: selfplay / worker,
    })
}

/// Runs the benchmark with the given backend, latent width and time slice per figure.
pub fn run(backend: Backend, latent: usize, slice: Duration) -> Result<BenchReport, TrainError> {
    // The benchmark's fixed setting (K = 20, 50 simulations, no uniform root children), so its
    // figures stay comparable across commits; Pendulum training defaults to 200 simulations.
    let cfg = crate::bench_sweep::config(backend, latent);
    let spec = net_spec(&cfg)?;
    let device = backend.device()?;
    let train_device = device.clone().autodiff();
    let net = MuZeroNet::new(&spec, &train_device);
    let mut model = BurnModel::new(net.valid(), spec.clone(), device);
    let search_cfg = cfg.search.clone();
    let obs_dim = spec.obs_dim;
    let sims_rate = crate::bench_sweep::sims_rate;
    let b1 = sims_rate(&mut model, obs_dim, &search_cfg, 1, slice)?;
    let b16 = sims_rate(&mut model, obs_dim, &search_cfg, 16, slice)?;
    let fwd1 = forward_us(&mut model, 1, slice / 2)?;
    let fwd16 = forward_us(&mut model, 16, slice / 2)?;
    let (selfplay, buffer) = selfplay(&mut model, &search_cfg, slice)?;
    // Each learner starts from the same weights on the same buffer.
    let learner_rate = |cfg: &TrainConfig| {
        let mut learner = Learner::new(
            net.clone(),
            spec.clone(),
            train_device.clone(),
            cfg,
            stream(2, 0, 0),
        );
        timed(slice * 2, || {
            learner.update(&buffer, cfg)?;
            Ok(1)
        })
    };
    let updates = learner_rate(&cfg)?;
    let updates_target = learner_rate(&TrainConfig {
        value_bootstrap: ValueBootstrap::TargetNet,
        ..cfg.clone()
    })?;
    Ok(BenchReport {
        mcts_sims_per_s_batch1: b1,
        mcts_sims_per_s_batch16: b16,
        selfplay_env_steps_per_s: selfplay,
        learner_updates_per_s: updates,
        learner_updates_per_s_target_net: updates_target,
        net_forward_us_batch1: fwd1,
        net_forward_us_batch16: fwd16,
        backend: backend.name().into(),
        latent,
        hidden: latent,
        k: search_cfg.num_sampled_actions,
        simulations: search_cfg.num_simulations,
        profile: if cfg!(debug_assertions) {
            "dev (opt-level 3, debug assertions)".into()
        } else {
            "release".into()
        },
        gym: Vec::new(),
    })
}

/// Median µs of one recurrent inference at `batch`, over `slice`.
fn forward_us(model: &mut BurnModel, batch: usize, slice: Duration) -> Result<f64, TrainError> {
    let latent = model.latent_dim();
    let l = vec![0.1f32; batch * latent];
    let a = vec![0.2f32; batch * model.action_space().encoding_dim()];
    let mut inf = Inference::default();
    let mut samples = Vec::new();
    let start = Instant::now();
    while start.elapsed() < slice {
        let t = Instant::now();
        model.recurrent(&l, &a, batch, &mut inf)?;
        samples.push(t.elapsed().as_secs_f64() * 1e6);
    }
    samples.sort_by(f64::total_cmp);
    Ok(samples[samples.len() / 2])
}

/// Env steps per second of the 8-environment Pendulum collector over `slice`, and the replay
/// it filled (at least one episode, for the learner).
fn selfplay(
    model: &mut BurnModel,
    search_cfg: &rz_core::search::SearchConfig,
    slice: Duration,
) -> Result<(f64, ReplayBuffer), TrainError> {
    let env = NativeVecEnv::new(EnvKind::Pendulum, 8, 0, purpose::COLLECT_ENV)?;
    let k = search_cfg.num_sampled_actions as usize;
    let mut collector = Collector::new(Box::new(env), 0, k, |_| Box::new(NoAttack));
    let mut buffer = ReplayBuffer::new(100_000);
    let rate = timed(slice, || {
        for ep in collector.collect(model, search_cfg, 64, 1.0)? {
            buffer.push(ep);
        }
        Ok(64)
    })?;
    // Make sure the learner has data even if the slice was too short for a whole episode.
    while buffer.steps() == 0 {
        for ep in collector.collect(model, search_cfg, 256, 1.0)? {
            buffer.push(ep);
        }
    }
    Ok((rate, buffer))
}
