//! `cargo xtask sim kitchen3d`: render a Kitchen3D primitive (PR2, table, objects, particles)
//! from the fixed camera as a PNG strip of frames.
//!
//! ```text
//! cargo xtask sim kitchen3d --task pour --x 0.5,0,0.06,0.13,2.4,0.035,0.1,0.1,0.05,0.5,0 --out pour.png
//! cargo xtask sim kitchen3d --task scoop --random --seed 2 --out scoop.png --close
//! cargo xtask sim kitchen3d --task pick --x 0.5 --out pick.png
//! ```
//!
//! `--random` draws uniform points from the task's box (from `--seed`) until one is legal and
//! renders it; `--best-of N` evaluates N random points and renders the best.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use kitchen_sim::k3d::primitives::pick;
use kitchen_sim::k3d::render::{save_strip, Camera};
use kitchen_sim::k3d::{
    Arm, ObjectKind, Outcome3d, Pour3d, RrtSettings, Scoop3d, Task3d, World, WorldSettings,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Which Kitchen3D primitive to render.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Kitchen3dTask {
    /// Pour from a held cup into a bowl (11 inputs).
    Pour,
    /// Scoop from a bowl with a spoon (8 inputs).
    Scoop,
    /// Pick a cup from the table (1 input: the grasp height ratio).
    Pick,
}

/// Arguments of `cargo xtask sim kitchen3d`.
#[derive(Args, Debug)]
pub struct Kitchen3dArgs {
    /// The primitive.
    #[arg(long, value_enum, default_value = "pour")]
    pub task: Kitchen3dTask,
    /// The input: one argument of numbers separated by commas (or spaces, quoted).
    #[arg(long, allow_hyphen_values = true, conflicts_with_all = ["random", "best_of"])]
    pub x: Option<String>,
    /// Use a random legal input drawn from `--seed`.
    #[arg(long)]
    pub random: bool,
    /// Evaluate N random inputs and render the best.
    #[arg(long, value_name = "N")]
    pub best_of: Option<usize>,
    /// Seed of the random inputs.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output PNG.
    #[arg(long, default_value = "kitchen3d.png")]
    pub out: PathBuf,
    /// Number of frames in the strip.
    #[arg(long, default_value_t = 5)]
    pub panels: usize,
    /// Use a close-up camera on the bowl instead of the default view of the whole robot.
    #[arg(long)]
    pub close: bool,
    /// Side of one frame in pixels.
    #[arg(long, default_value_t = 360)]
    pub size: u32,
}

fn parse_x(v: &str) -> Result<Vec<f64>> {
    v.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>()
                .with_context(|| format!("bad number {s:?}"))
        })
        .collect()
}

fn pick_rollout(x: &[f64], record: u64) -> Result<(Outcome3d, World)> {
    if x.len() != 1 {
        bail!("pick takes 1 input (grasp ratio), got {}", x.len());
    }
    let mut w = World::new(WorldSettings::default())?;
    w.record_every = record;
    let cup = w.add_object(
        "cup",
        ObjectKind::Cup {
            radius: 0.035,
            height: 0.1,
        },
        0.62,
        -0.2,
        0.0,
    )?;
    w.fill(cup, 0.4)?;
    w.run(30)?;
    let o = pick(&mut w, Arm::Right, cup, x[0], &RrtSettings::default())?;
    Ok((o, w))
}

fn rollout(task: Kitchen3dTask, x: &[f64], record: u64) -> Result<(Outcome3d, World)> {
    Ok(match task {
        Kitchen3dTask::Pour => Pour3d::default().run(x, record)?,
        Kitchen3dTask::Scoop => Scoop3d::default().run(x, record)?,
        Kitchen3dTask::Pick => pick_rollout(x, record)?,
    })
}

fn bounds(task: Kitchen3dTask) -> Vec<(f64, f64)> {
    match task {
        Kitchen3dTask::Pour => Pour3d::default().bounds().to_vec(),
        Kitchen3dTask::Scoop => Scoop3d::default().bounds().to_vec(),
        Kitchen3dTask::Pick => vec![(0.2, 0.8)],
    }
}

/// Runs `cargo xtask sim kitchen3d`.
pub fn run(a: &Kitchen3dArgs) -> Result<()> {
    let b = bounds(a.task);
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let draw = |rng: &mut ChaCha8Rng| -> Vec<f64> {
        b.iter()
            .map(|&(lo, hi)| rng.random_range(lo..=hi))
            .collect()
    };
    let x = if let Some(v) = &a.x {
        parse_x(v)?
    } else if let Some(n) = a.best_of {
        let mut best: Option<(f64, Vec<f64>)> = None;
        for _ in 0..n.max(1) {
            let x = draw(&mut rng);
            let (o, _) = rollout(a.task, &x, 0)?;
            if o.legal && best.as_ref().is_none_or(|b| o.score > b.0) {
                best = Some((o.score, x));
            }
        }
        best.with_context(|| format!("none of the {n} random inputs is legal"))?
            .1
    } else if a.random {
        let mut found = None;
        for _ in 0..100 {
            let x = draw(&mut rng);
            let (o, _) = rollout(a.task, &x, 0)?;
            if o.legal {
                found = Some(x);
                break;
            }
        }
        found.context("no legal random input in 100 draws")?
    } else {
        bail!("give --x, --random or --best-of");
    };
    let t0 = std::time::Instant::now();
    let (o, _) = rollout(a.task, &x, 0)?;
    let secs = t0.elapsed().as_secs_f64();
    let (score, legal) = (o.score, o.legal);
    let (_, w) = rollout(a.task, &x, 6)?;
    let frames = &w.frames;
    if frames.is_empty() {
        bail!(
            "x = {x:?} is illegal ({}): nothing was simulated, so there is nothing to draw",
            o.reason.as_deref().unwrap_or("no reason given")
        );
    }
    let k = a.panels.clamp(1, frames.len());
    let picked: Vec<_> = (0..k)
        .map(|i| {
            frames[((i as f64 + 1.0) / k as f64 * (frames.len() - 1) as f64).round() as usize]
                .clone()
        })
        .collect();
    let cam = if a.close {
        Camera {
            eye: [1.35, -1.05, 1.3],
            target: [0.62, -0.2, 0.85],
            fov: 0.6,
        }
    } else {
        Camera::default()
    };
    save_strip(&picked, &cam, a.size, &a.out)?;
    println!(
        "x = {x:?}\nlegal = {legal}, score = {score:.4}, evaluation {secs:.2} s\nwrote {}",
        a.out.display()
    );
    Ok(())
}
