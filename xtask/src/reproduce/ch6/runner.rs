//! The one runner of the BO experiments E1–E6 (spec ch. 6 §6.1, §8): an experiment states its
//! problems, methods, budget and per-run `BoConfig`; the runner draws the shared initial
//! designs and noise streams from the master seed, runs every (problem, repeat, method) job on
//! the rayon pool, logs `runs.jsonl`, and writes `summary.csv`, `curves.csv`, the regret figure
//! and `report.md` with the experiment's claims.

use super::super::{experiment_dir, progress, sub_seed, write_report_rows, Claim, ReproduceArgs};
use super::common::*;
use bo_acquisition::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// One problem of an experiment (a table column): an objective per repeat and its design.
pub struct Problem {
    /// Column label.
    pub name: String,
    /// `objectives[r]`: the objective of repeat `r`.
    pub objectives: Vec<Arc<dyn Objective>>,
    /// Size of the uniform random initial design shared by the methods of a repeat.
    pub n_init: usize,
    /// Observed without noise (`eval`) rather than with the objective's `eval_noisy`.
    pub noise_free: bool,
}

impl Problem {
    /// The same objective in every one of `repeats` repeats.
    pub fn same(
        name: &str,
        objective: Arc<dyn Objective>,
        repeats: usize,
        n_init: usize,
        noise_free: bool,
    ) -> Self {
        Self {
            name: name.into(),
            objectives: vec![objective; repeats],
            n_init,
            noise_free,
        }
    }
}

/// The BoConfig of (problem, repeat, method); the runner sets its `n_init` and `seed`.
pub type ConfigFn<'a> = &'a (dyn Fn(usize, usize, &Method) -> BoConfig + Sync);

/// What an experiment states; everything else is the runner's.
pub struct Experiment<'a> {
    /// `"e1"` … `"e6"`: the results folder and the seed tags `ch6/<exp>/{init,noise,bo}`.
    pub exp: &'static str,
    /// Table columns.
    pub problems: Vec<Problem>,
    /// Table rows.
    pub methods: Vec<MethodSpec>,
    /// Repeats per problem.
    pub repeats: usize,
    /// Iterations, candidates, recommendation period.
    pub budget: Budget,
    /// Per-run configuration.
    pub config: ConfigFn<'a>,
}

/// A finished experiment: its folder, the runs and the wall clock.
pub struct Finished {
    /// `results/ch6/<exp>/`.
    pub dir: PathBuf,
    /// Every run with its regret statistics.
    pub suite: Suite,
    start: Instant,
}

/// Runs every job of `exp`: initial design of problem `p`, repeat `r` from
/// `sub_seed(master, "ch6/<exp>/init", 1000 p + r)`, observation noise from `…/noise`, the
/// run's own random stream from `…/bo` (the same for every method of a repeat).
/// Rows of an experiment left out by `--methods` become [`MethodSpec::NotRun`] with
/// [`LEFT_OUT`] (the labels were checked against the chapter's rows by `ch6::run`).
pub fn run(args: &ReproduceArgs, mut exp: Experiment<'_>) -> anyhow::Result<Finished> {
    let start = Instant::now();
    exp.methods = apply_filter(exp.methods, args.method_filter().as_deref());
    let dir = experiment_dir(args, "ch6", exp.exp)?;
    let key = |p: usize, r: usize| (p * 1000 + r) as u64;
    let tag = |what: &str| format!("ch6/{}/{what}", exp.exp);
    let init: Vec<Vec<Vec<Vec<f64>>>> = exp
        .problems
        .iter()
        .enumerate()
        .map(|(p, pr)| {
            (0..exp.repeats)
                .map(|r| {
                    random_points(
                        &pr.objectives[r].bounds(),
                        pr.n_init,
                        sub_seed(args.seed, &tag("init"), key(p, r)),
                    )
                })
                .collect()
        })
        .collect();
    let n_run = exp
        .methods
        .iter()
        .filter(|m| matches!(m, MethodSpec::Run { .. }))
        .count();
    let bar = progress(
        args,
        (exp.problems.len() * exp.repeats * n_run) as u64,
        &format!("ch6 {}", exp.exp),
    );
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let (seed, n_inits) = (
        args.seed,
        exp.problems.iter().map(|p| p.n_init).collect::<Vec<_>>(),
    );
    let bo_tag = tag("bo");
    let noise_tag = tag("noise");
    let latent = args.latent_variance;
    let config = |p: usize, r: usize, m: &Method| {
        let mut c = (exp.config)(p, r, m);
        if latent {
            c.mode = gp_core::VarianceMode::Latent;
        }
        c.n_init = n_inits[p];
        c.seed = sub_seed(seed, &bo_tag, key(p, r));
        c
    };
    let noise_seed = |p: usize, r: usize| sub_seed(seed, &noise_tag, key(p, r));
    let suite = run_suite(
        SuiteSpec {
            problems: exp.problems.iter().map(|p| p.name.clone()).collect(),
            methods: exp.methods,
            repeats: exp.repeats,
            budget: exp.budget,
            noise_free: exp.problems.iter().map(|p| p.noise_free).collect(),
            objectives: exp.problems.into_iter().map(|p| p.objectives).collect(),
            init,
            config: &config,
            noise_seed: &noise_seed,
        },
        &log,
        &bar,
    )?;
    bar.finish_and_clear();
    Ok(Finished { dir, suite, start })
}

/// What `report.md` says besides the claims.
pub struct ReportText<'a> {
    /// Report title.
    pub title: &'a str,
    /// Setting description (first paragraph).
    pub setting: String,
    /// Heading of the main table (also `summary.csv`).
    pub table_title: &'a str,
    /// The main table.
    pub table: (Vec<String>, Vec<Vec<String>>),
    /// Further markdown after the table.
    pub extra: String,
    /// Figure file and panel columns.
    pub figure: (&'a str, usize),
    /// Only the simple-regret panels (E5, E6) instead of simple and inference regret.
    pub simple_only: bool,
}

impl Finished {
    /// Writes `summary.csv` (the main table), `curves.csv`, the figure and `report.md`.
    pub fn write(
        &self,
        args: &ReproduceArgs,
        text: ReportText<'_>,
        claims: &[ClaimRow],
    ) -> anyhow::Result<()> {
        let (header, rows) = &text.table;
        std::fs::write(self.dir.join("summary.csv"), csv_table(header, rows))?;
        write_curves_csv(&self.dir.join("curves.csv"), &self.suite.curve_rows())?;
        let panels: Vec<_> = self
            .suite
            .panels(None)
            .into_iter()
            .filter(|p| !text.simple_only || p.1.starts_with("simple"))
            .collect();
        plot_panels(&self.dir.join(text.figure.0), &panels, text.figure.1)?;
        let variance = if args.latent_variance {
            "\n\n**Variant (`--latent-variance`):** every acquisition uses the latent \
             predictive variance `v_f` instead of the reference code's noisy `v_f + σ²` (an \
             [A] variant, not the thesis protocol)."
        } else {
            ""
        };
        let body = format!(
            "{}{variance}\n\n{}\n### {}\n\n{}\n{}\nFigure: `{}` (mean ± 1 SD over repeats).\n\n{}",
            text.setting,
            not_run_notes(&self.suite.methods),
            text.table_title,
            md_table(header, rows),
            text.extra,
            text.figure.0,
            self.suite.failure_notes()
        );
        write_report_rows(
            &self.dir,
            text.title,
            args,
            &body,
            claims,
            self.start.elapsed().as_secs_f64(),
        )
    }

    /// Final mean regret of (problem, method label), NaN when it did not run.
    pub fn final_mean(&self, p: usize, label: &str, inference: bool) -> f64 {
        self.suite
            .final_mean(p, label, inference)
            .unwrap_or(f64::NAN)
    }
}

/// The thesis cell `mean±sd` of a table given as `(label, [(mean, sd); columns])`.
pub fn thesis_cell<const N: usize>(
    table: &[(&str, [(f64, f64); N])],
    label: &str,
    p: usize,
) -> Option<(f64, f64)> {
    table.iter().find(|(l, _)| *l == label).map(|(_, v)| v[p])
}

/// [`thesis_cell`] formatted with two decimals (as printed in the thesis).
pub fn thesis_text<const N: usize>(
    table: &[(&str, [(f64, f64); N])],
    label: &str,
    p: usize,
) -> Option<String> {
    thesis_cell(table, label, p).map(|(m, s)| format!("{m:.2}±{s:.2}"))
}

/// A claim "`label`'s mean final regret ≤ each of `others`" on problem `p`.
pub fn no_worse_claim(
    run: &Finished,
    p: usize,
    label: &str,
    others: &[&str],
    inference: bool,
    claim: &str,
    reference: &str,
) -> Claim {
    let f = |l: &str| run.final_mean(p, l, inference);
    let mine = f(label);
    Claim {
        claim: claim.into(),
        reference: reference.into(),
        ours: std::iter::once(format!("{label} {mine:.3}"))
            .chain(others.iter().map(|l| format!("{l} {:.3}", f(l))))
            .collect::<Vec<_>>()
            .join(", "),
        rule: format!("{label} ≤ each of {}", others.join(", ")),
        pass: others.iter().all(|l| mine <= f(l)),
    }
}

/// Why a row did not run when `--methods` left it out.
pub const LEFT_OUT: &str = "left out by `--methods`";

/// `methods` with every runnable row whose label is not in `filter` turned into
/// [`MethodSpec::NotRun`] with [`LEFT_OUT`] (`None`: all rows kept).
pub fn apply_filter(methods: Vec<MethodSpec>, filter: Option<&[String]>) -> Vec<MethodSpec> {
    let Some(keep) = filter else {
        return methods;
    };
    methods
        .into_iter()
        .map(|m| match m {
            MethodSpec::Run { ref label, .. } if !keep.iter().any(|k| k == label) => {
                MethodSpec::NotRun {
                    label: label.clone(),
                    reason: LEFT_OUT.into(),
                }
            }
            other => other,
        })
        .collect()
}

/// A claim of a report, with why it was not checked (`Some`) when a method it needs did not
/// run; see [`super::super::write_report_rows`].
pub type ClaimRow = (Claim, Option<String>);

/// `claim` as checked when every row of `needs` ran in `suite`; otherwise "not run", naming
/// the rows that did not run and why (left out by `--methods`, or not in this build), so that
/// a verdict computed from a missing method's NaN never reads as PASS or FAIL.
pub fn needs(suite: &Suite, needs: &[&str], claim: Claim) -> ClaimRow {
    let mut missing = Vec::new();
    let mut reasons: Vec<&str> = Vec::new();
    for &l in needs {
        let reason = match suite.method(l).map(|m| &suite.methods[m]) {
            Some(MethodSpec::Run { .. }) => continue,
            Some(MethodSpec::NotRun { reason, .. }) if reason == ENTROPY_NOT_RUN => {
                "not in this build: feature `entropy-baselines` off"
            }
            Some(MethodSpec::NotRun { reason, .. }) => reason.as_str(),
            None => "not a row of this experiment",
        };
        missing.push(l);
        if !reasons.contains(&reason) {
            reasons.push(reason);
        }
    }
    if missing.is_empty() {
        (claim, None)
    } else {
        let why = format!(
            "not run: needs {} ({})",
            missing.join(", "),
            reasons.join("; ")
        );
        (claim, Some(why))
    }
}

/// The checked claims of `rows` (what the chapter's outcome counts).
pub fn checked(rows: &[ClaimRow]) -> Vec<Claim> {
    rows.iter()
        .filter(|(_, n)| n.is_none())
        .map(|(c, _)| c.clone())
        .collect()
}

/// [`needs`] for each claim of `claims` with the rows it needs, in order.
pub fn gate_all(suite: &Suite, claims: Vec<Claim>, rows: &[&[&str]]) -> Vec<ClaimRow> {
    assert_eq!(
        claims.len(),
        rows.len(),
        "one list of needed rows per claim"
    );
    claims
        .into_iter()
        .zip(rows)
        .map(|(c, r)| needs(suite, r, c))
        .collect()
}
