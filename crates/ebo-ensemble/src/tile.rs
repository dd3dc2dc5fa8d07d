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
//! `Poisson(λ_d)` cuts per layer the Laplace kernel `exp(−Σ λ_d|Δ_d|)` (the Lemma). The joint
//! Mondrian-process partition of §8.4.7 ([`mondrian_process_cells`], not a back-end) gives the
//! Laplace kernel `exp(−λ Σ_d |Δ_d|)` as well.

use crate::config::{CutCounts, EboConfig, LeafKernel};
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

/// One Mondrian-process tree `MP(λ, [lo, hi])` (Roy & Teh 2009), restricted to the cells
/// that hold the given points: the "Mondrian feature" of thesis §8.4.7 (Fig. 8-7, the fourth
/// kind of random feature next to tile coding, Mondrian grids and random binning; Lakshminarayanan
/// et al. 2014, Balog et al. 2016). It partitions all dimensions jointly, so it is not a back-end
/// of the per-dimension grids above; it is here for the §4 kernel facts.
///
/// Generative process: a cell `B` born at time `τ` waits `E ~ Exp(LD(B))`, `LD(B) = Σ_d (hi_d −
/// lo_d)` its linear dimension; if `τ + E > λ` it is a leaf, otherwise it is cut along dimension
/// `d` with probability `(hi_d − lo_d)/LD(B)` at `u ~ U[lo_d, hi_d]`, and both children are born
/// at `τ + E`. Only cells holding at least two of the points are simulated (the sub-trees of
/// empty or single-point cells do not change which points share a leaf).
///
/// `x` holds `n × d` row-major points inside the box; the result labels each point with its
/// leaf (equal labels iff same leaf). The Mondrian kernel (Balog et al. 2016):
/// `P(x, x' share a leaf) = exp(−λ Σ_d |x_d − x'_d|)`, whatever box holds both (tested).
/// Errors on `d = 0`, a length of `x` not a multiple of `d`, a box that is not `d`-dimensional
/// with `lo < hi` finite, a point outside the box, or a lifetime that is negative or not finite.
pub fn mondrian_process_cells(
    x: &[f64],
    d: usize,
    lo: &[f64],
    hi: &[f64],
    lifetime: f64,
    rng: &mut impl Rng,
) -> Result<Vec<usize>> {
    let what = "mondrian_process_cells";
    let bad = |reason: String| Err(EboError::InvalidArgument { what, reason });
    if d == 0 || x.len() % d != 0 {
        return bad(format!(
            "need d ≥ 1 dividing |x|, got d = {d}, |x| = {}",
            x.len()
        ));
    }
    if lo.len() != d || hi.len() != d {
        return bad(format!(
            "box of {} × {} bounds for d = {d}",
            lo.len(),
            hi.len()
        ));
    }
    if !lo
        .iter()
        .zip(hi)
        .all(|(l, h)| l.is_finite() && h.is_finite() && l < h)
    {
        return bad(format!("need finite lo < hi, got {lo:?}, {hi:?}"));
    }
    if !(lifetime.is_finite() && lifetime >= 0.0) {
        return bad(format!("lifetime {lifetime}: need a finite λ ≥ 0"));
    }
    let n = x.len() / d;
    if let Some(i) =
        (0..n).find(|&i| (0..d).any(|j| !(x[i * d + j] >= lo[j] && x[i * d + j] <= hi[j])))
    {
        return bad(format!(
            "point {i} = {:?} is outside the box",
            &x[i * d..(i + 1) * d]
        ));
    }
    let mut labels = vec![0usize; n];
    let mut next = 0usize;
    // (lo, hi, birth time, points) of the cells still to simulate.
    let mut stack = vec![(
        lo.to_vec(),
        hi.to_vec(),
        0.0f64,
        (0..n).collect::<Vec<usize>>(),
    )];
    while let Some((mut clo, mut chi, mut birth, mut pts)) = stack.pop() {
        while pts.len() > 1 {
            let ld: f64 = clo.iter().zip(&chi).map(|(l, h)| h - l).sum();
            birth += -(1.0 - rng.random::<f64>()).ln() / ld;
            if birth > lifetime {
                break;
            }
            let mut pick = rng.random::<f64>() * ld;
            let mut dim = d - 1;
            for j in 0..d {
                let side = chi[j] - clo[j];
                if pick < side {
                    dim = j;
                    break;
                }
                pick -= side;
            }
            let cut = clo[dim] + rng.random::<f64>() * (chi[dim] - clo[dim]);
            let (left, right): (Vec<usize>, Vec<usize>) =
                pts.iter().partition(|&&i| x[i * d + dim] < cut);
            if left.is_empty() || right.is_empty() {
                // Keep following the side with the points; the other cell is empty.
                if left.is_empty() {
                    clo[dim] = cut;
                } else {
                    chi[dim] = cut;
                }
                continue;
            }
            let mut rlo = clo.clone();
            rlo[dim] = cut;
            stack.push((rlo, chi.clone(), birth, right));
            chi[dim] = cut;
            pts = left;
        }
        for &i in &pts {
            labels[i] = next;
        }
        next += 1;
    }
    Ok(labels)
}

/// The first `k` cuts of the Mondrian cut stream `seed` (iid `U[0, 1)`), sorted, into `out`.
fn mondrian_cuts_into(seed: u64, k: u32, out: &mut Vec<f64>) {
    out.clear();
    out.extend(
        (0..u64::from(k)).map(|j| (splitmix(seed, j) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)),
    );
    out.sort_unstable_by(f64::total_cmp);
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
                let mut c = Vec::with_capacity(k as usize);
                mondrian_cuts_into(self.seeds[i], k, &mut c);
                AxisGrid::Cuts(c)
            }
        }
    }

    /// Shifted bin (`≥ 0`, `< k + 2`) of a coordinate clamped to `[0, 1]`.
    fn shifted_bin(axis: &AxisGrid, x: f64) -> u32 {
        (axis.bin(x.clamp(0.0, 1.0)) + 1).max(0) as u32
    }

    /// Shifted bins (`≥ 0`, `< k + 2`: [`AxisGrid::bin`] of the coordinate clamped to
    /// `[0, 1]`, plus one) of `dim` with `k` cuts for the points `x` (row-major `n × d`),
    /// layer-major (`layer * n + row`), written into `out`; `x_order` is the rows sorted by
    /// their clamped coordinate ([`coordinate_order`]) and `cuts` scratch for the Mondrian cut
    /// positions (no allocation once both have grown to size). A Mondrian layer's bins are
    /// counted in one merge of its sorted cuts with `x_order` instead of a binary search each.
    /// (The sampler's source fills layers one at a time, [`TileGrids::layer_bins_into`].)
    #[cfg(test)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn bins_into(
        &self,
        x: &[f64],
        n: usize,
        dim: usize,
        k: u32,
        x_order: &[u32],
        out: &mut Vec<u32>,
        cuts: &mut Vec<f64>,
    ) {
        out.clear();
        out.resize(self.layers * n, 0);
        for (layer, o) in out.chunks_exact_mut(n.max(1)).enumerate().take(self.layers) {
            self.layer_bins_into(x, dim, layer, k, x_order, o, cuts);
        }
    }

    /// The bins of one layer of [`TileGrids::bins_into`] (`out`: one per row).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn layer_bins_into(
        &self,
        x: &[f64],
        dim: usize,
        layer: usize,
        k: u32,
        x_order: &[u32],
        out: &mut [u32],
        cuts: &mut Vec<f64>,
    ) {
        let coord = |r: usize| x[r * self.d + dim].clamp(0.0, 1.0);
        match self.scheme {
            TileScheme::TileCoding => {
                let AxisGrid::Uniform { offset, width } = self.axis(dim, layer, k) else {
                    unreachable!("tile coding axes are uniform")
                };
                for (r, o) in out.iter_mut().enumerate() {
                    *o = (floor_i64((coord(r) - offset) / width) + 1).max(0) as u32;
                }
            }
            TileScheme::MondrianGrid => {
                mondrian_cuts_into(self.seeds[dim * self.layers + layer], k, cuts);
                // `partition_point(c < v)` = the number of cuts below `v`, non-decreasing in
                // `v`.
                let mut j = 0;
                for &r in x_order {
                    let v = coord(r as usize);
                    if v.is_nan() {
                        out[r as usize] = 1;
                        continue;
                    }
                    while j < cuts.len() && cuts[j] < v {
                        j += 1;
                    }
                    out[r as usize] = j as u32 + 1;
                }
            }
        }
    }
}

/// Cut count of `(dim, layer)` in `k`: one per dim (`k.len() = d`, shared by the layers) or
/// one per `(dim, layer)` (index `dim · L + layer`).
#[inline]
pub(crate) fn layer_k(k: &[u32], d: usize, layers: usize, dim: usize, layer: usize) -> u32 {
    if k.len() == d {
        k[dim]
    } else {
        k[dim * layers + layer]
    }
}

/// `t.floor() as i64` (saturating) without a libm call.
#[inline]
fn floor_i64(t: f64) -> i64 {
    let i = t as i64;
    if (i as f64) > t {
        i.saturating_sub(1)
    } else {
        i
    }
}

/// The rows `0..n` of `x` (row-major `n × d`) sorted by their coordinate `dim` clamped to
/// `[0, 1]` (total order, ties by row): every bin of `dim` is non-decreasing along it.
pub(crate) fn coordinate_order(x: &[f64], n: usize, d: usize, dim: usize) -> Vec<u32> {
    let mut o: Vec<u32> = (0..n as u32).collect();
    o.sort_by(|&a, &b| {
        let (va, vb) = (
            x[a as usize * d + dim].clamp(0.0, 1.0),
            x[b as usize * d + dim].clamp(0.0, 1.0),
        );
        va.total_cmp(&vb).then(a.cmp(&b))
    });
    o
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
/// the current `k_d` (ch. 8 §3.4 "Speed", tile analogue of the `E_d` caches) and the rows in
/// the order of each coordinate.
pub(crate) struct TileGramSource<'a> {
    x: &'a [f64],
    n: usize,
    grids: &'a TileGrids,
    /// Whether the sampler's cut counts are per `(dim, layer)` (§3.3, §9 item 5) instead of
    /// one per dim.
    per_layer: bool,
    /// Current cut count of every `(dim, layer)` (index `dim · L + layer`).
    k: Vec<u32>,
    /// Shifted bins per dim at `k`, layer-major (`layer * n + row`).
    bins: Vec<Vec<u32>>,
    /// Per dim: the rows sorted by their clamped coordinate (bins never decrease along it).
    x_order: Vec<Vec<u32>>,
    /// Scratch of the per-layer counting sort: row order, its copy, and bin counts.
    order: Vec<u32>,
    tmp: Vec<u32>,
    counts: Vec<u32>,
    /// Bins of the group's `j`-th dim at cut counts other than the current ones (reused), and
    /// whether they are in use.
    fresh: Vec<Vec<u32>>,
    fresh_on: Vec<bool>,
    /// Scratch Mondrian cut positions.
    cuts: Vec<f64>,
    /// Scratch cell ids: of every layer (dense path, bytes) or of one layer (bucket path).
    ids: Vec<u8>,
    ids64: Vec<u64>,
    /// Shared-layer counts of one column (dense path).
    shared: Vec<u8>,
}

/// Groups with at most this many cells per layer (`Π_d (k_d + 2)`) count shared layers
/// pair by pair (when `L ≤ 255`, in bytes); larger ones bucket each layer's rows by cell
/// (few pairs share a cell). One-dim groups bucket without sorting, so their bound is lower
/// (rough instruction counts at `n = 150`).
const DENSE_MAX_CELLS: u64 = 256;
const DENSE_MAX_CELLS_ONE_DIM: u64 = 32;

impl<'a> TileGramSource<'a> {
    /// The source at cut counts `k`: one per dim (`d` values, shared by the layers) or one
    /// per `(dim, layer)` (`d · L` values, index `dim · L + layer`). `per_layer` makes the
    /// sampler's cut-count variables `(dim, layer)` pairs
    /// ([`crate::gibbs::GroupGrams::set_k`]).
    pub(crate) fn new(
        x: &'a [f64],
        n: usize,
        grids: &'a TileGrids,
        k: &[u32],
        per_layer: bool,
    ) -> Self {
        let (d, layers) = (grids.d, grids.layers);
        let x_order: Vec<Vec<u32>> = (0..d).map(|dim| coordinate_order(x, n, d, dim)).collect();
        let flat: Vec<u32> = (0..d * layers)
            .map(|v| layer_k(k, d, layers, v / layers, v % layers))
            .collect();
        let mut cuts = Vec::new();
        let bins = (0..d)
            .map(|dim| {
                let mut b = vec![0; layers * n];
                for (layer, o) in b.chunks_exact_mut(n.max(1)).enumerate().take(layers) {
                    let kl = flat[dim * layers + layer];
                    grids.layer_bins_into(x, dim, layer, kl, &x_order[dim], o, &mut cuts);
                }
                b
            })
            .collect();
        Self {
            x,
            n,
            grids,
            per_layer,
            k: flat,
            bins,
            x_order,
            order: Vec::with_capacity(n),
            tmp: vec![0; n],
            counts: Vec::new(),
            fresh: Vec::new(),
            fresh_on: Vec::new(),
            cuts,
            ids: Vec::new(),
            ids64: vec![0; n],
            shared: vec![0; n],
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
    // The histogram does not depend on the order.
    for &b in key {
        counts[b as usize + 1] += 1;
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
    /// `G = (1/L) Σ_i χ_i` of the group (§3.3) as exact integer counts of shared cells
    /// scaled by `1/L`. Groups with few cells per layer compare per-layer cell ids pair by
    /// pair; otherwise, per layer, the rows (in the order of the first dim's coordinate, along
    /// which its bins never decrease) are stably radix-sorted by the other dims' bins so that
    /// each cell's rows are contiguous, and every pair in a cell adds 1. Allocation-free once
    /// the scratch buffers have grown.
    fn gram(&mut self, dims: &[usize], k: &[u32], out: &mut Mat<f64>) {
        let n = self.n;
        let layers = self.grids.layers;
        let inv = 1.0 / layers as f64;
        let Some(last) = dims.len().checked_sub(1) else {
            // The empty group: one cell holding every row in every layer.
            for c in 0..n {
                out.col_as_slice_mut(c)[c..].fill(layers as f64 * inv);
            }
            return;
        };
        if self.fresh.len() < dims.len() {
            self.fresh.resize_with(dims.len(), Vec::new);
        }
        let Self {
            x,
            grids,
            k: cur_k,
            bins,
            x_order,
            order,
            tmp,
            counts,
            fresh,
            fresh_on,
            cuts,
            ids: ids_buf,
            ids64,
            shared,
            ..
        } = self;
        let d = grids.d;
        let kl = |dd: usize, layer: usize| layer_k(k, d, layers, dd, layer);
        // Fresh bins of the layers whose cut count differs from the current one.
        fresh_on.clear();
        for (j, &dd) in dims.iter().enumerate() {
            let differs = |layer: usize| kl(dd, layer) != cur_k[dd * layers + layer];
            let on = (0..layers).any(differs);
            fresh_on.push(on);
            if on {
                let f = &mut fresh[j];
                f.resize(layers * n, 0);
                for (layer, o) in f.chunks_exact_mut(n.max(1)).enumerate().take(layers) {
                    if differs(layer) {
                        grids.layer_bins_into(x, dd, layer, kl(dd, layer), &x_order[dd], o, cuts);
                    } else {
                        o.copy_from_slice(&bins[dd][layer * n..(layer + 1) * n]);
                    }
                }
            }
        }
        let fresh_on = &*fresh_on;
        let col = |j: usize| -> &[u32] {
            if fresh_on[j] {
                &fresh[j]
            } else {
                &bins[dims[j]]
            }
        };
        // Radix of a dim: its largest cut count over the layers, plus 2 (bins `< k + 2`).
        let kmax = |dd: usize| (0..layers).map(|layer| kl(dd, layer)).max().unwrap_or(0);
        let radices = dims.iter().map(|&dd| u64::from(kmax(dd)) + 2);
        let cells = radices.clone().try_fold(1u64, |a, r| a.checked_mul(r));
        let max_cells = if last == 0 {
            DENSE_MAX_CELLS_ONE_DIM
        } else {
            DENSE_MAX_CELLS
        };
        if layers <= usize::from(u8::MAX) && cells.is_some_and(|c| c <= max_cells) {
            // Cell ids `< 256` and counts `≤ L ≤ 255` in bytes (16 lanes per compare).
            ids_buf.clear();
            ids_buf.extend(col(0).iter().map(|&b| b as u8));
            for (j, r) in radices.enumerate().skip(1) {
                let r = r as u8;
                for (id, &b) in ids_buf.iter_mut().zip(col(j)) {
                    *id = *id * r + b as u8;
                }
            }
            for c in 0..n {
                let acc = &mut shared[..n - c];
                acc.fill(0);
                for layer in 0..layers {
                    let l = &ids_buf[layer * n + c..(layer + 1) * n];
                    let v = l[0];
                    for (a, &id) in acc.iter_mut().zip(l) {
                        *a += u8::from(id == v);
                    }
                }
                // The same exact integer count as adding 1 per shared cell, scaled by `1/L`.
                let o = &mut out.col_as_slice_mut(c)[c..];
                for (o, &a) in o.iter_mut().zip(acc.iter()) {
                    *o = f64::from(a) * inv;
                }
            }
            return;
        }
        for c in 0..n {
            out.col_as_slice_mut(c)[c..].fill(0.0);
        }
        for layer in 0..layers {
            let rows = layer * n..(layer + 1) * n;
            let key = |j: usize| &col(j)[rows.clone()];
            // Rows by the first dim's coordinate (its bins non-decreasing), then stable
            // counting sorts by the other dims' bins: the rows of a cell are contiguous.
            order.clear();
            order.extend_from_slice(&x_order[dims[0]]);
            for (j, &dd) in dims.iter().enumerate().skip(1) {
                let radix = kl(dd, layer) as usize + 2;
                counting_sort(order, key(j), radix, counts, tmp);
            }
            // One id per row for the cell test when the mixed radix fits in 64 bits.
            let single = cells.is_some().then(|| {
                if last == 0 {
                    for (id, &b) in ids64.iter_mut().zip(key(0)) {
                        *id = u64::from(b);
                    }
                } else {
                    ids64.iter_mut().for_each(|v| *v = 0);
                    for (j, r) in radices.clone().enumerate() {
                        for (id, &b) in ids64.iter_mut().zip(key(j)) {
                            *id = *id * r + u64::from(b);
                        }
                    }
                }
                &ids64[..]
            });
            let same = |a: u32, b: u32| match single {
                Some(ids) => ids[a as usize] == ids[b as usize],
                None => (0..dims.len()).all(|j| {
                    let kj = key(j);
                    kj[a as usize] == kj[b as usize]
                }),
            };
            let mut s = 0;
            while s < n {
                let mut e = s + 1;
                while e < n && same(order[s], order[e]) {
                    e += 1;
                }
                // Rows ascending inside the cell: pair (p ≥ q) is entry (order[p], order[q])
                // of the lower triangle.
                order[s..e].sort_unstable();
                for q in s..e {
                    let o = out.col_as_slice_mut(order[q] as usize);
                    for &rp in &order[q..e] {
                        o[rp as usize] += 1.0;
                    }
                }
                s = e;
            }
        }
        for c in 0..n {
            out.col_as_slice_mut(c)[c..]
                .iter_mut()
                .for_each(|v| *v *= inv);
        }
    }

    /// `var` is a dim, or with per-layer counts a `(dim, layer)` index `dim · L + layer`.
    fn set_k(&mut self, var: usize, k: u32) {
        let (n, layers) = (self.n, self.grids.layers);
        let (dim, range) = if self.per_layer {
            (var / layers, var % layers..var % layers + 1)
        } else {
            (var, 0..layers)
        };
        for layer in range {
            let v = dim * layers + layer;
            if self.k[v] != k {
                self.k[v] = k;
                self.grids.layer_bins_into(
                    self.x,
                    dim,
                    layer,
                    k,
                    &self.x_order[dim],
                    &mut self.bins[dim][layer * n..(layer + 1) * n],
                    &mut self.cuts,
                );
            }
        }
    }

    fn layers(&self) -> Option<usize> {
        self.per_layer.then_some(self.grids.layers)
    }

    /// The Gram after a change of the one per-layer count `var = dim · L + layer`: the
    /// current Gram's exact integer counts `round(L · G)` (`G` holds `count / L`, so the
    /// rounding recovers them), minus the pairs sharing a cell of `layer` at the current bins,
    /// plus those sharing one at the new bins of `dim`, times `1/L`: the same values as
    /// [`Self::gram`] (tested) in `O(n² |A_m|)` instead of `O(L n² |A_m|)`. Falls back to
    /// `gram` unless the source is per-layer, `dim` is in `dims` and `k` equals the current
    /// counts elsewhere.
    fn gram_one_var_changed(
        &mut self,
        dims: &[usize],
        k: &[u32],
        var: usize,
        cur: &Mat<f64>,
        out: &mut Mat<f64>,
    ) {
        let (n, d, layers) = (self.n, self.grids.d, self.grids.layers);
        let (dim, layer) = (var / layers, var % layers);
        let only_var = self.per_layer
            && var < d * layers
            && dims.contains(&dim)
            && (0..d * layers)
                .all(|v| v == var || layer_k(k, d, layers, v / layers, v % layers) == self.k[v]);
        if !only_var {
            return self.gram(dims, k, out);
        }
        let mut new_bins = std::mem::take(&mut self.tmp);
        new_bins.resize(n, 0);
        self.grids.layer_bins_into(
            self.x,
            dim,
            layer,
            layer_k(k, d, layers, dim, layer),
            &self.x_order[dim],
            &mut new_bins,
            &mut self.cuts,
        );
        let rows = layer * n..(layer + 1) * n;
        let old = &self.bins[dim][rows.clone()];
        let others: Vec<&[u32]> = dims
            .iter()
            .filter(|&&dd| dd != dim)
            .map(|&dd| &self.bins[dd][rows.clone()])
            .collect();
        let (lf, inv) = (layers as f64, 1.0 / layers as f64);
        for c in 0..n {
            let g = &cur.col_as_slice(c)[c..];
            let o = &mut out.col_as_slice_mut(c)[c..];
            for (i, (o, &g)) in o.iter_mut().zip(g).enumerate() {
                let r = c + i;
                let rest = others.iter().all(|b| b[r] == b[c]);
                let was = f64::from(u8::from(rest && old[r] == old[c]));
                let now = f64::from(u8::from(rest && new_bins[r] == new_bins[c]));
                *o = ((g * lf).round() - was + now) * inv;
            }
        }
        self.tmp = new_bins;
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
    /// Builds the kernel of `groups` (non-empty, dims of `0..d`) and cut counts `k` (one per
    /// dim, shared by the layers) on the training inputs `x` (row-major `n × d`).
    pub fn new(grids: TileGrids, groups: Vec<Vec<usize>>, k: &[u32], x: &[f64]) -> Result<Self> {
        let d = grids.d;
        if k.len() != d {
            return Err(EboError::DimensionMismatch {
                what: "TileKernel cut counts (d)",
                expected: d,
                got: k.len(),
            });
        }
        Self::build(grids, groups, k, k.to_vec(), x)
    }

    /// Builds the kernel with one cut count `k_{di}` per `(dim, layer)` (ch. 8 §3.3, the
    /// thesis's per-layer counts; `k_layers[dim · L + layer]`); [`TileKernel::k`] then holds
    /// `summary` (one value per dim, e.g. [`crate::gibbs::layer_count_summary`]).
    pub fn with_layer_counts(
        grids: TileGrids,
        groups: Vec<Vec<usize>>,
        k_layers: &[u32],
        summary: Vec<u32>,
        x: &[f64],
    ) -> Result<Self> {
        let (d, layers) = (grids.d, grids.layers);
        if k_layers.len() != d * layers || summary.len() != d {
            return Err(EboError::DimensionMismatch {
                what: "TileKernel per-layer cut counts (d · L) and summary (d)",
                expected: d * layers + d,
                got: k_layers.len() + summary.len(),
            });
        }
        Self::build(grids, groups, k_layers, summary, x)
    }

    /// [`TileKernel::new`] / [`TileKernel::with_layer_counts`] (`k` of either length).
    fn build(
        grids: TileGrids,
        groups: Vec<Vec<usize>>,
        k: &[u32],
        summary: Vec<u32>,
        x: &[f64],
    ) -> Result<Self> {
        let d = grids.d;
        if x.len() % d != 0 {
            return Err(EboError::DimensionMismatch {
                what: "TileKernel inputs (n × d)",
                expected: d,
                got: x.len(),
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
        let kl = |dim: usize, layer: usize| layer_k(k, d, layers, dim, layer);
        let axes = (0..d)
            .flat_map(|dim| (0..layers).map(move |layer| (dim, layer)))
            .map(|(dim, layer)| grids.axis(dim, layer, kl(dim, layer)))
            .collect();
        // The radix of a dim covers the bins of its largest per-layer count.
        let coders = groups
            .iter()
            .map(|g| {
                CellCoder::new(
                    g.iter()
                        .map(|&dd| (0..layers).map(|l| kl(dd, l)).max().unwrap_or(0)),
                )
            })
            .collect();
        let mut me = Self {
            grids,
            groups,
            k: summary,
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

    /// Cut counts per unit length (one per dim; with per-layer counts, their summary).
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
    let per_layer = cfg.cut_counts == CutCounts::PerLayer;
    if k0.len() != d {
        return Err(EboError::DimensionMismatch {
            what: "tile leaf cut counts (d)",
            expected: d,
            got: k0.len(),
        });
    }
    let fit = {
        let mut src = TileGramSource::new(x, n, &grids, k0, per_layer);
        leaf_gibbs_with(&mut src, n, d, &ys, noise, z0, k0, cfg, rng)?
    };
    let tk = match &fit.k_layers {
        Some(kl) => TileKernel::with_layer_counts(grids, groups_of(&fit.z), kl, fit.k.clone(), x)?,
        None => TileKernel::new(grids, groups_of(&fit.z), &fit.k, x)?,
    };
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
        k_layers: fit.k_layers,
        gp,
        chol_flops: 0.0,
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
