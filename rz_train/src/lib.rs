//! The file-and-terminal side of training: checkpoints (weights, optimiser, counters and the
//! full config), config files merged over typed defaults, metrics as JSON lines, plots and the
//! benchmark. The `rz_train` binary is a thin clap front end over these modules.

pub mod adversary;
pub mod bagdata;
pub mod bench;
pub mod checkpoint;
pub mod configfile;
pub mod error;
pub mod eval;
pub mod plot;
pub mod record;
pub mod robustness;
pub mod train;

pub use error::TrainError;
