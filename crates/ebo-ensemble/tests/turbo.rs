//! TuRBO-1 (Eriksson et al. 2019) pieces against the paper's rules: the failure tolerance
//! `τ_fail = ceil(max(4/B, D/B))`, the success/failure counters (expand ×2 after `τ_succ = 3`
//! successes, capped at `L_max = 1.6`; halve after `τ_fail` failures; restart at
//! `L_init = 0.8` once `L < L_min = 2⁻⁷`), the ARD-shaped box, the Latin-hypercube initial
//! design, and Thompson candidates drawn from a scrambled Sobol' sequence.

use ebo_ensemble::baselines::{latin_hypercube, turbo_candidates, TrustRegion, TrustRegionEvent};
use ebo_ensemble::{BatchOptimizer, Turbo, TurboConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod checkpoint_common;
use checkpoint_common::{refuses, resume_is_exact, scratch, MidBatch};

#[test]
fn defaults_are_the_papers() {
    let c = TurboConfig::default();
    assert_eq!(c.length_init, 0.8);
    assert_eq!(c.length_min, 2f64.powi(-7));
    assert_eq!(c.length_max, 1.6);
    assert_eq!(c.success_tolerance, 3);
}

#[test]
fn failure_tolerance_is_ceil_max_4_over_b_d_over_b() {
    for (b, d, want) in [
        (4, 3, 1),
        (1, 14, 14),
        (100, 60, 1),
        (2, 1, 2),
        (3, 1, 2),
        (5, 12, 3),
        (10, 60, 6),
        (500, 60, 1),
    ] {
        assert_eq!(TrustRegion::failure_tolerance(b, d), want, "B {b} D {d}");
    }
}

#[test]
fn success_needs_a_relative_improvement_of_one_in_a_thousand() {
    assert!(TrustRegion::is_success(1.0011, 1.0));
    assert!(!TrustRegion::is_success(1.0009, 1.0));
    assert!(TrustRegion::is_success(-0.9989, -1.0));
    assert!(!TrustRegion::is_success(-0.9991, -1.0));
}

#[test]
fn counters_expand_shrink_and_restart() {
    let cfg = TurboConfig::default();
    let mut tr = TrustRegion::new(&cfg);
    let (b, d) = (1, 8); // τ_fail = 8
                         // Two successes, then a failure: the success streak is broken.
    assert_eq!(tr.update(true, b, d, &cfg), TrustRegionEvent::None);
    assert_eq!(tr.update(true, b, d, &cfg), TrustRegionEvent::None);
    assert_eq!(tr.update(false, b, d, &cfg), TrustRegionEvent::None);
    assert_eq!((tr.successes, tr.failures), (0, 1));
    assert_eq!(tr.length, 0.8);
    // Three in a row double L, capped at L_max.
    for _ in 0..2 {
        assert_eq!(tr.update(true, b, d, &cfg), TrustRegionEvent::None);
    }
    assert_eq!(tr.failures, 0, "a success zeroes the failure counter");
    assert_eq!(tr.update(true, b, d, &cfg), TrustRegionEvent::Expanded);
    assert_eq!((tr.length, tr.successes), (1.6, 0));
    for _ in 0..2 {
        tr.update(true, b, d, &cfg);
    }
    assert_eq!(tr.update(true, b, d, &cfg), TrustRegionEvent::Expanded);
    assert_eq!(tr.length, 1.6, "capped at L_max");
    // τ_fail = 8 failures halve L; 7 do not.
    for _ in 0..7 {
        assert_eq!(tr.update(false, b, d, &cfg), TrustRegionEvent::None);
    }
    assert_eq!(tr.update(false, b, d, &cfg), TrustRegionEvent::Shrunk);
    assert_eq!((tr.length, tr.failures), (0.8, 0));
    // From 0.8 with τ_fail = 1 (B = 4, D = 3): 0.4, 0.2, …, 0.0125 are ≥ 2⁻⁷ = 0.0078;
    // the 7th halving (0.00625) restarts at L_init.
    let mut tr = TrustRegion::new(&cfg);
    for k in 1..=6 {
        assert_eq!(tr.update(false, 4, 3, &cfg), TrustRegionEvent::Shrunk);
        assert!((tr.length - 0.8 / 2f64.powi(k)).abs() < 1e-15);
    }
    assert_eq!(tr.update(false, 4, 3, &cfg), TrustRegionEvent::Restarted);
    assert_eq!(
        (tr.length, tr.restarts, tr.successes, tr.failures),
        (0.8, 1, 0, 0)
    );
}

#[test]
fn the_box_has_side_l_times_ard_weights_with_unit_geometric_mean() {
    let cfg = TurboConfig::default();
    let mut tr = TrustRegion::new(&cfg);
    tr.length = 0.2;
    // ℓ = (0.1, 0.4): w = (0.5, 2), sides 0.1 and 0.4, volume L^D.
    let (lo, hi) = tr.bounds(&[0.5, 0.5], &[0.1, 0.4]);
    assert!((hi[0] - lo[0] - 0.1).abs() < 1e-12 && (hi[1] - lo[1] - 0.4).abs() < 1e-12);
    assert!((lo[0] - 0.45).abs() < 1e-12);
    // Clipped to the unit cube near a corner.
    let (lo, hi) = tr.bounds(&[0.05, 0.95], &[0.1, 0.4]);
    assert_eq!((lo[1], hi[0]), (0.75, 0.1));
    assert_eq!((lo[0], hi[1]), (0.0, 1.0));
    // Length scales outside [0.005, 2] are clamped first: (1e-4, 2) acts as (0.005, 2).
    let (lo, hi) = tr.bounds(&[0.5, 0.5], &[1e-4, 2.0]);
    let w0 = (0.005f64 / 2.0).sqrt();
    assert!((hi[0] - lo[0] - 0.2 * w0).abs() < 1e-12);
}

#[test]
fn latin_hypercube_has_one_point_per_cell_in_every_coordinate() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let pts = latin_hypercube(17, 5, &mut rng);
    for j in 0..5 {
        let mut cells: Vec<usize> = pts.iter().map(|p| (p[j] * 17.0) as usize).collect();
        cells.sort_unstable();
        assert_eq!(cells, (0..17).collect::<Vec<_>>());
    }
}

#[test]
fn candidates_are_sobol_points_of_the_box_with_perturbation_masks() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // D ≤ 20: every coordinate perturbed; 64 candidates stratify each side of the box
    // (a scrambled Sobol' property that independent uniform points lack).
    let (center, lo, hi) = (vec![0.5; 3], vec![0.3, 0.2, 0.4], vec![0.7, 0.9, 0.6]);
    let c = turbo_candidates(&center, &lo, &hi, 64, &mut rng).unwrap();
    for j in 0..3 {
        let mut cells: Vec<usize> = c
            .iter()
            .map(|p| ((p[j] - lo[j]) / (hi[j] - lo[j]) * 64.0) as usize)
            .collect();
        cells.sort_unstable();
        assert_eq!(cells, (0..64).collect::<Vec<_>>(), "coordinate {j}");
    }
    // D = 60: each coordinate perturbed with probability 20/60, never none; others keep the
    // centre.
    let d = 60;
    let (center, lo, hi) = (vec![0.5; d], vec![0.25; d], vec![0.75; d]);
    let c = turbo_candidates(&center, &lo, &hi, 2000, &mut rng).unwrap();
    let mut changed = 0usize;
    for p in &c {
        let k = p.iter().filter(|&&v| v != 0.5).count();
        assert!(k >= 1);
        assert!(p.iter().all(|v| (0.25..=0.75).contains(v)));
        changed += k;
    }
    let frac = changed as f64 / (2000 * d) as f64;
    assert!((frac - 1.0 / 3.0).abs() < 0.01, "perturbed fraction {frac}");
    // More than the Sobol' table's dimensions is an error, not a silent fallback.
    assert!(turbo_candidates(&vec![0.5; 70], &vec![0.0; 70], &vec![1.0; 70], 8, &mut rng).is_err());
    assert!(Turbo::new(vec![(0.0, 1.0); 70], TurboConfig::default()).is_err());
}

#[test]
fn turbo_restarts_with_fresh_data_after_collapsing() {
    // A flat objective: after the initial design every batch fails (τ_fail = 1 for B = 4,
    // D = 3) until the 7th halving restarts the region; the next batch is a fresh Latin
    // hypercube (not judged), so L stays at L_init.
    let mut t = Turbo::new(
        vec![(0.0, 1.0); 3],
        TurboConfig {
            seed: 9,
            n_candidates: Some(64),
            ..TurboConfig::default()
        },
    )
    .unwrap();
    let drive = |t: &mut Turbo, k: usize| {
        for _ in 0..k {
            for x in t.ask(4).unwrap() {
                t.tell(&x, 1.0).unwrap();
            }
        }
    };
    drive(&mut t, 2); // 8 points ≥ n_init = 6
    assert_eq!(t.length(), 0.8);
    drive(&mut t, 6);
    assert!((t.length() - 0.8 / 64.0).abs() < 1e-15);
    drive(&mut t, 1);
    assert_eq!((t.restarts(), t.length()), (1, 0.8));
    drive(&mut t, 2); // the restart's initial design (8 ≥ 6 points), not judged
    assert_eq!((t.restarts(), t.length()), (1, 0.8));
    drive(&mut t, 1);
    assert_eq!(t.length(), 0.4);
}

#[test]
fn turbo_batches_are_a_function_of_the_seed_alone_not_of_the_thread_count() {
    // Owen-scrambled Sobol' candidates and the GP fit (parallel ML-II starts) under 1 and 2
    // rayon threads, and twice under the same count: identical batches; another seed differs.
    let run = |seed: u64, threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut t = Turbo::new(
                vec![(-1.0, 2.0); 4],
                TurboConfig {
                    seed,
                    n_candidates: Some(200),
                    ..TurboConfig::default()
                },
            )
            .unwrap();
            let mut all = Vec::new();
            for _ in 0..5 {
                let xs = t.ask(4).unwrap();
                for x in &xs {
                    let y = -x.iter().map(|v| (v - 0.3).powi(2)).sum::<f64>();
                    t.tell(x, y).unwrap();
                }
                all.extend(xs);
            }
            (all, t.length())
        })
    };
    let one = run(7, 1);
    assert_eq!(one, run(7, 2), "1 vs 2 threads");
    assert_eq!(one, run(7, 1), "same seed");
    assert_ne!(one.0, run(8, 1).0, "another seed");
}

/// TuRBO killed after 3 batches (past the initial design, with the GP and the counters in
/// play), and again in the middle of the 4th (1 of 4 points told), continues with exactly the
/// uninterrupted run's batches and final state; so does a run on a flat objective killed just
/// before its trust region collapses and restarts (8 batches, then 4: the restart and the
/// fresh design happen after the resume). Another candidate count or box is refused.
#[test]
fn turbo_resumes_bit_for_bit_and_refuses_other_runs() {
    let dir = scratch("turbo");
    let bounds = vec![(-1.0, 2.0); 3];
    let cfg = TurboConfig {
        seed: 5,
        n_candidates: Some(64),
        ..TurboConfig::default()
    };
    let make = || Turbo::new(bounds.clone(), cfg.clone()).unwrap();
    let bowl = |x: &[f64]| -x.iter().map(|v| (v - 0.3).powi(2)).sum::<f64>();
    resume_is_exact(&make, &bowl, 3, 3, 4, 1, MidBatch::AskAgain, &dir);
    let flat = |_: &[f64]| 1.0;
    resume_is_exact(&make, &flat, 8, 4, 4, 2, MidBatch::AskAgain, &dir);
    let mut t = make();
    for _ in 0..12 {
        for x in t.ask(4).unwrap() {
            t.tell(&x, 1.0).unwrap();
        }
    }
    assert_eq!(t.restarts(), 1, "the flat run restarts after iteration 8");
    let other = || {
        let c = TurboConfig {
            n_candidates: Some(65),
            ..cfg.clone()
        };
        Turbo::new(bounds.clone(), c).unwrap()
    };
    refuses(&make, &other, &bowl, 3, 4, "config.n_candidates", &dir);
    let other_box = || Turbo::new(vec![(-1.0, 2.0), (-1.0, 2.0), (0.0, 1.0)], cfg.clone()).unwrap();
    refuses(&make, &other_box, &bowl, 3, 4, "bounds", &dir);
    std::fs::remove_dir_all(&dir).ok();
}
