//! The TileGP back-ends (ch. 8 §3.3) against independent computations: the kernel limits of
//! §4 by Monte Carlo over layers (tolerances from the Monte Carlo standard error), the leaf
//! posterior against a dense GP on an explicit `Φ`, and the Gibbs sampler under the tile
//! back-end.

use ebo_ensemble::gibbs::{leaf_gibbs, leaf_gibbs_with, LaplaceGrams};
use ebo_ensemble::laplace::LeafGp;
use ebo_ensemble::leaf::{leaf_worker, LeafTask};
use ebo_ensemble::tile::{mondrian_process_cells, AxisGrid, TileGrids, TileKernel, TileScheme};
use ebo_ensemble::{EboConfig, GroupNorm, LeafKernel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Gamma, Poisson};
use std::collections::HashMap;

fn points(n: usize, d: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * d).map(|_| rng.random()).collect()
}

/// `|est − p| ≤ 5 se + 1e-12` with `se = sqrt(p(1 − p)/L)` (each layer is one Bernoulli).
fn assert_mc(est: f64, p: f64, layers: usize, what: &str) {
    let se = (p * (1.0 - p) / layers as f64).sqrt();
    assert!(
        (est - p).abs() <= 5.0 * se + 1e-12,
        "{what}: estimate {est} vs closed form {p} (se {se:.2e})"
    );
}

/// Pairs `(a, b)` in `[0, 1]²` at several separations, including beyond a hat's support.
fn pairs() -> Vec<([f64; 2], [f64; 2])> {
    vec![
        ([0.30, 0.40], [0.32, 0.43]),
        ([0.10, 0.80], [0.15, 0.70]),
        ([0.55, 0.20], [0.61, 0.26]),
        ([0.05, 0.95], [0.30, 0.60]),
        ([0.70, 0.70], [0.70, 0.70]),
    ]
}

#[test]
fn tile_coding_with_fixed_k_gives_the_hat_kernel_and_unit_diagonal() {
    let layers = 20_000;
    let k = [10u32, 6];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let grids = TileGrids::draw(TileScheme::TileCoding, 2, layers, &mut rng).unwrap();
    // One 2-D group: product of hats; two singleton groups: mean of hats.
    let joint = TileKernel::new(grids.clone(), vec![vec![0, 1]], &k, &[0.5, 0.5]).unwrap();
    let split = TileKernel::new(grids, vec![vec![0], vec![1]], &k, &[0.5, 0.5]).unwrap();
    for (a, b) in pairs() {
        let hat = |d: usize| (1.0 - f64::from(k[d]) * (a[d] - b[d]).abs()).max(0.0);
        assert_mc(joint.eval(&a, &b), hat(0) * hat(1), layers, "product hat");
        assert_mc(split.component(0, &a, &b), hat(0), layers, "hat dim 0");
        assert_mc(split.component(1, &a, &b), hat(1), layers, "hat dim 1");
        assert_eq!(joint.eval(&a, &a), 1.0, "κ(x, x) = 1");
        assert_eq!(split.eval(&b, &b), 1.0, "κ(x, x) = 1");
    }
}

#[test]
fn mondrian_grid_with_fixed_k_gives_binomial_no_cut_probabilities() {
    // k iid uniform cuts: P(no cut between a and b) = (1 − |Δ|)^k per dimension.
    let layers = 20_000;
    let k = [8u32, 3];
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let grids = TileGrids::draw(TileScheme::MondrianGrid, 2, layers, &mut rng).unwrap();
    let joint = TileKernel::new(grids, vec![vec![0, 1]], &k, &[0.5, 0.5]).unwrap();
    for (a, b) in pairs() {
        let p: f64 = (0..2)
            .map(|d| (1.0 - (a[d] - b[d]).abs()).powi(k[d] as i32))
            .product();
        assert_mc(joint.eval(&a, &b), p, layers, "Mondrian grid, fixed k");
        assert_eq!(joint.eval(&a, &a), 1.0);
    }
}

#[test]
fn mondrian_grid_features_with_poisson_cuts_converge_to_the_additive_laplace_kernel() {
    // The Lemma of §4: per layer and dim, Poisson(λ_d) cuts iid uniform on [0, 1]; groups
    // {0, 1} and {2}; κ_L → (1/M) Σ_m exp(−Σ_{d∈A_m} λ_d |Δ_d|).
    let layers = 100_000;
    let lambda = [4.0, 7.0, 2.5];
    let groups = [vec![0usize, 1], vec![2]];
    let ab = [
        ([0.2, 0.5, 0.9], [0.25, 0.45, 0.7]),
        ([0.6, 0.1, 0.3], [0.7, 0.2, 0.35]),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut hits = vec![[0usize; 2]; ab.len()];
    for _ in 0..layers {
        let axes: Vec<AxisGrid> = lambda
            .iter()
            .map(|&l| {
                let c = Poisson::new(l).unwrap().sample(&mut rng) as usize;
                let mut cuts: Vec<f64> = (0..c).map(|_| rng.random()).collect();
                cuts.sort_by(f64::total_cmp);
                AxisGrid::Cuts(cuts)
            })
            .collect();
        for (p, (a, b)) in ab.iter().enumerate() {
            for (m, g) in groups.iter().enumerate() {
                if g.iter().all(|&d| axes[d].bin(a[d]) == axes[d].bin(b[d])) {
                    hits[p][m] += 1;
                }
            }
        }
    }
    for (p, (a, b)) in ab.iter().enumerate() {
        let mut kl = 0.0;
        let mut limit = 0.0;
        for (m, g) in groups.iter().enumerate() {
            let e = (-g
                .iter()
                .map(|&d| lambda[d] * (a[d] - b[d]).abs())
                .sum::<f64>())
            .exp();
            let est = hits[p][m] as f64 / layers as f64;
            assert_mc(est, e, layers, "Laplace component");
            kl += est / 2.0;
            limit += e / 2.0;
        }
        // The mean of two estimates has at most the larger standard error.
        let se = (0.25f64 / layers as f64).sqrt();
        assert!((kl - limit).abs() <= 5.0 * se, "κ_L {kl} vs {limit}");
    }
}

#[test]
fn random_binning_gives_the_laplace_kernel() {
    // Bin width δ ~ Gamma(shape 2, rate λ), offset U[0, δ]: P(same bin) = exp(−λ|Δ|).
    let layers = 100_000;
    let lambda = 5.0;
    let gam = Gamma::new(2.0, 1.0 / lambda).unwrap();
    let ab = [(0.3, 0.35), (0.1, 0.3), (0.4, 0.9)];
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut hits = [0usize; 3];
    for _ in 0..layers {
        let width: f64 = gam.sample(&mut rng);
        let offset = rng.random::<f64>() * width;
        let g = AxisGrid::Uniform { offset, width };
        for (h, &(a, b)) in hits.iter_mut().zip(&ab) {
            *h += usize::from(g.bin(a) == g.bin(b));
        }
    }
    for (h, &(a, b)) in hits.iter().zip(&ab) {
        let p = (-lambda * f64::abs(a - b)).exp();
        assert_mc(*h as f64 / layers as f64, p, layers, "random binning");
    }
}

#[test]
fn mondrian_process_features_give_the_laplace_kernel_in_any_enclosing_box() {
    // One Mondrian tree per layer, joint over all dims (§8.4.7): P(x, x' share a leaf) =
    // exp(−λ ‖x − x'‖₁) (Balog et al. 2016), in the unit box and in a larger box alike.
    let layers = 100_000;
    let cases: [(f64, Vec<f64>, Vec<f64>); 5] = [
        (3.0, vec![0.2, 0.7], vec![0.3, 0.6]),
        (3.0, vec![0.05, 0.5], vec![0.4, 0.45]),
        (5.0, vec![0.9, 0.1], vec![0.88, 0.13]),
        (4.0, vec![0.2, 0.5, 0.9], vec![0.25, 0.45, 0.7]),
        (4.0, vec![0.6, 0.1, 0.3], vec![0.7, 0.2, 0.35]),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for (lambda, a, b) in &cases {
        let d = a.len();
        let x: Vec<f64> = a.iter().chain(b).copied().collect();
        let p = (-lambda * a.iter().zip(b).map(|(u, v)| (u - v).abs()).sum::<f64>()).exp();
        for (lo, hi) in [(0.0, 1.0), (-0.5, 2.0)] {
            let mut hits = 0usize;
            for _ in 0..layers {
                let c =
                    mondrian_process_cells(&x, d, &vec![lo; d], &vec![hi; d], *lambda, &mut rng)
                        .unwrap();
                hits += usize::from(c[0] == c[1]);
            }
            let est = hits as f64 / layers as f64;
            assert_mc(est, p, layers, "Mondrian process pair");
            assert!(
                (est - p).abs() <= 1e-2,
                "{a:?} {b:?} box [{lo}, {hi}]: {est} vs {p}"
            );
        }
    }
}

#[test]
fn mondrian_process_keeps_a_point_set_together_with_the_bounding_box_probability() {
    // No cut of the tree hits the bounding box B of the points before λ (the restriction of
    // MP(λ, box) to B is MP(λ, B)): P(all in one leaf) = exp(−λ LD(B)); a pair inside it is
    // together at least as often.
    let layers = 100_000;
    let lambda = 2.0;
    let x = [0.1, 0.2, 0.3, 0.25, 0.15, 0.4, 0.2, 0.3, 0.35];
    let (d, n) = (3, 3);
    let ld: f64 = (0..d)
        .map(|j| {
            let col = (0..n).map(|i| x[i * d + j]);
            col.clone().fold(f64::MIN, f64::max) - col.fold(f64::MAX, f64::min)
        })
        .sum();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let (mut all, mut pair) = (0usize, 0usize);
    for _ in 0..layers {
        let c = mondrian_process_cells(&x, d, &[0.0; 3], &[1.0; 3], lambda, &mut rng).unwrap();
        all += usize::from(c[0] == c[1] && c[1] == c[2]);
        pair += usize::from(c[0] == c[1]);
        assert_eq!(c[0] == c[1] && c[1] == c[2], c.iter().all(|&v| v == c[0]));
    }
    let p_all = (-lambda * ld).exp();
    let p_pair = (-lambda * (0..d).map(|j| (x[j] - x[d + j]).abs()).sum::<f64>()).exp();
    assert_mc(
        all as f64 / layers as f64,
        p_all,
        layers,
        "three points together",
    );
    assert_mc(
        pair as f64 / layers as f64,
        p_pair,
        layers,
        "pair of the three",
    );
}

#[test]
fn mondrian_process_edge_cases_and_bad_input() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let x = points(20, 2, 14);
    // λ = 0: one cell; a huge lifetime separates every distinct point.
    let c = mondrian_process_cells(&x, 2, &[0.0; 2], &[1.0; 2], 0.0, &mut rng).unwrap();
    assert!(c.iter().all(|&v| v == c[0]));
    let c = mondrian_process_cells(&x, 2, &[0.0; 2], &[1.0; 2], 1e6, &mut rng).unwrap();
    let mut sorted = c.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), 20);
    assert!(
        mondrian_process_cells(&[], 2, &[0.0; 2], &[1.0; 2], 1.0, &mut rng)
            .unwrap()
            .is_empty()
    );
    // Same seed, same tree.
    let t = |s| {
        let mut r = ChaCha8Rng::seed_from_u64(s);
        mondrian_process_cells(&x, 2, &[0.0; 2], &[1.0; 2], 5.0, &mut r).unwrap()
    };
    assert_eq!(t(1), t(1));
    for (x, d, lo, hi, l) in [
        (vec![0.5; 3], 2, vec![0.0; 2], vec![1.0; 2], 1.0),
        (vec![0.5; 2], 0, vec![], vec![], 1.0),
        (vec![0.5; 2], 2, vec![0.0; 1], vec![1.0; 2], 1.0),
        (vec![0.5; 2], 2, vec![0.0, 1.0], vec![1.0; 2], 1.0),
        (vec![0.5, 1.5], 2, vec![0.0; 2], vec![1.0; 2], 1.0),
        (vec![0.5, f64::NAN], 2, vec![0.0; 2], vec![1.0; 2], 1.0),
        (vec![0.5; 2], 2, vec![0.0; 2], vec![1.0; 2], -1.0),
        (vec![0.5; 2], 2, vec![0.0; 2], vec![1.0; 2], f64::INFINITY),
    ] {
        assert!(mondrian_process_cells(&x, d, &lo, &hi, l, &mut rng).is_err());
    }
}

/// Dense Cholesky solve of `A v = b` and `log|A|` (row-major, naive; independent of faer).
fn dense_solve(a: &[Vec<f64>], bs: &[Vec<f64>]) -> (Vec<Vec<f64>>, f64) {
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
    let sols = bs
        .iter()
        .map(|b| {
            let mut c = vec![0.0; n];
            for i in 0..n {
                let s: f64 = (0..i).map(|k| l[i][k] * c[k]).sum();
                c[i] = (b[i] - s) / l[i][i];
            }
            let mut v = vec![0.0; n];
            for i in (0..n).rev() {
                let s: f64 = (i + 1..n).map(|k| l[k][i] * v[k]).sum();
                v[i] = (c[i] - s) / l[i][i];
            }
            v
        })
        .collect();
    (sols, 2.0 * (0..n).map(|i| l[i][i].ln()).sum::<f64>())
}

#[test]
fn tile_leaf_posterior_equals_a_dense_gp_on_the_explicit_feature_matrix() {
    let (n, d, layers) = (14, 3, 9);
    let z = [0usize, 0, 1];
    let k = [4u32, 6, 3];
    let noise = 0.05;
    let x = points(n, d, 5);
    let y: Vec<f64> = (0..n)
        .map(|i| (3.0 * x[i * d]).sin() + x[i * d + 1] * x[i * d + 2])
        .collect();
    let tests = points(6, d, 6);
    for scheme in [TileScheme::TileCoding, TileScheme::MondrianGrid] {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let grids = TileGrids::draw(scheme, d, layers, &mut rng).unwrap();
        let gp = LeafGp::fit_tile(x.clone(), d, &y, &z, &k, grids, noise, false).unwrap();
        let tk = gp.tile_kernel().unwrap();
        // Explicit Φ: one column per distinct (group, layer, cell), value 1/sqrt(L·K_g).
        let mut cols: HashMap<(usize, usize, u64), usize> = HashMap::new();
        let rows: Vec<&[f64]> = (0..n)
            .map(|i| &x[i * d..(i + 1) * d])
            .chain((0..6).map(|i| &tests[i * d..(i + 1) * d]))
            .collect();
        let keys: Vec<Vec<usize>> = rows
            .iter()
            .map(|r| {
                tk.feature_keys(r)
                    .into_iter()
                    .map(|key| {
                        let next = cols.len();
                        *cols.entry(key).or_insert(next)
                    })
                    .collect()
            })
            .collect();
        let v = 1.0 / ((layers * 2) as f64).sqrt();
        let phi: Vec<Vec<f64>> = keys
            .iter()
            .map(|ks| {
                let mut row = vec![0.0; cols.len()];
                for &c in ks {
                    row[c] += v;
                }
                row
            })
            .collect();
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
        let mut kmat: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..n).map(|j| dot(&phi[i], &phi[j])).collect())
            .collect();
        for (i, row) in kmat.iter_mut().enumerate() {
            assert!((row[i] - 1.0).abs() < 1e-12, "κ(x, x) = 1");
            row[i] += noise;
        }
        let mut rhs = vec![y.clone()];
        let kstars: Vec<Vec<f64>> = (0..6)
            .map(|t| (0..n).map(|j| dot(&phi[n + t], &phi[j])).collect())
            .collect();
        rhs.extend(kstars.iter().cloned());
        let (sols, logdet) = dense_solve(&kmat, &rhs);
        let ll = -0.5 * dot(&y, &sols[0])
            - 0.5 * logdet
            - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        assert!(
            (gp.loglik() - ll).abs() < 1e-9 * ll.abs().max(1.0),
            "{scheme:?}: loglik {} vs dense {ll}",
            gp.loglik()
        );
        for t in 0..6 {
            let xs = &tests[t * d..(t + 1) * d];
            let mu = dot(&kstars[t], &sols[0]);
            let var = dot(&phi[n + t], &phi[n + t]) - dot(&kstars[t], &sols[1 + t]) + noise;
            let (m, s) = gp.predict(xs);
            assert!((m - mu).abs() < 1e-9, "{scheme:?} mean {m} vs {mu}");
            assert!(
                (s - var.sqrt()).abs() < 1e-9,
                "{scheme:?} sd {s} vs {}",
                var.sqrt()
            );
        }
    }
}

#[test]
fn tile_block_eta_matches_pointwise_eta() {
    let (n, d) = (30, 4);
    let x = points(n, d, 8);
    let y: Vec<f64> = (0..n).map(|i| x[i * d] + x[i * d + 3]).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let grids = TileGrids::draw(TileScheme::TileCoding, d, 25, &mut rng).unwrap();
    let z = [0usize, 1, 0, 2];
    let gp = LeafGp::fit_tile(x, d, &y, &z, &[5, 7, 9, 4], grids, 0.01, false).unwrap();
    let anchor = [0.3, 0.6, 0.2, 0.8];
    let groups = gp.kernel().groups.clone();
    for (m, dims) in groups.iter().enumerate() {
        let rest = gp.block_rest(&anchor, m);
        let us: Vec<Vec<f64>> = (0..5)
            .map(|_| dims.iter().map(|_| rng.random()).collect())
            .collect();
        let block = gp.eta_block(&anchor, m, &rest, &us, 3.0);
        for (u, e) in us.iter().zip(&block) {
            let mut p = anchor.to_vec();
            for (j, &dd) in dims.iter().enumerate() {
                p[dd] = u[j];
            }
            let pt = gp.eta(&p, 3.0);
            assert!((pt - e).abs() < 1e-10, "block η {e} vs pointwise {pt}");
        }
    }
}

#[test]
fn generic_sampler_on_laplace_grams_is_the_cached_exact_laplace_chain() {
    let (n, d) = (40, 5);
    let x = points(n, d, 10);
    let y: Vec<f64> = (0..n)
        .map(|i| (5.0 * x[i * d] * x[i * d + 1]).sin() + x[i * d + 4])
        .collect();
    let cfg = EboConfig {
        noise_sd: 0.1,
        gibbs_sweeps: 4,
        ..EboConfig::push14()
    };
    let z0 = [0usize, 1, 2, 3, 4];
    let k0 = [5u32, 8, 3, 10, 6];
    let fit = leaf_gibbs(
        &x,
        d,
        &y,
        &z0,
        &k0,
        &cfg,
        &mut ChaCha8Rng::seed_from_u64(11),
    )
    .unwrap();
    let mut src = LaplaceGrams {
        x: &x,
        n,
        d,
        norm: GroupNorm::L1,
    };
    let gen = leaf_gibbs_with(
        &mut src,
        n,
        d,
        &y,
        0.01,
        &z0,
        &k0,
        &cfg,
        &mut ChaCha8Rng::seed_from_u64(11),
    )
    .unwrap();
    assert_eq!(gen.z, fit.z);
    assert_eq!(gen.k, fit.k);
    assert!((gen.loglik - fit.gp.loglik()).abs() < 1e-8 * gen.loglik.abs().max(1.0));
}

fn tile_cfg(kind: LeafKernel, layers: usize) -> EboConfig {
    EboConfig {
        noise_sd: 0.05,
        gibbs_sweeps: 10,
        leaf_kernel: kind,
        n_layers: layers,
        ..EboConfig::push14()
    }
}

#[test]
fn tile_gibbs_recovers_a_planted_two_group_structure_and_its_caches_match_a_direct_fit() {
    // f = g(x0, x1) + h(x2, x3): two interacting pairs.
    let (n, d) = (100, 4);
    let x = points(n, d, 12);
    let y: Vec<f64> = (0..n)
        .map(|i| {
            let r = &x[i * d..(i + 1) * d];
            2.0 * (6.0 * r[0] * r[1]).sin() + 2.0 * (5.0 * r[2] * r[3]).cos()
        })
        .collect();
    for kind in [LeafKernel::TileCoding, LeafKernel::MondrianGrid] {
        let cfg = tile_cfg(kind, 30);
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let mut replay = rng.clone();
        let fit = leaf_gibbs(&x, d, &y, &[0, 1, 2, 3], &[5, 5, 5, 5], &cfg, &mut rng).unwrap();
        let z = &fit.z;
        assert!(
            z[0] == z[1] && z[2] == z[3] && z[0] != z[2],
            "{kind:?}: planted {{0,1}} {{2,3}}, got {z:?}"
        );
        // The chain's cached Grams (k changed along the way) equal a direct fit with the
        // same grids.
        let scheme = match kind {
            LeafKernel::TileCoding => TileScheme::TileCoding,
            _ => TileScheme::MondrianGrid,
        };
        let grids = TileGrids::draw(scheme, d, 30, &mut replay).unwrap();
        let direct = LeafGp::fit_tile(x.clone(), d, &y, z, &fit.k, grids, 0.0025, false).unwrap();
        let (a, b) = (fit.gp.loglik(), direct.loglik());
        assert!(
            (a - b).abs() < 1e-8 * b.abs().max(1.0),
            "{kind:?}: {a} vs {b}"
        );
        let p = [0.2, 0.7, 0.4, 0.9];
        let (pa, pb) = (fit.gp.predict(&p), direct.predict(&p));
        assert!((pa.0 - pb.0).abs() < 1e-8 && (pa.1 - pb.1).abs() < 1e-8);
    }
}

#[test]
fn leaf_worker_under_tile_coding_returns_in_box_candidates_with_their_eta() {
    let d = 3;
    let (n, quota) = (40, 6);
    let x = points(n, d, 14);
    let lo = vec![0.0, 0.2, 0.1];
    let hi = vec![0.6, 0.9, 1.0];
    let task = LeafTask {
        leaf: 2,
        iteration: 1,
        lo: lo.clone(),
        hi: hi.clone(),
        y: (0..n).map(|i| x[i * d] - x[i * d + 2]).collect(),
        x,
        quota,
        z0: vec![0, 1, 1],
        k0: vec![4, 6, 5],
        f_star: 2.0,
    };
    for sweeps in [0, 2] {
        let cfg = EboConfig {
            opt_n: 50,
            gibbs_sweeps: sweeps,
            initial_z: Some(vec![0, 1, 1]),
            initial_k: Some(vec![4, 6, 5]),
            ..tile_cfg(LeafKernel::TileCoding, 20)
        };
        cfg.validate(d).unwrap();
        let r = leaf_worker(&task, &cfg, d).unwrap();
        assert_eq!(r.cands.len(), quota);
        assert!(r.eta.iter().all(|e| e.is_finite()));
        for c in &r.cands {
            assert!((0..d).all(|j| c[j] >= lo[j] && c[j] <= hi[j]), "{c:?}");
        }
        // Deterministic given the task and the seed.
        assert_eq!(leaf_worker(&task, &cfg, d).unwrap().cands, r.cands);
    }
}

#[test]
fn leaf_kernel_config_defaults_to_exact_laplace_and_validates_layers() {
    let cfg: EboConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(cfg.leaf_kernel, LeafKernel::ExactLaplace);
    let tile: EboConfig =
        serde_json::from_str(r#"{"leaf_kernel": "MondrianGrid", "n_layers": 7}"#).unwrap();
    assert_eq!(tile.leaf_kernel, LeafKernel::MondrianGrid);
    assert_eq!(tile.n_layers, 7);
    let bad = EboConfig {
        n_layers: 0,
        ..tile_cfg(LeafKernel::TileCoding, 1)
    };
    let err = bad.validate(3).unwrap_err().to_string();
    assert!(err.contains("n_layers"), "{err}");
    assert!(TileGrids::draw(
        TileScheme::TileCoding,
        2,
        0,
        &mut ChaCha8Rng::seed_from_u64(0)
    )
    .is_err());
}

/// Leaf data whose length is not `n × d` is an error naming the shape, under every back-end
/// (the check sits in `leaf_gibbs`, in front of both samplers).
#[test]
fn leaf_gibbs_rejects_misshapen_leaf_data_for_every_back_end() {
    let (d, n) = (2, 5);
    let x = points(n, d, 3);
    let y = vec![0.5; n + 1];
    for kernel in [
        LeafKernel::ExactLaplace,
        LeafKernel::TileCoding,
        LeafKernel::MondrianGrid,
    ] {
        let cfg = EboConfig {
            leaf_kernel: kernel,
            n_layers: 4,
            ..EboConfig::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let err = leaf_gibbs(&x, d, &y, &[0, 1], &[5, 5], &cfg, &mut rng)
            .err()
            .unwrap_or_else(|| {
                panic!(
                    "{kernel:?}: accepted {} inputs for {} outputs",
                    x.len(),
                    y.len()
                )
            });
        let msg = err.to_string();
        assert!(
            msg.contains("12") && msg.contains("10"),
            "{kernel:?}: {msg}"
        );
    }
}
