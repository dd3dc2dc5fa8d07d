use super::*;
use crate::acquisition::tests::random_gp;
use crate::optimize::AcqOptimizerConfig;
use faer::Mat;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn cands(seed: u64, m: usize, d: usize) -> Mat<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mat::from_fn(m, d, |_, _| rng.random::<f64>())
}

fn empirical_quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 * p) as usize).min(sorted.len() - 1)]
}

fn test_cdf() -> (MeanFieldCdf, f64) {
    let gp = random_gp(11, 10, 2, 0.25, 1e-2);
    let c = cands(12, 500, 2);
    let cdf = MeanFieldCdf::from_model(&gp, gp_core::VarianceMode::Noisy, c.as_ref()).unwrap();
    let y_max = gp.y().iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (cdf, y_max)
}

#[test]
fn exact_sampler_draws_from_the_mean_field_cdf() {
    let (cdf, _) = test_cdf();
    let sampler = ExactCdfSampler {
        z_tol: 1e-6,
        floor_epsilon: None,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let n = 800;
    let mut s = sampler
        .sample_cdf(&cdf, f64::NEG_INFINITY, n, &mut rng)
        .unwrap();
    s.sort_by(f64::total_cmp);
    // Kolmogorov–Smirnov: F̂(y*) must be uniform (critical value at α = 0.001: 1.95/√n).
    let ks = s
        .iter()
        .enumerate()
        .map(|(i, &z)| {
            let f = cdf.cdf(z);
            f64::max(
                (f - i as f64 / n as f64).abs(),
                (f - (i + 1) as f64 / n as f64).abs(),
            )
        })
        .fold(0.0, f64::max);
    assert!(ks < 1.95 / (n as f64).sqrt(), "KS statistic {ks}");
    for p in [0.1, 0.25, 0.5, 0.75, 0.9] {
        let f = cdf.cdf(empirical_quantile(&s, p));
        assert!(
            (f - p).abs() < 0.06,
            "F̂ at the empirical {p}-quantile is {f}"
        );
    }
    // quantile() inverts the CDF.
    for p in [1e-6, 0.3, 0.999] {
        assert!((cdf.cdf(cdf.quantile(p, 1e-10).unwrap()) / p - 1.0).abs() < 1e-6);
    }
}

#[test]
fn restricting_the_cdf_is_exact_right_of_the_cut() {
    let (cdf, _) = test_cdf();
    let left = cdf.quantile(0.01, 1e-9).unwrap();
    let cut = cdf.restricted_above(left);
    assert!(cut.means().len() < cdf.means().len(), "nothing was dropped");
    for p in [0.01, 0.3, 0.9, 0.999] {
        let z = cdf.quantile(p, 1e-9).unwrap();
        assert!((cut.log_cdf(z) - cdf.log_cdf(z)).abs() < 1e-13, "p = {p}");
    }
}

#[test]
fn gumbel_fit_matches_the_mean_field_quartiles() {
    let (cdf, _) = test_cdf();
    let left = cdf.quantile(0.02, 1e-9).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for location in [GumbelLocation::Quartiles, GumbelLocation::Median] {
        let sampler = GumbelSampler {
            location,
            floor: false,
            ..Default::default()
        };
        let GumbelOutcome::Fitted(GumbelFit { a, b }) = sampler.fit(&cdf, left).unwrap() else {
            panic!("expected a fit");
        };
        let g_inv = |p: f64| a - b * (-p.ln()).ln();
        let checked: &[f64] = match location {
            GumbelLocation::Quartiles => &[0.25, 0.75],
            GumbelLocation::Median => &[0.5],
        };
        for &p in checked {
            let f = cdf.cdf(g_inv(p));
            assert!((f - p).abs() < 0.011, "{location:?}: F̂(G⁻¹({p})) = {f}");
        }
        // The samples follow the fitted Gumbel, hence F̂ at their quartiles (fit tolerance 0.01
        // plus Monte Carlo error).
        let mut s = sampler.sample_cdf(&cdf, left, 20_000, &mut rng).unwrap();
        s.sort_by(f64::total_cmp);
        for p in [0.25, 0.5, 0.75] {
            let z = empirical_quantile(&s, p);
            assert!(
                (z - g_inv(p)).abs() < 0.03 * b.max(1e-3) * 10.0,
                "{p}: {z} vs {}",
                g_inv(p)
            );
            assert!(
                (cdf.cdf(z) - p).abs() < 0.05,
                "{location:?}: F̂ at sample {p}-quantile {}",
                cdf.cdf(z)
            );
        }
    }
}

#[test]
fn gumbel_floor_is_y_max_plus_epsilon_not_epsilon() {
    let (cdf, _) = test_cdf();
    // An incumbent at the mean-field 15% quantile: 15% of raw draws fall below it.
    let y_max = cdf.quantile(0.15, 1e-9).unwrap();
    let sampler = GumbelSampler::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = sampler.sample_cdf(&cdf, y_max, 2000, &mut rng).unwrap();
    let floor = y_max + sampler.epsilon;
    assert!(s.iter().all(|&v| v >= floor));
    let at_floor = s.iter().filter(|&&v| v == floor).count();
    assert!(at_floor > 100, "{at_floor} samples at the floor");
}

#[test]
fn degenerate_and_failed_brackets_are_guarded() {
    let (cdf, _) = test_cdf();
    let sampler = GumbelSampler::default();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    // F̂(y_max) ≥ 0.25: the maximum is already observed (P14).
    let y_max = cdf.quantile(0.6, 1e-9).unwrap();
    assert_eq!(sampler.fit(&cdf, y_max).unwrap(), GumbelOutcome::Degenerate);
    let s = sampler.sample_cdf(&cdf, y_max, 7, &mut rng).unwrap();
    assert_eq!(s, vec![y_max + 0.1; 7]);
    // 1.2e6 identical candidates: F̂(μ + 5σ) = Ψ(5)^1.2e6 ≈ 0.71 < 0.75, so with no doublings
    // allowed the bracket fails (the sampler then falls back to exact sampling).
    let many = MeanFieldCdf::new(vec![0.0; 1_200_000], vec![1.0; 1_200_000]).unwrap();
    let capped = GumbelSampler {
        max_doublings: 0,
        ..Default::default()
    };
    assert_eq!(
        capped.fit(&many, -1.0).unwrap(),
        GumbelOutcome::BracketFailed
    );
}

#[test]
fn k_zero_and_bad_cdfs_are_errors() {
    let gp = random_gp(13, 6, 2, 0.3, 1e-2);
    let c = cands(14, 50, 2);
    let bounds = [(0.0, 1.0); 2];
    let ctx = SampleContext {
        candidates: c.as_ref(),
        y_max: 0.0,
        x_obs: gp.x(),
        bounds: &bounds,
        mode: gp_core::VarianceMode::Noisy,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for e in [
        GumbelSampler::default()
            .sample(&gp, &ctx, 0, &mut rng)
            .unwrap_err(),
        ExactCdfSampler::default()
            .sample(&gp, &ctx, 0, &mut rng)
            .unwrap_err(),
        RffMaxSampler::default()
            .sample(&gp, &ctx, 0, &mut rng)
            .unwrap_err(),
    ] {
        assert!(e.to_string().contains("K = 0"), "{e}");
    }
    assert!(MeanFieldCdf::new(vec![], vec![]).is_err());
    assert!(MeanFieldCdf::new(vec![0.0], vec![0.0]).is_err());
    assert!(MeanFieldCdf::new(vec![f64::NAN], vec![1.0]).is_err());
    assert!(MeanFieldCdf::new(vec![0.0, 1.0], vec![1.0]).is_err());
    let ok = MeanFieldCdf::new(vec![0.0], vec![1.0]).unwrap();
    assert!(ok.quantile(1.0, 1e-6).is_err() && ok.quantile(0.5, 0.0).is_err());
}

#[test]
fn mes_r_samples_match_the_expected_posterior_maximum() {
    // 1-D GP: E[max f] from exact joint posterior draws on a fine grid vs the mean of MES-R
    // samples (fresh RFF basis each, maximised by the §6.2 optimiser). E[max f] ≥ max μ.
    let gp = random_gp(21, 5, 1, 0.2, 1e-3);
    let grid = Mat::from_fn(201, 1, |i, _| i as f64 / 200.0);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let draws = gp.sample_posterior(grid.as_ref(), 400, &mut rng).unwrap();
    let maxima: Vec<f64> = (0..400)
        .map(|j| {
            (0..201)
                .map(|i| draws[(i, j)])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let exact_mean = maxima.iter().sum::<f64>() / 400.0;
    let exact_sd = (maxima.iter().map(|m| (m - exact_mean).powi(2)).sum::<f64>() / 399.0).sqrt();
    let (means, _) = gp_core::Surrogate::predict_many(&gp, grid.as_ref()).unwrap();
    let max_mu = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);

    let bounds = [(0.0, 1.0)];
    let ctx = SampleContext {
        candidates: grid.as_ref(),
        y_max: f64::MIN / 2.0,
        x_obs: gp.x(),
        bounds: &bounds,
        mode: gp_core::VarianceMode::Noisy,
    };
    let sampler = RffMaxSampler {
        epsilon: 0.0,
        optimizer: AcqOptimizerConfig {
            n_random: 500,
            ..Default::default()
        },
        ..Default::default()
    };
    let k = 40;
    let s = sampler.sample(&gp, &ctx, k, &mut rng).unwrap();
    let rff_mean = s.iter().sum::<f64>() / k as f64;
    let se = exact_sd * (1.0 / 400.0 + 1.0 / k as f64).sqrt();
    assert!(
        rff_mean >= max_mu,
        "mean RFF max {rff_mean} below max μ {max_mu}"
    );
    assert!(
        (rff_mean - exact_mean).abs() < 4.0 * se + 0.02,
        "RFF {rff_mean} vs exact {exact_mean} ± {se}"
    );
    // The floor: with y_max above every sample, every sample is y_max + ε.
    let ctx_high = SampleContext {
        y_max: exact_mean + 10.0,
        ..ctx
    };
    let floored = RffMaxSampler {
        epsilon: 0.1,
        ..sampler
    }
    .sample(&gp, &ctx_high, 3, &mut rng)
    .unwrap();
    assert!(floored.iter().all(|&v| v == exact_mean + 10.1));
}

/// The [C] procedure of §2.6(c) literally: F̂ on the whole 100-point grid, the first grid point
/// with F̂ ≥ r, bisection inside that cell until |F̂ − r| < tol.
fn reference_quartiles(s: &GumbelSampler, cdf: &MeanFieldCdf, y_max: f64) -> Option<[f64; 3]> {
    let cdf = cdf.restricted_above(y_max);
    let left = y_max;
    if cdf.cdf(left) >= 0.25 {
        return None;
    }
    let mut right = cdf.max_upper(5.0);
    if right <= left {
        right = left + cdf.max_sd();
    }
    while cdf.cdf(right) < 0.75 {
        right = 2.0 * right - left;
    }
    let n = s.grid;
    let z: Vec<f64> = (0..n)
        .map(|i| left + (right - left) * i as f64 / (n - 1) as f64)
        .collect();
    let f: Vec<f64> = z.iter().map(|&z| cdf.cdf(z)).collect();
    let mut q = [0.0; 3];
    for (slot, r) in q.iter_mut().zip([0.25, 0.5, 0.75]) {
        let i = f.iter().position(|&v| v >= r).unwrap();
        let (mut lo, mut hi) = (z[i - 1], z[i]);
        let mut mid = 0.5 * (lo + hi);
        for _ in 0..200 {
            let v = cdf.cdf(mid);
            if (v - r).abs() < s.quantile_tol {
                break;
            }
            if v < r {
                lo = mid;
            } else {
                hi = mid;
            }
            mid = 0.5 * (lo + hi);
        }
        *slot = mid;
    }
    Some(q)
}

#[test]
fn gumbel_grid_search_finds_the_full_scan_brackets() {
    let s = GumbelSampler {
        search: QuartileSearch::Grid,
        ..Default::default()
    };
    let newton = GumbelSampler::default();
    let denom = 4f64.ln().ln() - (4.0f64 / 3.0).ln().ln();
    let mut checked = 0;
    for seed in 0..12 {
        let gp = random_gp(
            100 + seed,
            8 + seed as usize,
            2,
            0.2 + 0.02 * seed as f64,
            1e-3,
        );
        let c = cands(200 + seed, 2000, 2);
        let cdf = MeanFieldCdf::from_model(&gp, gp_core::VarianceMode::Noisy, c.as_ref()).unwrap();
        let y_max = gp.y().iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let Some(q) = reference_quartiles(&s, &cdf, y_max) else {
            continue;
        };
        let GumbelOutcome::Fitted(fit) = s.fit(&cdf, y_max).unwrap() else {
            panic!("seed {seed}: no fit");
        };
        let b = (q[2] - q[0]) / denom;
        assert_eq!(fit.b, b, "seed {seed}");
        assert_eq!(fit.a, q[0] + b * 4f64.ln().ln(), "seed {seed}");
        // Newton meets the same tolerance on F̂ at its quartiles (a different point inside it).
        let GumbelOutcome::Fitted(nf) = newton.fit(&cdf, y_max).unwrap() else {
            panic!("seed {seed}: no Newton fit");
        };
        let cut = cdf.restricted_above(y_max);
        let nq = [
            nf.a - nf.b * 4f64.ln().ln(),
            nf.a - nf.b * (4.0f64 / 3.0).ln().ln(),
        ];
        for (z, r) in nq.iter().zip([0.25, 0.75]) {
            assert!(
                (cut.cdf(*z) - r).abs() < s.quantile_tol,
                "seed {seed}: F̂({z}) vs {r}"
            );
        }
        checked += 1;
    }
    assert!(checked >= 8, "only {checked} non-degenerate cases");
}

#[test]
fn log_cdf_slope_matches_finite_differences() {
    let (cdf, y_max) = test_cdf();
    for z in [y_max - 3.0, y_max, y_max + 0.7, y_max + 4.0] {
        let (lf, slope) = cdf.log_cdf_and_slope(z);
        assert_eq!(lf, cdf.log_cdf(z));
        let h = 1e-5;
        let fd = (cdf.log_cdf(z + h) - cdf.log_cdf(z - h)) / (2.0 * h);
        assert!(
            (slope - fd).abs() < 1e-6 * (1.0 + fd.abs()),
            "z {z}: {slope} vs {fd}"
        );
    }
    // Far below every mean (γ < −30 for all candidates) the tail branch is used.
    let far = MeanFieldCdf::new(vec![0.0, 1.0], vec![0.01, 0.02]).unwrap();
    let (lf, slope) = far.log_cdf_and_slope(-2.0);
    let fd = (far.log_cdf(-2.0 + 1e-7) - far.log_cdf(-2.0 - 1e-7)) / 2e-7;
    assert!(
        lf.is_finite() && (slope - fd).abs() < 1e-5 * fd.abs(),
        "{slope} vs {fd}"
    );
}

/// The old evaluation path: a sample evaluated through gp-core's `RffSample` (libm `cos`,
/// one GEMM per row chunk), for comparison with [`RffSampleFn`]'s vectorised evaluator.
struct GpCoreSample(RffSampleFn);

impl crate::acquisition::Acquisition for GpCoreSample {
    fn dim(&self) -> usize {
        self.0.sample().dim()
    }
    fn value(&self, x: &[f64]) -> crate::error::Result<f64> {
        let s = self.0.scaling();
        Ok(s.mean + s.scale * self.0.sample().value(x)?)
    }
    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> crate::error::Result<f64> {
        let s = self.0.scaling();
        let v = self.0.sample().value_grad(x, grad)?;
        for g in grad.iter_mut() {
            *g *= s.scale;
        }
        Ok(s.mean + s.scale * v)
    }
    fn values_many(&self, xs: faer::MatRef<'_, f64>) -> crate::error::Result<Vec<f64>> {
        let s = self.0.scaling();
        Ok(self
            .0
            .sample()
            .value_many(xs)?
            .into_iter()
            .map(|v| s.mean + s.scale * v)
            .collect())
    }
}

/// The vectorised evaluator of a posterior function sample (values, batched values and the
/// analytic gradient) agrees with gp-core's `RffSample` to round-off, the gradient also with
/// central differences; for a plain and an additive (3 groups) feature map.
#[test]
fn rff_sample_evaluator_matches_gp_core() {
    use crate::acquisition::Acquisition;
    let gp = random_gp(31, 12, 3, 0.0625, 1e-4);
    let sampler = RffMaxSampler::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let f = sampler.draw_function(&gp, &mut rng).unwrap();
    let feats = gp_core::RandomFourierFeatures::additive(
        vec![vec![0], vec![1, 2], vec![3]],
        vec![
            gp_core::SpectralDensity::SquaredExponential {
                signal_var: 1.0,
                lengthscales: vec![0.2],
            },
            gp_core::SpectralDensity::SquaredExponential {
                signal_var: 2.0,
                lengthscales: vec![0.1, 0.3],
            },
            gp_core::SpectralDensity::SquaredExponential {
                signal_var: 0.5,
                lengthscales: vec![0.05],
            },
        ],
        300,
        &mut rng,
    )
    .unwrap();
    let additive = RffSampleFn::new(gp_core::RffSample::prior(feats, &mut rng), *f.scaling());
    for (f, d) in [(f, 3), (additive, 4)] {
        let xs = cands(4, 257, d);
        let fast = f.values_many(xs.as_ref()).unwrap();
        let reference = GpCoreSample(f.clone());
        let slow = reference.values_many(xs.as_ref()).unwrap();
        let scale = slow.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for (a, b) in fast.iter().zip(&slow) {
            assert!((a - b).abs() < 1e-12 * scale, "{a} vs {b}");
        }
        for i in [0, 100, 256] {
            let x: Vec<f64> = (0..d).map(|j| xs[(i, j)]).collect();
            let (mut g, mut g_ref) = (vec![0.0; d], vec![0.0; d]);
            let v = f.value_grad(&x, &mut g).unwrap();
            let v_ref = reference.value_grad(&x, &mut g_ref).unwrap();
            assert!((v - v_ref).abs() < 1e-12 * scale && (v - fast[i]).abs() < 1e-12 * scale);
            assert!((f.value(&x).unwrap() - v).abs() < 1e-12 * scale);
            let gs = g_ref.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for j in 0..d {
                assert!((g[j] - g_ref[j]).abs() < 1e-11 * gs, "{g:?} vs {g_ref:?}");
                let h = 1e-6;
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[j] += h;
                xm[j] -= h;
                let fd = (f.value(&xp).unwrap() - f.value(&xm).unwrap()) / (2.0 * h);
                assert!((g[j] - fd).abs() < 1e-5 * gs, "∂{j}: {} vs FD {fd}", g[j]);
            }
        }
        assert!(f.value(&vec![0.5; d + 1]).is_err());
        assert!(f.values_many(cands(1, 3, d + 1).as_ref()).is_err());
    }
}

/// `sample_maxima` (vectorised evaluator, one stream per sample, rayon) gives the maxima of
/// the old sequential path — the same per-sample streams through gp-core's evaluator — up to
/// round-off, and bit-identical results on 1 and 3 threads.
#[test]
fn sample_maxima_match_the_sequential_reference_on_any_thread_count() {
    use rand::RngCore;
    let gp = random_gp(41, 15, 3, 0.0625, 1e-4);
    let x_obs = gp.x().to_owned();
    let bounds = vec![(0.0, 1.0); 3];
    let empty = Mat::<f64>::zeros(0, 3);
    let ctx = SampleContext {
        candidates: empty.as_ref(),
        y_max: 0.0,
        x_obs: x_obs.as_ref(),
        bounds: &bounds,
        mode: gp_core::VarianceMode::Noisy,
    };
    let sampler = RffMaxSampler {
        n_features: 400,
        optimizer: AcqOptimizerConfig {
            n_random: 300,
            ..Default::default()
        },
        ..Default::default()
    };
    let k = 6;
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            sampler.sample_maxima(&gp, &ctx, k, &mut rng).unwrap()
        })
    };
    let (one, three) = (run(1), run(3));
    assert_eq!(one, three);
    // The reference: the same streams, sequentially, through gp-core's evaluator.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let streams: Vec<u64> = (0..k).map(|_| rng.next_u64()).collect();
    let seeds: Vec<Vec<f64>> = (0..x_obs.nrows())
        .map(|i| (0..3).map(|j| x_obs[(i, j)]).collect())
        .collect();
    for (s, fast) in streams.iter().zip(&one) {
        let mut r = ChaCha8Rng::seed_from_u64(*s);
        let f = GpCoreSample(sampler.draw_function(&gp, &mut r).unwrap());
        let old =
            crate::optimize::maximize(&f, &bounds, &seeds, &sampler.optimizer, &mut r).unwrap();
        assert!(
            (old.value - fast.value).abs() < 1e-9 * old.value.abs().max(1.0),
            "{old:?} vs {fast:?}"
        );
        for (a, b) in old.x.iter().zip(&fast.x) {
            assert!((a - b).abs() < 1e-5, "{old:?} vs {fast:?}");
        }
    }
    // And `sample` is these maxima floored at y_max + ε.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let ys = sampler.sample(&gp, &ctx, k, &mut rng).unwrap();
    for (y, m) in ys.iter().zip(&one) {
        assert_eq!(*y, m.value.max(ctx.y_max + sampler.epsilon));
    }
}

#[test]
fn mean_field_log_cdf_matches_the_exact_log_normal_cdf_sum() {
    // The table kernel of log Ψ and r against gp-core's exact forms, summed in the same order,
    // on a CDF whose γ_z(x) spread over the table's cells and both tails.
    let (cdf, y_max) = test_cdf();
    for z in [y_max - 3.0, y_max, y_max + 0.3, y_max + 1.7, y_max + 6.0] {
        let exact: f64 = cdf
            .means()
            .iter()
            .zip(cdf.sds())
            .map(|(m, s)| gp_core::stats::log_norm_cdf((z - m) / s))
            .sum();
        let slope_exact: f64 = cdf
            .means()
            .iter()
            .zip(cdf.sds())
            .map(|(m, s)| gp_core::stats::inv_mills((z - m) / s) / s)
            .sum();
        let (lf, slope) = cdf.log_cdf_and_slope(z);
        assert!(
            (lf - exact).abs() <= 1e-13 * exact.abs(),
            "z {z}: {lf} vs {exact}"
        );
        assert!(
            (slope - slope_exact).abs() <= 1e-13 * slope_exact.abs(),
            "z {z}: {slope} vs {slope_exact}"
        );
    }
    // More candidates than one parallel chunk: the same sum, thread-count independent.
    let gp = random_gp(13, 20, 3, 0.3, 1e-3);
    let c = cands(14, 5000, 3);
    let big = MeanFieldCdf::from_model(&gp, gp_core::VarianceMode::Noisy, c.as_ref()).unwrap();
    let z = big.max_mean();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| big.log_cdf_and_slope(z));
    let three = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap()
        .install(|| big.log_cdf_and_slope(z));
    assert_eq!(one, three);
    assert_eq!(one.0, big.log_cdf(z));
}
