//! Hyperparameters for a structure, and the two structure-search protocols of ch. 6 §5.3:
//! the [C] alternation of per-group ML-II and Gibbs ("S-gibbs" as the MES code runs it), and
//! "S-random" (best of random structure/hyperparameter pairs by marginal likelihood).

use super::gibbs::{draw_prior, learn_structure_gibbs, GibbsOptions, GibbsResult};
use super::{
    check_data, check_labels, groups_from_labels, occupied_labels, structure_log_likelihood,
    StructureBounds, StructureHypers,
};
use crate::cholesky::JitterPolicy;
use crate::error::{GpError, Result};
use crate::exact::{lml_and_grad_at, ExactGp, FitOptions};
use crate::kernel::{Additive, Kernel};
use crate::optim::{minimize_bounded, LbfgsbOptions};
use faer::MatRef;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Settings of [`fit_group_hypers`]: the ch. 6 §5.3 [C] optimiser ("best of 1000 random points,
/// then one bounded local run") inside the [C] per-group bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupMl2Options {
    /// Per-group box on `[log(1/ℓ²), log s², log σ²]`.
    pub bounds: StructureBounds,
    /// Random points scored before the local run (1000 [C]).
    pub n_random: usize,
    /// The bounded local run (projected L-BFGS from the best random point).
    pub local: LbfgsbOptions,
    /// Seed of the random points.
    pub seed: u64,
}

impl Default for GroupMl2Options {
    /// [C] bounds, 1000 random points, one local run of at most 100 iterations / 220
    /// evaluations (SciPy's L-BFGS-B tolerances).
    fn default() -> Self {
        Self {
            bounds: StructureBounds::default(),
            n_random: 1000,
            local: LbfgsbOptions {
                max_iters: 100,
                max_evals: 220,
                ..LbfgsbOptions::default()
            },
            seed: 0,
        }
    }
}

/// What [`fit_group_hypers`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupHyperFit {
    /// The input hyperparameters with the occupied labels' `s_m²`, `σ_m²` and every
    /// dimension's `1/ℓ²` (its group's shared value) replaced by the optimum.
    pub hypers: StructureHypers,
    /// `log p(y | X, z, hypers)` at the optimum (all points).
    pub loglik: f64,
    /// Likelihood evaluations spent (random points plus the local run).
    pub evals: usize,
}

/// The per-group ML-II of ch. 6 §5.3 [C]: given `z`, maximise `log p(y | X, z, η)` over one
/// `(log(1/ℓ_m²), log s_m², log σ_m²)` per non-empty group (the lengthscale shared by the
/// group's dims, total noise `Σ_m σ_m²`) inside `opts.bounds`, by the best of `opts.n_random`
/// uniform points (plus the current hyperparameters, projected into the box: the group's mean
/// `log(1/ℓ²)`) followed by one bounded L-BFGS run with the analytic gradient.
///
/// Outputs are not standardised (ch. 6 §0). Errors: bad data, hyperparameters, labels or
/// bounds, and [`GpError::Numerical`] when no start point has a finite likelihood.
pub fn fit_group_hypers(
    x: MatRef<'_, f64>,
    y: &[f64],
    z: &[usize],
    current: &StructureHypers,
    opts: &GroupMl2Options,
) -> Result<GroupHyperFit> {
    check_data(x, y)?;
    let d = x.ncols();
    current.validate(d)?;
    check_labels(z, d, current.n_labels())?;
    opts.bounds.validate()?;
    let labels = occupied_labels(z);
    let groups = groups_from_labels(z);
    let box3 = opts.bounds.per_group();
    let bounds: Vec<(f64, f64)> = labels.iter().flat_map(|_| box3).collect();
    let guess: Vec<f64> = labels
        .iter()
        .zip(&groups)
        .flat_map(|(&m, dims)| {
            let log_l = dims
                .iter()
                .map(|&j| current.inv_sq_lengthscales[j].ln())
                .sum::<f64>()
                / dims.len() as f64;
            [
                log_l,
                current.signal_vars[m].ln(),
                current.noise_vars[m].ln(),
            ]
        })
        .zip(&bounds)
        .map(|(v, &(lo, hi))| if v.is_nan() { lo } else { v.clamp(lo, hi) })
        .collect();

    let objective = TiedObjective {
        x,
        y,
        groups: &groups,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut best: Option<(Vec<f64>, f64)> = None;
    let mut evals = 0;
    let mut consider = |theta: Vec<f64>, evals: &mut usize| {
        *evals += 1;
        if let Some(v) = objective.value(&theta) {
            if best.as_ref().is_none_or(|(_, b)| v > *b) {
                best = Some((theta, v));
            }
        }
    };
    consider(guess, &mut evals);
    for _ in 0..opts.n_random {
        let theta = bounds
            .iter()
            .map(|&(lo, hi)| lo + (hi - lo) * rng.random::<f64>())
            .collect();
        consider(theta, &mut evals);
    }
    let (start, start_lml) = best.ok_or_else(|| GpError::Numerical {
        what: "fit_group_hypers",
        reason: format!(
            "no finite marginal likelihood at any of the {} start points",
            opts.n_random + 1
        ),
    })?;
    let mut f = |theta: &[f64], grad: &mut [f64]| -> f64 {
        match objective.value_grad(theta) {
            Some((v, g)) => {
                for (o, gi) in grad.iter_mut().zip(g) {
                    *o = -gi;
                }
                -v
            }
            None => f64::INFINITY,
        }
    };
    let (theta, lml) = match minimize_bounded(&mut f, &start, &bounds, &opts.local) {
        Ok(r) => {
            evals += r.evals;
            if -r.f >= start_lml {
                (r.x, -r.f)
            } else {
                (start, start_lml)
            }
        }
        Err(GpError::Numerical { .. }) => (start, start_lml),
        Err(e) => return Err(e),
    };
    let mut hypers = current.clone();
    for ((&m, dims), t) in labels.iter().zip(&groups).zip(theta.chunks_exact(3)) {
        for &j in dims {
            hypers.inv_sq_lengthscales[j] = t[0].exp();
        }
        hypers.signal_vars[m] = t[1].exp();
        hypers.noise_vars[m] = t[2].exp();
    }
    Ok(GroupHyperFit {
        hypers,
        loglik: lml,
        evals,
    })
}

/// `log p(y | X, θ)` of the additive SE GP with per-group tied parameters
/// `θ = [log(1/ℓ_m²), log s_m², log σ_m²]_m` (groups in order).
pub(super) struct TiedObjective<'a> {
    pub(super) x: MatRef<'a, f64>,
    pub(super) y: &'a [f64],
    pub(super) groups: &'a [Vec<usize>],
}

impl TiedObjective<'_> {
    /// The kernel and total noise that `θ` describes.
    fn kernel(&self, theta: &[f64]) -> Option<(Additive<crate::kernel::SeArd>, f64)> {
        let s2: Vec<f64> = theta.chunks_exact(3).map(|t| t[1].exp()).collect();
        let ls: Vec<f64> = theta.chunks_exact(3).map(|t| (-0.5 * t[0]).exp()).collect();
        let noise: f64 = theta.chunks_exact(3).map(|t| t[2].exp()).sum();
        let k = Additive::se_groups(self.groups.to_vec(), &s2, &ls).ok()?;
        Some((k, noise))
    }

    pub(super) fn value(&self, theta: &[f64]) -> Option<f64> {
        let (k, noise) = self.kernel(theta)?;
        let gp = ExactGp::fit(k, self.x, self.y, noise, FitOptions::default()).ok()?;
        let v = gp.log_marginal_likelihood();
        v.is_finite().then_some(v)
    }

    /// Value and gradient in `θ`: from the [`Additive`] gradient by the chain rule,
    /// `∂/∂log(1/ℓ_m²) = −½ Σ_{j∈A_m} ∂/∂log ℓ_j` and `∂/∂log σ_m² = (σ_m²/σ²) ∂/∂log σ²`.
    pub(super) fn value_grad(&self, theta: &[f64]) -> Option<(f64, Vec<f64>)> {
        let (k, noise) = self.kernel(theta)?;
        let mut p = k.log_params();
        p.push(noise.ln());
        let (v, g) = lml_and_grad_at(&k, self.x, self.y, &p, FitOptions::default()).ok()?;
        if !v.is_finite() || g.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let g_noise = *g.last()?;
        let mut out = Vec::with_capacity(theta.len());
        for (m, t) in theta.chunks_exact(3).enumerate() {
            let r = k.param_range(m);
            let gl: f64 = g[r.start + 1..r.end].iter().sum();
            out.extend([-0.5 * gl, g[r.start], g_noise * t[2].exp() / noise]);
        }
        Some((v, out))
    }
}

/// Settings of [`learn_structure_and_hypers`].
#[derive(Debug, Clone, PartialEq)]
pub struct AlternationOptions {
    /// Rounds of (ML-II given z, then Gibbs given the hyperparameters): 2 [C].
    pub rounds: usize,
    /// The Gibbs schedule (default: the [C] MES-code schedule). Its `seed` is replaced by one
    /// derived from [`AlternationOptions::seed`]; its `initial_z`, if set, starts the first
    /// round.
    pub gibbs: GibbsOptions,
    /// The per-group ML-II (its `seed` is likewise derived).
    pub ml2: GroupMl2Options,
    /// Run one more ML-II on the final structure. `false` ([C]) returns the hyperparameters
    /// the last Gibbs run used.
    pub refit_after: bool,
    /// Master seed.
    pub seed: u64,
}

impl Default for AlternationOptions {
    fn default() -> Self {
        Self {
            rounds: 2,
            gibbs: GibbsOptions::default(),
            ml2: GroupMl2Options::default(),
            refit_after: false,
            seed: 0,
        }
    }
}

/// One round of the alternation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlternationRound {
    /// The structure the ML-II step was given.
    pub z_before: Vec<usize>,
    /// The hyperparameters the ML-II step found (and the Gibbs step used).
    pub hypers: StructureHypers,
    /// `log p(y | X, z_before, hypers)` on all points.
    pub ml2_loglik: f64,
    /// The Gibbs run given `hypers`.
    pub gibbs: GibbsResult,
}

/// What [`learn_structure_and_hypers`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StructureFit {
    /// The learned structure (the best sample of the last Gibbs run).
    pub z: Vec<usize>,
    /// Its hyperparameters.
    pub hypers: StructureHypers,
    /// `log p(y | X, z, hypers)` on all points.
    pub loglik: f64,
    /// Every round, in order.
    pub rounds: Vec<AlternationRound>,
}

/// The ch. 6 §5.3 [C] structure learner: starting from `initial` hyperparameters and
/// `opts.gibbs.initial_z` (or a prior draw), alternate `opts.rounds` times between the
/// per-group ML-II of [`fit_group_hypers`] given `z` (all points) and
/// [`learn_structure_gibbs`] given the hyperparameters (warm-started at `z`, at most
/// `opts.gibbs.max_points` points); `z` becomes the Gibbs run's best sample.
///
/// After each ML-II the empty labels get back their `initial` `s_m²` and `σ_m²`, so a new group
/// opened by the sampler starts from the initial setting rather than from values fitted to
/// whatever group once held that label. Deterministic given `opts.seed`.
pub fn learn_structure_and_hypers(
    x: MatRef<'_, f64>,
    y: &[f64],
    initial: &StructureHypers,
    opts: &AlternationOptions,
) -> Result<StructureFit> {
    check_data(x, y)?;
    let d = x.ncols();
    initial.validate(d)?;
    if opts.rounds == 0 {
        return Err(GpError::InvalidArgument {
            what: "AlternationOptions::rounds",
            reason: "need at least one round".into(),
        });
    }
    opts.gibbs.validate(d, initial.n_labels())?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut z = match &opts.gibbs.initial_z {
        Some(z) => {
            check_labels(z, d, initial.n_labels())?;
            z.clone()
        }
        None => draw_prior(
            d,
            initial.n_labels(),
            opts.gibbs.alpha,
            opts.gibbs.cap_at(0),
            &mut rng,
        )?,
    };
    let ml2_step = |z: &[usize], current: &StructureHypers, seed: u64| -> Result<GroupHyperFit> {
        let ml2 = GroupMl2Options {
            seed,
            ..opts.ml2.clone()
        };
        let mut fit = fit_group_hypers(x, y, z, current, &ml2)?;
        let occupied = occupied_labels(z);
        for m in 0..initial.n_labels() {
            if occupied.binary_search(&m).is_err() {
                fit.hypers.signal_vars[m] = initial.signal_vars[m];
                fit.hypers.noise_vars[m] = initial.noise_vars[m];
            }
        }
        Ok(fit)
    };
    let mut hypers = initial.clone();
    let mut rounds = Vec::with_capacity(opts.rounds);
    for _ in 0..opts.rounds {
        let fit = ml2_step(&z, &hypers, rng.next_u64())?;
        hypers = fit.hypers;
        let gibbs_opts = GibbsOptions {
            initial_z: Some(z.clone()),
            seed: rng.next_u64(),
            ..opts.gibbs.clone()
        };
        let gibbs = learn_structure_gibbs(x, y, &hypers, &gibbs_opts)?;
        let z_before = std::mem::replace(&mut z, gibbs.best_z.clone());
        rounds.push(AlternationRound {
            z_before,
            hypers: hypers.clone(),
            ml2_loglik: fit.loglik,
            gibbs,
        });
    }
    if opts.refit_after {
        hypers = ml2_step(&z, &hypers, rng.next_u64())?.hypers;
    }
    let loglik = structure_log_likelihood(x, y, &z, &hypers, JitterPolicy::default())?;
    Ok(StructureFit {
        z,
        hypers,
        loglik,
        rounds,
    })
}

/// What [`learn_structure_random`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RandomStructureResult {
    /// The best structure.
    pub z: Vec<usize>,
    /// Its hyperparameters (`M = d` labels; `1/ℓ²` shared within each group).
    pub hypers: StructureHypers,
    /// `log p(y_eval | X_eval, z, hypers)`.
    pub loglik: f64,
    /// Candidates whose Gram could not be factorised (skipped).
    pub n_failed: usize,
}

/// "S-random" (ch. 6 §5.3 [T], candidate distribution [A]): draw `n_candidates` (10⁴ in the
/// thesis) pairs of a structure `z_j ~ U{0..d−1}` and per-label log-hyperparameters
/// `(log(1/ℓ_m²), log s_m², log σ_m²)` uniform in `bounds`, score each by
/// `log p(y_eval | X_eval)` (the thesis uses 500 uniform random points of the domain) and return
/// the best; the run then keeps it fixed. Deterministic given `seed`; ties go to the earlier
/// candidate.
///
/// Errors: bad data or bounds, `n_candidates = 0`, and [`GpError::Numerical`] when no candidate
/// has a finite likelihood.
pub fn learn_structure_random(
    x_eval: MatRef<'_, f64>,
    y_eval: &[f64],
    n_candidates: usize,
    bounds: &StructureBounds,
    seed: u64,
) -> Result<RandomStructureResult> {
    check_data(x_eval, y_eval)?;
    bounds.validate()?;
    if n_candidates == 0 {
        return Err(GpError::InvalidArgument {
            what: "learn_structure_random n_candidates",
            reason: "need at least one candidate".into(),
        });
    }
    let d = x_eval.ncols();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let uniform = |rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)| lo + (hi - lo) * rng.random::<f64>();
    let mut best: Option<RandomStructureResult> = None;
    let mut n_failed = 0;
    for _ in 0..n_candidates {
        let z: Vec<usize> = (0..d).map(|_| rng.random_range(0..d)).collect();
        let mut log_l = Vec::with_capacity(d);
        let mut hypers = StructureHypers {
            inv_sq_lengthscales: Vec::with_capacity(d),
            signal_vars: Vec::with_capacity(d),
            noise_vars: Vec::with_capacity(d),
        };
        for _ in 0..d {
            log_l.push(uniform(&mut rng, bounds.log_inv_sq_lengthscale));
            hypers
                .signal_vars
                .push(uniform(&mut rng, bounds.log_signal_var).exp());
            hypers
                .noise_vars
                .push(uniform(&mut rng, bounds.log_noise_var).exp());
        }
        hypers.inv_sq_lengthscales = z.iter().map(|&m| log_l[m].exp()).collect();
        match structure_log_likelihood(x_eval, y_eval, &z, &hypers, JitterPolicy::default()) {
            Ok(ll) if ll.is_finite() => {
                if best.as_ref().is_none_or(|b| ll > b.loglik) {
                    best = Some(RandomStructureResult {
                        z,
                        hypers,
                        loglik: ll,
                        n_failed: 0,
                    });
                }
            }
            Ok(_) | Err(GpError::NotPositiveDefinite { .. }) => n_failed += 1,
            Err(e) => return Err(e),
        }
    }
    let mut best = best.ok_or_else(|| GpError::Numerical {
        what: "learn_structure_random",
        reason: format!("none of the {n_candidates} candidates has a finite likelihood"),
    })?;
    best.n_failed = n_failed;
    Ok(best)
}
