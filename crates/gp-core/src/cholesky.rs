//! Cholesky factorisation of GP Gram matrices with jitter escalation, and the O(n²) border
//! extension used when one observation is appended (ch. 3 §6 "rank-1 Cholesky append", ch. 8 §8
//! `CholExtend`, ch. 6 §1.2).
//!
//! The factorisation is a right-looking blocked `LLᵀ` ([`llt_in_place`]) built from faer's
//! sequential kernels: faer's `llt` on each 256×256 diagonal block, faer's triangular solve on
//! the panel below it, and faer's lower-triangular matrix product for the trailing update,
//! with the panel rows and the trailing columns split into fixed pieces that rayon runs in
//! parallel. faer's own parallel `llt` (rank-128 updates, each product parallelised inside
//! faer) spent about 1.5× the CPU time of its sequential version on the 2-core development VM
//! and so ran no faster than one core; the fixed split keeps the sequential kernels' efficiency
//! on every core, and (since the pieces do not depend on the thread count) the factor is
//! bit-identical for any number of threads.

use crate::error::{GpError, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{matmul as triangular_matmul, BlockStructure};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;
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
    let jitter = factor_in_place_with_jitter(a.as_mut(), &policy, "matrix", |mut dst| {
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
    mut a: MatMut<'_, f64>,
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
    let mut last_pivot = 0;
    let mut last_jitter = 0.0;
    for retry in 0..=policy.max_retries {
        let jitter = policy.jitter_at(retry, mean_diag);
        if retry > 0 {
            restore(a.rb_mut());
            for i in 0..n {
                a[(i, i)] += jitter;
            }
        }
        last_jitter = jitter;
        match llt_in_place(a.rb_mut()) {
            Ok(()) => {
                zero_strict_upper(a.rb_mut());
                if retry > 0 {
                    tracing::debug!(n, retry, jitter, "Cholesky succeeded after adding jitter");
                }
                return Ok(jitter);
            }
            Err(index) => last_pivot = index,
        }
    }
    Err(GpError::NotPositiveDefinite {
        n,
        pivot: last_pivot,
        retries: policy.max_retries,
        last_jitter,
    })
}

/// Columns per diagonal block of [`llt_in_place`] (a rank-256 trailing update per step:
/// fewer passes over the trailing matrix than faer's 128, still cheap diagonal blocks).
pub const LLT_BLOCK: usize = 256;

/// Rows per parallel task of the panel solve in [`llt_in_place`].
const LLT_PANEL_ROWS: usize = 128;

/// Column pieces of (about) equal work the trailing update of [`llt_in_place`] is split into
/// (a fixed number, so that the result does not depend on the thread count; more pieces than
/// cores so that work stealing evens out the load).
const LLT_TRAILING_PIECES: usize = 4;

/// In-place lower Cholesky factorisation `A = L Lᵀ` of the symmetric positive-definite `a`
/// (only the lower triangle is read; `L` overwrites it, the strict upper triangle is left as
/// scratch). Right-looking blocked algorithm with blocks of [`LLT_BLOCK`] columns, each step:
/// `L₀₀ = chol(A₀₀)` (faer's sequential `llt`), `L₁₀ = A₁₀ L₀₀⁻ᵀ` (triangular solve, rows in
/// parallel), `A₁₁ −= L₁₀ L₁₀ᵀ` (lower triangle only, in parallel over column pieces of equal
/// area). Returns `Err(k)` with the index `k` of the first non-positive pivot.
///
/// Work `n³/3` flops; bit-identical results for any number of rayon threads.
pub fn llt_in_place(mut a: MatMut<'_, f64>) -> std::result::Result<(), usize> {
    let n = a.nrows();
    assert_eq!(a.ncols(), n, "llt_in_place needs a square matrix");
    let nb = LLT_BLOCK.min(n.max(1));
    let mut scratch = MemBuffer::new(cholesky_in_place_scratch::<f64>(
        nb,
        Par::Seq,
        Default::default(),
    ));
    // Lᵀ of the current panel, contiguous, as the right operand of the trailing product.
    let mut panel_t = Mat::<f64>::zeros(0, 0);
    let mut j = 0;
    while j < n {
        let b = nb.min(n - j);
        let m = n - j - b;
        let (mut a00, _, mut a10, a11) = a
            .rb_mut()
            .submatrix_mut(j, j, n - j, n - j)
            .split_at_mut(b, b);
        cholesky_in_place(
            a00.rb_mut(),
            Default::default(),
            Par::Seq,
            MemStack::new(&mut scratch),
            Default::default(),
        )
        .map_err(|e| match e {
            faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index } => j + index,
        })?;
        if m == 0 {
            break;
        }
        let l00 = a00.rb();
        row_pieces(a10.rb_mut(), LLT_PANEL_ROWS)
            .into_par_iter()
            .for_each(|rows| solve_lower_triangular_in_place(l00, rows.transpose_mut(), Par::Seq));
        let l10 = a10.rb();
        panel_t.resize_with(b, m, |_, _| 0.0);
        panel_t.as_mut().copy_from(l10.transpose());
        let l10_t = panel_t.as_ref();
        trailing_pieces(a11, LLT_TRAILING_PIECES)
            .into_par_iter()
            .for_each(|(c0, block)| {
                // `block` = columns c0..c0+w of A₁₁: its diagonal w×w part (lower triangle) and
                // the rectangle below it.
                let w = block.ncols();
                let (_, rest) = block.split_at_row_mut(c0);
                let (diag, below) = rest.split_at_row_mut(w);
                let rhs = l10_t.subcols(c0, w);
                triangular_matmul(
                    diag,
                    BlockStructure::TriangularLower,
                    Accum::Add,
                    l10.subrows(c0, w),
                    BlockStructure::Rectangular,
                    rhs,
                    BlockStructure::Rectangular,
                    -1.0,
                    Par::Seq,
                );
                matmul(
                    below,
                    Accum::Add,
                    l10.subrows(c0 + w, m - c0 - w),
                    rhs,
                    -1.0,
                    Par::Seq,
                );
            });
        j += b;
    }
    Ok(())
}

/// Consecutive row blocks of `rows` rows (the last one shorter).
fn row_pieces(a: MatMut<'_, f64>, rows: usize) -> Vec<MatMut<'_, f64>> {
    let mut out = Vec::with_capacity(a.nrows().div_ceil(rows));
    let mut rest = a;
    while rest.nrows() > rows {
        let (head, tail) = rest.split_at_row_mut(rows);
        out.push(head);
        rest = tail;
    }
    out.push(rest);
    out
}

/// Splits the columns of the m×m matrix `a` into up to `pieces` consecutive blocks whose parts
/// on and below the diagonal have about equal area (boundaries at multiples of 8), each with
/// its first column index.
fn trailing_pieces(a: MatMut<'_, f64>, pieces: usize) -> Vec<(usize, MatMut<'_, f64>)> {
    let m = a.ncols();
    let mut cuts = vec![0];
    for p in 1..pieces {
        // The area right of column c is (m − c)²/2; put (1 − p/pieces) of the total there.
        let c = m as f64 * (1.0 - (1.0 - p as f64 / pieces as f64).sqrt());
        let c = ((c / 8.0).round() as usize * 8).min(m);
        if c > cuts[cuts.len() - 1] {
            cuts.push(c);
        }
    }
    if cuts[cuts.len() - 1] < m {
        cuts.push(m);
    }
    let mut out = Vec::with_capacity(cuts.len());
    let mut rest = a;
    for w in cuts.windows(2) {
        let (head, tail) = rest.split_at_col_mut(w[1] - w[0]);
        out.push((w[0], head));
        rest = tail;
    }
    out
}

/// Extends the lower Cholesky factor `l` of an n×n matrix `A` to the factor of the bordered
/// matrix `[[A, k_new], [k_newᵀ, k_self]]` in O(n²) (ch. 3 §6, ch. 8 §8 `CholExtend`).
///
/// With `c = L⁻¹ k_new` the new last row is `[cᵀ, √(k_self − ‖c‖²)]`. `k_new` holds the
/// covariances of the new point with the old ones and `k_self` its own diagonal entry
/// (including any noise and jitter the old diagonal carries). Fails with
/// [`GpError::NotPositiveDefinite`] (pivot `n`) when `k_self − ‖c‖² ≤ 0`, with
/// [`GpError::DimensionMismatch`] on wrong sizes and [`GpError::NonFinite`] on NaN/∞.
///
/// This returns a new (n+1)×(n+1) matrix, so it also copies `L` (O(n²) memory traffic on top
/// of the solve); [`crate::ExactGp::append`] applies the same formula in place, into spare
/// capacity of its factor storage.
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
pub(crate) fn border_row(l: MatRef<'_, f64>, k_new: &[f64], k_self: f64) -> (Vec<f64>, f64) {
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

    /// The blocked factorisation over several blocks (600 = 2·256 + 88) against faer's own
    /// `llt` and against reconstruction; and a failing pivot inside a later block.
    #[test]
    fn blocked_factor_matches_faer_and_reports_late_pivot() {
        let n = 600;
        let a = spd(n, 11);
        let mut ours = a.clone();
        llt_in_place(ours.as_mut()).unwrap();
        zero_strict_upper(ours.as_mut());
        let mut reference = a.clone();
        let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(
            n,
            Par::Seq,
            Default::default(),
        ));
        cholesky_in_place(
            reference.as_mut(),
            Default::default(),
            Par::Seq,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .unwrap();
        zero_strict_upper(reference.as_mut());
        assert!(max_abs_diff(ours.as_ref(), reference.as_ref()) < 1e-12);
        let back = &ours * ours.transpose();
        // Entries of a are O(n); relative error at the level of n·ε.
        assert!(max_abs_diff(back.as_ref(), a.as_ref()) < 1e-9 * n as f64);
        // Make the leading 400×400 block singular-plus-negative at index 400: a[400,400] is
        // set below the squared norm of its row in L, so pivot 400 is non-positive.
        let mut bad = a.clone();
        let row_norm: f64 = (0..400).map(|k| ours[(400, k)] * ours[(400, k)]).sum();
        bad[(400, 400)] = row_norm - 1.0;
        assert_eq!(llt_in_place(bad.as_mut()), Err(400));
    }

    /// The fixed split makes the factor bit-identical for any rayon thread count.
    #[test]
    fn blocked_factor_is_independent_of_thread_count() {
        let a = spd(530, 5);
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let mut l = a.clone();
                    llt_in_place(l.as_mut()).unwrap();
                    zero_strict_upper(l.as_mut());
                    l
                })
        };
        assert!(run(1) == run(3));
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
