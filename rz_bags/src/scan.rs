//! Recovery by linear scan, for bags without a usable summary (a recorder killed mid-file):
//! reads records from the start, decodes each chunk whole and keeps it only when it decodes
//! completely (CRC included), and stops at the first damaged or missing record. Episodes
//! whose `rz_episode` record was cut off are rebuilt from their messages.

use std::collections::HashMap;

use mcap::records::Record;

use crate::chunk::chunk_records;
use crate::episode::rebuild_episodes;
use crate::guard;
use crate::{BagError, EPISODE_METADATA_NAME, EpisodeInfo, RawMessage};

/// What a linear scan found.
#[derive(Debug, Default)]
pub(crate) struct Scan {
    pub(crate) messages: Vec<RawMessage>,
    /// Episodes with a record in file order, then those rebuilt from their messages.
    pub(crate) episodes: Vec<EpisodeInfo>,
    /// Of `episodes`, those rebuilt from their messages (their record was lost).
    pub(crate) recovered_episodes: u64,
    /// Episodes with messages but neither a record nor a terminal step (not in `episodes`).
    pub(crate) unfinished_episodes: u64,
    /// channel id -> (topic, schema name)
    pub(crate) channels: HashMap<u16, (String, String)>,
    pub(crate) complete_chunks: u64,
    /// The error that ended the scan before the data end record, if any.
    pub(crate) stopped_by: Option<String>,
}

#[derive(Default)]
struct Names {
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, (String, String)>,
}

impl Names {
    /// Takes schema and channel records; returns a message, if the record is one.
    fn take(&mut self, record: Record<'_>) -> Result<Option<RawMessage>, BagError> {
        match record {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                let schema = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.channels.insert(c.id, (c.topic, schema));
            }
            Record::Message { header, data } => {
                let Some((topic, type_name)) = self.channels.get(&header.channel_id) else {
                    return Err(mcap::McapError::UnknownChannel(
                        header.sequence,
                        header.channel_id,
                    )
                    .into());
                };
                return Ok(Some(RawMessage {
                    topic: topic.clone(),
                    type_name: type_name.clone(),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                }));
            }
            _ => {}
        }
        Ok(None)
    }
}

fn chunk_messages(
    names: &mut Names,
    header: mcap::records::ChunkHeader,
    data: &[u8],
) -> Result<Vec<RawMessage>, BagError> {
    let mut out = Vec::new();
    for record in chunk_records(0, &header, data)? {
        if let Some(m) = names.take(record)? {
            out.push(m);
        }
    }
    Ok(out)
}

/// Scans `bytes` from the start; never fails, reports why it stopped instead. Records are
/// split here and length-checked ([`guard::record_at`]) before `mcap` parses them.
pub(crate) fn scan(bytes: &[u8]) -> Scan {
    let mut result = Scan::default();
    let mut names = Names::default();
    if !bytes.starts_with(mcap::MAGIC) {
        result.stopped_by = Some(mcap::McapError::BadMagic.to_string());
        return result;
    }
    let mut reached_end = false;
    let mut pos = mcap::MAGIC.len();
    loop {
        let raw = match guard::record_at(bytes, pos, bytes.len()) {
            Ok(Some(raw)) => raw,
            Ok(None) => break,
            Err(e) => {
                result.stopped_by = Some(e);
                break;
            }
        };
        pos = raw.end();
        let record = mcap::parse_record(raw.opcode, raw.body).map_err(BagError::from);
        let step = match record {
            Ok(Record::Chunk { header, data }) => {
                // Decode into a copy of the name tables: a bad chunk must not leave half its
                // channels behind.
                let mut trial = Names {
                    schemas: names.schemas.clone(),
                    channels: names.channels.clone(),
                };
                chunk_messages(&mut trial, header, &data).map(|msgs| {
                    names = trial;
                    result.complete_chunks += 1;
                    result.messages.extend(msgs);
                })
            }
            Ok(Record::Metadata(m)) if m.name == EPISODE_METADATA_NAME => {
                EpisodeInfo::from_metadata(&m.metadata).map(|e| result.episodes.push(e))
            }
            Ok(Record::DataEnd(_)) => {
                reached_end = true;
                break;
            }
            Ok(other) => names.take(other).map(|m| result.messages.extend(m)),
            Err(e) => Err(e),
        };
        if let Err(e) = step {
            result.stopped_by = Some(e.to_string());
            break;
        }
    }
    if !reached_end && result.stopped_by.is_none() {
        result.stopped_by = Some("file ends before the data end record".into());
    }
    result.channels = names.channels;
    let rebuilt = rebuild_episodes(&result.messages, &result.episodes);
    result.recovered_episodes = rebuilt.episodes.len() as u64;
    result.unfinished_episodes = rebuilt.unfinished;
    result.episodes.extend(rebuilt.episodes);
    result
}
