//! Seeding: the one rule that derives every random stream of the crate from a user seed.
//!
//! Item `i` of a batch (a DFA of a sampled batch, an env of a vector env) draws from its own
//! generator seeded with [`stream_seed`]`(seed, i)`. Streams never depend on the batch size, on
//! the split of a batch into calls, or on the number of threads, so the same seed gives the same
//! result everywhere.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The generator used throughout `rad_core`.
pub type Rng = Xoshiro256PlusPlus;

/// SplitMix64's finaliser: a bijective mix so that nearby seeds give unrelated streams.
#[must_use]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of stream `index` under user seed `seed`.
#[must_use]
pub fn stream_seed(seed: u64, index: u64) -> u64 {
    mix64(mix64(seed) ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// A generator for stream `index` under user seed `seed`.
#[must_use]
pub fn stream(seed: u64, index: u64) -> Rng {
    Rng::seed_from_u64(stream_seed(seed, index))
}
