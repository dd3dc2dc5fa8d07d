//! `cargo xtask sim speed`: evaluation speed of the physical benchmarks (issues 4 and 6,
//! "Speed"); `docs/performance-sims.md` records its output.
//!
//! * push-3D, push-14D, rover-60D: evaluations per second over seeded uniform points, on one
//!   thread (a plain loop) and on two (the same batch through a two-thread rayon pool; the
//!   results are checked equal);
//! * Kitchen2D pour / scoop / push: evaluations per minute at a fixed legal point (the whole
//!   primitive is simulated) and at uniform points (what GP level-set learning sees: illegal
//!   points score −1 without simulating), with how many were simulated and how many scored
//!   `g > 0`;
//! * the ch. 5 disc push: transitions per second while generating the training set, on 1 and 2
//!   threads;
//! * the particle simulation alone: steps per second of a cup holding 500 and 1000 particles.
//!
//! Wall-clock numbers depend on the machine and its load: printed, never asserted. The
//! objective and disc rates are also given per CPU-second of the process (Linux
//! `/proc/self/stat`), which a shared machine's load does not dilute.

use std::time::Instant;

use anyhow::{ensure, Result};
use bo_acquisition::objective::Objective;
use bo_benchmarks::{push14, push3, Rover60};
use clap::Args;
use gp_core::cpu_time::process_cpu_seconds;
use kitchen_sim::k2d::{
    CupSpec, Liquid, ObjectKind, Pose, PourTask, PushTask, ScoopTask, ScoreTask, World,
    WorldSettings,
};
use kitchen_sim::push::{DiscPushParams, DiscPushSample, DiscPushWorld};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Arguments of `cargo xtask sim speed`.
#[derive(Args, Debug)]
pub struct SpeedArgs {
    /// Scale every sample count by this factor (1 = the documented run).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Skip the Kitchen2D pour and scoop evaluations (the slow part).
    #[arg(long)]
    pub no_kitchen: bool,
}

fn uniform_points(bounds: &[(f64, f64)], n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            bounds
                .iter()
                .map(|&(lo, hi)| rng.random_range(lo..=hi))
                .collect()
        })
        .collect()
}

fn two_threads() -> Result<rayon::ThreadPool> {
    Ok(rayon::ThreadPoolBuilder::new().num_threads(2).build()?)
}

/// A timed batch: evaluations per wall-clock second and per CPU second (the latter does not
/// depend on how many other processes share the cores).
#[derive(Debug, Clone, Copy)]
struct Rate {
    wall: f64,
    cpu: Option<f64>,
}

impl std::fmt::Display for Rate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.cpu {
            Some(c) => write!(f, "{:.0} (per CPU-second {c:.0})", self.wall),
            None => write!(f, "{:.0}", self.wall),
        }
    }
}

fn timed<T>(n: usize, work: impl FnOnce() -> T) -> (Rate, T) {
    let cpu0 = process_cpu_seconds();
    let t = Instant::now();
    let out = work();
    let wall = n as f64 / t.elapsed().as_secs_f64();
    let cpu = match (cpu0, process_cpu_seconds()) {
        (Some(a), Some(b)) if b > a => Some(n as f64 / (b - a)),
        _ => None,
    };
    (Rate { wall, cpu }, out)
}

/// Evaluations per second of `obj` over `n` uniform points on 1 and on 2 threads.
fn objective_rate(obj: &(dyn Objective + Sync), n: usize) -> Result<(Rate, Rate)> {
    let pts = uniform_points(&obj.bounds(), n, 11);
    let (one, y1) = timed(n, || {
        pts.iter()
            .map(|x| obj.eval(x))
            .collect::<Result<Vec<f64>, _>>()
    });
    let y1 = y1?;
    let pool = two_threads()?;
    let (two, y2) = timed(n, || {
        pool.install(|| {
            pts.par_iter()
                .map(|x| obj.eval(x))
                .collect::<Result<Vec<f64>, _>>()
        })
    });
    ensure!(y1 == y2?, "the thread count changed the results");
    Ok((one, two))
}

fn kitchen_report(
    task: &dyn ScoreTask,
    legal: &[f64],
    n_legal: usize,
    n_uniform: usize,
) -> Result<()> {
    let name = task.name();
    let t = Instant::now();
    let mut g = 0.0;
    for i in 0..n_legal {
        g = task.score(legal, i as u64)?;
    }
    let per = t.elapsed().as_secs_f64() / n_legal as f64;
    println!(
        "{name}: fixed legal point {legal:?}: {per:.3} s/eval = {:.1}/min on 1 thread (g = {g:.3})",
        60.0 / per
    );
    let pts = uniform_points(task.bounds(), n_uniform, 5);
    let t = Instant::now();
    let y1 = pts
        .iter()
        .enumerate()
        .map(|(i, x)| task.score(x, i as u64))
        .collect::<Result<Vec<f64>, _>>()?;
    let wall1 = t.elapsed().as_secs_f64();
    let pool = two_threads()?;
    let t = Instant::now();
    let y2 = pool.install(|| {
        pts.par_iter()
            .enumerate()
            .map(|(i, x)| task.score(x, i as u64))
            .collect::<Result<Vec<f64>, _>>()
    })?;
    let wall2 = t.elapsed().as_secs_f64();
    ensure!(y1 == y2, "the thread count changed the {name} scores");
    let simulated = y1.iter().filter(|&&g| g != -1.0).count();
    let positive = y1.iter().filter(|&&g| g > 0.0).count();
    println!(
        "{name}: {n_uniform} uniform points: {:.1}/min on 1 thread, {:.1}/min on 2; \
         {simulated} simulated (g != -1), {positive} with g > 0",
        60.0 * n_uniform as f64 / wall1,
        60.0 * n_uniform as f64 / wall2
    );
    Ok(())
}

/// Transitions per second of the ch. 5 disc push: `generate_dataset(n)` (uniform `x`, `Δt`,
/// execution noise) on 1 and on 2 threads, checked equal.
fn disc_rate(n: usize) -> Result<(Rate, Rate)> {
    let params = DiscPushParams::default();
    let run = |threads: usize| -> Result<(Rate, Vec<DiscPushSample>)> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let (rate, d) = timed(n, || {
            pool.install(|| DiscPushWorld::generate_dataset(params, n, 3))
        });
        Ok((rate, d?))
    };
    let (one, d1) = run(1)?;
    let (two, d2) = run(2)?;
    ensure!(d1 == d2, "the thread count changed the disc samples");
    Ok((one, two))
}

/// Steps per second of a world with one cup holding `n` settled particles.
fn particle_rate(n: usize, cup: (f64, f64), steps: usize) -> Result<f64> {
    let mut w = World::new(WorldSettings::default(), 0)?;
    let c = w.add_object(
        "cup",
        ObjectKind::Cup(CupSpec::new(cup.0, cup.1)?),
        Pose::new(0.0, 0.0, 0.0),
    )?;
    w.fill_cup(c, n, Liquid::Water)?;
    w.run(50)?;
    let t = Instant::now();
    w.run(steps)?;
    Ok(steps as f64 / t.elapsed().as_secs_f64())
}

/// Runs `cargo xtask sim speed`.
pub fn run(args: &SpeedArgs) -> Result<()> {
    ensure!(
        args.scale.is_finite() && args.scale > 0.0,
        "--scale = {} must be positive",
        args.scale
    );
    let n = |k: usize| ((k as f64 * args.scale).ceil() as usize).max(1);
    println!(
        "cores available: {}",
        std::thread::available_parallelism().map_or(0, |c| c.get())
    );
    let (a, b) = objective_rate(&push3([3.0, 1.0])?, n(400))?;
    println!("push3: {a} evals/s on 1 thread, {b} on 2");
    let (a, b) = objective_rate(&push14(), n(200))?;
    println!("push14: {a} evals/s on 1 thread, {b} on 2");
    let (a, b) = objective_rate(&Rover60::new(), n(4000))?;
    println!("rover60: {a} evals/s on 1 thread, {b} on 2");
    let (a, b) = disc_rate(n(400))?;
    println!(
        "disc push (ch. 5 training samples, x ~ U[-1, 1], dt ~ U[0.05, 3], noisy): \
         {a} transitions/s on 1 thread, {b} on 2"
    );
    for (count, cup) in [(500, (3.5, 4.0)), (1000, (8.0, 5.0))] {
        let r = particle_rate(count, cup, n(300))?;
        println!(
            "particles {count} in a {} x {} cup: {r:.0} steps/s ({:.2} x real time at dt 0.01)",
            cup.0,
            cup.1,
            r * 0.01
        );
    }
    kitchen_report(
        &PushTask::default(),
        &[-3.0, 0.0, 0.0, 1.0, 4.0, 0.0],
        n(20),
        n(200),
    )?;
    if !args.no_kitchen {
        kitchen_report(
            &PourTask::default(),
            &[0.5, 2.5, 9.0, 3.0, 5.0, 4.0, 3.5, 4.0],
            n(2),
            n(20),
        )?;
        kitchen_report(
            &ScoopTask::default(),
            &[0.1, 0.5, 0.3, 0.05, 0.4, 1.2, 0.5, 8.0, 5.0],
            n(2),
            n(20),
        )?;
    }
    Ok(())
}
