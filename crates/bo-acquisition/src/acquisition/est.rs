//! The EST target estimator `m̂` and its UCB equivalent (thesis ch. 6 §2.4, §3).

use crate::error::{ensure, ensure_finite, Result};
use crate::max_value::MeanFieldCdf;
use serde::{Deserialize, Serialize};

/// Settings of [`m_hat`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MHatOptions {
    /// Riemann step `h` (0.05, [C]).
    pub step: f64,
    /// Hard cap on the number of steps (10⁶, [A] and P17).
    pub max_steps: usize,
    /// Also stop once `1 − F̂(w) <` this (1e-12, P17).
    pub tail_tol: f64,
}

impl Default for MHatOptions {
    /// `h = 0.05`, at most 10⁶ steps, stop at `1 − F̂ < 1e-12`.
    fn default() -> Self {
        Self {
            step: 0.05,
            max_steps: 1_000_000,
            tail_tol: 1e-12,
        }
    }
}

/// The ESTa estimate `m̂ = m_0 + ∫_{m_0}^∞ (1 − F̂(w)) dw` with `m_0 = y_max` (ch. 6 §2.4):
/// a left Riemann sum with step `h` from `w = m_0`, stopped once `log F̂(w)` is exactly `0.0`,
/// once `1 − F̂(w) < tail_tol` (P17) or after `max_steps` steps (then a `tracing::warn`).
/// `E[max(y*, m_0)] = m_0 + ∫_{m_0}^∞ (1 − F(w)) dw` for a max-value CDF `F`.
pub fn m_hat(cdf: &MeanFieldCdf, y_max: f64, opts: &MHatOptions) -> Result<f64> {
    ensure_finite("m_hat y_max", y_max)?;
    ensure(
        opts.step > 0.0 && opts.step.is_finite() && opts.max_steps >= 1 && opts.tail_tol >= 0.0,
        "MHatOptions",
        || format!("need step > 0, max_steps ≥ 1, tail_tol ≥ 0; got {opts:?}"),
    )?;
    let mut integral = 0.0;
    for k in 0..opts.max_steps {
        let w = y_max + k as f64 * opts.step;
        let log_f = cdf.log_cdf(w);
        let tail = -log_f.exp_m1();
        if log_f == 0.0 || tail < opts.tail_tol {
            return ensure_finite("m_hat", y_max + integral);
        }
        integral += opts.step * tail;
    }
    tracing::warn!(
        max_steps = opts.max_steps,
        "m_hat: step cap reached before F̂ ≈ 1"
    );
    ensure_finite("m_hat", y_max + integral)
}

/// GP-UCB's equivalent weight for target `θ`: `λ = min_x γ_θ(x)` over the candidates, so that
/// UCB(`λ`) selects the same point as EST/PI/MES-1 with target `θ` (Lemma 6.3.1 (3)).
pub fn est_equivalent_ucb_lambda(cdf: &MeanFieldCdf, theta: f64) -> f64 {
    cdf.min_gamma(theta).0
}
