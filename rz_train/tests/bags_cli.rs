//! `rz_train eval --record` and `rz_train train --from-bags`: evaluation episodes recorded as
//! MCAP bags hold what retraining needs (checked with the bag reader against the eval JSON),
//! an offline RobustZero run retrains from them (D_WC from the white-box attack's bag, D_RC
//! from the uniform one), and bad bags are clear errors.

use std::path::{Path, PathBuf};
use std::process::Output;

use rz_bags::{BagReader, topics};
use rz_msgs::{PerturbationInfo, SearchInfo, StepFeedback};

mod common;
use common::{TINY, bin};

fn tmp(name: &str) -> PathBuf {
    common::tmp("bags", name)
}

fn ok(out: Output) -> Output {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

fn record(run: &Path, attack: &str, bag: &Path, report: &Path) {
    ok(bin()
        .args(["eval", "--checkpoint"])
        .arg(run)
        .args([
            "--episodes",
            "3",
            "--seed",
            "5",
            "--attack",
            attack,
            "--eps",
            "0.1",
            "--record",
        ])
        .arg(bag)
        .arg("--json")
        .arg(report)
        .output()
        .expect("runs"));
}

#[test]
fn record_then_retrain_offline() {
    let dir = tmp("roundtrip");
    let cfg = dir.join("tiny.json");
    std::fs::write(&cfg, TINY).expect("config");
    let run = dir.join("run");
    ok(bin()
        .args([
            "train",
            "--env",
            "cartpole",
            "--algo",
            "smuzero",
            "--env-steps",
            "300",
            "--out",
        ])
        .arg(&run)
        .arg("--config")
        .arg(&cfg)
        .output()
        .expect("runs"));
    let bags = dir.join("bags");
    record(
        &run,
        "uniform",
        &bags.join("a_uniform.mcap"),
        &dir.join("uniform.json"),
    );
    record(&run, "mad", &bags.join("b_mad.mcap"), &dir.join("mad.json"));

    // The bag holds every step of every episode, equal to what the evaluation reported.
    let reader = BagReader::open(bags.join("a_uniform.mcap")).expect("open");
    let episodes = reader.episodes().expect("episodes");
    assert_eq!(episodes.len(), 3);
    let report = json(&dir.join("uniform.json"));
    let mut want: Vec<f64> = report["returns"]
        .as_array()
        .expect("returns")
        .iter()
        .map(|v| v.as_f64().expect("f64"))
        .collect();
    let mut got: Vec<f64> = episodes.iter().map(|e| e.episode_return).collect();
    want.sort_by(f64::total_cmp);
    got.sort_by(f64::total_cmp);
    assert_eq!(got, want);
    let steps: u64 = episodes.iter().map(|e| e.steps).sum();
    assert_eq!(steps, report["env_steps"].as_u64().expect("steps"));
    for e in &episodes {
        assert!(e.complete && e.terminated != e.truncated);
        assert_eq!(
            (e.attack_modes.as_str(), e.env.as_str()),
            ("uniform", "CartPole-v1")
        );
        let msgs = reader
            .episode_messages(e, &[topics::PERTURBATION])
            .expect("msgs");
        assert_eq!(msgs.len() as u64, e.steps);
        for m in msgs {
            let p: PerturbationInfo = m.decode_as().expect("decode");
            assert!(p.linf <= 0.1 + 1e-6 && p.linf > 0.0);
            assert_eq!(p.clean.len(), 4);
        }
        for m in reader
            .episode_messages(e, &[topics::SEARCH_INFO])
            .expect("msgs")
        {
            let s: SearchInfo = m.decode_as().expect("decode");
            assert_eq!(s.num_simulations, 8, "TINY's search.num_simulations");
            assert_eq!(s.visit_policy.len(), s.num_sampled as usize);
            assert!((s.visit_policy.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        }
        let fb = reader
            .episode_messages(e, &[topics::STEP_FEEDBACK])
            .expect("msgs");
        let last: StepFeedback = fb.last().expect("feedback").decode_as().expect("decode");
        assert_eq!(last.episode_return, e.episode_return);
    }

    // Offline RobustZero from both bags, starting from the recording agent.
    let off = dir.join("offline");
    ok(bin()
        .args([
            "train",
            "--algo",
            "robustzero",
            "--updates",
            "12",
            "--from-bags",
        ])
        .arg(&bags)
        .arg("--init")
        .arg(&run)
        .arg("--out")
        .arg(&off)
        .output()
        .expect("runs"));
    let data = json(&off.join("offline_data.json"));
    assert_eq!(data["worst_case_episodes"], 3, "{data}");
    assert_eq!(data["random_case_episodes"], 3, "{data}");
    assert_eq!(data["steps_without_search_info"], 0);
    let config = json(&off.join("config.json"));
    assert_eq!(config["offline"]["updates"], 12);
    assert_eq!(config["offline"]["bags"].as_array().expect("bags").len(), 2);
    let state = json(&off.join("checkpoint/state.json"));
    assert_eq!(state["updates"], 12);
    let last = std::fs::read_to_string(off.join("metrics.jsonl")).expect("metrics");
    let line: serde_json::Value =
        serde_json::from_str(last.lines().last().expect("line")).expect("json");
    assert!(line["robust"]["w1"].as_f64().expect("w1").is_finite());
    // Every recorded step carried its clean observation (PerturbationInfo): none is missing.
    assert_eq!(line["robust"]["ctr_clean_missing"], 0, "{line}");
    assert!(off.join("learning_curve.png").is_file());
    // The retrained agent is an ordinary checkpoint.
    ok(bin()
        .args(["eval", "--episodes", "2", "--checkpoint"])
        .arg(&off)
        .output()
        .expect("runs"));

    // A bag cut mid-file still trains from its complete chunks or fails clearly; garbage fails.
    let bytes = std::fs::read(bags.join("a_uniform.mcap")).expect("read");
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let out = bin()
        .args([
            "train",
            "--algo",
            "smuzero",
            "--updates",
            "2",
            "--from-bags",
        ])
        .arg(&cut)
        .arg("--init")
        .arg(&run)
        .arg("--out")
        .arg(dir.join("from_cut"))
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    if out.status.success() {
        let data = json(&dir.join("from_cut/offline_data.json"));
        assert_eq!(data["recovered_files"].as_array().expect("list").len(), 1);
    } else {
        assert!(err.contains("cut.mcap"), "{err}");
    }
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not a bag at all").expect("write");
    let out = bin()
        .args([
            "train",
            "--env",
            "cartpole",
            "--updates",
            "2",
            "--from-bags",
        ])
        .arg(&junk)
        .arg("--out")
        .arg(dir.join("from_junk"))
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("junk.mcap") && err.lines().count() == 1,
        "{err}"
    );
    // A Pendulum run cannot read CartPole bags.
    let out = bin()
        .args([
            "train",
            "--env",
            "pendulum",
            "--updates",
            "2",
            "--from-bags",
        ])
        .arg(bags.join("a_uniform.mcap"))
        .arg("--out")
        .arg(dir.join("wrong_env"))
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}
