//! A draw from an additive GP prior as an objective on `[0, 1]^d`, maximised exactly group by
//! group (spec ch. 6 §7 "Synthetic Add-GP draw", experiment E5; ch. 8 §5.1 and §5.2).
//!
//! Construction (ch. 6 §7 \[C\], ch. 8 §5.1): groups `A_1..A_M` by a [`GroupRule`]; `n` support
//! points `X_s ~ U[0,1]^d`; `K_ss = Σ_m K_m(X_s, X_s) + δI` (δ = 10⁻⁴ per group in ch. 6 /
//! ch. 8 §5.1, σ² = 10⁻⁴ in all for ch. 8 §5.2); values `y_s = L ε + τ ε'` with `L Lᵀ = K_ss`,
//! `ε, ε' ~ N(0, I)` (τ = 1 in ch. 6 §7, 0 in ch. 8 §5.2); and the posterior-mean interpolant
//! `f(x) = Σ_s k(x, x_s) α_s`, `α = K_ss⁻¹ y_s`. Because `k = Σ_m k_m`, `f = Σ_m f^{(m)}` with
//! `f^{(m)}(x_{A_m}) = Σ_s k_m(x_{A_m}, x_{s,A_m}) α_s` exactly, so `f* = Σ_m max f^{(m)}`
//! (ch. 6 §7: "optimize each ≤3-D component alone"). Each component is maximised on a grid of
//! its own `|A_m|`-cube, plus every support point's projection (where a Laplace-kernel mean has
//! its kinks, ch. 8 §5.2), then refined by L-BFGS from the best candidates.
//!
//! Everything is drawn from one `ChaCha8Rng` seeded by `seed`: groups, support points, `ε`, `ε'`.

use super::grid::{grid_point, refine_max, top_local_maxima, MaxSearch};
use super::{check_noise_std, SyntheticError};
use bo_acquisition::objective::{check_input, EvalError, Objective};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, MatRef, Par};
use gp_core::{cholesky_with_jitter, Additive, AnyKernel, JitterPolicy, Kernel, Laplace, SeArd};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// How the dimensions are split into groups.
#[derive(Debug, Clone, PartialEq)]
pub enum GroupRule {
    /// Ch. 6 §7 / ch. 8 §5.1 \[C\]: left to right, size `u ~ U{1,2,3}`, set to 2 with probability
    /// 0.5 when `u = 1` (so P(1) = 1/6, P(2) = 1/2, P(3) = 1/3); the last group is truncated.
    UpToThree,
    /// Ch. 8 §5.2 \[C\]: dimension `i ≥ 1` joins the current group if (run < 3 and U < 0.5) or
    /// (run < 4 and U < 0.1), one `U ~ U[0,1]` per dimension; sizes 1–4.
    UpToFour,
    /// Given groups (disjoint, covering `0..d`).
    Fixed(Vec<Vec<usize>>),
}

/// The per-group kernel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ComponentKernel {
    /// SE `s² exp(−r²/(2ℓ²))` per group (ch. 6 §7: `s² = 5`, `ℓ = 0.1`; P1: the reference code's
    /// `1/ℓ² = 50`, i.e. `ℓ ≈ 0.141`).
    Se {
        /// Signal variance per group.
        signal_var: f64,
        /// Isotropic lengthscale.
        lengthscale: f64,
    },
    /// Product Laplace `(1/M) exp(−λ Σ_j |Δ_j|)` per group, total variance 1 (ch. 8 §5.2).
    Laplace {
        /// Rate `λ` (ch. 8 §5.2: `k_d = 10`).
        rate: f64,
    },
}

/// The diagonal added to the support Gram matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SupportDiag {
    /// `δ` per group, `Mδ` in all (ch. 6 §7, ch. 8 §5.1: `δ = 10⁻⁴`).
    PerGroup(f64),
    /// `σ²` in all (ch. 8 §5.2: `σ = 0.01`).
    Total(f64),
}

/// What defines an [`AdditiveGpDraw`] besides its seed.
#[derive(Debug, Clone, PartialEq)]
pub struct AdditiveDrawConfig {
    /// Input dimension `d`.
    pub dim: usize,
    /// How dimensions are grouped.
    pub groups: GroupRule,
    /// The per-group kernel.
    pub kernel: ComponentKernel,
    /// Number of support points `n`.
    pub n_support: usize,
    /// Diagonal of the support Gram matrix.
    pub support_diag: SupportDiag,
    /// `τ`: standard deviation of the extra `N(0, τ²)` added to the support values.
    pub value_noise_std: f64,
    /// Standard deviation of the observation noise of `eval_noisy` (ch. 6 §7: noise-free).
    pub noise_std: f64,
    /// Grid points per dimension for a group of size 1, 2, 3, 4 (at least 2 each).
    pub grid_points: [usize; 4],
    /// Candidates refined by L-BFGS per group.
    pub n_refine: usize,
}

impl AdditiveDrawConfig {
    /// The ch. 6 §7 / E5 setting for dimension `d`: groups [`GroupRule::UpToThree`], SE with
    /// `s² = 5`, `ℓ = 0.1` (thesis; see P1), 1000 support points, `δ = 10⁻⁴` per group,
    /// `τ = 1`, noise-free; grids of 2001, 101 and 31 points per dimension (spacing ≤ ℓ/3).
    pub fn ch6(dim: usize) -> Self {
        Self {
            dim,
            groups: GroupRule::UpToThree,
            kernel: ComponentKernel::Se {
                signal_var: 5.0,
                lengthscale: 0.1,
            },
            n_support: 1000,
            support_diag: SupportDiag::PerGroup(1e-4),
            value_noise_std: 1.0,
            noise_std: 0.0,
            grid_points: [2001, 101, 31, 13],
            n_refine: 10,
        }
    }

    /// The ch. 8 §5.1 (SKL) setting, which is also the ch. 6 reference code's lengthscale
    /// (P1 flag): [`AdditiveDrawConfig::ch6`] with `1/ℓ² = 50`, i.e. `ℓ = 1/√50 ≈ 0.141`.
    pub fn ch8_skl(dim: usize) -> Self {
        Self {
            kernel: ComponentKernel::Se {
                signal_var: 5.0,
                lengthscale: 50f64.sqrt().recip(),
            },
            ..Self::ch6(dim)
        }
    }

    /// The ch. 8 §5.2 (EBO) setting: groups [`GroupRule::UpToFour`], Laplace with `λ = 10` and
    /// total variance 1, `n` support points (1000 for 50-D), `σ² = 10⁻⁴`, `τ = 0`, and
    /// observation noise `N(0, 0.01²)`. Fixed groups for the E4 (`|A_m| = 1`, 20-D) and E9
    /// (2-D, `z = [0, 1]`) variants: set `groups` to [`GroupRule::Fixed`].
    pub fn ebo_laplace(dim: usize, n_support: usize) -> Self {
        Self {
            dim,
            groups: GroupRule::UpToFour,
            kernel: ComponentKernel::Laplace { rate: 10.0 },
            n_support,
            support_diag: SupportDiag::Total(1e-4),
            value_noise_std: 0.0,
            noise_std: 0.01,
            grid_points: [2001, 101, 31, 13],
            n_refine: 10,
        }
    }
}

/// Draws groups by `rule` for `d` dimensions.
pub fn draw_groups(rule: &GroupRule, d: usize, rng: &mut impl Rng) -> Vec<Vec<usize>> {
    match rule {
        GroupRule::Fixed(g) => g.clone(),
        GroupRule::UpToThree => {
            let mut groups = Vec::new();
            let mut next = 0;
            while next < d {
                let mut size = rng.random_range(1..=3usize);
                if size == 1 && rng.random::<f64>() < 0.5 {
                    size = 2;
                }
                let end = (next + size).min(d);
                groups.push((next..end).collect());
                next = end;
            }
            groups
        }
        GroupRule::UpToFour => {
            let mut groups: Vec<Vec<usize>> = Vec::new();
            for i in 0..d {
                let u: f64 = rng.random();
                match groups.last_mut() {
                    Some(g) if i > 0 && ((g.len() < 3 && u < 0.5) || (g.len() < 4 && u < 0.1)) => {
                        g.push(i)
                    }
                    _ => groups.push(vec![i]),
                }
            }
            groups
        }
    }
}

/// One group's exact maximum.
#[derive(Debug, Clone, PartialEq)]
pub struct ComponentMax {
    /// Maximiser on the group's sub-vector (coordinates in the group's order).
    pub x_sub: Vec<f64>,
    /// `max f^{(m)}`.
    pub value: f64,
}

/// A seeded additive-GP prior draw with its exact, per-group maximum (see the module docs).
#[derive(Debug, Clone)]
pub struct AdditiveGpDraw {
    name: String,
    seed: u64,
    kernel: Additive<AnyKernel>,
    /// Support points restricted to each group (n × |A_m|).
    support_sub: Vec<Mat<f64>>,
    alpha: Vec<f64>,
    noise_std: f64,
    component_max: Vec<ComponentMax>,
    x_max: Vec<f64>,
    f_max: f64,
}

fn invalid(what: &'static str, value: String, reason: &'static str) -> SyntheticError {
    SyntheticError::InvalidParameter {
        what,
        value,
        reason,
    }
}

impl AdditiveGpDraw {
    /// Draws the function named by `seed` and maximises each component.
    ///
    /// Errors: `dim = 0`, no support points, a group larger than 4 (no grid for it), invalid
    /// kernel settings, diagonal or noise, a grid setting below 2, `n_refine = 0`, and
    /// gp-core's errors (invalid groups, a Gram matrix that stays indefinite).
    pub fn new(config: &AdditiveDrawConfig, seed: u64) -> Result<Self, SyntheticError> {
        let noise_std = check_noise_std(config.noise_std)?;
        check_noise_std(config.value_noise_std).map_err(|_| {
            invalid(
                "value_noise_std",
                config.value_noise_std.to_string(),
                "must be finite and ≥ 0",
            )
        })?;
        if config.dim == 0 || config.n_support == 0 {
            return Err(invalid(
                "dim / n_support",
                format!("{} / {}", config.dim, config.n_support),
                "both must be positive",
            ));
        }
        let d = config.dim;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let groups = draw_groups(&config.groups, d, &mut rng);
        let m_groups = groups.len();
        let components = groups
            .iter()
            .map(|g| match config.kernel {
                ComponentKernel::Se {
                    signal_var,
                    lengthscale,
                } => SeArd::isotropic(signal_var, lengthscale, g.len()).map(AnyKernel::SeArd),
                ComponentKernel::Laplace { rate } => {
                    Laplace::isotropic(1.0 / m_groups as f64, rate, g.len()).map(AnyKernel::Laplace)
                }
            })
            .collect::<Result<Vec<_>, _>>()?;
        let kernel = Additive::new(groups, components)?;
        if kernel.dim() != d {
            return Err(invalid(
                "groups",
                format!("{:?}", kernel.groups()),
                "must cover 0..dim",
            ));
        }
        let diag = match config.support_diag {
            SupportDiag::PerGroup(v) => v * m_groups as f64,
            SupportDiag::Total(v) => v,
        };
        if !(diag.is_finite() && diag >= 0.0) {
            return Err(invalid(
                "support_diag",
                diag.to_string(),
                "must be finite and ≥ 0",
            ));
        }
        let n = config.n_support;
        let support = Mat::from_fn(n, d, |_, _| rng.random::<f64>());
        let mut gram = kernel.gram(support.as_ref());
        for i in 0..n {
            gram[(i, i)] += diag;
        }
        let (chol, _jitter) = cholesky_with_jitter(gram, JitterPolicy::default())?;
        let eps: Vec<f64> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
        let eps2: Vec<f64> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
        let mut alpha = Mat::from_fn(n, 1, |i, _| {
            let le: f64 = (0..=i).map(|j| chol[(i, j)] * eps[j]).sum();
            le + config.value_noise_std * eps2[i]
        });
        solve_lower_triangular_in_place(chol.as_ref(), alpha.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(chol.transpose(), alpha.as_mut(), Par::Seq);
        let alpha: Vec<f64> = (0..n).map(|i| alpha[(i, 0)]).collect();
        let support_sub = (0..m_groups)
            .map(|m| kernel.project_rows(m, support.as_ref()))
            .collect();
        let mut draw = Self {
            name: format!("add_gp_draw_{d}d_seed{seed}"),
            seed,
            kernel,
            support_sub,
            alpha,
            noise_std,
            component_max: Vec::new(),
            x_max: vec![0.0; d],
            f_max: 0.0,
        };
        for m in 0..m_groups {
            let best = draw.maximise_component(m, config)?;
            for (&dim, &v) in draw.kernel.groups()[m].iter().zip(&best.x_sub) {
                draw.x_max[dim] = v;
            }
            draw.f_max += best.value;
            draw.component_max.push(best);
        }
        Ok(draw)
    }

    /// The seed that names this draw.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The groups `A_1..A_M`.
    pub fn groups(&self) -> &[Vec<usize>] {
        self.kernel.groups()
    }

    /// The additive prior kernel.
    pub fn kernel(&self) -> &Additive<AnyKernel> {
        &self.kernel
    }

    /// Each group's maximum (`f* = Σ_m value`).
    pub fn component_max(&self) -> &[ComponentMax] {
        &self.component_max
    }

    /// `f^{(m)}(x_sub)` for the sub-vector `x_sub` of group `m` (no range check).
    pub fn component_value(&self, m: usize, x_sub: &[f64]) -> f64 {
        let k = self.kernel.component(m);
        let xs = &self.support_sub[m];
        let mut row = vec![0.0; xs.ncols()];
        (0..xs.nrows())
            .map(|s| {
                row.iter_mut()
                    .enumerate()
                    .for_each(|(j, r)| *r = xs[(s, j)]);
                self.alpha[s] * k.eval(x_sub, &row)
            })
            .sum()
    }

    /// `f^{(m)}(x_sub)` and its gradient in `x_sub` (length `|A_m|`) into `grad`.
    fn component_value_grad(&self, m: usize, x_sub: &[f64], grad: &mut [f64]) -> f64 {
        let k = self.kernel.component(m);
        let xs = &self.support_sub[m];
        let mut g = vec![0.0; x_sub.len()];
        let mut row = vec![0.0; x_sub.len()];
        grad.fill(0.0);
        let mut value = 0.0;
        for s in 0..xs.nrows() {
            row.iter_mut()
                .enumerate()
                .for_each(|(j, r)| *r = xs[(s, j)]);
            value += self.alpha[s] * k.eval_grad_a(x_sub, &row, &mut g);
            grad.iter_mut()
                .zip(&g)
                .for_each(|(o, gi)| *o += self.alpha[s] * gi);
        }
        value
    }

    /// `f^{(m)}` at every row of `pts` (p × |A_m|), via the kernel's batched cross-covariance.
    /// Panics if `m ≥ M` or `pts` has the wrong number of columns.
    pub fn component_values(&self, m: usize, pts: MatRef<'_, f64>) -> Vec<f64> {
        let k = self.kernel.component(m);
        let xs = &self.support_sub[m];
        let chunk = ((1usize << 20) / xs.nrows()).max(1);
        let mut out = Vec::with_capacity(pts.nrows());
        let mut start = 0;
        while start < pts.nrows() {
            let rows = chunk.min(pts.nrows() - start);
            let mut cross = Mat::<f64>::zeros(rows, xs.nrows());
            k.cross(pts.subrows(start, rows), xs.as_ref(), cross.as_mut());
            out.extend((0..rows).map(|r| {
                (0..xs.nrows())
                    .map(|s| cross[(r, s)] * self.alpha[s])
                    .sum::<f64>()
            }));
            start += rows;
        }
        out
    }

    /// Grid plus support projections, then L-BFGS from the best discrete local maxima.
    fn maximise_component(
        &self,
        m: usize,
        config: &AdditiveDrawConfig,
    ) -> Result<ComponentMax, SyntheticError> {
        let k = self.kernel.groups()[m].len();
        if k > 4 {
            return Err(invalid(
                "group size",
                k.to_string(),
                "grids exist only for groups of ≤ 4 dims",
            ));
        }
        let search = MaxSearch {
            points_per_dim: config.grid_points[k - 1],
            n_refine: config.n_refine,
        };
        let total = search.validate(k)?;
        let n = search.points_per_dim;
        let grid = Mat::from_fn(total, k, |r, j| grid_point(r, n, k)[j]);
        let values = self.component_values(m, grid.as_ref());
        let mut starts: Vec<(Vec<f64>, f64)> = top_local_maxima(&values, n, k, search.n_refine)
            .into_iter()
            .map(|flat| (grid_point(flat, n, k), values[flat]))
            .collect();
        let xs = &self.support_sub[m];
        let proj = self.component_values(m, xs.as_ref());
        let mut order: Vec<usize> = (0..xs.nrows()).collect();
        order.sort_by(|&a, &b| proj[b].total_cmp(&proj[a]));
        starts.extend(
            order
                .into_iter()
                .take(search.n_refine)
                .map(|s| ((0..k).map(|j| xs[(s, j)]).collect(), proj[s])),
        );
        let mut f_grad = |x: &[f64], g: &mut [f64]| self.component_value_grad(m, x, g);
        let (x_sub, value) = refine_max(&mut f_grad, &starts)?;
        Ok(ComponentMax { x_sub, value })
    }
}

impl Objective for AdditiveGpDraw {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        self.kernel.dim()
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); self.kernel.dim()]
    }
    /// `Σ_s k(x, x_s) α_s` with the full additive kernel.
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        check_input(self, x)?;
        Ok((0..self.kernel.n_groups())
            .map(|m| self.component_value(m, &self.kernel.project(m, x)))
            .sum())
    }
    fn eval_noisy(&self, x: &[f64], rng: &mut dyn RngCore) -> Result<f64, EvalError> {
        super::noisy(self, self.noise_std, x, rng)
    }
    /// `Σ_m max f^{(m)}`, exact up to the per-group search.
    fn optimum(&self) -> Option<f64> {
        Some(self.f_max)
    }
    fn optimizer(&self) -> Option<Vec<f64>> {
        Some(self.x_max.clone())
    }
}
