//! One E1-like PES(K) selection (thesis ch. 6 §2.7, Table 6.1's PES columns), stage by stage,
//! for CPU times (minimum over repetitions) and instruction counts under callgrind:
//! `cargo run --release -p bo-acquisition --features entropy-baselines --example pes_selection
//! -- K [n_obs] [m] [reps]` (defaults K = 1, 100 observations, 10 000 candidates, 3
//! repetitions). Without the feature it only says so. Under callgrind run it with
//! `RAYON_NUM_THREADS=1` (everything then runs on one pool thread, and each stage's inclusive
//! count holds all its work): `callgrind_annotate --inclusive=yes callgrind.out.* | grep stage_`.
//!
//! The problem is E1's (3-D, SE s² = 5, ℓ = 0.0625, noise 0.01², H-fixed with the true
//! hyperparameters); the observations are `n_obs` uniform points of a smooth test function.
//! Every stage is an `#[inline(never)]` function named `stage_*` (callgrind's inclusive counts
//! separate them): the whole `BoOptimizer::ask` (`stage_ask`), then `select`'s PES branch with
//! the same public functions and configuration: GP fit, `K` argmax samples `x*`
//! (`Pes::sample_x_stars`), the EP per `x*` (`Pes::new`), candidate scoring
//! (`values_many_top` over `m` uniform points ∪ observed inputs) and the local L-BFGS stage
//! (`maximize_from_candidates`, whose `value_grad` calls are counted).

#[cfg(feature = "entropy-baselines")]
mod support;

#[cfg(feature = "entropy-baselines")]
mod pes {
    use super::support;
    use bo_acquisition::max_value::SampleContext;
    use bo_acquisition::optimize::uniform_points;
    use bo_acquisition::{Acquisition, BoOptimizer, Method, Pes, PesConfig, ProblemSpec};
    use faer::{Mat, MatRef};
    use gp_core::{ExactGp, SeArd};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::sync::atomic::Ordering::Relaxed;
    use support::{e1_config, stage_100_grads, stage_ask, stage_fit, stage_lbfgs, Counting};

    /// Runs `f`, returning its result, its CPU ns (all threads) and its wall ns.
    fn cpu<T>(f: impl FnOnce() -> T) -> (T, [u64; 2]) {
        let (c, w) = (support::cpu_ns(), std::time::Instant::now());
        let out = f();
        (out, [support::cpu_ns() - c, w.elapsed().as_nanos() as u64])
    }

    #[inline(never)]
    fn stage_x_stars(
        gp: &ExactGp<SeArd>,
        ctx: &SampleContext<'_>,
        k: usize,
        pcfg: &PesConfig,
    ) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        Pes::sample_x_stars(gp, ctx, k, pcfg, &mut rng).expect("x*")
    }

    #[inline(never)]
    fn stage_ep<'a>(
        gp: &'a ExactGp<SeArd>,
        stars: Vec<Vec<f64>>,
        y_max: f64,
        pcfg: &PesConfig,
    ) -> Pes<'a> {
        Pes::new(&[gp], vec![stars], y_max, pcfg).expect("pes")
    }

    #[inline(never)]
    fn stage_scoring(pes: &Pes<'_>, cands: MatRef<'_, f64>) -> Vec<f64> {
        pes.values_many_top(cands, 1).expect("scores")
    }

    pub fn main() {
        let args: Vec<usize> = std::env::args()
            .skip(1)
            .map(|a| a.parse().expect("numeric arguments: K [n_obs] [m] [reps]"))
            .collect();
        let k = args.first().copied().unwrap_or(1);
        let n = args.get(1).copied().unwrap_or(100);
        let m = args.get(2).copied().unwrap_or(10_000);
        let reps = args.get(3).copied().unwrap_or(3).max(1);
        let mut prng = ChaCha8Rng::seed_from_u64(13);
        let pts: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..3).map(|_| prng.random()).collect())
            .collect();
        let y: Vec<f64> = pts.iter().map(|p| support::e1_objective(p)).collect();
        let cfg = e1_config(Method::Pes { k }, m);

        // The whole selection through the loop's public path.
        let spec = ProblemSpec {
            name: "e1-like".into(),
            bounds: vec![(0.0, 1.0); 3],
        };
        let mut opt = BoOptimizer::new(spec, cfg.clone()).expect("config");
        for (p, &v) in pts.iter().zip(&y) {
            opt.tell(p, v).expect("tell");
        }
        let mut ask = [u64::MAX; 2];
        let mut sel = Vec::new();
        for _ in 0..reps {
            let (s, t) = cpu(|| stage_ask(&opt));
            ask = [ask[0].min(t[0]), ask[1].min(t[1])];
            sel = s;
        }

        // The same steps one by one (`select`'s PES branch).
        let x = Mat::from_fn(n, 3, |i, j| pts[i][j]);
        let y_max = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let unit = vec![(0.0, 1.0); 3];
        let mut crng = ChaCha8Rng::seed_from_u64(5);
        let random = uniform_points(&unit, m, &mut crng);
        let cands = Mat::from_fn(
            m + n,
            3,
            |i, j| if i < m { random[(i, j)] } else { x[(i - m, j)] },
        );
        let pcfg = PesConfig {
            sampler: bo_acquisition::max_value::RffMaxSampler {
                n_features: cfg.entropy.pes_features,
                ..cfg.rff
            },
            ..PesConfig::default()
        };
        let empty = Mat::<f64>::zeros(0, 3);
        let ctx = SampleContext {
            candidates: empty.as_ref(),
            y_max,
            x_obs: x.as_ref(),
            bounds: &unit,
            mode: cfg.mode,
        };
        let mut best_t = [[u64::MAX; 2]; 5];
        let mut grad100 = [u64::MAX; 2];
        let (mut grads, mut best, mut hash) = (0, None, 0u64);
        for _ in 0..reps {
            let (gp, t0) = cpu(|| stage_fit(&cfg, x.as_ref(), &y));
            let (stars, t1) = cpu(|| stage_x_stars(&gp, &ctx, k, &pcfg));
            let (pes, t2) = cpu(|| stage_ep(&gp, stars, y_max, &pcfg));
            let (vals, t3) = cpu(|| stage_scoring(&pes, cands.as_ref()));
            // FNV-1a of the score bits: the candidate stage's values, bit for bit.
            hash = vals.iter().fold(0xcbf2_9ce4_8422_2325, |h, v| {
                (h ^ v.to_bits()).wrapping_mul(0x100_0000_01b3)
            });
            let counting = Counting::new(&pes);
            let (b, t4) = cpu(|| stage_lbfgs(&counting, &cfg, cands.as_ref(), &vals));
            grads = counting.grads.load(Relaxed);
            let (_, t5) = cpu(|| std::hint::black_box(stage_100_grads(&pes, &b.x)));
            grad100 = [grad100[0].min(t5[0]), grad100[1].min(t5[1])];
            for (bt, t) in best_t.iter_mut().zip([t0, t1, t2, t3, t4]) {
                *bt = [bt[0].min(t[0]), bt[1].min(t[1])];
            }
            best = Some(b);
        }
        let best = best.expect("reps ≥ 1");
        let ms = |t: [u64; 2]| format!("{:.2}/{:.2}", t[0] as f64 / 1e6, t[1] as f64 / 1e6);
        let total: u64 = best_t.iter().map(|t| t[1]).sum();
        println!(
            "PES({k}), n = {n}, m = {m}, min of {reps} (ms CPU/wall): ask {}; stages fit {}, x* \
             {}, EP {}, scoring {}, L-BFGS {} ({grads} value_grad, {:.1}% of the stages' \
             wall); 100 value_grad {}; scores hash {hash:016x}; selected {sel:.12?}; maximum {:.12?} value {:.9e}",
            ms(ask),
            ms(best_t[0]),
            ms(best_t[1]),
            ms(best_t[2]),
            ms(best_t[3]),
            ms(best_t[4]),
            100.0 * best_t[4][1] as f64 / total as f64,
            ms(grad100),
            best.x,
            best.value
        );
    }
}

fn main() {
    // Everything on the pool's threads (RAYON_NUM_THREADS of them): with one thread, nested
    // parallel loops run inline, so callgrind's inclusive counts per stage are complete.
    #[cfg(feature = "entropy-baselines")]
    rayon::ThreadPoolBuilder::new()
        .build()
        .expect("thread pool")
        .install(pes::main);
    #[cfg(not(feature = "entropy-baselines"))]
    println!("pes_selection needs `--features entropy-baselines`");
}
