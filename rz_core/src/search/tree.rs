//! Arena storage of B search trees: structure-of-arrays node fields, preallocated for the
//! largest tree a search can build, reused across calls (no per-node heap allocation).
//!
//! A node is created unexpanded (prior and incoming action only) when its parent is expanded;
//! it gets a latent slot, reward and children when a simulation first reaches it.

/// Marks a node that has no children yet.
pub(super) const UNEXPANDED: u32 = u32::MAX;

/// Node fields of all trees, tree `b` owning the index range `b * node_cap .. (b+1) * node_cap`.
#[derive(Debug, Default)]
pub(super) struct Forest {
    pub node_cap: usize,
    pub slot_cap: usize,
    pub latent_dim: usize,
    pub dc: usize,
    pub dd: usize,
    pub visits: Vec<u32>,
    pub value_sum: Vec<f32>,
    pub reward: Vec<f32>,
    pub prior: Vec<f32>,
    /// Gumbel root only: each node's prior logit (see `gumbel.rs`), written at expansion.
    pub logit: Vec<f32>,
    /// Gumbel root only: the Gumbel noise of each root child (0 when not exploring).
    pub gumbel: Vec<f32>,
    /// The network's value prediction at each expanded node (Gumbel's mixed value).
    pub raw_value: Vec<f32>,
    /// Index (global) of the first child, or [`UNEXPANDED`].
    pub first_child: Vec<u32>,
    pub num_children: Vec<u32>,
    /// Latent slot (global) of an expanded node.
    pub slot: Vec<u32>,
    /// Incoming action of each node: `dc` normalised values and `dd` indices.
    pub act_c: Vec<f32>,
    pub act_d: Vec<u32>,
    /// Latent states of expanded nodes, `slot × latent_dim`.
    pub latents: Vec<f32>,
    /// Per tree: nodes used, slots used, min and max of the backed-up Q values.
    pub used: Vec<usize>,
    pub slots_used: Vec<usize>,
    pub q_min: Vec<f32>,
    pub q_max: Vec<f32>,
}

impl Forest {
    /// Makes room for `trees` trees of `node_cap` nodes and `slot_cap` latents each and clears
    /// them. Allocates only when the shape grows.
    #[allow(clippy::too_many_arguments)]
    pub fn reset(
        &mut self,
        trees: usize,
        node_cap: usize,
        slot_cap: usize,
        latent_dim: usize,
        dc: usize,
        dd: usize,
    ) {
        self.node_cap = node_cap;
        self.slot_cap = slot_cap;
        self.latent_dim = latent_dim;
        self.dc = dc;
        self.dd = dd;
        let n = trees * node_cap;
        resize_fill(&mut self.visits, n, 0);
        resize_fill(&mut self.value_sum, n, 0.0);
        resize_fill(&mut self.reward, n, 0.0);
        resize_fill(&mut self.prior, n, 0.0);
        // Written at expansion before they are read: no fill needed.
        self.logit.resize(n, 0.0);
        self.gumbel.resize(n, 0.0);
        self.raw_value.resize(n, 0.0);
        resize_fill(&mut self.first_child, n, UNEXPANDED);
        resize_fill(&mut self.num_children, n, 0);
        resize_fill(&mut self.slot, n, UNEXPANDED);
        self.act_c.resize(n * dc, 0.0);
        self.act_d.resize(n * dd, 0);
        self.latents.resize(trees * slot_cap * latent_dim, 0.0);
        resize_fill(&mut self.used, trees, 1);
        resize_fill(&mut self.slots_used, trees, 0);
        resize_fill(&mut self.q_min, trees, f32::INFINITY);
        resize_fill(&mut self.q_max, trees, f32::NEG_INFINITY);
    }

    /// Global index of tree `b`'s root.
    pub fn root(&self, b: usize) -> usize {
        b * self.node_cap
    }

    /// Mean value of a node (0 if never visited).
    pub fn q(&self, node: usize) -> f32 {
        let n = self.visits[node];
        if n == 0 {
            0.0
        } else {
            self.value_sum[node] / n as f32
        }
    }

    /// Records a backed-up Q value in tree `b`'s min-max statistics.
    pub fn update_bounds(&mut self, b: usize, q: f32) {
        self.q_min[b] = self.q_min[b].min(q);
        self.q_max[b] = self.q_max[b].max(q);
    }

    /// Normalises `q` into [0, 1] with tree `b`'s bounds (unchanged until two distinct values
    /// have been seen, as in MuZero's MinMaxStats).
    pub fn normalise(&self, b: usize, q: f32) -> f32 {
        let (lo, hi) = (self.q_min[b], self.q_max[b]);
        if hi > lo { (q - lo) / (hi - lo) } else { q }
    }

    /// Stores `latent` in a fresh slot of tree `b` and assigns it to `node`.
    pub fn store_latent(&mut self, b: usize, node: usize, latent: &[f32]) {
        let slot = b * self.slot_cap + self.slots_used[b];
        self.slots_used[b] += 1;
        let l = self.latent_dim;
        self.latents[slot * l..(slot + 1) * l].copy_from_slice(latent);
        self.slot[node] = slot as u32;
    }

    /// The latent of an expanded node.
    pub fn latent(&self, node: usize) -> &[f32] {
        let s = self.slot[node] as usize;
        &self.latents[s * self.latent_dim..(s + 1) * self.latent_dim]
    }
}

fn resize_fill<T: Copy>(v: &mut Vec<T>, n: usize, value: T) {
    v.clear();
    v.resize(n, value);
}
