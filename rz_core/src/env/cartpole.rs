//! CartPole-v1 exactly as gymnasium 1.4 computes it: f64 state, Euler integration, reward 1 on
//! every step including the terminating one, termination at |x| > 2.4 or |θ| > 12°, truncation
//! after 500 steps, f32 observations.

use rand::RngExt;

use super::{EnvState, Environment, Step};
use crate::error::CoreError;
use crate::rng::CoreRng;
use crate::space::{Action, ActionSpace};

const GRAVITY: f64 = 9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASS_POLE + MASS_CART;
const LENGTH: f64 = 0.5;
const POLE_MASS_LENGTH: f64 = MASS_POLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.02;
const X_THRESHOLD: f64 = 2.4;
const MAX_STEPS: u32 = 500;

/// The cart-pole balancing task.
#[derive(Clone, Debug, Default)]
pub struct CartPole {
    state: [f64; 4],
    steps: u32,
}

impl CartPole {
    /// A cart-pole at rest at the origin (call `reset` before stepping).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the physical state (x, ẋ, θ, θ̇) and restarts the step counter; used to replay
    /// gymnasium's initial states in golden tests.
    pub fn set_state(&mut self, state: [f64; 4]) {
        self.state = state;
        self.steps = 0;
    }

    fn obs(&self) -> Vec<f32> {
        self.state.iter().map(|&v| v as f32).collect()
    }

    fn theta_threshold() -> f64 {
        12.0 * 2.0 * std::f64::consts::PI / 360.0
    }
}

impl Environment for CartPole {
    fn observation_dim(&self) -> usize {
        4
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::discrete(2)
    }

    fn reset(&mut self, rng: &mut CoreRng) -> Vec<f32> {
        let mut s = [0.0; 4];
        for v in &mut s {
            *v = rng.random_range(-0.05..0.05);
        }
        self.set_state(s);
        self.obs()
    }

    fn step(&mut self, action: &Action) -> Result<Step, CoreError> {
        self.action_space().validate(action)?;
        let [mut x, mut x_dot, mut theta, mut theta_dot] = self.state;
        let force = if action.discrete[0] == 1 {
            FORCE_MAG
        } else {
            -FORCE_MAG
        };
        let (sin, cos) = theta.sin_cos();
        let temp = (force + POLE_MASS_LENGTH * theta_dot * theta_dot * sin) / TOTAL_MASS;
        let theta_acc = (GRAVITY * sin - cos * temp)
            / (LENGTH * (4.0 / 3.0 - MASS_POLE * cos * cos / TOTAL_MASS));
        let x_acc = temp - POLE_MASS_LENGTH * theta_acc * cos / TOTAL_MASS;
        x += TAU * x_dot;
        x_dot += TAU * x_acc;
        theta += TAU * theta_dot;
        theta_dot += TAU * theta_acc;
        self.state = [x, x_dot, theta, theta_dot];
        self.steps += 1;
        let th = Self::theta_threshold();
        let terminated = !(-X_THRESHOLD..=X_THRESHOLD).contains(&x) || !(-th..=th).contains(&theta);
        Ok(Step {
            obs: self.obs(),
            reward: 1.0,
            terminated,
            truncated: self.steps >= MAX_STEPS,
        })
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
        self.state = super::physics::<4>(state, "cartpole state")?;
        self.steps = state.steps;
        Ok(())
    }
}
