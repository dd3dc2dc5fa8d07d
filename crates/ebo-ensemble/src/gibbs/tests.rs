//! The cached exact-Laplace sampler against a copy of its former k step (before the L2 branch
//! stopped allocating a Gram per candidate): the same chain, bit for bit, on fixed seeds; and
//! the likelihood memo against the chain without it and against a from-scratch fit of every
//! configuration it stored.

use super::*;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

impl State {
    /// The k step as it was before the L2 branch became allocation-free (a fresh Gram per
    /// candidate); the reference of the bit-identity test below.
    fn step_k_reference(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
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
            Some(_) => State::take_buf(&mut self.buf_others, &mut self.pool, n),
            None => {
                let mut b = State::take_buf(&mut self.buf_base, &mut self.pool, n);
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
                let mut step = State::take_buf(&mut self.buf_step, &mut self.pool, n);
                let mut walk = State::take_buf(&mut self.buf_a, &mut self.pool, n);
                let mut best_cache = State::take_buf(&mut self.buf_b, &mut self.pool, n);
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

fn points(n: usize, d: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * d).map(|_| rng.random::<f64>()).collect()
}

fn lower_bits(m: &Mat<f64>) -> Vec<u64> {
    (0..m.ncols())
        .flat_map(|c| m.col_as_slice(c)[c..].iter().map(|v| v.to_bits()))
        .collect()
}

fn assert_same_state(a: &State, b: &State, what: &str) {
    assert_eq!(a.z, b.z, "{what}: z");
    assert_eq!(a.k, b.k, "{what}: k");
    assert_eq!(
        a.cur_ll.map(f64::to_bits),
        b.cur_ll.map(f64::to_bits),
        "{what}: log-likelihood"
    );
    for (l, (ga, gb)) in a.grams.iter().zip(&b.grams).enumerate() {
        assert_eq!(
            ga.as_ref().map(lower_bits),
            gb.as_ref().map(lower_bits),
            "{what}: Gram of label {l}"
        );
    }
    for (dd, (ca, cb)) in a.cache.iter().zip(&b.cache).enumerate() {
        assert_eq!(lower_bits(ca), lower_bits(cb), "{what}: cache of dim {dd}");
    }
}

#[test]
fn allocation_free_k_step_is_the_former_chain_bit_for_bit() {
    let (n, d) = (30, 5);
    for (seed, norm) in [
        (1u64, GroupNorm::L2),
        (2, GroupNorm::L2),
        (3, GroupNorm::L1),
    ] {
        let x = points(n, d, seed);
        let y: Vec<f64> = (0..n)
            .map(|i| (5.0 * x[i * d] * x[i * d + 1]).sin() + x[i * d + 3])
            .collect();
        let cfg = EboConfig {
            noise_sd: 0.1,
            group_norm: norm,
            ..EboConfig::push14()
        };
        let mu = model_units(&y, cfg.standardize_y, cfg.noise_sd * cfg.noise_sd);
        let (z0, k0) = ([0usize, 1, 2, 3, 4], [5u32, 8, 3, 10, 6]);
        let mut a = State::new(&x, d, mu.ys.clone(), mu.noise_var, &z0, &k0, &cfg);
        let mut b = State::new(&x, d, mu.ys.clone(), mu.noise_var, &z0, &k0, &cfg);
        // The reference predates the likelihood memo (whose reused values may differ from a
        // refactorisation in the last bits): compare the chains without it.
        a.use_memo = false;
        b.use_memo = false;
        let mut rng_a = ChaCha8Rng::seed_from_u64(100 + seed);
        let mut rng_b = ChaCha8Rng::seed_from_u64(100 + seed);
        let mut order: Vec<usize> = (0..d).collect();
        let mut moved = (false, false);
        for sweep in 0..3 {
            for i in (1..d).rev() {
                let j = rng_a.random_range(0..=i);
                assert_eq!(j, rng_b.random_range(0..=i));
                order.swap(i, j);
            }
            for &dim in &order {
                a.step_z(dim, &cfg, &mut rng_a).unwrap();
                b.step_z(dim, &cfg, &mut rng_b).unwrap();
                assert_same_state(&a, &b, &format!("{norm:?} sweep {sweep} z_{dim}"));
                let kd = a.k[dim];
                a.step_k(dim, &cfg, &mut rng_a).unwrap();
                b.step_k_reference(dim, &cfg, &mut rng_b).unwrap();
                assert_same_state(&a, &b, &format!("{norm:?} sweep {sweep} k_{dim}"));
                moved.1 |= a.k[dim] != kd;
            }
            moved.0 |= a.z != z0;
        }
        assert_eq!(rng_a.next_u64(), rng_b.next_u64(), "same random draws");
        assert!(moved.0 && moved.1, "{norm:?}: the chain moved z and k");
    }
}

/// `z` relabelled by first appearance (the memo's canonical form).
fn canonical(z: &[usize]) -> Vec<usize> {
    let mut names: Vec<(usize, usize)> = Vec::new();
    z.iter()
        .map(|&l| match names.iter().find(|(o, _)| *o == l) {
            Some(&(_, c)) => c,
            None => {
                names.push((l, names.len()));
                names.len() - 1
            }
        })
        .collect()
}

#[test]
fn memo_keeps_the_chain_and_stores_the_dense_likelihood_of_every_configuration() {
    let (n, d) = (40, 5);
    for (seed, norm) in [
        (4u64, GroupNorm::L1),
        (5, GroupNorm::L2),
        (6, GroupNorm::L1),
    ] {
        let x = points(n, d, seed);
        let y: Vec<f64> = (0..n)
            .map(|i| (4.0 * x[i * d] * x[i * d + 1]).sin() + 0.5 * x[i * d + 3])
            .collect();
        let cfg = EboConfig {
            noise_sd: 0.1,
            group_norm: norm,
            ..EboConfig::push14()
        };
        let mu = model_units(&y, cfg.standardize_y, cfg.noise_sd * cfg.noise_sd);
        let (z0, k0) = ([0usize, 0, 2, 3, 3], [5u32, 8, 3, 10, 6]);
        let mut a = State::new(&x, d, mu.ys.clone(), mu.noise_var, &z0, &k0, &cfg);
        let mut b = State::new(&x, d, mu.ys.clone(), mu.noise_var, &z0, &k0, &cfg);
        b.use_memo = false;
        let mut rng_a = ChaCha8Rng::seed_from_u64(200 + seed);
        let mut rng_b = ChaCha8Rng::seed_from_u64(200 + seed);
        let mut order: Vec<usize> = (0..d).collect();
        for sweep in 0..8 {
            for i in (1..d).rev() {
                let j = rng_a.random_range(0..=i);
                assert_eq!(j, rng_b.random_range(0..=i));
                order.swap(i, j);
            }
            for &dim in &order {
                // Repeating a step revisits its candidates (the repeat's window overlaps the
                // first one's), so the memo answers some of them.
                for step in ["z", "k", "k", "z"] {
                    if step == "z" {
                        a.step_z(dim, &cfg, &mut rng_a).unwrap();
                        b.step_z(dim, &cfg, &mut rng_b).unwrap();
                    } else {
                        a.step_k(dim, &cfg, &mut rng_a).unwrap();
                        b.step_k(dim, &cfg, &mut rng_b).unwrap();
                    }
                    let what = format!("{norm:?} sweep {sweep} {step}_{dim}");
                    assert_eq!((&a.z, &a.k), (&b.z, &b.k), "{what}");
                    let (la, lb) = (a.cur_ll.unwrap(), b.cur_ll.unwrap());
                    assert!(
                        (la - lb).abs() <= 1e-9 * lb.abs().max(1.0),
                        "{what}: {la} vs {lb}"
                    );
                }
            }
        }
        assert_eq!(rng_a.next_u64(), rng_b.next_u64(), "same random draws");
        let (requests, hits) = a.memo_stats;
        assert!(
            hits > 0 && hits < requests,
            "{norm:?}: {hits} of {requests} recalled"
        );
        assert_eq!(b.memo_stats, (0, 0));
        // Every stored likelihood is the one of a fresh fit of its configuration, whatever the
        // labels (the key is relabelled by first appearance).
        assert!(a.memo.len() > 2 * d);
        for ((zk, kk), &ll) in &a.memo {
            let z: Vec<usize> = zk.iter().map(|&l| usize::from(l)).collect();
            assert_eq!(canonical(&z), z, "canonical key");
            let direct = leaf_loglik(&x, d, &y, &z, kk, &cfg).unwrap();
            assert!(
                (ll - direct).abs() <= 1e-9 * direct.abs().max(1.0),
                "{norm:?} z={z:?} k={kk:?}: memo {ll} vs direct {direct}"
            );
            // A relabelled copy of the configuration has the same dense likelihood.
            let shifted: Vec<usize> = z.iter().map(|&l| (l + 2) % d).collect();
            let again = leaf_loglik(&x, d, &y, &shifted, kk, &cfg).unwrap();
            assert!((again - direct).abs() <= 1e-12 * direct.abs().max(1.0));
        }
    }
}
