//! Objective evaluation speed: one call of push-3D, push-14D and rover-60D, and batches of
//! push-14D evaluated with rayon on 1 and 2 threads (EBO evaluates batches of 100).
//!
//! Inputs are seeded uniform points of each box, drawn once, so every run times the same
//! actions. Results feed `docs/performance-sims.md`.

use bo_acquisition::objective::{from_unit, Objective};
use bo_benchmarks::prelude::*;
use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::hint::black_box;

fn points(obj: &dyn Objective, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let bounds = obj.bounds();
    (0..n)
        .map(|_| {
            let u: Vec<f64> = (0..obj.dim()).map(|_| rng.random::<f64>()).collect();
            from_unit(&bounds, &u)
        })
        .collect()
}

/// Cycles through a fixed set of inputs so one timing averages over many actions.
fn bench_single(c: &mut Criterion, label: &str, obj: &dyn Objective) {
    let xs = points(obj, 64, 1);
    let mut i = 0;
    c.bench_function(label, |b| {
        b.iter_batched(
            || {
                i = (i + 1) % xs.len();
                &xs[i]
            },
            |x| black_box(obj.eval(black_box(x)).ok()),
            BatchSize::SmallInput,
        )
    });
}

fn single_evaluations(c: &mut Criterion) {
    bench_single(c, "eval/push3", &push3([2.0, 1.0]).expect("finite goal"));
    bench_single(c, "eval/push14", &push14());
    bench_single(c, "eval/rover60", &Rover60::new());
}

fn batch_evaluations(c: &mut Criterion) {
    let obj = push14();
    let batch = points(&obj, 100, 2);
    let mut group = c.benchmark_group("batch100/push14");
    group.throughput(Throughput::Elements(batch.len() as u64));
    group.sample_size(10);
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        group.bench_function(format!("{threads}-thread"), |b| {
            b.iter(|| {
                pool.install(|| {
                    let ys: Vec<f64> = batch
                        .par_iter()
                        .map(|x| obj.eval(x).unwrap_or(f64::NAN))
                        .collect();
                    black_box(ys)
                })
            })
        });
    }
    group.finish();

    let rover = Rover60::new();
    let batch = points(&rover, 100, 3);
    let mut group = c.benchmark_group("batch100/rover60");
    group.throughput(Throughput::Elements(batch.len() as u64));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        group.bench_function(format!("{threads}-thread"), |b| {
            b.iter(|| {
                pool.install(|| {
                    let ys: Vec<f64> = batch
                        .par_iter()
                        .map(|x| rover.eval(x).unwrap_or(f64::NAN))
                        .collect();
                    black_box(ys)
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, single_evaluations, batch_evaluations);
criterion_main!(benches);
