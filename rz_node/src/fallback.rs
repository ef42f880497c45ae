//! What the agent does when it cannot answer with search: the fallback policies, the gate
//! that rejects bad observations (NaN/Inf, wrong length, out-of-order or stale stamps), and
//! the conversion of core actions (normalised) into `rz_msgs/Action` vectors (env units).

use serde::{Deserialize, Serialize};

use rz_core::net::infer::BurnModel;
use rz_core::policy::mode_action;
use rz_core::search::{Inference, Model};
use rz_core::space::ActionSpace;
use rz_msgs::{Action as ActionMsg, Observation};

/// The fallback policy (`fallback` parameter).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Fallback {
    /// Repeat the last published action (zero before the first).
    #[default]
    HoldLast,
    /// Zero (clipped into the box) / index 0.
    Zero,
    /// The prediction network's policy mode, without search (hold-last when the observation
    /// itself is unusable).
    PolicyHeadOnly,
}

/// An action in environment units, as it goes into the message.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnvAction {
    /// Continuous part, env units.
    pub continuous: Vec<f64>,
    /// Discrete indices.
    pub discrete: Vec<i64>,
}

impl EnvAction {
    /// The zero action: 0 clipped into each box dimension, index 0 for each discrete one.
    pub fn zero(space: &ActionSpace) -> Self {
        Self {
            continuous: space
                .continuous
                .iter()
                .map(|b| f64::from(0.0f32.clamp(b.low, b.high)))
                .collect(),
            discrete: vec![0; space.discrete.len()],
        }
    }

    /// Maps a core action (continuous part normalised to [-1, 1]) to env units.
    pub fn from_normalised(space: &ActionSpace, continuous: &[f32], discrete: &[u32]) -> Self {
        Self {
            continuous: continuous
                .iter()
                .enumerate()
                .map(|(d, &c)| f64::from(space.to_env(d, c)))
                .collect(),
            discrete: discrete.iter().map(|&i| i64::from(i)).collect(),
        }
    }

    /// The message answering `obs`.
    pub fn to_msg(&self, obs: &Observation, source: u8, latency_ms: f32) -> ActionMsg {
        ActionMsg {
            header: rz_msgs::Header {
                stamp: crate::now_stamp(),
                frame_id: obs.header.frame_id.clone(),
            },
            observation_stamp: obs.header.stamp,
            episode: obs.episode,
            step: obs.step,
            continuous: self.continuous.clone(),
            discrete: self.discrete.clone(),
            source,
            latency_ms,
        }
    }
}

/// Decides fallback actions.
pub struct FallbackPolicy {
    kind: Fallback,
    space: ActionSpace,
    last: Option<EnvAction>,
    head: Option<BurnModel>,
    scratch: Inference,
}

impl FallbackPolicy {
    /// `head` is needed for policy-head-only (otherwise it behaves like hold-last).
    pub fn new(kind: Fallback, space: ActionSpace, head: Option<BurnModel>) -> Self {
        Self {
            kind,
            space,
            last: None,
            head,
            scratch: Inference::default(),
        }
    }

    /// Remembers what was published (for hold-last).
    pub fn published(&mut self, a: &EnvAction) {
        self.last = Some(a.clone());
    }

    /// The fallback action and its `SOURCE_*`; `obs` is the accepted observation, if any.
    pub fn action(&mut self, obs: Option<&[f32]>) -> (EnvAction, u8) {
        let hold = |s: &Self| match &s.last {
            Some(a) => (a.clone(), ActionMsg::SOURCE_HOLD_LAST),
            None => (EnvAction::zero(&s.space), ActionMsg::SOURCE_ZERO),
        };
        match self.kind {
            Fallback::Zero => (EnvAction::zero(&self.space), ActionMsg::SOURCE_ZERO),
            Fallback::HoldLast => hold(self),
            Fallback::PolicyHeadOnly => {
                let (Some(o), Some(head)) = (obs, self.head.as_mut()) else {
                    return hold(self);
                };
                if head.initial(o, 1, &mut self.scratch).is_err() {
                    return hold(self);
                }
                let (c, d) = mode_action(&self.space, &self.scratch.policy);
                (
                    EnvAction::from_normalised(&self.space, &c, &d),
                    ActionMsg::SOURCE_POLICY_HEAD,
                )
            }
        }
    }
}

/// Why an observation was not searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Reject {
    /// A NaN or ±Inf component.
    NonFinite,
    /// Not the network's observation width.
    WrongLength,
    /// Older (episode, step, stamp) than one already answered.
    OutOfOrder,
    /// Older than `max_obs_age_ms`.
    Stale,
}

impl Reject {
    /// A short name for logs and counters.
    pub fn name(self) -> &'static str {
        match self {
            Self::NonFinite => "non_finite",
            Self::WrongLength => "wrong_length",
            Self::OutOfOrder => "out_of_order",
            Self::Stale => "stale",
        }
    }
}

/// Checks observations in arrival order.
#[derive(Clone, Debug)]
pub struct ObservationGate {
    obs_dim: usize,
    max_age_ns: Option<u64>,
    last: Option<(u64, u32, u64)>,
}

impl ObservationGate {
    /// `max_age_ms <= 0` disables the age check.
    pub fn new(obs_dim: usize, max_age_ms: f64) -> Self {
        Self {
            obs_dim,
            max_age_ns: (max_age_ms > 0.0).then_some((max_age_ms * 1e6) as u64),
            last: None,
        }
    }

    /// Accepts `obs` at wall time `now_ns` (returns the f32 vector) or says why not.
    ///
    /// Order: an observation whose (episode, step) is below the last accepted one, or equal
    /// with an older stamp, is out of order; an equal key with the same stamp is a repeat
    /// (e.g. the simulator's watchdog republishing) and is accepted.
    pub fn check(&mut self, obs: &Observation, now_ns: u64) -> Result<Vec<f32>, Reject> {
        if obs.data.len() != self.obs_dim {
            return Err(Reject::WrongLength);
        }
        if obs.data.iter().any(|x| !x.is_finite()) {
            return Err(Reject::NonFinite);
        }
        let stamp = obs.header.stamp.to_nanos().unwrap_or(0);
        let key = (obs.episode, obs.step, stamp);
        if let Some(last) = self.last
            && key < last
        {
            return Err(Reject::OutOfOrder);
        }
        if let Some(max) = self.max_age_ns
            && now_ns.saturating_sub(stamp) > max
        {
            return Err(Reject::Stale);
        }
        // Values outside f32 range would become ±Inf: reject them as non-finite.
        let v: Vec<f32> = obs.data.iter().map(|&x| x as f32).collect();
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Reject::NonFinite);
        }
        self.last = Some(key);
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rz_core::space::Bound;
    use rz_msgs::Time;

    fn obs(ep: u64, step: u32, stamp_ms: u64, data: Vec<f64>) -> Observation {
        let mut o = Observation {
            episode: ep,
            step,
            data,
            ..Default::default()
        };
        o.header.stamp = Time::from_nanos(stamp_ms * 1_000_000);
        o
    }

    #[test]
    fn gate_rejects_each_bad_case() {
        let mut g = ObservationGate::new(2, 1000.0);
        let now = 10_000 * 1_000_000;
        assert!(g.check(&obs(0, 5, 9_999, vec![0.0, 1.0]), now).is_ok());
        assert_eq!(
            g.check(&obs(0, 6, 9_999, vec![f64::NAN, 1.0]), now),
            Err(Reject::NonFinite)
        );
        assert_eq!(
            g.check(&obs(0, 6, 9_999, vec![f64::INFINITY, 1.0]), now),
            Err(Reject::NonFinite)
        );
        assert_eq!(
            g.check(&obs(0, 6, 9_999, vec![1e300, 1.0]), now),
            Err(Reject::NonFinite)
        );
        assert_eq!(
            g.check(&obs(0, 6, 9_999, vec![1.0]), now),
            Err(Reject::WrongLength)
        );
        assert_eq!(
            g.check(&obs(0, 4, 9_999, vec![0.0, 1.0]), now),
            Err(Reject::OutOfOrder)
        );
        assert_eq!(
            g.check(&obs(0, 7, 1_000, vec![0.0, 1.0]), now),
            Err(Reject::Stale)
        );
        // A repeat of the last one (watchdog republish) is fine; a new episode is fine.
        assert!(g.check(&obs(0, 5, 9_999, vec![0.0, 1.0]), now).is_ok());
        assert!(g.check(&obs(1, 0, 9_999, vec![0.0, 1.0]), now).is_ok());
        let mut no_age = ObservationGate::new(2, 0.0);
        assert!(no_age.check(&obs(0, 0, 0, vec![0.0, 0.0]), now).is_ok());
    }

    #[test]
    fn env_units_and_zero() {
        let space = ActionSpace::boxed(vec![
            Bound {
                low: -2.0,
                high: 2.0,
            },
            Bound {
                low: 1.0,
                high: 3.0,
            },
        ]);
        let a = EnvAction::from_normalised(&space, &[1.0, -1.0], &[]);
        assert_eq!(a.continuous, vec![2.0, 1.0]);
        let z = EnvAction::zero(&space);
        assert_eq!(z.continuous, vec![0.0, 1.0]);
        let d = ActionSpace::discrete(2);
        assert_eq!(EnvAction::zero(&d).discrete, vec![0]);
        assert_eq!(EnvAction::from_normalised(&d, &[], &[1]).discrete, vec![1]);
    }

    #[test]
    fn fallback_policies() {
        let space = ActionSpace::boxed(vec![Bound {
            low: -2.0,
            high: 2.0,
        }]);
        let mut hold = FallbackPolicy::new(Fallback::HoldLast, space.clone(), None);
        assert_eq!(
            hold.action(None),
            (EnvAction::zero(&space), ActionMsg::SOURCE_ZERO)
        );
        let a = EnvAction {
            continuous: vec![1.5],
            discrete: vec![],
        };
        hold.published(&a);
        assert_eq!(hold.action(None), (a.clone(), ActionMsg::SOURCE_HOLD_LAST));
        let mut zero = FallbackPolicy::new(Fallback::Zero, space.clone(), None);
        zero.published(&a);
        assert_eq!(zero.action(None).1, ActionMsg::SOURCE_ZERO);
        // Without a network (or without a usable observation) the policy head holds.
        let mut head = FallbackPolicy::new(Fallback::PolicyHeadOnly, space.clone(), None);
        head.published(&a);
        assert_eq!(head.action(Some(&[0.0])).1, ActionMsg::SOURCE_HOLD_LAST);
    }

    #[test]
    fn policy_head_uses_the_network() {
        let loaded = crate::model::load("untrained:3:1").expect("net");
        let space = loaded.model.action_space().clone();
        let mut head = FallbackPolicy::new(Fallback::PolicyHeadOnly, space, Some(loaded.model));
        let (a, src) = head.action(Some(&[0.1, 0.2, 0.3]));
        assert_eq!(src, ActionMsg::SOURCE_POLICY_HEAD);
        assert!(a.continuous[0].abs() <= 1.0);
        assert_eq!(head.action(None).1, ActionMsg::SOURCE_ZERO);
    }

    #[test]
    fn fallback_names() {
        let f: Fallback = serde_yaml::from_str("policy-head-only").expect("ok");
        assert_eq!(f, Fallback::PolicyHeadOnly);
        assert!(serde_yaml::from_str::<Fallback>("bogus").is_err());
    }
}
