//! The domain relay: joins a plain DDS domain (the simulator's, whose rclpy bridge cannot use
//! DDS Security with the pip-installed Fast DDS) to a secured one (the attacker and the agent).
//! Clean observations and step feedback go plain → secure, actions secure → plain, each
//! message unchanged (same header, episode and step, so lockstep matching still works).
//!
//! The node's own domain (`ROS_DOMAIN_ID`) is the secured side, with the environment's DDS
//! Security and the node's enclave ([`crate::security`]); `plain_domain_id` is the other side,
//! always without security. The relay is the only way between them: whatever reaches the plain
//! domain is forwarded (it is as open as an unsecured graph); nothing on the secured side is
//! readable or writable without credentials.
//!
//! Start-up follows the chain: the secured publisher and subscription first, then (once the
//! attacker subscribes to the observations and the agent publishes actions, or after
//! `wait_for_secure_s`) the plain side, so the simulator only sees a subscriber when the
//! secured graph behind it is ready.

use futures::StreamExt;
use serde::{Deserialize, Serialize};

use rz_msgs::{Action, Observation, StepFeedback};

use crate::error::NodeError;
use crate::ros::{NodeIdentity, RosNode, parse_reliability, qos, shutdown_signal, within};
use crate::security::SecurityOptions;
use crate::stats::RateLimitedLog;

/// The relay's parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RelayParams {
    /// The plain domain (0..=232, not the node's own).
    pub plain_domain_id: i64,
    /// Observations, plain → secure.
    pub observation_topic: String,
    /// Step feedback, plain → secure (empty: not relayed).
    pub feedback_topic: String,
    /// Actions, secure → plain.
    pub action_topic: String,
    /// reliable | best_effort (observations and actions; feedback is always reliable).
    pub qos: String,
    /// How long to wait for the secured attacker and agent before opening the plain side.
    pub wait_for_secure_s: f64,
}

impl Default for RelayParams {
    fn default() -> Self {
        Self {
            plain_domain_id: -1,
            observation_topic: "observation".into(),
            feedback_topic: "step_feedback".into(),
            action_topic: "action".into(),
            qos: "reliable".into(),
            wait_for_secure_s: 60.0,
        }
    }
}

impl RelayParams {
    /// The plain domain, checked against the node's own `domain_id` (the same domain would
    /// feed the relay its own messages).
    pub fn plain_domain(&self, domain_id: u16) -> Result<u16, NodeError> {
        match u16::try_from(self.plain_domain_id) {
            Ok(d) if d <= 232 && d != domain_id => Ok(d),
            _ => Err(NodeError::Param(format!(
                "plain_domain_id {}: expected 0..=232, other than ROS_DOMAIN_ID {domain_id}",
                self.plain_domain_id
            ))),
        }
    }
}

/// The exit summary.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RelayStats {
    /// Observations relayed plain → secure.
    pub observations: u64,
    /// Step feedback relayed plain → secure.
    pub feedback: u64,
    /// Actions relayed secure → plain.
    pub actions: u64,
    /// Messages that could not be published.
    pub publish_errors: u64,
    /// Whether the secured side really runs with DDS Security.
    pub secure: bool,
    /// The plain domain.
    pub plain_domain_id: u16,
}

/// Publishes `m` (if it is a message) on `to`, counting it in `n` or in `errors`; false when
/// the stream has ended.
fn forward<M: serde::Serialize + std::fmt::Debug>(
    m: Option<ros2_client::ReadResult<(M, ros2_client::MessageInfo)>>,
    to: &ros2_client::Publisher<M>,
    n: &mut u64,
    errors: &mut u64,
    log: &mut RateLimitedLog,
) -> bool {
    match m {
        Some(Ok((msg, _))) => match to.publish(msg) {
            Ok(()) => *n += 1,
            Err(e) => {
                *errors += 1;
                log.warn("publish_error", &format!("{e:?}"));
            }
        },
        Some(Err(e)) => log.warn("receive_error", &format!("{e:?}")),
        None => return false,
    }
    true
}

/// Runs until Ctrl-C/SIGTERM.
pub async fn run(p: RelayParams, id: &NodeIdentity) -> Result<RelayStats, NodeError> {
    let plain_domain = p.plain_domain(id.domain_id)?;
    let reliable = parse_reliability(&p.qos)?;
    let (obs_t, act_t) = (id.topic(&p.observation_topic)?, id.topic(&p.action_topic)?);
    let fb_t = match p.feedback_topic.as_str() {
        "" => None,
        t => Some(id.topic(t)?),
    };
    let mut sec = id.start()?;
    let mut stats = RelayStats {
        secure: sec.enclave_dir().is_some(),
        plain_domain_id: plain_domain,
        ..RelayStats::default()
    };
    let obs_out = sec.publisher::<Observation>(&obs_t, qos(reliable, 10))?;
    let act_in = sec.subscription::<Action>(&act_t, qos(reliable, 10))?;
    let fb_out = match &fb_t {
        Some(t) => Some(sec.publisher::<StepFeedback>(t, qos(true, 1000))?),
        None => None,
    };
    eprintln!(
        "[INFO] rz_relay: domain {plain_domain} (plain) {obs_t} -> domain {} ({}) and {act_t} back",
        id.domain_id,
        if stats.secure {
            "DDS Security"
        } else {
            "NOT secured"
        }
    );
    let ready = async {
        obs_out.wait_for_subscription(&sec.node).await;
        act_in.wait_for_publisher(&sec.node).await;
    };
    if !within(p.wait_for_secure_s, ready).await {
        eprintln!(
            "[WARN] rz_relay: no attacker/agent on the secured side after {} s; going on",
            p.wait_for_secure_s
        );
    }
    let mut plain = RosNode::start_with(
        &id.name,
        &id.namespace,
        plain_domain,
        &SecurityOptions::disabled(),
    )?;
    let act_out = plain.publisher::<Action>(&act_t, qos(reliable, 10))?;
    let obs_in = plain.subscription::<Observation>(&obs_t, qos(reliable, 10))?;
    let fb_in = match &fb_t {
        Some(t) => Some(plain.subscription::<StepFeedback>(t, qos(true, 1000))?),
        None => None,
    };
    let mut obs_s = Box::pin(obs_in.async_stream());
    let mut act_s = Box::pin(act_in.async_stream());
    let mut fb_s = fb_in.as_ref().map(|s| Box::pin(s.async_stream()));
    let mut log = RateLimitedLog::new(std::time::Duration::from_secs(5));
    let stop = shutdown_signal();
    tokio::pin!(stop);
    let e = &mut stats.publish_errors;
    loop {
        let open = tokio::select! {
            _ = &mut stop => false,
            m = obs_s.next() => forward(m, &obs_out, &mut stats.observations, e, &mut log),
            m = act_s.next() => forward(m, &act_out, &mut stats.actions, e, &mut log),
            m = async { fb_s.as_mut()?.next().await }, if fb_s.is_some() => match &fb_out {
                Some(out) => forward(m, out, &mut stats.feedback, e, &mut log),
                None => false,
            },
        };
        if !open {
            break;
        }
    }
    drop((obs_s, act_s, fb_s));
    plain.shutdown().await;
    sec.shutdown().await;
    Ok(stats)
}
