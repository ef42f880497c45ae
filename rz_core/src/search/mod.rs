//! Sampled MCTS (Hubert et al. 2021) as a function: `(model, roots, config) -> output`, batched
//! over B independent trees, in the style of DeepMind's mctx.
//!
//! The model sits behind the [`Model`] trait whose outputs are plain vectors, so the search is
//! tested with hand-checkable fake models (see `tests/search_bandit.rs`) and runs unchanged on
//! the burn networks. One call runs B trees: every simulation selects one leaf per tree and
//! evaluates all B leaves with one batched recurrent inference.

mod gumbel;
mod mcts;
mod tree;

pub use mcts::{SearchArena, search, search_anytime};

use serde::{Deserialize, Serialize};

use crate::error::CoreError;
use crate::policy::PriorMode;
use crate::space::{Action, ActionSpace};

/// What the model returns for a batch of B states. Reused between calls to avoid allocation.
#[derive(Clone, Debug, Default)]
pub struct Inference {
    /// Latent states, `B × latent_dim`, row-major.
    pub latent: Vec<f32>,
    /// Predicted reward of the transition into each state (0 for initial inference), `B`.
    pub reward: Vec<f32>,
    /// Predicted value of each state (scalar, untransformed), `B`.
    pub value: Vec<f32>,
    /// Policy parameters of each state, `B × policy_dim` (layout in [`crate::policy`]).
    pub policy: Vec<f32>,
}

/// The learned model the search plans with.
pub trait Model {
    /// Width of one latent state.
    fn latent_dim(&self) -> usize;
    /// The action space the policy parameters describe.
    fn action_space(&self) -> &ActionSpace;
    /// Representation + prediction: h(o) and f(h(o)).
    ///
    /// # Shapes
    /// `obs`: `[batch, obs_dim]` row-major. Fills `out` with `batch` rows.
    fn initial(&mut self, obs: &[f32], batch: usize, out: &mut Inference) -> Result<(), CoreError>;
    /// Dynamics + prediction: g(s, a) and f(s').
    ///
    /// # Shapes
    /// `latent`: `[batch, latent_dim]`; `actions`: `[batch, encoding_dim]` (see
    /// [`ActionSpace::encode_into`]). Fills `out` with `batch` rows.
    fn recurrent(
        &mut self,
        latent: &[f32],
        actions: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError>;
}

fn default_simulations() -> u32 {
    50
}
fn default_sampled() -> u32 {
    20
}
fn default_discount() -> f32 {
    0.997
}
fn default_pb_c_base() -> f32 {
    19652.0
}
fn default_pb_c_init() -> f32 {
    1.25
}
fn default_alpha() -> f32 {
    0.3
}
fn default_fraction() -> f32 {
    0.25
}

/// The pUCT value of a child that has not been visited yet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum UnvisitedValue {
    /// 0 after min-max normalisation: the worst value seen (MuZero's pseudocode). With K = 20
    /// children this keeps re-visiting the first child tried; kept for configs that predate
    /// the option (the default when the key is absent).
    #[default]
    Zero,
    /// The mean normalised Q of the parent's visited children (EfficientZero / LightZero's
    /// `parent_mean_q`), 0 if none is visited yet. What new runs use.
    ParentMean,
}

/// How the search picks actions at the root (and, with it, inside the tree).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RootRule {
    /// MuZero's pUCT everywhere; the improved policy is the root's visit fractions and the
    /// caller picks the action from the visits (most visited, or ∝ visits^(1/T) collecting).
    /// The default, and what configs that predate the option ran.
    #[default]
    Puct,
    /// Gumbel MuZero (Danihelka et al., ICLR 2022), as in mctx's `gumbel_muzero_policy`: the
    /// root runs sequential halving over the top-m children by g + logit (Gumbel-top-k,
    /// m = [`GumbelConfig::considered`]), interior nodes pick deterministically by the improved
    /// policy, the search picks the action itself ([`RootResult::chosen`]) and the improved
    /// policy is softmax(logit + σ(completed Q)). The Gumbel noise g is the exploration: drawn
    /// only when [`SearchOptions::add_exploration_noise`] is set (no Dirichlet noise then, and
    /// no visit temperature); evaluation and deployment use g = 0, a deterministic search.
    /// Logits: log π(a) for a pure discrete space, ln(prior) of the sampled children
    /// otherwise (ln 1/K under [`PriorMode::Uniform`], Sampled MuZero's β̂ for a sample drawn
    /// from π).
    Gumbel,
}

fn default_considered() -> u32 {
    16
}
fn default_c_visit() -> f32 {
    50.0
}
fn default_c_scale() -> f32 {
    0.1
}

/// Gumbel root settings (mctx's defaults), used when [`SearchConfig::root`] is `gumbel`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GumbelConfig {
    /// m, the root children sequential halving starts from (default 16; at most K).
    #[serde(default = "default_considered")]
    pub considered: u32,
    /// c_visit of σ(q̂) = (c_visit + max_b N(b)) · c_scale · q̂ (default 50).
    #[serde(default = "default_c_visit")]
    pub c_visit: f32,
    /// c_scale of σ (default 0.1).
    #[serde(default = "default_c_scale")]
    pub c_scale: f32,
}

impl Default for GumbelConfig {
    fn default() -> Self {
        Self {
            considered: default_considered(),
            c_visit: default_c_visit(),
            c_scale: default_c_scale(),
        }
    }
}

/// Search settings. Defaults are the released RobustZero configuration's (Pendulum's K = 20).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchConfig {
    /// Simulations per search (default 50; Pendulum training uses 200, see
    /// [`crate::config::TrainConfig::for_env`]).
    #[serde(default = "default_simulations")]
    pub num_simulations: u32,
    /// K, actions sampled at every expanded node (default 20; CartPole uses 2).
    #[serde(default = "default_sampled")]
    pub num_sampled_actions: u32,
    /// Discount γ used in backups (default 0.997).
    #[serde(default = "default_discount")]
    pub discount: f32,
    /// pUCT c2 (default 19652, MuZero).
    #[serde(default = "default_pb_c_base")]
    pub pb_c_base: f32,
    /// pUCT c1 (default 1.25, MuZero).
    #[serde(default = "default_pb_c_init")]
    pub pb_c_init: f32,
    /// Dirichlet α of the root exploration noise (default 0.3).
    #[serde(default = "default_alpha")]
    pub root_dirichlet_alpha: f32,
    /// Weight of the root noise in the root priors (default 0.25; 0 disables it).
    #[serde(default = "default_fraction")]
    pub root_exploration_fraction: f32,
    /// How sampled children get their priors (default `uniform`, β̂/β·π with β = π).
    #[serde(default)]
    pub prior: PriorMode,
    /// Value of unvisited children in pUCT (`zero` when absent; `SearchConfig::default()` and
    /// Pendulum use `parent-mean`, CartPole `zero`, see [`crate::config::TrainConfig::for_env`]).
    #[serde(default)]
    pub unvisited_value: UnvisitedValue,
    /// Of the K children sampled at the root of an exploring search (collection, online
    /// Reanalyse: [`SearchOptions::add_exploration_noise`]), how many are drawn uniformly from
    /// the action box instead of from π (default 0: all from π). Root exploration in the
    /// sampling distribution, beside the Dirichlet noise on the priors: a policy whose Gaussian
    /// has narrowed still gets full-torque candidates to evaluate. Their pUCT prior is formed
    /// like every other child's (1/K under `uniform`), so this biases the search towards them
    /// exactly as the root noise does; evaluation and deployment searches never use it.
    #[serde(default)]
    pub root_uniform_samples: u32,
    /// Whether the improved policy an exploring search returns (the training target) is
    /// corrected for its uniform root children (default false: the visit fractions, or
    /// Gumbel's improved policy, as they are). The K root children are a sample of
    /// β = (1 − f)·π + f·U (f = `root_uniform_samples`/K, U uniform over the action box), not of
    /// π: with the correction each child's share is multiplied by π(a)/β(a) and renormalised
    /// (Sampled MuZero's β̂/β·π, applied to the target instead of the prior, so the uniform
    /// children still get the prior 1/K that makes the search try them). Without it the policy
    /// is trained towards the mixture, whose uniform part keeps its Gaussian wide: measured on
    /// Hopper-v5 (results/robots), the policy entropy rises over training instead of falling.
    /// Needs a space with a continuous part (a pure discrete space samples its children
    /// without replacement, which this does not describe). Omitted from config files while
    /// false.
    #[serde(default, skip_serializing_if = "crate::skip::is_default")]
    pub root_uniform_correction: bool,
    /// Whether the first of the K children of every root (exploring or not) is the policy's
    /// mode instead of a sample: tanh of the Gaussian's mean, the most likely value of each
    /// categorical ([`crate::policy::mode_action`]); default false. A wide policy over many
    /// continuous dimensions rarely samples the action its mean describes: on the IEEE feeders
    /// every regulator's tap is a continuous dimension quantised to 33 levels, K = 20 samples of
    /// an 8-dimensional Gaussian almost never hold all taps, and each tap step costs reward.
    /// The mode child gets the prior 1/K like every other child, and the search's visits to it
    /// train the policy like any child's. Needs a space with a continuous part (a pure discrete
    /// space samples distinct children, usually all of them) and excludes
    /// `root_uniform_correction` (whose π/β describes sampled children only) and the `density`
    /// prior (formed from the samples). Omitted from
    /// config files while false.
    #[serde(default, skip_serializing_if = "crate::skip::is_default")]
    pub root_mode_child: bool,
    /// The root rule: `puct` (default, and when absent) or `gumbel` (see [`RootRule`]).
    #[serde(default)]
    pub root: RootRule,
    /// Settings of the Gumbel root (mctx's defaults when absent).
    #[serde(default)]
    pub gumbel: GumbelConfig,
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            num_simulations: default_simulations(),
            num_sampled_actions: default_sampled(),
            discount: default_discount(),
            pb_c_base: default_pb_c_base(),
            pb_c_init: default_pb_c_init(),
            root_dirichlet_alpha: default_alpha(),
            root_exploration_fraction: default_fraction(),
            prior: PriorMode::Uniform,
            unvisited_value: UnvisitedValue::ParentMean,
            root_uniform_samples: 0,
            root_uniform_correction: false,
            root_mode_child: false,
            root: RootRule::Puct,
            gumbel: GumbelConfig::default(),
        }
    }
}

impl SearchConfig {
    /// Rejects settings the search cannot run with.
    pub fn validate(&self) -> Result<(), CoreError> {
        let bad = |field, value: String, reason| {
            Err(CoreError::InvalidConfig {
                field,
                value,
                reason,
            })
        };
        if self.num_simulations == 0 {
            return bad("num_simulations", "0".into(), "must be >= 1");
        }
        if self.num_sampled_actions == 0 {
            return bad("num_sampled_actions", "0".into(), "must be >= 1");
        }
        if self.root_uniform_samples > self.num_sampled_actions {
            return bad(
                "root_uniform_samples",
                self.root_uniform_samples.to_string(),
                "must be <= num_sampled_actions",
            );
        }
        if !(self.discount > 0.0 && self.discount <= 1.0) {
            return bad("discount", self.discount.to_string(), "must be in (0, 1]");
        }
        if !(0.0..=1.0).contains(&self.root_exploration_fraction) {
            return bad(
                "root_exploration_fraction",
                self.root_exploration_fraction.to_string(),
                "must be in [0, 1]",
            );
        }
        if self.gumbel.considered == 0 {
            return bad("gumbel.considered", "0".into(), "must be >= 1");
        }
        if !(self.gumbel.c_visit >= 0.0 && self.gumbel.c_visit.is_finite()) {
            return bad(
                "gumbel.c_visit",
                self.gumbel.c_visit.to_string(),
                "must be >= 0",
            );
        }
        if !(self.gumbel.c_scale > 0.0 && self.gumbel.c_scale.is_finite()) {
            return bad(
                "gumbel.c_scale",
                self.gumbel.c_scale.to_string(),
                "must be > 0",
            );
        }
        Ok(())
    }
}

impl SearchConfig {
    /// [`Self::validate`], and the settings a space does not support: the uniform-children
    /// correction and the mode child on a pure discrete space, the mode child beside the
    /// correction or the `density` prior. A trainer checks this before it writes its run folder;
    /// every search checks it again.
    pub fn validate_for(&self, space: &ActionSpace) -> Result<(), CoreError> {
        self.validate()?;
        let pure_discrete = space.continuous_dim() == 0 && space.discrete_dim() == 1;
        if self.root_uniform_correction && pure_discrete {
            return Err(CoreError::InvalidConfig {
                field: "search.root_uniform_correction",
                value: "true".into(),
                reason: "a pure discrete space samples its root children without replacement; the correction describes a mixture sample",
            });
        }
        if !self.root_mode_child {
            return Ok(());
        }
        let reason = if pure_discrete {
            "a pure discrete space samples distinct root children; the mode child needs a continuous part"
        } else if self.root_uniform_correction {
            "search.root_uniform_correction's π/β describes sampled children; the mode child is not one"
        } else if self.prior == PriorMode::Density {
            "density priors are formed from the sampled children before the mode replaces one"
        } else {
            return Ok(());
        };
        Err(CoreError::InvalidConfig {
            field: "search.root_mode_child",
            value: "true".into(),
            reason,
        })
    }
}

/// Per-call options that are not part of the stored configuration.
#[derive(Clone, Copy, Debug)]
pub struct SearchOptions {
    /// Explore at the root (collection): mix Dirichlet noise into the root priors and draw
    /// [`SearchConfig::root_uniform_samples`] of its children uniformly; or not (evaluation,
    /// deployment).
    pub add_exploration_noise: bool,
}

/// The result of searching one root.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RootResult {
    /// Number of sampled root children (≤ K).
    pub num_children: usize,
    /// Children's continuous parts, `num_children × dc`.
    pub continuous: Vec<f32>,
    /// Children's discrete parts, `num_children × dd`.
    pub discrete: Vec<u32>,
    /// Visit count of each child.
    pub visits: Vec<u32>,
    /// The improved policy over the sampled children (sums to 1): the visit fractions (pUCT),
    /// or softmax(logit + σ(completed Q)) (Gumbel).
    pub policy: Vec<f32>,
    /// Each child's backed-up action value r + γ·Q(child) (0 for an unvisited child).
    pub q: Vec<f32>,
    /// Mean backed-up value of the root.
    pub value: f32,
    /// The network's value prediction at the root before search.
    pub predicted_value: f32,
    /// The child the search picked itself (Gumbel: the sequential-halving winner, its Gumbel
    /// noise already the exploration), or `None` (pUCT: the caller picks from the visits).
    pub chosen: Option<usize>,
}

impl RootResult {
    /// Index of the most visited child (ties: the lowest index), the greedy evaluation choice.
    pub fn most_visited(&self) -> usize {
        (0..self.num_children).fold(0, |b, i| {
            if self.visits[i] > self.visits[b] {
                i
            } else {
                b
            }
        })
    }

    /// The child to play when not exploring by visit counts: the search's own pick
    /// ([`RootResult::chosen`]) if it made one, else the most visited.
    pub fn recommended(&self) -> usize {
        self.chosen.unwrap_or_else(|| self.most_visited())
    }

    /// The continuous part of child `i`.
    pub fn child_continuous(&self, i: usize, dc: usize) -> &[f32] {
        &self.continuous[i * dc..(i + 1) * dc]
    }

    /// The discrete part of child `i`.
    pub fn child_discrete(&self, i: usize, dd: usize) -> &[u32] {
        &self.discrete[i * dd..(i + 1) * dd]
    }
}

/// The action of child `i` of a root result. It lives here, beside [`RootResult`], so that
/// both the collectors (`train::collect`) and the adversaries (`adversary`) use it without one
/// importing the other.
pub fn child_action(res: &RootResult, i: usize, space: &ActionSpace) -> Action {
    Action {
        continuous: res.child_continuous(i, space.continuous_dim()).to_vec(),
        discrete: res.child_discrete(i, space.discrete_dim()).to_vec(),
    }
}
