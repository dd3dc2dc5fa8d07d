//! Time one EBO iteration (evaluations excluded) on `n` uniform points in `d` dims:
//! `cargo run --release --example iteration_time -p ebo-ensemble -- [n d max_leaves S eps batch
//! threads kernel layers]` with `kernel` one of `laplace` (default), `tile` (TileCoding) or
//! `mondrian` (MondrianGrid) and `layers` = `L` of the tile back-ends (default 100), and
//! `iters` (default 1) iterations: each later one tells the batch's values first, so that its
//! leaves start from the synchronised `(z, k)` (warm start) as in a run.
//! Prints where the time goes (partition, leaves: Gibbs + acquisition, filter).

use ebo_ensemble::{BatchOptimizer, EboConfig, EboOptimizer, LeafKernel, Local};
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let get = |i: usize, def: f64| a.get(i).and_then(|s| s.parse().ok()).unwrap_or(def);
    let (n, d) = (get(0, 30000.0) as usize, get(1, 14.0) as usize);
    let leaf_kernel = match a.get(7).map(String::as_str) {
        None | Some("laplace") => LeafKernel::ExactLaplace,
        Some("tile") => LeafKernel::TileCoding,
        Some("mondrian") => LeafKernel::MondrianGrid,
        Some(other) => panic!("kernel {other:?}: expected laplace, tile or mondrian"),
    };
    let cfg = EboConfig {
        leaf_kernel,
        n_layers: get(8, 100.0) as usize,
        max_leaves: get(2, 200.0) as usize,
        split_threshold: get(3, 150.0) as usize,
        leaf_overlap: get(4, 0.05),
        batch_size: get(5, 100.0) as usize,
        ..EboConfig::push14()
    };
    let threads = get(6, 2.0) as usize;
    let iters = get(9, 1.0) as usize;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut opt = EboOptimizer::new(vec![(0.0, 1.0); d], cfg.clone()).unwrap();
    let f = |x: &[f64]| {
        5.0 + x
            .iter()
            .enumerate()
            .map(|(j, v)| (3.0 * v + j as f64).sin())
            .sum::<f64>()
            * 0.5
    };
    for _ in 0..n {
        let x: Vec<f64> = (0..d).map(|_| rng.random()).collect();
        opt.tell(&x, f(&x)).unwrap();
    }
    let exec = Local::with_threads(threads).unwrap();
    for _ in 1..iters {
        let t0 = Instant::now();
        let batch = opt.ask_with(cfg.batch_size, &exec).unwrap();
        let t = opt.state().timings.last().unwrap();
        println!(
            "iteration at {} obs: wall {:.2}s (Gibbs cpu {:.2}s, acq cpu {:.2}s, max leaf {:.3}s)",
            opt.n_obs(),
            t0.elapsed().as_secs_f64(),
            t.gibbs_cpu_s,
            t.acq_cpu_s,
            t.leaf_task_s.iter().copied().fold(0.0, f64::max)
        );
        for x in &batch {
            opt.tell(x, f(x)).unwrap();
        }
    }
    let t0 = Instant::now();
    let batch = opt.ask_with(cfg.batch_size, &exec).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let t = opt.state().timings.last().unwrap();
    let sizes = &t.leaf_sizes;
    println!(
        "leaf sizes: mean {:.1}, max {}, total {} (with overlap)",
        sizes.iter().sum::<usize>() as f64 / sizes.len() as f64,
        sizes.iter().max().unwrap_or(&0),
        sizes.iter().sum::<usize>()
    );
    println!(
        "{leaf_kernel:?} (L={}) n={n} d={d} N_p={} S={} eps={} B={} threads={threads}: {} leaves, batch {} | wall {wall:.2}s = partition {:.2}s + leaves {:.2}s (Gibbs cpu {:.2}s, acq cpu {:.2}s, max leaf {:.3}s) + sync/filter {:.2}s",
        cfg.n_layers, cfg.max_leaves, cfg.split_threshold, cfg.leaf_overlap, cfg.batch_size,
        t.n_leaves, batch.len(), t.partition_s, t.leaves_wall_s, t.gibbs_cpu_s, t.acq_cpu_s,
        t.leaf_task_s.iter().copied().fold(0.0, f64::max), t.filter_s
    );
    let _ = opt.n_obs();
}
