//! Isolated job workers, for the reproductions whose jobs use rayon inside: the ch. 6 runner
//! (the per-selection times of Table 6.1, thesis §6.4, must be the selection's own work, on a
//! shared machine and with jobs side by side) and ch. 8's job store (each job's CPU cost).
//!
//! **Why not one rayon pool for every job.** The jobs used to be tasks of the process's rayon
//! pool (`ebo_ensemble::executor::largest_first`), and an `ask` uses rayon inside (the
//! acquisition's `par_chunks`, gp-core's Cholesky and ML-II starts, PES/ES `par_iter`s). A
//! thread that waits in a nested `join` steals whatever its pool has queued, including a whole
//! other job, and runs it to the end before it returns to its own selection: that selection's
//! wall time then holds another job's work (seconds of PES inside a millisecond EI), and so
//! does the waiting thread's CPU clock, since the stolen work runs on it. Neither clock is
//! honest there.
//!
//! **What runs instead.** [`largest_first_isolated`] starts `workers` plain threads (the
//! caller's rayon thread count, so `RAYON_NUM_THREADS` and a test's pool still set the
//! parallelism), and each of them runs its jobs inside a rayon pool of *one* thread of its
//! own. A job's nested parallel loops then run on that one thread, in order, and nothing of
//! another job can be queued in its pool, so the thread's CPU clock
//! (`gp_core::cpu_time::thread_cpu_seconds`) read around an `ask` is exactly the
//! selection's work: robust to load (other processes' time is not counted) and to the jobs
//! beside it. Wall time is kept beside it. Parallelism comes from jobs side by side only.
//!
//! **The tail.** A job cannot use an idle core at the end of a run (when fewer jobs are left
//! than workers). With the longest-first order this costs little: on the 63 E1 full-profile
//! jobs of `/var/tmp/e1x10` (14 rows, up to 5 repeats) list scheduling on 2 workers ends
//! within a second of the perfect split (34 037 job-seconds; the last jobs are ≈ 50 s EI
//! runs). It matters only for a run of fewer jobs than cores (e.g. one `PES 100` repeat),
//! which then uses one core.
//!
//! The schedule never changes a result: every job is seeded by its own configuration, and
//! the nested loops of bo-acquisition and gp-core give the same bits for any thread count.

/// `f(i)` for every `i < costs.len()`, started in decreasing `costs[i]` (ties in index order)
/// on `workers` threads, each running its jobs in its own one-thread rayon pool (see the
/// module doc); results in index order. `workers` is clamped to `1..=costs.len()`. Errors: a
/// pool that cannot be built (the operating system refused a thread). A panicking job
/// propagates its panic once the other workers have finished.
pub fn largest_first_isolated<T: Send>(
    costs: &[f64],
    workers: usize,
    f: impl Fn(usize) -> T + Sync,
) -> anyhow::Result<Vec<T>> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;
    let n = costs.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]));
    let workers = workers.clamp(1, n.max(1));
    let pools = (0..workers)
        .map(|w| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .thread_name(move |_| format!("job-{w}"))
                .build()
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow::anyhow!("building a one-thread job pool: {e}"))?;
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<T>>> = (0..n).map(|_| Mutex::new(None)).collect();
    let (f, order, slots, next) = (&f, &order, &slots, &next);
    std::thread::scope(|s| {
        for pool in &pools {
            // The spawned thread only waits (on a lock latch, never stealing) while the
            // pool's one thread runs the jobs.
            s.spawn(move || {
                pool.install(|| loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= n {
                        break;
                    }
                    let i = order[k];
                    let value = f(i);
                    *slots[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(value);
                })
            });
        }
    });
    Ok(slots
        .iter()
        .map(|c| {
            c.lock()
                .unwrap_or_else(|e| e.into_inner())
                .take()
                .expect("every job ran once")
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::largest_first_isolated;
    use rayon::prelude::*;
    use std::cell::Cell;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;

    thread_local! {
        /// The job running on this thread, if any.
        static ACTIVE: Cell<Option<usize>> = const { Cell::new(None) };
    }

    /// Jobs whose bodies use nested rayon loops (as `ask` does), on 1, 2 and 3 workers: no
    /// job starts on a thread while another job is active there, every piece of a job's
    /// nested loop runs on the thread of that job and sees a one-thread pool, `workers` jobs
    /// run at once (the first ones wait until all workers hold one) and never more, the first
    /// jobs started are the largest, and the results come back in index order. On one shared
    /// rayon pool the first two checks fail: a thread waiting in a job's nested `join` steals
    /// another job.
    #[test]
    fn nested_loops_of_a_job_never_run_another_job() {
        for workers in [1usize, 2, 3] {
            let costs: Vec<f64> = (0..12).map(|i| ((i * 7) % 5) as f64).collect();
            let (running, peak) = (AtomicUsize::new(0), AtomicUsize::new(0));
            let starts = Mutex::new(Vec::new());
            let out = largest_first_isolated(&costs, workers, |i| {
                ACTIVE.with(|a| {
                    assert_eq!(a.get(), None, "job {i} started inside another job");
                    a.set(Some(i));
                });
                let k = {
                    let mut s = starts.lock().unwrap();
                    s.push(i);
                    s.len() - 1
                };
                let now = running.fetch_add(1, Ordering::SeqCst) + 1;
                peak.fetch_max(now, Ordering::SeqCst);
                if k < workers {
                    let t0 = std::time::Instant::now();
                    while peak.load(Ordering::SeqCst) < workers {
                        assert!(
                            t0.elapsed() < std::time::Duration::from_secs(20),
                            "only {} of {workers} workers started a job",
                            peak.load(Ordering::SeqCst)
                        );
                        std::thread::yield_now();
                    }
                }
                let sum: usize = (0..20_000usize)
                    .into_par_iter()
                    .with_max_len(16)
                    .map(|k| {
                        ACTIVE.with(|a| assert_eq!(a.get(), Some(i), "piece of job {i}"));
                        std::hint::black_box(k * k % 7)
                    })
                    .sum();
                running.fetch_sub(1, Ordering::SeqCst);
                ACTIVE.with(|a| a.set(None));
                (i, sum, rayon::current_num_threads())
            })
            .expect("pools");
            let want: usize = (0..20_000usize).map(|k| k * k % 7).sum();
            assert_eq!(out.len(), costs.len());
            for (idx, (i, sum, threads)) in out.into_iter().enumerate() {
                assert_eq!((idx, sum, threads), (i, want, 1));
            }
            assert_eq!(peak.load(Ordering::SeqCst), workers);
            // Longest first: the first `workers` jobs are the largest (as costs).
            let mut sorted = costs.clone();
            sorted.sort_by(|a, b| b.total_cmp(a));
            let mut first: Vec<f64> = starts.lock().unwrap()[..workers]
                .iter()
                .map(|&i| costs[i])
                .collect();
            first.sort_by(|a, b| b.total_cmp(a));
            assert_eq!(first, sorted[..workers]);
            assert_eq!(starts.lock().unwrap().len(), costs.len());
        }
    }

    /// No jobs: nothing runs, an empty result.
    #[test]
    fn no_jobs_give_no_results() {
        let out: Vec<usize> = largest_first_isolated(&[], 4, |i| i).expect("pools");
        assert!(out.is_empty());
    }
}
