//! The SVGP's kernel hyper-parameter learning (ch. 8 §7, BO-SVI / BO-Add-SVI): the analytic
//! gradient of the bound with respect to the log-parameters against central finite
//! differences of the bound (full batch and the minibatch estimator, whose expectation over
//! minibatches is the full bound), and momentum SGD with natural-gradient steps raising the
//! bound and recovering the parameters of data drawn from a known GP; the same for the
//! inducing inputs (gradient against central differences, `set_inducing`'s checks, and
//! full-batch SGD moving them above the fixed-input fit from the same start).

use ebo_ensemble::laplace::AdditiveLaplace;
use ebo_ensemble::svgp::Momentum;
use ebo_ensemble::{BatchOptimizer, GroupNorm, Svgp, SviConfig, SviOptimizer};
use faer::Mat;
use gp_core::Kernel;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn data(n: usize, d: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
        .collect();
    let y = x
        .iter()
        .map(|p| (3.0 * p[0]).sin() + p[1] * p[1] - p[2] + 0.1 * (rng.random::<f64>() - 0.5))
        .collect();
    (x, y)
}

/// A model with a generic `q(u)` (neither the prior nor the optimum).
fn model(norm: GroupNorm, x: &[Vec<f64>], y: &[f64]) -> Svgp {
    let mut k = AdditiveLaplace::new(&[0, 1, 0], &[3, 4, 2], norm);
    k.rates = vec![3.3, 4.1, 1.7];
    let mut gp = Svgp::with_signal(k, 1.3, x[..12].to_vec(), 0.05).unwrap();
    let xr: Vec<&[f64]> = x[5..25].iter().map(|v| v.as_slice()).collect();
    gp.natural_step(&xr, &y[5..25], 60, 0.6).unwrap();
    gp
}

fn fd_grad(gp: &Svgp, f: &dyn Fn(&Svgp) -> f64) -> Vec<f64> {
    let p0 = gp.log_params();
    let h = 1e-5;
    (0..p0.len())
        .map(|k| {
            let mut g = gp.clone();
            let mut p = p0.clone();
            p[k] += h;
            g.set_log_params(&p).unwrap();
            let up = f(&g);
            p[k] -= 2.0 * h;
            g.set_log_params(&p).unwrap();
            let dn = f(&g);
            (up - dn) / (2.0 * h)
        })
        .collect()
}

fn assert_close(a: &[f64], b: &[f64], rel: f64, what: &str) {
    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= rel * scale,
            "{what}: parameter {k}: analytic {x} vs reference {y} (all {a:?} vs {b:?})"
        );
    }
}

#[test]
fn full_batch_gradient_matches_finite_differences_of_the_bound() {
    let (x, y) = data(40, 3, 1);
    let xr: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    for norm in [GroupNorm::L1, GroupNorm::L2] {
        let gp = model(norm, &x, &y);
        let (value, grad) = gp.elbo_grad(&xr, &y, x.len()).unwrap();
        let elbo = gp.elbo(&x, &y).unwrap();
        assert!(
            (value - elbo).abs() < 1e-9 * elbo.abs().max(1.0),
            "{value} vs {elbo}"
        );
        let fd = fd_grad(&gp, &|g| g.elbo(&x, &y).unwrap());
        assert_close(&grad, &fd, 1e-5, &format!("{norm:?}"));
        assert!(
            grad.iter().all(|g| g.abs() > 1e-6),
            "every parameter matters: {grad:?}"
        );
    }
}

#[test]
fn minibatch_estimator_is_unbiased_and_its_gradient_matches_finite_differences() {
    let (x, y) = data(40, 3, 2);
    let n = x.len();
    let gp = model(GroupNorm::L1, &x, &y);
    // The estimator of one minibatch, as a function of the log-parameters.
    let idx: Vec<usize> = vec![3, 17, 17, 29, 0, 38, 11, 5];
    let xb: Vec<Vec<f64>> = idx.iter().map(|&i| x[i].clone()).collect();
    let yb: Vec<f64> = idx.iter().map(|&i| y[i]).collect();
    let xbr: Vec<&[f64]> = xb.iter().map(|v| v.as_slice()).collect();
    let (v, g) = gp.elbo_grad(&xbr, &yb, n).unwrap();
    let est = gp.elbo_estimate(&xb, &yb, n).unwrap();
    assert!((v - est).abs() < 1e-9 * est.abs().max(1.0), "{v} vs {est}");
    let fd = fd_grad(&gp, &|m| m.elbo_estimate(&xb, &yb, n).unwrap());
    assert_close(&g, &fd, 1e-5, "minibatch");
    // Expectation over uniform minibatches: averaging over the 5 batches of a partition
    // gives exactly the full bound and its gradient ...
    let xr: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    let (full_v, full_g) = gp.elbo_grad(&xr, &y, n).unwrap();
    let full_fd = fd_grad(&gp, &|m| m.elbo(&x, &y).unwrap());
    let (mut av, mut ag) = (0.0, vec![0.0; full_g.len()]);
    for chunk in xr.chunks(8).zip(y.chunks(8)) {
        let (v, g) = gp.elbo_grad(chunk.0, chunk.1, n).unwrap();
        av += v / 5.0;
        for (a, b) in ag.iter_mut().zip(&g) {
            *a += b / 5.0;
        }
    }
    assert!((av - full_v).abs() < 1e-9 * full_v.abs());
    assert_close(&ag, &full_fd, 1e-5, "partition average");
    // ... and the Monte Carlo mean over random minibatches (with replacement) lies within
    // 4 standard errors of the finite-difference gradient of the full bound.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let reps = 400;
    let p = full_g.len();
    let (mut s1, mut s2) = (vec![0.0; p], vec![0.0; p]);
    for _ in 0..reps {
        let ids: Vec<usize> = (0..8).map(|_| rng.random_range(0..n)).collect();
        let xb: Vec<&[f64]> = ids.iter().map(|&i| x[i].as_slice()).collect();
        let yb: Vec<f64> = ids.iter().map(|&i| y[i]).collect();
        let (_, g) = gp.elbo_grad(&xb, &yb, n).unwrap();
        for k in 0..p {
            s1[k] += g[k];
            s2[k] += g[k] * g[k];
        }
    }
    for k in 0..p {
        let mean = s1[k] / reps as f64;
        let se = ((s2[k] / reps as f64 - mean * mean) / reps as f64).sqrt();
        assert!(
            (mean - full_fd[k]).abs() < 4.0 * se + 1e-9,
            "parameter {k}: MC mean {mean} ± {se} vs {}",
            full_fd[k]
        );
    }
}

/// `n` inputs in `[0, 1]^d` and a draw of `f ~ GP(0, s² κ)` plus `N(0, σ²)` noise.
fn gp_draw(
    kernel: &AdditiveLaplace,
    s2: f64,
    noise: f64,
    n: usize,
    seed: u64,
) -> (Vec<Vec<f64>>, Vec<f64>) {
    let d = kernel.rates.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
        .collect();
    // Plain Cholesky of K + 1e-10 I.
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = s2 * kernel.eval(&x[i], &x[j]) + if i == j { 1e-10 } else { 0.0 };
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = if i == j { s.sqrt() } else { s / l[j * n + j] };
        }
    }
    let e: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
    let y = (0..n)
        .map(|i| {
            let f: f64 = (0..=i).map(|k| l[i * n + k] * e[k]).sum();
            let eps: f64 = StandardNormal.sample(&mut rng);
            f + noise.sqrt() * eps
        })
        .collect();
    (x, y)
}

/// 1-D data from `GP(0, s² e^{−k|Δ|})` at 80 distinct inputs with 4 noisy replicates each:
/// the replicates pin the noise down, and with the inducing inputs at the 80 distinct inputs
/// the bound's maximum is the exact evidence (no sparse-approximation bias).
fn replicated_draw(seed: u64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<f64>) {
    let truth = AdditiveLaplace::new(&[0], &[10], GroupNorm::L1);
    let (xd, fd) = gp_draw(&truth, 1.0, 1e-12, 80, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for (xi, fi) in xd.iter().zip(&fd) {
        for _ in 0..4 {
            x.push(xi.clone());
            let e: f64 = StandardNormal.sample(&mut rng);
            y.push(fi + 0.2 * e);
        }
    }
    (xd, x, y)
}

#[test]
fn sgd_raises_the_bound_and_recovers_planted_parameters() {
    // Planted: rate k = 10, s² = 1, σ² = 0.04. On a bounded 1-D domain only the product s²k
    // of the exponential kernel is consistently estimable (the "microergodic" parameter), so
    // that is what is checked, with σ²; both also against the exact GP's type-II ML optimum
    // (gp-core's L-BFGS fit of the same kernel, an independent implementation).
    for seed in [11u64, 41] {
        let (xd, x, y) = replicated_draw(seed);
        let n = x.len();
        let xm = Mat::from_fn(n, 1, |i, j| x[i][j]);
        let exact = gp_core::fit::fit_ml2(
            gp_core::Laplace::new(1.0, vec![5.0]).unwrap(),
            xm.as_ref(),
            &y,
            0.1,
            gp_core::FitOptions::default(),
            &gp_core::fit::Ml2Options {
                restarts: 3,
                ..Default::default()
            },
        )
        .unwrap();
        let ep = exact.kernel().log_params();
        let (ml_prod, ml_noise) = ((ep[0] + ep[1]).exp(), exact.noise_var());
        let ml_lml = exact.log_marginal_likelihood();
        // Start far away: k = 30, s² = 0.5, σ² = 0.25.
        let start = AdditiveLaplace::new(&[0], &[30], GroupNorm::L1);
        let mut gp = Svgp::with_signal(start, 0.5, xd.clone(), 0.25).unwrap();
        let before = gp.elbo(&x, &y).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut mom = Momentum::new(0.1, 0.9);
        for _ in 0..300 {
            let ids: Vec<usize> = (0..100).map(|_| rng.random_range(0..n)).collect();
            let xb: Vec<&[f64]> = ids.iter().map(|&i| x[i].as_slice()).collect();
            let yb: Vec<f64> = ids.iter().map(|&i| y[i]).collect();
            gp.svi_step(&xb, &yb, n, 0.1, Some(&mut mom), None).unwrap();
        }
        let after = gp.elbo(&x, &y).unwrap();
        let prod = gp.kernel().rates[0] * gp.signal_var();
        let noise = gp.noise_var();
        let msg = format!(
            "seed {seed}: bound {before} -> {after} (exact max {ml_lml}); s²k {prod} (ML \
             {ml_prod}, true 10); σ² {noise} (ML {ml_noise}, true 0.04)"
        );
        assert!(after > before + 100.0, "{msg}");
        // A bound: never above the exact evidence's maximum, and close to it.
        assert!(after <= ml_lml + 1e-6 && after > ml_lml - 10.0, "{msg}");
        assert!((noise / ml_noise).ln().abs() < 0.2, "{msg}");
        assert!((prod / ml_prod).ln().abs() < 0.2, "{msg}");
        assert!((noise / 0.04).ln().abs() < 0.3, "{msg}");
        assert!((prod / 10.0).ln().abs() < 0.3, "{msg}");
    }
}

#[test]
fn svi_optimizers_learn_the_noise_and_keep_it_for_the_next_step() {
    // f(x) = sin(6 x0) + x1 on [0,1]^3 with noise sd 0.1; the configured σ starts at 0.5.
    for additive in [false, true] {
        let mut cfg = SviConfig::new(additive, 0.5, 2.0);
        cfg.n_inducing = 40;
        cfg.iterations = 150;
        cfg.inner_iterations = 150;
        cfg.outer_loops = 2;
        cfg.opt_n = 50;
        cfg.local_max_evals = 10;
        cfg.eval_points = 200;
        let mut o = SviOptimizer::new(vec![(0.0, 1.0); 3], cfg.clone()).unwrap();
        let start = o.log_params();
        assert!((start[4] - 0.25f64.ln()).abs() < 1e-12);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..300 {
            let p: Vec<f64> = (0..3).map(|_| rng.random::<f64>()).collect();
            let e: f64 = StandardNormal.sample(&mut rng);
            o.tell(&p, (6.0 * p[0]).sin() + p[1] + 0.1 * e).unwrap();
        }
        let b = o.ask(4).unwrap();
        assert_eq!(b.len(), 4);
        // σ² in the units of y: the model's times sd².
        let sd = o.y_scaling().1;
        let noise = o.log_params()[4].exp() * sd * sd;
        assert!(
            noise < 0.25 / 3.0,
            "additive {additive}: σ² {noise} from 0.25"
        );
        // Without learning the parameters stay put.
        cfg.learn_hyper = false;
        let mut fixed = SviOptimizer::new(vec![(0.0, 1.0); 3], cfg).unwrap();
        for (p, v) in [(vec![0.2, 0.3, 0.4], 1.0), (vec![0.7, 0.1, 0.9], 0.5)] {
            fixed.tell(&p, v).unwrap();
        }
        let before = fixed.log_params();
        fixed.ask(2).unwrap();
        assert_eq!(fixed.log_params(), before);
    }
}

#[test]
fn bad_svi_settings_are_errors() {
    let ok = SviConfig::new(false, 0.1, 1.0);
    let b = vec![(0.0, 1.0); 2];
    for bad in [
        SviConfig {
            hyper_step: 0.0,
            ..ok.clone()
        },
        SviConfig {
            momentum: 1.0,
            ..ok.clone()
        },
        SviConfig {
            signal_var: -1.0,
            ..ok.clone()
        },
        SviConfig {
            hyper_max_step: 0.0,
            ..ok.clone()
        },
        SviConfig {
            noise_sd: 0.0,
            ..ok.clone()
        },
        SviConfig {
            rate: Some(0.0),
            ..ok.clone()
        },
        SviConfig {
            step: 1.5,
            ..ok.clone()
        },
    ] {
        assert!(SviOptimizer::new(b.clone(), bad).is_err());
    }
    assert!(SviOptimizer::new(b, ok).is_ok());
    let (x, _) = data(5, 3, 1);
    let mut gp = Svgp::new(
        AdditiveLaplace::new(&[0, 0, 0], &[2, 2, 2], GroupNorm::L1),
        x,
        0.1,
    )
    .unwrap();
    assert!(gp.set_log_params(&[0.0; 4]).is_err(), "wrong length");
    assert!(gp.set_log_params(&[0.0, 0.0, f64::NAN, 0.0, 0.0]).is_err());
    assert!(gp.elbo_grad(&[], &[], 10).is_err());
}

#[test]
fn block_search_refines_the_best_random_point() {
    // One block over all dims (BO-SVI): with the same random points, the L-BFGS-B refinement
    // can only lower the first row's η, and here it does; every row lies in the unit cube.
    use ebo_ensemble::svgp::svgp_block_batch;
    let (x, y) = data(60, 3, 8);
    let k = AdditiveLaplace::new(&[0, 0, 0], &[3, 3, 3], GroupNorm::L2);
    let mut gp = Svgp::new(k, x.clone(), 0.01).unwrap();
    let xr: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    gp.natural_step(&xr, &y, y.len(), 1.0).unwrap();
    let f_star = 3.0;
    let run = |evals: usize| {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        svgp_block_batch(&gp, 6, f_star, 50, evals, &mut rng)
    };
    let (plain, refined) = (run(0), run(60));
    assert_eq!(refined.len(), 6);
    assert!(refined.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
    let e0 = gp.eta_many(&plain[..1], f_star)[0];
    let e1 = gp.eta_many(&refined[..1], f_star)[0];
    assert!(e1 < e0 - 1e-6, "refined η {e1} vs best random {e0}");
    // Rows 1.. of the best half are other good random points: none beats row 0.
    let etas = gp.eta_many(&refined, f_star);
    assert!(etas.iter().all(|&e| e >= e1 - 1e-12), "{etas:?}");
}

/// Inducing inputs away from every data point and from each other (the Laplace kernel has a
/// kink where two inputs share a coordinate), and a generic `q(u)`.
fn model_off_data(norm: GroupNorm, x: &[Vec<f64>], y: &[f64]) -> Svgp {
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let z: Vec<Vec<f64>> = (0..10)
        .map(|_| (0..3).map(|_| 0.05 + 0.9 * rng.random::<f64>()).collect())
        .collect();
    let mut k = AdditiveLaplace::new(&[0, 1, 0], &[3, 4, 2], norm);
    k.rates = vec![3.3, 4.1, 1.7];
    let mut gp = Svgp::with_signal(k, 1.3, z, 0.05).unwrap();
    let xr: Vec<&[f64]> = x[5..25].iter().map(|v| v.as_slice()).collect();
    gp.natural_step(&xr, &y[5..25], 60, 0.6).unwrap();
    gp
}

/// Central differences of `f` in every inducing coordinate (row-major `M × D`).
fn fd_inducing(gp: &Svgp, f: &dyn Fn(&Svgp) -> f64) -> Vec<f64> {
    let z0 = gp.inducing().to_vec();
    let h = 1e-6;
    let mut out = Vec::new();
    for j in 0..z0.len() {
        for c in 0..z0[j].len() {
            let mut g = gp.clone();
            let mut z = z0.clone();
            z[j][c] += h;
            g.set_inducing(z.clone()).unwrap();
            let up = f(&g);
            z[j][c] -= 2.0 * h;
            g.set_inducing(z).unwrap();
            let dn = f(&g);
            out.push((up - dn) / (2.0 * h));
        }
    }
    out
}

#[test]
fn inducing_gradient_matches_finite_differences_of_the_bound() {
    let (x, y) = data(40, 3, 1);
    let xr: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    for norm in [GroupNorm::L1, GroupNorm::L2] {
        let gp = model_off_data(norm, &x, &y);
        let (value, grad, gz) = gp.elbo_grad_inducing(&xr, &y, x.len()).unwrap();
        // The same bound and log-parameter gradient as `elbo_grad`.
        let (v2, g2) = gp.elbo_grad(&xr, &y, x.len()).unwrap();
        assert_eq!(value, v2);
        assert_eq!(grad, g2);
        let fd = fd_inducing(&gp, &|g| g.elbo(&x, &y).unwrap());
        assert_close(&gz, &fd, 1e-5, &format!("{norm:?} inducing, full batch"));
        assert!(
            gz.iter().filter(|g| g.abs() > 1e-6).count() > gz.len() / 2,
            "{norm:?}: most inducing coordinates matter: {gz:?}"
        );
        // A minibatch estimator (repeated index included).
        let idx = [3usize, 17, 17, 29, 0, 38, 11, 5];
        let xb: Vec<Vec<f64>> = idx.iter().map(|&i| x[i].clone()).collect();
        let yb: Vec<f64> = idx.iter().map(|&i| y[i]).collect();
        let xbr: Vec<&[f64]> = xb.iter().map(|v| v.as_slice()).collect();
        let (_, _, gzb) = gp.elbo_grad_inducing(&xbr, &yb, x.len()).unwrap();
        let fdb = fd_inducing(&gp, &|g| g.elbo_estimate(&xb, &yb, x.len()).unwrap());
        assert_close(&gzb, &fdb, 1e-5, &format!("{norm:?} inducing, minibatch"));
    }
}

#[test]
fn set_inducing_rejects_bad_input_and_keeps_the_model() {
    let (x, y) = data(40, 3, 2);
    let mut gp = model_off_data(GroupNorm::L1, &x, &y);
    let before = gp.elbo(&x, &y).unwrap();
    let z = gp.inducing().to_vec();
    let mut short = z.clone();
    short.pop();
    let err = gp.set_inducing(short).unwrap_err().to_string();
    assert!(err.contains("9 points given"), "{err}");
    let mut wrong_dim = z.clone();
    wrong_dim[2].push(0.5);
    assert!(gp.set_inducing(wrong_dim).is_err());
    let mut nan = z.clone();
    nan[4][1] = f64::NAN;
    let err = gp.set_inducing(nan).unwrap_err().to_string();
    assert!(err.contains("point 4") && err.contains("NaN"), "{err}");
    assert_eq!(gp.inducing(), z.as_slice());
    assert_eq!(gp.elbo(&x, &y).unwrap(), before);
}

#[test]
fn learning_inducing_inputs_raises_the_bound_above_fixed_inputs() {
    // Full batch, so both fits are deterministic: 10 inducing inputs bunched in one corner
    // cannot explain data spread over the cube; moving them must do better than the kernel
    // parameters alone from the same start.
    let (x, y) = data(60, 3, 5);
    let n = x.len();
    let xr: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let z: Vec<Vec<f64>> = (0..10)
        .map(|_| (0..3).map(|_| 0.2 * rng.random::<f64>()).collect())
        .collect();
    let fit = |learn_z: bool| {
        let mut k = AdditiveLaplace::new(&[0, 1, 2], &[2, 2, 2], GroupNorm::L1);
        k.rates = vec![2.0, 2.0, 2.0];
        let mut gp = Svgp::with_signal(k, 1.0, z.clone(), 0.1).unwrap();
        let mut mom = Momentum::new(0.1, 0.9);
        let mut mom_z = Momentum::new(0.1, 0.9);
        mom_z.max_step = 0.05;
        for _ in 0..300 {
            let zm = learn_z.then_some(&mut mom_z);
            gp.svi_step(&xr, &y, n, 0.5, Some(&mut mom), zm).unwrap();
        }
        gp
    };
    let fixed = fit(false);
    let learnt = fit(true);
    assert_eq!(fixed.inducing(), z.as_slice());
    assert!(learnt
        .inducing()
        .iter()
        .flatten()
        .all(|v| (0.0..=1.0).contains(v)));
    let largest = learnt
        .inducing()
        .iter()
        .flatten()
        .cloned()
        .fold(0.0, f64::max);
    let (b_fixed, b_learnt) = (fixed.elbo(&x, &y).unwrap(), learnt.elbo(&x, &y).unwrap());
    assert!(
        b_learnt > b_fixed + 1.0,
        "bound with learnt inputs {b_learnt} vs fixed {b_fixed}"
    );
    assert!(
        largest > 0.4,
        "the inputs left the corner: largest coordinate {largest}"
    );
}
