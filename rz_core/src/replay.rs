//! Replay of finished episodes and the construction of unrolled training batches with n-step
//! value targets (SPEC section 1: td_steps 5, discount 0.997, unroll 5).
//!
//! Positions past an episode's end are absorbing when it terminated (value and reward target 0,
//! policy masked) and masked out when it was truncated, except that the n-step target of a
//! truncated episode bootstraps from the value predicted for its final observation.

use rand::RngExt;
use std::collections::VecDeque;

use crate::error::{CoreError, check_vector};
use crate::rng::CoreRng;
use crate::space::ActionSpace;
use crate::support::Support;

/// One finished episode as collected.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    /// Observations the agent searched from (perturbed ones under attack), `T × obs_dim`.
    pub obs: Vec<f32>,
    /// The clean observations, `T × obs_dim`, when they differ from `obs` (robust training).
    pub clean_obs: Option<Vec<f32>>,
    /// Continuous part of each action taken, `T × dc`, normalised.
    pub act_c: Vec<f32>,
    /// Discrete part of each action taken, `T × dd`.
    pub act_d: Vec<u32>,
    /// Reward of each transition, `T`.
    pub rewards: Vec<f32>,
    /// Search root value at each step, `T`.
    pub root_values: Vec<f32>,
    /// Sampled root children per step: continuous parts `T × K × dc` (zero padded).
    pub child_c: Vec<f32>,
    /// Discrete parts `T × K × dd` (zero padded).
    pub child_d: Vec<u32>,
    /// Visit distribution over the children `T × K` (0 on padding).
    pub child_policy: Vec<f32>,
    /// The last transition entered a terminal state.
    pub terminated: bool,
    /// Value predicted for the observation after the last step (bootstrap when truncated).
    pub final_value: f32,
}

impl Episode {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the episode has no step.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Checks that every array has the length its step count and the given widths imply
    /// (observation width `obs_dim`, `k` sampled children, `dc` continuous and `dd` discrete
    /// action dimensions), e.g. for an episode read back from a checkpoint.
    ///
    /// # Shapes
    /// `obs`, `clean_obs`: `T × obs_dim`; `act_c`: `T × dc`; `act_d`: `T × dd`; `rewards`,
    /// `root_values`: `T`; `child_c`: `T × k × dc`; `child_d`: `T × k × dd`; `child_policy`:
    /// `T × k`.
    pub fn check_shapes(
        &self,
        obs_dim: usize,
        k: usize,
        dc: usize,
        dd: usize,
    ) -> Result<(), crate::CoreError> {
        let t = self.len();
        let clean = self.clean_obs.as_ref().map_or(t * obs_dim, Vec::len);
        let checks = [
            ("episode observations", self.obs.len(), t * obs_dim),
            ("episode clean observations", clean, t * obs_dim),
            ("episode continuous actions", self.act_c.len(), t * dc),
            ("episode discrete actions", self.act_d.len(), t * dd),
            ("episode root values", self.root_values.len(), t),
            (
                "episode sampled children (continuous)",
                self.child_c.len(),
                t * k * dc,
            ),
            (
                "episode sampled children (discrete)",
                self.child_d.len(),
                t * k * dd,
            ),
            (
                "episode visit distributions",
                self.child_policy.len(),
                t * k,
            ),
        ];
        for (what, got, expected) in checks {
            if got != expected {
                return Err(crate::CoreError::DimensionMismatch {
                    what,
                    expected,
                    got,
                });
            }
        }
        Ok(())
    }

    /// Undiscounted return.
    pub fn episode_return(&self) -> f64 {
        self.rewards.iter().map(|&r| f64::from(r)).sum()
    }

    /// The n-step value target at position `i` (0 ≤ i ≤ T), and whether it is trained.
    pub fn value_target(&self, i: usize, td_steps: usize, discount: f32) -> (f32, bool) {
        match self.value_target_parts(i, td_steps, discount) {
            None => (0.0, false),
            Some((z, None)) => (z, true),
            Some((z, Some((j, g)))) => (z + g * self.root_values[j], true),
        }
    }

    /// [`Self::value_target`] split at its bootstrap: the discounted rewards (plus a truncated
    /// episode's stored final value) and, when the target bootstraps from a stored position
    /// j = i + n < T, `(j, γ^n)`: the target is then z + γ^n·v_j with v_j any value of
    /// position j (the stored root value, or a network's). `None` when not trained.
    pub fn value_target_parts(
        &self,
        i: usize,
        td_steps: usize,
        discount: f32,
    ) -> Option<(f32, Option<(usize, f32)>)> {
        let t = self.len();
        if i >= t {
            return if self.terminated {
                Some((0.0, None))
            } else if i == t {
                Some((self.final_value, None))
            } else {
                None
            };
        }
        let end = i + td_steps;
        let mut z = 0.0f32;
        let mut g = 1.0f32;
        for j in i..end.min(t) {
            z += g * self.rewards[j];
            g *= discount;
        }
        if end < t {
            return Some((z, Some((end, g))));
        }
        if !self.terminated {
            z += g * self.final_value;
        }
        Some((z, None))
    }
}

/// Dimensions of a batch.
#[derive(Clone, Copy, Debug)]
pub struct BatchShape {
    /// Observation width.
    pub obs_dim: usize,
    /// Unroll steps U.
    pub unroll: usize,
    /// K, sampled children per step.
    pub k: usize,
    /// n of the n-step target.
    pub td_steps: usize,
    /// Discount γ.
    pub discount: f32,
    /// Whether rows carry the observations of the U positions after theirs
    /// ([`TrainBatch::next_obs`], for the temporal-consistency loss).
    pub next_obs: bool,
    /// Whether value targets that bootstrap from a stored position are left for a network
    /// to complete ([`TrainBatch::complete_bootstrap`], `value_bootstrap = "target-net"`)
    /// instead of read from the stored root values.
    pub net_bootstrap: bool,
}

/// A CPU training batch; layouts are documented per field (row-major).
#[derive(Clone, Debug, Default)]
pub struct TrainBatch {
    /// B.
    pub batch: usize,
    /// U.
    pub unroll: usize,
    /// K.
    pub k: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action encoding width.
    pub enc_dim: usize,
    /// Continuous action width.
    pub dc: usize,
    /// Discrete action width.
    pub dd: usize,
    /// Value bins.
    pub value_bins: usize,
    /// Reward bins.
    pub reward_bins: usize,
    /// `[B, obs_dim]` observations searched from.
    pub obs: Vec<f32>,
    /// `[B, obs_dim]` clean observations. A row whose episode stored none (no attacker with
    /// ε > 0 played in it) repeats its `obs` row; `clean_missing` counts those rows.
    pub clean_obs: Vec<f32>,
    /// Rows of `clean_obs` that repeat `obs` because their episode stored no clean
    /// observation.
    pub clean_missing: usize,
    /// `[B, U, enc_dim]` encoded actions.
    pub actions: Vec<f32>,
    /// `[B, U+1, value_bins]` two-hot value targets.
    pub value_target: Vec<f32>,
    /// `[B, U+1]`
    pub value_mask: Vec<f32>,
    /// `[B, U, reward_bins]` two-hot reward targets (reward of the transition into step k+1).
    pub reward_target: Vec<f32>,
    /// `[B, U]`
    pub reward_mask: Vec<f32>,
    /// `[B, U+1, K, dc]` atanh of the sampled children's continuous parts.
    pub policy_u: Vec<f32>,
    /// `[B, U+1, K, dd]` sampled children's discrete parts.
    pub policy_d: Vec<u32>,
    /// `[B, U+1, K]` visit distributions.
    pub policy_target: Vec<f32>,
    /// `[B, U+1]`
    pub policy_mask: Vec<f32>,
    /// Scalar value targets `[B, U+1]` (for logging).
    pub value_scalar: Vec<f32>,
    /// `[B, U, obs_dim]` the observations searched from at the U positions after each row's
    /// (zeros past the episode's last stored observation); empty unless
    /// [`BatchShape::next_obs`].
    pub next_obs: Vec<f32>,
    /// `[B, U]` 1 where `next_obs` holds an observation of the episode; empty unless
    /// [`BatchShape::next_obs`].
    pub next_obs_mask: Vec<f32>,
    /// `[B, obs_dim]` in [−1, 1]: where the smoothness regulariser's PGD starts in each row's
    /// box ([`crate::net::smooth`]); empty while it is off. Drawn by the learner's sampler.
    pub sa_start: Vec<f32>,
    /// Value-target slots of `[B, U+1]` whose bootstrap a network still has to supply, `[N]`
    /// (their `value_scalar` holds the rest of the target, their `value_target` is still
    /// zero); empty unless [`BatchShape::net_bootstrap`], and after
    /// [`TrainBatch::complete_bootstrap`].
    pub boot_slot: Vec<usize>,
    /// `[N]` γ^n of each pending bootstrap.
    pub boot_discount: Vec<f32>,
    /// `[N, obs_dim]` the stored observation each pending bootstrap is valued at.
    pub boot_obs: Vec<f32>,
}

impl TrainBatch {
    /// Whether bootstrap values are still pending (the batch cannot be trained on yet).
    pub fn bootstrap_pending(&self) -> bool {
        !self.boot_slot.is_empty()
    }

    /// Completes the pending value targets with `values[i]`, a network's value of
    /// `boot_obs` row i: z ← z + γ^n·v, encoded on `support`. Empties the pending lists.
    pub fn complete_bootstrap(
        &mut self,
        values: &[f32],
        support: Support,
    ) -> Result<(), CoreError> {
        check_vector("bootstrap values", values, self.boot_slot.len())?;
        let vb = self.value_bins;
        for ((&s, &g), &v) in self.boot_slot.iter().zip(&self.boot_discount).zip(values) {
            let z = self.value_scalar[s] + g * v;
            self.value_scalar[s] = z;
            support.encode_into(f64::from(z), &mut self.value_target[s * vb..(s + 1) * vb]);
        }
        self.boot_slot.clear();
        self.boot_discount.clear();
        self.boot_obs.clear();
        Ok(())
    }

    /// Rows `range` of the batch, every per-row field sliced (the learner splits one batch
    /// over threads with it). `clean_missing` is not known per row: a part carries 0, so
    /// only callers that never read it (the S-MuZero learner) split batches.
    pub fn rows(&self, range: std::ops::Range<usize>) -> TrainBatch {
        assert!(
            !self.bootstrap_pending(),
            "complete the bootstrap values before splitting a batch"
        );
        let (u, k) = (self.unroll, self.k);
        // An empty field (`next_obs` of a batch without them) stays empty.
        fn cut<T: Clone>(v: &[T], row: usize, r: &std::ops::Range<usize>) -> Vec<T> {
            if v.is_empty() {
                return Vec::new();
            }
            v[r.start * row..r.end * row].to_vec()
        }
        TrainBatch {
            batch: range.len(),
            obs: cut(&self.obs, self.obs_dim, &range),
            clean_obs: cut(&self.clean_obs, self.obs_dim, &range),
            clean_missing: 0,
            actions: cut(&self.actions, u * self.enc_dim, &range),
            value_target: cut(&self.value_target, (u + 1) * self.value_bins, &range),
            value_mask: cut(&self.value_mask, u + 1, &range),
            reward_target: cut(&self.reward_target, u * self.reward_bins, &range),
            reward_mask: cut(&self.reward_mask, u, &range),
            policy_u: cut(&self.policy_u, (u + 1) * k * self.dc, &range),
            policy_d: cut(&self.policy_d, (u + 1) * k * self.dd, &range),
            policy_target: cut(&self.policy_target, (u + 1) * k, &range),
            policy_mask: cut(&self.policy_mask, u + 1, &range),
            value_scalar: cut(&self.value_scalar, u + 1, &range),
            next_obs: cut(&self.next_obs, u * self.obs_dim, &range),
            next_obs_mask: cut(&self.next_obs_mask, u, &range),
            sa_start: cut(&self.sa_start, self.obs_dim, &range),
            boot_slot: Vec::new(),
            boot_discount: Vec::new(),
            boot_obs: Vec::new(),
            ..*self
        }
    }
}

/// A [`ReplayBuffer`]'s contents, for checkpoints: everything sampling depends on (the
/// sampling index is rebuilt from the episodes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplaySnapshot {
    /// The step bound.
    pub capacity: usize,
    /// Steps ever added.
    pub total_added: usize,
    /// The stored episodes, oldest first.
    pub episodes: Vec<Episode>,
}

/// A FIFO buffer of episodes bounded by a total number of steps.
#[derive(Debug, Default)]
pub struct ReplayBuffer {
    episodes: VecDeque<Episode>,
    steps: usize,
    capacity: usize,
    /// Cumulative step counts for sampling, rebuilt on change.
    cumulative: Vec<usize>,
    total_added: usize,
}

impl ReplayBuffer {
    /// A buffer holding at most `capacity` steps (oldest episodes evicted first).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            ..Self::default()
        }
    }

    /// Steps currently stored.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Episodes currently stored.
    pub fn episodes(&self) -> usize {
        self.episodes.len()
    }

    /// Steps ever added.
    pub fn total_added(&self) -> usize {
        self.total_added
    }

    /// The stored episode `i` (0 = oldest).
    pub fn episode(&self, i: usize) -> Option<&Episode> {
        self.episodes.get(i)
    }

    /// Mutable access to episode `i`, for Reanalyse: targets may change, lengths must not
    /// (sampling relies on them).
    pub fn episode_mut(&mut self, i: usize) -> Option<&mut Episode> {
        self.episodes.get_mut(i)
    }

    /// A copy of the contents (see [`ReplaySnapshot`]).
    pub fn snapshot(&self) -> ReplaySnapshot {
        ReplaySnapshot {
            capacity: self.capacity,
            total_added: self.total_added,
            episodes: self.episodes.iter().cloned().collect(),
        }
    }

    /// The buffer a [`ReplayBuffer::snapshot`] was taken of: it samples the same positions
    /// from the same random numbers.
    pub fn from_snapshot(s: ReplaySnapshot) -> Self {
        let mut buffer = Self {
            steps: s.episodes.iter().map(Episode::len).sum(),
            episodes: s.episodes.into(),
            capacity: s.capacity,
            total_added: s.total_added,
            cumulative: Vec::new(),
        };
        buffer.reindex();
        buffer
    }

    /// Adds a finished episode (empty ones are ignored).
    pub fn push(&mut self, ep: Episode) {
        if ep.is_empty() {
            return;
        }
        self.steps += ep.len();
        self.total_added += ep.len();
        self.episodes.push_back(ep);
        while self.steps > self.capacity && self.episodes.len() > 1 {
            if let Some(old) = self.episodes.pop_front() {
                self.steps -= old.len();
            }
        }
        self.reindex();
    }

    /// Rebuilds the cumulative step counts sampling searches.
    fn reindex(&mut self) {
        self.cumulative.clear();
        let mut acc = 0;
        for e in &self.episodes {
            acc += e.len();
            self.cumulative.push(acc);
        }
    }

    /// Samples `batch` positions uniformly over stored steps and builds the unrolled batch.
    /// Returns `None` while the buffer is empty.
    pub fn sample(
        &self,
        batch: usize,
        shape: BatchShape,
        space: &ActionSpace,
        value_support: Support,
        reward_support: Support,
        rng: &mut CoreRng,
    ) -> Option<TrainBatch> {
        if self.steps == 0 {
            return None;
        }
        let positions: Vec<(usize, usize)> = (0..batch)
            .map(|_| {
                let r = rng.random_range(0..self.steps);
                let e = self.cumulative.partition_point(|&c| c <= r);
                let start = if e == 0 { 0 } else { self.cumulative[e - 1] };
                (e, r - start)
            })
            .collect();
        Some(build_batch(
            &positions
                .iter()
                .map(|&(e, i)| (&self.episodes[e], i))
                .collect::<Vec<_>>(),
            shape,
            space,
            value_support,
            reward_support,
        ))
    }
}

/// Builds the unrolled batch for the given (episode, position) pairs.
pub fn build_batch(
    items: &[(&Episode, usize)],
    shape: BatchShape,
    space: &ActionSpace,
    value_support: Support,
    reward_support: Support,
) -> TrainBatch {
    let mut w = BatchWriter {
        b: TrainBatch::zeroed(
            items.len(),
            shape,
            space,
            value_support.bins(),
            reward_support.bins(),
        ),
        shape,
        space,
        value_support,
        reward_support,
        zeros_c: vec![0.0f32; space.continuous_dim()],
        zeros_d: vec![0u32; space.discrete_dim()],
    };
    for (row, &(ep, i)) in items.iter().enumerate() {
        w.row(row, ep, i);
    }
    w.b
}

impl TrainBatch {
    /// A batch of `n` rows for `shape` and `space` with `vb` value and `rb` reward bins: every
    /// target and mask zero, `obs` and `clean_obs` empty with room for `n` rows.
    fn zeroed(n: usize, shape: BatchShape, space: &ActionSpace, vb: usize, rb: usize) -> Self {
        let (u, k, o) = (shape.unroll, shape.k, shape.obs_dim);
        let (dc, dd, enc) = (
            space.continuous_dim(),
            space.discrete_dim(),
            space.encoding_dim(),
        );
        TrainBatch {
            batch: n,
            unroll: u,
            k,
            obs_dim: o,
            enc_dim: enc,
            dc,
            dd,
            value_bins: vb,
            reward_bins: rb,
            obs: Vec::with_capacity(n * o),
            clean_obs: Vec::with_capacity(n * o),
            actions: vec![0.0; n * u * enc],
            value_target: vec![0.0; n * (u + 1) * vb],
            value_mask: vec![0.0; n * (u + 1)],
            reward_target: vec![0.0; n * u * rb],
            reward_mask: vec![0.0; n * u],
            policy_u: vec![0.0; n * (u + 1) * k * dc],
            policy_d: vec![0; n * (u + 1) * k * dd],
            policy_target: vec![0.0; n * (u + 1) * k],
            policy_mask: vec![0.0; n * (u + 1)],
            value_scalar: vec![0.0; n * (u + 1)],
            next_obs: if shape.next_obs {
                vec![0.0; n * u * o]
            } else {
                Vec::new()
            },
            next_obs_mask: if shape.next_obs {
                vec![0.0; n * u]
            } else {
                Vec::new()
            },
            ..TrainBatch::default()
        }
    }
}

/// [`build_batch`]'s state: the batch being filled and what every row is encoded with.
struct BatchWriter<'a> {
    /// The batch, rows filled in order.
    b: TrainBatch,
    shape: BatchShape,
    space: &'a ActionSpace,
    value_support: Support,
    reward_support: Support,
    /// Continuous part of the action encoded past an episode's end, `[dc]`.
    zeros_c: Vec<f32>,
    /// Its discrete part, `[dd]`.
    zeros_d: Vec<u32>,
}

impl BatchWriter<'_> {
    /// Fills batch row `row` from position `i` of `ep`: its observations, then the targets of
    /// the U + 1 unrolled positions and the U actions and rewards between them.
    fn row(&mut self, row: usize, ep: &Episode, i: usize) {
        let (u, o) = (self.shape.unroll, self.shape.obs_dim);
        let b = &mut self.b;
        b.obs.extend_from_slice(&ep.obs[i * o..(i + 1) * o]);
        let clean = ep.clean_obs.as_ref().unwrap_or_else(|| {
            b.clean_missing += 1;
            &ep.obs
        });
        b.clean_obs.extend_from_slice(&clean[i * o..(i + 1) * o]);
        if self.shape.next_obs {
            self.next_observations(row, ep, i);
        }
        for step in 0..=u {
            let p = i + step;
            let s = row * (u + 1) + step;
            self.value(s, ep, p);
            if p < ep.len() {
                self.policy(s, ep, p);
            }
            if step < u {
                self.transition(row * u + step, ep, p);
            }
        }
    }

    /// The observations of positions i+1 ..= i+U of `ep` into row `row` of `next_obs`, masked
    /// past the last stored one (the observation after a final step is not stored).
    fn next_observations(&mut self, row: usize, ep: &Episode, i: usize) {
        let (u, o) = (self.shape.unroll, self.shape.obs_dim);
        let b = &mut self.b;
        for k in 0..u {
            let p = i + 1 + k;
            if p < ep.len() {
                let s = row * u + k;
                b.next_obs[s * o..(s + 1) * o].copy_from_slice(&ep.obs[p * o..(p + 1) * o]);
                b.next_obs_mask[s] = 1.0;
            }
        }
    }

    /// The n-step value target of position `p` of `ep` into slot `s` of `[B, U+1]`, when it
    /// is trained; with [`BatchShape::net_bootstrap`] a target that bootstraps from a stored
    /// position is left pending (its rewards in `value_scalar`, the position's observation in
    /// `boot_obs`).
    fn value(&mut self, s: usize, ep: &Episode, p: usize) {
        let (vb, o, b) = (self.b.value_bins, self.shape.obs_dim, &mut self.b);
        let Some((mut z, boot)) =
            ep.value_target_parts(p, self.shape.td_steps, self.shape.discount)
        else {
            return;
        };
        b.value_mask[s] = 1.0;
        match boot {
            Some((j, g)) if self.shape.net_bootstrap => {
                b.value_scalar[s] = z;
                b.boot_slot.push(s);
                b.boot_discount.push(g);
                b.boot_obs.extend_from_slice(&ep.obs[j * o..(j + 1) * o]);
                return;
            }
            Some((j, g)) => z += g * ep.root_values[j],
            None => {}
        }
        self.value_support
            .encode_into(f64::from(z), &mut b.value_target[s * vb..(s + 1) * vb]);
        b.value_scalar[s] = z;
    }

    /// The sampled children and visit distribution of step `p < T` of `ep` into slot `s` of
    /// `[B, U+1]`.
    ///
    /// # Shapes
    /// Reads `ep.child_c[p]`: `[K, dc]`, `ep.child_d[p]`: `[K, dd]`, `ep.child_policy[p]`:
    /// `[K]`; writes `policy_u[s]`: `[K, dc]` (atanh of the clamped children),
    /// `policy_d[s]`: `[K, dd]`, `policy_target[s]`: `[K]`.
    fn policy(&mut self, s: usize, ep: &Episode, p: usize) {
        let b = &mut self.b;
        let (k, dc, dd) = (b.k, b.dc, b.dd);
        b.policy_mask[s] = 1.0;
        b.policy_target[s * k..(s + 1) * k].copy_from_slice(&ep.child_policy[p * k..(p + 1) * k]);
        for c in 0..k {
            for d in 0..dc {
                let a = ep.child_c[(p * k + c) * dc + d]
                    .clamp(-crate::policy::ATANH_CLAMP, crate::policy::ATANH_CLAMP);
                b.policy_u[(s * k + c) * dc + d] = a.atanh();
            }
            b.policy_d[(s * k + c) * dd..(s * k + c + 1) * dd]
                .copy_from_slice(&ep.child_d[(p * k + c) * dd..(p * k + c + 1) * dd]);
        }
    }

    /// The action taken at position `p` of `ep` (zeros past its end) and the reward of that
    /// transition into slot `s2` of `[B, U]`: 0 and trained past a terminal end, masked past
    /// a truncated one.
    fn transition(&mut self, s2: usize, ep: &Episode, p: usize) {
        let b = &mut self.b;
        let (dc, dd, enc, rb) = (b.dc, b.dd, b.enc_dim, b.reward_bins);
        let t = ep.len();
        let (ac, ad) = if p < t {
            (
                &ep.act_c[p * dc..(p + 1) * dc],
                &ep.act_d[p * dd..(p + 1) * dd],
            )
        } else {
            (&self.zeros_c[..], &self.zeros_d[..])
        };
        self.space
            .encode_into(ac, ad, &mut b.actions[s2 * enc..(s2 + 1) * enc]);
        let rslot = &mut b.reward_target[s2 * rb..(s2 + 1) * rb];
        if p < t {
            self.reward_support
                .encode_into(f64::from(ep.rewards[p]), rslot);
            b.reward_mask[s2] = 1.0;
        } else if ep.terminated {
            self.reward_support.encode_into(0.0, rslot);
            b.reward_mask[s2] = 1.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(rewards: &[f32], values: &[f32], terminated: bool, final_value: f32) -> Episode {
        Episode {
            rewards: rewards.to_vec(),
            root_values: values.to_vec(),
            terminated,
            final_value,
            ..Episode::default()
        }
    }

    #[test]
    fn n_step_targets_by_hand() {
        // rewards 1..=6, values 10*i, γ = 0.5, n = 2.
        let ep = episode(
            &[1., 2., 3., 4., 5., 6.],
            &[0., 10., 20., 30., 40., 50.],
            true,
            99.0,
        );
        // z_0 = 1 + 0.5*2 + 0.25*v_2 = 1 + 1 + 5 = 7
        assert_eq!(ep.value_target(0, 2, 0.5), (7.0, true));
        // z_3 = 4 + 0.5*5 + 0.25*v_5 = 4 + 2.5 + 12.5 = 19
        assert_eq!(ep.value_target(3, 2, 0.5), (19.0, true));
        // z_4 = 5 + 0.5*6, terminal: no bootstrap
        assert_eq!(ep.value_target(4, 2, 0.5), (8.0, true));
        // z_5 = 6
        assert_eq!(ep.value_target(5, 2, 0.5), (6.0, true));
        // absorbing after termination
        assert_eq!(ep.value_target(6, 2, 0.5), (0.0, true));
        assert_eq!(ep.value_target(9, 2, 0.5), (0.0, true));
    }

    #[test]
    fn truncated_episodes_bootstrap_from_the_final_value() {
        let ep = episode(&[1., 2., 3.], &[0., 10., 20.], false, 8.0);
        // z_2 = 3 + 0.5 * 8
        assert_eq!(ep.value_target(2, 2, 0.5), (7.0, true));
        // z_1 = 2 + 0.5*3 + 0.25*8
        assert_eq!(ep.value_target(1, 2, 0.5), (5.5, true));
        assert_eq!(ep.value_target(3, 2, 0.5), (8.0, true));
        assert!(!ep.value_target(4, 2, 0.5).1);
    }

    #[test]
    fn buffer_evicts_oldest_and_samples_in_range() {
        let mut buf = ReplayBuffer::new(5);
        let mk = |t: usize| Episode {
            obs: vec![0.0; t],
            act_d: vec![0; t],
            rewards: vec![1.0; t],
            root_values: vec![0.0; t],
            child_d: vec![0; t],
            child_policy: vec![1.0; t],
            terminated: true,
            ..Episode::default()
        };
        buf.push(mk(3));
        buf.push(mk(3));
        assert_eq!(buf.steps(), 3, "the first episode was evicted");
        buf.push(mk(2));
        assert_eq!(buf.steps(), 5);
        let space = ActionSpace::discrete(2);
        let shape = BatchShape {
            obs_dim: 1,
            unroll: 2,
            k: 1,
            td_steps: 2,
            discount: 0.9,
            next_obs: false,
            net_bootstrap: false,
        };
        let mut rng = crate::rng::stream(0, 0, 0);
        let b = buf
            .sample(
                64,
                shape,
                &space,
                Support { range: 3 },
                Support { range: 2 },
                &mut rng,
            )
            .expect("non-empty");
        assert_eq!(b.obs.len(), 64);
        assert_eq!(b.actions.len(), 64 * 2 * 2);
        // every step-0 policy target is trained
        assert!((0..64).all(|r| b.policy_mask[r * 3] == 1.0));
    }

    #[test]
    fn clean_targets_row_by_row_with_the_missing_ones_counted() {
        let mk = |obs: f32, clean: Option<f32>| Episode {
            obs: vec![obs, obs],
            clean_obs: clean.map(|c| vec![c, c]),
            act_d: vec![0; 2],
            rewards: vec![1.0; 2],
            root_values: vec![0.0; 2],
            child_d: vec![0; 2],
            child_policy: vec![1.0; 2],
            terminated: true,
            ..Episode::default()
        };
        let (with, without) = (mk(0.5, Some(0.25)), mk(-1.0, None));
        let shape = BatchShape {
            obs_dim: 1,
            unroll: 1,
            k: 1,
            td_steps: 1,
            discount: 0.9,
            next_obs: true,
            net_bootstrap: false,
        };
        let b = build_batch(
            &[(&with, 0), (&without, 1), (&with, 1)],
            shape,
            &ActionSpace::discrete(2),
            Support { range: 1 },
            Support { range: 1 },
        );
        // One episode without clean observations no longer drops the others' targets.
        assert_eq!(b.obs, vec![0.5, -1.0, 0.5]);
        assert_eq!(b.clean_obs, vec![0.25, -1.0, 0.25]);
        assert_eq!(b.clean_missing, 1);
    }

    #[test]
    fn next_observations_by_hand_masked_past_the_last_stored_one() {
        // Observations 0.0, 0.1, 0.2 (one dimension); unroll 2.
        let ep = Episode {
            obs: vec![0.0, 0.1, 0.2],
            act_d: vec![0; 3],
            rewards: vec![1.0; 3],
            root_values: vec![0.0; 3],
            child_d: vec![0; 3],
            child_policy: vec![1.0; 3],
            terminated: true,
            ..Episode::default()
        };
        let mut shape = BatchShape {
            obs_dim: 1,
            unroll: 2,
            k: 1,
            td_steps: 1,
            discount: 0.9,
            next_obs: true,
            net_bootstrap: false,
        };
        let batch = |shape| {
            build_batch(
                &[(&ep, 0), (&ep, 1), (&ep, 2)],
                shape,
                &ActionSpace::discrete(2),
                Support { range: 1 },
                Support { range: 1 },
            )
        };
        let b = batch(shape);
        // Row 0: positions 1, 2; row 1: position 2, then none; row 2: none (the observation
        // after the final step is not stored).
        assert_eq!(b.next_obs, vec![0.1, 0.2, 0.2, 0.0, 0.0, 0.0]);
        assert_eq!(b.next_obs_mask, vec![1.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
        let part = b.rows(1..2);
        assert_eq!(
            (part.next_obs, part.next_obs_mask),
            (vec![0.2, 0.0], vec![1.0, 0.0])
        );
        shape.next_obs = false;
        let b = batch(shape);
        assert!(b.next_obs.is_empty() && b.next_obs_mask.is_empty());
    }

    #[test]
    fn network_bootstraps_left_pending_then_completed_by_hand() {
        // Five steps, observations 0.0 .. 0.4, rewards 1, stored root values 100 (the stale
        // search values a network bootstrap replaces); truncated with final value 7.
        let ep = Episode {
            obs: vec![0.0, 0.1, 0.2, 0.3, 0.4],
            act_d: vec![0; 5],
            rewards: vec![1.0; 5],
            root_values: vec![100.0; 5],
            child_d: vec![0; 5],
            child_policy: vec![1.0; 5],
            terminated: false,
            final_value: 7.0,
            ..Episode::default()
        };
        let shape = BatchShape {
            obs_dim: 1,
            unroll: 2,
            k: 1,
            td_steps: 2,
            discount: 0.5,
            next_obs: false,
            net_bootstrap: true,
        };
        let support = Support { range: 300 };
        let build = |shape| {
            build_batch(
                &[(&ep, 1)],
                shape,
                &ActionSpace::discrete(2),
                support,
                support,
            )
        };
        let mut b = build(shape);
        // Positions 1, 2 bootstrap from 3, 4 (γ² = 0.25); position 3 reaches the truncated
        // end: 1 + 0.5·1 + 0.25·7, complete at once.
        assert_eq!(b.boot_slot, vec![0, 1]);
        assert_eq!(b.boot_discount, vec![0.25, 0.25]);
        assert_eq!(b.boot_obs, vec![0.3, 0.4]);
        assert_eq!(b.value_scalar, vec![1.5, 1.5, 3.25]);
        assert!(b.bootstrap_pending());
        assert_eq!(
            &b.value_target[..2 * support.bins()],
            &vec![0.0; 2 * support.bins()][..]
        );
        assert!(
            b.complete_bootstrap(&[4.0], support).is_err(),
            "one value for two slots"
        );
        b.complete_bootstrap(&[4.0, -2.0], support)
            .expect("complete");
        assert_eq!(b.value_scalar, vec![2.5, 1.0, 3.25]);
        assert!(!b.bootstrap_pending() && b.boot_obs.is_empty());
        // Completed with the stored values, the batch is the search-bootstrap one exactly.
        let stored = build(BatchShape {
            net_bootstrap: false,
            ..shape
        });
        let mut same = build(shape);
        same.complete_bootstrap(&[100.0, 100.0], support)
            .expect("complete");
        assert_eq!(same.value_scalar, stored.value_scalar);
        assert_eq!(same.value_target, stored.value_target);
        assert_eq!(stored.value_scalar, vec![26.5, 26.5, 3.25]);
    }
}
