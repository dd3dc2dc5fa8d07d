//! Joint Gibbs sampling of the grouping `z` and the cut rates `k` on one leaf's data
//! (ch. 8 §3.3–3.4).
//!
//! One sweep visits the dimensions in a random order; for dimension `d` it resamples
//! - `z_d` among the current group, every other non-empty group with fewer than `dim_limit`
//!   other dims, and one empty label if `K_g^{¬d} < M`, with log-weight
//!   `loglik + ln(n_{m,¬d} + α)` (`+ ln(M − K_g^{¬d})` for the empty label under the collapsed
//!   prior, §9 item 8);
//! - `k_d` among `{k_d − W, …, k_d + W} ∩ [k_min, k_max]` with log-weight
//!   `loglik + log NB(k_d; β0, β1)` (the collapsed Gamma–Poisson prior with one `k_d` shared
//!   by all layers, §3.3 and §9 items 5–7),
//!
//! each by the Gumbel-max trick. `loglik` is the exact GP evidence (§1.1) of the additive
//! Laplace kernel ([`crate::laplace`]) or, for the tile back-ends, of the TileGP kernel
//! ([`crate::tile`], through the generic sampler [`leaf_gibbs_with`]).
//!
//! Caches (§3.4 "Speed"): in L1 mode `E_d = exp(−k_d |Δ_d|)` per dimension, so a group Gram is
//! an elementwise product of its `E_d` and a candidate costs O(n² |A_m|) plus one Cholesky.
//! Changing `k_d` over the window walks `E_d(c+1) = E_d(c) ⊙ exp(−|Δ_d|)`. L2 mode keeps
//! `Δ_d²` and recomputes a group Gram from them. Every likelihood a chain computes is kept
//! under its configuration (`z` relabelled by first appearance, `k`), and a candidate the chain
//! has scored before reuses it instead of a Cholesky: the conditionals, hence the chain's
//! target, are unchanged (the reused value is the same evidence, up to the rounding of another
//! summation order). On large leaves, whose posterior is peaked, the chain often sits still and
//! its next sweep's candidates repeat.
//!
//! Parallel candidates (§3.11): on a leaf of at least [`PAR_CANDIDATES_MIN_N`] points, in L1
//! mode and on a rayon pool of several threads, the candidates of one step that need a
//! Cholesky are factored in parallel (one job each, nested inside the leaf's job); otherwise
//! one at a time. Either way each candidate is written into a slot by the same arithmetic and
//! the Gumbel-max is taken in candidate order, so the chain is bit-identical for every thread
//! count. The sampler counts its factorisations ([`LeafFit::chol_flops`]).
//!
//! Modules: `state` (the chain state, caches, memo and the candidate scoring queue), `steps`
//! (the z and k steps), `fill` (the candidate slots and the arithmetic that fills them),
//! `generic` (the same chain over any source of group Grams, for the tile back-ends).

// `generic` and the tests take these names through `use super::*` too (`GroupNorm`, `Mat`,
// `PackedCholesky`, `add_lower`, `State`, ...).
use crate::config::{CutCounts, EboConfig, GroupNorm, LeafKernel, NewGroupPrior};
use crate::error::{EboError, Result};
use crate::laplace::{model_units, AdditiveLaplace, LeafGp, ModelUnits, PackedCholesky};
use faer::Mat;
use fill::add_lower;
use rand::Rng;
use rand_distr::{Distribution, Gamma, Poisson};
use state::State;

mod fill;
mod state;
mod steps;

/// `log NB(k; β0, β1) = ln Γ(k+β0) − ln Γ(β0) − ln k! + k ln(β1/(1+β1)) − β0 ln(1+β1)`: the
/// collapsed prior of one cut rate (ch. 8 §3.3, shape `β0`, scale `β1`, §9 items 4 and 6).
pub fn log_cut_prior(k: u32, shape: f64, scale: f64) -> f64 {
    let kf = f64::from(k);
    libm::lgamma(kf + shape) - libm::lgamma(shape) - libm::lgamma(kf + 1.0)
        + kf * (scale / (1.0 + scale)).ln()
        - shape * (1.0 + scale).ln()
}

/// A standard Gumbel draw `−ln(−ln U)`, `U ∈ (0, 1)`.
pub(crate) fn gumbel(rng: &mut impl Rng) -> f64 {
    let u: f64 = loop {
        let u: f64 = rng.random();
        if u > 0.0 && u < 1.0 {
            break u;
        }
    };
    -(-u.ln()).ln()
}

/// A prior draw of `(z, k)` (ch. 8 §3.3–3.4): `θ ~ Dir(α)` over `M` labels, `z_d ~ Cat(θ)`
/// resampled up to 100 times while its group is full (then the first label with room), and
/// `λ_d ~ Gamma(β0, scale β1)`, `k_d ~ Poisson(λ_d)` clamped to `[k_min, k_max]`.
pub fn prior_draw(d: usize, cfg: &EboConfig, rng: &mut impl Rng) -> (Vec<usize>, Vec<u32>) {
    let m = cfg.labels(d);
    let gam = Gamma::new(cfg.alpha, 1.0).expect("alpha validated");
    let mut theta: Vec<f64> = (0..m).map(|_| gam.sample(rng).max(1e-300)).collect();
    let s: f64 = theta.iter().sum();
    theta.iter_mut().for_each(|t| *t /= s);
    let mut counts = vec![0usize; m];
    let mut z = vec![0usize; d];
    for zd in z.iter_mut() {
        let mut label = None;
        for _ in 0..100 {
            let u: f64 = rng.random();
            let mut acc = 0.0;
            let mut l = m - 1;
            for (i, &t) in theta.iter().enumerate() {
                acc += t;
                if u < acc {
                    l = i;
                    break;
                }
            }
            if counts[l] < cfg.dim_limit {
                label = Some(l);
                break;
            }
        }
        let l = label.unwrap_or_else(|| {
            (0..m)
                .find(|&l| counts[l] < cfg.dim_limit)
                .expect("M * dim_limit >= d validated")
        });
        counts[l] += 1;
        *zd = l;
    }
    let lam = Gamma::new(cfg.cut_prior_shape, cfg.cut_prior_scale).expect("validated");
    let k = (0..d)
        .map(|_| {
            let l: f64 = lam.sample(rng).max(1e-12);
            let draw: f64 = Poisson::new(l).map(|p| p.sample(rng)).unwrap_or(l);
            (draw.round() as u32).clamp(cfg.k_min, cfg.k_max)
        })
        .collect();
    (z, k)
}

/// Leaf size from which the candidates of one step are scored in parallel (ch. 8 §3.11:
/// one Cholesky of an `n × n` Gram per candidate, which dominates a step from a few hundred
/// points on; below, a step is too short to share).
pub const PAR_CANDIDATES_MIN_N: usize = 256;

/// `n³/3`: the flops of one Cholesky factorisation of an `n × n` matrix.
pub fn chol_flops(n: usize) -> f64 {
    let n = n as f64;
    n * n * n / 3.0
}

/// What [`leaf_gibbs`] returns: the chain's final `(z, k)` (§9 item 24) and the GP fitted
/// with it.
#[derive(Debug, Clone)]
pub struct LeafFit {
    /// Final grouping.
    pub z: Vec<usize>,
    /// Final cut rates (with per-layer counts: their [`layer_count_summary`]).
    pub k: Vec<u32>,
    /// Final per-layer cut counts `k_{di}` (index `dim · L + layer`) of a tile back-end under
    /// [`CutCounts::PerLayer`]; `None` otherwise.
    pub k_layers: Option<Vec<u32>>,
    /// The leaf GP at `(z, k)`.
    pub gp: LeafGp,
    /// `Σ n³/3` over the Cholesky factorisations the chain and the final fit did (memo hits
    /// excluded; ch. 8 §3.4 "Speed"); 0 for the tile back-ends (not counted).
    pub chol_flops: f64,
}

/// Runs `cfg.gibbs_sweeps` sweeps of the joint `(z, k)` sampler (ch. 8 §3.4) on the leaf data
/// `x` (row-major `n × d`, unit cube) and `y`, from `(z0, k0)`, and fits the final GP, under
/// the back-end `cfg.leaf_kernel`: the cached exact Laplace sampler, or for the tile back-ends
/// the grids are drawn from `rng` first ([`crate::tile::TileGrids::draw`]) and the same chain
/// runs on their Grams ([`leaf_gibbs_with`]).
pub fn leaf_gibbs(
    x: &[f64],
    d: usize,
    y: &[f64],
    z0: &[usize],
    k0: &[u32],
    cfg: &EboConfig,
    rng: &mut impl Rng,
) -> Result<LeafFit> {
    if x.len() != y.len() * d {
        return Err(EboError::DimensionMismatch {
            what: "leaf inputs (n × d)",
            expected: y.len() * d,
            got: x.len(),
        });
    }
    match cfg.leaf_kernel {
        LeafKernel::ExactLaplace if cfg.cut_counts == CutCounts::PerLayer => {
            Err(EboError::InvalidArgument {
                what: "EboConfig::cut_counts",
                reason: "per-layer cut counts need a tile back-end (ExactLaplace has no layers)"
                    .into(),
            })
        }
        LeafKernel::ExactLaplace => {
            leaf_gibbs_laplace(x, d, y, z0, k0, cfg, rng, PAR_CANDIDATES_MIN_N)
        }
        LeafKernel::TileCoding | LeafKernel::MondrianGrid => {
            crate::tile::tile_leaf_gibbs(x, d, y, z0, k0, cfg, rng)
        }
    }
}

/// [`leaf_gibbs`] of the exact Laplace back-end (Gram caches of §3.4 "Speed"), scoring the
/// candidates of a step in parallel from `par_min_n` points on ([`PAR_CANDIDATES_MIN_N`];
/// the tests force either path).
#[allow(clippy::too_many_arguments)]
fn leaf_gibbs_laplace(
    x: &[f64],
    d: usize,
    y: &[f64],
    z0: &[usize],
    k0: &[u32],
    cfg: &EboConfig,
    rng: &mut impl Rng,
    par_min_n: usize,
) -> Result<LeafFit> {
    let n = y.len();
    let ModelUnits {
        ys,
        noise_var: noise,
        shift: y_shift,
        scale: y_scale,
    } = model_units(y, cfg.standardize_y, cfg.noise_sd * cfg.noise_sd);
    let mut st = State::new(x, d, ys, noise, z0, k0, cfg);
    st.par_min_n = par_min_n;
    let mut order: Vec<usize> = (0..d).collect();
    for _ in 0..cfg.gibbs_sweeps {
        for i in (1..d).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        for &dim in &order {
            st.step_z(dim, cfg, rng)?;
            st.step_k(dim, cfg, rng)?;
        }
    }
    // Final GP from the cached Grams.
    let sum = st.sum_except(None);
    let kg = st.n_groups();
    let ll = st.loglik(&sum, kg);
    if !ll.is_finite() {
        return Err(EboError::Numerical {
            what: "leaf GP",
            reason: format!("final Gram of {n} points is not positive definite"),
        });
    }
    let kernel = AdditiveLaplace::new(&st.z, &st.k, cfg.group_norm);
    let gp = LeafGp::from_chol(
        x.to_vec(),
        d,
        &st.ys,
        kernel,
        noise,
        st.slots[0].factor(),
        y_shift,
        y_scale,
    )?;
    Ok(LeafFit {
        z: st.z,
        k: st.k,
        k_layers: None,
        gp,
        chol_flops: st.n_chol as f64 * chol_flops(n),
    })
}

/// The log-likelihood the sampler uses for `(z, k)` on `(x, y)`, computed directly from the
/// kernel (for tests of the caches).
pub fn leaf_loglik(
    x: &[f64],
    d: usize,
    y: &[f64],
    z: &[usize],
    k: &[u32],
    cfg: &EboConfig,
) -> Result<f64> {
    let kernel = AdditiveLaplace::new(z, k, cfg.group_norm);
    let gp = LeafGp::fit(
        x.to_vec(),
        d,
        y,
        kernel,
        cfg.noise_sd * cfg.noise_sd,
        cfg.standardize_y,
    )?;
    Ok(gp.loglik())
}

#[allow(clippy::needless_range_loop)]
/// The exact conditional of `z_dim` as the sampler scores it (labels and normalised
/// probabilities), from `(z, k)`; for tests against brute-force enumeration.
pub fn z_conditional(
    x: &[f64],
    d: usize,
    y: &[f64],
    z: &[usize],
    k: &[u32],
    dim: usize,
    cfg: &EboConfig,
) -> Result<Vec<(usize, f64)>> {
    // Score by stepping with many Gumbel draws would be noisy; recompute the weights directly.
    let m_labels = cfg.labels(d);
    let mut counts = vec![0usize; m_labels];
    for (dd, &l) in z.iter().enumerate() {
        if dd != dim {
            counts[l] += 1;
        }
    }
    let kg_minus = counts.iter().filter(|&&c| c > 0).count();
    let mut out = Vec::new();
    for l in 0..m_labels {
        if counts[l] == 0 || counts[l] >= cfg.dim_limit {
            continue;
        }
        let mut zz = z.to_vec();
        zz[dim] = l;
        let ll = leaf_loglik(x, d, y, &zz, k, cfg)?;
        out.push((l, ll + (counts[l] as f64 + cfg.alpha).ln()));
    }
    if kg_minus < m_labels {
        let empty = (0..m_labels)
            .find(|&l| counts[l] == 0)
            .expect("empty label");
        let mut zz = z.to_vec();
        zz[dim] = empty;
        let ll = leaf_loglik(x, d, y, &zz, k, cfg)?;
        let prior = match cfg.new_group_prior {
            NewGroupPrior::Collapsed => cfg.alpha.ln() + ((m_labels - kg_minus) as f64).ln(),
            NewGroupPrior::Single => cfg.alpha.ln(),
        };
        out.push((empty, ll + prior));
    }
    let mx = out.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let tot: f64 = out.iter().map(|p| (p.1 - mx).exp()).sum();
    Ok(out
        .into_iter()
        .map(|(l, w)| (l, (w - mx).exp() / tot))
        .collect())
}

#[allow(clippy::too_many_arguments)]
/// Public entry to one `z` step from a given state, returning the new label (for the
/// conditional test).
pub fn sample_z_step(
    x: &[f64],
    d: usize,
    y: &[f64],
    z: &[usize],
    k: &[u32],
    dim: usize,
    cfg: &EboConfig,
    rng: &mut impl Rng,
) -> Result<usize> {
    let cfg1 = EboConfig {
        gibbs_sweeps: 0,
        ..cfg.clone()
    };
    let mut st = State::new(x, d, y.to_vec(), cfg1.noise_sd * cfg1.noise_sd, z, k, &cfg1);
    st.step_z(dim, &cfg1, rng)?;
    Ok(st.z[dim])
}

#[cfg(test)]
mod tests;

mod generic;
pub use generic::{
    layer_count_summary, leaf_gibbs_with, log_cut_prior_layers, GenericFit, GroupGrams,
    LaplaceGrams,
};

/// The candidates of one `z_dim` step (§3.4): group sizes without `dim`, the number of
/// non-empty groups without it (`K_g^{¬d}`), the non-empty groups that can take one more
/// dimension under `dim_limit`, and one empty label when there is one (`K_g^{¬d} < M`).
struct ZCandidates {
    counts: Vec<usize>,
    kg_minus: usize,
    labels: Vec<usize>,
    empty: Option<usize>,
}

fn z_candidates(z: &[usize], dim: usize, m_labels: usize, dim_limit: usize) -> ZCandidates {
    let mut counts = vec![0usize; m_labels];
    for (dd, &l) in z.iter().enumerate() {
        if dd != dim {
            counts[l] += 1;
        }
    }
    let kg_minus = counts.iter().filter(|&&c| c > 0).count();
    let labels: Vec<usize> = (0..m_labels)
        .filter(|&l| counts[l] > 0 && counts[l] < dim_limit)
        .collect();
    let empty = (kg_minus < m_labels).then(|| {
        (0..m_labels)
            .find(|&l| counts[l] == 0)
            .expect("some label is empty")
    });
    ZCandidates {
        counts,
        kg_minus,
        labels,
        empty,
    }
}
