//! The Gumbel root (`search.root = "gumbel"`) against bandit models whose visit counts,
//! chosen action and improved policy are worked out by hand in the comments.
//!
//! Model: latent = [depth, 0]. An action pays `rewards[depth][a]` (0 past the table), every
//! value is 0, and the policy logits are `logits[depth]` (the last row deeper). So Q(child)
//! is exactly the reward of its edge plus γ times what its subtree backed up.

use rz_core::CoreError;
use rz_core::rng::stream;
use rz_core::search::{
    GumbelConfig, Inference, Model, RootResult, RootRule, SearchArena, SearchConfig, SearchOptions,
    search, search_anytime,
};
use rz_core::space::{ActionSpace, Bound};

struct Bandit {
    space: ActionSpace,
    rewards: Vec<Vec<f32>>,
    logits: Vec<Vec<f32>>,
}

impl Bandit {
    fn discrete(rewards: Vec<Vec<f32>>, logits: Vec<Vec<f32>>) -> Self {
        let n = logits[0].len();
        Self {
            space: ActionSpace::discrete(n),
            rewards,
            logits,
        }
    }

    fn policy(&self, depth: usize) -> &[f32] {
        &self.logits[depth.min(self.logits.len() - 1)]
    }
}

impl Model for Bandit {
    fn latent_dim(&self) -> usize {
        2
    }
    fn action_space(&self) -> &ActionSpace {
        &self.space
    }
    fn initial(
        &mut self,
        _obs: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        out.latent = (0..batch).flat_map(|_| [0.0, 0.0]).collect();
        out.reward = vec![0.0; batch];
        out.value = vec![0.0; batch];
        out.policy = (0..batch).flat_map(|_| self.policy(0).to_vec()).collect();
        Ok(())
    }
    fn recurrent(
        &mut self,
        latent: &[f32],
        actions: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        let enc = self.space.encoding_dim();
        let n = self.space.discrete.first().copied().unwrap_or(0);
        out.latent.clear();
        out.reward.clear();
        out.policy.clear();
        for b in 0..batch {
            let depth = latent[2 * b] as usize;
            let action = &actions[b * enc..(b + 1) * enc];
            let r = if n > 0 {
                let a = (0..n).find(|&i| action[i] == 1.0).expect("one-hot action");
                self.rewards.get(depth).map_or(0.0, |row| row[a])
            } else {
                // Continuous: the reward peaks at a = 0.5.
                let a = action[0];
                1.0 - (a - 0.5) * (a - 0.5)
            };
            out.reward.push(r);
            out.latent.extend_from_slice(&[depth as f32 + 1.0, 0.0]);
            out.policy.extend_from_slice(self.policy(depth + 1));
        }
        out.value = vec![0.0; batch];
        Ok(())
    }
}

fn gumbel(sims: u32, k: u32, considered: u32) -> SearchConfig {
    SearchConfig {
        num_simulations: sims,
        num_sampled_actions: k,
        discount: 0.9,
        root: RootRule::Gumbel,
        gumbel: GumbelConfig {
            considered,
            ..GumbelConfig::default()
        },
        ..SearchConfig::default()
    }
}

fn run(model: &mut Bandit, cfg: &SearchConfig, explore: bool, seed: u64) -> RootResult {
    let mut out = Vec::new();
    search(
        model,
        &[0.0],
        1,
        cfg,
        SearchOptions {
            add_exploration_noise: explore,
        },
        &mut stream(seed, 0, 0),
        &mut SearchArena::default(),
        &mut out,
    )
    .expect("search runs");
    out.remove(0)
}

fn softmax(x: &[f32]) -> Vec<f32> {
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = x.iter().map(|v| (v - m).exp()).collect();
    let s: f32 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

fn assert_close(got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < tol, "got {got:?}, want {want:?}");
    }
}

/// Four arms paying r = [0.1, 0.5, 0.3, 0.9], uniform policy, m = 4, 8 simulations, no noise.
/// The schedule is [0, 0, 0, 0, 1, 1, 2, 2] (a phase of 4 × 1, then 2 children × 2).
/// - Sims 0–3 want 0 visits: the unvisited all share the mixed value and score alike, so the
///   arms go in index order; afterwards Q = r.
/// - Sim 4 wants 1: σ = (50 + 1)·0.1·[0, 0.5, 0.25, 1] (r min-max rescaled), arm 3 wins.
/// - Sim 5 wants 1 of arms 0–2: arm 1. Sim 6 wants 2 of arms 1, 3: arm 3. Sim 7: arm 1.
///
/// Visits [1, 3, 1, 3]. The choice is the best scored of the most visited (arms 1 and 3): arm 3.
/// The improved policy is softmax(σ) with σ = (50 + 3)·0.1·[0, 0.5, 0.25, 1].
#[test]
fn sequential_halving_on_four_arms_by_hand() {
    let mut m = Bandit::discrete(vec![vec![0.1, 0.5, 0.3, 0.9]], vec![vec![0.0; 4]]);
    let res = run(&mut m, &gumbel(8, 4, 4), false, 0);
    assert_eq!(res.visits, vec![1, 3, 1, 3]);
    assert_eq!(res.chosen, Some(3));
    assert_eq!(res.recommended(), 3);
    let sigma: Vec<f32> = [0.0, 0.5, 0.25, 1.0].iter().map(|q| 5.3 * q).collect();
    assert_close(&res.policy, &softmax(&sigma), 1e-5);
    assert_close(&res.q, &[0.1, 0.5, 0.3, 0.9], 1e-6);
}

/// All arms pay 0, logits [2, 0, 1, 0], m = 4, 4 simulations: σ is 0 everywhere (the spread
/// of equal Q values is clamped to ε), so the arms are visited in logit order (0, 2, 1, 3: ties
/// to the lower index), the choice is the top logit and the improved policy is π itself.
#[test]
fn with_nothing_learnt_the_improved_policy_is_the_prior() {
    let logits = vec![2.0, 0.0, 1.0, 0.0];
    let mut m = Bandit::discrete(vec![vec![0.0; 4]], vec![logits.clone()]);
    let res = run(&mut m, &gumbel(4, 4, 4), false, 0);
    assert_eq!(res.visits, vec![1, 1, 1, 1]);
    assert_eq!(res.chosen, Some(0));
    assert_close(&res.policy, &softmax(&logits), 1e-6);
    // Two simulations: only the two top-logit arms (0, then 2) are tried.
    let res = run(&mut m, &gumbel(2, 4, 4), false, 0);
    assert_eq!(res.visits, vec![1, 0, 1, 0]);
}

/// Exploring, with equal Q values, the choice is argmax(g + logit): a sample from π (the
/// Gumbel-max trick). 3 arms, π = [0.6, 0.3, 0.1], 4,000 seeds: frequencies within 0.03.
#[test]
fn exploring_choice_is_a_sample_from_the_policy() {
    let pi = [0.6f32, 0.3, 0.1];
    let logits: Vec<f32> = pi.iter().map(|p| p.ln()).collect();
    let mut m = Bandit::discrete(vec![vec![0.0; 3]], vec![logits]);
    let cfg = gumbel(3, 3, 3);
    let mut counts = [0u32; 3];
    for seed in 0..4000 {
        counts[run(&mut m, &cfg, true, seed)
            .chosen
            .expect("gumbel chooses")] += 1;
    }
    let freq: Vec<f32> = counts.iter().map(|&c| c as f32 / 4000.0).collect();
    assert_close(&freq, &pi, 0.03);
    // Without exploration the choice is the top logit every time.
    assert_eq!(run(&mut m, &cfg, false, 7).chosen, Some(0));
}

/// Interior rule, m = 1, 6 simulations, two actions per node, c_scale 0.001 (so that π'
/// stays near uniform and the rule's visit balancing shows). Root logits [5, 0] make arm 0 the
/// only one considered (schedule [0, 1, …, 5]); at depth 1 the policy is uniform and the arms
/// pay [0, 1]. Below arm 0, argmax π'(a) − N(a)/(1 + ΣN) with π' = softmax(σ):
/// - sim 1: both unvisited, σ = 0, π' = [½, ½], tie → arm 0 (Q 0);
/// - sim 2: Q = [0, mixed 0], σ = 0: scores ½ − ½ < ½ → arm 1 (Q 1);
/// - sim 3: σ = 0.051·[0, 1], π' = [0.4873, 0.5127], N = [1, 1]: −⅓ each → arm 1;
/// - sim 4: σ = 0.052·[0, 1], π' = [0.4870, 0.5130], N = [1, 2]: 0.237 > 0.013 → arm 0;
/// - sim 5: N = [2, 2]: 0.087 < 0.113 → arm 1.
///
/// So arm 0's subtree backs up 0 (its expansion), 0, 1, 1, 0, 1: q = 3/6 and the root's Q of
/// arm 0 is 0.9·0.5 = 0.45. (pUCT, on the same tree, keeps to the paying arm: [1, 4], 0.6.)
#[test]
fn interior_nodes_follow_the_improved_policy() {
    let mut m = Bandit::discrete(
        vec![vec![0.0, 0.0], vec![0.0, 1.0]],
        vec![vec![5.0, 0.0], vec![0.0, 0.0]],
    );
    let mut cfg = gumbel(6, 2, 1);
    cfg.gumbel.c_scale = 0.001;
    let res = run(&mut m, &cfg, false, 0);
    assert_eq!(res.visits, vec![6, 0]);
    assert_eq!(res.chosen, Some(0));
    assert_close(&res.q[..1], &[0.45], 1e-6);
    assert!((res.value - 0.45).abs() < 1e-6, "root value {}", res.value);
}

/// A continuous space: K = 8 samples from the Gaussian policy, their logits all ln(1/8).
/// Without noise the choice is the best Q among the most visited children, and the improved
/// policy is a distribution.
#[test]
fn continuous_children_choose_the_best_most_visited() {
    let mut m = Bandit {
        space: ActionSpace::boxed(vec![Bound {
            low: -1.0,
            high: 1.0,
        }]),
        rewards: Vec::new(),
        logits: vec![vec![0.0, 1.0]],
    };
    let res = run(&mut m, &gumbel(16, 8, 8), false, 3);
    let most = *res.visits.iter().max().expect("children");
    let chosen = res.chosen.expect("gumbel chooses");
    assert_eq!(res.visits[chosen], most);
    for (i, &v) in res.visits.iter().enumerate() {
        if v == most {
            assert!(res.q[i] <= res.q[chosen], "child {i} beats the chosen one");
        }
    }
    assert!((res.policy.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    assert_eq!(res.visits.iter().sum::<u32>(), 16);
}

/// Batched trees are independent: three copies in one call equal one search each.
#[test]
fn batched_gumbel_trees_equal_single_searches() {
    let mut m = Bandit::discrete(vec![vec![0.1, 0.5, 0.3, 0.9]], vec![vec![0.0; 4]]);
    let cfg = gumbel(8, 4, 4);
    let mut out = Vec::new();
    search(
        &mut m,
        &[0.0; 3],
        3,
        &cfg,
        SearchOptions {
            add_exploration_noise: false,
        },
        &mut stream(0, 0, 0),
        &mut SearchArena::default(),
        &mut out,
    )
    .expect("search runs");
    let single = run(&mut m, &cfg, false, 0);
    for res in &out {
        assert_eq!(res, &single);
    }
}

/// An anytime stop ends the schedule early: after 5 of 8 simulations the visits are the
/// schedule's first five (each arm once, then arm 3), and arm 3 is chosen.
#[test]
fn anytime_gumbel_search_returns_the_best_so_far() {
    let mut m = Bandit::discrete(vec![vec![0.1, 0.5, 0.3, 0.9]], vec![vec![0.0; 4]]);
    let mut out = Vec::new();
    let done = search_anytime(
        &mut m,
        &[0.0],
        1,
        &gumbel(8, 4, 4),
        SearchOptions {
            add_exploration_noise: false,
        },
        &mut stream(0, 0, 0),
        &mut SearchArena::default(),
        &mut out,
        &mut |d| d >= 5,
    )
    .expect("search runs");
    assert_eq!(done, 5);
    assert_eq!(out[0].visits, vec![1, 1, 1, 2]);
    assert_eq!(out[0].chosen, Some(3));
}

#[test]
fn gumbel_settings_parse_and_validate() {
    let cfg: SearchConfig =
        serde_json::from_str(r#"{"root": "gumbel", "gumbel": {"considered": 4}}"#).expect("parses");
    assert_eq!(cfg.root, RootRule::Gumbel);
    assert_eq!(cfg.gumbel.considered, 4);
    assert_eq!(cfg.gumbel.c_visit, 50.0);
    let old: SearchConfig = serde_json::from_str("{}").expect("parses");
    assert_eq!(
        old.root,
        RootRule::Puct,
        "configs that predate the option stay pUCT"
    );
    for bad in [r#"{"gumbel": {"considerd": 4}}"#, r#"{"root": "gumble"}"#] {
        assert!(serde_json::from_str::<SearchConfig>(bad).is_err(), "{bad}");
    }
    let mut zero = gumbel(8, 4, 0);
    assert!(zero.validate().is_err());
    zero.gumbel.considered = 1;
    zero.gumbel.c_scale = 0.0;
    assert!(zero.validate().is_err());
}
