//! The observation gate: which received observations the agent may search on.
//!
//! An observation is checked in this order: its publisher (the policy on the observation
//! topic), its length, finiteness (also after the cast to f32), the observation envelope, its
//! order within its own publisher's stream, and its age. State is kept **per publisher**
//! (DDS writer GUID), so nothing one writer sends can make another writer's observations "out
//! of order" — the lock-out where a single message with a large episode number from any
//! participant made every later legitimate observation a fallback.
//!
//! Order within one writer is by (episode, step), with the stamp breaking ties (an equal key
//! with the same or a newer stamp is a repeat, e.g. the simulator's watchdog republishing). A
//! writer whose counters go back is either late (rejected) or has started a new run:
//! - counters back to step 0 with a newer stamp: a new run (a restarted simulator behind a
//!   long-lived attacker, or a reset), followed at once;
//! - otherwise `resync_after` consecutive regressed observations that are in order among
//!   themselves are followed as a new run too, so no writer can lock itself out for longer.
//!
//! Sequence-number gaps per writer are counted as lost observations (keep-last queue overflow
//! or network loss), so a burst that drops most messages is visible in the diagnostics.

use std::collections::HashMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use rz_msgs::Observation;

/// A DDS writer's GUID (the first 16 bytes of the ROS GID).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct WriterId(pub [u8; 16]);

impl WriterId {
    /// From a ROS GID's bytes (longer GIDs keep their first 16 bytes, shorter are zero-padded).
    pub fn from_gid_bytes(b: &[u8]) -> Self {
        let mut id = [0u8; 16];
        let n = b.len().min(16);
        id[..n].copy_from_slice(&b[..n]);
        Self(id)
    }

    /// Lower-case hex, 32 characters.
    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

impl fmt::Display for WriterId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.hex())
    }
}

/// Who sent an observation: its writer and the writer's sequence number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Arrival {
    /// The DDS writer.
    pub writer: WriterId,
    /// The writer's sequence number (1, 2, ... per writer in DDS).
    pub sequence: i64,
}

/// What to do with an observation outside the envelope (`out_of_envelope` parameter).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EnvelopeMode {
    /// Answer with the fallback and count it as rejected.
    #[default]
    Reject,
    /// Search it, but count it and warn.
    Flag,
    /// No envelope check.
    Ignore,
}

/// Which writers may publish observations (`publishers` parameter).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PublisherPolicy {
    /// Any writer (a warning when several are active at once).
    #[default]
    Any,
    /// The first writer seen; another one may take over only after the current one has been
    /// silent for the handover time.
    First,
    /// Writers whose GUID hex starts with one of `allowed_publishers`.
    AllowList,
}

/// What an unexpected publisher gets (`on_unexpected` parameter).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OnUnexpected {
    /// An alarm (error log, diagnostics counter) but its observations are still searched.
    #[default]
    Alarm,
    /// The alarm, and its observations are rejected (answered with the fallback).
    Refuse,
}

/// The range observations may take: per-dimension `[low, high]` (either may be empty) and a
/// bound on every |component| (0 disables it).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Envelope {
    /// Per-dimension lower bounds (empty: none).
    pub low: Vec<f64>,
    /// Per-dimension upper bounds (empty: none).
    pub high: Vec<f64>,
    /// Bound on |x| for every component (0: none).
    pub abs_limit: f64,
}

impl Envelope {
    /// Whether `x` lies inside.
    pub fn contains(&self, x: &[f64]) -> bool {
        let lim = self.abs_limit;
        x.iter().enumerate().all(|(d, &v)| {
            (lim <= 0.0 || v.abs() <= lim)
                && self.low.get(d).is_none_or(|&l| v >= l)
                && self.high.get(d).is_none_or(|&h| v <= h)
        })
    }
}

/// The gate's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct GateConfig {
    /// The network's observation width.
    pub obs_dim: usize,
    /// Reject observations older than this by the wall clock (`None`: no age check).
    pub max_age_ns: Option<u64>,
    /// The observation envelope.
    pub envelope: Envelope,
    /// What happens outside it.
    pub envelope_mode: EnvelopeMode,
    /// Publisher policy.
    pub publishers: PublisherPolicy,
    /// GUID hex prefixes for [`PublisherPolicy::AllowList`] (lower case).
    pub allowed: Vec<String>,
    /// Alarm or refuse.
    pub on_unexpected: OnUnexpected,
    /// Consecutive in-order regressed observations after which a writer's new run is followed.
    pub resync_after: u32,
    /// Writers tracked at most (the least recently seen is forgotten beyond this).
    pub max_writers: usize,
    /// Under [`PublisherPolicy::First`]: silence after which another writer may take over.
    pub handover_ns: u64,
}

impl GateConfig {
    /// Defaults for an `obs_dim`-wide network: no age check, |x| ≤ 1e6 or reject, any
    /// publisher, resync after 3, 64 writers, 5 s handover.
    pub fn new(obs_dim: usize) -> Self {
        Self {
            obs_dim,
            max_age_ns: None,
            envelope: Envelope {
                abs_limit: 1e6,
                ..Envelope::default()
            },
            envelope_mode: EnvelopeMode::Reject,
            publishers: PublisherPolicy::Any,
            allowed: Vec::new(),
            on_unexpected: OnUnexpected::Alarm,
            resync_after: 3,
            max_writers: 64,
            handover_ns: 5_000_000_000,
        }
    }
}

/// Why an observation was not searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Reject {
    /// A NaN or ±Inf component (also after the cast to f32).
    NonFinite,
    /// Not the network's observation width.
    WrongLength,
    /// Older (episode, step, stamp) than one already answered from the same writer.
    OutOfOrder,
    /// Older than `max_obs_age_ms`.
    Stale,
    /// Outside the observation envelope (with `out_of_envelope:=reject`).
    OutOfEnvelope,
    /// From a writer the publisher policy does not expect (with `on_unexpected:=refuse`).
    UnexpectedPublisher,
}

impl Reject {
    /// A short name for logs and counters.
    pub fn name(self) -> &'static str {
        match self {
            Self::NonFinite => "non_finite",
            Self::WrongLength => "wrong_length",
            Self::OutOfOrder => "out_of_order",
            Self::Stale => "stale",
            Self::OutOfEnvelope => "out_of_envelope",
            Self::UnexpectedPublisher => "unexpected_publisher",
        }
    }
}

/// What happened besides the verdict (for logs and counters).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Events {
    /// The writer was seen for the first time.
    pub new_writer: bool,
    /// ... and the publisher policy does not expect it.
    pub unexpected_writer: bool,
    /// The writer's counters restarted and the gate followed (a new run).
    pub new_run: bool,
    /// Outside the envelope but searched (`out_of_envelope:=flag`).
    pub flagged: bool,
    /// Observations of this writer lost before this one (sequence gap).
    pub lost: u64,
}

/// Counters over the gate's lifetime.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct GateCounters {
    /// Distinct writers seen.
    pub writers_seen: u64,
    /// Writers the publisher policy did not expect.
    pub unexpected_publishers: u64,
    /// New runs followed (counters restarted).
    pub runs_followed: u64,
    /// Observations lost in transit or queue overflow (writers' sequence gaps).
    pub lost_observations: u64,
    /// Observations outside the envelope that were searched anyway (`flag`).
    pub out_of_envelope_flagged: u64,
    /// Writers forgotten because more than `max_writers` were tracked.
    pub writers_forgotten: u64,
}

type Key = (u64, u32, u64);

#[derive(Clone, Debug)]
struct WriterState {
    last: Option<Key>,
    last_sequence: i64,
    last_seen_ns: u64,
    expected: bool,
    /// The last regressed key and how many in-order regressed keys led to it.
    regress: Option<(Key, u32)>,
}

/// Checks observations in arrival order, per writer.
#[derive(Clone, Debug)]
pub struct ObservationGate {
    cfg: GateConfig,
    writers: HashMap<WriterId, WriterState>,
    owner: Option<WriterId>,
    counters: GateCounters,
}

impl ObservationGate {
    /// A gate with `cfg`.
    pub fn new(cfg: GateConfig) -> Self {
        Self {
            cfg,
            writers: HashMap::new(),
            owner: None,
            counters: GateCounters::default(),
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> &GateCounters {
        &self.counters
    }

    /// Writers seen within `window_ns` of `now_ns`.
    pub fn active_writers(&self, now_ns: u64, window_ns: u64) -> usize {
        self.writers
            .values()
            .filter(|w| now_ns.saturating_sub(w.last_seen_ns) <= window_ns)
            .count()
    }

    /// Accepts `obs` from `from` at wall time `now_ns` (returns the f32 vector) or says why
    /// not; `events` reports what else happened either way.
    pub fn check(
        &mut self,
        obs: &Observation,
        from: Arrival,
        now_ns: u64,
        events: &mut Events,
    ) -> Result<Vec<f32>, Reject> {
        *events = Events::default();
        let expected = self.arrive(from, now_ns, events);
        if !expected && self.cfg.on_unexpected == OnUnexpected::Refuse {
            return Err(Reject::UnexpectedPublisher);
        }
        let v = self.values(obs, events)?;
        let stamp = obs.header.stamp.to_nanos().unwrap_or(0);
        let key = (obs.episode, obs.step, stamp);
        let resync_after = self.cfg.resync_after;
        let w = self
            .writers
            .get_mut(&from.writer)
            .ok_or(Reject::OutOfOrder)?;
        let new_run = order(w, key, resync_after)?;
        if let Some(max) = self.cfg.max_age_ns
            && now_ns.saturating_sub(stamp) > max
        {
            return Err(Reject::Stale);
        }
        w.last = Some(key);
        w.regress = None;
        if new_run {
            events.new_run = true;
            self.counters.runs_followed += 1;
        }
        if events.flagged {
            self.counters.out_of_envelope_flagged += 1;
        }
        Ok(v)
    }

    /// Length, finiteness and envelope; the f32 vector.
    fn values(&self, obs: &Observation, events: &mut Events) -> Result<Vec<f32>, Reject> {
        if obs.data.len() != self.cfg.obs_dim {
            return Err(Reject::WrongLength);
        }
        // Values outside f32 range would become ±Inf: they are non-finite too.
        let v: Vec<f32> = obs.data.iter().map(|&x| x as f32).collect();
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Reject::NonFinite);
        }
        if self.cfg.envelope_mode != EnvelopeMode::Ignore && !self.cfg.envelope.contains(&obs.data)
        {
            if self.cfg.envelope_mode == EnvelopeMode::Reject {
                return Err(Reject::OutOfEnvelope);
            }
            events.flagged = true;
        }
        Ok(v)
    }

    /// Writer bookkeeping (new writers, the publisher policy, sequence gaps); whether the
    /// writer is expected.
    fn arrive(&mut self, from: Arrival, now_ns: u64, events: &mut Events) -> bool {
        if !self.writers.contains_key(&from.writer) {
            self.forget_if_full();
            let expected = self.expects(from.writer, now_ns);
            events.new_writer = true;
            events.unexpected_writer = !expected;
            self.counters.writers_seen += 1;
            if !expected {
                self.counters.unexpected_publishers += 1;
            }
            self.writers.insert(
                from.writer,
                WriterState {
                    last: None,
                    last_sequence: from.sequence.saturating_sub(1),
                    last_seen_ns: now_ns,
                    expected,
                    regress: None,
                },
            );
        }
        if self.cfg.publishers == PublisherPolicy::First {
            self.hand_over(from.writer, now_ns);
        }
        let Some(w) = self.writers.get_mut(&from.writer) else {
            return false;
        };
        let gap = from
            .sequence
            .saturating_sub(w.last_sequence)
            .saturating_sub(1);
        if gap > 0 {
            events.lost = u64::try_from(gap).unwrap_or(0);
            self.counters.lost_observations += events.lost;
        }
        w.last_sequence = w.last_sequence.max(from.sequence);
        w.last_seen_ns = now_ns;
        w.expected
    }

    /// Whether a writer seen for the first time is expected.
    fn expects(&self, id: WriterId, now_ns: u64) -> bool {
        match self.cfg.publishers {
            PublisherPolicy::Any => true,
            PublisherPolicy::AllowList => {
                let hex = id.hex();
                self.cfg.allowed.iter().any(|p| hex.starts_with(p.as_str()))
            }
            PublisherPolicy::First => match self.owner.and_then(|o| self.writers.get(&o)) {
                None => true,
                Some(o) => now_ns.saturating_sub(o.last_seen_ns) > self.cfg.handover_ns,
            },
        }
    }

    /// Under `first`: the owner is the first writer, or an expected newcomer once the owner
    /// has been silent for the handover time.
    fn hand_over(&mut self, id: WriterId, now_ns: u64) {
        let owner_silent = match self.owner.and_then(|o| self.writers.get(&o)) {
            None => true,
            Some(o) => now_ns.saturating_sub(o.last_seen_ns) > self.cfg.handover_ns,
        };
        if self.owner == Some(id) || !owner_silent {
            return;
        }
        if let Some(old) = self.owner.and_then(|o| self.writers.get_mut(&o)) {
            old.expected = false;
        }
        if let Some(w) = self.writers.get_mut(&id) {
            w.expected = true;
        }
        self.owner = Some(id);
    }

    fn forget_if_full(&mut self) {
        if self.writers.len() < self.cfg.max_writers.max(1) {
            return;
        }
        let oldest = self
            .writers
            .iter()
            .filter(|(id, _)| Some(**id) != self.owner)
            .min_by_key(|(_, w)| w.last_seen_ns)
            .map(|(id, _)| *id);
        if let Some(id) = oldest {
            self.writers.remove(&id);
            self.counters.writers_forgotten += 1;
        }
    }
}

/// The order check within one writer; `Ok(true)` when `key` starts a new run.
fn order(w: &mut WriterState, key: Key, resync_after: u32) -> Result<bool, Reject> {
    let Some(last) = w.last else {
        return Ok(false);
    };
    let (counters, last_counters) = ((key.0, key.1), (last.0, last.1));
    if counters > last_counters || (counters == last_counters && key.2 >= last.2) {
        return Ok(false);
    }
    if counters == last_counters {
        return Err(Reject::OutOfOrder);
    }
    // The counters went back: a restart at step 0 with a newer stamp is followed at once.
    if key.1 == 0 && key.2 > last.2 {
        return Ok(true);
    }
    let streak = match w.regress {
        Some((prev, n)) if key > prev => n + 1,
        _ => 1,
    };
    w.regress = Some((key, streak));
    if streak >= resync_after.max(1) {
        return Ok(true);
    }
    Err(Reject::OutOfOrder)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rz_msgs::Time;

    const MS: u64 = 1_000_000;

    fn obs(ep: u64, step: u32, stamp_ms: u64, data: Vec<f64>) -> Observation {
        let mut o = Observation {
            episode: ep,
            step,
            data,
            ..Default::default()
        };
        o.header.stamp = Time::from_nanos(stamp_ms * MS);
        o
    }

    fn writer(n: u8) -> WriterId {
        WriterId([n; 16])
    }

    /// Feeds one observation; the verdict and the events.
    struct Feed {
        gate: ObservationGate,
        seq: HashMap<WriterId, i64>,
    }

    impl Feed {
        fn new(cfg: GateConfig) -> Self {
            Self {
                gate: ObservationGate::new(cfg),
                seq: HashMap::new(),
            }
        }
        fn send(
            &mut self,
            w: u8,
            o: Observation,
            now_ms: u64,
        ) -> (Result<Vec<f32>, Reject>, Events) {
            let s = self.seq.entry(writer(w)).or_insert(0);
            *s += 1;
            let from = Arrival {
                writer: writer(w),
                sequence: *s,
            };
            let mut ev = Events::default();
            let r = self.gate.check(&o, from, now_ms * MS, &mut ev);
            (r, ev)
        }
        fn ok(&mut self, w: u8, ep: u64, step: u32, stamp_ms: u64) -> bool {
            self.send(w, obs(ep, step, stamp_ms, vec![0.0, 1.0]), stamp_ms)
                .0
                .is_ok()
        }
    }

    fn cfg(max_age_ms: Option<u64>) -> GateConfig {
        GateConfig {
            max_age_ns: max_age_ms.map(|m| m * MS),
            ..GateConfig::new(2)
        }
    }

    #[test]
    fn gate_rejects_each_bad_case() {
        let mut f = Feed::new(cfg(Some(1000)));
        let now = 10_000;
        let mut send = |ep, step, stamp, data| f.send(1, obs(ep, step, stamp, data), now).0;
        assert!(send(0, 5, 9_999, vec![0.0, 1.0]).is_ok());
        assert_eq!(
            send(0, 6, 9_999, vec![f64::NAN, 1.0]),
            Err(Reject::NonFinite)
        );
        assert_eq!(
            send(0, 6, 9_999, vec![f64::INFINITY, 1.0]),
            Err(Reject::NonFinite)
        );
        assert_eq!(send(0, 6, 9_999, vec![1e300, 1.0]), Err(Reject::NonFinite));
        assert_eq!(send(0, 6, 9_999, vec![1.0]), Err(Reject::WrongLength));
        assert_eq!(send(0, 4, 9_999, vec![0.0, 1.0]), Err(Reject::OutOfOrder));
        assert_eq!(send(0, 7, 1_000, vec![0.0, 1.0]), Err(Reject::Stale));
        // A repeat of the last one (watchdog republish) is fine; a new episode is fine.
        assert!(send(0, 5, 9_999, vec![0.0, 1.0]).is_ok());
        assert!(send(1, 0, 9_999, vec![0.0, 1.0]).is_ok());
        let mut no_age = Feed::new(cfg(None));
        assert!(no_age.send(1, obs(0, 0, 0, vec![0.0, 0.0]), now).0.is_ok());
    }

    /// The lock-out bug: one observation with a huge episode number from another participant
    /// made every later legitimate observation "out of order", for good.
    #[test]
    fn a_jump_from_one_writer_cannot_starve_another() {
        let mut f = Feed::new(cfg(None));
        assert!(f.ok(1, 0, 0, 100));
        assert!(
            f.ok(2, 1_000_000_000, 0, 101),
            "the intruder's own first message"
        );
        for step in 1..50 {
            assert!(
                f.ok(1, 0, step, 101 + u64::from(step)),
                "step {step} locked out"
            );
        }
    }

    /// The same writer jumping (or being spoofed) cannot lock itself out for more than
    /// `resync_after` observations either.
    #[test]
    fn a_jump_within_one_writer_is_followed_after_resync() {
        let mut f = Feed::new(cfg(None));
        assert!(f.ok(1, 0, 3, 100));
        assert!(f.ok(1, 1_000_000_000, 7, 101));
        assert!(!f.ok(1, 0, 4, 102));
        assert!(!f.ok(1, 0, 5, 103));
        assert!(
            f.ok(1, 0, 6, 104),
            "third in-order regressed observation resyncs"
        );
        assert!(f.ok(1, 0, 7, 105));
        assert_eq!(f.gate.counters().runs_followed, 1);
    }

    /// A late message (older stamp, lower step) stays out of order; scattered late messages
    /// never add up to a resync.
    #[test]
    fn late_messages_stay_rejected() {
        let mut f = Feed::new(cfg(None));
        assert!(f.ok(1, 0, 9, 100));
        for step in [4, 2, 1, 3, 0] {
            assert!(!f.ok(1, 0, step, 50), "late step {step} accepted");
        }
        assert!(f.ok(1, 0, 10, 101));
    }

    /// The restart bug: a restarted simulator behind a long-lived attacker (one writer)
    /// starts again at episode 0 step 0 with a newer stamp; it is followed at once.
    #[test]
    fn a_restarted_run_is_followed_at_once() {
        let mut f = Feed::new(cfg(None));
        for step in 0..200 {
            assert!(f.ok(1, 2, step, 1_000 + u64::from(step)));
        }
        let (r, ev) = f.send(1, obs(0, 0, 5_000, vec![0.0, 1.0]), 5_000);
        assert!(r.is_ok() && ev.new_run);
        for step in 1..100 {
            assert!(
                f.ok(1, 0, step, 5_000 + u64::from(step)),
                "second run step {step}"
            );
        }
        // A new simulator process is a new writer: followed too.
        assert!(f.ok(3, 0, 0, 9_000));
    }

    #[test]
    fn absurd_values_are_rejected_or_flagged() {
        let mut f = Feed::new(cfg(None));
        let (r, _) = f.send(1, obs(0, 0, 1, vec![1e30, 0.0]), 1);
        assert_eq!(r, Err(Reject::OutOfEnvelope));
        let (r, _) = f.send(1, obs(0, 1, 1, vec![3e38, 0.0]), 1);
        assert_eq!(r, Err(Reject::OutOfEnvelope));
        let mut per_dim = cfg(None);
        per_dim.envelope.low = vec![-1.0, -1.0];
        per_dim.envelope.high = vec![1.0, 1.0];
        per_dim.envelope_mode = EnvelopeMode::Flag;
        let mut f = Feed::new(per_dim);
        let (r, ev) = f.send(1, obs(0, 0, 1, vec![0.5, 2.0]), 1);
        assert!(r.is_ok() && ev.flagged);
        let (r, ev) = f.send(1, obs(0, 1, 1, vec![0.5, 0.9]), 1);
        assert!(r.is_ok() && !ev.flagged);
        assert_eq!(f.gate.counters().out_of_envelope_flagged, 1);
    }

    #[test]
    fn sequence_gaps_are_counted_as_lost() {
        let mut g = ObservationGate::new(cfg(None));
        let mut ev = Events::default();
        for (i, seq) in [1i64, 2, 7, 8, 20].into_iter().enumerate() {
            let from = Arrival {
                writer: writer(1),
                sequence: seq,
            };
            let o = obs(0, i as u32, 1, vec![0.0, 0.0]);
            assert!(g.check(&o, from, MS, &mut ev).is_ok());
        }
        assert_eq!(g.counters().lost_observations, 4 + 11);
    }

    #[test]
    fn publisher_policies() {
        // first + refuse: the second writer is refused while the first is alive, allowed
        // once it has been silent for the handover time.
        let mut c = cfg(None);
        c.publishers = PublisherPolicy::First;
        c.on_unexpected = OnUnexpected::Refuse;
        c.handover_ns = 1_000 * MS;
        let mut f = Feed::new(c.clone());
        assert!(f.ok(1, 0, 0, 10));
        let (r, ev) = f.send(2, obs(0, 1, 20, vec![0.0, 0.0]), 20);
        assert_eq!(r, Err(Reject::UnexpectedPublisher));
        assert!(ev.new_writer && ev.unexpected_writer);
        assert!(f.ok(1, 0, 1, 30));
        assert!(f.ok(2, 0, 2, 5_000), "handover after the owner's silence");
        assert!(
            !f.ok(1, 0, 3, 5_001),
            "the old owner is now the unexpected one"
        );
        // first + alarm: searched, but counted.
        c.on_unexpected = OnUnexpected::Alarm;
        let mut f = Feed::new(c.clone());
        assert!(f.ok(1, 0, 0, 10));
        assert!(f.ok(2, 0, 0, 11));
        assert_eq!(f.gate.counters().unexpected_publishers, 1);
        // allow-list by GUID prefix.
        c.publishers = PublisherPolicy::AllowList;
        c.on_unexpected = OnUnexpected::Refuse;
        c.allowed = vec![writer(7).hex()[..8].to_string()];
        let mut f = Feed::new(c);
        assert!(f.ok(7, 0, 0, 10));
        assert!(!f.ok(8, 0, 1, 11));
        // any: nobody is unexpected.
        let mut f = Feed::new(cfg(None));
        assert!(f.ok(1, 0, 0, 10) && f.ok(2, 0, 0, 10));
        assert_eq!(f.gate.counters().unexpected_publishers, 0);
        assert_eq!(f.gate.counters().writers_seen, 2);
    }

    #[test]
    fn writers_beyond_the_cap_are_forgotten() {
        let mut c = cfg(None);
        c.max_writers = 4;
        let mut f = Feed::new(c);
        for w in 0..10u8 {
            assert!(f.ok(w, 0, 0, 10 + u64::from(w)));
        }
        assert_eq!(f.gate.writers.len(), 4);
        assert_eq!(f.gate.counters().writers_forgotten, 6);
    }
}
