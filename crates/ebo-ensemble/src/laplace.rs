//! The per-leaf model of EBO: the additive Laplace kernel ("ExactLaplace", ch. 8 §3.3 back-end
//! 1, the `L → ∞` limit of the Mondrian-grid TileGP by the Lemma of §4) and its exact GP on a
//! faer Cholesky (§1.1).
//!
//! `κ(x, x') = (1/K_g) Σ_m exp(−Σ_{d∈A_m} k_d |x_d − x'_d|)` (L1 form) or
//! `(1/K_g) Σ_m exp(−‖(k ⊙ Δ)_{A_m}‖₂)` (L2, [C]), unit prior variance, observation noise
//! `σ²` on the diagonal. `y` has zero prior mean (no standardisation unless asked, §9 item 15).
//!
//! The same [`LeafGp`] also carries the sparse tile back-ends (§3.3 back-end 2,
//! [`crate::tile`]): then its cross-covariances come from the leaf's [`TileKernel`] and its
//! [`LeafGp::kernel`] only names the grouping and the cut counts.

use crate::config::GroupNorm;
use crate::error::{EboError, Result};
use crate::tile::{TileGrids, TileKernel};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, Par};
use serde::{Deserialize, Serialize};

/// `ln 2π`.
pub(crate) const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Groups `A_m` of a label vector `z`, in ascending order of their smallest dimension's label
/// (non-empty groups only, dims ascending).
pub fn groups_of(z: &[usize]) -> Vec<Vec<usize>> {
    let mut labels: Vec<usize> = z.to_vec();
    labels.sort_unstable();
    labels.dedup();
    labels
        .iter()
        .map(|&m| (0..z.len()).filter(|&d| z[d] == m).collect())
        .collect()
}

/// The additive Laplace kernel of a grouping and per-dimension cut rates (ch. 8 §3.3, §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdditiveLaplace {
    /// Non-empty groups `A_m`.
    pub groups: Vec<Vec<usize>>,
    /// Rates `k_d` (one per input dimension, unit-cube coordinates).
    pub rates: Vec<f64>,
    /// Norm inside a group.
    pub norm: GroupNorm,
}

impl AdditiveLaplace {
    /// The kernel of labels `z` and integer cut rates `k`.
    pub fn new(z: &[usize], k: &[u32], norm: GroupNorm) -> Self {
        Self {
            groups: groups_of(z),
            rates: k.iter().map(|&v| f64::from(v)).collect(),
            norm,
        }
    }

    /// `exp(−dist)` of group `m` between `a` and `b` (full-length points).
    pub fn component(&self, m: usize, a: &[f64], b: &[f64]) -> f64 {
        let g = &self.groups[m];
        match self.norm {
            GroupNorm::L1 => {
                let s: f64 = g.iter().map(|&d| self.rates[d] * (a[d] - b[d]).abs()).sum();
                (-s).exp()
            }
            GroupNorm::L2 => {
                let s: f64 = g
                    .iter()
                    .map(|&d| {
                        let t = self.rates[d] * (a[d] - b[d]);
                        t * t
                    })
                    .sum();
                (-s.sqrt()).exp()
            }
        }
    }

    /// `κ(a, b)` (unit prior variance).
    pub fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        let kg = self.groups.len() as f64;
        (0..self.groups.len())
            .map(|m| self.component(m, a, b))
            .sum::<f64>()
            / kg
    }
}

/// Factorises the lower triangle of `a` in place (Par::Seq, deterministic). `None` if it is
/// not positive definite.
pub(crate) fn cholesky_lower(a: &mut Mat<f64>) -> Option<()> {
    let mut buffer = MemBuffer::new(cholesky_in_place_scratch::<f64>(
        a.nrows(),
        Par::Seq,
        Default::default(),
    ));
    cholesky_lower_with(a, &mut buffer)
}

/// Up to this size the two-level panel Cholesky of [`small`] is used: it beats faer's blocked
/// one below n ≈ 600 (single core, this Zen 3: 41 against 55 µs at 150, 616 against 682 µs at
/// 400, 2278 against 2353 µs at 600) and ties at 800, without faer's copy in and out; E6's
/// leaves reach 400–700 points once N_p binds. Beyond it, faer's.
pub(crate) const SMALL_CHOLESKY: usize = 1024;

mod small;
pub(crate) use gp_core::vexp::exp_in_place;

std::thread_local! {
    /// Contiguous copy of a faer matrix for [`small::cholesky_in_place`] (faer's storage has
    /// padded columns).
    static PACKED: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// [`small::cholesky_in_place`] on a faer matrix, through a contiguous copy of its lower
/// triangle; zeroes the strict upper triangle. `None` at a non-positive pivot.
fn cholesky_small(a: &mut Mat<f64>) -> Option<()> {
    let n = a.nrows();
    PACKED.with(|buf| {
        let mut buf = buf.borrow_mut();
        let ld = small::padded_ld(n);
        buf.clear();
        buf.resize(ld * n, 0.0);
        for c in 0..n {
            buf[c * ld + c..c * ld + n].copy_from_slice(&a.col_as_slice(c)[c..]);
        }
        if !small::cholesky_in_place(&mut buf, n, ld) {
            return None;
        }
        for c in 0..n {
            a.col_as_slice_mut(c)
                .copy_from_slice(&buf[c * ld..c * ld + n]);
        }
        Some(())
    })
}

/// The Cholesky factor of a column-major `n × n` matrix in a plain buffer with leading
/// dimension [`PackedCholesky::ld`] (lower triangle used; the rows below `n` are scratch) for
/// the leaf sampler's candidates (ch. 8 §3.4): the panel kernel of [`small`] up to
/// [`SMALL_CHOLESKY`], faer's blocked one (through a reused faer copy) beyond.
pub(crate) struct PackedCholesky {
    n: usize,
    ld: usize,
    big: Option<(Mat<f64>, MemBuffer)>,
}

impl PackedCholesky {
    /// A factoriser for `n × n` matrices.
    pub(crate) fn new(n: usize) -> Self {
        let big = (n > SMALL_CHOLESKY).then(|| (Mat::zeros(n, n), cholesky_scratch(n)));
        Self {
            n,
            ld: small::padded_ld(n),
            big,
        }
    }

    /// The leading dimension of the buffers [`PackedCholesky::factor`] takes.
    pub(crate) fn ld(&self) -> usize {
        self.ld
    }

    /// A zeroed buffer for [`PackedCholesky::factor`] (`ld · n` values).
    pub(crate) fn buffer(&self) -> Vec<f64> {
        vec![0.0; self.ld * self.n]
    }

    /// `A = LLᵀ` in place on the lower triangle of `a` (from [`PackedCholesky::buffer`]),
    /// strict upper triangle zeroed; `false` when `A` is not numerically positive definite.
    pub(crate) fn factor(&mut self, a: &mut [f64]) -> bool {
        let (n, ld) = (self.n, self.ld);
        match &mut self.big {
            None => small::cholesky_in_place(a, n, ld),
            Some((m, scratch)) => {
                for c in 0..n {
                    m.col_as_slice_mut(c)[c..].copy_from_slice(&a[c * ld + c..c * ld + n]);
                }
                if cholesky_lower_with(m, scratch).is_none() {
                    return false;
                }
                for c in 0..n {
                    a[c * ld..c * ld + n].copy_from_slice(m.col_as_slice(c));
                }
                true
            }
        }
    }

    /// `log p(y) = −½ yᵀK⁻¹y − Σ log L_ii − (n/2) log 2π` of the factor `l` from
    /// [`PackedCholesky::factor`]; writes `L⁻¹y` into `rhs` (§1.1).
    pub(crate) fn loglik(&self, l: &[f64], y: &[f64], rhs: &mut [f64]) -> f64 {
        let (n, ld) = (self.n, self.ld);
        rhs[..n].copy_from_slice(y);
        small::solve_lower_in_place(l, n, ld, rhs);
        let quad: f64 = rhs[..n].iter().map(|v| v * v).sum();
        let half_logdet: f64 = (0..n).map(|i| l[i * ld + i].ln()).sum();
        -0.5 * quad - half_logdet - 0.5 * n as f64 * LN_2PI
    }

    /// The faer matrix of a buffer of [`PackedCholesky::buffer`]'s layout.
    pub(crate) fn to_mat(&self, a: &[f64]) -> Mat<f64> {
        let ld = self.ld;
        Mat::from_fn(self.n, self.n, |i, j| a[j * ld + i])
    }
}

/// Scratch memory for [`cholesky_lower_with`] on `n × n` matrices.
pub(crate) fn cholesky_scratch(n: usize) -> MemBuffer {
    MemBuffer::new(cholesky_in_place_scratch::<f64>(
        n,
        Par::Seq,
        Default::default(),
    ))
}

/// [`cholesky_lower`] with caller-provided scratch (from [`cholesky_scratch`]).
pub(crate) fn cholesky_lower_with(a: &mut Mat<f64>, buffer: &mut MemBuffer) -> Option<()> {
    let n = a.nrows();
    if n == 0 {
        return Some(());
    }
    if n <= SMALL_CHOLESKY {
        return cholesky_small(a);
    }
    cholesky_in_place(
        a.as_mut(),
        Default::default(),
        Par::Seq,
        MemStack::new(buffer),
        Default::default(),
    )
    .ok()?;
    for j in 0..n {
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
    Some(())
}

/// `log p(y) = −½ yᵀK⁻¹y − Σ log L_ii − (n/2) log 2π` of the factored `chol`; writes `L⁻¹y`
/// into `rhs`.
pub(crate) fn loglik_from_chol(chol: &Mat<f64>, y: &[f64], rhs: &mut Mat<f64>) -> f64 {
    let n = y.len();
    rhs.col_as_slice_mut(0).copy_from_slice(y);
    solve_lower_triangular_in_place(chol.as_ref(), rhs.as_mut(), Par::Seq);
    let quad: f64 = rhs.col_as_slice(0).iter().map(|v| v * v).sum();
    let half_logdet: f64 = (0..n).map(|i| chol[(i, i)].ln()).sum();
    -0.5 * quad - half_logdet - 0.5 * n as f64 * LN_2PI
}

/// The exact GP of one leaf (ch. 8 §3.3–3.5, dual form §1.1) with the additive Laplace kernel
/// or, when fitted by [`LeafGp::fit_tile`] / the tile Gibbs sampler, the TileGP kernel.
#[derive(Debug, Clone)]
pub struct LeafGp {
    kernel: AdditiveLaplace,
    /// The tile kernel (`None`: exact Laplace back-end).
    tile: Option<Box<TileKernel>>,
    /// Inputs, row-major `n × d`.
    x: Vec<f64>,
    /// The inputs by dimension (`xcols[j][i] = x_ij`), for the blocked `η` of §3.5.
    xcols: Vec<Vec<f64>>,
    d: usize,
    noise_var: f64,
    chol: Mat<f64>,
    alpha: Vec<f64>,
    loglik: f64,
    y_shift: f64,
    y_scale: f64,
}

impl LeafGp {
    /// Fits the GP to `x` (row-major `n × d`) and `y`; `standardize` rescales `y` to zero mean
    /// and unit variance inside the model (predictions are returned in `y` units).
    pub fn fit(
        x: Vec<f64>,
        d: usize,
        y: &[f64],
        kernel: AdditiveLaplace,
        noise_var: f64,
        standardize: bool,
    ) -> Result<Self> {
        let n = y.len();
        if x.len() != n * d {
            return Err(EboError::DimensionMismatch {
                what: "leaf inputs (n × d)",
                expected: n * d,
                got: x.len(),
            });
        }
        let ModelUnits {
            ys,
            noise_var: nv,
            shift: y_shift,
            scale: y_scale,
        } = model_units(y, standardize, noise_var);
        let mut chol = Mat::<f64>::zeros(n, n);
        for c in 0..n {
            for r in c..n {
                chol[(r, c)] = kernel.eval(&x[r * d..(r + 1) * d], &x[c * d..(c + 1) * d]);
            }
            chol[(c, c)] += nv;
        }
        cholesky_lower(&mut chol).ok_or_else(|| EboError::Numerical {
            what: "leaf GP",
            reason: format!(
                "Gram of {n} points with noise variance {noise_var} is not positive definite"
            ),
        })?;
        Self::from_chol(x, d, &ys, kernel, nv, chol, y_shift, y_scale)
    }

    /// Builds the GP from an already factored `K + σ²I` (in model units).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn from_chol(
        x: Vec<f64>,
        d: usize,
        ys: &[f64],
        kernel: AdditiveLaplace,
        model_noise_var: f64,
        chol: Mat<f64>,
        y_shift: f64,
        y_scale: f64,
    ) -> Result<Self> {
        let n = ys.len();
        let mut rhs = Mat::<f64>::zeros(n, 1);
        let loglik = loglik_from_chol(&chol, ys, &mut rhs);
        // alpha = L^-T (L^-1 y)
        faer::linalg::triangular_solve::solve_upper_triangular_in_place(
            chol.as_ref().transpose(),
            rhs.as_mut(),
            Par::Seq,
        );
        let alpha = rhs.col_as_slice(0).to_vec();
        Ok(Self {
            kernel,
            tile: None,
            xcols: (0..d)
                .map(|j| (0..n).map(|i| x[i * d + j]).collect())
                .collect(),
            x,
            d,
            noise_var: model_noise_var,
            chol,
            alpha,
            loglik,
            y_shift,
            y_scale,
        })
    }

    /// Fits the TileGP of a leaf (ch. 8 §3.3 back-end 2): grouping `z`, cut counts `k` and the
    /// leaf's `grids`, in dual form with the Gram `ΦΦᵀ` accumulated from cell-id buckets.
    /// `standardize` as in [`LeafGp::fit`].
    #[allow(clippy::too_many_arguments)]
    pub fn fit_tile(
        x: Vec<f64>,
        d: usize,
        y: &[f64],
        z: &[usize],
        k: &[u32],
        grids: TileGrids,
        noise_var: f64,
        standardize: bool,
    ) -> Result<Self> {
        let n = y.len();
        if x.len() != n * d || grids.dim() != d || z.len() != d {
            return Err(EboError::DimensionMismatch {
                what: "tile leaf inputs (n × d), grids and z (d)",
                expected: n * d,
                got: x.len(),
            });
        }
        let tk = TileKernel::new(grids, groups_of(z), k, &x)?;
        let ModelUnits {
            ys,
            noise_var: nv,
            shift: y_shift,
            scale: y_scale,
        } = model_units(y, standardize, noise_var);
        let mut chol = tk.train_gram(n);
        for c in 0..n {
            chol[(c, c)] += nv;
        }
        cholesky_lower(&mut chol).ok_or_else(|| EboError::Numerical {
            what: "tile leaf GP",
            reason: format!(
                "Gram of {n} points with noise variance {noise_var} is not positive definite"
            ),
        })?;
        Self::from_chol_tile(x, d, &ys, z, k, tk, nv, chol, y_shift, y_scale)
    }

    /// Builds a TileGP leaf from an already factored `ΦΦᵀ + σ²I` (model units).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn from_chol_tile(
        x: Vec<f64>,
        d: usize,
        ys: &[f64],
        z: &[usize],
        k: &[u32],
        tile: TileKernel,
        model_noise_var: f64,
        chol: Mat<f64>,
        y_shift: f64,
        y_scale: f64,
    ) -> Result<Self> {
        let structure = AdditiveLaplace::new(z, k, GroupNorm::L1);
        let mut gp = Self::from_chol(x, d, ys, structure, model_noise_var, chol, y_shift, y_scale)?;
        gp.tile = Some(Box::new(tile));
        Ok(gp)
    }

    /// The tile kernel, if this leaf uses a tile back-end.
    pub fn tile_kernel(&self) -> Option<&TileKernel> {
        self.tile.as_deref()
    }

    /// Number of observations.
    pub fn n(&self) -> usize {
        self.alpha.len()
    }

    /// The kernel (for a tile leaf: the grouping and cut counts only; its covariances are
    /// those of [`LeafGp::tile_kernel`]).
    pub fn kernel(&self) -> &AdditiveLaplace {
        &self.kernel
    }

    /// `log p(y | X, z, k)` in model units (§1.1).
    pub fn loglik(&self) -> f64 {
        self.loglik
    }

    /// Posterior mean and predictive standard deviation of `y` (latent variance plus the
    /// observation noise, §9 item 14) at `x`.
    pub fn predict(&self, x: &[f64]) -> (f64, f64) {
        let k = match &self.tile {
            None => (0..self.n())
                .map(|i| self.kernel.eval(x, &self.x[i * self.d..(i + 1) * self.d]))
                .collect(),
            Some(t) => {
                let mut k = vec![0.0; self.n()];
                for m in 0..t.groups().len() {
                    t.add_component_row(m, x, &mut k);
                }
                let inv = 1.0 / t.groups().len() as f64;
                k.iter_mut().for_each(|v| *v *= inv);
                k
            }
        };
        let (mu, var) = self.predict_from_k(k);
        (mu, var.sqrt())
    }

    fn predict_from_k(&self, k: Vec<f64>) -> (f64, f64) {
        let n = self.n();
        let mu: f64 = k.iter().zip(&self.alpha).map(|(a, b)| a * b).sum();
        let mut rhs = Mat::from_fn(n, 1, |i, _| k[i]);
        solve_lower_triangular_in_place(self.chol.as_ref(), rhs.as_mut(), Par::Seq);
        let q: f64 = rhs.col_as_slice(0).iter().map(|v| v * v).sum();
        let var = (1.0 - q).max(0.0) + self.noise_var;
        (
            self.y_shift + self.y_scale * mu,
            var * self.y_scale * self.y_scale,
        )
    }

    /// `η(x) = (f* − μ(x))/σ(x)` (ch. 8 §3.5), minimised.
    pub fn eta(&self, x: &[f64], f_star: f64) -> f64 {
        let (mu, sd) = self.predict(x);
        (f_star - mu) / sd
    }

    /// The other groups' kernel terms `Σ_{g≠m} exp(−dist_g(anchor, x_i))` for every
    /// observation `i` (shared by all points that only change group `m`'s coordinates).
    pub fn block_rest(&self, anchor: &[f64], m: usize) -> Vec<f64> {
        if let Some(t) = &self.tile {
            let mut out = vec![0.0; self.n()];
            for g in (0..t.groups().len()).filter(|&g| g != m) {
                t.add_component_row(g, anchor, &mut out);
            }
            return out;
        }
        (0..self.n())
            .map(|i| {
                let xi = &self.x[i * self.d..(i + 1) * self.d];
                (0..self.kernel.groups.len())
                    .filter(|&g| g != m)
                    .map(|g| self.kernel.component(g, anchor, xi))
                    .sum()
            })
            .collect()
    }

    /// `η` at the points `anchor` with the coordinates of group `m` replaced by each row of
    /// `us` (`|A_m|` values per row): one blocked triangular solve for all of them; `rest` is
    /// [`LeafGp::block_rest`] of `(anchor, m)`.
    pub fn eta_block(
        &self,
        anchor: &[f64],
        m: usize,
        rest: &[f64],
        us: &[Vec<f64>],
        f_star: f64,
    ) -> Vec<f64> {
        let n = self.n();
        let p = us.len();
        let kg = self.kernel.groups.len() as f64;
        let dims = &self.kernel.groups[m];
        let mut pt = anchor.to_vec();
        let mut kmat = Mat::<f64>::zeros(n, p);
        let mut row = vec![0.0; n];
        for (c, u) in us.iter().enumerate() {
            let col = kmat.col_as_slice_mut(c);
            match &self.tile {
                None if self.kernel.norm == GroupNorm::L1 => {
                    // `component(m, u, x_i)` for every i at once, in its order of operations:
                    // `Σ_j k_j |u_j − x_ij|` over the group's dims, then `exp(−·)`.
                    for (j, &dd) in dims.iter().enumerate() {
                        let (r, uj, xj) = (self.kernel.rates[dd], u[j], &self.xcols[dd]);
                        if j == 0 {
                            for (s, &xi) in col.iter_mut().zip(xj) {
                                *s = r * (uj - xi).abs();
                            }
                        } else {
                            for (s, &xi) in col.iter_mut().zip(xj) {
                                *s += r * (uj - xi).abs();
                            }
                        }
                    }
                    for (s, &r) in col.iter_mut().zip(rest) {
                        *s = (r + (-*s).exp()) / kg;
                    }
                }
                None => {
                    for (j, &dd) in dims.iter().enumerate() {
                        pt[dd] = u[j];
                    }
                    for (i, s) in col.iter_mut().enumerate() {
                        let xi = &self.x[i * self.d..(i + 1) * self.d];
                        *s = (rest[i] + self.kernel.component(m, &pt, xi)) / kg;
                    }
                }
                Some(t) => {
                    for (j, &dd) in dims.iter().enumerate() {
                        pt[dd] = u[j];
                    }
                    row.copy_from_slice(rest);
                    t.add_component_row(m, &pt, &mut row);
                    for (s, &r) in col.iter_mut().zip(&row) {
                        *s = r / kg;
                    }
                }
            }
        }
        let means: Vec<f64> = (0..p)
            .map(|c| {
                kmat.col_as_slice(c)
                    .iter()
                    .zip(&self.alpha)
                    .map(|(a, b)| a * b)
                    .sum()
            })
            .collect();
        if n > 0 {
            solve_lower_triangular_in_place(self.chol.as_ref(), kmat.as_mut(), Par::Seq);
        }
        (0..p)
            .map(|c| {
                let q: f64 = kmat.col_as_slice(c).iter().map(|v| v * v).sum();
                let var = ((1.0 - q).max(0.0) + self.noise_var) * self.y_scale * self.y_scale;
                let mu = self.y_shift + self.y_scale * means[c];
                (f_star - mu) / var.sqrt()
            })
            .collect()
    }
}

/// A leaf's observations in model units: `ys = (y − shift)/scale` and the noise variance
/// divided by `scale²`.
pub(crate) struct ModelUnits {
    pub ys: Vec<f64>,
    pub noise_var: f64,
    pub shift: f64,
    pub scale: f64,
}

/// [`ModelUnits`] of `y` and `noise_var` (identity unless `standardize`, see [`scaling`]).
pub(crate) fn model_units(y: &[f64], standardize: bool, noise_var: f64) -> ModelUnits {
    let (shift, scale) = scaling(y, standardize);
    ModelUnits {
        ys: y.iter().map(|v| (v - shift) / scale).collect(),
        noise_var: noise_var / (scale * scale),
        shift,
        scale,
    }
}

/// `(shift, scale)` of `y`: `(0, 1)` unless standardising (then mean and sd, sd ≥ 1e-12).
pub(crate) fn scaling(y: &[f64], standardize: bool) -> (f64, f64) {
    if !standardize || y.len() < 2 {
        return (0.0, 1.0);
    }
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt().max(1e-12))
}
