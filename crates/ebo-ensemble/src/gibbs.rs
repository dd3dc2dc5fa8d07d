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
//! Cholesky are factored in parallel (one job each, nested inside the leaf's job), each in its
//! own buffer filled by the sequential arithmetic; the Gumbel-max is then taken in candidate
//! order, so the chain is bit-identical to the sequential one for every thread count. The
//! sampler counts its factorisations ([`LeafFit::chol_flops`]).

use crate::config::{CutCounts, EboConfig, GroupNorm, LeafKernel, NewGroupPrior};
use crate::error::{EboError, Result};
use crate::laplace::{model_units, AdditiveLaplace, LeafGp, ModelUnits, PackedCholesky};
use faer::Mat;
use rand::Rng;
use rand_distr::{Distribution, Gamma, Poisson};
use rayon::prelude::*;
use std::collections::HashMap;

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
struct State {
    n: usize,
    d: usize,
    ys: Vec<f64>,
    noise: f64,
    norm: GroupNorm,
    z: Vec<usize>,
    k: Vec<u32>,
    /// The inputs by dimension (`xcols[d][i] = x_id`).
    xcols: Vec<Vec<f64>>,
    /// L1: `E_d = exp(−k_d|Δ_d|)`; L2: `Δ_d²` (lower triangles).
    cache: Vec<Mat<f64>>,
    /// Spare `n × n` matrices (group Grams that were replaced), reused instead of allocating.
    pool: Vec<Mat<f64>>,
    /// Group Gram per label (`None` for empty labels).
    grams: Vec<Option<Mat<f64>>>,
    /// The candidate covariance and then its factor (packed column-major `n × n`), with the
    /// factoriser and the solve's right-hand side.
    main: Slot,
    /// Extra candidate buffers of the parallel steps (one per candidate of a step: at most
    /// `2W + 1` or the number of labels + 1).
    slots: Vec<Slot>,
    /// Candidates of a step are scored in parallel when `n ≥ par_min_n` and the rayon pool
    /// has more than one thread ([`PAR_CANDIDATES_MIN_N`]; `usize::MAX`: never).
    par_min_n: usize,
    /// Cholesky factorisations done so far (memo hits and the debug builds' cross-checks
    /// excluded), `n³/3` flops each.
    n_chol: usize,
    /// Reusable `n × n` buffers of the steps (candidate Gram / walked `E_d`, running winner,
    /// the sum of the other groups, `exp(−|Δ_d|)`).
    buf_a: Mat<f64>,
    buf_b: Mat<f64>,
    buf_base: Mat<f64>,
    buf_step: Mat<f64>,
    /// The sum of the groups other than `z_dim`'s, formed by the z step of `dim`.
    buf_others: Mat<f64>,
    /// What the z step leaves for the k step of the same dimension when `z_dim` stayed.
    reuse: Option<ZReuse>,
    /// `log p(y)` of the current `(z, k)` once a step has computed it: the candidate equal to
    /// the current state (current label in the z step, `k_d` itself in the k step) reuses it
    /// instead of refactorising an unchanged Gram.
    cur_ll: Option<f64>,
    /// `log p(y)` of every configuration scored so far in this chain, keyed by
    /// [`State::key_with`]: a Gibbs chain on a peaked posterior revisits the same `(z, k)`
    /// (every candidate of a step repeats when the state has not moved since the last visit
    /// of the dimension), and a revisited candidate reuses its likelihood instead of
    /// refactorising the same Gram.
    memo: HashMap<ConfigKey, f64>,
    /// Whether [`State::memo`] is used (tests compare against the chain without it).
    use_memo: bool,
    /// Likelihood requests to the memo and how many it answered (read by the tests).
    #[cfg_attr(not(test), allow(dead_code))]
    memo_stats: (usize, usize),
}

/// A configuration `(z, k)` with `z` relabelled by order of first appearance (the Gram does
/// not depend on the labels' names).
type ConfigKey = (Vec<u16>, Vec<u32>);

impl State {
    /// The state at `(z0, k0)` on the leaf data `x` (row-major `n × d`) with model-unit
    /// observations `ys` and noise variance `noise`: caches and group Grams built.
    fn new(
        x: &[f64],
        d: usize,
        ys: Vec<f64>,
        noise: f64,
        z0: &[usize],
        k0: &[u32],
        cfg: &EboConfig,
    ) -> Self {
        let n = ys.len();
        let mut st = State {
            n,
            d,
            ys,
            noise,
            norm: cfg.group_norm,
            z: z0.to_vec(),
            k: k0.to_vec(),
            xcols: (0..d)
                .map(|dd| (0..n).map(|i| x[i * d + dd]).collect())
                .collect(),
            cache: Vec::new(),
            pool: Vec::new(),
            grams: vec![None; cfg.labels(d)],
            main: Slot::new(n),
            slots: Vec::new(),
            par_min_n: PAR_CANDIDATES_MIN_N,
            n_chol: 0,
            buf_a: Mat::new(),
            buf_b: Mat::new(),
            buf_base: Mat::new(),
            buf_step: Mat::new(),
            buf_others: Mat::new(),
            reuse: None,
            cur_ll: None,
            memo: HashMap::new(),
            use_memo: true,
            memo_stats: (0, 0),
        };
        st.cache = (0..d).map(|dd| st.build_cache(dd, st.k[dd])).collect();
        for l in 0..st.grams.len() {
            let dims = st.dims_of(l, None);
            if !dims.is_empty() {
                st.grams[l] = Some(st.group_gram(&dims, None));
            }
        }
        st
    }

    /// Writes `E_dim(k) = exp(−k |Δ_dim|)` (L1) or `Δ_dim²` (L2) into the lower triangle of
    /// `out`.
    fn fill_cache(&self, dim: usize, k: u32, out: &mut Mat<f64>) {
        let col = &self.xcols[dim];
        let nk = -f64::from(k);
        for (c, &xc) in col.iter().enumerate() {
            let o = &mut out.col_as_slice_mut(c)[c..];
            match self.norm {
                GroupNorm::L1 => {
                    for (o, &xr) in o.iter_mut().zip(&col[c..]) {
                        *o = nk * (xr - xc).abs();
                    }
                    crate::laplace::exp_in_place(o);
                }
                GroupNorm::L2 => {
                    for (o, &xr) in o.iter_mut().zip(&col[c..]) {
                        let a = (xr - xc).abs();
                        *o = a * a;
                    }
                }
            }
        }
    }

    fn build_cache(&self, dim: usize, k: u32) -> Mat<f64> {
        let mut m = Mat::<f64>::zeros(self.n, self.n);
        self.fill_cache(dim, k, &mut m);
        m
    }

    /// A spare `n × n` matrix (contents unspecified).
    fn alloc(&mut self) -> Mat<f64> {
        self.pool
            .pop()
            .unwrap_or_else(|| Mat::zeros(self.n, self.n))
    }

    /// Returns a matrix to the pool.
    fn free(&mut self, m: Option<Mat<f64>>) {
        if let Some(m) = m.filter(|m| m.nrows() == self.n && m.ncols() == self.n) {
            self.pool.push(m);
        }
    }

    /// Group Gram of `dims`, with `(dim, override)` replacing the cache of one dimension.
    fn group_gram(&self, dims: &[usize], over: Option<(usize, &Mat<f64>, u32)>) -> Mat<f64> {
        let mut g = Mat::<f64>::zeros(self.n, self.n);
        self.group_gram_into(dims, over, &mut g);
        g
    }

    /// [`State::group_gram`] written into the lower triangle of `g`: in L1 mode
    /// `1 ⊙ E_{d1} ⊙ E_{d2} ⊙ …` (the leading `1 ⊙` is exact, so the first factor is copied).
    fn group_gram_into(
        &self,
        dims: &[usize],
        over: Option<(usize, &Mat<f64>, u32)>,
        g: &mut Mat<f64>,
    ) {
        let n = self.n;
        let pick = |dd: usize| -> (&Mat<f64>, u32) {
            match over {
                Some((o, m, kk)) if o == dd => (m, kk),
                _ => (&self.cache[dd], self.k[dd]),
            }
        };
        match self.norm {
            GroupNorm::L1 => {
                match dims.split_first() {
                    None => (0..n).for_each(|c| g.col_as_slice_mut(c)[c..].fill(1.0)),
                    Some((&first, _)) => copy_lower(g, pick(first).0),
                }
                for &dd in dims.iter().skip(1) {
                    let (e, _) = pick(dd);
                    for c in 0..n {
                        let o = &mut g.col_as_slice_mut(c)[c..];
                        for (o, &v) in o.iter_mut().zip(&e.col_as_slice(c)[c..]) {
                            *o *= v;
                        }
                    }
                }
            }
            GroupNorm::L2 => {
                (0..n).for_each(|c| g.col_as_slice_mut(c)[c..].fill(0.0));
                for &dd in dims {
                    let (q, kk) = pick(dd);
                    let k2 = f64::from(kk) * f64::from(kk);
                    for c in 0..n {
                        let o = &mut g.col_as_slice_mut(c)[c..];
                        for (o, &v) in o.iter_mut().zip(&q.col_as_slice(c)[c..]) {
                            *o += k2 * v;
                        }
                    }
                }
                for c in 0..n {
                    let o = &mut g.col_as_slice_mut(c)[c..];
                    o.iter_mut().for_each(|v| *v = -v.sqrt());
                    crate::laplace::exp_in_place(o);
                }
            }
        }
    }

    /// The memo key of the current state with `z_{dim} = label` (`zo`) and/or
    /// `k_{dim} = c` (`ko`) substituted.
    fn key_with(&self, zo: Option<(usize, usize)>, ko: Option<(usize, u32)>) -> ConfigKey {
        let mut names = vec![u16::MAX; self.grams.len()];
        let mut next = 0u16;
        let z = (0..self.d)
            .map(|dd| {
                let l = match zo {
                    Some((o, l)) if o == dd => l,
                    _ => self.z[dd],
                };
                if names[l] == u16::MAX {
                    names[l] = next;
                    next += 1;
                }
                names[l]
            })
            .collect();
        let k = (0..self.d)
            .map(|dd| match ko {
                Some((o, c)) if o == dd => c,
                _ => self.k[dd],
            })
            .collect();
        (z, k)
    }

    /// The memoised likelihood of `key` (counted in [`State::memo_stats`]).
    fn recall(&mut self, key: &ConfigKey) -> Option<f64> {
        if !self.use_memo {
            return None;
        }
        self.memo_stats.0 += 1;
        let v = self.memo.get(key).copied();
        if v.is_some() {
            self.memo_stats.1 += 1;
        }
        v
    }

    /// Stores the likelihood of `key` in [`State::memo`].
    fn remember(&mut self, key: ConfigKey, ll: f64) {
        if self.use_memo {
            self.memo.insert(key, ll);
        }
    }

    fn dims_of(&self, label: usize, without: Option<usize>) -> Vec<usize> {
        (0..self.d)
            .filter(|&dd| self.z[dd] == label && Some(dd) != without)
            .collect()
    }

    /// `log p(y)` of `(sum of group Grams)/kg + σ² I`; `−∞` if not positive definite.
    fn loglik(&mut self, sum: &Mat<f64>, kg: usize) -> f64 {
        fill_scaled(&mut self.main, self.noise, sum, kg);
        self.loglik_of_work()
    }

    /// `log p(y)` of the covariance in `work`'s lower triangle (−∞ when it is not positive
    /// definite).
    fn loglik_of_work(&mut self) -> f64 {
        self.n_chol += 1;
        self.main.loglik(&self.ys)
    }

    /// `f(self)` without counting its factorisations in [`State::n_chol`] (the debug
    /// builds' cross-checks of reused likelihoods).
    #[cfg(debug_assertions)]
    fn uncounted(&mut self, f: impl FnOnce(&mut Self) -> f64) -> f64 {
        let before = self.n_chol;
        let v = f(self);
        self.n_chol = before;
        v
    }

    /// How many candidates a step scores at once: the rayon pool's threads when
    /// `n ≥ par_min_n` (1: the sequential path).
    fn par_width(&self) -> usize {
        if self.n >= self.par_min_n {
            rayon::current_num_threads().max(1)
        } else {
            1
        }
    }

    /// Makes sure there are `width` candidate slots.
    fn ensure_slots(&mut self, width: usize) {
        while self.slots.len() < width {
            self.slots.push(Slot::new(self.n));
        }
    }

    /// Factors the first `m` slots in parallel (each its own rayon job) and writes their
    /// log-likelihoods to `lls[idx[j]]`; clears `idx`.
    fn flush_slots(&mut self, idx: &mut Vec<usize>, lls: &mut [Option<f64>]) {
        let m = idx.len();
        if m == 0 {
            return;
        }
        let ys = &self.ys;
        let out: Vec<f64> = self.slots[..m]
            .par_iter_mut()
            .with_max_len(1)
            .map(|s| s.loglik(ys))
            .collect();
        self.n_chol += m;
        for (&i, v) in idx.iter().zip(out) {
            lls[i] = Some(v);
        }
        idx.clear();
    }

    /// `log p(y)` of `(base − minus + plus)/kg + σ² I` without forming the sum.
    fn loglik_combo(
        &mut self,
        base: &Mat<f64>,
        minus: Option<&Mat<f64>>,
        plus: &Mat<f64>,
        kg: usize,
    ) -> f64 {
        fill_combo(&mut self.main, self.noise, base, minus, plus, kg);
        self.loglik_of_work()
    }

    /// `log p(y)` of `(base − g + g ⊙ e)/kg + σ² I` without forming `g ⊙ e`: moving a
    /// dimension with cache `e` into the group with Gram `g` in L1 mode (the same
    /// floating-point operations as [`State::times_cache_into`] then
    /// [`State::loglik_combo`]).
    fn loglik_moved(&mut self, base: &Mat<f64>, g: &Mat<f64>, e: &Mat<f64>, kg: usize) -> f64 {
        fill_moved(&mut self.main, self.noise, base, g, e, kg);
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
        let mut first = true;
        for (l, g) in self.grams.iter().enumerate() {
            if Some(l) == skip {
                continue;
            }
            if let Some(g) = g {
                // `0 + g` is exact: the first Gram is copied.
                if first {
                    copy_lower(out, g);
                    first = false;
                } else {
                    add_lower(out, g);
                }
            }
        }
        if first {
            (0..self.n).for_each(|c| out.col_as_slice_mut(c)[c..].fill(0.0));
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
        fill_times(&mut self.main, self.noise, base, rest, e, kg);
        self.loglik_of_work()
    }

    fn n_groups(&self) -> usize {
        self.grams.iter().filter(|g| g.is_some()).count()
    }

    /// Takes a reusable `n × n` buffer out of `slot` (one from `pool`, or a fresh one, if it
    /// is missing; contents unspecified).
    fn take_buf(slot: &mut Mat<f64>, pool: &mut Vec<Mat<f64>>, n: usize) -> Mat<f64> {
        let m = std::mem::replace(slot, Mat::new());
        if m.nrows() == n && m.ncols() == n {
            m
        } else {
            pool.pop().unwrap_or_else(|| Mat::zeros(n, n))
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
        self.reuse = None;
        let rest_a = self.dims_of(a, Some(dim));
        let gram_a_minus = (!rest_a.is_empty()).then(|| {
            let mut g = self.alloc();
            self.group_gram_into(&rest_a, None, &mut g);
            g
        });
        // others = every group but `a` (the k step of `dim` reuses it when `z_dim` stays);
        // base = every group with `dim` removed = others + (a without dim).
        let mut others = Self::take_buf(&mut self.buf_others, &mut self.pool, n);
        self.sum_except_into(Some(a), &mut others);
        let mut base = Self::take_buf(&mut self.buf_base, &mut self.pool, n);
        if let Some(g) = &gram_a_minus {
            sum_lower_into(&mut base, &others, g);
        }
        let base_ref = if gram_a_minus.is_some() {
            &base
        } else {
            &others
        };
        let ZCandidates {
            counts,
            kg_minus,
            labels,
            empty,
        } = z_candidates(&self.z, dim, m_labels, cfg.dim_limit);
        let noise: Vec<f64> = (0..labels.len() + usize::from(empty.is_some()))
            .map(|_| gumbel(rng))
            .collect();
        // L1: the cache of `dim` is moved out for the step (the likelihoods borrow `self`).
        let l1 = self.norm == GroupNorm::L1;
        let e_dim = if l1 {
            std::mem::replace(&mut self.cache[dim], Mat::new())
        } else {
            Mat::new()
        };
        // L2 mode forms every candidate Gram and keeps the running winner's; L1 mode scores
        // `(base − G_l + G_l ⊙ E_dim)/K_g` without forming it and builds the winner's at the end.
        let mut cand = Self::take_buf(&mut self.buf_a, &mut self.pool, n);
        let mut best_gram = Self::take_buf(&mut self.buf_b, &mut self.pool, n);
        // (label, perturbed score, log-likelihood) of the running Gumbel-max winner.
        let mut best: Option<(usize, f64, f64)> = None;
        let mut offer = |l: usize, w: f64, ll: f64, g: f64| -> bool {
            if w.is_finite() {
                let s = w + g;
                if best.is_none_or(|(_, b, _)| s > b) {
                    best = Some((l, s, ll));
                    return true;
                }
            }
            false
        };
        let width = if l1 { self.par_width() } else { 1 };
        let new_prior = match cfg.new_group_prior {
            NewGroupPrior::Collapsed => cfg.alpha.ln() + ((m_labels - kg_minus) as f64).ln(),
            NewGroupPrior::Single => cfg.alpha.ln(),
        };
        if width > 1 {
            // Parallel L1 path (§3.11): the candidates the memo cannot answer are written into
            // their own slots by the sequential path's arithmetic and factored together (one
            // rayon job each: no barrier inside the step for a descheduled thread to hold up);
            // then every candidate is stored and offered in candidate order, so that the chain
            // is the sequential one bit for bit (the keys of one step are distinct, so looking
            // them all up before storing any changes no answer).
            let n_cands = labels.len() + usize::from(empty.is_some());
            self.ensure_slots(n_cands);
            let mut keys = Vec::with_capacity(n_cands);
            let mut lls: Vec<Option<f64>> = Vec::with_capacity(n_cands);
            let mut queued: Vec<usize> = Vec::with_capacity(n_cands);
            for i in 0..n_cands {
                let label = labels.get(i).copied().or(empty).expect("candidate");
                let key = self.key_with(Some((dim, label)), None);
                let cached = match self.cur_ll {
                    Some(cur) if i < labels.len() && label == a => Some(cur),
                    Some(cur) if i == labels.len() && counts[a] == 0 => Some(cur),
                    _ => self.recall(&key),
                };
                keys.push(key);
                lls.push(cached);
                match cached {
                    Some(_cur) => {
                        #[cfg(debug_assertions)]
                        {
                            let taken = (i < labels.len() && label != a)
                                .then(|| self.grams[label].take())
                                .flatten();
                            let joined = if i == labels.len() {
                                None
                            } else if label == a {
                                gram_a_minus.as_ref()
                            } else {
                                taken.as_ref()
                            };
                            let fresh = match joined {
                                Some(g) => self
                                    .uncounted(|s| s.loglik_moved(base_ref, g, &e_dim, kg_minus)),
                                None => self.uncounted(|s| {
                                    s.loglik_times(base_ref, None, &e_dim, kg_minus + 1)
                                }),
                            };
                            if taken.is_some() {
                                self.grams[label] = taken;
                            }
                            check_cached(_cur, fresh);
                        }
                    }
                    None => {
                        // The Gram `dim` joins (`None`: the empty label,
                        // `(base + E_dim)/(K_g + 1)`); a non-empty candidate group has one.
                        let joined = (i < labels.len()).then(|| {
                            if label == a {
                                gram_a_minus.as_ref().expect("a without dim is non-empty")
                            } else {
                                self.grams[label].as_ref().expect("non-empty group")
                            }
                        });
                        let slot = &mut self.slots[queued.len()];
                        match joined {
                            Some(g) => fill_moved(slot, self.noise, base_ref, g, &e_dim, kg_minus),
                            None => {
                                fill_times(slot, self.noise, base_ref, None, &e_dim, kg_minus + 1)
                            }
                        }
                        queued.push(i);
                    }
                }
            }
            self.flush_slots(&mut queued, &mut lls);
            for (i, (key, ll)) in keys.into_iter().zip(lls).enumerate() {
                let ll = ll.expect("every candidate scored");
                self.remember(key, ll);
                match labels.get(i) {
                    Some(&l) => {
                        offer(l, ll + (counts[l] as f64 + cfg.alpha).ln(), ll, noise[i]);
                    }
                    None => {
                        offer(empty.expect("empty label"), ll + new_prior, ll, noise[i]);
                    }
                }
            }
        } else {
            for (i, &l) in labels.iter().enumerate() {
                let taken = if l == a { None } else { self.grams[l].take() };
                let old = if l == a {
                    gram_a_minus.as_ref()
                } else {
                    taken.as_ref()
                };
                let key = self.key_with(Some((dim, l)), None);
                let cached = match self.cur_ll {
                    // Moving `dim` back to its own group is the current state.
                    Some(cur) if l == a => Some(cur),
                    _ => self.recall(&key),
                };
                let ll = match (self.norm, old) {
                    (GroupNorm::L1, Some(g)) => match cached {
                        Some(cur) => {
                            #[cfg(debug_assertions)]
                            check_cached(
                                cur,
                                self.uncounted(|s| s.loglik_moved(base_ref, g, &e_dim, kg_minus)),
                            );
                            cur
                        }
                        None => self.loglik_moved(base_ref, g, &e_dim, kg_minus),
                    },
                    _ => {
                        let mut dims = self.dims_of(l, Some(dim));
                        dims.push(dim);
                        self.group_gram_into(&dims, None, &mut cand);
                        match cached {
                            Some(cur) => cur,
                            None => self.loglik_combo(base_ref, old, &cand, kg_minus),
                        }
                    }
                };
                if l != a {
                    self.grams[l] = taken;
                }
                self.remember(key, ll);
                let w = ll + (counts[l] as f64 + cfg.alpha).ln();
                if offer(l, w, ll, noise[i]) && self.norm == GroupNorm::L2 {
                    std::mem::swap(&mut cand, &mut best_gram);
                }
            }
            if let Some(empty) = empty {
                let key = self.key_with(Some((dim, empty)), None);
                let cached = match self.cur_ll {
                    // `dim` alone in its group: a new group is the current state (labels are
                    // exchangeable).
                    Some(cur) if counts[a] == 0 => Some(cur),
                    _ => self.recall(&key),
                };
                let ll = match self.norm {
                    // `1 ⊙ E_dim` is `E_dim`: `(base + E_dim)/K_g`.
                    GroupNorm::L1 => match cached {
                        Some(cur) => {
                            #[cfg(debug_assertions)]
                            check_cached(
                                cur,
                                self.uncounted(|s| {
                                    s.loglik_times(base_ref, None, &e_dim, kg_minus + 1)
                                }),
                            );
                            cur
                        }
                        None => self.loglik_times(base_ref, None, &e_dim, kg_minus + 1),
                    },
                    GroupNorm::L2 => {
                        self.group_gram_into(&[dim], None, &mut cand);
                        match cached {
                            Some(cur) => cur,
                            None => self.loglik_combo(base_ref, None, &cand, kg_minus + 1),
                        }
                    }
                };
                self.remember(key, ll);
                if offer(empty, ll + new_prior, ll, noise[labels.len()])
                    && self.norm == GroupNorm::L2
                {
                    std::mem::swap(&mut cand, &mut best_gram);
                }
            }
        }
        self.buf_base = base;
        self.buf_a = cand;
        let Some((l, _, ll)) = best else {
            if l1 {
                self.cache[dim] = e_dim;
            }
            self.buf_others = others;
            self.buf_b = best_gram;
            return Err(EboError::Numerical {
                what: "leaf Gibbs step z",
                reason: format!("no candidate label of dimension {dim} has a finite likelihood"),
            });
        };
        if l1 {
            // The winner's Gram, formed exactly as the candidate was scored (an empty label,
            // possibly `a` itself when `dim` was alone, gets `E_dim`).
            let src = if l == a {
                gram_a_minus.as_ref()
            } else {
                self.grams[l].as_ref()
            };
            match src {
                Some(g) => self.times_cache_into(g, &e_dim, &mut best_gram),
                None => copy_lower(&mut best_gram, &e_dim),
            }
            self.cache[dim] = e_dim;
        }
        self.buf_others = others;
        self.cur_ll = Some(ll);
        let full_a = self.grams[a].take();
        self.free(full_a);
        self.z[dim] = l;
        if l == a {
            self.grams[a] = Some(best_gram);
            self.reuse = Some(ZReuse {
                dim,
                rest: gram_a_minus,
            });
        } else {
            self.grams[a] = gram_a_minus;
            let old = self.grams[l].replace(best_gram);
            self.free(old);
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
        // When the z step of `dim` kept its group, the sum of the other groups and the group
        // without `dim` are the ones it formed (same Grams, same order of summation).
        let reuse = match self.reuse.take() {
            Some(r) if r.dim == dim => Some(r.rest),
            other => {
                if let Some(r) = other {
                    self.free(r.rest);
                }
                None
            }
        };
        let reuse_base = reuse.is_some();
        let base = match reuse {
            Some(_) => Self::take_buf(&mut self.buf_others, &mut self.pool, n),
            None => {
                let mut b = Self::take_buf(&mut self.buf_base, &mut self.pool, n);
                self.sum_except_into(Some(g), &mut b);
                b
            }
        };
        let kg = self.n_groups();
        let rest_dims: Vec<usize> = dims.iter().copied().filter(|&x| x != dim).collect();
        let rest_gram = match reuse {
            Some(rest) if self.norm == GroupNorm::L1 => rest,
            other => {
                self.free(other.flatten());
                (!rest_dims.is_empty() && self.norm == GroupNorm::L1).then(|| {
                    let mut g = self.alloc();
                    self.group_gram_into(&rest_dims, None, &mut g);
                    g
                })
            }
        };
        let kd = self.k[dim];
        let lo = kd.saturating_sub(cfg.k_window).max(cfg.k_min);
        let hi = kd.saturating_add(cfg.k_window).min(cfg.k_max);
        let noise: Vec<f64> = (lo..=hi).map(|_| gumbel(rng)).collect();
        // (candidate, perturbed score, log-likelihood) of the running Gumbel-max winner.
        let mut best: Option<(u32, f64, f64)> = None;
        let prior = |c: u32| log_cut_prior(c, cfg.cut_prior_shape, cfg.cut_prior_scale);
        let result = match self.norm {
            GroupNorm::L1 => {
                let mut step = Self::take_buf(&mut self.buf_step, &mut self.pool, n);
                let mut walk = Self::take_buf(&mut self.buf_a, &mut self.pool, n);
                let mut best_cache = Self::take_buf(&mut self.buf_b, &mut self.pool, n);
                self.fill_cache(dim, 1, &mut step);
                let width = self.par_width();
                if width > 1 {
                    // Parallel path (§3.11): the walk stays sequential; each candidate the
                    // memo cannot answer gets its covariance written into a slot by the
                    // sequential arithmetic, the slots are factored together at the end of the
                    // window (one rayon job each), and the candidates are stored and offered in
                    // window order as soon as all before them are scored. The winner's `E_dim`
                    // is copied from the walk when it is the current candidate, else re-walked
                    // (the same products in the same order): the chain is the sequential one
                    // bit for bit.
                    let cands: Vec<u32> = (lo..=hi).collect();
                    let last = cands.len() - 1;
                    self.ensure_slots(cands.len());
                    let mut keys: Vec<ConfigKey> = Vec::with_capacity(cands.len());
                    let mut lls: Vec<Option<f64>> = Vec::with_capacity(cands.len());
                    let mut queued: Vec<usize> = Vec::with_capacity(cands.len());
                    let (mut next, mut in_cache) = (0usize, false);
                    for (i, &c) in cands.iter().enumerate() {
                        if i == 0 {
                            self.fill_cache(dim, c, &mut walk);
                        } else {
                            walk_step(&mut walk, &step);
                        }
                        let key = self.key_with(None, Some((dim, c)));
                        let cached = match self.cur_ll {
                            Some(cur) if c == kd => Some(cur),
                            _ => self.recall(&key),
                        };
                        keys.push(key);
                        lls.push(cached);
                        match cached {
                            Some(_cur) => {
                                #[cfg(debug_assertions)]
                                check_cached(
                                    _cur,
                                    self.uncounted(|s| {
                                        s.loglik_times(&base, rest_gram.as_ref(), &walk, kg)
                                    }),
                                );
                            }
                            None => {
                                let slot = &mut self.slots[queued.len()];
                                fill_times(slot, self.noise, &base, rest_gram.as_ref(), &walk, kg);
                                queued.push(i);
                            }
                        }
                        if i == last {
                            self.flush_slots(&mut queued, &mut lls);
                        }
                        if queued.is_empty() {
                            while next <= i {
                                let ll = lls[next].expect("scored");
                                self.remember(std::mem::take(&mut keys[next]), ll);
                                let w = ll + prior(cands[next]);
                                if w.is_finite() {
                                    let s = w + noise[next];
                                    if best.is_none_or(|(_, b, _)| s > b) {
                                        best = Some((cands[next], s, ll));
                                        in_cache = next == i;
                                        if in_cache {
                                            copy_lower(&mut best_cache, &walk);
                                        }
                                    }
                                }
                                next += 1;
                            }
                        }
                    }
                    if let Some((cw, _, _)) = best.filter(|_| !in_cache) {
                        self.fill_cache(dim, lo, &mut best_cache);
                        for _ in lo..cw {
                            walk_step(&mut best_cache, &step);
                        }
                    }
                } else {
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
                        let key = self.key_with(None, Some((dim, c)));
                        let cached = match self.cur_ll {
                            Some(cur) if c == kd => Some(cur),
                            _ => self.recall(&key),
                        };
                        let ll = match cached {
                            Some(cur) => {
                                #[cfg(debug_assertions)]
                                check_cached(
                                    cur,
                                    self.uncounted(|s| {
                                        s.loglik_times(&base, rest_gram.as_ref(), &walk, kg)
                                    }),
                                );
                                cur
                            }
                            None => self.loglik_times(&base, rest_gram.as_ref(), &walk, kg),
                        };
                        self.remember(key, ll);
                        let w = ll + prior(c);
                        if w.is_finite() {
                            let s = w + noise[i];
                            if best.is_none_or(|(_, b, _)| s > b) {
                                best = Some((c, s, ll));
                                copy_lower(&mut best_cache, &walk);
                            }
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
                // Candidates are formed in `cand` and the running winner's Gram kept in
                // `best_gram` (swapped, no allocation); `k_dim` itself, when its likelihood is
                // known, keeps the current group Gram (the same `group_gram_into` of the same
                // dims and caches).
                let mut cand = Self::take_buf(&mut self.buf_a, &mut self.pool, n);
                let mut best_gram = Self::take_buf(&mut self.buf_b, &mut self.pool, n);
                let mut formed_best = false;
                for (i, c) in (lo..=hi).enumerate() {
                    let (ll, formed) = match self.cur_ll {
                        Some(cur) if c == kd => {
                            #[cfg(debug_assertions)]
                            {
                                let cur_gram = self.grams[g].take().expect("group Gram");
                                check_cached(
                                    cur,
                                    self.uncounted(|s| s.loglik_combo(&base, None, &cur_gram, kg)),
                                );
                                self.grams[g] = Some(cur_gram);
                            }
                            (cur, false)
                        }
                        _ => {
                            self.group_gram_into(
                                &dims,
                                Some((dim, &self.cache[dim], c)),
                                &mut cand,
                            );
                            let key = self.key_with(None, Some((dim, c)));
                            let ll = match self.recall(&key) {
                                Some(cur) => {
                                    #[cfg(debug_assertions)]
                                    check_cached(
                                        cur,
                                        self.uncounted(|s| s.loglik_combo(&base, None, &cand, kg)),
                                    );
                                    cur
                                }
                                None => self.loglik_combo(&base, None, &cand, kg),
                            };
                            self.remember(key, ll);
                            (ll, true)
                        }
                    };
                    let w = ll + prior(c);
                    if w.is_finite() {
                        let s = w + noise[i];
                        if best.is_none_or(|(_, b, _)| s > b) {
                            best = Some((c, s, ll));
                            formed_best = formed;
                            if formed {
                                std::mem::swap(&mut cand, &mut best_gram);
                            }
                        }
                    }
                }
                self.buf_a = cand;
                if best.is_some() && formed_best {
                    let old = self.grams[g].replace(best_gram);
                    self.buf_b = old.unwrap_or_else(Mat::new);
                } else {
                    self.buf_b = best_gram;
                }
                best.map(|(c, _, ll)| (c, ll))
            }
        };
        if reuse_base {
            self.buf_others = base;
        } else {
            self.buf_base = base;
        }
        self.free(rest_gram);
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

/// The z step's leftovers for the k step of the same dimension (its group unchanged): the
/// Gram of the group without the dimension (`None` when it is alone).
struct ZReuse {
    dim: usize,
    rest: Option<Mat<f64>>,
}

/// `dst = a + b` on the lower triangles.
fn sum_lower_into(dst: &mut Mat<f64>, a: &Mat<f64>, b: &Mat<f64>) {
    for c in 0..a.nrows() {
        let d = &mut dst.col_as_slice_mut(c)[c..];
        let (x, y) = (&a.col_as_slice(c)[c..], &b.col_as_slice(c)[c..]);
        for i in 0..d.len() {
            d[i] = x[i] + y[i];
        }
    }
}

/// Adds the lower triangle of `src` to that of `dst`.
fn add_lower(dst: &mut Mat<f64>, src: &Mat<f64>) {
    for c in 0..src.nrows() {
        let d = &mut dst.col_as_slice_mut(c)[c..];
        for (d, &s) in d.iter_mut().zip(&src.col_as_slice(c)[c..]) {
            *d += s;
        }
    }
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

/// One candidate's buffers: its covariance and then its factor (packed column-major `n × n`,
/// [`PackedCholesky`] layout), the factoriser and the solve's right-hand side.
struct Slot {
    work: Vec<f64>,
    rhs: Vec<f64>,
    chol: PackedCholesky,
}

impl Slot {
    fn new(n: usize) -> Self {
        let chol = PackedCholesky::new(n);
        Self {
            work: chol.buffer(),
            rhs: vec![0.0; n],
            chol,
        }
    }

    /// `log p(y)` (§1.1) of the covariance in `work`'s lower triangle (−∞ when it is not
    /// positive definite); `work` then holds its factor.
    fn loglik(&mut self, ys: &[f64]) -> f64 {
        if !self.chol.factor(&mut self.work) {
            return f64::NEG_INFINITY;
        }
        self.chol.loglik(&self.work, ys, &mut self.rhs)
    }
}

/// Writes the lower triangle of `work` column by column: `col(c, 1/kg, w)` fills column `c`'s
/// entries from the diagonal down (`w[0]` is the diagonal), then `σ²` is added to the
/// diagonal. The `fill_*` helpers below are its column bodies, shared by the sequential and
/// the parallel candidate paths so that both do the same arithmetic.
fn fill_lower(
    slot: &mut Slot,
    noise: f64,
    n: usize,
    kg: usize,
    mut col: impl FnMut(usize, f64, &mut [f64]),
) {
    let inv = 1.0 / kg as f64;
    let ld = slot.chol.ld();
    for c in 0..n {
        let w = &mut slot.work[c * ld + c..c * ld + n];
        col(c, inv, w);
        w[0] += noise;
    }
}

/// `work = sum/kg + σ² I` (lower triangle).
fn fill_scaled(slot: &mut Slot, noise: f64, sum: &Mat<f64>, kg: usize) {
    fill_lower(slot, noise, sum.nrows(), kg, |c, inv, w| {
        for (w, &s) in w.iter_mut().zip(&sum.col_as_slice(c)[c..]) {
            *w = s * inv;
        }
    });
}

/// `work = (base − minus + plus)/kg + σ² I` (lower triangle; no `minus`: `base + plus`).
fn fill_combo(
    slot: &mut Slot,
    noise: f64,
    base: &Mat<f64>,
    minus: Option<&Mat<f64>>,
    plus: &Mat<f64>,
    kg: usize,
) {
    fill_lower(slot, noise, base.nrows(), kg, |c, inv, w| {
        let (b, p) = (&base.col_as_slice(c)[c..], &plus.col_as_slice(c)[c..]);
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
    });
}

/// `work = (base − g + g ⊙ e)/kg + σ² I` (lower triangle): a dimension with cache `e` moved
/// into the group with Gram `g` (L1).
fn fill_moved(slot: &mut Slot, noise: f64, base: &Mat<f64>, g: &Mat<f64>, e: &Mat<f64>, kg: usize) {
    fill_lower(slot, noise, base.nrows(), kg, |c, inv, w| {
        let (b, gc, ec) = (
            &base.col_as_slice(c)[c..],
            &g.col_as_slice(c)[c..],
            &e.col_as_slice(c)[c..],
        );
        for i in 0..w.len() {
            w[i] = (b[i] - gc[i] + gc[i] * ec[i]) * inv;
        }
    });
}

/// `work = (base + rest ⊙ e)/kg + σ² I` (lower triangle; no `rest`: `base + e`).
fn fill_times(
    slot: &mut Slot,
    noise: f64,
    base: &Mat<f64>,
    rest: Option<&Mat<f64>>,
    e: &Mat<f64>,
    kg: usize,
) {
    fill_lower(slot, noise, base.nrows(), kg, |c, inv, w| {
        let (b, ec) = (&base.col_as_slice(c)[c..], &e.col_as_slice(c)[c..]);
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
    });
}

/// `w[r] *= s[r]` on the lower triangles: one step `E(c+1) = E(c) ⊙ exp(−|Δ|)` of the k
/// step's walk.
fn walk_step(walk: &mut Mat<f64>, step: &Mat<f64>) {
    for cc in 0..walk.nrows() {
        let s = &step.col_as_slice(cc)[cc..];
        let w = &mut walk.col_as_slice_mut(cc)[cc..];
        for r in 0..w.len() {
            w[r] *= s[r];
        }
    }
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
        st.main.chol.to_mat(&st.main.work),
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
