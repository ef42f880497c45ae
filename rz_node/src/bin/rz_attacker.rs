//! `rz_attacker`: observation perturbation between the simulator and the agent (see
//! `rz_node::attacker`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use rz_node::attacker::{self, AttackerParams};
use rz_node::params::{cli_map, domain_id_from_env, resolve, split_ros_args};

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
    /// l_inf budget in raw observation units.
    #[arg(long)]
    eps: Option<String>,
    /// Drill schedule (overrides --mode/--eps).
    #[arg(long)]
    schedule: Option<String>,
    /// Drill schedule as a YAML list of {mode, eps, start_s, end_s}.
    #[arg(long)]
    schedule_file: Option<String>,
    /// YAML parameters.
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
    let cli = Cli::parse_from(std::iter::once("rz_attacker".to_string()).chain(own));
    if let Some(f) = &cli.params_file {
        ros.params_files.insert(0, f.display().to_string());
    }
    let node = ros
        .node_name
        .clone()
        .unwrap_or_else(|| "rz_attacker".into());
    let ns = ros.namespace.clone().unwrap_or_else(|| "/".into());
    let flags = cli_map(
        vec![
            ("mode", cli.mode),
            ("eps", cli.eps),
            ("schedule", cli.schedule),
            ("schedule_file", cli.schedule_file),
        ],
        &cli.param,
    )?;
    let params: AttackerParams = resolve(&ros, &node, flags)?;
    let schedule = params.schedule()?;
    for s in schedule.segments() {
        attacker::make_attacker(&s.mode, s.eps)?;
    }
    if cli.print_params {
        print!("{}", serde_yaml::to_string(&params)?);
        return Ok(());
    }
    let domain = domain_id_from_env()?;
    let stats = rz_node::block_on(1, attacker::run(params, &node, &ns, &ros.remaps, domain))
        .context("tokio runtime")??;
    let v = rz_node::summary_json("rz_attacker", &stats)?;
    eprintln!(
        "[INFO] rz_attacker: {} observations, max linf {}, {} eps violations",
        stats.observations, stats.max_linf, stats.eps_violations
    );
    println!("{v}");
    Ok(())
}
