//! Run-time defenses: how a searched agent picks its action when the observation it received,
//! õ, may have been moved anywhere in an l_inf box around the true one, o (issue 29).
//!
//! A [`Defense`] is up to two stages: the history-aware filter of [`crate::filter`] on what the
//! agent receives (the search runs on its estimate), then the ε-ball max–min below on what it
//! chooses. A [`Defender`] runs one on several observation streams; evaluation
//! ([`crate::train::evaluate_observed`]), adversary training ([`crate::adversary::VictimEnv`])
//! and the ROS agent all act through it, so an attacker is always trained against the very
//! pipeline it is judged on.
//!
//! **The ε-ball max–min (`ball`).** Since ‖õ − o‖∞ ≤ ε, the true observation lies in the box
//! B(õ, r) with r_d = ε (raw units) or ε·σ_d (std units). The search runs at õ as usual; then
//! every child it visited, a_k, is scored at the centre and at points of the box — its corners:
//! all 2^d when there are at most `points`, else `points` corners drawn afresh at every step —
//! by the model's one-step action value
//!
//! q(s, a) = r̂(g(h(s), a)) + γ·v̂(g(h(s), a)),
//!
//! and each child's searched value Q_k (its backed-up r + γ·Q at õ) is moved by how much its
//! one-step value drops from the centre to the box: s_k = Q_k + Δ_k with
//! Δ_k = agg_p q(p, a_k) − q(õ, a_k), agg = `min`, the worst case over the box (the action
//! rule of CARRL, Everett et al. 2021, with sampled points in place of certified bounds, and
//! the search's deeper value kept as the baseline), or `mean`, an average over it (smoothing).
//! The agent keeps the search's choice (the most visited child) unless another child is less
//! fragile (larger Δ) *and* scores higher; so a box of radius 0 changes nothing. A Δ that is
//! not finite (a point where the model breaks) scores −∞. No retraining is needed; the cost is
//! one initial inference per point and one recurrent inference per point and visited child,
//! batched across every row.
//!
//! An attacker judged against a defended agent must be trained against it with the defense in
//! the loop ([`crate::adversary::VictimSpec::defense`]); otherwise its number means nothing.

use rand::RngExt;
use serde::Serialize;

use crate::error::CoreError;
use crate::filter::{BiasFilter, FilterBank};
use crate::perturb::{EpsUnit, Epsilon, StdScale};
use crate::rng::CoreRng;
use crate::search::{Inference, Model, RootResult};
use crate::space::{Action, ActionSpace};

/// Ball points besides the centre when the spec does not say (every corner up to d = 6).
pub const DEFAULT_POINTS: usize = 64;

/// How the scores of one child over the ball's points are combined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Aggregate {
    /// The worst case over the points (max–min).
    Min,
    /// Their mean (smoothing over the box).
    Mean,
}

impl Aggregate {
    /// Its name in a spec.
    pub fn name(self) -> &'static str {
        match self {
            Self::Min => "min",
            Self::Mean => "mean",
        }
    }
}

/// A parsed `--defense` / `-p defense:=` value:
/// `none` or `ball[,radius=R][,unit=raw|std][,agg=min|mean][,points=N]`.
///
/// Without `radius` (and `unit`), the box is the attack budget of the evaluation it runs in
/// (`rz_train eval --eps`, every ε of `rz_train robustness`); a node has no such budget and
/// needs `radius`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DefenseSpec {
    /// The box's radius, in `unit`; `None`: the evaluation's ε.
    pub radius: Option<Epsilon>,
    /// The radius's unit; `None`: the evaluation's.
    pub unit: Option<EpsUnit>,
    /// How the points' scores are combined.
    pub aggregate: Aggregate,
    /// Points besides the centre (see [`DefenseSpec`]).
    pub points: usize,
}

fn bad(value: &str, reason: &'static str) -> CoreError {
    CoreError::InvalidConfig {
        field: "defense",
        value: value.to_string(),
        reason,
    }
}

/// The `key=value` options of a `NAME[,key=value]...` spec (`None` for `none`); `field` and
/// `usage` make the error of a spec that is neither. Shared by [`DefenseSpec`] and
/// [`crate::filter::FilterSpec`].
pub(crate) fn spec_options<'a>(
    s: &'a str,
    name: &str,
    field: &'static str,
    usage: &'static str,
) -> Result<Option<Vec<(&'a str, &'a str)>>, CoreError> {
    let err = |reason| CoreError::InvalidConfig {
        field,
        value: s.to_string(),
        reason,
    };
    if s == "none" {
        return Ok(None);
    }
    let mut parts = s.split(',');
    if parts.next() != Some(name) {
        return Err(err(usage));
    }
    let options = parts
        .map(|p| {
            p.split_once('=')
                .ok_or_else(|| err("options are key=value"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Some(options))
}

/// `,radius=R,unit=U` for what is set.
pub(crate) fn box_label(radius: Option<Epsilon>, unit: Option<EpsUnit>) -> String {
    let mut s = String::new();
    if let Some(r) = radius {
        s += &format!(",radius={}", r.get());
    }
    if let Some(u) = unit {
        s += &format!(",unit={}", u.name());
    }
    s
}

/// The per-dimension radius of a defense's box for `obs_dim` dimensions: `radius` (else `eps`)
/// in `spec_unit` (else `unit`; std units scale by the normaliser's σ), with the budget and
/// unit it was made from. `field` and `label` name the spec in errors.
#[allow(clippy::too_many_arguments)]
pub(crate) fn box_radius(
    (field, label): (&'static str, &str),
    radius: Option<Epsilon>,
    spec_unit: Option<EpsUnit>,
    obs_dim: usize,
    eps: Option<Epsilon>,
    unit: EpsUnit,
    scale: Option<&StdScale>,
) -> Result<(Vec<f64>, Epsilon, EpsUnit), CoreError> {
    let err = |reason| CoreError::InvalidConfig {
        field,
        value: label.to_string(),
        reason,
    };
    // A zero budget (no attack) is no budget to take a radius from.
    let eps = eps.filter(|e| e.get() > 0.0);
    let r = (radius.or(eps))
        .ok_or_else(|| err("needs radius=R where no attack budget is known (none, or 0)"))?;
    let unit = spec_unit.unwrap_or(unit);
    let per_dim = match unit {
        EpsUnit::Raw => vec![r.get(); obs_dim],
        EpsUnit::Std => {
            let scale =
                scale.ok_or_else(|| err("unit=std needs the agent's observation normaliser"))?;
            crate::error::check_vector("normaliser std", &scale.std, obs_dim)?;
            scale.std.iter().map(|s| r.get() * f64::from(*s)).collect()
        }
    };
    Ok((per_dim, r, unit))
}

impl DefenseSpec {
    /// Parses a spec; `none` is `Ok(None)`.
    pub fn parse(s: &str) -> Result<Option<Self>, CoreError> {
        let usage = "expected none or ball[,radius=R][,unit=raw|std][,agg=min|mean][,points=N]";
        let Some(options) = spec_options(s, "ball", "defense", usage)? else {
            return Ok(None);
        };
        let mut spec = Self {
            radius: None,
            unit: None,
            aggregate: Aggregate::Min,
            points: DEFAULT_POINTS,
        };
        for (key, value) in options {
            match key {
                "radius" => {
                    let r: f64 = value
                        .parse()
                        .map_err(|_| bad(s, "radius must be a number"))?;
                    spec.radius = Some(Epsilon::new(r)?);
                }
                "unit" => spec.unit = Some(EpsUnit::parse(value)?),
                "agg" => {
                    spec.aggregate = match value {
                        "min" => Aggregate::Min,
                        "mean" => Aggregate::Mean,
                        _ => return Err(bad(s, "agg must be min or mean")),
                    }
                }
                "points" => {
                    spec.points = (value.parse().ok().filter(|&p| p >= 1))
                        .ok_or_else(|| bad(s, "points must be an integer >= 1"))?;
                }
                _ => {
                    return Err(bad(
                        s,
                        "unknown option (expected radius, unit, agg, points)",
                    ));
                }
            }
        }
        Ok(Some(spec))
    }

    /// The canonical spec string (parses back to `self`).
    pub fn label(&self) -> String {
        format!(
            "ball{},agg={},points={}",
            box_label(self.radius, self.unit),
            self.aggregate.name(),
            self.points
        )
    }

    /// The defense for observations of width `obs_dim`: the radius is the spec's, else `eps`;
    /// the unit the spec's, else `unit`; std units need the agent's normaliser `scale`.
    pub fn prepare(
        &self,
        obs_dim: usize,
        eps: Option<Epsilon>,
        unit: EpsUnit,
        scale: Option<&StdScale>,
    ) -> Result<BallDefense, CoreError> {
        let label = self.label();
        let (radius, eps, unit) = box_radius(
            ("defense", &label),
            self.radius,
            self.unit,
            obs_dim,
            eps,
            unit,
            scale,
        )?;
        let radius = radius.into_iter().map(|r| r as f32).collect();
        BallDefense::new(radius, self.points, self.aggregate, eps, unit)
    }
}

/// The run-time defenses an agent plays with: a filter on what it receives, then a ball
/// defense on what it chooses (either, both or neither).
#[derive(Clone, Debug, Default)]
pub struct Defense {
    /// The history-aware observation filter ([`crate::filter`]).
    pub filter: Option<BiasFilter>,
    /// The ε-ball max–min over the searched children.
    pub ball: Option<BallDefense>,
}

impl Defense {
    /// No defense.
    pub const NONE: Self = Self {
        filter: None,
        ball: None,
    };

    /// Whether any defense is on.
    pub fn is_on(&self) -> bool {
        self.filter.is_some() || self.ball.is_some()
    }

    /// `filter+ball` labels of what is on (`None` when nothing is), as reports record them.
    pub fn label(&self) -> Option<String> {
        join_labels(
            self.filter.as_ref().map(|f| f.label().to_string()),
            self.ball.as_ref().map(BallDefense::label),
        )
    }
}

/// `filter+ball`, of the parts that are on; `None` when neither is (how reports name a
/// pair of defenses, resolved or as given).
pub fn join_labels(filter: Option<String>, ball: Option<String>) -> Option<String> {
    match (filter, ball) {
        (Some(f), Some(b)) => Some(format!("{f}+{b}")),
        (f, b) => f.or(b),
    }
}

/// A prepared ε-ball max–min defense (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct BallDefense {
    radius: Vec<f32>,
    points: usize,
    aggregate: Aggregate,
    eps: Epsilon,
    unit: EpsUnit,
}

/// What a defense did over a number of decisions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DefenseStats {
    /// Decisions taken.
    pub decisions: u64,
    /// Decisions where the defense picked another child than the search's most visited one.
    pub overrides: u64,
    /// Candidates whose fragility Δ was not finite (scored −∞).
    pub non_finite: u64,
}

/// Buffers [`BallDefense::choose`] reuses between calls, and its answer.
#[derive(Debug, Default)]
pub struct DefenseScratch {
    offsets: Vec<f32>,
    points: Vec<f32>,
    init: Inference,
    latents: Vec<f32>,
    actions: Vec<f32>,
    rec: Inference,
    candidates: Vec<(usize, usize)>,
    /// The chosen child of each row after the last call.
    pub choice: Vec<usize>,
    /// Running totals since the scratch was made.
    pub stats: DefenseStats,
}

impl BallDefense {
    /// A box of per-dimension radius `radius` (finite, ≥ 0), scored at `points` ≥ 1 points
    /// besides its centre; `eps` and `unit` are what the radius was made from (for reports).
    pub fn new(
        radius: Vec<f32>,
        points: usize,
        aggregate: Aggregate,
        eps: Epsilon,
        unit: EpsUnit,
    ) -> Result<Self, CoreError> {
        if let Some(index) = radius.iter().position(|r| !(r.is_finite() && *r >= 0.0)) {
            return Err(CoreError::NonFinite {
                what: "defense radius (must be finite and >= 0)",
                index,
                value: f64::from(radius[index]),
            });
        }
        if points == 0 || radius.is_empty() {
            return Err(bad(
                "points=0",
                "a ball defense needs >= 1 point and >= 1 dimension",
            ));
        }
        Ok(Self {
            radius,
            points,
            aggregate,
            eps,
            unit,
        })
    }

    /// The per-dimension radius.
    pub fn radius(&self) -> &[f32] {
        &self.radius
    }

    /// The budget and unit the radius was made from.
    pub fn budget(&self) -> (Epsilon, EpsUnit) {
        (self.eps, self.unit)
    }

    /// How the points are combined.
    pub fn aggregate(&self) -> Aggregate {
        self.aggregate
    }

    /// The resolved spec (radius and unit filled in), as reports and adversaries record it.
    pub fn label(&self) -> String {
        DefenseSpec {
            radius: Some(self.eps),
            unit: Some(self.unit),
            aggregate: self.aggregate,
            points: self.points,
        }
        .label()
    }

    /// Whether every corner is scored (2^d ≤ points) rather than a fresh sample of them.
    pub fn exhaustive(&self) -> bool {
        let d = self.radius.len();
        d < usize::BITS as usize - 1 && (1usize << d) <= self.points
    }

    /// Points scored per row, the centre included.
    pub fn num_points(&self) -> usize {
        1 + if self.exhaustive() {
            1 << self.radius.len()
        } else {
            self.points
        }
    }

    /// Fills `out` with the offsets of this step's points, `num_points × d`: the centre (0)
    /// first, then every corner in binary order (bit j set: −r_j) or `points` random ones.
    fn offsets(&self, rng: &mut CoreRng, out: &mut Vec<f32>) {
        let d = self.radius.len();
        out.clear();
        out.resize(d, 0.0);
        let n = self.num_points() - 1;
        for c in 0..n {
            for (j, &r) in self.radius.iter().enumerate() {
                let negative = if self.exhaustive() {
                    (c >> j) & 1 == 1
                } else {
                    rng.random::<bool>()
                };
                out.push(if negative { -r } else { r });
            }
        }
    }

    /// Picks one child per row of `results` (the searches of `obs`) into `scratch.choice`.
    ///
    /// # Shapes
    /// `obs`: `[batch, obs_dim]` row-major, the observations the searches ran on; `results`:
    /// at least `batch` roots, row `b` searched at `obs[b]`.
    #[allow(clippy::too_many_arguments)]
    pub fn choose<M: Model + ?Sized>(
        &self,
        model: &mut M,
        obs: &[f32],
        batch: usize,
        results: &[RootResult],
        discount: f32,
        rng: &mut CoreRng,
        scratch: &mut DefenseScratch,
    ) -> Result<(), CoreError> {
        let d = self.radius.len();
        if obs.len() != batch * d {
            return Err(CoreError::DimensionMismatch {
                what: "defended observations",
                expected: batch * d,
                got: obs.len(),
            });
        }
        if results.len() < batch {
            return Err(CoreError::DimensionMismatch {
                what: "defended search results",
                expected: batch,
                got: results.len(),
            });
        }
        self.offsets(rng, &mut scratch.offsets);
        let p = self.num_points();
        scratch.points.clear();
        for row in obs.chunks_exact(d) {
            for offset in scratch.offsets.chunks_exact(d) {
                scratch
                    .points
                    .extend(row.iter().zip(offset).map(|(o, r)| o + r));
            }
        }
        model.initial(&scratch.points, batch * p, &mut scratch.init)?;
        gather_candidates(model, &results[..batch], p, scratch);
        let rows = scratch.candidates.len() * p;
        model.recurrent(&scratch.latents, &scratch.actions, rows, &mut scratch.rec)?;
        self.pick(&results[..batch], p, discount, scratch);
        Ok(())
    }

    /// Each row's choice: the search's, unless a less fragile candidate scores higher.
    fn pick(&self, results: &[RootResult], p: usize, discount: f32, s: &mut DefenseScratch) {
        s.choice.clear();
        s.choice.extend(results.iter().map(RootResult::recommended));
        // (score, fragility) of the search's own choice, then of the best so far.
        let mut best = vec![(f32::NEG_INFINITY, f32::NEG_INFINITY); results.len()];
        let mut scored = Vec::with_capacity(s.candidates.len());
        for (c, &(b, k)) in s.candidates.iter().enumerate() {
            let q = |j: usize| s.rec.reward[c * p + j] + discount * s.rec.value[c * p + j];
            let agg = match self.aggregate {
                Aggregate::Min => (0..p).map(q).fold(f32::INFINITY, min_nan_low),
                Aggregate::Mean => (0..p).map(q).sum::<f32>() / p as f32,
            };
            let shift = agg - q(0);
            let (score, shift) = if shift.is_finite() {
                (results[b].q[k] + shift, shift)
            } else {
                s.stats.non_finite += 1;
                (f32::NEG_INFINITY, f32::NEG_INFINITY)
            };
            scored.push((score, shift));
            if k == s.choice[b] {
                best[b] = (score, shift);
            }
        }
        let base = best.clone();
        for (&(b, k), &(score, shift)) in s.candidates.iter().zip(&scored) {
            if shift > base[b].1 && score > best[b].0 {
                best[b] = (score, shift);
                s.choice[b] = k;
            }
        }
        s.stats.decisions += results.len() as u64;
        s.stats.overrides += s
            .choice
            .iter()
            .zip(results)
            .filter(|(c, r)| **c != r.recommended())
            .count() as u64;
    }
}

/// min that lets NaN win (a NaN point makes the worst case undefined, hence −∞ downstream).
fn min_nan_low(a: f32, b: f32) -> f32 {
    if a.is_nan() || b.is_nan() {
        f32::NAN
    } else {
        a.min(b)
    }
}

/// The candidates of every row (the children its search visited; all of them if it visited
/// none) paired with each point's latent: `latents` and `actions` get one row per candidate
/// and point, candidate-major.
fn gather_candidates<M: Model + ?Sized>(
    model: &M,
    results: &[RootResult],
    p: usize,
    s: &mut DefenseScratch,
) {
    let space = model.action_space();
    let (dc, dd, enc) = (
        space.continuous_dim(),
        space.discrete_dim(),
        space.encoding_dim(),
    );
    let l = model.latent_dim();
    s.candidates.clear();
    s.latents.clear();
    s.actions.clear();
    let mut code = vec![0.0; enc];
    for (b, res) in results.iter().enumerate() {
        let any_visited = res.visits.iter().any(|&v| v > 0);
        for k in (0..res.num_children).filter(|&k| !any_visited || res.visits[k] > 0) {
            s.candidates.push((b, k));
            space.encode_into(
                res.child_continuous(k, dc),
                res.child_discrete(k, dd),
                &mut code,
            );
            for j in 0..p {
                let row = b * p + j;
                s.latents
                    .extend_from_slice(&s.init.latent[row * l..(row + 1) * l]);
                s.actions.extend_from_slice(&code);
            }
        }
    }
}

/// A [`Defense`] at work on `streams` observation streams (environment copies, or a node's
/// one): each stream's filter state, the ball defense's random points and buffers. The caller
/// hands it what each stream received ([`Self::observe`]), searches what it returns, lets it
/// pick the children ([`Self::choose`]) and books the actions played ([`Self::played`]).
#[derive(Debug)]
pub struct Defender {
    ball: Option<BallDefense>,
    bank: Option<FilterBank>,
    rng: CoreRng,
    scratch: DefenseScratch,
    code: Vec<f32>,
}

impl Defender {
    /// `defense` on `streams` streams of a model whose actions encode to `encoding_dim`
    /// values; `rng` draws the ball's random corners.
    pub fn new(defense: &Defense, streams: usize, encoding_dim: usize, rng: CoreRng) -> Self {
        Self {
            ball: defense.ball.clone(),
            bank: (defense.filter.clone()).map(|f| FilterBank::new(f, streams)),
            rng,
            scratch: DefenseScratch::default(),
            code: vec![0.0; encoding_dim],
        }
    }

    /// Appends to `batch` what stream `j` acts on in `episode`, having received `seen`: the
    /// filter's estimate, or `seen` itself without a filter.
    pub fn observe(&mut self, j: usize, episode: u64, seen: &[f32], batch: &mut Vec<f32>) {
        match self.bank.as_mut() {
            Some(b) => batch.extend_from_slice(b.filtered(j, episode, seen)),
            None => batch.extend_from_slice(seen),
        }
    }

    /// Restarts stream `j`'s filter at its next observation, whatever its episode: a
    /// simulator that restarted numbers its episodes from 0 again, so a first step (step 0)
    /// must not be predicted from the previous run's last one.
    pub fn restart(&mut self, j: usize) {
        if let Some(b) = self.bank.as_mut() {
            b.restart(j);
        }
    }

    /// The child each of the first `n` roots acts on (the ball defense's pick, else the
    /// search's recommendation), `results[b]` searched at row `b` of `batch`.
    pub fn choose<M: Model + ?Sized>(
        &mut self,
        model: &mut M,
        batch: &[f32],
        n: usize,
        results: &[RootResult],
        discount: f32,
    ) -> Result<&[usize], CoreError> {
        let s = &mut self.scratch;
        match &self.ball {
            Some(d) => d.choose(model, batch, n, results, discount, &mut self.rng, s)?,
            None => {
                s.choice.clear();
                s.choice
                    .extend(results[..n].iter().map(RootResult::recommended));
            }
        }
        Ok(&self.scratch.choice)
    }

    /// The children of the last [`Self::choose`].
    pub fn choice(&self) -> &[usize] {
        &self.scratch.choice
    }

    /// Books the action stream `j` played (the filter predicts from it).
    pub fn played(&mut self, j: usize, action: &Action, space: &ActionSpace) {
        if let Some(b) = self.bank.as_mut() {
            space.encode_into(&action.continuous, &action.discrete, &mut self.code);
            b.played(j, &self.code);
        }
    }

    /// Books a step of stream `j` whose observation was refused, answered with `action`: the
    /// filter coasts through it ([`FilterBank::coast`]).
    pub fn coasted(&mut self, j: usize, action: &Action, space: &ActionSpace) {
        if let Some(b) = self.bank.as_mut() {
            space.encode_into(&action.continuous, &action.discrete, &mut self.code);
            b.coast(j, &self.code);
        }
    }

    /// The ball defense's counts (`None` without one).
    pub fn stats(&self) -> Option<DefenseStats> {
        self.ball.as_ref().map(|_| self.scratch.stats)
    }
}
