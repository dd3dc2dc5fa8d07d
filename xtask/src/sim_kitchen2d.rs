//! `cargo xtask sim kitchen2d`: run one Kitchen2D score-function evaluation and draw it.
//!
//! ```text
//! cargo xtask sim kitchen2d --task pour --x 0.5,2.5,9,3.1,5,4,3.5,4 --out pour.gif
//! cargo xtask sim kitchen2d --task pour --random --seed 3 --out pour.png
//! cargo xtask sim kitchen2d --task scoop --x 0.1,0.5,0.3,0.05,0.4,1.2,0.5,8,5 --out scoop.png
//! cargo xtask sim kitchen2d --task push --x -3,0,0,0.6,2,0 --out push.gif
//! cargo xtask sim kitchen2d --task coffee --seed 2 --out coffee.png
//! ```
//!
//! `.gif` gives an animation, `.png` a strip of `--panels` frames. Particles inside a cup or
//! the spoon are drawn in their liquid's colour, spilled ones in red; the score, the poured
//! or scooped fraction and the reason for a failure are written on the picture and printed.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use kitchen_sim::k2d::render::{
    render_gif, render_png_strip, spilled_particles, RenderOptions, SceneInfo,
};
use kitchen_sim::k2d::tasks::{PourTask, PushTask, ScoopTask, ScoreTask};
use kitchen_sim::k2d::{coffee_scene, CoffeeSceneConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Which Kitchen2D task to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum K2dTask {
    /// Pour (8 inputs: grasp_ratio, rel_x, rel_y, dangle | target w, h, pouring cup w, h).
    Pour,
    /// Scoop (9 inputs: rel_x1, rel_y1, rel_x2, rel_y2, rel_x3, rel_y3, grasp_ratio | w, h).
    Scoop,
    /// Top-down push (6 inputs: x0, y0, angle, duration | goal x, goal y).
    Push,
    /// The coffee task's initial scene (no inputs).
    Coffee,
}

/// Arguments of `cargo xtask sim kitchen2d`.
#[derive(Args, Debug)]
pub struct Kitchen2dArgs {
    /// Which task.
    #[arg(long, value_enum, default_value_t = K2dTask::Pour)]
    pub task: K2dTask,
    /// The input x = (θ | α): numbers separated by commas (quote it if it has spaces).
    #[arg(long, allow_hyphen_values = true, conflicts_with = "random")]
    pub x: Option<String>,
    /// Draw x uniformly from the task's box with `--seed`.
    #[arg(long)]
    pub random: bool,
    /// Seed of the random x and of the evaluation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file: `.gif` (animation) or `.png` (strip).
    #[arg(long, default_value = "kitchen2d.png")]
    pub out: PathBuf,
    /// Frames in a PNG strip.
    #[arg(long, default_value_t = 4)]
    pub panels: usize,
    /// Pixel width of one frame.
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    /// Record a frame every this many physics steps.
    #[arg(long, default_value_t = 25)]
    pub every: u64,
}

fn parse_numbers(values: &str) -> Result<Vec<f64>> {
    values
        .split(|c: char| c == ',' || c == '[' || c == ']' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .with_context(|| format!("`{t}` is not a number"))
        })
        .collect()
}

/// Runs `cargo xtask sim kitchen2d`.
pub fn run(args: &Kitchen2dArgs) -> Result<()> {
    let opts = |caption: Vec<String>| RenderOptions {
        frame_width: args.width,
        strip_frames: args.panels.max(1),
        caption,
        ..RenderOptions::default()
    };
    let write = |scene: &SceneInfo, frames: &[kitchen_sim::k2d::Snapshot], o: &RenderOptions| {
        let gif = args
            .out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("gif"));
        if gif {
            render_gif(scene, frames, &args.out, o)
        } else {
            render_png_strip(scene, frames, &args.out, o)
        }
    };
    if args.task == K2dTask::Coffee {
        let w = coffee_scene(args.seed, &CoffeeSceneConfig::default())?;
        let scene = SceneInfo::of_world(&w);
        let o = RenderOptions {
            view: Some((-32.0, 32.0, -2.0, 16.0)),
            frame_width: args.width.max(640),
            ..opts(vec![format!("coffee scene, seed {}", args.seed)])
        };
        write(&scene, &[w.snapshot()], &o)?;
        println!("wrote {}", args.out.display());
        return Ok(());
    }
    let task: Box<dyn ScoreTask> = match args.task {
        K2dTask::Pour => Box::new(PourTask::default()),
        K2dTask::Scoop => Box::new(ScoopTask::default()),
        K2dTask::Push => Box::new(PushTask::default()),
        K2dTask::Coffee => unreachable!("handled above"),
    };
    let x = match (&args.x, args.random) {
        (Some(v), _) => parse_numbers(v)?,
        (None, true) => task.sample_uniform(&mut ChaCha8Rng::seed_from_u64(args.seed)),
        (None, false) => bail!("give --x with {} numbers, or --random", task.dim()),
    };
    let ev = task.evaluate(&x, args.seed, args.every.max(1))?;
    let o = &ev.outcome;
    let what = match args.task {
        K2dTask::Pour => "poured into target",
        K2dTask::Scoop => "spoon fill fraction",
        _ => "distance to goal",
    };
    let mut caption = vec![
        format!(
            "{} g = {:.3} ({})",
            task.name(),
            o.score,
            if o.success { "success" } else { "failure" }
        ),
        format!("{what}: {:.3}", o.measure),
    ];
    if let Some(r) = o.reason {
        caption.push(r.to_string());
    }
    // Where did the liquid go? Count the red (uncontained) particles on each side of the
    // target cup in the last frame.
    let target = ev.scene.bodies.iter().position(|b| b.name == "target");
    if let (Some(t), Some(last)) = (target, ev.frames.last()) {
        let tx = last.objects[t].x;
        let spilled = spilled_particles(&ev.scene, last);
        if !spilled.is_empty() {
            let left = spilled
                .iter()
                .filter(|&&i| (last.particles[i][0] as f64) < tx)
                .count();
            caption.push(format!(
                "{} particles (red) missed: {left} left of the target, {} right",
                spilled.len(),
                spilled.len() - left
            ));
        }
    }
    println!("x = {x:?}");
    for line in &caption {
        println!("{line}");
    }
    write(&ev.scene, &ev.frames, &opts(caption))?;
    println!("wrote {} ({} frames)", args.out.display(), ev.frames.len());
    Ok(())
}
