//! The typed training configuration: every field documented with its default, unknown keys
//! rejected. Defaults depend on the environment ([`TrainConfig::for_env`]); a user's config file
//! overlays them (the CLI merges the file over these defaults before deserialising, so unknown
//! keys fail there). The full config is saved beside every checkpoint.

use serde::{Deserialize, Serialize};

use crate::env::{EnvKind, EnvSpec};
use crate::error::CoreError;
use crate::net::NetConfig;
use crate::net::backend::Backend;
use crate::net::loss::LossConfig;
use crate::robust::RobustConfig;
use crate::search::SearchConfig;

/// Which stored targets a Reanalyse overwrites (`reanalyse_targets`; the Reanalyse itself is
/// [`crate::train::reanalyse`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReanalyseTargets {
    /// Root values, the truncation bootstrap and the sampled children with their visit
    /// distribution (MuZero Reanalyse; the default).
    #[default]
    All,
    /// Root values and the truncation bootstrap only; the sampled children and visit
    /// distribution recorded at collection time are kept (EfficientZero refreshes values with
    /// a fresh search in the same way, but guards against stale policies separately).
    Values,
}

/// Where the n-step value target's bootstrap value comes from (`value_bootstrap`).
///
/// The target of position t is z_t = Σ_{j<n} γ^j r_{t+j} + γ^n v_{t+n}. With `search`, v_{t+n}
/// is the root value stored when t+n was searched (at collection, or by the last Reanalyse):
/// on old data it comes from a network many updates older, so values propagate only as fast
/// as the data is replaced. With `target-net`, the learner recomputes v_{t+n} for every
/// sampled batch as the value a target network (a copy of θ refreshed every
/// `target_net_interval` updates, as in DQN and EfficientZero) predicts at the stored
/// observation of t+n, with no search. A truncated episode's final bootstrap stays the stored
/// one (the observation after its last step is not kept).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ValueBootstrap {
    /// The stored search root values (MuZero's; the default).
    #[default]
    Search,
    /// A target network's value prediction at sampling time.
    TargetNet,
}

/// How the learning rate moves over a run (`lr_schedule`; default `constant`). The schedule
/// runs over the run's planned updates, U = `updates_per_env_step` × (`env_steps` −
/// `min_replay_steps`) online or `offline.updates` offline, and holds its final rate after
/// them. A run resumed with a larger budget stretches its schedule from where it stands.
/// Config files spell it `{"kind": "cosine", "final_fraction": 0.1}`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum LrSchedule {
    /// `learning_rate` throughout.
    #[default]
    Constant,
    /// From `learning_rate` down to `final_fraction` × `learning_rate` in a straight line.
    Linear {
        /// The last rate as a fraction of the first, in [0, 1].
        final_fraction: f64,
    },
    /// Half a cosine from `learning_rate` down to `final_fraction` × `learning_rate`
    /// (Loshchilov & Hutter's schedule without restarts).
    Cosine {
        /// The last rate as a fraction of the first, in [0, 1].
        final_fraction: f64,
    },
}

impl LrSchedule {
    /// The factor on the base rate after `done` of `planned` updates (1 at the start).
    pub fn factor(self, done: u64, planned: u64) -> f64 {
        let progress = if planned == 0 {
            1.0
        } else {
            (done as f64 / planned as f64).min(1.0)
        };
        match self {
            Self::Constant => 1.0,
            Self::Linear { final_fraction: f } => 1.0 - (1.0 - f) * progress,
            Self::Cosine { final_fraction: f } => {
                f + (1.0 - f) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
            }
        }
    }

    fn final_fraction(self) -> Option<f64> {
        match self {
            Self::Constant => None,
            Self::Linear { final_fraction } | Self::Cosine { final_fraction } => {
                Some(final_fraction)
            }
        }
    }
}

/// Updates between copies of θ into the value target network (default of
/// `target_net_interval`; LightZero's `target_update_freq`).
fn target_net_interval() -> u64 {
    100
}

/// Which learner to train.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Sampled MuZero on clean observations.
    Smuzero,
    /// S-MuZero trained on the worst-case buffer only (perturbed by the learned adversary),
    /// no consistency term.
    SmuzeroWorst,
    /// S-MuZero trained on the random-case buffer only (uniform noise), no consistency term.
    SmuzeroRandom,
    /// RobustZero (SPEC section 2): both buffers, consistency loss, adaptive w1 and w2.
    Robustzero,
}

impl Algo {
    /// Parses a CLI name.
    pub fn parse(name: &str) -> Result<Self, CoreError> {
        match name {
            "smuzero" => Ok(Self::Smuzero),
            "smuzero-worst" => Ok(Self::SmuzeroWorst),
            "smuzero-random" => Ok(Self::SmuzeroRandom),
            "robustzero" => Ok(Self::Robustzero),
            other => Err(CoreError::InvalidConfig {
                field: "algo",
                value: other.to_string(),
                reason: "known algorithms: smuzero, smuzero-worst, smuzero-random, robustzero",
            }),
        }
    }

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Smuzero => "smuzero",
            Self::SmuzeroWorst => "smuzero-worst",
            Self::SmuzeroRandom => "smuzero-random",
            Self::Robustzero => "robustzero",
        }
    }

    /// Whether the algorithm collects under the worst-case (learned) attacker.
    pub fn uses_worst_case(self) -> bool {
        matches!(self, Self::SmuzeroWorst | Self::Robustzero)
    }
}

/// The S-MuZero baselines' decoupled decay coefficient w (`weight_decay`), also the default of
/// RobustZero's fixed w2 (`robust.w2_fixed`) and the scale RobustZero's adaptive w2 is
/// calibrated to (`robust.lambda2`), so every variant decays by about the same ς·w per step.
///
/// Why this value: the baselines used to decay with Adam's coupled L2 term λ = 1e-4. Measured
/// (`cargo test -p rz_core --test decay_measure -- --ignored --nocapture`) after 625 updates of a 3k-step run (CartPole and Pendulum alike, the same step taken with
/// and without the term from the same Adam state), that term shrank θ by 2.6e-4 to 2.9e-4 of
/// ‖θ‖ per step, about ς·λ/√v̂ with Adam's normaliser √v̂ ≈ 1e-3. A decoupled w = 0.1 shrinks it by
/// ς·w = 3e-4 at ς = 3e-3: the baselines keep the decay they were measured with, now in a
/// form whose size does not depend on the gradients. The paper's λ2 = 5e-6, by contrast,
/// gives a w2 near 1e-7, ~1e-10 of θ per step: no decay at all.
pub const DEFAULT_WEIGHT_DECAY: f32 = 0.1;

/// Everything a training run needs. See each field for its default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The environment: a native name (`"cartpole"`, `"pendulum"`) or a gymnasium table
    /// (`{"gym": "Hopper-v5", "kwargs": "{}", "modules": []}`, see [`EnvSpec`]).
    pub env: EnvSpec,
    /// The learner.
    pub algo: Algo,
    /// Seed of every random stream (environments, search, replay sampling, weights).
    pub seed: u64,
    /// Budget of environment steps (all collectors together).
    pub env_steps: u64,
    /// Parallel in-process environments collecting with one batched search (default 8).
    pub num_envs: usize,
    /// Learner batch size (default 256).
    pub batch_size: usize,
    /// Threads one learner update splits its batch over (default 1; 2 on a 2-core machine
    /// is 1.6× the updates/s, see BENCHMARKS.md and `results/efficiency/configs/both_cores.json`):
    /// each computes the loss
    /// and gradients of a chunk of rows on its own fork of the network, and the gradients are
    /// summed, weighted by the chunks' sizes (see [`crate::train::learner`]). The gradient is
    /// the unsplit one up to float summation order, so a run with 2 is not bit-identical to
    /// one with 1. RobustZero's learner always uses 1.
    #[serde(default = "one")]
    pub learner_threads: usize,
    /// Adam learning rate (default 3e-3): the rate of the first update, see `lr_schedule`.
    pub learning_rate: f64,
    /// How the learning rate moves over the run (default `constant`, and when absent; omitted
    /// from config files while constant). The decoupled decay, ς·w, follows the scheduled ς.
    #[serde(default, skip_serializing_if = "crate::skip::is_default")]
    pub lr_schedule: LrSchedule,
    /// Decoupled (AdamW-style) weight decay coefficient w of the S-MuZero learners (`smuzero`,
    /// `smuzero-worst`, `smuzero-random`): after every clipped Adam step θ ← (1 − ς·w)·θ with
    /// ς = `learning_rate`, so the decay per step is exactly ς·w (logged as `decay_per_step`;
    /// see [`crate::train::learner`]). Default [`DEFAULT_WEIGHT_DECAY`]. RobustZero decays with
    /// its adaptive w2 instead (`robust.lambda2`), its `w2` ablation with `robust.w2_fixed`.
    /// Before issue 28 this was a coupled L2 term inside Adam (LightZero's 1e-4), whose effect
    /// depended on the gradients' size; a config file of that time keeps its 1e-4, which now
    /// reads as this decoupled coefficient (a much weaker decay).
    pub weight_decay: f32,
    /// Global gradient-norm clip (default 0.5; 0 disables).
    pub grad_clip_norm: f32,
    /// Unroll steps K (default 5).
    pub unroll_steps: usize,
    /// n of the n-step value target (default 5).
    pub td_steps: usize,
    /// Where the n-step target's bootstrap value comes from: `"search"` (the stored root
    /// values; the native tasks' default, and the value when absent from a config file) or
    /// `"target-net"` (a target network's prediction, recomputed for every batch, see
    /// [`ValueBootstrap`]; the gymnasium environments' default since issue 27's Hopper study).
    #[serde(default)]
    pub value_bootstrap: ValueBootstrap,
    /// Learner updates between copies of θ into the target network of `value_bootstrap =
    /// "target-net"` (default 100; unused with `"search"`). Checkpoints keep the target, so a
    /// resumed run continues from the same one.
    #[serde(default = "target_net_interval")]
    pub target_net_interval: u64,
    /// Replay capacity in steps (default 100,000).
    pub replay_capacity: usize,
    /// Learner updates per collected environment step (default 0.25).
    pub updates_per_env_step: f32,
    /// Steps in replay before the first update (default 2,000).
    pub min_replay_steps: usize,
    /// Environment steps collected per iteration while the learner updates (default 256).
    pub steps_per_iteration: usize,
    /// Online MuZero Reanalyse: stored steps re-searched with the latest networks after every
    /// iteration (whole episodes, round robin over D_WC then D_RC, oldest first; root values
    /// and policy targets overwritten; the root gets exploration noise, as when collecting).
    /// Default 0 (off) for CartPole, 256 for Pendulum (`for_env`); 0 when a config file
    /// predates the key. Offline runs use
    /// `offline.reanalyse_steps_per_iteration` instead. The cursor restarts on `--resume`.
    #[serde(default)]
    pub reanalyse_steps_per_iteration: usize,
    /// Run online Reanalyse on the collectors' thread, after their steps and beside the
    /// learner's updates, with the snapshot the collectors acted with, instead of after the
    /// join with the refreshed one (default false). Its targets then come from weights one
    /// iteration older (the lag is logged as `timing.max_snapshot_lag_updates`) and it skips
    /// the episodes collected in the same iteration until the next lap; the learner reads the
    /// new targets from the next iteration on either way. With `learner_threads` 2 it makes
    /// Pendulum's 50k-step default run 1.31× faster, CartPole's 1.28× (BENCHMARKS.md). Both
    /// stay off by default so that every committed experiment's command reproduces its runs.
    #[serde(default)]
    pub reanalyse_overlap: bool,
    /// What a Reanalyse (online or offline) overwrites: `"all"` (root values, bootstrap and
    /// policy targets; CartPole's default and the value when absent) or `"values"` (root
    /// values and bootstrap; the policy targets recorded at collection are kept; Pendulum's,
    /// which offline retraining from bags inherits: set `"all"` there to refresh the recording
    /// agent's policy targets too).
    #[serde(default)]
    pub reanalyse_targets: ReanalyseTargets,
    /// Environment steps between metric lines and evaluations (default 5,000).
    pub log_interval: u64,
    /// Greedy evaluation episodes per log line (default 10; 0 disables).
    pub eval_episodes: usize,
    /// Visit-count temperatures for the first half, the third quarter and the last quarter of
    /// training (default [1.0, 0.5, 0.25], MuZero's schedule).
    pub temperatures: [f32; 3],
    /// CPU backend (default flex).
    pub backend: Backend,
    /// Flush subnormal floats to zero on the thread that trains this config or loads its
    /// checkpoint, and on the threads it starts afterwards (FTZ + DAZ on x86, FZ on aarch64;
    /// rz_train sets it, see the `rz_fpu` crate). Subnormals appear
    /// in the value/reward softmax tails and slow every matrix product they reach by an order
    /// of magnitude (BENCHMARKS.md). Default true for new runs; a config file written before
    /// this field existed reads as false, which is how those runs were made. A flushed run
    /// need not be bit-identical to an unflushed one: of the seven pairs measured (BENCHMARKS.md)
    /// six had every metrics line except wall_s identical, and CartPole seed 1's losses drifted
    /// in the 5th significant digit after 40k steps, with the same evaluations.
    #[serde(default)]
    pub flush_denormals: bool,
    /// Search settings.
    pub search: SearchConfig,
    /// Network sizes.
    pub net: NetConfig,
    /// Loss weights.
    pub loss: LossConfig,
    /// RobustZero settings (used by `robustzero` and the perturbed S-MuZero baselines).
    #[serde(default)]
    pub robust: RobustConfig,
    /// Observation normalisation by running mean/std (see [`ObsNormMode`]; default `auto`:
    /// on for gymnasium environments, off for the native ones, whose results predate it).
    #[serde(default)]
    pub obs_norm: ObsNormMode,
    /// Rewards are stored (and values learnt) multiplied by this, so returns in the
    /// thousands fit the categorical supports: with discount γ the largest value is about
    /// max|r|·scale/(1−γ), which h maps below `net.value_support_range` (default 1; returns
    /// and evaluations are reported in the environment's units).
    #[serde(default = "unit_scale")]
    pub reward_scale: f64,
    /// Offline retraining from recorded episodes instead of collecting (absent: online).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offline: Option<OfflineConfig>,
}

fn one() -> usize {
    1
}
fn yes() -> bool {
    true
}
fn reanalyse_steps() -> usize {
    256
}
fn offline_updates_per_iteration() -> usize {
    64
}
fn offline_log_interval() -> u64 {
    500
}

/// Offline retraining (MuZero Unplugged style): the replay buffers are filled once from
/// recorded episodes, nothing is collected, and Reanalyse re-searches the recorded
/// observations with the current networks to refresh root values and policy targets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OfflineConfig {
    /// Learner updates to run: the budget of an offline run (replaces `env_steps`).
    pub updates: u64,
    /// Recompute root values and policy targets with the current model (default true; false
    /// trains on the targets recorded with the episodes).
    #[serde(default = "yes")]
    pub reanalyse: bool,
    /// Recorded steps re-searched per iteration, round robin over the data (default 256).
    #[serde(default = "reanalyse_steps")]
    pub reanalyse_steps_per_iteration: usize,
    /// Learner updates per iteration (default 64).
    #[serde(default = "offline_updates_per_iteration")]
    pub updates_per_iteration: usize,
    /// Updates between metric lines, evaluations and checkpoints (default 500).
    #[serde(default = "offline_log_interval")]
    pub log_interval_updates: u64,
    /// The bag files the data came from, in load order (provenance; default empty).
    #[serde(default)]
    pub bags: Vec<String>,
    /// The checkpoint the weights started from (default: none, fresh weights).
    #[serde(default)]
    pub init_checkpoint: Option<String>,
}

impl OfflineConfig {
    /// An offline budget of `updates` with the documented defaults.
    pub fn new(updates: u64) -> Self {
        Self {
            updates,
            reanalyse: true,
            reanalyse_steps_per_iteration: reanalyse_steps(),
            updates_per_iteration: offline_updates_per_iteration(),
            log_interval_updates: offline_log_interval(),
            bags: Vec::new(),
            init_checkpoint: None,
        }
    }

    fn validate(&self) -> Result<(), CoreError> {
        for (field, v) in [
            ("offline.updates", self.updates),
            (
                "offline.updates_per_iteration",
                self.updates_per_iteration as u64,
            ),
            ("offline.log_interval_updates", self.log_interval_updates),
        ] {
            if v == 0 {
                return Err(CoreError::InvalidConfig {
                    field,
                    value: "0".into(),
                    reason: "must be >= 1",
                });
            }
        }
        Ok(())
    }
}

fn unit_scale() -> f64 {
    1.0
}

/// Whether a run normalises the agent's observations.
///
/// With it on, the trainer keeps running per-dimension mean and variance of the clean
/// observations its collectors reach (parallel Welford, SB3 VecNormalize's update), and the
/// representation network reads z = clip((o − μ)/σ, ±10) with the statistics frozen at the
/// last iteration. The checkpoint stores the statistics (`checkpoint/obs_norm.json`);
/// evaluation, the adversaries and `rz_agent` load them with the weights, so every consumer
/// applies the same map. Replay keeps raw observations; attackers perturb raw observations.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObsNormMode {
    /// On for gymnasium environments, off for the native ones.
    #[default]
    Auto,
    /// Always.
    On,
    /// Never.
    Off,
}

impl TrainConfig {
    /// Whether this run normalises observations ([`ObsNormMode`]).
    pub fn normalises_observations(&self) -> bool {
        match self.obs_norm {
            ObsNormMode::Auto => self.env.is_gym(),
            ObsNormMode::On => true,
            ObsNormMode::Off => false,
        }
    }

    /// The defaults for `env` (K, supports and simulations from the released configuration).
    pub fn for_env(env: EnvKind, seed: u64, env_steps: u64) -> Self {
        Self::for_spec(EnvSpec::Native(env), seed, env_steps)
    }

    /// The defaults for any environment. A gymnasium one gets the continuous-control recipe
    /// (K = 20 sampled actions, 50 simulations, 5 uniform root children while exploring, value
    /// targets bootstrapped by a target network, no online Reanalyse), observation
    /// normalisation and a value support for returns in the thousands.
    pub fn for_spec(spec: EnvSpec, seed: u64, env_steps: u64) -> Self {
        let mut search = SearchConfig::default();
        let mut net = NetConfig::default();
        let mut reanalyse_steps_per_iteration = 0;
        let mut reanalyse_targets = ReanalyseTargets::All;
        let mut value_bootstrap = ValueBootstrap::Search;
        match spec.native() {
            None => {
                // Hopper-v5, seed 0, 100k env steps: greedy 2,120 at 90k with the target
                // network's bootstrap against 375 with the stored search values
                // (results/robots/).
                value_bootstrap = ValueBootstrap::TargetNet;
                search.num_sampled_actions = 20;
                search.num_simulations = 50;
                search.root_uniform_samples = 5;
                net.value_support_range = 60;
                net.reward_support_range = 5;
            }
            Some(EnvKind::Cartpole) => {
                search.num_sampled_actions = 2;
                // K = 2 covers both actions; MuZero's 0 for unvisited children measured better
                // here (seed 0, 50k steps: 387.5 vs a ~130 plateau with parent-mean).
                search.unvisited_value = crate::search::UnvisitedValue::Zero;
                net.value_support_range = 25;
                net.reward_support_range = 2;
            }
            Some(EnvKind::Pendulum) => {
                search.num_sampled_actions = 20;
                // The recipe that meets -200 within 50k steps (results/core/pendulum_search,
                // 3-seed median -177.8 against -254.8 without uniform root children and a
                // 50-simulation default that plateaued near -700): 200 simulations, online
                // value Reanalyse and 5 of the 20 root children uniform while exploring.
                search.num_simulations = 200;
                search.root_uniform_samples = 5;
                reanalyse_steps_per_iteration = 256;
                reanalyse_targets = ReanalyseTargets::Values;
                net.value_support_range = 60;
                net.reward_support_range = 5;
            }
        }
        Self {
            robust: RobustConfig::for_env(&spec),
            env: spec,
            algo: Algo::Smuzero,
            seed,
            env_steps,
            num_envs: 8,
            batch_size: 256,
            learner_threads: 1,
            learning_rate: 3e-3,
            lr_schedule: LrSchedule::Constant,
            weight_decay: DEFAULT_WEIGHT_DECAY,
            grad_clip_norm: 0.5,
            unroll_steps: 5,
            td_steps: 5,
            value_bootstrap,
            target_net_interval: target_net_interval(),
            replay_capacity: 100_000,
            updates_per_env_step: 0.25,
            min_replay_steps: 2_000,
            steps_per_iteration: 256,
            reanalyse_steps_per_iteration,
            reanalyse_overlap: false,
            reanalyse_targets,
            log_interval: 5_000,
            eval_episodes: 10,
            temperatures: [1.0, 0.5, 0.25],
            backend: Backend::Flex,
            flush_denormals: true,
            search,
            net,
            loss: LossConfig::default(),
            obs_norm: ObsNormMode::Auto,
            reward_scale: 1.0,
            offline: None,
        }
    }

    /// Rejects values no run can use.
    pub fn validate(&self) -> Result<(), CoreError> {
        self.search.validate()?;
        self.net.validate()?;
        self.validate_numbers()?;
        self.robust.validate()?;
        if let Some(o) = &self.offline {
            o.validate()?;
        }
        if self.robust.refreshes_adversary()
            && !(self.collects_worst_case() && self.offline.is_none())
        {
            return Err(CoreError::InvalidConfig {
                field: "robust.adversary_refresh_every",
                value: self.robust.adversary_refresh_every.to_string(),
                reason: "only an online run that collects a worst-case buffer (smuzero-worst, robustzero without only-rc) has an attacker to refresh",
            });
        }
        if let EnvSpec::Gym(g) = &self.env {
            g.validate()?;
        }
        self.validate_temporal()?;
        if self.robust.eps_unit == crate::perturb::EpsUnit::Std
            && (!self.normalises_observations() || self.robust.refreshes_adversary())
        {
            return Err(CoreError::InvalidConfig {
                field: "robust.eps_unit",
                value: "std".into(),
                reason: "std units need the run's observation normaliser (obs_norm on) and no adversary refresh (it trains in raw units)",
            });
        }
        Ok(())
    }

    /// The temporal consistency needs its head, a head needs the term (an untrained head would
    /// be weights that do nothing), and λ is finite and not negative.
    fn validate_temporal(&self) -> Result<(), CoreError> {
        let (w, dim) = (self.loss.temporal_weight, self.net.temporal_dim);
        let reason = if !(w.is_finite() && w >= 0.0) {
            "must be finite and >= 0"
        } else if w > 0.0 && dim == 0 {
            "needs net.temporal_dim > 0 (the projector and predictor the term trains)"
        } else if w == 0.0 && dim > 0 {
            "is 0 while net.temporal_dim > 0: the head would never be trained"
        } else {
            return Ok(());
        };
        Err(CoreError::InvalidConfig {
            field: "loss.temporal_weight",
            value: w.to_string(),
            reason,
        })
    }

    /// The counts that must be at least 1 and the rates that must be finite and positive.
    fn validate_numbers(&self) -> Result<(), CoreError> {
        let positive = [
            ("num_envs", self.num_envs as u64),
            ("batch_size", self.batch_size as u64),
            ("learner_threads", self.learner_threads as u64),
            ("unroll_steps", self.unroll_steps as u64),
            ("td_steps", self.td_steps as u64),
            ("replay_capacity", self.replay_capacity as u64),
            ("steps_per_iteration", self.steps_per_iteration as u64),
            ("env_steps", self.env_steps),
            ("log_interval", self.log_interval),
            ("target_net_interval", self.target_net_interval),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(CoreError::InvalidConfig {
                    field,
                    value: "0".into(),
                    reason: "must be >= 1",
                });
            }
        }
        // (field, value, whether 0 is allowed, the value as the config file spells it)
        let u = self.updates_per_env_step;
        let rates = [
            (
                "learning_rate",
                self.learning_rate,
                false,
                self.learning_rate.to_string(),
            ),
            ("updates_per_env_step", f64::from(u), true, u.to_string()),
            (
                "reward_scale",
                self.reward_scale,
                false,
                self.reward_scale.to_string(),
            ),
        ];
        if let Some(f) = self.lr_schedule.final_fraction()
            && !(f.is_finite() && (0.0..=1.0).contains(&f))
        {
            return Err(CoreError::InvalidConfig {
                field: "lr_schedule.final_fraction",
                value: f.to_string(),
                reason: "must be in [0, 1]",
            });
        }
        for (field, v, zero_ok, text) in rates {
            if !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))) {
                return Err(CoreError::InvalidConfig {
                    field,
                    value: text,
                    reason: if zero_ok {
                        "must be finite and >= 0"
                    } else {
                        "must be finite and > 0"
                    },
                });
            }
        }
        Ok(())
    }

    /// The learner updates the run plans: `offline.updates` offline, else
    /// `updates_per_env_step` × (`env_steps` − `min_replay_steps`).
    pub fn planned_updates(&self) -> u64 {
        match &self.offline {
            Some(o) => o.updates,
            None => {
                let learnable = self.env_steps.saturating_sub(self.min_replay_steps as u64);
                (f64::from(self.updates_per_env_step) * learnable as f64) as u64
            }
        }
    }

    /// The learning rate of the update after `done` updates (`learning_rate` under the
    /// schedule).
    pub fn learning_rate_at(&self, done: u64) -> f64 {
        self.learning_rate * self.lr_schedule.factor(done, self.planned_updates())
    }

    /// Whether this algorithm collects D_WC under a worst-case attacker.
    pub fn collects_worst_case(&self) -> bool {
        match self.algo {
            Algo::SmuzeroWorst => true,
            Algo::Robustzero => self.robust.uses_wc(),
            Algo::Smuzero | Algo::SmuzeroRandom => false,
        }
    }

    /// The visit temperature at `progress` ∈ [0, 1] of the budget.
    pub fn temperature(&self, progress: f64) -> f32 {
        if progress < 0.5 {
            self.temperatures[0]
        } else if progress < 0.75 {
            self.temperatures[1]
        } else {
            self.temperatures[2]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(cfg: &TrainConfig) -> Option<&'static str> {
        match cfg.validate() {
            Err(CoreError::InvalidConfig { field, .. }) => Some(field),
            _ => None,
        }
    }

    #[test]
    fn the_schedules_factors_by_hand() {
        let near = |a: f64, b: f64| assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        let cos = LrSchedule::Cosine {
            final_fraction: 0.1,
        };
        near(cos.factor(0, 100), 1.0);
        near(cos.factor(50, 100), 0.55); // 0.1 + 0.9 · (1 + cos π/2) / 2
        near(cos.factor(100, 100), 0.1);
        near(cos.factor(400, 100), 0.1); // held after the plan
        let lin = LrSchedule::Linear {
            final_fraction: 0.0,
        };
        near(lin.factor(25, 100), 0.75);
        near(lin.factor(100, 100), 0.0);
        near(LrSchedule::Constant.factor(99, 100), 1.0);
    }

    #[test]
    fn the_schedule_runs_over_the_planned_updates() {
        let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 0, 10_000);
        cfg.min_replay_steps = 2_000;
        cfg.updates_per_env_step = 0.25;
        assert_eq!(cfg.planned_updates(), 2_000);
        cfg.lr_schedule = LrSchedule::Linear {
            final_fraction: 0.5,
        };
        assert!((cfg.learning_rate_at(1_000) - 0.75 * cfg.learning_rate).abs() < 1e-15);
        cfg.offline =
            Some(serde_json::from_value(serde_json::json!({"updates": 4_000})).expect("offline"));
        assert_eq!(cfg.planned_updates(), 4_000);
    }

    #[test]
    fn schedules_are_validated_and_constant_stays_out_of_files() {
        let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 0, 1_000);
        let text = serde_json::to_string(&cfg).expect("serialises");
        assert!(!text.contains("lr_schedule"), "{text}");
        cfg.lr_schedule = LrSchedule::Cosine {
            final_fraction: 1.5,
        };
        assert_eq!(field_of(&cfg), Some("lr_schedule.final_fraction"));
        let mut value = serde_json::to_value(TrainConfig::for_env(EnvKind::Cartpole, 0, 1_000))
            .expect("serialises");
        value["lr_schedule"] = serde_json::json!({"kind": "cosine", "final_fraction": 0.1});
        let read: TrainConfig = serde_json::from_value(value.clone()).expect("a cosine schedule");
        assert_eq!(
            read.lr_schedule,
            LrSchedule::Cosine {
                final_fraction: 0.1
            }
        );
        value["lr_schedule"] = serde_json::json!({"kind": "cosine", "final": 0.1});
        assert!(
            serde_json::from_value::<TrainConfig>(value).is_err(),
            "unknown key accepted"
        );
    }

    #[test]
    fn the_temporal_term_and_its_head_come_together() {
        let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 0, 1000);
        assert_eq!(field_of(&cfg), None, "both off");
        cfg.loss.temporal_weight = 2.0;
        assert_eq!(
            field_of(&cfg),
            Some("loss.temporal_weight"),
            "a term without its head"
        );
        cfg.net.temporal_dim = 16;
        assert_eq!(field_of(&cfg), None, "both on");
        cfg.loss.temporal_weight = 0.0;
        assert_eq!(
            field_of(&cfg),
            Some("loss.temporal_weight"),
            "a head never trained"
        );
        cfg.loss.temporal_weight = f32::NAN;
        assert_eq!(field_of(&cfg), Some("loss.temporal_weight"), "NaN");
    }

    #[test]
    fn the_smoothness_regulariser_needs_a_ball_and_a_step() {
        let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 0, 1000);
        cfg.robust.sa_weight = 0.5;
        assert_eq!(field_of(&cfg), None);
        cfg.robust.sa_steps = 0;
        assert_eq!(field_of(&cfg), Some("robust.sa_weight"), "no PGD step");
        cfg.robust.sa_steps = 3;
        cfg.robust.eps = 0.0;
        assert_eq!(field_of(&cfg), Some("robust.sa_weight"), "an empty ball");
        cfg.robust.eps = 0.1;
        cfg.robust.sa_weight = -1.0;
        assert_eq!(field_of(&cfg), Some("robust.sa_weight"), "negative");
    }
}
