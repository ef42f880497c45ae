//! The core on every compiled backend: flex always, ndarray with `--features ndarray`. Each
//! runs a batched search and a few learner updates on a tiny network and checks the results
//! are finite and shaped right.

use burn::module::Module;
use rz_core::config::TrainConfig;
use rz_core::env::EnvKind;
use rz_core::net::MuZeroNet;
use rz_core::net::backend::Backend;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::NoAttack;
use rz_core::replay::ReplayBuffer;
use rz_core::rng::stream;
use rz_core::search::{SearchArena, SearchOptions, search};
use rz_core::train::{Collector, Learner, net_spec};

fn exercise(backend: Backend) {
    let mut cfg = TrainConfig::for_env(EnvKind::Pendulum, 0, 1000);
    cfg.backend = backend;
    cfg.batch_size = 16;
    cfg.net.latent_dim = 16;
    cfg.net.hidden = 16;
    cfg.net.head_hidden = 16;
    cfg.search.num_simulations = 6;
    cfg.search.num_sampled_actions = 4;
    cfg.search.root_uniform_samples = 1;
    let spec = net_spec(&cfg).expect("native");
    let device = backend.device().expect("backend compiled in");
    let train = device.clone().autodiff();
    let net = MuZeroNet::new(&spec, &train);
    let mut model = BurnModel::new(net.valid(), spec.clone(), device);
    let mut out = Vec::new();
    let obs = vec![0.5f32; 3 * 3];
    search(
        &mut model,
        &obs,
        3,
        &cfg.search,
        SearchOptions {
            add_exploration_noise: true,
        },
        &mut stream(0, 0, 0),
        &mut SearchArena::default(),
        &mut out,
    )
    .expect("search");
    assert_eq!(out.len(), 3);
    for r in &out {
        assert_eq!(r.visits.iter().sum::<u32>(), 6);
        assert!(r.value.is_finite());
        assert!(r.continuous.iter().all(|a| (-1.0..=1.0).contains(a)));
    }
    let env = rz_core::env::NativeVecEnv::new(EnvKind::Pendulum, 2, 0, 1).expect("envs");
    let mut collector = Collector::new(Box::new(env), 0, 4, |_| Box::new(NoAttack));
    let mut buffer = ReplayBuffer::new(10_000);
    while buffer.steps() == 0 {
        for ep in collector
            .collect(&mut model, &cfg.search, 100, 1.0)
            .expect("collect")
        {
            buffer.push(ep);
        }
    }
    let mut learner = Learner::new(net, spec, train, &cfg, stream(1, 0, 0));
    for _ in 0..3 {
        let s = learner
            .update(&buffer, &cfg)
            .expect("update")
            .expect("data");
        assert!(s.total.is_finite() && s.grad_norm.is_finite(), "{s:?}");
    }
}

#[test]
fn flex_backend_searches_and_learns() {
    exercise(Backend::Flex);
}

#[cfg(feature = "ndarray")]
#[test]
fn ndarray_backend_searches_and_learns() {
    exercise(Backend::Ndarray);
}

#[cfg(not(feature = "ndarray"))]
#[test]
fn ndarray_without_the_feature_is_a_clear_error() {
    let err = Backend::Ndarray.device().expect_err("not compiled in");
    assert!(err.to_string().contains("ndarray"));
}
