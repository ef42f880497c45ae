//! `rz_train baseline`, end to end: an ATLA-PPO run on Pendulum writes its folder, metrics and
//! final evaluation, and the saved agent reloads to the same greedy returns (weights and the
//! frozen normaliser); its adversary folder loads as an adversary; `rz_train eval` and
//! `rz_train robustness` judge a baseline folder like a MuZero run (white-box attacks and
//! defenses refused or listed as left out); bad requests are refused with the reason.

use std::path::Path;
use std::process::Output;

mod common;
use common::bin;

const TINY: &str = r#"{"agent": {"num_envs": 4, "rollout_steps": 32, "epochs": 2, "minibatch": 64, "hidden": 8},
  "adversary": {"num_envs": 4, "rollout_steps": 32, "epochs": 2, "minibatch": 64, "hidden": 8}}"#;

fn baseline(dir: &Path, args: &[&str]) -> Output {
    let cfg = dir.join("tiny.json");
    std::fs::write(&cfg, TINY).expect("config");
    bin()
        .arg("baseline")
        .args(args)
        .arg("--config")
        .arg(&cfg)
        .args([
            "--eval-every",
            "256",
            "--eval-episodes",
            "2",
            "--final-episodes",
            "3",
        ])
        .output()
        .expect("runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn an_atla_run_saves_an_agent_that_reloads_to_the_same_returns() {
    let dir = common::tmp("baseline", "atla");
    let run = dir.join("run");
    let run_s = run.to_str().expect("utf-8");
    let out = baseline(
        &dir,
        &[
            "--env",
            "pendulum",
            "--algo",
            "atla-ppo",
            "--eps",
            "0.2",
            "--env-steps",
            "512",
            "--seed",
            "2",
            "--out",
            run_s,
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(run.join("metrics.jsonl"))
        .expect("metrics")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert_eq!(lines[1]["env_steps"], 512);
    assert_eq!(lines[1]["adversary_env_steps"], 512);
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("eval.json")).expect("eval"))
            .expect("json");
    let (meta, policy) = rz_store::baseline::load(&run).expect("reloads");
    assert_eq!(meta.algo, "atla-ppo");
    assert_eq!(meta.env_steps, 512);
    let again = rz_train::baseline::greedy_returns(
        &policy,
        &meta.env,
        3,
        rz_train::baseline::FINAL_SEED,
        None,
    )
    .expect("evaluates");
    let mean = again.iter().sum::<f64>() / 3.0;
    let saved = eval["natural"][0].as_f64().expect("natural mean");
    assert!(
        (mean - saved).abs() < 1e-9,
        "reloaded {mean} vs saved {saved}"
    );
    assert!(eval["own_adversary"][0].as_f64().is_some(), "{eval}");
    let adv = rz_store::adversary::load_meta(&run.join("adversary")).expect("adversary folder");
    assert_eq!(adv.env_steps, 512);
    judged_like_a_muzero_run(&dir, &run, saved);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `rz_train eval` and `rz_train robustness` of the baseline folder `run` (natural mean `natural`
/// over the final evaluation's 3 episodes).
fn judged_like_a_muzero_run(dir: &Path, run: &Path, natural: f64) {
    let eval = |attack: &str| {
        bin()
            .args(["eval", "--episodes", "3", "--seed", "12345", "--eps", "0.2"])
            .args(["--attack", attack, "--checkpoint"])
            .arg(run)
            .arg("--json")
            .arg(dir.join("eval_cli.json"))
            .output()
            .expect("runs")
    };
    let out = eval("none");
    assert!(out.status.success(), "{}", stderr(&out));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval_cli.json")).expect("json"))
            .expect("json");
    let mean = report["mean"].as_f64().expect("mean");
    assert!(
        (mean - natural).abs() < 1e-9,
        "eval {mean} vs the run's own {natural}"
    );
    assert!(report.get("simulations").is_none(), "{report}");
    let out = eval("mad");
    assert!(!out.status.success(), "mad accepted against a baseline");
    assert!(stderr(&out).contains("white-box"), "{}", stderr(&out));
    let adv_cfg = dir.join("adv.json");
    std::fs::write(&adv_cfg, r#"{"ppo": {"num_envs": 4, "rollout_steps": 32, "epochs": 2, "minibatch": 64, "hidden": 8}}"#)
        .expect("config");
    let report_dir = dir.join("report");
    let out = bin()
        .args([
            "robustness",
            "--eps",
            "0.2",
            "--episodes",
            "2",
            "--adv-steps",
            "256",
        ])
        .args(["--ppo-seeds", "1", "--ppo-settings", "default", "--no-ddpg"])
        .args(["--corner-episodes", "1", "--checkpoint"])
        .arg(run)
        .arg("--seen")
        .arg(run.join("adversary"))
        .arg("--adv-config")
        .arg(&adv_cfg)
        .arg("--out")
        .arg(&report_dir)
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", stderr(&out));
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(report_dir.join("report.json")).expect("report"),
    )
    .expect("json");
    assert_eq!(report["algo"], "atla-ppo");
    let at = &report["at"][0];
    let adaptive: Vec<&str> = (at["adaptive"].as_array().expect("rows").iter())
        .map(|r| r["attack"].as_str().expect("label"))
        .collect();
    assert!(adaptive.contains(&"ppo-default-s0"), "{adaptive:?}");
    assert!(
        adaptive.iter().any(|a| a.starts_with("corner:")),
        "{adaptive:?}"
    );
    assert!(!adaptive.contains(&"mad"), "{adaptive:?}");
    assert_eq!(at["seen"].as_array().map(Vec::len), Some(1), "{at}");
    let skipped = at["skipped"].to_string();
    assert!(skipped.contains("mad"), "{skipped}");
}

#[test]
fn bad_baseline_requests_are_refused_with_the_reason() {
    let dir = common::tmp("baseline", "bad");
    let out_dir = dir.join("out");
    let o = out_dir.to_str().expect("utf-8");
    let refused = |args: &[&str], says: &str| {
        let out = baseline(&dir, args);
        assert!(!out.status.success(), "accepted: {args:?}");
        let err = stderr(&out);
        assert!(err.contains(says), "{args:?}: {err}");
    };
    refused(
        &[
            "--env",
            "pendulum",
            "--algo",
            "atla-ppo",
            "--env-steps",
            "64",
            "--out",
            o,
        ],
        "--eps > 0",
    );
    refused(
        &[
            "--env",
            "pendulum",
            "--algo",
            "sac",
            "--env-steps",
            "64",
            "--out",
            o,
        ],
        "ppo or atla-ppo",
    );
    let bad_cfg = dir.join("bad.json");
    std::fs::write(&bad_cfg, r#"{"agent": {"hiden": 8}}"#).expect("config");
    let out = bin()
        .args([
            "baseline",
            "--env",
            "pendulum",
            "--algo",
            "ppo",
            "--env-steps",
            "64",
        ])
        .args(["--out", o, "--config"])
        .arg(&bad_cfg)
        .output()
        .expect("runs");
    assert!(!out.status.success());
    assert!(stderr(&out).contains("hiden"), "{}", stderr(&out));
    let _ = std::fs::remove_dir_all(&dir);
}
