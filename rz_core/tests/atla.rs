//! The model-free baseline (`rz_core::atla`): a discrete task gets a categorical policy and a
//! hybrid space is refused with the reason; the
//! learned attacker's offsets stay in the ball and are not zero; the same seed gives the same
//! rounds; the ATLA adversary really perturbs what the agent is shown (its attacked returns
//! differ from the natural ones of the same agent); vanilla PPO has no adversary.

use std::sync::Arc;

use burn::tensor::Device;
use rz_core::adversary::ppo::PpoConfig;
use rz_core::adversary::{AdvAlgo, LearnedAttacker, Mlp};
use rz_core::atla::{AtlaConfig, AtlaTrainer, action_head, evaluate, perturb_rows};
use rz_core::env::{EnvFactory, EnvKind, NativeEnvs};
use rz_core::norm::RunningNorm;
use rz_core::perturb::{EpsUnit, Epsilon, StdScale};
use rz_core::space::{ActionSpace, Bound};

fn tiny_ppo() -> PpoConfig {
    PpoConfig {
        num_envs: 4,
        rollout_steps: 32,
        epochs: 2,
        minibatch: 64,
        hidden: 8,
        ..PpoConfig::default()
    }
}

fn tiny() -> AtlaConfig {
    AtlaConfig {
        agent: tiny_ppo(),
        adversary: tiny_ppo(),
        ..AtlaConfig::default()
    }
}

fn eps(e: f64) -> Epsilon {
    Epsilon::new(e).expect("eps")
}

fn trainer(cfg: AtlaConfig, e: f64, seed: u64) -> AtlaTrainer {
    AtlaTrainer::new(
        cfg,
        &EnvKind::Pendulum.into(),
        Arc::new(NativeEnvs),
        (eps(e), EpsUnit::Raw),
        seed,
    )
    .expect("trainer")
}

#[test]
fn a_discrete_task_gets_a_categorical_policy_and_a_hybrid_one_is_refused() {
    let env = EnvKind::Cartpole.into();
    let budget = (eps(0.1), EpsUnit::Raw);
    let mut t = AtlaTrainer::new(tiny(), &env, Arc::new(NativeEnvs), budget, 0).expect("trainer");
    let r = t.round().expect("round");
    assert_eq!(r.agent_steps, 4 * 32);
    assert!(
        !r.agent_returns.is_empty(),
        "CartPole episodes end within 32 steps"
    );
    let policy = t.policy().expect("policy");
    let actions = policy
        .act(&[0.0, 0.1, -0.1, 0.2, 0.3, 0.0, 0.0, -0.2], 2)
        .expect("acts");
    assert!(
        actions
            .iter()
            .all(|a| a.continuous.is_empty() && a.discrete.len() == 1 && a.discrete[0] < 2)
    );
    let hybrid = ActionSpace {
        continuous: vec![Bound {
            low: -1.0,
            high: 1.0,
        }],
        discrete: vec![2],
    };
    let err = action_head(&hybrid)
        .expect_err("hybrid refused")
        .to_string();
    assert!(err.contains("hybrid and MultiDiscrete"), "{err}");
    assert_eq!(
        action_head(&ActionSpace::discrete(3)).expect("discrete").0,
        3
    );
}

#[test]
fn learned_offsets_stay_in_the_ball_and_are_not_zero() {
    let device = Device::flex();
    // Drawn at once under the seeding lock: a lazily drawn network would take draws from the
    // trainers the other tests initialise at the same time.
    let actor = rz_core::net::backend::seeded_module(&device, 1, || Mlp::new(3, 8, 3, &device));
    let mut att = LearnedAttacker::new(AdvAlgo::Ppo, actor, RunningNorm::new(3), eps(0.1), device);
    let clean: Vec<f32> = (0..12).map(|i| (i as f32 * 0.37).sin()).collect();
    let mut seen = vec![0.0; 12];
    perturb_rows(&mut att, None, &clean, &mut seen).expect("perturbs");
    let linf = seen
        .iter()
        .zip(&clean)
        .map(|(s, c)| (s - c).abs())
        .fold(0.0f32, f32::max);
    assert!(linf > 1e-4 && linf <= 0.1 + 1e-6, "linf {linf}");
    let mut none = att.with_eps(Epsilon::ZERO);
    perturb_rows(&mut none, None, &clean, &mut seen).expect("perturbs");
    assert_eq!(seen, clean);
    let mut wrong = vec![0.0; 8];
    assert!(
        perturb_rows(&mut att, None, &clean[..8], &mut wrong).is_err(),
        "width 4 rows accepted"
    );
    // In std units dimension d moves by up to eps * sigma_d, and by more than eps where sigma_d
    // is large.
    let scale = StdScale::new(vec![0.0; 3], vec![10.0, 1.0, 0.01]).expect("scale");
    perturb_rows(&mut att, Some(&scale), &clean, &mut seen).expect("perturbs");
    for (j, (s, c)) in seen.iter().zip(&clean).enumerate() {
        assert!(
            (s - c).abs() <= 0.1 * scale.std[j % 3] + 1e-6,
            "dim {j}: {s} vs {c}"
        );
    }
    let wide = (0..4)
        .map(|r| (seen[3 * r] - clean[3 * r]).abs())
        .fold(0.0f32, f32::max);
    assert!(wide > 0.1, "sigma 10 moved at most {wide}");
}

#[test]
fn the_same_seed_gives_the_same_rounds() {
    let rounds = |seed| {
        let mut t = trainer(tiny(), 0.1, seed);
        (0..2)
            .map(|_| t.round().expect("round"))
            .collect::<Vec<_>>()
    };
    let (a, b, c) = (rounds(3), rounds(3), rounds(4));
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(a[1].agent_steps, 2 * 4 * 32);
    assert_eq!(a[1].adversary_steps, 2 * 4 * 32);
}

#[test]
fn the_adversary_perturbs_what_the_agent_is_shown() {
    let mut t = trainer(tiny(), 0.5, 1);
    for _ in 0..3 {
        t.round().expect("round");
    }
    let policy = t.policy().expect("policy");
    let envs = |n| {
        NativeEnvs
            .make(&EnvKind::Pendulum.into(), n, 9, 7)
            .expect("envs")
    };
    let natural = evaluate(&policy, envs(4), None).expect("natural");
    let mut att = t.attacker().expect("an ATLA run has an adversary");
    let attacked = evaluate(&policy, envs(4), Some((&mut att, None))).expect("attacked");
    assert_eq!(natural.len(), 4);
    assert_eq!(attacked.len(), 4);
    assert_ne!(natural, attacked, "the adversary changed nothing");
}

#[test]
fn an_atla_run_in_std_units_trains_its_adversary_on_the_agents_scale() {
    let budget = (eps(0.2), EpsUnit::Std);
    let env = EnvKind::Pendulum.into();
    let mut t = AtlaTrainer::new(tiny(), &env, Arc::new(NativeEnvs), budget, 5).expect("trainer");
    for _ in 0..2 {
        t.round().expect("round");
    }
    assert_eq!(t.eps_unit(), EpsUnit::Std);
    let policy = t.policy().expect("policy");
    let scale = policy.normalizer().std_scale();
    let mut att = t.attacker().expect("adversary");
    let envs = NativeEnvs.make(&env, 2, 9, 7).expect("envs");
    assert_eq!(
        evaluate(&policy, envs, Some((&mut att, Some(&scale))))
            .expect("eval")
            .len(),
        2
    );
}

#[test]
fn the_budget_ramps_up_linearly_over_the_ramp_steps() {
    let cfg = AtlaConfig {
        eps_ramp_steps: 256,
        ..tiny()
    };
    let mut t = trainer(cfg, 0.2, 0);
    let eps: Vec<f64> = (0..4).map(|_| t.round().expect("round").eps).collect();
    // Rounds of 128 agent steps: 0, 128 and 256+ steps done when each starts.
    assert_eq!(eps[0], 0.0);
    assert!((eps[1] - 0.1).abs() < 1e-12, "{eps:?}");
    assert_eq!(&eps[2..], &[0.2, 0.2]);
}

#[test]
fn vanilla_ppo_has_no_adversary() {
    let cfg = AtlaConfig {
        adversary_iterations: 0,
        ..tiny()
    };
    let mut t = trainer(cfg, 0.1, 0);
    let r = t.round().expect("round");
    assert!(t.attacker().is_none());
    assert_eq!(r.adversary_steps, 0);
    assert!(r.attacked_returns.is_empty());
}
