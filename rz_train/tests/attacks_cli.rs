//! End-to-end tests of the attack commands: a tiny adversary training (PPO and DDPG) + eval +
//! the robustness protocols (seen, transfer, adaptive portfolio with corners, random; reuse of
//! trained members) smoke test on a tiny CartPole victim, the determinism of an adversary's
//! evaluation, and one-line errors for bad input (ε < 0 or NaN, an adversary trained for another
//! env or observation size, a missing victim). The real measurements are made by
//! `scripts/reproduce_attack_results.sh`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rz_train"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rz_attacks_cli_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

const TINY: &str = r#"{"num_envs": 4, "batch_size": 32, "min_replay_steps": 200, "steps_per_iteration": 64,
  "log_interval": 300, "eval_episodes": 1, "search": {"num_simulations": 4},
  "net": {"latent_dim": 16, "hidden": 16, "head_hidden": 16}}"#;

const TINY_ADV: &str = r#"{"ppo": {"num_envs": 4, "rollout_steps": 16, "epochs": 2, "minibatch": 32, "hidden": 8},
  "ddpg": {"num_envs": 4, "hidden": 8, "warmup_steps": 32, "batch_size": 16, "chunk_steps": 8, "updates_per_step": 1}}"#;

fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn assert_one_line_error(out: &Output, needle: &str) {
    assert!(!out.status.success(), "expected failure");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "stderr lacks {needle:?}: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(err.trim().lines().count() <= 2, "not a short error: {err}");
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

/// A tiny CartPole victim in `dir/victim` and the tiny adversary config in `dir/adv.json`.
fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let cfg = dir.join("tiny.json");
    std::fs::write(&cfg, TINY).expect("write config");
    let victim = dir.join("victim");
    assert_ok(
        &bin()
            .args(["train", "--env", "cartpole", "--env-steps", "300", "--out"])
            .arg(&victim)
            .arg("--config")
            .arg(&cfg)
            .output()
            .expect("runs"),
    );
    let adv = dir.join("adv.json");
    std::fs::write(&adv, TINY_ADV).expect("write adv config");
    (victim, adv)
}

fn train_adv(victim: &Path, adv_cfg: &Path, algo: &str, out: &Path) -> Output {
    bin()
        .args(["adversary", "--victim"])
        .arg(victim)
        .args([
            "--algo",
            algo,
            "--eps",
            "0.1",
            "--env-steps",
            "128",
            "--seed",
            "1",
        ])
        .arg("--out")
        .arg(out)
        .arg("--config")
        .arg(adv_cfg)
        .output()
        .expect("runs")
}

fn eval(victim: &Path, attack: &str, json_out: &Path) -> Output {
    bin()
        .args(["eval", "--checkpoint"])
        .arg(victim)
        .args([
            "--episodes",
            "2",
            "--seed",
            "3",
            "--attack",
            attack,
            "--json",
        ])
        .arg(json_out)
        .output()
        .expect("runs")
}

#[test]
fn adversary_training_eval_and_robustness_smoke() {
    let dir = tmp("smoke");
    let (victim, adv_cfg) = setup(&dir);
    for algo in ["ppo", "ddpg"] {
        let adv = dir.join(algo);
        assert_ok(&train_adv(&victim, &adv_cfg, algo, &adv));
        for f in ["adversary.json", "actor.bpk", "metrics.jsonl"] {
            assert!(adv.join(f).is_file(), "{algo}: missing {f}");
        }
        let meta = json(&adv.join("adversary.json"));
        assert_eq!(meta["algo"], algo);
        assert_eq!(meta["eps"], 0.1);
        assert_eq!(meta["eps_unit"], "raw");
        assert_eq!(meta["env"], "cartpole");
        assert_eq!(meta["obs_dim"], 4);
        assert!(meta["victim"].as_str().expect("victim").ends_with("victim"));
        // Evaluated twice: the same returns; the perturbation stays in the ball.
        let (a, b) = (
            dir.join(format!("{algo}_a.json")),
            dir.join(format!("{algo}_b.json")),
        );
        let attack = format!("{algo}:{}", adv.display());
        assert_ok(&eval(&victim, &attack, &a));
        assert_ok(&eval(&victim, &attack, &b));
        let (ra, rb) = (json(&a), json(&b));
        assert_eq!(ra["returns"], rb["returns"]);
        assert_eq!(ra["attack"], algo);
        assert_eq!(
            ra["eps"], 0.1,
            "the adversary's training eps is the default"
        );
        assert_eq!(ra["white_box"], false);
        assert!(ra["max_linf_observed"].as_f64().expect("linf") <= 0.1 + 1e-7);
    }
    // mad and critic report their queries and are marked white-box.
    for attack in ["mad", "critic"] {
        let m = dir.join(format!("{attack}.json"));
        assert_ok(
            &bin()
                .args(["eval", "--checkpoint"])
                .arg(&victim)
                .args(["--episodes", "2", "--attack", attack, "--eps", "0.05"])
                .arg("--json")
                .arg(&m)
                .output()
                .expect("runs"),
        );
        let m = json(&m);
        assert_eq!(m["attack"], attack);
        assert!(m["queries"].as_u64().expect("queries") > 0);
        assert_eq!(m["white_box"], true);
        assert!(m["max_linf_observed"].as_f64().expect("linf") <= 0.05 + 1e-7);
    }

    // The whole protocol at two budgets, with the learned adversaries given so it stays
    // fast: they play seen and transfer, and join the portfolio at their own eps (0.1) only.
    let rep = dir.join("report");
    let out = bin()
        .args(["robustness", "--checkpoint"])
        .arg(&victim)
        .args([
            "--eps",
            "0.1,0.05",
            "--episodes",
            "2",
            "--ppo-seeds",
            "0",
            "--no-ddpg",
            "--critic",
        ])
        .args(["--corner-episodes", "1", "--seen"])
        .arg(dir.join("ppo"))
        .arg("--transfer")
        .arg(dir.join("ddpg"))
        .arg(format!("--adaptive=ppo:{}", dir.join("ppo").display()))
        .arg(format!("--adaptive=ddpg:{}", dir.join("ddpg").display()))
        .arg("--out")
        .arg(&rep)
        .output()
        .expect("runs");
    assert_ok(&out);
    for f in [
        "report.json",
        "report.md",
        "return_vs_eps.png",
        "eps0.1/evals/mad.json",
    ] {
        assert!(rep.join(f).is_file(), "missing {f}");
    }
    let r = json(&rep.join("report.json"));
    assert_eq!(r["format"], 2);
    assert_eq!(r["natural"]["eps"], 0.0);
    let at = r["at"].as_array().expect("at");
    assert_eq!(at.len(), 2);
    let attacks = |a: &serde_json::Value, group: &str| -> Vec<String> {
        a[group]
            .as_array()
            .expect(group)
            .iter()
            .map(|x| x["attack"].as_str().expect("attack").to_string())
            .collect()
    };
    assert_eq!(attacks(&at[0], "seen"), ["seen"]);
    assert_eq!(attacks(&at[0], "transfer"), ["transfer-1"]);
    assert_eq!(attacks(&at[0], "random"), ["uniform", "gaussian"]);
    let adaptive = attacks(&at[0], "adaptive");
    assert_eq!(
        adaptive[..4],
        ["given-1-ppo", "given-2-ddpg", "mad", "critic"]
    );
    assert!(adaptive[4].starts_with("corner:"), "{adaptive:?}");
    assert_eq!(
        at[0]["corner_search"]["tried"], 16,
        "all 2^4 corners of CartPole"
    );
    // At 0.05 the given adversaries (trained at 0.1) are left out, and say so.
    assert_eq!(attacks(&at[1], "adaptive").len(), 3);
    assert_eq!(at[1]["skipped"].as_array().expect("skipped").len(), 2);
    for a in at {
        let eps = a["eps"].as_f64().expect("eps");
        let means: Vec<f64> = a["adaptive"]
            .as_array()
            .expect("rows")
            .iter()
            .map(|x| x["mean"].as_f64().expect("mean"))
            .collect();
        let lowest = means.iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(a["adaptive_worst"]["mean"].as_f64(), Some(lowest));
        for group in ["seen", "transfer", "adaptive", "random"] {
            for row in a[group].as_array().expect(group) {
                assert_eq!(row["eps"].as_f64(), Some(eps), "{group} row at its own eps");
                assert!(row["max_linf_observed"].as_f64().expect("linf") <= eps + 1e-6);
            }
        }
    }
    let md = std::fs::read_to_string(rep.join("report.md")).expect("md");
    assert!(md.contains("| 0.05 |") && md.contains("adaptive") && md.contains("raw units"));

    // A portfolio member trained here is reused by a rerun into the same folder.
    let small = |out_dir: &Path| {
        bin()
            .args(["robustness", "--checkpoint"])
            .arg(&victim)
            .args([
                "--eps",
                "0.1",
                "--episodes",
                "2",
                "--ppo-seeds",
                "1",
                "--ppo-settings",
            ])
            .args([
                "default",
                "--no-ddpg",
                "--no-mad",
                "--corners",
                "0",
                "--adv-steps",
                "64",
            ])
            .arg("--adv-config")
            .arg(&adv_cfg)
            .arg("--out")
            .arg(out_dir)
            .output()
            .expect("runs")
    };
    let rep2 = dir.join("report2");
    let first = small(&rep2);
    assert_ok(&first);
    assert!(String::from_utf8_lossy(&first.stderr).contains("training ppo-default-s0"));
    let again = small(&rep2);
    assert_ok(&again);
    assert!(String::from_utf8_lossy(&again.stderr).contains("reusing ppo-default-s0"));
    let r2 = json(&rep2.join("report.json"));
    assert_eq!(
        r2["at"][0]["adaptive"][0]["adversary"]["trained_here"],
        false
    );
    assert_eq!(r2["at"][0]["adaptive"][0]["adversary"]["seed"], 0);
    // Trained against other weights (an agent retrained into the same folder): trained anew.
    let crc = rep2.join("eps0.1/adversaries/ppo-default-s0/victim_crc32.txt");
    assert!(crc.is_file());
    std::fs::write(&crc, "00000000\n").expect("write");
    let third = small(&rep2);
    assert_ok(&third);
    assert!(String::from_utf8_lossy(&third.stderr).contains("training ppo-default-s0"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `TINY` with the worst-case attacker refreshed every 200 agent steps for 64 PPO steps (one
/// rollout of the tiny PPO's 4 × 16 steps).
const TINY_REFRESH: &str = r#"{"num_envs": 4, "batch_size": 32, "min_replay_steps": 200, "steps_per_iteration": 64,
  "log_interval": 300, "eval_episodes": 1, "search": {"num_simulations": 4},
  "net": {"latent_dim": 16, "hidden": 16, "head_hidden": 16},
  "robust": {"adversary_refresh_every": 200, "adversary_refresh_steps": 64}}"#;

fn metrics(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .expect("metrics")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect()
}

#[test]
fn refreshing_attacker_trains_against_the_agent_saves_and_resumes() {
    let dir = tmp("refresh");
    let (victim, adv_cfg) = setup(&dir);
    let adv = dir.join("adv_ppo");
    assert_ok(&train_adv(&victim, &adv_cfg, "ppo", &adv));
    let cfg = dir.join("refresh.json");
    std::fs::write(&cfg, TINY_REFRESH).expect("write config");
    let run = dir.join("worst");
    let train = |steps: &str, adversary: &str| {
        bin()
            .args([
                "train",
                "--env",
                "cartpole",
                "--algo",
                "smuzero-worst",
                "--eps",
                "0.1",
            ])
            .args([
                "--env-steps",
                steps,
                "--seed",
                "4",
                "--adversary",
                adversary,
                "--out",
            ])
            .arg(&run)
            .arg("--config")
            .arg(&cfg)
            .output()
            .expect("runs")
    };
    assert_ok(&train("700", &format!("ppo:{}", adv.display())));
    // Iterations of 64 steps: refreshes at 256, 448 and 640 agent steps.
    let lines = metrics(&run);
    let last = lines.last().expect("a metrics line");
    assert_eq!(last["adv_refreshes"].as_u64(), Some(3), "{last}");
    assert!(last["collect_return_wc"].as_f64().expect("wc return") > 0.0);
    assert!(
        lines
            .iter()
            .any(|l| l["adv_victim_return"].as_f64().is_some_and(f64::is_finite))
    );
    // The refreshed adversary is saved with the checkpoint, in the adversary format, and has
    // moved away from the one it started from.
    let saved = run.join("checkpoint/adversary");
    let meta = json(&saved.join("adversary.json"));
    assert_eq!(meta["env_steps"].as_u64(), Some(3 * 64), "{meta}");
    assert_eq!(meta["victim_env_steps"].as_u64(), Some(700), "{meta}");
    assert_eq!(meta["config"]["ppo"]["hidden"].as_u64(), Some(8));
    let read = |p: PathBuf| std::fs::read(p).expect("weights");
    assert_ne!(
        read(saved.join("actor.bpk")),
        read(adv.join("actor.bpk")),
        "PPO updated the actor"
    );
    assert_ok(&eval(
        &run,
        &format!("ppo:{}", saved.display()),
        &dir.join("e.json"),
    ));

    // Resume continues from the saved adversary and the refresh schedule.
    let config_path = run.join("config.json");
    let mut full = json(&config_path);
    full["env_steps"] = serde_json::json!(900);
    std::fs::write(&config_path, full.to_string()).expect("write");
    let out = bin()
        .args(["train", "--resume"])
        .arg(&run)
        .output()
        .expect("runs");
    assert_ok(&out);
    let last = metrics(&run).pop().expect("a metrics line");
    assert_eq!(last["env_steps"].as_u64(), Some(900), "{last}");
    assert_eq!(last["adv_refreshes"].as_u64(), Some(4), "{last}");

    // A noise stand-in cannot be trained further, and neither algorithm without D_WC refreshes.
    let bad = train("300", "uniform");
    assert_one_line_error(&bad, "must be a learned one");
    let out = bin()
        .args([
            "train",
            "--env",
            "cartpole",
            "--algo",
            "smuzero-random",
            "--env-steps",
            "300",
        ])
        .arg("--out")
        .arg(dir.join("random"))
        .arg("--config")
        .arg(&cfg)
        .output()
        .expect("runs");
    assert_one_line_error(&out, "adversary_refresh_every");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_attack_input_gives_clear_errors() {
    let dir = tmp("bad");
    let (victim, adv_cfg) = setup(&dir);
    let v = victim.to_str().expect("utf8");
    let adv_args = |eps: &str| {
        bin()
            .args(["adversary", "--victim", v, "--algo", "ppo", "--eps", eps])
            .args(["--env-steps", "64", "--out"])
            .arg(dir.join("x"))
            .output()
            .expect("runs")
    };
    assert_one_line_error(&adv_args("-0.1"), "eps");
    assert_one_line_error(&adv_args("NaN"), "eps");
    for eps in ["-1", "NaN"] {
        assert_one_line_error(
            &bin()
                .args([
                    "eval",
                    "--checkpoint",
                    v,
                    "--attack",
                    "uniform",
                    "--eps",
                    eps,
                ])
                .output()
                .expect("runs"),
            "eps",
        );
        assert_one_line_error(
            &bin()
                .args(["robustness", "--checkpoint", v, "--eps", eps, "--out"])
                .arg(dir.join("r"))
                .output()
                .expect("runs"),
            "eps",
        );
    }
    assert_one_line_error(
        &bin()
            .args([
                "adversary",
                "--victim",
                "/nonexistent/victim",
                "--eps",
                "0.1",
            ])
            .args(["--env-steps", "64", "--out"])
            .arg(dir.join("y"))
            .output()
            .expect("runs"),
        "no such directory",
    );
    assert_one_line_error(
        &bin()
            .args([
                "eval",
                "--checkpoint",
                v,
                "--attack",
                "ppo:/nonexistent/adv",
            ])
            .output()
            .expect("runs"),
        "no such directory",
    );
    assert_one_line_error(
        &bin()
            .args(["eval", "--checkpoint", v, "--attack", "fgsm"])
            .output()
            .expect("runs"),
        "attack",
    );
    // An adversary for another env, then for another observation size.
    let adv = dir.join("ppo");
    assert_ok(&train_adv(&victim, &adv_cfg, "ppo", &adv));
    let meta_path = adv.join("adversary.json");
    let original = json(&meta_path);
    let mut other = original.clone();
    other["env"] = serde_json::json!("pendulum");
    other["obs_dim"] = serde_json::json!(3);
    std::fs::write(&meta_path, other.to_string()).expect("write");
    let attack = format!("ppo:{}", adv.display());
    assert_one_line_error(
        &eval(&victim, &attack, &dir.join("e.json")),
        "trained for pendulum (obs size 3)",
    );
    let mut wide = original.clone();
    wide["obs_dim"] = serde_json::json!(5);
    std::fs::write(&meta_path, wide.to_string()).expect("write");
    assert_one_line_error(&eval(&victim, &attack, &dir.join("e.json")), "obs size 5");
    std::fs::write(&meta_path, original.to_string()).expect("write");
    assert_one_line_error(
        &eval(
            &victim,
            &format!("ddpg:{}", adv.display()),
            &dir.join("e.json"),
        ),
        "not ddpg",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `eval --defense` on `victim` under uniform noise of ε 0.1 (4 episodes, seed 3).
fn defended_eval(victim: &Path, defense: Option<&str>, json_out: &Path) -> Output {
    let mut cmd = bin();
    cmd.args(["eval", "--checkpoint"])
        .arg(victim)
        .args([
            "--episodes",
            "4",
            "--seed",
            "3",
            "--attack",
            "uniform",
            "--eps",
            "0.1",
        ])
        .arg("--json")
        .arg(json_out);
    if let Some(d) = defense {
        cmd.args(["--defense", d]);
    }
    cmd.output().expect("runs")
}

#[test]
fn a_defended_agent_is_judged_and_attacked_with_its_defense_in_the_loop() {
    let dir = tmp("defense");
    let (victim, adv_cfg) = setup(&dir);
    // Evaluation: the JSON names the resolved defense and counts every decision.
    assert_ok(&defended_eval(&victim, None, &dir.join("bare.json")));
    assert_ok(&defended_eval(
        &victim,
        Some("ball"),
        &dir.join("ball.json"),
    ));
    let bare = json(&dir.join("bare.json"));
    let ball = json(&dir.join("ball.json"));
    assert!(bare.get("defense").is_none());
    let d = &ball["defense"];
    assert_eq!(d["spec"], "ball,radius=0.1,unit=raw,agg=min,points=64");
    assert_eq!(d["decisions"], ball["env_steps"], "one decision per step");
    // A box of radius 0 changes nothing: the same episodes, step for step.
    assert_ok(&defended_eval(
        &victim,
        Some("ball,radius=0"),
        &dir.join("zero.json"),
    ));
    let zero = json(&dir.join("zero.json"));
    assert_eq!(zero["defense"]["overrides"], 0);
    assert_eq!(zero["returns"], bare["returns"]);
    // Bad specs are one-line errors; std units need a normaliser this agent does not have.
    for (bad, needle) in [
        ("ball,agg=max", "agg must be min or mean"),
        ("shield", "expected none or ball"),
        ("ball,unit=std", "normaliser"),
    ] {
        assert_one_line_error(
            &defended_eval(&victim, Some(bad), &dir.join("x.json")),
            needle,
        );
    }

    // The bias filter: fitted on the agent's clean episodes, named in the JSON with its box,
    // before the ball defense when both are on; its box needs a radius (a budget, or radius=R).
    let mut both = bin();
    both.args(["eval", "--checkpoint"])
        .arg(&victim)
        .args(["--episodes", "2", "--attack", "corner:+-+-", "--eps", "0.1"])
        .args(["--filter", "bias", "--defense", "ball", "--json"])
        .arg(dir.join("both.json"));
    assert_ok(&both.output().expect("runs"));
    let spec = json(&dir.join("both.json"))["defense"]["spec"].clone();
    assert_eq!(
        spec,
        "bias,radius=0.1,unit=raw,drift=0.1,rho=0.99,noise=0.05+ball,radius=0.1,unit=raw,agg=min,points=64"
    );
    let out = bin()
        .args(["eval", "--checkpoint"])
        .arg(&victim)
        .args(["--episodes", "1", "--filter", "bias"])
        .output()
        .expect("runs");
    assert_one_line_error(&out, "needs radius=R where no attack budget is known");
    // The white-box attack on the filter follows the fitted dynamics, filter on or off.
    let out = bin()
        .args(["eval", "--checkpoint"])
        .arg(&victim)
        .args([
            "--episodes",
            "1",
            "--attack",
            "stealth:++--@0.5",
            "--eps",
            "0.1",
            "--json",
        ])
        .arg(dir.join("stealth.json"))
        .output()
        .expect("runs");
    assert_ok(&out);
    let st = json(&dir.join("stealth.json"));
    assert_eq!(
        (st["attack"].clone(), st["white_box"].clone()),
        ("stealth:++--@0.5".into(), true.into())
    );
    assert!(st["max_linf_observed"].as_f64().expect("linf") <= 0.1 + 1e-6);

    // Adversary training records the defense it was trained against.
    let adv = dir.join("adv_ball");
    let out = bin()
        .args(["adversary", "--victim"])
        .arg(&victim)
        .args([
            "--eps",
            "0.1",
            "--env-steps",
            "64",
            "--defense",
            "ball,agg=mean",
        ])
        .arg("--out")
        .arg(&adv)
        .arg("--config")
        .arg(&adv_cfg)
        .output()
        .expect("runs");
    assert_ok(&out);
    assert_eq!(
        json(&adv.join("adversary.json"))["victim_defense"],
        "ball,radius=0.1,unit=raw,agg=mean,points=64"
    );

    // The judge: every row at ε defended (its own natural row too), the bare natural row not,
    // and a portfolio member trained against the bare agent is never reused for the defended one.
    let judge = |defense: Option<&str>| {
        let mut cmd = bin();
        cmd.args(["robustness", "--checkpoint"])
            .arg(&victim)
            .args(["--eps", "0.1", "--episodes", "2", "--ppo-seeds", "1"])
            .args([
                "--ppo-settings",
                "default",
                "--no-ddpg",
                "--no-mad",
                "--corners",
                "0",
            ])
            .args(["--adv-steps", "64", "--adv-config"])
            .arg(&adv_cfg)
            .arg("--out")
            .arg(dir.join("report"));
        if let Some(d) = defense {
            cmd.args(["--defense", d]);
        }
        cmd.output().expect("runs")
    };
    let first = judge(Some("ball"));
    assert_ok(&first);
    assert!(String::from_utf8_lossy(&first.stderr).contains("training ppo-default-s0"));
    let r = json(&dir.join("report/report.json"));
    assert_eq!(r["defense"], "ball,agg=min,points=64");
    let at = &r["at"][0];
    assert!(at["natural"]["overridden"].is_number(), "{at}");
    assert!(
        r["natural"].get("overridden").is_none(),
        "the bare natural row"
    );
    assert!(at["adaptive"][0]["overridden"].is_number());
    let meta = json(&dir.join("report/eps0.1/adversaries/ppo-default-s0/adversary.json"));
    assert_eq!(
        meta["victim_defense"],
        "ball,radius=0.1,unit=raw,agg=min,points=64"
    );
    let md = std::fs::read_to_string(dir.join("report/report.md")).expect("md");
    assert!(
        md.contains("**Defended** by `ball,agg=min,points=64`"),
        "{md}"
    );
    let again = judge(Some("ball"));
    assert_ok(&again);
    assert!(String::from_utf8_lossy(&again.stderr).contains("reusing ppo-default-s0"));
    let bare = judge(None);
    assert_ok(&bare);
    assert!(String::from_utf8_lossy(&bare.stderr).contains("training ppo-default-s0"));
    // With the filter: its model is written beside the report, and the white-box stealth
    // search (16 corners × 2 scales) joins the portfolio.
    let filtered = bin()
        .args(["robustness", "--checkpoint"])
        .arg(&victim)
        .args([
            "--eps",
            "0.1",
            "--episodes",
            "1",
            "--ppo-seeds",
            "0",
            "--no-ddpg",
            "--no-mad",
        ])
        .args([
            "--corners",
            "0",
            "--corner-episodes",
            "1",
            "--filter",
            "bias",
            "--out",
        ])
        .arg(dir.join("filtered"))
        .output()
        .expect("runs");
    assert_ok(&filtered);
    let r = json(&dir.join("filtered/report.json"));
    assert_eq!(r["at"][0]["stealth_search"]["tried"], 32);
    let rows = r["at"][0]["adaptive"].as_array().expect("rows").clone();
    assert!(rows.iter().any(|x| {
        x["attack"]
            .as_str()
            .is_some_and(|a| a.starts_with("stealth:"))
    }));
    assert!(dir.join("filtered/dynamics.json").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}
