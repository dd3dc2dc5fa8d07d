//! The one runner of the BO experiments E1–E6 (spec ch. 6 §6.1, §8): an experiment states its
//! problems, methods, budget and per-run `BoConfig`; the runner draws the shared initial
//! designs and noise streams from the master seed, runs every (problem, repeat, method) job on
//! the rayon pool, logs `runs.jsonl`, and writes `summary.csv`, `curves.csv`, the regret figure
//! and `report.md` with the experiment's claims.
//!
//! **Resume.** Every job checkpoints itself after every iteration in
//! `<out>/ch6/<exp>/jobs/<profile>-seed<seed>/<slug>.{optimizer,run}.json` ([`super::jobs`]): the optimiser's
//! `BoState` and the partial trace with its JSONL lines. A later process with the same `--out`
//! loads the jobs that finished (finished jobs are kept, never deleted), continues the
//! interrupted ones after their last iteration (bit-identical to an uninterrupted run: same
//! `x`, `y` and regrets), and runs only the others. So runs with disjoint `--methods`, or
//! `--repeats 10` after `--repeats 5`, accumulate in one `--out`, and a run naming all of them
//! reports all with nothing rerun. A job file written with other settings (seed, profile,
//! budget, configuration, initial design, `--latent-variance`) is an error naming the file and
//! the field; delete the file or use another `--out`. `runs.jsonl` is rewritten at the end with
//! every reported job's lines once, in (problem, method row, repeat, t) order, and the report
//! says how many jobs were loaded, resumed and run from scratch, and by which builds.
//!
//! **Set-up and lock.** [`open`] takes the job folder's lock ([`crate::reproduce::lock`]) for the life of
//! the returned [`Session`], so a second process on the same folder fails instead of
//! overwriting the first's files, and gives the folder's set-up cache ([`super::setup`]):
//! what an experiment computes before its jobs (E2's H-once fits) is loaded from there by a
//! later process. The report's `**Jobs:**` line counts the set-up entries loaded and computed.

use super::super::{experiment_dir, progress, sub_seed, write_report_rows, Claim, ReproduceArgs};
use super::common::*;
use super::jobs::JobStore;
use super::setup::{SetupCache, SetupCounts};
use crate::reproduce::lock::JobLock;
use anyhow::Context;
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
    /// Still held: the lock is released once the report is written and this drops (its
    /// start time is the report's wall clock).
    session: Session,
}

/// An experiment's job folder, held by this process: its [`JobStore`], its set-up cache and
/// its lock (released when the session drops, on error paths too).
pub struct Session {
    /// `<out>/ch6/<exp>/`.
    pub dir: PathBuf,
    /// The job folder `jobs/<profile>-seed<seed>[-latent]/` and what its jobs share.
    pub store: JobStore,
    /// The set-up entries of that folder.
    pub setup: SetupCache,
    _lock: JobLock,
    start: Instant,
}

/// Creates the folders of experiment `exp` under `--out` and takes its job folder's lock
/// (errors: a live holder, naming the lock file and its pid; I/O errors).
pub fn open(args: &ReproduceArgs, exp: &'static str) -> anyhow::Result<Session> {
    let start = Instant::now();
    let dir = experiment_dir(args, "ch6", exp)?;
    let store = JobStore {
        exp_dir: dir.clone(),
        experiment: exp.to_string(),
        master_seed: args.seed,
        profile: format!("{:?}", args.profile).to_lowercase(),
        latent_variance: args.latent_variance,
        build: crate::reproduce::doc::build_id(),
        stop_after: None,
    };
    let jobs = store.dir();
    std::fs::create_dir_all(&jobs).with_context(|| format!("creating {}", jobs.display()))?;
    let lock = JobLock::acquire(&jobs)?;
    Ok(Session {
        dir,
        setup: SetupCache::new(jobs),
        store,
        _lock: lock,
        start,
    })
}

/// Runs every job of `exp`: initial design of problem `p`, repeat `r` from
/// `sub_seed(master, "ch6/<exp>/init", 1000 p + r)`, observation noise from `…/noise`, the
/// run's own random stream from `…/bo` (the same for every method of a repeat).
/// Rows of an experiment left out by `--methods` become [`MethodSpec::NotRun`] with
/// [`LEFT_OUT`] (the labels were checked against the chapter's rows by `ch6::run`).
pub fn run(args: &ReproduceArgs, exp: Experiment<'_>) -> anyhow::Result<Finished> {
    run_in(args, open(args, exp.exp)?, exp)
}

/// [`run`] in a session already [`open`]ed for `exp.exp` (by an experiment that used its
/// set-up cache first).
pub fn run_in(
    args: &ReproduceArgs,
    session: Session,
    mut exp: Experiment<'_>,
) -> anyhow::Result<Finished> {
    anyhow::ensure!(
        session.store.experiment == exp.exp,
        "a session of {} used for {}",
        session.store.experiment,
        exp.exp
    );
    exp.methods = apply_filter(exp.methods, args.method_filter().as_deref());
    let dir = session.dir.clone();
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
    let store = &session.store;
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
        store,
        &log,
        &bar,
    )?;
    bar.finish_and_clear();
    Ok(Finished {
        dir,
        suite,
        session,
    })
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
            "{}{variance}\n\n{}{}\n### {}\n\n{}\n{}\nFigure: `{}` (mean ± 1 SD over repeats).\n\n{}",
            text.setting,
            jobs_note(&self.suite, self.session.setup.counts()),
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
            self.session.start.elapsed().as_secs_f64(),
        )
    }

    /// Final mean regret of (problem, method label), NaN when it did not run.
    pub fn final_mean(&self, p: usize, label: &str, inference: bool) -> f64 {
        self.suite
            .final_mean(p, label, inference)
            .unwrap_or(f64::NAN)
    }
}

/// Thread CPU seconds summed over every iteration of every reported job, for the selections,
/// the tells and the objective evaluations, each with the number of iterations that have a
/// time (records of older builds lack some), and the number of iterations.
pub fn cpu_totals(suite: &Suite) -> ([(f64, usize); 3], usize) {
    let mut totals = [(0.0, 0); 3];
    let mut iterations = 0;
    for trace in suite.traces.iter().flatten().flatten().flatten() {
        let Ok(t) = trace else { continue };
        iterations += t.f_x.len();
        for (total, times) in
            totals
                .iter_mut()
                .zip([&t.select_cpu_s, &t.update_cpu_s, &t.eval_cpu_s])
        {
            for v in times.iter().flatten() {
                total.0 += v;
                total.1 += 1;
            }
        }
    }
    (totals, iterations)
}

/// The report's line on where the jobs came from (loaded finished, resumed, run from
/// scratch), which builds ran them, how many set-up entries were loaded or computed, and the
/// thread CPU the jobs' iterations took ([`cpu_totals`]: what the run costs, evaluations
/// included).
pub fn jobs_note(suite: &Suite, setup: SetupCounts) -> String {
    let j = suite.jobs;
    let ([select, update, eval], iterations) = cpu_totals(suite);
    let part = |(total, n): (f64, usize)| {
        if n == iterations {
            format!("{total:.1}")
        } else {
            format!("{total:.1} (of the {n} iterations timed)")
        }
    };
    format!(
        "**Jobs:** {} loaded finished, {} resumed from a checkpoint, {} run from scratch \
         (checkpoints in `jobs/`); builds that ran them: {}. Per-selection and per-tell times \
         are those measured by the process that ran each iteration. Set-up: {} entries loaded \
         from `jobs/`, {} computed. Thread CPU seconds of the jobs' {} iterations: selections \
         {}, tells {}, objective evaluations {}.\n",
        j.loaded,
        j.resumed,
        j.fresh,
        if suite.builds.is_empty() {
            "none".to_string()
        } else {
            suite
                .builds
                .iter()
                .map(|b| format!("`{b}`"))
                .collect::<Vec<_>>()
                .join(", ")
        },
        setup.loaded,
        setup.computed,
        iterations,
        part(select),
        part(update),
        part(eval),
    )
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

pub use crate::reproduce::LEFT_OUT;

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

#[cfg(test)]
mod tests {
    use super::super::jobs::JobCounts;
    use super::super::{e1, e2};
    use super::*;
    use crate::reproduce::lock::JobLock;
    use bo_benchmarks::synthetic::{GpDrawConfig, GpPriorDraw, MaxSearch};

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sp-ch6r-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    /// `runs.jsonl` without the timing fields (measured, so never reproducible), line by line.
    fn untimed_log(dir: &std::path::Path) -> Vec<serde_json::Value> {
        std::fs::read_to_string(dir.join("runs.jsonl"))
            .expect("runs.jsonl")
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).expect("JSON line");
                let o = v.as_object_mut().expect("object line");
                for k in [
                    "select_s",
                    "update_s",
                    "select_cpu_s",
                    "update_cpu_s",
                    "eval_cpu_s",
                ] {
                    assert!(o.remove(k).is_some(), "{k} missing");
                }
                v
            })
            .collect()
    }

    /// The traces of a suite without their times (`None`: not run; `Err`: failed).
    type Untimed = Vec<Option<Result<(f64, Vec<f64>, Vec<Option<f64>>), String>>>;
    fn untimed(suite: &Suite) -> Untimed {
        suite
            .traces
            .iter()
            .flatten()
            .flatten()
            .map(|t| {
                t.as_ref().map(|t| {
                    t.as_ref()
                        .map(|t| (t.best_init, t.f_x.clone(), t.f_rec.clone()))
                        .map_err(Clone::clone)
                })
            })
            .collect()
    }

    /// A tiny three-job suite on a 2-D GP draw (3 initial points, 5 iterations): UCB under
    /// H-fixed, EI under H-once (ML-II after the design) and MES-G 1 under H-slice (3 slice
    /// samples redrawn after every observation), so all three regimes' states are exercised.
    fn tiny_suite(
        out: &std::path::Path,
        stop_after: Option<usize>,
        threads: usize,
    ) -> anyhow::Result<(Suite, JobStore)> {
        let kernel = gp_core::SeArd::isotropic(1.0, 0.25, 2).expect("kernel");
        let draw_cfg = GpDrawConfig {
            kernel: kernel.clone(),
            n_features: 100,
            noise_std: 0.05,
            search: MaxSearch {
                points_per_dim: 9,
                n_refine: 5,
            },
        };
        let obj: Arc<dyn Objective> = Arc::new(GpPriorDraw::new(&draw_cfg, 5).expect("draw"));
        let budget = Budget::new(5, 40, 2);
        let config = |_p: usize, r: usize, m: &Method| {
            let regime = match m {
                Method::Ucb => HyperRegime::Fixed,
                Method::Ei => HyperRegime::FitOnce { restarts: 2 },
                _ => HyperRegime::Slice {
                    every: 1,
                    n_samples: 3,
                },
            };
            let mut c = bo_config(*m, kernel.clone(), 0.05 * 0.05, regime, &budget);
            c.n_init = 3;
            c.seed = 77 + r as u64;
            c
        };
        let noise_seed = |_p: usize, r: usize| 900 + r as u64;
        let store = JobStore {
            exp_dir: out.to_path_buf(),
            experiment: "tiny".into(),
            master_seed: 1,
            profile: "smoke".into(),
            latent_variance: false,
            build: "test".into(),
            stop_after,
        };
        let spec = SuiteSpec {
            problems: vec!["GP 2-D".into()],
            methods: vec![
                run_spec("UCB", Method::Ucb),
                run_spec("EI", Method::Ei),
                run_spec("MES-G 1", Method::MesGumbel { k: 1 }),
            ],
            repeats: 1,
            budget,
            objectives: vec![vec![obj.clone()]],
            init: vec![vec![random_points(&obj.bounds(), 3, 4)]],
            noise_free: vec![false],
            config: &config,
            noise_seed: &noise_seed,
        };
        let log = JsonlSink::create(&out.join("runs.jsonl"))?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        let suite =
            pool.install(|| run_suite(spec, &store, &log, &indicatif::ProgressBar::hidden()))?;
        Ok((suite, store))
    }

    /// The final optimiser states of the tiny suite's jobs.
    fn states(store: &JobStore) -> Vec<BoState> {
        ["UCB", "EI", "MES-G 1"]
            .iter()
            .map(|m| {
                let f = store.files("GP 2-D", m, 0);
                serde_json::from_str(&std::fs::read_to_string(&f.optimizer).expect("state"))
                    .expect("BoState")
            })
            .collect()
    }

    /// A run whose jobs were all stopped after 2 of 5 iterations (as a killed process leaves
    /// them: checkpointed, incomplete) resumes from the checkpoints and ends with the same
    /// traces, the same final `BoState` (data, hyperparameter samples, recommendations, stream
    /// counter) and the same `runs.jsonl` (less the measured times) as an uninterrupted run,
    /// under H-fixed, H-once and H-slice; a third process then loads all three jobs.
    #[test]
    fn interrupted_jobs_resume_bit_identically_in_every_regime() {
        let (a, b) = (tmp("resume-a"), tmp("resume-b"));
        let (whole, whole_store) = tiny_suite(&a, None, 2).expect("uninterrupted");
        let want = untimed(&whole);
        assert!(want.iter().all(|t| matches!(t, Some(Ok(_)))), "{want:?}");
        let (stopped, _) = tiny_suite(&b, Some(2), 2).expect("interrupted");
        for t in untimed(&stopped) {
            let e = t.expect("ran").expect_err("stopped early");
            assert!(e.contains("stopped after 2"), "{e}");
        }
        assert_eq!(untimed_log(&b).len(), 3 * 2);
        let (resumed, store) = tiny_suite(&b, None, 2).expect("resumed");
        assert_eq!(
            resumed.jobs,
            JobCounts {
                loaded: 0,
                resumed: 3,
                fresh: 0
            }
        );
        assert_eq!(untimed(&resumed), want);
        assert_eq!(states(&store), states(&whole_store));
        assert_eq!(untimed_log(&b), untimed_log(&a));
        // The first two iterations' times are the interrupted process's, kept as measured.
        let t = |s: &Suite| match &s.traces[0][2][0] {
            Some(Ok(t)) => t.select_s.clone(),
            _ => panic!("MES-G ran"),
        };
        let (again, _) = tiny_suite(&b, None, 1).expect("loaded");
        assert_eq!(again.jobs.loaded, 3);
        assert_eq!(t(&again), t(&resumed));
        std::fs::remove_dir_all(&a).ok();
        std::fs::remove_dir_all(&b).ok();
    }

    /// One and two rayon threads give the same traces and `runs.jsonl` (less the times).
    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let (a, b) = (tmp("threads-1"), tmp("threads-2"));
        let (one, _) = tiny_suite(&a, None, 1).expect("1 thread");
        let (two, _) = tiny_suite(&b, None, 2).expect("2 threads");
        assert_eq!(untimed(&one), untimed(&two));
        assert_eq!(untimed_log(&a), untimed_log(&b));
        std::fs::remove_dir_all(&a).ok();
        std::fs::remove_dir_all(&b).ok();
    }

    /// Every selection and tell of the tiny suite, on one worker and on two, has a thread CPU
    /// time (on Linux): positive for a selection, not negative for a tell, and never above the
    /// wall time around it beyond the two clocks' rounding and rate difference (each job runs
    /// on one thread of its own, so its CPU time cannot exceed the elapsed time); the log
    /// lines carry the same values. Where the clock is missing every entry is `None`.
    #[test]
    fn cpu_times_are_recorded_and_bounded_by_wall_time() {
        for threads in [1, 2] {
            let dir = tmp(&format!("cpu-{threads}"));
            let (suite, _) = tiny_suite(&dir, None, threads).expect("suite");
            let within = |cpu: f64, wall: f64| cpu <= wall * (1.0 + 1e-3) + 1e-6;
            let mut n = 0;
            for t in suite.traces.iter().flatten().flatten().flatten() {
                let t = t.as_ref().expect("ran");
                assert_eq!(t.select_cpu_s.len(), t.select_s.len());
                assert_eq!(t.update_cpu_s.len(), t.update_s.len());
                assert_eq!(t.eval_cpu_s.len(), t.f_x.len());
                assert!(t.eval_cpu_s.iter().all(
                    |c| c.is_some() == cfg!(target_os = "linux") && c.is_none_or(|c| c >= 0.0)
                ));
                for (i, (&wall, cpu)) in t.select_s.iter().zip(&t.select_cpu_s).enumerate() {
                    if cfg!(target_os = "linux") {
                        let cpu = cpu.unwrap_or_else(|| panic!("selection {i}: no CPU time"));
                        assert!(cpu > 0.0 && within(cpu, wall), "{cpu} s CPU, {wall} s wall");
                        n += 1;
                    } else {
                        assert_eq!(*cpu, None);
                    }
                }
                for (&wall, cpu) in t.update_s.iter().zip(&t.update_cpu_s) {
                    if let Some(cpu) = *cpu {
                        assert!(
                            cpu >= 0.0 && within(cpu, wall),
                            "{cpu} s CPU, {wall} s wall"
                        );
                    }
                }
            }
            // The report's totals are these times summed, every iteration timed.
            let ([select, _, eval], iterations) = cpu_totals(&suite);
            assert_eq!(iterations, 3 * 5);
            let note = jobs_note(&suite, SetupCounts::default());
            assert!(
                note.contains("of the jobs' 15 iterations: selections"),
                "{note}"
            );
            let mut want: Vec<f64> = suite
                .traces
                .iter()
                .flatten()
                .flatten()
                .flatten()
                .flat_map(|t| t.as_ref().unwrap().select_cpu_s.iter().flatten().copied())
                .collect();
            if cfg!(target_os = "linux") {
                assert_eq!((select.1, eval.1), (15, 15));
                let sum: f64 = want.iter().sum();
                assert!((select.0 - sum).abs() < 1e-12, "{} vs {sum}", select.0);
                assert!(!note.contains("iterations timed)"), "{note}");
                assert_eq!(n, 3 * 5);
                let logged: Vec<f64> = std::fs::read_to_string(dir.join("runs.jsonl"))
                    .expect("log")
                    .lines()
                    .map(|l| {
                        let v: serde_json::Value = serde_json::from_str(l).expect("line");
                        v["select_cpu_s"].as_f64().expect("CPU time logged")
                    })
                    .collect();
                let mut got = logged;
                want.sort_by(f64::total_cmp);
                got.sort_by(f64::total_cmp);
                assert_eq!(got, want);
            }
            std::fs::remove_dir_all(&dir).ok();
        }
    }

    /// A job resumed from a record without CPU times (an older build's: the fields removed
    /// from its file) gets `None` for the iterations that record holds and CPU times for the
    /// ones this process runs, aligned with the wall times, and the same results as an
    /// uninterrupted run.
    #[test]
    fn a_job_resumed_from_an_old_record_has_cpu_times_for_new_iterations_only() {
        let (a, b) = (tmp("oldcpu-a"), tmp("oldcpu-b"));
        let (whole, _) = tiny_suite(&a, None, 1).expect("uninterrupted");
        let (_, store) = tiny_suite(&b, Some(2), 1).expect("interrupted");
        for m in ["UCB", "EI", "MES-G 1"] {
            let f = store.files("GP 2-D", m, 0).run;
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
            for k in ["select_cpu_s", "update_cpu_s", "eval_cpu_s"] {
                v["trace"].as_object_mut().unwrap().remove(k).expect(k);
            }
            v["fingerprint"]
                .as_object_mut()
                .unwrap()
                .remove("results_revision")
                .expect("revision");
            std::fs::write(&f, v.to_string()).unwrap();
        }
        let (resumed, _) = tiny_suite(&b, None, 1).expect("resumed");
        assert_eq!(resumed.jobs.resumed, 3);
        assert_eq!(untimed(&resumed), untimed(&whole));
        for t in resumed.traces.iter().flatten().flatten().flatten() {
            let t = t.as_ref().expect("ran");
            assert_eq!(t.select_cpu_s.len(), 5);
            assert_eq!(t.update_cpu_s.len(), 5);
            assert_eq!(t.eval_cpu_s.len(), 5);
            assert!(t.select_cpu_s[..2].iter().all(Option::is_none));
            assert!(t.update_cpu_s[..2].iter().all(Option::is_none));
            assert!(t.eval_cpu_s[..2].iter().all(Option::is_none));
            if cfg!(target_os = "linux") {
                assert!(t.select_cpu_s[2..].iter().all(Option::is_some));
                assert!(t.eval_cpu_s[2..].iter().all(Option::is_some));
            }
        }
        // The report says how many iterations its CPU totals cover.
        let note = jobs_note(&resumed, SetupCounts::default());
        if cfg!(target_os = "linux") {
            assert!(note.contains("(of the 9 iterations timed)"), "{note}");
        }
        let s = resumed.stats(0, 0).expect("UCB ran");
        assert_eq!(
            (s.n_select, s.n_select_cpu),
            (5, if cfg!(target_os = "linux") { 3 } else { 0 })
        );
        assert!(!s.cpu_complete());
        std::fs::remove_dir_all(&a).ok();
        std::fs::remove_dir_all(&b).ok();
    }

    fn tiny_args(out: &std::path::Path, seed: u64, methods: &str) -> ReproduceArgs {
        ReproduceArgs {
            methods: Some(methods.into()),
            ..ReproduceArgs::smoke("ch6", Some("e1"), seed, out)
        }
    }

    fn tiny_e1(repeats: usize, candidates: usize) -> e1::Settings {
        e1::Settings {
            repeats,
            budget: Budget::new(2, candidates, 1),
            n_features: 100,
            grid: 5,
        }
    }

    /// The `**Jobs:**` counts of a report: (loaded, resumed, from scratch).
    fn job_counts(dir: &std::path::Path) -> (usize, usize, usize) {
        let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
        let line = report
            .lines()
            .find(|l| l.starts_with("**Jobs:**"))
            .unwrap_or_else(|| panic!("no jobs line: {report}"));
        let n: Vec<usize> = line
            .split(|c: char| !c.is_ascii_digit())
            .filter(|s| !s.is_empty())
            .take(3)
            .map(|s| s.parse().expect("count"))
            .collect();
        (n[0], n[1], n[2])
    }

    /// `summary.csv` less its measured time columns (E1: CPU and wall s/selection and
    /// s/tell; the count of CPU-timed selections stays).
    fn untimed_summary(dir: &std::path::Path) -> Vec<Vec<String>> {
        std::fs::read_to_string(dir.join("summary.csv"))
            .expect("summary.csv")
            .lines()
            .map(|l| {
                l.split(',')
                    .enumerate()
                    .filter(|(i, _)| ![1, 2, 5, 6].contains(i))
                    .map(|(_, c)| c.to_string())
                    .collect()
            })
            .collect()
    }

    /// Processes with disjoint `--methods` (and a growing `--repeats`) in one `--out`
    /// accumulate: each runs only its own jobs, and a process naming the union reports every
    /// row with nothing rerun; its table, curves and log equal one run of the union from
    /// scratch in another `--out`.
    #[test]
    fn disjoint_method_runs_accumulate_without_rerunning() {
        let (a, b) = (tmp("union-a"), tmp("union-b"));
        let dir = a.join("ch6").join("e1");
        e1::run_with(&tiny_args(&a, 5, "UCB, EI"), tiny_e1(1, 40)).expect("first");
        assert_eq!(job_counts(&dir), (0, 0, 2));
        e1::run_with(&tiny_args(&a, 5, "MES-G 1"), tiny_e1(2, 40)).expect("second");
        assert_eq!(job_counts(&dir), (0, 0, 2));
        // The union with 2 repeats: UCB and EI repeat 1 are new, the rest is loaded.
        let union = "UCB, EI, MES-G 1";
        e1::run_with(&tiny_args(&a, 5, union), tiny_e1(2, 40)).expect("union");
        assert_eq!(job_counts(&dir), (4, 0, 2));
        e1::run_with(&tiny_args(&a, 5, union), tiny_e1(2, 40)).expect("union again");
        assert_eq!(job_counts(&dir), (6, 0, 0));
        e1::run_with(&tiny_args(&b, 5, union), tiny_e1(2, 40)).expect("single union");
        let single = b.join("ch6").join("e1");
        assert_eq!(job_counts(&single), (0, 0, 6));
        assert_eq!(untimed_summary(&dir), untimed_summary(&single));
        assert_eq!(
            std::fs::read_to_string(dir.join("curves.csv")).unwrap(),
            std::fs::read_to_string(single.join("curves.csv")).unwrap()
        );
        assert_eq!(untimed_log(&dir), untimed_log(&single));
        assert_eq!(untimed_log(&dir).len(), 6 * 2);
        std::fs::remove_dir_all(&a).ok();
        std::fs::remove_dir_all(&b).ok();
    }

    /// Another master seed keeps its own job folder (nothing mixed, no error); a job file
    /// written with another budget is an error naming the file and the differing field (and
    /// the fix), and leaves the file as it was.
    #[test]
    fn fingerprint_mismatch_is_an_error_naming_the_field() {
        let out = tmp("fingerprint");
        let dir = out.join("ch6").join("e1");
        e1::run_with(&tiny_args(&out, 5, "EI"), tiny_e1(1, 40)).expect("first");
        let run = dir.join("jobs/smoke-seed5/GP_3-D__EI__r0.run.json");
        let before = std::fs::read_to_string(&run).expect("job file");
        e1::run_with(&tiny_args(&out, 6, "EI"), tiny_e1(1, 40)).expect("other seed");
        assert_eq!(job_counts(&dir), (0, 0, 1));
        assert!(dir
            .join("jobs/smoke-seed6/GP_3-D__EI__r0.run.json")
            .exists());
        let e = e1::run_with(&tiny_args(&out, 5, "EI"), tiny_e1(1, 50))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("candidates") && e.contains("GP_3-D__EI__r0.run.json"),
            "{e}"
        );
        assert!(e.contains("Delete") && e.contains("another --out"), "{e}");
        assert!(!e.contains("master_seed"), "{e}");
        assert_eq!(std::fs::read_to_string(&run).unwrap(), before);
        // The failed process released its lock.
        assert!(!dir.join("jobs/smoke-seed5/lock").exists());
        std::fs::remove_dir_all(&out).ok();
    }

    /// The set-up counts of a report's `**Jobs:**` line: (loaded, computed).
    fn setup_counts(dir: &std::path::Path) -> (usize, usize) {
        let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
        let line = report
            .lines()
            .find(|l| l.starts_with("**Jobs:**"))
            .unwrap_or_else(|| panic!("no jobs line: {report}"));
        let tail = &line[line.find("Set-up:").expect("set-up counts")..];
        let n: Vec<usize> = tail
            .split(|c: char| !c.is_ascii_digit())
            .filter(|s| !s.is_empty())
            .take(2)
            .map(|s| s.parse().expect("count"))
            .collect();
        (n[0], n[1])
    }

    /// E2 with UCB only on a tiny budget (2 iterations, 40 candidates, H-once on 20 points).
    fn tiny_e2(out: &std::path::Path) -> anyhow::Result<Vec<ClaimRow>> {
        let args = ReproduceArgs {
            methods: Some("UCB".into()),
            ..ReproduceArgs::smoke("ch6", Some("e2"), 3, out)
        };
        e2::run_with(
            &args,
            e2::Settings {
                repeats: 1,
                budget: Budget::new(2, 40, 1),
                n_fit: 20,
                restarts: 1,
            },
        )
    }

    /// The files of a folder whose names end in `suffix`, sorted, as (name, JSON).
    fn json_files(dir: &std::path::Path, suffix: &str) -> Vec<(String, serde_json::Value)> {
        let mut out: Vec<(String, serde_json::Value)> = std::fs::read_dir(dir)
            .expect("job folder")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(suffix))
            .map(|n| {
                let v = serde_json::from_str(&std::fs::read_to_string(dir.join(&n)).unwrap())
                    .expect("JSON");
                (n, v)
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out
    }

    /// Copies the set-up entries of job folder `from` into `to` (nothing else).
    fn copy_setup(from: &std::path::Path, to: &std::path::Path) -> usize {
        std::fs::create_dir_all(to).expect("job folder");
        let names: Vec<String> = json_files(from, ".setup.json")
            .into_iter()
            .map(|f| f.0)
            .collect();
        for n in &names {
            std::fs::copy(from.join(n), to.join(n)).expect("copy");
        }
        names.len()
    }

    /// What a run of E2 computes, less the measured times: the tables, the curves, the log,
    /// every final optimiser state (data and hyperparameters) and every job fingerprint
    /// (whose configuration holds the H-once kernel and noise variance).
    fn e2_results(dir: &std::path::Path) -> Vec<String> {
        let jobs = dir.join("jobs/smoke-seed3");
        let mut out: Vec<String> = ["summary.csv", "simple_regret.csv", "curves.csv"]
            .iter()
            .map(|f| std::fs::read_to_string(dir.join(f)).expect("table"))
            .collect();
        out.extend(untimed_log(dir).iter().map(|v| v.to_string()));
        out.extend(
            json_files(&jobs, ".optimizer.json")
                .into_iter()
                .map(|(n, v)| format!("{n} {v}")),
        );
        out.extend(
            json_files(&jobs, ".run.json")
                .into_iter()
                .map(|(n, v)| format!("{n} {}", v["fingerprint"])),
        );
        out
    }

    /// E2's H-once fits are written to the job folder once: a process given only those
    /// entries (no job files) loads all six instead of refitting and runs its jobs to the same
    /// tables, log, final states and fingerprints as the process that fitted; a rerun in the
    /// first folder loads fits and jobs alike (the fingerprints, which hold the fits, match).
    #[test]
    fn h_once_fits_are_cached_and_reload_bit_identically() {
        let (a, b) = (tmp("hcache-a"), tmp("hcache-b"));
        let (da, db) = (a.join("ch6/e2"), b.join("ch6/e2"));
        tiny_e2(&a).expect("fits");
        assert_eq!(setup_counts(&da), (0, 6));
        assert_eq!(job_counts(&da), (0, 0, 6));
        let n = copy_setup(&da.join("jobs/smoke-seed3"), &db.join("jobs/smoke-seed3"));
        assert_eq!(n, 6);
        tiny_e2(&b).expect("loads the fits");
        assert_eq!(setup_counts(&db), (6, 0));
        assert_eq!(job_counts(&db), (0, 0, 6));
        assert_eq!(e2_results(&db), e2_results(&da));
        tiny_e2(&a).expect("loads everything");
        assert_eq!(setup_counts(&da), (6, 0));
        assert_eq!(job_counts(&da), (6, 0, 0));
        std::fs::remove_dir_all(&a).ok();
        std::fs::remove_dir_all(&b).ok();
    }

    /// A cached fit whose recorded seed differs from this run's is refitted (not used) and its
    /// file overwritten with the right entry; the other five load, and the results equal a
    /// run that fitted everything.
    #[test]
    fn a_cached_fit_with_other_inputs_is_refitted() {
        let (a, c) = (tmp("hstale-a"), tmp("hstale-c"));
        let (ja, jc) = (
            a.join("ch6/e2/jobs/smoke-seed3"),
            c.join("ch6/e2/jobs/smoke-seed3"),
        );
        tiny_e2(&a).expect("fits");
        copy_setup(&ja, &jc);
        let name = "Shekel__h-once__r0.setup.json";
        let want = std::fs::read_to_string(ja.join(name)).expect("Shekel entry");
        let mut v: serde_json::Value = serde_json::from_str(&want).unwrap();
        let seed = v["key"]["seed"].as_u64().expect("seed");
        v["key"]["seed"] = (seed ^ 1).into();
        std::fs::write(jc.join(name), v.to_string()).unwrap();
        tiny_e2(&c).expect("refits one");
        assert_eq!(setup_counts(&c.join("ch6/e2")), (5, 1));
        assert_eq!(std::fs::read_to_string(jc.join(name)).unwrap(), want);
        assert_eq!(e2_results(&c.join("ch6/e2")), e2_results(&a.join("ch6/e2")));
        std::fs::remove_dir_all(&a).ok();
        std::fs::remove_dir_all(&c).ok();
    }

    /// While a process holds a job folder's lock, a second run on it fails before touching
    /// anything, with an error naming the lock file and the holder's pid; a lock left by a
    /// process that is gone (a finished child's pid) is taken over, and the run releases it.
    #[test]
    fn a_held_lock_stops_a_second_run_and_a_dead_holders_is_taken_over() {
        let out = tmp("lock");
        let dir = out.join("ch6/e1");
        let jobs = dir.join("jobs/smoke-seed5");
        std::fs::create_dir_all(&jobs).unwrap();
        let held = JobLock::acquire(&jobs).expect("free folder");
        let e = e1::run_with(&tiny_args(&out, 5, "EI"), tiny_e1(1, 40))
            .unwrap_err()
            .to_string();
        let lock = jobs.join("lock");
        assert!(e.contains(&lock.display().to_string()), "{e}");
        assert!(e.contains(&format!("pid {} ", std::process::id())), "{e}");
        assert!(!dir.join("runs.jsonl").exists());
        assert_eq!(std::fs::read_dir(&jobs).unwrap().count(), 1);
        drop(held);
        std::fs::write(&lock, crate::reproduce::lock::legacy_dead_holder_record()).unwrap();
        e1::run_with(&tiny_args(&out, 5, "EI"), tiny_e1(1, 40)).expect("takes over");
        assert_eq!(job_counts(&dir), (0, 0, 1));
        assert!(!lock.exists());
        std::fs::remove_dir_all(&out).ok();
    }
}
