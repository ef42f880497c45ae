//! Action spaces (Box, Discrete, and their product for hybrid tasks) and actions.
//!
//! Inside the core a continuous action lives in the normalised box [-1, 1]^d (the tanh-squashed
//! policy's range); [`ActionSpace::to_env`] maps it affinely onto the environment's bounds.

use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// One continuous dimension's bounds in environment units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bound {
    /// Lower bound.
    pub low: f32,
    /// Upper bound (> low).
    pub high: f32,
}

/// A (possibly hybrid) action space: `continuous.len()` Box dimensions and one categorical
/// choice per entry of `discrete` (its number of choices).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionSpace {
    /// Bounds of each continuous dimension.
    pub continuous: Vec<Bound>,
    /// Number of choices of each discrete dimension.
    pub discrete: Vec<usize>,
}

/// An action of an [`ActionSpace`]: continuous part in [-1, 1] (normalised) and discrete indices.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// Normalised continuous components, each in [-1, 1].
    pub continuous: Vec<f32>,
    /// Discrete indices, each below its dimension's number of choices.
    pub discrete: Vec<u32>,
}

impl ActionSpace {
    /// A single categorical dimension with `n` choices (gymnasium `Discrete(n)`).
    pub fn discrete(n: usize) -> Self {
        Self {
            continuous: Vec::new(),
            discrete: vec![n],
        }
    }

    /// A Box space with the given bounds.
    pub fn boxed(bounds: Vec<Bound>) -> Self {
        Self {
            continuous: bounds,
            discrete: Vec::new(),
        }
    }

    /// Number of continuous dimensions.
    pub fn continuous_dim(&self) -> usize {
        self.continuous.len()
    }

    /// Number of discrete dimensions.
    pub fn discrete_dim(&self) -> usize {
        self.discrete.len()
    }

    /// Width of the network's action encoding: continuous values plus one-hot blocks.
    pub fn encoding_dim(&self) -> usize {
        self.continuous.len() + self.discrete.iter().sum::<usize>()
    }

    /// Width of the policy head's output: mean and log-std per continuous dimension, logits per
    /// discrete choice.
    pub fn policy_dim(&self) -> usize {
        2 * self.continuous.len() + self.discrete.iter().sum::<usize>()
    }

    /// Writes the network encoding of a normalised continuous part and discrete part into `out`
    /// (length [`Self::encoding_dim`]).
    pub fn encode_into(&self, continuous: &[f32], discrete: &[u32], out: &mut [f32]) {
        let dc = self.continuous.len();
        out[..dc].copy_from_slice(continuous);
        let mut offset = dc;
        for (d, &n) in self.discrete.iter().enumerate() {
            let block = &mut out[offset..offset + n];
            block.fill(0.0);
            block[discrete[d] as usize] = 1.0;
            offset += n;
        }
    }

    /// Maps a normalised continuous component of dimension `d` to environment units.
    pub fn to_env(&self, d: usize, normalised: f32) -> f32 {
        let b = self.continuous[d];
        b.low + (normalised.clamp(-1.0, 1.0) + 1.0) * 0.5 * (b.high - b.low)
    }

    /// Maps an environment-unit continuous component of dimension `d` to [-1, 1] (clamped),
    /// the inverse of [`Self::to_env`].
    pub fn from_env(&self, d: usize, value: f32) -> f32 {
        let b = self.continuous[d];
        let width = b.high - b.low;
        if width <= 0.0 {
            return 0.0;
        }
        ((value - b.low) / width * 2.0 - 1.0).clamp(-1.0, 1.0)
    }

    /// Checks that `a` belongs to this space (lengths, finiteness, ranges).
    pub fn validate(&self, a: &Action) -> Result<(), CoreError> {
        crate::error::check_vector("action.continuous", &a.continuous, self.continuous.len())?;
        if a.discrete.len() != self.discrete.len() {
            return Err(CoreError::DimensionMismatch {
                what: "action.discrete",
                expected: self.discrete.len(),
                got: a.discrete.len(),
            });
        }
        for (dim, (&i, &n)) in a.discrete.iter().zip(&self.discrete).enumerate() {
            if i as usize >= n {
                return Err(CoreError::ActionOutOfRange {
                    dim,
                    index: i64::from(i),
                    choices: n,
                });
            }
        }
        Ok(())
    }
}
