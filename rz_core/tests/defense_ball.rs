//! The ε-ball max–min defense against a model whose one-step values are worked out by hand.
//!
//! Model "slope": the latent is the observation itself; of the two actions, action 0 is worth
//! v = 1 everywhere and action 1 is worth v = 2 − 4·max_j |o_j| (best at the origin, falling
//! off fast); rewards are 0, so q(o, a) = γ·v(o, a), γ = 0.5. The search is not run: each row's
//! root is written by hand, action 1 the most visited and each child's searched value Q_k its
//! one-step value at the centre (unless a test says), so a child's score is
//! Q_k + Δ_k = agg_p q(p, a_k) and every choice below is the defense's.

use rz_core::CoreError;
use rz_core::defense::{Aggregate, BallDefense, DefenseScratch, DefenseSpec};
use rz_core::perturb::{EpsUnit, Epsilon, StdScale};
use rz_core::rng::stream;
use rz_core::search::{Inference, Model, RootResult};
use rz_core::space::ActionSpace;

struct Slope {
    space: ActionSpace,
    dim: usize,
    /// Every observation handed to `initial`, in order.
    seen: Vec<Vec<f32>>,
    /// Value of action 1 beyond this distance from the origin is NaN (None: never).
    nan_beyond: Option<f32>,
}

impl Slope {
    fn new(dim: usize) -> Self {
        Self {
            space: ActionSpace::discrete(2),
            dim,
            seen: Vec::new(),
            nan_beyond: None,
        }
    }
}

impl Model for Slope {
    fn latent_dim(&self) -> usize {
        self.dim
    }
    fn action_space(&self) -> &ActionSpace {
        &self.space
    }
    fn initial(&mut self, obs: &[f32], batch: usize, out: &mut Inference) -> Result<(), CoreError> {
        assert_eq!(obs.len(), batch * self.dim);
        self.seen.extend(obs.chunks(self.dim).map(<[f32]>::to_vec));
        out.latent = obs.to_vec();
        out.reward = vec![0.0; batch];
        out.value = vec![0.0; batch];
        out.policy = vec![0.0; batch * 2];
        Ok(())
    }
    fn recurrent(
        &mut self,
        latent: &[f32],
        actions: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        out.value.clear();
        for b in 0..batch {
            let o = &latent[b * self.dim..(b + 1) * self.dim];
            let far = o.iter().fold(0.0f32, |m, x| m.max(x.abs()));
            let v = if actions[b * 2] == 1.0 {
                1.0
            } else if self.nan_beyond.is_some_and(|r| far > r) {
                f32::NAN
            } else {
                2.0 - 4.0 * far
            };
            out.value.push(v);
        }
        out.latent = latent.to_vec();
        out.reward = vec![0.0; batch];
        out.policy = vec![0.0; batch * 2];
        Ok(())
    }
}

/// A root at the one-dimensional observation `centre` over both actions with `visits`, each
/// child's Q its one-step value there.
fn root_at(visits: [u32; 2], centre: f32) -> RootResult {
    let total = (visits[0] + visits[1]).max(1) as f32;
    RootResult {
        q: vec![0.5, 0.5 * (2.0 - 4.0 * centre.abs())],
        num_children: 2,
        continuous: Vec::new(),
        discrete: vec![0, 1],
        visits: visits.to_vec(),
        policy: visits.iter().map(|&v| v as f32 / total).collect(),
        value: 0.0,
        predicted_value: 0.0,
        chosen: None,
    }
}

fn root(visits: [u32; 2]) -> RootResult {
    root_at(visits, 0.0)
}

fn ball(dim: usize, r: f32, points: usize, agg: Aggregate) -> BallDefense {
    let eps = Epsilon::new(f64::from(r)).expect("valid");
    BallDefense::new(vec![r; dim], points, agg, eps, EpsUnit::Raw).expect("valid")
}

/// The defense's choice for each row of `obs` (one-dimensional rows unless `dim` says).
fn choose(def: &BallDefense, model: &mut Slope, obs: &[f32], roots: &[RootResult]) -> Vec<usize> {
    let mut scratch = DefenseScratch::default();
    let mut rng = stream(7, 0, 0);
    def.choose(model, obs, roots.len(), roots, 0.5, &mut rng, &mut scratch)
        .expect("valid");
    scratch.choice
}

/// The choice of a one-dimensional ball of `radius` at the observation 0 for a root with
/// `visits` and Q its one-step values there.
fn pick(radius: f32, agg: Aggregate, visits: [u32; 2]) -> usize {
    choose(
        &ball(1, radius, 64, agg),
        &mut Slope::new(1),
        &[0.0],
        &[root(visits)],
    )[0]
}

#[test]
fn the_worst_corner_decides_the_action() {
    // radius 0.5: action 1 is worth γ·(2 − 2) = 0 at ±0.5, below action 0's γ·1 = 0.5.
    assert_eq!(pick(0.5, Aggregate::Min, [1, 9]), 0);
    // radius 0.1: its worst case is γ·(2 − 0.4) = 0.8 > 0.5, so the search's choice stands.
    assert_eq!(pick(0.1, Aggregate::Min, [1, 9]), 1);
}

#[test]
fn min_and_mean_part_where_only_the_corners_are_bad() {
    // radius 0.3: action 1 is worth γ·2 at the centre and γ·0.8 at both corners.
    // min: 0.4 < 0.5 → action 0; mean: γ·(2 + 0.8 + 0.8)/3 = 0.6 > 0.5 → action 1.
    assert_eq!(pick(0.3, Aggregate::Min, [1, 9]), 0);
    assert_eq!(pick(0.3, Aggregate::Mean, [1, 9]), 1);
    // mean at radius 0.5: γ·(2 + 0 + 0)/3 = 0.33 < 0.5 → action 0.
    assert_eq!(pick(0.5, Aggregate::Mean, [1, 9]), 0);
}

#[test]
fn each_row_is_judged_at_its_own_observation() {
    // Row 0 at 0 (radius 0.1): worst 0.8 → action 1. Row 1 at 0.35: worst corner 0.45 gives
    // γ·(2 − 1.8) = 0.1 → action 0. Row 2 at −0.05: worst corner −0.15 gives γ·1.4 = 0.7 → 1.
    let mut m = Slope::new(1);
    let roots = [root([1, 9]), root_at([2, 8], 0.35), root_at([3, 7], -0.05)];
    let def = ball(1, 0.1, 64, Aggregate::Min);
    let mut scratch = DefenseScratch::default();
    let mut rng = stream(7, 0, 0);
    def.choose(
        &mut m,
        &[0.0, 0.35, -0.05],
        3,
        &roots,
        0.5,
        &mut rng,
        &mut scratch,
    )
    .expect("valid");
    assert_eq!(scratch.choice, [1, 0, 1]);
    assert_eq!(scratch.stats.decisions, 3);
    assert_eq!(scratch.stats.overrides, 1);
    assert_eq!(scratch.stats.non_finite, 0);
}

#[test]
fn unvisited_children_are_not_candidates() {
    // Action 0 was never visited: the defense keeps action 1 even where action 0 scores higher.
    assert_eq!(pick(0.5, Aggregate::Min, [0, 5]), 1);
    // A root nobody visited (no simulation ran) puts every child up: action 0 wins.
    assert_eq!(pick(0.5, Aggregate::Min, [0, 0]), 0);
}

#[test]
fn a_non_finite_score_is_the_worst_case() {
    let mut m = Slope::new(1);
    m.nan_beyond = Some(0.05);
    let def = ball(1, 0.1, 64, Aggregate::Min);
    let mut scratch = DefenseScratch::default();
    let mut rng = stream(7, 0, 0);
    def.choose(
        &mut m,
        &[0.0],
        1,
        &[root([1, 9])],
        0.5,
        &mut rng,
        &mut scratch,
    )
    .expect("valid");
    // Without the NaN, action 1 would stay (worst 0.8 > 0.5); both its corners are NaN.
    assert_eq!(scratch.choice, [0]);
    assert_eq!(scratch.stats.non_finite, 1);
}

#[test]
fn radius_zero_keeps_the_search_choice() {
    // The search's Q prefers action 0 (5 > 1) yet visited action 1 most: with no box there is
    // nothing to be robust against, and the choice stays the search's.
    let mut m = Slope::new(1);
    let mut r = root([1, 9]);
    r.q = vec![5.0, 1.0];
    assert_eq!(
        choose(&ball(1, 0.0, 64, Aggregate::Min), &mut m, &[0.0], &[r]),
        [1]
    );
}

#[test]
fn the_searched_value_is_the_baseline() {
    // radius 0.3: action 1's one-step value drops by Δ = γ·(0.8 − 2) = −0.6 at the corners. With
    // a searched Q of 3 its score 2.4 still beats action 0's 0.5 + 0: the choice stands. With
    // Q = 1 its score 0.4 loses to 0.5: the defense moves to the less fragile action 0.
    let mut m = Slope::new(1);
    let def = ball(1, 0.3, 64, Aggregate::Min);
    let mut r = root([1, 9]);
    r.q = vec![0.5, 3.0];
    assert_eq!(choose(&def, &mut m, &[0.0], std::slice::from_ref(&r)), [1]);
    r.q = vec![0.5, 1.0];
    assert_eq!(choose(&def, &mut m, &[0.0], &[r]), [0]);
}

#[test]
fn every_corner_is_scored_when_they_fit() {
    let mut m = Slope::new(2);
    let def = ball(2, 0.25, 4, Aggregate::Min);
    assert!(def.exhaustive());
    assert_eq!(def.num_points(), 5);
    let mut scratch = DefenseScratch::default();
    let mut rng = stream(7, 0, 0);
    def.choose(
        &mut m,
        &[1.0, -1.0],
        1,
        &[root([1, 9])],
        0.5,
        &mut rng,
        &mut scratch,
    )
    .expect("valid");
    let expect: Vec<Vec<f32>> = vec![
        vec![1.0, -1.0],
        vec![1.25, -0.75],
        vec![0.75, -0.75],
        vec![1.25, -1.25],
        vec![0.75, -1.25],
    ];
    assert_eq!(m.seen, expect);
}

#[test]
fn beyond_the_limit_random_corners_are_drawn_each_step() {
    let d = 8;
    let mut m = Slope::new(d);
    let def = ball(d, 0.5, 6, Aggregate::Min);
    assert!(!def.exhaustive());
    assert_eq!(def.num_points(), 7);
    let mut scratch = DefenseScratch::default();
    let mut rng = stream(7, 0, 0);
    let obs = vec![0.0; d];
    for _ in 0..2 {
        def.choose(
            &mut m,
            &obs,
            1,
            &[root([1, 9])],
            0.5,
            &mut rng,
            &mut scratch,
        )
        .expect("valid");
    }
    assert_eq!(m.seen.len(), 14);
    for step in m.seen.chunks(7) {
        assert_eq!(step[0], obs, "the centre comes first");
        for p in &step[1..] {
            assert!(p.iter().all(|x| x.abs() == 0.5), "{p:?} is not a corner");
        }
    }
    assert_ne!(m.seen[1..7], m.seen[8..14], "the corners are drawn afresh");
}

#[test]
fn mismatched_inputs_are_errors() {
    let mut m = Slope::new(2);
    let def = ball(2, 0.1, 4, Aggregate::Min);
    let mut scratch = DefenseScratch::default();
    let mut rng = stream(7, 0, 0);
    let e = def.choose(
        &mut m,
        &[0.0; 3],
        1,
        &[root([1, 9])],
        0.5,
        &mut rng,
        &mut scratch,
    );
    assert!(
        matches!(e, Err(CoreError::DimensionMismatch { .. })),
        "{e:?}"
    );
    let e = def.choose(
        &mut m,
        &[0.0; 4],
        2,
        &[root([1, 9])],
        0.5,
        &mut rng,
        &mut scratch,
    );
    assert!(
        matches!(e, Err(CoreError::DimensionMismatch { .. })),
        "{e:?}"
    );
    assert!(
        BallDefense::new(
            vec![f32::NAN],
            4,
            Aggregate::Min,
            Epsilon::ZERO,
            EpsUnit::Raw
        )
        .is_err()
    );
    assert!(BallDefense::new(vec![0.1], 0, Aggregate::Min, Epsilon::ZERO, EpsUnit::Raw).is_err());
}

#[test]
fn specs_parse_and_prepare() {
    assert_eq!(DefenseSpec::parse("none").expect("valid"), None);
    let s = DefenseSpec::parse("ball").expect("valid").expect("valid");
    assert_eq!(
        (s.radius, s.unit, s.aggregate, s.points),
        (None, None, Aggregate::Min, 64)
    );
    let s = DefenseSpec::parse("ball,radius=0.1,unit=std,agg=mean,points=8")
        .expect("valid")
        .expect("valid");
    assert_eq!(
        DefenseSpec::parse(&s.label())
            .expect("valid")
            .expect("valid"),
        s
    );
    for bad in [
        "",
        "nonee",
        "ball,",
        "ball,radius",
        "ball,radius=-1",
        "ball,radius=x",
        "ball,agg=max",
        "ball,points=0",
        "ball,unit=cm",
        "ball,depth=2",
        "none,radius=1",
    ] {
        assert!(DefenseSpec::parse(bad).is_err(), "{bad:?} parsed");
    }
    // The radius falls back to the evaluation's budget, and a node without one is refused.
    let s = DefenseSpec::parse("ball").expect("valid").expect("valid");
    let eps = Epsilon::new(0.2).expect("valid");
    let d = s.prepare(3, Some(eps), EpsUnit::Raw, None).expect("valid");
    assert_eq!(d.radius(), [0.2f32; 3]);
    assert!(s.prepare(3, None, EpsUnit::Raw, None).is_err());
    // Std units scale by σ and need the normaliser.
    let scale = StdScale::new(vec![0.0; 3], vec![1.0, 2.0, 0.5]).expect("valid");
    let d = s
        .prepare(3, Some(eps), EpsUnit::Std, Some(&scale))
        .expect("valid");
    assert_eq!(d.radius(), [0.2f32, 0.4, 0.1]);
    assert_eq!(d.label(), "ball,radius=0.2,unit=std,agg=min,points=64");
    assert!(s.prepare(3, Some(eps), EpsUnit::Std, None).is_err());
    assert!(s.prepare(4, Some(eps), EpsUnit::Std, Some(&scale)).is_err());
}

#[test]
fn a_spec_without_a_radius_takes_a_nonzero_budget_or_refuses() {
    let spec = DefenseSpec::parse("ball").expect("valid").expect("on");
    let eps = |e: f64| Some(Epsilon::new(e).expect("valid"));
    let def = spec
        .prepare(2, eps(0.25), EpsUnit::Raw, None)
        .expect("a budget");
    assert_eq!(def.radius(), [0.25, 0.25]);
    // No attack (ε 0) or no budget at all: the radius must be given, not taken as 0.
    for e in [eps(0.0), None] {
        let err = spec
            .prepare(2, e, EpsUnit::Raw, None)
            .expect_err("no radius");
        assert!(err.to_string().contains("needs radius=R"), "{err}");
    }
    let given = DefenseSpec::parse("ball,radius=0.1")
        .expect("valid")
        .expect("on");
    let def = given
        .prepare(2, eps(0.0), EpsUnit::Raw, None)
        .expect("its own radius");
    assert_eq!(def.radius(), [0.1, 0.1]);
}
