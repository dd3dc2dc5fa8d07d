//! E2 — Fig. 6-3, Table 6.2: Eggholder 2-D, Shekel (4-D, m = 10, P5), Michalewicz 10/5/2-D
//! and Hartmann-6, noise-free, H-once per run (ML-II on uniform random points, then fixed), one
//! shared initial point per repeat; final inference regret `R_T` against the known optima.

use super::super::{sub_seed, Claim, Profile, ReproduceArgs};
use super::common::*;
use super::runner::{
    self, gate_all, thesis_cell, thesis_text, ClaimRow, Experiment, Problem, ReportText,
};
use crate::reproduce::keys::hash_f64s;
use bo_acquisition::prelude::*;
use bo_benchmarks::synthetic::{Eggholder, Hartmann6, Michalewicz, Shekel};
use gp_core::fit::{fit_ml2, Ml2Options};
use gp_core::{FitOptions, SeArd};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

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
    thesis_cell(THESIS, label, p)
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

/// Everything an H-once fit (§1.4) is computed from, so that a cached fit is used only when
/// all of it matches ([`super::setup`]): the objective and its box, the design's size, seed and
/// values (hashed), and the ML-II starts, bounds and options, which [`fit_planned`] takes
/// from here (so what the key records is what the fit used).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct FitKey {
    /// The objective's name.
    objective: String,
    /// Its box.
    bounds: Vec<(f64, f64)>,
    /// Uniform random evaluations of the design.
    n: usize,
    /// Seed of the design and of the ML-II restarts.
    seed: u64,
    /// [`hash_f64s`] of the design inputs (unit cube, row by row) and then its values.
    design: String,
    /// ML-II random restarts.
    restarts: usize,
    /// L-BFGS iterations per start.
    max_iters: usize,
    /// The starting kernel, with the bounds of its log-parameters.
    start: SeArd,
    /// The starting noise variance.
    noise_start: f64,
    /// Bounds on `log σ²`.
    noise_bounds: (f64, f64),
    /// The GP's fit options.
    fit_options: FitOptions,
}

/// A fitted H-once model: the value of a cache entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct HOnce {
    kernel: SeArd,
    noise_var: f64,
}

/// The design of an H-once fit and its [`FitKey`]: `n` uniform random noise-free evaluations
/// (unit cube), `restarts` random restarts; the start is `s² = var(y)`, `ℓ = 0.3`,
/// `σ² = 0.01·var(y)`.
///
/// `y` stays raw (§0: not standardised), so the bounds on `s²` and `σ²` are taken relative to
/// `v = var(y)`: `s² ∈ [1e-4 v, 1e4 v]`, `σ² ∈ [1e-6 v, 10 v]` (gp-core's defaults, which are
/// absolute, at `v = 1`). Then the fit is scale-equivariant: `c·f` gets `c² s²`, `c² σ²` and
/// the same `ℓ`. With the absolute defaults Eggholder (`var(y) ≈ 1e5`) ended at `s² = 1e4` and
/// `σ² = 10`, both upper bounds, and made up for it with `ℓ ≈ 0.01`.
fn plan_fit(
    obj: &dyn Objective,
    n: usize,
    restarts: usize,
    seed: u64,
) -> anyhow::Result<(faer::Mat<f64>, Vec<f64>, FitKey)> {
    let d = obj.dim();
    let (x, y) = unit_design(obj, n, seed)?;
    let (_, sd) = mean_sd(&y);
    let var = (sd * sd).max(1e-12);
    let kernel = SeArd::isotropic(var, 0.3, d)?;
    let mut bounds = kernel.bounds.clone();
    bounds[0] = ((1e-4 * var).ln(), (1e4 * var).ln());
    let inputs = (0..x.nrows()).flat_map(|i| (0..x.ncols()).map(move |j| (i, j)));
    let design = hash_f64s(inputs.map(|(i, j)| x[(i, j)]).chain(y.iter().copied()));
    let key = FitKey {
        objective: obj.name().to_string(),
        bounds: obj.bounds(),
        n,
        seed,
        design,
        restarts,
        max_iters: Ml2Options::default().max_iters,
        start: kernel.with_bounds(bounds)?,
        noise_start: 0.01 * var,
        noise_bounds: ((1e-6 * var).ln(), (10.0 * var).ln()),
        fit_options: FitOptions::default(),
    };
    Ok((x, y, key))
}

/// ML-II on the design of [`plan_fit`] with the starts, bounds and options of its key.
fn fit_planned(x: &faer::Mat<f64>, y: &[f64], key: &FitKey) -> anyhow::Result<HOnce> {
    let gp = fit_ml2(
        key.start.clone(),
        x.as_ref(),
        y,
        key.noise_start,
        key.fit_options,
        &Ml2Options {
            restarts: key.restarts,
            max_iters: key.max_iters,
            seed: key.seed,
            noise_bounds: key.noise_bounds,
            ..Default::default()
        },
    )?;
    Ok(HOnce {
        kernel: gp.kernel().clone(),
        noise_var: gp.model_noise_var(),
    })
}

/// The H-once fit of `obj` (see [`plan_fit`]).
#[cfg(test)]
fn fit_once(
    obj: &dyn Objective,
    n: usize,
    restarts: usize,
    seed: u64,
) -> anyhow::Result<(SeArd, f64)> {
    let (x, y, key) = plan_fit(obj, n, restarts, seed)?;
    let h = fit_planned(&x, &y, &key)?;
    Ok((h.kernel, h.noise_var))
}

/// The E2 budget of a profile.
pub struct Settings {
    /// Repeats per function.
    pub repeats: usize,
    /// BO budget.
    pub budget: Budget,
    /// H-once random evaluations (1000 in §8).
    pub n_fit: usize,
    /// ML-II restarts of H-once.
    pub restarts: usize,
}

impl Settings {
    /// Smoke, quick and full (§8: 10 repeats, T = 200, 10 000 candidates, 1000 points).
    pub fn of(profile: Profile) -> Self {
        let (repeats, iterations, candidates, n_fit, restarts) = match profile {
            Profile::Smoke => (1, 4, 300, 60, 1),
            Profile::Quick => (3, 30, 1_000, 300, 3),
            Profile::Full => (10, 200, 10_000, 1_000, 5),
        };
        Self {
            repeats,
            budget: Budget::new(iterations, candidates, 1),
            n_fit,
            restarts,
        }
    }
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Vec<ClaimRow>> {
    run_with(args, Settings::of(args.profile))
}

/// [`run`] with the budget `s` (`--repeats` still overrides its repeats).
pub fn run_with(args: &ReproduceArgs, s: Settings) -> anyhow::Result<Vec<ClaimRow>> {
    let Settings {
        repeats,
        budget,
        n_fit,
        restarts,
    } = s;
    let (repeats, cut) = repeats_override(args, repeats);
    let objs = objectives()?;
    // The job folder's lock and set-up cache before the fits: a resumed or extended run
    // loads them (≈ 720 s at the full budget) instead of refitting.
    let session = runner::open(args, "e2")?;
    // H-once per run (§8): a fit on fresh random points for every (function, repeat), shared
    // by the methods of the repeat (they would draw the same points from the same seed); the
    // fits run in parallel over (function, repeat). The design is drawn (cheap) even for a
    // cached fit, so the cache entry is checked against its values.
    let fit_start = std::time::Instant::now();
    let hypers: Vec<Vec<(SeArd, f64)>> = {
        use rayon::prelude::*;
        let jobs: Vec<(usize, usize)> = (0..objs.len())
            .flat_map(|p| (0..repeats).map(move |r| (p, r)))
            .collect();
        let mut fits = jobs
            .par_iter()
            .map(|&(p, r)| -> anyhow::Result<(SeArd, f64)> {
                let seed = sub_seed(args.seed, "ch6/e2/fit", (p * 1000 + r) as u64);
                let (x, y, key) = plan_fit(objs[p].as_ref(), n_fit, restarts, seed)?;
                let h = session
                    .setup
                    .get_or_compute("h-once", PROBLEMS[p], r, &key, || fit_planned(&x, &y, &key))?;
                Ok((h.kernel, h.noise_var))
            })
            .collect::<anyhow::Result<Vec<_>>>()?
            .into_iter();
        (0..objs.len())
            .map(|_| fits.by_ref().take(repeats).collect())
            .collect()
    };
    let fit_s = fit_start.elapsed().as_secs_f64();
    let fit_counts = session.setup.counts();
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
        let (kernel, noise) = &hypers[p][r];
        bo_config(method, kernel.clone(), *noise, HyperRegime::Fixed, &budget)
    };
    let problems = PROBLEMS
        .iter()
        .zip(&objs)
        .map(|(name, o)| Problem::same(name, o.clone(), repeats, 1, true))
        .collect();
    let run = runner::run_in(
        args,
        session,
        Experiment {
            exp: "e2",
            problems,
            methods: table_methods(EstTarget::Estimate),
            repeats,
            budget,
            config: &config,
        },
    )?;
    let th = |l: &str, p: usize| thesis_text(THESIS, l, p);
    let table = run.suite.regret_table(true, Some(&th));
    let (sh, srows) = run.suite.regret_table(false, None);
    std::fs::write(run.dir.join("simple_regret.csv"), csv_table(&sh, &srows))?;
    let claims = claims(&run.suite);
    let hyper_notes: String = PROBLEMS
        .iter()
        .zip(&hypers)
        .map(|(p, hs)| {
            let (k, n) = &hs[0];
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
    let setting = format!(
        "{repeats} repeats{cut}, T = {} iterations, {} random candidates, noise-free objectives on \
         the unit cube. H-once per run (§1.4, §8): for every (function, repeat) ML-II \
         ({restarts} restarts) on {n_fit} fresh uniform random evaluations, then fixed; the \
         methods of a repeat share that fit (the same points from the same seed). EST uses the \
         known optimum f*; PES samples {PES_K} x*. One uniform random initial point per repeat, \
         shared by the methods. The H-once fits took {fit_s:.1} s of the wall time ({} loaded \
         from the set-up cache in `jobs/`, {} fitted).",
        budget.iterations,
        budget.candidates,
        fit_counts.loaded,
        fit_counts.computed,
    );
    run.write(
        args,
        ReportText {
            title: "Chapter 6 — E2: optimisation test functions (Fig. 6-3, Table 6.2)",
            setting,
            table_title: "Table 6.2: inference regret R_T (ours vs thesis)",
            table,
            extra: format!(
                "### Simple regret r_T\n\n{}\nFitted hyperparameters of repeat 0:\n\n{hyper_notes}",
                md_table(&sh, &srows)
            ),
            figure: ("fig6-3.png", 4),
            simple_only: false,
        },
        &claims,
    )?;
    Ok(claims)
}

/// The table rows of E2.
const ROWS: [&str; 8] = ["UCB", "PI", "EI", "EST", "ES", "PES", "MES-R", "MES-G"];

/// The claims of E2, each with the rows it needs (a claim over the cells of the methods that
/// ran needs one of them; a ranking over all methods needs every row).
#[allow(clippy::needless_range_loop)]
fn claims(suite: &Suite) -> Vec<ClaimRow> {
    let mut out = Vec::new();
    let ran = ROWS;
    let cells_of: Vec<&str> = ROWS
        .iter()
        .copied()
        .filter(|l| {
            matches!(
                suite.method(l).map(|m| &suite.methods[m]),
                Some(MethodSpec::Run { .. })
            )
        })
        .collect();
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
            "{ok}/{total} cells of {}{}",
            cells_of.join(", "),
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
    out.extend(thesis_text_claims(suite, &ran));
    let group: &[&str] = &["UCB", "PI", "EI", "EST", "MES-G"];
    // Criterion 1 needs one row that ran (all of them when none did).
    let cells: &[&str] = if cells_of.is_empty() { &ROWS } else { &[] };
    gate_all(
        suite,
        out,
        &[
            cells,
            &["MES-G", "UCB"],
            group,
            group,
            &ROWS,
            &["PES", "MES-G", "MES-R", "EST"],
            &ROWS,
            &ROWS,
        ],
    )
}

/// Rank (1 = best, ties averaged) of each of `labels` by mean final regret on problem `p`;
/// methods that did not run are left out.
fn ranks(suite: &Suite, labels: &[&str], p: usize, inference: bool) -> Vec<(String, f64)> {
    let vals: Vec<(&str, f64)> = labels
        .iter()
        .filter_map(|l| suite.final_mean(p, l, inference).map(|v| (*l, v)))
        .collect();
    vals.iter()
        .map(|&(l, v)| {
            let below = vals.iter().filter(|x| x.1 < v).count() as f64;
            let ties = vals.iter().filter(|x| x.1 == v).count() as f64;
            (l.to_string(), below + (ties + 1.0) / 2.0)
        })
        .collect()
}

/// The [T] claims of §8 E2 with [A] rules that the thesis' own Table 6.2 satisfies.
fn thesis_text_claims(suite: &Suite, ran: &[&str]) -> Vec<Claim> {
    let mut out = Vec::new();
    let rank_of = |p: usize, l: &str, inf: bool| {
        ranks(suite, ran, p, inf)
            .into_iter()
            .find(|x| x.0 == l)
            .map(|x| x.1)
            .unwrap_or(f64::NAN)
    };
    let n_ran = ranks(suite, ran, 0, false).len() as f64;
    let (egg, m2) = (rank_of(0, "PES", false), rank_of(4, "PES", false));
    out.push(Claim {
        claim: "E2: PES is strong on Eggholder and Mich-2 (simple regret, Fig. 6-3)".into(),
        reference: "thesis Fig. 6-3 (no numbers)".into(),
        ours: format!("PES r_T rank: Eggholder {egg:.1}, Mich-2 {m2:.1} of {n_ran}"),
        rule: "PES's mean r_T in the better half of the methods that ran on both [A]".into(),
        pass: egg <= n_ran / 2.0 && m2 <= n_ran / 2.0,
    });
    let f = |p: usize, l: &str| suite.final_mean(p, l, true).unwrap_or(f64::NAN);
    let high = [1usize, 2, 3, 5];
    let detail: Vec<String> = high
        .iter()
        .map(|&p| {
            let best = ["MES-G", "MES-R", "EST"]
                .iter()
                .map(|l| f(p, l))
                .fold(f64::INFINITY, f64::min);
            format!(
                "{}: best MES/EST {best:.3} vs PES {:.3}",
                PROBLEMS[p],
                f(p, "PES")
            )
        })
        .collect();
    out.push(Claim {
        claim: "E2: MES/EST beat PES in higher dimensions".into(),
        reference: "Table 6.2 (Shekel 5.45 vs 8.73, Mich-10 4.49 vs 5.17, Mich-5 1.72 vs 1.95, Hart-6 0.03 vs 0.42)".into(),
        ours: detail.join("; "),
        rule: "min(MES-G, MES-R, EST) mean R_T < PES on Shekel, Mich-10, Mich-5, Hart-6 [A]".into(),
        pass: high.iter().all(|&p| {
            ["MES-G", "MES-R", "EST"]
                .iter()
                .map(|l| f(p, l))
                .fold(f64::INFINITY, f64::min)
                < f(p, "PES")
        }),
    });
    let wins: Vec<&str> = (0..PROBLEMS.len())
        .filter(|&p| rank_of(p, "MES-G", false) < 1.5)
        .map(|p| PROBLEMS[p])
        .collect();
    out.push(Claim {
        claim: "E2: MES-G has the lowest simple regret on 3 of 6 functions".into(),
        reference: "thesis Fig. 6-3 text".into(),
        ours: format!("lowest mean r_T on {} ({})", wins.len(), wins.join(", ")),
        rule: "MES-G has the (untied) lowest mean r_T on ≥ 3 functions".into(),
        pass: wins.len() >= 3,
    });
    let mean_rank = |l: &str| {
        (0..PROBLEMS.len())
            .map(|p| rank_of(p, l, true))
            .sum::<f64>()
            / PROBLEMS.len() as f64
    };
    let mut order: Vec<(&str, f64)> = ran.iter().map(|l| (*l, mean_rank(l))).collect();
    order.retain(|x| x.1.is_finite());
    order.sort_by(|a, b| a.1.total_cmp(&b.1));
    let pos = |l: &str| order.iter().position(|x| x.0 == l).unwrap_or(usize::MAX);
    out.push(Claim {
        claim: "E2: EST and MES-G have the best inference regret overall".into(),
        reference: "Table 6.2 mean ranks: MES-G 2.25 (1st), PI 3.25, EST 3.67 (3rd)".into(),
        ours: order
            .iter()
            .map(|(l, r)| format!("{l} {r:.2}"))
            .collect::<Vec<_>>()
            .join(", "),
        rule: "mean R_T rank over the 6 functions: MES-G 1st and EST in the top 3 [A]".into(),
        pass: pos("MES-G") == 0 && pos("EST") <= 2,
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use bo_benchmarks::synthetic::Branin;

    /// `c·f` for an objective `f` (same box, same optimum scaled).
    struct Scaled<O>(O, f64);

    impl<O: Objective> Objective for Scaled<O> {
        fn name(&self) -> &str {
            "scaled"
        }
        fn dim(&self) -> usize {
            self.0.dim()
        }
        fn bounds(&self) -> Vec<(f64, f64)> {
            self.0.bounds()
        }
        fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
            Ok(self.1 * self.0.eval(x)?)
        }
        fn optimum(&self) -> Option<f64> {
            self.0.optimum().map(|v| self.1 * v)
        }
    }

    /// H-once is scale-equivariant (the ML-II objective in log-parameters only shifts by
    /// `n log c` when `y → c y`, `s² → c² s²`, `σ² → c² σ²`, and so do the bounds and starts):
    /// Branin (var(y) ≈ 2.6e3 on 40 points) and 100·Branin (≈ 2.6e7, far above gp-core's
    /// absolute s² bound 1e4) get the same lengthscales and c²-scaled variances, and the
    /// scaled fit is not stuck at a bound.
    #[test]
    fn h_once_fit_is_scale_equivariant() {
        let c = 100.0;
        let (k1, n1) = fit_once(&Branin::new(), 40, 2, 5).expect("fit f");
        let (k2, n2) = fit_once(&Scaled(Branin::new(), c), 40, 2, 5).expect("fit c f");
        let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs());
        assert!(
            rel(k2.signal_var, c * c * k1.signal_var) < 1e-3,
            "{k1:?} {k2:?}"
        );
        assert!(rel(n2, c * c * n1) < 1e-2, "{n1} {n2}");
        for (a, b) in k1.lengthscales.iter().zip(&k2.lengthscales) {
            assert!(rel(*a, *b) < 1e-3, "{k1:?} {k2:?}");
        }
        let hi = k2.bounds[0].1;
        assert!(k2.signal_var.ln() < hi - 1.0, "s² at its bound: {k2:?}");
    }
}
