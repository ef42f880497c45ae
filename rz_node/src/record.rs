//! Recording-only subscriptions ("taps") of the agent's `record` bag: the simulator's
//! StepFeedback, the attacker's PerturbationInfo and the clean Observation, so a drill's bag
//! holds every step that `rz_train train --from-bags` needs (the agent itself records the
//! observations it acts on, its Actions and SearchInfos).
//!
//! Each tap is its own tokio task that only moves what arrives into the [`Recorder`] queue
//! (`try_send`, never blocking); the observation → action loop never waits on it. Log time is
//! the time of arrival.
//!
//! Episode boundaries: the bag writer closes an episode at its terminal StepFeedback and
//! ignores that episode's later messages. Messages of the last step travel on other topics
//! (the attacker's PerturbationInfo, the agent's own SearchInfo, published after its Action)
//! and may arrive after the terminal feedback, so a tap queues a terminal StepFeedback
//! [`TERMINAL_GRACE`] after its arrival (with its arrival as log time). On shutdown the taps
//! drain what is still arriving (until [`DRAIN_IDLE`] passes without a message, at most
//! [`DRAIN_MAX`]) and queue every held feedback before the bag is finished.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use futures::StreamExt;
use rz_bags::Recorder;
use rz_msgs::{AnyMessage, RosMessage};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio::time::Instant;

use crate::error::NodeError;
use crate::names::TopicName;
use crate::ros::{RosNode, qos};

/// How long a terminal StepFeedback is held back so the last step's other messages land in
/// the episode first.
pub const TERMINAL_GRACE: Duration = Duration::from_millis(250);
/// On shutdown, a tap stops after this long without a message…
pub const DRAIN_IDLE: Duration = Duration::from_millis(150);
/// …or after this long in all.
pub const DRAIN_MAX: Duration = Duration::from_secs(1);
/// History depth of the taps' subscriptions (the bridge publishes StepFeedback keep-last 1000).
pub const TAP_DEPTH: usize = 1000;

/// The running taps of one recording.
pub struct Taps {
    stop: watch::Sender<bool>,
    tasks: Vec<(String, JoinHandle<u64>)>,
}

impl Taps {
    /// No taps yet.
    pub fn new() -> Self {
        let (stop, _) = watch::channel(false);
        Self {
            stop,
            tasks: Vec::new(),
        }
    }

    /// Subscribes to `topic` (type `M`) and records every message on it.
    pub fn spawn<M>(
        &mut self,
        ros: &mut RosNode,
        topic: &TopicName,
        reliable: bool,
        recorder: &Arc<Recorder>,
    ) -> Result<(), NodeError>
    where
        M: RosMessage + serde::de::DeserializeOwned + Into<AnyMessage> + Send + Sync + 'static,
    {
        let sub = ros.subscription::<M>(topic, qos(reliable, TAP_DEPTH))?;
        let name = topic.as_str().to_string();
        let task = tokio::spawn(tap(
            sub,
            name.clone(),
            Arc::clone(recorder),
            self.stop.subscribe(),
        ));
        self.tasks.push((name, task));
        Ok(())
    }

    /// Topics tapped.
    pub fn topics(&self) -> Vec<&str> {
        self.tasks.iter().map(|(t, _)| t.as_str()).collect()
    }

    /// Drains and stops every tap; returns the messages each recorded.
    pub async fn stop(self) -> Vec<(String, u64)> {
        let _ = self.stop.send(true);
        let mut out = Vec::new();
        for (topic, task) in self.tasks {
            let limit = DRAIN_MAX + TERMINAL_GRACE + Duration::from_secs(1);
            match tokio::time::timeout(limit, task).await {
                Ok(Ok(n)) => out.push((topic, n)),
                Ok(Err(e)) => eprintln!("[WARN] recording tap on {topic} failed: {e}"),
                Err(_) => eprintln!("[WARN] recording tap on {topic} did not stop in time"),
            }
        }
        out
    }
}

impl Default for Taps {
    fn default() -> Self {
        Self::new()
    }
}

/// A terminal StepFeedback?
fn is_terminal(msg: &AnyMessage) -> bool {
    matches!(msg, AnyMessage::StepFeedback(f) if f.terminated || f.truncated)
}

/// One tap: records what arrives on `sub` until `stop`, then drains; returns its count.
async fn tap<M>(
    sub: ros2_client::Subscription<M>,
    topic: String,
    recorder: Arc<Recorder>,
    mut stop: watch::Receiver<bool>,
) -> u64
where
    M: serde::de::DeserializeOwned + Into<AnyMessage> + Send + Sync + 'static,
{
    let mut stream = Box::pin(sub.async_stream());
    let mut held: VecDeque<(Instant, AnyMessage, u64)> = VecDeque::new();
    let mut recorded = 0u64;
    let mut warned = false;
    // Set once `stop` fires: (drain deadline, time of the last message).
    let mut draining: Option<(Instant, Instant)> = None;
    loop {
        let now = Instant::now();
        while held.front().is_some_and(|(due, _, _)| *due <= now) {
            if let Some((_, msg, t)) = held.pop_front() {
                recorder.record_at(&topic, msg, t);
                recorded += 1;
            }
        }
        let due = held.front().map(|(due, _, _)| *due);
        let wake = match draining {
            Some((deadline, last)) => {
                if now >= deadline || now >= last + DRAIN_IDLE {
                    break;
                }
                deadline.min(last + DRAIN_IDLE)
            }
            None => due.unwrap_or(now + Duration::from_secs(3600)),
        };
        let next = tokio::select! {
            _ = stop.changed(), if draining.is_none() => {
                let now = Instant::now();
                draining = Some((now + DRAIN_MAX, now));
                continue;
            }
            _ = tokio::time::sleep_until(wake) => continue,
            m = stream.next() => m,
        };
        if let Some((_, last)) = draining.as_mut() {
            *last = Instant::now();
        }
        match next {
            None => break,
            Some(Err(e)) => {
                if !warned {
                    eprintln!("[WARN] recording {topic}: receive error {e:?}");
                    warned = true;
                }
            }
            Some(Ok((m, _info))) => {
                let t = crate::now_nanos();
                let msg: AnyMessage = m.into();
                if is_terminal(&msg) {
                    held.push_back((Instant::now() + TERMINAL_GRACE, msg, t));
                } else {
                    recorder.record_at(&topic, msg, t);
                    recorded += 1;
                }
            }
        }
    }
    // Shutdown: whatever is still held goes in now, after the drained stragglers.
    for (_, msg, t) in held {
        recorder.record_at(&topic, msg, t);
        recorded += 1;
    }
    recorded
}

#[cfg(test)]
mod tests {
    use super::*;
    use rz_msgs::{Observation, StepFeedback};

    #[test]
    fn only_terminal_feedback_is_held() {
        let fb = |terminated, truncated| {
            AnyMessage::from(StepFeedback {
                terminated,
                truncated,
                ..StepFeedback::default()
            })
        };
        assert!(!is_terminal(&fb(false, false)));
        assert!(is_terminal(&fb(true, false)));
        assert!(is_terminal(&fb(false, true)));
        assert!(!is_terminal(&AnyMessage::from(Observation::default())));
    }
}
