use super::*;

fn small_net(output: OutputKind, n_out: usize, seed: u64) -> Mlp {
    Mlp::nguyen_widrow(3, 4, n_out, output, seed).unwrap()
}

/// The closed-form Jacobian against central finite differences of `forward`.
#[test]
fn jacobian_matches_finite_differences() {
    let x: Vec<f64> = (0..15).map(|i| ((i * 7 % 11) as f64 / 5.5) - 1.0).collect();
    for (output, k) in [
        (OutputKind::Linear, 1),
        (OutputKind::Linear, 2),
        (OutputKind::Softmax, 3),
    ] {
        let net = small_net(output, k, 3);
        let jac = net.jacobian(&x).unwrap();
        let np = net.params.len();
        let rows = 5 * k;
        assert_eq!(jac.len(), rows * np);
        let h = 1e-6;
        for p in 0..np {
            let mut plus = net.clone();
            plus.params[p] += h;
            let mut minus = net.clone();
            minus.params[p] -= h;
            let (fp, fm) = (plus.forward(&x).unwrap(), minus.forward(&x).unwrap());
            for r in 0..rows {
                let fd = (fp[r] - fm[r]) / (2.0 * h);
                let an = jac[r * np + p];
                assert!(
                    (fd - an).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{output:?} row {r} param {p}: fd {fd} vs {an}"
                );
            }
        }
    }
}

#[test]
fn bad_shapes_and_inputs_are_errors_naming_the_value() {
    let e = Mlp::new(3, 4, 1, OutputKind::Linear, vec![0.0; 5]).unwrap_err();
    assert!(e.to_string().contains("expected 21, got 5"), "{e}");
    let e = Mlp::new(3, 0, 1, OutputKind::Linear, vec![]).unwrap_err();
    assert!(e.to_string().contains("Mlp::hidden"), "{e}");
    let e = Mlp::new(3, 2, 1, OutputKind::Softmax, vec![0.0; 11]).unwrap_err();
    assert!(e.to_string().contains("softmax"), "{e}");
    let mut p = vec![0.0; 21];
    p[7] = f64::NAN;
    assert!(Mlp::new(3, 4, 1, OutputKind::Linear, p)
        .unwrap_err()
        .to_string()
        .contains("[7]"));
    let net = small_net(OutputKind::Linear, 1, 0);
    assert!(net
        .forward(&[0.0; 7])
        .unwrap_err()
        .to_string()
        .contains("got 7"));
    assert!(net.forward(&[]).is_err());
    for (h, what) in [
        (
            LmHyper {
                hidden: 0,
                mu: 1.0,
                mu_dec: 0.1,
                mu_inc: 10.0,
            },
            "hidden",
        ),
        (
            LmHyper {
                hidden: 2,
                mu: -1.0,
                mu_dec: 0.1,
                mu_inc: 10.0,
            },
            "mu",
        ),
        (
            LmHyper {
                hidden: 2,
                mu: 1.0,
                mu_dec: 1.5,
                mu_inc: 10.0,
            },
            "mu_dec",
        ),
        (
            LmHyper {
                hidden: 2,
                mu: 1.0,
                mu_dec: 0.1,
                mu_inc: 1.0,
            },
            "mu_inc",
        ),
    ] {
        assert!(h.validate().unwrap_err().to_string().contains(what));
    }
    assert!(Split::interleaved(5, 8, 1, 1).is_err());
    assert!(Split::random(10, 0.9, 0.3, 0).is_err());
    let obj = NnTuning::boston(0).unwrap();
    assert!(matches!(
        obj.eval(&[5.0, 1.0, 0.1]),
        Err(EvalError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        obj.eval(&[500.0, 1.0, 0.1, 10.0]),
        Err(EvalError::OutOfBounds { .. })
    ));
    assert!(matches!(
        obj.eval(&[5.0, f64::NAN, 0.1, 10.0]),
        Err(EvalError::NonFiniteInput { .. })
    ));
    // A network that does not fit the data.
    let data = obj.data().clone();
    let wrong = Mlp::nguyen_widrow(3, 2, 1, OutputKind::Linear, 0).unwrap();
    let h = LmHyper {
        hidden: 2,
        mu: 1e-3,
        mu_dec: 0.1,
        mu_inc: 10.0,
    };
    assert!(train_lm(wrong, &data, &h, &LmConfig::default()).is_err());
}

#[test]
fn splits_partition_the_rows() {
    let s = Split::interleaved(506, 8, 1, 1).unwrap();
    assert_eq!((s.train.len(), s.val.len(), s.test.len()), (406, 50, 50));
    let r = Split::random(699, 0.7, 0.2, CANCER_SPLIT_SEED).unwrap();
    assert_eq!((r.train.len(), r.val.len(), r.test.len()), (489, 140, 70));
    for s in [s, r] {
        let mut all: Vec<usize> = s
            .train
            .iter()
            .chain(&s.val)
            .chain(&s.test)
            .copied()
            .collect();
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all, (0..n).collect::<Vec<_>>());
    }
}

/// Training beats both the untrained network and the best constant predictor (the training
/// mean of MEDV) on the Boston validation rows.
#[test]
fn training_reduces_validation_loss_on_boston() {
    let obj = NnTuning::boston(1).unwrap().with_lm_config(LmConfig {
        max_epochs: 60,
        ..LmConfig::default()
    });
    let r = obj.train(&[4.0, 1e-2, 0.1, 10.0]).unwrap();
    let d = obj.data();
    let mean = d.t_train.iter().sum::<f64>() / d.t_train.len() as f64;
    let const_mse = d.t_val.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / d.t_val.len() as f64;
    assert!(
        r.best_val_mse < 0.5 * const_mse,
        "{r:?} vs constant {const_mse}"
    );
    assert!(r.best_val_mse < 0.5 * r.initial_val_mse, "{r:?}");
    assert!(r.epochs >= 1);
    let score = obj.eval(&[4.0, 1e-2, 0.1, 10.0]).unwrap();
    assert_eq!(score, 20.0 - r.best_val_mse);
}

/// A small classifier on the original Wisconsin data reaches the accuracy the literature
/// reports for it (≥ 95 %, Wolberg & Mangasarian 1990 report ~94–97 %), far from the 34 %
/// error of always answering "benign".
#[test]
fn training_classifies_the_cancer_data() {
    let obj = NnTuning::cancer(2).unwrap().with_lm_config(LmConfig {
        max_epochs: 40,
        ..LmConfig::default()
    });
    let r = obj.train(&[3.0, 1e-2, 0.1, 10.0]).unwrap();
    let err = r.best_val_error.unwrap();
    assert!(err <= 0.07, "{r:?}");
    assert!(r.best_val_mse < r.initial_val_mse, "{r:?}");
    assert_eq!(obj.score_of(&r), 1.0 - err);
}

#[test]
fn a_score_is_deterministic_for_a_seed() {
    let cfg = LmConfig {
        max_epochs: 15,
        ..LmConfig::default()
    };
    let x = [6.7, 0.05, 0.3, 5.0];
    let a = NnTuning::boston(7).unwrap().with_lm_config(cfg);
    let b = NnTuning::boston(7).unwrap().with_lm_config(cfg);
    let c = NnTuning::boston(8).unwrap().with_lm_config(cfg);
    let (ya, yb, yc) = (
        a.eval(&x).unwrap(),
        b.eval(&x).unwrap(),
        c.eval(&x).unwrap(),
    );
    assert_eq!(ya.to_bits(), yb.to_bits());
    assert_ne!(ya, yc, "another init seed gives another network");
    // The hidden count is floored: 6.7 and 6.0 are the same network.
    assert_eq!(
        ya.to_bits(),
        a.eval(&[6.0, 0.05, 0.3, 5.0]).unwrap().to_bits()
    );
}

/// The damped LM solve: the Cholesky solves of an epoch's first
/// [`super::CHOLESKY_SOLVES_BEFORE_EIGEN`] retries, the eigendecomposition path after them,
/// and the Cholesky-only path of a training whose eigensolver failed all solve
/// `(G + μI) w = r` (checked by the residual against the full `G`) on a random rank-deficient
/// Gram `JᵀJ` of which the solver is given only the lower triangle; a `G + μI` that is not
/// positive definite goes to the eigen path (λ clamped at 0), or is refused without it; a
/// Gram with a non-finite entry is refused (training then stops with `StopReason::NonFinite`).
#[test]
fn damped_solver_paths_solve_the_damped_normal_equations() {
    use super::{DampedSolver, CHOLESKY_SOLVES_BEFORE_EIGEN};
    use faer::Mat;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (rows, np) = (6, 9); // rank 6 < 9
    let j = Mat::from_fn(rows, np, |_, _| rng.random::<f64>() * 2.0 - 1.0);
    let gram = j.transpose() * &j;
    let lower = Mat::from_fn(np, np, |r, c| if r >= c { gram[(r, c)] } else { 0.0 });
    let rhs = Mat::from_fn(np, 1, |_, _| rng.random::<f64>() - 0.5);
    let mut adaptive = DampedSolver::new(lower.clone(), &rhs, true).expect("finite");
    // After a failed eigensolve the training asks for the Cholesky path only.
    let mut cholesky_only = DampedSolver::new(lower.clone(), &rhs, false).expect("finite");
    let mus = [
        1e-6, 1e-2, 1.0, 1e3, 3e-5, 0.3, 7.0, 2e-4, 5e-3, 11.0, 0.05, 1e-1,
    ];
    assert!(mus.len() > CHOLESKY_SOLVES_BEFORE_EIGEN + 2);
    for (i, &mu) in mus.iter().enumerate() {
        for (name, solver) in [
            ("adaptive", &mut adaptive),
            ("cholesky", &mut cholesky_only),
        ] {
            let w = solver.solve(mu).expect("positive definite");
            let lhs = &gram * &w;
            for r in 0..np {
                let res = lhs[(r, 0)] + mu * w[(r, 0)] - rhs[(r, 0)];
                assert!(
                    res.abs() < 1e-8,
                    "{name} solve {i}, mu {mu}: residual {res} at row {r}"
                );
            }
        }
        assert_eq!(
            adaptive.uses_eigen(),
            i + 1 > CHOLESKY_SOLVES_BEFORE_EIGEN,
            "solve {i}"
        );
        assert!(!cholesky_only.uses_eigen() && !adaptive.eigen_failed());
    }
    // G = diag(1, −1e-3) + μ = 1e-4 is not positive definite: the eigen path solves with
    // max(λ, 0) = (1, 0), the Cholesky-only path refuses.
    let indefinite = Mat::from_fn(2, 2, |r, c| match (r, c) {
        (0, 0) => 1.0,
        (1, 1) => -1e-3,
        _ => 0.0,
    });
    let r2 = Mat::from_fn(2, 1, |r, _| [0.5, -0.25][r]);
    let mut s = DampedSolver::new(indefinite.clone(), &r2, true).expect("finite");
    let w = s.solve(1e-4).expect("eigen path");
    assert!(s.uses_eigen());
    assert!((w[(0, 0)] - 0.5 / (1.0 + 1e-4)).abs() < 1e-12);
    assert!((w[(1, 0)] + 0.25 / 1e-4).abs() < 1e-8);
    let mut s = DampedSolver::new(indefinite, &r2, false).expect("finite");
    assert!(s.solve(1e-4).is_none());
    // Only the lower triangle is read: a NaN there is refused, one above it is never seen.
    let mut bad = lower.clone();
    bad[(3, 2)] = f64::NAN;
    assert!(DampedSolver::new(bad.clone(), &rhs, true).is_none());
    assert!(DampedSolver::new(bad, &rhs, false).is_none());
    let mut above = lower.clone();
    above[(2, 3)] = f64::NAN;
    assert!(DampedSolver::new(above, &rhs, true).is_some());
    let mut bad_rhs = rhs.clone();
    bad_rhs[(0, 0)] = f64::INFINITY;
    assert!(DampedSolver::new(lower, &bad_rhs, true).is_none());
}
