//! The sparse variational GP (ch. 8 §7) against the exact GP: with the inducing inputs at the
//! training inputs and `q(u)` at its optimum the bound equals the exact log marginal
//! likelihood and the predictions equal the exact GP's (Titsias 2009); with fewer inducing
//! points the prediction error shrinks as `M` grows; minibatch natural-gradient steps climb
//! the bound towards the optimum.

use ebo_ensemble::laplace::{AdditiveLaplace, LeafGp};
use ebo_ensemble::{BatchOptimizer, GroupNorm, Svgp, SviConfig, SviOptimizer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod checkpoint_common;
use checkpoint_common::{refuses, resume_is_exact, scratch, MidBatch};

fn data(n: usize, d: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
        .collect();
    let y = x
        .iter()
        .map(|p| (3.0 * p[0]).sin() + p[1] * p[1] + 0.05 * (rng.random::<f64>() - 0.5))
        .collect();
    (x, y)
}

fn kernel() -> AdditiveLaplace {
    AdditiveLaplace::new(&[0, 1, 0], &[3, 4, 2], GroupNorm::L1)
}

#[test]
fn full_inducing_set_recovers_the_exact_gp() {
    let (x, y) = data(25, 3, 1);
    let noise = 0.01;
    let exact = LeafGp::fit(x.concat(), 3, &y, kernel(), noise, false).unwrap();
    let mut gp = Svgp::new(kernel(), x.clone(), noise).unwrap();
    let xr: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    gp.natural_step(&xr, &y, y.len(), 1.0).unwrap();
    let elbo = gp.elbo(&x, &y).unwrap();
    let lml = exact.loglik();
    assert!(
        (elbo - lml).abs() <= 1e-5 * lml.abs().max(1.0),
        "ELBO {elbo} vs exact log marginal likelihood {lml}"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..20 {
        let p: Vec<f64> = (0..3).map(|_| rng.random::<f64>()).collect();
        let (mu, var) = gp.predict(&p);
        let (mu_e, sd_e) = exact.predict(&p);
        assert!((mu - mu_e).abs() < 1e-5, "mean {mu} vs {mu_e}");
        assert!(
            (var + noise - sd_e * sd_e).abs() < 1e-5,
            "var {var} vs {}",
            sd_e * sd_e - noise
        );
    }
    // The bound never exceeds the exact evidence, also before the optimum.
    let prior = Svgp::new(kernel(), x.clone(), noise).unwrap();
    assert!(prior.elbo(&x, &y).unwrap() < lml);
}

#[test]
fn prediction_error_shrinks_with_more_inducing_points() {
    let (x, y) = data(60, 3, 2);
    let noise = 0.01;
    let exact = LeafGp::fit(x.concat(), 3, &y, kernel(), noise, false).unwrap();
    let (test, _) = data(40, 3, 3);
    let xr: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    let err = |m: usize| {
        let mut gp = Svgp::new(kernel(), x[..m].to_vec(), noise).unwrap();
        gp.natural_step(&xr, &y, y.len(), 1.0).unwrap();
        let e: f64 = test
            .iter()
            .map(|p| (gp.predict(p).0 - exact.predict(p).0).powi(2))
            .sum();
        (e / test.len() as f64).sqrt()
    };
    let (e5, e20, e60) = (err(5), err(20), err(60));
    assert!(e20 < e5 && e60 < e20, "rmse {e5} {e20} {e60}");
    assert!(e60 < 1e-5);
}

#[test]
fn minibatch_natural_gradient_climbs_to_the_optimum() {
    let (x, y) = data(80, 3, 4);
    let noise = 0.01;
    let z = x[..30].to_vec();
    let xr: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
    let mut opt = Svgp::new(kernel(), z.clone(), noise).unwrap();
    opt.natural_step(&xr, &y, y.len(), 1.0).unwrap();
    let best = opt.elbo(&x, &y).unwrap();
    let mut gp = Svgp::new(kernel(), z, noise).unwrap();
    let start = gp.elbo(&x, &y).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..300 {
        let idx: Vec<usize> = (0..20).map(|_| rng.random_range(0..80)).collect();
        let xb: Vec<&[f64]> = idx.iter().map(|&i| x[i].as_slice()).collect();
        let yb: Vec<f64> = idx.iter().map(|&i| y[i]).collect();
        gp.natural_step(&xb, &yb, 80, 0.1).unwrap();
    }
    let end = gp.elbo(&x, &y).unwrap();
    assert!(
        end > start && end <= best + 1e-9,
        "start {start} end {end} best {best}"
    );
    assert!(
        best - end < 0.05 * (best - start),
        "end {end} too far from optimum {best}"
    );
}

#[test]
fn svi_optimizers_propose_batches_in_the_box() {
    for additive in [false, true] {
        let mut cfg = SviConfig::new(additive, 0.1, 2.0);
        cfg.n_inducing = 20;
        cfg.iterations = 20;
        cfg.inner_iterations = 10;
        cfg.opt_n = 50;
        let bounds = vec![(-1.0, 2.0); 4];
        let mut o = SviOptimizer::new(bounds.clone(), cfg).unwrap();
        assert!(o.ask(0).is_err());
        let (x, _) = data(40, 4, 6);
        for p in &x {
            let q: Vec<f64> = p.iter().map(|v| -1.0 + 3.0 * v).collect();
            o.tell(&q, -(q[0] - 1.0).powi(2)).unwrap();
        }
        let b = o.ask(7).unwrap();
        assert_eq!(b.len(), 7);
        assert!(b.iter().flatten().all(|v| (-1.0..=2.0).contains(v)));
        for p in &b {
            o.tell(p, -(p[0] - 1.0).powi(2)).unwrap();
        }
        assert_eq!(o.n_obs(), 47);
        assert!(o.tell(&b[0], f64::NAN).is_err());
    }
}

/// BO-SVI and BO-Add-SVI killed after 3 batches (two trained models, so the warm-started
/// log-parameters matter), and again in the middle of the 4th (2 of 4 points told), continue
/// with exactly the uninterrupted run's batches and final state; another minibatch size or box
/// is refused.
#[test]
fn svi_optimizers_resume_bit_for_bit_and_refuse_other_runs() {
    let dir = scratch("svi");
    let bounds = vec![(-1.0, 2.0); 3];
    let f = |x: &[f64]| -(x[0] - 1.0).powi(2) - 0.5 * (x[1] * x[2]).sin();
    for additive in [false, true] {
        let mut cfg = SviConfig::new(additive, 0.1, 2.0);
        cfg.n_inducing = 8;
        cfg.minibatch = 8;
        cfg.iterations = 15;
        cfg.outer_loops = 2;
        cfg.inner_iterations = 8;
        cfg.opt_n = 30;
        cfg.local_max_evals = 10;
        cfg.eval_points = 10;
        cfg.seed = 6;
        let make = || SviOptimizer::new(bounds.clone(), cfg.clone()).unwrap();
        resume_is_exact(&make, &f, 3, 2, 4, 2, MidBatch::AskAgain, &dir);
        let other = || {
            let mut c = cfg.clone();
            c.minibatch = 9;
            SviOptimizer::new(bounds.clone(), c).unwrap()
        };
        refuses(&make, &other, &f, 2, 4, "config.minibatch", &dir);
        let other_box = || SviOptimizer::new(vec![(-1.0, 2.0); 2], cfg.clone()).unwrap();
        refuses(&make, &other_box, &f, 2, 4, "bounds", &dir);
    }
    std::fs::remove_dir_all(&dir).ok();
}
