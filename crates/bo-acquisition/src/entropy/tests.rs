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
    // The analytic gradient matches a coarser difference quotient.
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

/// Second central difference of `m` at `x` along `e_p` and `e_q` (`p = q`: `∂²/∂x_p²`).
fn second_difference(m: &dyn Fn(&[f64]) -> f64, x: &[f64], p: usize, q: usize, h: f64) -> f64 {
    let at = |dp: f64, dq: f64| {
        let mut y = x.to_vec();
        y[p] += dp;
        y[q] += dq;
        m(&y)
    };
    if p == q {
        (at(h, 0.0) - 2.0 * m(x) + at(-h, 0.0)) / (h * h)
    } else {
        (at(h, h) - at(h, -h) - at(-h, h) + at(-h, -h)) / (4.0 * h * h)
    }
}

/// The Hessian conditions of PES (spec §2.7) on a 1-D problem whose x* sits in a valley of
/// the data (the unconstrained curvature there is positive):
/// - `μ₀` of `f''(x*)` equals the curvature of the gradient-conditioned posterior mean
///   (two independent code paths: the `z` covariances and the test-point covariances);
/// - the EP moments of `(f(x*), f''(x*))` match weighted Monte Carlo from `N(μ₀, Σ₀)` with the
///   factors `Φ((f* − y_max)/σ)·𝟙[f'' < 0]`;
/// - the EP-conditioned posterior of `f` has zero slope at x* and curvature equal to the EP
///   mean of `f''(x*)`, which is negative — without the Hessian conditions it stays positive.
#[test]
fn hessian_conditions_match_monte_carlo_and_bend_the_mean_down() {
    let gp = gp_1d(&[0.1, 0.3, 0.7, 0.9], &[0.8, 0.1, 0.2, 0.9], 0.15, 1e-4);
    let x_star = 0.5;
    let cfg = PesConfig::default();
    assert!(cfg.hessian);
    // y_max half a prior sd above the mean of f(x*), so that both factors bite.
    let probe = Pes::new(&[&gp], vec![vec![vec![x_star]]], 0.0, &cfg).unwrap();
    let p0 = probe.star_moments(0, 0);
    let sc = gp.scaling();
    let y_max = sc.mean + sc.scale * (p0.prior_mean[0] + 0.5 * p0.prior_cov[0].sqrt());
    let pes = Pes::new(&[&gp], vec![vec![vec![x_star]]], y_max, &cfg).unwrap();
    let mo = pes.star_moments(0, 0);
    assert_eq!(mo.prior_mean.len(), 2);
    let h = 1e-3;
    let grad_mean = |x: &[f64]| pes.gradient_conditioned(0, 0, x).unwrap().0;
    let curv0 = second_difference(&grad_mean, &[x_star], 0, 0, h);
    assert!(curv0 > 1.0, "unconstrained curvature at x* {curv0}");
    assert!(
        (mo.prior_mean[1] - curv0).abs() < 1e-3 * curv0,
        "μ₀ of f''(x*) {} vs curvature of the conditioned mean {curv0}",
        mo.prior_mean[1]
    );
    // Weighted Monte Carlo of the tilted distribution N(μ₀, Σ₀)·Φ((f* − η)/σ)·𝟙[f'' < 0].
    let sigma = gp.model_noise_var().sqrt();
    let tilted = |m0: &[f64], s: &[f64], eta: f64| {
        let l11 = s[0].sqrt();
        let l21 = s[2] / l11;
        let l22 = (s[3] - l21 * l21).sqrt();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut acc = [0.0f64; 5]; // w, w f, w h, w f², w h²
        for _ in 0..400_000 {
            let (a, b) = (normal(&mut rng), normal(&mut rng));
            let f = m0[0] + l11 * a;
            let hh = m0[1] + l21 * a + l22 * b;
            if hh >= 0.0 {
                continue;
            }
            let w = norm_cdf((f - eta) / sigma);
            for (v, t) in acc.iter_mut().zip([1.0, f, hh, f * f, hh * hh]) {
                *v += w * t;
            }
        }
        let mean = [acc[1] / acc[0], acc[2] / acc[0]];
        let var = [
            acc[3] / acc[0] - mean[0].powi(2),
            acc[4] / acc[0] - mean[1].powi(2),
        ];
        (mean, var)
    };
    // (i) y_max far below: the f(x*) factor is 1, one factor remains, and EP is exact.
    let low = Pes::new(&[&gp], vec![vec![vec![x_star]]], sc.mean - 1e3, &cfg).unwrap();
    let lo = low.star_moments(0, 0);
    let (mc_mean, mc_var) = tilted(&lo.prior_mean, &lo.prior_cov, sc.to_model(sc.mean - 1e3));
    for i in 0..2 {
        let sd = mc_var[i].sqrt();
        assert!(
            (lo.mean[i] - mc_mean[i]).abs() < 0.01 * sd,
            "{i}: {lo:?} vs {mc_mean:?}"
        );
        assert!(
            (lo.cov[3 * i] - mc_var[i]).abs() < 0.02 * mc_var[i],
            "{i}: {lo:?} vs {mc_var:?}"
        );
    }
    // (ii) Both factors: EP is an approximation (f(x*) and f''(x*) are strongly correlated
    // here, ρ ≈ −0.94); means within 5% and variances within 25% of the tilted ones.
    let (mc_mean, mc_var) = tilted(&mo.prior_mean, &mo.prior_cov, sc.to_model(y_max));
    for i in 0..2 {
        let sd = mc_var[i].sqrt();
        assert!(
            (mo.mean[i] - mc_mean[i]).abs() < 0.05 * sd,
            "component {i}: EP mean {} vs MC {} (sd {sd})",
            mo.mean[i],
            mc_mean[i]
        );
        let v_ep = mo.cov[3 * i];
        assert!(
            (v_ep - mc_var[i]).abs() < 0.25 * mc_var[i],
            "component {i}: EP var {v_ep} vs MC {}",
            mc_var[i]
        );
    }
    assert!(mo.mean[1] < 0.0 && mo.sweeps < 200, "{mo:?}");
    // The EP-conditioned posterior of f: flat at x*, curvature = EP mean of f''(x*) < 0.
    let ep_mean = |x: &[f64]| pes.ep_conditioned(0, 0, x).unwrap().0;
    let hs = 1e-5;
    let slope = (ep_mean(&[x_star + hs]) - ep_mean(&[x_star - hs])) / (2.0 * hs);
    let free = (gp.predict(&[x_star + hs]).unwrap().0 - gp.predict(&[x_star - hs]).unwrap().0)
        / (2.0 * hs * sc.scale);
    let curv = second_difference(&ep_mean, &[x_star], 0, 0, h);
    assert!(free.abs() > 0.1, "unconditioned slope {free}");
    assert!(slope.abs() < 1e-6, "slope at x* {slope}");
    assert!(
        (curv - mo.mean[1]).abs() < 1e-3 * mo.mean[1].abs(),
        "curvature {curv} vs EP mean of f''(x*) {}",
        mo.mean[1]
    );
    let (m_star, v_star) = pes.ep_conditioned(0, 0, &[x_star]).unwrap();
    assert!((m_star - mo.mean[0]).abs() < 1e-9 && (v_star - mo.cov[0]).abs() < 1e-9);
    // Without the Hessian conditions only f(x*) is tilted and f''(x*) follows it by linear
    // regression, μ₀_h + (Σ₀_hf/Σ₀_ff)(E_q f* − μ₀_f): higher than with the conditions.
    let no_h = PesConfig {
        hessian: false,
        ..cfg
    };
    let pes0 = Pes::new(&[&gp], vec![vec![vec![x_star]]], y_max, &no_h).unwrap();
    let mo0 = pes0.star_moments(0, 0);
    assert_eq!(mo0.mean.len(), 1);
    let regression =
        mo.prior_mean[1] + mo.prior_cov[2] / mo.prior_cov[0] * (mo0.mean[0] - mo.prior_mean[0]);
    let ep0 = |x: &[f64]| pes0.ep_conditioned(0, 0, x).unwrap().0;
    let curv_no_h = second_difference(&ep0, &[x_star], 0, 0, h);
    assert!(
        (curv_no_h - regression).abs() < 1e-3 * regression.abs(),
        "{curv_no_h} vs {regression}"
    );
    assert!(curv < curv_no_h, "{curv} vs {curv_no_h}");
    // With y_max far below, only the Hessian factor acts: the mean turns concave at x*
    // (curvature = EP mean of f''(x*) < 0), and without the conditions it stays convex
    // (curvature μ₀_h = curv0 > 0).
    let low_mean = |x: &[f64]| low.ep_conditioned(0, 0, x).unwrap().0;
    let curv_low = second_difference(&low_mean, &[x_star], 0, 0, h);
    assert!(lo.mean[1] < 0.0);
    assert!(
        (curv_low - lo.mean[1]).abs() < 1e-3 * lo.mean[1].abs(),
        "{curv_low} vs {lo:?}"
    );
    let low0 = Pes::new(&[&gp], vec![vec![vec![x_star]]], sc.mean - 1e3, &no_h).unwrap();
    let low0_mean = |x: &[f64]| low0.ep_conditioned(0, 0, x).unwrap().0;
    let curv_low0 = second_difference(&low0_mean, &[x_star], 0, 0, h);
    assert!(
        (curv_low0 - curv0).abs() < 1e-3 * curv0,
        "{curv_low0} vs {curv0}"
    );
}

/// 2-D: the off-diagonal Hessian entry at x* is conditioned to zero (the mixed second
/// difference of the conditioned mean vanishes, and does not without the Hessian
/// conditions), and both diagonal curvatures of the EP-conditioned mean equal the EP means
/// of `∂²f(x*)/∂x_p²`, which are negative.
#[test]
fn hessian_off_diagonal_is_zero_and_diagonal_negative_in_2d() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 12;
    let x = Mat::from_fn(n, 2, |_, _| rng.random::<f64>());
    let y: Vec<f64> = (0..n)
        .map(|i| (3.0 * x[(i, 0)] + 2.0 * x[(i, 1)]).sin() * (4.0 * x[(i, 0)] * x[(i, 1)]).cos())
        .collect();
    let gp = ExactGp::fit(
        SeArd::new(1.0, vec![0.2, 0.3]).unwrap(),
        x.as_ref(),
        &y,
        1e-4,
        FitOptions::default(),
    )
    .unwrap();
    let x_star = vec![0.42, 0.61];
    let y_max = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let h = 1e-3;
    let mixed = |hessian: bool| {
        let cfg = PesConfig {
            hessian,
            ..PesConfig::default()
        };
        let pes = Pes::new(&[&gp], vec![vec![x_star.clone()]], y_max, &cfg).unwrap();
        let m = |p: &[f64]| pes.gradient_conditioned(0, 0, p).unwrap().0;
        second_difference(&m, &x_star, 0, 1, h)
    };
    let (with, without) = (mixed(true), mixed(false));
    assert!(
        without.abs() > 0.1,
        "unconstrained mixed curvature {without}"
    );
    assert!(
        with.abs() < 1e-4 * without.abs(),
        "conditioned mixed curvature {with}"
    );
    let pes = Pes::new(
        &[&gp],
        vec![vec![x_star.clone()]],
        y_max,
        &PesConfig::default(),
    )
    .unwrap();
    let mo = pes.star_moments(0, 0);
    let ep_mean = |p: &[f64]| pes.ep_conditioned(0, 0, p).unwrap().0;
    for p in 0..2 {
        let curv = second_difference(&ep_mean, &x_star, p, p, h);
        assert!(mo.mean[1 + p] < 0.0, "{mo:?}");
        assert!(
            (curv - mo.mean[1 + p]).abs() < 1e-3 * mo.mean[1 + p].abs() + 1e-6,
            "∂²/∂x{p}²: {curv} vs EP mean {}",
            mo.mean[1 + p]
        );
    }
    assert!(second_difference(&ep_mean, &x_star, 0, 1, h).abs() < 1e-4 * without.abs());
}

/// The partials of the test-point truncation (`truncated_below_star_var`) against central
/// differences of the function itself, where `f(x*)` is well above, near and below `f(x)`
/// (α from about −4 to 5) and where the pair is nearly perfectly correlated.
#[test]
fn truncation_partials_match_central_differences() {
    let cases = [
        (0.2, 1.0, 0.5, 0.6, 0.3),
        (1.5, 0.4, 0.2, 0.5, -0.1),
        (-1.0, 0.3, 2.0, 0.2, 0.05),
        (0.0, 0.8, 0.1, 0.79, 0.78),
        (0.9, 2.0, -0.5, 0.1, 0.2),
    ];
    for (m, v, ms, vs, c) in cases {
        let f = |a: [f64; 3]| truncated_below_star_var(a[0], a[1], ms, vs, a[2]);
        let p = super::pes::truncated_below_star_var_partials(m, v, ms, vs, c);
        assert!(f([m, v, c]) > 0.0);
        for (i, &pi) in p.iter().enumerate() {
            let h = 1e-6;
            let (mut up, mut down) = ([m, v, c], [m, v, c]);
            up[i] += h;
            down[i] -= h;
            let fd = (f(up) - f(down)) / (2.0 * h);
            assert!(
                (pi - fd).abs() <= 1e-6 * fd.abs().max(1.0),
                "case {:?}, partial {i}: {pi} vs central difference {fd}",
                (m, v, ms, vs, c)
            );
        }
    }
}

/// A GP on `n` uniform points of a smooth `d`-dimensional function, standardised (so the
/// output scale differs from 1), with SE-ARD lengthscales `ell`.
fn gp_nd(n: usize, ell: &[f64], noise: f64, seed: u64) -> ExactGp<SeArd> {
    let d = ell.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = Mat::from_fn(n, d, |_, _| rng.random::<f64>());
    let y: Vec<f64> = (0..n)
        .map(|i| {
            (0..d)
                .map(|j| (3.0 * x[(i, j)] + j as f64).sin() * (1.0 + 0.3 * j as f64))
                .sum::<f64>()
                * 4.0
                + 2.0
        })
        .collect();
    ExactGp::fit(
        SeArd::new(1.3, ell.to_vec()).unwrap(),
        x.as_ref(),
        &y,
        noise,
        FitOptions::standardized(),
    )
    .unwrap()
}

/// `k` argmax samples of `gp` (small RFF samples, cheap optimiser).
fn x_stars(gp: &ExactGp<SeArd>, k: usize, seed: u64) -> Vec<Vec<f64>> {
    let d = gp.dim();
    let x_obs = Mat::from_fn(gp.n(), d, |i, j| gp.x()[(i, j)]);
    let cands = Mat::zeros(0, d);
    let bounds = vec![(0.0, 1.0); d];
    let y_max = gp.y().iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ctx = SampleContext {
        candidates: cands.as_ref(),
        y_max,
        x_obs: x_obs.as_ref(),
        bounds: &bounds,
        mode: VarianceMode::Noisy,
    };
    let cfg = small_sampler_cfg(true);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Pes::sample_x_stars(gp, &ctx, k, &cfg, &mut rng).unwrap()
}

fn small_sampler_cfg(hessian: bool) -> PesConfig {
    PesConfig {
        sampler: crate::max_value::RffMaxSampler {
            n_features: 300,
            optimizer: crate::optimize::AcqOptimizerConfig {
                n_random: 200,
                max_evals: 30,
                ..Default::default()
            },
            ..Default::default()
        },
        hessian,
    }
}

/// One gradient-test set-up: ensemble members, the x* samples per member, `y_max`, Hessian
/// conditions.
type Setup = (Vec<ExactGp<SeArd>>, Vec<Vec<Vec<f64>>>, f64, bool);

/// The set-ups of the gradient tests.
/// d = 1 (one member, K = 4), d = 3 (two members with different hyperparameters, K = 3 and
/// 2, output scaling ≠ 1), d = 6 (one member, K = 2; with and without Hessian conditions).
fn gradient_setups() -> Vec<Setup> {
    let g1 = gap_gp();
    let s1 = x_stars(&g1, 4, 21);
    let g3a = gp_nd(14, &[0.25, 0.35, 0.5], 1e-3, 3);
    let g3b = gp_nd(14, &[0.4, 0.2, 0.3], 1e-2, 3);
    let s3 = vec![x_stars(&g3a, 3, 22), x_stars(&g3b, 2, 23)];
    let g6 = gp_nd(25, &[0.5, 0.7, 0.6, 0.9, 0.8, 0.55], 1e-3, 6);
    let s6 = x_stars(&g6, 2, 24);
    let y_max = |g: &ExactGp<SeArd>| g.y().iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (y1, y3, y6) = (y_max(&g1), y_max(&g3a), y_max(&g6));
    vec![
        (vec![g1], vec![s1], y1, true),
        (vec![g3a, g3b], s3, y3, true),
        (vec![g6.clone()], vec![s6.clone()], y6, true),
        (vec![g6], vec![s6], y6, false),
    ]
}

/// `Pes::value_grad` is the analytic gradient of `Pes::value`: against central differences
/// (step 1e-6) at random points of each set-up, relative error ≤ 1e-5 of the gradient's
/// size; the value it returns has the bits of `value`.
#[test]
fn pes_analytic_gradient_matches_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    for (gps, stars, y_max, hessian) in gradient_setups() {
        let refs: Vec<&ExactGp<SeArd>> = gps.iter().collect();
        let d = gps[0].dim();
        let pes = Pes::new(&refs, stars, y_max, &small_sampler_cfg(hessian)).unwrap();
        let mut g = vec![0.0; d];
        for _ in 0..6 {
            let x: Vec<f64> = (0..d).map(|_| 0.05 + 0.9 * rng.random::<f64>()).collect();
            let v = pes.value_grad(&x, &mut g).unwrap();
            assert_eq!(v.to_bits(), pes.value(&x).unwrap().to_bits(), "x {x:?}");
            let h = 1e-6;
            let fd: Vec<f64> = (0..d)
                .map(|j| {
                    let (mut up, mut down) = (x.clone(), x.clone());
                    up[j] += h;
                    down[j] -= h;
                    (pes.value(&up).unwrap() - pes.value(&down).unwrap()) / (2.0 * h)
                })
                .collect();
            let size = fd.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            assert!(size > 1e-3, "d = {d}, x {x:?}: flat PES, gradient {fd:?}");
            for j in 0..d {
                assert!(
                    (g[j] - fd[j]).abs() <= 1e-5 * size,
                    "d = {d}, Hessian {hessian}, x {x:?}, ∂{j}: analytic {} vs central \
                     difference {} (analytic {g:?}, differences {fd:?})",
                    g[j],
                    fd[j]
                );
            }
        }
    }
}

/// The value and gradient of PES do not depend on the number of rayon threads (the `x*`
/// samples run in parallel and are summed in sample order).
#[test]
fn pes_value_grad_is_thread_count_independent() {
    let gp = gp_nd(14, &[0.25, 0.35, 0.5], 1e-3, 3);
    let stars = x_stars(&gp, 7, 41);
    let y_max = gp.y().iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pes = Pes::new(&[&gp], vec![stars], y_max, &small_sampler_cfg(true)).unwrap();
    let x = [0.3, 0.6, 0.45];
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut g = vec![0.0; 3];
            let v = pes.value_grad(&x, &mut g).unwrap();
            let mut bits = vec![v.to_bits()];
            bits.extend(g.iter().map(|a| a.to_bits()));
            bits
        })
    };
    let one = run(1);
    assert_eq!(one, run(3));
    assert_eq!(one, run(4));
}

/// A saved `PesConfig` from before the analytic gradient (with its `fd_step`) still parses,
/// to the same settings.
#[test]
fn pes_config_with_the_old_fd_step_still_parses() {
    let cfg = PesConfig {
        hessian: false,
        ..PesConfig::default()
    };
    let mut value = serde_json::to_value(cfg).unwrap();
    value
        .as_object_mut()
        .unwrap()
        .insert("fd_step".into(), serde_json::json!(1e-6));
    let back: PesConfig = serde_json::from_value(value).unwrap();
    assert_eq!(back, cfg);
}

/// ES refuses a finite-difference step that is zero, negative, infinite or NaN (its gradient
/// would be NaN or zero everywhere), naming the field.
#[test]
fn es_rejects_a_bad_fd_step() {
    let gp = gp_1d(&[0.2, 0.8], &[0.1, 0.4], 0.2, 0.01);
    let reps = Mat::from_fn(4, 1, |i, _| (i as f64 + 0.5) / 4.0);
    for step in [0.0, -1e-6, f64::INFINITY, f64::NAN] {
        let cfg = EsConfig {
            fd_step: step,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let e = Es::with_representers(&[&gp], reps.as_ref(), &cfg, &mut rng)
            .err()
            .unwrap_or_else(|| panic!("fd_step {step} accepted"));
        assert!(e.to_string().contains("fd_step"), "{e}");
    }
}
