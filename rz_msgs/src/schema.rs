//! The [`RosMessage`] trait: type names, the `ros2msg` schema text and CDR encode/decode
//! (derived from the struct through serde, [`crate::cdr`]).
//!
//! The schema text is built the way rosbag2 stores it in MCAP: the message's own `.msg` text,
//! then for every (transitive) dependency a line of 80 `=`, a line `MSG: pkg/Name` and the
//! dependency's definition.

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{MsgError, cdr};

/// The ROS package of every message in this crate.
pub const PACKAGE: &str = "rz_msgs";

/// The MCAP schema encoding of [`RosMessage::schema_text`].
pub const SCHEMA_ENCODING: &str = "ros2msg";

/// `std_msgs/msg/Header.msg` as shipped with ROS 2 Kilted.
pub(crate) const HEADER_MSG: &str = "\
# Standard metadata for higher-level stamped data types.
# This is generally used to communicate timestamped data
# in a particular coordinate frame.

# Two-integer timestamp that is expressed as seconds and nanoseconds.
builtin_interfaces/Time stamp

# Transform frame with which this data is associated.
string frame_id
";

/// `builtin_interfaces/msg/Time.msg` as shipped with ROS 2 Kilted.
pub(crate) const TIME_MSG: &str = "\
# This message communicates ROS Time defined here:
# https://design.ros2.org/articles/clock_and_time.html

# The seconds component, valid over all int32 values.
int32 sec

# The nanoseconds component, valid in the range [0, 1e9).
uint32 nanosec
";

/// A dependency of a message: its `pkg/Name` and its `.msg` text.
pub type Dependency = (&'static str, &'static str);

/// `std_msgs/Header` and the `builtin_interfaces/Time` it uses.
pub(crate) const HEADER_DEPS: &[Dependency] = &[
    ("std_msgs/Header", HEADER_MSG),
    ("builtin_interfaces/Time", TIME_MSG),
];

/// One `rz_msgs` message type: a serde struct whose fields follow its `.msg` file in order,
/// which is all its CDR layout needs.
pub trait RosMessage:
    Sized + Clone + PartialEq + std::fmt::Debug + Serialize + DeserializeOwned
{
    /// The short type name, e.g. `Observation`.
    const NAME: &'static str;
    /// The message's own `.msg` text.
    const MSG_TEXT: &'static str;
    /// Transitive dependencies in the order the schema text lists them.
    const DEPENDENCIES: &'static [Dependency];

    /// The ROS 2 type name, e.g. `rz_msgs/msg/Observation`.
    fn type_name() -> String {
        format!("{PACKAGE}/msg/{}", Self::NAME)
    }
    /// The DDS type name, e.g. `rz_msgs::msg::dds_::Observation_`.
    fn dds_type_name() -> String {
        format!("{PACKAGE}::msg::dds_::{}_", Self::NAME)
    }
    /// The full `ros2msg` schema text, dependencies included, as rosbag2 writes it.
    fn schema_text() -> String {
        let mut text = String::from(Self::MSG_TEXT);
        for (name, def) in Self::DEPENDENCIES {
            text.push('\n');
            text.push_str(&"=".repeat(80));
            text.push_str("\nMSG: ");
            text.push_str(name);
            text.push('\n');
            text.push_str(def);
        }
        text
    }
    /// CDR little-endian bytes, encapsulation header `00 01 00 00` first.
    fn to_cdr(&self) -> Vec<u8> {
        cdr::encode(self)
    }
    /// Decodes CDR bytes (encapsulation header first); errors on any malformed input.
    fn from_cdr(bytes: &[u8]) -> Result<Self, MsgError> {
        cdr::decode(bytes)
    }
}

/// [`RosMessage`] for a struct of this crate: its name, `.msg` file and dependencies.
macro_rules! ros_message {
    ($($name:ident),* $(,)?) => {
        $(
            impl RosMessage for crate::messages::$name {
                const NAME: &'static str = stringify!($name);
                const MSG_TEXT: &'static str =
                    include_str!(concat!("../rz_msgs/msg/", stringify!($name), ".msg"));
                const DEPENDENCIES: &'static [Dependency] = HEADER_DEPS;
            }
        )*
    };
}

ros_message!(
    Observation,
    Action,
    StepFeedback,
    PerturbationInfo,
    SearchInfo,
    AgentDiagnostics
);
