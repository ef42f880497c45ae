//! End-to-end tests of the `rz_train` binary: a tiny train + eval + resume on CartPole, the
//! determinism of training and evaluation, and clear one-line errors for bad input.
//! The learning targets themselves are measured by `scripts/reproduce_core_results.sh`.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{TINY, bin, metrics_without_wall};

fn tmp(name: &str) -> PathBuf {
    common::tmp("cli", name)
}

fn train(dir: &Path, steps: u32, seed: u32) -> Output {
    let cfg = dir.join("tiny.json");
    std::fs::write(&cfg, TINY).expect("write config");
    bin()
        .args([
            "train",
            "--env",
            "cartpole",
            "--algo",
            "smuzero",
            "--env-steps",
            &steps.to_string(),
        ])
        .args(["--seed", &seed.to_string(), "--out"])
        .arg(dir.join("run"))
        .arg("--config")
        .arg(&cfg)
        .output()
        .expect("runs")
}

fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn assert_close(got: f64, want: f64, what: &str) {
    assert!(
        (got - want).abs() <= 1e-6 * want.abs().max(1e-12) + 1e-15,
        "{what}: {got} vs {want}"
    );
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

#[test]
fn train_eval_resume_smoke() {
    let dir = tmp("smoke");
    let out = train(&dir, 600, 3);
    assert_ok(&out);
    let run = dir.join("run");
    for f in [
        "config.json",
        "metrics.jsonl",
        "learning_curve.png",
        "checkpoint/model.bpk",
        "checkpoint/optimizer.bpk",
        "checkpoint/state.json",
    ] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    let cfg = json(&run.join("config.json"));
    assert_eq!(
        cfg["search"]["num_simulations"], 8,
        "the file's overlay is saved"
    );
    assert_eq!(
        cfg["search"]["num_sampled_actions"], 2,
        "env defaults are saved"
    );
    let lines = metrics_without_wall(&run);
    assert!(lines.len() >= 2);
    assert!(
        lines.last().expect("line")["eval_return"]
            .as_f64()
            .expect("eval")
            .is_finite()
    );
    // The decoupled decay per step is learning_rate · weight_decay, logged with every line.
    let per_step =
        cfg["learning_rate"].as_f64().expect("lr") * cfg["weight_decay"].as_f64().expect("w");
    let loss = &lines.last().expect("line")["loss"];
    assert_close(
        loss["decay_per_step"].as_f64().expect("decay"),
        per_step,
        "decay per step",
    );
    assert!(loss["param_norm"].as_f64().expect("‖θ‖") > 0.0);

    let eval_json = dir.join("eval.json");
    let out = bin()
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args(["--episodes", "3", "--seed", "7", "--json"])
        .arg(&eval_json)
        .output()
        .expect("runs");
    assert_ok(&out);
    let report = json(&eval_json);
    assert_eq!(report["env"], "cartpole");
    assert_eq!(report["algo"], "smuzero");
    assert_eq!(report["episodes"], 3);
    assert_eq!(report["attack"], "none");
    assert_eq!(report["eps"], 0.0);
    assert_eq!(report["returns"].as_array().expect("returns").len(), 3);
    assert!(report["mean"].as_f64().expect("mean").is_finite());
    assert!(String::from_utf8_lossy(&out.stdout).contains("±"));
    assert_eq!(report["simulations"], 8, "the agent's own search budget");

    // A search-budget override is applied and recorded; a zero budget is refused.
    let more = dir.join("more_sims.json");
    assert_ok(
        &bin()
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .args(["--episodes", "1", "--simulations", "3", "--json"])
            .arg(&more)
            .output()
            .expect("runs"),
    );
    assert_eq!(json(&more)["simulations"], 3);
    assert_eq!(
        json(&more)["search_root"],
        "puct",
        "the agent's own root rule"
    );
    // The root rule override: recorded, and an unknown rule is refused by name.
    let gumbel = dir.join("gumbel.json");
    assert_ok(
        &bin()
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .args(["--episodes", "1", "--search-root", "gumbel", "--json"])
            .arg(&gumbel)
            .output()
            .expect("runs"),
    );
    assert_eq!(json(&gumbel)["search_root"], "gumbel");
    let bad_root = bin()
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args(["--search-root", "uct"])
        .output()
        .expect("runs");
    assert!(!bad_root.status.success());
    assert!(
        String::from_utf8_lossy(&bad_root.stderr).contains("--search-root must be puct or gumbel")
    );
    let zero = bin()
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args(["--simulations", "0"])
        .output()
        .expect("runs");
    assert!(!zero.status.success());
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--simulations must be positive"));

    // Same seed, same returns; under uniform noise the applied perturbation stays in the ball.
    let again = dir.join("eval2.json");
    assert_ok(
        &bin()
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .args(["--episodes", "3", "--seed", "7", "--json"])
            .arg(&again)
            .output()
            .expect("runs"),
    );
    assert_eq!(json(&again)["returns"], report["returns"]);
    let noisy = dir.join("noisy.json");
    assert_ok(
        &bin()
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .args([
                "--episodes",
                "2",
                "--attack",
                "uniform",
                "--eps",
                "0.1",
                "--json",
            ])
            .arg(&noisy)
            .output()
            .expect("runs"),
    );
    let n = json(&noisy);
    assert!(n["max_linf_observed"].as_f64().expect("linf") <= 0.1 + 1e-7);
    assert!(n["max_linf_observed"].as_f64().expect("linf") > 0.0);

    // Resume: extend the budget in the saved config and continue from the checkpoint.
    let mut cfg = cfg;
    cfg["env_steps"] = serde_json::json!(900);
    std::fs::write(run.join("config.json"), cfg.to_string()).expect("write");
    let out = bin()
        .args(["train", "--resume"])
        .arg(&run)
        .output()
        .expect("runs");
    assert_ok(&out);
    let state = json(&run.join("checkpoint/state.json"));
    assert!(state["env_steps"].as_u64().expect("steps") >= 900);
    assert!(
        metrics_without_wall(&run).len() > lines.len(),
        "resumed run appends metrics"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn training_is_deterministic_given_the_seed() {
    let (a, b) = (tmp("det_a"), tmp("det_b"));
    assert_ok(&train(&a, 500, 11));
    assert_ok(&train(&b, 500, 11));
    assert_eq!(
        metrics_without_wall(&a.join("run")),
        metrics_without_wall(&b.join("run"))
    );
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

fn assert_one_line_error(out: &Output, needle: &str) {
    assert!(!out.status.success(), "expected failure");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "stderr lacks {needle:?}: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(err.trim().lines().count() <= 2, "not a short error: {err}");
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tmp("bad");
    let out = dir.join("o");
    let o = out.to_str().expect("utf8");
    assert_one_line_error(
        &bin()
            .args([
                "train",
                "--env",
                "mountaincar",
                "--env-steps",
                "10",
                "--out",
                o,
            ])
            .output()
            .expect("runs"),
        "unknown environment",
    );
    assert_one_line_error(
        &bin()
            .args([
                "train",
                "--env",
                "cartpole",
                "--algo",
                "dqn",
                "--env-steps",
                "10",
                "--out",
                o,
            ])
            .output()
            .expect("runs"),
        "algo",
    );
    assert_one_line_error(
        &bin()
            .args([
                "train",
                "--env",
                "cartpole",
                "--env-steps",
                "-5",
                "--out",
                o,
            ])
            .output()
            .expect("runs"),
        "positive",
    );
    let cfg = dir.join("bad.json");
    std::fs::write(&cfg, r#"{"search": {"num_simulation": 3}}"#).expect("write");
    assert_one_line_error(
        &bin()
            .args([
                "train",
                "--env",
                "cartpole",
                "--env-steps",
                "10",
                "--out",
                o,
                "--config",
            ])
            .arg(&cfg)
            .output()
            .expect("runs"),
        "unknown field `num_simulation`",
    );
    assert_one_line_error(
        &bin()
            .args(["eval", "--checkpoint", "/nonexistent/run"])
            .output()
            .expect("runs"),
        "no such directory",
    );
    assert_one_line_error(
        &bin()
            .args(["eval", "--checkpoint", o, "--eps", "-1"])
            .output()
            .expect("runs"),
        "eps",
    );
    assert_one_line_error(
        &bin()
            .args(["eval", "--checkpoint", o, "--eps", "NaN"])
            .output()
            .expect("runs"),
        "eps",
    );

    // A corrupt checkpoint: a real run whose weights file is truncated (its manifest says
    // so), then one whose checkpoint predates manifests (the weights fail to load).
    assert_ok(&train(&dir, 300, 1));
    let run = dir.join("run");
    let model = run.join("checkpoint/model.bpk");
    let bytes = std::fs::read(&model).expect("read");
    std::fs::write(&model, &bytes[..bytes.len() / 3]).expect("truncate");
    assert_one_line_error(
        &bin()
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .output()
            .expect("runs"),
        "model.bpk has",
    );
    std::fs::remove_file(run.join("checkpoint/manifest.json")).expect("rm");
    assert_one_line_error(
        &bin()
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .output()
            .expect("runs"),
        "weights",
    );
    std::fs::write(run.join("config.json"), "{ not json").expect("write");
    assert_one_line_error(
        &bin()
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .output()
            .expect("runs"),
        "config.json",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn robustzero_smoke_logs_adaptive_weights() {
    let dir = tmp("robust");
    let cfg = dir.join("tiny.json");
    std::fs::write(&cfg, TINY).expect("write config");
    let run = dir.join("run");
    let out = bin()
        .args([
            "train",
            "--env",
            "cartpole",
            "--algo",
            "robustzero",
            "--adversary",
            "gaussian",
            "--eps",
            "0.1",
        ])
        .args(["--env-steps", "700", "--seed", "2", "--out"])
        .arg(&run)
        .arg("--config")
        .arg(&cfg)
        .output()
        .expect("runs");
    assert_ok(&out);
    assert!(run.join("checkpoint/consistency.bpk").is_file());
    assert!(run.join("robust_weights.png").is_file());
    let lines = metrics_without_wall(&run);
    let robust = lines
        .iter()
        .rev()
        .find_map(|l| l.get("robust"))
        .expect("robust stats logged");
    for key in [
        "w1",
        "w2",
        "ctr_wc",
        "ctr_rc",
        "grad_norm_theta",
        "param_norm_theta",
    ] {
        assert!(robust[key].as_f64().expect(key).is_finite(), "{key}");
    }
    // The consistency term trains: L̃_ctr falls from the first logged interval to the last,
    // and with it the paper's w1 = 2/(1 + exp(λ1(L̃_ctr + 1))) rises, never above 1 (L̃_ctr ≥ −1).
    let robust_lines: Vec<&serde_json::Value> =
        lines.iter().filter_map(|l| l.get("robust")).collect();
    assert!(robust_lines.len() >= 2, "{lines:?}");
    let (first, last) = (robust_lines[0], robust_lines[robust_lines.len() - 1]);
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    assert!(
        f(last, "ctr_wc") < f(first, "ctr_wc") - 0.01,
        "{first} → {last}"
    );
    assert!(f(last, "w1") > f(first, "w1"), "{first} → {last}");
    for r in &robust_lines {
        assert!(
            f(r, "w1_min") <= f(r, "w1") && f(r, "w1") <= f(r, "w1_max"),
            "{r}"
        );
        assert!(
            f(r, "w1_max") <= 1.0 + 1e-6,
            "the paper's w1 is at most 1: {r}"
        );
        assert_close(f(r, "w1_input"), f(r, "ctr_wc"), "w1 reads L̃_ctr");
        // RobustZero's decay is ς·w2 (ς = 3e-3), decoupled like the baselines'.
        assert_close(f(r, "decay_per_step"), 3e-3 * f(r, "w2"), "decay per step");
    }
    // The last line's w1 is the one the checkpoint saved (what a resume continues from).
    let state = json(&run.join("checkpoint/state.json"));
    assert_eq!(last["w1_last"], state["weights"]["w1"], "{last}");
    assert!(state["weights"]["w2"].as_f64().expect("w2") > 0.0);
    assert_eq!(
        last["ctr_clean_missing"], 0,
        "online: every target is clean"
    );
    // The agent evaluates like any other checkpoint.
    assert_ok(
        &bin()
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .args(["--episodes", "2"])
            .output()
            .expect("runs"),
    );

    // An ablation run with one buffer, and the error without an adversary.
    let out = bin()
        .args([
            "train",
            "--env",
            "cartpole",
            "--algo",
            "robustzero",
            "--ablation",
            "only-rc",
            "--eps",
            "0.1",
        ])
        .args(["--env-steps", "400", "--out"])
        .arg(dir.join("only_rc"))
        .arg("--config")
        .arg(&cfg)
        .output()
        .expect("runs");
    assert_ok(&out);
    // What the missing buffer would have measured is null, not a made-up 0.
    let lines = metrics_without_wall(&dir.join("only_rc"));
    let robust = lines
        .iter()
        .rev()
        .find_map(|l| l.get("robust"))
        .expect("robust stats logged");
    for key in ["loss_wc", "ctr_wc", "w1"] {
        assert!(robust[key].is_null(), "{key} = {}", robust[key]);
    }
    for key in ["loss_rc", "ctr_rc", "w2"] {
        assert!(robust[key].as_f64().expect(key).is_finite(), "{key}");
    }
    assert_one_line_error(
        &bin()
            .args([
                "train",
                "--env",
                "cartpole",
                "--algo",
                "smuzero-worst",
                "--env-steps",
                "10",
                "--out",
            ])
            .arg(dir.join("x"))
            .output()
            .expect("runs"),
        "adversary",
    );
    assert_one_line_error(
        &bin()
            .args([
                "train",
                "--env",
                "cartpole",
                "--algo",
                "robustzero",
                "--ablation",
                "w3",
                "--env-steps",
                "10",
                "--out",
            ])
            .arg(dir.join("y"))
            .output()
            .expect("runs"),
        "ablation",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `bench --sweep`: every curve has its points, each rate positive and finite.
#[test]
fn bench_sweep_writes_every_curve() {
    let dir = tmp("sweep");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let out_json = dir.join("sweep.json");
    let out = bin()
        .args(["bench", "--sweep", "--slice-s", "0.01", "--json"])
        .arg(&out_json)
        .output()
        .expect("runs");
    assert_ok(&out);
    let report = json(&out_json);
    for (curve, points) in [
        ("sims_per_s_by_batch", 7),
        ("sims_per_s_by_simulations_puct", 6),
        ("sims_per_s_by_simulations_gumbel", 6),
        ("sims_per_s_by_latent", 4),
        ("learner_updates_per_s_by_batch", 5),
        ("learner_updates_per_s_by_batch_2threads", 5),
        ("learner_updates_per_s_by_latent", 4),
    ] {
        let p = report[curve].as_array().expect(curve);
        assert_eq!(p.len(), points, "{curve}");
        for point in p {
            let rate = point["rate"].as_f64().expect("rate");
            assert!(rate.is_finite() && rate > 0.0, "{curve}: {point}");
        }
    }
}
