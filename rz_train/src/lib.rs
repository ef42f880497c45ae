//! The terminal side of training: the commands' drivers (training with a progress bar,
//! evaluation, adversary training, the robustness protocol, the benchmark), metrics as JSON
//! lines, plots and evaluation bags. The `rz_train` binary is a thin clap front end over these
//! modules.
//!
//! The on-disk formats (run folders: config, weights, optimiser, counters; adversary folders;
//! config files merged over typed defaults) live in the [`rz_store`] crate, which these
//! modules use and which has no CLI, plotting or side effects of its own.
//!
//! Module dependencies run one way (no cycles): `robustness` → `adversary`, `eval`; `train` →
//! `eval`, `bagdata`; `eval` → `record`; and these → `plot`, `stats`, `error`.

pub mod adversary;
pub mod bagdata;
pub mod baseline;
pub mod bench;
pub mod bench_sweep;
pub mod defense;
pub mod envs;
pub mod error;
pub mod eval;
pub mod plot;
pub mod record;
pub mod robustness;
pub mod stats;
pub mod train;

pub use error::TrainError;
