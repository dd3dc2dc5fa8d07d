//! The random Fourier feature map, plain or additive (ch. 6 §1.6 and §5.2, ch. 8 §1.4).

use super::spectral::{SpectralDensity, SpectralKernel};
use crate::error::{GpError, Result};
use crate::feature_gp::{check_point, FeatureMap};
use crate::kernel::{Additive, AnyKernel, Kernel, SeArd};
use faer::linalg::matmul::matmul;
use faer::prelude::ReborrowMut;
use faer::{Accum, Mat, MatMut, MatRef};
use rand::Rng;
use std::f64::consts::PI;
use std::ops::Range;

/// Bound on `rows × features` of the scratch projection matrix in the batched evaluators
/// (8 MiB of f64).
const BATCH_ENTRIES: usize = 1 << 20;

/// The features of one group: `φ_i(x) = amplitude · cos(ω_iᵀ x_{dims} + c_i)` for
/// `i ∈ offset..offset + D_m`.
#[derive(Debug, Clone)]
pub(super) struct FeatureBlock {
    /// Input dimensions `A_m` the block acts on.
    pub(super) dims: Vec<usize>,
    /// The group's spectral density.
    pub(super) spectrum: SpectralDensity,
    /// Index of the block's first feature in the full feature vector.
    pub(super) offset: usize,
    /// Frequencies, `D_m × |A_m|`.
    pub(super) omega: Mat<f64>,
    /// Phases `c_i ~ U[0, 2π]`.
    pub(super) phase: Vec<f64>,
    /// `sqrt(2 s_m² / D_m)`.
    pub(super) amplitude: f64,
}

impl FeatureBlock {
    pub(super) fn len(&self) -> usize {
        self.phase.len()
    }

    /// `ω_iᵀ x_{A_m} + c_i` for a full-length `x`.
    #[inline]
    pub(super) fn argument(&self, i: usize, x: &[f64]) -> f64 {
        let mut s = self.phase[i];
        for (k, &dim) in self.dims.iter().enumerate() {
            s += self.omega[(i, k)] * x[dim];
        }
        s
    }

    /// Writes `P = X_{A_m} Ω_mᵀ + c` (rows × D_m) for the rows of `xs` into `dst`, as one GEMM.
    fn project_into(&self, xs: MatRef<'_, f64>, mut dst: MatMut<'_, f64>) {
        let sub = Mat::from_fn(xs.nrows(), self.dims.len(), |i, k| xs[(i, self.dims[k])]);
        matmul(
            dst.rb_mut(),
            Accum::Replace,
            sub.as_ref(),
            self.omega.transpose(),
            1.0,
            faer::get_global_parallelism(),
        );
        for (i, &c) in self.phase.iter().enumerate() {
            for v in dst.rb_mut().col_mut(i).iter_mut() {
                *v += c;
            }
        }
    }

    /// Adds `Σ_{i ∈ B_m} a_i φ_i(x_r)` for every row `x_r` of `xs` into `out`, in row chunks.
    pub(super) fn accumulate_values(&self, weights: &[f64], xs: MatRef<'_, f64>, out: &mut [f64]) {
        let w = &weights[self.offset..self.offset + self.len()];
        let chunk = (BATCH_ENTRIES / self.len().max(1)).max(1);
        let mut start = 0;
        while start < xs.nrows() {
            let rows = chunk.min(xs.nrows() - start);
            let mut p = Mat::<f64>::zeros(rows, self.len());
            self.project_into(xs.subrows(start, rows), p.as_mut());
            for (i, &wi) in w.iter().enumerate() {
                let aw = self.amplitude * wi;
                for (o, &arg) in out[start..start + rows].iter_mut().zip(p.col_as_slice(i)) {
                    *o += aw * arg.cos();
                }
            }
            start += rows;
        }
    }
}

/// Random Fourier features `φ_i(x) = sqrt(2 s_m²/D_m) cos(ω_iᵀ x_{A_m} + c_i)` (ch. 6 §1.6,
/// ch. 8 §1.4).
///
/// A plain kernel has one group covering all dimensions (`D_1 = D`). An additive kernel has one
/// block of `D_m` features per group `A_m`, each acting on that group's sub-vector with
/// amplitude `sqrt(2 s_m²/D_m)`, so that `φ(x)ᵀφ(x') ≈ Σ_m k_m(x_{A_m}, x'_{A_m})`. (Ch. 6 §5.2
/// writes `D_total` in the amplitude; with `D_m` features per group that would scale each
/// component by `D_m/D_total`, so we follow ch. 8 §1.4's `D_m`.)
///
/// Feature order: block by block in group order; frequencies then phase per feature, drawn in
/// that order from the given RNG.
#[derive(Debug, Clone)]
pub struct RandomFourierFeatures {
    pub(super) dim: usize,
    pub(super) n_features: usize,
    pub(super) blocks: Vec<FeatureBlock>,
}

impl RandomFourierFeatures {
    /// `n_features` features of one stationary kernel acting on all `spectrum.dim()` inputs.
    pub fn new<R: Rng + ?Sized>(
        spectrum: SpectralDensity,
        n_features: usize,
        rng: &mut R,
    ) -> Result<Self> {
        if spectrum.dim() == 0 {
            return Err(GpError::InvalidArgument {
                what: "spectral density",
                reason: "the kernel acts on no dimension (empty lengthscales/rates)".into(),
            });
        }
        let groups = vec![(0..spectrum.dim()).collect()];
        Self::additive_with_counts(groups, vec![spectrum], &[n_features], rng)
    }

    /// SE-ARD features: `ω ~ N(0, diag(ℓ⁻²))`.
    pub fn se_ard<R: Rng + ?Sized>(
        signal_var: f64,
        lengthscales: &[f64],
        n_features: usize,
        rng: &mut R,
    ) -> Result<Self> {
        let spectrum = SpectralDensity::SquaredExponential {
            signal_var,
            lengthscales: lengthscales.to_vec(),
        };
        Self::new(spectrum, n_features, rng)
    }

    /// SE-ARD features for an [`SeArd`] kernel.
    pub fn from_se_ard<R: Rng + ?Sized>(
        kernel: &SeArd,
        n_features: usize,
        rng: &mut R,
    ) -> Result<Self> {
        Self::se_ard(kernel.signal_var, &kernel.lengthscales, n_features, rng)
    }

    /// Features for any kernel with a spectral density (SE-ARD, Matérn 3/2 and 5/2, Laplace).
    pub fn from_kernel<K: SpectralKernel, R: Rng + ?Sized>(
        kernel: &K,
        n_features: usize,
        rng: &mut R,
    ) -> Result<Self> {
        Self::new(kernel.spectral_density()?, n_features, rng)
    }

    /// Features for an [`Additive`] kernel: its groups and per-group densities, with
    /// `⌈n_features_total/M⌉` features per group (see [`RandomFourierFeatures::additive`]).
    pub fn from_additive<K: SpectralKernel + Kernel, R: Rng + ?Sized>(
        kernel: &Additive<K>,
        n_features_total: usize,
        rng: &mut R,
    ) -> Result<Self> {
        let components = kernel
            .components()
            .iter()
            .map(SpectralKernel::spectral_density)
            .collect::<Result<Vec<_>>>()?;
        Self::additive(kernel.groups().to_vec(), components, n_features_total, rng)
    }

    /// Features for an [`AnyKernel`]: an additive variant goes through
    /// [`RandomFourierFeatures::from_additive`] (`n_features` is then the total), any other
    /// through [`RandomFourierFeatures::from_kernel`].
    pub fn from_any_kernel<R: Rng + ?Sized>(
        kernel: &AnyKernel,
        n_features: usize,
        rng: &mut R,
    ) -> Result<Self> {
        match kernel {
            AnyKernel::Additive(add) => Self::from_additive(add, n_features, rng),
            other => Self::from_kernel(other, n_features, rng),
        }
    }

    /// Matérn-ν ARD features (`ν ∈ {0.5, 1.5, 2.5}`): multivariate Student-t frequencies with
    /// `2ν` degrees of freedom scaled by `1/ℓ`.
    pub fn matern<R: Rng + ?Sized>(
        nu: f64,
        signal_var: f64,
        lengthscales: &[f64],
        n_features: usize,
        rng: &mut R,
    ) -> Result<Self> {
        let spectrum = SpectralDensity::Matern {
            nu,
            signal_var,
            lengthscales: lengthscales.to_vec(),
        };
        Self::new(spectrum, n_features, rng)
    }

    /// Product-Laplace features `s² exp(−Σ λ_j|Δ_j|)`: independent `ω_j ~ Cauchy(0, λ_j)`.
    pub fn laplace<R: Rng + ?Sized>(
        signal_var: f64,
        rates: &[f64],
        n_features: usize,
        rng: &mut R,
    ) -> Result<Self> {
        let spectrum = SpectralDensity::Laplace {
            signal_var,
            rates: rates.to_vec(),
        };
        Self::new(spectrum, n_features, rng)
    }

    /// Features for the additive kernel `Σ_m k_m(x_{A_m}, x'_{A_m})`: `⌈n_features_total/M⌉`
    /// features per group, as the \[C\] code of ch. 6 §5.2 splits them (so the total is
    /// `M·⌈D/M⌉ ≥ D`). `groups` must be disjoint, non-empty and cover `0..d`; `components[m]`
    /// acts on `groups[m]` (its dimension must equal the group size).
    pub fn additive<R: Rng + ?Sized>(
        groups: Vec<Vec<usize>>,
        components: Vec<SpectralDensity>,
        n_features_total: usize,
        rng: &mut R,
    ) -> Result<Self> {
        if groups.is_empty() {
            return Err(GpError::InvalidArgument {
                what: "groups",
                reason: "an additive kernel needs at least one group".into(),
            });
        }
        let per_group = n_features_total.div_ceil(groups.len());
        let counts = vec![per_group; groups.len()];
        Self::additive_with_counts(groups, components, &counts, rng)
    }

    /// Like [`RandomFourierFeatures::additive`] with an explicit number of features per group.
    pub fn additive_with_counts<R: Rng + ?Sized>(
        groups: Vec<Vec<usize>>,
        components: Vec<SpectralDensity>,
        counts: &[usize],
        rng: &mut R,
    ) -> Result<Self> {
        let dim = validate_groups(&groups)?;
        for (len, what) in [
            (components.len(), "number of components vs groups"),
            (counts.len(), "number of feature counts vs groups"),
        ] {
            if len != groups.len() {
                return Err(GpError::DimensionMismatch {
                    what,
                    expected: groups.len(),
                    got: len,
                });
            }
        }
        for (m, (c, g)) in components.iter().zip(&groups).enumerate() {
            c.validate(m)?;
            if c.dim() != g.len() {
                return Err(GpError::InvalidArgument {
                    what: "components",
                    reason: format!(
                        "component {m} has {} scales but group {m} has {} dimensions",
                        c.dim(),
                        g.len()
                    ),
                });
            }
        }
        if let Some(m) = counts.iter().position(|&c| c == 0) {
            return Err(GpError::InvalidArgument {
                what: "n_features",
                reason: format!("group {m} would get no features (D = 0)"),
            });
        }
        let mut blocks = Vec::with_capacity(groups.len());
        let mut offset = 0;
        for ((dims, spectrum), &count) in groups.into_iter().zip(components).zip(counts) {
            let k = dims.len();
            let mut omega = Mat::<f64>::zeros(count, k);
            let mut phase = Vec::with_capacity(count);
            let mut w = vec![0.0; k];
            for i in 0..count {
                spectrum.sample_frequency(rng, &mut w);
                for (j, &v) in w.iter().enumerate() {
                    omega[(i, j)] = v;
                }
                phase.push(2.0 * PI * rng.random::<f64>());
            }
            let amplitude = (2.0 * spectrum.signal_var() / count as f64).sqrt();
            blocks.push(FeatureBlock {
                dims,
                spectrum,
                offset,
                omega,
                phase,
                amplitude,
            });
            offset += count;
        }
        Ok(Self {
            dim,
            n_features: offset,
            blocks,
        })
    }

    /// Number of groups `M` (1 for a non-additive kernel).
    pub fn n_groups(&self) -> usize {
        self.blocks.len()
    }

    /// Input dimensions `A_m` of group `m`. Panics if `m ≥ n_groups()`.
    pub fn group(&self, m: usize) -> &[usize] {
        &self.blocks[m].dims
    }

    /// Feature indices `B_m` of group `m`. Panics if `m ≥ n_groups()`.
    pub fn feature_range(&self, m: usize) -> Range<usize> {
        let b = &self.blocks[m];
        b.offset..b.offset + b.len()
    }

    /// Frequencies of group `m` (`D_m × |A_m|`, row `i` is `ω_i` on the group's dimensions).
    pub fn frequencies(&self, m: usize) -> MatRef<'_, f64> {
        self.blocks[m].omega.as_ref()
    }

    /// Phases `c_i` of group `m`.
    pub fn phases(&self, m: usize) -> &[f64] {
        &self.blocks[m].phase
    }

    /// Amplitude `sqrt(2 s_m²/D_m)` of group `m`'s features.
    pub fn amplitude(&self, m: usize) -> f64 {
        self.blocks[m].amplitude
    }

    /// Spectral density of group `m`.
    pub fn spectrum(&self, m: usize) -> &SpectralDensity {
        &self.blocks[m].spectrum
    }

    /// The kernel the features approximate, `Σ_m k_m(a_{A_m}, b_{A_m})`, at full-length points
    /// (closed form, no features involved). Fails on a wrong length or non-finite entry.
    pub fn target_kernel(&self, a: &[f64], b: &[f64]) -> Result<f64> {
        check_point("a", a, self.dim)?;
        check_point("b", b, self.dim)?;
        let mut total = 0.0;
        for blk in &self.blocks {
            let pa: Vec<f64> = blk.dims.iter().map(|&j| a[j]).collect();
            let pb: Vec<f64> = blk.dims.iter().map(|&j| b[j]).collect();
            total += blk.spectrum.kernel_value(&pa, &pb);
        }
        Ok(total)
    }
}

/// Checks that `groups` is a partition of `0..d` into non-empty groups and returns `d`.
fn validate_groups(groups: &[Vec<usize>]) -> Result<usize> {
    let d: usize = groups.iter().map(Vec::len).sum();
    let mut seen = vec![false; d];
    for (m, g) in groups.iter().enumerate() {
        if g.is_empty() {
            return Err(GpError::InvalidArgument {
                what: "groups",
                reason: format!("group {m} is empty"),
            });
        }
        for &j in g {
            if j >= d || seen[j] {
                return Err(GpError::InvalidArgument {
                    what: "groups",
                    reason: format!(
                        "dimension {j} in group {m} is out of range 0..{d} or appears twice \
                         (groups must be disjoint and cover 0..d)"
                    ),
                });
            }
            seen[j] = true;
        }
    }
    Ok(d)
}

impl FeatureMap for RandomFourierFeatures {
    fn dim(&self) -> usize {
        self.dim
    }

    fn n_features(&self) -> usize {
        self.n_features
    }

    fn features(&self, x: &[f64], phi: &mut [f64]) {
        for blk in &self.blocks {
            for i in 0..blk.len() {
                phi[blk.offset + i] = blk.amplitude * blk.argument(i, x).cos();
            }
        }
    }

    /// `∂φ_i/∂x_j = −amp · sin(ω_iᵀx + c_i) ω_ij` for `j` in the feature's group, 0 elsewhere.
    fn features_jacobian(&self, x: &[f64], phi: &mut [f64], jac: &mut [f64]) {
        let d = self.dim;
        jac.fill(0.0);
        for blk in &self.blocks {
            for i in 0..blk.len() {
                let (s, c) = blk.argument(i, x).sin_cos();
                let row = blk.offset + i;
                phi[row] = blk.amplitude * c;
                for (k, &dim) in blk.dims.iter().enumerate() {
                    jac[row * d + dim] = -blk.amplitude * s * blk.omega[(i, k)];
                }
            }
        }
    }

    /// One GEMM `X_{A_m} Ω_mᵀ` per group into its column block, then `amp · cos(· + c)`.
    fn feature_matrix(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let n = x.nrows();
        let mut out = Mat::<f64>::zeros(n, self.n_features);
        for blk in &self.blocks {
            let mut dst = out.as_mut().submatrix_mut(0, blk.offset, n, blk.len());
            blk.project_into(x, dst.rb_mut());
            for i in 0..blk.len() {
                for v in dst.rb_mut().col_mut(i).iter_mut() {
                    *v = blk.amplitude * v.cos();
                }
            }
        }
        out
    }
}
