//! Sub-seeds: every random choice of a run comes from one seed, split by
//! `(run seed, iteration, worker, purpose)` (ch. 8 §8 "Parallelism"), so results do not depend
//! on the number of threads or processes.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream is used for (part of the key).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    /// The Mondrian tree of an iteration.
    Partition = 1,
    /// A leaf worker (Gibbs + acquisition).
    Leaf = 2,
    /// The batch filter and synchronisation (random splits of large clusters).
    Filter = 3,
    /// Noisy objective evaluations.
    Evaluation = 4,
    /// The first-iteration prior draw of `(z, k)`.
    Prior = 5,
    /// Baselines (CEM, TuRBO, SKL).
    Baseline = 6,
}

/// SplitMix64 finaliser.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The ChaCha8 stream keyed by `(seed, iteration, worker, purpose)`.
pub fn stream(seed: u64, iteration: u64, worker: u64, purpose: Purpose) -> ChaCha8Rng {
    let key = mix(mix(mix(seed) ^ iteration) ^ worker.wrapping_mul(0x2545_F491_4F6C_DD1D));
    let mut rng = ChaCha8Rng::seed_from_u64(key);
    rng.set_stream(purpose as u64);
    rng
}
