//! Reanalyse beyond one episode: the round-robin cursor over two buffers, and online training
//! with `reanalyse_steps_per_iteration` (deterministic, and its targets really change), the
//! detached search the overlapped run uses, and its older snapshot.

mod common;

use common::collected;
use rz_core::CoreError;
use rz_core::config::TrainConfig;
use rz_core::env::EnvKind;
use rz_core::net::infer::BurnModel;
use rz_core::replay::{Episode, ReplayBuffer};
use rz_core::rng::stream;
use rz_core::search::SearchOptions;
use rz_core::train::reanalyse::{
    ReanalyseCursor, ReanalyseOptions, ReanalyseTargets, apply_targets,
};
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
    // After the join, with the refreshed snapshot (the default; the overlapped Reanalyse is
    // the next test's).
    assert!(!on.reanalyse_overlap);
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

#[test]
fn detached_targets_write_nothing_until_applied_and_match_run() {
    let _turn = exclusive();
    let cfg = tiny(EnvKind::Cartpole, 1000);
    let (mut model, mut eps) = collected(&cfg, 64, 2);
    eps.truncate(2);
    let fill = || {
        let (mut wc, mut rc) = (ReplayBuffer::new(10_000), ReplayBuffer::new(10_000));
        wc.push(eps[0].clone());
        rc.push(eps[1].clone());
        (wc, rc)
    };
    let cursor = || {
        ReanalyseCursor::new(
            stream(0, 10, 0),
            ReanalyseOptions {
                search: SearchOptions {
                    add_exploration_noise: true,
                },
                targets: ReanalyseTargets::All,
            },
        )
    };
    let steps = eps[0].len() + eps[1].len();
    let (mut wc_run, mut rc_run) = fill();
    let done = cursor()
        .run(
            &mut model,
            [Some(&mut wc_run), Some(&mut rc_run)],
            4,
            &cfg.search,
            steps,
        )
        .expect("run");
    assert_eq!(done, steps);
    let (mut wc, mut rc) = fill();
    let refreshed = cursor()
        .search_targets(&mut model, [Some(&wc), Some(&rc)], 4, &cfg.search, steps)
        .expect("search");
    assert_eq!(refreshed.len(), 2);
    assert_eq!(wc.episode(0), Some(&eps[0]), "searching writes nothing");
    assert_eq!(rc.episode(0), Some(&eps[1]), "searching writes nothing");
    let written = apply_targets(
        &mut [Some(&mut wc), Some(&mut rc)],
        refreshed,
        cfg.search.discount,
    )
    .expect("apply");
    assert_eq!(written, steps);
    assert_eq!(wc.episode(0), wc_run.episode(0), "applied = run");
    assert_eq!(rc.episode(0), rc_run.episode(0), "applied = run");
    assert_ne!(wc.episode(0), Some(&eps[0]), "the targets changed");
    // Targets of an episode the buffer no longer holds are an error, not dropped.
    let refreshed = cursor()
        .search_targets(&mut model, [Some(&wc), None], 4, &cfg.search, 1)
        .expect("search");
    let mut empty = ReplayBuffer::new(10);
    let err = apply_targets(
        &mut [Some(&mut empty), None],
        refreshed,
        cfg.search.discount,
    )
    .expect_err("stale");
    assert!(
        matches!(
            err,
            CoreError::ReanalyseStale {
                stream: 0,
                episode: 0
            }
        ),
        "{err}"
    );
}

#[test]
fn overlapped_reanalyse_acts_with_the_older_snapshot_and_reports_its_time() {
    let _turn = exclusive();
    let mut overlapped = tiny(EnvKind::Pendulum, 1024);
    overlapped.reanalyse_steps_per_iteration = 200;
    overlapped.reanalyse_overlap = true;
    let mut serial = overlapped.clone();
    serial.reanalyse_overlap = false;
    let (a, b, s) = (run(&overlapped), run(&overlapped), run(&serial));
    assert_eq!(losses(&a), losses(&b), "same seed, same run");
    assert!(a.iter().any(|r| r.reanalysed_steps >= 200));
    assert!(s.iter().any(|r| r.reanalysed_steps >= 200));
    // The first reanalysed targets reach the learner one iteration later either way, from
    // weights one iteration apart: the losses part from then on.
    assert_ne!(losses(&a), losses(&s), "older weights, other targets");
    for r in &a {
        let learned = r.stats.is_some();
        assert_eq!(
            r.snapshot_lag_updates > 0,
            learned,
            "lag = this iteration's updates"
        );
        assert!(!learned || r.timing.learn_s > 0.0);
        assert!(r.timing.collect_s > 0.0 && r.timing.iteration_s >= r.timing.collect_s);
        assert!(r.reanalysed_steps == 0 || r.timing.reanalyse_s > 0.0);
    }
}
