//! Rust mirrors of the `rz_msgs` ROS 2 interface package (`rz_msgs/rz_msgs/msg/*.msg`).
//!
//! Every message is a plain serde struct whose fields follow its `.msg` file field for field
//! and in order. The [`RosMessage`] trait adds what a recorder or a DDS publisher needs: the
//! ROS type name, the DDS type name, the full `ros2msg` schema text as rosbag2 writes it, and
//! CDR (little-endian, with the 4-byte encapsulation header) encode and decode, both derived
//! from the struct through serde ([`cdr`]): a new field is a change to the struct and its
//! `.msg` file only. Decoding untrusted bytes returns [`MsgError`], never panics.
//!
//! With the `ros2` feature every message also implements `ros2_client::Message`.

mod any;
pub mod cdr;
mod error;
mod messages;
#[cfg(feature = "ros2")]
pub mod ros2;
mod schema;

pub use any::AnyMessage;
pub use error::MsgError;
pub use messages::{
    Action, AgentDiagnostics, Header, Observation, PerturbationInfo, SearchInfo, StepFeedback, Time,
};
pub use schema::{PACKAGE, RosMessage, SCHEMA_ENCODING};
