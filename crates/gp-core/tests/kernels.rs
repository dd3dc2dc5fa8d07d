//! Kernel tests: finite-difference gradients, batched forms against pairwise evaluation, PSD
//! Gram matrices, closed forms, validation and serde round-trips.

use faer::{Mat, Side};
use gp_core::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn random_points(n: usize, d: usize, seed: u64) -> Mat<f64> {
    let mut r = rng(seed);
    Mat::from_fn(n, d, |_, _| r.random::<f64>())
}

fn row(x: &Mat<f64>, i: usize) -> Vec<f64> {
    (0..x.ncols()).map(|j| x[(i, j)]).collect()
}

/// One of each kernel on `d = 4` inputs, all behind `AnyKernel`, with non-trivial
/// hyperparameters. The additive ones use a non-contiguous layout (copy path) and a contiguous
/// one (sub-slice path), with mixed component types.
fn all_kernels() -> Vec<AnyKernel> {
    let se = SeArd::new(1.7, vec![0.3, 0.5, 0.8, 0.4]).unwrap();
    let m32 = Matern32Ard::new(0.6, vec![0.4, 0.25, 0.9, 0.6]).unwrap();
    let m52 = Matern52Ard::new(2.3, vec![0.35, 0.7, 0.5, 0.3]).unwrap();
    let lap = Laplace::new(1.2, vec![2.0, 0.7, 3.0, 1.5]).unwrap();
    let add_mixed = AnyKernel::additive(
        vec![vec![2, 0], vec![3], vec![1]],
        vec![
            Matern52Ard::new(0.8, vec![0.4, 0.6]).unwrap().into(),
            Laplace::new(0.5, vec![2.5]).unwrap().into(),
            SeArd::new(1.3, vec![0.3]).unwrap().into(),
        ],
    )
    .unwrap();
    let add_runs = AnyKernel::additive(
        vec![vec![0, 1], vec![2, 3]],
        vec![
            SeArd::new(0.9, vec![0.3, 0.6]).unwrap().into(),
            Matern32Ard::new(1.1, vec![0.5, 0.4]).unwrap().into(),
        ],
    )
    .unwrap();
    vec![
        se.into(),
        m32.into(),
        m52.into(),
        lap.into(),
        add_mixed,
        add_runs,
    ]
}

/// Central differences of `eval` in `a` against `eval_grad_a`, at random pairs.
fn check_grad_x<K: Kernel>(k: &K, seed: u64) {
    let d = k.dim();
    let pts = random_points(12, d, seed);
    let h = 1e-6;
    let mut grad = vec![0.0; d];
    for p in 0..6 {
        let (a, b) = (row(&pts, 2 * p), row(&pts, 2 * p + 1));
        let v = k.eval_grad_a(&a, &b, &mut grad);
        assert!((v - k.eval(&a, &b)).abs() <= 1e-14 * v.abs().max(1.0));
        for j in 0..d {
            let (mut ap, mut am) = (a.clone(), a.clone());
            ap[j] += h;
            am[j] -= h;
            let fd = (k.eval(&ap, &b) - k.eval(&am, &b)) / (2.0 * h);
            assert!(
                (fd - grad[j]).abs() <= 1e-6 * (1.0 + grad[j].abs()),
                "{k:?}: d/da[{j}] analytic {} vs FD {fd}",
                grad[j]
            );
        }
    }
}

/// Central differences of `eval` in every log-parameter against `eval_grad_params`.
fn check_grad_params<K: Kernel + Clone>(k: &K, seed: u64) {
    let d = k.dim();
    let np = k.n_params();
    let pts = random_points(8, d, seed);
    let base = k.log_params();
    let h = 1e-6;
    let mut grad = vec![0.0; np];
    for p in 0..4 {
        let (a, b) = (row(&pts, 2 * p), row(&pts, 2 * p + 1));
        let v = k.eval_grad_params(&a, &b, &mut grad);
        assert!((v - k.eval(&a, &b)).abs() <= 1e-14 * v.abs().max(1.0));
        for q in 0..np {
            let (mut kp, mut km) = (k.clone(), k.clone());
            let (mut pp, mut pm) = (base.clone(), base.clone());
            pp[q] += h;
            pm[q] -= h;
            kp.set_log_params(&pp).unwrap();
            km.set_log_params(&pm).unwrap();
            let fd = (kp.eval(&a, &b) - km.eval(&a, &b)) / (2.0 * h);
            assert!(
                (fd - grad[q]).abs() <= 1e-6 * (1.0 + grad[q].abs()),
                "{k:?}: d/d{} analytic {} vs FD {fd}",
                k.param_names()[q],
                grad[q]
            );
        }
    }
}

/// `cross` and `gram` against pairwise `eval`, with inputs offset by `shift` (a large common
/// offset probes the cancellation of the GEMM distance form).
fn check_cross<K: Kernel>(k: &K, shift: f64, tol: f64, seed: u64) {
    let d = k.dim();
    let mut a = random_points(7, d, seed);
    let mut b = random_points(9, d, seed + 1);
    for j in 0..d {
        for i in 0..a.nrows() {
            a[(i, j)] += shift;
        }
        for i in 0..b.nrows() {
            b[(i, j)] += shift;
        }
    }
    // A coincident pair and a nearly coincident pair.
    for j in 0..d {
        b[(0, j)] = a[(0, j)];
        b[(1, j)] = a[(1, j)] + 1e-7;
    }
    let mut out = Mat::zeros(7, 9);
    k.cross(a.as_ref(), b.as_ref(), out.as_mut());
    for i in 0..7 {
        for j in 0..9 {
            let e = k.eval(&row(&a, i), &row(&b, j));
            assert!(
                (out[(i, j)] - e).abs() <= tol,
                "{k:?}: cross[{i},{j}] = {} vs eval {e}",
                out[(i, j)]
            );
        }
    }
    let g = k.gram(a.as_ref());
    for i in 0..7 {
        for j in 0..7 {
            let e = k.eval(&row(&a, i), &row(&a, j));
            assert!((g[(i, j)] - e).abs() <= tol, "{k:?}: gram[{i},{j}]");
            assert_eq!(g[(i, j)], g[(j, i)]);
        }
    }
}

/// `gram_grad_contract` against the plain double sum `Σ_ij w_ij ∂k(x_i, x_j)/∂ξ_p`.
fn check_contract<K: Kernel>(k: &K, symmetric: bool, seed: u64) {
    check_contract_shifted(k, symmetric, 0.0, seed);
}

/// As [`check_contract`], with all inputs offset by `shift`.
fn check_contract_shifted<K: Kernel>(k: &K, symmetric: bool, shift: f64, seed: u64) {
    let (n, d, np) = (30, k.dim(), k.n_params());
    let mut x = random_points(n, d, seed);
    for j in 0..d {
        for i in 0..n {
            x[(i, j)] += shift;
        }
    }
    let mut r = rng(seed + 7);
    let mut w = Mat::from_fn(n, n, |_, _| r.random::<f64>() * 2.0 - 1.0);
    if symmetric {
        w = Mat::from_fn(n, n, |i, j| w[(i, j)] + w[(j, i)]);
    }
    let got = k.gram_grad_contract(x.as_ref(), w.as_ref());
    let mut want = vec![0.0; np];
    let mut scale = vec![0.0; np];
    let mut g = vec![0.0; np];
    for i in 0..n {
        for j in 0..n {
            k.eval_grad_params(&row(&x, i), &row(&x, j), &mut g);
            for p in 0..np {
                want[p] += w[(i, j)] * g[p];
                scale[p] += (w[(i, j)] * g[p]).abs();
            }
        }
    }
    let check = |form: &str, got: &[f64]| {
        assert_eq!(got.len(), np);
        for p in 0..np {
            assert!(
                (got[p] - want[p]).abs() <= 1e-10 * (1.0 + scale[p]),
                "{k:?}: {form} contract[{p}] = {} vs brute force {}",
                got[p],
                want[p]
            );
        }
    };
    check("pairwise", &got);
    // The given-Gram form reads only the lower triangles: garbage above the diagonal of both
    // matrices must not matter.
    if symmetric && k.contract_uses_gram() {
        let mut w_lower = w.clone();
        let mut gram = k.gram(x.as_ref());
        for j in 0..n {
            for i in 0..j {
                w_lower[(i, j)] = f64::NAN;
                gram[(i, j)] = f64::NAN;
            }
        }
        let given = k
            .gram_grad_contract_given_gram(x.as_ref(), w_lower.as_ref(), gram.as_ref())
            .expect("contract_uses_gram promises the given-Gram form");
        check("given-Gram", &given);
    }
}

/// Cholesky of `K + 1e-10 I` succeeds on 50 random points, and the smallest pivot is positive.
fn check_psd<K: Kernel>(k: &K, seed: u64) {
    let x = random_points(50, k.dim(), seed);
    let mut g = k.gram(x.as_ref());
    for i in 0..50 {
        g[(i, i)] += 1e-10;
    }
    assert!(g.llt(Side::Lower).is_ok(), "{k:?}: Gram not PD");
}

#[test]
fn gradients_in_x_match_finite_differences() {
    for (s, k) in all_kernels().iter().enumerate() {
        check_grad_x(k, 10 + s as u64);
    }
    check_grad_x(
        &Additive::se_groups(vec![vec![1], vec![0, 2]], &[0.7, 1.4], &[0.3, 0.5]).unwrap(),
        3,
    );
}

#[test]
fn gradients_in_log_params_match_finite_differences() {
    for (s, k) in all_kernels().iter().enumerate() {
        check_grad_params(k, 20 + s as u64);
    }
    check_grad_params(
        &Additive::laplace_groups(vec![vec![1], vec![0, 2]], &[0.5, 0.5], &[3.0, 1.0, 2.0])
            .unwrap(),
        4,
    );
}

#[test]
fn cross_and_gram_equal_pairwise_eval() {
    for (s, k) in all_kernels().iter().enumerate() {
        check_cross(k, 0.0, 1e-12, 30 + s as u64);
        // Inputs around 1e3 with lengthscales ~0.3: the centred GEMM form stays accurate
        // (without centring the error here is ~3e-9).
        check_cross(k, 1e3, 1e-12, 40 + s as u64);
    }
}

#[test]
fn gram_grad_contract_equals_brute_force() {
    for (s, k) in all_kernels().iter().enumerate() {
        check_contract(k, true, 50 + s as u64);
        check_contract(k, false, 60 + s as u64);
    }
    // Typed (non-AnyKernel) SE-ARD at the ML-II size of interest (d = 6).
    let se = SeArd::new(2.0, vec![0.2, 0.4, 0.3, 0.9, 0.5, 0.7]).unwrap();
    check_contract(&se, true, 70);
    // Its given-Gram form on inputs offset by 1e3 (uncentred differences).
    check_contract_shifted(&se, true, 1e3, 77);
    // d = 20 takes the GEMM matrix form; inputs offset by 1e3 check its centring.
    let ls: Vec<f64> = (0..20).map(|j| 0.8 + 0.1 * j as f64).collect();
    let wide: [AnyKernel; 3] = [
        SeArd::new(1.5, ls.clone()).unwrap().into(),
        Matern32Ard::new(0.7, ls.clone()).unwrap().into(),
        Matern52Ard::new(1.1, ls).unwrap().into(),
    ];
    for (s, k) in wide.iter().enumerate() {
        check_contract_shifted(k, true, 0.0, 71 + s as u64);
        check_contract_shifted(k, false, 1e3, 74 + s as u64);
    }
}

#[test]
fn gram_is_positive_definite() {
    for (s, k) in all_kernels().iter().enumerate() {
        check_psd(k, 80 + s as u64);
    }
}

#[test]
fn gradient_at_coincident_points_is_zero_and_finite() {
    for k in all_kernels() {
        let a = vec![0.3, 0.1, 0.7, 0.5];
        let mut g = vec![f64::NAN; 4];
        let v = k.eval_grad_a(&a, &a, &mut g);
        assert_eq!(v, k.diag(&a), "{k:?}");
        assert!(g.iter().all(|&x| x == 0.0), "{k:?}: {g:?}");
        let mut gp = vec![f64::NAN; k.n_params()];
        k.eval_grad_params(&a, &a, &mut gp);
        assert!(gp.iter().all(|x| x.is_finite()), "{k:?}: {gp:?}");
    }
    // Matérn near r = 0: the gradient is smooth there, so FD still agrees at tiny distances.
    let m52 = Matern52Ard::new(1.0, vec![0.5, 0.5]).unwrap();
    let m32 = Matern32Ard::new(1.0, vec![0.5, 0.5]).unwrap();
    for k in [AnyKernel::from(m52), AnyKernel::from(m32)] {
        let (a, b) = ([0.2, 0.4], [0.2 + 1e-4, 0.4 - 2e-4]);
        let mut g = [0.0; 2];
        k.eval_grad_a(&a, &b, &mut g);
        let h = 1e-7;
        let fd = (k.eval(&[a[0] + h, a[1]], &b) - k.eval(&[a[0] - h, a[1]], &b)) / (2.0 * h);
        assert!((fd - g[0]).abs() < 1e-6, "{k:?}: {fd} vs {}", g[0]);
    }
}

/// The general Matérn form `s² 2^{1−ν}/Γ(ν) z^ν K_ν(z)`, `z = √(2ν) r`, with the half-integer
/// Bessel functions `K_{3/2}(z) = √(π/2z) e^{−z}(1 + 1/z)` and
/// `K_{5/2}(z) = √(π/2z) e^{−z}(1 + 3/z + 3/z²)`, written independently of the kernel code.
fn matern_bessel(nu: f64, s2: f64, r: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let z = (2.0 * nu).sqrt() * r;
    let (gamma, k_nu) = if nu == 1.5 {
        (
            pi.sqrt() / 2.0,
            (pi / (2.0 * z)).sqrt() * (-z).exp() * (1.0 + 1.0 / z),
        )
    } else {
        (
            3.0 * pi.sqrt() / 4.0,
            (pi / (2.0 * z)).sqrt() * (-z).exp() * (1.0 + 3.0 / z + 3.0 / (z * z)),
        )
    };
    s2 * 2f64.powf(1.0 - nu) / gamma * z.powf(nu) * k_nu
}

#[test]
fn matern_matches_bessel_closed_forms() {
    let (s2, ls) = (1.9, vec![0.4, 1.3]);
    let m32 = Matern32Ard::new(s2, ls.clone()).unwrap();
    let m52 = Matern52Ard::new(s2, ls.clone()).unwrap();
    // At r = ℓ along one axis.
    let v32 = m32.eval(&[0.0, 0.0], &[0.4, 0.0]);
    let v52 = m52.eval(&[0.0, 0.0], &[0.0, 1.3]);
    let s3 = 3f64.sqrt();
    let s5 = 5f64.sqrt();
    assert!((v32 - s2 * (1.0 + s3) * (-s3).exp()).abs() < 1e-14);
    assert!((v52 - s2 * (1.0 + s5 + 5.0 / 3.0) * (-s5).exp()).abs() < 1e-14);
    // Against the Bessel form at several anisotropic distances.
    for &(dx, dy) in &[(0.05, 0.0), (0.4, 1.3), (1.0, -2.0), (-0.2, 0.7)] {
        let r = ((dx / ls[0]) * (dx / ls[0]) + (dy / ls[1]) * (dy / ls[1])).sqrt();
        let a = [0.1, 0.2];
        let b = [0.1 + dx, 0.2 + dy];
        let (e32, e52) = (matern_bessel(1.5, s2, r), matern_bessel(2.5, s2, r));
        assert!((m32.eval(&a, &b) - e32).abs() < 1e-12 * s2, "r = {r}");
        assert!((m52.eval(&a, &b) - e52).abs() < 1e-12 * s2, "r = {r}");
    }
    // k(x, x) = s², and the smoother kernel decays more slowly at short range (both are
    // 1 − c r² + …: c = 3/2 for ν = 3/2 and 5/6 for ν = 5/2).
    assert_eq!(m32.eval(&[0.3, 0.3], &[0.3, 0.3]), s2);
    let near = [0.3 + 0.01, 0.3];
    assert!(m52.eval(&[0.3, 0.3], &near) > m32.eval(&[0.3, 0.3], &near));
}

#[test]
fn laplace_is_a_product_of_exponentials() {
    let k = Laplace::new(2.5, vec![10.0, 0.5, 3.0]).unwrap();
    let (a, b) = ([0.1, 0.9, 0.4], [0.3, 0.2, 0.45]);
    let want = 2.5 * (-10.0f64 * 0.2).exp() * (-0.5f64 * 0.7).exp() * (-3.0f64 * 0.05).exp();
    assert!((k.eval(&a, &b) - want).abs() < 1e-14);
    // At |Δ| = 1/λ in one dimension the value is s²/e.
    let v = k.eval(&[0.0, 0.0, 0.0], &[0.1, 0.0, 0.0]);
    assert!((v - 2.5 / std::f64::consts::E).abs() < 1e-14);
    // Subgradient choice: a coordinate at equality contributes 0; others keep their sign.
    let mut g = [0.0; 3];
    let kv = k.eval_grad_a(&[0.1, 0.5, 0.4], &[0.3, 0.5, 0.2], &mut g);
    assert!((g[0] - 10.0 * kv).abs() < 1e-12 && g[1] == 0.0 && (g[2] + 3.0 * kv).abs() < 1e-12);
}

#[test]
fn additive_decomposes_into_components() {
    let add = Additive::se_groups(
        vec![vec![2], vec![0, 3], vec![1]],
        &[0.5, 1.5, 2.0],
        &[0.2, 0.4, 0.7],
    )
    .unwrap();
    assert_eq!((add.n_groups(), add.dim(), add.n_params()), (3, 4, 7));
    assert_eq!(add.param_range(1), 2..5);
    assert_eq!(add.project(1, &[10.0, 11.0, 12.0, 13.0]), vec![10.0, 13.0]);
    let x = random_points(6, 4, 90);
    let (a, b) = (row(&x, 0), row(&x, 1));
    // Sum of components, each an isotropic SE on its projected coordinates.
    let manual: f64 = (0..3)
        .map(|m| {
            let c = SeArd::isotropic(
                [0.5, 1.5, 2.0][m],
                [0.2, 0.4, 0.7][m],
                add.groups()[m].len(),
            )
            .unwrap();
            c.eval(&add.project(m, &a), &add.project(m, &b))
        })
        .sum();
    assert!((add.eval(&a, &b) - manual).abs() < 1e-14);
    assert!((add.diag(&a) - 4.0).abs() < 1e-14);
    // Component gradients are zero outside the group and sum to the full gradient.
    let mut full = vec![0.0; 4];
    add.eval_grad_a(&a, &b, &mut full);
    let mut sum = [0.0; 4];
    for m in 0..3 {
        let mut g = vec![f64::NAN; 4];
        let v = add.eval_component_grad_a(m, &a, &b, &mut g);
        assert_eq!(v, add.eval_component(m, &a, &b));
        for (i, gi) in g.iter().enumerate() {
            if !add.groups()[m].contains(&i) {
                assert_eq!(*gi, 0.0);
            }
            sum[i] += gi;
        }
    }
    for i in 0..4 {
        assert!((sum[i] - full[i]).abs() < 1e-14);
    }
    // Component cross-covariances sum to the full one.
    let mut total = Mat::zeros(6, 6);
    let mut c = Mat::zeros(6, 6);
    for m in 0..3 {
        add.cross_component(m, x.as_ref(), x.as_ref(), c.as_mut());
        total += &c;
        let gm = add.gram_component(m, x.as_ref());
        assert!((&gm - &c).norm_max() < 1e-12);
    }
    assert!((&total - add.gram(x.as_ref())).norm_max() < 1e-12);
    // A single group over all dims is just its component.
    let one = Additive::new(
        vec![vec![0, 1, 2, 3]],
        vec![SeArd::isotropic(1.2, 0.3, 4).unwrap()],
    )
    .unwrap();
    let se = SeArd::isotropic(1.2, 0.3, 4).unwrap();
    assert!((one.eval(&a, &b) - se.eval(&a, &b)).abs() < 1e-15);
}

#[test]
fn additive_laplace_matches_ebo_kernel() {
    // ch. 8 §3.3 ExactLaplace: (1/K_g) Σ_m exp(−Σ_{d∈A_m} k_d |Δ_d|), here with K_g = 2.
    let rates = [10.0, 4.0, 7.0];
    let k = Additive::laplace_groups(vec![vec![0, 2], vec![1]], &[0.5, 0.5], &rates).unwrap();
    let (a, b) = ([0.1, 0.6, 0.3], [0.15, 0.4, 0.25]);
    let want = 0.5 * (-(10.0f64 * 0.05 + 7.0 * 0.05)).exp() + 0.5 * (-4.0f64 * 0.2).exp();
    assert!((k.eval(&a, &b) - want).abs() < 1e-14);
    assert_eq!(k.diag(&a), 1.0);
}

fn invalid_name(e: GpError) -> (String, f64) {
    match e {
        GpError::InvalidHyperparameter { name, value, .. } => (name, value),
        other => panic!("expected InvalidHyperparameter, got {other:?}"),
    }
}

fn invalid_reason(e: GpError) -> String {
    match e {
        GpError::InvalidArgument { reason, .. } => reason,
        other => panic!("expected InvalidArgument, got {other:?}"),
    }
}

#[test]
fn invalid_hyperparameters_are_errors_naming_the_value() {
    assert_eq!(
        invalid_name(Matern52Ard::new(-1.0, vec![0.3]).unwrap_err()),
        ("signal_var".into(), -1.0)
    );
    let (name, v) = invalid_name(Matern32Ard::new(1.0, vec![0.3, f64::NAN]).unwrap_err());
    assert!(name == "lengthscale[1]" && v.is_nan());
    assert_eq!(
        invalid_name(Laplace::new(1.0, vec![0.3, 0.0]).unwrap_err()),
        ("rate[1]".into(), 0.0)
    );
    assert!(matches!(
        Laplace::new(1.0, vec![]),
        Err(GpError::InvalidArgument { .. })
    ));
    let mut m = Matern52Ard::new(1.0, vec![0.3, 0.4]).unwrap();
    assert_eq!(
        invalid_name(m.set_log_params(&[0.0, 0.1, 800.0]).unwrap_err()),
        ("log_lengthscale[1]".into(), 800.0)
    );
    assert!(matches!(
        m.set_log_params(&[0.0, 0.1]),
        Err(GpError::DimensionMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    assert!(invalid_reason(
        m.clone()
            .with_bounds(vec![(0.0, 1.0), (2.0, 1.0), (0.0, 1.0)])
            .unwrap_err()
    )
    .contains("log_lengthscale[0]"));
    assert!(Laplace::new(1.0, vec![1.0])
        .unwrap()
        .with_bounds(vec![(0.0, 1.0)])
        .is_err());
    assert!(SeArd::new(1.0, vec![1.0])
        .unwrap()
        .with_bounds(vec![(f64::NEG_INFINITY, 1.0), (0.0, 1.0)])
        .is_err());
    // Additive: the failing component is named, and the kernel is left unchanged.
    let mut add = Additive::se_groups(vec![vec![0], vec![1]], &[1.0, 2.0], &[0.3, 0.4]).unwrap();
    let before = add.clone();
    let (name, v) = invalid_name(add.set_log_params(&[0.1, 0.2, f64::NAN, 0.3]).unwrap_err());
    assert!(name == "group[1].log_signal_var" && v.is_nan());
    assert_eq!(add, before);
    assert_eq!(
        invalid_name(Additive::se_groups(vec![vec![0]], &[1.0], &[-0.5]).unwrap_err()),
        ("lengthscales[0]".into(), -0.5)
    );
}

#[test]
fn bad_groups_are_errors_naming_the_problem() {
    let se = |d| SeArd::isotropic(1.0, 0.3, d).unwrap();
    let reason =
        |g: Vec<Vec<usize>>, c: Vec<SeArd>| invalid_reason(Additive::new(g, c).unwrap_err());
    assert!(reason(vec![], vec![]).contains("at least one group"));
    assert!(reason(vec![vec![0], vec![1]], vec![se(1)]).contains("2 groups but 1 components"));
    assert!(reason(vec![vec![0], vec![]], vec![se(1), se(1)]).contains("group 1 is empty"));
    assert!(reason(vec![vec![0, 1], vec![1]], vec![se(2), se(1)])
        .contains("dimension 1 appears in group 0 and again in group 1"));
    assert!(reason(vec![vec![0], vec![3]], vec![se(1), se(1)]).contains("dimension 3"));
    assert!(reason(vec![vec![0, 2], vec![1]], vec![se(1), se(1)])
        .contains("component 0 has input dimension 1 but group 0 has 2 dims"));
    assert!(matches!(
        Additive::laplace_groups(vec![vec![0], vec![1]], &[1.0, 1.0], &[1.0]),
        Err(GpError::DimensionMismatch {
            expected: 2,
            got: 1,
            ..
        })
    ));
}

#[test]
fn any_kernel_serde_round_trip() {
    for k in all_kernels() {
        let json = serde_json::to_string(&k).unwrap();
        let back: AnyKernel = serde_json::from_str(&json).unwrap();
        assert_eq!(back, k, "{json}");
        let a = [0.1, 0.2, 0.3, 0.4];
        let b = [0.5, 0.1, 0.9, 0.2];
        assert_eq!(back.eval(&a, &b), k.eval(&a, &b));
        assert!(
            json.starts_with(&format!("{{\"kind\":\"{}\"", k.kind())),
            "{json}"
        );
    }
}

#[test]
fn any_kernel_configs_are_validated_on_load() {
    // Bounds may be omitted in a config.
    let k: AnyKernel = serde_json::from_str(
        r#"{"kind":"matern52_ard","signal_var":1.5,"lengthscales":[0.2,0.3]}"#,
    )
    .unwrap();
    assert_eq!(k, Matern52Ard::new(1.5, vec![0.2, 0.3]).unwrap().into());
    let add: AnyKernel = serde_json::from_str(
        r#"{"kind":"additive","groups":[[1],[0]],"components":[
            {"kind":"laplace","signal_var":0.5,"rates":[10.0]},
            {"kind":"se_ard","signal_var":0.5,"lengthscales":[0.1]}]}"#,
    )
    .unwrap();
    assert_eq!(add.dim(), 2);
    for bad in [
        r#"{"kind":"se_ard","signal_var":-1.0,"lengthscales":[0.2]}"#,
        r#"{"kind":"laplace","signal_var":1.0,"rates":[0.0]}"#,
        r#"{"kind":"matern32_ard","signal_var":1.0,"lengthscales":[0.2],"bounds":[[0,1]]}"#,
        r#"{"kind":"se_ard","signal_var":1.0,"lenghtscales":[0.2]}"#,
        r#"{"kind":"additive","groups":[[0],[0]],"components":[
            {"kind":"se_ard","signal_var":1.0,"lengthscales":[0.2]},
            {"kind":"se_ard","signal_var":1.0,"lengthscales":[0.2]}]}"#,
        r#"{"kind":"rbf","signal_var":1.0,"lengthscales":[0.2]}"#,
    ] {
        let err = serde_json::from_str::<AnyKernel>(bad);
        assert!(err.is_err(), "accepted {bad}");
    }
    let msg = serde_json::from_str::<AnyKernel>(
        r#"{"kind":"se_ard","signal_var":-1.0,"lengthscales":[0.2]}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(msg.contains("signal_var = -1"), "{msg}");
}

#[test]
fn any_kernel_dispatches_like_the_inner_kernel() {
    let inner = Matern52Ard::new(1.3, vec![0.2, 0.5, 0.4]).unwrap();
    let mut any = AnyKernel::from(inner.clone());
    assert_eq!(any.param_names(), inner.param_names());
    assert_eq!(any.log_param_bounds(), inner.log_param_bounds());
    let p = vec![0.1, -1.0, -0.5, -0.9];
    any.set_log_params(&p).unwrap();
    for (got, want) in any.log_params().iter().zip(&p) {
        assert!((got - want).abs() < 1e-14);
    }
    let x = random_points(10, 3, 95);
    let mut w = Mat::zeros(10, 10);
    for i in 0..10 {
        w[(i, i)] = 1.0;
    }
    let mut typed = inner;
    typed.set_log_params(&p).unwrap();
    assert_eq!(
        any.gram_grad_contract(x.as_ref(), w.as_ref()),
        typed.gram_grad_contract(x.as_ref(), w.as_ref())
    );
    assert_eq!(any.contract_uses_gram(), typed.contract_uses_gram());
    let gram = typed.gram(x.as_ref());
    assert_eq!(
        any.gram_grad_contract_given_gram(x.as_ref(), w.as_ref(), gram.as_ref()),
        typed.gram_grad_contract_given_gram(x.as_ref(), w.as_ref(), gram.as_ref())
    );
}

#[test]
fn empty_point_sets_are_handled() {
    for k in all_kernels() {
        let d = k.dim();
        let (empty, some) = (Mat::<f64>::zeros(0, d), random_points(3, d, 99));
        let mut out = Mat::zeros(0, 3);
        k.cross(empty.as_ref(), some.as_ref(), out.as_mut());
        let mut out = Mat::zeros(3, 0);
        k.cross(some.as_ref(), empty.as_ref(), out.as_mut());
        assert_eq!(k.gram(empty.as_ref()).nrows(), 0);
        let w = Mat::<f64>::zeros(0, 0);
        let c = k.gram_grad_contract(empty.as_ref(), w.as_ref());
        assert_eq!(c, vec![0.0; k.n_params()], "{k:?}");
    }
}
