//! The attacker node: clean observations in, perturbed observations out (same header,
//! episode and step, so the simulator's lockstep matching still works), and one
//! PerturbationInfo per observation. The perturbation is clamped to ±ε per component in f64
//! (±ε·σ_d in std units), so `linf <= eps` holds exactly for every published record, `linf`
//! measured in the record's `eps_unit`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use futures::StreamExt;
use serde::{Deserialize, Serialize};

use ros2_client::Publisher;
use rz_core::perturb::{Attacker, EpsUnit, Epsilon, StdScale, StdUnits, noise_attacker};
use rz_core::rng::{CoreRng, stream as rng_stream};
use rz_msgs::{Header, Observation, PerturbationInfo};

use crate::error::NodeError;
use crate::names::TopicName;
use crate::ros::{NodeIdentity, parse_reliability, qos, shutdown_signal, within};
use crate::schedule::Schedule;
use crate::stats::RateLimitedLog;

/// The attacker's parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AttackerParams {
    /// The simulator's clean observations.
    pub input_topic: String,
    /// What the agent subscribes to.
    pub output_topic: String,
    /// PerturbationInfo records.
    pub info_topic: String,
    /// none | uniform | gaussian | ppo:DIR | ddpg:DIR (a trained adversary folder).
    pub mode: String,
    /// l_inf budget, in `eps_unit`.
    pub eps: f64,
    /// raw (observation units) | std (standard deviations of the agent's frozen normaliser,
    /// per dimension; needs `victim`).
    pub eps_unit: String,
    /// The agent's run folder whose normaliser (`checkpoint/obs_norm.json`) measures a std ε.
    pub victim: String,
    /// Drill schedule, CLI form (overrides mode/eps when set).
    pub schedule: String,
    /// Drill schedule, a YAML file (list of segments).
    pub schedule_file: String,
    /// Noise RNG seed.
    pub seed: u64,
    /// reliable | best_effort.
    pub qos: String,
    /// How long to wait for the agent's subscription before subscribing to the simulator.
    pub wait_for_subscriber_s: f64,
}

impl Default for AttackerParams {
    fn default() -> Self {
        Self {
            input_topic: "observation".into(),
            output_topic: "perturbed_observation".into(),
            info_topic: "perturbation_info".into(),
            mode: "none".into(),
            eps: 0.0,
            eps_unit: "raw".into(),
            victim: String::new(),
            schedule: String::new(),
            schedule_file: String::new(),
            seed: 0,
            qos: "reliable".into(),
            wait_for_subscriber_s: 20.0,
        }
    }
}

impl AttackerParams {
    /// The effective schedule.
    pub fn schedule(&self) -> Result<Schedule, NodeError> {
        if !self.schedule_file.is_empty() {
            let text =
                std::fs::read_to_string(&self.schedule_file).map_err(|source| NodeError::Io {
                    path: self.schedule_file.clone(),
                    source,
                })?;
            return Schedule::from_yaml(&text);
        }
        if !self.schedule.is_empty() {
            return Schedule::parse(&self.schedule);
        }
        Schedule::constant(&self.mode, self.eps)
    }

    /// The scale a std ε is measured with (the victim's frozen normaliser); `None` in raw units.
    pub fn std_scale(&self) -> Result<Option<StdScale>, NodeError> {
        let unit = EpsUnit::parse(&self.eps_unit)?;
        if unit == EpsUnit::Raw {
            return Ok(None);
        }
        if self.victim.is_empty() {
            return Err(NodeError::Param(
                "eps_unit:=std needs victim:=RUN (the agent whose normaliser measures eps)".into(),
            ));
        }
        let norm = rz_store::checkpoint::load_run_obs_norm(Path::new(&self.victim))
            .map_err(|e| NodeError::Checkpoint(e.to_string()))?
            .ok_or_else(|| {
                NodeError::Param(format!(
                    "eps_unit:=std: {} does not normalise its observations, so std units are undefined",
                    self.victim
                ))
            })?;
        Ok(Some(norm.std_scale()))
    }
}

/// Builds the attacker of one mode; with `scale` (std units) it works on z = (o − μ)/σ.
pub fn make_attacker(
    mode: &str,
    eps: f64,
    scale: Option<&StdScale>,
) -> Result<Box<dyn Attacker>, NodeError> {
    let e = Epsilon::new(eps)?;
    let unit = if scale.is_some() {
        EpsUnit::Std
    } else {
        EpsUnit::Raw
    };
    let attacker = if let Some((algo, dir)) = mode.split_once(':') {
        if algo != "ppo" && algo != "ddpg" {
            return Err(NodeError::Param(format!(
                "mode {mode:?}: expected ppo:DIR or ddpg:DIR"
            )));
        }
        load_learned(algo, dir, e, unit)?
    } else {
        let m = if mode == "clean" { "none" } else { mode };
        noise_attacker(m, e)?
    };
    Ok(match scale {
        Some(s) => Box::new(StdUnits::new(attacker, s.clone())),
        None => attacker,
    })
}

/// Loads a trained adversary folder (`adversary.json` + `actor.bpk`, written by
/// `rz_train adversary`; the format is [`rz_store::adversary`]) as an attacker playing with
/// budget `eps`.
fn load_learned(
    algo: &str,
    dir: &str,
    eps: Epsilon,
    unit: EpsUnit,
) -> Result<Box<dyn Attacker>, NodeError> {
    let path = Path::new(dir);
    let meta_path = path.join("adversary.json");
    let text = std::fs::read_to_string(&meta_path).map_err(|source| NodeError::Io {
        path: meta_path.display().to_string(),
        source,
    })?;
    let meta: rz_store::adversary::AdversaryMeta = serde_json::from_str(&text)
        .map_err(|e| NodeError::Checkpoint(format!("{}: {e}", meta_path.display())))?;
    if meta.algo.name() != algo {
        return Err(NodeError::Param(format!(
            "{dir} holds a {} adversary, not {algo}",
            meta.algo.name()
        )));
    }
    if meta.eps_unit != unit {
        return Err(NodeError::Param(format!(
            "{dir} was trained with eps in {} units; this attacker perturbs in {} (eps_unit)",
            meta.eps_unit.name(),
            unit.name()
        )));
    }
    let (_, attacker) = rz_store::adversary::load(path, &meta.env, meta.obs_dim, eps)
        .map_err(|e| NodeError::Checkpoint(e.to_string()))?;
    Ok(Box::new(attacker))
}

/// Perturbs `clean` with `attacker`, clamping each component's change to ±ε, or ±ε·σ_d with
/// the std-unit `scale` (non-finite components pass through unchanged). Returns the perturbed
/// vector and its l_inf distance in the same units (max_d |Δ_d|/σ_d in std units).
pub fn perturb(
    attacker: &mut dyn Attacker,
    clean: &[f64],
    scale: Option<&StdScale>,
    rng: &mut CoreRng,
) -> (Vec<f64>, f64) {
    let eps = attacker.eps().get();
    let c32: Vec<f32> = clean.iter().map(|&x| x as f32).collect();
    let mut o32 = vec![0.0f32; c32.len()];
    attacker.perturb(&c32, &mut o32, rng);
    let mut linf = 0.0f64;
    let out = clean
        .iter()
        .zip(c32.iter().zip(&o32))
        .enumerate()
        .map(|(i, (&c, (&a, &b)))| {
            let d = f64::from(b) - f64::from(a);
            if !c.is_finite() || !d.is_finite() {
                return c;
            }
            let sigma = scale.map_or(1.0, |s| f64::from(s.std[i % s.std.len()]));
            let d = d.clamp(-eps * sigma, eps * sigma);
            let p = c + d;
            linf = linf.max((p - c).abs() / sigma);
            p
        })
        .collect();
    (out, linf)
}

/// Per-episode record for the summary.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EpisodeRecord {
    /// Observations seen in the episode.
    pub steps: u64,
    /// Of which perturbed (mode other than none, ε > 0).
    pub attacked_steps: u64,
    /// Modes used (`mode@eps`).
    pub modes: Vec<String>,
}

/// The exit summary.
#[derive(Clone, Debug, Default, Serialize)]
pub struct AttackerStats {
    /// Observations forwarded.
    pub observations: u64,
    /// Largest l_inf published.
    pub max_linf: f64,
    /// Records whose l_inf exceeded their ε (must stay 0).
    pub eps_violations: u64,
    /// Per episode.
    pub episodes: BTreeMap<u64, EpisodeRecord>,
    /// Publish errors.
    pub publish_errors: u64,
}

/// The schedule's attackers and what they carry from one observation to the next.
struct Perturber {
    schedule: Schedule,
    /// One per schedule segment, in segment order.
    attackers: Vec<Box<dyn Attacker>>,
    /// The std-unit scale; `None` in raw units.
    scale: Option<StdScale>,
    unit: EpsUnit,
    rng: CoreRng,
    /// When the first observation arrived (the schedule's time zero).
    t0: Option<Instant>,
    /// The episode of the last observation.
    episode: Option<u64>,
}

/// One observation's perturbation.
struct Perturbed {
    data: Vec<f64>,
    /// l_inf distance to the clean observation, in the perturber's unit.
    linf: f64,
    /// The attacker's name (`none` outside every segment).
    mode: String,
    eps: f64,
}

impl Perturber {
    /// The schedule, the scale and one attacker per segment, from the parameters.
    fn new(p: &AttackerParams) -> Result<Self, NodeError> {
        let schedule = p.schedule()?;
        let scale = p.std_scale()?;
        // std_scale() parsed eps_unit: a scale is exactly the std unit.
        let unit = if scale.is_some() {
            EpsUnit::Std
        } else {
            EpsUnit::Raw
        };
        let mut attackers = Vec::new();
        for s in schedule.segments() {
            attackers.push(make_attacker(&s.mode, s.eps, scale.as_ref())?);
        }
        Ok(Self {
            schedule,
            attackers,
            scale,
            unit,
            rng: rng_stream(p.seed, 200, 0),
            t0: None,
            episode: None,
        })
    }

    /// Perturbs `clean` with the attacker of the segment active now (attackers reset at each
    /// new episode); outside every segment it passes through unchanged.
    fn apply(&mut self, clean: &Observation) -> Perturbed {
        let start = *self.t0.get_or_insert_with(Instant::now);
        let t = start.elapsed().as_secs_f64();
        let seg = self.schedule.active(t);
        if self.episode != Some(clean.episode) {
            self.episode = Some(clean.episode);
            for a in &mut self.attackers {
                a.reset();
            }
        }
        match seg {
            Some(i) => {
                let a = &mut self.attackers[i];
                let (data, linf) =
                    perturb(a.as_mut(), &clean.data, self.scale.as_ref(), &mut self.rng);
                Perturbed {
                    data,
                    linf,
                    mode: a.name().to_string(),
                    eps: a.eps().get(),
                }
            }
            None => Perturbed {
                data: clean.data.clone(),
                linf: 0.0,
                mode: "none".to_string(),
                eps: 0.0,
            },
        }
    }
}

impl AttackerStats {
    /// Counts one forwarded observation of `episode`, perturbed as `p`.
    fn count(&mut self, episode: u64, p: &Perturbed) {
        self.observations += 1;
        self.max_linf = self.max_linf.max(p.linf);
        if p.linf > p.eps {
            self.eps_violations += 1;
        }
        let rec = self.episodes.entry(episode).or_default();
        rec.steps += 1;
        if p.mode != "none" && p.eps > 0.0 {
            rec.attacked_steps += 1;
            let tag = format!("{}@{}", p.mode, p.eps);
            if !rec.modes.contains(&tag) {
                rec.modes.push(tag);
            }
        }
    }
}

/// The PerturbationInfo record of `clean` perturbed as `p`, measured in `unit`.
fn perturbation_info(clean: Observation, p: Perturbed, unit: EpsUnit) -> PerturbationInfo {
    PerturbationInfo {
        header: Header {
            stamp: crate::now_stamp(),
            frame_id: clean.header.frame_id.clone(),
        },
        observation_stamp: clean.header.stamp,
        episode: clean.episode,
        step: clean.step,
        mode: p.mode,
        eps: p.eps,
        eps_unit: unit.name().into(),
        clean: clean.data,
        perturbed: p.data,
        linf: p.linf,
    }
}

/// Topic names resolved from the parameters.
struct Topics {
    input: TopicName,
    output: TopicName,
    info: TopicName,
}

impl Topics {
    /// The three topics of `p` as `id` names them (remappings applied).
    fn resolve(p: &AttackerParams, id: &NodeIdentity) -> Result<Self, NodeError> {
        Ok(Self {
            input: id.topic(&p.input_topic)?,
            output: id.topic(&p.output_topic)?,
            info: id.topic(&p.info_topic)?,
        })
    }
}

/// The receive loop's state: the perturber, the publishers and the counters.
struct Forwarder {
    perturber: Perturber,
    out_pub: Publisher<Observation>,
    info_pub: Publisher<PerturbationInfo>,
    stats: AttackerStats,
    log: RateLimitedLog,
}

impl Forwarder {
    /// Perturbs one clean observation, publishes it and its PerturbationInfo, and counts it.
    fn forward(&mut self, clean: Observation) {
        let p = self.perturber.apply(&clean);
        let out = Observation {
            data: p.data.clone(),
            ..clean.clone()
        };
        if self.out_pub.publish(out).is_err() {
            self.stats.publish_errors += 1;
            self.log
                .warn("publish_error", "perturbed observation not published");
        }
        self.stats.count(clean.episode, &p);
        let info = perturbation_info(clean, p, self.perturber.unit);
        if self.info_pub.publish(info).is_err() {
            self.stats.publish_errors += 1;
        }
    }
}

/// Runs until Ctrl-C/SIGTERM.
pub async fn run(p: AttackerParams, id: &NodeIdentity) -> Result<AttackerStats, NodeError> {
    let perturber = Perturber::new(&p)?;
    let reliable = parse_reliability(&p.qos)?;
    let t = Topics::resolve(&p, id)?;
    let mut ros = id.start()?;
    let mut fwd = Forwarder {
        out_pub: ros.publisher::<Observation>(&t.output, qos(reliable, 10))?,
        info_pub: ros.publisher::<PerturbationInfo>(&t.info, qos(reliable, 100))?,
        perturber,
        stats: AttackerStats::default(),
        log: RateLimitedLog::new(Duration::from_secs(5)),
    };
    eprintln!(
        "[INFO] rz_attacker: {} -> {}, schedule {:?} (domain {})",
        t.input,
        t.output,
        fwd.perturber.schedule.segments(),
        id.domain_id
    );
    if !within(
        p.wait_for_subscriber_s,
        fwd.out_pub.wait_for_subscription(&ros.node),
    )
    .await
    {
        eprintln!(
            "[WARN] no subscriber on {} after {} s; going on",
            t.output, p.wait_for_subscriber_s
        );
    }
    let sub = ros.subscription::<Observation>(&t.input, qos(reliable, 10))?;
    let mut stream = Box::pin(sub.async_stream());
    let stop = shutdown_signal();
    tokio::pin!(stop);
    loop {
        let msg = tokio::select! {
            _ = &mut stop => break,
            m = stream.next() => m,
        };
        match msg {
            None => break,
            Some(Err(e)) => fwd.log.warn("receive_error", &format!("{e:?}")),
            Some(Ok((clean, _))) => fwd.forward(clean),
        }
    }
    drop(stream);
    drop(sub);
    ros.shutdown().await;
    Ok(fwd.stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturbation_stays_in_the_ball() {
        let mut rng = rng_stream(1, 2, 3);
        let clean = vec![0.3, -1e6, 12.5, f64::NAN, 0.0];
        for mode in ["uniform", "gaussian", "none"] {
            let mut a = make_attacker(mode, 0.1, None).expect("mode");
            for _ in 0..200 {
                let (p, linf) = perturb(a.as_mut(), &clean, None, &mut rng);
                assert!(linf <= 0.1, "{mode}: {linf}");
                for (x, c) in p.iter().zip(&clean) {
                    if c.is_finite() {
                        assert!((x - c).abs() <= 0.1);
                    } else {
                        assert!(x.is_nan());
                    }
                }
            }
        }
    }

    /// In std units each component moves by at most ε·σ_d, the wide one further than ε, and
    /// the reported l_inf is in σ units (≤ ε); a std ε without a victim is a parameter error.
    #[test]
    fn std_units_scale_the_clamp_per_dimension() {
        let mut rng = rng_stream(4, 2, 3);
        let std = [0.01f32, 1.0, 50.0];
        let scale = StdScale::new(vec![0.0, 1.0, -3.0], std.to_vec()).expect("scale");
        let clean = vec![0.3, -1.0, 12.5];
        let mut a = make_attacker("uniform", 0.1, Some(&scale)).expect("mode");
        let mut widest = 0.0f64;
        for _ in 0..500 {
            let (p, linf) = perturb(a.as_mut(), &clean, Some(&scale), &mut rng);
            assert!(linf <= 0.1 + 1e-9, "{linf}");
            for d in 0..3 {
                assert!((p[d] - clean[d]).abs() <= 0.1 * f64::from(std[d]) * (1.0 + 1e-6));
            }
            widest = widest.max((p[2] - clean[2]).abs());
        }
        assert!(widest > 1.0, "{widest}");
        let p = AttackerParams {
            eps_unit: "std".into(),
            ..AttackerParams::default()
        };
        assert!(p.std_scale().is_err());
        let p = AttackerParams {
            eps_unit: "furlongs".into(),
            ..AttackerParams::default()
        };
        assert!(p.std_scale().is_err());
    }

    #[test]
    fn modes() {
        assert!(make_attacker("clean", 0.0, None).is_ok());
        assert!(make_attacker("ppo:/nonexistent", 0.1, None).is_err());
        assert!(make_attacker("sac:/x", 0.1, None).is_err());
        assert!(make_attacker("laser", 0.1, None).is_err());
        assert!(make_attacker("uniform", -0.1, None).is_err());
        let p = AttackerParams {
            schedule: "clean:0-1,uniform@0.1:1-2".into(),
            ..AttackerParams::default()
        };
        assert_eq!(p.schedule().expect("ok").segments().len(), 2);
        let c = AttackerParams::default().schedule().expect("ok");
        assert_eq!(c.active(1e9), Some(0));
    }
}
