//! Candidate quotas per leaf (ch. 8 §3.6): score `s_j = vol(v_j) + (max_{D_j} y − min_all y)`
//! (no y-term for an empty leaf), quota `q_j = max(n_bo, floor(2B s_j / Σ s))` [C].

use crate::mondrian::Leaf;

/// The quota of every leaf for a batch of `batch` with at least `n_bo` per leaf.
pub fn budget_allocation(leaves: &[Leaf], ys: &[f64], batch: usize, n_bo: usize) -> Vec<usize> {
    let y_min = ys.iter().copied().fold(f64::INFINITY, f64::min);
    let scores: Vec<f64> = leaves
        .iter()
        .map(|v| {
            let yt = v
                .points
                .iter()
                .map(|&i| ys[i])
                .fold(f64::NEG_INFINITY, f64::max);
            v.volume() + if v.points.is_empty() { 0.0 } else { yt - y_min }
        })
        .collect();
    let total: f64 = scores.iter().sum();
    scores
        .iter()
        .map(|&s| {
            let q = if total > 0.0 {
                (2.0 * batch as f64 * s / total).floor() as usize
            } else {
                0
            };
            q.max(n_bo)
        })
        .collect()
}
