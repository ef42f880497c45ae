//! The search worker: a thread that owns the network and the search arena and answers one
//! observation at a time, so the node's deadline is real (the async side stops waiting and
//! publishes the fallback while the search finishes in the background).

use std::sync::mpsc;
use std::thread;
use std::time::Instant;

use rz_core::defense::{Defender, Defense};
use rz_core::net::infer::BurnModel;
use rz_core::rng::{CoreRng, stream};
use rz_core::search::{
    Model, RootResult, SearchArena, SearchConfig, SearchOptions, search_anytime,
};
use rz_core::space::ActionSpace;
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
}

/// One request.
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
        self.obs.clear();
        if job.first {
            self.defender.restart(0);
        }
        (self.defender).observe(0, job.episode, &job.obs, &mut self.obs);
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
        // What the filter predicts from: the searched action (a fallback published instead,
        // after a missed deadline, is not seen here).
        self.defender.played(0, &chosen, space);
        let (cont, disc) = (&chosen.continuous[..], &chosen.discrete[..]);
        let action = EnvAction::from_normalised(space, cont, disc);
        Ok(Outcome {
            action,
            overridden: i != root.recommended(),
            root,
            search_ms: t.elapsed().as_secs_f32() * 1e3,
            simulations: done,
        })
    }
}

/// Handle to the worker thread; dropping it ends the thread after its current job.
pub struct SearchWorker {
    tx: Option<mpsc::Sender<Job>>,
    handle: Option<thread::JoinHandle<()>>,
    space: ActionSpace,
}

impl SearchWorker {
    /// Starts the thread with its own model copy; `defense` filters what is searched and picks
    /// among the searched children.
    pub fn spawn(mut model: BurnModel, config: SearchConfig, seed: u64, defense: Defense) -> Self {
        let space = model.action_space().clone();
        let (tx, rx) = mpsc::channel::<Job>();
        let space_dim = space.encoding_dim();
        let handle = thread::Builder::new()
            .name("rz_search".into())
            .spawn(move || {
                let mut state = WorkerState {
                    rng: stream(seed, 100, 0),
                    arena: SearchArena::default(),
                    out: Vec::new(),
                    defender: Defender::new(&defense, 1, space_dim, stream(seed, 101, 0)),
                    obs: Vec::new(),
                };
                while let Ok(job) = rx.recv() {
                    let r = state.answer(&mut model, &config, &job);
                    // The receiver may have given up (deadline): that is fine.
                    let _ = job.reply.send(r);
                }
            })
            .ok();
        Self {
            tx: Some(tx),
            handle,
            space,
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
            .send(Job {
                obs,
                episode,
                first,
                reply,
                stop_at,
            })
            .ok()?;
        Some(rx)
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
