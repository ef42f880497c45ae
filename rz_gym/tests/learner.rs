//! Gymnasium environments inside the learner: the core's collector and trainer stepping
//! [`GymEnvs`] workers, against the scripted envs of `sim_bridge/tests/scripted_envs.py`.
//!
//! Like `tests/worker.rs` these need the venv: `#[ignore]`d in the plain workspace run, run by
//! `tests/ci.d/32-gym-worker.sh` (`cargo test -p rz_gym --test learner -- --ignored`).

use std::path::PathBuf;
use std::sync::Arc;

use burn::module::Module;
use rz_core::CoreError;
use rz_core::config::TrainConfig;
use rz_core::env::{EnvFactory, EnvSpec, GymEnv};
use rz_core::net::MuZeroNet;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::NoAttack;
use rz_core::train::{Collector, Trainer, net_spec_of, purpose};
use rz_gym::GymEnvs;

fn envs() -> GymEnvs {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    GymEnvs {
        python_path: vec![root.join("sim_bridge/tests"), root.join("sim_bridge")],
        asynchronous: false,
        ..GymEnvs::default()
    }
}

fn scripted(id: &str) -> EnvSpec {
    EnvSpec::Gym(GymEnv {
        gym: id.into(),
        kwargs: "{}".into(),
        modules: vec!["scripted_envs".into()],
    })
}

/// Test-sized defaults for `spec`: 2 copies, width-16 networks, 4 simulations over 2 actions.
fn tiny(spec: EnvSpec, env_steps: u64) -> TrainConfig {
    let mut cfg = TrainConfig::for_spec(spec, 3, env_steps);
    cfg.num_envs = 2;
    cfg.batch_size = 8;
    cfg.min_replay_steps = 8;
    cfg.steps_per_iteration = 8;
    cfg.log_interval = 8;
    cfg.eval_episodes = 1;
    cfg.net.latent_dim = 16;
    cfg.net.hidden = 16;
    cfg.net.head_hidden = 16;
    cfg.search.num_simulations = 4;
    cfg.search.num_sampled_actions = 2;
    cfg.search.root_uniform_samples = 0;
    cfg
}

/// Episodes of lengths 3 (terminated), 6 cut at the 4-step limit (truncated) and 2
/// (terminated) reach replay with those lengths and flags, their observations and scaled
/// rewards step for step, and a bootstrap value only where the time limit cut them.
#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn collected_episodes_keep_gymnasium_episode_ends_exactly() {
    let spec = scripted("rz_test/Scripted-v0");
    let cfg = tiny(spec.clone(), 64);
    let env = envs()
        .make(&spec, 2, 5, purpose::COLLECT_ENV)
        .expect("worker");
    let net_spec = net_spec_of(&cfg, env.as_ref());
    let device = burn::tensor::Device::flex();
    let net = MuZeroNet::new(&net_spec, &device);
    let mut model = BurnModel::new(net.valid(), net_spec, device);
    let mut c = Collector::new(env, 5, 2, |_| Box::new(NoAttack));
    c.set_reward_scale(0.5);
    let episodes = c
        .collect(&mut model, &cfg.search, 40, 1.0)
        .expect("collect");
    // Per copy, episodes run 3 / 4 (cut) / 2 / 3 / 4 / ...; the copies interleave.
    let expected = [(3, true), (4, false), (2, true)];
    for ep in &episodes {
        let e = ep.obs[0] as usize;
        assert!(
            ep.obs.chunks(2).all(|o| o[0] as usize == e),
            "one episode per obs run"
        );
        let (len, terminated) = expected[e % 3];
        assert_eq!((ep.len(), ep.terminated), (len, terminated), "episode {e}");
        for (t, (o, r)) in ep.obs.chunks(2).zip(&ep.rewards).enumerate() {
            assert_eq!(o[1] as usize, t, "episode {e} step {t}");
            assert_eq!(*r, 0.5 * (10 * e + t + 1) as f32, "scaled reward {e}/{t}");
        }
        assert_eq!(
            ep.final_value != 0.0,
            !terminated,
            "bootstrap only through a cut"
        );
    }
    assert!(episodes.len() >= 8, "{} episodes", episodes.len());
    let returns = c.take_returns();
    assert_eq!(returns[0], (1 + 2 + 3) as f64, "returns stay unscaled");
}

/// A run on a gymnasium env normalises its observations, saves nothing it cannot restore and
/// reports a worker that dies mid-run as an error naming the environment.
#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn a_trainer_runs_on_workers_and_a_dying_worker_is_a_named_error() {
    let factory: Arc<dyn EnvFactory> = Arc::new(envs());
    let cfg = tiny(scripted("rz_test/Scripted-v0"), 48);
    assert!(
        cfg.normalises_observations(),
        "auto is on for gymnasium envs"
    );
    let mut t = Trainer::with_envs(cfg, None, factory.clone()).expect("trainer");
    while !t.finished() {
        t.iterate().expect("iterate");
    }
    let norm = t.obs_norm().expect("statistics kept");
    assert!(norm.count > 40.0, "{} observations folded", norm.count);
    assert!(norm.mean[1] > 0.5, "step index mean {}", norm.mean[1]);
    let state = t
        .export_state()
        .expect("a gymnasium run still saves its state");
    assert!(state.rc.as_ref().is_some_and(|s| s.collector.is_none()));
    t.evaluate(1, 9).expect("evaluation on a worker");

    let crash = tiny(scripted("rz_test/Crash-v0"), 48);
    let mut t = Trainer::with_envs(crash, None, factory).expect("trainer");
    let err = loop {
        match t.iterate() {
            Ok(_) => assert!(!t.finished(), "the crashing env never crashed"),
            Err(e) => break e,
        }
    };
    match &err {
        CoreError::Environment { env, reason } => {
            assert_eq!(env, "gym:rz_test/Crash-v0");
            assert!(reason.contains("died"), "{reason}");
        }
        other => panic!("not an environment error: {other}"),
    }
}

/// An unsupported space is refused when the environments are made, saying which.
#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn unsupported_spaces_are_refused_when_the_run_starts() {
    let cfg = tiny(scripted("rz_test/Image-v0"), 48);
    let err = Trainer::with_envs(cfg, None, Arc::new(envs()))
        .err()
        .expect("refused");
    assert!(err.to_string().contains("image observations"), "{err}");
}
