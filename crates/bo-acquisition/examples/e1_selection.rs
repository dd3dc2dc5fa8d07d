//! One E1-like MES-G selection (thesis ch. 6 §6.4, Table 6.1's MES-G(100)/MES-G(1)), stage by
//! stage, for instruction counts under callgrind:
//! `cargo run --release -p bo-acquisition --example e1_selection -- K [n_obs] [m] [reps]`
//! (`K` = 100 or 1; defaults 30 observations, 1000 candidates, 3 repetitions), e.g.
//! `RAYON_NUM_THREADS=1 valgrind --tool=callgrind target/release/examples/e1_selection 100`
//! (one pool thread: every stage's work on the stage's own stack) and
//! `callgrind_annotate --inclusive=yes callgrind.out.* | grep stage_`.
//!
//! The problem is E1's (3-D, SE s² = 5, ℓ = 0.0625, noise 0.01², H-fixed with the true
//! hyperparameters); the observations are `n_obs` uniform points of one smooth random function
//! (a 500-feature random-Fourier draw from that GP prior, fixed seed). Every stage is an
//! `#[inline(never)]` function named `stage_*` so callgrind's inclusive counts separate them:
//! the whole `BoOptimizer::ask` (`stage_ask`), then the steps of `select`'s MES-G branch with
//! the same public functions and configuration: GP fit, prediction over `X̂` (mean-field CDF
//! moments), Gumbel fit + K samples, candidate scoring (`values_top_from_moments`) and the
//! local L-BFGS stage (`maximize_from_candidates`), whose acquisition + gradient evaluations
//! are counted.

mod support;

use bo_acquisition::acquisition::{mes, Ensemble, Marginalised, MesScore};
use bo_acquisition::max_value::MeanFieldCdf;
use bo_acquisition::optimize::uniform_points;
use bo_acquisition::{BoConfig, BoOptimizer, Method, ProblemSpec};
use faer::{Mat, MatRef};
use gp_core::Surrogate;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::Ordering::Relaxed;
use support::{e1_config, stage_100_grads, stage_ask, stage_fit, stage_lbfgs, Counting};

/// `f(x) = √(2s²/F) Σ_f cos(ω_f·x + b_f)`, `ω_f ~ N(0, I/ℓ²)`, `b_f ~ U(0, 2π)`: a draw from
/// (an F-feature approximation of) the E1 GP prior.
struct RandomFunction {
    omega: Vec<[f64; 3]>,
    phase: Vec<f64>,
    scale: f64,
}

impl RandomFunction {
    fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let f = 500;
        let normal = |rng: &mut ChaCha8Rng| {
            // Box–Muller.
            let (u, v): (f64, f64) = (rng.random(), rng.random());
            (-2.0 * (1.0 - u).ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let omega = (0..f)
            .map(|_| [0, 1, 2].map(|_| normal(&mut rng) / 0.0625))
            .collect();
        let phase = (0..f)
            .map(|_| std::f64::consts::TAU * rng.random::<f64>())
            .collect();
        Self {
            omega,
            phase,
            scale: (2.0 * 5.0 / f as f64).sqrt(),
        }
    }

    fn eval(&self, x: &[f64]) -> f64 {
        let s: f64 = self
            .omega
            .iter()
            .zip(&self.phase)
            .map(|(w, b)| (w[0] * x[0] + w[1] * x[1] + w[2] * x[2] + b).cos())
            .sum();
        self.scale * s
    }
}

#[inline(never)]
fn stage_predict(ens: &Ensemble<'_>, cands: MatRef<'_, f64>) -> MeanFieldCdf {
    MeanFieldCdf::from_member(ens, 0, cands).expect("cdf")
}

#[inline(never)]
fn stage_gumbel(cfg: &BoConfig, cdf: &MeanFieldCdf, y_max: f64, k: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    cfg.gumbel
        .sample_cdf(cdf, y_max, k, &mut rng)
        .expect("gumbel")
}

#[inline(never)]
fn stage_scoring(
    acq: &Marginalised<'_, MesScore>,
    moments: &[(Vec<f64>, Vec<f64>)],
    top: usize,
) -> Vec<f64> {
    acq.values_top_from_moments(moments, top).expect("top")
}

fn main() {
    // Everything on the pool's threads (RAYON_NUM_THREADS of them): with one thread, nested
    // parallel loops run inline, so callgrind's inclusive counts per stage are complete.
    rayon::ThreadPoolBuilder::new()
        .build()
        .expect("thread pool")
        .install(run);
}

fn run() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("numeric arguments: K [n_obs] [m] [reps]"))
        .collect();
    let k = args.first().copied().unwrap_or(100);
    let n = args.get(1).copied().unwrap_or(30);
    let m = args.get(2).copied().unwrap_or(1000);
    let reps = args.get(3).copied().unwrap_or(3);
    let f = RandomFunction::new(7);
    let mut prng = ChaCha8Rng::seed_from_u64(13);
    let pts: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..3).map(|_| prng.random()).collect())
        .collect();
    let y: Vec<f64> = pts.iter().map(|p| f.eval(p)).collect();
    let cfg = e1_config(Method::MesGumbel { k }, m);

    // The whole selection through the loop's public path.
    let spec = ProblemSpec {
        name: "e1-like".into(),
        bounds: vec![(0.0, 1.0); 3],
    };
    let mut opt = BoOptimizer::new(spec, cfg.clone()).expect("config");
    for (p, &v) in pts.iter().zip(&y) {
        opt.tell(p, v).expect("tell");
    }
    let c0 = support::cpu_ns();
    let mut sel = Vec::new();
    for _ in 0..reps {
        sel = stage_ask(&opt);
    }
    let ask_ms = (support::cpu_ns() - c0) as f64 / 1e6 / reps as f64;

    // The same steps one by one (`select`'s MES-G branch).
    let x = Mat::from_fn(n, 3, |i, j| pts[i][j]);
    let y_max = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut crng = ChaCha8Rng::seed_from_u64(5);
    let unit = vec![(0.0, 1.0); 3];
    let random = uniform_points(&unit, m, &mut crng);
    let cands = Mat::from_fn(
        m + n,
        3,
        |i, j| if i < m { random[(i, j)] } else { x[(i - m, j)] },
    );
    let (mut grads, mut values, mut best) = (0, 0, None);
    for _ in 0..reps {
        let gp = stage_fit(&cfg, x.as_ref(), &y);
        let ens = Ensemble::single(&gp as &dyn Surrogate, cfg.mode);
        let cdf = stage_predict(&ens, cands.as_ref());
        let samples = stage_gumbel(&cfg, &cdf, y_max, k);
        let moments = vec![cdf.into_parts()];
        let acq = mes(ens, vec![samples]).expect("mes");
        let top = cfg.optimizer.n_local_starts.max(1);
        let vals = stage_scoring(&acq, &moments, top);
        let counting = Counting::new(&acq);
        let b = stage_lbfgs(&counting, &cfg, cands.as_ref(), &vals);
        grads = counting.grads.load(Relaxed);
        values = counting.values.load(Relaxed);
        std::hint::black_box(stage_100_grads(&acq, &b.x));
        best = Some(b);
    }
    let best = best.expect("reps ≥ 1");
    println!(
        "K = {k}, n = {n}, m = {m}: ask {ask_ms:.3} ms CPU (mean of {reps}); selected {sel:.15?}; \
         L-BFGS: {grads} value_grad + {values} value calls, maximum {:.15?} value {:.6e}",
        best.x, best.value
    );
}
