//! The leaf sampler's chain state (ch. 8 §3.4): the grouping and cut rates, the per-dimension
//! caches and group Grams of §3.4 "Speed", the spare buffers, the likelihood memo, and the
//! candidate slots with their scoring queue ([`Scoring`]), through which both steps
//! ([`super::steps`]) score every candidate: one slot factored as soon as it is filled, or on a
//! parallel pool all the step's slots factored together (§3.11).

use super::fill::{add_lower, copy_lower, fill_scaled, Slot};
use super::PAR_CANDIDATES_MIN_N;
use crate::config::{EboConfig, GroupNorm};
use faer::Mat;
use rayon::prelude::*;
use std::collections::HashMap;

/// The leaf sampler's state and caches.
pub(super) struct State {
    pub(super) n: usize,
    pub(super) d: usize,
    pub(super) ys: Vec<f64>,
    pub(super) noise: f64,
    pub(super) norm: GroupNorm,
    pub(super) z: Vec<usize>,
    pub(super) k: Vec<u32>,
    /// The inputs by dimension (`xcols[d][i] = x_id`).
    pub(super) xcols: Vec<Vec<f64>>,
    /// L1: `E_d = exp(−k_d|Δ_d|)`; L2: `Δ_d²` (lower triangles).
    pub(super) cache: Vec<Mat<f64>>,
    /// Spare `n × n` matrices (group Grams that were replaced), reused instead of allocating.
    pub(super) pool: Vec<Mat<f64>>,
    /// Group Gram per label (`None` for empty labels).
    pub(super) grams: Vec<Option<Mat<f64>>>,
    /// Candidate buffers: one, or on a parallel pool one per candidate of a step (at most
    /// `2W + 1` or the number of labels + 1); the first one also holds the final fit's factor.
    pub(super) slots: Vec<Slot>,
    /// Candidates of a step are scored in parallel when `n ≥ par_min_n` and the rayon pool
    /// has more than one thread ([`PAR_CANDIDATES_MIN_N`]; `usize::MAX`: never).
    pub(super) par_min_n: usize,
    /// Cholesky factorisations done so far (memo hits and the debug builds' cross-checks
    /// excluded), `n³/3` flops each.
    pub(super) n_chol: usize,
    /// Reusable `n × n` buffers of the steps (candidate Gram / walked `E_d`, running winner,
    /// the sum of the other groups, `exp(−|Δ_d|)`).
    pub(super) buf_a: Mat<f64>,
    pub(super) buf_b: Mat<f64>,
    pub(super) buf_base: Mat<f64>,
    pub(super) buf_step: Mat<f64>,
    /// The sum of the groups other than `z_dim`'s, formed by the z step of `dim`.
    pub(super) buf_others: Mat<f64>,
    /// What the z step leaves for the k step of the same dimension when `z_dim` stayed.
    pub(super) reuse: Option<ZReuse>,
    /// `log p(y)` of the current `(z, k)` once a step has computed it: the candidate equal to
    /// the current state (current label in the z step, `k_d` itself in the k step) reuses it
    /// instead of refactorising an unchanged Gram.
    pub(super) cur_ll: Option<f64>,
    /// `log p(y)` of every configuration scored so far in this chain, keyed by
    /// [`State::key_with`]: a Gibbs chain on a peaked posterior revisits the same `(z, k)`
    /// (every candidate of a step repeats when the state has not moved since the last visit
    /// of the dimension), and a revisited candidate reuses its likelihood instead of
    /// refactorising the same Gram.
    pub(super) memo: HashMap<ConfigKey, f64>,
    /// Whether [`State::memo`] is used (tests compare against the chain without it).
    pub(super) use_memo: bool,
    /// Likelihood requests to the memo and how many it answered (read by the tests).
    #[cfg_attr(not(test), allow(dead_code))]
    pub(super) memo_stats: (usize, usize),
}

/// A configuration `(z, k)` with `z` relabelled by order of first appearance (the Gram does
/// not depend on the labels' names).
pub(super) type ConfigKey = (Vec<u16>, Vec<u32>);

/// The z step's leftovers for the k step of the same dimension (its group unchanged): the
/// Gram of the group without the dimension (`None` when it is alone).
pub(super) struct ZReuse {
    pub(super) dim: usize,
    pub(super) rest: Option<Mat<f64>>,
}

/// The candidates of one step being scored (ch. 8 §3.11), in candidate order: their memo keys,
/// their likelihoods once known, the ones whose covariance waits in a slot, and the next one
/// to hand to the step's Gumbel-max.
pub(super) struct Scoring {
    keys: Vec<ConfigKey>,
    lls: Vec<Option<f64>>,
    queued: Vec<usize>,
    next: usize,
    n_cands: usize,
    /// How many filled slots are factored together: every candidate of the step on a parallel
    /// pool (one rayon job each, no barrier inside the step for a descheduled thread to hold
    /// up), else 1 (each candidate factored as soon as it is filled, always in the first slot).
    batch: usize,
}

impl Scoring {
    /// The slot the next candidate's covariance goes into (a free one: the slots before it
    /// wait to be factored).
    pub(super) fn free_slot(&self) -> usize {
        self.queued.len()
    }
}

impl State {
    /// The state at `(z0, k0)` on the leaf data `x` (row-major `n × d`) with model-unit
    /// observations `ys` and noise variance `noise`: caches and group Grams built.
    pub(super) fn new(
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
            slots: vec![Slot::new(n)],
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
    pub(super) fn fill_cache(&self, dim: usize, k: u32, out: &mut Mat<f64>) {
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
    pub(super) fn alloc(&mut self) -> Mat<f64> {
        self.pool
            .pop()
            .unwrap_or_else(|| Mat::zeros(self.n, self.n))
    }

    /// Returns a matrix to the pool.
    pub(super) fn free(&mut self, m: Option<Mat<f64>>) {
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
    pub(super) fn group_gram_into(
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
    pub(super) fn key_with(
        &self,
        zo: Option<(usize, usize)>,
        ko: Option<(usize, u32)>,
    ) -> ConfigKey {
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
    pub(super) fn recall(&mut self, key: &ConfigKey) -> Option<f64> {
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
    pub(super) fn remember(&mut self, key: ConfigKey, ll: f64) {
        if self.use_memo {
            self.memo.insert(key, ll);
        }
    }

    pub(super) fn dims_of(&self, label: usize, without: Option<usize>) -> Vec<usize> {
        (0..self.d)
            .filter(|&dd| self.z[dd] == label && Some(dd) != without)
            .collect()
    }

    /// How many candidates a step scores at once: the rayon pool's threads when
    /// `n ≥ par_min_n` (1: the sequential path).
    pub(super) fn par_width(&self) -> usize {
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

    /// Starts the scoring of a step's `n_cands` candidates: all of them queued before they are
    /// factored together when `parallel` (the L1 steps) and the pool allows
    /// ([`State::par_width`]), else one at a time; either way the same fills, factorisations and
    /// Gumbel-max in candidate order, so the chain is the same bit for bit.
    pub(super) fn start_scoring(&mut self, n_cands: usize, parallel: bool) -> Scoring {
        let batch = if parallel && self.par_width() > 1 {
            n_cands
        } else {
            1
        };
        self.ensure_slots(batch);
        Scoring {
            keys: Vec::with_capacity(n_cands),
            lls: Vec::with_capacity(n_cands),
            queued: Vec::with_capacity(batch),
            next: 0,
            n_cands,
            batch,
        }
    }

    /// Adds the step's next candidate with memo key `key`: `ll` its known likelihood, or `None`
    /// when its covariance has been written into slot [`Scoring::free_slot`]. The queued slots
    /// are factored when the batch is full or the step's last candidate is in; then every
    /// candidate whose likelihood is known and whose predecessors have all been handed on is
    /// stored in the memo and handed to `take(j, newest, ll)` in candidate order (`newest`:
    /// `j` is the candidate just added).
    pub(super) fn score(
        &mut self,
        sc: &mut Scoring,
        key: ConfigKey,
        ll: Option<f64>,
        mut take: impl FnMut(usize, bool, f64),
    ) {
        let newest = sc.keys.len();
        if ll.is_none() {
            sc.queued.push(newest);
        }
        sc.keys.push(key);
        sc.lls.push(ll);
        if sc.queued.len() == sc.batch || sc.keys.len() == sc.n_cands {
            self.flush_slots(sc);
        }
        if sc.queued.is_empty() {
            while sc.next <= newest {
                let j = sc.next;
                let ll = sc.lls[j].expect("every candidate before the newest is scored");
                self.remember(std::mem::take(&mut sc.keys[j]), ll);
                take(j, j == newest, ll);
                sc.next += 1;
            }
        }
    }

    /// Factors the queued slots (the first ones: in a plain call when there is one, else in
    /// parallel, each its own rayon job) and writes their log-likelihoods to their candidates.
    fn flush_slots(&mut self, sc: &mut Scoring) {
        let ys = &self.ys;
        match sc.queued.len() {
            0 => return,
            1 => sc.lls[sc.queued[0]] = Some(self.slots[0].loglik(ys)),
            m => {
                let out: Vec<f64> = self.slots[..m]
                    .par_iter_mut()
                    .with_max_len(1)
                    .map(|s| s.loglik(ys))
                    .collect();
                for (&i, v) in sc.queued.iter().zip(out) {
                    sc.lls[i] = Some(v);
                }
            }
        }
        self.n_chol += sc.queued.len();
        sc.queued.clear();
    }

    /// `log p(y)` of `(sum of group Grams)/kg + σ² I` (−∞ if not positive definite), factored
    /// in the first slot (the final fit's factor).
    pub(super) fn loglik(&mut self, sum: &Mat<f64>, kg: usize) -> f64 {
        fill_scaled(&mut self.slots[0], self.noise, sum, kg);
        self.n_chol += 1;
        self.slots[0].loglik(&self.ys)
    }

    /// Writes `g ⊙ e` into the lower triangle of `out` (L1 mode: adding a dimension with
    /// cache `e` to a group with Gram `g`).
    pub(super) fn times_cache_into(&self, g: &Mat<f64>, e: &Mat<f64>, out: &mut Mat<f64>) {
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
    pub(super) fn sum_except_into(&self, skip: Option<usize>, out: &mut Mat<f64>) {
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
    pub(super) fn sum_except(&self, skip: Option<usize>) -> Mat<f64> {
        let mut s = Mat::<f64>::zeros(self.n, self.n);
        self.sum_except_into(skip, &mut s);
        s
    }

    pub(super) fn n_groups(&self) -> usize {
        self.grams.iter().filter(|g| g.is_some()).count()
    }

    /// Takes a reusable `n × n` buffer out of `slot` (one from `pool`, or a fresh one, if it
    /// is missing; contents unspecified).
    pub(super) fn take_buf(slot: &mut Mat<f64>, pool: &mut Vec<Mat<f64>>, n: usize) -> Mat<f64> {
        let m = std::mem::replace(slot, Mat::new());
        if m.nrows() == n && m.ncols() == n {
            m
        } else {
            pool.pop().unwrap_or_else(|| Mat::zeros(n, n))
        }
    }
}
