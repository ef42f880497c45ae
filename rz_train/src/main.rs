//! `rz_train`: train, evaluate, benchmark and plot RobustZero / Sampled MuZero agents.
//! Errors print as one line and exit with status 1 (2 for usage errors, from clap).

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::time::Duration;

use rz_core::adversary::{AdvAlgo, AdversaryConfig};
use rz_core::config::{Algo, OfflineConfig, TrainConfig};
use rz_core::env::EnvSpec;
use rz_core::net::backend::Backend;
use rz_core::perturb::{EpsUnit, Epsilon};
use rz_core::robust::Ablation;
use rz_core::search::RootRule;
use rz_train::defense::DefensePlan;
use rz_train::{adversary, bench, eval, plot, robustness, train};

#[derive(Parser)]
#[command(
    name = "rz_train",
    version,
    about = "Train and evaluate RobustZero / Sampled MuZero agents"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train an agent; writes OUT/config.json, OUT/checkpoint/, OUT/metrics.jsonl, OUT/learning_curve.png.
    Train(TrainCli),
    /// Evaluate a checkpoint greedily over N episodes.
    Eval(EvalCli),
    /// Train a black-box observation adversary (PPO or DDPG) against a frozen victim.
    Adversary(AdversaryCli),
    /// Train a model-free baseline agent (ppo, or atla-ppo: PPO alternating with a PPO
    /// observation adversary); writes OUT/baseline.json, OUT/actor.bpk, OUT/metrics.jsonl,
    /// OUT/eval.json and, for atla-ppo, OUT/adversary/.
    Baseline(BaselineCli),
    /// Judge one agent under every protocol (seen, transfer, adaptive portfolio, random) at
    /// one or more budgets; writes OUT/report.json, OUT/report.md, OUT/return_vs_eps.png.
    Robustness(RobustnessCli),
    /// Fit the bias filter's linear dynamics (o' − o on [o; action; 1]) on an agent's clean
    /// episodes and write them as JSON (what `rz_agent -p filter_dynamics:=` reads).
    Dynamics {
        /// The agent's run folder.
        #[arg(long)]
        checkpoint: PathBuf,
        /// The JSON written.
        #[arg(long)]
        out: PathBuf,
        /// Clean episodes fitted on.
        #[arg(long, default_value_t = rz_train::defense::FIT_EPISODES)]
        episodes: usize,
        /// Their seed (the default is the one `--filter` fits with).
        #[arg(long, default_value_t = rz_train::defense::FIT_SEED)]
        seed: u64,
    },
    /// Measure search, self-play, learner and forward throughput (Pendulum setting).
    Bench {
        #[arg(long)]
        json: Option<PathBuf>,
        /// Latent width (and hidden width) of the benchmarked network.
        #[arg(long, default_value_t = 128)]
        latent: usize,
        /// flex | ndarray
        #[arg(long, default_value = "flex")]
        backend: String,
        /// Seconds per figure (the total is about 6x this).
        #[arg(long, default_value_t = 3.0)]
        slice_s: f64,
        /// Also measure self-play on these gymnasium ids (e.g. Hopper-v5), 8 copies in a
        /// worker, the gymnasium recipe (K 20, 50 simulations), beside the worker's own
        /// stepping rate; needs the venv.
        #[arg(long, num_args = 1..)]
        gym: Vec<String>,
        /// Scaling curves instead (search against batch 1-64, simulations 8-400 for each root
        /// rule and latent 32-256; learner against batch 32-512 on one thread and on two, and
        /// against latent), one slice per point (--latent and --gym do not apply).
        #[arg(long)]
        sweep: bool,
    },
    /// Plot the evaluation curves of several run folders into one PNG.
    Curves {
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value = "greedy evaluation return")]
        title: String,
        /// Run folders.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
    },
    /// Write OUT/learning_curve.png from a run folder's metrics.jsonl.
    Plot {
        #[arg(long)]
        run: PathBuf,
    },
}

fn main() {
    let cli = Cli::parse();
    // Float mode: a command that plays a saved agent (eval, adversary, robustness, an offline
    // run's --init) flushes subnormals to zero when that run was trained so; `train::run` and
    // `train::run_offline` do it for the run they train. Loading a checkpoint used to switch it
    // as a hidden side effect; rz_store's loaders do not, so it is set here, before any work
    // starts, and every thread started later inherits it.
    if let Some(dir) = played_run(&cli.command) {
        saved_run_float_mode(dir);
    }
    if let Err(e) = dispatch(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

/// The saved run whose agent `command` plays (and whose float mode it therefore takes).
fn played_run(command: &Command) -> Option<&std::path::Path> {
    match command {
        Command::Eval(e) => Some(e.checkpoint.as_path()),
        Command::Robustness(cli) => Some(cli.checkpoint.as_path()),
        Command::Adversary(a) => Some(a.victim.as_path()),
        Command::Dynamics { checkpoint, .. } => Some(checkpoint.as_path()),
        Command::Train(t) if t.resume.is_none() && !t.from_bags.is_empty() => t.init.as_deref(),
        _ => None,
    }
}

/// Flushes subnormals to zero (see [`train::apply_float_mode`]) when the run in `dir` was
/// trained with `flush_denormals`. A folder whose config cannot be read is left alone: the
/// command's own loading reports it, as before.
fn saved_run_float_mode(dir: &std::path::Path) {
    if let Ok(cfg) = rz_store::checkpoint::load_run_config(dir) {
        train::apply_float_mode(&cfg);
    }
}

/// The worst-case attacker factory of `--adversary SPEC` for the run `cfg`.
fn worst_case(spec: &str, cfg: &TrainConfig) -> Result<rz_core::train::AttackerFactory> {
    let obs_dim = rz_train::envs::net_spec(cfg)?.obs_dim;
    Ok(train::worst_case_factory(
        spec,
        Epsilon::new(cfg.robust.eps)?,
        cfg.robust.eps_unit,
        &cfg.env,
        obs_dim,
    )?)
}

/// The worst-case collector's attacker for `--adversary SPEC` and, for a run that refreshes
/// its attacker, the learned adversary the refresh starts from: on `--resume` the one saved
/// with the checkpoint (`DIR/checkpoint/adversary`, or `checkpoint.old/adversary` when the
/// previous checkpoint is the one resumed) when there is one, else `--adversary`, which must
/// then be a learned adversary (`ppo:DIR` or `ddpg:DIR`). Both are the same adversary, loaded
/// once; a checkpoint's trainer state then continues its PPO learner exactly.
fn worst_case_setup(
    spec: Option<&str>,
    cfg: &TrainConfig,
    resume_dir: Option<&std::path::Path>,
) -> Result<(
    Option<rz_core::train::AttackerFactory>,
    Option<train::RefreshFrom>,
)> {
    if !cfg.robust.refreshes_adversary() {
        return Ok((spec.map(|s| worst_case(s, cfg)).transpose()?, None));
    }
    let saved = resume_dir
        .and_then(|d| rz_store::manifest::locate(d).ok())
        .map(|c| c.path.join("adversary"))
        .filter(|d| d.join("adversary.json").is_file());
    let dir = match (saved, spec) {
        (Some(d), _) => d,
        (None, Some(s)) => match eval::AttackSpec::parse(s)? {
            eval::AttackSpec::Learned(_, d) => d,
            _ => bail!(
                "robust.adversary_refresh_every = {} trains the worst-case attacker further, so \
                 --adversary must be a learned one (ppo:DIR or ddpg:DIR), got '{s}'",
                cfg.robust.adversary_refresh_every
            ),
        },
        (None, None) => bail!(
            "robust.adversary_refresh_every = {} needs a learned --adversary (ppo:DIR or ddpg:DIR) to start from",
            cfg.robust.adversary_refresh_every
        ),
    };
    let obs_dim = rz_train::envs::net_spec(cfg)?.obs_dim;
    let eps = Epsilon::new(cfg.robust.eps)?;
    let (meta, attacker) = rz_store::adversary::load(&dir, &cfg.env, obs_dim, eps)?;
    // PPO continues with the adversary's own settings; a DDPG actor keeps its hidden width.
    let ppo = rz_core::adversary::ppo::PpoConfig {
        hidden: meta.hidden,
        ..meta.config.ppo
    };
    let factory = train::learned_factory(attacker.with_eps(eps));
    Ok((Some(factory), Some((attacker, ppo))))
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(t) => train_cmd(t),
        Command::Eval(e) => eval_cmd(e),
        Command::Adversary(a) => adversary_cmd(a),
        Command::Robustness(cli) => robustness_cmd(cli),
        Command::Baseline(b) => baseline_cmd(b),
        Command::Dynamics {
            checkpoint,
            out,
            episodes,
            seed,
        } => dynamics_cmd(&checkpoint, &out, episodes, seed),
        Command::Bench {
            json,
            latent,
            backend,
            slice_s,
            gym,
            sweep,
        } => {
            if latent == 0 {
                bail!("--latent must be positive");
            }
            if !(slice_s.is_finite() && slice_s > 0.0) {
                bail!("--slice-s must be positive, got {slice_s}");
            }
            let backend = Backend::parse(&backend)?;
            let slice = Duration::from_secs_f64(slice_s);
            let text = if sweep {
                serde_json::to_string_pretty(&rz_train::bench_sweep::run(backend, slice)?)?
            } else {
                let mut report = bench::run(backend, latent, slice)?;
                for id in &gym {
                    report.gym.push(bench::run_gym(id, backend, latent, slice)?);
                }
                serde_json::to_string_pretty(&report)?
            };
            println!("{text}");
            if let Some(path) = json {
                std::fs::write(&path, text + "\n")
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(())
        }
        Command::Curves { out, title, runs } => {
            plot::eval_curves(&runs, &out, &title)?;
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        Command::Plot { run } => {
            plot::learning_curve(&run)?;
            eprintln!("wrote {}", run.join("learning_curve.png").display());
            Ok(())
        }
    }
}

/// Reads adversary hyperparameters from a JSON file (defaults when none is given).
/// The flags of an offline `train --from-bags` run.
struct OfflineArgs {
    env: Option<String>,
    algo: String,
    ablation: Option<String>,
    eps: Option<f64>,
    seed: u64,
    out: Option<PathBuf>,
    config: Option<PathBuf>,
    from_bags: Vec<PathBuf>,
    updates: Option<i64>,
    init: Option<PathBuf>,
    no_reanalyse: bool,
    obs_topic: Option<String>,
    stop_at: Option<u64>,
}

fn offline_train(a: OfflineArgs) -> Result<()> {
    let out = a.out.context("--out is required")?;
    let updates = a
        .updates
        .context("--updates is required with --from-bags")?;
    if updates <= 0 {
        bail!("--updates must be positive, got {updates}");
    }
    let algo = Algo::parse(&a.algo)?;
    let env = a
        .env
        .as_deref()
        .map(|e| EnvSpec::parse(e, None))
        .transpose()?;
    let mut cfg = match &a.init {
        Some(dir) => {
            let cfg = rz_store::config::load_full(&dir.join("config.json"))
                .with_context(|| format!("--init {}", dir.display()))?;
            if env.as_ref().is_some_and(|e| e != &cfg.env) {
                bail!(
                    "--env {} but --init {} is a {} run",
                    a.env.unwrap_or_default(),
                    dir.display(),
                    cfg.env.name()
                );
            }
            cfg
        }
        None => TrainConfig::for_spec(
            env.context("--env is required (cartpole | pendulum) unless --init names a run")?,
            a.seed,
            1,
        ),
    };
    if let Some(path) = &a.config {
        let (env, steps) = (cfg.env.clone(), cfg.env_steps);
        cfg = rz_store::config::load_overlay(&cfg, path)?;
        cfg.env = env;
        cfg.env_steps = steps;
    }
    cfg.algo = algo;
    cfg.seed = a.seed;
    cfg.robust.ablation = match a.ablation {
        Some(ab) if algo != Algo::Robustzero => {
            bail!("--ablation {ab} applies to --algo robustzero only")
        }
        Some(ab) => Some(Ablation::parse(&ab)?),
        None if algo == Algo::Robustzero => cfg.robust.ablation,
        None => None,
    };
    if let Some(e) = a.eps {
        cfg.robust.eps = Epsilon::new(e)?.get();
    }
    let files = rz_train::bagdata::expand(&a.from_bags)?;
    let mut offline = OfflineConfig::new(updates as u64);
    offline.reanalyse = !a.no_reanalyse;
    offline.bags = files.iter().map(|f| f.display().to_string()).collect();
    offline.init_checkpoint = a.init.as_ref().map(|d| d.display().to_string());
    cfg.offline = Some(offline);
    cfg.validate()?;
    if train::run_offline(cfg, a.obs_topic.as_deref(), &out, false, a.stop_at)? {
        eprintln!("trained offline: {}", out.display());
    }
    Ok(())
}

/// `rz_train train`.
#[derive(Args)]
struct TrainCli {
    /// cartpole | pendulum | gym:ID | gym:MODULE:ID (any registered gymnasium id, hosted
    /// by worker processes of the project's venv, e.g. gym:Hopper-v5,
    /// gym:rz_voltvar:rz/IEEE34-v0)
    #[arg(long)]
    env: Option<String>,
    /// Keyword arguments of gym.make for a gym:ID environment, a JSON object.
    #[arg(long)]
    env_kwargs: Option<String>,
    /// smuzero | smuzero-worst | smuzero-random | robustzero
    #[arg(long, default_value = "smuzero")]
    algo: String,
    /// RobustZero ablation: cl | w1 | w2 | only-wc | only-rc
    #[arg(long)]
    ablation: Option<String>,
    /// Worst-case attacker used while collecting (smuzero-worst, robustzero).
    #[arg(long)]
    adversary: Option<String>,
    /// l_inf budget of the training attackers (default per env config: 0.2).
    #[arg(long, allow_negative_numbers = true)]
    eps: Option<f64>,
    /// Unit of --eps: raw | std (standard deviations of the run's own observation
    /// normaliser; needs a normalising run). Default: the config's (`robust.eps_unit`, raw).
    #[arg(long)]
    eps_unit: Option<String>,
    /// Environment-step budget.
    #[arg(long, allow_negative_numbers = true)]
    env_steps: Option<i64>,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Run folder.
    #[arg(long)]
    out: Option<PathBuf>,
    /// JSON file overlaid on the environment's defaults (unknown keys are errors).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue the killed run in this folder exactly where its last checkpoint left it
    /// (its config.json is reused; a damaged checkpoint falls back to the previous one).
    #[arg(long, conflicts_with_all = ["env", "config", "out"])]
    resume: Option<PathBuf>,
    /// Retrain offline from recorded MCAP bags (files, or folders of *.mcap) instead of
    /// collecting: the replay is built from the bags and reanalysed with the current model.
    #[arg(long, num_args = 1.., conflicts_with_all = ["env_steps", "adversary"])]
    from_bags: Vec<PathBuf>,
    /// Offline budget in learner updates (required with --from-bags).
    #[arg(long, requires = "from_bags", allow_negative_numbers = true)]
    updates: Option<i64>,
    /// Start from this run's networks (with --from-bags); its config (sizes, search) is reused.
    #[arg(long, requires = "from_bags")]
    init: Option<PathBuf>,
    /// Train on the targets recorded in the bags instead of reanalysing them.
    #[arg(long, requires = "from_bags")]
    no_reanalyse: bool,
    /// The Observation topic the agent acted on, for bags without PerturbationInfo.
    #[arg(long, requires = "from_bags")]
    obs_topic: Option<String>,
    /// Stop at the first checkpoint at or past this progress (env steps; updates with
    /// --from-bags) instead of the budget; `--resume` continues the same run.
    #[arg(long)]
    stop_at: Option<u64>,
}

/// `rz_train eval`.
#[derive(Args)]
struct EvalCli {
    /// Run folder with config.json and checkpoint/.
    #[arg(long)]
    checkpoint: PathBuf,
    #[arg(long, default_value_t = 50, allow_negative_numbers = true)]
    episodes: i64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// none | uniform | gaussian | mad (white-box) | critic (white-box: the preferred action of
    /// lowest one-step value in the agent's own model) | ppo:ADV_DIR | ddpg:ADV_DIR | corner:SIGNS
    /// (a constant corner of the box, e.g. +-+-) | switch:SIGNS@P (the corner flipped every P
    /// steps) | stealth:SIGNS[@S] (white-box on the bias filter: an offset that follows the
    /// agent's fitted dynamics)
    #[arg(long, default_value = "none")]
    attack: String,
    /// l_inf budget of the attack (raw observation units; default 0, or the learned
    /// adversary's training budget).
    #[arg(long, allow_negative_numbers = true)]
    eps: Option<f64>,
    /// Unit of eps: raw (observation units) | std (standard deviations of the agent's
    /// frozen observation normaliser, per dimension; the SA-PPO/ATLA convention).
    #[arg(long, default_value = "raw")]
    eps_unit: String,
    /// Where to write the JSON report.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Simulations per search for this evaluation instead of the agent's own (the JSON
    /// records the number used). For studying search budget; results tables use the default.
    #[arg(long, allow_negative_numbers = true)]
    simulations: Option<i64>,
    /// The search's root rule for this evaluation instead of the agent's own: puct | gumbel
    /// (Gumbel MuZero's sequential halving; the JSON records the rule used).
    #[arg(long)]
    search_root: Option<String>,
    /// Record every episode into this MCAP bag (clean and perturbed observations,
    /// attacker mode and eps, search info, actions, rewards).
    #[arg(long)]
    record: Option<PathBuf>,
    /// The agent's run-time defense: none | ball[,radius=R][,unit=raw|std][,agg=min|mean]
    /// [,points=N] (the eps-ball max-min over the searched children; radius: --eps).
    #[arg(long)]
    defense: Option<String>,
    /// History-aware observation filter, before the search and any --defense:
    /// none | bias[,radius=R][,unit=raw|std][,drift=D][,rho=P][,noise=N][,pin=on|off] (a Kalman filter that
    /// estimates the attacker's offset against linear dynamics fitted on the agent's own clean
    /// episodes; radius: --eps).
    #[arg(long)]
    filter: Option<String>,
}

/// `rz_train adversary`.
#[derive(Args)]
struct AdversaryCli {
    /// The victim's run folder.
    #[arg(long)]
    victim: PathBuf,
    /// ppo | ddpg
    #[arg(long, default_value = "ppo")]
    algo: String,
    /// l_inf budget (in --eps-unit).
    #[arg(long, allow_negative_numbers = true)]
    eps: f64,
    /// Unit of eps: raw (observation units) | std (standard deviations of the agent's
    /// frozen observation normaliser, per dimension; the SA-PPO/ATLA convention).
    #[arg(long, default_value = "raw")]
    eps_unit: String,
    /// Environment-step budget of the adversary's training.
    #[arg(long, allow_negative_numbers = true)]
    env_steps: i64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Adversary folder (adversary.json, actor.bpk, metrics.jsonl, learning_curve.png).
    #[arg(long)]
    out: PathBuf,
    /// JSON of adversary hyperparameters ({"ppo": {...}, "ddpg": {...}}; unknown keys are errors).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The victim's run-time defense, in the loop of every training step:
    /// none | ball[,radius=R][,unit=raw|std][,agg=min|mean][,points=N] (radius: --eps).
    #[arg(long)]
    defense: Option<String>,
    /// History-aware observation filter, before the search and any --defense:
    /// none | bias[,radius=R][,unit=raw|std][,drift=D][,rho=P][,noise=N][,pin=on|off] (a Kalman filter that
    /// estimates the attacker's offset against linear dynamics fitted on the agent's own clean
    /// episodes; radius: --eps).
    #[arg(long)]
    filter: Option<String>,
}

/// `rz_train baseline` (see `rz_train::baseline`).
#[derive(Args)]
struct BaselineCli {
    /// The task: pendulum | gym:ID (continuous actions).
    #[arg(long)]
    env: String,
    /// JSON keyword arguments of a gymnasium env.
    #[arg(long)]
    env_kwargs: Option<String>,
    /// ppo | atla-ppo
    #[arg(long)]
    algo: String,
    /// The ATLA adversary's l_inf budget (atla-ppo), in --eps-unit.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    eps: f64,
    /// raw (observation units) | std (standard deviations of the agent's running observation
    /// normaliser, as it stands at each round: the SA-PPO/ATLA convention).
    #[arg(long, default_value = "raw")]
    eps_unit: String,
    /// Agent env steps to train for.
    #[arg(long, allow_negative_numbers = true)]
    env_steps: i64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The baseline folder written.
    #[arg(long)]
    out: PathBuf,
    /// JSON of settings ({"agent": {PPO}, "adversary": {PPO}, "agent_iterations": 1,
    /// "adversary_iterations": 1}; unknown keys are errors).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Agent env steps between two metrics lines, each with a greedy evaluation.
    #[arg(long, default_value_t = 10_000)]
    eval_every: u64,
    /// Episodes of each of those evaluations.
    #[arg(long, default_value_t = 5)]
    eval_episodes: usize,
    /// Episodes of the final evaluation (OUT/eval.json).
    #[arg(long, default_value_t = 10)]
    final_episodes: usize,
}

/// `rz_train robustness` (see `rz_train::robustness`).
#[derive(Args)]
struct RobustnessCli {
    /// The agent's run-time defense, on in every row at every eps (radius: that eps) and in
    /// the loop of every adversary trained: none | ball[,radius=R][,unit=raw|std]
    /// [,agg=min|mean][,points=N].
    #[arg(long)]
    defense: Option<String>,
    /// History-aware observation filter, before the search and any --defense:
    /// none | bias[,radius=R][,unit=raw|std][,drift=D][,rho=P][,noise=N][,pin=on|off] (a Kalman filter that
    /// estimates the attacker's offset against linear dynamics fitted on the agent's own clean
    /// episodes; radius: --eps).
    #[arg(long)]
    filter: Option<String>,
    /// The agent's run folder.
    #[arg(long)]
    checkpoint: PathBuf,
    /// l_inf budgets (in --eps-unit), comma-separated, the headline first; each gets its own
    /// adaptive portfolio.
    #[arg(
        long,
        value_delimiter = ',',
        required = true,
        allow_negative_numbers = true
    )]
    eps: Vec<f64>,
    /// Unit of eps: raw (observation units) | std (standard deviations of the agent's
    /// frozen observation normaliser, per dimension; the SA-PPO/ATLA convention).
    #[arg(long, default_value = "raw")]
    eps_unit: String,
    /// Report folder (a rerun into it reuses the adversaries it already trained).
    #[arg(long)]
    out: PathBuf,
    /// The fixed attacker the agent was trained against (the paper's protocol).
    #[arg(long)]
    seen: Option<PathBuf>,
    /// A fixed attacker trained against another agent (repeatable).
    #[arg(long)]
    transfer: Vec<PathBuf>,
    /// An adversary already trained against this agent, ppo:DIR or ddpg:DIR (repeatable);
    /// it joins the adaptive portfolio at the eps it was trained at.
    #[arg(long)]
    adaptive: Vec<String>,
    /// PPO adversaries per setting trained against the agent at every eps (seeds adv-seed,
    /// adv-seed + 1, ...).
    #[arg(long, default_value_t = 3)]
    ppo_seeds: usize,
    /// PPO settings of the portfolio: default (the adversary config) and entropy (entropy
    /// bonus 0.01, a third of the learning rate), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "default,entropy")]
    ppo_settings: Vec<String>,
    /// Leave DDPG out of the portfolio.
    #[arg(long)]
    no_ddpg: bool,
    /// Leave the white-box mad out of the portfolio.
    #[arg(long)]
    no_mad: bool,
    /// Add the white-box critic attack to the portfolio (the perturbation whose preferred
    /// action has the lowest one-step value in the agent's own model).
    #[arg(long)]
    critic: bool,
    /// Random corners of the eps-box screened when the observation has more than 8
    /// dimensions (up to 8 all 2^d are); 0: no corner search.
    #[arg(long, default_value_t = 64)]
    corners: usize,
    /// Screening episodes per corner.
    #[arg(long, default_value_t = 5)]
    corner_episodes: usize,
    #[arg(long, default_value_t = 50, allow_negative_numbers = true)]
    episodes: i64,
    /// Environment steps of each adversary trained here.
    #[arg(long, default_value_t = 30_000, allow_negative_numbers = true)]
    adv_steps: i64,
    /// Evaluation seed (corners are screened on seed + 1).
    #[arg(long, default_value_t = 12345)]
    seed: u64,
    /// First seed of the adversaries' training.
    #[arg(long, default_value_t = 0)]
    adv_seed: u64,
    /// JSON of adversary hyperparameters.
    #[arg(long)]
    adv_config: Option<PathBuf>,
}

/// Keeps a worst-case run's `--adversary` in its folder (`worst_case.json`), for `--resume`
/// and for the seen-attacker protocol.
fn record_adversary(spec: Option<&str>, cfg: &TrainConfig, out: &std::path::Path) -> Result<()> {
    if let (Some(s), true) = (spec, cfg.collects_worst_case()) {
        let record = rz_store::checkpoint::WorstCase {
            adversary: s.to_string(),
        };
        rz_store::checkpoint::save_worst_case(out, &record)?;
    }
    Ok(())
}

/// The `--adversary` a resumed run continues under: the one its folder recorded
/// (`worst_case.json`). Given again it must be the same; a run started before the record
/// existed needs it given, and records it then.
fn resumed_adversary(
    given: Option<&str>,
    cfg: &TrainConfig,
    dir: &std::path::Path,
) -> Result<Option<String>> {
    let recorded = rz_store::checkpoint::load_worst_case(dir)?.map(|w| w.adversary);
    match (recorded, given) {
        (Some(r), Some(g)) if r != g => bail!(
            "{} was trained under --adversary '{r}' ({}); --resume continues the same run, so \
             --adversary '{g}' cannot replace it (leave it out)",
            dir.display(),
            rz_store::checkpoint::WORST_CASE
        ),
        (Some(r), _) => Ok(Some(r)),
        (None, g) => {
            record_adversary(g, cfg, dir)?;
            Ok(g.map(str::to_string))
        }
    }
}

/// `rz_train train`: resume a run, retrain from bags, or start a new run.
fn train_cmd(t: TrainCli) -> Result<()> {
    if let Some(dir) = &t.resume {
        let cfg = rz_store::config::load_full(&dir.join("config.json"))?;
        if cfg.offline.is_some() {
            train::run_offline(cfg, t.obs_topic.as_deref(), dir, true, t.stop_at)
                .context("resuming offline training")?;
            return Ok(());
        }
        let adversary = resumed_adversary(t.adversary.as_deref(), &cfg, dir)?;
        let (wc, refresh_from) = worst_case_setup(adversary.as_deref(), &cfg, Some(dir))?;
        train::run(cfg, wc, refresh_from, dir, true, t.stop_at).context("resuming training")?;
        return Ok(());
    }
    if !t.from_bags.is_empty() {
        return offline_train(OfflineArgs {
            env: t.env,
            algo: t.algo,
            ablation: t.ablation,
            eps: t.eps,
            seed: t.seed,
            out: t.out,
            config: t.config,
            from_bags: t.from_bags,
            updates: t.updates,
            init: t.init,
            no_reanalyse: t.no_reanalyse,
            obs_topic: t.obs_topic,
            stop_at: t.stop_at,
        });
    }
    let cfg = new_run_config(&t)?;
    let out = t.out.context("--out is required")?;
    let (wc, refresh_from) = worst_case_setup(t.adversary.as_deref(), &cfg, None)?;
    record_adversary(t.adversary.as_deref(), &cfg, &out)?;
    if train::run(cfg, wc, refresh_from, &out, false, t.stop_at)? {
        eprintln!("trained: {}", out.display());
    }
    Ok(())
}

/// A new run's config: the environment's defaults, the `--config` overlay, then the flags.
fn new_run_config(t: &TrainCli) -> Result<TrainConfig> {
    let env = EnvSpec::parse(
        t.env
            .as_deref()
            .context("--env is required (cartpole | pendulum | gym:ID)")?,
        t.env_kwargs.as_deref(),
    )?;
    let algo = Algo::parse(&t.algo)?;
    let steps = t.env_steps.context("--env-steps is required")?;
    if steps <= 0 {
        bail!("--env-steps must be positive, got {steps}");
    }
    if t.out.is_none() {
        bail!("--out is required");
    }
    let mut cfg = TrainConfig::for_spec(env.clone(), t.seed, steps as u64);
    cfg.algo = algo;
    if let Some(path) = &t.config {
        cfg = rz_store::config::load_overlay(&cfg, path)?;
        // The CLI's own flags win over the file for the run's identity.
        cfg.env = env;
        cfg.algo = algo;
        cfg.seed = t.seed;
        cfg.env_steps = steps as u64;
    }
    if let Some(a) = &t.ablation {
        if algo != Algo::Robustzero {
            bail!("--ablation applies to --algo robustzero only");
        }
        cfg.robust.ablation = Some(Ablation::parse(a)?);
    }
    if let Some(e) = t.eps {
        cfg.robust.eps = Epsilon::new(e)?.get();
    }
    if let Some(u) = &t.eps_unit {
        cfg.robust.eps_unit = EpsUnit::parse(u)?;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// A `--search-root` value.
fn parse_root(name: &str) -> Result<RootRule> {
    match name {
        "puct" => Ok(RootRule::Puct),
        "gumbel" => Ok(RootRule::Gumbel),
        other => bail!("--search-root must be puct or gumbel, got {other:?}"),
    }
}

/// `rz_train eval`.
fn eval_cmd(e: EvalCli) -> Result<()> {
    if e.episodes <= 0 {
        bail!("--episodes must be positive, got {}", e.episodes);
    }
    let simulations = match e.simulations {
        None => None,
        Some(n) if (1..=i64::from(u32::MAX)).contains(&n) => Some(n as u32),
        Some(n) => bail!("--simulations must be positive, got {n}"),
    };
    let eps = e.eps.map(Epsilon::new).transpose()?;
    let mut defense = DefensePlan::parse(e.defense.as_deref(), e.filter.as_deref())?;
    let report = eval::run(
        &e.checkpoint,
        e.episodes as usize,
        e.seed,
        &e.attack,
        eps,
        EpsUnit::parse(&e.eps_unit)?,
        eval::SearchOverride {
            simulations,
            root: e.search_root.as_deref().map(parse_root).transpose()?,
        },
        &mut defense,
        e.record.as_deref(),
    )?;
    if let Some(path) = &e.record {
        eprintln!("recorded {} episodes: {}", report.episodes, path.display());
    }
    println!(
        "{} {} | attack {} eps {} {} | {} episodes: {:.2} ± {:.2}",
        report.env,
        report.algo,
        report.attack,
        report.eps,
        report.eps_unit.name(),
        report.episodes,
        report.mean,
        report.std
    );
    if let Some(d) = &report.defense {
        match d.stats {
            Some(s) => println!(
                "defense {}: {} of {} decisions overridden",
                d.spec, s.overrides, s.decisions
            ),
            None => println!("defense {}", d.spec),
        }
    }
    if let Some(path) = e.json {
        eval::write(&report, &path)?;
    }
    Ok(())
}

/// `rz_train adversary`.
fn adversary_cmd(a: AdversaryCli) -> Result<()> {
    let eps = Epsilon::new(a.eps)?;
    let unit = EpsUnit::parse(&a.eps_unit)?;
    let algo = AdvAlgo::parse(&a.algo)?;
    if a.env_steps <= 0 {
        bail!("--env-steps must be positive, got {}", a.env_steps);
    }
    let cfg = adversary_config(a.config.as_deref())?;
    let steps = a.env_steps as u64;
    let defense = DefensePlan::parse(a.defense.as_deref(), a.filter.as_deref())?;
    let t = adversary::train(adversary::AdversaryJob {
        victim: &a.victim,
        algo,
        eps,
        unit,
        env_steps: steps,
        seed: a.seed,
        out: &a.out,
        config: cfg,
        defense: &defense,
        quiet: false,
    })?;
    eprintln!(
        "trained {} adversary in {:.0} s: victim return in the last tenth {}; wrote {}",
        algo.name(),
        t.meta.wall_s,
        t.meta
            .final_victim_return
            .map_or("n/a".into(), |v| format!("{v:.1}")),
        a.out.display()
    );
    Ok(())
}

/// `rz_train dynamics`.
fn dynamics_cmd(
    dir: &std::path::Path,
    out: &std::path::Path,
    episodes: usize,
    seed: u64,
) -> Result<()> {
    if episodes == 0 {
        bail!("--episodes must be positive");
    }
    let device = Backend::Flex.device()?;
    let agent = rz_store::checkpoint::load_agent(dir, &device)?;
    let d = rz_train::defense::fit_dynamics(&agent, episodes, seed)?;
    eval::write(&d, out)?;
    let worst = d.residual_var.iter().fold(0.0f64, |m, v| m.max(*v)).sqrt();
    eprintln!(
        "fitted on {} transitions (largest residual std {worst:.2e}); wrote {}",
        d.transitions,
        out.display()
    );
    Ok(())
}

fn robustness_cmd(c: RobustnessCli) -> Result<()> {
    let eps = c
        .eps
        .iter()
        .map(|&e| Epsilon::new(e))
        .collect::<Result<Vec<_>, _>>()?;
    if c.episodes <= 0 {
        bail!("--episodes must be positive, got {}", c.episodes);
    }
    if c.adv_steps <= 0 {
        bail!("--adv-steps must be positive, got {}", c.adv_steps);
    }
    if c.corners > 0 && c.corner_episodes == 0 {
        bail!("--corner-episodes must be positive when corners are searched");
    }
    let given = c
        .adaptive
        .iter()
        .map(|s| match eval::AttackSpec::parse(s)? {
            eval::AttackSpec::Learned(algo, dir) => Ok((algo, dir)),
            _ => bail!("--adaptive takes ppo:DIR or ddpg:DIR, got '{s}'"),
        })
        .collect::<Result<Vec<_>>>()?;
    let ppo_settings = c
        .ppo_settings
        .iter()
        .map(|s| robustness::PpoSetting::parse(s))
        .collect::<Result<Vec<_>, _>>()?;
    let args = robustness::RobustnessArgs {
        checkpoint: c.checkpoint,
        eps,
        eps_unit: EpsUnit::parse(&c.eps_unit)?,
        out: c.out,
        seen: c.seen,
        transfer: c.transfer,
        portfolio: robustness::Portfolio {
            ppo_seeds: c.ppo_seeds,
            ppo_settings,
            ddpg: !c.no_ddpg,
            mad: !c.no_mad,
            critic: c.critic,
            corners: c.corners,
            corner_episodes: c.corner_episodes,
            given,
        },
        episodes: c.episodes as usize,
        adv_steps: c.adv_steps as u64,
        seed: c.seed,
        adv_seed: c.adv_seed,
        adv_config: adversary_config(c.adv_config.as_deref())?,
        defense: DefensePlan::parse(c.defense.as_deref(), c.filter.as_deref())?,
    };
    let report = robustness::run(&args)?;
    println!("{}", robustness::markdown(&report));
    eprintln!("wrote {}", args.out.join("report.md").display());
    Ok(())
}

fn baseline_cmd(b: BaselineCli) -> Result<()> {
    if b.env_steps <= 0 {
        bail!("--env-steps must be positive, got {}", b.env_steps);
    }
    if b.eval_every == 0 || b.eval_episodes == 0 || b.final_episodes == 0 {
        bail!("--eval-every, --eval-episodes and --final-episodes must be positive");
    }
    let config = match &b.config {
        None => rz_core::atla::AtlaConfig::default(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?
        }
    };
    let args = rz_train::baseline::BaselineArgs {
        env: EnvSpec::parse(&b.env, b.env_kwargs.as_deref())?,
        algo: rz_train::baseline::BaselineAlgo::parse(&b.algo)?,
        eps: Epsilon::new(b.eps)?,
        eps_unit: EpsUnit::parse(&b.eps_unit)?,
        env_steps: b.env_steps as u64,
        seed: b.seed,
        out: b.out,
        config,
        eval_every: b.eval_every,
        eval_episodes: b.eval_episodes,
        final_episodes: b.final_episodes,
    };
    rz_train::baseline::run(&args)?;
    eprintln!("trained: {}", args.out.display());
    Ok(())
}

fn adversary_config(path: Option<&std::path::Path>) -> Result<AdversaryConfig> {
    let Some(path) = path else {
        return Ok(AdversaryConfig::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn played(args: &[&str]) -> Option<PathBuf> {
        let cli = Cli::try_parse_from(std::iter::once("rz_train").chain(args.iter().copied()))
            .expect("parses");
        played_run(&cli.command).map(std::path::Path::to_path_buf)
    }

    #[test]
    fn commands_that_play_a_saved_run_take_its_float_mode() {
        assert_eq!(played(&["eval", "--checkpoint", "r/a"]), Some("r/a".into()));
        let adv = [
            "adversary",
            "--victim",
            "r/v",
            "--eps",
            "0.2",
            "--env-steps",
            "10",
        ];
        assert_eq!(
            played(&[&adv[..], &["--out", "o"]].concat()),
            Some("r/v".into())
        );
        let rob = [
            "robustness",
            "--checkpoint",
            "r/b",
            "--eps",
            "0.2",
            "--out",
            "o",
        ];
        assert_eq!(played(&rob), Some("r/b".into()));
        let offline = [
            "train",
            "--from-bags",
            "b.mcap",
            "--updates",
            "5",
            "--out",
            "o",
        ];
        assert_eq!(
            played(&[&offline[..], &["--init", "r/i"]].concat()),
            Some("r/i".into())
        );
        // Training runs set their own config's mode (train::run / run_offline).
        assert_eq!(played(&offline), None);
        assert_eq!(played(&["train", "--resume", "r/c"]), None);
        let online = [
            "train",
            "--env",
            "cartpole",
            "--env-steps",
            "10",
            "--out",
            "o",
        ];
        assert_eq!(played(&online), None);
        assert_eq!(played(&["plot", "--run", "r/p"]), None);
    }
}
