//! The core crate's one error type. Variants carry the numbers that explain them.

use thiserror::Error;

/// Everything that can go wrong inside the core, for callers to report or map to exit codes.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum CoreError {
    /// A vector's length does not match what the environment, space or network expects.
    #[error("{what}: expected length {expected}, got {got}")]
    DimensionMismatch {
        /// What was being checked.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length received.
        got: usize,
    },
    /// A value that must be finite was NaN or infinite.
    #[error("{what}: element {index} is not finite ({value})")]
    NonFinite {
        /// What was being checked.
        what: &'static str,
        /// Index of the first offending element.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A perturbation budget that is negative, NaN or infinite.
    #[error("invalid perturbation budget eps = {0}: it must be finite and >= 0")]
    InvalidEpsilon(f64),
    /// A discrete action index outside its dimension's range.
    #[error("discrete action {index} out of range for dimension {dim} with {choices} choices")]
    ActionOutOfRange {
        /// Discrete dimension.
        dim: usize,
        /// The index given.
        index: i64,
        /// The number of choices in that dimension.
        choices: usize,
    },
    /// A configuration value outside its valid range.
    #[error("invalid configuration: {field} = {value} ({reason})")]
    InvalidConfig {
        /// The configuration field.
        field: &'static str,
        /// The value given, formatted.
        value: String,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// An environment name that the core does not know.
    #[error("unknown environment '{0}' (known: cartpole, pendulum, gym:ID)")]
    UnknownEnv(String),

    /// An environment host failed (a gymnasium worker that died, hung or broke the protocol).
    #[error("environment {env}: {reason}")]
    Environment {
        /// The environment (`gym:Hopper-v5`).
        env: String,
        /// What happened, in the host's words.
        reason: String,
    },
    /// Reading a tensor back from the backend failed.
    #[error("tensor readback failed: {0}")]
    Backend(String),
    /// An attacker could not perturb an observation: its network failed, or its input or
    /// output width does not fit the observations it was given. What it left the agent is
    /// the clean observation, so the collection or evaluation it played in measured no attack
    /// and must not be reported (see [`crate::perturb::AttackFaults`]).
    #[error("attacker '{attacker}' (eps {eps}) could not perturb an observation: {cause}")]
    AttackerFailed {
        /// The attacker's name (`ppo`, `ddpg`, `mad`, ...).
        attacker: String,
        /// Its budget.
        eps: f64,
        /// What went wrong (a dimension mismatch names both widths).
        cause: Box<CoreError>,
    },
    /// A RobustZero batch for the consistency term L_ctr has positions whose episode stored
    /// no clean observation, so the target P1(h(o)) cannot be built. Online collectors record
    /// the clean observation of every perturbed step, so this is a bug there; offline data
    /// (bags without PerturbationInfo) is counted instead (`RobustStats::ctr_clean_missing`).
    #[error(
        "consistency target: {missing} of the {batch} positions sampled from {buffer} have no clean observation (an online run records one for every perturbed step)"
    )]
    MissingCleanObservations {
        /// `D_WC` or `D_RC`.
        buffer: &'static str,
        /// Positions without a clean observation.
        missing: usize,
        /// Positions sampled.
        batch: usize,
    },
    /// Reanalysed targets were to be written into an episode the replay buffer no longer
    /// holds (the buffer changed between searching and writing: a bug of the caller).
    #[error(
        "reanalyse: buffer {stream} no longer holds episode {episode} whose targets were searched"
    )]
    ReanalyseStale {
        /// The buffer (0: D_WC, 1: D_RC).
        stream: usize,
        /// The episode's index.
        episode: usize,
    },
    /// A saved training state (checkpoint's trainer state) does not fit the run restoring it,
    /// or a state could not be taken.
    #[error("saved trainer state: {what}: {reason}")]
    Snapshot {
        /// The part of the state concerned.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// Checks that `v` has length `expected` and only finite values.
pub fn check_vector(what: &'static str, v: &[f32], expected: usize) -> Result<(), CoreError> {
    if v.len() != expected {
        return Err(CoreError::DimensionMismatch {
            what,
            expected,
            got: v.len(),
        });
    }
    if let Some((index, value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(CoreError::NonFinite {
            what,
            index,
            value: f64::from(*value),
        });
    }
    Ok(())
}
