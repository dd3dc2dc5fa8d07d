//! Shared helpers for the criterion benchmarks under `benches/benches/`.
use faer::Mat;
use rand::{Rng, SeedableRng};

/// `n` uniform random points in `[0, 1]^d`, one per row, from a fixed seed.
pub fn uniform_points(n: usize, d: usize, seed: u64) -> Mat<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    Mat::from_fn(n, d, |_, _| rng.random::<f64>())
}
