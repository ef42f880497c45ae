//! Property-based fuzzing of the parameter / YAML parser (`rz_node::params`, issue 31,
//! "Fuzzing"), run by plain `cargo test`: arbitrary and structured argument vectors through
//! `split_ros_args` and on into the agent's and attacker's typed parameters (`resolve`) and the
//! topic remappings; arbitrary strings through `parse_value` and `cli_map`; generated and
//! mutated YAML documents through `params_from_yaml`. Errors are fine, panics are not. The
//! committed libFuzzer corpus (`fuzz/corpus/params/`) replays with the checks of
//! `fuzz/fuzz_targets/params.rs`.
//!
//! Cases per property: `RZ_FUZZ_CASES` (default 2,000; `tests/ci.d/17-fuzz.sh` runs more).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::Config;
use rz_node::agent::AgentParams;
use rz_node::attacker::AttackerParams;
use rz_node::names::TopicName;
use rz_node::params::{RosArgs, cli_map, params_from_yaml, parse_value, resolve, split_ros_args};
use serde_yaml::Value;

fn cases() -> u32 {
    std::env::var("RZ_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2_000)
}

fn config() -> Config {
    Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    }
}

// ---- strategies ----

/// Any text, control characters and multi-byte ones included.
fn text() -> impl Strategy<Value = String> {
    prop::collection::vec(any::<char>(), 0..16).prop_map(|v| v.into_iter().collect())
}

/// Fragments that mean something to YAML or to rcl's argument syntax.
fn special() -> impl Strategy<Value = String> {
    prop::sample::select(vec![
        "",
        " ",
        ":=",
        ":",
        "=",
        "-",
        "--",
        "[",
        "]",
        "{",
        "}",
        "[1, 2",
        "{a: b}",
        "&a [*a, *a]",
        "*a",
        "!!binary aGk=",
        "!!float",
        "!tag x",
        "0x1F",
        "0o17",
        ".inf",
        "-.nan",
        "~",
        "null",
        "true",
        "yes",
        "1e400",
        "-0",
        "99999999999999999999999",
        "'quoted",
        "\"dq\\",
        "#c",
        "|",
        ">",
        "? k",
        "%YAML 1.2",
        "---",
        "...",
        "\t",
        "\n",
        "\u{feff}",
        "/",
        "//",
        "__",
        "/**",
        "~/x",
        "{node}",
        "ros__parameters",
    ])
    .prop_map(str::to_owned)
}

fn piece() -> impl Strategy<Value = String> {
    prop_oneof![text(), special(), "[a-z_/]{0,8}"]
}

/// One argv token: a flag rcl knows, a `name:=value` pair, or anything.
fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => prop::sample::select(vec![
            "--ros-args", "--", "-p", "--param", "-r", "--remap", "--params-file", "--log-level",
            "--enclave", "-e", "--disable-rosout-logs", "--disable-stdout-logs",
            "--enable-rosout-logs", "--frobnicate", "--checkpoint", "--help-not",
        ])
        .prop_map(str::to_owned),
        3 => (piece(), piece()).prop_map(|(k, v)| format!("{k}:={v}")),
        2 => (
            prop::sample::select(vec!["__ns", "__node", "__name", "observation", "/a/action"]),
            piece()
        )
            .prop_map(|(k, v)| format!("{k}:={v}")),
        1 => (
            prop::sample::select(vec![
                "num_simulations", "deadline_ms", "fallback", "qos", "seed", "record",
                "allowed_publishers", "eps", "mode", "schedule",
            ]),
            piece()
        )
            .prop_map(|(k, v)| format!("{k}:={v}")),
        2 => piece(),
    ]
}

fn argv() -> impl Strategy<Value = Vec<String>> {
    prop::collection::vec(token(), 0..14)
}

/// A YAML value up to a few levels deep, keys drawn so the ROS layout appears.
fn yaml_value() -> impl Strategy<Value = Value> {
    let scalar = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        (-1e9f64..1e9).prop_map(Value::from),
        "\\PC{0,10}".prop_map(Value::from),
    ];
    scalar.prop_recursive(4, 32, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Sequence),
            prop::collection::vec((key(), inner), 0..5).prop_map(|kv| {
                Value::Mapping(kv.into_iter().map(|(k, v)| (Value::from(k), v)).collect())
            }),
        ]
    })
}

fn key() -> impl Strategy<Value = String> {
    prop_oneof![
        prop::sample::select(vec![
            "/**",
            "rz_agent",
            "/rz_agent",
            "ros__parameters",
            "num_simulations",
            "deadline_ms",
            "fallback",
            "other",
        ])
        .prop_map(str::to_owned),
        "[a-z_][a-z0-9_]{0,8}",
    ]
}

/// How a YAML text is damaged.
#[derive(Debug, Clone)]
enum Edit {
    Insert { at: usize, s: String },
    Truncate { at: usize },
    Delete { at: usize, n: usize },
    DuplicateLine { line: usize },
    Indent { line: usize, by: usize },
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), piece()).prop_map(|(at, s)| Edit::Insert { at, s }),
        any::<usize>().prop_map(|at| Edit::Truncate { at }),
        (any::<usize>(), 1usize..6).prop_map(|(at, n)| Edit::Delete { at, n }),
        any::<usize>().prop_map(|line| Edit::DuplicateLine { line }),
        (any::<usize>(), 1usize..5).prop_map(|(line, by)| Edit::Indent { line, by }),
    ]
}

/// `at` moved down to a char boundary of `s`.
fn boundary(s: &str, at: usize) -> usize {
    let mut at = at % (s.len() + 1);
    while !s.is_char_boundary(at) {
        at -= 1;
    }
    at
}

fn apply(s: &mut String, e: &Edit) {
    match e {
        Edit::Insert { at, s: ins } => {
            let at = boundary(s, *at);
            s.insert_str(at, ins);
        }
        Edit::Truncate { at } => {
            let at = boundary(s, *at);
            s.truncate(at);
        }
        Edit::Delete { at, n } => {
            let a = boundary(s, *at);
            let b = boundary(s, (a + n).min(s.len()));
            if b > a {
                s.replace_range(a..b, "");
            }
        }
        Edit::DuplicateLine { line } | Edit::Indent { line, .. } => {
            let mut lines: Vec<String> = s.lines().map(str::to_owned).collect();
            if lines.is_empty() {
                return;
            }
            let i = line % lines.len();
            match e {
                Edit::DuplicateLine { .. } => {
                    let l = lines[i].clone();
                    lines.insert(i, l);
                }
                Edit::Indent { by, .. } => lines[i].insert_str(0, &" ".repeat(*by)),
                _ => {}
            }
            *s = lines.join("\n");
        }
    }
}

// ---- the checks ----

/// What a node does with its command line, minus files and the network: split, merge a params
/// document, resolve typed parameters and topic names. The same as `fuzz/fuzz_targets/params.rs`
/// with the real parameter structs.
fn exercise(argv: &[String], yaml: Option<&str>) -> Result<(), TestCaseError> {
    let Ok((own, mut ros)) = split_ros_args(argv) else {
        return Ok(());
    };
    prop_assert!(own.len() <= argv.len());
    prop_assert!(ros.params.len() + ros.remaps.len() <= argv.len());
    if let Some(ns) = &ros.namespace {
        prop_assert!(ns.starts_with('/'), "namespace {ns:?}");
    }
    // Never read files named by the input.
    ros.params_files.clear();
    if let Some(Ok(map)) = yaml.map(|t| params_from_yaml(t, "rz_agent")) {
        ros.params.extend(map);
    }
    let _ = resolve::<AgentParams>(&ros, "rz_agent", BTreeMap::new());
    let _ = resolve::<AttackerParams>(&ros, "rz_attacker", BTreeMap::new());
    let cli = cli_map(vec![("num_simulations", argv.first().cloned())], argv);
    if let Ok(cli) = cli {
        let _ = resolve::<AgentParams>(&ros, "rz_agent", cli);
    }
    let ns = ros.namespace.clone().unwrap_or_else(|| "/".into());
    for name in ["observation", "action", "/abs/topic"] {
        if let Ok(t) = TopicName::resolve_remapped(name, &ns, &ros.remaps) {
            prop_assert!(t.as_str().starts_with('/'));
        }
    }
    Ok(())
}

/// The fuzz target's input convention: the text split at NULs is the argv, and the whole text
/// is also a params document and a `-p` value.
fn check_fuzz_input(data: &[u8]) -> Result<(), TestCaseError> {
    let text = String::from_utf8_lossy(data);
    let argv: Vec<String> = text.split('\0').map(str::to_owned).collect();
    let _ = parse_value(&text);
    let _ = cli_map(Vec::new(), &argv);
    exercise(&argv, Some(&text))
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn argument_vectors_never_panic(argv in argv()) {
        exercise(&argv, None)?;
        // The same tokens after an explicit --ros-args.
        let mut with = vec!["--ros-args".to_owned()];
        with.extend(argv);
        exercise(&with, None)?;
    }

    #[test]
    fn parse_value_never_panics(s in prop_oneof![text(), special(), piece()]) {
        let v = parse_value(&s);
        if s.trim().is_empty() {
            prop_assert_eq!(v, Value::String(String::new()));
        }
    }

    #[test]
    fn cli_pairs_never_panic(pairs in prop::collection::vec(
        (piece(), prop::sample::select(vec!["=", ":=", "", "=="]), piece())
            .prop_map(|(k, eq, v)| format!("{k}{eq}{v}")),
        0..6,
    )) {
        if let Ok(map) = cli_map(Vec::new(), &pairs) {
            prop_assert!(map.keys().all(|k| !k.is_empty()));
        }
    }

    #[test]
    fn flat_yaml_documents_read_back(
        entries in prop::collection::btree_map(
            "[a-z_][a-z0-9_]{0,8}",
            prop_oneof![
                any::<bool>().prop_map(Value::from),
                any::<i64>().prop_map(Value::from),
                "\\PC{0,10}".prop_map(Value::from),
            ],
            0..6,
        ),
    ) {
        let doc: serde_yaml::Mapping =
            entries.iter().map(|(k, v)| (Value::from(k.as_str()), v.clone())).collect();
        let text = serde_yaml::to_string(&doc).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let back = params_from_yaml(&text, "rz_agent")
            .map_err(|e| TestCaseError::fail(format!("{e}: {text:?}")))?;
        prop_assert_eq!(back, entries);
    }

    #[test]
    fn generated_and_mutated_yaml_never_panics(
        doc in yaml_value(),
        edits in prop::collection::vec(edit(), 0..5),
        argv in argv(),
    ) {
        let mut text = serde_yaml::to_string(&doc).unwrap_or_default();
        for e in &edits {
            apply(&mut text, e);
        }
        let _ = params_from_yaml(&text, "rz_agent");
        let _ = params_from_yaml(&text, "");
        exercise(&argv, Some(&text))?;
    }

    #[test]
    fn arbitrary_fuzz_inputs_pass_the_target_checks(
        data in prop::collection::vec(any::<u8>(), 0..200),
    ) {
        check_fuzz_input(&data)?;
    }
}

/// Nesting far past any real file is an error from the parser's recursion limit (128), not a
/// stack overflow (the process would abort). 2,000 levels: serde_yaml 0.9 (libyaml) scans
/// the whole document before that error, in time quadratic in the flow nesting depth
/// (measured in release: `{a: ` x 4,000 in 0.3 s, x 16,000 in 3.7 s), so deeper inputs are
/// slow, not fatal; see fuzz/README.md.
#[test]
fn deeply_nested_yaml_is_an_error() {
    let t0 = Instant::now();
    for open in ["[", "{a: ", "- "] {
        let text = open.repeat(2_000);
        assert!(params_from_yaml(&text, "rz_agent").is_err(), "{open}");
        assert_eq!(parse_value(&text), Value::String(text.clone()), "{open}");
    }
    assert!(t0.elapsed() < Duration::from_secs(20), "{:?}", t0.elapsed());
}

/// An alias bomb (each level references the previous one nine times) is refused or bounded,
/// quickly: it must not expand to 10^9 nodes.
#[test]
fn yaml_alias_bomb_is_bounded() {
    let mut text = String::from("a: &a [x, x, x, x, x, x, x, x, x]\n");
    let mut prev = 'a';
    for name in ['b', 'c', 'd', 'e', 'f', 'g', 'h', 'i'] {
        let refs = vec![format!("*{prev}"); 9].join(", ");
        text.push_str(&format!("{name}: &{name} [{refs}]\n"));
        prev = name;
    }
    let t0 = Instant::now();
    let _ = params_from_yaml(&text, "rz_agent");
    let _ = parse_value(&text);
    assert!(t0.elapsed() < Duration::from_secs(10), "{:?}", t0.elapsed());
}

/// `split_ros_args` with a flag at the very end that wants a value: an error naming it, for
/// every flag that takes one.
#[test]
fn flags_missing_their_value_are_errors() {
    for flag in [
        "-p",
        "--param",
        "-r",
        "--remap",
        "--params-file",
        "--enclave",
        "-e",
    ] {
        let argv = vec!["--ros-args".to_owned(), flag.to_owned()];
        assert!(split_ros_args(&argv).is_err(), "{flag}");
    }
    assert_eq!(
        split_ros_args(&[]).expect("empty").1,
        RosArgs::default(),
        "no arguments, no ROS arguments"
    );
}

fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/params")
}

/// The committed coverage-guided corpus replays with the target's checks.
#[test]
fn committed_fuzz_corpus_replays() {
    let dir = corpus_dir();
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("dir entry").path();
        let data = std::fs::read(&path).expect("corpus file");
        if let Err(e) = check_fuzz_input(&data) {
            panic!("{}: {e}", path.display());
        }
        n += 1;
    }
    assert!(n >= 10, "only {n} corpus files in {}", dir.display());
}

/// Writes the fuzz target's seed inputs (argv vectors joined by NULs, and params files in
/// both layouts) into `fuzz/corpus/params/`. Run by hand before a long fuzzing run:
/// `cargo test -p rz_node --test fuzz_params -- --ignored write_seed_corpus`.
#[test]
#[ignore = "writes files into fuzz/corpus; run by hand"]
fn write_seed_corpus() {
    let dir = corpus_dir();
    std::fs::create_dir_all(&dir).expect("corpus dir");
    let seeds = [
        "--checkpoint\0x\0--ros-args\0-p\0num_simulations:=25\0-p\0fallback:=zero\0-r\0observation:=/sim/obs\0-r\0__ns:=/robot1\0-r\0__node:=agent2\0--\0--verbose",
        "--ros-args\0--params-file\0p.yaml\0--log-level\0debug\0-e\0/enclave\0--disable-rosout-logs",
        "--ros-args\0-p\0allowed_publishers:=[a1, b2]\0-p\0deadline_ms:=5.0\0-p\0record:=",
        "num_simulations: 10\nfallback: zero\n",
        "/**:\n  ros__parameters:\n    deadline_ms: 5.0\nrz_agent:\n  ros__parameters:\n    num_simulations: 7\nother:\n  ros__parameters:\n    num_simulations: 99\n",
        "/rz_agent:\n  ros__parameters:\n    allowed_publishers: [x, y]\n    limits: {a: 1.5}\n",
        "a: &a [1, 2]\nb: *a\nc: !!str 3\n",
        "num_simulations=5\0deadline_ms=2.5\0fallback=hold-last",
        "-p\0x:=1\0-r\0a:=b",
        "--ros-args\0-r\0__ns:=/bad//ns",
    ];
    for (i, s) in seeds.iter().enumerate() {
        std::fs::write(dir.join(format!("seed-{i:02}")), s).expect("write");
    }
}
