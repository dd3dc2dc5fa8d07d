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
        let sizes: Vec<usize> = tasks.iter().map(|t| t.y.len()).collect();
        let go = || largest_first(&sizes, |i| leaf_worker(&tasks[i], cfg, d));
        match &self.pool {
            Some(p) => p.install(go),
            None => go(),
        }
    }
}

/// `f(i)` for every `i < sizes.len()` on the current rayon pool, started largest `sizes[i]`
/// first (a leaf's Gibbs cost grows like `n³`, so a big leaf must not start last and set the
/// pace alone), each call its own stealable job: a plain `par_iter` would let rayon's
/// adaptive splitter run a contiguous run of the sorted order (the biggest leaf and the next
/// ones) sequentially on one thread while the others run dry (§3.11). Results are in index
/// order; the schedule cannot change them when `f` is deterministic.
pub(crate) fn largest_first<T: Send>(sizes: &[usize], f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(sizes[i]));
    let mut out: Vec<(usize, T)> = order
        .par_iter()
        .with_max_len(1)
        .map(|&i| (i, f(i)))
        .collect();
    out.sort_by_key(|p| p.0);
    out.into_iter().map(|p| p.1).collect()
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

#[cfg(test)]
mod tests {
    use super::largest_first;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::{Duration, Instant};

    /// Every job but the largest runs while the largest one is still running (two threads):
    /// the largest job waits until all the others have finished, which can only happen when
    /// none of them is stuck behind it on its thread. A plain `par_iter` over the sorted
    /// order runs the largest job and the next ones as one unsplit piece and fails here. The
    /// results come back in index order.
    #[test]
    fn largest_first_lets_the_other_thread_take_every_small_job() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        for m in [7usize, 50, 200] {
            // Sizes out of order; job 3 is the largest.
            let sizes: Vec<usize> = (0..m)
                .map(|i| if i == 3 { 10_000 } else { (i * 37) % 101 })
                .collect();
            let done = AtomicUsize::new(0);
            let out = pool.install(|| {
                largest_first(&sizes, |i| {
                    if i == 3 {
                        let t0 = Instant::now();
                        while done.load(Ordering::SeqCst) < m - 1 {
                            assert!(
                                t0.elapsed() < Duration::from_secs(20),
                                "{m} jobs: only {} small jobs ran beside the largest",
                                done.load(Ordering::SeqCst)
                            );
                            std::thread::yield_now();
                        }
                        (i, rayon::current_thread_index())
                    } else {
                        done.fetch_add(1, Ordering::SeqCst);
                        (i, rayon::current_thread_index())
                    }
                })
            });
            assert_eq!(
                out.iter().map(|p| p.0).collect::<Vec<_>>(),
                (0..m).collect::<Vec<_>>()
            );
            let big = out[3].1;
            assert!(out.iter().enumerate().all(|(i, p)| i == 3 || p.1 != big));
        }
    }
}
