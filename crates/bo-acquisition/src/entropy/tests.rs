//! PES and ES checked against Monte Carlo: the two EP moment matches of PES against weighted
//! and rejection sampling, the gradient conditioning against its defining property, ES against
//! a brute-force refit-and-resample estimate of the expected entropy drop.

use super::*;
use crate::acquisition::Acquisition;
use crate::max_value::SampleContext;
use faer::Mat;
use gp_core::stats::norm_cdf;
use gp_core::{ExactGp, FitOptions, SeArd, Surrogate, VarianceMode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

fn gp_1d(xs: &[f64], ys: &[f64], ell: f64, noise: f64) -> ExactGp<SeArd> {
    let x = Mat::from_fn(xs.len(), 1, |i, _| xs[i]);
    ExactGp::fit(
        SeArd::new(1.0, vec![ell]).unwrap(),
        x.as_ref(),
        ys,
        noise,
        FitOptions::default(),
    )
    .unwrap()
}

/// Symmetric design on [0, 1]: high values left of the gap (0.3, 0.7), low values right of it.
fn gap_gp() -> ExactGp<SeArd> {
    gp_1d(
        &[0.1, 0.2, 0.3, 0.7, 0.8, 0.9],
        &[0.0, 0.5, 1.0, -2.0, -2.5, -3.0],
        0.1,
        1e-4,
    )
}

#[test]
fn soft_exceed_matches_weighted_monte_carlo() {
    let (m, v, eta, noise) = (0.3, 0.5, 0.8, 0.04);
    let (em, ev) = soft_exceed(m, v, eta, noise);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut w, mut w1, mut w2) = (0.0, 0.0, 0.0);
    for _ in 0..400_000 {
        let f = m + v.sqrt() * normal(&mut rng);
        let wt = norm_cdf((f - eta) / noise.sqrt());
        w += wt;
        w1 += wt * f;
        w2 += wt * f * f;
    }
    let mc_m = w1 / w;
    let mc_v = w2 / w - mc_m * mc_m;
    assert!((em - mc_m).abs() < 5e-3, "mean {em} vs MC {mc_m}");
    assert!((ev - mc_v).abs() < 5e-3, "var {ev} vs MC {mc_v}");
    assert!(em > m && ev < v);
}

#[test]
fn truncation_below_x_star_matches_rejection_sampling() {
    let (m, v, ms, vs, c) = (0.2, 1.0, 0.5, 0.6, 0.3);
    let tv = truncated_below_star_var(m, v, ms, vs, c);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    // (f, f*) by a Cholesky of [[v, c], [c, vs]].
    let l11 = v.sqrt();
    let l21 = c / l11;
    let l22 = (vs - l21 * l21).sqrt();
    let (mut n, mut s1, mut s2) = (0.0, 0.0, 0.0);
    for _ in 0..400_000 {
        let (z1, z2) = (normal(&mut rng), normal(&mut rng));
        let f = m + l11 * z1;
        let fs = ms + l21 * z1 + l22 * z2;
        if f < fs {
            n += 1.0;
            s1 += f;
            s2 += f * f;
        }
    }
    let mc = s2 / n - (s1 / n).powi(2);
    assert!((tv - mc).abs() < 0.01 * mc, "formula {tv} vs MC {mc}");
    assert!(tv < v);
}

#[test]
fn gradient_conditioning_flattens_the_mean_at_x_star() {
    let gp = gp_1d(&[0.1, 0.25, 0.6, 0.8], &[0.2, 0.9, -0.4, 0.3], 0.15, 1e-4);
    let x_star = 0.37;
    let pes = Pes::new(&[&gp], vec![vec![vec![x_star]]], 0.9, &PesConfig::default()).unwrap();
    let h = 1e-5;
    let mean = |x: f64| pes.gradient_conditioned(0, 0, &[x]).unwrap().0;
    let cond_slope = (mean(x_star + h) - mean(x_star - h)) / (2.0 * h);
    let free_slope =
        (gp.predict(&[x_star + h]).unwrap().0 - gp.predict(&[x_star - h]).unwrap().0) / (2.0 * h);
    assert!(free_slope.abs() > 0.5, "unconditioned slope {free_slope}");
    assert!(cond_slope.abs() < 1e-4, "conditioned slope {cond_slope}");
    // Conditioning only removes variance.
    for x in [0.0, 0.2, 0.37, 0.5, 0.95] {
        let v = pes.gradient_conditioned(0, 0, &[x]).unwrap().1;
        let v_free = gp.predict(&[x]).unwrap().1;
        assert!(v <= v_free + 1e-12, "x {x}: {v} > {v_free}");
        assert!(pes.constrained_var(0, 0, &[x]).unwrap() <= v + 1e-12);
    }
}

#[test]
fn pes_is_nonnegative_and_prefers_the_promising_side() {
    let gp = gap_gp();
    let cfg = PesConfig {
        sampler: crate::max_value::RffMaxSampler {
            n_features: 500,
            optimizer: crate::optimize::AcqOptimizerConfig {
                n_random: 300,
                ..Default::default()
            },
            ..Default::default()
        },
        ..Default::default()
    };
    let x_obs = Mat::from_fn(gp.n(), 1, |i, _| gp.x()[(i, 0)]);
    let cands = Mat::zeros(0, 1);
    let ctx = SampleContext {
        candidates: cands.as_ref(),
        y_max: 1.0,
        x_obs: x_obs.as_ref(),
        bounds: &[(0.0, 1.0)],
        mode: VarianceMode::Noisy,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let stars = Pes::sample_x_stars(&gp, &ctx, 20, &cfg, &mut rng).unwrap();
    // The argmax samples fall left of the middle (the high side).
    let left = stars.iter().filter(|s| s[0] < 0.5).count();
    assert!(left >= 18, "{stars:?}");
    let pes = Pes::new(&[&gp], vec![stars], 1.0, &cfg).unwrap();
    let grid = Mat::from_fn(201, 1, |i, _| i as f64 / 200.0);
    let v = pes.values_many(grid.as_ref()).unwrap();
    assert!(v.iter().all(|a| a.is_finite() && *a >= 0.0), "{v:?}");
    // Equal posterior variance at 0.4 and 0.6 (mirror design), more information at 0.4.
    let (a, b) = (v[80], v[120]);
    let (va, vb) = (gp.predict(&[0.4]).unwrap().1, gp.predict(&[0.6]).unwrap().1);
    assert!((va - vb).abs() < 1e-9 * va.max(1e-300) + 1e-12);
    assert!(a > 2.0 * b, "PES(0.4) = {a}, PES(0.6) = {b}");
    // Conditioning cannot shrink the predictive variance below the noise:
    // PES(x) ≤ ½ log(1 + v_f(x)/σ²), which is small at the (nearly noise-free) data.
    let noise = gp.model_noise_var();
    for (i, &val) in v.iter().enumerate() {
        let vf = gp.predict(&[i as f64 / 200.0]).unwrap().1;
        let cap = 0.5 * (1.0 + vf / noise).ln();
        assert!(
            val <= cap + 1e-9,
            "x {}: PES {val} above its cap {cap}",
            i as f64 / 200.0
        );
    }
    assert!(v[60] < 0.5 * a, "PES at the data {} vs {a}", v[60]);
    // The finite-difference gradient matches a coarser difference quotient.
    let mut g = [0.0];
    let val = pes.value_grad(&[0.45], &mut g).unwrap();
    let coarse = (pes.value(&[0.451]).unwrap() - pes.value(&[0.449]).unwrap()) / 0.002;
    assert!((val - pes.value(&[0.45]).unwrap()).abs() < 1e-12);
    assert!(
        (g[0] - coarse).abs() < 0.05 * coarse.abs() + 1e-6,
        "{g:?} {coarse}"
    );
    // K = 0 is an error.
    let e = Pes::new(&[&gp], vec![vec![]], 1.0, &cfg).unwrap_err();
    assert!(e.to_string().contains("K = 0"), "{e}");
    assert!(Pes::sample_x_stars(&gp, &ctx, 0, &cfg, &mut rng).is_err());
}

#[test]
fn es_matches_a_brute_force_refit_estimate() {
    let xs = [0.15, 0.5, 0.85];
    let ys = [0.3, -0.2, 0.6];
    let (ell, noise) = (0.2, 0.01);
    let gp = gp_1d(&xs, &ys, ell, noise);
    let reps = Mat::from_fn(12, 1, |i, _| (i as f64 + 0.5) / 12.0);
    let cfg = EsConfig {
        n_samples: 4000,
        n_y: 24,
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let es = Es::with_representers(&[&gp], reps.as_ref(), &cfg, &mut rng).unwrap();
    let entropy = |p: &[f64]| -> f64 { p.iter().filter(|&&q| q > 0.0).map(|&q| -q * q.ln()).sum() };
    let p_max = |g: &ExactGp<SeArd>, rng: &mut ChaCha8Rng| -> Vec<f64> {
        let draws = g.sample_posterior(reps.as_ref(), 3000, rng).unwrap();
        let mut counts = [0.0; 12];
        for c in 0..draws.ncols() {
            let best = (0..12)
                .max_by(|&a, &b| draws[(a, c)].total_cmp(&draws[(b, c)]))
                .unwrap();
            counts[best] += 1.0;
        }
        counts.iter().map(|c| c / 3000.0).collect()
    };
    let h0 = entropy(&p_max(&gp, &mut rng));
    for x in [0.3, 0.7] {
        let (m, v) = gp.predict(&[x]).unwrap();
        let sy = (v + noise).sqrt();
        let n_y = 400;
        let mut h = 0.0;
        for _ in 0..n_y {
            let y = m + sy * normal(&mut rng);
            let g = gp_1d(
                &[xs[0], xs[1], xs[2], x],
                &[ys[0], ys[1], ys[2], y],
                ell,
                noise,
            );
            h += entropy(&p_max(&g, &mut rng));
        }
        let brute = h0 - h / n_y as f64;
        let ours = es.value(&[x]).unwrap();
        assert!(brute > 0.05, "brute-force gain {brute} at {x}");
        assert!(
            (ours - brute).abs() < 0.06,
            "x {x}: ES {ours} vs brute force {brute}"
        );
    }
    // Observing at a data point (noise 0.01) teaches less than in a gap.
    let at_data = es.value(&[0.5]).unwrap();
    assert!(at_data < es.value(&[0.3]).unwrap());
}

#[test]
fn es_prefers_the_promising_side_and_checks_input() {
    let gp = gap_gp();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let cfg = EsConfig {
        n_samples: 1000,
        ..Default::default()
    };
    let es = Es::new(&[&gp], 1.0, &[(0.0, 1.0)], &cfg, &mut rng).unwrap();
    // Representer points concentrate where EI is large: the high side of the gap.
    let reps = es.representers(0);
    let left = (0..reps.nrows()).filter(|&i| reps[(i, 0)] < 0.5).count();
    assert!(left > reps.nrows() / 2, "{left} of {}", reps.nrows());
    let p: f64 = es.p_max(0).iter().sum();
    assert!((p - 1.0).abs() < 1e-12);
    let (a, b) = (es.value(&[0.4]).unwrap(), es.value(&[0.6]).unwrap());
    assert!(a > b && a > 0.0, "ES(0.4) = {a}, ES(0.6) = {b}");
    assert!(es.value(&[0.4, 0.1]).is_err());
    let bad = EsConfig {
        n_representers: 0,
        ..Default::default()
    };
    assert!(Es::new(&[&gp], 1.0, &[(0.0, 1.0)], &bad, &mut rng).is_err());
}
