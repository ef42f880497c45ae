//! RobustZero's self-supervised consistency (SimSiam style): projector P1 and predictor P2
//! (parameters φ) and L_ctr = −cos(P2(P1(h(õ))), sg(P1(h(o)))), averaged over the batch
//! (SPEC section 2, paper Eq. 2). The clean branch is the target: no gradient flows through it.

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

use super::MuZeroNet;

/// P1 and P2.
#[derive(Module, Debug)]
pub struct Consistency {
    proj_hidden: Linear,
    proj_norm: LayerNorm,
    proj_out: Linear,
    pred_hidden: Linear,
    pred_out: Linear,
}

impl Consistency {
    /// A fresh projector (latent → `proj_dim`) and predictor (`proj_dim` → hidden → `proj_dim`).
    pub fn new(latent_dim: usize, proj_dim: usize, pred_hidden: usize, device: &Device) -> Self {
        Self {
            proj_hidden: LinearConfig::new(latent_dim, proj_dim).init(device),
            proj_norm: LayerNormConfig::new(proj_dim).init(device),
            proj_out: LinearConfig::new(proj_dim, proj_dim).init(device),
            pred_hidden: LinearConfig::new(proj_dim, pred_hidden).init(device),
            pred_out: LinearConfig::new(pred_hidden, proj_dim).init(device),
        }
    }

    /// P1.
    ///
    /// # Shapes
    /// `[B, latent_dim] -> [B, proj_dim]`
    pub fn project(&self, latent: Tensor<2>) -> Tensor<2> {
        self.proj_out.forward(relu(
            self.proj_norm.forward(self.proj_hidden.forward(latent)),
        ))
    }

    /// P2.
    ///
    /// # Shapes
    /// `[B, proj_dim] -> [B, proj_dim]`
    pub fn predict(&self, z: Tensor<2>) -> Tensor<2> {
        self.pred_out.forward(relu(self.pred_hidden.forward(z)))
    }

    /// L_ctr for the perturbed and clean root latents; the clean branch is detached.
    ///
    /// # Shapes
    /// `perturbed, clean: [B, latent_dim] -> [1]`, in [−1, 1]
    pub fn loss(&self, perturbed: Tensor<2>, clean: Tensor<2>) -> Tensor<1> {
        let target = self.project(clean).detach();
        negative_cosine(self.predict(self.project(perturbed)), target)
    }
}

/// −mean_b cos(a_b, t_b).
///
/// # Shapes
/// `a, t: [B, D] -> [1]`
pub fn negative_cosine(a: Tensor<2>, t: Tensor<2>) -> Tensor<1> {
    let dot = (a.clone() * t.clone()).sum_dim(1);
    let na = a.square().sum_dim(1).sqrt();
    let nt = t.square().sum_dim(1).sqrt();
    (dot / (na * nt).add_scalar(1e-8)).mean().neg()
}

/// θ (the MuZero networks) and φ (P1, P2) in one module, so one optimiser steps both.
#[derive(Module, Debug)]
pub struct RobustNet {
    /// θ.
    pub mu: MuZeroNet,
    /// φ.
    pub ctr: Consistency,
}
