//! Lossless resume, end to end: a run stopped at a checkpoint (`--stop-at`) or killed with
//! SIGKILL at random moments and resumed (`--resume`) writes the same metrics lines as one
//! never interrupted (all fields but the wall clock), for S-MuZero, for RobustZero with a
//! refreshing PPO adversary and Reanalyse, and for an offline run from bags; a worst-case run
//! resumes under the `--adversary` it recorded without being told again; a damaged
//! checkpoint resumes from the previous one, or fails clearly when there is none.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

mod common;
use common::{TINY, bin, metrics_without_wall as metrics};

fn tmp(name: &str) -> PathBuf {
    common::tmp("resume", name)
}

fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `rz_train train` of a tiny CartPole S-MuZero run of `steps` into `run`.
fn smuzero(dir: &Path, run: &Path, steps: u32) -> Command {
    let cfg = dir.join("tiny.json");
    std::fs::write(&cfg, TINY).expect("write config");
    let mut c = bin();
    c.args(["train", "--env", "cartpole", "--algo", "smuzero"])
        .args(["--env-steps", &steps.to_string(), "--seed", "5", "--out"])
        .arg(run)
        .arg("--config")
        .arg(cfg);
    c
}

fn resume(run: &Path) -> Command {
    let mut c = bin();
    c.args(["train", "--resume"]).arg(run);
    c
}

fn run(mut c: Command) -> Output {
    c.output().expect("runs")
}

#[test]
fn a_run_stopped_at_a_checkpoint_resumes_exactly() {
    let dir = tmp("stop");
    let (a, b) = (dir.join("a"), dir.join("b"));
    assert_ok(&run(smuzero(&dir, &a, 900)));
    let mut first = smuzero(&dir, &b, 900);
    first.args(["--stop-at", "300"]);
    let out = run(first);
    assert_ok(&out);
    assert!(stderr(&out).contains("--stop-at"), "{}", stderr(&out));
    assert_eq!(metrics(&b).len(), 1, "stopped after the first interval");
    assert_ok(&run(resume(&b)));
    let lines = metrics(&a);
    assert_eq!(lines.len(), 3);
    assert_eq!(metrics(&b), lines);
    // The final states are the same too: the trainer state byte for byte, the weights as
    // played (the weight files differ in burn's parameter ids, which are per process).
    let read = |r: &Path| std::fs::read(r.join("checkpoint/trainer_state.bin")).expect("read");
    assert!(read(&a) == read(&b), "trainer_state.bin differs");
    assert_eq!(eval(&dir, &a), eval(&dir, &b));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_target_net_run_resumes_exactly_mid_interval() {
    // The value target network is saved with the checkpoint: made afresh from θ on resume,
    // it would bootstrap from other values until its next refresh.
    let dir = tmp("target");
    let mut cfg: serde_json::Value = serde_json::from_str(TINY).expect("json");
    cfg["value_bootstrap"] = "target-net".into();
    cfg["target_net_interval"] = 7.into();
    let path = dir.join("target.json");
    std::fs::create_dir_all(&dir).expect("mkdir");
    std::fs::write(&path, cfg.to_string()).expect("write config");
    let train = |run: &Path| {
        let mut c = bin();
        c.args(["train", "--env", "cartpole", "--algo", "smuzero"])
            .args(["--env-steps", "900", "--seed", "5", "--config"])
            .arg(&path)
            .arg("--out")
            .arg(run);
        c
    };
    let (a, b) = (dir.join("a"), dir.join("b"));
    assert_ok(&run(train(&a)));
    let mut first = train(&b);
    first.args(["--stop-at", "300"]);
    assert_ok(&run(first));
    let state: serde_json::Value = serde_json::from_slice(
        &std::fs::read(b.join("checkpoint/state.json")).expect("state.json"),
    )
    .expect("json");
    let (updates, at) = (
        state["updates"].as_u64(),
        state["target_copied_at"].as_u64(),
    );
    let (updates, at) = (updates.expect("updates"), at.expect("a saved target"));
    assert!(
        at < updates,
        "the stop must fall between two copies: {at} vs {updates}"
    );
    assert!(b.join("checkpoint/target.bpk").is_file());
    assert_ok(&run(resume(&b)));
    assert_eq!(metrics(&b), metrics(&a));
    let read = |r: &Path| std::fs::read(r.join("checkpoint/trainer_state.bin")).expect("read");
    assert!(read(&a) == read(&b), "trainer_state.bin differs");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The returns of a short greedy evaluation of `run` under uniform noise.
fn eval(dir: &Path, run: &Path) -> serde_json::Value {
    let json = dir.join("eval.json");
    let mut c = bin();
    c.args(["eval", "--checkpoint"])
        .arg(run)
        .args([
            "--episodes",
            "3",
            "--seed",
            "2",
            "--attack",
            "uniform",
            "--eps",
            "0.05",
        ])
        .arg("--json")
        .arg(&json);
    run_ok(c);
    let text = std::fs::read_to_string(&json).expect("eval json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["returns"].clone()
}

/// SplitMix64, for the kill delays (the seed is printed, so a failure can be replayed with
/// `RZ_KILL_SEED`).
fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[test]
fn a_run_killed_at_random_moments_resumes_to_the_same_metrics() {
    let dir = tmp("kill");
    let (a, b) = (dir.join("a"), dir.join("b"));
    let steps = 1500;
    let t0 = Instant::now();
    assert_ok(&run(smuzero(&dir, &a, steps)));
    let full = t0.elapsed().as_millis() as u64;
    let mut seed = std::env::var("RZ_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64)
        });
    eprintln!("RZ_KILL_SEED={seed}");
    let seed0 = seed;
    let mut kills = 0;
    // Kill after a random delay (up to 60% of a whole run) until a process gets to finish;
    // a process killed before it wrote config.json left nothing to resume and is rerun.
    for _ in 0..12 {
        let mut cmd = if b.join("config.json").is_file() {
            resume(&b)
        } else {
            smuzero(&dir, &b, steps)
        };
        let mut child = cmd
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawns");
        std::thread::sleep(Duration::from_millis(next(&mut seed) % (full * 6 / 10 + 1)));
        if child.try_wait().expect("wait").is_some() {
            break;
        }
        child.kill().expect("SIGKILL");
        child.wait().expect("reaped");
        kills += 1;
    }
    // (Zero kills is possible only when the machine ran this much faster than run A.)
    eprintln!("{kills} kills");
    let out = run(resume(&b));
    assert_ok(&out);
    assert_eq!(
        metrics(&b),
        metrics(&a),
        "RZ_KILL_SEED={seed0}, {kills} kills"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A tiny CartPole victim and a tiny PPO adversary trained against it, in `dir`.
fn adversary(dir: &Path) -> PathBuf {
    let victim = dir.join("victim");
    assert_ok(&run(smuzero(dir, &victim, 300)));
    let cfg = dir.join("adv.json");
    std::fs::write(
        &cfg,
        r#"{"ppo": {"num_envs": 4, "rollout_steps": 16, "epochs": 2, "minibatch": 32, "hidden": 8}}"#,
    )
    .expect("write adv config");
    let adv = dir.join("adv_ppo");
    let mut c = bin();
    c.args(["adversary", "--victim"])
        .arg(&victim)
        .args([
            "--algo",
            "ppo",
            "--eps",
            "0.1",
            "--env-steps",
            "128",
            "--seed",
            "1",
        ])
        .arg("--out")
        .arg(&adv)
        .arg("--config")
        .arg(&cfg);
    assert_ok(&run(c));
    adv
}

/// `TINY` with the worst-case attacker refreshed every 200 agent steps and Reanalyse on.
const TINY_ROBUST: &str = r#"{"num_envs": 4, "batch_size": 32, "min_replay_steps": 200, "steps_per_iteration": 64,
  "log_interval": 300, "eval_episodes": 2, "search": {"num_simulations": 8},
  "net": {"latent_dim": 32, "hidden": 32, "head_hidden": 32}, "reanalyse_steps_per_iteration": 32,
  "robust": {"adversary_refresh_every": 200, "adversary_refresh_steps": 64}}"#;

/// A 900-step CartPole RobustZero run into `run` under `--adversary spec` with config `cfg`,
/// stopped at `stop_at` when given.
fn robustzero(spec: &str, cfg: &Path, seed: &str, run: &Path, stop_at: Option<&str>) -> Output {
    let mut c = bin();
    c.args(["train", "--env", "cartpole", "--algo", "robustzero"])
        .args(["--eps", "0.1", "--env-steps", "900", "--seed", seed])
        .args(["--adversary", spec])
        .arg("--out")
        .arg(run)
        .arg("--config")
        .arg(cfg);
    if let Some(s) = stop_at {
        c.args(["--stop-at", s]);
    }
    run_ok(c)
}

#[test]
fn robustzero_with_a_refreshing_adversary_resumes_exactly() {
    let dir = tmp("robust");
    let adv = adversary(&dir);
    let cfg = dir.join("robust.json");
    std::fs::write(&cfg, TINY_ROBUST).expect("write config");
    let spec = format!("ppo:{}", adv.display());
    let train = |run: &Path, stop_at: Option<&str>| robustzero(&spec, &cfg, "6", run, stop_at);
    let (a, b) = (dir.join("a"), dir.join("b"));
    train(&a, None);
    train(&b, Some("300"));
    let adv_json = |r: &Path| -> serde_json::Value {
        let path = r.join("checkpoint/adversary/adversary.json");
        let text = std::fs::read_to_string(path).expect("adversary.json");
        let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
        let o = v.as_object_mut().expect("object");
        o.remove("wall_s");
        o.remove("victim");
        v
    };
    assert_eq!(adv_json(&b)["env_steps"], 64, "one refresh before the stop");
    run_ok(resume(&b));
    let lines = metrics(&a);
    assert_eq!(lines.len(), 3);
    let last = lines.last().expect("line");
    assert_eq!(last["adv_refreshes"], 4, "{last}");
    assert!(last["robust"]["w1"].as_f64().is_some(), "{last}");
    assert!(last["reanalysed_steps"].as_u64().is_some(), "{last}");
    assert_eq!(metrics(&b), lines);
    assert_eq!(adv_json(&b), adv_json(&a));
    assert_eq!(eval(&dir, &a), eval(&dir, &b));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_worst_case_run_resumes_under_its_recorded_adversary() {
    let dir = tmp("recorded");
    let adv = adversary(&dir);
    let cfg = dir.join("tiny.json");
    std::fs::write(&cfg, TINY).expect("write config");
    let spec = format!("ppo:{}", adv.display());
    let train = |run: &Path, stop_at: Option<&str>| robustzero(&spec, &cfg, "7", run, stop_at);
    let (a, b) = (dir.join("a"), dir.join("b"));
    train(&a, None);
    train(&b, Some("300"));
    let record = std::fs::read_to_string(b.join("worst_case.json")).expect("worst_case.json");
    let record: serde_json::Value = serde_json::from_str(&record).expect("json");
    assert_eq!(record["adversary"], spec.as_str());
    let mut other = resume(&b);
    other.args(["--adversary", "uniform"]);
    let out = run(other);
    assert!(
        !out.status.success(),
        "a different --adversary was accepted"
    );
    let err = stderr(&out);
    assert!(
        err.contains("worst_case.json") && err.contains("uniform"),
        "{err}"
    );
    run_ok(resume(&b));
    assert_eq!(metrics(&b), metrics(&a));
    let _ = std::fs::remove_dir_all(&dir);
}

fn run_ok(c: Command) -> Output {
    let out = run(c);
    assert_ok(&out);
    out
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("read dir") {
        let e = e.expect("entry");
        if e.file_type().expect("type").is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
        }
    }
}

fn truncate(path: &Path) {
    let bytes = std::fs::read(path).expect("read");
    std::fs::write(path, &bytes[..bytes.len() / 2]).expect("truncate");
}

#[test]
fn a_damaged_checkpoint_resumes_from_the_previous_one_or_fails_clearly() {
    let dir = tmp("damaged");
    let (a, b) = (dir.join("a"), dir.join("b"));
    assert_ok(&run(smuzero(&dir, &a, 900)));
    let mut first = smuzero(&dir, &b, 900);
    first.args(["--stop-at", "300"]);
    run_ok(first);
    let first_ckpt = dir.join("first_checkpoint");
    copy_dir(&b.join("checkpoint"), &first_ckpt);
    let mut second = resume(&b);
    second.args(["--stop-at", "600"]);
    run_ok(second);
    assert_eq!(metrics(&b).len(), 2);

    // The newer checkpoint cut mid-write, the previous one still there (as when a save was
    // killed between its renames): the resume says so and continues from the previous one.
    copy_dir(&first_ckpt, &b.join("checkpoint.old"));
    truncate(&b.join("checkpoint/trainer_state.bin"));
    let out = run_ok(resume(&b));
    let err = stderr(&out);
    assert!(err.contains("using the previous checkpoint"), "{err}");
    assert!(err.contains("trainer_state.bin has"), "{err}");
    assert!(
        err.contains("dropped"),
        "the second line is written again: {err}"
    );
    assert_eq!(metrics(&b), metrics(&a));
    assert!(
        !b.join("checkpoint.old").exists(),
        "the next save cleared it"
    );

    // Damaged without a previous checkpoint: a clear one-line error.
    truncate(&b.join("checkpoint/model.bpk"));
    let out = run(resume(&b));
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("model.bpk has"), "{err}");
    assert!(err.contains("no previous checkpoint"), "{err}");
    assert!(
        !err.contains("panicked") && err.trim().lines().count() <= 2,
        "{err}"
    );

    // Killed before its first checkpoint: the resume starts the run over.
    std::fs::remove_dir_all(b.join("checkpoint")).expect("rm");
    let out = run_ok(resume(&b));
    assert!(
        stderr(&out).contains("starting it over"),
        "{}",
        stderr(&out)
    );
    assert_eq!(metrics(&b), metrics(&a));

    // A checkpoint from before trainer states (no manifest, no trainer_state.bin) resumes as
    // it used to, and says that it is not exact.
    let legacy = dir.join("legacy");
    let mut c = smuzero(&dir, &legacy, 900);
    c.args(["--stop-at", "300"]);
    run_ok(c);
    for f in ["manifest.json", "trainer_state.bin"] {
        std::fs::remove_file(legacy.join("checkpoint").join(f)).expect("rm");
    }
    let out = run_ok(resume(&legacy));
    assert!(
        stderr(&out).contains("holds no trainer state"),
        "{}",
        stderr(&out)
    );
    assert_eq!(metrics(&legacy).len(), 3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_offline_run_resumes_exactly() {
    let dir = tmp("offline");
    let victim = dir.join("victim");
    run_ok(smuzero(&dir, &victim, 300));
    let bags = dir.join("bags");
    for (attack, seed) in [("uniform", "5"), ("mad", "6")] {
        let mut c = bin();
        c.args(["eval", "--checkpoint"])
            .arg(&victim)
            .args(["--episodes", "3", "--seed", seed, "--attack", attack])
            .args(["--eps", "0.1", "--record"])
            .arg(bags.join(format!("{attack}.mcap")));
        run_ok(c);
    }
    // RobustZero from both bags with Reanalyse: 1500 updates, a line every 500.
    let train = |out: &Path, stop_at: Option<&str>| {
        let mut c = bin();
        c.args([
            "train",
            "--algo",
            "robustzero",
            "--updates",
            "1500",
            "--from-bags",
        ])
        .arg(&bags)
        .arg("--init")
        .arg(&victim)
        .arg("--out")
        .arg(out);
        if let Some(s) = stop_at {
            c.args(["--stop-at", s]);
        }
        run_ok(c)
    };
    let (a, b) = (dir.join("a"), dir.join("b"));
    train(&a, None);
    train(&b, Some("500"));
    assert_eq!(metrics(&b).len(), 1);
    run_ok(resume(&b));
    let lines = metrics(&a);
    assert_eq!(lines.len(), 3);
    assert!(
        lines[2]["reanalysed_steps"].as_u64().is_some(),
        "{}",
        lines[2]
    );
    assert_eq!(metrics(&b), lines);
    let _ = std::fs::remove_dir_all(&dir);
}
