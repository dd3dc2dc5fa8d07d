//! Chapter 8 — scaling up BO: SKL and Ensemble Bayesian Optimization (spec ch. 8 §6, E1–E10),
//! each under `results/ch8/<exp>/` with `runs.jsonl`, CSV tables (laid out like the thesis
//! tables where there are some), figures and `report.md` (every §6 target as PASS/FAIL).
//!
//! * `e1`: Tables 8.1–8.3, decomposition recovery by the SKL Gibbs sampler;
//! * `e2`: Figs 8-8/8-10, Add-GP-UCB with Known/NP/FP/Gibbs/PL-1/PL-2 structures;
//! * `e3`: Fig. 8-11, the same arms (no Known) on push 14-D with ML-II;
//! * `e8`: Fig. 8-17, BlockOpt vs Add-GP-UCB, Add-MES-R, Add-MES-G;
//! * `e4`: Fig. 8-12, SKL vs EBO structure-inference time, real and simulated speed-up;
//! * `e5`: Fig. 8-13, 50-D synthetic (EBO, PBO; BO-SVI/BO-Add-SVI);
//! * `e6`: Fig. 8-14, push 14-D (EBO, CEM, SVI arms, TuRBO-1);
//! * `e7`: Fig. 8-16, rover 60-D (same arms);
//! * `e9`: Fig. 8-5, the 2-D illustration with its partitions;
//! * `e10`: variance starvation of random features (§1.5) and the crossover connection of §4.
//!
//! Profiles: `smoke` (CI: small sizes, a few iterations), `quick` (reduced but
//! meaningful), `full` (the thesis' budgets; E6/E7 take hours). Every reduction is printed
//! in the experiment's report.

#[cfg(test)]
mod accumulate_tests;
mod bo;
mod e1;
mod e2e3;
mod e4;
mod e5e6e7;
mod e8;
mod e9e10;
mod jobs;
mod util;

use super::{Outcome, Profile, ReproduceArgs};

/// The experiments, in order, with a one-line description.
pub const EXPERIMENTS: &[(&str, &str)] = &[
    (
        "e1",
        "Tables 8.1-8.3: decomposition recovery by Gibbs sampling",
    ),
    ("e2", "Figs 8-8/8-10: Add-GP-UCB with learned structure"),
    ("e3", "Fig. 8-11: Add-GP-UCB on robot pushing"),
    (
        "e4",
        "Fig. 8-12: SKL vs EBO structure-inference time, speed-up",
    ),
    ("e5", "Fig. 8-13: EBO on 50-D synthetic functions"),
    ("e6", "Fig. 8-14: robot pushing 14-D"),
    ("e7", "Fig. 8-16: rover 60-D"),
    ("e8", "Fig. 8-17: BlockOpt vs per-component acquisitions"),
    ("e9", "Fig. 8-5: 2-D illustration with partitions"),
    (
        "e10",
        "§1.5 variance starvation and §4 crossover connection",
    ),
];

/// Runs `--exp` accepts besides [`EXPERIMENTS`] (not part of `all` nor of the assembled
/// document): `e6ebo`, E6's EBO arm alone for one repeat (the full protocol's cost test), and
/// `e6ebo-table-eps`, the same with the §3.10 push row's leaf overlap `ε = 0.05` instead of the
/// `ε = 0` the thesis ran (spec §9 item 3).
pub const EXTRA_RUNS: &[(&str, &str)] = &[
    (
        "e6ebo",
        "E6's EBO arm only, one repeat (repeat 0 of e6), per-iteration progress on stderr",
    ),
    (
        "e6ebo-table-eps",
        "e6ebo with the §3.10 table's leaf overlap ε = 0.05 (the thesis ran ε = 0)",
    ),
];

/// The experiments that take `--repeats` (a prefix of the profile's repeats, or functions per
/// D for E2/E8; E5-E7 also more): E1-E3 and E8 accumulate their jobs at `--profile full`
/// ([`jobs`]), E5-E7 their checkpointed runs.
pub const REPEATS_EXPERIMENTS: &[&str] = &["e1", "e2", "e3", "e5", "e6", "e7", "e8"];

/// Whether `--exp` (a comma-separated list; `None` = all) names only experiments of
/// [`REPEATS_EXPERIMENTS`], i.e. whether `--repeats` may be used with it.
pub fn takes_repeats(exp: Option<&str>) -> bool {
    exp.is_some_and(|list| {
        list.split(',')
            .all(|e| REPEATS_EXPERIMENTS.contains(&e.trim().to_lowercase().as_str()))
    })
}

/// The thesis' Table 8.1 (D → mean±sd at N = 50, 150, 250, 450).
pub(crate) const THESIS_T81: &[(usize, [(f64, f64); 4])] = &[
    (5, [(0.81, 0.28), (0.91, 0.19), (1.00, 0.03), (1.00, 0.00)]),
    (10, [(0.21, 0.13), (0.54, 0.25), (0.68, 0.25), (0.93, 0.15)]),
    (20, [(0.06, 0.06), (0.11, 0.08), (0.20, 0.12), (0.71, 0.22)]),
    (50, [(0.02, 0.03), (0.02, 0.02), (0.03, 0.03), (0.06, 0.04)]),
    (
        100,
        [(0.01, 0.01), (0.01, 0.01), (0.01, 0.01), (0.02, 0.02)],
    ),
];

/// The thesis' Table 8.2.
pub(crate) const THESIS_T82: &[(usize, [(f64, f64); 4])] = &[
    (2, [(0.30, 0.46), (0.30, 0.46), (0.90, 0.30), (1.00, 0.00)]),
    (5, [(0.87, 0.17), (0.80, 0.27), (0.60, 0.32), (0.50, 0.34)]),
    (10, [(0.88, 0.05), (0.89, 0.06), (0.89, 0.07), (0.94, 0.07)]),
    (20, [(0.94, 0.02), (0.94, 0.02), (0.94, 0.02), (0.97, 0.02)]),
    (50, [(0.98, 0.00), (0.98, 0.00), (0.98, 0.01), (0.98, 0.01)]),
    (
        100,
        [(0.99, 0.00), (0.99, 0.00), (0.99, 0.00), (0.99, 0.00)],
    ),
];

/// The thesis' Table 8.3 (α = 0.2, 0.5, 1, 2, 5 × N = 50, 150, 250, 350, 450).
pub(crate) const THESIS_T83: [[(f64, f64); 5]; 5] = [
    [
        (0.87811, 0.0190),
        (0.90126, 0.0224),
        (0.95284, 0.0471),
        (0.98811, 0.0260),
        (0.98811, 0.0263),
    ],
    [
        (0.88211, 0.0199),
        (0.90305, 0.0246),
        (0.95295, 0.0462),
        (0.98947, 0.0259),
        (0.99505, 0.0139),
    ],
    [
        (0.88211, 0.0169),
        (0.90326, 0.0249),
        (0.95305, 0.0439),
        (0.98558, 0.0348),
        (0.98053, 0.0358),
    ],
    [
        (0.88084, 0.0170),
        (0.90000, 0.0235),
        (0.95463, 0.0430),
        (0.97989, 0.0388),
        (0.98832, 0.0236),
    ],
    [
        (0.88337, 0.0158),
        (0.90158, 0.0220),
        (0.96126, 0.0370),
        (0.98716, 0.0309),
        (0.99316, 0.0155),
    ],
];

/// The sizes of every experiment under one profile.
#[derive(Debug, Clone)]
pub(crate) struct Prof {
    pub e1_dims: Vec<usize>,
    pub e1_ns: Vec<usize>,
    pub e1_ns_alpha: Vec<usize>,
    pub e1_repeats: usize,
    pub e1_sweeps: usize,
    pub e1_burn_in: usize,
    /// E2 dimensions, repeats (functions) per D, queries T, re-learning period (also E3).
    pub e2_dims: Vec<usize>,
    pub e2_repeats: usize,
    pub e2_iterations: usize,
    pub e2_relearn: usize,
    /// Gibbs sweeps per re-learning (burn-in = half); PL-1 draws `sweeps · D` structures.
    pub e2_sweeps: usize,
    /// Random candidates per group of the Add-GP-UCB optimiser (E2, E3).
    pub e2_acq_random: usize,
    /// Support points and max-search grid of the §5.1 functions (E2, E8).
    pub e2_support: usize,
    pub e2_grid: [usize; 4],
    pub e3_repeats: usize,
    pub e3_iterations: usize,
    pub e3_sweeps: usize,
    /// Random points of the per-group ML-II at each re-learning (E3).
    pub e3_ml2_random: usize,
    pub e8_dims: Vec<usize>,
    pub e8_functions: usize,
    pub e8_iterations: usize,
    /// Random candidates per block/group and L-BFGS evaluations of every E8 arm.
    pub e8_opt_n: usize,
    pub e8_local_evals: usize,
    /// Candidates of Add-MES-G's mean-field CDF; random features of Add-MES-R.
    pub e8_candidates: usize,
    pub e8_rff_features: usize,
    pub e4_ns: Vec<usize>,
    pub e4_support: usize,
    pub e4_skl_max_n: usize,
    pub e4_skl_sweeps: usize,
    pub e4_speedup_n: usize,
    pub e5_functions: usize,
    pub e5_dim: usize,
    pub e5_support: usize,
    pub e5_grid: [usize; 4],
    pub e5_batch: usize,
    pub e5_iterations: usize,
    pub e5_repeats: usize,
    pub e6_init: usize,
    pub e6_iterations: usize,
    pub e6_batch: usize,
    pub e6_repeats: usize,
    pub e7_init: usize,
    pub e7_iterations: usize,
    pub e7_batch: usize,
    pub e7_repeats: usize,
    pub e9_iterations: usize,
    /// Cap on EBO's `opt_n` (random points per block).
    pub bo_opt_n: usize,
    /// Cap on EBO's L-BFGS evaluations per block.
    pub bo_local_evals: usize,
    /// Run TuRBO-1 as an extra arm of E6/E7.
    pub turbo: bool,
    /// SVGP inducing points (200 in §7).
    pub svi_inducing: usize,
    /// Cap on SVGP natural-gradient iterations per BO step.
    pub svi_max_iterations: usize,
}

impl Prof {
    pub fn of(p: Profile) -> Self {
        match p {
            Profile::Smoke => Self {
                e1_dims: vec![2, 5, 10],
                e1_ns: vec![50, 150],
                e1_ns_alpha: vec![50, 150],
                e1_repeats: 3,
                e1_sweeps: 20,
                e1_burn_in: 10,
                e2_dims: vec![5],
                e2_repeats: 1,
                e2_iterations: 12,
                e2_relearn: 5,
                e2_sweeps: 4,
                e2_acq_random: 100,
                e2_support: 100,
                e2_grid: [51, 11, 5, 3],
                e3_repeats: 1,
                e3_iterations: 4,
                e3_sweeps: 2,
                e3_ml2_random: 10,
                e8_dims: vec![5],
                e8_functions: 1,
                e8_iterations: 8,
                e8_opt_n: 100,
                e8_local_evals: 10,
                e8_candidates: 200,
                e8_rff_features: 300,
                e4_ns: vec![100, 500, 1500, 3000],
                e4_support: 200,
                e4_skl_max_n: 500,
                e4_skl_sweeps: 1,
                e4_speedup_n: 1500,
                e5_functions: 1,
                e5_dim: 50,
                e5_support: 200,
                e5_grid: [201, 21, 9, 5],
                e5_batch: 20,
                e5_iterations: 3,
                e5_repeats: 1,
                e6_init: 200,
                e6_iterations: 2,
                e6_batch: 20,
                e6_repeats: 1,
                e7_init: 200,
                e7_iterations: 2,
                e7_batch: 50,
                e7_repeats: 1,
                e9_iterations: 10,
                bo_opt_n: 200,
                bo_local_evals: 20,
                turbo: false,
                svi_inducing: 50,
                svi_max_iterations: 20,
            },
            Profile::Quick => Self {
                e1_dims: vec![2, 5, 10, 20],
                e1_ns: vec![50, 150, 250, 450],
                e1_ns_alpha: vec![50, 150, 250, 350, 450],
                e1_repeats: 5,
                e1_sweeps: 40,
                e1_burn_in: 20,
                e2_dims: vec![5, 10, 20],
                e2_repeats: 5,
                e2_iterations: 100,
                e2_relearn: 50,
                e2_sweeps: 100,
                e2_acq_random: 1000,
                e2_support: 1000,
                e2_grid: [2001, 101, 31, 13],
                e3_repeats: 5,
                e3_iterations: 200,
                e3_sweeps: 50,
                e3_ml2_random: 500,
                e8_dims: vec![10, 20],
                e8_functions: 5,
                e8_iterations: 100,
                e8_opt_n: 1000,
                e8_local_evals: 60,
                e8_candidates: 1000,
                e8_rff_features: 2000,
                e4_ns: vec![100, 500, 1500, 5000, 10000, 30000],
                e4_support: 500,
                e4_skl_max_n: 1500,
                e4_skl_sweeps: 1,
                e4_speedup_n: 30000,
                e5_functions: 2,
                e5_dim: 50,
                e5_support: 1000,
                e5_grid: [2001, 101, 31, 13],
                e5_batch: 100,
                e5_iterations: 15,
                e5_repeats: 1,
                e6_init: 2000,
                e6_iterations: 10,
                e6_batch: 100,
                e6_repeats: 2,
                e7_init: 2000,
                e7_iterations: 5,
                e7_batch: 200,
                e7_repeats: 2,
                e9_iterations: 10,
                bo_opt_n: 1000,
                bo_local_evals: 60,
                turbo: true,
                svi_inducing: 200,
                svi_max_iterations: 500,
            },
            Profile::Full => Self {
                e1_dims: vec![2, 5, 10, 20, 50, 100],
                e1_ns: vec![50, 150, 250, 450],
                e1_ns_alpha: vec![50, 150, 250, 350, 450],
                e1_repeats: 10,
                e1_sweeps: 100,
                e1_burn_in: 50,
                e2_dims: vec![2, 5, 10, 20, 30, 50],
                e2_repeats: 50,
                e2_iterations: 500,
                e2_relearn: 50,
                e2_sweeps: 100,
                e2_acq_random: 1000,
                e2_support: 1000,
                e2_grid: [2001, 101, 31, 13],
                e3_repeats: 10,
                e3_iterations: 500,
                e3_sweeps: 100,
                e3_ml2_random: 1000,
                e8_dims: vec![10, 20, 30, 50, 100],
                e8_functions: 20,
                e8_iterations: 200,
                e8_opt_n: 1000,
                e8_local_evals: 100,
                e8_candidates: 10_000,
                e8_rff_features: 10_000,
                e4_ns: vec![100, 500, 1500, 5000, 10000, 30000, 50000],
                e4_support: 1000,
                e4_skl_max_n: 1500,
                e4_skl_sweeps: 10,
                e4_speedup_n: 30000,
                e5_functions: 4,
                e5_dim: 50,
                e5_support: 1000,
                e5_grid: [2001, 101, 31, 13],
                e5_batch: 100,
                e5_iterations: 100,
                e5_repeats: 1,
                e6_init: 10_000,
                e6_iterations: 200,
                e6_batch: 100,
                e6_repeats: 10,
                e7_init: 10_000,
                e7_iterations: 60,
                e7_batch: 500,
                e7_repeats: 5,
                e9_iterations: 10,
                bo_opt_n: 1000,
                bo_local_evals: 60,
                turbo: true,
                svi_inducing: 200,
                svi_max_iterations: 500,
            },
        }
    }
}

/// `uptime` output (machine load), for timing reports.
pub(crate) fn uptime() -> String {
    std::process::Command::new("uptime")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

/// BO-SVI and BO-Add-SVI (§7) with the profile's SVGP sizes: `iterations` natural-gradient
/// steps per BO step for BO-SVI (E5: 100, push/rover: 500), 3 × 50 for BO-Add-SVI.
pub(crate) fn svi_methods(
    prof: &Prof,
    noise_sd: f64,
    f_star: f64,
    iterations: usize,
) -> Vec<bo::Method> {
    let mk = |additive: bool| -> bo::Factory {
        let prof = prof.clone();
        Box::new(move |b, seed| {
            let mut c = ebo_ensemble::SviConfig::new(additive, noise_sd, f_star);
            c.iterations = iterations.min(prof.svi_max_iterations);
            c.inner_iterations = c.inner_iterations.min(prof.svi_max_iterations);
            c.n_inducing = prof.svi_inducing;
            c.opt_n = prof.bo_opt_n;
            c.local_max_evals = prof.bo_local_evals;
            c.seed = seed;
            Ok(Box::new(ebo_ensemble::SviOptimizer::new(b, c)?)
                as Box<dyn ebo_ensemble::BatchOptimizer>)
        })
    };
    vec![
        bo::Method::Run {
            label: "BO-SVI".into(),
            make: mk(false),
        },
        bo::Method::Run {
            label: "BO-Add-SVI".into(),
            make: mk(true),
        },
    ]
}

/// Runs the experiments named by `--exp` (default: all).
pub fn run(args: &ReproduceArgs) -> anyhow::Result<Outcome> {
    let wanted: Vec<String> = match args.exp.as_deref() {
        None | Some("all") => EXPERIMENTS.iter().map(|(e, _)| e.to_string()).collect(),
        Some(list) => list.split(',').map(|s| s.trim().to_lowercase()).collect(),
    };
    for exp in &wanted {
        if !EXPERIMENTS.iter().chain(EXTRA_RUNS).any(|(e, _)| e == exp) {
            anyhow::bail!(
                "unknown ch8 experiment {exp:?}; known: {}",
                EXPERIMENTS
                    .iter()
                    .chain(EXTRA_RUNS)
                    .map(|(e, _)| *e)
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    let prof = Prof::of(args.profile);
    let mut outcome = Outcome::default();
    for exp in &wanted {
        let claims = match exp.as_str() {
            "e1" => e1::run(args, &prof)?,
            "e2" => e2e3::e2(args, &prof)?,
            "e3" => e2e3::e3(args, &prof)?,
            "e4" => e4::run(args, &prof)?,
            "e5" => e5e6e7::e5(args, &prof)?,
            "e6" => e5e6e7::e6e7(args, &prof, false)?,
            "e6ebo" => e5e6e7::e6_ebo_only(args, &prof, false)?,
            "e6ebo-table-eps" => e5e6e7::e6_ebo_only(args, &prof, true)?,
            "e7" => e5e6e7::e6e7(args, &prof, true)?,
            "e8" => e8::run(args, &prof)?,
            "e9" => e9e10::e9(args, &prof)?,
            "e10" => e9e10::e10(args)?,
            other => anyhow::bail!("ch8 experiment {other:?} has no runner"),
        };
        super::print_claims(&args.out.join("ch8").join(exp), &claims);
        outcome.claims.extend(claims);
    }
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(exp: &str, out: &std::path::Path) -> ReproduceArgs {
        ReproduceArgs::smoke("ch8", Some(exp), 13, out)
    }

    /// The cheap experiments (E9, E10, the Add-GP studies E2/E3/E8, and E5's batch-BO suite
    /// with EBO, PBO, BO-SVI and BO-Add-SVI) run end to end in the dev profile and write their
    /// artefacts.
    #[test]
    fn smoke_e5_e9_e10_write_reports_and_figures() {
        let out = std::env::temp_dir().join(format!("sp-ch8-test-{}", std::process::id()));
        let outcome = run(&args("e9,e10,e2,e3,e8,e5", &out)).expect("ch8 run");
        for (f, arms) in [
            (
                "e2/summary.csv",
                &["Known", "NP", "FP", "Gibbs", "PL-1", "PL-2"][..],
            ),
            ("e3/summary.csv", &["NP", "FP", "Gibbs", "PL-1", "PL-2"][..]),
            (
                "e8/summary.csv",
                &["BlockOpt", "Add-GP-UCB", "Add-MES-R", "Add-MES-G"][..],
            ),
        ] {
            let summary = std::fs::read_to_string(out.join("ch8").join(f)).unwrap();
            for arm in arms {
                assert!(summary.contains(arm), "{arm} missing from {f}");
            }
        }
        for f in ["e2/fig8-8.png", "e3/fig8-11.png", "e8/fig8-17.png"] {
            assert!(
                std::fs::metadata(out.join("ch8").join(f)).unwrap().len() > 5_000,
                "{f}"
            );
        }
        // One JSON line per run: 6 arms × 1 function (E2), 5 arms (E3), 4 arms (E8).
        for (f, n) in [("e2", 6), ("e3", 5), ("e8", 4)] {
            let log = std::fs::read_to_string(out.join("ch8").join(f).join("runs.jsonl")).unwrap();
            assert_eq!(log.lines().count(), n, "{f}");
        }
        assert!(outcome.claims.len() >= 8);
        let e5 = out.join("ch8/e5");
        assert!(std::fs::metadata(e5.join("fig8-13.png")).unwrap().len() > 5_000);
        let summary = std::fs::read_to_string(e5.join("f0/summary.csv")).unwrap();
        for arm in ["EBO", "PBO", "BO-SVI", "BO-Add-SVI"] {
            assert!(summary.contains(arm), "{arm} missing from E5 summary");
        }
        // 4 arms × 1 function × 1 repeat × 3 iterations, one JSON line each.
        let log = std::fs::read_to_string(e5.join("runs.jsonl")).unwrap();
        assert_eq!(log.lines().count(), 12);
        let png = std::fs::metadata(out.join("ch8/e9/fig8-5-partitions.png")).unwrap();
        assert!(png.len() > 5_000);
        for e in ["e9", "e10", "e2", "e3", "e8", "e5"] {
            let r = std::fs::read_to_string(out.join("ch8").join(e).join("report.md")).unwrap();
            assert!(
                r.contains("| PASS |") || r.contains("| FAIL |"),
                "{e}: no verdicts"
            );
            assert!(r.contains("master seed `13`"));
        }
        let log = std::fs::read_to_string(out.join("ch8/e9/runs.jsonl")).unwrap();
        assert_eq!(log.lines().count(), 10);
        // The crossover identity is exact arithmetic: it must pass.
        let e10 = std::fs::read_to_string(out.join("ch8/e10/report.md")).unwrap();
        assert!(e10.contains("posterior mean (crossover, §4) | numerically equal"));
        std::fs::remove_dir_all(&out).ok();
    }

    /// The whole smoke profile (all experiments).
    #[test]
    #[ignore = "minutes at opt-level 1; run `cargo xtask reproduce ch8 --profile smoke` (release)"]
    fn smoke_all_experiments() {
        let out = std::env::temp_dir().join(format!("sp-ch8-all-{}", std::process::id()));
        let outcome = run(&args("all", &out)).expect("ch8 smoke");
        assert!(outcome.claims.len() >= 15);
        for (e, _) in EXPERIMENTS {
            assert!(out.join("ch8").join(e).join("report.md").exists(), "{e}");
        }
        for f in [
            "e1/table8_1.csv",
            "e1/table8_2.csv",
            "e1/table8_3.csv",
            "e4/speedup.csv",
            "e2/fig8-8.png",
            "e3/fig8-11.png",
            "e4/fig8-12.png",
            "e5/fig8-13.png",
            "e6/fig8-14.png",
            "e7/fig8-16.png",
            "e8/fig8-17.png",
        ] {
            assert!(out.join("ch8").join(f).exists(), "{f}");
        }
        std::fs::remove_dir_all(&out).ok();
    }

    /// `e6ebo` runs E6's EBO arm alone, once, into its own directory; `all` leaves it out.
    #[test]
    fn e6ebo_runs_the_ebo_arm_once_and_is_not_part_of_all() {
        let out = std::env::temp_dir().join(format!("sp-ch8-e6ebo-{}", std::process::id()));
        let outcome = run(&args("e6ebo", &out)).expect("e6ebo run");
        let dir = out.join("ch8/e6ebo");
        let log = std::fs::read_to_string(dir.join("runs.jsonl")).unwrap();
        // One JSON line per iteration of the one run (the EBO arm, one repeat).
        let iters = Prof::of(Profile::Smoke).e6_iterations;
        assert_eq!(log.lines().count(), iters, "{log}");
        assert!(log.contains("\"EBO\""), "{log}");
        for arm in ["CEM", "BO-SVI", "TuRBO-1"] {
            assert!(!log.contains(&format!("\"{arm}\"")), "{arm} ran");
        }
        let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(report.contains("1 repeat(s)"), "{report}");
        assert!(!out.join("ch8/e6").exists());
        // Only the claim about EBO alone is checked; the other three are NOT RUN.
        assert_eq!(outcome.claims.len(), 1, "{:?}", outcome.claims);
        assert!(outcome.claims[0].claim.starts_with("E6 (soft): best EBO"));
        assert_eq!(report.matches("| NOT RUN |").count(), 3, "{report}");
        let checked = std::fs::read_to_string(dir.join("claims.json")).unwrap();
        assert!(!checked.contains("within 1.0"), "{checked}");
        assert!(!EXPERIMENTS.iter().any(|(e, _)| e.starts_with("e6ebo")));
        assert!(report.contains("\"leaf_overlap\":0.0"), "{report}");
        // The §3.10 table's ε = 0.05 variant: its own directory and configuration.
        run(&args("e6ebo-table-eps", &out)).expect("e6ebo-table-eps run");
        let table = std::fs::read_to_string(out.join("ch8/e6ebo-table-eps/report.md")).unwrap();
        assert!(table.contains("\"leaf_overlap\":0.05"), "{table}");
        std::fs::remove_dir_all(&out).ok();
    }

    /// `--split-merge` and `--noise-free-support` belong to ch8 E1: anywhere else they are an
    /// error before anything runs.
    #[test]
    fn e1_variant_flags_are_refused_elsewhere() {
        let out = std::env::temp_dir().join(format!("sp-ch8-flags-{}", std::process::id()));
        for exp in ["e5", "e9"] {
            let a = ReproduceArgs {
                split_merge: 3,
                ..args(exp, &out)
            };
            let e = super::super::run(&a).unwrap_err().to_string();
            assert!(e.contains("--split-merge") && e.contains(exp), "{e}");
        }
        let a = ReproduceArgs {
            chapter: "ch6".into(),
            noise_free_support: true,
            ..args("e1", &out)
        };
        assert!(super::super::run(&a).is_err());
        assert!(!out.exists());
    }

    /// The value fields of `runs.jsonl` (no timings) of `method`'s lines, in order.
    fn arm_values(dir: &std::path::Path, method: &str) -> Vec<String> {
        std::fs::read_to_string(dir.join("runs.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|v| v["method"] == method)
            .map(|v| {
                format!(
                    "{} {} {} {} {}",
                    v["repeat"], v["iteration"], v["n_obs"], v["best"], v["batch_best_f"]
                )
            })
            .collect()
    }

    /// `--methods` on a ch8 suite (E6 here): the named arms run and the others are listed as
    /// left out; a claim that needs a left-out arm (or more repeats) is NOT RUN, not FAIL; an
    /// arm's runs are the same whichever other arms ran (per-arm seeds), which is what lets
    /// separate processes accumulate the arms of a full protocol in one `--out`.
    #[test]
    fn methods_select_suite_arms_and_gate_their_claims() {
        let out = std::env::temp_dir().join(format!("sp-ch8-methods-{}", std::process::id()));
        let with = |methods: &str, sub: &str| ReproduceArgs {
            methods: Some(methods.into()),
            ..args("e6", &out.join(sub))
        };
        let outcome = run(&with("CEM, EBO", "both")).expect("e6 with two arms");
        let dir = out.join("both/ch8/e6");
        let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(!arm_values(&dir, "EBO").is_empty() && !arm_values(&dir, "CEM").is_empty());
        assert!(arm_values(&dir, "BO-SVI").is_empty(), "BO-SVI ran");
        assert!(report.contains("left out by `--methods`"), "{report}");
        // Checked: EBO ≈ CEM and the soft EBO claim. Not run: the SVI comparison (arms left
        // out) and the spread (one repeat at smoke).
        let checked: Vec<&str> = outcome.claims.iter().map(|c| c.claim.as_str()).collect();
        assert_eq!(checked.len(), 2, "{checked:?}");
        assert!(
            checked.iter().any(|c| c.contains("within 1.0")),
            "{checked:?}"
        );
        assert!(
            checked.iter().any(|c| c.starts_with("E6 (soft)")),
            "{checked:?}"
        );
        assert_eq!(report.matches("| NOT RUN |").count(), 2, "{report}");
        assert!(
            report.contains("needs BO-SVI (left out by `--methods`)"),
            "{report}"
        );
        assert!(report.contains("needs ≥ 2 repeats (1 ran)"), "{report}");
        // EBO alone gives EBO's runs of the two-arm process, value for value.
        run(&with("EBO", "alone")).expect("e6 with EBO");
        let alone = out.join("alone/ch8/e6");
        assert_eq!(arm_values(&alone, "EBO"), arm_values(&dir, "EBO"));
        assert!(arm_values(&alone, "CEM").is_empty());
        // An unknown arm is an error naming it and the arms there are, before anything runs.
        let e = run(&with("EBO,XYZ", "bad")).unwrap_err().to_string();
        assert!(e.contains("\"XYZ\"") && e.contains("CEM, BO-SVI"), "{e}");
        assert!(!out.join("bad/ch8/e6/runs.jsonl").exists());
        let e = run(&with(" , ", "empty")).unwrap_err().to_string();
        assert!(
            e.contains("names no arm") && e.contains("CEM, BO-SVI"),
            "{e}"
        );
        // Experiments without arms, or no experiment named, refuse --methods and --repeats.
        for exp in [Some("e4"), Some("e6ebo"), None] {
            let a = ReproduceArgs {
                exp: exp.map(str::to_string),
                ..with("EBO", "refused")
            };
            let e = super::super::run(&a).unwrap_err().to_string();
            assert!(
                e.contains("--methods is a ch6 option and a ch8 E5-E7"),
                "{e}"
            );
            let a = ReproduceArgs {
                methods: None,
                repeats: Some(2),
                ..a
            };
            let e = super::super::run(&a).unwrap_err().to_string();
            assert!(
                e.contains("--repeats is a ch6 option and a ch8 option of e1, e2"),
                "{e}"
            );
        }
        assert!(!out.join("refused").exists());
        std::fs::remove_dir_all(&out).ok();
    }

    /// A checkpointed suite (`e6ebo` checkpoints at every profile) refuses to run while a live
    /// process holds its checkpoint folder's lock, naming the lock file and the holder's pid,
    /// before it touches `runs.jsonl`.
    #[test]
    fn a_held_checkpoint_lock_refuses_a_second_process() {
        let out = std::env::temp_dir().join(format!("sp-ch8-lock-{}", std::process::id()));
        let ck = out.join("ch8/e6ebo/checkpoints");
        std::fs::create_dir_all(&ck).unwrap();
        // Held by this (live) process, as a concurrent run would.
        let held = crate::reproduce::lock::JobLock::acquire(&ck).unwrap();
        let e = run(&args("e6ebo", &out)).unwrap_err().to_string();
        let lock = ck.join("lock").display().to_string();
        assert!(e.contains(&lock), "{e}");
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        assert!(!out.join("ch8/e6ebo/runs.jsonl").exists());
        drop(held);
        std::fs::remove_dir_all(&out).ok();
    }

    /// E5 checks `--methods` against its arms before it draws any function or creates its
    /// folder.
    #[test]
    fn e5_refuses_an_unknown_arm_before_any_work() {
        let out = std::env::temp_dir().join(format!("sp-ch8-e5m-{}", std::process::id()));
        let a = ReproduceArgs {
            methods: Some("EBO,XYZ".into()),
            ..args("e5", &out)
        };
        let e = run(&a).unwrap_err().to_string();
        assert!(
            e.contains("\"XYZ\"") && e.contains("BO-SVI, BO-Add-SVI, PBO, EBO"),
            "{e}"
        );
        assert!(!out.join("ch8/e5").exists());
    }

    #[test]
    fn unknown_experiment_is_an_error_naming_it() {
        let e = run(&args("e11", &std::env::temp_dir()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"e11\""), "{e}");
    }

    #[test]
    fn pair_agreement_matches_hand_counts() {
        // truth {0,1},{2}; z {0},{1,2}: pairs (0,1) together→apart (miss), (0,2) apart→apart
        // (hit), (1,2) apart→together (miss).
        let (t, a, r) = util::pair_agreement(&[0, 1, 1], &[0, 0, 1]);
        assert_eq!(t, 0.0);
        assert_eq!(a, 0.5);
        assert!((r - 1.0 / 3.0).abs() < 1e-15);
    }
}
