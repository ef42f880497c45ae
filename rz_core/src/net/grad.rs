//! Global-norm gradient utilities (burn's clipping is per tensor): the l2 norm of all
//! gradients or parameters of a module, scaling every gradient in place, and a module's
//! parameter values by id (to compare two modules, e.g. before and after a step).

use std::collections::HashMap;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

use crate::error::CoreError;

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

/// Every float parameter of `module` read back as a flat vector, by id.
pub fn param_values<M: Module>(module: &M) -> Result<HashMap<ParamId, Vec<f32>>, CoreError> {
    struct Values(HashMap<ParamId, Vec<f32>>, Option<CoreError>);
    impl ModuleVisitor for Values {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            match param.val().into_data().try_into_vec::<f32>() {
                Ok(v) => {
                    self.0.insert(param.id, v);
                }
                Err(e) => self.1 = Some(CoreError::Backend(format!("{e:?}"))),
            }
        }
    }
    let mut v = Values(HashMap::new(), None);
    module.visit(&mut v);
    v.1.map_or(Ok(v.0), Err)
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
