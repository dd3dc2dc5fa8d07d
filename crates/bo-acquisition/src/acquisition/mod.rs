//! Acquisition functions with analytic `x`-gradients (thesis ch. 6 §2), marginalised over an
//! ensemble of hyperparameter samples by averaging (§2.5, "marginalizing hyperparameters").
//!
//! Every acquisition here is a *score* `h(μ(x), σ(x))` of the posterior mean and standard
//! deviation of each ensemble member, averaged over members:
//! `α(x) = (1/|E|) Σ_η h_η(μ_η(x), σ_η(x))`. A [`Score`] supplies `h` and its partials in `μ`
//! and `σ`; [`Marginalised`] turns it into an [`Acquisition`] with the chain rule
//! `∂α = ∂h/∂μ · ∂μ + ∂h/∂σ · ∂σ²/(2σ)`. Larger is always better.
//!
//! The standard deviation is that of [`VarianceMode`]: noisy `v_f + σ²` by default ([C], P2).

mod est;
mod fast_normal;
mod scores;

pub use est::{est_equivalent_ucb_lambda, m_hat, MHatOptions};
pub(crate) use fast_normal::{log_cdf_and_slope_sum, log_cdf_sum};
pub use scores::{
    ei, est, mes, mes_g, mes_g_and_prime, mes_g_prime, pi, posterior_mean, ucb, ucb_lambda,
    EiScore, MeanScore, MesScore, TargetScore, UcbParams, UcbScore,
};
pub(crate) use scores::{fast_log_norm_cdf, fast_mills_and_log_cdf};

use crate::error::{AcqError, Result};
use faer::MatRef;
use gp_core::{Surrogate, VarianceMode};
use rayon::prelude::*;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A multiply–rotate hasher for the `(μ, σ)` bit pairs of candidate scoring (the default
/// SipHash cost as much as the evaluations it saved); no security need, keys are ours.
#[derive(Default)]
struct PairHasher(u64);

impl Hasher for PairHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(u64::from(*b));
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

/// The map type of that scoring.
type PairMap<V> = HashMap<(u64, u64), V, BuildHasherDefault<PairHasher>>;

/// Candidates per parallel task in [`Marginalised`]'s batched scoring.
const VALUE_CHUNK: usize = 512;

/// Latent variances are floored here in [`VarianceMode::Latent`] so that `σ > 0` (units of
/// `y²`); where the floor is active the variance gradient is zero.
pub const LATENT_VAR_FLOOR: f64 = 1e-20;

/// A smooth function of `x` to **maximise**: an acquisition, a posterior mean, a posterior
/// function sample. What the acquisition optimiser ([`crate::optimize`]) consumes.
pub trait Acquisition: Send + Sync {
    /// Input dimension.
    fn dim(&self) -> usize;

    /// `α(x)`.
    fn value(&self, x: &[f64]) -> Result<f64>;

    /// `α(x)`, and `∇α(x)` into `grad` (length `dim()`).
    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64>;

    /// `α` at every row of `xs` (m×d). Implementations batch the model queries.
    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        let mut x = vec![0.0; xs.ncols()];
        (0..xs.nrows())
            .map(|i| {
                for (j, v) in x.iter_mut().enumerate() {
                    *v = xs[(i, j)];
                }
                self.value(&x)
            })
            .collect()
    }

    /// Like [`Acquisition::values_many`], except that entries outside the `top` largest may be
    /// replaced by **upper bounds** that lie strictly below the `top`-th largest exact value:
    /// the `top` best candidates and their values are exactly those of `values_many` (up to
    /// ties), which is all the optimiser's candidate stage needs. Implementations use it to
    /// skip exact evaluations of candidates that cannot be among the best (MES, see
    /// [`Score::bounds`]); the default is `values_many`.
    fn values_many_top(&self, xs: MatRef<'_, f64>, top: usize) -> Result<Vec<f64>> {
        let _ = top;
        self.values_many(xs)
    }
}

/// The hyperparameter samples `E` an acquisition averages over (|E| = 1 unless H-slice,
/// ch. 6 §1.4), and the variance mode in force.
#[derive(Clone)]
pub struct Ensemble<'a> {
    members: Vec<&'a dyn Surrogate>,
    mode: VarianceMode,
}

impl<'a> Ensemble<'a> {
    /// An ensemble of one or more surrogates of the same input dimension.
    pub fn new(members: Vec<&'a dyn Surrogate>, mode: VarianceMode) -> Result<Self> {
        let first = members.first().ok_or_else(|| AcqError::InvalidArgument {
            what: "Ensemble::members",
            reason: "need at least one surrogate".into(),
        })?;
        let d = first.dim();
        for m in &members {
            if m.dim() != d {
                return Err(AcqError::DimensionMismatch {
                    what: "ensemble member input dimension",
                    expected: d,
                    got: m.dim(),
                });
            }
        }
        Ok(Self { members, mode })
    }

    /// An ensemble of one surrogate.
    pub fn single(model: &'a dyn Surrogate, mode: VarianceMode) -> Self {
        Self {
            members: vec![model],
            mode,
        }
    }

    /// The members.
    pub fn members(&self) -> &[&'a dyn Surrogate] {
        &self.members
    }

    /// Number of members `|E|`.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// Always `false` (an ensemble has at least one member).
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.members[0].dim()
    }

    /// The variance mode.
    pub fn mode(&self) -> VarianceMode {
        self.mode
    }

    /// `(μ, σ)` of member `i` at `x`.
    pub fn moments(&self, i: usize, x: &[f64]) -> Result<(f64, f64)> {
        let m = self.members[i];
        let (mean, latent) = m.predict(x)?;
        Ok((mean, self.sd_of(latent, m.noise_var()).0))
    }

    /// `(μ, σ)` of member `i` at `x`, with `∂μ/∂x` into `dmean` and `∂σ/∂x` into `dsd`.
    pub fn moments_grad(
        &self,
        i: usize,
        x: &[f64],
        dmean: &mut [f64],
        dsd: &mut [f64],
    ) -> Result<(f64, f64)> {
        let m = self.members[i];
        let (mean, latent) = m.predict_grad(x, dmean, dsd)?;
        let (sd, active) = self.sd_of(latent, m.noise_var());
        let scale = if active { 0.5 / sd } else { 0.0 };
        for g in dsd.iter_mut() {
            *g *= scale;
        }
        Ok((mean, sd))
    }

    /// `(μ, σ)` of member `i` at every row of `xs`.
    pub fn moments_many(&self, i: usize, xs: MatRef<'_, f64>) -> Result<(Vec<f64>, Vec<f64>)> {
        let m = self.members[i];
        let (means, mut vars) = m.predict_many(xs)?;
        let noise = m.noise_var();
        for v in &mut vars {
            *v = self.sd_of(*v, noise).0;
        }
        Ok((means, vars))
    }

    fn sd_of(&self, latent: f64, noise_var: f64) -> (f64, bool) {
        sd_and_activity(self.mode, latent, noise_var)
    }
}

/// The standard deviation `σ` that `mode` derives from a latent variance (floors included).
pub fn sd_for(mode: VarianceMode, latent_var: f64, noise_var: f64) -> f64 {
    sd_and_activity(mode, latent_var, noise_var).0
}

/// `σ`, and whether it varies with the latent variance there (`false` where a floor is active).
pub(crate) fn sd_and_activity(mode: VarianceMode, latent: f64, noise_var: f64) -> (f64, bool) {
    match mode {
        VarianceMode::Noisy => {
            let v = mode.apply(latent, noise_var);
            (v.sqrt(), latent + noise_var > noise_var + 2.2e-16)
        }
        VarianceMode::Latent => (
            latent.max(LATENT_VAR_FLOOR).sqrt(),
            latent > LATENT_VAR_FLOOR,
        ),
    }
}

/// A per-member acquisition rule `h(μ, σ)` (larger = better) with its partials.
pub trait Score: Send + Sync {
    /// `(h, ∂h/∂μ, ∂h/∂σ)` at posterior mean `mean` and standard deviation `sd > 0`.
    fn score(&self, mean: f64, sd: f64) -> (f64, f64, f64);

    /// `h` alone (what batched candidate scoring needs); override when cheaper than `score`.
    fn value(&self, mean: f64, sd: f64) -> f64 {
        self.score(mean, sd).0
    }

    /// Cheap `(lower, upper)` bounds on `h(μ, σ)`, if the rule has them; `prep` is
    /// [`Score::bound_prep`]'s value, computed once per rule. Used by
    /// [`Acquisition::values_many_top`] to skip candidates that cannot be among the best.
    fn bounds(&self, mean: f64, sd: f64, prep: (f64, f64)) -> Option<(f64, f64)> {
        let _ = (mean, sd, prep);
        None
    }

    /// Per-rule data for [`Score::bounds`] (e.g. the smallest and largest MES sample).
    fn bound_prep(&self) -> (f64, f64) {
        (0.0, 0.0)
    }

    /// [`Score::bounds`] at every candidate `(means[c], sds[c])`, weighted and accumulated:
    /// `lower[c] += w · lo_c`, `upper[c] += w · hi_c` (`∓∞` where a rule has none). Rules
    /// override it to batch the evaluations (MES, ch. 6 §2.5); the result must be the same.
    fn add_bounds_many(
        &self,
        means: &[f64],
        sds: &[f64],
        prep: (f64, f64),
        w: f64,
        lower: &mut [f64],
        upper: &mut [f64],
    ) {
        for (c, (&m, &s)) in means.iter().zip(sds).enumerate() {
            let (lo, hi) = self
                .bounds(m, s, prep)
                .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
            lower[c] += w * lo;
            upper[c] += w * hi;
        }
    }

    /// Tighter (and dearer) `(lower, upper)` bounds than [`Score::bounds`], tried on the
    /// candidates those cannot rule out before the exact value; `prep` is
    /// [`Score::refine_prep`]'s value. `None` (the default) skips this stage.
    fn refined_bounds(&self, mean: f64, sd: f64, prep: &[f64]) -> Option<(f64, f64)> {
        let _ = (mean, sd, prep);
        None
    }

    /// The upper value of [`Score::refined_bounds`] at every candidate, weighted and
    /// accumulated: `out[c] += w · hi_c`; `false` (and `out` unspecified) where the rule has
    /// none for some candidate (then every candidate of the call gets its exact value). Rules
    /// override it to batch the evaluations (MES, ch. 6 §2.5); the result must be the same.
    fn add_refined_upper_many(
        &self,
        means: &[f64],
        sds: &[f64],
        prep: &[f64],
        w: f64,
        out: &mut [f64],
    ) -> bool {
        for (c, (&m, &s)) in means.iter().zip(sds).enumerate() {
            match self.refined_bounds(m, s, prep) {
                Some((_, hi)) => out[c] += w * hi,
                None => return false,
            }
        }
        true
    }

    /// Per-rule data for [`Score::refined_bounds`] (e.g. MES's sorted samples in bins).
    fn refine_prep(&self) -> Vec<f64> {
        Vec::new()
    }

    /// A radius `b ≥ 0` such that `h(μ, σ)` as this rule computes it ([`Score::value`],
    /// [`Score::bounds`], [`Score::refined_bounds`]) equals `h(0, σ)` bit for bit whenever
    /// `|μ| < b`; `0` (no claim) by default. Candidate scoring then shares one evaluation
    /// among candidates whose means differ only below the rule's rounding: far from the data
    /// of a short-lengthscale GP (ch. 6 E1), `μ` is ~1e-20 and `σ` the prior's to the last bit.
    fn neutral_mean_radius(&self) -> f64 {
        0.0
    }
}

/// An acquisition `α(x) = (1/|E|) Σ_η h_η(μ_η(x), σ_η(x))`: one [`Score`] per ensemble member,
/// averaged (ch. 6 §2.5; the average of [C], which has the argmax of the thesis' sum).
pub struct Marginalised<'a, R: Score> {
    ensemble: Ensemble<'a>,
    rules: Vec<R>,
}

impl<'a, R: Score> Marginalised<'a, R> {
    /// Pairs member `i` of `ensemble` with `rules[i]`.
    pub fn new(ensemble: Ensemble<'a>, rules: Vec<R>) -> Result<Self> {
        if rules.len() != ensemble.len() {
            return Err(AcqError::DimensionMismatch {
                what: "one score rule per ensemble member",
                expected: ensemble.len(),
                got: rules.len(),
            });
        }
        Ok(Self { ensemble, rules })
    }

    /// The per-member rules (targets, samples, λ).
    pub fn rules(&self) -> &[R] {
        &self.rules
    }

    /// The ensemble.
    pub fn ensemble(&self) -> &Ensemble<'a> {
        &self.ensemble
    }

    fn check_len(&self, what: &'static str, len: usize) -> Result<()> {
        if len == self.dim() {
            Ok(())
        } else {
            Err(AcqError::DimensionMismatch {
                what,
                expected: self.dim(),
                got: len,
            })
        }
    }
}

impl<R: Score> Acquisition for Marginalised<'_, R> {
    fn dim(&self) -> usize {
        self.ensemble.dim()
    }

    fn value(&self, x: &[f64]) -> Result<f64> {
        self.check_len("acquisition query point", x.len())?;
        let mut total = 0.0;
        for (i, rule) in self.rules.iter().enumerate() {
            let (mean, sd) = self.ensemble.moments(i, x)?;
            total += rule.score(mean, sd).0;
        }
        Ok(total / self.rules.len() as f64)
    }

    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        self.check_len("acquisition query point", x.len())?;
        self.check_len("acquisition gradient buffer", grad.len())?;
        let d = self.dim();
        let (mut dmean, mut dsd) = (vec![0.0; d], vec![0.0; d]);
        let w = 1.0 / self.rules.len() as f64;
        grad.fill(0.0);
        let mut total = 0.0;
        for (i, rule) in self.rules.iter().enumerate() {
            let (mean, sd) = self.ensemble.moments_grad(i, x, &mut dmean, &mut dsd)?;
            let (h, h_mean, h_sd) = rule.score(mean, sd);
            total += h;
            for j in 0..d {
                grad[j] += w * (h_mean * dmean[j] + h_sd * dsd[j]);
            }
        }
        Ok(total * w)
    }

    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        self.check_len("columns of acquisition query points", xs.ncols())?;
        let mut out = vec![0.0; xs.nrows()];
        let w = 1.0 / self.rules.len() as f64;
        for (i, rule) in self.rules.iter().enumerate() {
            let (means, sds) = self.ensemble.moments_many(i, xs)?;
            // Each candidate's value is independent of the others, so the parallel split does
            // not change any result.
            out.par_chunks_mut(VALUE_CHUNK)
                .zip(
                    means
                        .par_chunks(VALUE_CHUNK)
                        .zip(sds.par_chunks(VALUE_CHUNK)),
                )
                .for_each(|(o, (ms, ss))| {
                    for ((o, &m), &s) in o.iter_mut().zip(ms).zip(ss) {
                        *o += w * rule.value(m, s);
                    }
                });
        }
        Ok(out)
    }

    /// Exact values for the candidates a branch and bound over the member averages of
    /// [`Score::bounds`] and [`Score::refined_bounds`] cannot rule out (see
    /// [`Marginalised::values_top_from_moments`]); the others get an upper bound below the
    /// `top`-th best exact value. Falls back to [`Acquisition::values_many`] for rules without
    /// bounds.
    fn values_many_top(&self, xs: MatRef<'_, f64>, top: usize) -> Result<Vec<f64>> {
        self.check_len("columns of acquisition query points", xs.ncols())?;
        let preps: Vec<(f64, f64)> = self.rules.iter().map(Score::bound_prep).collect();
        let m = xs.nrows();
        if top == 0 || m <= 2 * top || self.rules[0].bounds(0.0, 1.0, preps[0]).is_none() {
            return self.values_many(xs);
        }
        let moments = (0..self.rules.len())
            .map(|i| self.ensemble.moments_many(i, xs))
            .collect::<Result<Vec<_>>>()?;
        self.values_top_from_moments(&moments, top)
    }
}

impl<R: Score> Marginalised<'_, R> {
    /// [`Acquisition::values_many_top`] from the members' `(μ, σ)` at the candidates, as
    /// [`Ensemble::moments_many`] returns them (one pair of vectors per member), so a caller
    /// that already has them (the mean-field CDF of MES-G) skips a second prediction.
    ///
    /// Stages (ch. 6 §2.5's MES candidate scoring; any [`Score`] with bounds): exact values
    /// of the `top` candidates with the largest lower and the `top` with the largest upper
    /// [`Score::bounds`] set a threshold; the rest above it get [`Score::refined_bounds`]'
    /// upper value; then, in decreasing order of that bound, exact values while the bound
    /// reaches the running `top`-th best exact value. With one member, candidates with the
    /// same `σ` and `μ` (bits, or both means inside [`Score::neutral_mean_radius`]) share one
    /// evaluation. Every value is the one the exhaustive scoring computes, bit for bit, where
    /// it is exact.
    pub fn values_top_from_moments(
        &self,
        moments: &[(Vec<f64>, Vec<f64>)],
        top: usize,
    ) -> Result<Vec<f64>> {
        if moments.len() != self.rules.len() {
            return Err(AcqError::DimensionMismatch {
                what: "candidate moments (one pair per ensemble member)",
                expected: self.rules.len(),
                got: moments.len(),
            });
        }
        let m = moments[0].0.len();
        for (ms, ss) in moments {
            if ms.len() != m || ss.len() != m {
                return Err(AcqError::DimensionMismatch {
                    what: "candidate moments (one mean and sd per candidate)",
                    expected: m,
                    got: ms.len().min(ss.len()),
                });
            }
        }
        let preps: Vec<(f64, f64)> = self.rules.iter().map(Score::bound_prep).collect();
        let w = 1.0 / self.rules.len() as f64;
        let exact = |c: usize| -> f64 {
            self.rules
                .iter()
                .zip(moments)
                .map(|(rule, (ms, ss))| w * rule.value(ms[c], ss[c]))
                .sum()
        };
        // One member (H-fixed): candidates with the same (μ, σ) bits, or the same σ and means
        // inside the rule's neutral radius, have bit-identical values and bounds, computed
        // once (`key`; `None` for ensembles, which score every candidate).
        let radius = match self.rules.as_slice() {
            [rule] => rule.neutral_mean_radius(),
            _ => 0.0,
        };
        let key = |c: usize| -> Option<(u64, u64)> {
            let [(ms, ss)] = moments else {
                return None;
            };
            let mean = if ms[c].abs() < radius { 0.0 } else { ms[c] };
            Some((mean.to_bits(), ss[c].to_bits()))
        };
        let mut memo: PairMap<f64> = PairMap::default();
        let mut exact = |c: usize| -> f64 {
            match key(c) {
                Some(k) => *memo.entry(k).or_insert_with(|| exact(c)),
                None => exact(c),
            }
        };
        let bounded = self.rules[0].bounds(0.0, 1.0, preps[0]).is_some();
        if top == 0 || m <= 2 * top || !bounded {
            return Ok((0..m).map(exact).collect());
        }
        let mut lower = vec![0.0; m];
        let mut upper = vec![0.0; m];
        for ((rule, prep), (ms, ss)) in self.rules.iter().zip(&preps).zip(moments) {
            rule.add_bounds_many(ms, ss, *prep, w, &mut lower, &mut upper);
        }
        // The `top` candidates with the largest lower bounds and the `top` with the largest
        // upper bounds (ties: the lower index; found by selection, O(m)) get exact values, and
        // the threshold is the `top`-th largest of those: an attained value with at least `top`
        // candidates at or above it, so a candidate whose upper bound is below it cannot be
        // among the `top` best. The upper-bound picks matter when the posterior is wide and the
        // largest lower bound belongs to a mediocre candidate (early in a run, where a
        // lower-bound threshold alone pruned almost nothing).
        let pick = |bound: &[f64]| -> Vec<usize> {
            let rank = |&a: &usize, &b: &usize| bound[b].total_cmp(&bound[a]).then(a.cmp(&b));
            let mut order: Vec<usize> = (0..m).collect();
            order.select_nth_unstable_by(top - 1, rank);
            order.truncate(top);
            order
        };
        let mut out = vec![0.0; m];
        let mut in_top = vec![false; m];
        let mut top_values = Vec::with_capacity(2 * top);
        for c in pick(&lower).into_iter().chain(pick(&upper)) {
            if !in_top[c] {
                in_top[c] = true;
                out[c] = exact(c);
                top_values.push(out[c]);
            }
        }
        top_values.sort_by(|a, b| b.total_cmp(a));
        // Every candidate in `in_top` keeps its exact value (a bound rounded below its own exact
        // value must not hide the candidate that set the threshold).
        let threshold = top_values[top - 1];
        // Second stage: the rules' refined upper bounds, where every rule has them, for the
        // candidates the first stage leaves (batched per rule, in chunks; each candidate's
        // value is independent of the others, so the split changes nothing).
        let refine: Vec<Vec<f64>> = self.rules.iter().map(Score::refine_prep).collect();
        let left: Vec<usize> = (0..m)
            .filter(|&c| {
                // (NaN bounds stay, as in the final pass.)
                !in_top[c] && upper[c].partial_cmp(&threshold) != Some(std::cmp::Ordering::Less)
            })
            .collect();
        // The distinct keys among them (first occurrence), each bounded once.
        let mut rep_of: PairMap<usize> =
            PairMap::with_capacity_and_hasher(left.len(), Default::default());
        let mut reps: Vec<usize> = Vec::with_capacity(left.len());
        let slot: Vec<usize> = left
            .iter()
            .map(|&c| match key(c) {
                Some(k) => *rep_of.entry(k).or_insert_with(|| {
                    reps.push(c);
                    reps.len() - 1
                }),
                None => {
                    reps.push(c);
                    reps.len() - 1
                }
            })
            .collect();
        let mut rep_hi = vec![0.0; reps.len()];
        let has_refined = rep_hi
            .par_chunks_mut(VALUE_CHUNK)
            .zip(reps.par_chunks(VALUE_CHUNK))
            .map(|(hi, cs)| {
                let mut ok = true;
                for ((rule, prep), (ms, ss)) in self.rules.iter().zip(&refine).zip(moments) {
                    let ms: Vec<f64> = cs.iter().map(|&c| ms[c]).collect();
                    let ss: Vec<f64> = cs.iter().map(|&c| ss[c]).collect();
                    ok &= rule.add_refined_upper_many(&ms, &ss, prep, w, hi);
                }
                ok
            })
            .reduce(|| true, |a, b| a && b);
        // Every candidate outside `in_top` starts at its tightest upper bound.
        for c in 0..m {
            if !in_top[c] {
                out[c] = upper[c];
            }
        }
        if has_refined {
            for (&c, &i) in left.iter().zip(&slot) {
                out[c] = rep_hi[i];
            }
        }
        // Third stage, branch and bound: the remaining candidates in decreasing order of that
        // bound (NaN first, as +∞; ties by index), each evaluated exactly while its bound
        // reaches the running threshold, the `top`-th largest exact value so far (which only
        // rises; NaN values never raise it). Once a bound falls below it, so do all later ones:
        // those candidates keep their bound, below an attained value with `top` candidates at
        // or above it. So the `top` best and their values are exactly those of the exhaustive
        // scoring (a candidate at or above the final threshold has a bound at least as large
        // and is reached), with far fewer exact sums than the fixed first-stage threshold needs.
        // A max-heap on (bound in the total order, then the lower index): built in O(n), popped
        // only as far as the loop goes.
        let total_order = |x: f64| -> i64 {
            let b = x.to_bits() as i64;
            b ^ (((b >> 63) as u64) >> 1) as i64
        };
        let mut order: std::collections::BinaryHeap<(i64, std::cmp::Reverse<usize>)> = left
            .iter()
            .map(|&c| {
                let b = if out[c].is_nan() {
                    f64::INFINITY
                } else {
                    out[c]
                };
                (total_order(b), std::cmp::Reverse(c))
            })
            .collect();
        // The `top` largest non-NaN exact values so far, descending (a NaN threshold, as the
        // fixed threshold could be, would have every candidate evaluated: so does −∞).
        let mut best: Vec<f64> = top_values.iter().copied().filter(|v| !v.is_nan()).collect();
        let mut threshold = if best.len() >= top && !threshold.is_nan() {
            best[top - 1]
        } else {
            f64::NEG_INFINITY
        };
        while let Some((_, std::cmp::Reverse(c))) = order.pop() {
            if out[c] < threshold {
                break;
            }
            let v = exact(c);
            out[c] = v;
            if !v.is_nan() && (best.len() < top || v > best[top - 1]) {
                let at = best.partition_point(|&t| t >= v);
                best.insert(at, v);
                best.truncate(top);
                if best.len() == top {
                    threshold = best[top - 1];
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
pub(crate) mod tests;
