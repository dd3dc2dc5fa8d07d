//! E2 — Fig. 6-3, Table 6.2: Eggholder 2-D, Shekel (4-D, m = 10, P5), Michalewicz 10/5/2-D
//! and Hartmann-6, noise-free, H-once (ML-II on uniform random points, then fixed), one shared
//! initial point per repeat; final inference regret `R_T` against the known optima.

use super::super::{
    experiment_dir, progress, sub_seed, write_report, Claim, Profile, ReproduceArgs,
};
use super::common::*;
use bo_acquisition::prelude::*;
use bo_benchmarks::synthetic::{Eggholder, Hartmann6, Michalewicz, Shekel};
use faer::Mat;
use gp_core::fit::{fit_ml2, Ml2Options};
use gp_core::{FitOptions, SeArd};
use std::sync::Arc;
use std::time::Instant;

const PROBLEMS: [&str; 6] = [
    "Eggholder",
    "Shekel",
    "Mich-10",
    "Mich-5",
    "Mich-2",
    "Hart-6",
];

/// Table 6.2, inference regret `R_T` (mean, SD) per method, columns as [`PROBLEMS`].
const THESIS: &[(&str, [(f64, f64); 6])] = &[
    (
        "UCB",
        [
            (141.00, 70.96),
            (9.40, 0.26),
            (6.07, 0.53),
            (2.55, 0.45),
            (0.02, 0.01),
            (0.76, 0.11),
        ],
    ),
    (
        "PI",
        [
            (52.04, 39.03),
            (6.64, 2.00),
            (4.97, 0.39),
            (1.68, 0.43),
            (0.01, 0.00),
            (0.01, 0.04),
        ],
    ),
    (
        "EI",
        [
            (71.18, 59.18),
            (6.63, 0.87),
            (4.80, 0.60),
            (1.74, 0.22),
            (0.06, 0.19),
            (0.17, 0.32),
        ],
    ),
    (
        "EST",
        [
            (55.84, 24.85),
            (5.57, 2.56),
            (5.33, 0.46),
            (1.72, 0.39),
            (0.00, 0.00),
            (0.03, 0.06),
        ],
    ),
    (
        "ES",
        [
            (48.85, 29.11),
            (6.43, 2.73),
            (5.11, 0.73),
            (1.94, 0.42),
            (0.01, 0.00),
            (0.02, 0.05),
        ],
    ),
    (
        "PES",
        [
            (37.94, 26.05),
            (8.73, 0.67),
            (5.17, 0.74),
            (1.95, 0.36),
            (0.03, 0.02),
            (0.42, 0.21),
        ],
    ),
    (
        "MES-R",
        [
            (54.47, 37.71),
            (6.17, 1.80),
            (4.97, 0.59),
            (1.88, 0.64),
            (0.01, 0.00),
            (0.21, 0.27),
        ],
    ),
    (
        "MES-G",
        [
            (46.56, 27.05),
            (5.45, 2.07),
            (4.49, 0.51),
            (1.72, 0.66),
            (0.00, 0.00),
            (0.21, 0.30),
        ],
    ),
];

fn thesis(label: &str, p: usize) -> Option<(f64, f64)> {
    THESIS.iter().find(|(l, _)| *l == label).map(|(_, v)| v[p])
}

fn objectives() -> anyhow::Result<Vec<Arc<dyn Objective>>> {
    Ok(vec![
        Arc::new(Eggholder::new()),
        Arc::new(Shekel::ten()),
        Arc::new(Michalewicz::new(10)?),
        Arc::new(Michalewicz::new(5)?),
        Arc::new(Michalewicz::new(2)?),
        Arc::new(Hartmann6::new()),
    ])
}

/// H-once: ML-II on `n` uniform random noise-free evaluations (unit cube), `restarts` random
/// restarts; the start is `s² = var(y)`, `ℓ = 0.3`, `σ² = 0.01·var(y)`.
fn fit_once(
    obj: &dyn Objective,
    n: usize,
    restarts: usize,
    seed: u64,
) -> anyhow::Result<(SeArd, f64)> {
    let bounds = obj.bounds();
    let d = bounds.len();
    let pts = random_points(&vec![(0.0, 1.0); d], n, seed);
    let y: Vec<f64> = pts
        .iter()
        .map(|u| obj.eval(&from_unit(&bounds, u)))
        .collect::<Result<_, _>>()?;
    let (_, sd) = mean_sd(&y);
    let var = (sd * sd).max(1e-6);
    let x = Mat::from_fn(n, d, |i, j| pts[i][j]);
    let gp = fit_ml2(
        SeArd::isotropic(var, 0.3, d)?,
        x.as_ref(),
        &y,
        0.01 * var,
        FitOptions::default(),
        &Ml2Options {
            restarts,
            seed,
            ..Default::default()
        },
    )?;
    Ok((gp.kernel().clone(), gp.model_noise_var()))
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<Claim>> {
    let start = Instant::now();
    let dir = experiment_dir(args, "ch6", "e2")?;
    let (repeats, budget, n_fit, restarts) = match args.profile {
        Profile::Smoke => (
            1,
            Budget {
                iterations: 4,
                candidates: 300,
                rec_every: 1,
            },
            60,
            1,
        ),
        Profile::Quick => (
            3,
            Budget {
                iterations: 30,
                candidates: 1_000,
                rec_every: 1,
            },
            300,
            3,
        ),
        Profile::Full => (
            10,
            Budget {
                iterations: 200,
                candidates: 10_000,
                rec_every: 1,
            },
            1_000,
            5,
        ),
    };
    let objs = objectives()?;
    let hypers: Vec<(SeArd, f64)> = {
        use rayon::prelude::*;
        objs.par_iter()
            .enumerate()
            .map(|(p, o)| {
                fit_once(
                    o.as_ref(),
                    n_fit,
                    restarts,
                    sub_seed(args.seed, "ch6/e2/fit", p as u64),
                )
            })
            .collect::<anyhow::Result<_>>()?
    };
    let methods = table_methods(EstTarget::Estimate);
    let init: Vec<Vec<Vec<Vec<f64>>>> = objs
        .iter()
        .enumerate()
        .map(|(p, o)| {
            (0..repeats)
                .map(|r| {
                    random_points(
                        &o.bounds(),
                        1,
                        sub_seed(args.seed, "ch6/e2/init", (p * 1000 + r) as u64),
                    )
                })
                .collect()
        })
        .collect();
    let n_run = methods
        .iter()
        .filter(|m| matches!(m, MethodSpec::Run { .. }))
        .count();
    let bar = progress(args, (objs.len() * repeats * n_run) as u64, "ch6 e2");
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let seed = args.seed;
    let optima: Vec<f64> = objs
        .iter()
        .map(|o| o.optimum().unwrap_or(f64::NAN))
        .collect();
    let config = |p: usize, r: usize, m: &Method| {
        // EST uses the known optimum f* (§2.4).
        let method = match m {
            Method::Est(_) => Method::Est(EstTarget::Known(optima[p])),
            other => *other,
        };
        bo_config(
            method,
            hypers[p].0.clone(),
            hypers[p].1,
            HyperRegime::Fixed,
            1,
            sub_seed(seed, "ch6/e2/bo", (p * 1000 + r) as u64),
            &budget,
        )
    };
    let noise_seed = |_p: usize, _r: usize| 0;
    let suite = run_suite(
        SuiteSpec {
            problems: PROBLEMS.iter().map(|s| s.to_string()).collect(),
            methods,
            repeats,
            budget,
            objectives: objs.iter().map(|o| vec![o.clone(); repeats]).collect(),
            init,
            noise_free: vec![true; PROBLEMS.len()],
            config: &config,
            noise_seed: &noise_seed,
        },
        &log,
        &bar,
    )?;
    bar.finish_and_clear();

    let th = |l: &str, p: usize| thesis(l, p).map(|(m, s)| format!("{m:.2}±{s:.2}"));
    let (header, rows) = suite.regret_table(true, Some(&th));
    std::fs::write(dir.join("summary.csv"), csv_table(&header, &rows))?;
    let (sh, srows) = suite.regret_table(false, None);
    std::fs::write(dir.join("simple_regret.csv"), csv_table(&sh, &srows))?;
    write_curves_csv(&dir.join("curves.csv"), &suite.curve_rows())?;
    plot_panels(&dir.join("fig6-3.png"), &suite.panels(None), 4)?;

    let claims = claims(&suite);
    let hyper_notes: String = PROBLEMS
        .iter()
        .zip(&hypers)
        .map(|(p, (k, n))| {
            format!(
                "* {p}: s² = {:.4}, ℓ = [{}], σ² = {:.3e}\n",
                k.signal_var,
                k.lengthscales
                    .iter()
                    .map(|l| format!("{l:.3}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                n
            )
        })
        .collect();
    let body = format!(
        "{repeats} repeats, T = {} iterations, {} random candidates, noise-free objectives on \
         the unit cube. H-once: ML-II ({} restarts) on {n_fit} uniform random evaluations, one \
         fit per function shared by every repeat and method [A] (the thesis fits per run); \
         EST uses the known optimum f*. One uniform random initial point per repeat, shared \
         by the methods.\n\n{}\n### Table 6.2: inference regret R_T (ours vs thesis)\n\n{}\n\
         ### Simple regret r_T\n\n{}\nFitted hyperparameters:\n\n{hyper_notes}\nFigure: \
         `fig6-3.png`.\n\n{}",
        budget.iterations,
        budget.candidates,
        restarts,
        not_run_notes(&suite.methods),
        md_table(&header, &rows),
        md_table(&sh, &srows),
        suite.failure_notes()
    );
    write_report(
        &dir,
        "Chapter 6 — E2: optimisation test functions (Fig. 6-3, Table 6.2)",
        args,
        &body,
        &claims,
        start.elapsed().as_secs_f64(),
    )?;
    Ok(claims)
}

#[allow(clippy::needless_range_loop)]
fn claims(suite: &Suite) -> Vec<Claim> {
    let mut out = Vec::new();
    let ran = ["UCB", "PI", "EI", "EST", "MES-R", "MES-G"];
    // Criterion 1: within 1 thesis SD of the thesis mean, or inside the thesis ranking band
    // (our rank among the methods that ran is the thesis' rank among them, ± 1).
    let mut ok = 0;
    let mut total = 0;
    let mut misses = Vec::new();
    for p in 0..PROBLEMS.len() {
        let ours: Vec<(usize, f64)> = ran
            .iter()
            .enumerate()
            .filter_map(|(i, l)| suite.final_mean(p, l, true).map(|v| (i, v)))
            .collect();
        let rank = |vals: &[(usize, f64)], i: usize| {
            let v = vals
                .iter()
                .find(|x| x.0 == i)
                .map(|x| x.1)
                .unwrap_or(f64::NAN);
            vals.iter().filter(|x| x.1 < v).count()
        };
        let th: Vec<(usize, f64)> = ours
            .iter()
            .map(|&(i, _)| (i, thesis(ran[i], p).map(|x| x.0).unwrap_or(f64::NAN)))
            .collect();
        for &(i, v) in &ours {
            total += 1;
            let (tm, ts) = thesis(ran[i], p).unwrap_or((f64::NAN, f64::NAN));
            let within = (v - tm).abs() <= ts.max(0.005);
            let band = (rank(&ours, i) as i64 - rank(&th, i) as i64).abs() <= 1;
            if within || band {
                ok += 1;
            } else {
                misses.push(format!(
                    "{}/{} {v:.3} vs {tm:.2}±{ts:.2}",
                    PROBLEMS[p], ran[i]
                ));
            }
        }
    }
    out.push(Claim {
        claim: "E2: each mean R_T within 1 thesis SD of the thesis mean, or within the ranking band".into(),
        reference: "Table 6.2".into(),
        ours: format!(
            "{ok}/{total} cells{}",
            if misses.is_empty() { String::new() } else { format!("; misses: {}", misses.join("; ")) }
        ),
        rule: "every cell: |ours − thesis| ≤ thesis SD (a printed 0.00 counts as 0.005), or rank among the run methods = thesis rank ± 1".into(),
        pass: total > 0 && ok == total,
    });
    let f = |p: usize, l: &str| suite.final_mean(p, l, true).unwrap_or(f64::NAN);
    let set = [0usize, 1, 2, 3];
    let detail: Vec<String> = set
        .iter()
        .map(|&p| {
            format!(
                "{}: {:.3} vs {:.3}",
                PROBLEMS[p],
                f(p, "MES-G"),
                f(p, "UCB")
            )
        })
        .collect();
    out.push(Claim {
        claim: "E2: MES-G's R_T ≤ UCB's on Eggholder, Shekel, Mich-10, Mich-5".into(),
        reference: "Table 6.2 (46.56 vs 141.00, 5.45 vs 9.40, 4.49 vs 6.07, 1.72 vs 2.55)".into(),
        ours: detail.join("; "),
        rule: "MES-G ≤ UCB on all four".into(),
        pass: set.iter().all(|&p| f(p, "MES-G") <= f(p, "UCB")),
    });
    for p in [1usize, 2] {
        let group = ["UCB", "PI", "EI", "EST", "MES-G"];
        let worst = group
            .iter()
            .max_by(|a, b| f(p, a).total_cmp(&f(p, b)))
            .copied()
            .unwrap_or("?");
        out.push(Claim {
            claim: format!(
                "E2: UCB's R_T is the worst of UCB, PI, EI, EST, MES-G on {}",
                PROBLEMS[p]
            ),
            reference: "Table 6.2".into(),
            ours: group
                .iter()
                .map(|l| format!("{l} {:.3}", f(p, l)))
                .collect::<Vec<_>>()
                .join(", "),
            rule: "UCB has the largest mean R_T".into(),
            pass: worst == "UCB",
        });
    }
    out
}
