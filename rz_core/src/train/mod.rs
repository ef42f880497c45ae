//! The training loop: collector threads acting with a snapshot of the weights while the
//! learner updates them, joined at every iteration so a run is deterministic given its seed.
//! S-MuZero and its perturbed baselines use one collector and the plain [`Learner`];
//! RobustZero uses a worst-case and a random-case collector, one buffer each, and the
//! [`RobustLearner`]. No files or clocks here: the CLI reads the reports and writes checkpoints.

pub mod collect;
pub mod learner;
pub mod robust;

pub use collect::{Collector, EvalOutcome, evaluate, purpose};
pub use learner::{Learner, UpdateStats};
pub use robust::{RobustLearner, RobustStats};

use burn::module::Module;
use burn::tensor::{Bytes, Device};

use crate::config::{Algo, TrainConfig};
use crate::error::CoreError;
use crate::net::consistency::{Consistency, RobustNet};
use crate::net::infer::BurnModel;
use crate::net::{MuZeroNet, NetSpec};
use crate::perturb::{Attacker, Epsilon, NoAttack, UniformNoise};
use crate::replay::ReplayBuffer;
use crate::rng::{splitmix64, stream};
use crate::robust::AdaptiveWeights;

/// Builds the attacker of collector environment `i`.
pub type AttackerFactory = Box<dyn Fn(usize) -> Box<dyn Attacker> + Send + Sync>;

/// What one iteration did.
#[derive(Clone, Debug, Default)]
pub struct IterationReport {
    /// Environment steps so far (all collectors).
    pub env_steps: u64,
    /// Learner updates so far.
    pub updates: u64,
    /// Mean S-MuZero statistics of this iteration's updates (plain learner).
    pub stats: Option<UpdateStats>,
    /// Mean RobustZero statistics of this iteration's updates (robust learner).
    pub robust: Option<RobustStats>,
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

/// The learner of a run.
pub enum LearnerKind {
    /// S-MuZero loss on one buffer.
    Plain(Box<Learner>),
    /// RobustZero on two buffers.
    Robust(Box<RobustLearner>),
}

impl LearnerKind {
    fn updates(&self) -> u64 {
        match self {
            Self::Plain(l) => l.updates(),
            Self::Robust(l) => l.updates(),
        }
    }

    fn inference_net(&self) -> MuZeroNet {
        match self {
            Self::Plain(l) => l.inference_net(),
            Self::Robust(l) => l.inference_net(),
        }
    }

    /// θ, the MuZero networks being trained.
    pub fn muzero(&self) -> &MuZeroNet {
        match self {
            Self::Plain(l) => l.net(),
            Self::Robust(l) => &l.net().mu,
        }
    }

    /// φ, when the run has a consistency module.
    pub fn consistency(&self) -> Option<&Consistency> {
        match self {
            Self::Plain(_) => None,
            Self::Robust(l) => Some(&l.net().ctr),
        }
    }

    /// Optimiser state bytes.
    pub fn optimizer_bytes(&self) -> Result<Bytes, CoreError> {
        match self {
            Self::Plain(l) => l.optimizer_bytes(),
            Self::Robust(l) => l.optimizer_bytes(),
        }
    }

    /// The adaptive weights (RobustZero only).
    pub fn weights(&self) -> Option<AdaptiveWeights> {
        match self {
            Self::Plain(_) => None,
            Self::Robust(l) => Some(l.weights()),
        }
    }
}

/// One collector and the buffer it fills.
struct Stream {
    collector: Collector,
    buffer: ReplayBuffer,
}

/// A training run in memory.
pub struct Trainer {
    cfg: TrainConfig,
    spec: NetSpec,
    learner: LearnerKind,
    /// For S-MuZero variants: the one stream. For RobustZero: D_WC then D_RC (either may be
    /// absent under the only-wc / only-rc ablations).
    wc: Option<Stream>,
    rc: Option<Stream>,
    actor: BurnModel,
    env_steps: u64,
}

impl Trainer {
    /// A fresh run. `worst_case` builds the worst-case attacker of each collector environment;
    /// it is required by `smuzero-worst` and `robustzero` (unless only-rc) and ignored otherwise.
    pub fn new(cfg: TrainConfig, worst_case: Option<AttackerFactory>) -> Result<Self, CoreError> {
        cfg.validate()?;
        let spec = net_spec(&cfg);
        let device = cfg.backend.device()?;
        device.seed(splitmix64(cfg.seed ^ purpose::INIT));
        let train_device = device.clone().autodiff();
        let mu = MuZeroNet::new(&spec, &train_device);
        let actor = BurnModel::new(mu.valid(), spec.clone(), device);
        let rng = stream(cfg.seed, purpose::LEARNER, 0);
        let k = cfg.search.num_sampled_actions as usize;
        let eps = Epsilon::new(cfg.robust.eps)?;
        let make = |attacker: AttackerFactory, offset: u64| Stream {
            collector: Collector::new(
                cfg.env,
                cfg.num_envs,
                cfg.seed.wrapping_add(offset),
                k,
                |i| attacker(i),
            ),
            buffer: ReplayBuffer::new(cfg.replay_capacity),
        };
        let uniform: AttackerFactory = Box::new(move |_| Box::new(UniformNoise(eps)));
        let need_wc = match cfg.algo {
            Algo::SmuzeroWorst => true,
            Algo::Robustzero => cfg.robust.uses_wc(),
            Algo::Smuzero | Algo::SmuzeroRandom => false,
        };
        let wc_factory = if need_wc {
            Some(worst_case.ok_or(CoreError::InvalidConfig {
                field: "adversary",
                value: "none".into(),
                reason: "this algorithm collects under a worst-case attacker: give one (--adversary)",
            })?)
        } else {
            None
        };
        let plain = |mu, rng| {
            LearnerKind::Plain(Box::new(Learner::new(
                mu,
                spec.clone(),
                train_device.clone(),
                &cfg,
                rng,
            )))
        };
        let (learner, wc, rc) = match cfg.algo {
            Algo::Smuzero => {
                let none: AttackerFactory = Box::new(|_| Box::new(NoAttack));
                (plain(mu, rng), None, Some(make(none, 0)))
            }
            Algo::SmuzeroRandom => (plain(mu, rng), None, Some(make(uniform, 0))),
            Algo::SmuzeroWorst => (plain(mu, rng), wc_factory.map(|f| make(f, 0)), None),
            Algo::Robustzero => {
                let r = &cfg.robust;
                let ctr = Consistency::new(
                    spec.config.latent_dim,
                    r.projector_dim,
                    r.predictor_hidden,
                    &train_device,
                );
                let net = RobustNet { mu, ctr };
                (
                    LearnerKind::Robust(Box::new(RobustLearner::new(
                        net,
                        spec.clone(),
                        train_device,
                        rng,
                    ))),
                    wc_factory.map(|f| make(f, 0)),
                    r.uses_rc().then(|| make(uniform, 7_777)),
                )
            }
        };
        Ok(Self {
            cfg,
            spec,
            learner,
            wc,
            rc,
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

    /// The learner (networks and optimiser state, for checkpoints).
    pub fn learner(&self) -> &LearnerKind {
        &self.learner
    }

    /// Environment steps so far.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Learner updates so far.
    pub fn updates(&self) -> u64 {
        self.learner.updates()
    }

    /// Whether the budget is spent.
    pub fn finished(&self) -> bool {
        self.env_steps >= self.cfg.env_steps
    }

    /// The autodiff device the learner trains on.
    pub fn train_device(&self) -> Result<Device, CoreError> {
        Ok(self.cfg.backend.device()?.autodiff())
    }

    /// Continues from saved state (networks on [`Self::train_device`]). Replay starts empty and
    /// refills before updates resume.
    pub fn restore(
        &mut self,
        mu: MuZeroNet,
        ctr: Option<Consistency>,
        optim: Bytes,
        weights: Option<AdaptiveWeights>,
        env_steps: u64,
        updates: u64,
    ) -> Result<(), CoreError> {
        match (&mut self.learner, ctr) {
            (LearnerKind::Plain(l), _) => l.restore(mu, optim, updates)?,
            (LearnerKind::Robust(l), Some(ctr)) => l.restore(
                RobustNet { mu, ctr },
                optim,
                weights.unwrap_or_default(),
                updates,
            )?,
            (LearnerKind::Robust(_), None) => {
                return Err(CoreError::InvalidConfig {
                    field: "checkpoint",
                    value: "no consistency weights".into(),
                    reason: "a robustzero run needs its projector/predictor to resume",
                });
            }
        }
        self.actor.set_net(self.learner.inference_net());
        self.env_steps = env_steps;
        Ok(())
    }

    fn replay_steps(&self) -> usize {
        [&self.wc, &self.rc]
            .iter()
            .filter_map(|s| s.as_ref().map(|s| s.buffer.steps()))
            .min()
            .unwrap_or(0)
    }

    /// One iteration: the collectors gather `steps_per_iteration` steps between them with the
    /// current snapshot while the learner catches up with its update budget on the replay as
    /// it was; then the new episodes join replay and the snapshot is refreshed.
    pub fn iterate(&mut self) -> Result<IterationReport, CoreError> {
        let cfg = &self.cfg;
        let streams = usize::from(self.wc.is_some()) + usize::from(self.rc.is_some());
        let remaining = cfg.env_steps.saturating_sub(self.env_steps) as usize;
        let per_stream = cfg
            .steps_per_iteration
            .min(remaining.max(1))
            .div_ceil(streams);
        let temperature = cfg.temperature(self.env_steps as f64 / cfg.env_steps as f64);
        // Each stream collects per_stream rounded up to whole batched steps.
        let taken = per_stream.div_ceil(cfg.num_envs) * cfg.num_envs * streams;
        let n_updates = if self.replay_steps() * streams >= cfg.min_replay_steps {
            let learnable =
                self.env_steps.saturating_sub(cfg.min_replay_steps as u64) + taken as u64;
            let target = (f64::from(cfg.updates_per_env_step) * learnable as f64) as u64;
            target.saturating_sub(self.learner.updates())
        } else {
            0
        };
        let actor = &mut self.actor;
        let (wc, rc, learner) = (&mut self.wc, &mut self.rc, &mut self.learner);
        let (episodes, plain, robust) = std::thread::scope(|s| {
            let (wc_collector, wc_buffer) = split(wc);
            let (rc_collector, rc_buffer) = split(rc);
            let handle = s.spawn(move || -> Result<_, CoreError> {
                let mut out = (Vec::new(), Vec::new());
                if let Some(c) = wc_collector {
                    out.0 = c.collect(actor, &cfg.search, per_stream, temperature)?;
                }
                if let Some(c) = rc_collector {
                    out.1 = c.collect(actor, &cfg.search, per_stream, temperature)?;
                }
                Ok(out)
            });
            let mut plain = Vec::new();
            let mut robust = Vec::new();
            let mut err = None;
            let empty = ReplayBuffer::new(1);
            for _ in 0..n_updates {
                let step = match learner {
                    LearnerKind::Plain(l) => {
                        let buffer = wc_buffer.or(rc_buffer).unwrap_or(&empty);
                        l.update(buffer, cfg).map(|s| s.map(|s| plain.push(s)))
                    }
                    LearnerKind::Robust(l) => l
                        .update(
                            wc_buffer.unwrap_or(&empty),
                            rc_buffer.unwrap_or(&empty),
                            cfg,
                        )
                        .map(|s| s.map(|s| robust.push(s))),
                };
                match step {
                    Ok(Some(())) => {}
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
            match err {
                Some(e) => (Err(e), plain, robust),
                None => (episodes, plain, robust),
            }
        });
        let (wc_eps, rc_eps) = episodes?;
        let mut returns = Vec::new();
        for (stream, eps) in [(&mut self.wc, wc_eps), (&mut self.rc, rc_eps)] {
            if let Some(s) = stream {
                for ep in eps {
                    s.buffer.push(ep);
                }
                returns.extend(s.collector.take_returns());
            }
        }
        self.env_steps += taken as u64;
        self.actor.set_net(self.learner.inference_net());
        Ok(IterationReport {
            env_steps: self.env_steps,
            updates: self.learner.updates(),
            stats: UpdateStats::mean(&plain),
            robust: RobustStats::mean(&robust),
            returns,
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

fn split(s: &mut Option<Stream>) -> (Option<&mut Collector>, Option<&ReplayBuffer>) {
    match s {
        Some(Stream { collector, buffer }) => (Some(collector), Some(&*buffer)),
        None => (None, None),
    }
}

/// Builds the search model of a trained network (used by evaluation and the nodes).
pub fn inference_model(
    net: MuZeroNet,
    spec: NetSpec,
    backend: crate::net::backend::Backend,
) -> Result<BurnModel, CoreError> {
    Ok(BurnModel::new(net, spec, backend.device()?))
}
