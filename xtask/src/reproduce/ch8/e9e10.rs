//! E9 (2-D illustration: a new Mondrian partition every iteration, Fig. 8-5, with the
//! TileCoding TileGP back-end, L = 100) and E10 (the variance-starvation figure of §1.5,
//! Fig. 8-1, and the crossover connection of §4) — spec ch. 8 §6 E9/E10.

use super::util::{JsonlSink, PALETTE};
use super::Prof;
use crate::reproduce::{experiment_dir, sub_seed, write_report, Claim, Profile, ReproduceArgs};
use bo_acquisition::Objective;
use bo_benchmarks::synthetic::{AdditiveDrawConfig, AdditiveGpDraw, GroupRule};
use ebo_ensemble::mondrian::{mondrian_partition, Leaf};
use ebo_ensemble::rng::{stream, Purpose};
use ebo_ensemble::{BatchOptimizer, EboConfig, EboOptimizer, LeafKernel};
use gp_core::{
    ExactGp, FeatureGp, FeatureMap, FitOptions, RandomFourierFeatures, SeArd, Surrogate,
};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use std::time::Instant;

/// E9: 10 iterations of 20 queries with S = 20, N_p = 50 on a 2-D draw with z = [0, 1],
/// k = [10, 10], σ = 0.01, every leaf a TileCoding TileGP with L = 100 layers; the partitions of every iteration are recomputed from the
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
        leaf_kernel: LeafKernel::TileCoding,
        n_layers: 100,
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
    // The claim (spec E9; thesis §8.4.6: later batches "around the global optimum and some
    // other high valued regions", "e.g. around the local optimum (1.0, 0.4)") is about the
    // global AND the secondary maxima, so the rule measures the distance to the nearest of the
    // top E9_MAXIMA local maxima of the known draw (rule fixed before looking at the result);
    // the former x*-only distance is reported beside it.
    let maxima = top_local_maxima_2d(&|x: &[f64]| f.eval(x).unwrap_or(f64::NAN), E9_MAXIMA);
    let med_dist = |b: &[&Vec<f64>], targets: &[Vec<f64>]| {
        let d: Vec<f64> = b
            .iter()
            .map(|p| {
                targets
                    .iter()
                    .map(|m| ((p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2)).sqrt())
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        super::util::median(&d)
    };
    let first: Vec<&Vec<f64>> = batches[0].iter().collect();
    let last: Vec<&Vec<f64>> = batches[iters - 1].iter().collect();
    let later: Vec<&Vec<f64>> = batches[iters / 2..].iter().flatten().collect();
    let tops: Vec<Vec<f64>> = maxima.iter().map(|m| m.0.clone()).collect();
    let (m1, ml) = (med_dist(&first, &tops), med_dist(&later, &tops));
    let star = std::slice::from_ref(&x_star);
    let (d1, dl) = (med_dist(&first, star), med_dist(&last, star));
    claims.push(Claim {
        claim: "E9: later batches concentrate around the global and secondary maxima — \
                qualitative"
            .into(),
        reference: "Fig. 8-5 / 8-6".into(),
        ours: format!(
            "median distance to the nearest of the top {} local maxima: first batch {m1:.3}, \
             batches {}–{iters} pooled {ml:.3} (x* only: first {d1:.3}, last {dl:.3})",
            maxima.len(),
            iters / 2 + 1
        ),
        rule: format!(
            "later half < first batch, distance to the nearest of the top {E9_MAXIMA} local \
             maxima of f (401² grid, 8-neighbour maxima, compass-search refinement)"
        ),
        pass: iters >= 2 && maxima.len() == E9_MAXIMA && ml < m1,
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
    let listed: Vec<String> = maxima
        .iter()
        .map(|(x, v)| format!("({:.3}, {:.3}) f = {v:.4}", x[0], x[1]))
        .collect();
    let body = format!(
        "2-D draw (§5.2: z = [0, 1], k = [10, 10], σ = 0.01, 100 support points), f* = {:.4} at \
         ({:.3}, {:.3}); EBO illustration row of §3.10 (S = 20, N_p = 50, ε = 0, B = 20), {iters} \
         iterations; every leaf model is a TileCoding TileGP with L = 100 layers (§3.3). Best \
         observation {best:.4}. Top {} local maxima of f (the concentration claim's targets): \
         {}. Figure: `fig8-5-partitions.png` (leaf boxes, \
         previous observations grey, the iteration's batch red, x* green).\n",
        f.optimum().unwrap_or(f64::NAN),
        x_star[0],
        x_star[1],
        maxima.len(),
        listed.join("; ")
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

/// How many local maxima of the E9 draw (the global one and the best secondary ones) the
/// concentration claim measures distances to.
const E9_MAXIMA: usize = 3;

/// The `keep` best local maxima of `f` on `[0, 1]²`, best first: every point of a 401 × 401
/// grid that is ≥ all of its (up to 8) grid neighbours, refined by a compass search (the best
/// of the 8 moves of step `h`, clamped to the square, taken while it improves, else `h /= 2`,
/// from the grid step down to 1e-9), then deduplicated (a maximum within 0.01 of a better one
/// is the same one).
fn top_local_maxima_2d(f: &dyn Fn(&[f64]) -> f64, keep: usize) -> Vec<(Vec<f64>, f64)> {
    let n = 401usize;
    let step = 1.0 / (n - 1) as f64;
    let vals: Vec<f64> = (0..n * n)
        .map(|i| f(&[(i / n) as f64 * step, (i % n) as f64 * step]))
        .collect();
    let moves = [
        (-1i64, -1i64),
        (-1, 0),
        (-1, 1),
        (0, -1),
        (0, 1),
        (1, -1),
        (1, 0),
        (1, 1),
    ];
    let mut found: Vec<(Vec<f64>, f64)> = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let v = vals[i * n + j];
            let is_max = v.is_finite()
                && moves.iter().all(|&(di, dj)| {
                    let (a, b) = (i as i64 + di, j as i64 + dj);
                    a < 0
                        || b < 0
                        || a >= n as i64
                        || b >= n as i64
                        || vals[a as usize * n + b as usize] <= v
                });
            if !is_max {
                continue;
            }
            let (mut x, mut fx) = (vec![i as f64 * step, j as f64 * step], v);
            let mut h = step;
            while h > 1e-9 {
                let best = moves
                    .iter()
                    .map(|&(di, dj)| {
                        let y = vec![
                            (x[0] + di as f64 * h).clamp(0.0, 1.0),
                            (x[1] + dj as f64 * h).clamp(0.0, 1.0),
                        ];
                        let fy = f(&y);
                        (y, fy)
                    })
                    .fold(None::<(Vec<f64>, f64)>, |acc, c| match acc {
                        Some(a) if a.1 >= c.1 => Some(a),
                        _ => Some(c),
                    });
                match best {
                    Some((y, fy)) if fy > fx => (x, fx) = (y, fy),
                    _ => h /= 2.0,
                }
            }
            found.push((x, fx));
        }
    }
    found.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut out: Vec<(Vec<f64>, f64)> = Vec::new();
    for (x, v) in found {
        let near = out
            .iter()
            .any(|(y, _)| ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2)).sqrt() < 0.01);
        if !near {
            out.push((x, v));
            if out.len() == keep {
                break;
            }
        }
    }
    out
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

/// Observation range of the §1.5 figure (thesis: f on [−10, 0.5]).
const VS_DATA: (f64, f64) = (-10.0, 0.5);
/// Plotted range: the data range plus an interval without data on the right.
const VS_PLOT: (f64, f64) = (-10.0, 3.0);
/// "Away from the data": at least 1 length scale beyond the last observation.
const VS_AWAY: (f64, f64) = (1.5, 3.0);

/// One posterior of the §1.5 figure on the plotting grid: mean and latent sd.
struct VsPanel {
    title: String,
    obs: Vec<(f64, f64)>,
    mean: Vec<f64>,
    sd: Vec<f64>,
}

/// Fraction of the grid points inside the data range where `f` lies in `μ ± 2 sd`.
fn band_coverage(grid: &[f64], f: &[f64], mean: &[f64], sd: &[f64]) -> f64 {
    let inside: Vec<bool> = (0..grid.len())
        .filter(|&i| grid[i] >= VS_DATA.0 && grid[i] <= VS_DATA.1)
        .map(|i| (f[i] - mean[i]).abs() <= 2.0 * sd[i])
        .collect();
    inside.iter().filter(|&&b| b).count() as f64 / inside.len().max(1) as f64
}

/// Mean latent sd over the grid points inside `VS_AWAY`.
fn away_sd(grid: &[f64], sd: &[f64]) -> f64 {
    let v: Vec<f64> = grid
        .iter()
        .zip(sd)
        .filter(|(x, _)| (VS_AWAY.0..=VS_AWAY.1).contains(*x))
        .map(|(_, s)| *s)
        .collect();
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// §1.5 (Fig. 8-1): BLR on 1000 random Fourier features of a 1-D SE kernel (ℓ = 0.3, unit
/// variance) at n = 100, 1000, 5000 (smoke: 3000) noisy samples of one GP draw on [−10, 0.5],
/// and the exact GP at the largest n. The draw `f` is itself an RFF sample with 20 000 features (independent
/// stream), a close stand-in for an exact GP draw.
fn variance_starvation(
    args: &ReproduceArgs,
    dir: &std::path::Path,
) -> anyhow::Result<(Vec<Claim>, String)> {
    let (ell, noise_sd, n_feat) = (0.3, 0.1, 1000);
    // The thesis' largest n is 5000; the smoke profile (CI) stops at 3000, still 3× the
    // number of features.
    let n_max = if args.profile == Profile::Smoke {
        3000
    } else {
        5000
    };
    let sizes = [100usize, 1000, n_max];
    let mut frng = rand_chacha::ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "e10-vs-f", 0));
    let truth = RandomFourierFeatures::se_ard(1.0, &[ell], 20_000, &mut frng)?;
    let w: Vec<f64> = (0..truth.n_features())
        .map(|_| StandardNormal.sample(&mut frng))
        .collect();
    let mut phi = vec![0.0; truth.n_features()];
    let mut f = |x: f64| {
        truth.features(&[x], &mut phi);
        phi.iter().zip(&w).map(|(a, b)| a * b).sum::<f64>()
    };
    let grid: Vec<f64> = (0..=600)
        .map(|i| VS_PLOT.0 + (VS_PLOT.1 - VS_PLOT.0) * i as f64 / 600.0)
        .collect();
    let f_grid: Vec<f64> = grid.iter().map(|&x| f(x)).collect();
    let gmat = faer::Mat::from_fn(grid.len(), 1, |i, _| grid[i]);
    let mut orng = rand_chacha::ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "e10-vs-obs", 0));
    let all: Vec<(f64, f64)> = (0..n_max)
        .map(|_| {
            let x = VS_DATA.0 + (VS_DATA.1 - VS_DATA.0) * orng.random::<f64>();
            let e: f64 = StandardNormal.sample(&mut orng);
            (x, f(x) + noise_sd * e)
        })
        .collect();
    let mut frng2 = rand_chacha::ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "e10-vs-rff", 0));
    let rff = RandomFourierFeatures::se_ard(1.0, &[ell], n_feat, &mut frng2)?;
    let mut panels = Vec::new();
    for n in sizes {
        let obs = &all[..n];
        let x = faer::Mat::from_fn(n, 1, |i, _| obs[i].0);
        let y: Vec<f64> = obs.iter().map(|o| o.1).collect();
        let gp = FeatureGp::fit(&rff, x.as_ref(), &y, noise_sd * noise_sd)?;
        let (m, v) = gp.predict_many(gmat.as_ref())?;
        panels.push(VsPanel {
            title: format!("{n_feat} RFF, n = {n}"),
            obs: obs.to_vec(),
            mean: m,
            sd: v.iter().map(|v| v.max(0.0).sqrt()).collect(),
        });
    }
    {
        let n = n_max;
        let x = faer::Mat::from_fn(n, 1, |i, _| all[i].0);
        let y: Vec<f64> = all.iter().map(|o| o.1).collect();
        let gp = ExactGp::fit(
            SeArd::new(1.0, vec![ell])?,
            x.as_ref(),
            &y,
            noise_sd * noise_sd,
            FitOptions::default(),
        )?;
        let (m, v) = gp.predict_many(gmat.as_ref())?;
        panels.push(VsPanel {
            title: format!("exact GP, n = {n}"),
            obs: all.clone(),
            mean: m,
            sd: v.iter().map(|v| v.max(0.0).sqrt()).collect(),
        });
    }
    let path = dir.join("fig8-1-variance-starvation.png");
    {
        let root = BitMapBackend::new(&path, (1200, 800)).into_drawing_area();
        root.fill(&WHITE)?;
        let areas = root.split_evenly((2, 2));
        let (lo, hi) = f_grid
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, &v| {
                (a.0.min(v), a.1.max(v))
            });
        let (ylo, yhi) = (lo - 2.5, hi + 2.5);
        for (p, area) in panels.iter().zip(&areas) {
            let mut chart = ChartBuilder::on(area)
                .caption(&p.title, ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(28)
                .y_label_area_size(36)
                .build_cartesian_2d(VS_PLOT.0..VS_PLOT.1, ylo..yhi)?;
            chart.configure_mesh().disable_mesh().draw()?;
            let band: Vec<(f64, f64)> = grid
                .iter()
                .zip(p.mean.iter().zip(&p.sd))
                .map(|(&x, (&m, &s))| (x, (m + 2.0 * s).min(yhi)))
                .chain(
                    grid.iter()
                        .zip(p.mean.iter().zip(&p.sd))
                        .rev()
                        .map(|(&x, (&m, &s))| (x, (m - 2.0 * s).max(ylo))),
                )
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(
                band,
                PALETTE[0].mix(0.25).filled(),
            )))?;
            let stride = (p.obs.len() / 400).max(1);
            chart.draw_series(
                p.obs
                    .iter()
                    .step_by(stride)
                    .map(|&(x, y)| Circle::new((x, y), 2, PALETTE[3].mix(0.6).filled())),
            )?;
            chart.draw_series(LineSeries::new(
                grid.iter().copied().zip(f_grid.iter().copied()),
                PALETTE[3].stroke_width(2),
            ))?;
            chart.draw_series(LineSeries::new(
                grid.iter().copied().zip(p.mean.iter().copied()),
                PALETTE[0].stroke_width(2),
            ))?;
        }
        root.present()?;
    }
    let aways: Vec<f64> = panels.iter().map(|p| away_sd(&grid, &p.sd)).collect();
    let (r100, r1000, r5000, exact) = (aways[0], aways[1], aways[2], aways[3]);
    let nm = n_max;
    let covs: Vec<f64> = panels
        .iter()
        .map(|p| band_coverage(&grid, &f_grid, &p.mean, &p.sd))
        .collect();
    let (c100, c1000, c5000, cex) = (covs[0], covs[1], covs[2], covs[3]);
    let claims = vec![
        Claim {
            claim: format!(
                "E10 §1.5: with {nm} observations and 1000 RFF the bands are far too narrow \
                 for the error of the mean (variance starved); the exact GP's are not"
            ),
            reference: "Fig. 8-1 (c) vs (d), qualitative".into(),
            ours: format!(
                "fraction of x ∈ [{}, {}] with f inside μ ± 2σ: RFF {c5000:.3}, exact {cex:.3}",
                VS_DATA.0, VS_DATA.1
            ),
            rule: "RFF < 0.6 and exact ≥ 0.85".into(),
            pass: c5000 < 0.6 && cex >= 0.85,
        },
        Claim {
            claim: format!("E10 §1.5: RFF bands reasonable at n = 100, degrading at 1000 and {nm}"),
            reference: "Fig. 8-1 (a)–(c), qualitative".into(),
            ours: format!(
                "coverage of f by μ ± 2σ on the data range: n = 100: {c100:.3}, 1000: \
                 {c1000:.3}, {nm}: {c5000:.3}"
            ),
            rule: "n = 100 ≥ 0.85, then decreasing in n".into(),
            pass: c100 >= 0.85 && c100 > c1000 && c1000 > c5000,
        },
        Claim {
            claim: format!(
                "E10 §1.5: with {nm} observations and 1000 RFF the BLR bands are almost \
                 zero-width also away from the data, while the exact GP keeps proper bands"
            ),
            reference: "spec §1.5 reading of Fig. 8-1".into(),
            ours: format!(
                "mean latent sd on x ∈ [{}, {}] (no data): RFF {r5000:.4}, exact {exact:.4} \
                 (ratio {:.3})",
                VS_AWAY.0,
                VS_AWAY.1,
                r5000 / exact
            ),
            rule: "RFF sd < 0.2 × exact sd".into(),
            pass: r5000 < 0.2 * exact,
        },
        Claim {
            claim: "E10 §1.5: RFF bands away from the data shrink as n grows past the number \
                    of features"
                .into(),
            reference: "spec §1.5 reading of Fig. 8-1".into(),
            ours: format!(
                "mean latent sd on x ∈ [{}, {}]: n = 100: {r100:.4}, 1000: {r1000:.4}, {nm}: \
                 {r5000:.4}",
                VS_AWAY.0, VS_AWAY.1
            ),
            rule: "strictly decreasing in n".into(),
            pass: r100 > r1000 && r1000 > r5000,
        },
    ];
    let body =
        format!(
        "### Variance starvation (§1.5, Fig. 8-1)\n\nf: one draw of a 1-D SE GP (ℓ = 0.3, unit \
         variance; [I], the thesis states neither) represented by 20 000 random Fourier \
         features; n uniform samples on [{}, {}] with noise sd {noise_sd}; BLR (gp-core \
         `FeatureGp`) on {n_feat} independent RFF of the same kernel at n = 100 / 1000 / {nm} \
         (the thesis: 5000; smoke stops at 3000), and the exact GP (gp-core `ExactGp`) at n = \
         {nm}. Plotted on [{}, {}]: the right end \
         has no data. Figure: `fig8-1-variance-starvation.png` (f red, mean blue, ±2 latent sd \
         band, every k-th observation as dots).\n\n| model | coverage of f by μ ± 2σ on [{}, {}] \
         | mean latent sd on [{}, {}] (no data) |\n|---|---|---|\n| RFF, n = 100 | {c100:.3} | \
         {r100:.4} |\n| RFF, n = 1000 | {c1000:.3} | {r1000:.4} |\n| RFF, n = {nm} | \
         {c5000:.3} | {r5000:.4} |\n| exact GP, n = {nm} | {cex:.3} | {exact:.4} |\n\nIn 1-D \
         the starvation shows as bands far narrower than the error of the mean inside the data \
         range (the exact GP's are calibrated). Away from the data the RFF bands stay wide: \
         1000 features on {:.0} length scales of data are not all pinned down by it, so the \
         spec's \"almost zero-width also away from data\" is not reproduced here.\n\n",
        VS_DATA.0, VS_DATA.1, VS_PLOT.0, VS_PLOT.1, VS_DATA.0, VS_DATA.1, VS_AWAY.0, VS_AWAY.1,
        (VS_DATA.1 - VS_DATA.0) / ell
    );
    Ok((claims, body))
}

/// E10: the variance-starvation figure of §1.5 and the crossover connection of §4.
pub fn e10(args: &ReproduceArgs) -> anyhow::Result<Vec<Claim>> {
    let t0 = Instant::now();
    let dir = experiment_dir(args, "ch8", "e10")?;
    let (vs_claims, vs_body) = variance_starvation(args, &dir)?;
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
    let mut claims = vs_claims;
    claims.extend([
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
    ]);
    let body = format!(
        "{vs_body}### Crossover connection (§4)\n\nAdditive kernel exp(−2(x₁−x₁')²) + \
         exp(−2(x₂−x₂')²), observations (−1, 0) and (2, 2) with value 1, noise variance \
         1e-6.\n\n{rows}\n"
    );
    write_report(
        &dir,
        "Chapter 8 — E10: variance starvation (§1.5) and crossover connection (§4)",
        args,
        &body,
        &claims,
        t0.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}

#[cfg(test)]
mod tests {
    use super::top_local_maxima_2d;

    #[test]
    fn top_local_maxima_of_a_known_additive_function() {
        // g(t) = e^{−50(t−0.3)²} + 0.6 e^{−50(t−0.8)²}: local maxima of g(x₀) + g(x₁) at
        // (0.3, 0.3) (value ≈ 2), (0.3, 0.8) and (0.8, 0.3) (≈ 1.6), (0.8, 0.8) (≈ 1.2); the
        // cross terms shift the peaks by < 1e-4.
        let g =
            |t: f64| (-50.0 * (t - 0.3).powi(2)).exp() + 0.6 * (-50.0 * (t - 0.8).powi(2)).exp();
        let m = top_local_maxima_2d(&|x: &[f64]| g(x[0]) + g(x[1]), 4);
        assert_eq!(m.len(), 4);
        let close = |x: &[f64], a: f64, b: f64| (x[0] - a).abs() < 1e-3 && (x[1] - b).abs() < 1e-3;
        assert!(
            close(&m[0].0, 0.3, 0.3) && (m[0].1 - 2.0).abs() < 1e-3,
            "{m:?}"
        );
        assert!(m[1..3].iter().any(|p| close(&p.0, 0.3, 0.8)), "{m:?}");
        assert!(m[1..3].iter().any(|p| close(&p.0, 0.8, 0.3)), "{m:?}");
        assert!(
            close(&m[3].0, 0.8, 0.8) && (m[3].1 - 1.2).abs() < 1e-3,
            "{m:?}"
        );
        // A kink off the grid (Laplace-like draws peak at support points) and a maximum on the
        // boundary: −|x₀ − 0.3712| − |x₁ − 1|.
        let m = top_local_maxima_2d(&|x: &[f64]| -(x[0] - 0.3712).abs() - (x[1] - 1.0).abs(), 3);
        assert_eq!(m.len(), 1, "{m:?}");
        assert!(
            (m[0].0[0] - 0.3712).abs() < 1e-6 && m[0].0[1] == 1.0,
            "{m:?}"
        );
    }
}
