//! Cholesky factorisation of GP Gram matrices with jitter escalation, and the O(n²) border
//! extension used when one observation is appended (ch. 3 §6 "rank-1 Cholesky append", ch. 8 §8
//! `CholExtend`, ch. 6 §1.2).
//!
//! Everything runs on faer's blocked in-place `LLᵀ` (`faer::linalg::cholesky::llt`), with the
//! global faer parallelism.

use crate::error::{GpError, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::prelude::ReborrowMut;
use faer::{Mat, MatMut, MatRef, Par};
use serde::{Deserialize, Serialize};

/// How much jitter to add to the diagonal when a Cholesky factorisation fails.
///
/// The first attempt adds nothing. Retry `r = 1..=max_retries` adds
/// `initial · factor^(r−1) · mean(diag(A))` to the diagonal of the *original* matrix (jitter
/// does not accumulate across retries). The default (`initial = 1e-10`, `factor = 10`,
/// `max_retries = 7`) tries `1e-10, 1e-9, …, 1e-4` times the mean diagonal; the smallest rung is
/// the `1e-10·s²` jitter of the thesis' reference code (ch. 6 §1.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JitterPolicy {
    /// Jitter of the first retry, relative to the mean of the diagonal.
    pub initial: f64,
    /// Growth factor of the jitter from one retry to the next (> 1).
    pub factor: f64,
    /// Number of retries after the jitter-free first attempt (0 = never add jitter).
    pub max_retries: usize,
}

impl Default for JitterPolicy {
    fn default() -> Self {
        Self {
            initial: 1e-10,
            factor: 10.0,
            max_retries: 7,
        }
    }
}

impl JitterPolicy {
    /// A policy that never adds jitter: the first failure is an error.
    pub fn none() -> Self {
        Self {
            initial: 1e-10,
            factor: 10.0,
            max_retries: 0,
        }
    }

    /// Checks `initial > 0` and `factor ≥ 1`, both finite.
    pub fn validate(&self) -> Result<()> {
        if !(self.initial.is_finite() && self.initial > 0.0) {
            return Err(GpError::InvalidArgument {
                what: "JitterPolicy::initial",
                reason: format!("must be positive and finite, got {}", self.initial),
            });
        }
        if !(self.factor.is_finite() && self.factor >= 1.0) {
            return Err(GpError::InvalidArgument {
                what: "JitterPolicy::factor",
                reason: format!("must be finite and at least 1, got {}", self.factor),
            });
        }
        Ok(())
    }

    /// The absolute jitter of retry `retry` (1-based) for a matrix whose mean diagonal is
    /// `mean_diag` (a non-positive or non-finite mean diagonal counts as 1).
    pub fn jitter_at(&self, retry: usize, mean_diag: f64) -> f64 {
        if retry == 0 {
            return 0.0;
        }
        let base = if mean_diag.is_finite() && mean_diag > 0.0 {
            mean_diag
        } else {
            1.0
        };
        self.initial * self.factor.powi(retry as i32 - 1) * base
    }
}

/// Lower Cholesky factor `L` of the symmetric matrix `a` (only its lower triangle is read),
/// escalating the diagonal jitter as [`JitterPolicy`] describes.
///
/// Returns `(L, jitter)`: `L Lᵀ = a + jitter·I`, with the strict upper triangle of `L` zeroed.
/// Keeps one copy of `a` to restart from when a retry is needed. Errors:
/// [`GpError::NonFinite`] for a NaN/∞ entry, [`GpError::DimensionMismatch`] for a non-square
/// matrix, and [`GpError::NotPositiveDefinite`] (naming the size, the failing pivot of the last
/// attempt, the number of retries and the last jitter) when every attempt fails.
pub fn cholesky_with_jitter(a: Mat<f64>, policy: JitterPolicy) -> Result<(Mat<f64>, f64)> {
    let mut a = a;
    let original = a.clone();
    let jitter = factor_in_place_with_jitter(&mut a, &policy, "matrix", |mut dst| {
        dst.copy_from(original.as_ref())
    })?;
    Ok((a, jitter))
}

/// In-place version of [`cholesky_with_jitter`] for callers that can rebuild the matrix more
/// cheaply than they can store a copy of it (a GP refills its Gram from the kernel).
///
/// `restore` must write the original matrix (at least its lower triangle) back into its
/// argument; it is called only before a retry. `what` names the matrix in a
/// [`GpError::NonFinite`]. Returns the jitter that was added.
pub(crate) fn factor_in_place_with_jitter(
    a: &mut Mat<f64>,
    policy: &JitterPolicy,
    what: &'static str,
    mut restore: impl FnMut(MatMut<'_, f64>),
) -> Result<f64> {
    policy.validate()?;
    let n = a.nrows();
    if a.ncols() != n {
        return Err(GpError::DimensionMismatch {
            what: "Cholesky input (square matrix)",
            expected: n,
            got: a.ncols(),
        });
    }
    check_finite_lower(what, a.as_ref())?;
    if n == 0 {
        return Ok(0.0);
    }
    let mean_diag = (0..n).map(|i| a[(i, i)]).sum::<f64>() / n as f64;
    let par = faer::get_global_parallelism();
    let mut buffer = MemBuffer::new(cholesky_in_place_scratch::<f64>(n, par, Default::default()));
    let mut last_pivot = 0;
    let mut last_jitter = 0.0;
    for retry in 0..=policy.max_retries {
        let jitter = policy.jitter_at(retry, mean_diag);
        if retry > 0 {
            restore(a.as_mut());
            for i in 0..n {
                a[(i, i)] += jitter;
            }
        }
        last_jitter = jitter;
        match cholesky_in_place(
            a.as_mut(),
            Default::default(),
            par,
            MemStack::new(&mut buffer),
            Default::default(),
        ) {
            Ok(_) => {
                zero_strict_upper(a.as_mut());
                if retry > 0 {
                    tracing::debug!(n, retry, jitter, "Cholesky succeeded after adding jitter");
                }
                return Ok(jitter);
            }
            Err(faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index }) => {
                last_pivot = index;
            }
        }
    }
    Err(GpError::NotPositiveDefinite {
        n,
        pivot: last_pivot,
        retries: policy.max_retries,
        last_jitter,
    })
}

/// Extends the lower Cholesky factor `l` of an n×n matrix `A` to the factor of the bordered
/// matrix `[[A, k_new], [k_newᵀ, k_self]]` in O(n²) (ch. 3 §6, ch. 8 §8 `CholExtend`).
///
/// With `c = L⁻¹ k_new` the new last row is `[cᵀ, √(k_self − ‖c‖²)]`. `k_new` holds the
/// covariances of the new point with the old ones and `k_self` its own diagonal entry
/// (including any noise and jitter the old diagonal carries). Fails with
/// [`GpError::NotPositiveDefinite`] (pivot `n`) when `k_self − ‖c‖² ≤ 0`, with
/// [`GpError::DimensionMismatch`] on wrong sizes and [`GpError::NonFinite`] on NaN/∞.
pub fn cholesky_append(l: &Mat<f64>, k_new: &[f64], k_self: f64) -> Result<Mat<f64>> {
    let n = l.nrows();
    if l.ncols() != n {
        return Err(GpError::DimensionMismatch {
            what: "Cholesky factor (square matrix)",
            expected: n,
            got: l.ncols(),
        });
    }
    if k_new.len() != n {
        return Err(GpError::DimensionMismatch {
            what: "k_new (covariances with the old points)",
            expected: n,
            got: k_new.len(),
        });
    }
    crate::error::check_finite_vec("k_new", k_new)?;
    crate::error::check_finite_vec("k_self", &[k_self])?;
    let (c, pivot_sq) = border_row(l.as_ref(), k_new, k_self);
    if !(pivot_sq > 0.0 && pivot_sq.is_finite()) {
        return Err(GpError::NotPositiveDefinite {
            n: n + 1,
            pivot: n,
            retries: 0,
            last_jitter: 0.0,
        });
    }
    let mut out = Mat::zeros(n + 1, n + 1);
    out.as_mut().submatrix_mut(0, 0, n, n).copy_from(l.as_ref());
    for (j, &cj) in c.iter().enumerate() {
        out[(n, j)] = cj;
    }
    out[(n, n)] = pivot_sq.sqrt();
    Ok(out)
}

/// `c = L⁻¹ k_new` and the squared new pivot `k_self − ‖c‖²`.
fn border_row(l: MatRef<'_, f64>, k_new: &[f64], k_self: f64) -> (Vec<f64>, f64) {
    let n = l.nrows();
    let mut c = Mat::from_fn(n, 1, |i, _| k_new[i]);
    solve_lower_triangular_in_place(l, c.as_mut(), Par::Seq);
    let c = c.col_as_slice(0).to_vec();
    let pivot_sq = k_self - c.iter().map(|v| v * v).sum::<f64>();
    (c, pivot_sq)
}

/// Sets the strict upper triangle to zero (faer leaves scratch values there).
fn zero_strict_upper(mut a: MatMut<'_, f64>) {
    for j in 1..a.ncols() {
        a.rb_mut().col_mut(j).subrows_mut(0, j).fill(0.0);
    }
}

/// NaN/∞ check of the lower triangle (the part the factorisation reads).
fn check_finite_lower(what: &'static str, a: MatRef<'_, f64>) -> Result<()> {
    for j in 0..a.ncols() {
        for i in j..a.nrows() {
            let v = a[(i, j)];
            if !v.is_finite() {
                return Err(GpError::NonFinite {
                    what,
                    row: i,
                    col: j,
                    value: v,
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spd(n: usize, seed: u64) -> Mat<f64> {
        // B Bᵀ + n I with a deterministic pseudo-random B.
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let b = Mat::from_fn(n, n, |_, _| next());
        let mut a = &b * b.transpose();
        for i in 0..n {
            a[(i, i)] += n as f64;
        }
        a
    }

    fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        let mut m: f64 = 0.0;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                m = m.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        m
    }

    #[test]
    fn factor_reconstructs_matrix_and_is_lower() {
        let a = spd(40, 3);
        let (l, jitter) = cholesky_with_jitter(a.clone(), JitterPolicy::default()).unwrap();
        assert_eq!(jitter, 0.0);
        for j in 0..40 {
            for i in 0..j {
                assert_eq!(l[(i, j)], 0.0);
            }
        }
        let back = &l * l.transpose();
        assert!(max_abs_diff(back.as_ref(), a.as_ref()) < 1e-10);
    }

    #[test]
    fn singular_psd_matrix_gets_smallest_sufficient_jitter() {
        // Rank-one matrix v vᵀ with v = (1, 1, 1): PSD but singular; pivot 1 is exactly 0.
        let a = Mat::from_fn(3, 3, |_, _| 1.0);
        let (l, jitter) = cholesky_with_jitter(a.clone(), JitterPolicy::default()).unwrap();
        assert_eq!(jitter, 1e-10);
        let back = &l * l.transpose();
        let mut target = a.clone();
        for i in 0..3 {
            target[(i, i)] += jitter;
        }
        assert!(max_abs_diff(back.as_ref(), target.as_ref()) < 1e-14);
    }

    #[test]
    fn indefinite_matrix_fails_after_all_retries() {
        let a = Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 2.0 });
        let err = cholesky_with_jitter(a, JitterPolicy::default()).unwrap_err();
        match err {
            GpError::NotPositiveDefinite {
                n,
                pivot,
                retries,
                last_jitter,
            } => {
                assert_eq!(n, 2);
                assert_eq!(pivot, 1);
                assert_eq!(retries, 7);
                assert!((last_jitter - 1e-4).abs() < 1e-18);
            }
            e => panic!("unexpected error {e:?}"),
        }
    }

    #[test]
    fn no_jitter_policy_fails_on_singular_matrix() {
        let a = Mat::from_fn(3, 3, |_, _| 1.0);
        let err = cholesky_with_jitter(a, JitterPolicy::none()).unwrap_err();
        assert!(matches!(
            err,
            GpError::NotPositiveDefinite { retries: 0, .. }
        ));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut a = spd(3, 1);
        a[(2, 1)] = f64::NAN;
        assert!(matches!(
            cholesky_with_jitter(a, JitterPolicy::default()),
            Err(GpError::NonFinite { row: 2, col: 1, .. })
        ));
        let rect = Mat::<f64>::zeros(2, 3);
        assert!(matches!(
            cholesky_with_jitter(rect, JitterPolicy::default()),
            Err(GpError::DimensionMismatch { .. })
        ));
        let bad_policy = JitterPolicy {
            initial: -1.0,
            ..JitterPolicy::default()
        };
        assert!(matches!(
            cholesky_with_jitter(spd(2, 0), bad_policy),
            Err(GpError::InvalidArgument { .. })
        ));
    }

    #[test]
    fn append_equals_full_factorisation() {
        let a = spd(12, 7);
        let n = 11;
        let lead = a.as_ref().submatrix(0, 0, n, n).to_owned();
        let (l, _) = cholesky_with_jitter(lead, JitterPolicy::none()).unwrap();
        let k_new: Vec<f64> = (0..n).map(|i| a[(n, i)]).collect();
        let extended = cholesky_append(&l, &k_new, a[(n, n)]).unwrap();
        let (full, _) = cholesky_with_jitter(a, JitterPolicy::none()).unwrap();
        assert!(max_abs_diff(extended.as_ref(), full.as_ref()) < 1e-12);
    }

    #[test]
    fn append_to_empty_factor_and_failures() {
        let l0 = Mat::<f64>::zeros(0, 0);
        let l1 = cholesky_append(&l0, &[], 4.0).unwrap();
        assert_eq!(l1[(0, 0)], 2.0);
        // Bordering [4] with k = 2, k_self = 1 gives a singular matrix [[4,2],[2,1]].
        assert!(matches!(
            cholesky_append(&l1, &[2.0], 1.0),
            Err(GpError::NotPositiveDefinite { n: 2, pivot: 1, .. })
        ));
        assert!(matches!(
            cholesky_append(&l1, &[2.0, 1.0], 5.0),
            Err(GpError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            cholesky_append(&l1, &[f64::INFINITY], 5.0),
            Err(GpError::NonFinite { .. })
        ));
    }
}
