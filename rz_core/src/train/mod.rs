//! The training loop: collector threads acting with a snapshot of the weights while the
//! learner updates them, joined at every iteration so a run is deterministic given its seed.
//! S-MuZero and its perturbed baselines use one collector and the plain [`Learner`];
//! RobustZero uses a worst-case and a random-case collector, one buffer each, and the
//! [`RobustLearner`]. Offline runs ([`Trainer::offline`]) fill the buffers once from recorded
//! episodes and alternate [`reanalyse`] with updates instead of collecting; online runs may
//! reanalyse stored episodes after every iteration (`reanalyse_steps_per_iteration`).
//! No files here, and clocks only measure ([`PhaseTimes`]): the CLI reads the reports and
//! writes checkpoints; [`snapshot`] is the state a checkpoint holds besides the networks, so a
//! resumed run continues exactly.

pub mod collect;
pub mod learner;
pub mod reanalyse;
pub mod refresh;
pub mod robust_learner;
pub mod snapshot;
pub mod target;

pub use collect::{
    Collector, EvalOutcome, EvalStep, evaluate, evaluate_acting, evaluate_observed, purpose,
};
pub use learner::{Learner, UpdateStats};
pub use robust_learner::{RobustLearner, RobustStats};
pub use snapshot::TrainerSnapshot;

use std::sync::Arc;
use std::time::Instant;

use burn::module::Module;
use burn::tensor::{Bytes, Device};

use crate::adversary::LearnedAttacker;
use crate::adversary::ppo::PpoConfig;
use crate::config::{Algo, TrainConfig};
use crate::env::{EnvFactory, EnvSpec, NativeEnvs, VectorEnv};
use crate::error::CoreError;
use crate::net::RobustNet;
use crate::net::consistency::Consistency;
use crate::net::infer::BurnModel;
use crate::net::{MuZeroNet, NetSpec};
use crate::norm::RunningNorm;
use crate::perturb::{
    AttackFaults, Attacker, EpsUnit, Epsilon, NoAttack, SharedScale, StdUnits, UniformNoise,
    reporting,
};
use crate::replay::{Episode, ReplayBuffer};
use crate::rng::{CoreRng, splitmix64, stream};
use crate::robust::AdaptiveWeights;
use crate::search::SearchOptions;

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
    /// The subset of `returns` collected under the worst-case attacker (D_WC).
    pub wc_returns: Vec<f64>,
    /// The worst-case attacker's refresh, when one ran at the start of this iteration.
    pub adversary: Option<refresh::RefreshReport>,
    /// Stored steps re-searched by Reanalyse in this iteration (0 when it is off).
    pub reanalysed_steps: usize,
    /// Where the iteration's wall-clock went.
    pub timing: PhaseTimes,
    /// How many updates the weights the collectors (and an overlapped Reanalyse) acted with
    /// lag behind the learner's at the iteration's end: the updates made meanwhile, about
    /// `updates_per_env_step × steps_per_iteration`, more in the iteration where learning
    /// starts (it catches up with the steps collected before replay held `min_replay_steps`).
    pub snapshot_lag_updates: u64,
}

/// Seconds of wall-clock one iteration spent per phase. The collectors and the learner run
/// side by side, so `collect_s + learn_s` may exceed `iteration_s`; an overlapped Reanalyse
/// runs after the collectors on their thread. Measurements only: nothing in a run depends on
/// them, so they are the one part of a report that differs between two runs of a seed.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PhaseTimes {
    /// The collectors' steps (their thread).
    pub collect_s: f64,
    /// The learner's updates (the calling thread, with its helper threads).
    pub learn_s: f64,
    /// Online Reanalyse (the collectors' thread when overlapped, else after the join).
    pub reanalyse_s: f64,
    /// The whole iteration, attacker refresh included.
    pub iteration_s: f64,
}

impl PhaseTimes {
    /// Adds `other`'s seconds to these.
    pub fn add(&mut self, other: &PhaseTimes) {
        self.collect_s += other.collect_s;
        self.learn_s += other.learn_s;
        self.reanalyse_s += other.reanalyse_s;
        self.iteration_s += other.iteration_s;
    }
}

/// What [`Trainer::iterate`] does this time (see [`Trainer::plan_iteration`]).
struct IterationPlan {
    per_stream: usize,
    temperature: f32,
    taken: usize,
    updates: u64,
}

/// What the overlapped part of an iteration brought back.
struct Overlap {
    episodes: (Vec<Episode>, Vec<Episode>),
    refreshed: Option<Vec<reanalyse::Refreshed>>,
    updates: (Vec<UpdateStats>, Vec<RobustStats>),
    timing: PhaseTimes,
}

/// The network spec of `cfg`'s environment when it is native (a gymnasium environment's
/// shapes are known once its host describes it: [`net_spec_of`]).
pub fn net_spec(cfg: &TrainConfig) -> Result<NetSpec, CoreError> {
    let kind = cfg.env.native().ok_or_else(|| {
        CoreError::UnknownEnv(format!(
            "{} (its shapes come from its gymnasium host, not the core)",
            cfg.env.name()
        ))
    })?;
    let probe = kind.make();
    Ok(NetSpec {
        config: cfg.net.clone(),
        obs_dim: probe.observation_dim(),
        action_space: probe.action_space(),
    })
}

/// The network spec of `cfg` on the environments `env`.
pub fn net_spec_of(cfg: &TrainConfig, env: &dyn VectorEnv) -> NetSpec {
    NetSpec {
        config: cfg.net.clone(),
        obs_dim: env.observation_dim(),
        action_space: env.action_space().clone(),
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

    /// Sets the observation normaliser θ's representation reads through.
    fn set_obs_scale(&mut self, scale: Option<crate::norm::ObsScale>) {
        match self {
            Self::Plain(l) => l.set_obs_scale(scale),
            Self::Robust(l) => l.set_obs_scale(scale),
        }
    }

    /// The value target network and the update it was copied at (`target-net` runs, after
    /// their first update).
    pub fn target(&self) -> Option<(&MuZeroNet, u64)> {
        match self {
            Self::Plain(l) => l.target(),
            Self::Robust(l) => l.target(),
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

/// One collector and the buffer it fills (no collector offline).
struct Stream {
    collector: Option<Collector>,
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
    /// Present when Reanalyse is on (offline by default, online when configured).
    reanalyse: Option<reanalyse::ReanalyseCursor>,
    /// Present when the worst-case attacker keeps training against the agent.
    refresh: Option<refresh::AdversaryRefresh>,
    /// Makes the environments (collectors, evaluation, the refreshing adversary).
    envs: Arc<dyn EnvFactory>,
    /// The observation normaliser's running statistics, when the run normalises
    /// (`obs_norm`); the networks read through its frozen map, refreshed every iteration.
    obs_norm: Option<RunningNorm>,
    /// With ε in std units: the scale the collectors' attackers measure it with (the
    /// normaliser's, refreshed with it).
    std_scale: Option<SharedScale>,
    /// Where every collector attacker records a failure to perturb; checked after every
    /// collection, so a learned attacker that cannot run stops the run instead of reading as
    /// "no attack".
    faults: AttackFaults,
}

impl Trainer {
    /// A fresh run on native environments (see [`Trainer::with_envs`]).
    pub fn new(cfg: TrainConfig, worst_case: Option<AttackerFactory>) -> Result<Self, CoreError> {
        Self::with_envs(cfg, worst_case, Arc::new(NativeEnvs))
    }

    /// A fresh run whose environments `envs` makes. `worst_case` builds the worst-case
    /// attacker of each collector environment; it is required by `smuzero-worst` and
    /// `robustzero` (unless only-rc) and ignored otherwise.
    pub fn with_envs(
        cfg: TrainConfig,
        worst_case: Option<AttackerFactory>,
        envs: Arc<dyn EnvFactory>,
    ) -> Result<Self, CoreError> {
        cfg.validate()?;
        let k = cfg.search.num_sampled_actions as usize;
        let eps = Epsilon::new(cfg.robust.eps)?;
        let make_env = |offset: u64| {
            envs.make(
                &cfg.env,
                cfg.num_envs,
                cfg.seed.wrapping_add(offset),
                purpose::COLLECT_ENV,
            )
        };
        let faults = AttackFaults::default();
        let first = make_env(0)?;
        let spec = net_spec_of(&cfg, first.as_ref());
        cfg.search.validate_for(&spec.action_space)?;
        let (actor, learner) = fresh_networks(&cfg, &spec)?;
        let mut first = Some(first);
        let mut make = |attacker: AttackerFactory, offset: u64| -> Result<Stream, CoreError> {
            let env = match first.take() {
                Some(e) if offset == 0 => e,
                _ => make_env(offset)?,
            };
            let mut c = Collector::new(env, cfg.seed.wrapping_add(offset), k, |i| {
                reporting(attacker(i), &faults)
            });
            c.set_reward_scale(cfg.reward_scale);
            c.track_observations(cfg.normalises_observations());
            Ok(Stream {
                collector: Some(c),
                buffer: ReplayBuffer::new(cfg.replay_capacity),
            })
        };
        let std_scale = (cfg.robust.eps_unit == EpsUnit::Std)
            .then(|| SharedScale::new(RunningNorm::new(spec.obs_dim).std_scale()));
        let uniform: AttackerFactory =
            in_units(Box::new(move |_| Box::new(UniformNoise(eps))), &std_scale);
        let wc_factory = worst_case_in_units(&cfg, worst_case, &std_scale)?;
        let none: AttackerFactory = Box::new(|_| Box::new(NoAttack));
        let (wc, rc) = match cfg.algo {
            Algo::Smuzero => (None, Some(make(none, 0)?)),
            Algo::SmuzeroRandom => (None, Some(make(uniform, 0)?)),
            Algo::SmuzeroWorst => (wc_factory.map(|f| make(f, 0)).transpose()?, None),
            Algo::Robustzero => (
                wc_factory.map(|f| make(f, 0)).transpose()?,
                cfg.robust
                    .uses_rc()
                    .then(|| make(uniform, 7_777))
                    .transpose()?,
            ),
        };
        let obs_norm = cfg
            .normalises_observations()
            .then(|| RunningNorm::new(spec.obs_dim));
        Ok(Self {
            // Online targets are refreshed the way the collector made them, with root noise
            // (as EfficientZero's and LightZero's reanalyse).
            reanalyse: (cfg.reanalyse_steps_per_iteration > 0)
                .then(|| reanalyse_cursor(&cfg, true)),
            cfg,
            spec,
            learner,
            wc,
            rc,
            actor,
            env_steps: 0,
            refresh: None,
            envs,
            obs_norm,
            std_scale,
            faults,
        })
    }

    /// An offline run on recorded episodes of a native environment (see
    /// [`Trainer::offline_on`]).
    pub fn offline(
        cfg: TrainConfig,
        worst_case: Vec<Episode>,
        random_case: Vec<Episode>,
    ) -> Result<Self, CoreError> {
        let spec = net_spec(&cfg)?;
        Self::offline_on(cfg, spec, Arc::new(NativeEnvs), worst_case, random_case)
    }

    /// An offline run on recorded episodes of networks shaped `spec`, evaluated on
    /// environments `envs` makes: `worst_case` fills D_WC, `random_case` D_RC (see
    /// [`crate::config::OfflineConfig`]). S-MuZero trains on both sets as one buffer,
    /// `smuzero-worst` on D_WC, `smuzero-random` on D_RC, RobustZero on the buffers its
    /// ablation uses. `cfg.offline` must be set; the budget is `offline.updates`.
    pub fn offline_on(
        cfg: TrainConfig,
        spec: NetSpec,
        envs: Arc<dyn EnvFactory>,
        worst_case: Vec<Episode>,
        random_case: Vec<Episode>,
    ) -> Result<Self, CoreError> {
        cfg.validate()?;
        if cfg.offline.is_none() {
            return Err(CoreError::InvalidConfig {
                field: "offline",
                value: "none".into(),
                reason: "an offline run needs its offline settings (updates budget)",
            });
        }
        cfg.search.validate_for(&spec.action_space)?;
        let (mut actor, mut learner) = fresh_networks(&cfg, &spec)?;
        // A normalising run takes its statistics from the recorded observations (clean ones
        // where the recording kept them).
        let obs_norm = cfg.normalises_observations().then(|| {
            let mut norm = RunningNorm::new(spec.obs_dim);
            for ep in worst_case.iter().chain(&random_case) {
                norm.update(ep.clean_obs.as_ref().unwrap_or(&ep.obs));
            }
            learner.set_obs_scale(Some(norm.frozen()));
            actor.set_net(learner.inference_net());
            norm
        });
        let (wc, rc) = offline_streams(&cfg, worst_case, random_case)?;
        let env_steps = [&wc, &rc]
            .iter()
            .filter_map(|s| s.as_ref().map(|s| s.buffer.steps() as u64))
            .sum();
        Ok(Self {
            reanalyse: cfg
                .offline
                .as_ref()
                .is_some_and(|o| o.reanalyse)
                .then(|| reanalyse_cursor(&cfg, false)),
            cfg,
            spec,
            learner,
            wc,
            rc,
            actor,
            env_steps,
            refresh: None,
            envs,
            obs_norm,
            std_scale: None,
            faults: AttackFaults::default(),
        })
    }

    /// Whether this is an offline run.
    pub fn is_offline(&self) -> bool {
        self.cfg.offline.is_some()
    }

    /// Progress towards the budget: environment steps online, learner updates offline.
    pub fn progress(&self) -> u64 {
        if self.is_offline() {
            self.updates()
        } else {
            self.env_steps
        }
    }

    /// The budget [`Self::progress`] runs to.
    pub fn budget(&self) -> u64 {
        match &self.cfg.offline {
            Some(o) => o.updates,
            None => self.cfg.env_steps,
        }
    }

    /// Progress between metric lines.
    pub fn log_interval(&self) -> u64 {
        match &self.cfg.offline {
            Some(o) => o.log_interval_updates,
            None => self.cfg.log_interval,
        }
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

    /// Environment steps so far (offline: the recorded steps loaded).
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Learner updates so far.
    pub fn updates(&self) -> u64 {
        self.learner.updates()
    }

    /// Whether the budget is spent.
    pub fn finished(&self) -> bool {
        self.progress() >= self.budget()
    }

    /// The autodiff device the learner trains on.
    pub fn train_device(&self) -> Result<Device, CoreError> {
        Ok(self.cfg.backend.device()?.autodiff())
    }

    /// Continues from saved networks, optimiser and counters (networks on
    /// [`Self::train_device`]). Alone, replay starts empty and refills before updates resume;
    /// [`Self::import_state`] afterwards restores the rest, so the run continues exactly.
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
        if !self.is_offline() {
            self.env_steps = env_steps;
        }
        Ok(())
    }

    /// Puts back the value target network saved with the checkpoint [`Self::restore`] read
    /// (`net` on any device, copied at update `copied_at`), so that the bootstraps continue
    /// exactly; without it the target is made afresh from θ at the next update.
    pub fn restore_target(&mut self, net: MuZeroNet, copied_at: u64) -> Result<(), CoreError> {
        if copied_at > self.learner.updates() {
            return Err(CoreError::InvalidConfig {
                field: "checkpoint",
                value: format!("target copied at update {copied_at}"),
                reason: "later than the checkpoint's own update count",
            });
        }
        let net = net.valid();
        match &mut self.learner {
            LearnerKind::Plain(l) => l.restore_target(net, copied_at),
            LearnerKind::Robust(l) => l.restore_target(net, copied_at),
        }
        Ok(())
    }

    /// Starts from another run's networks (offline retraining from a checkpoint): θ is
    /// copied, φ too when given, the optimiser and the counters start fresh.
    pub fn init_weights(
        &mut self,
        mu: MuZeroNet,
        ctr: Option<Consistency>,
    ) -> Result<(), CoreError> {
        let fresh = stream(self.cfg.seed, purpose::LEARNER, 0);
        let train_device = self.train_device()?;
        self.learner = match (&self.learner, ctr) {
            (LearnerKind::Robust(l), ctr) => {
                let ctr = ctr.unwrap_or_else(|| l.net().ctr.clone());
                LearnerKind::Robust(Box::new(RobustLearner::new(
                    RobustNet { mu, ctr },
                    self.spec.clone(),
                    train_device,
                    fresh,
                )))
            }
            (LearnerKind::Plain(_), _) => LearnerKind::Plain(Box::new(Learner::new(
                mu,
                self.spec.clone(),
                train_device,
                &self.cfg,
                fresh,
            ))),
        };
        if let Some(norm) = &self.obs_norm {
            self.learner.set_obs_scale(Some(norm.frozen()));
        }
        self.actor.set_net(self.learner.inference_net());
        Ok(())
    }

    /// Lets the worst-case attacker keep training (PPO with `ppo`) against the agent from
    /// `initial` (the attacker D_WC's collector started with), after `refreshes_done`
    /// refreshes (0 for a fresh run, the checkpoint's count on resume); needs
    /// `robust.adversary_refresh_every > 0`.
    pub fn enable_adversary_refresh(
        &mut self,
        initial: &LearnedAttacker,
        ppo: PpoConfig,
        refreshes_done: u64,
    ) -> Result<(), CoreError> {
        if self.wc.as_ref().is_none_or(|s| s.collector.is_none()) {
            return Err(CoreError::InvalidConfig {
                field: "robust.adversary_refresh_every",
                value: self.cfg.robust.adversary_refresh_every.to_string(),
                reason: "this run has no worst-case collector whose attacker could be refreshed",
            });
        }
        self.refresh = Some(refresh::AdversaryRefresh::new(
            &self.cfg,
            self.envs.clone(),
            ppo,
            initial,
            refreshes_done,
        )?);
        Ok(())
    }

    /// The refreshing worst-case adversary, when the run has one.
    pub fn adversary_refresh(&self) -> Option<&refresh::AdversaryRefresh> {
        self.refresh.as_ref()
    }

    /// Runs a due refresh of the worst-case attacker against the acting snapshot and hands
    /// its new policy to the D_WC collector.
    fn refresh_adversary(&mut self) -> Result<Option<refresh::RefreshReport>, CoreError> {
        if self.cfg.robust.refreshes_adversary() && self.refresh.is_none() {
            return Err(CoreError::InvalidConfig {
                field: "robust.adversary_refresh_every",
                value: self.cfg.robust.adversary_refresh_every.to_string(),
                reason: "the run refreshes its attacker but was given no learned adversary to start from (--adversary ppo:DIR or ddpg:DIR)",
            });
        }
        let Some(r) = self.refresh.as_mut() else {
            return Ok(None);
        };
        if !r.due(self.env_steps) {
            return Ok(None);
        }
        let report = r.run(&mut self.actor)?;
        let attacker = r.attacker();
        self.set_wc_attacker(&attacker);
        Ok(Some(report))
    }

    /// Every D_WC collector environment plays a copy of `attacker`, reporting to the run's
    /// faults.
    fn set_wc_attacker(&mut self, attacker: &LearnedAttacker) {
        if let Some(c) = self.wc.as_mut().and_then(|s| s.collector.as_mut()) {
            c.set_attackers(|_| {
                reporting(Box::new(attacker.with_eps(attacker.eps())), &self.faults)
            });
        }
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
    /// it was; then the new episodes join replay and the snapshot is refreshed. Online
    /// Reanalyse runs after the join with the refreshed snapshot, or, with
    /// `reanalyse_overlap`, on the collectors' thread after their steps with the snapshot
    /// they acted with (its targets are written before the new episodes join).
    pub fn iterate(&mut self) -> Result<IterationReport, CoreError> {
        if self.is_offline() {
            return self.iterate_offline();
        }
        let started = Instant::now();
        let adversary = self.refresh_adversary()?;
        let plan = self.plan_iteration();
        let out = self.collect_and_learn(&plan)?;
        // A failed attacker left clean observations in these episodes: none enters replay.
        self.faults.check()?;
        let mut timing = out.timing;
        let mut reanalysed_steps = 0;
        if let Some(refreshed) = out.refreshed {
            let mut buffers = [
                self.wc.as_mut().map(|s| &mut s.buffer),
                self.rc.as_mut().map(|s| &mut s.buffer),
            ];
            reanalysed_steps =
                reanalyse::apply_targets(&mut buffers, refreshed, self.cfg.search.discount)?;
        }
        let (returns, wc_returns) = self.store_episodes(out.episodes);
        self.env_steps += plan.taken as u64;
        self.fold_observations();
        self.actor.set_net(self.learner.inference_net());
        if !self.cfg.reanalyse_overlap {
            let t = Instant::now();
            reanalysed_steps = self.reanalyse_some(self.cfg.reanalyse_steps_per_iteration)?;
            timing.reanalyse_s = t.elapsed().as_secs_f64();
        }
        timing.iteration_s = started.elapsed().as_secs_f64();
        let (plain, robust) = out.updates;
        Ok(IterationReport {
            env_steps: self.env_steps,
            updates: self.learner.updates(),
            stats: UpdateStats::mean(&plain),
            robust: RobustStats::mean(&robust),
            returns,
            wc_returns,
            adversary,
            reanalysed_steps,
            timing,
            snapshot_lag_updates: plain.len().max(robust.len()) as u64,
        })
    }

    /// This iteration's steps per stream, exploration temperature, steps taken in all and
    /// learner updates due.
    fn plan_iteration(&self) -> IterationPlan {
        let cfg = &self.cfg;
        let streams = usize::from(self.wc.is_some()) + usize::from(self.rc.is_some());
        let remaining = cfg.env_steps.saturating_sub(self.env_steps) as usize;
        let per_stream = cfg
            .steps_per_iteration
            .min(remaining.max(1))
            .div_ceil(streams);
        // Each stream collects per_stream rounded up to whole batched steps.
        let taken = per_stream.div_ceil(cfg.num_envs) * cfg.num_envs * streams;
        let updates = if self.replay_steps() * streams >= cfg.min_replay_steps {
            let learnable =
                self.env_steps.saturating_sub(cfg.min_replay_steps as u64) + taken as u64;
            let target = (f64::from(cfg.updates_per_env_step) * learnable as f64) as u64;
            target.saturating_sub(self.learner.updates())
        } else {
            0
        };
        IterationPlan {
            per_stream,
            temperature: cfg.temperature(self.env_steps as f64 / cfg.env_steps as f64),
            taken,
            updates,
        }
    }

    /// The collectors' thread (collection, then the overlapped Reanalyse when configured)
    /// beside the learner's updates on this one, joined.
    fn collect_and_learn(&mut self, plan: &IterationPlan) -> Result<Overlap, CoreError> {
        let cfg = &self.cfg;
        let obs_dim = self.spec.obs_dim;
        let actor = &mut self.actor;
        let cursor = self.reanalyse.as_mut().filter(|_| cfg.reanalyse_overlap);
        let (wc, rc, learner) = (&mut self.wc, &mut self.rc, &mut self.learner);
        std::thread::scope(|s| {
            let (wc_collector, wc_buffer) = split(wc);
            let (rc_collector, rc_buffer) = split(rc);
            let handle = s.spawn(move || -> Result<_, CoreError> {
                let t = Instant::now();
                let mut episodes = (Vec::new(), Vec::new());
                if let Some(c) = wc_collector {
                    episodes.0 =
                        c.collect(actor, &cfg.search, plan.per_stream, plan.temperature)?;
                }
                if let Some(c) = rc_collector {
                    episodes.1 =
                        c.collect(actor, &cfg.search, plan.per_stream, plan.temperature)?;
                }
                let collect_s = t.elapsed().as_secs_f64();
                let t = Instant::now();
                let refreshed = match cursor {
                    Some(c) => Some(c.search_targets(
                        actor,
                        [wc_buffer, rc_buffer],
                        obs_dim,
                        &cfg.search,
                        cfg.reanalyse_steps_per_iteration,
                    )?),
                    None => None,
                };
                Ok((episodes, refreshed, collect_s, t.elapsed().as_secs_f64()))
            });
            let t = Instant::now();
            let updates = run_updates(learner, wc_buffer, rc_buffer, cfg, plan.updates);
            let learn_s = t.elapsed().as_secs_f64();
            let collected = handle
                .join()
                .unwrap_or_else(|_| Err(CoreError::Backend("collector thread panicked".into())));
            let (episodes, refreshed, collect_s, reanalyse_s) = collected?;
            Ok(Overlap {
                episodes,
                refreshed,
                updates: updates?,
                timing: PhaseTimes {
                    collect_s,
                    learn_s,
                    reanalyse_s,
                    iteration_s: 0.0,
                },
            })
        })
    }

    /// Puts the collected episodes into their buffers and returns the collectors' finished
    /// returns (all, and D_WC's).
    fn store_episodes(
        &mut self,
        (wc_eps, rc_eps): (Vec<Episode>, Vec<Episode>),
    ) -> (Vec<f64>, Vec<f64>) {
        let mut returns = Vec::new();
        let mut wc_returns = Vec::new();
        for (is_wc, stream, eps) in [(true, &mut self.wc, wc_eps), (false, &mut self.rc, rc_eps)] {
            if let Some(s) = stream {
                for ep in eps {
                    s.buffer.push(ep);
                }
                if let Some(c) = &mut s.collector {
                    let r = c.take_returns();
                    if is_wc {
                        wc_returns.extend_from_slice(&r);
                    }
                    returns.extend(r);
                }
            }
        }
        (returns, wc_returns)
    }

    /// One offline iteration: Reanalyse the next `reanalyse_steps_per_iteration` recorded
    /// steps (whole episodes, round robin over D_WC then D_RC) with the current weights, then
    /// `updates_per_iteration` updates (fewer at the end of the budget).
    fn iterate_offline(&mut self) -> Result<IterationReport, CoreError> {
        let Some(off) = self.cfg.offline.clone() else {
            return Err(CoreError::InvalidConfig {
                field: "offline",
                value: "none".into(),
                reason: "not an offline run",
            });
        };
        let started = Instant::now();
        let reanalysed_steps = self.reanalyse_some(off.reanalyse_steps_per_iteration)?;
        let reanalyse_s = started.elapsed().as_secs_f64();
        let n = (off.updates_per_iteration as u64).min(off.updates.saturating_sub(self.updates()));
        let (wc, rc) = (
            self.wc.as_ref().map(|s| &s.buffer),
            self.rc.as_ref().map(|s| &s.buffer),
        );
        let t = Instant::now();
        let (plain, robust) = run_updates(&mut self.learner, wc, rc, &self.cfg, n)?;
        let learn_s = t.elapsed().as_secs_f64();
        if plain.len() + robust.len() == 0 {
            return Err(CoreError::InvalidConfig {
                field: "offline data",
                value: "empty buffer".into(),
                reason: "no update could be made from the recorded episodes",
            });
        }
        self.actor.set_net(self.learner.inference_net());
        Ok(IterationReport {
            env_steps: self.env_steps,
            updates: self.learner.updates(),
            stats: UpdateStats::mean(&plain),
            robust: RobustStats::mean(&robust),
            returns: Vec::new(),
            wc_returns: Vec::new(),
            adversary: None,
            reanalysed_steps,
            timing: PhaseTimes {
                collect_s: 0.0,
                learn_s,
                reanalyse_s,
                iteration_s: started.elapsed().as_secs_f64(),
            },
            snapshot_lag_updates: 0,
        })
    }

    /// Reanalyses about `steps` stored steps with the acting snapshot when Reanalyse is on;
    /// returns the steps re-searched.
    fn reanalyse_some(&mut self, steps: usize) -> Result<usize, CoreError> {
        let Some(cursor) = self.reanalyse.as_mut() else {
            return Ok(0);
        };
        cursor.run(
            &mut self.actor,
            [
                self.wc.as_mut().map(|s| &mut s.buffer),
                self.rc.as_mut().map(|s| &mut s.buffer),
            ],
            self.spec.obs_dim,
            &self.cfg.search,
            steps,
        )
    }

    /// Folds the clean observations the collectors saw into the normaliser, when the run
    /// normalises, and hands its new frozen map to the learner's networks (the acting
    /// snapshot takes it with the weights).
    fn fold_observations(&mut self) {
        let Some(norm) = self.obs_norm.as_mut() else {
            return;
        };
        for s in [&mut self.wc, &mut self.rc].into_iter().flatten() {
            if let Some(c) = &mut s.collector {
                norm.update(&c.take_observations());
            }
        }
        self.learner.set_obs_scale(Some(norm.frozen()));
        if let Some(s) = &self.std_scale {
            s.set(norm.std_scale());
        }
    }

    /// The observation normaliser's statistics, when the run normalises.
    pub fn obs_norm(&self) -> Option<&RunningNorm> {
        self.obs_norm.as_ref()
    }

    /// Continues with saved normaliser statistics (a resumed run; after [`Trainer::restore`]).
    pub fn set_obs_norm(&mut self, norm: RunningNorm) -> Result<(), CoreError> {
        if self.obs_norm.is_none() {
            return Err(CoreError::Snapshot {
                what: "observation normaliser",
                reason: "the checkpoint has one but this run does not normalise (obs_norm)".into(),
            });
        }
        norm.validate(self.spec.obs_dim)?;
        self.learner.set_obs_scale(Some(norm.frozen()));
        if let Some(s) = &self.std_scale {
            s.set(norm.std_scale());
        }
        self.obs_norm = Some(norm);
        self.actor.set_net(self.learner.inference_net());
        Ok(())
    }

    /// Greedy evaluation of the current weights on clean observations.
    pub fn evaluate(&mut self, episodes: usize, seed: u64) -> Result<EvalOutcome, CoreError> {
        let copies = eval_copies(&self.cfg.env, episodes, self.cfg.num_envs);
        let mut env = self
            .envs
            .make(&self.cfg.env, copies, seed, purpose::EVAL_ENV)?;
        evaluate(
            &mut self.actor,
            env.as_mut(),
            episodes,
            seed,
            &self.cfg.search,
            |_| Box::new(NoAttack),
        )
    }
}

fn split(s: &mut Option<Stream>) -> (Option<&mut Collector>, Option<&ReplayBuffer>) {
    match s {
        Some(Stream { collector, buffer }) => (collector.as_mut(), Some(&*buffer)),
        None => (None, None),
    }
}

/// The run's Reanalyse cursor on its own random stream, with or without root noise.
fn reanalyse_cursor(cfg: &TrainConfig, exploration_noise: bool) -> reanalyse::ReanalyseCursor {
    reanalyse::ReanalyseCursor::new(
        stream(cfg.seed, purpose::REANALYSE, 0),
        reanalyse::ReanalyseOptions {
            search: SearchOptions {
                add_exploration_noise: exploration_noise,
            },
            targets: cfg.reanalyse_targets,
        },
    )
}

/// Seeded fresh networks for `cfg` of shapes `spec`: the acting snapshot and the learner.
fn fresh_networks(
    cfg: &TrainConfig,
    spec: &NetSpec,
) -> Result<(BurnModel, LearnerKind), CoreError> {
    let spec = spec.clone();
    let device = cfg.backend.device()?;
    let train_device = device.clone().autodiff();
    let (mu, learner) =
        crate::net::backend::seeded(&device, splitmix64(cfg.seed ^ purpose::INIT), || {
            let mu = MuZeroNet::new(&spec, &train_device);
            let rng = stream(cfg.seed, purpose::LEARNER, 0);
            (
                mu.valid(),
                build_learner(cfg, &spec, mu, train_device.clone(), rng),
            )
        });
    let actor = BurnModel::new(mu, spec.clone(), device);
    Ok((actor, learner))
}

/// The learner of `cfg`'s algorithm on fresh networks `mu`.
fn build_learner(
    cfg: &TrainConfig,
    spec: &NetSpec,
    mu: MuZeroNet,
    train_device: Device,
    rng: CoreRng,
) -> LearnerKind {
    if cfg.algo != Algo::Robustzero {
        return LearnerKind::Plain(Box::new(Learner::new(
            mu,
            spec.clone(),
            train_device,
            cfg,
            rng,
        )));
    }
    let r = &cfg.robust;
    let ctr = Consistency::new(
        spec.config.latent_dim,
        r.projector_dim,
        r.predictor_hidden,
        &train_device,
    );
    LearnerKind::Robust(Box::new(RobustLearner::new(
        RobustNet { mu, ctr },
        spec.clone(),
        train_device,
        rng,
    )))
}

/// The worst-case attacker factory of a run that collects under one (in ε's unit), `None` for
/// one that does not; a missing one where it is needed is an error.
fn worst_case_in_units(
    cfg: &TrainConfig,
    worst_case: Option<AttackerFactory>,
    std_scale: &Option<SharedScale>,
) -> Result<Option<AttackerFactory>, CoreError> {
    if !cfg.collects_worst_case() {
        return Ok(None);
    }
    let f = worst_case.ok_or(CoreError::InvalidConfig {
        field: "adversary",
        value: "none".into(),
        reason: "this algorithm collects under a worst-case attacker: give one (--adversary)",
    })?;
    Ok(Some(in_units(f, std_scale)))
}

/// An offline run's D_WC and D_RC filled from the recorded episodes, as `cfg.algo` uses them
/// (S-MuZero: both sets as one buffer; see [`Trainer::offline_on`]). A buffer the algorithm
/// trains on that would stay empty is an error.
fn offline_streams(
    cfg: &TrainConfig,
    worst_case: Vec<Episode>,
    random_case: Vec<Episode>,
) -> Result<(Option<Stream>, Option<Stream>), CoreError> {
    let (use_wc, use_rc) = match cfg.algo {
        Algo::Smuzero => (false, true),
        Algo::SmuzeroWorst => (true, false),
        Algo::SmuzeroRandom => (false, true),
        Algo::Robustzero => (cfg.robust.uses_wc(), cfg.robust.uses_rc()),
    };
    let (wc_eps, rc_eps) = if cfg.algo == Algo::Smuzero {
        (
            Vec::new(),
            worst_case.into_iter().chain(random_case).collect(),
        )
    } else {
        (worst_case, random_case)
    };
    let fill = |name: &'static str, eps: Vec<Episode>| -> Result<Stream, CoreError> {
        let steps: usize = eps.iter().map(Episode::len).sum();
        if steps == 0 {
            return Err(CoreError::InvalidConfig {
                field: "offline data",
                value: format!("no {name} episodes"),
                reason: "this algorithm trains on that buffer: record episodes for it",
            });
        }
        let mut buffer = ReplayBuffer::new(cfg.replay_capacity.max(steps));
        for ep in eps {
            buffer.push(ep);
        }
        Ok(Stream {
            collector: None,
            buffer,
        })
    };
    let wc = if use_wc {
        Some(fill("worst-case", wc_eps)?)
    } else {
        None
    };
    let rc = if use_rc {
        Some(fill("random-case", rc_eps)?)
    } else {
        None
    };
    Ok((wc, rc))
}

/// `f`'s attackers measuring ε in `scale`'s standard deviations, when given.
fn in_units(f: AttackerFactory, scale: &Option<SharedScale>) -> AttackerFactory {
    match scale.clone() {
        None => f,
        Some(s) => Box::new(move |i| Box::new(StdUnits::shared(f(i), s.clone()))),
    }
}

/// How many copies an evaluation of `episodes` episodes runs: one per episode for native
/// environments (each with its own reset stream), at most `num_envs` gymnasium ones (worker
/// processes are not free); further episodes follow on freed copies.
pub fn eval_copies(env: &EnvSpec, episodes: usize, num_envs: usize) -> usize {
    let n = if env.is_gym() {
        episodes.min(num_envs)
    } else {
        episodes
    };
    n.max(1)
}

/// Up to `n` updates of `learner` on the buffers (stops early when a buffer is empty).
fn run_updates(
    learner: &mut LearnerKind,
    wc: Option<&ReplayBuffer>,
    rc: Option<&ReplayBuffer>,
    cfg: &TrainConfig,
    n: u64,
) -> Result<(Vec<UpdateStats>, Vec<RobustStats>), CoreError> {
    let mut plain = Vec::new();
    let mut robust = Vec::new();
    let empty = ReplayBuffer::new(1);
    for _ in 0..n {
        let more = match learner {
            LearnerKind::Plain(l) => l
                .update(wc.or(rc).unwrap_or(&empty), cfg)?
                .map(|s| plain.push(s)),
            LearnerKind::Robust(l) => l
                .update(wc.unwrap_or(&empty), rc.unwrap_or(&empty), cfg)?
                .map(|s| robust.push(s)),
        };
        if more.is_none() {
            break;
        }
    }
    Ok((plain, robust))
}

/// Builds the search model of a trained network (used by evaluation and the nodes).
pub fn inference_model(
    net: MuZeroNet,
    spec: NetSpec,
    backend: crate::net::backend::Backend,
) -> Result<BurnModel, CoreError> {
    Ok(BurnModel::new(net, spec, backend.device()?))
}
