//! The training loop of Sampled MuZero: a collector thread acting with a snapshot of the
//! weights while the learner thread updates them, joined at every iteration so the run is
//! deterministic given its seed. No files or clocks: the CLI reads the reports and writes
//! checkpoints and metrics.

pub mod collect;
pub mod learner;

pub use collect::{Collector, EvalOutcome, evaluate, purpose};
pub use learner::{Learner, UpdateStats};

use burn::module::Module;
use burn::tensor::Bytes;

use crate::config::TrainConfig;
use crate::error::CoreError;
use crate::net::infer::BurnModel;
use crate::net::{MuZeroNet, NetSpec};
use crate::perturb::{Attacker, NoAttack};
use crate::replay::ReplayBuffer;
use crate::rng::{splitmix64, stream};

/// What one iteration did.
#[derive(Clone, Debug, Default)]
pub struct IterationReport {
    /// Environment steps so far.
    pub env_steps: u64,
    /// Learner updates so far.
    pub updates: u64,
    /// Mean statistics of this iteration's updates (none before replay is warm).
    pub stats: Option<UpdateStats>,
    /// Returns of the collector episodes that finished in this iteration.
    pub returns: Vec<f64>,
}

/// The network spec of `cfg`'s environment.
pub fn net_spec(cfg: &TrainConfig) -> NetSpec {
    let probe = cfg.env.make();
    NetSpec {
        config: cfg.net.clone(),
        obs_dim: probe.observation_dim(),
        action_space: probe.action_space(),
    }
}

/// A training run in memory.
pub struct Trainer {
    cfg: TrainConfig,
    spec: NetSpec,
    learner: Learner,
    collector: Collector,
    actor: BurnModel,
    buffer: ReplayBuffer,
    env_steps: u64,
}

impl Trainer {
    /// A fresh run: weights initialised from the seed, empty replay.
    pub fn new(cfg: TrainConfig) -> Result<Self, CoreError> {
        cfg.validate()?;
        let spec = net_spec(&cfg);
        let device = cfg.backend.device()?;
        device.seed(splitmix64(cfg.seed ^ purpose::INIT));
        let train_device = device.clone().autodiff();
        let net = MuZeroNet::new(&spec, &train_device);
        let actor = BurnModel::new(net.valid(), spec.clone(), device);
        let learner = Learner::new(
            net,
            spec.clone(),
            train_device,
            &cfg,
            stream(cfg.seed, purpose::LEARNER, 0),
        );
        let collector = Collector::new(
            cfg.env,
            cfg.num_envs,
            cfg.seed,
            cfg.search.num_sampled_actions as usize,
            |_| Box::new(NoAttack) as Box<dyn Attacker>,
        );
        Ok(Self {
            buffer: ReplayBuffer::new(cfg.replay_capacity),
            cfg,
            spec,
            learner,
            collector,
            actor,
            env_steps: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// The network spec.
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// The learner (network and optimiser state, for checkpoints).
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// Environment steps so far.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Whether the budget is spent.
    pub fn finished(&self) -> bool {
        self.env_steps >= self.cfg.env_steps
    }

    /// Continues from saved weights (on the training device, see [`Self::train_device`]),
    /// optimiser state and counters. Replay starts empty and refills before updates resume.
    pub fn restore(
        &mut self,
        net: MuZeroNet,
        optim: Bytes,
        env_steps: u64,
        updates: u64,
    ) -> Result<(), CoreError> {
        self.learner.restore(net, optim, updates)?;
        self.actor.set_net(self.learner.inference_net());
        self.env_steps = env_steps;
        Ok(())
    }

    /// The autodiff device the learner trains on.
    pub fn train_device(&self) -> Result<burn::tensor::Device, CoreError> {
        Ok(self.cfg.backend.device()?.autodiff())
    }

    /// One iteration: collect `steps_per_iteration` steps with the current snapshot while the
    /// learner catches up with its update budget on the replay as it was, then merge.
    pub fn iterate(&mut self) -> Result<IterationReport, CoreError> {
        let cfg = &self.cfg;
        let remaining = cfg.env_steps.saturating_sub(self.env_steps) as usize;
        let steps = cfg.steps_per_iteration.min(remaining.max(1));
        let progress = self.env_steps as f64 / cfg.env_steps as f64;
        let temperature = cfg.temperature(progress);
        let n_updates = if self.buffer.steps() >= cfg.min_replay_steps {
            let learnable =
                self.env_steps.saturating_sub(cfg.min_replay_steps as u64) + steps as u64;
            let target = (f64::from(cfg.updates_per_env_step) * learnable as f64) as u64;
            target.saturating_sub(self.learner.updates())
        } else {
            0
        };
        let (collector, actor, learner, buffer) = (
            &mut self.collector,
            &mut self.actor,
            &mut self.learner,
            &self.buffer,
        );
        let (episodes, stats) = std::thread::scope(|s| {
            let handle = s.spawn(|| collector.collect(actor, &cfg.search, steps, temperature));
            let mut stats = Vec::with_capacity(n_updates as usize);
            let mut err = None;
            for _ in 0..n_updates {
                match learner.update(buffer, cfg) {
                    Ok(Some(st)) => stats.push(st),
                    Ok(None) => break,
                    Err(e) => {
                        err = Some(e);
                        break;
                    }
                }
            }
            let episodes = handle
                .join()
                .unwrap_or_else(|_| Err(CoreError::Backend("collector thread panicked".into())));
            (episodes, err.map_or(Ok(stats), Err))
        });
        let episodes = episodes?;
        let stats = stats?;
        // The collector finishes whole batched steps, so it may overshoot by < num_envs.
        let collected = steps.div_ceil(self.cfg.num_envs) * self.cfg.num_envs;
        for ep in episodes {
            self.buffer.push(ep);
        }
        self.env_steps += collected as u64;
        self.actor.set_net(self.learner.inference_net());
        Ok(IterationReport {
            env_steps: self.env_steps,
            updates: self.learner.updates(),
            stats: UpdateStats::mean(&stats),
            returns: self.collector.take_returns(),
        })
    }

    /// Greedy evaluation of the current weights on clean observations.
    pub fn evaluate(&mut self, episodes: usize, seed: u64) -> Result<EvalOutcome, CoreError> {
        evaluate(
            &mut self.actor,
            self.cfg.env,
            episodes,
            seed,
            &self.cfg.search,
            |_| Box::new(NoAttack),
        )
    }
}

/// Builds the search model of a trained network for `env` (used by evaluation and the nodes).
pub fn inference_model(
    net: MuZeroNet,
    spec: NetSpec,
    backend: crate::net::backend::Backend,
) -> Result<BurnModel, CoreError> {
    Ok(BurnModel::new(net, spec, backend.device()?))
}
