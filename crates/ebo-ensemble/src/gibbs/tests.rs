//! The cached exact-Laplace sampler against dense likelihoods: the k step's choice against the
//! Gumbel-max of its from-scratch conditional; and the likelihood memo against the chain
//! without it and against a from-scratch fit of every configuration it stored.

use super::*;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn points(n: usize, d: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * d).map(|_| rng.random::<f64>()).collect()
}

/// A leaf of `n` uniform points in `d ≥ 4` dimensions with `y = sin(freq·x₀x₁) + w·x₃`, the
/// push-14 configuration with noise sd 0.1 and the given group norm, and its model units.
fn leaf_case(
    n: usize,
    d: usize,
    seed: u64,
    norm: GroupNorm,
    freq: f64,
    w: f64,
) -> (Vec<f64>, Vec<f64>, EboConfig, ModelUnits) {
    let x = points(n, d, seed);
    let y: Vec<f64> = (0..n)
        .map(|i| (freq * x[i * d] * x[i * d + 1]).sin() + w * x[i * d + 3])
        .collect();
    let cfg = EboConfig {
        noise_sd: 0.1,
        group_norm: norm,
        ..EboConfig::push14()
    };
    let mu = model_units(&y, cfg.standardize_y, cfg.noise_sd * cfg.noise_sd);
    (x, y, cfg, mu)
}

/// The k step against the dense conditional it samples (ch. 8 §3.4): before each step, a
/// clone of the generator redraws the step's Gumbel noise over the window, every candidate
/// cut rate is scored from scratch (`leaf_loglik` + the negative-binomial prior), and the
/// Gumbel-max winner must be the rate the cached step chose, with the stored likelihood of
/// the new state equal to its dense value; the z steps in between keep the state honest too.
#[test]
fn k_step_draws_the_gumbel_max_of_the_dense_conditional() {
    let (n, d) = (30, 5);
    for (seed, norm) in [
        (1u64, GroupNorm::L2),
        (2, GroupNorm::L2),
        (3, GroupNorm::L1),
    ] {
        let (x, y, cfg, mu) = leaf_case(n, d, seed, norm, 5.0, 1.0);
        let (z0, k0) = ([0usize, 1, 2, 3, 4], [5u32, 8, 3, 10, 6]);
        let mut st = State::new(&x, d, mu.ys.clone(), mu.noise_var, &z0, &k0, &cfg);
        // The dense conditional is what the memo-free chain samples.
        st.use_memo = false;
        let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
        let dense = |z: &[usize], k: &[u32]| leaf_loglik(&x, d, &y, z, k, &cfg).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        let (mut moved, mut checked) = (false, 0);
        for sweep in 0..3 {
            for dim in 0..d {
                st.step_z(dim, &cfg, &mut rng).unwrap();
                let ll = st.cur_ll.unwrap();
                assert!(
                    close(ll, dense(&st.z, &st.k)),
                    "{norm:?} sweep {sweep} z_{dim}"
                );
                let kd = st.k[dim];
                let lo = kd.saturating_sub(cfg.k_window).max(cfg.k_min);
                let hi = kd.saturating_add(cfg.k_window).min(cfg.k_max);
                let mut replay = rng.clone();
                let scores: Vec<(u32, f64)> = (lo..=hi)
                    .map(|c| {
                        let noise = gumbel(&mut replay);
                        let mut k = st.k.clone();
                        k[dim] = c;
                        let prior = log_cut_prior(c, cfg.cut_prior_shape, cfg.cut_prior_scale);
                        (c, dense(&st.z, &k) + prior + noise)
                    })
                    .collect();
                st.step_k(dim, &cfg, &mut rng).unwrap();
                assert_eq!(
                    rng.next_u64(),
                    replay.next_u64(),
                    "the step draws its window's noise"
                );
                let mut sorted: Vec<f64> = scores.iter().map(|s| s.1).collect();
                sorted.sort_by(|a, b| b.total_cmp(a));
                // A near-tie between the two best scores is decided by rounding: skip it.
                if sorted.len() < 2 || sorted[0] - sorted[1] > 1e-6 {
                    let winner = scores.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
                    assert_eq!(st.k[dim], winner, "{norm:?} sweep {sweep} k_{dim}");
                    checked += 1;
                }
                let ll = st.cur_ll.unwrap();
                assert!(
                    close(ll, dense(&st.z, &st.k)),
                    "{norm:?} sweep {sweep} k_{dim} ll"
                );
                moved |= st.k[dim] != kd;
            }
        }
        assert!(moved, "{norm:?}: the chain moved k");
        assert!(checked >= 10, "{norm:?}: only {checked} steps checked");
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
        let (x, y, cfg, mu) = leaf_case(n, d, seed, norm, 4.0, 0.5);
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

/// Runs `f` on a private rayon pool of `threads` threads.
fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// The parallel candidate scoring of the L1 steps (ch. 8 §3.11) against the sequential path,
/// step by step on two threads: the same moves, bit-identical stored likelihoods, the same
/// memo (contents and hit counts), the same Cholesky count and the same random draws, through
/// repeated steps that the memo partly answers. The L2 steps stay sequential (same chain).
#[test]
fn parallel_candidate_steps_are_the_sequential_steps_bit_for_bit() {
    let d = 5;
    for (n, seed, norm) in [
        (40usize, 7u64, GroupNorm::L1),
        (90, 8, GroupNorm::L1),
        (60, 9, GroupNorm::L2),
    ] {
        let (x, _, cfg, mu) = leaf_case(n, d, seed, norm, 4.0, 0.5);
        let (z0, k0) = ([0usize, 0, 2, 3, 3], [5u32, 8, 3, 10, 6]);
        let mut par = State::new(&x, d, mu.ys.clone(), mu.noise_var, &z0, &k0, &cfg);
        let mut seq = State::new(&x, d, mu.ys.clone(), mu.noise_var, &z0, &k0, &cfg);
        par.par_min_n = 0;
        seq.par_min_n = usize::MAX;
        let mut rng_p = ChaCha8Rng::seed_from_u64(300 + seed);
        let mut rng_s = ChaCha8Rng::seed_from_u64(300 + seed);
        let (mut moves, mut steps) = (0, 0);
        on_threads(2, || {
            assert_eq!(par.par_width(), 2);
            assert_eq!(seq.par_width(), 1);
            for sweep in 0..6 {
                for dim in [sweep % d, 4, 0, 2, 1, 3] {
                    for step in ["z", "k", "k", "z"] {
                        let before = (par.z.clone(), par.k.clone());
                        if step == "z" {
                            par.step_z(dim, &cfg, &mut rng_p).unwrap();
                            seq.step_z(dim, &cfg, &mut rng_s).unwrap();
                        } else {
                            par.step_k(dim, &cfg, &mut rng_p).unwrap();
                            seq.step_k(dim, &cfg, &mut rng_s).unwrap();
                        }
                        let what = format!("{norm:?} n={n} sweep {sweep} {step}_{dim}");
                        assert_eq!((&par.z, &par.k), (&seq.z, &seq.k), "{what}");
                        let (lp, ls) = (par.cur_ll.unwrap(), seq.cur_ll.unwrap());
                        assert_eq!(lp.to_bits(), ls.to_bits(), "{what}: {lp} vs {ls}");
                        steps += 1;
                        moves += usize::from(before != (par.z.clone(), par.k.clone()));
                    }
                }
            }
        });
        assert_eq!(rng_p.next_u64(), rng_s.next_u64(), "same random draws");
        assert!(
            moves >= 5,
            "{norm:?} n={n}: only {moves} of {steps} steps moved"
        );
        assert_eq!(par.memo_stats, seq.memo_stats);
        assert!(par.memo_stats.1 > 0, "the memo answered some candidates");
        assert_eq!(par.memo.len(), seq.memo.len());
        for (key, v) in &seq.memo {
            assert_eq!(par.memo[key].to_bits(), v.to_bits(), "memo {key:?}");
        }
        assert_eq!(par.n_chol, seq.n_chol);
        // One Cholesky per candidate the memo could not answer (the current state's reused
        // likelihood and the memo hits cost none).
        let misses = seq.memo_stats.0 - seq.memo_stats.1;
        assert!(misses > 0);
        assert_eq!(seq.n_chol, misses);
        // The groups' Grams the parallel chain kept are the sequential chain's.
        for (gp, gs) in par.grams.iter().zip(&seq.grams) {
            assert_eq!(gp.is_some(), gs.is_some());
            if let (Some(a), Some(b)) = (gp, gs) {
                for c in 0..n {
                    assert_eq!(&a.col_as_slice(c)[c..], &b.col_as_slice(c)[c..]);
                }
            }
        }
        for dd in 0..d {
            for c in 0..n {
                assert_eq!(
                    &par.cache[dd].col_as_slice(c)[c..],
                    &seq.cache[dd].col_as_slice(c)[c..],
                    "cache of dim {dd}"
                );
            }
        }
    }
}

/// The whole leaf sampler (ch. 8 §3.4) with the candidates scored in parallel (forced, or by
/// the default threshold on leaves below and above it) against the sequential sampler, on 1
/// and 2 threads: the same final `(z, k)`, bit-identical evidence of the fitted GP and
/// predictions, the same Cholesky work.
#[test]
fn leaf_gibbs_is_the_same_chain_on_any_thread_count_and_leaf_size() {
    let d = 5;
    for (n, seed) in [(50usize, 11u64), (PAR_CANDIDATES_MIN_N + 14, 12)] {
        let (x, y, cfg0, _) = leaf_case(n, d, seed, GroupNorm::L1, 5.0, 1.0);
        let cfg = EboConfig {
            gibbs_sweeps: 2,
            ..cfg0
        };
        let (z0, k0) = ([0usize, 1, 1, 3, 4], [6u32, 4, 9, 3, 12]);
        let run = |par_min_n: usize, threads: usize| {
            on_threads(threads, || {
                let mut rng = ChaCha8Rng::seed_from_u64(400 + seed);
                let fit =
                    leaf_gibbs_laplace(&x, d, &y, &z0, &k0, &cfg, &mut rng, par_min_n).unwrap();
                let probe: Vec<f64> = (0..d).map(|j| 0.1 + 0.15 * j as f64).collect();
                (
                    fit.z,
                    fit.k,
                    fit.gp.loglik().to_bits(),
                    fit.gp.eta(&probe, 2.0).to_bits(),
                    fit.chol_flops,
                    rng.next_u64(),
                )
            })
        };
        let reference = run(usize::MAX, 1);
        assert!(reference.4 >= chol_flops(n), "at least the final fit");
        for (par_min_n, threads) in [(0, 2), (0, 1), (usize::MAX, 2), (PAR_CANDIDATES_MIN_N, 2)] {
            assert_eq!(
                run(par_min_n, threads),
                reference,
                "n={n} par_min_n={par_min_n} threads={threads}"
            );
        }
        // The public entry (default threshold) too.
        let public = on_threads(2, || {
            let mut rng = ChaCha8Rng::seed_from_u64(400 + seed);
            leaf_gibbs(&x, d, &y, &z0, &k0, &cfg, &mut rng).unwrap()
        });
        assert_eq!(
            (public.z, public.k),
            (reference.0.clone(), reference.1.clone())
        );
        assert_eq!(public.gp.loglik().to_bits(), reference.2);
    }
}
