//! Adversary folders: a learned observation attacker (PPO or DDPG actor, black-box), as
//! `rz_train adversary` writes it, `rz_train eval --attack ppo:DIR` and `rz_attacker` read it,
//! and a run that keeps training its worst-case attacker saves it (`checkpoint/adversary/`).
//!
//! An adversary folder holds:
//! - `adversary.json`: [`AdversaryMeta`] — algorithm, ε and its unit, the victim's path, env and
//!   observation size, the actor's hidden width, the normaliser state and every hyperparameter,
//! - `actor.bpk`: the actor weights (burnpack),
//! - and, from `rz_train adversary`, `metrics.jsonl` and `learning_curve.png` (not read here).

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::{StoreError, core, read_json, write_json};
use rz_core::adversary::{AdvAlgo, AdversaryConfig, LearnedAttacker, Mlp, RunningNorm};
use rz_core::env::EnvSpec;
use rz_core::perturb::{EpsUnit, Epsilon};

/// Format version of `adversary.json`.
pub const FORMAT: u32 = 1;

/// What `adversary.json` records.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdversaryMeta {
    /// Format version.
    pub format: u32,
    /// `ppo` or `ddpg`.
    pub algo: AdvAlgo,
    /// The budget it was trained with.
    pub eps: Epsilon,
    /// Units of ε (raw observations).
    pub eps_unit: EpsUnit,
    /// The victim run folder it was trained against.
    pub victim: String,
    /// The victim's environment steps when the adversary was trained.
    pub victim_env_steps: u64,
    /// The environment.
    pub env: EnvSpec,
    /// Observation size (= the actor's input and output width).
    pub obs_dim: usize,
    /// Actor hidden width.
    pub hidden: usize,
    /// Seed of the adversary's training.
    pub seed: u64,
    /// Environment steps it was trained for.
    pub env_steps: u64,
    /// Wall-clock seconds of the training.
    pub wall_s: f64,
    /// Victim return under this adversary in the last tenth of training (exploring policy).
    pub final_victim_return: Option<f64>,
    /// The observation normaliser.
    pub normalizer: RunningNorm,
    /// Hyperparameters.
    pub config: AdversaryConfig,
    /// The victim's run-time defense it was trained against, as resolved
    /// (`rz_core::defense::BallDefense::label`); absent: the undefended victim.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub victim_defense: Option<String>,
}

fn adv_err(path: &Path, reason: impl Into<String>) -> StoreError {
    StoreError::Adversary {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Writes `adversary.json` and `actor.bpk` into `dir` (created if needed).
pub fn save(
    dir: &Path,
    meta: &AdversaryMeta,
    attacker: &LearnedAttacker,
) -> Result<(), StoreError> {
    std::fs::create_dir_all(dir).map_err(crate::error::io(dir))?;
    let weights = dir.join("actor.bpk");
    attacker
        .actor()
        .clone()
        .save_file(&weights)
        .map_err(|e| adv_err(&weights, format!("writing weights: {e:?}")))?;
    write_json(&dir.join("adversary.json"), meta)
}

/// Saves the worst-case adversary a run keeps training against its agent (see
/// [`rz_core::train::refresh`]) into `dir`, in the adversary folder format, so that it can be
/// inspected, reused as an `--adversary`, and continued from on `--resume`. `run_dir` is
/// recorded as its victim. Does nothing for a run without such a refresh.
pub fn save_refreshed(
    dir: &Path,
    run_dir: &Path,
    trainer: &rz_core::train::Trainer,
) -> Result<(), StoreError> {
    let Some(r) = trainer.adversary_refresh() else {
        return Ok(());
    };
    let cfg = trainer.config();
    let attacker = r.attacker();
    let config = AdversaryConfig {
        ppo: r.ppo_config().clone(),
        ..AdversaryConfig::default()
    };
    let meta = AdversaryMeta {
        format: FORMAT,
        algo: AdvAlgo::Ppo,
        eps: Epsilon::new(cfg.robust.eps).map_err(core(dir))?,
        eps_unit: attacker.eps_unit(),
        victim: run_dir.display().to_string(),
        victim_env_steps: trainer.env_steps(),
        env: cfg.env.clone(),
        obs_dim: trainer.spec().obs_dim,
        hidden: config.hidden(AdvAlgo::Ppo),
        seed: cfg.seed,
        env_steps: r.adv_env_steps(),
        wall_s: r.wall_s(),
        final_victim_return: r.last_victim_return(),
        normalizer: attacker.normalizer().clone(),
        config,
        victim_defense: None,
    };
    save(dir, &meta, &attacker)
}

/// Reads `dir/adversary.json` and checks its format version (no fit check, no weights).
pub fn load_meta(dir: &Path) -> Result<AdversaryMeta, StoreError> {
    if !dir.is_dir() {
        return Err(adv_err(dir, "no such directory"));
    }
    let meta: AdversaryMeta = read_json(&dir.join("adversary.json"))?;
    if meta.format != FORMAT {
        return Err(adv_err(
            dir,
            format!("format {} (this build reads {FORMAT})", meta.format),
        ));
    }
    Ok(meta)
}

/// Loads the adversary in `dir` and checks it fits an agent for `env` with `obs_dim`
/// observations; the attacker plays with budget `eps` on the flex CPU device.
pub fn load(
    dir: &Path,
    env: &EnvSpec,
    obs_dim: usize,
    eps: Epsilon,
) -> Result<(AdversaryMeta, LearnedAttacker), StoreError> {
    let meta = load_meta(dir)?;
    if &meta.env != env || meta.obs_dim != obs_dim {
        return Err(adv_err(
            dir,
            format!(
                "trained for {} (obs size {}), but the agent is {} (obs size {obs_dim})",
                meta.env.name(),
                meta.obs_dim,
                env.name()
            ),
        ));
    }
    meta.normalizer
        .validate(obs_dim)
        .map_err(core(&dir.join("adversary.json")))?;
    let device = Device::flex();
    let weights = dir.join("actor.bpk");
    if !weights.is_file() {
        return Err(adv_err(&weights, "missing weights file"));
    }
    let actor = Mlp::new(obs_dim, meta.hidden, obs_dim, &device)
        .try_load_file(&weights)
        .map_err(|e| adv_err(&weights, format!("unreadable or mismatched weights: {e:?}")))?;
    let attacker = LearnedAttacker::new(meta.algo, actor, meta.normalizer.clone(), eps, device);
    Ok((meta, attacker))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rz_core::env::EnvKind;

    fn committed() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../results/attacks/smuzero_cartpole_seed0_eps0.2/adversary_ppo")
    }

    fn eps() -> Epsilon {
        Epsilon::new(0.2).expect("eps")
    }

    #[test]
    fn a_committed_adversary_loads_and_saves_in_the_same_layout() {
        let (meta, attacker) =
            load(&committed(), &EnvKind::Cartpole.into(), 4, eps()).expect("loads");
        assert_eq!(meta.format, FORMAT);
        assert_eq!(meta.algo, AdvAlgo::Ppo);
        assert_eq!(meta.obs_dim, 4);
        let out = std::env::temp_dir().join(format!("rz_store_adv_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        save(&out, &meta, &attacker).expect("saves");
        let a = std::fs::read(committed().join("actor.bpk")).expect("committed");
        let b = std::fs::read(out.join("actor.bpk")).expect("saved");
        assert!(a == b, "actor.bpk differs after a load/save round trip");
        // adversary.json: the same layout line by line (keys, order, indentation, final
        // newline); a number may differ in its last digit only, as serde_json's default float
        // parsing is not exactly round-trip (it never was: this is rz_train's old writer).
        let a = std::fs::read_to_string(committed().join("adversary.json")).expect("committed");
        let b = std::fs::read_to_string(out.join("adversary.json")).expect("saved");
        assert!(b.ends_with("}\n"));
        assert_eq!(a.lines().count(), b.lines().count());
        for (x, y) in a.lines().zip(b.lines()) {
            if x == y {
                continue;
            }
            let num = |l: &str| -> (String, f64) {
                let (head, v) = l.rsplit_once(' ').expect("a `key: value` line");
                let v = v.trim_end_matches(',').parse().expect("a number");
                (head.to_string(), v)
            };
            let ((hx, vx), (hy, vy)) = (num(x), num(y));
            assert_eq!(hx, hy);
            assert!((vx - vy).abs() <= 1e-14 * vx.abs(), "{x} vs {y}");
        }
        let (again, _) = load(&out, &EnvKind::Cartpole.into(), 4, eps()).expect("reloads");
        assert_eq!(again.normalizer, meta.normalizer);
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn mismatches_and_missing_parts_say_what_is_wrong() {
        let err = load(&committed(), &EnvKind::Pendulum.into(), 3, eps())
            .err()
            .expect("wrong env");
        let text = err.to_string();
        assert!(
            text.starts_with("adversary ") && text.contains("trained for cartpole"),
            "{text}"
        );
        assert_eq!(err.path(), committed());

        let err = load(
            Path::new("/nonexistent/adv"),
            &EnvKind::Cartpole.into(),
            4,
            eps(),
        )
        .err();
        let err = err.expect("missing");
        assert_eq!(
            err.to_string(),
            "adversary /nonexistent/adv: no such directory"
        );

        let dir = std::env::temp_dir().join(format!("rz_store_adv_bad_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let err = load(&dir, &EnvKind::Cartpole.into(), 4, eps())
            .err()
            .expect("no json");
        assert!(matches!(err, StoreError::Io { .. }), "{err}");
        assert_eq!(err.path(), dir.join("adversary.json"));
        let text = std::fs::read_to_string(committed().join("adversary.json")).expect("meta");
        std::fs::write(dir.join("adversary.json"), &text).expect("w");
        let err = load(&dir, &EnvKind::Cartpole.into(), 4, eps())
            .err()
            .expect("no weights");
        assert!(err.to_string().contains("missing weights file"), "{err}");
        std::fs::write(
            dir.join("adversary.json"),
            text.replace("\"format\": 1", "\"format\": 2"),
        )
        .expect("w");
        let err = load_meta(&dir).expect_err("format");
        assert!(
            err.to_string().contains("format 2 (this build reads 1)"),
            "{err}"
        );
        std::fs::write(dir.join("adversary.json"), "{\"format\": 1, \"colour\": 3}").expect("w");
        let err = load_meta(&dir).expect_err("unknown key");
        assert!(matches!(err, StoreError::Json { .. }), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
