//! Reanalyse (MuZero Reanalyse / Unplugged): re-run the search on stored observations with the
//! current networks and overwrite the stored root values and sampled-children policy targets.
//! Offline retraining from bags relies on it (the recorded targets came from the recording
//! agent, the refreshed ones from the agent being trained); online runs may switch it on with
//! `reanalyse_steps_per_iteration`. [`ReanalyseCursor`] walks the buffers round robin;
//! [`ReanalyseTargets`] says whether policy targets are refreshed along with the values.

use crate::error::CoreError;
use crate::replay::{Episode, ReplayBuffer};
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state};
use crate::search::{Model, RootResult, SearchArena, SearchConfig, SearchOptions, search};

/// Positions searched per batched search call.
const BATCH: usize = 64;

/// Which stored targets a Reanalyse overwrites (a config setting, defined in
/// [`crate::config`]; re-exported here where it used to live).
pub use crate::config::ReanalyseTargets;

/// How a Reanalyse searches and what it overwrites.
#[derive(Clone, Copy, Debug)]
pub struct ReanalyseOptions {
    /// Root exploration noise or not.
    pub search: SearchOptions,
    /// The targets overwritten.
    pub targets: ReanalyseTargets,
}

/// Scratch space of [`reanalyse_episode`], reused across calls.
#[derive(Default)]
pub struct ReanalyseScratch {
    arena: SearchArena,
    results: Vec<RootResult>,
}

/// Round-robin Reanalyse over a run's buffers (D_WC, then D_RC; oldest stored episode first),
/// with its random stream and scratch space: the state kept between iterations.
pub struct ReanalyseCursor {
    stream: usize,
    episode: usize,
    options: ReanalyseOptions,
    rng: CoreRng,
    scratch: ReanalyseScratch,
}

/// Where a [`ReanalyseCursor`] stands and its random stream, for checkpoints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReanalyseSnapshot {
    /// The buffer it is in (0: D_WC, 1: D_RC).
    pub stream: usize,
    /// The next episode of that buffer.
    pub episode: usize,
    /// Its search stream.
    pub rng: RngState,
}

impl ReanalyseCursor {
    /// The position and stream (see [`ReanalyseSnapshot`]).
    pub fn export_state(&self) -> Result<ReanalyseSnapshot, CoreError> {
        Ok(ReanalyseSnapshot {
            stream: self.stream,
            episode: self.episode,
            rng: rng_state(&self.rng)?,
        })
    }

    /// Continues from a saved position and stream (the options stay as configured).
    pub fn import_state(&mut self, s: ReanalyseSnapshot) -> Result<(), CoreError> {
        if s.stream > 1 {
            return Err(CoreError::Snapshot {
                what: "reanalyse cursor",
                reason: format!("buffer {} (there are two)", s.stream),
            });
        }
        self.stream = s.stream;
        self.episode = s.episode;
        self.rng = rng_from_state(s.rng)?;
        Ok(())
    }

    /// A cursor at the first episode of the first buffer, searching and overwriting targets
    /// as `options` say.
    pub fn new(rng: CoreRng, options: ReanalyseOptions) -> Self {
        Self {
            stream: 0,
            episode: 0,
            options,
            rng,
            scratch: ReanalyseScratch::default(),
        }
    }

    /// Re-searches whole episodes from the cursor on until at least `steps` steps are done
    /// (fewer only when every buffer is empty) and returns the steps done. An episode index
    /// past a buffer's end (episodes evicted or not yet stored) moves on to the other buffer.
    pub fn run<M: Model + ?Sized>(
        &mut self,
        model: &mut M,
        mut buffers: [Option<&mut ReplayBuffer>; 2],
        obs_dim: usize,
        config: &SearchConfig,
        steps: usize,
    ) -> Result<usize, CoreError> {
        let mut done = 0;
        // Buffer switches in a row without finding an episode: three means a whole lap (both
        // buffers from their first episode) found nothing.
        let mut misses = 0;
        while done < steps && misses < 3 {
            let ep = buffers[self.stream]
                .as_mut()
                .and_then(|b| b.episode_mut(self.episode));
            let Some(ep) = ep else {
                self.stream = (self.stream + 1) % 2;
                self.episode = 0;
                misses += 1;
                continue;
            };
            misses = 0;
            reanalyse_episode(
                model,
                ep,
                obs_dim,
                config,
                self.options,
                &mut self.rng,
                &mut self.scratch,
            )?;
            done += ep.len();
            self.episode += 1;
        }
        Ok(done)
    }
}

/// Re-searches every step of `ep` (from its `obs`, the observations the agent acted on) with
/// `model`, and overwrites `root_values` and, with [`ReanalyseTargets::All`], `child_c`,
/// `child_d` and `child_policy` (K children per step, zero padded as the collector stores
/// them). `options.search` says whether the root gets exploration noise (the collector's
/// targets had it; offline retraining searches without).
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
    options: ReanalyseOptions,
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
    let policy = options.targets == ReanalyseTargets::All;
    ep.root_values.clear();
    if policy {
        ep.child_c.clear();
        ep.child_d.clear();
        ep.child_policy.clear();
    }
    for start in (0..t).step_by(BATCH) {
        let n = BATCH.min(t - start);
        search(
            model,
            &ep.obs[start * o..(start + n) * o],
            n,
            config,
            options.search,
            rng,
            &mut scratch.arena,
            &mut scratch.results,
        )?;
        for res in &scratch.results[..n] {
            ep.root_values.push(res.value);
            if !policy {
                continue;
            }
            let m = res.num_children;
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
