//! The final batch (ch. 8 §3.7): greedy maximisation of `ξ(X) = log det K_X − Σ_b η(x_b)`
//! over the pooled candidates, with the additive Laplace kernel of the synchronised `(z, k)`
//! (unit variance, `K_X + σ²I` in the factor) and a lookahead window of `n_top`; or the [C]
//! heuristic (best `ceil(B/2)` by η plus random others).

use crate::laplace::AdditiveLaplace;
use rand::Rng;

/// One pooled candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The point (unit cube).
    pub x: Vec<f64>,
    /// Its acquisition value `η` (lower is better).
    pub eta: f64,
    /// Leaf index.
    pub leaf: usize,
    /// Index within the leaf.
    pub index: usize,
}

/// Sorts by `(η, leaf, index)` (§9 item 25: ties break reproducibly; NaN last).
pub fn sort_candidates(c: &mut [Candidate]) {
    c.sort_by(|a, b| {
        a.eta
            .total_cmp(&b.eta)
            .then(a.leaf.cmp(&b.leaf))
            .then(a.index.cmp(&b.index))
    });
}

/// Greedy log-det filter. `cands` must be sorted ([`sort_candidates`]). Returns the indices
/// chosen, in order of selection.
pub fn logdet_filter(
    cands: &[Candidate],
    batch: usize,
    kernel: &AdditiveLaplace,
    noise_var: f64,
    n_top: usize,
) -> Vec<usize> {
    let n = cands.len();
    if n <= batch {
        return (0..n).collect();
    }
    let mut chosen: Vec<usize> = vec![0];
    let mut taken = vec![false; n];
    taken[0] = true;
    // Rows of the lower Cholesky factor of K_chosen + σ²I.
    let mut l_rows: Vec<Vec<f64>> = vec![vec![(1.0 + noise_var).sqrt()]];
    let mut r_max = 0usize;
    while chosen.len() < batch {
        let end = (r_max + n_top).min(n - 1);
        let mut best: Option<(usize, f64, Vec<f64>, f64)> = None;
        for r in 0..=end {
            if taken[r] {
                continue;
            }
            let x = &cands[r].x;
            let kx: Vec<f64> = chosen
                .iter()
                .map(|&c| kernel.eval(x, &cands[c].x))
                .collect();
            // forward substitution L c = k_x
            let mut c = vec![0.0; kx.len()];
            for i in 0..kx.len() {
                let s: f64 = (0..i).map(|j| l_rows[i][j] * c[j]).sum();
                c[i] = (kx[i] - s) / l_rows[i][i];
            }
            let resid = 1.0 + noise_var - c.iter().map(|v| v * v).sum::<f64>();
            let gain = resid.max(1e-300).ln() - cands[r].eta;
            if best.as_ref().is_none_or(|b| gain > b.1) {
                best = Some((r, gain, c, resid));
            }
        }
        let Some((r, _, mut c, resid)) = best else {
            break;
        };
        c.push(resid.max(1e-300).sqrt());
        l_rows.push(c);
        taken[r] = true;
        chosen.push(r);
        r_max = r_max.max(r);
    }
    chosen
}

/// [C]'s heuristic filter: the best `ceil(B/2)` by η plus uniformly random others.
pub fn heuristic_filter(n: usize, batch: usize, rng: &mut impl Rng) -> Vec<usize> {
    if n <= batch {
        return (0..n).collect();
    }
    let top = batch.div_ceil(2);
    let mut rest: Vec<usize> = (top..n).collect();
    for i in 0..(batch - top) {
        let j = rng.random_range(i..rest.len());
        rest.swap(i, j);
    }
    (0..top).chain(rest.into_iter().take(batch - top)).collect()
}
