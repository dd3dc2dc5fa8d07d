//! The closed-form functions of ch. 6 §7 at their published optima: value to the published
//! precision, not beaten by random points, and a local maximum (no perturbation or local pattern
//! search gains more than the published precision).

use bo_benchmarks::synthetic::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Half a unit in the last published digit of `f*`.
fn half_ulp(decimals: i32) -> f64 {
    0.5 * 10f64.powi(-decimals)
}

/// Compass (pattern) search for a local maximum inside the box, started at `x0`: independent
/// of gp-core's optimiser and of any gradient.
fn pattern_search(obj: &dyn Objective, x0: &[f64]) -> (Vec<f64>, f64) {
    let b = obj.bounds();
    let mut x = x0.to_vec();
    let mut fx = obj.eval(&x).unwrap();
    let mut step = 1e-2;
    while step > 1e-9 {
        let mut improved = false;
        for j in 0..x.len() {
            for s in [-1.0, 1.0] {
                let mut y = x.clone();
                let w = b[j].1 - b[j].0;
                y[j] = (y[j] + s * step * w).clamp(b[j].0, b[j].1);
                let fy = obj.eval(&y).unwrap();
                if fy > fx {
                    (x, fx, improved) = (y, fy, true);
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    (x, fx)
}

/// The three checks of the module docs for one function whose `f*` is published with
/// `decimals` decimals.
fn check_published_optimum(obj: &dyn Objective, decimals: i32, n_random: usize) {
    let name = obj.name().to_string();
    let f_star = obj.optimum().unwrap();
    let x_star = obj.optimizer().unwrap();
    let tol = half_ulp(decimals);
    let at = obj.eval(&x_star).unwrap();
    assert!(
        (at - f_star).abs() <= tol,
        "{name}: f(x*) = {at}, published f* = {f_star} (±{tol})"
    );
    // No random point beats the optimum.
    let b = obj.bounds();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let best_random = (0..n_random)
        .map(|_| {
            let x: Vec<f64> = b
                .iter()
                .map(|&(lo, hi)| rng.random_range(lo..=hi))
                .collect();
            obj.eval(&x).unwrap()
        })
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        best_random <= f_star + tol,
        "{name}: random point {best_random} > f* {f_star}"
    );
    // Small perturbations, in every coordinate direction and in random directions.
    for delta in [1e-4, 1e-3, 1e-2] {
        let mut dirs: Vec<Vec<f64>> = Vec::new();
        for j in 0..x_star.len() {
            for s in [-1.0, 1.0] {
                let mut d = vec![0.0; x_star.len()];
                d[j] = s;
                dirs.push(d);
            }
        }
        for _ in 0..20 {
            dirs.push(
                (0..x_star.len())
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect(),
            );
        }
        for d in dirs {
            let y: Vec<f64> = x_star
                .iter()
                .zip(&d)
                .zip(&b)
                .map(|((&xi, &di), &(lo, hi))| (xi + delta * di * (hi - lo)).clamp(lo, hi))
                .collect();
            let fy = obj.eval(&y).unwrap();
            assert!(
                fy <= at + tol,
                "{name}: f({y:?}) = {fy} > f(x*) = {at} + {tol}"
            );
        }
    }
    // A local search from x* finds nothing better and stays near x*.
    let (x_loc, f_loc) = pattern_search(obj, &x_star);
    assert!(
        f_loc <= f_star + tol,
        "{name}: local search reached {f_loc} > f* {f_star}"
    );
    let moved = x_loc
        .iter()
        .zip(&x_star)
        .zip(&b)
        .map(|((a, c), &(lo, hi))| (a - c).abs() / (hi - lo))
        .fold(0.0, f64::max);
    assert!(
        moved < 1e-3,
        "{name}: local search moved {moved} (relative) from x*"
    );
}

#[test]
fn branin_three_published_optima() {
    let f = Branin::new();
    // 5/(4π) is the exact minimum; the published 0.397887 rounds it.
    assert!((f.optimum().unwrap() + 5.0 / (4.0 * std::f64::consts::PI)).abs() < 5e-7);
    check_published_optimum(&f, 6, 20_000);
    for x in f.all_optimizers() {
        let v = f.eval(&x).unwrap();
        assert!(
            (v - f.optimum().unwrap()).abs() < 5e-7,
            "branin at {x:?}: {v}"
        );
    }
}

#[test]
fn hartmann3_published_optimum() {
    check_published_optimum(&Hartmann3::new(), 5, 20_000);
}

#[test]
fn hartmann6_published_optimum() {
    check_published_optimum(&Hartmann6::new(), 5, 20_000);
}

#[test]
fn eggholder_published_optimum() {
    check_published_optimum(&Eggholder::new(), 4, 50_000);
}

#[test]
fn shekel_published_optima() {
    for m in [5, 7, 10] {
        let f = Shekel::new(m).unwrap();
        check_published_optimum(&f, 4, 20_000);
        // The location refines the published "near (4, 4, 4, 4)".
        let x = f.optimizer().unwrap();
        assert!(
            x.iter().all(|&v| (v - 4.0).abs() < 1e-3),
            "shekel{m}: {x:?}"
        );
        assert!(f.eval(&x).unwrap() >= f.eval(&[4.0; 4]).unwrap());
    }
    assert_eq!(Shekel::ten(), Shekel::new(10).unwrap());
    assert!(Shekel::new(6).is_err());
}

#[test]
fn michalewicz_published_optima() {
    check_published_optimum(&Michalewicz::new(2).unwrap(), 4, 20_000);
    check_published_optimum(&Michalewicz::new(5).unwrap(), 6, 20_000);
    check_published_optimum(&Michalewicz::new(10).unwrap(), 5, 20_000);
    assert!(Michalewicz::new(3).is_err());
}

/// Separability gives an independent check of the numerically known optima: `f*` is the sum of
/// the 1-D maxima of `g_i`, found here by a dense grid plus golden-section refinement.
#[test]
fn michalewicz_optimum_is_sum_of_1d_maxima() {
    let pi = std::f64::consts::PI;
    let mut total = 0.0;
    let spec_x = Michalewicz::new(10).unwrap().optimizer().unwrap();
    for i in 1..=10 {
        let g = |t: f64| Michalewicz::term(i, t);
        let n = 200_000;
        let (mut best_t, mut best) = (0.0, f64::NEG_INFINITY);
        for k in 0..=n {
            let t = pi * k as f64 / n as f64;
            if g(t) > best {
                (best_t, best) = (t, g(t));
            }
        }
        let (mut a, mut b) = (
            (best_t - pi / n as f64).max(0.0),
            (best_t + pi / n as f64).min(pi),
        );
        let r = (5f64.sqrt() - 1.0) / 2.0;
        for _ in 0..100 {
            let (c, d) = (b - r * (b - a), a + r * (b - a));
            if g(c) > g(d) {
                b = d;
            } else {
                a = c;
            }
        }
        let t = 0.5 * (a + b);
        assert!(
            (t - spec_x[i - 1]).abs() < 1e-6,
            "g_{i}: argmax {t} vs spec {}",
            spec_x[i - 1]
        );
        total += g(t);
        if i == 2 {
            assert!((total - 1.8013).abs() < 5e-5, "d=2: {total}");
        }
        if i == 5 {
            assert!((total - 4.687658).abs() < 5e-7, "d=5: {total}");
        }
    }
    assert!((total - 9.66015).abs() < 5e-6, "d=10: {total}");
}

#[test]
fn noise_is_gaussian_with_the_given_std_and_bad_noise_is_an_error() {
    let f = Hartmann6::with_noise(0.1).unwrap();
    let x = [0.5; 6];
    let clean = f.eval(&x).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let n = 20_000;
    let r: Vec<f64> = (0..n)
        .map(|_| f.eval_noisy(&x, &mut rng).unwrap() - clean)
        .collect();
    let mean = r.iter().sum::<f64>() / n as f64;
    let var = r.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    // 5 standard errors.
    assert!(mean.abs() < 5.0 * 0.1 / (n as f64).sqrt(), "mean {mean}");
    assert!(
        (var - 0.01).abs() < 5.0 * 0.01 * (2.0 / n as f64).sqrt(),
        "var {var}"
    );
    // Noise-free objectives return f itself.
    assert_eq!(Hartmann6::new().eval_noisy(&x, &mut rng).unwrap(), clean);
    let e = Branin::with_noise(-1.0).unwrap_err();
    assert!(e.to_string().contains("-1"), "{e}");
    assert!(Eggholder::with_noise(f64::NAN).is_err());
}

#[test]
fn bad_inputs_are_errors() {
    let f = Eggholder::new();
    assert!(matches!(
        f.eval(&[0.0]),
        Err(EvalError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        f.eval(&[600.0, 0.0]),
        Err(EvalError::OutOfBounds { index: 0, .. })
    ));
    assert!(matches!(
        Michalewicz::new(2).unwrap().eval(&[0.0, f64::NAN]),
        Err(EvalError::NonFiniteInput { index: 1, .. })
    ));
}
