//! The per-leaf acquisition and in-leaf batch (ch. 8 §3.5): `η(x) = (f* − μ(x))/σ(x)` with the
//! leaf's full additive GP (σ includes the noise), minimised by one pass of block-coordinate
//! search over the groups in random order. For each block: `opt_n` uniform points of the
//! block's sub-box, a bounded quasi-Newton run (gp-core's projected L-BFGS-B with central
//! finite-difference gradients; blocks have ≤ `dim_limit` dims) from the best of them, then the
//! batch's rows take the best `ceil(n_bo · top_frac)` block values and random others.

use crate::config::EboConfig;
use crate::error::Result;
use crate::laplace::LeafGp;
use gp_core::optim::{minimize_bounded, LbfgsbOptions};
use rand::Rng;

/// `n_bo` candidates in the box `[lo, hi]` from one block-coordinate pass on `gp` (§3.5).
pub fn block_coordinate_batch(
    gp: &LeafGp,
    lo: &[f64],
    hi: &[f64],
    n_bo: usize,
    f_star: f64,
    cfg: &EboConfig,
    rng: &mut impl Rng,
) -> Result<Vec<Vec<f64>>> {
    let d = lo.len();
    let opt_n = cfg.opt_n.max(2 * n_bo);
    let mut anchor: Vec<f64> = (0..d)
        .map(|j| lo[j] + rng.random::<f64>() * (hi[j] - lo[j]))
        .collect();
    let mut rows = vec![anchor.clone(); n_bo];
    let groups = gp.kernel().groups.clone();
    let mut order: Vec<usize> = (0..groups.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let n_keep = ((n_bo as f64 * cfg.top_frac).ceil() as usize).clamp(1, n_bo);
    for &m in &order {
        let dims = &groups[m];
        let bounds: Vec<(f64, f64)> = dims.iter().map(|&j| (lo[j], hi[j])).collect();
        let mut us: Vec<Vec<f64>> = (0..opt_n)
            .map(|_| {
                bounds
                    .iter()
                    .map(|&(a, b)| a + rng.random::<f64>() * (b - a))
                    .collect()
            })
            .collect();
        let rest = gp.block_rest(&anchor, m);
        let mut g = gp.eta_block(&anchor, m, &rest, &us, f_star);
        let best0 = (0..us.len())
            .min_by(|&a, &b| g[a].total_cmp(&g[b]))
            .expect("opt_n >= 1");
        refine_block_by_fd(
            &mut us,
            &mut g,
            best0,
            &bounds,
            cfg.local_max_evals,
            |pts| gp.eta_block(&anchor, m, &rest, pts, f_star),
        );
        select_block_rows(&us, &g, dims, n_keep, &mut rows, &mut anchor, rng);
    }
    Ok(rows)
}

/// Central-difference projected L-BFGS-B refinement of one block (§3.5, shared by the leaf
/// acquisition and BO-(Add-)SVI): starts gp-core's bounded quasi-Newton run at `us[best]`,
/// with `eval_many(points) → η values` evaluating a start point and its ± 1e-6 neighbours
/// (clipped to `bounds`) in one batch, at most `max_evals` evaluations; the result is
/// appended to `us` and `g` when it is finite and no worse than the start. `max_evals = 0`
/// skips the refinement.
pub(crate) fn refine_block_by_fd(
    us: &mut Vec<Vec<f64>>,
    g: &mut Vec<f64>,
    best: usize,
    bounds: &[(f64, f64)],
    max_evals: usize,
    mut eval_many: impl FnMut(&[Vec<f64>]) -> Vec<f64>,
) {
    if max_evals == 0 {
        return;
    }
    let opts = LbfgsbOptions {
        max_evals,
        ..LbfgsbOptions::default()
    };
    let mut f = |u: &[f64], grad: &mut [f64]| -> f64 {
        const H: f64 = 1e-6;
        let mut pts = vec![u.to_vec()];
        for (j, &(lo, hi)) in bounds.iter().enumerate() {
            let mut a = u.to_vec();
            let mut b = u.to_vec();
            a[j] = (u[j] + H).min(hi);
            b[j] = (u[j] - H).max(lo);
            pts.push(a);
            pts.push(b);
        }
        let v = eval_many(&pts);
        for j in 0..u.len() {
            let step = pts[1 + 2 * j][j] - pts[2 + 2 * j][j];
            grad[j] = if step > 0.0 {
                (v[1 + 2 * j] - v[2 + 2 * j]) / step
            } else {
                0.0
            };
        }
        v[0]
    };
    if let Ok(res) = minimize_bounded(&mut f, &us[best], bounds, &opts) {
        if res.f.is_finite() && res.f <= g[best] {
            us.push(res.x);
            g.push(res.f);
        }
    }
}

/// The batch rows' values of one block (§3.5): the `n_keep` lowest `g` (ties by index), then
/// random others until every row has one (cycling when there are fewer candidates than
/// rows); writes them into the block's dimensions `dims` of `rows` and moves the anchor to
/// the first row.
pub(crate) fn select_block_rows(
    us: &[Vec<f64>],
    g: &[f64],
    dims: &[usize],
    n_keep: usize,
    rows: &mut [Vec<f64>],
    anchor: &mut [f64],
    rng: &mut impl Rng,
) {
    let n_rows = rows.len();
    let mut idx: Vec<usize> = (0..us.len()).collect();
    idx.sort_by(|&a, &b| g[a].total_cmp(&g[b]).then(a.cmp(&b)));
    let mut kept: Vec<usize> = idx[..n_keep.min(idx.len())].to_vec();
    let mut others: Vec<usize> = idx[kept.len()..].to_vec();
    let need = n_rows.saturating_sub(kept.len());
    for i in 0..need.min(others.len()) {
        let j = rng.random_range(i..others.len());
        others.swap(i, j);
    }
    kept.extend(others.into_iter().take(need));
    for (r, row) in rows.iter_mut().enumerate() {
        let u = &us[kept[r % kept.len()]];
        for (&dim, &v) in dims.iter().zip(u) {
            row[dim] = v;
        }
    }
    for &dim in dims {
        anchor[dim] = rows[0][dim];
    }
}
