//! MCAP bags of `rz_msgs` messages in the ROS 2 convention, with no ROS dependency.
//!
//! - [`BagWriter`] writes one channel per topic, schema encoding `ros2msg` with the full
//!   message text, message encoding `cdr`, zstd chunks, chunk and message indexes and a summary,
//!   so Foxglove, rosbag2, `mcap-ros2-support` and `rosbags` read the files.
//! - Episodes: the writer follows the `episode` fields and [`StepFeedback`](rz_msgs::StepFeedback)
//!   terminations and writes one MCAP metadata record (`rz_episode`) per episode when it ends,
//!   so [`BagReader::episodes`] and [`BagReader::episode_messages`] find an episode from the
//!   summary's indexes without scanning the file.
//! - [`Recorder`] runs the writer on its own thread behind a bounded queue: recording never
//!   blocks the caller, and a full queue counts a dropped message instead.
//! - [`BagReader`] reads finished bags through the summary and, when the summary is missing
//!   (a recorder killed by SIGKILL), recovers every complete chunk by a linear scan.
//! - [`plan`] plans the republishing of a bag (selection, decoding, damage report, publish
//!   schedule); the ROS 2 publishing side is `rz_republish` in the `rz_node` crate, which
//!   depends on this one.

pub mod bench;
mod chunk;
mod episode;
mod error;
mod guard;
pub mod plan;
mod reader;
mod recorder;
mod scan;
pub mod topics;
mod writer;

pub use episode::{EPISODE_METADATA_NAME, EpisodeInfo};
pub use error::BagError;
pub use reader::{BagReader, RawMessage, Recovery, TopicInfo};
pub use recorder::{Recorder, RecorderOptions, RecorderStats};
pub use writer::{BagStats, BagWriter, Compression, WriterOptions};
