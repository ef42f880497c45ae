//! Global-norm gradient utilities (burn's clipping is per tensor): the l2 norm of all
//! gradients or parameters of a module, and scaling every gradient in place.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

struct GradNorm<'a> {
    grads: &'a GradientsParams,
    sq: Vec<Tensor<1>>,
}

impl ModuleVisitor for GradNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.sq.push(g.square().sum());
        }
    }
}

struct ParamNorm {
    sq: Vec<Tensor<1>>,
}

impl ModuleVisitor for ParamNorm {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.sq.push(param.val().square().sum());
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

fn sum_sqrt(parts: Vec<Tensor<1>>) -> f32 {
    if parts.is_empty() {
        return 0.0;
    }
    Tensor::cat(parts, 0)
        .sum()
        .into_scalar::<f32>()
        .max(0.0)
        .sqrt()
}

/// ‖∇‖₂ over every float parameter of `module` that has a gradient in `grads`.
pub fn grad_norm<M: Module>(module: &M, grads: &GradientsParams) -> f32 {
    let mut v = GradNorm {
        grads,
        sq: Vec::new(),
    };
    module.visit(&mut v);
    sum_sqrt(v.sq)
}

/// ‖θ‖₂ over every float parameter of `module`.
pub fn param_norm<M: Module>(module: &M) -> f32 {
    let mut v = ParamNorm { sq: Vec::new() };
    module.visit(&mut v);
    sum_sqrt(v.sq)
}

/// Multiplies every gradient of `module`'s parameters by `factor`.
pub fn scale_grads<M: Module>(module: &M, grads: &mut GradientsParams, factor: f32) {
    let mut v = Scale { grads, factor };
    module.visit(&mut v);
}

/// Clips the global gradient norm to `max_norm` (no-op when `max_norm` ≤ 0); returns the norm
/// before clipping.
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f32) -> f32 {
    let norm = grad_norm(module, grads);
    if max_norm > 0.0 && norm > max_norm {
        scale_grads(module, grads, max_norm / (norm + 1e-6));
    }
    norm
}
