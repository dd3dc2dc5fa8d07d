//! Hyperparameter learning for [`ExactGp`]: ML-II by multi-start bounded L-BFGS, and the
//! "H-slice" posterior sampling protocol.
//!
//! * ML-II (thesis ch. 6 §1.4 "H-once", ch. 3 §3.1 "refit after every evaluation"): maximise
//!   `log p(y | X, η)` (ch. 6 §1.3) over the log-hyperparameters `η = [kernel log-params…,
//!   log σ²]` inside box bounds, from the given hyperparameters and from random starts.
//! * H-slice (ch. 6 §1.4, the PES protocol, details from the reference code): slice-sample `η`
//!   under a flat prior on `log s²` and `log σ²` (within bounds) and `ℓ_j ~ Gamma(shape 2.5,
//!   rate 5)` on each lengthscale, starting at `ℓ = 0.3`; run `(|E| + 50)·3` sweeps, drop the
//!   first 150, keep every 3rd, which leaves exactly `|E|` samples (`|E| = 10` by default).
//!
//! Noise variances here are in model units, as passed to [`ExactGp::fit`] (the same as `y`
//! units unless [`FitOptions::standardize`] is on).

use crate::error::{check_finite_mat, check_finite_vec, GpError, Result};
use crate::exact::{
    lml_grad_in, lml_in, split_log_params, ExactGp, FitOptions, LmlWorkspace, OutputScaling,
};
use crate::kernel::Kernel;
use crate::optim::{
    best_of, minimize_bounded_value_first, random_starts, LbfgsbOptions, OptResult,
};
use crate::slice::slice_sample;
use faer::{MatRef, Par};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

/// Settings of [`fit_ml2`].
#[derive(Debug, Clone, PartialEq)]
pub struct Ml2Options {
    /// Random starts *in addition to* the given hyperparameters (scikit-learn's
    /// `n_restarts_optimizer`): `restarts = 5` runs 6 local optimisations.
    pub restarts: usize,
    /// L-BFGS iterations per start.
    pub max_iters: usize,
    /// Bounds on `log σ²` (model units).
    pub noise_bounds: (f64, f64),
    /// `Some(σ²)` keeps the noise variance fixed at `σ²` (model units, must be > 0) and
    /// optimises the kernel only.
    pub fixed_noise: Option<f64>,
    /// Seed of the random starts.
    pub seed: u64,
}

impl Default for Ml2Options {
    /// 5 random restarts, 100 iterations each, `σ² ∈ [1e-6, 10]` \[A\], free noise, seed 0.
    fn default() -> Self {
        Self {
            restarts: 5,
            max_iters: 100,
            noise_bounds: (1e-6f64.ln(), 10f64.ln()),
            fixed_noise: None,
            seed: 0,
        }
    }
}

/// Inner-optimiser settings for ML-II: SciPy's L-BFGS-B defaults (as scikit-learn uses them),
/// with an evaluation cap so a hard start cannot eat the budget.
fn ml2_lbfgs_options(max_iters: usize) -> LbfgsbOptions {
    LbfgsbOptions {
        memory: 10,
        max_iters,
        max_evals: 2 * max_iters + 20,
        pgtol: 1e-5,
        ftol: 1e7 * f64::EPSILON,
    }
}

fn check_log_bounds(what: &'static str, (lo, hi): (f64, f64)) -> Result<()> {
    if lo.is_finite() && hi.is_finite() && lo < hi {
        Ok(())
    } else {
        Err(GpError::InvalidArgument {
            what,
            reason: format!("({lo}, {hi}) must be finite with lo < hi"),
        })
    }
}

/// The cheap data checks (sizes, finiteness), so that bad data is reported as such rather than
/// as "every start failed".
fn validate_data<K: Kernel>(kernel: &K, x: MatRef<'_, f64>, y: &[f64]) -> Result<()> {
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
    if x.ncols() != kernel.dim() {
        return Err(GpError::DimensionMismatch {
            what: "columns of X (kernel input dimension)",
            expected: kernel.dim(),
            got: x.ncols(),
        });
    }
    check_finite_mat("X", x)?;
    check_finite_vec("y", y)
}

fn check_noise(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(GpError::InvalidHyperparameter {
            name: name.to_string(),
            value: v,
            reason: "noise variance must be positive and finite",
        })
    }
}

/// ML-II: the GP whose hyperparameters maximise the log marginal likelihood (ch. 6 §1.3–1.4).
///
/// Minimises `−log p(y | X, η)` with projected L-BFGS ([`minimize_bounded_value_first`]: trial
/// points get the Cholesky factor and value, and `K⁻¹` for the gradient only where the line
/// search may accept them; otherwise as in
/// [`crate::optim::multistart`], the starts run in parallel) over `η = [kernel
/// log-params…, log σ²]` inside `kernel.log_param_bounds()` and `opts.noise_bounds` (or over
/// the kernel's log-params alone when `opts.fixed_noise` is set). The first start is the given
/// hyperparameters `(kernel, init_noise_var)` projected into the box; `opts.restarts` more are
/// uniform in the box. Since every local run is monotone, the result is never worse than the
/// (projected) first start. A start whose marginal likelihood cannot be evaluated (e.g. a Gram
/// matrix that stays non-positive-definite) is skipped with a `tracing::debug`; trial points
/// that fail inside a run count as `+∞` and are backed out of.
///
/// `init_noise_var` and `opts.fixed_noise` are in model units (see [`ExactGp::fit`]); with
/// `fit_opts.standardize` the likelihood maximised is that of the standardised outputs.
///
/// Errors: invalid options or hyperparameters, data errors from [`ExactGp::fit`], and
/// [`GpError::Numerical`] (or the last start's error) when every start fails.
pub fn fit_ml2<K: Kernel + Clone>(
    kernel: K,
    x: MatRef<'_, f64>,
    y: &[f64],
    init_noise_var: f64,
    fit_opts: FitOptions,
    opts: &Ml2Options,
) -> Result<ExactGp<K>> {
    let np = kernel.n_params();
    let mut bounds = kernel.log_param_bounds();
    if bounds.len() != np {
        return Err(GpError::DimensionMismatch {
            what: "kernel log_param_bounds",
            expected: np,
            got: bounds.len(),
        });
    }
    for &b in &bounds {
        check_log_bounds("kernel log_param_bounds (ML-II needs a finite box)", b)?;
    }
    if opts.max_iters == 0 {
        return Err(GpError::InvalidArgument {
            what: "Ml2Options::max_iters",
            reason: "must be at least 1".into(),
        });
    }
    let log_fixed_noise = match opts.fixed_noise {
        Some(v) => {
            check_noise("Ml2Options::fixed_noise", v)?;
            Some(v.ln())
        }
        None => {
            check_log_bounds("Ml2Options::noise_bounds", opts.noise_bounds)?;
            check_noise("init_noise_var", init_noise_var)?;
            bounds.push(opts.noise_bounds);
            None
        }
    };
    validate_data(&kernel, x, y)?;
    let mut template = kernel.log_params();
    template.push(log_fixed_noise.unwrap_or(init_noise_var.ln()));
    let mut starts: Vec<Vec<f64>> = vec![template[..bounds.len()]
        .iter()
        .zip(&bounds)
        .map(|(&v, &(lo, hi))| v.clamp(lo, hi))
        .collect()];
    starts.extend(random_starts(&bounds, opts.restarts, opts.seed)?);
    let lbfgs = ml2_lbfgs_options(opts.max_iters);
    let scaling = if fit_opts.standardize {
        OutputScaling::from_data(y)
    } else {
        OutputScaling::IDENTITY
    };
    let ys: Vec<f64> = y.iter().map(|&v| scaling.to_model(v)).collect();
    // The starts are independent, so they run in parallel, each with its own n×n buffers and
    // sequential faer kernels inside (the starts already keep the cores busy); `best_of` picks
    // the winner in start order, so the result does not depend on the number of threads.
    let runs: Vec<(Result<OptResult>, Option<GpError>)> = run_in_start_order(starts.len(), |i| {
        let x0 = &starts[i];
        let mut full = template.clone();
        let mut ws = LmlWorkspace::new(x.nrows(), Par::Seq);
        // The last evaluation error, reported if every start fails.
        let mut last_error = None;
        // The log-parameters whose factor is in `ws`, with their lml (`None` when the last
        // value evaluation failed): the line search asks for the value first and for the
        // gradient (K⁻¹, two thirds of the work) only at trials it may accept.
        let mut factored: Option<(Vec<f64>, f64)> = None;
        let mut objective = |theta: &[f64], grad: Option<&mut [f64]>| -> f64 {
            full[..theta.len()].copy_from_slice(theta);
            let want_grad = grad.is_some();
            let eval = split_log_params(&kernel, &full).and_then(|(k, noise_var)| {
                let lml = match &factored {
                    Some((at, lml)) if at.as_slice() == theta => *lml,
                    _ => {
                        factored = None;
                        let lml = lml_in(&k, noise_var, x, &ys, &fit_opts.jitter, &mut ws)?;
                        factored = Some((theta.to_vec(), lml));
                        lml
                    }
                };
                let g = want_grad.then(|| lml_grad_in(&k, noise_var, x, &mut ws));
                Ok((lml, g))
            });
            match eval {
                Ok((lml, g)) if lml.is_finite() => {
                    if let (Some(out), Some(g)) = (grad, g) {
                        for (gi, &v) in out.iter_mut().zip(&g) {
                            *gi = -v;
                        }
                    }
                    -lml
                }
                Ok(_) => f64::INFINITY,
                Err(e) => {
                    tracing::trace!(error = %e, "fit_ml2: trial hyperparameters rejected");
                    last_error = Some(e);
                    f64::INFINITY
                }
            }
        };
        let run = minimize_bounded_value_first(&mut objective, x0, &bounds, &lbfgs);
        (run, last_error)
    });
    let last_eval_error = runs.iter().rev().find_map(|(_, e)| e.clone());
    let best =
        best_of(runs.into_iter().map(|(r, _)| r)).map_err(|e| match (&e, last_eval_error) {
            (GpError::Numerical { .. }, Some(eval_err)) => eval_err,
            _ => e,
        })?;
    tracing::debug!(lml = -best.f, params = ?best.x, "fit_ml2: best start");
    let mut k = kernel.clone();
    k.set_log_params(&best.x[..np])?;
    let noise = match opts.fixed_noise {
        Some(v) => v,
        None => best.x[np].exp(),
    };
    ExactGp::fit(k, x, y, noise, fit_opts)
}

/// `job(0), …, job(n − 1)` on the rayon pool, returned in index order. Each worker takes the
/// next index from a shared counter (list scheduling in start order), so a long start is
/// paired with whatever remains rather than with a fixed half of the list as a recursive
/// `par_iter` split may do: 6 ML-II starts of 19/73/86/72/48/9 evaluations (n = 500, d = 6)
/// finish on 2 threads after 154 evaluations this way, the best any assignment can do. Which
/// thread runs a job never changes its result.
fn run_in_start_order<T: Send + Sync>(n: usize, job: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let slots: Vec<OnceLock<T>> = (0..n).map(|_| OnceLock::new()).collect();
    let workers = rayon::current_num_threads().clamp(1, n.max(1));
    rayon::scope(|s| {
        for _ in 0..workers {
            s.spawn(|_| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    break;
                }
                // Each index is taken exactly once, so the slot is still empty.
                let _ = slots[i].set(job(i));
            });
        }
    });
    slots
        .into_iter()
        .map(|slot| slot.into_inner().expect("every index below n is run once"))
        .collect()
}

/// H-slice burn-in: the first 150 states are dropped (ch. 6 §1.4).
pub const HSLICE_BURN_IN: usize = 150;
/// H-slice thinning: every 3rd state after the burn-in is kept (ch. 6 §1.4).
pub const HSLICE_THIN: usize = 3;
/// Default number of hyperparameter samples `|E|` (the reference code's default, ch. 6 §1.4).
pub const HSLICE_DEFAULT_SAMPLES: usize = 10;

/// What prior a log-parameter gets in H-slice.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ParamRole {
    /// `ξ = log ℓ` with `ℓ ~ Gamma`.
    LogLengthscale,
    /// `ξ = log λ` with `λ = 1/ℓ` a rate (Laplace kernel) and `ℓ ~ Gamma`.
    LogRate,
    /// Flat in `ξ` within the bounds.
    Flat,
}

/// The H-slice prior (ch. 6 §1.4): flat on `log s²` and `log σ²` within their bounds, and
/// `ℓ_j ~ Gamma(shape, rate)` (mean `shape/rate`) on every lengthscale, sampled in log space
/// with the log-Jacobian, so that `ξ = log ℓ` has log-density
/// `shape·ξ − rate·e^ξ + const` (= `(shape − 1) log ℓ − rate·ℓ + log ℓ`).
///
/// Which kernel log-parameters are lengthscales is read from [`Kernel::param_names`]: a name
/// whose last `.`-separated part starts with `log_lengthscale` (SE-ARD, Matérn, additive
/// groups) gets the Gamma prior on `ℓ`; one starting with `log_rate` (the Laplace kernel's
/// `λ = 1/ℓ`) gets the same prior on `ℓ = 1/λ`; every other parameter is flat.
#[derive(Debug, Clone, PartialEq)]
pub struct HyperPrior {
    /// Gamma shape of each lengthscale prior (2.5).
    pub lengthscale_shape: f64,
    /// Gamma rate of each lengthscale prior (5, so mean 0.5 and variance 0.1).
    pub lengthscale_rate: f64,
    /// Where the chain starts every lengthscale (0.3).
    pub initial_lengthscale: f64,
    /// Support of the flat prior on `log σ²` (model units).
    pub log_noise_bounds: (f64, f64),
    /// Initial slice width in log space for every coordinate \[A\].
    pub slice_width: f64,
}

impl Default for HyperPrior {
    /// The ch. 6 §1.4 numbers: Gamma(2.5, 5), start at ℓ = 0.3; `σ² ∈ [1e-6, 10]` and slice
    /// width 1 (one e-fold) are our choices \[A\].
    fn default() -> Self {
        Self {
            lengthscale_shape: 2.5,
            lengthscale_rate: 5.0,
            initial_lengthscale: 0.3,
            log_noise_bounds: Ml2Options::default().noise_bounds,
            slice_width: 1.0,
        }
    }
}

impl HyperPrior {
    /// Log-density (up to a constant) of `ξ = log ℓ` under the Gamma prior on `ℓ`, Jacobian
    /// included: `shape·ξ − rate·e^ξ`.
    pub fn log_lengthscale_density(&self, log_lengthscale: f64) -> f64 {
        self.lengthscale_shape * log_lengthscale - self.lengthscale_rate * log_lengthscale.exp()
    }

    fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("HyperPrior::lengthscale_shape", self.lengthscale_shape),
            ("HyperPrior::lengthscale_rate", self.lengthscale_rate),
            ("HyperPrior::initial_lengthscale", self.initial_lengthscale),
            ("HyperPrior::slice_width", self.slice_width),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(GpError::InvalidHyperparameter {
                    name: name.into(),
                    value: v,
                    reason: "must be positive and finite",
                });
            }
        }
        check_log_bounds("HyperPrior::log_noise_bounds", self.log_noise_bounds)
    }

    fn role(name: &str) -> ParamRole {
        let last = name.rsplit('.').next().unwrap_or(name);
        if last.starts_with("log_lengthscale") {
            ParamRole::LogLengthscale
        } else if last.starts_with("log_rate") {
            ParamRole::LogRate
        } else {
            ParamRole::Flat
        }
    }

    fn log_density(&self, role: ParamRole, xi: f64) -> f64 {
        match role {
            ParamRole::LogLengthscale => self.log_lengthscale_density(xi),
            ParamRole::LogRate => self.log_lengthscale_density(-xi),
            ParamRole::Flat => 0.0,
        }
    }
}

/// H-slice with default [`FitOptions`]: see [`sample_hyperparameters_with`].
pub fn sample_hyperparameters<K: Kernel + Clone>(
    kernel: K,
    x: MatRef<'_, f64>,
    y: &[f64],
    noise_var: f64,
    prior: &HyperPrior,
    n_samples: usize,
    seed: u64,
) -> Result<Vec<ExactGp<K>>> {
    sample_hyperparameters_with(
        kernel,
        x,
        y,
        noise_var,
        prior,
        n_samples,
        FitOptions::default(),
        seed,
    )
}

/// The ch. 6 §1.4 "H-slice" protocol: `n_samples = |E|` draws of the hyperparameters from
/// their posterior under `prior`, each returned as a fitted [`ExactGp`].
///
/// The chain runs over `η = [kernel log-params…, log σ²]` inside `kernel.log_param_bounds()`
/// and `prior.log_noise_bounds`, with log-density `log p(y | X, η) + Σ log-prior` (a Gram
/// matrix that cannot be factorised counts as `−∞`). It starts with every lengthscale at
/// `prior.initial_lengthscale`, the other kernel parameters at their current values and the
/// noise at `noise_var` (each clamped into its bounds), and performs `(n_samples + 50)·3`
/// coordinate-wise slice-sampling sweeps ([`slice_sample`]), drops the first 150
/// ([`HSLICE_BURN_IN`]) and keeps every 3rd ([`HSLICE_THIN`]). Deterministic given `seed`.
///
/// Errors: invalid prior, bounds or data; [`GpError::Numerical`] when the start point has no
/// finite posterior density.
#[allow(clippy::too_many_arguments)]
pub fn sample_hyperparameters_with<K: Kernel + Clone>(
    kernel: K,
    x: MatRef<'_, f64>,
    y: &[f64],
    noise_var: f64,
    prior: &HyperPrior,
    n_samples: usize,
    fit_opts: FitOptions,
    seed: u64,
) -> Result<Vec<ExactGp<K>>> {
    prior.validate()?;
    check_noise("noise_var", noise_var)?;
    if n_samples == 0 {
        return Err(GpError::InvalidArgument {
            what: "sample_hyperparameters n_samples",
            reason: "need at least one sample".into(),
        });
    }
    let np = kernel.n_params();
    let roles: Vec<ParamRole> = kernel
        .param_names()
        .iter()
        .map(|n| HyperPrior::role(n))
        .chain(std::iter::once(ParamRole::Flat))
        .collect();
    let mut bounds = kernel.log_param_bounds();
    for &b in &bounds {
        check_log_bounds("kernel log_param_bounds (H-slice needs a finite box)", b)?;
    }
    bounds.push(prior.log_noise_bounds);
    let log_l0 = prior.initial_lengthscale.ln();
    let mut start = kernel.log_params();
    start.push(noise_var.ln());
    for ((v, role), &(lo, hi)) in start.iter_mut().zip(&roles).zip(&bounds) {
        *v = match role {
            ParamRole::LogLengthscale => log_l0,
            ParamRole::LogRate => -log_l0,
            ParamRole::Flat => *v,
        }
        .clamp(lo, hi);
    }
    // Data errors surface here, before any sampling.
    let mut k0 = kernel.clone();
    k0.set_log_params(&start[..np])?;
    let base = ExactGp::fit(k0, x, y, start[np].exp(), fit_opts).map_err(|e| match e {
        GpError::NotPositiveDefinite { .. } => GpError::Numerical {
            what: "sample_hyperparameters",
            reason: format!("no finite posterior density at the chain's start {start:?}: {e}"),
        },
        e => e,
    })?;

    let mut log_posterior = |eta: &[f64]| -> f64 {
        let log_prior: f64 = eta
            .iter()
            .zip(&roles)
            .map(|(&v, &r)| prior.log_density(r, v))
            .sum();
        match base.refit_with_log_params(eta) {
            Ok(gp) => gp.log_marginal_likelihood() + log_prior,
            Err(_) => f64::NEG_INFINITY,
        }
    };
    let widths = vec![prior.slice_width; np + 1];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let states = slice_sample(
        &mut log_posterior,
        &start,
        &bounds,
        &widths,
        n_samples,
        HSLICE_BURN_IN,
        HSLICE_THIN,
        &mut rng,
    )?;
    states
        .iter()
        .map(|eta| base.refit_with_log_params(eta))
        .collect()
}

#[cfg(test)]
mod tests;
