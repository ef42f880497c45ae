//! `root_uniform_samples`: exploring searches draw that many root children uniformly from the
//! action box; evaluation searches and non-root nodes never do. `root_mode_child`: every root's
//! first child is the policy's mode, the others are drawn as without it.

use rz_core::error::CoreError;
use rz_core::rng::stream;
use rz_core::search::{
    Inference, Model, RootResult, SearchArena, SearchConfig, SearchOptions, search,
};
use rz_core::space::{ActionSpace, Bound};

/// One continuous dimension in [−2, 2]; every state's policy is collapsed on a = 0
/// (σ = MIN_STD).
fn run(cfg: &SearchConfig, explore: bool) -> Result<Vec<RootResult>, CoreError> {
    let space = ActionSpace::boxed(vec![Bound {
        low: -2.0,
        high: 2.0,
    }]);
    run_fixed(space, vec![0.0, -30.0], cfg, explore)
}

fn config(uniform: u32) -> SearchConfig {
    SearchConfig {
        num_simulations: 30,
        num_sampled_actions: 8,
        root_uniform_samples: uniform,
        ..SearchConfig::default()
    }
}

#[test]
fn exploring_searches_get_uniform_root_children() {
    let out = run(&config(3), true).expect("search runs");
    for r in &out {
        assert_eq!(r.num_children, 8);
        assert!(r.continuous[..5].iter().all(|a| a.abs() < 0.01));
        let spread = r.continuous[5..]
            .iter()
            .map(|a| a.abs())
            .fold(0.0, f32::max);
        assert!(spread > 0.1, "uniform children {:?}", &r.continuous[5..]);
    }
}

#[test]
fn evaluation_searches_ignore_the_setting() {
    let with = run(&config(3), false).expect("search runs");
    let without = run(&config(0), false).expect("search runs");
    assert_eq!(with, without);
    assert!(
        with.iter()
            .all(|r| r.continuous.iter().all(|a| a.abs() < 0.01))
    );
}

#[test]
fn more_uniform_children_than_k_is_a_config_error() {
    match run(&config(9), true) {
        Err(CoreError::InvalidConfig { field, .. }) => assert_eq!(field, "root_uniform_samples"),
        other => panic!("expected InvalidConfig, got {other:?}"),
    }
}

/// Every state's policy is `policy` (the parameters of [`rz_core::policy`]'s layout).
struct Fixed {
    space: ActionSpace,
    policy: Vec<f32>,
}

impl Fixed {
    fn fill(&self, batch: usize, out: &mut Inference) {
        out.latent = (0..batch).map(|b| b as f32).collect();
        out.reward = vec![0.0; batch];
        // Values that differ by child, so visits spread unevenly.
        out.value = (0..batch).map(|b| (b as f32 * 0.37).sin()).collect();
        out.policy = self.policy.repeat(batch);
    }
}

impl Model for Fixed {
    fn latent_dim(&self) -> usize {
        1
    }
    fn action_space(&self) -> &ActionSpace {
        &self.space
    }
    fn initial(&mut self, _: &[f32], batch: usize, out: &mut Inference) -> Result<(), CoreError> {
        self.fill(batch, out);
        Ok(())
    }
    fn recurrent(
        &mut self,
        _: &[f32],
        actions: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        self.fill(batch, out);
        // The value of a leaf depends on the action that led to it.
        out.value
            .iter_mut()
            .zip(actions)
            .for_each(|(v, a)| *v = -a * a);
        Ok(())
    }
}

fn run_fixed(
    space: ActionSpace,
    policy: Vec<f32>,
    cfg: &SearchConfig,
    explore: bool,
) -> Result<Vec<RootResult>, CoreError> {
    let mut out = Vec::new();
    search(
        &mut Fixed { space, policy },
        &[0.0; 2],
        2,
        cfg,
        SearchOptions {
            add_exploration_noise: explore,
        },
        &mut stream(11, 0, 0),
        &mut SearchArena::default(),
        &mut out,
    )?;
    Ok(out)
}

#[test]
fn the_uniform_correction_multiplies_each_share_by_pi_over_beta() {
    // One dimension, π = tanh(N(0, σ)), σ = 0.3 (narrow enough that π's density on the
    // normalised action falls towards ±1): raw_std with softplus(raw) + MIN_STD = σ.
    const SIGMA: f64 = 0.3;
    let raw = ((SIGMA - f64::from(rz_core::policy::MIN_STD)).exp() - 1.0).ln() as f32;
    let space = ActionSpace::boxed(vec![Bound {
        low: -1.0,
        high: 1.0,
    }]);
    let plain = config(3);
    let corrected = SearchConfig {
        root_uniform_correction: true,
        ..config(3)
    };
    let a = run_fixed(space.clone(), vec![0.0, raw], &plain, true).expect("search runs");
    let b = run_fixed(space, vec![0.0, raw], &corrected, true).expect("search runs");
    let f = 3.0 / 8.0;
    for (a, b) in a.iter().zip(&b) {
        // The same search (children, visits); only the returned target differs.
        assert_eq!((&a.continuous, &a.visits), (&b.continuous, &b.visits));
        let total: u32 = a.visits.iter().sum();
        let fractions: Vec<f32> = a.visits.iter().map(|&v| v as f32 / total as f32).collect();
        assert_eq!(a.policy, fractions, "uncorrected: the visit fractions");
        // By hand: π(a) = φ(atanh(a)/σ)/(σ(1 − a²)) on the normalised action, U = 1/2 on [−1, 1],
        // π/β = 1/((1 − f) + f·U/π).
        let ratio = |x: f32| {
            let x = f64::from(x);
            let z = x.atanh() / SIGMA;
            let density =
                (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt() / SIGMA / (1.0 - x * x);
            1.0 / ((1.0 - f) + f * 0.5 / density)
        };
        let weighted: Vec<f64> = fractions
            .iter()
            .zip(&a.continuous)
            .map(|(&p, &x)| f64::from(p) * ratio(x))
            .collect();
        let sum: f64 = weighted.iter().sum();
        for (got, w) in b.policy.iter().zip(&weighted) {
            assert!(
                (f64::from(*got) - w / sum).abs() < 1e-5,
                "got {:?}, want {:?}",
                b.policy,
                weighted
            );
        }
        // The child farthest in π's tail loses the most of its share.
        let far = (0..8)
            .max_by(|&i, &j| a.continuous[i].abs().total_cmp(&a.continuous[j].abs()))
            .expect("8 children");
        let kept = |i: usize| b.policy[i] / a.policy[i].max(1e-9);
        assert!(
            (0..8)
                .filter(|&i| a.policy[i] > 0.0 && i != far)
                .all(|i| kept(i) >= kept(far) - 1e-6)
        );
    }
}

#[test]
fn the_uniform_correction_refuses_a_pure_discrete_space() {
    let cfg = SearchConfig {
        root_uniform_correction: true,
        num_sampled_actions: 3,
        ..config(1)
    };
    match run_fixed(ActionSpace::discrete(3), vec![0.0, 0.0, 0.0], &cfg, true) {
        Err(CoreError::InvalidConfig { field, .. }) => {
            assert_eq!(field, "search.root_uniform_correction")
        }
        other => panic!("expected InvalidConfig, got {other:?}"),
    }
}

/// One continuous dimension in [−1, 1], a wide policy (σ ≈ 1.5) whose mean is `mean`.
fn wide(mean: f32) -> (ActionSpace, Vec<f32>) {
    let space = ActionSpace::boxed(vec![Bound {
        low: -1.0,
        high: 1.0,
    }]);
    (space, vec![mean, 1.3])
}

fn mode_config(on: bool) -> SearchConfig {
    SearchConfig {
        root_mode_child: on,
        ..config(0)
    }
}

#[test]
fn the_mode_child_replaces_the_first_sample_and_nothing_else() {
    let (space, policy) = wide(0.4);
    for explore in [false, true] {
        let with = run_fixed(space.clone(), policy.clone(), &mode_config(true), explore)
            .expect("search runs");
        let without =
            run_fixed(space.clone(), policy.clone(), &mode_config(false), explore).expect("runs");
        for (w, o) in with.iter().zip(&without) {
            assert_eq!(w.continuous[0], 0.4f32.tanh(), "explore {explore}");
            assert_ne!(o.continuous[0], 0.4f32.tanh());
            // The other children are the same draws: the random stream is unchanged.
            assert_eq!(w.continuous[1..], o.continuous[1..]);
        }
    }
}

/// A one-step bandit: the reward of a root child is −a², everything below it is worth 0, so a
/// root child's Q is exactly −a² however often it is visited. The latent counts the depth.
struct Bandit {
    space: ActionSpace,
    policy: Vec<f32>,
}

impl Model for Bandit {
    fn latent_dim(&self) -> usize {
        1
    }
    fn action_space(&self) -> &ActionSpace {
        &self.space
    }
    fn initial(&mut self, _: &[f32], batch: usize, out: &mut Inference) -> Result<(), CoreError> {
        out.latent = vec![0.0; batch];
        out.reward = vec![0.0; batch];
        out.value = vec![0.0; batch];
        out.policy = self.policy.repeat(batch);
        Ok(())
    }
    fn recurrent(
        &mut self,
        latent: &[f32],
        actions: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        out.reward = latent
            .iter()
            .zip(actions)
            .map(|(&depth, a)| if depth == 0.0 { -a * a } else { 0.0 })
            .collect();
        out.latent = latent.iter().map(|d| d + 1.0).collect();
        out.value = vec![0.0; batch];
        out.policy = self.policy.repeat(batch);
        Ok(())
    }
}

#[test]
fn the_search_finds_the_mode_when_the_samples_miss_it() {
    // The best action is a = 0, the mode of a wide policy centred there; no sample hits it.
    let (space, policy) = wide(0.0);
    let run = |on: bool| {
        let mut out = Vec::new();
        search(
            &mut Bandit {
                space: space.clone(),
                policy: policy.clone(),
            },
            &[0.0; 2],
            2,
            &mode_config(on),
            SearchOptions {
                add_exploration_noise: false,
            },
            &mut stream(11, 0, 0),
            &mut SearchArena::default(),
            &mut out,
        )
        .expect("search runs");
        out
    };
    let (with, without) = (run(true), run(false));
    for (w, o) in with.iter().zip(&without) {
        assert_eq!(w.continuous[0], 0.0);
        assert_eq!(
            w.most_visited(),
            0,
            "visits {:?} of {:?}",
            w.visits,
            w.continuous
        );
        assert_eq!(w.q[0], 0.0, "the mode's Q: {:?}", w.q);
        let best = o.most_visited();
        assert!(
            o.continuous[best].abs() > 0.05,
            "a sample hit the mode: {:?}",
            o.continuous
        );
        assert!(o.q[best] < 0.0);
    }
}

#[test]
fn the_mode_child_is_refused_where_it_is_undefined() {
    let refused = |space: ActionSpace, policy: Vec<f32>, cfg: SearchConfig| match run_fixed(
        space, policy, &cfg, true,
    ) {
        Err(CoreError::InvalidConfig { field, reason, .. }) => {
            assert_eq!(field, "search.root_mode_child");
            reason
        }
        other => panic!("expected InvalidConfig, got {other:?}"),
    };
    let discrete = SearchConfig {
        num_sampled_actions: 3,
        ..mode_config(true)
    };
    let r = refused(ActionSpace::discrete(3), vec![0.0; 3], discrete);
    assert!(r.contains("pure discrete"), "{r}");
    let (space, policy) = wide(0.0);
    let corrected = SearchConfig {
        root_uniform_samples: 2,
        root_uniform_correction: true,
        ..mode_config(true)
    };
    let r = refused(space.clone(), policy.clone(), corrected);
    assert!(r.contains("root_uniform_correction"), "{r}");
    let density = SearchConfig {
        prior: rz_core::policy::PriorMode::Density,
        ..mode_config(true)
    };
    let r = refused(space, policy, density);
    assert!(r.contains("density"), "{r}");
}

#[test]
fn a_trainer_refuses_the_mode_child_on_a_pure_discrete_task_before_it_starts() {
    let mut cfg = rz_core::config::TrainConfig::for_env(rz_core::env::EnvKind::Cartpole, 0, 600);
    cfg.search.root_mode_child = true;
    match rz_core::train::Trainer::new(cfg, None) {
        Err(CoreError::InvalidConfig { field, .. }) => assert_eq!(field, "search.root_mode_child"),
        Err(other) => panic!("expected InvalidConfig, got {other:?}"),
        Ok(_) => panic!("a CartPole trainer accepted the mode child"),
    }
}
