//! Pendulum-v1 exactly as gymnasium 1.4 computes it (g = 10): f64 state, the torque term in f32
//! as numpy's scalar promotion computes it, velocity clipped to ±8, never terminates, truncated
//! after 200 steps. Observation (cos θ, sin θ, θ̇) in f32.

use rand::RngExt;

use super::{EnvState, Environment, Step};
use crate::error::CoreError;
use crate::rng::CoreRng;
use crate::space::{Action, ActionSpace, Bound};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;
const MAX_STEPS: u32 = 200;

/// The inverted-pendulum swing-up task.
#[derive(Clone, Debug, Default)]
pub struct Pendulum {
    state: [f64; 2],
    steps: u32,
}

fn angle_normalize(x: f64) -> f64 {
    use std::f64::consts::PI;
    // Python's % takes the sign of the divisor: rem_euclid matches it for a positive divisor.
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// A pendulum hanging at rest (call `reset` before stepping).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the physical state (θ, θ̇) and restarts the step counter (golden tests).
    pub fn set_state(&mut self, state: [f64; 2]) {
        self.state = state;
        self.steps = 0;
    }

    fn obs(&self) -> Vec<f32> {
        let [th, thdot] = self.state;
        vec![th.cos() as f32, th.sin() as f32, thdot as f32]
    }

    /// One step with a torque in environment units (clipped to ±2 as gymnasium does).
    pub fn step_torque(&mut self, torque: f32) -> Step {
        let [th, thdot] = self.state;
        let u = torque.clamp(-MAX_TORQUE, MAX_TORQUE);
        let costs =
            angle_normalize(th).powi(2) + 0.1 * thdot * thdot + f64::from(0.001f32 * (u * u));
        let torque_term = f64::from(3.0f32 / (M * L * L) as f32 * u);
        let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + torque_term) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        let new_th = th + new_thdot * DT;
        self.state = [new_th, new_thdot];
        self.steps += 1;
        Step {
            obs: self.obs(),
            reward: -costs,
            terminated: false,
            truncated: self.steps >= MAX_STEPS,
        }
    }
}

impl Environment for Pendulum {
    fn observation_dim(&self) -> usize {
        3
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::boxed(vec![Bound {
            low: -MAX_TORQUE,
            high: MAX_TORQUE,
        }])
    }

    fn reset(&mut self, rng: &mut CoreRng) -> Vec<f32> {
        let th = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let thdot = rng.random_range(-1.0..1.0);
        self.set_state([th, thdot]);
        self.obs()
    }

    fn step(&mut self, action: &Action) -> Result<Step, CoreError> {
        let space = self.action_space();
        space.validate(action)?;
        Ok(self.step_torque(space.to_env(0, action.continuous[0])))
    }

    fn max_episode_steps(&self) -> u32 {
        MAX_STEPS
    }

    fn export_state(&self) -> Option<EnvState> {
        Some(EnvState {
            physics: self.state.to_vec(),
            steps: self.steps,
        })
    }

    fn import_state(&mut self, state: &EnvState) -> Result<(), CoreError> {
        self.state = super::physics::<2>(state, "pendulum state")?;
        self.steps = state.steps;
        Ok(())
    }
}
