//! `checkpoint/trainer_state.bin`: a [`TrainerSnapshot`] (replay buffers, random streams,
//! collectors' episodes in progress, Reanalyse cursor, refreshing adversary) in a compact
//! little-endian binary layout.
//!
//! Layout: the 8 bytes `RZTRAIN\0`, the format version (u32), then the snapshot's fields in
//! declaration order. Integers are little-endian (`usize` as u64), floats their IEEE bits (so
//! every value reads back bit for bit), `bool` one byte 0/1, `Option` a tag byte 0/1 then the
//! value, a vector its length (u64) then its elements, a nested struct its fields. Nothing
//! else (no names, no padding): a CartPole step of replay costs 44 bytes (60 with clean
//! observations), a Pendulum step with K = 20 about 200. Integrity is the checkpoint
//! manifest's job (sizes and CRC-32 of every file); this reader still refuses anything that
//! does not parse exactly (a truncated file, trailing bytes, an impossible length or tag).

use std::path::Path;

use rz_core::adversary::ppo::PpoSnapshot;
use rz_core::adversary::{ReturnScalerSnapshot, RunningNorm, VictimEnvSnapshot};
use rz_core::env::EnvState;
use rz_core::replay::{Episode, ReplaySnapshot};
use rz_core::rng::RngState;
use rz_core::robust::AdaptiveWeights;
use rz_core::train::TrainerSnapshot;
use rz_core::train::snapshot::{
    CollectorSnapshot, ReanalyseSnapshot, RefreshSnapshot, SlotSnapshot, StreamSnapshot,
};

use crate::error::StoreError;

/// The first bytes of the file.
pub const MAGIC: &[u8; 8] = b"RZTRAIN\0";
/// Format version of the layout.
pub const FORMAT: u32 = 1;

/// The snapshot as the bytes of `trainer_state.bin`.
pub fn encode(s: &TrainerSnapshot) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(1 << 16));
    w.0.extend_from_slice(MAGIC);
    w.u32(FORMAT);
    let TrainerSnapshot {
        env_steps,
        updates,
        learner_rng,
        weights,
        wc,
        rc,
        reanalyse,
        refresh,
    } = s;
    w.u64(*env_steps);
    w.u64(*updates);
    w.rng(learner_rng);
    w.opt(weights.as_ref(), |w, a| {
        w.f32(a.w1);
        w.f32(a.w2);
    });
    w.opt(wc.as_ref(), Writer::stream);
    w.opt(rc.as_ref(), Writer::stream);
    w.opt(reanalyse.as_ref(), |w, r| {
        w.usize(r.stream);
        w.usize(r.episode);
        w.rng(&r.rng);
    });
    w.opt(refresh.as_ref(), Writer::refresh);
    w.0
}

/// Reads the bytes of `path` (for error messages) back into a snapshot.
pub fn decode(bytes: &[u8], path: &Path) -> Result<TrainerSnapshot, StoreError> {
    let mut r = Reader {
        bytes,
        pos: 0,
        path,
    };
    if r.take(MAGIC.len())? != MAGIC {
        return Err(r.err("not a trainer state file (bad magic)".into()));
    }
    let format = r.u32()?;
    if format != FORMAT {
        return Err(r.err(format!("format {format} (this build reads {FORMAT})")));
    }
    let s = TrainerSnapshot {
        env_steps: r.u64()?,
        updates: r.u64()?,
        learner_rng: r.rng()?,
        weights: r.opt(|r| {
            Ok(AdaptiveWeights {
                w1: r.f32()?,
                w2: r.f32()?,
            })
        })?,
        wc: r.opt(Reader::stream)?,
        rc: r.opt(Reader::stream)?,
        reanalyse: r.opt(|r| {
            Ok(ReanalyseSnapshot {
                stream: r.usize()?,
                episode: r.usize()?,
                rng: r.rng()?,
            })
        })?,
        refresh: r.opt(Reader::refresh)?,
    };
    if r.pos != bytes.len() {
        return Err(r.err(format!(
            "{} unexpected bytes after the state",
            bytes.len() - r.pos
        )));
    }
    Ok(s)
}

struct Writer(Vec<u8>);

impl Writer {
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn usize(&mut self, v: usize) {
        self.u64(v as u64);
    }
    fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    fn bool(&mut self, v: bool) {
        self.0.push(u8::from(v));
    }
    fn opt<T>(&mut self, v: Option<&T>, f: impl FnOnce(&mut Self, &T)) {
        self.bool(v.is_some());
        if let Some(v) = v {
            f(self, v);
        }
    }
    fn seq<T>(&mut self, v: &[T], mut f: impl FnMut(&mut Self, &T)) {
        self.usize(v.len());
        for x in v {
            f(self, x);
        }
    }
    fn f32s(&mut self, v: &[f32]) {
        self.seq(v, |w, &x| w.f32(x));
    }
    fn f64s(&mut self, v: &[f64]) {
        self.seq(v, |w, &x| w.f64(x));
    }
    fn u32s(&mut self, v: &[u32]) {
        self.seq(v, |w, &x| w.u32(x));
    }
    fn bytes(&mut self, v: &[u8]) {
        self.usize(v.len());
        self.0.extend_from_slice(v);
    }
    fn rng(&mut self, s: &RngState) {
        for &x in s {
            self.u64(x);
        }
    }
    fn env(&mut self, e: &EnvState) {
        self.f64s(&e.physics);
        self.u32(e.steps);
    }
    fn norm(&mut self, n: &RunningNorm) {
        self.f64(n.count);
        self.f64s(&n.mean);
        self.f64s(&n.var);
    }

    fn episode(&mut self, e: &Episode) {
        let Episode {
            obs,
            clean_obs,
            act_c,
            act_d,
            rewards,
            root_values,
            child_c,
            child_d,
            child_policy,
            terminated,
            final_value,
        } = e;
        self.f32s(obs);
        self.opt(clean_obs.as_ref(), |w, c| w.f32s(c));
        self.f32s(act_c);
        self.u32s(act_d);
        self.f32s(rewards);
        self.f32s(root_values);
        self.f32s(child_c);
        self.u32s(child_d);
        self.f32s(child_policy);
        self.bool(*terminated);
        self.f32(*final_value);
    }

    fn stream(&mut self, s: &StreamSnapshot) {
        let ReplaySnapshot {
            capacity,
            total_added,
            episodes,
        } = &s.buffer;
        self.usize(*capacity);
        self.usize(*total_added);
        self.seq(episodes, Self::episode);
        self.opt(s.collector.as_ref(), Self::collector);
    }

    fn collector(&mut self, c: &CollectorSnapshot) {
        let CollectorSnapshot {
            slots,
            search_rng,
            select_rng,
            attack_rng,
            record_clean,
            returns,
        } = c;
        self.seq(slots, |w, s| {
            let SlotSnapshot {
                env,
                env_rng,
                clean,
                seen,
                episode,
                episode_return,
            } = s;
            w.env(env);
            w.rng(env_rng);
            w.f32s(clean);
            w.f32s(seen);
            w.episode(episode);
            w.f64(*episode_return);
        });
        self.rng(search_rng);
        self.rng(select_rng);
        self.rng(attack_rng);
        self.bool(*record_clean);
        self.f64s(returns);
    }

    fn refresh(&mut self, r: &RefreshSnapshot) {
        let RefreshSnapshot {
            refreshes,
            last_victim_return,
            wall_s,
            ppo,
        } = r;
        self.u64(*refreshes);
        self.opt(last_victim_return.as_ref(), |w, &v| w.f64(v));
        self.f64(*wall_s);
        let PpoSnapshot {
            nets,
            optimizer,
            norm,
            scaler,
            explore_rng,
            sample_rng,
            updates,
            env,
        } = ppo;
        self.bytes(nets);
        self.bytes(optimizer);
        self.norm(norm);
        self.f64s(&scaler.returns);
        self.norm(&scaler.stats);
        self.rng(explore_rng);
        self.rng(sample_rng);
        self.u64(*updates);
        self.victim_env(env);
    }

    fn victim_env(&mut self, v: &VictimEnvSnapshot) {
        let VictimEnvSnapshot {
            envs,
            env_rngs,
            clean,
            seen,
            search_rng,
            victim_returns,
            finished,
            steps,
            max_linf,
        } = v;
        self.seq(envs, Self::env);
        self.seq(env_rngs, Self::rng);
        self.f32s(clean);
        self.f32s(seen);
        self.rng(search_rng);
        self.f64s(victim_returns);
        self.f64s(finished);
        self.u64(*steps);
        self.f32(*max_linf);
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn err(&self, reason: String) -> StoreError {
        StoreError::Checkpoint {
            path: self.path.to_path_buf(),
            reason: format!("{reason} (at byte {})", self.pos),
        }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], StoreError> {
        if self.bytes.len() - self.pos < n {
            return Err(self.err("truncated trainer state".into()));
        }
        let out = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], StoreError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }
    fn u32(&mut self) -> Result<u32, StoreError> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    fn u64(&mut self) -> Result<u64, StoreError> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    fn usize(&mut self) -> Result<usize, StoreError> {
        let v = self.u64()?;
        usize::try_from(v).map_err(|_| self.err(format!("count {v} too large")))
    }
    fn f32(&mut self) -> Result<f32, StoreError> {
        Ok(f32::from_bits(self.u32()?))
    }
    fn f64(&mut self) -> Result<f64, StoreError> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn bool(&mut self) -> Result<bool, StoreError> {
        match self.take(1)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            t => Err(self.err(format!("tag {t} where 0 or 1 was expected"))),
        }
    }
    fn opt<T>(
        &mut self,
        f: impl FnOnce(&mut Self) -> Result<T, StoreError>,
    ) -> Result<Option<T>, StoreError> {
        if self.bool()? {
            Ok(Some(f(self)?))
        } else {
            Ok(None)
        }
    }
    /// A length prefix for elements of at least `min_size` bytes each, checked against what
    /// is left (so a damaged length cannot ask for a huge allocation).
    fn len(&mut self, min_size: usize) -> Result<usize, StoreError> {
        let n = self.usize()?;
        if n.saturating_mul(min_size.max(1)) > self.bytes.len() - self.pos {
            return Err(self.err(format!("length {n} runs past the end of the file")));
        }
        Ok(n)
    }
    fn seq<T>(
        &mut self,
        min_size: usize,
        mut f: impl FnMut(&mut Self) -> Result<T, StoreError>,
    ) -> Result<Vec<T>, StoreError> {
        let n = self.len(min_size)?;
        (0..n).map(|_| f(self)).collect()
    }
    fn f32s(&mut self) -> Result<Vec<f32>, StoreError> {
        self.seq(4, Self::f32)
    }
    fn f64s(&mut self) -> Result<Vec<f64>, StoreError> {
        self.seq(8, Self::f64)
    }
    fn u32s(&mut self) -> Result<Vec<u32>, StoreError> {
        self.seq(4, Self::u32)
    }
    fn bytes(&mut self) -> Result<Vec<u8>, StoreError> {
        let n = self.len(1)?;
        Ok(self.take(n)?.to_vec())
    }
    fn rng(&mut self) -> Result<RngState, StoreError> {
        Ok([self.u64()?, self.u64()?, self.u64()?, self.u64()?])
    }
    fn env(&mut self) -> Result<EnvState, StoreError> {
        Ok(EnvState {
            physics: self.f64s()?,
            steps: self.u32()?,
        })
    }
    fn norm(&mut self) -> Result<RunningNorm, StoreError> {
        Ok(RunningNorm {
            count: self.f64()?,
            mean: self.f64s()?,
            var: self.f64s()?,
        })
    }

    fn episode(&mut self) -> Result<Episode, StoreError> {
        Ok(Episode {
            obs: self.f32s()?,
            clean_obs: self.opt(Self::f32s)?,
            act_c: self.f32s()?,
            act_d: self.u32s()?,
            rewards: self.f32s()?,
            root_values: self.f32s()?,
            child_c: self.f32s()?,
            child_d: self.u32s()?,
            child_policy: self.f32s()?,
            terminated: self.bool()?,
            final_value: self.f32()?,
        })
    }

    fn stream(&mut self) -> Result<StreamSnapshot, StoreError> {
        Ok(StreamSnapshot {
            buffer: ReplaySnapshot {
                capacity: self.usize()?,
                total_added: self.usize()?,
                episodes: self.seq(1, Self::episode)?,
            },
            collector: self.opt(Self::collector)?,
        })
    }

    fn collector(&mut self) -> Result<CollectorSnapshot, StoreError> {
        Ok(CollectorSnapshot {
            slots: self.seq(1, |r| {
                Ok(SlotSnapshot {
                    env: r.env()?,
                    env_rng: r.rng()?,
                    clean: r.f32s()?,
                    seen: r.f32s()?,
                    episode: r.episode()?,
                    episode_return: r.f64()?,
                })
            })?,
            search_rng: self.rng()?,
            select_rng: self.rng()?,
            attack_rng: self.rng()?,
            record_clean: self.bool()?,
            returns: self.f64s()?,
        })
    }

    fn refresh(&mut self) -> Result<RefreshSnapshot, StoreError> {
        Ok(RefreshSnapshot {
            refreshes: self.u64()?,
            last_victim_return: self.opt(Self::f64)?,
            wall_s: self.f64()?,
            ppo: PpoSnapshot {
                nets: self.bytes()?,
                optimizer: self.bytes()?,
                norm: self.norm()?,
                scaler: ReturnScalerSnapshot {
                    returns: self.f64s()?,
                    stats: self.norm()?,
                },
                explore_rng: self.rng()?,
                sample_rng: self.rng()?,
                updates: self.u64()?,
                env: self.victim_env()?,
            },
        })
    }

    fn victim_env(&mut self) -> Result<VictimEnvSnapshot, StoreError> {
        Ok(VictimEnvSnapshot {
            envs: self.seq(1, Self::env)?,
            env_rngs: self.seq(32, Self::rng)?,
            clean: self.f32s()?,
            seen: self.f32s()?,
            search_rng: self.rng()?,
            victim_returns: self.f64s()?,
            finished: self.f64s()?,
            steps: self.u64()?,
            max_linf: self.f32()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::tiny_trainer;

    #[test]
    fn a_trainer_state_reads_back_bit_for_bit() {
        let t = tiny_trainer(4);
        let s = t.export_state().expect("exports");
        let rc = s.rc.as_ref().expect("one stream");
        assert!(rc.buffer.episodes.len() > 1, "episodes were stored");
        let slots = &rc.collector.as_ref().expect("collector").slots;
        assert!(
            slots.iter().any(|s| !s.episode.is_empty()),
            "episodes in progress"
        );
        assert!(s.reanalyse.is_some());
        let bytes = encode(&s);
        let path = Path::new("trainer_state.bin");
        assert_eq!(decode(&bytes, path).expect("decodes"), s);
        // CartPole: 44 bytes per stored step (no clean observations without an attacker).
        let steps: usize = rc.buffer.episodes.iter().map(Episode::len).sum();
        let in_progress: usize = slots.iter().map(|s| s.episode.len()).sum();
        assert!(bytes.len() >= 44 * (steps + in_progress));
        assert!(
            bytes.len() < 44 * (steps + in_progress) + 4096,
            "{}",
            bytes.len()
        );
    }

    #[test]
    fn damaged_bytes_are_refused_not_misread() {
        let s = tiny_trainer(2).export_state().expect("exports");
        let bytes = encode(&s);
        let path = Path::new("x/trainer_state.bin");
        for cut in [0, 7, 12, 100, bytes.len() / 2, bytes.len() - 1] {
            let err = decode(&bytes[..cut], path).expect_err("truncated");
            assert!(matches!(err, StoreError::Checkpoint { .. }), "{err}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        let err = decode(&longer, path).expect_err("trailing byte");
        assert!(err.to_string().contains("unexpected bytes"), "{err}");
        let mut other = bytes.clone();
        other[8] = 9;
        let err = decode(&other, path).expect_err("format");
        assert!(err.to_string().contains("format 9"), "{err}");
        let mut huge = bytes;
        // The first Option tag after the fixed header is the weights' (absent): make it 7.
        huge[8 + 4 + 16 + 32] = 7;
        assert!(decode(&huge, path).is_err());
    }
}
