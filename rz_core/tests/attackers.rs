//! Properties of every attacker: the l_inf ball holds for thousands of random observations at
//! several ε and observation scales 1e-3..1e3, ε = 0 is the identity, and learned adversaries
//! are deterministic (training with one seed twice gives the same actor; an adversary evaluated
//! twice gives the same returns).

mod common;

use burn::module::Module;
use burn::tensor::Device;
use rand::RngExt;

use rz_core::adversary::mad::{MadAttacker, MadConfig};
use rz_core::adversary::ppo::PpoConfig;
use rz_core::adversary::{AdvAlgo, AdversaryConfig, LearnedAttacker, Mlp, RunningNorm, VictimSpec};
use rz_core::config::TrainConfig;
use rz_core::env::EnvKind;
use rz_core::net::MuZeroNet;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::{Attacker, Epsilon, noise_attacker};
use rz_core::rng::stream;
use rz_core::train::{evaluate, net_spec};

/// burn's weight initialisation draws from the device's seeded generator, shared by the whole
/// process: the tests that build networks take this lock so they never interleave.
static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn init_lock() -> std::sync::MutexGuard<'static, ()> {
    INIT.lock().unwrap_or_else(|p| p.into_inner())
}

/// A small untrained CartPole victim (4-d observations) with a cheap search.
fn victim(seed: u64) -> (BurnModel, TrainConfig) {
    let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, seed, 1000);
    cfg.net.latent_dim = 16;
    cfg.net.hidden = 16;
    cfg.net.head_hidden = 16;
    cfg.search.num_simulations = 4;
    let spec = net_spec(&cfg).expect("native");
    let device = Device::flex();
    let net = rz_core::net::backend::seeded(&device, seed, || MuZeroNet::new(&spec, &device));
    (BurnModel::new(net, spec, device), cfg)
}

fn attackers(eps: Epsilon) -> Vec<Box<dyn Attacker>> {
    let mut v: Vec<Box<dyn Attacker>> = ["none", "uniform", "gaussian"]
        .iter()
        .map(|m| noise_attacker(m, eps).expect("known mode"))
        .collect();
    let device = Device::flex();
    for algo in [AdvAlgo::Ppo, AdvAlgo::Ddpg] {
        let mut norm = RunningNorm::new(4);
        norm.update(&[0.1, -0.2, 0.03, 1.0, -0.1, 0.3, -0.02, -1.5]);
        let actor = Mlp::new(4, 8, 4, &device);
        v.push(Box::new(LearnedAttacker::new(
            algo,
            actor,
            norm,
            eps,
            device.clone(),
        )));
    }
    let (model, _) = victim(3);
    v.push(Box::new(MadAttacker::new(
        Box::new(model),
        eps,
        MadConfig {
            budget: 16,
            restarts: 4,
        },
        Default::default(),
    )));
    v
}

#[test]
fn every_attacker_stays_in_the_ball_and_eps_zero_is_identity() {
    let _g = init_lock();
    let mut rng = stream(42, 0, 0);
    for &eps in &[0.0, 1e-3, 0.075, 0.2, 2.0] {
        let e = Epsilon::new(eps).expect("valid");
        for mut att in attackers(e) {
            let name = att.name().to_string();
            // mad costs 16 model queries per observation: fewer draws for it.
            let draws = if name == "mad" { 150 } else { 1000 };
            for &scale in &[1e-3f32, 1.0, 1e3] {
                for _ in 0..draws {
                    let clean: Vec<f32> = (0..4).map(|_| rng.random_range(-scale..scale)).collect();
                    let mut out = vec![0.0; 4];
                    att.perturb(&clean, &mut out, &mut rng);
                    for (o, c) in out.iter().zip(&clean) {
                        assert!(
                            (o - c).abs() <= eps as f32,
                            "{name} eps {eps} scale {scale}: {o} vs {c}"
                        );
                    }
                    if eps == 0.0 {
                        assert_eq!(out, clean, "{name}: eps 0 must be the identity");
                    }
                }
            }
        }
    }
}

#[test]
fn mad_moves_the_policy_and_counts_its_queries() {
    let _g = init_lock();
    let (model, _) = victim(5);
    let queries = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let mut att = MadAttacker::new(
        Box::new(model),
        Epsilon::new(0.5).expect("valid"),
        MadConfig::default(),
        queries.clone(),
    );
    let mut rng = stream(1, 0, 0);
    let clean = [0.01f32, -0.02, 0.03, 0.0];
    let mut out = [0.0f32; 4];
    att.perturb(&clean, &mut out, &mut rng);
    assert_eq!(
        queries.load(std::sync::atomic::Ordering::Relaxed),
        MadConfig::default().budget as u64,
        "the query budget is spent exactly"
    );
    assert_ne!(out, clean, "a non-zero budget moves the observation");
}

/// In std units the white-box search runs on z = (o − μ)/σ through a model that de-standardises:
/// every raw dimension moves by at most ε·σ_d, a wide dimension further than ε, and the model
/// is always handed raw observations (a wrong width is an error, not a silent clean answer).
#[test]
fn mad_in_std_units_searches_the_scaled_ball() {
    use rz_core::adversary::mad::StdModel;
    use rz_core::perturb::{AttackFaults, StdScale, StdUnits};
    use rz_core::search::{Inference, Model};
    let _g = init_lock();
    let (model, _) = victim(5);
    let std = [0.01f32, 1.0, 4.0, 40.0];
    let scale = StdScale::new(vec![0.0, 0.1, -0.2, 3.0], std.to_vec()).expect("scale");
    let eps = Epsilon::new(0.2).expect("valid");
    let inner = MadAttacker::new(
        Box::new(StdModel::new(Box::new(model), scale.clone())),
        eps,
        MadConfig::default(),
        Default::default(),
    );
    let mut att = StdUnits::new(Box::new(inner), scale.clone());
    let faults = AttackFaults::default();
    att.report_to(&faults);
    let mut rng = stream(2, 0, 0);
    let mut widest = 0.0f32;
    for i in 0..20 {
        let clean = [0.01 * i as f32, -0.3, 1.0, 2.5];
        let mut out = [0.0f32; 4];
        att.perturb(&clean, &mut out, &mut rng);
        for d in 0..4 {
            assert!(
                (out[d] - clean[d]).abs() <= 0.2 * std[d] * (1.0 + 1e-6),
                "dim {d}"
            );
        }
        widest = widest.max((out[3] - clean[3]).abs());
    }
    faults.check().expect("every search ran");
    assert!(
        widest > 0.2,
        "the wide dimension moves beyond the raw eps: {widest}"
    );
    let (model, _) = victim(5);
    let mut wrapped = StdModel::new(Box::new(model), scale);
    let mut inf = Inference::default();
    assert!(wrapped.initial(&[0.0; 3], 1, &mut inf).is_err());
}

fn tiny_ppo() -> AdversaryConfig {
    AdversaryConfig {
        ppo: PpoConfig {
            num_envs: 4,
            rollout_steps: 16,
            epochs: 2,
            minibatch: 32,
            hidden: 8,
            ..PpoConfig::default()
        },
        ..AdversaryConfig::default()
    }
}

#[test]
fn learned_adversaries_are_deterministic_given_the_seed() {
    let _g = init_lock();
    let eps = Epsilon::new(0.1).expect("valid");
    let train = |algo: AdvAlgo| {
        let (mut model, cfg) = victim(7);
        let mut adv_cfg = tiny_ppo();
        adv_cfg.ddpg.num_envs = 4;
        adv_cfg.ddpg.hidden = 8;
        adv_cfg.ddpg.warmup_steps = 32;
        adv_cfg.ddpg.batch_size = 16;
        adv_cfg.ddpg.chunk_steps = 16;
        adv_cfg.ddpg.updates_per_step = 1;
        let mut t = adv_cfg
            .trainer(
                algo,
                VictimSpec::native(cfg.env.clone(), cfg.search.clone()),
                eps,
                9,
            )
            .expect("trainer");
        let mut stats = Vec::new();
        for _ in 0..2 {
            stats.push(t.iterate(&mut model).expect("iterate"));
        }
        assert!(t.max_linf() <= 0.1 + 1e-7);
        (t.attacker(eps), stats)
    };
    for algo in [AdvAlgo::Ppo, AdvAlgo::Ddpg] {
        let (mut a, sa) = train(algo);
        let (mut b, sb) = train(algo);
        assert_eq!(sa, sb, "{algo:?}: same seed, same training");
        let probe = [0.02f32, 0.1, -0.03, 0.2];
        assert_eq!(
            a.mean_actions(&probe).expect("forward"),
            b.mean_actions(&probe).expect("forward")
        );
        // One adversary evaluated twice gives the same returns.
        let (mut model, cfg) = victim(7);
        let play = |att: &LearnedAttacker, model: &mut BurnModel| {
            let mut env =
                rz_core::env::NativeVecEnv::new(EnvKind::Cartpole, 3, 11, 7).expect("envs");
            evaluate(model, &mut env, 3, 11, &cfg.search, |_| {
                Box::new(att.with_eps(eps)) as Box<dyn Attacker>
            })
            .expect("evaluate")
        };
        let first = play(&a, &mut model);
        let second = play(&a, &mut model);
        assert_eq!(first.returns, second.returns);
        assert!(first.max_linf <= 0.1 + 1e-7);
        // The saved-and-reloaded shape: the actor module round-trips through its record.
        let copy = LearnedAttacker::new(
            algo,
            a.actor().clone().valid(),
            a.normalizer().clone(),
            eps,
            Device::flex(),
        );
        assert_eq!(play(&copy, &mut model).returns, first.returns);
    }
}

#[test]
fn a_warm_started_ppo_plays_the_actor_it_started_from_until_it_trains() {
    let _g = init_lock();
    let eps = Epsilon::new(0.1).expect("valid");
    let (mut model, cfg) = victim(5);
    let device = Device::flex();
    let mut norm = RunningNorm::new(4);
    norm.update(&[0.1, -0.2, 0.03, 1.0, -0.1, 0.3, -0.02, -1.5]);
    let mut start =
        LearnedAttacker::new(AdvAlgo::Ppo, Mlp::new(4, 8, 4, &device), norm, eps, device);
    let spec = || VictimSpec::native(cfg.env.clone(), cfg.search.clone());
    let ppo = tiny_ppo().ppo;
    let mut t = rz_core::adversary::ppo::PpoTrainer::new(ppo.clone(), spec(), eps, 3)
        .expect("trainer")
        .warm_start(&start)
        .expect("same sizes");
    let probe = [0.02f32, 0.1, -0.03, 0.2, 0.5, -0.4, 0.1, 0.0];
    let before = start.mean_actions(&probe).expect("forward");
    assert_eq!(
        t.attacker(eps).mean_actions(&probe).expect("forward"),
        before
    );
    assert_eq!(t.attacker(eps).normalizer(), start.normalizer());
    t.iterate(&mut model).expect("iterate");
    assert_ne!(
        t.attacker(eps).mean_actions(&probe).expect("forward"),
        before,
        "a PPO update moves the copied actor"
    );
    // A learner of another hidden width cannot take that actor.
    let wide = PpoConfig { hidden: 16, ..ppo };
    let err = rz_core::adversary::ppo::PpoTrainer::new(wide, spec(), eps, 3)
        .expect("trainer")
        .warm_start(&start)
        .err()
        .expect("hidden widths differ");
    assert!(err.to_string().contains("hidden width"), "{err}");
}

#[test]
fn a_refreshing_run_trains_its_attacker_against_the_agent_on_schedule() {
    let _g = init_lock();
    let mut cfg = common::tiny(EnvKind::Cartpole, 2, 400);
    cfg.algo = rz_core::config::Algo::SmuzeroWorst;
    cfg.robust.eps = 0.1;
    cfg.min_replay_steps = 64;
    cfg.steps_per_iteration = 64;
    cfg.robust.adversary_refresh_every = 100;
    cfg.robust.adversary_refresh_steps = 64;
    let eps = Epsilon::new(0.1).expect("valid");
    let uniform = || -> rz_core::train::AttackerFactory {
        Box::new(move |_| noise_attacker("uniform", eps).expect("known mode"))
    };
    // Without an adversary to continue from, the run says so instead of silently not refreshing.
    let mut t = rz_core::train::Trainer::new(cfg.clone(), Some(uniform())).expect("trainer");
    let err = t.iterate().expect_err("no learned adversary given");
    assert!(err.to_string().contains("no learned adversary"), "{err}");

    let device = Device::flex();
    let start = LearnedAttacker::new(
        AdvAlgo::Ppo,
        Mlp::new(4, 8, 4, &device),
        RunningNorm::new(4),
        eps,
        device,
    );
    let mut t = rz_core::train::Trainer::new(cfg, Some(uniform())).expect("trainer");
    t.enable_adversary_refresh(&start, tiny_ppo().ppo, 0)
        .expect("enable");
    let mut refreshed_at = Vec::new();
    while !t.finished() {
        let before = t.env_steps();
        let report = t.iterate().expect("iterate");
        if let Some(a) = report.adversary {
            refreshed_at.push(before);
            assert_eq!(
                a.adv_env_steps,
                a.refreshes * 64,
                "one 4 × 16 rollout per refresh"
            );
        }
        assert!(report.wc_returns.len() <= report.returns.len());
    }
    // Iterations of 64 steps: due at >= 100, then >= 200, >= 300.
    assert_eq!(refreshed_at, vec![128, 256, 320]);
    let r = t.adversary_refresh().expect("refreshing");
    assert_eq!(r.refreshes(), 3);
}

/// An actor for 3-d observations given CartPole's 4-d ones.
fn mismatched_attacker(eps: f64) -> LearnedAttacker {
    let device = Device::flex();
    LearnedAttacker::new(
        AdvAlgo::Ppo,
        Mlp::new(3, 8, 3, &device),
        RunningNorm::new(3),
        Epsilon::new(eps).expect("valid"),
        device,
    )
}

#[test]
fn a_learned_attacker_that_cannot_run_reports_it() {
    let _g = init_lock();
    let mut att = mismatched_attacker(0.1);
    let clean = [0.01f32, -0.02, 0.03, 0.0];
    let mut out = [9.0f32; 4];
    att.perturb(&clean, &mut out, &mut stream(1, 0, 0));
    assert_eq!(
        out, clean,
        "nothing it could compute: the observation stays clean"
    );
    let err = att.faults().check().expect_err("the failure is recorded");
    let text = err.to_string();
    assert!(
        text.contains("'ppo'") && text.contains("expected length 3, got 4"),
        "{text}"
    );
    // Copies report where the original does; the first failure is the one kept.
    let copy = att.with_eps(Epsilon::new(0.2).expect("valid"));
    assert_eq!(copy.faults().check(), Err(err));
    // Fitting widths: no failure.
    let mut ok = mismatched_attacker(0.1);
    let mut out3 = [0.0f32; 3];
    ok.perturb(&[0.1, 0.2, 0.3], &mut out3, &mut stream(1, 0, 0));
    assert!(ok.faults().check().is_ok());
}

#[test]
fn a_run_whose_worst_case_attacker_cannot_run_fails() {
    let _g = init_lock();
    let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 3, 200);
    cfg.algo = rz_core::config::Algo::SmuzeroWorst;
    cfg.num_envs = 2;
    cfg.steps_per_iteration = 8;
    cfg.search.num_simulations = 2;
    cfg.net.latent_dim = 8;
    cfg.net.hidden = 8;
    cfg.net.head_hidden = 8;
    cfg.robust.eps = 0.1;
    let att = mismatched_attacker(0.1);
    let factory: rz_core::train::AttackerFactory =
        Box::new(move |_| Box::new(att.with_eps(att.eps())));
    let mut t = rz_core::train::Trainer::new(cfg, Some(factory)).expect("trainer");
    let err = t.iterate().expect_err("no silent 'no attack'");
    assert!(
        matches!(&err, rz_core::CoreError::AttackerFailed { attacker, .. } if attacker == "ppo"),
        "{err}"
    );
    assert_eq!(
        t.env_steps(),
        0,
        "nothing collected under the broken attacker counts"
    );
}

/// With ε in std units the adversary sees z = (o − μ)/σ and an action of all ones moves every
/// dimension by exactly ε·σ_d (in raw units it would move each by ε).
#[test]
fn a_victim_env_in_std_units_moves_each_dimension_by_eps_sigma() {
    use rz_core::adversary::VictimEnv;
    use rz_core::perturb::StdScale;
    let (mut model, cfg) = victim(1);
    let std = [0.1f32, 2.0, 0.01, 4.0];
    let mean = [0.0f32, 0.5, 0.0, -1.0];
    let mut spec = VictimSpec::native(cfg.env.clone(), cfg.search.clone());
    spec.std_units = Some(StdScale::new(mean.to_vec(), std.to_vec()).expect("scale"));
    let eps = Epsilon::new(0.2).expect("eps");
    let mut env = VictimEnv::new(&spec, 2, eps, 4).expect("env");
    let before = env.export_state().expect("state").clean;
    for (i, (&z, &o)) in env.obs().iter().zip(&before).enumerate() {
        let d = i % 4;
        assert!((z - (o - mean[d]) / std[d]).abs() < 1e-4, "view {i}");
    }
    env.step(&mut model, &[1.0; 8]).expect("step");
    let seen = env.export_state().expect("state").seen;
    for (i, (&s, &o)) in seen.iter().zip(&before).enumerate() {
        let want = 0.2 * std[i % 4];
        assert!(
            ((s - o) - want).abs() <= 1e-6 * want.max(1.0),
            "dim {i}: {}",
            s - o
        );
    }
    assert!(
        (env.max_linf() - 0.2).abs() < 1e-5,
        "in ball units: {}",
        env.max_linf()
    );
}

/// A run with ε in std units collects under noise whose per-dimension reach follows its own
/// normaliser: on CartPole the pole angle's σ is far below 1, so its offsets stay far below
/// ε (in raw units they would reach ε in every dimension).
#[test]
fn training_in_std_units_scales_the_collectors_noise_by_the_normaliser() {
    use rz_core::config::{Algo, ObsNormMode};
    use rz_core::perturb::EpsUnit;
    let mut cfg = common::tiny(EnvKind::Cartpole, 4, 2_000);
    cfg.algo = Algo::SmuzeroRandom;
    cfg.obs_norm = ObsNormMode::On;
    cfg.robust.eps = 0.5;
    cfg.robust.eps_unit = EpsUnit::Std;
    cfg.steps_per_iteration = 128;
    cfg.min_replay_steps = 100_000; // collection only
    let mut t = rz_core::train::Trainer::new(cfg.clone(), None).expect("trainer");
    for _ in 0..6 {
        t.iterate().expect("iterate");
    }
    let sigma = t.obs_norm().expect("normaliser").std();
    assert!(sigma[2] < 0.2, "pole angle σ {}", sigma[2]);
    let state = t.export_state().expect("state");
    let episodes = &state.rc.expect("D_RC").buffer.episodes;
    let late = &episodes[episodes.len() / 2..];
    let mut widest = 0.0f32;
    for ep in late {
        let clean = ep.clean_obs.as_ref().expect("clean observations kept");
        for (o, c) in ep.obs.chunks(4).zip(clean.chunks(4)) {
            widest = widest.max((o[2] - c[2]).abs());
        }
    }
    assert!(widest > 0.0, "no noise on the pole angle");
    assert!(
        widest < 0.25,
        "pole-angle offsets up to {widest}: not scaled by σ"
    );
    cfg.obs_norm = ObsNormMode::Off;
    assert!(
        cfg.validate().is_err(),
        "std units without a normaliser are refused"
    );
}
