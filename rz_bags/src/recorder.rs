//! [`Recorder`]: recording off the hot path. The caller's side only moves the message into a
//! bounded queue (`try_send`); a background thread encodes, compresses and writes. A full
//! queue drops the message and counts it. The writer thread flushes a chunk at least every
//! `flush_interval`, so a SIGKILL loses at most that much; dropping the handle (or
//! [`Recorder::finish`]) writes the summary and footer.

use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rz_msgs::AnyMessage;
use serde::Serialize;

use crate::{BagError, BagStats, BagWriter, WriterOptions};

/// Options of a [`Recorder`].
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Options of the underlying writer.
    pub writer: WriterOptions,
    /// Capacity of the queue between the caller and the writer thread, in messages.
    pub queue_capacity: usize,
    /// Longest time between chunk flushes while messages arrive.
    pub flush_interval: Duration,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            writer: WriterOptions::default(),
            queue_capacity: 8192,
            flush_interval: Duration::from_secs(1),
        }
    }
}

/// The outcome of a recording.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecorderStats {
    /// What the writer wrote.
    pub bag: BagStats,
    /// Messages dropped because the queue was full.
    pub dropped: u64,
}

enum Item {
    Message {
        topic: String,
        msg: AnyMessage,
        log_time: u64,
    },
    EndEpisode(u64),
}

/// A handle to a background bag writer. Cheap to call from a hot loop: see [`Recorder::record`].
pub struct Recorder {
    tx: Option<SyncSender<Item>>,
    dropped: Arc<AtomicU64>,
    thread: Option<JoinHandle<Result<BagStats, BagError>>>,
}

/// Nanoseconds since the Unix epoch, now.
pub(crate) fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

impl Recorder {
    /// Creates the bag file now (so a bad path fails here) and starts the writer thread.
    pub fn create(path: impl AsRef<Path>, options: RecorderOptions) -> Result<Self, BagError> {
        let path = path.as_ref();
        let file = std::fs::File::create(path).map_err(|e| BagError::io(path, e))?;
        Self::start(BufWriter::new(file), options)
    }

    /// Starts recording to any seekable writer (tests use a `Cursor`).
    pub fn start<W: Write + Seek + Send + 'static>(
        w: W,
        options: RecorderOptions,
    ) -> Result<Self, BagError> {
        let writer = BagWriter::new(w, &options.writer)?;
        let (tx, rx) = sync_channel(options.queue_capacity.max(1));
        let interval = options.flush_interval;
        let thread = std::thread::Builder::new()
            .name("rz_bags-recorder".into())
            .spawn(move || run(writer, rx, interval))
            .map_err(|e| BagError::RecorderStopped(format!("spawn: {e}")))?;
        Ok(Self {
            tx: Some(tx),
            dropped: Arc::new(AtomicU64::new(0)),
            thread: Some(thread),
        })
    }

    fn send(&self, item: Item) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send(item) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queues `msg` on `topic`, logged now. Never blocks: returns false (and counts a drop)
    /// when the queue is full or the writer thread has stopped.
    pub fn record(&self, topic: &str, msg: impl Into<AnyMessage>) -> bool {
        self.record_at(topic, msg, now_ns())
    }

    /// Like [`Recorder::record`] with an explicit log time in ns.
    pub fn record_at(&self, topic: &str, msg: impl Into<AnyMessage>, log_time_ns: u64) -> bool {
        self.send(Item::Message {
            topic: topic.to_owned(),
            msg: msg.into(),
            log_time: log_time_ns,
        })
    }

    /// Ends an episode that has no terminal StepFeedback (see [`BagWriter::end_episode`]).
    pub fn end_episode(&self, episode: u64) -> bool {
        self.send(Item::EndEpisode(episode))
    }

    /// Messages dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Drains the queue, finishes the file and reports what was written and dropped.
    pub fn finish(mut self) -> Result<RecorderStats, BagError> {
        self.stop()
    }

    fn stop(&mut self) -> Result<RecorderStats, BagError> {
        self.tx = None;
        let bag = match self.thread.take() {
            Some(thread) => thread
                .join()
                .map_err(|_| BagError::RecorderStopped("writer thread panicked".into()))??,
            None => BagStats::default(),
        };
        Ok(RecorderStats {
            bag,
            dropped: self.dropped(),
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Errors cannot be returned from drop; call finish() to see them.
        let _ = self.stop();
    }
}

/// The writer loop. It sleeps `POLL` between drains instead of blocking in `recv`, so a
/// caller's `try_send` almost never has to wake a parked thread (a futex syscall and a
/// context switch on the caller's core): enqueueing stays a few hundred ns.
fn run<W: Write + Seek>(
    mut writer: BagWriter<W>,
    rx: Receiver<Item>,
    interval: Duration,
) -> Result<BagStats, BagError> {
    const POLL: Duration = Duration::from_millis(5);
    let mut last_flush = Instant::now();
    let mut dirty = false;
    loop {
        let mut disconnected = false;
        loop {
            match rx.try_recv() {
                Ok(Item::Message {
                    topic,
                    msg,
                    log_time,
                }) => {
                    writer.write(&topic, &msg, log_time)?;
                    dirty = true;
                }
                Ok(Item::EndEpisode(episode)) => writer.end_episode(episode)?,
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    disconnected = true;
                    break;
                }
            }
        }
        if disconnected {
            break;
        }
        if dirty && last_flush.elapsed() >= interval {
            writer.flush()?;
            dirty = false;
            last_flush = Instant::now();
        }
        std::thread::sleep(POLL);
    }
    writer.finish()
}
