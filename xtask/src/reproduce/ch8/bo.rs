//! The batch-BO experiments E5 (50-D synthetic), E6 (push 14-D) and E7 (rover 60-D): a suite
//! of methods × problems × repeats through the common ask/tell [`BatchOptimizer`] interface,
//! with the per-iteration log, summary tables and best-value curves against iteration and
//! against algorithm wall time.

use super::util::{
    md_table, median, plot_lines, run_batch, write_csv, BatchTrace, JsonlSink, Panel, RunTag,
};
use crate::reproduce::lock::JobLock;
use crate::reproduce::{progress, sub_seed, Claim, ReproduceArgs, LEFT_OUT};
use bo_acquisition::Objective;
use ebo_ensemble::BatchOptimizer;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Builds a fresh optimiser for `(bounds, seed)`.
pub type Factory = Box<dyn Fn(Vec<(f64, f64)>, u64) -> anyhow::Result<Box<dyn BatchOptimizer>>>;

/// A method of a suite: runs, or is listed as not run with the reason.
pub enum Method {
    Run {
        label: String,
        make: Factory,
    },
    /// Listed in the thesis figure but not run here (with the reason).
    #[allow(dead_code)]
    NotRun {
        label: String,
        reason: String,
    },
}

impl Method {
    pub fn label(&self) -> &str {
        match self {
            Method::Run { label, .. } | Method::NotRun { label, .. } => label,
        }
    }
}

/// `--methods` for a suite experiment (E5-E7): the arms named in `filter` run, every other
/// runnable arm becomes [`Method::NotRun`] with [`LEFT_OUT`] (`None`: all arms run). A label
/// that names no arm of the experiment, or a filter naming none, is an error naming the arms
/// there are, before anything runs. Seeds are per (arm, problem, repeat), so arms run by
/// separate processes into one `--out` at `--profile full` (checkpointed) are the same runs as
/// one process's, and a later run without `--methods` loads them all for the full report.
pub fn select_methods(
    methods: Vec<Method>,
    filter: Option<&[String]>,
    exp: &str,
) -> anyhow::Result<Vec<Method>> {
    let Some(keep) = filter else {
        return Ok(methods);
    };
    let arms = || {
        methods
            .iter()
            .map(Method::label)
            .collect::<Vec<_>>()
            .join(", ")
    };
    if keep.is_empty() {
        anyhow::bail!("--methods names no arm; the arms of ch8 {exp}: {}", arms());
    }
    if let Some(bad) = keep
        .iter()
        .find(|k| !methods.iter().any(|m| m.label() == k.as_str()))
    {
        anyhow::bail!(
            "unknown arm {bad:?} for --methods (ch8 {exp}); its arms: {}",
            arms()
        );
    }
    Ok(methods
        .into_iter()
        .map(|m| match m {
            Method::Run { label, .. } if !keep.contains(&label) => Method::NotRun {
                label,
                reason: LEFT_OUT.into(),
            },
            other => other,
        })
        .collect())
}

/// The arms of a suite and why those that do not run do not (from its [`Method`] list).
#[derive(Debug, Clone, Default)]
pub struct Arms {
    /// Every arm's label, in table order.
    pub labels: Vec<String>,
    /// `(label, reason)` of the arms that do not run.
    pub not_run: Vec<(String, String)>,
}

impl Arms {
    /// The arms of `methods`.
    pub fn of(methods: &[Method]) -> Self {
        Self {
            labels: methods.iter().map(|m| m.label().to_string()).collect(),
            not_run: methods
                .iter()
                .filter_map(|m| match m {
                    Method::NotRun { label, reason } => Some((label.clone(), reason.clone())),
                    Method::Run { .. } => None,
                })
                .collect(),
        }
    }

    /// `claim` as checked when every arm of `needs` ran and at least `min_repeats` repeats
    /// did; otherwise "not run", naming the missing arms with their reasons (an arm the suite
    /// does not have at all, e.g. TuRBO-1 in a profile without it, is missing too) or the
    /// repeat count, so that a verdict computed from an arm that never ran reads neither PASS
    /// nor FAIL (see [`crate::reproduce::write_report_rows`]).
    pub fn gate(
        &self,
        needs: &[&str],
        (min_repeats, repeats): (usize, usize),
        claim: Claim,
    ) -> (Claim, Option<String>) {
        let missing: Vec<String> = needs
            .iter()
            .filter_map(|&n| {
                if !self.labels.iter().any(|l| l == n) {
                    return Some(format!("{n} (not an arm of this run)"));
                }
                self.not_run
                    .iter()
                    .find(|(l, _)| l == n)
                    .map(|(l, why)| format!("{l} ({why})"))
            })
            .collect();
        let why = if !missing.is_empty() {
            Some(format!("not run: needs {}", missing.join(", ")))
        } else if repeats < min_repeats {
            Some(format!(
                "not run: needs ≥ {min_repeats} repeats ({repeats} ran)"
            ))
        } else {
            None
        };
        (claim, why)
    }
}

/// What a suite runs.
pub struct SuiteSpec<'a> {
    pub exp: &'a str,
    pub problems: Vec<(String, Box<dyn Objective>)>,
    pub methods: Vec<Method>,
    pub repeats: usize,
    pub n_init: usize,
    pub iterations: usize,
    pub batch: usize,
    /// Observations are noise-free values (the batch value is the observation).
    pub noise_free: bool,
    /// Print one line per finished iteration to stderr (`[exp] method repeat t/T elapsed`), for
    /// runs of hours whose progress bar is hidden (stderr not a terminal).
    pub progress_lines: bool,
    /// Checkpoint every run after every iteration under `<dir>/checkpoints/`, resume a run
    /// that finds its checkpoint there and load a finished one (every ch. 8 arm has a
    /// checkpoint format; see [`run_batch`]).
    pub checkpoint: bool,
}

/// `label` with every character that is not alphanumeric, `-` or `_` replaced by `_`.
fn file_safe(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// One run: `None` if the method is not run, the error text if it failed.
pub type RunOutcome = Option<Result<BatchTrace, String>>;

/// Traces `[problem][method][repeat]` (`None`: method not run; `Err`: run failed).
pub struct Suite {
    /// The checkpoint folder's lock (checkpointed suites), released when the suite drops.
    _lock: Option<JobLock>,
    pub problems: Vec<String>,
    pub labels: Vec<String>,
    pub traces: Vec<Vec<Vec<RunOutcome>>>,
}

pub fn run_suite(args: &ReproduceArgs, spec: SuiteSpec<'_>, dir: &Path) -> anyhow::Result<Suite> {
    // Checkpointed runs are resumed and loaded by later processes: one process at a time on
    // them (taken before `runs.jsonl` is truncated), held until the suite's outputs are written.
    let lock = if spec.checkpoint {
        let ck = dir.join("checkpoints");
        std::fs::create_dir_all(&ck)?;
        Some(JobLock::acquire(&ck)?)
    } else {
        None
    };
    let log = JsonlSink::create(&dir.join("runs.jsonl"))?;
    let n_run = spec
        .methods
        .iter()
        .filter(|m| matches!(m, Method::Run { .. }))
        .count();
    let bar = progress(
        args,
        (spec.problems.len() * n_run * spec.repeats * spec.iterations) as u64,
        &format!("ch8 {}", spec.exp),
    );
    let mut traces = Vec::new();
    for (p, (pname, obj)) in spec.problems.iter().enumerate() {
        let mut per_method = Vec::new();
        // Shared initial designs per repeat (same points and noise for every method).
        let inits: Vec<Vec<(Vec<f64>, f64)>> = (0..spec.repeats)
            .map(|r| -> anyhow::Result<_> {
                let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(
                    args.seed,
                    &format!("{}-init-{p}", spec.exp),
                    r as u64,
                ));
                let b = obj.bounds();
                let xs: Vec<Vec<f64>> = (0..spec.n_init)
                    .map(|_| {
                        b.iter()
                            .map(|&(lo, hi)| lo + (hi - lo) * rng.random::<f64>())
                            .collect()
                    })
                    .collect();
                use rayon::prelude::*;
                let nseed = sub_seed(args.seed, &format!("{}-init-noise-{p}", spec.exp), r as u64);
                let ys: Vec<Option<f64>> = xs
                    .par_iter()
                    .enumerate()
                    .map(|(i, x)| {
                        let mut rr = super::util::noise_rng(nseed, 0, i as u64);
                        obj.eval_noisy(x, &mut rr).ok().filter(|v| v.is_finite())
                    })
                    .collect();
                Ok(xs
                    .into_iter()
                    .zip(ys)
                    .filter_map(|(x, y)| y.map(|y| (x, y)))
                    .collect())
            })
            .collect::<anyhow::Result<_>>()?;
        for m in &spec.methods {
            let mut per_rep = Vec::new();
            for (r, init) in inits.iter().enumerate() {
                let tr = match m {
                    Method::NotRun { .. } => None,
                    Method::Run { label, make } => {
                        let seed =
                            sub_seed(args.seed, &format!("{}-{label}-{p}", spec.exp), r as u64);
                        let noise_seed =
                            sub_seed(args.seed, &format!("{}-noise-{p}", spec.exp), r as u64);
                        let started = std::time::Instant::now();
                        let stem = spec.checkpoint.then(|| {
                            dir.join("checkpoints")
                                .join(format!("{}-p{p}-r{r}", file_safe(label)))
                        });
                        let out = make(obj.bounds(), seed).and_then(|mut opt| {
                            run_batch(
                                opt.as_mut(),
                                obj.as_ref(),
                                init,
                                spec.iterations,
                                spec.batch,
                                noise_seed,
                                spec.noise_free,
                                &log,
                                &RunTag {
                                    problem: pname,
                                    method: label,
                                    repeat: r,
                                },
                                stem.as_deref(),
                                |done| {
                                    bar.inc(1);
                                    if spec.progress_lines {
                                        eprintln!(
                                            "[{}] {label} repeat {r}: iteration {done}/{} after \
                                             {:.1} s",
                                            spec.exp,
                                            spec.iterations,
                                            started.elapsed().as_secs_f64()
                                        );
                                    }
                                },
                            )
                        });
                        Some(out.map_err(|e| format!("{e:#}")))
                    }
                };
                per_rep.push(tr);
            }
            per_method.push(per_rep);
        }
        traces.push(per_method);
    }
    bar.finish_and_clear();
    Ok(Suite {
        _lock: lock,
        problems: spec.problems.iter().map(|p| p.0.clone()).collect(),
        labels: spec.methods.iter().map(|m| m.label().to_string()).collect(),
        traces,
    })
}

impl Suite {
    /// The traces of the runs of method `m` on problem `p` that finished.
    pub fn ok(&self, p: usize, m: usize) -> Vec<&BatchTrace> {
        self.traces[p][m]
            .iter()
            .filter_map(|t| t.as_ref().and_then(|r| r.as_ref().ok()))
            .collect()
    }

    /// Median over repeats of the value curve `value(trace)` per iteration.
    pub fn median_curve(
        &self,
        p: usize,
        m: usize,
        value: &dyn Fn(&BatchTrace) -> Vec<f64>,
    ) -> Vec<f64> {
        let cs: Vec<Vec<f64>> = self.ok(p, m).into_iter().map(value).collect();
        let t = cs.iter().map(|c| c.len()).min().unwrap_or(0);
        (0..t)
            .map(|i| median(&cs.iter().map(|c| c[i]).collect::<Vec<_>>()))
            .collect()
    }

    /// Median cumulative algorithm time per iteration.
    pub fn median_time(&self, p: usize, m: usize) -> Vec<f64> {
        self.median_curve(p, m, &|t| t.algo_s.clone())
    }

    /// Final values of `value` per repeat that ran.
    pub fn finals(&self, p: usize, m: usize, value: &dyn Fn(&BatchTrace) -> Vec<f64>) -> Vec<f64> {
        self.ok(p, m)
            .into_iter()
            .filter_map(|t| value(t).last().copied())
            .collect()
    }

    pub fn method(&self, label: &str) -> Option<usize> {
        self.labels.iter().position(|l| l == label)
    }

    /// Failure notes.
    pub fn failures(&self) -> String {
        let mut s = String::new();
        for (p, pm) in self.traces.iter().enumerate() {
            for (m, reps) in pm.iter().enumerate() {
                for (r, t) in reps.iter().enumerate() {
                    if let Some(Err(e)) = t {
                        s.push_str(&format!(
                            "* {} / {} / repeat {r}: run failed: {e}\n",
                            self.problems[p], self.labels[m]
                        ));
                    }
                    if let Some(Ok(t)) = t {
                        if t.failures > 0 {
                            s.push_str(&format!(
                                "* {} / {} / repeat {r}: {} failed evaluations (logged, kept as failures)\n",
                                self.problems[p], self.labels[m], t.failures
                            ));
                        }
                    }
                }
            }
        }
        s
    }

    /// Summary table (median final value, median algorithm time) and the figure with one row
    /// per problem: value vs iteration and vs wall time.
    pub fn write_outputs(
        &self,
        dir: &Path,
        figure: &str,
        ylabel: &str,
        value: &dyn Fn(&BatchTrace) -> Vec<f64>,
        not_run: &[(String, String)],
    ) -> anyhow::Result<String> {
        let mut header = vec!["problem".to_string()];
        for l in &self.labels {
            header.push(format!("{l} median final {ylabel}"));
            header.push(format!("{l} median algo s"));
        }
        let mut rows = Vec::new();
        let mut panels = Vec::new();
        let mut curve_rows = Vec::new();
        for p in 0..self.problems.len() {
            let mut row = vec![self.problems[p].clone()];
            let mut by_iter = Vec::new();
            let mut by_time = Vec::new();
            for m in 0..self.labels.len() {
                let fin = self.finals(p, m, value);
                let tm = self.median_time(p, m);
                if fin.is_empty() {
                    row.push("not run".into());
                    row.push("–".into());
                    continue;
                }
                row.push(format!("{:.4}", median(&fin)));
                row.push(format!("{:.2}", tm.last().copied().unwrap_or(f64::NAN)));
                let c = self.median_curve(p, m, value);
                for (i, (v, t)) in c.iter().zip(&tm).enumerate() {
                    curve_rows.push(vec![
                        self.problems[p].clone(),
                        self.labels[m].clone(),
                        (i + 1).to_string(),
                        format!("{v}"),
                        format!("{t}"),
                    ]);
                }
                by_iter.push((
                    self.labels[m].clone(),
                    c.iter()
                        .enumerate()
                        .map(|(i, &v)| ((i + 1) as f64, v))
                        .collect(),
                ));
                by_time.push((
                    self.labels[m].clone(),
                    tm.iter().copied().zip(c.iter().copied()).collect(),
                ));
            }
            rows.push(row);
            panels.push(Panel {
                title: format!("{}: median {ylabel} vs iteration", self.problems[p]),
                xlabel: "iteration".into(),
                ylabel: ylabel.into(),
                curves: by_iter,
                loglog: false,
            });
            panels.push(Panel {
                title: format!("{}: median {ylabel} vs algorithm time", self.problems[p]),
                xlabel: "seconds".into(),
                ylabel: ylabel.into(),
                curves: by_time,
                loglog: false,
            });
        }
        write_csv(&dir.join("summary.csv"), &header, &rows)?;
        write_csv(
            &dir.join("curves.csv"),
            &["problem", "method", "iteration", ylabel, "algo_s"]
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>(),
            &curve_rows,
        )?;
        plot_lines(&dir.join(figure), &panels, 2)?;
        let mut s = md_table(&header, &rows);
        if !not_run.is_empty() {
            s.push_str("\n**Not run:** ");
            s.push_str(
                &not_run
                    .iter()
                    .map(|(l, r)| format!("{l} ({r})"))
                    .collect::<Vec<_>>()
                    .join("; "),
            );
            s.push_str(".\n");
        }
        let f = self.failures();
        if !f.is_empty() {
            s.push_str(&format!("\n{f}"));
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn claim() -> Claim {
        Claim {
            claim: "c".into(),
            reference: String::new(),
            ours: "ours".into(),
            rule: String::new(),
            pass: true,
        }
    }

    /// A claim is checked only when every arm it needs ran and enough repeats did; an arm
    /// left out names its reason, an arm the suite does not have at all is missing too.
    #[test]
    fn gate_checks_only_claims_whose_arms_ran() {
        let arms = Arms {
            labels: vec!["EBO".into(), "CEM".into()],
            not_run: vec![("CEM".into(), LEFT_OUT.into())],
        };
        assert_eq!(arms.gate(&["EBO"], (1, 1), claim()).1, None);
        let why = arms.gate(&["EBO", "CEM"], (1, 1), claim()).1.unwrap();
        assert!(why.contains("CEM (left out by `--methods`)"), "{why}");
        let why = arms.gate(&["TuRBO-1"], (1, 1), claim()).1.unwrap();
        assert!(why.contains("TuRBO-1 (not an arm of this run)"), "{why}");
        let why = arms.gate(&["EBO"], (2, 1), claim()).1.unwrap();
        assert!(why.contains("≥ 2 repeats (1 ran)"), "{why}");
    }
}
