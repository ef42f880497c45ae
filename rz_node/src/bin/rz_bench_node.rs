//! `rz_bench_node`: observation-in → action-out round trip against a running `rz_agent`
//! over loopback (publishes Observations on `observation`, waits for the matching Action on
//! `action`), printing one JSON line with p50/p99 (and, with `--samples FILE`, every sample).
//!
//! With `--rate-hz R` it is a soak probe instead: observations go out open-loop at R Hz for
//! `--duration-s` seconds, and every `--window-s` one JSON line gives that window's sent,
//! answered, lost (no answer within 2 s), fallback answers and round-trip p50/p99/max, and
//! `received`: every Action that arrived, answer or not.
//!
//! `--wait-s 0` publishes and listens without waiting for the agent to be discovered: the
//! intruder probe of the DDS Security test (a participant without credentials must receive
//! nothing, and its observations must go unanswered).

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use futures::StreamExt;

use rz_msgs::{Action, Header, Observation, Time};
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
    /// Soak mode: publish open-loop at this rate (0: round-trip mode).
    #[arg(long, default_value_t = 0.0)]
    rate_hz: f64,
    /// Soak mode: how long.
    #[arg(long, default_value_t = 60.0)]
    duration_s: f64,
    /// Soak mode: seconds per reported window.
    #[arg(long, default_value_t = 60.0)]
    window_s: f64,
    /// How long to wait for the agent's subscription and publisher (0: do not wait, soak mode).
    #[arg(long, default_value_t = 30.0)]
    wait_s: f64,
}

/// The probe's deterministic observation number `i`.
fn observation(cli: &Cli, i: usize) -> Observation {
    let len = u64::from(cli.episode_len.max(1));
    Observation {
        header: Header {
            stamp: rz_node::now_stamp(),
            frame_id: "bench".into(),
        },
        episode: (i as u64) / len,
        step: (i as u64 % len) as u32,
        data: (0..cli.obs_dim)
            .map(|d| (((i * 7 + d * 13) % 17) as f64 - 8.0) * 0.01)
            .collect(),
    }
}

/// One soak window's counters.
#[derive(Default)]
struct Window {
    sent: u64,
    answered: u64,
    lost: u64,
    fallbacks: u64,
    received: u64,
    rtt: Vec<f32>,
}

impl Window {
    /// Counts a received Action; one that answers an outstanding observation adds its RTT.
    fn answer(
        &mut self,
        a: &Action,
        outstanding: &mut std::collections::HashMap<(u64, u32, u32), Instant>,
    ) {
        self.received += 1;
        let s = a.observation_stamp;
        if let Some(t) = outstanding.remove(&(s.sec as u64, s.nanosec, a.step)) {
            self.answered += 1;
            self.rtt.push(t.elapsed().as_secs_f32() * 1e3);
            self.fallbacks += u64::from(a.source != Action::SOURCE_SEARCH);
        }
    }

    fn line(&self, index: u64, t_s: f64, outstanding: usize) -> serde_json::Value {
        serde_json::json!({
            "rz_bench_node": "window", "window": index, "t_s": t_s, "sent": self.sent,
            "answered": self.answered, "lost": self.lost, "fallbacks": self.fallbacks,
            "received": self.received, "outstanding": outstanding,
            "rtt_p50_ms": quantile(&self.rtt, 0.5), "rtt_p99_ms": quantile(&self.rtt, 0.99),
            "rtt_max_ms": quantile(&self.rtt, 1.0),
        })
    }
}

/// The agent's Action subscription as the bench reads it (one bound for every mode).
trait Answers:
    futures::Stream<Item = ros2_client::ReadResult<(Action, ros2_client::MessageInfo)>> + Unpin
{
}

impl<S> Answers for S where
    S: futures::Stream<Item = ros2_client::ReadResult<(Action, ros2_client::MessageInfo)>> + Unpin
{
}

/// Soak mode: open-loop at `cli.rate_hz`, a JSON line per window, a total at the end.
async fn soak(
    cli: &Cli,
    obs_pub: &ros2_client::Publisher<Observation>,
    stream: &mut impl Answers,
) -> Result<()> {
    use std::collections::HashMap;
    let period = Duration::from_secs_f64(1.0 / cli.rate_hz);
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut report = tokio::time::interval(Duration::from_secs_f64(cli.window_s));
    report.tick().await;
    let (t0, end) = (
        Instant::now(),
        Instant::now() + Duration::from_secs_f64(cli.duration_s),
    );
    let mut outstanding: HashMap<(u64, u32, u32), Instant> = HashMap::new();
    let (mut w, mut total, mut index, mut i) = (Window::default(), Window::default(), 0u64, 0usize);
    while Instant::now() < end {
        tokio::select! {
            _ = tick.tick() => {
                let obs = observation(cli, i);
                i += 1;
                let key = (obs.header.stamp.sec as u64, obs.header.stamp.nanosec, obs.step);
                obs_pub.publish(obs).map_err(|e| anyhow::anyhow!("publish: {e:?}"))?;
                outstanding.insert(key, Instant::now());
                w.sent += 1;
            }
            _ = report.tick() => {
                let late = Instant::now() - Duration::from_secs(2);
                let before = outstanding.len();
                outstanding.retain(|_, t| *t > late);
                w.lost += (before - outstanding.len()) as u64;
                println!("{}", w.line(index, t0.elapsed().as_secs_f64(), outstanding.len()));
                total.sent += w.sent; total.answered += w.answered; total.lost += w.lost;
                total.fallbacks += w.fallbacks; total.received += w.received;
                total.rtt.append(&mut w.rtt);
                w = Window::default();
                index += 1;
            }
            m = stream.next() => {
                if let Some(Ok((a, _))) = m {
                    w.answer(&a, &mut outstanding);
                }
            }
        }
    }
    // Drain answers to the last observations for up to 1 s.
    let drain = tokio::time::sleep(Duration::from_secs(1));
    tokio::pin!(drain);
    while !outstanding.is_empty() {
        tokio::select! {
            _ = &mut drain => break,
            m = stream.next() => {
                if let Some(Ok((a, _))) = m {
                    w.answer(&a, &mut outstanding);
                }
            }
        }
    }
    // The last (partial) window: what is still outstanding is lost.
    w.lost += outstanding.len() as u64;
    if w.sent > 0 {
        println!("{}", w.line(index, t0.elapsed().as_secs_f64(), 0));
    }
    total.sent += w.sent;
    total.answered += w.answered;
    total.lost += w.lost;
    total.fallbacks += w.fallbacks;
    total.received += w.received;
    total.rtt.append(&mut w.rtt);
    let mut line = total.line(index, t0.elapsed().as_secs_f64(), 0);
    line["rz_bench_node"] = "summary".into();
    line["rate_hz"] = cli.rate_hz.into();
    println!("{line}");
    Ok(())
}

async fn run(cli: Cli) -> Result<()> {
    let domain = domain_id_from_env()?;
    let mut ros = RosNode::start("rz_bench_node", "/", domain)?;
    let ns = rz_node::names::validate_namespace(&cli.ns)?;
    let act_sub = ros.subscription::<Action>(&TopicName::resolve("action", &ns)?, qos(true, 10))?;
    let obs_pub =
        ros.publisher::<Observation>(&TopicName::resolve("observation", &ns)?, qos(true, 10))?;
    let wait = cli.wait_s;
    if wait <= 0.0 && cli.rate_hz <= 0.0 {
        bail!("--wait-s 0 needs soak mode (--rate-hz)");
    }
    if wait > 0.0 && !within(wait, obs_pub.wait_for_subscription(&ros.node)).await {
        bail!("no agent subscribed to observation within {wait} s");
    }
    if wait > 0.0 && !within(wait, act_sub.wait_for_publisher(&ros.node)).await {
        bail!("no agent publishing action within {wait} s");
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut stream = Box::pin(act_sub.async_stream());
    if cli.rate_hz > 0.0 {
        soak(&cli, &obs_pub, &mut stream).await?;
        drop(stream);
        ros.shutdown().await;
        return Ok(());
    }
    let trips = round_trips(&cli, &obs_pub, &mut stream).await?;
    trips.report(&cli)?;
    drop(stream);
    ros.shutdown().await;
    Ok(())
}

/// What the round-trip mode measured.
struct RoundTrips {
    /// Round-trip times of the answered measured observations, ms.
    rtt: Vec<f32>,
    /// The agent's own `latency_ms` of those answers.
    agent_ms: Vec<f32>,
    /// Observations (warm-up included) without an answer within 2 s.
    lost: u64,
    /// Measured answers that came from the fallback.
    fallbacks: u64,
    /// Seconds the whole loop took.
    wall: f64,
}

/// Round-trip mode: `cli.warmup + cli.count` observations, each published once its
/// predecessor was answered or given up on; returns what the measured ones took.
async fn round_trips(
    cli: &Cli,
    obs_pub: &ros2_client::Publisher<Observation>,
    stream: &mut impl Answers,
) -> Result<RoundTrips> {
    let (mut rtt, mut agent_ms, mut lost, mut fallbacks) = (Vec::new(), Vec::new(), 0u64, 0u64);
    let t_all = Instant::now();
    for i in 0..cli.warmup + cli.count {
        let ep = (i as u64) / u64::from(cli.episode_len.max(1));
        let step = (i as u64 % u64::from(cli.episode_len.max(1))) as u32;
        let obs = observation(cli, i);
        let stamp = obs.header.stamp;
        debug_assert_eq!((obs.episode, obs.step), (ep, step));
        let t = Instant::now();
        obs_pub
            .publish(obs)
            .map_err(|e| anyhow::anyhow!("publish: {e:?}"))?;
        match answer_to(stream, stamp).await {
            Some(a) if i >= cli.warmup => {
                rtt.push(t.elapsed().as_secs_f32() * 1e3);
                agent_ms.push(a.latency_ms);
                if a.source != Action::SOURCE_SEARCH {
                    fallbacks += 1;
                }
            }
            Some(_) => {}
            None => lost += 1,
        }
    }
    Ok(RoundTrips {
        rtt,
        agent_ms,
        lost,
        fallbacks,
        wall: t_all.elapsed().as_secs_f64(),
    })
}

/// The first Action on `stream` answering the observation stamped `stamp`; `None` when none
/// arrives within 2 s or the stream ends.
async fn answer_to(stream: &mut impl Answers, stamp: Time) -> Option<Action> {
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
    got.ok().flatten()
}

impl RoundTrips {
    /// Prints the summary line and, with `--samples`, writes every sample; returns an error
    /// when the samples file cannot be written.
    fn report(&self, cli: &Cli) -> Result<()> {
        let (rtt, agent_ms) = (&self.rtt, &self.agent_ms);
        println!(
            "{}",
            serde_json::json!({
                "rz_bench_node": "summary", "obs_dim": cli.obs_dim, "n": rtt.len(),
                "lost": self.lost, "fallbacks": self.fallbacks,
                "rtt_p50_ms": quantile(rtt, 0.5), "rtt_p99_ms": quantile(rtt, 0.99),
                "rtt_max_ms": quantile(rtt, 1.0),
                "agent_p50_ms": quantile(agent_ms, 0.5), "agent_p99_ms": quantile(agent_ms, 0.99),
                "round_trips_per_s": (cli.warmup + cli.count) as f64 / self.wall,
            })
        );
        if let Some(path) = &cli.samples {
            let v = serde_json::json!({"rtt_ms": rtt, "agent_ms": agent_ms});
            std::fs::write(path, v.to_string())
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(())
    }
}

fn main() -> Result<()> {
    // Float mode: left as it is (subnormals kept). The probe only publishes observations and
    // times replies; it loads no checkpoint, so it never went through the loader that used to
    // switch flush-to-zero on; to flush, call `rz_fpu::flush_denormals()` here.
    let cli = Cli::parse();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    rt.block_on(run(cli))
}
