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
    /// Writes `G` of the group `dims` (ascending) under cut counts `k` (one per dimension, or
    /// per `(dim, layer)` for a per-layer source; it may differ from the current counts in the
    /// variable being resampled) into the lower
    /// triangle of the `n × n` matrix `out` (whose contents on entry are unspecified). The
    /// result must be a function of `(dims, k)` only: the sampler keeps a group's Gram instead
    /// of recomputing it for an unchanged `(dims, k)`.
    fn gram(&mut self, dims: &[usize], k: &[u32], out: &mut Mat<f64>);
    /// Tells the source that the cut count `var` is now `k` (caches may be refreshed): `var`
    /// is a dim, or with per-layer counts ([`GroupGrams::layers`]) `dim · L + layer`.
    fn set_k(&mut self, var: usize, k: u32);
    /// `Some(L)` when the source was built for per-layer cut counts `k_{di}` of `L` layers
    /// (ch. 8 §3.3; then `k` in [`GroupGrams::gram`] has `d · L` entries, index
    /// `dim · L + layer`); `None` (the default) for one count per dim.
    fn layers(&self) -> Option<usize> {
        None
    }
    /// With per-layer counts: [`GroupGrams::gram`] of `dims` at `k` when `k` differs from the
    /// current counts at most in the one variable `var` (`dim · L + layer`), given `cur`, the
    /// Gram of `dims` at the current counts (lower triangle). It must write exactly what
    /// `gram` writes; a source may update only the changed layer's contribution (the tile
    /// back-ends do, §3.4 "Speed"). The default calls `gram`.
    fn gram_one_var_changed(
        &mut self,
        dims: &[usize],
        k: &[u32],
        var: usize,
        cur: &Mat<f64>,
        out: &mut Mat<f64>,
    ) {
        let _ = (var, cur);
        self.gram(dims, k, out);
    }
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
    /// Final cut counts (with per-layer counts: their [`layer_count_summary`]).
    pub k: Vec<u32>,
    /// Final per-layer cut counts `k_{di}` (index `dim · L + layer`), under
    /// [`CutCounts::PerLayer`].
    pub k_layers: Option<Vec<u32>>,
    /// `log p(y | z, k)` (model units).
    pub loglik: f64,
    /// Lower Cholesky factor of the final covariance.
    pub chol: Mat<f64>,
}

/// The likelihood half of the generic sampler's state (separate from the Grams so that a
/// candidate can be scored while the Grams are borrowed).
struct Lik<'s> {
    n: usize,
    ys: &'s [f64],
    noise: f64,
    /// Candidate covariance, then its factor (packed column-major `n × n`).
    work: Vec<f64>,
    rhs: Vec<f64>,
    chol: PackedCholesky,
}

impl Lik<'_> {
    /// `log p(y)` of `(base − minus + plus)/kg + σ² I` (`plus = None`: of `base/kg + σ² I`);
    /// −∞ if not positive definite. Reads the lower triangles only.
    fn loglik(
        &mut self,
        base: &Mat<f64>,
        minus: Option<&Mat<f64>>,
        plus: Option<&Mat<f64>>,
        kg: usize,
    ) -> f64 {
        let n = self.n;
        let inv = 1.0 / kg as f64;
        let ld = self.chol.ld();
        for c in 0..n {
            let b = &base.col_as_slice(c)[c..];
            let w = &mut self.work[c * ld + c..c * ld + n];
            match (minus, plus) {
                (Some(m), Some(p)) => {
                    let (m, p) = (&m.col_as_slice(c)[c..], &p.col_as_slice(c)[c..]);
                    for i in 0..w.len() {
                        w[i] = (b[i] - m[i] + p[i]) * inv;
                    }
                }
                // `b − 0` is exact.
                (None, Some(p)) => {
                    let p = &p.col_as_slice(c)[c..];
                    for i in 0..w.len() {
                        w[i] = (b[i] + p[i]) * inv;
                    }
                }
                (Some(m), None) => {
                    let m = &m.col_as_slice(c)[c..];
                    for i in 0..w.len() {
                        w[i] = (b[i] - m[i]) * inv;
                    }
                }
                (None, None) => {
                    for i in 0..w.len() {
                        w[i] = b[i] * inv;
                    }
                }
            }
            w[0] += self.noise;
        }
        if !self.chol.factor(&mut self.work) {
            return f64::NEG_INFINITY;
        }
        self.chol.loglik(&self.work, self.ys, &mut self.rhs)
    }
}

/// State of the generic sampler. Every `n × n` matrix of a step comes from reusable buffers
/// (the pool and the candidate / running-winner / base buffers), so a sweep allocates no
/// Gram after the first steps.
struct Generic<'s, G: GroupGrams> {
    src: &'s mut G,
    n: usize,
    z: Vec<usize>,
    /// Cut counts: one per dim (`lk = 1`) or per `(dim, layer)` (`lk = L`, index
    /// `dim · L + layer`).
    k: Vec<u32>,
    lk: usize,
    /// Group Gram per label (`None` for empty labels); always `src.gram(dims of l, k)`.
    grams: Vec<Option<Mat<f64>>>,
    /// Spare `n × n` matrices (contents unspecified).
    pool: Vec<Mat<f64>>,
    /// Candidate Gram, running winner's Gram, sum of the other groups.
    buf_cand: Mat<f64>,
    buf_best: Mat<f64>,
    buf_base: Mat<f64>,
    /// Scratch dims and cut counts.
    dims: Vec<usize>,
    kk: Vec<u32>,
    lik: Lik<'s>,
    cur_ll: Option<f64>,
}

/// Fills `out` with the dims of `label` in `z` (ascending), `without` left out.
fn dims_into(z: &[usize], label: usize, without: Option<usize>, out: &mut Vec<usize>) {
    out.clear();
    out.extend((0..z.len()).filter(|&dd| z[dd] == label && Some(dd) != without));
}

/// Writes the sum of the lower triangles of the `Some` Grams except label `skip` into `out`
/// (from zero, in label order: the same additions as accumulating into a zero matrix).
fn sum_except_into(grams: &[Option<Mat<f64>>], skip: Option<usize>, out: &mut Mat<f64>) {
    for c in 0..out.ncols() {
        out.col_as_slice_mut(c)[c..].fill(0.0);
    }
    for (l, g) in grams.iter().enumerate() {
        if Some(l) != skip {
            if let Some(g) = g {
                add_lower(out, g);
            }
        }
    }
}

impl<G: GroupGrams> Generic<'_, G> {
    /// A spare `n × n` matrix (contents unspecified).
    fn alloc(&mut self) -> Mat<f64> {
        let n = self.n;
        self.pool.pop().unwrap_or_else(|| Mat::zeros(n, n))
    }

    /// Returns a matrix to the pool.
    fn free(&mut self, m: Option<Mat<f64>>) {
        if let Some(m) = m {
            self.pool.push(m);
        }
    }

    /// A matrix from `slot` if it is `n × n`, else from the pool.
    fn take_buf(&mut self, which: Buf) -> Mat<f64> {
        let slot = match which {
            Buf::Cand => &mut self.buf_cand,
            Buf::Best => &mut self.buf_best,
            Buf::Base => &mut self.buf_base,
        };
        let m = std::mem::replace(slot, Mat::new());
        if m.nrows() == self.n && m.ncols() == self.n {
            m
        } else {
            self.alloc()
        }
    }

    /// One `z_dim` step: the candidates, priors and Gumbel draws of [`State::step_z`]. The
    /// current label's Gram with `dim` is the current `grams[a]` (a Gram is a function of its
    /// dims and `k`), so it is not recomputed when the current likelihood is known.
    fn step_z(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let m_labels = self.grams.len();
        let a = self.z[dim];
        dims_into(&self.z, a, Some(dim), &mut self.dims);
        let gram_a_minus = if self.dims.is_empty() {
            None
        } else {
            let mut g = self.alloc();
            self.src.gram(&self.dims, &self.k, &mut g);
            Some(g)
        };
        let mut base = self.take_buf(Buf::Base);
        sum_except_into(&self.grams, Some(a), &mut base);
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
        let mut cand = self.take_buf(Buf::Cand);
        let mut best_gram = self.take_buf(Buf::Best);
        // (label, perturbed score, log-likelihood, Gram in `best_gram` (else: the current
        // `grams[a]`)) of the running Gumbel-max winner.
        let mut best: Option<(usize, f64, f64, bool)> = None;
        for (i, &l) in labels.iter().enumerate() {
            let (ll, formed) = match self.cur_ll {
                Some(cur) if l == a => (cur, false),
                _ => {
                    dims_into(&self.z, l, Some(dim), &mut self.dims);
                    self.dims.push(dim);
                    self.dims.sort_unstable();
                    self.src.gram(&self.dims, &self.k, &mut cand);
                    let old = if l == a {
                        gram_a_minus.as_ref()
                    } else {
                        self.grams[l].as_ref()
                    };
                    (self.lik.loglik(&base, old, Some(&cand), kg_minus), true)
                }
            };
            let w = ll + (counts[l] as f64 + cfg.alpha).ln();
            if w.is_finite() {
                let s = w + noise[i];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((l, s, ll, formed));
                    if formed {
                        std::mem::swap(&mut cand, &mut best_gram);
                    }
                }
            }
        }
        if let Some(empty) = empty {
            let (ll, formed) = match self.cur_ll {
                // `dim` alone: its current Gram is the new group's.
                Some(cur) if counts[a] == 0 => (cur, false),
                _ => {
                    self.src.gram(&[dim], &self.k, &mut cand);
                    (
                        self.lik.loglik(&base, None, Some(&cand), kg_minus + 1),
                        true,
                    )
                }
            };
            let prior = match cfg.new_group_prior {
                NewGroupPrior::Collapsed => cfg.alpha.ln() + ((m_labels - kg_minus) as f64).ln(),
                NewGroupPrior::Single => cfg.alpha.ln(),
            };
            let w = ll + prior;
            if w.is_finite() {
                let s = w + noise[labels.len()];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((empty, s, ll, formed));
                    if formed {
                        std::mem::swap(&mut cand, &mut best_gram);
                    }
                }
            }
        }
        self.buf_cand = cand;
        self.buf_base = base;
        let Some((l, _, ll, formed)) = best else {
            self.buf_best = best_gram;
            self.free(gram_a_minus);
            return Err(EboError::Numerical {
                what: "leaf Gibbs step z",
                reason: format!("no candidate label of dimension {dim} has a finite likelihood"),
            });
        };
        let full_a = self.grams[a].take();
        let gram = if formed {
            self.buf_best = full_a.unwrap_or_else(Mat::new);
            best_gram
        } else {
            self.buf_best = best_gram;
            full_a.expect("the current group has a Gram")
        };
        self.cur_ll = Some(ll);
        self.grams[a] = gram_a_minus;
        self.z[dim] = l;
        let old = self.grams[l].replace(gram);
        self.free(old);
        Ok(())
    }

    /// One `k_dim` step: the window, prior and Gumbel draws of [`State::step_k`]; with
    /// per-layer counts, one such step for each `k_{dim,i}` in layer order, with the
    /// conditional of the collapsed per-layer prior ([`log_cut_prior_layers`]).
    fn step_k(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let g = self.z[dim];
        dims_into(&self.z, g, None, &mut self.dims);
        let mut base = self.take_buf(Buf::Base);
        sum_except_into(&self.grams, Some(g), &mut base);
        let kg = self.grams.iter().filter(|m| m.is_some()).count();
        let result = if self.lk == 1 {
            let prior = |c: u32| log_cut_prior(c, cfg.cut_prior_shape, cfg.cut_prior_scale);
            self.cut_step(dim, g, &base, kg, prior, cfg, rng)
        } else {
            let lk = self.lk;
            // `ln p(k_{dim,i} = c | rest) = ln Γ(a + S + c) − ln c! − c ln(r + L) + const`
            // (shape `a`, rate `r = 1/β1`, `S` the other layers' sum; §3.3).
            let shape = cfg.cut_prior_shape;
            let log_rate_l = (1.0 / cfg.cut_prior_scale + lk as f64).ln();
            (0..lk).try_for_each(|layer| {
                let var = dim * lk + layer;
                let rest: f64 = (0..lk)
                    .filter(|&i| i != layer)
                    .map(|i| f64::from(self.k[dim * lk + i]))
                    .sum();
                let prior = |c: u32| {
                    let cf = f64::from(c);
                    libm::lgamma(shape + rest + cf) - libm::lgamma(cf + 1.0) - cf * log_rate_l
                };
                self.cut_step(var, g, &base, kg, prior, cfg, rng)
            })
        };
        self.buf_base = base;
        result
    }

    /// The window step of the cut-count variable `var` (a dim, or `dim · L + layer`) of the
    /// group `g`, with `base` the sum of the other groups' Grams and `kg` the group count.
    #[allow(clippy::too_many_arguments)]
    fn cut_step(
        &mut self,
        var: usize,
        g: usize,
        base: &Mat<f64>,
        kg: usize,
        prior: impl Fn(u32) -> f64,
        cfg: &EboConfig,
        rng: &mut impl Rng,
    ) -> Result<()> {
        let kd = self.k[var];
        let lo = kd.saturating_sub(cfg.k_window).max(cfg.k_min);
        let hi = kd.saturating_add(cfg.k_window).min(cfg.k_max);
        let noise: Vec<f64> = (lo..=hi).map(|_| gumbel(rng)).collect();
        let mut cand = self.take_buf(Buf::Cand);
        let mut best_gram = self.take_buf(Buf::Best);
        // (cut count, perturbed score, log-likelihood, Gram in `best_gram`).
        let mut best: Option<(u32, f64, f64, bool)> = None;
        self.kk.clone_from(&self.k);
        for (i, c) in (lo..=hi).enumerate() {
            let (ll, formed) = match self.cur_ll {
                Some(cur) if c == kd => (cur, false),
                _ => {
                    self.kk[var] = c;
                    // Per-layer: only layer `var % L` of the group's current Gram changes.
                    match self.grams[g].as_ref() {
                        Some(cur) if self.lk > 1 => self
                            .src
                            .gram_one_var_changed(&self.dims, &self.kk, var, cur, &mut cand),
                        _ => self.src.gram(&self.dims, &self.kk, &mut cand),
                    }
                    (self.lik.loglik(base, None, Some(&cand), kg), true)
                }
            };
            let w = ll + prior(c);
            if w.is_finite() {
                let s = w + noise[i];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((c, s, ll, formed));
                    if formed {
                        std::mem::swap(&mut cand, &mut best_gram);
                    }
                }
            }
        }
        self.buf_cand = cand;
        let Some((c, _, ll, formed)) = best else {
            self.buf_best = best_gram;
            return Err(EboError::Numerical {
                what: "leaf Gibbs step k",
                reason: format!("no cut rate of variable {var} has a finite likelihood"),
            });
        };
        self.k[var] = c;
        self.src.set_k(var, c);
        if formed {
            let old = self.grams[g].replace(best_gram);
            self.buf_best = old.unwrap_or_else(Mat::new);
        } else {
            self.buf_best = best_gram;
        }
        self.cur_ll = Some(ll);
        Ok(())
    }
}

/// The reusable buffers of [`Generic`].
#[derive(Clone, Copy)]
enum Buf {
    Cand,
    Best,
    Base,
}

/// The joint `(z, k)` Gibbs sampler of ch. 8 §3.4 over any [`GroupGrams`] source: the same
/// sweep order, candidate sets, priors (`ln(n_{m,¬d} + α)`, the new-group weight of §9 item 8,
/// `log NB(k_d)`) and Gumbel-max draws, in the same RNG order, as [`leaf_gibbs`], with the
/// likelihood `log N(ys | 0, Σ_m G_m / K_g + noise·I)`. `ys` are model-unit observations and
/// `noise` the model-unit noise variance; `n_labels` is `M`.
///
/// Under [`CutCounts::PerLayer`] (the source must be built for it, [`GroupGrams::layers`])
/// the state holds one `k_{di}` per `(dim, layer)` and each `k_d` step becomes `L` window
/// steps, one per layer, weighted by the collapsed prior `Π_d Γ(a + |k_d|) / (Π_i k_{di}!
/// (r + L)^{a+|k_d|})` of §3.3 ([`log_cut_prior_layers`]); `k0` may give one count per dim
/// (every layer starts there) or one per `(dim, layer)`.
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
    let lk = match (cfg.cut_counts, src.layers()) {
        (CutCounts::Shared, None) => 1,
        (CutCounts::PerLayer, Some(l)) if l >= 1 => l,
        (mode, layers) => {
            return Err(EboError::InvalidArgument {
                what: "leaf_gibbs_with cut counts",
                reason: format!(
                    "{mode:?} cut counts need a Gram source {} (it has {layers:?} layers)",
                    if mode == CutCounts::PerLayer {
                        "built for per-layer counts"
                    } else {
                        "built for one count per dim"
                    }
                ),
            })
        }
    };
    // `k0` has one count per dim, or (per-layer) one per dim shared by its layers or one per
    // `(dim, layer)`.
    if ys.len() != n || z0.len() != d || !(k0.len() == d || k0.len() == d * lk) {
        return Err(EboError::DimensionMismatch {
            what: "leaf_gibbs_with (y: n, z0: d, k0: d or d · L)",
            expected: n + 2 * d,
            got: ys.len() + z0.len() + k0.len(),
        });
    }
    let k_init: Vec<u32> = if k0.len() == d * lk {
        k0.to_vec()
    } else {
        (0..d * lk).map(|v| k0[v / lk]).collect()
    };
    if let Some(&bad) = z0.iter().find(|&&l| l >= m_labels) {
        return Err(EboError::InvalidArgument {
            what: "leaf_gibbs_with z0",
            reason: format!("label {bad} ≥ M = {m_labels}"),
        });
    }
    let mut st = Generic {
        src,
        n,
        z: z0.to_vec(),
        k: k_init,
        lk,
        grams: vec![None; m_labels],
        pool: Vec::new(),
        buf_cand: Mat::new(),
        buf_best: Mat::new(),
        buf_base: Mat::new(),
        dims: Vec::with_capacity(d),
        kk: Vec::with_capacity(d),
        lik: Lik {
            n,
            ys,
            noise,
            work: PackedCholesky::new(n).buffer(),
            rhs: vec![0.0; n],
            chol: PackedCholesky::new(n),
        },
        cur_ll: None,
    };
    for l in 0..m_labels {
        dims_into(&st.z, l, None, &mut st.dims);
        if !st.dims.is_empty() {
            let mut g = Mat::<f64>::zeros(n, n);
            st.src.gram(&st.dims, &st.k, &mut g);
            st.grams[l] = Some(g);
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
    let mut sum = st.take_buf(Buf::Base);
    sum_except_into(&st.grams, None, &mut sum);
    let kg = st.grams.iter().filter(|m| m.is_some()).count();
    let ll = st.lik.loglik(&sum, None, None, kg);
    if !ll.is_finite() {
        return Err(EboError::Numerical {
            what: "leaf GP",
            reason: format!("final Gram of {n} points is not positive definite"),
        });
    }
    let (k, k_layers) = if lk == 1 {
        (st.k, None)
    } else {
        (layer_count_summary(&st.k, d, lk), Some(st.k))
    };
    Ok(GenericFit {
        z: st.z,
        k,
        k_layers,
        loglik: ll,
        chol: st.lik.chol.to_mat(&st.lik.work),
    })
}

/// `ln p(k_{d1}, …, k_{dL}) = ln Γ(a + |k_d|) − ln Γ(a) − Σ_i ln k_{di}! + a ln r
/// − (a + |k_d|) ln(r + L)`, shape `a = β0`, rate `r = 1/β1`: the collapsed Gamma–Poisson prior
/// of one dimension's per-layer cut counts (ch. 8 §3.3, `λ_d` integrated out; with `L = 1` it
/// is [`log_cut_prior`]).
pub fn log_cut_prior_layers(k: &[u32], shape: f64, scale: f64) -> f64 {
    let l = k.len() as f64;
    let rate = 1.0 / scale;
    let tot: f64 = k.iter().map(|&v| f64::from(v)).sum();
    let fact: f64 = k.iter().map(|&v| libm::lgamma(f64::from(v) + 1.0)).sum();
    libm::lgamma(shape + tot) - libm::lgamma(shape) - fact + shape * rate.ln()
        - (shape + tot) * (rate + l).ln()
}

/// One count per dim from per-layer counts `k[dim · L + layer]`: the rounded mean over the
/// layers (what synchronisation, warm starts and the leaf's block structure use).
pub fn layer_count_summary(k: &[u32], d: usize, layers: usize) -> Vec<u32> {
    (0..d)
        .map(|dim| {
            let s: u64 = k[dim * layers..(dim + 1) * layers]
                .iter()
                .map(|&v| u64::from(v))
                .sum();
            ((s as f64 / layers as f64).round()) as u32
        })
        .collect()
}

#[cfg(test)]
mod tests;
