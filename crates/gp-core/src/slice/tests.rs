//! Slice-sampler tests against distributions with known moments, quantiles and CDFs.
//!
//! Two kinds of check, each with a tolerance derived from the sample size:
//! * many *independent* chains, all started from the same poor point and run for a few sweeps,
//!   give independent draws whose empirical CDF is compared with the exact one
//!   (Kolmogorov–Smirnov, asymptotic critical value at level 1e-3: `1.949 / √n`), or whose
//!   sample quantiles are compared with the exact ones;
//! * one long chain tests ergodic averages; its Monte Carlo standard errors come from batch
//!   means (30 batches), so autocorrelation is accounted for, and the bound is 4.5 standard
//!   errors (two-sided t with 29 df: p ≈ 1e-4).

// Index loops mirror the formulas (H x, KKT per coordinate) more plainly than iterators.
#![allow(clippy::needless_range_loop)]

use super::*;
use crate::stats::{norm_cdf, norm_pdf, norm_quantile};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const FREE: (f64, f64) = (f64::NEG_INFINITY, f64::INFINITY);

/// Batch-means estimate of `E[h]` and its standard error from a chain.
fn batch_mean(values: &[f64]) -> (f64, f64) {
    let n_batches = 30;
    let b = values.len() / n_batches;
    let means: Vec<f64> = (0..n_batches)
        .map(|k| values[k * b..(k + 1) * b].iter().sum::<f64>() / b as f64)
        .collect();
    let m = means.iter().sum::<f64>() / n_batches as f64;
    let var = means.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n_batches - 1) as f64;
    (m, (var / n_batches as f64).sqrt())
}

fn assert_close_se(what: &str, values: &[f64], expected: f64) {
    let (m, se) = batch_mean(values);
    assert!(
        (m - expected).abs() <= 4.5 * se,
        "{what}: chain average {m} vs exact {expected} (batch-means s.e. {se})"
    );
}

/// Final states of `n_chains` independent chains of `sweeps` sweeps each, all from `x0`.
fn independent_draws(
    log_density: &mut dyn FnMut(&[f64]) -> f64,
    x0: &[f64],
    bounds: &[(f64, f64)],
    widths: &[f64],
    n_chains: usize,
    sweeps: usize,
    seed: u64,
) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n_chains)
        .map(|_| {
            slice_sample(log_density, x0, bounds, widths, 1, sweeps - 1, 1, &mut rng)
                .unwrap()
                .pop()
                .unwrap()
        })
        .collect()
}

fn ks_statistic(mut xs: Vec<f64>, cdf: impl Fn(f64) -> f64) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len() as f64;
    xs.iter()
        .enumerate()
        .map(|(i, &x)| {
            let c = cdf(x);
            (c - i as f64 / n).abs().max(((i + 1) as f64 / n - c).abs())
        })
        .fold(0.0, f64::max)
}

/// Gamma(shape 3, rate 2): CDF `1 − e^{−bx}(1 + bx + (bx)²/2)`, mean 1.5, variance 0.75.
fn gamma32(x: &[f64]) -> f64 {
    if x[0] <= 0.0 {
        f64::NEG_INFINITY
    } else {
        2.0 * x[0].ln() - 2.0 * x[0]
    }
}

#[test]
fn gamma_independent_chains_pass_ks() {
    let n = 2000;
    // Start far in the right tail (mean 1.5, sd 0.87): convergence is part of what is tested.
    let draws = independent_draws(
        &mut gamma32,
        &[8.0],
        &[(0.0, f64::INFINITY)],
        &[1.0],
        n,
        15,
        3,
    );
    let cdf = |x: f64| 1.0 - (-2.0 * x).exp() * (1.0 + 2.0 * x + 2.0 * x * x);
    let d = ks_statistic(draws.iter().map(|v| v[0]).collect(), cdf);
    assert!(d < 1.949 / (n as f64).sqrt(), "KS statistic {d}");
}

#[test]
fn gamma_long_chain_moments() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let s = slice_sample(
        &mut gamma32,
        &[0.01],
        &[FREE],
        &[0.5],
        6000,
        50,
        1,
        &mut rng,
    )
    .unwrap();
    let x: Vec<f64> = s.iter().map(|v| v[0]).collect();
    assert!(x.iter().all(|&v| v > 0.0));
    assert_close_se("mean", &x, 1.5);
    let sq: Vec<f64> = x.iter().map(|v| (v - 1.5) * (v - 1.5)).collect();
    assert_close_se("variance", &sq, 0.75);
}

/// Normal–normal conjugate model: μ ~ N(0, 2²), y_i | μ ~ N(μ, 1). The posterior is normal with
/// precision 1/4 + n and mean Σy / (1/4 + n).
#[test]
fn normal_normal_posterior_quantiles() {
    let y = [1.3, 0.4, 2.1, 1.7, 0.9];
    let prec = 0.25 + y.len() as f64;
    let post_mean = y.iter().sum::<f64>() / prec;
    let post_sd = (1.0 / prec).sqrt();
    let mut log_post = |m: &[f64]| {
        -0.5 * m[0] * m[0] / 4.0 - 0.5 * y.iter().map(|v| (v - m[0]).powi(2)).sum::<f64>()
    };
    let n = 2000;
    let draws = independent_draws(&mut log_post, &[-3.0], &[FREE], &[2.0], n, 12, 5);
    let mut xs: Vec<f64> = draws.iter().map(|v| v[0]).collect();
    xs.sort_by(f64::total_cmp);
    for p in [0.05, 0.25, 0.5, 0.75, 0.95] {
        let exact = post_mean + post_sd * norm_quantile(p);
        let sample = xs[(p * n as f64) as usize];
        // Asymptotic s.e. of a sample quantile: sqrt(p(1−p)/n) / density at the quantile.
        let se = (p * (1.0 - p) / n as f64).sqrt() / (norm_pdf(norm_quantile(p)) / post_sd);
        assert!(
            (sample - exact).abs() < 4.5 * se,
            "p = {p}: sample quantile {sample} vs exact {exact} (s.e. {se})"
        );
    }
    let d = ks_statistic(xs, |x| norm_cdf((x - post_mean) / post_sd));
    assert!(d < 1.949 / (n as f64).sqrt(), "KS statistic {d}");
}

/// Bivariate normal, means (1, −2), sds (1, 2), correlation 0.8: coordinate-wise updates must
/// reproduce the joint law, including the correlation.
#[test]
fn correlated_gaussian_2d() {
    let (m1, m2, s1, s2, rho) = (1.0, -2.0, 1.0, 2.0, 0.8);
    let mut log_density = |x: &[f64]| {
        let (u, v) = ((x[0] - m1) / s1, (x[1] - m2) / s2);
        -(u * u - 2.0 * rho * u * v + v * v) / (2.0 * (1.0 - rho * rho))
    };
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let s = slice_sample(
        &mut log_density,
        &[5.0, 5.0],
        &[FREE; 2],
        &[1.0, 2.0],
        15_000,
        100,
        1,
        &mut rng,
    )
    .unwrap();
    let col = |k: usize| s.iter().map(|v| v[k]).collect::<Vec<_>>();
    assert_close_se("mean 1", &col(0), m1);
    assert_close_se("mean 2", &col(1), m2);
    let sq1: Vec<f64> = s.iter().map(|v| (v[0] - m1).powi(2)).collect();
    let sq2: Vec<f64> = s.iter().map(|v| (v[1] - m2).powi(2)).collect();
    let cross: Vec<f64> = s.iter().map(|v| (v[0] - m1) * (v[1] - m2)).collect();
    assert_close_se("var 1", &sq1, s1 * s1);
    assert_close_se("var 2", &sq2, s2 * s2);
    assert_close_se("cov", &cross, rho * s1 * s2);
}

/// N(0, 1) restricted to the box [−0.5, 0.3] through the bounds alone (the density itself is
/// not truncated): every draw stays inside and the truncated-normal CDF is matched.
#[test]
fn bounds_truncate_the_support() {
    let (a, b) = (-0.5, 0.3);
    let mut log_density = |x: &[f64]| -0.5 * x[0] * x[0];
    let n = 2000;
    let draws = independent_draws(&mut log_density, &[0.29], &[(a, b)], &[3.0], n, 5, 8);
    let xs: Vec<f64> = draws.iter().map(|v| v[0]).collect();
    assert!(xs.iter().all(|&v| (a..=b).contains(&v)));
    let z = norm_cdf(b) - norm_cdf(a);
    let d = ks_statistic(xs, |x| (norm_cdf(x) - norm_cdf(a)) / z);
    assert!(d < 1.949 / (n as f64).sqrt(), "KS statistic {d}");
}

#[test]
fn schedule_and_reproducibility() {
    let mut calls = 0;
    let mut log_density = |x: &[f64]| {
        calls += 1;
        -0.5 * (x[0] * x[0] + x[1] * x[1])
    };
    let mut r1 = ChaCha8Rng::seed_from_u64(99);
    let a = slice_sample(
        &mut log_density,
        &[0.0, 0.0],
        &[FREE; 2],
        &[1.0; 2],
        10,
        150,
        3,
        &mut r1,
    )
    .unwrap();
    assert_eq!(a.len(), 10);
    // 180 sweeps × 2 coordinates, each at least 3 evaluations (two interval ends + one draw).
    assert!(calls >= 180 * 2 * 3);
    let mut log_density = |x: &[f64]| -0.5 * (x[0] * x[0] + x[1] * x[1]);
    let mut r2 = ChaCha8Rng::seed_from_u64(99);
    let b = slice_sample(
        &mut log_density,
        &[0.0, 0.0],
        &[FREE; 2],
        &[1.0; 2],
        10,
        150,
        3,
        &mut r2,
    )
    .unwrap();
    assert_eq!(a, b);
    // Consecutive kept states differ (the chain moves).
    assert!(a.windows(2).all(|w| w[0] != w[1]));
}

#[test]
fn nan_density_is_outside_the_support() {
    // Exponential(1) written so that the negative half-line gives NaN (sqrt of a negative).
    let mut log_density = |x: &[f64]| -x[0] + 0.0 * x[0].sqrt();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let s = slice_sample(
        &mut log_density,
        &[1.0],
        &[FREE],
        &[2.0],
        6000,
        20,
        1,
        &mut rng,
    )
    .unwrap();
    let x: Vec<f64> = s.iter().map(|v| v[0]).collect();
    assert!(x.iter().all(|&v| v >= 0.0));
    assert_close_se("mean", &x, 1.0);
}

#[test]
fn bad_inputs_are_errors() {
    let mut ld = |x: &[f64]| -x[0] * x[0];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let b = [(-1.0, 1.0)];
    assert!(matches!(
        slice_sample(
            &mut ld,
            &[0.0],
            &[(-1.0, 1.0); 2],
            &[1.0],
            1,
            0,
            1,
            &mut rng
        ),
        Err(GpError::DimensionMismatch { .. })
    ));
    assert!(slice_sample(&mut ld, &[0.0], &b, &[0.0], 1, 0, 1, &mut rng).is_err());
    assert!(slice_sample(&mut ld, &[0.0], &b, &[1.0], 1, 0, 0, &mut rng).is_err());
    assert!(slice_sample(&mut ld, &[2.0], &b, &[1.0], 1, 0, 1, &mut rng).is_err());
    assert!(slice_sample(&mut ld, &[0.0], &[(1.0, -1.0)], &[1.0], 1, 0, 1, &mut rng).is_err());
    let mut bad = |_: &[f64]| f64::NEG_INFINITY;
    assert!(matches!(
        slice_sample(&mut bad, &[0.0], &b, &[1.0], 1, 0, 1, &mut rng),
        Err(GpError::Numerical { .. })
    ));
}
