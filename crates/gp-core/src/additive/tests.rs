//! AdditiveGp tests: component posteriors against a direct dense computation, the sum identity,
//! finite-difference gradients, batching, append and bad input.

use super::*;
use crate::kernel::SeArd;
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Groups deliberately non-contiguous and out of order.
fn groups() -> Vec<Vec<usize>> {
    vec![vec![3, 0], vec![1], vec![2, 4]]
}

fn kernel() -> Additive<SeArd> {
    let comps = vec![
        SeArd::new(1.5, vec![0.4, 0.7]).unwrap(),
        SeArd::new(0.8, vec![0.3]).unwrap(),
        SeArd::new(2.0, vec![0.5, 0.25]).unwrap(),
    ];
    Additive::new(groups(), comps).unwrap()
}

const NOISE: [f64; 3] = [0.01, 0.03, 0.005];

fn data(n: usize, seed: u64) -> (Mat<f64>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = Mat::from_fn(n, 5, |_, _| rng.random::<f64>());
    let y = (0..n)
        .map(|i| (3.0 * x[(i, 0)]).sin() + x[(i, 1)] * x[(i, 4)] - x[(i, 2)] + 0.5)
        .collect();
    (x, y)
}

fn fitted(standardize: bool) -> (AdditiveGp<SeArd>, Mat<f64>, Vec<f64>) {
    let (x, y) = data(40, 1);
    let opts = FitOptions {
        standardize,
        ..FitOptions::default()
    };
    let gp = AdditiveGp::fit(kernel(), x.as_ref(), &y, NOISE.to_vec(), opts).unwrap();
    (gp, x, y)
}

fn query(seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..5).map(|_| rng.random::<f64>() * 1.2 - 0.1).collect()
}

fn row(x: &Mat<f64>, i: usize) -> Vec<f64> {
    (0..x.ncols()).map(|j| x[(i, j)]).collect()
}

#[test]
fn component_posteriors_match_a_direct_dense_computation() {
    let (gp, x, y) = fitted(false);
    let k = kernel();
    let n = x.nrows();
    // K_y = Σ_m K^{(m)} + (Σ σ_m²) I, solved by faer's own Cholesky (not the ExactGp path).
    let total: f64 = NOISE.iter().sum();
    let ky = Mat::from_fn(n, n, |i, j| {
        k.eval(&row(&x, i), &row(&x, j)) + if i == j { total } else { 0.0 }
    });
    let llt = ky.llt(Side::Lower).unwrap();
    let ycol = Mat::from_fn(n, 1, |i, _| y[i]);
    let alpha = llt.solve(&ycol);
    for q in 0..5 {
        let xq = query(100 + q);
        for m in 0..3 {
            let km = Mat::from_fn(n, 1, |i, _| k.eval_component(m, &row(&x, i), &xq));
            let mean: f64 = (0..n).map(|i| km[(i, 0)] * alpha[(i, 0)]).sum();
            let w = llt.solve(&km);
            let var =
                k.eval_component(m, &xq, &xq) - (0..n).map(|i| km[(i, 0)] * w[(i, 0)]).sum::<f64>();
            let (mu, v) = gp.predict_component_full(m, &xq).unwrap();
            assert!((mu - mean).abs() < 1e-9, "mean m={m}: {mu} vs {mean}");
            assert!((v - var).abs() < 1e-9, "var m={m}: {v} vs {var}");
            let sub = k.project(m, &xq);
            let (mu_s, v_s) = gp.predict_component(m, &sub).unwrap();
            assert_eq!(
                (mu_s, v_s),
                (mu, v),
                "sub-vector and full-length conventions agree"
            );
        }
    }
}

#[test]
fn component_means_sum_to_the_full_mean() {
    for standardize in [false, true] {
        let (gp, _, y) = fitted(standardize);
        let offset = if standardize {
            y.iter().sum::<f64>() / y.len() as f64
        } else {
            0.0
        };
        for q in 0..8 {
            let xq = query(200 + q);
            let (mu, _) = gp.predict(&xq).unwrap();
            let sum: f64 = (0..3)
                .map(|m| gp.predict_component_full(m, &xq).unwrap().0)
                .sum();
            assert!(
                (sum + offset - mu).abs() < 1e-9 * mu.abs().max(1.0),
                "standardize={standardize}: Σ μ_m + offset = {} vs μ = {mu}",
                sum + offset
            );
        }
    }
}

#[test]
fn batched_component_predictions_equal_pointwise() {
    let (gp, _, _) = fitted(true);
    let pts: Vec<Vec<f64>> = (0..23).map(|q| query(300 + q)).collect();
    let xs = Mat::from_fn(pts.len(), 5, |i, j| pts[i][j]);
    for m in 0..3 {
        let sub = gp.kernel().project_rows(m, xs.as_ref());
        let (mb, vb) = gp.predict_component_many(m, sub.as_ref()).unwrap();
        let (mf, vf) = gp.predict_component_many_full(m, xs.as_ref()).unwrap();
        let dyn_gp: &dyn AdditiveSurrogate = &gp;
        for (i, p) in pts.iter().enumerate() {
            let (mu, v) = gp.predict_component_full(m, p).unwrap();
            for (a, b) in [(mb[i], mu), (vb[i], v), (mf[i], mu), (vf[i], v)] {
                assert!((a - b).abs() < 1e-10, "m={m} i={i}: {a} vs {b}");
            }
            let (mu_t, v_t) = dyn_gp
                .predict_component(m, &gp.kernel().project(m, p))
                .unwrap();
            assert_eq!((mu_t, v_t), (mu, v));
        }
    }
}

#[test]
fn gradients_match_finite_differences() {
    let (gp, _, _) = fitted(true);
    let h = 1e-6;
    for q in 0..4 {
        let xq = query(400 + q);
        // Full GP (Surrogate impl).
        let (mut dm, mut dv) = (vec![0.0; 5], vec![0.0; 5]);
        gp.predict_grad(&xq, &mut dm, &mut dv).unwrap();
        for j in 0..5 {
            let (mut a, mut b) = (xq.clone(), xq.clone());
            a[j] += h;
            b[j] -= h;
            let (ma, va) = gp.predict(&a).unwrap();
            let (mb, vb) = gp.predict(&b).unwrap();
            assert!((dm[j] - (ma - mb) / (2.0 * h)).abs() < 1e-6);
            assert!((dv[j] - (va - vb) / (2.0 * h)).abs() < 1e-6);
        }
        // Components, sub-vector and full-length.
        for m in 0..3 {
            let sub = gp.kernel().project(m, &xq);
            let k = sub.len();
            let (mut dm, mut dv) = (vec![0.0; k], vec![0.0; k]);
            let val = gp
                .predict_component_grad(m, &sub, &mut dm, &mut dv)
                .unwrap();
            assert_eq!(val, gp.predict_component(m, &sub).unwrap());
            for o in 0..k {
                let (mut a, mut b) = (sub.clone(), sub.clone());
                a[o] += h;
                b[o] -= h;
                let (ma, va) = gp.predict_component(m, &a).unwrap();
                let (mb, vb) = gp.predict_component(m, &b).unwrap();
                let (fm, fv) = ((ma - mb) / (2.0 * h), (va - vb) / (2.0 * h));
                assert!(
                    (dm[o] - fm).abs() < 1e-6,
                    "dμ m={m} o={o}: {} vs {fm}",
                    dm[o]
                );
                assert!(
                    (dv[o] - fv).abs() < 1e-6,
                    "dv m={m} o={o}: {} vs {fv}",
                    dv[o]
                );
            }
            let (mut fm, mut fv) = (vec![0.0; 5], vec![0.0; 5]);
            gp.predict_component_full_grad(m, &xq, &mut fm, &mut fv)
                .unwrap();
            for j in 0..5 {
                match groups()[m].iter().position(|&i| i == j) {
                    Some(o) => assert_eq!((fm[j], fv[j]), (dm[o], dv[o])),
                    None => assert_eq!((fm[j], fv[j]), (0.0, 0.0), "zero outside the group"),
                }
            }
        }
    }
}

#[test]
fn noise_is_split_by_group_and_reported_in_y_units() {
    let (gp, _, _) = fitted(false);
    let total: f64 = NOISE.iter().sum();
    assert!((Surrogate::noise_var(&gp) - total).abs() < 1e-15);
    for (m, &s) in NOISE.iter().enumerate() {
        assert_eq!(gp.component_noise_var(m).unwrap(), s);
    }
    let (gps, _, y) = fitted(true);
    let scale = crate::exact::OutputScaling::from_data(&y).scale;
    for (m, &s) in NOISE.iter().enumerate() {
        let got = gps.component_noise_var(m).unwrap();
        assert!((got - s * scale * scale).abs() < 1e-14);
    }
    let sum: f64 = (0..3).map(|m| gps.component_noise_var(m).unwrap()).sum();
    assert!((sum - Surrogate::noise_var(&gps)).abs() < 1e-12);
}

#[test]
fn append_equals_a_fresh_fit() {
    let (x, y) = data(41, 7);
    let head = x.subrows(0, 40);
    let mut gp = AdditiveGp::fit(
        kernel(),
        head,
        &y[..40],
        NOISE.to_vec(),
        FitOptions::default(),
    )
    .unwrap();
    gp.append(&row(&x, 40), y[40]).unwrap();
    let fresh = AdditiveGp::fit(
        kernel(),
        x.as_ref(),
        &y,
        NOISE.to_vec(),
        FitOptions::default(),
    )
    .unwrap();
    let pts = Mat::from_fn(6, 5, |i, j| query(500 + i as u64)[j]);
    for m in 0..3 {
        let a = gp.predict_component_many_full(m, pts.as_ref()).unwrap();
        let b = fresh.predict_component_many_full(m, pts.as_ref()).unwrap();
        for i in 0..6 {
            assert!((a.0[i] - b.0[i]).abs() < 1e-9 && (a.1[i] - b.1[i]).abs() < 1e-9);
        }
    }
}

#[test]
fn bad_input_is_an_error() {
    let (x, y) = data(10, 3);
    let fit =
        |noise: Vec<f64>| AdditiveGp::fit(kernel(), x.as_ref(), &y, noise, FitOptions::default());
    assert!(matches!(
        fit(vec![0.1, 0.1]),
        Err(GpError::DimensionMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    match fit(vec![0.1, -0.1, 0.1]) {
        Err(GpError::InvalidHyperparameter { name, value, .. }) => {
            assert_eq!(name, "group_noise_vars[1]");
            assert_eq!(value, -0.1);
        }
        other => panic!("expected InvalidHyperparameter, got {other:?}"),
    }
    assert!(matches!(
        fit(vec![0.1, f64::NAN, 0.1]),
        Err(GpError::InvalidHyperparameter { .. })
    ));
    let mut xn = x.clone();
    xn[(4, 2)] = f64::NAN;
    assert!(matches!(
        AdditiveGp::fit(
            kernel(),
            xn.as_ref(),
            &y,
            NOISE.to_vec(),
            FitOptions::default()
        ),
        Err(GpError::NonFinite { row: 4, col: 2, .. })
    ));
    // Groups that do not cover 0..d cannot even form a kernel.
    assert!(Additive::new(
        vec![vec![0, 1], vec![3]],
        vec![
            SeArd::isotropic(1.0, 0.5, 2).unwrap(),
            SeArd::isotropic(1.0, 0.5, 1).unwrap()
        ],
    )
    .is_err());

    let gp = fit(NOISE.to_vec()).unwrap();
    assert!(matches!(
        gp.predict_component(3, &[0.1]),
        Err(GpError::InvalidArgument { .. })
    ));
    assert!(matches!(
        gp.predict_component(0, &[0.1]),
        Err(GpError::DimensionMismatch {
            expected: 2,
            got: 1,
            ..
        })
    ));
    assert!(matches!(
        gp.predict_component(0, &[0.1, f64::INFINITY]),
        Err(GpError::NonFinite { row: 1, .. })
    ));
    assert!(matches!(
        gp.predict_component_full(1, &[0.1; 4]),
        Err(GpError::DimensionMismatch {
            expected: 5,
            got: 4,
            ..
        })
    ));
    let (mut a, mut b) = (vec![0.0; 1], vec![0.0; 2]);
    assert!(matches!(
        gp.predict_component_grad(0, &[0.1, 0.2], &mut a, &mut b),
        Err(GpError::DimensionMismatch { what: "dmean", .. })
    ));
    assert!(matches!(
        gp.predict_component_many(2, Mat::<f64>::zeros(3, 3).as_ref()),
        Err(GpError::DimensionMismatch {
            expected: 2,
            got: 3,
            ..
        })
    ));
    assert!(matches!(
        gp.component_noise_var(5),
        Err(GpError::InvalidArgument { .. })
    ));
}
