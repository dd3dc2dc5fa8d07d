//! Times one BO selection (MES-G with K = 100 and K = 1, EI, and with the feature
//! `entropy-baselines` PES and ES) on a 6-D problem with 50 observations and 10 000 candidates,
//! and breaks MES-G(100) into its stages:
//! `cargo run --release -p bo-acquisition --example selection_time [--features entropy-baselines]`.
//! (The criterion version is `benches/benches/acquisition.rs`.)

mod support;

use bo_acquisition::acquisition::{mes, Ensemble};
use bo_acquisition::max_value::{GumbelSampler, MeanFieldCdf};
use bo_acquisition::optimize::{maximize, uniform_points, AcqOptimizerConfig};
use bo_acquisition::{BoConfig, BoOptimizer, Method, ProblemSpec};
use faer::Mat;
use gp_core::{ExactGp, FitOptions, SeArd, VarianceMode};
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn objective(p: &[f64]) -> f64 {
    p.iter()
        .enumerate()
        .map(|(j, &v)| (3.0 * v + j as f64).sin())
        .sum()
}

fn main() {
    let d = 6;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let pts: Vec<Vec<f64>> = (0..50)
        .map(|_| (0..d).map(|_| rng.random()).collect())
        .collect();
    let mut methods = vec![
        Method::MesGumbel { k: 100 },
        Method::MesGumbel { k: 1 },
        Method::Ei,
    ];
    // SKIP_ENTROPY=1 leaves out the (slow) PES/ES timings.
    if cfg!(feature = "entropy-baselines") && std::env::var_os("SKIP_ENTROPY").is_none() {
        methods.extend([Method::Pes { k: 1 }, Method::Pes { k: 10 }, Method::Es]);
    }
    for method in methods {
        let spec = ProblemSpec {
            name: "smooth-6d".into(),
            bounds: vec![(0.0, 1.0); d],
        };
        let mut cfg = BoConfig::new(method, d);
        cfg.n_init = 50;
        cfg.noise_var = 1e-3;
        let mut opt = BoOptimizer::new(spec, cfg).expect("config");
        for p in &pts {
            opt.tell(p, objective(p)).expect("tell");
        }
        let reps = if method.is_entropy_baseline() { 1 } else { 10 };
        let start = Instant::now();
        let cpu0 = support::cpu_ns();
        for _ in 0..reps {
            let mut o = opt.clone();
            std::hint::black_box(o.ask().expect("ask"));
        }
        let ms = start.elapsed().as_secs_f64() * 1e3 / reps as f64;
        let cpu_ms = (support::cpu_ns() - cpu0) as f64 / 1e6 / reps as f64;
        println!("{method:?}: {ms:.1} ms wall, {cpu_ms:.1} ms CPU per selection");
    }

    // Stages of one MES-G(100) selection.
    let x = Mat::from_fn(50, d, |i, j| pts[i][j]);
    let y: Vec<f64> = pts.iter().map(|p| objective(p)).collect();
    let kernel = SeArd::isotropic(1.0, 0.3, d).expect("kernel");
    let t = support::cpu_ns();
    let gp = ExactGp::fit(kernel, x.as_ref(), &y, 1e-3, FitOptions::default()).expect("fit");
    let t_fit = support::cpu_ns() - t;
    let unit = vec![(0.0, 1.0); d];
    let cands = uniform_points(&unit, 10_000, &mut rng);
    let y_max = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let t = support::cpu_ns();
    let cdf = MeanFieldCdf::from_model(&gp, VarianceMode::Noisy, cands.as_ref()).expect("cdf");
    let t_cdf = support::cpu_ns() - t;
    let t = support::cpu_ns();
    let sampler = GumbelSampler::default();
    let samples = sampler
        .sample_cdf(&cdf, y_max, 100, &mut rng)
        .expect("samples");
    let t_gumbel = support::cpu_ns() - t;
    let acq = mes(Ensemble::single(&gp, VarianceMode::Noisy), vec![samples]).expect("mes");
    let t = support::cpu_ns();
    let best = maximize(&acq, &unit, &[], &AcqOptimizerConfig::default(), &mut rng).expect("max");
    let t_max = support::cpu_ns() - t;
    std::hint::black_box(best);
    println!(
        "MES-G(100) stages (CPU): GP fit {:.2} ms, mean-field CDF moments {:.2} ms, Gumbel fit \
         + sampling {:.2} ms, candidates + L-BFGS {:.2} ms",
        t_fit as f64 / 1e6,
        t_cdf as f64 / 1e6,
        t_gumbel as f64 / 1e6,
        t_max as f64 / 1e6
    );
}
