//! The two Gibbs steps of the cached exact-Laplace sampler (ch. 8 §3.4): `z_dim` and `k_dim`.
//! Each draws its candidates' Gumbel noise up front, writes every candidate the memo cannot
//! answer into a slot ([`super::fill`]) and scores them through [`State::score`]: one at a
//! time, or on a parallel pool (L1, from [`super::PAR_CANDIDATES_MIN_N`] points) all of a step
//! factored together (§3.11); the Gumbel-max is taken in candidate order either way, so the
//! chain is the same bit for bit on every thread count.

use super::fill::{
    copy_lower, fill_combo, fill_moved, fill_times, sum_lower_into, walk_step, Slot,
};
use super::state::{State, ZReuse};
use super::{gumbel, log_cut_prior, z_candidates, ZCandidates};
use crate::config::{EboConfig, GroupNorm, NewGroupPrior};
use crate::error::{EboError, Result};
use faer::Mat;
use rand::Rng;

/// The Gumbel-max update: `item` with log-weight `w` (skipped unless finite) and Gumbel draw
/// `g` becomes the running winner `(item, w + g, ll)` when `w + g` beats it; returns whether
/// it did.
fn gumbel_offer<T>(best: &mut Option<(T, f64, f64)>, item: T, w: f64, ll: f64, g: f64) -> bool {
    if w.is_finite() {
        let s = w + g;
        if best.as_ref().is_none_or(|&(_, b, _)| s > b) {
            *best = Some((item, s, ll));
            return true;
        }
    }
    false
}

/// Fills `slot` for a candidate whose likelihood `ll` is not known yet. Debug builds also
/// fill it for a known one and check the reused likelihood against a fresh factorisation (not
/// counted).
fn fill_unless_known(ll: Option<f64>, slot: &mut Slot, ys: &[f64], fill: impl FnOnce(&mut Slot)) {
    match ll {
        None => fill(slot),
        Some(_known) => {
            #[cfg(debug_assertions)]
            {
                fill(slot);
                check_cached(_known, slot.loglik(ys));
            }
            #[cfg(not(debug_assertions))]
            let _ = (slot, ys, fill);
        }
    }
}

impl State {
    /// One Gibbs step of `z_dim`. The Gumbel noise of every candidate is drawn up front in
    /// candidate order, then `argmax_i w_i + G_i` over the finite `w_i` (Gumbel-max sampling
    /// from `softmax(w)`) is tracked while the candidates are scored, so that only the running
    /// best candidate's Gram is kept: two reusable buffers instead of one Gram per candidate.
    pub(super) fn step_z(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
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
        // The candidates: `labels`, then the empty label if there is one.
        let n_cands = labels.len() + usize::from(empty.is_some());
        let noise: Vec<f64> = (0..n_cands).map(|_| gumbel(rng)).collect();
        // L1: the cache of `dim` is moved out for the step (the fills borrow `self`).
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
        let new_prior = match cfg.new_group_prior {
            NewGroupPrior::Collapsed => cfg.alpha.ln() + ((m_labels - kg_minus) as f64).ln(),
            NewGroupPrior::Single => cfg.alpha.ln(),
        };
        let mut sc = self.start_scoring(n_cands, l1);
        for i in 0..n_cands {
            let joins = i < labels.len();
            let label = labels.get(i).copied().or(empty).expect("candidate");
            let key = self.key_with(Some((dim, label)), None);
            let ll = match self.cur_ll {
                // Moving `dim` back to its own group is the current state, and so is a new
                // group when `dim` is alone (labels are exchangeable).
                Some(cur) if (joins && label == a) || (!joins && counts[a] == 0) => Some(cur),
                _ => self.recall(&key),
            };
            if !l1 {
                // The candidate's group Gram (`dim` alone for the empty label).
                let mut dims = self.dims_of(label, Some(dim));
                dims.push(dim);
                self.group_gram_into(&dims, None, &mut cand);
            }
            // The Gram `dim` joins (`None`: the empty label, `(base + E_dim)/(K_g + 1)`); a
            // non-empty candidate group has one.
            let joined = joins.then(|| {
                if label == a {
                    gram_a_minus.as_ref().expect("a without dim is non-empty")
                } else {
                    self.grams[label].as_ref().expect("non-empty group")
                }
            });
            let kg = if joins { kg_minus } else { kg_minus + 1 };
            let noise_var = self.noise;
            // L1: `(base − G + G ⊙ E_dim)/K_g` (`(base + E_dim)/K_g` for a new group); L2:
            // `(base − G + G')/K_g` with the formed candidate Gram `G'`.
            let fill = |slot: &mut Slot| match (l1, joined) {
                (true, Some(g)) => fill_moved(slot, noise_var, base_ref, g, &e_dim, kg),
                (true, None) => fill_combo(slot, noise_var, base_ref, None, &e_dim, kg),
                (false, minus) => fill_combo(slot, noise_var, base_ref, minus, &cand, kg),
            };
            fill_unless_known(ll, &mut self.slots[sc.free_slot()], &self.ys, fill);
            self.score(&mut sc, key, ll, |j, newest, ll| {
                let (l, prior) = match labels.get(j) {
                    Some(&l) => (l, (counts[l] as f64 + cfg.alpha).ln()),
                    None => (empty.expect("empty label"), new_prior),
                };
                if gumbel_offer(&mut best, l, ll + prior, ll, noise[j]) && !l1 {
                    // L2 candidates are scored one at a time: `cand` is this one's Gram.
                    debug_assert!(newest);
                    std::mem::swap(&mut cand, &mut best_gram);
                }
            });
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
    /// (`(base + rest ⊙ E_dim(c))/K_g`), and only the running winner's `E_dim` is kept; L2
    /// mode forms each candidate's group Gram and keeps the running winner's.
    pub(super) fn step_k(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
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
        let l1 = self.norm == GroupNorm::L1;
        let rest_dims: Vec<usize> = dims.iter().copied().filter(|&x| x != dim).collect();
        // L1: the Gram of the group without `dim` (`None`: alone); L2 does not use it.
        let rest_gram = match reuse {
            Some(rest) if l1 => rest,
            other => {
                self.free(other.flatten());
                (!rest_dims.is_empty() && l1).then(|| {
                    let mut g = self.alloc();
                    self.group_gram_into(&rest_dims, None, &mut g);
                    g
                })
            }
        };
        let kd = self.k[dim];
        let lo = kd.saturating_sub(cfg.k_window).max(cfg.k_min);
        let hi = kd.saturating_add(cfg.k_window).min(cfg.k_max);
        let cands: Vec<u32> = (lo..=hi).collect();
        let noise: Vec<f64> = cands.iter().map(|_| gumbel(rng)).collect();
        // (candidate, perturbed score, log-likelihood) of the running Gumbel-max winner, and
        // whether `best_buf` holds its term.
        let mut best: Option<(u32, f64, f64)> = None;
        let mut best_in_buf = false;
        let prior = |c: u32| log_cut_prior(c, cfg.cut_prior_shape, cfg.cut_prior_scale);
        // L1: `step = exp(−|Δ_dim|)`, `term` walks `E_dim(c)` and `best_buf` keeps the
        // winner's; L2: `term` is the candidate's group Gram and `best_buf` the winner's
        // (swapped, no copy).
        let step = if l1 {
            let mut s = Self::take_buf(&mut self.buf_step, &mut self.pool, n);
            self.fill_cache(dim, 1, &mut s);
            s
        } else {
            Mat::new()
        };
        let mut term = Self::take_buf(&mut self.buf_a, &mut self.pool, n);
        let mut best_buf = Self::take_buf(&mut self.buf_b, &mut self.pool, n);
        let mut sc = self.start_scoring(cands.len(), l1);
        for (i, &c) in cands.iter().enumerate() {
            let current = self.cur_ll.filter(|_| c == kd);
            // Whether `term` is this candidate's: L1 always; L2 unless `c = k_dim` with its
            // likelihood known, which keeps the current group Gram (the same
            // `group_gram_into` of the same dims and caches).
            let formed = if l1 {
                if i == 0 {
                    self.fill_cache(dim, c, &mut term);
                } else {
                    walk_step(&mut term, &step);
                }
                true
            } else if current.is_none() {
                self.group_gram_into(&dims, Some((dim, &self.cache[dim], c)), &mut term);
                true
            } else {
                false
            };
            let key = self.key_with(None, Some((dim, c)));
            let ll = current.or_else(|| self.recall(&key));
            let t = if formed {
                &term
            } else {
                self.grams[g].as_ref().expect("group Gram")
            };
            let noise_var = self.noise;
            // `(base + rest ⊙ E_dim(c))/K_g` (L1) or `(base + G)/K_g` (L2, no `rest`).
            let fill =
                |slot: &mut Slot| fill_times(slot, noise_var, &base, rest_gram.as_ref(), t, kg);
            fill_unless_known(ll, &mut self.slots[sc.free_slot()], &self.ys, fill);
            self.score(&mut sc, key, ll, |j, newest, ll| {
                if gumbel_offer(&mut best, cands[j], ll + prior(cands[j]), ll, noise[j]) {
                    best_in_buf = newest && formed;
                    match (best_in_buf, l1) {
                        (true, true) => copy_lower(&mut best_buf, &term),
                        (true, false) => std::mem::swap(&mut term, &mut best_buf),
                        (false, _) => {}
                    }
                }
            });
        }
        let result = match best {
            Some((c, _, ll)) if l1 => {
                if !best_in_buf {
                    // Scored after the walk passed it (the parallel batch): re-walked, the
                    // same products in the same order.
                    self.fill_cache(dim, lo, &mut best_buf);
                    for _ in lo..c {
                        walk_step(&mut best_buf, &step);
                    }
                }
                // The winner's group Gram, `rest ⊙ E_dim(c)` (or `E_dim(c)` alone).
                let mut gram = self.grams[g]
                    .take()
                    .filter(|m| m.nrows() == n)
                    .unwrap_or_else(|| Mat::zeros(n, n));
                match &rest_gram {
                    Some(r) => self.times_cache_into(r, &best_buf, &mut gram),
                    None => copy_lower(&mut gram, &best_buf),
                }
                self.grams[g] = Some(gram);
                self.buf_b = std::mem::replace(&mut self.cache[dim], best_buf);
                Some((c, ll))
            }
            Some((c, _, ll)) => {
                if best_in_buf {
                    let old = self.grams[g].replace(best_buf);
                    self.buf_b = old.unwrap_or_else(Mat::new);
                } else {
                    self.buf_b = best_buf;
                }
                Some((c, ll))
            }
            None => {
                self.buf_b = best_buf;
                None
            }
        };
        if l1 {
            self.buf_step = step;
        }
        self.buf_a = term;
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

/// Debug builds (and tests) check that a reused likelihood (the current state's or the
/// memo's) equals a fresh factorisation of its Gram.
#[cfg(debug_assertions)]
fn check_cached(cached: f64, fresh: f64) {
    assert!(
        (cached - fresh).abs() <= 1e-7 * fresh.abs().max(1.0)
            || (cached == f64::NEG_INFINITY && fresh == f64::NEG_INFINITY),
        "cached log-likelihood {cached} of the current state differs from a fresh one {fresh}"
    );
}
