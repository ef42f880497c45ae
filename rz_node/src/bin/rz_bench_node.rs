//! `rz_bench_node`: observation-in → action-out round trip against a running `rz_agent`
//! over loopback (publishes Observations on `observation`, waits for the matching Action on
//! `action`), printing one JSON line with p50/p99 (and, with `--samples FILE`, every sample).

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use futures::StreamExt;

use rz_msgs::{Action, Header, Observation};
use rz_node::names::TopicName;
use rz_node::params::domain_id_from_env;
use rz_node::ros::{RosNode, qos, within};
use rz_node::stats::quantile;

/// Latency probe for rz_agent.
#[derive(Parser, Debug)]
struct Cli {
    /// Observation width (4 CartPole, 11 Hopper).
    #[arg(long, default_value_t = 4)]
    obs_dim: usize,
    /// Measured round trips.
    #[arg(long, default_value_t = 1000)]
    count: usize,
    /// Unmeasured round trips first.
    #[arg(long, default_value_t = 50)]
    warmup: usize,
    /// Steps per pseudo-episode.
    #[arg(long, default_value_t = 200)]
    episode_len: u32,
    /// Namespace of the agent's topics.
    #[arg(long, default_value = "/")]
    ns: String,
    /// Also write every measured sample as JSON ({"rtt_ms": [...], "agent_ms": [...]}).
    #[arg(long)]
    samples: Option<std::path::PathBuf>,
}

async fn run(cli: Cli) -> Result<()> {
    let domain = domain_id_from_env()?;
    let mut ros = RosNode::start("rz_bench_node", "/", domain)?;
    let ns = rz_node::names::validate_namespace(&cli.ns)?;
    let act_sub = ros.subscription::<Action>(&TopicName::resolve("action", &ns)?, qos(true, 10))?;
    let obs_pub =
        ros.publisher::<Observation>(&TopicName::resolve("observation", &ns)?, qos(true, 10))?;
    if !within(30.0, obs_pub.wait_for_subscription(&ros.node)).await {
        bail!("no agent subscribed to observation within 30 s");
    }
    if !within(30.0, act_sub.wait_for_publisher(&ros.node)).await {
        bail!("no agent publishing action within 30 s");
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut stream = Box::pin(act_sub.async_stream());
    let (mut rtt, mut agent_ms, mut lost, mut fallbacks) = (Vec::new(), Vec::new(), 0u64, 0u64);
    let t_all = Instant::now();
    for i in 0..cli.warmup + cli.count {
        let ep = (i as u64) / u64::from(cli.episode_len.max(1));
        let step = (i as u64 % u64::from(cli.episode_len.max(1))) as u32;
        let data = (0..cli.obs_dim)
            .map(|d| (((i * 7 + d * 13) % 17) as f64 - 8.0) * 0.01)
            .collect();
        let stamp = rz_node::now_stamp();
        let obs = Observation {
            header: Header {
                stamp,
                frame_id: "bench".into(),
            },
            episode: ep,
            step,
            data,
        };
        let t = Instant::now();
        obs_pub
            .publish(obs)
            .map_err(|e| anyhow::anyhow!("publish: {e:?}"))?;
        let got = tokio::time::timeout(Duration::from_secs(2), async {
            while let Some(m) = stream.next().await {
                if let Ok((a, _)) = m
                    && a.observation_stamp == stamp
                {
                    return Some(a);
                }
            }
            None
        })
        .await;
        match got {
            Ok(Some(a)) if i >= cli.warmup => {
                rtt.push(t.elapsed().as_secs_f32() * 1e3);
                agent_ms.push(a.latency_ms);
                if a.source != Action::SOURCE_SEARCH {
                    fallbacks += 1;
                }
            }
            Ok(Some(_)) => {}
            _ => lost += 1,
        }
    }
    let wall = t_all.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({
            "rz_bench_node": "summary", "obs_dim": cli.obs_dim, "n": rtt.len(), "lost": lost,
            "fallbacks": fallbacks,
            "rtt_p50_ms": quantile(&rtt, 0.5), "rtt_p99_ms": quantile(&rtt, 0.99),
            "rtt_max_ms": quantile(&rtt, 1.0),
            "agent_p50_ms": quantile(&agent_ms, 0.5), "agent_p99_ms": quantile(&agent_ms, 0.99),
            "round_trips_per_s": (cli.warmup + cli.count) as f64 / wall,
        })
    );
    if let Some(path) = &cli.samples {
        let v = serde_json::json!({"rtt_ms": rtt, "agent_ms": agent_ms});
        std::fs::write(path, v.to_string())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    drop(stream);
    ros.shutdown().await;
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    rt.block_on(run(cli))
}
