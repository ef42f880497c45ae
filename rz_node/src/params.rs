//! Parameters the ROS way: a YAML params file, `--ros-args -p name:=value`, `-r from:=to`
//! remappings, `-r __ns:=/ns` and `-r __node:=name`, plus the binary's own CLI flags. Every
//! source fills one YAML mapping (precedence: defaults < params file < `--ros-args` < CLI
//! flags) which is then deserialised into the node's typed parameter struct, so unknown names
//! and wrong types are errors.

use std::collections::BTreeMap;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde_yaml::Value;

use crate::error::NodeError;
use crate::names::{validate_namespace, validate_node_name};

/// What `--ros-args ... [--]` carried.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosArgs {
    /// `-p name:=value` (values parsed as YAML, as rcl does).
    pub params: BTreeMap<String, Value>,
    /// `-r from:=to` topic remappings, in order.
    pub remaps: Vec<(String, String)>,
    /// `-r __ns:=/ns`.
    pub namespace: Option<String>,
    /// `-r __node:=name`.
    pub node_name: Option<String>,
    /// `--params-file FILE` (may repeat).
    pub params_files: Vec<String>,
    /// `--enclave /name` (`-e`): the DDS Security enclave in `ROS_SECURITY_KEYSTORE`.
    pub enclave: Option<String>,
}

/// Splits argv (without the program name) into the node's own arguments and `--ros-args`.
pub fn split_ros_args(argv: &[String]) -> Result<(Vec<String>, RosArgs), NodeError> {
    let mut own = Vec::new();
    let mut ros = RosArgs::default();
    let mut i = 0;
    let mut in_ros = false;
    while i < argv.len() {
        let a = &argv[i];
        if a == "--ros-args" {
            in_ros = true;
        } else if in_ros && a == "--" {
            in_ros = false;
        } else if in_ros {
            let next = || {
                argv.get(i + 1).cloned().ok_or(NodeError::RosArgs {
                    arg: a.clone(),
                    reason: "missing value",
                })
            };
            match a.as_str() {
                "-p" | "--param" => {
                    let (k, v) = split_assign(&next()?)?;
                    ros.params.insert(k, parse_value(&v));
                    i += 1;
                }
                "-r" | "--remap" => {
                    let (k, v) = split_assign(&next()?)?;
                    match k.as_str() {
                        "__ns" => ros.namespace = Some(validate_namespace(&v)?),
                        "__node" | "__name" => {
                            validate_node_name(&v)?;
                            ros.node_name = Some(v);
                        }
                        _ => ros.remaps.push((k, v)),
                    }
                    i += 1;
                }
                "--params-file" => {
                    ros.params_files.push(next()?);
                    i += 1;
                }
                "--enclave" | "-e" => {
                    ros.enclave = Some(next()?);
                    i += 1;
                }
                "--log-level" => i += 1,
                "--disable-rosout-logs" | "--disable-stdout-logs" | "--enable-rosout-logs" => {}
                _ => {
                    return Err(NodeError::RosArgs {
                        arg: a.clone(),
                        reason: "unsupported (use -p, -r or --params-file)",
                    });
                }
            }
        } else {
            own.push(a.clone());
        }
        i += 1;
    }
    Ok((own, ros))
}

fn split_assign(s: &str) -> Result<(String, String), NodeError> {
    match s.split_once(":=") {
        Some((k, v)) if !k.is_empty() => Ok((k.to_string(), v.to_string())),
        _ => Err(NodeError::RosArgs {
            arg: s.to_string(),
            reason: "expected name:=value",
        }),
    }
}

/// Parses a `-p` value as a YAML scalar (`3` → int, `true` → bool, `a` → string, empty →
/// empty string).
pub fn parse_value(v: &str) -> Value {
    if v.trim().is_empty() {
        return Value::String(String::new());
    }
    if nesting_depth(v) > MAX_YAML_NESTING {
        return Value::String(v.to_string());
    }
    serde_yaml::from_str::<Value>(v).unwrap_or_else(|_| Value::String(v.to_string()))
}

/// Deepest flow or block nesting a parameter may have: serde_yaml refuses more than 128 levels
/// anyway, but only after work that grows with the square of the depth (16,000 levels: 3.7 s),
/// so deeper input is refused before it is parsed.
pub const MAX_YAML_NESTING: usize = 128;

/// An upper bound of the nesting depth of YAML `text`: open `[`/`{` brackets, or `- ` sequence
/// entries and `key: ` mappings opened on one line (quotes are not special: a conservative
/// count).
fn nesting_depth(text: &str) -> usize {
    let (mut depth, mut max) = (0usize, 0usize);
    for line in text.lines() {
        let openers = line.matches("- ").count() + line.matches(": ").count();
        max = max.max(depth + openers);
        for c in line.chars() {
            match c {
                '[' | '{' => {
                    depth += 1;
                    max = max.max(depth + openers);
                }
                ']' | '}' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
    }
    max
}

/// Reads a params file: either a flat mapping, or the ROS layout
/// `node_name: {ros__parameters: {...}}` (also `/**`), taking the entries for `node`.
pub fn read_params_file(path: &Path, node: &str) -> Result<BTreeMap<String, Value>, NodeError> {
    let text = std::fs::read_to_string(path).map_err(|source| NodeError::Io {
        path: path.display().to_string(),
        source,
    })?;
    params_from_yaml(&text, node)
}

/// See [`read_params_file`].
pub fn params_from_yaml(text: &str, node: &str) -> Result<BTreeMap<String, Value>, NodeError> {
    let depth = nesting_depth(text);
    if depth > MAX_YAML_NESTING {
        return Err(NodeError::Param(format!(
            "params YAML nests {depth} levels deep (at most {MAX_YAML_NESTING})"
        )));
    }
    let doc: Value =
        serde_yaml::from_str(text).map_err(|e| NodeError::Param(format!("params YAML: {e}")))?;
    let Value::Mapping(map) = doc else {
        if doc.is_null() {
            return Ok(BTreeMap::new());
        }
        return Err(NodeError::Param("params YAML must be a mapping".into()));
    };
    let mut out = BTreeMap::new();
    let ros_layout = map.values().any(|v| v.get("ros__parameters").is_some());
    if ros_layout {
        for key in ["/**", node, &format!("/{node}")] {
            if let Some(Value::Mapping(p)) = map.get(key).and_then(|v| v.get("ros__parameters")) {
                for (k, v) in p {
                    out.insert(key_string(k)?, v.clone());
                }
            }
        }
    } else {
        for (k, v) in &map {
            out.insert(key_string(k)?, v.clone());
        }
    }
    Ok(out)
}

fn key_string(k: &Value) -> Result<String, NodeError> {
    k.as_str()
        .map(str::to_string)
        .ok_or_else(|| NodeError::Param(format!("parameter name {k:?} is not a string")))
}

/// Merges the sources in precedence order and deserialises the typed parameters `P`
/// (`P` should be `#[serde(default, deny_unknown_fields)]`).
pub fn resolve<P: DeserializeOwned>(
    ros: &RosArgs,
    node: &str,
    cli: BTreeMap<String, Value>,
) -> Result<P, NodeError> {
    let mut all = BTreeMap::new();
    for f in &ros.params_files {
        all.extend(read_params_file(Path::new(f), node)?);
    }
    all.extend(ros.params.clone());
    all.extend(cli);
    let map: serde_yaml::Mapping = all
        .into_iter()
        .map(|(k, v)| (Value::String(k), v))
        .collect();
    serde_yaml::from_value(Value::Mapping(map)).map_err(|e| NodeError::Param(e.to_string()))
}

/// Turns `--name value` CLI flags and generic `NAME=VALUE` pairs into parameter entries.
pub fn cli_map(
    flags: Vec<(&str, Option<String>)>,
    pairs: &[String],
) -> Result<BTreeMap<String, Value>, NodeError> {
    let mut out = BTreeMap::new();
    for (k, v) in flags {
        if let Some(v) = v {
            out.insert(k.to_string(), parse_value(&v));
        }
    }
    for pair in pairs {
        let (k, v) = pair
            .split_once('=')
            .filter(|(k, _)| !k.is_empty())
            .ok_or_else(|| NodeError::Param(format!("--param {pair:?}: expected NAME=VALUE")))?;
        out.insert(k.to_string(), parse_value(v));
    }
    Ok(out)
}

/// `ROS_DOMAIN_ID` from the environment (0 when unset; an error when not in 0..=232).
pub fn domain_id_from_env() -> Result<u16, NodeError> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(s) if s.trim().is_empty() => Ok(0),
        Ok(s) => match s.trim().parse::<u16>() {
            Ok(d) if d <= 232 => Ok(d),
            _ => Err(NodeError::Param(format!(
                "ROS_DOMAIN_ID={s:?} is not an integer in 0..=232"
            ))),
        },
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn nesting_beyond_the_limit_is_refused_before_parsing() {
        for open in ["[", "{", "{a: ", "- "] {
            let deep = open.repeat(50_000);
            let e = params_from_yaml(&deep, "n").expect_err(open);
            assert!(e.to_string().contains("levels deep"), "{open}: {e}");
            assert_eq!(parse_value(&deep), Value::String(deep.clone()));
        }
        let ok = "a: {b: [1, 2, {c: 3}]}\nd:\n  - 4\n";
        assert_eq!(params_from_yaml(ok, "n").expect("shallow").len(), 2);
        assert!(nesting_depth(&"[".repeat(MAX_YAML_NESTING)) <= MAX_YAML_NESTING);
    }

    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_string).collect()
    }

    #[test]
    fn splits_ros_args() {
        let (own, ros) = split_ros_args(&args(
            "--checkpoint x --ros-args -p num_simulations:=25 -p fallback:=zero \
             -r observation:=/sim/obs -r __ns:=/robot1 -r __node:=agent2 -- --verbose",
        ))
        .expect("parses");
        assert_eq!(own, args("--checkpoint x --verbose"));
        assert_eq!(ros.params["num_simulations"], Value::from(25));
        assert_eq!(ros.params["fallback"], Value::from("zero"));
        assert_eq!(ros.remaps, vec![("observation".into(), "/sim/obs".into())]);
        assert_eq!(ros.namespace.as_deref(), Some("/robot1"));
        assert_eq!(ros.node_name.as_deref(), Some("agent2"));
        assert_eq!(parse_value(""), Value::from(""));
        assert_eq!(parse_value("0.5"), Value::from(0.5));
    }

    #[test]
    fn rejects_malformed_ros_args() {
        assert!(split_ros_args(&args("--ros-args -p x=1")).is_err());
        assert!(split_ros_args(&args("--ros-args -p")).is_err());
        assert!(split_ros_args(&args("--ros-args -r __ns:=/bad//ns")).is_err());
        assert!(split_ros_args(&args("--ros-args --frobnicate")).is_err());
    }

    #[test]
    fn reads_flat_and_ros_layout_yaml() {
        let flat =
            params_from_yaml("num_simulations: 10\nfallback: zero\n", "rz_agent").expect("flat");
        assert_eq!(flat["num_simulations"], Value::from(10));
        let ros = params_from_yaml(
            "/**:\n  ros__parameters:\n    deadline_ms: 5.0\nrz_agent:\n  ros__parameters:\n    num_simulations: 7\nother:\n  ros__parameters:\n    num_simulations: 99\n",
            "rz_agent",
        )
        .expect("ros layout");
        assert_eq!(ros["num_simulations"], Value::from(7));
        assert_eq!(ros["deadline_ms"], Value::from(5.0));
    }

    #[derive(serde::Deserialize, Debug, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct P {
        a: u32,
        b: String,
    }
    impl Default for P {
        fn default() -> Self {
            Self {
                a: 1,
                b: "x".into(),
            }
        }
    }

    #[test]
    fn precedence_and_unknown_names() {
        let (_, ros) = split_ros_args(&args("--ros-args -p a:=5 -p b:=ros")).expect("ok");
        let mut cli = BTreeMap::new();
        cli.insert("b".to_string(), Value::from("cli"));
        let p: P = resolve(&ros, "n", cli).expect("ok");
        assert_eq!(
            p,
            P {
                a: 5,
                b: "cli".into()
            }
        );
        let (_, ros) = split_ros_args(&args("--ros-args -p c:=1")).expect("ok");
        assert!(resolve::<P>(&ros, "n", BTreeMap::new()).is_err());
        let (_, ros) = split_ros_args(&args("--ros-args -p a:=notanumber")).expect("ok");
        assert!(resolve::<P>(&ros, "n", BTreeMap::new()).is_err());
    }
}
