//! `rz_train eval --record FILE`: every evaluation episode into an MCAP bag, in the topics and
//! messages the ROS graph uses (rz_bags::topics), so bags from evaluations and from drills are
//! read the same way (`rz_bags info`, Foxglove, `rz_train train --from-bags`).
//!
//! Per step: the clean Observation, the PerturbationInfo (attacker mode, ε, clean and perturbed
//! vectors), the Observation the agent searched from, the SearchInfo (root value, sampled
//! actions, visit policy), the Action and the StepFeedback. Evaluation runs its episodes as
//! one batch; the bag holds them one after the other, in the order they finish, on a simulated
//! clock that starts at the wall time of the evaluation and advances by the environment's
//! step period (CartPole 20 ms, Pendulum 50 ms), so `rz_republish` at rate 1 runs at the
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
    /// In std units: the scale the recorded ε and l_inf are measured with.
    scale: Option<rz_core::perturb::StdScale>,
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
            scale: None,
        })
    }

    /// Records ε and each step's l_inf in standard deviations of `scale` (`eps_unit` "std").
    pub fn with_std_scale(mut self, scale: Option<rz_core::perturb::StdScale>) -> Self {
        self.scale = scale;
        self
    }

    /// Records one evaluation step (the observer of `rz_core::train::evaluate_observed`).
    /// Errors are kept and returned by [`Self::finish`].
    pub fn observe(&mut self, s: &EvalStep) {
        if self.error.is_some() {
            return;
        }
        let header = Header {
            stamp: Time::default(),
            frame_id: self.env.gym_id().to_string(),
        };
        let episode = s.episode as u64;
        let obs = |data: &[f32]| Observation {
            header: header.clone(),
            episode,
            step: s.step,
            data: f64s(data),
        };
        let step_msgs: [(&'static str, AnyMessage); 6] = [
            (topics::OBSERVATION_CLEAN, obs(s.clean).into()),
            (topics::PERTURBATION, self.perturbation(s, &header).into()),
            (topics::OBSERVATION, obs(s.seen).into()),
            (topics::SEARCH_INFO, self.search_info(s, &header).into()),
            (topics::ACTION, self.action(s, &header).into()),
            (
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
            ),
        ];
        self.pending.entry(s.episode).or_default().extend(step_msgs);
        let finished = (s.terminated || s.truncated)
            .then(|| self.pending.remove(&s.episode))
            .flatten();
        if let Some(Err(e)) = finished.map(|done| self.write_episode(done)) {
            self.error = Some(e);
        }
    }

    /// The step's PerturbationInfo; ε and l_inf in σ units with a std scale.
    fn perturbation(&self, s: &EvalStep, header: &Header) -> PerturbationInfo {
        let sigma = |d: usize| self.scale.as_ref().map_or(1.0, |sc| f64::from(sc.std[d]));
        let linf = s
            .clean
            .iter()
            .zip(s.seen)
            .enumerate()
            .map(|(d, (a, b))| f64::from((a - b).abs()) / sigma(d))
            .fold(0.0, f64::max);
        PerturbationInfo {
            header: header.clone(),
            observation_stamp: Time::default(),
            episode: s.episode as u64,
            step: s.step,
            mode: self.mode.clone(),
            eps: self.eps,
            eps_unit: if self.scale.is_some() { "std" } else { "raw" }.into(),
            clean: f64s(s.clean),
            perturbed: f64s(s.seen),
            linf,
        }
    }

    /// The step's SearchInfo: the root's sampled children (in env units) and visit policy.
    fn search_info(&self, s: &EvalStep, header: &Header) -> SearchInfo {
        let (dc, dd) = (self.space.continuous_dim(), self.space.discrete_dim());
        let root = s.root;
        let mut sampled_continuous = Vec::with_capacity(root.num_children * dc);
        for i in 0..root.num_children {
            for (d, &c) in root.child_continuous(i, dc).iter().enumerate() {
                sampled_continuous.push(f64::from(self.space.to_env(d, c)));
            }
        }
        SearchInfo {
            header: header.clone(),
            observation_stamp: Time::default(),
            episode: s.episode as u64,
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
    }

    /// The step's Action (continuous part in env units).
    fn action(&self, s: &EvalStep, header: &Header) -> Action {
        Action {
            header: header.clone(),
            observation_stamp: Time::default(),
            episode: s.episode as u64,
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

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}
