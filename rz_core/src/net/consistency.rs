//! SimSiam-style consistency heads: projector P1 and predictor P2, and the loss
//! −cos(P2(P1(online)), sg(P1(target))), the target branch stopped.
//!
//! Two objectives use them. RobustZero's L_ctr = −cos(P2(P1(h(õ))), sg(P1(h(o)))) over the batch
//! (SPEC section 2, paper Eq. 2; its heads are φ, [`super::RobustNet`]'s `ctr`): the clean branch
//! is the target. EfficientZero's temporal consistency (Ye et al. 2021; [`super::loss`]) between
//! the unrolled latent and h of the observation actually reached, with heads inside θ
//! ([`super::MuZeroNet`]'s temporal head).

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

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
    cosine_rows(a, t).mean().neg()
}

/// cos(a_b, t_b) per row.
///
/// # Shapes
/// `a, t: [B, D] -> [B]`
pub fn cosine_rows(a: Tensor<2>, t: Tensor<2>) -> Tensor<1> {
    let dot = (a.clone() * t.clone()).sum_dim(1);
    let na = a.square().sum_dim(1).sqrt();
    let nt = t.square().sum_dim(1).sqrt();
    (dot / (na * nt).add_scalar(1e-8)).squeeze_dim::<1>(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn leaf(v: [f32; 2], device: &Device) -> Tensor<2> {
        Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 2]), device).require_grad()
    }

    fn read(t: Option<Tensor<2>>) -> Option<Vec<f32>> {
        t.map(|t| t.into_data().try_into_vec::<f32>().expect("f32"))
    }

    #[test]
    fn negative_cosine_and_its_gradient_by_hand() {
        let d = Device::flex().autodiff();
        let (a, t) = (leaf([1.0, 0.0], &d), leaf([1.0, 1.0], &d));
        let l = negative_cosine(a.clone(), t.clone());
        let r = std::f32::consts::FRAC_1_SQRT_2;
        let v = l.clone().into_data().try_into_vec::<f32>().expect("f32");
        assert!((v[0] + r).abs() < 1e-6, "−cos 45° = −1/√2, got {}", v[0]);
        let g = l.backward();
        // ∂(−cos)/∂a = −(t/(|a||t|) − (a·t)·a/(|a|³|t|)) = (0, −1/√2): a turns towards t.
        let ga = read(a.grad(&g)).expect("a has a gradient");
        assert!(ga[0].abs() < 1e-6 && (ga[1] + r).abs() < 1e-6, "{ga:?}");
        // ∂(−cos)/∂t = (−1/(2√2), 1/(2√2)) when nothing stops it.
        let gt = read(t.grad(&g)).expect("t has a gradient");
        assert!(
            (gt[0] + 0.5 * r).abs() < 1e-6 && (gt[1] - 0.5 * r).abs() < 1e-6,
            "{gt:?}"
        );
    }

    #[test]
    fn the_clean_branch_is_the_stopped_target() {
        let d = Device::flex().autodiff();
        // Wide enough that no initialisation kills every unit.
        let ctr = crate::net::backend::seeded_module(&d, 2, || Consistency::new(2, 32, 32, &d));
        let (perturbed, clean) = (leaf([0.3, -0.8], &d), leaf([0.5, 0.1], &d));
        let g = ctr.loss(perturbed.clone(), clean.clone()).backward();
        let gp = read(perturbed.grad(&g)).expect("the perturbed branch is trained");
        assert!(gp.iter().any(|x| x.abs() > 1e-6), "{gp:?}");
        let gc = read(clean.grad(&g));
        assert!(
            gc.as_ref().is_none_or(|v| v.iter().all(|x| *x == 0.0)),
            "sg(P1(h(o))): no gradient reaches the clean latent, got {gc:?}"
        );
        // The loss is not symmetric: swapping the branches changes it (the predictor side).
        let value = |a: [f32; 2], b: [f32; 2]| {
            let l = ctr.loss(leaf(a, &d), leaf(b, &d));
            l.into_data().try_into_vec::<f32>().expect("f32")[0]
        };
        assert!((value([0.3, -0.8], [0.5, 0.1]) - value([0.5, 0.1], [0.3, -0.8])).abs() > 1e-4);
    }
}
