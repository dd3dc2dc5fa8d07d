//! Bounded quasi-Newton minimisation: a projected L-BFGS ("L-BFGS-B light") and a seeded
//! multi-start wrapper.
//!
//! Used by ML-II (thesis ch. 6 §1.4 "H-once", ch. 3 §3.1 "refit after every evaluation") and by
//! the acquisition optimiser (ch. 6 §6.2: one box-constrained local run with memory 10 and at
//! most 100 evaluations).
//!
//! The method, per iteration:
//! 1. the *active set* holds the variables that sit on a bound with the gradient pushing them
//!    outwards (and variables whose bounds coincide); the others are *free*;
//! 2. the L-BFGS two-loop recursion, restricted to the free variables, gives the direction
//!    (curvature pairs whose restricted `sᵀy` is not positive are skipped, so the implied inverse
//!    Hessian stays positive definite); components that would push a variable already on a
//!    bound further out are zeroed, and if the result is not a descent direction the projected
//!    steepest-descent direction is used instead;
//! 3. a backtracking line search along the projection arc `x(α) = P(x + α d)` accepts the first
//!    `α` with `f(x(α)) ≤ f(x) + c₁ ∇f(x)ᵀ(x(α) − x)`. A trial point where the value or the
//!    gradient is NaN or infinite counts as `+∞`: the step is shortened, never returned.
//!
//! Stopping tests (those of L-BFGS-B): the projected gradient `‖P(x − ∇f) − x‖_∞ ≤ pgtol`, or
//! the relative reduction `(f_k − f_{k+1}) / max(|f_k|, |f_{k+1}|, 1) ≤ ftol`.

use crate::error::{GpError, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Settings of [`minimize_bounded`].
#[derive(Debug, Clone, PartialEq)]
pub struct LbfgsbOptions {
    /// Number of curvature pairs `(s, y)` kept (L-BFGS memory). Must be ≥ 1.
    pub memory: usize,
    /// Maximum number of accepted iterations.
    pub max_iters: usize,
    /// Maximum number of objective evaluations, the start point and line-search trials
    /// included (ch. 6 §6.2 asks for ≤ 100 in the acquisition optimiser).
    pub max_evals: usize,
    /// Stop when the projected gradient's largest entry is at most this.
    pub pgtol: f64,
    /// Stop when the relative reduction of `f` in one iteration is at most this.
    pub ftol: f64,
}

impl Default for LbfgsbOptions {
    /// Memory 10, 200 iterations, 1000 evaluations, `pgtol = 1e-5`, `ftol = 2.2e-9` (the
    /// defaults of SciPy's L-BFGS-B: `factr = 1e7` times machine epsilon).
    fn default() -> Self {
        Self {
            memory: 10,
            max_iters: 200,
            max_evals: 1000,
            pgtol: 1e-5,
            ftol: 1e7 * f64::EPSILON,
        }
    }
}

/// What [`minimize_bounded`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct OptResult {
    /// The best point (always inside the box, always with a finite value).
    pub x: Vec<f64>,
    /// The objective at `x`.
    pub f: f64,
    /// Accepted iterations.
    pub iters: usize,
    /// Objective evaluations (start point included).
    pub evals: usize,
    /// `true` when the `pgtol` or `ftol` test stopped the run; `false` when it ran out of
    /// iterations or evaluations, or when no decrease could be found along the steepest
    /// descent direction (typically the limit of floating-point precision).
    pub converged: bool,
}

/// Armijo sufficient-decrease constant.
const ARMIJO_C1: f64 = 1e-4;
/// Line-search trials per iteration before giving up on the direction.
const MAX_LINE_SEARCH: usize = 40;

/// Checks `bounds` against `n` variables: right length, no NaN, `lo ≤ hi`.
fn validate_bounds(bounds: &[(f64, f64)], n: usize) -> Result<()> {
    if bounds.len() != n {
        return Err(GpError::DimensionMismatch {
            what: "bounds",
            expected: n,
            got: bounds.len(),
        });
    }
    for (i, &(lo, hi)) in bounds.iter().enumerate() {
        if lo.is_nan() || hi.is_nan() || lo > hi || lo == f64::INFINITY || hi == f64::NEG_INFINITY {
            return Err(GpError::InvalidArgument {
                what: "bounds",
                reason: format!("bound {i} is ({lo}, {hi}); need lo ≤ hi, no NaN"),
            });
        }
    }
    Ok(())
}

fn validate_options(opts: &LbfgsbOptions) -> Result<()> {
    if opts.memory == 0 {
        return Err(GpError::InvalidArgument {
            what: "LbfgsbOptions::memory",
            reason: "must be at least 1".into(),
        });
    }
    if opts.max_evals == 0 {
        return Err(GpError::InvalidArgument {
            what: "LbfgsbOptions::max_evals",
            reason: "must be at least 1".into(),
        });
    }
    for (what, v) in [
        ("LbfgsbOptions::pgtol", opts.pgtol),
        ("LbfgsbOptions::ftol", opts.ftol),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(GpError::InvalidArgument {
                what,
                reason: format!("{v} must be finite and non-negative"),
            });
        }
    }
    Ok(())
}

#[inline]
fn project(v: f64, (lo, hi): (f64, f64)) -> f64 {
    v.max(lo).min(hi)
}

/// The largest entry of the projected gradient `|P(x − g) − x|`.
fn projected_grad_norm(x: &[f64], g: &[f64], bounds: &[(f64, f64)]) -> f64 {
    x.iter()
        .zip(g)
        .zip(bounds)
        .map(|((&xi, &gi), &b)| (project(xi - gi, b) - xi).abs())
        .fold(0.0, f64::max)
}

/// The L-BFGS curvature pairs in a ring buffer, preallocated once.
struct Memory {
    s: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    /// Number of stored pairs.
    len: usize,
    /// Slot the next pair goes into.
    next: usize,
    /// Per-pair scratch for the two-loop recursion.
    rho: Vec<f64>,
    alpha: Vec<f64>,
}

impl Memory {
    fn new(m: usize, n: usize) -> Self {
        Self {
            s: vec![vec![0.0; n]; m],
            y: vec![vec![0.0; n]; m],
            len: 0,
            next: 0,
            rho: vec![0.0; m],
            alpha: vec![0.0; m],
        }
    }

    fn clear(&mut self) {
        self.len = 0;
        self.next = 0;
    }

    /// Stores `s = x_new − x`, `y = g_new − g` if `sᵀy > ε yᵀy` (else the pair is skipped).
    fn push(&mut self, x_new: &[f64], x: &[f64], g_new: &[f64], g: &[f64]) {
        let m = self.s.len();
        let (s, y) = (&mut self.s[self.next], &mut self.y[self.next]);
        let (mut sy, mut yy) = (0.0, 0.0);
        for i in 0..x.len() {
            s[i] = x_new[i] - x[i];
            y[i] = g_new[i] - g[i];
            sy += s[i] * y[i];
            yy += y[i] * y[i];
        }
        if sy > f64::EPSILON * yy && sy.is_finite() && yy > 0.0 {
            self.next = (self.next + 1) % m;
            self.len = (self.len + 1).min(m);
        }
    }

    /// Two-loop recursion on the free variables: writes `d = −H_F g_F` (zero on fixed
    /// variables). Returns `false` when no stored pair has positive restricted curvature (the
    /// caller then treats this as a fresh start).
    fn direction(&mut self, g: &[f64], free: &[bool], d: &mut [f64]) -> bool {
        let m = self.s.len();
        let n = g.len();
        for i in 0..n {
            d[i] = if free[i] { g[i] } else { 0.0 };
        }
        let dot_free = |a: &[f64], b: &[f64]| -> f64 {
            (0..n).filter(|&i| free[i]).map(|i| a[i] * b[i]).sum()
        };
        let mut gamma = None;
        // Newest to oldest.
        for k in 0..self.len {
            let slot = (self.next + m - 1 - k) % m;
            let (s, y) = (&self.s[slot], &self.y[slot]);
            let sy = dot_free(s, y);
            let yy = dot_free(y, y);
            if !(sy > f64::EPSILON * yy && yy > 0.0) {
                self.rho[slot] = 0.0;
                continue;
            }
            if gamma.is_none() {
                gamma = Some(sy / yy);
            }
            self.rho[slot] = 1.0 / sy;
            let a = self.rho[slot] * dot_free(s, d);
            self.alpha[slot] = a;
            for i in 0..n {
                if free[i] {
                    d[i] -= a * y[i];
                }
            }
        }
        let Some(gamma) = gamma else {
            for v in d.iter_mut() {
                *v = -*v;
            }
            return false;
        };
        for v in d.iter_mut() {
            *v *= gamma;
        }
        // Oldest to newest.
        for k in (0..self.len).rev() {
            let slot = (self.next + m - 1 - k) % m;
            if self.rho[slot] == 0.0 {
                continue;
            }
            let (s, y) = (&self.s[slot], &self.y[slot]);
            let b = self.rho[slot] * dot_free(y, d);
            let c = self.alpha[slot] - b;
            for i in 0..n {
                if free[i] {
                    d[i] += c * s[i];
                }
            }
        }
        for v in d.iter_mut() {
            *v = -*v;
        }
        true
    }
}

/// Minimises `f` over the box `bounds` from `x0` with projected L-BFGS (see the module docs).
///
/// `f(x, grad)` returns the value and writes the gradient into `grad`. A non-finite value or
/// gradient marks a point as infeasible (`+∞`); the line search backs away from it. Infinite
/// bounds are allowed (`(f64::NEG_INFINITY, f64::INFINITY)` = unconstrained); `x0` is projected
/// into the box first.
///
/// Errors: [`GpError::DimensionMismatch`] / [`GpError::InvalidArgument`] for malformed
/// bounds, options or a non-finite `x0`; [`GpError::Numerical`] when the objective is not
/// finite at the (projected) start point.
pub fn minimize_bounded(
    f: &mut dyn FnMut(&[f64], &mut [f64]) -> f64,
    x0: &[f64],
    bounds: &[(f64, f64)],
    opts: &LbfgsbOptions,
) -> Result<OptResult> {
    let n = x0.len();
    validate_bounds(bounds, n)?;
    validate_options(opts)?;
    if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
        return Err(GpError::NonFinite {
            what: "x0",
            row: i,
            col: 0,
            value: x0[i],
        });
    }
    let mut x: Vec<f64> = x0
        .iter()
        .zip(bounds)
        .map(|(&v, &b)| project(v, b))
        .collect();
    let mut g = vec![0.0; n];
    let mut fx = f(&x, &mut g);
    let mut evals = 1;
    if !fx.is_finite() || g.iter().any(|v| !v.is_finite()) {
        return Err(GpError::Numerical {
            what: "minimize_bounded",
            reason: format!(
                "objective value {fx} or its gradient is not finite at the start point {x:?}"
            ),
        });
    }

    let mut mem = Memory::new(opts.memory, n);
    let mut free = vec![false; n];
    let mut d = vec![0.0; n];
    let mut x_trial = vec![0.0; n];
    let mut g_trial = vec![0.0; n];
    let mut iters = 0;
    let mut converged = false;

    'outer: loop {
        if projected_grad_norm(&x, &g, bounds) <= opts.pgtol {
            converged = true;
            break;
        }
        if iters >= opts.max_iters || evals >= opts.max_evals {
            break;
        }
        for i in 0..n {
            let (lo, hi) = bounds[i];
            free[i] = lo < hi && !(x[i] <= lo && g[i] > 0.0) && !(x[i] >= hi && g[i] < 0.0);
        }
        let mut have_curvature = mem.direction(&g, &free, &mut d);
        // Components that would push a variable on a bound further out cannot move it.
        let fix_outward = |d: &mut [f64]| {
            for i in 0..n {
                let (lo, hi) = bounds[i];
                if (x[i] <= lo && d[i] < 0.0) || (x[i] >= hi && d[i] > 0.0) {
                    d[i] = 0.0;
                }
            }
        };
        fix_outward(&mut d);
        let mut gd: f64 = g.iter().zip(&d).map(|(a, b)| a * b).sum();
        // (NaN counts as "not a descent direction".)
        if gd.is_nan() || gd >= 0.0 {
            for i in 0..n {
                d[i] = if free[i] { -g[i] } else { 0.0 };
            }
            fix_outward(&mut d);
            gd = g.iter().zip(&d).map(|(a, b)| a * b).sum();
            have_curvature = false;
            if gd >= 0.0 {
                // No free variable has a usable gradient: a KKT point to working precision.
                converged = true;
                break;
            }
        }

        // Without curvature information, start with a unit-length step (as L-BFGS-B does).
        let d_norm = d.iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut step = if have_curvature {
            1.0
        } else {
            (1.0 / d_norm).min(1.0)
        };
        let mut accepted = false;
        for _ in 0..MAX_LINE_SEARCH {
            if evals >= opts.max_evals {
                break 'outer;
            }
            let mut moved = false;
            let mut g_delta = 0.0;
            for i in 0..n {
                x_trial[i] = project(x[i] + step * d[i], bounds[i]);
                let delta = x_trial[i] - x[i];
                moved |= delta != 0.0;
                g_delta += g[i] * delta;
            }
            if !moved {
                break;
            }
            let f_trial = f(&x_trial, &mut g_trial);
            evals += 1;
            let finite = f_trial.is_finite() && g_trial.iter().all(|v| v.is_finite());
            if finite && g_delta < 0.0 && f_trial <= fx + ARMIJO_C1 * g_delta {
                mem.push(&x_trial, &x, &g_trial, &g);
                let reduction = fx - f_trial;
                let scale = fx.abs().max(f_trial.abs()).max(1.0);
                std::mem::swap(&mut x, &mut x_trial);
                std::mem::swap(&mut g, &mut g_trial);
                fx = f_trial;
                iters += 1;
                accepted = true;
                if reduction <= opts.ftol * scale {
                    converged = true;
                    break 'outer;
                }
                break;
            }
            // Next step: safeguarded quadratic interpolation of φ(α) when the trial was
            // finite and the path descends, otherwise a plain cut.
            step = if finite && g_delta < 0.0 {
                let slope = g_delta / step;
                let denom = 2.0 * (f_trial - fx - slope * step);
                let cand = -slope * step * step / denom;
                if cand.is_finite() && denom > 0.0 {
                    cand.clamp(0.1 * step, 0.5 * step)
                } else {
                    0.5 * step
                }
            } else {
                0.25 * step
            };
        }
        if !accepted {
            if mem.len > 0 {
                // The quasi-Newton model misled the search: forget it and retry with
                // steepest descent from the same point.
                mem.clear();
                continue;
            }
            break;
        }
    }
    Ok(OptResult {
        x,
        f: fx,
        iters,
        evals,
        converged,
    })
}

/// Runs [`minimize_bounded`] from every point in `starts` and from `n_random` points drawn
/// uniformly in the box by a `ChaCha8Rng` seeded with `seed`, and returns the best result.
///
/// Starts whose objective is not finite ([`GpError::Numerical`]) are skipped with a
/// `tracing::debug` message; if every start fails the last such error is returned. Malformed
/// inputs fail at once. Random starts need finite bounds. The random points are drawn before any
/// run, so the result does not depend on which starts fail.
pub fn multistart(
    f: &mut dyn FnMut(&[f64], &mut [f64]) -> f64,
    starts: &[Vec<f64>],
    n_random: usize,
    bounds: &[(f64, f64)],
    opts: &LbfgsbOptions,
    seed: u64,
) -> Result<OptResult> {
    let n = bounds.len();
    validate_bounds(bounds, n)?;
    validate_options(opts)?;
    if starts.is_empty() && n_random == 0 {
        return Err(GpError::InvalidArgument {
            what: "multistart",
            reason: "no start points: give starts or n_random > 0".into(),
        });
    }
    for s in starts {
        if s.len() != n {
            return Err(GpError::DimensionMismatch {
                what: "multistart start point",
                expected: n,
                got: s.len(),
            });
        }
    }
    let mut all: Vec<Vec<f64>> = starts.to_vec();
    all.extend(random_starts(bounds, n_random, seed)?);
    best_of(all.iter().map(|x0| minimize_bounded(f, x0, bounds, opts)))
}

/// `n` points drawn uniformly in the box `bounds` by a `ChaCha8Rng` seeded with `seed` (the
/// random starts of [`multistart`]). Needs finite bounds when `n > 0`.
pub fn random_starts(bounds: &[(f64, f64)], n: usize, seed: u64) -> Result<Vec<Vec<f64>>> {
    if n > 0 {
        if let Some(i) = bounds
            .iter()
            .position(|(lo, hi)| !lo.is_finite() || !hi.is_finite())
        {
            return Err(GpError::InvalidArgument {
                what: "multistart bounds",
                reason: format!(
                    "random starts need finite bounds; bound {i} is {:?}",
                    bounds[i]
                ),
            });
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok((0..n)
        .map(|_| {
            bounds
                .iter()
                .map(|&(lo, hi)| lo + (hi - lo) * rng.random::<f64>())
                .collect()
        })
        .collect())
}

/// The lowest-value result among local runs given in start order (ties go to the earlier
/// start). Runs that failed with [`GpError::Numerical`] are skipped with a `tracing::debug`
/// message; any other error is returned at once; if every run failed, the last error is.
pub fn best_of(runs: impl IntoIterator<Item = Result<OptResult>>) -> Result<OptResult> {
    let mut best: Option<OptResult> = None;
    let mut last_err = None;
    for (k, run) in runs.into_iter().enumerate() {
        match run {
            Ok(r) => {
                if best.as_ref().is_none_or(|b| r.f < b.f) {
                    best = Some(r);
                }
            }
            Err(e @ GpError::Numerical { .. }) => {
                tracing::debug!(start = k, error = %e, "multistart: start skipped");
                last_err = Some(e);
            }
            Err(e) => return Err(e),
        }
    }
    best.ok_or_else(|| {
        last_err.unwrap_or(GpError::Numerical {
            what: "multistart",
            reason: "no start was run".into(),
        })
    })
}

#[cfg(test)]
mod tests;
