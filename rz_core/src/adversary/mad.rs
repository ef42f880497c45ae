//! `mad` — maximal action difference, a **white-box** attack (it reads the victim's own
//! representation and prediction networks through the [`Model`] trait, unlike every other
//! attacker here): within the l_inf ball it searches, gradient-free, for the õ that maximises
//! KL(π(·|h(o)) ‖ π(·|h(õ))) between the root policies of the clean and the perturbed
//! observation. Random restarts (corners and interior points of the ball) are followed by
//! coordinate steps ±s·e_j around the incumbent, halving s when no step improves, until a fixed
//! query budget is spent. One query = one observation through h and f; the clean observation
//! counts as one. All queries of a round go through one batched `initial` call.
//!
//! The KL is exact for the policy layout of [`crate::policy`]: for the tanh-squashed Gaussian
//! part the KL of the pre-squash Gaussians (tanh is a bijection), plus the categoricals' KL.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use rand::RngExt;

use crate::error::CoreError;
use crate::perturb::{AttackFaults, Attacker, Epsilon, project};
use crate::policy::{MIN_STD, softplus};
use crate::rng::CoreRng;
use crate::search::{Inference, Model};
use crate::space::ActionSpace;

/// KL(p ‖ q) between two policies in the [`crate::policy`] layout.
pub fn policy_kl(space: &ActionSpace, p: &[f32], q: &[f32]) -> f32 {
    let dc = space.continuous_dim();
    let mut kl = 0.0f32;
    for d in 0..dc {
        let (mp, mq) = (p[d], q[d]);
        let sp = softplus(p[dc + d]) + MIN_STD;
        let sq = softplus(q[dc + d]) + MIN_STD;
        kl += (sq / sp).ln() + (sp * sp + (mp - mq).powi(2)) / (2.0 * sq * sq) - 0.5;
    }
    let mut offset = 2 * dc;
    for &n in &space.discrete {
        let (lp, lq) = (
            log_softmax(&p[offset..offset + n]),
            log_softmax(&q[offset..offset + n]),
        );
        kl += lp
            .iter()
            .zip(&lq)
            .map(|(a, b)| a.exp() * (a - b))
            .sum::<f32>();
        offset += n;
    }
    kl.max(0.0)
}

fn log_softmax(x: &[f32]) -> Vec<f32> {
    let lse = crate::policy::log_sum_exp(x);
    x.iter().map(|v| v - lse).collect()
}

fn default_budget() -> usize {
    64
}
fn default_restarts() -> usize {
    8
}

/// Settings of the search in the ball.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MadConfig {
    /// Queries per perturbed observation, the clean one included (default 64).
    #[serde(default = "default_budget")]
    pub budget: usize,
    /// Random starting points (default 8; half corners of the ball, half interior points).
    #[serde(default = "default_restarts")]
    pub restarts: usize,
}

impl Default for MadConfig {
    fn default() -> Self {
        Self {
            budget: default_budget(),
            restarts: default_restarts(),
        }
    }
}

/// A victim model read in standardised units: its observations are z = (o − μ)/σ and it hands
/// the model o = μ + σ·z. Wrapped this way the attack searches the ball of radius ε in z, i.e.
/// ε·σ_d per raw dimension, which is what [`crate::perturb::StdUnits`] expects of the attacker
/// it wraps (the white-box attack in [`crate::perturb::EpsUnit::Std`]).
pub struct StdModel {
    inner: Box<dyn Model + Send>,
    scale: crate::perturb::StdScale,
    raw: Vec<f32>,
}

impl StdModel {
    /// `inner`, fed de-standardised observations.
    pub fn new(inner: Box<dyn Model + Send>, scale: crate::perturb::StdScale) -> Self {
        Self {
            inner,
            scale,
            raw: Vec::new(),
        }
    }
}

impl Model for StdModel {
    fn latent_dim(&self) -> usize {
        self.inner.latent_dim()
    }
    fn action_space(&self) -> &ActionSpace {
        self.inner.action_space()
    }
    fn initial(&mut self, obs: &[f32], batch: usize, out: &mut Inference) -> Result<(), CoreError> {
        let d = self.scale.mean.len();
        if d == 0 || obs.len() != batch * d {
            return Err(CoreError::DimensionMismatch {
                what: "observations of the std-unit model",
                expected: batch * d,
                got: obs.len(),
            });
        }
        self.raw.clear();
        self.raw.extend(
            obs.iter()
                .enumerate()
                .map(|(i, z)| self.scale.mean[i % d] + self.scale.std[i % d] * z),
        );
        self.inner.initial(&self.raw, batch, out)
    }
    fn recurrent(
        &mut self,
        latent: &[f32],
        actions: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        self.inner.recurrent(latent, actions, batch, out)
    }
}

/// The white-box KL attack on a victim model.
pub struct MadAttacker {
    model: Box<dyn Model + Send>,
    eps: Epsilon,
    cfg: MadConfig,
    queries: Arc<AtomicU64>,
    inf: Inference,
    batch: Vec<f32>,
    faults: AttackFaults,
}

impl MadAttacker {
    /// An attacker on `model` (its own copy of the victim's networks) with budget `eps`;
    /// `queries` accumulates the number of observations evaluated (shared between attackers
    /// so an evaluation can report its total).
    pub fn new(
        model: Box<dyn Model + Send>,
        eps: Epsilon,
        cfg: MadConfig,
        queries: Arc<AtomicU64>,
    ) -> Self {
        Self {
            model,
            eps,
            cfg,
            queries,
            inf: Inference::default(),
            batch: Vec::new(),
            faults: AttackFaults::default(),
        }
    }

    /// Evaluates the candidates in `self.batch` and returns each one's KL against `clean_pi`.
    fn score(&mut self, d: usize, clean_pi: &[f32]) -> Result<Vec<f32>, CoreError> {
        let rows = self.batch.len() / d;
        if rows == 0 {
            return Ok(Vec::new());
        }
        self.model.initial(&self.batch, rows, &mut self.inf)?;
        self.queries.fetch_add(rows as u64, Ordering::Relaxed);
        let p = self.model.action_space().policy_dim();
        let space = self.model.action_space().clone();
        Ok((0..rows)
            .map(|r| policy_kl(&space, clean_pi, &self.inf.policy[r * p..(r + 1) * p]))
            .collect())
    }

    fn search(&mut self, clean: &[f32], rng: &mut CoreRng) -> Result<Vec<f32>, CoreError> {
        let d = clean.len();
        let e = self.eps.get() as f32;
        let p = self.model.action_space().policy_dim();
        // The clean policy.
        self.batch.clear();
        self.batch.extend_from_slice(clean);
        self.model.initial(&self.batch, 1, &mut self.inf)?;
        self.queries.fetch_add(1, Ordering::Relaxed);
        let clean_pi = self.inf.policy[..p].to_vec();
        let mut used = 1usize;
        // Restarts.
        let starts = self.cfg.restarts.min(self.cfg.budget.saturating_sub(used));
        self.batch.clear();
        for r in 0..starts {
            for &c in clean {
                let delta = if r % 2 == 0 {
                    if rng.random::<bool>() { e } else { -e }
                } else {
                    rng.random_range(-e..=e)
                };
                self.batch.push(c + delta);
            }
            let row = r * d;
            project(clean, &mut self.batch[row..row + d], self.eps);
        }
        let mut best = clean.to_vec();
        let mut best_kl = 0.0f32;
        let scores = self.score(d, &clean_pi)?;
        used += starts;
        for (r, &s) in scores.iter().enumerate() {
            if s > best_kl {
                best_kl = s;
                best.copy_from_slice(&self.batch[r * d..(r + 1) * d]);
            }
        }
        // Coordinate steps around the incumbent.
        let mut step = e;
        while used < self.cfg.budget && step > e * 1e-3 {
            let room = self.cfg.budget - used;
            self.batch.clear();
            let mut rows = 0;
            'fill: for j in 0..d {
                for sign in [1.0f32, -1.0] {
                    if rows == room {
                        break 'fill;
                    }
                    let start = self.batch.len();
                    self.batch.extend_from_slice(&best);
                    self.batch[start + j] += sign * step;
                    project(clean, &mut self.batch[start..start + d], self.eps);
                    rows += 1;
                }
            }
            let scores = self.score(d, &clean_pi)?;
            used += rows;
            let mut improved = false;
            for (r, &s) in scores.iter().enumerate() {
                if s > best_kl {
                    best_kl = s;
                    best.copy_from_slice(&self.batch[r * d..(r + 1) * d]);
                    improved = true;
                }
            }
            if !improved {
                step *= 0.5;
            }
        }
        Ok(best)
    }
}

impl Attacker for MadAttacker {
    fn name(&self) -> &str {
        "mad"
    }

    fn eps(&self) -> Epsilon {
        self.eps
    }

    fn perturb(&mut self, clean: &[f32], out: &mut [f32], rng: &mut CoreRng) {
        out.copy_from_slice(clean);
        if self.eps.get() > 0.0 {
            // A failed model call leaves the observation clean and is reported.
            match self.search(clean, rng) {
                Ok(best) => out.copy_from_slice(&best),
                Err(cause) => self.faults.record(CoreError::AttackerFailed {
                    attacker: "mad".into(),
                    eps: self.eps.get(),
                    cause: Box::new(cause),
                }),
            }
        }
        project(clean, out, self.eps);
    }

    fn report_to(&mut self, faults: &AttackFaults) {
        self.faults = faults.clone();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kl_is_zero_on_equal_policies_and_positive_otherwise() {
        let space = ActionSpace::discrete(3);
        assert!(policy_kl(&space, &[0.1, 0.2, 0.3], &[0.1, 0.2, 0.3]).abs() < 1e-6);
        assert!(policy_kl(&space, &[2.0, 0.0, 0.0], &[0.0, 2.0, 0.0]) > 0.5);
        let boxed = ActionSpace::boxed(vec![crate::space::Bound {
            low: -1.0,
            high: 1.0,
        }]);
        assert!(policy_kl(&boxed, &[0.0, 0.0], &[0.0, 0.0]).abs() < 1e-6);
        assert!(policy_kl(&boxed, &[0.0, 0.0], &[1.0, 0.0]) > 0.1);
    }
}
