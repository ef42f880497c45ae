//! Where the bias filter's estimate stands under a constant corner of the ε-box (issue 29's
//! CartPole probe in `results/defenses/NOTES.md`). Not a check: ignored by default, it plays a
//! committed CartPole agent with the filter under two corners and prints, per dimension, the
//! mean |x̂ − o| (the filtered estimate against the clean observation) over steps 1–10, 11–50
//! and 51+, beside |õ − o| = ε. The filter is replayed on the episodes' received observations
//! and played actions, exactly as the agent's defender ran it.
//!
//! `cargo test -p rz_train --test filter_trace -- --ignored --nocapture`
//! (`RZ_TRACE_AGENT=DIR`, default results/robust_protocols/smuzero_cartpole_seed2/agent;
//! `RZ_TRACE_FILTER=SPEC`, default `bias`)

use std::path::{Path, PathBuf};

use rz_core::filter::FilterState;
use rz_core::perturb::{CornerOffset, EpsUnit, Epsilon};
use rz_core::train::{EvalStep, evaluate_observed, inference_model, purpose};
use rz_store::checkpoint::load_agent;
use rz_train::defense::DefensePlan;

const EPS: f64 = 0.05;

/// One step as the defender saw it: the received observation, the clean one, the played
/// action's code.
type Step = (Vec<f32>, Vec<f32>, Vec<f32>);
const EPISODES: usize = 20;

fn agent_dir() -> PathBuf {
    std::env::var_os("RZ_TRACE_AGENT").map_or_else(
        || {
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../results/robust_protocols/smuzero_cartpole_seed2/agent")
        },
        PathBuf::from,
    )
}

#[test]
#[ignore = "a measurement (about a minute), not a check"]
fn the_filters_error_over_an_episode_under_constant_corners() {
    let device = rz_core::net::backend::Backend::Flex.device().expect("flex");
    let agent = load_agent(&agent_dir(), &device).expect("agent");
    let eps = Epsilon::new(EPS).expect("eps");
    let filter_spec = std::env::var("RZ_TRACE_FILTER").unwrap_or_else(|_| "bias".into());
    let mut plan = DefensePlan::parse(None, Some(&filter_spec)).expect("spec");
    plan.fit(&agent).expect("fit");
    let defense = plan.at(&agent, eps, EpsUnit::Raw).expect("defense");
    let filter = defense.filter.clone().expect("a filter");
    let space = agent.state.spec.action_space.clone();
    let d = agent.state.spec.obs_dim;
    for signs in ["++++", "----", "++-+", "--+-"] {
        let signs_of: Vec<i8> = signs
            .chars()
            .map(|c| if c == '+' { 1 } else { -1 })
            .collect();
        let corner = CornerOffset::new(eps, signs_of).expect("a corner");
        let mut model = inference_model(
            agent.net.clone(),
            agent.state.spec.clone(),
            agent.config.backend,
        )
        .expect("model");
        let copies = rz_core::train::eval_copies(&agent.config.env, EPISODES, 8);
        let mut env = rz_train::envs::factory()
            .make(&agent.config.env, copies, 12345, purpose::EVAL_ENV)
            .expect("env");
        // Per episode: (received, clean, played action's code) per step.
        let mut steps: Vec<Vec<Step>> = vec![Vec::new(); EPISODES];
        let mut code = vec![0.0; space.encoding_dim()];
        let outcome = evaluate_observed(
            &mut model,
            env.as_mut(),
            EPISODES,
            12345,
            &agent.config.search,
            &defense,
            |_| Box::new(corner.clone()),
            |s: &EvalStep| {
                space.encode_into(&s.action.continuous, &s.action.discrete, &mut code);
                steps[s.episode].push((s.seen.to_vec(), s.clean.to_vec(), code.clone()));
            },
        )
        .expect("evaluation");
        // Replay the filter: x̂_0 = õ_0, then one step per played action.
        let bands = [(0usize, 10usize), (10, 50), (50, usize::MAX)];
        let mut err = vec![vec![(0.0f64, 0usize); d]; bands.len()];
        for ep in &steps {
            let mut st: Option<FilterState> = None;
            let mut out = vec![0.0f32; d];
            for (t, (seen, clean, _)) in ep.iter().enumerate() {
                match st.as_mut() {
                    None => {
                        st = Some(filter.start(seen));
                        out.copy_from_slice(seen);
                    }
                    Some(s) => filter.step(s, &ep[t - 1].2, seen, &mut out),
                }
                let band = bands
                    .iter()
                    .position(|&(a, b)| t >= a && t < b)
                    .expect("band");
                for k in 0..d {
                    let e = &mut err[band][k];
                    e.0 += f64::from((out[k] - clean[k]).abs());
                    e.1 += 1;
                }
            }
        }
        let returns: Vec<f64> = outcome.returns.clone();
        let mean = returns.iter().sum::<f64>() / returns.len() as f64;
        println!("corner {signs}: mean return {mean:.1} over {EPISODES} episodes");
        for (band, (a, b)) in bands.iter().enumerate() {
            let cells: Vec<String> = err[band]
                .iter()
                .map(|(s, n)| format!("{:.4}", s / (*n).max(1) as f64))
                .collect();
            let to = if *b == usize::MAX {
                "end".to_string()
            } else {
                b.to_string()
            };
            println!("  steps {a}..{to}: mean |x̂ − o| per dim {cells:?} (|õ − o| = {EPS})");
        }
    }
}
