//! gp-core benchmarks (see `docs/performance.md`, written by `cargo xtask bench-report`).
//!
//! Sizes follow the gp-core issue: f64, SE-ARD, d = 10; fit + mean/variance at m = 10 000
//! candidates for n = 1000 / 2000 / 4000; ML-II with d = 6 and 5 restarts for n = 200 / 500;
//! the O(n²) rank-1 append at n = 2000 against a fresh fit; and a dense GEMM that measures the
//! machine's matmul rate, the physical limit the other numbers are compared to. The Cholesky
//! group also times faer's own parallel `llt` next to gp-core's blocked factorisation.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat};
use gp_core::prelude::*;
use gp_core::{fit_ml2, ExactGp, FitOptions, Ml2Options};
use std::hint::black_box;
use strong_priors_benches::uniform_points;

fn targets(x: &Mat<f64>) -> Vec<f64> {
    (0..x.nrows())
        .map(|i| {
            (0..x.ncols())
                .map(|j| (3.0 * x[(i, j)] + j as f64).sin())
                .sum::<f64>()
        })
        .collect()
}

fn kernel(d: usize) -> SeArd {
    SeArd::isotropic(1.0, 0.5, d).expect("valid kernel")
}

fn bench_matmul(c: &mut Criterion) {
    let mut g = c.benchmark_group("matmul");
    g.sample_size(10);
    for n in [1000usize, 2000] {
        let a = uniform_points(n, n, 1);
        let b = uniform_points(n, n, 2);
        let mut out = Mat::zeros(n, n);
        g.bench_with_input(BenchmarkId::new("gemm_f64", n), &n, |bch, _| {
            bch.iter(|| {
                matmul(
                    out.as_mut(),
                    Accum::Replace,
                    a.as_ref(),
                    b.as_ref(),
                    1.0,
                    faer::get_global_parallelism(),
                );
                black_box(out[(0, 0)])
            })
        });
    }
    g.finish();
}

fn bench_kernel(c: &mut Criterion) {
    let mut g = c.benchmark_group("kernel");
    g.sample_size(10);
    let d = 10;
    let a = uniform_points(10_000, d, 3);
    let b = uniform_points(1000, d, 4);
    let k = kernel(d);
    let mut out = Mat::zeros(10_000, 1000);
    g.bench_function("se_ard_cross_10000x1000_d10", |bch| {
        bch.iter(|| {
            k.cross(a.as_ref(), b.as_ref(), out.as_mut());
            black_box(out[(0, 0)])
        })
    });
    let x = vec![0.3; d];
    let y = vec![0.6; d];
    let mut grad = vec![0.0; d];
    g.bench_function("se_ard_eval_grad_a_d10", |bch| {
        bch.iter(|| black_box(k.eval_grad_a(black_box(&x), &y, &mut grad)))
    });
    g.finish();
}

fn bench_cholesky(c: &mut Criterion) {
    let mut g = c.benchmark_group("cholesky");
    g.sample_size(10);
    for n in [1000usize, 2000, 4000] {
        let x = uniform_points(n, 10, 5);
        let mut gram = kernel(10).gram(x.as_ref());
        for i in 0..n {
            gram[(i, i)] += 1e-2;
        }
        g.bench_with_input(BenchmarkId::new("llt", n), &n, |bch, _| {
            bch.iter(|| {
                black_box(
                    gp_core::cholesky::cholesky_with_jitter(gram.clone(), Default::default())
                        .expect("PD"),
                )
            })
        });
        // faer's own parallel `llt` (what gp-core used before its blocked factorisation), for
        // comparison: one copy of the matrix and the factorisation.
        let par = faer::get_global_parallelism();
        let mut scratch =
            MemBuffer::new(cholesky_in_place_scratch::<f64>(n, par, Default::default()));
        g.bench_with_input(BenchmarkId::new("faer_llt", n), &n, |bch, _| {
            bch.iter(|| {
                let mut a = gram.clone();
                cholesky_in_place(
                    a.as_mut(),
                    Default::default(),
                    par,
                    MemStack::new(&mut scratch),
                    Default::default(),
                )
                .expect("PD");
                black_box(a)
            })
        });
    }
    g.finish();
}

fn bench_fit_predict(c: &mut Criterion) {
    let mut g = c.benchmark_group("fit_predict");
    g.sample_size(10);
    let d = 10;
    let cand = uniform_points(10_000, d, 6);
    for n in [1000usize, 2000, 4000] {
        let x = uniform_points(n, d, 7);
        let y = targets(&x);
        g.bench_with_input(
            BenchmarkId::new("fit+predict_many_m10000_d10", n),
            &n,
            |bch, _| {
                bch.iter(|| {
                    let gp = ExactGp::fit(kernel(d), x.as_ref(), &y, 1e-2, FitOptions::default())
                        .expect("fit");
                    black_box(gp.predict_many(cand.as_ref()).expect("predict"))
                })
            },
        );
        let gp = ExactGp::fit(kernel(d), x.as_ref(), &y, 1e-2, FitOptions::default()).expect("fit");
        g.bench_with_input(BenchmarkId::new("fit_only_d10", n), &n, |bch, _| {
            bch.iter(|| {
                black_box(
                    ExactGp::fit(kernel(d), x.as_ref(), &y, 1e-2, FitOptions::default())
                        .expect("fit"),
                )
            })
        });
        g.bench_with_input(
            BenchmarkId::new("predict_many_only_m10000_d10", n),
            &n,
            |bch, _| bch.iter(|| black_box(gp.predict_many(cand.as_ref()).expect("predict"))),
        );
        if n == 1000 {
            let q = vec![0.4; d];
            let (mut dm, mut dv) = (vec![0.0; d], vec![0.0; d]);
            g.bench_function("predict_grad_single_n1000", |bch| {
                bch.iter(|| {
                    black_box(
                        gp.predict_grad(black_box(&q), &mut dm, &mut dv)
                            .expect("grad"),
                    )
                })
            });
        }
    }
    g.finish();
}

fn bench_append(c: &mut Criterion) {
    let mut g = c.benchmark_group("append");
    g.sample_size(10);
    let d = 10;
    let n = 2000;
    let x = uniform_points(n + 1, d, 8);
    let y = targets(&x);
    let x_old = x.as_ref().subrows(0, n).to_owned();
    let gp = ExactGp::fit(
        kernel(d),
        x_old.as_ref(),
        &y[..n],
        1e-2,
        FitOptions::default(),
    )
    .expect("fit");
    let new_x: Vec<f64> = (0..d).map(|j| x[(n, j)]).collect();
    g.bench_function("rank1_append_n2000", |bch| {
        bch.iter_batched(
            || gp.clone(),
            |mut gp| {
                gp.append(&new_x, y[n]).expect("append");
                black_box(gp)
            },
            criterion::BatchSize::LargeInput,
        )
    });
    g.bench_function("fresh_fit_n2001", |bch| {
        bch.iter(|| {
            black_box(
                ExactGp::fit(kernel(d), x.as_ref(), &y, 1e-2, FitOptions::default()).expect("fit"),
            )
        })
    });
    g.finish();
}

fn bench_ml2(c: &mut Criterion) {
    let mut g = c.benchmark_group("ml2");
    g.sample_size(10);
    let d = 6;
    for n in [200usize, 500] {
        let x = uniform_points(n, d, 9);
        let y = targets(&x);
        let opts = Ml2Options {
            restarts: 5,
            ..Default::default()
        };
        g.bench_with_input(BenchmarkId::new("fit_ml2_d6_5restarts", n), &n, |bch, _| {
            bch.iter(|| {
                black_box(
                    fit_ml2(
                        kernel(d),
                        x.as_ref(),
                        &y,
                        1e-2,
                        FitOptions::default(),
                        &opts,
                    )
                    .expect("ml2"),
                )
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_matmul,
    bench_kernel,
    bench_cholesky,
    bench_fit_predict,
    bench_append,
    bench_ml2
);
criterion_main!(benches);
