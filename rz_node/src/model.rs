//! Where the agent's network comes from: a trained run folder (`config.json` + `checkpoint/`,
//! as `rz_train` writes it, read with [`rz_store::checkpoint`]) or `untrained:OBS:ACT` for
//! benchmarks and tests, where `ACT` is `+`-separated parts, each `N` (a box of N dims in
//! [-1, 1]) or `dN` (one Discrete(N) dimension), at most one box and any number of discrete
//! parts: `untrained:11:3` is Hopper-sized, `untrained:4:d2` CartPole-sized and
//! `untrained:107:8+d2+d2` the IEEE-34 hybrid space (8 continuous regulators/batteries, 2
//! two-level capacitors).

use std::path::Path;

use rz_core::net::infer::BurnModel;
use rz_core::net::{MuZeroNet, NetConfig, NetSpec};
use rz_core::search::SearchConfig;
use rz_core::space::{ActionSpace, Bound};

use crate::error::NodeError;

/// A loaded network and the search settings it was trained with.
pub struct Loaded {
    /// Ready for search.
    pub model: BurnModel,
    /// The checkpoint's search configuration (defaults for `untrained:`).
    pub search: SearchConfig,
}

/// Parses `untrained:OBS:ACT` into a spec with the default network sizes.
pub fn untrained_spec(s: &str) -> Result<NetSpec, NodeError> {
    let bad = |why: &str| NodeError::Param(format!("checkpoint {s:?}: {why}"));
    let rest = s
        .strip_prefix("untrained:")
        .ok_or_else(|| bad("expected untrained:OBS:ACT"))?;
    let (obs, act) = rest
        .split_once(':')
        .ok_or_else(|| bad("expected untrained:OBS:ACT"))?;
    let obs_dim: usize = obs.parse().map_err(|_| bad("OBS is not an integer"))?;
    let mut continuous = Vec::new();
    let mut discrete = Vec::new();
    for part in act.split('+') {
        if let Some(n) = part.strip_prefix('d') {
            let n: usize = n.parse().map_err(|_| bad("dN: N is not an integer"))?;
            if n < 2 {
                return Err(bad("Discrete needs N >= 2"));
            }
            discrete.push(n);
        } else {
            let n: usize = part.parse().map_err(|_| bad("ACT part is not N or dN"))?;
            if !continuous.is_empty() {
                return Err(bad("at most one box part"));
            }
            continuous = vec![
                Bound {
                    low: -1.0,
                    high: 1.0
                };
                n
            ];
        }
    }
    let action_space = ActionSpace {
        continuous,
        discrete,
    };
    if obs_dim == 0 || action_space.policy_dim() == 0 {
        return Err(bad("dimensions must be positive"));
    }
    Ok(NetSpec {
        config: NetConfig::default(),
        obs_dim,
        action_space,
    })
}

/// Whether the run folder `checkpoint` was trained with subnormals flushed to zero
/// (`flush_denormals` in its config.json), so that a binary can put itself in that float mode
/// before it starts (loading does not: see [`rz_store::checkpoint`]). False for `untrained:`
/// and for a folder whose config cannot be read ([`load`] reports that one).
pub fn wants_flush_denormals(checkpoint: &str) -> bool {
    !checkpoint.starts_with("untrained:")
        && rz_store::checkpoint::load_run_config(Path::new(checkpoint))
            .is_ok_and(|cfg| cfg.flush_denormals)
}

/// Loads `checkpoint` (a run folder or `untrained:...`) on the flex CPU device. The calling
/// thread's float mode is left as it is (see [`wants_flush_denormals`]).
pub fn load(checkpoint: &str) -> Result<Loaded, NodeError> {
    let device = burn::tensor::Device::flex();
    if checkpoint.starts_with("untrained:") {
        let spec = untrained_spec(checkpoint)?;
        let net = MuZeroNet::new(&spec, &device);
        return Ok(Loaded {
            model: BurnModel::new(net, spec, device),
            search: SearchConfig::default(),
        });
    }
    let agent = rz_store::checkpoint::load_agent(Path::new(checkpoint), &device)
        .map_err(|e| NodeError::Checkpoint(e.to_string()))?;
    let search = agent.config.search.clone();
    Ok(Loaded {
        model: BurnModel::new(agent.net, agent.state.spec, device),
        search,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_untrained_specs() {
        let h = untrained_spec("untrained:11:3").expect("hopper");
        assert_eq!(h.obs_dim, 11);
        assert_eq!(h.action_space.continuous_dim(), 3);
        let c = untrained_spec("untrained:4:d2").expect("cartpole");
        assert_eq!(c.action_space.discrete, vec![2]);
        let ieee = untrained_spec("untrained:107:8+d2+d2").expect("ieee34");
        assert_eq!(ieee.action_space.continuous_dim(), 8);
        assert_eq!(ieee.action_space.discrete, vec![2, 2]);
        for bad in [
            "untrained:4:3+2",
            "untrained:4:d2+",
            "untrained:",
            "untrained:4",
            "untrained:x:3",
            "untrained:4:d1",
            "untrained:0:2",
            "foo",
        ] {
            assert!(untrained_spec(bad).is_err(), "{bad}");
        }
    }
}
