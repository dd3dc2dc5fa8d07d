//! Exact GP (gp_core::exact) against independent references: dense LU solves, closed forms,
//! finite differences, fresh refits and Monte Carlo.

use faer::linalg::solvers::DenseSolveCore;
use faer::{Mat, MatRef};
use gp_core::cholesky::JitterPolicy;
use gp_core::exact::{lml_and_grad_at, ExactGp, ExactGpState, FitOptions, OutputScaling};
use gp_core::{GpError, Kernel, Result, SeArd, Surrogate};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn uniform_mat(n: usize, d: usize, r: &mut ChaCha8Rng) -> Mat<f64> {
    Mat::from_fn(n, d, |_, _| r.random::<f64>())
}

fn row(x: MatRef<'_, f64>, i: usize) -> Vec<f64> {
    (0..x.ncols()).map(|j| x[(i, j)]).collect()
}

/// A smooth test function on the unit cube plus noise.
fn observations(x: MatRef<'_, f64>, noise_sd: f64, r: &mut ChaCha8Rng) -> Vec<f64> {
    (0..x.nrows())
        .map(|i| {
            let xi = row(x, i);
            let f: f64 = xi
                .iter()
                .enumerate()
                .map(|(j, v)| ((j + 1) as f64 * 3.0 * v).sin())
                .sum();
            3.0 + 2.0 * f + noise_sd * (r.random::<f64>() - 0.5)
        })
        .collect()
}

fn kernel3() -> SeArd {
    SeArd::new(1.7, vec![0.3, 0.5, 0.8]).unwrap()
}

/// Dense `K(X, X) + σ²I` from pairwise `eval` (independent of `gram`/`cross`).
fn dense_ky<K: Kernel>(k: &K, x: MatRef<'_, f64>, noise: f64) -> Mat<f64> {
    let n = x.nrows();
    Mat::from_fn(n, n, |i, j| {
        k.eval(&row(x, i), &row(x, j)) + if i == j { noise } else { 0.0 }
    })
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn posterior_matches_dense_lu_solve() {
    let mut r = rng(1);
    let x = uniform_mat(15, 3, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let noise = 0.01;
    let k = kernel3();
    let gp = ExactGp::fit(k.clone(), x.as_ref(), &y, noise, FitOptions::default()).unwrap();
    assert_eq!(gp.jitter(), 0.0);
    let ky_inv = dense_ky(&k, x.as_ref(), noise).partial_piv_lu().inverse();
    let yv = Mat::from_fn(15, 1, |i, _| y[i]);
    let alpha_dense = &ky_inv * &yv;
    for i in 0..15 {
        assert!(close(gp.alpha()[i], alpha_dense[(i, 0)], 1e-9));
    }
    for t in 0..10 {
        let xs: Vec<f64> = (0..3).map(|_| r.random::<f64>() * 1.2 - 0.1).collect();
        let kx = Mat::from_fn(15, 1, |i, _| k.eval(&row(x.as_ref(), i), &xs));
        let mean = (kx.transpose() * &alpha_dense)[(0, 0)];
        let var = k.eval(&xs, &xs) - (kx.transpose() * &ky_inv * &kx)[(0, 0)];
        let (m, v) = gp.predict(&xs).unwrap();
        assert!(close(m, mean, 1e-9), "point {t}: mean {m} vs {mean}");
        assert!((v - var).abs() < 1e-9, "point {t}: var {v} vs {var}");
        assert!(v >= 0.0);
    }
    // The factor reproduces K_y.
    let l = gp.chol();
    let back = l * l.transpose();
    let ky = dense_ky(&k, x.as_ref(), noise);
    for i in 0..15 {
        for j in 0..15 {
            assert!((back[(i, j)] - ky[(i, j)]).abs() < 1e-12);
        }
    }
}

#[test]
fn predict_many_equals_pointwise_predict_across_chunks() {
    let mut r = rng(2);
    let x = uniform_mat(30, 3, &mut r);
    let y = observations(x.as_ref(), 0.2, &mut r);
    for standardize in [false, true] {
        let opts = FitOptions {
            standardize,
            ..FitOptions::default()
        };
        let gp = ExactGp::fit(kernel3(), x.as_ref(), &y, 0.05, opts).unwrap();
        // 2 500 candidates: one full chunk of 2 048 and a partial one.
        let xs = uniform_mat(2500, 3, &mut r);
        let (means, vars) = gp.predict_many(xs.as_ref()).unwrap();
        assert_eq!(means.len(), 2500);
        for i in (0..2500).step_by(7) {
            let (m, v) = gp.predict(&row(xs.as_ref(), i)).unwrap();
            assert!(close(means[i], m, 1e-10), "mean {i}: {} vs {m}", means[i]);
            assert!((vars[i] - v).abs() < 1e-10, "var {i}: {} vs {v}", vars[i]);
        }
        // A row-major view and an empty batch.
        let xs_t = xs.transpose().to_owned();
        let (m2, v2) = gp.predict_many(xs_t.as_ref().transpose()).unwrap();
        assert_eq!(m2, means);
        assert_eq!(v2, vars);
        let (m0, v0) = gp.predict_many(Mat::<f64>::zeros(0, 3).as_ref()).unwrap();
        assert!(m0.is_empty() && v0.is_empty());
    }
}

#[test]
fn results_do_not_depend_on_the_rayon_thread_count() {
    let mut r = rng(21);
    let x = uniform_mat(600, 4, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let xs = uniform_mat(3000, 4, &mut r);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let k = SeArd::isotropic(1.0, 0.4, 4).unwrap();
                let gp = ExactGp::fit(k, x.as_ref(), &y, 1e-3, FitOptions::default()).unwrap();
                let (m, v) = gp.predict_many(xs.as_ref()).unwrap();
                (gp.alpha().to_vec(), m, v)
            })
    };
    assert_eq!(run(1), run(3));
}

#[test]
fn x_gradients_match_central_differences() {
    let mut r = rng(3);
    let x = uniform_mat(20, 3, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    for standardize in [false, true] {
        let opts = FitOptions {
            standardize,
            ..FitOptions::default()
        };
        let gp = ExactGp::fit(kernel3(), x.as_ref(), &y, 0.02, opts).unwrap();
        for _ in 0..5 {
            let x0: Vec<f64> = (0..3).map(|_| r.random::<f64>()).collect();
            let (mut dm, mut dv) = (vec![0.0; 3], vec![0.0; 3]);
            let (m, v) = gp.predict_grad(&x0, &mut dm, &mut dv).unwrap();
            let (m_ref, v_ref) = gp.predict(&x0).unwrap();
            assert!(close(m, m_ref, 1e-12) && close(v, v_ref, 1e-12));
            let h = 1e-6;
            for j in 0..3 {
                let (mut xp, mut xm) = (x0.clone(), x0.clone());
                xp[j] += h;
                xm[j] -= h;
                let (mp, vp) = gp.predict(&xp).unwrap();
                let (mm, vm) = gp.predict(&xm).unwrap();
                let (fd_m, fd_v) = ((mp - mm) / (2.0 * h), (vp - vm) / (2.0 * h));
                assert!(close(dm[j], fd_m, 1e-6), "dmean[{j}] {} vs {fd_m}", dm[j]);
                assert!(close(dv[j], fd_v, 1e-6), "dvar[{j}] {} vs {fd_v}", dv[j]);
            }
        }
    }
}

#[test]
fn lml_two_points_closed_form() {
    // K_y = [[a, b], [b, a]], a = s² + σ², b = s² exp(−r²/(2ℓ²)):
    // log p = −½ (a y1² − 2b y1 y2 + a y2²)/(a² − b²) − ½ log(a² − b²) − log 2π.
    let (s2, ell, noise) = (2.0, 0.7, 0.3);
    let x = Mat::from_fn(2, 1, |i, _| [0.1, 0.6][i]);
    let y = [1.3, -0.4];
    let gp = ExactGp::fit(
        SeArd::new(s2, vec![ell]).unwrap(),
        x.as_ref(),
        &y,
        noise,
        FitOptions::default(),
    )
    .unwrap();
    let a: f64 = s2 + noise;
    let b = s2 * (-(0.5f64 * 0.5) / (2.0 * ell * ell)).exp();
    let det = a * a - b * b;
    let quad = (a * y[0] * y[0] - 2.0 * b * y[0] * y[1] + a * y[1] * y[1]) / det;
    let expected = -0.5 * quad - 0.5 * det.ln() - (2.0 * std::f64::consts::PI).ln();
    assert!(close(gp.log_marginal_likelihood(), expected, 1e-13));
}

#[test]
fn lml_matches_dense_formula() {
    let mut r = rng(4);
    let x = uniform_mat(25, 3, &mut r);
    let y = observations(x.as_ref(), 0.3, &mut r);
    let k = kernel3();
    let noise = 0.04;
    let gp = ExactGp::fit(k.clone(), x.as_ref(), &y, noise, FitOptions::default()).unwrap();
    let ky = dense_ky(&k, x.as_ref(), noise);
    let lu = ky.partial_piv_lu();
    let inv = lu.inverse();
    let det = ky.determinant();
    let yv = Mat::from_fn(25, 1, |i, _| y[i]);
    let quad = (yv.transpose() * &inv * &yv)[(0, 0)];
    let expected = -0.5 * quad - 0.5 * det.ln() - 12.5 * (2.0 * std::f64::consts::PI).ln();
    assert!(close(gp.log_marginal_likelihood(), expected, 1e-10));
    // Without standardisation both units agree.
    assert_eq!(
        gp.log_marginal_likelihood(),
        gp.log_marginal_likelihood_y_units()
    );
}

/// FD check of `lml_grad` (and of `lml_and_grad_at`) for every hyperparameter incl. noise.
fn check_lml_grad<K: Kernel + Clone>(kernel: K, seed: u64) {
    let mut r = rng(seed);
    let x = uniform_mat(18, 3, &mut r);
    let y = observations(x.as_ref(), 0.3, &mut r);
    for standardize in [false, true] {
        let opts = FitOptions {
            standardize,
            ..FitOptions::default()
        };
        let gp = ExactGp::fit(kernel.clone(), x.as_ref(), &y, 0.05, opts).unwrap();
        let p = gp.log_params();
        assert_eq!(p.len(), kernel.n_params() + 1);
        let grad = gp.lml_grad();
        assert_eq!(grad.len(), p.len());
        let h = 1e-5;
        for k in 0..p.len() {
            let (mut pp, mut pm) = (p.clone(), p.clone());
            pp[k] += h;
            pm[k] -= h;
            let lp = gp
                .refit_with_log_params(&pp)
                .unwrap()
                .log_marginal_likelihood();
            let lm = gp
                .refit_with_log_params(&pm)
                .unwrap()
                .log_marginal_likelihood();
            let fd = (lp - lm) / (2.0 * h);
            assert!(
                close(grad[k], fd, 1e-6),
                "{kernel:?} param {k} (standardize {standardize}): {} vs {fd}",
                grad[k]
            );
        }
        // The free function computes the same thing.
        let (lml, g2) = lml_and_grad_at(gp.kernel(), x.as_ref(), &y, &p, opts).unwrap();
        assert!(close(lml, gp.log_marginal_likelihood(), 1e-12));
        for (a, b) in grad.iter().zip(&g2) {
            assert!(close(*a, *b, 1e-10));
        }
    }
}

#[test]
fn lml_grad_matches_finite_differences_default_contraction() {
    // TwoGroups uses the trait's default (pairwise) gram_grad_contract.
    check_lml_grad(
        TwoGroups {
            a: SeArd::new(1.2, vec![0.4]).unwrap(),
            b: SeArd::new(0.6, vec![0.3, 0.7]).unwrap(),
        },
        5,
    );
}

#[test]
fn lml_grad_matches_finite_differences_se_ard() {
    // SeArd has its own O(n² d) contraction.
    check_lml_grad(kernel3(), 5);
}

#[test]
fn lml_and_grad_at_checks_its_inputs() {
    let mut r = rng(6);
    let x = uniform_mat(5, 3, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let k = kernel3();
    let opts = FitOptions::default();
    assert!(matches!(
        lml_and_grad_at(&k, x.as_ref(), &y, &[0.0; 4], opts),
        Err(GpError::DimensionMismatch {
            expected: 5,
            got: 4,
            ..
        })
    ));
    assert!(matches!(
        lml_and_grad_at(&k, x.as_ref(), &y, &[0.0, 0.0, 0.0, 0.0, f64::NAN], opts),
        Err(GpError::InvalidHyperparameter { .. })
    ));
    assert!(matches!(
        lml_and_grad_at(
            &k,
            x.as_ref(),
            &y,
            &[0.0, f64::INFINITY, 0.0, 0.0, -3.0],
            opts
        ),
        Err(GpError::InvalidHyperparameter { .. })
    ));
    // −∞ log-noise is zero noise: allowed for distinct inputs.
    let (lml, g) = lml_and_grad_at(
        &k,
        x.as_ref(),
        &y,
        &[0.0, -1.0, -1.0, -1.0, f64::NEG_INFINITY],
        opts,
    )
    .unwrap();
    assert!(lml.is_finite());
    assert_eq!(g[4], 0.0);
}

/// Many appends, past the factor's spare capacity (3 points leave room for 8 more), so the
/// storage is regrown twice; the result must still equal a fresh fit.
#[test]
fn repeated_appends_past_spare_capacity_equal_fresh_fit() {
    let mut r = rng(17);
    let n = 30;
    let x = uniform_mat(n, 2, &mut r);
    let y = observations(x.as_ref(), 0.2, &mut r);
    let k = SeArd::isotropic(1.0, 0.3, 2).unwrap();
    for opts in [FitOptions::default(), FitOptions::standardized()] {
        let mut gp =
            ExactGp::fit(k.clone(), x.as_ref().subrows(0, 3), &y[..3], 0.01, opts).unwrap();
        for (i, &yi) in y.iter().enumerate().skip(3) {
            gp.append(&row(x.as_ref(), i), yi).unwrap();
        }
        // The standardised GP keeps its fit-time scaling; refit with that scaling.
        let fresh = ExactGp::from_state(gp.state()).unwrap();
        assert_eq!(gp.chol().nrows(), n);
        for i in 0..n {
            for j in 0..n {
                assert!((gp.chol()[(i, j)] - fresh.chol()[(i, j)]).abs() < 1e-10);
            }
            assert!((gp.alpha()[i] - fresh.alpha()[i]).abs() < 1e-9);
        }
        assert!(close(
            gp.log_marginal_likelihood(),
            fresh.log_marginal_likelihood(),
            1e-10
        ));
    }
}

#[test]
fn append_equals_fresh_fit() {
    let mut r = rng(7);
    let x = uniform_mat(21, 3, &mut r);
    let y = observations(x.as_ref(), 0.2, &mut r);
    let noise = 0.03;
    let first = x.as_ref().subrows(0, 16);
    let mut gp = ExactGp::fit(kernel3(), first, &y[..16], noise, FitOptions::default()).unwrap();
    for (i, &yi) in y.iter().enumerate().skip(16) {
        gp.append(&row(x.as_ref(), i), yi).unwrap();
    }
    let fresh = ExactGp::fit(kernel3(), x.as_ref(), &y, noise, FitOptions::default()).unwrap();
    assert_eq!(gp.n(), 21);
    for i in 0..21 {
        for j in 0..21 {
            assert!((gp.chol()[(i, j)] - fresh.chol()[(i, j)]).abs() < 1e-10);
        }
        assert!((gp.alpha()[i] - fresh.alpha()[i]).abs() < 1e-10);
        assert_eq!(row(gp.x(), i), row(fresh.x(), i));
    }
    for _ in 0..10 {
        let xs: Vec<f64> = (0..3).map(|_| r.random::<f64>()).collect();
        let (m1, v1) = gp.predict(&xs).unwrap();
        let (m2, v2) = fresh.predict(&xs).unwrap();
        assert!((m1 - m2).abs() < 1e-10 && (v1 - v2).abs() < 1e-10);
    }
    assert!(close(
        gp.log_marginal_likelihood(),
        fresh.log_marginal_likelihood(),
        1e-10
    ));
}

#[test]
fn append_keeps_scaling_frozen_and_rejects_bad_points() {
    let mut r = rng(8);
    let x = uniform_mat(12, 3, &mut r);
    let y = observations(x.as_ref(), 0.2, &mut r);
    let opts = FitOptions::standardized();
    let mut gp = ExactGp::fit(kernel3(), x.as_ref().subrows(0, 10), &y[..10], 0.05, opts).unwrap();
    let scaling = gp.scaling();
    assert_eq!(scaling, OutputScaling::from_data(&y[..10]));
    gp.append(&row(x.as_ref(), 10), y[10]).unwrap();
    gp.append(&row(x.as_ref(), 11), y[11]).unwrap();
    assert_eq!(gp.scaling(), scaling);
    // Reference: a fit on hand-standardised y with the frozen statistics.
    let ys: Vec<f64> = y
        .iter()
        .map(|v| (v - scaling.mean) / scaling.scale)
        .collect();
    let reference = ExactGp::fit(kernel3(), x.as_ref(), &ys, 0.05, FitOptions::default()).unwrap();
    for i in 0..12 {
        assert!((gp.alpha()[i] - reference.alpha()[i]).abs() < 1e-10);
    }

    // Bad appends leave the GP untouched.
    let before = gp.alpha().to_vec();
    assert!(matches!(
        gp.append(&[0.1, 0.2], 1.0),
        Err(GpError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        gp.append(&[0.1, f64::NAN, 0.3], 1.0),
        Err(GpError::NonFinite {
            what: "x",
            row: 1,
            ..
        })
    ));
    assert!(matches!(
        gp.append(&[0.1, 0.2, 0.3], f64::INFINITY),
        Err(GpError::NonFinite { what: "y", .. })
    ));
    assert_eq!(gp.alpha(), &before[..]);
    assert_eq!(gp.n(), 12);

    // Noise-free GP: appending an existing point is a duplicate.
    let mut noiseless = ExactGp::fit(
        kernel3(),
        x.as_ref().subrows(0, 5),
        &y[..5],
        0.0,
        FitOptions::default(),
    )
    .unwrap();
    assert!(matches!(
        noiseless.append(&row(x.as_ref(), 3), 0.0),
        Err(GpError::DuplicatePoints {
            first: 3,
            second: 5,
            ..
        })
    ));
    assert_eq!(noiseless.n(), 5);
}

#[test]
fn append_falls_back_to_jittered_refit() {
    // Noise-free 1-D GP; the new point is so close to an old one that the bordered pivot
    // vanishes. `append` must then refit with jitter rather than fail.
    let k = SeArd::new(1.0, vec![1.0]).unwrap();
    let x = Mat::from_fn(2, 1, |i, _| [0.0, 0.5][i]);
    let mut gp = ExactGp::fit(k, x.as_ref(), &[0.0, 1.0], 0.0, FitOptions::default()).unwrap();
    assert_eq!(gp.jitter(), 0.0);
    gp.append(&[1e-9], 0.0).unwrap();
    assert!(gp.jitter() > 0.0);
    assert_eq!(gp.n(), 3);
    let (m, _) = gp.predict(&[0.5]).unwrap();
    assert!((m - 1.0).abs() < 1e-3);
}

#[test]
fn standardisation_round_trip() {
    let mut r = rng(9);
    let x = uniform_mat(14, 3, &mut r);
    let y: Vec<f64> = observations(x.as_ref(), 0.2, &mut r)
        .iter()
        .map(|v| 100.0 + 40.0 * v)
        .collect();
    let noise = 0.02;
    let gp = ExactGp::fit(kernel3(), x.as_ref(), &y, noise, FitOptions::standardized()).unwrap();
    // By hand: population mean and sd.
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let sd = (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(close(gp.scaling().mean, mean, 1e-14) && close(gp.scaling().scale, sd, 1e-14));
    let ys: Vec<f64> = y.iter().map(|v| (v - mean) / sd).collect();
    let plain = ExactGp::fit(kernel3(), x.as_ref(), &ys, noise, FitOptions::default()).unwrap();
    assert!(close(gp.noise_var(), noise * sd * sd, 1e-14));
    assert!(close(Surrogate::noise_var(&gp), noise * sd * sd, 1e-14));
    assert_eq!(gp.model_noise_var(), noise);
    for _ in 0..10 {
        let xs: Vec<f64> = (0..3).map(|_| r.random::<f64>()).collect();
        let (m, v) = gp.predict(&xs).unwrap();
        let (ms, vs) = plain.predict(&xs).unwrap();
        assert!(close(m, mean + sd * ms, 1e-12));
        assert!(close(v, sd * sd * vs, 1e-12));
    }
    assert!(close(
        gp.log_marginal_likelihood(),
        plain.log_marginal_likelihood(),
        1e-12
    ));
    assert!(close(
        gp.log_marginal_likelihood_y_units(),
        plain.log_marginal_likelihood() - n * sd.ln(),
        1e-12
    ));
    // Constant data: scale falls back to 1.
    let flat = ExactGp::fit(
        kernel3(),
        x.as_ref(),
        &[5.0; 14],
        noise,
        FitOptions::standardized(),
    )
    .unwrap();
    assert_eq!(
        flat.scaling(),
        OutputScaling {
            mean: 5.0,
            scale: 1.0
        }
    );
    assert!(close(flat.predict(&[0.5, 0.5, 0.5]).unwrap().0, 5.0, 1e-12));
}

#[test]
fn bad_inputs_give_the_right_errors() {
    let mut r = rng(10);
    let x = uniform_mat(6, 3, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let k = kernel3();
    let opts = FitOptions::default();
    let fit = |x: MatRef<'_, f64>, y: &[f64], noise: f64| {
        ExactGp::fit(k.clone(), x, y, noise, opts).map(|_| ())
    };

    let mut bad_x = x.clone();
    bad_x[(4, 2)] = f64::NAN;
    assert!(matches!(
        fit(bad_x.as_ref(), &y, 0.1),
        Err(GpError::NonFinite { what: "X", row: 4, col: 2, value }) if value.is_nan()
    ));
    let mut bad_y = y.clone();
    bad_y[3] = f64::NEG_INFINITY;
    assert_eq!(
        fit(x.as_ref(), &bad_y, 0.1),
        Err(GpError::NonFinite {
            what: "y",
            row: 3,
            col: 0,
            value: f64::NEG_INFINITY
        })
    );
    assert_eq!(
        fit(x.as_ref(), &y[..5], 0.1),
        Err(GpError::DimensionMismatch {
            what: "y (one observation per row of X)",
            expected: 6,
            got: 5
        })
    );
    assert!(matches!(
        fit(x.as_ref().subcols(0, 2), &y, 0.1),
        Err(GpError::DimensionMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    assert_eq!(
        fit(x.as_ref().subrows(0, 0), &[], 0.1),
        Err(GpError::NoData)
    );
    assert_eq!(
        fit(Mat::<f64>::zeros(0, 0).as_ref(), &[], 0.1),
        Err(GpError::NoData)
    );
    for noise in [-1e-3, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            fit(x.as_ref(), &y, noise),
            Err(GpError::InvalidHyperparameter { ref name, .. }) if name == "noise_var"
        ));
    }
    // Duplicates: an error without noise, fine with noise.
    let mut dup = x.clone();
    for j in 0..3 {
        dup[(5, j)] = dup[(1, j)];
    }
    assert_eq!(
        fit(dup.as_ref(), &y, 0.0),
        Err(GpError::DuplicatePoints {
            first: 1,
            second: 5,
            noise_var: 0.0
        })
    );
    assert!(matches!(
        fit(dup.as_ref(), &y, 1e-13),
        Err(GpError::DuplicatePoints { .. })
    ));
    assert!(fit(dup.as_ref(), &y, 1e-3).is_ok());
    // A kernel with a NaN hyperparameter (its fields are public).
    let mut nan_kernel = kernel3();
    nan_kernel.lengthscales[1] = f64::NAN;
    assert!(matches!(
        ExactGp::fit(nan_kernel, x.as_ref(), &y, 0.1, opts),
        Err(GpError::InvalidHyperparameter { ref name, .. }) if name == "log_lengthscale[1]"
    ));
    // A bad jitter policy.
    let bad_policy = FitOptions {
        jitter: JitterPolicy {
            factor: 0.5,
            ..JitterPolicy::default()
        },
        ..opts
    };
    assert!(matches!(
        ExactGp::fit(k.clone(), x.as_ref(), &y, 0.1, bad_policy),
        Err(GpError::InvalidArgument { .. })
    ));

    // Queries.
    let gp = ExactGp::fit(k.clone(), x.as_ref(), &y, 0.1, opts).unwrap();
    assert!(matches!(
        gp.predict(&[0.1, 0.2]),
        Err(GpError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        gp.predict(&[0.1, f64::NAN, 0.2]),
        Err(GpError::NonFinite {
            what: "x",
            row: 1,
            ..
        })
    ));
    let (mut dm, mut dv) = (vec![0.0; 2], vec![0.0; 3]);
    assert!(matches!(
        gp.predict_grad(&[0.1, 0.2, 0.3], &mut dm, &mut dv),
        Err(GpError::DimensionMismatch { what: "dmean", .. })
    ));
    let mut xs = uniform_mat(4, 3, &mut r);
    assert!(matches!(
        gp.predict_many(xs.as_ref().subcols(0, 2)),
        Err(GpError::DimensionMismatch { .. })
    ));
    xs[(2, 0)] = f64::INFINITY;
    assert!(matches!(
        gp.predict_many(xs.as_ref()),
        Err(GpError::NonFinite {
            what: "xs",
            row: 2,
            col: 0,
            ..
        })
    ));
    assert!(matches!(
        gp.posterior_cov(xs.as_ref()),
        Err(GpError::NonFinite { .. })
    ));
    assert!(matches!(
        gp.refit_with_log_params(&[0.0; 3]),
        Err(GpError::DimensionMismatch { .. })
    ));
}

/// A deliberately broken "kernel": 1 on the diagonal, `offdiag` elsewhere (indefinite for
/// `offdiag > 1`, NaN to test the Gram check).
#[derive(Debug, Clone)]
struct BrokenKernel {
    offdiag: f64,
}

impl Kernel for BrokenKernel {
    fn dim(&self) -> usize {
        1
    }
    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        if a == b {
            1.0
        } else {
            self.offdiag
        }
    }
    fn eval_grad_a(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        grad[0] = 0.0;
        self.eval(a, b)
    }
    fn n_params(&self) -> usize {
        0
    }
    fn log_params(&self) -> Vec<f64> {
        vec![]
    }
    fn set_log_params(&mut self, _: &[f64]) -> Result<()> {
        Ok(())
    }
    fn log_param_bounds(&self) -> Vec<(f64, f64)> {
        vec![]
    }
    fn param_names(&self) -> Vec<String> {
        vec![]
    }
    fn eval_grad_params(&self, a: &[f64], b: &[f64], _: &mut [f64]) -> f64 {
        self.eval(a, b)
    }
}

#[test]
fn singular_and_broken_grams() {
    let x = Mat::from_fn(3, 1, |i, _| i as f64);
    let y = [0.0, 1.0, 2.0];
    let opts = FitOptions::default();
    assert_eq!(
        ExactGp::fit(BrokenKernel { offdiag: 2.0 }, x.as_ref(), &y, 0.0, opts).unwrap_err(),
        GpError::NotPositiveDefinite {
            n: 3,
            pivot: 1,
            retries: 7,
            last_jitter: 1e-4
        }
    );
    assert!(matches!(
        ExactGp::fit(
            BrokenKernel { offdiag: f64::NAN },
            x.as_ref(),
            &y,
            0.0,
            opts
        ),
        Err(GpError::NonFinite {
            what: "Gram matrix K(X, X) + noise_var·I",
            row: 1,
            col: 0,
            ..
        })
    ));
    // Numerically singular (two noise-free points 1e-9 apart): jitter escalation rescues it,
    // and without jitter it is an error.
    let k = SeArd::new(1.0, vec![1.0]).unwrap();
    let xs = Mat::from_fn(3, 1, |i, _| [0.0, 1e-9, 0.7][i]);
    let gp = ExactGp::fit(k.clone(), xs.as_ref(), &y, 0.0, opts).unwrap();
    assert_eq!(gp.jitter(), 1e-10);
    let no_jitter = FitOptions {
        jitter: JitterPolicy::none(),
        ..opts
    };
    assert!(matches!(
        ExactGp::fit(k, xs.as_ref(), &y, 0.0, no_jitter),
        Err(GpError::NotPositiveDefinite {
            n: 3,
            pivot: 1,
            retries: 0,
            ..
        })
    ));
}

#[test]
fn serde_state_round_trip() {
    let mut r = rng(11);
    let x = uniform_mat(9, 3, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let mut gp = ExactGp::fit(
        kernel3(),
        x.as_ref().subrows(0, 8),
        &y[..8],
        0.07,
        FitOptions::standardized(),
    )
    .unwrap();
    gp.append(&row(x.as_ref(), 8), y[8]).unwrap();
    let json = serde_json::to_string(&gp.state()).unwrap();
    let state: ExactGpState<SeArd> = serde_json::from_str(&json).unwrap();
    // serde_json (without its `float_roundtrip` feature) may move a float by one ulp.
    let orig = gp.state();
    let ulp_close = |a: f64, b: f64| (a - b).abs() <= 4.0 * f64::EPSILON * a.abs().max(b.abs());
    assert_eq!(state.kernel.lengthscales.len(), 3);
    assert!(ulp_close(state.kernel.signal_var, orig.kernel.signal_var));
    assert!(state.y.iter().zip(&orig.y).all(|(a, b)| ulp_close(*a, *b)));
    assert!(state
        .x
        .iter()
        .flatten()
        .zip(orig.x.iter().flatten())
        .all(|(a, b)| ulp_close(*a, *b)));
    assert!(ulp_close(state.noise_var, orig.noise_var));
    assert_eq!(state.opts, orig.opts);
    assert!(ulp_close(state.scaling.mean, orig.scaling.mean));
    assert!(ulp_close(state.scaling.scale, orig.scaling.scale));
    let back = ExactGp::from_state(state).unwrap();
    assert_eq!(back.n(), 9);
    for _ in 0..5 {
        let xs: Vec<f64> = (0..3).map(|_| r.random::<f64>()).collect();
        let (m1, v1) = gp.predict(&xs).unwrap();
        let (m2, v2) = back.predict(&xs).unwrap();
        assert!((m1 - m2).abs() < 1e-12 && (v1 - v2).abs() < 1e-12);
    }
    // In memory the stored scaling is reused exactly (not recomputed from all nine y), and the
    // refit equals the appended GP up to rounding.
    let exact = ExactGp::from_state(gp.state()).unwrap();
    assert_eq!(exact.scaling(), gp.scaling());
    assert_ne!(exact.scaling(), OutputScaling::from_data(gp.y()));
    for (a, b) in exact.alpha().iter().zip(gp.alpha()) {
        assert!((a - b).abs() < 1e-10);
    }
    // Ragged rows are rejected.
    let mut ragged = gp.state();
    ragged.x[2].pop();
    assert!(matches!(
        ExactGp::from_state(ragged),
        Err(GpError::DimensionMismatch { .. })
    ));
}

#[test]
fn posterior_cov_diagonal_matches_predict_and_is_psd() {
    let mut r = rng(12);
    let x = uniform_mat(12, 3, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let gp = ExactGp::fit(kernel3(), x.as_ref(), &y, 0.05, FitOptions::standardized()).unwrap();
    let xs = uniform_mat(6, 3, &mut r);
    let (means, cov) = gp.posterior_mean_cov(xs.as_ref()).unwrap();
    let (pm, pv) = gp.predict_many(xs.as_ref()).unwrap();
    for i in 0..6 {
        assert!(close(means[i], pm[i], 1e-12));
        assert!((cov[(i, i)] - pv[i]).abs() < 1e-10);
        for j in 0..6 {
            assert_eq!(cov[(i, j)], cov[(j, i)]);
        }
    }
    // Off-diagonal entries against the dense formula k(a,b) − k_aᵀ K_y⁻¹ k_b (model units).
    let k = kernel3();
    let ky_inv = dense_ky(&k, x.as_ref(), 0.05).partial_piv_lu().inverse();
    let s2 = gp.scaling().scale.powi(2);
    let ka = |i: usize| {
        Mat::from_fn(12, 1, |t, _| {
            k.eval(&row(x.as_ref(), t), &row(xs.as_ref(), i))
        })
    };
    let (k0, k3) = (ka(0), ka(3));
    let dense = k.eval(&row(xs.as_ref(), 0), &row(xs.as_ref(), 3))
        - (k0.transpose() * &ky_inv * &k3)[(0, 0)];
    assert!((cov[(0, 3)] - s2 * dense).abs() < 1e-10);
    let eig = cov.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    assert!(eig.iter().all(|&e| e > -1e-10));
}

#[test]
fn posterior_samples_have_the_posterior_covariance() {
    let mut r = rng(13);
    let x = uniform_mat(10, 3, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let gp = ExactGp::fit(kernel3(), x.as_ref(), &y, 0.05, FitOptions::default()).unwrap();
    // Four points, two of them close together (strongly correlated).
    let mut xs = uniform_mat(4, 3, &mut r);
    for j in 0..3 {
        xs[(3, j)] = xs[(2, j)] + 0.05;
    }
    let (mean, cov) = gp.posterior_mean_cov(xs.as_ref()).unwrap();
    let n_samples = 20_000;
    let samples = gp
        .sample_posterior(xs.as_ref(), n_samples, &mut rng(99))
        .unwrap();
    assert_eq!((samples.nrows(), samples.ncols()), (4, n_samples));
    let ns = n_samples as f64;
    let emp_mean: Vec<f64> = (0..4)
        .map(|i| (0..n_samples).map(|s| samples[(i, s)]).sum::<f64>() / ns)
        .collect();
    for i in 0..4 {
        // 5 standard errors of the sample mean.
        let se = (cov[(i, i)] / ns).sqrt();
        assert!((emp_mean[i] - mean[i]).abs() < 5.0 * se + 1e-12, "mean {i}");
        for j in 0..4 {
            let emp = (0..n_samples)
                .map(|s| (samples[(i, s)] - emp_mean[i]) * (samples[(j, s)] - emp_mean[j]))
                .sum::<f64>()
                / (ns - 1.0);
            // Gaussian: Var(ĉ_ij) = (c_ii c_jj + c_ij²)/N; allow 5 standard errors.
            let se = ((cov[(i, i)] * cov[(j, j)] + cov[(i, j)].powi(2)) / ns).sqrt();
            assert!(
                (emp - cov[(i, j)]).abs() < 5.0 * se,
                "cov[{i},{j}]: {emp} vs {} (se {se})",
                cov[(i, j)]
            );
        }
    }
    // Same seed, same draws.
    let again = gp.sample_posterior(xs.as_ref(), 3, &mut rng(99)).unwrap();
    for i in 0..4 {
        for s in 0..3 {
            assert_eq!(again[(i, s)], samples[(i, s)]);
        }
    }
}

#[test]
fn samples_at_noise_free_training_points_are_the_data() {
    // Posterior covariance exactly singular at the training inputs: the sampler must cope
    // (jitter or eigen fallback) and return the data up to the tiny jitter.
    let k = SeArd::new(1.0, vec![0.3]).unwrap();
    let x = Mat::from_fn(3, 1, |i, _| [0.1, 0.5, 0.9][i]);
    let y = [1.0, -1.0, 0.5];
    let gp = ExactGp::fit(k, x.as_ref(), &y, 0.0, FitOptions::default()).unwrap();
    let s = gp.sample_posterior(x.as_ref(), 5, &mut rng(1)).unwrap();
    for i in 0..3 {
        for t in 0..5 {
            assert!((s[(i, t)] - y[i]).abs() < 1e-3, "{} vs {}", s[(i, t)], y[i]);
        }
    }
}

/// Two SE components on disjoint dimensions (a hand-rolled additive kernel for the component
/// posterior test).
#[derive(Debug, Clone)]
struct TwoGroups {
    a: SeArd,
    b: SeArd,
}

impl Kernel for TwoGroups {
    fn dim(&self) -> usize {
        3
    }
    fn eval(&self, x: &[f64], z: &[f64]) -> f64 {
        self.a.eval(&x[..1], &z[..1]) + self.b.eval(&x[1..], &z[1..])
    }
    fn eval_grad_a(&self, x: &[f64], z: &[f64], grad: &mut [f64]) -> f64 {
        let ka = self.a.eval_grad_a(&x[..1], &z[..1], &mut grad[..1]);
        let kb = self.b.eval_grad_a(&x[1..], &z[1..], &mut grad[1..]);
        ka + kb
    }
    fn n_params(&self) -> usize {
        self.a.n_params() + self.b.n_params()
    }
    fn log_params(&self) -> Vec<f64> {
        let mut p = self.a.log_params();
        p.extend(self.b.log_params());
        p
    }
    fn set_log_params(&mut self, p: &[f64]) -> Result<()> {
        let na = self.a.n_params();
        self.a.set_log_params(&p[..na])?;
        self.b.set_log_params(&p[na..])
    }
    fn log_param_bounds(&self) -> Vec<(f64, f64)> {
        let mut p = self.a.log_param_bounds();
        p.extend(self.b.log_param_bounds());
        p
    }
    fn param_names(&self) -> Vec<String> {
        let mut p = self.a.param_names();
        p.extend(self.b.param_names());
        p
    }
    fn eval_grad_params(&self, x: &[f64], z: &[f64], g: &mut [f64]) -> f64 {
        let na = self.a.n_params();
        let ka = self.a.eval_grad_params(&x[..1], &z[..1], &mut g[..na]);
        let kb = self.b.eval_grad_params(&x[1..], &z[1..], &mut g[na..]);
        ka + kb
    }
}

#[test]
fn component_posteriors_add_up_and_have_correct_gradients() {
    let mut r = rng(14);
    let x = uniform_mat(16, 3, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let k = TwoGroups {
        a: SeArd::new(1.0, vec![0.4]).unwrap(),
        b: SeArd::new(0.5, vec![0.3, 0.6]).unwrap(),
    };
    let gp = ExactGp::fit(k.clone(), x.as_ref(), &y, 0.02, FitOptions::standardized()).unwrap();
    let ca = |xq: &[f64], xi: &[f64]| k.a.eval(&xq[..1], &xi[..1]);
    let cb = |xq: &[f64], xi: &[f64]| k.b.eval(&xq[1..], &xi[1..]);
    for _ in 0..5 {
        let xq: Vec<f64> = (0..3).map(|_| r.random::<f64>()).collect();
        let (ma, va) = gp.predict_component(&xq, ca, k.a.signal_var).unwrap();
        let (mb, vb) = gp.predict_component(&xq, cb, k.b.signal_var).unwrap();
        let (m, v) = gp.predict(&xq).unwrap();
        // μ = offset + μ_a + μ_b, and each component variance is below its prior.
        assert!(close(m, gp.scaling().mean + ma + mb, 1e-12));
        let s2 = gp.scaling().scale.powi(2);
        assert!(va <= s2 * k.a.signal_var && vb <= s2 * k.b.signal_var && va >= 0.0);
        // Var(f) = Var(f_a) + Var(f_b) + 2 Cov(f_a, f_b) ≥ 0; the covariance is negative here.
        assert!(v <= va + vb + 1e-12);
        // The component with the full kernel is the full posterior (minus the offset).
        let (mf, vf) = gp
            .predict_component(&xq, |a, b| k.eval(a, b), k.eval(&xq, &xq))
            .unwrap();
        assert!(close(mf + gp.scaling().mean, m, 1e-12) && close(vf, v, 1e-12));
        // Component gradients against central differences.
        let (mut dm, mut dv) = (vec![0.0; 3], vec![0.0; 3]);
        let cgrad = |xq: &[f64], xi: &[f64], g: &mut [f64]| {
            g.fill(0.0);
            k.b.eval_grad_a(&xq[1..], &xi[1..], &mut g[1..])
        };
        let (mg, vg) = gp
            .predict_component_grad(&xq, cgrad, k.b.signal_var, &mut dm, &mut dv)
            .unwrap();
        assert!(close(mg, mb, 1e-12) && close(vg, vb, 1e-12));
        let h = 1e-6;
        for j in 0..3 {
            let (mut xp, mut xm) = (xq.clone(), xq.clone());
            xp[j] += h;
            xm[j] -= h;
            let (mp, vp) = gp.predict_component(&xp, cb, k.b.signal_var).unwrap();
            let (mm, vm) = gp.predict_component(&xm, cb, k.b.signal_var).unwrap();
            assert!(close(dm[j], (mp - mm) / (2.0 * h), 1e-6));
            assert!(close(dv[j], (vp - vm) / (2.0 * h), 1e-6));
        }
        assert_eq!(dm[0], 0.0);
    }
}

mod random {
    use super::{rng, row, uniform_mat, ExactGp, FitOptions, SeArd, Surrogate};
    use proptest::prelude::*;
    use rand::Rng;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn predictions_finite_and_variances_nonnegative(
            seed in 0u64..10_000,
            n in 1usize..12,
            d in 1usize..4,
            log_s2 in -4.0f64..4.0,
            log_ell in -3.0f64..2.0,
            log_noise in -14.0f64..1.0,
            y_scale in 1e-3f64..1e3,
            standardize in any::<bool>(),
        ) {
            let mut r = rng(seed);
            let x = uniform_mat(n, d, &mut r);
            let y: Vec<f64> = (0..n).map(|_| y_scale * (r.random::<f64>() - 0.5)).collect();
            let k = SeArd::new(log_s2.exp(), vec![log_ell.exp(); d]).unwrap();
            let opts = FitOptions { standardize, ..FitOptions::default() };
            let gp = ExactGp::fit(k, x.as_ref(), &y, log_noise.exp(), opts).unwrap();
            let xs = uniform_mat(7, d, &mut r);
            let (means, vars) = gp.predict_many(xs.as_ref()).unwrap();
            for (m, v) in means.iter().zip(&vars) {
                prop_assert!(m.is_finite() && v.is_finite() && *v >= 0.0);
            }
            let (mut dm, mut dv) = (vec![0.0; d], vec![0.0; d]);
            let (m, v) = gp.predict_grad(&row(xs.as_ref(), 0), &mut dm, &mut dv).unwrap();
            prop_assert!(m.is_finite() && v >= 0.0);
            prop_assert!(dm.iter().chain(&dv).all(|g| g.is_finite()));
            prop_assert!(gp.log_marginal_likelihood().is_finite());
            prop_assert!(gp.lml_grad().iter().all(|g| g.is_finite()));
        }
    }
}

/// Timing at the benchmark size (n = 4000, m = 10 000, d = 10). Run with
/// `cargo test --release -p gp-core --test exact_gp -- --ignored --nocapture`.
#[test]
#[ignore]
fn timing_fit_and_predict_many_at_benchmark_size() {
    let mut r = rng(15);
    let (n, m, d) = (4000, 10_000, 10);
    let x = uniform_mat(n, d, &mut r);
    let y = observations(x.as_ref(), 0.1, &mut r);
    let xs = uniform_mat(m, d, &mut r);
    let k = SeArd::isotropic(1.0, 0.5, d).unwrap();
    let t0 = std::time::Instant::now();
    let gp = ExactGp::fit(k, x.as_ref(), &y, 1e-2, FitOptions::default()).unwrap();
    let t1 = std::time::Instant::now();
    let (means, vars) = gp.predict_many(xs.as_ref()).unwrap();
    let t2 = std::time::Instant::now();
    println!(
        "fit {:.3} s, predict_many {:.3} s, total {:.3} s",
        (t1 - t0).as_secs_f64(),
        (t2 - t1).as_secs_f64(),
        (t2 - t0).as_secs_f64()
    );
    assert!(means.iter().chain(&vars).all(|v| v.is_finite()));
}
