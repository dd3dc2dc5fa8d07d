//! bo-acquisition benchmarks: one BO selection (acquisition preparation + optimisation,
//! thesis ch. 6 §6.4) on a 6-D problem with 50 observations and 10 000 candidates, for MES-G
//! with K = 100 (issue 3 target: ≤ 20 ms on the 2-core machine) and for EI (Table 6.1 ratio
//! MES-G(100)/EI ≤ 2.5). The objective is a smooth 6-D test function on the unit cube
//! (Hartmann-6-like scale), so the bench does not depend on bo-benchmarks. Also one MES-R
//! selection (K = 100 and 10) at the E1 quick sizes (`bench_mes_r`), and MES-G(100), MES-G(1)
//! and EI at the E1 quick sizes (`bench_selection_e1`, the Table 6.1 ratio where EI is cheapest).

use bo_acquisition::{BoConfig, BoOptimizer, Method, ProblemSpec};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;
use strong_priors_benches::uniform_points;

fn objective(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(j, &v)| (3.0 * v + j as f64).sin() * (-(v - 0.4).powi(2)).exp())
        .sum()
}

/// An optimiser of `method` holding 50 observations of the 6-D objective.
fn optimiser(method: Method) -> BoOptimizer {
    let d = 6;
    let spec = ProblemSpec {
        name: "smooth-6d".into(),
        bounds: vec![(0.0, 1.0); d],
    };
    let mut cfg = BoConfig::new(method, d);
    cfg.n_init = 50;
    cfg.noise_var = 1e-3;
    let mut opt = BoOptimizer::new(spec, cfg).expect("valid config");
    let x = uniform_points(50, d, 11);
    for i in 0..50 {
        let p: Vec<f64> = (0..d).map(|j| x[(i, j)]).collect();
        opt.tell(&p, objective(&p)).expect("in-bounds point");
    }
    opt
}

fn bench_selection(c: &mut Criterion) {
    let mut g = c.benchmark_group("bo_selection_6d_n50_m10000");
    g.sample_size(10);
    for (name, method) in [
        ("mes_g_k100", Method::MesGumbel { k: 100 }),
        ("mes_g_k1", Method::MesGumbel { k: 1 }),
        ("ei", Method::Ei),
    ] {
        let opt = optimiser(method);
        g.bench_with_input(BenchmarkId::new(name, 50), &50, |b, _| {
            b.iter(|| {
                let mut o = opt.clone();
                black_box(o.ask().expect("selection"))
            })
        });
    }
    g.finish();
}

/// One MES-R(K) selection at the E1 quick sizes of the ch. 6 reproduction (3-D, SE s² = 5,
/// ℓ = 0.0625, noise 0.01², 20 observations, 1000 candidates, 1000 random features per
/// posterior sample): K fresh-basis samples, each maximised (1000 candidates + L-BFGS), then
/// the MES optimisation. The stages are broken down by
/// `cargo run --release -p bo-acquisition --features entropy-baselines --example profile_entropy`.
fn bench_mes_r(c: &mut Criterion) {
    let d = 3;
    let mut g = c.benchmark_group("bo_selection_3d_n20_m1000_mes_r");
    g.sample_size(10);
    for k in [100, 10] {
        let spec = ProblemSpec {
            name: "smooth-3d".into(),
            bounds: vec![(0.0, 1.0); d],
        };
        let mut cfg = BoConfig::new(Method::MesRff { k }, d);
        cfg.kernel = gp_core::SeArd::isotropic(5.0, 0.0625, d).expect("kernel");
        cfg.noise_var = 1e-4;
        cfg.n_init = 20;
        cfg.n_candidates = 1000;
        cfg.optimizer.n_random = 1000;
        cfg.rff.optimizer.n_random = 1000;
        let mut opt = BoOptimizer::new(spec, cfg).expect("valid config");
        let x = uniform_points(20, d, 13);
        for i in 0..20 {
            let p: Vec<f64> = (0..d).map(|j| x[(i, j)]).collect();
            opt.tell(&p, objective(&p)).expect("in-bounds point");
        }
        g.bench_with_input(BenchmarkId::new("mes_r", k), &k, |b, _| {
            b.iter(|| {
                let mut o = opt.clone();
                black_box(o.ask().expect("selection"))
            })
        });
    }
    g.finish();
}

/// The Table 6.1 comparison at the E1 quick sizes of the ch. 6 reproduction (3-D, SE s² = 5,
/// ℓ = 0.0625, noise 0.01², 20 observations, 1000 candidates): one MES-G(100), MES-G(1) and EI
/// selection. Here EI is so cheap that MES-G's per-candidate sum over the K samples and the
/// Gumbel fit decide the ratio. Broken into stages by
/// `cargo run --release -p bo-acquisition --example profile_mes e1`.
fn bench_selection_e1(c: &mut Criterion) {
    let d = 3;
    let mut g = c.benchmark_group("bo_selection_3d_n20_m1000");
    g.sample_size(20);
    for (name, method) in [
        ("mes_g_k100", Method::MesGumbel { k: 100 }),
        ("mes_g_k1", Method::MesGumbel { k: 1 }),
        ("ei", Method::Ei),
    ] {
        let spec = ProblemSpec {
            name: "smooth-3d".into(),
            bounds: vec![(0.0, 1.0); d],
        };
        let mut cfg = BoConfig::new(method, d);
        cfg.kernel = gp_core::SeArd::isotropic(5.0, 0.0625, d).expect("kernel");
        cfg.noise_var = 1e-4;
        cfg.n_init = 20;
        cfg.n_candidates = 1000;
        cfg.optimizer.n_random = 1000;
        let mut opt = BoOptimizer::new(spec, cfg).expect("valid config");
        let x = uniform_points(20, d, 13);
        for i in 0..20 {
            let p: Vec<f64> = (0..d).map(|j| x[(i, j)]).collect();
            opt.tell(&p, e1_objective(&p)).expect("in-bounds point");
        }
        g.bench_with_input(BenchmarkId::new(name, 20), &20, |b, _| {
            b.iter(|| {
                let mut o = opt.clone();
                black_box(o.ask().expect("selection"))
            })
        });
    }
    g.finish();
}

/// A 3-D test function on the scale of the E1 GP draws (s² = 5, short lengthscale).
fn e1_objective(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(j, &v)| 2.0 * (9.0 * v + j as f64).sin())
        .sum()
}

criterion_group!(benches, bench_selection, bench_selection_e1, bench_mes_r);
criterion_main!(benches);
