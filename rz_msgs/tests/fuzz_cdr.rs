//! Property-based fuzzing of the CDR decoder (issue 31, "Fuzzing"), run by plain `cargo test`:
//!
//! - round trip: `decode(encode(m))` is `m` bit for bit (NaN and infinities included) for
//!   arbitrary messages of every type;
//! - arbitrary bytes and mutated valid encodings (bit flips, truncation, inserted and deleted
//!   bytes, length prefixes overwritten with huge values) decode to a value or a [`MsgError`],
//!   never a panic, and a decoded value never holds more elements than the input had bytes
//!   (so a length prefix of 2^32 - 1 cannot make the decoder allocate 4 GiB or more);
//! - the committed libFuzzer corpus (`fuzz/corpus/cdr_decode/`) replays with the same checks
//!   as the coverage-guided target `fuzz/fuzz_targets/cdr_decode.rs`.
//!
//! Cases per property: `RZ_FUZZ_CASES` (default 2,000; `tests/ci.d/17-fuzz.sh` runs more).

use std::path::PathBuf;

use proptest::prelude::*;
use proptest::test_runner::Config;
use rz_msgs::{
    Action, AgentDiagnostics, AnyMessage, Header, MsgError, Observation, PerturbationInfo,
    SearchInfo, StepFeedback, Time,
};

fn cases() -> u32 {
    std::env::var("RZ_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2_000)
}

fn config() -> Config {
    Config {
        cases: cases(),
        // A failure is turned into a named regression test by hand, not a file in the tree.
        failure_persistence: None,
        ..Config::default()
    }
}

// ---- strategies ----

fn text() -> impl Strategy<Value = String> {
    // Any chars, NUL and multi-byte ones included.
    prop::collection::vec(any::<char>(), 0..10).prop_map(|v| v.into_iter().collect())
}

fn time() -> impl Strategy<Value = Time> {
    (any::<i32>(), any::<u32>()).prop_map(|(sec, nanosec)| Time { sec, nanosec })
}

fn header() -> impl Strategy<Value = Header> {
    (time(), text()).prop_map(|(stamp, frame_id)| Header { stamp, frame_id })
}

/// Every f64 class: normal, subnormal, zeros, infinities and NaN.
fn f64s() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(any::<f64>(), 0..12)
}

fn observation() -> impl Strategy<Value = Observation> {
    (header(), any::<u64>(), any::<u32>(), f64s()).prop_map(|(header, episode, step, data)| {
        Observation {
            header,
            episode,
            step,
            data,
        }
    })
}

fn action() -> impl Strategy<Value = Action> {
    (
        header(),
        time(),
        any::<u64>(),
        any::<u32>(),
        f64s(),
        prop::collection::vec(any::<i64>(), 0..6),
        any::<u8>(),
        any::<f32>(),
    )
        .prop_map(
            |(header, observation_stamp, episode, step, continuous, discrete, source, latency)| {
                Action {
                    header,
                    observation_stamp,
                    episode,
                    step,
                    continuous,
                    discrete,
                    source,
                    latency_ms: latency,
                }
            },
        )
}

fn step_feedback() -> impl Strategy<Value = StepFeedback> {
    (
        header(),
        any::<u64>(),
        any::<u32>(),
        any::<f64>(),
        any::<bool>(),
        any::<bool>(),
        any::<f64>(),
    )
        .prop_map(
            |(header, episode, step, reward, terminated, truncated, episode_return)| StepFeedback {
                header,
                episode,
                step,
                reward,
                terminated,
                truncated,
                episode_return,
            },
        )
}

fn perturbation_info() -> impl Strategy<Value = PerturbationInfo> {
    (
        header(),
        time(),
        any::<u64>(),
        any::<u32>(),
        text(),
        any::<f64>(),
        text(),
        f64s(),
        f64s(),
        any::<f64>(),
    )
        .prop_map(
            |(
                header,
                observation_stamp,
                episode,
                step,
                mode,
                eps,
                eps_unit,
                clean,
                perturbed,
                linf,
            )| {
                PerturbationInfo {
                    header,
                    observation_stamp,
                    episode,
                    step,
                    mode,
                    eps,
                    eps_unit,
                    clean,
                    perturbed,
                    linf,
                }
            },
        )
}

fn search_info() -> impl Strategy<Value = SearchInfo> {
    (
        (header(), time(), any::<u64>(), any::<u32>(), any::<f32>()),
        (any::<u32>(), any::<u32>(), any::<u32>(), any::<u32>()),
        f64s(),
        prop::collection::vec(any::<i64>(), 0..6),
        prop::collection::vec(any::<f32>(), 0..6),
    )
        .prop_map(
            |(
                (header, observation_stamp, episode, step, root_value),
                (num_simulations, num_sampled, continuous_dim, discrete_dim),
                sampled_continuous,
                sampled_discrete,
                visit_policy,
            )| SearchInfo {
                header,
                observation_stamp,
                episode,
                step,
                root_value,
                num_simulations,
                num_sampled,
                continuous_dim,
                discrete_dim,
                sampled_continuous,
                sampled_discrete,
                visit_policy,
            },
        )
}

fn agent_diagnostics() -> impl Strategy<Value = AgentDiagnostics> {
    (
        header(),
        prop::array::uniform4(any::<u64>()),
        prop::array::uniform3(any::<f32>()),
        prop::array::uniform5(any::<u64>()),
    )
        .prop_map(|(header, a, l, b)| AgentDiagnostics {
            header,
            observations_received: a[0],
            actions_published: a[1],
            deadline_misses: a[2],
            rejected_observations: a[3],
            latency_p50_ms: l[0],
            latency_p99_ms: l[1],
            latency_max_ms: l[2],
            lost_observations: b[0],
            publishers_seen: b[1],
            unexpected_publishers: b[2],
            runs_followed: b[3],
            observation_gaps: b[4],
        })
}

fn any_message() -> impl Strategy<Value = AnyMessage> {
    prop_oneof![
        observation().prop_map(AnyMessage::from),
        action().prop_map(AnyMessage::from),
        step_feedback().prop_map(AnyMessage::from),
        perturbation_info().prop_map(AnyMessage::from),
        search_info().prop_map(AnyMessage::from),
        agent_diagnostics().prop_map(AnyMessage::from),
    ]
}

/// How a valid encoding is damaged.
#[derive(Debug, Clone)]
enum Mutation {
    /// Flip bit `bit` of byte `at` (both taken modulo the length).
    Flip { at: usize, bit: u8 },
    /// Keep only the first `len` bytes (modulo the length + 1).
    Truncate { len: usize },
    /// Overwrite the 4-aligned word at `at` (a length prefix, often) with `value`.
    Word { at: usize, value: u32 },
    /// Insert `bytes` at `at`.
    Insert { at: usize, bytes: Vec<u8> },
    /// Delete `n` bytes from `at`.
    Delete { at: usize, n: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let huge = prop_oneof![
        Just(u32::MAX),
        Just(u32::MAX - 3),
        Just(1u32 << 31),
        Just(1u32 << 29),
        Just(0x0100_0000),
        Just(0),
        0u32..64,
        any::<u32>(),
    ];
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        any::<usize>().prop_map(|len| Mutation::Truncate { len }),
        (any::<usize>(), huge).prop_map(|(at, value)| Mutation::Word { at, value }),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..9))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        (any::<usize>(), 1usize..9).prop_map(|(at, n)| Mutation::Delete { at, n }),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let len = bytes.len();
    match m {
        Mutation::Flip { at, bit } if len > 0 => bytes[at % len] ^= 1 << bit,
        Mutation::Truncate { len: n } => bytes.truncate(n % (len + 1)),
        Mutation::Word { at, value } if len >= 8 => {
            // Words of the body start at 4 (after the encapsulation header), 4-aligned.
            let words = (len - 4) / 4;
            if words > 0 {
                let at = 4 + (at % words) * 4;
                bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
            }
        }
        Mutation::Insert { at, bytes: b } => {
            let at = at % (len + 1);
            bytes.splice(at..at, b.iter().copied());
        }
        Mutation::Delete { at, n } if len > 0 => {
            let at = at % len;
            bytes.drain(at..(at + n).min(len));
        }
        _ => {}
    }
}

// ---- the checks every decoded value must pass ----

/// Strings' bytes plus sequences' elements: what decoding allocated, in units of at least a
/// byte of input each.
fn elements(m: &AnyMessage) -> usize {
    m.header().frame_id.len()
        + match m {
            AnyMessage::Observation(o) => o.data.len(),
            AnyMessage::Action(a) => a.continuous.len() + a.discrete.len(),
            AnyMessage::PerturbationInfo(p) => {
                p.mode.len() + p.eps_unit.len() + p.clean.len() + p.perturbed.len()
            }
            AnyMessage::SearchInfo(s) => {
                s.sampled_continuous.len() + s.sampled_discrete.len() + s.visit_policy.len()
            }
            AnyMessage::StepFeedback(_) | AnyMessage::AgentDiagnostics(_) => 0,
        }
}

/// Decodes `bytes` as `type_name`; a value must hold no more elements than `bytes` has bytes
/// and re-encode stably. The same checks as `fuzz/fuzz_targets/cdr_decode.rs`.
fn check_decode(type_name: &str, bytes: &[u8]) -> Result<(), TestCaseError> {
    match AnyMessage::from_cdr(type_name, bytes) {
        Ok(m) => {
            prop_assert!(
                elements(&m) <= bytes.len(),
                "{} elements from {} bytes",
                elements(&m),
                bytes.len()
            );
            let once = m.to_cdr();
            let again = AnyMessage::from_cdr(type_name, &once)
                .map_err(|e| TestCaseError::fail(format!("own encoding does not decode: {e}")))?;
            prop_assert_eq!(again.to_cdr(), once);
        }
        Err(e) => {
            // Every error formats (no panic in Display either).
            prop_assert!(!e.to_string().is_empty());
        }
    }
    Ok(())
}

/// The fuzz target's input convention: byte 0 picks the type (`AnyMessage::NAMES`), or, when
/// out of range, the type name is the text up to the first NUL.
fn check_fuzz_input(data: &[u8]) -> Result<(), TestCaseError> {
    let Some((&sel, rest)) = data.split_first() else {
        return Ok(());
    };
    match AnyMessage::NAMES.get(usize::from(sel)) {
        Some(name) => check_decode(name, rest),
        None => {
            let cut = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
            let name = String::from_utf8_lossy(&rest[..cut]).into_owned();
            check_decode(&name, rest.get(cut + 1..).unwrap_or(&[]))
        }
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn roundtrip_is_bitwise_identity(m in any_message()) {
        let bytes = m.to_cdr();
        let back = AnyMessage::from_cdr(&m.type_name(), &bytes)
            .map_err(|e| TestCaseError::fail(format!("{e}")))?;
        // Encoding is injective on the fields' bits, so equal bytes mean decode(encode(m))
        // is m bit for bit; `==` agrees unless a float is NaN.
        prop_assert_eq!(back.to_cdr(), bytes);
        if back != m {
            prop_assert!(format!("{m:?}").contains("NaN"), "{back:?} != {m:?}");
        }
    }

    #[test]
    fn arbitrary_bytes_decode_or_fail_cleanly(
        sel in 0usize..AnyMessage::NAMES.len(),
        cdr_header in any::<bool>(),
        options in any::<[u8; 2]>(),
        body in prop::collection::vec(any::<u8>(), 0..400),
    ) {
        let mut bytes = Vec::new();
        if cdr_header {
            bytes.extend_from_slice(&[0, 1]);
            bytes.extend_from_slice(&options);
        }
        bytes.extend_from_slice(&body);
        check_decode(AnyMessage::NAMES[sel], &bytes)?;
    }

    #[test]
    fn mutated_encodings_decode_or_fail_cleanly(
        m in any_message(),
        as_type in prop::option::of(0usize..AnyMessage::NAMES.len()),
        mutations in prop::collection::vec(mutation(), 1..4),
    ) {
        let mut bytes = m.to_cdr();
        for mu in &mutations {
            apply(&mut bytes, mu);
        }
        let name = as_type.map_or_else(|| m.type_name(), |i| AnyMessage::NAMES[i].to_owned());
        check_decode(&name, &bytes)?;
    }

    #[test]
    fn arbitrary_fuzz_inputs_pass_the_target_checks(
        data in prop::collection::vec(any::<u8>(), 0..300),
    ) {
        check_fuzz_input(&data)?;
    }
}

/// One message of every type, with every sequence non-empty.
fn full_messages() -> Vec<AnyMessage> {
    let header = Header {
        stamp: Time { sec: 5, nanosec: 7 },
        frame_id: "CartPole-v1".into(),
    };
    vec![
        Observation {
            header: header.clone(),
            episode: 1,
            step: 2,
            data: vec![0.5, -1.0, f64::NAN],
        }
        .into(),
        Action {
            header: header.clone(),
            continuous: vec![0.25],
            discrete: vec![1, 2],
            ..Default::default()
        }
        .into(),
        StepFeedback {
            header: header.clone(),
            terminated: true,
            ..Default::default()
        }
        .into(),
        PerturbationInfo {
            header: header.clone(),
            mode: "uniform".into(),
            eps_unit: "raw".into(),
            clean: vec![1.0, 2.0],
            perturbed: vec![1.5, 2.5],
            ..Default::default()
        }
        .into(),
        SearchInfo {
            header: header.clone(),
            sampled_continuous: vec![0.1, 0.2],
            sampled_discrete: vec![3],
            visit_policy: vec![0.5, 0.5],
            ..Default::default()
        }
        .into(),
        AgentDiagnostics {
            header,
            ..Default::default()
        }
        .into(),
    ]
}

/// Every 4-aligned word of every full message set to 2^32 - 1 (and to 2^31): where the word is
/// a string or sequence length the decoder must answer `AbsurdLength` before allocating, and
/// every message type has at least one such word.
#[test]
fn huge_length_prefixes_are_rejected_before_allocating() {
    for m in full_messages() {
        let name = m.type_name();
        let clean = m.to_cdr();
        let mut absurd = 0;
        for huge in [u32::MAX, 1 << 31] {
            for at in (4..clean.len().saturating_sub(3)).step_by(4) {
                let mut bytes = clean.clone();
                bytes[at..at + 4].copy_from_slice(&huge.to_le_bytes());
                match AnyMessage::from_cdr(&name, &bytes) {
                    Err(MsgError::AbsurdLength { length, .. }) => {
                        assert_eq!(length, huge);
                        absurd += 1;
                    }
                    Err(_) => {}
                    Ok(d) => assert!(elements(&d) <= bytes.len(), "{name} at {at}"),
                }
            }
        }
        assert!(absurd >= 2, "{name}: no length prefix found ({absurd})");
    }
}

/// A bare length prefix of 2^32 - 1 with nothing after, read as a string and as a sequence.
#[test]
fn max_length_prefix_with_empty_rest_is_absurd() {
    let mut bytes = vec![0, 1, 0, 0];
    bytes.extend_from_slice(&u32::MAX.to_le_bytes());
    for decoded in [
        rz_msgs::cdr::CdrReader::new(&bytes).and_then(|mut r| r.string("s").map(|_| ())),
        rz_msgs::cdr::CdrReader::new(&bytes).and_then(|mut r| r.seq_len("s").map(|_| ())),
        rz_msgs::cdr::decode::<Vec<f64>>(&bytes).map(|_| ()),
        rz_msgs::cdr::decode::<Vec<i64>>(&bytes).map(|_| ()),
        rz_msgs::cdr::decode::<Vec<f32>>(&bytes).map(|_| ()),
    ] {
        assert!(
            matches!(
                decoded,
                Err(MsgError::AbsurdLength {
                    length: u32::MAX,
                    ..
                })
            ),
            "{decoded:?}"
        );
    }
}

fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/cdr_decode")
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

/// Writes the fuzz target's seed inputs (each type's full message, its default, and a few
/// mutations) into `fuzz/corpus/cdr_decode/`. Run by hand before a long fuzzing run:
/// `cargo test -p rz_msgs --test fuzz_cdr -- --ignored write_seed_corpus`.
#[test]
#[ignore = "writes files into fuzz/corpus; run by hand"]
fn write_seed_corpus() {
    let dir = corpus_dir();
    std::fs::create_dir_all(&dir).expect("corpus dir");
    let defaults: Vec<AnyMessage> = vec![
        Observation::default().into(),
        Action::default().into(),
        StepFeedback::default().into(),
        PerturbationInfo::default().into(),
        SearchInfo::default().into(),
        AgentDiagnostics::default().into(),
    ];
    for (i, m) in full_messages().into_iter().chain(defaults).enumerate() {
        let sel = AnyMessage::NAMES
            .iter()
            .position(|n| *n == m.name())
            .expect("known name");
        let mut data = vec![u8::try_from(sel).expect("few types")];
        data.extend(m.to_cdr());
        std::fs::write(dir.join(format!("seed-{i:02}-{}", m.name())), &data).expect("write");
        // The same bytes under the type-name convention.
        let mut named = vec![0xff];
        named.extend(m.type_name().as_bytes());
        named.push(0);
        named.extend(m.to_cdr());
        std::fs::write(dir.join(format!("seed-{i:02}-{}-named", m.name())), &named).expect("write");
    }
}
