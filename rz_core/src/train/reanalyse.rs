//! Reanalyse (MuZero Reanalyse / Unplugged): re-run the search on stored observations with the
//! current networks and overwrite the stored root values and sampled-children policy targets.
//! Offline retraining from bags relies on it: the recorded targets came from the recording
//! agent, the refreshed ones from the agent being trained.

use crate::error::CoreError;
use crate::replay::Episode;
use crate::rng::CoreRng;
use crate::search::{Model, RootResult, SearchArena, SearchConfig, SearchOptions, search};

/// Positions searched per batched search call.
const BATCH: usize = 64;

/// Scratch space of [`reanalyse_episode`], reused across calls.
#[derive(Default)]
pub struct ReanalyseScratch {
    arena: SearchArena,
    results: Vec<RootResult>,
}

/// Re-searches every step of `ep` (from its `obs`, the observations the agent acted on) with
/// `model`, and overwrites `root_values`, `child_c`, `child_d` and `child_policy` (K children
/// per step, zero padded as the collector stores them). No exploration noise.
///
/// A truncated episode's bootstrap `final_value` becomes `(v_{T−1} − r_{T−1}) / γ`, the value
/// the Bellman equation gives the unseen final observation from the refreshed root value of
/// the last one (bags do not hold the observation after the last action).
///
/// # Shapes
/// `ep.obs` is `T × obs_dim`; the children arrays become
/// `T × K × dc`, `T × K × dd` and `T × K` for `K = config.num_sampled_actions`.
pub fn reanalyse_episode<M: Model + ?Sized>(
    model: &mut M,
    ep: &mut Episode,
    obs_dim: usize,
    config: &SearchConfig,
    rng: &mut CoreRng,
    scratch: &mut ReanalyseScratch,
) -> Result<(), CoreError> {
    let t = ep.len();
    let o = obs_dim;
    if ep.obs.len() != t * o {
        return Err(CoreError::DimensionMismatch {
            what: "reanalysed episode observations",
            expected: t * o,
            got: ep.obs.len(),
        });
    }
    let space = model.action_space().clone();
    let (dc, dd) = (space.continuous_dim(), space.discrete_dim());
    let k = config.num_sampled_actions as usize;
    ep.root_values.clear();
    ep.child_c.clear();
    ep.child_d.clear();
    ep.child_policy.clear();
    for start in (0..t).step_by(BATCH) {
        let n = BATCH.min(t - start);
        search(
            model,
            &ep.obs[start * o..(start + n) * o],
            n,
            config,
            SearchOptions {
                add_exploration_noise: false,
            },
            rng,
            &mut scratch.arena,
            &mut scratch.results,
        )?;
        for res in &scratch.results[..n] {
            let m = res.num_children;
            ep.root_values.push(res.value);
            ep.child_c.extend_from_slice(&res.continuous[..m * dc]);
            ep.child_c.resize(ep.child_c.len() + (k - m) * dc, 0.0);
            ep.child_d.extend_from_slice(&res.discrete[..m * dd]);
            ep.child_d.resize(ep.child_d.len() + (k - m) * dd, 0);
            ep.child_policy.extend_from_slice(&res.policy[..m]);
            ep.child_policy.resize(ep.child_policy.len() + (k - m), 0.0);
        }
    }
    if !ep.terminated && t > 0 {
        ep.final_value = bellman_final_value(ep, config.discount);
    }
    Ok(())
}

/// `(v_{T−1} − r_{T−1}) / γ`: the bootstrap value of the observation after the last step
/// implied by the last root value (0 for an empty episode).
pub fn bellman_final_value(ep: &Episode, discount: f32) -> f32 {
    match (ep.root_values.last(), ep.rewards.last()) {
        (Some(&v), Some(&r)) if discount > 0.0 => (v - r) / discount,
        _ => 0.0,
    }
}
