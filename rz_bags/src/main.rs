//! `rz_bags`: inspect and benchmark RobustZero MCAP bags.
//!
//! - `rz_bags info FILE [--json]`: topics, message counts, duration, episodes and returns (for
//!   a recovered bag, also how many episodes were rebuilt from their messages).
//! - `rz_bags cat FILE [--topic T]... [--episode N]`: messages as JSON lines.
//! - `rz_bags record-synthetic FILE`: synthetic Hopper episodes through the background Recorder.
//! - `rz_bags bench [--json OUT] [--episodes N]`: write/read throughput of Hopper episodes.
//!
//! Republishing a bag on ROS 2 topics is the ROS side's: `rz_republish` of crate rz_node,
//! which depends on this crate (never the other way round).

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use std::time::{Duration, Instant};

use rz_bags::{BagReader, Compression, Recorder, RecorderOptions, bench};
use rz_msgs::AnyMessage;
use serde::Serialize;

#[derive(Parser)]
#[command(
    name = "rz_bags",
    version,
    about = "Inspect and benchmark RobustZero MCAP bags"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Topics, message counts, duration, episodes with their returns.
    Info {
        /// The bag (.mcap).
        file: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Print messages as JSON lines: {"topic", "type", "log_time_ns", "message"}.
    Cat {
        /// The bag (.mcap).
        file: PathBuf,
        /// Only these topics (repeatable; default all).
        #[arg(long)]
        topic: Vec<String>,
        /// Only the messages of this episode (by its recorded time window).
        #[arg(long)]
        episode: Option<u64>,
    },
    /// Record synthetic Hopper episodes through the background Recorder, paced in real time
    /// (for demos and the SIGKILL test). Note: no signal handler; SIGINT ends it like SIGKILL.
    RecordSynthetic {
        /// The bag to write.
        file: PathBuf,
        /// Episodes to record.
        #[arg(long, default_value_t = 2)]
        episodes: u64,
        /// Steps per episode.
        #[arg(long, default_value_t = 1000)]
        steps: u32,
        /// Steps per second.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Flush interval of the recorder in milliseconds.
        #[arg(long, default_value_t = 1000)]
        flush_ms: u64,
    },
    /// Measure write and read throughput for Hopper-sized episodes, zstd and uncompressed.
    Bench {
        /// Also write the results as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Episodes of 1000 steps per measurement.
        #[arg(long, default_value_t = 5)]
        episodes: u64,
        /// Repetitions; the best is reported.
        #[arg(long, default_value_t = 3)]
        repeats: u32,
    },
}

fn info(file: &PathBuf, json: bool) -> Result<()> {
    let bag = BagReader::open(file)?;
    let topics = bag.topics();
    let episodes = bag.episodes()?;
    let range = bag.time_range();
    let duration_s = range.map_or(0.0, |(a, b)| b.saturating_sub(a) as f64 * 1e-9);
    if json {
        let v = serde_json::json!({
            "file": file.display().to_string(),
            "bytes": bag.file_size(),
            "recovery": bag.recovery(),
            "start_ns": range.map(|r| r.0),
            "end_ns": range.map(|r| r.1),
            "duration_s": duration_s,
            "topics": topics,
            "episodes": episodes,
        });
        println!("{v}");
        return Ok(());
    }
    println!("file:      {} ({} bytes)", file.display(), bag.file_size());
    if let Some(r) = bag.recovery() {
        println!(
            "recovered: summary unusable ({}); {} complete chunks read",
            r.summary_problem, r.complete_chunks
        );
        if let Some(why) = &r.stopped_by {
            println!("           scan stopped: {why}");
        }
        println!(
            "           episodes: {} rebuilt from their messages (record lost), {} cut mid-episode (not listed)",
            r.recovered_episodes, r.unfinished_episodes
        );
    }
    println!("duration:  {duration_s:.3} s");
    println!(
        "messages:  {}",
        topics.iter().map(|t| t.message_count).sum::<u64>()
    );
    println!("topics:");
    for t in &topics {
        println!("  {:<28} {:>8}  {}", t.topic, t.message_count, t.type_name);
    }
    println!("episodes:  {}", episodes.len());
    for e in &episodes {
        let end = match (e.terminated, e.truncated, e.complete) {
            (true, _, _) => "terminated",
            (_, true, _) => "truncated",
            (_, _, false) => "incomplete",
            _ => "ended",
        };
        let attack = if e.attack_modes.is_empty() {
            "-"
        } else {
            &e.attack_modes
        };
        println!(
            "  #{:<5} steps {:>5}  return {:>12.3}  {:>8.3} s  {:<10}  attack {} (eps<={})  {}{}",
            e.episode,
            e.steps,
            e.episode_return,
            e.duration_s(),
            end,
            attack,
            e.max_eps,
            e.env,
            if e.recovered { "  [recovered]" } else { "" }
        );
    }
    Ok(())
}

/// One line of `rz_bags cat` (a struct, so the fields keep the .msg order).
#[derive(Serialize)]
struct Line<'a> {
    topic: &'a str,
    #[serde(rename = "type")]
    type_name: &'a str,
    log_time_ns: u64,
    message: AnyMessage,
}

fn cat(file: &PathBuf, topics: &[String], episode: Option<u64>) -> Result<()> {
    let bag = BagReader::open(file)?;
    if let Some(r) = bag.recovery() {
        eprintln!(
            "rz_bags: summary unusable ({}), recovered {} complete chunks",
            r.summary_problem, r.complete_chunks
        );
    }
    let topics: Vec<&str> = topics.iter().map(String::as_str).collect();
    let messages = match episode {
        None => bag.messages(&topics)?,
        Some(n) => {
            let episodes = bag.episodes()?;
            let Some(e) = episodes.iter().find(|e| e.episode == n) else {
                bail!("episode {n} is not recorded in {}", file.display());
            };
            bag.episode_messages(e, &topics)?
        }
    };
    let mut out = BufWriter::new(std::io::stdout().lock());
    for m in messages {
        let line = Line {
            topic: &m.topic,
            type_name: &m.type_name,
            log_time_ns: m.log_time,
            message: m.decode()?,
        };
        writeln!(out, "{}", serde_json::to_string(&line)?)?;
    }
    out.flush()?;
    Ok(())
}

fn run_bench(json: Option<&PathBuf>, episodes: u64, repeats: u32) -> Result<()> {
    let mut results = Vec::new();
    for c in [Compression::Zstd, Compression::None] {
        let r = bench::run(&bench::HOPPER, episodes, c, repeats)?;
        println!(
            "{:<5} {} msgs, {:.2} MB file ({:.0} B/step): write {:.0} msg/s {:.1} MB/s, read {:.0} msg/s {:.1} MB/s",
            r.compression,
            r.messages,
            r.file_bytes as f64 / 1e6,
            r.bytes_per_step,
            r.write_msgs_per_s,
            r.write_payload_mb_per_s,
            r.read_msgs_per_s,
            r.read_payload_mb_per_s
        );
        results.push(r);
    }
    let latency = bench::record_call_latency(&bench::HOPPER, 1000.0)?;
    println!(
        "Recorder::record_at on the caller's thread, {} steps x 6 messages at {} steps/s: p50 {} ns, p99 {} ns, max {} ns, dropped {}",
        latency.steps,
        latency.steps_per_s,
        latency.p50_ns,
        latency.p99_ns,
        latency.max_ns,
        latency.dropped
    );
    if let Some(path) = json {
        let v =
            serde_json::json!({"shape": bench::HOPPER, "results": results, "record_call": latency});
        std::fs::write(path, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn record_synthetic(
    file: &PathBuf,
    episodes: u64,
    steps: u32,
    rate: f64,
    flush_ms: u64,
) -> Result<()> {
    let options = RecorderOptions {
        flush_interval: Duration::from_millis(flush_ms),
        ..RecorderOptions::default()
    };
    let recorder = Recorder::create(file, options)?;
    let shape = bench::EpisodeShape {
        steps,
        ..bench::HOPPER
    };
    let period = Duration::from_secs_f64(1.0 / rate.max(1e-3));
    let start = Instant::now();
    let mut n = 0u32;
    for e in 0..episodes {
        for s in 0..steps {
            let t = rz_bags_now_ns();
            for (topic, m) in bench::step_messages(&shape, e, s, t) {
                recorder.record_at(topic, m, t);
            }
            n += 1;
            if let Some(wait) = (period * n).checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        eprintln!("rz_bags: episode {e} recorded");
    }
    let stats = recorder.finish()?;
    println!("{}", serde_json::to_string(&stats)?);
    Ok(())
}

fn rz_bags_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Info { file, json } => info(&file, json),
        Command::Cat {
            file,
            topic,
            episode,
        } => cat(&file, &topic, episode),
        Command::RecordSynthetic {
            file,
            episodes,
            steps,
            rate,
            flush_ms,
        } => record_synthetic(&file, episodes, steps, rate, flush_ms),
        Command::Bench {
            json,
            episodes,
            repeats,
        } => run_bench(json.as_ref(), episodes, repeats),
    }
}
