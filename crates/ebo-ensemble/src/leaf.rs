//! The leaf worker (ch. 8 §3.1 `leaf_worker`) and its serialisable task/result types (§8
//! "Distributed"): Gibbs over `(z, k)` on the leaf's data (§3.4) under the configured leaf
//! kernel (exact Laplace or a tile back-end, §3.3), then the block-coordinate
//! batch of `quota` candidates (§3.5) with their `η`. An empty leaf returns uniform points of
//! its box with `η = f*` (§9 item 23).

use crate::acquisition::block_coordinate_batch;
use crate::config::EboConfig;
use crate::cpu_time::ThreadStopwatch;
use crate::error::Result;
use crate::gibbs::{leaf_gibbs, prior_draw};
use crate::rng::{stream, Purpose};
use crate::tile::fit_leaf_fixed;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Everything one leaf worker needs (shipped to an MPI rank as is).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeafTask {
    /// Leaf index in this iteration's partition (part of the worker's seed).
    pub leaf: usize,
    /// Iteration `t` (part of the seed).
    pub iteration: u64,
    /// Lower corner of the box.
    pub lo: Vec<f64>,
    /// Upper corner of the box.
    pub hi: Vec<f64>,
    /// Leaf inputs, row-major `n × d` (unit cube).
    pub x: Vec<f64>,
    /// Leaf observations.
    pub y: Vec<f64>,
    /// Number of candidates to return.
    pub quota: usize,
    /// Starting grouping (the synchronised one of the previous iteration).
    pub z0: Vec<usize>,
    /// Starting cut rates.
    pub k0: Vec<u32>,
    /// The acquisition target `f*`.
    pub f_star: f64,
}

/// What a leaf worker returns (ch. 8 §8 `LeafResult`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeafResult {
    /// Leaf index.
    pub leaf: usize,
    /// Candidates (unit cube).
    pub cands: Vec<Vec<f64>>,
    /// Their `η` under the leaf GP.
    pub eta: Vec<f64>,
    /// Final grouping of the leaf chain (`None` for an empty leaf: it does not vote).
    pub z: Option<Vec<usize>>,
    /// Final cut rates (`None` for an empty leaf).
    pub k: Option<Vec<u32>>,
    /// Seconds the worker thread spent in the Gibbs sampler, on its CPU clock
    /// ([`crate::cpu_time::ThreadStopwatch`]: time other processes take from the core is not
    /// counted; the share of a fanned-out Gibbs step that other threads ran is not either, and
    /// a task the thread ran while waiting for that share is).
    pub gibbs_secs: f64,
    /// Seconds the worker thread spent in the acquisition, on its CPU clock (as `gibbs_secs`).
    pub acq_secs: f64,
    /// `Σ n³/3` over the Cholesky factorisations of the Gibbs sampler (memo hits excluded;
    /// ch. 8 §3.4, exact Laplace back-end; 0 for an empty leaf, a fixed `(z, k)` or a tile
    /// back-end). Absent in older serialised results: 0.
    #[serde(default)]
    pub gibbs_chol_flops: f64,
}

/// Runs one leaf (§3.1). Deterministic given the task, the configuration and `seed`: its
/// random stream is keyed by `(seed, iteration, leaf)`.
pub fn leaf_worker(task: &LeafTask, cfg: &EboConfig, d: usize) -> Result<LeafResult> {
    let mut rng = stream(cfg.seed, task.iteration, task.leaf as u64, Purpose::Leaf);
    let n = task.y.len();
    if n == 0 {
        let cands = (0..task.quota)
            .map(|_| {
                (0..d)
                    .map(|j| task.lo[j] + rng.random::<f64>() * (task.hi[j] - task.lo[j]))
                    .collect()
            })
            .collect();
        return Ok(LeafResult {
            leaf: task.leaf,
            cands,
            eta: vec![task.f_star; task.quota],
            z: None,
            k: None,
            gibbs_secs: 0.0,
            acq_secs: 0.0,
            gibbs_chol_flops: 0.0,
        });
    }
    let t0 = ThreadStopwatch::start();
    let (gp, z, k, gibbs_chol_flops) = if cfg.gibbs_sweeps > 0 {
        let (z0, k0) = if cfg.warm_start {
            (task.z0.clone(), task.k0.clone())
        } else {
            prior_draw(d, cfg, &mut rng)
        };
        let fit = leaf_gibbs(&task.x, d, &task.y, &z0, &k0, cfg, &mut rng)?;
        (fit.gp, fit.z, fit.k, fit.chol_flops)
    } else {
        let gp = fit_leaf_fixed(&task.x, d, &task.y, &task.z0, &task.k0, cfg, &mut rng)?;
        (gp, task.z0.clone(), task.k0.clone(), 0.0)
    };
    let gibbs_secs = t0.seconds();
    let t1 = ThreadStopwatch::start();
    let cands = block_coordinate_batch(
        &gp,
        &task.lo,
        &task.hi,
        task.quota,
        task.f_star,
        cfg,
        &mut rng,
    )?;
    let eta = cands.iter().map(|c| gp.eta(c, task.f_star)).collect();
    Ok(LeafResult {
        leaf: task.leaf,
        cands,
        eta,
        z: Some(z),
        k: Some(k),
        gibbs_secs,
        acq_secs: t1.seconds(),
        gibbs_chol_flops,
    })
}
