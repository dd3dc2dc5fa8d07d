//! `cargo xtask sim`: render a pushing rollout so a person can see what an action does.
//!
//! ```text
//! cargo xtask sim push14 --x "-1.4,1.47,3.75,1.4,15,5.07,1.06,-3.46,-2.35,3.23,15,0.63,0,0" --out push.gif
//! cargo xtask sim push14 --x action.txt --out push.png
//! cargo xtask sim push14 --random --seed 3 --out push.png
//! cargo xtask sim push14 --best-of 500 --seed 1 --out good.png
//! cargo xtask sim push3 --goal 2,1 --x -3,-1,10 --out push3.png
//! ```
//!
//! `.gif` gives an animation (one frame every 4 steps, real time), `.png` a strip of
//! `--panels` snapshots with the objects' trails and goals.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use kitchen_sim::prelude::{Push14, Push3, Push4, Rollout, Shape, Task};
use plotters::coord::Shift;
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

#[path = "sim_speed.rs"]
mod speed;

#[path = "sim_disc.rs"]
mod disc;

/// Arguments of `cargo xtask sim`.
#[derive(Args, Debug)]
pub struct SimArgs {
    /// Which world to simulate.
    #[command(subcommand)]
    pub task: SimTask,
}

/// The worlds `sim` can render.
#[derive(Subcommand, Debug)]
pub enum SimTask {
    /// Two robots pushing a box and a disc to their goals (14 parameters).
    Push14(ActionArgs),
    /// One robot pushing a disc (r_x, r_y, t_r).
    Push3(SingleArgs),
    /// One robot pushing a disc (r_x, r_y, r_θ, t_r).
    Push4(SingleArgs),
    /// Kitchen2D (ch. 3): pour, scoop, top-down push or the coffee scene.
    Kitchen2d(crate::sim_kitchen2d::Kitchen2dArgs),
    /// Kitchen3D (ch. 3): the PR2 pouring, scooping or picking, rendered from a fixed camera.
    Kitchen3d(crate::sim_kitchen3d::Kitchen3dArgs),
    /// The ch. 5 disc push: scatter of noisy outcomes and one rollout per mode (PNG).
    Disc(disc::DiscArgs),
    /// Measure evaluation speed (push-3D/14D, rover-60D, Kitchen2D, particles) and print it.
    Speed(speed::SpeedArgs),
}

/// How to choose the action and where to draw it.
#[derive(Args, Debug)]
pub struct ActionArgs {
    /// The action: one argument holding the numbers separated by commas (or spaces, quoted),
    /// or a file holding them. Exactly one value, so that a leading minus sign is read as a
    /// number and the flags after it (`--out`) stay flags.
    #[arg(long, num_args = 1, allow_hyphen_values = true, conflicts_with_all = ["random", "best_of"])]
    pub x: Option<Vec<String>>,
    /// Use one uniformly random action drawn from `--seed`.
    #[arg(long)]
    pub random: bool,
    /// Draw N random actions from `--seed`, evaluate them in parallel, render the best.
    #[arg(long, value_name = "N")]
    pub best_of: Option<usize>,
    /// Seed of the random action(s) and, with `--noisy`, of the execution noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Execute with the task's noise (drawn from `--seed`) instead of noise-free.
    #[arg(long)]
    pub noisy: bool,
    /// Output file: `.gif` (animation) or `.png` (strip of snapshots).
    #[arg(long, default_value = "push.png")]
    pub out: PathBuf,
    /// Number of snapshots in a PNG strip.
    #[arg(long, default_value_t = 6)]
    pub panels: usize,
    /// Side of one panel (PNG) or of the animation (GIF), in pixels.
    #[arg(long, default_value_t = 300)]
    pub size: u32,
}

/// A single-robot task: the action plus the goal.
#[derive(Args, Debug)]
pub struct SingleArgs {
    /// Action and output.
    #[command(flatten)]
    pub action: ActionArgs,
    /// Goal `gx,gy` (default: drawn from `--goal-seed`).
    #[arg(long, allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// Seed of the random goal.
    #[arg(long, default_value_t = 0)]
    pub goal_seed: u64,
}

/// Runs `cargo xtask sim`.
pub fn run(args: &SimArgs) -> Result<()> {
    match &args.task {
        SimTask::Push14(a) => render_task(&Push14::new(), a),
        SimTask::Push3(s) => {
            let task = match &s.goal {
                Some(g) => Push3::new(parse_goal(g)?)?,
                None => Push3::with_random_goal(s.goal_seed),
            };
            render_task(&task, &s.action)
        }
        SimTask::Push4(s) => {
            let task = match &s.goal {
                Some(g) => Push4::new(parse_goal(g)?)?,
                None => Push4::with_random_goal(s.goal_seed),
            };
            render_task(&task, &s.action)
        }
        SimTask::Kitchen2d(k) => crate::sim_kitchen2d::run(k),
        SimTask::Kitchen3d(k) => crate::sim_kitchen3d::run(k),
        SimTask::Disc(a) => disc::run(a),
        SimTask::Speed(a) => speed::run(a),
    }
}

fn parse_goal(s: &str) -> Result<[f64; 2]> {
    let v = parse_numbers(s)?;
    if v.len() != 2 {
        bail!("--goal takes two numbers, got {}", v.len());
    }
    Ok([v[0], v[1]])
}

/// Numbers separated by commas, spaces or brackets (so a printed `Vec` pastes back in).
fn parse_numbers(s: &str) -> Result<Vec<f64>> {
    s.split(|c: char| c == ',' || c == '[' || c == ']' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .with_context(|| format!("`{t}` is not a number"))
        })
        .collect()
}

fn read_action(values: &[String]) -> Result<Vec<f64>> {
    if let [single] = values {
        let path = Path::new(single);
        if path.is_file() {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            return parse_numbers(&text);
        }
    }
    parse_numbers(&values.join(" "))
}

fn random_action(bounds: &[(f64, f64)], seed: u64, index: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    bounds
        .iter()
        .map(|&(lo, hi)| rng.random_range(lo..=hi))
        .collect()
}

fn render_task<T: Task>(task: &T, args: &ActionArgs) -> Result<()> {
    let bounds = task.bounds();
    let x = if let Some(values) = &args.x {
        read_action(values)?
    } else if let Some(n) = args.best_of {
        if n == 0 {
            bail!("--best-of needs at least one action");
        }
        // Noise-free search; each candidate has its own stream, so the pick does not depend
        // on the thread count. Failed rollouts (exploded) are skipped.
        let best = (0..n as u64)
            .into_par_iter()
            .filter_map(|i| {
                let x = random_action(bounds, args.seed, i);
                task.reward(&x, None).ok().map(|r| (r, i, x))
            })
            .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)))
            .context("every candidate failed")?;
        println!(
            "best of {n}: candidate {} with reward {:.4}",
            best.1, best.0
        );
        best.2
    } else if args.random {
        random_action(bounds, args.seed, 0)
    } else {
        bail!("give the action with --x, or use --random / --best-of N");
    };

    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let noise: Option<&mut dyn rand::RngCore> = if args.noisy { Some(&mut rng) } else { None };
    let gif = match args.out.extension().and_then(|e| e.to_str()) {
        Some("gif") => true,
        Some("png") => false,
        _ => bail!("--out must end in .gif or .png: {}", args.out.display()),
    };
    let (reward, rollout) = task
        .rollout(&x, noise, Some(if gif { 4 } else { 1 }))
        .with_context(|| format!("simulating {}", task.name()))?;
    let f_star = task
        .max_reward()
        .map_or(String::new(), |f| format!(" (max {f:.4})"));
    println!("{} reward {reward:.4}{f_star}", task.name());
    println!("x = {x:?}");
    let title = format!("{}  reward {reward:.3}{f_star}", task.name());
    let goals = task.goals();
    let view = View::fit(&rollout, &goals);
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let dt = 0.01;
    if gif {
        let size = args.size.max(100);
        let root = BitMapBackend::gif(&args.out, (size, size + 30), 40)?.into_drawing_area();
        for f in 0..rollout.frames.len() {
            root.fill(&WHITE)?;
            let (head, body) = root.split_vertically(30);
            head.draw_text(
                &title,
                &("sans-serif", 16).into_font().color(&BLACK),
                (8, 7),
            )?;
            draw_frame(&body, &rollout, f, &goals, &view, dt)?;
            root.present()?;
        }
    } else {
        let panels = args.panels.clamp(1, 20);
        let size = args.size.max(100);
        let root =
            BitMapBackend::new(&args.out, (size * panels as u32, size + 30)).into_drawing_area();
        root.fill(&WHITE)?;
        let (head, body) = root.split_vertically(30);
        head.draw_text(
            &title,
            &("sans-serif", 18).into_font().color(&BLACK),
            (8, 6),
        )?;
        let last = rollout.frames.len() - 1;
        for (k, area) in body.split_evenly((1, panels)).iter().enumerate() {
            let f = if panels == 1 {
                last
            } else {
                k * last / (panels - 1)
            };
            draw_frame(area, &rollout, f, &goals, &view, dt)?;
        }
        root.present()?;
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

/// The world rectangle shown: where the objects go, the goals, the hands' start, a margin;
/// square.
struct View {
    x: (f64, f64),
    y: (f64, f64),
}

impl View {
    fn fit(r: &Rollout, goals: &[[f64; 2]]) -> View {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        let mut grow = |p: [f64; 2], pad: f64| {
            x0 = x0.min(p[0] - pad);
            x1 = x1.max(p[0] + pad);
            y0 = y0.min(p[1] - pad);
            y1 = y1.max(p[1] + pad);
        };
        // Objects over the whole rollout, hands where they start (a hand that flies off
        // after its push is clipped rather than shrinking the picture).
        for (k, f) in r.frames.iter().enumerate() {
            for (i, (pose, body)) in f.poses.iter().zip(&r.bodies).enumerate() {
                if i < r.n_objects || k == 0 {
                    grow(pose.0, body.shape.bounding_radius());
                }
            }
        }
        for &g in goals {
            grow(g, 0.4);
        }
        let side = (x1 - x0).max(y1 - y0) + 1.0;
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        View {
            x: (cx - 0.5 * side, cx + 0.5 * side),
            y: (cy - 0.5 * side, cy + 0.5 * side),
        }
    }
}

const OBJECT_COLOURS: [RGBColor; 3] = [
    RGBColor(230, 126, 34),
    RGBColor(41, 128, 185),
    RGBColor(39, 174, 96),
];

/// Outline of a body at a pose, in world coordinates (discs as 40-gons).
fn outline(shape: &Shape, centre: [f64; 2], angle: f64) -> Vec<(f64, f64)> {
    let (c, s) = (angle.cos(), angle.sin());
    let place = |lx: f64, ly: f64| (centre[0] + c * lx - s * ly, centre[1] + s * lx + c * ly);
    match *shape {
        Shape::Rect {
            half_extents: [hx, hy],
        } => {
            vec![
                place(-hx, -hy),
                place(hx, -hy),
                place(hx, hy),
                place(-hx, hy),
            ]
        }
        Shape::Disc { radius } => (0..40)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * k as f64 / 40.0;
                place(radius * a.cos(), radius * a.sin())
            })
            .collect(),
    }
}

fn draw_frame(
    area: &DrawingArea<BitMapBackend, Shift>,
    r: &Rollout,
    f: usize,
    goals: &[[f64; 2]],
    view: &View,
    dt: f64,
) -> Result<()> {
    let frame = &r.frames[f];
    let mut chart = ChartBuilder::on(area)
        .margin(6)
        .x_label_area_size(18)
        .y_label_area_size(24)
        .caption(
            format!("t = {:.2} s", frame.step as f64 * dt),
            ("sans-serif", 14),
        )
        .build_cartesian_2d(view.x.0..view.x.1, view.y.0..view.y.1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(3)
        .y_labels(3)
        .label_style(("sans-serif", 10))
        .draw()?;
    for (i, g) in goals.iter().enumerate() {
        let col = OBJECT_COLOURS[i % OBJECT_COLOURS.len()];
        let d = 0.25;
        for seg in [
            [(g[0] - d, g[1] - d), (g[0] + d, g[1] + d)],
            [(g[0] - d, g[1] + d), (g[0] + d, g[1] - d)],
        ] {
            chart.draw_series(std::iter::once(PathElement::new(
                seg.to_vec(),
                col.stroke_width(2),
            )))?;
        }
    }
    // Trails of the objects' centres up to this frame.
    for i in 0..r.n_objects {
        let col = OBJECT_COLOURS[i % OBJECT_COLOURS.len()];
        let trail: Vec<(f64, f64)> = r.frames[..=f]
            .iter()
            .map(|fr| (fr.poses[i].0[0], fr.poses[i].0[1]))
            .collect();
        chart.draw_series(std::iter::once(PathElement::new(
            trail,
            col.stroke_width(1),
        )))?;
    }
    for (i, (pose, body)) in frame.poses.iter().zip(&r.bodies).enumerate() {
        // plotters clamps (does not clip) out-of-range points: skip bodies fully outside.
        let reach = body.shape.bounding_radius();
        let (cx, cy) = (pose.0[0], pose.0[1]);
        if cx + reach < view.x.0
            || cx - reach > view.x.1
            || cy + reach < view.y.0
            || cy - reach > view.y.1
        {
            continue;
        }
        let pts = outline(&body.shape, pose.0, pose.1);
        let (fill, edge) = if i < r.n_objects {
            let c = OBJECT_COLOURS[i % OBJECT_COLOURS.len()];
            (c.mix(0.6), c)
        } else {
            (RGBColor(90, 90, 90).mix(0.5), RGBColor(40, 40, 40))
        };
        chart.draw_series(std::iter::once(Polygon::new(pts.clone(), fill.filled())))?;
        let mut closed = pts;
        closed.push(closed[0]);
        chart.draw_series(std::iter::once(PathElement::new(
            closed,
            edge.stroke_width(1),
        )))?;
        if let Shape::Disc { radius } = body.shape {
            // A spoke shows the disc's rotation.
            let tip = (
                pose.0[0] + radius * pose.1.cos(),
                pose.0[1] + radius * pose.1.sin(),
            );
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(pose.0[0], pose.0[1]), tip],
                edge.stroke_width(1),
            )))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_parse_from_lists_and_vec_syntax() {
        assert_eq!(parse_numbers("1, -2.5 3").unwrap(), vec![1.0, -2.5, 3.0]);
        assert_eq!(parse_numbers("[1.0, 2.0]\n").unwrap(), vec![1.0, 2.0]);
        assert!(parse_numbers("1, x").is_err());
        let v = vec!["-1".to_string(), "2,3".to_string()];
        assert_eq!(read_action(&v).unwrap(), vec![-1.0, 2.0, 3.0]);
    }

    #[test]
    fn random_actions_are_seeded_and_inside_the_box() {
        let task = Push14::new();
        let a = random_action(task.bounds(), 3, 0);
        assert_eq!(a, random_action(task.bounds(), 3, 0));
        assert_ne!(a, random_action(task.bounds(), 3, 1));
        assert!(a
            .iter()
            .zip(task.bounds())
            .all(|(v, &(lo, hi))| (lo..=hi).contains(v)));
    }
}
