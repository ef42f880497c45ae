//! RobustZero's storage formats, as a library with no side effects: no printing, no progress
//! bars, no plotting and no change to the calling thread's float mode.
//!
//! - [`config`]: config files, a JSON object laid key by key over the typed defaults, and the
//!   full config saved beside a checkpoint;
//! - [`checkpoint`]: run folders (`config.json` + `checkpoint/`: weights, optimiser state,
//!   counters, trainer state), saved from a [`rz_core::train::Trainer`] and loaded back as an [`Agent`];
//! - [`adversary`]: adversary folders (`adversary.json` + `actor.bpk`), the learned
//!   observation attackers;
//! - [`baseline`]: baseline agent folders (`baseline.json` + `actor.bpk`), the model-free
//!   PPO and ATLA-PPO agents;
//! - [`trainer_state`]: the binary layout of a checkpoint's trainer state (replay, random
//!   streams, episodes in progress...), and [`manifest`]: the checkpoint's file manifest, the
//!   atomic commit and the fallback to the previous checkpoint.
//!
//! Every failure is a [`StoreError`] naming the file or folder and what was wrong with it.
//! The formats are the ones `rz_train` has always written, so existing run and adversary
//! folders (`assets/`, `results/`) load unchanged.
//!
//! Loading an agent does not switch flush-to-zero on: a binary that wants the float mode a run
//! was trained with reads [`TrainConfig::flush_denormals`](rz_core::config::TrainConfig) from
//! the loaded config (or [`checkpoint::load_run_config`]) and calls `rz_fpu` itself, at its
//! start.

pub mod adversary;
pub mod baseline;
pub mod checkpoint;
pub mod config;
pub mod error;
pub mod manifest;
pub mod trainer_state;

pub use checkpoint::Agent;
pub use error::StoreError;

/// A tiny CartPole run for the tests of this crate.
#[cfg(test)]
pub(crate) mod test_util {
    use rz_core::config::TrainConfig;
    use rz_core::env::EnvKind;
    use rz_core::train::Trainer;

    /// A tiny CartPole S-MuZero run (Reanalyse on, so every part of the state is exercised)
    /// after `iterations` iterations.
    pub fn tiny_trainer(iterations: usize) -> Trainer {
        tiny_trainer_with(iterations, |_| {})
    }

    /// [`tiny_trainer`] with `edit` applied to its config first.
    pub fn tiny_trainer_with(iterations: usize, edit: impl FnOnce(&mut TrainConfig)) -> Trainer {
        let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 5, 10_000);
        cfg.num_envs = 3;
        cfg.batch_size = 16;
        cfg.min_replay_steps = 64;
        cfg.steps_per_iteration = 48;
        cfg.reanalyse_steps_per_iteration = 16;
        cfg.search.num_simulations = 4;
        cfg.net.latent_dim = 16;
        cfg.net.hidden = 16;
        cfg.net.head_hidden = 16;
        edit(&mut cfg);
        let mut t = Trainer::new(cfg, None).expect("tiny trainer");
        for _ in 0..iterations {
            t.iterate().expect("iterates");
        }
        t
    }

    /// An empty scratch folder for test `name`.
    pub fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("rz_store_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch dir");
        dir
    }
}
