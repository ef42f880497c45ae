//! `rz_agent`: the RobustZero controller as a ROS 2 node (see `rz_node::agent`).

use anyhow::{Context, Result};
use clap::Parser;

use rz_node::agent::{self, AgentParams};
use rz_node::cli::{NodeArgs, NodeCli, NodeCommandLine};

/// RobustZero agent node: Observation in, sampled-MCTS Action out.
#[derive(Parser, Debug)]
#[command(
    name = "rz_agent",
    after_help = "ROS arguments after --ros-args: -p name:=value, -r from:=to, -r __ns:=/ns, \
-r __node:=name, --params-file FILE. Precedence: defaults < params files < --ros-args < flags. \
ROS_DOMAIN_ID is read from the environment. Parameters: see --print-params."
)]
struct Cli {
    /// Run folder from rz_train, or untrained:OBS:ACT (e.g. untrained:11:3).
    #[arg(long)]
    checkpoint: Option<String>,
    /// Simulations per search.
    #[arg(long)]
    num_simulations: Option<String>,
    /// Search deadline in milliseconds.
    #[arg(long)]
    deadline_ms: Option<String>,
    /// hold-last | zero | policy-head-only.
    #[arg(long)]
    fallback: Option<String>,
    #[command(flatten)]
    node: NodeArgs,
}

impl NodeCli for Cli {
    fn node_args(&self) -> &NodeArgs {
        &self.node
    }
}

fn main() -> Result<()> {
    let line = NodeCommandLine::<Cli>::from_env("rz_agent")?;
    let cli = &line.cli;
    let params: AgentParams = line.resolve(vec![
        ("checkpoint", cli.checkpoint.clone()),
        ("num_simulations", cli.num_simulations.clone()),
        ("deadline_ms", cli.deadline_ms.clone()),
        ("fallback", cli.fallback.clone()),
    ])?;
    params.validate()?;
    if line.print_params(&params)? {
        return Ok(());
    }
    // Float mode: subnormals flushed to zero when the checkpoint was trained so
    // (`flush_denormals` in its config.json), as `rz_train eval` plays it. Loading the
    // checkpoint (rz_store) does not switch it; it is set here, on the main thread before the
    // runtime and the search worker start, so that every thread inherits it.
    if rz_node::model::wants_flush_denormals(&params.checkpoint) && !rz_fpu::flush_denormals() {
        eprintln!(
            "[WARN] rz_agent: flush_denormals is set but this CPU architecture has no flush-to-zero mode here; subnormals are kept"
        );
    }
    let id = line.identity()?;
    let stats = rz_node::block_on(2, agent::run(params, &id)).context("tokio runtime")??;
    let v = rz_node::summary_json("rz_agent", &stats)?;
    eprintln!(
        "[INFO] rz_agent: {} observations, {} actions ({} search, {} fallback), {} deadline misses, p50 {:.2} ms p99 {:.2} ms",
        stats.observations,
        stats.actions,
        stats.search_actions,
        stats.fallback_actions,
        stats.deadline_misses,
        stats.latency_p50_ms,
        stats.latency_p99_ms
    );
    println!("{v}");
    Ok(())
}
