//! ML-II and H-slice tests on data drawn from GPs with known hyperparameters.

// Index loops mirror the formulas (H x, KKT per coordinate) more plainly than iterators.
#![allow(clippy::needless_range_loop)]

use super::*;
use crate::cholesky::{cholesky_with_jitter, JitterPolicy};
use crate::kernel::SeArd;
use faer::Mat;
use rand::Rng;
use rand_distr::StandardNormal;

/// `n` uniform points in `[0, 1]^d` and `y = f(x) + ε` with `f ~ GP(0, kernel)`, `ε ~ N(0, noise)`.
fn gp_draw(kernel: &SeArd, n: usize, noise: f64, seed: u64) -> (Mat<f64>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = kernel.dim();
    let x = Mat::from_fn(n, d, |_, _| rng.random::<f64>());
    let mut k = kernel.gram(x.as_ref());
    for i in 0..n {
        k[(i, i)] += noise;
    }
    let (l, _) = cholesky_with_jitter(k, JitterPolicy::default()).unwrap();
    let z: Vec<f64> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
    let y = (0..n)
        .map(|i| (0..=i).map(|j| l[(i, j)] * z[j]).sum())
        .collect();
    (x, y)
}

/// Inverse of a small SPD matrix by Gauss–Jordan elimination.
fn invert(mut a: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    let n = a.len();
    let mut inv: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
        .collect();
    for c in 0..n {
        let p = a[c][c];
        assert!(p > 0.0, "observed information is not positive definite");
        for j in 0..n {
            a[c][j] /= p;
            inv[c][j] /= p;
        }
        for r in 0..n {
            if r != c {
                let f = a[r][c];
                for j in 0..n {
                    a[r][j] -= f * a[c][j];
                    inv[r][j] -= f * inv[c][j];
                }
            }
        }
    }
    inv
}

/// Asymptotic standard errors of the MLE `η̂`: square roots of the diagonal of the inverse
/// observed information `−∇² log p(y | η̂)`, the Hessian by central differences of the
/// analytic gradient.
fn mle_standard_errors(gp: &ExactGp<SeArd>) -> Vec<f64> {
    let eta = gp.log_params();
    let p = eta.len();
    let h = 1e-4;
    let mut info = vec![vec![0.0; p]; p];
    for j in 0..p {
        let (mut up, mut dn) = (eta.clone(), eta.clone());
        up[j] += h;
        dn[j] -= h;
        let gu = gp.refit_with_log_params(&up).unwrap().lml_grad();
        let gd = gp.refit_with_log_params(&dn).unwrap().lml_grad();
        for i in 0..p {
            info[i][j] = -(gu[i] - gd[i]) / (2.0 * h);
        }
    }
    for i in 0..p {
        for j in 0..i {
            let m = 0.5 * (info[i][j] + info[j][i]);
            info[i][j] = m;
            info[j][i] = m;
        }
    }
    let cov = invert(info);
    (0..p).map(|i| cov[i][i].sqrt()).collect()
}

fn truth() -> SeArd {
    SeArd::new(1.0, vec![0.15, 0.4]).unwrap()
}

#[test]
fn ml2_recovers_lengthscales_of_a_gp_draw() {
    let noise = 0.01;
    let (x, y) = gp_draw(&truth(), 200, noise, 1);
    let start = SeArd::isotropic(0.5, 1.0, 2).unwrap();
    let opts = Ml2Options::default();
    let gp = fit_ml2(start, x.as_ref(), &y, 0.1, FitOptions::default(), &opts).unwrap();

    // The maximiser must beat the true hyperparameters on their own data.
    let at_truth = ExactGp::fit(truth(), x.as_ref(), &y, noise, FitOptions::default()).unwrap();
    assert!(gp.log_marginal_likelihood() >= at_truth.log_marginal_likelihood());

    // Stationary point (interior: no bound is active here).
    let g = gp.lml_grad();
    assert!(
        g.iter().all(|v| v.abs() < 1e-3),
        "gradient at the optimum {g:?}"
    );

    // log ℓ̂ within 4 asymptotic standard errors of the truth (two-sided p ≈ 6e-5 each).
    let se = mle_standard_errors(&gp);
    let est = gp.log_params();
    let true_eta = [0.0, 0.15f64.ln(), 0.4f64.ln(), noise.ln()];
    for j in 0..4 {
        assert!(
            (est[j] - true_eta[j]).abs() < 4.0 * se[j],
            "param {j}: estimate {} vs truth {} (s.e. {})",
            est[j],
            true_eta[j],
            se[j]
        );
    }
    // ... and the errors are small enough for that to mean something.
    assert!(se[1] < 0.15 && se[2] < 0.25, "standard errors {se:?}");

    // Profile check: no lengthscale on a grid around the optimum does better.
    for k in -10..=10 {
        let mut eta = est.clone();
        eta[1] += 0.1 * k as f64;
        let lml = gp
            .refit_with_log_params(&eta)
            .unwrap()
            .log_marginal_likelihood();
        assert!(
            lml <= gp.log_marginal_likelihood() + 1e-6,
            "offset {k}: {lml}"
        );
    }
}

#[test]
fn ml2_is_never_worse_than_its_first_start() {
    for seed in 0..4u64 {
        let (x, y) = gp_draw(&truth(), 40, 0.05, 100 + seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let l0: Vec<f64> = (0..2).map(|_| 0.05 + rng.random::<f64>()).collect();
        let s0 = 0.2 + 2.0 * rng.random::<f64>();
        let n0 = 0.001 + 0.2 * rng.random::<f64>();
        let start = SeArd::new(s0, l0).unwrap();
        let before = ExactGp::fit(start.clone(), x.as_ref(), &y, n0, FitOptions::default())
            .unwrap()
            .log_marginal_likelihood();
        for restarts in [0, 3] {
            let opts = Ml2Options {
                restarts,
                seed,
                ..Ml2Options::default()
            };
            let gp = fit_ml2(
                start.clone(),
                x.as_ref(),
                &y,
                n0,
                FitOptions::default(),
                &opts,
            )
            .unwrap();
            assert!(
                gp.log_marginal_likelihood() >= before,
                "seed {seed}, restarts {restarts}: {} < {before}",
                gp.log_marginal_likelihood()
            );
            let b = gp.kernel().log_param_bounds();
            for (v, (lo, hi)) in gp.kernel().log_params().iter().zip(b) {
                assert!((lo..=hi).contains(v));
            }
        }
    }
}

#[test]
fn ml2_is_reproducible_and_standardized_mode_works() {
    let (x, y) = gp_draw(&truth(), 50, 0.01, 9);
    let y_shifted: Vec<f64> = y.iter().map(|v| 10.0 + 3.0 * v).collect();
    let opts = Ml2Options {
        restarts: 2,
        seed: 5,
        ..Ml2Options::default()
    };
    let start = SeArd::isotropic(1.0, 0.5, 2).unwrap();
    let a = fit_ml2(
        start.clone(),
        x.as_ref(),
        &y,
        0.1,
        FitOptions::default(),
        &opts,
    )
    .unwrap();
    let b = fit_ml2(
        start.clone(),
        x.as_ref(),
        &y,
        0.1,
        FitOptions::default(),
        &opts,
    )
    .unwrap();
    assert_eq!(a.log_params(), b.log_params());
    // Standardising an affine image of y gives the same model-unit hyperparameters as fitting
    // the standardised data directly.
    let st = FitOptions::standardized();
    let c = fit_ml2(start.clone(), x.as_ref(), &y_shifted, 0.1, st, &opts).unwrap();
    let sc = crate::exact::OutputScaling::from_data(&y_shifted);
    let y_std: Vec<f64> = y_shifted.iter().map(|&v| sc.to_model(v)).collect();
    let d = fit_ml2(start, x.as_ref(), &y_std, 0.1, FitOptions::default(), &opts).unwrap();
    for (u, v) in c.log_params().iter().zip(d.log_params()) {
        assert!(
            (u - v).abs() < 1e-6,
            "{:?} vs {:?}",
            c.log_params(),
            d.log_params()
        );
    }
}

#[test]
fn fixed_noise_is_kept() {
    let (x, y) = gp_draw(&truth(), 40, 0.01, 3);
    let opts = Ml2Options {
        fixed_noise: Some(0.037),
        restarts: 2,
        ..Ml2Options::default()
    };
    let start = SeArd::isotropic(1.0, 0.5, 2).unwrap();
    let before = ExactGp::fit(start.clone(), x.as_ref(), &y, 0.037, FitOptions::default())
        .unwrap()
        .log_marginal_likelihood();
    // init_noise_var is ignored when the noise is fixed.
    let gp = fit_ml2(
        start.clone(),
        x.as_ref(),
        &y,
        0.5,
        FitOptions::default(),
        &opts,
    )
    .unwrap();
    assert_eq!(gp.model_noise_var(), 0.037);
    assert!(gp.log_marginal_likelihood() > before);
    assert_ne!(gp.kernel().log_params(), start.log_params());
}

#[test]
fn ml2_errors() {
    let (x, y) = gp_draw(&truth(), 10, 0.01, 3);
    let k = SeArd::isotropic(1.0, 0.5, 2).unwrap();
    let fo = FitOptions::default();
    let o = Ml2Options::default();
    let e = fit_ml2(k.clone(), x.as_ref(), &y[..9], 0.1, fo, &o).unwrap_err();
    assert!(matches!(e, GpError::DimensionMismatch { .. }), "{e}");
    let mut y_bad = y.clone();
    y_bad[4] = f64::NAN;
    let e = fit_ml2(k.clone(), x.as_ref(), &y_bad, 0.1, fo, &o).unwrap_err();
    assert!(matches!(e, GpError::NonFinite { row: 4, .. }), "{e}");
    assert!(fit_ml2(k.clone(), x.as_ref(), &y, -1.0, fo, &o).is_err());
    let bad = Ml2Options {
        noise_bounds: (1.0, -1.0),
        ..o.clone()
    };
    assert!(fit_ml2(k.clone(), x.as_ref(), &y, 0.1, fo, &bad).is_err());
    let bad = Ml2Options {
        fixed_noise: Some(0.0),
        ..o.clone()
    };
    assert!(fit_ml2(k.clone(), x.as_ref(), &y, 0.1, fo, &bad).is_err());
    // Duplicate inputs with a (fixed) noise far below the signal variance: every evaluation
    // fails, and the error says why.
    let xd = Mat::from_fn(4, 2, |i, j| if i < 2 { 0.5 } else { (i + j) as f64 * 0.1 });
    let kd = SeArd::isotropic(1.0, 0.5, 2)
        .unwrap()
        .with_bounds(vec![(-1.0, 1.0), (-2.0, 1.0), (-2.0, 1.0)])
        .unwrap();
    let tiny = Ml2Options {
        fixed_noise: Some(1e-16),
        ..o
    };
    let e = fit_ml2(kd, xd.as_ref(), &[0.1, 0.2, 0.3, 0.4], 0.1, fo, &tiny).unwrap_err();
    assert!(matches!(e, GpError::DuplicatePoints { .. }), "{e}");
}

#[test]
fn gamma_log_density_in_log_space_is_normalisable_with_the_jacobian() {
    // ∫ exp(a ξ − b e^ξ) dξ = Γ(a) / b^a (substitute ℓ = e^ξ); Γ(2.5) = 0.75 √π.
    let p = HyperPrior::default();
    let (lo, hi, m) = (-15.0, 3.0, 20_000);
    let h = (hi - lo) / m as f64;
    let integral: f64 = (0..=m)
        .map(|i| {
            let w = if i == 0 || i == m { 0.5 } else { 1.0 };
            w * p.log_lengthscale_density(lo + h * i as f64).exp()
        })
        .sum::<f64>()
        * h;
    let exact = 0.75 * std::f64::consts::PI.sqrt() / 5f64.powf(2.5);
    assert!(
        (integral / exact - 1.0).abs() < 1e-8,
        "{integral} vs {exact}"
    );
}

#[test]
fn parameter_roles_from_names() {
    assert_eq!(
        HyperPrior::role("log_lengthscale[3]"),
        ParamRole::LogLengthscale
    );
    assert_eq!(
        HyperPrior::role("group[1].log_lengthscale[0]"),
        ParamRole::LogLengthscale
    );
    assert_eq!(HyperPrior::role("log_rate[2]"), ParamRole::LogRate);
    assert_eq!(HyperPrior::role("log_signal_var"), ParamRole::Flat);
    assert_eq!(HyperPrior::role("group[0].log_signal_var"), ParamRole::Flat);
}

#[test]
fn hslice_returns_e_models_inside_bounds_reproducibly() {
    let (x, y) = gp_draw(&truth(), 30, 0.01, 4);
    let k = SeArd::isotropic(1.0, 0.5, 2).unwrap();
    let prior = HyperPrior::default();
    let run = |seed| {
        sample_hyperparameters(
            k.clone(),
            x.as_ref(),
            &y,
            0.05,
            &prior,
            HSLICE_DEFAULT_SAMPLES,
            seed,
        )
        .unwrap()
    };
    let a = run(17);
    assert_eq!(a.len(), 10);
    let mut bounds = k.log_param_bounds();
    bounds.push(prior.log_noise_bounds);
    for gp in &a {
        for (v, (lo, hi)) in gp.log_params().iter().zip(&bounds) {
            assert!(v >= lo && v <= hi, "{v} outside [{lo}, {hi}]");
        }
        assert_eq!(gp.n(), 30);
    }
    let b = run(17);
    let c = run(18);
    let params = |v: &[ExactGp<SeArd>]| v.iter().map(|g| g.log_params()).collect::<Vec<_>>();
    assert_eq!(params(&a), params(&b));
    assert_ne!(params(&a), params(&c));
    // The chain moves between kept samples.
    assert!(params(&a).windows(2).all(|w| w[0] != w[1]));
}

/// With one observation the likelihood depends on `s² + σ²` only, so the lengthscale
/// posterior is exactly its Gamma(2.5, 5) prior (truncation at [1e-3, 1e2] removes ~1e-6 of
/// mass). Checks E[ℓ] = 0.5, Var ℓ = 0.1 and E[log ℓ] = ψ(2.5) − ln 5 ≈ −0.906281 (which a
/// missing Jacobian would move to ψ(1.5) − ln 5 ≈ −1.573) with batch-means standard errors.
#[test]
fn hslice_reproduces_the_lengthscale_prior_when_the_data_are_silent() {
    let x = Mat::from_fn(1, 1, |_, _| 0.3);
    let k = SeArd::isotropic(1.0, 0.5, 1).unwrap();
    let n = 1500;
    let s =
        sample_hyperparameters(k, x.as_ref(), &[0.7], 0.1, &HyperPrior::default(), n, 2).unwrap();
    let log_l: Vec<f64> = s.iter().map(|g| g.kernel().lengthscales[0].ln()).collect();
    let l: Vec<f64> = log_l.iter().map(|v| v.exp()).collect();
    let sq: Vec<f64> = l.iter().map(|v| (v - 0.5) * (v - 0.5)).collect();
    let batch = |v: &[f64]| {
        let nb = 30;
        let b = v.len() / nb;
        let m: Vec<f64> = (0..nb)
            .map(|k| v[k * b..(k + 1) * b].iter().sum::<f64>() / b as f64)
            .collect();
        let mean = m.iter().sum::<f64>() / nb as f64;
        let var = m.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (nb - 1) as f64;
        (mean, (var / nb as f64).sqrt())
    };
    let psi_2_5 = -0.577_215_664_901_532_9 - 2.0 * 2f64.ln() + 2.0 + 2.0 / 3.0;
    for (what, v, exact) in [
        ("E[l]", &l, 0.5),
        ("Var l", &sq, 0.1),
        ("E[log l]", &log_l, psi_2_5 - 5f64.ln()),
    ] {
        let (m, se) = batch(v);
        assert!(
            (m - exact).abs() < 4.5 * se,
            "{what}: {m} vs {exact} (s.e. {se})"
        );
    }
}

/// With informative data the chain leaves its start (ℓ = 0.3) for the region the likelihood
/// supports: every kept sample lies within 6 asymptotic posterior standard deviations of the
/// ML-II estimate (Bernstein–von Mises; the prior's curvature is small next to the data's).
#[test]
fn hslice_samples_concentrate_near_the_ml2_estimate() {
    let (x, y) = gp_draw(&truth(), 100, 0.01, 6);
    let start = SeArd::isotropic(1.0, 0.3, 2).unwrap();
    let ml2 = fit_ml2(
        start.clone(),
        x.as_ref(),
        &y,
        0.05,
        FitOptions::default(),
        &Ml2Options::default(),
    )
    .unwrap();
    let se = mle_standard_errors(&ml2);
    let eta_hat = ml2.log_params();
    let s =
        sample_hyperparameters(start, x.as_ref(), &y, 0.05, &HyperPrior::default(), 10, 3).unwrap();
    for gp in &s {
        let eta = gp.log_params();
        for j in 1..3 {
            assert!(
                (eta[j] - eta_hat[j]).abs() < 6.0 * se[j],
                "log lengthscale {j}: sample {} vs ML-II {} (s.e. {})",
                eta[j],
                eta_hat[j],
                se[j]
            );
        }
    }
}

#[test]
fn hslice_errors() {
    let (x, y) = gp_draw(&truth(), 10, 0.01, 3);
    let k = SeArd::isotropic(1.0, 0.5, 2).unwrap();
    let p = HyperPrior::default();
    assert!(sample_hyperparameters(k.clone(), x.as_ref(), &y, 0.1, &p, 0, 0).is_err());
    assert!(sample_hyperparameters(k.clone(), x.as_ref(), &y, -0.1, &p, 1, 0).is_err());
    let bad = HyperPrior {
        lengthscale_rate: 0.0,
        ..p.clone()
    };
    assert!(sample_hyperparameters(k.clone(), x.as_ref(), &y, 0.1, &bad, 1, 0).is_err());
    let e = sample_hyperparameters(k, x.as_ref(), &y[..5], 0.1, &p, 1, 0).unwrap_err();
    assert!(matches!(e, GpError::DimensionMismatch { .. }));
}

/// The restarts run in parallel, each with its own workspace: the fitted hyperparameters must
/// be bit-identical for 1 and 3 rayon threads (n = 300 also takes the blocked Cholesky path).
#[test]
fn ml2_does_not_depend_on_the_thread_count() {
    let (x, y) = gp_draw(&truth(), 300, 0.01, 4);
    let opts = Ml2Options {
        restarts: 3,
        max_iters: 15,
        seed: 2,
        ..Ml2Options::default()
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let start = SeArd::isotropic(1.0, 0.5, 2).unwrap();
                let gp = fit_ml2(start, x.as_ref(), &y, 0.1, FitOptions::default(), &opts).unwrap();
                (gp.log_params(), gp.alpha().to_vec())
            })
    };
    assert_eq!(run(1), run(3));
}
