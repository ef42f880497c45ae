//! Writes a small bag for the external-reader test (`tests/read_with_python.py`):
//! `OUT/fixture.mcap` and `OUT/expected.json` with every message as written (topic, type,
//! log time, fields) and the episodes. Usage: `write_fixture_bag OUT_DIR`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use rz_bags::{BagWriter, WriterOptions, bench, topics};
use rz_msgs::{Action, AgentDiagnostics, AnyMessage, Header, Time};

fn main() -> Result<()> {
    let out: PathBuf = std::env::args_os()
        .nth(1)
        .context("usage: write_fixture_bag OUT_DIR")?
        .into();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let shape = bench::EpisodeShape {
        obs_dim: 5,
        action_dim: 2,
        steps: 40,
        num_sampled: 3,
    };
    // Small chunks so the bag has many of them.
    let options = WriterOptions {
        chunk_size: 4096,
        ..WriterOptions::default()
    };
    let mut writer = BagWriter::create(out.join("fixture.mcap"), &options)?;
    let mut expected = Vec::new();
    let mut t = 1_700_000_000_000_000_000u64;
    let mut record = |w: &mut BagWriter, topic: &str, m: AnyMessage, t: u64| -> Result<()> {
        w.write(topic, &m, t)?;
        expected.push(serde_json::json!({
            "topic": topic, "type": m.type_name(), "log_time_ns": t, "message": m,
        }));
        Ok(())
    };
    for episode in 0..3 {
        for step in 0..shape.steps {
            t += 10_000_000;
            for (topic, mut m) in bench::step_messages(&shape, episode, step, t) {
                // Exercise the discrete part and unicode strings too.
                if let AnyMessage::Action(a) = &mut m {
                    a.discrete = vec![i64::from(step) - 20, i64::MIN, i64::MAX];
                    a.source = (step % 4) as u8;
                    a.header.frame_id = "rz_agent_ü".into();
                }
                record(&mut writer, topic, m, t)?;
            }
        }
        let diag = AgentDiagnostics {
            header: Header {
                stamp: Time::from_nanos(t),
                frame_id: "rz_agent".into(),
            },
            observations_received: 40 * (episode + 1),
            actions_published: 40 * (episode + 1),
            deadline_misses: episode,
            rejected_observations: 0,
            latency_p50_ms: 0.5,
            latency_p99_ms: 2.25,
            latency_max_ms: 3.0,
            lost_observations: episode,
            publishers_seen: 1,
            unexpected_publishers: 0,
            runs_followed: 0,
            observation_gaps: 0,
        };
        record(&mut writer, topics::DIAGNOSTICS, diag.into(), t + 1)?;
    }
    // An empty action (Box space left empty) on its own topic.
    let empty = Action::default();
    record(&mut writer, "/rz/action_empty", empty.into(), t + 2)?;
    let stats = writer.finish()?;
    let doc = serde_json::json!({"messages": expected, "episodes": stats.episodes});
    std::fs::write(out.join("expected.json"), serde_json::to_string(&doc)?)?;
    println!(
        "wrote {} messages, {} episodes to {}",
        stats.messages,
        stats.episodes,
        out.display()
    );
    Ok(())
}
