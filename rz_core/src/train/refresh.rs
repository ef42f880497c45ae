//! Worst-case attacker refresh (ATLA-style alternation, Zhang et al. 2021): instead of the
//! released code's attacker that is trained once against S-MuZero and then frozen, the PPO
//! adversary keeps learning against the agent being trained. Every
//! `robust.adversary_refresh_every` agent environment steps it runs
//! `robust.adversary_refresh_steps` PPO steps against the current acting snapshot (greedy
//! search, as the agent is evaluated), and the D_WC collector switches to its new mean policy.
//! Refresh k is due once the agent has taken k intervals of steps; the schedule is the count of
//! refreshes made, so a resumed run that restores the count continues it exactly (an iteration
//! longer than the interval catches up one refresh per iteration).
//!
//! It starts from the given adversary's actor (see [`PpoTrainer::warm_start`]). Off by default:
//! the measured reason to try it is that agents trained against one frozen attacker learn to
//! beat that attacker while a fresh one still breaks them (issue 4's notes).

use crate::adversary::ppo::{PpoConfig, PpoSnapshot, PpoTrainer};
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
    /// PPO environment steps so far (all refreshes of this process).
    pub adv_env_steps: u64,
    /// Mean return of the agent's episodes that finished during this refresh, under the
    /// exploring adversary (None when none finished).
    pub victim_return: Option<f64>,
}

/// An [`AdversaryRefresh`]'s state (checkpoints): the PPO learner whole, the schedule and the
/// last refresh's figures.
#[derive(Clone, Debug, PartialEq)]
pub struct RefreshSnapshot {
    /// Refreshes made.
    pub refreshes: u64,
    /// The agent's mean return during the last refresh.
    pub last_victim_return: Option<f64>,
    /// Wall-clock seconds spent refreshing so far (all processes of the run).
    pub wall_s: f64,
    /// The PPO learner.
    pub ppo: PpoSnapshot,
}

/// The adversary that keeps training, and how many times it has.
pub struct AdversaryRefresh {
    ppo: PpoTrainer,
    eps: Epsilon,
    every: u64,
    steps: u64,
    refreshes: u64,
    last_victim_return: Option<f64>,
    wall_s: f64,
}

impl AdversaryRefresh {
    /// A refresher for `cfg` (which must have `robust.adversary_refresh_every > 0`) training
    /// with `ppo` (the initial adversary's own settings, so its actor fits), warm-started from
    /// `initial`, that has already made `refreshes` refreshes (0 for a fresh run, the
    /// checkpoint's count on resume).
    pub fn new(
        cfg: &TrainConfig,
        envs: std::sync::Arc<dyn crate::env::EnvFactory>,
        ppo: PpoConfig,
        initial: &LearnedAttacker,
        refreshes: u64,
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
            env: cfg.env.clone(),
            envs,
            search: cfg.search.clone(),
            // The refresh trains in raw units, as the run's collectors perturb.
            std_units: None,
            // Training collects undefended.
            defense: crate::defense::Defense::NONE,
        };
        let seed = splitmix64(cfg.seed ^ REFRESH_SEED_SALT);
        let ppo = PpoTrainer::new(ppo, victim, eps, seed)?.warm_start(initial)?;
        Ok(Self {
            ppo,
            eps,
            every,
            steps: cfg.robust.adversary_refresh_steps,
            refreshes,
            last_victim_return: None,
            wall_s: 0.0,
        })
    }

    /// Whether the next refresh is due at `env_steps`.
    pub fn due(&self, env_steps: u64) -> bool {
        env_steps >= (self.refreshes + 1).saturating_mul(self.every)
    }

    /// Trains the adversary for the configured PPO steps against `agent`.
    pub fn run<M: Model + ?Sized>(&mut self, agent: &mut M) -> Result<RefreshReport, CoreError> {
        let start = std::time::Instant::now();
        let target = self.ppo.env_steps() + self.steps;
        let mut returns = Vec::new();
        while self.ppo.env_steps() < target {
            returns.extend(self.ppo.iterate(agent)?.victim_returns);
        }
        self.refreshes += 1;
        self.last_victim_return =
            (!returns.is_empty()).then(|| returns.iter().sum::<f64>() / returns.len() as f64);
        self.wall_s += start.elapsed().as_secs_f64();
        Ok(RefreshReport {
            refreshes: self.refreshes,
            adv_env_steps: self.ppo.env_steps(),
            victim_return: self.last_victim_return,
        })
    }

    /// The adversary's current mean policy, at the run's budget.
    pub fn attacker(&self) -> LearnedAttacker {
        self.ppo.attacker(self.eps)
    }

    /// The PPO settings it trains with.
    pub fn ppo_config(&self) -> &PpoConfig {
        self.ppo.config()
    }

    /// Refreshes so far (restored on resume).
    pub fn refreshes(&self) -> u64 {
        self.refreshes
    }

    /// The agent's mean return during the last refresh (None before one, or when no episode
    /// finished in it).
    pub fn last_victim_return(&self) -> Option<f64> {
        self.last_victim_return
    }

    /// Wall-clock seconds spent refreshing (this process, plus the earlier ones of the run once
    /// a checkpoint's state was imported).
    pub fn wall_s(&self) -> f64 {
        self.wall_s
    }

    /// PPO environment steps so far (this process, or the whole run once a checkpoint's state
    /// was imported).
    pub fn adv_env_steps(&self) -> u64 {
        self.ppo.env_steps()
    }

    /// The state a checkpoint needs to continue exactly (see [`RefreshSnapshot`]).
    pub fn export_state(&self) -> Result<RefreshSnapshot, CoreError> {
        Ok(RefreshSnapshot {
            refreshes: self.refreshes,
            last_victim_return: self.last_victim_return,
            wall_s: self.wall_s,
            ppo: self.ppo.export_state()?,
        })
    }

    /// Continues from a saved state (same PPO settings and environment).
    pub fn import_state(&mut self, s: RefreshSnapshot) -> Result<(), CoreError> {
        self.ppo.import_state(s.ppo)?;
        self.refreshes = s.refreshes;
        self.last_victim_return = s.last_victim_return;
        self.wall_s = s.wall_s;
        Ok(())
    }
}
