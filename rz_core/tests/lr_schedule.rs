//! `lr_schedule` in the S-MuZero learner: each update steps with `learning_rate_at(updates
//! done)`, so its decoupled decay ς·w follows the schedule and, once a linear schedule to 0
//! has run its planned updates, an update leaves θ where it was. (The RobustZero learner's
//! twin is in `rz_core::train::robust_learner`'s tests; the factors are checked by hand in
//! `rz_core::config`'s.)

use burn::module::Module;
use rz_core::config::{LrSchedule, TrainConfig};
use rz_core::env::EnvKind;
use rz_core::net::MuZeroNet;
use rz_core::net::grad::param_values;
use rz_core::net::infer::BurnModel;
use rz_core::perturb::NoAttack;
use rz_core::replay::ReplayBuffer;
use rz_core::rng::stream;
use rz_core::train::{Collector, Learner, net_spec};

#[test]
fn the_plain_learner_steps_with_the_scheduled_rate() {
    let mut cfg = TrainConfig::for_env(EnvKind::Pendulum, 0, 1000);
    cfg.batch_size = 16;
    (cfg.net.latent_dim, cfg.net.hidden, cfg.net.head_hidden) = (16, 16, 16);
    cfg.search.num_simulations = 4;
    cfg.lr_schedule = LrSchedule::Linear {
        final_fraction: 0.0,
    };
    // Two planned updates: ς = 3e-3, then 1.5e-3, then 0 held.
    cfg.updates_per_env_step = 1.0;
    cfg.env_steps = cfg.min_replay_steps as u64 + 2;
    let spec = net_spec(&cfg).expect("native");
    let device = cfg.backend.device().expect("flex");
    let train = device.clone().autodiff();
    let net = MuZeroNet::new(&spec, &train);
    let mut model = BurnModel::new(net.valid(), spec.clone(), device);
    let env = rz_core::env::NativeVecEnv::new(EnvKind::Pendulum, 2, 0, 1).expect("envs");
    let mut collector = Collector::new(Box::new(env), 0, 20, |_| Box::new(NoAttack));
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
    let step = |l: &mut Learner| l.update(&buffer, &cfg).expect("update").expect("data");
    let w = f64::from(cfg.weight_decay);
    let first = step(&mut learner).decay_per_step;
    let second = step(&mut learner).decay_per_step;
    assert!((f64::from(first) - 3e-3 * w).abs() < 1e-9, "{first}");
    assert!((f64::from(second) - 1.5e-3 * w).abs() < 1e-9, "{second}");
    let before = param_values(learner.net()).expect("readback");
    assert_eq!(step(&mut learner).decay_per_step, 0.0);
    assert_eq!(param_values(learner.net()).expect("readback"), before);
}
