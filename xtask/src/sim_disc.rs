//! `cargo xtask sim disc`: the multi-modal outcome of the ch. 5 disc push (thesis Fig. 5-6).
//!
//! ```text
//! cargo xtask sim disc --x 0.3 --duration 2 --samples 300 --seed 1 --out docs/img/disc-modes.png
//! ```
//!
//! Left: `Δs` of `--samples` noisy executions of `a = (0, x, Δt)` (blue) and of the centred
//! control push `a = (0, 0, Δt)` (grey), each with its own ChaCha8 stream. Right: one rollout
//! from each mode (the sample nearest each two-means centre): disc outlines at the start and
//! the end, the pusher's centre path and its last pose.

use std::path::PathBuf;

use anyhow::{ensure, Result};
use clap::Args;
use kitchen_sim::prelude::{DiscPushAction, DiscPushParams, DiscPushWorld, Shape};
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Arguments of `cargo xtask sim disc`.
#[derive(Args, Debug)]
pub struct DiscArgs {
    /// Lateral offset `x` of the push.
    #[arg(long, default_value_t = 0.3, allow_hyphen_values = true)]
    pub x: f64,
    /// Duration `Δt` of the push.
    #[arg(long, default_value_t = 2.0)]
    pub duration: f64,
    /// Noisy executions per action.
    #[arg(long, default_value_t = 300)]
    pub samples: usize,
    /// Seed of the execution noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output PNG.
    #[arg(long, default_value = "disc-modes.png")]
    pub out: PathBuf,
}

fn sample(w: &DiscPushWorld, a: &DiscPushAction, i: usize, seed: u64) -> Result<[f64; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(i as u64);
    Ok(w.transition([0.0, 0.0], a, Some(&mut rng), None)?.delta)
}

/// Two-means centres (Lloyd from the extremes along `Δx`).
fn two_means(d: &[[f64; 2]]) -> [[f64; 2]; 2] {
    let lo = d.iter().fold(d[0], |a, &b| if b[0] < a[0] { b } else { a });
    let hi = d.iter().fold(d[0], |a, &b| if b[0] > a[0] { b } else { a });
    let mut c = [lo, hi];
    let dist = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    for _ in 0..100 {
        let mut sum = [[0.0; 3]; 2];
        for p in d {
            let k = usize::from(dist(*p, c[1]) < dist(*p, c[0]));
            sum[k][0] += p[0];
            sum[k][1] += p[1];
            sum[k][2] += 1.0;
        }
        for k in 0..2 {
            if sum[k][2] > 0.0 {
                c[k] = [sum[k][0] / sum[k][2], sum[k][1] / sum[k][2]];
            }
        }
    }
    c
}

/// Runs `cargo xtask sim disc`.
pub fn run(args: &DiscArgs) -> Result<()> {
    ensure!(
        args.samples >= 2,
        "--samples = {} must be at least 2",
        args.samples
    );
    let params = DiscPushParams::default();
    let w = DiscPushWorld::free_space(params)?;
    let a = DiscPushAction::from_slice(&[0.0, args.x, args.duration])?;
    let a0 = DiscPushAction::from_slice(&[0.0, 0.0, args.duration])?;
    let d: Vec<[f64; 2]> = (0..args.samples)
        .into_par_iter()
        .map(|i| sample(&w, &a, i, args.seed))
        .collect::<Result<_>>()?;
    let d0: Vec<[f64; 2]> = (0..args.samples)
        .into_par_iter()
        .map(|i| sample(&w, &a0, i, args.seed ^ 0x5eed))
        .collect::<Result<_>>()?;
    let c = two_means(&d);
    let nearest = |ck: [f64; 2]| {
        (0..d.len())
            .min_by(|&i, &j| {
                let di = (d[i][0] - ck[0]).hypot(d[i][1] - ck[1]);
                let dj = (d[j][0] - ck[0]).hypot(d[j][1] - ck[1]);
                di.total_cmp(&dj)
            })
            .unwrap_or(0)
    };
    let picks = [nearest(c[0]), nearest(c[1])];
    let sizes = {
        let k1 = d
            .iter()
            .filter(|p| {
                (p[0] - c[1][0]).hypot(p[1] - c[1][1]) < (p[0] - c[0][0]).hypot(p[1] - c[0][1])
            })
            .count();
        [d.len() - k1, k1]
    };

    let root = BitMapBackend::new(&args.out, (1100, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(520);
    let all = d.iter().chain(&d0);
    let (mut x0, mut x1, mut y0, mut y1) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for p in all {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    let pad = 0.05;
    let mut chart = ChartBuilder::on(&left)
        .caption(
            format!(
                "Δs of {} noisy pushes, a = (0, {}, {})",
                args.samples, args.x, args.duration
            ),
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), (y0 - pad)..(y1 + pad))?;
    chart
        .configure_mesh()
        .x_desc("Δx (along the push)")
        .y_desc("Δy")
        .draw()?;
    chart
        .draw_series(
            d0.iter()
                .map(|p| Circle::new((p[0], p[1]), 2, RGBColor(150, 150, 150).filled())),
        )?
        .label("control a = (0, 0, Δt)")
        .legend(|(x, y)| Circle::new((x, y), 3, RGBColor(150, 150, 150).filled()));
    chart
        .draw_series(
            d.iter()
                .map(|p| Circle::new((p[0], p[1]), 2, BLUE.filled())),
        )?
        .label(format!(
            "a = (0, {}, Δt): clusters of {} and {}",
            args.x, sizes[0], sizes[1]
        ))
        .legend(|(x, y)| Circle::new((x, y), 3, BLUE.filled()));
    chart.draw_series(
        c.iter()
            .map(|ck| Cross::new((ck[0], ck[1]), 6, RED.stroke_width(2))),
    )?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;

    // Right: one rollout per mode.
    let colors = [RGBColor(214, 39, 40), RGBColor(31, 119, 180)];
    let mut chart = ChartBuilder::on(&right)
        .caption(
            "one rollout from each cluster (pusher path, last pose)",
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(-2.0f64..2.5, -1.6f64..1.8)?;
    chart.configure_mesh().draw()?;
    let disc_r = params.object_radius;
    let half = params.pusher_half_extents;
    let pusher_shape = Shape::Rect { half_extents: half };
    let circle = |centre: [f64; 2]| -> Vec<(f64, f64)> {
        (0..=40)
            .map(|k| {
                let t = 2.0 * std::f64::consts::PI * k as f64 / 40.0;
                (centre[0] + disc_r * t.cos(), centre[1] + disc_r * t.sin())
            })
            .collect()
    };
    chart.draw_series(std::iter::once(PathElement::new(
        circle([0.0, 0.0]),
        BLACK.mix(0.5),
    )))?;
    for (k, &i) in picks.iter().enumerate() {
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
        rng.set_stream(i as u64);
        let out = w.transition([0.0, 0.0], &a, Some(&mut rng), Some(4))?;
        let col = colors[k];
        let pusher_path: Vec<(f64, f64)> = out
            .frames
            .iter()
            .filter(|f| f.poses.len() > 1)
            .map(|f| (f.poses[1].0[0], f.poses[1].0[1]))
            .collect();
        let disc_path: Vec<(f64, f64)> = out
            .frames
            .iter()
            .map(|f| (f.poses[0].0[0], f.poses[0].0[1]))
            .collect();
        chart.draw_series(std::iter::once(PathElement::new(
            pusher_path,
            col.stroke_width(1),
        )))?;
        chart.draw_series(std::iter::once(PathElement::new(
            disc_path,
            col.stroke_width(3),
        )))?;
        if let Some(f) = out.frames.iter().rev().find(|f| f.poses.len() > 1) {
            let (p, ang) = f.poses[1];
            let mut poly = super::outline(&pusher_shape, p, ang);
            poly.push(poly[0]);
            chart.draw_series(std::iter::once(PathElement::new(poly, col.stroke_width(2))))?;
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                circle(out.next_state),
                col.stroke_width(2),
            )))?
            .label(format!("Δs = ({:.2}, {:.2})", out.delta[0], out.delta[1]))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    println!(
        "{}: a = (0, {}, {}), {} samples: cluster centres ({:.3}, {:.3}) [{}] and ({:.3}, {:.3}) [{}]",
        args.out.display(),
        args.x,
        args.duration,
        args.samples,
        c[0][0],
        c[0][1],
        sizes[0],
        c[1][0],
        c[1][1],
        sizes[1]
    );
    Ok(())
}
