//! The tile Gram source against a direct count of shared cells, its bins against the
//! binary-search definition, per-layer cut counts against the brute-force posterior, and the
//! one-layer Gram update against the full recount (Gram by Gram and chain by chain).

use super::*;
use crate::config::{CutCounts, LeafKernel};
use crate::laplace::groups_of;
use crate::tile::{coordinate_order, scheme_of, TileGramSource, TileGrids, TileKernel, TileScheme};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The former bins of `dim` (layer-major): [`crate::tile::AxisGrid::bin`] of every point
/// clamped to `[0, 1]`, shifted by one and floored at 0.
fn old_bins(grids: &TileGrids, x: &[f64], n: usize, dim: usize, k: u32) -> Vec<u32> {
    let d = grids.dim();
    let mut out = Vec::with_capacity(grids.layers() * n);
    for layer in 0..grids.layers() {
        let axis = grids.axis(dim, layer, k);
        out.extend((0..n).map(|r| (axis.bin(x[r * d + dim].clamp(0.0, 1.0)) + 1).max(0) as u32));
    }
    out
}

/// The tile Gram by its definition (ch. 8 §3.3): entry `(i, j)` is the fraction of layers in
/// which rows `i` and `j` share a cell of the group `dims` at cut counts `k`, counted pair by
/// pair from the binary-search bins (lower triangle; the integer count times `1/L`, as the
/// source computes it).
fn direct_tile_gram(grids: &TileGrids, x: &[f64], n: usize, dims: &[usize], k: &[u32]) -> Mat<f64> {
    let layers = grids.layers();
    let bins: Vec<Vec<u32>> = dims
        .iter()
        .map(|&dd| old_bins(grids, x, n, dd, k[dd]))
        .collect();
    let inv = 1.0 / layers as f64;
    let mut out = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for i in j..n {
            let shared = (0..layers)
                .filter(|&l| bins.iter().all(|b| b[l * n + i] == b[l * n + j]))
                .count();
            out[(i, j)] = shared as f64 * inv;
        }
    }
    out
}

fn points(n: usize, d: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * d).map(|_| rng.random::<f64>()).collect()
}

fn problem(n: usize, d: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let x = points(n, d, seed);
    let y = (0..n)
        .map(|i| (5.0 * x[i * d] * x[i * d + 1]).sin() + x[i * d + 3])
        .collect();
    (x, y)
}

/// The lower triangle of `m`, column by column, as bits.
fn lower_bits(m: &Mat<f64>) -> Vec<u64> {
    (0..m.ncols())
        .flat_map(|c| m.col_as_slice(c)[c..].to_vec())
        .map(f64::to_bits)
        .collect()
}

#[test]
fn tile_grams_of_every_group_shape_and_path_match_the_direct_count() {
    // Direct Gram comparisons over group sizes 0-3 and cut counts on both sides of the
    // dense/bucket switch, at current and at changed cut counts, for both schemes.
    let (n, d) = (60, 4);
    let mut x = points(n, d, 9);
    // Points on the box boundary, outside it (clamped) and repeated.
    x[0] = 0.0;
    x[1] = 1.0;
    x[2] = -0.5;
    x[3] = 1.5;
    x[d] = x[0];
    for scheme in [TileScheme::TileCoding, TileScheme::MondrianGrid] {
        let grids = TileGrids::draw(scheme, d, 7, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let k = [2u32, 14, 31, 300];
        let mut new_src = TileGramSource::new(&x, n, &grids, &k, false);
        let groups: [&[usize]; 8] = [&[], &[0], &[2], &[3], &[0, 1], &[1, 2], &[2, 3], &[0, 1, 3]];
        for dims in groups {
            for kk in [k, [3, 14, 40, 300], [2, 60, 2, 9]] {
                let mut a = Mat::<f64>::zeros(n, n);
                new_src.gram(dims, &kk, &mut a);
                let b = direct_tile_gram(&grids, &x, n, dims, &kk);
                assert_eq!(lower_bits(&a), lower_bits(&b), "{scheme:?} {dims:?} {kk:?}");
            }
        }
        // After a cut-count change the cached bins are the fresh ones.
        new_src.set_k(1, 20);
        let mut a = Mat::<f64>::zeros(n, n);
        new_src.gram(&[1, 2], &[2, 20, 31, 300], &mut a);
        let b = direct_tile_gram(&grids, &x, n, &[1, 2], &[2, 20, 31, 300]);
        assert_eq!(lower_bits(&a), lower_bits(&b), "{scheme:?} after set_k");
    }
}

#[test]
fn merged_bins_are_the_binary_search_bins() {
    let (n, d) = (200, 2);
    let mut x = points(n, d, 12);
    x[0] = 0.0;
    x[2] = 1.0;
    x[4] = -1.0;
    x[6] = 2.0;
    x[8] = f64::NAN;
    x[10] = x[12];
    for scheme in [TileScheme::TileCoding, TileScheme::MondrianGrid] {
        let grids = TileGrids::draw(scheme, d, 5, &mut ChaCha8Rng::seed_from_u64(4)).unwrap();
        let order = coordinate_order(&x, n, d, 0);
        let (mut out, mut cuts) = (Vec::new(), Vec::new());
        for k in [1u32, 2, 7, 50, 1000] {
            grids.bins_into(&x, n, 0, k, &order, &mut out, &mut cuts);
            assert_eq!(out, old_bins(&grids, &x, n, 0, k), "{scheme:?} k = {k}");
        }
    }
}

/// `log N(y | 0, K + σ² I)` by a plain Cholesky of the lower triangle of `k` (brute force).
fn dense_loglik(k: &Mat<f64>, y: &[f64], noise: f64) -> f64 {
    let n = y.len();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = k[(i, j)] + if i == j { noise } else { 0.0 };
            for (a, b) in l[i][..j].iter().zip(&l[j][..j]) {
                s -= a * b;
            }
            l[i][j] = if i == j { s.sqrt() } else { s / l[j][j] };
        }
    }
    let mut v = y.to_vec();
    for i in 0..n {
        for j in 0..i {
            v[i] -= l[i][j] * v[j];
        }
        v[i] /= l[i][i];
    }
    let quad: f64 = v.iter().map(|a| a * a).sum();
    let logdet: f64 = (0..n).map(|i| l[i][i].ln()).sum();
    -0.5 * quad - logdet - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
}

#[test]
fn per_layer_cut_counts_sample_the_brute_force_collapsed_posterior() {
    // Two separate dims (dim_limit 1, so z cannot change), L = 2 layers, k_{di} ∈ {2, 3, 4}
    // with a window covering the range: the chain's states after many sweeps must follow
    // p(k | D) ∝ p(D | k) Π_d Γ(a + |k_d|) / (Π_i k_{di}! (r + L)^{a+|k_d|}), enumerated over
    // the 81 states with the kernel built directly from the per-layer grids.
    let (n, d, layers) = (8, 2, 2);
    let x = points(n, d, 21);
    let y: Vec<f64> = (0..n)
        .map(|i| (4.0 * x[i * d]).sin() + 0.5 * x[i * d + 1])
        .collect();
    let noise = 0.25;
    for scheme in [LeafKernel::TileCoding, LeafKernel::MondrianGrid] {
        let cfg = EboConfig {
            leaf_kernel: scheme,
            n_layers: layers,
            cut_counts: CutCounts::PerLayer,
            dim_limit: 1,
            k_min: 2,
            k_max: 4,
            k_window: 5,
            cut_prior_shape: 3.0,
            cut_prior_scale: 1.0,
            gibbs_sweeps: 8,
            ..EboConfig::push14()
        };
        let grids = TileGrids::draw(
            scheme_of(&cfg).unwrap(),
            d,
            layers,
            &mut ChaCha8Rng::seed_from_u64(7),
        )
        .unwrap();
        let groups = vec![vec![0], vec![1]];
        let mut states = Vec::new();
        let mut logp = Vec::new();
        for code in 0..81u32 {
            let kl: Vec<u32> = (0..4).map(|i| 2 + (code / 3u32.pow(i)) % 3).collect();
            let summary = layer_count_summary(&kl, d, layers);
            let tk = TileKernel::with_layer_counts(grids.clone(), groups.clone(), &kl, summary, &x)
                .unwrap();
            let prior: f64 = (0..d)
                .map(|dd| {
                    log_cut_prior_layers(
                        &kl[dd * layers..(dd + 1) * layers],
                        cfg.cut_prior_shape,
                        cfg.cut_prior_scale,
                    )
                })
                .sum();
            logp.push(dense_loglik(&tk.train_gram(n), &y, noise) + prior);
            states.push(kl);
        }
        let mx = logp.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let tot: f64 = logp.iter().map(|v| (v - mx).exp()).sum();
        let p: Vec<f64> = logp.iter().map(|v| (v - mx).exp() / tot).collect();
        assert!(
            p.iter().copied().fold(0.0, f64::max) < 0.5,
            "{scheme:?}: posterior too concentrated for a test: {p:?}"
        );
        let runs = 3000;
        let mut counts = vec![0usize; 81];
        for run in 0..runs {
            let mut src = TileGramSource::new(&x, n, &grids, &[3, 3], true);
            let mut rng = ChaCha8Rng::seed_from_u64(1000 + run as u64);
            let fit = leaf_gibbs_with(&mut src, n, d, &y, noise, &[0, 1], &[3, 3], &cfg, &mut rng)
                .unwrap();
            let kl = fit.k_layers.expect("per-layer counts");
            assert_eq!(fit.k, layer_count_summary(&kl, d, layers));
            let code = states
                .iter()
                .position(|s| *s == kl)
                .expect("state in range");
            counts[code] += 1;
            if run == 0 {
                // The sampler's final likelihood is the directly built kernel's.
                let summary = layer_count_summary(&kl, d, layers);
                let tk = TileKernel::with_layer_counts(
                    grids.clone(),
                    groups_of(&fit.z),
                    &kl,
                    summary,
                    &x,
                )
                .unwrap();
                let direct = dense_loglik(&tk.train_gram(n), &y, noise);
                assert!(
                    (fit.loglik - direct).abs() < 1e-9,
                    "{} vs {direct}",
                    fit.loglik
                );
            }
        }
        for (s, (&c, &ps)) in counts.iter().zip(&p).enumerate() {
            let f = c as f64 / runs as f64;
            let se = (ps * (1.0 - ps) / runs as f64).sqrt();
            assert!(
                (f - ps).abs() < 4.0 * se + 2e-3,
                "{scheme:?} state {:?}: frequency {f} vs posterior {ps}",
                states[s]
            );
        }
    }
}

#[test]
fn per_layer_cut_counts_need_a_per_layer_source_and_a_tile_back_end() {
    let (n, d) = (10, 2);
    let (x, y) = problem(n, 5, 1);
    let x: Vec<f64> = x.chunks(5).flat_map(|r| r[..d].to_vec()).collect();
    let cfg = EboConfig {
        leaf_kernel: LeafKernel::TileCoding,
        n_layers: 3,
        cut_counts: CutCounts::PerLayer,
        ..EboConfig::push14()
    };
    let grids = TileGrids::draw(
        TileScheme::TileCoding,
        d,
        3,
        &mut ChaCha8Rng::seed_from_u64(1),
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut shared_src = TileGramSource::new(&x, n, &grids, &[3, 3], false);
    assert!(leaf_gibbs_with(
        &mut shared_src,
        n,
        d,
        &y,
        0.01,
        &[0, 1],
        &[3, 3],
        &cfg,
        &mut rng
    )
    .is_err());
    let mut laplace = LaplaceGrams {
        x: &x,
        n,
        d,
        norm: GroupNorm::L1,
    };
    assert!(leaf_gibbs_with(
        &mut laplace,
        n,
        d,
        &y,
        0.01,
        &[0, 1],
        &[3, 3],
        &cfg,
        &mut rng
    )
    .is_err());
    let exact = EboConfig {
        leaf_kernel: LeafKernel::ExactLaplace,
        ..cfg.clone()
    };
    assert!(exact.validate(d).is_err());
    assert!(crate::gibbs::leaf_gibbs(&x, d, &y, &[0, 1], &[3, 3], &exact, &mut rng).is_err());
    assert!(cfg.validate(d).is_ok());
    // The default is shared and survives a serde round trip; `cut_counts` may be omitted.
    assert_eq!(EboConfig::default().cut_counts, CutCounts::Shared);
    let json = serde_json::to_string(&cfg).unwrap();
    let back: EboConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back.cut_counts, CutCounts::PerLayer);
    let legacy: EboConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(legacy.cut_counts, CutCounts::Shared);
}

/// The per-layer tile Gram by its definition: entry `(i, j)` counts the layers in which rows
/// `i` and `j` share a cell of `dims`, layer `l` binned at `k[dim · L + l]`
/// ([`crate::tile::AxisGrid::bin`] of the clamped coordinate), times `1/L` (as the source
/// scales it).
fn direct_layer_gram(
    grids: &TileGrids,
    x: &[f64],
    n: usize,
    dims: &[usize],
    k: &[u32],
) -> Mat<f64> {
    let (d, layers) = (grids.dim(), grids.layers());
    let bin = |dd: usize, l: usize, r: usize| {
        grids
            .axis(dd, l, k[dd * layers + l])
            .bin(x[r * d + dd].clamp(0.0, 1.0))
    };
    let mut out = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for i in j..n {
            let shared = (0..layers)
                .filter(|&l| dims.iter().all(|&dd| bin(dd, l, i) == bin(dd, l, j)))
                .count();
            out[(i, j)] = shared as f64 * (1.0 / layers as f64);
        }
    }
    out
}

#[test]
fn one_layer_updates_of_the_per_layer_tile_gram_equal_the_full_recount() {
    // Per-layer counts on both sides of the dense/bucket switch; each single-variable change
    // (every layer of every dim of the group, a range of new counts) must give bit-for-bit
    // the full `gram` and the definition, for 1-, 2- and 3-dim groups and both schemes.
    let (n, d, layers) = (40, 4, 6);
    let mut x = points(n, d, 31);
    x[0] = 0.0;
    x[1] = 1.5;
    x[d] = x[0];
    for scheme in [TileScheme::TileCoding, TileScheme::MondrianGrid] {
        let grids = TileGrids::draw(scheme, d, layers, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let k: Vec<u32> = (0..d * layers)
            .map(|v| {
                if v / layers == 3 {
                    200
                } else {
                    rng.random_range(1..12)
                }
            })
            .collect();
        let mut src = TileGramSource::new(&x, n, &grids, &k, true);
        let groups: [&[usize]; 5] = [&[0], &[3], &[0, 2], &[1, 3], &[0, 1, 2]];
        for dims in groups {
            let mut cur = Mat::<f64>::zeros(n, n);
            src.gram(dims, &k, &mut cur);
            assert_eq!(
                lower_bits(&cur),
                lower_bits(&direct_layer_gram(&grids, &x, n, dims, &k))
            );
            for &dim in dims {
                for layer in 0..layers {
                    let var = dim * layers + layer;
                    for c in [1u32, k[var], k[var] + 1, 3 * k[var] + 2] {
                        let mut kk = k.clone();
                        kk[var] = c;
                        let mut fast = Mat::<f64>::zeros(n, n);
                        src.gram_one_var_changed(dims, &kk, var, &cur, &mut fast);
                        let mut full = Mat::<f64>::zeros(n, n);
                        src.gram(dims, &kk, &mut full);
                        assert_eq!(
                            lower_bits(&fast),
                            lower_bits(&full),
                            "{scheme:?} {dims:?} {var} {c}"
                        );
                        let direct = direct_layer_gram(&grids, &x, n, dims, &kk);
                        assert_eq!(
                            lower_bits(&fast),
                            lower_bits(&direct),
                            "{scheme:?} definition"
                        );
                    }
                }
            }
        }
        // After set_k the update starts from the new current counts.
        let var = 2 * layers + 1;
        src.set_k(var, 9);
        let mut k2 = k.clone();
        k2[var] = 9;
        let mut cur = Mat::<f64>::zeros(n, n);
        src.gram(&[0, 2], &k2, &mut cur);
        let mut kk = k2.clone();
        kk[var] = 4;
        let mut fast = Mat::<f64>::zeros(n, n);
        src.gram_one_var_changed(&[0, 2], &kk, var, &cur, &mut fast);
        let direct = direct_layer_gram(&grids, &x, n, &[0, 2], &kk);
        assert_eq!(
            lower_bits(&fast),
            lower_bits(&direct),
            "{scheme:?} after set_k"
        );
    }
}

/// The tile source without its one-layer update (every candidate Gram recounted in full).
struct FullRecount<'a>(TileGramSource<'a>);

impl GroupGrams for FullRecount<'_> {
    fn gram(&mut self, dims: &[usize], k: &[u32], out: &mut Mat<f64>) {
        self.0.gram(dims, k, out);
    }
    fn set_k(&mut self, var: usize, k: u32) {
        self.0.set_k(var, k);
    }
    fn layers(&self) -> Option<usize> {
        self.0.layers()
    }
}

/// A per-layer chain on the tile source and on [`FullRecount`] of it, from the same seed.
fn per_layer_chains(n: usize, layers: usize, sweeps: usize) -> (GenericFit, GenericFit) {
    let d = 4;
    let (x, y) = problem(n, d, 41);
    let cfg = EboConfig {
        leaf_kernel: LeafKernel::TileCoding,
        n_layers: layers,
        cut_counts: CutCounts::PerLayer,
        gibbs_sweeps: sweeps,
        ..EboConfig::push14()
    };
    let grids = TileGrids::draw(
        TileScheme::TileCoding,
        d,
        layers,
        &mut ChaCha8Rng::seed_from_u64(8),
    )
    .unwrap();
    let (z0, k0) = ([0usize, 0, 1, 2], [4u32, 6, 3, 8]);
    let mut fast = TileGramSource::new(&x, n, &grids, &k0, true);
    let mut full = FullRecount(TileGramSource::new(&x, n, &grids, &k0, true));
    let seed = || ChaCha8Rng::seed_from_u64(3);
    let a = leaf_gibbs_with(&mut fast, n, d, &y, 0.01, &z0, &k0, &cfg, &mut seed()).unwrap();
    let b = leaf_gibbs_with(&mut full, n, d, &y, 0.01, &z0, &k0, &cfg, &mut seed()).unwrap();
    (a, b)
}

#[test]
fn per_layer_chain_with_one_layer_updates_is_the_full_recount_chain() {
    let (a, b) = per_layer_chains(50, 12, 2);
    assert_eq!((&a.z, &a.k, &a.k_layers), (&b.z, &b.k, &b.k_layers));
    assert_eq!(a.loglik.to_bits(), b.loglik.to_bits());
    assert_eq!(lower_bits(&a.chol), lower_bits(&b.chol));
    // The chain moved some per-layer count away from its start.
    assert!(a
        .k_layers
        .unwrap()
        .iter()
        .any(|&v| ![4, 6, 3, 8].contains(&v)));
}
