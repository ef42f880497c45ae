//! Config files: a JSON object merged key by key over the typed defaults of the chosen
//! environment, then deserialised with unknown keys rejected and validated; and the full
//! config saved as a run folder's `config.json` (see [`crate::checkpoint`]).

use serde_json::Value;
use std::path::Path;

use crate::error::{StoreError, core, io, json};
use rz_core::config::TrainConfig;

/// Recursively overlays `patch` onto `base` (objects merge, everything else replaces).
pub fn merge(base: &mut Value, patch: &Value) {
    match (base, patch) {
        (Value::Object(b), Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (slot, v) => *slot = v.clone(),
    }
}

/// `defaults` with the JSON object in `text` laid over it; `origin` names the source in errors.
pub fn overlay(
    defaults: &TrainConfig,
    text: &str,
    origin: &Path,
) -> Result<TrainConfig, StoreError> {
    let json_err = json(origin);
    let patch: Value = serde_json::from_str(text).map_err(&json_err)?;
    if !patch.is_object() {
        return Err(StoreError::Json {
            path: origin.to_path_buf(),
            message: "the config must be a JSON object".into(),
        });
    }
    let mut base = serde_json::to_value(defaults).map_err(&json_err)?;
    merge(&mut base, &patch);
    let cfg: TrainConfig = serde_json::from_value(base).map_err(&json_err)?;
    cfg.validate().map_err(core(origin))?;
    Ok(cfg)
}

/// Reads a config file and overlays it on `defaults`.
pub fn load_overlay(defaults: &TrainConfig, path: &Path) -> Result<TrainConfig, StoreError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    overlay(defaults, &text, path)
}

/// Reads a complete config (as saved beside a checkpoint), validated.
pub fn load_full(path: &Path) -> Result<TrainConfig, StoreError> {
    let cfg: TrainConfig = crate::error::read_json(path)?;
    cfg.validate().map_err(core(path))?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rz_core::config::{ReanalyseTargets, ValueBootstrap};
    use rz_core::env::EnvKind;

    fn defaults() -> TrainConfig {
        TrainConfig::for_env(EnvKind::Cartpole, 0, 1000)
    }

    #[test]
    fn overlay_changes_only_named_fields() {
        let cfg = overlay(
            &defaults(),
            r#"{"batch_size": 32, "search": {"num_simulations": 8}}"#,
            Path::new("x"),
        )
        .expect("valid");
        assert_eq!(cfg.batch_size, 32);
        assert_eq!(cfg.search.num_simulations, 8);
        assert_eq!(cfg.search.num_sampled_actions, 2, "nested defaults kept");
        assert_eq!(cfg.learning_rate, 3e-3);
    }

    #[test]
    fn unknown_keys_are_rejected_at_every_level() {
        for text in [
            r#"{"bach_size": 32}"#,
            r#"{"search": {"num_simulation": 8}}"#,
            r#"{"net": {"latent": 3}}"#,
        ] {
            let err = overlay(&defaults(), text, Path::new("cfg.json")).expect_err("unknown key");
            assert!(err.to_string().contains("unknown field"), "{err}");
            assert_eq!(err.path(), Path::new("cfg.json"));
        }
    }

    #[test]
    fn configs_from_before_the_newer_keys_read_as_they_were_trained() {
        // The committed CartPole checkpoint's config.json predates `flush_denormals` and
        // `search.root_uniform_samples`: it must load with both off, while new runs get the
        // current defaults.
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/cartpole_smuzero/config.json");
        let text = std::fs::read_to_string(&path).expect("committed checkpoint config");
        assert!(!text.contains("flush_denormals") && !text.contains("root_uniform_samples"));
        let old = load_full(&path).expect("loads");
        assert!(!old.flush_denormals);
        assert_eq!(old.search.root_uniform_samples, 0);
        assert!(defaults().flush_denormals);
        assert_eq!(defaults().search.root_uniform_samples, 0);
    }

    #[test]
    fn a_former_default_pendulum_config_keeps_its_recipe() {
        // Pendulum's defaults changed on 2026-12-16 (200 simulations, value Reanalyse, uniform
        // root children); a config written before then (the former default's seed 0 run) must
        // load as it was trained, and the new defaults must validate (5 uniform of K = 20).
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../results/core/pendulum_search/sims50_seed0_config.json");
        let old = load_full(&path).expect("loads");
        assert_eq!(old.search.num_simulations, 50);
        assert_eq!(old.search.root_uniform_samples, 0);
        assert_eq!(old.reanalyse_steps_per_iteration, 0);
        assert_eq!(old.reanalyse_targets, ReanalyseTargets::All);
        assert!(!old.flush_denormals);
        let new = TrainConfig::for_env(EnvKind::Pendulum, 0, 1000);
        new.validate().expect("Pendulum defaults validate");
        assert_eq!(new.search.num_simulations, 200);
        assert_eq!(new.search.root_uniform_samples, 5);
        assert_eq!(new.reanalyse_steps_per_iteration, 256);
        assert_eq!(new.reanalyse_targets, ReanalyseTargets::Values);
    }

    #[test]
    fn a_former_default_hopper_config_keeps_the_search_bootstrap() {
        // The gymnasium default became the target network's bootstrap (issue 27); a Hopper
        // run's config.json from before predates the key and was trained with the stored
        // search values, which it must still say, while new gymnasium runs get the target
        // network.
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../results/robots/smuzero_Hopper-v5_gumbel_seed0_config.json");
        let text = std::fs::read_to_string(&path).expect("committed checkpoint config");
        assert!(!text.contains("value_bootstrap"));
        let old = load_full(&path).expect("loads");
        assert_eq!(old.value_bootstrap, ValueBootstrap::Search);
        let new = TrainConfig::for_spec(old.env.clone(), 0, 1000);
        assert_eq!(new.value_bootstrap, ValueBootstrap::TargetNet);
        assert_eq!(new.target_net_interval, 100);
        assert_eq!(defaults().value_bootstrap, ValueBootstrap::Search);
    }

    #[test]
    fn bad_values_are_rejected() {
        let err =
            overlay(&defaults(), r#"{"num_envs": 0}"#, Path::new("c")).expect_err("zero envs");
        assert!(err.to_string().contains("num_envs"));
        assert!(matches!(err, StoreError::Core { ref path, .. } if path == Path::new("c")));
        assert!(overlay(&defaults(), r#"{"env_steps": -5}"#, Path::new("c")).is_err());
        assert!(overlay(&defaults(), "[1, 2]", Path::new("c")).is_err());
    }

    #[test]
    fn a_missing_or_broken_file_names_itself() {
        let missing = Path::new("/nonexistent/rz_store/config.json");
        let err = load_full(missing).expect_err("missing");
        assert!(matches!(err, StoreError::Io { .. }), "{err}");
        assert!(
            err.to_string()
                .starts_with("/nonexistent/rz_store/config.json: "),
            "{err}"
        );
        let err = load_overlay(&defaults(), missing).expect_err("missing");
        assert_eq!(err.path(), missing);
    }
}
