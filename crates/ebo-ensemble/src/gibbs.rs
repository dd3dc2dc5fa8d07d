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
//! Laplace kernel ([`crate::laplace`]).
//!
//! Caches (§3.4 "Speed"): in L1 mode `E_d = exp(−k_d |Δ_d|)` per dimension, so a group Gram is
//! an elementwise product of its `E_d` and a candidate costs O(n² |A_m|) plus one Cholesky.
//! Changing `k_d` over the window walks `E_d(c+1) = E_d(c) ⊙ exp(−|Δ_d|)`. L2 mode keeps
//! `Δ_d²` and recomputes a group Gram from them.

use crate::config::{EboConfig, GroupNorm, NewGroupPrior};
use crate::error::{EboError, Result};
use crate::laplace::{
    cholesky_lower_with, cholesky_scratch, loglik_from_chol, scaling, AdditiveLaplace, LeafGp,
};
use faer::Mat;
use rand::Rng;
use rand_distr::{Distribution, Gamma, Poisson};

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

/// Index of `argmax_i w_i + G_i` (Gumbel-max sampling from `softmax(w)`); entries `−∞` never
/// win. `None` if every weight is `−∞` or NaN.
pub(crate) fn gumbel_argmax(w: &[f64], rng: &mut impl Rng) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, &v) in w.iter().enumerate() {
        let g = gumbel(rng);
        if v.is_finite() {
            let s = v + g;
            if best.is_none_or(|(_, b)| s > b) {
                best = Some((i, s));
            }
        }
    }
    best.map(|(i, _)| i)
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

/// The leaf sampler's state and caches.
struct State<'a> {
    x: &'a [f64],
    n: usize,
    d: usize,
    ys: Vec<f64>,
    noise: f64,
    norm: GroupNorm,
    z: Vec<usize>,
    k: Vec<u32>,
    /// L1: `E_d = exp(−k_d|Δ_d|)`; L2: `Δ_d²` (lower triangles).
    cache: Vec<Mat<f64>>,
    /// Group Gram per label (`None` for empty labels).
    grams: Vec<Option<Mat<f64>>>,
    work: Mat<f64>,
    rhs: Mat<f64>,
    scratch: faer::dyn_stack::MemBuffer,
    /// `log p(y)` of the current `(z, k)` once a step has computed it: the candidate equal to
    /// the current state (current label in the z step, `k_d` itself in the k step) reuses it
    /// instead of refactorising an unchanged Gram.
    cur_ll: Option<f64>,
}

impl<'a> State<'a> {
    fn absdiff(&self, dim: usize) -> Mat<f64> {
        let (n, d) = (self.n, self.d);
        let mut m = Mat::<f64>::zeros(n, n);
        for c in 0..n {
            let xc = self.x[c * d + dim];
            for r in c..n {
                m[(r, c)] = (self.x[r * d + dim] - xc).abs();
            }
        }
        m
    }

    fn build_cache(&self, dim: usize, k: u32) -> Mat<f64> {
        let mut m = self.absdiff(dim);
        let n = self.n;
        for c in 0..n {
            for r in c..n {
                let a = m[(r, c)];
                m[(r, c)] = match self.norm {
                    GroupNorm::L1 => (-f64::from(k) * a).exp(),
                    GroupNorm::L2 => a * a,
                };
            }
        }
        m
    }

    /// Group Gram of `dims`, with `(dim, override)` replacing the cache of one dimension.
    fn group_gram(&self, dims: &[usize], over: Option<(usize, &Mat<f64>, u32)>) -> Mat<f64> {
        let n = self.n;
        let pick = |dd: usize| -> (&Mat<f64>, u32) {
            match over {
                Some((o, m, kk)) if o == dd => (m, kk),
                _ => (&self.cache[dd], self.k[dd]),
            }
        };
        match self.norm {
            GroupNorm::L1 => {
                let mut g = Mat::<f64>::zeros(n, n);
                for c in 0..n {
                    for r in c..n {
                        g[(r, c)] = 1.0;
                    }
                }
                for &dd in dims {
                    let (e, _) = pick(dd);
                    for c in 0..n {
                        for r in c..n {
                            g[(r, c)] *= e[(r, c)];
                        }
                    }
                }
                g
            }
            GroupNorm::L2 => {
                let mut g = Mat::<f64>::zeros(n, n);
                for &dd in dims {
                    let (q, kk) = pick(dd);
                    let k2 = f64::from(kk) * f64::from(kk);
                    for c in 0..n {
                        for r in c..n {
                            g[(r, c)] += k2 * q[(r, c)];
                        }
                    }
                }
                for c in 0..n {
                    for r in c..n {
                        g[(r, c)] = (-g[(r, c)].sqrt()).exp();
                    }
                }
                g
            }
        }
    }

    fn dims_of(&self, label: usize, without: Option<usize>) -> Vec<usize> {
        (0..self.d)
            .filter(|&dd| self.z[dd] == label && Some(dd) != without)
            .collect()
    }

    /// `log p(y)` of `(sum of group Grams)/kg + σ² I`; `−∞` if not positive definite.
    fn loglik(&mut self, sum: &Mat<f64>, kg: usize) -> f64 {
        let n = self.n;
        let inv = 1.0 / kg as f64;
        for c in 0..n {
            for r in c..n {
                self.work[(r, c)] = sum[(r, c)] * inv;
            }
            self.work[(c, c)] += self.noise;
        }
        if cholesky_lower_with(&mut self.work, &mut self.scratch).is_none() {
            return f64::NEG_INFINITY;
        }
        loglik_from_chol(&self.work, &self.ys, &mut self.rhs)
    }

    /// `log p(y)` of `(base − minus + plus)/kg + σ² I` without forming the sum.
    fn loglik_combo(
        &mut self,
        base: &Mat<f64>,
        minus: Option<&Mat<f64>>,
        plus: &Mat<f64>,
        kg: usize,
    ) -> f64 {
        let n = self.n;
        let inv = 1.0 / kg as f64;
        for c in 0..n {
            let (b, p) = (&base.col_as_slice(c)[c..], &plus.col_as_slice(c)[c..]);
            let w = &mut self.work.col_as_slice_mut(c)[c..];
            match minus {
                Some(m) => {
                    let m = &m.col_as_slice(c)[c..];
                    for i in 0..w.len() {
                        w[i] = (b[i] - m[i] + p[i]) * inv;
                    }
                }
                None => {
                    for i in 0..w.len() {
                        w[i] = (b[i] + p[i]) * inv;
                    }
                }
            }
            w[0] += self.noise;
        }
        if cholesky_lower_with(&mut self.work, &mut self.scratch).is_none() {
            return f64::NEG_INFINITY;
        }
        loglik_from_chol(&self.work, &self.ys, &mut self.rhs)
    }

    /// `g ⊙ E_dim` (L1 mode: adding `dim` to a group with Gram `g`).
    fn times_cache(&self, g: &Mat<f64>, e: &Mat<f64>) -> Mat<f64> {
        let n = self.n;
        let mut out = Mat::<f64>::zeros(n, n);
        for c in 0..n {
            let (gc, ec) = (&g.col_as_slice(c)[c..], &e.col_as_slice(c)[c..]);
            let o = &mut out.col_as_slice_mut(c)[c..];
            for i in 0..o.len() {
                o[i] = gc[i] * ec[i];
            }
        }
        out
    }

    /// Sum of the Grams of every non-empty label except `skip`.
    fn sum_except(&self, skip: Option<usize>) -> Mat<f64> {
        let n = self.n;
        let mut s = Mat::<f64>::zeros(n, n);
        for (l, g) in self.grams.iter().enumerate() {
            if Some(l) == skip {
                continue;
            }
            if let Some(g) = g {
                add_lower(&mut s, g, 1.0);
            }
        }
        s
    }

    fn n_groups(&self) -> usize {
        self.grams.iter().filter(|g| g.is_some()).count()
    }

    #[allow(clippy::needless_range_loop)]
    fn step_z(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let m_labels = self.grams.len();
        let a = self.z[dim];
        let rest_a = self.dims_of(a, Some(dim));
        let gram_a_minus = (!rest_a.is_empty()).then(|| self.group_gram(&rest_a, None));
        // base = every group with dim removed
        let mut base = self.sum_except(Some(a));
        if let Some(g) = &gram_a_minus {
            add_lower(&mut base, g, 1.0);
        }
        let mut counts = vec![0usize; m_labels];
        for (dd, &l) in self.z.iter().enumerate() {
            if dd != dim {
                counts[l] += 1;
            }
        }
        let kg_minus = counts.iter().filter(|&&c| c > 0).count();
        let mut labels = Vec::new();
        let mut weights = Vec::new();
        let mut lls = Vec::new();
        let mut new_grams = Vec::new();
        for l in 0..m_labels {
            if counts[l] == 0 || counts[l] >= cfg.dim_limit {
                continue;
            }
            let taken = if l == a { None } else { self.grams[l].take() };
            let old = if l == a {
                gram_a_minus.as_ref()
            } else {
                taken.as_ref()
            };
            let g_new = match (self.norm, old) {
                (GroupNorm::L1, Some(g)) => self.times_cache(g, &self.cache[dim]),
                _ => {
                    let mut dims = self.dims_of(l, Some(dim));
                    dims.push(dim);
                    self.group_gram(&dims, None)
                }
            };
            let ll = match self.cur_ll {
                // Moving `dim` back to its own group is the current state.
                Some(cur) if l == a => {
                    #[cfg(debug_assertions)]
                    check_cached(cur, self.loglik_combo(&base, old, &g_new, kg_minus));
                    cur
                }
                _ => self.loglik_combo(&base, old, &g_new, kg_minus),
            };
            if l != a {
                self.grams[l] = taken;
            }
            labels.push(l);
            lls.push(ll);
            weights.push(ll + (counts[l] as f64 + cfg.alpha).ln());
            new_grams.push(g_new);
        }
        if kg_minus < m_labels {
            let empty = (0..m_labels)
                .find(|&l| counts[l] == 0)
                .expect("some label is empty");
            let g_new = self.group_gram(&[dim], None);
            let ll = match self.cur_ll {
                // `dim` alone in its group: a new group is the current state (labels are
                // exchangeable).
                Some(cur) if counts[a] == 0 => {
                    #[cfg(debug_assertions)]
                    check_cached(cur, self.loglik_combo(&base, None, &g_new, kg_minus + 1));
                    cur
                }
                _ => self.loglik_combo(&base, None, &g_new, kg_minus + 1),
            };
            lls.push(ll);
            let prior = match cfg.new_group_prior {
                NewGroupPrior::Collapsed => cfg.alpha.ln() + ((m_labels - kg_minus) as f64).ln(),
                NewGroupPrior::Single => cfg.alpha.ln(),
            };
            labels.push(empty);
            weights.push(ll + prior);
            new_grams.push(g_new);
        }
        let pick = gumbel_argmax(&weights, rng).ok_or_else(|| EboError::Numerical {
            what: "leaf Gibbs step z",
            reason: format!("no candidate label of dimension {dim} has a finite likelihood"),
        })?;
        let l = labels[pick];
        self.cur_ll = Some(lls[pick]);
        self.grams[a] = gram_a_minus;
        self.z[dim] = l;
        self.grams[l] = Some(new_grams.swap_remove(pick));
        Ok(())
    }

    fn step_k(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let g = self.z[dim];
        let dims = self.dims_of(g, None);
        let base = self.sum_except(Some(g));
        let kg = self.n_groups();
        let rest_dims: Vec<usize> = dims.iter().copied().filter(|&x| x != dim).collect();
        let rest_gram = (!rest_dims.is_empty() && self.norm == GroupNorm::L1)
            .then(|| self.group_gram(&rest_dims, None));
        let kd = self.k[dim];
        let lo = kd.saturating_sub(cfg.k_window).max(cfg.k_min);
        let hi = kd.saturating_add(cfg.k_window).min(cfg.k_max);
        let mut weights = Vec::new();
        let mut lls = Vec::new();
        let mut caches = Vec::new();
        let mut grams = Vec::new();
        let step = match self.norm {
            GroupNorm::L1 => {
                let mut a = self.absdiff(dim);
                for cc in 0..self.n {
                    for r in cc..self.n {
                        a[(r, cc)] = (-a[(r, cc)]).exp();
                    }
                }
                a
            }
            GroupNorm::L2 => Mat::zeros(0, 0),
        };
        let mut e_c: Option<Mat<f64>> = None;
        for c in lo..=hi {
            let cache = match self.norm {
                GroupNorm::L1 => {
                    let next = match e_c.take() {
                        None => self.build_cache(dim, c),
                        Some(mut prev) => {
                            let n = self.n;
                            for cc in 0..n {
                                for r in cc..n {
                                    prev[(r, cc)] *= step[(r, cc)];
                                }
                            }
                            prev
                        }
                    };
                    e_c = Some(next.clone());
                    next
                }
                GroupNorm::L2 => self.cache[dim].clone(),
            };
            let gg = match (&rest_gram, self.norm) {
                (Some(r), GroupNorm::L1) => self.times_cache(r, &cache),
                (None, GroupNorm::L1) => cache.clone(),
                _ => self.group_gram(&dims, Some((dim, &cache, c))),
            };
            let ll = match self.cur_ll {
                Some(cur) if c == kd => {
                    #[cfg(debug_assertions)]
                    check_cached(cur, self.loglik_combo(&base, None, &gg, kg));
                    cur
                }
                _ => self.loglik_combo(&base, None, &gg, kg),
            };
            lls.push(ll);
            weights.push(ll + log_cut_prior(c, cfg.cut_prior_shape, cfg.cut_prior_scale));
            caches.push(cache);
            grams.push(gg);
        }
        let pick = gumbel_argmax(&weights, rng).ok_or_else(|| EboError::Numerical {
            what: "leaf Gibbs step k",
            reason: format!("no cut rate of dimension {dim} has a finite likelihood"),
        })?;
        self.k[dim] = lo + pick as u32;
        self.cur_ll = Some(lls[pick]);
        self.cache[dim] = caches.swap_remove(pick);
        self.grams[g] = Some(grams.swap_remove(pick));
        Ok(())
    }
}

/// Debug builds (and tests) check that the reused likelihood of the current state equals a
/// fresh factorisation of its Gram.
#[cfg(debug_assertions)]
fn check_cached(cached: f64, fresh: f64) {
    assert!(
        (cached - fresh).abs() <= 1e-7 * fresh.abs().max(1.0)
            || (cached == f64::NEG_INFINITY && fresh == f64::NEG_INFINITY),
        "cached log-likelihood {cached} of the current state differs from a fresh one {fresh}"
    );
}

fn add_lower(dst: &mut Mat<f64>, src: &Mat<f64>, w: f64) {
    let n = dst.nrows();
    for c in 0..n {
        for r in c..n {
            dst[(r, c)] += w * src[(r, c)];
        }
    }
}

/// What [`leaf_gibbs`] returns: the chain's final `(z, k)` (§9 item 24) and the GP fitted
/// with it.
#[derive(Debug, Clone)]
pub struct LeafFit {
    /// Final grouping.
    pub z: Vec<usize>,
    /// Final cut rates.
    pub k: Vec<u32>,
    /// The leaf GP at `(z, k)`.
    pub gp: LeafGp,
}

/// Runs `cfg.gibbs_sweeps` sweeps of the joint `(z, k)` sampler (ch. 8 §3.4) on the leaf data
/// `x` (row-major `n × d`, unit cube) and `y`, from `(z0, k0)`, and fits the final GP.
pub fn leaf_gibbs(
    x: &[f64],
    d: usize,
    y: &[f64],
    z0: &[usize],
    k0: &[u32],
    cfg: &EboConfig,
    rng: &mut impl Rng,
) -> Result<LeafFit> {
    let n = y.len();
    let m_labels = cfg.labels(d);
    let (y_shift, y_scale) = scaling(y, cfg.standardize_y);
    let ys: Vec<f64> = y.iter().map(|v| (v - y_shift) / y_scale).collect();
    let noise = cfg.noise_sd * cfg.noise_sd / (y_scale * y_scale);
    let mut st = State {
        x,
        n,
        d,
        ys,
        noise,
        norm: cfg.group_norm,
        z: z0.to_vec(),
        k: k0.to_vec(),
        cache: Vec::new(),
        grams: vec![None; m_labels],
        work: Mat::zeros(n, n),
        rhs: Mat::zeros(n, 1),
        scratch: cholesky_scratch(n),
        cur_ll: None,
    };
    st.cache = (0..d).map(|dd| st.build_cache(dd, st.k[dd])).collect();
    for l in 0..m_labels {
        let dims = st.dims_of(l, None);
        if !dims.is_empty() {
            st.grams[l] = Some(st.group_gram(&dims, None));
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
        st.work.clone(),
        y_shift,
        y_scale,
    )?;
    Ok(LeafFit {
        z: st.z,
        k: st.k,
        gp,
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
    let n = y.len();
    let mut st = State {
        x,
        n,
        d,
        ys: y.to_vec(),
        noise: cfg1.noise_sd * cfg1.noise_sd,
        norm: cfg1.group_norm,
        z: z.to_vec(),
        k: k.to_vec(),
        cache: Vec::new(),
        grams: vec![None; cfg1.labels(d)],
        work: Mat::zeros(n, n),
        rhs: Mat::zeros(n, 1),
        scratch: cholesky_scratch(n),
        cur_ll: None,
    };
    st.cache = (0..d).map(|dd| st.build_cache(dd, st.k[dd])).collect();
    for l in 0..st.grams.len() {
        let dims = st.dims_of(l, None);
        if !dims.is_empty() {
            st.grams[l] = Some(st.group_gram(&dims, None));
        }
    }
    st.step_z(dim, &cfg1, rng)?;
    Ok(st.z[dim])
}
