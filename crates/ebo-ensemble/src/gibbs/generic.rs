//! The generic leaf sampler (ch. 8 §3.4 over any source of group Grams): the same chain as
//! the cached exact-Laplace sampler of the parent module, used by the tile back-ends
//! ([`crate::tile`]) and, on directly computed Laplace Grams, to test that equivalence.

use super::*;

/// A source of group Grams for the generic leaf sampler ([`leaf_gibbs_with`]): the
/// unit-variance component Gram `G_m` of a group (before the `1/K_g` normalisation of §9 item
/// 9), for any grouping and cut counts. The tile back-ends implement it from cell-id buckets
/// ([`crate::tile`]); [`LaplaceGrams`] is the exact Laplace kernel computed directly (used to
/// check that the generic sampler is the same chain as [`leaf_gibbs`]).
pub trait GroupGrams {
    /// Writes `G` of the group `dims` (ascending) under cut counts `k` (one per dimension;
    /// it may differ from the current counts in the dimension being resampled) into the lower
    /// triangle of the `n × n` matrix `out`.
    fn gram(&mut self, dims: &[usize], k: &[u32], out: &mut Mat<f64>);
    /// Tells the source that `k_dim` is now `k` (caches may be refreshed).
    fn set_k(&mut self, dim: usize, k: u32);
}

/// The additive Laplace component Grams computed directly from the inputs (no caches); for
/// tests of the generic sampler against [`leaf_gibbs`].
pub struct LaplaceGrams<'a> {
    /// Inputs, row-major `n × d`.
    pub x: &'a [f64],
    /// Number of rows.
    pub n: usize,
    /// Number of dims.
    pub d: usize,
    /// Norm inside a group.
    pub norm: GroupNorm,
}

impl GroupGrams for LaplaceGrams<'_> {
    fn gram(&mut self, dims: &[usize], k: &[u32], out: &mut Mat<f64>) {
        let kern = AdditiveLaplace {
            groups: vec![dims.to_vec()],
            rates: k.iter().map(|&v| f64::from(v)).collect(),
            norm: self.norm,
        };
        let d = self.d;
        for c in 0..self.n {
            for r in c..self.n {
                out[(r, c)] =
                    kern.component(0, &self.x[r * d..(r + 1) * d], &self.x[c * d..(c + 1) * d]);
            }
        }
    }

    fn set_k(&mut self, _dim: usize, _k: u32) {}
}

/// What [`leaf_gibbs_with`] returns: the final state, its log-likelihood, and the factored
/// `Σ_m G_m / K_g + σ² I` (model units).
pub struct GenericFit {
    /// Final grouping.
    pub z: Vec<usize>,
    /// Final cut counts.
    pub k: Vec<u32>,
    /// `log p(y | z, k)` (model units).
    pub loglik: f64,
    /// Lower Cholesky factor of the final covariance.
    pub chol: Mat<f64>,
}

/// State of the generic sampler.
struct Generic<'s, G: GroupGrams> {
    src: &'s mut G,
    n: usize,
    d: usize,
    ys: &'s [f64],
    noise: f64,
    z: Vec<usize>,
    k: Vec<u32>,
    grams: Vec<Option<Mat<f64>>>,
    /// Candidate covariance, then its factor (packed column-major `n × n`).
    work: Vec<f64>,
    rhs: Vec<f64>,
    chol: PackedCholesky,
    cur_ll: Option<f64>,
}

impl<G: GroupGrams> Generic<'_, G> {
    fn dims_of(&self, label: usize, without: Option<usize>) -> Vec<usize> {
        (0..self.d)
            .filter(|&dd| self.z[dd] == label && Some(dd) != without)
            .collect()
    }

    fn gram_of(&mut self, dims: &[usize], k: &[u32]) -> Mat<f64> {
        let mut g = Mat::<f64>::zeros(self.n, self.n);
        self.src.gram(dims, k, &mut g);
        g
    }

    /// `log p(y)` of `(base − minus + plus)/kg + σ² I` (−∞ if not positive definite).
    fn loglik(
        &mut self,
        base: &Mat<f64>,
        minus: Option<&Mat<f64>>,
        plus: &Mat<f64>,
        kg: usize,
    ) -> f64 {
        let n = self.n;
        let inv = 1.0 / kg as f64;
        let ld = self.chol.ld();
        for c in 0..n {
            for r in c..n {
                let m = minus.map_or(0.0, |m| m[(r, c)]);
                self.work[c * ld + r] = (base[(r, c)] - m + plus[(r, c)]) * inv;
            }
            self.work[c * ld + c] += self.noise;
        }
        if !self.chol.factor(&mut self.work) {
            return f64::NEG_INFINITY;
        }
        self.chol.loglik(&self.work, self.ys, &mut self.rhs)
    }

    fn sum_except(&self, skip: Option<usize>) -> Mat<f64> {
        let mut s = Mat::<f64>::zeros(self.n, self.n);
        for (l, g) in self.grams.iter().enumerate() {
            if Some(l) != skip {
                if let Some(g) = g {
                    add_lower(&mut s, g);
                }
            }
        }
        s
    }

    /// One `z_dim` step: the candidates, priors and Gumbel draws of [`State::step_z`].
    fn step_z(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let m_labels = self.grams.len();
        let a = self.z[dim];
        let rest_a = self.dims_of(a, Some(dim));
        let k = self.k.clone();
        let gram_a_minus = (!rest_a.is_empty()).then(|| self.gram_of(&rest_a, &k));
        let mut base = self.sum_except(Some(a));
        if let Some(g) = &gram_a_minus {
            add_lower(&mut base, g);
        }
        let ZCandidates {
            counts,
            kg_minus,
            labels,
            empty,
        } = z_candidates(&self.z, dim, m_labels, cfg.dim_limit);
        let noise: Vec<f64> = (0..labels.len() + usize::from(empty.is_some()))
            .map(|_| gumbel(rng))
            .collect();
        let mut best: Option<(usize, f64, f64, Mat<f64>)> = None;
        for (i, &l) in labels.iter().enumerate() {
            let mut dims = self.dims_of(l, Some(dim));
            dims.push(dim);
            dims.sort_unstable();
            let cand = self.gram_of(&dims, &k);
            let ll = match self.cur_ll {
                Some(cur) if l == a => cur,
                _ => {
                    let old = if l == a {
                        gram_a_minus.clone()
                    } else {
                        self.grams[l].clone()
                    };
                    self.loglik(&base, old.as_ref(), &cand, kg_minus)
                }
            };
            let w = ll + (counts[l] as f64 + cfg.alpha).ln();
            if w.is_finite() {
                let s = w + noise[i];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((l, s, ll, cand));
                }
            }
        }
        if let Some(empty) = empty {
            let cand = self.gram_of(&[dim], &k);
            let ll = match self.cur_ll {
                Some(cur) if counts[a] == 0 => cur,
                _ => self.loglik(&base, None, &cand, kg_minus + 1),
            };
            let prior = match cfg.new_group_prior {
                NewGroupPrior::Collapsed => cfg.alpha.ln() + ((m_labels - kg_minus) as f64).ln(),
                NewGroupPrior::Single => cfg.alpha.ln(),
            };
            let w = ll + prior;
            if w.is_finite() {
                let s = w + noise[labels.len()];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((empty, s, ll, cand));
                }
            }
        }
        let Some((l, _, ll, gram)) = best else {
            return Err(EboError::Numerical {
                what: "leaf Gibbs step z",
                reason: format!("no candidate label of dimension {dim} has a finite likelihood"),
            });
        };
        self.cur_ll = Some(ll);
        self.grams[a] = gram_a_minus;
        self.z[dim] = l;
        self.grams[l] = Some(gram);
        Ok(())
    }

    /// One `k_dim` step: the window, prior and Gumbel draws of [`State::step_k`].
    fn step_k(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let g = self.z[dim];
        let dims = self.dims_of(g, None);
        let base = self.sum_except(Some(g));
        let kg = self.grams.iter().filter(|m| m.is_some()).count();
        let kd = self.k[dim];
        let lo = kd.saturating_sub(cfg.k_window).max(cfg.k_min);
        let hi = kd.saturating_add(cfg.k_window).min(cfg.k_max);
        let noise: Vec<f64> = (lo..=hi).map(|_| gumbel(rng)).collect();
        let mut best: Option<(u32, f64, f64, Option<Mat<f64>>)> = None;
        let mut kk = self.k.clone();
        for (i, c) in (lo..=hi).enumerate() {
            let (ll, gram) = match self.cur_ll {
                Some(cur) if c == kd => (cur, None),
                _ => {
                    kk[dim] = c;
                    let cand = self.gram_of(&dims, &kk);
                    (self.loglik(&base, None, &cand, kg), Some(cand))
                }
            };
            let w = ll + log_cut_prior(c, cfg.cut_prior_shape, cfg.cut_prior_scale);
            if w.is_finite() {
                let s = w + noise[i];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((c, s, ll, gram));
                }
            }
        }
        let (c, _, ll, gram) = best.ok_or_else(|| EboError::Numerical {
            what: "leaf Gibbs step k",
            reason: format!("no cut rate of dimension {dim} has a finite likelihood"),
        })?;
        self.k[dim] = c;
        self.src.set_k(dim, c);
        if let Some(gram) = gram {
            self.grams[g] = Some(gram);
        }
        self.cur_ll = Some(ll);
        Ok(())
    }
}

/// The joint `(z, k)` Gibbs sampler of ch. 8 §3.4 over any [`GroupGrams`] source: the same
/// sweep order, candidate sets, priors (`ln(n_{m,¬d} + α)`, the new-group weight of §9 item 8,
/// `log NB(k_d)`) and Gumbel-max draws, in the same RNG order, as [`leaf_gibbs`], with the
/// likelihood `log N(ys | 0, Σ_m G_m / K_g + noise·I)`. `ys` are model-unit observations and
/// `noise` the model-unit noise variance; `n_labels` is `M`.
#[allow(clippy::too_many_arguments)]
pub fn leaf_gibbs_with<G: GroupGrams>(
    src: &mut G,
    n: usize,
    d: usize,
    ys: &[f64],
    noise: f64,
    z0: &[usize],
    k0: &[u32],
    cfg: &EboConfig,
    rng: &mut impl Rng,
) -> Result<GenericFit> {
    let m_labels = cfg.labels(d);
    if ys.len() != n || z0.len() != d || k0.len() != d {
        return Err(EboError::DimensionMismatch {
            what: "leaf_gibbs_with (y: n, z0 and k0: d)",
            expected: n + 2 * d,
            got: ys.len() + z0.len() + k0.len(),
        });
    }
    if let Some(&bad) = z0.iter().find(|&&l| l >= m_labels) {
        return Err(EboError::InvalidArgument {
            what: "leaf_gibbs_with z0",
            reason: format!("label {bad} ≥ M = {m_labels}"),
        });
    }
    let mut st = Generic {
        src,
        n,
        d,
        ys,
        noise,
        z: z0.to_vec(),
        k: k0.to_vec(),
        grams: vec![None; m_labels],
        work: PackedCholesky::new(n).buffer(),
        rhs: vec![0.0; n],
        chol: PackedCholesky::new(n),
        cur_ll: None,
    };
    let k = st.k.clone();
    for l in 0..m_labels {
        let dims = st.dims_of(l, None);
        if !dims.is_empty() {
            st.grams[l] = Some(st.gram_of(&dims, &k));
        }
    }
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
    let sum = st.sum_except(None);
    let zero = Mat::<f64>::zeros(n, n);
    let kg = st.grams.iter().filter(|m| m.is_some()).count();
    let ll = st.loglik(&sum, None, &zero, kg);
    if !ll.is_finite() {
        return Err(EboError::Numerical {
            what: "leaf GP",
            reason: format!("final Gram of {n} points is not positive definite"),
        });
    }
    Ok(GenericFit {
        z: st.z,
        k: st.k,
        loglik: ll,
        chol: st.chol.to_mat(&st.work),
    })
}
