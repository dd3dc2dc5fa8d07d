//! Where the time of EBO goes (issue #5's speed targets, ch. 8 §3.4–3.7, §6 E4):
//!
//! - `iter30k [eps] [threads]`: one `ask_with(100)` at 30 000 uniform 14-D observations with
//!   `N_p = 1000`, `S = 150` and overlap `eps` (default 0), the rest of the push-14 row of
//!   §3.10; prints the phase breakdown of the iteration log.
//! - `e4 [n] [threads]`: the E4 leaf phase (20-D, Mondrian `N_p = 1000`, `S = 100`,
//!   10 sweeps per leaf) at `n` points (default 1500).
//! - `sweep [reps] [n|all] [kernel]`: the minimum time of one Gibbs sweep on one 14-D leaf of
//!   100 and of 150 points (or `n` only; the `ebo_gibbs` bench without criterion), under the
//!   leaf back-end `kernel`: `laplace` (exact, L1 norm, the default), `l2` (exact, L2 norm),
//!   `tile` (TileCoding, `L = 100`), `tile-layers` (the same with per-layer cut counts
//!   `k_{di}`) or `mondrian` (MondrianGrid, `L = 100`).
//!
//! - `skl [n] [sweeps]`: the E4 baseline, gp-core's single-threaded §2 structure sampler on all
//!   `n` points (default 1500) in 20-D, `sweeps` sweeps (default 1; E4 scales to 10).
//!
//! `cargo run --release -p ebo-ensemble --example ebo_speed -- iter30k`

use ebo_ensemble::config::{CutCounts, GroupNorm, LeafKernel};
use ebo_ensemble::gibbs::{leaf_gibbs, prior_draw};
use ebo_ensemble::mondrian::mondrian_partition;
use ebo_ensemble::rng::{stream, Purpose};
use ebo_ensemble::{BatchOptimizer, EboConfig, EboOptimizer, Local};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::time::Instant;

fn data(n: usize, d: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
        .collect();
    let y = x
        .iter()
        .map(|p| (0..d).map(|j| (3.0 * p[j] + j as f64).sin()).sum::<f64>())
        .collect();
    (x, y)
}

fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: T) -> T {
    args.get(i).and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
}

fn iter30k(eps: f64, threads: usize) {
    let d = 14;
    let (x, y) = data(30_000, d, 2);
    let cfg = EboConfig {
        max_leaves: 1000,
        split_threshold: 150,
        leaf_overlap: eps,
        ..EboConfig::push14()
    };
    let mut o = EboOptimizer::new(vec![(0.0, 1.0); d], cfg).expect("config");
    for (p, v) in x.iter().zip(&y) {
        o.tell(p, *v).expect("tell");
    }
    let exec = Local::with_threads(threads).expect("pool");
    let t0 = Instant::now();
    let batch = o.ask_with(100, &exec).expect("ask");
    let wall = t0.elapsed().as_secs_f64();
    let t = o.state().timings.last().expect("timings");
    let sizes = &t.leaf_sizes;
    let mean = sizes.iter().sum::<usize>() as f64 / sizes.len() as f64;
    println!(
        "iter30k eps={eps} threads={threads}: wall {wall:.2} s, batch {}; leaves {} (size mean \
         {mean:.1}, max {}); partition {:.3} s, leaves wall {:.2} s (Gibbs {:.2} CPU-s, \
         acquisition {:.2} CPU-s), sync+filter {:.3} s; batch checksum {:.12e}",
        batch.len(),
        t.n_leaves,
        sizes.iter().max().unwrap_or(&0),
        t.partition_s,
        t.leaves_wall_s,
        t.gibbs_cpu_s,
        t.acq_cpu_s,
        t.filter_s,
        batch.iter().flatten().sum::<f64>()
    );
}

fn e4(n: usize, threads: usize) {
    let d = 20;
    let (xs, y) = data(n, d, 3);
    let cfg = EboConfig::gibbs_timing();
    let t0 = Instant::now();
    let leaves = mondrian_partition(
        &xs,
        d,
        cfg.max_leaves,
        cfg.split_threshold,
        cfg.leaf_overlap,
        &mut stream(1, 1, 0, Purpose::Partition),
    );
    let (z0, k0) = prior_draw(d, &cfg, &mut stream(1, 0, 0, Purpose::Prior));
    let out: Vec<(f64, f64)> = pool(threads).install(|| {
        leaves
            .par_iter()
            .enumerate()
            .map(|(j, leaf)| {
                let ts = Instant::now();
                if leaf.points.is_empty() {
                    return (0.0, 0.0);
                }
                let lx: Vec<f64> = leaf
                    .points
                    .iter()
                    .flat_map(|&i| xs[i].iter().copied())
                    .collect();
                let ly: Vec<f64> = leaf.points.iter().map(|&i| y[i]).collect();
                let mut rng = stream(1, 1, j as u64, Purpose::Leaf);
                let fit = leaf_gibbs(&lx, d, &ly, &z0, &k0, &cfg, &mut rng).expect("leaf");
                (ts.elapsed().as_secs_f64(), fit.gp.loglik())
            })
            .collect()
    });
    let wall = t0.elapsed().as_secs_f64();
    let sum: f64 = out.iter().map(|p| p.0).sum();
    let mean = leaves.iter().map(|l| l.points.len()).sum::<usize>() as f64 / leaves.len() as f64;
    println!(
        "e4 n={n} threads={threads}: wall {wall:.3} s, {} leaves (mean {mean:.1} points), sum of \
         leaf tasks {sum:.3} s ({:.4} s per leaf); loglik checksum {:.12e}",
        leaves.len(),
        sum / leaves.len() as f64,
        out.iter().map(|p| p.1).sum::<f64>()
    );
}

fn skl(n: usize, sweeps: usize) {
    use gp_core::structure::{learn_structure_gibbs, GibbsOptions, StructureHypers};
    let d = 20;
    let (xs, y) = data(n, d, 3);
    let x = faer::Mat::from_fn(n, d, |i, j| xs[i][j]);
    let opts = GibbsOptions {
        sweeps,
        burn_in: 0,
        max_group_size: None,
        size_cap_from_sweep: 0,
        max_points: None,
        seed: 1,
        ..GibbsOptions::default()
    };
    let hypers = StructureHypers::skl(d).expect("hypers");
    let t0 = Instant::now();
    let res = learn_structure_gibbs(x.as_ref(), &y, &hypers, &opts).expect("skl");
    let s = t0.elapsed().as_secs_f64();
    println!(
        "skl n={n} sweeps={sweeps}: {s:.2} s ({:.1} s per 10 sweeps); best loglik {:.6e}",
        s * 10.0 / sweeps as f64,
        res.best_loglik
    );
}

fn sweep(reps: usize, only: Option<usize>, kernel: &str) {
    let d = 14;
    let (leaf_kernel, group_norm) = match kernel {
        "l2" => (LeafKernel::ExactLaplace, GroupNorm::L2),
        "tile" | "tile-layers" => (LeafKernel::TileCoding, GroupNorm::L1),
        "mondrian" => (LeafKernel::MondrianGrid, GroupNorm::L1),
        _ => (LeafKernel::ExactLaplace, GroupNorm::L1),
    };
    let cut_counts = if kernel == "tile-layers" {
        CutCounts::PerLayer
    } else {
        CutCounts::Shared
    };
    for n in [100usize, 150]
        .into_iter()
        .filter(|&n| only.is_none_or(|o| o == n))
    {
        let (x, y) = data(n, d, 1);
        let flat: Vec<f64> = x.concat();
        let cfg = EboConfig {
            gibbs_sweeps: 1,
            leaf_kernel,
            group_norm,
            cut_counts,
            ..EboConfig::push14()
        };
        let (z0, k0) = prior_draw(d, &cfg, &mut stream(0, 0, 0, Purpose::Prior));
        let mut best = f64::INFINITY;
        let mut ll = 0.0;
        for _ in 0..reps {
            let mut rng = stream(1, 1, 0, Purpose::Leaf);
            let t = Instant::now();
            let fit = leaf_gibbs(&flat, d, &y, &z0, &k0, &cfg, &mut rng).expect("leaf");
            best = best.min(t.elapsed().as_secs_f64());
            ll = fit.gp.loglik();
        }
        println!(
            "sweep {kernel} n={n}: min {:.3} ms over {reps} runs; loglik {ll:.15e}",
            best * 1e3
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let cores = std::thread::available_parallelism()
        .map(|c| c.get())
        .unwrap_or(1);
    match args.get(1).map(String::as_str) {
        Some("iter30k") => iter30k(arg(&args, 2, 0.0), arg(&args, 3, cores)),
        Some("e4") => e4(arg(&args, 2, 1500), arg(&args, 3, cores)),
        Some("skl") => skl(arg(&args, 2, 1500), arg(&args, 3, 1)),
        Some("sweep") => sweep(
            arg(&args, 2, 20),
            args.get(3).and_then(|s| s.parse().ok()),
            args.get(4).map_or("laplace", String::as_str),
        ),
        _ => {
            eprintln!(
                "usage: ebo_speed iter30k [eps] [threads] | e4 [n] [threads] | skl [n] [sweeps] | sweep [reps] [n|all] [laplace|l2|tile|tile-layers|mondrian]"
            )
        }
    }
}
