//! The Gibbs sampler's state (ch. 8 §2.2, §3.4 "cache the group Grams"): labels, group sizes,
//! each non-empty group's Gram and their sum, and the per-step candidate evaluation.

use super::{GibbsOptions, NewGroupWeight};
use crate::cholesky::JitterPolicy;
use crate::error::{GpError, Result};
use crate::structure::{col_mut, group_gram_lower, loglik_in_place, StructureHypers};
use faer::prelude::ReborrowMut;
use faer::{Mat, MatMut};
use rand::RngCore;
use rand_chacha::ChaCha8Rng;

/// A standard Gumbel draw `−ln(−ln U)` with `U` strictly inside `(0, 1)`.
fn gumbel(rng: &mut impl RngCore) -> f64 {
    let u = ((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
    -(-u.ln()).ln()
}

/// Where a candidate's group Gram comes from.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// An occupied group: its Gram without `j` (`removed` for `j`'s own group).
    Group(usize),
    /// A new group holding only `j`, with these hyperparameters.
    Fresh { signal_var: f64, noise_var: f64 },
}

#[derive(Debug, Clone)]
pub(super) struct Cand {
    pub(super) label: usize,
    pub(super) n_labels: usize,
    source: Source,
    pub(super) log_prior: f64,
}

/// Per-dimension quantities shared by all candidates of one step.
pub(super) struct Prep {
    /// `j`'s current label.
    a: usize,
    /// Whether `j` is alone in its group.
    a_alone: bool,
    /// `Σ σ_m²` over the groups that are non-empty without `j`.
    noise_base: f64,
}

/// The sampler's state: labels, group sizes, every non-empty group's Gram and their sum (lower
/// triangles), and work buffers.
pub(super) struct GibbsState<'h> {
    x: Mat<f64>,
    y: Vec<f64>,
    hypers: &'h StructureHypers,
    jitter: JitterPolicy,
    pub(super) z: Vec<usize>,
    pub(super) counts: Vec<usize>,
    grams: Vec<Option<Mat<f64>>>,
    /// `Σ_m G_m` (no noise).
    k_sum: Mat<f64>,
    /// `k_sum − G_a + G_a^{¬j}` for the dimension being resampled.
    base: Mat<f64>,
    /// `G_a^{¬j}`.
    removed: Mat<f64>,
    /// `expm1(−½ l_j (x_rj − x_cj)²)`.
    ej: Mat<f64>,
    /// Candidate Gram, factored in place.
    cand: Mat<f64>,
    rhs: Mat<f64>,
}

impl<'h> GibbsState<'h> {
    pub(super) fn new(
        x: Mat<f64>,
        y: Vec<f64>,
        hypers: &'h StructureHypers,
        z: Vec<usize>,
        jitter: JitterPolicy,
    ) -> Self {
        let n = x.nrows();
        let zeros = || Mat::<f64>::zeros(n, n);
        let mut s = Self {
            x,
            y,
            hypers,
            jitter,
            z: Vec::new(),
            counts: vec![0; hypers.n_labels()],
            grams: vec![None; hypers.n_labels()],
            k_sum: zeros(),
            base: zeros(),
            removed: zeros(),
            ej: zeros(),
            cand: zeros(),
            rhs: Mat::zeros(n, 1),
        };
        s.reset(z);
        s
    }

    /// Sets the labels to `z` and rebuilds every group Gram from scratch.
    pub(super) fn reset(&mut self, z: Vec<usize>) {
        let n = self.x.nrows();
        self.counts.iter_mut().for_each(|c| *c = 0);
        for &m in &z {
            self.counts[m] += 1;
        }
        for m in 0..self.counts.len() {
            self.grams[m] = if self.counts[m] > 0 {
                let dims: Vec<usize> = (0..z.len()).filter(|&j| z[j] == m).collect();
                let mut g = Mat::zeros(n, n);
                group_gram_lower(
                    &self.x,
                    &dims,
                    &self.hypers.inv_sq_lengthscales,
                    self.hypers.signal_vars[m],
                    g.as_mut(),
                );
                Some(g)
            } else {
                None
            };
        }
        self.z = z;
        self.rebuild_sum();
    }

    /// `k_sum = Σ_m G_m` from the stored group Grams (clears rounding drift of the updates).
    pub(super) fn rebuild_sum(&mut self) {
        let n = self.x.nrows();
        for c in 0..n {
            let out = &mut self.k_sum.col_as_slice_mut(c)[c..];
            out.fill(0.0);
            for g in self.grams.iter().flatten() {
                for (o, &v) in out.iter_mut().zip(&g.col_as_slice(c)[c..]) {
                    *o += v;
                }
            }
        }
    }

    fn noise(&self) -> f64 {
        (0..self.counts.len())
            .filter(|&m| self.counts[m] > 0)
            .map(|m| self.hypers.noise_vars[m])
            .sum()
    }

    /// `log p(y | z)` of the current state.
    pub(super) fn current_loglik(&mut self) -> Result<f64> {
        let noise = self.noise();
        let k_sum = &self.k_sum;
        let refill = |mut dst: MatMut<'_, f64>| {
            for c in 0..dst.ncols() {
                let o = &mut col_mut(dst.rb_mut(), c)[c..];
                o.copy_from_slice(&k_sum.col_as_slice(c)[c..]);
                o[0] += noise;
            }
        };
        refill(self.cand.as_mut());
        loglik_in_place(&mut self.cand, &self.y, &self.jitter, refill, &mut self.rhs)
    }

    /// `log p(y | z)` of an arbitrary labelling `z` (a split-merge proposal), built from
    /// scratch in the work buffers (the state itself is left unchanged); `−∞` when the Gram
    /// stays non-positive-definite, as for a Gibbs candidate.
    pub(super) fn loglik_of(&mut self, z: &[usize]) -> Result<f64> {
        let n = self.x.nrows();
        let labels = crate::structure::occupied_labels(z);
        let noise: f64 = labels.iter().map(|&m| self.hypers.noise_vars[m]).sum();
        // `base` accumulates the noise-free additive Gram, `removed` holds one group's Gram.
        for c in 0..n {
            self.base.col_as_slice_mut(c)[c..].fill(0.0);
        }
        for &m in &labels {
            let dims: Vec<usize> = (0..z.len()).filter(|&j| z[j] == m).collect();
            group_gram_lower(
                &self.x,
                &dims,
                &self.hypers.inv_sq_lengthscales,
                self.hypers.signal_vars[m],
                self.removed.as_mut(),
            );
            for c in 0..n {
                let g = &self.removed.col_as_slice(c)[c..];
                for (b, &g) in self.base.col_as_slice_mut(c)[c..].iter_mut().zip(g) {
                    *b += g;
                }
            }
        }
        let base = &self.base;
        let refill = |mut dst: MatMut<'_, f64>| {
            for c in 0..dst.ncols() {
                let o = &mut col_mut(dst.rb_mut(), c)[c..];
                o.copy_from_slice(&base.col_as_slice(c)[c..]);
                o[0] += noise;
            }
        };
        refill(self.cand.as_mut());
        match loglik_in_place(&mut self.cand, &self.y, &self.jitter, refill, &mut self.rhs) {
            Ok(ll) => Ok(ll),
            Err(e @ GpError::NotPositiveDefinite { .. }) => {
                tracing::debug!(error = %e, "split-merge proposal rejected");
                Ok(f64::NEG_INFINITY)
            }
            Err(e) => Err(e),
        }
    }

    /// Computes `ej`, `G_a^{¬j}` and `base` for dimension `j`.
    pub(super) fn prepare(&mut self, j: usize) -> Prep {
        let n = self.x.nrows();
        let a = self.z[j];
        let a_alone = self.counts[a] == 1;
        let l = self.hypers.inv_sq_lengthscales[j];
        let col = self.x.col_as_slice(j);
        for c in 0..n {
            let xc = col[c];
            for (e, &xr) in self.ej.col_as_slice_mut(c)[c..].iter_mut().zip(&col[c..]) {
                let t = xr - xc;
                *e = (-0.5 * l * t * t).exp_m1();
            }
        }
        if !a_alone {
            let dims: Vec<usize> = (0..self.z.len())
                .filter(|&i| i != j && self.z[i] == a)
                .collect();
            group_gram_lower(
                &self.x,
                &dims,
                &self.hypers.inv_sq_lengthscales,
                self.hypers.signal_vars[a],
                self.removed.as_mut(),
            );
        }
        let g_a = self.grams[a]
            .as_ref()
            .expect("the group of j is non-empty, so its Gram is stored");
        for c in 0..n {
            let (k, g) = (&self.k_sum.col_as_slice(c)[c..], &g_a.col_as_slice(c)[c..]);
            let b = &mut self.base.col_as_slice_mut(c)[c..];
            if a_alone {
                for ((b, &k), &g) in b.iter_mut().zip(k).zip(g) {
                    *b = k - g;
                }
            } else {
                let r = &self.removed.col_as_slice(c)[c..];
                for (((b, &k), &g), &r) in b.iter_mut().zip(k).zip(g).zip(r) {
                    *b = k - g + r;
                }
            }
        }
        let noise_base = (0..self.counts.len())
            .filter(|&m| self.counts[m] - usize::from(m == a) > 0)
            .map(|m| self.hypers.noise_vars[m])
            .sum();
        Prep {
            a,
            a_alone,
            noise_base,
        }
    }

    /// The allowed candidates of the step prepared in `prep` with their log prior weights.
    pub(super) fn candidates(
        &self,
        prep: &Prep,
        opts: &GibbsOptions,
        cap: Option<usize>,
    ) -> Vec<Cand> {
        let self_count = if opts.count_self { 1.0 } else { 0.0 };
        let others = |m: usize| self.counts[m] - usize::from(m == prep.a);
        let mut out = Vec::new();
        for m in 0..self.counts.len() {
            let c = others(m);
            if c > 0 && cap.is_none_or(|k| c < k) {
                out.push(Cand {
                    label: m,
                    n_labels: 1,
                    source: Source::Group(m),
                    log_prior: (c as f64 + self_count + opts.alpha).ln(),
                });
            }
        }
        let empty_prior = (self_count + opts.alpha).ln();
        let fresh = |m: usize| Source::Fresh {
            signal_var: self.hypers.signal_vars[m],
            noise_var: self.hypers.noise_vars[m],
        };
        let empties = (0..self.counts.len()).filter(|&m| others(m) == 0);
        match opts.new_group_weight {
            NewGroupWeight::Single => {
                if let Some(m) = empties.min() {
                    out.push(Cand {
                        label: m,
                        n_labels: 1,
                        source: fresh(m),
                        log_prior: empty_prior,
                    });
                }
            }
            NewGroupWeight::PerEmptyLabel => {
                // Pool empty labels with bitwise-equal hyperparameters (equal likelihoods).
                let key = |m: usize| {
                    (
                        self.hypers.signal_vars[m].to_bits(),
                        self.hypers.noise_vars[m].to_bits(),
                    )
                };
                let mut pools: Vec<(usize, usize)> = Vec::new(); // (first label, count)
                for m in empties {
                    match pools.iter_mut().find(|(first, _)| key(*first) == key(m)) {
                        Some(p) => p.1 += 1,
                        None => pools.push((m, 1)),
                    }
                }
                for (m, count) in pools {
                    out.push(Cand {
                        label: m,
                        n_labels: count,
                        source: fresh(m),
                        log_prior: (count as f64).ln() + empty_prior,
                    });
                }
            }
        }
        out
    }

    /// `log p(y | z_j = cand.label, z_¬j)`; `−∞` when the Gram stays non-positive-definite.
    pub(super) fn eval(&mut self, prep: &Prep, cand: &Cand) -> Result<f64> {
        let Self {
            base,
            removed,
            ej,
            grams,
            cand: work,
            rhs,
            y,
            jitter,
            ..
        } = self;
        let (group, fresh_var, noise) = match cand.source {
            Source::Group(m) => {
                let g = if m == prep.a {
                    &*removed
                } else {
                    grams[m].as_ref().expect("occupied label has a Gram")
                };
                (Some(g), 0.0, prep.noise_base)
            }
            Source::Fresh {
                signal_var,
                noise_var,
            } => (None, signal_var, prep.noise_base + noise_var),
        };
        let (base, ej) = (&*base, &*ej);
        let refill = |mut dst: MatMut<'_, f64>| {
            for c in 0..dst.ncols() {
                let o = &mut col_mut(dst.rb_mut(), c)[c..];
                let (b, e) = (&base.col_as_slice(c)[c..], &ej.col_as_slice(c)[c..]);
                match group {
                    Some(g) => {
                        let g = &g.col_as_slice(c)[c..];
                        for (((o, &b), &e), &g) in o.iter_mut().zip(b).zip(e).zip(g) {
                            *o = b + g * e;
                        }
                    }
                    None => {
                        for ((o, &b), &e) in o.iter_mut().zip(b).zip(e) {
                            *o = b + fresh_var * (1.0 + e);
                        }
                    }
                }
                o[0] += noise;
            }
        };
        refill(work.as_mut());
        match loglik_in_place(work, y, jitter, refill, rhs) {
            Ok(ll) => Ok(ll),
            Err(e @ GpError::NotPositiveDefinite { .. }) => {
                tracing::debug!(label = cand.label, error = %e, "Gibbs candidate skipped");
                Ok(f64::NEG_INFINITY)
            }
            Err(e) => Err(e),
        }
    }

    /// Moves `j` (prepared in `prep`) to the candidate's label and updates the Grams.
    fn apply(&mut self, j: usize, prep: &Prep, cand: &Cand) {
        let a = prep.a;
        if cand.label == a && !prep.a_alone {
            return; // j stays in its group: nothing changes.
        }
        let n = self.x.nrows();
        if prep.a_alone {
            self.grams[a] = None;
        } else {
            let g_a = self.grams[a].as_mut().expect("occupied label has a Gram");
            std::mem::swap(g_a, &mut self.removed);
        }
        self.counts[a] -= 1;
        let label = cand.label;
        match cand.source {
            Source::Group(m) => {
                let g = self.grams[m].as_mut().expect("occupied label has a Gram");
                for c in 0..n {
                    let gc = &mut g.col_as_slice_mut(c)[c..];
                    let (b, e) = (
                        &self.base.col_as_slice(c)[c..],
                        &self.ej.col_as_slice(c)[c..],
                    );
                    let k = &mut self.k_sum.col_as_slice_mut(c)[c..];
                    for (((k, g), &b), &e) in k.iter_mut().zip(gc.iter_mut()).zip(b).zip(e) {
                        let delta = *g * e;
                        *k = b + delta;
                        *g += delta;
                    }
                }
            }
            Source::Fresh { signal_var, .. } => {
                let mut g = Mat::<f64>::zeros(n, n);
                for c in 0..n {
                    let gc = &mut g.col_as_slice_mut(c)[c..];
                    let (b, e) = (
                        &self.base.col_as_slice(c)[c..],
                        &self.ej.col_as_slice(c)[c..],
                    );
                    let k = &mut self.k_sum.col_as_slice_mut(c)[c..];
                    for (((k, g), &b), &e) in k.iter_mut().zip(gc.iter_mut()).zip(b).zip(e) {
                        *g = signal_var * (1.0 + e);
                        *k = b + *g;
                    }
                }
                self.grams[label] = Some(g);
            }
        }
        self.counts[label] += 1;
        self.z[j] = label;
    }

    /// One Gibbs update of dimension `j`; returns `log p(y | z)` of the new state.
    pub(super) fn gibbs_step(
        &mut self,
        j: usize,
        opts: &GibbsOptions,
        cap: Option<usize>,
        rng: &mut ChaCha8Rng,
    ) -> Result<f64> {
        let prep = self.prepare(j);
        let cands = self.candidates(&prep, opts, cap);
        let mut chosen: Option<(usize, f64, f64)> = None; // (index, score, loglik)
        for (i, c) in cands.iter().enumerate() {
            let ll = self.eval(&prep, c)?;
            let score = ll + c.log_prior + gumbel(rng);
            if ll.is_finite() && chosen.is_none_or(|(_, s, _)| score > s) {
                chosen = Some((i, score, ll));
            }
        }
        let (i, _, ll) = chosen.ok_or_else(|| GpError::Numerical {
            what: "Gibbs structure step",
            reason: format!(
                "no candidate label for dimension {j} has a factorisable Gram matrix \
                 ({} candidates tried)",
                cands.len()
            ),
        })?;
        self.apply(j, &prep, &cands[i]);
        Ok(ll)
    }
}
