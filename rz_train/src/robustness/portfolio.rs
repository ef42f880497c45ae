//! The attackers of one ε: fixed ones loaded from folders, and the adaptive portfolio trained
//! (or reused from an earlier run of the same report) and searched against the agent.

use std::path::Path;

use super::report::{
    AdversaryRef, AtEps, CornerSearch, CurveVerdict, Protocol, Row, curve_verdict,
};
use super::{EXHAUSTIVE_CORNERS, Judge, PpoSetting, eps_dir};
use crate::error::TrainError;
use crate::eval::AttackSpec;
use rz_core::adversary::{AdvAlgo, AdversaryConfig};
use rz_core::perturb::{Epsilon, corners};
use rz_store::adversary::AdversaryMeta;

/// The file beside a trained adversary naming the victim weights it was trained against.
const VICTIM_CRC: &str = "victim_crc32.txt";

/// Reads an adversary folder's training curve (`metrics.jsonl`: `env_steps`,
/// `victim_return`, `episodes` per iteration); `None` when the folder has none.
fn curve_of(dir: &Path, total: u64) -> Option<CurveVerdict> {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl")).ok()?;
    let points: Vec<(u64, f64, usize)> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| {
            Some((
                v.get("env_steps")?.as_u64()?,
                v.get("victim_return")?.as_f64()?,
                v.get("episodes")?.as_u64()? as usize,
            ))
        })
        .collect();
    Some(curve_verdict(&points, total))
}

fn adversary_ref(
    dir: &Path,
    meta: &AdversaryMeta,
    here: bool,
    setting: Option<&str>,
) -> AdversaryRef {
    AdversaryRef {
        dir: dir.display().to_string(),
        trained_here: here,
        algo: meta.algo.name().into(),
        setting: setting.map(str::to_string),
        seed: meta.seed,
        trained_eps: meta.eps.get(),
        env_steps: meta.env_steps,
        wall_s: meta.wall_s,
        victim: meta.victim.clone(),
        curve: curve_of(dir, meta.env_steps),
    }
}

/// A given adversary folder evaluated at `eps` (rescaled when trained at another).
pub(super) fn fixed_row(
    judge: &Judge,
    protocol: Protocol,
    label: &str,
    dir: &Path,
    eps: Epsilon,
) -> Result<Row, TrainError> {
    let agent = &judge.agent;
    let (meta, _) = rz_store::adversary::load(dir, agent.env(), agent.obs_dim(), eps)?;
    let r = adversary_ref(dir, &meta, false, None);
    judge.row(
        protocol,
        label,
        AttackSpec::Learned(meta.algo, dir.to_path_buf()),
        eps,
        Some(r),
    )
}

/// The adversary in `dir` when it was trained with exactly these settings against these very
/// weights; `None` when it must be trained (absent, partial, different, or trained against
/// another agent in the same folder).
fn reusable(
    judge: &Judge,
    dir: &Path,
    algo: AdvAlgo,
    eps: Epsilon,
    seed: u64,
    config: &AdversaryConfig,
) -> Option<AdversaryMeta> {
    let (unit, steps, victim) = (
        judge.args.eps_unit,
        judge.args.adv_steps,
        &judge.args.checkpoint,
    );
    let crc = std::fs::read_to_string(dir.join(VICTIM_CRC)).ok()?;
    if crc.trim() != format!("{:08x}", judge.victim_crc) {
        return None;
    }
    let meta = rz_store::adversary::load_meta(dir).ok()?;
    let same_config =
        serde_json::to_value(&meta.config).ok()? == serde_json::to_value(config).ok()?;
    let same = meta.algo == algo
        && (meta.eps.get() - eps.get()).abs() < 1e-12
        && meta.eps_unit == unit
        && meta.seed == seed
        && meta.env_steps >= steps
        && same_config
        && meta.victim == victim.display().to_string()
        && meta.victim_defense == judge.defense_label(eps)
        && dir.join("actor.bpk").is_file();
    same.then_some(meta)
}

/// One learned member: reused when already trained with these settings, else trained.
fn learned_row(
    judge: &Judge,
    algo: AdvAlgo,
    setting: Option<PpoSetting>,
    seed: u64,
    config: AdversaryConfig,
    eps: Epsilon,
) -> Result<Row, TrainError> {
    let args = judge.args;
    let label = match setting {
        Some(s) => format!("{}-{}-s{seed}", algo.name(), s.name()),
        None => format!("{}-s{seed}", algo.name()),
    };
    let dir = args.out.join(eps_dir(eps)).join("adversaries").join(&label);
    let (meta, here) = match reusable(judge, &dir, algo, eps, seed, &config) {
        Some(meta) => {
            eprintln!("reusing {label} in {}", dir.display());
            (meta, false)
        }
        None => {
            eprintln!(
                "training {label} ({} env steps) into {}",
                args.adv_steps,
                dir.display()
            );
            let _ = std::fs::remove_dir_all(&dir);
            let t = crate::adversary::train(crate::adversary::AdversaryJob {
                victim: &args.checkpoint,
                algo,
                eps,
                unit: args.eps_unit,
                env_steps: args.adv_steps,
                seed,
                out: &dir,
                config,
                defense: &judge.plan,
                quiet: true,
            })?;
            let crc = dir.join(VICTIM_CRC);
            std::fs::write(&crc, format!("{:08x}\n", judge.victim_crc))
                .map_err(crate::error::io(&crc))?;
            (t.meta, true)
        }
    };
    let r = adversary_ref(&dir, &meta, here, setting.map(PpoSetting::name));
    judge.row(
        Protocol::Adaptive,
        &label,
        AttackSpec::Learned(algo, dir),
        eps,
        Some(r),
    )
}

/// The adaptive portfolio at `eps`, its rows pushed into `at`.
pub(super) fn adaptive(judge: &Judge, eps: Epsilon, at: &mut AtEps) -> Result<(), TrainError> {
    let args = judge.args;
    let p = &args.portfolio;
    for &setting in &p.ppo_settings {
        for k in 0..p.ppo_seeds as u64 {
            let config = setting.apply(&args.adv_config);
            at.adaptive.push(learned_row(
                judge,
                AdvAlgo::Ppo,
                Some(setting),
                args.adv_seed + k,
                config,
                eps,
            )?);
        }
    }
    if p.ddpg {
        let config = args.adv_config.clone();
        at.adaptive.push(learned_row(
            judge,
            AdvAlgo::Ddpg,
            None,
            args.adv_seed,
            config,
            eps,
        )?);
    }
    given(judge, eps, at)?;
    let white_box = [
        (p.mad, "mad", AttackSpec::Mad),
        (p.critic, "critic", AttackSpec::Critic),
    ];
    for (_, label, spec) in white_box.into_iter().filter(|w| w.0) {
        if judge.agent.muzero().is_none() {
            at.skipped.push(format!(
                "{label} (white-box: it reads a MuZero agent's networks; a baseline agent has none)"
            ));
            continue;
        }
        at.adaptive
            .push(judge.row(Protocol::Adaptive, label, spec, eps, None)?);
    }
    if p.corners > 0 {
        corner_search(judge, eps, at)?;
    }
    stealth_search(judge, eps, at)?;
    Ok(())
}

/// The given adversaries trained at `eps` join the portfolio; the others are listed as left out.
fn given(judge: &Judge, eps: Epsilon, at: &mut AtEps) -> Result<(), TrainError> {
    let agent = &judge.agent;
    for (i, (algo, dir)) in judge.args.portfolio.given.iter().enumerate() {
        let (meta, _) = rz_store::adversary::load(dir, agent.env(), agent.obs_dim(), eps)?;
        if (meta.eps.get() - eps.get()).abs() > 1e-12 {
            at.skipped.push(format!(
                "given {} adversary {} (trained at eps {}, not {})",
                algo.name(),
                dir.display(),
                meta.eps.get(),
                eps.get()
            ));
            continue;
        }
        let label = format!("given-{}-{}", i + 1, algo.name());
        let r = adversary_ref(dir, &meta, false, None);
        at.adaptive.push(judge.row(
            Protocol::Adaptive,
            &label,
            AttackSpec::Learned(*algo, dir.clone()),
            eps,
            Some(r),
        )?);
    }
    Ok(())
}

/// Screens corners of the ε-box on a few episodes (another seed than the evaluation's) and
/// evaluates the best one in full.
fn corner_search(judge: &Judge, eps: Epsilon, at: &mut AtEps) -> Result<(), TrainError> {
    let args = judge.args;
    let p = &args.portfolio;
    let dim = judge.agent.obs_dim();
    let mut rng = rz_core::rng::stream(args.adv_seed, 0xC0, 0);
    let tried = corners(dim, EXHAUSTIVE_CORNERS, p.corners, &mut rng);
    let candidates = tried.into_iter().map(AttackSpec::Corner).collect();
    let (search, row) = screen(judge, eps, candidates, dim <= EXHAUSTIVE_CORNERS)?;
    at.adaptive.extend(row);
    at.corner_search = Some(search);
    Ok(())
}

/// Starting scales of the stealth attack: from a corner, and from a tenth of one (so that
/// the offset can grow along the dynamics' unstable directions before the box binds).
const STEALTH_SCALES: [f64; 2] = [1.0, 0.1];

/// With the bias filter on: the white-box attack on it ([`AttackSpec::Stealth`]), every corner
/// the corner search tries at each of [`STEALTH_SCALES`], screened the same way.
pub(super) fn stealth_search(
    judge: &Judge,
    eps: Epsilon,
    at: &mut AtEps,
) -> Result<(), TrainError> {
    if judge.plan.dynamics.is_none() || judge.plan.filter.is_none() {
        return Ok(());
    }
    let args = judge.args;
    let dim = judge.agent.obs_dim();
    let mut rng = rz_core::rng::stream(args.adv_seed, 0xC0, 0);
    let tried = corners(
        dim,
        EXHAUSTIVE_CORNERS,
        args.portfolio.corners.max(1),
        &mut rng,
    );
    let candidates = (tried.iter())
        .flat_map(|c| STEALTH_SCALES.map(|s| AttackSpec::Stealth(c.clone(), s)))
        .collect();
    let (search, row) = screen(judge, eps, candidates, dim <= EXHAUSTIVE_CORNERS)?;
    at.adaptive.extend(row);
    at.stealth_search = Some(search);
    Ok(())
}

/// Screens `candidates` on the portfolio's screening episodes and evaluates the best in full.
fn screen(
    judge: &Judge,
    eps: Epsilon,
    candidates: Vec<AttackSpec>,
    exhaustive: bool,
) -> Result<(CornerSearch, Option<Row>), TrainError> {
    let args = judge.args;
    let p = &args.portfolio;
    let screen_seed = args.seed.wrapping_add(1);
    let mut screened = Vec::with_capacity(candidates.len());
    for spec in &candidates {
        let (r, _) = judge.evaluate(
            spec.clone(),
            Some(eps),
            eps,
            p.corner_episodes,
            screen_seed,
            None,
        )?;
        screened.push((spec.name(), r.mean));
    }
    let best = (screened.iter().enumerate())
        .reduce(|a, b| if b.1.1 < a.1.1 { b } else { a })
        .map(|(i, _)| i);
    let mut row = None;
    if let Some(i) = best {
        let label = screened[i].0.clone();
        eprintln!(
            "search: {} candidates, best {label} ({:.1} over {} screening episodes)",
            candidates.len(),
            screened[i].1,
            p.corner_episodes
        );
        let spec = candidates[i].clone();
        row = Some(judge.row(Protocol::Adaptive, &label, spec, eps, None)?);
    }
    let search = CornerSearch {
        tried: candidates.len(),
        exhaustive,
        episodes_each: p.corner_episodes,
        seed: screen_seed,
        screened,
    };
    Ok((search, row))
}
