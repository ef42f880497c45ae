//! The crate's error type.

use thiserror::Error;

/// Errors of writing, recording and reading bags.
#[derive(Debug, Error)]
pub enum BagError {
    /// A file could not be created, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file involved.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The MCAP layer rejected the data (bad magic, CRC mismatch, truncated record...).
    #[error("MCAP error: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A message payload is not valid CDR for its type.
    #[error("message {sequence} on `{topic}` at log time {log_time}: {source}")]
    Decode {
        /// The message's topic.
        topic: String,
        /// The message's sequence number.
        sequence: u32,
        /// The message's log time in ns.
        log_time: u64,
        /// The decoding error.
        source: rz_msgs::MsgError,
    },
    /// A chunk is damaged: its sizes, compression, CRC or records do not add up.
    #[error("chunk at offset {offset}: {reason}")]
    BadChunk {
        /// File offset of the chunk record (0 when unknown).
        offset: u64,
        /// What is wrong, with the numbers.
        reason: String,
    },
    /// A channel's schema is missing or not one of ours.
    #[error("topic `{topic}` has schema `{schema}`, not an rz_msgs type")]
    UnknownSchema {
        /// The topic.
        topic: String,
        /// The schema name found (empty when the channel has none).
        schema: String,
    },
    /// An `rz_episode` metadata record lacks a key or holds an unparsable value.
    #[error("episode metadata key `{key}`: bad or missing value {value:?}")]
    BadEpisodeMetadata {
        /// The key.
        key: &'static str,
        /// The value found, if any.
        value: Option<String>,
    },
    /// The recorder's writer thread has stopped (after an error or a panic).
    #[error("the recorder's writer thread stopped: {0}")]
    RecorderStopped(String),
    /// A requested topic is not in the bag.
    #[error("topic `{topic}` is not in the bag (it has: {known})")]
    UnknownTopic {
        /// The topic asked for.
        topic: String,
        /// The bag's topics, comma separated.
        known: String,
    },
    /// A requested episode is not recorded in the bag.
    #[error("episode {episode} is not recorded in the bag (it has: {known})")]
    UnknownEpisode {
        /// The episode asked for.
        episode: u64,
        /// The bag's episodes, comma separated.
        known: String,
    },
    /// A command-line or parameter value is malformed (a republishing rate, an episode list...).
    #[error("bad {what} {value:?}: {reason}")]
    BadArgument {
        /// Which argument.
        what: &'static str,
        /// The value given.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl BagError {
    /// An [`BagError::Io`] for `path`.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
}
