//! Collapsed Gibbs sampling of the additive structure `z` (thesis §8.3; spec ch. 8 §2.1–2.2,
//! ch. 6 §5.3 "S-gibbs").
//!
//! Model: `θ ~ Dir(α)` over `M` labels, `z_j ~ Cat(θ)`, `f = Σ_m f^{(m)}(x_{A_m})`. With `θ`
//! integrated out the Gibbs conditional of dimension `j` is
//! `p(z_j = m | z_¬j, D) ∝ p(D | z_j = m, z_¬j) · (|A_m^{¬j}| + α)`, i.e. the log-weight
//! `φ_m = −½ yᵀK_m⁻¹y − ½ log|K_m| + log(|A_m^{¬j}| + α)` with `K_m` the additive Gram (plus
//! noise) after moving `j` into group `m`. It is sampled with the Gumbel-max trick
//! `z_j = argmax_m φ_m + G_m`. All empty labels with equal hyperparameters have the same
//! likelihood, so it is computed once per class of such labels.
//!
//! Efficiency: the sampler keeps every non-empty group's Gram `G_m` and their sum. Moving `j`
//! out of its group `a` rebuilds `G_a^{¬j}` from the group's other dims (no division, so no
//! underflow trouble), and adding `j` to group `m` multiplies `G_m` by `exp(−½ l_j Δ_j²)`, so a
//! candidate Gram is `base + G_m ⊙ expm1(−½ l_j Δ_j²)`: O(n²) fused multiply-adds, then one
//! Cholesky and one triangular solve.
//!
//! Opt-in, not in the thesis: [`GibbsOptions::split_merge`] adds random split-merge
//! Metropolis–Hastings proposals after every sweep (module `split_merge`), which move whole
//! groups and keep the same posterior stationary.

mod split_merge;
mod state;

use super::{check_data, check_labels, StructureHypers};
use crate::cholesky::JitterPolicy;
use crate::error::{GpError, Result};
use faer::{Mat, MatRef};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Gamma};
use serde::{Deserialize, Serialize};
use state::GibbsState;

/// How the empty labels enter the Gibbs conditional (ch. 8 §2.2 and §9 item 8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum NewGroupWeight {
    /// Exact collapsed Gibbs: each of the `M − K_g^{¬j}` empty labels is a candidate with prior
    /// weight `α` (the thesis and the SKL Matlab code). Empty labels with equal
    /// hyperparameters are pooled into one candidate of weight `(count)·α` (same distribution,
    /// one likelihood evaluation).
    #[default]
    PerEmptyLabel,
    /// One "new group" candidate (the lowest empty label) with weight `α`: EBO code parity.
    Single,
}

/// Settings of [`learn_structure_gibbs`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GibbsOptions {
    /// Dirichlet concentration `α` of every label (1.0; ch. 8 reports insensitivity in
    /// `[0.2, 5]`).
    pub alpha: f64,
    /// Number of sweeps (each visits every dimension once).
    pub sweeps: usize,
    /// Sweeps whose end states are not kept in [`GibbsResult::samples`].
    pub burn_in: usize,
    /// Largest group size allowed while the cap is in force (`None`: no cap).
    pub max_group_size: Option<usize>,
    /// First sweep with the cap in force. When it is > 0 the chain is reset to the best
    /// structure found so far at the start of that sweep, and the best is then tracked among
    /// structures that respect the cap ([C] schedule: no cap in the first half, reset at the
    /// half-way point, cap 5 in the second half).
    pub size_cap_from_sweep: usize,
    /// How empty labels are weighted (see [`NewGroupWeight`]).
    pub new_group_weight: NewGroupWeight,
    /// Count dimension `j` itself in the prior term, i.e. `log(|A_m^{¬j}| + 1 + α)` for occupied
    /// and `log(1 + α)` for empty labels ([C] compat flag, pitfall P11). `false` (default) is
    /// the correct collapsed conditional.
    pub count_self: bool,
    /// Use only the first `max_points` observations ([C]: 750). `None`: all.
    pub max_points: Option<usize>,
    /// Visit the dimensions in a fresh random order every sweep instead of `0..d` ([C] fixed).
    pub shuffle_dims: bool,
    /// Starting structure (warm start). `None`: a draw from the prior `θ ~ Dir(α)`,
    /// `z_j ~ Cat(θ)` (respecting the cap if it is in force from the first sweep).
    pub initial_z: Option<Vec<usize>>,
    /// Jitter escalation for each candidate's Cholesky.
    pub jitter: JitterPolicy,
    /// Seed of the chain (prior draw, Gumbel noise, dimension order).
    pub seed: u64,
    /// Random split-merge Metropolis–Hastings proposals after every sweep (Jain & Neal 2004:
    /// an ordered pair of dims `(i, j)`; if they share a group, split it, `j` to a random
    /// empty label and every other member following `j` with probability ½; otherwise merge
    /// the two groups or re-split their union (w.p. ½ each); accepted by the MH ratio).
    /// **Not in the thesis**, which runs plain single-site
    /// Gibbs (the default, 0): an opt-in remedy for chains trapped in coarse or over-split
    /// modes when the data are informative. It keeps the exact collapsed posterior of §8.3
    /// stationary, so it needs `count_self = false` and [`NewGroupWeight::PerEmptyLabel`].
    /// With 0 no extra random numbers are drawn (bit-identical to the plain sampler).
    #[serde(default)]
    pub split_merge: usize,
}

impl Default for GibbsOptions {
    /// The ch. 6 §5.3 [C] schedule (MES code): 10 sweeps, the first 5 without a size limit,
    /// reset to the best at sweep 5, then groups of at most 5 dims; at most 750 points;
    /// `α = 1`; burn-in 5; the exact conditional (`count_self = false`, per-empty-label weights).
    fn default() -> Self {
        Self {
            alpha: 1.0,
            sweeps: 10,
            burn_in: 5,
            max_group_size: Some(5),
            size_cap_from_sweep: 5,
            new_group_weight: NewGroupWeight::PerEmptyLabel,
            count_self: false,
            max_points: Some(750),
            shuffle_dims: false,
            initial_z: None,
            jitter: JitterPolicy::default(),
            seed: 0,
            split_merge: 0,
        }
    }
}

impl GibbsOptions {
    /// The SKL recovery setting of ch. 8 §2.2 [T]: 100 sweeps, burn-in 50, no size cap, at most
    /// 750 points (the Matlab cap; set `max_points = None` for the timing study).
    pub fn skl() -> Self {
        Self {
            sweeps: 100,
            burn_in: 50,
            max_group_size: None,
            size_cap_from_sweep: 0,
            ..Self::default()
        }
    }

    pub(super) fn validate(&self, d: usize, n_labels: usize) -> Result<()> {
        let bad =
            |what: &'static str, reason: String| Err(GpError::InvalidArgument { what, reason });
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(GpError::InvalidHyperparameter {
                name: "GibbsOptions::alpha".into(),
                value: self.alpha,
                reason: "Dirichlet concentration must be positive and finite",
            });
        }
        if self.sweeps == 0 {
            return bad("GibbsOptions::sweeps", "need at least one sweep".into());
        }
        if self.burn_in > self.sweeps {
            return bad(
                "GibbsOptions::burn_in",
                format!("{} exceeds the {} sweeps", self.burn_in, self.sweeps),
            );
        }
        if self.max_points == Some(0) {
            return bad("GibbsOptions::max_points", "must be at least 1".into());
        }
        if let Some(cap) = self.max_group_size {
            if cap == 0 {
                return bad("GibbsOptions::max_group_size", "must be at least 1".into());
            }
            if self.size_cap_from_sweep >= self.sweeps {
                return bad(
                    "GibbsOptions::size_cap_from_sweep",
                    format!(
                        "{} is not below the {} sweeps, so the cap would never apply",
                        self.size_cap_from_sweep, self.sweeps
                    ),
                );
            }
            if d > cap * n_labels {
                return bad(
                    "GibbsOptions::max_group_size",
                    format!("{d} dims cannot fit into {n_labels} labels of at most {cap} dims"),
                );
            }
        }
        split_merge::validate(self)?;
        self.jitter.validate()
    }

    /// The cap in force during sweep `s`.
    pub(super) fn cap_at(&self, s: usize) -> Option<usize> {
        self.max_group_size
            .filter(|_| s >= self.size_cap_from_sweep)
    }
}

/// One candidate of a Gibbs conditional (see [`gibbs_conditional`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GibbsCandidate {
    /// The label `j` would get (for pooled empty labels: the lowest of them).
    pub label: usize,
    /// How many labels the candidate stands for (1, or the size of a pool of empty labels with
    /// equal hyperparameters).
    pub n_labels: usize,
    /// `log p(y | z_j = label, z_¬j)` (`−∞` if its Gram could not be factorised).
    pub loglik: f64,
    /// `loglik + log(prior weight)`: the unnormalised log-probability of the candidate.
    pub log_weight: f64,
}

/// What [`learn_structure_gibbs`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GibbsResult {
    /// The visited structure with the highest data likelihood (respecting the size cap when one
    /// was in force): what SKL uses ([T], ch. 8 §9 item 24).
    pub best_z: Vec<usize>,
    /// `log p(y | X, best_z)` on the points used.
    pub best_loglik: f64,
    /// The chain's last state (EBO leaves use it, ch. 8 §9 item 24).
    pub final_z: Vec<usize>,
    /// `log p(y | X, final_z)`.
    pub final_loglik: f64,
    /// End-of-sweep states of the sweeps after the burn-in.
    pub samples: Vec<Vec<usize>>,
    /// `log p(y | X, z)` of each sample.
    pub sample_logliks: Vec<f64>,
    /// `log p(y | X, z)` at the end of every sweep.
    pub loglik_trace: Vec<f64>,
    /// Number of observations used (`min(n, max_points)`).
    pub n_points: usize,
    /// Accepted split-merge proposals (of `sweeps × split_merge`; 0 for the plain sampler).
    #[serde(default)]
    pub split_merge_accepted: usize,
}

/// Collapsed Gibbs sampling of the additive structure with the SE components of `hypers`
/// (thesis §8.3, ch. 8 §2.2, ch. 6 §5.3; see the module docs).
///
/// Each sweep visits every dimension `j`, scores every allowed label (non-empty groups after
/// removing `j` with fewer than `cap` other dims, plus the empty labels as
/// [`GibbsOptions::new_group_weight`] says) by `φ_m` and moves `j` to
/// `argmax_m φ_m + Gumbel`. Deterministic given `opts.seed`.
///
/// Errors: bad data (sizes, NaN), invalid hyperparameters or options, a bad `initial_z`, and
/// [`GpError::Numerical`] when no candidate of some step has a finite likelihood.
pub fn learn_structure_gibbs(
    x: MatRef<'_, f64>,
    y: &[f64],
    hypers: &StructureHypers,
    opts: &GibbsOptions,
) -> Result<GibbsResult> {
    let (xs, ys) = prepare(x, y, hypers, opts)?;
    let (d, n_labels) = (xs.ncols(), hypers.n_labels());
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let z0 = match &opts.initial_z {
        Some(z) => {
            check_labels(z, d, n_labels)?;
            z.clone()
        }
        None => draw_prior(d, n_labels, opts.alpha, opts.cap_at(0), &mut rng)?,
    };
    let n_points = ys.len();
    let mut state = GibbsState::new(xs, ys, hypers, z0, opts.jitter);
    let mut loglik = state.current_loglik()?;
    let fits = |state: &GibbsState, cap: Option<usize>| {
        cap.is_none_or(|c| state.counts.iter().all(|&k| k <= c))
    };
    let mut best = fits(&state, opts.cap_at(0)).then(|| (state.z.clone(), loglik));
    let mut order: Vec<usize> = (0..d).collect();
    let mut result = GibbsResult {
        best_z: Vec::new(),
        best_loglik: f64::NEG_INFINITY,
        final_z: Vec::new(),
        final_loglik: f64::NEG_INFINITY,
        samples: Vec::new(),
        sample_logliks: Vec::new(),
        loglik_trace: Vec::with_capacity(opts.sweeps),
        n_points,
        split_merge_accepted: 0,
    };
    for sweep in 0..opts.sweeps {
        let cap = opts.cap_at(sweep);
        if sweep > 0 && cap.is_some() && sweep == opts.size_cap_from_sweep {
            // [C]: restart the capped phase from the best structure of the uncapped phase.
            if let Some((z, ll)) = best.take() {
                state.reset(z);
                loglik = ll;
            }
            best = fits(&state, cap).then(|| (state.z.clone(), loglik));
        }
        state.rebuild_sum();
        if opts.shuffle_dims {
            for i in (1..d).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
        }
        for &j in &order {
            loglik = state.gibbs_step(j, opts, cap, &mut rng)?;
            if fits(&state, cap) && best.as_ref().is_none_or(|(_, b)| loglik > *b) {
                best = Some((state.z.clone(), loglik));
            }
        }
        for _ in 0..opts.split_merge {
            let (ll, moved) =
                split_merge::split_merge_step(&mut state, opts.alpha, cap, loglik, &mut rng)?;
            loglik = ll;
            if moved {
                result.split_merge_accepted += 1;
                if fits(&state, cap) && best.as_ref().is_none_or(|(_, b)| loglik > *b) {
                    best = Some((state.z.clone(), loglik));
                }
            }
        }
        result.loglik_trace.push(loglik);
        if sweep >= opts.burn_in {
            result.samples.push(state.z.clone());
            result.sample_logliks.push(loglik);
        }
    }
    // After a full capped sweep the state always respects the cap, so `best` is set; fall back
    // to the final state defensively.
    let (best_z, best_loglik) = best.unwrap_or_else(|| (state.z.clone(), loglik));
    result.best_z = best_z;
    result.best_loglik = best_loglik;
    result.final_z = state.z;
    result.final_loglik = loglik;
    Ok(result)
}

/// The Gibbs conditional of dimension `j` at structure `z`: every candidate with its
/// likelihood and unnormalised log-weight, exactly as a sweep would score them (with
/// `opts.max_group_size` in force, `opts.max_points` applied). Normalising
/// `exp(log_weight)` over the candidates gives `p(z_j = · | z_¬j, D)`.
pub fn gibbs_conditional(
    x: MatRef<'_, f64>,
    y: &[f64],
    z: &[usize],
    j: usize,
    hypers: &StructureHypers,
    opts: &GibbsOptions,
) -> Result<Vec<GibbsCandidate>> {
    let (xs, ys) = prepare(x, y, hypers, opts)?;
    check_labels(z, xs.ncols(), hypers.n_labels())?;
    if j >= xs.ncols() {
        return Err(GpError::InvalidArgument {
            what: "gibbs_conditional dimension j",
            reason: format!("{j} is out of range for {} input dims", xs.ncols()),
        });
    }
    let mut state = GibbsState::new(xs, ys, hypers, z.to_vec(), opts.jitter);
    let prep = state.prepare(j);
    let cands = state.candidates(&prep, opts, opts.max_group_size);
    cands
        .iter()
        .map(|c| {
            let loglik = state.eval(&prep, c)?;
            Ok(GibbsCandidate {
                label: c.label,
                n_labels: c.n_labels,
                loglik,
                log_weight: loglik + c.log_prior,
            })
        })
        .collect()
}

/// Runs `steps` split-merge proposals only (no Gibbs sweeps) from `z0` and returns the state
/// after each: the move alone must leave the posterior stationary.
#[cfg(test)]
pub(super) fn split_merge_chain(
    x: MatRef<'_, f64>,
    y: &[f64],
    hypers: &StructureHypers,
    opts: &GibbsOptions,
    z0: Vec<usize>,
    steps: usize,
) -> Result<Vec<Vec<usize>>> {
    let (xs, ys) = prepare(x, y, hypers, opts)?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut state = GibbsState::new(xs, ys, hypers, z0, opts.jitter);
    let mut loglik = state.current_loglik()?;
    let mut out = Vec::with_capacity(steps);
    for _ in 0..steps {
        loglik = split_merge::split_merge_step(&mut state, opts.alpha, None, loglik, &mut rng)?.0;
        out.push(state.z.clone());
    }
    Ok(out)
}

/// Validates everything and returns the (possibly truncated) data as owned column-major
/// matrix and vector.
fn prepare(
    x: MatRef<'_, f64>,
    y: &[f64],
    hypers: &StructureHypers,
    opts: &GibbsOptions,
) -> Result<(Mat<f64>, Vec<f64>)> {
    check_data(x, y)?;
    let d = x.ncols();
    hypers.validate(d)?;
    opts.validate(d, hypers.n_labels())?;
    let n = opts.max_points.map_or(x.nrows(), |m| m.min(x.nrows()));
    Ok((x.subrows(0, n).to_owned(), y[..n].to_vec()))
}

/// A draw from the prior: `θ ~ Dir(α)`, then `z_j ~ Cat(θ)` restricted to labels with room
/// when `cap` is given.
pub(super) fn draw_prior(
    d: usize,
    n_labels: usize,
    alpha: f64,
    cap: Option<usize>,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<usize>> {
    let gamma = Gamma::new(alpha, 1.0).map_err(|_| GpError::InvalidHyperparameter {
        name: "GibbsOptions::alpha".into(),
        value: alpha,
        reason: "Dirichlet concentration must be positive and finite",
    })?;
    let theta: Vec<f64> = (0..n_labels).map(|_| gamma.sample(rng)).collect();
    let mut counts = vec![0usize; n_labels];
    let mut z = Vec::with_capacity(d);
    for _ in 0..d {
        let open = |m: usize| cap.is_none_or(|c| counts[m] < c);
        let total: f64 = (0..n_labels).filter(|&m| open(m)).map(|m| theta[m]).sum();
        let open_labels: Vec<usize> = (0..n_labels).filter(|&m| open(m)).collect();
        if open_labels.is_empty() {
            return Err(GpError::InvalidArgument {
                what: "GibbsOptions::max_group_size",
                reason: format!(
                    "{d} dims cannot fit into {n_labels} labels of at most {cap:?} dims"
                ),
            });
        }
        let m = if total > 0.0 && total.is_finite() {
            let mut u = rng.random::<f64>() * total;
            let mut pick = *open_labels.last().unwrap_or(&0);
            for &m in &open_labels {
                if u < theta[m] {
                    pick = m;
                    break;
                }
                u -= theta[m];
            }
            pick
        } else {
            open_labels[rng.random_range(0..open_labels.len())]
        };
        counts[m] += 1;
        z.push(m);
    }
    Ok(z)
}
