//! The CDR codec's cost per message, as the node's recorder and the bag reader pay it: encode
//! (`to_cdr`) and decode (`from_cdr`) of one Hopper-sized step (observation 11, action 3,
//! K = 20 sampled actions), each message type timed alone. Uses only the crate's public API,
//! so the same file measures any version of the codec.
//!
//! ```text
//! cargo run --release -p rz_msgs --example cdr_bench -- [--repeats 7] [--iters 200000] [--json OUT]
//! ```
//! Prints one line per type and writes, with `--json`, the best-of-repeats nanoseconds.

use std::hint::black_box;
use std::time::Instant;

use rz_msgs::{
    Action, AgentDiagnostics, AnyMessage, Header, Observation, PerturbationInfo, SearchInfo,
    StepFeedback, Time,
};

fn values(n: usize, seed: u64) -> Vec<f64> {
    // A deterministic spread of values; the codec does not look at them.
    (0..n)
        .map(|i| ((i as u64 * 2_654_435_761 + seed) % 10_007) as f64 / 97.0 - 50.0)
        .collect()
}

fn step() -> Vec<AnyMessage> {
    let header = Header {
        stamp: Time {
            sec: 1_766_000_000,
            nanosec: 123_456_789,
        },
        frame_id: "Hopper-v5".into(),
    };
    let obs = Observation {
        header: header.clone(),
        episode: 3,
        step: 417,
        data: values(11, 1),
    };
    vec![
        obs.clone().into(),
        Action {
            header: header.clone(),
            observation_stamp: header.stamp,
            episode: 3,
            step: 417,
            continuous: values(3, 2),
            discrete: Vec::new(),
            source: 1,
            latency_ms: 2.5,
        }
        .into(),
        StepFeedback {
            header: header.clone(),
            episode: 3,
            step: 417,
            reward: 3.25,
            terminated: false,
            truncated: false,
            episode_return: 1234.5,
        }
        .into(),
        PerturbationInfo {
            header: header.clone(),
            observation_stamp: header.stamp,
            episode: 3,
            step: 417,
            mode: "ppo".into(),
            eps: 0.075,
            eps_unit: "std".into(),
            clean: values(11, 3),
            perturbed: values(11, 4),
            linf: 0.075,
        }
        .into(),
        SearchInfo {
            header: header.clone(),
            observation_stamp: header.stamp,
            episode: 3,
            step: 417,
            root_value: 81.5,
            num_simulations: 50,
            num_sampled: 20,
            continuous_dim: 3,
            discrete_dim: 0,
            sampled_continuous: values(60, 5),
            sampled_discrete: Vec::new(),
            visit_policy: (0..20).map(|i| i as f32 / 190.0).collect(),
        }
        .into(),
        AgentDiagnostics {
            header,
            observations_received: 417,
            ..AgentDiagnostics::default()
        }
        .into(),
    ]
}

/// Best-of-`repeats` nanoseconds per call of `f`, `iters` calls per repeat.
fn best_ns(repeats: usize, iters: usize, mut f: impl FnMut()) -> f64 {
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..iters {
                f();
            }
            t.elapsed().as_nanos() as f64 / iters as f64
        })
        .fold(f64::INFINITY, f64::min)
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parse = |name: &str, default: usize| -> usize {
        arg(&args, name).map_or(default, |v| {
            v.parse().unwrap_or_else(|_| panic!("{name}: {v}"))
        })
    };
    let (repeats, iters) = (parse("--repeats", 7), parse("--iters", 200_000));
    let mut rows = Vec::new();
    for msg in step() {
        let name = msg.type_name();
        let bytes = msg.to_cdr();
        let encode = best_ns(repeats, iters, || {
            black_box(black_box(&msg).to_cdr());
        });
        let decode = best_ns(repeats, iters, || {
            black_box(AnyMessage::from_cdr(&name, black_box(&bytes)).ok());
        });
        println!(
            "{:<18} {:>5} B  encode {encode:>7.1} ns  decode {decode:>7.1} ns",
            msg.name(),
            bytes.len()
        );
        rows.push(format!(
            "{{\"type\":\"{}\",\"bytes\":{},\"encode_ns\":{encode:.1},\"decode_ns\":{decode:.1}}}",
            msg.name(),
            bytes.len()
        ));
    }
    if let Some(out) = arg(&args, "--json") {
        let json = format!(
            "{{\"repeats\":{repeats},\"iters\":{iters},\"messages\":[{}]}}\n",
            rows.join(",")
        );
        std::fs::write(&out, json).unwrap_or_else(|e| panic!("{out}: {e}"));
    }
}
