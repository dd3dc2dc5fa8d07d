//! Tests of `FeatureGp` (Bayesian linear regression, thesis ch. 8 §1.3) against the exact-GP
//! formulas with `K = ΦΦᵀ`, finite differences and Monte Carlo.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};
use gp_core::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// `φ_i(x) = scale · tanh(w_iᵀx + b_i)`: an arbitrary smooth feature map with random
/// parameters, so `Φ` is a generic dense matrix.
#[derive(Debug)]
struct TanhFeatures {
    w: Mat<f64>,
    b: Vec<f64>,
    scale: f64,
}

impl TanhFeatures {
    fn random(n_features: usize, d: usize, rng: &mut ChaCha8Rng) -> Self {
        Self {
            w: Mat::from_fn(n_features, d, |_, _| {
                2.0 * rng.sample::<f64, _>(StandardNormal)
            }),
            b: (0..n_features)
                .map(|_| rng.sample(StandardNormal))
                .collect(),
            scale: 0.8,
        }
    }
}

impl FeatureMap for TanhFeatures {
    fn dim(&self) -> usize {
        self.w.ncols()
    }
    fn n_features(&self) -> usize {
        self.b.len()
    }
    fn features(&self, x: &[f64], phi: &mut [f64]) {
        for (i, p) in phi.iter_mut().enumerate() {
            let a: f64 = self.b[i] + (0..x.len()).map(|j| self.w[(i, j)] * x[j]).sum::<f64>();
            *p = self.scale * a.tanh();
        }
    }
    fn features_jacobian(&self, x: &[f64], phi: &mut [f64], jac: &mut [f64]) {
        let d = x.len();
        for (i, p) in phi.iter_mut().enumerate() {
            let a: f64 = self.b[i] + (0..d).map(|j| self.w[(i, j)] * x[j]).sum::<f64>();
            let t = a.tanh();
            *p = self.scale * t;
            for j in 0..d {
                jac[i * d + j] = self.scale * (1.0 - t * t) * self.w[(i, j)];
            }
        }
    }
}

fn random_data(n: usize, d: usize, rng: &mut ChaCha8Rng) -> (Mat<f64>, Vec<f64>) {
    let x = Mat::from_fn(n, d, |_, _| rng.random::<f64>());
    let y = (0..n).map(|_| rng.sample(StandardNormal)).collect();
    (x, y)
}

fn row(x: MatRef<'_, f64>, i: usize) -> Vec<f64> {
    (0..x.ncols()).map(|j| x[(i, j)]).collect()
}

fn rel_close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs())
}

/// Exact GP with `K = ΦΦᵀ` (ch. 8 §1.1), by a dense Cholesky of `ΦΦᵀ + σ²I`: returns the log
/// marginal likelihood and a predictor for mean and latent variance.
struct ExactReference {
    phi: Mat<f64>,
    llt: faer::linalg::solvers::Llt<f64>,
    alpha: Mat<f64>,
    lml: f64,
}

impl ExactReference {
    fn new(phi: Mat<f64>, y: &[f64], noise_var: f64) -> Self {
        let n = phi.nrows();
        let mut ky = &phi * phi.transpose();
        for i in 0..n {
            ky[(i, i)] += noise_var;
        }
        let llt = ky.llt(Side::Lower).unwrap();
        let ycol = MatRef::from_column_major_slice(y, n, 1);
        let alpha = llt.solve(ycol);
        let quad: f64 = (0..n).map(|i| y[i] * alpha[(i, 0)]).sum();
        let logdet: f64 = 2.0 * (0..n).map(|i| llt.L()[(i, i)].ln()).sum::<f64>();
        let lml = -0.5 * quad - 0.5 * logdet - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        Self {
            phi,
            llt,
            alpha,
            lml,
        }
    }

    fn predict(&self, phi_star: &[f64]) -> (f64, f64) {
        let n = self.phi.nrows();
        let pstar = MatRef::from_column_major_slice(phi_star, phi_star.len(), 1);
        let kstar = &self.phi * pstar;
        let mean: f64 = (0..n).map(|i| kstar[(i, 0)] * self.alpha[(i, 0)]).sum();
        let v = self.llt.solve(&kstar);
        let kss: f64 = phi_star.iter().map(|p| p * p).sum();
        let var = kss - (0..n).map(|i| kstar[(i, 0)] * v[(i, 0)]).sum::<f64>();
        (mean, var)
    }
}

/// ch. 8 §1.3: for random Φ and y, the BLR log marginal likelihood, mean and variance equal the
/// exact-GP formulas with K = ΦΦᵀ to 1e-9 relative (D < n, D > n and D = n; two noise levels).
#[test]
fn blr_equals_exact_gp_with_kernel_phi_phi_t() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let d = 3;
    for &(n, nf) in &[(25, 6), (8, 20), (15, 15)] {
        for &noise_var in &[0.3, 1e-2] {
            let feats = TanhFeatures::random(nf, d, &mut rng);
            let (x, y) = random_data(n, d, &mut rng);
            let phi = feats.feature_matrix(x.as_ref());
            let reference = ExactReference::new(phi, &y, noise_var);
            let gp = FeatureGp::fit(&feats, x.as_ref(), &y, noise_var).unwrap();
            assert!(
                rel_close(gp.log_marginal_likelihood(), reference.lml, 1e-9),
                "lml {} vs exact {} (n={n}, D={nf}, σ²={noise_var})",
                gp.log_marginal_likelihood(),
                reference.lml
            );
            let (xs, _) = random_data(6, d, &mut rng);
            for i in 0..xs.nrows() {
                let xi = row(xs.as_ref(), i);
                let mut phi_star = vec![0.0; nf];
                feats.features(&xi, &mut phi_star);
                let (m_ref, v_ref) = reference.predict(&phi_star);
                let (m, v) = gp.predict(&xi).unwrap();
                assert!(rel_close(m, m_ref, 1e-9), "mean {m} vs {m_ref}");
                assert!(rel_close(v, v_ref, 1e-9), "var {v} vs {v_ref}");
            }
            // Training points too (where the variance is smallest).
            let x0 = row(x.as_ref(), 0);
            let mut phi0 = vec![0.0; nf];
            feats.features(&x0, &mut phi0);
            let (m_ref, v_ref) = reference.predict(&phi0);
            let (m, v) = gp.predict(&x0).unwrap();
            assert!(rel_close(m, m_ref, 1e-9) && rel_close(v, v_ref, 1e-9));
        }
    }
}

/// The weight posterior is `N(θ, (ΦᵀΦ/σ² + I)⁻¹)` with `θ = σ⁻² Σ Φᵀy` (the spec's first form).
#[test]
fn weight_posterior_matches_the_covariance_form() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (n, d, nf, noise_var) = (12, 2, 7, 0.05);
    let feats = TanhFeatures::random(nf, d, &mut rng);
    let (x, y) = random_data(n, d, &mut rng);
    let gp = FeatureGp::fit(&feats, x.as_ref(), &y, noise_var).unwrap();
    let phi = feats.feature_matrix(x.as_ref());
    let mut p = phi.transpose() * &phi;
    for i in 0..nf {
        for j in 0..nf {
            p[(i, j)] /= noise_var;
        }
        p[(i, i)] += 1.0;
    }
    let p_llt = p.llt(Side::Lower).unwrap();
    let sigma = p_llt.solve(Mat::<f64>::identity(nf, nf));
    let ycol = MatRef::from_column_major_slice(&y, n, 1);
    let theta = &sigma * (phi.transpose() * ycol);
    let cov = gp.weight_cov();
    for i in 0..nf {
        assert!((gp.weight_mean()[i] - theta[(i, 0)] / noise_var).abs() < 1e-9);
        for j in 0..nf {
            assert!((cov[(i, j)] - sigma[(i, j)]).abs() < 1e-10);
        }
    }
}

/// Empirical mean and covariance of `sample_weights` agree with `weight_mean`/`weight_cov`
/// within Monte-Carlo error (5 standard errors per entry).
#[test]
fn weight_samples_have_the_posterior_moments() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (n, d, nf, noise_var) = (10, 2, 4, 0.2);
    let feats = TanhFeatures::random(nf, d, &mut rng);
    let (x, y) = random_data(n, d, &mut rng);
    let gp = FeatureGp::fit(&feats, x.as_ref(), &y, noise_var).unwrap();
    let cov = gp.weight_cov();
    let n_samples = 20_000;
    let mut sum = vec![0.0; nf];
    let mut outer = Mat::<f64>::zeros(nf, nf);
    let mean = gp.weight_mean().to_vec();
    for _ in 0..n_samples {
        let w = gp.sample_weights(&mut rng);
        for i in 0..nf {
            sum[i] += w[i];
            for j in 0..nf {
                outer[(i, j)] += (w[i] - mean[i]) * (w[j] - mean[j]);
            }
        }
    }
    let ns = n_samples as f64;
    for i in 0..nf {
        let se = (cov[(i, i)] / ns).sqrt();
        assert!((sum[i] / ns - mean[i]).abs() < 5.0 * se, "mean[{i}]");
        for j in 0..nf {
            let se = ((cov[(i, i)] * cov[(j, j)] + cov[(i, j)].powi(2)) / ns).sqrt();
            assert!(
                (outer[(i, j)] / ns - cov[(i, j)]).abs() < 5.0 * se,
                "cov[{i},{j}]"
            );
        }
    }
}

/// `predict_grad` against central finite differences; `predict_many` equals `predict`.
#[test]
fn gradients_and_batches_are_consistent() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let (n, d, nf, noise_var) = (20, 3, 9, 0.1);
    let feats = TanhFeatures::random(nf, d, &mut rng);
    let (x, y) = random_data(n, d, &mut rng);
    let gp = FeatureGp::fit(feats, x.as_ref(), &y, noise_var).unwrap();
    let (xs, _) = random_data(5, d, &mut rng);
    let (means, vars) = gp.predict_many(xs.as_ref()).unwrap();
    let h = 1e-6;
    for i in 0..xs.nrows() {
        let xi = row(xs.as_ref(), i);
        let (m, v) = gp.predict(&xi).unwrap();
        assert!((m - means[i]).abs() < 1e-12 && (v - vars[i]).abs() < 1e-12);
        let (mut dm, mut dv) = (vec![0.0; d], vec![0.0; d]);
        let (m2, v2) = gp.predict_grad(&xi, &mut dm, &mut dv).unwrap();
        assert!((m - m2).abs() < 1e-12 && (v - v2).abs() < 1e-12);
        for j in 0..d {
            let (mut xp, mut xm) = (xi.clone(), xi.clone());
            xp[j] += h;
            xm[j] -= h;
            let (mp, vp) = gp.predict(&xp).unwrap();
            let (mm, vm) = gp.predict(&xm).unwrap();
            let (fd_m, fd_v) = ((mp - mm) / (2.0 * h), (vp - vm) / (2.0 * h));
            assert!(
                (dm[j] - fd_m).abs() < 1e-6 * (1.0 + fd_m.abs()),
                "dmean[{j}]"
            );
            assert!(
                (dv[j] - fd_v).abs() < 1e-6 * (1.0 + fd_v.abs()),
                "dvar[{j}]"
            );
        }
    }
}

/// A feature GP over RFF of an SE kernel is close to the exact SE GP when D ≫ n (sanity check
/// that the pieces fit together; the RFF error is O(1/sqrt(D))).
#[test]
fn rff_feature_gp_approximates_the_exact_gp() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let kernel = SeArd::new(1.0, vec![0.3, 0.5]).unwrap();
    let (n, d, noise_var) = (15, 2, 0.05);
    let feats = RandomFourierFeatures::from_se_ard(&kernel, 1500, &mut rng).unwrap();
    let (x, y) = random_data(n, d, &mut rng);
    let gp = FeatureGp::fit(feats, x.as_ref(), &y, noise_var).unwrap();
    // Exact SE GP by a dense solve.
    let mut ky = kernel.gram(x.as_ref());
    for i in 0..n {
        ky[(i, i)] += noise_var;
    }
    let llt = ky.llt(Side::Lower).unwrap();
    let alpha = llt.solve(MatRef::from_column_major_slice(&y, n, 1));
    for t in 0..5 {
        let xt = vec![0.2 * t as f64, 0.9 - 0.15 * t as f64];
        let k: Vec<f64> = (0..n)
            .map(|i| kernel.eval(&row(x.as_ref(), i), &xt))
            .collect();
        let kcol = MatRef::from_column_major_slice(&k, n, 1);
        let mean: f64 = (0..n).map(|i| k[i] * alpha[(i, 0)]).sum();
        let v = llt.solve(kcol);
        let var = 1.0 - (0..n).map(|i| k[i] * v[(i, 0)]).sum::<f64>();
        let (m_rff, v_rff) = gp.predict(&xt).unwrap();
        assert!(
            (m_rff - mean).abs() < 0.15 * (1.0 + mean.abs()),
            "{m_rff} vs {mean}"
        );
        assert!((v_rff - var).abs() < 0.05, "{v_rff} vs {var}");
    }
}

/// ch. 8 §1.5 (variance starvation, qualitative, scaled down from D = 1000, n = 5000): with
/// D = 50 random features, the BLR variance just outside the data keeps collapsing as n grows
/// past D, while the exact GP's variance there stays at a proper level (a positive limit).
#[test]
fn variance_starvation_with_many_more_points_than_features() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (signal_var, noise_var) = (1.0, 0.01);
    let kernel = SeArd::new(signal_var, vec![1.0]).unwrap();
    let feats = RandomFourierFeatures::from_se_ard(&kernel, 50, &mut rng).unwrap();
    // Inputs uniform on ch. 8 §1.5's interval [−10, 0.5]; the query x = 2 is 1.5 lengthscales
    // past its end. (The variance does not depend on y.)
    let x_far = [2.0];
    let mut data = |n: usize| Mat::from_fn(n, 1, |_, _| -10.0 + 10.5 * rng.random::<f64>());
    let rff_var = |x: &Mat<f64>| {
        let y = vec![0.0; x.nrows()];
        let gp = FeatureGp::fit(&feats, x.as_ref(), &y, noise_var).unwrap();
        gp.predict(&x_far).unwrap().1
    };
    let exact_var = |x: &Mat<f64>| {
        let n = x.nrows();
        let mut ky = kernel.gram(x.as_ref());
        for i in 0..n {
            ky[(i, i)] += noise_var;
        }
        let llt = ky.llt(Side::Lower).unwrap();
        let k: Vec<f64> = (0..n).map(|i| kernel.eval(&[x[(i, 0)]], &x_far)).collect();
        let v = llt.solve(MatRef::from_column_major_slice(&k, n, 1));
        signal_var - (0..n).map(|i| k[i] * v[(i, 0)]).sum::<f64>()
    };
    let (x_few, x_many) = (data(100), data(2000));
    let (rff_few, rff_many) = (rff_var(&x_few), rff_var(&x_many));
    let (exact_few, exact_many) = (exact_var(&x_few), exact_var(&x_many));
    // The exact GP converges to a positive limit (its variance only drops as the data edge
    // creeps towards 0.5); the RFF/exact ratio keeps falling.
    assert!(
        exact_many > 0.4,
        "exact GP keeps its band: {exact_few} (n=100), {exact_many} (n=2000)"
    );
    let (ratio_few, ratio_many) = (rff_few / exact_few, rff_many / exact_many);
    assert!(
        ratio_many < 0.5 * ratio_few,
        "RFF/exact variance ratio keeps shrinking with n: {ratio_few} → {ratio_many}"
    );
    assert!(
        rff_many < 0.3 * exact_many,
        "RFF variance {rff_many} starves vs exact {exact_many} at n = 2000"
    );
}

/// Bad input gives an `Err` naming the problem.
#[test]
fn bad_input_is_rejected_with_a_named_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let feats = TanhFeatures::random(5, 2, &mut rng);
    let (x, y) = random_data(6, 2, &mut rng);
    let fit = |x: MatRef<'_, f64>, y: &[f64], s2: f64| FeatureGp::fit(&feats, x, y, s2);

    let mut xn = x.clone();
    xn[(3, 1)] = f64::NAN;
    assert!(matches!(
        fit(xn.as_ref(), &y, 0.1),
        Err(GpError::NonFinite {
            what: "X",
            row: 3,
            col: 1,
            ..
        })
    ));
    let mut yn = y.clone();
    yn[2] = f64::INFINITY;
    assert!(matches!(
        fit(x.as_ref(), &yn, 0.1),
        Err(GpError::NonFinite {
            what: "y",
            row: 2,
            ..
        })
    ));
    assert!(matches!(
        fit(x.as_ref(), &y[..5], 0.1),
        Err(GpError::DimensionMismatch {
            expected: 6,
            got: 5,
            ..
        })
    ));
    let x3 = Mat::<f64>::zeros(6, 3);
    assert!(matches!(
        fit(x3.as_ref(), &y, 0.1),
        Err(GpError::DimensionMismatch {
            expected: 2,
            got: 3,
            ..
        })
    ));
    for s2 in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        match fit(x.as_ref(), &y, s2) {
            Err(GpError::InvalidHyperparameter { name, .. }) => assert_eq!(name, "noise_var"),
            other => panic!("noise {s2}: {other:?}"),
        }
    }
    let empty = Mat::<f64>::zeros(0, 2);
    assert!(matches!(
        fit(empty.as_ref(), &[], 0.1),
        Err(GpError::NoData)
    ));
    let no_features = TanhFeatures::random(0, 2, &mut rng);
    assert!(matches!(
        FeatureGp::fit(no_features, x.as_ref(), &y, 0.1),
        Err(GpError::InvalidArgument {
            what: "n_features",
            ..
        })
    ));

    let gp = fit(x.as_ref(), &y, 0.1).unwrap();
    assert!(matches!(
        gp.predict(&[0.1]),
        Err(GpError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        gp.predict(&[0.1, f64::NAN]),
        Err(GpError::NonFinite {
            what: "x",
            row: 1,
            ..
        })
    ));
    let (mut g1, mut g2) = (vec![0.0; 1], vec![0.0; 2]);
    assert!(gp.predict_grad(&[0.1, 0.2], &mut g1, &mut g2).is_err());
    assert!(gp.predict_many(Mat::<f64>::zeros(3, 4).as_ref()).is_err());
}
