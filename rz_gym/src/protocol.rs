//! The worker's wire format (see `sim_bridge/rz_sim_bridge/vecworker.py`): a JSON handshake
//! line, then little-endian frames `u8 op, u32 len, payload` one way and `u8 status, u32 len,
//! payload` the other. Pure functions, so the framing is tested without a process.

use serde::Deserialize;

/// Protocol version both sides speak.
pub const PROTOCOL: u32 = 1;
/// Reset all sub-envs (payload `u64` seed).
pub const OP_RESET: u8 = 1;
/// Step all sub-envs.
pub const OP_STEP: u8 = 2;
/// Close and exit.
pub const OP_CLOSE: u8 = 3;
/// Time the vector env's own stepping (payload `u32` steps).
pub const OP_BENCH: u8 = 4;

/// The worker's first line.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct Hello {
    /// Protocol version.
    pub rz_vecworker: u32,
    /// Set when the worker refused the environment.
    #[serde(default)]
    pub error: Option<String>,
    /// The environment id.
    #[serde(default)]
    pub env_id: String,
    /// Sub-environments.
    #[serde(default)]
    pub num_envs: usize,
    /// Flattened observation length.
    #[serde(default)]
    pub obs_dim: usize,
    /// Observation lower bounds (`None`: unbounded).
    #[serde(default)]
    pub obs_low: Vec<Option<f64>>,
    /// Observation upper bounds (`None`: unbounded).
    #[serde(default)]
    pub obs_high: Vec<Option<f64>>,
    /// Lower bounds of the continuous action dimensions (flattened Box leaves).
    #[serde(default)]
    pub continuous_low: Vec<f64>,
    /// Upper bounds of the continuous action dimensions.
    #[serde(default)]
    pub continuous_high: Vec<f64>,
    /// Choices of each discrete action dimension (flattened discrete leaves).
    #[serde(default)]
    pub discrete_n: Vec<usize>,
    /// The registered time limit.
    #[serde(default)]
    pub max_episode_steps: Option<u32>,
    /// gymnasium's description of the observation space.
    #[serde(default)]
    pub observation_space: String,
    /// gymnasium's description of the action space.
    #[serde(default)]
    pub action_space: String,
    /// `async` or `sync`.
    #[serde(default)]
    pub vectorization: String,
}

/// One request frame.
pub fn request(op: u8, payload: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(5 + payload.len());
    v.push(op);
    v.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    v.extend_from_slice(payload);
    v
}

/// The STEP payload: `f32[n*c]` continuous (env units) then `u32[n*k]` discrete.
pub fn step_payload(continuous: &[f32], discrete: &[u32]) -> Vec<u8> {
    let mut v = Vec::with_capacity(4 * (continuous.len() + discrete.len()));
    for x in continuous {
        v.extend_from_slice(&x.to_le_bytes());
    }
    for x in discrete {
        v.extend_from_slice(&x.to_le_bytes());
    }
    v
}

/// A reply's (status, length) header.
pub fn reply_header(b: [u8; 5]) -> (u8, usize) {
    (b[0], u32::from_le_bytes([b[1], b[2], b[3], b[4]]) as usize)
}

/// Reads `n` little-endian f32 from `b` into `out`.
pub fn read_f32(b: &[u8], out: &mut Vec<f32>) {
    out.clear();
    out.extend(
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
    );
}

/// Reads little-endian f64 from `b`.
pub fn read_f64(b: &[u8], out: &mut Vec<f64>) {
    out.clear();
    out.extend(b.chunks_exact(8).map(|c| {
        let mut a = [0u8; 8];
        a.copy_from_slice(c);
        f64::from_le_bytes(a)
    }));
}

/// Byte length of a STEP reply for `n` envs with `d` observation floats.
pub fn step_reply_len(n: usize, d: usize) -> usize {
    4 * n * d + 8 * n + 3 * n + 4 * n * d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_little_endian_and_sized() {
        assert_eq!(request(OP_RESET, &7u64.to_le_bytes()), {
            let mut v = vec![1, 8, 0, 0, 0];
            v.extend_from_slice(&[7, 0, 0, 0, 0, 0, 0, 0]);
            v
        });
        let p = step_payload(&[1.0, -2.5], &[3]);
        assert_eq!(p.len(), 12);
        assert_eq!(&p[8..], &[3, 0, 0, 0]);
        let mut f = Vec::new();
        read_f32(&p[..8], &mut f);
        assert_eq!(f, vec![1.0, -2.5]);
        assert_eq!(reply_header([1, 2, 1, 0, 0]), (1, 258));
        assert_eq!(step_reply_len(2, 3), 24 + 16 + 6 + 24);
    }

    #[test]
    fn hello_reads_refusals_and_unbounded_limits() {
        let h: Hello = serde_json::from_str(
            r#"{"rz_vecworker": 1, "error": "image observations are not supported"}"#,
        )
        .expect("refusal");
        assert!(h.error.is_some());
        let h: Hello = serde_json::from_str(
            r#"{"rz_vecworker": 1, "env_id": "X", "num_envs": 2, "obs_dim": 2, "obs_low": [null, -1.0],
                "obs_high": [null, 1.0], "continuous_low": [], "continuous_high": [], "discrete_n": [2],
                "max_episode_steps": 500}"#,
        )
        .expect("hello");
        assert_eq!(h.obs_low, vec![None, Some(-1.0)]);
        assert_eq!(h.discrete_n, vec![2]);
    }
}
