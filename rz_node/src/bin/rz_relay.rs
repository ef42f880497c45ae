//! `rz_relay`: joins the simulator's plain DDS domain to the secured domain of the attacker
//! and the agent (see `rz_node::relay`).

use anyhow::{Context, Result};
use clap::Parser;

use rz_node::cli::{NodeArgs, NodeCli, NodeCommandLine};
use rz_node::relay::{self, RelayParams};

/// RobustZero domain relay: observations and step feedback from the plain domain into the
/// secured one (ROS_DOMAIN_ID, DDS Security from ROS_SECURITY_* and --enclave), actions back.
#[derive(Parser, Debug)]
#[command(
    name = "rz_relay",
    after_help = "ROS arguments after --ros-args: -p name:=value, -r from:=to, -r __ns:=/ns, \
-r __node:=name, --params-file FILE, --enclave /name."
)]
struct Cli {
    /// The plain (unsecured) domain of the simulator.
    #[arg(long)]
    plain_domain_id: Option<String>,
    #[command(flatten)]
    node: NodeArgs,
}

impl NodeCli for Cli {
    fn node_args(&self) -> &NodeArgs {
        &self.node
    }
}

fn main() -> Result<()> {
    // Float mode: left as it is; the relay copies messages and computes nothing.
    let line = NodeCommandLine::<Cli>::from_env("rz_relay")?;
    let params: RelayParams =
        line.resolve(vec![("plain_domain_id", line.cli.plain_domain_id.clone())])?;
    if line.print_params(&params)? {
        return Ok(());
    }
    let id = line.identity()?;
    params.plain_domain(id.domain_id)?;
    let stats = rz_node::block_on(1, relay::run(params, &id)).context("tokio runtime")??;
    eprintln!(
        "[INFO] rz_relay: {} observations and {} feedback in, {} actions out ({} publish errors)",
        stats.observations, stats.feedback, stats.actions, stats.publish_errors
    );
    println!("{}", rz_node::summary_json("rz_relay", &stats)?);
    Ok(())
}
