//! The ROS-free half of republishing a bag: what to republish and when.
//!
//! - [`BagPlan::load`] selects messages by topic and episode, decodes them into typed
//!   [`AnyMessage`]s, orders them by log time and collects the damage it met (a summary that
//!   had to be recovered, damaged chunks, undecodable payloads) so the caller can republish
//!   what survived and report the rest.
//! - [`schedule`] turns recorded log times and a [`Rate`] into publish offsets.
//!
//! The publishing side (ROS 2, ros2-client) is `rz_republish` in the `rz_node` crate, so
//! this crate stays free of ROS.

use std::collections::BTreeSet;
use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use rz_msgs::AnyMessage;
use serde::Serialize;

use crate::{BagError, BagReader, EpisodeInfo, Recovery, TopicInfo};

/// Republishing speed: a factor of the recorded speed, or as fast as possible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// `2.0` plays twice as fast as recorded; finite and > 0.
    Factor(f64),
    /// No waiting between messages.
    Max,
}

impl Default for Rate {
    fn default() -> Self {
        Self::Factor(1.0)
    }
}

impl Rate {
    /// A factor rate, checked: finite and > 0.
    pub fn factor(x: f64) -> Result<Self, BagError> {
        if x.is_finite() && x > 0.0 {
            Ok(Self::Factor(x))
        } else {
            Err(BagError::BadArgument {
                what: "rate",
                value: x.to_string(),
                reason: "must be a finite number > 0, or `max`".into(),
            })
        }
    }
}

impl FromStr for Rate {
    type Err = BagError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        if t.eq_ignore_ascii_case("max") {
            return Ok(Self::Max);
        }
        match t.parse::<f64>() {
            Ok(x) => Self::factor(x).map_err(|_| BagError::BadArgument {
                what: "rate",
                value: s.to_owned(),
                reason: "must be a finite number > 0, or `max`".into(),
            }),
            Err(_) => Err(BagError::BadArgument {
                what: "rate",
                value: s.to_owned(),
                reason: "expected a number such as 1.0 or 2, or `max`".into(),
            }),
        }
    }
}

impl fmt::Display for Rate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Factor(x) => write!(f, "{x}"),
            Self::Max => f.write_str("max"),
        }
    }
}

impl Serialize for Rate {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Factor(x) => s.serialize_f64(*x),
            Self::Max => s.serialize_str("max"),
        }
    }
}

/// Publish offsets from the start of publishing: `(t_i - min t) / rate`, all zero at
/// [`Rate::Max`]. Offsets keep the input order; sorted input gives sorted offsets.
pub fn schedule(log_times: &[u64], rate: Rate) -> Vec<Duration> {
    let Some(&t0) = log_times.iter().min() else {
        return Vec::new();
    };
    log_times
        .iter()
        .map(|&t| match rate {
            Rate::Max => Duration::ZERO,
            // f64 keeps ns exact up to 2^53 ns (104 days); `as` saturates the rest.
            Rate::Factor(x) => Duration::from_nanos(((t - t0) as f64 / x).round() as u64),
        })
        .collect()
}

/// Parses an episode list such as `3`, `0,2` or `1-4,7` (ranges inclusive).
pub fn parse_episodes(spec: &str) -> Result<Vec<u64>, BagError> {
    let bad = |reason: &str| BagError::BadArgument {
        what: "episode list",
        value: spec.to_owned(),
        reason: reason.to_owned(),
    };
    let mut out = BTreeSet::new();
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |s: &str| {
            s.trim()
                .parse::<u64>()
                .map_err(|_| bad("expected episode numbers like 3, 0,2 or 1-4"))
        };
        match part.split_once('-') {
            None => {
                out.insert(num(part)?);
            }
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(bad("a range must go up (1-4, not 4-1)"));
                }
                if b - a > 1_000_000 {
                    return Err(bad("range longer than a million episodes"));
                }
                out.extend(a..=b);
            }
        }
    }
    if out.is_empty() {
        return Err(bad("no episode given"));
    }
    Ok(out.into_iter().collect())
}

/// What to republish: topics (all rz_msgs topics when empty) and episodes (all when empty). With
/// episodes, a message is kept when its `episode` field is selected; messages without one
/// (AgentDiagnostics) when their log time lies inside a selected episode's recorded window.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Selection {
    /// Topics as recorded (a missing leading `/` is added).
    pub topics: Vec<String>,
    /// Episode numbers.
    pub episodes: Vec<u64>,
}

/// One message to republish.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedMessage {
    /// The recorded topic.
    pub topic: String,
    /// Its log time in ns.
    pub log_time: u64,
    /// The decoded message.
    pub message: AnyMessage,
}

/// The messages of a bag to republish, in publishing order, and what was left out.
#[derive(Debug, Clone, Default)]
pub struct BagPlan {
    /// Messages sorted by log time (ties keep file order).
    pub messages: Vec<PlannedMessage>,
    /// The planned topics with their types; `message_count` counts the plan's messages.
    pub topics: Vec<TopicInfo>,
    /// Topics left out because their type is not an rz_msgs type.
    pub skipped_topics: Vec<TopicInfo>,
    /// Set when the bag's summary was unusable and the bag was read by a recovery scan.
    pub recovery: Option<Recovery>,
    /// Everything that could not be republished, one line each (damaged chunks, bad payloads,
    /// and the recovery scan's stop reason).
    pub damage: Vec<String>,
}

impl BagPlan {
    /// Reads the selection from `bag`. Unknown topics and episodes, and topics of foreign
    /// types that were asked for by name, are errors; damage is collected, not fatal.
    pub fn load(bag: &BagReader, selection: &Selection) -> Result<Self, BagError> {
        let (topics, skipped_topics) = select_topics(&bag.topics(), &selection.topics)?;
        let mut plan = Self {
            recovery: bag.recovery().cloned(),
            topics,
            skipped_topics,
            ..Self::default()
        };
        let episodes = select_episodes(bag, &selection.episodes)?;
        let (start, end) = episode_window(episodes.as_deref());
        let names: Vec<&str> = plan.topics.iter().map(|t| t.topic.as_str()).collect();
        // An empty topic list would read every topic: none selected means nothing to read.
        let (raw, bad_chunks) = if names.is_empty() {
            (Vec::new(), Vec::new())
        } else {
            bag.messages_between_salvaged(&names, start, end)
        };
        plan.damage
            .extend(plan.recovery.as_ref().map(recovery_damage));
        plan.damage.extend(bad_chunks.iter().map(|e| e.to_string()));
        for m in raw {
            let message = match m.decode() {
                Ok(msg) => msg,
                Err(e) => {
                    plan.damage.push(e.to_string());
                    continue;
                }
            };
            if let Some(eps) = &episodes
                && !in_episodes(eps, &message, m.log_time)
            {
                continue;
            }
            plan.messages.push(PlannedMessage {
                topic: m.topic,
                log_time: m.log_time,
                message,
            });
        }
        plan.messages.sort_by_key(|m| m.log_time);
        for t in &mut plan.topics {
            t.message_count = plan.messages.iter().filter(|m| m.topic == t.topic).count() as u64;
        }
        Ok(plan)
    }

    /// The log times, in publishing order (the input of [`schedule`]).
    pub fn log_times(&self) -> Vec<u64> {
        self.messages.iter().map(|m| m.log_time).collect()
    }

    /// Recorded time from the first to the last message, in seconds.
    pub fn span_s(&self) -> f64 {
        match (self.messages.first(), self.messages.last()) {
            (Some(a), Some(b)) => b.log_time.saturating_sub(a.log_time) as f64 * 1e-9,
            _ => 0.0,
        }
    }
}

/// The topics to republish out of `all` (the bag's), in the order asked for, and the foreign
/// ones left out. No `wanted` topic: every rz_msgs topic, the rest left out. Otherwise each
/// wanted one (a missing leading `/` added), an error when it is unknown or of a foreign type.
fn select_topics(
    all: &[TopicInfo],
    wanted: &[String],
) -> Result<(Vec<TopicInfo>, Vec<TopicInfo>), BagError> {
    let publishable = |t: &TopicInfo| AnyMessage::schema_text_of(&t.type_name).is_some();
    if wanted.is_empty() {
        return Ok(all.iter().cloned().partition(publishable));
    }
    let mut topics: Vec<TopicInfo> = Vec::new();
    for want in wanted {
        let want = if want.starts_with('/') {
            want.clone()
        } else {
            format!("/{want}")
        };
        let Some(t) = all.iter().find(|t| t.topic == want) else {
            return Err(BagError::UnknownTopic {
                topic: want,
                known: join(all.iter().map(|t| t.topic.as_str())),
            });
        };
        if !publishable(t) {
            return Err(BagError::UnknownSchema {
                topic: t.topic.clone(),
                schema: t.type_name.clone(),
            });
        }
        if !topics.contains(t) {
            topics.push(t.clone());
        }
    }
    Ok((topics, Vec::new()))
}

/// The log-time window `(start, end)` in ns to read: everything without an episode filter,
/// else from the earliest selected episode's start to the latest one's end.
fn episode_window(episodes: Option<&[EpisodeInfo]>) -> (u64, u64) {
    match episodes {
        None => (0, u64::MAX),
        Some(e) => (
            e.iter().map(|e| e.start_ns).min().unwrap_or(0),
            e.iter().map(|e| e.end_ns).max().unwrap_or(0),
        ),
    }
}

/// The damage line of a bag read by recovery.
fn recovery_damage(r: &Recovery) -> String {
    format!(
        "summary unusable ({}); recovered {} complete chunks{}",
        r.summary_problem,
        r.complete_chunks,
        r.stopped_by
            .as_ref()
            .map(|s| format!(", scan stopped: {s}"))
            .unwrap_or_default()
    )
}

/// Whether `message`, logged at `log_time` ns, belongs to one of `episodes`: by its
/// `episode` field, or for a message without one by its log time.
fn in_episodes(episodes: &[EpisodeInfo], message: &AnyMessage, log_time: u64) -> bool {
    match message.episode() {
        Some(n) => episodes.iter().any(|e| e.episode == n),
        None => episodes
            .iter()
            .any(|e| (e.start_ns..=e.end_ns).contains(&log_time)),
    }
}

/// The recorded episodes asked for (`None`: no episode filter).
fn select_episodes(bag: &BagReader, wanted: &[u64]) -> Result<Option<Vec<EpisodeInfo>>, BagError> {
    if wanted.is_empty() {
        return Ok(None);
    }
    let recorded = bag.episodes()?;
    let mut out = Vec::new();
    for &n in wanted {
        let Some(e) = recorded.iter().find(|e| e.episode == n) else {
            return Err(BagError::UnknownEpisode {
                episode: n,
                known: join(recorded.iter().map(|e| e.episode.to_string())),
            });
        };
        out.push(e.clone());
    }
    Ok(Some(out))
}

fn join<S: AsRef<str>>(items: impl Iterator<Item = S>) -> String {
    let v: Vec<String> = items.map(|s| s.as_ref().to_owned()).collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: &[u64]) -> Vec<Duration> {
        v.iter().map(|&x| Duration::from_millis(x)).collect()
    }

    #[test]
    fn schedule_scales_relative_log_times() {
        let t0 = 1_700_000_000_000_000_000u64;
        let times = [t0, t0 + 10_000_000, t0 + 10_000_000, t0 + 1_000_000_000];
        assert_eq!(schedule(&times, Rate::Factor(1.0)), ms(&[0, 10, 10, 1000]));
        assert_eq!(schedule(&times, Rate::Factor(2.0)), ms(&[0, 5, 5, 500]));
        assert_eq!(schedule(&times, Rate::Factor(0.5)), ms(&[0, 20, 20, 2000]));
        assert_eq!(schedule(&times, Rate::Max), ms(&[0, 0, 0, 0]));
        assert!(schedule(&[], Rate::Factor(1.0)).is_empty());
        // Exact to the nanosecond at rate 1; relative to the earliest time, whatever its index.
        assert_eq!(
            schedule(&[t0 + 7, t0], Rate::Factor(1.0)),
            vec![Duration::from_nanos(7), Duration::ZERO]
        );
        // Hours of recording stay exact to well under a microsecond.
        let hour = 3_600_000_000_000u64;
        let long = schedule(&[t0, t0 + 10 * hour + 1_234], Rate::Factor(3.0));
        let want = (10 * hour + 1_234) as f64 / 3.0;
        assert!((long[1].as_nanos() as f64 - want).abs() < 1_000.0);
    }

    #[test]
    fn rates_parse_and_reject() {
        assert_eq!("1.0".parse::<Rate>().ok(), Some(Rate::Factor(1.0)));
        assert_eq!("2".parse::<Rate>().ok(), Some(Rate::Factor(2.0)));
        assert_eq!(" MAX ".parse::<Rate>().ok(), Some(Rate::Max));
        for bad in ["0", "-1", "nan", "inf", "", "fast", "1.0x"] {
            let e = bad.parse::<Rate>().expect_err(bad).to_string();
            assert!(e.contains("rate"), "{bad}: {e}");
        }
        assert!(Rate::factor(0.0).is_err());
        assert_eq!(Rate::Max.to_string(), "max");
    }

    #[test]
    fn episode_lists() {
        assert_eq!(parse_episodes("3").ok(), Some(vec![3]));
        assert_eq!(parse_episodes("4,0, 2").ok(), Some(vec![0, 2, 4]));
        assert_eq!(parse_episodes("1-3,7,2").ok(), Some(vec![1, 2, 3, 7]));
        for bad in ["", ",", "a", "3-1", "1-", "-2", "0-99999999999"] {
            assert!(parse_episodes(bad).is_err(), "{bad:?}");
        }
    }
}
