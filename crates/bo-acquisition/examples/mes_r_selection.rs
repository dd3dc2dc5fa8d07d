//! The cost of one E1-like MES-R(K) selection as a function of `K` (thesis ch. 6 §2.6(d);
//! Table 6.1 needs MES-R(100)/MES-R(1) ≥ 20, roughly linear in `K`):
//! `cargo run --release -p bo-acquisition --example mes_r_selection -- [n_obs] [m] [reps] [K…]`
//! (defaults 100 observations, 10 000 candidates, 3 repetitions, K = 1 10 100). Per `K`: the
//! minimum CPU (all threads) and wall time of the whole `BoOptimizer::ask`, and of its two
//! stages through the same public functions: the `K` max-value samples
//! (`RffMaxSampler::sample`: per sample a fresh 1000-feature basis maximised by the §6.2
//! optimiser) and the maximisation of MES over `m` fresh candidates; then the ratios to `K = 1`.
//!
//! The problem is E1's (3-D, SE s² = 5, ℓ = 0.0625, noise 0.01², H-fixed with the true
//! hyperparameters) on `n_obs` uniform points of a smooth test function.

mod support;

use bo_acquisition::acquisition::{mes, Ensemble};
use bo_acquisition::max_value::{MaxValueSampler, SampleContext};
use bo_acquisition::optimize::maximize;
use bo_acquisition::{BoOptimizer, Method, ProblemSpec};
use faer::Mat;
use gp_core::Surrogate;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// `[CPU ns, wall ns]` of `f`.
fn cost<T>(f: impl FnOnce() -> T) -> (T, [u64; 2]) {
    let (c, w) = (support::cpu_ns(), Instant::now());
    let out = f();
    (out, [support::cpu_ns() - c, w.elapsed().as_nanos() as u64])
}

fn min2(a: [u64; 2], b: [u64; 2]) -> [u64; 2] {
    [a[0].min(b[0]), a[1].min(b[1])]
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| {
            a.parse()
                .expect("numeric arguments: [n_obs] [m] [reps] [K…]")
        })
        .collect();
    let n = args.first().copied().unwrap_or(100);
    let m = args.get(1).copied().unwrap_or(10_000);
    let reps = args.get(2).copied().unwrap_or(3).max(1);
    let ks: Vec<usize> = if args.len() > 3 {
        args[3..].to_vec()
    } else {
        vec![1, 10, 100]
    };
    let d = 3;
    let mut prng = ChaCha8Rng::seed_from_u64(13);
    let pts: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| prng.random()).collect())
        .collect();
    let y: Vec<f64> = pts.iter().map(|p| support::e1_objective(p)).collect();
    let unit = vec![(0.0, 1.0); d];
    let x = Mat::from_fn(n, d, |i, j| pts[i][j]);
    let y_max = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut rows = Vec::new();
    for &k in &ks {
        let cfg = support::e1_config(Method::MesRff { k }, m);
        let spec = ProblemSpec {
            name: "e1-like".into(),
            bounds: unit.clone(),
        };
        let mut opt = BoOptimizer::new(spec, cfg.clone()).expect("config");
        for (p, &v) in pts.iter().zip(&y) {
            opt.tell(p, v).expect("tell");
        }
        let gp = support::stage_fit(&cfg, x.as_ref(), &y);
        let empty = Mat::<f64>::zeros(0, d);
        let ctx = SampleContext {
            candidates: empty.as_ref(),
            y_max,
            x_obs: x.as_ref(),
            bounds: &unit,
            mode: cfg.mode,
        };
        let (mut ask, mut samp, mut acq_t) = ([u64::MAX; 2], [u64::MAX; 2], [u64::MAX; 2]);
        for _ in 0..reps {
            let (_, t) = cost(|| std::hint::black_box(opt.clone().ask().expect("ask")));
            ask = min2(ask, t);
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let (s, t) = cost(|| cfg.rff.sample(&gp, &ctx, k, &mut rng).expect("samples"));
            samp = min2(samp, t);
            let acq = mes(Ensemble::single(&gp as &dyn Surrogate, cfg.mode), vec![s]).expect("mes");
            let (_, t) = cost(|| {
                std::hint::black_box(
                    maximize(&acq, &unit, &pts, &cfg.optimizer, &mut rng).expect("max"),
                )
            });
            acq_t = min2(acq_t, t);
        }
        rows.push((k, ask, samp, acq_t));
    }
    let ms = |t: [u64; 2]| format!("{:.1}/{:.1}", t[0] as f64 / 1e6, t[1] as f64 / 1e6);
    let base = rows[0];
    for &(k, ask, samp, acq) in &rows {
        println!(
            "MES-R({k}), n = {n}, m = {m}, min of {reps} (ms CPU/wall): ask {}, samples {}, \
             MES maximisation {}; ask / ask(K = {}): {:.2} CPU, {:.2} wall",
            ms(ask),
            ms(samp),
            ms(acq),
            base.0,
            ask[0] as f64 / base.1[0] as f64,
            ask[1] as f64 / base.1[1] as f64
        );
    }
}
