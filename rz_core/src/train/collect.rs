//! Acting in environments with batched search: the self-play collector (exploration noise,
//! temperature sampling, episodes into replay) and greedy evaluation, both optionally under an
//! observation attacker. The agent only ever sees the perturbed observation.

use rand::RngExt;

use crate::env::{EnvKind, EnvState, Environment};
use crate::error::CoreError;
use crate::perturb::Attacker;
use crate::replay::Episode;
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state, stream};
use crate::search::{Model, RootResult, SearchArena, SearchConfig, SearchOptions, search};
use crate::space::{Action, ActionSpace};

/// Purpose labels of the random streams (see [`crate::rng::stream`]).
pub mod purpose {
    /// Collector environment resets.
    pub const COLLECT_ENV: u64 = 1;
    /// Collector search.
    pub const COLLECT_SEARCH: u64 = 2;
    /// Collector action choice.
    pub const COLLECT_SELECT: u64 = 3;
    /// Collector attacker.
    pub const COLLECT_ATTACK: u64 = 4;
    /// Learner replay sampling.
    pub const LEARNER: u64 = 5;
    /// Network initialisation.
    pub const INIT: u64 = 6;
    /// Evaluation environment resets.
    pub const EVAL_ENV: u64 = 7;
    /// Evaluation search.
    pub const EVAL_SEARCH: u64 = 8;
    /// Evaluation attacker.
    pub const EVAL_ATTACK: u64 = 9;
    /// Reanalyse search (offline retraining).
    pub const REANALYSE: u64 = 10;
}

/// Picks a child: the most visited one at temperature 0, else ∝ visits^(1/T).
pub fn select_child(res: &RootResult, temperature: f32, rng: &mut CoreRng) -> usize {
    if temperature <= 0.0 {
        return res.most_visited();
    }
    let inv = 1.0 / temperature;
    let weights: Vec<f32> = res.visits.iter().map(|&v| (v as f32).powf(inv)).collect();
    let total: f32 = weights.iter().sum();
    if total <= 0.0 {
        return res.most_visited();
    }
    let mut u = rng.random::<f32>() * total;
    for (i, w) in weights.iter().enumerate() {
        u -= w;
        if u <= 0.0 {
            return i;
        }
    }
    res.num_children - 1
}

/// The action of child `i` of a root result (defined in [`crate::search`]; re-exported here
/// where it used to live).
pub use crate::search::child_action;

/// One environment slot of a collector or evaluator.
struct Slot {
    env: Box<dyn Environment>,
    attacker: Box<dyn Attacker>,
    env_rng: CoreRng,
    clean: Vec<f32>,
    seen: Vec<f32>,
    episode: Episode,
    episode_return: f64,
}

impl Slot {
    fn start(&mut self, attack_rng: &mut CoreRng) {
        self.clean = self.env.reset(&mut self.env_rng);
        self.attacker.reset();
        self.seen.resize(self.clean.len(), 0.0);
        self.attacker
            .perturb(&self.clean, &mut self.seen, attack_rng);
        self.episode = Episode::default();
        self.episode_return = 0.0;
    }
}

/// One collector environment slot's state between two collections: the environment, its
/// reset stream, the observation in hand (clean and as the agent sees it) and the episode in
/// progress with its return.
#[derive(Clone, Debug, PartialEq)]
pub struct SlotSnapshot {
    /// The environment's dynamic state.
    pub env: EnvState,
    /// Its reset stream.
    pub env_rng: RngState,
    /// The current clean observation, `obs_dim`.
    pub clean: Vec<f32>,
    /// The current observation as the agent sees it (perturbed under attack), `obs_dim`.
    pub seen: Vec<f32>,
    /// The episode in progress (the steps taken so far).
    pub episode: Episode,
    /// Its undiscounted return so far.
    pub episode_return: f64,
}

/// A [`Collector`]'s state between two collections (its attackers are stateless between
/// steps; the trainer rebuilds them).
#[derive(Clone, Debug, PartialEq)]
pub struct CollectorSnapshot {
    /// One per environment, in order.
    pub slots: Vec<SlotSnapshot>,
    /// The search stream.
    pub search_rng: RngState,
    /// The action-choice stream.
    pub select_rng: RngState,
    /// The attackers' stream.
    pub attack_rng: RngState,
    /// Whether clean observations are stored with the episodes.
    pub record_clean: bool,
    /// Returns of finished episodes not yet taken.
    pub returns: Vec<f64>,
}

/// Self-play with N environments and one batched search per step.
pub struct Collector {
    slots: Vec<Slot>,
    space: ActionSpace,
    obs_dim: usize,
    k: usize,
    record_clean: bool,
    search_rng: CoreRng,
    select_rng: CoreRng,
    attack_rng: CoreRng,
    arena: SearchArena,
    results: Vec<RootResult>,
    batch_obs: Vec<f32>,
    /// Returns of episodes finished since the last [`Collector::take_returns`].
    returns: Vec<f64>,
}

impl Collector {
    /// `num_envs` environments of `env`, each behind the attacker `make_attacker(i)` builds.
    pub fn new(
        env: EnvKind,
        num_envs: usize,
        seed: u64,
        k: usize,
        mut make_attacker: impl FnMut(usize) -> Box<dyn Attacker>,
    ) -> Self {
        let mut attack_rng = stream(seed, purpose::COLLECT_ATTACK, 0);
        let mut slots: Vec<Slot> = (0..num_envs)
            .map(|i| Slot {
                env: env.make(),
                attacker: make_attacker(i),
                env_rng: stream(seed, purpose::COLLECT_ENV, i as u64),
                clean: Vec::new(),
                seen: Vec::new(),
                episode: Episode::default(),
                episode_return: 0.0,
            })
            .collect();
        for s in &mut slots {
            s.start(&mut attack_rng);
        }
        let record_clean = slots.iter().any(|s| s.attacker.eps().get() > 0.0);
        let probe = env.make();
        Self {
            space: probe.action_space(),
            obs_dim: probe.observation_dim(),
            k,
            record_clean,
            slots,
            search_rng: stream(seed, purpose::COLLECT_SEARCH, 0),
            select_rng: stream(seed, purpose::COLLECT_SELECT, 0),
            attack_rng,
            arena: SearchArena::default(),
            results: Vec::new(),
            batch_obs: Vec::new(),
            returns: Vec::new(),
        }
    }

    /// Replaces every environment's attacker with `make(i)`. Episodes in progress go on; their
    /// next observations are perturbed by the new attacker.
    pub fn set_attackers(&mut self, mut make: impl FnMut(usize) -> Box<dyn Attacker>) {
        for (i, slot) in self.slots.iter_mut().enumerate() {
            slot.attacker = make(i);
        }
        self.record_clean |= self.slots.iter().any(|s| s.attacker.eps().get() > 0.0);
    }

    /// Returns of the episodes finished since the last call.
    pub fn take_returns(&mut self) -> Vec<f64> {
        std::mem::take(&mut self.returns)
    }

    /// The state a checkpoint needs to continue exactly (see [`CollectorSnapshot`]).
    pub fn export_state(&self) -> Result<CollectorSnapshot, CoreError> {
        let slots = self
            .slots
            .iter()
            .map(|s| {
                Ok(SlotSnapshot {
                    env: s.env.export_state().ok_or(CoreError::Snapshot {
                        what: "collector environment",
                        reason: "this environment cannot save its state".into(),
                    })?,
                    env_rng: rng_state(&s.env_rng)?,
                    clean: s.clean.clone(),
                    seen: s.seen.clone(),
                    episode: s.episode.clone(),
                    episode_return: s.episode_return,
                })
            })
            .collect::<Result<_, CoreError>>()?;
        Ok(CollectorSnapshot {
            slots,
            search_rng: rng_state(&self.search_rng)?,
            select_rng: rng_state(&self.select_rng)?,
            attack_rng: rng_state(&self.attack_rng)?,
            record_clean: self.record_clean,
            returns: self.returns.clone(),
        })
    }

    /// Continues from `s` (taken from a collector of the same environment, number of
    /// environments and K; the attackers stay as they are).
    pub fn import_state(&mut self, s: CollectorSnapshot) -> Result<(), CoreError> {
        if s.slots.len() != self.slots.len() {
            return Err(CoreError::DimensionMismatch {
                what: "collector environments in the saved state",
                expected: self.slots.len(),
                got: s.slots.len(),
            });
        }
        let (o, k) = (self.obs_dim, self.k);
        let (dc, dd) = (self.space.continuous_dim(), self.space.discrete_dim());
        for (slot, saved) in self.slots.iter_mut().zip(s.slots) {
            crate::error::check_vector("saved clean observation", &saved.clean, o)?;
            crate::error::check_vector("saved seen observation", &saved.seen, o)?;
            saved.episode.check_shapes(o, k, dc, dd)?;
            slot.env.import_state(&saved.env)?;
            slot.env_rng = rng_from_state(saved.env_rng)?;
            slot.clean = saved.clean;
            slot.seen = saved.seen;
            slot.episode = saved.episode;
            slot.episode_return = saved.episode_return;
        }
        self.search_rng = rng_from_state(s.search_rng)?;
        self.select_rng = rng_from_state(s.select_rng)?;
        self.attack_rng = rng_from_state(s.attack_rng)?;
        self.record_clean = s.record_clean;
        self.returns = s.returns;
        Ok(())
    }

    /// Runs batched search + one step in every environment until at least `steps` environment
    /// steps were taken; returns the episodes that finished.
    pub fn collect<M: Model + ?Sized>(
        &mut self,
        model: &mut M,
        config: &SearchConfig,
        steps: usize,
        temperature: f32,
    ) -> Result<Vec<Episode>, CoreError> {
        let mut done = Vec::new();
        let mut taken = 0;
        let (o, k) = (self.obs_dim, self.k);
        let (dc, dd) = (self.space.continuous_dim(), self.space.discrete_dim());
        while taken < steps {
            self.batch_obs.clear();
            for s in &self.slots {
                self.batch_obs.extend_from_slice(&s.seen);
            }
            let n = self.slots.len();
            search(
                model,
                &self.batch_obs,
                n,
                config,
                SearchOptions {
                    add_exploration_noise: true,
                },
                &mut self.search_rng,
                &mut self.arena,
                &mut self.results,
            )?;
            for (i, slot) in self.slots.iter_mut().enumerate() {
                let res = &self.results[i];
                let c = select_child(res, temperature, &mut self.select_rng);
                let action = child_action(res, c, &self.space);
                let step = slot.env.step(&action)?;
                let ep = &mut slot.episode;
                ep.obs.extend_from_slice(&slot.seen);
                if self.record_clean {
                    ep.clean_obs
                        .get_or_insert_with(Vec::new)
                        .extend_from_slice(&slot.clean);
                }
                ep.act_c.extend_from_slice(&action.continuous);
                ep.act_d.extend_from_slice(&action.discrete);
                ep.rewards.push(step.reward as f32);
                ep.root_values.push(res.value);
                let m = res.num_children;
                ep.child_c.extend_from_slice(&res.continuous[..m * dc]);
                ep.child_c.resize(ep.child_c.len() + (k - m) * dc, 0.0);
                ep.child_d.extend_from_slice(&res.discrete[..m * dd]);
                ep.child_d.resize(ep.child_d.len() + (k - m) * dd, 0);
                ep.child_policy.extend_from_slice(&res.policy);
                ep.child_policy.resize(ep.child_policy.len() + (k - m), 0.0);
                slot.episode_return += step.reward;
                taken += 1;
                slot.clean = step.obs;
                slot.attacker
                    .perturb(&slot.clean, &mut slot.seen, &mut self.attack_rng);
                if step.terminated || step.truncated {
                    let mut finished = std::mem::take(&mut slot.episode);
                    finished.terminated = step.terminated;
                    if !step.terminated {
                        let mut inf = crate::search::Inference::default();
                        model.initial(&slot.seen, 1, &mut inf)?;
                        finished.final_value = inf.value[0];
                    }
                    debug_assert_eq!(finished.obs.len(), finished.len() * o);
                    self.returns.push(slot.episode_return);
                    done.push(finished);
                    slot.start(&mut self.attack_rng);
                }
            }
        }
        Ok(done)
    }
}

/// What an evaluation measured.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalOutcome {
    /// Undiscounted return of each episode, in episode order.
    pub returns: Vec<f64>,
    /// Largest ‖õ − o‖∞ applied in any step.
    pub max_linf: f32,
    /// Environment steps taken.
    pub steps: u64,
}

/// Plays `episodes` greedy episodes (most-visited action, no exploration noise), all in one
/// batched search, each environment behind its own attacker. Deterministic given `seed`.
pub fn evaluate<M: Model + ?Sized>(
    model: &mut M,
    env: EnvKind,
    episodes: usize,
    seed: u64,
    config: &SearchConfig,
    make_attacker: impl FnMut(usize) -> Box<dyn Attacker>,
) -> Result<EvalOutcome, CoreError> {
    evaluate_observed(model, env, episodes, seed, config, make_attacker, |_| {})
}

/// One step of an evaluation, as [`evaluate_observed`]'s observer sees it.
pub struct EvalStep<'a> {
    /// Episode index (0-based, in episode order).
    pub episode: usize,
    /// Step index inside the episode (0 right after reset).
    pub step: u32,
    /// The clean observation.
    pub clean: &'a [f32],
    /// The observation the agent searched from (perturbed under attack).
    pub seen: &'a [f32],
    /// The search result at this observation.
    pub root: &'a RootResult,
    /// The child played (most visited).
    pub chosen: usize,
    /// The action played (continuous part normalised to [-1, 1]).
    pub action: &'a Action,
    /// Reward of the step.
    pub reward: f64,
    /// The step entered a terminal state.
    pub terminated: bool,
    /// The step hit the time limit.
    pub truncated: bool,
    /// Undiscounted return so far, this reward included.
    pub episode_return: f64,
}

/// [`evaluate`] with an observer called after every step (for recording episodes); the
/// observer sees the steps of the batched episodes interleaved, each with its episode index.
pub fn evaluate_observed<M: Model + ?Sized>(
    model: &mut M,
    env: EnvKind,
    episodes: usize,
    seed: u64,
    config: &SearchConfig,
    mut make_attacker: impl FnMut(usize) -> Box<dyn Attacker>,
    mut observer: impl FnMut(&EvalStep),
) -> Result<EvalOutcome, CoreError> {
    let mut attack_rng = stream(seed, purpose::EVAL_ATTACK, 0);
    let mut search_rng = stream(seed, purpose::EVAL_SEARCH, 0);
    let mut slots: Vec<Slot> = (0..episodes)
        .map(|i| Slot {
            env: env.make(),
            attacker: make_attacker(i),
            env_rng: stream(seed, purpose::EVAL_ENV, i as u64),
            clean: Vec::new(),
            seen: Vec::new(),
            episode: Episode::default(),
            episode_return: 0.0,
        })
        .collect();
    let mut max_linf = 0.0f32;
    for s in &mut slots {
        s.start(&mut attack_rng);
        max_linf = max_linf.max(linf(&s.clean, &s.seen));
    }
    let space = model.action_space().clone();
    let mut active: Vec<usize> = (0..episodes).collect();
    let mut returns = vec![0.0; episodes];
    let mut step_index = vec![0u32; episodes];
    let mut arena = SearchArena::default();
    let mut results = Vec::new();
    let mut batch = Vec::new();
    let mut steps = 0;
    while !active.is_empty() {
        batch.clear();
        for &i in &active {
            batch.extend_from_slice(&slots[i].seen);
        }
        search(
            model,
            &batch,
            active.len(),
            config,
            SearchOptions {
                add_exploration_noise: false,
            },
            &mut search_rng,
            &mut arena,
            &mut results,
        )?;
        let mut still = Vec::with_capacity(active.len());
        for (j, &i) in active.iter().enumerate() {
            let res = &results[j];
            let action = child_action(res, res.most_visited(), &space);
            let slot = &mut slots[i];
            let step = slot.env.step(&action)?;
            steps += 1;
            returns[i] += step.reward;
            observer(&EvalStep {
                episode: i,
                step: step_index[i],
                clean: &slot.clean,
                seen: &slot.seen,
                root: res,
                chosen: res.most_visited(),
                action: &action,
                reward: step.reward,
                terminated: step.terminated,
                truncated: step.truncated,
                episode_return: returns[i],
            });
            step_index[i] += 1;
            if step.terminated || step.truncated {
                continue;
            }
            slot.clean = step.obs;
            slot.attacker
                .perturb(&slot.clean, &mut slot.seen, &mut attack_rng);
            max_linf = max_linf.max(linf(&slot.clean, &slot.seen));
            still.push(i);
        }
        active = still;
    }
    Ok(EvalOutcome {
        returns,
        max_linf,
        steps,
    })
}

fn linf(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}
