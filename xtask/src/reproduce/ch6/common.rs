//! Shared plumbing of the ch. 6 experiments: the method list, one BO run with its regret trace
//! (spec ch. 6 §6.1, §6.3), statistics over repeats, CSV/JSONL writers and the regret-curve
//! figures with ±1 SD bands.

use anyhow::Context;
use bo_acquisition::prelude::*;
use plotters::prelude::*;

use crate::reproduce::PALETTE;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

use super::jobs::{
    results_revision, schedule_rank, Fingerprint, JobCounts, JobFiles, JobRecord, JobStore, Origin,
};
use crate::reproduce::workers::largest_first_isolated;

pub use crate::reproduce::table::{csv_table, md_table, mean_sd, pm, JsonlSink, RunTag};
use gp_core::cpu_time::thread_cpu_seconds;
use std::time::Instant;

/// A method of a ch. 6 table: a BO acquisition that runs, or one reported as not run.
#[derive(Debug, Clone)]
pub enum MethodSpec {
    /// Runs through `bo_acquisition::BoOptimizer`.
    Run {
        /// Table label (`"MES-G 100"`).
        label: String,
        /// The acquisition.
        method: Method,
    },
    /// Listed in the thesis table but not available here; reported as "not run".
    NotRun {
        /// Table label.
        label: String,
        /// Why.
        reason: String,
    },
}

impl MethodSpec {
    pub fn label(&self) -> &str {
        match self {
            MethodSpec::Run { label, .. } | MethodSpec::NotRun { label, .. } => label,
        }
    }
}

/// Why PES and ES do not run in a build without xtask's cargo feature `entropy-baselines`
/// (on by default; it forwards bo-acquisition's feature of the same name).
pub const ENTROPY_NOT_RUN: &str =
    "PES/ES (§2.7) need xtask's cargo feature `entropy-baselines` (default-on), which this build disables";

pub fn run_spec(label: &str, method: Method) -> MethodSpec {
    MethodSpec::Run {
        label: label.into(),
        method,
    }
}

/// PES or ES (§2.7): run when this build has the feature `entropy-baselines`, otherwise listed
/// as not run with [`ENTROPY_NOT_RUN`].
pub fn entropy_spec(label: &str, method: Method) -> MethodSpec {
    if cfg!(feature = "entropy-baselines") {
        run_spec(label, method)
    } else {
        MethodSpec::NotRun {
            label: label.into(),
            reason: ENTROPY_NOT_RUN.into(),
        }
    }
}

/// `x*` samples of PES in Tables 6.2 and 6.3 (thesis §6.6.2: "we set the number of `x*`
/// sampled for PES to be 200").
pub const PES_K: usize = 200;

/// The rows of Tables 6.2-6.3 (spec ch. 6 §8): UCB, PI, EI, EST (with the given max-value
/// target), ES, PES (200 `x*`), MES-R and MES-G with K = 100.
pub fn table_methods(est: EstTarget) -> Vec<MethodSpec> {
    vec![
        run_spec("UCB", Method::Ucb),
        run_spec("PI", Method::Pi),
        run_spec("EI", Method::Ei),
        run_spec("EST", Method::Est(est)),
        entropy_spec("ES", Method::Es),
        entropy_spec("PES", Method::Pes { k: PES_K }),
        run_spec("MES-R", Method::MesRff { k: 100 }),
        run_spec("MES-G", Method::MesGumbel { k: 100 }),
    ]
}

/// Budgets that every BO run of an experiment shares.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// BO iterations `T` after the initial design.
    pub iterations: usize,
    /// `|X̂|` and the optimiser's random candidates.
    pub candidates: usize,
    /// Evaluate the recommendation `f(x̃_t)` every this many iterations (and at `T`).
    pub rec_every: usize,
}

impl Budget {
    /// `T`, the candidate count and the recommendation period.
    pub fn new(iterations: usize, candidates: usize, rec_every: usize) -> Self {
        Self {
            iterations,
            candidates,
            rec_every,
        }
    }
}

/// A BoConfig for one run: the method, the kernel/noise (fixed or start) and the regime, with
/// the budget's candidate counts applied to every inner optimiser (and MES-R's random features
/// set to `min(candidates, 1000)`: 1000 as [C] except in the smoke profile). The runner sets
/// `n_init` and `seed`.
pub fn bo_config(
    method: Method,
    kernel: gp_core::SeArd,
    noise_var: f64,
    regime: HyperRegime,
    budget: &Budget,
) -> BoConfig {
    let d = kernel.lengthscales.len();
    let mut c = BoConfig::new(method, d);
    c.kernel = kernel;
    c.noise_var = noise_var;
    c.regime = regime;
    c.n_candidates = budget.candidates;
    c.optimizer.n_random = budget.candidates;
    c.rff.optimizer.n_random = budget.candidates;
    // MES-R random features per sample: the [C] 1000, fewer only in the smoke profile.
    c.rff.n_features = budget.candidates.min(1000);
    // PES draws its x* from random-feature samples likewise.
    c.entropy.pes_features = budget.candidates.min(c.entropy.pes_features);
    c
}

/// The trace of one BO run: noise-free values of the queried points and of the
/// recommendations, and the selection times (§6.4). Serialised in a job's checkpoint
/// ([`super::jobs::JobRecord`]).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Trace {
    /// Best noise-free value of the initial design.
    pub best_init: f64,
    /// `f(x_t)`, `t = 1..T`.
    pub f_x: Vec<f64>,
    /// `f(x̃_t)` where evaluated.
    pub f_rec: Vec<Option<f64>>,
    /// Wall seconds per selection (§6.4): one `ask`, i.e. the GP posterior on `D_{t−1}` (Cholesky
    /// of every hyperparameter sample), the acquisition's preparation (`y*` samples, `m̂`, `x*`
    /// samples) and its optimisation. This is the [C] `choose_time` less the function
    /// evaluation (thesis footnote 4) and less hyperparameter learning (§6.4).
    pub select_s: Vec<f64>,
    /// Wall seconds per `tell`, reported beside the selection time but not part of it: the
    /// hyperparameter or structure refresh when due and the recommendation `x̃_t = argmax μ_t`
    /// (the [C] `extra_time`).
    pub update_s: Vec<f64>,
    /// Thread CPU seconds of each selection in [`Trace::select_s`] (same index): the work of
    /// that `ask` alone, since [`run_suite`] runs each job on a one-thread pool of its own
    /// ([`super::workers`]), so neither other processes nor other jobs count. `None` for an
    /// iteration run by a build that did not record it (a job resumed or loaded from an older
    /// record) or where the thread clock is not available (not Linux). Absent in older
    /// records (empty).
    #[serde(default)]
    pub select_cpu_s: Vec<Option<f64>>,
    /// Thread CPU seconds of each `tell` in [`Trace::update_s`], likewise.
    #[serde(default)]
    pub update_cpu_s: Vec<Option<f64>>,
    /// Thread CPU seconds of each iteration's objective evaluations (the observation and,
    /// when due, the recommendation's value), likewise: not part of any method's time, but
    /// where an expensive objective's run spends it (E3's trainings). Absent in records
    /// before session 14 (empty).
    #[serde(default)]
    pub eval_cpu_s: Vec<Option<f64>>,
}

impl Trace {
    /// Best-sample simple regret `r_t = f* − max_{τ≤t} f(x_τ)` (initial design included).
    pub fn simple_regret(&self, f_star: f64) -> Vec<f64> {
        let mut best = self.best_init;
        self.f_x
            .iter()
            .map(|&f| {
                best = best.max(f);
                f_star - best
            })
            .collect()
    }

    /// Inference regret `R_t = f* − f(x̃_t)`, carried forward between evaluations.
    pub fn inference_regret(&self, f_star: f64) -> Vec<f64> {
        let mut last = f_star - self.best_init;
        self.f_rec
            .iter()
            .map(|r| {
                if let Some(v) = r {
                    last = f_star - v;
                }
                last
            })
            .collect()
    }

    /// The largest noise-free value seen anywhere in the run.
    pub fn best_seen(&self) -> f64 {
        self.f_x
            .iter()
            .chain(self.f_rec.iter().flatten())
            .fold(self.best_init, |a, &b| a.max(b))
    }
}

/// The checkpointing side of [`run_bo`]: where the job's files go, the record to continue
/// (a fresh one, or the one loaded with the optimiser state of a resumed job).
pub struct JobIo<'a> {
    /// The job folder (build id, test hook).
    pub store: &'a JobStore,
    /// The job's files.
    pub files: JobFiles,
    /// The record so far ([`JobRecord::fresh`] for a new job).
    pub record: JobRecord,
    /// The optimiser state of a resumed job (`None`: start from the initial design).
    pub state: Option<BoState>,
}

/// One BO run of `budget.iterations` iterations after telling the shared initial design
/// `init` (objective units). Observations are `eval_noisy` with a noise stream that depends on
/// `(noise_seed, t)` only, so every method sees the same noise at the same iteration; for a
/// `noise_free` objective the observation is also the noise-free value (evaluated once).
///
/// After every iteration the optimiser state and the record (trace, JSONL lines, observation
/// count) are written to the job's files; a resumed job (`job.state`) continues after the
/// record's last iteration, so its trace and lines equal an uninterrupted run's (the times of
/// each iteration are those of the process that ran it). The last save marks the record
/// complete. Returns the record as far as it got, with the error that stopped it, if any.
///
/// Each `ask` and `tell` is timed twice (§6.4): wall seconds and the calling thread's CPU
/// seconds. The CPU time is the call's own work only when nothing else can run on that thread
/// meanwhile, i.e. when the nested rayon loops of the call cannot steal other work: call this
/// on a one-thread pool of its own, as [`run_suite`] does ([`super::workers`]).
#[allow(clippy::too_many_arguments)]
pub fn run_bo(
    obj: &dyn Objective,
    config: BoConfig,
    init: &[Vec<f64>],
    budget: &Budget,
    noise_seed: u64,
    noise_free: bool,
    tag: &RunTag<'_>,
    log: &JsonlSink,
    job: JobIo<'_>,
) -> (anyhow::Result<()>, JobRecord) {
    let JobIo {
        store,
        files,
        mut record,
        state,
    } = job;
    let result = (|| -> anyhow::Result<()> {
        let observe = |x: &[f64], t: usize| -> anyhow::Result<(f64, f64)> {
            if noise_free {
                let y = obj.eval(x)?;
                Ok((y, y))
            } else {
                let mut rng = ChaCha8Rng::seed_from_u64(noise_seed);
                rng.set_stream(t as u64);
                Ok((obj.eval_noisy(x, &mut rng)?, obj.eval(x)?))
            }
        };
        let mut opt = match state {
            Some(state) => {
                let opt = BoOptimizer::from_state(state, &ProblemSpec::of(obj))
                    .with_context(|| format!("resuming {}", files.optimizer.display()))?;
                anyhow::ensure!(
                    opt.n_obs() == init.len() + record.trace.f_x.len()
                        && record.trace.f_x.len() == record.log.len(),
                    "{}: {} observations for {} initial points and {} iterations ({} log \
                     lines): delete it and {} to rerun the job",
                    files.run.display(),
                    opt.n_obs(),
                    init.len(),
                    record.trace.f_x.len(),
                    record.log.len(),
                    files.optimizer.display()
                );
                opt
            }
            None => {
                let mut opt = BoOptimizer::new(ProblemSpec::of(obj), config)?;
                record.trace = Trace {
                    best_init: f64::NEG_INFINITY,
                    ..Default::default()
                };
                record.log.clear();
                for (i, x) in init.iter().enumerate() {
                    let (y, f) = observe(x, i)?;
                    record.trace.best_init = record.trace.best_init.max(f);
                    opt.tell(x, y)?;
                }
                opt
            }
        };
        let done = record.trace.f_x.len();
        // An older record has no CPU times: its iterations get `None`, so the CPU vectors stay
        // aligned with the wall ones.
        record.trace.select_cpu_s.resize(done, None);
        record.trace.update_cpu_s.resize(done, None);
        record.trace.eval_cpu_s.resize(done, None);
        if done < budget.iterations && !record.builds.contains(&store.build) {
            record.builds.push(store.build.clone());
        }
        for t in done + 1..=budget.iterations {
            if let Some(k) = store.stop_after.filter(|&k| t > k) {
                anyhow::bail!("stopped after {k} iterations (interruption test hook)");
            }
            // The CPU clock is read inside the wall interval, so CPU ≤ wall up to the two
            // clocks' rates.
            let start = Instant::now();
            let cpu = thread_cpu_seconds();
            let x = opt.ask()?;
            let select_cpu = cpu_since(cpu);
            let select = start.elapsed().as_secs_f64();
            let cpu = thread_cpu_seconds();
            let (y, f) = observe(&x, init.len() + t)?;
            let mut eval_cpu = cpu_since(cpu);
            let start = Instant::now();
            let cpu = thread_cpu_seconds();
            opt.tell(&x, y)?;
            let update_cpu = cpu_since(cpu);
            let update = start.elapsed().as_secs_f64();
            let rec_f = if t % budget.rec_every == 0 || t == budget.iterations {
                match opt.recommendation() {
                    Some(r) => {
                        let cpu = thread_cpu_seconds();
                        let v = obj.eval(&r)?;
                        eval_cpu = eval_cpu.zip(cpu_since(cpu)).map(|(a, b)| a + b);
                        Some(v)
                    }
                    None => None,
                }
            } else {
                None
            };
            record.trace.f_x.push(f);
            record.trace.f_rec.push(rec_f);
            record.trace.select_s.push(select);
            record.trace.update_s.push(update);
            record.trace.select_cpu_s.push(select_cpu);
            record.trace.update_cpu_s.push(update_cpu);
            record.trace.eval_cpu_s.push(eval_cpu);
            let line = serde_json::json!({
                "problem": tag.problem, "method": tag.method, "repeat": tag.repeat, "t": t,
                "x": x, "y": y, "f_x": f, "f_rec": rec_f, "select_s": select, "update_s": update,
                "select_cpu_s": select_cpu, "update_cpu_s": update_cpu, "eval_cpu_s": eval_cpu,
            });
            log.write(&line)?;
            record.log.push(line);
            record.n_obs = opt.n_obs();
            record.complete = t == budget.iterations;
            store.save(&files, opt.state(), &record)?;
        }
        if !record.complete {
            // Nothing was left to run (e.g. T = 0): the job is complete as it stands.
            record.n_obs = opt.n_obs();
            record.complete = true;
            store.save(&files, opt.state(), &record)?;
        }
        Ok(())
    })();
    (result, record)
}

/// Thread CPU seconds since `start` (a [`thread_cpu_seconds`] reading), `None` without the
/// clock.
fn cpu_since(start: Option<f64>) -> Option<f64> {
    start.zip(thread_cpu_seconds()).map(|(a, b)| b - a)
}

/// Per-iteration mean and SD over runs of equal length.
pub fn curve_stats(curves: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let t = curves.iter().map(|c| c.len()).min().unwrap_or(0);
    (0..t)
        .map(|i| mean_sd(&curves.iter().map(|c| c[i]).collect::<Vec<_>>()))
        .unzip()
}

/// One regret curve of a figure panel.
pub struct Curve {
    pub label: String,
    pub mean: Vec<f64>,
    pub sd: Vec<f64>,
}

/// A PNG with one panel per `(title, y label, curves)`, each curve with its ±1 SD band.
pub fn plot_panels(
    path: &Path,
    panels: &[(String, String, Vec<Curve>)],
    cols: usize,
) -> anyhow::Result<()> {
    let cols = cols.max(1).min(panels.len().max(1));
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (560 * cols as u32, 420 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, cols));
    for (area, (title, ylabel, curves)) in areas.iter().zip(panels) {
        let t_max = curves
            .iter()
            .map(|c| c.mean.len())
            .max()
            .unwrap_or(1)
            .max(2);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for c in curves {
            for (m, s) in c.mean.iter().zip(&c.sd) {
                if m.is_finite() && s.is_finite() {
                    lo = lo.min(m - s);
                    hi = hi.max(m + s);
                }
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            lo = 0.0;
            hi = 1.0;
        }
        if hi - lo < 1e-12 {
            hi = lo + 1.0;
        }
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d(1.0..t_max as f64, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("iteration t")
            .y_desc(ylabel.as_str())
            .draw()?;
        for (i, c) in curves.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let xs: Vec<f64> = (1..=c.mean.len()).map(|t| t as f64).collect();
            let band: Vec<(f64, f64)> = xs
                .iter()
                .zip(c.mean.iter().zip(&c.sd))
                .map(|(&x, (&m, &s))| (x, m + s))
                .chain(
                    xs.iter()
                        .zip(c.mean.iter().zip(&c.sd))
                        .rev()
                        .map(|(&x, (&m, &s))| (x, m - s)),
                )
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.15))))?;
            chart
                .draw_series(LineSeries::new(
                    xs.iter().cloned().zip(c.mean.iter().cloned()),
                    color.stroke_width(2),
                ))?
                .label(c.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()?;
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Writes `curves.csv`: problem, method, t, mean/SD of `r_t` and `R_t`.
pub fn write_curves_csv(path: &Path, rows: &[CurveRow]) -> anyhow::Result<()> {
    let mut s = String::from("problem,method,t,r_mean,r_sd,R_mean,R_sd\n");
    for (problem, method, rm, rs, im, is) in rows {
        for t in 0..rm.len() {
            s.push_str(&format!(
                "{problem},{method},{},{},{},{},{}\n",
                t + 1,
                rm[t],
                rs[t],
                im[t],
                is[t]
            ));
        }
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Uniform random points of a box from one seed.
pub fn random_points(bounds: &[(f64, f64)], n: usize, seed: u64) -> Vec<Vec<f64>> {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            bounds
                .iter()
                .map(|&(lo, hi)| lo + (hi - lo) * rng.random::<f64>())
                .collect()
        })
        .collect()
}

/// `n` uniform random points of the unit cube of `obj` (as rows of a matrix) with their
/// noise-free values: the extra design that H-once (§1.4) and S-random (§5.3) learn from.
pub fn unit_design(
    obj: &dyn Objective,
    n: usize,
    seed: u64,
) -> anyhow::Result<(faer::Mat<f64>, Vec<f64>)> {
    let bounds = obj.bounds();
    let pts = random_points(&vec![(0.0, 1.0); bounds.len()], n, seed);
    let y: Vec<f64> = pts
        .iter()
        .map(|u| obj.eval(&from_unit(&bounds, u)))
        .collect::<Result<_, _>>()?;
    Ok((faer::Mat::from_fn(n, bounds.len(), |i, j| pts[i][j]), y))
}

/// One run's trace, or why it failed.
pub type RunResult = Result<Trace, String>;
/// `[problem][method][repeat]` runs (`None`: not run).
pub type Cells = Vec<Vec<Vec<Option<RunResult>>>>;
/// A `curves.csv` row: problem, method, mean/SD of `r_t`, mean/SD of `R_t`.
pub type CurveRow = (String, String, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);
/// The thesis cell of (method label, problem index).
pub type ThesisCell<'a> = &'a dyn Fn(&str, usize) -> Option<String>;

/// A set of BO runs: problems × repeats × methods, run in parallel over jobs (a run's own
/// nested loops run on its one thread), with the regret statistics the tables and figures need.
pub struct Suite {
    /// Problem names (table columns).
    pub problems: Vec<String>,
    /// Methods (table rows).
    pub methods: Vec<MethodSpec>,
    /// `traces[p][m][r]`: the run, or why it failed (`None` for a not-run method).
    pub traces: Cells,
    /// `f*` of problem `p`, repeat `r` (known optimum, or the best noise-free value seen by any
    /// method in any run of that problem when none is known, spec P9).
    pub f_star: Vec<Vec<f64>>,
    /// How many jobs were loaded finished, resumed and run from scratch by this process.
    pub jobs: JobCounts,
    /// Build ids of every process that ran an iteration of a reported job.
    pub builds: Vec<String>,
}

/// Per-(problem, method) statistics of a [`Suite`].
#[derive(Debug, Clone, Default)]
pub struct CellStats {
    /// Successful runs.
    pub n: usize,
    /// Failed runs with their errors.
    pub failures: Vec<String>,
    /// Mean/SD of `r_t` per `t`.
    pub r_curve: (Vec<f64>, Vec<f64>),
    /// Mean/SD of `R_t` per `t`.
    pub big_r_curve: (Vec<f64>, Vec<f64>),
    /// Mean/SD of the final `r_T`.
    pub r_final: (f64, f64),
    /// Mean/SD of the final `R_T`.
    pub big_r_final: (f64, f64),
    /// Mean/SD of the seconds per selection over all iterations of all runs.
    pub select: (f64, f64),
    /// Mean/SD of the seconds per `tell` (refresh + recommendation) likewise.
    pub update: (f64, f64),
    /// Mean/SD of the thread CPU seconds per selection over the selections that have one
    /// (NaN when none has).
    pub select_cpu: (f64, f64),
    /// Mean/SD of the thread CPU seconds per `tell` likewise.
    pub update_cpu: (f64, f64),
    /// Selections of the successful runs (the count behind [`CellStats::select`]).
    pub n_select: usize,
    /// Of those, the selections with a CPU time (behind [`CellStats::select_cpu`]).
    pub n_select_cpu: usize,
}

impl CellStats {
    /// Whether every selection of the row has a CPU time (and there is one), so that
    /// [`CellStats::select_cpu`] speaks for the whole row.
    pub fn cpu_complete(&self) -> bool {
        self.n_select > 0 && self.n_select_cpu == self.n_select
    }
}

/// Everything [`run_suite`] needs.
pub struct SuiteSpec<'a> {
    pub problems: Vec<String>,
    pub methods: Vec<MethodSpec>,
    pub repeats: usize,
    pub budget: Budget,
    /// `objectives[p][r]`.
    pub objectives: Vec<Vec<std::sync::Arc<dyn Objective>>>,
    /// `init[p][r]`: the shared initial design.
    pub init: Vec<Vec<Vec<Vec<f64>>>>,
    /// Whether problem `p` is observed without noise.
    pub noise_free: Vec<bool>,
    /// The BoConfig of (problem, repeat, method).
    pub config: &'a (dyn Fn(usize, usize, &Method) -> BoConfig + Sync),
    /// Seed of the observation-noise stream of (problem, repeat).
    pub noise_seed: &'a (dyn Fn(usize, usize) -> u64 + Sync),
}

/// Runs every (problem, repeat, method) job of `spec` side by side on as many workers as the
/// current rayon pool has threads, checkpointed in `store` (see [`super::jobs`]).
///
/// Before anything runs, every job's file is read and its fingerprint checked (a mismatch is
/// an error naming the file and the field): complete jobs are loaded, incomplete ones resumed
/// after their last iteration, the others run from scratch. The jobs to run are scheduled
/// repeat by repeat and longest first inside a repeat ([`super::jobs::schedule_rank`]), a
/// free worker taking the next one; each worker
/// runs its jobs in a one-thread rayon pool of its own ([`super::workers`]), so a job's
/// nested parallel loops never run another job and its per-selection thread CPU times
/// ([`Trace::select_cpu_s`]) are its own work. Every job is seeded by its own configuration,
/// so the results depend neither on the thread count nor on the order. Lines stream to `log` while jobs run; at the end `runs.jsonl` is rewritten with every reported
/// job's lines exactly once, ordered by (problem, method row, repeat, t).
#[allow(clippy::needless_range_loop)]
pub fn run_suite(
    spec: SuiteSpec<'_>,
    store: &JobStore,
    log: &JsonlSink,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<Suite> {
    let np = spec.problems.len();
    let nm = spec.methods.len();
    struct Job {
        key: (usize, usize, usize),
        config: BoConfig,
        files: JobFiles,
        record: JobRecord,
        origin: Origin,
        state: Option<BoState>,
        method: Method,
    }
    let mut jobs = Vec::new();
    for p in 0..np {
        for (m, ms) in spec.methods.iter().enumerate() {
            for r in 0..spec.repeats {
                let MethodSpec::Run { method, label } = ms else {
                    continue;
                };
                let config = (spec.config)(p, r, method);
                let fp = Fingerprint {
                    experiment: store.experiment.clone(),
                    master_seed: store.master_seed,
                    profile: store.profile.clone(),
                    problem: spec.problems[p].clone(),
                    method: label.clone(),
                    repeat: r,
                    iterations: spec.budget.iterations,
                    candidates: spec.budget.candidates,
                    rec_every: spec.budget.rec_every,
                    latent_variance: store.latent_variance,
                    noise_free: spec.noise_free[p],
                    noise_seed: (spec.noise_seed)(p, r),
                    f_star: spec.objectives[p][r].optimum(),
                    init: spec.init[p][r].clone(),
                    config: config.clone(),
                    results_revision: results_revision(&store.experiment),
                };
                let files = store.files(&spec.problems[p], label, r);
                let (record, origin) = match store.load(&files, &fp)? {
                    Some(rec) if rec.complete => (rec, Origin::Loaded),
                    Some(rec) => (rec, Origin::Resumed),
                    None => (JobRecord::fresh(fp), Origin::Fresh),
                };
                let state = match origin {
                    Origin::Resumed => Some(store.load_state(&files, &record)?),
                    _ => None,
                };
                jobs.push(Job {
                    key: (p, m, r),
                    config,
                    files,
                    record,
                    origin,
                    state,
                    method: *method,
                });
            }
        }
    }
    let mut counts = JobCounts::default();
    for j in &jobs {
        counts.add(j.origin);
    }
    // Loaded jobs need no task; the others start repeat by repeat and, inside a repeat,
    // longest first (ties keep table order), each its own job, an idle thread taking the next
    // one not yet started.
    let (done, todo): (Vec<Job>, Vec<Job>) =
        jobs.into_iter().partition(|j| j.origin == Origin::Loaded);
    let costs: Vec<f64> = todo
        .iter()
        .map(|j| schedule_rank(&j.method, j.key.2))
        .collect();
    let todo: Vec<std::sync::Mutex<Option<Job>>> = todo
        .into_iter()
        .map(|j| std::sync::Mutex::new(Some(j)))
        .collect();
    bar.inc(done.len() as u64);
    // Each worker runs its jobs on a one-thread rayon pool of its own, so the thread CPU time
    // of an `ask` is that selection's work (see `super::workers`).
    let workers = rayon::current_num_threads();
    let ran: Vec<(Job, RunResult)> = largest_first_isolated(&costs, workers, |i| {
        let job = todo[i]
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .expect("each job runs once");
        let Job {
            key,
            config,
            files,
            record,
            origin,
            state,
            method,
        } = job;
        let (p, m, r) = key;
        let tag = RunTag {
            problem: &spec.problems[p],
            method: spec.methods[m].label(),
            repeat: r,
        };
        let io = JobIo {
            store,
            files: files.clone(),
            record,
            state,
        };
        let (out, record) = run_bo(
            spec.objectives[p][r].as_ref(),
            config.clone(),
            &spec.init[p][r],
            &spec.budget,
            (spec.noise_seed)(p, r),
            spec.noise_free[p],
            &tag,
            log,
            io,
        );
        bar.inc(1);
        let out = out
            .map(|()| record.trace.clone())
            .map_err(|e| format!("{e:#}"));
        let job = Job {
            key,
            config,
            files,
            record,
            origin,
            state: None,
            method,
        };
        (job, out)
    })?;
    let mut all: Vec<(Job, RunResult)> = done
        .into_iter()
        .map(|j| {
            let t = Ok(j.record.trace.clone());
            (j, t)
        })
        .collect();
    all.extend(ran);
    all.sort_by_key(|(j, _)| j.key);
    let mut lines = String::new();
    let mut builds: Vec<String> = Vec::new();
    let mut traces: Cells = vec![vec![vec![None; spec.repeats]; nm]; np];
    for (job, t) in all {
        for l in &job.record.log {
            lines.push_str(&l.to_string());
            lines.push('\n');
        }
        for b in &job.record.builds {
            if !builds.contains(b) {
                builds.push(b.clone());
            }
        }
        let (p, m, r) = job.key;
        traces[p][m][r] = Some(t);
    }
    builds.sort();
    crate::reproduce::table::write_atomic(&store.exp_dir.join("runs.jsonl"), &lines)?;
    let mut f_star = vec![vec![f64::NAN; spec.repeats]; np];
    for p in 0..np {
        for r in 0..spec.repeats {
            f_star[p][r] = match spec.objectives[p][r].optimum() {
                Some(v) => v,
                None => {
                    // Best noise-free value seen by any method in any repeat of problem p.
                    traces[p]
                        .iter()
                        .flatten()
                        .flatten()
                        .filter_map(|t| t.as_ref().ok())
                        .map(Trace::best_seen)
                        .fold(f64::NEG_INFINITY, f64::max)
                }
            };
        }
    }
    Ok(Suite {
        problems: spec.problems,
        methods: spec.methods,
        traces,
        f_star,
        jobs: counts,
        builds,
    })
}

impl Suite {
    /// Statistics of problem `p`, method `m` (`None` for a not-run method).
    pub fn stats(&self, p: usize, m: usize) -> Option<CellStats> {
        if matches!(self.methods[m], MethodSpec::NotRun { .. }) {
            return None;
        }
        let mut s = CellStats::default();
        let (mut rs, mut bigs, mut times, mut updates) = (vec![], vec![], vec![], vec![]);
        let (mut cpu_times, mut cpu_updates) = (vec![], vec![]);
        for (r, t) in self.traces[p][m].iter().enumerate() {
            match t {
                Some(Ok(t)) => {
                    rs.push(t.simple_regret(self.f_star[p][r]));
                    bigs.push(t.inference_regret(self.f_star[p][r]));
                    times.extend(t.select_s.iter().copied());
                    updates.extend(t.update_s.iter().copied());
                    // Only entries aligned with a wall time count (a malformed longer vector
                    // cannot make a row look complete).
                    cpu_times.extend(t.select_cpu_s.iter().take(t.select_s.len()).flatten());
                    cpu_updates.extend(t.update_cpu_s.iter().take(t.update_s.len()).flatten());
                }
                Some(Err(e)) => s.failures.push(e.clone()),
                None => {}
            }
        }
        s.n = rs.len();
        s.r_curve = curve_stats(&rs);
        s.big_r_curve = curve_stats(&bigs);
        let last =
            |c: &[Vec<f64>]| -> Vec<f64> { c.iter().filter_map(|v| v.last().copied()).collect() };
        s.r_final = mean_sd(&last(&rs));
        s.big_r_final = mean_sd(&last(&bigs));
        s.select = mean_sd(&times);
        s.update = mean_sd(&updates);
        s.select_cpu = mean_sd(&cpu_times);
        s.update_cpu = mean_sd(&cpu_updates);
        s.n_select = times.len();
        s.n_select_cpu = cpu_times.len();
        Some(s)
    }

    /// Index of a method by label.
    pub fn method(&self, label: &str) -> Option<usize> {
        self.methods.iter().position(|m| m.label() == label)
    }

    /// Final mean `R_T` (inference) or `r_T` (simple) of (problem, method label), if it ran.
    pub fn final_mean(&self, p: usize, label: &str, inference: bool) -> Option<f64> {
        let s = self.stats(p, self.method(label)?)?;
        if s.n == 0 {
            return None;
        }
        Some(if inference {
            s.big_r_final.0
        } else {
            s.r_final.0
        })
    }

    /// `curves.csv` rows.
    pub fn curve_rows(&self) -> Vec<CurveRow> {
        let mut rows = Vec::new();
        for p in 0..self.problems.len() {
            for m in 0..self.methods.len() {
                if let Some(s) = self.stats(p, m) {
                    rows.push((
                        self.problems[p].clone(),
                        self.methods[m].label().to_string(),
                        s.r_curve.0,
                        s.r_curve.1,
                        s.big_r_curve.0,
                        s.big_r_curve.1,
                    ));
                }
            }
        }
        rows
    }

    /// Figure panels: for each problem, simple and inference regret of the methods that ran.
    pub fn panels(&self, labels: Option<&[&str]>) -> Vec<(String, String, Vec<Curve>)> {
        let mut panels = Vec::new();
        for p in 0..self.problems.len() {
            for (inference, ylabel) in
                [(false, "simple regret r_t"), (true, "inference regret R_t")]
            {
                let curves = (0..self.methods.len())
                    .filter(|&m| labels.is_none_or(|l| l.contains(&self.methods[m].label())))
                    .filter_map(|m| {
                        let s = self.stats(p, m)?;
                        if s.n == 0 {
                            return None;
                        }
                        let (mean, sd) = if inference { s.big_r_curve } else { s.r_curve };
                        Some(Curve {
                            label: self.methods[m].label().to_string(),
                            mean,
                            sd,
                        })
                    })
                    .collect();
                panels.push((self.problems[p].clone(), ylabel.to_string(), curves));
            }
        }
        panels
    }

    /// A table of final regrets (`mean±sd`, "not run", or "failed") with one column per
    /// problem, and an optional thesis value beside each.
    pub fn regret_table(
        &self,
        inference: bool,
        thesis: Option<ThesisCell<'_>>,
    ) -> (Vec<String>, Vec<Vec<String>>) {
        let mut header = vec!["method".to_string()];
        for p in &self.problems {
            header.push(format!("{p} (ours)"));
            if thesis.is_some() {
                header.push(format!("{p} (thesis)"));
            }
        }
        let mut rows = Vec::new();
        for (m, ms) in self.methods.iter().enumerate() {
            let mut row = vec![ms.label().to_string()];
            for p in 0..self.problems.len() {
                row.push(match self.stats(p, m) {
                    None => "not run".into(),
                    Some(s) if s.n == 0 => format!("failed ({} runs)", s.failures.len()),
                    Some(s) => {
                        let (mu, sd) = if inference { s.big_r_final } else { s.r_final };
                        let mut c = pm(mu, sd);
                        if !s.failures.is_empty() {
                            c.push_str(&format!(" ({} failed)", s.failures.len()));
                        }
                        c
                    }
                });
                if let Some(th) = thesis {
                    row.push(th(ms.label(), p).unwrap_or_else(|| "–".into()));
                }
            }
            rows.push(row);
        }
        (header, rows)
    }

    /// Every failure message, for the report.
    pub fn failure_notes(&self) -> String {
        let mut s = String::new();
        for p in 0..self.problems.len() {
            for m in 0..self.methods.len() {
                if let Some(st) = self.stats(p, m) {
                    for e in st.failures.iter().take(3) {
                        s.push_str(&format!(
                            "* {} / {}: run failed: {e}\n",
                            self.problems[p],
                            self.methods[m].label()
                        ));
                    }
                }
            }
        }
        s
    }
}

/// Which rows ran, which `--methods` left out, and which did not run for another reason (with
/// it), for the report.
pub fn not_run_notes(methods: &[MethodSpec]) -> String {
    let left_out = super::runner::LEFT_OUT;
    let ran: Vec<&str> = methods
        .iter()
        .filter(|m| matches!(m, MethodSpec::Run { .. }))
        .map(MethodSpec::label)
        .collect();
    let filtered: Vec<&str> = methods
        .iter()
        .filter(|m| matches!(m, MethodSpec::NotRun { reason, .. } if reason == left_out))
        .map(MethodSpec::label)
        .collect();
    let nr: Vec<String> = methods
        .iter()
        .filter_map(|m| match m {
            MethodSpec::NotRun { label, reason } if reason != left_out => {
                Some(format!("{label} ({reason})"))
            }
            _ => None,
        })
        .collect();
    let mut s = String::new();
    if !filtered.is_empty() {
        s.push_str(&format!(
            "**Methods run:** {}. **Left out by `--methods`:** {}.\n",
            if ran.is_empty() {
                "none".to_string()
            } else {
                ran.join(", ")
            },
            filtered.join(", ")
        ));
    }
    if !nr.is_empty() {
        s.push_str(&format!("**Not run:** {}.\n", nr.join("; ")));
    }
    s
}

/// The repeats of a run: `--repeats` if given, else the profile's, and the note the report's
/// setting adds when they differ (`" (`--repeats 5`; the profile has 20)"`, or empty).
pub fn repeats_override(
    args: &crate::reproduce::ReproduceArgs,
    profile_repeats: usize,
) -> (usize, String) {
    let repeats = args.repeats.unwrap_or(profile_repeats);
    let note = if repeats != profile_repeats {
        format!(" (`--repeats {repeats}`; the profile has {profile_repeats})")
    } else {
        String::new()
    };
    (repeats, note)
}
