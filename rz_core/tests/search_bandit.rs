//! The search against a bandit model whose visit counts can be worked out by hand.
//!
//! Model: latent = [depth, tree id]. At depth 0 action a pays `table[tree][a]`, deeper actions
//! pay 0; every value is 0 and the policy is uniform. So Q(root child a) = r_a exactly, the
//! min-max bounds are [0, max r] after the first simulation, and the root's choice follows
//! pUCT with fixed Q values — computed independently below.

use rz_core::CoreError;
use rz_core::policy::PriorMode;
use rz_core::rng::stream;
use rz_core::search::UnvisitedValue;
use rz_core::search::{
    Inference, Model, RootResult, SearchArena, SearchConfig, SearchOptions, search,
};
use rz_core::space::ActionSpace;

struct Bandit {
    space: ActionSpace,
    table: Vec<Vec<f32>>,
}

impl Model for Bandit {
    fn latent_dim(&self) -> usize {
        2
    }
    fn action_space(&self) -> &ActionSpace {
        &self.space
    }
    fn initial(&mut self, obs: &[f32], batch: usize, out: &mut Inference) -> Result<(), CoreError> {
        let n = self.space.discrete[0];
        out.latent = (0..batch).flat_map(|b| [0.0, obs[b]]).collect();
        out.reward = vec![0.0; batch];
        out.value = vec![0.0; batch];
        out.policy = vec![0.0; batch * n];
        Ok(())
    }
    fn recurrent(
        &mut self,
        latent: &[f32],
        actions: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        let n = self.space.discrete[0];
        out.latent.clear();
        out.reward.clear();
        for b in 0..batch {
            let (depth, tree) = (latent[2 * b], latent[2 * b + 1]);
            let a = (0..n)
                .find(|&i| actions[b * n + i] == 1.0)
                .expect("one-hot action");
            out.reward.push(if depth == 0.0 {
                self.table[tree as usize][a]
            } else {
                0.0
            });
            out.latent.extend_from_slice(&[depth + 1.0, tree]);
        }
        out.value = vec![0.0; batch];
        out.policy = vec![0.0; batch * n];
        Ok(())
    }
}

fn config(sims: u32, k: u32) -> SearchConfig {
    SearchConfig {
        num_simulations: sims,
        num_sampled_actions: k,
        discount: 0.9,
        prior: PriorMode::Uniform,
        unvisited_value: UnvisitedValue::Zero,
        ..SearchConfig::default()
    }
}

fn run(model: &mut Bandit, obs: &[f32], cfg: &SearchConfig) -> Vec<RootResult> {
    let mut out = Vec::new();
    search(
        model,
        obs,
        obs.len(),
        cfg,
        SearchOptions {
            add_exploration_noise: false,
        },
        &mut stream(0, 0, 0),
        &mut SearchArena::default(),
        &mut out,
    )
    .expect("search runs");
    out
}

/// The root's visit counts under pUCT with fixed normalised Q (0 while unvisited).
fn expected_visits(q_norm: &[f32], sims: usize, cfg: &SearchConfig) -> Vec<u32> {
    let n = q_norm.len();
    let prior = 1.0 / n as f32;
    let mut visits = vec![0u32; n];
    for sim in 0..sims {
        let parent = sim as f32;
        let pb_c = ((parent + cfg.pb_c_base + 1.0) / cfg.pb_c_base).ln() + cfg.pb_c_init;
        let mut best = 0;
        let mut best_score = f32::NEG_INFINITY;
        for c in 0..n {
            let q = if visits[c] > 0 { q_norm[c] } else { 0.0 };
            let score = q + prior * pb_c * parent.sqrt() / (1.0 + visits[c] as f32);
            if score > best_score {
                best_score = score;
                best = c;
            }
        }
        visits[best] += 1;
    }
    visits
}

#[test]
fn two_armed_bandit_visits_by_hand() {
    let mut m = Bandit {
        space: ActionSpace::discrete(2),
        table: vec![vec![1.0, 0.0]],
    };
    // Worked by hand: while arm 0 has all N visits, arm 1 wins once
    // 0.5·c·√N > 1 + 0.5·c·√N/(N+1) with c = 1.25 + ln((N + 19653)/19652) (just above 1.25).
    // N = 3: 1.083 < 1.271. N = 4: c·1 = 1.25025 > 1 + c/5 = 1.25005, so the 5th simulation
    // is the first to try arm 1.
    assert_eq!(run(&mut m, &[0.0], &config(4, 2))[0].visits, vec![4, 0]);
    assert_eq!(run(&mut m, &[0.0], &config(5, 2))[0].visits, vec![4, 1]);
    for sims in [1, 2, 10, 50, 200] {
        let cfg = config(sims, 2);
        let res = &run(&mut m, &[0.0], &cfg)[0];
        assert_eq!(
            res.visits,
            expected_visits(&[1.0, 0.0], sims as usize, &cfg),
            "sims {sims}"
        );
        let total: f32 = res.policy.iter().sum();
        assert!((total - 1.0).abs() < 1e-6);
        assert_eq!(res.most_visited(), 0);
    }
}

#[test]
fn three_armed_bandit_with_normalised_q() {
    // Rewards 2, 0.5, 1: bounds become [0, 2], so normalised Q = 1, 0.25, 0.5.
    let mut m = Bandit {
        space: ActionSpace::discrete(3),
        table: vec![vec![2.0, 0.5, 1.0]],
    };
    for sims in [3, 17, 50] {
        let cfg = config(sims, 3);
        let res = &run(&mut m, &[0.0], &cfg)[0];
        assert_eq!(
            res.visits,
            expected_visits(&[1.0, 0.25, 0.5], sims as usize, &cfg)
        );
        // The root value is the mean backed-up return of the visited arms.
        let mean: f32 = res
            .visits
            .iter()
            .zip([2.0, 0.5, 1.0])
            .map(|(&v, r)| v as f32 * r)
            .sum::<f32>()
            / sims as f32;
        assert!((res.value - mean).abs() < 1e-5, "{} vs {mean}", res.value);
    }
}

#[test]
fn batched_trees_equal_single_tree_searches() {
    let tables = vec![
        vec![1.0, 0.0, 0.3],
        vec![0.0, 0.0, 5.0],
        vec![0.2, 0.9, 0.1],
    ];
    let mut m = Bandit {
        space: ActionSpace::discrete(3),
        table: tables,
    };
    let cfg = config(40, 3);
    let batched = run(&mut m, &[0.0, 1.0, 2.0], &cfg);
    for (tree, res) in batched.iter().enumerate() {
        let single = run(&mut m, &[tree as f32], &cfg);
        assert_eq!(res.visits, single[0].visits, "tree {tree}");
        assert!((res.value - single[0].value).abs() < 1e-6);
    }
    assert_eq!(batched[1].most_visited(), 2);
    assert_eq!(batched[2].most_visited(), 1);
}

#[test]
fn model_with_wrong_output_size_is_an_error() {
    struct Broken(ActionSpace);
    impl Model for Broken {
        fn latent_dim(&self) -> usize {
            2
        }
        fn action_space(&self) -> &ActionSpace {
            &self.0
        }
        fn initial(
            &mut self,
            _: &[f32],
            batch: usize,
            out: &mut Inference,
        ) -> Result<(), CoreError> {
            out.latent = vec![0.0; batch]; // too short
            out.reward = vec![0.0; batch];
            out.value = vec![0.0; batch];
            out.policy = vec![0.0; batch * 2];
            Ok(())
        }
        fn recurrent(
            &mut self,
            _: &[f32],
            _: &[f32],
            _: usize,
            _: &mut Inference,
        ) -> Result<(), CoreError> {
            unreachable!("the root check fails first")
        }
    }
    let mut out = Vec::new();
    let err = search(
        &mut Broken(ActionSpace::discrete(2)),
        &[0.0],
        1,
        &config(4, 2),
        SearchOptions {
            add_exploration_noise: false,
        },
        &mut stream(0, 0, 0),
        &mut SearchArena::default(),
        &mut out,
    )
    .expect_err("size mismatch");
    assert!(matches!(
        err,
        CoreError::DimensionMismatch {
            expected: 2,
            got: 1,
            ..
        }
    ));
}

#[test]
fn parent_mean_lets_unvisited_arms_compete() {
    // Eight arms all paying 1 except arm 0 (0.9): with unvisited = 0 the first arm tried keeps
    // every visit for a while; with the parent's mean Q the unvisited arms start level with the
    // visited one, so many arms get tried early.
    let mut table = vec![1.0f32; 8];
    table[0] = 0.9;
    let mut m = Bandit {
        space: ActionSpace::discrete(8),
        table: vec![table],
    };
    let zero = config(12, 8);
    let mean = SearchConfig {
        unvisited_value: UnvisitedValue::ParentMean,
        ..zero.clone()
    };
    let tried = |r: &RootResult| r.visits.iter().filter(|&&v| v > 0).count();
    let (rz, rm) = (run(&mut m, &[0.0], &zero), run(&mut m, &[0.0], &mean));
    assert!(
        tried(&rm[0]) > tried(&rz[0]),
        "parent-mean tried {} arms, zero {}",
        tried(&rm[0]),
        tried(&rz[0])
    );
    assert_eq!(rm[0].visits.iter().sum::<u32>(), 12);
}

/// The anytime search stopped after s simulations is the search with a budget of s (the same
/// visits as the hand-worked pUCT counts), never stops before the first simulation, and
/// reports how many it did.
#[test]
fn anytime_search_stops_where_asked_with_the_visits_of_that_budget() {
    let mut m = Bandit {
        space: ActionSpace::discrete(2),
        table: vec![vec![1.0, 0.0]],
    };
    let full = config(50, 2);
    for stop_at in [1u32, 4, 5, 17] {
        let mut out = Vec::new();
        let mut asked = Vec::new();
        let done = rz_core::search::search_anytime(
            &mut m,
            &[0.0],
            1,
            &full,
            SearchOptions {
                add_exploration_noise: false,
            },
            &mut stream(0, 0, 0),
            &mut SearchArena::default(),
            &mut out,
            &mut |d| {
                asked.push(d);
                d >= stop_at
            },
        )
        .expect("search runs");
        assert_eq!(done, stop_at);
        assert_eq!(asked.first(), Some(&1), "asked before the first simulation");
        let budget = config(stop_at, 2);
        assert_eq!(
            out[0].visits,
            expected_visits(&[1.0, 0.0], stop_at as usize, &budget)
        );
        assert_eq!(out[0].visits, run(&mut m, &[0.0], &budget)[0].visits);
    }
    // A stop that always says yes still gets one simulation; one that never does, all 50.
    let mut out = Vec::new();
    let opts = SearchOptions {
        add_exploration_noise: false,
    };
    let mut go = |stop: &mut dyn FnMut(u32) -> bool| {
        rz_core::search::search_anytime(
            &mut m,
            &[0.0],
            1,
            &full,
            opts,
            &mut stream(0, 0, 0),
            &mut SearchArena::default(),
            &mut out,
            stop,
        )
        .expect("search runs")
    };
    assert_eq!(go(&mut |_| true), 1);
    assert_eq!(go(&mut |_| false), 50);
}
