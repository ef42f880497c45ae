//! ros2-client publishes our structs through serde with `cdr-encoding` (RustDDS's CDR codec),
//! not through our hand-written encoder: the serde layout must be the same bytes, and must
//! decode rclpy's fixtures. Runs in the default build (no ros2-client needed).

use byteorder::LittleEndian;
use rz_msgs::{
    Action, AgentDiagnostics, Observation, PerturbationInfo, RosMessage, SearchInfo, StepFeedback,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

fn check<M: RosMessage + Serialize + DeserializeOwned>() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let text = std::fs::read_to_string(dir.join("canonical.json")).expect("canonical.json");
    let all: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let msg: M = serde_json::from_value(all[M::NAME].clone()).expect("canonical value");
    let serde_body = cdr_encoding::to_vec::<_, LittleEndian>(&msg).expect("serde CDR");
    assert_eq!(&msg.to_cdr()[4..], serde_body.as_slice(), "{}", M::NAME);
    let rclpy = std::fs::read(dir.join("rclpy").join(format!("{}.cdr", M::NAME)))
        .expect("rclpy fixture (rz_msgs/tests/gen_rclpy_fixtures.py)");
    let (back, _): (M, usize) =
        cdr_encoding::from_bytes::<M, LittleEndian>(&rclpy[4..]).expect("decodes");
    assert_eq!(back, msg, "{}", M::NAME);
}

#[test]
fn serde_cdr_layout_equals_ours_and_rclpy() {
    check::<Observation>();
    check::<Action>();
    check::<StepFeedback>();
    check::<PerturbationInfo>();
    check::<SearchInfo>();
    check::<AgentDiagnostics>();
}
