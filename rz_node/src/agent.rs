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

use rz_core::search::Model;
use rz_core::space::ActionSpace;
use rz_msgs::{
    Action, AgentDiagnostics, Header, Observation, PerturbationInfo, SearchInfo, StepFeedback,
};

use crate::error::NodeError;
use crate::fallback::{Fallback, FallbackPolicy, ObservationGate, Reject};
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
}

impl Default for AgentParams {
    fn default() -> Self {
        Self {
            checkpoint: "assets/cartpole_smuzero".into(),
            num_simulations: 50,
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
        }
    }
}

impl AgentParams {
    /// Checks values that serde cannot.
    pub fn validate(&self) -> Result<(), NodeError> {
        let bad = |m: String| Err(NodeError::Param(m));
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
        Ok(())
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

/// Runs the agent until Ctrl-C/SIGTERM (or `exit_after_idle_s`); returns the run's counters.
pub async fn run(p: AgentParams, id: &NodeIdentity) -> Result<AgentStats, NodeError> {
    p.validate()?;
    let topic = |n: &str| id.topic(n);
    let (obs_t, act_t, diag_t) = (
        topic(&p.observation_topic)?,
        topic(&p.action_topic)?,
        topic(&p.diagnostics_topic)?,
    );
    let info_t = if p.search_info_topic.is_empty() {
        None
    } else {
        Some(topic(&p.search_info_topic)?)
    };
    let loaded = crate::model::load(&p.checkpoint)?;
    let mut search_cfg = loaded.search.clone();
    if p.num_simulations > 0 {
        search_cfg.num_simulations = p.num_simulations;
    }
    search_cfg.validate()?;
    let space = loaded.model.action_space().clone();
    let obs_dim = loaded.model.spec().obs_dim;
    let head = if p.fallback == Fallback::PolicyHeadOnly {
        Some(crate::model::load(&p.checkpoint)?.model)
    } else {
        None
    };
    let worker = SearchWorker::spawn(loaded.model, search_cfg.clone(), p.seed);
    let mut fallback = FallbackPolicy::new(p.fallback, space.clone(), head);
    let mut gate = ObservationGate::new(obs_dim, p.max_obs_age_ms);
    let reliable = parse_reliability(&p.qos)?;

    let mut ros = id.start()?;
    let act_pub = ros.publisher::<Action>(&act_t, qos(reliable, 10))?;
    let diag_pub = ros.publisher::<AgentDiagnostics>(&diag_t, qos(reliable, 10))?;
    let info_pub = match &info_t {
        Some(t) => Some(ros.publisher::<SearchInfo>(t, qos(reliable, 10))?),
        None => None,
    };
    // Recording starts before the waits below, so the taps are matched by the time the
    // first observation arrives.
    let mut taps = Taps::new();
    let recorder = if p.record.is_empty() {
        None
    } else {
        let r = rz_bags::Recorder::create(&p.record, rz_bags::RecorderOptions::default())
            .map_err(|e| NodeError::Param(format!("record {}: {e}", p.record)))?;
        let r = Arc::new(r);
        let optional = |n: &str| -> Result<Option<TopicName>, NodeError> {
            if n.is_empty() {
                return Ok(None);
            }
            let t = topic(n)?;
            Ok((t != obs_t && t != act_t).then_some(t))
        };
        if let Some(t) = optional(&p.record_feedback_topic)? {
            taps.spawn::<StepFeedback>(&mut ros, &t, reliable, &r)?;
        }
        if let Some(t) = optional(&p.record_perturbation_topic)? {
            taps.spawn::<PerturbationInfo>(&mut ros, &t, reliable, &r)?;
        }
        if let Some(t) = optional(&p.record_clean_observation_topic)? {
            taps.spawn::<Observation>(&mut ros, &t, reliable, &r)?;
        }
        eprintln!(
            "[INFO] recording to {}: {obs_t}, {act_t}{}{}",
            p.record,
            info_t
                .as_ref()
                .map(|t| format!(", {t}"))
                .unwrap_or_default(),
            taps.topics()
                .iter()
                .map(|t| format!(", {t}"))
                .collect::<String>()
        );
        Some(r)
    };
    eprintln!(
        "[INFO] rz_agent: {} obs {obs_dim} sims {} deadline {} ms fallback {:?}; {obs_t} -> {act_t} (domain {})",
        p.checkpoint, search_cfg.num_simulations, p.deadline_ms, p.fallback, id.domain_id
    );
    if !within(
        p.wait_for_subscriber_s,
        act_pub.wait_for_subscription(&ros.node),
    )
    .await
    {
        eprintln!(
            "[WARN] no subscriber on {act_t} after {} s; going on",
            p.wait_for_subscriber_s
        );
    }
    let obs_sub = ros.subscription::<Observation>(&obs_t, qos(reliable, p.observation_depth))?;
    let mut stream = Box::pin(obs_sub.async_stream());

    let deadline = Duration::from_secs_f64(p.deadline_ms / 1e3);
    let mut stats = AgentStats::default();
    let mut lat = Latencies::new(100_000);
    let mut search_lat = Latencies::new(100_000);
    let mut log = RateLimitedLog::new(Duration::from_secs(5));
    let mut pending: Option<tokio::sync::oneshot::Receiver<Result<Outcome, String>>> = None;
    let mut last_obs = Instant::now();
    let mut silent = false;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(p.diagnostics_period_s));
    let stop = shutdown_signal();
    tokio::pin!(stop);

    loop {
        let msg = tokio::select! {
            _ = &mut stop => break,
            _ = tick.tick() => {
                let idle = last_obs.elapsed().as_secs_f64();
                if stats.observations > 0 && !silent && idle > p.sim_timeout_s {
                    silent = true;
                    stats.sim_silences += 1;
                    eprintln!("[WARN] no observation for {idle:.1} s (simulator gone?); still listening");
                }
                if p.exit_after_idle_s > 0.0 && idle > p.exit_after_idle_s {
                    eprintln!("[INFO] idle for {idle:.1} s: exiting");
                    break;
                }
                let d = diagnostics(&stats, &lat, &id.name);
                if diag_pub.publish(d).is_err() {
                    stats.publish_errors += 1;
                }
                continue;
            }
            m = stream.next() => m,
        };
        let obs = match msg {
            None => break,
            Some(Err(e)) => {
                log.warn("receive_error", &format!("{e:?}"));
                continue;
            }
            Some(Ok((obs, _info))) => obs,
        };
        let t0 = Instant::now();
        last_obs = t0;
        if let Some(r) = &recorder {
            r.record(obs_t.as_str(), obs.clone());
        }
        silent = false;
        stats.observations += 1;
        let (action, source, outcome) = match gate.check(&obs, crate::now_nanos()) {
            Err(r) => {
                *stats.rejected.entry(r.name()).or_default() += 1;
                log.warn(r.name(), &reject_text(r, &obs, obs_dim));
                let (a, s) = fallback.action(None);
                (a, s, None)
            }
            Ok(v) => {
                if let Some(rx) = pending.as_mut() {
                    match rx.try_recv() {
                        Err(tokio::sync::oneshot::error::TryRecvError::Empty) => {}
                        _ => pending = None,
                    }
                }
                if pending.is_some() {
                    stats.worker_busy += 1;
                    stats.deadline_misses += 1;
                    log.warn("worker_busy", "a late search is still running: fallback");
                    let (a, s) = fallback.action(Some(&v));
                    (a, s, None)
                } else {
                    match worker.submit(v.clone()) {
                        None => return Err(NodeError::Ros("search worker thread is gone".into())),
                        Some(mut rx) => match tokio::time::timeout(deadline, &mut rx).await {
                            Ok(Ok(Ok(out))) => {
                                (out.action.clone(), Action::SOURCE_SEARCH, Some(out))
                            }
                            Ok(Ok(Err(e))) => {
                                log.warn("search_error", &e);
                                let (a, s) = fallback.action(Some(&v));
                                (a, s, None)
                            }
                            Ok(Err(_)) => return Err(NodeError::Ros("search worker died".into())),
                            Err(_) => {
                                stats.deadline_misses += 1;
                                log.warn(
                                    "deadline_miss",
                                    &format!("search > {} ms: fallback", p.deadline_ms),
                                );
                                pending = Some(rx);
                                let (a, s) = fallback.action(Some(&v));
                                (a, s, None)
                            }
                        },
                    }
                }
            }
        };
        let ms = t0.elapsed().as_secs_f32() * 1e3;
        let msg = action.to_msg(&obs, source, ms);
        if let Some(r) = &recorder {
            r.record(act_t.as_str(), msg.clone());
        }
        fallback.published(&action);
        match act_pub.publish(msg) {
            Ok(()) => {
                stats.actions += 1;
                lat.push(ms);
                if source == Action::SOURCE_SEARCH {
                    stats.search_actions += 1;
                } else {
                    stats.fallback_actions += 1;
                }
            }
            Err(e) => {
                stats.publish_errors += 1;
                log.warn("publish_error", &format!("{e:?}"));
            }
        }
        if let Some(out) = &outcome {
            search_lat.push(out.search_ms);
        }
        if let (Some(out), Some(pubr)) = (outcome, info_pub.as_ref()) {
            let info = search_info(&obs, &out, &space, search_cfg.num_simulations);
            if let (Some(r), Some(t)) = (&recorder, &info_t) {
                r.record(t.as_str(), info.clone());
            }
            if pubr.publish(info).is_err() {
                stats.publish_errors += 1;
            }
        }
    }
    stats.latency_p50_ms = lat.quantile(0.5);
    stats.latency_p99_ms = lat.quantile(0.99);
    stats.latency_max_ms = lat.max();
    stats.search_p50_ms = search_lat.quantile(0.5);
    let _ = diag_pub.publish(diagnostics(&stats, &lat, &id.name));
    drop(stream);
    drop(obs_sub);
    stats.recorded_taps = taps.stop().await.into_iter().collect();
    ros.shutdown().await;
    drop(worker);
    if let Some(r) = recorder {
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
    }
    Ok(stats)
}

fn reject_text(r: Reject, obs: &Observation, obs_dim: usize) -> String {
    match r {
        Reject::WrongLength => format!(
            "observation length {} != {obs_dim} (episode {} step {}): fallback",
            obs.data.len(),
            obs.episode,
            obs.step
        ),
        _ => format!(
            "observation rejected (episode {} step {}): fallback",
            obs.episode, obs.step
        ),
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
    }
}
