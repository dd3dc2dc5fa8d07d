//! GP-prior and additive-GP-prior draws (ch. 6 §7, ch. 8 §5.1–5.2): the reported maximum is not
//! beaten by dense random sampling or by independent multi-start local search, a seed names the
//! function, and the additive draw decomposes into its groups.

use bo_benchmarks::synthetic::draw_groups;
use bo_benchmarks::synthetic::prelude::*;
use faer::Mat;
use gp_core::optim::{multistart, LbfgsbOptions};
use gp_core::SeArd;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn uniform(n: usize, d: usize, seed: u64) -> Mat<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mat::from_fn(n, d, |_, _| rng.random::<f64>())
}

fn small_gp(d: usize) -> GpDrawConfig {
    GpDrawConfig {
        kernel: SeArd::isotropic(5.0, 0.1, d).unwrap(),
        // Few features keep the debug-build test fast; it is still a smooth random function.
        n_features: 200,
        noise_std: 0.01,
        search: MaxSearch {
            points_per_dim: if d == 1 { 1001 } else { 81 },
            n_refine: 20,
        },
    }
}

/// The maximum must beat 2·10⁴ random points and 30 independent local searches.
fn check_gp_max(draw: &GpPriorDraw) {
    let d = draw.dim();
    let f_max = draw.optimum().unwrap();
    let x_max = draw.optimizer().unwrap();
    assert!((draw.eval(&x_max).unwrap() - f_max).abs() < 1e-12);
    let vals = draw
        .sample()
        .value_many(uniform(20_000, d, 99).as_ref())
        .unwrap();
    let best = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(
        best <= f_max + 1e-9,
        "random point {best} beats f* = {f_max}"
    );
    let mut neg = |x: &[f64], g: &mut [f64]| {
        let v = draw.sample().value_grad(x, g).unwrap();
        g.iter_mut().for_each(|gi| *gi = -*gi);
        -v
    };
    let bounds = vec![(0.0, 1.0); d];
    let ls = multistart(&mut neg, &[], 30, &bounds, &LbfgsbOptions::default(), 5).unwrap();
    assert!(
        -ls.f <= f_max + 1e-9,
        "local search {} beats f* = {f_max}",
        -ls.f
    );
}

#[test]
fn gp_draw_1d_matches_a_dense_grid() {
    let draw = GpPriorDraw::new(&small_gp(1), 1).unwrap();
    check_gp_max(&draw);
    let n = 20_001;
    let xs = Mat::from_fn(n, 1, |i, _| i as f64 / (n - 1) as f64);
    let dense = draw.sample().value_many(xs.as_ref()).unwrap();
    let best = dense.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let f_max = draw.optimum().unwrap();
    // The dense grid (h = 5·10⁻⁵) is within O(h²) of the true maximum and never above it.
    assert!(
        best <= f_max + 1e-9 && f_max - best < 1e-5,
        "dense {best} vs f* {f_max}"
    );
}

#[test]
fn gp_draw_2d_and_3d_maxima_are_not_beaten() {
    for (d, seed) in [(2, 2), (2, 3), (3, 4)] {
        let mut cfg = small_gp(d);
        if d == 3 {
            cfg.search.points_per_dim = 41;
        }
        check_gp_max(&GpPriorDraw::new(&cfg, seed).unwrap());
    }
}

#[test]
fn gp_draw_seed_names_the_function() {
    let cfg = small_gp(2);
    let a = GpPriorDraw::new(&cfg, 7).unwrap();
    let b = GpPriorDraw::new(&cfg, 7).unwrap();
    let c = GpPriorDraw::new(&cfg, 8).unwrap();
    assert_eq!(a.sample().weights(), b.sample().weights());
    assert_eq!(a.optimum(), b.optimum());
    let x = [0.3, 0.6];
    assert_eq!(a.eval(&x).unwrap(), b.eval(&x).unwrap());
    assert_ne!(a.eval(&x).unwrap(), c.eval(&x).unwrap());
    // Same seed, same noise stream, same observation.
    let mut r1 = ChaCha8Rng::seed_from_u64(1);
    let mut r2 = ChaCha8Rng::seed_from_u64(1);
    assert_eq!(
        a.eval_noisy(&x, &mut r1).unwrap(),
        b.eval_noisy(&x, &mut r2).unwrap()
    );
}

/// The prior variance of the draw matches `s²` (Monte Carlo over seeds at a fixed point).
#[test]
fn gp_draw_has_the_prior_variance() {
    let cfg = GpDrawConfig {
        search: MaxSearch {
            points_per_dim: 2,
            n_refine: 1,
        },
        ..small_gp(2)
    };
    let n = 400;
    let v: Vec<f64> = (0..n)
        .map(|s| {
            GpPriorDraw::new(&cfg, s)
                .unwrap()
                .eval(&[0.4, 0.7])
                .unwrap()
        })
        .collect();
    let var = v.iter().map(|x| x * x).sum::<f64>() / n as f64;
    // E f² = s² = 5; SD of the estimate ≈ 5·sqrt(2/n) = 0.35: allow 4 SD.
    assert!((var - 5.0).abs() < 1.5, "prior variance {var}");
}

#[test]
fn gp_draw_bad_config_is_an_error() {
    let mut cfg = small_gp(2);
    cfg.n_features = 0;
    assert!(GpPriorDraw::new(&cfg, 0).is_err());
    let mut cfg = small_gp(2);
    cfg.search.points_per_dim = 1;
    assert!(GpPriorDraw::new(&cfg, 0).is_err());
    let mut cfg = small_gp(2);
    cfg.noise_std = -0.1;
    assert!(GpPriorDraw::new(&cfg, 0).is_err());
    assert!(GpPriorDraw::new(&small_gp(2), 0)
        .unwrap()
        .eval(&[1.5, 0.0])
        .is_err());
}

fn small_additive(d: usize) -> AdditiveDrawConfig {
    // Smaller than E5's (1000 support points, 2001/101/31 grids) to keep the test fast; the
    // grids still have spacing ≤ ℓ/2.
    AdditiveDrawConfig {
        n_support: 300,
        grid_points: [501, 51, 21, 11],
        ..AdditiveDrawConfig::ch6(d)
    }
}

#[test]
fn additive_draw_decomposes_into_its_groups() {
    let draw = AdditiveGpDraw::new(&small_additive(10), 3).unwrap();
    let groups = draw.groups().to_vec();
    assert!(groups.len() >= 4);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..20 {
        let x: Vec<f64> = (0..10).map(|_| rng.random()).collect();
        let sum: f64 = groups
            .iter()
            .enumerate()
            .map(|(m, g)| draw.component_value(m, &g.iter().map(|&i| x[i]).collect::<Vec<_>>()))
            .sum();
        assert!((draw.eval(&x).unwrap() - sum).abs() < 1e-9);
        // Moving only group m's coordinates changes f by exactly Δf^{(m)}.
        let m = rng.random_range(0..groups.len());
        let mut y = x.clone();
        for &i in &groups[m] {
            y[i] = rng.random();
        }
        let sub = |p: &[f64]| groups[m].iter().map(|&i| p[i]).collect::<Vec<_>>();
        let delta = draw.component_value(m, &sub(&y)) - draw.component_value(m, &sub(&x));
        let df = draw.eval(&y).unwrap() - draw.eval(&x).unwrap();
        assert!((df - delta).abs() < 1e-9, "group {m}: {df} vs {delta}");
    }
}

#[test]
fn additive_draw_maximum_is_per_group_and_not_beaten() {
    for (cfg, seed) in [
        (small_additive(10), 5),
        (
            AdditiveDrawConfig {
                grid_points: [501, 51, 21, 11],
                ..AdditiveDrawConfig::ebo_laplace(8, 200)
            },
            6,
        ),
    ] {
        let draw = AdditiveGpDraw::new(&cfg, seed).unwrap();
        let f_max = draw.optimum().unwrap();
        let x_max = draw.optimizer().unwrap();
        let sum: f64 = draw.component_max().iter().map(|c| c.value).sum();
        assert!((sum - f_max).abs() < 1e-9);
        assert!((draw.eval(&x_max).unwrap() - f_max).abs() < 1e-8);
        // Each component's maximum beats 5000 random points of its own cube.
        for (m, g) in draw.groups().iter().enumerate() {
            let pts = uniform(5000, g.len(), 8 + m as u64);
            let best = draw
                .component_values(m, pts.as_ref())
                .into_iter()
                .fold(f64::NEG_INFINITY, f64::max);
            let cm = draw.component_max()[m].value;
            assert!(best <= cm + 1e-9, "group {m}: random {best} beats {cm}");
        }
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        // And the full function beats random points of the whole cube.
        for _ in 0..500 {
            let p: Vec<f64> = (0..cfg.dim).map(|_| rng.random()).collect();
            assert!(draw.eval(&p).unwrap() <= f_max + 1e-9);
        }
    }
}

#[test]
fn additive_draw_seed_names_the_function() {
    let cfg = small_additive(6);
    let a = AdditiveGpDraw::new(&cfg, 1).unwrap();
    let b = AdditiveGpDraw::new(&cfg, 1).unwrap();
    let c = AdditiveGpDraw::new(&cfg, 2).unwrap();
    let x = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
    assert_eq!(a.groups(), b.groups());
    assert_eq!(a.eval(&x).unwrap(), b.eval(&x).unwrap());
    assert_eq!(a.optimum(), b.optimum());
    assert_ne!(a.eval(&x).unwrap(), c.eval(&x).unwrap());
}

/// Group sizes follow P(1) = 1/6, P(2) = 1/2, P(3) = 1/3 (ch. 6 §7) and the ch. 8 §5.2 rule
/// gives sizes 1..=4; both cover 0..d left to right.
#[test]
fn group_rules_have_the_specified_sizes() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut counts = [0usize; 3];
    let mut total = 0;
    for _ in 0..4000 {
        let groups = draw_groups(&GroupRule::UpToThree, 30, &mut rng);
        let flat: Vec<usize> = groups.concat();
        assert_eq!(flat, (0..30).collect::<Vec<_>>());
        // The first five groups end before d = 30, so their sizes are i.i.d. draws of the rule
        // (later ones are not: the truncation at d biases the sizes near the end).
        for g in &groups[..5] {
            counts[g.len() - 1] += 1;
            total += 1;
        }
    }
    let p: Vec<f64> = counts.iter().map(|&c| c as f64 / total as f64).collect();
    for (got, want) in p.iter().zip([1.0 / 6.0, 0.5, 1.0 / 3.0]) {
        // 20 000 sizes: standard error ≤ 0.0036; allow 4 of them.
        assert!((got - want).abs() < 0.015, "sizes {p:?}");
    }
    for _ in 0..200 {
        let groups = draw_groups(&GroupRule::UpToFour, 50, &mut rng);
        assert_eq!(groups.concat(), (0..50).collect::<Vec<_>>());
        assert!(groups.iter().all(|g| (1..=4).contains(&g.len())));
    }
}

#[test]
fn additive_draw_bad_config_is_an_error() {
    let mut cfg = small_additive(4);
    cfg.dim = 0;
    assert!(AdditiveGpDraw::new(&cfg, 0).is_err());
    let mut cfg = small_additive(4);
    cfg.groups = GroupRule::Fixed(vec![vec![0, 1], vec![1, 2, 3]]);
    assert!(AdditiveGpDraw::new(&cfg, 0).is_err());
    let mut cfg = small_additive(5);
    cfg.groups = GroupRule::Fixed(vec![vec![0, 1, 2, 3, 4]]);
    assert!(AdditiveGpDraw::new(&cfg, 0).is_err());
    let mut cfg = small_additive(4);
    cfg.n_refine = 0;
    assert!(AdditiveGpDraw::new(&cfg, 0).is_err());
}

/// The E1 setting itself (d = 3, D = 10⁴, 65³ grid); slow in debug builds, so opt-in.
#[test]
#[ignore]
fn gp_draw_thesis_3d() {
    let t = std::time::Instant::now();
    let draw = GpPriorDraw::new(&GpDrawConfig::thesis_3d().unwrap(), 0).unwrap();
    eprintln!("thesis_3d construction: {:?}", t.elapsed());
    check_gp_max(&draw);
}

#[test]
fn presets_follow_the_spec() {
    let c = AdditiveDrawConfig::ch6(20);
    assert_eq!(
        c.kernel,
        ComponentKernel::Se {
            signal_var: 5.0,
            lengthscale: 0.1
        }
    );
    assert_eq!(
        (c.n_support, c.value_noise_std, c.noise_std),
        (1000, 1.0, 0.0)
    );
    assert_eq!(c.support_diag, SupportDiag::PerGroup(1e-4));
    match AdditiveDrawConfig::ch8_skl(20).kernel {
        ComponentKernel::Se { lengthscale, .. } => {
            assert!((lengthscale.powi(-2) - 50.0).abs() < 1e-12)
        }
        k => panic!("{k:?}"),
    }
    let e = AdditiveDrawConfig::ebo_laplace(50, 1000);
    assert_eq!(e.kernel, ComponentKernel::Laplace { rate: 10.0 });
    assert_eq!(
        (e.support_diag, e.noise_std),
        (SupportDiag::Total(1e-4), 0.01)
    );
    let g = GpDrawConfig::thesis_3d().unwrap();
    assert_eq!(
        (g.kernel.signal_var, g.kernel.lengthscales.clone()),
        (5.0, vec![0.0625; 3])
    );
    assert_eq!((g.n_features, g.noise_std), (10_000, 0.01));
}
