//! A history-aware defense: a bias-estimating Kalman filter in observation space (issue 29).
//!
//! A per-step defense cannot tell a true state from one moved by a constant offset inside the
//! ε-box, and on CartPole a constant corner of the box is already about as strong as a learned
//! attacker. Over time it can: the true state follows the dynamics, and an offset that
//! contradicts them shows in the innovations. This filter
//!
//! 1. fits a linear model of the clean dynamics, o' − o = W·[o; code(a); 1], by ridge
//!    regression on transitions of the agent playing clean ([`LinearDynamics::fit`]; system
//!    identification, as a robot's nominal model would be);
//! 2. runs a steady-state Kalman filter on the state z = [x; b], the true observation and the
//!    offset the attacker adds: x' = A·x + B·u + c, b' = ρ·b, and the received õ = x + b, with
//!    process noise the fit's residual variance (x) and (drift·r)² (b), and measurement noise
//!    (noise·r)² (r the box radius per dimension);
//! 3. keeps both estimates inside the threat model (|b̂| ≤ r, x̂ ∈ B(õ, r)) and hands the agent
//!    x̂ in place of õ: the search, and any ball defense after it, run on the filtered state.
//!
//! Offsets that stay consistent with the dynamics, or dimensions whose offset the dynamics
//! cannot reveal (a cart's position, which nothing depends on), pass through: what the filter
//! removes is what the model can see. The adaptive attackers of `rz_train robustness --filter`
//! are trained against the filtered agent.
//!
//! The small dense algebra (ridge normal equations, the Riccati iteration, a d×d inverse) is
//! written out here rather than pulling a linear-algebra crate into the pure core.

use serde::{Deserialize, Serialize};

use crate::defense::{box_label, box_radius, spec_options};
use crate::error::CoreError;
use crate::perturb::{EpsUnit, Epsilon, StdScale};

fn bad(value: &str, reason: &'static str) -> CoreError {
    CoreError::InvalidConfig {
        field: "filter",
        value: value.to_string(),
        reason,
    }
}

/// A parsed `--filter` / `-p filter:=` value:
/// `none` or `bias[,radius=R][,unit=raw|std][,drift=D][,rho=P][,noise=N]`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FilterSpec {
    /// The box radius, in `unit`; `None`: the evaluation's ε.
    pub radius: Option<Epsilon>,
    /// Its unit; `None`: the evaluation's.
    pub unit: Option<EpsUnit>,
    /// Per-step standard deviation of the offset's change, as a fraction of r (default 0.1).
    pub drift: f64,
    /// The offset's persistence ρ in (0, 1) (default 0.99).
    pub rho: f64,
    /// Measurement noise standard deviation as a fraction of r (default 0.05).
    pub noise: f64,
    /// Pin at 0 the offset of every dimension the fitted dynamics cannot reveal (`pin=on`;
    /// default off). A dimension is blind when its column of A − I is below [`BLIND_TOL`]:
    /// nothing, itself included, depends on it, as a cart's position on CartPole. Its offset
    /// then has no signature, and with drift allowed the filter explains *other* dimensions'
    /// offsets by letting it wander: on CartPole a cart-velocity offset, whose signature is
    /// the position's changes, went into a drifting position offset instead (traced by
    /// `rz_train/tests/filter_trace.rs`). Pinned, its bias has no process noise and stays 0.
    /// Measured there, pinning finds the velocity offset but the pole's angular velocity takes
    /// the confusion over, and the returns under constant corners do not rise
    /// (`results/defenses/NOTES.md`); an option to study, not a default.
    pub pin: bool,
}

/// A dimension whose column of A − I has no entry above this is blind to the filter (see
/// [`FilterSpec::pin`]): its offset moves the one-step prediction by less than 0.1 % of itself.
pub const BLIND_TOL: f64 = 1e-3;

impl FilterSpec {
    /// Parses a spec; `none` is `Ok(None)`.
    pub fn parse(s: &str) -> Result<Option<Self>, CoreError> {
        let usage = "expected none or bias[,radius=R][,unit=raw|std][,drift=D][,rho=P][,noise=N][,pin=on|off]";
        let Some(options) = spec_options(s, "bias", "filter", usage)? else {
            return Ok(None);
        };
        let mut spec = Self {
            radius: None,
            unit: None,
            drift: 0.1,
            rho: 0.99,
            noise: 0.05,
            pin: false,
        };
        for (key, value) in options {
            let number = || -> Result<f64, CoreError> {
                (value.parse::<f64>().ok())
                    .filter(|v| v.is_finite() && *v >= 0.0)
                    .ok_or_else(|| bad(s, "values must be finite numbers >= 0"))
            };
            match key {
                "radius" => spec.radius = Some(Epsilon::new(number()?)?),
                "unit" => spec.unit = Some(EpsUnit::parse(value)?),
                "drift" => spec.drift = number()?,
                "noise" => spec.noise = number()?,
                "rho" => spec.rho = number()?,
                "pin" => {
                    spec.pin = match value {
                        "on" => true,
                        "off" => false,
                        _ => return Err(bad(s, "pin is on or off")),
                    }
                }
                _ => {
                    return Err(bad(
                        s,
                        "unknown option (radius, unit, drift, rho, noise, pin)",
                    ));
                }
            }
        }
        if !(spec.rho > 0.0 && spec.rho < 1.0) || spec.drift <= 0.0 || spec.noise <= 0.0 {
            return Err(bad(s, "needs 0 < rho < 1, drift > 0 and noise > 0"));
        }
        Ok(Some(spec))
    }

    /// The canonical spec string.
    pub fn label(&self) -> String {
        let b = box_label(self.radius, self.unit);
        let pin = if self.pin { ",pin=on" } else { "" };
        format!(
            "bias{b},drift={},rho={},noise={}{pin}",
            self.drift, self.rho, self.noise
        )
    }

    /// The per-dimension radius for `obs_dim` dimensions: the spec's radius (else `eps`) in the
    /// spec's unit (else `unit`; std units scale by the normaliser's σ).
    pub fn radius_for(
        &self,
        obs_dim: usize,
        eps: Option<Epsilon>,
        unit: EpsUnit,
        scale: Option<&StdScale>,
    ) -> Result<(Vec<f64>, Epsilon, EpsUnit), CoreError> {
        let label = self.label();
        let field = ("filter", label.as_str());
        box_radius(field, self.radius, self.unit, obs_dim, eps, unit, scale)
    }
}

/// A linear model of the clean dynamics: o' − o = W·[o; code(a); 1].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinearDynamics {
    /// Observation width d.
    pub obs_dim: usize,
    /// Action encoding width (see [`crate::space::ActionSpace::encode_into`]).
    pub action_dim: usize,
    /// W, `d × (d + action_dim + 1)` row-major.
    pub weights: Vec<f64>,
    /// Residual variance of each output dimension on the fitted transitions.
    pub residual_var: Vec<f64>,
    /// Transitions fitted on.
    pub transitions: usize,
}

/// One clean transition: observation, encoded action, next observation.
#[derive(Clone, Debug)]
pub struct Transition {
    /// o.
    pub obs: Vec<f32>,
    /// code(a).
    pub action: Vec<f32>,
    /// o'.
    pub next: Vec<f32>,
}

impl LinearDynamics {
    /// Ridge regression (penalty `ridge` on every weight but the bias's) on `data`.
    pub fn fit(data: &[Transition], ridge: f64) -> Result<Self, CoreError> {
        let first = data
            .first()
            .ok_or_else(|| bad("fit", "no transitions to fit"))?;
        let (d, e) = (first.obs.len(), first.action.len());
        let m = d + e + 1;
        if data.len() < m {
            return Err(bad("fit", "fewer transitions than regression features"));
        }
        let mut gram = vec![0.0; m * m];
        let mut cross = vec![0.0; m * d];
        let mut phi = vec![0.0; m];
        for t in data {
            check_transition(t, d, e)?;
            features(&t.obs, &t.action, &mut phi);
            for i in 0..m {
                for j in 0..m {
                    gram[i * m + j] += phi[i] * phi[j];
                }
                for k in 0..d {
                    cross[i * d + k] += phi[i] * f64::from(t.next[k] - t.obs[k]);
                }
            }
        }
        for i in 0..m - 1 {
            gram[i * m + i] += ridge;
        }
        let inv = invert(&gram, m).ok_or_else(|| bad("fit", "singular normal equations"))?;
        // W^T = (Φ^T Φ + λ)^-1 Φ^T Y, m × d; stored transposed, d × m.
        let wt = matmul(&inv, &cross, m, m, d);
        let weights = transpose(&wt, m, d);
        let mut model = Self {
            obs_dim: d,
            action_dim: e,
            weights,
            residual_var: vec![0.0; d],
            transitions: data.len(),
        };
        let mut pred = vec![0.0; d];
        for t in data {
            model.predict(&t.obs, &t.action, &mut pred);
            for ((v, &next), p) in model.residual_var.iter_mut().zip(&t.next).zip(&pred) {
                *v += (f64::from(next) - p).powi(2);
            }
        }
        model
            .residual_var
            .iter_mut()
            .for_each(|v| *v /= data.len() as f64);
        Ok(model)
    }

    /// The predicted next observation of `obs` under `action` into `out` (length d).
    pub fn predict(&self, obs: &[f32], action: &[f32], out: &mut [f64]) {
        let m = self.obs_dim + self.action_dim + 1;
        let mut phi = vec![0.0; m];
        features(obs, action, &mut phi);
        for (k, o) in out.iter_mut().enumerate() {
            let row = &self.weights[k * m..(k + 1) * m];
            *o = f64::from(obs[k]) + row.iter().zip(&phi).map(|(w, p)| w * p).sum::<f64>();
        }
    }

    /// A = I + W_o (d × d), B = W_a (d × e), c = W_1 (d).
    fn split(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (d, e) = (self.obs_dim, self.action_dim);
        let m = d + e + 1;
        let mut a = vec![0.0; d * d];
        let mut b = vec![0.0; d * e];
        let mut c = vec![0.0; d];
        for k in 0..d {
            let row = &self.weights[k * m..(k + 1) * m];
            for j in 0..d {
                a[k * d + j] = row[j] + if j == k { 1.0 } else { 0.0 };
            }
            b[k * e..(k + 1) * e].copy_from_slice(&row[d..d + e]);
            c[k] = row[m - 1];
        }
        (a, b, c)
    }
}

fn check_transition(t: &Transition, d: usize, e: usize) -> Result<(), CoreError> {
    crate::error::check_vector("transition observation", &t.obs, d)?;
    crate::error::check_vector("transition action", &t.action, e)?;
    crate::error::check_vector("transition next observation", &t.next, d)
}

fn features(obs: &[f32], action: &[f32], phi: &mut [f64]) {
    let d = obs.len();
    for (p, &o) in phi.iter_mut().zip(obs) {
        *p = f64::from(o);
    }
    for (p, &a) in phi[d..].iter_mut().zip(action) {
        *p = f64::from(a);
    }
    phi[d + action.len()] = 1.0;
}

/// `a` (n × k) times `b` (k × m).
fn matmul(a: &[f64], b: &[f64], n: usize, k: usize, m: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * m];
    for i in 0..n {
        for l in 0..k {
            let x = a[i * k + l];
            if x != 0.0 {
                for j in 0..m {
                    out[i * m + j] += x * b[l * m + j];
                }
            }
        }
    }
    out
}

fn transpose(a: &[f64], n: usize, m: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * m];
    for i in 0..n {
        for j in 0..m {
            out[j * n + i] = a[i * m + j];
        }
    }
    out
}

/// Gauss–Jordan inverse with partial pivoting; `None` when (numerically) singular.
fn invert(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut m = a.to_vec();
    let mut inv = vec![0.0; n * n];
    (0..n).for_each(|i| inv[i * n + i] = 1.0);
    let scale = a.iter().fold(0.0f64, |s, x| s.max(x.abs())).max(1e-300);
    for col in 0..n {
        let pivot =
            (col..n).max_by(|&i, &j| m[i * n + col].abs().total_cmp(&m[j * n + col].abs()))?;
        if m[pivot * n + col].abs() <= 1e-12 * scale {
            return None;
        }
        for j in 0..n {
            m.swap(col * n + j, pivot * n + j);
            inv.swap(col * n + j, pivot * n + j);
        }
        let p = m[col * n + col];
        for j in 0..n {
            m[col * n + j] /= p;
            inv[col * n + j] /= p;
        }
        for i in (0..n).filter(|&i| i != col) {
            let f = m[i * n + col];
            if f != 0.0 {
                for j in 0..n {
                    m[i * n + j] -= f * m[col * n + j];
                    inv[i * n + j] -= f * inv[col * n + j];
                }
            }
        }
    }
    Some(inv)
}

/// The dimensions whose offset the dynamics `a` (`d × d`, row-major) cannot reveal: every
/// entry of their column of A − I is below [`BLIND_TOL`].
pub fn blind_dims(a: &[f64], d: usize) -> Vec<bool> {
    (0..d)
        .map(|k| (0..d).all(|i| (a[i * d + k] - f64::from(u8::from(i == k))).abs() < BLIND_TOL))
        .collect()
}

/// The prepared filter: the model, the box, and the steady-state gain.
#[derive(Clone, Debug)]
pub struct BiasFilter {
    model: LinearDynamics,
    radius: Vec<f64>,
    rho: f64,
    /// K, `2d × d` row-major: the gain of [x; b] on the innovation.
    gain: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    label: String,
}

/// Riccati iterations when computing the steady-state gain.
const RICCATI_STEPS: usize = 5000;

impl BiasFilter {
    /// The filter of `spec` over `model` for a box of per-dimension `radius` (> 0).
    pub fn new(
        spec: &FilterSpec,
        model: LinearDynamics,
        radius: Vec<f64>,
        eps: Epsilon,
        unit: EpsUnit,
    ) -> Result<Self, CoreError> {
        let d = model.obs_dim;
        if radius.len() != d || radius.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(bad(
                &spec.label(),
                "the box radius must be > 0 in every dimension",
            ));
        }
        let (a, b, c) = model.split();
        let q_x: Vec<f64> = model.residual_var.iter().map(|v| v.max(1e-10)).collect();
        let blind = if spec.pin {
            blind_dims(&a, d)
        } else {
            vec![false; d]
        };
        let q_b: Vec<f64> = (radius.iter().zip(&blind))
            .map(|(r, &pinned)| {
                if pinned {
                    0.0
                } else {
                    (spec.drift * r).powi(2)
                }
            })
            .collect();
        let r_y: Vec<f64> = radius.iter().map(|r| (spec.noise * r).powi(2)).collect();
        let gain = steady_gain(&a, spec.rho, &q_x, &q_b, &r_y, d)
            .ok_or_else(|| bad(&spec.label(), "the Kalman gain does not converge"))?;
        let label = FilterSpec {
            radius: Some(eps),
            unit: Some(unit),
            ..spec.clone()
        }
        .label();
        Ok(Self {
            model,
            radius,
            rho: spec.rho,
            gain,
            a,
            b,
            c,
            label,
        })
    }

    /// The resolved spec (radius and unit filled in).
    pub fn label(&self) -> &str {
        &self.label
    }

    /// The dynamics model.
    pub fn model(&self) -> &LinearDynamics {
        &self.model
    }

    /// The steady-state gain K (`2d × d`).
    pub fn gain(&self) -> &[f64] {
        &self.gain
    }

    /// A fresh state for an episode whose first received observation is `obs`: x̂ = õ, b̂ = 0.
    pub fn start(&self, obs: &[f32]) -> FilterState {
        FilterState {
            x: obs.iter().map(|&o| f64::from(o)).collect(),
            b: vec![0.0; obs.len()],
            ..FilterState::default()
        }
    }

    /// One step: the state after `action` (encoded) was played and `obs` received; writes x̂
    /// into `out`.
    pub fn step(&self, s: &mut FilterState, action: &[f32], obs: &[f32], out: &mut [f32]) {
        let d = self.model.obs_dim;
        let e = self.model.action_dim;
        let FilterState { x, b, z, nu } = s;
        z.resize(2 * d, 0.0);
        nu.resize(d, 0.0);
        for k in 0..d {
            let ax: f64 = (0..d).map(|j| self.a[k * d + j] * x[j]).sum();
            let bu: f64 = (0..e)
                .map(|j| self.b[k * e + j] * f64::from(action[j]))
                .sum();
            z[k] = ax + bu + self.c[k];
            z[d + k] = self.rho * b[k];
        }
        for k in 0..d {
            nu[k] = f64::from(obs[k]) - z[k] - z[d + k];
        }
        for (i, zi) in z.iter_mut().enumerate() {
            *zi += (0..d).map(|k| self.gain[i * d + k] * nu[k]).sum::<f64>();
        }
        for k in 0..d {
            let (o, r) = (f64::from(obs[k]), self.radius[k]);
            b[k] = z[d + k].clamp(-r, r);
            x[k] = z[k].clamp(o - r, o + r);
            out[k] = x[k] as f32;
        }
    }
}

impl BiasFilter {
    /// A step whose observation never arrived (lost, or refused as malformed): the time update
    /// alone, x̂ ← A·x̂ + B·a + c and b̂ ← ρ·b̂ after `action` (encoded), with nothing to correct
    /// or clamp them by.
    pub fn coast(&self, s: &mut FilterState, action: &[f32]) {
        let (d, e) = (self.model.obs_dim, self.model.action_dim);
        let x: Vec<f64> = (0..d)
            .map(|k| {
                let ax: f64 = (0..d).map(|j| self.a[k * d + j] * s.x[j]).sum();
                let bu: f64 = (0..e)
                    .map(|j| self.b[k * e + j] * f64::from(action[j]))
                    .sum();
                ax + bu + self.c[k]
            })
            .collect();
        s.x = x;
        s.b.iter_mut().for_each(|b| *b *= self.rho);
    }
}

/// The filter's memory of one episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FilterState {
    /// x̂.
    pub x: Vec<f64>,
    /// b̂.
    pub b: Vec<f64>,
    /// Buffers of [`BiasFilter::step`]: the predicted [x; b] and the innovation.
    z: Vec<f64>,
    nu: Vec<f64>,
}

/// The steady-state Kalman gain of z = [x; b], z' = diag(A, ρI)·z, õ = x + b.
fn steady_gain(
    a: &[f64],
    rho: f64,
    q_x: &[f64],
    q_b: &[f64],
    r_y: &[f64],
    d: usize,
) -> Option<Vec<f64>> {
    let n = 2 * d;
    let mut f = vec![0.0; n * n];
    for i in 0..d {
        for j in 0..d {
            f[i * n + j] = a[i * d + j];
        }
        f[(d + i) * n + d + i] = rho;
    }
    let ft = transpose(&f, n, n);
    let mut p = vec![0.0; n * n];
    (0..d).for_each(|i| {
        p[i * n + i] = q_x[i];
        p[(d + i) * n + d + i] = q_b[i];
    });
    let mut gain = vec![0.0; n * d];
    for _ in 0..RICCATI_STEPS {
        // Predict: P = F P F^T + Q.
        let mut pp = matmul(&matmul(&f, &p, n, n, n), &ft, n, n, n);
        for i in 0..d {
            pp[i * n + i] += q_x[i];
            pp[(d + i) * n + d + i] += q_b[i];
        }
        // H = [I I]: P H^T (n × d) and S = H P H^T + R (d × d).
        let pht: Vec<f64> = (0..n * d)
            .map(|ij| pp[(ij / d) * n + ij % d] + pp[(ij / d) * n + d + ij % d])
            .collect();
        let mut s = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..d {
                s[i * d + j] = pht[i * d + j] + pht[(d + i) * d + j];
            }
            s[i * d + i] += r_y[i];
        }
        let k = matmul(&pht, &invert(&s, d)?, n, d, d);
        // Update: P = (I − K H) P.
        let mut next = pp.clone();
        for i in 0..n {
            for j in 0..n {
                let kh: f64 = (0..d)
                    .map(|l| k[i * d + l] * (pp[l * n + j] + pp[(d + l) * n + j]))
                    .sum();
                next[i * n + j] -= kh;
            }
        }
        let change = k
            .iter()
            .zip(&gain)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        gain = k;
        p = next;
        if change < 1e-12 {
            break;
        }
    }
    gain.iter().all(|g| g.is_finite()).then_some(gain)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_and_products_by_hand() {
        let a = [4.0, 7.0, 2.0, 6.0];
        let inv = invert(&a, 2).expect("invertible");
        let expect = [0.6, -0.7, -0.2, 0.4];
        assert!(
            inv.iter().zip(expect).all(|(x, y)| (x - y).abs() < 1e-12),
            "{inv:?}"
        );
        assert!(invert(&[1.0, 2.0, 2.0, 4.0], 2).is_none());
        assert_eq!(matmul(&[1.0, 2.0], &[3.0, 4.0], 1, 2, 1), vec![11.0]);
        assert_eq!(transpose(&[1.0, 2.0, 3.0], 1, 3), vec![1.0, 2.0, 3.0]);
    }
}

/// Filter states of several streams (environment copies), each restarted when its episode
/// changes.
#[derive(Clone, Debug)]
pub struct FilterBank {
    filter: BiasFilter,
    streams: Vec<Stream>,
}

#[derive(Clone, Debug, Default)]
struct Stream {
    episode: Option<u64>,
    state: FilterState,
    last: Option<Vec<f32>>,
    out: Vec<f32>,
}

impl FilterBank {
    /// `n` streams of `filter`, none started.
    pub fn new(filter: BiasFilter, n: usize) -> Self {
        Self {
            filter,
            streams: vec![Stream::default(); n],
        }
    }

    /// The filter.
    pub fn filter(&self) -> &BiasFilter {
        &self.filter
    }

    /// What stream `j` acts on now in episode `episode`, having received `seen`: x̂ after its
    /// last action, or `seen` itself at the first step of an episode — and after a step whose
    /// action was not booked with [`Self::played`] (a failed search): the filter restarts
    /// there rather than predict from an action it does not know.
    pub fn filtered(&mut self, j: usize, episode: u64, seen: &[f32]) -> &[f32] {
        if j >= self.streams.len() {
            self.streams.resize(j + 1, Stream::default());
        }
        let s = &mut self.streams[j];
        s.out.resize(seen.len(), 0.0);
        match (&s.last, s.episode == Some(episode)) {
            (Some(last), true) => self.filter.step(&mut s.state, last, seen, &mut s.out),
            _ => {
                s.state = self.filter.start(seen);
                s.out.copy_from_slice(seen);
                s.episode = Some(episode);
            }
        }
        s.last = None;
        &s.out
    }

    /// Makes stream `j`'s next [`Self::filtered`] start afresh, as at a new episode.
    pub fn restart(&mut self, j: usize) {
        if let Some(s) = self.streams.get_mut(j) {
            s.episode = None;
        }
    }

    /// A step of stream `j` without an observation (the node refused it): the filter advances
    /// by its model with the action booked for the step before ([`BiasFilter::coast`]) and
    /// predicts the next one from `code`, the action played for this step. A stream with no
    /// booked action (not started, or after a failed search) is left to restart at its next
    /// observation.
    pub fn coast(&mut self, j: usize, code: &[f32]) {
        let Some(s) = self.streams.get_mut(j) else {
            return;
        };
        if let (Some(last), Some(_)) = (&s.last, s.episode) {
            self.filter.coast(&mut s.state, last);
            s.last = Some(code.to_vec());
        }
    }

    /// Books the action stream `j` played after its last [`Self::filtered`] (encoded, see
    /// [`crate::space::ActionSpace::encode_into`]).
    pub fn played(&mut self, j: usize, code: &[f32]) {
        if let Some(s) = self.streams.get_mut(j) {
            s.last = Some(code.to_vec());
        }
    }
}

/// The white-box attack on a model-based filter: an offset that obeys the filter's own model,
/// so that it leaves no innovation to notice. Since the true state follows (about) the same
/// linear model, a phantom trajectory x̃' = A·x̃ + B·a + c started at o + e₀ stays at
/// o + e with e' = A·e — no action needed. The offset starts at `scale` × the corner `signs`
/// of the box, evolves by A every step, and is clamped to the box (where the clamp binds, the
/// phantom stops being consistent; that is the budget's limit, not a choice).
#[derive(Clone, Debug)]
pub struct StealthOffset {
    a: Vec<f64>,
    radius: Vec<f64>,
    start: Vec<f64>,
    e: Vec<f64>,
    eps: Epsilon,
    name: String,
}

impl StealthOffset {
    /// The attack for `model` in a box of per-dimension `radius` (budget `eps`, for reports).
    pub fn new(
        model: &LinearDynamics,
        radius: Vec<f64>,
        signs: &[i8],
        scale: f64,
        eps: Epsilon,
    ) -> Result<Self, CoreError> {
        let d = model.obs_dim;
        if radius.len() != d || signs.len() != d {
            return Err(CoreError::DimensionMismatch {
                what: "stealth attack signs and radius (one per observation dimension)",
                expected: d,
                got: signs.len().min(radius.len()),
            });
        }
        if !(scale > 0.0 && scale <= 1.0) {
            return Err(bad("stealth", "the starting scale must be in (0, 1]"));
        }
        let start: Vec<f64> = (radius.iter().zip(signs))
            .map(|(r, &s)| scale * r * f64::from(s))
            .collect();
        let name = format!("stealth:{}@{scale}", crate::perturb::corner_label(signs));
        Ok(Self {
            a: model.split().0,
            radius,
            e: start.clone(),
            start,
            eps,
            name,
        })
    }
}

impl crate::perturb::Attacker for StealthOffset {
    fn name(&self) -> &str {
        &self.name
    }
    fn eps(&self) -> Epsilon {
        self.eps
    }
    fn perturb(&mut self, clean: &[f32], out: &mut [f32], _rng: &mut crate::rng::CoreRng) {
        let d = self.radius.len();
        for (k, (o, &c)) in out.iter_mut().zip(clean).enumerate() {
            let e = if k < d { self.e[k] } else { 0.0 };
            *o = c + e as f32;
        }
        let next: Vec<f64> = (0..d)
            .map(|k| {
                let ae: f64 = (0..d).map(|j| self.a[k * d + j] * self.e[j]).sum();
                ae.clamp(-self.radius[k], self.radius[k])
            })
            .collect();
        self.e = next;
    }
    fn reset(&mut self) {
        self.e.clone_from(&self.start);
    }
}
