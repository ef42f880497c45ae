//! RobustZero's additions to the learner (SPEC section 2, paper Eq. 6–13), as pure settings and
//! scalar rules: the adaptive weight w1 from the worst-case consistency loss, the adaptive decay
//! w2 from gradient and parameter norms, their 0.1/0.9 smoothing, and the ablation switches.
//! The tensor side (projector, predictor, consistency loss) is in [`crate::net::consistency`],
//! the update in [`crate::train::robust_learner`].

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::config::DEFAULT_WEIGHT_DECAY;
use crate::env::{EnvKind, EnvSpec};
use crate::error::CoreError;
use crate::perturb::{EpsUnit, Epsilon};

/// The paper's ablations, each a switch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Ablation {
    /// /cl: no projector/predictor and no consistency term. With no L̃_ctr to derive it from,
    /// w1 is held at 1 (our choice; the paper does not say).
    Cl,
    /// /w1: w1 fixed to 1.
    W1,
    /// /w2: w2 fixed to `w2_fixed` (by default the baselines' decay, so the ablation differs
    /// from RobustZero only in w2 not adapting).
    W2,
    /// −D_RC: the worst-case buffer only.
    OnlyWc,
    /// −D_WC: the random-case buffer only.
    OnlyRc,
}

impl Ablation {
    /// Parses a CLI name (`cl`, `w1`, `w2`, `only-wc`, `only-rc`).
    pub fn parse(name: &str) -> Result<Self, CoreError> {
        match name {
            "cl" => Ok(Self::Cl),
            "w1" => Ok(Self::W1),
            "w2" => Ok(Self::W2),
            "only-wc" => Ok(Self::OnlyWc),
            "only-rc" => Ok(Self::OnlyRc),
            other => Err(CoreError::InvalidConfig {
                field: "ablation",
                value: other.to_string(),
                reason: "expected cl, w1, w2, only-wc or only-rc",
            }),
        }
    }
}

fn c3() -> f32 {
    0.5
}
fn lambda1() -> f32 {
    1.0
}
/// λ2 when a config file has none: the released configuration's 5e-6 (the paper's; configs
/// written before issue 28 all have the key). New runs get [`RobustConfig::for_env`]'s.
fn lambda2() -> f32 {
    PAPER_LAMBDA2
}
fn w2_max() -> f32 {
    2.0 * DEFAULT_WEIGHT_DECAY
}

fn w2_fixed() -> f32 {
    DEFAULT_WEIGHT_DECAY
}
fn two() -> f32 {
    2.0
}
fn proj() -> usize {
    128
}
fn pred() -> usize {
    64
}
fn eps() -> f64 {
    0.2
}
fn refresh_steps() -> u64 {
    10_240
}

/// λ2 of the released configuration for CartPole and Pendulum (and of the paper).
pub const PAPER_LAMBDA2: f32 = 5e-6;

/// RobustZero's settings (defaults: the released configuration, the paper's factor 2, and a λ2
/// that makes w2 a decay comparable with the baselines', see `lambda2`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustConfig {
    /// l_inf budget of both attackers during training (in `eps_unit`; default 0.2).
    #[serde(default = "eps")]
    pub eps: f64,
    /// Unit of `eps` (default `raw`). `std`: standard deviations of the run's own observation
    /// normaliser, frozen at each iteration (the collectors' attackers work on z = (o − μ)/σ,
    /// see [`crate::perturb::StdUnits`]); needs `obs_norm` on, and no adversary refresh.
    #[serde(default)]
    pub eps_unit: EpsUnit,
    /// c3, weight of the consistency loss in L̃ and L̂ (default 0.5).
    #[serde(default = "c3")]
    pub c3: f32,
    /// λ1 of Eq. 7 (default 1).
    #[serde(default = "lambda1")]
    pub lambda1: f32,
    /// λ2 of Eq. 10, w2 = λ2·‖∇θ L'‖₂/‖θ‖₂, which decays θ decoupled, ς·w2 per step (see
    /// [`crate::train::learner`]). Default per environment ([`Self::for_env`]): 2.0 for
    /// CartPole, 0.8 for Pendulum, chosen as [`DEFAULT_WEIGHT_DECAY`] / r̄ so that w2 averages
    /// about the baselines' w and the variants differ in w2 adapting, not in how much they
    /// decay. r̄ = ḡ/‖θ‖: ḡ the mean ‖∇θ L'‖ of the 50k-step RobustZero runs in
    /// `results/robust` (1.6 CartPole, 4.5 Pendulum), ‖θ‖ ≈ 35 the norm the baselines keep
    /// under that decay (3k-step runs). Adaptive, w2 is larger while gradients are large:
    /// ~3.5× w over the first hundred updates, ~1.3× after 600 (CartPole, 3k steps).
    /// The released 5e-6 ([`PAPER_LAMBDA2`]) gives w2 ≈ 6e-8 (CartPole) to 3e-7 (Pendulum),
    /// ~1e-10 of θ per step: set it to reproduce the paper's numbers, knowing that its decay
    /// term is then inert. Absent from a config file: 5e-6.
    #[serde(default = "lambda2")]
    pub lambda2: f32,
    /// The factor in front of Eq. 7's sigmoid (default 2, the paper's; the released code uses 1).
    #[serde(default = "two")]
    pub w1_scale: f32,
    /// What Eq. 7 reads for L̃_ctr (default 0: the paper's L̃_ctr itself). With SimSiam's
    /// L̃_ctr near −1 after a few hundred updates, the paper's w1 stays within 1% of 1 from
    /// then on (inert: the `w1` ablation in effect). N ≥ 2 is an option, not the paper:
    /// L̃_ctr is min-max normalised over the last N updates' values onto [−1, 1] before Eq. 7,
    /// so w1 follows how consistent the worst case is now relative to the recent past (see
    /// [`CtrWindow`]). The window is not saved in checkpoints: it refills after `--resume`.
    #[serde(default)]
    pub w1_ctr_window: usize,
    /// w2 under the `w2` ablation (default [`DEFAULT_WEIGHT_DECAY`], the baselines' decay
    /// coefficient, so RobustZero/w2 decays exactly as S-MuZero does; the paper's Pendulum
    /// value was 5e-6, ~1e-8 of θ per step here).
    #[serde(default = "w2_fixed")]
    pub w2_fixed: f32,
    /// Upper bound on the adaptive w2 (default 2 × [`DEFAULT_WEIGHT_DECAY`]; 0: unbounded, the
    /// paper). Not in the paper: w2 ∝ 1/‖θ‖ while the decay it drives shrinks ‖θ‖, a loop that
    /// runs away once the decay is effective. Unbounded, CartPole RobustZero (seeds 0 and 1,
    /// 50k steps) reached w2 ≈ 5, 1.5% of θ per update, ‖θ‖ fell from 40 to 7 and its natural
    /// return from 500 to 64 (`results/robust_protocols/README.md`). Bounded, RobustZero
    /// decays at most 2× as fast as the baselines and the variants still differ in w2 adapting.
    #[serde(default = "w2_max")]
    pub w2_max: f32,
    /// Output width of the projector P1 (default 128).
    #[serde(default = "proj")]
    pub projector_dim: usize,
    /// Hidden width of the predictor P2 (default 64).
    #[serde(default = "pred")]
    pub predictor_hidden: usize,
    /// An ablation, or none for full RobustZero.
    #[serde(default)]
    pub ablation: Option<Ablation>,
    /// Agent environment steps between refreshes of the worst-case attacker (default 0: the
    /// attacker given with `--adversary` stays fixed, as in the released code). When > 0 the
    /// attacker keeps training with PPO against the current agent, ATLA-style, starting from
    /// the given adversary's actor; see [`crate::train::refresh`].
    #[serde(default)]
    pub adversary_refresh_every: u64,
    /// PPO environment steps (against the current agent, greedy search) per refresh
    /// (default 10240, ten PPO rollouts of 16 × 64 steps).
    #[serde(default = "refresh_steps")]
    pub adversary_refresh_steps: u64,
    /// κ of the SA-style smoothness regulariser on the representation (default 0: off, and
    /// omitted from config files), for every algorithm: κ·mean (h(õ) − h(o))² at the worst õ
    /// of the ε-ball around each sampled observation (`eps` in `eps_unit`) that
    /// `sa_steps` PGD steps find ([`crate::net::smooth`]). Zhang et al.'s SA regulariser
    /// (NeurIPS 2020), on h instead of a policy.
    #[serde(default, skip_serializing_if = "crate::skip::is_default")]
    pub sa_weight: f32,
    /// PGD steps of the regulariser's inner maximisation (default 3), from a uniform start.
    #[serde(default = "sa_steps", skip_serializing_if = "is_sa_steps_default")]
    pub sa_steps: usize,
}

fn sa_steps() -> usize {
    3
}
fn is_sa_steps_default(x: &usize) -> bool {
    *x == sa_steps()
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self {
            eps: eps(),
            eps_unit: EpsUnit::Raw,
            c3: c3(),
            lambda1: lambda1(),
            lambda2: lambda2(),
            w1_scale: two(),
            w1_ctr_window: 0,
            w2_fixed: w2_fixed(),
            w2_max: w2_max(),
            projector_dim: proj(),
            predictor_hidden: pred(),
            ablation: None,
            adversary_refresh_every: 0,
            adversary_refresh_steps: refresh_steps(),
            sa_weight: 0.0,
            sa_steps: sa_steps(),
        }
    }
}

impl RobustConfig {
    /// Defaults for `env`: λ2 per task (see `lambda2`), the rest shared. A gymnasium
    /// environment takes Pendulum's λ2 (continuous control; not calibrated per robot yet).
    pub fn for_env(env: &EnvSpec) -> Self {
        let lambda2 = match env.native() {
            Some(EnvKind::Cartpole) => 2.0,
            Some(EnvKind::Pendulum) | None => 0.8,
        };
        Self {
            lambda2,
            ..Self::default()
        }
    }

    /// Rejects invalid values.
    pub fn validate(&self) -> Result<(), CoreError> {
        Epsilon::new(self.eps)?;
        for (field, v) in [
            ("robust.c3", self.c3),
            ("robust.lambda1", self.lambda1),
            ("robust.lambda2", self.lambda2),
            ("robust.w1_scale", self.w1_scale),
            ("robust.w2_fixed", self.w2_fixed),
            ("robust.w2_max", self.w2_max),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CoreError::InvalidConfig {
                    field,
                    value: v.to_string(),
                    reason: "must be finite and >= 0",
                });
            }
        }
        if self.w1_ctr_window == 1 {
            return Err(CoreError::InvalidConfig {
                field: "robust.w1_ctr_window",
                value: "1".into(),
                reason: "0 (the paper's L̃_ctr) or a window of >= 2 updates to normalise over",
            });
        }
        if !(self.sa_weight.is_finite() && self.sa_weight >= 0.0) {
            return Err(CoreError::InvalidConfig {
                field: "robust.sa_weight",
                value: self.sa_weight.to_string(),
                reason: "must be finite and >= 0",
            });
        }
        if self.sa_weight > 0.0 && (self.sa_steps == 0 || self.eps == 0.0) {
            return Err(CoreError::InvalidConfig {
                field: "robust.sa_weight",
                value: self.sa_weight.to_string(),
                reason: "the regulariser needs sa_steps >= 1 and eps > 0 (the ball it searches)",
            });
        }
        if self.adversary_refresh_every > 0 && self.adversary_refresh_steps == 0 {
            return Err(CoreError::InvalidConfig {
                field: "robust.adversary_refresh_steps",
                value: "0".into(),
                reason: "a refresh needs at least one PPO step (or set adversary_refresh_every to 0)",
            });
        }
        Ok(())
    }

    /// Whether the worst-case attacker keeps training against the agent.
    pub fn refreshes_adversary(&self) -> bool {
        self.adversary_refresh_every > 0
    }

    /// Whether the worst-case buffer D_WC is trained on.
    pub fn uses_wc(&self) -> bool {
        self.ablation != Some(Ablation::OnlyRc)
    }

    /// Whether the random-case buffer D_RC is trained on.
    pub fn uses_rc(&self) -> bool {
        self.ablation != Some(Ablation::OnlyWc)
    }

    /// Whether the consistency term (P1, P2) is part of the loss.
    pub fn uses_consistency(&self) -> bool {
        self.ablation != Some(Ablation::Cl)
    }
}

/// Eq. 7 before smoothing, w1 = 2·sg(1 / (1 + exp(λ1·(L̃_ctr + 1)))), with the factor 2 as
/// `scale`. For L̃_ctr ∈ [−1, 1] it lies in [scale/(1 + e^{2λ1}), scale/2]: at the paper's
/// scale 2, w1 ≤ 1, reaching 1 when L̃_ctr = −1.
pub fn w1_raw(l_ctr_wc: f32, lambda1: f32, scale: f32) -> f32 {
    scale / (1.0 + (lambda1 * (l_ctr_wc + 1.0)).exp())
}

/// Eq. 10 before smoothing: `λ2 ‖∇θ L'‖₂ / ‖θ‖₂` (0 when θ = 0).
pub fn w2_raw(grad_norm_theta: f32, param_norm_theta: f32, lambda2: f32) -> f32 {
    if param_norm_theta > 0.0 {
        lambda2 * grad_norm_theta / param_norm_theta
    } else {
        0.0
    }
}

/// Eq. 12 / 13: `0.1 · previous + 0.9 · new`.
pub fn smooth(previous: f32, new: f32) -> f32 {
    0.1 * previous + 0.9 * new
}

/// The last `w1_ctr_window` values of L̃_ctr, for the normalised-w1 option.
#[derive(Clone, Debug, Default)]
pub struct CtrWindow {
    recent: VecDeque<f32>,
}

impl CtrWindow {
    /// What Eq. 7 reads for this update's L̃_ctr `l`: `l` itself when `window` is 0 (the
    /// paper); otherwise `l` joins the last `window` values and is mapped onto [−1, 1] by
    /// their range, −1 + 2·(l − min)/(max − min): −1 (w1 = w1_scale/2) when this update is
    /// the most consistent of the window, 1 when it is the least. While the window's values
    /// are all equal (its first update) `l` itself.
    pub fn input(&mut self, window: usize, l: f32) -> f32 {
        if window == 0 {
            return l;
        }
        while self.recent.len() >= window {
            self.recent.pop_front();
        }
        self.recent.push_back(l);
        let (lo, hi) = self
            .recent
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        if hi > lo {
            -1.0 + 2.0 * (l - lo) / (hi - lo)
        } else {
            l
        }
    }
}

/// The adaptive weights' state across updates (Algorithm 2 starts both at 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveWeights {
    /// Current w1.
    pub w1: f32,
    /// Current w2.
    pub w2: f32,
}

impl AdaptiveWeights {
    /// Advances w1 from this update's worst-case consistency loss (Eq. 7 then Eq. 12), honouring
    /// the ablations; returns the w1 to use now.
    pub fn next_w1(&mut self, cfg: &RobustConfig, l_ctr_wc: Option<f32>) -> f32 {
        self.w1 = match (cfg.ablation, l_ctr_wc) {
            (Some(Ablation::W1 | Ablation::Cl), _) | (_, None) => 1.0,
            (_, Some(l)) => smooth(self.w1, w1_raw(l, cfg.lambda1, cfg.w1_scale)),
        };
        self.w1
    }

    /// Advances w2 from ‖∇θ L'‖ and ‖θ‖ (Eq. 10 then Eq. 13), bounded by `w2_max` when that is
    /// positive, honouring the `w2` ablation.
    pub fn next_w2(
        &mut self,
        cfg: &RobustConfig,
        grad_norm_theta: f32,
        param_norm_theta: f32,
    ) -> f32 {
        self.w2 = if cfg.ablation == Some(Ablation::W2) {
            cfg.w2_fixed
        } else {
            let w2 = smooth(
                self.w2,
                w2_raw(grad_norm_theta, param_norm_theta, cfg.lambda2),
            );
            if cfg.w2_max > 0.0 {
                w2.min(cfg.w2_max)
            } else {
                w2
            }
        };
        self.w2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound holds however small ‖θ‖ gets, and 0 lifts it (the paper's unbounded w2).
    #[test]
    fn w2_is_bounded_by_w2_max() {
        let mut cfg = RobustConfig {
            lambda2: 2.0,
            ..RobustConfig::default()
        };
        let mut w = AdaptiveWeights::default();
        for norm in [40.0, 10.0, 1.0, 0.1] {
            assert!(w.next_w2(&cfg, 3.0, norm) <= 0.2 + 1e-9, "‖θ‖ {norm}");
        }
        assert_eq!(w.w2, 0.2);
        cfg.w2_max = 0.0;
        let mut w = AdaptiveWeights::default();
        assert!((w.next_w2(&cfg, 3.0, 0.1) - 0.9 * 60.0).abs() < 1e-4);
    }

    #[test]
    fn w1_at_the_ends_of_the_consistency_range() {
        // L_ctr = −1 (perfect agreement): 2 · 1/(1 + e^0) = 1.
        assert!((w1_raw(-1.0, 1.0, 2.0) - 1.0).abs() < 1e-7);
        // L_ctr = 1: 2 / (1 + e^{2λ1}).
        for l1 in [0.5f32, 1.0, 3.0] {
            assert!((w1_raw(1.0, l1, 2.0) - 2.0 / (1.0 + (2.0 * l1).exp())).abs() < 1e-7);
        }
        // The released code's factor 1 halves it.
        assert!((w1_raw(-1.0, 1.0, 1.0) - 0.5).abs() < 1e-7);
    }

    #[test]
    fn smoothing_recurrences_start_from_zero() {
        let cfg = RobustConfig::default();
        let mut w = AdaptiveWeights::default();
        let a = w.next_w1(&cfg, Some(-1.0));
        assert!((a - 0.9).abs() < 1e-6, "0.1·0 + 0.9·1");
        let b = w.next_w1(&cfg, Some(-1.0));
        assert!((b - (0.1 * 0.9 + 0.9)).abs() < 1e-6);
        let w2a = w.next_w2(&cfg, 4.0, 2.0);
        assert!((w2a - 0.9 * 5e-6 * 2.0).abs() < 1e-12);
        let w2b = w.next_w2(&cfg, 4.0, 2.0);
        assert!((w2b - (0.1 * w2a + 0.9 * 1e-5)).abs() < 1e-12);
    }

    #[test]
    fn ablations_fix_the_weights() {
        let mut w = AdaptiveWeights::default();
        let cfg = RobustConfig {
            ablation: Some(Ablation::W1),
            ..RobustConfig::default()
        };
        assert_eq!(w.next_w1(&cfg, Some(0.3)), 1.0);
        let cfg = RobustConfig {
            ablation: Some(Ablation::W2),
            w2_fixed: 3e-6,
            ..RobustConfig::default()
        };
        assert_eq!(w.next_w2(&cfg, 100.0, 1.0), 3e-6);
        assert!(
            !RobustConfig {
                ablation: Some(Ablation::OnlyWc),
                ..RobustConfig::default()
            }
            .uses_rc()
        );
        assert!(
            !RobustConfig {
                ablation: Some(Ablation::OnlyRc),
                ..RobustConfig::default()
            }
            .uses_wc()
        );
        assert!(
            !RobustConfig {
                ablation: Some(Ablation::Cl),
                ..RobustConfig::default()
            }
            .uses_consistency()
        );
    }

    #[test]
    fn the_attacker_refresh_needs_a_worst_case_collector_and_ppo_steps() {
        use crate::config::{Algo, TrainConfig};
        let refreshing = |algo, ablation| {
            let mut cfg = TrainConfig::for_env(EnvKind::Cartpole, 0, 1000);
            cfg.algo = algo;
            cfg.robust.ablation = ablation;
            cfg.robust.adversary_refresh_every = 500;
            cfg.validate()
        };
        assert!(refreshing(Algo::SmuzeroWorst, None).is_ok());
        assert!(refreshing(Algo::Robustzero, None).is_ok());
        assert!(refreshing(Algo::Robustzero, Some(Ablation::OnlyWc)).is_ok());
        for (algo, ablation) in [
            (Algo::Smuzero, None),
            (Algo::SmuzeroRandom, None),
            (Algo::Robustzero, Some(Ablation::OnlyRc)),
        ] {
            let err = refreshing(algo, ablation).expect_err("no attacker to refresh");
            assert!(err.to_string().contains("adversary_refresh_every"), "{err}");
        }
        let cfg = RobustConfig {
            adversary_refresh_every: 500,
            adversary_refresh_steps: 0,
            ..RobustConfig::default()
        };
        assert!(cfg.validate().is_err());
        assert!(
            !RobustConfig::default().refreshes_adversary(),
            "off by default"
        );
    }

    #[test]
    fn the_ctr_window_maps_the_recent_range_onto_minus_one_to_one() {
        let mut w = CtrWindow::default();
        // Window 0 is the paper: L̃_ctr as it is.
        assert_eq!(w.input(0, -0.99), -0.99);
        // The first value of a window has no range: itself.
        assert_eq!(w.input(3, -0.99), -0.99);
        assert_eq!(
            w.input(3, -0.995),
            -1.0,
            "the most consistent of the window"
        );
        assert_eq!(w.input(3, -0.98), 1.0, "the least consistent");
        assert!(
            (w.input(3, -0.9875) - 0.0).abs() < 1e-4,
            "midway in [−0.995, −0.98]"
        );
        // A window of 3 now holds −0.98, −0.9875, −0.99: −0.995 has left it, so −0.99 is its
        // most consistent value.
        assert_eq!(w.input(3, -0.99), -1.0);
        // Through Eq. 7: the paper's w1 at L̃_ctr = −0.98 is ~0.99, the window's 2/(1+e²).
        assert!(w1_raw(-0.98, 1.0, 2.0) > 0.98);
        assert!((w1_raw(1.0, 1.0, 2.0) - 2.0 / (1.0 + 2f32.exp())).abs() < 1e-6);
        let cfg = RobustConfig {
            w1_ctr_window: 1,
            ..RobustConfig::default()
        };
        assert!(cfg.validate().is_err(), "a window of one has no range");
    }

    #[test]
    fn every_variant_decays_on_the_same_scale_by_default() {
        use crate::config::TrainConfig;
        for env in [EnvKind::Cartpole, EnvKind::Pendulum] {
            let cfg = TrainConfig::for_env(env, 0, 1000);
            assert_eq!(cfg.weight_decay, DEFAULT_WEIGHT_DECAY);
            assert_eq!(
                cfg.robust.w2_fixed, cfg.weight_decay,
                "/w2 decays like S-MuZero"
            );
            // λ2 = w / r̄: at the mean gradient norm of past runs over the ‖θ‖ ≈ 35 the
            // baselines keep, w2 is the baselines' w.
            let g_mean = match env {
                EnvKind::Cartpole => 1.6,
                EnvKind::Pendulum => 4.5,
            };
            let w2 = w2_raw(g_mean, 35.0, cfg.robust.lambda2);
            assert!(
                (0.5..=2.0).contains(&(w2 / cfg.weight_decay)),
                "{env:?}: w2 {w2} vs w {}",
                cfg.weight_decay
            );
        }
        assert_eq!(
            RobustConfig::default().lambda2,
            PAPER_LAMBDA2,
            "absent key: paper"
        );
    }

    #[test]
    fn w2_is_lambda2_times_the_norm_ratio() {
        assert!((w2_raw(3.0, 6.0, 1e-4) - 5e-5).abs() < 1e-12);
        assert_eq!(w2_raw(3.0, 0.0, 1e-4), 0.0);
    }
}
