//! The search worker: a thread that owns the network and the search arena and answers one
//! observation at a time, so the node's deadline is real (the async side stops waiting and
//! publishes the fallback while the search finishes in the background).
//!
//! A filter defense on the thread must see the episode as it happened: every observation the
//! node answered and every action it published. The node books what the search did not
//! decide ([`SearchWorker::book_observation`] for an observation answered without a search,
//! [`SearchWorker::book_published`] for a fallback published instead of the searched
//! action); these queue behind the running search, so the filter takes them in order.

use std::sync::mpsc;
use std::thread;
use std::time::Instant;

use rz_core::defense::{Defender, Defense};
use rz_core::net::infer::BurnModel;
use rz_core::rng::{CoreRng, stream};
use rz_core::search::{
    Model, RootResult, SearchArena, SearchConfig, SearchOptions, search_anytime,
};
use rz_core::space::{Action, ActionSpace};
use tokio::sync::oneshot;

use crate::fallback::EnvAction;

/// What one search produced.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The most visited child, in env units.
    pub action: EnvAction,
    /// The root result (children normalised, visit policy, value).
    pub root: RootResult,
    /// Time spent in the search call.
    pub search_ms: f32,
    /// Simulations done (fewer than configured when the search stopped at its deadline).
    pub simulations: u32,
    /// The defense acted on another child than the search recommended.
    pub overridden: bool,
    /// The filter's estimate that was searched (`None` without a filter: the observation).
    pub filtered: Option<Vec<f32>>,
}

/// What the thread is asked: a search, or a booking for the filter.
enum Msg {
    Search(Job),
    /// An observation the node answered without a search (the worker was busy).
    Observed {
        obs: Vec<f32>,
        episode: u64,
        first: bool,
    },
    /// The action the node published for the last observation, when not the searched one.
    Published(Action),
    /// The action the node published for an observation it refused (the gate): the filter
    /// coasts through the step.
    Refused(Action),
}

/// One search request.
struct Job {
    obs: Vec<f32>,
    /// The observation's episode (a filter restarts when it changes).
    episode: u64,
    /// The observation is an episode's first (step 0): a filter restarts there too.
    first: bool,
    reply: oneshot::Sender<Result<Outcome, String>>,
    /// Anytime search: stop simulating at this instant (at least one simulation is done).
    stop_at: Option<Instant>,
}

/// A root result the node may act on: a finite value and visit policy (an observation the
/// network never saw in training can drive them to NaN; that is a search error, answered
/// with the fallback, never published).
fn usable(root: RootResult) -> Result<RootResult, String> {
    if !root.value.is_finite() || root.policy.iter().any(|p| !p.is_finite()) {
        return Err(format!(
            "non-finite search result (root value {}): fallback",
            root.value
        ));
    }
    Ok(root)
}

/// What the worker thread keeps between jobs.
struct WorkerState {
    rng: CoreRng,
    arena: SearchArena,
    out: Vec<RootResult>,
    defender: Defender,
    /// A filter is on ([`Outcome::filtered`] is filled).
    filtering: bool,
    /// What the search ran on (the filter's estimate, or the observation).
    obs: Vec<f32>,
}

impl WorkerState {
    /// Searches one observation (until its stop instant) and picks the child to act on.
    fn answer(
        &mut self,
        model: &mut BurnModel,
        config: &SearchConfig,
        job: &Job,
    ) -> Result<Outcome, String> {
        let t = Instant::now();
        let options = SearchOptions {
            add_exploration_noise: false,
        };
        let mut stop = |_: u32| job.stop_at.is_some_and(|at| Instant::now() >= at);
        self.receive(&job.obs, job.episode, job.first);
        let done = search_anytime(
            model,
            &self.obs,
            1,
            config,
            options,
            &mut self.rng,
            &mut self.arena,
            &mut self.out,
            &mut stop,
        )
        .map_err(|e| e.to_string())?;
        let root = usable(self.out.first().cloned().ok_or("no root")?)?;
        let i = (self.defender)
            .choose(model, &self.obs, 1, &self.out, config.discount)
            .map_err(|e| format!("defense: {e}"))?[0];
        let space = model.action_space();
        let chosen = rz_core::search::child_action(&root, i, space);
        // What the filter predicts from: the searched action, unless the node books the
        // fallback it published instead (`Msg::Published`, queued behind this job).
        self.defender.played(0, &chosen, space);
        let (cont, disc) = (&chosen.continuous[..], &chosen.discrete[..]);
        let action = EnvAction::from_normalised(space, cont, disc);
        Ok(Outcome {
            action,
            overridden: i != root.recommended(),
            root,
            search_ms: t.elapsed().as_secs_f32() * 1e3,
            simulations: done,
            filtered: self.filtering.then(|| self.obs.clone()),
        })
    }

    /// Hands the defender an observation of `episode` (`first`: its step 0); `self.obs`
    /// becomes what it acts on.
    fn receive(&mut self, obs: &[f32], episode: u64, first: bool) {
        if first {
            self.defender.restart(0);
        }
        self.obs.clear();
        self.defender.observe(0, episode, obs, &mut self.obs);
    }
}

/// Handle to the worker thread; dropping it ends the thread after its current job.
pub struct SearchWorker {
    tx: Option<mpsc::Sender<Msg>>,
    handle: Option<thread::JoinHandle<()>>,
    space: ActionSpace,
    /// A filter is on: the bookings matter (without one they are not sent).
    filtering: bool,
}

impl SearchWorker {
    /// Starts the thread with its own model copy; `defense` filters what is searched and picks
    /// among the searched children.
    pub fn spawn(mut model: BurnModel, config: SearchConfig, seed: u64, defense: Defense) -> Self {
        let space = model.action_space().clone();
        let filtering = defense.filter.is_some();
        let (tx, rx) = mpsc::channel::<Msg>();
        let space_dim = space.encoding_dim();
        let handle = thread::Builder::new()
            .name("rz_search".into())
            .spawn(move || {
                let mut state = WorkerState {
                    rng: stream(seed, 100, 0),
                    arena: SearchArena::default(),
                    out: Vec::new(),
                    defender: Defender::new(&defense, 1, space_dim, stream(seed, 101, 0)),
                    filtering,
                    obs: Vec::new(),
                };
                let space = model.action_space().clone();
                while let Ok(msg) = rx.recv() {
                    match msg {
                        Msg::Search(job) => {
                            let r = state.answer(&mut model, &config, &job);
                            // The receiver may have given up (deadline): that is fine.
                            let _ = job.reply.send(r);
                        }
                        Msg::Observed {
                            obs,
                            episode,
                            first,
                        } => state.receive(&obs, episode, first),
                        Msg::Published(a) => state.defender.played(0, &a, &space),
                        Msg::Refused(a) => state.defender.coasted(0, &a, &space),
                    }
                }
            })
            .ok();
        Self {
            tx: Some(tx),
            handle,
            space,
            filtering,
        }
    }

    /// Submits an observation of `episode` (`first`: its step 0), to be searched until
    /// `stop_at` at the latest (`None`: the full simulation budget); `None` when the thread is
    /// gone.
    pub fn submit(
        &self,
        obs: Vec<f32>,
        episode: u64,
        first: bool,
        stop_at: Option<Instant>,
    ) -> Option<oneshot::Receiver<Result<Outcome, String>>> {
        let (reply, rx) = oneshot::channel();
        self.handle.as_ref()?;
        self.tx
            .as_ref()?
            .send(Msg::Search(Job {
                obs,
                episode,
                first,
                reply,
                stop_at,
            }))
            .ok()?;
        Some(rx)
    }

    /// Books for the filter an observation of `episode` (`first`: its step 0) that the node
    /// answered without a search. A thread that is gone is the next [`Self::submit`]'s error.
    pub fn book_observation(&self, obs: Vec<f32>, episode: u64, first: bool) {
        self.send(Msg::Observed {
            obs,
            episode,
            first,
        });
    }

    /// Books for the filter the action the node published for the last observation booked or
    /// searched, when it is not the searched one (a fallback).
    pub fn book_published(&self, action: &EnvAction) {
        self.send(Msg::Published(action.to_normalised(&self.space)));
    }

    /// Books for the filter a step whose observation the node refused, answered with
    /// `action` (the fallback): the filter advances by its model instead of skipping the step.
    pub fn book_refused(&self, action: &EnvAction) {
        self.send(Msg::Refused(action.to_normalised(&self.space)));
    }

    /// Sends a booking when a filter is on (a gone thread shows at the next submit).
    fn send(&self, msg: Msg) {
        if let (true, Some(tx)) = (self.filtering, self.tx.as_ref()) {
            let _ = tx.send(msg);
        }
    }

    /// The model's action space.
    pub fn space(&self) -> &ActionSpace {
        &self.space
    }
}

impl Drop for SearchWorker {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rz_core::filter::{BiasFilter, FilterSpec, LinearDynamics};
    use rz_core::perturb::{EpsUnit, Epsilon};

    const OBS: usize = 4;

    /// A bias filter whose dynamics move every dimension by +0.5 per unit of the first action
    /// code and by -0.5 per unit of the others: the prediction tells the actions apart.
    fn filter(space: &ActionSpace) -> Defense {
        let e = space.encoding_dim();
        let m = OBS + e + 1;
        let mut weights = vec![0.0; OBS * m];
        for k in 0..OBS {
            for j in 0..e {
                weights[(OBS + j) * OBS + k] = if j == 0 { 0.5 } else { -0.5 };
            }
        }
        let dynamics = LinearDynamics {
            obs_dim: OBS,
            action_dim: e,
            weights,
            residual_var: vec![1e-4; OBS],
            transitions: 100,
        };
        let spec = FilterSpec::parse("bias,radius=0.05")
            .expect("spec")
            .expect("on");
        let eps = Epsilon::new(0.05).expect("eps");
        let f = BiasFilter::new(&spec, dynamics, vec![0.05; OBS], eps, EpsUnit::Raw).expect("f");
        Defense {
            filter: Some(f),
            ball: None,
        }
    }

    /// A worker searching an untrained 4-observation, 2-action model (4 simulations) with
    /// [`filter`] on, its action space and defense.
    fn filtering_worker() -> (SearchWorker, ActionSpace, Defense) {
        let model = crate::model::load("untrained:4:d2").expect("model").model;
        let space = model.action_space().clone();
        let defense = filter(&space);
        let config = SearchConfig {
            num_simulations: 4,
            ..SearchConfig::default()
        };
        let w = SearchWorker::spawn(model, config, 7, defense.clone());
        (w, space, defense)
    }

    fn search(w: &SearchWorker, obs: &[f32], first: bool) -> Outcome {
        let rx = w.submit(obs.to_vec(), 0, first, None).expect("worker");
        rx.blocking_recv().expect("reply").expect("searched")
    }

    /// The filter sees what the node published: a booked fallback replaces the searched
    /// action it predicts from, and an observation answered without a search is a step.
    #[test]
    fn the_filter_predicts_from_what_was_published() {
        let (w, space, defense) = filtering_worker();
        let reference = || Defender::new(&defense, 1, space.encoding_dim(), stream(0, 0, 0));
        let o = [
            [0.1f32, -0.2, 0.3, 0.0],
            [0.2, -0.1, 0.25, 0.05],
            [0.3, 0.0, 0.2, 0.1],
        ];
        let first = search(&w, &o[0], true);
        // The searched action, booked by the worker itself.
        let second = search(&w, &o[1], false);
        let mut r = reference();
        let mut est = Vec::new();
        r.observe(0, 0, &o[0], &mut est);
        assert_eq!(Some(est.clone()), first.filtered);
        r.played(0, &first.action.to_normalised(&space), &space);
        est.clear();
        r.observe(0, 0, &o[1], &mut est);
        assert_eq!(
            Some(est.clone()),
            second.filtered,
            "predicted from the searched action"
        );
        // A fallback published instead of the second search's action, then an observation
        // answered without a search and its fallback.
        let other = EnvAction {
            continuous: Vec::new(),
            discrete: vec![1 - second.action.discrete[0]],
        };
        w.book_published(&other);
        w.book_observation(o[2].to_vec(), 0, false);
        w.book_published(&other);
        let fourth = search(&w, &o[0], false);
        for obs in [&o[2], &o[0]] {
            r.played(0, &other.to_normalised(&space), &space);
            est.clear();
            r.observe(0, 0, obs, &mut est);
        }
        assert_eq!(
            Some(est),
            fourth.filtered,
            "predicted from the published fallbacks"
        );
        let mut unbooked = reference();
        let mut skip = Vec::new();
        unbooked.observe(0, 0, &o[0], &mut skip);
        unbooked.played(0, &first.action.to_normalised(&space), &space);
        unbooked.observe(0, 0, &o[1], &mut skip);
        unbooked.played(0, &second.action.to_normalised(&space), &space);
        skip.clear();
        unbooked.observe(0, 0, &o[0], &mut skip);
        assert_ne!(
            Some(skip),
            fourth.filtered,
            "the bookings changed the estimate"
        );
    }

    #[test]
    fn a_refused_observation_is_coasted_through() {
        let (w, space, defense) = filtering_worker();
        let first = search(&w, &[0.1, -0.2, 0.3, 0.0], true);
        // The next observation was refused by the gate and answered with a fallback.
        let fallback = EnvAction {
            continuous: Vec::new(),
            discrete: vec![1 - first.action.discrete[0]],
        };
        w.book_refused(&fallback);
        // The model moves every dimension by +0.5 after action 0 and −0.5 after action 1:
        // the third observation sits just off where the fallback leads, inside the filter's
        // box, and a whole step away from where the first action alone would.
        let to = if fallback.discrete[0] == 0 { 0.5 } else { -0.5 };
        let o = [[0.1f32, -0.2, 0.3, 0.0], [to + 0.01; OBS]];
        let third = search(&w, &o[1], false);
        // The reference: the same bookings on a defender of its own, with and without the
        // coasting step.
        let estimate = |coast: bool| {
            let mut r = Defender::new(&defense, 1, space.encoding_dim(), stream(0, 0, 0));
            let mut est = Vec::new();
            r.observe(0, 0, &o[0], &mut est);
            r.played(0, &first.action.to_normalised(&space), &space);
            if coast {
                r.coasted(0, &fallback.to_normalised(&space), &space);
            }
            est.clear();
            r.observe(0, 0, &o[1], &mut est);
            est
        };
        assert_eq!(
            Some(estimate(true)),
            third.filtered,
            "coasted through the refused step"
        );
        assert_ne!(
            Some(estimate(false)),
            third.filtered,
            "the booking changed the estimate"
        );
    }
}
