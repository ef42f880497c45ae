//! Environments: the native ones with gymnasium-exact dynamics (CartPole-v1, Pendulum-v1)
//! behind one trait, so the trainer runs many of them in-process without Python, and the
//! batched [`VectorEnv`] every collector, evaluator and adversary steps — native copies
//! ([`NativeVecEnv`]) or any gymnasium environment hosted elsewhere (the `rz_gym` crate
//! implements [`EnvFactory`] for [`EnvSpec::Gym`]; the core never starts a process).
//!
//! Exactness against gymnasium 1.4 is proven by golden-trajectory tests
//! (`tests/golden_envs.rs`, fixtures made by `scripts/gen_golden_trajectories.py`).

mod cartpole;
mod pendulum;
mod spec;
mod vector;

pub use cartpole::CartPole;
pub use pendulum::Pendulum;
pub use spec::{EnvSpec, GymEnv};
pub use vector::{BatchStep, EnvFactory, NativeEnvs, NativeVecEnv, SavedEnv, VectorEnv};

use serde::{Deserialize, Serialize};

use crate::error::CoreError;
use crate::rng::CoreRng;
use crate::space::{Action, ActionSpace};

/// What one environment step returns.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub obs: Vec<f32>,
    /// Reward of the transition (f64 as gymnasium computes it).
    pub reward: f64,
    /// The MDP reached a terminal state.
    pub terminated: bool,
    /// The episode was cut by the time limit.
    pub truncated: bool,
}

/// An environment's dynamic state, for checkpoints: the physical state in the units the
/// environment integrates (f64, as gymnasium) and the step counter of the time limit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnvState {
    /// The physical state (CartPole: x, ẋ, θ, θ̇; Pendulum: θ, θ̇).
    pub physics: Vec<f64>,
    /// Steps taken in the current episode.
    pub steps: u32,
}

/// A single-agent episodic environment.
pub trait Environment: Send {
    /// Length of the observation vector.
    fn observation_dim(&self) -> usize;
    /// The action space.
    fn action_space(&self) -> ActionSpace;
    /// Starts a new episode with randomness from `rng`; returns the first observation.
    fn reset(&mut self, rng: &mut CoreRng) -> Vec<f32>;
    /// Applies `action` (normalised continuous part, see [`crate::space`]).
    fn step(&mut self, action: &Action) -> Result<Step, CoreError>;
    /// Time limit of an episode in steps.
    fn max_episode_steps(&self) -> u32;
    /// The dynamic state, for a checkpoint that resumes the episode in progress; `None` for an
    /// environment that cannot save it (the default).
    fn export_state(&self) -> Option<EnvState> {
        None
    }
    /// Puts the environment back in a state [`Environment::export_state`] returned.
    fn import_state(&mut self, state: &EnvState) -> Result<(), CoreError> {
        let _ = state;
        Err(CoreError::Snapshot {
            what: "environment",
            reason: "this environment cannot restore a saved state".into(),
        })
    }
}

/// `state.physics` as an array of `N` values, or the error naming the environment.
pub(crate) fn physics<const N: usize>(
    state: &EnvState,
    what: &'static str,
) -> Result<[f64; N], CoreError> {
    <[f64; N]>::try_from(state.physics.as_slice()).map_err(|_| CoreError::Snapshot {
        what,
        reason: format!(
            "{} physical state values, expected {N}",
            state.physics.len()
        ),
    })
}

/// The environments the core ships natively.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EnvKind {
    /// gymnasium CartPole-v1: 4-d observation, 2 discrete actions, 500-step limit.
    Cartpole,
    /// gymnasium Pendulum-v1: 3-d observation, 1-d torque in [-2, 2], 200-step limit.
    Pendulum,
}

impl EnvKind {
    /// Parses a CLI name (`cartpole`, `pendulum`, or the gymnasium ids).
    pub fn parse(name: &str) -> Result<Self, CoreError> {
        match name.to_ascii_lowercase().as_str() {
            "cartpole" | "cartpole-v1" => Ok(Self::Cartpole),
            "pendulum" | "pendulum-v1" => Ok(Self::Pendulum),
            _ => Err(CoreError::UnknownEnv(name.to_string())),
        }
    }

    /// The short name used in configs and results.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cartpole => "cartpole",
            Self::Pendulum => "pendulum",
        }
    }

    /// The gymnasium id this environment reproduces.
    pub fn gym_id(self) -> &'static str {
        match self {
            Self::Cartpole => "CartPole-v1",
            Self::Pendulum => "Pendulum-v1",
        }
    }

    /// Simulated seconds per step (gymnasium's `tau` / `dt`), the clock of recorded bags.
    pub fn step_seconds(self) -> f64 {
        match self {
            Self::Cartpole => 0.02,
            Self::Pendulum => 0.05,
        }
    }

    /// A fresh environment of this kind.
    pub fn make(self) -> Box<dyn Environment> {
        match self {
            Self::Cartpole => Box::new(CartPole::new()),
            Self::Pendulum => Box::new(Pendulum::new()),
        }
    }
}
