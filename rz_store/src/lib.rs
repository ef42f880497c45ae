//! RobustZero's storage formats, as a library with no side effects: no printing, no progress
//! bars, no plotting and no change to the calling thread's float mode.
//!
//! - [`config`]: config files, a JSON object laid key by key over the typed defaults, and the
//!   full config saved beside a checkpoint;
//! - [`checkpoint`]: run folders (`config.json` + `checkpoint/`: weights, optimiser state,
//!   counters), saved from a [`rz_core::train::Trainer`] and loaded back as an [`Agent`];
//! - [`adversary`]: adversary folders (`adversary.json` + `actor.bpk`), the learned
//!   observation attackers.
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
pub mod checkpoint;
pub mod config;
pub mod error;

pub use checkpoint::Agent;
pub use error::StoreError;
