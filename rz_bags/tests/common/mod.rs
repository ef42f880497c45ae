//! Shared helpers of the integration tests: seeded random messages and a bag writer.
#![allow(dead_code)]

use std::io::Cursor;

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rz_bags::{BagWriter, Compression, WriterOptions, topics};
use rz_msgs::{
    Action, AgentDiagnostics, AnyMessage, Header, Observation, PerturbationInfo, SearchInfo,
    StepFeedback, Time,
};

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

fn text(rng: &mut StdRng) -> String {
    let n = rng.random_range(0..10);
    (0..n).map(|_| rng.random_range('a'..='z')).collect()
}

fn header(rng: &mut StdRng, t: u64) -> Header {
    Header {
        stamp: Time::from_nanos(t),
        frame_id: text(rng),
    }
}

fn f64s(rng: &mut StdRng, max: usize) -> Vec<f64> {
    let n = rng.random_range(0..=max);
    (0..n).map(|_| rng.random::<f64>() * 20.0 - 10.0).collect()
}

/// One random step of an episode: (topic, message) pairs. `last` ends the episode.
pub fn random_step(
    rng: &mut StdRng,
    episode: u64,
    step: u32,
    t: u64,
    last: bool,
) -> Vec<(&'static str, AnyMessage)> {
    let stamp = Time::from_nanos(t);
    let k = rng.random_range(0..4u32);
    let mut out: Vec<(&'static str, AnyMessage)> = vec![
        (
            topics::OBSERVATION_CLEAN,
            Observation {
                header: header(rng, t),
                episode,
                step,
                data: f64s(rng, 17),
            }
            .into(),
        ),
        (
            topics::OBSERVATION,
            Observation {
                header: header(rng, t),
                episode,
                step,
                data: f64s(rng, 17),
            }
            .into(),
        ),
        (
            topics::PERTURBATION,
            PerturbationInfo {
                header: header(rng, t),
                observation_stamp: stamp,
                episode,
                step,
                mode: ["none", "uniform", "gaussian"][rng.random_range(0..3)].into(),
                eps: rng.random(),
                eps_unit: "raw".into(),
                clean: f64s(rng, 8),
                perturbed: f64s(rng, 8),
                linf: rng.random(),
            }
            .into(),
        ),
        (
            topics::ACTION,
            Action {
                header: header(rng, t),
                observation_stamp: stamp,
                episode,
                step,
                continuous: f64s(rng, 6),
                discrete: (0..rng.random_range(0..3)).map(|_| rng.random()).collect(),
                source: rng.random_range(0..4),
                latency_ms: rng.random(),
            }
            .into(),
        ),
        (
            topics::SEARCH_INFO,
            SearchInfo {
                header: header(rng, t),
                observation_stamp: stamp,
                episode,
                step,
                root_value: rng.random(),
                num_simulations: rng.random_range(1..100),
                num_sampled: k,
                continuous_dim: 2,
                discrete_dim: 1,
                sampled_continuous: (0..2 * k).map(|_| rng.random()).collect(),
                sampled_discrete: (0..k).map(|_| rng.random()).collect(),
                visit_policy: (0..k).map(|_| rng.random()).collect(),
            }
            .into(),
        ),
        (
            topics::STEP_FEEDBACK,
            StepFeedback {
                header: header(rng, t),
                episode,
                step,
                reward: rng.random(),
                terminated: last && rng.random(),
                truncated: last,
                episode_return: f64::from(step) * 0.5,
            }
            .into(),
        ),
    ];
    if rng.random_range(0..10) == 0 {
        out.push((
            topics::DIAGNOSTICS,
            AgentDiagnostics {
                header: header(rng, t),
                observations_received: rng.random(),
                ..Default::default()
            }
            .into(),
        ));
    }
    out
}

/// Random episodes as (log_time, topic, message), in write order.
pub fn random_recording(
    rng: &mut StdRng,
    episodes: u64,
    steps: u32,
) -> Vec<(u64, &'static str, AnyMessage)> {
    let mut t = 1_000_000_000u64;
    let mut out = Vec::new();
    for e in 0..episodes {
        for s in 0..steps {
            t += rng.random_range(1..5_000_000);
            for (topic, m) in random_step(rng, e, s, t, s + 1 == steps) {
                out.push((t, topic, m));
            }
        }
    }
    out
}

/// Writes a recording to memory.
pub fn write_bag(
    rec: &[(u64, &'static str, AnyMessage)],
    compression: Compression,
    chunk_size: u64,
) -> Vec<u8> {
    let options = WriterOptions {
        compression,
        chunk_size,
    };
    let mut w = BagWriter::new(Cursor::new(Vec::new()), &options).expect("writer");
    for (t, topic, m) in rec {
        w.write(topic, m, *t).expect("write");
    }
    w.finish_into_inner().expect("finish").1.into_inner()
}
