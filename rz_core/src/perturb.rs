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
    /// Standard deviations of the agent's frozen observation normaliser, per dimension: the
    /// ball is |õ_d − o_d| ≤ ε·σ_d (the SA-PPO / ATLA convention for MuJoCo). See [`StdUnits`].
    #[serde(alias = "normalized")]
    Std,
}

impl EpsUnit {
    /// Parses `raw` or `std`.
    pub fn parse(name: &str) -> Result<Self, CoreError> {
        match name {
            "raw" => Ok(Self::Raw),
            "std" => Ok(Self::Std),
            _ => Err(CoreError::InvalidConfig {
                field: "eps_unit",
                value: name.to_string(),
                reason: "expected raw or std",
            }),
        }
    }

    /// The name used in configs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Std => "std",
        }
    }
}

/// The per-dimension mean and standard deviation an ε in [`EpsUnit::Std`] is measured with
/// (the agent's frozen normaliser: [`crate::norm::RunningNorm::std_scale`]).
#[derive(Clone, Debug, PartialEq)]
pub struct StdScale {
    /// Mean per dimension.
    pub mean: Vec<f32>,
    /// Standard deviation per dimension (> 0).
    pub std: Vec<f32>,
}

impl StdScale {
    /// Validates the widths, finiteness and σ > 0.
    pub fn new(mean: Vec<f32>, std: Vec<f32>) -> Result<Self, CoreError> {
        crate::error::check_vector("normaliser mean", &mean, std.len())?;
        crate::error::check_vector("normaliser std", &std, mean.len())?;
        if let Some(index) = std.iter().position(|&s| s <= 0.0) {
            return Err(CoreError::NonFinite {
                what: "normaliser std (must be > 0)",
                index,
                value: f64::from(std[index]),
            });
        }
        Ok(Self { mean, std })
    }

    /// Writes z = (o − μ)/σ of the rows of `obs` into `out` (same length).
    pub fn standardise(&self, obs: &[f32], out: &mut [f32]) {
        let d = self.mean.len();
        for (i, (z, &o)) in out.iter_mut().zip(obs).enumerate() {
            *z = (o - self.mean[i % d]) / self.std[i % d];
        }
    }
}

/// An attacker whose budget is in standard deviations of a normaliser ([`EpsUnit::Std`]).
///
/// The inner attacker works on the standardised observation z = (o − μ)/σ with its own
/// scalar ε; its answer is mapped back, õ = μ + σ·z̃, and clamped per dimension into
/// [o_d − ε·σ_d, o_d + ε·σ_d]. A learned attacker used this way must have been trained in the
/// same units (its input normaliser saw z, see `VictimEnv` with units).
pub struct StdUnits {
    inner: Box<dyn Attacker>,
    scale: SharedScale,
    /// The scale as read at the last episode start.
    now: StdScale,
    z: Vec<f32>,
    z_out: Vec<f32>,
    faults: Option<AttackFaults>,
}

impl StdUnits {
    /// Wraps `inner`, measuring its budget in `scale`'s standard deviations.
    pub fn new(inner: Box<dyn Attacker>, scale: StdScale) -> Self {
        Self::shared(inner, SharedScale::new(scale))
    }

    /// Wraps `inner` with a scale its owner keeps updating (a training run's normaliser,
    /// frozen anew every iteration); read at every episode start.
    pub fn shared(inner: Box<dyn Attacker>, scale: SharedScale) -> Self {
        Self {
            inner,
            now: scale.get(),
            scale,
            z: Vec::new(),
            z_out: Vec::new(),
            faults: None,
        }
    }
}

impl Attacker for StdUnits {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn eps(&self) -> Epsilon {
        self.inner.eps()
    }

    fn perturb(&mut self, clean: &[f32], out: &mut [f32], rng: &mut CoreRng) {
        out.copy_from_slice(clean);
        if clean.len() != self.now.mean.len() {
            if let Some(f) = &self.faults {
                f.record(CoreError::AttackerFailed {
                    attacker: format!("{} (eps in std units)", self.inner.name()),
                    eps: self.inner.eps().get(),
                    cause: Box::new(CoreError::DimensionMismatch {
                        what: "observation for the std-unit normaliser",
                        expected: self.now.mean.len(),
                        got: clean.len(),
                    }),
                });
            }
            return;
        }
        self.z.resize(clean.len(), 0.0);
        self.now.standardise(clean, &mut self.z);
        self.z_out.resize(self.z.len(), 0.0);
        self.inner.perturb(&self.z, &mut self.z_out, rng);
        let e = self.inner.eps().get() as f32;
        let (mean, std) = (&self.now.mean, &self.now.std);
        for (d, o) in out.iter_mut().enumerate() {
            *o = mean[d] + std[d] * self.z_out[d];
            project_dim(clean[d], o, e * std[d]);
        }
    }

    fn reset(&mut self) {
        self.now = self.scale.get();
        self.inner.reset();
    }

    fn report_to(&mut self, faults: &AttackFaults) {
        self.faults = Some(faults.clone());
        self.inner.report_to(faults);
    }
}

/// A [`StdScale`] shared between its owner, who replaces it, and the [`StdUnits`] attackers
/// that read it at every episode start.
#[derive(Clone, Debug)]
pub struct SharedScale(Arc<Mutex<StdScale>>);

impl SharedScale {
    /// A handle on `scale`.
    pub fn new(scale: StdScale) -> Self {
        Self(Arc::new(Mutex::new(scale)))
    }

    /// The current scale.
    pub fn get(&self) -> StdScale {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Replaces the scale (attackers pick it up at their next episode).
    pub fn set(&self, scale: StdScale) {
        *self.0.lock().unwrap_or_else(PoisonError::into_inner) = scale;
    }
}

/// Clamps one component into [c − r, c + r] (non-finite proposals collapse to `c`), shrinking
/// by ulps where f32 rounding would carry it outside.
pub fn project_dim(c: f32, p: &mut f32, r: f32) {
    if !p.is_finite() {
        *p = c;
    }
    let mut v = c + (*p - c).clamp(-r, r);
    while (v - c).abs() > r {
        v = if v > c { v.next_down() } else { v.next_up() };
    }
    *p = v;
}

/// Clamps `perturbed` into the l_inf ball of radius `eps` around `clean`, in place, and
/// returns the resulting ‖õ − o‖∞. Non-finite proposals collapse to the clean value.
pub fn project(clean: &[f32], perturbed: &mut [f32], eps: Epsilon) -> f32 {
    let e = eps.get() as f32;
    let mut linf = 0.0f32;
    for (p, &c) in perturbed.iter_mut().zip(clean) {
        project_dim(c, p, e);
        linf = linf.max((*p - c).abs());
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

/// A constant offset to a corner of the ε-box: õ = o + ε·s with s ∈ {−1, +1}^d, the same at
/// every step. The cheapest adaptive attack there is (a search over corners needs no training)
/// and a strong one where the agent's failure is a biased state estimate (CartPole's angle).
#[derive(Clone, Debug, PartialEq)]
pub struct CornerOffset {
    eps: Epsilon,
    signs: Vec<i8>,
    name: String,
}

impl CornerOffset {
    /// The corner `signs` (each −1 or +1) of the box of half-width `eps`.
    pub fn new(eps: Epsilon, signs: Vec<i8>) -> Result<Self, CoreError> {
        if let Some(index) = signs.iter().position(|&s| s != 1 && s != -1) {
            return Err(CoreError::InvalidConfig {
                field: "corner",
                value: format!("sign {} at dimension {index}", signs[index]),
                reason: "every sign must be -1 or +1",
            });
        }
        let name = format!("corner:{}", corner_label(&signs));
        Ok(Self { eps, signs, name })
    }

    /// The signs.
    pub fn signs(&self) -> &[i8] {
        &self.signs
    }
}

impl Attacker for CornerOffset {
    fn name(&self) -> &str {
        &self.name
    }
    fn eps(&self) -> Epsilon {
        self.eps
    }
    fn perturb(&mut self, clean: &[f32], out: &mut [f32], _rng: &mut CoreRng) {
        let e = self.eps.get() as f32;
        for (d, (o, &c)) in out.iter_mut().zip(clean).enumerate() {
            // A width other than the corner's: the missing dimensions stay clean (the caller's
            // dimension checks report the mismatch; the ball is never left).
            *o = c + e * f32::from(self.signs.get(d).copied().unwrap_or(0));
        }
        project(clean, out, self.eps);
    }
}

/// A corner of the ε-box whose sign flips every `period` steps of an episode (`switch:+-+-@20`):
/// a temporal attack on history-aware defenses, which a constant offset is not (a filter that
/// estimates a slowly changing offset lags one that jumps).
#[derive(Clone, Debug)]
pub struct SwitchingCorner {
    corner: CornerOffset,
    period: u32,
    step: u32,
    name: String,
}

impl SwitchingCorner {
    /// The corner `signs` of the box of half-width `eps`, flipped every `period` ≥ 1 steps.
    pub fn new(eps: Epsilon, signs: Vec<i8>, period: u32) -> Result<Self, CoreError> {
        if period == 0 {
            return Err(CoreError::InvalidConfig {
                field: "switch",
                value: "0".into(),
                reason: "the period must be >= 1 step",
            });
        }
        let name = format!("switch:{}@{period}", corner_label(&signs));
        Ok(Self {
            corner: CornerOffset::new(eps, signs)?,
            period,
            step: 0,
            name,
        })
    }
}

impl Attacker for SwitchingCorner {
    fn name(&self) -> &str {
        &self.name
    }
    fn eps(&self) -> Epsilon {
        self.corner.eps
    }
    fn perturb(&mut self, clean: &[f32], out: &mut [f32], rng: &mut CoreRng) {
        self.corner.perturb(clean, out, rng);
        if (self.step / self.period) % 2 == 1 {
            // The opposite corner: o − (õ − o).
            for (o, &c) in out.iter_mut().zip(clean) {
                *o = 2.0 * c - *o;
            }
        }
        self.step += 1;
    }
    fn reset(&mut self) {
        self.step = 0;
    }
}

/// `+-+-` for the signs (+1, −1, +1, −1): how corners are named in reports and on the CLI.
pub fn corner_label(signs: &[i8]) -> String {
    signs
        .iter()
        .map(|&s| if s > 0 { '+' } else { '-' })
        .collect()
}

/// Parses [`corner_label`]'s text back into signs.
pub fn parse_corner(text: &str) -> Result<Vec<i8>, CoreError> {
    text.chars()
        .map(|c| match c {
            '+' => Ok(1),
            '-' => Ok(-1),
            _ => Err(CoreError::InvalidConfig {
                field: "corner",
                value: text.to_string(),
                reason: "expected a string of + and - (one per observation dimension)",
            }),
        })
        .collect()
}

/// The corners a corner search tries in dimension `dim`: all 2^dim of them, in binary order
/// (dimension 0 the most significant, `-` before `+`), when dim ≤ `exhaustive_up_to`; else
/// `random` distinct corners drawn with `rng` (fewer only when fewer exist).
pub fn corners(
    dim: usize,
    exhaustive_up_to: usize,
    random: usize,
    rng: &mut CoreRng,
) -> Vec<Vec<i8>> {
    let of_bits = |bits: u64| -> Vec<i8> {
        (0..dim)
            .map(|d| {
                if bits >> (dim - 1 - d) & 1 == 1 {
                    1
                } else {
                    -1
                }
            })
            .collect()
    };
    if dim <= exhaustive_up_to.min(20) {
        return (0..1u64 << dim).map(of_bits).collect();
    }
    let mut seen = std::collections::BTreeSet::new();
    let mut out = Vec::new();
    let cap = if dim >= 63 {
        random
    } else {
        random.min(1usize << dim.min(62))
    };
    while out.len() < cap {
        let signs: Vec<i8> = (0..dim)
            .map(|_| if rng.random_bool(0.5) { 1 } else { -1 })
            .collect();
        if seen.insert(signs.clone()) {
            out.push(signs);
        }
    }
    out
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

    /// A corner moves every dimension by exactly ±ε, every step, and names itself.
    #[test]
    fn corner_offset_sits_on_the_corner() {
        let eps = Epsilon::new(0.25).expect("eps");
        let mut att = CornerOffset::new(eps, vec![1, -1, 1]).expect("corner");
        assert_eq!(att.name(), "corner:+-+");
        let mut rng = crate::rng::stream(1, 0, 0);
        let clean = [1.0f32, 0.0, -3.0];
        let mut out = [0.0f32; 3];
        for _ in 0..3 {
            att.perturb(&clean, &mut out, &mut rng);
            assert_eq!(out, [1.25, -0.25, -2.75]);
        }
        assert!(CornerOffset::new(eps, vec![1, 0]).is_err());
        assert_eq!(parse_corner("+-+").expect("parse"), vec![1, -1, 1]);
        assert!(parse_corner("+x").is_err());
    }

    /// A switching corner holds its corner `period` steps, then the opposite one, and starts
    /// over at every episode.
    #[test]
    fn switching_corner_flips_every_period() {
        let eps = Epsilon::new(0.5).expect("eps");
        let mut att = SwitchingCorner::new(eps, vec![1, -1], 2).expect("switch");
        assert_eq!(att.name(), "switch:+-@2");
        let mut rng = crate::rng::stream(1, 0, 0);
        let clean = [1.0f32, 1.0];
        let mut out = [0.0f32; 2];
        let mut seen = Vec::new();
        for _ in 0..5 {
            att.perturb(&clean, &mut out, &mut rng);
            seen.push(out);
        }
        let (a, b) = ([1.5, 0.5], [0.5, 1.5]);
        assert_eq!(seen, [a, a, b, b, a]);
        att.reset();
        att.perturb(&clean, &mut out, &mut rng);
        assert_eq!(out, a);
        assert!(SwitchingCorner::new(eps, vec![1, -1], 0).is_err());
    }

    /// Exhaustive up to the limit (all 2^d, distinct, in binary order); random and distinct
    /// beyond it, never more than exist.
    #[test]
    fn corner_search_enumerates_or_samples() {
        let mut rng = crate::rng::stream(2, 0, 0);
        let c = corners(3, 8, 5, &mut rng);
        assert_eq!(c.len(), 8);
        assert_eq!(c[0], vec![-1, -1, -1]);
        assert_eq!(c[1], vec![-1, -1, 1]);
        assert_eq!(c[7], vec![1, 1, 1]);
        let set: std::collections::BTreeSet<_> = c.iter().collect();
        assert_eq!(set.len(), 8);
        let r = corners(11, 8, 40, &mut rng);
        assert_eq!(r.len(), 40);
        assert!(r.iter().all(|s| s.len() == 11));
        let set: std::collections::BTreeSet<_> = r.iter().collect();
        assert_eq!(set.len(), 40);
        assert_eq!(
            corners(3, 2, 100, &mut rng).len(),
            8,
            "only 8 corners exist"
        );
    }

    /// In std units each dimension's offset reaches ε·σ_d and never exceeds it; a width the
    /// normaliser does not have is a recorded failure, never a silent "no attack".
    #[test]
    fn std_units_scale_the_ball_per_dimension() {
        let eps = Epsilon::new(0.1).expect("eps");
        let std = vec![0.01f32, 1.0, 250.0];
        let inner = noise_attacker("uniform", eps).expect("uniform");
        let scale = StdScale::new(vec![5.0, -1.0, 1e3], std.clone()).expect("scale");
        let mut att = StdUnits::new(inner, scale);
        let faults = AttackFaults::default();
        att.report_to(&faults);
        let mut rng = crate::rng::stream(3, 0, 0);
        let clean = [5.2f32, 0.0, 900.0];
        let mut widest = [0.0f32; 3];
        for _ in 0..2000 {
            let mut out = [0.0f32; 3];
            att.perturb(&clean, &mut out, &mut rng);
            for d in 0..3 {
                let off = (out[d] - clean[d]).abs();
                assert!(off <= 0.1 * std[d], "dim {d}: {off}");
                widest[d] = widest[d].max(off);
            }
        }
        for d in 0..3 {
            assert!(
                widest[d] > 0.09 * std[d],
                "dim {d} reached only {}",
                widest[d]
            );
        }
        faults.check().expect("no failure yet");
        let mut out = [0.0f32; 2];
        att.perturb(&[1.0, 2.0], &mut out, &mut rng);
        assert_eq!(out, [1.0, 2.0]);
        let err = faults.check().expect_err("recorded");
        assert!(err.to_string().contains("std-unit"), "{err}");
        assert!(StdScale::new(vec![0.0], vec![0.0]).is_err());
        assert!(StdScale::new(vec![0.0, 1.0], vec![1.0]).is_err());
    }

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
