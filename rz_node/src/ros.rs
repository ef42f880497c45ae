//! Small ros2-client helpers: context with the domain id from the environment (secured with
//! DDS Security when `ROS_SECURITY_ENABLE=true`, see [`crate::security`]), a node with its
//! spinner running, QoS profiles from parameters, and typed topic creation.

use std::path::{Path, PathBuf};
use std::time::Duration;

use ros2_client::{
    Context, MessageTypeName, Node, NodeName, NodeOptions, QosProfile,
    qos::{History, Reliability, WhenFull},
};

use crate::error::NodeError;
use crate::names::TopicName;
use crate::security::{SecurityOptions, context_options};
use rz_msgs::RosMessage;

fn ros_err(e: impl std::fmt::Debug) -> NodeError {
    NodeError::Ros(format!("{e:?}"))
}

/// Who a node is on the ROS graph: its name and namespace (after `__node` / `__ns` remapping),
/// its topic remappings, its DDS domain and its security enclave. Every node of this crate
/// starts from one.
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
    /// `--ros-args --enclave /name` (used when `ROS_SECURITY_ENABLE=true`).
    pub enclave: Option<String>,
}

impl NodeIdentity {
    /// The topic `name` (relative or absolute) resolved in this node's namespace after the
    /// remappings.
    pub fn topic(&self, name: &str) -> Result<TopicName, NodeError> {
        TopicName::resolve_remapped(name, &self.namespace, &self.remaps)
    }

    /// Starts this node: [`RosNode::start_with`] with its name, namespace, domain and the
    /// security the environment asks for in its enclave.
    pub fn start(&self) -> Result<RosNode, NodeError> {
        let security = SecurityOptions::from_env(self.enclave.as_deref())?;
        RosNode::start_with(&self.name, &self.namespace, self.domain_id, &security)
    }
}

/// A context and one node whose spinner runs on the current tokio runtime.
pub struct RosNode {
    /// The node (drop before the context).
    pub node: Node,
    /// The DDS participant.
    pub context: Context,
    spinner: Option<tokio::task::JoinHandle<()>>,
    enclave_dir: Option<PathBuf>,
}

impl RosNode {
    /// Creates the context on `domain_id` and the node `ns/name`, and spawns its spinner;
    /// DDS Security as the environment asks (`ROS_SECURITY_*`, the enclave from
    /// `ROS_SECURITY_ENCLAVE_OVERRIDE` or `/`). Must be called inside a tokio runtime.
    pub fn start(name: &str, ns: &str, domain_id: u16) -> Result<Self, NodeError> {
        Self::start_with(name, ns, domain_id, &SecurityOptions::from_env(None)?)
    }

    /// [`Self::start`] with explicit security options: the participant is secured with the
    /// enclave's credentials ([`SecurityOptions::credentials`]), and refused (an error) when
    /// RustDDS rejects them.
    pub fn start_with(
        name: &str,
        ns: &str,
        domain_id: u16,
        security: &SecurityOptions,
    ) -> Result<Self, NodeError> {
        let enclave_dir = security.credentials()?;
        let opts = context_options(domain_id, enclave_dir.as_deref())?;
        let context = Context::with_options(opts).map_err(|e| match &enclave_dir {
            Some(d) => NodeError::Security(format!(
                "the participant was refused with enclave {} ({}): {e:?}",
                security.enclave,
                d.display()
            )),
            None => ros_err(e),
        })?;
        if let Some(d) = &enclave_dir {
            eprintln!(
                "[INFO] DDS Security on: enclave {} ({}), strategy {:?}",
                security.enclave,
                d.display(),
                security.strategy
            );
        }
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
            enclave_dir,
        })
    }

    /// The enclave folder this participant is secured with (`None`: no DDS Security).
    pub fn enclave_dir(&self) -> Option<&Path> {
        self.enclave_dir.as_deref()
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
