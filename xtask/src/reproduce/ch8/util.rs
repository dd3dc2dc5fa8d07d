//! Shared plumbing of the ch. 8 experiments (logs, tables and statistics are
//! [`crate::reproduce::table`]'s): the structure-recovery metrics of E1/E4 (spec ch. 8 §6 "Metrics"), a batch-BO runner that
//! records best value and algorithm wall time per iteration, and line/partition figures.

use bo_acquisition::Objective;
use ebo_ensemble::BatchOptimizer;
use plotters::prelude::*;

pub use crate::reproduce::PALETTE;
use rand::{Rng, RngCore};
use std::path::Path;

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
#[derive(Debug, Clone, Default)]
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
    /// Failed evaluations.
    pub failures: usize,
}

/// Tells the initial design, then runs `iterations` batches of `batch` points: every point is
/// evaluated with a noise stream keyed by `(noise_seed, t, b)` (so every method sees the same
/// noise at the same iteration and batch slot), in parallel. `noise_free` gives the
/// noise-free value used for the batch regret (for a noise-free objective pass `None` and
/// the observation is used). Writes one JSON line per iteration.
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
    mut progress: impl FnMut(),
) -> anyhow::Result<BatchTrace> {
    use rayon::prelude::*;
    let mut tr = BatchTrace {
        best_init: f64::NEG_INFINITY,
        ..Default::default()
    };
    let t0 = Instant::now();
    for (x, y) in init {
        opt.tell(x, *y)?;
        tr.best_init = tr.best_init.max(*y);
    }
    let mut algo = t0.elapsed().as_secs_f64();
    let mut best = tr.best_init;
    for t in 1..=iterations {
        let ta = Instant::now();
        let xs = opt.ask(batch)?;
        let ask_s = ta.elapsed().as_secs_f64();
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
        let mut bf = f64::NEG_INFINITY;
        for (x, (y, f)) in xs.iter().zip(&ys) {
            match y {
                Ok(v) if v.is_finite() => {
                    opt.tell(x, *v)?;
                    best = best.max(*v);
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
        algo += ask_s + tt.elapsed().as_secs_f64();
        tr.best.push(best);
        tr.batch_f.push(bf);
        tr.algo_s.push(algo);
        tr.eval_s.push(eval_s);
        log.write(&serde_json::json!({
            "problem": tag.problem, "method": tag.method, "repeat": tag.repeat, "iteration": t,
            "n_obs": opt.n_obs(), "best": best, "batch_best_f": bf, "algo_s": algo,
            "ask_s": ask_s, "eval_s": eval_s, "failures": tr.failures,
        }))?;
        progress();
    }
    Ok(tr)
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
