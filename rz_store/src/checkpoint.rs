//! Run folders. A run directory holds:
//! - `config.json`: the full typed [`TrainConfig`] (evaluation rebuilds everything from it),
//! - `worst_case.json`: the `--adversary` a run that collects a worst-case buffer was started
//!   with ([`WorstCase`]; `--resume` reuses it, and it names the run's seen attacker),
//! - `checkpoint/model.bpk`: the network weights (burnpack),
//! - `checkpoint/consistency.bpk`: RobustZero's projector/predictor (robustzero runs),
//! - `checkpoint/optimizer.bpk`: Adam's state (for `--resume`),
//! - `checkpoint/target.bpk`: the value target network of a `value_bootstrap = "target-net"`
//!   run once it has one (for `--resume`; [`CheckpointState::target_copied_at`] says when it
//!   was copied from θ),
//! - `checkpoint/state.json`: counters and the network spec ([`CheckpointState`]),
//! - `checkpoint/obs_norm.json`: the observation normaliser's statistics, in a run that
//!   normalises (`obs_norm`); [`load_agent`] puts its frozen map into the network,
//! - `checkpoint/trainer_state.bin`: everything else a resumed run needs to continue exactly —
//!   replay buffers, random streams, the collectors' episodes in progress, the Reanalyse
//!   cursor, the refreshing adversary's PPO learner ([`crate::trainer_state`]),
//! - `checkpoint/adversary/`: the worst-case attacker of a run that keeps training it, in the
//!   adversary folder format ([`crate::adversary`]),
//! - `checkpoint/manifest.json`: the size and CRC-32 of every other file ([`crate::manifest`]).
//!
//! A checkpoint is written to `checkpoint.tmp/` and committed by renames, the previous one
//! kept as `checkpoint.old/` until the new one is in place; loading takes `checkpoint/` when it
//! matches its manifest, else `checkpoint.old/` ([`crate::manifest::locate`]; [`Agent`] says
//! which and why). So a run killed at any point, even while saving, keeps a checkpoint.
//! Checkpoints written before `trainer_state.bin` and `manifest.json` existed still load.
//!
//! Loading does not touch the calling thread's float mode: the loaded [`Agent::config`] says
//! whether the run flushed subnormals to zero (`flush_denormals`); the binary decides.

use burn::module::Module;
use burn::tensor::{Bytes, Device};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use crate::error::{StoreError, core, io, read_json, write_json};
use crate::manifest::{Located, TMP, commit, locate, write_manifest};
use rz_core::config::TrainConfig;
use rz_core::net::consistency::Consistency;
use rz_core::net::{MuZeroNet, NetSpec};
use rz_core::norm::RunningNorm;
use rz_core::robust::AdaptiveWeights;
use rz_core::train::{Trainer, TrainerSnapshot};

/// Format version of `state.json`.
pub const FORMAT: u32 = 1;

/// The trainer state's file name inside a checkpoint folder.
pub const TRAINER_STATE: &str = "trainer_state.bin";
/// The observation normaliser's statistics (count, mean and variance per dimension), in a
/// checkpoint of a run that normalises.
pub const OBS_NORM: &str = "obs_norm.json";
/// The value target network's weights inside a checkpoint folder (`target-net` runs).
pub const TARGET: &str = "target.bpk";

/// Counters and shapes saved with the weights (`checkpoint/state.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointState {
    /// Format version.
    pub format: u32,
    /// Environment steps collected when saved.
    pub env_steps: u64,
    /// Learner updates taken when saved.
    pub updates: u64,
    /// The network's shapes.
    pub spec: NetSpec,
    /// RobustZero's adaptive weights when saved (absent for S-MuZero runs).
    #[serde(default)]
    pub weights: Option<AdaptiveWeights>,
    /// Worst-case attacker refreshes made (runs that refresh it; the schedule resumes from it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adversary_refreshes: Option<u64>,
    /// Length in bytes of the run's `metrics.jsonl` when saved: a resumed run drops what was
    /// written after it (lines the resumed run writes again).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics_bytes: Option<u64>,
    /// The update count at which the saved value target network (`target.bpk`) was copied
    /// from θ; absent when there is none (a `search` bootstrap, no update yet, or a checkpoint
    /// written before targets were saved: the resumed run then makes it afresh from θ).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_copied_at: Option<u64>,
}

/// A loaded agent.
pub struct Agent {
    /// The run's configuration.
    pub config: TrainConfig,
    /// Counters and spec.
    pub state: CheckpointState,
    /// The weights, on the device given to [`load_agent`], reading observations through the
    /// saved normaliser when the run had one.
    pub net: MuZeroNet,
    /// The observation normaliser's statistics (`obs_norm.json`), when the run normalises.
    pub obs_norm: Option<RunningNorm>,
    /// The checkpoint folder it was loaded from (`RUN/checkpoint`, or `RUN/checkpoint.old`).
    pub checkpoint: PathBuf,
    /// Why the previous checkpoint was loaded instead of `checkpoint/` (for the binary to
    /// report), when it was.
    pub fallback: Option<String>,
}

fn ckpt_err(path: &Path, reason: impl Into<String>) -> StoreError {
    StoreError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// The worst-case attacker a run collected under, as its `--adversary` gave it
/// (`RUN/worst_case.json`): `--resume` continues under the same one without being told again.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorstCase {
    /// The attack spec (`ppo:DIR`, `ddpg:DIR`, `uniform`, ...), paths as given: relative ones
    /// are relative to the directory the run was started from.
    pub adversary: String,
}

/// The worst-case record's file name inside a run folder.
pub const WORST_CASE: &str = "worst_case.json";

/// Writes `dir/worst_case.json` (`dir` created if needed), atomically.
pub fn save_worst_case(dir: &Path, record: &WorstCase) -> Result<(), StoreError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let tmp = dir.join("worst_case.json.tmp");
    write_json(&tmp, record)?;
    let path = dir.join(WORST_CASE);
    std::fs::rename(&tmp, &path).map_err(io(&path))
}

/// Reads `dir/worst_case.json`; `None` when the run has none (no worst-case buffer, or a run
/// started before the record existed). A file that does not parse is an error naming it.
pub fn load_worst_case(dir: &Path) -> Result<Option<WorstCase>, StoreError> {
    let path = dir.join(WORST_CASE);
    if !path.is_file() {
        return Ok(None);
    }
    read_json(&path).map(Some)
}

/// Writes `config.json` into `dir` (created if needed), atomically (temp file + rename).
pub fn save_config(dir: &Path, cfg: &TrainConfig) -> Result<(), StoreError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let tmp = dir.join("config.json.tmp");
    write_json(&tmp, cfg)?;
    let path = dir.join("config.json");
    std::fs::rename(&tmp, &path).map_err(io(&path))
}

/// Saves the trainer's config into `dir/config.json` and a checkpoint into `dir/checkpoint/`
/// (see the module docs), atomically. `metrics_bytes` is the length of the run's
/// `metrics.jsonl` that goes with it, when there is one.
pub fn save(dir: &Path, trainer: &Trainer, metrics_bytes: Option<u64>) -> Result<(), StoreError> {
    save_config(dir, trainer.config())?;
    let tmp = dir.join(TMP);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    write_networks(&tmp, trainer)?;
    crate::adversary::save_refreshed(&tmp.join("adversary"), dir, trainer)?;
    if let Some(norm) = trainer.obs_norm() {
        write_json(&tmp.join(OBS_NORM), norm)?;
    }
    let state_path = tmp.join(TRAINER_STATE);
    let snapshot = trainer.export_state().map_err(core(&state_path))?;
    std::fs::write(&state_path, crate::trainer_state::encode(&snapshot))
        .map_err(io(&state_path))?;
    let learner = trainer.learner();
    write_json(
        &tmp.join("state.json"),
        &CheckpointState {
            format: FORMAT,
            env_steps: trainer.env_steps(),
            updates: trainer.updates(),
            spec: trainer.spec().clone(),
            weights: learner.weights(),
            adversary_refreshes: trainer.adversary_refresh().map(|r| r.refreshes()),
            metrics_bytes,
            target_copied_at: learner.target().map(|(_, at)| at),
        },
    )?;
    write_manifest(&tmp)?;
    commit(dir)
}

/// The weights (θ, φ when present) and the optimiser state into `folder`.
fn write_networks(folder: &Path, trainer: &Trainer) -> Result<(), StoreError> {
    let learner = trainer.learner();
    let model = folder.join("model.bpk");
    learner
        .muzero()
        .clone()
        .save_file(&model)
        .map_err(|e| ckpt_err(&model, format!("writing weights: {e:?}")))?;
    if let Some(ctr) = learner.consistency() {
        let path = folder.join("consistency.bpk");
        ctr.clone()
            .save_file(&path)
            .map_err(|e| ckpt_err(&path, format!("writing projector/predictor: {e:?}")))?;
    }
    if let Some((target, _)) = learner.target() {
        let path = folder.join(TARGET);
        target
            .clone()
            .save_file(&path)
            .map_err(|e| ckpt_err(&path, format!("writing the value target network: {e:?}")))?;
    }
    let optim_path = folder.join("optimizer.bpk");
    let optim = learner.optimizer_bytes().map_err(core(&optim_path))?;
    std::fs::write(&optim_path, &optim[..]).map_err(io(&optim_path))
}

/// The full config of the run in `dir` (its `config.json`, validated), without the weights:
/// the first step of [`load_agent`], with the same errors.
pub fn load_run_config(dir: &Path) -> Result<TrainConfig, StoreError> {
    if !dir.is_dir() {
        return Err(ckpt_err(dir, "no such directory"));
    }
    crate::config::load_full(&dir.join("config.json"))
}

/// Reads `state.json` of the checkpoint folder `folder` and checks its format version.
fn read_state(folder: &Path) -> Result<CheckpointState, StoreError> {
    let state: CheckpointState = read_json(&folder.join("state.json"))?;
    if state.format != FORMAT {
        return Err(ckpt_err(
            folder,
            format!("format {} (this build reads {FORMAT})", state.format),
        ));
    }
    Ok(state)
}

/// Reads the `state.json` of the run in `dir`'s checkpoint (the one [`locate`] picks) and
/// checks its format version.
pub fn load_state(dir: &Path) -> Result<CheckpointState, StoreError> {
    read_state(&locate(dir)?.path)
}

/// The frozen observation normaliser of the run in `dir` (its checkpoint's `obs_norm.json`),
/// without loading weights: what an ε in std units is measured with. `None` for a run that
/// does not normalise.
pub fn load_run_obs_norm(dir: &Path) -> Result<Option<RunningNorm>, StoreError> {
    let config = load_run_config(dir)?;
    let Located { path, .. } = locate(dir)?;
    let state = read_state(&path)?;
    load_obs_norm(&path, &config, state.spec.obs_dim)
}

/// Loads config, counters and weights of the run in `dir` onto `device`, from `checkpoint/`
/// or, when that is missing or damaged, `checkpoint.old/` ([`Agent::fallback`] says so).
pub fn load_agent(dir: &Path, device: &Device) -> Result<Agent, StoreError> {
    let config = load_run_config(dir)?;
    let Located { path, fallback } = locate(dir)?;
    let state = read_state(&path)?;
    // A gymnasium environment's shapes are known from state.json alone.
    if let Ok(expected) = rz_core::train::net_spec(&config)
        && expected != state.spec
    {
        return Err(ckpt_err(
            dir,
            "config.json and checkpoint/state.json describe different networks",
        ));
    }
    let model = path.join("model.bpk");
    if !model.is_file() {
        return Err(ckpt_err(&model, "missing weights file"));
    }
    let mut net = MuZeroNet::new(&state.spec, device)
        .try_load_file(&model)
        .map_err(|e| ckpt_err(&model, format!("unreadable or mismatched weights: {e:?}")))?;
    let obs_norm = load_obs_norm(&path, &config, state.spec.obs_dim)?;
    net.set_obs_scale(obs_norm.as_ref().map(RunningNorm::frozen));
    Ok(Agent {
        config,
        state,
        net,
        obs_norm,
        checkpoint: path,
        fallback,
    })
}

/// The normaliser statistics of the checkpoint folder `folder`: required when `config`
/// normalises (a run without them would act on differently scaled inputs), refused when it
/// does not.
fn load_obs_norm(
    folder: &Path,
    config: &TrainConfig,
    obs_dim: usize,
) -> Result<Option<RunningNorm>, StoreError> {
    let path = folder.join(OBS_NORM);
    match (config.normalises_observations(), path.is_file()) {
        (false, false) => Ok(None),
        (true, true) => {
            let norm: RunningNorm = read_json(&path)?;
            norm.validate(obs_dim).map_err(core(&path))?;
            Ok(Some(norm))
        }
        (true, false) => Err(ckpt_err(
            &path,
            "missing: the run normalises its observations (obs_norm) but the checkpoint has no statistics",
        )),
        (false, true) => Err(ckpt_err(
            &path,
            "present, but config.json says the run does not normalise its observations",
        )),
    }
}

/// The saved projector/predictor of a RobustZero agent's checkpoint, if present.
pub fn load_consistency(agent: &Agent, device: &Device) -> Result<Option<Consistency>, StoreError> {
    let path = agent.checkpoint.join("consistency.bpk");
    if !path.is_file() {
        return Ok(None);
    }
    let r = &agent.config.robust;
    Consistency::new(
        agent.state.spec.config.latent_dim,
        r.projector_dim,
        r.predictor_hidden,
        device,
    )
    .try_load_file(&path)
    .map(Some)
    .map_err(|e| {
        ckpt_err(
            &path,
            format!("unreadable or mismatched projector/predictor: {e:?}"),
        )
    })
}

/// The saved value target network of an agent's checkpoint and the update it was copied at,
/// on `device` (`None` when the checkpoint has none); missing or unreadable when
/// `state.json` says there is one is an error.
pub fn load_target(agent: &Agent, device: &Device) -> Result<Option<(MuZeroNet, u64)>, StoreError> {
    let Some(at) = agent.state.target_copied_at else {
        return Ok(None);
    };
    let path = agent.checkpoint.join(TARGET);
    if !path.is_file() {
        return Err(ckpt_err(
            &path,
            "missing, but state.json records a target network",
        ));
    }
    let net = MuZeroNet::new(&agent.state.spec, device)
        .try_load_file(&path)
        .map_err(|e| {
            ckpt_err(
                &path,
                format!("unreadable or mismatched target weights: {e:?}"),
            )
        })?;
    Ok(Some((net, at)))
}

/// The saved optimiser state of an agent's checkpoint.
pub fn load_optimizer(agent: &Agent) -> Result<Bytes, StoreError> {
    let path = agent.checkpoint.join("optimizer.bpk");
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    Ok(Bytes::from_bytes_vec(bytes))
}

/// The saved trainer state of an agent's checkpoint (`None` for a checkpoint written before
/// it existed, or by an older build).
pub fn load_trainer_state(agent: &Agent) -> Result<Option<TrainerSnapshot>, StoreError> {
    let path = agent.checkpoint.join(TRAINER_STATE);
    if !path.is_file() {
        return Ok(None);
    }
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    crate::trainer_state::decode(&bytes, &path).map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn committed() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/cartpole_smuzero")
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("rz_store_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("checkpoint")).expect("scratch dir");
        dir
    }

    /// A copy of the committed run folder, its config.json replaced by `config`.
    fn copy_with_config(name: &str, config: &str) -> std::path::PathBuf {
        let dir = scratch(name);
        for f in ["model.bpk", "state.json"] {
            std::fs::copy(
                committed().join("checkpoint").join(f),
                dir.join("checkpoint").join(f),
            )
            .expect("copy");
        }
        std::fs::write(dir.join("config.json"), config).expect("config");
        dir
    }

    #[test]
    fn the_committed_checkpoint_loads() {
        let agent = load_agent(&committed(), &Device::flex()).expect("loads");
        assert_eq!(agent.state.format, FORMAT);
        assert_eq!(agent.state.env_steps, 50_000);
        assert_eq!(agent.state.updates, 12_000);
        assert_eq!(agent.state.spec.obs_dim, 4);
        assert_eq!(agent.state.weights, None);
        assert_eq!(agent.state.adversary_refreshes, None);
        assert!(
            !agent.config.flush_denormals,
            "written before the key existed"
        );
        assert_eq!(
            load_run_config(&committed()).expect("config").env,
            agent.config.env
        );
        assert!(
            load_consistency(&agent, &Device::flex())
                .expect("ok")
                .is_none()
        );
        assert_eq!(agent.checkpoint, committed().join("checkpoint"));
        assert_eq!(agent.fallback, None, "no manifest: taken as it is");
        assert!(load_trainer_state(&agent).expect("ok").is_none());
    }

    #[test]
    fn state_json_keeps_its_layout() {
        // Written by rz_train before `weights` and `adversary_refreshes` existed: both read as
        // absent, and saving writes `weights` always and `adversary_refreshes` only when set.
        let state = load_state(&committed()).expect("state");
        let text = serde_json::to_string_pretty(&state).expect("json");
        assert!(text.contains("\"weights\": null"));
        assert!(!text.contains("adversary_refreshes"));
        let back: CheckpointState = serde_json::from_str(&text).expect("round trip");
        assert_eq!(back, state);
    }

    #[test]
    fn loading_leaves_the_float_mode_alone() {
        // A run trained with flush_denormals: loading it must not switch this thread's mode
        // (binaries do that themselves from the loaded config).
        let text = std::fs::read_to_string(committed().join("config.json")).expect("config");
        let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
        v["flush_denormals"] = true.into();
        let dir = copy_with_config("ftz", &v.to_string());
        let before = rz_fpu::flushing_denormals();
        let agent = load_agent(&dir, &Device::flex()).expect("loads");
        assert!(agent.config.flush_denormals);
        assert_eq!(rz_fpu::flushing_denormals(), before);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A saved tiny run in a fresh scratch folder, and that folder.
    fn saved(name: &str, iterations: usize) -> (Trainer, std::path::PathBuf) {
        let dir = crate::test_util::scratch(name);
        let t = crate::test_util::tiny_trainer(iterations);
        save(&dir, &t, Some(123)).expect("saves");
        (t, dir)
    }

    /// A run that normalises saves its statistics; the reloaded agent reads through the same
    /// frozen map (it acts otherwise without it) and evaluates exactly as before saving.
    #[test]
    fn a_normalising_run_reloads_its_normaliser_and_evaluates_identically() {
        use rz_core::env::{EnvKind, NativeVecEnv};
        use rz_core::search::{Inference, Model};
        use rz_core::train::{evaluate, inference_model, purpose};
        let dir = crate::test_util::scratch("obs_norm");
        let mut t = crate::test_util::tiny_trainer_with(3, |c| {
            c.obs_norm = rz_core::config::ObsNormMode::On;
        });
        let before = t.evaluate(3, 77).expect("eval");
        save(&dir, &t, None).expect("saves");
        let agent = load_agent(&dir, &Device::flex()).expect("loads");
        let saved = t.obs_norm().expect("kept");
        assert!(saved.count > 100.0, "{} observations", saved.count);
        assert_eq!(agent.obs_norm.as_ref(), Some(saved));
        assert_eq!(agent.net.obs_scale(), Some(&saved.frozen()));
        let (spec, backend) = (agent.state.spec.clone(), agent.config.backend);
        let mut model = inference_model(agent.net.clone(), spec.clone(), backend).expect("model");
        let mut env = NativeVecEnv::new(EnvKind::Cartpole, 3, 77, purpose::EVAL_ENV).expect("envs");
        let after = evaluate(&mut model, &mut env, 3, 77, &agent.config.search, |_| {
            Box::new(rz_core::perturb::NoAttack)
        })
        .expect("eval");
        assert_eq!(before.returns, after.returns);
        let value = |net: MuZeroNet| {
            let mut m = inference_model(net, spec.clone(), backend).expect("model");
            let mut inf = Inference::default();
            m.initial(&[0.3, 1.5, -0.1, -2.0], 1, &mut inf)
                .expect("infer");
            inf.value[0]
        };
        let mut raw = agent.net.clone();
        raw.set_obs_scale(None);
        assert_ne!(
            value(agent.net.clone()),
            value(raw),
            "the normaliser is read"
        );
        let cfg = &agent.config;
        let missing = load_obs_norm(&dir, cfg, 4).expect_err("no statistics in the run folder");
        assert!(missing.to_string().contains("missing"), "{missing}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_saved_checkpoint_has_a_manifest_and_its_trainer_state() {
        let (t, dir) = saved("manifest", 3);
        let ck = dir.join("checkpoint");
        assert!(!dir.join("checkpoint.tmp").exists() && !dir.join("checkpoint.old").exists());
        let manifest: crate::manifest::Manifest =
            read_json(&ck.join("manifest.json")).expect("manifest");
        let names: Vec<&str> = manifest.files.iter().map(|f| f.path.as_str()).collect();
        assert_eq!(
            names,
            [
                "model.bpk",
                "optimizer.bpk",
                "state.json",
                "trainer_state.bin"
            ]
        );
        let agent = load_agent(&dir, &Device::flex()).expect("loads");
        assert_eq!(agent.fallback, None);
        assert_eq!(agent.state.metrics_bytes, Some(123));
        let snap = load_trainer_state(&agent).expect("reads").expect("present");
        assert_eq!(snap, t.export_state().expect("exports"));
        // Saving again replaces it and leaves no temporary or previous folder behind.
        save(&dir, &t, None).expect("saves again");
        assert!(!dir.join("checkpoint.tmp").exists() && !dir.join("checkpoint.old").exists());
        assert_eq!(load_state(&dir).expect("state").metrics_bytes, None);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_target_net_run_saves_its_target_and_misses_it_clearly() {
        let dir = crate::test_util::scratch("target");
        let t = crate::test_util::tiny_trainer_with(6, |c| {
            c.value_bootstrap = rz_core::config::ValueBootstrap::TargetNet;
            c.td_steps = 2;
            c.target_net_interval = 1_000_000;
        });
        let (_, at) = t.learner().target().expect("made at the first update");
        assert!(at < t.updates(), "copied once, at the first update: {at}");
        save(&dir, &t, None).expect("saves");
        let device = Device::flex().autodiff();
        let agent = load_agent(&dir, &device).expect("loads");
        assert_eq!(agent.state.target_copied_at, Some(at));
        let (net, copied) = load_target(&agent, &device)
            .expect("reads")
            .expect("present");
        assert_eq!(copied, at);
        assert_eq!(net.num_params(), t.learner().muzero().num_params());
        // A checkpoint without one (S-MuZero's search bootstrap) has none to load.
        let (_, plain) = saved("target_none", 3);
        let none = load_agent(&plain, &device).expect("loads");
        assert!(load_target(&none, &device).expect("reads").is_none());
        // state.json says there is one, the file is gone: an error naming it.
        std::fs::remove_file(agent.checkpoint.join(TARGET)).expect("remove");
        let err = load_target(&agent, &device).expect_err("missing");
        assert_eq!(err.path(), agent.checkpoint.join(TARGET));
        assert!(
            err.to_string().contains("records a target network"),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(&plain);
    }

    #[test]
    fn a_damaged_checkpoint_falls_back_to_the_previous_one() {
        let (_, dir) = saved("fallback", 2);
        let (ck, old) = (dir.join("checkpoint"), dir.join("checkpoint.old"));
        // A kill between the two renames of a commit: only checkpoint.old/ is left.
        std::fs::rename(&ck, &old).expect("rename");
        let agent = load_agent(&dir, &Device::flex()).expect("previous");
        assert_eq!(agent.checkpoint, old);
        let why = agent.fallback.expect("says why");
        assert!(why.contains("checkpoint/ is missing"), "{why}");
        // A newer checkpoint cut mid-write (a file shorter than its manifest says).
        copy_dir(&old, &ck);
        let state = ck.join("trainer_state.bin");
        let bytes = std::fs::read(&state).expect("read");
        std::fs::write(&state, &bytes[..bytes.len() - 10]).expect("cut");
        let agent = load_agent(&dir, &Device::flex()).expect("previous");
        assert_eq!(agent.checkpoint, old);
        let why = agent.fallback.expect("says why");
        assert!(why.contains("trainer_state.bin has"), "{why}");
        // Same length, one byte changed: the CRC catches it.
        let model = ck.join("model.bpk");
        let mut bytes = std::fs::read(&model).expect("read");
        bytes[100] ^= 1;
        std::fs::write(&model, &bytes).expect("flip");
        std::fs::write(
            &state,
            std::fs::read(old.join("trainer_state.bin")).expect("r"),
        )
        .expect("w");
        let why = load_agent(&dir, &Device::flex())
            .expect("previous")
            .fallback;
        assert!(why.expect("says why").contains("model.bpk has CRC-32"));
        // Without a previous checkpoint the damage is an error that names it.
        std::fs::remove_dir_all(&old).expect("rm");
        let err = load_agent(&dir, &Device::flex())
            .err()
            .expect("no checkpoint");
        let msg = err.to_string();
        assert!(msg.contains("model.bpk has CRC-32"), "{msg}");
        assert!(msg.contains("no previous checkpoint"), "{msg}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn copy_dir(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).expect("mkdir");
        for e in std::fs::read_dir(from).expect("read dir") {
            let e = e.expect("entry");
            std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
        }
    }

    #[test]
    fn broken_run_folders_say_what_is_wrong() {
        let err = load_agent(Path::new("/nonexistent/run"), &Device::flex()).err();
        let err = err.expect("missing folder");
        assert_eq!(
            err.to_string(),
            "checkpoint /nonexistent/run: no such directory"
        );
        assert_eq!(err.path(), Path::new("/nonexistent/run"));

        let dir = copy_with_config("badjson", "{\"env\": ");
        let err = load_agent(&dir, &Device::flex()).err().expect("bad json");
        assert!(matches!(err, StoreError::Json { .. }), "{err}");
        assert_eq!(err.path(), dir.join("config.json"));

        let text = std::fs::read_to_string(committed().join("config.json")).expect("config");
        let dir = copy_with_config("noweights", &text);
        std::fs::remove_file(dir.join("checkpoint").join("model.bpk")).expect("rm");
        let err = load_agent(&dir, &Device::flex()).err().expect("no weights");
        assert!(err.to_string().contains("missing weights file"), "{err}");

        std::fs::write(dir.join("checkpoint").join("model.bpk"), b"not burnpack").expect("w");
        let err = load_agent(&dir, &Device::flex())
            .err()
            .expect("junk weights");
        assert!(
            err.to_string().contains("unreadable or mismatched weights"),
            "{err}"
        );

        let state = dir.join("checkpoint").join("state.json");
        let s = std::fs::read_to_string(&state).expect("state");
        std::fs::write(&state, s.replace("\"format\": 1", "\"format\": 9")).expect("w");
        let err = load_agent(&dir, &Device::flex()).err().expect("format");
        assert!(
            err.to_string().contains("format 9 (this build reads 1)"),
            "{err}"
        );

        std::fs::write(&state, s.replace("\"obs_dim\": 4", "\"obs_dim\": 5")).expect("w");
        let err = load_agent(&dir, &Device::flex()).err().expect("spec");
        assert!(
            err.to_string().contains("describe different networks"),
            "{err}"
        );

        std::fs::write(&state, &s).expect("w");
        std::fs::copy(
            committed().join("checkpoint/model.bpk"),
            dir.join("checkpoint/model.bpk"),
        )
        .expect("copy");
        let agent = load_agent(&dir, &Device::flex()).expect("loads again");
        let err = load_optimizer(&agent).expect_err("no optimizer");
        assert!(matches!(err, StoreError::Io { .. }), "{err}");
        assert_eq!(err.path(), dir.join("checkpoint").join("optimizer.bpk"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
