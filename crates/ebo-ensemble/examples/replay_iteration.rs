//! Replays the next iteration of a saved EBO run (ch. 8 §3.1, §3.11): loads an [`EboState`]
//! checkpoint (JSON), rebuilds the optimiser with [`EboOptimizer::from_state`] and times one
//! `ask` of `batch_size` points per requested thread count, printing where the leaf phase's
//! time went (wall, Σ task, largest task) and checking that every thread count proposes the
//! same batch.
//!
//! `cargo run --release -p ebo-ensemble --example replay_iteration -- <state.json>
//! [threads …] [--rewind] [--out points.json] [--compare points.json] [--timings prefix]`:
//! `--out` writes the batch (JSON, exact floats), `--compare` asserts equality with a batch
//! written before (e.g. by another build of the sampler) and `--timings` writes the new
//! iteration's `IterationTimings` to `prefix.threads<t>.json`. `--rewind` drops the last iteration's batch first
//! and replays that iteration: the same partition and leaves as recorded (checked), but the
//! leaves start from the `(z, k)` synchronised after it (the one before is not saved), so the
//! chains, hence the times, are only comparable. The checkpoint is only read.
//!
//! Builds whose `IterationTimings` count the Gibbs samplers' Cholesky work also print it
//! (`Σ n³/3` per factorisation done) and its rate per Gibbs CPU second, to compare with
//! `examples/leaf_cholesky_rate.rs`.
//!
//! The machine may be shared: besides wall times it prints each pool thread's CPU seconds
//! during the `ask` (`CLOCK_THREAD_CPUTIME_ID`). Their maximum is the leaf phase's critical
//! path in CPU time, which other processes do not inflate; `Σ/threads` is its lower bound.

use ebo_ensemble::{EboOptimizer, EboState, IterationTimings, Local};
use std::time::Instant;

/// CPU seconds of the calling thread.
fn thread_cpu() -> f64 {
    gp_core::cpu_time::thread_cpu_seconds().expect("thread CPU clock (Linux)")
}

/// The CPU seconds of every thread of `pool`, by thread index.
fn pool_cpu(pool: &rayon::ThreadPool) -> Vec<f64> {
    pool.broadcast(|_| thread_cpu())
}

/// The Cholesky work of an iteration, when this build records it (read through JSON so that
/// the example also builds against a sampler without the counters).
fn flops_line(tm: &IterationTimings, imax: usize) -> Option<String> {
    let v = serde_json::to_value(tm).expect("timings serialise");
    let total = v.get("gibbs_chol_flops")?.as_f64()?;
    let leaf = v.get("leaf_chol_flops")?.get(imax)?.as_f64()?;
    let gflop = total * 1e-9;
    Some(format!(
        "    Cholesky work {gflop:.1} GFLOP (Σ n³/3): {:.2} GFLOP/s per Gibbs second; \
         largest task's leaf {:.1} GFLOP, {:.2} GFLOP/s",
        gflop / tm.gibbs_cpu_s,
        leaf * 1e-9,
        leaf * 1e-9 / tm.leaf_task_s[imax],
    ))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut path = None;
    let mut threads = Vec::new();
    let (mut out, mut compare, mut rewind, mut timings) = (None, None, false, None);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => out = it.next().cloned(),
            "--compare" => compare = it.next().cloned(),
            "--rewind" => rewind = true,
            "--timings" => timings = it.next().cloned(),
            s => match s.parse::<usize>() {
                Ok(t) => threads.push(t),
                Err(_) => path = Some(s.to_string()),
            },
        }
    }
    let path = path.expect(
        "usage: replay_iteration <state.json> [threads …] [--rewind] [--out f] [--compare f] [--timings p]",
    );
    if threads.is_empty() {
        threads = vec![1, 2];
    }
    let t0 = Instant::now();
    let text = std::fs::read_to_string(&path).expect("read the checkpoint");
    let mut state: EboState = serde_json::from_str(&text).expect("an EboState checkpoint");
    assert!(
        state.pending.is_none(),
        "the checkpoint has a pending batch"
    );
    let recorded = if rewind {
        let last = state.timings.pop().expect("a completed iteration");
        assert_eq!(
            last.iteration, state.iteration,
            "timings of the last iteration"
        );
        state.x.truncate(last.n_obs);
        state.y.truncate(last.n_obs);
        state.iteration -= 1;
        println!(
            "rewound iteration {}: recorded leaves_wall_s {:.2}, Σ task {:.2}s, largest task \
             {:.2}s, max leaf {}",
            last.iteration,
            last.leaves_wall_s,
            last.leaf_task_s.iter().sum::<f64>(),
            last.leaf_task_s.iter().copied().fold(0.0, f64::max),
            last.leaf_sizes.iter().max().copied().unwrap_or(0)
        );
        Some(last)
    } else {
        None
    };
    let base = EboOptimizer::from_state(state).expect("a valid state");
    let st = base.state();
    println!(
        "loaded {path} in {:.1}s: iteration {}, {} observations, batch {}",
        t0.elapsed().as_secs_f64(),
        st.iteration,
        st.y.len(),
        st.config.batch_size
    );
    let batch = st.config.batch_size;
    let mut first: Option<Vec<Vec<f64>>> = None;
    for &t in &threads {
        let mut opt = base.clone();
        // `Local::new` runs on the pool it is called in: this one, whose threads are timed.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .expect("thread pool");
        let cpu0 = pool_cpu(&pool);
        let t1 = Instant::now();
        let points = pool
            .install(|| opt.ask_with(batch, &Local::new()))
            .expect("ask");
        let wall = t1.elapsed().as_secs_f64();
        let cpu: Vec<f64> = pool_cpu(&pool)
            .iter()
            .zip(&cpu0)
            .map(|(b, a)| b - a)
            .collect();
        let tm = opt
            .state()
            .timings
            .last()
            .expect("timings of the new iteration");
        let sum_task: f64 = tm.leaf_task_s.iter().sum();
        let (imax, max_task) = tm
            .leaf_task_s
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        println!(
            "threads {t}: ask {wall:.2}s, leaves_wall_s {:.2}, Σ task {sum_task:.2}s \
             (gibbs {:.2}s, acq {:.2}s), largest task {max_task:.2}s (leaf of {} points), \
             {} leaves, max leaf {}",
            tm.leaves_wall_s,
            tm.gibbs_cpu_s,
            tm.acq_cpu_s,
            tm.leaf_sizes[imax],
            tm.n_leaves,
            tm.leaf_sizes.iter().max().copied().unwrap_or(0),
        );
        let cpu_sum: f64 = cpu.iter().sum();
        let cpu_max = cpu.iter().copied().fold(0.0, f64::max);
        println!(
            "    thread CPU s {:?}: max {cpu_max:.2} (critical path), Σ/{t} {:.2} (bound), \
             idle share {:.1}%",
            cpu.iter()
                .map(|c| (c * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            cpu_sum / t as f64,
            100.0 * (1.0 - cpu_sum / (t as f64 * cpu_max)),
        );
        if let Some(line) = flops_line(tm, imax) {
            println!("{line}");
        }
        if let Some(r) = &recorded {
            assert_eq!(r.leaf_sizes, tm.leaf_sizes, "the recorded partition");
        }
        if let Some(f) = &timings {
            let f = format!("{f}.threads{t}.json");
            std::fs::write(&f, serde_json::to_string(tm).expect("json")).expect("write --timings");
        }
        match &first {
            None => first = Some(points),
            Some(p) => assert_eq!(p, &points, "threads {t}: a different batch"),
        }
    }
    let points = first.expect("at least one thread count");
    println!(
        "every thread count proposed the same {} points",
        points.len()
    );
    if let Some(f) = out {
        std::fs::write(&f, serde_json::to_string(&points).expect("json")).expect("write --out");
        println!("wrote {f}");
    }
    if let Some(f) = compare {
        let text = std::fs::read_to_string(&f).expect("read --compare");
        let other: Vec<Vec<f64>> = serde_json::from_str(&text).expect("points json");
        assert_eq!(other, points, "the batch differs from {f}");
        println!("same batch as {f}");
    }
}
