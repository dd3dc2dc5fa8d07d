//! Seconds of one leaf's Gibbs sampler (ch. 8 §3.4, E6 settings: 14-D, 10 sweeps, W = 5) as a
//! function of the leaf size `n`, to calibrate the `c · n³` cost model:
//! `cargo run --release --example gibbs_cost -p ebo-ensemble -- [laplace|tile|mondrian] [d n1
//! n2 ...]` (the word picks the leaf kernel back-end, default `laplace`; tile back-ends use
//! `L = 100` layers).

use ebo_ensemble::gibbs::{leaf_gibbs, prior_draw};
use ebo_ensemble::{EboConfig, LeafKernel};
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let leaf_kernel = if args.iter().any(|s| s == "tile") {
        LeafKernel::TileCoding
    } else if args.iter().any(|s| s == "mondrian") {
        LeafKernel::MondrianGrid
    } else {
        LeafKernel::ExactLaplace
    };
    let a: Vec<usize> = args.iter().filter_map(|s| s.parse().ok()).collect();
    let d = a.first().copied().unwrap_or(14);
    let ns = if a.len() > 1 {
        a[1..].to_vec()
    } else {
        vec![75, 150, 300]
    };
    let cfg = EboConfig {
        leaf_kernel,
        ..EboConfig::push14()
    };
    println!("{leaf_kernel:?}, L = {}", cfg.n_layers);
    for n in ns {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(n as u64);
        let x: Vec<f64> = (0..n * d).map(|_| rng.random()).collect();
        let y: Vec<f64> = (0..n)
            .map(|i| {
                5.0 + 0.5
                    * (0..d)
                        .map(|j| (3.0 * x[i * d + j] + j as f64).sin())
                        .sum::<f64>()
            })
            .collect();
        let (z0, k0) = prior_draw(d, &cfg, &mut rng);
        let t0 = Instant::now();
        let fit = leaf_gibbs(&x, d, &y, &z0, &k0, &cfg, &mut rng).unwrap();
        let s = t0.elapsed().as_secs_f64();
        let flop = (n as f64).powi(3) / 3.0;
        println!(
            "n={n}: {s:.3}s, {:.0} Cholesky-equivalents (at n³/3 flops and 12 GFLOP/s), s/n³ = {:.3e}",
            s * 12e9 / flop,
            s / (n as f64).powi(3),
        );
        println!(
            "    z={:?} k={:?} loglik={:e}",
            fit.z,
            fit.k,
            fit.gp.loglik()
        );
    }
}
