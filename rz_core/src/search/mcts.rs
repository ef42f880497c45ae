//! The batched sampled-MCTS loop: expand roots, then per simulation select one leaf per tree,
//! evaluate all leaves in one recurrent call, expand them and back the values up.

use super::gumbel::{self, GumbelScratch};
use super::tree::{Forest, UNEXPANDED};
use super::{Inference, Model, RootResult, RootRule, SearchConfig, SearchOptions, UnvisitedValue};
use crate::error::CoreError;
use crate::policy::{
    SampledChildren, dirichlet, log_proposal_ratios, mode_action, sample_children,
};
use crate::rng::CoreRng;
use crate::space::ActionSpace;

/// Reusable buffers of the search: one arena serves every call with the same or smaller shape
/// without allocating.
#[derive(Debug, Default)]
pub struct SearchArena {
    forest: Forest,
    /// Per tree: the current simulation's path, `B × (N + 2)` node indices.
    paths: Vec<u32>,
    path_len: Vec<usize>,
    batch_latent: Vec<f32>,
    batch_actions: Vec<f32>,
    inference: Inference,
    children: SampledChildren,
    noise: Vec<f32>,
    gumbel: GumbelScratch,
    /// `B × K`: ln π/β of each root child when this search corrects its target for the uniform
    /// root children ([`SearchConfig::root_uniform_correction`]); empty otherwise.
    root_log_ratio: Vec<f32>,
    /// Scratch of one root's ratios.
    ratios: Vec<f32>,
}

/// Runs one sampled MCTS per row of `obs` (`[batch, obs_dim]`) and writes one [`RootResult`]
/// per tree into `out`.
///
/// The model is called once for the roots (batch B) and once per simulation (batch B).
#[allow(clippy::too_many_arguments)]
pub fn search<M: Model + ?Sized>(
    model: &mut M,
    obs: &[f32],
    batch: usize,
    config: &SearchConfig,
    options: SearchOptions,
    rng: &mut CoreRng,
    arena: &mut SearchArena,
    out: &mut Vec<RootResult>,
) -> Result<(), CoreError> {
    search_anytime(
        model,
        obs,
        batch,
        config,
        options,
        rng,
        arena,
        out,
        &mut |_| false,
    )
    .map(|_| ())
}

/// [`search`] that can stop early: before each simulation after the first, `stop(done)` is
/// asked with the number of simulations done so far, and a `true` ends the search there (a
/// controller's deadline: the caller's clock, not the core's). The results are those of the
/// simulations done (at least one); returns how many that was.
#[allow(clippy::too_many_arguments)]
pub fn search_anytime<M: Model + ?Sized>(
    model: &mut M,
    obs: &[f32],
    batch: usize,
    config: &SearchConfig,
    options: SearchOptions,
    rng: &mut CoreRng,
    arena: &mut SearchArena,
    out: &mut Vec<RootResult>,
    stop: &mut dyn FnMut(u32) -> bool,
) -> Result<u32, CoreError> {
    config.validate_for(model.action_space())?;
    if batch == 0 {
        out.clear();
        return Ok(0);
    }
    let space = model.action_space().clone();
    let shape = Shape::new(model.latent_dim(), &space, config);
    arena.prepare(batch, &shape);
    model.initial(obs, batch, &mut arena.inference)?;
    check_inference(&arena.inference, batch, shape.latent, shape.pdim)?;
    out.resize_with(batch, RootResult::default);
    expand_roots(arena, &space, &shape, config, options, rng, out);
    let mut done = 0u32;
    while done < config.num_simulations {
        if done > 0 && stop(done) {
            break;
        }
        simulate(model, arena, &space, &shape, config, rng, batch)?;
        done += 1;
    }
    write_results(arena, &shape, config, out);
    Ok(done)
}

/// Sizes of one search call.
struct Shape {
    latent: usize,
    dc: usize,
    dd: usize,
    enc: usize,
    pdim: usize,
    k: usize,
    sims: usize,
    max_path: usize,
}

impl Shape {
    fn new(latent: usize, space: &ActionSpace, config: &SearchConfig) -> Self {
        let sims = config.num_simulations as usize;
        Self {
            latent,
            dc: space.continuous_dim(),
            dd: space.discrete_dim(),
            enc: space.encoding_dim(),
            pdim: space.policy_dim(),
            k: config.num_sampled_actions as usize,
            sims,
            max_path: sims + 2,
        }
    }
}

impl SearchArena {
    /// Resizes every buffer for `batch` trees of `s`.
    fn prepare(&mut self, batch: usize, s: &Shape) {
        let node_cap = 1 + s.k * (s.sims + 1);
        self.forest
            .reset(batch, node_cap, s.sims + 1, s.latent, s.dc, s.dd);
        self.paths.resize(batch * s.max_path, 0);
        self.path_len.resize(batch, 0);
        self.batch_latent.resize(batch * s.latent, 0.0);
        self.batch_actions.resize(batch * s.enc, 0.0);
    }
}

/// Expands every root from the initial inference (with root noise when exploring).
fn expand_roots(
    a: &mut SearchArena,
    space: &ActionSpace,
    s: &Shape,
    config: &SearchConfig,
    options: SearchOptions,
    rng: &mut CoreRng,
    out: &mut [RootResult],
) {
    let root_uniform = if options.add_exploration_noise {
        config.root_uniform_samples as usize
    } else {
        0
    };
    a.root_log_ratio.clear();
    for (b, res) in out.iter_mut().enumerate() {
        let root = a.forest.root(b);
        a.forest.store_latent(
            b,
            root,
            &a.inference.latent[b * s.latent..(b + 1) * s.latent],
        );
        let params = &a.inference.policy[b * s.pdim..(b + 1) * s.pdim];
        let draw = ChildDraw {
            uniform: root_uniform,
            mode_first: config.root_mode_child,
        };
        expand(
            &mut a.forest,
            space,
            config,
            draw,
            rng,
            &mut a.children,
            b,
            root,
            params,
        );
        a.forest.raw_value[root] = a.inference.value[b];
        if config.root_uniform_correction && root_uniform > 0 {
            log_proposal_ratios(space, params, &a.children, root_uniform, &mut a.ratios);
            a.root_log_ratio.extend_from_slice(&a.ratios);
        }
        let explore = options.add_exploration_noise;
        if config.root == RootRule::Gumbel {
            gumbel::set_root_noise(&mut a.forest, root, explore, &a.children.gumbel, rng);
        } else if explore && config.root_exploration_fraction > 0.0 {
            add_root_noise(&mut a.forest, config, rng, &mut a.noise, root);
        }
        res.predicted_value = a.inference.value[b];
    }
    if config.root == RootRule::Gumbel {
        // Every root has the same number of children (K, or min(K, n) for a discrete space).
        let m = (config.gumbel.considered as usize)
            .min(a.forest.num_children[a.forest.root(0)] as usize);
        gumbel::considered_visits(m, s.sims, &mut a.gumbel.sequence);
    }
}

/// One simulation in every tree: select a leaf each, evaluate all leaves in one recurrent
/// call, expand them and back their values up.
fn simulate<M: Model + ?Sized>(
    model: &mut M,
    a: &mut SearchArena,
    space: &ActionSpace,
    s: &Shape,
    config: &SearchConfig,
    rng: &mut CoreRng,
    batch: usize,
) -> Result<(), CoreError> {
    let (dc, dd, enc, lat) = (s.dc, s.dd, s.enc, s.latent);
    for b in 0..batch {
        let path = &mut a.paths[b * s.max_path..(b + 1) * s.max_path];
        let len = select_path(&a.forest, config, b, path, &mut a.gumbel);
        a.path_len[b] = len;
        let leaf = path[len - 1] as usize;
        let parent = path[len - 2] as usize;
        a.batch_latent[b * lat..(b + 1) * lat].copy_from_slice(a.forest.latent(parent));
        space.encode_into(
            &a.forest.act_c[leaf * dc..(leaf + 1) * dc],
            &a.forest.act_d[leaf * dd..(leaf + 1) * dd],
            &mut a.batch_actions[b * enc..(b + 1) * enc],
        );
    }
    model.recurrent(&a.batch_latent, &a.batch_actions, batch, &mut a.inference)?;
    check_inference(&a.inference, batch, lat, s.pdim)?;
    for b in 0..batch {
        let path = &a.paths[b * s.max_path..b * s.max_path + a.path_len[b]];
        let leaf = path[path.len() - 1] as usize;
        a.forest
            .store_latent(b, leaf, &a.inference.latent[b * lat..(b + 1) * lat]);
        a.forest.reward[leaf] = a.inference.reward[b];
        a.forest.raw_value[leaf] = a.inference.value[b];
        let params = &a.inference.policy[b * s.pdim..(b + 1) * s.pdim];
        expand(
            &mut a.forest,
            space,
            config,
            ChildDraw::POLICY,
            rng,
            &mut a.children,
            b,
            leaf,
            params,
        );
        backup(
            &mut a.forest,
            config.discount,
            b,
            path,
            a.inference.value[b],
        );
    }
    Ok(())
}

/// The root results: children, visits, visit policy and backed-up value.
fn write_results(a: &mut SearchArena, s: &Shape, config: &SearchConfig, out: &mut [RootResult]) {
    let (dc, dd, discount) = (s.dc, s.dd, config.discount);
    for (b, res) in out.iter_mut().enumerate() {
        let root = a.forest.root(b);
        let first = a.forest.first_child[root] as usize;
        let n = a.forest.num_children[root] as usize;
        res.num_children = n;
        res.continuous.clear();
        res.continuous
            .extend_from_slice(&a.forest.act_c[first * dc..(first + n) * dc]);
        res.discrete.clear();
        res.discrete
            .extend_from_slice(&a.forest.act_d[first * dd..(first + n) * dd]);
        res.visits.clear();
        res.visits
            .extend_from_slice(&a.forest.visits[first..first + n]);
        if config.root == RootRule::Gumbel {
            let chosen =
                gumbel::root_outcome(&a.forest, config, root, &mut a.gumbel, &mut res.policy);
            res.chosen = Some(chosen);
        } else {
            let total: u32 = res.visits.iter().sum();
            res.policy.clear();
            res.policy
                .extend(res.visits.iter().map(|&v| v as f32 / total.max(1) as f32));
            res.chosen = None;
        }
        if !a.root_log_ratio.is_empty() {
            reweight(&mut res.policy, &a.root_log_ratio[b * s.k..b * s.k + n]);
        }
        res.q.clear();
        res.q.extend((first..first + n).map(|c| {
            if a.forest.visits[c] > 0 {
                a.forest.reward[c] + discount * a.forest.q(c)
            } else {
                0.0
            }
        }));
        res.value = a.forest.q(root);
    }
}

fn check_inference(
    inf: &Inference,
    batch: usize,
    latent: usize,
    pdim: usize,
) -> Result<(), CoreError> {
    let checks = [
        ("model latent output", inf.latent.len(), batch * latent),
        ("model reward output", inf.reward.len(), batch),
        ("model value output", inf.value.len(), batch),
        ("model policy output", inf.policy.len(), batch * pdim),
    ];
    for (what, got, expected) in checks {
        if got != expected {
            return Err(CoreError::DimensionMismatch {
                what,
                expected,
                got,
            });
        }
    }
    Ok(())
}

/// How a node's K children are drawn: all from the policy at an inner node; at a root,
/// `uniform` of them from the action box ([`SearchConfig::root_uniform_samples`]) and the first
/// one replaced by the policy's mode ([`SearchConfig::root_mode_child`]).
#[derive(Clone, Copy)]
struct ChildDraw {
    uniform: usize,
    mode_first: bool,
}

impl ChildDraw {
    const POLICY: Self = Self {
        uniform: 0,
        mode_first: false,
    };
}

#[allow(clippy::too_many_arguments)]
fn expand(
    forest: &mut Forest,
    space: &ActionSpace,
    config: &SearchConfig,
    draw: ChildDraw,
    rng: &mut CoreRng,
    children: &mut SampledChildren,
    b: usize,
    node: usize,
    params: &[f32],
) {
    sample_children(
        space,
        params,
        config.num_sampled_actions as usize,
        draw.uniform,
        config.prior,
        rng,
        children,
    );
    if draw.mode_first && children.count > 0 {
        // The draws above are made as without the setting, so the random stream is unchanged.
        let (c, d) = mode_action(space, params);
        children.continuous[..c.len()].copy_from_slice(&c);
        children.discrete[..d.len()].copy_from_slice(&d);
    }
    let (dc, dd) = (forest.dc, forest.dd);
    let first = b * forest.node_cap + forest.used[b];
    forest.used[b] += children.count;
    forest.first_child[node] = first as u32;
    forest.num_children[node] = children.count as u32;
    for c in 0..children.count {
        let id = first + c;
        forest.prior[id] = children.prior[c];
        forest.act_c[id * dc..(id + 1) * dc]
            .copy_from_slice(&children.continuous[c * dc..(c + 1) * dc]);
        forest.act_d[id * dd..(id + 1) * dd]
            .copy_from_slice(&children.discrete[c * dd..(c + 1) * dd]);
    }
    if config.root == RootRule::Gumbel {
        gumbel::write_logits(forest, space, params, first, children.count);
    }
}

/// `policy` (a distribution) times exp(`log_ratio`), renormalised: the improved policy of a
/// mixture sample corrected by π/β ([`SearchConfig::root_uniform_correction`]). Shares of 0
/// stay 0; the largest ratio is factored out so that no exponential overflows.
///
/// # Shapes
/// `policy`, `log_ratio`: `[n]`.
fn reweight(policy: &mut [f32], log_ratio: &[f32]) {
    let top = (0..policy.len())
        .filter(|&i| policy[i] > 0.0)
        .map(|i| log_ratio[i])
        .fold(f32::NEG_INFINITY, f32::max);
    let mut total = 0.0f64;
    for (p, &l) in policy.iter_mut().zip(log_ratio) {
        *p *= (l - top).exp();
        total += f64::from(*p);
    }
    for p in policy.iter_mut() {
        *p = (f64::from(*p) / total) as f32;
    }
}

fn add_root_noise(
    forest: &mut Forest,
    config: &SearchConfig,
    rng: &mut CoreRng,
    noise: &mut Vec<f32>,
    root: usize,
) {
    let first = forest.first_child[root] as usize;
    let n = forest.num_children[root] as usize;
    noise.resize(n, 0.0);
    dirichlet(config.root_dirichlet_alpha, rng, noise);
    let f = config.root_exploration_fraction;
    for (c, eta) in noise.iter().enumerate() {
        let p = &mut forest.prior[first + c];
        *p = (1.0 - f) * *p + f * eta;
    }
}

/// Walks from tree `b`'s root by the root rule (pUCT, or Gumbel's) to the first unexpanded node; writes the path and
/// returns its length (≥ 2: the root is always expanded).
fn select_path(
    forest: &Forest,
    config: &SearchConfig,
    b: usize,
    path: &mut [u32],
    g: &mut GumbelScratch,
) -> usize {
    let root = forest.root(b);
    let mut node = root;
    let mut len = 0;
    loop {
        path[len] = node as u32;
        len += 1;
        if forest.first_child[node] == UNEXPANDED {
            return len;
        }
        node = match config.root {
            RootRule::Puct => select_child(forest, config, b, node),
            RootRule::Gumbel if node == root => gumbel::root_child(forest, config, node, g),
            RootRule::Gumbel => gumbel::interior_child(forest, config, node, g),
        };
    }
}

/// pUCT (MuZero): Q normalised by the tree's min-max bounds (unvisited children: see
/// [`UnvisitedValue`]) plus
/// P · sqrt(N) / (1 + n) · (c1 + ln((N + c2 + 1) / c2)). Ties go to the lower index.
fn select_child(forest: &Forest, config: &SearchConfig, b: usize, node: usize) -> usize {
    let first = forest.first_child[node] as usize;
    let n = forest.num_children[node] as usize;
    let parent_visits = forest.visits[node] as f32;
    let pb_c =
        ((parent_visits + config.pb_c_base + 1.0) / config.pb_c_base).ln() + config.pb_c_init;
    let explore = pb_c * parent_visits.sqrt();
    let unvisited = match config.unvisited_value {
        UnvisitedValue::Zero => 0.0,
        UnvisitedValue::ParentMean => {
            let (mut sum, mut count) = (0.0f32, 0u32);
            for c in first..first + n {
                if forest.visits[c] > 0 {
                    sum += forest.normalise(b, forest.reward[c] + config.discount * forest.q(c));
                    count += 1;
                }
            }
            if count > 0 { sum / count as f32 } else { 0.0 }
        }
    };
    let mut best = first;
    let mut best_score = f32::NEG_INFINITY;
    for c in first..first + n {
        let visits = forest.visits[c];
        let value_score = if visits > 0 {
            forest.normalise(b, forest.reward[c] + config.discount * forest.q(c))
        } else {
            unvisited
        };
        let score = value_score + forest.prior[c] * explore / (1.0 + visits as f32);
        if score > best_score {
            best_score = score;
            best = c;
        }
    }
    best
}

fn backup(forest: &mut Forest, discount: f32, b: usize, path: &[u32], leaf_value: f32) {
    let mut g = leaf_value;
    for &node in path.iter().rev() {
        let node = node as usize;
        forest.value_sum[node] += g;
        forest.visits[node] += 1;
        let q = forest.reward[node] + discount * forest.q(node);
        forest.update_bounds(b, q);
        g = forest.reward[node] + discount * g;
    }
}
