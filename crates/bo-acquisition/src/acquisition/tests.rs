use super::*;
use crate::max_value::MeanFieldCdf;
use faer::Mat;
use gp_core::stats::{log_norm_cdf, norm_cdf, norm_pdf, norm_sf};
use gp_core::{ExactGp, FitOptions, SeArd};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A GP on `n` random points of `[0,1]^d` with a smooth target, noise `noise_var`.
pub(crate) fn random_gp(seed: u64, n: usize, d: usize, ls: f64, noise_var: f64) -> ExactGp<SeArd> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = Mat::from_fn(n, d, |_, _| rng.random::<f64>());
    let y: Vec<f64> = (0..n)
        .map(|i| {
            let s: f64 = (0..d).map(|j| (3.0 * x[(i, j)] + j as f64).sin()).sum();
            s + 0.1 * rng.random::<f64>()
        })
        .collect();
    let kernel = SeArd::new(1.3, (0..d).map(|j| ls + 0.05 * j as f64).collect()).unwrap();
    ExactGp::fit(kernel, x.as_ref(), &y, noise_var, FitOptions::default()).unwrap()
}

fn random_points(seed: u64, m: usize, d: usize) -> Mat<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mat::from_fn(m, d, |_, _| rng.random::<f64>())
}

/// Central finite differences of `acq.value` against `acq.value_grad`.
fn check_gradient(acq: &dyn Acquisition, x: &[f64], what: &str) {
    let d = x.len();
    let mut g = vec![0.0; d];
    let v = acq.value_grad(x, &mut g).unwrap();
    assert!(
        (v - acq.value(x).unwrap()).abs() <= 1e-12 * (1.0 + v.abs()),
        "{what}: value"
    );
    for j in 0..d {
        let h = 1e-6;
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[j] += h;
        xm[j] -= h;
        let fd = (acq.value(&xp).unwrap() - acq.value(&xm).unwrap()) / (2.0 * h);
        let scale = 1e-3 + g[j].abs().max(fd.abs());
        assert!(
            (fd - g[j]).abs() <= 2e-5 * scale,
            "{what}: ∂/∂x{j} analytic {} vs finite difference {fd} at {x:?}",
            g[j]
        );
    }
}

#[test]
fn gradients_match_finite_differences_for_every_acquisition() {
    let gp_a = random_gp(1, 15, 3, 0.3, 1e-3);
    let gp_b = random_gp(1, 15, 3, 0.5, 4e-2);
    let y_max = gp_a.y().iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pts = random_points(9, 6, 3);
    for mode in [VarianceMode::Noisy, VarianceMode::Latent] {
        let ens = || Ensemble::new(vec![&gp_a as &dyn Surrogate, &gp_b], mode).unwrap();
        let acqs: Vec<(&str, Box<dyn Acquisition + '_>)> = vec![
            ("PI", Box::new(pi(ens(), y_max).unwrap())),
            ("EI", Box::new(ei(ens(), y_max).unwrap())),
            (
                "UCB",
                Box::new(ucb(ens(), ucb_lambda(4, 3, &UcbParams::default()).unwrap()).unwrap()),
            ),
            (
                "EST",
                Box::new(est(ens(), &[y_max + 0.3, y_max + 0.5]).unwrap()),
            ),
            (
                "MES",
                Box::new(
                    mes(
                        ens(),
                        vec![
                            vec![y_max + 0.2, y_max + 1.0, y_max + 3.0],
                            vec![y_max + 0.4],
                        ],
                    )
                    .unwrap(),
                ),
            ),
        ];
        for (name, acq) in &acqs {
            for i in 0..pts.nrows() {
                let x: Vec<f64> = (0..3).map(|j| pts[(i, j)]).collect();
                check_gradient(acq.as_ref(), &x, &format!("{name} {mode:?}"));
            }
        }
    }
}

#[test]
fn batched_values_match_pointwise_values() {
    let gp = random_gp(2, 10, 2, 0.3, 1e-2);
    let pts = random_points(3, 20, 2);
    let acq = mes(
        Ensemble::single(&gp, VarianceMode::Noisy),
        vec![vec![2.5, 3.0]],
    )
    .unwrap();
    let many = acq.values_many(pts.as_ref()).unwrap();
    for (i, v) in many.iter().enumerate() {
        let x = [pts[(i, 0)], pts[(i, 1)]];
        assert!((v - acq.value(&x).unwrap()).abs() < 1e-12);
    }
}

#[test]
fn mes_entropy_term_is_finite_decreasing_and_matches_its_tail_expansion() {
    let mut prev = f64::INFINITY;
    let mut u = -40.0;
    while u <= 40.0 {
        let g = mes_g(u);
        assert!(g.is_finite() && g >= 0.0, "g({u}) = {g}");
        // Strictly decreasing until g underflows into subnormals (u ≳ 37).
        assert!(
            g < prev || (g <= prev && g < 1e-300),
            "g not decreasing at {u}"
        );
        assert!(mes_g_prime(u) <= 0.0 && mes_g_prime(u).is_finite());
        prev = g;
        u += 0.01;
    }
    // g(u) = log(−u) + ½ log(2π/e) + 2/u² − 7.5/u⁴ + O(u⁻⁶) (our own expansion of the
    // truncated-Gaussian entropy difference).
    let asym = |u: f64| {
        (-u).ln() + 0.5 * (2.0 * std::f64::consts::PI / std::f64::consts::E).ln() + 2.0 / (u * u)
            - 7.5 / u.powi(4)
    };
    for u in [-40.0, -100.0, -1e3, -1e6] {
        assert!(
            (mes_g(u) - asym(u)).abs() < 1e-7,
            "g({u}) = {} vs {}",
            mes_g(u),
            asym(u)
        );
    }
    // Continuous across the tail switch at −30, and g' = FD of g on both sides.
    assert!((mes_g(-30.0 - 1e-9) - mes_g(-30.0 + 1e-9)).abs() < 1e-9);
    // (The step grows with |u|: the direct form of g carries ~1e-13·u² absolute rounding from
    // erfc's argument, which a tiny step would amplify.)
    for u in [-45.0f64, -30.5, -29.5, -8.0, -1.0, 0.0, 2.0, 7.0] {
        let h = 1e-4 * f64::max(1.0, u.abs());
        let fd = (mes_g(u + h) - mes_g(u - h)) / (2.0 * h);
        assert!(
            (fd - mes_g_prime(u)).abs() < 1e-6 * (1.0 + fd.abs()),
            "g'({u})"
        );
    }
    // The direct form at moderate u: g(u) = u ψ/(2Ψ) − log Ψ.
    for u in [-3.0, 0.0, 1.5] {
        let direct = u * norm_pdf(u) / (2.0 * norm_cdf(u)) - norm_cdf(u).ln();
        assert!((mes_g(u) - direct).abs() < 1e-14);
    }
    assert!(mes_g(-1e150).is_finite() && mes_g_prime(-1e150).is_finite());
}

#[test]
fn mes_at_gamma_minus_40_is_finite_through_the_acquisition() {
    // A sample 40 sds below the mean (γ = −40): finite value and gradient, equal to the tail
    // expansion log 40 + ½ log(2π/e) + 2/40² − 7.5/40⁴.
    let gp = random_gp(4, 8, 2, 0.3, 1e-2);
    let x = [0.4, 0.6];
    let (mu, var) = gp.predict(&x).unwrap();
    let sd = (var + gp.noise_var()).sqrt();
    let acq = mes(
        Ensemble::single(&gp, VarianceMode::Noisy),
        vec![vec![mu - 40.0 * sd]],
    )
    .unwrap();
    let mut g = [0.0; 2];
    let v = acq.value_grad(&x, &mut g).unwrap();
    assert!(v.is_finite() && g.iter().all(|v| v.is_finite()));
    let asym =
        40f64.ln() + 0.5 * (2.0 * std::f64::consts::PI / std::f64::consts::E).ln() + 2.0 / 1600.0
            - 7.5 / 1600.0 / 1600.0;
    assert!((v - asym).abs() < 1e-7, "{v} vs {asym}");
    check_gradient(&acq, &x, "MES at γ = −40");
    // 40 sds above the mean: g(40) underflows to ~0, never NaN.
    let acq = mes(
        Ensemble::single(&gp, VarianceMode::Noisy),
        vec![vec![mu + 40.0 * sd]],
    )
    .unwrap();
    let v = acq.value_grad(&x, &mut g).unwrap();
    assert!(v.abs() < 1e-300 && g.iter().all(|v| v.is_finite()));
}

#[test]
fn ei_equals_the_expected_improvement_integral() {
    // E[(f − θ)^+] for f ~ N(μ, σ²) by the trapezoid rule on a fine grid.
    for (mu, sd, theta) in [(0.0, 1.0, 0.5), (1.0, 0.3, 0.2), (-1.0, 2.0, 1.5)] {
        let n = 200_000;
        let (lo, hi) = (theta, mu + 12.0 * sd);
        let h = (hi - lo) / n as f64;
        let f = |z: f64| (z - theta) * norm_pdf((z - mu) / sd) / sd;
        let integral: f64 = (0..=n)
            .map(|i| {
                let w = if i == 0 || i == n { 0.5 } else { 1.0 };
                w * f(lo + i as f64 * h)
            })
            .sum::<f64>()
            * h;
        let (v, dmu, dsd) = EiScore { theta }.score(mu, sd);
        assert!((v - integral).abs() < 1e-8, "EI {v} vs {integral}");
        let gamma = (theta - mu) / sd;
        assert!((dmu - norm_sf(gamma)).abs() < 1e-15 && (dsd - norm_pdf(gamma)).abs() < 1e-15);
    }
}

#[test]
fn ucb_schedule_matches_the_formula() {
    // Values from an independent evaluation of the §2.3 formula (Python, math module).
    let p = UcbParams::default();
    assert!((ucb_lambda(1, 2, &p).unwrap() - 4.421598656241662).abs() < 1e-12);
    assert!((ucb_lambda(7, 3, &p).unwrap() - 7.522011323384121).abs() < 1e-12);
    assert!(ucb_lambda(8, 3, &p).unwrap() > ucb_lambda(7, 3, &p).unwrap());
    assert!(ucb_lambda(0, 3, &p).is_err());
}

/// The index that maximises `v` (first on ties).
fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for i in 1..v.len() {
        if v[i] > v[best] {
            best = i;
        }
    }
    best
}

#[test]
fn lemma_6_3_1_mes_est_ucb_pi_pick_the_same_candidate() {
    for trial in 0..20u64 {
        let gp = random_gp(
            100 + trial,
            6 + trial as usize % 5,
            2,
            0.2 + 0.02 * trial as f64,
            1e-2,
        );
        let cands = random_points(200 + trial, 300, 2);
        let mode = if trial % 2 == 0 {
            VarianceMode::Noisy
        } else {
            VarianceMode::Latent
        };
        let cdf = MeanFieldCdf::from_model(&gp, mode, cands.as_ref()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(trial);
        let theta = cdf.max_mean() + rng.random::<f64>() * 2.0 * cdf.max_sd() + 0.01;
        let (_, expected) = cdf.min_gamma(theta);
        let ens = || Ensemble::single(&gp, mode);
        let picks = [
            argmax(
                &mes(ens(), vec![vec![theta]])
                    .unwrap()
                    .values_many(cands.as_ref())
                    .unwrap(),
            ),
            argmax(
                &est(ens(), &[theta])
                    .unwrap()
                    .values_many(cands.as_ref())
                    .unwrap(),
            ),
            argmax(
                &ucb(ens(), est_equivalent_ucb_lambda(&cdf, theta))
                    .unwrap()
                    .values_many(cands.as_ref())
                    .unwrap(),
            ),
        ];
        // PI with threshold θ: 1 − Ψ(γ_θ), computed in its probability form.
        let pi_prob: Vec<f64> = cdf
            .means()
            .iter()
            .zip(cdf.sds())
            .map(|(m, s)| norm_sf((theta - m) / s))
            .collect();
        // EST's argmax probability Q(γ(x)) Π_{x'≠x} Ψ(γ(x')), in log space.
        let total: f64 = cdf.log_cdf(theta);
        let est_prob: Vec<f64> = cdf
            .means()
            .iter()
            .zip(cdf.sds())
            .map(|(m, s)| {
                let g = (theta - m) / s;
                norm_sf(g).ln() - log_norm_cdf(g) + total
            })
            .collect();
        for (k, p) in picks
            .iter()
            .chain(&[argmax(&pi_prob), argmax(&est_prob)])
            .enumerate()
        {
            assert_eq!(
                *p, expected,
                "trial {trial}: method {k} picked {p}, argmin γ is {expected}"
            );
        }
        // Corollary 6.3.2: any λ, target θ = max μ + λσ.
        let lambda = rng.random::<f64>() * 3.0 - 0.5;
        let theta_ucb = cdf.max_upper(lambda);
        let ucb_pick = argmax(
            &ucb(ens(), lambda)
                .unwrap()
                .values_many(cands.as_ref())
                .unwrap(),
        );
        let mes_pick = argmax(
            &mes(ens(), vec![vec![theta_ucb]])
                .unwrap()
                .values_many(cands.as_ref())
                .unwrap(),
        );
        assert_eq!(
            ucb_pick, mes_pick,
            "trial {trial}: corollary with λ = {lambda}"
        );
    }
}

#[test]
fn lemma_6_4_7_larger_targets_explore_more() {
    for trial in 0..10u64 {
        let gp = random_gp(300 + trial, 8, 2, 0.25, 1e-2);
        let cands = random_points(400 + trial, 400, 2);
        let cdf = MeanFieldCdf::from_model(&gp, VarianceMode::Noisy, cands.as_ref()).unwrap();
        let t1 = cdf.max_mean() + 0.1;
        let t2 = t1 + 0.5;
        let (g1, i1) = cdf.min_gamma(t1);
        let (g2, i2) = cdf.min_gamma(t2);
        let (mu, sd) = (cdf.means(), cdf.sds());
        assert!(
            mu[i1] >= mu[i2] && sd[i1] <= sd[i2] && g1 < g2,
            "trial {trial}"
        );
    }
}

#[test]
fn m_hat_is_the_riemann_sum_of_the_max_expectation() {
    // One candidate: m̂ = m0 + Σ h(1 − Ψ((m0 + kh − μ)/σ)), whose limit h → 0 is
    // E[max(Y, m0)] = m0 + EI(m0); the left sum overshoots by h/2·(1 − F(m0)) + O(h²).
    for (mu, sd, m0) in [(0.0, 1.0, -0.5), (2.0, 0.5, 1.0), (1.0, 0.2, 1.3)] {
        let cdf = MeanFieldCdf::new(vec![mu], vec![sd]).unwrap();
        let opts = MHatOptions::default();
        let m = m_hat(&cdf, m0, &opts).unwrap();
        let exact = m0 + EiScore { theta: m0 }.score(mu, sd).0;
        let correction = 0.5 * opts.step * norm_sf((m0 - mu) / sd);
        assert!(
            (m - exact - correction).abs() < 1e-3,
            "m̂ {m} vs {exact} + {correction}"
        );
        assert!(m >= m0);
    }
    // More candidates raise the estimate.
    let one = MeanFieldCdf::new(vec![0.0], vec![1.0]).unwrap();
    let two = MeanFieldCdf::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    let o = MHatOptions::default();
    assert!(m_hat(&two, -3.0, &o).unwrap() > m_hat(&one, -3.0, &o).unwrap() + 0.3);
    assert!(m_hat(&one, f64::NAN, &o).is_err());
}

#[test]
fn bad_inputs_are_errors() {
    let gp = random_gp(5, 5, 2, 0.3, 1e-2);
    assert!(Ensemble::new(vec![], VarianceMode::Noisy).is_err());
    let gp3 = random_gp(5, 5, 3, 0.3, 1e-2);
    assert!(matches!(
        Ensemble::new(vec![&gp as &dyn Surrogate, &gp3], VarianceMode::Noisy),
        Err(AcqError::DimensionMismatch { .. })
    ));
    let e = mes(Ensemble::single(&gp, VarianceMode::Noisy), vec![vec![]])
        .err()
        .unwrap();
    assert!(e.to_string().contains("K = 0"), "{e}");
    assert!(mes(
        Ensemble::single(&gp, VarianceMode::Noisy),
        vec![vec![f64::NAN]]
    )
    .is_err());
    assert!(est(Ensemble::single(&gp, VarianceMode::Noisy), &[1.0, 2.0]).is_err());
    assert!(pi(Ensemble::single(&gp, VarianceMode::Noisy), f64::INFINITY).is_err());
    let acq = ei(Ensemble::single(&gp, VarianceMode::Noisy), 1.0).unwrap();
    assert!(acq.value(&[0.1]).is_err());
    assert!(acq.value(&[0.1, f64::NAN]).is_err());
    let mut g = [0.0; 3];
    assert!(acq.value_grad(&[0.1, 0.2], &mut g).is_err());
}

#[test]
fn pruned_candidate_scoring_keeps_the_best_exact() {
    // Two hyperparameter samples, K = 60 spread-out max-value samples each.
    let (a, b) = (
        random_gp(21, 30, 3, 0.25, 1e-3),
        random_gp(22, 30, 3, 0.35, 1e-2),
    );
    let ensemble = Ensemble::new(vec![&a, &b], VarianceMode::Noisy).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let samples: Vec<Vec<f64>> = (0..2)
        .map(|_| (0..60).map(|_| 3.2 + 1.5 * rng.random::<f64>()).collect())
        .collect();
    let acq = mes(ensemble, samples).unwrap();
    let xs = random_points(23, 5000, 3);
    let exact = acq.values_many(xs.as_ref()).unwrap();
    for top in [1, 3, 10] {
        let fast = acq.values_many_top(xs.as_ref(), top).unwrap();
        let mut order: Vec<usize> = (0..exact.len()).collect();
        order.sort_by(|&i, &j| exact[j].total_cmp(&exact[i]));
        let kth = exact[order[top - 1]];
        let mut pruned = 0;
        for (i, (&f, &e)) in fast.iter().zip(&exact).enumerate() {
            if f == e {
                continue;
            }
            // A replaced entry is an upper bound below the top-th best exact value.
            pruned += 1;
            assert!(
                f >= e - 1e-12 && f < kth,
                "candidate {i}: {f} vs exact {e}, kth {kth}"
            );
        }
        for &i in &order[..top] {
            assert!((fast[i] - exact[i]).abs() <= 1e-12 * exact[i].abs().max(1.0));
        }
        assert!(pruned > exact.len() / 2, "only {pruned} pruned (top {top})");
    }
}

#[test]
fn mes_refined_bounds_bracket_the_exact_sum_and_shrink_the_gap() {
    // K = 100 Gumbel-like samples; B = 10 bins.
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let samples: Vec<f64> = (0..100)
        .map(|_| 2.0 - 0.4 * (-rng.random::<f64>().ln()).ln())
        .collect();
    let rule = MesScore::new(samples.clone());
    let prep = rule.refine_prep();
    assert_eq!(prep.len(), 21, "10 bins: 11 edges and 10 counts");
    let coarse_prep = rule.bound_prep();
    for _ in 0..2000 {
        let mean = 4.0 * rng.random::<f64>() - 1.0;
        let sd = 0.01 + 2.0 * rng.random::<f64>();
        // The exact average from the exact g, independently of the table.
        let exact: f64 = samples.iter().map(|&y| mes_g((y - mean) / sd)).sum::<f64>() / 100.0;
        let (lo, hi) = rule.refined_bounds(mean, sd, &prep).unwrap();
        let (clo, chi) = rule.bounds(mean, sd, coarse_prep).unwrap();
        let tol = 1e-13 * exact.abs().max(1e-300);
        assert!(
            lo <= exact + tol && exact <= hi + tol,
            "{lo} ≤ {exact} ≤ {hi}"
        );
        assert!(clo <= lo + tol && hi <= chi + tol, "refined inside coarse");
        // Equal counts: the refined gap is the coarse gap over B (up to rounding).
        assert!(hi - lo <= (chi - clo) / 10.0 * (1.0 + 1e-9) + tol, "gap");
    }
    // Fewer than 20 samples: no refined stage.
    let small = MesScore::new(vec![1.0; 19]);
    assert!(small
        .refined_bounds(0.0, 1.0, &small.refine_prep())
        .is_none());
}

#[test]
fn pruned_scoring_with_k_100_keeps_the_argmax_and_only_bounds_the_rest() {
    // Two members, K = 100 each: both bound stages active.
    let (a, b) = (
        random_gp(41, 40, 3, 0.3, 1e-3),
        random_gp(42, 40, 3, 0.2, 1e-2),
    );
    let ensemble = Ensemble::new(vec![&a, &b], VarianceMode::Noisy).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let samples: Vec<Vec<f64>> = (0..2)
        .map(|_| {
            (0..100)
                .map(|_| 3.5 - 0.3 * (-rng.random::<f64>().ln()).ln())
                .collect()
        })
        .collect();
    let acq = mes(ensemble, samples).unwrap();
    let xs = random_points(44, 4000, 3);
    let exact = acq.values_many(xs.as_ref()).unwrap();
    let best = argmax(&exact);
    for top in [1, 4] {
        let fast = acq.values_many_top(xs.as_ref(), top).unwrap();
        assert_eq!(argmax(&fast), best, "top {top}");
        let mut sorted = exact.clone();
        sorted.sort_by(|p, q| q.total_cmp(p));
        let kth = sorted[top - 1];
        let mut pruned = 0;
        for (i, (&f, &e)) in fast.iter().zip(&exact).enumerate() {
            if f != e {
                pruned += 1;
                assert!(f >= e - 1e-12 && f < kth, "{i}: {f} vs {e}, kth {kth}");
            }
        }
        assert!(pruned > exact.len() / 2, "only {pruned} pruned");
    }
}

#[test]
fn pruned_scoring_keeps_the_exhaustive_argmax_among_near_ties() {
    // E1-like posteriors (SE, ℓ = 0.0625, s² = 5, three observations in 3-D): most of 2000
    // candidates lie far from the data, where (μ, σ) equal the prior's to ~1e-14 (near-ties
    // that no max-value bound separates); plus exact duplicates of candidates. K = 100
    // Gumbel-like samples, floored like MES-G's (many equal samples). The pruned scoring must
    // keep the argmax of the exhaustive exact values (first index on ties, as the optimiser's
    // stable sort), with the top values exact and everything else a bound below them.
    for seed in 0..6u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(900 + seed);
        let n = 1 + seed as usize;
        let x = Mat::from_fn(n, 3, |_, _| rng.random::<f64>());
        let y: Vec<f64> = (0..n).map(|_| 2.0 * rng.random::<f64>()).collect();
        let kernel = SeArd::isotropic(5.0, 0.0625, 3).unwrap();
        let gp = ExactGp::fit(kernel, x.as_ref(), &y, 1e-4, FitOptions::default()).unwrap();
        let y_max = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let samples: Vec<f64> = (0..100)
            .map(|_| {
                let r: f64 = rng.random::<f64>().max(1e-300);
                (4.0 - 0.8 * (-r.ln()).ln()).max(y_max + 0.1)
            })
            .collect();
        let m = 2000;
        let pts = random_points(910 + seed, m, 3);
        // Every fifth candidate repeats an earlier one exactly.
        let xs = Mat::from_fn(m, 3, |i, j| {
            if i % 5 == 4 {
                pts[(i / 2, j)]
            } else {
                pts[(i, j)]
            }
        });
        let acq = mes(Ensemble::single(&gp, VarianceMode::Noisy), vec![samples]).unwrap();
        let exact = acq.values_many(xs.as_ref()).unwrap();
        let fast = acq.values_many_top(xs.as_ref(), 1).unwrap();
        let best = argmax(&exact);
        assert_eq!(argmax(&fast), best, "seed {seed}");
        assert_eq!(fast[best].to_bits(), exact[best].to_bits());
        for (i, (&f, &e)) in fast.iter().zip(&exact).enumerate() {
            if f != e {
                assert!(f >= e - 1e-12 && f < exact[best], "{i}: {f} vs {e}");
            }
        }
    }
}

#[test]
fn batched_mes_bounds_equal_the_pointwise_bounds() {
    // MesScore::add_bounds_many (four candidates at a time) against the trait's default
    // loop over MesScore::bounds, bit for bit, on moments spread over both table tails.
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let rule = MesScore::new((0..37).map(|_| 1.0 + 3.0 * rng.random::<f64>()).collect());
    struct Pointwise<'a>(&'a MesScore);
    impl Score for Pointwise<'_> {
        fn score(&self, mean: f64, sd: f64) -> (f64, f64, f64) {
            self.0.score(mean, sd)
        }
        fn bounds(&self, mean: f64, sd: f64, prep: (f64, f64)) -> Option<(f64, f64)> {
            self.0.bounds(mean, sd, prep)
        }
        fn refined_bounds(&self, mean: f64, sd: f64, prep: &[f64]) -> Option<(f64, f64)> {
            self.0.refined_bounds(mean, sd, prep)
        }
    }
    let wide = MesScore::new((0..100).map(|_| 0.5 + 4.0 * rng.random::<f64>()).collect());
    let prep = rule.bound_prep();
    for m in [1usize, 3, 4, 7, 64, 65, 333] {
        let means: Vec<f64> = (0..m).map(|_| 8.0 * rng.random::<f64>() - 4.0).collect();
        let sds: Vec<f64> = (0..m)
            .map(|_| 10f64.powf(-3.0 + 4.0 * rng.random::<f64>()))
            .collect();
        let (mut lo, mut hi) = (vec![0.5; m], vec![0.25; m]);
        let (mut plo, mut phi) = (lo.clone(), hi.clone());
        rule.add_bounds_many(&means, &sds, prep, 0.5, &mut lo, &mut hi);
        Pointwise(&rule).add_bounds_many(&means, &sds, prep, 0.5, &mut plo, &mut phi);
        for c in 0..m {
            assert_eq!(lo[c].to_bits(), plo[c].to_bits(), "lower {c}");
            assert_eq!(hi[c].to_bits(), phi[c].to_bits(), "upper {c}");
        }
        // The refined upper bounds likewise (3 bins for K = 37, 10 for K = 100).
        for rule in [&rule, &wide] {
            let prep = rule.refine_prep();
            let (mut a, mut b) = (vec![0.125; m], vec![0.125; m]);
            assert!(rule.add_refined_upper_many(&means, &sds, &prep, 0.5, &mut a));
            assert!(Pointwise(rule).add_refined_upper_many(&means, &sds, &prep, 0.5, &mut b));
            for c in 0..m {
                assert_eq!(a[c].to_bits(), b[c].to_bits(), "refined upper {c}");
            }
        }
    }
    // No refined stage below K = 20, batched or not.
    let small = MesScore::new(vec![1.0; 19]);
    assert!(!small.add_refined_upper_many(&[0.0], &[1.0], &small.refine_prep(), 1.0, &mut [0.0]));
}

#[test]
fn mes_neutral_mean_radius_leaves_every_evaluation_unchanged() {
    // Inside the radius, value, score, bounds and refined bounds at μ equal those at μ = 0 bit
    // for bit; samples include powers of two (half-ulp spacing below them), negatives and
    // values of very different magnitudes, whose smallest sets the radius.
    let mut rng = ChaCha8Rng::seed_from_u64(61);
    for case in 0..6 {
        let mut samples: Vec<f64> = (0..100)
            .map(|_| (4.0 * rng.random::<f64>() - 1.0) * 10f64.powi(case - 2))
            .collect();
        samples[3] = 2.0;
        samples[7] = -0.5;
        samples[11] = 2f64.powi(-(case + 1));
        let rule = MesScore::new(samples);
        let radius = rule.neutral_mean_radius();
        let smallest = rule
            .samples()
            .iter()
            .fold(f64::INFINITY, |a, &y| a.min(y.abs()));
        assert!(
            radius > 0.0 && radius <= smallest * 2f64.powi(-54),
            "{radius}"
        );
        let (prep, refine) = (rule.bound_prep(), rule.refine_prep());
        for _ in 0..200 {
            let sd = 10f64.powf(-2.0 + 3.0 * rng.random::<f64>());
            let u: f64 = rng.random();
            let mean = match rng.random_range(0..4) {
                0 => radius * u,
                1 => -radius * u,
                2 => radius * (1.0 - f64::EPSILON),
                _ => -f64::MIN_POSITIVE * u,
            };
            assert!(mean.abs() < radius);
            let at = |m: f64| {
                let (v, a, b) = rule.score(m, sd);
                let (lo, hi) = rule.bounds(m, sd, prep).unwrap();
                let (rlo, rhi) = rule.refined_bounds(m, sd, &refine).unwrap();
                [rule.value(m, sd), v, a, b, lo, hi, rlo, rhi].map(f64::to_bits)
            };
            assert_eq!(at(mean), at(0.0), "case {case}: μ = {mean:e}, σ = {sd}");
        }
    }
    // A sample at 0: no radius.
    let rule = MesScore::new(vec![0.0, 1.0, 2.0]);
    assert_eq!(rule.neutral_mean_radius(), 0.0);
    // Other rules make no claim.
    assert_eq!(EiScore { theta: 1.0 }.neutral_mean_radius(), 0.0);
}

#[test]
fn pruned_scoring_matches_the_exhaustive_top_on_prior_like_candidates() {
    // E1-like posteriors with one to four observations: most candidates sit at the prior,
    // where the far-field values are shared (neutral radius) and near-tied; K = 100 and
    // K = 1 (bounds exact up to rounding), top 1 and 3. The pruned scoring's `top` best must
    // be those of the exhaustive exact values (same indices in the optimiser's stable order,
    // same bits), and every other entry a bound at least its exact value (to rounding) and
    // below the `top`-th best.
    for seed in 0..8u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(700 + seed);
        let n = 1 + (seed % 4) as usize;
        let x = Mat::from_fn(n, 3, |_, _| rng.random::<f64>());
        let y: Vec<f64> = (0..n).map(|_| 3.0 * rng.random::<f64>() - 1.0).collect();
        let kernel = SeArd::isotropic(5.0, 0.0625, 3).unwrap();
        let gp = ExactGp::fit(kernel, x.as_ref(), &y, 1e-4, FitOptions::default()).unwrap();
        let xs = random_points(710 + seed, 1500, 3);
        for k in [100usize, 1] {
            let samples: Vec<f64> = (0..k)
                .map(|_| 4.0 - 0.8 * (-rng.random::<f64>().max(1e-300).ln()).ln())
                .collect();
            let acq = mes(Ensemble::single(&gp, VarianceMode::Noisy), vec![samples]).unwrap();
            let exact = acq.values_many(xs.as_ref()).unwrap();
            let mut order: Vec<usize> = (0..exact.len()).collect();
            order.sort_by(|&i, &j| exact[j].total_cmp(&exact[i]));
            for top in [1usize, 3] {
                let fast = acq.values_many_top(xs.as_ref(), top).unwrap();
                let mut fast_order: Vec<usize> = (0..fast.len()).collect();
                fast_order.sort_by(|&i, &j| fast[j].total_cmp(&fast[i]));
                assert_eq!(
                    fast_order[..top],
                    order[..top],
                    "seed {seed} K {k} top {top}"
                );
                let kth = exact[order[top - 1]];
                for &i in &order[..top] {
                    assert_eq!(fast[i].to_bits(), exact[i].to_bits());
                }
                for (i, (&f, &e)) in fast.iter().zip(&exact).enumerate() {
                    if f.to_bits() != e.to_bits() {
                        assert!(f >= e - 1e-12 && f < kth, "{i}: {f} vs {e}, kth {kth}");
                    }
                }
            }
        }
    }
}

/// `MesScore` keeps its samples in the given order (its sum order) and serialises as
/// `{"samples": [...]}`; a parsed rule equals the original (its evaluation order rebuilt) and
/// scores bit for bit alike, against the scalar sum of `fast_mes_g` in sample order.
#[test]
fn mes_score_round_trips_through_json_and_sums_in_sample_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    for k in [1usize, 2, 7, 100, 300] {
        let samples: Vec<f64> = (0..k).map(|_| 1.0 + 3.0 * rng.random::<f64>()).collect();
        let rule = MesScore::new(samples.clone());
        assert_eq!(rule.samples(), samples.as_slice());
        let json = serde_json::to_string(&rule).unwrap();
        let plain = serde_json::to_string(&serde_json::json!({ "samples": samples })).unwrap();
        assert_eq!(json, plain);
        let back: MesScore = serde_json::from_str(&json).unwrap();
        assert_eq!(back, rule);
        for _ in 0..20 {
            let (mean, sd) = (4.0 * rng.random::<f64>(), 0.05 + rng.random::<f64>());
            let inv_sd = 1.0 / sd;
            let scalar: f64 = samples
                .iter()
                .map(|&y| scores::fast_mes_g((y - mean) * inv_sd))
                .sum::<f64>()
                / k as f64;
            assert_eq!(rule.value(mean, sd).to_bits(), scalar.to_bits(), "K = {k}");
            assert_eq!(back.score(mean, sd), rule.score(mean, sd));
        }
    }
}
