//! Byte layout against rclpy: the canonical values in `fixtures/canonical.json` encoded here
//! must equal, byte for byte, what rclpy's `serialize_message` produced for the same values
//! (`fixtures/rclpy/<Name>.cdr`, written by `gen_rclpy_fixtures.py`). A missing fixture file
//! fails the test: run the generator first.

use std::path::PathBuf;

use rz_msgs::{
    Action, AgentDiagnostics, Observation, PerturbationInfo, RosMessage, SearchInfo, StepFeedback,
};
use serde::de::DeserializeOwned;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn canonical<M: RosMessage + DeserializeOwned>() -> M {
    let text = std::fs::read_to_string(fixtures().join("canonical.json")).expect("canonical.json");
    let all: serde_json::Value = serde_json::from_str(&text).expect("canonical.json is JSON");
    let value = all
        .get(M::NAME)
        .cloned()
        .expect("a canonical value per message");
    serde_json::from_value(value).expect("canonical value matches the struct")
}

fn check<M: RosMessage + DeserializeOwned>() -> Result<(), String> {
    let msg = canonical::<M>();
    let ours = msg.to_cdr();
    let path = fixtures().join("rclpy").join(format!("{}.cdr", M::NAME));
    let theirs = std::fs::read(&path).map_err(|e| {
        format!(
            "{}: {e} (generate with rz_msgs/tests/gen_rclpy_fixtures.py)",
            path.display()
        )
    })?;
    if ours != theirs {
        return Err(format!(
            "{}: rust {:02x?}\n     rclpy {:02x?}",
            M::NAME,
            ours,
            theirs
        ));
    }
    let back =
        M::from_cdr(&theirs).map_err(|e| format!("{}: decoding rclpy bytes: {e}", M::NAME))?;
    if back != msg {
        return Err(format!("{}: decoded {back:?} != {msg:?}", M::NAME));
    }
    Ok(())
}

#[test]
fn cdr_bytes_equal_rclpy() {
    let failures: Vec<String> = [
        check::<Observation>(),
        check::<Action>(),
        check::<StepFeedback>(),
        check::<PerturbationInfo>(),
        check::<SearchInfo>(),
        check::<AgentDiagnostics>(),
    ]
    .into_iter()
    .filter_map(Result::err)
    .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
