//! Parameter / YAML parser (rz_node's params.rs and names.rs, via the shim in src/lib.rs):
//! the input, as text, is split at NULs into an argv for `split_ros_args`, parsed whole as a
//! params file (`params_from_yaml`) and as a `-p` value (`parse_value`), and as `NAME=VALUE`
//! pairs for `cli_map`; the results are merged into a typed struct with `resolve` and the
//! remappings resolved as topic names. Errors are fine, panics are not.
#![no_main]

use std::collections::BTreeMap;

use libfuzzer_sys::fuzz_target;
use rz_fuzz::names::TopicName;
use rz_fuzz::params::{cli_map, params_from_yaml, parse_value, resolve, split_ros_args};

#[derive(serde::Deserialize, Debug)]
#[serde(default, deny_unknown_fields)]
#[allow(dead_code)]
struct Typed {
    num_simulations: u32,
    deadline_ms: f64,
    fallback: String,
    record: Option<String>,
    verbose: bool,
    topics: Vec<String>,
    limits: BTreeMap<String, f64>,
}

impl Default for Typed {
    fn default() -> Self {
        Self {
            num_simulations: 50,
            deadline_ms: 20.0,
            fallback: "hold_last".into(),
            record: None,
            verbose: false,
            topics: Vec::new(),
            limits: BTreeMap::new(),
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let argv: Vec<String> = text.split('\0').map(str::to_owned).collect();
    let _ = parse_value(&text);
    let from_file = params_from_yaml(&text, "rz_agent");
    let cli = cli_map(vec![("num_simulations", argv.first().cloned())], &argv[1..]);
    if let Ok((_own, mut ros)) = split_ros_args(&argv) {
        // Never read files named by the input.
        ros.params_files.clear();
        if let Ok(map) = from_file {
            ros.params.extend(map);
        }
        let _ = resolve::<Typed>(&ros, "rz_agent", cli.unwrap_or_default());
        let ns = ros.namespace.clone().unwrap_or_else(|| "/".into());
        for name in ["observation", "action", "/abs/topic"] {
            let _ = TopicName::resolve_remapped(name, &ns, &ros.remaps);
        }
    }
});
