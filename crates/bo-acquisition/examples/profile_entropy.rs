//! Profiles one MES-R(K) and one PES(K) selection at the E1 quick sizes of the Chapter 6
//! reproduction (3-D, SE s² = 5, ℓ = 0.0625, noise 0.01², n observations, 1000 candidates and
//! 1000 random features per posterior sample) and breaks them into stages:
//! `cargo run --release -p bo-acquisition --features entropy-baselines --example profile_entropy [n] [K]`.
//! Times are CPU (all threads) and wall.

mod support;

use bo_acquisition::acquisition::{mes, Ensemble};
use bo_acquisition::max_value::{MaxValueSampler, RffMaxSampler, SampleContext};
use bo_acquisition::optimize::{maximize, AcqOptimizerConfig};
use bo_acquisition::{BoConfig, BoOptimizer, Method, ProblemSpec};
use faer::Mat;
use gp_core::{ExactGp, FitOptions, SeArd, VarianceMode};
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// Runs `f`, printing its wall and CPU milliseconds under `label`.
fn timed<T>(label: &str, f: impl FnOnce() -> T) -> T {
    let (w, c) = (Instant::now(), support::cpu_ns());
    let out = f();
    println!(
        "{label}: {:.1} ms wall, {:.1} ms CPU",
        w.elapsed().as_secs_f64() * 1e3,
        (support::cpu_ns() - c) as f64 / 1e6
    );
    out
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(20);
    let k = args.get(1).copied().unwrap_or(100);
    let (d, m) = (3, 1000);
    let noise_var = 1e-4;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let pts: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| rng.random()).collect())
        .collect();
    let kernel = SeArd::isotropic(5.0, 0.0625, d).expect("kernel");
    let unit = vec![(0.0, 1.0); d];

    // Whole selections through the loop, as the E1 runner configures them.
    let mut methods = vec![Method::MesRff { k }];
    if cfg!(feature = "entropy-baselines") {
        methods.push(Method::Pes { k });
    }
    for method in methods {
        let spec = ProblemSpec {
            name: "smooth-3d".into(),
            bounds: unit.clone(),
        };
        let mut cfg = BoConfig::new(method, d);
        cfg.kernel = kernel.clone();
        cfg.noise_var = noise_var;
        cfg.n_init = n;
        cfg.n_candidates = m;
        cfg.optimizer.n_random = m;
        cfg.rff.optimizer.n_random = m;
        cfg.rff.n_features = 1000;
        cfg.entropy.pes_features = 1000;
        let mut opt = BoOptimizer::new(spec, cfg).expect("config");
        for p in &pts {
            opt.tell(p, support::e1_objective(p)).expect("tell");
        }
        timed(&format!("{method:?} whole selection (n = {n})"), || {
            std::hint::black_box(opt.clone().ask().expect("ask"))
        });
    }

    // Stages.
    let x = Mat::from_fn(n, d, |i, j| pts[i][j]);
    let y: Vec<f64> = pts.iter().map(|p| support::e1_objective(p)).collect();
    let gp = ExactGp::fit(kernel, x.as_ref(), &y, noise_var, FitOptions::default()).expect("fit");
    let y_max = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sampler = RffMaxSampler {
        optimizer: AcqOptimizerConfig {
            n_random: m,
            ..Default::default()
        },
        ..Default::default()
    };
    let seeds: Vec<Vec<f64>> = pts.clone();
    let fns = timed(&format!("MES-R: {k} × draw_function"), || {
        (0..k)
            .map(|_| sampler.draw_function(&gp, &mut rng).expect("draw"))
            .collect::<Vec<_>>()
    });
    {
        use bo_acquisition::Acquisition;
        let cands = bo_acquisition::optimize::uniform_points(&unit, m, &mut rng);
        let reps = 20;
        let (w, c) = (Instant::now(), support::cpu_ns());
        for f in fns.iter().take(reps) {
            std::hint::black_box(f.values_many(cands.as_ref()).expect("values"));
        }
        let per = (support::cpu_ns() - c) as f64 / (reps * m * 1000) as f64;
        let wall = w.elapsed().as_secs_f64() * 1e9 / (reps * m * 1000) as f64;
        println!("RFF sample values_many: {per:.2} ns CPU ({wall:.2} ns wall) per point·feature");
        let (w, c) = (Instant::now(), support::cpu_ns());
        for f in fns.iter().take(reps) {
            std::hint::black_box(f.sample().value_many(cands.as_ref()).expect("values"));
        }
        let per = (support::cpu_ns() - c) as f64 / (reps * m * 1000) as f64;
        let wall = w.elapsed().as_secs_f64() * 1e9 / (reps * m * 1000) as f64;
        println!(
            "gp-core RffSample::value_many: {per:.2} ns CPU ({wall:.2} ns wall) per point·feature"
        );
    }
    let maxima = timed(&format!("MES-R: {k} × maximize(sample)"), || {
        fns.iter()
            .map(|f| {
                maximize(f, &unit, &seeds, &sampler.optimizer, &mut rng)
                    .expect("max")
                    .value
            })
            .collect::<Vec<_>>()
    });
    let empty = Mat::<f64>::zeros(0, d);
    let ctx = SampleContext {
        candidates: empty.as_ref(),
        y_max,
        x_obs: x.as_ref(),
        bounds: &unit,
        mode: VarianceMode::Noisy,
    };
    let samples = timed(&format!("MES-R: sampler.sample(K = {k})"), || {
        sampler.sample(&gp, &ctx, k, &mut rng).expect("sample")
    });
    std::hint::black_box((&maxima, &samples));
    let acq = mes(Ensemble::single(&gp, VarianceMode::Noisy), vec![samples]).expect("mes");
    timed("MES-R: maximize(MES acquisition)", || {
        maximize(&acq, &unit, &seeds, &sampler.optimizer, &mut rng).expect("max")
    });

    #[cfg(feature = "entropy-baselines")]
    {
        use bo_acquisition::{Pes, PesConfig};
        let pcfg = PesConfig {
            sampler,
            ..PesConfig::default()
        };
        let stars = timed(&format!("PES: sample_x_stars(K = {k})"), || {
            Pes::sample_x_stars(&gp, &ctx, k, &pcfg, &mut rng).expect("x*")
        });
        let pes = timed("PES: Pes::new (EP per x*)", || {
            Pes::new(&[&gp], vec![stars], y_max, &pcfg).expect("pes")
        });
        use bo_acquisition::Acquisition;
        let cands = bo_acquisition::optimize::uniform_points(&unit, m, &mut rng);
        timed(&format!("PES: values_many({m} candidates)"), || {
            pes.values_many(cands.as_ref()).expect("values")
        });
        let mut g = vec![0.0; d];
        timed("PES: 100 × value_grad", || {
            for i in 0..100 {
                let p: Vec<f64> = (0..d).map(|j| cands[(i, j)]).collect();
                pes.value_grad(&p, &mut g).expect("grad");
            }
        });
        timed("PES: maximize(PES acquisition)", || {
            maximize(&pes, &unit, &seeds, &pcfg.sampler.optimizer, &mut rng).expect("max")
        });
    }
}
