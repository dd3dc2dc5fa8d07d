//! E6 — Fig. 6-6: the 14-D two-robot pushing task (bo-benchmarks `push14`, `f* = 11.0727`,
//! noisy execution) and the 25-D planar biped walker (bo-benchmarks `Walker25`, walking speed,
//! deterministic, no known optimum), each with the decomposition learnt by S-random (§5.3: the
//! best of `10⁴` random (structure, hyperparameter) pairs by marginal likelihood on 500 uniform
//! random points, then fixed) per repeat, and Add-GP-UCB, Add-MES-G and Add-MES-R (`K = 1` per
//! group, as E5). One random initial point per repeat, best-sample simple regret against `f*`
//! (pushing) or, for the walker, against `f_ref` = the best noise-free value seen in any run of
//! any method (spec P9, the runner's rule for objectives without an optimum, as E3's Boston);
//! the walker's raw best speed is reported beside it.

use super::super::{sub_seed, Claim, Profile, ReproduceArgs};
use super::common::*;
use super::e5::{additive_config, METHODS};
use super::runner::{self, gate_all, ClaimRow, Experiment, Problem, ReportText};
use bo_acquisition::prelude::*;
use gp_core::{learn_structure_random, StructureBounds, StructureHypers};
use std::sync::Arc;

/// The problems (table columns): label, short name for the claims.
const PROBLEMS: [(&str, &str); 2] = [
    ("Push 14-D", "14-D pushing"),
    ("Walker 25-D", "the 25-D walker"),
];

/// The S-random structure of one repeat: labels and hyperparameters, and its log-likelihood.
struct Learnt {
    z: Vec<usize>,
    hypers: StructureHypers,
    log_lik: f64,
}

/// S-random (§5.3) on `n_points` uniform random noise-free evaluations of `obj` (unit cube).
fn s_random(
    obj: &dyn Objective,
    n_points: usize,
    n_candidates: usize,
    seed: u64,
) -> anyhow::Result<Learnt> {
    let (x, y) = unit_design(obj, n_points, seed)?;
    let r = learn_structure_random(
        x.as_ref(),
        &y,
        n_candidates,
        &StructureBounds::default(),
        seed,
    )?;
    Ok(Learnt {
        z: r.z,
        hypers: r.hypers,
        log_lik: r.loglik,
    })
}

/// Groups of dimensions of a learnt structure, for the report.
fn groups(l: &Learnt) -> Vec<Vec<usize>> {
    (0..l.hypers.n_labels())
        .map(|label| {
            (0..l.z.len())
                .filter(|&j| l.z[j] == label)
                .collect::<Vec<_>>()
        })
        .filter(|g| !g.is_empty())
        .collect()
}

/// Mean ± SD over the successful runs of (problem `p`, method `m`) of the best noise-free value
/// sampled (initial design included): the raw score behind the regret.
fn best_sampled(suite: &Suite, p: usize, m: usize) -> Option<(f64, f64)> {
    let best: Vec<f64> = suite.traces[p][m]
        .iter()
        .flatten()
        .filter_map(|t| t.as_ref().ok())
        .map(|t| t.f_x.iter().fold(t.best_init, |a, &b| a.max(b)))
        .collect();
    (!best.is_empty()).then(|| mean_sd(&best))
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<ClaimRow>> {
    use rayon::prelude::*;
    // (repeats, iterations, candidates, S-random points, S-random candidates)
    let (repeats, iterations, candidates, n_points, n_structs) = match args.profile {
        Profile::Smoke => (1, 3, 200, 40, 20),
        Profile::Quick => (2, 40, 500, 200, 1_000),
        Profile::Full => (10, 500, 10_000, 500, 10_000),
    };
    let budget = Budget::new(iterations, candidates, iterations);
    let objectives: [Arc<dyn Objective>; 2] = [
        Arc::new(bo_benchmarks::push14()),
        Arc::new(bo_benchmarks::Walker25::new()),
    ];
    // Structure of (problem p, repeat r) from `sub_seed(…, "ch6/e6/structure", 1000 p + r)`.
    let jobs: Vec<(usize, usize)> = (0..2)
        .flat_map(|p| (0..repeats).map(move |r| (p, r)))
        .collect();
    let flat: Vec<Learnt> = jobs
        .par_iter()
        .map(|&(p, r)| {
            s_random(
                objectives[p].as_ref(),
                n_points,
                n_structs,
                sub_seed(args.seed, "ch6/e6/structure", (1000 * p + r) as u64),
            )
        })
        .collect::<anyhow::Result<_>>()?;
    let mut flat = flat.into_iter();
    let learnt: Vec<Vec<Learnt>> = (0..2)
        .map(|_| flat.by_ref().take(repeats).collect())
        .collect();
    let config = |p: usize, r: usize, m: &Method| {
        additive_config(
            *m,
            learnt[p][r].z.clone(),
            learnt[p][r].hypers.clone(),
            &budget,
        )
    };
    let run = runner::run(
        args,
        Experiment {
            exp: "e6",
            problems: vec![
                Problem::same(PROBLEMS[0].0, objectives[0].clone(), repeats, 1, false),
                Problem::same(PROBLEMS[1].0, objectives[1].clone(), repeats, 1, true),
            ],
            methods: METHODS.iter().map(|(l, m)| run_spec(l, *m)).collect(),
            repeats,
            budget,
            config: &config,
        },
    )?;
    let suite = &run.suite;
    let stats = |p: usize, l: &str| {
        suite
            .method(l)
            .and_then(|m| suite.stats(p, m))
            .filter(|s| s.n > 0)
            .map(|s| s.r_final)
            .unwrap_or((f64::NAN, f64::NAN))
    };
    let f_ref = suite.f_star[1].first().copied().unwrap_or(f64::NAN);
    let claims: Vec<Claim> = PROBLEMS
        .iter()
        .enumerate()
        .map(|(p, (_, what))| {
            let (ucb, ucb_sd) = stats(p, "Add-GP-UCB");
            let (g, r) = (stats(p, "Add-MES-G").0, stats(p, "Add-MES-R").0);
            let against = if p == 0 {
                "f* = 11.0727".to_string()
            } else {
                format!("f_ref = {f_ref:.4} m/s")
            };
            Claim {
                claim: format!(
                    "E6: Add-MES is competitive with Add-GP-UCB on {what} (final r_T within one SD)"
                ),
                reference: "thesis Fig. 6-6 (qualitative)".into(),
                ours: format!(
                    "r_T ({against}): Add-GP-UCB {ucb:.3} (SD {ucb_sd:.3}), Add-MES-G {g:.3}, \
                     Add-MES-R {r:.3}"
                ),
                rule: "mean r_T of Add-MES-G and of Add-MES-R ≤ Add-GP-UCB mean + 1 SD of \
                       Add-GP-UCB [A]"
                    .into(),
                pass: g <= ucb + ucb_sd && r <= ucb + ucb_sd,
            }
        })
        .collect();
    let labels = METHODS.map(|(l, _)| l);
    let claims = gate_all(suite, claims, &[&labels, &labels]);
    let structures: String = PROBLEMS
        .iter()
        .zip(&learnt)
        .flat_map(|((name, _), ls)| {
            ls.iter().enumerate().map(move |(i, l)| {
                let g = groups(l);
                format!(
                    "* {name}, repeat {i}: {} groups {:?}, log-likelihood {:.2}\n",
                    g.len(),
                    g,
                    l.log_lik
                )
            })
        })
        .collect();
    let setting = format!(
        "**Push 14-D:** push-14D (two robots, two objects; kitchen-sim through bo-benchmarks), \
         f* = 11.0727, noisy execution (velocity noise N(0, 0.01²)), regret of the best \
         noise-free value. **Walker 25-D:** the three-link planar biped of Westervelt et al. \
         (2007) under its feedback-linearising controller (bo-benchmarks `Walker25`): input the \
         initial stance velocity ω ∈ [1, 10] and a 3 × 8 matrix of virtual-constraint \
         coefficients in [−2, 2] (column-major, row k mod 3 for step k), up to 20 steps within \
         5 s, RK45 (rtol 1e−5, atol 1e−6) with strike and fall events; score = hip travel / 5 s \
         (m/s), 0 when the simulation fails; noise-free. It has no known optimum, so its regret \
         is against f_ref = {f_ref:.4} m/s, the best noise-free value seen in any run of any \
         method (P9); the raw best speeds are in the last column. Both: S-random per repeat, \
         the best of {n_structs} random (structure, hyperparameter) candidates by marginal \
         likelihood on {n_points} uniform random evaluations (not part of the BO data), then \
         fixed. {repeats} repeats, 1 shared random initial point, T = {iterations} iterations, \
         {candidates} random candidates per group, K = 1 per group, `BoOptimizer` with the \
         learnt `AdditiveModel`."
    );
    let (mut header, mut rows) = suite.regret_table(false, None);
    header.push(format!("{} best speed (m/s)", PROBLEMS[1].0));
    for (m, row) in rows.iter_mut().enumerate() {
        row.push(match (&suite.methods[m], best_sampled(suite, 1, m)) {
            (MethodSpec::NotRun { .. }, _) => "not run".into(),
            (_, None) => "failed".into(),
            (_, Some((mu, sd))) => pm(mu, sd),
        });
    }
    run.write(
        args,
        ReportText {
            title: "Chapter 6 — E6: 14-D pushing and the 25-D walker with learnt additive \
                    structure (Fig. 6-6)",
            setting,
            table_title: "Final simple regret r_T (and the walker's best speed)",
            table: (header, rows),
            extra: format!("Learnt structures:\n\n{structures}"),
            figure: ("fig6-6.png", 2),
            simple_only: true,
        },
        &claims,
    )?;
    Ok(claims)
}
