//! `rz_attacker`: observation perturbation between the simulator and the agent (see
//! `rz_node::attacker`).

use anyhow::{Context, Result};
use clap::Parser;

use rz_node::attacker::{self, AttackerParams};
use rz_node::cli::{NodeArgs, NodeCli, NodeCommandLine};

/// RobustZero attacker node: clean Observation in, perturbed Observation + PerturbationInfo out.
#[derive(Parser, Debug)]
#[command(
    name = "rz_attacker",
    after_help = "ROS arguments after --ros-args: -p name:=value, -r from:=to, -r __ns:=/ns, \
-r __node:=name, --params-file FILE. Schedule: \"clean:0-10,uniform@0.1:10-20,gaussian@0.2:20-30\" \
(seconds since the first observation; clean outside every segment)."
)]
struct Cli {
    /// none | uniform | gaussian.
    #[arg(long)]
    mode: Option<String>,
    /// l_inf budget (in --eps-unit).
    #[arg(long)]
    eps: Option<String>,
    /// raw | std (standard deviations of --victim's frozen observation normaliser).
    #[arg(long)]
    eps_unit: Option<String>,
    /// The agent's run folder whose normaliser measures a std eps.
    #[arg(long)]
    victim: Option<String>,
    /// Drill schedule (overrides --mode/--eps).
    #[arg(long)]
    schedule: Option<String>,
    /// Drill schedule as a YAML list of {mode, eps, start_s, end_s}.
    #[arg(long)]
    schedule_file: Option<String>,
    #[command(flatten)]
    node: NodeArgs,
}

impl NodeCli for Cli {
    fn node_args(&self) -> &NodeArgs {
        &self.node
    }
}

fn main() -> Result<()> {
    // Float mode: left as it is (subnormals kept). This node loads no agent checkpoint, so it
    // never went through the loader that used to switch flush-to-zero on; to flush, call
    // `rz_fpu::flush_denormals()` here, before the runtime starts.
    let line = NodeCommandLine::<Cli>::from_env("rz_attacker")?;
    let cli = &line.cli;
    let params: AttackerParams = line.resolve(vec![
        ("mode", cli.mode.clone()),
        ("eps", cli.eps.clone()),
        ("eps_unit", cli.eps_unit.clone()),
        ("victim", cli.victim.clone()),
        ("schedule", cli.schedule.clone()),
        ("schedule_file", cli.schedule_file.clone()),
    ])?;
    let schedule = params.schedule()?;
    let scale = params.std_scale()?;
    for s in schedule.segments() {
        attacker::make_attacker(&s.mode, s.eps, scale.as_ref())?;
    }
    if line.print_params(&params)? {
        return Ok(());
    }
    let id = line.identity()?;
    let stats = rz_node::block_on(1, attacker::run(params, &id)).context("tokio runtime")??;
    let v = rz_node::summary_json("rz_attacker", &stats)?;
    eprintln!(
        "[INFO] rz_attacker: {} observations, max linf {}, {} eps violations",
        stats.observations, stats.max_linf, stats.eps_violations
    );
    println!("{v}");
    Ok(())
}
