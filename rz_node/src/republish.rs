//! Bag republishing on ROS 2 (`rz_republish`):
//! republishes a [`BagPlan`] (built by `rz_bags`, ROS-free) with the recorded relative timing
//! scaled by the rate, on one typed publisher per topic under its rz_msgs type. Recorded topic
//! names are absolute; `-r from:=to` remaps them like any node's names.
//!
//! Reliable publishers apply back-pressure (RustDDS blocks a write while the send window is
//! full): a message waits up to `publish_timeout_s` for room instead of being dropped, so
//! `rate: max` delivers everything to a reader that keeps up.

use std::collections::BTreeMap;
use std::future::Future;
use std::pin::Pin;
use std::time::Duration;

use ros2_client::error::WriteError;
use ros2_client::{Node, Publisher, QosProfile};
use rz_bags::TopicInfo;
use rz_bags::plan::{BagPlan, Rate, parse_episodes, schedule};
use rz_msgs::{
    Action, AgentDiagnostics, AnyMessage, Observation, PerturbationInfo, RosMessage, SearchInfo,
    StepFeedback,
};
use serde::{Deserialize, Deserializer, Serialize};
use tokio::time::Instant;

use crate::error::NodeError;
use crate::names::TopicName;
use crate::ros::{NodeIdentity, RosNode, parse_reliability, qos, shutdown_signal, within};
use crate::stats::quantile;

/// The republisher's parameters (ROS names; CLI flags `--rate`, `--topics`, `--episodes` set the
/// first three).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RepublishParams {
    /// Speed factor (1.0 recorded speed, 2.0 twice as fast) or `max`.
    #[serde(deserialize_with = "de_rate")]
    pub rate: Rate,
    /// Recorded topics to republish (a list, or one comma-separated string); empty: all.
    #[serde(deserialize_with = "de_topics")]
    pub topics: Vec<String>,
    /// Episodes to republish (a list, a number, or a string like `0,2-4`); empty: all.
    #[serde(deserialize_with = "de_episodes")]
    pub episodes: Vec<u64>,
    /// reliable | best_effort (all topics).
    pub qos: String,
    /// Keep-last history depth of each publisher.
    pub depth: usize,
    /// Wait up to this long for a subscriber on every republished topic before starting
    /// (0: start at once; messages published before discovery completes are lost).
    pub wait_for_subscribers_s: f64,
    /// Keep the publishers alive this long after the last message (reliable delivery of the
    /// tail) before exiting.
    pub linger_s: f64,
    /// How long one message may wait for room in a full reliable send window before it is
    /// counted as a publish error.
    pub publish_timeout_s: f64,
}

impl Default for RepublishParams {
    fn default() -> Self {
        Self {
            rate: Rate::Factor(1.0),
            topics: Vec::new(),
            episodes: Vec::new(),
            qos: "reliable".into(),
            depth: 100,
            wait_for_subscribers_s: 5.0,
            linger_s: 1.0,
            publish_timeout_s: 5.0,
        }
    }
}

impl RepublishParams {
    /// Checks values that serde cannot.
    pub fn validate(&self) -> Result<(), NodeError> {
        for (n, v) in [
            ("wait_for_subscribers_s", self.wait_for_subscribers_s),
            ("linger_s", self.linger_s),
            ("publish_timeout_s", self.publish_timeout_s),
        ] {
            if !(v.is_finite() && (0.0..=3600.0).contains(&v)) {
                return Err(NodeError::Param(format!("{n} {v} must be in 0..=3600")));
            }
        }
        if self.depth == 0 {
            return Err(NodeError::Param("depth must be >= 1".into()));
        }
        parse_reliability(&self.qos)?;
        Ok(())
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Scalar {
    Num(f64),
    Text(String),
}

fn de_rate<'de, D: Deserializer<'de>>(d: D) -> Result<Rate, D::Error> {
    let r = match Scalar::deserialize(d)? {
        Scalar::Num(x) => Rate::factor(x),
        Scalar::Text(s) => s.parse(),
    };
    r.map_err(serde::de::Error::custom)
}

#[derive(Deserialize)]
#[serde(untagged)]
enum ListOr<T> {
    List(Vec<T>),
    Num(u64),
    Text(String),
}

fn de_topics<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
    let items = match ListOr::<String>::deserialize(d)? {
        ListOr::List(v) => v,
        ListOr::Text(s) => vec![s],
        ListOr::Num(n) => return Err(serde::de::Error::custom(format!("topic {n}: not a name"))),
    };
    Ok(items
        .iter()
        .flat_map(|s| s.split(','))
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(str::to_owned)
        .collect())
}

fn de_episodes<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u64>, D::Error> {
    match ListOr::<u64>::deserialize(d)? {
        ListOr::List(v) => Ok(v),
        ListOr::Num(n) => Ok(vec![n]),
        ListOr::Text(s) if s.trim().is_empty() => Ok(Vec::new()),
        ListOr::Text(s) => parse_episodes(&s).map_err(serde::de::Error::custom),
    }
}

/// One output topic of a republishing.
#[derive(Clone, Debug, Serialize)]
pub struct TopicStats {
    /// The topic as recorded.
    pub recorded: String,
    /// Its ROS type.
    pub type_name: String,
    /// Messages of the plan on it.
    pub messages: u64,
    /// Messages published.
    pub published: u64,
}

/// What a republishing did (the exit summary).
#[derive(Clone, Debug, Default, Serialize)]
pub struct RepublishStats {
    /// The rate republished at.
    pub rate: String,
    /// Messages in the plan.
    pub messages: u64,
    /// Messages published.
    pub published: u64,
    /// Messages that could not be published (and why, first few).
    pub publish_errors: u64,
    /// The first publish errors.
    pub publish_error_samples: Vec<String>,
    /// Output topic -> counts.
    pub topics: BTreeMap<String, TopicStats>,
    /// Output topics that had no subscriber when publishing started.
    pub without_subscriber: Vec<String>,
    /// Recorded time from the first to the last message, s.
    pub recorded_span_s: f64,
    /// Wall time from the first to the last publish, s.
    pub wall_s: f64,
    /// Publish time minus scheduled time, median, ms.
    pub lag_p50_ms: f32,
    /// 99th percentile.
    pub lag_p99_ms: f32,
    /// Maximum.
    pub lag_max_ms: f32,
    /// Stopped early by Ctrl-C / SIGTERM.
    pub interrupted: bool,
}

/// Waits shorter than this before a message's due time sleep the thread, not the timer.
const FINE_WAIT: Duration = Duration::from_millis(2);

type WaitFuture<'a> = Pin<Box<dyn Future<Output = ()> + Send + 'a>>;

/// `rz_msgs/msg/X`, `rz_msgs/X` or `X` to `X`.
fn short_type(type_name: &str) -> Option<&str> {
    type_name
        .strip_prefix("rz_msgs/msg/")
        .or_else(|| type_name.strip_prefix("rz_msgs/"))
        .or((!type_name.contains('/')).then_some(type_name))
}

/// Publishes `m`, retrying while the reliable send window stays full up to `patience`.
async fn send<M: serde::Serialize>(
    p: &Publisher<M>,
    mut m: M,
    patience: Duration,
) -> Result<(), String> {
    let start = Instant::now();
    loop {
        match p.async_publish(m).await {
            Ok(()) => return Ok(()),
            Err(WriteError::WouldBlock { data }) if start.elapsed() < patience => m = data,
            Err(e) => return Err(e.to_string()),
        }
    }
}

macro_rules! any_publisher {
    ($($t:ident),* $(,)?) => {
        /// A publisher of one of the rz_msgs types.
        enum AnyPublisher {
            $($t(Publisher<$t>),)*
        }

        impl AnyPublisher {
            fn create(
                ros: &mut RosNode,
                type_name: &str,
                topic: &TopicName,
                q: QosProfile,
            ) -> Result<Self, NodeError> {
                match short_type(type_name) {
                    $(Some(<$t as RosMessage>::NAME) => Ok(Self::$t(ros.publisher::<$t>(topic, q)?)),)*
                    _ => Err(NodeError::Param(format!(
                        "{topic}: type {type_name} cannot be published (rz_msgs types only)"
                    ))),
                }
            }

            async fn publish(&self, m: AnyMessage, patience: Duration) -> Result<(), String> {
                match (self, m) {
                    $((Self::$t(p), AnyMessage::$t(m)) => send(p, m, patience).await,)*
                    (_, m) => Err(format!("a {} message on a topic of another type", m.type_name())),
                }
            }

            fn subscribers(&self, node: &Node) -> usize {
                match self {
                    $(Self::$t(p) => p.get_subscription_count(node),)*
                }
            }

            fn wait<'a>(&'a self, node: &'a Node) -> WaitFuture<'a> {
                match self {
                    $(Self::$t(p) => Box::pin(p.wait_for_subscription(node)),)*
                }
            }
        }
    };
}

any_publisher!(
    Observation,
    Action,
    StepFeedback,
    PerturbationInfo,
    SearchInfo,
    AgentDiagnostics
);

/// The republisher's publishers by recorded topic: the output topic and its publisher.
type Publishers = BTreeMap<String, (String, AnyPublisher)>;

/// Creates the publisher of each recorded topic on its output topic (the recorded name
/// remapped) with QoS `q`, and the topic's entry in `stats`.
fn create_publishers(
    ros: &mut RosNode,
    outputs: &[(&TopicInfo, TopicName)],
    q: &QosProfile,
    stats: &mut RepublishStats,
) -> Result<Publishers, NodeError> {
    let mut pubs = Publishers::new();
    for (t, out) in outputs {
        let publisher = AnyPublisher::create(ros, &t.type_name, out, q.clone())?;
        eprintln!(
            "[INFO] rz_republish: {} -> {out} [{}]",
            t.topic, t.type_name
        );
        stats.topics.insert(
            out.to_string(),
            TopicStats {
                recorded: t.topic.clone(),
                type_name: t.type_name.clone(),
                messages: t.message_count,
                published: 0,
            },
        );
        pubs.insert(t.topic.clone(), (out.to_string(), publisher));
    }
    Ok(pubs)
}

/// Waits up to `secs` for a subscriber on every output topic; returns (and warns about) the
/// output topics that still have none.
async fn wait_for_subscribers(node: &Node, pubs: &Publishers, secs: f64) -> Vec<String> {
    if secs > 0.0 {
        let waits = pubs.values().map(|(_, pb)| pb.wait(node));
        within(secs, async {
            futures::future::join_all(waits).await;
        })
        .await;
    }
    let without: Vec<String> = pubs
        .values()
        .filter(|(_, pb)| pb.subscribers(node) == 0)
        .map(|(out, _)| out.clone())
        .collect();
    if !without.is_empty() {
        eprintln!(
            "[WARN] rz_republish: no subscriber yet on {}; publishing anyway",
            without.join(", ")
        );
    }
    without
}

/// Waits until `due`: on the timer up to [`FINE_WAIT`] before it, on the thread for the rest.
/// `false` when `stop` completed first.
async fn wait_until<F: Future<Output = ()>>(due: Instant, stop: Pin<&mut F>) -> bool {
    if due > Instant::now() + FINE_WAIT {
        tokio::select! {
            biased;
            _ = stop => return false,
            _ = tokio::time::sleep_until(due - FINE_WAIT) => {}
        }
    }
    // The last stretch on the thread: tokio's timer ticks in whole milliseconds (jitter
    // of a step at 1 kHz), a thread sleep is good to ~0.1 ms.
    let rest = due.saturating_duration_since(Instant::now());
    if !rest.is_zero() {
        std::thread::sleep(rest);
    }
    true
}

impl RepublishStats {
    /// Counts the outcome of one publish on the output topic `out`.
    fn count(&mut self, out: &str, result: Result<(), String>) {
        match result {
            Ok(()) => {
                self.published += 1;
                if let Some(t) = self.topics.get_mut(out) {
                    t.published += 1;
                }
            }
            Err(e) => {
                self.publish_errors += 1;
                if self.publish_error_samples.len() < 5 {
                    self.publish_error_samples.push(format!("{out}: {e}"));
                }
            }
        }
    }
}

/// Publishes the messages of `plan` at their scheduled times (the recorded timing scaled by
/// `p.rate`) until the end or `stop`; fills the counts, lags and wall time of `stats`.
async fn publish_plan<F: Future<Output = ()>>(
    plan: BagPlan,
    p: &RepublishParams,
    pubs: &Publishers,
    mut stop: Pin<&mut F>,
    stats: &mut RepublishStats,
) {
    let offsets = schedule(&plan.log_times(), p.rate);
    let patience = Duration::from_secs_f64(p.publish_timeout_s);
    let mut lags = Vec::with_capacity(plan.messages.len());
    let start = Instant::now();
    let mut last_publish = start;
    for (m, offset) in plan.messages.into_iter().zip(offsets) {
        let due = start + offset;
        if !wait_until(due, stop.as_mut()).await {
            stats.interrupted = true;
            break;
        }
        lags.push(due.elapsed().as_secs_f32() * 1e3);
        let Some((out, publisher)) = pubs.get(&m.topic) else {
            continue;
        };
        let result = tokio::select! {
            biased;
            _ = stop.as_mut() => { stats.interrupted = true; break; }
            r = publisher.publish(m.message, patience) => r,
        };
        last_publish = Instant::now();
        stats.count(out, result);
    }
    stats.wall_s = last_publish.duration_since(start).as_secs_f64();
    stats.lag_p50_ms = quantile(&lags, 0.5);
    stats.lag_p99_ms = quantile(&lags, 0.99);
    stats.lag_max_ms = quantile(&lags, 1.0);
}

/// Republishes `plan` until its end (or Ctrl-C/SIGTERM) as the node `id`.
pub async fn run(
    plan: BagPlan,
    p: &RepublishParams,
    id: &NodeIdentity,
) -> Result<RepublishStats, NodeError> {
    p.validate()?;
    let reliable = parse_reliability(&p.qos)?;
    let mut stats = RepublishStats {
        rate: p.rate.to_string(),
        messages: plan.messages.len() as u64,
        recorded_span_s: plan.span_s(),
        ..RepublishStats::default()
    };
    // Names first: a bad remapping fails before DDS starts.
    let mut outputs = Vec::new();
    for t in &plan.topics {
        let out = id.topic(&t.topic)?;
        outputs.push((t, out));
    }
    let mut ros = id.start()?;
    let pubs = create_publishers(&mut ros, &outputs, &qos(reliable, p.depth), &mut stats)?;
    stats.without_subscriber =
        wait_for_subscribers(&ros.node, &pubs, p.wait_for_subscribers_s).await;

    let stop = shutdown_signal();
    tokio::pin!(stop);
    publish_plan(plan, p, &pubs, stop.as_mut(), &mut stats).await;
    if !stats.interrupted && p.linger_s > 0.0 {
        tokio::select! {
            _ = &mut stop => stats.interrupted = true,
            _ = tokio::time::sleep(Duration::from_secs_f64(p.linger_s)) => {}
        }
    }
    drop(pubs);
    ros.shutdown().await;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_accept_numbers_strings_and_lists() {
        let p: RepublishParams =
            serde_yaml::from_str("rate: max\ntopics: /a,/b\nepisodes: 0,2-3\n").expect("yaml");
        assert_eq!(p.rate, Rate::Max);
        assert_eq!(p.topics, vec!["/a", "/b"]);
        assert_eq!(p.episodes, vec![0, 2, 3]);
        let p: RepublishParams =
            serde_yaml::from_str("rate: 2\ntopics: [/a, /c]\nepisodes: 4\n").expect("yaml");
        assert_eq!(p.rate, Rate::Factor(2.0));
        assert_eq!(p.topics, vec!["/a", "/c"]);
        assert_eq!(p.episodes, vec![4]);
        let p: RepublishParams = serde_yaml::from_str("episodes: [1, 5]\n").expect("yaml");
        assert_eq!(p.episodes, vec![1, 5]);
        assert!(p.validate().is_ok());
        for bad in [
            "rate: 0",
            "rate: -2",
            "rate: fast",
            "episodes: 3-1",
            "topics: 5",
            "colour: red",
        ] {
            assert!(
                serde_yaml::from_str::<RepublishParams>(bad).is_err(),
                "{bad}"
            );
        }
        let bad = RepublishParams {
            qos: "sometimes".into(),
            ..RepublishParams::default()
        };
        assert!(bad.validate().is_err());
        assert_eq!(short_type("rz_msgs/msg/Action"), Some("Action"));
        assert_eq!(short_type("Action"), Some("Action"));
        assert_eq!(short_type("std_msgs/msg/String"), None);
    }
}
