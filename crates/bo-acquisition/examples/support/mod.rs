//! Helpers shared by the bo-acquisition examples (not an example itself: cargo only builds
//! `examples/*.rs` and `examples/*/main.rs`).

/// CPU time of the whole process (all threads) in ns, from the project's process CPU clock
/// (`gp_core::cpu_time`; 0 where it is missing): on a loaded machine it tracks the work done,
/// which wall time does not.
pub fn cpu_ns() -> u64 {
    gp_core::cpu_time::process_cpu_seconds().map_or(0, |s| (s * 1e9) as u64)
}

/// A smooth test function on the scale of the ch. 6 E1 GP draws (s² = 5, short lengthscale).
#[allow(dead_code)] // not every example uses it
pub fn e1_objective(p: &[f64]) -> f64 {
    p.iter()
        .enumerate()
        .map(|(j, &v)| 2.0 * (9.0 * v + j as f64).sin())
        .sum()
}

use bo_acquisition::acquisition::Acquisition;
use bo_acquisition::optimize::maximize_from_candidates;
use bo_acquisition::{BoConfig, BoOptimizer, HyperRegime, Method};
use faer::MatRef;
use gp_core::{ExactGp, FitOptions, SeArd};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

/// Counts `value_grad` and `value` calls of the wrapped acquisition.
#[allow(dead_code)] // not every example uses it
pub struct Counting<'a, A: Acquisition> {
    pub inner: &'a A,
    pub grads: AtomicUsize,
    pub values: AtomicUsize,
}

#[allow(dead_code)]
impl<'a, A: Acquisition> Counting<'a, A> {
    /// Zero counts.
    pub fn new(inner: &'a A) -> Self {
        Self {
            inner,
            grads: AtomicUsize::new(0),
            values: AtomicUsize::new(0),
        }
    }
}

impl<A: Acquisition> Acquisition for Counting<'_, A> {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn value(&self, x: &[f64]) -> bo_acquisition::error::Result<f64> {
        self.values.fetch_add(1, Relaxed);
        self.inner.value(x)
    }
    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> bo_acquisition::error::Result<f64> {
        self.grads.fetch_add(1, Relaxed);
        self.inner.value_grad(x, grad)
    }
}

/// The E1-like 3-D set-up of the selection examples: `method` on a GP with `s² = 5`,
/// `ℓ = 0.0625`, `σ² = 1e-4`, fixed hyperparameters, `m` candidates (and `m` random points for
/// the random-feature samplers).
#[allow(dead_code)]
pub fn e1_config(method: Method, m: usize) -> BoConfig {
    let mut cfg = BoConfig::new(method, 3);
    cfg.kernel = SeArd::isotropic(5.0, 0.0625, 3).expect("kernel");
    cfg.noise_var = 1e-4;
    cfg.regime = HyperRegime::Fixed;
    cfg.n_init = 1;
    cfg.n_candidates = m;
    cfg.optimizer.n_random = m;
    cfg.rff.optimizer.n_random = m;
    cfg
}

/// One whole `ask` (on a clone, so the optimiser is unchanged).
#[allow(dead_code)]
#[inline(never)]
pub fn stage_ask(opt: &BoOptimizer) -> Vec<f64> {
    opt.clone().ask().expect("ask")
}

/// The exact GP fit of a selection.
#[allow(dead_code)]
#[inline(never)]
pub fn stage_fit(cfg: &BoConfig, x: MatRef<'_, f64>, y: &[f64]) -> ExactGp<SeArd> {
    ExactGp::fit(
        cfg.kernel.clone(),
        x,
        y,
        cfg.noise_var,
        FitOptions::default(),
    )
    .expect("fit")
}

/// The local stage: bounded L-BFGS from the best candidates.
#[allow(dead_code)]
#[inline(never)]
pub fn stage_lbfgs<A: Acquisition>(
    acq: &Counting<'_, A>,
    cfg: &BoConfig,
    cands: MatRef<'_, f64>,
    values: &[f64],
) -> bo_acquisition::Maximum {
    let unit = vec![(0.0, 1.0); 3];
    maximize_from_candidates(acq, &unit, cands, values, &cfg.optimizer).expect("max")
}

/// 100 `value_grad` calls at one point (the cost per L-BFGS evaluation).
#[allow(dead_code)]
#[inline(never)]
pub fn stage_100_grads<A: Acquisition>(acq: &A, x: &[f64]) -> f64 {
    let mut g = vec![0.0; 3];
    let mut s = 0.0;
    for _ in 0..100 {
        s += acq.value_grad(x, &mut g).expect("grad");
    }
    s + g[0]
}
