//! E4 — Fig. 6-4c,d, Table 6.3 (Push columns): robot pushing 3-D and 4-D (bo-benchmarks'
//! kitchen-sim adapters), one random goal per repeat, H-slice (every 10, |E| = 10), 1 (3-D) or
//! 50 (4-D) shared random initial points, noisy execution, EST with the known `f* = 5`.
//! Regret is the final goal distance `5 − f(x̃_T)`.

use super::super::{
    experiment_dir, progress, sub_seed, write_report, Claim, Profile, ReproduceArgs,
};
use super::common::*;
use bo_acquisition::prelude::*;
use bo_benchmarks::{push3_random_goal, push4_random_goal};
use gp_core::SeArd;
use std::sync::Arc;
use std::time::Instant;

/// Table 6.3, inference regret (Push 3-D, Push 4-D).
const THESIS: &[(&str, [(f64, f64); 2])] = &[
    ("UCB", [(1.10, 0.66), (0.56, 0.44)]),
    ("PI", [(2.03, 1.77), (0.16, 0.20)]),
    ("EI", [(1.89, 1.87), (0.30, 0.33)]),
    ("EST", [(0.70, 0.90), (0.24, 0.17)]),
    ("ES", [(0.62, 0.59), (0.25, 0.20)]),
    ("PES", [(0.81, 1.27), (0.38, 0.38)]),
    ("MES-R", [(0.61, 1.23), (0.16, 0.10)]),
    ("MES-G", [(0.61, 1.26), (0.24, 0.25)]),
];

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<Claim>> {
    let start = Instant::now();
    let dir = experiment_dir(args, "ch6", "e4")?;
    let (repeats, budget, n_init4) = match args.profile {
        Profile::Smoke => (
            1,
            Budget {
                iterations: 3,
                candidates: 200,
                rec_every: 1,
            },
            5,
        ),
        Profile::Quick => (
            3,
            Budget {
                iterations: 30,
                candidates: 1_000,
                rec_every: 5,
            },
            20,
        ),
        Profile::Full => (
            20,
            Budget {
                iterations: 150,
                candidates: 10_000,
                rec_every: 1,
            },
            50,
        ),
    };
    let n_init = [1, n_init4];
    let objectives: Vec<Vec<Arc<dyn Objective>>> = vec![
        (0..repeats)
            .map(|r| {
                Arc::new(push3_random_goal(sub_seed(
                    args.seed,
                    "ch6/e4/goal3",
                    r as u64,
                ))) as Arc<dyn Objective>
            })
            .collect(),
        (0..repeats)
            .map(|r| {
                Arc::new(push4_random_goal(sub_seed(
                    args.seed,
                    "ch6/e4/goal4",
                    r as u64,
                ))) as Arc<dyn Objective>
            })
            .collect(),
    ];
    let methods = table_methods(EstTarget::Known(5.0));
    let init: Vec<Vec<Vec<Vec<f64>>>> = objectives
        .iter()
        .enumerate()
        .map(|(p, os)| {
            os.iter()
                .enumerate()
                .map(|(r, o)| {
                    random_points(
                        &o.bounds(),
                        n_init[p],
                        sub_seed(args.seed, "ch6/e4/init", (p * 1000 + r) as u64),
                    )
                })
                .collect()
        })
        .collect();
    let n_run = methods
        .iter()
        .filter(|m| matches!(m, MethodSpec::Run { .. }))
        .count();
    let bar = progress(args, (2 * repeats * n_run) as u64, "ch6 e4");
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let seed = args.seed;
    let config = |p: usize, r: usize, m: &Method| {
        let d = if p == 0 { 3 } else { 4 };
        bo_config(
            *m,
            SeArd::isotropic(1.0, 0.3, d).expect("valid kernel"),
            1e-2,
            HyperRegime::Slice {
                every: 10,
                n_samples: 10,
            },
            n_init[p],
            sub_seed(seed, "ch6/e4/bo", (p * 1000 + r) as u64),
            &budget,
        )
    };
    let noise_seed = |p: usize, r: usize| sub_seed(seed, "ch6/e4/noise", (p * 1000 + r) as u64);
    let suite = run_suite(
        SuiteSpec {
            problems: vec!["Push 3-D".into(), "Push 4-D".into()],
            methods,
            repeats,
            budget,
            objectives,
            init,
            noise_free: vec![false, false],
            config: &config,
            noise_seed: &noise_seed,
        },
        &log,
        &bar,
    )?;
    bar.finish_and_clear();
    let th = |l: &str, p: usize| {
        THESIS
            .iter()
            .find(|(x, _)| *x == l)
            .map(|(_, v)| format!("{:.2}±{:.2}", v[p].0, v[p].1))
    };
    let (header, rows) = suite.regret_table(true, Some(&th));
    std::fs::write(dir.join("summary.csv"), csv_table(&header, &rows))?;
    write_curves_csv(&dir.join("curves.csv"), &suite.curve_rows())?;
    plot_panels(&dir.join("fig6-4cd.png"), &suite.panels(None), 2)?;

    let f = |p: usize, l: &str| suite.final_mean(p, l, true).unwrap_or(f64::NAN);
    let claims = vec![
        Claim {
            claim: "E4: MES-G's R_T ≤ UCB, PI and EI on Push 3-D".into(),
            reference: "Table 6.3 (0.61 vs 1.10, 2.03, 1.89)".into(),
            ours: format!(
                "MES-G {:.3}, UCB {:.3}, PI {:.3}, EI {:.3}",
                f(0, "MES-G"),
                f(0, "UCB"),
                f(0, "PI"),
                f(0, "EI")
            ),
            rule: "MES-G ≤ each of UCB, PI, EI".into(),
            pass: ["UCB", "PI", "EI"].iter().all(|l| f(0, "MES-G") <= f(0, l)),
        },
        Claim {
            claim: "E4: PI's R_T ≤ UCB's on Push 4-D".into(),
            reference: "Table 6.3 (0.16 vs 0.56)".into(),
            ours: format!("PI {:.3}, UCB {:.3}", f(1, "PI"), f(1, "UCB")),
            rule: "PI ≤ UCB".into(),
            pass: f(1, "PI") <= f(1, "UCB"),
        },
    ];
    let body = format!(
        "kitchen-sim pushing worlds (rapier2d) through bo-benchmarks' adapters; one random goal \
         per repeat ({repeats} goals), noisy execution (the task's velocity noise), f* = 5. \
         H-slice (every 10, |E| = 10), initial design 1 (3-D) / {n_init4} (4-D) shared random \
         points, T = {} iterations, {} random candidates; the recommendation is scored \
         (noise-free) every {} iterations. Regret = final goal distance of the recommendation. \
         Physics differ from the thesis' Box2D, so only the orderings are targets.\n\n{}\n\
         ### Table 6.3 (Push columns): inference regret R_T\n\n{}\nFigure: `fig6-4cd.png`.\n\n{}",
        budget.iterations,
        budget.candidates,
        budget.rec_every,
        not_run_notes(&suite.methods),
        md_table(&header, &rows),
        suite.failure_notes()
    );
    write_report(
        &dir,
        "Chapter 6 — E4: robot pushing 3-D / 4-D (Fig. 6-4c,d, Table 6.3)",
        args,
        &body,
        &claims,
        start.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}
