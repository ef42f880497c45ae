//! `rz_train train`: runs a [`Trainer`] to its budget with a progress bar, a metrics line
//! (JSON) per log interval, a checkpoint at every interval and at the end, and a learning-curve
//! plot. `--resume` reloads the whole training state from the run folder's checkpoint
//! (weights, optimiser, counters and the trainer state: replay, random streams, episodes in
//! progress, the refreshing adversary), drops the metrics lines written after it, and
//! continues exactly as the uninterrupted run would have; a run stopped before its first
//! checkpoint starts over. [`run_offline`] does the same for `--from-bags` runs (budget in
//! updates, data from bags).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use crate::bagdata;
use crate::error::{TrainError, io};
use crate::eval::AttackSpec;
use crate::stats::{mean_of, mean_std};
use rz_core::adversary::LearnedAttacker;
use rz_core::adversary::ppo::PpoConfig;
use rz_core::config::TrainConfig;
use rz_core::perturb::Attacker;
use rz_core::train::{AttackerFactory, RobustStats, Trainer, TrainerSnapshot, UpdateStats};
use rz_store::checkpoint::{
    load_agent, load_consistency, load_optimizer, load_target, load_trainer_state, save,
    save_config,
};

/// The learned adversary a run's worst-case attacker refresh starts from, and the PPO
/// settings it continues with (see [`rz_core::train::refresh`]).
pub type RefreshFrom = (LearnedAttacker, PpoConfig);

/// One line of `metrics.jsonl`.
#[derive(Debug, Serialize)]
pub struct MetricsLine {
    /// Environment steps so far.
    pub env_steps: u64,
    /// Learner updates so far.
    pub updates: u64,
    /// Seconds since this process started training.
    pub wall_s: f64,
    /// Mean loss parts, norms and effective decay per step (`decay_per_step`, the fraction
    /// of θ the decoupled decay removes per update) over the interval's updates (S-MuZero
    /// variants; absent before learning starts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss: Option<UpdateStats>,
    /// Mean RobustZero statistics over the interval's updates (robustzero runs): losses,
    /// L_ctr, w1 with its range and last value over the interval (`w1_min`, `w1_max`,
    /// `w1_last`), w2 and its `decay_per_step`, comparable with `loss.decay_per_step`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust: Option<RobustStats>,
    /// Mean return of collector episodes finished in the interval (with exploration).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collect_return: Option<f64>,
    /// Mean greedy evaluation return.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_return: Option<f64>,
    /// Its standard deviation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_std: Option<f64>,
    /// Evaluation episodes.
    pub eval_episodes: usize,
    /// Stored steps Reanalyse re-searched in the interval (absent when it is off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reanalysed_steps: Option<usize>,
    /// Mean return of the D_WC collector's episodes in the interval (runs with a worst-case
    /// collector; `collect_return` mixes both buffers).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collect_return_wc: Option<f64>,
    /// Worst-case attacker refreshes so far (runs that refresh it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adv_refreshes: Option<u64>,
    /// The agent's mean return under the exploring adversary during the interval's refreshes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adv_victim_return: Option<f64>,
    /// Where the interval's wall-clock went. Measurements: the one field besides `wall_s` in
    /// which two runs of the same seed differ.
    pub timing: Timing,
}

/// Seconds per phase over one log interval (see [`rz_core::train::PhaseTimes`]), the
/// evaluation's, and the largest lag of the acting snapshot behind the learner.
#[derive(Debug, Default, Serialize)]
pub struct Timing {
    /// The iterations' phases, summed.
    #[serde(flatten)]
    pub phases: rz_core::train::PhaseTimes,
    /// The evaluation after the interval.
    pub eval_s: f64,
    /// The most updates the collectors' weights lagged the learner's in one iteration.
    pub max_snapshot_lag_updates: u64,
}

/// The seed of the in-training evaluations (fixed per run so the curve compares like with like).
pub fn eval_seed(cfg: &TrainConfig) -> u64 {
    cfg.seed.wrapping_add(1_000_003)
}

/// Puts this thread (and the backend threads it starts later) in the float mode `cfg` asks
/// for: subnormals flushed to zero when `cfg.flush_denormals` is set. Says so on stderr when
/// this architecture has no such mode. Loading a checkpoint ([`rz_store::checkpoint`]) does
/// not do this: [`run`] and [`run_offline`] call it for the run they train, and the binary for
/// the saved run an `eval`, `adversary` or `robustness` command plays.
pub fn apply_float_mode(cfg: &TrainConfig) {
    if cfg.flush_denormals && !rz_fpu::flush_denormals() {
        eprintln!(
            "warning: flush_denormals is set but this CPU architecture has no flush-to-zero mode here; subnormals are kept"
        );
    }
}

/// Trains `cfg` into `out` (collecting under `worst_case` where the algorithm needs it), or
/// continues the run in `out` when `resume` is set; stops at the first checkpoint at or past
/// `stop_at` env steps when given (a later `resume` continues the same run). Returns whether
/// the budget is spent (false when stopped early).
pub fn run(
    cfg: TrainConfig,
    worst_case: Option<AttackerFactory>,
    refresh_from: Option<RefreshFrom>,
    out: &Path,
    resume: bool,
    stop_at: Option<u64>,
) -> Result<bool, TrainError> {
    apply_float_mode(&cfg);
    let start = Start::of(out, resume);
    drive(
        Trainer::with_envs(cfg, worst_case, crate::envs::factory())?,
        refresh_from,
        out,
        start,
        stop_at,
    )
}

/// How [`drive`] starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Start {
    /// A new run (metrics are appended to an existing `metrics.jsonl`, as always).
    Fresh,
    /// `--resume` of a run stopped before its first checkpoint: from the beginning, its
    /// metrics file emptied.
    Over,
    /// `--resume` from the run folder's checkpoint.
    Resume,
}

impl Start {
    /// `Resume` when `resume` is set and `out` has a checkpoint; `Over` (said on stderr) when
    /// it has none yet.
    fn of(out: &Path, resume: bool) -> Self {
        match (resume, rz_store::manifest::has_checkpoint(out)) {
            (false, _) => Self::Fresh,
            (true, true) => Self::Resume,
            (true, false) => {
                eprintln!(
                    "note: {} has no checkpoint yet (the run stopped before its first): starting it over",
                    out.display()
                );
                Self::Over
            }
        }
    }
}

/// What a resume read from the checkpoint besides what it restored at once.
struct Resumed {
    refreshes_done: u64,
    snapshot: Option<TrainerSnapshot>,
    metrics_bytes: Option<u64>,
}

/// Restores networks, optimiser and counters of the checkpoint in `out` (or the previous one,
/// said on stderr, when it is damaged) and reads the rest of its state.
fn restore(trainer: &mut Trainer, out: &Path) -> Result<Resumed, TrainError> {
    let device = trainer.train_device()?;
    let agent = load_agent(out, &device)?;
    if let Some(why) = &agent.fallback {
        eprintln!("warning: {}: {why}", out.display());
    }
    let ctr = load_consistency(&agent, &device)?;
    let optim = load_optimizer(&agent)?;
    let snapshot = load_trainer_state(&agent)?;
    if snapshot.is_none() {
        eprintln!(
            "note: {} holds no trainer state (written by an older build): replay refills and \
             the random streams restart, so the resumed run will differ from an uninterrupted one",
            agent.checkpoint.display()
        );
    }
    let st = &agent.state;
    let resumed = Resumed {
        refreshes_done: st.adversary_refreshes.unwrap_or_default(),
        snapshot,
        metrics_bytes: st.metrics_bytes,
    };
    let (steps, updates, weights) = (st.env_steps, st.updates, st.weights);
    let obs_norm = agent.obs_norm.clone();
    let target = load_target(&agent, &device)?;
    trainer.restore(agent.net, ctr, optim, weights, steps, updates)?;
    if let Some((net, copied_at)) = target {
        trainer.restore_target(net, copied_at)?;
    }
    if let Some(norm) = obs_norm {
        trainer.set_obs_norm(norm)?;
    }
    Ok(resumed)
}

/// Cuts `metrics.jsonl` back to `keep` bytes (what went with the checkpoint resumed from);
/// says on stderr what was dropped.
fn trim_metrics(path: &Path, keep: u64) -> Result<(), TrainError> {
    let len = std::fs::metadata(path).map_or(0, |m| m.len());
    if len > keep {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io(path))?;
        file.set_len(keep).map_err(io(path))?;
        eprintln!(
            "note: {}: dropped the {} bytes written after the checkpoint (the resumed run writes those lines again)",
            path.display(),
            len - keep
        );
    } else if len < keep {
        eprintln!(
            "warning: {} has {len} bytes, {keep} when the checkpoint was saved",
            path.display()
        );
    }
    Ok(())
}

/// Offline retraining: loads the episodes of the bags named in `cfg.offline.bags` (see
/// [`bagdata`]), writes `out/offline_data.json`, starts from `cfg.offline.init_checkpoint`'s
/// networks when set (fresh optimiser), and trains `cfg.offline.updates` updates with
/// Reanalyse. `cfg.env_steps` becomes the number of recorded steps loaded. `resume` and
/// `stop_at` (in updates) as for [`run`].
pub fn run_offline(
    mut cfg: TrainConfig,
    obs_topic: Option<&str>,
    out: &Path,
    resume: bool,
    stop_at: Option<u64>,
) -> Result<bool, TrainError> {
    let off = cfg
        .offline
        .clone()
        .ok_or(rz_core::CoreError::InvalidConfig {
            field: "offline",
            value: "none".into(),
            reason: "not an offline run",
        })?;
    let files: Vec<std::path::PathBuf> = off.bags.iter().map(Into::into).collect();
    let spec = crate::envs::net_spec(&cfg)?;
    let data = bagdata::load(
        &files,
        &cfg.env,
        &spec,
        cfg.search.num_sampled_actions as usize,
        cfg.search.discount,
        obs_topic,
    )?;
    cfg.env_steps = data.report.steps as u64;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let report_path = out.join("offline_data.json");
    let text = serde_json::to_string_pretty(&data.report).map_err(|e| TrainError::Json {
        path: report_path.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&report_path, text + "\n").map_err(io(&report_path))?;
    eprintln!(
        "offline data: {} episodes, {} steps ({} worst-case, {} random-case), mean return {:.1}",
        data.report.episodes,
        data.report.steps,
        data.report.worst_case_episodes,
        data.report.random_case_episodes,
        data.report.mean_return
    );
    apply_float_mode(&cfg);
    let start = Start::of(out, resume);
    let mut trainer = Trainer::offline_on(
        cfg,
        spec,
        crate::envs::factory(),
        data.worst_case,
        data.random_case,
    )?;
    if let (false, Some(dir)) = (start == Start::Resume, off.init_checkpoint.as_deref()) {
        let dir = Path::new(dir);
        let device = trainer.train_device()?;
        let agent = load_agent(dir, &device)?;
        if agent.state.spec != *trainer.spec() {
            return Err(TrainError::Checkpoint {
                path: dir.to_path_buf(),
                reason: "its networks do not match this run's (env or sizes differ)".into(),
            });
        }
        let ctr = load_consistency(&agent, &device)?;
        trainer.init_weights(agent.net, ctr)?;
    }
    drive(trainer, None, out, start, stop_at)
}

/// Runs `trainer` to its budget (see the module docs).
/// `refresh_from` starts the worst-case attacker's refresh, on resume after the checkpoint's
/// refreshes (and then continued from the checkpoint's state of it). `stop_at` ends the
/// process's share of the run at the first checkpoint at or past that progress. Returns
/// whether the budget is spent.
fn drive(
    mut trainer: Trainer,
    refresh_from: Option<RefreshFrom>,
    out: &Path,
    start: Start,
    stop_at: Option<u64>,
) -> Result<bool, TrainError> {
    prepare(&mut trainer, refresh_from, out, start)?;
    let cfg = trainer.config().clone();
    let metrics_path = out.join("metrics.jsonl");
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .map_err(io(&metrics_path))?;
    let bar = progress_bar(&trainer);
    let clock = Instant::now();
    let interval = trainer.log_interval();
    let mut next_log = (trainer.progress() / interval + 1) * interval;
    let mut acc = Interval::default();
    while !trainer.finished() {
        let report = trainer.iterate()?;
        let (env_steps, updates) = (report.env_steps, report.updates);
        acc.absorb(report);
        bar.set_position(trainer.progress());
        if trainer.progress() < next_log && !trainer.finished() {
            continue;
        }
        next_log = (trainer.progress() / interval + 1) * interval;
        let eval_clock = Instant::now();
        let (eval_return, eval_std) = if cfg.eval_episodes > 0 {
            let outcome = trainer.evaluate(cfg.eval_episodes, eval_seed(&cfg))?;
            let (m, s) = mean_std(&outcome.returns);
            (Some(m), Some(s))
        } else {
            (None, None)
        };
        acc.timing.eval_s = eval_clock.elapsed().as_secs_f64();
        let line = MetricsLine {
            env_steps,
            updates,
            wall_s: clock.elapsed().as_secs_f64(),
            eval_return,
            eval_std,
            eval_episodes: cfg.eval_episodes,
            adv_refreshes: trainer.adversary_refresh().map(|r| r.refreshes()),
            ..std::mem::take(&mut acc).line()
        };
        write_line(&mut metrics, &metrics_path, &line, &bar)?;
        let metrics_bytes = metrics.metadata().map_err(io(&metrics_path))?.len();
        save(out, &trainer, Some(metrics_bytes))?;
        if stop_at.is_some_and(|s| trainer.progress() >= s) && !trainer.finished() {
            bar.abandon();
            eprintln!(
                "stopped at {} of {} (--stop-at): continue with --resume {}",
                trainer.progress(),
                trainer.budget(),
                out.display()
            );
            return Ok(false);
        }
    }
    bar.finish();
    crate::plot::learning_curve(out)?;
    Ok(true)
}

/// Restores a resumed run whole (networks, optimiser, counters, adversary refresh, trainer
/// state) and trims its metrics to the checkpoint, or writes a new run's config.
fn prepare(
    trainer: &mut Trainer,
    refresh_from: Option<RefreshFrom>,
    out: &Path,
    start: Start,
) -> Result<(), TrainError> {
    let resumed = match start {
        Start::Resume => Some(restore(trainer, out)?),
        Start::Fresh | Start::Over => {
            save_config(out, trainer.config())?;
            None
        }
    };
    if let Some((initial, ppo)) = refresh_from {
        let done = resumed.as_ref().map_or(0, |r| r.refreshes_done);
        trainer.enable_adversary_refresh(&initial, ppo, done)?;
    }
    let keep = match &resumed {
        Some(r) => r.metrics_bytes,
        None => (start == Start::Over).then_some(0),
    };
    if let Some(snapshot) = resumed.and_then(|r| r.snapshot) {
        trainer.import_state(snapshot)?;
    }
    if let Some(keep) = keep {
        trim_metrics(&out.join("metrics.jsonl"), keep)?;
    }
    Ok(())
}

/// The progress bar of a run, at its current progress.
fn progress_bar(trainer: &Trainer) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(trainer.budget()), ProgressDrawTarget::stderr());
    let unit = if trainer.is_offline() {
        "updates"
    } else {
        "env steps"
    };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {unit} {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.progress());
    bar
}

/// What the iterations of one log interval reported.
#[derive(Default)]
struct Interval {
    stats: Vec<UpdateStats>,
    robust: Vec<RobustStats>,
    returns: Vec<f64>,
    reanalysed: usize,
    wc_returns: Vec<f64>,
    adv_returns: Vec<f64>,
    timing: Timing,
}

impl Interval {
    fn absorb(&mut self, report: rz_core::train::IterationReport) {
        self.timing.phases.add(&report.timing);
        let lag = &mut self.timing.max_snapshot_lag_updates;
        *lag = (*lag).max(report.snapshot_lag_updates);
        self.reanalysed += report.reanalysed_steps;
        self.wc_returns.extend(report.wc_returns);
        self.adv_returns
            .extend(report.adversary.and_then(|a| a.victim_return));
        self.stats.extend(report.stats);
        self.robust.extend(report.robust);
        self.returns.extend(report.returns);
    }

    /// The interval's means; counters, clock and evaluation are left for the caller.
    fn line(self) -> MetricsLine {
        MetricsLine {
            env_steps: 0,
            updates: 0,
            wall_s: 0.0,
            loss: UpdateStats::mean(&self.stats),
            robust: RobustStats::mean(&self.robust),
            collect_return: mean_of(&self.returns),
            eval_return: None,
            eval_std: None,
            eval_episodes: 0,
            reanalysed_steps: (self.reanalysed > 0).then_some(self.reanalysed),
            collect_return_wc: mean_of(&self.wc_returns),
            adv_refreshes: None,
            adv_victim_return: mean_of(&self.adv_returns),
            timing: self.timing,
        }
    }
}

/// Appends `line` to the metrics file and shows it (and its eval and loss on the bar).
fn write_line(
    metrics: &mut std::fs::File,
    path: &Path,
    line: &MetricsLine,
    bar: &ProgressBar,
) -> Result<(), TrainError> {
    let text = serde_json::to_string(line).map_err(|e| TrainError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    writeln!(metrics, "{text}").map_err(io(path))?;
    bar.set_message(format!(
        "eval {:.1} | loss {:.3}",
        line.eval_return.unwrap_or(f64::NAN),
        line.loss
            .as_ref()
            .map(|l| l.total)
            .or(line.robust.as_ref().map(|r| r.total))
            .unwrap_or(f32::NAN)
    ));
    if !bar.is_hidden() {
        bar.println(&text);
    } else {
        eprintln!("{text}");
    }
    Ok(())
}

/// The worst-case attacker factory for `--adversary SPEC`: a learned adversary (`ppo:DIR`,
/// `ddpg:DIR`, trained with `rz_train adversary` for the same env and observation size), a
/// fixed corner of the ε-box (`corner:+-+-`), or a noise mode (`uniform` | `gaussian`) — a stand-in that is NOT a worst case, for wiring and
/// tests only. The adversary plays with the run's budget `eps`.
pub fn worst_case_factory(
    spec: &str,
    eps: rz_core::perturb::Epsilon,
    unit: rz_core::perturb::EpsUnit,
    env: &rz_core::env::EnvSpec,
    obs_dim: usize,
) -> Result<AttackerFactory, TrainError> {
    match AttackSpec::parse(spec)? {
        AttackSpec::Learned(_, dir) => {
            let (meta, attacker) = rz_store::adversary::load(&dir, env, obs_dim, eps)?;
            if meta.eps_unit != unit {
                return Err(TrainError::Adversary {
                    path: dir,
                    reason: format!(
                        "trained with eps in {} units, the run collects in {} (robust.eps_unit)",
                        meta.eps_unit.name(),
                        unit.name()
                    ),
                });
            }
            Ok(learned_factory(attacker))
        }
        AttackSpec::Noise(mode) => {
            rz_core::perturb::noise_attacker(&mode, eps)?;
            Ok(Box::new(move |_| {
                rz_core::perturb::noise_attacker(&mode, eps)
                    .expect("mode validated when the factory was built")
            }))
        }
        AttackSpec::Corner(signs) => {
            if signs.len() != obs_dim {
                return Err(rz_core::CoreError::DimensionMismatch {
                    what: "corner signs (one per observation dimension)",
                    expected: obs_dim,
                    got: signs.len(),
                }
                .into());
            }
            let corner = rz_core::perturb::CornerOffset::new(eps, signs)?;
            Ok(Box::new(move |_| Box::new(corner.clone())))
        }
        AttackSpec::Mad | AttackSpec::Critic | AttackSpec::Stealth(..) | AttackSpec::Switch(..) => Err(rz_core::CoreError::InvalidConfig {
            field: "adversary",
            value: spec.to_string(),
            reason: "the white-box and temporal attacks do not collect training data: expected ppo:DIR, ddpg:DIR, uniform, gaussian or corner:SIGNS",
        }
        .into()),
    }
}

/// Every collector environment plays a copy of `attacker` (loaded once).
pub fn learned_factory(attacker: LearnedAttacker) -> AttackerFactory {
    Box::new(move |_| Box::new(attacker.with_eps(attacker.eps())))
}
