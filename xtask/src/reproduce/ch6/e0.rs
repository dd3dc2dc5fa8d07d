//! E0 — Fig. 6-1: the mean-field CDF `F̂(z) = Π_x Ψ((z − μ(x))/σ(x))` of `y*` (§2.6(a)) for a
//! 1-D GP draw with 50 noisy observations, against the Gumbel fitted by quartiles (§2.6(c)).
//! Check: Kolmogorov distance `max_z |F̂(z) − G(z)| < 0.05` \[A\].

use super::super::{experiment_dir, sub_seed, write_report, Claim, ReproduceArgs};
use super::common::random_points;
use anyhow::Context;
use bo_acquisition::max_value::GumbelOutcome;
use bo_acquisition::prelude::*;
use bo_benchmarks::synthetic::{GpDrawConfig, GpPriorDraw, MaxSearch};
use faer::Mat;
use gp_core::{ExactGp, SeArd, VarianceMode};
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<Claim>> {
    let start = Instant::now();
    let dir = experiment_dir(args, "ch6", "e0")?;
    let smoke = super::is_smoke(args.profile);
    let (signal_var, lengthscale, noise_std, n_obs) = (1.0, 0.1, 0.01, 50);
    let n_cand = if smoke { 2_000 } else { 10_000 };
    let config = GpDrawConfig {
        kernel: SeArd::isotropic(signal_var, lengthscale, 1)?,
        n_features: if smoke { 2_000 } else { 10_000 },
        noise_std,
        search: MaxSearch {
            points_per_dim: 4001,
            n_refine: 10,
        },
    };
    let seed = sub_seed(args.seed, "ch6/e0/draw", 0);
    let f = GpPriorDraw::new(&config, seed)?;
    let xs = random_points(&f.bounds(), n_obs, sub_seed(args.seed, "ch6/e0/x", 0));
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "ch6/e0/noise", 0));
    let ys: Vec<f64> = xs
        .iter()
        .map(|x| f.eval_noisy(x, &mut rng))
        .collect::<Result<_, _>>()?;
    let xm = Mat::from_fn(n_obs, 1, |i, _| xs[i][0]);
    let gp = ExactGp::fit(
        config.kernel.clone(),
        xm.as_ref(),
        &ys,
        noise_std * noise_std,
        Default::default(),
    )?;
    let mut cands = random_points(&f.bounds(), n_cand, sub_seed(args.seed, "ch6/e0/cand", 0));
    cands.extend(xs.iter().cloned());
    let cm = Mat::from_fn(cands.len(), 1, |i, _| cands[i][0]);
    let cdf = MeanFieldCdf::from_model(&gp, VarianceMode::Noisy, cm.as_ref())?;
    let y_max = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let outcome = GumbelSampler::default().fit(&cdf, y_max)?;
    let fit = match outcome {
        GumbelOutcome::Fitted(fit) => fit,
        other => anyhow::bail!("E0: the Gumbel fit did not produce a fit: {other:?}"),
    };
    let gumbel = |z: f64| (-(-(z - fit.a) / fit.b).exp()).exp();
    let z_lo = cdf.quantile(1e-3, 1e-9)?;
    let z_hi = cdf.quantile(1.0 - 1e-3, 1e-9)?;
    let n_grid = 2_000;
    let zs: Vec<f64> = (0..n_grid)
        .map(|i| z_lo + (z_hi - z_lo) * i as f64 / (n_grid - 1) as f64)
        .collect();
    let (mut ks, mut ks_right) = (0.0f64, 0.0f64);
    let mut csv = String::from("z,mean_field_cdf,gumbel_cdf\n");
    for &z in &zs {
        let (a, b) = (cdf.cdf(z), gumbel(z));
        ks = ks.max((a - b).abs());
        if z >= y_max {
            ks_right = ks_right.max((a - b).abs());
        }
        csv.push_str(&format!("{z},{a},{b}\n"));
    }
    std::fs::write(dir.join("curves.csv"), csv)?;
    let f_star = f.optimum().context("GP draw has a maximum")?;
    plot(&dir.join("fig6-1.png"), &zs, &cdf, &gumbel, y_max, f_star)?;
    let summary = format!(
        "quantity,value\nks_full_range,{ks}\nks_z_ge_ymax,{ks_right}\ngumbel_a,{}\ngumbel_b,{}\ny_max,{y_max}\nf_star,{f_star}\nmean_field_median,{}\n",
        fit.a,
        fit.b,
        cdf.quantile(0.5, 1e-9)?
    );
    std::fs::write(dir.join("summary.csv"), summary)?;
    std::fs::write(
        dir.join("runs.jsonl"),
        format!(
            "{}\n",
            serde_json::json!({"seed": seed, "x": xs, "y": ys, "gumbel_a": fit.a, "gumbel_b": fit.b,
                "ks": ks, "ks_right": ks_right, "f_star": f_star, "y_max": y_max})
        ),
    )?;
    let claims = vec![Claim {
        claim: "E0 (Fig. 6-1): the Gumbel fitted by quartiles almost coincides with the mean-field CDF of y*".into(),
        reference: "curves almost coincide (thesis, qualitative)".into(),
        ours: format!(
            "Kolmogorov distance {ks:.4} over F̂ ∈ [0.001, 0.999] ({ks_right:.4} for z ≥ max y)"
        ),
        rule: "< 0.05 [A]".into(),
        pass: ks < 0.05,
    }];
    let body = format!(
        "A 1-D function drawn from a zero-mean SE GP (s² = {signal_var}, ℓ = {lengthscale}, {} \
         random features, seed {seed}), {n_obs} uniform random observations with noise N(0, \
         {noise_std}²), GP with the true hyperparameters. F̂ over {} uniform candidates ∪ the \
         observed inputs (noisy predictive variance, §1.2 [C]). Gumbel by quartiles (thesis \
         location): a = {:.4}, b = {:.4}. max y = {y_max:.4}, true max f* = {f_star:.4}. \
         Figure `fig6-1.png`, data `curves.csv`.",
        config.n_features, n_cand, fit.a, fit.b
    );
    write_report(
        &dir,
        "Chapter 6 — E0: Gumbel fit of the mean-field CDF (Fig. 6-1)",
        args,
        &body,
        &claims,
        start.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}

fn plot(
    path: &std::path::Path,
    zs: &[f64],
    cdf: &MeanFieldCdf,
    gumbel: &dyn Fn(f64) -> f64,
    y_max: f64,
    f_star: f64,
) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (800, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let (lo, hi) = (zs[0].min(y_max), zs[zs.len() - 1].max(f_star));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Fig. 6-1: CDF of y* — mean field vs Gumbel",
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(lo..hi, 0.0..1.0)?;
    chart
        .configure_mesh()
        .x_desc("z")
        .y_desc("Pr[y* < z]")
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            zs.iter().map(|&z| (z, cdf.cdf(z))),
            BLUE.stroke_width(3),
        ))?
        .label("mean-field F̂")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(3)));
    chart
        .draw_series(LineSeries::new(
            zs.iter().map(|&z| (z, gumbel(z))),
            RED.stroke_width(2),
        ))?
        .label("Gumbel fit")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
    for (z, color, label) in [(y_max, BLACK, "max y"), (f_star, GREEN, "true max f*")] {
        chart
            .draw_series(LineSeries::new(
                vec![(z, 0.0), (z, 1.0)],
                color.stroke_width(1),
            ))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    root.present()?;
    Ok(())
}
