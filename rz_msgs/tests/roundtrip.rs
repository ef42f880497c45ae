//! Round trips of every message through CDR, seeded random values, and decode errors.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rz_msgs::{
    Action, AgentDiagnostics, AnyMessage, Header, MsgError, Observation, PerturbationInfo,
    RosMessage, SearchInfo, StepFeedback, Time,
};

fn time(rng: &mut StdRng) -> Time {
    Time {
        sec: rng.random(),
        nanosec: rng.random_range(0..1_000_000_000),
    }
}

fn string(rng: &mut StdRng) -> String {
    let n = rng.random_range(0..12);
    (0..n).map(|_| rng.random_range('a'..='z')).collect()
}

fn header(rng: &mut StdRng) -> Header {
    Header {
        stamp: time(rng),
        frame_id: string(rng),
    }
}

fn f64s(rng: &mut StdRng) -> Vec<f64> {
    let n = rng.random_range(0..20);
    (0..n)
        .map(|_| rng.random::<f64>() * 200.0 - 100.0)
        .collect()
}

fn random_messages(rng: &mut StdRng) -> Vec<AnyMessage> {
    let k = rng.random_range(0..5);
    vec![
        Observation {
            header: header(rng),
            episode: rng.random(),
            step: rng.random(),
            data: f64s(rng),
        }
        .into(),
        Action {
            header: header(rng),
            observation_stamp: time(rng),
            episode: rng.random(),
            step: rng.random(),
            continuous: f64s(rng),
            discrete: (0..rng.random_range(0..5)).map(|_| rng.random()).collect(),
            source: rng.random_range(0..4),
            latency_ms: rng.random(),
        }
        .into(),
        StepFeedback {
            header: header(rng),
            episode: rng.random(),
            step: rng.random(),
            reward: rng.random(),
            terminated: rng.random(),
            truncated: rng.random(),
            episode_return: rng.random(),
        }
        .into(),
        PerturbationInfo {
            header: header(rng),
            observation_stamp: time(rng),
            episode: rng.random(),
            step: rng.random(),
            mode: string(rng),
            eps: rng.random(),
            eps_unit: string(rng),
            clean: f64s(rng),
            perturbed: f64s(rng),
            linf: rng.random(),
        }
        .into(),
        SearchInfo {
            header: header(rng),
            observation_stamp: time(rng),
            episode: rng.random(),
            step: rng.random(),
            root_value: rng.random(),
            num_simulations: rng.random(),
            num_sampled: k,
            continuous_dim: 2,
            discrete_dim: 1,
            sampled_continuous: (0..2 * k).map(|_| rng.random()).collect(),
            sampled_discrete: (0..k).map(|_| rng.random()).collect(),
            visit_policy: (0..k).map(|_| rng.random()).collect(),
        }
        .into(),
        AgentDiagnostics {
            header: header(rng),
            observations_received: rng.random(),
            actions_published: rng.random(),
            deadline_misses: rng.random(),
            rejected_observations: rng.random(),
            latency_p50_ms: rng.random(),
            latency_p99_ms: rng.random(),
            latency_max_ms: rng.random(),
            lost_observations: rng.random(),
            publishers_seen: rng.random(),
            unexpected_publishers: rng.random(),
            runs_followed: rng.random(),
            observation_gaps: rng.random(),
        }
        .into(),
    ]
}

#[test]
fn every_message_round_trips() {
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..500 {
        for msg in random_messages(&mut rng) {
            let bytes = msg.to_cdr();
            assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
            let back = AnyMessage::from_cdr(&msg.type_name(), &bytes).expect("decodes");
            assert_eq!(back, msg);
        }
    }
}

#[test]
fn truncated_and_corrupt_bytes_are_errors_not_panics() {
    let mut rng = StdRng::seed_from_u64(11);
    for _ in 0..50 {
        for msg in random_messages(&mut rng) {
            let bytes = msg.to_cdr();
            let name = msg.type_name();
            for cut in 0..bytes.len() {
                // Up to 3 bytes of trailing padding may legally be missing from the end only
                // when the message ends unaligned; our messages all end 4-aligned.
                assert!(
                    AnyMessage::from_cdr(&name, &bytes[..cut]).is_err(),
                    "{name} cut at {cut} of {} decoded",
                    bytes.len()
                );
            }
            for i in 0..bytes.len() {
                let mut b = bytes.clone();
                b[i] ^= 1 << rng.random_range(0..8);
                let _ = AnyMessage::from_cdr(&name, &b);
            }
        }
    }
}

#[test]
fn decode_errors_carry_the_numbers() {
    assert!(matches!(
        Observation::from_cdr(&[0, 0, 0, 0]),
        Err(MsgError::BadHeader { .. })
    ));
    assert!(matches!(
        Observation::from_cdr(&[0, 1]),
        Err(MsgError::BadHeader { .. })
    ));
    let obs = Observation {
        data: vec![1.0; 3],
        ..Default::default()
    };
    let mut bytes = obs.to_cdr();
    // The data length prefix sits after stamp (8), frame_id (4 + 1, padded to 16), episode
    // (8, at 16) and step (4, at 24): at body offset 28.
    let at = 4 + 28;
    assert_eq!(&bytes[at..at + 4], &3u32.to_le_bytes());
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    match Observation::from_cdr(&bytes) {
        Err(MsgError::AbsurdLength {
            field: "data",
            length: u32::MAX,
            offset: 28,
            ..
        }) => {}
        other => panic!("unexpected {other:?}"),
    }
    let mut long = obs.to_cdr();
    long.extend_from_slice(&[0; 8]);
    assert!(matches!(
        Observation::from_cdr(&long),
        Err(MsgError::TrailingBytes { extra: 8, .. })
    ));
    assert!(matches!(
        AnyMessage::from_cdr("std_msgs/msg/String", &obs.to_cdr()),
        Err(MsgError::UnknownType(_))
    ));
}

#[test]
fn names_and_schema_text_follow_rosbag2() {
    assert_eq!(Observation::type_name(), "rz_msgs/msg/Observation");
    assert_eq!(Action::dds_type_name(), "rz_msgs::msg::dds_::Action_");
    let text = Action::schema_text();
    assert!(text.starts_with(include_str!("../rz_msgs/msg/Action.msg")));
    let sep = format!("\n{}\n", "=".repeat(80));
    let parts: Vec<&str> = text.split(&sep).collect();
    assert_eq!(parts.len(), 3);
    assert!(parts[1].starts_with("MSG: std_msgs/Header\n"));
    assert!(parts[1].contains("builtin_interfaces/Time stamp\n"));
    assert!(parts[2].starts_with("MSG: builtin_interfaces/Time\n"));
    assert!(parts[2].contains("int32 sec\n") && parts[2].contains("uint32 nanosec\n"));
    for name in AnyMessage::NAMES {
        assert!(AnyMessage::schema_text_of(name).is_some());
    }
    assert_eq!(Action::SOURCE_POLICY_HEAD, 3);
}

#[test]
fn time_nanos_round_trip() {
    let t = Time {
        sec: 1_700_000_000,
        nanosec: 123_456_789,
    };
    assert_eq!(t.to_nanos(), Some(1_700_000_000_123_456_789));
    assert_eq!(Time::from_nanos(1_700_000_000_123_456_789), t);
    assert_eq!(
        Time {
            sec: -1,
            nanosec: 0
        }
        .to_nanos(),
        None
    );
}
