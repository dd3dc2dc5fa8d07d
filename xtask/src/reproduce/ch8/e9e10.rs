//! E9 (2-D illustration: a new Mondrian partition every iteration, Fig. 8-5) and E10 (the
//! crossover connection of §4; the variance-starvation figure of §1.5 is not run) — spec
//! ch. 8 §6 E9/E10.

use super::util::{JsonlSink, PALETTE};
use super::Prof;
use crate::reproduce::{experiment_dir, sub_seed, write_report, Claim, ReproduceArgs};
use bo_acquisition::Objective;
use bo_benchmarks::synthetic::{AdditiveDrawConfig, AdditiveGpDraw, GroupRule};
use ebo_ensemble::mondrian::{mondrian_partition, Leaf};
use ebo_ensemble::rng::{stream, Purpose};
use ebo_ensemble::{BatchOptimizer, EboConfig, EboOptimizer};
use plotters::prelude::*;
use std::time::Instant;

/// E9: 10 iterations of 20 queries with S = 20, N_p = 50 on a 2-D draw with z = [0, 1],
/// k = [10, 10], σ = 0.01; the partitions of every iteration are recomputed from the
/// recorded observations and the per-iteration partition stream.
pub fn e9(args: &ReproduceArgs, prof: &Prof) -> anyhow::Result<Vec<Claim>> {
    let t0 = Instant::now();
    let dir = experiment_dir(args, "ch8", "e9")?;
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let mut fc = AdditiveDrawConfig::ebo_laplace(2, 100);
    fc.groups = GroupRule::Fixed(vec![vec![0], vec![1]]);
    let f = AdditiveGpDraw::new(&fc, sub_seed(args.seed, "e9-fn", 0))?;
    let x_star = f.optimizer().unwrap_or(vec![0.5, 0.5]);
    let cfg = EboConfig {
        seed: sub_seed(args.seed, "e9-ebo", 0),
        opt_n: prof.bo_opt_n,
        local_max_evals: prof.bo_local_evals,
        ..EboConfig::illustration2d()
    };
    let mut opt = EboOptimizer::new(f.bounds(), cfg.clone())?;
    let iters = prof.e9_iterations;
    let mut batches = Vec::new();
    for t in 1..=iters {
        let xs = opt.ask(20)?;
        for (b, x) in xs.iter().enumerate() {
            let mut r =
                super::util::noise_rng(sub_seed(args.seed, "e9-noise", 0), t as u64, b as u64);
            match f.eval_noisy(x, &mut r) {
                Ok(y) if y.is_finite() => opt.tell(x, y)?,
                Ok(y) => opt.tell_failure(x, &format!("objective returned {y}"))?,
                Err(e) => opt.tell_failure(x, &e.to_string())?,
            }
        }
        batches.push(xs);
    }
    let st = opt.state();
    let mut partitions: Vec<Vec<Leaf>> = Vec::new();
    for t in 1..=iters {
        let n_obs = st.timings[t - 1].n_obs;
        let mut rng = stream(cfg.seed, t as u64, 0, Purpose::Partition);
        let p = mondrian_partition(
            &st.x[..n_obs],
            2,
            cfg.max_leaves,
            cfg.split_threshold,
            cfg.leaf_overlap,
            &mut rng,
        );
        assert_eq!(p.len(), st.timings[t - 1].n_leaves, "recomputed partition");
        log.write(&serde_json::json!({"iteration": t, "n_obs": n_obs, "leaves": p.iter().map(|l| (l.lo.clone(), l.hi.clone())).collect::<Vec<_>>(), "batch": batches[t-1]}))?;
        partitions.push(p);
    }
    // Figure: one panel per iteration.
    let path = dir.join("fig8-5-partitions.png");
    {
        let cols = 5;
        let rows = iters.div_ceil(cols);
        let root =
            BitMapBackend::new(&path, (300 * cols as u32, 320 * rows as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        let areas = root.split_evenly((rows, cols));
        for (t, area) in areas.iter().enumerate().take(iters) {
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("t = {} ({} leaves)", t + 1, partitions[t].len()),
                    ("sans-serif", 16),
                )
                .margin(6)
                .x_label_area_size(18)
                .y_label_area_size(24)
                .build_cartesian_2d(0.0..1.0f64, 0.0..1.0f64)?;
            chart.configure_mesh().disable_mesh().draw()?;
            for l in &partitions[t] {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(l.lo[0], l.lo[1]), (l.hi[0], l.hi[1])],
                    BLACK.stroke_width(1),
                )))?;
            }
            let n_obs = st.timings[t].n_obs;
            chart.draw_series(
                st.x[..n_obs]
                    .iter()
                    .map(|p| Circle::new((p[0], p[1]), 2, RGBColor(150, 150, 150).filled())),
            )?;
            chart.draw_series(
                batches[t]
                    .iter()
                    .map(|p| Circle::new((p[0], p[1]), 3, PALETTE[3].filled())),
            )?;
            chart.draw_series(std::iter::once(Cross::new(
                (x_star[0], x_star[1]),
                6,
                PALETTE[2].stroke_width(3),
            )))?;
        }
        root.present()?;
    }
    let mut claims = Vec::new();
    let quadrants = |b: &[Vec<f64>]| {
        let mut q = [false; 4];
        for p in b {
            q[(p[0] >= 0.5) as usize * 2 + (p[1] >= 0.5) as usize] = true;
        }
        q.iter().filter(|&&v| v).count()
    };
    let q1 = quadrants(&batches[0]);
    claims.push(Claim {
        claim: "E9: first batch spread over the domain — qualitative".into(),
        reference: "Fig. 8-5".into(),
        ours: format!("first batch touches {q1}/4 quadrants"),
        rule: "≥ 3 quadrants".into(),
        pass: q1 >= 3,
    });
    let med_dist = |b: &[Vec<f64>]| {
        let d: Vec<f64> = b
            .iter()
            .map(|p| ((p[0] - x_star[0]).powi(2) + (p[1] - x_star[1]).powi(2)).sqrt())
            .collect();
        super::util::median(&d)
    };
    let (d1, dl) = (med_dist(&batches[0]), med_dist(&batches[iters - 1]));
    claims.push(Claim {
        claim: "E9: later batches concentrate around the maxima — qualitative".into(),
        reference: "Fig. 8-5".into(),
        ours: format!("median distance to x*: first batch {d1:.3}, last batch {dl:.3}"),
        rule: "last < first".into(),
        pass: dl < d1,
    });
    let mut changed = (0, 0);
    for t in 1..iters {
        if partitions[t].len() > 1 {
            changed.1 += 1;
            let same = partitions[t].len() == partitions[t - 1].len()
                && partitions[t]
                    .iter()
                    .zip(&partitions[t - 1])
                    .all(|(a, b)| a.lo == b.lo && a.hi == b.hi);
            if !same {
                changed.0 += 1;
            }
        }
    }
    claims.push(Claim {
        claim: "E9: a new partition every iteration".into(),
        reference: "Fig. 8-5".into(),
        ours: format!(
            "partition differs from the previous one in {}/{} iterations with > 1 leaf",
            changed.0, changed.1
        ),
        rule: "all differ".into(),
        pass: changed.1 > 0 && changed.0 == changed.1,
    });
    let best = opt.best().map(|b| b.1).unwrap_or(f64::NAN);
    let body = format!(
        "2-D draw (§5.2: z = [0, 1], k = [10, 10], σ = 0.01, 100 support points), f* = {:.4} at \
         ({:.3}, {:.3}); EBO illustration row of §3.10 (S = 20, N_p = 50, ε = 0, B = 20), {iters} \
         iterations. Best observation {best:.4}. Figure: `fig8-5-partitions.png` (leaf boxes, \
         previous observations grey, the iteration's batch red, x* green).\n",
        f.optimum().unwrap_or(f64::NAN),
        x_star[0],
        x_star[1]
    );
    write_report(
        &dir,
        "Chapter 8 — E9: EBO partitions in 2-D",
        args,
        &body,
        &claims,
        t0.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}

/// Posterior mean and latent variance of the 2-point additive GP of the §4 crossover example.
fn crossover_gp(x: [f64; 2]) -> (f64, f64) {
    let k = |a: [f64; 2], b: [f64; 2]| {
        (-2.0 * (a[0] - b[0]).powi(2)).exp() + (-2.0 * (a[1] - b[1]).powi(2)).exp()
    };
    let obs = [[-1.0, 0.0], [2.0, 2.0]];
    let y = [1.0, 1.0];
    let noise = 1e-6;
    let (a, b, d) = (
        k(obs[0], obs[0]) + noise,
        k(obs[0], obs[1]),
        k(obs[1], obs[1]) + noise,
    );
    let det = a * d - b * b;
    let inv = [[d / det, -b / det], [-b / det, a / det]];
    let kx = [k(x, obs[0]), k(x, obs[1])];
    let alpha = [
        inv[0][0] * y[0] + inv[0][1] * y[1],
        inv[1][0] * y[0] + inv[1][1] * y[1],
    ];
    let mu = kx[0] * alpha[0] + kx[1] * alpha[1];
    let q = kx[0] * (inv[0][0] * kx[0] + inv[0][1] * kx[1])
        + kx[1] * (inv[1][0] * kx[0] + inv[1][1] * kx[1]);
    (mu, (k(x, x) - q).max(0.0))
}

/// Whether `x` is a local maximum of `g` on a ring of radius `h` (16 directions).
fn is_local_max(g: &dyn Fn([f64; 2]) -> f64, x: [f64; 2], h: f64) -> bool {
    let v = g(x);
    (0..16).all(|i| {
        let a = i as f64 * std::f64::consts::PI / 8.0;
        g([x[0] + h * a.cos(), x[1] + h * a.sin()]) < v
    })
}

pub fn e10(args: &ReproduceArgs) -> anyhow::Result<Vec<Claim>> {
    let t0 = Instant::now();
    let dir = experiment_dir(args, "ch8", "e10")?;
    let obs = [[-1.0, 0.0], [2.0, 2.0]];
    let swapped = [[-1.0, 2.0], [2.0, 0.0]];
    let mu = |x: [f64; 2]| crossover_gp(x).0;
    let ucb = |x: [f64; 2]| {
        let (m, v) = crossover_gp(x);
        m + 0.1 * v.sqrt()
    };
    let max_gap = swapped
        .iter()
        .map(|&s| (mu(s) - mu(obs[0])).abs())
        .fold(0.0f64, f64::max);
    let mut rows = String::from(
        "| point | μ | σ | local max of μ | local max of μ + 0.1σ |\n|---|---|---|---|---|\n",
    );
    let mut all_max = true;
    for p in obs.iter().chain(&swapped) {
        let (m, v) = crossover_gp(*p);
        let lm = is_local_max(&mu, *p, 0.05);
        let lu = is_local_max(&ucb, *p, 0.05);
        if swapped.contains(p) {
            all_max &= lm && lu;
        }
        rows.push_str(&format!(
            "| ({}, {}) | {m:.6} | {:.4} | {lm} | {lu} |\n",
            p[0],
            p[1],
            v.sqrt()
        ));
    }
    let claims = vec![
        Claim {
            claim: "E10: swapped points get the observed points' posterior mean (crossover, §4)"
                .into(),
            reference: "numerically equal".into(),
            ours: format!("largest |μ(swapped) − μ(observed)| = {max_gap:.2e}"),
            rule: "≤ 1e-6".into(),
            pass: max_gap <= 1e-6,
        },
        Claim {
            claim: "E10: swapped points are local maxima of μ and of μ + 0.1σ".into(),
            reference: "§4".into(),
            ours: format!("both swapped points local maxima of both: {all_max}"),
            rule: "all four checks true (ring of radius 0.05, 16 directions)".into(),
            pass: all_max,
        },
    ];
    let body = format!(
        "Additive kernel exp(−2(x₁−x₁')²) + exp(−2(x₂−x₂')²), observations (−1, 0) and (2, 2) \
         with value 1, noise variance 1e-6.\n\n{rows}\n**Not run:** the variance-starvation \
         figure of §1.5 (RFF BLR vs exact GP at n = 100/1000/5000) is not produced by this \
         reproduction yet.\n"
    );
    write_report(
        &dir,
        "Chapter 8 — E10: crossover connection (§4)",
        args,
        &body,
        &claims,
        t0.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}
