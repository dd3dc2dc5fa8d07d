//! Tests of random Fourier features and RFF posterior samples (thesis ch. 6 §1.6, §5.2;
//! ch. 8 §1.4): kernel approximation and its 1/sqrt(D) rate for every spectral family, primal
//! vs dual posterior draws in distribution, gradients, batches, additive components, bad input.

use faer::{Mat, MatRef};
use gp_core::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

fn points(n: usize, d: usize, seed: u64) -> Mat<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mat::from_fn(n, d, |_, _| rng.random::<f64>())
}

fn row(x: MatRef<'_, f64>, i: usize) -> Vec<f64> {
    (0..x.ncols()).map(|j| x[(i, j)]).collect()
}

/// A named kernel family: (name, groups, one spectral density per group).
type Family = (&'static str, Vec<Vec<usize>>, Vec<SpectralDensity>);

/// The spectral families under test (SE, Matérn 1/2, 3/2, 5/2, Laplace), each on d = 3 inputs,
/// plus an additive mix over groups {0, 2} (SE), {1} (Laplace), {3} (Matérn 5/2) on d = 4.
fn families() -> Vec<Family> {
    use SpectralDensity::*;
    let one = |s: SpectralDensity| vec![s];
    let all3 = vec![vec![0, 1, 2]];
    vec![
        (
            "se",
            all3.clone(),
            one(SquaredExponential {
                signal_var: 1.5,
                lengthscales: vec![0.3, 0.6, 1.0],
            }),
        ),
        (
            "matern32",
            all3.clone(),
            one(Matern {
                nu: 1.5,
                signal_var: 0.8,
                lengthscales: vec![0.4, 0.5, 0.9],
            }),
        ),
        (
            "matern12",
            all3.clone(),
            one(Matern {
                nu: 0.5,
                signal_var: 1.0,
                lengthscales: vec![0.5, 0.8, 0.6],
            }),
        ),
        (
            "matern52",
            all3.clone(),
            one(Matern {
                nu: 2.5,
                signal_var: 1.0,
                lengthscales: vec![0.35, 0.7, 0.5],
            }),
        ),
        (
            "laplace",
            all3,
            one(Laplace {
                signal_var: 1.2,
                rates: vec![2.0, 1.0, 3.0],
            }),
        ),
        (
            "additive",
            vec![vec![0, 2], vec![1], vec![3]],
            vec![
                SquaredExponential {
                    signal_var: 0.7,
                    lengthscales: vec![0.3, 0.5],
                },
                Laplace {
                    signal_var: 0.5,
                    rates: vec![2.5],
                },
                Matern {
                    nu: 2.5,
                    signal_var: 0.4,
                    lengthscales: vec![0.4],
                },
            ],
        ),
    ]
}

fn build(
    groups: &[Vec<usize>],
    comps: &[SpectralDensity],
    n_features: usize,
    seed: u64,
) -> RandomFourierFeatures {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    RandomFourierFeatures::additive(groups.to_vec(), comps.to_vec(), n_features, &mut rng).unwrap()
}

/// Squared errors `(φ(x_i)ᵀφ(x_j) − k(x_i, x_j))²` over all pairs `i ≤ j`.
fn kernel_sq_errors(f: &RandomFourierFeatures, x: MatRef<'_, f64>) -> Vec<f64> {
    let phi = f.feature_matrix(x);
    let approx = &phi * phi.transpose();
    let mut out = Vec::new();
    for i in 0..x.nrows() {
        for j in i..x.nrows() {
            let k = f.target_kernel(&row(x, i), &row(x, j)).unwrap();
            out.push((approx[(i, j)] - k).powi(2));
        }
    }
    out
}

/// The closed-form kernels behind the spectral densities agree with gp-core's kernel types
/// (an independent implementation), so "approximates `target_kernel`" means "approximates
/// the kernel".
#[test]
fn target_kernels_match_the_kernel_types() {
    let x = points(8, 3, 1);
    let se = SeArd::new(1.5, vec![0.3, 0.6, 1.0]).unwrap();
    let m32 = Matern32Ard::new(0.8, vec![0.4, 0.5, 0.9]).unwrap();
    let m52 = Matern52Ard::new(1.0, vec![0.35, 0.7, 0.5]).unwrap();
    let lap = Laplace::new(1.2, vec![2.0, 1.0, 3.0]).unwrap();
    let kernels: Vec<(&dyn Kernel, SpectralDensity)> = vec![
        (&se, se.spectral_density().unwrap()),
        (&m32, m32.spectral_density().unwrap()),
        (&m52, m52.spectral_density().unwrap()),
        (&lap, lap.spectral_density().unwrap()),
    ];
    for (k, s) in &kernels {
        for i in 0..8 {
            for j in 0..8 {
                let (a, b) = (row(x.as_ref(), i), row(x.as_ref(), j));
                assert!((k.eval(&a, &b) - s.kernel_value(&a, &b)).abs() < 1e-12);
            }
        }
    }
    // Additive: group-wise sum, compared with `Additive::eval`.
    let groups = vec![vec![0, 2], vec![1], vec![3]];
    let add = Additive::new(
        groups.clone(),
        vec![
            AnyKernel::from(SeArd::new(0.7, vec![0.3, 0.5]).unwrap()),
            AnyKernel::from(Laplace::new(0.5, vec![2.5]).unwrap()),
            AnyKernel::from(Matern52Ard::new(0.4, vec![0.4]).unwrap()),
        ],
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let f = RandomFourierFeatures::from_additive(&add, 30, &mut rng).unwrap();
    let x4 = points(6, 4, 3);
    for i in 0..6 {
        for j in 0..6 {
            let (a, b) = (row(x4.as_ref(), i), row(x4.as_ref(), j));
            assert!((add.eval(&a, &b) - f.target_kernel(&a, &b).unwrap()).abs() < 1e-12);
        }
    }
}

/// At D = 20 000 every family (SE, Matérn 3/2 and 5/2, Laplace/Cauchy, additive) reproduces its
/// kernel on a fixed point set. Each entry's estimator averages D_m terms of variance at most
/// 1.5 s_m⁴ (the cos·cos product is bounded), so its standard error is at most
/// sqrt(Σ_m 1.5 s_m⁴/D_m); we allow 5 of those on the worst of the 136 pairs.
#[test]
fn features_approximate_their_kernels() {
    let nf = 20_000;
    for (name, groups, comps) in families() {
        let d = groups.iter().map(Vec::len).sum();
        let f = build(&groups, &comps, nf, 7);
        let per_group = f.feature_range(0).len() as f64;
        let se_bound: f64 = comps
            .iter()
            .map(|c| 1.5 * c.signal_var().powi(2) / per_group)
            .sum::<f64>()
            .sqrt();
        let x = points(16, d, 8);
        let max_err = kernel_sq_errors(&f, x.as_ref())
            .into_iter()
            .fold(0.0f64, f64::max)
            .sqrt();
        assert!(
            max_err < 5.0 * se_bound,
            "{name}: max |φᵀφ − k| = {max_err}, bound {}",
            5.0 * se_bound
        );
    }
}

/// The approximation error shrinks like 1/sqrt(D): the log-log slope of the RMS error over
/// D = 100, 400, 1600, 6400 (mean squared error averaged over 16 seeds) is −0.5 ± 0.12, for
/// every family. Over independent seed sets this slope has a standard deviation of about 0.02
/// (measured for SE and Laplace), so the margin is ~5 sd; a wrong spectral density would leave a
/// bias and flatten the slope towards 0.
#[test]
fn approximation_error_decays_like_inverse_sqrt_d() {
    let ds = [100usize, 400, 1600, 6400];
    for (name, groups, comps) in families() {
        let d = groups.iter().map(Vec::len).sum();
        let x = points(16, d, 9);
        let log_rmse: Vec<f64> = ds
            .iter()
            .map(|&nf| {
                let mse: f64 = (0..16u64)
                    .map(|seed| {
                        let e =
                            kernel_sq_errors(&build(&groups, &comps, nf, 100 + seed), x.as_ref());
                        e.iter().sum::<f64>() / e.len() as f64
                    })
                    .sum::<f64>()
                    / 16.0;
                0.5 * mse.ln()
            })
            .collect();
        let log_d: Vec<f64> = ds.iter().map(|&v| (v as f64).ln()).collect();
        let (mx, my) = (
            log_d.iter().sum::<f64>() / 4.0,
            log_rmse.iter().sum::<f64>() / 4.0,
        );
        let slope = log_d
            .iter()
            .zip(&log_rmse)
            .map(|(a, b)| (a - mx) * (b - my))
            .sum::<f64>()
            / log_d.iter().map(|a| (a - mx).powi(2)).sum::<f64>();
        assert!((slope + 0.5).abs() < 0.12, "{name}: slope {slope}");
    }
}

/// Primal and dual draws agree in distribution with each other and with the analytic posterior
/// `N(ν, Σ)`: empirical means and covariances of 4000 weight draws each, and of the sample
/// values at three points, within 5 Monte-Carlo standard errors (n = 10 < D = 30, additive).
#[test]
fn primal_and_dual_samples_agree_in_distribution() {
    let (groups, comps) = {
        let fam = families();
        (fam[5].1.clone(), fam[5].2.clone())
    };
    let feats = Arc::new(build(&groups, &comps, 30, 21));
    let nf = feats.n_features();
    let x = points(10, 4, 22);
    let y: Vec<f64> = (0..10)
        .map(|i| (3.0 * x[(i, 0)]).sin() + x[(i, 1)])
        .collect();
    let noise_var = 0.05;
    let primal =
        RffPosterior::new(feats.clone(), x.as_ref(), &y, noise_var, RffForm::Primal).unwrap();
    let dual = RffPosterior::new(feats.clone(), x.as_ref(), &y, noise_var, RffForm::Dual).unwrap();
    assert_eq!(
        RffPosterior::new(feats.clone(), x.as_ref(), &y, noise_var, RffForm::Auto)
            .unwrap()
            .form(),
        RffForm::Dual
    );
    let mean = primal.weight_mean().to_vec();
    let cov = primal.weight_cov();
    let queries = points(3, 4, 23);
    let phi_q = feats.feature_matrix(queries.as_ref());

    let n_samples = 4000;
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let mut stats = Vec::new();
    for post in [&primal, &dual] {
        let draws: Vec<Vec<f64>> = (0..n_samples)
            .map(|_| post.sample_weights(&mut rng))
            .collect();
        let emp_mean: Vec<f64> = (0..nf)
            .map(|i| draws.iter().map(|w| w[i]).sum::<f64>() / n_samples as f64)
            .collect();
        let emp_cov = Mat::from_fn(nf, nf, |i, j| {
            draws
                .iter()
                .map(|w| (w[i] - mean[i]) * (w[j] - mean[j]))
                .sum::<f64>()
                / n_samples as f64
        });
        stats.push((emp_mean, emp_cov));
    }
    let ns = n_samples as f64;
    for (form, (emp_mean, emp_cov)) in ["primal", "dual"].iter().zip(&stats) {
        for i in 0..nf {
            let se = (cov[(i, i)] / ns).sqrt();
            assert!((emp_mean[i] - mean[i]).abs() < 5.0 * se, "{form} mean[{i}]");
            for j in 0..nf {
                let se = ((cov[(i, i)] * cov[(j, j)] + cov[(i, j)].powi(2)) / ns).sqrt();
                assert!(
                    (emp_cov[(i, j)] - cov[(i, j)]).abs() < 5.0 * se,
                    "{form} cov[{i},{j}]"
                );
            }
        }
    }
    // The two empirical means against each other (difference of independent estimates).
    for i in 0..nf {
        let se = (2.0 * cov[(i, i)] / ns).sqrt();
        assert!(
            (stats[0].0[i] - stats[1].0[i]).abs() < 5.0 * se,
            "primal vs dual mean[{i}]"
        );
    }
    // Sample values f̃(x_q) = φ(x_q)ᵀa: mean φᵀν, variance φᵀΣφ.
    let fvals = |post: &RffPosterior, rng: &mut ChaCha8Rng| -> Vec<Vec<f64>> {
        (0..n_samples)
            .map(|_| {
                let s = post.sample(rng);
                (0..3)
                    .map(|q| s.value(&row(queries.as_ref(), q)).unwrap())
                    .collect()
            })
            .collect()
    };
    for post in [&primal, &dual] {
        let vals = fvals(post, &mut rng);
        for q in 0..3 {
            let p: Vec<f64> = (0..nf).map(|i| phi_q[(q, i)]).collect();
            let m: f64 = p.iter().zip(&mean).map(|(a, b)| a * b).sum();
            let v: f64 = (0..nf)
                .map(|i| (0..nf).map(|j| p[i] * cov[(i, j)] * p[j]).sum::<f64>())
                .sum();
            let emp_m = vals.iter().map(|r| r[q]).sum::<f64>() / ns;
            let emp_v = vals.iter().map(|r| (r[q] - m).powi(2)).sum::<f64>() / ns;
            assert!(
                (emp_m - m).abs() < 5.0 * (v / ns).sqrt(),
                "value mean at q={q}"
            );
            assert!(
                (emp_v - v).abs() < 5.0 * v * (2.0 / ns).sqrt(),
                "value var at q={q}"
            );
        }
    }
}

/// The RFF weight posterior is the BLR posterior of ch. 8 §1.3: `RffPosterior` (both forms) and
/// `FeatureGp` over the same features give the same weight mean and covariance, also for n > D
/// (where the dual Gram ZᵀZ is singular), and `Auto` picks primal there.
#[test]
fn rff_posterior_equals_the_feature_gp_weight_posterior() {
    for (n, nf) in [(8, 25), (40, 12)] {
        let mut rng = ChaCha8Rng::seed_from_u64(30 + n as u64);
        let feats =
            Arc::new(RandomFourierFeatures::matern(2.5, 1.1, &[0.5, 0.8], nf, &mut rng).unwrap());
        let x = points(n, 2, 31);
        let y: Vec<f64> = (0..n)
            .map(|i| x[(i, 0)] - 2.0 * x[(i, 1)].powi(2))
            .collect();
        let blr = FeatureGp::fit(feats.clone(), x.as_ref(), &y, 0.02).unwrap();
        let blr_cov = blr.weight_cov();
        for form in [RffForm::Primal, RffForm::Dual, RffForm::Auto] {
            let post = RffPosterior::new(feats.clone(), x.as_ref(), &y, 0.02, form).unwrap();
            let cov = post.weight_cov();
            for i in 0..nf {
                assert!((post.weight_mean()[i] - blr.weight_mean()[i]).abs() < 1e-8);
                for j in 0..nf {
                    assert!((cov[(i, j)] - blr_cov[(i, j)]).abs() < 1e-9);
                }
            }
        }
        let auto = RffPosterior::new(feats.clone(), x.as_ref(), &y, 0.02, RffForm::Auto).unwrap();
        let expected = if n < nf {
            RffForm::Dual
        } else {
            RffForm::Primal
        };
        assert_eq!(auto.form(), expected);
    }
}

fn fd_grad(f: &dyn Fn(&[f64]) -> f64, x: &[f64]) -> Vec<f64> {
    let h = 1e-6;
    (0..x.len())
        .map(|j| {
            let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
            xp[j] += h;
            xm[j] -= h;
            (f(&xp) - f(&xm)) / (2.0 * h)
        })
        .collect()
}

/// Sample values, gradients, batches, components and the feature Jacobian, for every family:
/// `value_grad` and `component_value_grad` vs central differences, `value_many` and
/// `component_value_many` vs pointwise values, components summing to the full sample, each
/// component independent of the inputs outside its group, `features_jacobian` vs differences.
#[test]
fn samples_gradients_batches_and_components_are_consistent() {
    for (name, groups, comps) in families() {
        let d: usize = groups.iter().map(Vec::len).sum();
        let feats = Arc::new(build(&groups, &comps, 300, 40));
        let x = points(12, d, 41);
        let y: Vec<f64> = (0..12).map(|i| x[(i, 0)].cos()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let s = sample_posterior_rff(feats.clone(), x.as_ref(), &y, 0.01, RffForm::Auto, &mut rng)
            .unwrap();
        let xs = points(7, d, 43);
        let many = s.value_many(xs.as_ref()).unwrap();
        let comp_many: Vec<Vec<f64>> = (0..s.n_groups())
            .map(|m| s.component_value_many(m, xs.as_ref()).unwrap())
            .collect();
        for r in 0..xs.nrows() {
            let xr = row(xs.as_ref(), r);
            let v = s.value(&xr).unwrap();
            assert!((v - many[r]).abs() < 1e-10, "{name}: value_many");
            let mut g = vec![0.0; d];
            let v2 = s.value_grad(&xr, &mut g).unwrap();
            assert!((v - v2).abs() < 1e-12);
            let fd = fd_grad(&|z| s.value(z).unwrap(), &xr);
            for j in 0..d {
                assert!(
                    (g[j] - fd[j]).abs() < 1e-5 * (1.0 + fd[j].abs()),
                    "{name}: grad[{j}]"
                );
            }
            let mut total = 0.0;
            for (m, comp_vals) in comp_many.iter().enumerate() {
                let c = s.component_value(m, &xr).unwrap();
                assert!(
                    (c - comp_vals[r]).abs() < 1e-10,
                    "{name}: component_value_many"
                );
                total += c;
                let mut gc = vec![0.0; d];
                let c2 = s.component_value_grad(m, &xr, &mut gc).unwrap();
                assert!((c - c2).abs() < 1e-12);
                let fdc = fd_grad(&|z| s.component_value(m, z).unwrap(), &xr);
                for j in 0..d {
                    assert!((gc[j] - fdc[j]).abs() < 1e-5 * (1.0 + fdc[j].abs()));
                    if !groups[m].contains(&j) {
                        assert_eq!(gc[j], 0.0, "{name}: component {m} gradient outside group");
                        assert_eq!(fdc[j], 0.0, "{name}: component {m} depends on dim {j}");
                    }
                }
            }
            assert!(
                (total - v).abs() < 1e-10,
                "{name}: components sum to the sample"
            );

            let mut phi = vec![0.0; feats.n_features()];
            let mut jac = vec![0.0; feats.n_features() * d];
            feats.features_jacobian(&xr, &mut phi, &mut jac);
            let mut phi2 = vec![0.0; feats.n_features()];
            feats.features(&xr, &mut phi2);
            for i in (0..feats.n_features()).step_by(37) {
                assert!((phi[i] - phi2[i]).abs() < 1e-14);
                let fdj = fd_grad(
                    &|z| {
                        let mut p = vec![0.0; feats.n_features()];
                        feats.features(z, &mut p);
                        p[i]
                    },
                    &xr,
                );
                for j in 0..d {
                    assert!((jac[i * d + j] - fdj[j]).abs() < 1e-6 * (1.0 + fdj[j].abs()));
                }
            }
        }
    }
}

/// Add-MES-R at the spec's scale (ch. 6 §5.2): D_total = 10 000 split as ⌈10 000/M⌉ per group,
/// one joint weight draw (dual form since n < D), component samples summing to the sample, and
/// the sample interpolating noiseless-ish data.
#[test]
fn add_mes_r_scale_joint_draw() {
    let groups = vec![vec![0, 1], vec![2], vec![3, 4]];
    let comps: Vec<SpectralDensity> = groups
        .iter()
        .map(|g| SpectralDensity::SquaredExponential {
            signal_var: 1.0,
            lengthscales: vec![0.3; g.len()],
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(50);
    let feats = RandomFourierFeatures::additive(groups, comps, 10_000, &mut rng).unwrap();
    assert_eq!(feats.n_features(), 3 * 3334);
    assert_eq!(feats.feature_range(1), 3334..6668);
    assert!((feats.amplitude(2) - (2.0f64 / 3334.0).sqrt()).abs() < 1e-15);
    let x = points(40, 5, 51);
    let y: Vec<f64> = (0..40)
        .map(|i| (4.0 * x[(i, 0)]).sin() + x[(i, 2)] - x[(i, 4)])
        .collect();
    let post = RffPosterior::new(feats, x.as_ref(), &y, 1e-4, RffForm::Auto).unwrap();
    assert_eq!(post.form(), RffForm::Dual);
    let s = post.sample(&mut rng);
    let fit = s.value_many(x.as_ref()).unwrap();
    for i in 0..40 {
        assert!(
            (fit[i] - y[i]).abs() < 0.1,
            "sample passes near data: {} vs {}",
            fit[i],
            y[i]
        );
        let xi = row(x.as_ref(), i);
        let sum: f64 = (0..3).map(|m| s.component_value(m, &xi).unwrap()).sum();
        assert!((sum - fit[i]).abs() < 1e-9);
    }
}

/// `from_*` constructors draw exactly what the plain-number constructors draw.
#[test]
fn kernel_constructors_match_plain_constructors() {
    let se = SeArd::new(1.3, vec![0.2, 0.4]).unwrap();
    let lap = Laplace::new(0.9, vec![3.0, 1.5]).unwrap();
    let m32 = Matern32Ard::new(0.7, vec![0.3, 0.6]).unwrap();
    let x = points(5, 2, 60);
    let same = |a: &RandomFourierFeatures, b: &RandomFourierFeatures| {
        let (pa, pb) = (a.feature_matrix(x.as_ref()), b.feature_matrix(x.as_ref()));
        (0..5).all(|i| (0..a.n_features()).all(|j| pa[(i, j)] == pb[(i, j)]))
    };
    let r = || ChaCha8Rng::seed_from_u64(61);
    let a = RandomFourierFeatures::from_se_ard(&se, 50, &mut r()).unwrap();
    let b = RandomFourierFeatures::se_ard(1.3, &[0.2, 0.4], 50, &mut r()).unwrap();
    assert!(same(&a, &b));
    let a = RandomFourierFeatures::from_kernel(&lap, 50, &mut r()).unwrap();
    let b = RandomFourierFeatures::laplace(0.9, &[3.0, 1.5], 50, &mut r()).unwrap();
    assert!(same(&a, &b));
    let a = RandomFourierFeatures::from_any_kernel(&AnyKernel::from(m32), 50, &mut r()).unwrap();
    let b = RandomFourierFeatures::matern(1.5, 0.7, &[0.3, 0.6], 50, &mut r()).unwrap();
    assert!(same(&a, &b));
}

/// Bad input gives an `Err` naming the problem.
#[test]
fn bad_input_is_rejected_with_a_named_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(70);
    let invalid_name = |r: Result<RandomFourierFeatures>| match r {
        Err(GpError::InvalidHyperparameter { name, .. }) => name,
        other => panic!("expected InvalidHyperparameter, got {other:?}"),
    };
    let invalid_arg = |r: Result<RandomFourierFeatures>| match r {
        Err(GpError::InvalidArgument { what, .. }) => what,
        other => panic!("expected InvalidArgument, got {other:?}"),
    };
    assert_eq!(
        invalid_arg(RandomFourierFeatures::se_ard(1.0, &[0.5], 0, &mut rng)),
        "n_features"
    );
    assert_eq!(
        invalid_name(RandomFourierFeatures::se_ard(
            1.0,
            &[0.5, f64::NAN],
            10,
            &mut rng
        )),
        "component[0].lengthscale[1]"
    );
    assert_eq!(
        invalid_name(RandomFourierFeatures::se_ard(0.0, &[0.5], 10, &mut rng)),
        "component[0].signal_var"
    );
    assert_eq!(
        invalid_name(RandomFourierFeatures::laplace(1.0, &[-2.0], 10, &mut rng)),
        "component[0].rate[0]"
    );
    assert_eq!(
        invalid_name(RandomFourierFeatures::matern(
            1.0,
            1.0,
            &[0.5],
            10,
            &mut rng
        )),
        "component[0].nu"
    );
    assert_eq!(
        invalid_arg(RandomFourierFeatures::se_ard(1.0, &[], 10, &mut rng)),
        "spectral density"
    );
    let se1 = |l: f64| SpectralDensity::SquaredExponential {
        signal_var: 1.0,
        lengthscales: vec![l],
    };
    for groups in [
        vec![vec![0], vec![0]],
        vec![vec![0], vec![2]],
        vec![vec![0], vec![]],
    ] {
        assert_eq!(
            invalid_arg(RandomFourierFeatures::additive(
                groups,
                vec![se1(0.5), se1(0.5)],
                10,
                &mut rng
            )),
            "groups"
        );
    }
    assert!(matches!(
        RandomFourierFeatures::additive(vec![vec![0], vec![1]], vec![se1(0.5)], 10, &mut rng),
        Err(GpError::DimensionMismatch { .. })
    ));
    assert_eq!(
        invalid_arg(RandomFourierFeatures::additive(
            vec![vec![0, 1]],
            vec![se1(0.5)],
            10,
            &mut rng
        )),
        "components"
    );
    assert_eq!(
        invalid_arg(RandomFourierFeatures::additive_with_counts(
            vec![vec![0], vec![1]],
            vec![se1(0.5), se1(0.5)],
            &[5, 0],
            &mut rng
        )),
        "n_features"
    );
    assert_eq!(
        invalid_arg(RandomFourierFeatures::additive(
            vec![],
            vec![],
            10,
            &mut rng
        )),
        "groups"
    );
    let nested = AnyKernel::additive(
        vec![vec![0]],
        vec![AnyKernel::additive(
            vec![vec![0]],
            vec![AnyKernel::from(SeArd::new(1.0, vec![0.5]).unwrap())],
        )
        .unwrap()],
    )
    .unwrap();
    assert_eq!(
        invalid_arg(RandomFourierFeatures::from_any_kernel(
            &nested, 10, &mut rng
        )),
        "kernel"
    );

    let feats = Arc::new(RandomFourierFeatures::se_ard(1.0, &[0.5, 0.5], 20, &mut rng).unwrap());
    let x = points(5, 2, 71);
    let y = vec![0.5; 5];
    let post = |x: MatRef<'_, f64>, y: &[f64], s2: f64| {
        RffPosterior::new(feats.clone(), x, y, s2, RffForm::Auto)
    };
    for s2 in [0.0, -0.1, f64::NAN] {
        match post(x.as_ref(), &y, s2) {
            Err(GpError::InvalidHyperparameter { name, .. }) => assert_eq!(name, "noise_var"),
            other => panic!("noise {s2}: {other:?}"),
        }
    }
    let mut xn = x.clone();
    xn[(1, 0)] = f64::NAN;
    assert!(matches!(
        post(xn.as_ref(), &y, 0.1),
        Err(GpError::NonFinite {
            what: "X",
            row: 1,
            col: 0,
            ..
        })
    ));
    assert!(matches!(
        post(x.as_ref(), &y[..4], 0.1),
        Err(GpError::DimensionMismatch {
            expected: 5,
            got: 4,
            ..
        })
    ));
    assert!(matches!(
        post(points(5, 3, 72).as_ref(), &y, 0.1),
        Err(GpError::DimensionMismatch {
            expected: 2,
            got: 3,
            ..
        })
    ));
    assert!(matches!(
        post(Mat::<f64>::zeros(0, 2).as_ref(), &[], 0.1),
        Err(GpError::NoData)
    ));
    assert!(
        sample_posterior_rff(feats.clone(), x.as_ref(), &y, -1.0, RffForm::Dual, &mut rng).is_err()
    );

    let s = post(x.as_ref(), &y, 0.1).unwrap().sample(&mut rng);
    assert!(matches!(
        s.value(&[0.1]),
        Err(GpError::DimensionMismatch {
            expected: 2,
            got: 1,
            ..
        })
    ));
    assert!(matches!(
        s.value(&[0.1, f64::INFINITY]),
        Err(GpError::NonFinite {
            what: "x",
            row: 1,
            ..
        })
    ));
    let mut g = vec![0.0; 3];
    assert!(s.value_grad(&[0.1, 0.2], &mut g).is_err());
    assert!(s.value_many(points(3, 1, 73).as_ref()).is_err());
    assert!(matches!(
        s.component_value(1, &[0.1, 0.2]),
        Err(GpError::InvalidArgument {
            what: "component index",
            ..
        })
    ));
    assert!(RffSample::new(feats.clone(), vec![0.0; 19]).is_err());
    assert!(RffSample::new(feats.clone(), vec![f64::NAN; 20]).is_err());
    assert!(feats.target_kernel(&[0.1], &[0.2, 0.3]).is_err());
}

/// A prior sample `a ~ N(0, I)` has `Cov(f̃(a), f̃(b)) = φ(a)ᵀφ(b)`: checked on the values at two
/// points over 4000 draws (5 standard errors), and `RffSample::new` keeps given weights.
#[test]
fn prior_samples_have_the_feature_kernel_as_covariance() {
    let mut rng = ChaCha8Rng::seed_from_u64(80);
    let feats = Arc::new(RandomFourierFeatures::laplace(1.0, &[1.5, 2.0], 200, &mut rng).unwrap());
    let (a, b) = ([0.2, 0.3], [0.4, 0.1]);
    let (mut pa, mut pb) = (vec![0.0; 200], vec![0.0; 200]);
    feats.features(&a, &mut pa);
    feats.features(&b, &mut pb);
    let dot = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(p, q)| p * q).sum::<f64>();
    let (kaa, kbb, kab) = (dot(&pa, &pa), dot(&pb, &pb), dot(&pa, &pb));
    let n = 4000;
    let (mut saa, mut sab) = (0.0, 0.0);
    for _ in 0..n {
        let s = RffSample::prior(feats.clone(), &mut rng);
        let (fa, fb) = (s.value(&a).unwrap(), s.value(&b).unwrap());
        saa += fa * fa;
        sab += fa * fb;
    }
    let ns = n as f64;
    assert!((saa / ns - kaa).abs() < 5.0 * kaa * (2.0 / ns).sqrt());
    assert!((sab / ns - kab).abs() < 5.0 * ((kaa * kbb + kab * kab) / ns).sqrt());
    let w: Vec<f64> = (0..200).map(|i| (i as f64).sin()).collect();
    let s = RffSample::new(feats.clone(), w.clone()).unwrap();
    assert_eq!(s.weights(), &w[..]);
    assert!((s.value(&a).unwrap() - dot(&w, &pa)).abs() < 1e-12);
}
