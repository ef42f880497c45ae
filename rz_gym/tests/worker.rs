//! The gymnasium worker end to end, against scripted envs with known episode ends
//! (`sim_bridge/tests/scripted_envs.py`) and real gymnasium envs.
//!
//! These need the project's venv (gymnasium, MuJoCo), which `cargo test --workspace` on a
//! fresh machine does not have yet: they are `#[ignore]`d there and run by the CI suite
//! `tests/ci.d/32-gym-worker.sh` after `sim_bridge/setup_venv.sh`
//! (`cargo test -p rz_gym --test worker -- --ignored`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use rz_core::space::Action;
use rz_gym::{GymError, GymSpec, VecEnv};

fn scripted(env_id: &str, n: usize) -> GymSpec {
    let mut s = GymSpec::new(env_id, n);
    s.asynchronous = false;
    s.modules = vec!["scripted_envs".into()];
    s.python_path = vec![PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../sim_bridge/tests")];
    s
}

fn discrete(n: usize, a: u32) -> Vec<Action> {
    vec![
        Action {
            continuous: vec![],
            discrete: vec![a],
        };
        n
    ]
}

fn alive(pid: u32) -> bool {
    std::path::Path::new(&format!("/proc/{pid}")).exists()
        && std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .map(|s| !s.contains(") Z "))
            .unwrap_or(false)
}

fn gone_within(pid: u32, limit: Duration) -> bool {
    let t = Instant::now();
    while t.elapsed() < limit {
        if !alive(pid) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// One expected step: obs after it, reward, terminated, truncated, final obs where done.
type Expected = ([f32; 2], f64, bool, bool, Option<[f32; 2]>);

/// Episode lengths 3 (terminated), 6 cut at the 4-step limit (truncated), 2 (terminated): every
/// boundary, both flags and the final observation, step by step.
#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn autoreset_termination_and_truncation_map_exactly() {
    let mut env = VecEnv::spawn(scripted("rz_test/Scripted-v0", 2)).expect("spawn");
    assert_eq!(env.spaces().max_episode_steps, Some(4));
    assert_eq!(env.reset(0).expect("reset"), &[0.0, 0.0, 0.0, 0.0]);
    let want: [Expected; 9] = [
        ([0.0, 1.0], 1.0, false, false, None),
        ([0.0, 2.0], 2.0, false, false, None),
        ([1.0, 0.0], 3.0, true, false, Some([0.0, 3.0])),
        ([1.0, 1.0], 11.0, false, false, None),
        ([1.0, 2.0], 12.0, false, false, None),
        ([1.0, 3.0], 13.0, false, false, None),
        ([2.0, 0.0], 14.0, false, true, Some([1.0, 4.0])),
        ([2.0, 1.0], 21.0, false, false, None),
        ([3.0, 0.0], 22.0, true, false, Some([2.0, 2.0])),
    ];
    for (t, (obs, r, term, trunc, fin)) in want.iter().enumerate() {
        let s = env.step(&discrete(2, 1)).expect("step");
        for i in 0..2 {
            assert_eq!(&s.obs[2 * i..2 * i + 2], obs, "obs, step {t} env {i}");
            assert_eq!(s.reward[i], *r, "reward, step {t}");
            assert_eq!(
                (s.terminated[i], s.truncated[i]),
                (*term, *trunc),
                "flags, step {t}"
            );
            assert_eq!(s.done[i], fin.is_some(), "done, step {t}");
            let f = &s.final_obs[2 * i..2 * i + 2];
            assert_eq!(f, fin.unwrap_or([0.0, 0.0]), "final obs, step {t}");
        }
    }
}

/// Dict action {a: Box(-2, 2, (2,)), b: Discrete(3, start=1)} and Dict observation
/// {x: Box(2), y: Discrete(3)} echoing it: the mapping both ways, through the env.
#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn hybrid_actions_reach_the_env_in_its_units() {
    let mut env = VecEnv::spawn(scripted("rz_test/Hybrid-v0", 1)).expect("spawn");
    let sp = env.spaces().clone();
    assert_eq!(
        sp.obs_dim, 5,
        "x (2) and y one-hot (3), flattened the gymnasium way"
    );
    assert_eq!(sp.action.discrete, vec![3]);
    assert_eq!(sp.action.continuous.len(), 2);
    assert_eq!(
        (sp.action.continuous[0].low, sp.action.continuous[0].high),
        (-2.0, 2.0)
    );
    env.reset(0).expect("reset");
    let a = Action {
        continuous: vec![1.0, -0.5],
        discrete: vec![2],
    };
    let s = env.step(&[a]).expect("step");
    assert_eq!(s.obs, vec![2.0, -1.0, 0.0, 0.0, 1.0]);
    let wrong = Action {
        continuous: vec![0.0],
        discrete: vec![0],
    };
    assert!(matches!(env.step(&[wrong]), Err(GymError::Protocol { .. })));
}

#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn real_env_spaces_and_seeded_reproducibility() {
    let spaces = |id: &str| {
        VecEnv::spawn(GymSpec::new(id, 1))
            .expect(id)
            .spaces()
            .clone()
    };
    let cp = spaces("CartPole-v1");
    assert_eq!((cp.obs_dim, cp.action.discrete.clone()), (4, vec![2]));
    let pe = spaces("Pendulum-v1");
    assert_eq!((pe.obs_dim, pe.action.continuous.len()), (3, 1));
    assert_eq!(pe.action.continuous[0].high, 2.0);
    let ho = spaces("Hopper-v5");
    assert_eq!((ho.obs_dim, ho.action.continuous.len()), (11, 3));
    assert_eq!(ho.max_episode_steps, Some(1000));
    // Same seed, same actions: the same batches (async, 3 copies); another seed differs.
    let run = |seed: u64| {
        let mut env = VecEnv::spawn(GymSpec::new("CartPole-v1", 3)).expect("spawn");
        let mut seen = env.reset(seed).expect("reset").to_vec();
        for t in 0..40 {
            let s = env.step(&discrete(3, (t % 2) as u32)).expect("step");
            seen.extend_from_slice(&s.obs);
            seen.extend(s.done.iter().map(|&d| f32::from(u8::from(d))));
        }
        seen
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn unsupported_spaces_and_unknown_ids_are_refused_with_the_reason() {
    let refused = |id: &str| match VecEnv::spawn(scripted(id, 1)) {
        Err(GymError::Refused { reason, .. }) => reason,
        Err(e) => panic!("{id}: {e}"),
        Ok(_) => panic!("{id} was accepted"),
    };
    assert!(refused("rz_test/Image-v0").contains("image observations"));
    assert!(refused("rz_test/Unbounded-v0").contains("unbounded continuous actions"));
    assert!(refused("rz_test/Text-v0").contains("not supported"));
    assert!(refused("rz_test/NoSuchEnv-v0").contains("NoSuchEnv"));
}

#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn a_worker_that_dies_or_hangs_is_an_error_naming_the_env() {
    let mut env = VecEnv::spawn(scripted("rz_test/Crash-v0", 1)).expect("spawn");
    env.reset(0).expect("reset");
    env.step(&discrete(1, 0)).expect("step 1");
    env.step(&discrete(1, 0)).expect("step 2");
    let e = env
        .step(&discrete(1, 0))
        .expect_err("the env exits at step 3");
    assert!(matches!(e, GymError::Died { .. }), "{e}");
    assert!(e.to_string().contains("rz_test/Crash-v0"), "{e}");
    let mut spec = scripted("rz_test/Hang-v0", 1);
    spec.timeout = Duration::from_secs(3);
    let mut env = VecEnv::spawn(spec).expect("spawn");
    let pid = env.worker_pid();
    env.reset(0).expect("reset");
    env.step(&discrete(1, 0)).expect("step 1");
    let t = Instant::now();
    let e = env.step(&discrete(1, 0)).expect_err("step 2 hangs");
    assert!(matches!(e, GymError::Timeout { .. }), "{e}");
    assert!(t.elapsed() < Duration::from_secs(10));
    assert!(
        gone_within(pid, Duration::from_secs(5)),
        "the hung worker was not killed"
    );
}

#[test]
#[ignore = "needs the venv: tests/ci.d/32-gym-worker.sh"]
fn no_python_process_outlives_a_close_a_drop_or_a_killed_learner() {
    let env = VecEnv::spawn(GymSpec::new("CartPole-v1", 2)).expect("spawn");
    let pid = env.worker_pid();
    env.close();
    assert!(gone_within(pid, Duration::from_secs(5)), "close");
    let env = VecEnv::spawn(GymSpec::new("CartPole-v1", 2)).expect("spawn");
    let pid = env.worker_pid();
    drop(env);
    assert!(gone_within(pid, Duration::from_secs(5)), "drop");
    // A learner killed with SIGKILL: its worker sees end of input and exits with its envs.
    let mut learner = std::process::Command::new(env!("CARGO_BIN_EXE_rz_gym_bench"))
        .args([
            "--env",
            "CartPole-v1",
            "--num-envs",
            "2",
            "--steps",
            "100000000",
        ])
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("learner");
    let t = Instant::now();
    let worker = loop {
        let kids = std::fs::read_to_string(format!("/proc/{0}/task/{0}/children", learner.id()))
            .unwrap_or_default();
        if let Some(p) = kids
            .split_whitespace()
            .next()
            .and_then(|p| p.parse::<u32>().ok())
        {
            break p;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "no worker started");
        std::thread::sleep(Duration::from_millis(100));
    };
    std::thread::sleep(Duration::from_secs(3));
    let group = std::fs::read_to_string(format!("/proc/{worker}/task/{worker}/children"))
        .unwrap_or_default();
    learner.kill().expect("kill");
    learner.wait().expect("wait");
    assert!(
        gone_within(worker, Duration::from_secs(10)),
        "worker outlived the killed learner"
    );
    for p in group
        .split_whitespace()
        .filter_map(|p| p.parse::<u32>().ok())
    {
        assert!(
            gone_within(p, Duration::from_secs(10)),
            "env subprocess {p} outlived it"
        );
    }
}
