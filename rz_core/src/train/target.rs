//! The value target network of `value_bootstrap = "target-net"` ([`crate::config::ValueBootstrap`]):
//! an inference copy of θ, refreshed every `target_net_interval` updates, that values the
//! bootstrap observations of every sampled batch (DQN's target network; EfficientZero and
//! LightZero bootstrap their value targets from one). Both learners own one.
//!
//! The stored root values a `search` bootstrap reads came from the network that searched the
//! position, at collection or at the last Reanalyse. On a 100k-step buffer most of them are
//! tens of thousands of updates old, so the n-step targets lag the network, and values over a
//! long horizon (Hopper's γ = 0.997 spans ~300 steps) propagate only as fast as the data is
//! replaced. A target network lags by at most `target_net_interval` updates, for the price of
//! one batched initial inference per update (N ≤ B·(U+1) rows, no search).

use burn::module::Module;
use burn::tensor::Device;

use crate::error::CoreError;
use crate::net::infer::BurnModel;
use crate::net::{MuZeroNet, NetSpec};
use crate::norm::ObsScale;
use crate::replay::TrainBatch;
use crate::search::{Inference, Model};

/// The target network and when it was copied.
pub struct TargetNet {
    model: BurnModel,
    /// The learner's update count when θ was last copied in.
    copied_at: u64,
    out: Inference,
}

impl TargetNet {
    /// A target holding `theta` (an inference copy, `net.valid()`), copied at update `updates`.
    /// `device` is the learner's (autodiff) device; the target runs on its inner device.
    pub fn new(theta: MuZeroNet, spec: NetSpec, device: &Device, updates: u64) -> Self {
        Self {
            model: BurnModel::new(theta, spec, device.clone().without_autodiff()),
            copied_at: updates,
            out: Inference::default(),
        }
    }

    /// A saved target put back (`net` an inference copy of θ as it was at update `copied_at`),
    /// reading observations through `theta`'s normaliser as a fresh copy would.
    pub fn restored(
        mut net: MuZeroNet,
        theta: &MuZeroNet,
        spec: NetSpec,
        device: &Device,
        copied_at: u64,
    ) -> Self {
        net.set_obs_scale(theta.obs_scale().cloned());
        Self::new(net, spec, device, copied_at)
    }

    /// The update count of the last copy.
    pub fn copied_at(&self) -> u64 {
        self.copied_at
    }

    /// The target's weights (an inference copy of θ as it was at [`Self::copied_at`]), for
    /// checkpoints: a resumed run that made its target afresh from the current θ would
    /// bootstrap from other values until the next refresh.
    pub fn net(&self) -> &MuZeroNet {
        self.model.net()
    }

    /// Copies θ in (from `theta()`, an inference copy) when `interval` updates have passed
    /// since the last copy; `updates` is the learner's count before its next update.
    pub fn refresh(&mut self, updates: u64, interval: u64, theta: impl FnOnce() -> MuZeroNet) {
        if updates >= self.copied_at + interval.max(1) {
            self.model.set_net(theta());
            self.copied_at = updates;
        }
    }

    /// Sets the observation normaliser the target reads through (the learner's changes each
    /// iteration; the target follows at once, so both read observations the same way).
    pub fn set_obs_scale(&mut self, scale: Option<ObsScale>) {
        let mut net = self.model.net().clone();
        net.set_obs_scale(scale);
        self.model.set_net(net);
    }

    /// Completes `batch`'s pending bootstraps with the target's values of their observations
    /// (nothing to do when none is pending).
    ///
    /// # Shapes
    /// Reads `batch.boot_obs`: `[N, obs_dim]`; writes N value targets of `[B, U+1]`.
    pub fn bootstrap(&mut self, batch: &mut TrainBatch) -> Result<(), CoreError> {
        let n = batch.boot_slot.len();
        if n == 0 {
            return Ok(());
        }
        self.model.initial(&batch.boot_obs, n, &mut self.out)?;
        let support = self.model.spec().config.value_support();
        batch.complete_bootstrap(&self.out.value, support)
    }
}

/// What both learners do with a sampled batch before their update: with bootstraps pending,
/// creates the target from θ on first use (`slot` empty: a fresh learner, or one resumed from
/// a checkpoint that saved none),
/// refreshes it when `interval` updates have passed, and completes the batch. `theta` is the
/// training network, `updates` the learner's count before this update.
pub fn complete_bootstrap(
    slot: &mut Option<TargetNet>,
    theta: &MuZeroNet,
    spec: &NetSpec,
    device: &Device,
    (updates, interval): (u64, u64),
    batch: &mut TrainBatch,
) -> Result<(), CoreError> {
    if !batch.bootstrap_pending() {
        return Ok(());
    }
    let target =
        slot.get_or_insert_with(|| TargetNet::new(theta.valid(), spec.clone(), device, updates));
    target.refresh(updates, interval, || theta.valid());
    target.bootstrap(batch)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::{BatchShape, Episode, build_batch};
    use crate::space::ActionSpace;

    fn spec() -> NetSpec {
        NetSpec::tiny(2, 5)
    }

    /// Three steps, rewards 1, stored root values 50 (none of them a network's), terminated.
    fn episode() -> Episode {
        Episode {
            obs: vec![0.5, -0.5, 1.0, 0.2, -0.7, 0.9],
            act_d: vec![0, 1, 0],
            rewards: vec![1.0; 3],
            root_values: vec![50.0; 3],
            child_d: vec![0, 1, 0, 1, 0, 1],
            child_policy: vec![0.5; 6],
            terminated: true,
            ..Episode::default()
        }
    }

    fn pending_batch() -> TrainBatch {
        let shape = BatchShape {
            obs_dim: 2,
            unroll: 1,
            k: 2,
            td_steps: 1,
            discount: 0.9,
            next_obs: false,
            net_bootstrap: true,
        };
        let s = spec().config;
        let ep = episode();
        let space = ActionSpace::discrete(2);
        build_batch(
            &[(&ep, 0)],
            shape,
            &space,
            s.value_support(),
            s.reward_support(),
        )
    }

    /// `net`'s values of observations 1 and 2 of [`episode`], computed on their own.
    fn values_of(net: &MuZeroNet) -> Vec<f32> {
        let mut model = BurnModel::new(net.valid(), spec(), Device::flex());
        let mut out = Inference::default();
        model
            .initial(&episode().obs[2..6], 2, &mut out)
            .expect("inference");
        out.value
    }

    #[test]
    fn targets_are_the_target_nets_values_and_follow_theta_every_interval() {
        let device = Device::flex().autodiff();
        let s = spec();
        let net = |seed| {
            crate::net::backend::seeded_module(&device, seed, || MuZeroNet::new(&s, &device))
        };
        let (a, b) = (net(1), net(2));
        let (va, vb) = (values_of(&a), values_of(&b));
        assert!(
            (va[0] - vb[0]).abs() > 1e-4,
            "two initialisations, two values"
        );
        let mut slot = None;
        let mut batch = pending_batch();
        complete_bootstrap(&mut slot, &a, &s, &device, (7, 100), &mut batch).expect("complete");
        // Positions 0 and 1 bootstrap from 1 and 2: z = 1 + 0.9·v, never the stored 50.
        let want = |v: &[f32]| vec![1.0 + 0.9 * v[0], 1.0 + 0.9 * v[1]];
        assert_eq!(batch.value_scalar, want(&va));
        assert!(!batch.bootstrap_pending());
        assert_eq!(slot.as_ref().map(TargetNet::copied_at), Some(7));
        // 99 updates later θ (now b) is not copied yet; at 100 it is.
        let mut batch = pending_batch();
        complete_bootstrap(&mut slot, &b, &s, &device, (106, 100), &mut batch).expect("complete");
        assert_eq!(batch.value_scalar, want(&va));
        let mut batch = pending_batch();
        complete_bootstrap(&mut slot, &b, &s, &device, (107, 100), &mut batch).expect("complete");
        assert_eq!(batch.value_scalar, want(&vb));
        assert_eq!(slot.as_ref().map(TargetNet::copied_at), Some(107));
    }
}
