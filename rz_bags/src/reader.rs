//! [`BagReader`]: reads a bag through its summary (chunk, channel and metadata indexes), or,
//! when the summary is missing or damaged, through a recovery scan of the complete chunks.
//! The whole file is held in memory.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::Summary;
use mcap::records::{ChunkIndex, Record};
use rz_msgs::{AnyMessage, RosMessage};
use serde::Serialize;

use crate::chunk::chunk_records;
use crate::guard;
use crate::scan::{Scan, scan};
use crate::{BagError, EPISODE_METADATA_NAME, EpisodeInfo};

/// One message as stored: topic, type, times and CDR payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    /// The channel's topic.
    pub topic: String,
    /// The schema name, e.g. `rz_msgs/msg/Observation`.
    pub type_name: String,
    /// The message's sequence number.
    pub sequence: u32,
    /// Log time in ns (when the recorder received it).
    pub log_time: u64,
    /// Publish time in ns (the header stamp).
    pub publish_time: u64,
    /// CDR bytes, encapsulation header first.
    pub data: Vec<u8>,
}

impl RawMessage {
    /// Decodes the payload by its type name.
    pub fn decode(&self) -> Result<AnyMessage, BagError> {
        AnyMessage::from_cdr(&self.type_name, &self.data).map_err(|source| self.error(source))
    }

    /// Decodes the payload as `M` (checking the type name).
    pub fn decode_as<M: RosMessage>(&self) -> Result<M, BagError> {
        if self.type_name != M::type_name() {
            return Err(BagError::UnknownSchema {
                topic: self.topic.clone(),
                schema: self.type_name.clone(),
            });
        }
        M::from_cdr(&self.data).map_err(|source| self.error(source))
    }

    fn error(&self, source: rz_msgs::MsgError) -> BagError {
        BagError::Decode {
            topic: self.topic.clone(),
            sequence: self.sequence,
            log_time: self.log_time,
            source,
        }
    }
}

/// A topic in a bag.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Schema name.
    pub type_name: String,
    /// Messages on the topic.
    pub message_count: u64,
}

/// Why and how much of a bag was recovered without its summary.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Recovery {
    /// Why the summary could not be used.
    pub summary_problem: String,
    /// What ended the scan (a truncated or damaged record), if anything.
    pub stopped_by: Option<String>,
    /// Complete chunks recovered.
    pub complete_chunks: u64,
    /// Episodes whose `rz_episode` record was lost but whose messages survived up to a
    /// terminal StepFeedback: rebuilt from their messages, listed by [`BagReader::episodes`]
    /// and marked [`EpisodeInfo::recovered`].
    pub recovered_episodes: u64,
    /// Episodes with surviving messages but neither a record nor a terminal StepFeedback (cut
    /// mid-episode): not listed by [`BagReader::episodes`].
    pub unfinished_episodes: u64,
}

enum Source {
    Indexed(Box<Summary>),
    Recovered(Box<Scan>, Recovery),
}

/// A bag opened for reading.
pub struct BagReader {
    bytes: Vec<u8>,
    source: Source,
}

impl BagReader {
    /// Reads the file at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| BagError::io(path, e))?;
        Ok(Self::from_bytes(bytes))
    }

    /// Uses the summary when it is readable, else recovers by scanning. Never fails: a file
    /// that is not MCAP at all yields an empty recovered bag whose [`Recovery`] says why.
    pub fn from_bytes(bytes: Vec<u8>) -> Self {
        let problem = match check_summary(&bytes)
            .and_then(|()| Summary::read(&bytes).map_err(|e| e.to_string()))
        {
            Ok(Some(s)) if !s.chunk_indexes.is_empty() || s.channels.is_empty() => {
                return Self {
                    bytes,
                    source: Source::Indexed(Box::new(s)),
                };
            }
            Ok(Some(_)) => "summary has channels but no chunk index".to_owned(),
            Ok(None) => "no summary section".to_owned(),
            Err(e) => e,
        };
        let scanned = scan(&bytes);
        let recovery = Recovery {
            summary_problem: problem,
            stopped_by: scanned.stopped_by.clone(),
            complete_chunks: scanned.complete_chunks,
            recovered_episodes: scanned.recovered_episodes,
            unfinished_episodes: scanned.unfinished_episodes,
        };
        Self {
            bytes,
            source: Source::Recovered(Box::new(scanned), recovery),
        }
    }

    /// `Some` when the bag was read by a recovery scan instead of its summary.
    pub fn recovery(&self) -> Option<&Recovery> {
        match &self.source {
            Source::Indexed(_) => None,
            Source::Recovered(_, r) => Some(r),
        }
    }

    /// Size of the file in bytes.
    pub fn file_size(&self) -> u64 {
        self.bytes.len() as u64
    }

    /// Topics with their types and message counts, sorted by topic.
    pub fn topics(&self) -> Vec<TopicInfo> {
        let mut out = BTreeMap::new();
        match &self.source {
            Source::Indexed(s) => {
                let counts = s.stats.as_ref().map(|st| &st.channel_message_counts);
                for (id, c) in &s.channels {
                    let n = counts.and_then(|m| m.get(id)).copied().unwrap_or(0);
                    let type_name = c
                        .schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default();
                    add_topic(&mut out, &c.topic, type_name, n);
                }
            }
            Source::Recovered(scan, _) => {
                let mut counts: BTreeMap<&str, u64> = BTreeMap::new();
                for m in &scan.messages {
                    *counts.entry(&m.topic).or_default() += 1;
                }
                for (topic, type_name) in scan.channels.values() {
                    let n = counts.get(topic.as_str()).copied().unwrap_or(0);
                    add_topic(&mut out, topic, type_name.clone(), n);
                }
            }
        }
        out.into_values().collect()
    }

    /// Log times (ns) of the first and last message, if any.
    pub fn time_range(&self) -> Option<(u64, u64)> {
        match &self.source {
            Source::Indexed(s) => {
                let st = s.stats.as_ref()?;
                (st.message_count > 0).then_some((st.message_start_time, st.message_end_time))
            }
            Source::Recovered(scan, _) => {
                let times = scan.messages.iter().map(|m| m.log_time);
                Some((times.clone().min()?, times.max()?))
            }
        }
    }

    /// The recorded episodes, in file order, from the metadata index (no scan). A bag read by
    /// recovery lists the episodes whose record survived, then those whose record was cut off
    /// but whose messages survived up to a terminal StepFeedback, rebuilt from the messages
    /// and marked [`EpisodeInfo::recovered`] (counted in [`Recovery::recovered_episodes`]);
    /// an episode cut mid-way without a record is not listed, as before.
    pub fn episodes(&self) -> Result<Vec<EpisodeInfo>, BagError> {
        match &self.source {
            Source::Indexed(s) => s
                .metadata_indexes
                .iter()
                .filter(|i| i.name == EPISODE_METADATA_NAME)
                .map(|i| EpisodeInfo::from_metadata(&read_metadata(&self.bytes, i)?.metadata))
                .collect(),
            Source::Recovered(scan, _) => Ok(scan.episodes.clone()),
        }
    }

    /// Messages in file order whose topic is in `topics` (all when empty) and whose log time
    /// is in `[start_ns, end_ns]`. Only chunks overlapping the range are decompressed. The
    /// first damaged chunk is an error.
    pub fn messages_between(
        &self,
        topics: &[&str],
        start_ns: u64,
        end_ns: u64,
    ) -> Result<Vec<RawMessage>, BagError> {
        let mut first = None;
        let out = self.read_between(topics, start_ns, end_ns, &mut |e| {
            first.get_or_insert(e);
            false
        });
        match first {
            Some(e) => Err(e),
            None => Ok(out),
        }
    }

    /// Like [`BagReader::messages_between`], but a damaged indexed chunk is skipped and
    /// returned beside the messages of every intact chunk (for republishing what survives).
    pub fn messages_between_salvaged(
        &self,
        topics: &[&str],
        start_ns: u64,
        end_ns: u64,
    ) -> (Vec<RawMessage>, Vec<BagError>) {
        let mut errors = Vec::new();
        let out = self.read_between(topics, start_ns, end_ns, &mut |e| {
            errors.push(e);
            true
        });
        (out, errors)
    }

    /// The chunk walk of both: `on_bad` gets each damaged chunk's error and says whether to
    /// go on.
    fn read_between(
        &self,
        topics: &[&str],
        start_ns: u64,
        end_ns: u64,
        on_bad: &mut dyn FnMut(BagError) -> bool,
    ) -> Vec<RawMessage> {
        let keep = |topic: &str, t: u64| {
            (topics.is_empty() || topics.contains(&topic)) && (start_ns..=end_ns).contains(&t)
        };
        match &self.source {
            Source::Recovered(scan, _) => scan
                .messages
                .iter()
                .filter(|m| keep(&m.topic, m.log_time))
                .cloned()
                .collect(),
            Source::Indexed(s) => {
                let mut chunks: Vec<_> = s
                    .chunk_indexes
                    .iter()
                    .filter(|c| c.message_start_time <= end_ns && c.message_end_time >= start_ns)
                    .collect();
                chunks.sort_by_key(|c| c.chunk_start_offset);
                let mut out = Vec::new();
                for chunk in chunks {
                    match indexed_chunk(s, &self.bytes, chunk) {
                        Ok(msgs) => {
                            out.extend(msgs.into_iter().filter(|m| keep(&m.topic, m.log_time)));
                        }
                        Err(e) => {
                            if !on_bad(e) {
                                break;
                            }
                        }
                    }
                }
                out
            }
        }
    }

    /// All messages on `topics` (all topics when empty), in file order.
    pub fn messages(&self, topics: &[&str]) -> Result<Vec<RawMessage>, BagError> {
        self.messages_between(topics, 0, u64::MAX)
    }

    /// The messages of one episode (its log-time window) on `topics` (all when empty),
    /// reading only the chunks that overlap the episode.
    pub fn episode_messages(
        &self,
        episode: &EpisodeInfo,
        topics: &[&str],
    ) -> Result<Vec<RawMessage>, BagError> {
        self.messages_between(topics, episode.start_ns, episode.end_ns)
    }
}

/// Checks the footer's summary CRC (MCAP readers may skip this; a damaged index would
/// otherwise point at the wrong chunks; a CRC of 0 means none was written), then the length
/// prefixes of every summary record ([`guard::check_records`]: `mcap` would reserve whatever
/// a damaged record declares).
fn check_summary(bytes: &[u8]) -> Result<(), String> {
    let footer = mcap::read::footer(bytes).map_err(|e| e.to_string())?;
    if footer.summary_start == 0 {
        return Ok(());
    }
    // Covered: summary start up to the footer's CRC field (before the CRC and end magic).
    let end = bytes.len().saturating_sub(8 + 4);
    let start = usize::try_from(footer.summary_start)
        .ok()
        .filter(|&start| start >= 8 && start <= end)
        .ok_or_else(|| mcap::McapError::BadFooter.to_string())?;
    if footer.summary_crc != 0 {
        let crc = crc32fast::hash(&bytes[start..end]);
        if crc != footer.summary_crc {
            return Err(mcap::McapError::BadSummaryCrc {
                saved: footer.summary_crc,
                calculated: crc,
            }
            .to_string());
        }
    }
    // The summary records and the footer record, up to the end magic.
    guard::check_records(bytes, start, bytes.len() - 8).map_err(|e| format!("summary {e}"))
}

/// The metadata record a metadata index points at, checked before `mcap` parses it (the
/// index's offset and length are untrusted: `mcap::read::metadata` adds them unchecked).
fn read_metadata(
    bytes: &[u8],
    index: &mcap::records::MetadataIndex,
) -> Result<mcap::records::Metadata, BagError> {
    let bad = || BagError::Mcap(mcap::McapError::BadIndex);
    let start = usize::try_from(index.offset).map_err(|_| bad())?;
    let end = usize::try_from(index.length)
        .ok()
        .and_then(|n| start.checked_add(n))
        .filter(|&end| end <= bytes.len())
        .ok_or_else(bad)?;
    let record = guard::record_at(bytes, start, end)
        .map_err(|reason| BagError::BadChunk {
            offset: index.offset,
            reason: format!("metadata {reason}"),
        })?
        .filter(|r| r.opcode == mcap::records::op::METADATA && r.end() == end)
        .ok_or_else(bad)?;
    match mcap::parse_record(record.opcode, record.body)? {
        Record::Metadata(m) => Ok(m),
        _ => Err(bad()),
    }
}

/// The messages of one indexed chunk, decoded with [`chunk_records`].
fn indexed_chunk(
    summary: &Summary,
    bytes: &[u8],
    index: &ChunkIndex,
) -> Result<Vec<RawMessage>, BagError> {
    let offset = index.chunk_start_offset;
    let bad = |reason: String| BagError::BadChunk { offset, reason };
    let record = usize::try_from(offset)
        .ok()
        .zip(usize::try_from(index.chunk_length).ok())
        .and_then(|(start, len)| bytes.get(start..start.checked_add(len)?))
        .ok_or_else(|| {
            bad(format!(
                "index points past the file ({} bytes)",
                bytes.len()
            ))
        })?;
    let (&op, body) = record
        .split_first()
        .filter(|(op, body)| **op == mcap::records::op::CHUNK && body.len() >= 8)
        .ok_or_else(|| bad("index does not point at a chunk record".into()))?;
    guard::check_record(op, &body[8..]).map_err(bad)?;
    let Record::Chunk { header, data } = mcap::parse_record(op, &body[8..])? else {
        return Err(bad("index does not point at a chunk record".into()));
    };
    let mut out = Vec::new();
    for record in chunk_records(offset, &header, &data)? {
        let Record::Message { header, data } = record else {
            continue;
        };
        let channel = summary.channels.get(&header.channel_id).ok_or_else(|| {
            bad(format!(
                "message {} on unknown channel {}",
                header.sequence, header.channel_id
            ))
        })?;
        out.push(RawMessage {
            topic: channel.topic.clone(),
            type_name: channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            sequence: header.sequence,
            log_time: header.log_time,
            publish_time: header.publish_time,
            data: data.into_owned(),
        });
    }
    Ok(out)
}

fn add_topic(out: &mut BTreeMap<String, TopicInfo>, topic: &str, type_name: String, n: u64) {
    let entry = out.entry(topic.to_owned()).or_insert_with(|| TopicInfo {
        topic: topic.to_owned(),
        type_name,
        message_count: 0,
    });
    entry.message_count += n;
}
