//! Small ros2-client helpers: context with the domain id from the environment, a node with its
//! spinner running, QoS profiles from parameters, and typed topic creation.

use std::time::Duration;

use ros2_client::{
    Context, ContextOptions, MessageTypeName, Node, NodeName, NodeOptions, QosProfile,
    qos::{History, Reliability, WhenFull},
};

use crate::error::NodeError;
use crate::names::TopicName;
use rz_msgs::RosMessage;

fn ros_err(e: impl std::fmt::Debug) -> NodeError {
    NodeError::Ros(format!("{e:?}"))
}

/// Who a node is on the ROS graph: its name and namespace (after `__node` / `__ns` remapping),
/// its topic remappings and its DDS domain. Every node of this crate starts from one.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeIdentity {
    /// The node name.
    pub name: String,
    /// The namespace (`/` at the root).
    pub namespace: String,
    /// `-r from:=to` topic remappings, in order.
    pub remaps: Vec<(String, String)>,
    /// The DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
}

impl NodeIdentity {
    /// The topic `name` (relative or absolute) resolved in this node's namespace after the
    /// remappings.
    pub fn topic(&self, name: &str) -> Result<TopicName, NodeError> {
        TopicName::resolve_remapped(name, &self.namespace, &self.remaps)
    }

    /// Starts this node: [`RosNode::start`] with its name, namespace and domain.
    pub fn start(&self) -> Result<RosNode, NodeError> {
        RosNode::start(&self.name, &self.namespace, self.domain_id)
    }
}

/// A context and one node whose spinner runs on the current tokio runtime.
pub struct RosNode {
    /// The node (drop before the context).
    pub node: Node,
    /// The DDS participant.
    pub context: Context,
    spinner: Option<tokio::task::JoinHandle<()>>,
}

impl RosNode {
    /// Creates the context on `domain_id` and the node `ns/name`, and spawns its spinner.
    /// Must be called inside a tokio runtime.
    pub fn start(name: &str, ns: &str, domain_id: u16) -> Result<Self, NodeError> {
        let context =
            Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(ros_err)?;
        let node_name = NodeName::new(ns, name).map_err(ros_err)?;
        let mut node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(ros_err)?;
        let spinner = node.spinner().map_err(ros_err)?;
        let handle = tokio::spawn(async move {
            if let Err(e) = spinner.spin().await {
                eprintln!("[WARN] spinner stopped: {e:?}");
            }
        });
        Ok(Self {
            node,
            context,
            spinner: Some(handle),
        })
    }

    /// A topic for message type `M`.
    pub fn topic<M: RosMessage>(
        &self,
        name: &TopicName,
        qos: &QosProfile,
    ) -> Result<ros2_client::dds::rustdds::Topic, NodeError> {
        self.node
            .create_topic(
                &name.to_ros()?,
                MessageTypeName::new(rz_msgs::PACKAGE, M::NAME),
                qos,
            )
            .map_err(ros_err)
    }

    /// A publisher of `M` on `name`.
    pub fn publisher<M: RosMessage + serde::Serialize>(
        &mut self,
        name: &TopicName,
        qos: QosProfile,
    ) -> Result<ros2_client::Publisher<M>, NodeError> {
        let topic = self.topic::<M>(name, &qos)?;
        self.node
            .create_publisher::<M>(&topic, Some(qos))
            .map_err(ros_err)
    }

    /// A subscription to `M` on `name`.
    pub fn subscription<M: RosMessage + 'static>(
        &mut self,
        name: &TopicName,
        qos: QosProfile,
    ) -> Result<ros2_client::Subscription<M>, NodeError> {
        let topic = self.topic::<M>(name, &qos)?;
        self.node
            .create_subscription::<M>(&topic, Some(qos))
            .map_err(ros_err)
    }

    /// Stops the spinner (call before dropping, so the context outlives it).
    pub async fn shutdown(mut self) {
        self.node.stop_spinner();
        if let Some(h) = self.spinner.take() {
            let _ = tokio::time::timeout(Duration::from_millis(500), h).await;
        }
    }
}

/// Reliable (or best-effort) keep-last `depth` QoS.
pub fn qos(reliable: bool, depth: usize) -> QosProfile {
    let base = QosProfile::publisher_default().history(History::KeepLast {
        depth: depth.max(1),
    });
    if reliable {
        base.reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(20)),
        })
    } else {
        base.reliability(Reliability::BestEffort)
    }
}

/// Parses the `qos` parameter: `reliable` or `best_effort`.
pub fn parse_reliability(s: &str) -> Result<bool, NodeError> {
    match s {
        "reliable" => Ok(true),
        "best_effort" | "best-effort" => Ok(false),
        other => Err(NodeError::Param(format!(
            "qos {other:?}: expected reliable or best_effort"
        ))),
    }
}

/// Resolves with `true` once `fut` finishes, `false` after `secs` seconds.
pub async fn within<F: std::future::Future<Output = ()>>(secs: f64, fut: F) -> bool {
    let d = Duration::from_secs_f64(secs.clamp(0.0, 3600.0));
    tokio::time::timeout(d, fut).await.is_ok()
}

/// Completes on Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
