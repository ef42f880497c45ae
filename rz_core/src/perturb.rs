//! Observation perturbations inside an l_inf ball: the ε budget newtype, the attacker
//! interface and the black-box random attackers (uniform and Gaussian noise).
//!
//! Every attacker's output passes through [`project`], so ‖õ − o‖∞ ≤ ε holds by construction
//! whatever the attacker proposes. ε is in the units of the observation the attacker is given
//! (raw observations here; see [`EpsUnit`]).

use std::sync::{Arc, Mutex, PoisonError};

use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::CoreError;
use crate::rng::CoreRng;

/// A validated perturbation budget: finite and ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct Epsilon(f64);

impl Epsilon {
    /// Validates `eps`.
    pub fn new(eps: f64) -> Result<Self, CoreError> {
        if eps.is_finite() && eps >= 0.0 {
            Ok(Self(eps))
        } else {
            Err(CoreError::InvalidEpsilon(eps))
        }
    }

    /// No perturbation.
    pub const ZERO: Self = Self(0.0);

    /// The radius.
    pub fn get(self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for Epsilon {
    type Error = CoreError;
    fn try_from(v: f64) -> Result<Self, CoreError> {
        Self::new(v)
    }
}

impl From<Epsilon> for f64 {
    fn from(e: Epsilon) -> f64 {
        e.0
    }
}

/// Whether ε applies to raw observations or running-normalised ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum EpsUnit {
    /// Raw environment observations (what this project uses for CartPole and Pendulum).
    #[default]
    Raw,
    /// Running mean/std normalised observations (the robust-RL convention for MuJoCo).
    Normalized,
}

/// Clamps `perturbed` into the l_inf ball of radius `eps` around `clean`, in place, and
/// returns the resulting ‖õ − o‖∞. Non-finite proposals collapse to the clean value.
pub fn project(clean: &[f32], perturbed: &mut [f32], eps: Epsilon) -> f32 {
    let e = eps.get() as f32;
    let mut linf = 0.0f32;
    for (p, &c) in perturbed.iter_mut().zip(clean) {
        if !p.is_finite() {
            *p = c;
        }
        // Clamp the offset, then re-check: c + δ rounds in f32, so shrink by one ulp step when
        // rounding would carry the result outside the ball.
        let mut v = c + (*p - c).clamp(-e, e);
        while (v - c).abs() > e {
            v = if v > c { v.next_down() } else { v.next_up() };
        }
        *p = v;
        linf = linf.max((v - c).abs());
    }
    linf
}

/// Turns clean observations into the ones an agent sees.
///
/// `perturb` cannot fail: the collector and the evaluator call it once per environment step
/// in their inner loop. An attacker that can fail (a learned or white-box one running a
/// network) writes the clean observation, which is inside the ball, and records the failure in
/// the [`AttackFaults`] it reports to; whoever runs the collection or evaluation checks those
/// after it and returns the failure, so a broken attacker never reads as "no attack".
pub trait Attacker: Send {
    /// A short name (`none`, `uniform`, `gaussian`, ...).
    fn name(&self) -> &str;
    /// The budget.
    fn eps(&self) -> Epsilon;
    /// Writes the perturbed observation into `out` (same length as `clean`), already projected.
    fn perturb(&mut self, clean: &[f32], out: &mut [f32], rng: &mut CoreRng);
    /// Called at every episode start (learned attackers reset recurrent state here).
    fn reset(&mut self) {}
    /// Makes this attacker record its failures in `faults` from now on. The default does
    /// nothing: the noise attackers cannot fail.
    fn report_to(&mut self, _faults: &AttackFaults) {}
}

/// The first failure of the attackers that report to it ([`Attacker::report_to`]), shared by
/// those attackers and the code that runs them: the trainer checks it after every collection,
/// `rz_train eval` after every evaluation. Sticky: once an attacker failed, every check fails.
#[derive(Clone, Debug, Default)]
pub struct AttackFaults(Arc<Mutex<Option<CoreError>>>);

impl AttackFaults {
    /// Records `error` unless an earlier failure is already recorded (the first one explains).
    pub fn record(&self, error: CoreError) {
        let mut first = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if first.is_none() {
            *first = Some(error);
        }
    }

    /// The first recorded failure as an error; `Ok` when every attacker ran.
    pub fn check(&self) -> Result<(), CoreError> {
        match &*self.0.lock().unwrap_or_else(PoisonError::into_inner) {
            Some(e) => Err(e.clone()),
            None => Ok(()),
        }
    }
}

/// `attacker`, reporting its failures to `faults` (for attacker factories).
pub fn reporting(mut attacker: Box<dyn Attacker>, faults: &AttackFaults) -> Box<dyn Attacker> {
    attacker.report_to(faults);
    attacker
}

/// The identity.
#[derive(Clone, Debug, Default)]
pub struct NoAttack;

impl Attacker for NoAttack {
    fn name(&self) -> &str {
        "none"
    }
    fn eps(&self) -> Epsilon {
        Epsilon::ZERO
    }
    fn perturb(&mut self, clean: &[f32], out: &mut [f32], _rng: &mut CoreRng) {
        out.copy_from_slice(clean);
    }
}

/// δ ~ U(−ε, ε) per dimension (the random-case attacker of training and evaluation).
#[derive(Clone, Debug)]
pub struct UniformNoise(pub Epsilon);

impl Attacker for UniformNoise {
    fn name(&self) -> &str {
        "uniform"
    }
    fn eps(&self) -> Epsilon {
        self.0
    }
    fn perturb(&mut self, clean: &[f32], out: &mut [f32], rng: &mut CoreRng) {
        let e = self.0.get() as f32;
        for (o, &c) in out.iter_mut().zip(clean) {
            *o = c + if e > 0.0 {
                rng.random_range(-e..=e)
            } else {
                0.0
            };
        }
        project(clean, out, self.0);
    }
}

/// δ ~ N(0, ε/3) per dimension, clipped to the ball (RP-G, unseen at training).
#[derive(Clone, Debug)]
pub struct GaussianNoise(pub Epsilon);

impl Attacker for GaussianNoise {
    fn name(&self) -> &str {
        "gaussian"
    }
    fn eps(&self) -> Epsilon {
        self.0
    }
    fn perturb(&mut self, clean: &[f32], out: &mut [f32], rng: &mut CoreRng) {
        let sigma = self.0.get() as f32 / 3.0;
        for (o, &c) in out.iter_mut().zip(clean) {
            let z: f32 = StandardNormal.sample(rng);
            *o = c + sigma * z;
        }
        project(clean, out, self.0);
    }
}

/// Builds one of the noise attackers by name (`none`, `uniform`, `gaussian`).
pub fn noise_attacker(mode: &str, eps: Epsilon) -> Result<Box<dyn Attacker>, CoreError> {
    match mode {
        "none" => Ok(Box::new(NoAttack)),
        "uniform" => Ok(Box::new(UniformNoise(eps))),
        "gaussian" => Ok(Box::new(GaussianNoise(eps))),
        other => Err(CoreError::InvalidConfig {
            field: "attack",
            value: other.to_string(),
            reason: "expected none, uniform or gaussian",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsilon_rejects_negative_and_nan() {
        assert!(Epsilon::new(-0.1).is_err());
        assert!(Epsilon::new(f64::NAN).is_err());
        assert!(Epsilon::new(f64::INFINITY).is_err());
        assert!(Epsilon::new(0.0).is_ok());
    }

    #[test]
    fn every_noise_attack_stays_in_the_ball() {
        let mut rng = crate::rng::stream(11, 0, 0);
        for mode in ["none", "uniform", "gaussian"] {
            for &eps in &[0.0, 1e-4, 0.05, 0.2, 3.0] {
                let e = Epsilon::new(eps).expect("valid");
                let mut att = noise_attacker(mode, e).expect("known mode");
                for &scale in &[1e-3f32, 1.0, 1e3] {
                    for _ in 0..500 {
                        let clean: Vec<f32> =
                            (0..6).map(|_| rng.random_range(-scale..scale)).collect();
                        let mut out = vec![0.0; 6];
                        att.perturb(&clean, &mut out, &mut rng);
                        for (o, c) in out.iter().zip(&clean) {
                            assert!((o - c).abs() <= eps as f32, "{mode} eps {eps}: {o} vs {c}");
                        }
                        if eps == 0.0 {
                            assert_eq!(out, clean);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn projection_repairs_non_finite_and_far_proposals() {
        let clean = [1.0f32, -2.0, 1000.0];
        let mut p = [f32::NAN, 5.0, 999.0];
        let linf = project(&clean, &mut p, Epsilon::new(0.1).expect("valid"));
        assert_eq!(p[0], 1.0);
        assert!((p[1] + 1.9).abs() < 1e-6);
        assert!(linf <= 0.1);
    }
}
