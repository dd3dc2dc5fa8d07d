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
//! 3. a line search along the projection arc `x(α) = P(x + α d)` for the strong Wolfe
//!    conditions (`c₁ = 1e-4`, `c₂ = 0.9`; Nocedal & Wright Algorithms 3.5–3.6, bracketing and
//!    zoom with safeguarded cubic interpolation): sufficient decrease
//!    `f(x(α)) ≤ f(x) + c₁ ∇f(x)ᵀ(x(α) − x)` and `|φ'(α)| ≤ c₂ |φ'(0)|`, where `φ'` is the slope
//!    along the arc (variables already on a bound at `α` do not count). Steps first try
//!    `α = 1` (a unit-length step while there is no curvature information, and then no
//!    extrapolation beyond it, as L-BFGS-B does in its first iteration). At most 20 trials
//!    per search (SciPy's `maxls`); once a sufficient-decrease point is in hand the zoom also
//!    stops when the bracket is within 10 % of the step (`dcsrch`'s `xtol = 0.1`). If the
//!    trials run out, the lowest sufficient-decrease point found is taken. A trial point where
//!    the value or the gradient is NaN or infinite counts as `+∞`: the step is shortened, never
//!    returned. The new curvature pair is stored only if `sᵀy > ε ‖y‖²`.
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
    /// Of those, evaluations that also computed the gradient (equal to `evals` for
    /// [`minimize_bounded`]; fewer for [`minimize_bounded_value_first`]).
    pub grad_evals: usize,
    /// `true` when the `pgtol` or `ftol` test stopped the run; `false` when it ran out of
    /// iterations or evaluations, or when no decrease could be found along the steepest
    /// descent direction (typically the limit of floating-point precision).
    pub converged: bool,
}

/// Sufficient-decrease (Armijo) constant `c₁` of the strong Wolfe conditions.
const WOLFE_C1: f64 = 1e-4;
/// Curvature constant `c₂` of the strong Wolfe conditions (the usual quasi-Newton choice).
const WOLFE_C2: f64 = 0.9;
/// Line-search trials per iteration before giving up on the direction (L-BFGS-B's `maxls`
/// default in SciPy).
const MAX_LINE_SEARCH: usize = 20;
/// Once a trial with sufficient decrease is in hand, the zoom stops when the bracket is this
/// narrow relative to the step (L-BFGS-B's line search, Moré–Thuente `dcsrch` with
/// `xtol = 0.1`, accepts its best step there): at the limit of precision, where the
/// objective's rounding noise hides the curvature condition, zooming on would only spend
/// evaluations.
const ZOOM_XTOL: f64 = 0.1;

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

/// An objective that computes its gradient only on request, as
/// [`minimize_bounded_value_first`] calls it: `f(x, None)` is the value alone, `f(x,
/// Some(grad))` the value with the gradient written into `grad`.
pub type ValueFirstObjective<'a> = dyn FnMut(&[f64], Option<&mut [f64]>) -> f64 + 'a;

/// Objective evaluations so far: all of them, and those that computed the gradient.
#[derive(Debug, Default, Clone, Copy)]
struct EvalCounts {
    values: usize,
    grads: usize,
}

/// The current point of a line search and its search direction.
struct Ray<'a> {
    x: &'a [f64],
    /// `f(x)`.
    f: f64,
    /// `∇f(x)`.
    g: &'a [f64],
    d: &'a [f64],
    /// `∇f(x)ᵀd < 0`.
    slope: f64,
    bounds: &'a [(f64, f64)],
}

/// One line-search trial `φ(α) = f(P(x + α d))` and its one-sided slope `φ'(α)`; `f = +∞`
/// (and `slope = NaN`) where the objective was not finite.
#[derive(Debug, Clone, Copy)]
struct Trial {
    step: f64,
    f: f64,
    slope: f64,
}

/// Preallocated points of the line search: the latest trial and the best accepted one.
struct LineSearchBuffers {
    x_t: Vec<f64>,
    g_t: Vec<f64>,
    x_lo: Vec<f64>,
    g_lo: Vec<f64>,
}

impl LineSearchBuffers {
    fn new(n: usize) -> Self {
        Self {
            x_t: vec![0.0; n],
            g_t: vec![0.0; n],
            x_lo: vec![0.0; n],
            g_lo: vec![0.0; n],
        }
    }
}

/// Minimiser of the cubic through `(a, fa, da)` and `(b, fb, db)` (Nocedal & Wright eq. 3.59),
/// `None` when it has none.
fn cubic_min(a: Trial, b: Trial) -> Option<f64> {
    let d1 = a.slope + b.slope - 3.0 * (a.f - b.f) / (a.step - b.step);
    let disc = d1 * d1 - a.slope * b.slope;
    if disc.is_nan() || disc < 0.0 {
        return None;
    }
    let d2 = (b.step - a.step).signum() * disc.sqrt();
    let c = b.step - (b.step - a.step) * (b.slope + d2 - d1) / (b.slope - a.slope + 2.0 * d2);
    c.is_finite().then_some(c)
}

/// Minimiser of the quadratic through `(a, fa, da)` and `(b, fb)`, `None` if it is concave.
fn quadratic_min(a: Trial, b: Trial) -> Option<f64> {
    let w = b.step - a.step;
    let curv = b.f - a.f - a.slope * w;
    let c = a.step - a.slope * w * w / (2.0 * curv);
    (curv > 0.0 && c.is_finite()).then_some(c)
}

/// Next zoom trial between `lo` (lowest sufficient-decrease point) and `hi`: the cubic (or,
/// without a usable slope at `hi`, quadratic) interpolant's minimiser, kept at least 10 % of the
/// interval away from both ends; a quarter of the way from `lo` when `hi` was not finite.
fn zoom_step(lo: Trial, hi: Trial) -> f64 {
    let w = hi.step - lo.step;
    if !hi.f.is_finite() {
        return lo.step + 0.25 * w;
    }
    let cand = if hi.slope.is_finite() {
        cubic_min(lo, hi).or_else(|| quadratic_min(lo, hi))
    } else {
        quadratic_min(lo, hi)
    };
    let (l, u) = {
        let (p, q) = (lo.step + 0.1 * w, lo.step + 0.9 * w);
        (p.min(q), p.max(q))
    };
    match cand {
        Some(c) => c.clamp(l, u),
        None => lo.step + 0.5 * w,
    }
}

/// Line search for the strong Wolfe conditions along the projection arc `x(α) = P(x + α d)`
/// (Nocedal & Wright Algorithms 3.5–3.6: bracketing by safeguarded cubic extrapolation, then
/// zoom by safeguarded cubic interpolation), with `c₁ = 1e-4`, `c₂ = 0.9`:
///
/// - sufficient decrease `f(x(α)) ≤ f(x) + c₁ ∇f(x)ᵀ(x(α) − x)` (the projected Armijo test,
///   `= c₁ α ∇f(x)ᵀd` before the first variable reaches its bound);
/// - curvature `|φ'(α)| ≤ c₂ |φ'(0)|`, where `φ'(α) = Σ ∇f(x(α))ᵢ dᵢ` over the variables not
///   (yet) on a bound at `α`.
///
/// Trial steps stop at the step where every moving variable sits on a bound (the arc is
/// constant beyond it). A non-finite trial counts as `+∞` and shrinks the bracket. When the
/// trial budget runs out, the lowest point with sufficient decrease found so far is taken.
/// Returns its value (point and gradient in `ls.x_lo`, `ls.g_lo`), or `None` when no trial
/// gave sufficient decrease.
///
/// With `value_first`, a trial asks `f` for its value alone and for the gradient only when the
/// trial can be accepted (sufficient decrease, and below the best trial so far): a rejected
/// trial then carries no slope, and the zoom interpolates it quadratically.
#[allow(clippy::too_many_arguments)]
fn wolfe_search(
    f: &mut ValueFirstObjective<'_>,
    r: Ray<'_>,
    step0: f64,
    extrapolate: bool,
    max_evals: usize,
    ls: &mut LineSearchBuffers,
    counts: &mut EvalCounts,
    value_first: bool,
) -> Option<f64> {
    let n = r.x.len();
    // Beyond `step_cap` every moving variable is on a bound.
    let step_cap = (0..n)
        .filter(|&i| r.d[i] != 0.0)
        .map(|i| {
            let (lo, hi) = r.bounds[i];
            if r.d[i] > 0.0 {
                (hi - r.x[i]) / r.d[i]
            } else {
                (lo - r.x[i]) / r.d[i]
            }
        })
        .fold(0.0, f64::max);
    let budget = max_evals.min(MAX_LINE_SEARCH);
    let mut used = 0;
    // Evaluates φ at `step` into `ls.x_t`/`ls.g_t`; `None` when the point does not move.
    // `lo_f` is the value of the best accepted trial so far (`+∞` before the first one): a
    // value-first trial above it cannot be accepted and needs no gradient.
    let mut eval = |step: f64, lo_f: f64, ls: &mut LineSearchBuffers| -> Option<(Trial, bool)> {
        let mut moved = false;
        let mut g_delta = 0.0;
        for i in 0..n {
            let (lo, hi) = r.bounds[i];
            let v = r.x[i] + step * r.d[i];
            ls.x_t[i] = project(v, (lo, hi));
            let delta = ls.x_t[i] - r.x[i];
            moved |= delta != 0.0;
            g_delta += r.g[i] * delta;
        }
        if !moved {
            return None;
        }
        counts.values += 1;
        let (ft, with_grad) = if value_first {
            let ft = f(&ls.x_t, None);
            let acceptable = ft.is_finite() && g_delta < 0.0 && ft <= r.f + WOLFE_C1 * g_delta;
            if acceptable && ft < lo_f {
                counts.grads += 1;
                (f(&ls.x_t, Some(&mut ls.g_t)), true)
            } else {
                (ft, false)
            }
        } else {
            counts.grads += 1;
            (f(&ls.x_t, Some(&mut ls.g_t)), true)
        };
        if !with_grad {
            // Rejected whatever its slope: keep its value (or +∞), no slope.
            let t = Trial {
                step,
                f: if ft.is_finite() { ft } else { f64::INFINITY },
                slope: f64::NAN,
            };
            return Some((t, false));
        }
        let finite = ft.is_finite() && ls.g_t.iter().all(|v| v.is_finite());
        let t = if finite {
            let slope = (0..n)
                .filter(|&i| {
                    let v = r.x[i] + step * r.d[i];
                    v > r.bounds[i].0 && v < r.bounds[i].1
                })
                .map(|i| ls.g_t[i] * r.d[i])
                .sum();
            Trial { step, f: ft, slope }
        } else {
            Trial {
                step,
                f: f64::INFINITY,
                slope: f64::NAN,
            }
        };
        let sufficient = finite && g_delta < 0.0 && ft <= r.f + WOLFE_C1 * g_delta;
        Some((t, sufficient))
    };
    let curvature_ok = |t: &Trial| t.slope.abs() <= WOLFE_C2 * r.slope.abs();

    // `lo`: the lowest trial with sufficient decrease so far (step 0 = the current point). A
    // trial is compared with the current point by the sufficient-decrease test alone, so at
    // the limit of precision (`f` unchanged, `c₁ ∇fᵀs` below rounding) the step is still taken
    // and the `ftol` test can end the run.
    let mut lo = Trial {
        step: 0.0,
        f: r.f,
        slope: r.slope,
    };
    let step_cap = if extrapolate { step_cap } else { step0 };
    let mut step = step0.min(step_cap);
    // Bracketing phase.
    let mut hi = loop {
        if used >= budget {
            break None;
        }
        let lo_f = if lo.step > 0.0 { lo.f } else { f64::INFINITY };
        let Some((t, sufficient)) = eval(step, lo_f, ls) else {
            break None;
        };
        used += 1;
        if !sufficient || (lo.step > 0.0 && t.f >= lo.f) {
            break Some(t);
        }
        std::mem::swap(&mut ls.x_t, &mut ls.x_lo);
        std::mem::swap(&mut ls.g_t, &mut ls.g_lo);
        let prev = std::mem::replace(&mut lo, t);
        if curvature_ok(&t) || step >= step_cap {
            return Some(t.f);
        }
        if t.slope >= 0.0 {
            break Some(prev);
        }
        // Extrapolate: the cubic's minimiser, kept within [1.1, 4] times the last increment.
        let w = t.step - prev.step;
        let (l, u) = (t.step + 1.1 * w, t.step + 4.0 * w);
        step = cubic_min(prev, t)
            .filter(|c| *c > t.step)
            .unwrap_or(u)
            .clamp(l, u)
            .min(step_cap);
    };
    // Zoom phase: `lo` and `hi` bracket a strong Wolfe point.
    while let Some(h) = hi {
        let xtol = if lo.step > 0.0 { ZOOM_XTOL } else { 1e-12 };
        if used >= budget || (h.step - lo.step).abs() <= xtol * h.step.abs().max(lo.step.abs()) {
            break;
        }
        let lo_f = if lo.step > 0.0 { lo.f } else { f64::INFINITY };
        let Some((t, sufficient)) = eval(zoom_step(lo, h), lo_f, ls) else {
            break;
        };
        used += 1;
        if !sufficient || (lo.step > 0.0 && t.f >= lo.f) {
            hi = Some(t);
            continue;
        }
        std::mem::swap(&mut ls.x_t, &mut ls.x_lo);
        std::mem::swap(&mut ls.g_t, &mut ls.g_lo);
        if curvature_ok(&t) {
            return Some(t.f);
        }
        if t.slope * (h.step - t.step) >= 0.0 {
            hi = Some(lo);
        }
        lo = t;
    }
    (lo.step > 0.0).then_some(lo.f)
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
    // Every call asks for the gradient, so the scratch buffer is never written.
    let mut scratch = vec![0.0; x0.len()];
    let mut both = |x: &[f64], g: Option<&mut [f64]>| f(x, g.unwrap_or(&mut scratch));
    minimize(&mut both, x0, bounds, opts, false)
}

/// [`minimize_bounded`] for an objective whose value is much cheaper than its gradient (ML-II:
/// a Cholesky factor for the value, `K⁻¹` and a contraction for the gradient): line-search
/// trials ask for the value alone, `f(x, None)`, and the gradient, `f(x, Some(grad))` (which
/// must return the same value), only at trials that can be accepted. Same method, stopping
/// tests and budgets (`max_evals` counts value evaluations); a rejected trial carries no
/// slope, so the zoom interpolates it quadratically rather than cubically and the iterates
/// can differ from [`minimize_bounded`]'s in the last digits.
///
/// Errors: as [`minimize_bounded`].
pub fn minimize_bounded_value_first(
    f: &mut ValueFirstObjective<'_>,
    x0: &[f64],
    bounds: &[(f64, f64)],
    opts: &LbfgsbOptions,
) -> Result<OptResult> {
    minimize(f, x0, bounds, opts, true)
}

/// The projected L-BFGS loop behind [`minimize_bounded`] and
/// [`minimize_bounded_value_first`].
fn minimize(
    f: &mut ValueFirstObjective<'_>,
    x0: &[f64],
    bounds: &[(f64, f64)],
    opts: &LbfgsbOptions,
    value_first: bool,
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
    let mut fx = f(&x, Some(&mut g));
    let mut counts = EvalCounts {
        values: 1,
        grads: 1,
    };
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
    let mut ls = LineSearchBuffers::new(n);
    let mut iters = 0;
    let mut converged = false;

    loop {
        if projected_grad_norm(&x, &g, bounds) <= opts.pgtol {
            converged = true;
            break;
        }
        if iters >= opts.max_iters || counts.values >= opts.max_evals {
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
        let step0 = if have_curvature {
            1.0
        } else {
            (1.0 / d_norm).min(1.0)
        };
        let Some(f_new) = wolfe_search(
            f,
            Ray {
                x: &x,
                f: fx,
                g: &g,
                d: &d,
                slope: gd,
                bounds,
            },
            step0,
            have_curvature,
            opts.max_evals - counts.values,
            &mut ls,
            &mut counts,
            value_first,
        ) else {
            if mem.len > 0 {
                // The quasi-Newton model misled the search: forget it and retry with
                // steepest descent from the same point.
                mem.clear();
                continue;
            }
            break;
        };
        mem.push(&ls.x_lo, &x, &ls.g_lo, &g);
        let reduction = fx - f_new;
        let scale = fx.abs().max(f_new.abs()).max(1.0);
        std::mem::swap(&mut x, &mut ls.x_lo);
        std::mem::swap(&mut g, &mut ls.g_lo);
        fx = f_new;
        iters += 1;
        if reduction <= opts.ftol * scale {
            converged = true;
            break;
        }
    }
    Ok(OptResult {
        x,
        f: fx,
        iters,
        evals: counts.values,
        grad_evals: counts.grads,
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
