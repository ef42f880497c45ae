//! Reanalyse beyond one episode: the round-robin cursor over two buffers, and online training
//! with `reanalyse_steps_per_iteration` (deterministic, and its targets really change).

mod common;

use common::collected;
use rz_core::config::TrainConfig;
use rz_core::env::EnvKind;
use rz_core::net::infer::BurnModel;
use rz_core::replay::{Episode, ReplayBuffer};
use rz_core::rng::stream;
use rz_core::search::SearchOptions;
use rz_core::train::reanalyse::{ReanalyseCursor, ReanalyseOptions, ReanalyseTargets};
use rz_core::train::{IterationReport, Trainer};
use std::sync::{Mutex, MutexGuard};

/// burn seeds weight initialisation per device, process-wide: tests that build networks take
/// turns so a seeded run's initial weights are not interleaved with another test's draws.
static BURN_INIT: Mutex<()> = Mutex::new(());

fn exclusive() -> MutexGuard<'static, ()> {
    BURN_INIT.lock().unwrap_or_else(|e| e.into_inner())
}

fn tiny(env: EnvKind, env_steps: u64) -> TrainConfig {
    let mut cfg = common::tiny(env, 5, env_steps);
    cfg.min_replay_steps = 64;
    cfg.steps_per_iteration = 64;
    cfg
}

#[test]
fn cursor_walks_both_buffers_round_robin() {
    let _turn = exclusive();
    let cfg = tiny(EnvKind::Cartpole, 1000);
    let (mut model, mut eps) = collected(&cfg, 64, 3);
    eps.truncate(3);
    let spoil = |mut e: Episode| {
        e.root_values.iter_mut().for_each(|v| *v = 999.0);
        e
    };
    let (mut wc, mut rc) = (ReplayBuffer::new(10_000), ReplayBuffer::new(10_000));
    wc.push(spoil(eps[0].clone()));
    rc.push(spoil(eps[1].clone()));
    rc.push(spoil(eps[2].clone()));
    let fresh = |b: &ReplayBuffer, i: usize| {
        b.episode(i)
            .expect("stored")
            .root_values
            .iter()
            .all(|&v| v != 999.0)
    };
    let mut cursor = ReanalyseCursor::new(
        stream(0, 10, 0),
        ReanalyseOptions {
            search: SearchOptions {
                add_exploration_noise: true,
            },
            targets: ReanalyseTargets::All,
        },
    );
    let search = cfg.search.clone();
    let one_step = |c: &mut ReanalyseCursor,
                    m: &mut BurnModel,
                    wc: &mut ReplayBuffer,
                    rc: &mut ReplayBuffer| {
        c.run(m, [Some(wc), Some(rc)], 4, &search, 1).expect("run")
    };
    // One step asked: one whole episode done, the first of D_WC.
    let done = one_step(&mut cursor, &mut model, &mut wc, &mut rc);
    assert_eq!(done, eps[0].len());
    assert!(fresh(&wc, 0) && !fresh(&rc, 0) && !fresh(&rc, 1));
    // Then D_RC in order.
    let done = one_step(&mut cursor, &mut model, &mut wc, &mut rc);
    assert_eq!(done, eps[1].len());
    assert!(fresh(&rc, 0) && !fresh(&rc, 1));
    let done = one_step(&mut cursor, &mut model, &mut wc, &mut rc);
    assert_eq!(done, eps[2].len());
    assert!(fresh(&rc, 1));
    // A missing buffer is skipped; empty buffers end the call instead of spinning.
    let total: usize = eps.iter().map(Episode::len).sum();
    let done = cursor
        .run(&mut model, [None, Some(&mut rc)], 4, &cfg.search, total)
        .expect("run");
    assert!(done >= eps[1].len() + eps[2].len());
    let (mut e1, mut e2) = (ReplayBuffer::new(10), ReplayBuffer::new(10));
    let done = cursor
        .run(
            &mut model,
            [Some(&mut e1), Some(&mut e2)],
            4,
            &cfg.search,
            100,
        )
        .expect("run");
    assert_eq!(done, 0);
}

fn run(cfg: &TrainConfig) -> Vec<IterationReport> {
    let mut trainer = Trainer::new(cfg.clone(), None).expect("trainer");
    let mut reports = Vec::new();
    while !trainer.finished() {
        reports.push(trainer.iterate().expect("iterate"));
    }
    reports
}

fn losses(reports: &[IterationReport]) -> Vec<(f32, f32)> {
    reports
        .iter()
        .filter_map(|r| r.stats.as_ref().map(|s| (s.value, s.policy)))
        .collect()
}

#[test]
fn online_reanalyse_is_deterministic_and_changes_the_targets() {
    let _turn = exclusive();
    let off = tiny(EnvKind::Pendulum, 512);
    let mut on = off.clone();
    on.reanalyse_steps_per_iteration = 200;
    let (a, b, plain) = (run(&on), run(&on), run(&off));
    assert_eq!(
        losses(&plain),
        losses(&run(&off)),
        "plain runs are deterministic"
    );
    assert!(plain.iter().all(|r| r.reanalysed_steps == 0));
    // Pendulum episodes are 200 steps: one whole episode per iteration once one is stored.
    assert!(
        a.iter().any(|r| r.reanalysed_steps >= 200),
        "reanalysed: {:?}",
        a.iter().map(|r| r.reanalysed_steps).collect::<Vec<_>>()
    );
    assert_eq!(losses(&a), losses(&b), "same seed, same run");
    assert!(!losses(&a).is_empty());
    assert_ne!(
        losses(&a),
        losses(&plain),
        "refreshed targets change the losses"
    );
}
