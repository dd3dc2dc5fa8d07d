//! Slice sampling (Neal 2003, "Slice sampling", Ann. Statist. 31(3)): univariate updates with
//! stepping-out and shrinkage, applied to one coordinate after another.
//!
//! This is the sampler behind the "H-slice" hyperparameter regime (thesis ch. 6 §1.4, after
//! PES), whose protocol lives in [`crate::fit`] and is re-exported here as
//! [`sample_hyperparameters`] / [`HyperPrior`].
//!
//! One coordinate update from `x` (Neal 2003, Figs. 3 and 5):
//! 1. draw the slice level `log u = log p(x) − E`, `E ~ Exp(1)`;
//! 2. place an interval of width `w` at random around `x_j` and step it out by `w` on each side
//!    (at most [`MAX_STEP_OUT`] steps in total, split at random between the sides as Neal's
//!    `J`, `K`) while its end is still inside the slice; clip it to the box (the density is zero
//!    outside, so clipping to a fixed set keeps the update reversible);
//! 3. draw uniformly in the interval, shrinking it towards `x_j` after each rejection, until a
//!    point inside the slice is found.
//!
//! A NaN log-density counts as `−∞` (outside the support).

use crate::error::{GpError, Result};
use rand::Rng;
use rand_distr::{Distribution, Exp1};

pub use crate::fit::{sample_hyperparameters, HyperPrior};

/// Neal's `m`: the stepped-out interval is at most this many widths long.
pub const MAX_STEP_OUT: usize = 100;

/// Shrinkage proposals per coordinate before the interval is treated as collapsed onto the
/// current point (which then stays; this only happens when the density is degenerate).
const MAX_SHRINK: usize = 200;

/// Draws `n_keep` states of a coordinate-wise slice-sampling chain on `log_density`.
///
/// The chain starts at `x0` (inside `bounds`, with a finite log-density) and performs
/// `burn_in + n_keep · thin` sweeps (one sweep updates every coordinate once, in order). The
/// states after sweeps `burn_in + thin`, `burn_in + 2·thin`, … are returned, so `burn_in = 150,
/// thin = 3, n_keep = 10` gives the ch. 6 §1.4 schedule of 180 states, the first 150 dropped,
/// every 3rd kept. `widths[j]` is the initial interval width of coordinate `j`; bounds may be
/// infinite. `log_density` may be unnormalised.
///
/// Errors: [`GpError::DimensionMismatch`] / [`GpError::InvalidArgument`] for inconsistent
/// lengths, a non-positive width, `thin = 0`, malformed bounds or `x0` outside them;
/// [`GpError::Numerical`] when the log-density at `x0` is not finite or `+∞` is hit.
#[allow(clippy::too_many_arguments)]
pub fn slice_sample<R: Rng + ?Sized>(
    log_density: &mut dyn FnMut(&[f64]) -> f64,
    x0: &[f64],
    bounds: &[(f64, f64)],
    widths: &[f64],
    n_keep: usize,
    burn_in: usize,
    thin: usize,
    rng: &mut R,
) -> Result<Vec<Vec<f64>>> {
    let d = x0.len();
    for (what, len) in [
        ("slice_sample bounds", bounds.len()),
        ("slice_sample widths", widths.len()),
    ] {
        if len != d {
            return Err(GpError::DimensionMismatch {
                what,
                expected: d,
                got: len,
            });
        }
    }
    if thin == 0 {
        return Err(GpError::InvalidArgument {
            what: "slice_sample thin",
            reason: "must be at least 1".into(),
        });
    }
    for j in 0..d {
        let (lo, hi) = bounds[j];
        if lo.is_nan() || hi.is_nan() || lo >= hi {
            return Err(GpError::InvalidArgument {
                what: "slice_sample bounds",
                reason: format!("bound {j} is ({lo}, {hi}); need lo < hi"),
            });
        }
        if !(widths[j].is_finite() && widths[j] > 0.0) {
            return Err(GpError::InvalidArgument {
                what: "slice_sample widths",
                reason: format!("width {j} is {}; must be positive and finite", widths[j]),
            });
        }
        if !(x0[j].is_finite() && x0[j] >= lo && x0[j] <= hi) {
            return Err(GpError::InvalidArgument {
                what: "slice_sample x0",
                reason: format!("x0[{j}] = {} is not inside its bounds ({lo}, {hi})", x0[j]),
            });
        }
    }
    let mut x = x0.to_vec();
    let mut lp = log_density(&x);
    if !lp.is_finite() {
        return Err(GpError::Numerical {
            what: "slice_sample",
            reason: format!("log-density {lp} at the start point {x:?} is not finite"),
        });
    }
    let mut kept = Vec::with_capacity(n_keep);
    let total = burn_in + n_keep * thin;
    for sweep in 1..=total {
        for j in 0..d {
            lp = update_coordinate(log_density, &mut x, lp, j, bounds[j], widths[j], rng)?;
        }
        if sweep > burn_in && (sweep - burn_in) % thin == 0 {
            kept.push(x.clone());
        }
    }
    Ok(kept)
}

/// One stepping-out + shrinkage update of coordinate `j` (Neal 2003, Figs. 3 and 5). `lp` is
/// the log-density at `x`; returns the log-density at the new `x`.
fn update_coordinate<R: Rng + ?Sized>(
    log_density: &mut dyn FnMut(&[f64]) -> f64,
    x: &mut [f64],
    lp: f64,
    j: usize,
    (lo, hi): (f64, f64),
    w: f64,
    rng: &mut R,
) -> Result<f64> {
    let x_j = x[j];
    let e: f64 = Exp1.sample(rng);
    let level = lp - e;
    let mut eval_at = |x: &mut [f64], v: f64| -> Result<f64> {
        x[j] = v;
        let l = log_density(x);
        if l == f64::INFINITY {
            return Err(GpError::Numerical {
                what: "slice_sample",
                reason: format!("log-density is +inf at {x:?}"),
            });
        }
        Ok(if l.is_nan() { f64::NEG_INFINITY } else { l })
    };

    // Stepping out with Neal's J/K split of the step budget.
    let mut left = x_j - w * rng.random::<f64>();
    let mut right = left + w;
    let mut steps_left = (MAX_STEP_OUT as f64 * rng.random::<f64>()).floor() as usize;
    let mut steps_right = (MAX_STEP_OUT - 1).saturating_sub(steps_left);
    while steps_left > 0 && left > lo && eval_at(x, left)? > level {
        left -= w;
        steps_left -= 1;
    }
    while steps_right > 0 && right < hi && eval_at(x, right)? > level {
        right += w;
        steps_right -= 1;
    }
    left = left.max(lo);
    right = right.min(hi);

    // Shrinkage towards x_j.
    for _ in 0..MAX_SHRINK {
        let cand = left + (right - left) * rng.random::<f64>();
        let l = eval_at(x, cand)?;
        if l > level {
            return Ok(l);
        }
        if cand < x_j {
            left = cand;
        } else {
            right = cand;
        }
        if right - left <= 1e-14 * (1.0 + x_j.abs()) {
            break;
        }
    }
    tracing::debug!(
        coordinate = j,
        "slice_sample: interval collapsed, state kept"
    );
    x[j] = x_j;
    Ok(lp)
}

#[cfg(test)]
mod tests;
