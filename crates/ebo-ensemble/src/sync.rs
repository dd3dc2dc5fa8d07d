//! Synchronising `(z, k)` across leaves (ch. 8 §3.8).
//!
//! `k_d ←` the mean of the voting leaves' `k_d`, rounded to the nearest integer and clamped to
//! `[k_min, k_max]`. `z ←` consensus clustering: `δ(d, d')` is the fraction of voting leaves in
//! which `d` and `d'` are in different groups; all pairs with `δ < 0.5` are merged (single
//! linkage), then every cluster larger than `dim_limit` is split into random chunks of at most
//! `dim_limit` dims. Leaves without data do not vote (§3.8; §9 item 10: not [C]'s SciPy rule).

use crate::error::{EboError, Result};
use rand::Rng;

/// Checks a grouping: `d` labels below `m`, no group larger than `dim_limit`.
pub fn check_grouping(z: &[usize], d: usize, m: usize, dim_limit: usize) -> Result<()> {
    if z.len() != d {
        return Err(EboError::DimensionMismatch {
            what: "grouping z (one label per dimension)",
            expected: d,
            got: z.len(),
        });
    }
    if let Some(j) = z.iter().position(|&l| l >= m) {
        return Err(EboError::InvalidArgument {
            what: "grouping z",
            reason: format!("z[{j}] = {} is not below the {m} labels", z[j]),
        });
    }
    let mut counts = vec![0usize; m];
    for &l in z {
        counts[l] += 1;
    }
    if let Some(l) = counts.iter().position(|&c| c > dim_limit) {
        return Err(EboError::InvalidArgument {
            what: "grouping z",
            reason: format!(
                "group {l} has {} dims, more than dim_limit = {dim_limit}",
                counts[l]
            ),
        });
    }
    Ok(())
}

fn find(p: &mut [usize], i: usize) -> usize {
    let mut r = i;
    while p[r] != r {
        r = p[r];
    }
    let mut i = i;
    while p[i] != r {
        let next = p[i];
        p[i] = r;
        i = next;
    }
    r
}

/// Consensus grouping of the votes `zs` (one label vector per voting leaf), relabelled
/// `0, 1, …` in order of first dimension. `None` if there are no votes.
pub fn sync_z(
    zs: &[&[usize]],
    d: usize,
    dim_limit: usize,
    rng: &mut impl Rng,
) -> Option<Vec<usize>> {
    if zs.is_empty() {
        return None;
    }
    let nv = zs.len() as f64;
    let mut parent: Vec<usize> = (0..d).collect();
    for a in 0..d {
        for b in (a + 1)..d {
            let apart = zs.iter().filter(|z| z[a] != z[b]).count() as f64;
            if apart / nv < 0.5 {
                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                if ra != rb {
                    parent[rb.max(ra)] = ra.min(rb);
                }
            }
        }
    }
    let mut clusters: Vec<Vec<usize>> = Vec::new();
    let mut root_of: Vec<Option<usize>> = vec![None; d];
    for dim in 0..d {
        let r = find(&mut parent, dim);
        match root_of[r] {
            Some(c) => clusters[c].push(dim),
            None => {
                root_of[r] = Some(clusters.len());
                clusters.push(vec![dim]);
            }
        }
    }
    let mut z = vec![0usize; d];
    let mut next = 0;
    for mut c in clusters {
        if c.len() > dim_limit {
            for i in (1..c.len()).rev() {
                c.swap(i, rng.random_range(0..=i));
            }
        }
        for chunk in c.chunks(dim_limit) {
            for &dim in chunk {
                z[dim] = next;
            }
            next += 1;
        }
    }
    // Relabel in order of first dimension.
    let mut map = vec![usize::MAX; next];
    let mut fresh = 0;
    for l in z.iter_mut() {
        if map[*l] == usize::MAX {
            map[*l] = fresh;
            fresh += 1;
        }
        *l = map[*l];
    }
    Some(z)
}

/// Mean of the voting leaves' `k`, rounded to nearest and clamped (`None` without votes).
pub fn sync_k(ks: &[&[u32]], d: usize, k_min: u32, k_max: u32) -> Option<Vec<u32>> {
    if ks.is_empty() {
        return None;
    }
    Some(
        (0..d)
            .map(|dim| {
                let mean = ks.iter().map(|k| f64::from(k[dim])).sum::<f64>() / ks.len() as f64;
                (mean.round() as u32).clamp(k_min, k_max)
            })
            .collect(),
    )
}
