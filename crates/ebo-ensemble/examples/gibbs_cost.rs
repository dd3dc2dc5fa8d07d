//! Seconds of one leaf's Gibbs sampler (ch. 8 §3.4, E6 settings: 14-D, 10 sweeps, W = 5) as a
//! function of the leaf size `n`, to calibrate the `c · n³` cost model:
//! `cargo run --release --example gibbs_cost -p ebo-ensemble -- [laplace|tile|mondrian] [d n1
//! n2 ...]` (the word picks the leaf kernel back-end, default `laplace`; tile back-ends use
//! `L = 100` layers).
//!
//! Besides the wall time it prints the CPU seconds of each thread of the rayon pool the
//! sampler runs on (`CLOCK_THREAD_CPUTIME_ID`, not inflated by other processes on a shared
//! machine; the pool has the global pool's size, so `RAYON_NUM_THREADS=1` or `=2` picks the
//! sequential or the parallel candidate scoring of ch. 8 §3.11, with identical chains), the
//! sampler's Cholesky work (`Σ n³/3` per factorisation done, [`LeafFit::chol_flops`]) and its
//! rate per CPU second.
//!
//! [`LeafFit::chol_flops`]: ebo_ensemble::gibbs::LeafFit::chol_flops

use ebo_ensemble::gibbs::{leaf_gibbs, prior_draw};
use ebo_ensemble::{EboConfig, LeafKernel};
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// CPU seconds of the calling thread.
fn thread_cpu() -> f64 {
    gp_core::cpu_time::thread_cpu_seconds().expect("thread CPU clock (Linux)")
}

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
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .build()
        .expect("thread pool");
    println!(
        "{leaf_kernel:?}, L = {}, {} rayon threads",
        cfg.n_layers,
        pool.current_num_threads()
    );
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
        let c0 = pool.broadcast(|_| thread_cpu());
        let t0 = Instant::now();
        let fit = pool.install(|| leaf_gibbs(&x, d, &y, &z0, &k0, &cfg, &mut rng).unwrap());
        let s = t0.elapsed().as_secs_f64();
        let per: Vec<f64> = pool
            .broadcast(|_| thread_cpu())
            .iter()
            .zip(&c0)
            .map(|(b, a)| b - a)
            .collect();
        let cpu: f64 = per.iter().sum();
        let flop = (n as f64).powi(3) / 3.0;
        // The achieved rate comes from the counted Cholesky work on the next line, not from
        // an assumed machine rate.
        println!("n={n}: {s:.3}s wall, s/n³ = {:.3e}", s / (n as f64).powi(3));
        println!(
            "    thread CPU s {:?}, Σ {cpu:.3}s; Cholesky work {:.1} GFLOP = {:.0} factorisations: {:.2} GFLOP/s \
             per CPU second, {:.2} per wall second",
            per.iter().map(|c| (c * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
            fit.chol_flops * 1e-9,
            fit.chol_flops / flop,
            fit.chol_flops * 1e-9 / cpu,
            fit.chol_flops * 1e-9 / s,
        );
        println!(
            "    z={:?} k={:?} loglik={:e}",
            fit.z,
            fit.k,
            fit.gp.loglik()
        );
    }
}
