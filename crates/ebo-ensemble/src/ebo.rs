//! The EBO driver (ch. 8 §3.1, Algorithm of §3.1) as an ask/tell optimiser with a serde
//! checkpoint.
//!
//! Iteration `t`: a Mondrian partition of the observations (§3.2, or PBO's fixed one, §3.9),
//! quotas (§3.6), the leaf workers in parallel (§3.4–3.5, through an [`Executor`]), the
//! synchronisation of `(z, k)` (§3.8) and the batch filter (§3.7). [`EboOptimizer::ask`]
//! returns the batch (objective units); [`EboOptimizer::tell`] records each observation and
//! [`EboOptimizer::tell_failure`] a point whose evaluation failed (kept in
//! [`EboState::failures`], never silently dropped). The iteration ends when every point of
//! the batch has been told. The whole run is an [`EboState`]; [`EboOptimizer::save`] and
//! [`EboOptimizer::resume`] checkpoint it, and a resumed run continues exactly as an
//! uninterrupted one (asking again mid-batch returns the outstanding points).

use crate::budget::budget_allocation;
use crate::config::{EboConfig, FStar, FilterKind, PartitionKind};
use crate::error::{check_finite, ensure, EboError, Result};
use crate::executor::{Executor, Local};
use crate::filter::{heuristic_filter, logdet_filter, sort_candidates, Candidate};
use crate::gibbs::prior_draw;
use crate::laplace::AdditiveLaplace;
use crate::leaf::LeafTask;
use crate::mondrian::{assign_points, fixed_partition, mondrian_partition, Leaf};
use crate::rng::{stream, Purpose};
use crate::sync::{sync_k, sync_z};
use bo_acquisition::{from_unit, to_unit, Objective};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// The batch of an iteration that is not fully told yet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PendingBatch {
    /// The iteration it belongs to (`iteration + 1` of the state).
    pub iteration: u64,
    /// The points, objective units.
    pub points: Vec<Vec<f64>>,
    /// Which of them have been told (observation or failure).
    pub done: Vec<bool>,
}

/// A point whose evaluation failed: logged and kept, not used by the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// The point (objective units).
    pub x: Vec<f64>,
    /// Iteration of the batch it belonged to (0: not from a batch).
    pub iteration: u64,
    /// Why it failed.
    pub reason: String,
}

/// Where the time of one iteration went (seconds; ch. 8 issue "where the time goes").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationTimings {
    /// Iteration.
    pub iteration: u64,
    /// Number of leaves.
    pub n_leaves: usize,
    /// Observations used.
    pub n_obs: usize,
    /// Growing the partition.
    pub partition_s: f64,
    /// Wall time of the parallel leaf phase.
    pub leaves_wall_s: f64,
    /// CPU time of this process over the leaf phase, all threads together: the leaf phase's
    /// honest cost on a shared machine (under MPI, rank 0's share only). 0 in older
    /// checkpoints and where the process CPU clock is not available.
    #[serde(default)]
    pub leaves_cpu_s: f64,
    /// Sum over leaves of the worker threads' CPU time in the Gibbs sampler
    /// ([`crate::LeafResult::gibbs_secs`]).
    pub gibbs_cpu_s: f64,
    /// Sum over leaves of the worker threads' CPU time in the acquisition.
    pub acq_cpu_s: f64,
    /// Per-leaf task times (Gibbs + acquisition, thread CPU), for the simulated speed-up of E4.
    pub leaf_task_s: Vec<f64>,
    /// Observations per leaf (overlap included).
    pub leaf_sizes: Vec<usize>,
    /// Synchronisation and filter.
    pub filter_s: f64,
    /// Sum over leaves of the Gibbs samplers' Cholesky work, `Σ n³/3` per factorisation done
    /// (memo hits excluded, [`crate::LeafResult::gibbs_chol_flops`]); with
    /// [`IterationTimings::gibbs_cpu_s`] the achieved rate. Absent in older checkpoints: 0.
    #[serde(default)]
    pub gibbs_chol_flops: f64,
    /// Per-leaf Cholesky work of the Gibbs samplers (`Σ n³/3`, task order). Absent in older
    /// checkpoints: empty.
    #[serde(default)]
    pub leaf_chol_flops: Vec<f64>,
}

/// One line of the JSONL run history (ch. 8 §8 "JSONL history"): the state after a completed
/// iteration with where its time went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryRecord {
    /// Completed iteration `t` (new batches only, §9 item 13).
    pub iteration: u64,
    /// Observations after the iteration.
    pub n_obs: usize,
    /// Best observation so far (`NaN` serialises as `null`: none yet).
    pub best: Option<f64>,
    /// Best observation of this iteration's batch.
    pub batch_best: Option<f64>,
    /// Failed evaluations so far.
    pub n_failures: usize,
    /// Leaves of the iteration's partition.
    pub n_leaves: usize,
    /// Partition + task assembly (s).
    pub partition_s: f64,
    /// Wall time of the parallel leaf phase (s).
    pub leaves_wall_s: f64,
    /// Process CPU time over the leaf phase, all threads (s; 0 in older histories).
    #[serde(default)]
    pub leaves_cpu_s: f64,
    /// Sum over leaves of the worker threads' Gibbs CPU time (s).
    pub gibbs_cpu_s: f64,
    /// Sum over leaves of the worker threads' acquisition CPU time (s).
    pub acq_cpu_s: f64,
    /// Synchronisation and filter (s).
    pub filter_s: f64,
    /// Largest leaf (observations, overlap included).
    pub max_leaf_size: usize,
}

impl HistoryRecord {
    /// The record of the last completed iteration of `state`.
    pub fn of(state: &EboState) -> Option<Self> {
        let t = state
            .timings
            .iter()
            .rev()
            .find(|t| t.iteration == state.iteration)?;
        let best = state
            .y
            .iter()
            .copied()
            .fold(None, |a: Option<f64>, b| Some(a.map_or(b, |a| a.max(b))));
        let batch_best = state.y[t.n_obs.min(state.y.len())..]
            .iter()
            .copied()
            .fold(None, |a: Option<f64>, b| Some(a.map_or(b, |a| a.max(b))));
        Some(Self {
            iteration: state.iteration,
            n_obs: state.y.len(),
            best,
            batch_best,
            n_failures: state.failures.len(),
            n_leaves: t.n_leaves,
            partition_s: t.partition_s,
            leaves_wall_s: t.leaves_wall_s,
            leaves_cpu_s: t.leaves_cpu_s,
            gibbs_cpu_s: t.gibbs_cpu_s,
            acq_cpu_s: t.acq_cpu_s,
            filter_s: t.filter_s,
            max_leaf_size: t.leaf_sizes.iter().copied().max().unwrap_or(0),
        })
    }

    /// Appends the record as one JSON line to `path`.
    pub fn append_to(&self, path: &Path) -> Result<()> {
        use std::io::Write;
        let io = |e: std::io::Error| EboError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let line = serde_json::to_string(self).map_err(|e| EboError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(io)?;
        writeln!(f, "{line}").map_err(io)
    }
}

/// The whole run (serialisable checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EboState {
    /// Settings.
    pub config: EboConfig,
    /// The problem's box (objective units).
    pub bounds: Vec<(f64, f64)>,
    /// Observed inputs, unit cube.
    pub x: Vec<Vec<f64>>,
    /// Observations.
    pub y: Vec<f64>,
    /// Completed batch iterations (the counter counts new batches only, §9 item 13).
    pub iteration: u64,
    /// Synchronised grouping after the last iteration.
    pub z: Option<Vec<usize>>,
    /// Synchronised cut rates after the last iteration.
    pub k: Option<Vec<u32>>,
    /// The batch being evaluated, if any.
    pub pending: Option<PendingBatch>,
    /// Failed evaluations.
    pub failures: Vec<Failure>,
    /// PBO's fixed boxes (drawn at the first iteration).
    pub fixed_boxes: Option<Vec<Leaf>>,
    /// Per-iteration timings.
    pub timings: Vec<IterationTimings>,
}

/// Ask/tell batch optimiser interface shared by EBO, PBO, CEM, TuRBO and SKL.
pub trait BatchOptimizer {
    /// The next batch of `n` points (objective units). Asking again before the batch is fully
    /// told returns its outstanding points.
    fn ask(&mut self, n: usize) -> Result<Vec<Vec<f64>>>;
    /// Records `y = f(x)` (objective units).
    fn tell(&mut self, x: &[f64], y: f64) -> Result<()>;
    /// Records that evaluating `x` failed.
    fn tell_failure(&mut self, x: &[f64], reason: &str) -> Result<()>;
    /// Number of observations.
    fn n_obs(&self) -> usize;
    /// Best observation so far.
    fn best(&self) -> Option<(Vec<f64>, f64)>;
    /// Writes the whole state to `path` so that [`BatchOptimizer::restore`] continues the run
    /// exactly where it stood. `Ok(false)` (the default): this optimiser has no checkpoint
    /// format, and a caller that must resume reruns it from the start.
    fn checkpoint(&self, path: &Path) -> Result<bool> {
        let _ = path;
        Ok(false)
    }
    /// Replaces the state by the checkpoint at `path`, written by [`BatchOptimizer::checkpoint`]
    /// of an optimiser with the same configuration and bounds (an error names the first field
    /// that differs). `Ok(false)` (the default): no checkpoint format, nothing changed.
    fn restore(&mut self, path: &Path) -> Result<bool> {
        let _ = path;
        Ok(false)
    }
}

/// Ensemble Bayesian Optimization (ch. 8 §3).
#[derive(Debug, Clone)]
pub struct EboOptimizer {
    state: EboState,
}

fn check_bounds(bounds: &[(f64, f64)]) -> Result<()> {
    ensure(!bounds.is_empty(), "problem bounds", || {
        "no input dimension".into()
    })?;
    for (j, &(lo, hi)) in bounds.iter().enumerate() {
        ensure(
            lo.is_finite() && hi.is_finite() && lo < hi,
            "problem bounds",
            || format!("dimension {j} has bounds ({lo}, {hi}); need finite lo < hi"),
        )?;
    }
    Ok(())
}

/// Names the first field where two JSON values differ.
fn first_difference(
    a: &serde_json::Value,
    b: &serde_json::Value,
    path: &str,
) -> Option<(String, String, String)> {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            for (k, va) in x {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match y.get(k) {
                    Some(vb) => {
                        if let Some(d) = first_difference(va, vb, &p) {
                            return Some(d);
                        }
                    }
                    None => return Some((p, va.to_string(), "missing".into())),
                }
            }
            None
        }
        _ if a != b => Some((path.to_string(), a.to_string(), b.to_string())),
        _ => None,
    }
}

/// Writes `state` as JSON to `path` through a temporary file (`path` with the extension
/// `tmp`) and a rename, so an interrupted write leaves the previous checkpoint intact (the
/// checkpoints of every [`BatchOptimizer`] with a format).
pub(crate) fn write_checkpoint<T: Serialize>(path: &Path, state: &T) -> Result<()> {
    let io = |e: std::io::Error| EboError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let text = serde_json::to_string(state).map_err(|e| EboError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Reads the checkpoint at `path` written by [`write_checkpoint`]; a file that does not parse
/// as `T` is an [`EboError::Io`] saying it is not `what` (e.g. "an EBO") checkpoint.
pub(crate) fn read_checkpoint<T: serde::de::DeserializeOwned>(
    path: &Path,
    what: &str,
) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| EboError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| EboError::Io {
        path: path.display().to_string(),
        reason: format!("not {what} checkpoint: {e}"),
    })
}

/// Checks that a checkpoint written with `config_in_checkpoint` on `bounds_in_checkpoint`
/// belongs to a run with `config` on `bounds`: [`EboError::CheckpointMismatch`] names the
/// first differing field (`config.<field>`, or `bounds`) otherwise.
pub(crate) fn check_same_run<C: Serialize>(
    config_in_checkpoint: &C,
    config: &C,
    bounds_in_checkpoint: &[(f64, f64)],
    bounds: &[(f64, f64)],
) -> Result<()> {
    let a = serde_json::to_value(config_in_checkpoint).expect("config serialises");
    let b = serde_json::to_value(config).expect("config serialises");
    if let Some((field, c, r)) = first_difference(&a, &b, "config") {
        return Err(EboError::CheckpointMismatch {
            field,
            in_checkpoint: c,
            in_run: r,
        });
    }
    if bounds_in_checkpoint != bounds {
        return Err(EboError::CheckpointMismatch {
            field: "bounds".into(),
            in_checkpoint: format!("{bounds_in_checkpoint:?}"),
            in_run: format!("{bounds:?}"),
        });
    }
    Ok(())
}

impl EboOptimizer {
    /// A fresh run on the box `bounds` (objective units). Errors name the invalid setting.
    pub fn new(bounds: Vec<(f64, f64)>, config: EboConfig) -> Result<Self> {
        check_bounds(&bounds)?;
        config.validate(bounds.len())?;
        Ok(Self {
            state: EboState {
                config,
                bounds,
                x: Vec::new(),
                y: Vec::new(),
                iteration: 0,
                z: None,
                k: None,
                pending: None,
                failures: Vec::new(),
                fixed_boxes: None,
                timings: Vec::new(),
            },
        })
    }

    /// A run on an [`Objective`]'s box.
    pub fn for_objective(obj: &dyn Objective, config: EboConfig) -> Result<Self> {
        Self::new(obj.bounds(), config)
    }

    /// Continues from a saved state (validated).
    pub fn from_state(state: EboState) -> Result<Self> {
        check_bounds(&state.bounds)?;
        state.config.validate(state.bounds.len())?;
        ensure(state.x.len() == state.y.len(), "EboState", || {
            format!(
                "{} inputs but {} observations",
                state.x.len(),
                state.y.len()
            )
        })?;
        Ok(Self { state })
    }

    /// The state (for checkpoints and reports).
    pub fn state(&self) -> &EboState {
        &self.state
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.state.bounds.len()
    }

    /// Writes the state as JSON to `path` (through a temporary file and a rename, so an
    /// interrupted write leaves the previous checkpoint intact).
    pub fn save(&self, path: &Path) -> Result<()> {
        write_checkpoint(path, &self.state)
    }

    /// Resumes the checkpoint at `path`, checking that it was written by a run with this
    /// `config` and `bounds` ([`EboError::CheckpointMismatch`] names the first differing
    /// field otherwise).
    pub fn resume(path: &Path, config: &EboConfig, bounds: &[(f64, f64)]) -> Result<Self> {
        let state: EboState = read_checkpoint(path, "an EBO")?;
        check_same_run(&state.config, config, &state.bounds, bounds)?;
        Self::from_state(state)
    }

    fn f_star(&self) -> f64 {
        match self.state.config.f_star {
            FStar::Known(v) => v,
            FStar::ObservedMaxPlusSd(c) => {
                let y = &self.state.y;
                if y.len() < 2 {
                    return y.first().copied().unwrap_or(0.0) + c;
                }
                let n = y.len() as f64;
                let mean = y.iter().sum::<f64>() / n;
                let sd = (y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt();
                y.iter().copied().fold(f64::NEG_INFINITY, f64::max) + c * sd.max(1e-12)
            }
        }
    }

    /// The `(z, k)` leaves start from this iteration.
    fn current_zk(&self) -> (Vec<usize>, Vec<u32>) {
        let cfg = &self.state.config;
        let d = self.dim();
        let (pz, pk) = prior_draw(d, cfg, &mut stream(cfg.seed, 0, 0, Purpose::Prior));
        let z = self
            .state
            .z
            .clone()
            .or_else(|| cfg.initial_z.clone())
            .unwrap_or(pz);
        let k = self
            .state
            .k
            .clone()
            .or_else(|| cfg.initial_k.clone())
            .unwrap_or(pk);
        (z, k)
    }

    /// The partition of iteration `t`.
    fn partition(&mut self, t: u64) -> Vec<Leaf> {
        let cfg = &self.state.config;
        let d = self.dim();
        match cfg.partition {
            PartitionKind::Mondrian => {
                let mut rng = stream(cfg.seed, t, 0, Purpose::Partition);
                mondrian_partition(
                    &self.state.x,
                    d,
                    cfg.max_leaves,
                    cfg.split_threshold,
                    cfg.leaf_overlap,
                    &mut rng,
                )
            }
            PartitionKind::Fixed => {
                if self.state.fixed_boxes.is_none() {
                    let mut rng = stream(cfg.seed, 0, 0, Purpose::Partition);
                    self.state.fixed_boxes = Some(fixed_partition(d, cfg.max_leaves, &mut rng));
                }
                assign_points(
                    self.state.fixed_boxes.as_ref().expect("just set"),
                    &self.state.x,
                    cfg.leaf_overlap,
                )
            }
        }
    }

    /// Proposes the batch of the next iteration with `executor` (or returns the outstanding
    /// points of the pending one).
    pub fn ask_with(&mut self, n: usize, executor: &dyn Executor) -> Result<Vec<Vec<f64>>> {
        ensure(n >= 1, "batch size", || {
            "0: ask for at least one point".into()
        })?;
        if let Some(p) = &self.state.pending {
            return Ok(p
                .points
                .iter()
                .zip(&p.done)
                .filter(|(_, &d)| !d)
                .map(|(x, _)| x.clone())
                .collect());
        }
        let t = self.state.iteration + 1;
        let d = self.dim();
        let t0 = Instant::now();
        let leaves = self.partition(t);
        let cfg = self.state.config.clone();
        let quotas = budget_allocation(&leaves, &self.state.y, n, cfg.min_candidates_per_leaf);
        let f_star = self.f_star();
        let (z0, k0) = self.current_zk();
        let tasks: Vec<LeafTask> = leaves
            .iter()
            .zip(&quotas)
            .enumerate()
            .map(|(j, (v, &q))| LeafTask {
                leaf: j,
                iteration: t,
                lo: v.lo.clone(),
                hi: v.hi.clone(),
                x: v.points
                    .iter()
                    .flat_map(|&i| self.state.x[i].iter().copied())
                    .collect(),
                y: v.points.iter().map(|&i| self.state.y[i]).collect(),
                quota: q,
                z0: z0.clone(),
                k0: k0.clone(),
                f_star,
            })
            .collect();
        let partition_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let cpu1 = crate::cpu_time::process_cpu_seconds();
        let results = executor
            .run_leaves(&tasks, &cfg, d)
            .into_iter()
            .collect::<Result<Vec<_>>>()?;
        let leaves_wall_s = t1.elapsed().as_secs_f64();
        let leaves_cpu_s = match (cpu1, crate::cpu_time::process_cpu_seconds()) {
            (Some(a), Some(b)) => b - a,
            // 0, not NaN: the timings live in the serde checkpoint, and JSON has no NaN.
            _ => 0.0,
        };
        let t2 = Instant::now();
        let (z, k) = if cfg.gibbs_sweeps > 0 {
            let mut rng = stream(cfg.seed, t, 0, Purpose::Filter);
            let zs: Vec<&[usize]> = results.iter().filter_map(|r| r.z.as_deref()).collect();
            let ks: Vec<&[u32]> = results.iter().filter_map(|r| r.k.as_deref()).collect();
            (
                sync_z(&zs, d, cfg.dim_limit, &mut rng).unwrap_or(z0),
                sync_k(&ks, d, cfg.k_min, cfg.k_max).unwrap_or(k0),
            )
        } else {
            (z0, k0)
        };
        let mut cands: Vec<Candidate> = results
            .iter()
            .flat_map(|r| {
                r.cands
                    .iter()
                    .zip(&r.eta)
                    .enumerate()
                    .map(move |(i, (x, &eta))| Candidate {
                        x: x.clone(),
                        eta,
                        leaf: r.leaf,
                        index: i,
                    })
            })
            .collect();
        sort_candidates(&mut cands);
        let chosen = match cfg.filter {
            FilterKind::LogDet => {
                let kernel = AdditiveLaplace::new(&z, &k, cfg.group_norm);
                logdet_filter(&cands, n, &kernel, cfg.noise_sd * cfg.noise_sd, cfg.n_top)
            }
            FilterKind::Heuristic => {
                let mut rng = stream(cfg.seed, t, 1, Purpose::Filter);
                heuristic_filter(cands.len(), n, &mut rng)
            }
        };
        let points: Vec<Vec<f64>> = chosen
            .iter()
            .map(|&i| from_unit(&self.state.bounds, &cands[i].x))
            .collect();
        let filter_s = t2.elapsed().as_secs_f64();
        self.state.z = Some(z);
        self.state.k = Some(k);
        self.state.timings.push(IterationTimings {
            iteration: t,
            n_leaves: leaves.len(),
            n_obs: self.state.y.len(),
            partition_s,
            leaves_wall_s,
            leaves_cpu_s,
            gibbs_cpu_s: results.iter().map(|r| r.gibbs_secs).sum(),
            acq_cpu_s: results.iter().map(|r| r.acq_secs).sum(),
            leaf_task_s: results.iter().map(|r| r.gibbs_secs + r.acq_secs).collect(),
            leaf_sizes: tasks.iter().map(|t| t.y.len()).collect(),
            filter_s,
            gibbs_chol_flops: results.iter().map(|r| r.gibbs_chol_flops).sum(),
            leaf_chol_flops: results.iter().map(|r| r.gibbs_chol_flops).collect(),
        });
        tracing::debug!(
            iteration = t,
            leaves = leaves.len(),
            candidates = cands.len(),
            partition_s,
            leaves_wall_s,
            filter_s,
            "EBO batch proposed"
        );
        self.state.pending = Some(PendingBatch {
            iteration: t,
            done: vec![false; points.len()],
            points: points.clone(),
        });
        Ok(points)
    }

    /// The outstanding points of the pending batch with their index in the batch.
    pub fn outstanding(&self) -> Vec<(usize, Vec<f64>)> {
        self.state
            .pending
            .as_ref()
            .map(|p| {
                p.points
                    .iter()
                    .zip(&p.done)
                    .enumerate()
                    .filter(|(_, (_, &d))| !d)
                    .map(|(i, (x, _))| (i, x.clone()))
                    .collect()
            })
            .unwrap_or_default()
    }

    fn check_x(&self, x: &[f64]) -> Result<()> {
        if x.len() != self.dim() {
            return Err(EboError::DimensionMismatch {
                what: "told point",
                expected: self.dim(),
                got: x.len(),
            });
        }
        check_finite("told point x", x)
    }

    /// Marks `x` done in the pending batch; completes the iteration when all are done.
    fn mark_done(&mut self, x: &[f64]) {
        let Some(p) = &mut self.state.pending else {
            return;
        };
        if let Some(i) = (0..p.points.len()).find(|&i| !p.done[i] && p.points[i] == x) {
            p.done[i] = true;
        }
        if p.done.iter().all(|&d| d) {
            self.state.iteration = p.iteration;
            self.state.pending = None;
            tracing::info!(
                iteration = self.state.iteration,
                n_obs = self.state.y.len(),
                best = self.best().map(|b| b.1).unwrap_or(f64::NAN),
                "EBO iteration complete"
            );
        }
    }

    /// Runs `iterations` more batch iterations of `batch` points on `objective`: evaluations
    /// in parallel (rayon), each with its own noise stream keyed by `(seed, t, b)`; failed
    /// evaluations (an `Err` or a non-finite value) are logged and kept as [`Failure`]s.
    /// After every iteration the state is saved to `checkpoint` (if given) and `on_iteration`
    /// is called (progress bars live in the caller).
    pub fn run(
        &mut self,
        objective: &dyn Objective,
        iterations: u64,
        batch: usize,
        checkpoint: Option<&Path>,
        on_iteration: &mut dyn FnMut(&EboState),
    ) -> Result<()> {
        self.run_logged(objective, iterations, batch, checkpoint, None, on_iteration)
    }

    /// The [`HistoryRecord`] of the last completed iteration (`None` before the first one).
    pub fn history_record(&self) -> Option<HistoryRecord> {
        HistoryRecord::of(&self.state)
    }

    /// [`EboOptimizer::run`], appending one JSON line ([`HistoryRecord`]) per completed
    /// iteration to `history` (created if missing, appended to on resume, so a killed and
    /// resumed run leaves one line per iteration).
    pub fn run_logged(
        &mut self,
        objective: &dyn Objective,
        iterations: u64,
        batch: usize,
        checkpoint: Option<&Path>,
        history: Option<&Path>,
        on_iteration: &mut dyn FnMut(&EboState),
    ) -> Result<()> {
        let target = self.state.iteration + iterations;
        let local = Local::new();
        while self.state.iteration < target {
            self.ask_with(batch, &local)?;
            let t = self
                .state
                .pending
                .as_ref()
                .map(|p| p.iteration)
                .unwrap_or(0);
            let seed = self.state.config.seed;
            let todo = self.outstanding();
            let ys: Vec<_> = todo
                .par_iter()
                .map(|(b, x)| {
                    let mut rng = stream(seed, t, *b as u64, Purpose::Evaluation);
                    objective.eval_noisy(x, &mut rng)
                })
                .collect();
            for ((_, x), y) in todo.iter().zip(ys) {
                match y {
                    Ok(v) if v.is_finite() => self.tell(x, v)?,
                    Ok(v) => self.tell_failure(x, &format!("objective returned {v}"))?,
                    Err(e) => self.tell_failure(x, &e.to_string())?,
                }
            }
            if let Some(p) = history {
                if let Some(rec) = self.history_record() {
                    rec.append_to(p)?;
                }
            }
            if let Some(p) = checkpoint {
                self.save(p)?;
            }
            on_iteration(&self.state);
        }
        Ok(())
    }
}

impl BatchOptimizer for EboOptimizer {
    fn ask(&mut self, n: usize) -> Result<Vec<Vec<f64>>> {
        self.ask_with(n, &Local::new())
    }

    /// [`EboOptimizer::save`].
    fn checkpoint(&self, path: &Path) -> Result<bool> {
        self.save(path).map(|()| true)
    }

    /// [`EboOptimizer::resume`] with this optimiser's configuration and bounds.
    fn restore(&mut self, path: &Path) -> Result<bool> {
        *self = Self::resume(path, &self.state.config, &self.state.bounds)?;
        Ok(true)
    }

    /// Errors (and records nothing) on a point of the wrong size, a non-finite coordinate or a
    /// non-finite `y` (use [`BatchOptimizer::tell_failure`] for those); points outside the box
    /// are clamped into the unit cube for the model.
    fn tell(&mut self, x: &[f64], y: f64) -> Result<()> {
        self.check_x(x)?;
        if !y.is_finite() {
            return Err(EboError::NonFinite {
                what: "observation y (record it with tell_failure instead)",
                index: self.state.y.len(),
                value: y,
            });
        }
        let u: Vec<f64> = to_unit(&self.state.bounds, x)
            .into_iter()
            .map(|v| v.clamp(0.0, 1.0))
            .collect();
        self.state.x.push(u);
        self.state.y.push(y);
        self.mark_done(x);
        Ok(())
    }

    fn tell_failure(&mut self, x: &[f64], reason: &str) -> Result<()> {
        if x.len() != self.dim() {
            return Err(EboError::DimensionMismatch {
                what: "failed point",
                expected: self.dim(),
                got: x.len(),
            });
        }
        let iteration = self
            .state
            .pending
            .as_ref()
            .map(|p| p.iteration)
            .unwrap_or(0);
        tracing::warn!(
            iteration,
            reason,
            "evaluation failed; point kept as a failure"
        );
        self.state.failures.push(Failure {
            x: x.to_vec(),
            iteration,
            reason: reason.to_string(),
        });
        self.mark_done(x);
        Ok(())
    }

    fn n_obs(&self) -> usize {
        self.state.y.len()
    }

    fn best(&self) -> Option<(Vec<f64>, f64)> {
        let i =
            (0..self.state.y.len()).max_by(|&a, &b| self.state.y[a].total_cmp(&self.state.y[b]))?;
        Some((
            from_unit(&self.state.bounds, &self.state.x[i]),
            self.state.y[i],
        ))
    }
}
