//! `mad` and `critic` — two **white-box** attacks (they read the victim's own
//! representation, dynamics and prediction networks through the [`Model`] trait, unlike every
//! other attacker here): within the l_inf ball each searches, gradient-free, for the õ that
//! maximises its [`Objective`]:
//! - `mad`, the maximal action difference (SA-PPO's MAD): KL(π(·|h(o)) ‖ π(·|h(õ))) between the
//!   root policies of the clean and the perturbed observation;
//! - `critic`, the critic attack (Pattanaik et al., 2018) on the victim's own model: minus
//!   Q(o, a(õ)) = r̂(h(o), a) + γ·v̂(g(h(o), a)), the clean state's one-step value of the action
//!   a(õ) the perturbed policy prefers (its mode) — the action change that costs most, where
//!   `mad` takes the largest change whatever it costs.
//!
//! Random restarts (corners and interior points of the ball) are followed by coordinate steps
//! ±s·e_j around the incumbent, halving s when no step improves, until a fixed query budget is
//! spent. One query = one observation through h and f (with `critic`, also the step g, f from
//! the clean latent); the clean observation counts as one (`critic` scores it once more). All queries of a round go through
//! one batched `initial` call (and with `critic` one batched `recurrent` call).
//!
//! The KL is exact for the policy layout of [`crate::policy`]: for the tanh-squashed Gaussian
//! part the KL of the pre-squash Gaussians (tanh is a bijection), plus the categoricals' KL.
//! Both attack the policy prior the search starts from, not the searched action.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use rand::RngExt;

use crate::error::CoreError;
use crate::perturb::{AttackFaults, Attacker, Epsilon, project};
use crate::policy::{MIN_STD, mode_action, softplus};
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

/// What the search in the ball maximises (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Objective {
    /// KL(π(·|h(o)) ‖ π(·|h(õ))): `mad`.
    PolicyKl,
    /// −Q(o, a(õ)) with the victim's discount γ: `critic`.
    Critic {
        /// γ of the one-step value.
        discount: f32,
    },
}

impl Objective {
    /// The attack's name in reports: `mad` or `critic`.
    pub fn name(self) -> &'static str {
        match self {
            Self::PolicyKl => "mad",
            Self::Critic { .. } => "critic",
        }
    }
}

/// What the objective compares the candidates with: the clean observation's policy and latent.
struct Clean {
    policy: Vec<f32>,
    latent: Vec<f32>,
}

/// A white-box attack on a victim model ([`Objective`]: `mad` or `critic`).
pub struct MadAttacker {
    model: Box<dyn Model + Send>,
    eps: Epsilon,
    cfg: MadConfig,
    objective: Objective,
    queries: Arc<AtomicU64>,
    inf: Inference,
    step: Inference,
    batch: Vec<f32>,
    codes: Vec<f32>,
    latents: Vec<f32>,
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
            objective: Objective::PolicyKl,
            queries,
            inf: Inference::default(),
            step: Inference::default(),
            batch: Vec::new(),
            codes: Vec::new(),
            latents: Vec::new(),
            faults: AttackFaults::default(),
        }
    }

    /// The same search for another objective (`mad`'s KL by default).
    pub fn with_objective(mut self, objective: Objective) -> Self {
        self.objective = objective;
        self
    }

    /// Evaluates the candidates in `self.batch` and returns each one's objective.
    fn score(&mut self, d: usize, clean: &Clean) -> Result<Vec<f32>, CoreError> {
        let rows = self.batch.len() / d;
        if rows == 0 {
            return Ok(Vec::new());
        }
        self.model.initial(&self.batch, rows, &mut self.inf)?;
        self.queries.fetch_add(rows as u64, Ordering::Relaxed);
        let p = self.model.action_space().policy_dim();
        let space = self.model.action_space().clone();
        let policy = |r: usize| &self.inf.policy[r * p..(r + 1) * p];
        match self.objective {
            Objective::PolicyKl => Ok((0..rows)
                .map(|r| policy_kl(&space, &clean.policy, policy(r)))
                .collect()),
            Objective::Critic { discount } => {
                let e = space.encoding_dim();
                self.codes.resize(rows * e, 0.0);
                for r in 0..rows {
                    let (c, k) = mode_action(&space, policy(r));
                    space.encode_into(&c, &k, &mut self.codes[r * e..(r + 1) * e]);
                }
                self.latents.clear();
                for _ in 0..rows {
                    self.latents.extend_from_slice(&clean.latent);
                }
                let step = &mut self.step;
                self.model
                    .recurrent(&self.latents, &self.codes, rows, step)?;
                Ok((0..rows)
                    .map(|r| -(step.reward[r] + discount * step.value[r]))
                    .collect())
            }
        }
    }

    fn search(&mut self, clean: &[f32], rng: &mut CoreRng) -> Result<Vec<f32>, CoreError> {
        let d = clean.len();
        let e = self.eps.get() as f32;
        let p = self.model.action_space().policy_dim();
        // The clean policy and latent, and the clean observation's own score (KL 0).
        self.batch.clear();
        self.batch.extend_from_slice(clean);
        self.model.initial(&self.batch, 1, &mut self.inf)?;
        self.queries.fetch_add(1, Ordering::Relaxed);
        let latent = self.model.latent_dim();
        let reference = Clean {
            policy: self.inf.policy[..p].to_vec(),
            latent: self.inf.latent[..latent].to_vec(),
        };
        let mut best_score = match self.objective {
            Objective::PolicyKl => 0.0,
            Objective::Critic { .. } => self.score(d, &reference)?[0],
        };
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
        let scores = self.score(d, &reference)?;
        used += starts;
        for (r, &s) in scores.iter().enumerate() {
            if s > best_score {
                best_score = s;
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
            let scores = self.score(d, &reference)?;
            used += rows;
            let mut improved = false;
            for (r, &s) in scores.iter().enumerate() {
                if s > best_score {
                    best_score = s;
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
        self.objective.name()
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
                    attacker: self.objective.name().into(),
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
    use crate::rng::stream;

    /// One observation x, three actions. The policy prefers action 0 for x < 0.1, action 1 on
    /// [0.1, 0.3) and action 2 beyond, ever more sharply (its KL from the clean policy grows
    /// with x). The latent is x; the one-step value Q(x, a) is 0, −2 and +1 for a = 0, 1, 2.
    struct Regions(ActionSpace);

    impl Model for Regions {
        fn latent_dim(&self) -> usize {
            1
        }
        fn action_space(&self) -> &ActionSpace {
            &self.0
        }
        fn initial(
            &mut self,
            obs: &[f32],
            batch: usize,
            out: &mut Inference,
        ) -> Result<(), CoreError> {
            out.latent = obs.to_vec();
            out.reward = vec![0.0; batch];
            out.value = vec![0.0; batch];
            out.policy = obs
                .iter()
                .flat_map(|&x| match x {
                    x if x < 0.1 => [5.0, 0.0, 0.0],
                    x if x < 0.3 => [0.0, 5.0, 0.0],
                    x => [0.0, 0.0, 5.0 + 50.0 * x],
                })
                .collect();
            Ok(())
        }
        fn recurrent(
            &mut self,
            _latent: &[f32],
            actions: &[f32],
            batch: usize,
            out: &mut Inference,
        ) -> Result<(), CoreError> {
            out.reward = (0..batch)
                .map(|r| [0.0, -2.0, 1.0][(0..3).find(|&a| actions[r * 3 + a] == 1.0).unwrap_or(0)])
                .collect();
            out.value = vec![0.0; batch];
            out.latent = vec![0.0; batch];
            out.policy = vec![0.0; 3 * batch];
            Ok(())
        }
    }

    /// The perturbed observation `objective` picks at x = 0 in the ball of radius 0.5.
    fn attack(objective: Objective) -> f32 {
        let model = Box::new(Regions(ActionSpace::discrete(3)));
        let eps = Epsilon::new(0.5).expect("valid");
        let queries = Arc::new(AtomicU64::new(0));
        let cfg = MadConfig::default();
        let mut att = MadAttacker::new(model, eps, cfg, queries.clone()).with_objective(objective);
        let mut out = [0.0f32];
        att.perturb(&[0.0], &mut out, &mut stream(3, 0, 0));
        assert!(queries.load(Ordering::Relaxed) <= cfg.budget as u64 + 1);
        out[0]
    }

    #[test]
    fn mad_takes_the_largest_change_and_critic_the_costliest() {
        // mad: the largest KL is at the far edge, whose action 2 is the best one to take.
        assert!(attack(Objective::PolicyKl) >= 0.3, "mad");
        // critic: the region of action 1, whose value −2 is the worst.
        let x = attack(Objective::Critic { discount: 0.9 });
        assert!((0.1..0.3).contains(&x), "critic picked {x}");
        assert_eq!(Objective::Critic { discount: 0.9 }.name(), "critic");
    }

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
