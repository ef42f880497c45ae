//! Episode boundaries: [`EpisodeInfo`], its MCAP metadata form, and the tracker the writer
//! uses to build one from the messages it sees (which also rebuilds, for a cut bag, the
//! episodes whose metadata record was lost: [`rebuild_episodes`]).

use std::collections::{BTreeMap, BTreeSet};

use rz_msgs::AnyMessage;
use serde::Serialize;

use crate::{BagError, RawMessage};

/// Name of the MCAP metadata record written at the end of every episode.
pub const EPISODE_METADATA_NAME: &str = "rz_episode";

/// One recorded episode, as stored in an `rz_episode` metadata record.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct EpisodeInfo {
    /// The `episode` field of the episode's messages.
    pub episode: u64,
    /// Log time (ns) of the episode's first message.
    pub start_ns: u64,
    /// Log time (ns) of the episode's last message.
    pub end_ns: u64,
    /// StepFeedback messages seen (steps taken).
    pub steps: u64,
    /// Messages of the episode written.
    pub messages: u64,
    /// `episode_return` of the last StepFeedback.
    pub episode_return: f64,
    /// The last StepFeedback said `terminated`.
    pub terminated: bool,
    /// The last StepFeedback said `truncated`.
    pub truncated: bool,
    /// Ended by a terminal StepFeedback (false: still open when the bag was finished).
    pub complete: bool,
    /// The distinct attacker modes seen in PerturbationInfo, comma separated (empty: none).
    pub attack_modes: String,
    /// The largest attacker `eps` seen.
    pub max_eps: f64,
    /// `header.frame_id` of the first Observation (the environment id).
    pub env: String,
    /// Rebuilt by the reader from the episode's messages because its `rz_episode` record was
    /// lost (a bag cut after the episode's last chunk). Never stored in a record, and left out
    /// of the JSON form when false.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub recovered: bool,
}

impl EpisodeInfo {
    /// Duration in seconds from the first to the last message.
    pub fn duration_s(&self) -> f64 {
        self.end_ns.saturating_sub(self.start_ns) as f64 * 1e-9
    }

    /// The metadata map of the record.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let pairs = [
            ("episode", self.episode.to_string()),
            ("start_ns", self.start_ns.to_string()),
            ("end_ns", self.end_ns.to_string()),
            ("steps", self.steps.to_string()),
            ("messages", self.messages.to_string()),
            // `{:?}` prints f64 with round-trip precision.
            ("return", format!("{:?}", self.episode_return)),
            ("terminated", self.terminated.to_string()),
            ("truncated", self.truncated.to_string()),
            ("complete", self.complete.to_string()),
            ("attack_modes", self.attack_modes.clone()),
            ("max_eps", format!("{:?}", self.max_eps)),
            ("env", self.env.clone()),
        ];
        pairs.into_iter().map(|(k, v)| (k.to_owned(), v)).collect()
    }

    /// Parses a metadata map written by [`Self::to_metadata`].
    pub fn from_metadata(map: &BTreeMap<String, String>) -> Result<Self, BagError> {
        fn get<T: std::str::FromStr>(
            map: &BTreeMap<String, String>,
            key: &'static str,
        ) -> Result<T, BagError> {
            let value = map.get(key);
            value
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| BagError::BadEpisodeMetadata {
                    key,
                    value: value.cloned(),
                })
        }
        Ok(Self {
            episode: get(map, "episode")?,
            start_ns: get(map, "start_ns")?,
            end_ns: get(map, "end_ns")?,
            steps: get(map, "steps")?,
            messages: get(map, "messages")?,
            episode_return: get(map, "return")?,
            terminated: get(map, "terminated")?,
            truncated: get(map, "truncated")?,
            complete: get(map, "complete")?,
            attack_modes: map.get("attack_modes").cloned().unwrap_or_default(),
            max_eps: get(map, "max_eps")?,
            env: map.get("env").cloned().unwrap_or_default(),
            recovered: false,
        })
    }
}

/// Builds [`EpisodeInfo`]s from the stream of written messages.
#[derive(Debug, Default)]
pub(crate) struct EpisodeTracker {
    open: BTreeMap<u64, (EpisodeInfo, BTreeSet<String>)>,
    closed: BTreeSet<u64>,
}

impl EpisodeTracker {
    /// Accounts one message; returns the episode it ended, if any.
    pub(crate) fn observe(&mut self, msg: &AnyMessage, log_time: u64) -> Option<EpisodeInfo> {
        let episode = msg.episode()?;
        if self.closed.contains(&episode) {
            return None;
        }
        let (info, modes) = self.open.entry(episode).or_insert_with(|| {
            let info = EpisodeInfo {
                episode,
                start_ns: log_time,
                end_ns: log_time,
                ..EpisodeInfo::default()
            };
            (info, BTreeSet::new())
        });
        info.start_ns = info.start_ns.min(log_time);
        info.end_ns = info.end_ns.max(log_time);
        info.messages += 1;
        let mut ended = false;
        match msg {
            AnyMessage::Observation(o) if info.env.is_empty() => {
                info.env.clone_from(&o.header.frame_id);
            }
            AnyMessage::PerturbationInfo(p) => {
                modes.insert(p.mode.clone());
                info.max_eps = info.max_eps.max(p.eps);
            }
            AnyMessage::StepFeedback(f) => {
                info.steps += 1;
                info.episode_return = f.episode_return;
                info.terminated = f.terminated;
                info.truncated = f.truncated;
                ended = f.terminated || f.truncated;
            }
            _ => {}
        }
        if ended {
            self.close(episode, true)
        } else {
            None
        }
    }

    /// Closes an open episode (`complete` says whether it ended normally).
    pub(crate) fn close(&mut self, episode: u64, complete: bool) -> Option<EpisodeInfo> {
        let (mut info, modes) = self.open.remove(&episode)?;
        self.closed.insert(episode);
        info.complete = complete;
        info.attack_modes = modes.into_iter().collect::<Vec<_>>().join(",");
        Some(info)
    }

    /// Episode ids still open.
    pub(crate) fn open_episodes(&self) -> Vec<u64> {
        self.open.keys().copied().collect()
    }
}

/// What [`rebuild_episodes`] found beyond the episodes with a record.
#[derive(Debug, Default)]
pub(crate) struct Rebuilt {
    /// Episodes ended by a terminal StepFeedback but without a record, in the order they ended,
    /// marked [`EpisodeInfo::recovered`].
    pub(crate) episodes: Vec<EpisodeInfo>,
    /// Episodes with messages but neither a record nor a terminal StepFeedback (cut mid-episode).
    pub(crate) unfinished: u64,
}

/// Re-runs the writer's episode tracking over `messages` (in file order, as the writer saw
/// them) for the episodes not in `listed` (those with a record), so a rebuilt episode gets the
/// fields its record would have had. Messages that do not decode carry no episode and are
/// skipped.
pub(crate) fn rebuild_episodes(messages: &[RawMessage], listed: &[EpisodeInfo]) -> Rebuilt {
    let listed: BTreeSet<u64> = listed.iter().map(|e| e.episode).collect();
    let mut tracker = EpisodeTracker::default();
    let mut out = Rebuilt::default();
    for m in messages {
        let Ok(msg) = m.decode() else { continue };
        if msg.episode().is_none_or(|e| listed.contains(&e)) {
            continue;
        }
        if let Some(mut info) = tracker.observe(&msg, m.log_time) {
            info.recovered = true;
            out.episodes.push(info);
        }
    }
    out.unfinished = tracker.open.len() as u64;
    out
}
