//! Golden trajectories: our CartPole-v1 and Pendulum-v1 replay gymnasium 1.4's recorded
//! episodes (initial state, actions) step by step. Fixtures: `scripts/gen_golden_trajectories.py`.

use rz_core::env::{CartPole, Environment, Pendulum};
use rz_core::space::Action;
use serde_json::Value;

fn load(name: &str) -> Value {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).expect("fixture is JSON")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

#[test]
fn cartpole_matches_gymnasium() {
    let fx = load("cartpole_golden.json");
    let mut saw_truncation = false;
    for ep in fx["episodes"].as_array().expect("episodes") {
        let s = floats(&ep["initial_state"]);
        let mut env = CartPole::new();
        env.set_state([s[0], s[1], s[2], s[3]]);
        let steps = ep["steps"].as_array().expect("steps");
        for (i, st) in steps.iter().enumerate() {
            let a = st["action"].as_u64().expect("int action") as u32;
            let out = env
                .step(&Action {
                    continuous: vec![],
                    discrete: vec![a],
                })
                .expect("valid");
            let want = floats(&st["obs"]);
            for (g, w) in out.obs.iter().zip(&want) {
                assert!(
                    (f64::from(*g) - w).abs() <= 1e-6 * w.abs().max(1.0),
                    "step {i}: {g} vs {w}"
                );
            }
            assert_eq!(out.reward, st["reward"].as_f64().expect("reward"));
            assert_eq!(
                out.terminated,
                st["terminated"].as_bool().expect("bool"),
                "step {i}"
            );
            assert_eq!(
                out.truncated,
                st["truncated"].as_bool().expect("bool"),
                "step {i}"
            );
        }
        saw_truncation |= steps.len() == 500;
    }
    assert!(saw_truncation, "the fixture covers the 500-step time limit");
}

#[test]
fn pendulum_matches_gymnasium() {
    let fx = load("pendulum_golden.json");
    for ep in fx["episodes"].as_array().expect("episodes") {
        let s = floats(&ep["initial_state"]);
        let mut env = Pendulum::new();
        env.set_state([s[0], s[1]]);
        let steps = ep["steps"].as_array().expect("steps");
        assert_eq!(steps.len(), 200);
        for (i, st) in steps.iter().enumerate() {
            let torque = floats(&st["action"])[0] as f32;
            let out = env.step_torque(torque);
            let want = floats(&st["obs"]);
            for (g, w) in out.obs.iter().zip(&want) {
                assert!((f64::from(*g) - w).abs() <= 1e-5, "step {i}: {g} vs {w}");
            }
            let r = st["reward"].as_f64().expect("reward");
            assert!(
                (out.reward - r).abs() <= 1e-9 * r.abs().max(1.0),
                "step {i}: {} vs {r}",
                out.reward
            );
            assert!(!out.terminated);
            assert_eq!(out.truncated, i == 199, "step {i}");
        }
    }
}

#[test]
fn normalised_pendulum_action_maps_onto_the_torque_box() {
    let space = Pendulum::new().action_space();
    assert_eq!(space.to_env(0, -1.0), -2.0);
    assert_eq!(space.to_env(0, 0.25), 0.5);
    assert_eq!(space.to_env(0, 1.0), 2.0);
    let mut env = Pendulum::new();
    assert!(
        env.step(&Action {
            continuous: vec![f32::NAN],
            discrete: vec![]
        })
        .is_err()
    );
    assert!(
        env.step(&Action {
            continuous: vec![0.1, 0.2],
            discrete: vec![]
        })
        .is_err()
    );
}
