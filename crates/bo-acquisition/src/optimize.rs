//! The acquisition optimiser (thesis ch. 6 §6.2): score `n_random` uniform points plus the
//! seeds, then run bounded L-BFGS (gp-core's projected L-BFGS-B, memory 10, ≤ 100 evaluations)
//! with the analytic gradient from the best `n_local_starts` of them (1 by default); a local
//! result that is worse than its start, or not finite, is replaced by the start.
//!
//! The same routine maximises posterior means (recommendations) and posterior function samples
//! (MES-R, §2.6(d)).

use crate::acquisition::Acquisition;
use crate::error::{ensure, AcqError, Result};
use faer::Mat;
use gp_core::optim::{minimize_bounded, LbfgsbOptions};
use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

/// Settings of [`maximize`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AcqOptimizerConfig {
    /// Uniform random candidates scored before the local run (10 000).
    pub n_random: usize,
    /// Local runs, from the best distinct candidates (1).
    pub n_local_starts: usize,
    /// Objective evaluations per local run (100).
    pub max_evals: usize,
    /// L-BFGS memory (10).
    pub memory: usize,
}

impl Default for AcqOptimizerConfig {
    /// The §6.2 settings: 10 000 candidates, one local run of ≤ 100 evaluations, memory 10.
    fn default() -> Self {
        Self {
            n_random: 10_000,
            n_local_starts: 1,
            max_evals: 100,
            memory: 10,
        }
    }
}

/// The maximiser found by [`maximize`].
#[derive(Debug, Clone, PartialEq)]
pub struct Maximum {
    /// Its location (inside the box).
    pub x: Vec<f64>,
    /// The function value there.
    pub value: f64,
}

/// Checks a box: finite bounds with `lo ≤ hi`, of length `d`.
pub(crate) fn check_bounds(bounds: &[(f64, f64)], d: usize) -> Result<()> {
    if bounds.len() != d {
        return Err(AcqError::DimensionMismatch {
            what: "bounds (one pair per input dimension)",
            expected: d,
            got: bounds.len(),
        });
    }
    for (j, &(lo, hi)) in bounds.iter().enumerate() {
        ensure(
            lo.is_finite() && hi.is_finite() && lo <= hi,
            "bounds",
            || format!("dimension {j} has bounds ({lo}, {hi}); need finite lo ≤ hi"),
        )?;
    }
    Ok(())
}

/// `n` points drawn uniformly in `bounds`, as the rows of a matrix, row by row from `rng`.
pub fn uniform_points(bounds: &[(f64, f64)], n: usize, rng: &mut dyn RngCore) -> Mat<f64> {
    let d = bounds.len();
    let mut flat = Vec::with_capacity(n * d);
    for _ in 0..n {
        for &(lo, hi) in bounds {
            flat.push(lo + (hi - lo) * rng.random::<f64>());
        }
    }
    Mat::from_fn(n, d, |i, j| flat[i * d + j])
}

/// Maximises `f` over the box (ch. 6 §6.2). `seeds` (e.g. recommendations ∪ observed inputs)
/// are scored with the random candidates, after projection into the box.
///
/// Errors: bad bounds or config, a seed of the wrong length, errors of `f` on the candidates,
/// and [`AcqError::Numerical`] when `f` is not finite at any candidate.
pub fn maximize(
    f: &dyn Acquisition,
    bounds: &[(f64, f64)],
    seeds: &[Vec<f64>],
    cfg: &AcqOptimizerConfig,
    rng: &mut dyn RngCore,
) -> Result<Maximum> {
    let d = f.dim();
    check_bounds(bounds, d)?;
    ensure(
        cfg.n_random + seeds.len() >= 1 && cfg.max_evals >= 1 && cfg.memory >= 1,
        "AcqOptimizerConfig",
        || {
            format!(
                "need a candidate, max_evals ≥ 1 and memory ≥ 1; got {cfg:?} with {} seeds",
                seeds.len()
            )
        },
    )?;
    for s in seeds {
        if s.len() != d {
            return Err(AcqError::DimensionMismatch {
                what: "acquisition optimiser seed",
                expected: d,
                got: s.len(),
            });
        }
    }
    let random = uniform_points(bounds, cfg.n_random, rng);
    let n = cfg.n_random + seeds.len();
    let cands = Mat::from_fn(n, d, |i, j| {
        if i < cfg.n_random {
            random[(i, j)]
        } else {
            seeds[i - cfg.n_random][j].clamp(bounds[j].0, bounds[j].1)
        }
    });
    // Only the best `n_local_starts` candidates matter (see `values_many_top`).
    let values = f.values_many_top(cands.as_ref(), cfg.n_local_starts.max(1))?;
    maximize_from_candidates(f, bounds, cands.as_ref(), &values, cfg)
}

/// The local stage of [`maximize`] from a given candidate stage: `values[i]` is `f` at row `i`
/// of `cands` (inside `bounds`; entries outside the best `n_local_starts` may be upper bounds
/// below them, as [`Acquisition::values_many_top`] returns). Bounded L-BFGS from the best
/// `n_local_starts` finite candidates; the best result.
pub fn maximize_from_candidates(
    f: &dyn Acquisition,
    bounds: &[(f64, f64)],
    cands: faer::MatRef<'_, f64>,
    values: &[f64],
    cfg: &AcqOptimizerConfig,
) -> Result<Maximum> {
    let d = f.dim();
    check_bounds(bounds, d)?;
    if cands.ncols() != d || cands.nrows() != values.len() {
        return Err(AcqError::DimensionMismatch {
            what: "candidate stage (d columns, one value per row)",
            expected: d,
            got: cands.ncols(),
        });
    }
    ensure(
        !values.is_empty() && cfg.max_evals >= 1 && cfg.memory >= 1,
        "AcqOptimizerConfig",
        || format!("need a candidate, max_evals ≥ 1 and memory ≥ 1; got {cfg:?}"),
    )?;
    let n = values.len();
    let mut order: Vec<usize> = (0..n).filter(|&i| values[i].is_finite()).collect();
    if order.is_empty() {
        return Err(AcqError::Numerical {
            what: "acquisition optimiser",
            reason: format!("the function is not finite at any of the {n} candidates"),
        });
    }
    // Best first; ties keep candidate order (stable sort).
    order.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
    let opts = LbfgsbOptions {
        memory: cfg.memory,
        max_iters: cfg.max_evals,
        max_evals: cfg.max_evals,
        pgtol: 1e-10,
        ftol: 1e7 * f64::EPSILON,
    };
    let mut best: Option<Maximum> = None;
    for &i in order.iter().take(cfg.n_local_starts.max(1)) {
        let start: Vec<f64> = (0..d).map(|j| cands[(i, j)]).collect();
        let local = local_run(f, &start, values[i], bounds, &opts);
        if best.as_ref().is_none_or(|b| local.value > b.value) {
            best = Some(local);
        }
    }
    Ok(best.expect("at least one local run"))
}

/// One bounded L-BFGS run on `−f` from `start`; returns the start unless the run improved.
fn local_run(
    f: &dyn Acquisition,
    start: &[f64],
    start_value: f64,
    bounds: &[(f64, f64)],
    opts: &LbfgsbOptions,
) -> Maximum {
    let mut neg = |x: &[f64], g: &mut [f64]| -> f64 {
        match f.value_grad(x, g) {
            Ok(v) if v.is_finite() => {
                for gi in g.iter_mut() {
                    *gi = -*gi;
                }
                -v
            }
            _ => f64::INFINITY,
        }
    };
    let fallback = Maximum {
        x: start.to_vec(),
        value: start_value,
    };
    match minimize_bounded(&mut neg, start, bounds, opts) {
        Ok(r) if r.f.is_finite() && -r.f > start_value => Maximum {
            x: r.x,
            value: -r.f,
        },
        Ok(_) => fallback,
        Err(e) => {
            tracing::debug!(error = %e, "acquisition optimiser: local run failed; keeping the start");
            fallback
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// `f(x) = Σ_j exp(−(x_j − c_j)²/0.02)·w_j + a small bump elsewhere`: a smooth,
    /// acquisition-like function with a known global maximiser `c` (the bump at `b` is lower).
    struct Bumps {
        c: Vec<f64>,
        b: Vec<f64>,
    }

    impl Bumps {
        fn bump(x: &[f64], c: &[f64], h: f64, grad: Option<&mut [f64]>) -> f64 {
            let r2: f64 = x.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum();
            let v = h * (-r2 / 0.02).exp();
            if let Some(g) = grad {
                for ((gj, a), b) in g.iter_mut().zip(x).zip(c) {
                    *gj += v * (-2.0 * (a - b) / 0.02);
                }
            }
            v
        }
    }

    impl Acquisition for Bumps {
        fn dim(&self) -> usize {
            self.c.len()
        }
        fn value(&self, x: &[f64]) -> Result<f64> {
            Ok(Self::bump(x, &self.c, 1.0, None) + Self::bump(x, &self.b, 0.8, None))
        }
        fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
            grad.fill(0.0);
            let v = Self::bump(x, &self.c, 1.0, Some(grad));
            Ok(v + Self::bump(x, &self.b, 0.8, Some(grad)))
        }
    }

    #[test]
    fn finds_the_known_maximiser() {
        let f = Bumps {
            c: vec![0.31, 0.77, 0.52],
            b: vec![0.8, 0.2, 0.1],
        };
        let bounds = vec![(0.0, 1.0); 3];
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cfg = AcqOptimizerConfig {
            n_random: 2000,
            ..Default::default()
        };
        let m = maximize(&f, &bounds, &[], &cfg, &mut rng).unwrap();
        for (a, b) in m.x.iter().zip(&f.c) {
            assert!((a - b).abs() < 1e-4, "{:?}", m.x);
        }
        assert!((m.value - 1.0).abs() < 1e-6);
    }

    #[test]
    fn maximiser_on_the_boundary_and_seeds_are_used() {
        // The global maximiser lies outside the box; the constrained one is on the face x0 = 1.
        let f = Bumps {
            c: vec![1.05, 0.5],
            b: vec![0.2, 0.2],
        };
        let bounds = vec![(0.0, 1.0); 2];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // No random candidates: only the seed, which is near the lower bump; the local run
        // from it cannot leave that basin, so the result is the lower bump.
        let cfg = AcqOptimizerConfig {
            n_random: 0,
            ..Default::default()
        };
        let m = maximize(&f, &bounds, &[vec![0.25, 0.25]], &cfg, &mut rng).unwrap();
        assert!(
            (m.x[0] - 0.2).abs() < 1e-3 && (m.x[1] - 0.2).abs() < 1e-3,
            "{:?}",
            m.x
        );
        let cfg = AcqOptimizerConfig {
            n_random: 500,
            ..Default::default()
        };
        let m = maximize(&f, &bounds, &[], &cfg, &mut rng).unwrap();
        assert!(
            (m.x[0] - 1.0).abs() < 1e-12 && (m.x[1] - 0.5).abs() < 1e-4,
            "{:?}",
            m.x
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let f = Bumps {
            c: vec![0.5],
            b: vec![0.1],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let cfg = AcqOptimizerConfig::default();
        assert!(matches!(
            maximize(&f, &[(0.0, 1.0), (0.0, 1.0)], &[], &cfg, &mut rng),
            Err(AcqError::DimensionMismatch { .. })
        ));
        let e = maximize(&f, &[(1.0, 0.0)], &[], &cfg, &mut rng).unwrap_err();
        assert!(e.to_string().contains("(1, 0)"), "{e}");
        assert!(maximize(&f, &[(0.0, 1.0)], &[vec![0.1, 0.2]], &cfg, &mut rng).is_err());
    }
}
