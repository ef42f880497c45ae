//! `rz topic list|echo|hz`: a stand-in for the `ros2 topic` CLI (not on PyPI), over
//! ros2-client. `echo` and `hz` understand the rz_msgs types.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use futures::StreamExt;
use serde::Serialize;
use serde::de::DeserializeOwned;

use rz_msgs::{
    Action, AgentDiagnostics, Observation, PerturbationInfo, RosMessage, SearchInfo, StepFeedback,
};
use rz_node::names::TopicName;
use rz_node::params::domain_id_from_env;
use rz_node::ros::{RosNode, qos};

/// Topic tools over ros2-client (ROS_DOMAIN_ID from the environment).
#[derive(Parser, Debug)]
#[command(name = "rz")]
struct Cli {
    #[command(subcommand)]
    cmd: Top,
}

#[derive(Subcommand, Debug)]
enum Top {
    /// Topic commands.
    Topic {
        #[command(subcommand)]
        cmd: TopicCmd,
    },
}

#[derive(Subcommand, Debug)]
enum TopicCmd {
    /// Topics discovered within --wait-s, with their types.
    List {
        /// Discovery time (at most 60 s).
        #[arg(long, default_value_t = 2.0)]
        wait_s: f64,
        /// Stop waiting as soon as every one of these topics (absolute names, as listed) is
        /// discovered (repeatable).
        /// Secured discovery takes longer under load: name what you expect, give a long --wait-s.
        #[arg(long)]
        until: Vec<String>,
    },
    /// Prints messages as JSON lines.
    Echo {
        /// Topic name (absolute, or relative to /).
        topic: String,
        /// Stop after this many messages (0: never).
        #[arg(long, default_value_t = 0)]
        count: u64,
        /// Give up after this long (0: never).
        #[arg(long, default_value_t = 0.0)]
        timeout_s: f64,
        /// Time to discover the topic's type.
        #[arg(long, default_value_t = 5.0)]
        wait_s: f64,
    },
    /// Prints the message rate every --window-s.
    Hz {
        /// Topic name.
        topic: String,
        /// Averaging window.
        #[arg(long, default_value_t = 1.0)]
        window_s: f64,
        /// Stop after this long (0: never).
        #[arg(long, default_value_t = 0.0)]
        duration_s: f64,
        /// Time to discover the topic's type.
        #[arg(long, default_value_t = 5.0)]
        wait_s: f64,
    },
}

/// `rt/ns/name` (a DDS topic of ROS topic `/ns/name`) → `/ns/name`; services and DDS-internal
/// topics → `None`.
fn ros_topic(dds: &str) -> Option<String> {
    dds.strip_prefix("rt/").map(|rest| format!("/{rest}"))
}

fn ros_type(dds: &str) -> String {
    // rz_msgs::msg::dds_::Observation_ -> rz_msgs/msg/Observation
    dds.replace("::dds_::", "::")
        .trim_end_matches('_')
        .replace("::", "/")
}

#[derive(Clone, Copy)]
enum Mode {
    Echo { count: u64 },
    Hz { window_s: f64 },
}

async fn consume<M>(ros: &mut RosNode, t: &TopicName, mode: Mode, limit_s: f64) -> Result<()>
where
    M: RosMessage + Serialize + DeserializeOwned + 'static,
{
    let sub = ros.subscription::<M>(t, qos(true, 100))?;
    let mut stream = Box::pin(sub.async_stream());
    let start = Instant::now();
    let end = (limit_s > 0.0).then(|| start + Duration::from_secs_f64(limit_s));
    let (mut n, mut window_n, mut window_t) = (0u64, 0u64, Instant::now());
    let tick_s = match mode {
        Mode::Hz { window_s } => window_s.max(0.05),
        Mode::Echo { .. } => 0.2,
    };
    let mut tick = tokio::time::interval(Duration::from_secs_f64(tick_s));
    loop {
        if end.is_some_and(|e| Instant::now() >= e) {
            break;
        }
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = tick.tick() => {
                if let Mode::Hz { .. } = mode {
                    let dt = window_t.elapsed().as_secs_f64();
                    if dt > 0.0 && n > 0 {
                        println!("{t}: {:.1} Hz ({window_n} msgs in {dt:.2} s, {n} total)", window_n as f64 / dt);
                    }
                    window_n = 0;
                    window_t = Instant::now();
                }
            }
            m = stream.next() => match m {
                None => break,
                Some(Err(e)) => eprintln!("receive error: {e:?}"),
                Some(Ok((msg, _))) => {
                    n += 1;
                    window_n += 1;
                    if let Mode::Echo { count } = mode {
                        println!("{}", serde_json::to_string(&msg)?);
                        if count > 0 && n >= count {
                            break;
                        }
                    }
                }
            },
        }
    }
    Ok(())
}

async fn find_type(ros: &RosNode, t: &TopicName, wait_s: f64) -> Result<String> {
    let start = Instant::now();
    loop {
        if let Some(d) = ros
            .context
            .discovered_topics()
            .into_iter()
            .find(|d| ros_topic(&d.name).as_deref() == Some(t.as_str()))
        {
            return Ok(ros_type(&d.type_name));
        }
        if start.elapsed().as_secs_f64() > wait_s {
            bail!("topic {t} not discovered within {wait_s} s");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The discovered topics (ROS name, ROS type), sorted, after `wait_s` or as soon as every
/// topic of `until` is among them.
async fn list_topics(ros: &RosNode, wait_s: f64, until: &[String]) -> Vec<(String, String)> {
    let start = Instant::now();
    let wait = Duration::from_secs_f64(wait_s.clamp(0.0, 60.0));
    loop {
        let mut topics: Vec<(String, String)> = ros
            .context
            .discovered_topics()
            .into_iter()
            .filter_map(|d| Some((ros_topic(&d.name)?, ros_type(&d.type_name))))
            .collect();
        topics.sort();
        topics.dedup();
        let found = |u: &String| topics.iter().any(|(n, _)| n == u);
        let done = !until.is_empty() && until.iter().all(found);
        if done || start.elapsed() >= wait {
            return topics;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn run(cli: Cli) -> Result<()> {
    let domain = domain_id_from_env()?;
    let name = format!("rz_topic_{}", std::process::id());
    let mut ros = RosNode::start(&name, "/", domain)?;
    let Top::Topic { cmd } = cli.cmd;
    let (topic, mode, limit_s, wait_s) = match cmd {
        TopicCmd::List { wait_s, until } => {
            for (n, ty) in list_topics(&ros, wait_s, &until).await {
                println!("{n} [{ty}]");
            }
            ros.shutdown().await;
            return Ok(());
        }
        TopicCmd::Echo {
            topic,
            count,
            timeout_s,
            wait_s,
        } => (topic, Mode::Echo { count }, timeout_s, wait_s),
        TopicCmd::Hz {
            topic,
            window_s,
            duration_s,
            wait_s,
        } => (topic, Mode::Hz { window_s }, duration_s, wait_s),
    };
    let t = TopicName::resolve(&topic, "/")?;
    let ty = find_type(&ros, &t, wait_s).await?;
    let r = match ty.as_str() {
        "rz_msgs/msg/Observation" => consume::<Observation>(&mut ros, &t, mode, limit_s).await,
        "rz_msgs/msg/Action" => consume::<Action>(&mut ros, &t, mode, limit_s).await,
        "rz_msgs/msg/StepFeedback" => consume::<StepFeedback>(&mut ros, &t, mode, limit_s).await,
        "rz_msgs/msg/PerturbationInfo" => {
            consume::<PerturbationInfo>(&mut ros, &t, mode, limit_s).await
        }
        "rz_msgs/msg/SearchInfo" => consume::<SearchInfo>(&mut ros, &t, mode, limit_s).await,
        "rz_msgs/msg/AgentDiagnostics" => {
            consume::<AgentDiagnostics>(&mut ros, &t, mode, limit_s).await
        }
        other => Err(anyhow::anyhow!(
            "type {other} is not supported (rz_msgs types only)"
        )),
    };
    ros.shutdown().await;
    r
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
