use super::samplers::component_cdf;
use super::*;
use crate::acquisition::{m_hat, MHatOptions, MesScore, TargetScore};
use gp_core::kernel::Additive;
use gp_core::{AdditiveGp, FitOptions, SeArd};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const GROUPS: [&[usize]; 3] = [&[0, 2], &[1], &[3]];

fn kernel() -> Additive<SeArd> {
    let groups: Vec<Vec<usize>> = GROUPS.iter().map(|g| g.to_vec()).collect();
    let comps = groups
        .iter()
        .map(|g| SeArd::isotropic(1.0, 0.3, g.len()).unwrap())
        .collect();
    Additive::new(groups, comps).unwrap()
}

/// `f(x) = −2 Σ_m ‖x_{A_m} − c_{A_m}‖²`, maximum 0 at `c`.
fn objective(x: &[f64]) -> f64 {
    let c = [0.3, 0.8, 0.6, 0.2];
    -2.0 * x.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum::<f64>()
}

fn fit(x: &[Vec<f64>], y: &[f64]) -> AdditiveGp<SeArd> {
    let xm = Mat::from_fn(x.len(), 4, |i, j| x[i][j]);
    AdditiveGp::fit(
        kernel(),
        xm.as_ref(),
        y,
        vec![1e-4; 3],
        FitOptions::default(),
    )
    .unwrap()
}

fn random_data(seed: u64, n: usize) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..4).map(|_| rng.random()).collect())
        .collect();
    let y = x.iter().map(|p| objective(p)).collect();
    (x, y)
}

#[test]
fn component_gradients_match_finite_differences() {
    let (x, y) = random_data(1, 12);
    let gp = fit(&x, &y);
    for mode in [VarianceMode::Noisy, VarianceMode::Latent] {
        for m in 0..3 {
            let component = Component::new(&gp, m, mode).unwrap();
            let d = component.dim();
            let rules: Vec<Box<dyn Acquisition>> = vec![
                Box::new(ComponentAcquisition {
                    component,
                    rule: UcbScore { lambda: 1.7 },
                }),
                Box::new(ComponentAcquisition {
                    component,
                    rule: TargetScore { theta: 0.4 },
                }),
                Box::new(ComponentAcquisition {
                    component,
                    rule: MesScore::new(vec![0.3, 1.0]),
                }),
            ];
            for acq in &rules {
                let p: Vec<f64> = (0..d).map(|j| 0.23 + 0.31 * j as f64).collect();
                let mut g = vec![0.0; d];
                let v = acq.value_grad(&p, &mut g).unwrap();
                assert!((v - acq.value(&p).unwrap()).abs() < 1e-12);
                for j in 0..d {
                    let h = 1e-6;
                    let (mut a, mut b) = (p.clone(), p.clone());
                    a[j] += h;
                    b[j] -= h;
                    let fd = (acq.value(&a).unwrap() - acq.value(&b).unwrap()) / (2.0 * h);
                    assert!(
                        (fd - g[j]).abs() < 2e-5 * (1e-3 + fd.abs()),
                        "group {m} {mode:?}: {fd} vs {}",
                        g[j]
                    );
                }
            }
        }
    }
    assert!(Component::new(&gp, 3, VarianceMode::Noisy).is_err());
}

#[test]
fn add_ucb_weight_matches_kandasamy() {
    assert!((add_ucb_lambda(2, 3).unwrap() - (2.0 * 6f64.ln() / 5.0).sqrt()).abs() < 1e-15);
    assert!(add_ucb_lambda(0, 3).is_err() && add_ucb_lambda(1, 0).is_err());
}

#[test]
fn group_samplers_respect_floor_and_quartiles() {
    let (x, y) = random_data(2, 10);
    let gp = fit(&x, &y);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for m in 0..3 {
        let component = Component::new(&gp, m, VarianceMode::Noisy).unwrap();
        let cands = Mat::from_fn(2000, component.dim(), |_, _| rng.random::<f64>());
        let cdf = component_cdf(&component, cands.as_ref()).unwrap();
        let noise = gp.component_noise_var(m).unwrap();
        let floor = cdf.max_mean() + 5.0 * noise;
        for sampler in [GroupSampler::Gumbel, GroupSampler::ExactCdf] {
            let s = AddGumbelSampler {
                sampler,
                ..Default::default()
            };
            let v = s.sample(&cdf, noise, 500, &mut rng).unwrap();
            assert!(v.iter().all(|&z| z >= floor && z.is_finite()));
            if sampler == GroupSampler::ExactCdf {
                // Exact draws: about half lie above the mean-field median.
                let med = cdf.quantile(0.5, 1e-9).unwrap();
                let above = v.iter().filter(|&&z| z > med).count() as f64 / 500.0;
                assert!((above - 0.5).abs() < 0.1 || med < floor, "{above}");
            }
        }
        if let Some(fit) = AddGumbelSampler::default().fit(&cdf).unwrap() {
            // The [C] tolerance is 0.1 in F̂.
            let q25 = fit.a - fit.b * 4f64.ln().ln();
            assert!(
                (cdf.cdf(q25) - 0.25).abs() < 0.1 + 1e-9,
                "group {m}: {}",
                cdf.cdf(q25)
            );
        }
        let est = add_est_target(&cdf, &MHatOptions::default()).unwrap();
        assert!(
            est >= cdf.max_mean(),
            "Add-EST target {est} below max μ {}",
            cdf.max_mean()
        );
        assert!(
            est <= m_hat(&cdf, cdf.max_mean() - 100.0, &MHatOptions::default()).unwrap() + 1e-9
        );
        assert!(AddGumbelSampler::default()
            .sample(&cdf, noise, 0, &mut rng)
            .is_err());
    }
}

#[test]
fn add_rff_samples_exceed_component_means() {
    let (x, y) = random_data(4, 15);
    let gp = fit(&x, &y);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let sampler = AddRffSampler {
        n_features_total: 1500,
        optimizer: AcqOptimizerConfig {
            n_random: 500,
            ..Default::default()
        },
    };
    let k = 12;
    let s = sampler.sample(&gp, k, &mut rng).unwrap();
    assert_eq!(s.len(), 3);
    for (m, samples) in s.iter().enumerate() {
        assert_eq!(samples.len(), k);
        let component = Component::new(&gp, m, VarianceMode::Latent).unwrap();
        let cands = Mat::from_fn(2000, component.dim(), |_, _| rng.random::<f64>());
        let (means, _) = component.moments_many(cands.as_ref()).unwrap();
        let max_mu = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mean = samples.iter().sum::<f64>() / k as f64;
        // E[max f^{(m)}] ≥ max E[f^{(m)}] (up to the RFF approximation).
        assert!(
            mean >= max_mu - 0.05,
            "group {m}: mean sample max {mean} < max μ {max_mu}"
        );
    }
    assert!(sampler.sample(&gp, 0, &mut rng).is_err());
}

#[test]
fn add_gp_loops_find_the_optimum_of_an_additive_function() {
    for method in 0..4 {
        let (mut x, mut y) = random_data(10 + method, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(method);
        let cfg = AcqOptimizerConfig {
            n_random: 1000,
            ..Default::default()
        };
        for t in 1..=30 {
            let gp = fit(&x, &y);
            let xm = Mat::from_fn(x.len(), 4, |i, j| x[i][j]);
            let next = match method {
                0 => select_per_group(
                    &gp,
                    add_ucb_rules(&gp, t).unwrap(),
                    VarianceMode::Noisy,
                    xm.as_ref(),
                    &cfg,
                    &mut rng,
                ),
                1 | 2 => {
                    let mut rules = Vec::new();
                    let mut targets = Vec::new();
                    for m in 0..3 {
                        let c = Component::new(&gp, m, VarianceMode::Noisy).unwrap();
                        let cands = Mat::from_fn(1000, c.dim(), |_, _| rng.random::<f64>());
                        let cdf = component_cdf(&c, cands.as_ref()).unwrap();
                        if method == 1 {
                            let noise = gp.component_noise_var(m).unwrap();
                            rules.push(MesScore::new(
                                AddGumbelSampler::default()
                                    .sample(&cdf, noise, 1, &mut rng)
                                    .unwrap(),
                            ));
                        } else {
                            targets.push(TargetScore {
                                theta: add_est_target(&cdf, &MHatOptions::default()).unwrap(),
                            });
                        }
                    }
                    if method == 1 {
                        select_per_group(
                            &gp,
                            rules,
                            VarianceMode::Noisy,
                            xm.as_ref(),
                            &cfg,
                            &mut rng,
                        )
                    } else {
                        select_per_group(
                            &gp,
                            targets,
                            VarianceMode::Noisy,
                            xm.as_ref(),
                            &cfg,
                            &mut rng,
                        )
                    }
                }
                _ => {
                    let s = AddRffSampler {
                        n_features_total: 600,
                        optimizer: AcqOptimizerConfig {
                            n_random: 300,
                            ..Default::default()
                        },
                    }
                    .sample(&gp, 1, &mut rng)
                    .unwrap();
                    let rules = s.into_iter().map(MesScore::new).collect();
                    select_per_group(&gp, rules, VarianceMode::Noisy, xm.as_ref(), &cfg, &mut rng)
                }
            }
            .unwrap();
            assert!(next.iter().all(|v| (0.0..=1.0).contains(v)));
            y.push(objective(&next));
            x.push(next);
        }
        let best = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // Baseline: the mean best of random search with the same budget (34 points) over 50
        // seeds; the objective's range on the cube is about 4.3, so −0.1 is within 2.5% of it.
        let random_best = (0..50)
            .map(|s| {
                random_data(1000 + s, y.len())
                    .1
                    .into_iter()
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .sum::<f64>()
            / 50.0;
        assert!(
            best > -0.1 && best > random_best,
            "method {method}: best {best} after 30 iterations (random search {random_best})"
        );
    }
}
