//! The candidate buffers of the leaf sampler and the arithmetic that fills them (ch. 8 §3.4
//! "Speed", §3.11): a [`Slot`] holds one candidate's covariance `(…)/K_g + σ² I` and then its
//! Cholesky factor; the `fill_*` functions write that covariance from the cached Grams without
//! forming the candidate's group Gram, and the `*_lower` helpers combine lower triangles. Every
//! candidate of a step, scored alone or in parallel with others, goes through the same fill.

use crate::laplace::PackedCholesky;
use faer::Mat;

/// One candidate's buffers: its covariance and then its factor (packed column-major `n × n`,
/// [`PackedCholesky`] layout), the factoriser and the solve's right-hand side.
pub(super) struct Slot {
    work: Vec<f64>,
    rhs: Vec<f64>,
    chol: PackedCholesky,
}

impl Slot {
    pub(super) fn new(n: usize) -> Self {
        let chol = PackedCholesky::new(n);
        Self {
            work: chol.buffer(),
            rhs: vec![0.0; n],
            chol,
        }
    }

    /// `log p(y)` (§1.1) of the covariance in `work`'s lower triangle (−∞ when it is not
    /// positive definite); `work` then holds its factor.
    pub(super) fn loglik(&mut self, ys: &[f64]) -> f64 {
        if !self.chol.factor(&mut self.work) {
            return f64::NEG_INFINITY;
        }
        self.chol.loglik(&self.work, ys, &mut self.rhs)
    }

    /// The factor left by [`Slot::loglik`] as a dense lower-triangular matrix.
    pub(super) fn factor(&self) -> Mat<f64> {
        self.chol.to_mat(&self.work)
    }
}

/// Writes the lower triangle of `work` column by column: `col(c, 1/kg, w)` fills column `c`'s
/// entries from the diagonal down (`w[0]` is the diagonal), then `σ²` is added to the
/// diagonal. The `fill_*` helpers below are its column bodies.
fn fill_lower(
    slot: &mut Slot,
    noise: f64,
    n: usize,
    kg: usize,
    mut col: impl FnMut(usize, f64, &mut [f64]),
) {
    let inv = 1.0 / kg as f64;
    let ld = slot.chol.ld();
    for c in 0..n {
        let w = &mut slot.work[c * ld + c..c * ld + n];
        col(c, inv, w);
        w[0] += noise;
    }
}

/// `work = sum/kg + σ² I` (lower triangle).
pub(super) fn fill_scaled(slot: &mut Slot, noise: f64, sum: &Mat<f64>, kg: usize) {
    fill_lower(slot, noise, sum.nrows(), kg, |c, inv, w| {
        for (w, &s) in w.iter_mut().zip(&sum.col_as_slice(c)[c..]) {
            *w = s * inv;
        }
    });
}

/// `work = (base − minus + plus)/kg + σ² I` (lower triangle; no `minus`: `base + plus`).
pub(super) fn fill_combo(
    slot: &mut Slot,
    noise: f64,
    base: &Mat<f64>,
    minus: Option<&Mat<f64>>,
    plus: &Mat<f64>,
    kg: usize,
) {
    fill_lower(slot, noise, base.nrows(), kg, |c, inv, w| {
        let (b, p) = (&base.col_as_slice(c)[c..], &plus.col_as_slice(c)[c..]);
        match minus {
            Some(m) => {
                let m = &m.col_as_slice(c)[c..];
                for i in 0..w.len() {
                    w[i] = (b[i] - m[i] + p[i]) * inv;
                }
            }
            None => {
                for i in 0..w.len() {
                    w[i] = (b[i] + p[i]) * inv;
                }
            }
        }
    });
}

/// `work = (base − g + g ⊙ e)/kg + σ² I` (lower triangle): a dimension with cache `e` moved
/// into the group with Gram `g` (L1).
pub(super) fn fill_moved(
    slot: &mut Slot,
    noise: f64,
    base: &Mat<f64>,
    g: &Mat<f64>,
    e: &Mat<f64>,
    kg: usize,
) {
    fill_lower(slot, noise, base.nrows(), kg, |c, inv, w| {
        let (b, gc, ec) = (
            &base.col_as_slice(c)[c..],
            &g.col_as_slice(c)[c..],
            &e.col_as_slice(c)[c..],
        );
        for i in 0..w.len() {
            w[i] = (b[i] - gc[i] + gc[i] * ec[i]) * inv;
        }
    });
}

/// `work = (base + rest ⊙ e)/kg + σ² I` (lower triangle; no `rest`: `base + e`, the same
/// arithmetic as [`fill_combo`] without `minus`).
pub(super) fn fill_times(
    slot: &mut Slot,
    noise: f64,
    base: &Mat<f64>,
    rest: Option<&Mat<f64>>,
    e: &Mat<f64>,
    kg: usize,
) {
    fill_lower(slot, noise, base.nrows(), kg, |c, inv, w| {
        let (b, ec) = (&base.col_as_slice(c)[c..], &e.col_as_slice(c)[c..]);
        match rest {
            Some(r) => {
                let r = &r.col_as_slice(c)[c..];
                for i in 0..w.len() {
                    w[i] = (b[i] + r[i] * ec[i]) * inv;
                }
            }
            None => {
                for i in 0..w.len() {
                    w[i] = (b[i] + ec[i]) * inv;
                }
            }
        }
    });
}

/// `w[r] *= s[r]` on the lower triangles: one step `E(c+1) = E(c) ⊙ exp(−|Δ|)` of the k
/// step's walk.
pub(super) fn walk_step(walk: &mut Mat<f64>, step: &Mat<f64>) {
    for cc in 0..walk.nrows() {
        let s = &step.col_as_slice(cc)[cc..];
        let w = &mut walk.col_as_slice_mut(cc)[cc..];
        for r in 0..w.len() {
            w[r] *= s[r];
        }
    }
}

/// Copies the lower triangle of `src` into `dst`.
pub(super) fn copy_lower(dst: &mut Mat<f64>, src: &Mat<f64>) {
    for c in 0..src.nrows() {
        dst.col_as_slice_mut(c)[c..].copy_from_slice(&src.col_as_slice(c)[c..]);
    }
}

/// `dst = a + b` on the lower triangles.
pub(super) fn sum_lower_into(dst: &mut Mat<f64>, a: &Mat<f64>, b: &Mat<f64>) {
    for c in 0..a.nrows() {
        let d = &mut dst.col_as_slice_mut(c)[c..];
        let (x, y) = (&a.col_as_slice(c)[c..], &b.col_as_slice(c)[c..]);
        for i in 0..d.len() {
            d[i] = x[i] + y[i];
        }
    }
}

/// Adds the lower triangle of `src` to that of `dst`.
pub(super) fn add_lower(dst: &mut Mat<f64>, src: &Mat<f64>) {
    for c in 0..src.nrows() {
        let d = &mut dst.col_as_slice_mut(c)[c..];
        for (d, &s) in d.iter_mut().zip(&src.col_as_slice(c)[c..]) {
            *d += s;
        }
    }
}
