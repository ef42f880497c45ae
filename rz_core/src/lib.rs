//! Pure core of RobustZero: the Sampled MuZero learner and everything it needs that is not an
//! adapter — environments, action spaces, the categorical value support, sampled MCTS over a
//! model trait, burn networks and losses, replay with n-step targets, observation perturbations
//! and the training loop. Nothing here touches ROS, files, threads of other crates or async
//! runtimes; the `rz_train` CLI, the ROS nodes and the bag tools sit on top.

pub mod adversary;
pub mod atla;
pub mod config;
pub mod defense;
pub mod env;
pub mod error;
pub mod filter;
pub mod net;
pub mod norm;
pub mod perturb;
pub mod policy;
pub mod replay;
pub mod rng;
pub mod robust;
pub mod search;
mod skip;
pub mod space;
pub mod support;
pub mod train;

pub use error::CoreError;
