//! Shared checks of the optimisers' checkpoints (issue #5: "a run killed at iteration t
//! restarts at t with all observations kept"; "a checkpoint from another configuration: a
//! clear error"), used by the CEM / TuRBO / SKL / BO-SVI test files.
//!
//! The reference is the uninterrupted run itself: a run checkpointed and restored into a
//! freshly constructed optimiser must ask bit for bit the same batches and end in the same
//! state (compared as the checkpoint text both runs write at the end).

#![allow(dead_code)] // each test file uses part of it

use ebo_ensemble::{BatchOptimizer, EboError};
use std::path::{Path, PathBuf};

/// A fresh scratch folder for one test.
pub fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sp-ckpt-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Asserts that two point lists are equal bit for bit, naming the first point that differs.
fn same_points(got: &[Vec<f64>], want: &[Vec<f64>], what: &str) {
    let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<u64>>();
    if let Some(i) = (0..got.len().min(want.len())).find(|&i| bits(&got[i]) != bits(&want[i])) {
        panic!(
            "{what}: point {i} is {:?}, uninterrupted {:?}",
            got[i], want[i]
        );
    }
    assert_eq!(got.len(), want.len(), "{what}: number of points");
}

fn best_bits(opt: &dyn BatchOptimizer) -> Option<(Vec<u64>, u64)> {
    opt.best()
        .map(|(x, y)| (x.iter().map(|v| v.to_bits()).collect(), y.to_bits()))
}

/// Tells `x` (a failure where `f` is not finite).
fn tell(opt: &mut dyn BatchOptimizer, f: &dyn Fn(&[f64]) -> f64, x: &[f64]) {
    let y = f(x);
    if y.is_finite() {
        opt.tell(x, y).unwrap();
    } else {
        opt.tell_failure(x, "objective not finite").unwrap();
    }
}

/// One iteration: asks `b` points and tells them all.
fn step(opt: &mut dyn BatchOptimizer, f: &dyn Fn(&[f64]) -> f64, b: usize) -> Vec<Vec<f64>> {
    let batch = opt.ask(b).unwrap();
    for x in &batch {
        tell(opt, f, x);
    }
    batch
}

/// Checkpoints `opt` to `path` (the format exists, no temporary file is left) and returns
/// the text.
fn save(opt: &dyn BatchOptimizer, path: &Path) -> String {
    assert!(opt.checkpoint(path).unwrap(), "this optimiser has a format");
    assert!(!path.with_extension("tmp").exists(), "temporary file left");
    std::fs::read_to_string(path).unwrap()
}

/// How a checkpoint taken in the middle of a batch is continued.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum MidBatch {
    /// Asking again returns the outstanding points (CEM, TuRBO, BO-SVI).
    AskAgain,
    /// The optimiser keeps no outstanding batch: the caller tells the points it holds (SKL).
    CallerTells,
}

/// Runs `k + m` iterations of batch `b` uninterrupted, then (i) `k` iterations, a checkpoint,
/// a restore into a fresh `make()` and `m` more, and (ii) `k` iterations, a batch asked and
/// `told` of its points told, a checkpoint, a restore into a fresh `make()`, the rest of the
/// batch (see [`MidBatch`]) and `m − 1` more. Both must ask exactly the uninterrupted run's
/// batches, hold its observations and best point, and write its final checkpoint text.
#[allow(clippy::too_many_arguments)]
pub fn resume_is_exact<O: BatchOptimizer>(
    make: &dyn Fn() -> O,
    f: &dyn Fn(&[f64]) -> f64,
    k: usize,
    m: usize,
    b: usize,
    told: usize,
    mid: MidBatch,
    dir: &Path,
) {
    assert!(k >= 1 && m >= 1 && told < b);
    let mut a = make();
    let reference: Vec<Vec<f64>> = (0..k + m).flat_map(|_| step(&mut a, f, b)).collect();
    let final_text = save(&a, &dir.join("a.json"));

    // (i) Killed after iteration k.
    let ckpt = dir.join("k.json");
    let mut r = make();
    let mut asked: Vec<Vec<f64>> = (0..k).flat_map(|_| step(&mut r, f, b)).collect();
    save(&r, &ckpt);
    let n_obs = r.n_obs();
    drop(r);
    let mut r = make();
    assert_eq!(r.n_obs(), 0);
    assert!(r.restore(&ckpt).unwrap());
    assert_eq!(r.n_obs(), n_obs, "every observation kept");
    asked.extend((0..m).flat_map(|_| step(&mut r, f, b)));
    same_points(&asked, &reference, "batches after a resume");
    assert_eq!(best_bits(&r), best_bits(&a));
    assert_eq!(r.n_obs(), a.n_obs());
    assert_eq!(save(&r, &dir.join("r.json")), final_text, "final state");

    // (ii) Killed in the middle of batch k + 1.
    let ckpt = dir.join("mid.json");
    let mut r = make();
    let mut asked: Vec<Vec<f64>> = (0..k).flat_map(|_| step(&mut r, f, b)).collect();
    let batch = r.ask(b).unwrap();
    for x in &batch[..told] {
        tell(&mut r, f, x);
    }
    save(&r, &ckpt);
    drop(r);
    let mut r = make();
    assert!(r.restore(&ckpt).unwrap());
    let rest = match mid {
        MidBatch::AskAgain => {
            let rest = r.ask(b).unwrap();
            same_points(&rest, &batch[told..], "the outstanding points");
            rest
        }
        MidBatch::CallerTells => batch[told..].to_vec(),
    };
    for x in &rest {
        tell(&mut r, f, x);
    }
    asked.extend(batch);
    asked.extend((1..m).flat_map(|_| step(&mut r, f, b)));
    same_points(&asked, &reference, "batches after a mid-batch resume");
    assert_eq!(best_bits(&r), best_bits(&a));
    assert_eq!(
        save(&r, &dir.join("r2.json")),
        final_text,
        "final state (mid-batch)"
    );
}

/// Runs `k` iterations of `make()`, checkpoints, and checks that `other()` refuses the
/// checkpoint with [`EboError::CheckpointMismatch`] naming `field`, and stays unchanged.
pub fn refuses<O: BatchOptimizer, P: BatchOptimizer>(
    make: &dyn Fn() -> O,
    other: &dyn Fn() -> P,
    f: &dyn Fn(&[f64]) -> f64,
    k: usize,
    b: usize,
    field: &str,
    dir: &Path,
) {
    let ckpt = dir.join(format!("refuse-{field}.json"));
    let mut a = make();
    for _ in 0..k {
        step(&mut a, f, b);
    }
    save(&a, &ckpt);
    let mut o = other();
    let err = o.restore(&ckpt).unwrap_err();
    assert!(
        matches!(&err, EboError::CheckpointMismatch { field: got, .. } if got == field),
        "expected a mismatch naming {field}: {err}"
    );
    assert!(err.to_string().contains(field), "{err}");
    assert_eq!(
        o.n_obs(),
        0,
        "a refused checkpoint leaves the optimiser unchanged"
    );
}
