//! ebo-ensemble benchmarks: one leaf Gibbs sweep (ch. 8 §3.4, the joint (z, k) sampler on one
//! leaf of 100, S = 150 and 400 points in 14-D, 400 being an E6 leaf once N_p binds; exact
//! Laplace and, at S = 150, the TileCoding TileGP with L = 100), one whole EBO iteration at
//! a medium size (3000 observations in 14-D, push-14 configuration with N_p = 200, B = 100:
//! partition, leaves, sync and filter), and issue #5's large iteration: 30 000 observations
//! in 14-D with N_p = 1000, S = 150, ε = 0, B = 100 (target: under 30 s on the 2-core
//! machine; 10 flat samples, so the group takes several minutes).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, SamplingMode};
use ebo_ensemble::gibbs::{leaf_gibbs, prior_draw};
use ebo_ensemble::rng::{stream, Purpose};
use ebo_ensemble::{BatchOptimizer, EboConfig, EboOptimizer, LeafKernel, Local};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Duration;

const D: usize = 14;

fn data(n: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..D).map(|_| rng.random::<f64>()).collect())
        .collect();
    let y = x
        .iter()
        .map(|p| (0..D).map(|j| (3.0 * p[j] + j as f64).sin()).sum::<f64>())
        .collect();
    (x, y)
}

fn bench_gibbs_sweep(c: &mut Criterion) {
    let mut g = c.benchmark_group("ebo_gibbs");
    g.sample_size(10);
    for n in [100usize, 150, 400] {
        let (x, y) = data(n, 1);
        let flat: Vec<f64> = x.concat();
        let cfg = EboConfig {
            gibbs_sweeps: 1,
            ..EboConfig::push14()
        };
        let (z0, k0) = prior_draw(D, &cfg, &mut stream(0, 0, 0, Purpose::Prior));
        g.bench_with_input(BenchmarkId::new("one_sweep_14d", n), &n, |b, _| {
            b.iter(|| {
                let mut rng = stream(1, 1, 0, Purpose::Leaf);
                black_box(leaf_gibbs(&flat, D, &y, &z0, &k0, &cfg, &mut rng).unwrap())
            })
        });
        if n == 150 {
            // The same sweep on the TileCoding TileGP back-end (§3.3, L = 100 layers, one k_d
            // shared by the layers), same leaf, same start.
            let tile = EboConfig {
                leaf_kernel: LeafKernel::TileCoding,
                n_layers: 100,
                ..cfg.clone()
            };
            g.bench_with_input(
                BenchmarkId::new("one_sweep_14d_tile_coding", n),
                &n,
                |b, _| {
                    b.iter(|| {
                        let mut rng = stream(1, 1, 0, Purpose::Leaf);
                        black_box(leaf_gibbs(&flat, D, &y, &z0, &k0, &tile, &mut rng).unwrap())
                    })
                },
            );
        }
    }
    g.finish();
}

fn bench_iteration(c: &mut Criterion) {
    let mut g = c.benchmark_group("ebo_iteration");
    g.sample_size(10);
    let n = 3000;
    let (x, y) = data(n, 2);
    let bounds = vec![(0.0, 1.0); D];
    let mut base = EboOptimizer::new(bounds, EboConfig::push14()).unwrap();
    for (p, v) in x.iter().zip(&y) {
        base.tell(p, *v).unwrap();
    }
    let local = Local::new();
    g.bench_with_input(BenchmarkId::new("push14_cfg_B100", n), &n, |b, _| {
        b.iter(|| {
            let mut o = base.clone();
            black_box(o.ask_with(100, &local).unwrap())
        })
    });
    g.finish();
}

fn bench_iteration_30k(c: &mut Criterion) {
    let mut g = c.benchmark_group("ebo_iteration_30k");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(1))
        .measurement_time(Duration::from_secs(1));
    let n = 30_000;
    let (x, y) = data(n, 2);
    let cfg = EboConfig {
        max_leaves: 1000,
        split_threshold: 150,
        leaf_overlap: 0.0,
        ..EboConfig::push14()
    };
    let mut base = EboOptimizer::new(vec![(0.0, 1.0); D], cfg).unwrap();
    for (p, v) in x.iter().zip(&y) {
        base.tell(p, *v).unwrap();
    }
    let local = Local::new();
    g.bench_with_input(BenchmarkId::new("np1000_s150_eps0_B100", n), &n, |b, _| {
        b.iter(|| {
            let mut o = base.clone();
            black_box(o.ask_with(100, &local).unwrap())
        })
    });
    g.finish();
}

criterion_group!(
    benches,
    bench_gibbs_sweep,
    bench_iteration,
    bench_iteration_30k
);
criterion_main!(benches);
