//! `rz_gym_bench`: env-worker stepping against gymnasium's own vector env at the same N.
//!
//! For each N: the worker's vector env stepped from Rust with random actions (framing, pipes
//! and the action mapping included), then the same vector env stepped by itself inside the
//! worker with its own random actions for the same number of steps, alternating `--repeats`
//! times so both see the same background load; the medians are reported. One JSON line per N and
//! `--json FILE` with all of them (BENCHMARKS.md, "Gymnasium env workers").

use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use rand::{RngExt, SeedableRng};

use rz_core::space::Action;
use rz_gym::{GymSpec, VecEnv};

/// Env-worker stepping benchmark.
#[derive(Parser, Debug)]
struct Cli {
    /// gymnasium id.
    #[arg(long, default_value = "Hopper-v5")]
    env: String,
    /// Comma-separated N.
    #[arg(long, default_value = "8,16")]
    num_envs: String,
    /// Vector steps timed per N (each side).
    #[arg(long, default_value_t = 1000)]
    steps: u32,
    /// SyncVectorEnv instead of AsyncVectorEnv.
    #[arg(long)]
    sync: bool,
    /// Alternating (worker, gymnasium) timings per N; the medians are reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Write all results here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

fn random_actions(env: &VecEnv, rng: &mut rand::rngs::StdRng) -> Vec<Action> {
    let space = &env.spaces().action;
    (0..env.num_envs())
        .map(|_| Action {
            continuous: (0..space.continuous_dim())
                .map(|_| rng.random_range(-1.0..=1.0))
                .collect(),
            discrete: space
                .discrete
                .iter()
                .map(|&n| rng.random_range(0..n as u32))
                .collect(),
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn one(cli: &Cli, n: usize) -> Result<serde_json::Value> {
    let mut spec = GymSpec::new(&cli.env, n);
    spec.asynchronous = !cli.sync;
    let mut env = VecEnv::spawn(spec).with_context(|| format!("starting {} x{n}", cli.env))?;
    env.reset(0)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let batches: Vec<Vec<Action>> = (0..64).map(|_| random_actions(&env, &mut rng)).collect();
    for b in batches.iter().take(20) {
        env.step(b)?;
    }
    let (mut ours, mut native) = (Vec::new(), Vec::new());
    for _ in 0..cli.repeats.max(1) {
        let t = Instant::now();
        for s in 0..cli.steps as usize {
            env.step(&batches[s % batches.len()])?;
        }
        ours.push(t.elapsed().as_secs_f64());
        native.push(env.bench_native(cli.steps)?);
    }
    let (ours, native) = (median(&mut ours), median(&mut native));
    let (steps, nf) = (f64::from(cli.steps), n as f64);
    let v = serde_json::json!({
        "rz_gym_bench": cli.env, "num_envs": n, "vectorization": if cli.sync { "sync" } else { "async" },
        "steps": cli.steps, "repeats": cli.repeats.max(1),
        "worker_env_steps_per_s": steps * nf / ours,
        "gymnasium_env_steps_per_s": steps * nf / native,
        "ratio": native / ours,
    });
    env.close();
    Ok(v)
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let mut all = Vec::new();
    for n in cli.num_envs.split(',') {
        let n: usize = n
            .trim()
            .parse()
            .with_context(|| format!("--num-envs {n}"))?;
        let v = one(&cli, n)?;
        println!("{v}");
        all.push(v);
    }
    if let Some(p) = &cli.json {
        std::fs::write(p, serde_json::to_string_pretty(&all)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
