//! The run-time defenses a command was asked for (`--filter`, `--defense`), made ready for one
//! agent: the filter's dynamics fitted on the agent's own clean episodes, then both prepared
//! at a budget (see [`rz_core::defense`] and [`rz_core::filter`]).

use rz_core::defense::{Defense, DefenseSpec, join_labels};
use rz_core::filter::{BiasFilter, FilterSpec, LinearDynamics, Transition};
use rz_core::perturb::{EpsUnit, Epsilon, NoAttack};
use rz_core::train::{EvalStep, evaluate_observed, inference_model};
use rz_store::checkpoint::Agent;

use crate::error::TrainError;

/// Clean episodes the filter's dynamics are fitted on.
pub const FIT_EPISODES: usize = 20;
/// Seed of those episodes (not an evaluation's: the model is fitted on other episodes).
pub const FIT_SEED: u64 = 0xF17;
/// Ridge penalty of the fit.
pub const FIT_RIDGE: f64 = 1e-3;

/// What `--filter` and `--defense` asked for, and the filter's model once fitted.
#[derive(Clone, Debug, Default)]
pub struct DefensePlan {
    /// The ε-ball max–min (`--defense`).
    pub ball: Option<DefenseSpec>,
    /// The bias filter (`--filter`).
    pub filter: Option<FilterSpec>,
    /// The filter's dynamics, after [`Self::fit`].
    pub dynamics: Option<LinearDynamics>,
}

impl DefensePlan {
    /// Parses the two flags (absent or `none`: off).
    pub fn parse(ball: Option<&str>, filter: Option<&str>) -> Result<Self, TrainError> {
        Ok(Self {
            ball: ball.map(DefenseSpec::parse).transpose()?.flatten(),
            filter: filter.map(FilterSpec::parse).transpose()?.flatten(),
            dynamics: None,
        })
    }

    /// Whether any defense is asked for.
    pub fn is_on(&self) -> bool {
        self.ball.is_some() || self.filter.is_some()
    }

    /// The specs as given (`filter+ball`), `None` when off.
    pub fn label(&self) -> Option<String> {
        join_labels(
            self.filter.as_ref().map(FilterSpec::label),
            self.ball.as_ref().map(DefenseSpec::label),
        )
    }

    /// Fits the filter's dynamics on `agent` (once; nothing to do without a filter).
    pub fn fit(&mut self, agent: &Agent) -> Result<(), TrainError> {
        if self.filter.is_some() {
            self.dynamics_for(agent)?;
        }
        Ok(())
    }

    /// The dynamics fitted on `agent`, fitted now unless they were (the filter's; the
    /// `stealth` attack follows the same ones, filter or not).
    pub fn dynamics_for(&mut self, agent: &Agent) -> Result<&LinearDynamics, TrainError> {
        if self.dynamics.is_none() {
            self.dynamics = Some(fit_dynamics(agent, FIT_EPISODES, FIT_SEED)?);
        }
        Ok(self.dynamics.as_ref().expect("fitted above"))
    }

    /// Checks that every defense has a radius at budget `eps` in `unit`, before the slow fit.
    pub fn check(&self, agent: &Agent, eps: Epsilon, unit: EpsUnit) -> Result<(), TrainError> {
        let scale = agent.obs_norm.as_ref().map(|n| n.std_scale());
        let d = agent.state.spec.obs_dim;
        if let Some(b) = &self.ball {
            b.prepare(d, Some(eps), unit, scale.as_ref())?;
        }
        if let Some(f) = &self.filter {
            f.radius_for(d, Some(eps), unit, scale.as_ref())?;
        }
        Ok(())
    }

    /// The defenses for `agent` at budget `eps` in `unit` (radii default to it); the filter
    /// must have been fitted.
    pub fn at(&self, agent: &Agent, eps: Epsilon, unit: EpsUnit) -> Result<Defense, TrainError> {
        let scale = agent.obs_norm.as_ref().map(|n| n.std_scale());
        let d = agent.state.spec.obs_dim;
        let ball = (self.ball.as_ref())
            .map(|b| b.prepare(d, Some(eps), unit, scale.as_ref()))
            .transpose()?;
        let filter = match &self.filter {
            None => None,
            Some(spec) => {
                let dynamics =
                    self.dynamics
                        .clone()
                        .ok_or_else(|| rz_core::CoreError::InvalidConfig {
                            field: "filter",
                            value: spec.label(),
                            reason: "its dynamics were not fitted",
                        })?;
                let (radius, r, u) = spec.radius_for(d, Some(eps), unit, scale.as_ref())?;
                Some(BiasFilter::new(spec, dynamics, radius, r, u)?)
            }
        };
        Ok(Defense { filter, ball })
    }
}

/// Fits o' − o on the agent's own clean, undefended episodes (`episodes` of them at `seed`).
pub fn fit_dynamics(
    agent: &Agent,
    episodes: usize,
    seed: u64,
) -> Result<LinearDynamics, TrainError> {
    let mut model = inference_model(
        agent.net.clone(),
        agent.state.spec.clone(),
        agent.config.backend,
    )?;
    let space = agent.state.spec.action_space.clone();
    let cfg = &agent.config;
    let copies = rz_core::train::eval_copies(&cfg.env, episodes, cfg.num_envs);
    let mut env =
        crate::envs::factory().make(&cfg.env, copies, seed, rz_core::train::purpose::EVAL_ENV)?;
    let mut last: Vec<Option<(Vec<f32>, Vec<f32>)>> = vec![None; episodes];
    let mut data = Vec::new();
    let mut code = vec![0.0; space.encoding_dim()];
    let mut observe = |s: &EvalStep| {
        if let Some((obs, action)) = last[s.episode].take() {
            data.push(Transition {
                obs,
                action,
                next: s.clean.to_vec(),
            });
        }
        if !(s.terminated || s.truncated) {
            space.encode_into(&s.action.continuous, &s.action.discrete, &mut code);
            last[s.episode] = Some((s.clean.to_vec(), code.clone()));
        }
    };
    evaluate_observed(
        &mut model,
        env.as_mut(),
        episodes,
        seed,
        &cfg.search,
        &Defense::NONE,
        |_| Box::new(NoAttack),
        &mut observe,
    )?;
    Ok(LinearDynamics::fit(&data, FIT_RIDGE)?)
}
