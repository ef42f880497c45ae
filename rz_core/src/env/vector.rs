//! N environments stepped together, with gymnasium 1.x's SAME_STEP autoreset: the batch every
//! collector, evaluator and adversary works on, whether the copies run in-process
//! ([`NativeVecEnv`]) or in a gymnasium worker (`rz_gym`).

use super::{EnvKind, EnvSpec, EnvState, Environment};
use crate::error::CoreError;
use crate::rng::{CoreRng, RngState, rng_from_state, rng_state, stream};
use crate::space::{Action, ActionSpace};

/// One batched step.
///
/// Where a copy's episode ended in this step (`terminated[i] || truncated[i]`), the copy was
/// already reset: row i of `obs` is the next episode's first observation and row i of
/// `final_obs` the finished episode's last one. `terminated` and `truncated` stay distinct (a
/// value target bootstraps through a truncation, never a termination); a step that is both
/// counts as terminated.
///
/// # Shapes
/// `obs`, `final_obs`: `[num_envs, obs_dim]` row-major; the others `[num_envs]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BatchStep {
    /// Observations after the step.
    pub obs: Vec<f32>,
    /// Rewards (f64, as gymnasium computes them).
    pub reward: Vec<f64>,
    /// The MDP reached a terminal state.
    pub terminated: Vec<bool>,
    /// The episode was cut by the time limit.
    pub truncated: Vec<bool>,
    /// Where an episode ended: its last observation (zeros elsewhere).
    pub final_obs: Vec<f32>,
}

impl BatchStep {
    /// Whether copy `i`'s episode ended in this step.
    pub fn done(&self, i: usize) -> bool {
        self.terminated[i] || self.truncated[i]
    }

    /// Row `i` of `rows` (`obs` or `final_obs`) for observation width `d`.
    pub fn row(rows: &[f32], i: usize, d: usize) -> &[f32] {
        &rows[i * d..(i + 1) * d]
    }
}

/// A copy's saved state: its physics and its reset stream.
#[derive(Clone, Debug, PartialEq)]
pub struct SavedEnv {
    /// The dynamic state.
    pub env: EnvState,
    /// The stream its resets draw from.
    pub rng: RngState,
}

/// N copies of one environment, stepped in one call.
pub trait VectorEnv: Send {
    /// What it is, for messages (`cartpole`, `gym:Hopper-v5`).
    fn name(&self) -> String;
    /// Copies stepped together.
    fn num_envs(&self) -> usize;
    /// Observation width.
    fn observation_dim(&self) -> usize;
    /// The action space (continuous bounds in environment units).
    fn action_space(&self) -> &ActionSpace;
    /// The current observations, `[num_envs, obs_dim]`: the first ones after construction,
    /// then those of the last [`VectorEnv::step`].
    fn observations(&self) -> &[f32];
    /// Steps every copy with its action (continuous parts normalised to [-1, 1]).
    fn step(&mut self, actions: &[Action]) -> Result<&BatchStep, CoreError>;
    /// Whether [`VectorEnv::export_state`] can save the copies (the default: no, as for a
    /// gymnasium worker).
    fn saves_state(&self) -> bool {
        false
    }
    /// Every copy's state, for a checkpoint that resumes the episodes in progress; `None`
    /// where the copies cannot save it (see [`VectorEnv::saves_state`]).
    fn export_state(&self) -> Option<Vec<SavedEnv>> {
        None
    }
    /// Puts the copies back in the states [`VectorEnv::export_state`] returned and makes
    /// `observations` the given `[num_envs, obs_dim]` rows.
    fn import_state(&mut self, saved: &[SavedEnv], observations: &[f32]) -> Result<(), CoreError> {
        let _ = (saved, observations);
        Err(CoreError::Snapshot {
            what: "environment",
            reason: format!("{} cannot restore a saved state", self.name()),
        })
    }
}

/// Makes the [`VectorEnv`] of an [`EnvSpec`]: copy i of a batch seeded by `(seed, purpose)`
/// draws from the stream `stream(seed, purpose, i)` (natives) or is reset with a seed derived
/// the same way (gymnasium), so the same seed gives the same episodes.
pub trait EnvFactory: Send + Sync + std::fmt::Debug {
    /// `num_envs` copies of `spec`, reset.
    fn make(
        &self,
        spec: &EnvSpec,
        num_envs: usize,
        seed: u64,
        purpose: u64,
    ) -> Result<Box<dyn VectorEnv>, CoreError>;
}

/// The core's own factory: native environments only. A gymnasium spec is refused with the
/// way to host it.
#[derive(Clone, Copy, Debug, Default)]
pub struct NativeEnvs;

impl EnvFactory for NativeEnvs {
    fn make(
        &self,
        spec: &EnvSpec,
        num_envs: usize,
        seed: u64,
        purpose: u64,
    ) -> Result<Box<dyn VectorEnv>, CoreError> {
        match spec {
            EnvSpec::Native(kind) => {
                Ok(Box::new(NativeVecEnv::new(*kind, num_envs, seed, purpose)?))
            }
            EnvSpec::Gym(g) => Err(CoreError::UnknownEnv(format!(
                "gym:{} (gymnasium environments need a host: run through rz_train, which starts rz_gym workers)",
                g.gym
            ))),
        }
    }
}

/// N in-process native environments with SAME_STEP autoreset.
pub struct NativeVecEnv {
    kind: EnvKind,
    envs: Vec<Box<dyn Environment>>,
    rngs: Vec<CoreRng>,
    space: ActionSpace,
    obs_dim: usize,
    step: BatchStep,
}

impl NativeVecEnv {
    /// `num_envs` copies of `kind`, copy i reset from `stream(seed, purpose, i)`.
    pub fn new(kind: EnvKind, num_envs: usize, seed: u64, purpose: u64) -> Result<Self, CoreError> {
        if num_envs == 0 {
            return Err(CoreError::InvalidConfig {
                field: "num_envs",
                value: "0".into(),
                reason: "must be >= 1",
            });
        }
        let mut envs: Vec<Box<dyn Environment>> = (0..num_envs).map(|_| kind.make()).collect();
        let mut rngs: Vec<CoreRng> = (0..num_envs)
            .map(|i| stream(seed, purpose, i as u64))
            .collect();
        let (space, obs_dim) = (envs[0].action_space(), envs[0].observation_dim());
        let mut step = BatchStep {
            reward: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            final_obs: vec![0.0; num_envs * obs_dim],
            ..BatchStep::default()
        };
        for (e, r) in envs.iter_mut().zip(&mut rngs) {
            step.obs.extend(e.reset(r));
        }
        Ok(Self {
            kind,
            envs,
            rngs,
            space,
            obs_dim,
            step,
        })
    }
}

impl VectorEnv for NativeVecEnv {
    fn name(&self) -> String {
        self.kind.name().to_string()
    }

    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn observation_dim(&self) -> usize {
        self.obs_dim
    }

    fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    fn observations(&self) -> &[f32] {
        &self.step.obs
    }

    fn step(&mut self, actions: &[Action]) -> Result<&BatchStep, CoreError> {
        let (n, d) = (self.envs.len(), self.obs_dim);
        if actions.len() != n {
            return Err(CoreError::DimensionMismatch {
                what: "actions of a batched step",
                expected: n,
                got: actions.len(),
            });
        }
        let s = &mut self.step;
        s.final_obs.fill(0.0);
        for (i, (env, a)) in self.envs.iter_mut().zip(actions).enumerate() {
            let step = env.step(a)?;
            s.reward[i] = step.reward;
            s.terminated[i] = step.terminated;
            s.truncated[i] = step.truncated && !step.terminated;
            let row = i * d..(i + 1) * d;
            if step.terminated || step.truncated {
                s.final_obs[row.clone()].copy_from_slice(&step.obs);
                let first = env.reset(&mut self.rngs[i]);
                s.obs[row].copy_from_slice(&first);
            } else {
                s.obs[row].copy_from_slice(&step.obs);
            }
        }
        Ok(&self.step)
    }

    fn saves_state(&self) -> bool {
        true
    }

    fn export_state(&self) -> Option<Vec<SavedEnv>> {
        self.envs
            .iter()
            .zip(&self.rngs)
            .map(|(e, r)| {
                Some(SavedEnv {
                    env: e.export_state()?,
                    rng: rng_state(r).ok()?,
                })
            })
            .collect()
    }

    fn import_state(&mut self, saved: &[SavedEnv], observations: &[f32]) -> Result<(), CoreError> {
        let (n, d) = (self.envs.len(), self.obs_dim);
        if saved.len() != n {
            return Err(CoreError::DimensionMismatch {
                what: "saved environments",
                expected: n,
                got: saved.len(),
            });
        }
        crate::error::check_vector("saved observations", observations, n * d)?;
        for ((env, rng), s) in self.envs.iter_mut().zip(&mut self.rngs).zip(saved) {
            env.import_state(&s.env)?;
            *rng = rng_from_state(s.rng)?;
        }
        self.step.obs.copy_from_slice(observations);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_ended_episode_resets_in_the_same_step_and_keeps_its_last_observation() {
        let mut v = NativeVecEnv::new(EnvKind::Cartpole, 2, 3, 1).expect("envs");
        let push = Action {
            continuous: Vec::new(),
            discrete: vec![1],
        };
        let mut ends = 0;
        for _ in 0..200 {
            let before = v.observations().to_vec();
            let s = v.step(&[push.clone(), push.clone()]).expect("step").clone();
            for i in 0..2 {
                if s.done(i) {
                    ends += 1;
                    assert!(s.terminated[i] && !s.truncated[i]);
                    let last = BatchStep::row(&s.final_obs, i, 4);
                    assert!(last[2].abs() > 0.2 || last[0].abs() > 2.4, "{last:?}");
                    let first = BatchStep::row(&s.obs, i, 4);
                    assert!(first.iter().all(|x| x.abs() <= 0.05), "{first:?}");
                } else {
                    assert_ne!(BatchStep::row(&s.obs, i, 4), BatchStep::row(&before, i, 4));
                }
            }
        }
        assert!(ends >= 4, "{ends} episodes ended");
    }

    #[test]
    fn saved_copies_continue_identically() {
        let mut a = NativeVecEnv::new(EnvKind::Pendulum, 3, 9, 1).expect("envs");
        let act = |x: f32| Action {
            continuous: vec![x],
            discrete: Vec::new(),
        };
        for t in 0..250 {
            a.step(&[act(0.3), act(-1.0), act(t as f32 / 250.0)])
                .expect("step");
        }
        let saved = a.export_state().expect("natives save");
        let mut b = NativeVecEnv::new(EnvKind::Pendulum, 3, 0, 0).expect("envs");
        b.import_state(&saved, a.observations()).expect("import");
        for _ in 0..300 {
            let acts = [act(0.9), act(0.1), act(-0.4)];
            let x = a.step(&acts).expect("a").clone();
            assert_eq!(&x, b.step(&acts).expect("b"));
        }
        assert!(b.import_state(&saved[..2], &[0.0; 9]).is_err());
    }

    #[test]
    fn the_core_factory_refuses_gym_specs_with_the_way_to_host_them() {
        let spec = EnvSpec::parse("gym:Hopper-v5", None).expect("spec");
        let err = NativeEnvs.make(&spec, 2, 0, 1).err().expect("refused");
        assert!(err.to_string().contains("rz_gym"), "{err}");
    }
}
