//! The generic sampler and the tile Gram source against copies of their former, allocating
//! versions: the same chains, bit for bit, on fixed seeds.

use super::*;
use crate::config::{CutCounts, LeafKernel};
use crate::laplace::groups_of;
use crate::tile::{coordinate_order, scheme_of, TileGramSource, TileGrids, TileKernel, TileScheme};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// State of the generic sampler.
struct RefGeneric<'s, G: GroupGrams> {
    src: &'s mut G,
    n: usize,
    d: usize,
    ys: &'s [f64],
    noise: f64,
    z: Vec<usize>,
    k: Vec<u32>,
    grams: Vec<Option<Mat<f64>>>,
    /// Candidate covariance, then its factor (packed column-major `n × n`).
    work: Vec<f64>,
    rhs: Vec<f64>,
    chol: PackedCholesky,
    cur_ll: Option<f64>,
}

impl<G: GroupGrams> RefGeneric<'_, G> {
    fn dims_of(&self, label: usize, without: Option<usize>) -> Vec<usize> {
        (0..self.d)
            .filter(|&dd| self.z[dd] == label && Some(dd) != without)
            .collect()
    }

    fn gram_of(&mut self, dims: &[usize], k: &[u32]) -> Mat<f64> {
        let mut g = Mat::<f64>::zeros(self.n, self.n);
        self.src.gram(dims, k, &mut g);
        g
    }

    /// `log p(y)` of `(base − minus + plus)/kg + σ² I` (−∞ if not positive definite).
    fn loglik(
        &mut self,
        base: &Mat<f64>,
        minus: Option<&Mat<f64>>,
        plus: &Mat<f64>,
        kg: usize,
    ) -> f64 {
        let n = self.n;
        let inv = 1.0 / kg as f64;
        let ld = self.chol.ld();
        for c in 0..n {
            for r in c..n {
                let m = minus.map_or(0.0, |m| m[(r, c)]);
                self.work[c * ld + r] = (base[(r, c)] - m + plus[(r, c)]) * inv;
            }
            self.work[c * ld + c] += self.noise;
        }
        if !self.chol.factor(&mut self.work) {
            return f64::NEG_INFINITY;
        }
        self.chol.loglik(&self.work, self.ys, &mut self.rhs)
    }

    fn sum_except(&self, skip: Option<usize>) -> Mat<f64> {
        let mut s = Mat::<f64>::zeros(self.n, self.n);
        for (l, g) in self.grams.iter().enumerate() {
            if Some(l) != skip {
                if let Some(g) = g {
                    add_lower(&mut s, g);
                }
            }
        }
        s
    }

    /// One `z_dim` step: the candidates, priors and Gumbel draws of [`State::step_z`].
    fn step_z(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let m_labels = self.grams.len();
        let a = self.z[dim];
        let rest_a = self.dims_of(a, Some(dim));
        let k = self.k.clone();
        let gram_a_minus = (!rest_a.is_empty()).then(|| self.gram_of(&rest_a, &k));
        let mut base = self.sum_except(Some(a));
        if let Some(g) = &gram_a_minus {
            add_lower(&mut base, g);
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
        let mut best: Option<(usize, f64, f64, Mat<f64>)> = None;
        for (i, &l) in labels.iter().enumerate() {
            let mut dims = self.dims_of(l, Some(dim));
            dims.push(dim);
            dims.sort_unstable();
            let cand = self.gram_of(&dims, &k);
            let ll = match self.cur_ll {
                Some(cur) if l == a => cur,
                _ => {
                    let old = if l == a {
                        gram_a_minus.clone()
                    } else {
                        self.grams[l].clone()
                    };
                    self.loglik(&base, old.as_ref(), &cand, kg_minus)
                }
            };
            let w = ll + (counts[l] as f64 + cfg.alpha).ln();
            if w.is_finite() {
                let s = w + noise[i];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((l, s, ll, cand));
                }
            }
        }
        if let Some(empty) = empty {
            let cand = self.gram_of(&[dim], &k);
            let ll = match self.cur_ll {
                Some(cur) if counts[a] == 0 => cur,
                _ => self.loglik(&base, None, &cand, kg_minus + 1),
            };
            let prior = match cfg.new_group_prior {
                NewGroupPrior::Collapsed => cfg.alpha.ln() + ((m_labels - kg_minus) as f64).ln(),
                NewGroupPrior::Single => cfg.alpha.ln(),
            };
            let w = ll + prior;
            if w.is_finite() {
                let s = w + noise[labels.len()];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((empty, s, ll, cand));
                }
            }
        }
        let Some((l, _, ll, gram)) = best else {
            return Err(EboError::Numerical {
                what: "leaf Gibbs step z",
                reason: format!("no candidate label of dimension {dim} has a finite likelihood"),
            });
        };
        self.cur_ll = Some(ll);
        self.grams[a] = gram_a_minus;
        self.z[dim] = l;
        self.grams[l] = Some(gram);
        Ok(())
    }

    /// One `k_dim` step: the window, prior and Gumbel draws of [`State::step_k`].
    fn step_k(&mut self, dim: usize, cfg: &EboConfig, rng: &mut impl Rng) -> Result<()> {
        let g = self.z[dim];
        let dims = self.dims_of(g, None);
        let base = self.sum_except(Some(g));
        let kg = self.grams.iter().filter(|m| m.is_some()).count();
        let kd = self.k[dim];
        let lo = kd.saturating_sub(cfg.k_window).max(cfg.k_min);
        let hi = kd.saturating_add(cfg.k_window).min(cfg.k_max);
        let noise: Vec<f64> = (lo..=hi).map(|_| gumbel(rng)).collect();
        let mut best: Option<(u32, f64, f64, Option<Mat<f64>>)> = None;
        let mut kk = self.k.clone();
        for (i, c) in (lo..=hi).enumerate() {
            let (ll, gram) = match self.cur_ll {
                Some(cur) if c == kd => (cur, None),
                _ => {
                    kk[dim] = c;
                    let cand = self.gram_of(&dims, &kk);
                    (self.loglik(&base, None, &cand, kg), Some(cand))
                }
            };
            let w = ll + log_cut_prior(c, cfg.cut_prior_shape, cfg.cut_prior_scale);
            if w.is_finite() {
                let s = w + noise[i];
                if best.as_ref().is_none_or(|b| s > b.1) {
                    best = Some((c, s, ll, gram));
                }
            }
        }
        let (c, _, ll, gram) = best.ok_or_else(|| EboError::Numerical {
            what: "leaf Gibbs step k",
            reason: format!("no cut rate of dimension {dim} has a finite likelihood"),
        })?;
        self.k[dim] = c;
        self.src.set_k(dim, c);
        if let Some(gram) = gram {
            self.grams[g] = Some(gram);
        }
        self.cur_ll = Some(ll);
        Ok(())
    }
}

/// The former [`leaf_gibbs_with`] (a fresh Gram per candidate, cloned Grams): the reference.
/// The joint `(z, k)` Gibbs sampler of ch. 8 §3.4 over any [`GroupGrams`] source: the same
/// sweep order, candidate sets, priors (`ln(n_{m,¬d} + α)`, the new-group weight of §9 item 8,
/// `log NB(k_d)`) and Gumbel-max draws, in the same RNG order, as [`leaf_gibbs`], with the
/// likelihood `log N(ys | 0, Σ_m G_m / K_g + noise·I)`. `ys` are model-unit observations and
/// `noise` the model-unit noise variance; `n_labels` is `M`.
#[allow(clippy::too_many_arguments)]
pub(super) fn leaf_gibbs_with_reference<G: GroupGrams>(
    src: &mut G,
    n: usize,
    d: usize,
    ys: &[f64],
    noise: f64,
    z0: &[usize],
    k0: &[u32],
    cfg: &EboConfig,
    rng: &mut impl Rng,
) -> Result<GenericFit> {
    let m_labels = cfg.labels(d);
    if ys.len() != n || z0.len() != d || k0.len() != d {
        return Err(EboError::DimensionMismatch {
            what: "leaf_gibbs_with (y: n, z0 and k0: d)",
            expected: n + 2 * d,
            got: ys.len() + z0.len() + k0.len(),
        });
    }
    if let Some(&bad) = z0.iter().find(|&&l| l >= m_labels) {
        return Err(EboError::InvalidArgument {
            what: "leaf_gibbs_with z0",
            reason: format!("label {bad} ≥ M = {m_labels}"),
        });
    }
    let mut st = RefGeneric {
        src,
        n,
        d,
        ys,
        noise,
        z: z0.to_vec(),
        k: k0.to_vec(),
        grams: vec![None; m_labels],
        work: PackedCholesky::new(n).buffer(),
        rhs: vec![0.0; n],
        chol: PackedCholesky::new(n),
        cur_ll: None,
    };
    let k = st.k.clone();
    for l in 0..m_labels {
        let dims = st.dims_of(l, None);
        if !dims.is_empty() {
            st.grams[l] = Some(st.gram_of(&dims, &k));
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
    let sum = st.sum_except(None);
    let zero = Mat::<f64>::zeros(n, n);
    let kg = st.grams.iter().filter(|m| m.is_some()).count();
    let ll = st.loglik(&sum, None, &zero, kg);
    if !ll.is_finite() {
        return Err(EboError::Numerical {
            what: "leaf GP",
            reason: format!("final Gram of {n} points is not positive definite"),
        });
    }
    Ok(GenericFit {
        z: st.z,
        k: st.k,
        k_layers: None,
        loglik: ll,
        chol: st.chol.to_mat(&st.work),
    })
}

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

/// The former tile Gram source (fresh bins per candidate, per-layer key vectors, indexed
/// accumulation).
struct RefTileSource<'a> {
    x: &'a [f64],
    n: usize,
    grids: &'a TileGrids,
    k: Vec<u32>,
    bins: Vec<Vec<u32>>,
    order: Vec<u32>,
    tmp: Vec<u32>,
    counts: Vec<u32>,
}

impl<'a> RefTileSource<'a> {
    fn new(x: &'a [f64], n: usize, grids: &'a TileGrids, k: &[u32]) -> Self {
        let bins = (0..grids.dim())
            .map(|dim| old_bins(grids, x, n, dim, k[dim]))
            .collect();
        Self {
            x,
            n,
            grids,
            k: k.to_vec(),
            bins,
            order: Vec::with_capacity(n),
            tmp: vec![0; n],
            counts: Vec::new(),
        }
    }
}

/// Stable counting sort of `order` by `key[row]` (keys `< radix`), through `tmp`.
fn counting_sort(
    order: &mut [u32],
    key: &[u32],
    radix: usize,
    counts: &mut Vec<u32>,
    tmp: &mut [u32],
) {
    counts.clear();
    counts.resize(radix + 1, 0);
    for &r in order.iter() {
        counts[key[r as usize] as usize + 1] += 1;
    }
    for i in 1..counts.len() {
        counts[i] += counts[i - 1];
    }
    for &r in order.iter() {
        let c = &mut counts[key[r as usize] as usize];
        tmp[*c as usize] = r;
        *c += 1;
    }
    order.copy_from_slice(tmp);
}

impl GroupGrams for RefTileSource<'_> {
    fn gram(&mut self, dims: &[usize], k: &[u32], out: &mut Mat<f64>) {
        let n = self.n;
        for c in 0..n {
            out.col_as_slice_mut(c)[c..].fill(0.0);
        }
        let fresh: Vec<Option<Vec<u32>>> = dims
            .iter()
            .map(|&dd| (k[dd] != self.k[dd]).then(|| old_bins(self.grids, self.x, n, dd, k[dd])))
            .collect();
        let layers = self.grids.layers();
        let cols: Vec<&[u32]> = dims
            .iter()
            .enumerate()
            .map(|(j, &dd)| fresh[j].as_deref().unwrap_or(&self.bins[dd]))
            .collect();
        for layer in 0..layers {
            let keys: Vec<&[u32]> = cols
                .iter()
                .map(|b| &b[layer * n..(layer + 1) * n])
                .collect();
            // LSD radix sort of the rows by their bin tuple (stable: rows stay ascending inside
            // a cell), so that the rows of one cell are contiguous.
            self.order.clear();
            self.order.extend(0..n as u32);
            for (j, key) in keys.iter().enumerate().rev() {
                let radix = k[dims[j]] as usize + 2;
                counting_sort(&mut self.order, key, radix, &mut self.counts, &mut self.tmp);
            }
            let same = |a: u32, b: u32| keys.iter().all(|key| key[a as usize] == key[b as usize]);
            let mut s = 0;
            while s < n {
                let mut e = s + 1;
                while e < n && same(self.order[s], self.order[e]) {
                    e += 1;
                }
                for p in s..e {
                    let rp = self.order[p] as usize;
                    for &rq in &self.order[s..=p] {
                        out[(rp, rq as usize)] += 1.0;
                    }
                }
                s = e;
            }
        }
        let inv = 1.0 / layers as f64;
        for c in 0..n {
            out.col_as_slice_mut(c)[c..]
                .iter_mut()
                .for_each(|v| *v *= inv);
        }
    }

    fn set_k(&mut self, dim: usize, k: u32) {
        if self.k[dim] != k {
            self.k[dim] = k;
            self.bins[dim] = old_bins(self.grids, self.x, self.n, dim, k);
        }
    }
}

fn points(n: usize, d: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * d).map(|_| rng.random::<f64>()).collect()
}

fn bits(m: &Mat<f64>) -> Vec<u64> {
    (0..m.ncols())
        .flat_map(|c| m.col_as_slice(c).iter().map(|v| v.to_bits()))
        .collect()
}

fn assert_same_fit(a: &GenericFit, b: &GenericFit, z0: &[usize], k0: &[u32], what: &str) {
    assert_eq!(a.z, b.z, "{what}: z");
    assert_eq!(a.k, b.k, "{what}: k");
    assert_eq!(
        a.loglik.to_bits(),
        b.loglik.to_bits(),
        "{what}: log-likelihood"
    );
    assert_eq!(bits(&a.chol), bits(&b.chol), "{what}: Cholesky factor");
    assert!(a.z != z0 && a.k != k0, "{what}: the chain moved z and k");
}

fn problem(n: usize, d: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let x = points(n, d, seed);
    let y = (0..n)
        .map(|i| (5.0 * x[i * d] * x[i * d + 1]).sin() + x[i * d + 3])
        .collect();
    (x, y)
}

const Z0: [usize; 5] = [0, 1, 2, 3, 4];
const K0: [u32; 5] = [5, 8, 3, 10, 6];

#[test]
fn generic_sampler_on_tile_grams_is_the_former_chain_bit_for_bit() {
    let (n, d) = (40, 5);
    // Small cut counts take the dense pair-count path, large ones the bucket path (one-dim
    // groups above 32 cells, larger groups above 256).
    let big = [40u32, 60, 35, 50, 45];
    for (seed, kernel, k0) in [
        (1u64, LeafKernel::TileCoding, K0),
        (2, LeafKernel::TileCoding, big),
        (3, LeafKernel::MondrianGrid, K0),
        (4, LeafKernel::MondrianGrid, big),
    ] {
        let (x, y) = problem(n, d, seed);
        let cfg = EboConfig {
            noise_sd: 0.1,
            gibbs_sweeps: 3,
            leaf_kernel: kernel,
            n_layers: 12,
            ..EboConfig::push14()
        };
        let grids = TileGrids::draw(
            scheme_of(&cfg).unwrap(),
            d,
            cfg.n_layers,
            &mut ChaCha8Rng::seed_from_u64(50 + seed),
        )
        .unwrap();
        let mut new_src = TileGramSource::new(&x, n, &grids, &k0, false);
        let mut rng_a = ChaCha8Rng::seed_from_u64(100 + seed);
        let a = leaf_gibbs_with(&mut new_src, n, d, &y, 0.01, &Z0, &k0, &cfg, &mut rng_a).unwrap();
        let mut old_src = RefTileSource::new(&x, n, &grids, &k0);
        let mut rng_b = ChaCha8Rng::seed_from_u64(100 + seed);
        let b = leaf_gibbs_with_reference(&mut old_src, n, d, &y, 0.01, &Z0, &k0, &cfg, &mut rng_b)
            .unwrap();
        assert_same_fit(&a, &b, &Z0, &k0, &format!("{kernel:?} seed {seed}"));
        assert_eq!(rng_a.next_u64(), rng_b.next_u64(), "same random draws");
    }
}

#[test]
fn tile_grams_of_every_group_shape_and_path_match_the_former_source() {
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
        let mut old_src = RefTileSource::new(&x, n, &grids, &k);
        let groups: [&[usize]; 8] = [&[], &[0], &[2], &[3], &[0, 1], &[1, 2], &[2, 3], &[0, 1, 3]];
        for dims in groups {
            for kk in [k, [3, 14, 40, 300], [2, 60, 2, 9]] {
                let (mut a, mut b) = (Mat::<f64>::zeros(n, n), Mat::<f64>::zeros(n, n));
                new_src.gram(dims, &kk, &mut a);
                old_src.gram(dims, &kk, &mut b);
                let lower = |m: &Mat<f64>| -> Vec<u64> {
                    (0..n)
                        .flat_map(|c| m.col_as_slice(c)[c..].to_vec())
                        .map(f64::to_bits)
                        .collect()
                };
                assert_eq!(lower(&a), lower(&b), "{scheme:?} {dims:?} {kk:?}");
            }
        }
        // After a cut-count change the cached bins are the fresh ones.
        new_src.set_k(1, 20);
        old_src.set_k(1, 20);
        let (mut a, mut b) = (Mat::<f64>::zeros(n, n), Mat::<f64>::zeros(n, n));
        new_src.gram(&[1, 2], &[2, 20, 31, 300], &mut a);
        old_src.gram(&[1, 2], &[2, 20, 31, 300], &mut b);
        assert_eq!(bits(&a), bits(&b), "{scheme:?} after set_k");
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

#[test]
fn generic_sampler_on_laplace_grams_is_the_former_chain_bit_for_bit() {
    let (n, d) = (30, 5);
    for (seed, norm) in [(5u64, GroupNorm::L1), (6, GroupNorm::L2)] {
        let (x, y) = problem(n, d, seed);
        let cfg = EboConfig {
            noise_sd: 0.1,
            gibbs_sweeps: 3,
            group_norm: norm,
            ..EboConfig::push14()
        };
        let fit = |reference: bool| {
            let mut src = LaplaceGrams { x: &x, n, d, norm };
            let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
            let f = if reference {
                leaf_gibbs_with_reference(&mut src, n, d, &y, 0.01, &Z0, &K0, &cfg, &mut rng)
            } else {
                leaf_gibbs_with(&mut src, n, d, &y, 0.01, &Z0, &K0, &cfg, &mut rng)
            };
            (f.unwrap(), rng.next_u64())
        };
        let ((a, ra), (b, rb)) = (fit(false), fit(true));
        assert_same_fit(&a, &b, &Z0, &K0, &format!("{norm:?} seed {seed}"));
        assert_eq!(ra, rb, "same random draws");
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
