//! Spectral densities of the stationary kernels: what `ω` to draw for each family (ch. 6 §1.6,
//! ch. 8 §1.4).

use crate::error::{GpError, Result};
use crate::kernel::{AnyKernel, Laplace, Matern32Ard, Matern52Ard, SeArd};
use rand::Rng;
use rand_distr::{Cauchy, ChiSquared, Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The spectral density of one stationary kernel component, i.e. how to draw its frequencies.
///
/// Each variant holds the component's signal variance `s²` and its per-dimension scales for the
/// dimensions it acts on (all of `x`, or one group's sub-vector in the additive case).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SpectralDensity {
    /// SE-ARD `s² exp(−½ Σ_j Δ_j²/ℓ_j²)` (ch. 6 §1.1): `ω ~ N(0, diag(ℓ⁻²))` (ch. 6 §1.6).
    SquaredExponential {
        /// Signal variance `s²`.
        signal_var: f64,
        /// Lengthscales `ℓ_j`.
        lengthscales: Vec<f64>,
    },
    /// Matérn-ν ARD `s² (2^{1−ν}/Γ(ν)) (√(2ν) r)^ν K_ν(√(2ν) r)`, `r² = Σ_j Δ_j²/ℓ_j²`, for
    /// `ν ∈ {1/2, 3/2, 5/2}`. Its spectral density is `∝ (2ν + Σ_j ℓ_j² ω_j²)^{−(ν + d/2)}`: a
    /// multivariate Student-t with `2ν` degrees of freedom scaled by `1/ℓ`, drawn as
    /// `ω_j = z_j / (ℓ_j sqrt(u/(2ν)))`, `z ~ N(0, I)`, `u ~ χ²_{2ν}`.
    Matern {
        /// Smoothness `ν` (0.5, 1.5 or 2.5).
        nu: f64,
        /// Signal variance `s²`.
        signal_var: f64,
        /// Lengthscales `ℓ_j`.
        lengthscales: Vec<f64>,
    },
    /// Product Laplace `s² exp(−Σ_j λ_j |Δ_j|)` (the EBO "l1" kernel, ch. 8 §1.4): independent
    /// `ω_j ~ Cauchy(0, λ_j)`.
    Laplace {
        /// Signal variance `s²`.
        signal_var: f64,
        /// Rates `λ_j` (inverse lengthscales).
        rates: Vec<f64>,
    },
}

impl SpectralDensity {
    /// Number of input dimensions this component acts on.
    pub fn dim(&self) -> usize {
        match self {
            Self::SquaredExponential { lengthscales, .. } | Self::Matern { lengthscales, .. } => {
                lengthscales.len()
            }
            Self::Laplace { rates, .. } => rates.len(),
        }
    }

    /// Signal variance `s²` of the component.
    pub fn signal_var(&self) -> f64 {
        match self {
            Self::SquaredExponential { signal_var, .. }
            | Self::Matern { signal_var, .. }
            | Self::Laplace { signal_var, .. } => *signal_var,
        }
    }

    /// The kernel value `k(a, b)` this density represents, for points of length
    /// [`SpectralDensity::dim`] (closed forms; used to check the feature approximation).
    pub fn kernel_value(&self, a: &[f64], b: &[f64]) -> f64 {
        match self {
            Self::SquaredExponential {
                signal_var,
                lengthscales,
            } => {
                let r2: f64 = a
                    .iter()
                    .zip(b)
                    .zip(lengthscales)
                    .map(|((p, q), l)| ((p - q) / l).powi(2))
                    .sum();
                signal_var * (-0.5 * r2).exp()
            }
            Self::Matern {
                nu,
                signal_var,
                lengthscales,
            } => {
                let r2: f64 = a
                    .iter()
                    .zip(b)
                    .zip(lengthscales)
                    .map(|((p, q), l)| ((p - q) / l).powi(2))
                    .sum();
                let r = r2.sqrt();
                let shape = if *nu == 0.5 {
                    (-r).exp()
                } else if *nu == 1.5 {
                    let s = 3f64.sqrt() * r;
                    (1.0 + s) * (-s).exp()
                } else {
                    let s = 5f64.sqrt() * r;
                    (1.0 + s + s * s / 3.0) * (-s).exp()
                };
                signal_var * shape
            }
            Self::Laplace { signal_var, rates } => {
                let l1: f64 = a
                    .iter()
                    .zip(b)
                    .zip(rates)
                    .map(|((p, q), lam)| lam * (p - q).abs())
                    .sum();
                signal_var * (-l1).exp()
            }
        }
    }

    /// Checks every hyperparameter, naming the offending one (`component` locates it in an
    /// additive layout).
    pub(super) fn validate(&self, component: usize) -> Result<()> {
        let bad = |name: String, value: f64, reason: &'static str| {
            Err(GpError::InvalidHyperparameter {
                name,
                value,
                reason,
            })
        };
        let positive = |name: &str, v: f64| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(
                    format!("component[{component}].{name}"),
                    v,
                    "must be positive and finite",
                )
            }
        };
        if self.dim() == 0 {
            return Err(GpError::InvalidArgument {
                what: "spectral density",
                reason: format!("component {component} acts on no dimension"),
            });
        }
        positive("signal_var", self.signal_var())?;
        let (name, scales) = match self {
            Self::SquaredExponential { lengthscales, .. } => ("lengthscale", lengthscales),
            Self::Matern {
                nu, lengthscales, ..
            } => {
                if ![0.5, 1.5, 2.5].contains(nu) {
                    return bad(
                        format!("component[{component}].nu"),
                        *nu,
                        "Matérn smoothness must be 0.5, 1.5 or 2.5",
                    );
                }
                ("lengthscale", lengthscales)
            }
            Self::Laplace { rates, .. } => ("rate", rates),
        };
        for (j, &v) in scales.iter().enumerate() {
            positive(&format!("{name}[{j}]"), v)?;
        }
        Ok(())
    }

    /// Draws one frequency vector `ω ~ p(ω)` into `out` (length [`SpectralDensity::dim`]).
    pub(super) fn sample_frequency<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut [f64]) {
        match self {
            Self::SquaredExponential { lengthscales, .. } => {
                for (o, l) in out.iter_mut().zip(lengthscales) {
                    let z: f64 = rng.sample(StandardNormal);
                    *o = z / l;
                }
            }
            Self::Matern {
                nu, lengthscales, ..
            } => {
                let dof = 2.0 * nu;
                // `dof` is 1, 3 or 5 after validation, so the constructor cannot fail.
                let chi2 = ChiSquared::new(dof).expect("validated degrees of freedom");
                let u: f64 = chi2.sample(rng);
                // Guard the (probability-zero) u = 0 draw, which would give an infinite ω.
                let scale = (dof / u.max(f64::MIN_POSITIVE)).sqrt();
                for (o, l) in out.iter_mut().zip(lengthscales) {
                    let z: f64 = rng.sample(StandardNormal);
                    *o = z * scale / l;
                }
            }
            Self::Laplace { rates, .. } => {
                for (o, &lam) in out.iter_mut().zip(rates) {
                    let c = Cauchy::new(0.0, lam).expect("validated positive rate");
                    *o = c.sample(rng);
                }
            }
        }
    }
}

/// A stationary kernel with a spectral density that
/// [`RandomFourierFeatures`](super::RandomFourierFeatures) can sample.
pub trait SpectralKernel {
    /// The kernel's spectral density (fails for kernels without one, e.g. a nested additive
    /// [`AnyKernel`]).
    fn spectral_density(&self) -> Result<SpectralDensity>;
}

impl SpectralKernel for SeArd {
    fn spectral_density(&self) -> Result<SpectralDensity> {
        Ok(SpectralDensity::SquaredExponential {
            signal_var: self.signal_var,
            lengthscales: self.lengthscales.clone(),
        })
    }
}

impl SpectralKernel for Matern32Ard {
    fn spectral_density(&self) -> Result<SpectralDensity> {
        Ok(SpectralDensity::Matern {
            nu: 1.5,
            signal_var: self.signal_var,
            lengthscales: self.lengthscales.clone(),
        })
    }
}

impl SpectralKernel for Matern52Ard {
    fn spectral_density(&self) -> Result<SpectralDensity> {
        Ok(SpectralDensity::Matern {
            nu: 2.5,
            signal_var: self.signal_var,
            lengthscales: self.lengthscales.clone(),
        })
    }
}

impl SpectralKernel for Laplace {
    fn spectral_density(&self) -> Result<SpectralDensity> {
        Ok(SpectralDensity::Laplace {
            signal_var: self.signal_var,
            rates: self.rates.clone(),
        })
    }
}

impl SpectralKernel for AnyKernel {
    /// The variant's density; an additive kernel has one density per group, so use
    /// [`RandomFourierFeatures::from_any_kernel`](super::RandomFourierFeatures::from_any_kernel)
    /// for it instead.
    fn spectral_density(&self) -> Result<SpectralDensity> {
        match self {
            AnyKernel::SeArd(k) => k.spectral_density(),
            AnyKernel::Matern32Ard(k) => k.spectral_density(),
            AnyKernel::Matern52Ard(k) => k.spectral_density(),
            AnyKernel::Laplace(k) => k.spectral_density(),
            AnyKernel::Additive(_) => Err(GpError::InvalidArgument {
                what: "kernel",
                reason: "an additive kernel has one spectral density per group; \
                         use RandomFourierFeatures::from_any_kernel or ::from_additive"
                    .into(),
            }),
        }
    }
}
