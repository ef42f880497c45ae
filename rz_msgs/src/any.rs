//! [`AnyMessage`]: one value of any `rz_msgs` type, for recorders and generic readers that
//! pick the type at run time from a ROS type name.

use serde::Serialize;

use crate::messages::{
    Action, AgentDiagnostics, Header, Observation, PerturbationInfo, SearchInfo, StepFeedback,
};
use crate::{MsgError, RosMessage};

macro_rules! any_message {
    ($($variant:ident),* $(,)?) => {
        /// A message of any `rz_msgs` type. Serialises (serde) as the inner message alone.
        #[derive(Debug, Clone, PartialEq, Serialize)]
        #[serde(untagged)]
        pub enum AnyMessage {
            $(
                #[doc = concat!("An `rz_msgs/msg/", stringify!($variant), "`.")]
                $variant($variant),
            )*
        }

        $(
            impl From<$variant> for AnyMessage {
                fn from(m: $variant) -> Self {
                    Self::$variant(m)
                }
            }
        )*

        impl AnyMessage {
            /// Short names of every known type, e.g. `Observation`.
            pub const NAMES: &'static [&'static str] = &[$(stringify!($variant)),*];

            /// The short type name, e.g. `Observation`.
            pub fn name(&self) -> &'static str {
                match self {
                    $(Self::$variant(_) => <$variant as RosMessage>::NAME,)*
                }
            }
            /// The ROS 2 type name, e.g. `rz_msgs/msg/Observation`.
            pub fn type_name(&self) -> String {
                match self {
                    $(Self::$variant(_) => <$variant as RosMessage>::type_name(),)*
                }
            }
            /// The full `ros2msg` schema text of a type given by short or full ROS name.
            pub fn schema_text_of(type_name: &str) -> Option<String> {
                match short_name(type_name) {
                    $(stringify!($variant) => Some(<$variant as RosMessage>::schema_text()),)*
                    _ => None,
                }
            }
            /// The full `ros2msg` schema text of this message's type.
            pub fn schema_text(&self) -> String {
                match self {
                    $(Self::$variant(_) => <$variant as RosMessage>::schema_text(),)*
                }
            }
            /// CDR bytes, encapsulation header first.
            pub fn to_cdr(&self) -> Vec<u8> {
                match self {
                    $(Self::$variant(m) => m.to_cdr(),)*
                }
            }
            /// Decodes CDR bytes of the type named `type_name` (`rz_msgs/msg/X`,
            /// `rz_msgs/X` or `X`).
            pub fn from_cdr(type_name: &str, bytes: &[u8]) -> Result<Self, MsgError> {
                match short_name(type_name) {
                    $(stringify!($variant) => Ok(Self::$variant($variant::from_cdr(bytes)?)),)*
                    _ => Err(MsgError::UnknownType(type_name.to_owned())),
                }
            }
            /// The message's header.
            pub fn header(&self) -> &Header {
                match self {
                    $(Self::$variant(m) => &m.header,)*
                }
            }
        }
    };
}

any_message!(
    Observation,
    Action,
    StepFeedback,
    PerturbationInfo,
    SearchInfo,
    AgentDiagnostics
);

/// `rz_msgs/msg/X` or `rz_msgs/X` to `X`; other packages map to an impossible name.
fn short_name(type_name: &str) -> &str {
    let rest = type_name
        .strip_prefix("rz_msgs/msg/")
        .or_else(|| type_name.strip_prefix("rz_msgs/"));
    match rest {
        Some(name) => name,
        None if !type_name.contains('/') => type_name,
        None => "",
    }
}

impl AnyMessage {
    /// The episode the message belongs to; `None` for [`AgentDiagnostics`].
    pub fn episode(&self) -> Option<u64> {
        match self {
            Self::Observation(m) => Some(m.episode),
            Self::Action(m) => Some(m.episode),
            Self::StepFeedback(m) => Some(m.episode),
            Self::PerturbationInfo(m) => Some(m.episode),
            Self::SearchInfo(m) => Some(m.episode),
            Self::AgentDiagnostics(_) => None,
        }
    }
}
