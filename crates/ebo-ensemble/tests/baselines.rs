//! SKL, CEM and TuRBO-1.

use ebo_ensemble::baselines::fit_elite;
use ebo_ensemble::skl::add_ucb_weight;
use ebo_ensemble::{BatchOptimizer, Cem, CemConfig, SklConfig, SklOptimizer, Turbo, TurboConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod checkpoint_common;
use checkpoint_common::{refuses, resume_is_exact, scratch, MidBatch};

fn bowl(x: &[f64]) -> f64 {
    -x.iter()
        .enumerate()
        .map(|(j, v)| (v - 0.3 - 0.1 * j as f64).powi(2))
        .sum::<f64>()
}

fn drive(opt: &mut dyn BatchOptimizer, f: &dyn Fn(&[f64]) -> f64, iters: usize, b: usize) {
    for _ in 0..iters {
        for x in opt.ask(b).unwrap() {
            opt.tell(&x, f(&x)).unwrap();
        }
    }
}

fn random_best(d: usize, n: usize, f: &dyn Fn(&[f64]) -> f64, reps: usize) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    (0..reps)
        .map(|_| {
            (0..n)
                .map(|_| f(&(0..d).map(|_| rng.random::<f64>()).collect::<Vec<_>>()))
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .sum::<f64>()
        / reps as f64
}

#[test]
fn add_ucb_weight_follows_the_thesis_schedule() {
    assert!((add_ucb_weight(2, 5, 10) - (2.0 * 10f64.ln()).sqrt()).abs() < 1e-12);
    assert!((add_ucb_weight(3, 5, 20) - (3.0 * 10f64.ln() / 5.0).sqrt()).abs() < 1e-12);
}

#[test]
fn skl_learns_the_structure_and_beats_random_search() {
    // f = g(x0, x1) + h(x2) + h(x3) on [0,1]^4.
    let f = |x: &[f64]| -> f64 {
        (-((x[0] - 0.3).powi(2) + (x[1] - 0.7).powi(2)) * 8.0).exp() * 2.0
            + (-(x[2] - 0.5).powi(2) * 10.0).exp()
            + (-(x[3] - 0.2).powi(2) * 10.0).exp()
    };
    let mut cfg = SklConfig::new(4).unwrap();
    cfg.gibbs.sweeps = 20;
    cfg.gibbs.burn_in = 10;
    cfg.relearn_every = 10;
    cfg.n_init = 60;
    cfg.acq.n_random = 300;
    let mut opt = SklOptimizer::new(vec![(0.0, 1.0); 4], cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..60 {
        let x: Vec<f64> = (0..4).map(|_| rng.random()).collect();
        opt.tell(&x, f(&x)).unwrap();
    }
    drive(&mut opt, &f, 20, 1);
    let z = opt.state().z.clone().unwrap();
    assert_eq!(z[0], z[1], "{z:?}");
    assert_ne!(z[2], z[0], "{z:?}");
    assert_ne!(z[3], z[0], "{z:?}");
    let best = opt.best().unwrap().1;
    let rs = random_best(4, 80, &f, 20);
    assert!(best > rs, "SKL {best} vs random {rs}");
    assert!(best > 3.8, "max is 4: {best}");
    assert!(opt.ask(2).is_err(), "SKL is sequential");
}

#[test]
fn cem_fits_the_elite_and_converges_on_a_bowl() {
    let x = vec![
        vec![0.0, 0.0],
        vec![1.0, 1.0],
        vec![0.5, 0.0],
        vec![2.0, 2.0],
    ];
    let y = vec![3.0, 2.0, 1.0, 0.0];
    let (m, c) = fit_elite(&x, &y, 0.5, 1e-6);
    assert_eq!(m, vec![0.5, 0.5]);
    assert!((c[0] - 0.25 - 1e-6).abs() < 1e-12 && (c[1] - 0.25).abs() < 1e-12);
    let mut cem = Cem::new(
        vec![(0.0, 1.0); 3],
        CemConfig {
            seed: 3,
            ..CemConfig::default()
        },
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..200 {
        let x: Vec<f64> = (0..3).map(|_| rng.random()).collect();
        cem.tell(&x, bowl(&x)).unwrap();
    }
    drive(&mut cem, &bowl, 15, 30);
    let (mean, _) = cem.distribution().unwrap();
    for (j, v) in mean.iter().enumerate() {
        assert!((v - 0.3 - 0.1 * j as f64).abs() < 0.05, "mean {mean:?}");
    }
    assert!(cem.ask(0).is_err());
}

#[test]
fn turbo_improves_and_its_trust_region_shrinks_on_failures() {
    let mut t = Turbo::new(
        vec![(0.0, 1.0); 3],
        TurboConfig {
            seed: 4,
            n_candidates: Some(300),
            ..TurboConfig::default()
        },
    )
    .unwrap();
    drive(&mut t, &bowl, 12, 4);
    let best = t.best().unwrap().1;
    let rs = random_best(3, 48, &bowl, 20);
    assert!(best > rs, "TuRBO {best} vs random {rs}");
    // A flat objective never succeeds: L halves every ceil(max(4/B, D/B)) = 1 batches (B = 4,
    // D = 3) and the region restarts once below 0.5^7.
    let flat = |_: &[f64]| 1.0;
    let mut t = Turbo::new(
        vec![(0.0, 1.0); 3],
        TurboConfig {
            seed: 5,
            n_candidates: Some(100),
            ..TurboConfig::default()
        },
    )
    .unwrap();
    drive(&mut t, &flat, 2, 4); // 8 points ≥ n_init = 6: the initial design
    let l0 = t.length();
    drive(&mut t, &flat, 1, 4);
    assert!(
        (t.length() - l0 / 2.0).abs() < 1e-12,
        "{} vs {l0}",
        t.length()
    );
    drive(&mut t, &flat, 7, 4);
    assert_eq!(t.restarts(), 1);
}

/// The bowl on `[−1, 2]³`, failing (NaN) where `x_0 > 1.7` (so failures cross checkpoints).
fn failing_bowl(x: &[f64]) -> f64 {
    if x[0] > 1.7 {
        f64::NAN
    } else {
        bowl(x)
    }
}

/// CEM killed after 3 batches, and again in the middle of the 4th (2 of 6 points told),
/// continues with exactly the uninterrupted run's batches, best point and final state; a
/// checkpoint from another elite fraction, another box or another optimiser is refused.
#[test]
fn cem_resumes_bit_for_bit_and_refuses_other_runs() {
    let dir = scratch("cem");
    let bounds = vec![(-1.0, 2.0); 3];
    let cfg = CemConfig {
        seed: 3,
        ..CemConfig::default()
    };
    let make = || Cem::new(bounds.clone(), cfg.clone()).unwrap();
    resume_is_exact(&make, &failing_bowl, 3, 3, 6, 2, MidBatch::AskAgain, &dir);
    let other = || {
        let c = CemConfig {
            elite_frac: 0.25,
            ..cfg.clone()
        };
        Cem::new(bounds.clone(), c).unwrap()
    };
    refuses(
        &make,
        &other,
        &failing_bowl,
        2,
        6,
        "config.elite_frac",
        &dir,
    );
    let other_box = || Cem::new(vec![(-1.0, 2.5); 3], cfg.clone()).unwrap();
    refuses(&make, &other_box, &failing_bowl, 2, 6, "bounds", &dir);
    // A TuRBO checkpoint is not a CEM one.
    let mut t = Turbo::new(bounds.clone(), TurboConfig::default()).unwrap();
    drive(&mut t, &bowl, 1, 4);
    assert!(t.checkpoint(&dir.join("turbo.json")).unwrap());
    let mut c = make();
    let err = c.restore(&dir.join("turbo.json")).unwrap_err();
    assert!(err.to_string().contains("not a CEM checkpoint"), "{err}");
    assert_eq!(c.n_obs(), 0);
    std::fs::remove_dir_all(&dir).ok();
}

/// SKL (Gibbs structure + per-group ML-II, re-learnt every 2 iterations so a re-learning
/// falls on each side of the checkpoint) killed after 7 asks (5 initial points), and again
/// between an ask and its tell, continues with exactly the uninterrupted run's points and
/// final state; another re-learning schedule or box is refused.
#[test]
fn skl_resumes_bit_for_bit_and_refuses_other_runs() {
    let dir = scratch("skl");
    let bounds = vec![(0.0, 1.0); 3];
    let mut cfg = SklConfig::new(3).unwrap();
    cfg.gibbs.sweeps = 4;
    cfg.gibbs.burn_in = 2;
    cfg.relearn_every = 2;
    cfg.n_init = 5;
    cfg.acq.n_random = 100;
    cfg.seed = 4;
    cfg.ml2 = Some(ebo_ensemble::skl::Ml2Settings {
        n_random: 20,
        max_evals: 15,
    });
    let f = |x: &[f64]| bowl(x) + (4.0 * x[2]).sin();
    let make = || SklOptimizer::new(bounds.clone(), cfg.clone()).unwrap();
    resume_is_exact(&make, &f, 7, 4, 1, 0, MidBatch::CallerTells, &dir);
    let other = || {
        let mut c = cfg.clone();
        c.relearn_every = 3;
        SklOptimizer::new(bounds.clone(), c).unwrap()
    };
    refuses(&make, &other, &f, 6, 1, "config.relearn_every", &dir);
    let other_box = || SklOptimizer::new(vec![(0.0, 2.0); 3], cfg.clone()).unwrap();
    refuses(&make, &other_box, &f, 6, 1, "bounds", &dir);
    std::fs::remove_dir_all(&dir).ok();
}
