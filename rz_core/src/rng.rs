//! Seeded, portable random streams. Every random choice in the core draws from a stream derived
//! from the run's seed and a purpose label, so runs are reproducible and adding one consumer does
//! not shift the numbers another sees.

use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

/// The random generator used throughout the core (portable across platforms, fast).
pub type CoreRng = Xoshiro256PlusPlus;

/// SplitMix64 step: a good 64-bit mixer for deriving independent seeds.
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A generator for `purpose` (a small label such as 1 for collection, 2 for the learner) and
/// `index` (e.g. the environment number) derived from `seed`.
pub fn stream(seed: u64, purpose: u64, index: u64) -> CoreRng {
    let s = splitmix64(splitmix64(seed ^ splitmix64(purpose)) ^ index);
    CoreRng::seed_from_u64(s)
}

/// The state of a [`CoreRng`]: xoshiro256++'s four 64-bit words, saved in checkpoints so a
/// resumed run draws the numbers the uninterrupted one would have.
pub type RngState = [u64; 4];

/// The four state words of `rng`.
///
/// rand exposes them only through its optional `serde` feature, which would change the
/// features of the rand build that burn shares (a full rebuild of burn); they are read from the
/// generator's derived `Debug` output instead (`Xoshiro256PlusPlus { s: [a, b, c, d] }`), and
/// the result is checked by rebuilding the generator and comparing it with `rng`, so a change
/// of that output in a later rand is an error here, never a wrong state.
pub fn rng_state(rng: &CoreRng) -> Result<RngState, crate::CoreError> {
    let bad = |reason: String| crate::CoreError::Snapshot {
        what: "random stream",
        reason,
    };
    let text = format!("{rng:?}");
    let inner = text
        .split_once('[')
        .and_then(|(_, rest)| rest.split_once(']'))
        .map(|(inner, _)| inner)
        .ok_or_else(|| bad(format!("unexpected generator layout {text:?}")))?;
    let words: Vec<u64> = inner
        .split(',')
        .map(|w| w.trim().parse::<u64>())
        .collect::<Result<_, _>>()
        .map_err(|e| bad(format!("unexpected generator layout {text:?}: {e}")))?;
    let state: RngState = words
        .try_into()
        .map_err(|w: Vec<u64>| bad(format!("{} state words, expected 4", w.len())))?;
    if rng_from_state(state)? != *rng {
        return Err(bad(format!(
            "the words read from {text:?} do not rebuild the generator"
        )));
    }
    Ok(state)
}

/// The generator whose state words are `state` (as [`rng_state`] returns them). The all-zero
/// state, which xoshiro never reaches, is rejected.
pub fn rng_from_state(state: RngState) -> Result<CoreRng, crate::CoreError> {
    if state == [0; 4] {
        return Err(crate::CoreError::Snapshot {
            what: "random stream",
            reason: "all-zero state (not a xoshiro256++ state)".into(),
        });
    }
    let mut seed = [0u8; 32];
    for (chunk, w) in seed.chunks_exact_mut(8).zip(state) {
        chunk.copy_from_slice(&w.to_le_bytes());
    }
    Ok(CoreRng::from_seed(seed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn a_stream_continues_from_its_saved_state() {
        let mut a = stream(42, 3, 1);
        for _ in 0..1000 {
            let _: f32 = a.random();
        }
        let state = rng_state(&a).expect("state");
        let mut b = rng_from_state(state).expect("rebuilt");
        assert_eq!(a, b);
        let xs: Vec<u64> = (0..64).map(|_| a.random()).collect();
        let ys: Vec<u64> = (0..64).map(|_| b.random()).collect();
        assert_eq!(xs, ys);
        assert!(rng_from_state([0; 4]).is_err());
    }
}
