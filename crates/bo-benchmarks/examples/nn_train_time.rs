//! Cost of the E3 objectives (thesis ch. 6 §6.4, Table 6.3): trains the Boston and cancer
//! networks at `n` seeded random points of the 4-D hyperparameter box and prints, per
//! training, the hidden units, epochs, stop reason and process CPU seconds (run it with
//! `RAYON_NUM_THREADS=1`), then the totals:
//! `cargo run --release -p bo-benchmarks --example nn_train_time -- [n] [max_epochs]`
//! (defaults 10 points, the full profile's 1000-epoch cap). The validation and training MSEs are
//! printed to all 17 digits, so two builds' outputs diffed show whether a change to the trainer
//! kept every number.

use bo_benchmarks::nn_tuning::{LmConfig, NnTuning, NN_BOUNDS};
use rand::{Rng, SeedableRng};

/// CPU seconds of the whole process (all threads; NaN where the clock is missing), from the
/// project's one CPU clock (`CLOCK_PROCESS_CPUTIME_ID`).
fn cpu_s() -> f64 {
    gp_core::cpu_time::process_cpu_seconds().unwrap_or(f64::NAN)
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(10);
    let max_epochs = args.get(1).copied().unwrap_or(1000);
    let lm = LmConfig {
        max_epochs,
        ..LmConfig::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let points: Vec<Vec<f64>> = (0..n)
        .map(|_| {
            NN_BOUNDS
                .iter()
                .map(|&(lo, hi)| lo + (hi - lo) * rng.random::<f64>())
                .collect()
        })
        .collect();
    for (name, task) in [
        ("boston", NnTuning::boston(1).unwrap()),
        ("cancer", NnTuning::cancer(1).unwrap()),
    ] {
        let task = task.with_lm_config(lm);
        let (mut total_cpu, mut total_wall, mut total_epochs) = (0.0, 0.0, 0);
        for x in &points {
            let (c0, w0) = (cpu_s(), std::time::Instant::now());
            let r = task.train(x).unwrap();
            let (c, w) = (cpu_s() - c0, w0.elapsed().as_secs_f64());
            total_cpu += c;
            total_wall += w;
            total_epochs += r.epochs;
            println!(
                "{name} H={:3} epochs={:4} stop={:?} cpu={c:.2}s wall={w:.2}s score={:.4} \
                 val_mse={:.17e} train_mse={:.17e}",
                NnTuning::hyper_of(x).hidden,
                r.epochs,
                r.stop,
                task.score_of(&r),
                r.best_val_mse,
                r.final_train_mse
            );
        }
        println!(
            "{name}: {n} trainings, {total_epochs} epochs, {total_cpu:.1} CPU-s, {total_wall:.1} s wall, {:.3} CPU-s per training",
            total_cpu / n as f64
        );
    }
}
