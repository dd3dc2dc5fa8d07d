//! Where leaf workers run (ch. 8 §3.11, §8 `Executor`): [`Local`] maps them over a rayon pool;
//! the `mpi` feature adds an MPI executor. Results come back in task order whatever the
//! number of threads or ranks, and each worker seeds itself from `(seed, iteration, leaf)`.

use crate::config::EboConfig;
use crate::error::Result;
use crate::leaf::{leaf_worker, LeafResult, LeafTask};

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
        let sizes: Vec<f64> = tasks.iter().map(|t| t.y.len() as f64).collect();
        let go = || largest_first(&sizes, |i| leaf_worker(&tasks[i], cfg, d));
        match &self.pool {
            Some(p) => p.install(go),
            None => go(),
        }
    }
}

/// `f(i)` for every `i < costs.len()` on the current rayon pool, started in decreasing
/// `costs[i]` (ties in index order), each call its own job; results in index order (the
/// schedule cannot change them when `f` is deterministic).
///
/// The jobs are spawned in that order into a FIFO scope, so the calling thread runs them in
/// order and an idle thread steals the oldest job not yet started: with two threads the
/// largest job runs on one and the second largest starts on the other at once
/// (longest-processing-time-first list scheduling). Used for EBO's leaves (a leaf's Gibbs cost
/// grows like `n³`, so a big leaf must not start last and set the pace alone, §3.11) and for
/// the reproduction jobs of ch. 6. Neither a plain `par_iter` (its adaptive splitter runs a
/// contiguous run of the sorted order on one thread) nor `with_max_len(1)` (the thief takes
/// the second half of the range, so the largest jobs queue behind each other on the first
/// thread) gives that order.
pub fn largest_first<T: Send>(costs: &[f64], f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]));
    // A Mutex per slot (never contended: one writer each) keeps `T: Send` enough.
    let slots: Vec<std::sync::Mutex<Option<T>>> = (0..costs.len())
        .map(|_| std::sync::Mutex::new(None))
        .collect();
    let (f, slots_ref) = (&f, &slots);
    rayon::scope_fifo(|s| {
        for &i in &order {
            s.spawn_fifo(move |_| {
                let value = f(i);
                *slots_ref[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(value);
            });
        }
    });
    slots
        .into_iter()
        .map(|c| {
            c.into_inner()
                .unwrap_or_else(|e| e.into_inner())
                .expect("every spawned job ran")
        })
        .collect()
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
            let sizes: Vec<f64> = (0..m)
                .map(|i| {
                    if i == 3 {
                        10_000.0
                    } else {
                        ((i * 37) % 101) as f64
                    }
                })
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

    /// The two largest jobs start first, one per thread, before any small job: the largest
    /// waits until the second largest has started, so only the other thread takes jobs, and
    /// every small job must find the second largest already started. With `with_max_len(1)`
    /// over the sorted order the other thread stole the second half of the range and ran small
    /// jobs first (this test failed so).
    #[test]
    fn the_second_largest_job_starts_beside_the_largest() {
        use std::sync::atomic::AtomicBool;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        for m in [6usize, 9, 64] {
            // Index 5 is the largest, index 0 the second largest, the rest small.
            let costs: Vec<f64> = (0..m)
                .map(|i| match i {
                    5 => 100.0,
                    0 => 50.0,
                    _ => 1.0 / (i as f64 + 1.0),
                })
                .collect();
            let second_started = AtomicBool::new(false);
            let early = AtomicUsize::new(0);
            let out = pool.install(|| {
                largest_first(&costs, |i| {
                    match i {
                        0 => second_started.store(true, Ordering::SeqCst),
                        5 => {
                            let t0 = Instant::now();
                            while !second_started.load(Ordering::SeqCst) {
                                assert!(
                                    t0.elapsed() < Duration::from_secs(20),
                                    "{m} jobs: the second largest never started"
                                );
                                std::thread::yield_now();
                            }
                        }
                        _ if !second_started.load(Ordering::SeqCst) => {
                            early.fetch_add(1, Ordering::SeqCst);
                        }
                        _ => {}
                    }
                    i * 10
                })
            });
            assert_eq!(out, (0..m).map(|i| i * 10).collect::<Vec<_>>());
            assert_eq!(
                early.load(Ordering::SeqCst),
                0,
                "{m} jobs: small jobs started before the second largest"
            );
        }
    }
}
