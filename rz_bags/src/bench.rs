//! Write/read throughput of a Hopper-sized recording (obs 11, action 3): per step a clean and
//! a perturbed Observation, Action, StepFeedback, PerturbationInfo and SearchInfo. Used by
//! `rz_bags bench` and by tests as a realistic message generator.

use std::io::Cursor;
use std::time::Instant;

use rz_msgs::{
    Action, AnyMessage, Header, Observation, PerturbationInfo, SearchInfo, StepFeedback, Time,
};
use serde::Serialize;

use crate::topics;
use crate::{BagError, BagReader, BagWriter, Compression, WriterOptions};

/// Sizes of the synthetic episodes.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct EpisodeShape {
    /// Observation length.
    pub obs_dim: usize,
    /// Continuous action length.
    pub action_dim: usize,
    /// Steps per episode.
    pub steps: u32,
    /// Sampled root actions per SearchInfo (K).
    pub num_sampled: u32,
}

/// Hopper-v5: obs 11, action 3, 1000 steps, K = 20 sampled actions.
pub const HOPPER: EpisodeShape = EpisodeShape {
    obs_dim: 11,
    action_dim: 3,
    steps: 1000,
    num_sampled: 20,
};

/// Deterministic pseudo-random value in [-1, 1) (cheap, no RNG dependency).
fn wiggle(seed: u64) -> f64 {
    let x = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// The messages of one step, with their topics, stamped `t_ns`.
pub fn step_messages(
    shape: &EpisodeShape,
    episode: u64,
    step: u32,
    t_ns: u64,
) -> Vec<(&'static str, AnyMessage)> {
    let at = StepStamp {
        episode,
        step,
        stamp: Time::from_nanos(t_ns),
        seed: episode * 1_000_003 + u64::from(step) * 97,
    };
    let clean: Vec<f64> = (0..shape.obs_dim)
        .map(|i| wiggle(at.seed + i as u64))
        .collect();
    let perturbed: Vec<f64> = clean
        .iter()
        .enumerate()
        .map(|(i, x)| x + 0.1 * wiggle(at.seed + 500 + i as u64))
        .collect();
    vec![
        (
            topics::OBSERVATION_CLEAN,
            at.observation(clean.clone()).into(),
        ),
        (
            topics::OBSERVATION,
            at.observation(perturbed.clone()).into(),
        ),
        (
            topics::PERTURBATION,
            at.perturbation(clean, perturbed).into(),
        ),
        (topics::ACTION, at.action(shape).into()),
        (topics::SEARCH_INFO, at.search_info(shape).into()),
        (topics::STEP_FEEDBACK, at.step_feedback(shape).into()),
    ]
}

/// What every message of one synthetic step shares: its place, its stamp and the seed of its
/// [`wiggle`] values.
struct StepStamp {
    episode: u64,
    step: u32,
    /// Every header's stamp and every `observation_stamp`.
    stamp: Time,
    /// Base of the step's [`wiggle`] seeds (each field adds its own offset).
    seed: u64,
}

impl StepStamp {
    /// A header at the step's stamp in `frame`.
    fn header(&self, frame: &str) -> Header {
        Header {
            stamp: self.stamp,
            frame_id: frame.to_owned(),
        }
    }

    /// The simulator's Observation carrying `data`.
    fn observation(&self, data: Vec<f64>) -> Observation {
        Observation {
            header: self.header("Hopper-v5"),
            episode: self.episode,
            step: self.step,
            data,
        }
    }

    /// The attacker's PerturbationInfo (uniform, ε = 0.1) with its L∞ distance.
    ///
    /// # Shapes
    /// `clean`, `perturbed`: `[obs_dim]`.
    fn perturbation(&self, clean: Vec<f64>, perturbed: Vec<f64>) -> PerturbationInfo {
        let linf = clean
            .iter()
            .zip(&perturbed)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        PerturbationInfo {
            header: self.header("rz_attacker"),
            observation_stamp: self.stamp,
            episode: self.episode,
            step: self.step,
            mode: "uniform".into(),
            eps: 0.1,
            eps_unit: "raw".into(),
            clean,
            perturbed,
            linf,
        }
    }

    /// The agent's searched Action, `continuous` of length `action_dim`.
    fn action(&self, shape: &EpisodeShape) -> Action {
        Action {
            header: self.header("rz_agent"),
            observation_stamp: self.stamp,
            episode: self.episode,
            step: self.step,
            continuous: (0..shape.action_dim)
                .map(|i| wiggle(self.seed + 900 + i as u64))
                .collect(),
            discrete: Vec::new(),
            source: Action::SOURCE_SEARCH,
            latency_ms: 1.25,
        }
    }

    /// The agent's SearchInfo with K = `num_sampled` children and a uniform visit policy.
    ///
    /// # Shapes
    /// `sampled_continuous`: `[K × action_dim]`; `visit_policy`: `[K]`.
    fn search_info(&self, shape: &EpisodeShape) -> SearchInfo {
        let k = shape.num_sampled as usize;
        SearchInfo {
            header: self.header("rz_agent"),
            observation_stamp: self.stamp,
            episode: self.episode,
            step: self.step,
            root_value: wiggle(self.seed + 7) as f32,
            num_simulations: 50,
            num_sampled: shape.num_sampled,
            continuous_dim: shape.action_dim as u32,
            discrete_dim: 0,
            sampled_continuous: (0..k * shape.action_dim)
                .map(|i| wiggle(self.seed + 2000 + i as u64))
                .collect(),
            sampled_discrete: Vec::new(),
            visit_policy: vec![1.0 / k.max(1) as f32; k],
        }
    }

    /// The simulator's StepFeedback; the episode's last step is truncated.
    fn step_feedback(&self, shape: &EpisodeShape) -> StepFeedback {
        StepFeedback {
            header: self.header("Hopper-v5"),
            episode: self.episode,
            step: self.step,
            reward: 1.0 + wiggle(self.seed + 11),
            terminated: false,
            truncated: self.step + 1 == shape.steps,
            episode_return: f64::from(self.step + 1),
        }
    }
}

/// One measured configuration.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// `zstd` or `none`.
    pub compression: String,
    /// Episodes written.
    pub episodes: u64,
    /// Messages written.
    pub messages: u64,
    /// Bag size in bytes.
    pub file_bytes: u64,
    /// CDR payload bytes (uncompressed).
    pub payload_bytes: u64,
    /// File bytes per environment step.
    pub bytes_per_step: f64,
    /// Write throughput, messages per second (encode + compress + index, to memory).
    pub write_msgs_per_s: f64,
    /// Write throughput in MB/s of CDR payload.
    pub write_payload_mb_per_s: f64,
    /// Read throughput, messages per second (summary, decompress, CDR decode of every message).
    pub read_msgs_per_s: f64,
    /// Read throughput in MB/s of CDR payload.
    pub read_payload_mb_per_s: f64,
}

/// Writes and reads `episodes` episodes of `shape` to memory, best of `repeats` runs.
pub fn run(
    shape: &EpisodeShape,
    episodes: u64,
    compression: Compression,
    repeats: u32,
) -> Result<BenchResult, BagError> {
    let mut msgs = Vec::new();
    for e in 0..episodes {
        for s in 0..shape.steps {
            let t =
                1_700_000_000_000_000_000 + (e * u64::from(shape.steps) + u64::from(s)) * 8_000_000;
            msgs.extend(step_messages(shape, e, s, t).into_iter().map(|m| (t, m)));
        }
    }
    let options = WriterOptions {
        compression,
        ..WriterOptions::default()
    };
    let (mut best_w, mut best_r) = (f64::INFINITY, f64::INFINITY);
    let mut bytes = Vec::new();
    let mut stats = Default::default();
    for _ in 0..repeats.max(1) {
        let t0 = Instant::now();
        let mut w = BagWriter::new(Cursor::new(Vec::with_capacity(8 << 20)), &options)?;
        for (t, (topic, m)) in &msgs {
            w.write(topic, m, *t)?;
        }
        let (s, cursor) = w.finish_into_inner()?;
        best_w = best_w.min(t0.elapsed().as_secs_f64());
        stats = s;
        bytes = cursor.into_inner();

        let t0 = Instant::now();
        let reader = BagReader::from_bytes(bytes.clone());
        let read = reader.messages(&[])?;
        for m in &read {
            std::hint::black_box(m.decode()?);
        }
        best_r = best_r.min(t0.elapsed().as_secs_f64());
        assert_eq!(read.len(), msgs.len(), "bench read back every message");
    }
    let n = msgs.len() as f64;
    let mb = stats.payload_bytes as f64 / 1e6;
    Ok(BenchResult {
        compression: match compression {
            Compression::Zstd => "zstd".into(),
            Compression::None => "none".into(),
        },
        episodes,
        messages: stats.messages,
        file_bytes: bytes.len() as u64,
        payload_bytes: stats.payload_bytes,
        bytes_per_step: bytes.len() as f64 / (episodes as f64 * f64::from(shape.steps)),
        write_msgs_per_s: n / best_w,
        write_payload_mb_per_s: mb / best_w,
        read_msgs_per_s: n / best_r,
        read_payload_mb_per_s: mb / best_r,
    })
}

/// Cost of [`crate::Recorder::record_at`] on the caller's thread while the writer runs.
#[derive(Debug, Clone, Serialize)]
pub struct RecordCallLatency {
    /// Steps recorded (6 messages each), paced at `steps_per_s`.
    pub steps: u64,
    /// Pacing of the steps.
    pub steps_per_s: f64,
    /// Median time of one `record_at` call, ns (message clone included).
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
    /// Messages dropped (queue full).
    pub dropped: u64,
}

/// Records one `shape` episode through a [`crate::Recorder`] at `steps_per_s`, timing every
/// `record_at` call on the caller's side.
pub fn record_call_latency(
    shape: &EpisodeShape,
    steps_per_s: f64,
) -> Result<RecordCallLatency, BagError> {
    let recorder =
        crate::Recorder::start(Cursor::new(Vec::new()), crate::RecorderOptions::default())?;
    let period = std::time::Duration::from_secs_f64(1.0 / steps_per_s);
    let mut times = Vec::new();
    let start = Instant::now();
    for s in 0..shape.steps {
        let t = 1_700_000_000_000_000_000 + u64::from(s) * 1_000_000;
        for (topic, m) in step_messages(shape, 0, s, t) {
            let t0 = Instant::now();
            recorder.record_at(topic, m, t);
            times.push(u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX));
        }
        let due = period * (s + 1);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
    }
    let stats = recorder.finish()?;
    times.sort_unstable();
    let q = |p: f64| {
        let i = (times.len().saturating_sub(1) as f64 * p) as usize;
        times.get(i).copied().unwrap_or(0)
    };
    Ok(RecordCallLatency {
        steps: u64::from(shape.steps),
        steps_per_s,
        p50_ns: q(0.5),
        p99_ns: q(0.99),
        max_ns: times.last().copied().unwrap_or(0),
        dropped: stats.dropped,
    })
}
