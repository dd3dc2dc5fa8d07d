//! Baselines of ch. 8 §7: the cross-entropy method (CEM) and TuRBO-1 (Eriksson et al. 2019,
//! the modern reference). PBO is [`crate::EboConfig::pbo`]; SKL is [`crate::skl`].

use crate::ebo::{check_same_run, read_checkpoint, write_checkpoint, BatchOptimizer, Failure};
use crate::error::{check_finite, ensure, EboError, Result};
use crate::laplace::cholesky_lower;
use crate::rng::{stream, Purpose};
use crate::sobol::Sobol;
use bo_acquisition::{from_unit, to_unit};
use faer::Mat;
use gp_core::fit::{fit_ml2, Ml2Options};
use gp_core::{FitOptions, Kernel, Matern52Ard};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The best observation mapped back to objective units.
pub(crate) fn best_of(bounds: &[(f64, f64)], x: &[Vec<f64>], y: &[f64]) -> Option<(Vec<f64>, f64)> {
    let i = (0..y.len()).max_by(|&a, &b| y[a].total_cmp(&y[b]))?;
    Some((from_unit(bounds, &x[i]), y[i]))
}

fn check_told(bounds: &[(f64, f64)], x: &[f64], y: f64) -> Result<Vec<f64>> {
    if x.len() != bounds.len() {
        return Err(EboError::DimensionMismatch {
            what: "told point",
            expected: bounds.len(),
            got: x.len(),
        });
    }
    check_finite("told point x", x)?;
    check_finite("observation y", &[y])?;
    Ok(to_unit(bounds, x)
        .into_iter()
        .map(|v| v.clamp(0.0, 1.0))
        .collect())
}

/// Checks that a restored checkpoint's observations fit its box: as many inputs as
/// observations, each of the box's dimension.
pub(crate) fn check_restored(
    what: &'static str,
    bounds: &[(f64, f64)],
    x: &[Vec<f64>],
    y: &[f64],
) -> Result<()> {
    ensure(x.len() == y.len(), what, || {
        format!("{} inputs but {} observations", x.len(), y.len())
    })?;
    if let Some(i) = x.iter().position(|xi| xi.len() != bounds.len()) {
        return Err(EboError::DimensionMismatch {
            what,
            expected: bounds.len(),
            got: x[i].len(),
        });
    }
    Ok(())
}

/// A batch being evaluated: points (objective units) and which are told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Pending {
    points: Vec<Vec<f64>>,
    done: Vec<bool>,
    ys: Vec<Option<f64>>,
}

impl Pending {
    /// The points of the batch not told yet: a repeated `ask` hands them out again.
    fn outstanding(&self) -> Vec<Vec<f64>> {
        self.points
            .iter()
            .zip(&self.done)
            .filter(|(_, &d)| !d)
            .map(|(x, _)| x.clone())
            .collect()
    }

    fn mark(&mut self, x: &[f64], y: Option<f64>) -> bool {
        if let Some(i) = (0..self.points.len()).find(|&i| !self.done[i] && self.points[i] == x) {
            self.done[i] = true;
            self.ys[i] = y;
        }
        self.done.iter().all(|&d| d)
    }
}

/// CEM settings (§7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CemConfig {
    /// Elite fraction (0.3).
    pub elite_frac: f64,
    /// Ridge added to the covariance (1e-6).
    pub ridge: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for CemConfig {
    fn default() -> Self {
        Self {
            elite_frac: 0.3,
            ridge: 1e-6,
            seed: 0,
        }
    }
}

/// CEM (§7): a full-covariance Gaussian fitted by maximum likelihood (+ ridge) to the top 30 %
/// of the initial points; every iteration samples B points, clips them to the box, and refits
/// to the top 30 % of the new batch.
///
/// The whole struct is its checkpoint ([`BatchOptimizer::checkpoint`]): observations, the
/// outstanding batch, the search distribution and the iteration counter, which keys the
/// random stream of the next batch (there is no other RNG state).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cem {
    config: CemConfig,
    bounds: Vec<(f64, f64)>,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    mean: Option<Vec<f64>>,
    cov: Option<Vec<f64>>,
    iteration: u64,
    pending: Option<Pending>,
    failures: Vec<Failure>,
}

/// Mean and covariance (row-major) of the top `frac` of `(x, y)`, plus `ridge · I`.
pub fn fit_elite(x: &[Vec<f64>], y: &[f64], frac: f64, ridge: f64) -> (Vec<f64>, Vec<f64>) {
    let d = x[0].len();
    let mut idx: Vec<usize> = (0..y.len()).collect();
    idx.sort_by(|&a, &b| y[b].total_cmp(&y[a]).then(a.cmp(&b)));
    let ne = ((y.len() as f64 * frac).ceil() as usize).clamp(1, y.len());
    let elite = &idx[..ne];
    let mean: Vec<f64> = (0..d)
        .map(|j| elite.iter().map(|&i| x[i][j]).sum::<f64>() / ne as f64)
        .collect();
    let mut cov = vec![0.0; d * d];
    for &i in elite {
        for a in 0..d {
            for b in 0..d {
                cov[a * d + b] += (x[i][a] - mean[a]) * (x[i][b] - mean[b]) / ne as f64;
            }
        }
    }
    for a in 0..d {
        cov[a * d + a] += ridge;
    }
    (mean, cov)
}

impl Cem {
    /// A fresh run on `bounds`.
    pub fn new(bounds: Vec<(f64, f64)>, config: CemConfig) -> Result<Self> {
        ensure(
            config.elite_frac > 0.0 && config.elite_frac <= 1.0,
            "CemConfig::elite_frac",
            || format!("{} must lie in (0, 1]", config.elite_frac),
        )?;
        ensure(
            config.ridge > 0.0 && config.ridge.is_finite(),
            "CemConfig::ridge",
            || format!("{} must be positive", config.ridge),
        )?;
        Ok(Self {
            config,
            bounds,
            x: Vec::new(),
            y: Vec::new(),
            mean: None,
            cov: None,
            iteration: 0,
            pending: None,
            failures: Vec::new(),
        })
    }

    /// The current search distribution (mean, row-major covariance), unit cube.
    pub fn distribution(&self) -> Option<(&[f64], &[f64])> {
        Some((self.mean.as_deref()?, self.cov.as_deref()?))
    }

    fn finish_batch(&mut self, p: Pending) {
        let (xs, ys): (Vec<Vec<f64>>, Vec<f64>) = p
            .points
            .iter()
            .zip(&p.ys)
            .filter_map(|(x, y)| y.map(|y| (to_unit(&self.bounds, x), y)))
            .unzip();
        if !ys.is_empty() {
            let (m, c) = fit_elite(&xs, &ys, self.config.elite_frac, self.config.ridge);
            self.mean = Some(m);
            self.cov = Some(c);
        }
        self.iteration += 1;
    }
}

impl BatchOptimizer for Cem {
    fn ask(&mut self, n: usize) -> Result<Vec<Vec<f64>>> {
        ensure(n >= 1, "batch size", || {
            "0: ask for at least one point".into()
        })?;
        if let Some(p) = &self.pending {
            return Ok(p.outstanding());
        }
        let d = self.bounds.len();
        if self.mean.is_none() && !self.y.is_empty() {
            let (m, c) = fit_elite(&self.x, &self.y, self.config.elite_frac, self.config.ridge);
            self.mean = Some(m);
            self.cov = Some(c);
        }
        let mut rng = stream(self.config.seed, self.iteration + 1, 0, Purpose::Baseline);
        let pts: Vec<Vec<f64>> = match (&self.mean, &self.cov) {
            (Some(m), Some(c)) => {
                let mut l = Mat::from_fn(d, d, |i, j| c[i * d + j]);
                cholesky_lower(&mut l).ok_or_else(|| EboError::Numerical {
                    what: "CEM covariance",
                    reason: "not positive definite".into(),
                })?;
                (0..n)
                    .map(|_| {
                        let e: Vec<f64> = (0..d).map(|_| StandardNormal.sample(&mut rng)).collect();
                        (0..d)
                            .map(|i| {
                                let v = m[i] + (0..=i).map(|j| l[(i, j)] * e[j]).sum::<f64>();
                                v.clamp(0.0, 1.0)
                            })
                            .collect()
                    })
                    .collect()
            }
            _ => (0..n)
                .map(|_| (0..d).map(|_| rng.random()).collect())
                .collect(),
        };
        let points: Vec<Vec<f64>> = pts.iter().map(|u| from_unit(&self.bounds, u)).collect();
        self.pending = Some(Pending {
            done: vec![false; n],
            ys: vec![None; n],
            points: points.clone(),
        });
        Ok(points)
    }

    fn tell(&mut self, x: &[f64], y: f64) -> Result<()> {
        let u = check_told(&self.bounds, x, y)?;
        self.x.push(u);
        self.y.push(y);
        if let Some(mut p) = self.pending.take() {
            if p.mark(x, Some(y)) {
                self.finish_batch(p);
            } else {
                self.pending = Some(p);
            }
        }
        Ok(())
    }

    fn tell_failure(&mut self, x: &[f64], reason: &str) -> Result<()> {
        tracing::warn!(reason, "CEM evaluation failed; point kept as a failure");
        self.failures.push(Failure {
            x: x.to_vec(),
            iteration: self.iteration + 1,
            reason: reason.into(),
        });
        if let Some(mut p) = self.pending.take() {
            if p.mark(x, None) {
                self.finish_batch(p);
            } else {
                self.pending = Some(p);
            }
        }
        Ok(())
    }

    fn n_obs(&self) -> usize {
        self.y.len()
    }

    fn best(&self) -> Option<(Vec<f64>, f64)> {
        best_of(&self.bounds, &self.x, &self.y)
    }

    /// Writes the whole CEM state as JSON (temporary file and rename).
    fn checkpoint(&self, path: &Path) -> Result<bool> {
        write_checkpoint(path, self).map(|()| true)
    }

    /// Replaces the state by the checkpoint at `path` if it was written with this
    /// configuration and bounds ([`EboError::CheckpointMismatch`] names the first differing
    /// field otherwise, and nothing changes).
    fn restore(&mut self, path: &Path) -> Result<bool> {
        let saved: Self = read_checkpoint(path, "a CEM")?;
        check_same_run(&saved.config, &self.config, &saved.bounds, &self.bounds)?;
        check_restored("CEM checkpoint", &saved.bounds, &saved.x, &saved.y)?;
        *self = saved;
        Ok(true)
    }
}

/// TuRBO-1 settings (Eriksson et al. 2019 defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TurboConfig {
    /// Initial design size per (re)start (`2D` if `None`).
    pub n_init: Option<usize>,
    /// Initial side length `L_init` (0.8).
    pub length_init: f64,
    /// Restart below this, `L_min` (2⁻⁷).
    pub length_min: f64,
    /// Largest side length `L_max` (1.6).
    pub length_max: f64,
    /// Successes before expanding, `τ_succ` (3).
    pub success_tolerance: usize,
    /// Candidates per Thompson draw (`min(100 D, 5000)` if `None`).
    pub n_candidates: Option<usize>,
    /// The GP is fitted to at most this many points nearest to the centre \[I\] (exact GP cost).
    pub max_gp_points: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for TurboConfig {
    fn default() -> Self {
        Self {
            n_init: None,
            length_init: 0.8,
            length_min: 0.5f64.powi(7),
            length_max: 1.6,
            success_tolerance: 3,
            n_candidates: None,
            max_gp_points: 500,
            seed: 0,
        }
    }
}

/// Length-scale range of TuRBO's GP (the reference implementation's constraint
/// `[0.005, 2.0]` on the unit cube), applied to the fitted ARD length scales before they shape
/// the trust region.
const TURBO_LENGTHSCALE_RANGE: (f64, f64) = (0.005, 2.0);

/// What one batch did to the trust region ([`TrustRegion::update`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrustRegionEvent {
    /// Counters moved, `L` unchanged.
    None,
    /// `τ_succ` consecutive successes: `L ← min(2L, L_max)`.
    Expanded,
    /// `τ_fail` consecutive failures: `L ← L/2`.
    Shrunk,
    /// `L` fell below `L_min`: the region restarts at `L_init` with fresh data.
    Restarted,
}

/// The trust-region state of TuRBO-1 (Eriksson et al. 2019, §2): side length `L` and the
/// success / failure counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrustRegion {
    /// Side length `L` (before the ARD weights).
    pub length: f64,
    /// Consecutive successful batches.
    pub successes: usize,
    /// Consecutive failed batches.
    pub failures: usize,
    /// Restarts so far.
    pub restarts: usize,
}

impl TrustRegion {
    /// A fresh region of side `L_init`.
    pub fn new(config: &TurboConfig) -> Self {
        Self {
            length: config.length_init,
            successes: 0,
            failures: 0,
            restarts: 0,
        }
    }

    /// `τ_fail = ceil(max(4/B, D/B))` for batch size `B` and dimension `D`.
    pub fn failure_tolerance(batch: usize, dim: usize) -> usize {
        let b = batch.max(1) as f64;
        ((4.0 / b).max(dim as f64 / b)).ceil() as usize
    }

    /// A batch is a success if its best value beats the region's best by more than
    /// `10⁻³ |best|` (the paper's "improves upon the incumbent" with the reference
    /// implementation's tolerance).
    pub fn is_success(batch_best: f64, best_before: f64) -> bool {
        batch_best > best_before + 1e-3 * best_before.abs()
    }

    /// Counter logic after one batch of size `batch`: a success increments the success
    /// counter and zeroes the failure counter, a failure the opposite; `τ_succ` successes
    /// double `L` (capped at `L_max`) and zero the counter, `τ_fail` failures halve `L` and
    /// zero the counter; `L < L_min` restarts the region at `L_init` with both counters zero.
    pub fn update(
        &mut self,
        success: bool,
        batch: usize,
        dim: usize,
        config: &TurboConfig,
    ) -> TrustRegionEvent {
        if success {
            self.successes += 1;
            self.failures = 0;
        } else {
            self.successes = 0;
            self.failures += 1;
        }
        let mut event = TrustRegionEvent::None;
        if self.successes >= config.success_tolerance {
            self.length = (2.0 * self.length).min(config.length_max);
            self.successes = 0;
            event = TrustRegionEvent::Expanded;
        } else if self.failures >= Self::failure_tolerance(batch, dim) {
            self.length /= 2.0;
            self.failures = 0;
            event = TrustRegionEvent::Shrunk;
        }
        if self.length < config.length_min {
            self.restarts += 1;
            self.length = config.length_init;
            self.successes = 0;
            self.failures = 0;
            event = TrustRegionEvent::Restarted;
        }
        event
    }

    /// The region's box `[lo, hi]` in the unit cube around `center`: side `L · w_i` per
    /// dimension with `w = ℓ / (Π_j ℓ_j)^{1/D}` from the ARD length scales `ℓ` (clamped to
    /// `[0.005, 2]`), clipped to `[0, 1]`.
    pub fn bounds(&self, center: &[f64], lengthscales: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let d = center.len();
        let (a, b) = TURBO_LENGTHSCALE_RANGE;
        let ls: Vec<f64> = lengthscales.iter().map(|v| v.clamp(a, b)).collect();
        let gmean = (ls.iter().map(|v| v.ln()).sum::<f64>() / d as f64).exp();
        let half: Vec<f64> = ls.iter().map(|v| v / gmean * self.length / 2.0).collect();
        let lo = (0..d).map(|j| (center[j] - half[j]).max(0.0)).collect();
        let hi = (0..d).map(|j| (center[j] + half[j]).min(1.0)).collect();
        (lo, hi)
    }
}

/// A Latin hypercube of `n` points in `[0, 1]^d` (TuRBO's initial design): in every
/// coordinate, one point uniformly inside each of the `n` cells of width `1/n`.
pub fn latin_hypercube(n: usize, d: usize, rng: &mut impl Rng) -> Vec<Vec<f64>> {
    let mut pts = vec![vec![0.0; d]; n];
    for j in 0..d {
        let mut perm: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            perm.swap(i, rng.random_range(0..=i));
        }
        for (p, &c) in pts.iter_mut().zip(&perm) {
            p[j] = (c as f64 + rng.random::<f64>()) / n as f64;
        }
    }
    pts
}

/// TuRBO-1 candidates (Eriksson et al. 2019, §2 and the reference implementation): `n_cand`
/// points of an Owen-scrambled Sobol' sequence ([`crate::sobol::Sobol::owen`], as BoTorch's
/// `SobolEngine(scramble=True)`) mapped into `[lo, hi]`; each
/// coordinate of a candidate takes the Sobol' value with probability `min(1, 20/D)` and keeps
/// the centre's value otherwise (at least one coordinate always changes).
pub fn turbo_candidates(
    center: &[f64],
    lo: &[f64],
    hi: &[f64],
    n_cand: usize,
    rng: &mut impl Rng,
) -> Result<Vec<Vec<f64>>> {
    let d = center.len();
    let mut sobol = Sobol::owen(d, rng)?;
    let p_perturb = (20.0 / d as f64).min(1.0);
    (0..n_cand)
        .map(|_| {
            let u = sobol.next_point()?;
            let mut mask: Vec<bool> = (0..d).map(|_| rng.random::<f64>() <= p_perturb).collect();
            if !mask.iter().any(|&m| m) {
                mask[rng.random_range(0..d)] = true;
            }
            Ok((0..d)
                .map(|j| {
                    if mask[j] {
                        lo[j] + u[j] * (hi[j] - lo[j])
                    } else {
                        center[j]
                    }
                })
                .collect())
        })
        .collect()
}

/// TuRBO-1 (Eriksson et al. 2019): one trust region centred at the best point of the current
/// restart, side lengths `L · w_i` with `w = ℓ / (Π ℓ)^{1/D}` from an ARD Matérn-5/2 GP
/// (standardised `y`, type-II ML), Thompson sampling over [`turbo_candidates`] (Owen-scrambled
/// Sobol' points; each batch point is the argmax of one joint posterior draw, without
/// repeats), the success/failure counters of [`TrustRegion`] (`τ_succ = 3`,
/// `τ_fail = ceil(max(4/B, D/B))`, `L_init = 0.8`, `L_min = 2⁻⁷`, `L_max = 1.6`) and a restart
/// with a fresh Latin-hypercube design when `L < L_min`.
///
/// \[I\]: the initial design of a (re)start is handed out as Latin hypercubes of the asked batch
/// size until `n_init` points of the restart are told; the GP sees at most `max_gp_points`
/// observations nearest to the centre.
///
/// The whole struct is its checkpoint ([`BatchOptimizer::checkpoint`]): observations, the
/// outstanding batch, the trust region (side length, counters, restarts), where the current
/// restart began and the iteration counter, which keys the random stream of the next batch
/// (there is no other RNG state; the GP is refitted at every batch).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Turbo {
    config: TurboConfig,
    bounds: Vec<(f64, f64)>,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    /// Index of the first observation of the current restart.
    start: usize,
    region: TrustRegion,
    iteration: u64,
    pending: Option<Pending>,
    failures: Vec<Failure>,
}

impl Turbo {
    /// A fresh run on `bounds` (at most [`crate::sobol::MAX_DIM`] dimensions).
    pub fn new(bounds: Vec<(f64, f64)>, config: TurboConfig) -> Result<Self> {
        ensure(
            config.length_min > 0.0
                && config.length_min < config.length_init
                && config.length_init <= config.length_max,
            "TurboConfig lengths",
            || {
                format!(
                    "need 0 < min {} < init {} ≤ max {}",
                    config.length_min, config.length_init, config.length_max
                )
            },
        )?;
        ensure(
            config.success_tolerance >= 1,
            "TurboConfig::success_tolerance",
            || "0: must be ≥ 1".into(),
        )?;
        ensure(
            !bounds.is_empty() && bounds.len() <= crate::sobol::MAX_DIM,
            "TuRBO dimension",
            || {
                format!(
                    "{}: the Sobol' candidates support 1..={} dimensions",
                    bounds.len(),
                    crate::sobol::MAX_DIM
                )
            },
        )?;
        Ok(Self {
            region: TrustRegion::new(&config),
            config,
            bounds,
            x: Vec::new(),
            y: Vec::new(),
            start: 0,
            iteration: 0,
            pending: None,
            failures: Vec::new(),
        })
    }

    /// Current trust-region side length `L`.
    pub fn length(&self) -> f64 {
        self.region.length
    }

    /// The trust-region state.
    pub fn region(&self) -> &TrustRegion {
        &self.region
    }

    /// Number of restarts so far.
    pub fn restarts(&self) -> usize {
        self.region.restarts
    }

    fn n_init(&self) -> usize {
        self.config.n_init.unwrap_or(2 * self.bounds.len()).max(1)
    }

    fn propose(&mut self, n: usize) -> Result<Vec<Vec<f64>>> {
        let d = self.bounds.len();
        let mut rng = stream(self.config.seed, self.iteration + 1, 0, Purpose::Baseline);
        let local_n = self.y.len() - self.start;
        if local_n < self.n_init() {
            return Ok(latin_hypercube(n, d, &mut rng));
        }
        let (xs, ys) = (&self.x[self.start..], &self.y[self.start..]);
        let ib = (0..ys.len())
            .max_by(|&a, &b| ys[a].total_cmp(&ys[b]))
            .expect("data");
        let center = xs[ib].clone();
        let mut idx: Vec<usize> = (0..ys.len()).collect();
        let dist = |i: usize| -> f64 {
            xs[i]
                .iter()
                .zip(&center)
                .map(|(a, b)| (a - b) * (a - b))
                .sum()
        };
        idx.sort_by(|&a, &b| dist(a).total_cmp(&dist(b)).then(a.cmp(&b)));
        idx.truncate(self.config.max_gp_points);
        let xm = Mat::from_fn(idx.len(), d, |i, j| xs[idx[i]][j]);
        let yv: Vec<f64> = idx.iter().map(|&i| ys[i]).collect();
        let kernel = Matern52Ard::new(1.0, vec![0.5; d])?;
        let gp = fit_ml2(
            kernel,
            xm.as_ref(),
            &yv,
            1e-3,
            FitOptions::standardized(),
            &Ml2Options {
                restarts: 0,
                max_iters: 50,
                seed: self.config.seed,
                ..Ml2Options::default()
            },
        )?;
        let ls: Vec<f64> = gp.kernel().log_params()[1..]
            .iter()
            .map(|v| v.exp())
            .collect();
        let (lo, hi) = self.region.bounds(&center, &ls);
        let n_cand = self
            .config
            .n_candidates
            .unwrap_or((100 * d).min(5000))
            .max(n);
        let cands = turbo_candidates(&center, &lo, &hi, n_cand, &mut rng)?;
        let cm = Mat::from_fn(n_cand, d, |i, j| cands[i][j]);
        let samples = gp.sample_posterior(cm.as_ref(), n, &mut rng)?;
        let mut taken = vec![false; n_cand];
        let mut out = Vec::with_capacity(n);
        for s in 0..n {
            let best = (0..n_cand)
                .filter(|&i| !taken[i])
                .max_by(|&a, &b| samples[(a, s)].total_cmp(&samples[(b, s)]))
                .expect("n_cand ≥ n");
            taken[best] = true;
            out.push(cands[best].clone());
        }
        Ok(out)
    }

    fn finish_batch(&mut self, p: Pending, best_before: f64) {
        let d = self.bounds.len();
        let b = p.points.len();
        let batch_best =
            p.ys.iter()
                .flatten()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
        let local_before = self.y.len() - self.start - p.ys.iter().flatten().count();
        if local_before >= self.n_init() {
            let success = TrustRegion::is_success(batch_best, best_before);
            if self.region.update(success, b, d, &self.config) == TrustRegionEvent::Restarted {
                tracing::info!(
                    restart = self.region.restarts,
                    "TuRBO trust region collapsed; restarting"
                );
                self.start = self.y.len();
            }
        }
        self.iteration += 1;
    }

    fn local_best(&self, skip_last: usize) -> f64 {
        let end = self.y.len() - skip_last;
        self.y[self.start.min(end)..end]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn told(&mut self, x: &[f64], y: Option<f64>) {
        if let Some(mut p) = self.pending.take() {
            if p.mark(x, y) {
                let k = p.ys.iter().flatten().count();
                let before = self.local_best(k);
                self.finish_batch(p, before);
            } else {
                self.pending = Some(p);
            }
        }
    }
}

impl BatchOptimizer for Turbo {
    fn ask(&mut self, n: usize) -> Result<Vec<Vec<f64>>> {
        ensure(n >= 1, "batch size", || {
            "0: ask for at least one point".into()
        })?;
        if let Some(p) = &self.pending {
            return Ok(p.outstanding());
        }
        let pts = self.propose(n)?;
        let points: Vec<Vec<f64>> = pts.iter().map(|u| from_unit(&self.bounds, u)).collect();
        self.pending = Some(Pending {
            done: vec![false; n],
            ys: vec![None; n],
            points: points.clone(),
        });
        Ok(points)
    }

    fn tell(&mut self, x: &[f64], y: f64) -> Result<()> {
        let u = check_told(&self.bounds, x, y)?;
        self.x.push(u);
        self.y.push(y);
        self.told(x, Some(y));
        Ok(())
    }

    fn tell_failure(&mut self, x: &[f64], reason: &str) -> Result<()> {
        tracing::warn!(reason, "TuRBO evaluation failed; point kept as a failure");
        self.failures.push(Failure {
            x: x.to_vec(),
            iteration: self.iteration + 1,
            reason: reason.into(),
        });
        self.told(x, None);
        Ok(())
    }

    fn n_obs(&self) -> usize {
        self.y.len()
    }

    fn best(&self) -> Option<(Vec<f64>, f64)> {
        best_of(&self.bounds, &self.x, &self.y)
    }

    /// Writes the whole TuRBO state as JSON (temporary file and rename).
    fn checkpoint(&self, path: &Path) -> Result<bool> {
        write_checkpoint(path, self).map(|()| true)
    }

    /// Replaces the state by the checkpoint at `path` if it was written with this
    /// configuration and bounds ([`EboError::CheckpointMismatch`] names the first differing
    /// field otherwise, and nothing changes).
    fn restore(&mut self, path: &Path) -> Result<bool> {
        let saved: Self = read_checkpoint(path, "a TuRBO")?;
        check_same_run(&saved.config, &self.config, &saved.bounds, &self.bounds)?;
        check_restored("TuRBO checkpoint", &saved.bounds, &saved.x, &saved.y)?;
        ensure(saved.start <= saved.y.len(), "TuRBO checkpoint", || {
            format!(
                "restart begins at observation {} of {}",
                saved.start,
                saved.y.len()
            )
        })?;
        *self = saved;
        Ok(true)
    }
}
