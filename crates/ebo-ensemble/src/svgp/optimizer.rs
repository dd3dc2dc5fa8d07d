//! The BO-SVI / BO-Add-SVI optimisers of ch. 8 §7 on top of [`Svgp`]: their serde config,
//! the ask/tell loop (SGD on the bound after every batch, the random-grouping search of
//! BO-Add-SVI) and the §3.5 block-coordinate batch on the sparse GP's `η`.

use super::*;

fn default_true() -> bool {
    true
}
fn default_hyper_step() -> f64 {
    0.1
}
fn default_momentum() -> f64 {
    0.9
}
fn default_max_step() -> f64 {
    0.5
}
fn default_inducing_max_step() -> f64 {
    0.05
}
fn default_one() -> f64 {
    1.0
}
fn default_local_max_evals() -> usize {
    60
}
fn default_eval_points() -> usize {
    1000
}

/// BO-SVI / BO-Add-SVI settings (ch. 8 §7; E5 uses 100 iterations, push/rover 500).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SviConfig {
    /// Additive kernel with a random grouping per outer loop (BO-Add-SVI) or one group over
    /// all dimensions (BO-SVI).
    pub additive: bool,
    /// Inducing points (200), a random subset of the data.
    pub n_inducing: usize,
    /// Minibatch size (100); the data term is scaled by `n / minibatch`.
    pub minibatch: usize,
    /// BO-SVI: iterations per BO step (500, or 100 in E5).
    pub iterations: usize,
    /// BO-Add-SVI: random groupings tried per BO step (3), each with `inner_iterations`.
    pub outer_loops: usize,
    /// BO-Add-SVI: iterations per grouping (50).
    pub inner_iterations: usize,
    /// Natural-gradient step size `ρ` on `q(u)` (0.1).
    pub step: f64,
    /// Initial Laplace rate `k_d` of every dimension (unit cube) \[I\]. `None`: the kernel
    /// distance of two uniform points is about 1 — `k_d = sqrt(6/D)` for BO-SVI (one L2
    /// group over `D` dims, `E‖Δ‖² = D/6`) and `k_d = 1` for BO-Add-SVI (L1 groups of at
    /// most `dim_limit` dims, `E|Δ_d| = 1/3`); a rate of 10 in 60 dims makes every pair of
    /// points independent and leaves SGD no gradient.
    pub rate: Option<f64>,
    /// Largest group of the random groupings (3).
    pub dim_limit: usize,
    /// Observation noise sd in the units of `y` (the initial `σ`).
    pub noise_sd: f64,
    /// `f*` of `η`.
    pub f_star: f64,
    /// Random points per block of the acquisition.
    pub opt_n: usize,
    /// Seed.
    pub seed: u64,
    /// Momentum SGD on the kernel log-parameters (rates, `s²`, `σ²`); `false` keeps them at
    /// their initial values.
    #[serde(default = "default_true")]
    pub learn_hyper: bool,
    /// SGD step size on the log-parameters (0.1, on the bound per observation).
    #[serde(default = "default_hyper_step")]
    pub hyper_step: f64,
    /// SGD momentum (0.9).
    #[serde(default = "default_momentum")]
    pub momentum: f64,
    /// Cap on the change of one log-parameter per SGD step \[I\] (0.5; [`Momentum::max_step`]).
    #[serde(default = "default_max_step")]
    pub hyper_max_step: f64,
    /// Momentum SGD on the inducing inputs too (same step and momentum as the kernel
    /// parameters; the thesis' SVI optimised "the data likelihood", GPflow-style, which moves
    /// the inducing inputs). `false` keeps them at the random data subset (the spec's allowed
    /// simplification).
    #[serde(default = "default_true")]
    pub learn_inducing: bool,
    /// Cap on the move of one inducing coordinate per step (unit cube) \[I\] (0.05).
    #[serde(default = "default_inducing_max_step")]
    pub inducing_max_step: f64,
    /// Initial signal variance `s²` (1).
    #[serde(default = "default_one")]
    pub signal_var: f64,
    /// Objective evaluations of the L-BFGS-B refinement per block of the acquisition (§3.5).
    #[serde(default = "default_local_max_evals")]
    pub local_max_evals: usize,
    /// BO-Add-SVI: observations (a random subset, the same for every grouping) on which the
    /// groupings' bounds are estimated and compared \[I\].
    #[serde(default = "default_eval_points")]
    pub eval_points: usize,
    /// Fit the SVGP to `(y − mean)/sd` (and `η` with `f*` mapped likewise) \[I\]; `false` puts
    /// the zero-mean prior on raw `y` like EBO's parity default (§9 item 15). On by default:
    /// §7 does not say, and with raw rewards far from 0 the zero-mean model spends `s²` and
    /// `σ²` on the offset.
    #[serde(default = "default_true")]
    pub standardize_y: bool,
}

impl SviConfig {
    /// The §7 settings: 200 inducing points, minibatch 100, 500 iterations (BO-SVI) or
    /// 3 × 50 (BO-Add-SVI), natural-gradient step 0.1, SGD step 0.1 with momentum 0.9.
    pub fn new(additive: bool, noise_sd: f64, f_star: f64) -> Self {
        Self {
            additive,
            n_inducing: 200,
            minibatch: 100,
            iterations: 500,
            outer_loops: 3,
            inner_iterations: 50,
            step: 0.1,
            rate: None,
            dim_limit: 3,
            noise_sd,
            f_star,
            opt_n: 1000,
            seed: 0,
            learn_hyper: true,
            hyper_step: 0.1,
            momentum: 0.9,
            hyper_max_step: 0.5,
            learn_inducing: true,
            inducing_max_step: 0.05,
            signal_var: 1.0,
            local_max_evals: 60,
            eval_points: 1000,
            standardize_y: true,
        }
    }
}

/// BO-SVI / BO-Add-SVI as an ask/tell batch optimiser (ch. 8 §7). The kernel
/// log-parameters learnt at one BO step start the next one.
///
/// The whole struct is its checkpoint ([`BatchOptimizer::checkpoint`]): observations, the
/// outstanding batch, the kernel log-parameters of the last model and the iteration counter,
/// which keys the random stream of the next BO step. Nothing else survives a step: every step
/// trains a fresh [`Svgp`] (new inducing subset, `q(u)` and momentum) from those
/// log-parameters, so the variational state is not part of the checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SviOptimizer {
    config: SviConfig,
    bounds: Vec<(f64, f64)>,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    iteration: u64,
    pending: Vec<Vec<f64>>,
    failures: Vec<Failure>,
    /// Log-parameters of the last model (warm start).
    hyper: Option<Vec<f64>>,
}

/// A random grouping with groups of at most `limit` dims.
fn random_groups(d: usize, limit: usize, rng: &mut impl Rng) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..d).collect();
    for i in (1..d).rev() {
        perm.swap(i, rng.random_range(0..=i));
    }
    let mut z = vec![0; d];
    let (mut label, mut i) = (0, 0);
    while i < d {
        let size = rng.random_range(1..=limit.max(1)).min(d - i);
        for &j in &perm[i..i + size] {
            z[j] = label;
        }
        label += 1;
        i += size;
    }
    z
}

impl SviOptimizer {
    /// A fresh run.
    pub fn new(bounds: Vec<(f64, f64)>, config: SviConfig) -> Result<Self> {
        ensure(!bounds.is_empty(), "SviOptimizer bounds", || {
            "no dimensions".into()
        })?;
        ensure(
            config.n_inducing >= 1 && config.minibatch >= 1,
            "SviConfig",
            || "n_inducing and minibatch must be ≥ 1".into(),
        )?;
        ensure(
            config.step > 0.0 && config.step <= 1.0,
            "SviConfig::step",
            || format!("{} must lie in (0, 1]", config.step),
        )?;
        ensure(
            config.hyper_step > 0.0 && config.hyper_step.is_finite(),
            "SviConfig::hyper_step",
            || format!("{} must be positive", config.hyper_step),
        )?;
        ensure(
            (0.0..1.0).contains(&config.momentum),
            "SviConfig::momentum",
            || format!("{} must lie in [0, 1)", config.momentum),
        )?;
        ensure(
            config.hyper_max_step > 0.0 && config.hyper_max_step.is_finite(),
            "SviConfig::hyper_max_step",
            || format!("{} must be positive", config.hyper_max_step),
        )?;
        ensure(
            config.signal_var > 0.0 && config.signal_var.is_finite(),
            "SviConfig::signal_var",
            || format!("{} must be positive", config.signal_var),
        )?;
        ensure(
            config.noise_sd > 0.0 && config.noise_sd.is_finite(),
            "SviConfig::noise_sd",
            || format!("{} must be positive", config.noise_sd),
        )?;
        if let Some(r) = config.rate {
            ensure(r > 0.0 && r.is_finite(), "SviConfig::rate", || {
                format!("{r} must be positive")
            })?;
        }
        Ok(Self {
            config,
            bounds,
            x: Vec::new(),
            y: Vec::new(),
            iteration: 0,
            pending: Vec::new(),
            failures: Vec::new(),
            hyper: None,
        })
    }

    /// `(mean, sd)` with `y = mean + sd · ỹ` for the model's outputs `ỹ` (`(0, 1)` unless
    /// `standardize_y`; sd 1 for fewer than 2 or constant observations).
    pub fn y_scaling(&self) -> (f64, f64) {
        let n = self.y.len();
        if !self.config.standardize_y || n < 2 {
            return (0.0, 1.0);
        }
        let mean = self.y.iter().sum::<f64>() / n as f64;
        let var = self.y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        let sd = var.sqrt();
        (mean, if sd > 0.0 && sd.is_finite() { sd } else { 1.0 })
    }

    /// The log-parameters `(ln k_1 … ln k_D, ln s², ln σ²)` the next model starts from (model
    /// units, [`SviOptimizer::y_scaling`]): the last model's, or the configured start.
    pub fn log_params(&self) -> Vec<f64> {
        self.hyper.clone().unwrap_or_else(|| {
            let d = self.bounds.len();
            let rate = self.config.rate.unwrap_or(if self.config.additive {
                1.0
            } else {
                (6.0 / d as f64).sqrt()
            });
            let sd = self.y_scaling().1;
            let mut p = vec![rate.ln(); d];
            p.push(self.config.signal_var.ln());
            p.push((self.config.noise_sd / sd).powi(2).ln());
            p
        })
    }

    /// A model of grouping `z` trained for `iterations` §7 iterations on the model outputs
    /// `ys` from the current log-parameters, with fresh inducing inputs (a random subset of
    /// the data).
    fn fit(&self, z: &[usize], iterations: usize, ys: &[f64], rng: &mut impl Rng) -> Result<Svgp> {
        let d = self.bounds.len();
        let n = self.x.len();
        let norm = if self.config.additive {
            GroupNorm::L1
        } else {
            GroupNorm::L2
        };
        let p = self.log_params();
        let mut kernel = AdditiveLaplace::new(z, &vec![1; d], norm);
        for (r, v) in kernel.rates.iter_mut().zip(&p) {
            *r = v.exp();
        }
        let mut idx: Vec<usize> = (0..n).collect();
        let m = self.config.n_inducing.min(n);
        for i in 0..m {
            let j = rng.random_range(i..n);
            idx.swap(i, j);
        }
        let inducing: Vec<Vec<f64>> = idx[..m].iter().map(|&i| self.x[i].clone()).collect();
        let mut gp = Svgp::with_signal(kernel, p[d].exp(), inducing, p[d + 1].exp())?;
        let b = self.config.minibatch.min(n);
        let mut mom = Momentum::new(self.config.hyper_step, self.config.momentum);
        mom.max_step = self.config.hyper_max_step;
        let mut mom_z = Momentum::new(self.config.hyper_step, self.config.momentum);
        mom_z.max_step = self.config.inducing_max_step;
        for _ in 0..iterations {
            let batch: Vec<usize> = (0..b).map(|_| rng.random_range(0..n)).collect();
            let xb: Vec<&[f64]> = batch.iter().map(|&i| self.x[i].as_slice()).collect();
            let yb: Vec<f64> = batch.iter().map(|&i| ys[i]).collect();
            let hyper = self.config.learn_hyper.then_some(&mut mom);
            let inducing = self.config.learn_inducing.then_some(&mut mom_z);
            gp.svi_step(&xb, &yb, n, self.config.step, hyper, inducing)?;
        }
        Ok(gp)
    }

    /// The model of the next BO step: BO-SVI trains one model whose single group holds every
    /// dimension; BO-Add-SVI draws `outer_loops` random groupings, trains each for
    /// `inner_iterations`, and keeps the one with the best bound (estimated on one random
    /// subset of `eval_points` observations shared by all groupings). The model is in the
    /// units of [`SviOptimizer::y_scaling`].
    pub fn model(&self, rng: &mut impl Rng) -> Result<Svgp> {
        let d = self.bounds.len();
        let n = self.x.len();
        ensure(n >= 1, "SVGP model", || "no observations yet".into())?;
        let (mean, sd) = self.y_scaling();
        let yt: Vec<f64> = self.y.iter().map(|v| (v - mean) / sd).collect();
        if !self.config.additive {
            return self.fit(&vec![0; d], self.config.iterations, &yt, rng);
        }
        let ne = self.config.eval_points.clamp(1, n);
        let mut idx: Vec<usize> = (0..n).collect();
        for i in 0..ne {
            let j = rng.random_range(i..n);
            idx.swap(i, j);
        }
        let xs: Vec<Vec<f64>> = idx[..ne].iter().map(|&i| self.x[i].clone()).collect();
        let ys: Vec<f64> = idx[..ne].iter().map(|&i| yt[i]).collect();
        let mut best: Option<(f64, Svgp)> = None;
        for _ in 0..self.config.outer_loops.max(1) {
            let z = random_groups(d, self.config.dim_limit, rng);
            let gp = self.fit(&z, self.config.inner_iterations, &yt, rng)?;
            let e = gp.elbo_estimate(&xs, &ys, n)?;
            if best.as_ref().is_none_or(|(b, _)| e > *b) {
                best = Some((e, gp));
            }
        }
        Ok(best.expect("at least one loop").1)
    }
}

/// `n` candidates by one pass of §3.5's block-coordinate search on `η` over the kernel's
/// groups in random order: per block `opt_n` random values, a projected L-BFGS-B run
/// (central finite-difference gradients, `local_max_evals` evaluations) from the best of
/// them; the rows take the best `ceil(n/2)` block values and random others.
pub fn svgp_block_batch(
    gp: &Svgp,
    n: usize,
    f_star: f64,
    opt_n: usize,
    local_max_evals: usize,
    rng: &mut impl Rng,
) -> Vec<Vec<f64>> {
    let d = gp.kernel().rates.len();
    let mut anchor: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
    let mut rows = vec![anchor.clone(); n];
    let groups = gp.kernel().groups.clone();
    let mut order: Vec<usize> = (0..groups.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let keep = n.div_ceil(2);
    let opt_n = opt_n.max(2 * n);
    for &m in &order {
        let dims = &groups[m];
        let embed = |u: &[f64]| -> Vec<f64> {
            let mut p = anchor.clone();
            for (&j, &v) in dims.iter().zip(u) {
                p[j] = v;
            }
            p
        };
        let mut us: Vec<Vec<f64>> = (0..opt_n)
            .map(|_| dims.iter().map(|_| rng.random::<f64>()).collect())
            .collect();
        let pts: Vec<Vec<f64>> = us.iter().map(|u| embed(u)).collect();
        let mut g = gp.eta_many(&pts, f_star);
        let best0 = (0..us.len())
            .min_by(|&a, &b| g[a].total_cmp(&g[b]))
            .expect("opt_n ≥ 2");
        let bounds = vec![(0.0, 1.0); dims.len()];
        refine_block_by_fd(&mut us, &mut g, best0, &bounds, local_max_evals, |pts| {
            let full: Vec<Vec<f64>> = pts.iter().map(|u| embed(u)).collect();
            gp.eta_many(&full, f_star)
        });
        select_block_rows(&us, &g, dims, keep, &mut rows, &mut anchor, rng);
    }
    rows
}

impl BatchOptimizer for SviOptimizer {
    fn ask(&mut self, n: usize) -> Result<Vec<Vec<f64>>> {
        ensure(n >= 1, "batch size", || {
            "0: ask for at least one point".into()
        })?;
        if !self.pending.is_empty() {
            return Ok(self.pending.clone());
        }
        let d = self.bounds.len();
        let t = self.iteration + 1;
        let mut rng = stream(self.config.seed, t, 7, Purpose::Baseline);
        let unit: Vec<Vec<f64>> = if self.x.is_empty() {
            (0..n)
                .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
                .collect()
        } else {
            let gp = self.model(&mut rng)?;
            self.hyper = Some(gp.log_params());
            let (mean, sd) = self.y_scaling();
            svgp_block_batch(
                &gp,
                n,
                (self.config.f_star - mean) / sd,
                self.config.opt_n,
                self.config.local_max_evals,
                &mut rng,
            )
        };
        self.pending = unit.iter().map(|u| from_unit(&self.bounds, u)).collect();
        Ok(self.pending.clone())
    }

    fn tell(&mut self, x: &[f64], y: f64) -> Result<()> {
        if x.len() != self.bounds.len() {
            return Err(EboError::DimensionMismatch {
                what: "told point",
                expected: self.bounds.len(),
                got: x.len(),
            });
        }
        check_finite("told point x", x)?;
        if !y.is_finite() {
            return Err(EboError::NonFinite {
                what: "observation y (record it with tell_failure instead)",
                index: self.y.len(),
                value: y,
            });
        }
        self.x.push(
            to_unit(&self.bounds, x)
                .into_iter()
                .map(|v| v.clamp(0.0, 1.0))
                .collect(),
        );
        self.y.push(y);
        self.done(x);
        Ok(())
    }

    fn tell_failure(&mut self, x: &[f64], reason: &str) -> Result<()> {
        self.failures.push(Failure {
            x: x.to_vec(),
            iteration: self.iteration + 1,
            reason: reason.into(),
        });
        self.done(x);
        Ok(())
    }

    fn n_obs(&self) -> usize {
        self.y.len()
    }

    fn best(&self) -> Option<(Vec<f64>, f64)> {
        let i = (0..self.y.len()).max_by(|&a, &b| self.y[a].total_cmp(&self.y[b]))?;
        Some((from_unit(&self.bounds, &self.x[i]), self.y[i]))
    }

    /// Writes the whole state as JSON (temporary file and rename).
    fn checkpoint(&self, path: &std::path::Path) -> Result<bool> {
        crate::ebo::write_checkpoint(path, self).map(|()| true)
    }

    /// Replaces the state by the checkpoint at `path` if it was written with this
    /// configuration and bounds ([`EboError::CheckpointMismatch`] names the first differing
    /// field otherwise, and nothing changes).
    fn restore(&mut self, path: &std::path::Path) -> Result<bool> {
        let saved: Self = crate::ebo::read_checkpoint(path, "a BO-SVI")?;
        crate::ebo::check_same_run(&saved.config, &self.config, &saved.bounds, &self.bounds)?;
        crate::baselines::check_restored("BO-SVI checkpoint", &saved.bounds, &saved.x, &saved.y)?;
        let d = saved.bounds.len();
        if let Some(h) = &saved.hyper {
            ensure(h.len() == d + 2, "BO-SVI checkpoint", || {
                format!("{} log-parameters for {d} dimensions (need D + 2)", h.len())
            })?;
        }
        *self = saved;
        Ok(true)
    }
}

impl SviOptimizer {
    fn done(&mut self, x: &[f64]) {
        if let Some(i) = self.pending.iter().position(|p| p == x) {
            self.pending.remove(i);
            if self.pending.is_empty() {
                self.iteration += 1;
            }
        }
    }
}
