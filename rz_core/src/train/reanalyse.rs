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
    /// (fewer only when every buffer is empty), overwrites their targets and returns the steps
    /// done. An episode index past a buffer's end (episodes evicted or not yet stored) moves
    /// on to the other buffer. The same as [`ReanalyseCursor::search_targets`] followed by
    /// [`apply_targets`].
    pub fn run<M: Model + ?Sized>(
        &mut self,
        model: &mut M,
        mut buffers: [Option<&mut ReplayBuffer>; 2],
        obs_dim: usize,
        config: &SearchConfig,
        steps: usize,
    ) -> Result<usize, CoreError> {
        let shared = [buffers[0].as_deref(), buffers[1].as_deref()];
        let refreshed = self.search_targets(model, shared, obs_dim, config, steps)?;
        apply_targets(&mut buffers, refreshed, config.discount)
    }

    /// What [`ReanalyseCursor::run`] searches, without writing it: the buffers are only read,
    /// so a learner may sample them meanwhile (the online run overlaps the two). The targets
    /// come back in search order; [`apply_targets`] writes them while the buffers still hold
    /// the same episodes (no push in between).
    pub fn search_targets<M: Model + ?Sized>(
        &mut self,
        model: &mut M,
        buffers: [Option<&ReplayBuffer>; 2],
        obs_dim: usize,
        config: &SearchConfig,
        steps: usize,
    ) -> Result<Vec<Refreshed>, CoreError> {
        let mut out = Vec::new();
        let mut done = 0;
        // Buffer switches in a row without finding an episode: three means a whole lap (both
        // buffers from their first episode) found nothing.
        let mut misses = 0;
        while done < steps && misses < 3 {
            let Some(ep) = buffers[self.stream].and_then(|b| b.episode(self.episode)) else {
                self.stream = (self.stream + 1) % 2;
                self.episode = 0;
                misses += 1;
                continue;
            };
            misses = 0;
            let targets = episode_targets(
                model,
                ep,
                obs_dim,
                config,
                self.options,
                &mut self.rng,
                &mut self.scratch,
            )?;
            out.push(Refreshed {
                stream: self.stream,
                episode: self.episode,
                targets,
            });
            done += ep.len();
            self.episode += 1;
        }
        Ok(out)
    }
}

/// One episode's searched targets, and where the episode is.
pub struct Refreshed {
    /// The buffer (0: D_WC, 1: D_RC).
    pub stream: usize,
    /// The episode's index in it.
    pub episode: usize,
    /// Its new targets.
    pub targets: EpisodeTargets,
}

/// The targets a Reanalyse writes into one episode (see [`reanalyse_episode`]).
///
/// # Shapes
/// `root_values: [T]`; with policy targets, `children: (child_c [T·K·dc], child_d [T·K·dd],
/// child_policy [T·K])`.
pub struct EpisodeTargets {
    /// Root values, one per step.
    pub root_values: Vec<f32>,
    /// Sampled children and their policy target (`None`: the stored ones are kept).
    pub children: Option<(Vec<f32>, Vec<u32>, Vec<f32>)>,
}

impl EpisodeTargets {
    /// Writes the targets into `ep` (and, for a truncated episode, its Bellman bootstrap).
    pub fn apply(self, ep: &mut Episode, discount: f32) -> Result<(), CoreError> {
        if self.root_values.len() != ep.len() {
            return Err(CoreError::DimensionMismatch {
                what: "reanalysed root values",
                expected: ep.len(),
                got: self.root_values.len(),
            });
        }
        ep.root_values = self.root_values;
        if let Some((c, d, p)) = self.children {
            (ep.child_c, ep.child_d, ep.child_policy) = (c, d, p);
        }
        if !ep.terminated && !ep.is_empty() {
            ep.final_value = bellman_final_value(ep, discount);
        }
        Ok(())
    }
}

/// Writes [`ReanalyseCursor::search_targets`]' targets into the buffers they were searched
/// from and returns the steps written. An episode that is no longer there (the buffers
/// changed in between, a caller's bug) is an error.
pub fn apply_targets(
    buffers: &mut [Option<&mut ReplayBuffer>; 2],
    refreshed: Vec<Refreshed>,
    discount: f32,
) -> Result<usize, CoreError> {
    let mut done = 0;
    for r in refreshed {
        let ep = buffers[r.stream]
            .as_deref_mut()
            .and_then(|b| b.episode_mut(r.episode))
            .ok_or(CoreError::ReanalyseStale {
                stream: r.stream,
                episode: r.episode,
            })?;
        done += ep.len();
        r.targets.apply(ep, discount)?;
    }
    Ok(done)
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
    let targets = episode_targets(model, ep, obs_dim, config, options, rng, scratch)?;
    targets.apply(ep, config.discount)
}

/// The targets [`reanalyse_episode`] writes into `ep`, searched without touching it.
///
/// # Shapes
/// As [`reanalyse_episode`].
pub fn episode_targets<M: Model + ?Sized>(
    model: &mut M,
    ep: &Episode,
    obs_dim: usize,
    config: &SearchConfig,
    options: ReanalyseOptions,
    rng: &mut CoreRng,
    scratch: &mut ReanalyseScratch,
) -> Result<EpisodeTargets, CoreError> {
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
    let mut root_values = Vec::with_capacity(t);
    let mut children = (options.targets == ReanalyseTargets::All).then(|| {
        (
            Vec::with_capacity(t * k * dc),
            Vec::with_capacity(t * k * dd),
            Vec::with_capacity(t * k),
        )
    });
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
            root_values.push(res.value);
            let Some((c, d, p)) = children.as_mut() else {
                continue;
            };
            let m = res.num_children;
            c.extend_from_slice(&res.continuous[..m * dc]);
            c.resize(c.len() + (k - m) * dc, 0.0);
            d.extend_from_slice(&res.discrete[..m * dd]);
            d.resize(d.len() + (k - m) * dd, 0);
            p.extend_from_slice(&res.policy[..m]);
            p.resize(p.len() + (k - m), 0.0);
        }
    }
    Ok(EpisodeTargets {
        root_values,
        children,
    })
}

/// `(v_{T−1} − r_{T−1}) / γ`: the bootstrap value of the observation after the last step
/// implied by the last root value (0 for an empty episode).
pub fn bellman_final_value(ep: &Episode, discount: f32) -> f32 {
    match (ep.root_values.last(), ep.rewards.last()) {
        (Some(&v), Some(&r)) if discount > 0.0 => (v - r) / discount,
        _ => 0.0,
    }
}
