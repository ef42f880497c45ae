//! [`BagWriter`]: typed MCAP writing in the rosbag2 convention.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use mcap::records::{MessageHeader, Metadata};
use rz_msgs::{AnyMessage, SCHEMA_ENCODING};
use serde::Serialize;

use crate::BagError;
use crate::episode::{EPISODE_METADATA_NAME, EpisodeInfo, EpisodeTracker};

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// zstd (the default; what rosbag2 uses).
    #[default]
    Zstd,
    /// Uncompressed chunks.
    None,
}

/// Options of a [`BagWriter`].
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: Compression,
    /// Target uncompressed chunk size in bytes. Smaller chunks lose less on SIGKILL.
    pub chunk_size: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: Compression::Zstd,
            chunk_size: 256 * 1024,
        }
    }
}

/// What a finished bag holds.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct BagStats {
    /// Messages written.
    pub messages: u64,
    /// Bytes of CDR payload written (before compression).
    pub payload_bytes: u64,
    /// Episodes recorded (metadata records written).
    pub episodes: u64,
}

/// Writes `rz_msgs` messages to an MCAP file: one channel per topic, ros2msg schemas, CDR.
///
/// Dropping the writer finishes the file too, but [`BagWriter::finish`] reports errors.
pub struct BagWriter<W: Write + Seek = BufWriter<File>> {
    mcap: mcap::Writer<W>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, Vec<(&'static str, u16)>>,
    sequence: u32,
    episodes: EpisodeTracker,
    stats: BagStats,
}

impl BagWriter<BufWriter<File>> {
    /// Creates (truncates) the file at `path`.
    pub fn create(path: impl AsRef<Path>, options: &WriterOptions) -> Result<Self, BagError> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|e| BagError::io(path, e))?;
        Self::new(BufWriter::new(file), options)
    }
}

impl<W: Write + Seek> BagWriter<W> {
    /// Starts a bag on `w`.
    pub fn new(w: W, options: &WriterOptions) -> Result<Self, BagError> {
        let compression = match options.compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::None => None,
        };
        let mcap = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("rz_bags ", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            // Compression runs on the writer's thread only: the other core belongs to the agent.
            .compression_threads(0)
            .chunk_size(Some(options.chunk_size))
            .create(w)?;
        Ok(Self {
            mcap,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequence: 0,
            episodes: EpisodeTracker::default(),
            stats: BagStats::default(),
        })
    }

    fn channel(&mut self, topic: &str, msg: &AnyMessage) -> Result<u16, BagError> {
        let name = msg.name();
        let known = self.channels.get(topic).into_iter().flatten();
        if let Some(&(_, id)) = known.into_iter().find(|(n, _)| *n == name) {
            return Ok(id);
        }
        let schema = match self.schemas.get(name) {
            Some(&id) => id,
            None => {
                let text = msg.schema_text();
                let id =
                    self.mcap
                        .add_schema(&msg.type_name(), SCHEMA_ENCODING, text.as_bytes())?;
                self.schemas.insert(name, id);
                id
            }
        };
        let id = self
            .mcap
            .add_channel(schema, topic, "cdr", &BTreeMap::new())?;
        self.channels
            .entry(topic.to_owned())
            .or_default()
            .push((name, id));
        Ok(id)
    }

    /// Writes `msg` on `topic` at `log_time_ns` (publish time: the header stamp). Each topic
    /// gets one channel per message type (one in normal use).
    pub fn write(
        &mut self,
        topic: &str,
        msg: &AnyMessage,
        log_time_ns: u64,
    ) -> Result<(), BagError> {
        let channel_id = self.channel(topic, msg)?;
        let data = msg.to_cdr();
        let publish_time = msg.header().stamp.to_nanos().unwrap_or(log_time_ns);
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.mcap.write_to_known_channel(&header, &data)?;
        self.stats.messages += 1;
        self.stats.payload_bytes += data.len() as u64;
        if let Some(ended) = self.episodes.observe(msg, log_time_ns) {
            self.write_episode(&ended)?;
        }
        Ok(())
    }

    fn write_episode(&mut self, info: &EpisodeInfo) -> Result<(), BagError> {
        self.mcap.write_metadata(&Metadata {
            name: EPISODE_METADATA_NAME.to_owned(),
            metadata: info.to_metadata(),
        })?;
        self.stats.episodes += 1;
        Ok(())
    }

    /// Ends `episode` now (for episodes that end without a terminal StepFeedback, e.g. an
    /// operator stop); it is recorded with `complete = false`. No-op for unknown episodes.
    pub fn end_episode(&mut self, episode: u64) -> Result<(), BagError> {
        match self.episodes.close(episode, false) {
            Some(info) => self.write_episode(&info),
            None => Ok(()),
        }
    }

    /// Closes the current chunk and flushes it to the file: everything written so far
    /// survives a later SIGKILL.
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.mcap.flush()?;
        Ok(())
    }

    /// Records still-open episodes (`complete = false`), writes the summary and footer.
    pub fn finish(self) -> Result<BagStats, BagError> {
        self.finish_into_inner().map(|(stats, _)| stats)
    }

    /// Like [`BagWriter::finish`], also handing back the underlying writer.
    pub fn finish_into_inner(mut self) -> Result<(BagStats, W), BagError> {
        for episode in self.episodes.open_episodes() {
            self.end_episode(episode)?;
        }
        self.mcap.finish()?;
        let mut inner = self.mcap.into_inner();
        inner.flush().map_err(|e| BagError::io("bag output", e))?;
        Ok((self.stats, inner))
    }

    /// Counts so far.
    pub fn stats(&self) -> &BagStats {
        &self.stats
    }
}
