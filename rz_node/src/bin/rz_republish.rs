//! `rz_republish`: republishes a recorded MCAP bag on ROS 2 topics with the recorded timing
//! (see `rz_node::republish`).
//!
//! Exit status: 0 republished; 1 an error before or while republishing (bad arguments,
//! unknown topic or episode, unreadable file, nothing to republish); 3 the bag is damaged
//! (truncated or corrupt): every readable message was republished, the damage is reported on
//! stderr and in the summary's `damage` list.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Parser;

use rz_bags::plan::{BagPlan, Selection};
use rz_bags::{BagReader, TopicInfo};
use rz_node::cli::{NodeArgs, NodeCli, NodeCommandLine};
use rz_node::republish::{self, RepublishParams, RepublishStats};

/// Exit status of republishing a damaged bag.
const EXIT_DAMAGED: i32 = 3;

/// Republish a bag's messages on ROS 2 topics with their recorded relative timing.
#[derive(Parser, Debug)]
#[command(
    name = "rz_republish",
    after_help = "ROS arguments after --ros-args: -p name:=value, -r from:=to (recorded topic \
names are absolute: -r /rz/observation:=/robot1/observation), -r __node:=name, --params-file FILE. \
ROS_DOMAIN_ID is read from the environment. Parameters: see --print-params. Exit status: 0 done, \
1 error, 3 damaged bag (everything readable was republished, the damage is reported)."
)]
struct Cli {
    /// The bag (.mcap).
    file: PathBuf,
    /// Speed: 1.0 recorded, 2.0 twice as fast, 0.5 half, or max (no waiting).
    #[arg(long)]
    rate: Option<String>,
    /// Only these recorded topics (comma separated or repeated; default all).
    #[arg(long, num_args = 1.., value_delimiter = ',')]
    topics: Vec<String>,
    /// Only these episodes: 3, 0,2 or 1-4 (by the bag's episode index).
    #[arg(long)]
    episodes: Option<String>,
    #[command(flatten)]
    node: NodeArgs,
}

impl NodeCli for Cli {
    fn node_args(&self) -> &NodeArgs {
        &self.node
    }
}

fn main() -> Result<()> {
    let line = NodeCommandLine::<Cli>::from_env("rz_republish")?;
    let cli = &line.cli;
    let params = resolve_params(&line)?;
    if line.print_params(&params)? {
        return Ok(());
    }
    let id = line.identity()?;
    let (plan, damage) = load_plan(&cli.file, &params)?;
    eprintln!(
        "[INFO] rz_republish: {}: {} messages on {} topics over {:.3} s, rate {} (domain {})",
        cli.file.display(),
        plan.messages.len(),
        plan.topics.len(),
        plan.span_s(),
        params.rate,
        id.domain_id
    );
    let skipped = plan.skipped_topics.clone();
    let stats =
        rz_node::block_on(1, republish::run(plan, &params, &id)).context("tokio runtime")??;
    print_summary(&cli.file, &stats, &damage, &skipped)?;
    exit_status(&cli.file, &stats, &damage)
}

/// The republishing parameters: the flags `--rate`, `--topics` and `--episodes` over the ROS
/// parameters, validated.
fn resolve_params(line: &NodeCommandLine<Cli>) -> Result<RepublishParams> {
    let cli = &line.cli;
    let topics = (!cli.topics.is_empty()).then(|| cli.topics.join(","));
    let params: RepublishParams = line.resolve(vec![
        ("rate", cli.rate.clone()),
        ("topics", topics),
        ("episodes", cli.episodes.clone()),
    ])?;
    params.validate()?;
    Ok(params)
}

/// Reads the selected messages of the bag `file` into a plan; returns it with its damage
/// (taken out of the plan) after warning about the topics it skips. An error when nothing
/// is left to republish.
fn load_plan(file: &Path, params: &RepublishParams) -> Result<(BagPlan, Vec<String>)> {
    let bag = BagReader::open(file)?;
    let selection = Selection {
        topics: params.topics.clone(),
        episodes: params.episodes.clone(),
    };
    let mut plan = BagPlan::load(&bag, &selection)
        .with_context(|| format!("republishing {}", file.display()))?;
    drop(bag);
    let damage = std::mem::take(&mut plan.damage);
    for t in &plan.skipped_topics {
        eprintln!(
            "[WARN] rz_republish: skipping {} ({} messages): type {} is not an rz_msgs type",
            t.topic, t.message_count, t.type_name
        );
    }
    if plan.messages.is_empty() {
        if damage.is_empty() {
            bail!(
                "{}: nothing to republish (no message matches the selection)",
                file.display()
            );
        }
        bail!(
            "{}: nothing to republish, the bag is damaged: {}",
            file.display(),
            damage.join("; ")
        );
    }
    Ok((plan, damage))
}

/// Prints the JSON summary on stdout (the stats with the file, its damage and the skipped
/// topics) and a one-line report on stderr.
fn print_summary(
    file: &Path,
    stats: &RepublishStats,
    damage: &[String],
    skipped: &[TopicInfo],
) -> Result<()> {
    let mut v = rz_node::summary_json("rz_republish", stats)?;
    if let Some(m) = v.as_object_mut() {
        m.insert("file".into(), file.display().to_string().into());
        m.insert("damage".into(), serde_json::to_value(damage)?);
        m.insert("skipped_topics".into(), serde_json::to_value(skipped)?);
    }
    eprintln!(
        "[INFO] rz_republish: published {} of {} messages in {:.3} s ({} errors), lag p50 {:.2} ms p99 {:.2} ms{}",
        stats.published,
        stats.messages,
        stats.wall_s,
        stats.publish_errors,
        stats.lag_p50_ms,
        stats.lag_p99_ms,
        if stats.interrupted {
            ", interrupted"
        } else {
            ""
        }
    );
    println!("{v}");
    std::io::stdout().flush()?;
    Ok(())
}

/// Ends the process: exit status [`EXIT_DAMAGED`] for a damaged bag, an error when messages
/// could not be published, else `Ok`.
fn exit_status(file: &Path, stats: &RepublishStats, damage: &[String]) -> Result<()> {
    if !damage.is_empty() {
        eprintln!(
            "[ERROR] rz_republish: {} is damaged; republished every readable message. {}",
            file.display(),
            damage.join("; ")
        );
        std::process::exit(EXIT_DAMAGED);
    }
    if stats.publish_errors > 0 {
        bail!(
            "{} messages could not be published: {}",
            stats.publish_errors,
            stats.publish_error_samples.join("; ")
        );
    }
    Ok(())
}
