//! Learning the decomposition of an additive GP (thesis §8.3; spec ch. 8 §2, ch. 6 §5.3).
//!
//! A structure is a label vector `z ∈ {0..M−1}^d`; group `A_m = {j : z_j = m}` and only
//! non-empty groups enter the model. Every component is a squared-exponential kernel
//! `s_m² exp(−½ Σ_{j∈A_m} l_j (x_j − x'_j)²)` with `l_j = 1/ℓ_j²` and the group's own noise
//! variance `σ_m²`; the GP's noise is `Σ_{m non-empty} σ_m²` ([C] layout, ch. 6 §1.5, ch. 8 §2.2).
//! [`StructureHypers`] holds `l` per input dimension (as [C] does, so a lengthscale travels with
//! its dimension when the sampler moves it) and `s_m²`, `σ_m²` per label.
//!
//! Learners:
//! - [`learn_structure_gibbs`]: collapsed Gibbs sampling over `z` with a Dirichlet prior (the
//!   "S-gibbs" protocol, ch. 8 §2.2 and ch. 6 §5.3), in [`gibbs`].
//! - [`learn_structure_and_hypers`]: the [C] alternation of per-group ML-II (given `z`) and Gibbs
//!   (given the hyperparameters), in [`search`].
//! - [`learn_structure_random`]: "S-random", the best of random (structure, hyperparameter)
//!   pairs by marginal likelihood (ch. 6 §5.3), in [`search`].
//!
//! [`fit_structure`] turns a learned structure into an [`AdditiveGp`].

pub mod gibbs;
pub mod search;

pub use gibbs::{
    gibbs_conditional, learn_structure_gibbs, GibbsCandidate, GibbsOptions, GibbsResult,
    NewGroupWeight,
};
pub use search::{
    fit_group_hypers, learn_structure_and_hypers, learn_structure_random, AlternationOptions,
    AlternationRound, GroupHyperFit, GroupMl2Options, RandomStructureResult, StructureFit,
};

use crate::additive::AdditiveGp;
use crate::cholesky::{factor_in_place_with_jitter, JitterPolicy};
use crate::error::{check_finite_mat, check_finite_vec, GpError, Result};
use crate::exact::FitOptions;
use crate::kernel::{Additive, SeArd};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, MatMut, MatRef, Par};
use serde::{Deserialize, Serialize};

/// `ln 2π`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Hyperparameters of the SE components of a structure ([C] layout, ch. 6 §5.3, ch. 8 §2.2).
///
/// The number of labels `M` is `signal_vars.len()` (= `noise_vars.len()`); the thesis and [C]
/// use `M = d`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StructureHypers {
    /// `l_j = 1/ℓ_j²` for every input dimension `j` (length `d`).
    pub inv_sq_lengthscales: Vec<f64>,
    /// `s_m²` for every label `m` (length `M`).
    pub signal_vars: Vec<f64>,
    /// `σ_m²` for every label `m` (length `M`); the model noise is the sum over non-empty labels.
    pub noise_vars: Vec<f64>,
}

impl StructureHypers {
    /// The same `1/ℓ²` for all `d` dimensions and the same `s²`, `σ²` for all `n_labels`
    /// labels. Fails on a non-positive `inv_sq_lengthscale` or `signal_var`, a negative
    /// `noise_var`, a non-finite value, `d = 0` or `n_labels = 0`.
    pub fn shared(
        d: usize,
        n_labels: usize,
        inv_sq_lengthscale: f64,
        signal_var: f64,
        noise_var: f64,
    ) -> Result<Self> {
        let h = Self {
            inv_sq_lengthscales: vec![inv_sq_lengthscale; d],
            signal_vars: vec![signal_var; n_labels],
            noise_vars: vec![noise_var; n_labels],
        };
        h.validate(d)?;
        Ok(h)
    }

    /// The SKL component settings of ch. 8 §2.2 [C]: `M = d` labels, `1/ℓ² = 50` ("bandwidth
    /// 0.1", ℓ ≈ 0.141, ch. 8 §9 item 21), `s_m² = 5` and noise variance `1e-4` per component.
    pub fn skl(d: usize) -> Result<Self> {
        Self::shared(d, d, 50.0, 5.0, 1e-4)
    }

    /// Input dimension `d`.
    pub fn dim(&self) -> usize {
        self.inv_sq_lengthscales.len()
    }

    /// Number of labels `M`.
    pub fn n_labels(&self) -> usize {
        self.signal_vars.len()
    }

    /// Checks lengths against `d` and the values (positive `l_j`, `s_m²`; non-negative `σ_m²`;
    /// all finite).
    pub fn validate(&self, d: usize) -> Result<()> {
        if d == 0 {
            return Err(GpError::InvalidArgument {
                what: "StructureHypers",
                reason: "need at least one input dimension".into(),
            });
        }
        if self.inv_sq_lengthscales.len() != d {
            return Err(GpError::DimensionMismatch {
                what: "StructureHypers::inv_sq_lengthscales (one per input dimension)",
                expected: d,
                got: self.inv_sq_lengthscales.len(),
            });
        }
        let m = self.signal_vars.len();
        if m == 0 {
            return Err(GpError::InvalidArgument {
                what: "StructureHypers",
                reason: "need at least one label".into(),
            });
        }
        if self.noise_vars.len() != m {
            return Err(GpError::DimensionMismatch {
                what: "StructureHypers::noise_vars (one per label, like signal_vars)",
                expected: m,
                got: self.noise_vars.len(),
            });
        }
        let positive = |name: &str, i: usize, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(GpError::InvalidHyperparameter {
                    name: format!("{name}[{i}]"),
                    value: v,
                    reason: "must be positive and finite",
                })
            }
        };
        for (j, &v) in self.inv_sq_lengthscales.iter().enumerate() {
            positive("inv_sq_lengthscales", j, v)?;
        }
        for (l, &v) in self.signal_vars.iter().enumerate() {
            positive("signal_vars", l, v)?;
        }
        for (l, &v) in self.noise_vars.iter().enumerate() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(GpError::InvalidHyperparameter {
                    name: format!("noise_vars[{l}]"),
                    value: v,
                    reason: "must be finite and non-negative",
                });
            }
        }
        Ok(())
    }

    /// Total noise `Σ_{m non-empty in z} σ_m²`.
    pub fn total_noise(&self, z: &[usize]) -> f64 {
        occupied_labels(z).iter().map(|&m| self.noise_vars[m]).sum()
    }
}

/// Box bounds (natural log, unit-cube inputs) on the per-group hyperparameters (ch. 6 §5.3 [C]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StructureBounds {
    /// Bounds on `log(1/ℓ²)`: `[0, 10]` [C].
    pub log_inv_sq_lengthscale: (f64, f64),
    /// Bounds on `log s_m²`: `[−5, 2]` [C].
    pub log_signal_var: (f64, f64),
    /// Bounds on `log σ_m²`: `[−10, 1]` [C].
    pub log_noise_var: (f64, f64),
}

impl Default for StructureBounds {
    fn default() -> Self {
        Self {
            log_inv_sq_lengthscale: (0.0, 10.0),
            log_signal_var: (-5.0, 2.0),
            log_noise_var: (-10.0, 1.0),
        }
    }
}

impl StructureBounds {
    /// Checks that every bound is finite with `lo < hi`.
    pub fn validate(&self) -> Result<()> {
        for (what, (lo, hi)) in [
            (
                "StructureBounds::log_inv_sq_lengthscale",
                self.log_inv_sq_lengthscale,
            ),
            ("StructureBounds::log_signal_var", self.log_signal_var),
            ("StructureBounds::log_noise_var", self.log_noise_var),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(GpError::InvalidArgument {
                    what,
                    reason: format!("({lo}, {hi}) must be finite with lo < hi"),
                });
            }
        }
        Ok(())
    }

    /// The per-group box `[log(1/ℓ²), log s², log σ²]`, in that order.
    pub fn per_group(&self) -> [(f64, f64); 3] {
        [
            self.log_inv_sq_lengthscale,
            self.log_signal_var,
            self.log_noise_var,
        ]
    }

    /// The same box as [`SeArd`] log-parameter bounds `[log s², log ℓ_1..ℓ_k]` for a group of
    /// `k` dims (`log ℓ = −½ log(1/ℓ²)`).
    pub fn se_bounds(&self, k: usize) -> Vec<(f64, f64)> {
        let (lo, hi) = self.log_inv_sq_lengthscale;
        let mut b = vec![self.log_signal_var];
        b.extend(std::iter::repeat_n((-0.5 * hi, -0.5 * lo), k));
        b
    }
}

/// The labels that hold at least one dimension, ascending.
pub fn occupied_labels(z: &[usize]) -> Vec<usize> {
    let mut l = z.to_vec();
    l.sort_unstable();
    l.dedup();
    l
}

/// The non-empty groups of `z` in ascending label order, each with its dims ascending.
pub fn groups_from_labels(z: &[usize]) -> Vec<Vec<usize>> {
    occupied_labels(z)
        .into_iter()
        .map(|m| (0..z.len()).filter(|&j| z[j] == m).collect())
        .collect()
}

/// `z` relabelled by order of first appearance (`[2, 2, 0, 1]` → `[0, 0, 1, 2]`): equal for
/// two label vectors exactly when they describe the same partition.
pub fn canonical_labels(z: &[usize]) -> Vec<usize> {
    let mut map: Vec<(usize, usize)> = Vec::new();
    z.iter()
        .map(|&m| match map.iter().find(|(old, _)| *old == m) {
            Some(&(_, new)) => new,
            None => {
                let new = map.len();
                map.push((m, new));
                new
            }
        })
        .collect()
}

/// Whether two label vectors describe the same partition of the dimensions (labels are
/// arbitrary).
pub fn same_partition(a: &[usize], b: &[usize]) -> bool {
    a.len() == b.len() && canonical_labels(a) == canonical_labels(b)
}

/// Checks a label vector: length `d`, every label `< n_labels`.
pub(crate) fn check_labels(z: &[usize], d: usize, n_labels: usize) -> Result<()> {
    if z.len() != d {
        return Err(GpError::DimensionMismatch {
            what: "structure labels z (one per input dimension)",
            expected: d,
            got: z.len(),
        });
    }
    if let Some(j) = z.iter().position(|&m| m >= n_labels) {
        return Err(GpError::InvalidArgument {
            what: "structure labels z",
            reason: format!("z[{j}] = {} but there are only {n_labels} labels", z[j]),
        });
    }
    Ok(())
}

/// Checks the data: `n ≥ 1`, `y.len() = n`, all finite.
pub(crate) fn check_data(x: MatRef<'_, f64>, y: &[f64]) -> Result<()> {
    if y.len() != x.nrows() {
        return Err(GpError::DimensionMismatch {
            what: "y (one observation per row of X)",
            expected: x.nrows(),
            got: y.len(),
        });
    }
    if x.nrows() == 0 {
        return Err(GpError::NoData);
    }
    if x.ncols() == 0 {
        return Err(GpError::InvalidArgument {
            what: "X",
            reason: "need at least one input dimension".into(),
        });
    }
    check_finite_mat("X", x)?;
    check_finite_vec("y", y)
}

/// The mutable column `c` of a column-contiguous matrix view as a slice.
pub(crate) fn col_mut(m: MatMut<'_, f64>, c: usize) -> &mut [f64] {
    m.col_mut(c)
        .try_as_col_major_mut()
        .expect("owned faer matrices are column-contiguous")
        .as_slice_mut()
}

/// Writes the lower triangle (diagonal included) of `s² exp(−½ Σ_{i∈dims} l_i (x_ri − x_ci)²)`
/// into `out` (`x` owned, so its columns are contiguous).
pub(crate) fn group_gram_lower(
    x: &Mat<f64>,
    dims: &[usize],
    inv_sq_l: &[f64],
    signal_var: f64,
    mut out: MatMut<'_, f64>,
) {
    let n = x.nrows();
    for c in 0..n {
        col_mut(out.as_mut(), c)[c..].fill(0.0);
    }
    for &i in dims {
        let col = x.col_as_slice(i);
        let l = inv_sq_l[i];
        for c in 0..n {
            let xc = col[c];
            let o = &mut col_mut(out.as_mut(), c)[c..];
            for (o, &xr) in o.iter_mut().zip(&col[c..]) {
                let t = xr - xc;
                *o += l * t * t;
            }
        }
    }
    for c in 0..n {
        for o in &mut col_mut(out.as_mut(), c)[c..] {
            *o = signal_var * (-0.5 * *o).exp();
        }
    }
}

/// Lower triangle of the noise-free additive Gram of `z` (a sum of [`group_gram_lower`]s).
pub(crate) fn additive_gram_lower(x: &Mat<f64>, z: &[usize], hypers: &StructureHypers) -> Mat<f64> {
    let n = x.nrows();
    let mut k = Mat::<f64>::zeros(n, n);
    let mut g = Mat::<f64>::zeros(n, n);
    for (m, dims) in occupied_labels(z).into_iter().zip(groups_from_labels(z)) {
        group_gram_lower(
            x,
            &dims,
            &hypers.inv_sq_lengthscales,
            hypers.signal_vars[m],
            g.as_mut(),
        );
        for c in 0..n {
            let gc = &g.col_as_slice(c)[c..];
            for (o, &v) in k.col_as_slice_mut(c)[c..].iter_mut().zip(gc) {
                *o += v;
            }
        }
    }
    k
}

/// `log p(y) = −½ yᵀK⁻¹y − ½ log|K| − (n/2) log 2π` for the lower triangle in `gram` (which is
/// overwritten by its factor). `refill` rewrites the original lower triangle before a jitter
/// retry. A matrix that stays non-positive-definite gives [`GpError::NotPositiveDefinite`].
pub(crate) fn loglik_in_place(
    gram: &mut Mat<f64>,
    y: &[f64],
    policy: &JitterPolicy,
    refill: impl FnMut(MatMut<'_, f64>),
    rhs: &mut Mat<f64>,
) -> Result<f64> {
    factor_in_place_with_jitter(gram.as_mut(), policy, "additive structure Gram", refill)?;
    let n = y.len();
    rhs.col_as_slice_mut(0).copy_from_slice(y);
    solve_lower_triangular_in_place(gram.as_ref(), rhs.as_mut(), Par::Seq);
    let quad: f64 = rhs.col_as_slice(0).iter().map(|v| v * v).sum();
    let half_logdet: f64 = (0..n).map(|i| gram[(i, i)].ln()).sum();
    Ok(-0.5 * quad - half_logdet - 0.5 * n as f64 * LN_2PI)
}

/// Data log-likelihood `log p(y | X, z)` of the additive SE GP that `z` and `hypers` define
/// (thesis eq. 8.3), computed directly from a freshly built Gram matrix.
pub fn structure_log_likelihood(
    x: MatRef<'_, f64>,
    y: &[f64],
    z: &[usize],
    hypers: &StructureHypers,
    jitter: JitterPolicy,
) -> Result<f64> {
    check_data(x, y)?;
    let d = x.ncols();
    hypers.validate(d)?;
    check_labels(z, d, hypers.n_labels())?;
    jitter.validate()?;
    let x = x.to_owned();
    let noise = hypers.total_noise(z);
    let base = additive_gram_lower(&x, z, hypers);
    let refill = |mut dst: MatMut<'_, f64>| {
        dst.copy_from(base.as_ref());
        for i in 0..dst.nrows() {
            dst[(i, i)] += noise;
        }
    };
    let mut gram = Mat::zeros(y.len(), y.len());
    refill(gram.as_mut());
    let mut rhs = Mat::zeros(y.len(), 1);
    loglik_in_place(&mut gram, y, &jitter, refill, &mut rhs)
}

/// The [`AdditiveGp`] of a structure: one [`SeArd`] component per non-empty group (ascending
/// label order, dims ascending) with `s_m²`, lengthscales `ℓ_j = 1/√l_j` and the [C] bounds of
/// [`StructureBounds::default`], and group noise `σ_m²`.
pub fn fit_structure(
    x: MatRef<'_, f64>,
    y: &[f64],
    z: &[usize],
    hypers: &StructureHypers,
    opts: FitOptions,
) -> Result<AdditiveGp<SeArd>> {
    let d = x.ncols();
    hypers.validate(d)?;
    check_labels(z, d, hypers.n_labels())?;
    let labels = occupied_labels(z);
    let groups = groups_from_labels(z);
    let bounds = StructureBounds::default();
    let components = labels
        .iter()
        .zip(&groups)
        .map(|(&m, dims)| {
            let ls = dims
                .iter()
                .map(|&j| 1.0 / hypers.inv_sq_lengthscales[j].sqrt())
                .collect();
            SeArd::new(hypers.signal_vars[m], ls)?.with_bounds(bounds.se_bounds(dims.len()))
        })
        .collect::<Result<Vec<_>>>()?;
    let noise = labels.iter().map(|&m| hypers.noise_vars[m]).collect();
    AdditiveGp::fit(Additive::new(groups, components)?, x, y, noise, opts)
}

#[cfg(test)]
mod tests;
