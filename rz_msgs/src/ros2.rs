//! `ros2_client` glue (feature `ros2`): every message implements `ros2_client::Message`, and
//! [`message_type_name`] gives the `MessageTypeName` to create a topic with.

use ros2_client::{Message, MessageTypeName};

use crate::messages::{
    Action, AgentDiagnostics, Observation, PerturbationInfo, SearchInfo, StepFeedback,
};
use crate::{PACKAGE, RosMessage};

impl Message for Observation {}
impl Message for Action {}
impl Message for StepFeedback {}
impl Message for PerturbationInfo {}
impl Message for SearchInfo {}
impl Message for AgentDiagnostics {}

/// The ROS type name of `M` for `Node::create_topic`, e.g. `rz_msgs/Observation`.
pub fn message_type_name<M: RosMessage>() -> MessageTypeName {
    MessageTypeName::new(PACKAGE, M::NAME)
}
