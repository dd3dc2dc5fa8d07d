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
//! `Δ_d²` and recomputes a group Gram from them.

use crate::config::{EboConfig, GroupNorm, LeafKernel, NewGroupPrior};
use crate::error::{EboError, Result};
use crate::laplace::{
    cholesky_lower_with, cholesky_scratch, loglik_from_chol, model_units, AdditiveLaplace, LeafGp,
    ModelUnits,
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
    /// Reusable `n × n` buffers of the steps (candidate Gram / walked `E_d`, running winner,
    /// the sum of the other groups, `exp(−|Δ_d|)`).
    buf_a: Mat<f64>,
    buf_b: Mat<f64>,
    buf_base: Mat<f64>,
    buf_step: Mat<f64>,
    /// `log p(y)` of the current `(z, k)` once a step has computed it: the candidate equal to
    /// the current state (current label in the z step, `k_d` itself in the k step) reuses it
    /// instead of refactorising an unchanged Gram.
    cur_ll: Option<f64>,
}

impl<'a> State<'a> {
    /// Writes `E_dim(k) = exp(−k |Δ_dim|)` (L1) or `Δ_dim²` (L2) into the lower triangle of
    /// `out`.
    fn fill_cache(&self, dim: usize, k: u32, out: &mut Mat<f64>) {
        let (n, d) = (self.n, self.d);
        for c in 0..n {
            let xc = self.x[c * d + dim];
            for r in c..n {
                let a = (self.x[r * d + dim] - xc).abs();
                out[(r, c)] = match self.norm {
                    GroupNorm::L1 => (-f64::from(k) * a).exp(),
                    GroupNorm::L2 => a * a,
                };
            }
        }
    }

    fn build_cache(&self, dim: usize, k: u32) -> Mat<f64> {
        let mut m = Mat::<f64>::zeros(self.n, self.n);
        self.fill_cache(dim, k, &mut m);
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
        self.loglik_of_work()
    }

    /// `log p(y)` of the covariance in `work`'s lower triangle (−∞ when it is not positive
    /// definite).
    fn loglik_of_work(&mut self) -> f64 {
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
        self.loglik_of_work()
    }

    /// Writes `g ⊙ e` into the lower triangle of `out` (L1 mode: adding a dimension with
    /// cache `e` to a group with Gram `g`).
    fn times_cache_into(&self, g: &Mat<f64>, e: &Mat<f64>, out: &mut Mat<f64>) {
        for c in 0..self.n {
            let (gc, ec) = (&g.col_as_slice(c)[c..], &e.col_as_slice(c)[c..]);
            let o = &mut out.col_as_slice_mut(c)[c..];
            for i in 0..o.len() {
                o[i] = gc[i] * ec[i];
            }
        }
    }

    /// Sum of the Grams of every non-empty label except `skip`, written into the lower
    /// triangle of `out`.
    fn sum_except_into(&self, skip: Option<usize>, out: &mut Mat<f64>) {
        let n = self.n;
        for c in 0..n {
            out.col_as_slice_mut(c)[c..].fill(0.0);
        }
        for (l, g) in self.grams.iter().enumerate() {
            if Some(l) == skip {
                continue;
            }
            if let Some(g) = g {
                add_lower(out, g, 1.0);
            }
        }
    }

    /// Sum of the Grams of every non-empty label except `skip`.
    fn sum_except(&self, skip: Option<usize>) -> Mat<f64> {
        let mut s = Mat::<f64>::zeros(self.n, self.n);
        self.sum_except_into(skip, &mut s);
        s
    }

    /// `log p(y)` of `(base + rest ⊙ e)/kg + σ² I` (`rest = None`: `base + e`) without
    /// forming the group Gram: the L1 cut-rate candidates (same floating-point operations as
    /// forming `rest ⊙ e` first).
    fn loglik_times(
        &mut self,
        base: &Mat<f64>,
        rest: Option<&Mat<f64>>,
        e: &Mat<f64>,
        kg: usize,
    ) -> f64 {
        let n = self.n;
        let inv = 1.0 / kg as f64;
        for c in 0..n {
            let (b, ec) = (&base.col_as_slice(c)[c..], &e.col_as_slice(c)[c..]);
            let w = &mut self.work.col_as_slice_mut(c)[c..];
            match rest {
                Some(r) => {
                    let r = &r.col_as_slice(c)[c..];
                    for i in 0..w.len() {
                        w[i] = (b[i] + r[i] * ec[i]) * inv;
                    }
                }
                None => {
                    for i in 0..w.len() {
                        w[i] = (b[i] + ec[i]) * inv;
                    }
                }
            }
            w[0] += self.noise;
        }
        self.loglik_of_work()
    }

    fn n_groups(&self) -> usize {
        self.grams.iter().filter(|g| g.is_some()).count()
    }

    /// Takes a reusable `n × n` buffer out of `slot` (a fresh one if it is missing).
    fn take_buf(slot: &mut Mat<f64>, n: usize) -> Mat<f64> {
        let m = std::mem::replace(slot, Mat::new());
        if m.nrows() == n && m.ncols() == n {
            m
        } else {
            Mat::zeros(n, n)
        }
    }

    /// One Gibbs step of `z_dim`. The Gumbel noise of every candidate is drawn up front in
    /// candidate order, then `argmax_i w_i + G_i` over the finite `w_i` (Gumbel-max sampling from
    /// `softmax(w)`) is tracked while the candidates are scored, so that only the running best
    /// candidate's Gram is kept: two reusable buffers instead of one Gram per candidate.
    #[allow(clippy::needless_range_loop)]
    fn step_z(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let n = self.n;
        let m_labels = self.grams.len();
        let a = self.z[dim];
        let rest_a = self.dims_of(a, Some(dim));
        let gram_a_minus = (!rest_a.is_empty()).then(|| self.group_gram(&rest_a, None));
        // base = every group with dim removed
        let mut base = Self::take_buf(&mut self.buf_base, n);
        self.sum_except_into(Some(a), &mut base);
        if let Some(g) = &gram_a_minus {
            add_lower(&mut base, g, 1.0);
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
        let mut cand = Self::take_buf(&mut self.buf_a, n);
        let mut best_gram = Self::take_buf(&mut self.buf_b, n);
        // (label, perturbed score, log-likelihood) of the running Gumbel-max winner.
        let mut best: Option<(usize, f64, f64)> = None;
        let mut offer =
            |l: usize, w: f64, ll: f64, g: f64, cand: &mut Mat<f64>, bg: &mut Mat<f64>| {
                if w.is_finite() {
                    let s = w + g;
                    if best.is_none_or(|(_, b, _)| s > b) {
                        best = Some((l, s, ll));
                        std::mem::swap(cand, bg);
                    }
                }
            };
        for (i, &l) in labels.iter().enumerate() {
            let taken = if l == a { None } else { self.grams[l].take() };
            let old = if l == a {
                gram_a_minus.as_ref()
            } else {
                taken.as_ref()
            };
            match (self.norm, old) {
                (GroupNorm::L1, Some(g)) => self.times_cache_into(g, &self.cache[dim], &mut cand),
                _ => {
                    let mut dims = self.dims_of(l, Some(dim));
                    dims.push(dim);
                    cand = self.group_gram(&dims, None);
                }
            }
            let ll = match self.cur_ll {
                // Moving `dim` back to its own group is the current state.
                Some(cur) if l == a => {
                    #[cfg(debug_assertions)]
                    check_cached(cur, self.loglik_combo(&base, old, &cand, kg_minus));
                    cur
                }
                _ => self.loglik_combo(&base, old, &cand, kg_minus),
            };
            if l != a {
                self.grams[l] = taken;
            }
            let w = ll + (counts[l] as f64 + cfg.alpha).ln();
            offer(l, w, ll, noise[i], &mut cand, &mut best_gram);
        }
        if let Some(empty) = empty {
            match self.norm {
                // `1 ⊙ E_dim`, exactly what `group_gram(&[dim])` forms in L1 mode.
                GroupNorm::L1 => copy_lower(&mut cand, &self.cache[dim]),
                GroupNorm::L2 => cand = self.group_gram(&[dim], None),
            }
            let ll = match self.cur_ll {
                // `dim` alone in its group: a new group is the current state (labels are
                // exchangeable).
                Some(cur) if counts[a] == 0 => {
                    #[cfg(debug_assertions)]
                    check_cached(cur, self.loglik_combo(&base, None, &cand, kg_minus + 1));
                    cur
                }
                _ => self.loglik_combo(&base, None, &cand, kg_minus + 1),
            };
            let prior = match cfg.new_group_prior {
                NewGroupPrior::Collapsed => cfg.alpha.ln() + ((m_labels - kg_minus) as f64).ln(),
                NewGroupPrior::Single => cfg.alpha.ln(),
            };
            offer(
                empty,
                ll + prior,
                ll,
                noise[labels.len()],
                &mut cand,
                &mut best_gram,
            );
        }
        self.buf_base = base;
        let Some((l, _, ll)) = best else {
            return Err(EboError::Numerical {
                what: "leaf Gibbs step z",
                reason: format!("no candidate label of dimension {dim} has a finite likelihood"),
            });
        };
        self.cur_ll = Some(ll);
        self.grams[a] = gram_a_minus;
        self.z[dim] = l;
        let old = self.grams[l].replace(best_gram);
        self.buf_a = cand;
        if let Some(old) = old {
            self.buf_b = old;
        }
        Ok(())
    }

    /// One Gibbs step of `k_dim`, with the Gumbel noise drawn up front as in
    /// [`State::step_z`]. In L1 mode the candidates `E_dim(c)` are walked in one buffer
    /// (`E(c+1) = E(c) ⊙ exp(−|Δ|)`), the group Gram is never formed per candidate
    /// ([`State::loglik_times`]), and only the running winner's `E_dim` is copied.
    fn step_k(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let n = self.n;
        let g = self.z[dim];
        let dims = self.dims_of(g, None);
        let mut base = Self::take_buf(&mut self.buf_base, n);
        self.sum_except_into(Some(g), &mut base);
        let kg = self.n_groups();
        let rest_dims: Vec<usize> = dims.iter().copied().filter(|&x| x != dim).collect();
        let rest_gram = (!rest_dims.is_empty() && self.norm == GroupNorm::L1)
            .then(|| self.group_gram(&rest_dims, None));
        let kd = self.k[dim];
        let lo = kd.saturating_sub(cfg.k_window).max(cfg.k_min);
        let hi = kd.saturating_add(cfg.k_window).min(cfg.k_max);
        let noise: Vec<f64> = (lo..=hi).map(|_| gumbel(rng)).collect();
        // (candidate, perturbed score, log-likelihood) of the running Gumbel-max winner.
        let mut best: Option<(u32, f64, f64)> = None;
        let prior = |c: u32| log_cut_prior(c, cfg.cut_prior_shape, cfg.cut_prior_scale);
        let result = match self.norm {
            GroupNorm::L1 => {
                let mut step = Self::take_buf(&mut self.buf_step, n);
                let mut walk = Self::take_buf(&mut self.buf_a, n);
                let mut best_cache = Self::take_buf(&mut self.buf_b, n);
                self.fill_cache(dim, 1, &mut step);
                for (i, c) in (lo..=hi).enumerate() {
                    if i == 0 {
                        self.fill_cache(dim, c, &mut walk);
                    } else {
                        for cc in 0..n {
                            let s = &step.col_as_slice(cc)[cc..];
                            let w = &mut walk.col_as_slice_mut(cc)[cc..];
                            for r in 0..w.len() {
                                w[r] *= s[r];
                            }
                        }
                    }
                    let ll = match self.cur_ll {
                        Some(cur) if c == kd => {
                            #[cfg(debug_assertions)]
                            check_cached(
                                cur,
                                self.loglik_times(&base, rest_gram.as_ref(), &walk, kg),
                            );
                            cur
                        }
                        _ => self.loglik_times(&base, rest_gram.as_ref(), &walk, kg),
                    };
                    let w = ll + prior(c);
                    if w.is_finite() {
                        let s = w + noise[i];
                        if best.is_none_or(|(_, b, _)| s > b) {
                            best = Some((c, s, ll));
                            copy_lower(&mut best_cache, &walk);
                        }
                    }
                }
                self.buf_step = step;
                self.buf_a = walk;
                best.map(|(c, _, ll)| {
                    // The winner's group Gram, `rest ⊙ E_dim(c)` (or `E_dim(c)` alone).
                    let mut gram = self.grams[g]
                        .take()
                        .filter(|m| m.nrows() == n)
                        .unwrap_or_else(|| Mat::zeros(n, n));
                    match &rest_gram {
                        Some(r) => self.times_cache_into(r, &best_cache, &mut gram),
                        None => copy_lower(&mut gram, &best_cache),
                    }
                    self.grams[g] = Some(gram);
                    self.buf_b = std::mem::replace(&mut self.cache[dim], best_cache);
                    (c, ll)
                })
            }
            GroupNorm::L2 => {
                let mut best_gram = None;
                for (i, c) in (lo..=hi).enumerate() {
                    let gg = self.group_gram(&dims, Some((dim, &self.cache[dim], c)));
                    let ll = match self.cur_ll {
                        Some(cur) if c == kd => {
                            #[cfg(debug_assertions)]
                            check_cached(cur, self.loglik_combo(&base, None, &gg, kg));
                            cur
                        }
                        _ => self.loglik_combo(&base, None, &gg, kg),
                    };
                    let w = ll + prior(c);
                    if w.is_finite() {
                        let s = w + noise[i];
                        if best.is_none_or(|(_, b, _)| s > b) {
                            best = Some((c, s, ll));
                            best_gram = Some(gg);
                        }
                    }
                }
                best.map(|(c, _, ll)| {
                    self.grams[g] = best_gram;
                    (c, ll)
                })
            }
        };
        self.buf_base = base;
        let (c, ll) = result.ok_or_else(|| EboError::Numerical {
            what: "leaf Gibbs step k",
            reason: format!("no cut rate of dimension {dim} has a finite likelihood"),
        })?;
        self.k[dim] = c;
        self.cur_ll = Some(ll);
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

/// Copies the lower triangle of `src` into `dst`.
fn copy_lower(dst: &mut Mat<f64>, src: &Mat<f64>) {
    for c in 0..src.nrows() {
        dst.col_as_slice_mut(c)[c..].copy_from_slice(&src.col_as_slice(c)[c..]);
    }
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
        LeafKernel::ExactLaplace => leaf_gibbs_laplace(x, d, y, z0, k0, cfg, rng),
        LeafKernel::TileCoding | LeafKernel::MondrianGrid => {
            crate::tile::tile_leaf_gibbs(x, d, y, z0, k0, cfg, rng)
        }
    }
}

/// [`leaf_gibbs`] of the exact Laplace back-end (Gram caches of §3.4 "Speed").
fn leaf_gibbs_laplace(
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
    let ModelUnits {
        ys,
        noise_var: noise,
        shift: y_shift,
        scale: y_scale,
    } = model_units(y, cfg.standardize_y, cfg.noise_sd * cfg.noise_sd);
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
        buf_a: Mat::new(),
        buf_b: Mat::new(),
        buf_base: Mat::new(),
        buf_step: Mat::new(),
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
        buf_a: Mat::new(),
        buf_b: Mat::new(),
        buf_base: Mat::new(),
        buf_step: Mat::new(),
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

mod generic;
pub use generic::{leaf_gibbs_with, GenericFit, GroupGrams, LaplaceGrams};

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
