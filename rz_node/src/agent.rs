//! The agent node: observation in → search on the worker thread under a deadline → Action
//! (env units) out, plus SearchInfo per searched answer and AgentDiagnostics periodically.
//! Every observation gets exactly one Action: search, or the fallback when the observation is
//! rejected, the deadline passes, or the worker is still busy with a late search.
//!
//! With `record` set the agent writes an MCAP bag: the observations it acts on, its Actions and
//! SearchInfos from the loop (a non-blocking queue push each), plus the simulator's
//! StepFeedback, the attacker's PerturbationInfo and the clean Observation from
//! recording-only subscriptions in their own tasks ([`crate::record`]), so the bag of a drill
//! holds complete episodes for `rz_train train --from-bags`.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures::StreamExt;
use serde::{Deserialize, Serialize};

use rz_core::defense::{Defense, DefenseSpec};
use rz_core::filter::{BiasFilter, FilterSpec, LinearDynamics};
use rz_core::perturb::EpsUnit;
use rz_core::search::{Model, RootRule};
use rz_core::space::ActionSpace;
use rz_msgs::{
    Action, AgentDiagnostics, Header, Observation, PerturbationInfo, SearchInfo, StepFeedback,
};
use std::path::{Path, PathBuf};

use crate::error::NodeError;
use crate::fallback::{EnvAction, Fallback, FallbackPolicy};
use crate::gate::{
    Arrival, Envelope, EnvelopeMode, Events, GateConfig, GateCounters, ObservationGate,
    OnUnexpected, PublisherPolicy, Reject, WriterId,
};
use crate::names::TopicName;
use crate::record::Taps;
use crate::ros::{NodeIdentity, parse_reliability, qos, shutdown_signal, within};
use crate::stats::{Latencies, RateLimitedLog};
use crate::worker::{Outcome, SearchWorker};

/// The agent's parameters (ROS names; see `rz_agent --help`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentParams {
    /// Run folder written by `rz_train`, or `untrained:OBS:ACT`.
    pub checkpoint: String,
    /// Simulations per search (0: the checkpoint's own setting).
    pub num_simulations: u32,
    /// The search's root rule: puct | gumbel (Gumbel MuZero's sequential halving, which acts
    /// well on few simulations; absent: the checkpoint's own setting).
    pub search_root: Option<RootRule>,
    /// Answer with the fallback when search takes longer than this.
    pub deadline_ms: f64,
    /// hold-last | zero | policy-head-only.
    pub fallback: Fallback,
    /// Subscribed observations.
    pub observation_topic: String,
    /// Published actions.
    pub action_topic: String,
    /// Published search results ("" disables).
    pub search_info_topic: String,
    /// Published AgentDiagnostics.
    pub diagnostics_topic: String,
    /// reliable | best_effort (all topics).
    pub qos: String,
    /// Observation history depth (keep-last).
    pub observation_depth: usize,
    /// Reject observations older than this by the wall clock (0, the default, disables it:
    /// stamps in sim time, or a first message delayed by discovery, would be rejected).
    pub max_obs_age_ms: f64,
    /// Diagnostics period.
    pub diagnostics_period_s: f64,
    /// How long to wait for the action subscriber before subscribing to observations.
    pub wait_for_subscriber_s: f64,
    /// Warn once when no observation arrived for this long.
    pub sim_timeout_s: f64,
    /// Exit after this long without observations (0: never).
    pub exit_after_idle_s: f64,
    /// Search RNG seed.
    pub seed: u64,
    /// Record to this MCAP bag ("" disables): the observations acted on, actions and search
    /// infos, plus the three `record_*_topic` topics below.
    pub record: String,
    /// Recorded (with `record`): the simulator's StepFeedback ("" skips it).
    pub record_feedback_topic: String,
    /// Recorded (with `record`): the attacker's PerturbationInfo ("" skips it).
    pub record_perturbation_topic: String,
    /// Recorded (with `record`): the clean observations ("" skips them; also skipped when
    /// the name resolves to `observation_topic`, e.g. under `-r observation:=...`).
    pub record_clean_observation_topic: String,
    /// Who may publish observations: any | first | allow-list.
    pub publishers: PublisherPolicy,
    /// GUID hex prefixes allowed with `publishers:=allow-list` (as the agent logs them).
    pub allowed_publishers: Vec<String>,
    /// What an unexpected publisher gets: alarm (searched, counted, logged) | refuse.
    pub on_unexpected: OnUnexpected,
    /// Observations outside the envelope: reject | flag (searched, counted) | ignore.
    pub out_of_envelope: EnvelopeMode,
    /// Envelope: bound on every |component| (0 disables it).
    pub obs_limit: f64,
    /// Envelope: per-dimension lower bounds (empty: none; else obs_dim values).
    pub obs_low: Vec<f64>,
    /// Envelope: per-dimension upper bounds (empty: none; else obs_dim values).
    pub obs_high: Vec<f64>,
    /// Follow a publisher whose counters went back after this many in-order observations
    /// (a restart at step 0 with a newer stamp is followed at once).
    pub resync_after: u32,
    /// Anytime search: simulate until `deadline_ms - deadline_margin_ms` after the observation
    /// arrived (or the simulation budget) and act on the best action so far; `false`: always
    /// the full budget, the fallback when it runs past the deadline.
    pub anytime: bool,
    /// Time kept back from the deadline for the reply and the publish (anytime search).
    pub deadline_margin_ms: f64,
    /// Run-time defense: none | ball,radius=R[,unit=raw|std][,agg=min|mean][,points=N] (the
    /// ε-ball max–min over the searched children, `rz_core::defense`; std units need the
    /// checkpoint's observation normaliser).
    pub defense: String,
    /// History-aware observation filter, before the search: none |
    /// bias,radius=R[,unit=raw|std][,drift=D][,rho=P][,noise=N][,pin=on|off] (`rz_core::filter`).
    pub filter: String,
    /// The filter's fitted dynamics (`rz_train dynamics --checkpoint RUN --out FILE`; "":
    /// `<checkpoint>/dynamics.json`).
    pub filter_dynamics: String,
}

impl Default for AgentParams {
    fn default() -> Self {
        Self {
            checkpoint: "assets/cartpole_smuzero".into(),
            num_simulations: 50,
            search_root: None,
            deadline_ms: 50.0,
            fallback: Fallback::HoldLast,
            observation_topic: "observation".into(),
            action_topic: "action".into(),
            search_info_topic: "search_info".into(),
            diagnostics_topic: "diagnostics".into(),
            qos: "reliable".into(),
            observation_depth: 1,
            max_obs_age_ms: 0.0,
            diagnostics_period_s: 1.0,
            wait_for_subscriber_s: 20.0,
            sim_timeout_s: 5.0,
            exit_after_idle_s: 0.0,
            seed: 0,
            record: String::new(),
            record_feedback_topic: "step_feedback".into(),
            record_perturbation_topic: "perturbation_info".into(),
            record_clean_observation_topic: "observation".into(),
            publishers: PublisherPolicy::Any,
            allowed_publishers: Vec::new(),
            on_unexpected: OnUnexpected::Alarm,
            out_of_envelope: EnvelopeMode::Reject,
            obs_limit: 1e6,
            obs_low: Vec::new(),
            obs_high: Vec::new(),
            resync_after: 3,
            defense: "none".into(),
            filter: "none".into(),
            filter_dynamics: String::new(),
            anytime: true,
            deadline_margin_ms: 0.2,
        }
    }
}

impl AgentParams {
    /// Checks values that serde cannot.
    pub fn validate(&self) -> Result<(), NodeError> {
        let bad = |m: String| Err(NodeError::Param(m));
        if let Some(d) = DefenseSpec::parse(&self.defense)?
            && d.radius.is_none()
        {
            return bad(format!(
                "defense {:?} needs radius=R: a node knows no attack budget",
                self.defense
            ));
        }
        if let Some(f) = FilterSpec::parse(&self.filter)?
            && f.radius.is_none()
        {
            return bad(format!(
                "filter {:?} needs radius=R: a node knows no attack budget",
                self.filter
            ));
        }
        if !(self.deadline_ms.is_finite() && self.deadline_ms > 0.0) {
            return bad(format!("deadline_ms {} must be > 0", self.deadline_ms));
        }
        for (n, v) in [
            ("diagnostics_period_s", self.diagnostics_period_s),
            ("wait_for_subscriber_s", self.wait_for_subscriber_s),
            ("sim_timeout_s", self.sim_timeout_s),
            ("exit_after_idle_s", self.exit_after_idle_s),
            ("max_obs_age_ms", self.max_obs_age_ms),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{n} {v} must be finite and >= 0"));
            }
        }
        if self.diagnostics_period_s == 0.0 {
            return bad("diagnostics_period_s must be > 0".into());
        }
        parse_reliability(&self.qos)?;
        if !(self.obs_limit.is_finite() && self.obs_limit >= 0.0) {
            return bad(format!(
                "obs_limit {} must be finite and >= 0",
                self.obs_limit
            ));
        }
        if self
            .obs_low
            .iter()
            .chain(&self.obs_high)
            .any(|x| x.is_nan())
        {
            return bad("obs_low / obs_high must not hold NaN".into());
        }
        for p in &self.allowed_publishers {
            if p.is_empty() || p.len() > 32 || !p.chars().all(|c| c.is_ascii_hexdigit()) {
                return bad(format!(
                    "allowed_publishers entry {p:?} is not a GUID hex prefix (1-32 hex digits)"
                ));
            }
        }
        if self.publishers == PublisherPolicy::AllowList && self.allowed_publishers.is_empty() {
            return bad("publishers:=allow-list needs allowed_publishers".into());
        }
        if self.resync_after == 0 {
            return bad("resync_after must be >= 1".into());
        }
        if !(self.deadline_margin_ms.is_finite()
            && self.deadline_margin_ms >= 0.0
            && self.deadline_margin_ms < self.deadline_ms)
        {
            return bad(format!(
                "deadline_margin_ms {} must be in [0, deadline_ms)",
                self.deadline_margin_ms
            ));
        }
        Ok(())
    }

    /// The gate's settings for an `obs_dim`-wide network.
    pub fn gate_config(&self, obs_dim: usize) -> Result<GateConfig, NodeError> {
        for (n, v) in [("obs_low", &self.obs_low), ("obs_high", &self.obs_high)] {
            if !v.is_empty() && v.len() != obs_dim {
                return Err(NodeError::Param(format!(
                    "{n} has {} values, the network's observation has {obs_dim}",
                    v.len()
                )));
            }
        }
        Ok(GateConfig {
            max_age_ns: (self.max_obs_age_ms > 0.0).then_some((self.max_obs_age_ms * 1e6) as u64),
            envelope: Envelope {
                low: self.obs_low.clone(),
                high: self.obs_high.clone(),
                abs_limit: self.obs_limit,
            },
            envelope_mode: self.out_of_envelope,
            publishers: self.publishers,
            allowed: self
                .allowed_publishers
                .iter()
                .map(|p| p.to_ascii_lowercase())
                .collect(),
            on_unexpected: self.on_unexpected,
            resync_after: self.resync_after,
            handover_ns: (self.sim_timeout_s * 1e9) as u64,
            ..GateConfig::new(obs_dim)
        })
    }
}

/// Counters of one run (also the exit summary).
#[derive(Clone, Debug, Default, Serialize)]
pub struct AgentStats {
    /// Observations received.
    pub observations: u64,
    /// Actions published.
    pub actions: u64,
    /// Actions chosen by search.
    pub search_actions: u64,
    /// Actions from the fallback.
    pub fallback_actions: u64,
    /// Searches past the deadline.
    pub deadline_misses: u64,
    /// Observations that found the worker still busy with a late search.
    pub worker_busy: u64,
    /// Rejected observations by reason.
    pub rejected: BTreeMap<&'static str, u64>,
    /// Publish errors.
    pub publish_errors: u64,
    /// Times the observation stream went silent for `sim_timeout_s`.
    pub sim_silences: u64,
    /// Received → published, ms.
    pub latency_p50_ms: f32,
    /// 99th percentile.
    pub latency_p99_ms: f32,
    /// Maximum.
    pub latency_max_ms: f32,
    /// Search call alone, median ms.
    pub search_p50_ms: f32,
    /// Messages written to the `record` bag (0 when not recording).
    pub recorded_messages: u64,
    /// Messages the recorder dropped because its queue was full.
    pub record_dropped: u64,
    /// Messages recorded per recording-only subscription (StepFeedback, PerturbationInfo,
    /// clean Observation).
    pub recorded_taps: BTreeMap<String, u64>,
    /// Searches whose result was unusable (non-finite root value or policy): fallback.
    pub search_errors: u64,
    /// Anytime searches that stopped at their deadline before the simulation budget.
    pub truncated_searches: u64,
    /// The run-time defense (`defense` parameter, resolved; "none" when off).
    pub defense: String,
    /// The search's root rule (puct | gumbel).
    pub search_root: RootRule,
    /// Searched answers where the defense acted on another child than the search recommended.
    pub defense_overrides: u64,
    /// Median simulations per searched answer.
    pub simulations_p50: f32,
    /// Fewest simulations of a searched answer.
    pub simulations_min: u32,
    /// The gate's counters: publishers, followed runs, lost observations, flagged ones.
    #[serde(flatten)]
    pub gate: GateCounters,
}

fn search_info(obs: &Observation, out: &Outcome, space: &ActionSpace, sims: u32) -> SearchInfo {
    let root = &out.root;
    let dc = space.continuous_dim();
    let dd = space.discrete_dim();
    let mut sampled_continuous = Vec::with_capacity(root.num_children * dc);
    for i in 0..root.num_children {
        for (d, &c) in root.child_continuous(i, dc).iter().enumerate() {
            sampled_continuous.push(f64::from(space.to_env(d, c)));
        }
    }
    SearchInfo {
        header: Header {
            stamp: crate::now_stamp(),
            frame_id: obs.header.frame_id.clone(),
        },
        observation_stamp: obs.header.stamp,
        episode: obs.episode,
        step: obs.step,
        root_value: root.value,
        num_simulations: sims,
        num_sampled: u32::try_from(root.num_children).unwrap_or(u32::MAX),
        continuous_dim: u32::try_from(dc).unwrap_or(0),
        discrete_dim: u32::try_from(dd).unwrap_or(0),
        sampled_continuous,
        sampled_discrete: root.discrete.iter().map(|&x| i64::from(x)).collect(),
        visit_policy: root.policy.clone(),
    }
}

/// The loop's state: the gate, the search worker, the fallback and the counters.
struct Controller {
    gate: ObservationGate,
    worker: SearchWorker,
    fallback: FallbackPolicy,
    pending: Option<tokio::sync::oneshot::Receiver<Result<Outcome, String>>>,
    deadline: Duration,
    deadline_ms: f64,
    obs_dim: usize,
    stats: AgentStats,
    lat: Latencies,
    search_lat: Latencies,
    log: RateLimitedLog,
    /// An unexpected publisher appeared: publish diagnostics at once.
    alarm: bool,
    /// Anytime search: stop simulating this long after the observation arrived.
    stop_after: Option<Duration>,
    /// The configured simulation budget.
    budget: u32,
    /// Simulations per searched answer.
    sims: Latencies,
}

/// One answer: the action, its `SOURCE_*`, and the search outcome when it was searched.
type Answer = (EnvAction, u8, Option<Outcome>);

impl Controller {
    /// Gates `obs` and answers it: search under the deadline, or the fallback.
    async fn answer(
        &mut self,
        obs: &Observation,
        from: Arrival,
        t0: Instant,
    ) -> Result<Answer, NodeError> {
        let mut ev = Events::default();
        let verdict = self.gate.check(obs, from, crate::now_nanos(), &mut ev);
        self.note(&ev, from, obs);
        self.stats.gate = self.gate.counters().clone();
        match verdict {
            Err(r) => {
                *self.stats.rejected.entry(r.name()).or_default() += 1;
                self.log
                    .warn(r.name(), &reject_text(r, obs, self.obs_dim, from.writer));
                let (a, s) = self.fallback.action(None);
                // The state still moved on: the filter coasts through the step.
                self.worker.book_refused(&a);
                Ok((a, s, None))
            }
            Ok(v) => self.search(v, obs.episode, obs.step == 0, t0).await,
        }
    }

    /// Logs what the gate saw besides its verdict.
    fn note(&mut self, ev: &Events, from: Arrival, obs: &Observation) {
        let w = from.writer;
        if ev.unexpected_writer {
            self.alarm = true;
            // An alarm at once, never rate-limited: a new writer on the attack surface.
            eprintln!(
                "[ERROR] unexpected publisher {w} on the observation topic (episode {} step {})",
                obs.episode, obs.step
            );
        } else if ev.new_writer {
            eprintln!("[INFO] observation publisher {w} appeared");
        }
        if ev.new_run {
            eprintln!(
                "[INFO] publisher {w} restarted its counters (episode {} step {}): following the new run",
                obs.episode, obs.step
            );
        }
        if ev.lost > 0 {
            self.log.warn(
                "lost",
                &format!(
                    "{} observations from {w} lost (queue overflow or network)",
                    ev.lost
                ),
            );
        }
        if ev.flagged {
            self.log.warn(
                "out_of_envelope",
                "observation outside the envelope: searched (flag)",
            );
        }
    }

    /// Searches `v` (of `episode`; `first`: its step 0) on the worker under the deadline
    /// (counted from `t0`, its arrival), or answers with the fallback.
    async fn search(
        &mut self,
        v: Vec<f32>,
        episode: u64,
        first: bool,
        t0: Instant,
    ) -> Result<Answer, NodeError> {
        if let Some(rx) = self.pending.as_mut() {
            match rx.try_recv() {
                Err(tokio::sync::oneshot::error::TryRecvError::Empty) => {}
                _ => self.pending = None,
            }
        }
        if self.pending.is_some() {
            self.stats.worker_busy += 1;
            self.stats.deadline_misses += 1;
            self.log
                .warn("worker_busy", "a late search is still running: fallback");
            let (a, s) = self.fallback.action(Some(&v));
            // The filter still takes this step, behind the late search.
            self.worker.book_observation(v, episode, first);
            self.worker.book_published(&a);
            return Ok((a, s, None));
        }
        let stop_at = self.stop_after.map(|d| t0 + d);
        let Some(mut rx) = self.worker.submit(v.clone(), episode, first, stop_at) else {
            return Err(NodeError::Ros("search worker thread is gone".into()));
        };
        let left = self.deadline.saturating_sub(t0.elapsed());
        match tokio::time::timeout(left, &mut rx).await {
            Ok(Ok(Ok(out))) => Ok((out.action.clone(), Action::SOURCE_SEARCH, Some(out))),
            Ok(Ok(Err(e))) => {
                self.stats.search_errors += 1;
                self.log.warn("search_error", &e);
                let (a, s) = self.fallback.action(Some(&v));
                self.worker.book_published(&a);
                Ok((a, s, None))
            }
            Ok(Err(_)) => Err(NodeError::Ros("search worker died".into())),
            Err(_) => {
                self.stats.deadline_misses += 1;
                let text = format!("search > {} ms: fallback", self.deadline_ms);
                self.log.warn("deadline_miss", &text);
                self.pending = Some(rx);
                let (a, s) = self.fallback.action(Some(&v));
                // Overrides the searched action the late search will book.
                self.worker.book_published(&a);
                Ok((a, s, None))
            }
        }
    }

    /// Counts a published answer.
    fn published(&mut self, source: u8, ms: f32, outcome: Option<&Outcome>) {
        self.stats.actions += 1;
        self.lat.push(ms);
        if source == Action::SOURCE_SEARCH {
            self.stats.search_actions += 1;
        } else {
            self.stats.fallback_actions += 1;
        }
        if let Some(out) = outcome {
            self.search_lat.push(out.search_ms);
            self.sims.push(out.simulations as f32);
            if out.simulations < self.budget {
                self.stats.truncated_searches += 1;
            }
            if out.overridden {
                self.stats.defense_overrides += 1;
            }
        }
    }
}

/// The agent's publishers and its bag.
struct Outputs {
    act_t: TopicName,
    diag_t: TopicName,
    info_t: Option<TopicName>,
    act_pub: ros2_client::Publisher<Action>,
    diag_pub: ros2_client::Publisher<AgentDiagnostics>,
    info_pub: Option<ros2_client::Publisher<SearchInfo>>,
    recorder: Option<Arc<rz_bags::Recorder>>,
}

/// Topic names resolved from the parameters.
struct Topics {
    obs: TopicName,
    act: TopicName,
    diag: TopicName,
    info: Option<TopicName>,
}

impl Topics {
    fn resolve(p: &AgentParams, id: &NodeIdentity) -> Result<Self, NodeError> {
        Ok(Self {
            obs: id.topic(&p.observation_topic)?,
            act: id.topic(&p.action_topic)?,
            diag: id.topic(&p.diagnostics_topic)?,
            info: if p.search_info_topic.is_empty() {
                None
            } else {
                Some(id.topic(&p.search_info_topic)?)
            },
        })
    }
}

/// The `filter` and `defense` parameters made ready for observations of width `obs_dim`.
fn defense(p: &AgentParams, obs_dim: usize) -> Result<Defense, NodeError> {
    let ball = DefenseSpec::parse(&p.defense)?;
    let filter = FilterSpec::parse(&p.filter)?;
    let wants_std = |u: Option<EpsUnit>| u == Some(EpsUnit::Std);
    let scale = if wants_std(ball.as_ref().and_then(|b| b.unit))
        || wants_std(filter.as_ref().and_then(|f| f.unit))
    {
        let norm = rz_store::checkpoint::load_run_obs_norm(Path::new(&p.checkpoint))
            .map_err(|e| NodeError::Checkpoint(e.to_string()))?;
        norm.map(|n| n.std_scale())
    } else {
        None
    };
    let ball = (ball.as_ref())
        .map(|b| b.prepare(obs_dim, None, EpsUnit::Raw, scale.as_ref()))
        .transpose()?;
    let filter = match filter {
        None => None,
        Some(spec) => {
            let path = match p.filter_dynamics.as_str() {
                "" => Path::new(&p.checkpoint).join("dynamics.json"),
                f => PathBuf::from(f),
            };
            let dynamics = load_dynamics(&path, obs_dim)?;
            let (radius, r, u) = spec.radius_for(obs_dim, None, EpsUnit::Raw, scale.as_ref())?;
            Some(BiasFilter::new(&spec, dynamics, radius, r, u)?)
        }
    };
    Ok(Defense { filter, ball })
}

/// Reads a fitted dynamics model and checks its width.
fn load_dynamics(path: &Path, obs_dim: usize) -> Result<LinearDynamics, NodeError> {
    let bad =
        |why: String| NodeError::Checkpoint(format!("filter dynamics {}: {why}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let d: LinearDynamics = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let m = d.obs_dim + d.action_dim + 1;
    if d.obs_dim != obs_dim || d.weights.len() != d.obs_dim * m || d.residual_var.len() != d.obs_dim
    {
        return Err(bad(format!(
            "made for {} observation dimensions with {} weights, not {obs_dim}",
            d.obs_dim,
            d.weights.len()
        )));
    }
    if d.weights
        .iter()
        .chain(&d.residual_var)
        .any(|w| !w.is_finite())
    {
        return Err(bad("non-finite weights".into()));
    }
    Ok(d)
}

/// Loads the network and builds the controller.
fn controller(p: &AgentParams) -> Result<(Controller, ActionSpace, u32, String), NodeError> {
    let loaded = crate::model::load(&p.checkpoint)?;
    let mut search_cfg = loaded.search.clone();
    if p.num_simulations > 0 {
        search_cfg.num_simulations = p.num_simulations;
    }
    if let Some(root) = p.search_root {
        search_cfg.root = root;
    }
    search_cfg.validate()?;
    let space = loaded.model.action_space().clone();
    let obs_dim = loaded.model.spec().obs_dim;
    let gate = ObservationGate::new(p.gate_config(obs_dim)?);
    let head = if p.fallback == Fallback::PolicyHeadOnly {
        Some(crate::model::load(&p.checkpoint)?.model)
    } else {
        None
    };
    let (sims, root) = (search_cfg.num_simulations, search_cfg.root);
    let defense = defense(p, obs_dim)?;
    let defense_label = defense.label().unwrap_or_else(|| "none".into());
    let banner = format!(
        "{} obs {obs_dim} sims {sims} root {:?} deadline {} ms fallback {:?} publishers {:?} ({:?}) envelope {:?} defense {}",
        p.checkpoint,
        root,
        p.deadline_ms,
        p.fallback,
        p.publishers,
        p.on_unexpected,
        p.out_of_envelope,
        defense_label
    );
    let c = Controller {
        gate,
        worker: SearchWorker::spawn(loaded.model, search_cfg, p.seed, defense),
        fallback: FallbackPolicy::new(p.fallback, space.clone(), head),
        pending: None,
        deadline: Duration::from_secs_f64(p.deadline_ms / 1e3),
        deadline_ms: p.deadline_ms,
        obs_dim,
        stats: AgentStats {
            defense: defense_label,
            search_root: root,
            ..AgentStats::default()
        },
        lat: Latencies::new(100_000),
        search_lat: Latencies::new(100_000),
        log: RateLimitedLog::new(Duration::from_secs(5)),
        alarm: false,
        stop_after: p
            .anytime
            .then(|| Duration::from_secs_f64((p.deadline_ms - p.deadline_margin_ms) / 1e3)),
        budget: sims,
        sims: Latencies::new(100_000),
    };
    Ok((c, space, sims, banner))
}

/// Starts the `record` bag and its recording-only taps (before the waits, so the taps are
/// matched by the time the first observation arrives).
fn start_recording(
    p: &AgentParams,
    id: &NodeIdentity,
    t: &Topics,
    ros: &mut crate::ros::RosNode,
    taps: &mut Taps,
    reliable: bool,
) -> Result<Option<Arc<rz_bags::Recorder>>, NodeError> {
    if p.record.is_empty() {
        return Ok(None);
    }
    let r = rz_bags::Recorder::create(&p.record, rz_bags::RecorderOptions::default())
        .map_err(|e| NodeError::Param(format!("record {}: {e}", p.record)))?;
    let r = Arc::new(r);
    let optional = |n: &str| -> Result<Option<TopicName>, NodeError> {
        if n.is_empty() {
            return Ok(None);
        }
        let topic = id.topic(n)?;
        Ok((topic != t.obs && topic != t.act).then_some(topic))
    };
    if let Some(topic) = optional(&p.record_feedback_topic)? {
        taps.spawn::<StepFeedback>(ros, &topic, reliable, &r)?;
    }
    if let Some(topic) = optional(&p.record_perturbation_topic)? {
        taps.spawn::<PerturbationInfo>(ros, &topic, reliable, &r)?;
    }
    if let Some(topic) = optional(&p.record_clean_observation_topic)? {
        taps.spawn::<Observation>(ros, &topic, reliable, &r)?;
    }
    let extra: String = t
        .info
        .iter()
        .map(|x| x.as_str())
        .chain(taps.topics())
        .map(|x| format!(", {x}"))
        .collect();
    eprintln!(
        "[INFO] recording to {}: {}, {}{extra}",
        p.record, t.obs, t.act
    );
    Ok(Some(r))
}

impl Outputs {
    /// Creates the Action, AgentDiagnostics and (when named) SearchInfo publishers on `t`,
    /// then starts the `record` bag and its taps ([`start_recording`]).
    fn open(
        p: &AgentParams,
        id: &NodeIdentity,
        t: &Topics,
        ros: &mut crate::ros::RosNode,
        taps: &mut Taps,
        reliable: bool,
    ) -> Result<Self, NodeError> {
        Ok(Self {
            act_pub: ros.publisher::<Action>(&t.act, qos(reliable, 10))?,
            diag_pub: ros.publisher::<AgentDiagnostics>(&t.diag, qos(reliable, 10))?,
            info_pub: match &t.info {
                Some(x) => Some(ros.publisher::<SearchInfo>(x, qos(reliable, 10))?),
                None => None,
            },
            recorder: start_recording(p, id, t, ros, taps, reliable)?,
            act_t: t.act.clone(),
            diag_t: t.diag.clone(),
            info_t: t.info.clone(),
        })
    }

    /// Publishes AgentDiagnostics (and records it, so a bag carries the alarms too).
    fn diagnostics(&self, c: &mut Controller, name: &str) {
        let d = diagnostics(&c.stats, &c.lat, name);
        if let Some(r) = &self.recorder {
            r.record(self.diag_t.as_str(), d.clone());
        }
        if self.diag_pub.publish(d).is_err() {
            c.stats.publish_errors += 1;
        }
    }

    /// Publishes (and records) one answer; SearchInfo too when it was searched.
    fn send(
        &self,
        c: &mut Controller,
        obs: &Observation,
        answer: Answer,
        ms: f32,
        space: &ActionSpace,
    ) {
        let (action, source, outcome) = answer;
        let msg = action.to_msg(obs, source, ms);
        if let Some(r) = &self.recorder {
            r.record(self.act_t.as_str(), msg.clone());
        }
        c.fallback.published(&action);
        match self.act_pub.publish(msg) {
            Ok(()) => c.published(source, ms, outcome.as_ref()),
            Err(e) => {
                c.stats.publish_errors += 1;
                c.log.warn("publish_error", &format!("{e:?}"));
            }
        }
        if let (Some(out), Some(pubr)) = (outcome, self.info_pub.as_ref()) {
            let info = search_info(obs, &out, space, out.simulations);
            if let (Some(r), Some(t)) = (&self.recorder, &self.info_t) {
                r.record(t.as_str(), info.clone());
            }
            if pubr.publish(info).is_err() {
                c.stats.publish_errors += 1;
            }
        }
    }
}

/// Runs the agent until Ctrl-C/SIGTERM (or `exit_after_idle_s`); returns the run's counters.
pub async fn run(p: AgentParams, id: &NodeIdentity) -> Result<AgentStats, NodeError> {
    p.validate()?;
    let t = Topics::resolve(&p, id)?;
    let (mut c, space, _sims, banner) = controller(&p)?;
    let reliable = parse_reliability(&p.qos)?;
    let mut ros = id.start()?;
    let mut taps = Taps::new();
    let out = Outputs::open(&p, id, &t, &mut ros, &mut taps, reliable)?;
    eprintln!(
        "[INFO] rz_agent: {banner}; {} -> {} (domain {})",
        t.obs, t.act, id.domain_id
    );
    let waited = within(
        p.wait_for_subscriber_s,
        out.act_pub.wait_for_subscription(&ros.node),
    );
    if !waited.await {
        eprintln!(
            "[WARN] no subscriber on {} after {} s; going on",
            t.act, p.wait_for_subscriber_s
        );
    }
    let obs_sub = ros.subscription::<Observation>(&t.obs, qos(reliable, p.observation_depth))?;
    serve(&p, &mut c, &out, &obs_sub, &t.obs, &space, &id.name).await?;
    drop(obs_sub);
    finish(&p, c, out, taps, ros, &id.name).await
}

/// The agent's loop: answers every observation on `obs_sub` (recorded on `obs_topic`) and
/// ticks diagnostics, until the shutdown signal, the end of the stream or the idle exit.
/// Returns an error when the search worker is gone.
async fn serve(
    p: &AgentParams,
    c: &mut Controller,
    out: &Outputs,
    obs_sub: &ros2_client::Subscription<Observation>,
    obs_topic: &TopicName,
    space: &ActionSpace,
    name: &str,
) -> Result<(), NodeError> {
    let mut stream = Box::pin(obs_sub.async_stream());
    let mut last_obs = Instant::now();
    let mut silent = false;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(p.diagnostics_period_s));
    let stop = shutdown_signal();
    tokio::pin!(stop);
    loop {
        let msg = tokio::select! {
            _ = &mut stop => break,
            _ = tick.tick() => {
                if !on_tick(p, c, out, name, last_obs, &mut silent) {
                    break;
                }
                continue;
            }
            m = stream.next() => m,
        };
        let (obs, info) = match msg {
            None => break,
            Some(Err(e)) => {
                c.log.warn("receive_error", &format!("{e:?}"));
                continue;
            }
            Some(Ok(x)) => x,
        };
        let t0 = Instant::now();
        last_obs = t0;
        silent = false;
        if let Some(r) = &out.recorder {
            r.record(obs_topic.as_str(), obs.clone());
        }
        c.stats.observations += 1;
        let from = Arrival {
            writer: WriterId::from_gid_bytes(info.publisher_gid().as_bytes()),
            sequence: info.sequence_number(),
        };
        let answer = c.answer(&obs, from, t0).await?;
        out.send(c, &obs, answer, t0.elapsed().as_secs_f32() * 1e3, space);
        if std::mem::take(&mut c.alarm) {
            out.diagnostics(c, name);
        }
    }
    Ok(())
}

/// The periodic tick: silence detection, idle exit, diagnostics; `false` to stop.
fn on_tick(
    p: &AgentParams,
    c: &mut Controller,
    out: &Outputs,
    name: &str,
    last_obs: Instant,
    silent: &mut bool,
) -> bool {
    let idle = last_obs.elapsed().as_secs_f64();
    if c.stats.observations > 0 && !*silent && idle > p.sim_timeout_s {
        *silent = true;
        c.stats.sim_silences += 1;
        eprintln!("[WARN] no observation for {idle:.1} s (simulator gone?); still listening");
    }
    if p.exit_after_idle_s > 0.0 && idle > p.exit_after_idle_s {
        eprintln!("[INFO] idle for {idle:.1} s: exiting");
        return false;
    }
    let window = (p.sim_timeout_s.max(1.0) * 1e9) as u64;
    let active = c.gate.active_writers(crate::now_nanos(), window);
    if active > 1 {
        c.log.warn(
            "several_publishers",
            &format!("{active} publishers active on the observation topic"),
        );
    }
    out.diagnostics(c, name);
    true
}

/// Final counters and diagnostics, the taps and the bag finished.
async fn finish(
    p: &AgentParams,
    mut c: Controller,
    out: Outputs,
    taps: Taps,
    ros: crate::ros::RosNode,
    name: &str,
) -> Result<AgentStats, NodeError> {
    let s = &mut c.stats;
    s.latency_p50_ms = c.lat.quantile(0.5);
    s.latency_p99_ms = c.lat.quantile(0.99);
    s.latency_max_ms = c.lat.max();
    s.search_p50_ms = c.search_lat.quantile(0.5);
    s.simulations_p50 = c.sims.quantile(0.5);
    s.simulations_min = c.sims.quantile(0.0) as u32;
    out.diagnostics(&mut c, name);
    let s = &mut c.stats;
    s.recorded_taps = taps.stop().await.into_iter().collect();
    ros.shutdown().await;
    let mut stats = c.stats;
    drop(c.worker);
    let Some(r) = out.recorder else {
        return Ok(stats);
    };
    let Ok(r) = Arc::try_unwrap(r) else {
        eprintln!(
            "[WARN] recording {}: a tap is still running; the bag is finished on exit",
            p.record
        );
        return Ok(stats);
    };
    match r.finish() {
        Ok(st) => {
            stats.recorded_messages = st.bag.messages;
            stats.record_dropped = st.dropped;
            eprintln!(
                "[INFO] recorded {} messages to {} ({} dropped)",
                st.bag.messages, p.record, st.dropped
            );
        }
        Err(e) => eprintln!("[WARN] recording {} failed: {e}", p.record),
    }
    Ok(stats)
}

fn reject_text(r: Reject, obs: &Observation, obs_dim: usize, writer: WriterId) -> String {
    let at = format!("episode {} step {} from {writer}", obs.episode, obs.step);
    match r {
        Reject::WrongLength => {
            format!(
                "observation length {} != {obs_dim} ({at}): fallback",
                obs.data.len()
            )
        }
        Reject::UnexpectedPublisher => format!("refused: unexpected publisher ({at}): fallback"),
        _ => format!("observation rejected ({at}): fallback"),
    }
}

fn diagnostics(s: &AgentStats, lat: &Latencies, frame: &str) -> AgentDiagnostics {
    AgentDiagnostics {
        header: Header {
            stamp: crate::now_stamp(),
            frame_id: frame.to_string(),
        },
        observations_received: s.observations,
        actions_published: s.actions,
        deadline_misses: s.deadline_misses,
        rejected_observations: s.rejected.values().sum(),
        latency_p50_ms: lat.quantile(0.5),
        latency_p99_ms: lat.quantile(0.99),
        latency_max_ms: lat.max(),
        lost_observations: s.gate.lost_observations,
        publishers_seen: s.gate.writers_seen,
        unexpected_publishers: s.gate.unexpected_publishers,
        runs_followed: s.gate.runs_followed,
        observation_gaps: s.sim_silences,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_defaults_and_validation() {
        let p = AgentParams::default();
        assert!(p.validate().is_ok());
        // The recording taps default to what launch_scripts/drill wires (bridge, attacker).
        assert_eq!(
            (
                p.record_feedback_topic.as_str(),
                p.record_perturbation_topic.as_str(),
                p.record_clean_observation_topic.as_str()
            ),
            ("step_feedback", "perturbation_info", "observation")
        );
        assert_eq!(
            crate::attacker::AttackerParams::default().info_topic,
            p.record_perturbation_topic
        );
        let bad = AgentParams {
            deadline_ms: 0.0,
            ..AgentParams::default()
        };
        assert!(bad.validate().is_err());
        let bad = AgentParams {
            qos: "sometimes".into(),
            ..AgentParams::default()
        };
        assert!(bad.validate().is_err());
        let y: AgentParams =
            serde_yaml::from_str("num_simulations: 8\nfallback: zero\n").expect("yaml");
        assert_eq!((y.num_simulations, y.fallback), (8, Fallback::Zero));
        assert_eq!(y.search_root, None, "absent: the checkpoint's root rule");
        let y: AgentParams = serde_yaml::from_str("search_root: gumbel\n").expect("yaml");
        assert_eq!(y.search_root, Some(RootRule::Gumbel));
        assert!(serde_yaml::from_str::<AgentParams>("search_root: gumbell\n").is_err());
        // The defense: off by default; a node's needs its radius, in a unit it can measure.
        assert!(!defense(&p, 4).expect("none").is_on());
        for bad in ["ball", "ball,agg=max", "shield"] {
            let p = AgentParams {
                defense: bad.into(),
                ..AgentParams::default()
            };
            assert!(p.validate().is_err(), "{bad} accepted");
        }
        let p = AgentParams {
            defense: "ball,radius=0.05,agg=mean".into(),
            ..AgentParams::default()
        };
        assert!(p.validate().is_ok());
        let d = defense(&p, 4).expect("prepared").ball.expect("on");
        assert_eq!(d.radius(), [0.05f32; 4]);
        assert_eq!(d.label(), "ball,radius=0.05,unit=raw,agg=mean,points=64");
        let p = AgentParams {
            defense: "ball,radius=0.05,unit=std".into(),
            checkpoint: "untrained:4:2".into(),
            ..AgentParams::default()
        };
        assert!(defense(&p, 4).is_err(), "std units without a normaliser");
    }

    #[test]
    fn the_filter_needs_a_radius_and_dynamics_of_the_right_width() {
        let p = AgentParams {
            filter: "bias".into(),
            ..AgentParams::default()
        };
        assert!(p.validate().is_err(), "no radius");
        let dir = std::env::temp_dir().join(format!("rz_agent_filter_{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let write = |name: &str, obs_dim: usize| {
            let m = obs_dim + 2 + 1;
            let d = LinearDynamics {
                obs_dim,
                action_dim: 2,
                weights: vec![0.0; obs_dim * m],
                residual_var: vec![1e-6; obs_dim],
                transitions: 100,
            };
            let path = dir.join(name);
            std::fs::write(&path, serde_json::to_string(&d).expect("json")).expect("write");
            path.display().to_string()
        };
        let with = |dynamics: String| AgentParams {
            filter: "bias,radius=0.05".into(),
            defense: "ball,radius=0.05".into(),
            filter_dynamics: dynamics,
            ..AgentParams::default()
        };
        let p = with(write("ok.json", 4));
        assert!(p.validate().is_ok());
        let d = defense(&p, 4).expect("prepared");
        assert!(d.filter.is_some() && d.ball.is_some());
        assert_eq!(
            d.label().expect("on"),
            "bias,radius=0.05,unit=raw,drift=0.1,rho=0.99,noise=0.05+ball,radius=0.05,unit=raw,agg=min,points=64"
        );
        let e = defense(&with(write("wide.json", 11)), 4).expect_err("width");
        assert!(e.to_string().contains("made for 11"), "{e}");
        let e = defense(&with(dir.join("absent.json").display().to_string()), 4);
        assert!(e.is_err(), "a missing file");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
