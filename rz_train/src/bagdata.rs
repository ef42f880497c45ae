//! `rz_train train --from-bags`: recorded MCAP bags (from drills, `rz_train eval --record` or
//! any recorder of the rz_msgs graph) back into replay episodes.
//!
//! Messages are matched by type and by their `(episode, step)` fields, not by topic, so
//! namespaced or remapped graphs read the same. Per step a usable record needs the
//! observation the agent acted on (the PerturbationInfo's `perturbed` vector, else the
//! Observation on `--obs-topic`, by default the only Observation topic or `/rz/observation`;
//! a bag with several Observation topics and none of them `/rz/observation`, like a drill's
//! clean and perturbed ones, needs `--obs-topic` only for steps without PerturbationInfo),
//! the Action and the StepFeedback; the clean observation comes from PerturbationInfo (else it
//! equals the observation), the root value and policy targets from SearchInfo when present
//! (Reanalyse recomputes them anyway). An episode whose recording stops early keeps its steps
//! up to the first incomplete one; one never closed by a terminal feedback is counted as
//! `incomplete` and kept, treated as truncated at its last step.
//!
//! Buffers: episodes recorded under a learned or white-box attacker (`ppo`, `ddpg`, `mad`) go
//! to D_WC; under noise (`uniform`, `gaussian`) or none to D_RC.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use rz_bags::{BagReader, EpisodeInfo, topics};
use rz_core::env::EnvSpec;
use rz_core::net::NetSpec;
use rz_core::replay::Episode;
use rz_core::space::ActionSpace;
use rz_core::train::reanalyse::bellman_final_value;
use rz_msgs::{Action, AnyMessage, Observation, PerturbationInfo, SearchInfo, StepFeedback};
use serde::Serialize;

use crate::error::TrainError;

/// What the loader found, written beside the run as `offline_data.json`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DataReport {
    /// Bag files read, in order.
    pub files: Vec<String>,
    /// Episodes turned into replay episodes.
    pub episodes: usize,
    /// Their steps.
    pub steps: usize,
    /// Episodes per attacker mode (`none` when no PerturbationInfo was recorded).
    pub modes: BTreeMap<String, usize>,
    /// Episodes in D_WC and D_RC.
    pub worst_case_episodes: usize,
    /// Episodes in D_RC.
    pub random_case_episodes: usize,
    /// Episodes whose recording ended before a terminal feedback (kept, as truncated).
    pub incomplete: usize,
    /// Episodes without any complete step (skipped).
    pub empty: usize,
    /// Steps that lacked a SearchInfo (their targets exist only after Reanalyse).
    pub steps_without_search_info: usize,
    /// Mean undiscounted return of the recorded episodes.
    pub mean_return: f64,
    /// Bags read by recovery (their summary was missing: a killed recorder).
    pub recovered_files: Vec<String>,
    /// Episodes of those bags rebuilt from their messages because their `rz_episode` record
    /// was cut off (complete up to a terminal feedback, so not `incomplete`).
    pub recovered_episodes: usize,
}

/// The recorded episodes, split by buffer.
#[derive(Debug, Default)]
pub struct BagData {
    /// Episodes for D_WC.
    pub worst_case: Vec<Episode>,
    /// Episodes for D_RC.
    pub random_case: Vec<Episode>,
    /// What was read.
    pub report: DataReport,
}

/// `paths` expanded: files as given, folders to their `*.mcap` files in sorted order.
pub fn expand(paths: &[PathBuf]) -> Result<Vec<PathBuf>, TrainError> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(crate::error::io(p))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "mcap"))
                .collect();
            found.sort();
            if found.is_empty() {
                return Err(bad(p, "folder holds no .mcap file".into()));
            }
            out.extend(found);
        } else {
            out.push(p.clone());
        }
    }
    if out.is_empty() {
        return Err(TrainError::Bag {
            path: PathBuf::new(),
            message: "no bag given".into(),
        });
    }
    Ok(out)
}

/// Reads every bag in `files` into episodes for `env` with `k` children per step.
pub fn load(
    files: &[PathBuf],
    env: &EnvSpec,
    spec: &NetSpec,
    k: usize,
    discount: f32,
    obs_topic: Option<&str>,
) -> Result<BagData, TrainError> {
    let (obs_dim, space) = (spec.obs_dim, spec.action_space.clone());
    let mut data = BagData::default();
    let mut total_return = 0.0;
    for path in files {
        let reader = BagReader::open(path).map_err(|e| bad(path, e.to_string()))?;
        data.report.files.push(path.display().to_string());
        if reader.recovery().is_some() {
            data.report.recovered_files.push(path.display().to_string());
        }
        let obs_topic = pick_obs_topic(&reader, obs_topic, path)?;
        let ambiguous = match &obs_topic {
            ObsTopic::Named(_) => None,
            ObsTopic::Ambiguous(found) => Some(found.as_slice()),
        };
        let infos = reader.episodes().map_err(|e| bad(path, e.to_string()))?;
        for info in infos {
            let steps = step_records(&reader, &info, &obs_topic, path)?;
            let where_ = |step: u32| format!("episode {} step {step}", info.episode);
            let built = build_episode(&steps, env, obs_dim, &space, k, ambiguous)
                .map_err(|(step, why)| bad(path, format!("{}: {why}", where_(step))))?;
            let Some((mut ep, mode, missing)) = built else {
                data.report.empty += 1;
                continue;
            };
            if !ep.terminated {
                ep.final_value = bellman_final_value(&ep, discount);
            }
            total_return += ep.episode_return();
            data.add(ep, mode, missing, &info);
        }
    }
    data.report.worst_case_episodes = data.worst_case.len();
    data.report.random_case_episodes = data.random_case.len();
    data.report.mean_return = if data.report.episodes > 0 {
        total_return / data.report.episodes as f64
    } else {
        f64::NAN
    };
    if data.report.episodes == 0 {
        return Err(TrainError::Bag {
            path: files.first().cloned().unwrap_or_default(),
            message: format!("no usable episode in {} bag(s)", files.len()),
        });
    }
    Ok(data)
}

impl BagData {
    /// Files a built episode (recorded under attacker `mode`, `missing` steps without
    /// SearchInfo) into its buffer and counts it in the report.
    fn add(&mut self, ep: Episode, mode: String, missing: usize, info: &EpisodeInfo) {
        let report = &mut self.report;
        if !info.complete {
            report.incomplete += 1;
        }
        if info.recovered {
            report.recovered_episodes += 1;
        }
        report.steps_without_search_info += missing;
        report.episodes += 1;
        report.steps += ep.len();
        let worst_case = matches!(mode.as_str(), "ppo" | "ddpg" | "mad");
        *report.modes.entry(mode).or_default() += 1;
        if worst_case {
            self.worst_case.push(ep);
        } else {
            self.random_case.push(ep);
        }
    }
}

/// The messages of episode `info` in the bag at `path`, grouped by step: the Observation on
/// `obs_topic`, the PerturbationInfo, Action, StepFeedback and SearchInfo whose `episode`
/// field is `info`'s (other messages are skipped). Returns an error on an undecodable one.
fn step_records(
    reader: &BagReader,
    info: &EpisodeInfo,
    obs_topic: &ObsTopic,
    path: &Path,
) -> Result<BTreeMap<u32, StepRecord>, TrainError> {
    let raw = reader
        .episode_messages(info, &[])
        .map_err(|e| bad(path, e.to_string()))?;
    let mut steps: BTreeMap<u32, StepRecord> = BTreeMap::new();
    for m in raw {
        let msg = m.decode().map_err(|e| {
            bad(
                path,
                format!("episode {}: message on {}: {e}", info.episode, m.topic),
            )
        })?;
        let (episode, step) = match &msg {
            AnyMessage::Observation(o) => (o.episode, o.step),
            AnyMessage::PerturbationInfo(o) => (o.episode, o.step),
            AnyMessage::Action(o) => (o.episode, o.step),
            AnyMessage::StepFeedback(o) => (o.episode, o.step),
            AnyMessage::SearchInfo(o) => (o.episode, o.step),
            _ => continue,
        };
        if episode != info.episode {
            continue;
        }
        let rec = steps.entry(step).or_default();
        match msg {
            AnyMessage::Observation(o) if obs_topic.is(&m.topic) => rec.obs = Some(o),
            AnyMessage::PerturbationInfo(o) => rec.perturbation = Some(o),
            AnyMessage::Action(o) => rec.action = Some(o),
            AnyMessage::StepFeedback(o) => rec.feedback = Some(o),
            AnyMessage::SearchInfo(o) => rec.search = Some(o),
            _ => {}
        }
    }
    Ok(steps)
}

#[derive(Default)]
struct StepRecord {
    obs: Option<Observation>,
    perturbation: Option<PerturbationInfo>,
    action: Option<Action>,
    feedback: Option<StepFeedback>,
    search: Option<SearchInfo>,
}

/// The episode of the consecutive complete steps from 0, its attacker mode and the number of
/// steps without SearchInfo; `None` when step 0 is incomplete; `Err((step, why))` on content
/// that does not fit the environment, or on a step without PerturbationInfo when the
/// Observation topic is `ambiguous` (the topics found).
#[allow(clippy::type_complexity)]
fn build_episode(
    steps: &BTreeMap<u32, StepRecord>,
    env: &EnvSpec,
    obs_dim: usize,
    space: &ActionSpace,
    k: usize,
    ambiguous: Option<&[String]>,
) -> Result<Option<(Episode, String, usize)>, (u32, String)> {
    let mut ep = Episode::default();
    let mut clean = Vec::new();
    let mut any_clean = false;
    let mut modes = BTreeSet::new();
    let mut missing = 0;
    for step in 0u32.. {
        let Some(rec) = steps.get(&step) else { break };
        let (Some(action), Some(fb)) = (&rec.action, &rec.feedback) else {
            break;
        };
        let Some((seen, clean_here)) = observed(step, rec, env, ambiguous, &mut modes)? else {
            break;
        };
        any_clean |= rec.perturbation.is_some();
        check_vec(step, "observation", seen, obs_dim)?;
        check_vec(step, "clean observation", clean_here, obs_dim)?;
        ep.obs.extend(seen.iter().map(|&x| x as f32));
        clean.extend(clean_here.iter().map(|&x| x as f32));
        push_action(step, &mut ep, action, space)?;
        if !fb.reward.is_finite() {
            return Err((step, format!("reward is not finite ({})", fb.reward)));
        }
        ep.rewards.push(fb.reward as f32);
        if !push_search(step, &mut ep, rec.search.as_ref(), space, k)? {
            missing += 1;
        }
        if fb.terminated || fb.truncated {
            ep.terminated = fb.terminated;
            break;
        }
    }
    if ep.is_empty() {
        return Ok(None);
    }
    if any_clean {
        ep.clean_obs = Some(clean);
    }
    let mode = if modes.is_empty() {
        "none".to_string()
    } else {
        modes.into_iter().collect::<Vec<_>>().join(",")
    };
    Ok(Some((ep, mode, missing)))
}

/// The observation the agent saw and the clean one.
type SeenAndClean<'a> = (&'a [f64], &'a [f64]);

/// The observation the agent saw at `step` and the clean one (the same without a
/// PerturbationInfo); `None` at the end of the usable steps. Collects attacker modes.
fn observed<'a>(
    step: u32,
    rec: &'a StepRecord,
    env: &EnvSpec,
    ambiguous: Option<&[String]>,
    modes: &mut BTreeSet<String>,
) -> Result<Option<SeenAndClean<'a>>, (u32, String)> {
    match (&rec.perturbation, &rec.obs) {
        (Some(p), _) => {
            modes.insert(p.mode.clone());
            Ok(Some((&p.perturbed, &p.clean)))
        }
        (None, Some(o)) => {
            if !o.header.frame_id.is_empty() && o.header.frame_id != env.gym_id() {
                return Err((
                    step,
                    format!(
                        "recorded on {:?}, the run trains {}",
                        o.header.frame_id,
                        env.gym_id()
                    ),
                ));
            }
            Ok(Some((&o.data, &o.data)))
        }
        (None, None) => match ambiguous {
            Some(found) => Err((
                step,
                format!(
                    "no PerturbationInfo, and several Observation topics {found:?}: \
                     name the agent's with --obs-topic"
                ),
            )),
            None => Ok(None),
        },
    }
}

/// Appends the played action (continuous part in the space's [−1, 1], discrete indices).
fn push_action(
    step: u32,
    ep: &mut Episode,
    action: &Action,
    space: &ActionSpace,
) -> Result<(), (u32, String)> {
    let (dc, dd) = (space.continuous_dim(), space.discrete_dim());
    check_vec(step, "action.continuous", &action.continuous, dc)?;
    if action.discrete.len() != dd {
        return Err((
            step,
            format!(
                "action.discrete has {} entries, expected {dd}",
                action.discrete.len()
            ),
        ));
    }
    ep.act_c.extend(
        action
            .continuous
            .iter()
            .enumerate()
            .map(|(d, &x)| space.from_env(d, x as f32)),
    );
    for (d, &a) in action.discrete.iter().enumerate() {
        ep.act_d.push(discrete_index(step, d, a, space)?);
    }
    Ok(())
}

/// Appends the step's search targets (root value, K sampled children, visit policy), padded to
/// `k`; without a usable SearchInfo the played action as the only child until Reanalyse
/// replaces it. Returns whether the step had a usable SearchInfo.
fn push_search(
    step: u32,
    ep: &mut Episode,
    search: Option<&SearchInfo>,
    space: &ActionSpace,
    k: usize,
) -> Result<bool, (u32, String)> {
    let (dc, dd) = (space.continuous_dim(), space.discrete_dim());
    let Some(s) = search
        .filter(|s| s.num_sampled as usize <= k && s.visit_policy.len() == s.num_sampled as usize)
    else {
        ep.root_values.push(0.0);
        let start = ep.act_c.len() - dc;
        let played_c = ep.act_c[start..].to_vec();
        ep.child_c.extend_from_slice(&played_c);
        ep.child_c.resize(ep.child_c.len() + (k - 1) * dc, 0.0);
        let start = ep.act_d.len() - dd;
        let played_d = ep.act_d[start..].to_vec();
        ep.child_d.extend_from_slice(&played_d);
        ep.child_d.resize(ep.child_d.len() + (k - 1) * dd, 0);
        ep.child_policy.push(1.0);
        ep.child_policy.resize(ep.child_policy.len() + (k - 1), 0.0);
        return Ok(false);
    };
    let m = s.num_sampled as usize;
    check_vec(
        step,
        "search_info.sampled_continuous",
        &s.sampled_continuous,
        m * dc,
    )?;
    if s.sampled_discrete.len() != m * dd {
        return Err((
            step,
            "search_info.sampled_discrete has the wrong length".into(),
        ));
    }
    ep.root_values.push(s.root_value);
    for i in 0..m {
        for d in 0..dc {
            ep.child_c
                .push(space.from_env(d, s.sampled_continuous[i * dc + d] as f32));
        }
    }
    ep.child_c.resize(ep.child_c.len() + (k - m) * dc, 0.0);
    for (j, &a) in s.sampled_discrete.iter().enumerate() {
        ep.child_d
            .push(discrete_index(step, j % dd.max(1), a, space)?);
    }
    ep.child_d.resize(ep.child_d.len() + (k - m) * dd, 0);
    ep.child_policy.extend_from_slice(&s.visit_policy);
    ep.child_policy.resize(ep.child_policy.len() + (k - m), 0.0);
    Ok(true)
}

fn check_vec(step: u32, what: &str, v: &[f64], expected: usize) -> Result<(), (u32, String)> {
    if v.len() != expected {
        return Err((
            step,
            format!("{what} has {} entries, expected {expected}", v.len()),
        ));
    }
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err((step, format!("{what}[{i}] is not finite ({x})")));
    }
    Ok(())
}

fn discrete_index(step: u32, d: usize, a: i64, space: &ActionSpace) -> Result<u32, (u32, String)> {
    let n = space.discrete.get(d).copied().unwrap_or(0);
    match u32::try_from(a) {
        Ok(i) if (i as usize) < n => Ok(i),
        _ => Err((
            step,
            format!("discrete action {a} outside 0..{n} (dimension {d})"),
        )),
    }
}

/// Where the observations the agent acted on are, for steps without PerturbationInfo.
enum ObsTopic {
    /// On this topic ("" when the bag has no Observation topic).
    Named(String),
    /// On one of these (several, none `/rz/observation`, no `--obs-topic`): only steps with
    /// PerturbationInfo are usable.
    Ambiguous(Vec<String>),
}

impl ObsTopic {
    fn is(&self, topic: &str) -> bool {
        matches!(self, Self::Named(t) if t == topic)
    }
}

/// The topic of the observations the agent acted on, used when no PerturbationInfo says it.
fn pick_obs_topic(
    reader: &BagReader,
    wanted: Option<&str>,
    path: &Path,
) -> Result<ObsTopic, TrainError> {
    let obs_topics: Vec<String> = reader
        .topics()
        .into_iter()
        .filter(|t| t.type_name.ends_with("/Observation"))
        .map(|t| t.topic)
        .collect();
    if let Some(w) = wanted {
        return if obs_topics.iter().any(|t| t == w) {
            Ok(ObsTopic::Named(w.to_string()))
        } else {
            Err(bad(
                path,
                format!("no Observation topic {w:?} (found {obs_topics:?})"),
            ))
        };
    }
    if obs_topics.len() <= 1 {
        return Ok(ObsTopic::Named(
            obs_topics.into_iter().next().unwrap_or_default(),
        ));
    }
    if obs_topics.iter().any(|t| t == topics::OBSERVATION) {
        return Ok(ObsTopic::Named(topics::OBSERVATION.to_string()));
    }
    Ok(ObsTopic::Ambiguous(obs_topics))
}

fn bad(path: &Path, message: String) -> TrainError {
    TrainError::Bag {
        path: path.to_path_buf(),
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rz_bags::{BagWriter, WriterOptions};
    use rz_msgs::{Header, Time};

    /// A drill-shaped bag: clean and perturbed Observation topics under a namespace, one
    /// 3-step CartPole episode; `perturbation` says which steps have a PerturbationInfo.
    fn drill_bag(name: &str, perturbation: &[bool; 3]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rz_bagdata_{}_{name}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("drill.mcap");
        let mut w = BagWriter::create(&path, &WriterOptions::default()).expect("bag");
        let header = Header {
            stamp: Time::default(),
            frame_id: "CartPole-v1".into(),
        };
        for step in 0u32..3 {
            let t = 1_000_000 * u64::from(step + 1);
            let clean = vec![0.01 * f64::from(step); 4];
            let seen: Vec<f64> = clean.iter().map(|x| x + 0.05).collect();
            let obs = |data: &[f64]| Observation {
                header: header.clone(),
                episode: 0,
                step,
                data: data.to_vec(),
            };
            w.write("/d/observation", &obs(&clean).into(), t)
                .expect("write");
            if perturbation[step as usize] {
                let p = PerturbationInfo {
                    header: header.clone(),
                    observation_stamp: Time::default(),
                    episode: 0,
                    step,
                    mode: "uniform".into(),
                    eps: 0.1,
                    eps_unit: "raw".into(),
                    clean: clean.clone(),
                    perturbed: seen.clone(),
                    linf: 0.05,
                };
                w.write("/d/perturbation_info", &p.into(), t + 1)
                    .expect("write");
            }
            w.write("/d/perturbed_observation", &obs(&seen).into(), t + 2)
                .expect("write");
            let a = Action {
                header: header.clone(),
                observation_stamp: Time::default(),
                episode: 0,
                step,
                continuous: vec![],
                discrete: vec![1],
                source: Action::SOURCE_SEARCH,
                latency_ms: 1.0,
            };
            w.write("/d/action", &a.into(), t + 3).expect("write");
            let fb = StepFeedback {
                header: header.clone(),
                episode: 0,
                step,
                reward: 1.0,
                terminated: step == 2,
                truncated: false,
                episode_return: f64::from(step + 1),
            };
            w.write("/d/step_feedback", &fb.into(), t + 4)
                .expect("write");
        }
        w.finish().expect("finish");
        path
    }

    fn cart() -> EnvSpec {
        EnvSpec::Native(rz_core::env::EnvKind::Cartpole)
    }

    fn cart_spec() -> NetSpec {
        let cfg = rz_core::config::TrainConfig::for_env(rz_core::env::EnvKind::Cartpole, 0, 1);
        rz_core::train::net_spec(&cfg).expect("native")
    }

    #[test]
    fn drill_bag_with_two_observation_topics() {
        let full = drill_bag("full", &[true, true, true]);
        let data = load(&[full], &cart(), &cart_spec(), 2, 0.99, None).expect("load");
        assert_eq!((data.report.episodes, data.report.steps), (1, 3));
        assert_eq!(data.report.modes.get("uniform"), Some(&1));
        let ep = &data.random_case[0];
        assert!(ep.terminated);
        assert!(
            (ep.obs[0] - 0.05).abs() < 1e-6,
            "the perturbed vector is what was seen"
        );

        let gap = drill_bag("gap", &[true, false, true]);
        let err = load(
            std::slice::from_ref(&gap),
            &cart(),
            &cart_spec(),
            2,
            0.99,
            None,
        )
        .expect_err("ambiguous");
        assert!(err.to_string().contains("--obs-topic"), "{err}");
        let named = load(
            &[gap],
            &cart(),
            &cart_spec(),
            2,
            0.99,
            Some("/d/perturbed_observation"),
        )
        .expect("named topic");
        assert_eq!(named.report.steps, 3);
    }

    #[test]
    fn a_bag_cut_before_its_episode_record_still_loads_the_episode() {
        let full = drill_bag("cut", &[true, true, true]);
        let bytes = std::fs::read(&full).expect("read bag");
        // The episode's metadata record: opcode 0x0c, u64 length, then the name as a u32
        // length and its bytes (its first occurrence; the summary's index repeats the name).
        let name = [&10u32.to_le_bytes()[..], b"rz_episode"].concat();
        let at = bytes
            .windows(name.len())
            .position(|w| w == name)
            .expect("an episode record")
            - 9;
        assert_eq!(bytes[at], 0x0c, "a metadata record starts there");
        // The writer closes the chunk with the episode's last message before the record.
        let cut = full.with_file_name("cut.mcap");
        std::fs::write(&cut, &bytes[..at]).expect("write cut bag");
        let data = load(&[cut], &cart(), &cart_spec(), 2, 0.99, None).expect("load");
        assert_eq!((data.report.episodes, data.report.steps), (1, 3));
        assert_eq!(data.report.recovered_files.len(), 1);
        assert_eq!(data.report.recovered_episodes, 1);
        assert_eq!(data.report.incomplete, 0);
        assert!(data.random_case[0].terminated);
    }
}
