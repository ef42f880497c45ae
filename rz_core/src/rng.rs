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
