//! Shared plumbing of the ch. 8 experiments (logs, tables and statistics are
//! [`crate::reproduce::table`]'s): the structure-recovery metrics of E1/E4 (spec ch. 8 §6 "Metrics"), a batch-BO runner that
//! records best value and algorithm wall time per iteration, and line/partition figures.

use bo_acquisition::Objective;
use ebo_ensemble::BatchOptimizer;
use gp_core::cpu_time::process_cpu_seconds;
use plotters::prelude::*;

pub use crate::reproduce::PALETTE;
use rand::{Rng, RngCore};
use std::path::Path;

use crate::reproduce::keys::{diff_paths, hash_f64s, short, value_at};
pub use crate::reproduce::table::{md_table, mean_sd, median, pm, write_csv, JsonlSink, RunTag};
use std::time::Instant;

/// Pairwise agreement of a sampled grouping `z` with the truth `truth` (§6 E1 metrics):
/// `(together, apart, rand)`: the fraction of truly-together pairs that `z` puts together
/// (NaN when there are none), of truly-separate pairs that `z` keeps apart (NaN when none),
/// and the Rand index (fraction of all pairs on which they agree).
pub fn pair_agreement(z: &[usize], truth: &[usize]) -> (f64, f64, f64) {
    let d = z.len();
    let (mut tog, mut tog_ok, mut apart, mut apart_ok) = (0usize, 0usize, 0usize, 0usize);
    for i in 0..d {
        for j in i + 1..d {
            let same_t = truth[i] == truth[j];
            let same_z = z[i] == z[j];
            if same_t {
                tog += 1;
                tog_ok += same_z as usize;
            } else {
                apart += 1;
                apart_ok += (!same_z) as usize;
            }
        }
    }
    let f = |a: usize, b: usize| {
        if b == 0 {
            f64::NAN
        } else {
            a as f64 / b as f64
        }
    };
    (
        f(tog_ok, tog),
        f(apart_ok, apart),
        f(tog_ok + apart_ok, tog + apart),
    )
}

/// Labels per dimension from a list of groups.
pub fn labels_of(groups: &[Vec<usize>], d: usize) -> Vec<usize> {
    let mut z = vec![0; d];
    for (m, g) in groups.iter().enumerate() {
        for &j in g {
            z[j] = m;
        }
    }
    z
}

/// `n` uniform points of `[0,1]^d`.
pub fn uniform_points(n: usize, d: usize, rng: &mut impl Rng) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
        .collect()
}

/// The trace of one batch-BO run: noise-free value of the best observed point after each
/// iteration (by observation, evaluated noise-free when the objective is noisy), and the
/// cumulative algorithm time (ask + tell, evaluation excluded).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct BatchTrace {
    /// Best observed `y` of the initial design.
    pub best_init: f64,
    /// Best observed `y` after each iteration.
    pub best: Vec<f64>,
    /// Best noise-free value of the iteration's batch (`f(x_{t,b})` maximised over `b`).
    pub batch_f: Vec<f64>,
    /// Cumulative algorithm seconds after each iteration.
    pub algo_s: Vec<f64>,
    /// Seconds of evaluation per iteration.
    pub eval_s: Vec<f64>,
    /// Cumulative algorithm CPU seconds (all threads) after each iteration (NaN where the
    /// platform has no process CPU clock).
    #[serde(default)]
    pub algo_cpu_s: Vec<f64>,
    /// Failed evaluations.
    pub failures: usize,
}

/// What [`run_batch`] keeps beside the optimiser's own checkpoint: the trace and log lines
/// of the iterations done, so a resumed run reports exactly what an uninterrupted one would
/// (its timings are those of the processes that ran each iteration).
#[derive(serde::Serialize, serde::Deserialize)]
struct RunCheckpoint {
    trace: BatchTrace,
    /// Best observation so far (the initial design's before any iteration).
    best: f64,
    /// Cumulative algorithm seconds so far.
    algo_s: f64,
    /// Cumulative algorithm CPU seconds (all threads) so far; NaN where unavailable.
    #[serde(default)]
    algo_cpu_s: f64,
    /// Observations the optimiser held when the checkpoint was written.
    n_obs: usize,
    /// The JSONL lines of the iterations done.
    log: Vec<serde_json::Value>,
    /// Whether every asked iteration ran. A complete record also loads without its optimiser
    /// file (see [`run_batch`]). Absent (false) in records before session 14.
    #[serde(default)]
    complete: bool,
    /// The `config` and `bounds` of the optimiser's own checkpoint (the fields its `restore`
    /// checks; the whole checkpoint for one without them), written before it was told
    /// anything. A complete record loaded without its optimiser file must match a freshly made
    /// optimiser's. Absent in records before session 14.
    #[serde(default)]
    optimiser_key: Option<serde_json::Value>,
    /// [`hash_f64s`] of the initial design (inputs, then values), checked likewise.
    #[serde(default)]
    init_digest: Option<String>,
}

/// What a run's record is checked against when it loads without its optimiser file: the
/// configuration and bounds in a fresh optimiser's checkpoint (`None` for an optimiser without
/// a checkpoint format) and the digest of the initial design.
struct RunIdentity {
    optimiser_key: Option<serde_json::Value>,
    init_digest: String,
}

/// The fields of an optimiser checkpoint that identify its run: `config` and `bounds` (what
/// every arm's `restore` compares; the rest is run state), or the whole checkpoint where they
/// are not both top-level fields.
fn optimiser_key(checkpoint: serde_json::Value) -> serde_json::Value {
    match (checkpoint.get("config"), checkpoint.get("bounds")) {
        (Some(config), Some(bounds)) => {
            serde_json::json!({ "config": config, "bounds": bounds })
        }
        _ => checkpoint,
    }
}

impl RunIdentity {
    /// Reads `opt`'s checkpoint through a temporary file beside `stem`; call it before `opt` is
    /// told anything.
    fn of(opt: &dyn BatchOptimizer, init: &[(Vec<f64>, f64)], stem: &Path) -> anyhow::Result<Self> {
        use anyhow::Context;
        let name = stem
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = stem.with_file_name(format!("{name}.fresh.tmp"));
        if let Some(dir) = tmp.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let optimiser_key = if opt.checkpoint(&tmp)? {
            let text = std::fs::read_to_string(&tmp)
                .with_context(|| format!("reading {}", tmp.display()))?;
            std::fs::remove_file(&tmp).ok();
            let fresh = serde_json::from_str(&text).with_context(|| {
                format!(
                    "{} is not JSON (a fresh optimiser's checkpoint)",
                    tmp.display()
                )
            })?;
            Some(optimiser_key(fresh))
        } else {
            None
        };
        let init_digest = hash_f64s(
            init.iter()
                .flat_map(|(x, _)| x.iter().copied())
                .chain(init.iter().map(|(_, y)| *y)),
        );
        Ok(Self {
            optimiser_key,
            init_digest,
        })
    }
}

/// Paths of a run's checkpoint: the optimiser's state and the [`RunCheckpoint`].
fn checkpoint_paths(stem: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let name = stem
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    (
        stem.with_file_name(format!("{name}.optimizer.json")),
        stem.with_file_name(format!("{name}.run.json")),
    )
}

/// Restores `opt` and the run state from the checkpoint at `stem` if there is one and the
/// optimiser has a checkpoint format (`Ok(None)`: start from the beginning). A complete record
/// whose optimiser file is absent (run folders kept in git leave it out: it holds every
/// observation) is loaded on its own when it was written for this optimiser's configuration
/// and this initial design (`id`); `opt` is then left as it is.
fn resume_run(
    opt: &mut dyn BatchOptimizer,
    stem: &Path,
    id: &RunIdentity,
    iterations: usize,
) -> anyhow::Result<Option<RunCheckpoint>> {
    use anyhow::Context;
    let (opt_path, run_path) = checkpoint_paths(stem);
    if !run_path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&run_path)
        .with_context(|| format!("reading {}", run_path.display()))?;
    let saved: RunCheckpoint = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a run checkpoint", run_path.display()))?;
    if !opt_path.exists() {
        if !saved.complete || saved.optimiser_key.is_none() {
            // An unfinished run without its optimiser state cannot continue.
            return Ok(None);
        }
        let null = serde_json::Value::Null;
        let (found, expected) = (
            saved.optimiser_key.as_ref().unwrap_or(&null),
            id.optimiser_key.as_ref().unwrap_or(&null),
        );
        let mut fields = Vec::new();
        diff_paths(expected, found, &[], &mut fields, 6);
        if let Some(first) = fields.first() {
            anyhow::bail!(
                "{} is a finished run of another optimiser configuration than this run's: its \
                 optimiser differs in {} (first: record has {}, this run has {}). Delete it to \
                 rerun this run, or use another --out",
                run_path.display(),
                fields.join(", "),
                short(value_at(found, first)),
                short(value_at(expected, first)),
            );
        }
        anyhow::ensure!(
            saved.init_digest.as_deref() == Some(id.init_digest.as_str()),
            "{} is a finished run of another initial design (digest {} against this run's {}): \
             delete it to rerun this run, or use another --out",
            run_path.display(),
            saved.init_digest.as_deref().unwrap_or("none"),
            id.init_digest
        );
        let done = saved.trace.best.len();
        anyhow::ensure!(
            done >= iterations,
            "{} is a finished run of {done} iterations without its optimiser file, so it cannot \
             be continued to the {iterations} this run asks for: delete it to rerun this run, \
             or use another --out",
            run_path.display()
        );
        return Ok(Some(saved));
    }
    if !opt
        .restore(&opt_path)
        .with_context(|| format!("resuming {}", opt_path.display()))?
    {
        return Ok(None);
    }
    anyhow::ensure!(
        opt.n_obs() == saved.n_obs,
        "{} holds {} observations but {} says {} (a write was interrupted between the two \
         files): delete both to rerun this run from the start",
        opt_path.display(),
        opt.n_obs(),
        run_path.display(),
        saved.n_obs
    );
    Ok(Some(saved))
}

/// Writes the checkpoint of a run at `stem` (each file through a temporary file and a rename).
fn save_run(opt: &dyn BatchOptimizer, stem: &Path, saved: &RunCheckpoint) -> anyhow::Result<()> {
    let (opt_path, run_path) = checkpoint_paths(stem);
    if !opt.checkpoint(&opt_path)? {
        return Ok(());
    }
    crate::reproduce::table::write_atomic(&run_path, &serde_json::to_string(saved)?)
}

/// Tells the initial design, then runs `iterations` batches of `batch` points: every point is
/// evaluated with a noise stream keyed by `(noise_seed, t, b)` (so every method sees the same
/// noise at the same iteration and batch slot), in parallel. `noise_free` gives the
/// noise-free value used for the batch regret (for a noise-free objective pass `None` and
/// the observation is used). Writes one JSON line per iteration and calls `progress(t)`.
///
/// With `checkpoint = Some(stem)` and an optimiser that has a checkpoint format (every ch. 8
/// arm: EBO, PBO, CEM, TuRBO, BO-SVI, BO-Add-SVI, SKL), the run is checkpointed after every
/// iteration (`<stem>.optimizer.json`, `<stem>.run.json`) and a run that finds a checkpoint
/// there continues after its last iteration, re-emitting the log lines of the iterations it
/// restores: an interrupted run loses at most the iteration in progress. The files are kept
/// when the run completes, so a later process loads a finished run (its optimiser checkpoint
/// still checks the configuration) instead of repeating it; a checkpoint with more
/// iterations than asked is an error. A finished run's record also loads without the
/// optimiser file (which holds every observation, too large to keep in git: `runs/`), checked
/// against a freshly made optimiser's checkpoint and the initial design's digest instead.
#[allow(clippy::too_many_arguments)]
pub fn run_batch(
    opt: &mut dyn BatchOptimizer,
    obj: &dyn Objective,
    init: &[(Vec<f64>, f64)],
    iterations: usize,
    batch: usize,
    noise_seed: u64,
    noise_free: bool,
    log: &JsonlSink,
    tag: &RunTag<'_>,
    checkpoint: Option<&Path>,
    mut progress: impl FnMut(usize),
) -> anyhow::Result<BatchTrace> {
    use rayon::prelude::*;
    let id = match checkpoint {
        Some(stem) => Some(RunIdentity::of(opt, init, stem)?),
        None => None,
    };
    let resumed = match (checkpoint, &id) {
        (Some(stem), Some(id)) => resume_run(opt, stem, id, iterations)?,
        _ => None,
    };
    let mut saved = match resumed {
        Some(saved) => {
            for line in &saved.log {
                log.write(line)?;
            }
            for t in 1..=saved.trace.best.len() {
                progress(t);
            }
            saved
        }
        None => {
            let t0 = Instant::now();
            let mut best_init = f64::NEG_INFINITY;
            for (x, y) in init {
                opt.tell(x, *y)?;
                best_init = best_init.max(*y);
            }
            RunCheckpoint {
                trace: BatchTrace {
                    best_init,
                    ..Default::default()
                },
                best: best_init,
                algo_s: t0.elapsed().as_secs_f64(),
                algo_cpu_s: 0.0,
                n_obs: opt.n_obs(),
                log: Vec::new(),
                complete: false,
                optimiser_key: None,
                init_digest: None,
            }
        }
    };
    let done = saved.trace.best.len();
    if let (Some(stem), true) = (checkpoint, done > iterations) {
        anyhow::bail!(
            "{} holds {done} iterations but this run asks for {iterations}: delete its \
             checkpoint files to rerun it, or use another --out",
            stem.display()
        );
    }
    for t in done + 1..=iterations {
        let tr = &mut saved.trace;
        let ta = Instant::now();
        let cpu_ask = process_cpu_seconds();
        let xs = opt.ask(batch)?;
        let ask_s = ta.elapsed().as_secs_f64();
        let cpu_ask = process_cpu_seconds()
            .zip(cpu_ask)
            .map_or(f64::NAN, |(b, a)| b - a);
        let te = Instant::now();
        let ys: Vec<(Result<f64, String>, f64)> = xs
            .par_iter()
            .enumerate()
            .map(|(b, x)| {
                let mut rng = noise_rng(noise_seed, t as u64, b as u64);
                let y = obj.eval_noisy(x, &mut rng).map_err(|e| e.to_string());
                let f = if noise_free {
                    y.clone().unwrap_or(f64::NAN)
                } else {
                    obj.eval(x).unwrap_or(f64::NAN)
                };
                (y, f)
            })
            .collect();
        let eval_s = te.elapsed().as_secs_f64();
        let tt = Instant::now();
        let cpu_tell = process_cpu_seconds();
        let mut bf = f64::NEG_INFINITY;
        for (x, (y, f)) in xs.iter().zip(&ys) {
            match y {
                Ok(v) if v.is_finite() => {
                    opt.tell(x, *v)?;
                    saved.best = saved.best.max(*v);
                }
                Ok(v) => {
                    tr.failures += 1;
                    opt.tell_failure(x, &format!("objective returned {v}"))?
                }
                Err(e) => {
                    tr.failures += 1;
                    opt.tell_failure(x, e)?
                }
            }
            if f.is_finite() {
                bf = bf.max(*f);
            }
        }
        saved.algo_s += ask_s + tt.elapsed().as_secs_f64();
        saved.algo_cpu_s += cpu_ask
            + process_cpu_seconds()
                .zip(cpu_tell)
                .map_or(f64::NAN, |(b, a)| b - a);
        let (best, algo) = (saved.best, saved.algo_s);
        tr.best.push(best);
        tr.batch_f.push(bf);
        tr.algo_s.push(algo);
        tr.eval_s.push(eval_s);
        tr.algo_cpu_s.push(saved.algo_cpu_s);
        let line = serde_json::json!({
            "problem": tag.problem, "method": tag.method, "repeat": tag.repeat, "iteration": t,
            "n_obs": opt.n_obs(), "best": best, "batch_best_f": bf, "algo_s": algo,
            "ask_s": ask_s, "eval_s": eval_s, "failures": tr.failures,
            "ask_cpu_s": cpu_ask, "algo_cpu_s": saved.algo_cpu_s,
        });
        log.write(&line)?;
        if let (Some(stem), Some(id)) = (checkpoint, &id) {
            saved.log.push(line);
            saved.n_obs = opt.n_obs();
            saved.complete = t == iterations;
            saved.optimiser_key.clone_from(&id.optimiser_key);
            saved.init_digest = Some(id.init_digest.clone());
            save_run(opt, stem, &saved)?;
        }
        progress(t);
    }
    Ok(saved.trace)
}

/// The noise stream of evaluation `(t, b)`.
pub fn noise_rng(seed: u64, t: u64, b: u64) -> rand_chacha::ChaCha8Rng {
    use rand::SeedableRng;
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(t.wrapping_mul(1_000_003).wrapping_add(b));
    let _ = r.next_u64();
    r
}

/// One panel of a line figure: title, x label, y label, curves `(label, points)`.
pub struct Panel {
    pub title: String,
    pub xlabel: String,
    pub ylabel: String,
    pub curves: Vec<(String, Vec<(f64, f64)>)>,
    /// Log-scale both axes.
    pub loglog: bool,
}

/// A PNG with the panels on a grid of `cols` columns.
pub fn plot_lines(path: &Path, panels: &[Panel], cols: usize) -> anyhow::Result<()> {
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (560 * cols as u32, 420 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, cols));
    for (area, p) in areas.iter().zip(panels) {
        let tf = |v: f64| if p.loglog { v.max(1e-12).log10() } else { v };
        let pts: Vec<(f64, f64)> = p
            .curves
            .iter()
            .flat_map(|c| c.1.iter().map(|&(x, y)| (tf(x), tf(y))))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let (x0, x1, y0, y1) = plot_range(pts.iter().map(|&(x, y)| (x, y, y)));
        let pad = 0.05 * (y1 - y0);
        let suffix = if p.loglog { " (log10)" } else { "" };
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_desc(format!("{}{suffix}", p.xlabel))
            .y_desc(format!("{}{suffix}", p.ylabel))
            .draw()?;
        for (i, (label, c)) in p.curves.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let series: Vec<(f64, f64)> = c
                .iter()
                .map(|&(x, y)| (tf(x), tf(y)))
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            chart
                .draw_series(LineSeries::new(series.clone(), color.stroke_width(2)))?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                });
            chart.draw_series(series.iter().map(|&p| Circle::new(p, 2, color.filled())))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// A curve of a band figure: `(label, [(x, mean, sd)])`.
pub type BandCurve = (String, Vec<(f64, f64, f64)>);

/// One panel of a band figure: curves drawn as a line with a shaded `mean ± sd` band (E2, E3,
/// E8).
pub struct BandPanel {
    pub title: String,
    pub xlabel: String,
    pub ylabel: String,
    pub curves: Vec<BandCurve>,
}

/// A PNG with the band panels on a grid of `cols` columns (colours from [`PALETTE`]).
pub fn plot_bands(path: &Path, panels: &[BandPanel], cols: usize) -> anyhow::Result<()> {
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (560 * cols as u32, 420 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, cols));
    for (area, p) in areas.iter().zip(panels) {
        let finite = |v: &&(f64, f64, f64)| v.0.is_finite() && v.1.is_finite() && v.2.is_finite();
        let (x0, x1, y0, y1) = plot_range(
            p.curves
                .iter()
                .flat_map(|c| c.1.iter().filter(finite))
                .map(|&(x, m, s)| (x, m - s, m + s)),
        );
        let pad = 0.05 * (y1 - y0);
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_desc(p.xlabel.as_str())
            .y_desc(p.ylabel.as_str())
            .draw()?;
        for (i, (label, c)) in p.curves.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let pts: Vec<(f64, f64, f64)> = c.iter().filter(finite).copied().collect();
            let mut band: Vec<(f64, f64)> = pts.iter().map(|&(x, m, s)| (x, m + s)).collect();
            band.extend(pts.iter().rev().map(|&(x, m, s)| (x, m - s)));
            chart.draw_series(std::iter::once(Polygon::new(
                band,
                color.mix(0.15).filled(),
            )))?;
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|&(x, m, _)| (x, m)),
                    color.stroke_width(2),
                ))?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// Simple regret `r_t = f* − max_{τ≤t} f(x_τ)` and averaged cumulative regret
/// `R_t = (1/t) Σ_{τ≤t} (f* − f(x_τ))` (spec ch. 8 §6 "Metrics") of a sequence of noise-free
/// values `f(x_1), f(x_2), …`.
pub fn regrets(f_star: f64, values: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut best = f64::NEG_INFINITY;
    let mut cum = 0.0;
    let mut r = Vec::with_capacity(values.len());
    let mut big_r = Vec::with_capacity(values.len());
    for (t, &v) in values.iter().enumerate() {
        best = best.max(v);
        cum += f_star - v;
        r.push(f_star - best);
        big_r.push(cum / (t + 1) as f64);
    }
    (r, big_r)
}

/// Per-iteration `(t, mean, sd)` over runs of equal length (t from 1).
pub fn band_of(runs: &[Vec<f64>]) -> Vec<(f64, f64, f64)> {
    let len = runs.iter().map(|r| r.len()).min().unwrap_or(0);
    (0..len)
        .map(|t| {
            let v: Vec<f64> = runs.iter().map(|r| r[t]).collect();
            let (m, s) = mean_sd(&v);
            ((t + 1) as f64, m, s)
        })
        .collect()
}

/// `(x0, x1, y0, y1)` covering points given as `(x, y_low, y_high)`: the unit square when there
/// are none, and at least unit width on an axis where all values coincide.
fn plot_range(points: impl Iterator<Item = (f64, f64, f64)>) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, lo, hi) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(lo);
        y1 = y1.max(hi);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-12 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-12 {
        y1 = y0 + 1.0;
    }
    (x0, x1, y0, y1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bo_benchmarks::synthetic::Branin;
    use ebo_ensemble::{EboConfig, EboOptimizer, FStar};

    /// EBO that refuses to ask after `fail_after` batches: a run killed mid-way.
    struct Killed {
        inner: EboOptimizer,
        asks: usize,
        fail_after: usize,
    }

    impl BatchOptimizer for Killed {
        fn ask(&mut self, n: usize) -> ebo_ensemble::Result<Vec<Vec<f64>>> {
            self.asks += 1;
            if self.asks > self.fail_after {
                return Err(ebo_ensemble::EboError::Io {
                    path: "-".into(),
                    reason: "killed".into(),
                });
            }
            self.inner.ask(n)
        }
        fn tell(&mut self, x: &[f64], y: f64) -> ebo_ensemble::Result<()> {
            self.inner.tell(x, y)
        }
        fn tell_failure(&mut self, x: &[f64], reason: &str) -> ebo_ensemble::Result<()> {
            self.inner.tell_failure(x, reason)
        }
        fn n_obs(&self) -> usize {
            self.inner.n_obs()
        }
        fn best(&self) -> Option<(Vec<f64>, f64)> {
            self.inner.best()
        }
        fn checkpoint(&self, path: &Path) -> ebo_ensemble::Result<bool> {
            self.inner.checkpoint(path)
        }
        fn restore(&mut self, path: &Path) -> ebo_ensemble::Result<bool> {
            self.inner.restore(path)
        }
    }

    fn ebo(fail_after: usize) -> Killed {
        ebo_seeded(fail_after, 9)
    }

    fn ebo_seeded(fail_after: usize, seed: u64) -> Killed {
        let cfg = EboConfig {
            batch_size: 5,
            max_leaves: 4,
            split_threshold: 10,
            noise_sd: 0.05,
            f_star: FStar::Known(0.0),
            opt_n: 40,
            local_max_evals: 10,
            gibbs_sweeps: 1,
            min_candidates_per_leaf: 3,
            seed,
            ..EboConfig::push14()
        };
        Killed {
            inner: EboOptimizer::for_objective(&Branin::new(), cfg).unwrap(),
            asks: 0,
            fail_after,
        }
    }

    /// The iteration-dependent fields of a log line (timings differ between processes).
    fn outcome(line: &str) -> (u64, u64, String, String) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        (
            v["iteration"].as_u64().unwrap(),
            v["n_obs"].as_u64().unwrap(),
            v["best"].to_string(),
            v["batch_best_f"].to_string(),
        )
    }

    #[test]
    fn killed_run_resumes_from_its_checkpoint() {
        let dir = std::env::temp_dir().join(format!("sp-ch8-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = Branin::new();
        let b = f.bounds();
        let init: Vec<(Vec<f64>, f64)> = (0..12)
            .map(|i| {
                let u = [(i as f64 * 0.37) % 1.0, (i as f64 * 0.61) % 1.0];
                let x = bo_acquisition::from_unit(&b, &u);
                let y = f.eval(&x).unwrap();
                (x, y)
            })
            .collect();
        let tag = RunTag {
            problem: "branin",
            method: "EBO",
            repeat: 0,
        };
        let run = |opt: &mut Killed, log: &Path, stem: Option<&Path>| {
            let sink = JsonlSink::create(log).unwrap();
            let mut seen = Vec::new();
            let out = run_batch(opt, &f, &init, 4, 5, 3, false, &sink, &tag, stem, |t| {
                seen.push(t)
            });
            (out, seen)
        };
        let (whole, seen) = run(&mut ebo(usize::MAX), &dir.join("whole.jsonl"), None);
        let whole = whole.unwrap();
        assert_eq!(seen, vec![1, 2, 3, 4]);
        let stem = dir.join("EBO-p0-r0");
        let (killed, _) = run(&mut ebo(2), &dir.join("killed.jsonl"), Some(&stem));
        assert!(killed.is_err());
        let (opt_file, run_file) = checkpoint_paths(&stem);
        assert!(opt_file.exists() && run_file.exists());
        let mut again = ebo(usize::MAX);
        let (resumed, seen) = run(&mut again, &dir.join("resumed.jsonl"), Some(&stem));
        let resumed = resumed.unwrap();
        assert_eq!(seen, vec![1, 2, 3, 4]);
        assert_eq!(again.asks, 2, "only iterations 3 and 4 asked again");
        assert_eq!(resumed.best, whole.best);
        assert_eq!(resumed.batch_f, whole.batch_f);
        assert_eq!(resumed.best_init, whole.best_init);
        assert_eq!(again.n_obs(), 12 + 4 * 5);
        let lines = |f: &str| -> Vec<_> {
            std::fs::read_to_string(dir.join(f))
                .unwrap()
                .lines()
                .map(outcome)
                .collect()
        };
        assert_eq!(lines("resumed.jsonl"), lines("whole.jsonl"));
        assert!(opt_file.exists() && run_file.exists());
        let mut loaded = ebo(usize::MAX);
        let (finished, seen) = run(&mut loaded, &dir.join("loaded.jsonl"), Some(&stem));
        let finished = finished.unwrap();
        assert_eq!(seen, vec![1, 2, 3, 4]);
        assert_eq!(loaded.asks, 0, "a finished run is loaded, not rerun");
        assert_eq!(finished.best, whole.best);
        assert_eq!(lines("loaded.jsonl"), lines("whole.jsonl"));
        // A finished record loads on its own once its optimiser file is gone (run folders in
        // git keep only the record) ...
        std::fs::remove_file(&opt_file).unwrap();
        let mut alone = ebo(usize::MAX);
        let (finished, seen) = run(&mut alone, &dir.join("alone.jsonl"), Some(&stem));
        assert_eq!(finished.unwrap().best, whole.best);
        assert_eq!(seen, vec![1, 2, 3, 4]);
        assert_eq!(
            (alone.asks, alone.n_obs()),
            (0, 0),
            "loaded, not rerun or restored"
        );
        assert_eq!(lines("alone.jsonl"), lines("whole.jsonl"));
        // ... but only for the optimiser and initial design it was written for, and only to
        // the iterations it holds.
        let mut other = ebo_seeded(usize::MAX, 10);
        let e = run(&mut other, &dir.join("other.jsonl"), Some(&stem))
            .0
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("another optimiser configuration") && e.contains("seed"),
            "{e}"
        );
        // The error of a fresh EBO run on `design` for `iterations` against the record.
        let refused = |design: &[(Vec<f64>, f64)], iterations: usize| {
            let sink = JsonlSink::create(&dir.join("refused.jsonl")).unwrap();
            run_batch(
                &mut ebo(usize::MAX),
                &f,
                design,
                iterations,
                5,
                3,
                false,
                &sink,
                &tag,
                Some(&stem),
                |_| {},
            )
            .unwrap_err()
            .to_string()
        };
        let moved: Vec<(Vec<f64>, f64)> = init.iter().map(|(x, y)| (x.clone(), y + 1.0)).collect();
        let e = refused(&moved, 4);
        assert!(e.contains("another initial design"), "{e}");
        let e = refused(&init, 6);
        assert!(e.contains("cannot be continued to the 6"), "{e}");
        let e = refused(&init, 3);
        assert!(
            e.contains("holds 4 iterations") && e.contains("asks for 3"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
