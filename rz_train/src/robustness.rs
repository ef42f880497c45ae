//! `rz_train robustness`: the full robustness table of one agent (SPEC section 5).
//!
//! Natural (no attack), worst-case (a PPO adversary trained against this agent, unless one is
//! given), random-case (uniform noise), the unseen attacks (Gaussian noise, a DDPG adversary,
//! the white-box `mad`), and an ε sweep (0, ε/2, ε, 1.5ε, 2ε) for uniform noise and the PPO
//! adversary. Writes `report.json`, `report.md`, `return_vs_eps.png`, every evaluation's JSON
//! under `evals/`, and the adversaries it trained under `adversary_ppo/` and `adversary_ddpg/`.

use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{TrainError, io};
use crate::eval::{AttackSpec, EvalReport, PreparedAttack, run_agent, write};
use crate::plot::{Series, lines};
use rz_core::adversary::{AdvAlgo, AdversaryConfig};
use rz_core::perturb::{EpsUnit, Epsilon};
use rz_store::adversary::AdversaryMeta;
use rz_store::checkpoint::load_agent;

/// What the command was asked to do.
#[derive(Clone, Debug)]
pub struct RobustnessArgs {
    /// The agent's run folder.
    pub checkpoint: PathBuf,
    /// The headline budget.
    pub eps: Epsilon,
    /// Its unit (and that of every attack and adversary here). In std units the white-box
    /// `mad` row is left out: it takes raw units only.
    pub eps_unit: EpsUnit,
    /// Report folder.
    pub out: PathBuf,
    /// A PPO (worst-case) adversary to use instead of training one.
    pub adversary: Option<PathBuf>,
    /// A DDPG adversary to use instead of training one.
    pub ddpg_adversary: Option<PathBuf>,
    /// Evaluation episodes per scenario.
    pub episodes: usize,
    /// Environment steps of each adversary trained here.
    pub adv_steps: u64,
    /// Evaluation seed.
    pub seed: u64,
    /// Seed of the adversaries' training.
    pub adv_seed: u64,
    /// Adversary hyperparameters.
    pub adv_config: AdversaryConfig,
}

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// natural | worst-case | random | unseen: gaussian | unseen: ddpg | unseen: mad.
    pub scenario: String,
    /// The attack's name.
    pub attack: String,
    /// Whether the attack reads the victim's networks.
    pub white_box: bool,
    /// Budget.
    pub eps: f64,
    /// Mean return.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Largest ‖õ − o‖∞ applied.
    pub max_linf_observed: f32,
    /// Model queries (mad only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queries: Option<u64>,
    /// Seconds the evaluation took.
    pub wall_s: f64,
}

/// One point of an ε sweep.
#[derive(Clone, Debug, Serialize)]
pub struct SweepPoint {
    /// Budget.
    pub eps: f64,
    /// Mean return.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
}

/// An adversary used by the report.
#[derive(Clone, Debug, Serialize)]
pub struct AdversaryInfo {
    /// Its folder.
    pub dir: String,
    /// Trained here (true) or given (false).
    pub trained_here: bool,
    /// Its metadata.
    pub meta: AdversaryMeta,
}

/// `report.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// The agent's folder.
    pub checkpoint: String,
    /// Environment.
    pub env: String,
    /// Agent algorithm.
    pub algo: String,
    /// The agent's training steps.
    pub agent_env_steps: u64,
    /// Headline ε.
    pub eps: f64,
    /// ε units.
    pub eps_unit: EpsUnit,
    /// Episodes per scenario.
    pub episodes: usize,
    /// Evaluation seed.
    pub seed: u64,
    /// The table.
    pub rows: Vec<Row>,
    /// Uniform-noise sweep.
    pub sweep_uniform: Vec<SweepPoint>,
    /// PPO-adversary sweep.
    pub sweep_ppo: Vec<SweepPoint>,
    /// The PPO adversary.
    pub ppo_adversary: AdversaryInfo,
    /// The DDPG adversary.
    pub ddpg_adversary: AdversaryInfo,
    /// Whether the PPO adversary's mean return is below the uniform attack's at ε (it must be,
    /// for it to count as the worst case).
    pub ppo_below_uniform: bool,
    /// Total seconds.
    pub wall_s: f64,
}

fn adversary_for(
    algo: AdvAlgo,
    given: &Option<PathBuf>,
    args: &RobustnessArgs,
) -> Result<(PathBuf, bool), TrainError> {
    if let Some(dir) = given {
        return Ok((dir.clone(), false));
    }
    let dir = args.out.join(format!("adversary_{}", algo.name()));
    eprintln!(
        "training a {} adversary ({} env steps) into {}",
        algo.name(),
        args.adv_steps,
        dir.display()
    );
    crate::adversary::train(
        &args.checkpoint,
        algo,
        args.eps,
        args.eps_unit,
        args.adv_steps,
        args.adv_seed,
        &dir,
        args.adv_config.clone(),
        false,
    )?;
    Ok((dir, true))
}

/// Runs the whole protocol.
pub fn run(args: &RobustnessArgs) -> Result<Report, TrainError> {
    let start = Instant::now();
    let device = rz_core::net::backend::Backend::Flex.device()?;
    let agent = load_agent(&args.checkpoint, &device)?;
    let env = &agent.config.env.clone();
    let obs_dim = agent.state.spec.obs_dim;
    // Check given adversaries before any slow work.
    for d in [&args.adversary, &args.ddpg_adversary]
        .into_iter()
        .flatten()
    {
        rz_store::adversary::load(d, env, obs_dim, args.eps)?;
    }
    std::fs::create_dir_all(&args.out).map_err(io(&args.out))?;
    let (ppo_dir, ppo_here) = adversary_for(AdvAlgo::Ppo, &args.adversary, args)?;
    let (ddpg_dir, ddpg_here) = adversary_for(AdvAlgo::Ddpg, &args.ddpg_adversary, args)?;
    let eps = Some(args.eps);
    let evals = args.out.join("evals");
    let run = |scenario: &str, spec: AttackSpec, e: Option<Epsilon>, file: String| {
        let t = Instant::now();
        let prepared = PreparedAttack::new(spec, e, args.eps_unit, &agent)?;
        let r = run_agent(
            &agent,
            &args.checkpoint,
            &prepared,
            args.episodes,
            args.seed,
            None,
        )?;
        write(&r, &evals.join(file))?;
        eprintln!(
            "{scenario:>16}: {} eps {} -> {:.2} ± {:.2} ({:.0} s)",
            r.attack,
            r.eps,
            r.mean,
            r.std,
            t.elapsed().as_secs_f64()
        );
        Ok::<(EvalReport, f64), TrainError>((r, t.elapsed().as_secs_f64()))
    };
    let e = args.eps.get();
    let plan: Vec<(&str, AttackSpec, Option<Epsilon>, String)> = vec![
        (
            "natural",
            AttackSpec::Noise("none".into()),
            None,
            "natural.json".into(),
        ),
        (
            "worst-case",
            AttackSpec::Learned(AdvAlgo::Ppo, ppo_dir.clone()),
            eps,
            format!("ppo_eps{e}.json"),
        ),
        (
            "random",
            AttackSpec::Noise("uniform".into()),
            eps,
            format!("uniform_eps{e}.json"),
        ),
        (
            "unseen: gaussian",
            AttackSpec::Noise("gaussian".into()),
            eps,
            format!("gaussian_eps{e}.json"),
        ),
        (
            "unseen: ddpg",
            AttackSpec::Learned(AdvAlgo::Ddpg, ddpg_dir.clone()),
            eps,
            format!("ddpg_eps{e}.json"),
        ),
        (
            "unseen: mad",
            AttackSpec::Mad,
            eps,
            format!("mad_eps{e}.json"),
        ),
    ];
    let mut rows = Vec::new();
    let mut by_scenario = std::collections::HashMap::new();
    for (scenario, spec, ee, file) in plan {
        if args.eps_unit == EpsUnit::Std && spec == AttackSpec::Mad {
            eprintln!("robustness: the white-box mad row is left out in std units (raw only)");
            continue;
        }
        let (r, wall) = run(scenario, spec, ee, file)?;
        rows.push(Row {
            scenario: scenario.into(),
            attack: r.attack.clone(),
            white_box: r.white_box,
            eps: r.eps,
            mean: r.mean,
            std: r.std,
            max_linf_observed: r.max_linf_observed,
            queries: r.queries,
            wall_s: wall,
        });
        by_scenario.insert(scenario.to_string(), r);
    }
    // Sweeps: ε = 0 is the natural run and ε the table's rows (the same seeds give the same
    // episodes), so only ε/2, 1.5ε and 2ε are evaluated anew.
    let point = |r: &EvalReport| SweepPoint {
        eps: r.eps,
        mean: r.mean,
        std: r.std,
    };
    let natural = &by_scenario["natural"];
    let mut sweep_uniform = vec![SweepPoint {
        eps: 0.0,
        ..point(natural)
    }];
    let mut sweep_ppo = vec![SweepPoint {
        eps: 0.0,
        ..point(natural)
    }];
    for f in [0.5, 1.0, 1.5, 2.0] {
        // Rounded so 1.5 × 0.2 reads 0.3 in file names and tables.
        let ef = Epsilon::new((e * f * 1e9).round() / 1e9)?;
        if f == 1.0 {
            sweep_uniform.push(point(&by_scenario["random"]));
            sweep_ppo.push(point(&by_scenario["worst-case"]));
            continue;
        }
        let (u, _) = run(
            "sweep",
            AttackSpec::Noise("uniform".into()),
            Some(ef),
            format!("uniform_eps{}.json", ef.get()),
        )?;
        sweep_uniform.push(point(&u));
        let (p, _) = run(
            "sweep",
            AttackSpec::Learned(AdvAlgo::Ppo, ppo_dir.clone()),
            Some(ef),
            format!("ppo_eps{}.json", ef.get()),
        )?;
        sweep_ppo.push(point(&p));
    }
    let info = |dir: &Path, here: bool| -> Result<AdversaryInfo, TrainError> {
        let (meta, _) = rz_store::adversary::load(dir, env, obs_dim, args.eps)?;
        Ok(AdversaryInfo {
            dir: dir.display().to_string(),
            trained_here: here,
            meta,
        })
    };
    let ppo_below_uniform = by_scenario["worst-case"].mean < by_scenario["random"].mean;
    let report = Report {
        checkpoint: args.checkpoint.display().to_string(),
        env: env.name().into(),
        algo: agent.config.algo.name().into(),
        agent_env_steps: agent.state.env_steps,
        eps: e,
        eps_unit: EpsUnit::Raw,
        episodes: args.episodes,
        seed: args.seed,
        rows,
        sweep_uniform,
        sweep_ppo,
        ppo_adversary: info(&ppo_dir, ppo_here)?,
        ddpg_adversary: info(&ddpg_dir, ddpg_here)?,
        ppo_below_uniform,
        wall_s: start.elapsed().as_secs_f64(),
    };
    let path = args.out.join("report.json");
    let text = serde_json::to_string_pretty(&report).map_err(|e| TrainError::Json {
        path: path.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&path, text + "\n").map_err(io(&path))?;
    let md = args.out.join("report.md");
    std::fs::write(&md, markdown(&report)).map_err(io(&md))?;
    let pts = |s: &[SweepPoint]| s.iter().map(|p| (p.eps, p.mean)).collect::<Vec<_>>();
    lines(
        &args.out.join("return_vs_eps.png"),
        &format!(
            "{} {} under attack (eps in raw observation units)",
            report.algo, report.env
        ),
        "eps (l_inf, raw units)",
        &format!("mean return over {} episodes", args.episodes),
        &[
            Series {
                label: "uniform noise".into(),
                points: pts(&report.sweep_uniform),
            },
            Series {
                label: "PPO adversary".into(),
                points: pts(&report.sweep_ppo),
            },
        ],
    )?;
    Ok(report)
}

/// The report as a Markdown page.
pub fn markdown(r: &Report) -> String {
    let mut s = format!(
        "# Robustness of {} on {} (ε = {}, raw observation units)\n\n\
         Agent `{}` ({} training env steps); {} evaluation episodes per row, seed {}. \
         ε is an l_inf budget on the **raw** observation (not normalised). \
         Every attack is black-box except `mad`, which is **white-box** (it reads the agent's own \
         representation and prediction networks).\n\n\
         | scenario | attack | box | ε | return (mean ± std) | max ‖õ−o‖∞ | queries |\n\
         |---|---|---|---|---|---|---|\n",
        r.algo, r.env, r.eps, r.checkpoint, r.agent_env_steps, r.episodes, r.seed
    );
    for row in &r.rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} ± {:.1} | {:.4} | {} |\n",
            row.scenario,
            row.attack,
            if row.white_box { "white" } else { "black" },
            row.eps,
            row.mean,
            row.std,
            row.max_linf_observed,
            row.queries.map_or("".into(), |q| q.to_string())
        ));
    }
    s.push_str("\n## ε sweep (mean ± std)\n\n| ε | uniform | PPO adversary |\n|---|---|---|\n");
    for (u, p) in r.sweep_uniform.iter().zip(&r.sweep_ppo) {
        s.push_str(&format!(
            "| {} | {:.1} ± {:.1} | {:.1} ± {:.1} |\n",
            u.eps, u.mean, u.std, p.mean, p.std
        ));
    }
    let adv = |a: &AdversaryInfo| {
        format!(
            "`{}` ({}, trained {} for {} env steps in {:.0} s at ε = {}; victim return in the last \
             tenth of its training: {})",
            a.dir,
            a.meta.algo.name(),
            if a.trained_here { "here" } else { "before" },
            a.meta.env_steps,
            a.meta.wall_s,
            a.meta.eps.get(),
            a.meta
                .final_victim_return
                .map_or("n/a".into(), |v| format!("{v:.1}"))
        )
    };
    s.push_str(&format!(
        "\n## Adversaries\n\n- worst case: {}\n- unseen: {}\n\nLearning curves: \
         `learning_curve.png` in each adversary folder.\n\n",
        adv(&r.ppo_adversary),
        adv(&r.ddpg_adversary)
    ));
    s.push_str(if r.ppo_below_uniform {
        "**Worst-case check: passed** — the PPO adversary's mean return is below the uniform \
         attack's at the same ε.\n"
    } else {
        "**Worst-case check: FAILED** — the PPO adversary is not below uniform noise at the same \
         ε; it is under-trained (see its learning curve) and its row is not a worst case.\n"
    });
    s
}
