//! Acting in environments with batched search: the self-play collector (exploration noise,
//! temperature sampling, episodes into replay) and greedy evaluation, both optionally under an
//! observation attacker. The agent only ever sees the perturbed observation.

use rand::RngExt;

use crate::defense::{Defender, Defense, DefenseStats};
use crate::env::{BatchStep, EnvState, SavedEnv, VectorEnv};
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
    /// Evaluation defense (its random ball points).
    pub const EVAL_DEFENSE: u64 = 11;
}

/// Picks a child: the search's own pick if it made one (Gumbel root, whose Gumbel noise is
/// the exploration: no temperature), else the most visited one at temperature 0, else
/// ∝ visits^(1/T).
pub fn select_child(res: &RootResult, temperature: f32, rng: &mut CoreRng) -> usize {
    if let Some(chosen) = res.chosen {
        return chosen;
    }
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

/// One environment copy's episode in a collector or evaluator: its attacker, the observation
/// in hand (clean and as the agent sees it) and the episode so far.
struct Slot {
    attacker: Box<dyn Attacker>,
    clean: Vec<f32>,
    seen: Vec<f32>,
    episode: Episode,
    episode_return: f64,
}

impl Slot {
    fn new(attacker: Box<dyn Attacker>) -> Self {
        Self {
            attacker,
            clean: Vec::new(),
            seen: Vec::new(),
            episode: Episode::default(),
            episode_return: 0.0,
        }
    }

    /// Starts an episode at the first observation `first`.
    fn start(&mut self, first: &[f32], attack_rng: &mut CoreRng) {
        self.clean.clear();
        self.clean.extend_from_slice(first);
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
    env: Box<dyn VectorEnv>,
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
    actions: Vec<Action>,
    /// Returns of episodes finished since the last [`Collector::take_returns`].
    returns: Vec<f64>,
    /// Stored rewards are the environment's times this (returns stay unscaled).
    reward_scale: f64,
    /// Clean observations reached since the last [`Collector::take_observations`], when
    /// tracked (`[steps, obs_dim]`).
    observed: Option<Vec<f32>>,
}

impl Collector {
    /// Collects from the copies of `env` (made with purpose [`purpose::COLLECT_ENV`]), copy
    /// i behind the attacker `make_attacker(i)`; the other streams derive from `seed`.
    pub fn new(
        env: Box<dyn VectorEnv>,
        seed: u64,
        k: usize,
        mut make_attacker: impl FnMut(usize) -> Box<dyn Attacker>,
    ) -> Self {
        let mut attack_rng = stream(seed, purpose::COLLECT_ATTACK, 0);
        let (n, d) = (env.num_envs(), env.observation_dim());
        let mut slots: Vec<Slot> = (0..n).map(|i| Slot::new(make_attacker(i))).collect();
        for (i, s) in slots.iter_mut().enumerate() {
            s.start(BatchStep::row(env.observations(), i, d), &mut attack_rng);
        }
        let record_clean = slots.iter().any(|s| s.attacker.eps().get() > 0.0);
        Self {
            space: env.action_space().clone(),
            obs_dim: d,
            env,
            k,
            record_clean,
            slots,
            search_rng: stream(seed, purpose::COLLECT_SEARCH, 0),
            select_rng: stream(seed, purpose::COLLECT_SELECT, 0),
            attack_rng,
            arena: SearchArena::default(),
            results: Vec::new(),
            batch_obs: Vec::new(),
            actions: Vec::new(),
            returns: Vec::new(),
            reward_scale: 1.0,
            observed: None,
        }
    }

    /// Stores rewards multiplied by `scale` (the value and reward targets' units; default 1,
    /// see `TrainConfig::reward_scale`). Returns are reported unscaled.
    pub fn set_reward_scale(&mut self, scale: f64) {
        self.reward_scale = scale;
    }

    /// Keeps (or stops keeping) the clean observations reached, for a running normaliser.
    pub fn track_observations(&mut self, on: bool) {
        self.observed = on.then(Vec::new);
    }

    /// The clean observations reached since the last call (`[steps, obs_dim]`; empty when not
    /// tracked).
    pub fn take_observations(&mut self) -> Vec<f32> {
        self.observed
            .as_mut()
            .map(std::mem::take)
            .unwrap_or_default()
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

    /// Whether [`Collector::export_state`] can save the episodes in progress (not when a
    /// gymnasium worker hosts the environments: a resumed run restarts them).
    pub fn can_snapshot(&self) -> bool {
        self.env.saves_state()
    }

    /// The state a checkpoint needs to continue exactly (see [`CollectorSnapshot`]).
    pub fn export_state(&self) -> Result<CollectorSnapshot, CoreError> {
        let envs = self.env.export_state().ok_or_else(|| CoreError::Snapshot {
            what: "collector environment",
            reason: format!("{} cannot save its state", self.env.name()),
        })?;
        let slots = self
            .slots
            .iter()
            .zip(envs)
            .map(|(s, e)| SlotSnapshot {
                env: e.env,
                env_rng: e.rng,
                clean: s.clean.clone(),
                seen: s.seen.clone(),
                episode: s.episode.clone(),
                episode_return: s.episode_return,
            })
            .collect();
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
        let mut envs = Vec::with_capacity(s.slots.len());
        let mut clean = Vec::with_capacity(s.slots.len() * o);
        for (slot, saved) in self.slots.iter_mut().zip(s.slots) {
            crate::error::check_vector("saved clean observation", &saved.clean, o)?;
            crate::error::check_vector("saved seen observation", &saved.seen, o)?;
            saved.episode.check_shapes(o, k, dc, dd)?;
            clean.extend_from_slice(&saved.clean);
            envs.push(SavedEnv {
                env: saved.env,
                rng: saved.env_rng,
            });
            slot.clean = saved.clean;
            slot.seen = saved.seen;
            slot.episode = saved.episode;
            slot.episode_return = saved.episode_return;
        }
        self.env.import_state(&envs, &clean)?;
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
        let o = self.obs_dim;
        let shape = ChildShape {
            k: self.k,
            dc: self.space.continuous_dim(),
            dd: self.space.discrete_dim(),
        };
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
            self.actions.clear();
            for (slot, res) in self.slots.iter_mut().zip(&self.results) {
                let c = select_child(res, temperature, &mut self.select_rng);
                let action = child_action(res, c, &self.space);
                slot.record_decision(res, &action, self.record_clean, shape);
                self.actions.push(action);
            }
            let step = self.env.step(&self.actions)?;
            if let Some(seen) = self.observed.as_mut() {
                seen.extend_from_slice(&step.obs);
            }
            for (i, slot) in self.slots.iter_mut().enumerate() {
                slot.episode
                    .rewards
                    .push((step.reward[i] * self.reward_scale) as f32);
                slot.episode_return += step.reward[i];
                taken += 1;
                if !step.done(i) {
                    slot.clean.copy_from_slice(BatchStep::row(&step.obs, i, o));
                    slot.attacker
                        .perturb(&slot.clean, &mut slot.seen, &mut self.attack_rng);
                    continue;
                }
                // The finished episode's last observation, as the agent would have seen it:
                // a truncated episode's value target bootstraps from it.
                slot.clean
                    .copy_from_slice(BatchStep::row(&step.final_obs, i, o));
                slot.attacker
                    .perturb(&slot.clean, &mut slot.seen, &mut self.attack_rng);
                let mut finished = std::mem::take(&mut slot.episode);
                finished.terminated = step.terminated[i];
                if !finished.terminated {
                    let mut inf = crate::search::Inference::default();
                    model.initial(&slot.seen, 1, &mut inf)?;
                    finished.final_value = inf.value[0];
                }
                debug_assert_eq!(finished.obs.len(), finished.len() * o);
                self.returns.push(slot.episode_return);
                done.push(finished);
                slot.start(BatchStep::row(&step.obs, i, o), &mut self.attack_rng);
            }
        }
        Ok(done)
    }
}

/// K children and the action widths an episode's search statistics are padded to.
#[derive(Clone, Copy)]
struct ChildShape {
    k: usize,
    dc: usize,
    dd: usize,
}

impl Slot {
    /// Appends one decision (observation, action, search statistics) to the episode; the
    /// reward follows when the environment has stepped. Children beyond the root's are padded
    /// to K.
    fn record_decision(
        &mut self,
        res: &RootResult,
        action: &Action,
        record_clean: bool,
        s: ChildShape,
    ) {
        let ep = &mut self.episode;
        ep.obs.extend_from_slice(&self.seen);
        if record_clean {
            ep.clean_obs
                .get_or_insert_with(Vec::new)
                .extend_from_slice(&self.clean);
        }
        ep.act_c.extend_from_slice(&action.continuous);
        ep.act_d.extend_from_slice(&action.discrete);
        ep.root_values.push(res.value);
        let m = res.num_children;
        ep.child_c.extend_from_slice(&res.continuous[..m * s.dc]);
        ep.child_c.resize(ep.child_c.len() + (s.k - m) * s.dc, 0.0);
        ep.child_d.extend_from_slice(&res.discrete[..m * s.dd]);
        ep.child_d.resize(ep.child_d.len() + (s.k - m) * s.dd, 0);
        ep.child_policy.extend_from_slice(&res.policy);
        ep.child_policy
            .resize(ep.child_policy.len() + (s.k - m), 0.0);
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
    /// What the defense did (`None`: the agent played undefended).
    pub defense: Option<DefenseStats>,
}

/// Plays `episodes` greedy episodes (most-visited action, no exploration noise), all in one
/// batched search, each environment behind its own attacker. Deterministic given `seed`.
pub fn evaluate<M: Model + ?Sized>(
    model: &mut M,
    env: &mut dyn VectorEnv,
    episodes: usize,
    seed: u64,
    config: &SearchConfig,
    make_attacker: impl FnMut(usize) -> Box<dyn Attacker>,
) -> Result<EvalOutcome, CoreError> {
    evaluate_observed(
        model,
        env,
        episodes,
        seed,
        config,
        &Defense::NONE,
        make_attacker,
        |_| {},
    )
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
    /// The child played (the most visited, unless a defense chose another).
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
///
/// Copy j of `env` plays episode j first; when it finishes, the next unplayed episode starts
/// on it (its first observation is the copy's autoreset one). With at least `episodes` copies
/// (what [`crate::env::NativeEnvs`] is asked for) every episode has its own copy and reset
/// stream. Copies without an episode step with a neutral action whose outcome is discarded.
///
/// With `defense`, the search runs on the filter's estimate of each observation
/// ([`crate::filter`]) and each step's child is the ball defense's pick among the searched
/// ones ([`crate::defense::BallDefense::choose`]; its counts come back in
/// [`EvalOutcome::defense`]) instead of the most visited.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_observed<M: Model + ?Sized>(
    model: &mut M,
    env: &mut dyn VectorEnv,
    episodes: usize,
    seed: u64,
    config: &SearchConfig,
    defense: &Defense,
    mut make_attacker: impl FnMut(usize) -> Box<dyn Attacker>,
    mut observer: impl FnMut(&EvalStep),
) -> Result<EvalOutcome, CoreError> {
    let mut search_rng = stream(seed, purpose::EVAL_SEARCH, 0);
    let space = model.action_space().clone();
    let rng = stream(seed, purpose::EVAL_DEFENSE, 0);
    let mut defender = Defender::new(defense, env.num_envs(), space.encoding_dim(), rng);
    let idle = Action {
        continuous: vec![0.0; space.continuous_dim()],
        discrete: vec![0; space.discrete_dim()],
    };
    let mut run = EvalRun::start(env, episodes, seed, &mut make_attacker);
    let (mut arena, mut results, mut batch) = (SearchArena::default(), Vec::new(), Vec::new());
    let mut actions = vec![idle.clone(); run.slots.len()];
    let options = SearchOptions {
        add_exploration_noise: false,
    };
    while run.slots.iter().any(Option::is_some) {
        let active = run.active();
        let n = active.len();
        batch.clear();
        for &j in &active {
            if let Some((e, s)) = &run.slots[j] {
                defender.observe(j, *e as u64, &s.seen, &mut batch);
            }
        }
        let (rng, arena) = (&mut search_rng, &mut arena);
        search(model, &batch, n, config, options, rng, arena, &mut results)?;
        let choice = defender.choose(model, &batch, n, &results, config.discount)?;
        actions.fill(idle.clone());
        for (r, &j) in active.iter().enumerate() {
            actions[j] = child_action(&results[r], choice[r], &space);
        }
        for &j in &active {
            defender.played(j, &actions[j], &space);
        }
        let step = env.step(&actions)?;
        for (r, &j) in active.iter().enumerate() {
            let res = Some((&results[r], defender.choice()[r]));
            run.advance(j, step, res, &actions[j], &mut make_attacker, &mut observer);
        }
    }
    Ok(EvalOutcome {
        returns: run.returns,
        max_linf: run.max_linf,
        steps: run.steps,
        defense: defender.stats(),
    })
}

/// [`evaluate`] of an agent that acts without a search (the model-free baselines,
/// [`crate::atla::PolicyAgent`]): `act` maps the observations of the copies still playing
/// (`n × obs_dim`, as perturbed by their episode's attacker) to one action each. Episodes,
/// attackers and their random streams are handed out exactly as for a searching agent.
pub fn evaluate_acting(
    mut act: impl FnMut(&[f32], usize) -> Result<Vec<Action>, CoreError>,
    env: &mut dyn VectorEnv,
    episodes: usize,
    seed: u64,
    mut make_attacker: impl FnMut(usize) -> Box<dyn Attacker>,
) -> Result<EvalOutcome, CoreError> {
    let space = env.action_space().clone();
    let idle = Action {
        continuous: vec![0.0; space.continuous_dim()],
        discrete: vec![0; space.discrete_dim()],
    };
    let mut run = EvalRun::start(env, episodes, seed, &mut make_attacker);
    let (mut batch, mut actions) = (Vec::new(), vec![idle.clone(); run.slots.len()]);
    while run.slots.iter().any(Option::is_some) {
        let active = run.active();
        batch.clear();
        for &j in &active {
            if let Some((_, s)) = &run.slots[j] {
                batch.extend_from_slice(&s.seen);
            }
        }
        let chosen = act(&batch, active.len())?;
        if chosen.len() != active.len() {
            return Err(CoreError::DimensionMismatch {
                what: "actions of the acting agent",
                expected: active.len(),
                got: chosen.len(),
            });
        }
        actions.fill(idle.clone());
        for (a, &j) in chosen.into_iter().zip(&active) {
            actions[j] = a;
        }
        let step = env.step(&actions)?;
        for &j in &active {
            run.advance(j, step, None, &actions[j], &mut make_attacker, &mut |_| {});
        }
    }
    Ok(EvalOutcome {
        returns: run.returns,
        max_linf: run.max_linf,
        steps: run.steps,
        defense: None,
    })
}

/// The episodes of an evaluation on the copies of a [`VectorEnv`]: which episode each copy
/// plays (none once all are handed out), and what was measured so far.
struct EvalRun {
    slots: Vec<Option<(usize, Slot)>>,
    next: usize,
    returns: Vec<f64>,
    step_index: Vec<u32>,
    max_linf: f32,
    steps: u64,
    attack_rng: CoreRng,
    obs_dim: usize,
}

impl EvalRun {
    /// Copy j starts episode j (for j < `episodes`) at its first observation.
    fn start(
        env: &dyn VectorEnv,
        episodes: usize,
        seed: u64,
        make_attacker: &mut impl FnMut(usize) -> Box<dyn Attacker>,
    ) -> Self {
        let (n, d) = (env.num_envs(), env.observation_dim());
        let mut run = Self {
            slots: Vec::with_capacity(n),
            next: n.min(episodes),
            returns: vec![0.0; episodes],
            step_index: vec![0; episodes],
            max_linf: 0.0,
            steps: 0,
            attack_rng: stream(seed, purpose::EVAL_ATTACK, 0),
            obs_dim: d,
        };
        for j in 0..n {
            let slot = (j < episodes).then(|| {
                let mut s = Slot::new(make_attacker(j));
                s.start(
                    BatchStep::row(env.observations(), j, d),
                    &mut run.attack_rng,
                );
                run.max_linf = run.max_linf.max(linf(&s.clean, &s.seen));
                (j, s)
            });
            run.slots.push(slot);
        }
        run
    }

    /// The copies playing an episode.
    fn active(&self) -> Vec<usize> {
        (0..self.slots.len())
            .filter(|&j| self.slots[j].is_some())
            .collect()
    }

    /// Books copy j's step (search result `res`, action played `action`): reports it to the
    /// observer, then goes on with the episode, starts the next unplayed one on the copy, or
    /// retires the copy.
    fn advance(
        &mut self,
        j: usize,
        step: &BatchStep,
        searched: Option<(&RootResult, usize)>,
        action: &Action,
        make_attacker: &mut impl FnMut(usize) -> Box<dyn Attacker>,
        observer: &mut impl FnMut(&EvalStep),
    ) {
        let Some((episode, slot)) = self.slots[j].as_mut() else {
            return;
        };
        let e = *episode;
        self.steps += 1;
        self.returns[e] += step.reward[j];
        if let Some((res, chosen)) = searched {
            observer(&EvalStep {
                episode: e,
                step: self.step_index[e],
                clean: &slot.clean,
                seen: &slot.seen,
                root: res,
                chosen,
                action,
                reward: step.reward[j],
                terminated: step.terminated[j],
                truncated: step.truncated[j],
                episode_return: self.returns[e],
            });
        }
        self.step_index[e] += 1;
        let obs = BatchStep::row(&step.obs, j, self.obs_dim);
        if !step.done(j) {
            slot.clean.copy_from_slice(obs);
            slot.attacker
                .perturb(&slot.clean, &mut slot.seen, &mut self.attack_rng);
        } else if self.next < self.returns.len() {
            *slot = Slot::new(make_attacker(self.next));
            slot.start(obs, &mut self.attack_rng);
            *episode = self.next;
            self.next += 1;
        } else {
            self.slots[j] = None;
            return;
        }
        self.max_linf = self.max_linf.max(linf(&slot.clean, &slot.seen));
    }
}

fn linf(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}
