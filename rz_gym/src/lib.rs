//! Any registered gymnasium environment as a batch source for the Rust learner.
//!
//! [`VecEnv`] runs N copies of one environment in a gymnasium vector env
//! (`AsyncVectorEnv` with shared memory, or `SyncVectorEnv`) inside one Python worker process
//! of the project's venv (`sim_bridge/rz_sim_bridge/vecworker.py`), and exchanges whole
//! batches per step over a compact binary framing ([`protocol`]). The Rust side never sees a
//! gymnasium object: observations are flat `f32` vectors (Dict/Tuple observations flattened
//! the gymnasium way), actions are [`rz_core::space::Action`]s of the mapped
//! [`ActionSpace`] (Box, Discrete, MultiDiscrete, MultiBinary and hybrid Dict/Tuple spaces;
//! continuous parts scaled from [-1, 1] to the env's bounds). Unsupported spaces (images,
//! unbounded actions, text, graphs) are refused at start with the reason.
//!
//! Episode ends follow gymnasium 1.x's SAME_STEP autoreset exactly: where a step ends an
//! episode, [`VecStep::done`] is set, [`VecStep::terminated`] and [`VecStep::truncated`] stay
//! distinct (a value target bootstraps through a truncation, not a termination), the last
//! observation of the finished episode is in [`VecStep::final_obs`], and [`VecStep::obs`]
//! already holds the next episode's first one. Sub-env i is seeded with `seed + i` on reset,
//! so the same seed gives the same batches.
//!
//! A worker that dies or hangs is a [`GymError`] naming the environment (with the tail of its
//! stderr, or the deadline it missed); the worker exits when its stdin closes, so no Python
//! process outlives the learner, whether it exits, is interrupted or is killed.

pub mod error;
pub mod factory;
pub mod protocol;
pub mod worker;

pub use error::GymError;
pub use factory::{GymEnvs, GymVecEnv};

use std::path::PathBuf;
use std::time::Duration;

use rz_core::space::{Action, ActionSpace, Bound};

use protocol::{
    Hello, OP_BENCH, OP_RESET, OP_STEP, read_f32, read_f64, step_payload, step_reply_len,
};
use worker::{Worker, WorkerCommand};

/// What to run.
#[derive(Clone, Debug)]
pub struct GymSpec {
    /// A registered gymnasium id (`Hopper-v5`, `highway-fast-v0`, `rz/IEEE34-v0`, ...).
    pub env_id: String,
    /// Keyword arguments of `gym.make`, a JSON object.
    pub kwargs: serde_json::Value,
    /// Modules imported first (they register ids; e.g. `rz_voltvar`).
    pub modules: Vec<String>,
    /// Copies stepped together.
    pub num_envs: usize,
    /// `AsyncVectorEnv` (one process per copy) rather than `SyncVectorEnv`.
    pub asynchronous: bool,
    /// The venv's Python ([`default_python`]).
    pub python: PathBuf,
    /// Extra PYTHONPATH entries.
    pub python_path: Vec<PathBuf>,
    /// Deadline of every request (a hung env fails after this).
    pub timeout: Duration,
}

impl GymSpec {
    /// `num_envs` asynchronous copies of `env_id`, no kwargs, the default Python, 60 s deadline.
    pub fn new(env_id: &str, num_envs: usize) -> Self {
        Self {
            env_id: env_id.to_string(),
            kwargs: serde_json::Value::Object(Default::default()),
            modules: Vec::new(),
            num_envs,
            asynchronous: true,
            python: default_python(),
            python_path: Vec::new(),
            timeout: Duration::from_secs(60),
        }
    }
}

/// The venv's Python: `RZ_PYTHON`, else `$RZ_CACHE/venv/bin/python`, else
/// `~/.cache/robustzero/venv/bin/python` (where `sim_bridge/setup_venv.sh` puts it).
pub fn default_python() -> PathBuf {
    if let Some(p) = std::env::var_os("RZ_PYTHON") {
        return p.into();
    }
    let cache = std::env::var_os("RZ_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            let home = std::env::var_os("HOME")
                .map(PathBuf::from)
                .unwrap_or_default();
            home.join(".cache").join("robustzero")
        });
    cache.join("venv").join("bin").join("python")
}

/// The environment's spaces as the learner sees them.
#[derive(Clone, Debug, PartialEq)]
pub struct Spaces {
    /// Flattened observation length.
    pub obs_dim: usize,
    /// Observation bounds per dimension (`None`: unbounded).
    pub obs_low: Vec<Option<f64>>,
    /// Upper bounds.
    pub obs_high: Vec<Option<f64>>,
    /// The mapped action space (continuous bounds in env units).
    pub action: ActionSpace,
    /// The registered time limit.
    pub max_episode_steps: Option<u32>,
    /// gymnasium's descriptions, for messages.
    pub observation_space: String,
    /// See `observation_space`.
    pub action_space: String,
}

impl Spaces {
    fn from_hello(h: &Hello) -> Self {
        let continuous = h
            .continuous_low
            .iter()
            .zip(&h.continuous_high)
            .map(|(&low, &high)| Bound {
                low: low as f32,
                high: high as f32,
            })
            .collect();
        Self {
            obs_dim: h.obs_dim,
            obs_low: h.obs_low.clone(),
            obs_high: h.obs_high.clone(),
            action: ActionSpace {
                continuous,
                discrete: h.discrete_n.clone(),
            },
            max_episode_steps: h.max_episode_steps,
            observation_space: h.observation_space.clone(),
            action_space: h.action_space.clone(),
        }
    }
}

/// One batch step.
///
/// # Shapes
/// `obs`, `final_obs`: `[num_envs, obs_dim]` row-major; the others `[num_envs]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VecStep {
    /// Observation after the step (the next episode's first where `done`).
    pub obs: Vec<f32>,
    /// Rewards.
    pub reward: Vec<f64>,
    /// The MDP reached a terminal state.
    pub terminated: Vec<bool>,
    /// The episode was cut (time limit).
    pub truncated: Vec<bool>,
    /// `terminated || truncated`: the sub-env was reset within this step.
    pub done: Vec<bool>,
    /// Where `done`: the finished episode's last observation (zeros elsewhere).
    pub final_obs: Vec<f32>,
}

/// N copies of one gymnasium environment in a worker process.
pub struct VecEnv {
    spec: GymSpec,
    spaces: Spaces,
    worker: Worker,
    step: VecStep,
    continuous: Vec<f32>,
    discrete: Vec<u32>,
}

impl VecEnv {
    /// Starts the worker; fails with the worker's reason when the env cannot be hosted.
    pub fn spawn(spec: GymSpec) -> Result<Self, GymError> {
        let mut args = vec![
            "--env-id".to_string(),
            spec.env_id.clone(),
            "--num-envs".into(),
            spec.num_envs.to_string(),
            "--env-kwargs".into(),
            spec.kwargs.to_string(),
        ];
        if !spec.modules.is_empty() {
            args.push("--env-modules".into());
            args.push(spec.modules.join(","));
        }
        if !spec.asynchronous {
            args.push("--sync".into());
        }
        let cmd = WorkerCommand {
            python: spec.python.clone(),
            args,
            python_path: spec.python_path.clone(),
            env_id: spec.env_id.clone(),
        };
        // Start-up (imports, MuJoCo, N subprocesses) may take longer than a step.
        let (mut worker, hello) = Worker::start(&cmd, spec.timeout.max(Duration::from_secs(120)))?;
        worker.set_timeout(spec.timeout);
        check_hello(&spec, &hello)?;
        Ok(Self {
            spaces: Spaces::from_hello(&hello),
            spec,
            worker,
            step: VecStep::default(),
            continuous: Vec::new(),
            discrete: Vec::new(),
        })
    }

    /// The spaces.
    pub fn spaces(&self) -> &Spaces {
        &self.spaces
    }

    /// Copies stepped together.
    pub fn num_envs(&self) -> usize {
        self.spec.num_envs
    }

    /// The worker's process id (its process group id too).
    pub fn worker_pid(&self) -> u32 {
        self.worker.pid()
    }

    /// Resets every copy (copy i with `seed + i`); the first observations, `[num_envs, obs_dim]`.
    pub fn reset(&mut self, seed: u64) -> Result<&[f32], GymError> {
        let body = self.worker.call(OP_RESET, "reset", &seed.to_le_bytes())?;
        let want = 4 * self.spec.num_envs * self.spaces.obs_dim;
        self.expect_len("reset", body.len(), want)?;
        read_f32(&body, &mut self.step.obs);
        Ok(&self.step.obs)
    }

    /// Steps every copy with one core action each (continuous parts normalised to [-1, 1]).
    pub fn step(&mut self, actions: &[Action]) -> Result<&VecStep, GymError> {
        let n = self.spec.num_envs;
        if actions.len() != n {
            return Err(self.protocol(format!("{} actions for {n} envs", actions.len())));
        }
        let (mut c, mut d) = (
            std::mem::take(&mut self.continuous),
            std::mem::take(&mut self.discrete),
        );
        c.clear();
        d.clear();
        for a in actions {
            self.spaces
                .action
                .validate(a)
                .map_err(|e| self.protocol(e.to_string()))?;
            c.extend(
                a.continuous
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| self.spaces.action.to_env(i, x)),
            );
            d.extend_from_slice(&a.discrete);
        }
        let r = self.step_env_units(&c, &d).map(|_| ());
        (self.continuous, self.discrete) = (c, d);
        r.map(|()| &self.step)
    }

    /// Steps with actions already in env units: `continuous` `[num_envs, c]`, `discrete`
    /// `[num_envs, k]` (0-based per dimension).
    pub fn step_env_units(
        &mut self,
        continuous: &[f32],
        discrete: &[u32],
    ) -> Result<&VecStep, GymError> {
        let n = self.spec.num_envs;
        let (c, k) = (
            self.spaces.action.continuous_dim(),
            self.spaces.action.discrete_dim(),
        );
        if continuous.len() != n * c || discrete.len() != n * k {
            return Err(self.protocol(format!(
                "step: {} continuous and {} discrete values, expected {} and {}",
                continuous.len(),
                discrete.len(),
                n * c,
                n * k
            )));
        }
        let body = self
            .worker
            .call(OP_STEP, "step", &step_payload(continuous, discrete))?;
        let d = self.spaces.obs_dim;
        self.expect_len("step", body.len(), step_reply_len(n, d))?;
        let (obs, rest) = body.split_at(4 * n * d);
        let (rew, rest) = rest.split_at(8 * n);
        let (flags, fin) = rest.split_at(3 * n);
        let s = &mut self.step;
        read_f32(obs, &mut s.obs);
        read_f64(rew, &mut s.reward);
        s.terminated = flags[..n].iter().map(|&b| b != 0).collect();
        s.truncated = flags[n..2 * n].iter().map(|&b| b != 0).collect();
        s.done = flags[2 * n..].iter().map(|&b| b != 0).collect();
        read_f32(fin, &mut s.final_obs);
        Ok(&self.step)
    }

    /// Seconds the vector env takes for `steps` steps of its own random actions, timed inside
    /// the worker (gymnasium's own rate, without the framing).
    pub fn bench_native(&mut self, steps: u32) -> Result<f64, GymError> {
        let body = self.worker.call(OP_BENCH, "bench", &steps.to_le_bytes())?;
        self.expect_len("bench", body.len(), 8)?;
        let mut v = Vec::new();
        read_f64(&body, &mut v);
        Ok(v[0])
    }

    /// Closes the envs and waits for the worker (also done on drop).
    pub fn close(mut self) {
        self.worker.close();
    }

    fn protocol(&self, reason: String) -> GymError {
        GymError::Protocol {
            env_id: self.spec.env_id.clone(),
            reason,
        }
    }

    fn expect_len(&self, op: &str, got: usize, want: usize) -> Result<(), GymError> {
        if got == want {
            return Ok(());
        }
        Err(self.protocol(format!("{op} reply of {got} bytes, expected {want}")))
    }
}

fn check_hello(spec: &GymSpec, h: &Hello) -> Result<(), GymError> {
    let bad = |reason: String| GymError::Handshake {
        env_id: spec.env_id.clone(),
        reason,
    };
    if h.rz_vecworker != protocol::PROTOCOL {
        return Err(bad(format!(
            "protocol {} (this build speaks {})",
            h.rz_vecworker,
            protocol::PROTOCOL
        )));
    }
    if h.num_envs != spec.num_envs || h.obs_dim == 0 {
        return Err(bad(format!(
            "{} envs of obs_dim {}, asked for {}",
            h.num_envs, h.obs_dim, spec.num_envs
        )));
    }
    if h.continuous_low.len() != h.continuous_high.len() || h.obs_low.len() != h.obs_dim {
        return Err(bad("inconsistent space description".into()));
    }
    if h.discrete_n.contains(&0) {
        return Err(bad("a discrete action dimension with no choices".into()));
    }
    Ok(())
}
