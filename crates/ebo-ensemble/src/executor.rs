//! Where leaf workers run (ch. 8 §3.11, §8 `Executor`): [`Local`] maps them over a rayon pool;
//! the `mpi` feature adds an MPI executor. Results come back in task order whatever the
//! number of threads or ranks, and each worker seeds itself from `(seed, iteration, leaf)`.

use crate::config::EboConfig;
use crate::error::Result;
use crate::leaf::{leaf_worker, LeafResult, LeafTask};
use rayon::prelude::*;

/// Runs the leaf tasks of one iteration.
pub trait Executor {
    /// One result per task, in task order.
    fn run_leaves(&self, tasks: &[LeafTask], cfg: &EboConfig, d: usize) -> Vec<Result<LeafResult>>;
}

/// rayon on this machine: the global pool, or a private one with a fixed number of threads.
#[derive(Debug, Default)]
pub struct Local {
    pool: Option<rayon::ThreadPool>,
}

impl Local {
    /// The global rayon pool.
    pub fn new() -> Self {
        Self { pool: None }
    }

    /// A private pool of `threads` threads (E4 scaling study).
    pub fn with_threads(threads: usize) -> Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| crate::EboError::InvalidArgument {
                what: "Local::with_threads",
                reason: format!("{threads} threads: {e}"),
            })?;
        Ok(Self { pool: Some(pool) })
    }
}

impl Executor for Local {
    fn run_leaves(&self, tasks: &[LeafTask], cfg: &EboConfig, d: usize) -> Vec<Result<LeafResult>> {
        // Largest leaves first (their Gibbs cost grows like n³), so that a big leaf does not
        // start last and set the pace alone; results go back to task order. Every worker seeds
        // itself from its task, so the order cannot change a result.
        let mut order: Vec<usize> = (0..tasks.len()).collect();
        order.sort_by_key(|&i| std::cmp::Reverse(tasks[i].y.len()));
        let go = || {
            let mut out: Vec<(usize, Result<LeafResult>)> = order
                .par_iter()
                .map(|&i| (i, leaf_worker(&tasks[i], cfg, d)))
                .collect();
            out.sort_by_key(|p| p.0);
            out.into_iter().map(|p| p.1).collect::<Vec<_>>()
        };
        match &self.pool {
            Some(p) => p.install(go),
            None => go(),
        }
    }
}

/// Simulated wall time of one synchronous iteration whose leaf tasks took `task_secs` when
/// spread over `workers` single-core workers (ch. 8 §6 E4): greedy longest-task-first
/// assignment to the least-loaded worker; the slowest worker sets the pace.
pub fn simulated_makespan(task_secs: &[f64], workers: usize) -> f64 {
    let workers = workers.max(1);
    let mut t: Vec<f64> = task_secs.to_vec();
    t.sort_by(|a, b| b.total_cmp(a));
    let mut load = vec![0.0f64; workers.min(t.len().max(1))];
    for v in t {
        let i = (0..load.len())
            .min_by(|&a, &b| load[a].total_cmp(&load[b]))
            .expect("at least one worker");
        load[i] += v;
    }
    load.into_iter().fold(0.0, f64::max)
}
