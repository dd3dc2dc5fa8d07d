//! Speed of the leaf sampler's Cholesky (ch. 8 §3.4 "Speed": one factorisation per Gibbs
//! candidate) against faer's `llt`, on Grams shaped like a leaf's: the additive Laplace kernel
//! of §3.3 on 14-D points (three groups, integer rates) plus `σ² I`, `σ = 0.1`.
//!
//! `cargo run --release -p ebo-ensemble --example leaf_cholesky_rate [n …]` prints, per `n`,
//! the minimum over repeats of the thread CPU time per factorisation and its rate in GFLOP/s
//! (`n³/3` flops). `… -- once <n> <reps>` only factors `reps` times (for instruction counts
//! under `valgrind --tool=callgrind`: run it with `reps` = 0 and `reps` = k and subtract);
//! `… -- once-faer <n> <reps>` the same with faer.

// The kernel is crate-private: compile its source file into this example.
#[path = "../src/laplace/small.rs"]
#[allow(dead_code)]
mod small;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::{Mat, Par};
use std::hint::black_box;

/// CPU seconds of the calling thread.
fn cpu_seconds() -> f64 {
    gp_core::cpu_time::thread_cpu_seconds().expect("thread CPU clock (Linux)")
}

/// Column-major `n × n` leaf-like Gram with leading dimension `ld` (lower triangle filled,
/// padding rows zero).
fn leaf_gram(n: usize, ld: usize) -> Vec<f64> {
    let d = 14;
    let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ n as u64;
    let mut u = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let x: Vec<f64> = (0..n * d).map(|_| u()).collect();
    let rates: Vec<f64> = (0..d).map(|_| (1.0 + 9.0 * u()).floor()).collect();
    let groups: [&[usize]; 3] = [&[0, 3, 5, 9, 12], &[1, 2, 8, 13], &[4, 6, 7, 10, 11]];
    let mut a = vec![0.0; ld * n];
    for j in 0..n {
        for i in j..n {
            let k: f64 = groups
                .iter()
                .map(|g| {
                    let s: f64 = g
                        .iter()
                        .map(|&t| rates[t] * (x[i * d + t] - x[j * d + t]).abs())
                        .sum();
                    (-s).exp()
                })
                .sum::<f64>()
                / 3.0;
            a[j * ld + i] = k + if i == j { 0.01 } else { 0.0 };
        }
    }
    a
}

/// Minimum over trials of the CPU seconds per call of `f`.
fn min_time(n: usize, mut f: impl FnMut()) -> f64 {
    let reps = (2e7 / (n as f64).powi(3)).ceil().max(1.0) as usize * 4;
    let mut best = f64::INFINITY;
    for _ in 0..9 {
        let t = cpu_seconds();
        for _ in 0..reps {
            f();
        }
        best = best.min((cpu_seconds() - t) / reps as f64);
    }
    best
}

/// faer's sequential in-place Cholesky of `m` (lower triangle), the reference rate.
fn faer_llt(m: &mut Mat<f64>, buf: &mut MemBuffer) {
    cholesky_in_place(
        m.as_mut(),
        Default::default(),
        Par::Seq,
        MemStack::new(buf),
        Default::default(),
    )
    .expect("SPD");
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().is_some_and(|a| a.starts_with("once")) {
        let n: usize = args[1].parse().expect("n");
        let reps: usize = args[2].parse().expect("reps");
        let ld = small::padded_ld(n);
        let a = leaf_gram(n, ld);
        let mut w = a.clone();
        if args[0] == "once-faer" {
            let m0 = Mat::from_fn(n, n, |i, j| if i >= j { a[j * ld + i] } else { 0.0 });
            let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(
                n,
                Par::Seq,
                Default::default(),
            ));
            let mut m = m0.clone();
            for _ in 0..reps {
                m.copy_from(&m0);
                faer_llt(&mut m, &mut buf);
            }
            black_box(&m);
        } else {
            for _ in 0..reps {
                w.copy_from_slice(&a);
                assert!(small::cholesky_in_place(&mut w, n, ld));
            }
        }
        black_box(&w);
        return;
    }
    let sizes: Vec<usize> = if args.is_empty() {
        vec![100, 150, 250, 400, 600, 800]
    } else {
        args.iter().map(|s| s.parse().expect("n")).collect()
    };
    println!("    n   ours µs  GFLOP/s   faer µs  GFLOP/s   copy µs  (min CPU time of 9 trials)");
    for n in sizes {
        let ld = small::padded_ld(n);
        let a = leaf_gram(n, ld);
        let mut w = a.clone();
        let copy = min_time(n, || {
            w.copy_from_slice(black_box(&a));
            black_box(&w);
        });
        let ours = min_time(n, || {
            w.copy_from_slice(black_box(&a));
            assert!(small::cholesky_in_place(&mut w, n, ld));
            black_box(&w);
        }) - copy;
        let m0 = Mat::from_fn(n, n, |i, j| if i >= j { a[j * ld + i] } else { 0.0 });
        let mut m = m0.clone();
        let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(
            n,
            Par::Seq,
            Default::default(),
        ));
        let fcopy = min_time(n, || {
            m.copy_from(black_box(&m0));
            black_box(&m);
        });
        let faer = min_time(n, || {
            m.copy_from(black_box(&m0));
            faer_llt(&mut m, &mut buf);
            black_box(&m);
        }) - fcopy;
        // The two factors agree (a sanity check of the timed work, not a test).
        let mut err = 0.0f64;
        for j in 0..n {
            for i in j..n {
                err = err.max((w[j * ld + i] - m[(i, j)]).abs());
            }
        }
        assert!(err < 1e-10, "n = {n}: factors differ by {err:e}");
        let flops = (n as f64).powi(3) / 3.0;
        println!(
            "{n:5} {:9.1} {:8.2} {:9.1} {:8.2} {:9.1}",
            ours * 1e6,
            flops / ours * 1e-9,
            faer * 1e6,
            flops / faer * 1e-9,
            copy * 1e6
        );
    }
}
