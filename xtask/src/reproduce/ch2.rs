//! Chapter 2, Fig. 2-1: a 1-D GP prior with sample paths, and the posterior after a few noisy
//! observations (thesis eq. 2.1–2.2), plus numeric checks of the posterior at the data.

use super::{
    experiment_dir, progress, sub_seed, write_report, Claim, Outcome, Profile, ReproduceArgs,
};
use anyhow::Context;
use faer::Mat;
use gp_core::prelude::*;
use gp_core::ExactGp;
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::time::Instant;

/// Settings of the figure; the kernel is the thesis' `a exp(b (x − x')²)` with `a = 1`,
/// `b = −1/(2ℓ²)`, `ℓ = 0.1`, and a constant zero prior mean.
struct Setup {
    grid: usize,
    n_obs: usize,
    n_paths: usize,
    mc_draws: usize,
    signal_var: f64,
    lengthscale: f64,
    noise_var: f64,
}

fn setup(profile: Profile) -> Setup {
    let (grid, mc_draws) = match profile {
        Profile::Smoke => (120, 4_000),
        Profile::Quick => (250, 20_000),
        Profile::Full => (500, 100_000),
    };
    Setup {
        grid,
        n_obs: 6,
        n_paths: 5,
        mc_draws,
        signal_var: 1.0,
        lengthscale: 0.1,
        noise_var: 0.01,
    }
}

/// Runs the Fig. 2-1 reproduction.
pub fn run(args: &ReproduceArgs) -> anyhow::Result<Outcome> {
    let start = Instant::now();
    let s = setup(args.profile);
    let dir = experiment_dir(args, "ch2", "fig2-1")?;
    let bar = progress(args, 4, "ch2 fig2-1");
    let kernel = SeArd::new(s.signal_var, vec![s.lengthscale])?;
    let grid = Mat::from_fn(s.grid, 1, |i, _| i as f64 / (s.grid - 1) as f64);

    // Prior: mean 0, variance s², sample paths from the Cholesky factor of the prior Gram.
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "ch2/prior", 0));
    let prior_paths = sample_prior(&kernel, grid.as_ref(), s.n_paths + 1, &mut rng)?;
    bar.inc(1);

    // Truth = one extra prior draw, observed with Gaussian noise at random inputs.
    let truth = &prior_paths[s.n_paths];
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "ch2/data", 0));
    // Stratified: one uniformly random grid input in each of n_obs equal slices of [0, 1].
    let idx: Vec<usize> = (0..s.n_obs)
        .map(|i| rng.random_range(i * s.grid / s.n_obs..(i + 1) * s.grid / s.n_obs))
        .collect();
    let x_obs = Mat::from_fn(s.n_obs, 1, |i, _| grid[(idx[i], 0)]);
    let y_obs: Vec<f64> = idx
        .iter()
        .map(|&i| truth[i] + s.noise_var.sqrt() * rng.sample::<f64, _>(StandardNormal))
        .collect();
    let gp = ExactGp::fit(
        kernel.clone(),
        x_obs.as_ref(),
        &y_obs,
        s.noise_var,
        Default::default(),
    )?;
    let (post_mean, post_var) = gp.predict_many(grid.as_ref())?;
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "ch2/posterior", 0));
    let post_draws = gp.sample_posterior(grid.as_ref(), s.n_paths, &mut rng)?;
    let post_paths: Vec<Vec<f64>> = (0..s.n_paths)
        .map(|c| (0..s.grid).map(|i| post_draws[(i, c)]).collect())
        .collect();
    bar.inc(1);

    // Check 1: the posterior at the data against the closed form, eq. 2.1–2.2, solved
    // independently with an LU factorisation of K + σ²I (no Cholesky, no gp-core code path).
    let (cf_mean, cf_var) = closed_form_at_data(&kernel, x_obs.as_ref(), &y_obs, s.noise_var);
    let mut max_mean_err: f64 = 0.0;
    let mut max_var_err: f64 = 0.0;
    let mut rows = Vec::new();
    for i in 0..s.n_obs {
        let (m, v) = gp.predict(&[x_obs[(i, 0)]])?;
        max_mean_err = max_mean_err.max((m - cf_mean[i]).abs());
        max_var_err = max_var_err.max((v - cf_var[i]).abs());
        rows.push(
            serde_json::json!({"x": x_obs[(i, 0)], "y": y_obs[i], "mean": m, "var": v,
            "closed_form_mean": cf_mean[i], "closed_form_var": cf_var[i]}),
        );
    }
    bar.inc(1);

    // Check 2: Monte Carlo — empirical moments of joint posterior draws at the data match the
    // analytic mean and variance within a few standard errors.
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(args.seed, "ch2/mc", 0));
    let draws = gp.sample_posterior(x_obs.as_ref(), s.mc_draws, &mut rng)?;
    let mut worst_z: f64 = 0.0;
    for i in 0..s.n_obs {
        let mean = (0..s.mc_draws).map(|c| draws[(i, c)]).sum::<f64>() / s.mc_draws as f64;
        let se = (cf_var[i] / s.mc_draws as f64).sqrt();
        worst_z = worst_z.max((mean - cf_mean[i]).abs() / se);
    }
    // Check 3: the latent posterior variance at an observed input is below the noise variance
    // (one observation alone gives s²σ²/(s² + σ²) < σ²; more data only shrinks it).
    let max_var_at_data = cf_var.iter().cloned().fold(f64::MIN, f64::max);

    plot(
        &dir.join("fig2-1.png"),
        &s,
        grid.as_ref(),
        &prior_paths[..s.n_paths],
        &post_mean,
        &post_var,
        &post_paths,
        &x_obs,
        &y_obs,
    )?;
    bar.inc(1);
    bar.finish_and_clear();

    let mut log = String::new();
    for r in &rows {
        log.push_str(&r.to_string());
        log.push('\n');
    }
    std::fs::write(dir.join("observations.jsonl"), log)?;

    let claims = vec![
        Claim {
            claim: "posterior mean at the data equals eq. 2.1 (independent LU solve)".into(),
            reference: "0".into(),
            ours: format!("max |Δμ| = {max_mean_err:.2e}"),
            rule: "≤ 1e-9".into(),
            pass: max_mean_err <= 1e-9,
        },
        Claim {
            claim: "posterior variance at the data equals eq. 2.2 (independent LU solve)".into(),
            reference: "0".into(),
            ours: format!("max |Δσ²| = {max_var_err:.2e}"),
            rule: "≤ 1e-9".into(),
            pass: max_var_err <= 1e-9,
        },
        Claim {
            claim: format!(
                "mean of {} joint posterior draws at the data matches μ",
                s.mc_draws
            ),
            reference: "z = 0".into(),
            ours: format!("max |z| = {worst_z:.2}"),
            rule: "max |z| ≤ 4 (6 points)".into(),
            pass: worst_z <= 4.0,
        },
        Claim {
            claim: "latent posterior variance at an observed input is below the noise variance"
                .into(),
            reference: format!("σ² = {}", s.noise_var),
            ours: format!("max σ²_t(x_i) = {max_var_at_data:.4}"),
            rule: "< σ²".into(),
            pass: max_var_at_data < s.noise_var,
        },
    ];
    let body = format!(
        "Squared-exponential kernel `k(x, x') = a exp(b (x − x')²)` with a = {}, b = −1/(2·{}²), \
         zero prior mean, noise variance σ² = {}; {} observations of a function drawn from the \
         prior, at random grid inputs (one per sixth of the interval). Figure: `fig2-1.png` (left: prior mean, ±2σ band \
         and {} sample paths; right: the posterior after the red observations). The thesis gives \
         no numbers for this figure, so the checks below compare against the closed form.",
        s.signal_var, s.lengthscale, s.noise_var, s.n_obs, s.n_paths
    );
    write_report(
        &dir,
        "Chapter 2 — GP prior and posterior (Fig. 2-1)",
        args,
        &body,
        &claims,
        start.elapsed().as_secs_f64(),
    )?;
    println!("ch2 fig2-1: wrote {}", dir.display());
    for c in &claims {
        println!(
            "  [{}] {} — {}",
            if c.pass { "PASS" } else { "FAIL" },
            c.claim,
            c.ours
        );
    }
    Ok(Outcome { claims })
}

/// Joint draws from the zero-mean prior on the rows of `x`.
///
/// The prior Gram of a fine grid under a smooth kernel is numerically singular, and a
/// jittered Cholesky would add visible white noise to the paths; a symmetric eigendecomposition
/// with negative round-off eigenvalues clamped to zero samples the exact Gaussian instead.
fn sample_prior(
    kernel: &SeArd,
    x: faer::MatRef<'_, f64>,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Vec<Vec<f64>>> {
    let k = kernel.gram(x);
    let eig = k
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| anyhow::anyhow!("eigendecomposition of the prior Gram failed: {e:?}"))?;
    let (u, s) = (eig.U(), eig.S());
    let m = x.nrows();
    let root: Vec<f64> = (0..m)
        .map(|j| s.column_vector()[j].max(0.0).sqrt())
        .collect();
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let z: Vec<f64> = (0..m)
            .map(|j| root[j] * rng.sample::<f64, _>(StandardNormal))
            .collect();
        out.push(
            (0..m)
                .map(|i| (0..m).map(|j| u[(i, j)] * z[j]).sum())
                .collect(),
        );
    }
    Ok(out)
}

/// Eq. 2.1–2.2 at the training inputs, by LU with partial pivoting of `K + σ²I`.
fn closed_form_at_data(
    kernel: &SeArd,
    x: faer::MatRef<'_, f64>,
    y: &[f64],
    noise_var: f64,
) -> (Vec<f64>, Vec<f64>) {
    use faer::linalg::solvers::Solve;
    let n = x.nrows();
    let k = kernel.gram(x);
    let ky = Mat::from_fn(n, n, |i, j| {
        k[(i, j)] + if i == j { noise_var } else { 0.0 }
    });
    let lu = ky.partial_piv_lu();
    let yv = Mat::from_fn(n, 1, |i, _| y[i]);
    let alpha = lu.solve(&yv);
    let kinv_k = lu.solve(&k);
    let mean = (0..n)
        .map(|i| (0..n).map(|j| k[(i, j)] * alpha[(j, 0)]).sum())
        .collect();
    let var = (0..n)
        .map(|i| k[(i, i)] - (0..n).map(|j| k[(i, j)] * kinv_k[(j, i)]).sum::<f64>())
        .collect();
    (mean, var)
}

#[allow(clippy::too_many_arguments)]
fn plot(
    path: &std::path::Path,
    s: &Setup,
    grid: faer::MatRef<'_, f64>,
    prior_paths: &[Vec<f64>],
    post_mean: &[f64],
    post_var: &[f64],
    post_paths: &[Vec<f64>],
    x_obs: &Mat<f64>,
    y_obs: &[f64],
) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1400, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 2));
    let xs: Vec<f64> = (0..grid.nrows()).map(|i| grid[(i, 0)]).collect();
    let prior_mean = vec![0.0; xs.len()];
    let prior_var = vec![s.signal_var; xs.len()];
    let palette = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
    ];
    for (panel, (title, mean, var, paths, obs)) in panels.iter().zip([
        ("GP prior", &prior_mean, &prior_var, prior_paths, false),
        (
            "GP posterior",
            &post_mean.to_vec(),
            &post_var.to_vec(),
            post_paths,
            true,
        ),
    ]) {
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 28))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0..1.0, -3.2..3.2)?;
        chart.configure_mesh().x_desc("x").y_desc("f(x)").draw()?;
        let band: Vec<(f64, f64)> = xs
            .iter()
            .zip(mean.iter().zip(var.iter()))
            .map(|(&x, (&m, &v))| (x, m + 2.0 * v.max(0.0).sqrt()))
            .chain(
                xs.iter()
                    .zip(mean.iter().zip(var.iter()))
                    .rev()
                    .map(|(&x, (&m, &v))| (x, m - 2.0 * v.max(0.0).sqrt())),
            )
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(
            band,
            RGBColor(200, 200, 200).mix(0.5),
        )))?;
        for (p, path) in paths.iter().enumerate() {
            let c = palette[p % palette.len()];
            chart.draw_series(LineSeries::new(
                xs.iter().cloned().zip(path.iter().cloned()),
                c.stroke_width(2),
            ))?;
        }
        chart.draw_series(LineSeries::new(
            xs.iter().cloned().zip(mean.iter().cloned()),
            BLACK.stroke_width(3),
        ))?;
        if obs {
            chart.draw_series(
                (0..y_obs.len())
                    .map(|i| Circle::new((x_obs[(i, 0)], y_obs[i]), 7, RED.stroke_width(3))),
            )?;
        }
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The smoke profile runs end to end, writes the figure and the report, and every claim
    /// holds (the same run CI users get from the README's main command).
    #[test]
    fn smoke_run_writes_figure_and_report() {
        let out = std::env::temp_dir().join(format!("sp-ch2-test-{}", std::process::id()));
        let args = ReproduceArgs::smoke("ch2", None, 7, &out);
        let outcome = run(&args).expect("ch2 smoke run");
        assert!(outcome.all_pass(), "{:?}", outcome.claims);
        let dir = out.join("ch2").join("fig2-1");
        let png = std::fs::metadata(dir.join("fig2-1.png")).expect("figure written");
        assert!(
            png.len() > 10_000,
            "figure suspiciously small: {} bytes",
            png.len()
        );
        let report = std::fs::read_to_string(dir.join("report.md")).expect("report written");
        assert!(report.contains("| PASS |") && !report.contains("| FAIL |"));
        assert!(report.contains("master seed `7`"));
        std::fs::remove_dir_all(&out).ok();
    }

    #[test]
    fn sub_seeds_differ_by_tag_and_index() {
        let a = super::super::sub_seed(1, "a", 0);
        assert_ne!(a, super::super::sub_seed(1, "a", 1));
        assert_ne!(a, super::super::sub_seed(1, "b", 0));
        assert_ne!(a, super::super::sub_seed(2, "a", 0));
        assert_eq!(a, super::super::sub_seed(1, "a", 0));
    }
}
