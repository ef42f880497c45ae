//! `rz_agent`: the RobustZero controller as a ROS 2 node (see `rz_node::agent`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use rz_node::agent::{self, AgentParams};
use rz_node::params::{cli_map, domain_id_from_env, resolve, split_ros_args};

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
    /// YAML parameters (flat, or `rz_agent: {ros__parameters: ...}`).
    #[arg(long)]
    params_file: Option<PathBuf>,
    /// Any parameter, NAME=VALUE (repeatable).
    #[arg(long = "param", short = 'p')]
    param: Vec<String>,
    /// Print the resolved parameters as YAML and exit.
    #[arg(long)]
    print_params: bool,
}

fn main() -> Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (own, mut ros) = split_ros_args(&argv)?;
    let cli = Cli::parse_from(std::iter::once("rz_agent".to_string()).chain(own));
    if let Some(f) = &cli.params_file {
        ros.params_files.insert(0, f.display().to_string());
    }
    let node = ros.node_name.clone().unwrap_or_else(|| "rz_agent".into());
    let ns = ros.namespace.clone().unwrap_or_else(|| "/".into());
    let flags = cli_map(
        vec![
            ("checkpoint", cli.checkpoint),
            ("num_simulations", cli.num_simulations),
            ("deadline_ms", cli.deadline_ms),
            ("fallback", cli.fallback),
        ],
        &cli.param,
    )?;
    let params: AgentParams = resolve(&ros, &node, flags)?;
    params.validate()?;
    if cli.print_params {
        print!("{}", serde_yaml::to_string(&params)?);
        return Ok(());
    }
    let domain = domain_id_from_env()?;
    let stats = rz_node::block_on(2, agent::run(params, &node, &ns, &ros.remaps, domain))
        .context("tokio runtime")??;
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
