//! The policy head's parametrisation and what the search does with it: sampling K actions at a
//! node and their priors.
//!
//! Layout of one state's policy parameters (length [`ActionSpace::policy_dim`]):
//! `[mean; dc] [raw_std; dc] [logits of discrete dim 0] [logits of dim 1] …`.
//! Continuous actions are a Gaussian squashed by tanh into [-1, 1]:
//! u ~ N(mean, σ), σ = softplus(raw_std) + [`MIN_STD`], a = tanh(u). Discrete dimensions are
//! independent categoricals. A hybrid action is the product of both.

use rand::RngExt;
use rand_distr::{Distribution, Gamma, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::rng::CoreRng;
use crate::space::ActionSpace;

/// Lower bound of the Gaussian's standard deviation (pre-squash units).
pub const MIN_STD: f32 = 1e-3;
/// Clamp applied to |a| before atanh when a log-density is evaluated.
pub const ATANH_CLAMP: f32 = 0.999_999;

/// How the pUCT prior of the K sampled children is formed (Hubert et al. 2021, β̂/β·π).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PriorMode {
    /// β̂/β·π with β = π: the empirical distribution of the sample, 1/K per sampled action.
    /// This is also what LightZero's sampled MuZero ends up using (an inverted string
    /// comparison sends its "density" setting to this branch); here it is chosen on purpose.
    #[default]
    Uniform,
    /// π(a_k) renormalised over the sampled set.
    Density,
}

/// softplus(x) = ln(1 + eˣ), computed stably.
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 { x } else { x.exp().ln_1p() }
}

/// The children a node gets when it is expanded.
#[derive(Debug, Default)]
pub struct SampledChildren {
    /// Number of children sampled (≤ K).
    pub count: usize,
    /// Continuous parts, `count × dc`, normalised in [-1, 1].
    pub continuous: Vec<f32>,
    /// Discrete parts, `count × dd`.
    pub discrete: Vec<u32>,
    /// pUCT priors, summing to 1.
    pub prior: Vec<f32>,
    /// Pure discrete spaces only (else empty): the Gumbel noise g of each child, whose
    /// logit + g put it in the Gumbel-top-k sample (the Gumbel root reuses it).
    pub gumbel: Vec<f32>,
}

/// Samples the children of a node from its policy parameters `params`.
///
/// A space with exactly one discrete dimension and nothing else samples `min(K, n)` distinct
/// actions without replacement (Gumbel top-k); any other space draws K independent samples of
/// the product distribution.
///
/// The last `uniform` of the K children (at most K) are drawn uniformly instead of from the
/// policy: continuous parts uniform in [-1, 1], discrete parts uniform over their values (a
/// pure discrete space takes them uniformly, without replacement, from the actions the policy
/// draws left). This is the search's root exploration in the sampling distribution
/// ([`crate::search::SearchConfig::root_uniform_samples`]); the priors below are formed the same
/// way for every child. With `uniform = 0` the random stream is exactly the policy-only one.
pub fn sample_children(
    space: &ActionSpace,
    params: &[f32],
    k: usize,
    uniform: usize,
    prior_mode: PriorMode,
    rng: &mut CoreRng,
    out: &mut SampledChildren,
) {
    let dc = space.continuous_dim();
    let dd = space.discrete_dim();
    out.continuous.clear();
    out.discrete.clear();
    out.prior.clear();
    out.gumbel.clear();
    let pure_discrete = dc == 0 && dd == 1;
    if pure_discrete {
        sample_distinct(&params[..space.discrete[0]], k, uniform, rng, out);
    } else {
        sample_independent(space, params, k, uniform, rng, out);
    }
    match prior_mode {
        PriorMode::Uniform => out.prior.resize(out.count, 1.0 / out.count as f32),
        PriorMode::Density => {
            for c in 0..out.count {
                let lp = log_prob(
                    space,
                    params,
                    &out.continuous[c * dc..(c + 1) * dc],
                    &out.discrete[c * dd..(c + 1) * dd],
                );
                out.prior.push(lp);
            }
            softmax_in_place(&mut out.prior);
        }
    }
}

/// [`sample_children`] for a single discrete dimension with `logits`: `min(k, n)` distinct
/// actions by Gumbel top-k, the last `uniform` of them drawn uniformly from the actions the
/// policy left. Sets `out.discrete`, `out.gumbel` (in action order) and `out.count`.
///
/// Draws one `f32` per action, then (with `uniform > 0`) one per action not taken from the
/// policy.
///
/// # Shapes
/// `logits`: `[n]`; `out.discrete`, `out.gumbel`: `[min(k, n)]`.
fn sample_distinct(
    logits: &[f32],
    k: usize,
    uniform: usize,
    rng: &mut CoreRng,
    out: &mut SampledChildren,
) {
    let n = logits.len();
    let count = k.min(n);
    // Gumbel top-k: the k largest logit + Gumbel noise are a sample without replacement.
    // (key, action, its Gumbel noise g): key = logit + g.
    let mut keyed: Vec<(f32, u32, f32)> = logits
        .iter()
        .enumerate()
        .map(|(i, &l)| {
            let u: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
            let g = -(-u.ln()).ln();
            (l + g, i as u32, g)
        })
        .collect();
    keyed.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let from_policy = count - uniform.min(count);
    // The uniform ones: the actions the policy left, re-keyed flat and drawn in key order
    // (uniform without replacement).
    let rest = &mut keyed[from_policy..];
    if from_policy < count {
        rest.iter_mut().for_each(|e| e.0 = rng.random::<f32>());
        rest.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    }
    // The sample is a set: keep it in index order so the tree's layout is canonical.
    let chosen = &mut keyed[..count];
    chosen.sort_unstable_by_key(|e| e.1);
    out.discrete.extend(chosen.iter().map(|e| e.1));
    out.gumbel.extend(chosen.iter().map(|e| e.2));
    out.count = count;
}

/// [`sample_children`] for any other space: `k` independent samples, the first `k - uniform`
/// from the product distribution of `params`, the rest uniform (continuous parts in [-1, 1],
/// discrete parts over their values). Sets `out.continuous`, `out.discrete` and `out.count`.
///
/// Per child it draws the continuous dimensions in order, then the discrete ones.
///
/// # Shapes
/// `params`: `[policy_dim]`; `out.continuous`: `[k × dc]`; `out.discrete`: `[k × dd]`.
fn sample_independent(
    space: &ActionSpace,
    params: &[f32],
    k: usize,
    uniform: usize,
    rng: &mut CoreRng,
    out: &mut SampledChildren,
) {
    let dc = space.continuous_dim();
    let from_policy = k - uniform.min(k);
    for _ in 0..from_policy {
        for d in 0..dc {
            let mean = params[d];
            let std = softplus(params[dc + d]) + MIN_STD;
            let z: f32 = StandardNormal.sample(rng);
            out.continuous.push((mean + std * z).tanh());
        }
        let mut offset = 2 * dc;
        for &n in &space.discrete {
            out.discrete
                .push(sample_categorical(&params[offset..offset + n], rng));
            offset += n;
        }
    }
    for _ in from_policy..k {
        for _ in 0..dc {
            out.continuous.push(rng.random::<f32>() * 2.0 - 1.0);
        }
        for &n in &space.discrete {
            out.discrete.push(rng.random_range(0..n as u32));
        }
    }
    out.count = k;
}

/// ln π(a)/β(a) for each child of `children`, drawn by [`sample_children`] with its last
/// `uniform` children uniform: the children are a sample of β = (1 − f)·π + f·U, f = uniform /
/// count, with U the uniform density over the action box (2^−dc times 1/n of every discrete
/// dimension) and π the policy's ([`log_prob`]: normalised actions, tanh change of variables
/// included). ln(π/β) = −ln((1 − f) + f·U/π), computed as a log-sum-exp so that neither density
/// under- or overflows. All 0 when no child is uniform. Pure discrete spaces, which
/// [`sample_children`] samples without replacement, are not this mixture: the caller refuses
/// them.
///
/// # Shapes
/// `params`: `[policy_dim]`; `out`: `[children.count]`.
pub fn log_proposal_ratios(
    space: &ActionSpace,
    params: &[f32],
    children: &SampledChildren,
    uniform: usize,
    out: &mut Vec<f32>,
) {
    let (n, dc, dd) = (children.count, space.continuous_dim(), space.discrete_dim());
    out.clear();
    let f = uniform.min(n) as f64 / n.max(1) as f64;
    if f == 0.0 {
        out.resize(n, 0.0);
        return;
    }
    let ln_u = -(dc as f64) * std::f64::consts::LN_2
        - space.discrete.iter().map(|&k| (k as f64).ln()).sum::<f64>();
    for c in 0..n {
        let ln_pi = f64::from(log_prob(
            space,
            params,
            &children.continuous[c * dc..(c + 1) * dc],
            &children.discrete[c * dd..(c + 1) * dd],
        ));
        // ln(β/π) = ln((1 − f) + f·exp(ln U − ln π)), as a log-sum-exp of its two terms.
        let (x, y) = ((1.0 - f).ln(), f.ln() + ln_u - ln_pi);
        let m = x.max(y);
        out.push(-(m + ((x - m).exp() + (y - m).exp()).ln()) as f32);
    }
}

/// Log-density of the action (normalised continuous part, discrete part) under `params`,
/// including the tanh change of variables.
pub fn log_prob(space: &ActionSpace, params: &[f32], continuous: &[f32], discrete: &[u32]) -> f32 {
    let dc = space.continuous_dim();
    let mut lp = 0.0f32;
    for d in 0..dc {
        let a = continuous[d].clamp(-ATANH_CLAMP, ATANH_CLAMP);
        let u = a.atanh();
        let std = softplus(params[dc + d]) + MIN_STD;
        let z = (u - params[d]) / std;
        lp +=
            -0.5 * z * z - std.ln() - 0.5 * (2.0 * std::f32::consts::PI).ln() - (1.0 - a * a).ln();
    }
    let mut offset = 2 * dc;
    for (d, &n) in space.discrete.iter().enumerate() {
        let logits = &params[offset..offset + n];
        lp += logits[discrete[d] as usize] - log_sum_exp(logits);
        offset += n;
    }
    lp
}

/// The action of the policy's mode (tanh of the mean; argmax of each categorical), used by the
/// policy-head-only fallback.
pub fn mode_action(space: &ActionSpace, params: &[f32]) -> (Vec<f32>, Vec<u32>) {
    let dc = space.continuous_dim();
    let continuous = params[..dc].iter().map(|m| m.tanh()).collect();
    let mut discrete = Vec::with_capacity(space.discrete_dim());
    let mut offset = 2 * dc;
    for &n in &space.discrete {
        let logits = &params[offset..offset + n];
        let best = (0..n).fold(0, |b, i| if logits[i] > logits[b] { i } else { b });
        discrete.push(best as u32);
        offset += n;
    }
    (continuous, discrete)
}

fn sample_categorical(logits: &[f32], rng: &mut CoreRng) -> u32 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let total: f32 = logits.iter().map(|l| (l - max).exp()).sum();
    let mut u = rng.random::<f32>() * total;
    for (i, l) in logits.iter().enumerate() {
        u -= (l - max).exp();
        if u <= 0.0 {
            return i as u32;
        }
    }
    (logits.len() - 1) as u32
}

/// ln Σ exp(x), computed stably (−∞ for an empty slice).
pub fn log_sum_exp(x: &[f32]) -> f32 {
    let max = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    max + x.iter().map(|l| (l - max).exp()).sum::<f32>().ln()
}

/// Replaces `v` by softmax(v).
pub fn softmax_in_place(v: &mut [f32]) {
    let max = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut total = 0.0;
    for x in v.iter_mut() {
        *x = (*x - max).exp();
        total += *x;
    }
    for x in v.iter_mut() {
        *x /= total;
    }
}

/// Writes a Dirichlet(α, …, α) sample into `out`.
pub fn dirichlet(alpha: f32, rng: &mut CoreRng, out: &mut [f32]) {
    let Ok(gamma) = Gamma::new(alpha, 1.0) else {
        out.fill(1.0 / out.len() as f32);
        return;
    };
    let mut total = 0.0;
    for x in out.iter_mut() {
        *x = gamma.sample(rng).max(f32::MIN_POSITIVE);
        total += *x;
    }
    for x in out.iter_mut() {
        *x /= total;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;
    use crate::space::Bound;

    #[test]
    fn discrete_sampling_is_without_replacement() {
        let space = ActionSpace::discrete(5);
        let mut rng = stream(1, 0, 0);
        let mut out = SampledChildren::default();
        for _ in 0..100 {
            sample_children(
                &space,
                &[0.1, 2.0, -1.0, 0.0, 0.5],
                3,
                0,
                PriorMode::Uniform,
                &mut rng,
                &mut out,
            );
            assert_eq!(out.count, 3);
            let mut d = out.discrete.clone();
            d.sort();
            d.dedup();
            assert_eq!(d.len(), 3);
            assert!(out.prior.iter().all(|&p| (p - 1.0 / 3.0).abs() < 1e-6));
        }
        sample_children(
            &space,
            &[0.0; 5],
            9,
            0,
            PriorMode::Uniform,
            &mut rng,
            &mut out,
        );
        assert_eq!(out.count, 5, "K larger than n takes every action once");
    }

    #[test]
    fn continuous_samples_follow_the_squashed_gaussian() {
        let space = ActionSpace::boxed(vec![Bound {
            low: -2.0,
            high: 2.0,
        }]);
        let mut rng = stream(2, 0, 0);
        let mut out = SampledChildren::default();
        // mean 0.5, raw_std such that softplus(raw) + MIN_STD = 0.2
        let raw = (0.2f32 - MIN_STD).exp_m1().ln();
        let mut sum = 0.0;
        let n = 2000;
        for _ in 0..n / 20 {
            sample_children(
                &space,
                &[0.5, raw],
                20,
                0,
                PriorMode::Density,
                &mut rng,
                &mut out,
            );
            assert!((out.prior.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            sum += out.continuous.iter().map(|a| a.atanh()).sum::<f32>();
        }
        let mean = sum / n as f32;
        assert!((mean - 0.5).abs() < 0.02, "pre-squash sample mean {mean}");
    }

    #[test]
    fn uniform_children_cover_the_box_while_the_rest_follow_the_policy() {
        let space = ActionSpace::boxed(vec![Bound {
            low: -2.0,
            high: 2.0,
        }]);
        let mut rng = stream(4, 0, 0);
        let mut out = SampledChildren::default();
        // A collapsed policy: mean 0, σ = MIN_STD.
        let params = [0.0, -30.0];
        let (mut far, mut high, mut low) = (0, 0, 0);
        for _ in 0..50 {
            sample_children(
                &space,
                &params,
                20,
                5,
                PriorMode::Uniform,
                &mut rng,
                &mut out,
            );
            assert_eq!(out.count, 20);
            assert!(out.continuous[..15].iter().all(|a| a.abs() < 0.01));
            for &a in &out.continuous[15..] {
                assert!((-1.0..1.0).contains(&a));
                far += usize::from(a.abs() > 0.5);
                high += usize::from(a > 0.9);
                low += usize::from(a < -0.9);
            }
            assert!(out.prior.iter().all(|&p| (p - 0.05).abs() < 1e-6));
        }
        // 250 uniform draws: about half beyond |a| = 0.5, about 12 in each 0.1-wide end.
        assert!((100..150).contains(&far), "{far} of 250 beyond 0.5");
        assert!(
            high > 3 && low > 3,
            "ends: {high} above 0.9, {low} below -0.9"
        );
    }

    #[test]
    fn uniform_discrete_children_come_from_the_actions_the_policy_left() {
        let space = ActionSpace::discrete(6);
        let mut rng = stream(5, 0, 0);
        let mut out = SampledChildren::default();
        // The policy is sure of action 0; two of three children are uniform over the other 5.
        let logits = [50.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut seen = [0u32; 6];
        for _ in 0..200 {
            sample_children(
                &space,
                &logits,
                3,
                2,
                PriorMode::Uniform,
                &mut rng,
                &mut out,
            );
            assert_eq!(out.count, 3);
            assert!(out.discrete.contains(&0), "the policy's action is kept");
            let mut d = out.discrete.clone();
            d.dedup();
            assert_eq!(d.len(), 3, "without replacement: {:?}", out.discrete);
            for &i in &out.discrete {
                seen[i as usize] += 1;
            }
        }
        // Each of actions 1..5 expects 200 · 2/5 = 80 draws.
        assert!(
            seen[1..].iter().all(|&c| (50..110).contains(&c)),
            "{seen:?}"
        );
    }

    #[test]
    fn log_prob_of_a_categorical_is_log_softmax() {
        let space = ActionSpace::discrete(3);
        let lp = log_prob(&space, &[0.0, 0.0, 0.0], &[], &[2]);
        assert!((lp - (1.0f32 / 3.0).ln()).abs() < 1e-6);
    }

    #[test]
    fn dirichlet_sums_to_one() {
        let mut rng = stream(3, 0, 0);
        let mut v = [0.0; 7];
        dirichlet(0.3, &mut rng, &mut v);
        assert!((v.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
}
