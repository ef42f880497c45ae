//! The learner's side of a gymnasium worker: [`GymEnvs`] makes the core's
//! [`VectorEnv`]s of any [`EnvSpec`] (native ones in-process, gymnasium ones in a worker), so
//! the trainer, evaluation and the adversaries step Hopper the way they step CartPole.

use std::path::PathBuf;
use std::time::Duration;

use rz_core::CoreError;
use rz_core::env::{BatchStep, EnvFactory, EnvSpec, GymEnv, NativeEnvs, VectorEnv};
use rz_core::rng::splitmix64;
use rz_core::space::{Action, ActionSpace};

use crate::{GymError, GymSpec, Spaces, VecEnv, default_python};

/// How gymnasium workers are started.
#[derive(Clone, Debug)]
pub struct GymEnvs {
    /// The venv's Python (default [`default_python`]).
    pub python: PathBuf,
    /// Extra PYTHONPATH entries (the `sim_bridge` package, scripted test envs).
    pub python_path: Vec<PathBuf>,
    /// `AsyncVectorEnv` (one process per copy, default) or `SyncVectorEnv` (one process).
    pub asynchronous: bool,
    /// Deadline of every request to a worker (default 60 s).
    pub timeout: Duration,
}

impl Default for GymEnvs {
    /// The default Python, with this checkout's `sim_bridge` (where the worker module and the
    /// IEEE feeders live) first on PYTHONPATH when it exists, so a binary works whichever
    /// checkout the venv was last linked to.
    fn default() -> Self {
        let bridge = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../sim_bridge");
        Self {
            python: default_python(),
            python_path: bridge.is_dir().then_some(bridge).into_iter().collect(),
            asynchronous: true,
            timeout: Duration::from_secs(60),
        }
    }
}

impl GymEnvs {
    /// Starts `num_envs` copies of `g` and resets them with `seed` (copy i: `seed + i`).
    pub fn spawn(&self, g: &GymEnv, num_envs: usize, seed: u64) -> Result<GymVecEnv, GymError> {
        let kwargs: serde_json::Value =
            serde_json::from_str(&g.kwargs).map_err(|e| GymError::Refused {
                env_id: g.gym.clone(),
                reason: format!("env kwargs are not JSON ({e}): {}", g.kwargs),
            })?;
        if !kwargs.is_object() {
            return Err(GymError::Refused {
                env_id: g.gym.clone(),
                reason: format!("env kwargs must be a JSON object, got {}", g.kwargs),
            });
        }
        let spec = GymSpec {
            kwargs,
            modules: g.modules.clone(),
            asynchronous: self.asynchronous && num_envs > 1,
            python: self.python.clone(),
            python_path: self.python_path.clone(),
            timeout: self.timeout,
            ..GymSpec::new(&g.gym, num_envs)
        };
        GymVecEnv::start(spec, seed)
    }
}

impl EnvFactory for GymEnvs {
    fn make(
        &self,
        spec: &EnvSpec,
        num_envs: usize,
        seed: u64,
        purpose: u64,
    ) -> Result<Box<dyn VectorEnv>, CoreError> {
        let EnvSpec::Gym(g) = spec else {
            return NativeEnvs.make(spec, num_envs, seed, purpose);
        };
        if num_envs == 0 {
            return Err(CoreError::InvalidConfig {
                field: "num_envs",
                value: "0".into(),
                reason: "must be >= 1",
            });
        }
        // gymnasium seeds copy i with reset seed + i: keep the base below 2^32 so every copy's
        // seed stays a plain non-negative integer.
        let base = splitmix64(seed ^ splitmix64(purpose)) >> 32;
        let env = self
            .spawn(g, num_envs, base)
            .map_err(|e| core_error(spec, e))?;
        Ok(Box::new(env))
    }
}

/// A gymnasium error as the core's (the message names the environment and what failed).
pub fn core_error(spec: &EnvSpec, e: GymError) -> CoreError {
    CoreError::Environment {
        env: spec.name(),
        reason: e.to_string(),
    }
}

/// A worker's vector env as a core [`VectorEnv`].
pub struct GymVecEnv {
    inner: VecEnv,
    name: String,
    step: BatchStep,
}

impl GymVecEnv {
    /// Starts the worker and resets every copy (copy i with `seed + i`).
    pub fn start(spec: GymSpec, seed: u64) -> Result<Self, GymError> {
        let name = format!("gym:{}", spec.env_id);
        let mut inner = VecEnv::spawn(spec)?;
        let n = inner.num_envs();
        let d = inner.spaces().obs_dim;
        let obs = inner.reset(seed)?.to_vec();
        Ok(Self {
            inner,
            name,
            step: BatchStep {
                obs,
                reward: vec![0.0; n],
                terminated: vec![false; n],
                truncated: vec![false; n],
                final_obs: vec![0.0; n * d],
            },
        })
    }

    /// The spaces the worker described.
    pub fn spaces(&self) -> &Spaces {
        self.inner.spaces()
    }

    /// The worker's process id.
    pub fn worker_pid(&self) -> u32 {
        self.inner.worker_pid()
    }
}

impl VectorEnv for GymVecEnv {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    fn observation_dim(&self) -> usize {
        self.inner.spaces().obs_dim
    }

    fn action_space(&self) -> &ActionSpace {
        &self.inner.spaces().action
    }

    fn observations(&self) -> &[f32] {
        &self.step.obs
    }

    fn step(&mut self, actions: &[Action]) -> Result<&BatchStep, CoreError> {
        let v = self
            .inner
            .step(actions)
            .map_err(|e| CoreError::Environment {
                env: self.name.clone(),
                reason: e.to_string(),
            })?;
        let s = &mut self.step;
        s.obs.clone_from(&v.obs);
        s.reward.clone_from(&v.reward);
        s.final_obs.clone_from(&v.final_obs);
        for i in 0..v.done.len() {
            s.terminated[i] = v.terminated[i];
            // A step that is both terminal and cut by the time limit is terminal: no bootstrap.
            s.truncated[i] = v.truncated[i] && !v.terminated[i];
        }
        Ok(&self.step)
    }
}
