//! What the agent does when it cannot answer with search: the fallback policies, and the
//! conversion of core actions (normalised) into `rz_msgs/Action` vectors (env units). Which
//! observations are searched at all is the gate's business ([`crate::gate`]).

use serde::{Deserialize, Serialize};

use rz_core::net::infer::BurnModel;
use rz_core::policy::mode_action;
use rz_core::search::{Inference, Model};
use rz_core::space::{Action, ActionSpace};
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

    /// The normalised action the model's action space encodes (the inverse of
    /// [`Self::from_normalised`]; continuous values clamped to the bounds, discrete indices
    /// outside `u32` to 0). Its continuous part must have the space's width.
    pub fn to_normalised(&self, space: &ActionSpace) -> Action {
        Action {
            continuous: (self.continuous.iter().enumerate())
                .map(|(d, &v)| space.from_env(d, v as f32))
                .collect(),
            discrete: (self.discrete.iter())
                .map(|&i| u32::try_from(i).unwrap_or(0))
                .collect(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use rz_core::space::Bound;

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
