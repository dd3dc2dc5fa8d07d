//! A draw from a zero-mean SE GP prior as an objective on `[0, 1]^d` (spec ch. 6 §7 "Synthetic
//! GP draw", experiment E1), with its maximiser found exactly on a fine grid.
//!
//! Construction (ch. 6 §7 \[T + C\], ch. 6 §1.6): `D` random Fourier features of the SE kernel
//! and standard-normal weights, `f(x) = Σ_i θ_i sqrt(2s²/D) cos(ω_iᵀx + c_i)` with
//! `ω_i ~ N(0, ℓ⁻²I)`, `c_i ~ U[0, 2π]`, `θ_i ~ N(0, 1)` (gp-core's [`RffSample::prior`]). The
//! thesis setting is `d = 3`, `s² = 5`, `ℓ = 0.0625`, `D = 10⁴` and noise `N(0, 0.01²)`
//! ([`GpDrawConfig::thesis_3d`]). Everything is drawn from one `ChaCha8Rng` seeded by `seed`
//! (frequencies, then phases, then weights), so a seed names the function.
//!
//! The maximiser: `f` is a finite trigonometric sum, so on a regular grid it factorises,
//! `f(x) = Re Σ_i θ_i a e^{ic_i} Π_j e^{iω_ij x_j}`, and all `n^d` grid values cost one
//! `(n^{d−1} × D)·(D × n)` complex matrix product and no per-point cosines. The best discrete
//! local maxima of the grid are then refined by bounded L-BFGS with the exact gradient.

use super::grid::{grid_coord, grid_point, refine_max, top_local_maxima, MaxSearch};
use super::{check_noise_std, SyntheticError};
use bo_acquisition::objective::{check_input, EvalError, Objective};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use gp_core::{RandomFourierFeatures, RffSample, SeArd};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What defines a [`GpPriorDraw`] besides its seed.
#[derive(Debug, Clone)]
pub struct GpDrawConfig {
    /// The SE-ARD prior kernel; its dimension is the objective's.
    pub kernel: SeArd,
    /// Number of random Fourier features `D`.
    pub n_features: usize,
    /// Standard deviation of the observation noise of `eval_noisy`.
    pub noise_std: f64,
    /// How the maximiser is found.
    pub search: MaxSearch,
}

impl GpDrawConfig {
    /// The E1 setting (ch. 6 §7): `d = 3`, `s² = 5`, `ℓ = 0.0625` (P1), `D = 10⁴`, noise
    /// `0.01`; grid of `65³` points (spacing `ℓ/4`) and 50 refined local maxima.
    pub fn thesis_3d() -> Result<Self, SyntheticError> {
        Ok(Self {
            kernel: SeArd::isotropic(5.0, 0.0625, 3)?,
            n_features: 10_000,
            noise_std: 0.01,
            search: MaxSearch {
                points_per_dim: 65,
                n_refine: 50,
            },
        })
    }
}

/// A seeded GP prior draw with its exact maximum (see the module docs).
#[derive(Debug, Clone)]
pub struct GpPriorDraw {
    name: String,
    seed: u64,
    sample: RffSample,
    noise_std: f64,
    x_max: Vec<f64>,
    f_max: f64,
}

impl GpPriorDraw {
    /// Draws the function named by `seed` and finds its maximum.
    ///
    /// Errors: zero features, a negative or non-finite noise, an invalid [`MaxSearch`] (or a
    /// grid above `2^24` points), and gp-core's errors.
    pub fn new(config: &GpDrawConfig, seed: u64) -> Result<Self, SyntheticError> {
        let noise_std = check_noise_std(config.noise_std)?;
        if config.n_features == 0 {
            return Err(SyntheticError::InvalidParameter {
                what: "GpDrawConfig::n_features",
                value: "0".into(),
                reason: "need at least one feature",
            });
        }
        let d = config.kernel.lengthscales.len();
        config.search.validate(d)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let features =
            RandomFourierFeatures::from_se_ard(&config.kernel, config.n_features, &mut rng)?;
        let sample = RffSample::prior(features, &mut rng);
        let n = config.search.points_per_dim;
        let values = grid_values(&sample, n);
        let starts: Vec<(Vec<f64>, f64)> = top_local_maxima(&values, n, d, config.search.n_refine)
            .into_iter()
            .map(|flat| (grid_point(flat, n, d), values[flat]))
            .collect();
        let mut f_grad = |x: &[f64], g: &mut [f64]| sample.value_grad(x, g).unwrap_or(f64::NAN);
        let (x_max, f_max) = refine_max(&mut f_grad, &starts)?;
        Ok(Self {
            name: format!("gp_draw_{d}d_seed{seed}"),
            seed,
            sample,
            noise_std,
            x_max,
            f_max,
        })
    }

    /// The seed that names this draw.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The underlying random-feature function.
    pub fn sample(&self) -> &RffSample {
        &self.sample
    }
}

/// `f` on the regular `n^d` grid of `[0, 1]^d` (flat order, last dimension fastest), by the
/// separable complex factorisation of the module docs.
fn grid_values(sample: &RffSample, n: usize) -> Vec<f64> {
    let feats = sample.features();
    let omega = feats.frequencies(0);
    let phase = feats.phases(0);
    let amp = feats.amplitude(0);
    let (n_feat, d) = (omega.nrows(), omega.ncols());
    // e^{iω_ij x_t} for every dimension j, feature i and grid coordinate t.
    let axis = |j: usize| {
        let re = Mat::from_fn(n_feat, n, |i, t| (omega[(i, j)] * grid_coord(t, n)).cos());
        let im = Mat::from_fn(n_feat, n, |i, t| (omega[(i, j)] * grid_coord(t, n)).sin());
        (re, im)
    };
    let axes: Vec<(Mat<f64>, Mat<f64>)> = (0..d).map(axis).collect();
    let (last_re, last_im) = &axes[d - 1];
    let n_prefix = n.pow((d - 1) as u32);
    let chunk = (1usize << 20).div_ceil(n_feat).clamp(1, n_prefix);
    let mut out = vec![0.0; n_prefix * n];
    let mut start = 0;
    while start < n_prefix {
        let rows = chunk.min(n_prefix - start);
        let mut p_re = Mat::<f64>::zeros(rows, n_feat);
        let mut p_im = Mat::<f64>::zeros(rows, n_feat);
        for r in 0..rows {
            let prefix = start + r;
            for i in 0..n_feat {
                let w = amp * sample.weights()[i];
                let (mut zr, mut zi) = (w * phase[i].cos(), w * phase[i].sin());
                let mut rest = prefix;
                for j in (0..d - 1).rev() {
                    let t = rest % n;
                    rest /= n;
                    let (er, ei) = (axes[j].0[(i, t)], axes[j].1[(i, t)]);
                    (zr, zi) = (zr * er - zi * ei, zr * ei + zi * er);
                }
                p_re[(r, i)] = zr;
                p_im[(r, i)] = zi;
            }
        }
        let mut block = Mat::<f64>::zeros(rows, n);
        matmul(
            block.as_mut(),
            Accum::Replace,
            p_re.as_ref(),
            last_re.as_ref(),
            1.0,
            Par::Seq,
        );
        matmul(
            block.as_mut(),
            Accum::Add,
            p_im.as_ref(),
            last_im.as_ref(),
            -1.0,
            Par::Seq,
        );
        for r in 0..rows {
            for t in 0..n {
                out[(start + r) * n + t] = block[(r, t)];
            }
        }
        start += rows;
    }
    out
}

impl Objective for GpPriorDraw {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        self.sample.dim()
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); self.sample.dim()]
    }
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        check_input(self, x)?;
        self.sample.value(x).map_err(|e| EvalError::Failed {
            name: self.name.clone(),
            reason: e.to_string(),
        })
    }
    fn eval_noisy(&self, x: &[f64], rng: &mut dyn RngCore) -> Result<f64, EvalError> {
        super::noisy(self, self.noise_std, x, rng)
    }
    /// The grid-plus-refinement maximum (exact up to the local optimiser's tolerance).
    fn optimum(&self) -> Option<f64> {
        Some(self.f_max)
    }
    fn optimizer(&self) -> Option<Vec<f64>> {
        Some(self.x_max.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The separable grid evaluation equals direct evaluation at every grid point.
    #[test]
    fn grid_values_match_direct_evaluation() {
        for d in 1..=3 {
            let cfg = GpDrawConfig {
                kernel: SeArd::isotropic(2.0, 0.2, d).unwrap(),
                n_features: 300,
                noise_std: 0.0,
                search: MaxSearch {
                    points_per_dim: 7,
                    n_refine: 3,
                },
            };
            let draw = GpPriorDraw::new(&cfg, 11).unwrap();
            let n = 7;
            let values = grid_values(draw.sample(), n);
            assert_eq!(values.len(), n.pow(d as u32));
            for (flat, &v) in values.iter().enumerate() {
                let direct = draw.sample().value(&grid_point(flat, n, d)).unwrap();
                assert!(
                    (v - direct).abs() < 1e-10,
                    "d={d} flat={flat}: {v} vs {direct}"
                );
            }
        }
    }
}
