//! The additive GP with component posteriors (thesis ch. 6 §1.5, ch. 8 §1.2).
//!
//! `f(x) = Σ_m f^{(m)}(x_{A_m})` with independent `f^{(m)} ~ GP(0, k^{(m)})`. Everything is one
//! [`ExactGp`] on the sum kernel [`Additive`]; a component posterior reuses the full factor
//! `L Lᵀ = K_y` of that GP:
//! `μ^{(m)}(x) = k^{(m)}(x, X) K_y⁻¹ y`,
//! `v^{(m)}(x) = k^{(m)}(x, x) − k^{(m)}(x, X) K_y⁻¹ k^{(m)}(X, x)`.
//!
//! [C] Each group carries its own noise variance `σ_m²`; the GP's noise is their sum
//! `Σ_m σ_m²`, and a component's noisy variance is `v^{(m)} + σ_m²` (ch. 6 §1.5).
//!
//! Conventions: component queries take either the sub-vector `x_sub = x[A_m]`
//! ([`AdditiveGp::predict_component`], the [`AdditiveSurrogate`] convention, for acquisitions
//! that optimise a group over its sub-box) or a full-length point
//! ([`AdditiveGp::predict_component_full`]). Component means have no output offset: with
//! standardisation on, `Σ_m μ^{(m)}(x) = μ(x) − mean(y)`; without it (the default) the
//! component means sum to the full mean.

use crate::error::{check_finite_mat, check_finite_vec, GpError, Result};
use crate::exact::{ExactGp, FitOptions, PREDICT_CHUNK};
use crate::kernel::{Additive, Kernel};
use crate::surrogate::{AdditiveSurrogate, Surrogate};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef};
use rayon::prelude::*;

/// Columns per parallel task when filling a component cross-covariance block (a fixed size,
/// so results do not depend on the thread count).
const CROSS_TASK_COLS: usize = 256;

/// An exact additive GP with per-group noise variances and component posteriors (ch. 6 §1.5).
#[derive(Debug, Clone)]
pub struct AdditiveGp<K: Kernel> {
    gp: ExactGp<Additive<K>>,
    /// `σ_m²` per group, model units (as passed to [`AdditiveGp::fit`]).
    group_noise_vars: Vec<f64>,
    /// Training inputs restricted to each group's columns (n × |A_m|), for batched component
    /// cross-covariances.
    x_sub: Vec<Mat<f64>>,
}

fn check_group_noise(kernel_groups: usize, noise: &[f64]) -> Result<()> {
    if noise.len() != kernel_groups {
        return Err(GpError::DimensionMismatch {
            what: "group_noise_vars (one per group)",
            expected: kernel_groups,
            got: noise.len(),
        });
    }
    for (m, &v) in noise.iter().enumerate() {
        if !(v.is_finite() && v >= 0.0) {
            return Err(GpError::InvalidHyperparameter {
                name: format!("group_noise_vars[{m}]"),
                value: v,
                reason: "group noise variance must be finite and non-negative",
            });
        }
    }
    Ok(())
}

impl<K: Kernel> AdditiveGp<K> {
    /// Fits the additive GP to the rows of `x` (n×d) and `y`, with noise variance
    /// `group_noise_vars[m]` attributed to group `m` and total noise `Σ_m σ_m²` (ch. 6 §1.5 [C]).
    ///
    /// Noise variances are in model units like [`ExactGp::fit`]'s (the units of `y` unless
    /// `opts.standardize`). Errors: [`GpError::DimensionMismatch`] for a wrong number of noise
    /// variances, [`GpError::InvalidHyperparameter`] naming a negative or non-finite one, and
    /// everything [`ExactGp::fit`] reports (sizes, NaN/∞ in `x` or `y`, non-PD Gram).
    pub fn fit(
        kernel: Additive<K>,
        x: MatRef<'_, f64>,
        y: &[f64],
        group_noise_vars: Vec<f64>,
        opts: FitOptions,
    ) -> Result<Self> {
        check_group_noise(kernel.n_groups(), &group_noise_vars)?;
        let total: f64 = group_noise_vars.iter().sum();
        let gp = ExactGp::fit(kernel, x, y, total, opts)?;
        let x_sub = (0..gp.kernel().n_groups())
            .map(|m| gp.kernel().project_rows(m, gp.x()))
            .collect();
        Ok(Self {
            gp,
            group_noise_vars,
            x_sub,
        })
    }

    /// The underlying exact GP on the sum kernel (its noise is the total `Σ_m σ_m²`).
    pub fn exact(&self) -> &ExactGp<Additive<K>> {
        &self.gp
    }

    /// The additive kernel.
    pub fn kernel(&self) -> &Additive<K> {
        self.gp.kernel()
    }

    /// Number of groups `M`.
    pub fn n_groups(&self) -> usize {
        self.kernel().n_groups()
    }

    /// The groups `A_1..A_M`.
    pub fn groups(&self) -> &[Vec<usize>] {
        self.kernel().groups()
    }

    /// Per-group noise variances `σ_m²` in model units (as passed to [`AdditiveGp::fit`]).
    pub fn group_noise_vars(&self) -> &[f64] {
        &self.group_noise_vars
    }

    /// `σ_m²` of group `m` in the units of `y²` (its share of [`Surrogate::noise_var`]).
    pub fn component_noise_var(&self, m: usize) -> Result<f64> {
        self.check_group(m)?;
        let s = self.gp.scaling().scale;
        Ok(self.group_noise_vars[m] * s * s)
    }

    /// Component `m`'s posterior mean and latent variance at the sub-vector `x_sub = x[A_m]`
    /// (length `|A_m|`, coordinates in the group's order), in the units of `y`.
    pub fn predict_component(&self, m: usize, x_sub: &[f64]) -> Result<(f64, f64)> {
        let x = self.embed(m, x_sub)?;
        self.predict_component_full(m, &x)
    }

    /// Component `m`'s posterior mean and latent variance at the full-length point `x`
    /// (only the coordinates in `A_m` matter).
    pub fn predict_component_full(&self, m: usize, x: &[f64]) -> Result<(f64, f64)> {
        self.check_group(m)?;
        let kernel = self.kernel();
        let prior = if x.len() == self.gp.dim() {
            kernel.diag_component(m, x)
        } else {
            0.0 // the hook reports the length mismatch
        };
        self.gp
            .predict_component(x, |xi, xq| kernel.eval_component(m, xi, xq), prior)
    }

    /// [`AdditiveGp::predict_component`] with gradients in `x_sub`: writes `∂μ^{(m)}/∂x_sub`
    /// into `dmean` and `∂v^{(m)}/∂x_sub` into `dvar` (each of length `|A_m|`).
    pub fn predict_component_grad(
        &self,
        m: usize,
        x_sub: &[f64],
        dmean: &mut [f64],
        dvar: &mut [f64],
    ) -> Result<(f64, f64)> {
        let x = self.embed(m, x_sub)?;
        let k = self.groups()[m].len();
        for (what, len) in [("dmean", dmean.len()), ("dvar", dvar.len())] {
            if len != k {
                return Err(GpError::DimensionMismatch {
                    what,
                    expected: k,
                    got: len,
                });
            }
        }
        let d = self.gp.dim();
        let (mut gm, mut gv) = (vec![0.0; d], vec![0.0; d]);
        let out = self.predict_component_full_grad(m, &x, &mut gm, &mut gv)?;
        for (o, &i) in self.groups()[m].iter().enumerate() {
            dmean[o] = gm[i];
            dvar[o] = gv[i];
        }
        Ok(out)
    }

    /// [`AdditiveGp::predict_component_full`] with full-length gradients (`dmean`, `dvar` of
    /// length `d`, zero outside `A_m`).
    pub fn predict_component_full_grad(
        &self,
        m: usize,
        x: &[f64],
        dmean: &mut [f64],
        dvar: &mut [f64],
    ) -> Result<(f64, f64)> {
        self.check_group(m)?;
        let kernel = self.kernel();
        let prior = if x.len() == self.gp.dim() {
            kernel.diag_component(m, x)
        } else {
            0.0
        };
        self.gp.predict_component_grad(
            x,
            |xq, xi, g| kernel.eval_component_grad_a(m, xq, xi, g),
            prior,
            dmean,
            dvar,
        )
    }

    /// Component `m`'s means and latent variances at the rows of `xs_sub` (p×|A_m|): one
    /// blocked triangular solve `L V = K^{(m)}(X, X*)` per chunk of
    /// [`PREDICT_CHUNK`] candidates, then `v^{(m)} = k^{(m)}_** − colsum(V²)` clamped at 0.
    pub fn predict_component_many(
        &self,
        m: usize,
        xs_sub: MatRef<'_, f64>,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        self.check_group(m)?;
        let k = self.groups()[m].len();
        if xs_sub.ncols() != k {
            return Err(GpError::DimensionMismatch {
                what: "columns of xs_sub (size of the group)",
                expected: k,
                got: xs_sub.ncols(),
            });
        }
        check_finite_mat("xs_sub", xs_sub)?;
        Ok(self.component_many_checked(m, xs_sub))
    }

    /// [`AdditiveGp::predict_component_many`] at the rows of full-length points `xs` (p×d).
    pub fn predict_component_many_full(
        &self,
        m: usize,
        xs: MatRef<'_, f64>,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        self.check_group(m)?;
        if xs.ncols() != self.gp.dim() {
            return Err(GpError::DimensionMismatch {
                what: "columns of query points xs (input dimension)",
                expected: self.gp.dim(),
                got: xs.ncols(),
            });
        }
        let sub = self.kernel().project_rows(m, xs);
        check_finite_mat("xs", sub.as_ref())?;
        Ok(self.component_many_checked(m, sub.as_ref()))
    }

    /// Appends one observation in O(n²) ([`ExactGp::append`]); the group noise variances and
    /// the output scaling stay as fitted. On error the GP is unchanged.
    pub fn append(&mut self, x: &[f64], y: f64) -> Result<()> {
        self.gp.append(x, y)?;
        let kernel = self.gp.kernel();
        for (m, sub) in self.x_sub.iter_mut().enumerate() {
            let row = kernel.project(m, x);
            let n = sub.nrows();
            *sub = Mat::from_fn(
                n + 1,
                row.len(),
                |i, j| {
                    if i < n {
                        sub[(i, j)]
                    } else {
                        row[j]
                    }
                },
            );
        }
        Ok(())
    }

    /// The batched component prediction on validated sub-vector rows.
    fn component_many_checked(&self, m: usize, xs_sub: MatRef<'_, f64>) -> (Vec<f64>, Vec<f64>) {
        let comp = self.kernel().component(m);
        let (n, p) = (self.gp.n(), xs_sub.nrows());
        let mut means = vec![0.0; p];
        let mut vars = vec![0.0; p];
        if p == 0 {
            return (means, vars);
        }
        let par = faer::get_global_parallelism();
        let chunk = PREDICT_CHUNK.min(p);
        let mut work = Mat::<f64>::zeros(n, chunk);
        let s = self.gp.scaling().scale;
        let train = self.x_sub[m].as_ref();
        let alpha = MatRef::from_column_major_slice(self.gp.alpha(), n, 1);
        let mut row = vec![0.0; xs_sub.ncols()];
        let mut start = 0;
        while start < p {
            let b = chunk.min(p - start);
            let xc = xs_sub.subrows(start, b);
            let mut kc = work.as_mut().subcols_mut(0, b);
            kc.rb_mut()
                .par_col_chunks_mut(CROSS_TASK_COLS)
                .enumerate()
                .for_each(|(t, block)| {
                    let cols = block.ncols();
                    comp.cross(train, xc.subrows(t * CROSS_TASK_COLS, cols), block);
                });
            matmul(
                MatMut::from_column_major_slice_mut(&mut means[start..start + b], b, 1),
                Accum::Replace,
                kc.rb().transpose(),
                alpha,
                s,
                par,
            );
            solve_lower_triangular_in_place(self.gp.chol(), kc.rb_mut(), par);
            for (j, var) in vars[start..start + b].iter_mut().enumerate() {
                for (c, v) in row.iter_mut().enumerate() {
                    *v = xc[(j, c)];
                }
                let prior = comp.diag(&row);
                *var = s * s * (prior - kc.rb().col(j).squared_norm_l2()).max(0.0);
            }
            start += b;
        }
        (means, vars)
    }

    fn check_group(&self, m: usize) -> Result<()> {
        if m >= self.n_groups() {
            return Err(GpError::InvalidArgument {
                what: "component index m",
                reason: format!(
                    "{m} is out of range: the model has {} groups",
                    self.n_groups()
                ),
            });
        }
        Ok(())
    }

    /// A full-length point with `x_sub` at the coordinates of group `m` and zeros elsewhere
    /// (component `m` reads only its own coordinates).
    fn embed(&self, m: usize, x_sub: &[f64]) -> Result<Vec<f64>> {
        self.check_group(m)?;
        let g = &self.groups()[m];
        if x_sub.len() != g.len() {
            return Err(GpError::DimensionMismatch {
                what: "component query x_sub (size of the group)",
                expected: g.len(),
                got: x_sub.len(),
            });
        }
        check_finite_vec("x_sub", x_sub)?;
        let mut x = vec![0.0; self.gp.dim()];
        for (&i, &v) in g.iter().zip(x_sub) {
            x[i] = v;
        }
        Ok(x)
    }
}

impl<K: Kernel> Surrogate for AdditiveGp<K> {
    fn dim(&self) -> usize {
        self.gp.dim()
    }

    /// The total noise `Σ_m σ_m²` in the units of `y²`.
    fn noise_var(&self) -> f64 {
        ExactGp::noise_var(&self.gp)
    }

    fn predict(&self, x: &[f64]) -> Result<(f64, f64)> {
        self.gp.predict(x)
    }

    fn predict_grad(&self, x: &[f64], dmean: &mut [f64], dvar: &mut [f64]) -> Result<(f64, f64)> {
        self.gp.predict_grad(x, dmean, dvar)
    }

    fn predict_many(&self, xs: MatRef<'_, f64>) -> Result<(Vec<f64>, Vec<f64>)> {
        self.gp.predict_many(xs)
    }
}

impl<K: Kernel> AdditiveSurrogate for AdditiveGp<K> {
    fn groups(&self) -> &[Vec<usize>] {
        AdditiveGp::groups(self)
    }

    fn component_noise_var(&self, m: usize) -> Result<f64> {
        AdditiveGp::component_noise_var(self, m)
    }

    fn predict_component(&self, m: usize, x_sub: &[f64]) -> Result<(f64, f64)> {
        AdditiveGp::predict_component(self, m, x_sub)
    }

    fn predict_component_grad(
        &self,
        m: usize,
        x_sub: &[f64],
        dmean: &mut [f64],
        dvar: &mut [f64],
    ) -> Result<(f64, f64)> {
        AdditiveGp::predict_component_grad(self, m, x_sub, dmean, dvar)
    }

    fn predict_component_many(
        &self,
        m: usize,
        xs_sub: MatRef<'_, f64>,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        AdditiveGp::predict_component_many(self, m, xs_sub)
    }
}

#[cfg(test)]
mod tests;
