//! Worst-case attacker refresh (ATLA-style alternation, Zhang et al. 2021): instead of the
//! released code's attacker that is trained once against S-MuZero and then frozen, the PPO
//! adversary keeps learning against the agent being trained. Every
//! `robust.adversary_refresh_every` agent environment steps it runs
//! `robust.adversary_refresh_steps` PPO steps against the current acting snapshot (greedy
//! search, as the agent is evaluated), and the D_WC collector switches to its new mean policy.
//!
//! It starts from the given adversary's actor (see [`PpoTrainer::warm_start`]). Off by default:
//! the measured reason to try it is that agents trained against one frozen attacker learn to
//! beat that attacker while a fresh one still breaks them (issue 4's notes).

use crate::adversary::ppo::{PpoConfig, PpoTrainer};
use crate::adversary::{LearnedAttacker, VictimSpec};
use crate::config::TrainConfig;
use crate::error::CoreError;
use crate::perturb::Epsilon;
use crate::rng::splitmix64;
use crate::search::Model;

/// Salt of the refresh learner's seed (kept apart from every other stream of the run).
const REFRESH_SEED_SALT: u64 = 0x5EED_A77A_C4E5;

/// What one refresh measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefreshReport {
    /// Refreshes so far.
    pub refreshes: u64,
    /// PPO environment steps so far (all refreshes).
    pub adv_env_steps: u64,
    /// Mean return of the agent's episodes that finished during this refresh, under the
    /// exploring adversary (NaN when none finished).
    pub victim_return: f64,
}

/// The adversary that keeps training, and when it trains next.
pub struct AdversaryRefresh {
    ppo: PpoTrainer,
    ppo_cfg: PpoConfig,
    eps: Epsilon,
    every: u64,
    steps: u64,
    next_at: u64,
    refreshes: u64,
    last_victim_return: Option<f64>,
    wall_s: f64,
}

impl AdversaryRefresh {
    /// A refresher for `cfg` (which must have `robust.adversary_refresh_every > 0`) training
    /// with `ppo` (the initial adversary's own settings, so its actor fits), warm-started from
    /// `initial`, whose first refresh comes at the first multiple of the interval after
    /// `env_steps` (0 for a fresh run, the checkpoint's count on resume).
    pub fn new(
        cfg: &TrainConfig,
        ppo: PpoConfig,
        initial: &LearnedAttacker,
        env_steps: u64,
    ) -> Result<Self, CoreError> {
        let every = cfg.robust.adversary_refresh_every;
        if every == 0 {
            return Err(CoreError::InvalidConfig {
                field: "robust.adversary_refresh_every",
                value: "0".into(),
                reason: "the run does not refresh its adversary",
            });
        }
        let eps = Epsilon::new(cfg.robust.eps)?;
        let victim = VictimSpec {
            env: cfg.env,
            search: cfg.search.clone(),
        };
        let seed = splitmix64(cfg.seed ^ REFRESH_SEED_SALT);
        let ppo_cfg = ppo;
        let ppo = PpoTrainer::new(ppo_cfg.clone(), victim, eps, seed)?.warm_start(initial)?;
        Ok(Self {
            ppo,
            ppo_cfg,
            eps,
            every,
            steps: cfg.robust.adversary_refresh_steps,
            next_at: (env_steps / every + 1) * every,
            // On resume: the refreshes the run had made (one per interval passed).
            refreshes: env_steps / every,
            last_victim_return: None,
            wall_s: 0.0,
        })
    }

    /// Whether a refresh is due at `env_steps`.
    pub fn due(&self, env_steps: u64) -> bool {
        env_steps >= self.next_at
    }

    /// Trains the adversary for the configured PPO steps against `agent` and schedules the
    /// next refresh after `env_steps`.
    pub fn run<M: Model + ?Sized>(
        &mut self,
        agent: &mut M,
        env_steps: u64,
    ) -> Result<RefreshReport, CoreError> {
        let start = std::time::Instant::now();
        let target = self.ppo.env_steps() + self.steps;
        let mut returns = Vec::new();
        while self.ppo.env_steps() < target {
            returns.extend(self.ppo.iterate(agent)?.victim_returns);
        }
        self.refreshes += 1;
        while self.next_at <= env_steps {
            self.next_at += self.every;
        }
        let victim_return = if returns.is_empty() {
            f64::NAN
        } else {
            returns.iter().sum::<f64>() / returns.len() as f64
        };
        self.last_victim_return = victim_return.is_finite().then_some(victim_return);
        self.wall_s += start.elapsed().as_secs_f64();
        Ok(RefreshReport {
            refreshes: self.refreshes,
            adv_env_steps: self.ppo.env_steps(),
            victim_return,
        })
    }

    /// The adversary's current mean policy, at the run's budget.
    pub fn attacker(&self) -> LearnedAttacker {
        self.ppo.attacker(self.eps)
    }

    /// The PPO settings it trains with.
    pub fn ppo_config(&self) -> &PpoConfig {
        &self.ppo_cfg
    }

    /// Refreshes so far.
    pub fn refreshes(&self) -> u64 {
        self.refreshes
    }

    /// The agent's mean return during the last refresh (None before one, or when no episode
    /// finished in it).
    pub fn last_victim_return(&self) -> Option<f64> {
        self.last_victim_return
    }

    /// Wall-clock seconds spent refreshing (this process).
    pub fn wall_s(&self) -> f64 {
        self.wall_s
    }

    /// PPO environment steps so far.
    pub fn adv_env_steps(&self) -> u64 {
        self.ppo.env_steps()
    }
}
