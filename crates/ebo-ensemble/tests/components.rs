//! Unit-level checks of the EBO pieces against independent computations.

use ebo_ensemble::budget::budget_allocation;
use ebo_ensemble::filter::{logdet_filter, sort_candidates, Candidate};
use ebo_ensemble::gibbs::{leaf_gibbs, leaf_loglik, log_cut_prior, sample_z_step, z_conditional};
use ebo_ensemble::laplace::{AdditiveLaplace, LeafGp};
use ebo_ensemble::mondrian::{fixed_partition, mondrian_partition};
use ebo_ensemble::sync::{sync_k, sync_z};
use ebo_ensemble::{EboConfig, GroupNorm};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn points(n: usize, d: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| (0..d).map(|_| rng.random()).collect())
        .collect()
}

/// Plain Cholesky (row-major, naive) for an independent log-determinant.
fn naive_chol_logdet_quad(a: &[Vec<f64>], y: &[f64]) -> (f64, f64) {
    let n = a.len();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            if i == j {
                l[i][i] = (a[i][i] - s).sqrt();
            } else {
                l[i][j] = (a[i][j] - s) / l[j][j];
            }
        }
    }
    let mut c = vec![0.0; n];
    for i in 0..n {
        let s: f64 = (0..i).map(|k| l[i][k] * c[k]).sum();
        c[i] = (y[i] - s) / l[i][i];
    }
    (
        2.0 * (0..n).map(|i| l[i][i].ln()).sum::<f64>(),
        c.iter().map(|v| v * v).sum(),
    )
}

#[test]
fn kernel_matches_closed_form_and_gp_loglik_matches_naive_cholesky() {
    let z = [0, 0, 1];
    let k = [3, 5, 7];
    let kern = AdditiveLaplace::new(&z, &k, GroupNorm::L1);
    let (a, b) = ([0.1, 0.5, 0.9], [0.3, 0.2, 0.4]);
    let want = 0.5 * ((-(3.0 * 0.2 + 5.0 * 0.3_f64)).exp() + (-(7.0 * 0.5_f64)).exp());
    assert!((kern.eval(&a, &b) - want).abs() < 1e-14);
    let l2 = AdditiveLaplace::new(&z, &k, GroupNorm::L2);
    let want2 = 0.5 * ((-((0.6_f64).powi(2) + 1.5_f64.powi(2)).sqrt()).exp() + (-3.5_f64).exp());
    assert!((l2.eval(&a, &b) - want2).abs() < 1e-14);

    let xs = points(25, 3, 1);
    let y: Vec<f64> = xs.iter().map(|x| (5.0 * x[0]).sin() + x[2]).collect();
    let noise = 0.01;
    let flat: Vec<f64> = xs.iter().flatten().copied().collect();
    let gp = LeafGp::fit(flat, 3, &y, kern.clone(), noise, false).unwrap();
    let gram: Vec<Vec<f64>> = (0..25)
        .map(|i| {
            (0..25)
                .map(|j| kern.eval(&xs[i], &xs[j]) + if i == j { noise } else { 0.0 })
                .collect()
        })
        .collect();
    let (logdet, quad) = naive_chol_logdet_quad(&gram, &y);
    let want = -0.5 * quad - 0.5 * logdet - 12.5 * (2.0 * std::f64::consts::PI).ln();
    assert!(
        (gp.loglik() - want).abs() < 1e-8 * want.abs().max(1.0),
        "{} vs {want}",
        gp.loglik()
    );
    // Interpolation near data: the mean at a data point is close to y (noise 0.01).
    let (mu, sd) = gp.predict(&xs[3]);
    assert!((mu - y[3]).abs() < 0.1, "{mu} vs {}", y[3]);
    assert!(sd >= noise.sqrt() - 1e-12, "σ includes the noise");
    // Far prior: the predictive sd approaches sqrt(1 + σ²) away from data only in theory; check
    // the batched η agrees with the pointwise one.
    let anchor = [0.2, 0.7, 0.4];
    let rest = gp.block_rest(&anchor, 0);
    let us = vec![vec![0.9, 0.1], vec![0.33, 0.66]];
    let block = gp.eta_block(&anchor, 0, &rest, &us, 3.0);
    for (u, e) in us.iter().zip(block) {
        let p = [u[0], u[1], 0.4];
        assert!((gp.eta(&p, 3.0) - e).abs() < 1e-10);
    }
}

#[test]
fn cut_prior_is_the_negative_binomial_pmf() {
    let (shape, scale) = (5.0, 5.0);
    let total: f64 = (0..2000)
        .map(|k| log_cut_prior(k, shape, scale).exp())
        .sum();
    assert!((total - 1.0).abs() < 1e-9, "{total}");
    let mean: f64 = (0..2000)
        .map(|k| k as f64 * log_cut_prior(k, shape, scale).exp())
        .sum();
    assert!((mean - shape * scale).abs() < 1e-6, "mean {mean}");
}

#[test]
fn z_step_samples_the_exact_conditional() {
    let d = 4;
    let xs = points(20, d, 2);
    let y: Vec<f64> = xs
        .iter()
        .map(|x| (3.0 * x[0] * x[1]).sin() + x[2])
        .collect();
    let flat: Vec<f64> = xs.iter().flatten().copied().collect();
    let cfg = EboConfig {
        noise_sd: 0.3,
        ..EboConfig::push14()
    };
    let z = [0, 0, 1, 2];
    let k = [3, 4, 2, 5];
    let probs = z_conditional(&flat, d, &y, &z, &k, 1, &cfg).unwrap();
    assert!(probs.len() >= 3);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let draws = 3000;
    let mut counts = vec![0usize; d];
    for _ in 0..draws {
        counts[sample_z_step(&flat, d, &y, &z, &k, 1, &cfg, &mut rng).unwrap()] += 1;
    }
    for (l, p) in probs {
        let f = counts[l] as f64 / draws as f64;
        let se = (p * (1.0 - p) / draws as f64).sqrt();
        assert!((f - p).abs() < 4.0 * se + 1e-3, "label {l}: {f} vs {p}");
    }
}

#[test]
fn leaf_gibbs_recovers_an_additive_structure_and_the_caches_match_direct_likelihoods() {
    // f = g(x0, x1) + h(x2) + h(x3): dims 0 and 1 interact, 2 and 3 are separate.
    let d = 4;
    let xs = points(120, d, 4);
    let y: Vec<f64> = xs
        .iter()
        .map(|x| 2.0 * (6.0 * x[0] * x[1]).sin() + (4.0 * x[2]).cos() + (5.0 * x[3]).sin())
        .collect();
    let flat: Vec<f64> = xs.iter().flatten().copied().collect();
    let cfg = EboConfig {
        noise_sd: 0.05,
        gibbs_sweeps: 10,
        ..EboConfig::push14()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let fit = leaf_gibbs(&flat, d, &y, &[0, 1, 2, 3], &[5, 5, 5, 5], &cfg, &mut rng).unwrap();
    assert_eq!(fit.z[0], fit.z[1], "interacting dims grouped: {:?}", fit.z);
    assert_ne!(fit.z[2], fit.z[0], "{:?}", fit.z);
    assert_ne!(fit.z[3], fit.z[0], "{:?}", fit.z);
    let direct = leaf_loglik(&flat, d, &y, &fit.z, &fit.k, &cfg).unwrap();
    assert!(
        (fit.gp.loglik() - direct).abs() < 1e-6 * direct.abs().max(1.0),
        "cached {} vs direct {direct}",
        fit.gp.loglik()
    );
    let cfg2 = EboConfig {
        group_norm: GroupNorm::L2,
        ..cfg
    };
    let fit2 = leaf_gibbs(&flat, d, &y, &[0, 1, 2, 3], &[5, 5, 5, 5], &cfg2, &mut rng).unwrap();
    let direct2 = leaf_loglik(&flat, d, &y, &fit2.z, &fit2.k, &cfg2).unwrap();
    assert!((fit2.gp.loglik() - direct2).abs() < 1e-6 * direct2.abs().max(1.0));
    assert!(fit2
        .z
        .iter()
        .all(|&l| fit2.z.iter().filter(|&&m| m == l).count() <= 3));
}

#[test]
fn mondrian_respects_split_threshold_leaf_cap_and_overlap() {
    let d = 3;
    let xs = points(500, d, 6);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let leaves = mondrian_partition(&xs, d, 1000, 30, 0.0, &mut rng);
    assert!(
        leaves.iter().all(|v| v.points.len() <= 30),
        "S is a split threshold"
    );
    let vol: f64 = leaves.iter().map(|v| v.volume()).sum();
    assert!((vol - 1.0).abs() < 1e-12, "leaves tile the cube: {vol}");
    let total: usize = leaves.iter().map(|v| v.points.len()).sum();
    assert_eq!(total, 500, "ε = 0: each point in exactly one leaf");
    for v in &leaves {
        for &i in &v.points {
            assert!(v.holds(&xs[i], 0.0));
        }
    }
    // N_p binds.
    let capped = mondrian_partition(&xs, d, 8, 30, 0.0, &mut rng);
    assert_eq!(capped.len(), 8);
    assert!(capped.iter().any(|v| v.points.len() > 30));
    // Few points: one leaf until there are more than S.
    let one = mondrian_partition(&xs[..30], d, 100, 30, 0.0, &mut rng);
    assert_eq!(one.len(), 1);
    // Overlap duplicates points near cuts; every point held within ε.
    let eps = 0.05;
    let ov = mondrian_partition(&xs, d, 1000, 30, eps, &mut rng);
    let total_ov: usize = ov.iter().map(|v| v.points.len()).sum();
    assert!(total_ov > 500);
    for v in &ov {
        for &i in &v.points {
            assert!(v.holds(&xs[i], eps + 1e-12));
        }
    }
    let fixed = fixed_partition(d, 50, &mut rng);
    assert_eq!(fixed.len(), 50);
    assert!((fixed.iter().map(|v| v.volume()).sum::<f64>() - 1.0).abs() < 1e-12);
}

#[test]
fn split_rule_chooses_leaves_by_length_times_excess_points() {
    // Two points sets: with S = 0 the first split is of the root; the second chooses leaf j
    // with probability ∝ len · |D|. Monte Carlo over many seeds for a 1-D case: the root is cut
    // at u, left has ~u·n points and length u, so P(split left next) = u²/(u² + (1−u)²).
    let xs: Vec<Vec<f64>> = (0..200).map(|i| vec![(i as f64 + 0.5) / 200.0]).collect();
    let (mut hits, mut expect) = (0.0, 0.0);
    let runs = 4000;
    for s in 0..runs {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + s);
        let leaves = mondrian_partition(&xs, 1, 3, 0, 0.0, &mut rng);
        // Split left second: leaves = [left-left, right = [u, 1], left-right]; else
        // [left = [0, u], right-left, right-right].
        let left_split = leaves[1].hi[0] == 1.0;
        let u = if left_split {
            leaves[1].lo[0]
        } else {
            leaves[0].hi[0]
        };
        let nl = xs.iter().filter(|x| x[0] <= u).count() as f64;
        let nr = 200.0 - nl;
        expect += u * nl / (u * nl + (1.0 - u) * nr);
        if left_split {
            hits += 1.0;
        }
    }
    let (p, q) = (hits / runs as f64, expect / runs as f64);
    assert!(
        (p - q).abs() < 0.03,
        "split-left frequency {p} vs expected {q}"
    );
}

#[test]
fn sync_merges_by_majority_and_respects_dim_limit() {
    let votes: Vec<Vec<usize>> = vec![
        vec![0, 0, 1, 2, 3],
        vec![0, 0, 1, 1, 2],
        vec![1, 1, 0, 2, 2],
        vec![0, 0, 0, 1, 2],
    ];
    let refs: Vec<&[usize]> = votes.iter().map(|v| v.as_slice()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let z = sync_z(&refs, 5, 3, &mut rng).unwrap();
    // dims 0,1 together in 4/4; (2,3) together in 1/4; (3,4) together in 2/4 (δ = 0.5: not
    // merged); 2 with 0/1 in 1/4.
    assert_eq!(z[0], z[1]);
    assert_ne!(z[2], z[0]);
    assert_ne!(z[3], z[4]);
    assert_ne!(z[2], z[3]);
    let all_same: Vec<Vec<usize>> = vec![vec![0; 7]; 3];
    let refs: Vec<&[usize]> = all_same.iter().map(|v| v.as_slice()).collect();
    let z = sync_z(&refs, 7, 3, &mut rng).unwrap();
    for l in 0..7 {
        assert!(z.iter().filter(|&&m| m == l).count() <= 3, "{z:?}");
    }
    assert_eq!(z.iter().max(), Some(&2), "7 dims in chunks of ≤ 3: {z:?}");
    let ks = [vec![2u32, 10], vec![3, 11], vec![3, 12]];
    let refs: Vec<&[u32]> = ks.iter().map(|v| v.as_slice()).collect();
    assert_eq!(sync_k(&refs, 2, 2, 100).unwrap(), vec![3, 11]);
    assert!(sync_z(&[], 3, 3, &mut rng).is_none());
}

#[test]
fn logdet_filter_objective_matches_direct_determinant_and_spreads_points() {
    let kern = AdditiveLaplace::new(&[0, 1], &[10, 10], GroupNorm::L1);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    // A cluster of 30 nearly identical good candidates and 30 spread-out slightly worse ones.
    let jit: Vec<f64> = (0..30).map(|_| 1e-4 * rng.random::<f64>()).collect();
    let spread = points(30, 2, 99);
    let mut cands: Vec<Candidate> = (0..30)
        .map(|i| Candidate {
            x: vec![0.5 + jit[i], 0.5],
            eta: 1.0,
            leaf: 0,
            index: i,
        })
        .chain((0..30).map(|i| Candidate {
            x: spread[i].clone(),
            eta: 1.2,
            leaf: 1,
            index: i,
        }))
        .collect();
    sort_candidates(&mut cands);
    let noise = 0.01;
    let chosen = logdet_filter(&cands, 8, &kern, noise, 60);
    assert_eq!(chosen.len(), 8);
    let from_cluster = chosen.iter().filter(|&&i| cands[i].leaf == 0).count();
    assert!(
        from_cluster <= 2,
        "diversity: {from_cluster} of 8 from the cluster"
    );
    // Greedy optimality of each step against brute force over the window.
    let gram = |set: &[usize]| -> Vec<Vec<f64>> {
        set.iter()
            .map(|&a| {
                set.iter()
                    .map(|&b| {
                        kern.eval(&cands[a].x, &cands[b].x) + if a == b { noise } else { 0.0 }
                    })
                    .collect()
            })
            .collect()
    };
    for s in 1..chosen.len() {
        let prefix = &chosen[..s];
        let xi = |extra: usize| {
            let mut set = prefix.to_vec();
            set.push(extra);
            let (ld, _) = naive_chol_logdet_quad(&gram(&set), &vec![0.0; set.len()]);
            ld - set.iter().map(|&i| cands[i].eta).sum::<f64>()
        };
        let picked = xi(chosen[s]);
        for r in 0..cands.len() {
            if !prefix.contains(&r) {
                assert!(
                    xi(r) <= picked + 1e-9,
                    "step {s}: candidate {r} beats the pick"
                );
            }
        }
    }
}

#[test]
fn quotas_follow_volume_plus_best_value() {
    let xs = points(400, 2, 10);
    let ys: Vec<f64> = xs.iter().map(|x| x[0]).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let leaves = mondrian_partition(&xs, 2, 50, 20, 0.0, &mut rng);
    let q = budget_allocation(&leaves, &ys, 100, 10);
    assert!(q.iter().all(|&v| v >= 10));
    let ymin = ys.iter().copied().fold(f64::INFINITY, f64::min);
    let s: Vec<f64> = leaves
        .iter()
        .map(|v| {
            v.volume()
                + v.points
                    .iter()
                    .map(|&i| ys[i])
                    .fold(f64::NEG_INFINITY, f64::max)
                - ymin
        })
        .collect();
    let tot: f64 = s.iter().sum();
    for (qi, si) in q.iter().zip(&s) {
        assert_eq!(*qi, ((200.0 * si / tot).floor() as usize).max(10));
    }
}

#[test]
fn simulated_makespan_is_the_greedy_schedule() {
    use ebo_ensemble::simulated_makespan;
    let t = [5.0, 4.0, 3.0, 3.0, 2.0, 1.0];
    assert_eq!(simulated_makespan(&t, 1), 18.0);
    // LPT on 2 workers: 5+3+1 = 9 | 4+3+2 = 9.
    assert_eq!(simulated_makespan(&t, 2), 9.0);
    // More workers than tasks: the longest task.
    assert_eq!(simulated_makespan(&t, 100), 5.0);
    // Never below total/P nor below the longest task.
    let many: Vec<f64> = (0..500).map(|i| 0.01 + (i % 7) as f64 * 0.003).collect();
    let total: f64 = many.iter().sum();
    for p in [10, 100, 240, 500] {
        let m = simulated_makespan(&many, p);
        assert!(m >= total / p as f64 - 1e-12 && m >= 0.028 - 1e-12);
        assert!(m <= total / p as f64 + 0.028 + 1e-12, "LPT bound");
    }
}

#[test]
fn local_executor_runs_big_leaves_first_but_returns_results_in_task_order() {
    use ebo_ensemble::{leaf_worker, Executor, LeafTask, Local};
    let d = 2;
    let cfg = EboConfig {
        gibbs_sweeps: 1,
        opt_n: 50,
        local_max_evals: 5,
        ..EboConfig::illustration2d()
    };
    // Sizes deliberately out of order (and one empty leaf) so the size-sorted schedule differs
    // from task order.
    let tasks: Vec<LeafTask> = [5usize, 40, 0, 25, 12]
        .iter()
        .enumerate()
        .map(|(j, &n)| {
            let xs = points(n, d, 30 + j as u64);
            LeafTask {
                leaf: j,
                iteration: 3,
                lo: vec![0.0; d],
                hi: vec![1.0; d],
                x: xs.iter().flatten().copied().collect(),
                y: xs.iter().map(|x| (4.0 * x[0]).sin() + x[1]).collect(),
                quota: 3,
                z0: vec![0, 1],
                k0: vec![5, 5],
                f_star: 3.0,
            }
        })
        .collect();
    let got = Local::with_threads(2).unwrap().run_leaves(&tasks, &cfg, d);
    assert_eq!(got.len(), tasks.len());
    for (t, r) in tasks.iter().zip(got) {
        let r = r.unwrap();
        assert_eq!(r.leaf, t.leaf);
        // The same task run alone gives the same result: the schedule cannot change it.
        let alone = leaf_worker(t, &cfg, d).unwrap();
        assert_eq!(r.cands, alone.cands);
        assert_eq!(r.z, alone.z);
        assert_eq!(r.k, alone.k);
    }
}
