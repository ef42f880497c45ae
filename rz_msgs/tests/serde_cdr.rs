//! One CDR layout for bags and the wire. ros2-client publishes and receives our structs through
//! serde with `cdr-encoding` (RustDDS's CDR codec); `to_cdr` encodes with the same serializer
//! and `from_cdr` decodes with our strict serde deserializer. Checked here: ros2-client's
//! decoder reads rclpy's fixtures and our bytes as the same message, and the one input class
//! where the two decoders differ (a string not ending in NUL) is rejected by ours. Runs in the
//! default build (no ros2-client needed).

use byteorder::LittleEndian;
use rz_msgs::{
    Action, AgentDiagnostics, Header, MsgError, Observation, PerturbationInfo, RosMessage,
    SearchInfo, StepFeedback,
};

fn check<M: RosMessage>() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let text = std::fs::read_to_string(dir.join("canonical.json")).expect("canonical.json");
    let all: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let msg: M = serde_json::from_value(all[M::NAME].clone()).expect("canonical value");
    let rclpy = std::fs::read(dir.join("rclpy").join(format!("{}.cdr", M::NAME)))
        .expect("rclpy fixture (rz_msgs/tests/gen_rclpy_fixtures.py)");
    for (what, bytes) in [("rclpy", rclpy), ("to_cdr", msg.to_cdr())] {
        let (wire, _): (M, usize) =
            cdr_encoding::from_bytes::<M, LittleEndian>(&bytes[4..]).expect("decodes");
        assert_eq!(
            wire,
            msg,
            "{}: ros2-client's decoder on {what}'s bytes",
            M::NAME
        );
        assert_eq!(
            M::from_cdr(&bytes).expect("ours decodes"),
            msg,
            "{}",
            M::NAME
        );
    }
}

#[test]
fn the_wire_decoder_reads_rclpy_and_our_bytes_alike() {
    check::<Observation>();
    check::<Action>();
    check::<StepFeedback>();
    check::<PerturbationInfo>();
    check::<SearchInfo>();
    check::<AgentDiagnostics>();
}

/// Why bags are not decoded with `cdr-encoding`: it reads a string whose last byte is not NUL
/// as if it were (the byte dropped), where ours names the field and offset. Should this test
/// fail because `cdr-encoding` turned strict, the bag decoder can become it.
#[test]
fn a_string_without_its_nul_is_ours_to_reject() {
    let msg = Observation {
        header: Header {
            frame_id: "abc".into(),
            ..Header::default()
        },
        ..Observation::default()
    };
    let mut bytes = msg.to_cdr();
    // Body: stamp (8), then frame_id's length 4 at 8 and "abc\0" at 12..16.
    assert_eq!(&bytes[4 + 8..4 + 16], &[4, 0, 0, 0, b'a', b'b', b'c', 0]);
    bytes[4 + 15] = b'd';
    let (lenient, _): (Observation, usize) =
        cdr_encoding::from_bytes::<Observation, LittleEndian>(&bytes[4..]).expect("accepted");
    assert_eq!(lenient.header.frame_id, "abc");
    assert_eq!(
        Observation::from_cdr(&bytes),
        Err(MsgError::BadString {
            field: "frame_id",
            offset: 8
        })
    );
}
