//! `rz_train bench --sweep`: scaling curves of the core (issue 32) in the Pendulum setting of
//! `rz_train bench` (K = 20, no uniform root children, learner unroll 5): search throughput
//! against batch, simulations, latent width and root rule, and learner updates per second
//! against batch (one thread, and split over two) and latent width. One fresh network per width; each point runs for one
//! wall-clock slice.

use serde::Serialize;
use std::time::{Duration, Instant};

use crate::error::TrainError;
use rz_core::config::TrainConfig;
use rz_core::env::{EnvKind, NativeVecEnv};
use rz_core::net::MuZeroNet;
use rz_core::net::backend::Backend;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::NoAttack;
use rz_core::replay::ReplayBuffer;
use rz_core::rng::stream;
use rz_core::search::{RootRule, SearchArena, SearchConfig, SearchOptions, search};
use rz_core::train::{Collector, Learner, net_spec, purpose};

/// Batches of the search-throughput curve (trees per call).
pub const BATCHES: [usize; 7] = [1, 2, 4, 8, 16, 32, 64];
/// Simulation budgets of the search curve (batch 1).
pub const SIMULATIONS: [u32; 6] = [8, 16, 50, 100, 200, 400];
/// Latent (= hidden) widths.
pub const LATENTS: [usize; 4] = [32, 64, 128, 256];
/// Learner batch sizes.
pub const LEARNER_BATCHES: [usize; 5] = [32, 64, 128, 256, 512];

/// One point of a curve.
#[derive(Debug, Serialize)]
pub struct Point {
    /// The swept value (batch, simulations or width).
    pub x: u64,
    /// Simulations per second (all trees counted), or learner updates per second.
    pub rate: f64,
}

/// The curves.
#[derive(Debug, Serialize)]
pub struct SweepReport {
    /// Simulations/s against trees per call (50 simulations, latent 128, pUCT).
    pub sims_per_s_by_batch: Vec<Point>,
    /// Simulations/s against the budget (batch 1, latent 128), pUCT.
    pub sims_per_s_by_simulations_puct: Vec<Point>,
    /// The same with the Gumbel root.
    pub sims_per_s_by_simulations_gumbel: Vec<Point>,
    /// Simulations/s against latent width (batch 1, 50 simulations).
    pub sims_per_s_by_latent: Vec<Point>,
    /// Learner updates/s against batch size (latent 128).
    pub learner_updates_per_s_by_batch: Vec<Point>,
    /// The same with each update split over 2 threads (`learner_threads` 2).
    pub learner_updates_per_s_by_batch_2threads: Vec<Point>,
    /// Learner updates/s against latent width (batch 256).
    pub learner_updates_per_s_by_latent: Vec<Point>,
    /// Backend name.
    pub backend: String,
    /// Sampled actions per node.
    pub k: u32,
    /// Seconds per point.
    pub slice_s: f64,
}

/// The benchmark's Pendulum configuration with `latent`-wide networks: K = 20, 50
/// simulations, no uniform root children (also `rz_train bench`'s).
pub fn config(backend: Backend, latent: usize) -> TrainConfig {
    let mut cfg = TrainConfig::for_env(EnvKind::Pendulum, 0, 1_000_000);
    cfg.search.num_simulations = 50;
    cfg.search.root_uniform_samples = 0;
    cfg.backend = backend;
    (cfg.net.latent_dim, cfg.net.hidden, cfg.net.head_hidden) = (latent, latent, latent);
    cfg
}

/// Simulations per second of `batch` trees searched together with `search_cfg`.
pub fn sims_rate(
    model: &mut BurnModel,
    obs_dim: usize,
    search_cfg: &SearchConfig,
    batch: usize,
    slice: Duration,
) -> Result<f64, TrainError> {
    let obs: Vec<f32> = (0..batch * obs_dim)
        .map(|i| ((i % 7) as f32 - 3.0) * 0.3)
        .collect();
    let (mut rng, mut arena, mut out) = (stream(1, 0, 0), SearchArena::default(), Vec::new());
    let options = SearchOptions {
        add_exploration_noise: true,
    };
    let per_call = u64::from(search_cfg.num_simulations) * batch as u64;
    timed(slice, || {
        search(
            model, &obs, batch, search_cfg, options, &mut rng, &mut arena, &mut out,
        )?;
        Ok(per_call)
    })
}

/// Units of work per second of `f` (which returns the units it did) repeated for `slice`.
pub fn timed<F: FnMut() -> Result<u64, TrainError>>(
    slice: Duration,
    mut f: F,
) -> Result<f64, TrainError> {
    let start = Instant::now();
    let mut work = 0u64;
    while start.elapsed() < slice {
        work += f()?;
    }
    Ok(work as f64 / start.elapsed().as_secs_f64())
}

/// A fresh inference model of `cfg`'s size.
fn model(cfg: &TrainConfig) -> Result<(BurnModel, usize), TrainError> {
    let spec = net_spec(cfg)?;
    let device = cfg.backend.device()?;
    let net = MuZeroNet::new(&spec, &device);
    let obs_dim = spec.obs_dim;
    Ok((BurnModel::new(net, spec, device), obs_dim))
}

/// Learner updates per second at `batch` on a replay of self-played Pendulum episodes.
fn learner_rate(
    cfg: &TrainConfig,
    batch: usize,
    threads: usize,
    slice: Duration,
) -> Result<f64, TrainError> {
    let mut cfg = cfg.clone();
    cfg.batch_size = batch;
    cfg.learner_threads = threads;
    let spec = net_spec(&cfg)?;
    let train_device = cfg.backend.device()?.autodiff();
    let net = MuZeroNet::new(&spec, &train_device);
    let (mut actor, _) = model(&cfg)?;
    let env = NativeVecEnv::new(EnvKind::Pendulum, 8, 0, purpose::COLLECT_ENV)?;
    let k = cfg.search.num_sampled_actions as usize;
    let mut collector = Collector::new(Box::new(env), 0, k, |_| Box::new(NoAttack));
    let mut buffer = ReplayBuffer::new(100_000);
    let mut fast = cfg.search.clone();
    fast.num_simulations = 4;
    while buffer.steps() < 2 * batch {
        for ep in collector.collect(&mut actor, &fast, 256, 1.0)? {
            buffer.push(ep);
        }
    }
    let mut learner = Learner::new(net, spec, train_device, &cfg, stream(2, 0, 0));
    learner.update(&buffer, &cfg)?; // warm-up
    timed(slice, || {
        learner.update(&buffer, &cfg)?;
        Ok(1)
    })
}

/// Runs every curve with `slice` per point.
pub fn run(backend: Backend, slice: Duration) -> Result<SweepReport, TrainError> {
    let base = config(backend, 128);
    let (mut m, obs_dim) = model(&base)?;
    let mut by_batch = Vec::new();
    for b in BATCHES {
        let rate = sims_rate(&mut m, obs_dim, &base.search, b, slice)?;
        by_batch.push(Point { x: b as u64, rate });
    }
    let (mut puct, mut gumbel) = (Vec::new(), Vec::new());
    for sims in SIMULATIONS {
        let mut s = base.search.clone();
        s.num_simulations = sims;
        let rate = sims_rate(&mut m, obs_dim, &s, 1, slice)?;
        puct.push(Point {
            x: sims.into(),
            rate,
        });
        s.root = RootRule::Gumbel;
        let rate = sims_rate(&mut m, obs_dim, &s, 1, slice)?;
        gumbel.push(Point {
            x: sims.into(),
            rate,
        });
    }
    let (mut sims_latent, mut learn_latent) = (Vec::new(), Vec::new());
    for latent in LATENTS {
        let cfg = config(backend, latent);
        let (mut m, obs_dim) = model(&cfg)?;
        let rate = sims_rate(&mut m, obs_dim, &cfg.search, 1, slice)?;
        sims_latent.push(Point {
            x: latent as u64,
            rate,
        });
        let rate = learner_rate(&cfg, 256, 1, slice)?;
        learn_latent.push(Point {
            x: latent as u64,
            rate,
        });
    }
    let (mut learn_batch, mut learn_batch2) = (Vec::new(), Vec::new());
    for b in LEARNER_BATCHES {
        let rate = learner_rate(&base, b, 1, slice)?;
        learn_batch.push(Point { x: b as u64, rate });
        let rate = learner_rate(&base, b, 2, slice)?;
        learn_batch2.push(Point { x: b as u64, rate });
    }
    Ok(SweepReport {
        sims_per_s_by_batch: by_batch,
        sims_per_s_by_simulations_puct: puct,
        sims_per_s_by_simulations_gumbel: gumbel,
        sims_per_s_by_latent: sims_latent,
        learner_updates_per_s_by_batch: learn_batch,
        learner_updates_per_s_by_batch_2threads: learn_batch2,
        learner_updates_per_s_by_latent: learn_latent,
        backend: backend.name().into(),
        k: base.search.num_sampled_actions,
        slice_s: slice.as_secs_f64(),
    })
}
