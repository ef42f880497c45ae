//! Adapter from a (non-autodiff) [`MuZeroNet`] to the search's [`Model`] trait: vectors in,
//! one batched forward, one readback, vectors out.

use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor, TensorData};

use super::{MuZeroNet, NetSpec};
use crate::error::{CoreError, check_vector};
use crate::search::{Inference, Model};
use crate::space::ActionSpace;
use crate::support::inverse_transform;

/// A network ready for search: inference copy, device and the support centres.
pub struct BurnModel {
    net: MuZeroNet,
    spec: NetSpec,
    device: Device,
    value_centres: Tensor<2>,
    reward_centres: Tensor<2>,
    readback: Vec<f32>,
}

impl BurnModel {
    /// Wraps `net` (use `net.valid()` of a training network) built for `spec`.
    pub fn new(net: MuZeroNet, spec: NetSpec, device: Device) -> Self {
        let centres = |s: crate::support::Support| {
            let c = s.centres();
            let n = c.len();
            Tensor::<2>::from_data(TensorData::new(c, [n, 1]), &device)
        };
        let value_centres = centres(spec.config.value_support());
        let reward_centres = centres(spec.config.reward_support());
        Self {
            net,
            spec,
            device,
            value_centres,
            reward_centres,
            readback: Vec::new(),
        }
    }

    /// Replaces the weights (e.g. a fresh snapshot from the learner).
    pub fn set_net(&mut self, net: MuZeroNet) {
        self.net = net;
    }

    /// The network's spec.
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// The inference network.
    pub fn net(&self) -> &MuZeroNet {
        &self.net
    }

    fn matrix(&self, data: &[f32], rows: usize, cols: usize) -> Tensor<2> {
        Tensor::from_data(TensorData::new(data.to_vec(), [rows, cols]), &self.device)
    }

    /// Reads `[latent | policy | value_h | reward_h]` back in one transfer and splits it.
    fn finish(
        &mut self,
        latent: Tensor<2>,
        policy: Tensor<2>,
        value_logits: Tensor<2>,
        reward_logits: Option<Tensor<2>>,
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        let value_h = softmax(value_logits, 1).matmul(self.value_centres.clone());
        let reward_h = match reward_logits {
            Some(r) => softmax(r, 1).matmul(self.reward_centres.clone()),
            None => Tensor::zeros([batch, 1], &self.device),
        };
        let all = Tensor::cat(vec![latent, policy, value_h, reward_h], 1);
        self.readback = all
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| CoreError::Backend(format!("{e:?}")))?;
        let l = self.spec.config.latent_dim;
        let p = self.spec.action_space.policy_dim();
        let width = l + p + 2;
        out.latent.clear();
        out.policy.clear();
        out.value.clear();
        out.reward.clear();
        for row in self.readback.chunks_exact(width) {
            out.latent.extend_from_slice(&row[..l]);
            out.policy.extend_from_slice(&row[l..l + p]);
            out.value
                .push(inverse_transform(f64::from(row[l + p])) as f32);
            out.reward
                .push(inverse_transform(f64::from(row[l + p + 1])) as f32);
        }
        Ok(())
    }
}

impl Model for BurnModel {
    fn latent_dim(&self) -> usize {
        self.spec.config.latent_dim
    }

    fn action_space(&self) -> &ActionSpace {
        &self.spec.action_space
    }

    fn initial(&mut self, obs: &[f32], batch: usize, out: &mut Inference) -> Result<(), CoreError> {
        let o = self.spec.obs_dim;
        check_vector("observation batch", obs, batch * o)?;
        let latent = self.net.represent(self.matrix(obs, batch, o));
        let (policy, value) = self.net.predict(latent.clone());
        self.finish(latent, policy, value, None, batch, out)
    }

    fn recurrent(
        &mut self,
        latent: &[f32],
        actions: &[f32],
        batch: usize,
        out: &mut Inference,
    ) -> Result<(), CoreError> {
        let l = self.spec.config.latent_dim;
        let a = self.spec.action_space.encoding_dim();
        if latent.len() != batch * l || actions.len() != batch * a {
            return Err(CoreError::DimensionMismatch {
                what: "recurrent inference input",
                expected: batch * (l + a),
                got: latent.len() + actions.len(),
            });
        }
        let (next, reward) = self.net.dynamics(
            self.matrix(latent, batch, l),
            self.matrix(actions, batch, a),
        );
        let (policy, value) = self.net.predict(next.clone());
        self.finish(next, policy, value, Some(reward), batch, out)
    }
}
