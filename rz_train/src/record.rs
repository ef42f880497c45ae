//! `rz_train eval --record FILE`: every evaluation episode into an MCAP bag, in the topics and
//! messages the ROS graph uses (rz_bags::topics), so bags from evaluations and from drills are
//! read the same way (`rz_bags info`, Foxglove, `rz_train train --from-bags`).
//!
//! Per step: the clean Observation, the PerturbationInfo (attacker mode, ε, clean and perturbed
//! vectors), the Observation the agent searched from, the SearchInfo (root value, sampled
//! actions, visit policy), the Action and the StepFeedback. Evaluation runs its episodes as
//! one batch; the bag holds them one after the other, in the order they finish, on a simulated
//! clock that starts at the wall time of the evaluation and advances by the environment's
//! step period (CartPole 20 ms, Pendulum 50 ms), so a replay at rate 1 runs at the
//! simulator's pace. `Action.latency_ms` is 0: an offline evaluation has no deadline.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use rz_bags::{BagStats, BagWriter, WriterOptions, topics};
use rz_core::env::EnvSpec;
use rz_core::space::ActionSpace;
use rz_core::train::EvalStep;
use rz_msgs::{
    Action, AnyMessage, Header, Observation, PerturbationInfo, SearchInfo, StepFeedback, Time,
};

use crate::error::TrainError;

/// Writes evaluation episodes to a bag; see the module docs.
pub struct EvalRecorder {
    writer: Option<BagWriter<BufWriter<File>>>,
    path: PathBuf,
    env: EnvSpec,
    space: ActionSpace,
    mode: String,
    eps: f64,
    simulations: u32,
    clock_ns: u64,
    period_ns: u64,
    pending: BTreeMap<usize, Vec<(&'static str, AnyMessage)>>,
    error: Option<TrainError>,
}

impl EvalRecorder {
    /// A new bag at `path` for evaluations of `env` under attack `mode` with budget `eps`, each
    /// search running `simulations` simulations (recorded in every SearchInfo).
    pub fn create(
        path: &Path,
        env: EnvSpec,
        space: ActionSpace,
        mode: &str,
        eps: f64,
        simulations: u32,
    ) -> Result<Self, TrainError> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(crate::error::io(parent))?;
        }
        let writer =
            BagWriter::create(path, &WriterOptions::default()).map_err(|e| bag(path, e))?;
        // A gymnasium id's control period is not known here: its bags use a nominal 20 ms
        // clock (the stamps order the messages; nothing reads them as physics time).
        let period_ns = (env.native().map_or(0.02, |k| k.step_seconds()) * 1e9) as u64;
        let start = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        Ok(Self {
            writer: Some(writer),
            path: path.to_path_buf(),
            env,
            space,
            mode: mode.to_string(),
            eps,
            simulations,
            clock_ns: start,
            period_ns,
            pending: BTreeMap::new(),
            error: None,
        })
    }

    /// Records one evaluation step (the observer of `rz_core::train::evaluate_observed`).
    /// Errors are kept and returned by [`Self::finish`].
    pub fn observe(&mut self, s: &EvalStep) {
        if self.error.is_some() {
            return;
        }
        let msgs = self.pending.entry(s.episode).or_default();
        let frame = self.env.gym_id().to_string();
        let header = Header {
            stamp: Time::default(),
            frame_id: frame,
        };
        let episode = s.episode as u64;
        let f64s = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        let obs = |data: &[f32]| Observation {
            header: header.clone(),
            episode,
            step: s.step,
            data: f64s(data),
        };
        let linf = s
            .clean
            .iter()
            .zip(s.seen)
            .map(|(a, b)| f64::from((a - b).abs()))
            .fold(0.0, f64::max);
        let (dc, dd) = (self.space.continuous_dim(), self.space.discrete_dim());
        let root = s.root;
        let mut sampled_continuous = Vec::with_capacity(root.num_children * dc);
        for i in 0..root.num_children {
            for (d, &c) in root.child_continuous(i, dc).iter().enumerate() {
                sampled_continuous.push(f64::from(self.space.to_env(d, c)));
            }
        }
        msgs.push((topics::OBSERVATION_CLEAN, obs(s.clean).into()));
        msgs.push((
            topics::PERTURBATION,
            PerturbationInfo {
                header: header.clone(),
                observation_stamp: Time::default(),
                episode,
                step: s.step,
                mode: self.mode.clone(),
                eps: self.eps,
                eps_unit: "raw".into(),
                clean: f64s(s.clean),
                perturbed: f64s(s.seen),
                linf,
            }
            .into(),
        ));
        msgs.push((topics::OBSERVATION, obs(s.seen).into()));
        msgs.push((
            topics::SEARCH_INFO,
            SearchInfo {
                header: header.clone(),
                observation_stamp: Time::default(),
                episode,
                step: s.step,
                root_value: root.value,
                num_simulations: self.simulations,
                num_sampled: root.num_children as u32,
                continuous_dim: dc as u32,
                discrete_dim: dd as u32,
                sampled_continuous,
                sampled_discrete: root.discrete[..root.num_children * dd]
                    .iter()
                    .map(|&x| i64::from(x))
                    .collect(),
                visit_policy: root.policy[..root.num_children].to_vec(),
            }
            .into(),
        ));
        msgs.push((
            topics::ACTION,
            Action {
                header: header.clone(),
                observation_stamp: Time::default(),
                episode,
                step: s.step,
                continuous: s
                    .action
                    .continuous
                    .iter()
                    .enumerate()
                    .map(|(d, &c)| f64::from(self.space.to_env(d, c)))
                    .collect(),
                discrete: s.action.discrete.iter().map(|&x| i64::from(x)).collect(),
                source: Action::SOURCE_SEARCH,
                latency_ms: 0.0,
            }
            .into(),
        ));
        msgs.push((
            topics::STEP_FEEDBACK,
            StepFeedback {
                header,
                episode,
                step: s.step,
                reward: s.reward,
                terminated: s.terminated,
                truncated: s.truncated,
                episode_return: s.episode_return,
            }
            .into(),
        ));
        let finished = (s.terminated || s.truncated)
            .then(|| self.pending.remove(&s.episode))
            .flatten();
        if let Some(Err(e)) = finished.map(|done| self.write_episode(done)) {
            self.error = Some(e);
        }
    }

    /// Writes one finished episode on the simulated clock: the messages of a step share the
    /// step's stamp, the StepFeedback comes half a period later.
    fn write_episode(&mut self, msgs: Vec<(&'static str, AnyMessage)>) -> Result<(), TrainError> {
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        for (topic, mut msg) in msgs {
            let is_feedback = matches!(msg, AnyMessage::StepFeedback(_));
            let t = if is_feedback {
                self.clock_ns + self.period_ns / 2
            } else {
                self.clock_ns
            };
            stamp(
                &mut msg,
                Time::from_nanos(t),
                Time::from_nanos(self.clock_ns),
            );
            w.write(topic, &msg, t).map_err(|e| bag(&self.path, e))?;
            if is_feedback {
                self.clock_ns += self.period_ns;
            }
        }
        Ok(())
    }

    /// Finishes the bag (summary, indexes, footer); the first recording error, if any.
    pub fn finish(mut self) -> Result<BagStats, TrainError> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let pending = std::mem::take(&mut self.pending);
        for (_, msgs) in pending {
            self.write_episode(msgs)?;
        }
        match self.writer.take() {
            Some(w) => w.finish().map_err(|e| bag(&self.path, e)),
            None => Ok(BagStats::default()),
        }
    }
}

/// Sets the header stamp (and the answered observation's stamp where the message has one).
fn stamp(msg: &mut AnyMessage, t: Time, observed: Time) {
    match msg {
        AnyMessage::Observation(m) => m.header.stamp = t,
        AnyMessage::PerturbationInfo(m) => {
            m.header.stamp = t;
            m.observation_stamp = observed;
        }
        AnyMessage::SearchInfo(m) => {
            m.header.stamp = t;
            m.observation_stamp = observed;
        }
        AnyMessage::Action(m) => {
            m.header.stamp = t;
            m.observation_stamp = observed;
        }
        AnyMessage::StepFeedback(m) => m.header.stamp = t,
        _ => {}
    }
}

fn bag(path: &Path, e: rz_bags::BagError) -> TrainError {
    TrainError::Bag {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}
