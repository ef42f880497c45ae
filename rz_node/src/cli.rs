//! The command line every node binary shares: the binary's own clap flags, `--params-file`,
//! `-p NAME=VALUE`, `--print-params`, and the ROS arguments after `--ros-args` (parsed by
//! [`crate::params`]). A binary flattens [`NodeArgs`] into its clap struct, implements
//! [`NodeCli`], and gets its node name, namespace and typed parameters from [`NodeCommandLine`].

use std::path::PathBuf;

use clap::Parser;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::NodeError;
use crate::params::{RosArgs, cli_map, domain_id_from_env, resolve, split_ros_args};
use crate::ros::NodeIdentity;

/// The options every node binary has (`#[command(flatten)]` them into its clap struct).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct NodeArgs {
    /// YAML parameters (flat, or `<node name>: {ros__parameters: ...}`).
    #[arg(long)]
    pub params_file: Option<PathBuf>,
    /// Any parameter, NAME=VALUE (repeatable).
    #[arg(long = "param", short = 'p')]
    pub param: Vec<String>,
    /// Print the resolved parameters as YAML and exit.
    #[arg(long)]
    pub print_params: bool,
}

/// A node binary's clap struct, which carries the shared [`NodeArgs`].
pub trait NodeCli: Parser {
    /// The flattened shared options.
    fn node_args(&self) -> &NodeArgs;
}

/// A parsed node command line: the binary's flags, the ROS arguments, and the node's name and
/// namespace after `-r __node:=` / `-r __ns:=` remapping.
#[derive(Debug)]
pub struct NodeCommandLine<C> {
    /// The binary's own flags.
    pub cli: C,
    /// What `--ros-args` carried; `--params-file` of the binary comes first in `params_files`, so
    /// the ROS ones override it.
    pub ros: RosArgs,
    /// The node name (`-r __node:=name`, else the binary's name).
    pub node: String,
    /// The namespace (`-r __ns:=/ns`, else `/`).
    pub namespace: String,
}

impl<C: NodeCli> NodeCommandLine<C> {
    /// [`Self::parse`] of this process's arguments.
    pub fn from_env(name: &str) -> Result<Self, NodeError> {
        let argv: Vec<String> = std::env::args().skip(1).collect();
        Self::parse(name, &argv)
    }

    /// Parses `argv` (without the program name) of the binary `name`. Clap prints help and
    /// exits on `--help`, and exits with a usage error on a bad flag, as every CLI does.
    pub fn parse(name: &str, argv: &[String]) -> Result<Self, NodeError> {
        let (own, mut ros) = split_ros_args(argv)?;
        let cli = C::parse_from(std::iter::once(name.to_string()).chain(own));
        if let Some(f) = &cli.node_args().params_file {
            ros.params_files.insert(0, f.display().to_string());
        }
        let node = ros.node_name.clone().unwrap_or_else(|| name.to_string());
        let namespace = ros.namespace.clone().unwrap_or_else(|| "/".into());
        Ok(Self {
            cli,
            ros,
            node,
            namespace,
        })
    }

    /// The typed parameters `P` from, in rising precedence: `P`'s defaults, the params files,
    /// `--ros-args -p`, then the binary's `flags` (`(name, value given)`) and its `-p NAME=VALUE`.
    pub fn resolve<P: DeserializeOwned>(
        &self,
        flags: Vec<(&str, Option<String>)>,
    ) -> Result<P, NodeError> {
        let cli = cli_map(flags, &self.cli.node_args().param)?;
        resolve(&self.ros, &self.node, cli)
    }

    /// The node's identity on the graph, with the domain from `ROS_DOMAIN_ID` (read here, so
    /// `--print-params` works whatever the environment holds).
    pub fn identity(&self) -> Result<NodeIdentity, NodeError> {
        Ok(NodeIdentity {
            name: self.node.clone(),
            namespace: self.namespace.clone(),
            remaps: self.ros.remaps.clone(),
            domain_id: domain_id_from_env()?,
            enclave: self.ros.enclave.clone(),
        })
    }

    /// With `--print-params`, prints `params` as YAML and returns true (the binary then exits
    /// without starting the node); otherwise returns false.
    pub fn print_params<P: Serialize>(&self, params: &P) -> Result<bool, NodeError> {
        if !self.cli.node_args().print_params {
            return Ok(false);
        }
        let yaml = serde_yaml::to_string(params)
            .map_err(|e| NodeError::Param(format!("cannot print the parameters: {e}")))?;
        print!("{yaml}");
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Parser, Debug)]
    struct TestCli {
        #[arg(long)]
        rate: Option<String>,
        #[command(flatten)]
        node: NodeArgs,
    }

    impl NodeCli for TestCli {
        fn node_args(&self) -> &NodeArgs {
            &self.node
        }
    }

    #[derive(Debug, Default, Deserialize, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct TestParams {
        rate: f64,
        topic: String,
    }

    fn args(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn flags_override_ros_args_and_names_follow_remaps() {
        let line = NodeCommandLine::<TestCli>::parse(
            "rz_test",
            &args(&[
                "--rate",
                "2.5",
                "-p",
                "topic=/b",
                "--ros-args",
                "-p",
                "rate:=1.0",
                "-p",
                "topic:=/a",
                "-r",
                "__node:=renamed",
                "-r",
                "__ns:=/robot1",
            ]),
        )
        .expect("parses");
        assert_eq!(line.node, "renamed");
        assert_eq!(line.namespace, "/robot1");
        let id = line.identity().expect("identity");
        assert_eq!(
            (id.name.as_str(), id.namespace.as_str()),
            ("renamed", "/robot1")
        );
        assert_eq!(
            id.topic("observation").expect("topic").as_str(),
            "/robot1/observation"
        );
        let p: TestParams = line
            .resolve(vec![("rate", line.cli.rate.clone())])
            .expect("resolves");
        assert_eq!(
            p,
            TestParams {
                rate: 2.5,
                topic: "/b".into()
            }
        );
        assert!(!line.print_params(&()).expect("no --print-params"));
    }

    #[test]
    fn defaults_apply_and_unknown_parameters_are_errors() {
        let line = NodeCommandLine::<TestCli>::parse("rz_test", &args(&["--print-params"]))
            .expect("parses");
        assert_eq!(
            (line.node.as_str(), line.namespace.as_str()),
            ("rz_test", "/")
        );
        let p: TestParams = line.resolve(vec![("rate", None)]).expect("defaults");
        assert_eq!(p, TestParams::default());
        let bad = NodeCommandLine::<TestCli>::parse("rz_test", &args(&["-p", "speed=3"]))
            .expect("parses");
        let err = bad
            .resolve::<TestParams>(vec![])
            .expect_err("speed is not a parameter");
        assert!(err.to_string().contains("speed"), "{err}");
    }
}
