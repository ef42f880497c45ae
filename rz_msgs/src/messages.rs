//! The message structs: one per `.msg` file, fields in the file's order, plus the two
//! standard types they use (`builtin_interfaces/Time`, `std_msgs/Header`).

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Time {
    /// Seconds, valid over all `int32` values.
    pub sec: i32,
    /// Nanoseconds, in `[0, 1e9)`.
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the epoch; `None` before the epoch or when `nanosec` is out of range.
    pub fn to_nanos(self) -> Option<u64> {
        let sec = u64::try_from(self.sec).ok()?;
        (self.nanosec < 1_000_000_000).then(|| sec * 1_000_000_000 + u64::from(self.nanosec))
    }

    /// The time `nanos` nanoseconds after the epoch (seconds saturate at `i32::MAX`).
    pub fn from_nanos(nanos: u64) -> Self {
        let sec = i32::try_from(nanos / 1_000_000_000).unwrap_or(i32::MAX);
        // The remainder is below 1e9 and fits a u32.
        let nanosec = u32::try_from(nanos % 1_000_000_000).unwrap_or(0);
        Self { sec, nanosec }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Header {
    /// When the data was taken.
    pub stamp: Time,
    /// The frame, here the environment id or the node name.
    pub frame_id: String,
}

/// `rz_msgs/msg/Observation`: one observation, clean (simulator) or perturbed (attacker).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// stamp: when the observation was taken; frame_id: the environment id.
    pub header: Header,
    /// Episode counter of the publishing simulator, starting at 0.
    pub episode: u64,
    /// Step index inside the episode, 0 right after reset.
    pub step: u32,
    /// Flattened observation vector.
    pub data: Vec<f64>,
}

/// `rz_msgs/msg/Action`: the agent's answer to one Observation.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// Header of the action.
    pub header: Header,
    /// `header.stamp` of the Observation this answers.
    pub observation_stamp: Time,
    /// Episode of the answered observation.
    pub episode: u64,
    /// Step of the answered observation.
    pub step: u32,
    /// Continuous part, inside the environment's action box.
    pub continuous: Vec<f64>,
    /// Discrete part, one index per discrete dimension.
    pub discrete: Vec<i64>,
    /// One of the `SOURCE_*` constants.
    pub source: u8,
    /// Observation received to action published, in the agent.
    pub latency_ms: f32,
}

impl Action {
    /// Chosen by the full sampled MCTS within its deadline.
    pub const SOURCE_SEARCH: u8 = 0;
    /// Fallback: the previous action repeated.
    pub const SOURCE_HOLD_LAST: u8 = 1;
    /// Fallback: the zero / first action.
    pub const SOURCE_ZERO: u8 = 2;
    /// Fallback: the prediction network's policy without search.
    pub const SOURCE_POLICY_HEAD: u8 = 3;
}

/// `rz_msgs/msg/StepFeedback`: what the simulator reports after applying one Action.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepFeedback {
    /// Header of the feedback.
    pub header: Header,
    /// Episode of the step.
    pub episode: u64,
    /// Index of the step that produced this feedback (0-based).
    pub step: u32,
    /// Reward of the step.
    pub reward: f64,
    /// The MDP reached a terminal state.
    pub terminated: bool,
    /// The episode was cut by a time limit.
    pub truncated: bool,
    /// Undiscounted return of the episode so far, this reward included.
    pub episode_return: f64,
}

/// `rz_msgs/msg/PerturbationInfo`: what the agent saw against what the simulator measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PerturbationInfo {
    /// Header of the record.
    pub header: Header,
    /// Stamp of the clean Observation.
    pub observation_stamp: Time,
    /// Episode of the observation.
    pub episode: u64,
    /// Step of the observation.
    pub step: u32,
    /// none | uniform | gaussian | ppo | ddpg | mad.
    pub mode: String,
    /// l_inf radius of the perturbation ball.
    pub eps: f64,
    /// raw | normalized.
    pub eps_unit: String,
    /// The clean observation.
    pub clean: Vec<f64>,
    /// The perturbed observation.
    pub perturbed: Vec<f64>,
    /// max_i |perturbed_i - clean_i|.
    pub linf: f64,
}

/// `rz_msgs/msg/SearchInfo`: the agent's search result for one Observation.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SearchInfo {
    /// Header of the record.
    pub header: Header,
    /// Stamp of the Observation searched from.
    pub observation_stamp: Time,
    /// Episode of the observation.
    pub episode: u64,
    /// Step of the observation.
    pub step: u32,
    /// Search value estimate at the root.
    pub root_value: f32,
    /// Simulations run.
    pub num_simulations: u32,
    /// K, the number of sampled root actions.
    pub num_sampled: u32,
    /// Length of one sampled continuous action.
    pub continuous_dim: u32,
    /// Length of one sampled discrete action.
    pub discrete_dim: u32,
    /// K x continuous_dim, row-major.
    pub sampled_continuous: Vec<f64>,
    /// K x discrete_dim, row-major.
    pub sampled_discrete: Vec<i64>,
    /// K visit fractions over the sampled actions.
    pub visit_policy: Vec<f32>,
}

/// `rz_msgs/msg/AgentDiagnostics`: running statistics of an agent node.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentDiagnostics {
    /// Header of the record.
    pub header: Header,
    /// Observations received so far.
    pub observations_received: u64,
    /// Actions published so far.
    pub actions_published: u64,
    /// Actions answered with the fallback because search ran past the deadline.
    pub deadline_misses: u64,
    /// NaN/Inf, wrong length, out of envelope, out of order, stale, refused publisher.
    pub rejected_observations: u64,
    /// Median latency.
    pub latency_p50_ms: f32,
    /// 99th percentile latency.
    pub latency_p99_ms: f32,
    /// Maximum latency.
    pub latency_max_ms: f32,
    /// Gaps in the publishers' sequence numbers (keep-last overflow, network loss).
    pub lost_observations: u64,
    /// Distinct writers seen on the observation topic.
    pub publishers_seen: u64,
    /// Writers the publisher policy did not expect (alarms).
    pub unexpected_publishers: u64,
    /// Restarts of a publisher's episode/step counters that the agent followed.
    pub runs_followed: u64,
    /// Silences of the observation stream longer than `sim_timeout_s`.
    pub observation_gaps: u64,
}
