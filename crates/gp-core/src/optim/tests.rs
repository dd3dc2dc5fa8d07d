//! Tests of the projected L-BFGS against closed-form minimisers and KKT conditions.

// Index loops mirror the formulas (H x, KKT per coordinate) more plainly than iterators.
#![allow(clippy::needless_range_loop)]

use super::*;

const FREE: (f64, f64) = (f64::NEG_INFINITY, f64::INFINITY);

fn tight() -> LbfgsbOptions {
    LbfgsbOptions {
        memory: 10,
        max_iters: 2000,
        max_evals: 10_000,
        pgtol: 1e-9,
        ftol: 0.0,
    }
}

/// Extended Rosenbrock `Σ_i 100 (x_{i+1} − x_i²)² + (1 − x_i)²`, minimum 0 at all ones.
fn rosenbrock(x: &[f64], g: &mut [f64]) -> f64 {
    g.iter_mut().for_each(|v| *v = 0.0);
    let mut f = 0.0;
    for i in 0..x.len() - 1 {
        let a = x[i + 1] - x[i] * x[i];
        let b = 1.0 - x[i];
        f += 100.0 * a * a + b * b;
        g[i] += -400.0 * x[i] * a - 2.0 * b;
        g[i + 1] += 200.0 * a;
    }
    f
}

/// Beale's function, minimum 0 at (3, 0.5).
fn beale(x: &[f64], g: &mut [f64]) -> f64 {
    let (u, v) = (x[0], x[1]);
    let c = [1.5, 2.25, 2.625];
    let mut f = 0.0;
    g[0] = 0.0;
    g[1] = 0.0;
    for (k, &ck) in c.iter().enumerate() {
        let p = (k + 1) as i32;
        let t = ck - u + u * v.powi(p);
        f += t * t;
        g[0] += 2.0 * t * (v.powi(p) - 1.0);
        g[1] += 2.0 * t * u * (p as f64) * v.powi(p - 1);
    }
    f
}

/// Checks the box KKT conditions: zero gradient on free variables, outward-pointing gradient
/// (sign-wise) on variables at a bound.
fn assert_kkt(x: &[f64], g: &[f64], bounds: &[(f64, f64)], tol: f64) {
    for i in 0..x.len() {
        let (lo, hi) = bounds[i];
        if x[i] <= lo {
            assert!(g[i] >= -tol, "x[{i}] at lower bound but g = {}", g[i]);
        } else if x[i] >= hi {
            assert!(g[i] <= tol, "x[{i}] at upper bound but g = {}", g[i]);
        } else {
            assert!(g[i].abs() <= tol, "x[{i}] = {} free but g = {}", x[i], g[i]);
        }
    }
}

#[test]
fn rosenbrock_2d_unbounded() {
    let r = minimize_bounded(&mut rosenbrock, &[-1.2, 1.0], &[FREE; 2], &tight()).unwrap();
    assert!(r.converged, "{r:?}");
    for v in &r.x {
        assert!((v - 1.0).abs() < 1e-6, "{r:?}");
    }
    assert!(r.f < 1e-12);
    // L-BFGS solves this in well under 100 iterations; a broken direction would not.
    assert!(r.iters < 100, "{} iterations", r.iters);
}

#[test]
fn rosenbrock_10d_unbounded() {
    let x0: Vec<f64> = (0..10)
        .map(|i| if i % 2 == 0 { -1.2 } else { 1.0 })
        .collect();
    let r = minimize_bounded(&mut rosenbrock, &x0, &[FREE; 10], &tight()).unwrap();
    assert!(r.converged, "{r:?}");
    for v in &r.x {
        assert!((v - 1.0).abs() < 1e-5, "{r:?}");
    }
}

#[test]
fn rosenbrock_upper_bound_active() {
    // x ≤ 0.5: for fixed x the best y is x², and d/dx (1 − x)² < 0 up to x = 1, so the
    // constrained minimiser is (0.5, 0.25) with f = 0.25.
    let b = [(-2.0, 0.5), (-2.0, 2.0)];
    let r = minimize_bounded(&mut rosenbrock, &[-1.2, 1.0], &b, &tight()).unwrap();
    assert!(r.converged);
    assert_eq!(r.x[0], 0.5, "variable must sit exactly on its bound");
    assert!((r.x[1] - 0.25).abs() < 1e-8, "{r:?}");
    assert!((r.f - 0.25).abs() < 1e-12);
}

#[test]
fn rosenbrock_lower_bound_active() {
    // y ≥ 1.5 excludes (1, 1). The minimiser is on y = 1.5 at the root of
    // h(x) = −2(1 − x) − 400 x (1.5 − x²) (found here by bisection), where ∂f/∂y > 0.
    let h = |x: f64| -2.0 * (1.0 - x) - 400.0 * x * (1.5 - x * x);
    let (mut a, mut c) = (1.0, 1.5);
    assert!(h(a) < 0.0 && h(c) > 0.0);
    for _ in 0..200 {
        let m = 0.5 * (a + c);
        if h(m) < 0.0 {
            a = m
        } else {
            c = m
        }
    }
    let x_star = 0.5 * (a + c);
    let b = [(-2.0, 2.0), (1.5, 3.0)];
    // (A second, worse KKT point sits near x = −√1.5; start in the basin of the better one.)
    let r = minimize_bounded(&mut rosenbrock, &[1.8, 2.8], &b, &tight()).unwrap();
    assert!(r.converged);
    assert_eq!(r.x[1], 1.5);
    assert!((r.x[0] - x_star).abs() < 1e-7, "{r:?} vs x* = {x_star}");
    let mut g = [0.0; 2];
    rosenbrock(&r.x, &mut g);
    assert!(g[1] > 0.0);
}

/// `½ xᵀHx − bᵀx` with `b = H x* − g*`, so `x*` is the unique KKT point when `g*` is zero on
/// free variables, ≥ 0 at lower and ≤ 0 at upper bounds.
#[test]
fn bounded_quadratic_known_kkt_point() {
    let h = [[4.0, 1.0, 0.5], [1.0, 3.0, -0.7], [0.5, -0.7, 2.0]];
    let bounds = [(-1.0, 1.0), (0.0, 2.0), (-3.0, 0.25)];
    let x_star = [0.3, 0.0, 0.25]; // x1 at its lower bound, x2 at its upper bound
    let g_star = [0.0, 1.7, -0.9];
    let mut b = [0.0; 3];
    for i in 0..3 {
        b[i] = (0..3).map(|j| h[i][j] * x_star[j]).sum::<f64>() - g_star[i];
    }
    let mut f = |x: &[f64], g: &mut [f64]| {
        let mut v = 0.0;
        for i in 0..3 {
            g[i] = (0..3).map(|j| h[i][j] * x[j]).sum::<f64>() - b[i];
            v += 0.5 * x[i] * (g[i] - b[i]);
        }
        v
    };
    let r = minimize_bounded(&mut f, &[-0.9, 1.8, -2.0], &bounds, &tight()).unwrap();
    assert!(r.converged);
    for i in 0..3 {
        assert!((r.x[i] - x_star[i]).abs() < 1e-9, "{r:?}");
    }
    assert_eq!(r.x[1], 0.0);
    assert_eq!(r.x[2], 0.25);
}

#[test]
fn beale_from_standard_start() {
    let b = [(-4.5, 4.5); 2];
    let r = minimize_bounded(&mut beale, &[1.0, 1.0], &b, &tight()).unwrap();
    assert!(r.converged);
    assert!(
        (r.x[0] - 3.0).abs() < 1e-6 && (r.x[1] - 0.5).abs() < 1e-6,
        "{r:?}"
    );
}

/// Box QP `½ xᵀHx − bᵀx` in 20-D, checked against an independent solver: cyclic coordinate
/// descent with exact clipped coordinate minimisation, which converges to the unique
/// minimiser of a strictly convex box QP.
#[test]
fn bounded_quadratic_20d_matches_coordinate_descent() {
    let n = 20;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let a: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..n).map(|_| rng.random::<f64>() - 0.5).collect())
        .collect();
    // H = AᵀA + 0.5 I (well conditioned enough, strictly convex).
    let h: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    (0..n).map(|k| a[k][i] * a[k][j]).sum::<f64>() + if i == j { 0.5 } else { 0.0 }
                })
                .collect()
        })
        .collect();
    let b: Vec<f64> = (0..n).map(|_| 4.0 * (rng.random::<f64>() - 0.5)).collect();
    let bounds: Vec<(f64, f64)> = (0..n).map(|_| (-0.5, 0.5)).collect();
    let hx = |x: &[f64], i: usize| -> f64 { (0..n).map(|j| h[i][j] * x[j]).sum() };
    let mut f = |x: &[f64], g: &mut [f64]| {
        let mut v = 0.0;
        for i in 0..n {
            let hxi = hx(x, i);
            g[i] = hxi - b[i];
            v += 0.5 * x[i] * hxi - b[i] * x[i];
        }
        v
    };
    let r = minimize_bounded(&mut f, &vec![0.0; n], &bounds, &tight()).unwrap();
    assert!(r.converged);
    let mut xc = vec![0.0; n];
    for _ in 0..20_000 {
        for i in 0..n {
            let rest = hx(&xc, i) - h[i][i] * xc[i];
            xc[i] = project((b[i] - rest) / h[i][i], bounds[i]);
        }
    }
    let n_active = xc.iter().filter(|v| v.abs() == 0.5).count();
    assert!(
        n_active >= 3,
        "test should exercise active bounds, got {n_active}"
    );
    for i in 0..n {
        assert!(
            (r.x[i] - xc[i]).abs() < 1e-7,
            "coordinate {i}: {} vs {}",
            r.x[i],
            xc[i]
        );
    }
    // Line searches compare values of size O(1), so the gradient can only be driven down to
    // about sqrt(ε · λ_max) ≈ 1e-7 before the decrease drowns in rounding.
    let mut g = vec![0.0; n];
    f(&r.x, &mut g);
    assert_kkt(&r.x, &g, &bounds, 1e-6);
}

/// `f(x) = Σ x_i − log x_i` is NaN for `x_i < 0` and `+∞` at 0. The start at the upper bound
/// makes the secant model overshoot far into the NaN region; the search must back off.
#[test]
fn non_finite_region_is_backed_out_of() {
    let mut nan_trials = 0;
    let mut f = |x: &[f64], g: &mut [f64]| {
        let mut v = 0.0;
        for i in 0..x.len() {
            v += x[i] - x[i].ln();
            g[i] = 1.0 - 1.0 / x[i];
        }
        if !v.is_finite() {
            nan_trials += 1;
        }
        v
    };
    let bounds = [(-10.0, 10.0), (-10.0, 10.0)];
    let r = minimize_bounded(&mut f, &[10.0, 8.0], &bounds, &tight()).unwrap();
    assert!(r.converged, "{r:?}");
    assert!(r.f.is_finite());
    for v in &r.x {
        assert!((v - 1.0).abs() < 1e-7, "{r:?}");
    }
    assert!(
        nan_trials > 0,
        "the test must actually visit the non-finite region"
    );
}

/// A finite value with an infinite gradient also marks a point as infeasible.
#[test]
fn infinite_value_or_gradient_region() {
    // Quadratic with minimum at 2, but `+∞` beyond 1.5 and a NaN gradient in (1.2, 1.5]:
    // the constrained-by-feasibility answer is the best point ≤ 1.2, i.e. approaching 1.2.
    let mut f = |x: &[f64], g: &mut [f64]| {
        g[0] = 2.0 * (x[0] - 2.0);
        if x[0] > 1.5 {
            return f64::INFINITY;
        }
        if x[0] > 1.2 {
            g[0] = f64::NAN;
        }
        (x[0] - 2.0).powi(2)
    };
    let r = minimize_bounded(&mut f, &[-3.0], &[FREE], &LbfgsbOptions::default()).unwrap();
    assert!(r.f.is_finite());
    assert!(r.x[0] <= 1.2 && r.x[0] > 1.0, "{r:?}");
}

#[test]
fn non_finite_start_is_an_error_and_multistart_skips_it() {
    let mut f = |x: &[f64], g: &mut [f64]| {
        g[0] = 2.0 * x[0];
        if x[0] > 0.5 {
            f64::NAN
        } else {
            x[0] * x[0]
        }
    };
    let b = [(-1.0, 1.0)];
    let e = minimize_bounded(&mut f, &[0.9], &b, &LbfgsbOptions::default()).unwrap_err();
    assert!(matches!(e, GpError::Numerical { .. }), "{e}");
    let r = multistart(
        &mut f,
        &[vec![0.9], vec![-0.8]],
        0,
        &b,
        &LbfgsbOptions::default(),
        1,
    )
    .unwrap();
    assert!(r.x[0].abs() < 1e-6);
    let e = multistart(
        &mut f,
        &[vec![0.9], vec![0.7]],
        0,
        &b,
        &LbfgsbOptions::default(),
        1,
    )
    .unwrap_err();
    assert!(matches!(e, GpError::Numerical { .. }));
}

#[test]
fn bad_inputs_are_errors() {
    let o = LbfgsbOptions::default();
    let e = minimize_bounded(&mut rosenbrock, &[0.0, 0.0], &[(0.0, 1.0)], &o).unwrap_err();
    assert!(matches!(e, GpError::DimensionMismatch { .. }));
    let e = minimize_bounded(&mut rosenbrock, &[0.0, 0.0], &[(1.0, 0.0), FREE], &o).unwrap_err();
    assert!(matches!(e, GpError::InvalidArgument { .. }), "{e}");
    let e = minimize_bounded(&mut rosenbrock, &[f64::NAN, 0.0], &[FREE; 2], &o).unwrap_err();
    assert!(matches!(e, GpError::NonFinite { .. }));
    let bad = LbfgsbOptions {
        memory: 0,
        ..o.clone()
    };
    assert!(minimize_bounded(&mut rosenbrock, &[0.0, 0.0], &[FREE; 2], &bad).is_err());
    let bad = LbfgsbOptions {
        pgtol: f64::NAN,
        ..o.clone()
    };
    assert!(minimize_bounded(&mut rosenbrock, &[0.0, 0.0], &[FREE; 2], &bad).is_err());
    // Random starts in an unbounded box are impossible.
    assert!(multistart(&mut rosenbrock, &[], 3, &[FREE; 2], &o, 0).is_err());
    assert!(multistart(&mut rosenbrock, &[], 0, &[(0.0, 1.0); 2], &o, 0).is_err());
}

#[test]
fn fixed_variables_and_start_outside_box() {
    // lo == hi pins a variable; a start outside the box is projected.
    let b = [(0.7, 0.7), (-2.0, 2.0)];
    let r = minimize_bounded(&mut rosenbrock, &[5.0, -9.0], &b, &tight()).unwrap();
    assert_eq!(r.x[0], 0.7);
    assert!((r.x[1] - 0.49).abs() < 1e-8, "{r:?}");
}

#[test]
fn evaluation_budget_is_respected() {
    let o = LbfgsbOptions {
        max_evals: 25,
        ..tight()
    };
    let mut count = 0;
    let mut f = |x: &[f64], g: &mut [f64]| {
        count += 1;
        rosenbrock(x, g)
    };
    let r = minimize_bounded(&mut f, &[-1.2, 1.0], &[FREE; 2], &o).unwrap();
    assert_eq!(r.evals, count);
    assert!(count <= 25);
    assert!(!r.converged);
}

#[test]
fn multistart_finds_global_minimum_and_is_reproducible() {
    // Two wells: f = (x² − 1)² + 0.3 x, global minimum near x = −1.04, local one near 0.96.
    let mut f = |x: &[f64], g: &mut [f64]| {
        let t = x[0] * x[0] - 1.0;
        g[0] = 4.0 * x[0] * t + 0.3;
        t * t + 0.3 * x[0]
    };
    let b = [(-2.0, 2.0)];
    let o = tight();
    // The given start lies in the basin of the local minimum; random starts find the other.
    let r1 = multistart(&mut f, &[vec![0.9]], 8, &b, &o, 42).unwrap();
    let r2 = multistart(&mut f, &[vec![0.9]], 8, &b, &o, 42).unwrap();
    assert_eq!(r1, r2);
    assert!(r1.x[0] < -1.0, "{r1:?}");
    let mut g = [0.0];
    assert!(f(&r1.x, &mut g) < f(&[0.96], &mut g));
    let local = minimize_bounded(&mut f, &[0.9], &b, &o).unwrap();
    assert!(local.x[0] > 0.9);
}

/// Runs one line search from `x` along `d = −∇f(x)`; returns the accepted value, point and
/// the number of evaluations.
fn line_search(
    f: &mut dyn FnMut(&[f64], &mut [f64]) -> f64,
    x: &[f64],
    bounds: &[(f64, f64)],
    step0: f64,
    extrapolate: bool,
) -> (Option<f64>, Vec<f64>, usize) {
    line_search_mode(f, x, bounds, step0, extrapolate, false)
}

/// [`line_search`] with the value-first trials of [`minimize_bounded_value_first`] or not.
fn line_search_mode(
    f: &mut dyn FnMut(&[f64], &mut [f64]) -> f64,
    x: &[f64],
    bounds: &[(f64, f64)],
    step0: f64,
    extrapolate: bool,
    value_first: bool,
) -> (Option<f64>, Vec<f64>, usize) {
    let n = x.len();
    let mut g = vec![0.0; n];
    let fx = f(x, &mut g);
    let d: Vec<f64> = g.iter().map(|v| -v).collect();
    let slope = -g.iter().map(|v| v * v).sum::<f64>();
    let mut ls = LineSearchBuffers::new(n);
    let mut counts = EvalCounts::default();
    let mut scratch = vec![0.0; n];
    let mut both = |x: &[f64], g: Option<&mut [f64]>| f(x, g.unwrap_or(&mut scratch));
    let ray = Ray {
        x,
        f: fx,
        g: &g,
        d: &d,
        slope,
        bounds,
    };
    let r = wolfe_search(
        &mut both,
        ray,
        step0,
        extrapolate,
        100,
        &mut ls,
        &mut counts,
        value_first,
    );
    (r, ls.x_lo.clone(), counts.values)
}

/// `φ(α) = α⁴/4 − α` from `x = 0` (`φ'(0) = −1`): the strong Wolfe steps with `c₂ = 0.9` are
/// `|α³ − 1| ≤ 0.9`, i.e. `α ∈ [0.1^{1/3}, 1.9^{1/3}]`.
fn quartic(x: &[f64], g: &mut [f64]) -> f64 {
    g[0] = x[0].powi(3) - 1.0;
    x[0].powi(4) / 4.0 - x[0]
}

fn assert_strong_wolfe_quartic(a: f64) {
    let (lo, hi) = (0.1f64.cbrt(), 1.9f64.cbrt());
    assert!(a >= lo && a <= hi, "step {a} outside [{lo}, {hi}]");
    assert!(
        a.powi(4) / 4.0 - a <= -WOLFE_C1 * a,
        "no sufficient decrease at {a}"
    );
}

#[test]
fn wolfe_search_extrapolates_from_a_short_step() {
    let (f, x, evals) = line_search(&mut quartic, &[0.0], &[FREE], 0.01, true);
    assert_strong_wolfe_quartic(x[0]);
    assert_eq!(f, Some(x[0].powi(4) / 4.0 - x[0]));
    assert!(evals > 1, "the short step violates the curvature condition");
    // Without extrapolation (first iteration) the short step itself is taken.
    let (_, x, evals) = line_search(&mut quartic, &[0.0], &[FREE], 0.01, false);
    assert_eq!((x[0], evals), (0.01, 1));
}

#[test]
fn wolfe_search_zooms_back_from_an_overshoot() {
    let (f, x, _) = line_search(&mut quartic, &[0.0], &[FREE], 10.0, true);
    assert!(f.is_some());
    assert_strong_wolfe_quartic(x[0]);
}

#[test]
fn wolfe_search_stops_on_the_bound() {
    // Every Wolfe step lies beyond the bound 0.3: the arc ends there with sufficient decrease.
    let (f, x, _) = line_search(&mut quartic, &[0.0], &[(-1.0, 0.3)], 0.01, true);
    assert_eq!(x[0], 0.3);
    assert_eq!(f, Some(0.3f64.powi(4) / 4.0 - 0.3));
}

#[test]
fn wolfe_search_backs_out_of_a_non_finite_region() {
    let mut f = |x: &[f64], g: &mut [f64]| {
        if x[0] > 0.7 {
            g[0] = f64::NAN;
            return f64::INFINITY;
        }
        quartic(x, g)
    };
    let (v, x, _) = line_search(&mut f, &[0.0], &[FREE], 10.0, true);
    assert!(v.is_some_and(f64::is_finite));
    assert!(x[0] <= 0.7 && x[0] >= 0.1f64.cbrt(), "{x:?}");
}

#[test]
fn wolfe_search_is_exact_on_a_quadratic() {
    // f = Σ aᵢ xᵢ²: along d = −g the minimiser is α* = gᵀg / (2 Σ aᵢ gᵢ²), and the cubic
    // through the start and one overshooting trial reproduces the quadratic exactly.
    let a = [1.0, 4.0, 9.0];
    let mut f = |x: &[f64], g: &mut [f64]| {
        let mut v = 0.0;
        for i in 0..3 {
            g[i] = 2.0 * a[i] * x[i];
            v += a[i] * x[i] * x[i];
        }
        v
    };
    let x0 = [1.0, -0.5, 0.25];
    let g0: Vec<f64> = (0..3).map(|i| 2.0 * a[i] * x0[i]).collect();
    let gg: f64 = g0.iter().map(|v| v * v).sum();
    let gag: f64 = (0..3).map(|i| a[i] * g0[i] * g0[i]).sum();
    let alpha = gg / (2.0 * gag);
    // The value-first search has no slope at the overshoot and interpolates quadratically,
    // which is just as exact here.
    for value_first in [false, true] {
        let (_, x, evals) =
            line_search_mode(&mut f, &x0, &[FREE; 3], 5.0 * alpha, true, value_first);
        assert_eq!(evals, 2);
        for i in 0..3 {
            let want = x0[i] - alpha * g0[i];
            assert!((x[i] - want).abs() < 1e-12, "{x:?}");
        }
    }
}

/// Wraps an eager objective for [`minimize_bounded_value_first`] and checks its contract: a
/// gradient is asked for only at the point of the value request just before it (or at the
/// start), and the counts it keeps match the optimiser's.
struct ValueFirstProbe<'a> {
    f: &'a mut dyn FnMut(&[f64], &mut [f64]) -> f64,
    last_value_at: Option<Vec<f64>>,
    values: usize,
    grads: usize,
}

impl ValueFirstProbe<'_> {
    fn call(&mut self, x: &[f64], g: Option<&mut [f64]>) -> f64 {
        let mut scratch = vec![0.0; x.len()];
        match g {
            None => {
                self.values += 1;
                self.last_value_at = Some(x.to_vec());
                (self.f)(x, &mut scratch)
            }
            Some(g) => {
                self.grads += 1;
                match self.last_value_at.take() {
                    Some(at) => assert_eq!(at, x, "gradient asked at a new point"),
                    // Only the start point is evaluated with its gradient at once.
                    None => assert_eq!((self.values, self.grads), (0, 1)),
                }
                (self.f)(x, g)
            }
        }
    }
}

fn value_first(
    f: &mut dyn FnMut(&[f64], &mut [f64]) -> f64,
    x0: &[f64],
    bounds: &[(f64, f64)],
) -> OptResult {
    let mut probe = ValueFirstProbe {
        f,
        last_value_at: None,
        values: 0,
        grads: 0,
    };
    let r = minimize_bounded_value_first(
        &mut |x: &[f64], g: Option<&mut [f64]>| probe.call(x, g),
        x0,
        bounds,
        &tight(),
    )
    .unwrap();
    // The start point's one call counts as a value evaluation with its gradient.
    assert_eq!((r.evals, r.grad_evals), (probe.values + 1, probe.grads));
    assert!(r.grad_evals <= r.evals);
    r
}

#[test]
fn value_first_reaches_the_same_minimisers() {
    let r = value_first(&mut rosenbrock, &[-1.2, 1.0], &[FREE; 2]);
    assert!(r.converged, "{r:?}");
    assert!(r.x.iter().all(|v| (v - 1.0).abs() < 1e-6), "{r:?}");
    // The overshooting trials of Rosenbrock's valley are rejected without a gradient.
    assert!(r.grad_evals < r.evals, "{r:?}");
    let x0: Vec<f64> = (0..10)
        .map(|i| if i % 2 == 0 { -1.2 } else { 1.0 })
        .collect();
    let r = value_first(&mut rosenbrock, &x0, &[FREE; 10]);
    assert!(r.x.iter().all(|v| (v - 1.0).abs() < 1e-5), "{r:?}");
    let r = value_first(&mut rosenbrock, &[-1.2, 1.0], &[(-2.0, 0.5), (-2.0, 2.0)]);
    assert_eq!(r.x[0], 0.5);
    assert!((r.x[1] - 0.25).abs() < 1e-8, "{r:?}");
    let r = value_first(&mut beale, &[1.0, 1.0], &[(-4.5, 4.5); 2]);
    assert!(
        (r.x[0] - 3.0).abs() < 1e-6 && (r.x[1] - 0.5).abs() < 1e-6,
        "{r:?}"
    );
}

#[test]
fn eager_search_computes_every_gradient() {
    let r = minimize_bounded(&mut rosenbrock, &[-1.2, 1.0], &[FREE; 2], &tight()).unwrap();
    assert_eq!(r.grad_evals, r.evals);
}

/// A deterministic pseudo-random number in `[−1, 1)` from the bits of `x` (no state, so the
/// objective below is a function of `x` alone).
fn rounding_noise(x: &[f64], salt: u64) -> f64 {
    let mut h = 0x9e37_79b9_7f4a_7c15u64 ^ salt;
    for v in x {
        h ^= v.to_bits();
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
    }
    (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// At the limit of precision (ML-II's log-likelihood with the noise on its lower bound: value
/// rounding noise ~1e-9 relative, and a gradient whose rounding error no longer shrinks), the
/// line search can neither meet the curvature condition nor, past some point, find a
/// decrease: the run must stop, at the floor, within one line-search budget (plus a few
/// trials) of reaching it (before the xtol rule and SciPy's budget of 20 it took 35). Here: `1000 + Σ aᵢ(xᵢ − 1)²` in 8-D plus value
/// noise of amplitude 1e-6, with the gradient of the quadratic plus a constant error of 1e-2
/// per coordinate.
#[test]
fn noisy_objective_stops_soon_at_the_noise_floor() {
    let scales = [1.0, 3.0, 10.0, 0.5, 30.0, 2.0, 100.0, 7.0];
    let mut values = Vec::new();
    let mut f = |x: &[f64], g: Option<&mut [f64]>| -> f64 {
        let smooth: f64 = x
            .iter()
            .zip(&scales)
            .map(|(v, a)| a * (v - 1.0).powi(2))
            .sum();
        let value = 1000.0 + smooth + 1e-6 * rounding_noise(x, 1);
        if let Some(g) = g {
            for (i, gi) in g.iter_mut().enumerate() {
                *gi = 2.0 * scales[i] * (x[i] - 1.0) + 1e-2;
            }
        }
        values.push(value);
        value
    };
    let x0 = vec![-2.0; 8];
    let bounds = vec![(-5.0, 5.0); 8];
    let r = minimize_bounded_value_first(&mut f, &x0, &bounds, &LbfgsbOptions::default())
        .expect("finite start");
    assert!(r.f < 1000.0 + 1e-3, "{r:?}");
    let first_near = values
        .iter()
        .position(|&v| v < 1000.0 + 1e-3)
        .expect("reaches the noise floor");
    assert!(
        values.len() <= first_near + MAX_LINE_SEARCH + 5,
        "{} evaluations after reaching the noise floor at evaluation {first_near}",
        values.len() - first_near
    );
}
