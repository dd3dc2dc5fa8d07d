//! Exact maximisation of a smooth random function on `[0, 1]^k` for small `k`: a regular grid,
//! then bounded L-BFGS (gp-core) from the best discrete local maxima of the grid.
//!
//! This is what "exact maximiser over a fine grid" (spec ch. 6 §7, ch. 8 §5.1) means here: with
//! a grid spacing well below the lengthscale every local maximum's basin contains grid points,
//! so the global maximum is one of the refined discrete local maxima.

use super::SyntheticError;
use gp_core::optim::{minimize_bounded, LbfgsbOptions};

/// Settings of the grid-plus-refinement maximiser.
#[derive(Debug, Clone, PartialEq)]
pub struct MaxSearch {
    /// Grid points per dimension (`≥ 2`), spacing `1/(points_per_dim − 1)`.
    pub points_per_dim: usize,
    /// Number of discrete local maxima (best first) refined by L-BFGS (`≥ 1`).
    pub n_refine: usize,
}

/// Largest grid the maximiser builds (points in all).
const MAX_GRID_POINTS: usize = 1 << 24;

impl MaxSearch {
    /// Checks the settings for a `k`-dimensional grid.
    pub(crate) fn validate(&self, k: usize) -> Result<usize, SyntheticError> {
        if self.points_per_dim < 2 {
            return Err(SyntheticError::InvalidParameter {
                what: "MaxSearch::points_per_dim",
                value: self.points_per_dim.to_string(),
                reason: "must be at least 2",
            });
        }
        if self.n_refine == 0 {
            return Err(SyntheticError::InvalidParameter {
                what: "MaxSearch::n_refine",
                value: "0".into(),
                reason: "must be at least 1",
            });
        }
        let total = (0..k).try_fold(1usize, |acc, _| acc.checked_mul(self.points_per_dim));
        match total {
            Some(t) if t <= MAX_GRID_POINTS => Ok(t),
            _ => Err(SyntheticError::InvalidParameter {
                what: "MaxSearch::points_per_dim",
                value: format!("{} in {k} dimensions", self.points_per_dim),
                reason: "the grid would exceed 2^24 points",
            }),
        }
    }
}

/// Coordinate of grid index `j` of `n` on `[0, 1]`.
pub(crate) fn grid_coord(j: usize, n: usize) -> f64 {
    j as f64 / (n - 1) as f64
}

/// The point of flat grid index `flat` (last dimension fastest).
pub(crate) fn grid_point(flat: usize, n: usize, k: usize) -> Vec<f64> {
    let mut x = vec![0.0; k];
    let mut rest = flat;
    for j in (0..k).rev() {
        x[j] = grid_coord(rest % n, n);
        rest /= n;
    }
    x
}

/// Flat indices of the grid's discrete local maxima (no larger axis neighbour), best first, at
/// most `count` of them. `values` is the grid in flat order (last dimension fastest).
pub(crate) fn top_local_maxima(values: &[f64], n: usize, k: usize, count: usize) -> Vec<usize> {
    let mut strides = vec![1usize; k];
    for j in (0..k.saturating_sub(1)).rev() {
        strides[j] = strides[j + 1] * n;
    }
    let mut maxima: Vec<usize> = (0..values.len())
        .filter(|&flat| {
            let v = values[flat];
            strides.iter().all(|&s| {
                let coord = (flat / s) % n;
                (coord == 0 || values[flat - s] <= v) && (coord + 1 == n || values[flat + s] <= v)
            })
        })
        .collect();
    maxima.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
    maxima.truncate(count);
    maxima
}

/// Maximises `f` on `[0, 1]^k` from each start by bounded L-BFGS on `−f`; returns the best
/// point and value, never worse than the best start. `f_grad(x, grad)` returns `f(x)` and writes
/// `∇f(x)`.
pub(crate) fn refine_max(
    f_grad: &mut dyn FnMut(&[f64], &mut [f64]) -> f64,
    starts: &[(Vec<f64>, f64)],
) -> Result<(Vec<f64>, f64), SyntheticError> {
    let k = starts.first().map_or(0, |s| s.0.len());
    let bounds = vec![(0.0, 1.0); k];
    let opts = LbfgsbOptions {
        pgtol: 1e-10,
        ftol: 1e-15,
        ..LbfgsbOptions::default()
    };
    let mut best = starts
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .cloned()
        .ok_or(SyntheticError::InvalidParameter {
            what: "refine_max starts",
            value: "[]".into(),
            reason: "need at least one start",
        })?;
    let mut neg = |x: &[f64], g: &mut [f64]| {
        let v = f_grad(x, g);
        g.iter_mut().for_each(|gi| *gi = -*gi);
        -v
    };
    for (x0, _) in starts {
        let run = minimize_bounded(&mut neg, x0, &bounds, &opts)?;
        if -run.f > best.1 {
            best = (run.x, -run.f);
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_local_maxima_best_first() {
        // 1-D: peaks at 1 (value 2) and 3 (value 3); the ends are not peaks.
        let v = [0.0, 2.0, 1.0, 3.0, 0.0];
        assert_eq!(top_local_maxima(&v, 5, 1, 10), vec![3, 1]);
        assert_eq!(top_local_maxima(&v, 5, 1, 1), vec![3]);
        // 2-D 3×3 (last index fastest): a corner peak and an edge peak.
        let v = [5.0, 1.0, 0.0, 1.0, 0.0, 4.0, 0.1, 0.2, 0.3];
        assert_eq!(top_local_maxima(&v, 3, 2, 10), vec![0, 5]);
        assert_eq!(grid_point(5, 3, 2), vec![0.5, 1.0]);
        // Ties count (a plateau yields starts rather than none).
        assert_eq!(top_local_maxima(&[1.0, 1.0], 2, 1, 10).len(), 2);
    }

    #[test]
    fn search_settings_are_checked() {
        let ok = MaxSearch {
            points_per_dim: 10,
            n_refine: 1,
        };
        assert_eq!(ok.validate(3).unwrap(), 1000);
        assert!(MaxSearch {
            points_per_dim: 1,
            n_refine: 1
        }
        .validate(1)
        .is_err());
        assert!(MaxSearch {
            points_per_dim: 5,
            n_refine: 0
        }
        .validate(1)
        .is_err());
        assert!(MaxSearch {
            points_per_dim: 1000,
            n_refine: 1
        }
        .validate(3)
        .is_err());
    }
}
