//! The sparse tile back-ends of the per-leaf TileGP (ch. 8 §3.3, back-end 2): `TileCoding`
//! (a uniform grid of `k_d` cells per unit length with a random offset, per layer) and
//! `MondrianGrid` (`k_d` iid uniform cut positions per layer).
//!
//! Feature map (§3.3): for group `A_m` and layer `i` the per-dimension bins of the dims in
//! `A_m` define cells (their Cartesian product); `φ(x)` has one entry `1/sqrt(L·K_g)` per
//! `(group, layer)`, at the cell `x^{A_m}` occupies. Hence
//! `κ_L(x, x') = (1/(L K_g)) Σ_m Σ_i χ_{m,i}(x, x')` with `χ = 1` iff `x^{A_m}` and `x'^{A_m}`
//! share the cell, and `κ(x, x) = 1`.
//!
//! Choices (spec §3.3 and §9 item 5):
//! - the grids are laid over the GLOBAL unit box (`w_d = 1`, `l_d = 0`), so every leaf's `k`
//!   means the same number of cells per unit length and the synchronised `k` is meaningful;
//!   inputs are clamped to `[0, 1]`;
//! - one `k_d` is shared by all layers (the recommended simplification): a TileCoding layer has
//!   cells of width `1/k_d` with offset `u_{d,i}/k_d`, `u_{d,i} ~ U[0, 1)`; a MondrianGrid
//!   layer has the first `k_d` cuts of an iid `U[0, 1]` stream of its own;
//! - the random choices (`u_{d,i}` and the cut-stream seeds) are drawn once per leaf from the
//!   leaf's seeded RNG ([`TileGrids::draw`]) and kept for the whole Gibbs chain (common random
//!   numbers), so the `k_d` step compares like with like: `k_d → k_d + 1` adds one cut to a
//!   Mondrian layer and rescales a tile-coding layer;
//! - the leaf GP is solved in dual form: the Gram `ΦΦᵀ` is accumulated from cell-id buckets
//!   (points sharing a cell), never from dense feature vectors, and factored with the same
//!   Cholesky as the exact Laplace back-end (fine for leaf sizes up to ~1000).
//!
//! Fixed-`k` limits (§4, tested): tile coding gives the hat kernel `Π_d max(0, 1 − k_d|Δ_d|)`
//! per group; a Mondrian grid with `k_d` cuts gives `Π_d (1 − |Δ_d|)^{k_d}`, and with
//! `Poisson(λ_d)` cuts per layer the Laplace kernel `exp(−Σ λ_d|Δ_d|)` (the Lemma).

use crate::config::{EboConfig, LeafKernel};
use crate::error::{EboError, Result};
use crate::gibbs::{leaf_gibbs_with, LeafFit};
use crate::laplace::{groups_of, model_units, AdditiveLaplace, LeafGp, ModelUnits};
use faer::Mat;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Which sparse tile back-end (ch. 8 §3.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TileScheme {
    /// Uniform grid of `k_d` cells per unit length with a random offset per layer.
    TileCoding,
    /// `k_d` iid uniform cut positions per layer.
    MondrianGrid,
}

/// One axis of one layer: how a coordinate is binned (ch. 8 §3.3, §4).
#[derive(Debug, Clone, PartialEq)]
pub enum AxisGrid {
    /// Cells `[offset + j·width, offset + (j+1)·width)`, `j ∈ Z` (tile coding, random binning).
    Uniform {
        /// Position of one cell boundary.
        offset: f64,
        /// Cell width.
        width: f64,
    },
    /// Sorted cut positions; the bin is the number of cuts below `x` (Mondrian grid).
    Cuts(Vec<f64>),
}

impl AxisGrid {
    /// The bin index of `x`.
    pub fn bin(&self, x: f64) -> i64 {
        match self {
            AxisGrid::Uniform { offset, width } => ((x - offset) / width).floor() as i64,
            AxisGrid::Cuts(c) => c.partition_point(|&v| v < x) as i64,
        }
    }
}

/// SplitMix64 finaliser of position `j` of the stream `seed` (a counter-based generator, so a
/// layer's `j`-th cut does not depend on how many cuts are asked for).
fn splitmix(seed: u64, j: u64) -> u64 {
    let mut z = seed.wrapping_add((j + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The random choices of the grids of one leaf, for `d` dims × `L` layers (ch. 8 §3.3): the
/// offset fractions `u_{d,i} ∈ [0, 1)` (tile coding) or the cut-stream seeds (Mondrian grid).
#[derive(Debug, Clone, PartialEq)]
pub struct TileGrids {
    scheme: TileScheme,
    d: usize,
    layers: usize,
    /// `u_{d,i}` (index `dim * layers + layer`), tile coding.
    u: Vec<f64>,
    /// Cut-stream seeds (same index), Mondrian grid.
    seeds: Vec<u64>,
}

impl TileGrids {
    /// Draws the grids of `d` dims and `layers` layers from `rng` (every random choice of the
    /// back-end comes from here). Errors on `d = 0` or `layers = 0`.
    pub fn draw(scheme: TileScheme, d: usize, layers: usize, rng: &mut impl Rng) -> Result<Self> {
        if d == 0 || layers == 0 {
            return Err(EboError::InvalidArgument {
                what: "TileGrids::draw",
                reason: format!("need d ≥ 1 and L ≥ 1 layers, got d = {d}, L = {layers}"),
            });
        }
        let (u, seeds) = match scheme {
            TileScheme::TileCoding => ((0..d * layers).map(|_| rng.random()).collect(), vec![]),
            TileScheme::MondrianGrid => (vec![], (0..d * layers).map(|_| rng.random()).collect()),
        };
        Ok(Self {
            scheme,
            d,
            layers,
            u,
            seeds,
        })
    }

    /// The back-end.
    pub fn scheme(&self) -> TileScheme {
        self.scheme
    }

    /// `L`.
    pub fn layers(&self) -> usize {
        self.layers
    }

    /// Number of input dimensions.
    pub fn dim(&self) -> usize {
        self.d
    }

    /// The grid of `(dim, layer)` with `k` cuts (cells) per unit length.
    pub fn axis(&self, dim: usize, layer: usize, k: u32) -> AxisGrid {
        let i = dim * self.layers + layer;
        let kf = f64::from(k.max(1));
        match self.scheme {
            TileScheme::TileCoding => AxisGrid::Uniform {
                offset: self.u[i] / kf,
                width: 1.0 / kf,
            },
            TileScheme::MondrianGrid => {
                let mut c: Vec<f64> = (0..u64::from(k))
                    .map(|j| {
                        (splitmix(self.seeds[i], j) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
                    })
                    .collect();
                c.sort_unstable_by(f64::total_cmp);
                AxisGrid::Cuts(c)
            }
        }
    }

    /// Shifted bin (`≥ 0`, `< k + 2`) of a coordinate clamped to `[0, 1]`.
    fn shifted_bin(axis: &AxisGrid, x: f64) -> u32 {
        (axis.bin(x.clamp(0.0, 1.0)) + 1).max(0) as u32
    }

    /// Shifted bins of `dim` with `k` cuts for the points `x` (row-major `n × d`), layer-major
    /// (`layer * n + row`).
    pub(crate) fn bins(&self, x: &[f64], n: usize, dim: usize, k: u32) -> Vec<u32> {
        let mut out = Vec::with_capacity(self.layers * n);
        for layer in 0..self.layers {
            let axis = self.axis(dim, layer, k);
            out.extend((0..n).map(|r| Self::shifted_bin(&axis, x[r * self.d + dim])));
        }
        out
    }
}

/// Encodes the per-dimension bins of a group into one cell id: exact mixed radix (radix
/// `k_d + 2`) when the product of the radices fits in 64 bits, else a 64-bit hash.
#[derive(Debug, Clone)]
struct CellCoder {
    radices: Vec<u64>,
    exact: bool,
}

impl CellCoder {
    fn new(ks: impl Iterator<Item = u32>) -> Self {
        let radices: Vec<u64> = ks.map(|k| u64::from(k) + 2).collect();
        let exact = radices
            .iter()
            .try_fold(1u64, |acc, &r| acc.checked_mul(r))
            .is_some();
        Self { radices, exact }
    }

    #[inline]
    fn push(&self, id: u64, j: usize, bin: u32) -> u64 {
        if self.exact {
            id * self.radices[j] + u64::from(bin)
        } else {
            splitmix(id ^ 0x5851_F42D_4C95_7F2D, u64::from(bin))
        }
    }
}

/// The Gram caches of the tile back-end for the Gibbs sampler: per-dimension training bins at
/// the current `k_d` (ch. 8 §3.4 "Speed", tile analogue of the `E_d` caches).
pub(crate) struct TileGramSource<'a> {
    x: &'a [f64],
    n: usize,
    grids: &'a TileGrids,
    k: Vec<u32>,
    bins: Vec<Vec<u32>>,
    /// Scratch of the per-layer counting sort: row order, its copy, and bin counts.
    order: Vec<u32>,
    tmp: Vec<u32>,
    counts: Vec<u32>,
}

impl<'a> TileGramSource<'a> {
    pub(crate) fn new(x: &'a [f64], n: usize, grids: &'a TileGrids, k: &[u32]) -> Self {
        let bins = (0..grids.d)
            .map(|dim| grids.bins(x, n, dim, k[dim]))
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

impl crate::gibbs::GroupGrams for TileGramSource<'_> {
    fn gram(&mut self, dims: &[usize], k: &[u32], out: &mut Mat<f64>) {
        let n = self.n;
        for c in 0..n {
            out.col_as_slice_mut(c)[c..].fill(0.0);
        }
        let fresh: Vec<Option<Vec<u32>>> = dims
            .iter()
            .map(|&dd| (k[dd] != self.k[dd]).then(|| self.grids.bins(self.x, n, dd, k[dd])))
            .collect();
        let layers = self.grids.layers;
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
            self.bins[dim] = self.grids.bins(self.x, self.n, dim, k);
        }
    }
}

/// The fitted TileGP kernel of one leaf: grids, grouping, cut counts and, per
/// `(group, layer)`, the training points sorted by cell id (ch. 8 §3.3). Cross-covariances
/// `κ(x, X)` are read from these buckets in `O(L·K_g·(|A_m| + log n + bucket))`.
#[derive(Debug, Clone)]
pub struct TileKernel {
    grids: TileGrids,
    groups: Vec<Vec<usize>>,
    k: Vec<u32>,
    /// Axis grids, index `dim * L + layer`.
    axes: Vec<AxisGrid>,
    coders: Vec<CellCoder>,
    /// Sorted `(cell id, training row)`, index `group * L + layer`.
    buckets: Vec<Vec<(u64, u32)>>,
}

impl TileKernel {
    /// Builds the kernel of `groups` (non-empty, dims of `0..d`) and cut counts `k` on the
    /// training inputs `x` (row-major `n × d`).
    pub fn new(grids: TileGrids, groups: Vec<Vec<usize>>, k: &[u32], x: &[f64]) -> Result<Self> {
        let d = grids.d;
        if k.len() != d || x.len() % d != 0 {
            return Err(EboError::DimensionMismatch {
                what: "TileKernel cut counts (d) / inputs (n × d)",
                expected: d,
                got: if k.len() != d { k.len() } else { x.len() },
            });
        }
        if let Some(g) = groups
            .iter()
            .find(|g| g.is_empty() || g.iter().any(|&v| v >= d))
        {
            return Err(EboError::InvalidArgument {
                what: "TileKernel groups",
                reason: format!("group {g:?} is empty or names a dim ≥ {d}"),
            });
        }
        let layers = grids.layers;
        let axes = (0..d)
            .flat_map(|dim| (0..layers).map(move |layer| (dim, layer)))
            .map(|(dim, layer)| grids.axis(dim, layer, k[dim]))
            .collect();
        let coders = groups
            .iter()
            .map(|g| CellCoder::new(g.iter().map(|&dd| k[dd])))
            .collect();
        let mut me = Self {
            grids,
            groups,
            k: k.to_vec(),
            axes,
            coders,
            buckets: Vec::new(),
        };
        let n = x.len() / d;
        let mut buckets = Vec::with_capacity(me.groups.len() * layers);
        for m in 0..me.groups.len() {
            for layer in 0..layers {
                let mut b: Vec<(u64, u32)> = (0..n)
                    .map(|r| (me.cell(m, layer, &x[r * d..(r + 1) * d]), r as u32))
                    .collect();
                b.sort_unstable();
                buckets.push(b);
            }
        }
        me.buckets = buckets;
        Ok(me)
    }

    /// Non-empty groups.
    pub fn groups(&self) -> &[Vec<usize>] {
        &self.groups
    }

    /// Cut counts per unit length.
    pub fn k(&self) -> &[u32] {
        &self.k
    }

    /// `L`.
    pub fn layers(&self) -> usize {
        self.grids.layers
    }

    /// The grids.
    pub fn grids(&self) -> &TileGrids {
        &self.grids
    }

    /// Cell id of `x` (full-length point) in group `m`, layer `layer`.
    pub fn cell(&self, m: usize, layer: usize, x: &[f64]) -> u64 {
        let l = self.grids.layers;
        let coder = &self.coders[m];
        self.groups[m]
            .iter()
            .enumerate()
            .fold(0u64, |id, (j, &dd)| {
                coder.push(
                    id,
                    j,
                    TileGrids::shifted_bin(&self.axes[dd * l + layer], x[dd]),
                )
            })
    }

    /// The non-zero features of `x` as `(group, layer, cell id)` keys; each has the value
    /// `1/sqrt(L·K_g)` (§3.3). For tests against an explicit `Φ`.
    pub fn feature_keys(&self, x: &[f64]) -> Vec<(usize, usize, u64)> {
        (0..self.groups.len())
            .flat_map(|m| (0..self.grids.layers).map(move |i| (m, i)))
            .map(|(m, i)| (m, i, self.cell(m, i, x)))
            .collect()
    }

    /// Group `m`'s component `(1/L) Σ_i χ_{m,i}(a, b)` (full-length points).
    pub fn component(&self, m: usize, a: &[f64], b: &[f64]) -> f64 {
        let l = self.grids.layers;
        let shared = (0..l)
            .filter(|&i| self.cell(m, i, a) == self.cell(m, i, b))
            .count();
        shared as f64 / l as f64
    }

    /// `κ_L(a, b) = (1/K_g) Σ_m component` (unit prior variance, `κ(x, x) = 1`).
    pub fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        let kg = self.groups.len() as f64;
        (0..self.groups.len())
            .map(|m| self.component(m, a, b))
            .sum::<f64>()
            / kg
    }

    /// Adds group `m`'s component between `x` and every training row to `out` (length `n`),
    /// from the buckets.
    pub fn add_component_row(&self, m: usize, x: &[f64], out: &mut [f64]) {
        let l = self.grids.layers;
        let w = 1.0 / l as f64;
        for i in 0..l {
            let id = self.cell(m, i, x);
            let b = &self.buckets[m * l + i];
            let s = b.partition_point(|p| p.0 < id);
            for p in &b[s..] {
                if p.0 != id {
                    break;
                }
                out[p.1 as usize] += w;
            }
        }
    }

    /// The Gram `(1/K_g) Σ_m G_m` of the training rows in the lower triangle of an `n × n`
    /// matrix, from the buckets (no dense features).
    pub fn train_gram(&self, n: usize) -> Mat<f64> {
        let l = self.grids.layers;
        let mut out = Mat::<f64>::zeros(n, n);
        for b in &self.buckets {
            let mut s = 0;
            while s < b.len() {
                let mut e = s + 1;
                while e < b.len() && b[e].0 == b[s].0 {
                    e += 1;
                }
                for p in s..e {
                    for q in s..=p {
                        out[(b[p].1 as usize, b[q].1 as usize)] += 1.0;
                    }
                }
                s = e;
            }
        }
        let inv = 1.0 / (l * self.groups.len()) as f64;
        for c in 0..n {
            out.col_as_slice_mut(c)[c..]
                .iter_mut()
                .for_each(|v| *v *= inv);
        }
        out
    }
}

/// The leaf Gibbs sampler and fit under a tile back-end (ch. 8 §3.3–3.4): draws the leaf's
/// grids from `rng` (`cfg.n_layers` layers), runs [`crate::gibbs::leaf_gibbs_with`] on the
/// tile Grams, and returns the final `(z, k)` with the TileGP of the leaf. Called through
/// [`crate::gibbs::leaf_gibbs`], which checks the leaf data's shape for both back-ends.
pub(crate) fn tile_leaf_gibbs(
    x: &[f64],
    d: usize,
    y: &[f64],
    z0: &[usize],
    k0: &[u32],
    cfg: &EboConfig,
    rng: &mut impl Rng,
) -> Result<LeafFit> {
    let n = y.len();
    let grids = TileGrids::draw(scheme_of(cfg)?, d, cfg.n_layers, rng)?;
    let ModelUnits {
        ys,
        noise_var: noise,
        shift: y_shift,
        scale: y_scale,
    } = model_units(y, cfg.standardize_y, cfg.noise_sd * cfg.noise_sd);
    let fit = {
        let mut src = TileGramSource::new(x, n, &grids, k0);
        leaf_gibbs_with(&mut src, n, d, &ys, noise, z0, k0, cfg, rng)?
    };
    let tk = TileKernel::new(grids, groups_of(&fit.z), &fit.k, x)?;
    let gp = LeafGp::from_chol_tile(
        x.to_vec(),
        d,
        &ys,
        &fit.z,
        &fit.k,
        tk,
        noise,
        fit.chol,
        y_shift,
        y_scale,
    )?;
    Ok(LeafFit {
        z: fit.z,
        k: fit.k,
        gp,
    })
}

/// The tile scheme of `cfg.leaf_kernel` (an error for the exact Laplace back-end).
pub fn scheme_of(cfg: &EboConfig) -> Result<TileScheme> {
    match cfg.leaf_kernel {
        LeafKernel::TileCoding => Ok(TileScheme::TileCoding),
        LeafKernel::MondrianGrid => Ok(TileScheme::MondrianGrid),
        LeafKernel::ExactLaplace => Err(EboError::InvalidArgument {
            what: "EboConfig::leaf_kernel",
            reason: "ExactLaplace is not a tile back-end".into(),
        }),
    }
}

/// Fits a leaf at fixed `(z, k)` under `cfg.leaf_kernel` (no Gibbs; `gibbs_sweeps = 0`):
/// the exact Laplace GP, or the TileGP with grids drawn from `rng`.
#[allow(clippy::too_many_arguments)]
pub fn fit_leaf_fixed(
    x: &[f64],
    d: usize,
    y: &[f64],
    z: &[usize],
    k: &[u32],
    cfg: &EboConfig,
    rng: &mut impl Rng,
) -> Result<LeafGp> {
    let noise = cfg.noise_sd * cfg.noise_sd;
    match cfg.leaf_kernel {
        LeafKernel::ExactLaplace => LeafGp::fit(
            x.to_vec(),
            d,
            y,
            AdditiveLaplace::new(z, k, cfg.group_norm),
            noise,
            cfg.standardize_y,
        ),
        LeafKernel::TileCoding | LeafKernel::MondrianGrid => {
            let grids = TileGrids::draw(scheme_of(cfg)?, d, cfg.n_layers, rng)?;
            LeafGp::fit_tile(x.to_vec(), d, y, z, k, grids, noise, cfg.standardize_y)
        }
    }
}
