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
        let opts = LbfgsbOptions {
            max_evals: cfg.local_max_evals,
            ..LbfgsbOptions::default()
        };
        let mut f = |u: &[f64], grad: &mut [f64]| -> f64 {
            let h = 1e-6;
            let mut pts = vec![u.to_vec()];
            for j in 0..u.len() {
                let mut a = u.to_vec();
                let mut b = u.to_vec();
                a[j] = (u[j] + h).min(bounds[j].1);
                b[j] = (u[j] - h).max(bounds[j].0);
                pts.push(a);
                pts.push(b);
            }
            let v = gp.eta_block(&anchor, m, &rest, &pts, f_star);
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
        if let Ok(res) = minimize_bounded(&mut f, &us[best0], &bounds, &opts) {
            if res.f.is_finite() && res.f <= g[best0] {
                us.push(res.x);
                g.push(res.f);
            }
        }
        let mut idx: Vec<usize> = (0..us.len()).collect();
        idx.sort_by(|&a, &b| g[a].total_cmp(&g[b]).then(a.cmp(&b)));
        let mut kept: Vec<usize> = idx[..n_keep.min(idx.len())].to_vec();
        let mut others: Vec<usize> = idx[kept.len()..].to_vec();
        let need = n_bo - kept.len();
        for i in 0..need.min(others.len()) {
            let j = rng.random_range(i..others.len());
            others.swap(i, j);
        }
        kept.extend(others.into_iter().take(need));
        for (r, row) in rows.iter_mut().enumerate() {
            let u = &us[kept[r % kept.len()]];
            for (jj, &dim) in dims.iter().enumerate() {
                row[dim] = u[jj];
            }
        }
        for &dim in dims {
            anchor[dim] = rows[0][dim];
        }
    }
    Ok(rows)
}
