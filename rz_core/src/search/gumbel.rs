//! Gumbel MuZero's rules (Danihelka et al., "Policy improvement by planning with Gumbel",
//! ICLR 2022), following mctx's `gumbel_muzero_policy`: sequential halving at the root,
//! the deterministic improved-policy rule inside the tree, and σ of the completed Q values
//! (`qtransform_completed_by_mix_value`: mixed value for unvisited children, min-max
//! rescaled over the node's children, scaled by (c_visit + max N) · c_scale).
//!
//! Written against the paper's equations and mctx's documented behaviour; the visit schedule
//! is [`considered_visits`], checked by hand in `tests/search_gumbel.rs`.

use super::SearchConfig;
use super::tree::Forest;
use crate::policy::{log_sum_exp, softmax_in_place};
use crate::rng::CoreRng;
use crate::space::ActionSpace;
use rand::RngExt;

/// Logits below this are clamped (mctx's `low_logit`), so that a zero prior stays finite.
const LOW_LOGIT: f32 = -1e9;
/// Smallest spread the rescaling of completed Q values divides by (mctx's ε).
const RESCALE_EPS: f32 = 1e-8;

/// Scratch buffers of the Gumbel rules, kept in the search arena.
#[derive(Debug, Default)]
pub(super) struct GumbelScratch {
    /// Per simulation: the visit count of the root child sequential halving visits next.
    pub sequence: Vec<u32>,
    /// σ(completed Q) of the node's children.
    sigma: Vec<f32>,
    /// Softmax scratch over the node's children.
    probs: Vec<f32>,
}

/// The visit count the root child visited at each of `sims` simulations must have, for `m`
/// considered children (mctx's `get_sequence_of_considered_visits`): phases of
/// max(1, ⌊sims / (⌈log2 m⌉ · n)⌋) visits to each of the n children still considered, n
/// halving (never below 2) after every phase. Within a phase every considered child has the
/// same count, so the phase contributes n copies of it per round.
pub(super) fn considered_visits(m: usize, sims: usize, out: &mut Vec<u32>) {
    out.clear();
    if m <= 1 {
        out.extend(0..sims as u32);
        return;
    }
    let log2max = (usize::BITS - (m - 1).leading_zeros()) as usize; // ⌈log2 m⌉ ≥ 1
    let (mut n, mut visits) = (m, 0u32);
    while out.len() < sims {
        let extra = (sims / (log2max * n)).max(1);
        for _ in 0..extra {
            out.extend(std::iter::repeat_n(visits, n));
            visits += 1;
        }
        n = (n / 2).max(2);
    }
    out.truncate(sims);
}

/// Writes the prior logits of the `count` children of a node expanded from `params`, starting
/// at `first`: log π(a) for a pure discrete space, ln(prior) otherwise.
pub(super) fn write_logits(
    forest: &mut Forest,
    space: &ActionSpace,
    params: &[f32],
    first: usize,
    count: usize,
) {
    let pure_discrete = space.continuous_dim() == 0 && space.discrete_dim() == 1;
    if pure_discrete {
        let logits = &params[..space.discrete[0]];
        let lse = log_sum_exp(logits);
        for id in first..first + count {
            let a = forest.act_d[id] as usize;
            forest.logit[id] = (logits[a] - lse).max(LOW_LOGIT);
        }
    } else {
        for id in first..first + count {
            forest.logit[id] = forest.prior[id].ln().max(LOW_LOGIT);
        }
    }
}

/// Sets the Gumbel noise of the root's children: g ~ Gumbel(0, 1) when exploring (for a pure
/// discrete space the g that drew the child into the sample, `sampled`), else 0.
pub(super) fn set_root_noise(
    forest: &mut Forest,
    root: usize,
    explore: bool,
    sampled: &[f32],
    rng: &mut CoreRng,
) {
    let first = forest.first_child[root] as usize;
    let n = forest.num_children[root] as usize;
    for c in 0..n {
        forest.gumbel[first + c] = match (explore, sampled.get(c)) {
            (false, _) => 0.0,
            (true, Some(&g)) => g,
            (true, None) => {
                let u: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
                -(-u.ln()).ln()
            }
        };
    }
}

/// σ(completed Q) of `node`'s children into `scratch.sigma`: a visited child's r + γ·Q, an
/// unvisited one's the mixed value (v̂ + ΣN · Σ_visited π q / Σ_visited π) / (1 + ΣN), all
/// min-max rescaled over the children and scaled by (c_visit + max N) · c_scale. Leaves the
/// softmax of the logits in `scratch.probs`.
fn completed_q(forest: &Forest, node: usize, config: &SearchConfig, s: &mut GumbelScratch) {
    let first = forest.first_child[node] as usize;
    let n = forest.num_children[node] as usize;
    let children = first..first + n;
    softmax_into(&forest.logit[children.clone()], &mut s.probs);
    let q = |c: usize| forest.reward[c] + config.discount * forest.q(c);
    let (mut sum_n, mut max_n, mut sum_p, mut sum_pq) = (0u32, 0u32, 0.0f32, 0.0f32);
    for (i, c) in children.clone().enumerate() {
        let v = forest.visits[c];
        sum_n += v;
        max_n = max_n.max(v);
        if v > 0 {
            let p = s.probs[i].max(f32::MIN_POSITIVE);
            sum_p += p;
            sum_pq += p * q(c);
        }
    }
    let weighted_q = if sum_p > 0.0 { sum_pq / sum_p } else { 0.0 };
    let mixed = (forest.raw_value[node] + sum_n as f32 * weighted_q) / (1.0 + sum_n as f32);
    s.sigma.clear();
    s.sigma
        .extend(children.map(|c| if forest.visits[c] > 0 { q(c) } else { mixed }));
    let lo = s.sigma.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = s.sigma.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let scale = (config.gumbel.c_visit + max_n as f32) * config.gumbel.c_scale;
    let spread = (hi - lo).max(RESCALE_EPS);
    s.sigma
        .iter_mut()
        .for_each(|x| *x = scale * (*x - lo) / spread);
}

/// The root child to visit at the next simulation: of the children with the visit count the
/// schedule asks for, the one with the largest g + logit + σ(q̂) (ties: the lower index).
pub(super) fn root_child(
    forest: &Forest,
    config: &SearchConfig,
    root: usize,
    s: &mut GumbelScratch,
) -> usize {
    let done = forest.visits[root] as usize;
    let wanted = s.sequence.get(done).copied();
    completed_q(forest, root, config, s);
    let pick = best_scored(forest, root, &s.sigma, |v| Some(v) == wanted);
    // The schedule always leaves a child with the count it asks for (see
    // `considered_visits`); the best scored child of all stands in only if that broke.
    debug_assert!(
        pick.is_some(),
        "no root child has the {wanted:?} visits the schedule asks for"
    );
    pick.unwrap_or_else(|| best_scored(forest, root, &s.sigma, |_| true).unwrap_or(0))
}

/// An interior node's child: argmax of π'(a) − N(a) / (1 + ΣN) with π' = softmax(logit +
/// σ(completed Q)), the deterministic rule whose visit fractions follow π' (ties: lower index).
pub(super) fn interior_child(
    forest: &Forest,
    config: &SearchConfig,
    node: usize,
    s: &mut GumbelScratch,
) -> usize {
    let first = forest.first_child[node] as usize;
    let n = forest.num_children[node] as usize;
    completed_q(forest, node, config, s);
    improved_policy(forest, first, n, s);
    let total: u32 = forest.visits[first..first + n].iter().sum();
    let mut best = (first, f32::NEG_INFINITY);
    for (i, c) in (first..first + n).enumerate() {
        let score = s.probs[i] - forest.visits[c] as f32 / (1.0 + total as f32);
        if score > best.1 {
            best = (c, score);
        }
    }
    best.0
}

/// The root's results under the Gumbel rules: the chosen child (of the most visited ones, the
/// best scored: the last phase's winner) as an index among the root's children, and the
/// improved policy softmax(logit + σ(completed Q)) into `policy`.
pub(super) fn root_outcome(
    forest: &Forest,
    config: &SearchConfig,
    root: usize,
    s: &mut GumbelScratch,
    policy: &mut Vec<f32>,
) -> usize {
    let first = forest.first_child[root] as usize;
    let n = forest.num_children[root] as usize;
    let most = forest.visits[first..first + n]
        .iter()
        .copied()
        .max()
        .unwrap_or(0);
    completed_q(forest, root, config, s);
    let chosen = best_scored(forest, root, &s.sigma, |v| v == most).unwrap_or(first) - first;
    improved_policy(forest, first, n, s);
    policy.clear();
    policy.extend_from_slice(&s.probs);
    chosen
}

/// softmax(logit + σ) of the children starting at `first` into `s.probs`.
fn improved_policy(forest: &Forest, first: usize, n: usize, s: &mut GumbelScratch) {
    for (i, sigma) in s.sigma.iter_mut().enumerate() {
        *sigma += forest.logit[first + i];
    }
    let GumbelScratch { sigma, probs, .. } = s;
    softmax_into(&sigma[..n], probs);
}

/// Among `node`'s children whose visit count passes `eligible`, the global index of the one
/// with the largest g + (logit − max logit) + σ, ties to the lower index.
fn best_scored(
    forest: &Forest,
    node: usize,
    sigma: &[f32],
    eligible: impl Fn(u32) -> bool,
) -> Option<usize> {
    let first = forest.first_child[node] as usize;
    let n = forest.num_children[node] as usize;
    let top = forest.logit[first..first + n]
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    let mut best: Option<(usize, f32)> = None;
    for (i, c) in (first..first + n).enumerate() {
        if !eligible(forest.visits[c]) {
            continue;
        }
        let score = (forest.gumbel[c] + forest.logit[c] - top + sigma[i]).max(LOW_LOGIT);
        if best.is_none_or(|(_, b)| score > b) {
            best = Some((c, score));
        }
    }
    best.map(|(c, _)| c)
}

fn softmax_into(x: &[f32], out: &mut Vec<f32>) {
    out.clear();
    out.extend_from_slice(x);
    softmax_in_place(out);
}

#[cfg(test)]
mod tests {
    use super::considered_visits;

    fn seq(m: usize, sims: usize) -> Vec<u32> {
        let mut out = Vec::new();
        considered_visits(m, sims, &mut out);
        out
    }

    #[test]
    fn schedule_matches_mctx_worked_examples() {
        // Worked out from the definition. m = 4, 8 sims: one phase of 4 (each once:
        // 8/(2·4) = 1), then n = 2 for 8/(2·2) = 2 rounds.
        assert_eq!(seq(4, 8), vec![0, 0, 0, 0, 1, 1, 2, 2]);
        assert_eq!(seq(1, 4), vec![0, 1, 2, 3]);
        // m = 2: ⌈log2 2⌉ = 1, 6 sims: 6/(1·2) = 3 rounds of both.
        assert_eq!(seq(2, 6), vec![0, 0, 1, 1, 2, 2]);
        // m = 16, 8 sims: the first phase is cut by the budget.
        assert_eq!(seq(16, 8), vec![0; 8]);
        // m = 3, 10 sims: ⌈log2 3⌉ = 2, 10/(2·3) = 1 round of 3, then n = 2: 10/4 = 2 rounds,
        // then 2 more rounds of 2 (the budget cuts the second).
        assert_eq!(seq(3, 10), vec![0, 0, 0, 1, 1, 2, 2, 3, 3, 4]);
    }
}
